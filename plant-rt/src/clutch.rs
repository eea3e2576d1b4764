//! The dry clutch's springs: the clamp force on the linings and the force on the clutch
//! actuator, as functions of the actuator's travel `x`, for either clutch concept
//! ([`ClutchConcept`]).
//!
//! One coordinate for both concepts: `x` counts towards engagement, 0 released and
//! `engaged_position_m` engaged, so that the TCU's and the MPC's positions, kiss point and
//! references mean the same whichever clutch is fitted; the concept decides which way the
//! motor works and where the unpowered actuator goes.
//!
//! **Normally closed** (the production dry clutch, the default): a diaphragm spring clamps
//! the disc; the actuator strokes the release bearing by `r = engaged_position_m - x` and
//! the diaphragm, a two-armed lever about its fulcrum on the cover (ratio `i_L`), lifts the
//! pressure plate by `r / i_L`. Its deflection at the plate is `s = s_i + r / i_L`, where
//! `s_i` is the installed deflection at which the diaphragm's Almen–László force equals
//! the clamp load ([`DiaphragmSpring`]). Up to the kiss point the cushion (segment) spring
//! between the linings relaxes by the plate's lift and carries the clamp force,
//! `F_N = F_clamp u^n` with `u` the fraction of the cushion travel left; beyond it the
//! linings are free. The bearing must hold the diaphragm's force less what the linings
//! still carry, through the lever: the bearing force `(F_d(s) - F_N) / i_L`, 0 at rest,
//! rising to the kiss point and falling beyond it (the diaphragm's degressive region). A
//! **compensation spring** on the actuator, a preloaded spring over dead centre at the
//! engaged rest ([`CompensationSpring`]), pushes towards release and cancels most of it, so
//! the motor holds either end with little current; what is left closes the clutch when the
//! actuator is unpowered.
//!
//! **Normally open** (the paper's simplification, kept as an option): the actuator presses
//! the clamp force itself, `F_N = F_clamp u^n` from the kiss point to the engaged position
//! (linear beyond), and a release spring returns it; unpowered, the clutch opens.
//!
//! Each force is the derivative of its potential, so the plant's energy balance holds
//! ([`ClutchCharacteristic::actuator_potential_j`]). Forces on the actuator are positive
//! towards `-x`, as every linkage load of the plant.

use amt_core::ClutchConcept;
use amt_core::config::ConfigError;

use crate::params::{ClutchParams, CompensationParams, DiaphragmParams};

/// A Belleville (disc) spring by the Almen–László law (Almen and László, *The Uniform-Section
/// Disk Spring*, Trans. ASME 58, 1936; the formula of DIN 2092 / DIN EN 16983):
///
/// `F(s) = 4 E / (1 - nu^2) * t^4 / (K1 De^2) * (s/t) * [(h0/t - s/t)(h0/t - s/(2t)) + 1]`,
/// `K1 = (1/pi) ((d - 1)/d)^2 / ((d + 1)/(d - 1) - 2 / ln d)`, `d = De / Di`,
///
/// a cubic in the deflection `s`. With `h0 / t > sqrt 2` it has a maximum at
/// `s = h0 - sqrt((h0^2 - 2 t^2) / 3)` and a minimum at `h0 + sqrt(...)`, with the
/// degressive ("falling") region between them.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DiaphragmSpring {
    /// `4 E t / ((1 - nu^2) K1 De^2)`, N/m^3: `F = C s ((h0 - s)(h0 - s/2) + t^2)`.
    c: f64,
    /// Free cone height `h0`, m.
    h0: f64,
    /// Thickness `t`, m.
    t: f64,
}

impl DiaphragmSpring {
    /// The spring of `p` (validated: positive sizes, `De > Di`, `0 <= nu < 0.5`).
    pub fn new(p: &DiaphragmParams) -> Self {
        let d = p.outer_diameter_m / p.inner_diameter_m;
        let k1 =
            ((d - 1.0) / d).powi(2) / ((d + 1.0) / (d - 1.0) - 2.0 / d.ln()) / std::f64::consts::PI;
        let t = p.thickness_m;
        let e = p.youngs_modulus_pa / (1.0 - p.poisson_ratio * p.poisson_ratio);
        Self {
            c: 4.0 * e * t / (k1 * p.outer_diameter_m * p.outer_diameter_m),
            h0: p.cone_height_m,
            t,
        }
    }

