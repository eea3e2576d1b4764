//! The closed-loop sweep: the `shift-1-2` rehearsal over MPC horizons N × controller rates
//! (and the PID at the same rates), each cell run twice:
//!
//! - **lock-step** for control quality: the in-process runner, which gives the same
//!   trajectory as two lock-step processes (`tests/tests/runtime_lockstep.rs` checks the
//!   bytes). Shift time, phase times and distances, steady-state RMS error, controller
//!   statistics and the trajectory hash. The MPC's time budget runs on simulated time, so
//!   these numbers are the same on every run and every machine.
//! - **real-time** for deadline misses: two processes (`plant-rt`, `ctrl-rt`) over iceoryx2
//!   on the wall clock for [`SweepSpec::real_time_s`], with the overrun policy
//!   [`SweepSpec::overrun_policy`] (`hold` by default, so a cell runs its whole length and
//!   its miss rate covers all of it). Misses, their causes, the longest run, the timing
//!   percentiles and the `.hlog` files, which stay in the cell's folder.
//!
//! **Rates.** A controller rate `r` runs on the plant rate `d · r` with the smallest divisor
//! `d` that puts the plant at 1 kHz or more (80 Hz → 1040 Hz, 100 Hz → 1000 Hz, 2 kHz →
//! 2 kHz), unless [`SweepSpec::plant_rate_hz`] fixes it. In real time the controller answers
//! inside the plant tick it was asked in: its budget is the plant's command window
//! (`command_window_fraction` × plant period, 800 µs at 1 kHz) whatever the controller rate,
//! so a slower controller computes less often, not for longer. The MPC's own time budget
//! (`mpc.time_budget_s`, after which it falls back) is set to that window in every cell.
//!
//! The sweep is plain data in, plain data out ([`SweepResults`]); [`report`]
//! turns it into the report.

pub mod progress;
pub mod report;
mod run;

use std::collections::BTreeMap;
use std::path::PathBuf;

use amt_core::ControllerStats;
use amt_hil::bounds::TimeOptimalReport;
use amt_mpc::MpcConfig;
use ctrl_rt::node::CtrlOverrides;
use ctrl_rt::{ControllerKind, CtrlConfig, ShiftReport};
use hil_rt::DeadlineSummary;
use hil_rt::rt::RtSettingReport;
use hil_rt::safety::OverrunPolicy;
use plant_rt::PlantParams;
use plant_rt::node::NodeOverrides;
use serde::{Deserialize, Serialize};

pub use run::run_sweep;

/// Format name written into `sweep.json` and `lockstep.json`.
pub const SWEEP_FORMAT: &str = "amt-hil-sweep";
/// Version of that format.
pub const SWEEP_FORMAT_VERSION: u32 = 1;

/// The plant runs at 1 kHz or more (the rate its actuators are designed and checked at).
pub const MIN_PLANT_RATE_HZ: f64 = 1000.0;

/// What to sweep.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SweepSpec {
    /// MPC horizons N, control steps.
    pub horizons: Vec<usize>,
    /// Controller rates, Hz.
    pub rates_hz: Vec<f64>,
    /// Also run the cascaded PID at every rate.
    pub pid: bool,
    /// Run the lock-step (control quality) part of each cell.
    pub lock_step: bool,
    /// Simulated length of a lock-step run, s (the 1→2 shift at t = 0 takes about 1 s).
    pub lock_step_s: f64,
    /// Wall-clock length of a real-time run, s; `None` = no real-time part.
    pub real_time_s: Option<f64>,
    /// The plant rate of every cell, Hz; `None` = per rate (the smallest multiple ≥ 1 kHz).
    pub plant_rate_hz: Option<f64>,
    /// The real-time runs' overrun policy (`hold`, `safe-state`, `stop`).
    pub overrun_policy: OverrunPolicy,
    /// A cell "misses" when its miss rate is above this (the frontier's threshold).
    pub miss_rate_threshold: f64,
    /// Rate of the paper's Figures 6/7 and of the Table 3 analogue, Hz.
    pub figure_rate_hz: f64,
    /// MPC horizon of the Figures 6/7 and the Table 3 analogue.
    pub figure_horizon: usize,
    /// Overrides of the plant's node configuration in the real-time runs (its flags, typed:
    /// e.g. `--fifo-priority 80`); the overrun policy is [`SweepSpec::overrun_policy`].
    #[serde(default)]
    pub plant: NodeOverrides,
    /// Overrides of the controller's node configuration in the real-time runs.
    #[serde(default)]
    pub ctrl: CtrlOverrides,
}

