//! The per-frame paths allocate nothing after construction: E2E protect and check (error
//! statuses included), the fault injector's submit and release (full queue included), the
//! candump writer. Counted by a global allocator; this file is its own test binary and the
//! count is per thread, so the harness's other threads do not disturb it.

use hil_rt::alloc::thread_allocations;
use std::io::Write;

use can_bridge::CanFrame;
use can_bridge::candump::CandumpWriter;
use can_bridge::e2e::{E2eReceiver, E2eReceiverConfig, E2eSender};
use can_bridge::faults::{FaultConfig, FaultInjector, FaultRates};

// The workspace's counting allocator (per-thread counts: the harness's threads do not
// disturb them).
#[global_allocator]
static GLOBAL: hil_rt::alloc::CountingAllocator = hil_rt::alloc::CountingAllocator;

fn allocations_during(f: impl FnOnce()) -> u64 {
    let before = thread_allocations();
    f();
    thread_allocations() - before
}

#[test]
fn the_allocation_counter_counts() {
    assert!(allocations_during(|| drop(std::hint::black_box(vec![1u8; 16]))) >= 1);
}

#[test]
fn e2e_protect_and_check_do_not_allocate_even_on_errors() {
    let mut tx = E2eSender::new(0x0101, 32).unwrap();
    let mut rx =
        E2eReceiver::new(0x0101, 32, E2eReceiverConfig::with_timeout_ns(5_000_000), 0).unwrap();
    let mut payload = [0u8; 32];
    let mut short = [0u8; 8];
    let allocations = allocations_during(|| {
        for i in 0..2000u64 {
            let now = i * 1_000_000;
            payload[3] = i as u8;
            tx.protect(&mut payload).unwrap();
            assert!(tx.protect(&mut short).is_err());
            rx.check(&payload, now);
            rx.check(&payload, now); // repeated
            let mut corrupted = payload;
            corrupted[5] ^= 0x10;
            rx.check(&corrupted, now); // CRC error
            rx.check(&short, now); // wrong length
            rx.poll(now + 10_000_000); // timeout
        }
    });
    assert!(rx.counters().timeouts > 0 && rx.counters().crc_errors == 2000);
    assert_eq!(allocations, 0);
}

#[test]
fn fault_injection_does_not_allocate_per_frame() {
    let config = FaultConfig {
        queue_capacity: 4,
        default: FaultRates {
            drop: 0.1,
            corrupt: 0.1,
            duplicate: 0.3,
            delay: 0.3,
            delay_ns: 5_000_000,
        },
        ..FaultConfig::pass_through(99)
    };
    let ids = [0x100, 0x200, 0x300];
    let mut injector = FaultInjector::new(&config, &ids).unwrap();
    let frame = |id| CanFrame::fd(id, false, true, &[0xA5; 64]).unwrap();
    let mut sent = 0u64;
    let allocations = allocations_during(|| {
        for i in 0..5000u64 {
            let now = i * 1_000_000;
            for id in ids {
                injector.submit(frame(id), now).unwrap();
            }
            injector.release(now, |_| sent += 1);
        }
    });
    let total = injector.total();
    assert!(
        total.dropped_queue_full > 0,
        "the full-queue path was taken"
    );
    assert!(total.delayed > 0 && total.duplicated > 0 && sent > 0);
    assert_eq!(allocations, 0);
}

#[test]
fn the_candump_writer_does_not_allocate_per_frame() {
    let mut buffer = vec![0u8; 1 << 20];
    let fd = CanFrame::fd(0x1234_5678, true, true, &[0x5A; 64]).unwrap();
    let classic = CanFrame::classic(0x123, false, &[1, 2, 3]).unwrap();
    let mut writer = CandumpWriter::new(&mut buffer[..]);
    let allocations = allocations_during(|| {
        for i in 0..1000u64 {
            writer.write(i * 1_000, "vcan0", &fd).unwrap();
            writer.write(i * 1_000, "vcan0", &classic).unwrap();
        }
        writer.flush().unwrap();
    });
    assert_eq!(allocations, 0);
    let mut rest = writer.into_inner();
    assert!(rest.write(b"x").is_ok(), "the buffer was large enough");
}