    /// Force at deflection `s_m`, N (the Almen–László law).
    pub fn force_n(&self, s_m: f64) -> f64 {
        let (h0, t) = (self.h0, self.t);
        self.c * s_m * ((h0 - s_m) * (h0 - 0.5 * s_m) + t * t)
    }

    /// Slope `dF/ds` at `s_m`, N/m.
    pub fn stiffness_n_per_m(&self, s_m: f64) -> f64 {
        let (h0, t) = (self.h0, self.t);
        self.c * (h0 * h0 + t * t - 3.0 * h0 * s_m + 1.5 * s_m * s_m)
    }

    /// Energy stored at `s_m` (the integral of the force from 0), J.
    pub fn energy_j(&self, s_m: f64) -> f64 {
        let (h0, t) = (self.h0, self.t);
        let s2 = s_m * s_m;
        self.c * ((h0 * h0 + t * t) * s2 / 2.0 - 0.5 * h0 * s2 * s_m + s2 * s2 / 8.0)
    }

    /// The deflections of the force's maximum and minimum, m (`None` for a spring with
    /// `h0 / t <= sqrt 2`, whose force rises all the way).
    pub fn extrema_m(&self) -> Option<(f64, f64)> {
        let (h0, t) = (self.h0, self.t);
        let disc = (h0 * h0 - 2.0 * t * t) / 3.0;
        (disc > 0.0).then(|| (h0 - disc.sqrt(), h0 + disc.sqrt()))
    }

    /// The installed deflection that gives `force_n`, m: on the falling branch when the
    /// force lies between the spring's minimum and maximum (the clutch designer's choice:
    /// lining wear then moves the spring back over its maximum, so the clamp load holds),
    /// else the root below the maximum (or anywhere, for a spring without one). `None` if
    /// the spring cannot reach `force_n` before its minimum.
    pub fn installed_deflection_m(&self, force_n: f64) -> Option<f64> {
        match self.extrema_m() {
            Some((s_max, s_min)) => {
                let (f_max, f_min) = (self.force_n(s_max), self.force_n(s_min));
                if force_n > f_max {
                    None
                } else if force_n >= f_min {
                    self.bisect(force_n, s_min, s_max)
                } else {
                    self.bisect(force_n, 0.0, s_max)
                }
            }
            None => {
                let mut hi = self.h0.max(self.t);
                // A monotonic cubic: double the bracket until it holds the force.
                for _ in 0..64 {
                    if self.force_n(hi) >= force_n {
                        return self.bisect(force_n, 0.0, hi);
                    }
                    hi *= 2.0;
                }
                None
            }
        }
    }

    /// The root of `F(s) = force_n` between `a` and `b` (F monotonic there), m.
    fn bisect(&self, force_n: f64, a: f64, b: f64) -> Option<f64> {
        let (mut lo, mut hi) = (a, b);
        let rising = self.force_n(b) > self.force_n(a);
        if !(force_n - self.force_n(a)).is_finite() {
            return None;
        }
        for _ in 0..200 {
            let mid = 0.5 * (lo + hi);
            if (self.force_n(mid) < force_n) == rising {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        Some(0.5 * (lo + hi))
    }
}

/// A preloaded compression spring that pushes the actuator over dead centre: pivoted at
/// `offset_m` beside the travel, it stands square to it at the engaged rest (`r = 0`), so
/// it neither loads nor holds the engaged actuator, and tilts as the actuator strokes the
/// bearing by `r`, pushing it towards release with `P(L) r / L`, `L = sqrt(b^2 + r^2)` its
/// length and `P(L) = preload - k (L - b)` its force. (The over-centre spring of
/// electromechanical clutch actuators, e.g. EP 3 228 894: a spring whose lever geometry is
/// shaped to the clutch spring's force so the motor runs with a small torque.) Behind the
/// rest (`r < 0`, the bearing off the fingers) it rests on its seat and does nothing.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CompensationSpring {
    /// Force at dead centre, N.
    preload_n: f64,
    /// Rate, N/m.
    k: f64,
    /// Distance of the pivot from the travel, m.
    b: f64,
}

impl CompensationSpring {
    /// The spring of `p` (validated: preload and rate >= 0, offset > 0).
    pub fn new(p: &CompensationParams) -> Self {
        Self {
            preload_n: p.preload_n,
            k: p.stiffness_n_per_m,
            b: p.offset_m,
        }
    }

