//! Linear MPC actuator controller of the AMT (paper section 4), as a crate of its own: plain
//! Rust (measurements and a clock in, voltages out), usable and benchable without the
//! runtime; `ctrl-rt` runs it as one of its two actuator controllers.
//!
//! Every control step the control-oriented model ([`model`]) is linearized at the measured
//! state by analytic Jacobians (eq. 7), discretized (Euler as in eq. 8, or exact zero-order
//! hold), stacked over the horizon (eq. 9) and turned into a QP: the tracking cost of
//! eq. 11 plus an input weight (so the Hessian is positive definite: eq. 11 alone gives a
//! singular one, because the last input moves no position inside the horizon: positions
//! lag the motor speed by a step) and an optional input-rate weight, under the voltage
//! (eq. 12), speed (eq. 13-14) and motor torque (eq. 15-17) constraints. The first input of the plan is
//! applied (receding horizon).
//!
//! The QP goes to a [`QpSolver`]: Clarabel (condensed or sparse; the reference) or the
//! fast backend ([`fast`], [`riccati`]): the same primal-dual interior point split into
//! independent groups of actuators whenever the linearized model decouples them (always
//! for the select actuator; clutch and shift only couple while the synchronizer acts with
//! the clutch closed and slipping), each group solved by a Riccati recursion over the
//! horizon (no condensing), or by a dense condensed solve with move blocking or an
//! input-rate weight.
//!
//! Deadline policy: the solve gets a time budget measured on an injected [`Clock`]. If
//! the budget is exceeded or the solver does not report a solution, the controller applies
//! the previous plan shifted by one step (it was optimal one step ago and still respects
//! the voltage bounds); when that plan is used up, a saturated PD law per actuator takes
//! over. PID is not used as the fallback because its integrators would need to run in
//! parallel all the time to be ready, and the shifted plan is better informed anyway.
//! Every fallback is counted in [`Controller::stats`].

// Dense numeric kernels index several arrays with one loop variable; index loops keep
// them close to the math (and the float operation order explicit).
#![allow(clippy::needless_range_loop)]

pub mod clarabel_backend;
pub mod config;
pub mod discretize;
pub mod fast;
mod interior_point;
pub mod model;
pub mod problem;
pub mod riccati;
pub mod sim;
pub mod solver;

use ipc_types::{ACTUATORS, Sensors};

pub use amt_core::{Clock, Deadline};
pub use clarabel_backend::{ClarabelCondensed, ClarabelSetupError, ClarabelSparse};
pub use config::{
    ActuatorLimits, Backend, ClarabelLdl, ClutchParams, ControlModelParams, DEFAULT_MPC_TOML,
    Discretization, DrivelineParams, Formulation, FrictionParams, MotorLimits, MpcConfig,
    MpcSettings, SolverSettings, SynchronizerLaw, SynchronizerParams,
};
pub use discretize::{DiscreteModel, discretize};
pub use fast::{FastCondensed, FastRiccati};
pub use model::{ControlModel, InputVec, OperatingPoint, SleeveMode, StateVec};
pub use problem::{CondensedQp, HorizonLayout, MAX_STAGE_MODELS, QpConstants, StepData};
pub use solver::{QpProblem, QpReport, QpSolver, QpStatus};

use amt_core::config::{ConfigError, Document};
use amt_core::controller::{
    ActuatorCalibration, ControlInput, Controller, ControllerKind, ControllerStats,
};

/// Control period used only for Clarabel's setup-time equilibration, s.
const NOMINAL_DT_S: f64 = 1e-3;

/// Start-up failure of the MPC.
#[derive(Debug, thiserror::Error)]
pub enum MpcBuildError {
    /// Invalid configuration or actuator calibration.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// Clarabel could not be set up.
    #[error(transparent)]
    Clarabel(#[from] ClarabelSetupError),
}

/// What the hybrid prediction rolls the model out along to find each stage's mode.
#[derive(Clone, Copy, Debug, Default)]
pub struct ModeRollout<'a> {
    /// Stages to predict (the horizon `N`).
    pub horizon_steps: usize,
    /// Voltages per stage, V (the previous plan shifted by one); the last is held, and
    /// `u_prev` is used when empty.
    pub guess_v: &'a [[f64; ACTUATORS]],
    /// The ring has already synchronized during this approach (the controller remembers it
    /// from earlier measurements, as the plant's ring latches it): the sleeve is not
    /// blocked again until it falls back below ring contact.
    pub synchronized: bool,
}

