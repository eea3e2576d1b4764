//! The initial condition is a true steady state: in 1st gear at 5 m/s with the clutch held
//! at its holding voltage and zero volts on select and shift, nothing drifts.

mod common;

use amt_core::ClutchConcept;
use common::{DT, run, volts};
use ipc_types::{CLUTCH, SELECT, SHIFT};
use plant_rt::{ClutchMode, InitialCondition, Plant, PlantParams, SpeedTrace, SyncPhase};

/// The plant in 1st at 5 m/s.
fn first_at_5(params: &PlantParams) -> Plant {
    Plant::new(
        params,
        &InitialCondition {
            gear: 1,
            vehicle_speed_mps: 5.0,
        },
        SpeedTrace::Constant(5.0),
    )
    .expect("plant")
}

#[test]
fn first_gear_at_5_mps_holds_with_the_normally_closed_clutch_unpowered() {
    // The default normally-closed clutch holds itself engaged: the holding voltage is 0,
    // and 0 V on every motor is a true steady state.
    let params = PlantParams::default_embedded();
    let mut plant = first_at_5(&params);
    assert_eq!(plant.holding_voltage_v(CLUTCH), 0.0);
    let start = plant.true_sensors();
    run(&mut plant, &volts([0.0; 3]), 5000, |p| {
        let s = p.state();
        assert_eq!(s.clutch.mode, ClutchMode::Stuck);
        assert!((s.vehicle.speed_mps - 5.0).abs() < 1e-6);
        assert_eq!(s.actuators[CLUTCH].position_m, start.position_m[CLUTCH]);
        assert_eq!(s.actuators[CLUTCH].motor.current_a, 0.0);
    });
}

#[test]
fn first_gear_at_5_mps_holds_with_the_clutch_holding_voltage() {
    let mut params = PlantParams::default_embedded();
    params.clutch.concept = ClutchConcept::NormallyOpen;
    // An ideal supply: a fixed voltage holds the normally-open clutch only without the
    // harness's sag (its 4 A of bus current lower the bus 0.16 V and the clamp force the
    // motor holds by 37 N, more than the 20 N linkage friction; a TCU's current loop makes
    // up for it, a fixed voltage cannot). The winding's heat over the 5 s (0.4 K, 0.16 %
    // of R, 7 N) stays below the friction.
    params.supply.harness_resistance_ohm = 0.0;
    let mut plant = first_at_5(&params);
    let hold = plant.holding_voltage_v(CLUTCH);
    // R k_mech (F_clamp + k_release x) / k_t = 0.36 * 3e-4 * (4000 + 150) / 0.076394 = 5.867 V.
    assert!((hold - 5.867).abs() < 0.01, "clutch holding voltage {hold}");
    assert_eq!(plant.holding_voltage_v(SELECT), 0.0);
    assert_eq!(plant.holding_voltage_v(SHIFT), 0.0);
    let start = plant.true_sensors();
    assert_eq!(start.engaged_gear, 1);
    run(&mut plant, &volts([hold, 0.0, 0.0]), 5000, |p| {
        let s = p.state();
        assert_eq!(s.clutch.mode, ClutchMode::Stuck);
        assert_eq!(s.sleeves[0].phase, SyncPhase::Engaged);
        assert!(
            (s.vehicle.speed_mps - 5.0).abs() < 1e-6,
            "speed {}",
            s.vehicle.speed_mps
        );
        for a in 0..3 {
            assert!(
                (s.actuators[a].position_m - start.position_m[a]).abs() < 1e-7,
                "actuator {a} drifted"
            );
        }
    });
    let end = plant.true_sensors();
    assert_eq!(end.engaged_gear, 1);
    assert!((end.engine_speed_rad_s - start.engine_speed_rad_s).abs() < 1e-4);
    assert!((plant.time_s() - 5000.0 * DT).abs() < 1e-9);
    assert_eq!(plant.state().counters.voltage_clamped, [0, 0, 0]);

    // Zero volts on the clutch instead: the clamp spring pushes it open (safe state). 0 V
    // shorts the armature, so back-EMF braking sets the pace: k^2 / (R k_mech^2) =
    // 1.8e5 N s/m against the cushion force 4000 u^2 (u = travel past the kiss point over
    // 6 mm) gives du/dt = -3.7 u^2 /s: after 4 s u = 0.06, 16 N of clamp, about 1 N m of
    // capacity left (and falling), far below any drive torque.
    run(&mut plant, &volts([0.0, 0.0, 0.0]), 4000, |_| {});
    let s = plant.state();
    let c = &params.clutch;
    assert!(
        s.actuators[CLUTCH].position_m < c.kiss_point_m + 0.6e-3,
        "clutch at {}",
        s.actuators[CLUTCH].position_m
    );
    assert!(
        s.clutch.capacity_n_m < 2.0,
        "residual capacity {}",
        s.clutch.capacity_n_m
    );
}

#[test]
fn the_tcu_sees_the_steady_state_through_its_sensors() {
    // In the same steady state, the measurements differ from the truth by at most their
    // resolution (encoders floor to a count, speeds round to their step) plus the noise,
    // and they are exactly the truth with `sensors.enabled = false`.
    let mut params = PlantParams::default_embedded();
    let initial = InitialCondition {
        gear: 1,
        vehicle_speed_mps: 5.0,
    };
    for enabled in [true, false] {
        params.sensors.enabled = enabled;
        let mut plant = Plant::new(&params, &initial, SpeedTrace::Constant(5.0)).expect("plant");
        let hold = plant.holding_voltage_v(CLUTCH);
        let quantum = plant_rt::SensorModel::new(
            &params.sensors,
            params.mechanism.to_array().map(|m| m.ratio_m_per_rad),
        )
        .expect("sensors")
        .position_quantum_m();
        run(&mut plant, &volts([hold, 0.0, 0.0]), 200, |p| {
            let (seen, truth) = (p.sensors(), p.true_sensors());
            if !enabled {
                assert_eq!(seen, truth);
                return;
            }
            for (a, q) in quantum.iter().enumerate() {
                let error = truth.position_m[a] - seen.position_m[a];
                assert!((0.0..*q).contains(&error), "actuator {a}: {error}");
            }
            // Six sigma of the 0.17 rad/s speed noise plus half a resolution step.
            assert!((seen.engine_speed_rad_s - truth.engine_speed_rad_s).abs() < 1.1);
            assert_eq!(seen.engaged_gear, truth.engaged_gear);
        });
    }
}
