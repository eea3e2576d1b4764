//! The runs the sections report: each an `amt-hil` command line, parsed by `amt-hil`'s own
//! parser (so the configuration, the `--set`s and the run settings are the ones that
//! command would use), then run in process or launched as two processes. In-process runs
//! are remembered: a section that reports a run another section made reads the same one.

use std::time::{Duration, Instant};

use amt_core::config::SetOverride;
use amt_hil::cli::{Cli, Configs};
use amt_hil::launch::{LaunchSettings, launch};
use amt_hil::report::MpcSection;
use amt_hil::{Execution, Report, RunSettings, run_in_process};
use clap::Parser as _;
use ctrl_rt::ControllerKind;
use hil_rt::{RunMode, ShutdownFlag};

use super::{ResultsError, ResultsSettings};
use crate::rt::ipc::{self, IpcBenchSettings, IpcBenchSummary};

/// How the reader runs the project's launcher (the docs run the release build).
pub const AMT_HIL: &str = "target/release/amt-hil";
/// How the reader runs this benchmark.
pub const RT_BENCH: &str = "target/release/rt-bench";
/// How the reader runs the MPC benchmark.
pub const MPC_BENCH: &str = "target/release/mpc-bench";

/// A hang must end; generous against the few seconds a run takes, not a speed limit.
const LAUNCH_TIMEOUT: Duration = Duration::from_secs(300);

/// One `amt-hil` run, as the fields of its command line.
#[derive(Clone, Debug, PartialEq)]
pub struct AmtHilRun {
    /// The built-in scenario's name (`shift-1-2`, `ftp75`).
    pub scenario: &'static str,
    /// The actuator controller.
    pub controller: ControllerKind,
    /// In process, lock-step or real time.
    pub execution: Execution,
    /// Plant rate, Hz.
    pub plant_rate_hz: u32,
    /// Controller rate = plant rate / this.
    pub controller_divisor: u32,
    /// `--set` overrides, as typed (`ctrl.sequencer.overlap.enabled=true`).
    pub sets: Vec<&'static str>,
}

impl AmtHilRun {
    /// `scenario` with `controller` at 1 kHz, defaults otherwise.
    pub fn new(scenario: &'static str, controller: ControllerKind, execution: Execution) -> Self {
        Self {
            scenario,
            controller,
            execution,
            plant_rate_hz: 1000,
            controller_divisor: 1,
            sets: Vec::new(),
        }
    }

    /// `shift-1-2` in process with `controller` at 1 kHz.
    pub fn shift(controller: ControllerKind) -> Self {
        Self::new("shift-1-2", controller, Execution::InProcess)
    }

    /// The same on a plant at `plant_rate_hz`, the controller every `divisor` ticks.
    pub fn at(mut self, plant_rate_hz: u32, divisor: u32) -> Self {
        self.plant_rate_hz = plant_rate_hz;
        self.controller_divisor = divisor;
        self
    }

    /// The same with `--set set`.
    pub fn with_set(mut self, set: &'static str) -> Self {
        self.sets.push(set);
        self
    }

    /// The same in `execution`.
    pub fn in_mode(mut self, execution: Execution) -> Self {
        self.execution = execution;
        self
    }

    /// Controller rate, Hz.
    pub fn controller_rate_hz(&self) -> f64 {
        f64::from(self.plant_rate_hz) / f64::from(self.controller_divisor)
    }

    /// The arguments after `amt-hil`; defaults (1 kHz, divisor 1) are left out.
    pub fn args(&self) -> Vec<String> {
        let mut args = vec![
            self.scenario.to_owned(),
            "--mode".to_owned(),
            self.execution.name().to_owned(),
            "--controller".to_owned(),
            self.controller.name().to_owned(),
        ];
        if self.plant_rate_hz != 1000 {
            args.extend(["--rate-hz".to_owned(), self.plant_rate_hz.to_string()]);
        }
        if self.controller_divisor != 1 {
            args.extend([
                "--controller-divisor".to_owned(),
                self.controller_divisor.to_string(),
            ]);
        }
        for set in &self.sets {
            args.extend(["--set".to_owned(), (*set).to_owned()]);
        }
        args
    }

    /// The command line a reader types to make this run alone.
    pub fn command_line(&self) -> String {
        format!("{AMT_HIL} {}", self.args().join(" "))
    }

    /// The run's name in progress lines and errors.
    pub fn name(&self) -> String {
        format!("amt-hil {}", self.args().join(" "))
    }

    /// A folder name for the run's files.
    fn folder(&self) -> String {
        self.args()[..]
            .iter()
            .filter(|a| a.as_str() != "--set")
            .map(|a| a.trim_start_matches("--").replace(['=', '.', '/'], "-"))
            .collect::<Vec<_>>()
            .join("-")
    }

