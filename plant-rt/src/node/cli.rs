//! The `plant-rt` command line (used by `src/main.rs` and by the `amt-hil` launcher, which
//! can run the plant process from its own executable).

use std::ffi::OsString;
use std::fs::{self, File};
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use amt_core::config::{
    Document, DocumentError, SetOverride, check_documents, documents, overrides_in_order,
};
use clap::Parser;
use hil_rt::ShutdownFlag;
use hil_rt::process::ExitCode;
use hil_rt::{OutputFiles, RunMode};

use super::spec::{PlantSpec, SpecError};
use super::{
    DEFAULT_NODE_TOML, NodeConfig, NodeError, NodeOverrides, PlantEnd, PlantNode, PlantRunSpec,
};
use crate::rates::ticks_for;
use crate::timeline::{Timeline, event_parameters};
use crate::{InitialCondition, PlantParams, SpeedTrace, TraceError, TraceSpec};

/// Errors of the plant command line.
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
    /// A flag value is wrong (a `--set` included).
    #[error("{0}")]
    Usage(String),
    /// A configuration document (the plant parameters or the node configuration, with the
    /// user's file and `--set` overrides layered on it) is invalid; the error names the
    /// document and the key.
    #[error(transparent)]
    Config(#[from] DocumentError),
    /// The speed trace could not be loaded.
    #[error("speed trace: {0}")]
    Trace(#[from] TraceError),
    /// The run failed.
    #[error("{0}")]
    Node(#[from] NodeError),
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

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> CliError + '_ {
    move |source| CliError::Io {
        path: path.to_path_buf(),
        source,
    }
}

impl CliError {
    /// The process exit code for this error: configuration and usage errors are
    /// [`ExitCode::Config`] (nothing ran), a taken role is [`ExitCode::AlreadyAttached`].
    pub fn exit_code(&self) -> ExitCode {
        match self {
            CliError::Usage(_) | CliError::Config(_) | CliError::Spec(_) | CliError::Trace(_) => {
                ExitCode::Config
            }
            CliError::Node(e) => e.exit_code(),
            _ => ExitCode::Error,
        }
    }
}

/// The AMT plant process: publishes sensors, applies the controller's voltages.
#[derive(Debug, Parser)]
#[command(name = "plant-rt", version, about)]
pub struct Cli {
    /// The run specification (`run-spec.json`, section `plant`) the launcher writes: the run
    /// prefix, output folder, start, trace, duration, rates, files and overrides, typed, in
    /// place of the flags that give them. Node-configuration flags still apply on top, and
    /// `--run-prefix` / `--out` replace the specification's (one file reused for new runs).
    #[arg(long, conflicts_with_all = [
        "initial_gear", "initial_speed_mps", "trace", "duration_s",
        "config", "plant_config",
    ])]
    spec: Option<PathBuf>,
    /// iceoryx2 run prefix shared with ctrl-rt (1-48 chars of A-Z a-z 0-9 _ - .).
    #[arg(long, required_unless_present_any = ["spec", "print_default_config"])]
    run_prefix: Option<String>,
    /// Node configuration (TOML) [default: embedded, see --print-default-config].
    #[arg(long)]
    config: Option<PathBuf>,
    /// Plant parameters (TOML) [default: the embedded plant-rt/config/plant.toml]. The file
    /// holds only what it changes; the embedded file supplies the rest.
    #[arg(long)]
    plant_config: Option<PathBuf>,
    /// Override one key: `plant.<key>=<value>` (plant parameters) or `plant-rt.<key>=<value>`
    /// (node configuration); repeatable, applied after the files.
    #[arg(long = "set", value_name = "DOC.KEY=VALUE")]
    sets: Vec<SetOverride>,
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
    #[arg(long, required_unless_present_any = ["spec", "print_default_config"])]
    out: Option<PathBuf>,
    /// Hash the trajectory but do not write trajectory.csv.
    #[arg(long)]
    no_csv: bool,
    /// Print the default node configuration and exit.
    #[arg(long)]
    print_default_config: bool,
    /// Override run.mode.
    #[arg(long, value_enum)]
    mode: Option<RunMode>,
    /// Override run.rate_hz.
    #[arg(long)]
    rate_hz: Option<f64>,
    /// Override run.controller_divisor.
    #[arg(long)]
    controller_divisor: Option<u32>,
    /// Override run.log_every_ticks.
    #[arg(long)]
    log_every: Option<u32>,
    /// Overrides of single node-configuration keys.
    #[command(flatten)]
    overrides: NodeOverrides,
}

/// Parses `args` (program name first), runs the plant process and returns its exit code
/// ([`ExitCode`]: 0 finished, 2 configuration, 6 ended in the safe state or lost its
/// controller, 7 stopped by the overrun policy, 9 another plant holds the run prefix,
/// 130 signal, 1 other errors).
pub fn main_with_args<I, T>(args: I) -> i32
where
    I: IntoIterator<Item = T>,
    T: Into<OsString> + Clone,
{
    hil_rt::process::cli_main("plant-rt", args, run, CliError::exit_code)
}