impl Default for SweepSpec {
    fn default() -> Self {
        Self {
            horizons: vec![5, 10, 15, 20, 30, 40, 50],
            rates_hz: vec![80.0, 100.0, 200.0, 500.0, 1000.0, 2000.0],
            pid: true,
            lock_step: true,
            lock_step_s: 4.0,
            real_time_s: Some(10.0),
            plant_rate_hz: None,
            overrun_policy: OverrunPolicy::Hold,
            miss_rate_threshold: 1e-3,
            figure_rate_hz: 1000.0,
            figure_horizon: 20,
            plant: NodeOverrides::default(),
            ctrl: CtrlOverrides::default(),
        }
    }
}

/// A bad sweep setting; the message names it.
#[derive(Debug, thiserror::Error)]
pub enum SweepError {
    /// A setting is out of range.
    #[error("sweep: {key}: {reason}")]
    Setting {
        /// The flag or key.
        key: &'static str,
        /// What is wrong.
        reason: String,
    },
    /// A run failed to start or its outputs could not be read.
    #[error("cell {cell}: {message}")]
    Run {
        /// The cell's id.
        cell: String,
        /// What happened.
        message: String,
    },
    /// The built-in scenario could not be read.
    #[error(transparent)]
    Scenario(#[from] amt_hil::scenario::ScenarioError),
    /// A file could not be written or read.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
}

fn setting(key: &'static str, reason: impl Into<String>) -> SweepError {
    SweepError::Setting {
        key,
        reason: reason.into(),
    }
}

/// The largest horizon the sweep accepts (the MPC's own limit).
pub const MAX_HORIZON: usize = amt_mpc::config::MAX_HORIZON_STEPS;

impl SweepSpec {
    /// Checks every setting; the error names the flag.
    pub fn validate(&self) -> Result<(), SweepError> {
        if self.rates_hz.is_empty() {
            return Err(setting("--rates-hz", "needs at least one rate"));
        }
        if self.horizons.is_empty() && !self.pid {
            return Err(setting("--horizons", "needs a horizon (or --pid)"));
        }
        for &n in &self.horizons {
            if n == 0 || n > MAX_HORIZON {
                return Err(setting(
                    "--horizons",
                    format!("must be in 1..={MAX_HORIZON}, got {n}"),
                ));
            }
        }
        for &r in &self.rates_hz {
            if !(r.is_finite() && r > 0.0) {
                return Err(setting("--rates-hz", format!("must be positive, got {r}")));
            }
            plant_rate_for(r, self.plant_rate_hz)?;
        }
        if !self.lock_step && self.real_time_s.is_none() {
            return Err(setting(
                "--no-lock-step",
                "with --real-time-s 0 nothing would run",
            ));
        }
        if !(self.lock_step_s.is_finite() && self.lock_step_s > 0.0 && self.lock_step_s <= 3600.0) {
            return Err(setting(
                "--lock-step-s",
                format!("must be in (0, 3600], got {}", self.lock_step_s),
            ));
        }
        if let Some(s) = self.real_time_s
            && !(s.is_finite() && s > 0.0 && s <= 3600.0)
        {
            return Err(setting(
                "--real-time-s",
                format!("must be in (0, 3600] (0 = no real-time runs), got {s}"),
            ));
        }
        if !(0.0..1.0).contains(&self.miss_rate_threshold) {
            return Err(setting(
                "--miss-rate-threshold",
                format!("must be in [0, 1), got {}", self.miss_rate_threshold),
            ));
        }
        Ok(())
    }

