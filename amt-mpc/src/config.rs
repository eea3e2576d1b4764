//! Parameters of the control-oriented model and the MPC settings, read from TOML.

use serde::{Deserialize, Serialize};

use amt_core::config::explain_serde_message as explain;
use amt_core::config::key_at;

/// The default configuration (`ctrl-rt/config/mpc.toml`), embedded at build time.
pub const DEFAULT_MPC_TOML: &str = include_str!("../config/mpc.toml");

/// Longest prediction horizon `mpc.horizon_steps`, control steps. The QP matrices grow
/// with its square (condensed) and the solve time with its cube; 200 steps is 0.2 s at
/// 1 kHz, ten times the paper's horizon.
pub const MAX_HORIZON_STEPS: usize = 200;

/// Most interior-point iterations `mpc.solver.max_iterations` may allow: a solve that has
/// not converged in 1000 iterations will not, and the cap bounds a step's worst case when
/// no time budget is set.
pub const MAX_SOLVER_ITERATIONS: u32 = 1000;

/// Most friction faces `model.clutch.friction_faces` (wet multi-plate packs).
pub const MAX_FRICTION_FACES: u32 = 32;

/// A configuration value that failed to parse or validate; names the offending key.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum MpcConfigError {
    /// The TOML did not parse or did not match the schema (unknown or missing key).
    #[error("mpc config: {0}")]
    Parse(String),
    /// A value is out of its allowed range.
    #[error("{key}: {reason}")]
    Invalid {
        /// Dotted key, e.g. `model.clutch.spring_stiffness_n_per_m`.
        key: String,
        /// What the value must satisfy.
        reason: String,
    },
}

fn invalid(key: &str, reason: &str) -> MpcConfigError {
    MpcConfigError::Invalid {
        key: key.to_string(),
        reason: reason.to_string(),
    }
}

fn positive(key: &str, v: f64) -> Result<(), MpcConfigError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(invalid(key, "must be > 0"))
    }
}

fn non_negative(key: &str, v: f64) -> Result<(), MpcConfigError> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(invalid(key, "must be >= 0"))
    }
}

/// One PMDC actuator motor and its linear mechanism (eq. 1 and 5).
#[derive(Clone, Copy, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct MotorParams {
    /// Armature resistance `R_a`, ohm.
    pub resistance_ohm: f64,
    /// Torque (and back-EMF) constant `k_t`, N m/A (= V s/rad).
    pub torque_constant_n_m_per_a: f64,
    /// Rotor and gear inertia at the motor shaft `J_m`, kg m^2.
    pub inertia_kg_m2: f64,
    /// Linear travel per motor radian `k_mech`, m/rad.
    pub mechanism_m_per_rad: f64,
    /// Motor speed limit (eq. 13-14), rad/s.
    pub speed_limit_rad_s: f64,
    /// Motor torque limit (eq. 15-17), N m.
    pub torque_limit_n_m: f64,
}

impl MotorParams {
    fn validate(&self, prefix: &str) -> Result<(), MpcConfigError> {
        positive(&format!("{prefix}.resistance_ohm"), self.resistance_ohm)?;
        positive(
            &format!("{prefix}.torque_constant_n_m_per_a"),
            self.torque_constant_n_m_per_a,
        )?;
        positive(&format!("{prefix}.inertia_kg_m2"), self.inertia_kg_m2)?;
        positive(
            &format!("{prefix}.mechanism_m_per_rad"),
            self.mechanism_m_per_rad,
        )?;
        positive(
            &format!("{prefix}.speed_limit_rad_s"),
            self.speed_limit_rad_s,
        )?;
        positive(&format!("{prefix}.torque_limit_n_m"), self.torque_limit_n_m)
    }
}

/// Dry clutch in the slipping state (eq. 2a, 2c, 2d).
#[derive(Clone, Copy, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ClutchParams {
    /// Diaphragm spring stiffness `k_spring`: clamp force per actuator travel, N/m.
    pub spring_stiffness_n_per_m: f64,
    /// Kinetic friction coefficient `mu_k`.
    pub kinetic_friction_coefficient: f64,
    /// Number of friction faces `n`.
    pub friction_faces: u32,
    /// Mean friction radius `R_mean`, m.
    pub mean_radius_m: f64,
    /// Slip speed below which the model takes the clutch as locked (no slip torque), rad/s.
    pub slip_dead_band_rad_s: f64,
}

