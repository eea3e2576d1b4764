//! The two-process launcher: plant-rt and ctrl-rt as child processes over iceoryx2.
//!
//! [`launch`] starts the controller and the plant for a scenario, waits for both, watches
//! for the death of either and for Ctrl-C, then merges what they wrote into one report:
//! the phase table and tracking figures are rebuilt from the plant's `trajectory.csv` with
//! the same [`ReportBuilder`](crate::report::ReportBuilder) as the in-process runner (so the
//! two are comparable field by field, `trajectory_sha256` included), and the plant's
//! deadline accounting, the safety events and both processes' own reports go into the
//! report's typed [`ProcessSections`] (`deadline`, `safety`, `plant_process`,
//! `ctrl_process`, `children`, `exit`).
//!
//! The parts: [`spec`] (the run specification the children read), [`children`] (spawning,
//! watching, the end-of-run rules), [`merge`] (the children's outputs into one report),
//! [`exit`] (the exit code's precedence).
//!
//! The children are, by default, this very executable re-run with a first argument
//! `plant-rt` or `ctrl-rt` (see [`run_child_if_requested`]), so `cargo run -p amt-hil` needs
//! no other binary; [`ChildPrograms::Dir`] uses the standalone `plant-rt` / `ctrl-rt`
//! binaries instead. Each run gets its own iceoryx2 prefix, so parallel runs never meet.
//!
//! Ctrl-C: the terminal delivers SIGINT to the whole process group; each child stops its
//! loop at the next tick and writes its report. The launcher additionally sends SIGTERM
//! (and SIGKILL after a grace period) so a child started outside a terminal stops too.

use std::ffi::OsString;
use std::fs;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use amt_core::config::{DocumentError, SetOverride};
use can_bridge::node::CanSpec;
use ctrl_rt::node::CtrlOverrides;
use hil_rt::process::ExitCode;
use hil_rt::{OutputFiles, RunMode, ShutdownFlag};
use plant_rt::node::{NodeOverrides, PlantReport};

use crate::report::{CanSection, ChildExit, ChildrenSection, ProcessSections, Report};
use crate::runner::{RunError, RunSettings};

pub mod children;
pub mod exit;
pub mod merge;
pub mod spec;

pub use children::{EndGame, Seen, Stops};
pub use exit::{RunEnd, exit_code};
pub use spec::{RunSpec, check_child_args, child_args};

use children::Watched;
use merge::ChildOutputs;

/// First argument that makes the `amt-hil` executable act as the plant process.
pub const PLANT_CHILD_ARG: &str = "plant-rt";
/// First argument that makes the `amt-hil` executable act as the controller process.
pub const CTRL_CHILD_ARG: &str = "ctrl-rt";
/// First argument that makes the `amt-hil` executable act as the actuator-ECU emulator.
pub const ECU_CHILD_ARG: &str = "can-ecu";
/// First argument that makes the `amt-hil` executable act as the TCU gateway.
pub const GATEWAY_CHILD_ARG: &str = "can-gateway";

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
    } else if role == "can-bridge" {
        // The bridge's tools (`amt-hil can-bridge busload|replay|decode|...`): one executable
        // carries everything.
        Some(can_bridge::node::cli::main_with_args(rest))
    } else if role == ECU_CHILD_ARG || role == GATEWAY_CHILD_ARG {
        let sub = if role == ECU_CHILD_ARG {
            "ecu"
        } else {
            "gateway"
        };
        let mut rest = rest;
        let program = rest.next().unwrap_or_default();
        let args = [program, OsString::from(sub)].into_iter().chain(rest);
        Some(can_bridge::node::cli::main_with_args(args))
    } else {
        None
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
    pub mode: RunMode,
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
    /// `--set` overrides; each child gets those of its documents in its run specification.
    pub sets: Vec<SetOverride>,
    /// Single-key overrides of the plant's node configuration (e.g. the overrun policy,
    /// SCHED_FIFO), typed as the plant's own flags.
    pub plant_overrides: NodeOverrides,
    /// Single-key overrides of the controller's node configuration (e.g. its wait, an answer
    /// delay), typed as the controller's own flags.
    pub ctrl_overrides: CtrlOverrides,
    /// Run the loop over a CAN bus: the ECU emulator and the TCU gateway between the plant
    /// and the controller.
    pub can: Option<CanSettings>,
    /// Stop both children if the run takes longer than this (a hang must not last forever).
    pub run_timeout: Option<Duration>,
    /// After the controller died, let the plant run this long (to reach and report its safe
    /// state) before stopping it. Lock-step plants notice the death themselves within their
    /// resend interval and end the run on their own.
    pub controller_death_grace: Duration,
}

