//! The normally-closed clutch's springs: the diaphragm's Almen–László curve against the
//! DIN 2093 tables and its own closed-form points, the installed load on the falling
//! branch, the actuator's holding force engaged and released for both concepts, each force
//! the derivative of its potential, and the unpowered actuator closing (normally closed) or
//! opening (normally open) the clutch in the plant.

mod common;

use amt_core::ClutchConcept;
use amt_core::config::Document;
use common::{DT, plant_with, volts};
use ipc_types::CLUTCH;
use plant_rt::params::DiaphragmParams;
use plant_rt::{ClutchMode, DiaphragmSpring, Pedals, PlantParams};

/// A disc spring of outer/inner diameter, thickness and free cone height (mm), spring
/// steel (E 206 GPa, nu 0.3: the values DIN 2093's tables are computed with).
fn din_spring(de_mm: f64, di_mm: f64, t_mm: f64, h0_mm: f64) -> DiaphragmSpring {
    DiaphragmSpring::new(&DiaphragmParams {
        outer_diameter_m: de_mm * 1e-3,
        inner_diameter_m: di_mm * 1e-3,
        thickness_m: t_mm * 1e-3,
        cone_height_m: h0_mm * 1e-3,
        youngs_modulus_pa: 206e9,
        poisson_ratio: 0.3,
        lever_ratio: 1.0,
    })
}

#[test]
fn the_almen_laszlo_force_matches_the_din_2093_series_a_table() {
    // DIN 2093:2006 table 1, series A (De/t ~ 18, h0/t ~ 0.4): De, Di, t, h0 (mm) and the
    // load at s = 0.75 h0 (N), as tabulated (three significant figures), e.g. in the
    // manufacturers' reproductions of the table (xmdiscsprings.com, "DIN 2093 Disc
    // Springs"). The table is computed with the same law, so 1 % covers its rounding.
    let table = [
        (8.0, 4.2, 0.4, 0.2, 210.0),
        (20.0, 10.2, 1.1, 0.45, 1530.0),
        (25.0, 12.2, 1.5, 0.55, 2910.0),
        (28.0, 14.2, 1.5, 0.65, 2850.0),
        (31.5, 16.3, 1.75, 0.7, 3900.0),
    ];
    for (de, di, t, h0, load_n) in table {
        let f = din_spring(de, di, t, h0).force_n(0.75 * h0 * 1e-3);
        assert!(
            (f / load_n - 1.0).abs() < 0.01,
            "A {de}: {f:.0} N against the table's {load_n} N"
        );
    }
}

#[test]
fn the_diaphragm_has_its_maximum_minimum_and_degressive_region_where_the_law_puts_them() {
    let params = PlantParams::default_embedded();
    let d = &params.clutch.diaphragm;
    let spring = DiaphragmSpring::new(d);
    let (h0, t) = (d.cone_height_m, d.thickness_m);
    // Flat (s = h0): F = 4 E / (1 - nu^2) t^3 h0 / (K1 De^2) (DIN 2092), with K1 from
    // the diameter ratio.
    let delta = d.outer_diameter_m / d.inner_diameter_m;
    let k1 = ((delta - 1.0) / delta).powi(2)
        / ((delta + 1.0) / (delta - 1.0) - 2.0 / delta.ln())
        / std::f64::consts::PI;
    let e = d.youngs_modulus_pa / (1.0 - d.poisson_ratio * d.poisson_ratio);
    let flat_n = 4.0 * e * t.powi(3) * h0 / (k1 * d.outer_diameter_m.powi(2));
    assert!((spring.force_n(h0) / flat_n - 1.0).abs() < 1e-12);
    // The curve is point-symmetric about the flat position.
    for ds in [0.3e-3, 1.0e-3, 2.5e-3] {
        let sum = spring.force_n(h0 - ds) + spring.force_n(h0 + ds);
        assert!((sum / (2.0 * flat_n) - 1.0).abs() < 1e-9, "ds {ds}");
    }
    // Maximum and minimum at h0 -+ sqrt((h0^2 - 2 t^2) / 3): 4349 N at 2.67 mm and
    // 3133 N at 5.73 mm for the default spring (plant.toml), found here by search.
    let (s_max, s_min) = spring.extrema_m().expect("h0 / t = 1.83 > sqrt 2");
    let grid: Vec<f64> = (0..=20_000).map(|i| i as f64 * 8e-3 / 20_000.0).collect();
    let (mut best, mut best_s) = (0.0, 0.0);
    for &s in grid.iter().filter(|&&s| s < h0) {
        if spring.force_n(s) > best {
            (best, best_s) = (spring.force_n(s), s);
        }
    }
    assert!((best_s - s_max).abs() < 1e-6, "{best_s} vs {s_max}");
    assert!((spring.force_n(s_max) - 4349.0).abs() < 1.0);
    assert!((spring.force_n(s_min) - 3133.0).abs() < 1.0);
    // Degressive exactly between them, rising outside.
    for &s in &grid {
        let k = spring.stiffness_n_per_m(s);
        if s > s_max + 1e-6 && s < s_min - 1e-6 {
            assert!(k < 0.0, "{s}: {k}");
        } else if s < s_max - 1e-6 || s > s_min + 1e-6 {
            assert!(k > 0.0, "{s}: {k}");
        }
    }
    // The clamp load is installed on the falling branch (lining wear then moves it up
    // towards the maximum instead of losing load), and the full release stroke stays in
    // the degressive region, so the release force falls as the clutch opens.
    let springs = params.clutch.characteristic().expect("default clutch");
    let s_i = springs.installed_deflection_m();
    assert!(s_i > s_max && s_i < s_min, "installed at {s_i}");
    assert!((spring.force_n(s_i) - params.clutch.clamp_force_n).abs() < 1e-6);
    let released = springs.diaphragm_deflection_m(0.0);
    assert!(
        released > s_i && released <= s_min + 1e-4,
        "released at {released}"
    );
}

