//! Closed-loop behaviour of the MPC on its own control-oriented model (RK4 stand-in plant).

// Index loops mirror the matrix math being checked.
#![allow(clippy::needless_range_loop)]

mod mpc_common;

use amt_mpc::{Backend, Formulation};
use mpc_common::{calibration, config, controller, plant_at, run};

#[test]
fn clutch_step_of_10_mm_settles_under_constraints() {
    for backend in [Backend::Fast, Backend::Clarabel] {
        let cfg = config(backend, Formulation::Condensed);
        let mut ctrl = controller(&cfg);
        let mut plant = plant_at(&cfg, 0.0, 0.0, 0.0);
        let (pos, volts, speeds) = run(&mut ctrl, &mut plant, [10e-3, 0.0, 0.0], 400);
        let t_settle = pos
            .iter()
            .rposition(|p| (p[0] - 10e-3).abs() > 0.1e-3)
            .map_or(0, |i| i + 1);
        let peak = pos.iter().map(|p| p[0]).fold(f64::MIN, f64::max);
        eprintln!(
            "{backend:?}: settle {t_settle} ms, peak {:.3} mm",
            peak * 1e3
        );
        // Time-optimal-ish: 10 mm at the speed limit (300 rad/s * 0.3 mm/rad = 90 mm/s)
        // takes 111 ms; the MPC settles within 0.1 mm in under 0.2 s, overshoot < 0.1 mm.
        assert!(
            t_settle < 200,
            "clutch did not settle within 0.1 mm: {t_settle} ms"
        );
        assert!(peak < 10.1e-3, "overshoot: {peak}");
        // Holds the reference with the spring's holding voltage (no steady-state offset).
        let last = pos.last().expect("trace");
        assert!((last[0] - 10e-3).abs() < 1e-6, "offset {}", last[0] - 10e-3);
        // Constraints: voltage within the supply, speed within its limit (1 % slack for
        // the mismatch between the linearized prediction and the RK4 plant).
        assert!(volts.iter().all(|u| u.iter().all(|v| v.abs() <= 24.0)));
        let w_max = speeds.iter().map(|w| w[0].abs()).fold(0.0, f64::max);
        assert!(w_max <= 300.0 * 1.01, "speed limit violated: {w_max}");
        assert!(
            w_max > 250.0,
            "speed limit never approached: {w_max} (test premise)"
        );
        assert_eq!(amt_core::Controller::stats(&ctrl).fallbacks, 0);
    }
}

use amt_core::{ControlInput, Controller};
use amt_mpc::sim::{ShiftScript, UPSHIFT_1_2, upshift_plant};
use amt_mpc::{ControlModel, MpcController};

/// Runs the stand-in 1 -> 2 upshift; returns phase end steps and the voltage trace bytes.
fn upshift(ctrl: &mut MpcController, max_steps: usize) -> ([Option<usize>; 5], Vec<u8>) {
    let cfg = ctrl.config().clone();
    let mut plant = upshift_plant(ControlModel::new(&cfg.model, &calibration()), 5.0);
    let mut script = ShiftScript::default();
    let mut bytes = Vec::new();
    for step in 0..max_steps {
        let sensors = plant.sensors();
        script.advance(&sensors, step);
        let Some(phase) = script.phase() else { break };
        script.apply_to(&mut plant);
        let u = ctrl.update(&ControlInput {
            sensors: &sensors,
            reference_m: phase.reference_m,
            target_gear: phase.target_gear,
            dt_s: 1e-3,
        });
        for (a, v) in u.iter().enumerate() {
            assert!(v.abs() <= 24.0, "voltage {a} out of range: {v}");
            bytes.extend_from_slice(&v.to_le_bytes());
        }
        plant.step(u, 1e-3);
    }
    (script.ended_at, bytes)
}

#[test]
fn stand_in_upshift_completes_every_phase_and_is_deterministic() {
    let cfg = config(Backend::Fast, Formulation::Condensed);
    let mut ctrl = controller(&cfg);
    let (ends, trace_a) = upshift(&mut ctrl, 3000);
    // The stand-in's sleeve blocks at the ring (the model's own law): the hybrid prediction
    // sees contact and synchronization coming on some steps, not on every one.
    let switching = ctrl.stats().switching_horizons;
    assert!(
        switching > 0 && switching < ctrl.stats().steps,
        "{switching} switching horizons in {} steps",
        ctrl.stats().steps
    );
    let mut prev = 0;
    for (phase, end) in UPSHIFT_1_2.iter().zip(ends) {
        let end = end.unwrap_or_else(|| panic!("phase {} did not complete: {ends:?}", phase.phase));
        eprintln!("{:<16} {:5} ms", phase.phase, end - prev);
        prev = end;
    }
    let (_, trace_b) = upshift(&mut controller(&cfg), 3000);
    assert_eq!(trace_a, trace_b, "two runs differ");
}

/// A test clock whose advance per reading can be changed from outside.
struct SwitchClock {
    now: std::cell::Cell<u64>,
    step_ns: std::rc::Rc<std::cell::Cell<u64>>,
}

impl amt_core::Clock for SwitchClock {
    fn now_ns(&self) -> u64 {
        let t = self.now.get();
        self.now.set(t + self.step_ns.get());
        t
    }
}

