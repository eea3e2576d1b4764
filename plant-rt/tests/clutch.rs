//! Dry clutch stick-slip: sticks below the static capacity, slips above it with the kinetic
//! torque, and locks again when the speeds meet.

mod common;

use common::{DT, plant_with, volts};
use ipc_types::CLUTCH;
use plant_rt::{ClutchMode, DriverMode, Pedals, PlantParams};

#[test]
fn sticks_below_static_limit_slips_above_and_relocks() {
    let mut params = PlantParams::default_embedded();
    // A stiff, well-damped driveline (zeta ~0.6) keeps the shuffle mode from overshooting
    // the clutch torque, so the test sees the clutch law rather than driveline windup.
    params.shafts.torsion_stiffness_n_m_per_rad = 1.0e5;
    params.shafts.torsion_damping_n_m_s_per_rad = 500.0;
    // Car parked in 1st with the brake fully on (the output cannot turn), clutch held
    // partly closed 1.5 mm past the kiss point: F_N = 4000 (1.5 / 6)^2 = 250 N, static
    // capacity 17.5 N m, kinetic 15 N m.
    let mut plant = plant_with(
        &params,
        1,
        0.0,
        Pedals {
            accel: 0.0,
            brake: 1.0,
        },
    );
    // 1.5 mm past the kiss point: a light clamp on the cushion spring.
    let c = &params.clutch;
    let springs = c.characteristic().expect("default clutch");
    let x_cl = c.kiss_point_m + 0.0015;
    let normal = springs.clamp_force_n(x_cl);
    let static_cap = c.mu_static * c.faces * normal * c.mean_radius_m;
    let kinetic = c.mu_kinetic * c.faces * normal * c.mean_radius_m;
    {
        let k_mech = params.mechanism.clutch.ratio_m_per_rad;
        let s = plant.state_mut();
        s.actuators[CLUTCH].position_m = x_cl;
        s.actuators[CLUTCH].motor.current_a =
            k_mech * springs.actuator_force_n(x_cl) / params.motor.clutch.torque_constant_n_m_per_a;
    }
    let hold = volts([plant.holding_voltage_v(CLUTCH), 0.0, 0.0]);
    // At standstill the torque source is the e-motor alone: T_in = pedal * 100 N m.
    let t_max = params.powertrain.emotor_peak_torque_n_m;

    // 1) Ramp to 80 % of the static capacity: stuck, nothing turns, the clutch carries T_in.
    let pedal_low = 0.8 * static_cap / t_max;
    for k in 0..1500 {
        let ramp = (k as f64 / 1000.0).min(1.0);
        plant.set_driver_mode(DriverMode::Fixed(Pedals {
            accel: ramp * pedal_low,
            brake: 1.0,
        }));
        plant.step(&hold, DT);
        let s = plant.state();
        assert_eq!(s.clutch.mode, ClutchMode::Stuck);
        assert!(
            s.clutch.slip_rad_s.abs() < 1e-9,
            "slip {}",
            s.clutch.slip_rad_s
        );
        assert!(s.clutch.torque_n_m.abs() <= static_cap);
    }
    let s = plant.state();
    assert!(
        (s.clutch.torque_n_m - 0.8 * static_cap).abs() < 0.5,
        "carried {}",
        s.clutch.torque_n_m
    );
    assert!(
        s.shafts.engine_rad_s.abs() < 0.05,
        "engine creeps {}",
        s.shafts.engine_rad_s
    );

    // 2) 100 N m > 84 N m: breaks away, transmits the kinetic torque, the engine side
    //    accelerates at (T_in - T_kinetic - B_i w) / J_i.
    plant.set_driver_mode(DriverMode::Fixed(Pedals {
        accel: 1.0,
        brake: 1.0,
    }));
    let mut slipping_ticks = 0;
    let mut previous = plant.state().shafts.engine_rad_s;
    for _ in 0..40 {
        plant.step(&hold, DT);
        let s = plant.state();
        if s.clutch.mode == ClutchMode::Slipping {
            slipping_ticks += 1;
            assert!(
                (s.clutch.torque_n_m - kinetic).abs() < 1e-9 * kinetic,
                "slip torque {}",
                s.clutch.torque_n_m
            );
            let w = s.shafts.engine_rad_s;
            let expect = (t_max - kinetic - params.shafts.engine_side_damping_n_m_s_per_rad * w)
                / params.shafts.engine_side_inertia_kg_m2;
            let measured = (w - previous) / DT;
            if slipping_ticks > 2 {
                assert!(
                    (measured - expect).abs() < 0.01 * expect,
                    "accel {measured} vs {expect}"
                );
            }
        }
        previous = s.shafts.engine_rad_s;
    }
    assert!(slipping_ticks >= 38, "slipped only {slipping_ticks} ticks");
    let w_peak = plant.state().shafts.engine_rad_s;
    assert!(
        w_peak > 5.0 && w_peak < 0.9 * params.powertrain.engine_idle_rad_s,
        "engine {w_peak}"
    );

    // 3) Pedal off: the kinetic torque brakes the engine side until the speeds meet, then
    //    the clutch locks and stays locked (no chatter).
    plant.set_driver_mode(DriverMode::Fixed(Pedals {
        accel: 0.0,
        brake: 1.0,
    }));
    let mut locked_at = None;
    for k in 0..500 {
        plant.step(&hold, DT);
        let s = plant.state();
        match (locked_at, s.clutch.mode) {
            (None, ClutchMode::Stuck) => locked_at = Some(k),
            (None, mode) => assert_eq!(mode, ClutchMode::Slipping),
            (Some(_), mode) => {
                assert_eq!(mode, ClutchMode::Stuck, "tick {k}: unlocked again");
                assert!(s.clutch.slip_rad_s.abs() < 1e-9);
            }
        }
    }
    // Deceleration ~ T_kinetic / J_i = 480 rad/s^2: lock after roughly w_peak / 480 s.
    let lock_s = locked_at.expect("relocked") as f64 * DT;
    let expect_s = w_peak * params.shafts.engine_side_inertia_kg_m2 / kinetic;
    assert!(
        (lock_s - expect_s).abs() < 0.2 * expect_s + 2.0 * DT,
        "locked after {lock_s} s, expected ~{expect_s}"
    );
}

