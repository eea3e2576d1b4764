//! The input shaft's oil drag in the plant: with the clutch open and every sleeve in
//! neutral nothing else acts on the input shaft, so it spins down as the drag law says,
//! `J dw/dt = -T_ref (w / w_ref)^n`, whose solution is
//! `w(t)^(1-n) = w0^(1-n) - (1-n) T_ref t / (J w_ref^n)` until it stops at
//! `t_stop = w0^(1-n) J w_ref^n / ((1-n) T_ref)`, and stays stopped.

mod common;

use common::{DT, plant_with, volts};
use ipc_types::CLUTCH;
use plant_rt::drag::OilDrag;
use plant_rt::{Pedals, PlantParams};

/// The analytic spin-down of `params`' input shaft from `w0`: `(speed at t, stop time)`.
fn analytic(params: &PlantParams, w0: f64) -> (impl Fn(f64) -> f64, f64) {
    let d = OilDrag::new(&params.drag);
    let n = d.speed_exponent();
    let j = params.shafts.input_shaft_inertia_kg_m2;
    let c = d.torque_at_reference_n_m() / (j * params.drag.reference_speed_rad_s.powf(n));
    let stop = w0.powf(1.0 - n) / ((1.0 - n) * c);
    let speed = move |t: f64| {
        (w0.powf(1.0 - n) - (1.0 - n) * c * t)
            .max(0.0)
            .powf(1.0 / (1.0 - n))
    };
    (speed, stop)
}

#[test]
fn the_open_input_shaft_spins_down_as_the_drag_law_says_warm_and_cold() {
    for oil_c in [80.0, 20.0, -10.0] {
        let mut params = PlantParams::default_embedded();
        params.drag.oil_temperature_c = oil_c;
        let mut plant = plant_with(&params, 0, 5.0, Pedals::default());
        let w0 = 300.0;
        {
            let s = plant.state_mut();
            s.actuators[CLUTCH].position_m = 0.0;
            s.actuators[CLUTCH].motor.current_a = 0.0;
            s.shafts.input_rad_s = w0;
        }
        let (speed, stop) = analytic(&params, w0);
        eprintln!("{oil_c} degC: stops after {stop:.3} s");
        // The colder the oil, the sooner it stops: a warm shaft runs for seconds.
        let ticks = (1.2 * stop / DT).ceil() as usize;
        let mut worst = 0.0_f64;
        for k in 1..=ticks {
            plant.step(&volts([0.0, 0.0, 0.0]), DT);
            let t = k as f64 * DT;
            let w = plant.state().shafts.input_rad_s;
            assert!(w >= 0.0, "{oil_c} degC, {t} s: reversed to {w}");
            // Compared in w^(1-n), which falls linearly in time: an error of 1e-3 of its
            // start value is a time error of 1e-3 t_stop (a relative error in w itself
            // would blow up as w -> 0).
            let n = OilDrag::new(&params.drag).speed_exponent();
            let err = (w.powf(1.0 - n) - speed(t).powf(1.0 - n)).abs() / w0.powf(1.0 - n);
            worst = worst.max(err);
            assert!(err < 1e-3, "{oil_c} degC, {t} s: {w} rad/s vs {}", speed(t));
            if t > stop + 2.0 * DT {
                assert_eq!(w, 0.0, "{oil_c} degC: still turning {t} s, after {stop} s");
            }
        }
        eprintln!("  worst error in w^(1-n): {worst:.2e} of its start");
    }
}

#[test]
fn cold_oil_stops_the_shaft_sooner_in_proportion_to_its_drag() {
    // t_stop ~ 1 / T_ref at one starting speed: the plant's stop times at -10 and 80 degC
    // stand in the ratio of the two drags.
    let stop_time = |oil_c: f64| {
        let mut params = PlantParams::default_embedded();
        params.drag.oil_temperature_c = oil_c;
        let mut plant = plant_with(&params, 0, 5.0, Pedals::default());
        {
            let s = plant.state_mut();
            s.actuators[CLUTCH].position_m = 0.0;
            s.actuators[CLUTCH].motor.current_a = 0.0;
            s.shafts.input_rad_s = 200.0;
        }
        let mut k = 0;
        while plant.state().shafts.input_rad_s > 0.0 && k < 100_000 {
            plant.step(&volts([0.0, 0.0, 0.0]), DT);
            k += 1;
        }
        (
            k as f64 * DT,
            OilDrag::new(&params.drag).torque_at_reference_n_m(),
        )
    };
    let (warm_s, warm_n_m) = stop_time(80.0);
    let (cold_s, cold_n_m) = stop_time(-10.0);
    eprintln!("warm {warm_s} s at {warm_n_m:.2} N m, cold {cold_s} s at {cold_n_m:.2} N m");
    assert!(cold_n_m > 5.0 * warm_n_m);
    let ratio = warm_s / cold_s;
    assert!(
        (ratio - cold_n_m / warm_n_m).abs() < 0.01 * ratio + DT / cold_s * ratio,
        "stop times {warm_s} / {cold_s} s for drags {warm_n_m} / {cold_n_m} N m"
    );
}