    /// The cells in run order: for each rate, the PID (if asked) and then the horizons in
    /// ascending order.
    pub fn cells(&self) -> Result<Vec<CellSpec>, SweepError> {
        let mut horizons = self.horizons.clone();
        horizons.sort_unstable();
        horizons.dedup();
        let mut rates = self.rates_hz.clone();
        rates.sort_by(f64::total_cmp);
        rates.dedup();
        let mut cells = Vec::new();
        for &rate in &rates {
            let (plant_rate_hz, divisor) = plant_rate_for(rate, self.plant_rate_hz)?;
            let base = CellSpec {
                controller: ControllerKind::Pid,
                horizon: None,
                rate_hz: rate,
                plant_rate_hz,
                controller_divisor: divisor,
            };
            if self.pid {
                cells.push(base.clone());
            }
            for &n in &horizons {
                cells.push(CellSpec {
                    controller: ControllerKind::Mpc,
                    horizon: Some(n),
                    ..base.clone()
                });
            }
        }
        Ok(cells)
    }
}

/// The plant rate and controller divisor for controller rate `rate_hz`.
///
/// With `fixed` the plant runs at that rate and it must be a whole multiple of `rate_hz`;
/// otherwise the smallest whole multiple of `rate_hz` at or above [`MIN_PLANT_RATE_HZ`].
pub fn plant_rate_for(rate_hz: f64, fixed: Option<f64>) -> Result<(f64, u32), SweepError> {
    use plant_rt::rates::MAX_RATE_HZ;
    let (plant, divisor) = match fixed {
        Some(plant) => {
            let d = (plant / rate_hz).round();
            if d < 1.0 || ((d * rate_hz) - plant).abs() > 1e-9 * plant {
                return Err(setting(
                    "--plant-rate-hz",
                    format!(
                        "{plant} Hz is not a whole multiple of the controller rate {rate_hz} Hz"
                    ),
                ));
            }
            (plant, d)
        }
        None => {
            let d = (MIN_PLANT_RATE_HZ / rate_hz).ceil().max(1.0);
            (d * rate_hz, d)
        }
    };
    if plant > MAX_RATE_HZ || divisor > f64::from(u32::MAX) {
        return Err(setting(
            "--rates-hz",
            format!("{rate_hz} Hz needs a plant at {plant} Hz, above the {MAX_RATE_HZ} Hz limit"),
        ));
    }
    Ok((plant, divisor as u32))
}

/// One cell of the grid.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CellSpec {
    /// Actuator controller.
    #[serde(with = "controller_name")]
    pub controller: ControllerKind,
    /// MPC horizon (MPC cells only).
    pub horizon: Option<usize>,
    /// Controller rate, Hz.
    pub rate_hz: f64,
    /// Plant rate, Hz.
    pub plant_rate_hz: f64,
    /// Controller rate = plant rate / this.
    pub controller_divisor: u32,
}

mod controller_name {
    use ctrl_rt::ControllerKind;
    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(c: &ControllerKind, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(c.name())
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<ControllerKind, D::Error> {
        let name = String::deserialize(d)?;
        match name.as_str() {
            "pid" => Ok(ControllerKind::Pid),
            "mpc" => Ok(ControllerKind::Mpc),
            other => Err(serde::de::Error::custom(format!(
                "unknown controller {other}"
            ))),
        }
    }
}

impl CellSpec {
    /// `pid-1000hz`, `mpc-n20-1000hz`: the cell's folder name.
    pub fn id(&self) -> String {
        let rate = format_rate(self.rate_hz);
        match self.horizon {
            Some(n) => format!("mpc-n{n}-{rate}hz"),
            None => format!("pid-{rate}hz"),
        }
    }

    /// `PID` or `MPC N=20`.
    pub fn label(&self) -> String {
        match self.horizon {
            Some(n) => format!("MPC N={n}"),
            None => "PID".to_owned(),
        }
    }

    /// The plant's command window in real time, ns.
    pub fn command_window_ns(&self, window_fraction: f64) -> u64 {
        (1e9 / self.plant_rate_hz * window_fraction) as u64
    }
}

/// `80`, `1000`, `12.5`.
pub fn format_rate(rate_hz: f64) -> String {
    if rate_hz.fract() == 0.0 {
        format!("{rate_hz:.0}")
    } else {
        format!("{rate_hz}")
    }
}

/// Control quality of one cell (deterministic).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LockStepResult {
    /// The 1→2 shift as the TCU logged it (phases with durations and distances).
    pub shift: Option<ShiftReport>,
    /// Steady-state RMS error per actuator, mm: `[clutch, select, shift]`.
    pub rms_error_mm: [f64; 3],
    /// Actuator controller statistics.
    pub controller_stats: Option<ControllerStats>,
    /// SHA-256 of the trajectory CSV.
    pub trajectory_sha256: String,
    /// Rows of the trajectory.
    pub trajectory_rows: u64,
    /// The trajectory written for the figures (relative to the sweep folder), if any.
    pub trajectory_file: Option<String>,
}

/// Deadline accounting of one cell's real-time run (machine-dependent).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RealTimeResult {
    /// The run's exit code and name (`0 success`, `6 ended_in_safe_state`, ...).
    pub exit_code: i32,
    /// Exit code name.
    pub exit_name: String,
    /// Wall-clock length asked for, s.
    pub duration_s: f64,
    /// The plant's deadline section.
    pub deadline: DeadlineSummary,
    /// The command window, ns (the controller's budget).
    pub command_window_ns: u64,
    /// The actuator controller's statistics in the controller process.
    pub controller_stats: Option<ControllerStats>,
    /// The plant's `.hlog` files (relative to the sweep folder), by metric name.
    pub hlogs: BTreeMap<String, String>,
    /// The plant's safety section: safe-state entries and ticks, held ticks, re-attachments.
    pub safety: hil_rt::safety::SafetyReport,
    /// Real-time settings the plant obtained.
    pub plant_rt_settings: Vec<RtSettingReport>,
    /// Real-time settings the controller obtained.
    pub ctrl_rt_settings: Vec<RtSettingReport>,
    /// The run's folder (relative to the sweep folder).
    pub folder: String,
}

