//! The TCU carries its own calibration (it never reads the plant's files), so nothing but
//! this test keeps the two in step: the default controller calibration (the actuators both
//! controllers use, the lookup table) and the MPC's own model must describe the default
//! plant.

use ctrl_rt::CtrlConfig;
use plant_rt::PlantParams;

fn close(a: f64, b: f64, rel: f64) -> bool {
    (a - b).abs() <= rel * a.abs().max(b.abs()).max(1e-12)
}

#[test]
fn actuator_calibration_matches_the_plant() {
    let plant = PlantParams::default_embedded();
    let ctrl = CtrlConfig::default_embedded().expect("embedded controller config");
    let cal = &ctrl.actuators;
    assert!(close(cal.supply_voltage_v, plant.supply.voltage_v, 1e-12));
    let plant_motors = [&plant.motor.clutch, &plant.motor.select, &plant.motor.shift];
    let plant_mechs = [
        &plant.mechanism.clutch,
        &plant.mechanism.select,
        &plant.mechanism.shift,
    ];
    for (a, c) in cal.motors().iter().enumerate() {
        let name = ipc_types::ACTUATOR_NAMES[a];
        let (m, mech) = (plant_motors[a], plant_mechs[a]);
        assert!(close(c.resistance_ohm, m.resistance_ohm, 1e-9), "{name} R");
        assert!(close(c.inductance_h, m.inductance_h, 1e-9), "{name} L");
        assert!(
            close(c.back_emf_v_per_rad_s, m.torque_constant_n_m_per_a, 1e-6),
            "{name} k"
        );
        assert!(
            close(c.mechanism_m_per_rad, mech.ratio_m_per_rad, 1e-9),
            "{name} k_mech"
        );
        // The controller neglects the reflected mechanism mass m k_mech^2 (< 0.5 % of J).
        let reflected = m.rotor_inertia_kg_m2 + mech.moving_mass_kg * mech.ratio_m_per_rad.powi(2);
        assert!(close(c.inertia_kg_m2, reflected, 5e-3), "{name} J");
    }
}

#[test]
fn gear_lookup_table_matches_the_plant_geometry() {
    let plant = PlantParams::default_embedded();
    let ctrl = CtrlConfig::default_embedded().expect("embedded controller config");
    let lookup = &ctrl.lookup;
    assert!(close(
        lookup.clutch_engaged_m,
        plant.clutch.engaged_position_m,
        1e-9
    ));
    // "Disengaged" carries no clamp force: below the kiss point.
    assert!(lookup.clutch_disengaged_m < plant.clutch.kiss_point_m);
    assert_eq!(
        lookup.clutch_disengaged_m,
        plant.mechanism.clutch.stop_min_m
    );
    // The TCU's clutch characteristic, synchronizer approach and engine inertia are the
    // plant's.
    let engage = &ctrl.sequencer.engage;
    let pc = &plant.clutch;
    assert!(close(engage.kiss_point_m, pc.kiss_point_m, 1e-9));
    assert!(close(engage.cushion_exponent, pc.cushion_exponent, 1e-9));
    assert!(close(
        engage.engaged_torque_n_m,
        pc.mu_kinetic * pc.faces * pc.mean_radius_m * pc.clamp_force_n,
        1e-9
    ));
    assert!(close(
        engage.engine_inertia_kg_m2,
        plant.shafts.engine_side_inertia_kg_m2,
        1e-9
    ));
    let approach = &ctrl.sequencer.approach;
    assert!(close(
        approach.ring_contact_m,
        plant.synchronizer.ring_contact_m,
        1e-9
    ));
    assert!(close(
        approach.linkage_stiffness_n_per_m,
        plant.synchronizer.linkage_stiffness_n_per_m,
        1e-9
    ));
    assert_eq!(lookup.shift_neutral_m, 0.0);
    for gear in 1..=5 {
        let entry = lookup
            .gear(gear)
            .unwrap_or_else(|| panic!("gear {gear} missing"));
        let sleeve_plus = plant.gears.sleeve_plus_gear.iter().position(|&g| g == gear);
        let sleeve_minus = plant
            .gears
            .sleeve_minus_gear
            .iter()
            .position(|&g| g == gear);
        let (sleeve, sign) = match (sleeve_plus, sleeve_minus) {
            (Some(s), None) => (s, 1.0),
            (None, Some(s)) => (s, -1.0),
            other => panic!("gear {gear} is on {other:?} in the plant"),
        };
        assert!(
            close(entry.select_m, plant.select.gate_positions_m[sleeve], 1e-9)
                || (entry.select_m - plant.select.gate_positions_m[sleeve]).abs() < 1e-9,
            "gear {gear}: select {} vs gate {}",
            entry.select_m,
            plant.select.gate_positions_m[sleeve]
        );
        let want = sign * plant.synchronizer.gear_position_m;
        assert!(
            (entry.shift_m - want).abs() < 1e-9,
            "gear {gear}: shift {} vs plant {want}",
            entry.shift_m
        );
        assert!(
            close(entry.ratio, plant.gears.ratios[gear as usize - 1], 1e-9),
            "gear {gear} ratio"
        );
        // The shift reference lies between full dog engagement and the end stop.
        assert!(entry.shift_m.abs() >= plant.synchronizer.engaged_m);
        assert!(entry.shift_m.abs() < plant.synchronizer.end_stop_m);
    }
}

