//! The transport conformance suite on the in-memory bus (on `CLOCK_MONOTONIC`), plus the
//! no-allocation check. Own test binary: it installs a counting global allocator (counting
//! per thread, so tests running in parallel do not see each other's allocations).

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use amt_core::clock::MonotonicClock;
use can_bridge::transport::conformance;
use can_bridge::transport::{MemoryBus, MemoryEndpoint};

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

thread_local! {
    // `const` init and a `Copy` type: touching it from the allocator cannot recurse.
    static ALLOCATIONS: Cell<u64> = const { Cell::new(0) };
}

fn thread_allocations() -> u64 {
    ALLOCATIONS.try_with(Cell::get).unwrap_or(0)
}

struct Counting;

fn count() {
    let _ = ALLOCATIONS.try_with(|c| c.set(c.get() + 1));
}

// SAFETY: every call is forwarded unchanged to `System`.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count();
        // SAFETY: same layout as given to us.
        unsafe { System.alloc(layout) }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        count();
        // SAFETY: same layout as given to us.
        unsafe { System.alloc_zeroed(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: `ptr` was allocated by `System` with `layout`.
        unsafe { System.dealloc(ptr, layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count();
        // SAFETY: `ptr` was allocated by `System` with `layout`.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;
