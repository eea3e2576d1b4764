//! Closed-loop behaviour of the cascaded PID on a test-only PMDC actuator model
//! (motor with inductance, linear mechanism, load spring), 1 kHz controller.

mod common;

use common::{StepFigures, TestActuator, sensors_from, step_figures};
use ctrl_rt::config::{AntiWindupKind, CtrlConfig};
use ctrl_rt::pid::ActuatorCascade;
use ctrl_rt::{CascadedPid, ControlInput, Controller};
use ipc_types::{CLUTCH, SELECT, SHIFT};

const DT: f64 = 1.0e-3;
/// Clutch diaphragm spring as in mpc.toml: 4 kN clamp load at 10 mm.
const CLUTCH_SPRING_N_PER_M: f64 = 4.0e5;

fn config() -> CtrlConfig {
    CtrlConfig::default_embedded().expect("embedded config loads")
}

fn actuator_model(config: &CtrlConfig, index: usize) -> TestActuator {
    let motor = config.actuators.motors()[index];
    let mut model = TestActuator::from_calibration(&motor, config.actuators.supply_voltage_v);
    if index == CLUTCH {
        // Diaphragm spring from 0 and the released stop at 0, as in plant-rt.
        model.spring_n_per_m = CLUTCH_SPRING_N_PER_M;
        model.lower_stop_m = 0.0;
    }
    model
}

fn cascade(config: &CtrlConfig, index: usize) -> ActuatorCascade {
    ActuatorCascade::new(
        config.pid.actuators()[index],
        config.actuators.motors()[index],
        config.actuators.supply_voltage_v,
        config.pid.anti_windup(),
        config.pid.back_emf_feedforward,
    )
    .expect("valid gains")
}

struct Trace {
    times: Vec<f64>,
    positions: Vec<f64>,
    voltages: Vec<f64>,
}

/// Run one actuator's cascade against its model; `disturb(t, model)` may change the model.
fn run(
    pid: &mut ActuatorCascade,
    model: &mut TestActuator,
    reference_m: f64,
    duration_s: f64,
    mut disturb: impl FnMut(f64, &mut TestActuator),
) -> Trace {
    let steps = (duration_s / DT).round() as usize;
    let mut trace = Trace {
        times: Vec::with_capacity(steps),
        positions: Vec::with_capacity(steps),
        voltages: Vec::with_capacity(steps),
    };
    pid.prime(
        reference_m,
        model.position_m,
        model.speed_rad_s,
        model.current_a,
    );
    for k in 0..steps {
        let t = k as f64 * DT;
        disturb(t, model);
        let v = pid.update(
            reference_m,
            model.position_m,
            model.speed_rad_s,
            model.current_a,
            DT,
        );
        model.step(v, DT);
        trace.times.push(t + DT);
        trace.positions.push(model.position_m);
        trace.voltages.push(v);
    }
    trace
}

fn step_response(index: usize, start_m: f64, reference_m: f64) -> StepFigures {
    let config = config();
    let mut model = actuator_model(&config, index);
    model.settle_at(start_m);
    let mut pid = cascade(&config, index);
    let trace = run(&mut pid, &mut model, reference_m, 1.0, |_, _| {});
    let figures = step_figures(
        &trace.times,
        &trace.positions,
        &trace.voltages,
        start_m,
        reference_m,
        1.0e-4,
    );
    println!(
        "{} {:.1} -> {:.1} mm: settles (0.1 mm) in {:.3} s, overshoot {:.3} mm, final error {:.2e} m, max |V| {:.1}",
        ipc_types::ACTUATOR_NAMES[index],
        start_m * 1e3,
        reference_m * 1e3,
        figures.settling_time_s,
        figures.overshoot_m * 1e3,
        figures.final_error_m,
        figures.max_abs_voltage_v
    );
    figures
}

/// Stated bounds: a 9-10 mm step settles within 0.1 mm in under 0.35 s, overshoots by at
/// most 0.3 mm (3 %), ends within 5 um, and never commands more than the supply.
fn assert_good_step(figures: &StepFigures) {
    assert!(figures.settling_time_s < 0.35, "{figures:?}");
    assert!(figures.overshoot_m <= 0.3e-3, "{figures:?}");
    assert!(figures.final_error_m.abs() < 5.0e-6, "{figures:?}");
    assert!(figures.max_abs_voltage_v <= 24.0, "{figures:?}");
}

