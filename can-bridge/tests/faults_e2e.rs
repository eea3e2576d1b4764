//! The fault injector against the E2E receiver: every fault it injects is seen by E2E as
//! the fault it models, and nothing else is.

use can_bridge::CanFrame;
use can_bridge::e2e::{E2eReceiver, E2eReceiverConfig, E2eSender, E2eState, E2eStatus};
use can_bridge::faults::{FaultConfig, FaultInjector, FaultRates};

const ID: u32 = 0x120;
const DATA_ID: u16 = 0x0120;
const LEN: usize = 32;
const PERIOD_NS: u64 = 1_000_000;

#[test]
fn every_corrupted_copy_is_a_crc_error_and_every_duplicate_is_repeated() {
    let rates = FaultRates {
        drop: 0.02,
        corrupt: 0.03,
        duplicate: 0.03,
        ..FaultRates::default()
    };
    let config = FaultConfig {
        default: rates,
        ..FaultConfig::pass_through(2024)
    };
    let mut injector = FaultInjector::new(&config, &[ID]).unwrap();
    let mut tx = E2eSender::new(DATA_ID, LEN).unwrap();
    let rx_config = E2eReceiverConfig {
        // Up to four frames lost in a row stay an OkSomeLost (five in a row is too rare at
        // these rates to happen here).
        max_delta_counter: 5,
        ..E2eReceiverConfig::with_timeout_ns(5 * PERIOD_NS)
    };
    let mut rx = E2eReceiver::new(DATA_ID, LEN, rx_config, 0).unwrap();

    let mut corrupted_copies = 0u64;
    let mut clean_duplicates = 0u64;
    let mut statuses = Vec::new();
    let mut last_accepted = 0;
    for i in 0..20_000u64 {
        let now = i * PERIOD_NS;
        let mut payload = [0u8; LEN];
        payload[3..11].copy_from_slice(&i.to_le_bytes());
        tx.protect(&mut payload).unwrap();
        let outcome = injector
            .submit(CanFrame::fd(ID, false, true, &payload).unwrap(), now)
            .unwrap();
        let copies = 1 + u64::from(outcome.duplicated);
        if outcome.corrupted {
            corrupted_copies += copies;
        } else if outcome.duplicated && !outcome.dropped {
            clean_duplicates += 1;
        }
        injector.release(now, |frame| {
            let check = rx.check(frame.data(), now);
            if check.accepted() {
                last_accepted = i;
            }
            statuses.push(check.status);
        });
    }

    let count =
        |wanted: fn(&E2eStatus) -> bool| statuses.iter().filter(|s| wanted(s)).count() as u64;
    let faults = injector.total();
    assert!(faults.corrupted > 400 && faults.dropped > 300 && faults.duplicated > 400);
    assert_eq!(count(|s| *s == E2eStatus::CrcError), corrupted_copies);
    assert_eq!(rx.counters().crc_errors, corrupted_copies);
    // The second copy of an intact duplicate repeats the counter.
    assert_eq!(count(|s| *s == E2eStatus::Repeated), clean_duplicates);
    // Every frame that never arrived intact (dropped, or corrupted and so unusable) shows
    // as a counter gap before the next accepted frame, except those after the last one.
    assert_eq!(rx.counters().wrong_sequence, 0);
    let trailing = 19_999 - last_accepted;
    assert_eq!(
        rx.counters().frames_lost + trailing,
        faults.dropped + faults.corrupted
    );
    assert_eq!(rx.counters().timeouts, 0);
    assert_eq!(rx.state(), E2eState::Valid);
}
