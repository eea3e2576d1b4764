//! `plant-rt`: the AMT plant as a real-time process of the HIL stack.
//!
//! Publishes the plant's sensors over iceoryx2 each tick and integrates with the controller's
//! answer; lock-step (deterministic) or real-time (fixed rate, deadline accounting). Usually
//! started by the `amt-hil` launcher together with `ctrl-rt`; see `--help` for every flag.

use std::fs::{self, File};
use std::io::{BufWriter, Write};
use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::{Parser, ValueEnum};
use hil_rt::ShutdownFlag;
use plant_rt::node::{
    CommandWait, DEFAULT_NODE_TOML, NodeConfig, PlantNode, PlantRunSpec, RunMode, TickOutcome,
};
use plant_rt::{InitialCondition, PlantParams, SpeedTrace};

#[derive(Clone, Copy, Debug, ValueEnum)]
enum ModeArg {
    LockStep,
    RealTime,
}

#[derive(Clone, Copy, Debug, ValueEnum)]
enum WaitArg {
    BusyPoll,
    Event,
}

/// The AMT plant process: publishes sensors, applies the controller's voltages.
#[derive(Debug, Parser)]
#[command(version, about)]
struct Cli {
    /// iceoryx2 run prefix shared with ctrl-rt (1-48 chars of A-Z a-z 0-9 _ - .).
    #[arg(long)]
    run_prefix: String,
    /// Node configuration (TOML) [default: embedded, see --print-default-config].
    #[arg(long)]
    config: Option<PathBuf>,
    /// Plant parameters (TOML) [default: the embedded plant-rt/config/plant.toml].
    #[arg(long)]
    plant_config: Option<PathBuf>,
    /// Gear engaged at t = 0.
    #[arg(long, default_value_t = 1)]
    initial_gear: i32,
    /// Vehicle speed at t = 0, m/s.
    #[arg(long, default_value_t = 0.0)]
    initial_speed_mps: f64,
    /// Driver target: `constant:<m/s>` or `ftp75`.
    #[arg(long, default_value = "ftp75")]
    trace: String,
    /// Simulated duration, s [default: the trace's length; required for constant traces].
    #[arg(long)]
    duration_s: Option<f64>,
    /// Output folder for trajectory.csv, plant-report.json and plant-*.hlog.
    #[arg(long)]
    out: PathBuf,
    /// Hash the trajectory but do not write trajectory.csv.
    #[arg(long)]
    no_csv: bool,
    /// Print the default node configuration and exit.
    #[arg(long)]
    print_default_config: bool,
    /// Override run.mode.
    #[arg(long, value_enum)]
    mode: Option<ModeArg>,
    /// Override run.rate_hz.
    #[arg(long)]
    rate_hz: Option<f64>,
    /// Override run.controller_divisor.
    #[arg(long)]
    controller_divisor: Option<u32>,
    /// Override run.log_every_ticks.
    #[arg(long)]
    log_every: Option<u32>,
    /// Override run.startup_timeout_ms.
    #[arg(long)]
    startup_timeout_ms: Option<f64>,
    /// Override real_time.command_wait.
    #[arg(long, value_enum)]
    command_wait: Option<WaitArg>,
    /// Override real_time.busy_wait_us.
    #[arg(long)]
    busy_wait_us: Option<f64>,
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
    /// Override safety.max_consecutive_misses.
    #[arg(long)]
    max_consecutive_misses: Option<u32>,
    /// Override safety.watchdog_ms.
    #[arg(long)]
    watchdog_ms: Option<f64>,
    /// Override safety.reattach_ticks.
    #[arg(long)]
    reattach_ticks: Option<u32>,
}

