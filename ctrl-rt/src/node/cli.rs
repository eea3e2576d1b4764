//! The `ctrl-rt` command line (used by `src/main.rs` and by the `amt-hil` launcher, which
//! can run the controller process from its own executable).

use std::ffi::OsString;
use std::fs;
use std::path::{Path, PathBuf};

use clap::{Parser, ValueEnum};
use hil_rt::ShutdownFlag;

use super::{
    CtrlEnd, CtrlNode, CtrlNodeError, DEFAULT_NODE_TOML, NodeConfig, NodeConfigError, WaitStrategy,
};
use crate::mpc::{MpcConfig, MpcConfigError};
use crate::{BudgetClock, ConfigError, ControllerKind, CtrlConfig, Tcu, TcuMode, build_controller};

/// Exit code when the plant disappeared.
pub const EXIT_PLANT_LOST: i32 = 4;
/// Exit code for a failed run (error printed on stderr).
pub const EXIT_ERROR: i32 = 1;

/// Errors of the controller command line.
#[derive(Debug, thiserror::Error)]
pub enum CliError {
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// A flag value is wrong.
    #[error("{0}")]
    Usage(String),
    /// The node configuration is invalid.
    #[error("{0}")]
    NodeConfig(#[from] NodeConfigError),
    /// The controller calibration is invalid.
    #[error("controller config: {0}")]
    Ctrl(#[from] ConfigError),
    /// The MPC settings are invalid.
    #[error("MPC config: {0}")]
    MpcConfig(#[from] MpcConfigError),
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
}

#[derive(Clone, Copy, Debug, ValueEnum)]
enum ControllerArg {
    Pid,
    Mpc,
}

/// Which clock measures the MPC solve against its time budget.
#[derive(Clone, Copy, Debug, ValueEnum)]
enum BudgetClockArg {
    /// Never advances: no budget fallbacks (lock-step runs stay bit-reproducible).
    Frozen,
    /// CLOCK_MONOTONIC: a late solve falls back (real-time runs).
    Monotonic,
}

#[derive(Clone, Copy, Debug, ValueEnum)]
enum WaitArg {
    Event,
    BusyPoll,
}

/// The AMT controller process: answers plant states with motor voltages.
#[derive(Debug, Parser)]
#[command(name = "ctrl-rt", version, about)]
pub struct Cli {
    /// iceoryx2 run prefix shared with plant-rt.
    #[arg(long)]
    run_prefix: String,
    /// Actuator controller.
    #[arg(long, value_enum, default_value_t = ControllerArg::Pid)]
    controller: ControllerArg,
    /// TCU mode: `schedule` or `forced-shift:<gear>` (shift at t = 0, no schedule).
    #[arg(long, default_value = "schedule")]
    tcu_mode: String,
    /// Node configuration (TOML) [default: embedded, see --print-default-config].
    #[arg(long)]
    config: Option<PathBuf>,
    /// Controller calibration (TOML) [default: the embedded ctrl-rt/config/ctrl.toml].
    #[arg(long)]
    ctrl_config: Option<PathBuf>,
    /// MPC settings (TOML) [default: the embedded ctrl-rt/config/mpc.toml].
    #[arg(long)]
    mpc_config: Option<PathBuf>,
    /// Clock for the MPC's solve-time budget: `frozen` (lock-step: no budget fallbacks, runs
    /// stay bit-reproducible) or `monotonic` (real-time).
    #[arg(long, value_enum, default_value_t = BudgetClockArg::Monotonic)]
    mpc_budget_clock: BudgetClockArg,
    /// Output folder for ctrl-report.json and ctrl-*.hlog.
    #[arg(long)]
    out: PathBuf,
    /// Print the default node configuration and exit.
    #[arg(long)]
    print_default_config: bool,
    /// Override wait.strategy.
    #[arg(long, value_enum)]
    wait: Option<WaitArg>,
    /// Override plant_watch.plant_timeout_ms.
    #[arg(long)]
    plant_timeout_ms: Option<f64>,
    /// Override plant_watch.startup_timeout_ms.
    #[arg(long)]
    startup_timeout_ms: Option<f64>,
    /// Override real_time.fifo_priority (0 = off).
    #[arg(long)]
    fifo_priority: Option<i32>,
    /// Override real_time.cpu (-1 = no pinning).
    #[arg(long, allow_hyphen_values = true)]
    cpu: Option<i64>,
    /// Set real_time.mlockall.
    #[arg(long)]
    mlockall: bool,
    /// Set real_time.cpu_dma_latency_zero.
    #[arg(long)]
    cpu_dma_latency_zero: bool,
}

fn read(path: &Path) -> Result<String, CliError> {
    fs::read_to_string(path).map_err(|source| CliError::Io {
        path: path.to_path_buf(),
        source,
    })
}

fn parse_mode(s: &str) -> Result<TcuMode, CliError> {
    if s == "schedule" {
        return Ok(TcuMode::Schedule);
    }
    if let Some(g) = s.strip_prefix("forced-shift:") {
        let target_gear: i32 = g
            .parse()
            .map_err(|_| CliError::Usage(format!("--tcu-mode {s}: not a gear")))?;
        return Ok(TcuMode::ForcedShift { target_gear });
    }
    Err(CliError::Usage(format!(
        "--tcu-mode {s}: expected `schedule` or `forced-shift:<gear>`"
    )))
}

/// Parses `args` (program name first), runs the controller process and returns its exit
/// code (0 = run over or stopped by a signal, 4 = plant lost, 1 = error, 2 = bad usage).
pub fn main_with_args<I, T>(args: I) -> i32
where
    I: IntoIterator<Item = T>,
    T: Into<OsString> + Clone,
{
    let cli = match Cli::try_parse_from(args) {
        Ok(cli) => cli,
        Err(e) => {
            let _ = e.print();
            return e.exit_code();
        }
    };
    match run(&cli) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("ctrl-rt: error: {e}");
            EXIT_ERROR
        }
    }
}

/// Runs the controller process for parsed flags; returns the exit code.
pub fn run(cli: &Cli) -> Result<i32, CliError> {
    if cli.print_default_config {
        print!("{DEFAULT_NODE_TOML}");
        return Ok(0);
    }
    let shutdown = ShutdownFlag::from_signals()?;
    let mut config = match &cli.config {
        Some(p) => NodeConfig::from_toml_str(&read(p)?)?,
        None => NodeConfig::default_embedded()?,
    };
    if let Some(w) = cli.wait {
        config.wait.strategy = match w {
            WaitArg::Event => WaitStrategy::Event,
            WaitArg::BusyPoll => WaitStrategy::BusyPoll,
        };
    }
    if let Some(v) = cli.plant_timeout_ms {
        config.plant_watch.plant_timeout_ms = v;
    }
    if let Some(v) = cli.startup_timeout_ms {
        config.plant_watch.startup_timeout_ms = v;
    }
    if let Some(v) = cli.fifo_priority {
        config.real_time.fifo_priority = v;
    }
    if let Some(v) = cli.cpu {
        config.real_time.cpu = v;
    }
    config.real_time.mlockall |= cli.mlockall;
    config.real_time.cpu_dma_latency_zero |= cli.cpu_dma_latency_zero;
    config.validate()?;

    let ctrl = match &cli.ctrl_config {
        Some(p) => CtrlConfig::from_toml_str(&read(p)?)?,
        None => CtrlConfig::default_embedded()?,
    };
    let mpc = match &cli.mpc_config {
        Some(p) => MpcConfig::from_toml_str(&read(p)?)?,
        None => MpcConfig::default_config()?,
    };
    let kind = match cli.controller {
        ControllerArg::Pid => ControllerKind::Pid,
        ControllerArg::Mpc => ControllerKind::Mpc,
    };
    let budget_clock = match cli.mpc_budget_clock {
        BudgetClockArg::Frozen => BudgetClock::Frozen,
        BudgetClockArg::Monotonic => BudgetClock::Monotonic,
    };
    let controller = build_controller(kind, &ctrl, &mpc, budget_clock)?;
    let tcu = Tcu::new(&ctrl, parse_mode(&cli.tcu_mode)?, controller)?;
    fs::create_dir_all(&cli.out).map_err(|source| CliError::Io {
        path: cli.out.clone(),
        source,
    })?;
    let mut node = CtrlNode::new(config, &cli.run_prefix, tcu, shutdown)?;
    node.start()?;
    let end = node.run()?;
    let report = node.finish(end, Some(&cli.out))?;
    let path = cli.out.join("ctrl-report.json");
    fs::write(&path, serde_json::to_string_pretty(&report)? + "\n").map_err(|source| {
        CliError::Io {
            path: path.clone(),
            source,
        }
    })?;
    eprintln!(
        "ctrl-rt: {} after {} commands; report {}",
        end.name(),
        report["commands_sent"],
        path.display()
    );
    Ok(if end == CtrlEnd::PlantLost {
        EXIT_PLANT_LOST
    } else {
        0
    })
}
