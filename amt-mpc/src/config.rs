//! What the MPC alone needs, read from TOML (`mpc.toml`): the control-oriented model's
//! clutch, synchronizer, friction and driveline, the motor limits of the QP and the MPC
//! settings. The supply voltage and the motor and mechanism constants are the TCU's
//! calibration ([`amt_core::controller::ActuatorCalibration`], `ctrl.toml`), which the
//! PID uses too; [`crate::MpcController::new`] takes both.

use amt_core::ClutchConcept;
use amt_core::config::{ConfigError, Document, documents, non_negative, positive, whole_in_range};
use serde::{Deserialize, Serialize};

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

/// One motor's limits in the QP.
#[derive(Clone, Copy, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct MotorLimits {
    /// Motor speed limit (eq. 13-14), rad/s.
    pub motor_speed_rad_s: f64,
    /// Motor torque limit (eq. 15-17), N m.
    pub motor_torque_n_m: f64,
}

/// The motor limits of the three actuators (`[limits]`).
#[derive(Clone, Copy, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ActuatorLimits {
    /// Clutch actuator motor.
    pub clutch: MotorLimits,
    /// Synchro-select actuator motor.
    pub select: MotorLimits,
    /// Synchro-shift actuator motor.
    pub shift: MotorLimits,
}

impl ActuatorLimits {
    /// Limits in actuator order `[clutch, select, shift]`.
    pub fn motors(&self) -> [MotorLimits; 3] {
        [self.clutch, self.select, self.shift]
    }

    /// Checks every value; the error names the key (prefixed with `limits.`).
    pub fn validate(&self) -> Result<(), ConfigError> {
        for (name, m) in ipc_types::ACTUATOR_NAMES.iter().zip(self.motors()) {
            positive(
                &format!("limits.{name}.motor_speed_rad_s"),
                m.motor_speed_rad_s,
            )?;
            positive(
                &format!("limits.{name}.motor_torque_n_m"),
                m.motor_torque_n_m,
            )?;
        }
        Ok(())
    }
}

/// Dry clutch in the slipping state (eq. 2a, 2c, 2d).
#[derive(Clone, Copy, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ClutchParams {
    /// Normally closed (the actuator releases against a diaphragm spring, the load
    /// [`Self::closed_load_n`]) or normally open (it clamps against the clamp and release
    /// springs); the plant's `clutch.concept`, which the launcher checks against it.
    pub concept: ClutchConcept,
    /// Normally closed: the net spring load on the actuator (diaphragm through the release
    /// bearing less the compensation spring), positive towards release, N, as a polynomial
    /// `c0 + c1 x + ... + c6 x^6` in the travel `x` in millimetres ([`CLOSED_LOAD_POINTS`]
    /// coefficients), fitted to the TCU's end-of-line calibration of the actuator's
    /// force; constant outside `0..=engaged_position_m`.
    pub closed_load_n: [f64; CLOSED_LOAD_POINTS],
    /// Kiss point: clutch travel where the linings start to clamp, m.
    pub kiss_point_m: f64,
    /// Clamp force at `engaged_position_m`, N.
    pub clamp_force_n: f64,
    /// Travel of the fully engaged clutch, m.
    pub engaged_position_m: f64,
    /// Cushion-spring exponent `n`: `F_N = clamp_force (u)^n` between kiss point and
    /// engaged position, `u` the fraction of that travel; linear on beyond it.
    pub cushion_exponent: f64,
    /// Normally open: release spring on the actuator over the whole travel, N/m.
    pub release_spring_n_per_m: f64,
    /// Kinetic friction coefficient `mu_k`.
    pub kinetic_friction_coefficient: f64,
    /// Number of friction faces `n`.
    pub friction_faces: u32,
    /// Mean friction radius `R_mean`, m.
    pub mean_radius_m: f64,
    /// Slip speed below which the model takes the clutch as locked (no slip torque), rad/s.
    pub slip_dead_band_rad_s: f64,
}