    /// Its push towards release at bearing stroke `r_m`, N (0 for `r <= 0`).
    pub fn force_n(&self, r_m: f64) -> f64 {
        if r_m <= 0.0 {
            return 0.0;
        }
        let l = self.b.hypot(r_m);
        (self.preload_n - self.k * (l - self.b)) * r_m / l
    }

    /// Its slope `d force / d r`, N/m.
    pub fn stiffness_n_per_m(&self, r_m: f64) -> f64 {
        if r_m <= 0.0 {
            return 0.0;
        }
        let l = self.b.hypot(r_m);
        let p = self.preload_n - self.k * (l - self.b);
        p * self.b * self.b / (l * l * l) - self.k * r_m * r_m / (l * l)
    }

    /// Its potential relative to dead centre, J (`-d/dr` of it is [`Self::force_n`]).
    pub fn potential_j(&self, r_m: f64) -> f64 {
        if r_m <= 0.0 {
            return 0.0;
        }
        let extension = self.b.hypot(r_m) - self.b;
        -self.preload_n * extension + 0.5 * self.k * extension * extension
    }
}

/// The clamp force and the actuator's load against its travel `x` (towards engagement for
/// both concepts), for the configured concept.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ClutchCharacteristic {
    concept: ClutchConcept,
    /// Full clamp load, N.
    clamp_n: f64,
    /// Cushion exponent `n`.
    n: f64,
    /// Kiss point, m.
    kiss_m: f64,
    /// Engaged position (normally closed: the rest, where the bearing's stroke is 0), m.
    engaged_m: f64,
    /// Normally open: the release spring, N/m.
    release_spring_n_per_m: f64,
    /// Normally closed: the diaphragm.
    diaphragm: DiaphragmSpring,
    /// Normally closed: bearing travel per plate travel.
    lever_ratio: f64,
    /// Normally closed: the diaphragm's deflection at the engaged rest, m.
    installed_m: f64,
    /// Normally closed: the compensation spring.
    compensation: CompensationSpring,
}

impl ClutchCharacteristic {
    /// The characteristic of `p`; for a normally-closed clutch the diaphragm must reach the
    /// clamp load (the error names `clutch.clamp_force_n`).
    pub fn new(p: &ClutchParams) -> Result<Self, ConfigError> {
        let diaphragm = DiaphragmSpring::new(&p.diaphragm);
        let installed_m = match p.concept {
            ClutchConcept::NormallyOpen => 0.0,
            ClutchConcept::NormallyClosed => diaphragm
                .installed_deflection_m(p.clamp_force_n)
                .ok_or_else(|| {
                    let peak = diaphragm
                        .extrema_m()
                        .map_or(f64::NAN, |(s, _)| diaphragm.force_n(s));
                    ConfigError::invalid(
                        "clutch.clamp_force_n",
                        format!(
                            "the diaphragm spring (clutch.diaphragm) reaches at most {peak:.0} N before its minimum"
                        ),
                    )
                })?,
        };
        Ok(Self {
            concept: p.concept,
            clamp_n: p.clamp_force_n,
            n: p.cushion_exponent,
            kiss_m: p.kiss_point_m,
            engaged_m: p.engaged_position_m,
            release_spring_n_per_m: p.release_spring_n_per_m,
            diaphragm,
            lever_ratio: p.diaphragm.lever_ratio,
            installed_m,
            compensation: CompensationSpring::new(&p.compensation),
        })
    }

    /// The concept.
    pub fn concept(&self) -> ClutchConcept {
        self.concept
    }

    /// The diaphragm spring (normally closed).
    pub fn diaphragm(&self) -> &DiaphragmSpring {
        &self.diaphragm
    }

    /// The compensation spring (normally closed).
    pub fn compensation(&self) -> &CompensationSpring {
        &self.compensation
    }

    /// The diaphragm's deflection at the engaged rest, m (normally closed).
    pub fn installed_deflection_m(&self) -> f64 {
        self.installed_m
    }