#[test]
fn over_budget_solves_fall_back_to_the_shifted_plan_then_pd() {
    let mut cfg = config(Backend::Fast, Formulation::Condensed);
    cfg.mpc.time_budget_s = 1e-3;
    let step_ns = std::rc::Rc::new(std::cell::Cell::new(1));
    let clock = SwitchClock {
        now: std::cell::Cell::new(0),
        step_ns: step_ns.clone(),
    };
    let mut ctrl = MpcController::new(&cfg, &calibration(), Box::new(clock)).expect("mpc");
    let plant = plant_at(&cfg, 0.0, 0.0, 0.0);
    let sensors = plant.sensors();
    let input = ControlInput {
        sensors: &sensors,
        reference_m: [10e-3, 0.0, 0.0],
        target_gear: 0,
        dt_s: 1e-3,
    };
    // A fast clock: solved, plan applied.
    let u0 = ctrl.update(&input);
    assert_eq!(ctrl.stats().fallbacks, 0);
    let plan: Vec<[f64; 3]> = ctrl.plan().to_vec();
    assert_eq!(plan.len(), 20);
    assert_eq!(u0, plan[0]);
    // Now every reading advances 0.4 ms: each solve exceeds the 1 ms budget. The plan is
    // replayed shifted by one step per miss...
    step_ns.set(400_000);
    for (k, expected) in plan.iter().enumerate().skip(1) {
        let u = ctrl.update(&input);
        assert_eq!(u, *expected, "miss {k}: not the shifted plan");
    }
    assert_eq!(ctrl.stats().fallbacks_time_budget, 19);
    // ...and once it is used up the saturated PD law acts: 2400 V/m * 10 mm = 24 V.
    let u = ctrl.update(&input);
    assert!(
        (u[0] - 24.0).abs() < 1e-12 && u[1] == 0.0 && u[2] == 0.0,
        "PD fallback {u:?}"
    );
    let stats = ctrl.stats();
    assert_eq!((stats.steps, stats.solves, stats.fallbacks), (21, 21, 20));
    assert_eq!(stats.fallbacks_not_solved, 0);
    // A solver that cannot converge counts as "not solved".
    let mut cfg_cap = cfg.clone();
    cfg_cap.mpc.solver.max_iterations = 1;
    let mut capped = controller(&cfg_cap);
    capped.update(&input);
    assert_eq!(capped.stats().fallbacks_not_solved, 1);
}

#[test]
fn a_reading_that_is_not_a_number_gives_zero_volts_and_a_fresh_start_not_a_panic() {
    for backend in [Backend::Fast, Backend::Clarabel] {
        let cfg = config(backend, Formulation::Condensed);
        let mut ctrl = controller(&cfg);
        let mut plant = plant_at(&cfg, 2e-3, 0.0, 0.0);
        // A few healthy steps first: a plan and an observer estimate exist.
        run(&mut ctrl, &mut plant, [6e-3, 0.0, 0.0], 20);
        let before = ctrl.stats();
        for bad in [f64::NAN, f64::INFINITY] {
            let mut sensors = plant.sensors();
            sensors.position_m[2] = bad;
            let u = ctrl.update(&ControlInput {
                sensors: &sensors,
                reference_m: [6e-3, 0.0, 0.0],
                target_gear: plant.target_gear,
                dt_s: 1e-3,
            });
            assert_eq!(u, [0.0; 3], "{backend:?} {bad}");
        }
        let after = ctrl.stats();
        assert_eq!(after.fallbacks_not_solved, before.fallbacks_not_solved + 2);
        assert_eq!(after.solves, before.solves, "nothing was solved on it");
        // Valid readings again: it solves and moves the clutch on.
        let (pos, _, _) = run(&mut ctrl, &mut plant, [6e-3, 0.0, 0.0], 200);
        assert!(
            (pos[199][0] - 6e-3).abs() < 0.2e-3,
            "{backend:?}: {:?}",
            pos[199]
        );
    }
}

/// Told that the motors get 75 % of its commands (the TCU's derating), the MPC plans as it
/// does for a supply that reads 75 %: the same commands, bit for bit, and on a plant that
/// gets 75 % of them it reaches the reference.
#[test]
fn a_derated_mpc_plans_for_the_voltage_that_arrives() {
    let cfg = config(Backend::Fast, Formulation::Condensed);
    let reference_m = [8e-3, 0.0, 0.0];
    let run_with = |derated: bool| {
        let mut ctrl = controller(&cfg);
        if derated {
            ctrl.set_output_scale(0.75);
        }
        let mut plant = plant_at(&cfg, 0.0, 0.0, 0.0);
        let mut volts = Vec::new();
        for _ in 0..400 {
            let mut sensors = plant.sensors();
            let nominal = calibration().supply_voltage_v;
            sensors.supply_voltage_v = if derated { nominal } else { 0.75 * nominal };
            let u = ctrl.update(&ControlInput {
                sensors: &sensors,
                reference_m,
                target_gear: 0,
                dt_s: 1e-3,
            });
            plant.step(u.map(|v| 0.75 * v), 1e-3);
            volts.push(u);
        }
        (volts, plant.x[1])
    };
    let (derated, reached_m) = run_with(true);
    let (low_supply, _) = run_with(false);
    assert_eq!(derated, low_supply);
    assert!(
        (reached_m - reference_m[0]).abs() < 0.1e-3,
        "clutch at {reached_m} m"
    );
}