impl ClutchParams {
    /// Clamp force `F_N(x)` and its slope `dF_N/dx` at travel `x_m`, (N, N/m).
    pub fn clamp_force(&self, x_m: f64) -> (f64, f64) {
        let span = self.engaged_position_m - self.kiss_point_m;
        let n = self.cushion_exponent;
        let u = (x_m - self.kiss_point_m) / span;
        if u <= 0.0 {
            (0.0, 0.0)
        } else if u <= 1.0 {
            (
                self.clamp_force_n * u.powf(n),
                self.clamp_force_n * n * u.powf(n - 1.0) / span,
            )
        } else {
            (
                self.clamp_force_n * (1.0 + n * (u - 1.0)),
                self.clamp_force_n * n / span,
            )
        }
    }

    /// Load on the clutch actuator and its slope at `x_m`, (N, N/m), positive towards
    /// release: normally closed the calibrated table, normally open the clamp plus the
    /// release spring.
    pub fn actuator_load(&self, x_m: f64) -> (f64, f64) {
        if self.concept == ClutchConcept::NormallyClosed {
            return self.closed_load(x_m);
        }
        let (f, df) = self.clamp_force(x_m);
        let x = x_m.max(0.0);
        let k = if x_m > 0.0 {
            self.release_spring_n_per_m
        } else {
            0.0
        };
        (f + self.release_spring_n_per_m * x, df + k)
    }
}

impl ClutchParams {
    /// The normally-closed load polynomial at `x_m`, (N, N/m), by Horner's scheme; constant
    /// outside `0..=engaged_position_m`. A polynomial rather than a table: its slope, which
    /// the linearization takes wherever the clutch is, is smooth.
    fn closed_load(&self, x_m: f64) -> (f64, f64) {
        let x_mm = 1e3 * x_m.clamp(0.0, self.engaged_position_m);
        let (mut value, mut slope) = (0.0, 0.0);
        for &c in self.closed_load_n.iter().rev() {
            slope = slope * x_mm + value;
            value = value * x_mm + c;
        }
        let inside = x_m > 0.0 && x_m < self.engaged_position_m;
        (value, if inside { 1e3 * slope } else { 0.0 })
    }
}

/// Coefficients of the normally-closed clutch's load polynomial
/// `model.clutch.closed_load_n` (degree 6).
pub const CLOSED_LOAD_POINTS: usize = 7;

/// How the model predicts the synchronizer.
#[derive(Clone, Copy, Debug, Deserialize, Serialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum SynchronizerLaw {
    /// The paper's eq. 3: cone torque `k_sync * dx_sh/dt * slip` and blocking force
    /// `k_sleeve * slip` while the measured sleeve is inside the cone window, the window
    /// held over the horizon. Couples the shift actuator to the shafts.
    Paper,
    /// Hybrid (mode-dependent) prediction of the blocking synchronizer the plant has: each
    /// stage of the horizon takes its mode from the predicted position and slip (free
    /// travel; blocked, where the ring stops the sleeve, the linkage spring loads the
    /// actuator and the transmitted force brakes the slip with the cone torque
    /// `mu R / sin(alpha) * F`; indexing past the synchronized ring).
    Blocking,
}

/// Synchronizer loads on the shift actuator.
#[derive(Clone, Copy, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct SynchronizerParams {
    /// Which law the prediction uses.
    pub law: SynchronizerLaw,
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
    /// Blocking law: stiffness of the shift linkage between actuator and sleeve, N/m.
    pub linkage_stiffness_n_per_m: f64,
    /// Blocking law: damping of the shift linkage, N s/m.
    pub linkage_damping_n_s_per_m: f64,
    /// Blocking law: cone friction coefficient `mu`.
    pub cone_friction: f64,
    /// Blocking law: mean cone radius `R`, m.
    pub cone_radius_m: f64,
    /// Blocking law: cone half angle `alpha`, degrees.
    pub cone_angle_deg: f64,
    /// Blocking law: force resisting the sleeve while it indexes past the ring, N.
    pub index_force_n: f64,
    /// Blocking law: slip of the target gear on the output side below which the ring
    /// lets the sleeve pass, rad/s.
    pub synchronized_slip_rad_s: f64,
}

