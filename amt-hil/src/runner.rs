//! The in-process closed loop: plant and TCU stepped tick by tick in one thread.
//!
//! Lock-step by construction: the loop is [`plant_rt::closed_loop::ClosedLoop`], the same
//! step the plant process runs, with the TCU answering in the same thread and the plant
//! process's safety logic around it (a command lost to a timeline event counts as a miss
//! there too), so a two-process lock-step run and an in-process run give the same
//! `trajectory_sha256`.

use std::io::Write;

use amt_core::ManualClock;
use amt_core::config::{
    ConfigError, DocumentError, at_least_one, documents, in_range, non_negative,
};
use amt_mpc::MpcConfig;
use ctrl_rt::{
    Controller, ControllerBuildError, ControllerKind, CtrlConfig, Tcu, build_controller,
};
use hil_rt::safety::{SafetyMonitor, Verdict};
use hil_rt::{TrajectoryError, TrajectoryWriter};
use plant_rt::closed_loop::{Actuation, ClosedLoop};
use plant_rt::node::config::SafetySection;
use plant_rt::timeline::{Timeline, TimelineError};
use plant_rt::{Plant, PlantError, PlantParams, TraceError};

use crate::Execution;
use crate::report::{MpcSection, Report, ReportBuilder, ReportSettings, RunInfo};
use crate::scenario::Scenario;

/// The plant's tick rate unless a scenario or the command line says otherwise, Hz.
pub const DEFAULT_PLANT_RATE_HZ: f64 = 1000.0;

/// What to run.
#[derive(Clone, Debug, PartialEq)]
pub struct RunSettings {
    /// The scenario.
    pub scenario: Scenario,
    /// The actuator controller.
    pub controller: ControllerKind,
    /// Plant tick rate, Hz.
    pub plant_rate_hz: f64,
    /// Controller rate = plant rate / this (>= 1).
    pub controller_divisor: u32,
    /// Simulated duration, s; `None` = the scenario's default.
    pub duration_s: Option<f64>,
    /// Log a trajectory row every this many ticks; `None` = the scenario's default.
    pub log_every_ticks: Option<u32>,
    /// How the report reads the trajectory.
    pub report: ReportSettings,
    /// The plant process's safety settings (`plant-rt.safety.*`); `None` = the embedded
    /// defaults.
    pub safety: Option<SafetySection>,
    /// The parameters of each of the scenario's timeline events that changes them, in
    /// its order (`None` for the others; see [`plant_rt::timeline::event_parameters`]).
    pub event_parameters: Vec<Option<PlantParams>>,
}

impl RunSettings {
    /// Defaults for a scenario and controller: the scenario's rates, else a 1 kHz plant and
    /// the controller at the plant rate.
    pub fn new(scenario: Scenario, controller: ControllerKind) -> Self {
        Self {
            plant_rate_hz: scenario
                .defaults
                .plant_rate_hz
                .unwrap_or(DEFAULT_PLANT_RATE_HZ),
            controller_divisor: scenario.defaults.controller_divisor.unwrap_or(1),
            scenario,
            controller,
            duration_s: None,
            log_every_ticks: None,
            report: ReportSettings::default(),
            safety: None,
            event_parameters: Vec::new(),
        }
    }

    /// Plant ticks the run lasts.
    pub fn ticks(&self) -> Result<u64, RunError> {
        let duration = self.duration_s.unwrap_or(self.scenario.duration_s);
        plant_rt::rates::ticks_for(duration, self.plant_rate_hz, "duration_s")
            .map_err(RunError::Setting)
    }

    /// The logging decimation in force.
    pub fn effective_log_every_ticks(&self) -> u32 {
        self.log_every_ticks
            .unwrap_or(self.scenario.log_every_ticks)
    }