    /// The release bearing's stroke from the engaged rest at travel `x_m`, m (normally
    /// closed; negative: the actuator behind its rest, the bearing off the fingers).
    pub fn release_stroke_m(&self, x_m: f64) -> f64 {
        self.engaged_m - x_m
    }

    /// The diaphragm's deflection at travel `x_m`, m (normally closed): the installed one
    /// plus the plate's lift `r / i_L` (the bearing off the fingers leaves it installed).
    pub fn diaphragm_deflection_m(&self, x_m: f64) -> f64 {
        self.installed_m + self.release_stroke_m(x_m).max(0.0) / self.lever_ratio
    }

    /// Fraction `u` of the cushion travel between kiss point and engaged position at
    /// `x_m` (0 at the kiss point, 1 engaged; negative: open).
    fn cushion_fraction(&self, x_m: f64) -> f64 {
        (x_m - self.kiss_m) / (self.engaged_m - self.kiss_m)
    }

    /// Clamp (normal) force on the linings at actuator travel `x_m`, N.
    pub fn clamp_force_n(&self, x_m: f64) -> f64 {
        let u = self.cushion_fraction(x_m);
        if u <= 0.0 {
            0.0
        } else if u <= 1.0 {
            self.clamp_n * u.powf(self.n)
        } else {
            match self.concept {
                // The bearing off the fingers: the diaphragm alone, at its installed load.
                ClutchConcept::NormallyClosed => self.clamp_n,
                // Pressed on, the cushion flat: the clamp rises with its slope there.
                ClutchConcept::NormallyOpen => self.clamp_n * (1.0 + self.n * (u - 1.0)),
            }
        }
    }

    /// The integral of the clamp force over the travel from the kiss point to `x_m`, J
    /// (normally closed: up to the engaged position only, where the cushion is flat).
    fn clamp_energy_j(&self, x_m: f64) -> f64 {
        let span = self.engaged_m - self.kiss_m;
        let n = self.n;
        let u = self.cushion_fraction(x_m);
        if u <= 0.0 {
            0.0
        } else if u <= 1.0 || self.concept == ClutchConcept::NormallyClosed {
            let u = u.min(1.0);
            self.clamp_n * span * u.powf(n + 1.0) / (n + 1.0)
        } else {
            let e = u - 1.0;
            self.clamp_n * span * (1.0 / (n + 1.0) + e + 0.5 * n * e * e)
        }
    }

    /// Normally closed: the force of the diaphragm's fingers on the release bearing at
    /// `x_m`, pushing it towards engagement, N: the diaphragm's force less what the linings
    /// still carry, through the lever, `(F_d(s) - F_N) / i_L` (0 at the rest, rising over
    /// the cushion, then falling with the diaphragm's degressive branch). 0 when normally
    /// open.
    pub fn bearing_force_n(&self, x_m: f64) -> f64 {
        if self.concept == ClutchConcept::NormallyOpen || self.release_stroke_m(x_m) <= 0.0 {
            return 0.0;
        }
        let s = self.diaphragm_deflection_m(x_m);
        (self.diaphragm.force_n(s) - self.clamp_force_n(x_m)) / self.lever_ratio
    }

    /// Normally closed: the compensation spring's push towards release at `x_m`, N (0 when
    /// normally open, which has none).
    pub fn compensation_force_n(&self, x_m: f64) -> f64 {
        match self.concept {
            ClutchConcept::NormallyClosed => self.compensation.force_n(self.release_stroke_m(x_m)),
            ClutchConcept::NormallyOpen => 0.0,
        }
    }

    /// The net spring load on the actuator at `x_m`, positive towards `-x` (release), N:
    /// what the motor must hold (with the opposite sign) to stand still. Normally closed:
    /// the compensation spring less the bearing force, negative (towards engagement) over
    /// the release travel, 0 engaged; normally open: the clamp force plus the release
    /// spring, positive.
    pub fn actuator_force_n(&self, x_m: f64) -> f64 {
        match self.concept {
            ClutchConcept::NormallyClosed => {
                self.compensation_force_n(x_m) - self.bearing_force_n(x_m)
            }
            ClutchConcept::NormallyOpen if x_m > 0.0 => {
                self.clamp_force_n(x_m) + self.release_spring_n_per_m * x_m
            }
            ClutchConcept::NormallyOpen => 0.0,
        }
    }