/// Synchronizer loads on the shift actuator (eq. 3).
#[derive(Clone, Copy, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct SynchronizerParams {
    /// `k_sync` in `T_sync = k_sync * dx_sh/dt * slip`, N s^2 (N m per (m/s * rad/s)).
    pub sync_gain_n_s2: f64,
    /// `k_sleeve` in `F_load = ... + k_sleeve * slip`, N s/rad.
    pub sleeve_gain_n_s_per_rad: f64,
    /// Sleeve drag `B_sh`, N s/m.
    pub drag_n_s_per_m: f64,
    /// Sleeve displacement from neutral where the cone starts to act, m.
    pub contact_start_m: f64,
    /// Sleeve displacement from neutral where the dog teeth take over, m.
    pub contact_end_m: f64,
}

/// Nominal linkage friction, the exogenous inputs `F_fric,sel` and `F_fric,sh` (eq. 6d).
#[derive(Clone, Copy, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct FrictionParams {
    /// Coulomb friction of the select linkage, N.
    pub select_n: f64,
    /// Coulomb friction of the shift linkage, N.
    pub shift_n: f64,
    /// Speed scale of the smooth sign `tanh(w / scale)` applied to the friction, rad/s.
    pub sign_speed_scale_rad_s: f64,
}

/// Shafts, gears and the road-load law used to estimate `T_veh,L` (eq. 4).
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct DrivelineParams {
    /// Input side (clutch disc, input shaft, countershaft) inertia `J_is`, kg m^2.
    pub input_shaft_inertia_kg_m2: f64,
    /// Output shaft inertia with the vehicle referred to it `J_os`, kg m^2.
    pub output_shaft_inertia_kg_m2: f64,
    /// Gear ratios `i_g` (input speed / output speed), gears 1..=5.
    pub gear_ratios: Vec<f64>,
    /// Final drive ratio (output shaft speed / wheel speed).
    pub final_drive_ratio: f64,
    /// Wheel rolling radius, m.
    pub wheel_radius_m: f64,
    /// Road load constant term, N.
    pub road_load_f0_n: f64,
    /// Road load linear term, N/(m/s).
    pub road_load_f1_n_per_mps: f64,
    /// Road load quadratic term, N/(m/s)^2.
    pub road_load_f2_n_per_mps2: f64,
}

/// Everything the control-oriented model (paper section 4.1) needs.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ControlModelParams {
    /// Actuator supply voltage: the input bound of eq. 12, V.
    pub supply_voltage_v: f64,
    /// Clutch actuator motor.
    pub clutch_motor: MotorParams,
    /// Synchro-select actuator motor.
    pub select_motor: MotorParams,
    /// Synchro-shift actuator motor.
    pub shift_motor: MotorParams,
    /// Dry clutch.
    pub clutch: ClutchParams,
    /// Synchronizer.
    pub synchronizer: SynchronizerParams,
    /// Linkage friction.
    pub friction: FrictionParams,
    /// Shafts and vehicle load.
    pub driveline: DrivelineParams,
}

impl ControlModelParams {
    /// Motors in actuator order `[clutch, select, shift]`.
    pub fn motors(&self) -> [MotorParams; 3] {
        [self.clutch_motor, self.select_motor, self.shift_motor]
    }

    /// Checks every value; the error names the key (prefixed with `model.`).
    pub fn validate(&self) -> Result<(), MpcConfigError> {
        positive("model.supply_voltage_v", self.supply_voltage_v)?;
        self.clutch_motor.validate("model.clutch_motor")?;
        self.select_motor.validate("model.select_motor")?;
        self.shift_motor.validate("model.shift_motor")?;
        let c = &self.clutch;
        positive(
            "model.clutch.spring_stiffness_n_per_m",
            c.spring_stiffness_n_per_m,
        )?;
        positive(
            "model.clutch.kinetic_friction_coefficient",
            c.kinetic_friction_coefficient,
        )?;
        if !(1..=MAX_FRICTION_FACES).contains(&c.friction_faces) {
            return Err(invalid(
                "model.clutch.friction_faces",
                &format!(
                    "must be in [1, {MAX_FRICTION_FACES}], got {}",
                    c.friction_faces
                ),
            ));
        }
        positive("model.clutch.mean_radius_m", c.mean_radius_m)?;
        positive("model.clutch.slip_dead_band_rad_s", c.slip_dead_band_rad_s)?;
        let s = &self.synchronizer;
        non_negative("model.synchronizer.sync_gain_n_s2", s.sync_gain_n_s2)?;
        non_negative(
            "model.synchronizer.sleeve_gain_n_s_per_rad",
            s.sleeve_gain_n_s_per_rad,
        )?;
        non_negative("model.synchronizer.drag_n_s_per_m", s.drag_n_s_per_m)?;
        non_negative("model.synchronizer.contact_start_m", s.contact_start_m)?;
        if !(s.contact_end_m.is_finite() && s.contact_end_m > s.contact_start_m) {
            return Err(invalid(
                "model.synchronizer.contact_end_m",
                "must be > model.synchronizer.contact_start_m",
            ));
        }
        let f = &self.friction;
        non_negative("model.friction.select_n", f.select_n)?;
        non_negative("model.friction.shift_n", f.shift_n)?;
        positive(
            "model.friction.sign_speed_scale_rad_s",
            f.sign_speed_scale_rad_s,
        )?;
        let d = &self.driveline;
        positive(
            "model.driveline.input_shaft_inertia_kg_m2",
            d.input_shaft_inertia_kg_m2,
        )?;
        positive(
            "model.driveline.output_shaft_inertia_kg_m2",
            d.output_shaft_inertia_kg_m2,
        )?;
        if d.gear_ratios.is_empty() {
            return Err(invalid("model.driveline.gear_ratios", "must not be empty"));
        }
        for (i, r) in d.gear_ratios.iter().enumerate() {
            positive(&format!("model.driveline.gear_ratios[{i}]"), *r)?;
        }
        positive("model.driveline.final_drive_ratio", d.final_drive_ratio)?;
        positive("model.driveline.wheel_radius_m", d.wheel_radius_m)?;
        non_negative("model.driveline.road_load_f0_n", d.road_load_f0_n)?;
        non_negative(
            "model.driveline.road_load_f1_n_per_mps",
            d.road_load_f1_n_per_mps,
        )?;
        non_negative(
            "model.driveline.road_load_f2_n_per_mps2",
            d.road_load_f2_n_per_mps2,
        )
    }
}

