//! `amt-hil`: run a closed-loop AMT gear-shift rehearsal and write its report.

use std::fs::{self, File};
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use amt_hil::{ReportSettings, RunSettings, Scenario, run_in_process};
use anyhow::{Context, Result};
use clap::{Parser, ValueEnum};
use ctrl_rt::{ControllerKind, CtrlConfig};
use plant_rt::PlantParams;

#[derive(Clone, Copy, Debug, ValueEnum)]
enum ControllerArg {
    Pid,
    Mpc,
}

#[derive(Clone, Copy, Debug, ValueEnum)]
enum ModeArg {
    /// Plant and controller stepped in one process (deterministic).
    InProcess,
}

/// Closed-loop gear-shift rehearsal of an AMT: plant + transmission controller.
#[derive(Debug, Parser)]
#[command(version, about)]
struct Cli {
    /// Scenario: `shift-1-2` (single upshift at t = 0) or `ftp75` (whole drive cycle).
    #[arg(default_value = "shift-1-2")]
    scenario: Scenario,
    /// Actuator controller.
    #[arg(long, value_enum, default_value_t = ControllerArg::Pid)]
    controller: ControllerArg,
    /// How plant and controller run.
    #[arg(long, value_enum, default_value_t = ModeArg::InProcess)]
    mode: ModeArg,
    /// Output folder for report.json and trajectory.csv [default: out/<scenario>-<controller>].
    #[arg(long)]
    out: Option<PathBuf>,
    /// Plant parameter file (TOML) [default: the embedded plant-rt/config/plant.toml].
    #[arg(long)]
    plant_config: Option<PathBuf>,
    /// Controller configuration file (TOML) [default: the embedded ctrl-rt/config/ctrl.toml].
    #[arg(long)]
    ctrl_config: Option<PathBuf>,
    /// Plant tick rate, Hz.
    #[arg(long, default_value_t = 1000.0)]
    rate_hz: f64,
    /// Controller rate = plant rate / this.
    #[arg(long, default_value_t = 1)]
    controller_divisor: u32,
    /// Simulated duration, s [default: 4 s for shift-1-2, the whole cycle for ftp75].
    #[arg(long)]
    duration_s: Option<f64>,
    /// Log a trajectory row every N plant ticks [default: 1 for shift-1-2, 10 for ftp75].
    #[arg(long)]
    log_every: Option<u32>,
    /// Time a reference must be constant before its error counts as steady state, s.
    #[arg(long, default_value_t = ReportSettings::default().settle_s)]
    settle_s: f64,
    /// Do not write trajectory.csv (the hash is still computed).
    #[arg(long)]
    no_csv: bool,
}

fn read_config(path: &Path) -> Result<String> {
    fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))
}

fn main() -> Result<()> {
    let cli = Cli::parse();
    let plant_params = match &cli.plant_config {
        Some(path) => PlantParams::from_toml_str(&read_config(path)?)
            .with_context(|| format!("in plant config {}", path.display()))?,
        None => PlantParams::default_embedded(),
    };
    let ctrl_config = match &cli.ctrl_config {
        Some(path) => CtrlConfig::from_toml_str(&read_config(path)?)
            .with_context(|| format!("in controller config {}", path.display()))?,
        None => CtrlConfig::default_embedded().context("embedded controller config")?,
    };
    let controller = match cli.controller {
        ControllerArg::Pid => ControllerKind::Pid,
        ControllerArg::Mpc => ControllerKind::Mpc,
    };
    let settings = RunSettings {
        scenario: cli.scenario,
        controller,
        plant_rate_hz: cli.rate_hz,
        controller_divisor: cli.controller_divisor,
        duration_s: cli.duration_s,
        log_every_ticks: cli.log_every,
        report: ReportSettings {
            settle_s: cli.settle_s,
        },
    };
    let out = cli.out.clone().unwrap_or_else(|| {
        PathBuf::from("out").join(format!("{}-{}", cli.scenario.name(), controller.name()))
    });
    fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;

    let report = match cli.mode {
        ModeArg::InProcess => {
            if cli.no_csv {
                run_in_process(&plant_params, &ctrl_config, &settings, std::io::sink())?.0
            } else {
                let csv_path = out.join("trajectory.csv");
                let file = File::create(&csv_path)
                    .with_context(|| format!("creating {}", csv_path.display()))?;
                let (report, mut sink) =
                    run_in_process(&plant_params, &ctrl_config, &settings, BufWriter::new(file))?;
                sink.flush()
                    .with_context(|| format!("writing {}", csv_path.display()))?;
                report
            }
        }
    };

    let report_path = out.join("report.json");
    let json = serde_json::to_string_pretty(&report).context("serializing the report")?;
    fs::write(&report_path, json + "\n")
        .with_context(|| format!("writing {}", report_path.display()))?;
    print!("{}", report.summary_table());
    println!("report: {}", report_path.display());
    if let Some(shift) = &report.shift
        && !shift.completed
    {
        anyhow::bail!("the shift did not complete");
    }
    Ok(())
}