#[test]
fn torque_capacity_starts_at_the_kiss_point_and_rises_with_the_cushion_spring() {
    // Held at each travel with its holding voltage, the clutch's kinetic capacity is
    // mu n R F_N(x): nothing up to the kiss point, then F u^n along the cushion spring.
    let params = PlantParams::default_embedded();
    let c = &params.clutch;
    let springs = c.characteristic().expect("default clutch");
    let span = c.engaged_position_m - c.kiss_point_m;
    let mut previous = 0.0;
    for travel in [0.5e-3, 2e-3, 3.9e-3, 4.6e-3, 5.5e-3, 7e-3, 8.5e-3, 10e-3] {
        let mut plant = plant_with(&params, 1, 0.0, Pedals::default());
        {
            let k_mech = params.mechanism.clutch.ratio_m_per_rad;
            let s = plant.state_mut();
            s.actuators[CLUTCH].position_m = travel;
            s.actuators[CLUTCH].motor.current_a = k_mech * springs.actuator_force_n(travel)
                / params.motor.clutch.torque_constant_n_m_per_a;
        }
        let hold = volts([plant.holding_voltage_v(CLUTCH), 0.0, 0.0]);
        plant.step(&hold, DT);
        let s = plant.state();
        let u = ((travel - c.kiss_point_m) / span).max(0.0);
        let expected_n = c.clamp_force_n * u.powf(c.cushion_exponent);
        assert!(
            (s.clutch.normal_force_n - expected_n).abs() <= 1e-3 * c.clamp_force_n,
            "{travel} m: clamp {} N, expected {expected_n} N",
            s.clutch.normal_force_n
        );
        if travel < c.kiss_point_m {
            assert_eq!(s.clutch.mode, ClutchMode::Open);
            assert_eq!(s.clutch.capacity_n_m, 0.0);
        } else {
            assert!(
                s.clutch.capacity_n_m > previous,
                "{travel} m: capacity rises"
            );
        }
        previous = s.clutch.capacity_n_m;
    }
    // Progressive: the first 1.5 mm past the kiss point give 1/16 of the full clamp.
    let quarter = springs.clamp_force_n(c.kiss_point_m + 0.25 * span);
    assert!((quarter - c.clamp_force_n / 16.0).abs() < 1e-9);
}
