//! Zero heap allocation per control step after start-up, counted by a global allocator.
//! This file is its own test binary; the counter is per thread so the harness's own
//! threads do not count.

// Index loops mirror the matrix math being checked.
#![allow(clippy::needless_range_loop)]

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

mod mpc_common;

use amt_core::{ControlInput, Controller};
use amt_mpc::sim::upshift_plant;
use amt_mpc::{Backend, ControlModel, Formulation};
use mpc_common::{calibration, config, controller};

thread_local! {
    static ALLOCATIONS: Cell<u64> = const { Cell::new(0) };
}

struct Counting;

// SAFETY: forwards to the system allocator; only adds a thread-local counter.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.with(|c| c.set(c.get() + 1));
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.with(|c| c.set(c.get() + 1));
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn allocations() -> u64 {
    ALLOCATIONS.with(|c| c.get())
}

fn count_allocations_over_steps(backend: Backend, formulation: Formulation) -> u64 {
    let cfg = config(backend, formulation);
    let mut ctrl = controller(&cfg);
    let mut plant = upshift_plant(ControlModel::new(&cfg.model, &calibration()), 5.0);
    let mut step = |ctrl: &mut amt_mpc::MpcController, reference_m: [f64; 3]| {
        let sensors = plant.sensors();
        let u = ctrl.update(&ControlInput {
            sensors: &sensors,
            reference_m,
            target_gear: 2,
            dt_s: 1e-3,
        });
        plant.step(u, 1e-3);
    };
    // Warm-up: the first solves may touch lazily initialized state.
    for _ in 0..5 {
        step(&mut ctrl, [0.0, 0.0, 9.8e-3]);
    }
    let before = allocations();
    for _ in 0..200 {
        step(&mut ctrl, [0.0, 0.0, 9.8e-3]);
    }
    for _ in 0..200 {
        step(&mut ctrl, [0.0, 9e-3, -9.8e-3]);
    }
    let after = allocations();
    assert_eq!(ctrl.stats().solves, 405);
    after - before
}

#[test]
fn fast_backend_does_not_allocate_per_step() {
    assert_eq!(
        count_allocations_over_steps(Backend::Fast, Formulation::Condensed),
        0
    );
}

// Clarabel 0.11 allocates once inside every `solve()`: its internal timer tree is cleared
// at the start of a solve and the "IP iteration" timer's child map is re-created. Our own
// code around it (data updates in place) allocates nothing: more than one allocation per
// solve would be ours.
const CLARABEL_TIMER_ALLOCS_PER_SOLVE: u64 = 1;

#[test]
fn clarabel_condensed_allocates_only_its_timer_per_step() {
    let n = count_allocations_over_steps(Backend::Clarabel, Formulation::Condensed);
    assert_eq!(n, 400 * CLARABEL_TIMER_ALLOCS_PER_SOLVE);
}

#[test]
fn clarabel_sparse_allocates_only_its_timer_per_step() {
    let n = count_allocations_over_steps(Backend::Clarabel, Formulation::Sparse);
    assert_eq!(n, 400 * CLARABEL_TIMER_ALLOCS_PER_SOLVE);
}

/// Coupled steps (the paper's synchronizer law acting with the clutch closed and slipping)
/// run the Riccati backend's 6-state, 2-input group; the joint setting runs the 8-state,
/// 3-input one; under the blocking law the same sweep predicts mode switches along the
/// horizon (several models per step). None of them allocates per step.
#[test]
fn riccati_groups_coupled_and_joint_do_not_allocate_per_step() {
    use amt_mpc::SynchronizerLaw;
    use amt_mpc::model::idx;
    use ipc_types::Sensors;
    for (split, law) in [
        (true, SynchronizerLaw::Paper),
        (false, SynchronizerLaw::Paper),
        (true, SynchronizerLaw::Blocking),
        (false, SynchronizerLaw::Blocking),
    ] {
        let mut cfg = config(Backend::Fast, Formulation::Condensed);
        cfg.mpc.solver.fast_split_groups = split;
        cfg.model.synchronizer.law = law;
        let mut ctrl = controller(&cfg);
        let sensors_at = |k: u32| {
            // A small deterministic sweep over the coupled operating region.
            let f = f64::from(k % 17) / 17.0;
            Sensors {
                position_m: [2e-3 + 6e-3 * f, 9e-3, 3.5e-3 + 2e-3 * f],
                motor_speed_rad_s: [100.0 * f - 50.0, 0.0, 80.0 - 120.0 * f],
                engine_speed_rad_s: 250.0,
                input_shaft_speed_rad_s: 150.0 + 40.0 * f,
                output_shaft_speed_rad_s: 60.0,
                vehicle_speed_mps: 60.0 / 4.06 * 0.3,
                engaged_gear: 0,
                ..Sensors::default()
            }
        };
        let mut coupled = 0;
        let run = |ctrl: &mut amt_mpc::MpcController, k: u32| {
            let sensors = sensors_at(k);
            ctrl.update(&ControlInput {
                sensors: &sensors,
                reference_m: [0.0, 9e-3, 9.8e-3],
                target_gear: 1,
                dt_s: 1e-3,
            });
            let step = ctrl.last_step();
            match law {
                SynchronizerLaw::Paper => step.model.ad[(idx::W_SH, idx::W_ICS)] != 0.0,
                SynchronizerLaw::Blocking => step.time_varying(),
            }
        };
        for k in 0..5 {
            run(&mut ctrl, k);
        }
        let before = allocations();
        for k in 5..205 {
            coupled += usize::from(run(&mut ctrl, k));
        }
        let after = allocations();
        assert_eq!(after - before, 0, "split {split}: allocations per step");
        eprintln!("split {split}, {law:?}: {coupled} of 200 steps coupled or switching");
        let wanted = if law == SynchronizerLaw::Paper {
            150
        } else {
            20
        };
        assert!(
            coupled > wanted,
            "split {split}, {law:?}: only {coupled} coupled or switching steps"
        );
        assert_eq!(ctrl.stats().solves, 205);
    }
}