impl SynchronizerParams {
    /// Cone torque per newton of axial force, `mu R / sin(alpha)`, m.
    pub fn cone_torque_per_n_m(&self) -> f64 {
        self.cone_friction * self.cone_radius_m / self.cone_angle_deg.to_radians().sin()
    }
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

/// What the control-oriented model (paper section 4.1) needs besides the actuator
/// calibration (supply voltage, motors and mechanisms).
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ControlModelParams {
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
    /// Checks every value; the error names the key (prefixed with `model.`).
    pub fn validate(&self) -> Result<(), ConfigError> {
        self.clutch.validate()?;
        self.synchronizer.validate()?;
        self.friction.validate()?;
        self.driveline.validate()
    }
}

impl ClutchParams {
    /// Checks `model.clutch`.
    fn validate(&self) -> Result<(), ConfigError> {
        non_negative("model.clutch.kiss_point_m", self.kiss_point_m)?;
        positive("model.clutch.clamp_force_n", self.clamp_force_n)?;
        positive("model.clutch.engaged_position_m", self.engaged_position_m)?;
        if self.kiss_point_m >= self.engaged_position_m {
            return Err(ConfigError::invalid(
                "model.clutch.kiss_point_m",
                "must be < model.clutch.engaged_position_m",
            ));
        }
        positive("model.clutch.cushion_exponent", self.cushion_exponent)?;
        if let Some(i) = self.closed_load_n.iter().position(|f| !f.is_finite()) {
            return Err(ConfigError::invalid(
                format!("model.clutch.closed_load_n[{i}]"),
                "must be a finite force",
            ));
        }
        non_negative(
            "model.clutch.release_spring_n_per_m",
            self.release_spring_n_per_m,
        )?;
        positive(
            "model.clutch.kinetic_friction_coefficient",
            self.kinetic_friction_coefficient,
        )?;
        whole_in_range(
            "model.clutch.friction_faces",
            self.friction_faces,
            (1, MAX_FRICTION_FACES),
        )?;
        positive("model.clutch.mean_radius_m", self.mean_radius_m)?;
        positive(
            "model.clutch.slip_dead_band_rad_s",
            self.slip_dead_band_rad_s,
        )?;
        Ok(())
    }
}

impl SynchronizerParams {
    /// Checks `model.synchronizer`.
    fn validate(&self) -> Result<(), ConfigError> {
        non_negative("model.synchronizer.sync_gain_n_s2", self.sync_gain_n_s2)?;
        non_negative(
            "model.synchronizer.sleeve_gain_n_s_per_rad",
            self.sleeve_gain_n_s_per_rad,
        )?;
        non_negative("model.synchronizer.drag_n_s_per_m", self.drag_n_s_per_m)?;
        non_negative("model.synchronizer.contact_start_m", self.contact_start_m)?;
        if !(self.contact_end_m.is_finite() && self.contact_end_m > self.contact_start_m) {
            return Err(ConfigError::invalid(
                "model.synchronizer.contact_end_m",
                "must be > model.synchronizer.contact_start_m",
            ));
        }
        positive(
            "model.synchronizer.linkage_stiffness_n_per_m",
            self.linkage_stiffness_n_per_m,
        )?;
        non_negative(
            "model.synchronizer.linkage_damping_n_s_per_m",
            self.linkage_damping_n_s_per_m,
        )?;
        non_negative("model.synchronizer.cone_friction", self.cone_friction)?;
        positive("model.synchronizer.cone_radius_m", self.cone_radius_m)?;
        if !(self.cone_angle_deg.is_finite()
            && self.cone_angle_deg > 0.0
            && self.cone_angle_deg < 90.0)
        {
            return Err(ConfigError::invalid(
                "model.synchronizer.cone_angle_deg",
                format!("must be in (0, 90) degrees, got {}", self.cone_angle_deg),
            ));
        }
        non_negative("model.synchronizer.index_force_n", self.index_force_n)?;
        positive(
            "model.synchronizer.synchronized_slip_rad_s",
            self.synchronized_slip_rad_s,
        )?;
        Ok(())
    }
}

impl FrictionParams {
    /// Checks `model.friction`.
    fn validate(&self) -> Result<(), ConfigError> {
        non_negative("model.friction.select_n", self.select_n)?;
        non_negative("model.friction.shift_n", self.shift_n)?;
        positive(
            "model.friction.sign_speed_scale_rad_s",
            self.sign_speed_scale_rad_s,
        )?;
        Ok(())
    }
}

impl DrivelineParams {
    /// Checks `model.driveline`.
    fn validate(&self) -> Result<(), ConfigError> {
        positive(
            "model.driveline.input_shaft_inertia_kg_m2",
            self.input_shaft_inertia_kg_m2,
        )?;
        positive(
            "model.driveline.output_shaft_inertia_kg_m2",
            self.output_shaft_inertia_kg_m2,
        )?;
        if self.gear_ratios.is_empty() {
            return Err(ConfigError::invalid(
                "model.driveline.gear_ratios",
                "must not be empty",
            ));
        }
        for (i, r) in self.gear_ratios.iter().enumerate() {
            positive(&format!("model.driveline.gear_ratios[{i}]"), *r)?;
        }
        positive("model.driveline.final_drive_ratio", self.final_drive_ratio)?;
        positive("model.driveline.wheel_radius_m", self.wheel_radius_m)?;
        non_negative("model.driveline.road_load_f0_n", self.road_load_f0_n)?;
        non_negative(
            "model.driveline.road_load_f1_n_per_mps",
            self.road_load_f1_n_per_mps,
        )?;
        non_negative(
            "model.driveline.road_load_f2_n_per_mps2",
            self.road_load_f2_n_per_mps2,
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

/// Which sparse LDL factorization Clarabel runs on its KKT system
/// (`mpc.solver.clarabel_direct_solve_method`; Clarabel's `direct_solve_method`).
#[derive(Clone, Copy, Debug, Deserialize, Serialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum ClarabelLdl {
    /// QDLDL, Clarabel's own simplicial LDL (always compiled in).
    Qdldl,
    /// faer's supernodal LDL (pure Rust); needs amt-mpc's `clarabel-faer` feature.
    Faer,
    /// Clarabel's choice at setup: faer when it is compiled in and the factor is dense
    /// enough (at least 40 flops per factor non-zero), else QDLDL.
    Auto,
}

impl ClarabelLdl {
    /// Every choice, in the order the config file lists them.
    pub const ALL: [ClarabelLdl; 3] = [ClarabelLdl::Qdldl, ClarabelLdl::Faer, ClarabelLdl::Auto];

    /// The spelling in `mpc.toml` and Clarabel's `direct_solve_method`.
    pub fn name(self) -> &'static str {
        match self {
            ClarabelLdl::Qdldl => "qdldl",
            ClarabelLdl::Faer => "faer",
            ClarabelLdl::Auto => "auto",
        }
    }

    /// Whether this build of amt-mpc has the factorization compiled in.
    pub fn is_available(self) -> bool {
        !matches!(self, ClarabelLdl::Faer) || cfg!(feature = "clarabel-faer")
    }
}

impl std::fmt::Display for ClarabelLdl {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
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
    /// Clarabel: the sparse LDL factorization of its KKT system.
    pub clarabel_direct_solve_method: ClarabelLdl,
    /// Clarabel: the constant of the static regularization added to the KKT diagonal
    /// before each factorization (`static_regularization_constant`; Clarabel's default
    /// 1e-8). Smaller perturbs the Newton steps less (matters without iterative
    /// refinement), too small fails factorizations.
    pub clarabel_static_regularization: f64,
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
    /// Estimate what the model misses on each motor's speed (offset-free MPC,
    /// [`crate::SpeedDisturbanceObserver`]); the prediction, the holding voltage and so the
    /// speed constraints then act on the plant the motors actually drive.
    pub disturbance_observer: bool,
    /// Time constant of the observer's estimate, s (> 0): each step it moves by
    /// `1 - exp(-dt / T)` of the speed the last prediction missed, the same filter at
    /// every controller rate.
    pub disturbance_observer_time_constant_s: f64,
    /// Plan from the state one armature time constant `L/R` ahead, predicted with the
    /// measured current ([`crate::current_lag_compensated`]): the model has no inductance.
    pub current_lag_compensation: bool,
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
    pub fn validate(&self) -> Result<(), ConfigError> {
        whole_in_range(
            "mpc.horizon_steps",
            self.horizon_steps,
            (1, MAX_HORIZON_STEPS),
        )?;
        for i in 0..3 {
            non_negative(
                &format!("mpc.output_weight_per_mm2[{i}]"),
                self.output_weight_per_mm2[i],
            )?;
            let input_weight = self.input_weight_per_v2[i];
            if !(input_weight.is_finite() && input_weight > 0.0) {
                return Err(ConfigError::invalid(
                    format!("mpc.input_weight_per_v2[{i}]"),
                    format!("must be > 0 (keeps the QP strictly convex), got {input_weight}"),
                ));
            }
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
        positive(
            "mpc.disturbance_observer_time_constant_s",
            self.disturbance_observer_time_constant_s,
        )?;
        self.validate_move_blocks()?;
        if matches!(self.backend, Backend::Fast | Backend::FastDense)
            && self.formulation == Formulation::Sparse
        {
            return Err(ConfigError::invalid(
                "mpc.formulation",
                "the fast backend needs \"condensed\"",
            ));
        }
        whole_in_range(
            "mpc.solver.max_iterations",
            self.solver.max_iterations,
            (1, MAX_SOLVER_ITERATIONS),
        )?;
        positive("mpc.solver.tolerance", self.solver.tolerance)?;
        non_negative(
            "mpc.solver.clarabel_static_regularization",
            self.solver.clarabel_static_regularization,
        )?;
        let ldl = self.solver.clarabel_direct_solve_method;
        if !ldl.is_available() {
            return Err(ConfigError::invalid(
                "mpc.solver.clarabel_direct_solve_method",
                format!(
                    "\"{ldl}\" is not compiled in (build amt-mpc with the `clarabel-faer` feature)"
                ),
            ));
        }
        Ok(())
    }

    /// Each block in `1..=horizon_steps`, the sum (checked: no wrap-around) equal to the
    /// horizon, so there are at most `horizon_steps` blocks.
    fn validate_move_blocks(&self) -> Result<(), ConfigError> {
        if self.move_blocks.is_empty() {
            return Ok(());
        }
        let n = self.horizon_steps;
        let mut sum: usize = 0;
        for (i, &len) in self.move_blocks.iter().enumerate() {
            let key = format!("mpc.move_blocks[{i}]");
            if !(1..=n).contains(&len) {
                return Err(ConfigError::invalid(
                    key,
                    format!("every block must be 1..=mpc.horizon_steps ({n}) steps, got {len}"),
                ));
            }
            sum = match sum.checked_add(len) {
                Some(s) if s <= n => s,
                _ => {
                    return Err(ConfigError::invalid(
                        "mpc.move_blocks",
                        format!(
                            "must sum to mpc.horizon_steps ({n}): blocks 0..={i} already exceed it"
                        ),
                    ));
                }
            };
        }
        if sum != n {
            return Err(ConfigError::invalid(
                "mpc.move_blocks",
                format!("must sum to mpc.horizon_steps ({n}), got {sum}"),
            ));
        }
        Ok(())
    }
}

/// The whole MPC configuration file: `[model]`, `[limits]` and `[mpc]`.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct MpcConfig {
    /// Control-oriented model parameters (besides the actuator calibration).
    pub model: ControlModelParams,
    /// Motor limits of the QP.
    pub limits: ActuatorLimits,
    /// MPC settings.
    pub mpc: MpcSettings,
}

impl Document for MpcConfig {
    const NAME: &'static str = documents::MPC;
    const DEFAULT_TOML: &'static str = DEFAULT_MPC_TOML;

    /// Validates every section.
    fn validate(&self) -> Result<(), ConfigError> {
        self.model.validate()?;
        self.limits.validate()?;
        self.mpc.validate()
    }
}

impl MpcConfig {
    /// The embedded default ([`DEFAULT_MPC_TOML`]).
    pub fn default_embedded() -> Result<Self, ConfigError> {
        Self::from_toml_str(DEFAULT_MPC_TOML)
    }
}
