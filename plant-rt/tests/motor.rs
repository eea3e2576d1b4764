//! PMDC motor model alone: steady states and time constants against analytic values.

use plant_rt::{DcMotor, MotorLoad, MotorState, PlantParams};

const H: f64 = 1e-6;

fn motors() -> Vec<(&'static str, DcMotor)> {
    let p = PlantParams::default_embedded();
    vec![
        ("clutch", DcMotor::from_params(&p.motor.clutch, 0.0)),
        ("select", DcMotor::from_params(&p.motor.select, 0.0)),
        ("shift", DcMotor::from_params(&p.motor.shift, 0.0)),
    ]
}

fn simulate(
    m: &DcMotor,
    v: f64,
    load: &MotorLoad,
    t_end: f64,
    mut each: impl FnMut(f64, &MotorState),
) -> MotorState {
    let mut s = MotorState::default();
    let n = (t_end / H).round() as usize;
    for k in 1..=n {
        m.step(&mut s, v, load, H, true);
        each(k as f64 * H, &s);
    }
    s
}

/// Time at which `x(t)` first reaches `level` (linear interpolation between samples).
fn crossing(samples: &[(f64, f64)], level: f64) -> f64 {
    let i = samples
        .iter()
        .position(|&(_, x)| x >= level)
        .expect("level reached");
    let (t0, x0) = samples[i - 1];
    let (t1, x1) = samples[i];
    t0 + (level - x0) / (x1 - x0) * (t1 - t0)
}

#[test]
fn no_load_speed_is_v_over_k_and_stall_current_is_v_over_r() {
    for (name, m) in motors() {
        let v = 24.0;
        let free = simulate(&m, v, &MotorLoad::default(), 0.2, |_, _| {});
        let w_expect = m.no_load_speed_rad_s(v);
        // Viscous bearing loss makes the difference from V/k tiny but non-zero.
        assert!(
            (free.speed_rad_s - w_expect).abs() < 1e-6 * w_expect,
            "{name}: {} vs {w_expect}",
            free.speed_rad_s
        );
        let w_ideal = v / m.torque_constant_n_m_per_a;
        assert!(
            (free.speed_rad_s - w_ideal).abs() < 1e-3 * w_ideal,
            "{name}: V/k"
        );
        assert!((w_ideal - 314.159).abs() < 0.01, "{name}: 3000 rpm at 24 V");
        // No-load current = viscous torque / k, essentially zero.
        assert!(
            free.current_a.abs() < 0.01,
            "{name}: no-load current {}",
            free.current_a
        );

        // Locked rotor: Coulomb friction above the stall torque holds it still.
        let lock = MotorLoad {
            coulomb_n_m: 1e3,
            ..MotorLoad::default()
        };
        let stalled = simulate(&m, v, &lock, 0.05, |_, s| assert_eq!(s.speed_rad_s, 0.0));
        let i_expect = m.stall_current_a(v);
        assert!(
            (stalled.current_a - i_expect).abs() < 1e-9 * i_expect,
            "{name}: stall {} vs {i_expect}",
            stalled.current_a
        );
    }
}

#[test]
fn electrical_time_constant_is_l_over_r() {
    for (name, m) in motors() {
        let lock = MotorLoad {
            coulomb_n_m: 1e3,
            ..MotorLoad::default()
        };
        let mut samples = vec![(0.0, 0.0)];
        let v = 12.0;
        simulate(
            &m,
            v,
            &lock,
            5.0 * m.electrical_time_constant_s(),
            |t, s| samples.push((t, s.current_a)),
        );
        let tau = crossing(&samples, (1.0 - (-1.0f64).exp()) * v / m.resistance_ohm);
        let expect = m.electrical_time_constant_s();
        assert!(
            (tau - expect).abs() < 0.005 * expect,
            "{name}: tau_e {tau} vs {expect}"
        );
    }
}

#[test]
fn mechanical_time_constant_is_j_r_over_k_squared() {
    for (name, m) in motors() {
        // With the inductance made negligible the speed step is first order with J R / k^2.
        let fast = DcMotor {
            inductance_h: m.inductance_h * 1e-4,
            ..m
        };
        let v = 12.0;
        let w_final = fast.no_load_speed_rad_s(v);
        let mut samples = vec![(0.0, 0.0)];
        simulate(
            &fast,
            v,
            &MotorLoad::default(),
            5.0 * m.mechanical_time_constant_s(),
            |t, s| samples.push((t, s.speed_rad_s)),
        );
        let tau = crossing(&samples, (1.0 - (-1.0f64).exp()) * w_final);
        let expect = m.mechanical_time_constant_s();
        assert!(
            (tau - expect).abs() < 0.005 * expect,
            "{name}: tau_m {tau} vs {expect}"
        );

        // With the real inductance the step follows the exact two-pole solution of
        // L J s^2 + (L b + R J) s + (R b + k^2) = 0.
        let (l, r, k, j, b) = (
            m.inductance_h,
            m.resistance_ohm,
            m.torque_constant_n_m_per_a,
            m.inertia_kg_m2,
            m.viscous_n_m_s_per_rad,
        );
        let (a2, a1, a0) = (l * j, l * b + r * j, r * b + k * k);
        let disc = a1 * a1 - 4.0 * a2 * a0;
        assert!(disc > 0.0, "{name}: overdamped motor expected");
        let p1 = (-a1 + disc.sqrt()) / (2.0 * a2);
        let p2 = (-a1 - disc.sqrt()) / (2.0 * a2);
        let w_ss = k * v / a0;
        let mut worst: f64 = 0.0;
        simulate(
            &m,
            v,
            &MotorLoad::default(),
            5.0 * m.mechanical_time_constant_s(),
            |t, s| {
                let exact = w_ss * (1.0 - (p2 * (p1 * t).exp() - p1 * (p2 * t).exp()) / (p2 - p1));
                worst = worst.max((s.speed_rad_s - exact).abs());
            },
        );
        assert!(
            worst < 1e-3 * w_ss,
            "{name}: worst deviation {worst} rad/s from the two-pole response"
        );
    }
}
