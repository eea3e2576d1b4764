//! Vehicle: coast-down in neutral follows the road-load law.

mod common;

use common::{DT, plant_with, volts};
use plant_rt::{Pedals, PlantParams};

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