    /// The run settings and configuration documents this command line gives `amt-hil`.
    fn parse(&self) -> Result<(RunSettings, Configs), ResultsError> {
        let cli = Cli::try_parse_from(std::iter::once("amt-hil".to_owned()).chain(self.args()))
            .map_err(|e| ResultsError::Args {
                run: self.name(),
                message: e.to_string(),
            })?;
        let configs = cli.configs().map_err(|source| ResultsError::Config {
            run: self.name(),
            source,
        })?;
        Ok((cli.run_settings(), configs))
    }

    /// The `--set`s as the launcher hands them to the children.
    fn set_overrides(&self) -> Result<Vec<SetOverride>, ResultsError> {
        self.sets
            .iter()
            .map(|s| {
                s.parse::<SetOverride>().map_err(|e| ResultsError::Args {
                    run: self.name(),
                    message: e.to_string(),
                })
            })
            .collect()
    }
}

/// What one run produced.
#[derive(Clone, Debug)]
pub struct Measured {
    /// The run.
    pub run: AmtHilRun,
    /// Its report (`time_optimal` filled in for `shift-1-2`, as `amt-hil` does).
    pub report: Report,
    /// Wall time of the whole run (two processes: spawn, run and report merge), s.
    pub wall_s: f64,
}

/// Told about each run as it starts and ends (the binary prints one line per run).
pub trait Progress {
    /// A run starts; `what` names it.
    fn start(&mut self, what: &str);
    /// It ended; `summary` is a few words about it.
    fn done(&mut self, summary: &str);
}

/// Makes the runs, remembering the in-process ones.
pub struct Runner<'a> {
    settings: &'a ResultsSettings,
    shutdown: &'a ShutdownFlag,
    progress: &'a mut dyn Progress,
    done: Vec<Measured>,
}

/// A few words on a run for its progress line.
fn summary(m: &Measured) -> String {
    let shift = match &m.report.shift {
        Some(s) if s.completed => format!("shift {:.3} s", s.total_s),
        Some(_) => "shift NOT completed".to_owned(),
        None => format!("{} shifts", m.report.shifts.started),
    };
    format!("{:.2} s, {shift}", m.wall_s)
}

impl<'a> Runner<'a> {
    /// A runner with nothing run yet.
    pub fn new(
        settings: &'a ResultsSettings,
        shutdown: &'a ShutdownFlag,
        progress: &'a mut dyn Progress,
    ) -> Self {
        Self {
            settings,
            shutdown,
            progress,
            done: Vec::new(),
        }
    }

    /// Stops before a run when Ctrl-C was pressed.
    fn check_interrupt(&self, what: &str) -> Result<(), ResultsError> {
        if self.shutdown.is_raised() {
            return Err(ResultsError::Interrupted {
                run: what.to_owned(),
            });
        }
        Ok(())
    }

    /// `run` in process (once: a second call returns the first result).
    pub fn in_process(&mut self, run: &AmtHilRun) -> Result<Measured, ResultsError> {
        let run = run.clone().in_mode(Execution::InProcess);
        if let Some(m) = self.done.iter().find(|m| m.run == run) {
            return Ok(m.clone());
        }
        self.check_interrupt(&run.name())?;
        self.progress.start(&run.name());
        let (settings, configs) = run.parse()?;
        let started = Instant::now();
        let (mut report, _) = run_in_process(
            &configs.plant,
            &configs.ctrl,
            &configs.mpc,
            &settings,
            std::io::sink(),
        )
        .map_err(|source| ResultsError::InProcess {
            run: run.name(),
            source,
        })?;
        let wall_s = started.elapsed().as_secs_f64();
        add_time_optimal(&run, &mut report, &configs, &settings)?;
        let measured = Measured {
            run,
            report,
            wall_s,
        };
        self.progress.done(&summary(&measured));
        self.done.push(measured.clone());
        Ok(measured)
    }

    /// `run` as two processes in its mode (lock-step or real time).
    pub fn launched(&mut self, run: &AmtHilRun) -> Result<Measured, ResultsError> {
        self.launched_with(run, |_| {})
    }