/// Runs the plant process for parsed flags; returns the exit code.
pub fn run(cli: &Cli) -> Result<ExitCode, CliError> {
    if cli.print_default_config {
        print!("{DEFAULT_NODE_TOML}");
        return Ok(ExitCode::Success);
    }
    let shutdown = ShutdownFlag::from_signals()?;
    let Prepared {
        config,
        params,
        spec,
        timeline,
        out,
    } = prepare(cli)?;
    let ticks = spec.ticks;
    fs::create_dir_all(&out).map_err(io_err(&out))?;
    let sink: Box<dyn Write + Send> = if cli.no_csv {
        Box::new(std::io::sink())
    } else {
        let path = OutputFiles::new(&out).path(OutputFiles::TRAJECTORY);
        let file = File::create(&path).map_err(io_err(&path))?;
        Box::new(BufWriter::with_capacity(1 << 20, file))
    };
    let (mode, rate_hz) = (config.run.mode, config.run.rate_hz);
    let mut node = PlantNode::new(&params, config, spec, sink, shutdown)?;
    node.set_timeline(timeline);
    node.start()?;
    // One line when the controller is attached and the clock runs (launchers and tests wait
    // for it; it also tells a user that the pair found each other).
    eprintln!(
        "plant-rt: running ({}, {rate_hz} Hz, {ticks} ticks)",
        mode.name()
    );
    let outcome = node.run()?;
    let report = node.finish(outcome, Some(&out))?;
    let path = OutputFiles::new(&out).path(OutputFiles::PLANT_REPORT);
    let json = serde_json::to_string_pretty(&report)?;
    fs::write(&path, json + "\n").map_err(io_err(&path))?;
    eprint!("{}", report.deadline.table());
    eprintln!(
        "plant-rt: {:?} after {} ticks ({}); safe-state entries {}; commands refused {}; \
         shifts {} ({} completed); report {}",
        report.ended,
        report.ticks_run,
        report.mode,
        report.safety.safe_state_entries,
        report.protocol.violations(),
        report.shift_quality.summary.shifts,
        report.shift_quality.summary.completed,
        path.display()
    );
    Ok(exit_code_for(&report))
}

/// Everything a run needs, checked.
struct Prepared {
    config: NodeConfig,
    params: PlantParams,
    spec: PlantRunSpec,
    /// The run specification's events, prepared.
    timeline: Timeline,
    /// The output folder.
    out: PathBuf,
}

/// Reads and checks the configuration, the plant parameters, the trace and the run length:
/// everything that can be wrong before a port is opened.
fn prepare(cli: &Cli) -> Result<Prepared, CliError> {
    let run = RunArgs::of(cli)?;
    check_documents(&run.sets, &[documents::PLANT, documents::PLANT_NODE])
        .map_err(|e| CliError::Usage(e.to_string()))?;
    let read = |path: &Option<PathBuf>| -> Result<Option<String>, CliError> {
        path.as_ref()
            .map(|p| fs::read_to_string(p).map_err(io_err(p)))
            .transpose()
    };
    let mut config = NodeConfig::load(read(&run.node_config)?.as_deref(), &run.sets)?;
    run.apply_to(&mut config);
    apply_overrides(cli, &run, &mut config)?;
    // The flags override the document's keys, so their values are checked by those keys.
    config
        .validate()
        .map_err(|e| e.in_document(documents::PLANT_NODE))?;
    let plant_text = read(&run.plant_config)?;
    let params = PlantParams::load(plant_text.as_deref(), &run.sets)?;
    let timeline = prepare_timeline(&run, plant_text.as_deref(), 1.0 / config.run.rate_hz)?;
    let trace = run.trace.load()?;
    let duration_s = match (run.duration_s, &trace) {
        (Some(d), _) => d,
        (None, SpeedTrace::Constant(_)) => {
            return Err(CliError::Usage(
                "--duration-s is required with a constant trace".into(),
            ));
        }
        (None, t) => t.duration_s(),
    };
    let ticks = ticks_for(duration_s, config.run.rate_hz, "--duration-s")
        .map_err(|e| CliError::Usage(e.to_string()))?;
    let spec = PlantRunSpec {
        initial: run.initial,
        trace,
        ticks,
        run_prefix: run.run_prefix,
    };
    // Builds the model once (initial condition and parameters checked together) and checks
    // that the integrator is stable at this rate, without opening any port.
    params
        .check_step(1.0 / config.run.rate_hz)
        .map_err(|e| CliError::Node(NodeError::Plant(e)))?;
    crate::Plant::new(&params, &spec.initial, spec.trace.clone())
        .map_err(|e| CliError::Node(NodeError::Plant(e)))?;
    ipc_types::ServiceNames::new(&spec.run_prefix).map_err(|e| CliError::Node(e.into()))?;
    Ok(Prepared {
        config,
        params,
        spec,
        timeline,
        out: run.out,
    })
}

