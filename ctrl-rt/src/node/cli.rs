//! The `ctrl-rt` command line (used by `src/main.rs` and by the `amt-hil` launcher, which
//! can run the controller process from its own executable).
//!
//! Exit codes ([`hil_rt::process::ExitCode`], one table for all executables):
//! - 0 `Success`: the plant ended the run (finished, or aborted it: not the controller's
//!   fault);
//! - 1 `Error`: a runtime error (shared memory, writing the report);
//! - 2 `Config`: a bad flag value, node configuration, calibration or MPC setting; all are
//!   checked before any port is opened, so nothing was run;
//! - 8 `PlantLost`: the plant's process is gone (see [`super::CtrlNode`]'s plant watch);
//! - 9 `AlreadyAttached`: another controller is already attached under the run prefix;
//! - 130 `Interrupted`: SIGINT or SIGTERM.

use std::ffi::OsString;
use std::fs;
use std::path::{Path, PathBuf};

use clap::Parser;
use hil_rt::ShutdownFlag;
use hil_rt::process::ExitCode;
use hil_rt::{OutputFiles, RunMode};

use super::spec::{BudgetClock, CtrlSpec, SpecError};
use super::{CtrlNode, CtrlNodeError, CtrlOverrides, DEFAULT_NODE_TOML, NodeConfig};
use crate::{Controller, ControllerKind, CtrlConfig, Tcu, TcuMode, build_controller};
use amt_core::config::{
    Document, DocumentError, SetOverride, check_documents, documents, overrides_in_order,
};
use amt_mpc::MpcConfig;
use hil_rt::{Clock, ManualClock, MonotonicClock};

