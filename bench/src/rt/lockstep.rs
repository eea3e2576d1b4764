//! `rt-bench lockstep`: how fast the two-process lock-step runs against the in-process
//! runner on the same scenario: in-process, two processes with both sides busy-polling (the
//! launcher's lock-step default), and two processes with event waits on both sides; wall
//! time, ticks per second, the plant's turnaround percentiles and whether the three
//! trajectory hashes agree (they must).

use std::fmt::Write as _;
use std::path::Path;
use std::time::{Duration, Instant};

use amt_hil::launch::{ChildPrograms, LaunchOutcome, LaunchSettings};
use amt_hil::{RunSettings, run_in_process};
use amt_mpc::MpcConfig;
use ctrl_rt::CtrlConfig;
use hil_rt::timing::MetricSummary;
use hil_rt::{Metric, RunMode, ShutdownFlag, WaitStrategy};
use plant_rt::PlantParams;

/// A run could not be made (a slow run is never an error).
#[derive(Debug, thiserror::Error)]
pub enum LockstepError {
    /// The settings or the in-process run failed.
    #[error(transparent)]
    Run(#[from] amt_hil::RunError),
    /// An embedded configuration did not load.
    #[error("embedded {what} config: {message}")]
    Config {
        /// Which document.
        what: &'static str,
        /// What was wrong.
        message: String,
    },
    /// The scenario's length is unknown.
    #[error("scenario length: {0}")]
    Duration(String),
    /// A two-process run could not be launched.
    #[error("{run} run")]
    Launch {
        /// Which run.
        run: &'static str,
        /// What the launcher said.
        #[source]
        source: amt_hil::launch::LaunchError,
    },
}

/// The three runs, in print order.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RunKind {
    /// The in-process runner.
    InProcess,
    /// Two processes, both busy-polling.
    BusyPoll,
    /// Two processes, both waiting on events.
    Event,
}

impl RunKind {
    /// The row label.
    pub fn label(self) -> &'static str {
        match self {
            RunKind::InProcess => "in-process",
            RunKind::BusyPoll => "two-process busy-poll",
            RunKind::Event => "two-process event",
        }
    }
}

/// What one run measured.
pub struct RunFigures {
    /// Which run.
    pub kind: RunKind,
    /// Wall time of the whole call (process start-up and report merge included), s.
    pub wall_s: f64,
    /// Plant ticks run.
    pub ticks: u64,
    /// The plant's tick loop alone, s (two-process only).
    pub loop_s: Option<f64>,
    /// Plant publish → answer received (two-process only).
    pub turnaround: Option<MetricSummary>,
    /// SHA-256 of the trajectory.
    pub trajectory_sha256: String,
    /// Set when the run did not end cleanly (the launcher's exit code name).
    pub problem: Option<String>,
}

/// Runs `settings` in process (embedded configurations) and times the whole call.
pub fn in_process(settings: &RunSettings) -> Result<RunFigures, LockstepError> {
    let config = |what, e: &dyn std::fmt::Display| LockstepError::Config {
        what,
        message: e.to_string(),
    };
    let plant_params = PlantParams::default_embedded();
    let ctrl_config = CtrlConfig::default_embedded().map_err(|e| config("controller", &e))?;
    let mpc_config = MpcConfig::default_embedded().map_err(|e| config("MPC", &e))?;
    let started = Instant::now();
    let (report, _) = run_in_process(
        &plant_params,
        &ctrl_config,
        &mpc_config,
        settings,
        std::io::sink(),
    )?;
    Ok(RunFigures {
        kind: RunKind::InProcess,
        wall_s: started.elapsed().as_secs_f64(),
        ticks: planned_ticks(settings)?,
        loop_s: None,
        turnaround: None,
        trajectory_sha256: report.trajectory_sha256,
        problem: None,
    })
}

/// The simulated length (the scenario's unless given), s.
pub fn duration_s(settings: &RunSettings) -> Result<f64, LockstepError> {
    Ok(settings.duration_s.unwrap_or(settings.scenario.duration_s))
}

/// Plant ticks of the run.
fn planned_ticks(settings: &RunSettings) -> Result<u64, LockstepError> {
    Ok((duration_s(settings)? * settings.plant_rate_hz).round() as u64)
}

/// The line naming what runs and where the children come from.
pub fn header_line(
    settings: &RunSettings,
    programs: &ChildPrograms,
) -> Result<String, LockstepError> {
    let duration_s = duration_s(settings)?;
    Ok(format!(
        "lockstep: {} with {}, {duration_s} s simulated at {} Hz ({} ticks), children: {}",
        settings.scenario.name,
        settings.controller.name(),
        settings.plant_rate_hz,
        planned_ticks(settings)?,
        match programs {
            ChildPrograms::SelfExe => "this executable".to_owned(),
            ChildPrograms::Dir(d) => d.display().to_string(),
        }
    ))
}

