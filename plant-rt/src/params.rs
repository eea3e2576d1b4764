//! Plant parameters, loaded from TOML (`config/plant.toml`).
//!
//! Every physical value of the plant lives here with its unit in the key name; the TOML file
//! carries the source or derivation of each one. Every key is required, unknown keys are
//! rejected, and every error names the dotted key (`clutch.spring_n_per_m: must be > 0`).

use serde::Deserialize;
use thiserror::Error;

/// The default plant, embedded at build time.
pub const DEFAULT_PLANT_TOML: &str = include_str!("../config/plant.toml");

/// A plant parameter file could not be loaded.
#[derive(Clone, Debug, Error, PartialEq)]
pub enum ParamsError {
    /// The TOML did not parse or did not match the schema (missing/unknown key, wrong type).
    #[error("{key}: {message}")]
    Parse {
        /// Dotted path of the offending key, as far as the parser located it
        /// (`<document>` when it could not be located).
        key: String,
        /// What the parser said.
        message: String,
    },
    /// A value parsed but is out of range or inconsistent with another value.
    #[error("{key}: {reason}")]
    Invalid {
        /// Dotted path of the offending key.
        key: String,
        /// Why it is invalid.
        reason: String,
    },
}

/// All parameters of the detailed AMT plant.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlantParams {
    /// Actuator supply.
    pub supply: SupplyParams,
    /// PMDC motors `clutch`, `select`, `shift`.
    pub motor: ActuatorSet<MotorParams>,
    /// Linear mechanisms driven by the motors.
    pub mechanism: ActuatorSet<MechanismParams>,
    /// Stiff penalty contacts (end stops, gate walls, blocker ring, dog clash).
    pub contact: ContactParams,
    /// Dry clutch.
    pub clutch: ClutchParams,
    /// Select mechanism (gates and interlock).
    pub select: SelectParams,
    /// Gear ratios and which sleeve carries which gear.
    pub gears: GearParams,
    /// The three identical double-sided synchronizers.
    pub synchronizer: SynchronizerParams,
    /// Shaft inertias, drag, torsional compliance.
    pub shafts: ShaftParams,
    /// Longitudinal vehicle.
    pub vehicle: VehicleParams,
    /// P2 hybrid torque source (engine + e-motor on the clutch input side).
    pub powertrain: PowertrainParams,
    /// Driver model (speed-trace follower).
    pub driver: DriverParams,
    /// Fixed-step integrator settings.
    pub integrator: IntegratorParams,
}

/// One value per actuator, in the order of `ipc_types::{CLUTCH, SELECT, SHIFT}`.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ActuatorSet<T> {
    /// Clutch actuator.
    pub clutch: T,
    /// Synchro-select actuator.
    pub select: T,
    /// Synchro-shift actuator.
    pub shift: T,
}

impl<T: Clone> ActuatorSet<T> {
    /// The three values as an array `[clutch, select, shift]`.
    pub fn to_array(&self) -> [T; 3] {
        [self.clutch.clone(), self.select.clone(), self.shift.clone()]
    }
}

/// Actuator supply.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SupplyParams {
    /// Supply voltage, V: commands beyond +- this are clamped (and counted).
    pub voltage_v: f64,
}

/// A permanent-magnet DC motor (paper eq. 1).
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MotorParams {
    /// Armature resistance `R_a`, ohm.
    pub resistance_ohm: f64,
    /// Armature inductance `L_a`, H.
    pub inductance_h: f64,
    /// Torque constant = back-EMF constant `k_t`, N m/A (= V s/rad).
    pub torque_constant_n_m_per_a: f64,
    /// Rotor inertia (plus gear train referred to the motor), kg m^2.
    pub rotor_inertia_kg_m2: f64,
    /// Bearing viscous friction, N m s/rad.
    pub viscous_friction_n_m_s_per_rad: f64,
}