/// Errors of the controller command line.
#[derive(Debug, thiserror::Error)]
pub enum CliError {
    /// A configuration file named on the command line could not be read.
    #[error("{path}: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// The output folder or the report could not be written.
    #[error("{path}: {source}")]
    Write {
        /// The file or folder.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// A flag value is wrong (a `--set` included).
    #[error("{0}")]
    Usage(String),
    /// A configuration document (the calibration, the MPC settings or the node
    /// configuration, with the user's file and `--set` overrides layered on it) is invalid;
    /// the error names the document and the key.
    #[error(transparent)]
    Config(#[from] DocumentError),
    /// The actuator controller could not be built.
    #[error("{0}")]
    Controller(#[from] crate::build::ControllerBuildError),
    /// The run failed.
    #[error("{0}")]
    Node(#[from] CtrlNodeError),
    /// Signal handlers could not be installed.
    #[error("{0}")]
    Signal(#[from] hil_rt::shutdown::SignalError),
    /// The report could not be serialized.
    #[error("report: {0}")]
    Json(#[from] serde_json::Error),
    /// The run specification could not be read.
    #[error("run specification: {0}")]
    Spec(#[from] SpecError),
}

impl CliError {
    /// The exit code for this error: configuration and usage errors are
    /// [`ExitCode::Config`], a second controller under the run prefix is
    /// [`ExitCode::AlreadyAttached`], anything else [`ExitCode::Error`].
    pub fn exit_code(&self) -> ExitCode {
        match self {
            CliError::Read { .. }
            | CliError::Usage(_)
            | CliError::Config(_)
            | CliError::Spec(_)
            | CliError::Controller(_) => ExitCode::Config,
            CliError::Node(e) => e.exit_code(),
            CliError::Write { .. } | CliError::Signal(_) | CliError::Json(_) => ExitCode::Error,
        }
    }
}

/// The AMT controller process: answers plant states with motor voltages.
#[derive(Debug, Parser)]
#[command(name = "ctrl-rt", version, about)]
pub struct Cli {
    /// The run specification (`run-spec.json`, section `ctrl`) the launcher writes: the run
    /// prefix, output folder, controller, TCU mode, budget clock, files and overrides,
    /// typed, in place of the flags that give them. Node-configuration flags still apply,
    /// and `--run-prefix` / `--out` replace the specification's.
    #[arg(long, conflicts_with_all = [
        "mode", "controller", "tcu_mode", "mpc_budget_clock", "config",
        "ctrl_config", "mpc_config",
    ])]
    spec: Option<PathBuf>,
    /// iceoryx2 run prefix shared with plant-rt.
    #[arg(long, required_unless_present_any = ["spec", "print_default_config"])]
    run_prefix: Option<String>,
    /// The plant's run mode [default: the node configuration's run.mode].
    #[arg(long, value_enum)]
    mode: Option<RunMode>,
    /// Actuator controller.
    #[arg(long, value_enum, default_value_t = ControllerKind::Pid)]
    controller: ControllerKind,
    /// TCU mode: `schedule`, `forced-shift:<gear>` (shift at t = 0, no schedule) or
    /// `shifts:<gear>@<s>,...` (shifts at those times, no schedule).
    #[arg(long, default_value = "schedule")]
    tcu_mode: TcuMode,
    /// Node configuration (TOML) [default: embedded, see --print-default-config].
    #[arg(long)]
    config: Option<PathBuf>,
    /// Controller calibration (TOML) [default: the embedded ctrl-rt/config/ctrl.toml].
    #[arg(long)]
    ctrl_config: Option<PathBuf>,
    /// MPC settings (TOML) [default: the embedded amt-mpc/config/mpc.toml].
    #[arg(long)]
    mpc_config: Option<PathBuf>,
    /// Override one key: `ctrl.<key>=<value>` (calibration), `mpc.<key>=<value>` (MPC
    /// settings) or `ctrl-rt.<key>=<value>` (node configuration); repeatable, applied after
    /// the files, which hold only what they change.
    #[arg(long = "set", value_name = "DOC.KEY=VALUE")]
    sets: Vec<SetOverride>,
    /// Clock for the MPC's solve-time budget: `simulated` (lock-step: the states' simulated
    /// time, no budget fallbacks, runs stay bit-reproducible) or `monotonic` (real-time).
    #[arg(long, value_enum, default_value_t = BudgetClock::Monotonic)]
    mpc_budget_clock: BudgetClock,
    /// Output folder for ctrl-report.json and ctrl-*.hlog.
    #[arg(long, required_unless_present_any = ["spec", "print_default_config"])]
    out: Option<PathBuf>,
    /// Print the default node configuration and exit.
    #[arg(long)]
    print_default_config: bool,
    /// Overrides of single node-configuration keys.
    #[command(flatten)]
    overrides: CtrlOverrides,
}

fn read(path: &Path) -> Result<String, CliError> {
    fs::read_to_string(path).map_err(|source| CliError::Read {
        path: path.to_path_buf(),
        source,
    })
}

/// Parses `args` (program name first), runs the controller process and returns its exit
/// code (see the [module docs](self); `--help` and `--version` give 0, a flag clap rejects
/// gives 2 = [`ExitCode::Config`]).
pub fn main_with_args<I, T>(args: I) -> i32
where
    I: IntoIterator<Item = T>,
    T: Into<OsString> + Clone,
{
    hil_rt::process::cli_main("ctrl-rt", args, run, CliError::exit_code)
}

/// Runs the controller process for parsed flags; returns the exit code of a run that ended
/// ([`super::CtrlEnd::exit_code`]). Every configuration is read and checked before any
/// port is opened.
pub fn run(cli: &Cli) -> Result<ExitCode, CliError> {
    if cli.print_default_config {
        print!("{DEFAULT_NODE_TOML}");
        return Ok(ExitCode::Success);
    }
    let Prepared {
        config,
        tcu,
        run_clock,
        run_prefix,
        out,
    } = prepare(cli)?;
    fs::create_dir_all(&out).map_err(|source| CliError::Write {
        path: out.clone(),
        source,
    })?;
    let shutdown = ShutdownFlag::from_signals()?;
    let mut node = CtrlNode::new(config, &run_prefix, tcu, shutdown)?;
    if let Some(clock) = run_clock {
        node = node.drive_run_clock(clock);
    }
    node.start()?;
    let end = node.run()?;
    let report = node.finish(end, Some(&out))?;
    let path = OutputFiles::new(&out).path(OutputFiles::CTRL_REPORT);
    fs::write(&path, serde_json::to_string_pretty(&report)? + "\n").map_err(|source| {
        CliError::Write {
            path: path.clone(),
            source,
        }
    })?;
    eprintln!(
        "ctrl-rt: {} after {} commands; report {}",
        end.name(),
        report.commands_sent,
        path.display()
    );
    Ok(end.exit_code())
}

/// Everything a run needs, checked.
struct Prepared {
    config: NodeConfig,
    tcu: Tcu<Box<dyn Controller>>,
    /// The MPC budget's simulated clock, for the node to drive (lock-step).
    run_clock: Option<ManualClock>,
    run_prefix: String,
    out: PathBuf,
}

/// What to run, from the run specification (`--spec`) or from the flags that give it.
fn run_spec(cli: &Cli) -> Result<CtrlSpec, CliError> {
    let Some(path) = &cli.spec else {
        return Ok(CtrlSpec {
            run_prefix: cli.run_prefix.clone().unwrap_or_default(),
            out: cli.out.clone().unwrap_or_default(),
            mode: cli.mode,
            controller: cli.controller,
            tcu_mode: cli.tcu_mode,
            budget_clock: cli.mpc_budget_clock,
            node_config: cli.config.clone(),
            ctrl_config: cli.ctrl_config.clone(),
            mpc_config: cli.mpc_config.clone(),
            sets: Vec::new(),
            overrides: CtrlOverrides::default(),
        });
    };
    let mut spec = CtrlSpec::read(path)?;
    if let Some(prefix) = &cli.run_prefix {
        spec.run_prefix.clone_from(prefix);
    }
    if let Some(out) = &cli.out {
        spec.out.clone_from(out);
    }
    Ok(spec)
}

/// Reads and checks the run prefix, the node configuration with its overrides, the
/// calibration, the MPC settings and the TCU mode, and builds the TCU: everything that can
/// be wrong before a port is opened.
fn prepare(cli: &Cli) -> Result<Prepared, CliError> {
    let spec = run_spec(cli)?;
    // The specification's overrides first, so a flag's `--set` wins.
    let sets =
        overrides_in_order(&spec.sets, &cli.sets).map_err(|e| CliError::Usage(e.to_string()))?;
    ipc_types::ServiceNames::new(&spec.run_prefix)
        .map_err(|e| CliError::Usage(format!("--run-prefix: {e}")))?;
    check_documents(
        &sets,
        &[documents::CTRL, documents::MPC, documents::CTRL_NODE],
    )
    .map_err(|e| CliError::Usage(e.to_string()))?;
    let read_opt = |path: &Option<PathBuf>| -> Result<Option<String>, CliError> {
        path.as_ref().map(|p| read(p)).transpose()
    };
    let mut config = NodeConfig::load(read_opt(&spec.node_config)?.as_deref(), &sets)?;
    if let Some(mode) = spec.mode {
        config.run.mode = mode;
    }
    spec.overrides
        .then(&cli.overrides)
        .apply_to(&mut config)
        .map_err(|e| CliError::Usage(e.to_string()))?;
    // The flags override the document's keys, so their values are checked by those keys.
    config
        .validate()
        .map_err(|e| e.in_document(documents::CTRL_NODE))?;

    let ctrl = CtrlConfig::load(read_opt(&spec.ctrl_config)?.as_deref(), &sets)?;
    let mpc = MpcConfig::load(read_opt(&spec.mpc_config)?.as_deref(), &sets)?;
    let (budget_clock, run_clock): (Box<dyn Clock>, _) = match spec.budget_clock {
        BudgetClock::Simulated => {
            let clock = ManualClock::default();
            (Box::new(clock.clone()), Some(clock))
        }
        BudgetClock::Monotonic => (Box::new(MonotonicClock), None),
    };
    let controller = build_controller(spec.controller, &ctrl, &mpc, budget_clock)?;
    // The forced gear is checked against the calibration's lookup table.
    let tcu =
        Tcu::new(&ctrl, spec.tcu_mode, controller).map_err(|e| e.in_document(documents::CTRL))?;
    Ok(Prepared {
        config,
        tcu,
        run_clock,
        run_prefix: spec.run_prefix,
        out: spec.out,
    })
}

/// Checks a ctrl-rt argument list (program name first) the way [`run`] would, without
/// opening a port or running anything: the launcher calls it before it spawns a process.
/// Every error it returns maps to [`ExitCode::Config`].
pub fn check_args<I, T>(args: I) -> Result<(), CliError>
where
    I: IntoIterator<Item = T>,
    T: Into<OsString> + Clone,
{
    let cli = Cli::try_parse_from(args).map_err(|e| CliError::Usage(e.to_string()))?;
    prepare(&cli).map(|_| ())
}