#[test]
fn clutch_engages_10mm_against_its_spring() {
    assert_good_step(&step_response(CLUTCH, 0.0, 0.010));
}

#[test]
fn clutch_opens_10mm_onto_its_stop() {
    assert_good_step(&step_response(CLUTCH, 0.010, 0.0));
}

#[test]
fn select_moves_9mm_to_the_next_gate() {
    assert_good_step(&step_response(SELECT, 0.0, 0.009));
}

#[test]
fn shift_moves_9_8mm_into_gear() {
    assert_good_step(&step_response(SHIFT, 0.0, 0.0098));
    assert_good_step(&step_response(SHIFT, 0.0, -0.0098));
}

#[test]
fn constant_load_torque_leaves_no_steady_state_error() {
    // Select actuator held at 9 mm; at t = 0.2 s a 0.2 N m load torque (65 % of the
    // current limit's torque) appears. The speed-loop integrator must take it up: the
    // position returns to the reference.
    let config = config();
    let mut model = actuator_model(&config, SELECT);
    model.settle_at(0.009);
    let mut pid = cascade(&config, SELECT);
    let trace = run(&mut pid, &mut model, 0.009, 1.5, |t, m| {
        m.load_torque_n_m = if t >= 0.2 { 0.2 } else { 0.0 };
    });
    let peak = trace
        .positions
        .iter()
        .map(|x| (x - 0.009).abs())
        .fold(0.0_f64, f64::max);
    let final_error = trace.positions.last().expect("trace") - 0.009;
    println!(
        "load step 0.2 N m: peak deviation {:.3} mm, final error {:.2e} m",
        peak * 1e3,
        final_error
    );
    // The load really disturbed the loop (so the test can fail) ...
    assert!(peak > 1.0e-5, "peak {peak}");
    // ... and the integral removed the error.
    assert!(final_error.abs() < 1.0e-6, "final error {final_error}");
    // Same with P-only speed control: a proportional cascade leaves an offset, so the
    // zero error above is the integral's doing.
    let mut p_only = config.clone();
    p_only.pid.select.speed.ki = 0.0;
    let mut pid = cascade(&p_only, SELECT);
    let mut model = actuator_model(&p_only, SELECT);
    model.settle_at(0.009);
    let trace = run(&mut pid, &mut model, 0.009, 1.5, |t, m| {
        m.load_torque_n_m = if t >= 0.2 { 0.2 } else { 0.0 };
    });
    let p_error = trace.positions.last().expect("trace") - 0.009;
    assert!(p_error.abs() > 1.0e-5, "P-only error {p_error}");
}

/// Hold the actuator against a stop for `blocked_s` while the reference is beyond it, then
/// remove the stop: returns the overshoot past the reference, m.
fn overshoot_after_blocking(anti_windup: AntiWindupKind, blocked_s: f64) -> f64 {
    let mut config = config();
    config.pid.anti_windup = anti_windup;
    let mut model = actuator_model(&config, SHIFT);
    model.settle_at(0.0);
    model.upper_stop_m = 0.003; // blocked like a sleeve at the synchronizer ring
    let mut pid = cascade(&config, SHIFT);
    let trace = run(&mut pid, &mut model, 0.0098, blocked_s + 1.0, |t, m| {
        if t >= blocked_s {
            m.upper_stop_m = f64::INFINITY;
        }
    });
    let overshoot = trace
        .positions
        .iter()
        .map(|x| x - 0.0098)
        .fold(0.0_f64, f64::max);
    let max_v = trace.voltages.iter().fold(0.0_f64, |m, v| m.max(v.abs()));
    assert!(max_v <= 24.0);
    overshoot
}

#[test]
fn anti_windup_limits_overshoot_after_long_saturation() {
    let conditional = overshoot_after_blocking(AntiWindupKind::Conditional, 0.5);
    let back_calc = overshoot_after_blocking(AntiWindupKind::BackCalculation, 0.5);
    let windup = overshoot_after_blocking(AntiWindupKind::Off, 0.5);
    println!(
        "overshoot after 0.5 s blocked at 3 mm: conditional {:.3} mm, back-calculation {:.3} mm, none {:.3} mm",
        conditional * 1e3,
        back_calc * 1e3,
        windup * 1e3
    );
    assert!(conditional < 0.3e-3, "conditional {conditional}");
    assert!(back_calc < 0.3e-3, "back-calculation {back_calc}");
    assert!(windup > 3.0 * conditional.max(1.0e-4), "windup {windup}");
}

