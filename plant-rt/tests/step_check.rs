//! `PlantParams::check_step`: the explicit parts of the integrator are checked against the
//! plant tick. The default passes at the rates the runners use; a stiff spring, a light
//! motor or a heavy drag that the integrator cannot step is refused with its key and the
//! tick, and such a refused configuration really does blow up when stepped.

mod common;

use amt_core::config::Document;
use common::{plant_with, volts};
use ipc_types::CLUTCH;
use plant_rt::{MotorState, Pedals, Plant, PlantError, PlantParams};

fn unstable_keys(err: PlantError) -> (Vec<String>, f64) {
    match err {
        PlantError::UnstableStep { keys, dt_s, .. } => (keys, dt_s),
        other => panic!("expected UnstableStep, got {other:?}"),
    }
}

#[test]
fn default_plant_passes_at_the_runner_rates() {
    let p = PlantParams::default_embedded();
    for rate_hz in [100.0, 200.0, 500.0, 1000.0, 2000.0, 10_000.0] {
        p.check_step(1.0 / rate_hz)
            .unwrap_or_else(|e| panic!("{rate_hz} Hz: {e}"));
    }
    // One 1 ms sub-step per tick is not: the explicit torsion damping (C / J = 1600 /s in
    // top gear with the clutch open) needs h < 1.2 ms, and the margin asks for half.
    let mut coarse = p.clone();
    coarse.integrator.max_substep_s = 1e-3;
    let (keys, _) = unstable_keys(coarse.check_step(1e-3).expect_err("1 ms sub-step"));
    assert_eq!(keys[0], "shafts.torsion_damping_n_m_s_per_rad");
    // The lossless test mode too (its modes sit on the unit circle).
    let mut lossless = p;
    lossless.integrator.dissipation = false;
    lossless.check_step(1e-3).expect("lossless");
}

#[test]
fn invalid_tick_is_refused() {
    let p = PlantParams::default_embedded();
    for dt in [0.0, -1e-3, f64::NAN, f64::INFINITY, 2.0] {
        let err = p.check_step(dt).expect_err("bad dt");
        assert!(matches!(err, PlantError::InvalidStep(_)), "{err:?}");
    }
}

#[test]
fn stiff_torsion_spring_is_refused_at_1_khz_with_its_key() {
    let mut p = PlantParams::default_embedded();
    // In range (1e7 is the documented maximum) but omega_n = sqrt(K / J) = 4e4 rad/s on the
    // input shaft in top gear: h omega = 4 at the 0.1 ms sub-step.
    p.shafts.torsion_stiffness_n_m_per_rad = 1e7;
    p.validate().expect("in range");
    let err = p.check_step(1e-3).expect_err("stiff spring accepted");
    let message = err.to_string();
    let (keys, dt) = unstable_keys(err);
    assert_eq!(keys[0], "shafts.torsion_stiffness_n_m_per_rad", "{message}");
    assert!(keys.iter().any(|k| k == "integrator.max_substep_s"));
    assert_eq!(dt, 1e-3);
    assert!(
        message.starts_with("shafts.torsion_stiffness_n_m_per_rad, "),
        "{message}"
    );
    assert!(message.contains("dt = 0.001 s"), "{message}");
    // A finer sub-step makes the same spring steppable.
    p.integrator.max_substep_s = 1e-5;
    p.check_step(1e-3).expect("fine sub-step");
}

#[test]
fn each_unstable_mode_is_named() {
    type Tweak = fn(&mut PlantParams);
    let cases: [(Tweak, &str); 4] = [
        (
            |p| p.shafts.torsion_damping_n_m_s_per_rad = 1e4,
            "shafts.torsion_damping_n_m_s_per_rad",
        ),
        (
            |p| p.contact.stiffness_n_per_m = 1e10,
            "contact.stiffness_n_per_m",
        ),
        (
            |p| {
                p.motor.clutch.inductance_h = 1e-6;
                p.motor.clutch.resistance_ohm = 1e-3;
                p.motor.clutch.rotor_inertia_kg_m2 = 1e-7;
                p.mechanism.clutch.moving_mass_kg = 0.0;
            },
            "motor.clutch.torque_constant_n_m_per_a",
        ),
        (
            |p| {
                p.shafts.engine_side_damping_n_m_s_per_rad = 100.0;
                p.shafts.engine_side_inertia_kg_m2 = 1e-5;
            },
            "shafts.engine_side_damping_n_m_s_per_rad",
        ),
    ];
    for (tweak, key) in cases {
        let mut p = PlantParams::default_embedded();
        tweak(&mut p);
        p.validate().expect("in range");
        let err = p.check_step(1e-3).expect_err(key);
        let message = err.to_string();
        let (keys, _) = unstable_keys(err);
        assert_eq!(keys[0], key, "{message}");
    }
}

/// The clutch released (actuator at its stop, no current): the torsion spring then sees
/// only the input shaft, its lightest load.
fn open_clutch(mut plant: Plant) -> Plant {
    let clutch = &mut plant.state_mut().actuators[CLUTCH];
    clutch.position_m = 0.0;
    clutch.motor = MotorState::default();
    plant
}

#[test]
fn a_refused_configuration_really_diverges() {
    // The check is not just conservative: the stiff spring it refuses blows up in top gear
    // with the clutch open.
    let mut p = PlantParams::default_embedded();
    p.shafts.torsion_stiffness_n_m_per_rad = 1e7;
    assert!(p.check_step(1e-3).is_err());
    let mut plant = open_clutch(plant_with(&p, 5, 20.0, Pedals::default()));
    let mut peak: f64 = 0.0;
    for _ in 0..200 {
        plant.step(&volts([0.0; 3]), 1e-3);
        let t = plant.state().shafts.torsion_torque_n_m.abs();
        peak = if t.is_finite() {
            peak.max(t)
        } else {
            f64::INFINITY
        };
    }
    // The steady road load is ~ 37 N m in the torsion; a diverging mode passes 1e6.
    assert!(peak > 1e6, "peak torsion {peak}");
    // With the default spring the same run stays near the road load.
    let p = PlantParams::default_embedded();
    let mut plant = open_clutch(plant_with(&p, 5, 20.0, Pedals::default()));
    for _ in 0..200 {
        plant.step(&volts([0.0; 3]), 1e-3);
        assert!(plant.state().shafts.torsion_torque_n_m.abs() < 1e3);
    }
}
