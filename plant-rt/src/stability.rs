//! Whether a valid parameter set can be stepped stably at a given plant tick:
//! [`PlantParams::check_step`], made once at start-up by whoever picks the tick
//! ([`crate::Plant::step`] itself never refuses a tick).
//!
//! Each explicit part of the integrator is checked as the linear map of one sub-step,
//! which must not amplify: its spectral radius, by Gelfand's formula (no
//! eigen-decomposition), at the sub-step and at [`STEP_SAFETY_FACTOR`] times it.

use crate::error::PlantError;
use crate::params::{MechanismParams, MotorParams, PlantParams};
use crate::tick::{is_valid_tick, substeps};
use amt_core::config::Document;

/// Safety factor of [`PlantParams::check_step`] on the sub-step: every checked mode must
/// still be stable with the sub-step multiplied by this (2: an undamped mode then needs
/// `h omega <= 1`, half the explicit limit `h omega < 2`).
pub const STEP_SAFETY_FACTOR: f64 = 2.0;

/// A mode counts as stable while its amplification per sub-step (spectral radius) stays
/// below `1 + STABILITY_TOLERANCE`; undamped modes of the lossless test mode sit at 1.
const STABILITY_TOLERANCE: f64 = 1e-6;

/// Whether a mode amplified by `rho` per sub-step grows (beyond the tolerance).
fn amplifies(rho: f64) -> bool {
    rho > 1.0 + STABILITY_TOLERANCE
}

impl PlantParams {
    /// Checks that the fixed-step integrator can advance these parameters stably with a
    /// plant tick of `dt_s` seconds. Call it once at start-up, after loading, with the
    /// tick the plant will be stepped with ([`crate::Plant::step`] itself never refuses a
    /// tick).
    ///
    /// The tick is split into `ceil(dt_s / integrator.max_substep_s)` sub-steps of length
    /// `h` (as `Plant::step` does). The explicit parts of the integrator are checked mode
    /// by mode, each as the linear map of one sub-step, which must not amplify (spectral
    /// radius <= 1) both at `h` and, as a safety margin, at
    /// [`STEP_SAFETY_FACTOR`]` * h`:
    /// - each actuator: motor current, speed and angle with the stiffest spring the
    ///   mechanism can meet at once (contacts, diaphragm spring, detent) — the back-EMF
    ///   and the springs are explicit, the current is implicit in `R`;
    /// - the driveline torsion spring with its explicit damping, on the lightest inertia
    ///   it can see (clutch open, top gear);
    /// - the explicit viscous drag of the engine side, and the road load's slope
    ///   `b + 2 c v` up to the top speed at the speed limit (the input shaft's oil drag
    ///   never reverses the shaft, [`crate::drag::OilDrag::decelerate`], at any step).
    ///
    /// The error names the keys that set the offending mode (the most decisive first),
    /// `dt_s` and the sub-step. Friction contacts, Coulomb friction and viscous terms of
    /// the actuators are implicit and need no check; the torque source is bounded.
    pub fn check_step(&self, dt_s: f64) -> Result<(), PlantError> {
        self.validate()?;
        if !is_valid_tick(dt_s) {
            return Err(PlantError::InvalidStep(dt_s));
        }
        let check = StepCheck {
            dt_s,
            h: dt_s / f64::from(substeps(dt_s, self.integrator.max_substep_s)),
            dissipation: self.integrator.dissipation,
        };
        for ((name, motor), (_, mechanism)) in
            self.motor.named().into_iter().zip(self.mechanism.named())
        {
            let actuator = check.actuator(self, name, motor, mechanism);
            check.motor_mode(&actuator)?;
            check.contact_mode(&actuator)?;
        }
        check.torsion_mode(self)?;
        if check.dissipation {
            check.viscous_drags(self)?;
        }
        Ok(())
    }

    /// The stiffest linear spring actuator `name` can meet at once: an end stop, plus the
    /// clutch springs at full travel (clutch), a gate wall (select), or the linkage and the
    /// detent (shift; the sleeve's own stops act through the linkage).
    fn mechanism_spring(&self, name: &str) -> MechanismSpring {
        match name {
            "clutch" => MechanismSpring {
                contacts: 1.0,
                // Validated parameters build their characteristic.
                extra_n_per_m: self.clutch.characteristic().map_or(0.0, |c| {
                    let m = &self.mechanism.clutch;
                    c.max_stiffness_n_per_m(m.stop_min_m, m.stop_max_m)
                }),
                extra_key: "clutch.clamp_force_n",
            },
            "select" => MechanismSpring {
                contacts: 2.0,
                extra_n_per_m: 0.0,
                extra_key: "",
            },
            _ => MechanismSpring {
                contacts: 1.0,
                extra_n_per_m: self.synchronizer.detent_stiffness_n_per_m
                    + self.synchronizer.linkage_stiffness_n_per_m,
                extra_key: "synchronizer.linkage_stiffness_n_per_m",
            },
        }
    }
}