impl LaunchSettings {
    /// Whether the plant is served to an outside controller (`--controller external`,
    /// `amt-hil serve`): no `ctrl-rt` is started and the run waits for the user's.
    pub fn serves_outside_controller(&self) -> bool {
        self.run.controller == ctrl_rt::ControllerKind::External
    }

    /// Defaults for `run` in `mode`, writing into `out_dir`, children from this executable.
    pub fn new(run: RunSettings, mode: RunMode, out_dir: PathBuf) -> Self {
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
            sets: Vec::new(),
            plant_overrides: NodeOverrides::default(),
            ctrl_overrides: CtrlOverrides::default(),
            can: None,
            run_timeout: None,
            controller_death_grace: match mode {
                RunMode::LockStep => Duration::from_secs(2),
                RunMode::RealTime => Duration::from_millis(300),
            },
        }
    }
}

/// The bus of a run over CAN (`--can <iface>`).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct CanSettings {
    /// The interface (`vcan0`, `can0`).
    pub interface: String,
    /// The user's `can` configuration file (`--can-config`).
    pub config: Option<PathBuf>,
}

/// What a launch produced.
#[derive(Debug)]
pub struct LaunchOutcome {
    /// The merged report (same shape as the in-process one, plus the process sections).
    pub report: Report,
    /// The plant child.
    pub plant: ChildExit,
    /// The controller child (`None` when the controller was an outside one).
    pub ctrl: Option<ChildExit>,
    /// Ctrl-C (or SIGTERM) stopped the run.
    pub interrupted: bool,
    /// The run timeout stopped the run.
    pub timed_out: bool,
    /// How the run ended, as the launcher's exit code ([`exit_code`]).
    pub exit: ExitCode,
    /// Paths of the files written.
    pub files: Vec<PathBuf>,
}

impl LaunchOutcome {
    /// The plant's own report (`None` when the plant died before writing it).
    pub fn plant_report(&self) -> Option<&PlantReport> {
        self.sections().and_then(|p| p.plant_process.as_ref())
    }

    /// The two-process sections of the report.
    pub fn sections(&self) -> Option<&ProcessSections> {
        self.report.processes.as_ref()
    }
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
    /// No controller attached within the plant's start-up timeout: nothing ran.
    #[error("{0}")]
    NoController(String),
    /// A child's configuration document is invalid (checked before anything is spawned);
    /// the error names the document (`ctrl-rt: os.fifo_priority: ...`).
    #[error(transparent)]
    Config(#[from] DocumentError),
    /// A child's other arguments are invalid (checked before anything is spawned).
    #[error("{role}: {message}")]
    ChildConfig {
        /// `plant-rt` or `ctrl-rt`.
        role: &'static str,
        /// The child's own error message.
        message: String,
    },
}

impl LaunchError {
    /// The launcher's exit code for this error.
    pub fn exit_code(&self) -> ExitCode {
        match self {
            LaunchError::Run(_) | LaunchError::Config(_) | LaunchError::ChildConfig { .. } => {
                ExitCode::Config
            }
            LaunchError::Io { .. } | LaunchError::ChildReport(_) => ExitCode::Error,
            LaunchError::NoController(_) => ExitCode::NoController,
        }
    }
}

fn io(what: impl Into<String>) -> impl FnOnce(std::io::Error) -> LaunchError {
    let what = what.into();
    move |source| LaunchError::Io { what, source }
}

/// A checked launch, ready to spawn: its run specification written, its bus checked.
struct Prepared {
    files: OutputFiles,
    spec: RunSpec,
    args: Vec<OsString>,
    run_prefix: String,
    bus_load: Option<can_bridge::busload::BusLoad>,
}

/// Everything that can be refused before a child is spawned: the settings, the children's
/// own arguments and documents, the bus.
fn prepare(settings: &LaunchSettings) -> Result<Prepared, LaunchError> {
    settings.run.validate()?;
    let run_prefix = settings
        .run_prefix
        .clone()
        .unwrap_or_else(ipc_types::unique_run_prefix);
    let files = OutputFiles::new(&settings.out_dir);
    fs::create_dir_all(files.dir()).map_err(io(format!("creating {}", files.dir().display())))?;
    // Stale outputs of an earlier run in the same folder must not be mistaken for this one.
    for f in OutputFiles::PER_RUN {
        let _ = fs::remove_file(files.path(f));
    }
    let spec_path = files.path(OutputFiles::RUN_SPEC);
    let spec = RunSpec::new(settings, &run_prefix)?;
    spec.write(&spec_path)?;
    let args = child_args(&spec_path);
    check_child_args(&args, !settings.serves_outside_controller())?;
    let bus_load = spec.can.as_ref().map(check_bus).transpose()?;
    Ok(Prepared {
        files,
        spec,
        args,
        run_prefix,
        bus_load,
    })
}

/// The running children: the bridges (runs over a bus), the controller (none when the
/// controller is an outside one: a served plant) and the plant.
struct Running {
    bridges: Vec<Watched>,
    ctrl: Option<Watched>,
    plant: Watched,
}

impl Running {
    /// Spawns the bridges first (they serve the services the controller and the plant
    /// attach to), then the controller, then the plant; on a failure the ones started are
    /// killed. A served plant (an outside controller) gets no controller and, over a bus,
    /// no TCU gateway: the outside TCU speaks the bus itself.
    fn spawn(settings: &LaunchSettings, p: &Prepared) -> Result<Self, LaunchError> {
        let mut bridges: Vec<Watched> = Vec::new();
        let start = |role| Watched::spawn(&settings.programs, &p.files, role, &p.args);
        let kill_all = |started: &mut Vec<Watched>| started.iter_mut().for_each(Watched::kill_now);
        let served = settings.serves_outside_controller();
        if p.spec.can.is_some() {
            let roles: &[&'static str] = if served {
                &[ECU_CHILD_ARG]
            } else {
                &[ECU_CHILD_ARG, GATEWAY_CHILD_ARG]
            };
            for &role in roles {
                match start(role) {
                    Ok(child) => bridges.push(child),
                    Err(e) => {
                        kill_all(&mut bridges);
                        return Err(e);
                    }
                }
            }
        }
        let mut ctrl = match (!served).then(|| start(CTRL_CHILD_ARG)).transpose() {
            Ok(child) => child,
            Err(e) => {
                kill_all(&mut bridges);
                return Err(e);
            }
        };
        let plant = match start(PLANT_CHILD_ARG) {
            Ok(child) => child,
            Err(e) => {
                ctrl.iter_mut().for_each(Watched::kill_now);
                kill_all(&mut bridges);
                return Err(e);
            }
        };
        Ok(Self {
            bridges,
            ctrl,
            plant,
        })
    }