/// Linearizes and discretizes the model at the measurement: the QP data of one step.
///
/// Under the blocking synchronizer law the prediction is hybrid: the model is rolled out
/// over the horizon along `rollout` (see [`ModeRollout`]), each predicted state's mode is found
/// ([`ControlModel::operating_point_latched`]: free travel, blocked at the ring, indexing,
/// the clutch's slip sign), and where it differs from the stage before, the model is
/// linearized there again and holds from that stage on (at most [`MAX_STAGE_MODELS`]
/// models per horizon). The holding voltage is taken in the mode the horizon ends in.
#[allow(clippy::too_many_arguments)]
pub fn step_data(
    model: &ControlModel,
    discretization: Discretization,
    sensors: &Sensors,
    reference_m: [f64; ACTUATORS],
    target_gear: i32,
    dt_s: f64,
    u_prev: InputVec,
    rollout: &ModeRollout<'_>,
) -> StepData {
    let x0 = ControlModel::state_from_sensors(sensors);
    let w_c = sensors.engine_speed_rad_s;
    let gear = sensors.engaged_gear;
    let mut synchronized = rollout.synchronized;
    let guess_v = rollout.guess_v;
    let target_side = Some(target_side(&reference_m));
    let op0 =
        model.operating_point_latched(&x0, w_c, gear, target_gear, target_side, &mut synchronized);
    // The exogenous inputs are held at the measurement over the horizon (eq. 9f).
    let d = model.exogenous(&x0, sensors.vehicle_speed_mps);
    let linear = |op: &model::OperatingPoint, x: &StateVec| {
        let jac = model.jacobians(op, x);
        // The model is linear in u, so the affine term needs no input operating point.
        let f0 = model.derivative(op, x, &InputVec::zeros(), &d);
        discretize(discretization, &jac, &(f0 - jac.a * x), dt_s)
    };
    let mut step = StepData {
        model: linear(&op0, &x0),
        x0,
        reference_m,
        u_prev,
        ..StepData::default()
    };
    let mut op_last = op0;
    let mut x_last = x0;
    if model.params().synchronizer.law == SynchronizerLaw::Blocking {
        let steps = rollout.horizon_steps.min(step.stage_model.len());
        let mut x = x0;
        let mut current = 0u8;
        for j in 0..steps {
            step.stage_model[j] = current;
            let u = guess_v
                .get(j)
                .or(guess_v.last())
                .map_or(u_prev, |v| InputVec::from(*v));
            let m = step.stage(j);
            x = m.ad * x + m.bd * u + m.ed;
            if j + 1 == steps {
                break;
            }
            let op = model.operating_point_latched(
                &x,
                w_c,
                gear,
                target_gear,
                target_side,
                &mut synchronized,
            );
            if op != op_last && step.later_count < step.later.len() {
                step.later[step.later_count] = linear(&op, &x);
                step.later_count += 1;
                current += 1;
                op_last = op;
                x_last = x;
            }
        }
    }
    step.u_hold = model.holding_voltage(&op_last, &x_last, &reference_m);
    step
}

/// The side of the sleeve travel the target gear is on: the one the shift reference points
/// to. A neutral reference (shifting out, selecting) seeks no gear (0): no ring blocks the
/// sleeve on its way.
pub fn target_side(reference_m: &[f64; ACTUATORS]) -> f64 {
    if reference_m[2] == 0.0 {
        0.0
    } else {
        reference_m[2].signum()
    }
}