/// A linear mechanism `dx/dt = k_mech w` (paper eq. 1c) with its load-independent losses.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MechanismParams {
    /// Reduction `k_mech`, m of travel per rad of motor rotation.
    pub ratio_m_per_rad: f64,
    /// Translating mass (fork, rail, sleeve, bearing), kg; added to the motor inertia as
    /// `m k_mech^2`.
    pub moving_mass_kg: f64,
    /// Coulomb friction of the linkage, N.
    pub coulomb_friction_n: f64,
    /// Viscous drag of the linkage, N s/m (for the shift actuator this is `B_sh` of eq. 3b).
    pub viscous_friction_n_s_per_m: f64,
    /// Lower mechanical end stop, m.
    pub stop_min_m: f64,
    /// Upper mechanical end stop, m.
    pub stop_max_m: f64,
}

/// Penalty contacts: stiff spring-dampers used for every hard stop in the mechanisms.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ContactParams {
    /// Contact stiffness, N/m.
    pub stiffness_n_per_m: f64,
    /// Contact damping while penetrating, N s/m.
    pub damping_n_s_per_m: f64,
}

/// Dry clutch (paper eq. 2).
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ClutchParams {
    /// Diaphragm spring rate `k_spring`: `F_N = k_spring x_cl`, N/m.
    pub spring_n_per_m: f64,
    /// Static friction coefficient (sticking capacity).
    pub mu_static: f64,
    /// Kinetic friction coefficient (slipping torque), `< mu_static`.
    pub mu_kinetic: f64,
    /// Number of friction faces `n`.
    pub faces: f64,
    /// Mean friction radius `R_mean`, m.
    pub mean_radius_m: f64,
    /// Actuator position of the fully engaged clutch (used for the initial condition), m.
    pub engaged_position_m: f64,
}

/// Select mechanism: gate positions and the gate interlock.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SelectParams {
    /// Select positions of gates A, B, C (sleeves 0, 1, 2), m, strictly increasing.
    pub gate_positions_m: [f64; 3],
    /// Half width of a gate: the finger is "in" gate g while `|x_sel - gate_g| <= this`, m.
    pub gate_half_width_m: f64,
    /// Shift-neutral window: the selector may cross gates only while `|x_sh| <= this`, and
    /// outside a gate the shift finger is stopped by the gate plate at `+- this`, m.
    pub shift_neutral_window_m: f64,
}

/// Gearbox ratios and layout.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GearParams {
    /// Ratios `i_k = w_input / w_output` of gears 1..=5, strictly descending.
    pub ratios: [f64; 5],
    /// Final drive ratio (output shaft speed / wheel speed).
    pub final_drive_ratio: f64,
    /// Gear engaged when sleeve A, B, C moves to `+x_sh` (0 = side unused).
    pub sleeve_plus_gear: [i32; 3],
    /// Gear engaged when sleeve A, B, C moves to `-x_sh` (0 = side unused).
    pub sleeve_minus_gear: [i32; 3],
}

/// Synchronizer geometry and friction (Lovas 2006 phases). Positions are sleeve travel
/// `s = |x_sh|` from neutral.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SynchronizerParams {
    /// Cone half angle, deg.
    pub cone_angle_deg: f64,
    /// Cone friction coefficient.
    pub cone_friction: f64,
    /// Mean cone radius, m.
    pub cone_radius_m: f64,
    /// Detent spring rate (acts on the shift finger around neutral), N/m.
    pub detent_stiffness_n_per_m: f64,
    /// Detent width: triangular detent profile over `|x| < width`, peak at `width/2`, m.
    pub detent_width_m: f64,
    /// Sleeve travel at ring contact (sleeve-to-ring gap), m.
    pub ring_contact_m: f64,
    /// Sleeve travel at which the sleeve teeth meet the gear's dog teeth (sleeve-to-gear
    /// gap), m. From here on torque can pass.
    pub dog_contact_m: f64,
    /// Sleeve travel from which the gear counts as fully engaged, m.
    pub engaged_m: f64,
    /// Nominal engaged position (where the shift actuator rests in gear), m.
    pub gear_position_m: f64,
    /// Sleeve end stop, m.
    pub end_stop_m: f64,
    /// Slip below which the ring counts as synchronized and lets the sleeve index, rad/s
    /// (output-shaft side).
    pub sync_speed_tolerance_rad_s: f64,
    /// Slip above which the dog teeth clash (block) at `dog_contact_m`, rad/s.
    pub clash_speed_rad_s: f64,
    /// Axial force needed to index the ring and pass it (also the residual cone load
    /// during indexing), N.
    pub index_force_n: f64,
    /// Friction coefficient on loaded dog-tooth flanks (resists shifting out under torque).
    pub dog_friction: f64,
    /// Pitch radius of the dog teeth, m.
    pub dog_radius_m: f64,
}