/// How the QP is posed.
#[derive(Clone, Copy, Debug, Deserialize, Serialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum Formulation {
    /// Inputs only; states eliminated through the prediction matrices (eq. 9, 18).
    Condensed,
    /// Inputs and states as variables, dynamics as equality constraints (banded KKT).
    Sparse,
}

/// How the linearized continuous model is discretized.
#[derive(Clone, Copy, Debug, Deserialize, Serialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum Discretization {
    /// Forward Euler, as in the paper (eq. 8).
    Euler,
    /// Zero-order hold: matrix exponential of the augmented affine system.
    Exact,
}

/// Which QP solver runs behind the [`QpSolver`](super::QpSolver) seam.
#[derive(Clone, Copy, Debug, Deserialize, Serialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum Backend {
    /// Clarabel interior point (the reference).
    Clarabel,
    /// Structure-exploiting interior point, split into independent per-actuator groups
    /// whenever the linearized model decouples them: Riccati recursion per group when the
    /// horizon is unblocked and there is no input-rate weight, else the dense path.
    Fast,
    /// The fast backend forced onto its dense condensed path (for comparison).
    FastDense,
}

/// Solver tolerances and limits.
#[derive(Clone, Copy, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct SolverSettings {
    /// Interior-point iteration cap.
    pub max_iterations: u32,
    /// Feasibility and duality-gap tolerance.
    pub tolerance: f64,
    /// Clarabel: iterative refinement of KKT solves.
    pub clarabel_iterative_refinement: bool,
    /// Clarabel: Ruiz equilibration of the problem data.
    pub clarabel_equilibrate: bool,
    /// Fast backend: solve the groups of actuators the linearized model couples as
    /// separate QPs (exact; `false` solves one joint QP, to measure what the split buys).
    pub fast_split_groups: bool,
}

/// MPC horizon, weights, formulation and deadline policy.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct MpcSettings {
    /// Prediction horizon `N`, control steps, 1..=[`MAX_HORIZON_STEPS`].
    pub horizon_steps: usize,
    /// Output weight per mm^2 of position error `[clutch, select, shift]`.
    pub output_weight_per_mm2: [f64; 3],
    /// Input weight per V^2 on the deviation from the holding voltage; > 0 makes the QP
    /// strictly convex.
    pub input_weight_per_v2: [f64; 3],
    /// Input-rate weight per V^2 (0 = off).
    pub input_rate_weight_per_v2: [f64; 3],
    /// QP formulation.
    pub formulation: Formulation,
    /// Discretization of the linearized model.
    pub discretization: Discretization,
    /// QP backend.
    pub backend: Backend,
    /// Solve time budget per step, s (0 = no check).
    pub time_budget_s: f64,
    /// Move-blocking lengths, each >= 1, summing to `horizon_steps`; empty = one block per
    /// step.
    pub move_blocks: Vec<usize>,
    /// Fallback PD law: volts per metre of position error.
    pub fallback_kp_v_per_m: [f64; 3],
    /// Fallback PD law: volts per rad/s of motor speed (damping).
    pub fallback_kd_v_s_per_rad: [f64; 3],
    /// Solver limits.
    pub solver: SolverSettings,
}

impl MpcSettings {
    /// Block lengths actually used (one step per block when `move_blocks` is empty).
    pub fn block_lengths(&self) -> Vec<usize> {
        if self.move_blocks.is_empty() {
            vec![1; self.horizon_steps]
        } else {
            self.move_blocks.clone()
        }
    }

