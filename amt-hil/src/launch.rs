//! The two-process launcher: plant-rt and ctrl-rt as child processes over iceoryx2.
//!
//! [`launch`] starts the controller and the plant for a scenario, waits for both, watches
//! for the death of either and for Ctrl-C, then merges what they wrote into one report:
//! the phase table and tracking figures are rebuilt from the plant's `trajectory.csv` with
//! the same [`ReportBuilder`] as the in-process runner (so the two are comparable field by
//! field, `trajectory_sha256` included), and the plant's deadline accounting, the safety
//! events and both processes' own reports go into `report.extra` (`deadline`, `safety`,
//! `plant_process`, `ctrl_process`, `children`).
//!
//! The children are, by default, this very executable re-run with a first argument
//! `plant-rt` or `ctrl-rt` (see [`run_child_if_requested`]), so `cargo run -p amt-hil` needs
//! no other binary; [`ChildPrograms::Dir`] uses the standalone `plant-rt` / `ctrl-rt`
//! binaries instead. Each run gets its own iceoryx2 prefix, so parallel runs never meet.
//!
//! Ctrl-C: the terminal delivers SIGINT to the whole process group; each child stops its
//! loop at the next tick and writes its report. The launcher additionally sends SIGTERM
//! (and SIGKILL after a grace period) so a child started outside a terminal stops too.

use std::fs::{self, File};
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use ctrl_rt::TcuMode;
use hil_rt::{ShutdownFlag, TrajectoryRow};
use serde_json::Value;

use crate::report::{Report, ReportBuilder};
use crate::runner::{RunError, RunSettings};
use crate::scenario::Scenario;

/// First argument that makes the `amt-hil` executable act as the plant process.
pub const PLANT_CHILD_ARG: &str = "plant-rt";
/// First argument that makes the `amt-hil` executable act as the controller process.
pub const CTRL_CHILD_ARG: &str = "ctrl-rt";

/// If this process was started as a launcher child (`amt-hil plant-rt ...` or
/// `amt-hil ctrl-rt ...`), runs that process and returns its exit code. Call it first in
/// `main`: `if let Some(code) = run_child_if_requested() { std::process::exit(code) }`.
pub fn run_child_if_requested() -> Option<i32> {
    let mut args = std::env::args_os();
    let program = args.next()?;
    let role = args.next()?;
    let rest = std::iter::once(program).chain(args);
    if role == PLANT_CHILD_ARG {
        Some(plant_rt::node::cli::main_with_args(rest))
    } else if role == CTRL_CHILD_ARG {
        Some(ctrl_rt::node::cli::main_with_args(rest))
    } else {
        None
    }
}

/// How the two processes run.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LaunchMode {
    /// Publish, wait for the answer, step: deterministic; equals the in-process run.
    LockStep,
    /// Fixed-rate ticks with deadline accounting.
    RealTime,
}

impl LaunchMode {
    /// Flag value of the plant's `--mode`.
    pub fn name(self) -> &'static str {
        match self {
            LaunchMode::LockStep => "lock-step",
            LaunchMode::RealTime => "real-time",
        }
    }
}

/// Which executables to start.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum ChildPrograms {
    /// This executable with first argument `plant-rt` / `ctrl-rt` (needs `main` to call
    /// [`run_child_if_requested`]).
    SelfExe,
    /// `<dir>/plant-rt` and `<dir>/ctrl-rt`.
    Dir(PathBuf),
}

/// Everything the launcher needs.
#[derive(Clone, Debug)]
pub struct LaunchSettings {
    /// Scenario, controller, rates, duration, logging (as for the in-process runner).
    pub run: RunSettings,
    /// Lock-step or real-time.
    pub mode: LaunchMode,
    /// Folder for report files, the trajectory, `.hlog`s and the children's logs.
    pub out_dir: PathBuf,
    /// Which executables to start.
    pub programs: ChildPrograms,
    /// iceoryx2 run prefix [default: unique per launch].
    pub run_prefix: Option<String>,
    /// Plant parameter file for the plant (`--plant-config`).
    pub plant_config: Option<PathBuf>,
    /// Controller calibration file (`--ctrl-config`).
    pub ctrl_config: Option<PathBuf>,
    /// MPC settings file (`--mpc-config`).
    pub mpc_config: Option<PathBuf>,
    /// Plant process configuration (`plant-rt --config`).
    pub plant_node_config: Option<PathBuf>,
    /// Controller process configuration (`ctrl-rt --config`).
    pub ctrl_node_config: Option<PathBuf>,
    /// Extra flags for plant-rt (e.g. `--fifo-priority 80 --cpu 1`).
    pub plant_args: Vec<String>,
    /// Extra flags for ctrl-rt (e.g. `--wait busy-poll`).
    pub ctrl_args: Vec<String>,
    /// Stop both children if the run takes longer than this (a hang must not last forever).
    pub run_timeout: Option<Duration>,
    /// After the controller died, let the plant run this long (to reach and report its safe
    /// state) before stopping it.
    pub controller_death_grace: Duration,
}