/// The stiffest spring on one actuator's mechanism: `contacts` penalty contacts at once
/// plus a spring of its own (`extra_n_per_m`, set by `extra_key`).
struct MechanismSpring {
    /// Penalty contacts that can press at once.
    contacts: f64,
    /// The mechanism's own springs at their stiffest, N/m.
    extra_n_per_m: f64,
    /// The key that sets `extra_n_per_m` (empty when it is 0).
    extra_key: &'static str,
}

/// One actuator as the step check sees it: the motor and the mechanism referred to the
/// rotor.
struct ActuatorModes<'a> {
    /// `clutch`, `select` or `shift`.
    name: &'a str,
    /// Armature inductance, H.
    inductance_h: f64,
    /// Armature resistance (0 without dissipation), ohm.
    resistance_ohm: f64,
    /// Torque constant, N m/A.
    torque_constant: f64,
    /// Rotor plus mechanism inertia, kg m^2.
    inertia_kg_m2: f64,
    /// The mechanism's stiffest spring.
    spring: MechanismSpring,
    /// Contact stiffness, N/m.
    contact_n_per_m: f64,
    /// That spring at the rotor, N m/rad.
    stiffness_n_m_per_rad: f64,
}

impl ActuatorModes<'_> {
    /// The dotted key `{kind}.{name}.{leaf}` of this actuator (`motor.clutch.inductance_h`).
    fn key(&self, kind: &str, leaf: &str) -> String {
        format!("{kind}.{}.{leaf}", self.name)
    }

    /// One sub-step `h` of the actuator on a spring of `stiffness` N m/rad
    /// ([`actuator_map`]).
    fn map(&self, stiffness: f64, h: f64) -> [[f64; 3]; 3] {
        let (l, r, k, j) = (
            self.inductance_h,
            self.resistance_ohm,
            self.torque_constant,
            self.inertia_kg_m2,
        );
        actuator_map(l, r, k, j, stiffness, h)
    }
}

/// One run of [`PlantParams::check_step`]: the tick, its sub-step and whether the
/// dissipative terms are on.
struct StepCheck {
    /// The plant tick checked, s.
    dt_s: f64,
    /// Its sub-step, s.
    h: f64,
    /// `integrator.dissipation`.
    dissipation: bool,
}

impl StepCheck {
    /// Largest amplification over the actual sub-step and the safety sub-step.
    fn worst_rho<const N: usize>(&self, map: impl Fn(f64) -> [[f64; N]; N]) -> f64 {
        let h = self.h;
        spectral_radius(map(h)).max(spectral_radius(map(STEP_SAFETY_FACTOR * h)))
    }

    /// The error for `mode`, amplified by `rho`, set by `keys` (and the sub-step).
    fn unstable(&self, keys: &[&str], mode: String, rho: f64) -> PlantError {
        PlantError::UnstableStep {
            keys: keys
                .iter()
                .map(|k| (*k).to_owned())
                .chain(std::iter::once("integrator.max_substep_s".to_owned()))
                .collect(),
            dt_s: self.dt_s,
            substep_s: self.h,
            mode,
            reason: format!(
                "one sub-step multiplies it by up to {rho:.4} (> 1; checked at the sub-step \
                 and, as the safety margin, at {STEP_SAFETY_FACTOR} x the sub-step)"
            ),
        }
    }

