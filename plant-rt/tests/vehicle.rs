//! Vehicle: coast-down in neutral follows the road-load law, on the flat and on a grade;
//! in gear on a grade the shafts carry the slope's force from the start.

mod common;

use common::{DT, plant_with, volts};
use plant_rt::driveline::STANDARD_GRAVITY_MPS2;
use plant_rt::{InitialCondition, Pedals, Plant, PlantParams, SpeedTrace};

#[test]
fn coast_down_in_neutral_follows_the_road_load_law() {
    let params = PlantParams::default_embedded();
    let v = &params.vehicle;
    let i_fd = params.gears.final_drive_ratio;
    // Everything that turns with the wheels, as an equivalent mass.
    let j_out = params.shafts.output_shaft_inertia_kg_m2
        + (v.mass_kg * v.wheel_radius_m.powi(2) + v.wheel_inertia_kg_m2) / (i_fd * i_fd);
    let m_eff = j_out * (i_fd / v.wheel_radius_m).powi(2);
    let decel = |speed: f64| {
        -(v.road_load_a_n
            + v.road_load_b_n_per_mps * speed
            + v.road_load_c_n_per_mps2 * speed * speed)
            / m_eff
    };

    let mut plant = plant_with(&params, 0, 25.0, Pedals::default());
    // Independent reference: RK4 on m_eff dv/dt = -(a + b v + c v^2), 1 ms steps.
    let mut reference = 25.0_f64;
    let mut stopped_at = None;
    for k in 1..=400_000 {
        plant.step(&volts([0.0; 3]), DT);
        if reference > 0.0 {
            let k1 = decel(reference);
            let k2 = decel(reference + 0.5 * DT * k1);
            let k3 = decel(reference + 0.5 * DT * k2);
            let k4 = decel(reference + DT * k3);
            reference = (reference + DT / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)).max(0.0);
        }
        let speed = plant.state().vehicle.speed_mps;
        if reference > 0.5 {
            assert!(
                (speed - reference).abs() < 1e-3 * reference,
                "t {} s: {speed} vs {reference}",
                k as f64 * DT
            );
        }
        if speed == 0.0 && stopped_at.is_none() {
            stopped_at = Some(k);
        }
        if stopped_at.is_some() {
            // Rolling resistance holds the car; it never rolls backwards.
            assert_eq!(speed, 0.0, "moving again at tick {k}");
        }
    }
    // The reference stops at about the same time.
    let plant_stop = stopped_at.expect("stopped") as f64 * DT;
    let mut v_ref = 25.0_f64;
    let mut t_ref = 0.0;
    while v_ref > 0.0 {
        v_ref += DT * decel(v_ref);
        t_ref += DT;
    }
    assert!(
        (plant_stop - t_ref).abs() < 0.01 * t_ref,
        "stopped at {plant_stop} s, reference {t_ref} s"
    );
    assert!(plant.state().vehicle.position_m > 500.0);
}

/// Everything that turns with the wheels, as an equivalent mass, kg.
fn equivalent_mass_kg(params: &PlantParams) -> f64 {
    let v = &params.vehicle;
    let i_fd = params.gears.final_drive_ratio;
    let j_out = params.shafts.output_shaft_inertia_kg_m2
        + (v.mass_kg * v.wheel_radius_m.powi(2) + v.wheel_inertia_kg_m2) / (i_fd * i_fd);
    j_out * (i_fd / v.wheel_radius_m).powi(2)
}

#[test]
fn coast_down_uphill_adds_the_slope_force_and_downhill_subtracts_it() {
    for grade in [8.0, -3.0] {
        let mut params = PlantParams::default_embedded();
        params.vehicle.road_grade_percent = grade;
        let v = params.vehicle.clone();
        let m_eff = equivalent_mass_kg(&params);
        // 8 %: 4.57 deg, sin = 0.0797, 1173 N on 1500 kg.
        let slope_n = v.mass_kg * STANDARD_GRAVITY_MPS2 * (grade / 100.0_f64).atan().sin();
        let accel = |speed: f64| {
            -(v.road_load_a_n
                + v.road_load_b_n_per_mps * speed
                + v.road_load_c_n_per_mps2 * speed * speed
                + slope_n)
                / m_eff
        };
        let mut plant = plant_with(&params, 0, 20.0, Pedals::default());
        let mut reference = 20.0_f64;
        for k in 1..=10_000 {
            plant.step(&volts([0.0; 3]), DT);
            let k1 = accel(reference);
            let k2 = accel(reference + 0.5 * DT * k1);
            let k3 = accel(reference + 0.5 * DT * k2);
            let k4 = accel(reference + DT * k3);
            reference += DT / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4);
            let speed = plant.state().vehicle.speed_mps;
            assert!(
                (speed - reference).abs() < 1e-3 * reference,
                "grade {grade} %, t {} s: {speed} vs {reference}",
                k as f64 * DT
            );
        }
    }
}

#[test]
fn in_gear_on_a_grade_the_shaft_carries_road_load_and_slope_from_the_start() {
    let mut params = PlantParams::default_embedded();
    params.vehicle.road_grade_percent = 8.0;
    let speed = 50.0 / 3.6;
    let plant = Plant::new(
        &params,
        &InitialCondition {
            gear: 3,
            vehicle_speed_mps: speed,
        },
        SpeedTrace::Constant(speed),
    )
    .expect("valid initial condition");
    let v = &params.vehicle;
    let road_n = v.road_load_a_n
        + v.road_load_b_n_per_mps * speed
        + v.road_load_c_n_per_mps2 * speed * speed;
    let slope_n = v.mass_kg * STANDARD_GRAVITY_MPS2 * 0.08_f64.atan().sin();
    let w_os_per_mps = params.gears.final_drive_ratio / v.wheel_radius_m;
    let expected_n_m = (road_n + slope_n) / w_os_per_mps;
    let torsion = plant.state().shafts.torsion_torque_n_m;
    assert!(
        (torsion - expected_n_m).abs() < 1e-9 * expected_n_m,
        "torsion {torsion} N m, expected {expected_n_m}"
    );
}
