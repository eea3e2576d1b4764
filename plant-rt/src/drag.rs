//! Drag of the gearbox oil on the input shaft: what slows the clutch disc, the
//! countershaft and the gear wheels it turns once the clutch is open, and what rebuilds a
//! synchronizer's slip between ring release and dog engagement. It grows steeply as the oil
//! cools: a warm gearbox drags with about 1 N m, a cold one with several.
//!
//! `T(w, T_oil) = [T_b (nu / nu_ref)^(e_b) + T_c (nu / nu_ref)^(e_c)] (|w| / w_ref)^n`:
//! bearing drag after Palmgren (`M_0 ~ (nu n)^(2/3)`), churning after Changenet and
//! Velex (2007, low-Reynolds regime: `~ nu^0.21`), with one speed exponent `n` for both.
//! The kinematic viscosity `nu(T_oil)` follows the Walther equation of ASTM D341,
//! `log log (nu + 0.7) = A - B log T`, through the oil's 40 and 100 degC values.
//!
//! The drag acts only against the motion: applied over a sub-step it never reverses the
//! shaft ([`OilDrag::decelerate`]), so it is stable at any step (its slope `~ |w|^(n-1)`
//! is unbounded at rest).

use crate::params::DragParams;

/// Offset of the Walther equation (ASTM D341), mm^2/s.
const WALTHER_OFFSET_MM2_S: f64 = 0.7;
/// 0 degC in K.
const ZERO_C_K: f64 = 273.15;

/// Kinematic viscosity at `temperature_c` of an oil with `nu_40` at 40 degC and `nu_100` at
/// 100 degC (both mm^2/s, `nu_40 > nu_100`), by the Walther equation (ASTM D341), mm^2/s.
pub fn walther_viscosity_mm2_s(nu_40: f64, nu_100: f64, temperature_c: f64) -> f64 {
    let z = |nu: f64| (nu + WALTHER_OFFSET_MM2_S).log10().log10();
    let log_t = |c: f64| (c + ZERO_C_K).log10();
    let (z40, z100) = (z(nu_40), z(nu_100));
    let b = (z40 - z100) / (log_t(100.0) - log_t(40.0));
    let a = z40 + b * log_t(40.0);
    10f64.powf(10f64.powf(a - b * log_t(temperature_c))) - WALTHER_OFFSET_MM2_S
}

/// The input shaft's oil drag at the configured oil temperature, derived once.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OilDrag {
    /// Drag at the reference speed and the oil temperature, N m.
    torque_at_reference_n_m: f64,
    /// Reference speed, rad/s.
    reference_speed_rad_s: f64,
    /// Speed exponent.
    speed_exponent: f64,
}

impl OilDrag {
    /// The drag of `p` at its oil temperature.
    pub fn new(p: &DragParams) -> Self {
        let nu =
            |c| walther_viscosity_mm2_s(p.oil_viscosity_40c_mm2_s, p.oil_viscosity_100c_mm2_s, c);
        let ratio = nu(p.oil_temperature_c) / nu(p.reference_temperature_c);
        Self {
            torque_at_reference_n_m: p.bearing_drag_n_m * ratio.powf(p.bearing_viscosity_exponent)
                + p.churning_drag_n_m * ratio.powf(p.churning_viscosity_exponent),
            reference_speed_rad_s: p.reference_speed_rad_s,
            speed_exponent: p.speed_exponent,
        }
    }

    /// No drag (a plant without losses).
    pub fn none() -> Self {
        Self {
            torque_at_reference_n_m: 0.0,
            reference_speed_rad_s: 1.0,
            speed_exponent: 1.0,
        }
    }

    /// Drag at the reference speed, N m.
    pub fn torque_at_reference_n_m(&self) -> f64 {
        self.torque_at_reference_n_m
    }

    /// Speed exponent `n` of `T ~ |w|^n`.
    pub fn speed_exponent(&self) -> f64 {
        self.speed_exponent
    }

    /// Magnitude of the drag at shaft speed `w_rad_s`, N m (it opposes the rotation).
    pub fn torque_n_m(&self, w_rad_s: f64) -> f64 {
        let w = w_rad_s.abs();
        if w > 0.0 && w.is_finite() {
            self.torque_at_reference_n_m
                * (w / self.reference_speed_rad_s).powf(self.speed_exponent)
        } else {
            0.0
        }
    }