    /// Checks every value; the error names the key (prefixed with `mpc.`).
    pub fn validate(&self) -> Result<(), MpcConfigError> {
        if !(1..=MAX_HORIZON_STEPS).contains(&self.horizon_steps) {
            return Err(invalid(
                "mpc.horizon_steps",
                &format!(
                    "must be in 1..={MAX_HORIZON_STEPS}, got {}",
                    self.horizon_steps
                ),
            ));
        }
        for i in 0..3 {
            non_negative(
                &format!("mpc.output_weight_per_mm2[{i}]"),
                self.output_weight_per_mm2[i],
            )?;
            positive(
                &format!("mpc.input_weight_per_v2[{i}]"),
                self.input_weight_per_v2[i],
            )
            .map_err(|_| {
                invalid(
                    &format!("mpc.input_weight_per_v2[{i}]"),
                    "must be > 0 (keeps the QP strictly convex)",
                )
            })?;
            non_negative(
                &format!("mpc.input_rate_weight_per_v2[{i}]"),
                self.input_rate_weight_per_v2[i],
            )?;
            non_negative(
                &format!("mpc.fallback_kp_v_per_m[{i}]"),
                self.fallback_kp_v_per_m[i],
            )?;
            non_negative(
                &format!("mpc.fallback_kd_v_s_per_rad[{i}]"),
                self.fallback_kd_v_s_per_rad[i],
            )?;
        }
        non_negative("mpc.time_budget_s", self.time_budget_s)?;
        self.validate_move_blocks()?;
        if matches!(self.backend, Backend::Fast | Backend::FastDense)
            && self.formulation == Formulation::Sparse
        {
            return Err(invalid(
                "mpc.formulation",
                "the fast backend needs \"condensed\"",
            ));
        }
        if !(1..=MAX_SOLVER_ITERATIONS).contains(&self.solver.max_iterations) {
            return Err(invalid(
                "mpc.solver.max_iterations",
                &format!(
                    "must be in 1..={MAX_SOLVER_ITERATIONS}, got {}",
                    self.solver.max_iterations
                ),
            ));
        }
        positive("mpc.solver.tolerance", self.solver.tolerance)
    }

    /// Each block in `1..=horizon_steps`, the sum (checked: no wrap-around) equal to the
    /// horizon, so there are at most `horizon_steps` blocks.
    fn validate_move_blocks(&self) -> Result<(), MpcConfigError> {
        if self.move_blocks.is_empty() {
            return Ok(());
        }
        let n = self.horizon_steps;
        let mut sum: usize = 0;
        for (i, &len) in self.move_blocks.iter().enumerate() {
            let key = format!("mpc.move_blocks[{i}]");
            if !(1..=n).contains(&len) {
                return Err(invalid(
                    &key,
                    &format!("every block must be 1..=mpc.horizon_steps ({n}) steps, got {len}"),
                ));
            }
            sum = match sum.checked_add(len) {
                Some(s) if s <= n => s,
                _ => {
                    return Err(invalid(
                        "mpc.move_blocks",
                        &format!(
                            "must sum to mpc.horizon_steps ({n}): blocks 0..={i} already exceed it"
                        ),
                    ));
                }
            };
        }
        if sum != n {
            return Err(invalid(
                "mpc.move_blocks",
                &format!("must sum to mpc.horizon_steps ({n}), got {sum}"),
            ));
        }
        Ok(())
    }
}

/// The whole MPC configuration file: `[model]` and `[mpc]`.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct MpcConfig {
    /// Control-oriented model parameters.
    pub model: ControlModelParams,
    /// MPC settings.
    pub mpc: MpcSettings,
}

impl MpcConfig {
    /// Parses and validates a TOML document.
    pub fn from_toml_str(text: &str) -> Result<Self, MpcConfigError> {
        let de = toml::de::Deserializer::parse(text).map_err(|e| {
            let key = e.span().and_then(|span| key_at(text, span.start));
            MpcConfigError::Parse(match key {
                Some(key) => format!("{key}: {}", e.message()),
                None => e.message().to_owned(),
            })
        })?;
        let cfg: MpcConfig = serde_path_to_error::deserialize(de).map_err(|e| {
            let path = e.path().to_string();
            let message = explain(e.into_inner().message());
            MpcConfigError::Parse(format!("{path}: {message}"))
        })?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// The embedded default ([`DEFAULT_MPC_TOML`]).
    pub fn default_config() -> Result<Self, MpcConfigError> {
        Self::from_toml_str(DEFAULT_MPC_TOML)
    }

    /// Validates both sections.
    pub fn validate(&self) -> Result<(), MpcConfigError> {
        self.model.validate()?;
        self.mpc.validate()
    }
}
