//! Torque source (P2 hybrid: engine + e-motor on the clutch input side), driver model and
//! road load.
//!
//! The torque source turns the accelerator pedal into input torque `T_in` on the clutch
//! input side `J_i`: `T_in = T_overrun(w) + pedal (T_max(w) - T_overrun(w))`, scaled by a
//! torque-cut factor that ramps to 0 while the TCU asks for it. Because the e-motor gives
//! torque from 0 rad/s, the car launches in 1st with the clutch already engaged: no launch
//! slip control is modelled (a simplification of the paper's P2 vehicle).

use crate::params::{DriverParams, PowertrainParams, VehicleParams};

/// Full-load torque of engine + e-motor at input speed `w`, N m (before the torque cut).
/// E-motor: peak torque up to its corner speed, then constant power. Engine: flat torque,
/// faded in over the last 10 % below idle (below idle the P2 disconnect clutch is open).
/// Both fade to 0 over the last 5 % below the speed limit; the sum is capped by the
/// combined limit.
pub fn full_load_torque_n_m(p: &PowertrainParams, w: f64) -> f64 {
    let w_abs = w.abs();
    let emotor = if w_abs * p.emotor_peak_torque_n_m > p.emotor_power_w {
        p.emotor_power_w / w_abs
    } else {
        p.emotor_peak_torque_n_m
    };
    let engine_in = ((w - 0.9 * p.engine_idle_rad_s) / (0.1 * p.engine_idle_rad_s)).clamp(0.0, 1.0);
    let fade = ((p.speed_limit_rad_s - w) / (0.05 * p.speed_limit_rad_s)).clamp(0.0, 1.0);
    (emotor + engine_in * p.engine_max_torque_n_m).min(p.combined_max_torque_n_m) * fade
}

/// Overrun torque at zero pedal, N m: opposes rotation, saturating at idle speed.
pub fn overrun_torque_n_m(p: &PowertrainParams, w: f64) -> f64 {
    -p.overrun_torque_n_m * (w / p.engine_idle_rad_s).clamp(-1.0, 1.0)
}

/// Torque demanded by pedal position `pedal` (0..=1) at speed `w`, N m.
pub fn demanded_torque_n_m(p: &PowertrainParams, pedal: f64, w: f64, dissipative: bool) -> f64 {
    let overrun = if dissipative {
        overrun_torque_n_m(p, w)
    } else {
        0.0
    };
    overrun + pedal.clamp(0.0, 1.0) * (full_load_torque_n_m(p, w) - overrun)
}

/// Road-load force at speed `v` excluding the constant term, N (the constant rolling term
/// acts as Coulomb friction that holds the car at standstill; see the plant's ground
/// contact).
pub fn road_load_speed_terms_n(p: &VehicleParams, v: f64) -> f64 {
    p.road_load_b_n_per_mps * v + p.road_load_c_n_per_mps2 * v * v.abs()
}

/// Standard gravity, m/s^2.
pub const STANDARD_GRAVITY_MPS2: f64 = 9.806_65;

/// The slope's force along the road, N: `m g sin(atan(grade / 100))`, positive uphill
/// (it resists forward motion). It acts at any speed, standing still included.
pub fn grade_force_n(p: &VehicleParams) -> f64 {
    p.mass_kg * STANDARD_GRAVITY_MPS2 * (p.road_grade_percent / 100.0).atan().sin()
}

/// Full road-load law `a + b v + c v^2` for a forward-moving car, N.
pub fn road_load_n(p: &VehicleParams, v: f64) -> f64 {
    if v > 0.0 {
        p.road_load_a_n + road_load_speed_terms_n(p, v)
    } else {
        0.0
    }
}

/// Driver pedals.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Pedals {
    /// Accelerator pedal, 0..=1.
    pub accel: f64,
    /// Brake pedal, 0..=1.
    pub brake: f64,
}

/// State of the driver's speed controller.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct DriverState {
    /// Target speed of this tick, m/s.
    pub target_mps: f64,
    /// Pedals applied this tick.
    pub pedals: Pedals,
    /// Integral of the speed error, m.
    pub integral_m: f64,
    /// Speed error of the previous tick, m/s (for the derivative term).
    pub previous_error_mps: f64,
    /// The trace acceleration as the driver anticipates it (through the feed-forward lag),
    /// m/s^2.
    pub anticipated_accel_mps2: f64,
}