    /// The speed `w_rad_s` of a shaft of inertia `j_kg_m2` after the drag at
    /// `drag_speed_rad_s` has acted for `h_s` (a semi-implicit step evaluates it at the
    /// sub-step's start): towards 0, never through it.
    pub fn decelerate(&self, w_rad_s: f64, drag_speed_rad_s: f64, j_kg_m2: f64, h_s: f64) -> f64 {
        let dw = h_s * self.torque_n_m(drag_speed_rad_s) / j_kg_m2;
        if !dw.is_finite() {
            return w_rad_s;
        }
        if w_rad_s > 0.0 {
            (w_rad_s - dw).max(0.0)
        } else {
            (w_rad_s + dw).min(0.0)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::params::{DragParams, PlantParams};

    #[test]
    fn the_walther_fit_passes_through_its_two_points_and_thickens_as_the_oil_cools() {
        let (nu40, nu100) = (52.0, 9.5);
        assert!((walther_viscosity_mm2_s(nu40, nu100, 40.0) - nu40).abs() < 1e-9);
        assert!((walther_viscosity_mm2_s(nu40, nu100, 100.0) - nu100).abs() < 1e-9);
        let mut previous = 0.0;
        for c in [150.0, 100.0, 60.0, 20.0, 0.0, -20.0, -40.0] {
            let nu = walther_viscosity_mm2_s(nu40, nu100, c);
            assert!(nu > previous, "{c} degC: {nu} mm^2/s");
            previous = nu;
        }
    }

    #[test]
    fn drag_is_zero_at_rest_and_follows_the_speed_law() {
        let d = OilDrag::new(&PlantParams::default_embedded().drag);
        assert_eq!(d.torque_n_m(0.0), 0.0);
        assert_eq!(d.torque_n_m(f64::NAN), 0.0);
        let w = d.reference_speed_rad_s;
        assert!((d.torque_n_m(-w) - d.torque_at_reference_n_m()).abs() < 1e-12);
        let ratio = d.torque_n_m(2.0 * w) / d.torque_n_m(w);
        assert!((ratio - 2f64.powf(d.speed_exponent())).abs() < 1e-12);
    }

    #[test]
    fn drag_decelerates_towards_rest_and_never_reverses_the_shaft() {
        let d = OilDrag::new(&PlantParams::default_embedded().drag);
        for w in [300.0, -300.0, 1e-6, -1e-6] {
            let next = d.decelerate(w, w, 1e-6, 1.0);
            assert_eq!(next, 0.0, "{w}: a huge step stops the shaft, no further");
            let small = d.decelerate(w, w, 0.015, 1e-7);
            assert!(small.abs() <= w.abs() && small * w >= 0.0);
        }
    }

    #[test]
    fn the_default_drag_is_1_n_m_warm_and_several_cold_and_falls_as_the_oil_warms() {
        // plant.toml: 0.4 + 0.6 N m at the 80 degC, 2000 rpm reference; the review asked
        // for about 1 N m warm and several N m cold.
        let mut p = PlantParams::default_embedded().drag;
        let at = |p: &DragParams, c: f64| {
            let mut q = p.clone();
            q.oil_temperature_c = c;
            OilDrag::new(&q).torque_at_reference_n_m()
        };
        assert!((at(&p, 80.0) - 1.0).abs() < 1e-12);
        let cold = at(&p, -10.0);
        assert!((5.0..10.0).contains(&cold), "{cold} N m at -10 degC");
        let mut previous = f64::INFINITY;
        for c in [-40.0, -10.0, 0.0, 20.0, 40.0, 80.0, 120.0] {
            let t = at(&p, c);
            assert!(t < previous, "{c} degC: {t} N m");
            previous = t;
        }
        // Without viscosity dependence the drag is the reference's at any temperature.
        p.bearing_viscosity_exponent = 0.0;
        p.churning_viscosity_exponent = 0.0;
        assert!((at(&p, -30.0) - 1.0).abs() < 1e-12);
    }
}