    /// Actuator `name` with its motor and mechanism, referred to the rotor.
    fn actuator<'a>(
        &self,
        p: &PlantParams,
        name: &'a str,
        motor: &MotorParams,
        mechanism: &MechanismParams,
    ) -> ActuatorModes<'a> {
        let spring = p.mechanism_spring(name);
        let k_c = p.contact.stiffness_n_per_m;
        let r_mech = mechanism.ratio_m_per_rad;
        ActuatorModes {
            name,
            inductance_h: motor.inductance_h,
            resistance_ohm: if self.dissipation {
                motor.resistance_ohm
            } else {
                0.0
            },
            torque_constant: motor.torque_constant_n_m_per_a,
            inertia_kg_m2: motor.rotor_inertia_kg_m2 + mechanism.moving_mass_kg * r_mech * r_mech,
            stiffness_n_m_per_rad: r_mech * r_mech * (spring.contacts * k_c + spring.extra_n_per_m),
            spring,
            contact_n_per_m: k_c,
        }
    }

    /// The motor's electromechanical mode (current and speed, no spring).
    fn motor_mode(&self, a: &ActuatorModes<'_>) -> Result<(), PlantError> {
        let rho = self.worst_rho(|h| motor_map(a.map(0.0, h)));
        if !amplifies(rho) {
            return Ok(());
        }
        let keys = [
            a.key("motor", "torque_constant_n_m_per_a"),
            a.key("motor", "inductance_h"),
            a.key("motor", "rotor_inertia_kg_m2"),
            a.key("motor", "resistance_ohm"),
        ];
        let keys: Vec<&str> = keys.iter().map(String::as_str).collect();
        Err(self.unstable(
            &keys,
            format!(
                "{} motor's electromechanical mode (k / sqrt(L J) = {:.4e} rad/s)",
                a.name,
                a.torque_constant / (a.inductance_h * a.inertia_kg_m2).sqrt()
            ),
            rho,
        ))
    }

    /// The actuator's contact mode: the motor with the stiffest spring at once.
    fn contact_mode(&self, a: &ActuatorModes<'_>) -> Result<(), PlantError> {
        let rho = self.worst_rho(|h| a.map(a.stiffness_n_m_per_rad, h));
        if !amplifies(rho) {
            return Ok(());
        }
        let (ratio, inertia, mass) = (
            a.key("mechanism", "ratio_m_per_rad"),
            a.key("motor", "rotor_inertia_kg_m2"),
            a.key("mechanism", "moving_mass_kg"),
        );
        // The contacts or the mechanism's own spring first, whichever is stiffer.
        let spring = &a.spring;
        let mut keys = vec!["contact.stiffness_n_per_m"];
        if spring.extra_n_per_m > spring.contacts * a.contact_n_per_m {
            keys.insert(0, spring.extra_key);
        } else if spring.extra_n_per_m > 0.0 {
            keys.push(spring.extra_key);
        }
        keys.extend([ratio.as_str(), inertia.as_str(), mass.as_str()]);
        Err(self.unstable(
            &keys,
            format!(
                "{} actuator's contact mode (sqrt(K / J) = {:.4e} rad/s)",
                a.name,
                (a.stiffness_n_m_per_rad / a.inertia_kg_m2).sqrt()
            ),
            rho,
        ))
    }

    /// The driveline torsion spring on the lightest inertia it can see: the input shaft
    /// in top gear (the clutch open) against the output side.
    fn torsion_mode(&self, p: &PlantParams) -> Result<(), PlantError> {
        let sh = &p.shafts;
        // Top gear: validated ratios descend.
        let i_min = p.gears.ratios[4];
        let j_out = p.output_inertia_kg_m2();
        let j_in = sh.input_shaft_inertia_kg_m2 * i_min * i_min;
        let j_red = j_in * j_out / (j_in + j_out);
        let (k_t, c_t) = (
            sh.torsion_stiffness_n_m_per_rad,
            if self.dissipation {
                sh.torsion_damping_n_m_s_per_rad
            } else {
                0.0
            },
        );
        let rho = self.worst_rho(|h| spring_map(j_red, k_t, c_t, h));
        if !amplifies(rho) {
            return Ok(());
        }
        // The damping first when the spring alone would be stable.
        let stiff_alone = self.worst_rho(|h| spring_map(j_red, k_t, 0.0, h));
        let mut keys = vec![
            "shafts.torsion_stiffness_n_m_per_rad",
            "shafts.torsion_damping_n_m_s_per_rad",
        ];
        if stiff_alone <= 1.0 + STABILITY_TOLERANCE {
            keys.swap(0, 1);
        }
        keys.extend(["shafts.input_shaft_inertia_kg_m2", "gears.ratios"]);
        Err(self.unstable(
            &keys,
            format!(
                "driveline torsion mode in top gear with the clutch open \
                 (sqrt(K / J) = {:.4e} rad/s)",
                (k_t / j_red).sqrt()
            ),
            rho,
        ))
    }

    /// The explicit viscous drags: one sub-step multiplies the speed by `1 - h lambda`.
    fn viscous_drags(&self, p: &PlantParams) -> Result<(), PlantError> {
        let sh = &p.shafts;
        let v = &p.vehicle;
        let w_os_per_mps = p.output_rad_per_m();
        let j_out = p.output_inertia_kg_m2();
        let b_term = v.road_load_b_n_per_mps;
        let c_term = 2.0 * v.road_load_c_n_per_mps2 * p.top_speed_mps();
        // The larger of the road load's slope terms first.
        let (road_first, road_second) = if c_term > b_term {
            (
                "vehicle.road_load_c_n_per_mps2",
                "vehicle.road_load_b_n_per_mps",
            )
        } else {
            (
                "vehicle.road_load_b_n_per_mps",
                "vehicle.road_load_c_n_per_mps2",
            )
        };
        let drags: [(&[&str], &str, f64); 2] = [
            (
                &[
                    "shafts.engine_side_damping_n_m_s_per_rad",
                    "shafts.engine_side_inertia_kg_m2",
                ],
                "engine-side viscous drag",
                sh.engine_side_damping_n_m_s_per_rad / sh.engine_side_inertia_kg_m2,
            ),
            (
                &[road_first, road_second, "vehicle.mass_kg"],
                "road load up to the top speed",
                (b_term + c_term) / (w_os_per_mps * w_os_per_mps * j_out),
            ),
        ];
        for (keys, mode, lambda) in drags {
            let rho = self.worst_rho(|h| [[1.0 - h * lambda]]);
            if amplifies(rho) {
                return Err(self.unstable(keys, mode.to_owned(), rho));
            }
        }
        Ok(())
    }
}