#[test]
fn voltage_never_exceeds_the_supply_through_the_controller_seam() {
    // All three actuators step at once through the Controller trait, with aggressive gains
    // (10x) so every loop saturates, and a non-finite measurement on one step.
    let mut config = config();
    for a in [
        &mut config.pid.clutch,
        &mut config.pid.select,
        &mut config.pid.shift,
    ] {
        a.position.kp *= 10.0;
        a.speed.kp *= 10.0;
    }
    let mut pid = CascadedPid::new(&config).expect("pid");
    assert_eq!(pid.kind(), ctrl_rt::ControllerKind::Pid);
    let mut models = [0, 1, 2].map(|i| actuator_model(&config, i));
    models[CLUTCH].settle_at(0.0);
    let reference = [0.010, 0.018, -0.0098];
    let mut max_v = 0.0_f64;
    for k in 0..1500 {
        let mut sensors = sensors_from(&models);
        if k == 700 {
            sensors.motor_current_a[SHIFT] = f64::NAN;
        }
        let v = pid.update(&ControlInput {
            sensors: &sensors,
            reference_m: reference,
            target_gear: 0,
            dt_s: DT,
        });
        for (model, &v) in models.iter_mut().zip(&v) {
            assert!(v.is_finite());
            max_v = max_v.max(v.abs());
            model.step(v, DT);
        }
    }
    assert!(max_v <= 24.0, "max |V| {max_v}");
    assert!(
        max_v > 23.9,
        "the loops should have saturated (max |V| {max_v})"
    );
    for (model, r) in models.iter().zip(reference) {
        assert!(
            (model.position_m - r).abs() < 1.0e-4,
            "{} vs {r}",
            model.position_m
        );
    }
}

#[test]
fn bumpless_start_holds_a_loaded_clutch() {
    // The controller takes over a clutch held engaged against its 4 kN spring (15.7 A).
    // With the bumpless start the position barely moves; a cold start (zero integrators)
    // lets the spring push the clutch open first.
    let config = config();
    let deviation = |prime: bool| {
        let mut model = actuator_model(&config, CLUTCH);
        model.settle_at(0.010);
        let mut pid = cascade(&config, CLUTCH);
        if prime {
            pid.prime(0.010, model.position_m, model.speed_rad_s, model.current_a);
        }
        let mut worst = 0.0_f64;
        for _ in 0..300 {
            let v = pid.update(
                0.010,
                model.position_m,
                model.speed_rad_s,
                model.current_a,
                DT,
            );
            model.step(v, DT);
            worst = worst.max((model.position_m - 0.010).abs());
        }
        worst
    };
    let primed = deviation(true);
    let cold = deviation(false);
    println!(
        "hold at 10 mm: primed max deviation {:.4} mm, cold {:.4} mm",
        primed * 1e3,
        cold * 1e3
    );
    assert!(primed < 1.0e-5, "primed {primed}");
    assert!(cold > 10.0 * primed.max(1.0e-7), "cold {cold}");
}

#[test]
fn reset_forgets_state_and_restarts_bumplessly() {
    let config = config();
    let mut pid = CascadedPid::new(&config).expect("pid");
    let mut models = [0, 1, 2].map(|i| actuator_model(&config, i));
    models[CLUTCH].settle_at(0.010);
    let reference = [0.010, 0.0, 0.0];
    let run = |pid: &mut CascadedPid, models: &mut [TestActuator; 3], steps: usize| {
        let mut worst = 0.0_f64;
        for _ in 0..steps {
            let sensors = sensors_from(models);
            let v = pid.update(&ControlInput {
                sensors: &sensors,
                reference_m: reference,
                target_gear: 0,
                dt_s: DT,
            });
            for (m, v) in models.iter_mut().zip(v) {
                m.step(v, DT);
            }
            worst = worst.max((models[CLUTCH].position_m - 0.010).abs());
        }
        worst
    };
    let before = run(&mut pid, &mut models, 200);
    pid.reset();
    let after = run(&mut pid, &mut models, 200);
    assert!(before < 1.0e-5 && after < 1.0e-5, "{before} {after}");
}