    /// Checks every setting; the error names it.
    pub fn validate(&self) -> Result<(), RunError> {
        use plant_rt::rates::{MAX_RATE_HZ, MIN_RATE_HZ};
        in_range(
            "plant_rate_hz",
            self.plant_rate_hz,
            (MIN_RATE_HZ, MAX_RATE_HZ),
        )
        .and_then(|()| non_negative("settle_s", self.report.settle_s))
        .and_then(|()| at_least_one("controller_divisor", self.controller_divisor))
        .and_then(|()| at_least_one("log_every_ticks", self.effective_log_every_ticks()))
        .map_err(RunError::Setting)
    }

    /// The run description that goes into the report.
    pub fn run_info(&self, mode: &str) -> RunInfo {
        RunInfo {
            scenario: self.scenario.name.clone(),
            controller: self.controller.name().to_string(),
            mode: mode.to_string(),
            plant_rate_hz: self.plant_rate_hz,
            controller_divisor: self.controller_divisor,
            log_every_ticks: self.effective_log_every_ticks(),
        }
    }
}

/// Why a run could not be carried out.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// A run setting is invalid (the error names it).
    #[error("invalid setting {0}")]
    Setting(ConfigError),
    /// A configuration document is invalid (the TCU checks its calibration).
    #[error(transparent)]
    Config(#[from] DocumentError),
    /// The plant could not be built.
    #[error("plant: {0}")]
    Plant(#[from] PlantError),
    /// The speed trace could not be loaded.
    #[error("speed trace: {0}")]
    Trace(#[from] TraceError),
    /// The trajectory could not be written.
    #[error("trajectory: {0}")]
    Trajectory(#[from] TrajectoryError),
    /// The actuator controller could not be built.
    #[error("controller: {0}")]
    Controller(#[from] ControllerBuildError),
    /// The scenario could not be read.
    #[error("scenario: {0}")]
    Scenario(#[from] crate::scenario::ScenarioError),
    /// The scenario's timeline could not be built.
    #[error("timeline: {0}")]
    Timeline(#[from] TimelineError),
}

/// Runs the scenario in one process, writing the trajectory CSV to `trajectory` (use
/// [`std::io::sink`] to only hash it), and returns the report.
///
/// The MPC's time budget is measured on the run's simulated clock (tick × dt, standing still
/// during a solve): an in-process run is deterministic and never falls back because the
/// machine was busy.
pub fn run_in_process<W: Write>(
    plant_params: &PlantParams,
    ctrl: &CtrlConfig,
    mpc: &MpcConfig,
    settings: &RunSettings,
    trajectory: W,
) -> Result<(Report, W), RunError> {
    settings.validate()?;
    let run_clock = ManualClock::default();
    let controller = build_controller(settings.controller, ctrl, mpc, Box::new(run_clock.clone()))?;
    let (mut report, sink) = run_loop(
        plant_params,
        ctrl,
        settings,
        controller,
        Some(&run_clock),
        trajectory,
    )?;
    if settings.controller == ControllerKind::Mpc {
        report.mpc = Some(MpcSection::of(mpc));
    }
    Ok((report, sink))
}

/// The loop of [`run_in_process`] with the actuator controller supplied by the caller,
/// e.g. a wrapper that records every [`ctrl_rt::ControlInput`] (the `bench` crate's
/// closed-loop replay). The caller builds it as it sees fit; `settings.controller` must
/// name its kind, since the report is labelled with it. The report has no `mpc` section
/// (the caller knows the MPC settings, see [`MpcSection::of`]).
pub fn run_with_controller<C: Controller, W: Write>(
    plant_params: &PlantParams,
    ctrl: &CtrlConfig,
    settings: &RunSettings,
    controller: C,
    trajectory: W,
) -> Result<(Report, W), RunError> {
    run_loop(plant_params, ctrl, settings, controller, None, trajectory)
}

/// The loop; `run_clock`, when given, is moved to tick × dt before each control step.
fn run_loop<C: Controller, W: Write>(
    plant_params: &PlantParams,
    ctrl: &CtrlConfig,
    settings: &RunSettings,
    controller: C,
    run_clock: Option<&ManualClock>,
    trajectory: W,
) -> Result<(Report, W), RunError> {
    settings.validate()?;
    if controller.kind() != settings.controller {
        return Err(RunError::Setting(ConfigError::invalid(
            "controller",
            format!(
                "the supplied controller is `{}` but the settings name `{}`",
                controller.kind().name(),
                settings.controller.name()
            ),
        )));
    }
    let ticks = settings.ticks()?;
    let dt_s = 1.0 / settings.plant_rate_hz;
    let dt_ns = 1e9 / settings.plant_rate_hz;

    let scenario = &settings.scenario;
    let trace = scenario.speed_trace()?;
    // The explicit integrator must be stable at this step (an error names the key).
    plant_params.check_step(dt_s)?;
    let plant = Plant::new(plant_params, &scenario.initial, trace)?;
    let mut looped = ClosedLoop::new(
        plant,
        dt_s,
        settings.controller_divisor,
        settings.effective_log_every_ticks(),
    );
    looped.set_timeline(Timeline::new(
        &scenario.timeline,
        settings.event_parameters.clone(),
        dt_s,
    )?);
    let mut safety = SafetyMonitor::new(
        safety_section(settings)?
            .monitor_config(settings.plant_rate_hz, settings.controller_divisor),
    );
    let mut tcu = Tcu::new(ctrl, scenario.tcu_mode, controller)
        .map_err(|e| e.in_document(documents::CTRL))?;
    let mut writer = TrajectoryWriter::new(trajectory)?;
    let mut report = ReportBuilder::new(settings.report);
    let mut applied = Actuation::default();
    // What the TCU last stepped on: closes a shift still running at the end.
    let mut last_seen = looped.sensors();
    for tick in 0..ticks {
        if looped.control_due() {
            if let Some(clock) = run_clock {
                clock.set((tick as f64 * dt_ns) as u64);
            }
            last_seen = looped.sensors();
            // The plant process publishes its safety bits with the sensors (safe state,
            // command held): the TCU sees them here too.
            last_seen.fault_flags |= safety.fault_flags();
            let out = tcu.step(&last_seen, looped.control_dt_s());
            let time_s = looped.plant().time_s();
            if looped.command_lost() {
                // As the plant process does: the last command held, a miss counted.
                if safety.deadline_missed(tick, time_s) == Verdict::Stop {
                    break;
                }
            } else {
                // The command the controller process would send, applied as the plant
                // process applies it (a non-finite voltage becomes 0 V): the same rows in
                // every mode.
                let rejected;
                (applied, rejected) = Actuation::from_command(&out.to_command(settings.controller));
                if rejected {
                    safety.command_rejected();
                }
                safety.command_applied(tick, time_s, std::process::id());
            }
        }
        if let Some(row) = looped.advance_guarded(&applied, &mut safety) {
            writer.write_row(&row)?;
            report.observe(&row);
        }
    }
    let (summary, sink) = writer.finish()?;
    let mut report = report.finish(
        settings.run_info(Execution::InProcess.report_name()),
        summary.sha256_hex,
        Some(tcu.shift_reports(&last_seen)),
    );
    report.shift_quality = Some(looped.quality_report());
    report.controller_stats = Some(tcu.controller().stats());
    report.safety = Some(safety.report());
    report.diagnosis = Some(tcu.diagnosis().report_section());
    report.set_timeline(looped.timeline_records());
    Ok((report, sink))
}

/// The safety settings in force: the run's, else the plant process's embedded defaults.
fn safety_section(settings: &RunSettings) -> Result<SafetySection, RunError> {
    match &settings.safety {
        Some(s) => Ok(s.clone()),
        None => Ok(plant_rt::node::NodeConfig::default_embedded()
            .map_err(|e| e.in_document(documents::PLANT_NODE))?
            .safety),
    }
}
