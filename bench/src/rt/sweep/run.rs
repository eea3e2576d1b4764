//! Running the sweep: per cell the lock-step run (in process, for control quality) and the
//! real-time run (two processes through the launcher, for deadline misses).

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::time::Duration;

use amt_core::config::{SetOverride, documents};
use amt_hil::bounds::time_optimal_report;
use amt_hil::launch::{ChildPrograms, LaunchOutcome, LaunchSettings};
use amt_hil::{RunSettings, Scenario, run_in_process};
use amt_mpc::MpcConfig;
use hil_rt::timing::us;
use hil_rt::{RunMode, ShutdownFlag};
use plant_rt::node::NodeOverrides;

use super::{
    BoundAtRate, CellResult, CellSpec, LockStepResult, RealTimeResult, SWEEP_FORMAT,
    SWEEP_FORMAT_VERSION, SweepConfig, SweepError, SweepProgress, SweepResults, SweepSpec, metric,
};

/// Runs the sweep, writing each cell's files under `out_dir`.
///
/// `shutdown` is polled between runs and handed to the launcher (Ctrl-C stops the running
/// cell cleanly); the results then hold the cells that ran and `interrupted`.
pub fn run_sweep(
    spec: &SweepSpec,
    config: &SweepConfig,
    programs: &ChildPrograms,
    out_dir: &Path,
    shutdown: &ShutdownFlag,
    progress: &mut dyn SweepProgress,
) -> Result<SweepResults, SweepError> {
    spec.validate()?;
    let cells = spec.cells()?;
    let mut results = SweepResults {
        format: SWEEP_FORMAT.to_owned(),
        version: SWEEP_FORMAT_VERSION,
        spec: spec.clone(),
        config_sha256: config.sha256(),
        bounds: time_optimal_bounds(config, &cells)?,
        cells: Vec::new(),
        interrupted: false,
    };
    let sweep = Sweep {
        spec,
        config,
        programs,
        out_dir,
        shutdown,
    };
    for cell in &cells {
        if shutdown.is_raised() {
            results.interrupted = true;
            break;
        }
        let (result, stopped) = sweep.run_cell(cell, progress)?;
        results.cells.push(result);
        if stopped {
            results.interrupted = true;
            break;
        }
    }
    Ok(results)
}

/// The time-optimal bound of the 1→2 shift at each plant rate among `cells`.
fn time_optimal_bounds(
    config: &SweepConfig,
    cells: &[CellSpec],
) -> Result<Vec<BoundAtRate>, SweepError> {
    let mut bounds: Vec<BoundAtRate> = Vec::new();
    for cell in cells {
        if bounds.iter().any(|b| b.plant_rate_hz == cell.plant_rate_hz) {
            continue;
        }
        let initial = Scenario::shift_1_2()?.initial;
        let bound = time_optimal_report(
            &config.plant,
            &config.ctrl,
            &initial,
            2,
            None,
            1.0 / cell.plant_rate_hz,
            Some(config.mpc.limits.motors().map(|m| m.motor_speed_rad_s)),
        )
        .map_err(|e| SweepError::Run {
            cell: cell.id(),
            message: format!("time-optimal bound: {e}"),
        })?;
        bounds.push(BoundAtRate {
            plant_rate_hz: cell.plant_rate_hz,
            bound,
        });
    }
    Ok(bounds)
}

/// What every cell's runs share.
struct Sweep<'a> {
    spec: &'a SweepSpec,
    config: &'a SweepConfig,
    programs: &'a ChildPrograms,
    out_dir: &'a Path,
    shutdown: &'a ShutdownFlag,
}