/// The measurements moved forward by each motor's electrical time constant `L/R`: the
/// motor speeds and positions the model's instantaneous current would have now, given the
/// current the armature actually carries.
///
/// The model has no inductance: a voltage acts on the torque at once, while the plant's
/// current (and torque) follows it with the lag `L/R` (1 ms here, a whole period at 1 kHz).
/// Planning from the state one lag ahead, with the measured current's torque acting until
/// then, treats that lag as the dead time it nearly is. Without it the plan brakes a lag
/// too late (the motor passes the speed limit) and reads every voltage change as a load.
pub fn current_lag_compensated(
    model: &ControlModel,
    sensors: &Sensors,
    target_gear: i32,
    reference_m: &[f64; ACTUATORS],
) -> Sensors {
    let x = ControlModel::state_from_sensors(sensors);
    let op = model.operating_point_latched(
        &x,
        sensors.engine_speed_rad_s,
        sensors.engaged_gear,
        target_gear,
        Some(target_side(reference_m)),
        &mut false,
    );
    let d = model.exogenous(&x, sensors.vehicle_speed_mps);
    let motors = model.calibration().motors();
    // The voltage the measured current answers: R i + k_e w.
    let acting_v = InputVec::from(std::array::from_fn(|a| {
        let m = &motors[a];
        m.resistance_ohm * sensors.motor_current_a[a]
            + m.torque_constant_n_m_per_a() * sensors.motor_speed_rad_s[a]
    }));
    let dx = model.derivative(&op, &x, &acting_v, &d);
    let mut out = *sensors;
    for (a, m) in motors.iter().enumerate() {
        let lag_s = m.inductance_h / m.resistance_ohm;
        out.motor_speed_rad_s[a] += lag_s * dx[model::idx::SPEED[a]];
        out.position_m[a] += lag_s * dx[model::idx::POSITION[a]];
    }
    out
}

/// Builds the backend the settings name, for a layout (start-up only).
pub fn build_solver(
    config: &MpcConfig,
    layout: &HorizonLayout,
    constants: &QpConstants,
    model: &ControlModel,
) -> Result<Box<dyn QpSolver>, MpcBuildError> {
    let s = &config.mpc;
    let rep =
        clarabel_backend::representative_step(model, constants, s.discretization, NOMINAL_DT_S);
    Ok(match (s.backend, s.formulation) {
        (Backend::Fast, _) => match FastRiccati::new(layout, constants, &s.solver) {
            Some(r) => Box::new(r),
            None => Box::new(FastCondensed::new(layout, &s.solver)),
        },
        (Backend::FastDense, _) => Box::new(FastCondensed::new(layout, &s.solver)),
        (Backend::Clarabel, Formulation::Condensed) => {
            let mut qp = CondensedQp::new(layout);
            qp.build(layout, constants, &rep);
            Box::new(ClarabelCondensed::new(&qp, &s.solver)?)
        }
        (Backend::Clarabel, Formulation::Sparse) => {
            Box::new(ClarabelSparse::new(layout, constants, &rep, &s.solver)?)
        }
    })
}

/// What the last control step's optimization did (for benchmarks and diagnostics).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SolveInfo {
    /// Solver outcome.
    pub status: QpStatus,
    /// Interior-point iterations.
    pub iterations: u32,
    /// Time spent in the solver on the injected clock, ns.
    pub solve_ns: u64,
    /// Time spent linearizing and building the QP on the injected clock, ns.
    pub build_ns: u64,
    /// Whether the plan was applied (false: fallback).
    pub applied: bool,
}

/// The MPC actuator controller.
pub struct MpcController {
    model: ControlModel,
    config: MpcConfig,
    constants: QpConstants,
    layout: HorizonLayout,
    condensed: CondensedQp,
    step: StepData,
    solver: Box<dyn QpSolver>,
    clock: Box<dyn Clock>,
    plan: Vec<[f64; ACTUATORS]>,
    plan_len: usize,
    plan_pos: usize,
    u_prev: InputVec,
    /// The ring has synchronized during this approach (from the measurements; see
    /// [`ModeRollout::synchronized`]).
    sleeve_synchronized: bool,
    observer: SpeedDisturbanceObserver,
    /// The measured supply, low-passed ([`SUPPLY_FILTER_TIME_S`]); `None` until the first
    /// reading.
    supply_filtered_v: Option<f64>,
    stats: ControllerStats,
    last: SolveInfo,
}

/// Time constant of the MPC's filter on the measured supply, s: a TCU's battery-voltage
/// input is low-passed, so that the model's input gain follows the bus's level, not the
/// harness's sag while a motor draws current (at 20 ms that sag, seen within one 12 ms
/// step at 83 Hz, over-drove a shift motor past its speed limit).
pub const SUPPLY_FILTER_TIME_S: f64 = 0.1;