/// Shafts (paper eq. 4).
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ShaftParams {
    /// `J_i`: engine + e-motor + flywheel + pressure plate, kg m^2.
    pub engine_side_inertia_kg_m2: f64,
    /// `J_is`: clutch disc + countershaft + gear wheels referred to it, kg m^2.
    pub input_shaft_inertia_kg_m2: f64,
    /// `J_os`: output shaft + sleeves + differential (without wheels), kg m^2.
    pub output_shaft_inertia_kg_m2: f64,
    /// `B_i`: viscous drag on the engine side, N m s/rad.
    pub engine_side_damping_n_m_s_per_rad: f64,
    /// `B_is`: gearbox churning on the input shaft, N m s/rad.
    pub input_shaft_damping_n_m_s_per_rad: f64,
    /// Torsional stiffness between engaged gear and output shaft (lumped driveline,
    /// referred to the gearbox output), N m/rad.
    pub torsion_stiffness_n_m_per_rad: f64,
    /// Torsional damping of the same spring, N m s/rad.
    pub torsion_damping_n_m_s_per_rad: f64,
}

/// Longitudinal vehicle with road load `F = a + b v + c v^2`.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VehicleParams {
    /// Vehicle mass, kg.
    pub mass_kg: f64,
    /// Wheel rolling radius, m.
    pub wheel_radius_m: f64,
    /// Inertia of all four wheels, kg m^2.
    pub wheel_inertia_kg_m2: f64,
    /// Road-load constant term `a` (rolling), N.
    pub road_load_a_n: f64,
    /// Road-load linear term `b`, N/(m/s).
    pub road_load_b_n_per_mps: f64,
    /// Road-load quadratic term `c` (aero), N/(m/s)^2.
    pub road_load_c_n_per_mps2: f64,
    /// Friction brake force at full brake pedal, N.
    pub brake_force_max_n: f64,
}

/// P2 hybrid torque source on the clutch input side.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PowertrainParams {
    /// Engine full-load torque (flat between idle and the speed limit), N m.
    pub engine_max_torque_n_m: f64,
    /// Engine idle speed: the engine adds torque only above it (below, the P2 disconnect
    /// clutch is taken as open and the e-motor drives alone), rad/s.
    pub engine_idle_rad_s: f64,
    /// Speed limit of engine and e-motor: torque fades to 0 over the last 5 %, rad/s.
    pub speed_limit_rad_s: f64,
    /// E-motor peak torque, N m.
    pub emotor_peak_torque_n_m: f64,
    /// E-motor peak power, W.
    pub emotor_power_w: f64,
    /// Combined torque limit (clutch protection), N m.
    pub combined_max_torque_n_m: f64,
    /// Overrun (engine drag + light regen) torque at zero pedal above idle, N m.
    pub overrun_torque_n_m: f64,
    /// Torque-cut ramp rate: fraction of the demanded torque removed/restored per s, 1/s.
    pub torque_cut_rate_per_s: f64,
}

