//! The `amt-hil` command line: parse, load the configuration documents, run the scenario
//! in-process or as two processes, write `report.json`, print the summary, and return the
//! exit code ([`hil_rt::process::ExitCode`], the README's table). `src/main.rs` is a thin
//! wrapper around [`main_with_args`]; keeping the command line in the library makes it
//! testable without a process.

use std::ffi::OsString;
use std::fs::{self, File};
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::time::Duration;

use amt_core::config::{
    ConfigError, Document, DocumentError, SetError, SetOverride, check_documents, documents,
};
use amt_mpc::MpcConfig;
use clap::Parser;
use ctrl_rt::node::{CtrlOverrides, DelaySpec};
use ctrl_rt::{ControllerKind, CtrlConfig};
use hil_rt::process::ExitCode;
use hil_rt::rt::RtFlags;
use hil_rt::safety::OverrunPolicy;
use hil_rt::{OutputFiles, RunMode, ShutdownFlag, WaitStrategy};
use plant_rt::PlantParams;
use plant_rt::node::config::SafetySection;
use plant_rt::node::{NodeConfig, NodeOverrides};
use plant_rt::timeline::event_parameters;

use crate::launch::{CanSettings, LaunchError, LaunchSettings};
use crate::report::{MpcSection, VerdictSection, deadline_table};
use crate::runner::RunError;
use crate::{Execution, Report, ReportSettings, RunSettings, Scenario, run_in_process};