    /// What the supervisor sees now (reaps the children that ended).
    fn look(&mut self, stop_all: bool) -> Result<Seen, LaunchError> {
        let mut bridges_done = true;
        for b in &mut self.bridges {
            bridges_done &= b.poll()?;
        }
        let plant_done = self.plant.poll()?;
        // An outside controller is not ours to watch: the plant's end is the run's.
        let (ctrl_done, ctrl_succeeded) = match &mut self.ctrl {
            Some(ctrl) => (ctrl.poll()?, ctrl.succeeded()),
            None => (plant_done, true),
        };
        Ok(Seen {
            plant_done,
            ctrl_done,
            ctrl_succeeded,
            bridges_done,
            bridge_failed: self.bridges.iter().any(Watched::failed),
            stop_all,
        })
    }

    fn stop(&mut self, stops: Stops) {
        if stops.plant {
            self.plant.stop();
        }
        if stops.ctrl {
            self.ctrl.iter_mut().for_each(Watched::stop);
        }
        if stops.bridges {
            self.bridges.iter_mut().for_each(Watched::stop);
        }
    }
}

/// How the supervision ended.
struct Supervised {
    interrupted: bool,
    timed_out: bool,
}

/// Watches the children until every one has ended, applying the end-of-run rules; Ctrl-C
/// (`shutdown`) and the run timeout stop them all.
fn supervise(
    settings: &LaunchSettings,
    running: &mut Running,
    shutdown: &ShutdownFlag,
    started: Instant,
) -> Result<Supervised, LaunchError> {
    let mut rules = EndGame::new(settings.controller_death_grace);
    let mut end = Supervised {
        interrupted: false,
        timed_out: false,
    };
    loop {
        end.interrupted |= shutdown.is_raised();
        end.timed_out |= settings.run_timeout.is_some_and(|t| started.elapsed() > t);
        let seen = running.look(end.interrupted || end.timed_out)?;
        if EndGame::all_done(&seen) {
            return Ok(end);
        }
        running.stop(rules.decide(&seen, Instant::now()));
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// Starts both processes, waits, and merges their outputs into one report.
///
/// Every argument is checked with the children's own validators first, so a bad value is
/// refused before anything starts. `shutdown` is polled while waiting (raise it from a SIGINT
/// handler: Ctrl-C stops both children cleanly and the partial report is still written). The
/// report is written from what is known even when the plant died: its trajectory up to the
/// death (streamed to disk during the run), the controller's report, and `children`.
pub fn launch(
    settings: &LaunchSettings,
    shutdown: &ShutdownFlag,
) -> Result<LaunchOutcome, LaunchError> {
    let prepared = prepare(settings)?;
    let started = Instant::now();
    let mut running = Running::spawn(settings, &prepared)?;
    let supervised = supervise(settings, &mut running, shutdown, started)?;
    let (plant, ctrl) = (
        running.plant.exit(),
        running.ctrl.as_ref().map(Watched::exit),
    );
    let bridges: Vec<ChildExit> = running.bridges.iter().map(Watched::exit).collect();
    let files = &prepared.files;
    let outputs = ChildOutputs::read(files)?;
    merge::check_plant_ran(files, &outputs, &plant)?;
    let mut report = merge::trajectory_report(settings, files, &outputs)?;
    let exit = exit_code(&RunEnd {
        interrupted: supervised.interrupted,
        timed_out: supervised.timed_out,
        plant: &plant,
        ctrl: ctrl.as_ref(),
        bridges: &bridges,
        scenario_ok: report_scenario_ok(&report, &settings.run.scenario),
    });
    let can = prepared
        .spec
        .can
        .as_ref()
        .map(|c| can_section(c, files, prepared.bus_load.as_ref(), bridges));
    let children = ChildrenSection {
        run_prefix: prepared.run_prefix.clone(),
        plant: plant.clone(),
        ctrl: ctrl.clone(),
        interrupted: supervised.interrupted,
        timed_out: supervised.timed_out,
        wall_time_s: started.elapsed().as_secs_f64(),
        plant_report_missing: false,
    };
    report.processes = Some(merge::process_sections(outputs, children, exit, can));
    Ok(LaunchOutcome {
        report,
        plant,
        ctrl,
        interrupted: supervised.interrupted,
        timed_out: supervised.timed_out,
        exit,
        files: written_files(files, settings.serves_outside_controller()),
    })
}

/// The files a launch leaves: the trajectory, the children's reports and logs, the `.hlog`s
/// (a served plant: no controller's).
fn written_files(files: &OutputFiles, served: bool) -> Vec<PathBuf> {
    let mut written = vec![
        files.path(OutputFiles::TRAJECTORY),
        files.path(OutputFiles::PLANT_REPORT),
        files.log(PLANT_CHILD_ARG),
    ];
    if !served {
        written.push(files.path(OutputFiles::CTRL_REPORT));
        written.push(files.log(CTRL_CHILD_ARG));
    }
    if let Ok(entries) = fs::read_dir(files.dir()) {
        let mut hlogs: Vec<PathBuf> = entries
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|x| x == "hlog"))
            .collect();
        hlogs.sort();
        written.extend(hlogs);
    }
    written
}

/// The `can` section: the bridges' reports as they wrote them, the legs and the load.
fn can_section(
    can: &CanSpec,
    files: &OutputFiles,
    bus_load: Option<&can_bridge::busload::BusLoad>,
    bridges: Vec<ChildExit>,
) -> CanSection {
    // A bridge that died wrote no report (or half of one): its section is null.
    fn read<T: serde::de::DeserializeOwned>(files: &OutputFiles, name: &str) -> Option<T> {
        merge::read_child_report(&files.path(name)).ok().flatten()
    }
    CanSection {
        interface: can.interface.clone(),
        bus_load: bus_load.cloned(),
        ecu: read(files, OutputFiles::ECU_REPORT),
        gateway: read(files, OutputFiles::GATEWAY_REPORT),
        legs: can_bridge::node::legs::join_files(files.dir()),
        bridges,
    }
}

/// Checks a run's bus before anything starts: its configuration, the load with worst-case
/// stuffing (refused above 100 %) and that the interface exists and speaks CAN FD.
fn check_bus(can: &CanSpec) -> Result<can_bridge::busload::BusLoad, LaunchError> {
    let to_err = |e: can_bridge::node::cli::CliError| match e {
        can_bridge::node::cli::CliError::Config(e) => LaunchError::Config(e),
        e => LaunchError::ChildConfig {
            role: "can-bridge",
            message: e.to_string(),
        },
    };
    let (_, load) = can_bridge::node::cli::check_spec(can).map_err(to_err)?;
    can_bridge::transport::SocketCanTransport::open(&can.interface)
        .map_err(|e| to_err(e.into()))?;
    Ok(load)
}

/// Whether the scenario succeeded: the forced shift completed (a `shift-1-2` in which no
/// shift started, as an outside controller may leave it, did not), or (schedule) no shift
/// was aborted.
pub fn report_scenario_ok(report: &Report, scenario: &crate::Scenario) -> bool {
    match &report.shift {
        Some(shift) => shift.completed,
        None => !scenario.requires_shift() && report.shifts.aborted == 0,
    }
}