/// The supply reading `v` low-passed with [`SUPPLY_FILTER_TIME_S`] over a step of `dt_s`
/// (the first reading, or any after one that was not a number, taken as is).
fn low_pass_supply(filtered: &mut Option<f64>, v: f64, dt_s: f64) -> f64 {
    let next = match *filtered {
        Some(f) if f.is_finite() && v.is_finite() && dt_s > 0.0 => {
            f + (v - f) * (dt_s / SUPPLY_FILTER_TIME_S).min(1.0)
        }
        _ => v,
    };
    *filtered = Some(next);
    next
}

/// Offset-free MPC's disturbance observer on the motor speeds: a constant per-step speed
/// increment per motor that the model misses (load curves it only linearizes, the shift
/// linkage and blocker ring it does not model, the armature current lagging the voltage),
/// estimated from how far the last step's one-step prediction missed the measured speed.
/// Without it the MPC's speed constraint holds on the model while the plant runs faster
/// (a clutch opening under its spring held 317 rad/s against the 300 rad/s limit).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SpeedDisturbanceObserver {
    /// Estimated disturbance, rad/s per control step, per motor.
    pub estimate_rad_s: [f64; ACTUATORS],
    /// The last step's prediction of this step's motor speeds (with the estimate), rad/s.
    predicted_rad_s: Option<[f64; ACTUATORS]>,
}

impl SpeedDisturbanceObserver {
    /// Corrects the estimate with the measured state (moving it by `gain`, in [0, 1], of
    /// the miss) and adds it to the step's affine term and holding voltages. The estimate
    /// is bounded by what the full supply changes a motor's speed by in one step: more is
    /// a model or sensor failure, not a load to compensate.
    fn correct(&mut self, gain: f64, supply_v: f64, step: &mut StepData) {
        use model::idx::SPEED;
        let gain = if gain.is_finite() {
            gain.clamp(0.0, 1.0)
        } else {
            0.0
        };
        for a in 0..ACTUATORS {
            let authority = (step.model.bd[(SPEED[a], a)] * supply_v).abs();
            if let Some(predicted) = self.predicted_rad_s {
                let missed = step.x0[SPEED[a]] - predicted[a];
                self.estimate_rad_s[a] =
                    (self.estimate_rad_s[a] + gain * missed).clamp(-authority, authority);
            }
            let d = self.estimate_rad_s[a];
            for m in step.models_mut() {
                m.ed[SPEED[a]] += d;
            }
            // The voltage that holds the motor still cancels the disturbance too.
            let per_volt = step.model.bd[(SPEED[a], a)];
            if per_volt != 0.0 {
                step.u_hold[a] = (step.u_hold[a] - d / per_volt).clamp(-supply_v, supply_v);
            }
        }
    }

    /// Remembers the model's prediction of the next measured speeds under the applied input.
    fn predict(&mut self, step: &StepData, applied_v: &InputVec) {
        let next = step.model.ad * step.x0 + step.model.bd * applied_v + step.model.ed;
        self.predicted_rad_s = Some(model::idx::SPEED.map(|i| next[i]));
    }
}

impl MpcController {
    /// Validates the configuration and the actuator calibration (the TCU's: supply voltage,
    /// motors and mechanisms) and builds everything the real-time path needs.
    pub fn new(
        config: &MpcConfig,
        calibration: &ActuatorCalibration,
        clock: Box<dyn Clock>,
    ) -> Result<Self, MpcBuildError> {
        calibration.validate()?;
        config.validate()?;
        let model = ControlModel::new(&config.model, calibration);
        let layout = HorizonLayout::new(&config.mpc);
        let constants = QpConstants::new(config, calibration);
        let solver = build_solver(config, &layout, &constants, &model)?;
        Ok(Self {
            condensed: CondensedQp::new(&layout),
            plan: vec![[0.0; ACTUATORS]; layout.steps],
            model,
            config: config.clone(),
            constants,
            layout,
            step: StepData::default(),
            solver,
            clock,
            plan_len: 0,
            plan_pos: 0,
            u_prev: InputVec::zeros(),
            sleeve_synchronized: false,
            observer: SpeedDisturbanceObserver::default(),
            supply_filtered_v: None,
            stats: ControllerStats::default(),
            last: SolveInfo {
                status: QpStatus::Solved,
                iterations: 0,
                solve_ns: 0,
                build_ns: 0,
                applied: false,
            },
        })
    }