impl Sweep<'_> {
    /// Runs one cell's lock-step and real-time parts as the spec asks; also whether the
    /// real-time run was interrupted.
    fn run_cell(
        &self,
        cell: &CellSpec,
        progress: &mut dyn SweepProgress,
    ) -> Result<(CellResult, bool), SweepError> {
        let (spec, out_dir) = (self.spec, self.out_dir);
        let id = cell.id();
        let cell_dir = out_dir.join("cells").join(&id);
        let mut result = CellResult {
            id,
            spec: cell.clone(),
            lock_step: None,
            real_time: None,
        };
        if spec.lock_step {
            progress.start(cell, "lock-step");
            let write_csv = cell.rate_hz == spec.figure_rate_hz
                && (cell.horizon.is_none() || cell.horizon == Some(spec.figure_horizon));
            let r = run_lock_step(spec, self.config, cell, &cell_dir, out_dir, write_csv)?;
            progress.done(cell, "lock-step", &lock_step_line(&r));
            result.lock_step = Some(r);
        }
        let mut stopped = false;
        if let Some(duration_s) = spec.real_time_s
            && !self.shutdown.is_raised()
        {
            progress.start(cell, "real-time");
            let r = self.run_real_time(cell, duration_s, &cell_dir)?;
            progress.done(cell, "real-time", &real_time_line(&r));
            stopped = r.exit_name == "interrupted";
            result.real_time = Some(r);
        }
        Ok((result, stopped))
    }

    /// The real-time part of `cell`: two processes on the wall clock for `duration_s`.
    fn run_real_time(
        &self,
        cell: &CellSpec,
        duration_s: f64,
        cell_dir: &Path,
    ) -> Result<RealTimeResult, SweepError> {
        let dir = cell_dir.join("real-time");
        let (spec, config) = (self.spec, self.config);
        let launch = real_time_launch(spec, config, cell, duration_s, self.programs, &dir)?;
        let outcome =
            amt_hil::launch::launch(&launch, self.shutdown).map_err(|e| SweepError::Run {
                cell: cell.id(),
                message: format!("real-time: {e}"),
            })?;
        real_time_result(cell, duration_s, &outcome, &dir, self.out_dir)
    }
}

/// The progress line of a lock-step run.
fn lock_step_line(r: &LockStepResult) -> String {
    match &r.shift {
        Some(s) if s.completed => format!("shift {:.3} s", s.total_s),
        Some(s) => format!("shift NOT completed ({:?})", s.unfinished_phase),
        None => "no shift".to_owned(),
    }
}

/// The progress line of a real-time run.
fn real_time_line(r: &RealTimeResult) -> String {
    format!(
        "{} misses of {} ({:.3} %), compute p99.9 {:.1} us",
        r.deadline.misses,
        r.deadline.deadlines,
        r.deadline.miss_rate * 100.0,
        metric(&r.deadline, hil_rt::Metric::Compute).map_or(0.0, |m| us(m.percentiles.p999_ns))
    )
}

/// The MPC settings of a cell: its horizon, and the time budget = the command window.
fn mpc_for(config: &SweepConfig, cell: &CellSpec) -> MpcConfig {
    let mut mpc = config.mpc.clone();
    if let Some(n) = cell.horizon {
        mpc.mpc.horizon_steps = n;
        mpc.mpc.move_blocks.clear();
    }
    mpc.mpc.time_budget_s = cell.command_window_ns(config.command_window_fraction) as f64 * 1e-9;
    mpc
}

fn run_settings(cell: &CellSpec, duration_s: f64) -> Result<RunSettings, SweepError> {
    let mut run = RunSettings::new(Scenario::shift_1_2()?, cell.controller);
    run.plant_rate_hz = cell.plant_rate_hz;
    run.controller_divisor = cell.controller_divisor;
    run.duration_s = Some(duration_s);
    Ok(run)
}

fn relative(path: &Path, base: &Path) -> String {
    path.strip_prefix(base)
        .unwrap_or(path)
        .display()
        .to_string()
}

fn io_error(path: &Path) -> impl FnOnce(std::io::Error) -> SweepError + '_ {
    move |source| SweepError::Io {
        path: path.to_path_buf(),
        source,
    }
}