/// Driver: PID on the speed error plus feed-forward of the trace acceleration.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DriverParams {
    /// Proportional gain, pedal per m/s of speed error.
    pub kp_per_mps: f64,
    /// Integral gain, pedal per m of integrated error.
    pub ki_per_m: f64,
    /// Derivative gain, pedal per m/s^2 of error rate.
    pub kd_per_mps2: f64,
    /// Feed-forward of the target acceleration, pedal per m/s^2.
    pub kff_per_mps2: f64,
    /// Brake pedal held at standstill when the target is 0 (keeps the car parked), 0..=1.
    pub standstill_brake: f64,
}

/// Fixed-step integrator.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IntegratorParams {
    /// Largest sub-step, s: each tick `dt` is split into `ceil(dt / max_substep_s)` equal
    /// sub-steps.
    pub max_substep_s: f64,
    /// Projected Gauss-Seidel sweeps over the friction contacts per sub-step.
    pub friction_iterations: u32,
    /// Test switch: `false` removes every dissipative term (resistances, damping, linkage
    /// friction, road load, overrun torque) to check energy conservation. Keep `true`.
    pub dissipation: bool,
}

fn invalid(key: &str, reason: impl Into<String>) -> ParamsError {
    ParamsError::Invalid {
        key: key.to_owned(),
        reason: reason.into(),
    }
}

fn positive(key: &str, v: f64) -> Result<(), ParamsError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(invalid(key, format!("must be > 0 (got {v})")))
    }
}

fn non_negative(key: &str, v: f64) -> Result<(), ParamsError> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(invalid(key, format!("must be >= 0 (got {v})")))
    }
}

fn finite(key: &str, v: f64) -> Result<(), ParamsError> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(invalid(key, format!("must be finite (got {v})")))
    }
}

fn unit_interval(key: &str, v: f64) -> Result<(), ParamsError> {
    if (0.0..=1.0).contains(&v) {
        Ok(())
    } else {
        Err(invalid(key, format!("must be in 0..=1 (got {v})")))
    }
}

/// Dotted section path of the table that contains byte `offset` of `doc`
/// (the last `[header]` before it), used to name the key in parser errors.
fn section_at(doc: &str, offset: usize) -> Option<String> {
    // The parser points a missing field at its table header: include that line.
    let offset = offset.min(doc.len());
    let line_end = doc
        .get(offset..)
        .and_then(|rest| rest.find('\n'))
        .map_or(doc.len(), |n| offset + n);
    let head = doc.get(..line_end)?;
    head.lines().rev().find_map(|line| {
        let t = line.trim();
        (t.starts_with('[') && t.ends_with(']'))
            .then(|| t.trim_matches(|c| c == '[' || c == ']').trim().to_owned())
    })
}

fn parse_error(doc: &str, err: &toml::de::Error) -> ParamsError {
    let message = err.message().to_owned();
    let section = err.span().and_then(|span| section_at(doc, span.start));
    // serde names the field in backticks (`missing field `x``, `unknown field `x``).
    let field = message.split('`').nth(1).map(str::to_owned);
    let key = match (section, field) {
        (Some(s), Some(f)) => format!("{s}.{f}"),
        (Some(s), None) => s,
        (None, Some(f)) => f,
        (None, None) => "<document>".to_owned(),
    };
    ParamsError::Parse { key, message }
}

impl PlantParams {
    /// Parses and validates a plant parameter file.
    pub fn from_toml_str(s: &str) -> Result<Self, ParamsError> {
        let params: PlantParams = toml::from_str(s).map_err(|e| parse_error(s, &e))?;
        params.validate()?;
        Ok(params)
    }

    /// The embedded default plant ([`DEFAULT_PLANT_TOML`]); a test checks that it loads.
    #[allow(clippy::expect_used)] // The embedded file is fixed at build time and tested.
    pub fn default_embedded() -> Self {
        Self::from_toml_str(DEFAULT_PLANT_TOML).expect("embedded config/plant.toml is valid")
    }