#[test]
fn mpc_control_model_matches_the_plant() {
    let plant = PlantParams::default_embedded();
    let cfg = amt_mpc::MpcConfig::default_embedded().expect("embedded MPC config");
    let model = &cfg.model;
    // The motors are the TCU's calibration (checked above); the limits are the MPC's own.
    let plant_motors = [&plant.motor.clutch, &plant.motor.select, &plant.motor.shift];
    for (a, (limit, pm)) in cfg.limits.motors().iter().zip(plant_motors).enumerate() {
        let name = ipc_types::ACTUATOR_NAMES[a];
        // The torque limit must be reachable: below the stall torque k V / R.
        let stall = pm.torque_constant_n_m_per_a * plant.supply.voltage_v / pm.resistance_ohm;
        assert!(
            limit.motor_torque_n_m > 0.0 && limit.motor_torque_n_m < stall,
            "{name} torque limit"
        );
    }
    // The nominal linkage friction the model feeds forward is the plant's.
    assert!(close(
        model.friction.select_n,
        plant.mechanism.select.coulomb_friction_n,
        1e-9
    ));
    assert!(close(
        model.friction.shift_n,
        plant.mechanism.shift.coulomb_friction_n,
        1e-9
    ));
    let c = &model.clutch;
    let pc = &plant.clutch;
    assert!(close(c.kiss_point_m, pc.kiss_point_m, 1e-9));
    assert!(close(c.clamp_force_n, pc.clamp_force_n, 1e-9));
    assert!(close(c.engaged_position_m, pc.engaged_position_m, 1e-9));
    assert!(close(c.cushion_exponent, pc.cushion_exponent, 1e-9));
    assert!(close(
        c.release_spring_n_per_m,
        pc.release_spring_n_per_m,
        1e-9
    ));
    // The model's characteristic is the plant's, point by point: the clamp force between
    // kiss point and engaged position (beyond it the concepts differ and the model's is
    // the normally-open one's), and the load on the actuator: normally closed the fitted
    // polynomial within 4.5 N of the plant's springs (its fit error, stated in mpc.toml),
    // normally open exactly.
    assert_eq!(c.concept, pc.concept);
    let springs = pc.characteristic().expect("default clutch");
    for k in 0..=100 {
        let x = f64::from(k) * 1e-4;
        assert!(
            close(c.clamp_force(x).0, springs.clamp_force_n(x), 1e-9),
            "{x} m"
        );
        let (model_n, plant_n) = (c.actuator_load(x).0, springs.actuator_force_n(x));
        assert!(
            (model_n - plant_n).abs() < 4.5,
            "{x} m: load {model_n} N, plant {plant_n} N"
        );
    }
    let mut open_plant = plant.clone();
    open_plant.clutch.concept = amt_core::ClutchConcept::NormallyOpen;
    let open_springs = open_plant.clutch.characteristic().expect("normally open");
    let mut open_model = *c;
    open_model.concept = amt_core::ClutchConcept::NormallyOpen;
    for k in 0..=120 {
        let x = f64::from(k) * 1e-4;
        assert!(
            close(
                open_model.actuator_load(x).0,
                open_springs.actuator_force_n(x),
                1e-9
            ),
            "{x} m"
        );
    }
    assert!(close(
        c.kinetic_friction_coefficient,
        plant.clutch.mu_kinetic,
        1e-9
    ));
    assert!(close(
        f64::from(c.friction_faces),
        plant.clutch.faces,
        1e-12
    ));
    assert!(close(c.mean_radius_m, plant.clutch.mean_radius_m, 1e-9));
    let d = &model.driveline;
    assert_eq!(d.gear_ratios, plant.gears.ratios.to_vec());
    assert!(close(
        d.final_drive_ratio,
        plant.gears.final_drive_ratio,
        1e-12
    ));
    assert!(close(d.wheel_radius_m, plant.vehicle.wheel_radius_m, 1e-12));
    assert!(close(
        d.input_shaft_inertia_kg_m2,
        plant.shafts.input_shaft_inertia_kg_m2,
        1e-9
    ));
    // J_os carries the car and wheels referred to the output shaft: (m r^2 + J_w) / i_fd^2.
    let v = &plant.vehicle;
    let referred = plant.shafts.output_shaft_inertia_kg_m2
        + (v.mass_kg * v.wheel_radius_m.powi(2) + v.wheel_inertia_kg_m2)
            / plant.gears.final_drive_ratio.powi(2);
    assert!(
        close(d.output_shaft_inertia_kg_m2, referred, 1e-2),
        "{referred}"
    );
    assert!(close(d.road_load_f0_n, plant.vehicle.road_load_a_n, 1e-12));
    assert!(close(
        d.road_load_f1_n_per_mps,
        plant.vehicle.road_load_b_n_per_mps,
        1e-12
    ));
    // The synchronizer window is the plant's ring-contact .. dog-contact travel.
    let s = &model.synchronizer;
    assert!(close(
        s.contact_start_m,
        plant.synchronizer.ring_contact_m,
        1e-9
    ));
    assert!(close(
        s.contact_end_m,
        plant.synchronizer.dog_contact_m,
        1e-9
    ));
}