/// Closed-loop gear-shift rehearsal of an AMT: plant + transmission controller.
#[derive(Debug, Parser)]
#[command(
    name = "amt-hil",
    version,
    about,
    after_help = "Serve the plant to a controller of your own: `amt-hil serve SCENARIO [FLAGS]` \
                  is `amt-hil SCENARIO --controller external [FLAGS]` (docs/interface.md).\n\
                  Run many scenarios and judge them: `amt-hil campaign [PATHS] [FLAGS]` \
                  (`amt-hil campaign --help`, docs/scenarios.md)."
)]
pub struct Cli {
    /// Scenario: `shift-1-2` (single upshift at t = 0), `ftp75` (whole drive cycle) or the
    /// path of a scenario file (`scenarios/*.toml`, docs/scenarios.md).
    #[arg(default_value = "shift-1-2")]
    scenario: Scenario,
    /// Actuator controller; `external` serves the plant (and with --can the actuator ECU)
    /// to a controller of your own and waits for it (`amt-hil serve`) [default: the
    /// scenario's `run.controller`, else pid].
    #[arg(long, value_enum)]
    controller: Option<ControllerKind>,
    /// Two-process modes: the iceoryx2 run prefix of the run's services [default: unique
    /// per run]; an outside controller attaches under it.
    #[arg(long, value_name = "PREFIX")]
    run_prefix: Option<String>,
    /// With `--controller external`: how long the plant waits for the outside controller's
    /// first heartbeat before it gives up (exit code 11), s.
    #[arg(long, default_value_t = DEFAULT_ATTACH_TIMEOUT_S, value_parser = parse_run_timeout)]
    attach_timeout_s: f64,
    /// How plant and controller run [default: the scenario's `run.mode`, else lock-step].
    #[arg(long, value_enum)]
    mode: Option<Execution>,
    /// Output folder for report.json and trajectory.csv [default: `out/<scenario>-<controller>`].
    #[arg(long)]
    out: Option<PathBuf>,
    /// Plant parameter file (TOML) [default: the embedded plant-rt/config/plant.toml].
    #[arg(long)]
    plant_config: Option<PathBuf>,
    /// Controller configuration file (TOML) [default: the embedded ctrl-rt/config/ctrl.toml].
    #[arg(long)]
    ctrl_config: Option<PathBuf>,
    /// Plant tick rate, Hz [default: the scenario's `run.plant_rate_hz`, else 1000].
    #[arg(long)]
    rate_hz: Option<f64>,
    /// Controller rate = plant rate / this [default: the scenario's, else 1].
    #[arg(long)]
    controller_divisor: Option<u32>,
    /// Simulated duration, s [default: the scenario's: 4 s for shift-1-2, the whole cycle
    /// for ftp75].
    #[arg(long)]
    duration_s: Option<f64>,
    /// Log a trajectory row every N plant ticks [default: the scenario's: 1 for shift-1-2,
    /// 10 for ftp75].
    #[arg(long)]
    log_every: Option<u32>,
    /// Time a reference must be constant before its error counts as steady state, s.
    #[arg(long, default_value_t = ReportSettings::default().settle_s)]
    settle_s: f64,
    /// Do not write trajectory.csv (the hash is still computed; in-process mode only).
    #[arg(long)]
    no_csv: bool,
    /// MPC settings file (TOML) [default: the embedded amt-mpc/config/mpc.toml].
    #[arg(long)]
    mpc_config: Option<PathBuf>,
    /// Override one configuration key: `<doc>.<key>=<value>` with doc `plant` (plant
    /// parameters), `ctrl` (TCU calibration), `mpc` (MPC settings), or, in the two-process
    /// modes, `plant-rt` / `ctrl-rt` (the processes' node configurations). Repeatable;
    /// applied after the files, which hold only what they change.
    #[arg(long = "set", value_name = "DOC.KEY=VALUE")]
    sets: Vec<SetOverride>,
    /// Two-process modes: SCHED_FIFO priority for the plant (0 = off; needs root).
    #[arg(long)]
    fifo_priority: Option<i32>,
    /// Two-process modes: SCHED_FIFO priority for the controller (0 = off; needs root).
    #[arg(long)]
    ctrl_fifo_priority: Option<i32>,
    /// Two-process modes: pin the plant to this CPU.
    #[arg(long)]
    cpu: Option<i64>,
    /// Two-process modes: pin the controller to this CPU.
    #[arg(long)]
    ctrl_cpu: Option<i64>,
    /// Two-process modes: mlockall in both processes.
    #[arg(long)]
    mlockall: bool,
    /// Two-process modes: hold /dev/cpu_dma_latency at 0 in both processes.
    #[arg(long)]
    cpu_dma_latency_zero: bool,
    /// Real-time mode: the plant spins this long before each tick deadline, us.
    #[arg(long)]
    busy_wait_us: Option<f64>,
    /// Two-process modes: how the plant waits for each answer [default: busy-poll in
    /// lock-step, event in real-time].
    #[arg(long, value_enum)]
    command_wait: Option<WaitStrategy>,
    /// Two-process modes: how the controller waits for states [default: busy-poll in
    /// lock-step, event in real-time].
    #[arg(long, value_enum)]
    ctrl_wait: Option<WaitStrategy>,
    /// Real-time mode: what a deadline miss does: `hold`, `safe-state` (after the plant's
    /// safety.max_consecutive_misses) or `stop` (end the run, report written).
    #[arg(long, value_enum)]
    overrun_policy: Option<OverrunPolicy>,
    /// Rehearse a slow controller: delay its answers, `fixed:<us>`,
    /// `uniform:<min_us>..<max_us>@<seed>` or `every:<k>:<us>` (counts as compute time).
    #[arg(long, value_name = "SPEC", value_parser = DelaySpec::parse)]
    ctrl_delay: Option<DelaySpec>,
    /// Two-process modes: run the loop over this CAN interface (`vcan0`, `can0`): the
    /// actuator-ECU emulator and the TCU gateway go between plant and controller (CAN FD,
    /// frames from can-bridge/dbc/amt_actuators.dbc). The interface must exist.
    #[arg(long, value_name = "IFACE")]
    can: Option<String>,
    /// With --can: the bridge's configuration file (`can.toml`, only what it changes).
    #[arg(long, requires = "can")]
    can_config: Option<PathBuf>,
    /// Two-process modes: stop both processes if the run takes longer than this, s.
    #[arg(long, value_parser = parse_run_timeout, allow_hyphen_values = true)]
    run_timeout_s: Option<f64>,
}

/// How long a served plant waits for its outside controller by default, s.
pub const DEFAULT_ATTACH_TIMEOUT_S: f64 = 60.0;

/// The first argument that serves the plant to an outside controller: `amt-hil serve ARGS`
/// is `amt-hil ARGS --controller external`.
pub const SERVE_COMMAND: &str = "serve";

/// `amt-hil serve ARGS...` as `amt-hil ARGS... --controller external`; other argument
/// lists unchanged. A `--controller` among the served arguments is refused by clap as a
/// repeated flag.
fn expand_serve(args: Vec<OsString>) -> Vec<OsString> {
    if args.get(1).is_none_or(|a| a != SERVE_COMMAND) {
        return args;
    }
    let mut expanded: Vec<OsString> = args
        .into_iter()
        .enumerate()
        .filter(|(i, _)| *i != 1)
        .map(|(_, a)| a)
        .collect();
    expanded.push("--controller".into());
    expanded.push(ControllerKind::External.name().into());
    expanded
}

/// Longest run timeout accepted, s (a week).
const MAX_RUN_TIMEOUT_S: f64 = 7.0 * 24.0 * 3600.0;