fn main() -> Result<()> {
    let cli = Cli::parse();
    if cli.print_default_config {
        print!("{DEFAULT_NODE_TOML}");
        return Ok(());
    }
    let shutdown = ShutdownFlag::from_signals()?;
    let mut config = match &cli.config {
        Some(p) => {
            let text = fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
            NodeConfig::from_toml_str(&text).with_context(|| format!("in {}", p.display()))?
        }
        None => NodeConfig::default_embedded()?,
    };
    apply_overrides(&cli, &mut config);
    config.validate().context("after command-line overrides")?;

    let params = match &cli.plant_config {
        Some(p) => {
            let text = fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
            PlantParams::from_toml_str(&text).with_context(|| format!("in {}", p.display()))?
        }
        None => PlantParams::default_embedded(),
    };
    let trace = parse_trace(&cli.trace)?;
    let duration_s = match (cli.duration_s, &trace) {
        (Some(d), _) => d,
        (None, SpeedTrace::Constant(_)) => bail!("--duration-s is required with a constant trace"),
        (None, t) => t.duration_s(),
    };
    if !(duration_s.is_finite() && duration_s > 0.0) {
        bail!("--duration-s: must be > 0, got {duration_s}");
    }
    let ticks = (duration_s * config.run.rate_hz).round() as u64;

    fs::create_dir_all(&cli.out).with_context(|| format!("creating {}", cli.out.display()))?;
    let sink: Box<dyn Write> = if cli.no_csv {
        Box::new(std::io::sink())
    } else {
        let path = cli.out.join("trajectory.csv");
        let file = File::create(&path).with_context(|| format!("creating {}", path.display()))?;
        Box::new(BufWriter::with_capacity(1 << 20, file))
    };
    let spec = PlantRunSpec {
        initial: InitialCondition {
            gear: cli.initial_gear,
            vehicle_speed_mps: cli.initial_speed_mps,
        },
        trace,
        ticks,
        run_prefix: cli.run_prefix.clone(),
    };
    let mut node = PlantNode::new(&params, config, spec, sink, shutdown)?;
    node.start()?;
    let outcome = node.run()?;
    let report = node.finish(outcome, Some(&cli.out))?;
    let path = cli.out.join("plant-report.json");
    let json = serde_json::to_string_pretty(&report)?;
    fs::write(&path, json + "\n").with_context(|| format!("writing {}", path.display()))?;
    eprint!("{}", report.deadline.table());
    eprintln!(
        "plant-rt: {} after {} ticks ({}); safe-state entries {}; report {}",
        report.ended,
        report.ticks_run,
        report.mode,
        report.safety.safe_state_entries,
        path.display()
    );
    if outcome == TickOutcome::ControllerLost {
        std::process::exit(3);
    }
    Ok(())
}

fn parse_trace(s: &str) -> Result<SpeedTrace> {
    if s == "ftp75" {
        return Ok(SpeedTrace::ftp75()?);
    }
    if let Some(v) = s.strip_prefix("constant:") {
        let v: f64 = v
            .parse()
            .with_context(|| format!("--trace {s}: not a speed"))?;
        return Ok(SpeedTrace::Constant(v));
    }
    bail!("--trace {s}: expected `ftp75` or `constant:<m/s>`")
}

fn apply_overrides(cli: &Cli, c: &mut NodeConfig) {
    if let Some(m) = cli.mode {
        c.run.mode = match m {
            ModeArg::LockStep => RunMode::LockStep,
            ModeArg::RealTime => RunMode::RealTime,
        };
    }
    if let Some(v) = cli.rate_hz {
        c.run.rate_hz = v;
    }
    if let Some(v) = cli.controller_divisor {
        c.run.controller_divisor = v;
    }
    if let Some(v) = cli.log_every {
        c.run.log_every_ticks = v;
    }
    if let Some(v) = cli.startup_timeout_ms {
        c.run.startup_timeout_ms = v;
    }
    if let Some(w) = cli.command_wait {
        c.real_time.command_wait = match w {
            WaitArg::BusyPoll => CommandWait::BusyPoll,
            WaitArg::Event => CommandWait::Event,
        };
    }
    if let Some(v) = cli.busy_wait_us {
        c.real_time.busy_wait_us = v;
    }
    if let Some(v) = cli.fifo_priority {
        c.real_time.fifo_priority = v;
    }
    if let Some(v) = cli.cpu {
        c.real_time.cpu = v;
    }
    if cli.mlockall {
        c.real_time.mlockall = true;
    }
    if cli.cpu_dma_latency_zero {
        c.real_time.cpu_dma_latency_zero = true;
    }
    if let Some(v) = cli.max_consecutive_misses {
        c.safety.max_consecutive_misses = v;
    }
    if let Some(v) = cli.watchdog_ms {
        c.safety.watchdog_ms = v;
    }
    if let Some(v) = cli.reattach_ticks {
        c.safety.reattach_ticks = v;
    }
}