impl LaunchSettings {
    /// Defaults for `run` in `mode`, writing into `out_dir`, children from this executable.
    pub fn new(run: RunSettings, mode: LaunchMode, out_dir: PathBuf) -> Self {
        Self {
            run,
            mode,
            out_dir,
            programs: ChildPrograms::SelfExe,
            run_prefix: None,
            plant_config: None,
            ctrl_config: None,
            mpc_config: None,
            plant_node_config: None,
            ctrl_node_config: None,
            plant_args: Vec::new(),
            ctrl_args: Vec::new(),
            run_timeout: None,
            controller_death_grace: Duration::from_millis(300),
        }
    }
}

/// How a child ended.
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize)]
pub struct ChildExit {
    /// `plant-rt` or `ctrl-rt`.
    pub name: &'static str,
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

/// What a launch produced.
#[derive(Debug)]
pub struct LaunchOutcome {
    /// The merged report (same shape as the in-process one, plus `extra` sections).
    pub report: Report,
    /// The plant child.
    pub plant: ChildExit,
    /// The controller child.
    pub ctrl: ChildExit,
    /// Ctrl-C (or SIGTERM) stopped the run.
    pub interrupted: bool,
    /// The run timeout stopped the run.
    pub timed_out: bool,
    /// Paths of the files written.
    pub files: Vec<PathBuf>,
}

/// Why a launch failed.
#[derive(Debug, thiserror::Error)]
pub enum LaunchError {
    /// Bad settings.
    #[error("{0}")]
    Run(#[from] RunError),
    /// A file or process operation failed.
    #[error("{what}: {source}")]
    Io {
        /// What was being done.
        what: String,
        /// The OS error.
        source: std::io::Error,
    },
    /// A child's report is missing or unreadable.
    #[error("{0}")]
    ChildReport(String),
}

fn io(what: impl Into<String>) -> impl FnOnce(std::io::Error) -> LaunchError {
    let what = what.into();
    move |source| LaunchError::Io { what, source }
}

fn program(programs: &ChildPrograms, role: &str) -> Result<Command, LaunchError> {
    Ok(match programs {
        ChildPrograms::SelfExe => {
            let exe = std::env::current_exe().map_err(io("locating the amt-hil executable"))?;
            let mut c = Command::new(exe);
            c.arg(role);
            c
        }
        ChildPrograms::Dir(dir) => Command::new(dir.join(role)),
    })
}

fn trace_arg(scenario: Scenario) -> String {
    match scenario {
        Scenario::Shift12 => format!("constant:{}", crate::scenario::SHIFT_1_2_SPEED_MPS),
        Scenario::Ftp75 => "ftp75".to_string(),
    }
}

fn tcu_mode_arg(mode: TcuMode) -> String {
    match mode {
        TcuMode::Schedule => "schedule".to_string(),
        TcuMode::ForcedShift { target_gear } => format!("forced-shift:{target_gear}"),
    }
}

/// The plant-rt and ctrl-rt argument lists for `settings` (run prefix included).
pub fn child_args(
    settings: &LaunchSettings,
    run_prefix: &str,
) -> Result<(Vec<String>, Vec<String>), LaunchError> {
    let run = &settings.run;
    let scenario = run.scenario;
    let duration_s = match run.duration_s {
        Some(d) => d,
        None => scenario.default_duration_s().map_err(RunError::from)?,
    };
    let init = scenario.initial_condition();
    let out = settings.out_dir.display().to_string();
    // f64 Display is the shortest round-trip form: the child parses back the same bits.
    let mut plant = vec![
        "--run-prefix".to_string(),
        run_prefix.to_string(),
        "--mode".into(),
        settings.mode.name().into(),
        "--initial-gear".into(),
        init.gear.to_string(),
        "--initial-speed-mps".into(),
        init.vehicle_speed_mps.to_string(),
        "--trace".into(),
        trace_arg(scenario),
        "--duration-s".into(),
        duration_s.to_string(),
        "--rate-hz".into(),
        run.plant_rate_hz.to_string(),
        "--controller-divisor".into(),
        run.controller_divisor.to_string(),
        "--log-every".into(),
        run.effective_log_every_ticks().to_string(),
        "--out".into(),
        out.clone(),
    ];
    for (flag, path) in [
        ("--config", &settings.plant_node_config),
        ("--plant-config", &settings.plant_config),
    ] {
        if let Some(p) = path {
            plant.push(flag.into());
            plant.push(p.display().to_string());
        }
    }
    plant.extend(settings.plant_args.iter().cloned());
    let mut ctrl = vec![
        "--run-prefix".to_string(),
        run_prefix.to_string(),
        "--controller".into(),
        run.controller.name().into(),
        "--tcu-mode".into(),
        tcu_mode_arg(scenario.tcu_mode()),
        // Lock-step must be bit-reproducible, so wall time may not decide MPC fallbacks.
        "--mpc-budget-clock".into(),
        match settings.mode {
            LaunchMode::LockStep => "frozen".into(),
            LaunchMode::RealTime => "monotonic".into(),
        },
        "--out".into(),
        out,
    ];
    for (flag, path) in [
        ("--config", &settings.ctrl_node_config),
        ("--ctrl-config", &settings.ctrl_config),
        ("--mpc-config", &settings.mpc_config),
    ] {
        if let Some(p) = path {
            ctrl.push(flag.into());
            ctrl.push(p.display().to_string());
        }
    }
    ctrl.extend(settings.ctrl_args.iter().cloned());
    Ok((plant, ctrl))
}

fn spawn(settings: &LaunchSettings, role: &str, args: &[String]) -> Result<Child, LaunchError> {
    let log_path = settings.out_dir.join(format!("{role}.log"));
    let log = File::create(&log_path).map_err(io(format!("creating {}", log_path.display())))?;
    let log_err = log
        .try_clone()
        .map_err(io(format!("duplicating {}", log_path.display())))?;
    program(&settings.programs, role)?
        .args(args)
        .stdin(Stdio::null())
        .stdout(log)
        .stderr(log_err)
        .spawn()
        .map_err(io(format!("starting {role}")))
}

fn signal(child: &Child, sig: libc::c_int) {
    if let Ok(pid) = libc::pid_t::try_from(child.id()) {
        // SAFETY: plain kill(2) on our own child's pid (not yet reaped, so not reused).
        unsafe {
            libc::kill(pid, sig);
        }
    }
}

struct Watched {
    name: &'static str,
    child: Child,
    status: Option<ExitStatus>,
    stopped_by_launcher: bool,
    term_sent: Option<Instant>,
}

impl Watched {
    fn poll(&mut self) -> Result<bool, LaunchError> {
        if self.status.is_none() {
            self.status = self
                .child
                .try_wait()
                .map_err(io(format!("waiting for {}", self.name)))?;
        }
        Ok(self.status.is_some())
    }

