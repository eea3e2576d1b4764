//! Random and mutated frames against the decoder and the E2E checker: no panic, and no
//! frame whose CRC is wrong is ever accepted. 10^7 frames take a while in a debug build, so
//! the full run is ignored by default; `.ci/run` runs it in release
//! (`cargo test --release -p can-bridge --test fuzz_frames -- --ignored`). A short run of the
//! same code is part of the normal suite.

use can_bridge::CanFrame;
use can_bridge::codec::BusCodec;
use can_bridge::e2e::{E2eReceiver, E2eReceiverConfig, E2eSender};
use crc::{CRC_16_IBM_3740, Crc};
use rand::{Rng, RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// CRC of a profile 5 payload, computed here from the catalogue CRC, not by the library.
fn crc_is_right(data: &[u8], data_id: u16) -> bool {
    if data.len() < 3 {
        return false;
    }
    let crc = Crc::<u16>::new(&CRC_16_IBM_3740);
    let mut d = crc.digest();
    d.update(&data[2..]);
    d.update(&data_id.to_le_bytes());
    d.finalize() == u16::from_le_bytes([data[0], data[1]])
}

fn fuzz(frames: u64, seed: u64) {
    let codec = BusCodec::embedded().expect("codec");
    let layouts: Vec<_> = codec.layouts().into_iter().cloned().collect();
    // Mutated frames between the valid ones make the counters jump: accept large jumps, so
    // the valid frames get through and the CRC is what rejects the rest.
    let config = E2eReceiverConfig {
        max_delta_counter: 200,
        ..E2eReceiverConfig::with_timeout_ns(u64::MAX)
    };
    let mut senders: Vec<E2eSender> = layouts
        .iter()
        .map(|m| E2eSender::new(m.e2e_data_id, m.len).expect("sender"))
        .collect();
    let mut receivers: Vec<E2eReceiver> = layouts
        .iter()
        .map(|m| E2eReceiver::new(m.e2e_data_id, m.len, config, 0).expect("receiver"))
        .collect();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut payload = [0_u8; 64];
    let (mut accepted, mut rejected) = (0_u64, 0_u64);
    for i in 0..frames {
        let m = rng.random_range(0..layouts.len());
        let layout = &layouts[m];
        let len = if rng.random_bool(0.05) {
            can_bridge::frame::FD_LENGTHS[rng.random_range(0..16)]
        } else {
            layout.len
        };
        rng.fill_bytes(&mut payload[..len]);
        let kind = rng.random_range(0..4);
        if len == layout.len && kind != 0 {
            // A valid frame, then (kinds 2, 3) mutated: one bit, or a few bytes.
            let _ = senders[m].protect(&mut payload[..len]);
            if kind == 2 {
                let bit = rng.random_range(0..len * 8);
                payload[bit / 8] ^= 1 << (bit % 8);
            } else if kind == 3 {
                for _ in 0..rng.random_range(1..4) {
                    let at = rng.random_range(0..len);
                    payload[at] = rng.random();
                }
            }
        }
        let data = &payload[..len];
        let check = receivers[m].check(data, i);
        if check.accepted() {
            assert!(
                crc_is_right(data, layout.e2e_data_id) && len == layout.len,
                "frame {i} of {} accepted with a bad CRC: {data:02X?}",
                layout.name
            );
            accepted += 1;
        } else {
            rejected += 1;
        }
        // The decoders take anything without panicking.
        if let Ok(frame) = CanFrame::fd(layout.id, false, true, data) {
            let _ = codec.decode_command(&frame);
            let _ = codec.decode_status(&frame);
            let _ = codec.decode_current(&frame);
            let _ = codec.decode_driveline(&frame);
            let _ = codec.decode_shift_info(&frame);
            let _ = codec.decode_alive(&frame);
        }
    }
    // The valid frames (a quarter) must mostly get through, or the test checks nothing.
    assert!(
        accepted > frames / 8,
        "accepted {accepted}, rejected {rejected}"
    );
    assert!(
        rejected > frames / 2,
        "accepted {accepted}, rejected {rejected}"
    );
}

#[test]
fn a_short_fuzz_run_accepts_no_bad_crc() {
    fuzz(20_000, 1);
}

#[test]
#[ignore = "10^7 frames: run in release by .ci/run"]
fn ten_million_random_and_mutated_frames_accept_no_bad_crc() {
    fuzz(10_000_000, 2026);
}