    /// Potential of the actuator's springs at `x_m`, J; [`Self::actuator_force_n`] is its
    /// derivative `dU/dx`. Normally closed: relative to the engaged rest; normally open: to 0.
    pub fn actuator_potential_j(&self, x_m: f64) -> f64 {
        match self.concept {
            ClutchConcept::NormallyClosed => {
                let r = self.release_stroke_m(x_m);
                if r <= 0.0 {
                    return 0.0;
                }
                let d = &self.diaphragm;
                let diaphragm =
                    d.energy_j(self.diaphragm_deflection_m(x_m)) - d.energy_j(self.installed_m);
                // `clamp_energy_j` integrates the clamp force over the bearing's travel,
                // which is i_L times the cushion's own: its energy is 1 / i_L of that.
                let cushion = (self.clamp_energy_j(x_m) - self.clamp_energy_j(self.engaged_m))
                    / self.lever_ratio;
                diaphragm + cushion + self.compensation.potential_j(r)
            }
            ClutchConcept::NormallyOpen if x_m > 0.0 => {
                self.clamp_energy_j(x_m) + 0.5 * self.release_spring_n_per_m * x_m * x_m
            }
            ClutchConcept::NormallyOpen => 0.0,
        }
    }

    /// Slope of [`Self::actuator_force_n`] at `x_m`, N/m.
    pub fn actuator_stiffness_n_per_m(&self, x_m: f64) -> f64 {
        let span = self.engaged_m - self.kiss_m;
        let u = self.cushion_fraction(x_m);
        let cushion = if u > 0.0 && u <= 1.0 {
            self.clamp_n * self.n * u.powf(self.n - 1.0) / span
        } else {
            0.0
        };
        match self.concept {
            ClutchConcept::NormallyClosed => {
                let r = self.release_stroke_m(x_m);
                if r <= 0.0 {
                    return 0.0;
                }
                // d/dx of (F_N - F_d(s)) / i_L + P(r), with ds/dx = -1/i_L, dr/dx = -1.
                let s = self.diaphragm_deflection_m(x_m);
                let il = self.lever_ratio;
                cushion / il + self.diaphragm.stiffness_n_per_m(s) / (il * il)
                    - self.compensation.stiffness_n_per_m(r)
            }
            ClutchConcept::NormallyOpen if x_m > 0.0 => {
                let beyond = if u > 1.0 {
                    self.clamp_n * self.n / span
                } else {
                    0.0
                };
                cushion + beyond + self.release_spring_n_per_m
            }
            ClutchConcept::NormallyOpen => 0.0,
        }
    }

    /// The largest magnitude of the actuator's spring slope between `x_lo_m` and `x_hi_m`,
    /// N/m (sampled finely, with the engaged position: start-up only).
    pub fn max_stiffness_n_per_m(&self, x_lo_m: f64, x_hi_m: f64) -> f64 {
        const SAMPLES: u32 = 4000;
        let at = |x: f64| self.actuator_stiffness_n_per_m(x).abs();
        let sampled = (0..=SAMPLES)
            .map(|i| x_lo_m + (x_hi_m - x_lo_m) * f64::from(i) / f64::from(SAMPLES))
            .map(at)
            .fold(0.0, f64::max);
        // The cushion is stiffest right at its engaged end.
        sampled
            .max(at(self.engaged_m))
            .max(at(self.engaged_m - 1e-9))
    }

    /// Normally closed: the travel in `[x_lo_m, engaged)` (sampled) where the springs
    /// would hold the unpowered actuator open, pushing it towards release or not at all,
    /// if any; `None` for a normally-open clutch or one that closes from everywhere.
    pub fn stays_open_at_m(&self, x_lo_m: f64) -> Option<f64> {
        const SAMPLES: u32 = 1000;
        if self.concept == ClutchConcept::NormallyOpen {
            return None;
        }
        (0..SAMPLES)
            .map(|i| x_lo_m + (self.engaged_m - x_lo_m) * f64::from(i) / f64::from(SAMPLES))
            .find(|&x| self.actuator_force_n(x) >= 0.0)
    }
}