/// The motor current that holds force `f_n` on the clutch actuator, A.
fn holding_current_a(params: &PlantParams, f_n: f64) -> f64 {
    params.mechanism.clutch.ratio_m_per_rad * f_n / params.motor.clutch.torque_constant_n_m_per_a
}

#[test]
fn the_normally_closed_actuator_holds_nothing_engaged_and_little_released() {
    let params = PlantParams::default_embedded();
    let c = &params.clutch;
    let springs = c.characteristic().expect("default clutch");
    // Engaged: the bearing just on the fingers, the compensation spring square to the
    // travel: no load, no current.
    assert_eq!(springs.actuator_force_n(c.engaged_position_m), 0.0);
    // Released: the diaphragm pushes the bearing back with (F_d - 0) / i_L = 627 N, the
    // compensation spring takes 569 N of it, the motor holds 58 N (0.23 A).
    let bearing = springs.bearing_force_n(0.0);
    assert!((bearing - 626.6).abs() < 1.0, "bearing {bearing}");
    let held = -springs.actuator_force_n(0.0);
    assert!((held - 58.1).abs() < 1.0, "held {held}");
    assert!(holding_current_a(&params, held) < 0.25);
    // Over the whole travel the net load pushes towards engagement (unpowered, the clutch
    // closes) and stays below a quarter of the bearing force it compensates.
    let peak_bearing = (0..=100)
        .map(|i| springs.bearing_force_n(i as f64 * 1e-4))
        .fold(0.0, f64::max);
    assert!((peak_bearing - 670.0).abs() < 1.0, "{peak_bearing}");
    for i in 0..100 {
        let x = i as f64 * 1e-4;
        let f = springs.actuator_force_n(x);
        assert!(f < 0.0 && -f < 0.25 * peak_bearing, "{x}: {f}");
    }
    // The normally-open clutch: the motor holds the clamp load plus the release spring,
    // 4150 N, 16.3 A, the whole time it is engaged.
    let mut open = params.clone();
    open.clutch.concept = ClutchConcept::NormallyOpen;
    let no = open.clutch.characteristic().expect("normally open");
    let f_no = no.actuator_force_n(c.engaged_position_m);
    assert!(
        (f_no - (c.clamp_force_n + c.release_spring_n_per_m * c.engaged_position_m)).abs() < 1e-9
    );
    assert!((holding_current_a(&open, f_no) - 16.30).abs() < 0.01);
    // Both clamp the linings alike between kiss point and engaged position.
    for x in [4.5e-3, 7e-3, 9.9e-3] {
        assert_eq!(no.clamp_force_n(x), springs.clamp_force_n(x));
    }
}