/// One cell's results.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CellResult {
    /// `pid-1000hz`, `mpc-n20-1000hz`.
    pub id: String,
    /// What ran.
    pub spec: CellSpec,
    /// Control quality (lock-step).
    pub lock_step: Option<LockStepResult>,
    /// Deadline misses (real time).
    pub real_time: Option<RealTimeResult>,
}

/// The time-optimal bound of the 1→2 shift at one plant rate.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BoundAtRate {
    /// Plant rate, Hz.
    pub plant_rate_hz: f64,
    /// The bound per phase (the `controller_s` fields are empty: it is per rate, not per
    /// controller).
    pub bound: TimeOptimalReport,
}

/// Everything a sweep produced.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SweepResults {
    /// [`SWEEP_FORMAT`].
    pub format: String,
    /// [`SWEEP_FORMAT_VERSION`].
    pub version: u32,
    /// What was swept.
    pub spec: SweepSpec,
    /// SHA-256 of the configuration (the embedded plant, controller and MPC documents).
    pub config_sha256: String,
    /// The time-optimal bounds per plant rate.
    pub bounds: Vec<BoundAtRate>,
    /// Per cell, in run order.
    pub cells: Vec<CellResult>,
    /// The run was stopped (Ctrl-C) before every cell ran.
    pub interrupted: bool,
}

impl SweepResults {
    /// The cell with this controller, horizon and rate.
    pub fn cell(&self, horizon: Option<usize>, rate_hz: f64) -> Option<&CellResult> {
        self.cells
            .iter()
            .find(|c| c.spec.horizon == horizon && c.spec.rate_hz == rate_hz)
    }

    /// The bound at a plant rate.
    pub fn bound(&self, plant_rate_hz: f64) -> Option<&TimeOptimalReport> {
        self.bounds
            .iter()
            .find(|b| b.plant_rate_hz == plant_rate_hz)
            .map(|b| &b.bound)
    }

    /// The deterministic part: spec, configuration hash, bounds and each cell's lock-step
    /// result, without anything that depends on the machine. Two sweeps of the same build
    /// give the same bytes (`lockstep.json`).
    pub fn lock_step_view(&self) -> serde_json::Value {
        serde_json::json!({
            "format": SWEEP_FORMAT,
            "version": SWEEP_FORMAT_VERSION,
            "horizons": self.spec.horizons,
            "rates_hz": self.spec.rates_hz,
            "pid": self.spec.pid,
            "lock_step_s": self.spec.lock_step_s,
            "plant_rate_hz": self.spec.plant_rate_hz,
            "config_sha256": self.config_sha256,
            "bounds": self.bounds,
            "cells": self.cells.iter().map(|c| serde_json::json!({
                "id": c.id,
                "spec": c.spec,
                "lock_step": c.lock_step,
            })).collect::<Vec<_>>(),
        })
    }
}

/// The configuration the sweep runs with: the embedded defaults.
#[derive(Clone, Debug)]
pub struct SweepConfig {
    /// Plant parameters.
    pub plant: PlantParams,
    /// Controller calibration.
    pub ctrl: CtrlConfig,
    /// MPC settings (the horizon and time budget are set per cell).
    pub mpc: MpcConfig,
    /// The plant process's command window fraction (for the budget of each cell).
    pub command_window_fraction: f64,
}

impl SweepConfig {
    /// The embedded defaults of every document.
    pub fn embedded() -> Result<Self, SweepError> {
        let bad = |what: &str, e: &dyn std::fmt::Display| SweepError::Run {
            cell: "-".to_owned(),
            message: format!("embedded {what}: {e}"),
        };
        let node =
            plant_rt::node::NodeConfig::default_embedded().map_err(|e| bad("plant-rt", &e))?;
        Ok(Self {
            plant: PlantParams::default_embedded(),
            ctrl: CtrlConfig::default_embedded().map_err(|e| bad("ctrl", &e))?,
            mpc: MpcConfig::default_embedded().map_err(|e| bad("mpc", &e))?,
            command_window_fraction: node.real_time.command_window_fraction,
        })
    }

