//! The typed sections a run adds to `report.json` beside the trajectory's figures: the MPC's
//! settings, and for a two-process run the children's own reports, how each child ended and
//! the run's exit code. Each is a top-level key of the JSON (the structs are flattened into
//! [`super::Report`]); readers use these types, never a key string.

use amt_mpc::MpcConfig;
use amt_mpc::config::{Backend, ClarabelLdl, Discretization, Formulation, SynchronizerLaw};
use can_bridge::busload::BusLoad;
use can_bridge::node::legs::LegsReport;
use can_bridge::node::report::{EcuReport, GatewayReport};
use ctrl_rt::node::CtrlReport;
use hil_rt::DeadlineSummary;
use plant_rt::node::{OverrunReport, PlantReport};
use serde::{Deserialize, Serialize};

/// The `mpc` section of an MPC run: what was solved and how (the configuration's names).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MpcSection {
    /// Prediction horizon, steps.
    pub horizon: usize,
    /// QP backend.
    pub backend: Backend,
    /// Condensed or sparse.
    pub formulation: Formulation,
    /// How the model is discretized.
    pub discretization: Discretization,
    /// Solve-time budget per step, s.
    pub time_budget_s: f64,
    /// Input move blocks.
    pub move_blocks: Vec<usize>,
    /// Solver tolerance.
    pub tolerance: f64,
    /// Solver iteration limit.
    pub max_iterations: u32,
    /// The fast backend splits the QP into independent groups.
    pub fast_split_groups: bool,
    /// Clarabel's linear solver.
    pub clarabel_direct_solve_method: ClarabelLdl,
    /// Clarabel's static regularization.
    pub clarabel_static_regularization: f64,
    /// The plan starts one armature time constant ahead.
    pub current_lag_compensation: bool,
    /// The motor-speed disturbance observer is on.
    pub disturbance_observer: bool,
    /// Its time constant, s.
    pub disturbance_observer_time_constant_s: f64,
    /// The synchronizer law of the prediction model.
    pub synchronizer_law: SynchronizerLaw,
}

impl MpcSection {
    /// The section of the settings `mpc`.
    pub fn of(mpc: &MpcConfig) -> Self {
        let m = &mpc.mpc;
        Self {
            horizon: m.horizon_steps,
            backend: m.backend,
            formulation: m.formulation,
            discretization: m.discretization,
            time_budget_s: m.time_budget_s,
            move_blocks: m.move_blocks.clone(),
            tolerance: m.solver.tolerance,
            max_iterations: m.solver.max_iterations,
            fast_split_groups: m.solver.fast_split_groups,
            clarabel_direct_solve_method: m.solver.clarabel_direct_solve_method,
            clarabel_static_regularization: m.solver.clarabel_static_regularization,
            current_lag_compensation: m.current_lag_compensation,
            disturbance_observer: m.disturbance_observer,
            disturbance_observer_time_constant_s: m.disturbance_observer_time_constant_s,
            synchronizer_law: mpc.model.synchronizer.law,
        }
    }
}

/// How one child process ended.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct ChildExit {
    /// Its role (`plant-rt`, `ctrl-rt`, `can-ecu`, `can-gateway`).
    pub name: String,
    /// Process id.
    pub pid: u32,
    /// Exit code, if it exited.
    pub code: Option<i32>,
    /// Signal that ended it, if any.
    pub signal: Option<i32>,
    /// It ended before the run was over (crash, kill) rather than at its end.
    pub died_early: bool,
    /// The launcher had to stop it (SIGTERM / SIGKILL).
    pub stopped_by_launcher: bool,
}

/// The `children` section: the processes and how the run ended for the launcher.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ChildrenSection {
    /// The iceoryx2 run prefix.
    pub run_prefix: String,
    /// The plant process.
    pub plant: ChildExit,
    /// The controller process (`null` when the controller was an outside one, `amt-hil
    /// serve`).
    pub ctrl: Option<ChildExit>,
    /// Ctrl-C (or SIGTERM) stopped the run.
    pub interrupted: bool,
    /// The run timeout stopped the run.
    pub timed_out: bool,
    /// From the first spawn to the end of the last child, s.
    pub wall_time_s: f64,
    /// The plant wrote no report (it died): the figures come from its trajectory alone.
    pub plant_report_missing: bool,
}

/// The `exit` section: the launcher's exit code and its name.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct ExitSection {
    /// The exit code.
    pub code: i32,
    /// Its name (`success`, `child_died`, ...).
    pub name: String,
}

/// The `can` section of a run over a bus: the bridges' reports and the legs of each tick.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CanSection {
    /// The interface (`vcan0`, `can0`).
    pub interface: String,
    /// The bus load computed from the DBC before the run.
    pub bus_load: Option<BusLoad>,
    /// The actuator-ECU emulator's report (`null` if it wrote none).
    pub ecu: Option<EcuReport>,
    /// The TCU gateway's report (`null` if it wrote none).
    pub gateway: Option<GatewayReport>,
    /// The bus legs of each tick, joined from both bridges' records (`null` without both
    /// records).
    pub legs: Option<LegsReport>,
    /// How the bridge processes ended.
    pub bridges: Vec<ChildExit>,
}

/// What a two-process run adds to the report (top-level keys of `report.json`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ProcessSections {
    /// Runs over a bus only.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub can: Option<CanSection>,
    /// The children and how the run ended.
    pub children: ChildrenSection,
    /// The controller's own report (`null` when it wrote none: it died).
    pub ctrl_process: Option<CtrlReport>,
    /// The plant's deadline accounting (absent when the plant wrote no report).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub deadline: Option<DeadlineSummary>,
    /// The launcher's exit code.
    pub exit: ExitSection,
    /// The plant's overruns (absent when the plant wrote no report).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub overruns: Option<OverrunReport>,
    /// The plant's own report (`null` when it wrote none: it died).
    pub plant_process: Option<PlantReport>,
}
