//! The transport conformance suite on the in-memory bus (on `CLOCK_MONOTONIC`), plus the
//! no-allocation check. Own test binary: it installs a counting global allocator (counting
//! per thread, so tests running in parallel do not see each other's allocations).

use amt_core::clock::MonotonicClock;
use can_bridge::transport::conformance;
use can_bridge::transport::{MemoryBus, MemoryEndpoint};
use hil_rt::alloc::thread_allocations;

fn memory_pair() -> (MemoryEndpoint, MemoryEndpoint) {
    let bus = MemoryBus::new(MonotonicClock);
    (bus.endpoint("a"), bus.endpoint("b"))
}

can_bridge::transport_conformance_tests!(memory_pair);

#[test]
fn send_and_receive_do_not_allocate() {
    // The counter counts (else the check below proves nothing).
    let before = thread_allocations();
    drop(std::hint::black_box(Vec::<u8>::with_capacity(8)));
    assert!(thread_allocations() > before);
    conformance::run("send_and_receive_do_not_allocate", memory_pair, |a, b| {
        conformance::send_and_receive_do_not_allocate(a, b, thread_allocations)
    });
}

/// `run_all` runs the same checks as the macro's tests (it is what a new implementation's
/// first test can call).
#[test]
fn run_all_covers_every_check() {
    assert_eq!(conformance::CHECKS.len(), 9);
    conformance::run_all(memory_pair);
}

// The workspace's counting allocator (per-thread counts: the harness's threads do not
// disturb them).
#[global_allocator]
static GLOBAL: hil_rt::alloc::CountingAllocator = hil_rt::alloc::CountingAllocator;