    /// SHA-256 over the embedded documents the cells start from.
    pub fn sha256(&self) -> String {
        use sha2::{Digest, Sha256};
        let mut h = Sha256::new();
        for doc in [
            plant_rt::DEFAULT_PLANT_TOML,
            ctrl_rt::config::DEFAULT_CTRL_TOML,
            amt_mpc::config::DEFAULT_MPC_TOML,
            plant_rt::node::DEFAULT_NODE_TOML,
            ctrl_rt::node::config::DEFAULT_NODE_TOML,
        ] {
            h.update((doc.len() as u64).to_le_bytes());
            h.update(doc.as_bytes());
        }
        h.finalize().iter().map(|b| format!("{b:02x}")).collect()
    }
}

/// What the sweep tells its caller while it runs (a progress bar, a log line).
pub trait SweepProgress {
    /// A run starts: `what` is `lock-step` or `real-time`; `weight` its expected share.
    fn start(&mut self, cell: &CellSpec, what: &str);
    /// A run ended; `summary` is one line about it.
    fn done(&mut self, cell: &CellSpec, what: &str, summary: &str);
}

/// The runs in run order with their expected cost (s of wall time), for an estimate of the
/// time left.
pub fn planned_runs(spec: &SweepSpec, cells: &[CellSpec]) -> Vec<(usize, &'static str, f64)> {
    let mut runs = Vec::new();
    for (i, cell) in cells.iter().enumerate() {
        if spec.lock_step {
            // Simulated seconds at about 20 kHz of plant ticks for the PID; an MPC step
            // costs about N µs more (measured order of magnitude, only for the estimate).
            let ticks = spec.lock_step_s * cell.plant_rate_hz;
            let mpc_s = cell
                .horizon
                .map_or(0.0, |n| spec.lock_step_s * cell.rate_hz * (n as f64) * 2e-6);
            runs.push((i, "lock-step", ticks / 20_000.0 + mpc_s + 0.05));
        }
        if let Some(s) = spec.real_time_s {
            // Process start-up and attach.
            runs.push((i, "real-time", s + 0.7));
        }
    }
    runs
}

/// A metric's summary from a deadline section.
pub fn metric(d: &DeadlineSummary, m: hil_rt::Metric) -> Option<&hil_rt::timing::MetricSummary> {
    d.metrics.iter().find(|s| s.name == m)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plant_rates_are_the_smallest_multiple_at_or_above_one_kilohertz() {
        assert_eq!(plant_rate_for(80.0, None).unwrap(), (1040.0, 13));
        assert_eq!(plant_rate_for(100.0, None).unwrap(), (1000.0, 10));
        assert_eq!(plant_rate_for(1000.0, None).unwrap(), (1000.0, 1));
        assert_eq!(plant_rate_for(2000.0, None).unwrap(), (2000.0, 1));
        assert_eq!(plant_rate_for(80.0, Some(2000.0)).unwrap(), (2000.0, 25));
        let e = plant_rate_for(300.0, Some(1000.0)).unwrap_err().to_string();
        assert!(e.contains("--plant-rate-hz"), "{e}");
    }

    #[test]
    fn cells_come_per_rate_pid_first_horizons_ascending() {
        let spec = SweepSpec {
            horizons: vec![20, 5, 20],
            rates_hz: vec![1000.0, 100.0],
            ..SweepSpec::default()
        };
        let ids: Vec<String> = spec.cells().unwrap().iter().map(CellSpec::id).collect();
        assert_eq!(
            ids,
            [
                "pid-100hz",
                "mpc-n5-100hz",
                "mpc-n20-100hz",
                "pid-1000hz",
                "mpc-n5-1000hz",
                "mpc-n20-1000hz"
            ]
        );
    }

    #[test]
    fn bad_settings_name_their_flag() {
        let cases: [(SweepSpec, &str); 4] = [
            (
                SweepSpec {
                    horizons: vec![0],
                    ..SweepSpec::default()
                },
                "--horizons",
            ),
            (
                SweepSpec {
                    rates_hz: vec![-1.0],
                    ..SweepSpec::default()
                },
                "--rates-hz",
            ),
            (
                SweepSpec {
                    real_time_s: Some(f64::NAN),
                    ..SweepSpec::default()
                },
                "--real-time-s",
            ),
            (
                SweepSpec {
                    rates_hz: vec![],
                    ..SweepSpec::default()
                },
                "--rates-hz",
            ),
        ];
        for (spec, key) in cases {
            let e = spec.validate().unwrap_err().to_string();
            assert!(e.contains(key), "{e} should name {key}");
        }
    }
}