/// The run specification's timeline, each parameter change loaded as the run's
/// parameters are (the file, the `--set`s, then the event's keys) and checked at `dt_s`.
fn prepare_timeline(
    run: &RunArgs,
    plant_text: Option<&str>,
    dt_s: f64,
) -> Result<Timeline, CliError> {
    let events = run.spec.as_ref().map_or(&[][..], |s| &s.timeline[..]);
    let parameters = event_parameters(events, |sets| {
        PlantParams::load(plant_text, &[&run.sets[..], sets].concat())
    })?;
    Timeline::new(events, parameters, dt_s).map_err(|e| CliError::Node(NodeError::Timeline(e)))
}

/// What to run, from the run specification (`--spec`) or from the flags that give it.
struct RunArgs {
    run_prefix: String,
    out: PathBuf,
    initial: InitialCondition,
    trace: TraceSpec,
    duration_s: Option<f64>,
    node_config: Option<PathBuf>,
    plant_config: Option<PathBuf>,
    sets: Vec<SetOverride>,
    /// The specification's key overrides (the flags' apply on top).
    overrides: NodeOverrides,
    /// The specification's run settings (mode, rates, logging), applied to the node
    /// configuration before the flags.
    spec: Option<PlantSpec>,
}

impl RunArgs {
    fn of(cli: &Cli) -> Result<Self, CliError> {
        let Some(path) = &cli.spec else {
            return Ok(Self {
                run_prefix: cli.run_prefix.clone().unwrap_or_default(),
                out: cli.out.clone().unwrap_or_default(),
                initial: InitialCondition {
                    gear: cli.initial_gear,
                    vehicle_speed_mps: cli.initial_speed_mps,
                },
                trace: cli.trace.parse()?,
                duration_s: cli.duration_s,
                node_config: cli.config.clone(),
                plant_config: cli.plant_config.clone(),
                sets: cli.sets.clone(),
                overrides: NodeOverrides::default(),
                spec: None,
            });
        };
        let spec = PlantSpec::read(path)?;
        // The specification's overrides first, so a flag's `--set` wins.
        let sets = overrides_in_order(&spec.sets, &cli.sets)
            .map_err(|e| CliError::Usage(e.to_string()))?;
        Ok(Self {
            run_prefix: cli
                .run_prefix
                .clone()
                .unwrap_or_else(|| spec.run_prefix.clone()),
            out: cli.out.clone().unwrap_or_else(|| spec.out.clone()),
            initial: spec.initial,
            trace: spec.trace.clone(),
            duration_s: Some(spec.duration_s),
            node_config: spec.node_config.clone(),
            plant_config: spec.plant_config.clone(),
            sets,
            overrides: spec.overrides.clone(),
            spec: Some(spec),
        })
    }

    fn apply_to(&self, config: &mut NodeConfig) {
        if let Some(spec) = &self.spec {
            config.run.mode = spec.mode;
            config.run.rate_hz = spec.rate_hz;
            config.run.controller_divisor = spec.controller_divisor;
            config.run.log_every_ticks = spec.log_every_ticks;
        }
    }
}

/// Checks a plant-rt argument list (program name first) the way [`run`] would, without
/// running anything: the launcher calls it before it spawns a process.
pub fn check_args<I, T>(args: I) -> Result<(), CliError>
where
    I: IntoIterator<Item = T>,
    T: Into<OsString> + Clone,
{
    let cli = Cli::try_parse_from(args).map_err(|e| CliError::Usage(e.to_string()))?;
    prepare(&cli).map(|_| ())
}

/// The plant's exit code for how its run ended.
pub fn exit_code_for(report: &super::PlantReport) -> ExitCode {
    match report.ended {
        PlantEnd::Signal => ExitCode::Interrupted,
        PlantEnd::StoppedOnMiss => ExitCode::StoppedOnMiss,
        PlantEnd::ControllerLost => ExitCode::SafeState,
        PlantEnd::Finished if report.safety.ended_in_safe_state => ExitCode::SafeState,
        PlantEnd::Finished if report.protocol.violations() > 0 => ExitCode::ProtocolViolation,
        PlantEnd::Finished => ExitCode::Success,
    }
}

/// The run-length flags (beside the run specification's) and the key overrides.
fn apply_overrides(cli: &Cli, run: &RunArgs, c: &mut NodeConfig) -> Result<(), CliError> {
    if let Some(mode) = cli.mode {
        c.run.mode = mode;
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
    run.overrides
        .then(&cli.overrides)
        .apply_to(c)
        .map_err(|e| CliError::Usage(e.to_string()))
}