    /// SIGTERM now, SIGKILL if it is still there `grace` later.
    fn stop(&mut self, grace: Duration) {
        if self.status.is_some() {
            return;
        }
        match self.term_sent {
            None => {
                signal(&self.child, libc::SIGTERM);
                self.term_sent = Some(Instant::now());
                self.stopped_by_launcher = true;
            }
            Some(t) if t.elapsed() > grace => {
                let _ = self.child.kill();
            }
            Some(_) => {}
        }
    }

    fn exit(&self, died_early: bool) -> ChildExit {
        use std::os::unix::process::ExitStatusExt;
        ChildExit {
            name: self.name,
            pid: self.child.id(),
            code: self.status.and_then(|s| s.code()),
            signal: self.status.and_then(|s| s.signal()),
            died_early,
            stopped_by_launcher: self.stopped_by_launcher,
        }
    }
}

fn read_json(path: &Path) -> Result<Value, LaunchError> {
    let text = fs::read_to_string(path)
        .map_err(|e| LaunchError::ChildReport(format!("{}: {e}", path.display())))?;
    serde_json::from_str(&text)
        .map_err(|e| LaunchError::ChildReport(format!("{}: {e}", path.display())))
}

/// Starts both processes, waits, and merges their outputs into one report.
///
/// `shutdown` is polled while waiting (raise it from a SIGINT handler: Ctrl-C stops both
/// children cleanly and the partial report is still written).
pub fn launch(
    settings: &LaunchSettings,
    shutdown: &ShutdownFlag,
) -> Result<LaunchOutcome, LaunchError> {
    settings.run.ticks()?;
    fs::create_dir_all(&settings.out_dir)
        .map_err(io(format!("creating {}", settings.out_dir.display())))?;
    // Stale outputs of an earlier run in the same folder must not be mistaken for this one.
    for f in ["plant-report.json", "ctrl-report.json", "trajectory.csv"] {
        let _ = fs::remove_file(settings.out_dir.join(f));
    }
    let prefix = settings
        .run_prefix
        .clone()
        .unwrap_or_else(ipc_types::unique_run_prefix);
    let (plant_args, ctrl_args) = child_args(settings, &prefix)?;

    let started = Instant::now();
    let mut ctrl = Watched {
        name: CTRL_CHILD_ARG,
        child: spawn(settings, CTRL_CHILD_ARG, &ctrl_args)?,
        status: None,
        stopped_by_launcher: false,
        term_sent: None,
    };
    let mut plant = match spawn(settings, PLANT_CHILD_ARG, &plant_args) {
        Ok(child) => Watched {
            name: PLANT_CHILD_ARG,
            child,
            status: None,
            stopped_by_launcher: false,
            term_sent: None,
        },
        Err(e) => {
            let _ = ctrl.child.kill();
            let _ = ctrl.child.wait();
            return Err(e);
        }
    };

    let grace = Duration::from_secs(5);
    let mut interrupted = false;
    let mut timed_out = false;
    let mut ctrl_died_at: Option<Instant> = None;
    let mut plant_done_at: Option<Instant> = None;
    let mut ctrl_died_early = false;
    let mut plant_died_early = false;
    loop {
        let plant_done = plant.poll()?;
        let ctrl_done = ctrl.poll()?;
        if plant_done && ctrl_done {
            break;
        }
        if shutdown.is_raised() {
            interrupted = true;
        }
        if let Some(limit) = settings.run_timeout
            && started.elapsed() > limit
        {
            timed_out = true;
        }
        if interrupted || timed_out {
            plant.stop(grace);
            ctrl.stop(grace);
        }
        if ctrl_done && !plant_done {
            // The controller went away while the plant still runs. A clean exit (code 0) is
            // its answer to the plant's end-of-run message racing the plant's own exit; any
            // other end is a crash or a kill.
            let at = *ctrl_died_at.get_or_insert_with(|| {
                ctrl_died_early =
                    !interrupted && !timed_out && !ctrl.status.is_some_and(|s| s.success());
                Instant::now()
            });
            if ctrl_died_early && at.elapsed() > settings.controller_death_grace {
                plant.stop(grace);
            }
        }
        if plant_done && !ctrl_done {
            let at = *plant_done_at.get_or_insert_with(|| {
                plant_died_early = !plant.status.is_some_and(|s| s.success());
                Instant::now()
            });
            // The plant tells the controller the run is over; give it a moment to go by itself.
            if at.elapsed() > Duration::from_secs(2) {
                ctrl.stop(grace);
            }
        }
        std::thread::sleep(Duration::from_millis(5));
    }

    let plant_exit = plant.exit(plant_died_early);
    let ctrl_exit = ctrl.exit(ctrl_died_early);
    let plant_report = read_json(&settings.out_dir.join("plant-report.json")).map_err(|e| {
        LaunchError::ChildReport(format!(
            "{e} (plant-rt exit code {:?}, signal {:?}; see {})",
            plant_exit.code,
            plant_exit.signal,
            settings.out_dir.join("plant-rt.log").display()
        ))
    })?;
    let ctrl_report = read_json(&settings.out_dir.join("ctrl-report.json")).unwrap_or(Value::Null);

    let csv_path = settings.out_dir.join("trajectory.csv");
    let file = File::open(&csv_path).map_err(io(format!("opening {}", csv_path.display())))?;
    let mut builder = ReportBuilder::new(settings.run.report);
    for (i, line) in BufReader::new(file).lines().enumerate() {
        let line = line.map_err(io(format!("reading {}", csv_path.display())))?;
        if i == 0 {
            continue;
        }
        let row = TrajectoryRow::parse_csv_line(&line).map_err(|e| {
            LaunchError::ChildReport(format!("{} line {}: {e}", csv_path.display(), i + 1))
        })?;
        builder.observe(&row);
    }
    let sha = plant_report["trajectory"]["sha256_hex"]
        .as_str()
        .unwrap_or_default()
        .to_string();
    let mode_name = match settings.mode {
        LaunchMode::LockStep => "two-process-lock-step",
        LaunchMode::RealTime => "two-process-real-time",
    };
    let mut report = builder.finish(settings.run.run_info(mode_name), sha);
    report
        .extra
        .insert("deadline".into(), plant_report["deadline"].clone());
    report
        .extra
        .insert("safety".into(), plant_report["safety"].clone());
    report.extra.insert(
        "controller_stats".into(),
        ctrl_report["controller_stats"].clone(),
    );
    report.extra.insert(
        "children".into(),
        serde_json::json!({
            "run_prefix": prefix,
            "plant": plant_exit,
            "ctrl": ctrl_exit,
            "interrupted": interrupted,
            "timed_out": timed_out,
            "wall_time_s": started.elapsed().as_secs_f64(),
        }),
    );
    report.extra.insert("plant_process".into(), plant_report);
    report.extra.insert("ctrl_process".into(), ctrl_report);

    let mut files = vec![
        csv_path,
        settings.out_dir.join("plant-report.json"),
        settings.out_dir.join("ctrl-report.json"),
        settings.out_dir.join("plant-rt.log"),
        settings.out_dir.join("ctrl-rt.log"),
    ];
    if let Ok(entries) = fs::read_dir(&settings.out_dir) {
        let mut hlogs: Vec<PathBuf> = entries
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|x| x == "hlog"))
            .collect();
        hlogs.sort();
        files.extend(hlogs);
    }
    Ok(LaunchOutcome {
        report,
        plant: plant_exit,
        ctrl: ctrl_exit,
        interrupted,
        timed_out,
        files,
    })
}