/// Spectral radius of a small square matrix by Gelfand's formula
/// `rho(M) = lim ||M^n||^(1/n)`, evaluated at `n = 2^48` by repeated squaring with
/// rescaling (no eigen-decomposition; exact enough for a stability test). Non-finite
/// entries give infinity.
fn spectral_radius<const N: usize>(m: [[f64; N]; N]) -> f64 {
    let norm = |a: &[[f64; N]; N]| a.iter().flatten().fold(0.0_f64, |acc, x| acc.max(x.abs()));
    let mut a = m;
    let (mut log_rho, mut weight) = (0.0, 1.0);
    for _ in 0..48 {
        if a.iter().flatten().any(|x| !x.is_finite()) {
            return f64::INFINITY;
        }
        let s = norm(&a);
        if s == 0.0 {
            return 0.0;
        }
        log_rho += weight * s.ln();
        weight *= 0.5;
        let b = a.map(|row| row.map(|x| x / s));
        a = std::array::from_fn(|i| {
            std::array::from_fn(|j| (0..N).map(|k| b[i][k] * b[k][j]).sum())
        });
    }
    let s = norm(&a);
    if !s.is_finite() {
        return f64::INFINITY;
    }
    if s == 0.0 {
        return 0.0;
    }
    (log_rho + weight * s.ln()).exp()
}

/// One sub-step `h` of an actuator (motor current implicit in `r`, speed semi-implicit,
/// angle from the new speed; see [`crate::DcMotor::step`]) as a linear map of
/// `(current, speed, angle)`, with a spring of `stiffness` N m/rad on the rotor and no
/// viscous term (viscous terms are implicit and only damp).
fn actuator_map(l: f64, r: f64, k: f64, j: f64, stiffness: f64, h: f64) -> [[f64; 3]; 3] {
    let den = l + h * r;
    let (a, b) = (l / den, h * k / den);
    let w_i = h * k * a / j;
    let w_w = 1.0 - h * k * b / j;
    let w_th = -h * stiffness / j;
    [
        [a, -b, 0.0],
        [w_i, w_w, w_th],
        [h * w_i, h * w_w, 1.0 + h * w_th],
    ]
}

/// The electrical part alone: `(current, speed)` of an actuator's map `m` without a
/// spring.
fn motor_map(m: [[f64; 3]; 3]) -> [[f64; 2]; 2] {
    [[m[0][0], m[0][1]], [m[1][0], m[1][1]]]
}

/// Symplectic Euler of `J u' = -K phi - C u` with the damping explicit (the plant's
/// torsion spring-damper): a linear map of `(rate, twist)`.
fn spring_map(inertia: f64, stiffness: f64, damping: f64, h: f64) -> [[f64; 2]; 2] {
    let u_u = 1.0 - h * damping / inertia;
    let u_phi = -h * stiffness / inertia;
    [[u_u, u_phi], [h * u_u, 1.0 + h * u_phi]]
}