fn run_lock_step(
    spec: &SweepSpec,
    config: &SweepConfig,
    cell: &CellSpec,
    cell_dir: &Path,
    out_dir: &Path,
    write_csv: bool,
) -> Result<LockStepResult, SweepError> {
    let settings = run_settings(cell, spec.lock_step_s)?;
    let mpc = mpc_for(config, cell);
    let failed = |e: amt_hil::RunError| SweepError::Run {
        cell: cell.id(),
        message: format!("lock-step: {e}"),
    };
    let (report, trajectory_file) = if write_csv {
        let dir = cell_dir.join("lock-step");
        std::fs::create_dir_all(&dir).map_err(io_error(&dir))?;
        let path = dir.join("trajectory.csv");
        let file = File::create(&path).map_err(io_error(&path))?;
        let (report, mut sink) = run_in_process(
            &config.plant,
            &config.ctrl,
            &mpc,
            &settings,
            BufWriter::new(file),
        )
        .map_err(failed)?;
        sink.flush().map_err(io_error(&path))?;
        (report, Some(relative(&path, out_dir)))
    } else {
        let (report, _) = run_in_process(
            &config.plant,
            &config.ctrl,
            &mpc,
            &settings,
            std::io::sink(),
        )
        .map_err(failed)?;
        (report, None)
    };
    let shift = report
        .all_shifts
        .iter()
        .find(|s| s.from_gear == 1 && s.to_gear == 2)
        .cloned();
    Ok(LockStepResult {
        shift,
        rms_error_mm: [
            report.rms_error_mm.clutch,
            report.rms_error_mm.select,
            report.rms_error_mm.shift,
        ],
        controller_stats: report.controller_stats,
        trajectory_sha256: report.trajectory_sha256,
        trajectory_rows: report.trajectory_rows,
        trajectory_file,
    })
}

/// The launcher's settings of a cell's real-time run into `dir`.
fn real_time_launch(
    spec: &SweepSpec,
    config: &SweepConfig,
    cell: &CellSpec,
    duration_s: f64,
    programs: &ChildPrograms,
    dir: &Path,
) -> Result<LaunchSettings, SweepError> {
    let mut run = run_settings(cell, duration_s)?;
    // About 100 rows per second: the trajectory is kept for inspection, the figures come
    // from the lock-step runs.
    run.log_every_ticks = Some(((cell.plant_rate_hz / 100.0).round() as u32).max(1));
    let mut launch = LaunchSettings::new(run, RunMode::RealTime, dir.to_path_buf());
    launch.programs = programs.clone();
    let mpc = mpc_for(config, cell);
    launch.sets.push(SetOverride::new(
        documents::MPC,
        "mpc.time_budget_s",
        mpc.mpc.time_budget_s,
    ));
    if let Some(n) = cell.horizon {
        launch.sets.push(SetOverride::new(
            documents::MPC,
            "mpc.horizon_steps",
            n as i64,
        ));
    }
    launch.plant_overrides = NodeOverrides {
        overrun_policy: Some(spec.overrun_policy),
        ..spec.plant.clone()
    };
    launch.ctrl_overrides = spec.ctrl.clone();
    // A hang must end (generous: start-up, MPC set-up, the report).
    launch.run_timeout = Some(Duration::from_secs_f64(3.0 * duration_s + 60.0));
    Ok(launch)
}

/// What a cell's real-time run reported (its folder `dir`, paths relative to `out_dir`).
fn real_time_result(
    cell: &CellSpec,
    duration_s: f64,
    outcome: &LaunchOutcome,
    dir: &Path,
    out_dir: &Path,
) -> Result<RealTimeResult, SweepError> {
    let plant = outcome.plant_report().ok_or_else(|| SweepError::Run {
        cell: cell.id(),
        message: format!(
            "real-time: the plant wrote no report (exit {} {})",
            outcome.exit.code(),
            outcome.exit.name()
        ),
    })?;
    let mut hlogs = BTreeMap::new();
    for file in &plant.hlog_files {
        let path = PathBuf::from(file);
        if let Some(name) = path.file_stem().and_then(|s| s.to_str()) {
            let metric = name.strip_prefix("plant-").unwrap_or(name).to_owned();
            hlogs.insert(metric, relative(&path, out_dir));
        }
    }
    let ctrl_process = outcome.sections().and_then(|p| p.ctrl_process.as_ref());
    let ctrl_stats = ctrl_process.map(|c| c.controller_stats);
    let ctrl_rt_settings = ctrl_process
        .map(|c| c.rt_settings.clone())
        .unwrap_or_default();
    Ok(RealTimeResult {
        exit_code: outcome.exit.code(),
        exit_name: outcome.exit.name().to_owned(),
        duration_s,
        deadline: plant.deadline.clone(),
        command_window_ns: plant.command_window_ns,
        controller_stats: ctrl_stats,
        hlogs,
        safety: plant.safety.clone(),
        plant_rt_settings: plant.rt_settings.clone(),
        ctrl_rt_settings,
        folder: relative(dir, out_dir),
    })
}