fn parse_run_timeout(text: &str) -> Result<f64, String> {
    let v: f64 = text.parse().map_err(|_| format!("not a number: {text}"))?;
    if v.is_finite() && v > 0.0 && v <= MAX_RUN_TIMEOUT_S {
        Ok(v)
    } else {
        Err(format!(
            "must be a number of seconds in (0, {MAX_RUN_TIMEOUT_S}], got {text}"
        ))
    }
}

/// Why the command could not be carried out (its [`CliError::exit_code`] is the process's).
#[derive(Debug, thiserror::Error)]
pub enum CliError {
    /// A flag combination that cannot run.
    #[error("{0}")]
    Usage(String),
    /// A `--set` names a document this run does not read, or is malformed.
    #[error(transparent)]
    Set(#[from] SetError),
    /// A configuration file cannot be read.
    #[error("reading {path}: {source}")]
    ReadConfig {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// A configuration document is invalid; `file` names the user's file it came from
    /// (`--plant-config path`), if any.
    #[error("{}{source}", file.as_ref().map(|f| format!("{f}: ")).unwrap_or_default())]
    Document {
        /// `<flag> <path>` of the user's file.
        file: Option<String>,
        /// The error, naming the document and key.
        source: DocumentError,
    },
    /// A run setting is invalid, or the in-process run failed.
    #[error(transparent)]
    Run(#[from] RunError),
    /// The two-process launch failed.
    #[error(transparent)]
    Launch(#[from] LaunchError),
    /// A file or folder of the output could not be written.
    #[error("{what}: {source}")]
    Write {
        /// What was being written.
        what: String,
        /// The OS error.
        source: std::io::Error,
    },
    /// The report could not be serialized.
    #[error("serializing the report: {0}")]
    Json(#[from] serde_json::Error),
    /// The signal handlers could not be installed.
    #[error("installing signal handlers: {0}")]
    Signal(#[from] hil_rt::shutdown::SignalError),
}

impl From<DocumentError> for CliError {
    /// A document error that no user's file is behind (e.g. a timeline event's keys).
    fn from(source: DocumentError) -> Self {
        CliError::Document { file: None, source }
    }
}

impl CliError {
    /// Configuration errors (a bad file, a bad value, a bad flag) are [`ExitCode::Config`]:
    /// nothing ran; the rest [`ExitCode::Error`].
    pub fn exit_code(&self) -> ExitCode {
        match self {
            CliError::Launch(e) => e.exit_code(),
            CliError::Run(RunError::Setting(_) | RunError::Config(_))
            | CliError::Usage(_)
            | CliError::Set(_)
            | CliError::ReadConfig { .. }
            | CliError::Document { .. } => ExitCode::Config,
            CliError::Run(_) | CliError::Write { .. } | CliError::Json(_) | CliError::Signal(_) => {
                ExitCode::Error
            }
        }
    }
}

fn write_err(what: String) -> impl FnOnce(std::io::Error) -> CliError {
    move |source| CliError::Write { what, source }
}

/// Parses `args` (program name first), runs and returns the exit code; errors are printed
/// to stderr. `--help` and `--version` give 0, a flag clap rejects 2.
pub fn main_with_args<I, T>(args: I) -> ExitCode
where
    I: IntoIterator<Item = T>,
    T: Into<OsString> + Clone,
{
    let args: Vec<OsString> = args.into_iter().map(Into::into).collect();
    if args
        .get(1)
        .is_some_and(|a| a == crate::campaign::CAMPAIGN_COMMAND)
    {
        let rest = std::iter::once(OsString::from("amt-hil campaign"))
            .chain(args.into_iter().skip(2))
            .collect();
        return crate::campaign::main_with_args(rest);
    }
    let args = expand_serve(args);
    let cli = match Cli::try_parse_from(args) {
        Ok(cli) => cli,
        Err(e) => return clap_exit(&e),
    };
    match run(&cli) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e}");
            e.exit_code()
        }
    }
}

/// Prints what clap refused (or the help / version it was asked for) and returns the exit
/// code: a refused argument is [`ExitCode::Config`], `--help` and `--version` success.
pub fn clap_exit(e: &clap::Error) -> ExitCode {
    let _ = e.print();
    if e.use_stderr() {
        ExitCode::Config
    } else {
        ExitCode::Success
    }
}

/// The three configuration documents a run reads, loaded and checked.
pub struct Configs {
    /// The plant parameters.
    pub plant: PlantParams,
    /// The TCU calibration.
    pub ctrl: CtrlConfig,
    /// The MPC settings.
    pub mpc: MpcConfig,
    /// The plant process's safety settings (`plant-rt.safety.*`), which an in-process run
    /// applies too.
    pub safety: SafetySection,
    /// The parameters of each timeline event that changes them (`None` for the others).
    pub event_parameters: Vec<Option<PlantParams>>,
}

impl Configs {
    /// Refuses an MPC whose model assumes another clutch concept than the plant's: its
    /// holding voltage would push the wrong way (a normally-open model holds 4 kN against
    /// a clutch that needs 60 N the other way). The error names the MPC's key. (The PID
    /// and the sequencer need no concept: the clutch's travel counts towards engagement
    /// for both, so their references are the same.)
    fn check_clutch_concept(&self, mpc_file: Option<&PathBuf>) -> Result<(), CliError> {
        let plant = self.plant.clutch.concept;
        let mpc = self.mpc.model.clutch.concept;
        if plant == mpc {
            return Ok(());
        }
        Err(CliError::Document {
            file: mpc_file.map(|p| format!("--mpc-config {}", p.display())),
            source: ConfigError::invalid(
                "model.clutch.concept",
                format!("must be the plant's clutch.concept ({plant}), got {mpc}"),
            )
            .in_document(documents::MPC),
        })
    }
}

/// Loads document `T` from its embedded default, the user's file (`flag path`) and the
/// `--set`s; an error names the file, the document and the key.
fn load<T: Document>(
    (flag, path): (&str, &Option<PathBuf>),
    sets: &[SetOverride],
) -> Result<T, CliError> {
    let user = path
        .as_deref()
        .map(|p| {
            fs::read_to_string(p).map_err(|source| CliError::ReadConfig {
                path: p.to_path_buf(),
                source,
            })
        })
        .transpose()?;
    T::load(user.as_deref(), sets).map_err(|source| CliError::Document {
        file: path.as_ref().map(|p| format!("{flag} {}", p.display())),
        source,
    })
}

impl Cli {
    /// The scenario this command line runs.
    pub fn scenario(&self) -> &Scenario {
        &self.scenario
    }

    /// The actuator controller: the flag, else the scenario's, else PID.
    pub fn controller(&self) -> ControllerKind {
        self.controller
            .or(self.scenario.defaults.controller)
            .unwrap_or(ControllerKind::Pid)
    }

    /// How plant and controller run: the flag, else the scenario's, else lock-step.
    pub fn mode(&self) -> Execution {
        self.mode
            .or(self.scenario.defaults.mode)
            .unwrap_or(Execution::Processes(RunMode::LockStep))
    }

    /// The configuration overrides: the scenario's first, so the command line's win.
    fn sets(&self) -> Vec<SetOverride> {
        self.scenario
            .sets
            .iter()
            .chain(&self.sets)
            .cloned()
            .collect()
    }

    /// Refuses what cannot run in this mode, and `--set`s of documents the run does not
    /// read.
    fn check_mode(&self) -> Result<(), CliError> {
        let in_process = self.mode() == Execution::InProcess;
        if self.controller() == ControllerKind::External {
            self.check_served()?;
        }
        if in_process && self.can.is_some() {
            return Err(CliError::Usage(
                "--can runs the loop over a bus between two processes: use --mode lock-step \
                 or real-time"
                    .to_owned(),
            ));
        }
        let node_docs = [documents::PLANT_NODE, documents::CTRL_NODE];
        if in_process
            && let Some(set) = self
                .sets
                .iter()
                .find(|s| node_docs.contains(&s.document.as_str()))
        {
            return Err(CliError::Set(SetError {
                arg: set.arg.clone(),
                reason: "the processes' node configurations apply to the two-process modes \
                         (--mode lock-step or real-time)"
                    .to_owned(),
            }));
        }
        let ours = [documents::CTRL, documents::CTRL_NODE, documents::MPC];
        let read: Vec<&str> = if in_process {
            vec![documents::PLANT, documents::CTRL, documents::MPC]
        } else if self.controller() == ControllerKind::External {
            documents::ALL
                .into_iter()
                .filter(|d| !ours.contains(d) && (*d != documents::CAN || self.can.is_some()))
                .collect()
        } else {
            // The bridge's document only with a bus.
            documents::ALL
                .into_iter()
                .filter(|d| *d != documents::CAN || self.can.is_some())
                .collect()
        };
        Ok(check_documents(&self.sets(), &read)?)
    }

    /// Refuses what a served plant cannot do: run in-process, or take settings of the
    /// project's own controller (which does not run).
    fn check_served(&self) -> Result<(), CliError> {
        if self.mode() == Execution::InProcess {
            return Err(CliError::Usage(
                "an outside controller attaches to the plant process: serve it with --mode \
                 lock-step or real-time"
                    .to_owned(),
            ));
        }
        let ours = [
            ("--ctrl-config", self.ctrl_config.is_some()),
            ("--mpc-config", self.mpc_config.is_some()),
            ("--ctrl-fifo-priority", self.ctrl_fifo_priority.is_some()),
            ("--ctrl-cpu", self.ctrl_cpu.is_some()),
            ("--ctrl-wait", self.ctrl_wait.is_some()),
            ("--ctrl-delay", self.ctrl_delay.is_some()),
        ];
        match ours.iter().find(|(_, given)| *given) {
            Some((flag, _)) => Err(CliError::Usage(format!(
                "{flag} configures the project's own controller, which a served plant does not \
                 start (--controller external)"
            ))),
            None => Ok(()),
        }
    }

    /// The plant parameters, calibration and MPC settings with the user's files and sets,
    /// and the one fact they must agree on: the clutch concept.
    pub fn configs(&self) -> Result<Configs, CliError> {
        let sets = self.sets();
        let plant_file = ("--plant-config", &self.plant_config);
        let configs = Configs {
            plant: load(plant_file, &sets)?,
            ctrl: load(("--ctrl-config", &self.ctrl_config), &sets)?,
            mpc: load(("--mpc-config", &self.mpc_config), &sets)?,
            safety: load::<NodeConfig>(("", &None), &sets)?.safety,
            // Each change on top of everything the run's parameters were loaded from.
            event_parameters: event_parameters(&self.scenario.timeline, |event_sets| {
                load(plant_file, &[&sets[..], event_sets].concat())
            })?,
        };
        if self.controller() == ControllerKind::Mpc {
            configs.check_clutch_concept(self.mpc_config.as_ref())?;
        }
        Ok(configs)
    }

    /// What to run.
    pub fn run_settings(&self) -> RunSettings {
        let defaults = RunSettings::new(self.scenario.clone(), self.controller());
        RunSettings {
            plant_rate_hz: self.rate_hz.unwrap_or(defaults.plant_rate_hz),
            controller_divisor: self
                .controller_divisor
                .unwrap_or(defaults.controller_divisor),
            duration_s: self.duration_s,
            log_every_ticks: self.log_every,
            report: ReportSettings {
                settle_s: self.settle_s,
                ..ReportSettings::default()
            },
            ..defaults
        }
    }

    /// The output folder.
    pub fn out_dir(&self) -> PathBuf {
        self.out.clone().unwrap_or_else(|| {
            PathBuf::from("out").join(format!(
                "{}-{}",
                self.scenario.name,
                self.controller().name()
            ))
        })
    }

    /// The launch of the two processes in `mode`.
    fn launch_settings(
        &self,
        settings: RunSettings,
        mode: RunMode,
        out: PathBuf,
    ) -> LaunchSettings {
        let mut launch = LaunchSettings::new(settings, mode, out);
        launch.plant_config = self.plant_config.clone();
        launch.ctrl_config = self.ctrl_config.clone();
        launch.mpc_config = self.mpc_config.clone();
        (launch.plant_overrides, launch.ctrl_overrides) = self.child_overrides();
        // Each child layers its own documents; the launcher checked them above.
        launch.sets = self.sets();
        launch.run_timeout = self.run_timeout_s.map(Duration::from_secs_f64);
        launch.run_prefix = self.run_prefix.clone();
        if self.controller() == ControllerKind::External {
            launch.plant_overrides.startup_timeout_ms = Some(self.attach_timeout_s * 1e3);
        }
        launch.can = self.can.clone().map(|interface| CanSettings {
            interface,
            config: self.can_config.clone(),
        });
        launch
    }

    /// The children's key overrides from this command line's flags (each child's own
    /// flags, typed).
    fn child_overrides(&self) -> (NodeOverrides, CtrlOverrides) {
        let rt = |fifo_priority, cpu| RtFlags {
            fifo_priority,
            cpu,
            mlockall: self.mlockall,
            cpu_dma_latency_zero: self.cpu_dma_latency_zero,
        };
        let plant = NodeOverrides {
            command_wait: self.command_wait,
            overrun_policy: self.overrun_policy,
            busy_wait_us: self.busy_wait_us,
            rt: rt(self.fifo_priority, self.cpu),
            ..NodeOverrides::default()
        };
        let ctrl = CtrlOverrides {
            wait: self.ctrl_wait,
            delay_answers: self.ctrl_delay,
            rt: rt(self.ctrl_fifo_priority, self.ctrl_cpu),
            ..CtrlOverrides::default()
        };
        (plant, ctrl)
    }
}

/// What a run produced, before it is written.
struct Outcome {
    report: Report,
    /// The launcher's exit code (two-process runs).
    exit: Option<ExitCode>,
}

/// What one run of a scenario ended with, its report written.
#[derive(Debug)]
pub struct Executed {
    /// The report as written (with its verdicts).
    pub report: Report,
    /// Where it was written.
    pub report_path: PathBuf,
    /// How the run itself ended (before the verdicts: a scenario may expect a failure).
    pub run_exit: ExitCode,
    /// The process's exit code: the run's, or [`ExitCode::VerdictFailed`] when the run
    /// succeeded but a verdict did not hold.
    pub exit: ExitCode,
    /// Whether every verdict held.
    pub verdicts_passed: bool,
}

/// Runs the parsed command line: the report is written and the summary printed even when
/// the run failed half-way (a child died, Ctrl-C).
pub fn run(cli: &Cli) -> Result<ExitCode, CliError> {
    let shutdown = ShutdownFlag::from_signals()?;
    let done = execute(cli, &shutdown, true)?;
    print!("{}", done.report.summary_table());
    if done.report.processes.is_some() {
        print!("\n{}", deadline_table(&done.report));
    }
    if let Some(section) = &done.report.verdicts {
        print!(
            "{}",
            crate::report::verdict_lines(&done.report.scenario, section)
        );
    }
    println!("report: {}", done.report_path.display());
    if done.exit != ExitCode::Success {
        eprintln!(
            "amt-hil: exit code {} ({})",
            done.exit.code(),
            done.exit.name()
        );
    }
    Ok(done.exit)
}

/// Runs the command line's scenario, judges it by its verdicts and writes `report.json`;
/// `speak` prints what a person at the terminal needs during the run (the serve banner, a
/// child that died), a campaign's workers pass `false`. `shutdown` stops a two-process run.
pub fn execute(cli: &Cli, shutdown: &ShutdownFlag, speak: bool) -> Result<Executed, CliError> {
    cli.check_mode()?;
    let configs = cli.configs()?;
    let settings = RunSettings {
        safety: Some(configs.safety.clone()),
        event_parameters: configs.event_parameters.clone(),
        ..cli.run_settings()
    };
    settings.validate()?;
    let out = cli.out_dir();
    fs::create_dir_all(&out).map_err(write_err(format!("creating {}", out.display())))?;
    let mut outcome = match cli.mode() {
        Execution::InProcess => Outcome {
            report: in_process(cli, &configs, &settings, &out)?,
            exit: None,
        },
        Execution::Processes(mode) => {
            launched(cli, &configs, settings.clone(), mode, &out, shutdown, speak)?
        }
    };
    // The bounds are those of this project's TCU: an outside controller's are its own.
    if settings.scenario.time_optimal_bound && settings.controller != ControllerKind::External {
        add_time_optimal(&mut outcome.report, &configs, &settings);
    }
    let run_exit = outcome.exit.unwrap_or_else(|| {
        if crate::launch::report_scenario_ok(&outcome.report, &settings.scenario) {
            ExitCode::Success
        } else {
            ExitCode::ShiftNotCompleted
        }
    });
    let judged = serde_json::to_value(&outcome.report)?;
    let section = VerdictSection::of(settings.scenario.verdicts.judge(&judged, run_exit));
    let verdicts_passed = section.passed;
    let exit = match run_exit {
        ExitCode::Success if !verdicts_passed => ExitCode::VerdictFailed,
        code => code,
    };
    outcome.report.verdicts = Some(section);
    let report_path = OutputFiles::new(&out).path(OutputFiles::REPORT);
    let json = serde_json::to_string_pretty(&outcome.report)?;
    fs::write(&report_path, json + "\n")
        .map_err(write_err(format!("writing {}", report_path.display())))?;
    Ok(Executed {
        report: outcome.report,
        report_path,
        run_exit,
        exit,
        verdicts_passed,
    })
}

/// The in-process run, its trajectory written unless `--no-csv`.
fn in_process(
    cli: &Cli,
    c: &Configs,
    settings: &RunSettings,
    out: &Path,
) -> Result<Report, CliError> {
    if cli.no_csv {
        return Ok(run_in_process(&c.plant, &c.ctrl, &c.mpc, settings, std::io::sink())?.0);
    }
    let csv_path = OutputFiles::new(out).path(OutputFiles::TRAJECTORY);
    let file =
        File::create(&csv_path).map_err(write_err(format!("creating {}", csv_path.display())))?;
    let (report, mut sink) =
        run_in_process(&c.plant, &c.ctrl, &c.mpc, settings, BufWriter::new(file))?;
    sink.flush()
        .map_err(write_err(format!("writing {}", csv_path.display())))?;
    Ok(report)
}

/// The two-process run; Ctrl-C stops both children and the partial report is kept.
fn launched(
    cli: &Cli,
    c: &Configs,
    settings: RunSettings,
    mode: RunMode,
    out: &Path,
    shutdown: &ShutdownFlag,
    speak: bool,
) -> Result<Outcome, CliError> {
    let mut launch = cli.launch_settings(settings, mode, out.to_path_buf());
    if launch.serves_outside_controller() {
        // The outside controller must know the prefix before the plant starts.
        let prefix = launch
            .run_prefix
            .get_or_insert_with(ipc_types::unique_run_prefix);
        let names = ipc_types::ServiceNames::new(prefix)
            .map_err(|e| CliError::Usage(format!("--run-prefix: {e}")))?;
        print!("{}", serve_banner(cli, mode, prefix, &names, out));
        let _ = std::io::stdout().flush();
    }
    let outcome = crate::launch::launch(&launch, shutdown)?;
    if outcome.interrupted && speak {
        println!("run interrupted: partial report written");
    }
    for child in std::iter::once(&outcome.plant).chain(&outcome.ctrl) {
        if child.died_early && speak {
            println!(
                "{} (pid {}) DIED during the run (code {:?}, signal {:?})",
                child.name, child.pid, child.code, child.signal
            );
        }
    }
    let mut report = outcome.report;
    if cli.controller() == ControllerKind::Mpc {
        report.mpc = Some(MpcSection::of(&c.mpc));
    }
    Ok(Outcome {
        report,
        exit: Some(outcome.exit),
    })
}

/// The time-optimal bounds of `shift-1-2`'s shift beside the controller's phase times.
fn add_time_optimal(report: &mut Report, c: &Configs, settings: &RunSettings) {
    match time_optimal_bounds(report, c, settings) {
        Ok(bounds) => report.time_optimal = Some(bounds),
        Err(e) => println!("time-optimal bound not computed: {e}"),
    }
}

/// The time-optimal bounds of a run's first shift (from the scenario's start to the gear it
/// went for), with the controller's own speed limits, beside its phase times: what
/// `amt-hil` adds to a `shift-1-2` report.
pub fn time_optimal_bounds(
    report: &Report,
    c: &Configs,
    settings: &RunSettings,
) -> Result<crate::bounds::TimeOptimalReport, plant_rt::BoundError> {
    let to_gear = report.shift.as_ref().map_or(2, |s| s.to_gear);
    crate::bounds::time_optimal_report(
        &c.plant,
        &c.ctrl,
        &settings.scenario.initial,
        to_gear,
        report.shift.as_ref(),
        1.0 / settings.plant_rate_hz,
        controller_speed_limits(settings.controller, c),
    )
}

/// The motor speed limits the controller in use works under, rad/s: the MPC's constraint
/// rows (`mpc.toml` limits) or the PID's speed-reference limits (`pid.<act>.max_speed_rad_s`);
/// none known for an outside controller.
pub fn controller_speed_limits(controller: ControllerKind, c: &Configs) -> Option<[f64; 3]> {
    match controller {
        ControllerKind::Mpc => Some(c.mpc.limits.motors().map(|m| m.motor_speed_rad_s)),
        ControllerKind::Pid => Some(c.ctrl.pid.actuators().map(|a| a.max_speed_rad_s)),
        ControllerKind::External => None,
    }
}

/// What a served plant waits for, where, how long, and what it will write: the line an
/// outside integrator reads first.
fn serve_banner(
    cli: &Cli,
    mode: RunMode,
    prefix: &str,
    names: &ipc_types::ServiceNames,
    out: &Path,
) -> String {
    let mode_name = match mode {
        RunMode::LockStep => "lock-step",
        RunMode::RealTime => "real-time",
    };
    let files = OutputFiles::new(out);
    let mut text = format!(
        "serving {} ({mode_name}, plant {} Hz, controller divisor {}): waiting up to {} s for \
         an outside controller\n",
        cli.scenario.name,
        cli.run_settings().plant_rate_hz,
        cli.run_settings().controller_divisor,
        cli.attach_timeout_s
    );
    match &cli.can {
        Some(iface) => text.push_str(&format!(
            "  on CAN {iface}: the actuator ECU answers TCU frames of \
             can-bridge/dbc/amt_actuators.dbc (E2E profile 5, docs/can.md)\n"
        )),
        None => {
            let services = [
                &names.state,
                &names.command,
                &names.control,
                &names.heartbeat,
                &names.state_event,
                &names.command_event,
            ]
            .map(String::as_str)
            .join(", ");
            text.push_str(&format!(
                "  iceoryx2 run prefix {prefix}: services {services} (docs/interface.md)\n"
            ));
        }
    }
    text.push_str(&format!(
        "  writes {} and {} (plant report {})\n",
        files.path(OutputFiles::REPORT).display(),
        files.path(OutputFiles::TRAJECTORY).display(),
        files.path(OutputFiles::PLANT_REPORT).display()
    ));
    text
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(args: &[&str]) -> Cli {
        Cli::try_parse_from(std::iter::once("amt-hil").chain(args.iter().copied())).expect("parses")
    }

    #[test]
    fn the_flags_reach_each_child_typed() {
        let cli = parse(&[
            "--fifo-priority",
            "80",
            "--ctrl-cpu",
            "1",
            "--mlockall",
            "--overrun-policy",
            "stop",
            "--ctrl-wait",
            "event",
            "--ctrl-delay",
            "every:4:300",
        ]);
        let (plant, ctrl) = cli.child_overrides();
        assert_eq!(plant.rt.fifo_priority, Some(80));
        assert_eq!(plant.overrun_policy, Some(OverrunPolicy::Stop));
        assert!(plant.rt.mlockall && ctrl.rt.mlockall);
        assert_eq!((ctrl.rt.cpu, plant.rt.cpu), (Some(1), None));
        assert_eq!(ctrl.wait, Some(WaitStrategy::Event));
        assert_eq!(ctrl.delay_answers, Some(DelaySpec::Every { k: 4, us: 300 }));
    }

    #[test]
    fn what_cannot_run_in_process_is_refused_as_a_configuration_error() {
        for args in [
            &["--mode", "in-process", "--can", "vcan0"][..],
            &[
                "--mode",
                "in-process",
                "--set",
                "ctrl-rt.wait.lock_step=event",
            ][..],
            &["--set", "can.bus.nominal_bit_rate=1"][..],
            &["--set", "plnt.x=1"][..],
        ] {
            let e = parse(args).check_mode().expect_err("refused");
            assert_eq!(e.exit_code(), ExitCode::Config, "{args:?}: {e}");
        }
        assert!(
            parse(&["--can", "vcan0", "--set", "can.x=1"])
                .check_mode()
                .is_ok()
        );
    }

    #[test]
    fn a_bad_file_or_key_names_the_file_document_and_key() {
        let e = parse(&["--plant-config", "/nonexistent/plant.toml"])
            .configs()
            .err()
            .expect("refused");
        assert!(e.to_string().contains("/nonexistent/plant.toml"), "{e}");
        assert_eq!(e.exit_code(), ExitCode::Config);
        let e = parse(&["--set", "plant.clutch.clamp_force_n=-1"])
            .configs()
            .err()
            .expect("refused");
        let text = e.to_string();
        assert!(
            text.contains("plant") && text.contains("clutch.clamp_force_n"),
            "{text}"
        );
        assert_eq!(e.exit_code(), ExitCode::Config);
    }

    #[test]
    fn an_mpc_run_refuses_another_clutch_concept() {
        let open = "plant.clutch.concept=normally_open";
        // The PID needs no concept: its references are the same for both.
        assert!(parse(&["--set", open]).configs().is_ok());
        let e = parse(&["--controller", "mpc", "--set", open])
            .configs()
            .err()
            .expect("refused");
        let text = e.to_string();
        assert!(
            text.contains("mpc") && text.contains("model.clutch.concept"),
            "{text}"
        );
        assert_eq!(e.exit_code(), ExitCode::Config);
        let both = ["--controller", "mpc", "--set", open, "--set"];
        let mut args = both.to_vec();
        args.push("mpc.model.clutch.concept=normally_open");
        assert!(parse(&args).configs().is_ok());
    }

    #[test]
    fn help_and_a_bad_flag_give_their_exit_codes() {
        assert_eq!(main_with_args(["amt-hil", "--version"]), ExitCode::Success);
        assert_eq!(
            main_with_args(["amt-hil", "--no-such-flag"]),
            ExitCode::Config
        );
        assert_eq!(
            main_with_args(["amt-hil", "--mode", "in-process", "--rate-hz", "0"]),
            ExitCode::Config
        );
    }
}
