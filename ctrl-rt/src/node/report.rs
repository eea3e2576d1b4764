//! `ctrl-report.json`: what the controller process writes at its end, one typed structure
//! shared by the writer (the process) and the reader (the `amt-hil` launcher).

use amt_core::ControllerStats;
use hil_rt::WaitStrategy;
use hil_rt::rt::RtSettingReport;
use hil_rt::timing::MetricSummary;
use serde::{Deserialize, Serialize};

use crate::TcuMode;
use crate::supervisor::ShiftReport;

/// The controller process's report.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CtrlReport {
    /// Actuator controller (`pid`, `mpc`).
    pub controller: String,
    /// TCU mode (`schedule`, `forced-shift:<gear>`).
    pub tcu_mode: TcuMode,
    /// The process id.
    pub pid: u32,
    /// Why the loop ended (`finished`, `plant_aborted`, `plant_lost`, `signal`).
    pub ended: String,
    /// The process's exit code.
    pub exit_code: i32,
    /// From start to end, s.
    pub wall_time_s: f64,
    /// `event` or `busy-poll`.
    pub wait_strategy: WaitStrategy,
    /// Plant states received.
    pub states_received: u64,
    /// Commands published.
    pub commands_sent: u64,
    /// Re-sent states answered with the same command again.
    pub resends_answered: u64,
    /// States older than the newest one, skipped.
    pub stale_states: u64,
    /// The last tick answered.
    pub last_answered_tick: Option<u64>,
    /// The rehearsal delay in force (`off` or its spec).
    pub delay_answers: String,
    /// Answers held back by the rehearsal delay.
    pub answers_delayed: u64,
    /// Busy-poll rounds that yielded the core.
    pub busy_poll_yields: u64,
    /// How the controller saw the plant.
    pub plant_watch: PlantWatchReport,
    /// What the TCU saw of the plant's safe state.
    pub safe_state: SafeStateReport,
    /// Completed and aborted shifts from the TCU's shift log, then the one still running
    /// at the end (if any).
    pub shifts: Vec<ShiftReport>,
    /// Shifts completed (stored or not).
    pub shifts_completed: u64,
    /// Shifts aborted (stored or not).
    pub shifts_aborted: u64,
    /// The actuator controller's counters.
    pub controller_stats: ControllerStats,
    /// The TCU's diagnosis: DTCs, confirmations, the reaction in force, margins.
    pub diagnosis: crate::diagnosis::DiagnosisReport,
    /// Timing metrics with samples.
    pub timing: Vec<MetricSummary>,
    /// Real-time settings asked for and obtained.
    pub rt_settings: Vec<RtSettingReport>,
    /// `.hlog` files written.
    pub hlog_files: Vec<String>,
}

/// The plant as the controller saw it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PlantWatchReport {
    /// The plant's pid, once known.
    pub plant_pid: Option<u32>,
    /// Silences longer than the plant timeout.
    pub plant_stalls: u64,
    /// Longest silence, ms.
    pub longest_silence_ms: f64,
    /// Liveness checks of a silent plant.
    pub liveness_checks: u64,
}

/// The plant's safe state as the TCU saw it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct SafeStateReport {
    /// Control steps with the safe-state flag set.
    pub ticks: u64,
    /// Times the flag came on.
    pub entries: u64,
    /// Times the TCU resumed after it.
    pub resumptions: u64,
}
