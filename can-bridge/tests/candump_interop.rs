//! The candump logs this crate writes are read identically by socketcan's reader (the
//! `socketcan::dump` module of socketcan 4), classic and FD lines alike, and what socketcan
//! writes is read back by ours.

use can_bridge::CanFrame;
use can_bridge::candump::{CandumpReader, CandumpWriter};
use can_bridge::frame::FD_LENGTHS;
use socketcan::dump::Reader;
use socketcan::{CanAnyFrame, EmbeddedFrame, Frame};

/// Classic frames of every length and CAN FD frames of every length, with and without BRS,
/// for a standard and an extended id.
fn frames() -> Vec<CanFrame> {
    let mut frames = Vec::new();
    for (id, extended) in [(0x0A5, false), (0x7FF, false), (0x1234_5678, true)] {
        for len in 0..=8u8 {
            let payload: Vec<u8> = (0..len).map(|i| i.wrapping_mul(29) ^ 0x5A).collect();
            frames.push(CanFrame::classic(id, extended, &payload).expect("a classic length"));
        }
        for len in FD_LENGTHS {
            for brs in [false, true] {
                let payload: Vec<u8> = (0..len as u8).map(|i| i.wrapping_mul(73)).collect();
                frames.push(CanFrame::fd(id, extended, brs, &payload).expect("an FD length"));
            }
        }
    }
    frames
}

/// Microsecond timestamps, as candump keeps them, from a present-day epoch time.
fn timestamp_ns(i: usize) -> u64 {
    1_736_000_000_000_000_000 + i as u64 * 1_250_000
}

fn written_log() -> String {
    let mut writer = CandumpWriter::new(Vec::new());
    for (i, frame) in frames().iter().enumerate() {
        writer
            .write(timestamp_ns(i), "vcan0", frame)
            .expect("writes to memory");
    }
    String::from_utf8(writer.into_inner()).expect("the log is ASCII")
}

#[test]
fn socketcans_reader_reads_what_the_writer_wrote_classic_and_fd() {
    let log = written_log();
    let expected = frames();
    let mut reader = Reader::from_reader(log.as_bytes());
    let mut count = 0;
    while let Some(record) = reader.next_record().unwrap() {
        let frame = &expected[count];
        assert_eq!(
            record.t_us,
            timestamp_ns(count) / 1000,
            "line {}",
            count + 1
        );
        assert_eq!(record.device, "vcan0");
        assert_eq!(record.direction, None);
        match &record.frame {
            CanAnyFrame::Normal(read) => {
                assert!(
                    !frame.is_fd(),
                    "line {}: {frame:?} read as classic",
                    count + 1
                );
                assert_eq!(read.raw_id(), frame.id());
                assert_eq!(read.is_extended(), frame.is_extended());
                assert_eq!(read.data(), frame.data());
            }
            CanAnyFrame::Fd(read) => {
                assert!(frame.is_fd(), "line {}: {frame:?} read as FD", count + 1);
                assert_eq!(read.raw_id(), frame.id());
                assert_eq!(read.is_extended(), frame.is_extended());
                assert_eq!(read.is_brs(), frame.bit_rate_switch());
                assert!(!read.is_esi());
                assert_eq!(read.data(), frame.data());
            }
            other => panic!("line {}: {other:?}", count + 1),
        }
        count += 1;
    }
    assert_eq!(count, expected.len());
}

#[test]
fn our_reader_reads_what_socketcan_writes() {
    // socketcan renders a record as candump does, FD flags with FDF (0x4) added.
    let log = written_log();
    let rendered: String = Reader::from_reader(log.as_bytes())
        .map(|record| format!("{}\n", record.unwrap()))
        .collect();
    assert!(
        rendered.contains("##5"),
        "FDF and BRS as newer can-utils write them"
    );
    let records: Vec<_> = CandumpReader::new(rendered.as_bytes())
        .collect::<Result<_, _>>()
        .unwrap();
    let expected = frames();
    assert_eq!(records.len(), expected.len());
    for (i, (record, frame)) in records.iter().zip(&expected).enumerate() {
        assert_eq!(&record.frame, frame, "line {}", i + 1);
        assert_eq!(record.timestamp_ns, timestamp_ns(i));
        assert!(!record.error_state_indicator);
    }
}