/// One two-process run of `kind` (not [`RunKind::InProcess`]) into `out`, with a timeout
/// generous against the in-process wall time; also whether it was interrupted.
pub fn two_process(
    kind: RunKind,
    settings: &RunSettings,
    programs: &ChildPrograms,
    out: &Path,
    in_process_s: f64,
    shutdown: &ShutdownFlag,
) -> Result<(RunFigures, bool), LockstepError> {
    let mut launch = LaunchSettings::new(
        settings.clone(),
        RunMode::LockStep,
        out.join(match kind {
            RunKind::Event => "event",
            _ => "busy-poll",
        }),
    );
    launch.programs = programs.clone();
    if kind == RunKind::Event {
        launch.plant_overrides.command_wait = Some(WaitStrategy::Event);
        launch.ctrl_overrides.wait = Some(WaitStrategy::Event);
    }
    // A hang must end; generous, this is not a speed limit.
    launch.run_timeout = Some(Duration::from_secs_f64(60.0 + 50.0 * in_process_s));
    let started = Instant::now();
    let outcome =
        amt_hil::launch::launch(&launch, shutdown).map_err(|source| LockstepError::Launch {
            run: kind.label(),
            source,
        })?;
    let wall_s = started.elapsed().as_secs_f64();
    Ok((figures(kind, wall_s, &outcome), outcome.interrupted))
}

fn figures(kind: RunKind, wall_s: f64, outcome: &LaunchOutcome) -> RunFigures {
    let plant = outcome.plant_report();
    let problem = if outcome.exit == hil_rt::process::ExitCode::Success {
        None
    } else {
        Some(format!(
            "exit {} ({}){}",
            outcome.exit.code(),
            outcome.exit.name(),
            if outcome.timed_out { ", TIMED OUT" } else { "" }
        ))
    };
    RunFigures {
        kind,
        wall_s,
        ticks: plant.map_or(0, |p| p.ticks_run),
        loop_s: plant.map(|p| p.wall_time_s),
        turnaround: plant.and_then(|p| {
            p.deadline
                .metrics
                .iter()
                .find(|m| m.name == Metric::Turnaround)
                .cloned()
        }),
        trajectory_sha256: outcome.report.trajectory_sha256.clone(),
        problem,
    }
}

/// The run table and the turnaround percentiles.
pub fn table(runs: &[RunFigures]) -> String {
    let mut out = String::new();
    let base = runs.first().map_or(1.0, |r| r.wall_s);
    let _ = writeln!(
        out,
        "{:<22} | {:>8} {:>8} {:>9} {:>11} | {:>8} {:>11} | trajectory sha256",
        "run", "ticks", "wall s", "/ in-proc", "ticks/s", "loop s", "loop tick/s",
    );
    for r in runs {
        let (loop_s, loop_rate) = match r.loop_s {
            Some(s) if s > 0.0 => (format!("{s:.2}"), format!("{:.0}", r.ticks as f64 / s)),
            _ => ("-".to_owned(), "-".to_owned()),
        };
        let _ = writeln!(
            out,
            "{:<22} | {:>8} {:>8.2} {:>8.2}x {:>11.0} | {:>8} {:>11} | {}{}",
            r.kind.label(),
            r.ticks,
            r.wall_s,
            r.wall_s / base,
            r.ticks as f64 / r.wall_s,
            loop_s,
            loop_rate,
            r.trajectory_sha256,
            r.problem
                .as_ref()
                .map_or_else(String::new, |p| format!("  [{p}]")),
        );
    }
    out.push_str(
        "wall = the whole call (two-process: spawn, run, report merge); loop = the plant's tick \
         loop alone\n",
    );
    out.push_str(&turnaround_table(runs));
    out
}

/// The plant's turnaround percentiles per two-process run.
fn turnaround_table(runs: &[RunFigures]) -> String {
    let mut out = format!(
        "{:<22} | {:>9} {:>9} {:>9} {:>9} {:>9} {:>10}\n",
        "turnaround [us]", "count", "p50", "p90", "p99", "p99.9", "max"
    );
    for r in runs {
        if let Some(m) = &r.turnaround {
            let _ = writeln!(
                out,
                "{:<22} | {}",
                r.kind.label(),
                m.percentiles.us_columns()
            );
        } else if r.kind != RunKind::InProcess {
            let _ = writeln!(out, "{:<22} | no plant report", r.kind.label());
        }
    }
    out
}

/// The hash comparison and the target as text, and whether all is well (every hash
/// equal to the first run's, every run ended cleanly).
pub fn verdict(runs: &[RunFigures]) -> (String, bool) {
    let mut out = String::new();
    let (Some(first), Some(busy)) = (runs.first(), runs.get(1)) else {
        return (out, false);
    };
    let reference = &first.trajectory_sha256;
    let mismatched: Vec<&RunFigures> = runs
        .iter()
        .filter(|r| &r.trajectory_sha256 != reference)
        .collect();
    let same = mismatched.is_empty();
    if same {
        let _ = writeln!(
            out,
            "trajectory hashes: identical in all {} runs",
            runs.len()
        );
    }
    for r in &mismatched {
        let _ = writeln!(
            out,
            "!!! MISMATCH !!! {} trajectory sha256 {} differs from in-process {}",
            r.kind.label(),
            r.trajectory_sha256,
            reference
        );
    }
    let ratio = busy.wall_s / first.wall_s;
    let busy_same = busy.trajectory_sha256 == *reference;
    let _ = writeln!(
        out,
        "target (two-process lock-step within 3x of in-process, same trajectory hash): \
         {ratio:.2}x, hash {} -> {}",
        if busy_same { "identical" } else { "DIFFERENT" },
        if ratio <= 3.0 && busy_same {
            "met"
        } else {
            "NOT met"
        }
    );
    let failed = runs.iter().any(|r| r.problem.is_some());
    if failed {
        out.push_str("a two-process run did not end cleanly (see the run table)\n");
    }
    (out, same && !failed)
}