/// The `deadline` and `safety` sections of a two-process report as a text table (µs).
pub fn deadline_table(report: &Report) -> String {
    use std::fmt::Write as _;
    let mut out = String::new();
    let d = &report.extra.get("deadline").cloned().unwrap_or(Value::Null);
    let us = |v: &Value| v.as_f64().unwrap_or(0.0) / 1000.0;
    let _ = writeln!(
        out,
        "{:<18} {:>9} {:>9} {:>9} {:>9} {:>9} {:>10}",
        "timing [us]", "count", "p50", "p90", "p99", "p99.9", "max"
    );
    if let Some(metrics) = d["metrics"].as_array() {
        for m in metrics {
            let _ = writeln!(
                out,
                "{:<18} {:>9} {:>9.1} {:>9.1} {:>9.1} {:>9.1} {:>10.1}",
                m["name"].as_str().unwrap_or("?"),
                m["count"].as_u64().unwrap_or(0),
                us(&m["p50_ns"]),
                us(&m["p90_ns"]),
                us(&m["p99_ns"]),
                us(&m["p999_ns"]),
                us(&m["max_ns"]),
            );
        }
    }
    let _ = writeln!(
        out,
        "deadline misses {} of {} commands due ({:.3} %)",
        d["misses"].as_u64().unwrap_or(0),
        d["commands_due"].as_u64().unwrap_or(0),
        d["miss_rate"].as_f64().unwrap_or(0.0) * 100.0
    );
    if let Some(causes) = d["causes"].as_array() {
        let parts: Vec<String> = causes
            .iter()
            .map(|c| {
                format!(
                    "{} {}",
                    c[0].as_str().unwrap_or("?"),
                    c[1].as_u64().unwrap_or(0)
                )
            })
            .collect();
        let _ = writeln!(out, "miss causes: {}", parts.join(", "));
    }
    let s = &report.extra.get("safety").cloned().unwrap_or(Value::Null);
    let _ = writeln!(
        out,
        "safe-state entries {}, ticks in safe state {}, held ticks {}, re-attachments {}",
        s["safe_state_entries"].as_u64().unwrap_or(0),
        s["ticks_in_safe_state"].as_u64().unwrap_or(0),
        s["held_ticks"].as_u64().unwrap_or(0),
        s["reattachments"].as_u64().unwrap_or(0),
    );
    if let Some(children) = report.extra.get("children") {
        for name in ["plant", "ctrl"] {
            let c = &children[name];
            if c["died_early"].as_bool().unwrap_or(false) {
                let _ = writeln!(
                    out,
                    "{} (pid {}) DIED during the run: exit code {}, signal {}",
                    c["name"].as_str().unwrap_or(name),
                    c["pid"],
                    c["code"],
                    c["signal"]
                );
            }
        }
    }
    out
}