    /// The configuration in use.
    pub fn config(&self) -> &MpcConfig {
        &self.config
    }

    /// Horizon `N`.
    pub fn horizon(&self) -> usize {
        self.layout.steps
    }

    /// The last step's optimization.
    pub fn last_solve(&self) -> SolveInfo {
        self.last
    }

    /// The current plan `[step][actuator]`, V (valid entries only).
    pub fn plan(&self) -> &[[f64; ACTUATORS]] {
        &self.plan[..self.plan_len]
    }

    /// The QP data of the last step (the observer's disturbance included).
    pub fn last_step(&self) -> &StepData {
        &self.step
    }

    /// The motor-speed disturbance observer's state.
    pub fn observer(&self) -> &SpeedDisturbanceObserver {
        &self.observer
    }

    fn fallback(&mut self, input: &ControlInput<'_>) -> [f64; ACTUATORS] {
        if self.plan_pos < self.plan_len {
            let u = self.plan[self.plan_pos];
            self.plan_pos += 1;
            return u;
        }
        let vs = self.constants.supply_v;
        let s = &self.config.mpc;
        let mut u = [0.0; ACTUATORS];
        for (a, out) in u.iter_mut().enumerate() {
            let e = input.reference_m[a] - input.sensors.position_m[a];
            let v = s.fallback_kp_v_per_m[a] * e
                - s.fallback_kd_v_s_per_rad[a] * input.sensors.motor_speed_rad_s[a];
            *out = v.clamp(-vs, vs);
        }
        u
    }

    /// The measurement the plan starts from: moved one current lag ahead when
    /// compensating ([`current_lag_compensated`]).
    fn planning_sensors(&self, input: &ControlInput<'_>) -> Sensors {
        if self.config.mpc.current_lag_compensation {
            current_lag_compensated(
                &self.model,
                input.sensors,
                input.target_gear,
                &input.reference_m,
            )
        } else {
            *input.sensors
        }
    }

    /// This step's QP data: the ring latch, the (hybrid) linearization, the observer's
    /// correction and, when the backend needs it, the condensed QP.
    fn prepare_step(&mut self, input: &ControlInput<'_>) {
        let sensors = &self.planning_sensors(input);
        // Remember whether the ring has synchronized during this approach.
        self.model.operating_point_latched(
            &ControlModel::state_from_sensors(sensors),
            sensors.engine_speed_rad_s,
            sensors.engaged_gear,
            input.target_gear,
            Some(target_side(&input.reference_m)),
            &mut self.sleeve_synchronized,
        );
        self.step = step_data(
            &self.model,
            self.config.mpc.discretization,
            sensors,
            input.reference_m,
            input.target_gear,
            input.dt_s,
            self.u_prev,
            &ModeRollout {
                horizon_steps: self.layout.steps,
                guess_v: &self.plan[self.plan_pos.min(self.plan_len)..self.plan_len],
                synchronized: self.sleeve_synchronized,
            },
        );
        self.stats.switching_horizons += u64::from(self.step.time_varying());
        if self.config.mpc.disturbance_observer {
            let gain =
                1.0 - (-input.dt_s / self.config.mpc.disturbance_observer_time_constant_s).exp();
            self.observer
                .correct(gain, self.constants.supply_v, &mut self.step);
        }
        if self.solver.needs_condensed() {
            self.condensed
                .build(&self.layout, &self.constants, &self.step);
        }
    }

    /// Solves the step's QP with the deadline of the time budget from `t0`; returns the
    /// report, the time the solve took and whether it overran the budget.
    fn solve_within_budget(&mut self, t0: u64) -> (QpReport, u64, bool) {
        let budget_ns = (self.config.mpc.time_budget_s * 1e9) as u64;
        let deadline = Deadline {
            clock: self.clock.as_ref(),
            at_ns: (budget_ns > 0).then(|| t0.saturating_add(budget_ns)),
        };
        let problem = QpProblem {
            layout: &self.layout,
            constants: &self.constants,
            step: &self.step,
            condensed: &self.condensed,
        };
        self.stats.solves += 1;
        let report = self.solver.solve(&problem, &deadline);
        let elapsed = self.clock.now_ns().saturating_sub(t0);
        (report, elapsed, budget_ns > 0 && elapsed > budget_ns)
    }