    /// Checks ranges and consistency; the error names the offending key.
    pub fn validate(&self) -> Result<(), ParamsError> {
        positive("supply.voltage_v", self.supply.voltage_v)?;
        for (name, m) in [
            ("clutch", &self.motor.clutch),
            ("select", &self.motor.select),
            ("shift", &self.motor.shift),
        ] {
            positive(&format!("motor.{name}.resistance_ohm"), m.resistance_ohm)?;
            positive(&format!("motor.{name}.inductance_h"), m.inductance_h)?;
            positive(
                &format!("motor.{name}.torque_constant_n_m_per_a"),
                m.torque_constant_n_m_per_a,
            )?;
            positive(
                &format!("motor.{name}.rotor_inertia_kg_m2"),
                m.rotor_inertia_kg_m2,
            )?;
            non_negative(
                &format!("motor.{name}.viscous_friction_n_m_s_per_rad"),
                m.viscous_friction_n_m_s_per_rad,
            )?;
        }
        for (name, m) in [
            ("clutch", &self.mechanism.clutch),
            ("select", &self.mechanism.select),
            ("shift", &self.mechanism.shift),
        ] {
            positive(
                &format!("mechanism.{name}.ratio_m_per_rad"),
                m.ratio_m_per_rad,
            )?;
            non_negative(
                &format!("mechanism.{name}.moving_mass_kg"),
                m.moving_mass_kg,
            )?;
            non_negative(
                &format!("mechanism.{name}.coulomb_friction_n"),
                m.coulomb_friction_n,
            )?;
            non_negative(
                &format!("mechanism.{name}.viscous_friction_n_s_per_m"),
                m.viscous_friction_n_s_per_m,
            )?;
            finite(&format!("mechanism.{name}.stop_min_m"), m.stop_min_m)?;
            finite(&format!("mechanism.{name}.stop_max_m"), m.stop_max_m)?;
            if m.stop_max_m <= m.stop_min_m {
                return Err(invalid(
                    &format!("mechanism.{name}.stop_max_m"),
                    "must be > stop_min_m",
                ));
            }
        }
        positive("contact.stiffness_n_per_m", self.contact.stiffness_n_per_m)?;
        non_negative("contact.damping_n_s_per_m", self.contact.damping_n_s_per_m)?;

        let c = &self.clutch;
        positive("clutch.spring_n_per_m", c.spring_n_per_m)?;
        positive("clutch.mu_static", c.mu_static)?;
        positive("clutch.mu_kinetic", c.mu_kinetic)?;
        if c.mu_kinetic > c.mu_static {
            return Err(invalid("clutch.mu_kinetic", "must be <= clutch.mu_static"));
        }
        positive("clutch.faces", c.faces)?;
        positive("clutch.mean_radius_m", c.mean_radius_m)?;
        positive("clutch.engaged_position_m", c.engaged_position_m)?;
        if c.engaged_position_m >= self.mechanism.clutch.stop_max_m
            || self.mechanism.clutch.stop_min_m > 0.0
        {
            return Err(invalid(
                "clutch.engaged_position_m",
                "must lie inside mechanism.clutch.stop_min_m..stop_max_m (and stop_min_m <= 0)",
            ));
        }

        let s = &self.select;
        positive("select.gate_half_width_m", s.gate_half_width_m)?;
        positive("select.shift_neutral_window_m", s.shift_neutral_window_m)?;
        for (g, p) in s.gate_positions_m.iter().enumerate() {
            finite(&format!("select.gate_positions_m[{g}]"), *p)?;
        }
        for g in 1..3 {
            let (a, b) = (s.gate_positions_m[g - 1], s.gate_positions_m[g]);
            if b - a <= 2.0 * s.gate_half_width_m {
                return Err(invalid(
                    "select.gate_positions_m",
                    "gates must be strictly increasing and more than 2 * gate_half_width_m apart",
                ));
            }
        }
        let sel = &self.mechanism.select;
        if s.gate_positions_m[0] - s.gate_half_width_m < sel.stop_min_m
            || s.gate_positions_m[2] + s.gate_half_width_m > sel.stop_max_m
        {
            return Err(invalid(
                "mechanism.select.stop_min_m",
                "end stops must enclose every gate",
            ));
        }

        let g = &self.gears;
        for (k, r) in g.ratios.iter().enumerate() {
            positive(&format!("gears.ratios[{k}]"), *r)?;
        }
        if g.ratios.windows(2).any(|w| w[1] >= w[0]) {
            return Err(invalid(
                "gears.ratios",
                "must be strictly descending (gear 1 lowest)",
            ));
        }
        positive("gears.final_drive_ratio", g.final_drive_ratio)?;
        let mut seen = [0u32; 6];
        for (key, list) in [
            ("gears.sleeve_plus_gear", &g.sleeve_plus_gear),
            ("gears.sleeve_minus_gear", &g.sleeve_minus_gear),
        ] {
            for &gear in list.iter() {
                let slot = usize::try_from(gear).ok().and_then(|i| seen.get_mut(i));
                match slot {
                    Some(n) => *n += 1,
                    None => return Err(invalid(key, format!("gear {gear} is not in 0..=5"))),
                }
            }
        }
        if seen[1..].iter().any(|&n| n != 1) {
            return Err(invalid(
                "gears.sleeve_plus_gear",
                "each gear 1..=5 must sit on exactly one sleeve side",
            ));
        }

        let y = &self.synchronizer;
        positive("synchronizer.cone_angle_deg", y.cone_angle_deg)?;
        if y.cone_angle_deg >= 45.0 {
            return Err(invalid("synchronizer.cone_angle_deg", "must be < 45"));
        }
        positive("synchronizer.cone_friction", y.cone_friction)?;
        positive("synchronizer.cone_radius_m", y.cone_radius_m)?;
        non_negative(
            "synchronizer.detent_stiffness_n_per_m",
            y.detent_stiffness_n_per_m,
        )?;
        positive("synchronizer.detent_width_m", y.detent_width_m)?;
        positive(
            "synchronizer.sync_speed_tolerance_rad_s",
            y.sync_speed_tolerance_rad_s,
        )?;
        positive("synchronizer.clash_speed_rad_s", y.clash_speed_rad_s)?;
        if y.clash_speed_rad_s < y.sync_speed_tolerance_rad_s {
            return Err(invalid(
                "synchronizer.clash_speed_rad_s",
                "must be >= sync_speed_tolerance_rad_s",
            ));
        }
        non_negative("synchronizer.index_force_n", y.index_force_n)?;
        non_negative("synchronizer.dog_friction", y.dog_friction)?;
        positive("synchronizer.dog_radius_m", y.dog_radius_m)?;
        let order = [
            ("synchronizer.detent_width_m", y.detent_width_m),
            ("synchronizer.ring_contact_m", y.ring_contact_m),
            ("synchronizer.dog_contact_m", y.dog_contact_m),
            ("synchronizer.engaged_m", y.engaged_m),
            ("synchronizer.gear_position_m", y.gear_position_m),
            ("synchronizer.end_stop_m", y.end_stop_m),
        ];
        for w in order.windows(2) {
            let ((_, a), (kb, b)) = (w[0], w[1]);
            if !(b.is_finite() && b > a) {
                return Err(invalid(
                    kb,
                    format!(
                        "must be > {} (positions along the sleeve travel must increase)",
                        w[0].0
                    ),
                ));
            }
        }
        if s.shift_neutral_window_m > y.detent_width_m {
            return Err(invalid(
                "select.shift_neutral_window_m",
                "must be <= synchronizer.detent_width_m",
            ));
        }
        let sh = &self.mechanism.shift;
        if sh.stop_min_m > -y.end_stop_m || sh.stop_max_m < y.end_stop_m {
            return Err(invalid(
                "mechanism.shift.stop_max_m",
                "shift stops must not be inside +- synchronizer.end_stop_m",
            ));
        }

        let h = &self.shafts;
        positive(
            "shafts.engine_side_inertia_kg_m2",
            h.engine_side_inertia_kg_m2,
        )?;
        positive(
            "shafts.input_shaft_inertia_kg_m2",
            h.input_shaft_inertia_kg_m2,
        )?;
        positive(
            "shafts.output_shaft_inertia_kg_m2",
            h.output_shaft_inertia_kg_m2,
        )?;
        non_negative(
            "shafts.engine_side_damping_n_m_s_per_rad",
            h.engine_side_damping_n_m_s_per_rad,
        )?;
        non_negative(
            "shafts.input_shaft_damping_n_m_s_per_rad",
            h.input_shaft_damping_n_m_s_per_rad,
        )?;
        positive(
            "shafts.torsion_stiffness_n_m_per_rad",
            h.torsion_stiffness_n_m_per_rad,
        )?;
        non_negative(
            "shafts.torsion_damping_n_m_s_per_rad",
            h.torsion_damping_n_m_s_per_rad,
        )?;

        let v = &self.vehicle;
        positive("vehicle.mass_kg", v.mass_kg)?;
        positive("vehicle.wheel_radius_m", v.wheel_radius_m)?;
        non_negative("vehicle.wheel_inertia_kg_m2", v.wheel_inertia_kg_m2)?;
        non_negative("vehicle.road_load_a_n", v.road_load_a_n)?;
        non_negative("vehicle.road_load_b_n_per_mps", v.road_load_b_n_per_mps)?;
        non_negative("vehicle.road_load_c_n_per_mps2", v.road_load_c_n_per_mps2)?;
        non_negative("vehicle.brake_force_max_n", v.brake_force_max_n)?;

        let p = &self.powertrain;
        non_negative("powertrain.engine_max_torque_n_m", p.engine_max_torque_n_m)?;
        positive("powertrain.engine_idle_rad_s", p.engine_idle_rad_s)?;
        positive("powertrain.speed_limit_rad_s", p.speed_limit_rad_s)?;
        if p.speed_limit_rad_s <= p.engine_idle_rad_s {
            return Err(invalid(
                "powertrain.speed_limit_rad_s",
                "must be > engine_idle_rad_s",
            ));
        }
        non_negative(
            "powertrain.emotor_peak_torque_n_m",
            p.emotor_peak_torque_n_m,
        )?;
        non_negative("powertrain.emotor_power_w", p.emotor_power_w)?;
        positive(
            "powertrain.combined_max_torque_n_m",
            p.combined_max_torque_n_m,
        )?;
        non_negative("powertrain.overrun_torque_n_m", p.overrun_torque_n_m)?;
        positive("powertrain.torque_cut_rate_per_s", p.torque_cut_rate_per_s)?;

        let d = &self.driver;
        non_negative("driver.kp_per_mps", d.kp_per_mps)?;
        non_negative("driver.ki_per_m", d.ki_per_m)?;
        non_negative("driver.kd_per_mps2", d.kd_per_mps2)?;
        non_negative("driver.kff_per_mps2", d.kff_per_mps2)?;
        unit_interval("driver.standstill_brake", d.standstill_brake)?;

        let i = &self.integrator;
        positive("integrator.max_substep_s", i.max_substep_s)?;
        if i.max_substep_s > 1e-3 {
            return Err(invalid(
                "integrator.max_substep_s",
                "must be <= 1e-3 s (electrical time constants)",
            ));
        }
        if i.friction_iterations == 0 || i.friction_iterations > 64 {
            return Err(invalid(
                "integrator.friction_iterations",
                "must be in 1..=64",
            ));
        }
        Ok(())
    }
}