/// Speed-trace follower: PID on the speed error plus feed-forward of the target
/// acceleration; positive output is accelerator, negative is brake. Anti-windup by
/// conditional integration: the integral freezes while the output saturates in the
/// direction the error pushes it.
pub fn driver_update(
    p: &DriverParams,
    s: &mut DriverState,
    target_mps: f64,
    target_accel_mps2: f64,
    speed_mps: f64,
    dt_s: f64,
) {
    let error = target_mps - speed_mps;
    let derivative = (error - s.previous_error_mps) / dt_s;
    s.previous_error_mps = error;
    // Exact discretization of the lag; a time constant of 0 passes the trace through.
    let tau = p.feedforward_time_constant_s;
    let follow = if tau > 0.0 {
        1.0 - (-dt_s / tau).exp()
    } else {
        1.0
    };
    if target_accel_mps2.is_finite() {
        s.anticipated_accel_mps2 += follow * (target_accel_mps2 - s.anticipated_accel_mps2);
    }
    let target_accel_mps2 = s.anticipated_accel_mps2;
    let unsaturated = |integral: f64| {
        p.kp_per_mps * error
            + p.ki_per_m * integral
            + p.kd_per_mps2 * derivative
            + p.kff_per_mps2 * target_accel_mps2
    };
    let candidate = s.integral_m + error * dt_s;
    let u_candidate = unsaturated(candidate);
    let winding_up = (u_candidate > 1.0 && error > 0.0) || (u_candidate < -1.0 && error < 0.0);
    if !winding_up {
        s.integral_m = candidate;
    }
    // NaN only from non-finite inputs (e.g. a vanishing `dt_s`): release the pedals.
    let u = unsaturated(s.integral_m);
    let u = if u.is_nan() { 0.0 } else { u };
    let mut pedals = Pedals {
        accel: u.clamp(0.0, 1.0),
        brake: (-u).clamp(0.0, 1.0),
    };
    // Parked: hold the car with the brake and keep the integral from winding down.
    if target_mps <= 0.05 && target_accel_mps2 <= 0.0 && speed_mps < 0.3 {
        pedals = Pedals {
            accel: 0.0,
            brake: pedals.brake.max(p.standstill_brake),
        };
        s.integral_m = s.integral_m.max(0.0);
    }
    s.target_mps = target_mps;
    s.pedals = pedals;
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::params::PlantParams;

    #[test]
    fn full_load_curve_respects_limits() {
        let p = PlantParams::default_embedded().powertrain;
        // Standstill: e-motor alone.
        assert_eq!(full_load_torque_n_m(&p, 0.0), p.emotor_peak_torque_n_m);
        // Above idle and e-motor corner: capped at the combined limit or the power curve.
        let w = 300.0;
        let expect =
            (p.emotor_power_w / w + p.engine_max_torque_n_m).min(p.combined_max_torque_n_m);
        assert!((full_load_torque_n_m(&p, w) - expect).abs() < 1e-12);
        assert_eq!(full_load_torque_n_m(&p, p.speed_limit_rad_s), 0.0);
        assert!(overrun_torque_n_m(&p, 500.0) < 0.0 && overrun_torque_n_m(&p, -500.0) > 0.0);
    }

    #[test]
    fn the_driver_anticipates_a_step_of_the_trace_acceleration_through_its_lag() {
        let mut d = PlantParams::default_embedded().driver;
        d.kp_per_mps = 0.0;
        d.ki_per_m = 0.0;
        let tau = d.feedforward_time_constant_s;
        assert!(tau > 0.0, "the default driver has a lag");
        let mut s = DriverState::default();
        // On target, then the trace starts braking at 1 m/s^2: the pedal follows
        // kff (1 - exp(-t / tau)), never stepping.
        let dt = 1e-3;
        let mut previous_brake = 0.0;
        for k in 1..=1000 {
            driver_update(&d, &mut s, 10.0, -1.0, 10.0, dt);
            let t = f64::from(k) * dt;
            let expected = d.kff_per_mps2 * (1.0 - (-t / tau).exp());
            assert!((s.pedals.brake - expected).abs() < 1e-12, "t {t}");
            assert!(s.pedals.brake - previous_brake <= d.kff_per_mps2 * dt / tau + 1e-12);
            previous_brake = s.pedals.brake;
        }
        // Without the lag the same step is one tick.
        d.feedforward_time_constant_s = 0.0;
        let mut s = DriverState::default();
        driver_update(&d, &mut s, 10.0, -1.0, 10.0, dt);
        assert_eq!(s.pedals.brake, d.kff_per_mps2);
    }

    #[test]
    fn driver_brakes_when_too_fast_and_does_not_wind_up() {
        let d = PlantParams::default_embedded().driver;
        let mut s = DriverState::default();
        driver_update(&d, &mut s, 10.0, 0.0, 20.0, 1e-3);
        assert!(s.pedals.brake > 0.0 && s.pedals.accel == 0.0);
        let mut s = DriverState::default();
        for _ in 0..100_000 {
            driver_update(&d, &mut s, 30.0, 0.0, 0.0, 1e-3);
        }
        assert_eq!(s.pedals.accel, 1.0);
        // P alone saturates (kp * 30 > 1), so conditional integration never integrates.
        assert!(d.kp_per_mps * 30.0 > 1.0);
        assert_eq!(s.integral_m, 0.0);
    }
}
