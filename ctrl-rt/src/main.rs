//! `ctrl-rt`: the AMT transmission controller (TCU) as a process of the HIL stack.
//!
//! Answers the plant's states over iceoryx2 with motor voltages from the supervisory
//! controller and PID or MPC. Usually started by the `amt-hil` launcher with `plant-rt`;
//! see `--help` for every flag.

use std::fs;
use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::{Parser, ValueEnum};
use ctrl_rt::node::{CtrlEnd, CtrlNode, DEFAULT_NODE_TOML, NodeConfig, WaitStrategy};
use ctrl_rt::{CascadedPid, Controller, CtrlConfig, Tcu, TcuMode};
use hil_rt::ShutdownFlag;

#[derive(Clone, Copy, Debug, ValueEnum)]
enum ControllerArg {
    Pid,
    Mpc,
}

#[derive(Clone, Copy, Debug, ValueEnum)]
enum WaitArg {
    Event,
    BusyPoll,
}

/// The AMT controller process: answers plant states with motor voltages.
#[derive(Debug, Parser)]
#[command(version, about)]
struct Cli {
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

fn read(path: &PathBuf) -> Result<String> {
    fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))
}

fn parse_mode(s: &str) -> Result<TcuMode> {
    if s == "schedule" {
        return Ok(TcuMode::Schedule);
    }
    if let Some(g) = s.strip_prefix("forced-shift:") {
        let target_gear: i32 = g
            .parse()
            .with_context(|| format!("--tcu-mode {s}: not a gear"))?;
        return Ok(TcuMode::ForcedShift { target_gear });
    }
    bail!("--tcu-mode {s}: expected `schedule` or `forced-shift:<gear>`")
}

fn main() -> Result<()> {
    let cli = Cli::parse();
    if cli.print_default_config {
        print!("{DEFAULT_NODE_TOML}");
        return Ok(());
    }
    let shutdown = ShutdownFlag::from_signals()?;
    let mut config = match &cli.config {
        Some(p) => NodeConfig::from_toml_str(&read(p)?).with_context(|| format!("in {}", p.display()))?,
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
    config.validate().context("after command-line overrides")?;

    let ctrl = match &cli.ctrl_config {
        Some(p) => CtrlConfig::from_toml_str(&read(p)?).with_context(|| format!("in {}", p.display()))?,
        None => CtrlConfig::default_embedded()?,
    };
    let controller: Box<dyn Controller> = match cli.controller {
        ControllerArg::Pid => Box::new(CascadedPid::new(&ctrl)?),
        ControllerArg::Mpc => {
            let mpc = match &cli.mpc_config {
                Some(p) => ctrl_rt::mpc::MpcConfig::from_toml_str(&read(p)?)
                    .with_context(|| format!("in {}", p.display()))?,
                None => ctrl_rt::mpc::MpcConfig::default_config()?,
            };
            Box::new(ctrl_rt::mpc::MpcController::new(
                &mpc,
                Box::new(ctrl_rt::mpc::MonotonicClock::new()),
            )?)
        }
    };
    let tcu = Tcu::new(&ctrl, parse_mode(&cli.tcu_mode)?, controller)?;
    fs::create_dir_all(&cli.out).with_context(|| format!("creating {}", cli.out.display()))?;
    let mut node = CtrlNode::new(config, &cli.run_prefix, tcu, shutdown)?;
    node.start()?;
    let end = node.run()?;
    let report = node.finish(end, Some(&cli.out))?;
    let path = cli.out.join("ctrl-report.json");
    fs::write(&path, serde_json::to_string_pretty(&report)? + "\n")
        .with_context(|| format!("writing {}", path.display()))?;
    eprintln!(
        "ctrl-rt: {} after {} commands; report {}",
        end.name(),
        report["commands_sent"],
        path.display()
    );
    if end == CtrlEnd::PlantLost {
        std::process::exit(4);
    }
    Ok(())
}