#[test]
fn each_actuator_force_is_the_derivative_of_its_potential() {
    for concept in [ClutchConcept::NormallyClosed, ClutchConcept::NormallyOpen] {
        let mut params = PlantParams::default_embedded();
        params.clutch.concept = concept;
        let springs = params.clutch.characteristic().expect("valid");
        let h = 1e-7;
        for i in 1..120 {
            let x = i as f64 * 1e-4 + 3.3e-6;
            let numeric = (springs.actuator_potential_j(x + h)
                - springs.actuator_potential_j(x - h))
                / (2.0 * h);
            let f = springs.actuator_force_n(x);
            assert!(
                (numeric - f).abs() < 1e-3 * (1.0 + f.abs()),
                "{concept} at {x}: dU/dx {numeric} vs F {f}"
            );
            let stiffness =
                (springs.actuator_force_n(x + h) - springs.actuator_force_n(x - h)) / (2.0 * h);
            let k = springs.actuator_stiffness_n_per_m(x);
            assert!(
                (stiffness - k).abs() < 1e-4 * (1.0 + k.abs()),
                "{concept} at {x}: dF/dx {stiffness} vs k {k}"
            );
        }
    }
}

#[test]
fn a_compensation_spring_that_overpowers_the_diaphragm_is_refused() {
    let mut params = PlantParams::default_embedded();
    // 700 N leaves 40 N released, still closing; 800 N would hold the clutch open there.
    params.clutch.compensation.preload_n = 700.0;
    assert!(params.validate().is_ok());
    params.clutch.compensation.preload_n = 800.0;
    let err = params.validate().expect_err("stays open");
    assert!(
        err.to_string().contains("clutch.compensation.preload_n"),
        "{err}"
    );
    // And a clamp load the diaphragm cannot reach.
    let mut params = PlantParams::default_embedded();
    params.clutch.clamp_force_n = 4500.0;
    let err = params.validate().expect_err("beyond the maximum");
    assert!(err.to_string().contains("4349 N"), "{err}");
}

/// Runs a plant in 1st at 6 m/s from clutch travel `x_m` with the clutch motor's bridge
/// off (unpowered: no current, no braking) for 3 s; returns the clutch's final travel,
/// mode and clamp force, and the first time the clamp reached 99 % of its load, s.
fn unpowered_from(params: &PlantParams, x_m: f64) -> (f64, ClutchMode, f64, Option<f64>) {
    let mut plant = plant_with(params, 1, 6.0, Pedals::default());
    {
        let s = plant.state_mut();
        s.actuators[CLUTCH].position_m = x_m;
        s.actuators[CLUTCH].motor.current_a = 0.0;
    }
    plant.set_bridges_off([true, false, false]);
    let mut clamped_at = None;
    for k in 0..3000 {
        plant.step(&volts([0.0; 3]), DT);
        let clamped = plant.state().clutch.normal_force_n >= 0.99 * params.clutch.clamp_force_n;
        if clamped && clamped_at.is_none() {
            clamped_at = Some((k + 1) as f64 * DT);
        }
    }
    let s = plant.state();
    (
        s.actuators[CLUTCH].position_m,
        s.clutch.mode,
        s.clutch.normal_force_n,
        clamped_at,
    )
}

#[test]
fn unpowered_the_normally_closed_clutch_closes_and_the_normally_open_one_opens() {
    let params = PlantParams::default_embedded();
    let (x, mode, normal, clamped_at) = unpowered_from(&params, 0.0);
    // From released, the diaphragm's net push (58-151 N) accelerates the actuator and the
    // motor's rotor (1111 kg referred to the travel): the clamp load is reached after
    // ~0.65 s. The actuator overruns the rest into the bearing's free travel, bounces off
    // the 12 mm stop and settles engaged within ~2.2 s (the clamp dips on the way back).
    let clamped_at = clamped_at.expect("clamped");
    assert!(
        clamped_at > 0.4 && clamped_at < 1.0,
        "clamped after {clamped_at} s"
    );
    assert!(
        x > params.clutch.engaged_position_m - 0.5e-3,
        "closed to {x}"
    );
    assert!(
        normal > 0.85 * params.clutch.clamp_force_n,
        "clamp {normal}"
    );
    assert_ne!(mode, ClutchMode::Open);
    let mut open = params.clone();
    open.clutch.concept = ClutchConcept::NormallyOpen;
    let (x, mode, normal, _) = unpowered_from(&open, open.clutch.engaged_position_m);
    assert!(x < open.clutch.kiss_point_m, "opened to {x}");
    assert_eq!(mode, ClutchMode::Open);
    assert_eq!(normal, 0.0);
}