    /// Takes the solution as the plan (voltages, within the supply) and returns its first
    /// step.
    fn adopt_plan(&mut self) -> [f64; ACTUATORS] {
        let vs = self.constants.supply_v;
        let z = self.solver.solution();
        let nb = self.layout.blocks();
        for (j, step_u) in self.plan.iter_mut().enumerate() {
            let b = self.layout.block_of_step[j];
            for (a, v) in step_u.iter_mut().enumerate() {
                *v = (vs * z[a * nb + b]).clamp(-vs, vs);
            }
        }
        self.plan_len = self.layout.steps;
        self.plan_pos = 1;
        self.plan[0]
    }

    /// Counts a step whose solve is not applied, by cause.
    fn count_fallback(&mut self, status: QpStatus, over_budget: bool) {
        self.stats.fallbacks += 1;
        if over_budget || status == QpStatus::MaxTime {
            self.stats.fallbacks_time_budget += 1;
        } else {
            self.stats.fallbacks_not_solved += 1;
        }
    }
}

/// Whether every reading the model starts from is a number.
fn measurement_is_finite(s: &Sensors) -> bool {
    let actuators = s
        .position_m
        .iter()
        .chain(&s.motor_speed_rad_s)
        .chain(&s.motor_current_a);
    let shafts = [
        s.engine_speed_rad_s,
        s.input_shaft_speed_rad_s,
        s.output_shaft_speed_rad_s,
        s.vehicle_speed_mps,
    ];
    actuators.chain(&shafts).all(|v| v.is_finite())
}

impl Controller for MpcController {
    fn kind(&self) -> ControllerKind {
        ControllerKind::Mpc
    }

    fn reset(&mut self) {
        self.plan_len = 0;
        self.plan_pos = 0;
        self.u_prev = InputVec::zeros();
        self.sleeve_synchronized = false;
        self.observer = SpeedDisturbanceObserver::default();
        self.supply_filtered_v = None;
    }

    fn update(&mut self, input: &ControlInput<'_>) -> [f64; ACTUATORS] {
        self.stats.steps += 1;
        if !measurement_is_finite(input.sensors) {
            // A reading that is not a number (a broken wire) leaves no state to linearize
            // at or predict from: 0 V, the plan and the observer dropped (a later solve
            // starts afresh), counted as a fallback not solved. The TCU's invalid-sensor
            // abort acts on the same reading.
            self.reset();
            self.count_fallback(QpStatus::NumericalError, false);
            self.last = SolveInfo {
                status: QpStatus::NumericalError,
                iterations: 0,
                solve_ns: 0,
                build_ns: 0,
                applied: false,
            };
            return [0.0; ACTUATORS];
        }
        let t_build = self.clock.now_ns();
        let supply_v = low_pass_supply(
            &mut self.supply_filtered_v,
            input.sensors.supply_voltage_v,
            input.dt_s,
        );
        self.model.set_measured_supply(supply_v);
        self.prepare_step(input);
        let t0 = self.clock.now_ns();
        let (report, elapsed, over_budget) = self.solve_within_budget(t0);
        let applied = report.status.is_solved() && !over_budget;
        let u = if applied {
            self.adopt_plan()
        } else {
            self.count_fallback(report.status, over_budget);
            self.fallback(input)
        };
        self.last = SolveInfo {
            status: report.status,
            iterations: report.iterations,
            solve_ns: elapsed,
            build_ns: t0.saturating_sub(t_build),
            applied,
        };
        self.u_prev = InputVec::from(u);
        self.observer.predict(&self.step, &self.u_prev);
        u
    }

    fn stats(&self) -> ControllerStats {
        self.stats
    }

    fn set_output_scale(&mut self, scale: f64) {
        // The plan is for the voltage that arrives: the model's input gain takes it.
        self.model.set_output_scale(scale);
    }
}