    /// [`Runner::launched`] with the launch settings edited by `edit` before the launch
    /// (a served run's fixed prefix and attach timeout).
    pub fn launched_with(
        &mut self,
        run: &AmtHilRun,
        edit: impl FnOnce(&mut LaunchSettings),
    ) -> Result<Measured, ResultsError> {
        let Some(mode) = run.execution.run_mode() else {
            return self.in_process(run);
        };
        self.check_interrupt(&run.name())?;
        self.progress.start(&run.name());
        let (settings, configs) = run.parse()?;
        let mut launch_settings =
            LaunchSettings::new(settings, mode, self.settings.runs_dir.join(run.folder()));
        launch_settings.programs = self.settings.programs.clone();
        launch_settings.sets = run.set_overrides()?;
        launch_settings.run_timeout = Some(LAUNCH_TIMEOUT);
        edit(&mut launch_settings);
        let started = Instant::now();
        let outcome =
            launch(&launch_settings, self.shutdown).map_err(|source| ResultsError::Launch {
                run: run.name(),
                source,
            })?;
        let wall_s = started.elapsed().as_secs_f64();
        if outcome.interrupted {
            return Err(ResultsError::Interrupted { run: run.name() });
        }
        check_launched(run, mode, &outcome)?;
        let mut report = outcome.report;
        if run.controller == ControllerKind::Mpc {
            report.mpc = Some(MpcSection::of(&configs.mpc));
        }
        let measured = Measured {
            run: run.clone(),
            report,
            wall_s,
        };
        self.progress.done(&summary(&measured));
        Ok(measured)
    }

    /// A benchmark made through the library, not an `amt-hil` run: `job` between its
    /// progress lines (`name`, then `summary` of what it returned), after the Ctrl-C check.
    pub fn job<T>(
        &mut self,
        name: &str,
        job: impl FnOnce() -> Result<T, ResultsError>,
        summary: impl FnOnce(&T) -> String,
    ) -> Result<T, ResultsError> {
        self.check_interrupt(name)?;
        self.progress.start(name);
        let started = Instant::now();
        let out = job()?;
        let wall_s = started.elapsed().as_secs_f64();
        self.progress
            .done(&format!("{wall_s:.2} s, {}", summary(&out)));
        Ok(out)
    }

    /// The transport benchmark with `samples` round trips per transport after `warmup`.
    pub fn ipc(&mut self, samples: u64, warmup: u64) -> Result<IpcBenchSummary, ResultsError> {
        let name = ipc_command(samples, warmup);
        self.check_interrupt(&name)?;
        self.progress.start(&name);
        let mut settings = IpcBenchSettings::new(self.settings.rt_bench.clone());
        settings.samples = samples;
        settings.warmup = warmup;
        let report = ipc::run(&settings).map_err(|source| ResultsError::Ipc {
            run: name.clone(),
            source,
        })?;
        let summary = report.summary();
        self.progress
            .done(&format!("{} transports", summary.transports.len()));
        Ok(summary)
    }
}

/// The `rt-bench ipc` command line of a transport run.
pub fn ipc_command(samples: u64, warmup: u64) -> String {
    format!("{RT_BENCH} ipc --samples {samples} --warmup {warmup}")
}

/// A launched run must have left the plant's report (its figures) and, in lock-step, run
/// to its end (a hash of half a trajectory compares nothing).
fn check_launched(
    run: &AmtHilRun,
    mode: RunMode,
    outcome: &amt_hil::launch::LaunchOutcome,
) -> Result<(), ResultsError> {
    let incomplete = |problem: String| ResultsError::Incomplete {
        run: run.name(),
        problem,
    };
    let Some(plant) = outcome.plant_report() else {
        return Err(incomplete(format!(
            "the plant wrote no report (exit {} {})",
            outcome.exit.code(),
            outcome.exit.name()
        )));
    };
    if outcome.timed_out
        || outcome.plant.died_early
        || outcome.ctrl.as_ref().is_some_and(|c| c.died_early)
    {
        return Err(incomplete(format!(
            "the run did not end normally (exit {} {})",
            outcome.exit.code(),
            outcome.exit.name()
        )));
    }
    if mode == RunMode::LockStep && plant.ticks_run != plant.ticks_planned {
        return Err(incomplete(format!(
            "lock-step ran {} of {} ticks",
            plant.ticks_run, plant.ticks_planned
        )));
    }
    Ok(())
}

/// The time-optimal bounds beside a `shift-1-2` run's phases, with the controller's own
/// speed limits, as `amt-hil` adds them to its report.
fn add_time_optimal(
    run: &AmtHilRun,
    report: &mut Report,
    configs: &Configs,
    settings: &RunSettings,
) -> Result<(), ResultsError> {
    if !settings.scenario.time_optimal_bound {
        return Ok(());
    }
    let bounds =
        amt_hil::cli::time_optimal_bounds(report, configs, settings).map_err(|source| {
            ResultsError::Bound {
                run: run.name(),
                source,
            }
        })?;
    report.time_optimal = Some(bounds);
    Ok(())
}
