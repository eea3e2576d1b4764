//! The TCU's per-step path (schedule, sequencer, shift log, cascaded PID) does not allocate
//! after construction. Own test binary: it installs a counting global allocator.

mod common;

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicU64, Ordering};

use common::KinematicAmt;
use ctrl_rt::{CascadedPid, CtrlConfig, ShiftPhase, Tcu, TcuMode};

struct Counting;

static ALLOCATIONS: AtomicU64 = AtomicU64::new(0);

// SAFETY: forwards to the system allocator unchanged; only counts calls.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn tcu_steps_do_not_allocate() {
    let config = CtrlConfig::default_embedded().expect("config");
    let pid = CascadedPid::new(&config).expect("pid");
    let mut tcu = Tcu::new(&config, TcuMode::Schedule, pid).expect("tcu");
    let mut amt = KinematicAmt::in_gear(&config, 1);
    amt.rate_m_per_s = [0.2; 3];
    let mut phases_seen = [false; 7];
    let before = ALLOCATIONS.load(Ordering::Relaxed);
    // 0 -> 20 -> 0 m/s: every upshift and downshift, each logged.
    for k in 0..60_000_u32 {
        let t = f64::from(k) * 1.0e-3;
        amt.vehicle_speed_mps = if t < 30.0 {
            t * 0.66
        } else {
            (60.0 - t) * 0.66
        };
        let out = tcu.step(&amt.sensors(), 1.0e-3);
        phases_seen[out.phase as usize] = true;
        amt.step(&out.reference_m, 1.0e-3);
    }
    let allocations = ALLOCATIONS.load(Ordering::Relaxed) - before;
    assert_eq!(allocations, 0);
    assert!(
        tcu.shift_log().completed() >= 8,
        "{}",
        tcu.shift_log().completed()
    );
    assert!(phases_seen[ShiftPhase::ShiftIn as usize]);
}
