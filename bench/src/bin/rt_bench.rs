//! `rt-bench`: timing of the two-process runtime's waits and transport, printed as figures.
//!
//! Four measurements, each side by side with its baseline in one run (nothing here asserts a
//! time; the figures are for reading):
//!
//! - `wait-accuracy`: how close a timed wait returns to its deadline when nothing notifies.
//!   The plant's answer wait in real-time mode ends at a deadline (the end of its command
//!   window); a wait that comes back late eats into the next tick. Three waits are timed,
//!   interleaved, per requested length: the project's precise wait
//!   (`hil_rt::ipc::PlantPorts::wait_command_until`, `ppoll` on the listener's socket, an
//!   hrtimer), iceoryx2's own `Listener::timed_wait` (sleeps in `recvfrom` with
//!   `SO_RCVTIMEO`, which the kernel rounds up to whole scheduler ticks: 4 ms at HZ = 250)
//!   and plain `clock_nanosleep(TIMER_ABSTIME)` as the floor. Lateness = return time −
//!   deadline on `CLOCK_MONOTONIC`. A `SCHED_OTHER` thread's default timer slack (50 µs)
//!   shows up as lateness; `--min-timer-slack` sets it to 1 ns first.
//! - `lockstep`: how fast the two-process lock-step runs against the in-process runner on
//!   the same scenario: in-process, two processes with both sides busy-polling (the
//!   launcher's lock-step default), and two processes with event waits on both sides. It
//!   prints wall time, the ratio to in-process, ticks per second, the plant's turnaround
//!   percentiles (publish state → receive the answer) and whether the three trajectory
//!   hashes agree. They must: a mismatch prints `MISMATCH` and exits non-zero. Busy-poll
//!   keeps two cores spinning; on a machine without two idle cores the spinning processes
//!   preempt each other and the event run can be the faster one (the turnaround's p90
//!   shows it).
//! - `ipc`: the round trip of one plant-shaped exchange (a 184-byte `PlantState` out, a
//!   120-byte `ActuatorCommand` back) between this process and an echo process (this
//!   executable re-run with the hidden `ipc-echo` subcommand), over iceoryx2 with both
//!   sides busy-polling, iceoryx2 with event waits, Unix-domain datagram sockets and UDP on
//!   loopback (blocking reads), the same sample count each, one after the other
//!   (`bench::rt::ipc`). It prints count, p50, p90, p99, p99.9 and max per transport and each
//!   one's p50 and p99 over the iceoryx2 busy-poll figures; `--json` writes the same
//!   numbers, `--hlog-dir` one `.hlog` per transport.
//!
//! - `tick`: periodic wake-up lateness at a chosen rate (default 1 kHz, 10 s each), in the
//!   manner of cyclictest, on the plant's own wait (`hil_rt::Ticker`), once per
//!   configuration of real-time options, one after the other (`bench::rt::tick`): `baseline`,
//!   `timer-slack`, `pin`, `mlockall`, `pm-qos`, `fifo`, `spin` (the final spin), `all`, and
//!   `+`-joined sets; `nanosleep` swaps the ticker for a plain `clock_nanosleep` loop (the
//!   floor). Each setting says whether it was applied. It prints cyclictest's summary line
//!   per configuration, then p50 … max, misses (wakes a period late, skipped deadlines),
//!   wakes over `--budget-us`, histogram overflows, p99 and max over the baseline's, CPU and
//!   steal time; `--json` adds the 1 µs histograms, `--histogram-file` writes them in
//!   cyclictest's `-h` layout, `--hlog-dir` one `.hlog` per configuration. `--waits` runs
//!   `wait-accuracy` afterwards (the accuracy of the project's timed waits).
//! - `sweep`: the closed-loop `shift-1-2` over MPC horizons N × controller rates (and the
//!   PID), lock-step for control quality and real time for deadline misses, with a progress
//!   bar, and the report (Markdown, JSON, SVG, the cells' `.hlog` files) in one folder
//!   (`bench::rt::sweep`, `bench::rt::sweep::report`; docs/bench.md). `report DIR` writes the report
//!   of a finished sweep again from its `sweep.json`.
//! - `results`: runs what the project reports (the Table 3 and 4 analogues, phase overlap,
//!   engine speed matching, FTP-75, two processes, the transport) and writes it into one
//!   Markdown file, `docs/results.md` by default (`bench::results`); `--quick` skips the
//!   drive cycle, `--sweep DIR` adds the summary of an earlier sweep.
//!
//! ```sh
//! cargo build --release --workspace          # also builds plant-rt and ctrl-rt
//! target/release/rt-bench wait-accuracy      # add --min-timer-slack to remove the 50 us slack
//! target/release/rt-bench wait-accuracy --iterations 1000 --waits-us 50,200,780,3000
//! target/release/rt-bench lockstep           # ftp75, pid, the whole cycle (~1.9 M ticks)
//! target/release/rt-bench lockstep --scenario shift-1-2 --controller mpc
//! target/release/rt-bench lockstep --duration-s 300
//! target/release/rt-bench ipc                # 100 000 round trips per transport
//! target/release/rt-bench ipc --samples 20000 --pin --json ipc.json --hlog-dir out/ipc
//! target/release/rt-bench sweep              # the whole grid: out/sweep/report.md
//! target/release/rt-bench sweep --horizons 10,20 --rates-hz 100,1000 --real-time-s 5
//! target/release/rt-bench report out/sweep
//! target/release/rt-bench results           # docs/results.md; --quick, --sweep out/sweep
//! target/release/rt-bench tick               # 8 configurations x 10 s at 1 kHz
//! target/release/rt-bench tick --options baseline,fifo,all,nanosleep+all --duration-s 60 \
//!     --json tick.json --hlog-dir out/tick --histogram-file tick-hist.txt --waits
//! target/release/rt-bench tick --rate-hz 4000 --options fifo+pin,fifo+pin+spin --spin-us 50
//! ```
//!
//! The two-process runs start `plant-rt` and `ctrl-rt` from the folder of this executable
//! (`target/release/`), so build them first; `--children self` instead re-runs this
//! executable as both children (always the same code as the in-process run).

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use amt_hil::launch::ChildPrograms;
use amt_hil::{RunSettings, Scenario};
use anyhow::{Context, Result, bail};
use bench::rt::lockstep::{self, RunKind};
use bench::rt::sweep::progress::SweepBar;
use bench::rt::sweep::{SweepConfig, SweepResults, SweepSpec};
use bench::rt::wait::{self, WaitSettings};
use bench::rt::{children, ipc, tick};
use clap::{Parser, Subcommand, ValueEnum};
use ctrl_rt::ControllerKind;
use ctrl_rt::node::CtrlOverrides;
use hil_rt::ShutdownFlag;
use hil_rt::safety::OverrunPolicy;
use plant_rt::node::NodeOverrides;

/// Command-line flags.
#[derive(Parser, Debug)]
#[command(
    about = "Benchmark the two-process runtime: deadline-wait accuracy, lock-step speed, IPC \
             round trip, periodic tick lateness"
)]
struct Args {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Lateness of timed waits that run to their deadline: hil-rt's precise wait vs
    /// iceoryx2's `Listener::timed_wait` vs `clock_nanosleep` (floor).
    WaitAccuracy(WaitArgs),
    /// Wall time of the two-process lock-step (busy-poll and event waits) vs in-process on
    /// one scenario, with the trajectory hashes compared.
    Lockstep(Box<LockstepArgs>),
    /// Round trip of a plant-shaped message between two processes: iceoryx2 busy-poll and
    /// event waits vs Unix-domain datagram and UDP-loopback sockets.
    Ipc(IpcArgs),
    /// Periodic wake-up lateness at a chosen rate, per real-time option (SCHED_FIFO,
    /// pinning, mlockall, PM QoS, timer slack, final spin), in the manner of cyclictest.
    Tick(TickArgs),
    /// The echo side of `ipc` (started by it).
    #[command(name = "ipc-echo", hide = true)]
    IpcEcho(IpcEchoArgs),
    /// Closed-loop shift-1-2 over MPC horizons N x controller rates (and the PID):
    /// lock-step runs for control quality, real-time runs for deadline misses, and the
    /// report (Markdown, JSON, SVG) in one folder.
    Sweep(SweepArgs),
    /// Writes the report of a finished (or interrupted) sweep again from its `sweep.json`.
    Report(ReportArgs),
    /// Runs what the project reports and writes the measured figures into one Markdown
    /// file (docs/results.md), with the date, commit and machine on top.
    Results(ResultsArgs),
}

/// `results` flags.
#[derive(clap::Args, Debug)]
struct ResultsArgs {
    /// The Markdown file to write (atomically).
    #[arg(long, default_value = "docs/results.md")]
    out: PathBuf,
    /// Skip the FTP-75 runs and shorten the others (fewer horizons, samples and waits).
    #[arg(long)]
    quick: bool,
    /// Add the summary of the sweep in this folder (written by `rt-bench sweep`).
    #[arg(long)]
    sweep: Option<PathBuf>,
    /// Folder for the two-process runs' files (reports, logs, `.hlog`s).
    #[arg(long, default_value = "out/results")]
    runs_dir: PathBuf,
    /// Which executables the two-process runs start; by default this one, so that every
    /// figure of the file comes from one build.
    #[arg(long, value_enum, default_value_t = ChildrenArg::SelfExe)]
    children: ChildrenArg,
    /// The Python interpreter with the PyPI `iceoryx2` binding that runs the outside
    /// controller beside ctrl-rt (the venv `examples/python/check.sh` makes).
    #[arg(long, default_value = "target/py-iceoryx2-venv/bin/python")]
    python: PathBuf,
}

/// `sweep` flags.
#[derive(clap::Args, Debug)]
struct SweepArgs {
    /// MPC horizons N, control steps.
    #[arg(long, value_delimiter = ',', default_value = "5,10,15,20,30,40,50")]
    horizons: Vec<usize>,
    /// Controller rates, Hz (the PID and every N at each).
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "80,100,200,500,1000,2000"
    )]
    rates_hz: Vec<f64>,
    /// Leave the PID out.
    #[arg(long)]
    no_pid: bool,
    /// Wall-clock length of each real-time run, s (0 = no real-time runs).
    #[arg(long, default_value_t = 10.0)]
    real_time_s: f64,
    /// Simulated length of each lock-step run, s.
    #[arg(long, default_value_t = 4.0)]
    lock_step_s: f64,
    /// Skip the lock-step runs (deadline misses only).
    #[arg(long)]
    no_lock_step: bool,
    /// Run every cell's plant at this rate, Hz [default: per controller rate, the smallest
    /// whole multiple at or above 1 kHz].
    #[arg(long)]
    plant_rate_hz: Option<f64>,
    /// What a deadline miss does in the real-time runs: hold, safe-state or stop.
    #[arg(long, value_enum, default_value_t = OverrunPolicy::Hold)]
    overrun_policy: OverrunPolicy,
    /// A cell misses when its miss rate is above this (for the frontier).
    #[arg(long, default_value_t = 1e-3)]
    miss_rate_threshold: f64,
    /// Controller rate of the Table 3 analogue and the Figures 6/7, Hz.
    #[arg(long, default_value_t = 1000.0)]
    figure_rate_hz: f64,
    /// MPC horizon of the Table 3 analogue and the Figures 6/7.
    #[arg(long, default_value_t = 20)]
    figure_horizon: usize,
    /// Extra flag for plant-rt in the real-time runs (repeatable, e.g.
    /// `--plant-arg=--fifo-priority --plant-arg=80`).
    #[arg(long = "plant-arg", allow_hyphen_values = true)]
    plant_args: Vec<String>,
    /// Extra flag for ctrl-rt in the real-time runs (repeatable).
    #[arg(long = "ctrl-arg", allow_hyphen_values = true)]
    ctrl_args: Vec<String>,
    /// Output folder.
    #[arg(long, default_value = "out/sweep")]
    out: PathBuf,
    /// Which executables the real-time runs start (as for `lockstep`).
    #[arg(long, value_enum, default_value_t = ChildrenArg::Dir)]
    children: ChildrenArg,
    /// No progress bar (one line per run instead).
    #[arg(long)]
    no_progress: bool,
}

/// `report` flags.
#[derive(clap::Args, Debug)]
struct ReportArgs {
    /// The sweep's folder (holds `sweep.json`).
    dir: PathBuf,
}

/// `ipc` flags.
#[derive(clap::Args, Debug)]
struct IpcArgs {
    /// Timed round trips per transport.
    #[arg(long, default_value_t = 100_000)]
    samples: u64,
    /// Untimed round trips per transport before the timed ones.
    #[arg(long, default_value_t = 10_000)]
    warmup: u64,
    /// Pin this process to the first core and the echo process to the second.
    #[arg(long)]
    pin: bool,
    /// Write the figures as JSON to this file.
    #[arg(long)]
    json: Option<PathBuf>,
    /// Write one HdrHistogram interval log per transport (`ipc-<transport>.hlog`) here.
    #[arg(long)]
    hlog_dir: Option<PathBuf>,
}

/// `tick` flags.
#[derive(clap::Args, Debug)]
struct TickArgs {
    /// Tick rate, Hz.
    #[arg(long, default_value_t = 1000.0)]
    rate_hz: f64,
    /// Length of each configuration's loop, s.
    #[arg(long, default_value_t = 10.0)]
    duration_s: f64,
    /// Configurations, run one after the other: `baseline` or a `+`-joined set of
    /// timer-slack, pin, mlockall, pm-qos, fifo, spin, nanosleep, all (`all` = every option
    /// but nanosleep), e.g. `fifo+pin` or `nanosleep+all`.
    #[arg(long, value_delimiter = ',', default_value = tick::DEFAULT_CONFIGS)]
    options: Vec<String>,
    /// Upper end of the 1 us histogram, us; later wakes count as overflows.
    #[arg(long, default_value_t = 1000)]
    histogram_us: usize,
    /// Lateness budget, us [default: 20 % of the period, the plant's late-wake-up budget].
    #[arg(long)]
    budget_us: Option<f64>,
    /// CPU of the `pin` option [default: the last CPU].
    #[arg(long)]
    cpu: Option<usize>,
    /// SCHED_FIFO priority of the `fifo` option (1..=99).
    #[arg(long, default_value_t = 80)]
    fifo_priority: i32,
    /// Spin margin of the `spin` option: sleep to deadline - this, busy-wait the rest, us.
    #[arg(long, default_value_t = 100.0)]
    spin_us: f64,
    /// Write every figure (and the 1 us histograms) as JSON to this file.
    #[arg(long)]
    json: Option<PathBuf>,
    /// Write one HdrHistogram interval log per configuration (`tick-<name>.hlog`) here.
    #[arg(long)]
    hlog_dir: Option<PathBuf>,
    /// Write the 1 us histograms as text, in the layout of cyclictest's `-h` output.
    #[arg(long)]
    histogram_file: Option<PathBuf>,
    /// Afterwards, also time the project's timed waits (`wait-accuracy --min-timer-slack`).
    #[arg(long)]
    waits: bool,
}

/// `ipc-echo` flags (hidden; set by `ipc`).
#[derive(clap::Args, Debug)]
struct IpcEchoArgs {
    /// Transport name (`bench::rt::ipc::Transport::name`).
    #[arg(long)]
    transport: String,
    /// Where to meet the plant side (run prefix, socket folder or UDP address).
    #[arg(long)]
    endpoint: String,
    /// Core to pin to.
    #[arg(long)]
    core: Option<usize>,
}

/// `wait-accuracy` flags.
#[derive(clap::Args, Debug)]
struct WaitArgs {
    /// Waits per requested length and method.
    #[arg(long, default_value_t = 300)]
    iterations: usize,
    /// Requested wait lengths, us.
    #[arg(long, value_delimiter = ',', default_value = "50,200,780,3000")]
    waits_us: Vec<u64>,
    /// Set this thread's timer slack to its minimum first (`PR_SET_TIMERSLACK`, 1 ns).
    #[arg(long)]
    min_timer_slack: bool,
}

/// `lockstep` flags.
#[derive(clap::Args, Debug)]
struct LockstepArgs {
    /// Scenario: `ftp75` (whole drive cycle) or `shift-1-2` (single upshift).
    #[arg(long, default_value = "ftp75")]
    scenario: Scenario,
    /// Actuator controller.
    #[arg(long, value_enum, default_value_t = ControllerKind::Pid)]
    controller: ControllerKind,
    /// Simulated duration, s [default: the scenario's, 1874 s for ftp75].
    #[arg(long)]
    duration_s: Option<f64>,
    /// Output folder of the two-process runs (one subfolder per wait mode)
    /// Default: `out/rt-bench/<scenario>-<controller>`.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Which executables the two-process runs start: `dir` = plant-rt and ctrl-rt next to
    /// this executable; `self` = this executable re-run as both.
    #[arg(long, value_enum, default_value_t = ChildrenArg::Dir)]
    children: ChildrenArg,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
enum ChildrenArg {
    /// `plant-rt` and `ctrl-rt` from this executable's folder.
    Dir,
    /// This executable with first argument `plant-rt` / `ctrl-rt`.
    #[value(name = "self")]
    SelfExe,
}

fn main() -> ExitCode {
    // `--children self` re-runs this executable as `rt-bench plant-rt ...` / `ctrl-rt ...`.
    if let Some(code) = amt_hil::launch::run_child_if_requested() {
        return ExitCode::from(u8::try_from(code).unwrap_or(1));
    }
    let args = Args::parse();
    let result = match &args.command {
        Command::WaitAccuracy(a) => wait_accuracy(a),
        Command::Lockstep(a) => run_lockstep(a),
        Command::Ipc(a) => run_ipc(a),
        Command::Tick(a) => run_tick(a),
        Command::IpcEcho(a) => ipc_echo(a),
        Command::Sweep(a) => sweep(a),
        Command::Report(a) => sweep_report_again(a),
        Command::Results(a) => results(a),
    };
    match result {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

/// Writes `text` to `path`.
fn write_text(path: &Path, text: &str) -> Result<()> {
    std::fs::write(path, text).with_context(|| format!("writing {}", path.display()))
}

/// Writes `value` as pretty JSON to `path`, with a final newline when `newline`.
fn write_json<T: serde::Serialize>(path: &Path, value: &T, newline: bool) -> Result<()> {
    let text = serde_json::to_string_pretty(value).context("encoding the JSON")?;
    write_text(path, &if newline { text + "\n" } else { text })
}

/// The child executables the flag names, with the notes on stale ones printed.
fn child_programs(children: ChildrenArg) -> Result<ChildPrograms> {
    let (programs, notes) = children::child_programs(children == ChildrenArg::SelfExe)?;
    for note in notes {
        println!("{note}");
    }
    Ok(programs)
}

// --- wait-accuracy ------------------------------------------------------------------------

fn wait_accuracy(args: &WaitArgs) -> Result<ExitCode> {
    if args.waits_us.is_empty() || args.iterations == 0 {
        bail!("--waits-us and --iterations must not be empty / zero");
    }
    // Kept alive for the whole measurement.
    let _guard = if args.min_timer_slack {
        let (guard, line) = wait::min_timer_slack();
        println!("{line}");
        Some(guard)
    } else {
        println!("{}", wait::default_timer_slack_line());
        None
    };
    println!("{}", wait::kernel_hz_line());
    let report = wait::measure(&WaitSettings {
        iterations: args.iterations,
        waits_us: args.waits_us.clone(),
    })?;
    print!("{}", report.table());
    Ok(ExitCode::SUCCESS)
}

// --- tick -------------------------------------------------------------------------------

/// µs from a flag as ns, refusing what is not a finite value >= 0.
fn us_to_ns(us: f64, flag: &str) -> Result<u64> {
    if !(us.is_finite() && us >= 0.0) {
        bail!("{flag} {us} must be a finite value >= 0");
    }
    Ok((us * 1e3).round() as u64)
}

fn run_tick(args: &TickArgs) -> Result<ExitCode> {
    let settings = tick::TickSettings {
        rate_hz: args.rate_hz,
        duration_s: args.duration_s,
        configs: tick::parse_configs(&args.options)?,
        histogram_us: args.histogram_us,
        budget_ns: args
            .budget_us
            .map(|b| us_to_ns(b, "--budget-us"))
            .transpose()?,
        cpu: args.cpu,
        fifo_priority: args.fifo_priority,
        spin_ns: us_to_ns(args.spin_us, "--spin-us")?,
    };
    settings.validate()?;
    let report = tick::run(&settings, |config| {
        eprintln!("tick: {} ({} s)", config.name, settings.duration_s);
    })?;
    let summary = report.summary();
    print!("{}", summary.header());
    print!("{}", summary.table());
    if let Some(path) = &args.json {
        write_json(path, &summary, false)?;
        println!("json: {}", path.display());
    }
    if let Some(path) = &args.histogram_file {
        write_text(path, &summary.histogram_text())?;
        println!("histogram: {}", path.display());
    }
    if let Some(dir) = &args.hlog_dir {
        for p in report.write_hlogs(dir)? {
            println!("hlog: {}", p.display());
        }
    }
    if args.waits {
        // The same code path as `rt-bench wait-accuracy --min-timer-slack` with its
        // defaults (the plant always sets the minimum timer slack in real time).
        let Args {
            command: Command::WaitAccuracy(wait),
        } = Args::try_parse_from(["rt-bench", "wait-accuracy", "--min-timer-slack"])?
        else {
            bail!("internal: wait-accuracy arguments did not parse as wait-accuracy");
        };
        println!();
        println!("the project's timed waits (rt-bench wait-accuracy --min-timer-slack):");
        return wait_accuracy(&wait);
    }
    println!(
        "the project's timed waits (the plant's answer wait to its window end): \
         rt-bench wait-accuracy, or add --waits"
    );
    Ok(ExitCode::SUCCESS)
}

// --- ipc --------------------------------------------------------------------------------

fn run_ipc(args: &IpcArgs) -> Result<ExitCode> {
    let mut settings =
        ipc::IpcBenchSettings::new(std::env::current_exe().context("locating rt-bench")?);
    settings.samples = args.samples;
    settings.warmup = args.warmup;
    settings.pin = args.pin;
    let report = ipc::run(&settings)?;
    let summary = report.summary();
    print!("{}", summary.table());
    if let Some(path) = &args.json {
        write_json(path, &summary, false)?;
        println!("json: {}", path.display());
    }
    if let Some(dir) = &args.hlog_dir {
        for p in report.write_hlogs(dir)? {
            println!("hlog: {}", p.display());
        }
    }
    Ok(ExitCode::SUCCESS)
}

fn ipc_echo(args: &IpcEchoArgs) -> Result<ExitCode> {
    let transport = ipc::Transport::from_name(&args.transport)
        .with_context(|| format!("unknown transport {}", args.transport))?;
    ipc::echo(transport, &args.endpoint, args.core)?;
    Ok(ExitCode::SUCCESS)
}

// --- lockstep -----------------------------------------------------------------------------

fn run_lockstep(args: &LockstepArgs) -> Result<ExitCode> {
    let mut settings = RunSettings::new(args.scenario.clone(), args.controller);
    settings.duration_s = args.duration_s;
    settings.validate()?;
    let programs = child_programs(args.children)?;
    let out = args.out.clone().unwrap_or_else(|| {
        PathBuf::from("out").join("rt-bench").join(format!(
            "{}-{}",
            args.scenario.name,
            args.controller.name()
        ))
    });
    let in_process = lockstep::in_process(&settings)?;
    let in_process_s = in_process.wall_s;
    println!("{}", lockstep::header_line(&settings, &programs)?);
    let mut runs = vec![in_process];
    // Ctrl-C from here on stops the children cleanly (and this benchmark after them).
    let shutdown = ShutdownFlag::from_signals().context("installing signal handlers")?;
    for kind in [RunKind::BusyPoll, RunKind::Event] {
        let (figures, interrupted) =
            lockstep::two_process(kind, &settings, &programs, &out, in_process_s, &shutdown)?;
        runs.push(figures);
        if interrupted {
            println!("interrupted: stopping");
            return Ok(ExitCode::FAILURE);
        }
    }
    print!("{}", lockstep::table(&runs));
    println!(
        "two-process outputs (reports, logs, .hlog): {}",
        out.display()
    );
    let (verdict, ok) = lockstep::verdict(&runs);
    print!("{verdict}");
    Ok(if ok {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    })
}

// --- sweep --------------------------------------------------------------------------------

/// The plant's own flags (`--plant-arg`), read by the plant's parser.
#[derive(Parser)]
struct PlantFlags {
    #[command(flatten)]
    overrides: NodeOverrides,
}

/// The controller's own flags (`--ctrl-arg`), read by the controller's parser.
#[derive(Parser)]
struct CtrlFlags {
    #[command(flatten)]
    overrides: CtrlOverrides,
}

/// `args` parsed as `role`'s flags; a flag the child does not take is refused by name.
fn child_flags<F: Parser>(role: &str, args: &[String]) -> Result<F> {
    F::try_parse_from(std::iter::once(role.to_owned()).chain(args.iter().cloned()))
        .with_context(|| format!("--{}-arg: not a {role} flag", role.trim_end_matches("-rt")))
}

fn sweep(args: &SweepArgs) -> Result<ExitCode> {
    let spec = SweepSpec {
        horizons: args.horizons.clone(),
        rates_hz: args.rates_hz.clone(),
        pid: !args.no_pid,
        lock_step: !args.no_lock_step,
        lock_step_s: args.lock_step_s,
        real_time_s: (args.real_time_s != 0.0).then_some(args.real_time_s),
        plant_rate_hz: args.plant_rate_hz,
        overrun_policy: args.overrun_policy,
        miss_rate_threshold: args.miss_rate_threshold,
        figure_rate_hz: args.figure_rate_hz,
        figure_horizon: args.figure_horizon,
        plant: child_flags::<PlantFlags>("plant-rt", &args.plant_args)?.overrides,
        ctrl: child_flags::<CtrlFlags>("ctrl-rt", &args.ctrl_args)?.overrides,
    };
    spec.validate()?;
    let programs = if spec.real_time_s.is_some() {
        child_programs(args.children)?
    } else {
        ChildPrograms::SelfExe
    };
    let config = SweepConfig::embedded()?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let shutdown = ShutdownFlag::from_signals().context("installing signal handlers")?;
    // Without a terminal (a log file, CI) the bar would draw nothing: one line per run.
    let lines = args.no_progress || !std::io::IsTerminal::is_terminal(&std::io::stderr());
    let mut bar = SweepBar::new(&spec, lines)?;
    let results =
        bench::rt::sweep::run_sweep(&spec, &config, &programs, &args.out, &shutdown, &mut bar);
    bar.finish();
    let results = results?;
    write_json(&args.out.join("sweep.json"), &results, true)?;
    write_json(
        &args.out.join("lockstep.json"),
        &results.lock_step_view(),
        true,
    )?;
    write_sweep_report(&results, &args.out)?;
    Ok(if results.interrupted {
        println!("sweep interrupted: the report covers the cells that ran");
        ExitCode::from(130)
    } else {
        ExitCode::SUCCESS
    })
}

/// The report (`report.md`, `report.json`, SVGs) and the terminal summary; a sweep's
/// histogram files are checked against its tick counts.
fn write_sweep_report(results: &SweepResults, out: &Path) -> Result<()> {
    let first_rt = results.cells.iter().find_map(|c| c.real_time.as_ref());
    let environment = bench::report::environment::Environment::probe(
        first_rt.map_or(&[][..], |r| &r.plant_rt_settings),
        first_rt.map_or(&[][..], |r| &r.ctrl_rt_settings),
    );
    let output = bench::rt::sweep::report::write_report(results, &environment, out)?;
    print!("{}", output.terminal);
    for p in bench::rt::sweep::report::check_histograms(results, out) {
        println!("histogram check: {p}");
    }
    println!("report: {}", out.join("report.md").display());
    Ok(())
}

fn sweep_report_again(args: &ReportArgs) -> Result<ExitCode> {
    let path = args.dir.join("sweep.json");
    let text =
        std::fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
    let results: SweepResults =
        serde_json::from_str(&text).with_context(|| format!("parsing {}", path.display()))?;
    if results.format != bench::rt::sweep::SWEEP_FORMAT {
        bail!(
            "{}: not a sweep file (format {:?})",
            path.display(),
            results.format
        );
    }
    write_sweep_report(&results, &args.dir)?;
    Ok(ExitCode::SUCCESS)
}

// --- results ------------------------------------------------------------------------------

/// One progress line per run on stderr: its name when it starts, its figures when done.
struct StderrProgress(usize);

impl bench::results::Progress for StderrProgress {
    fn start(&mut self, what: &str) {
        self.0 += 1;
        eprint!("results: [{}] {what} ... ", self.0);
    }

    fn done(&mut self, summary: &str) {
        eprintln!("{summary}");
    }
}

fn results(args: &ResultsArgs) -> Result<ExitCode> {
    let settings = bench::results::ResultsSettings {
        out: args.out.clone(),
        quick: args.quick,
        sweep: args.sweep.clone(),
        programs: child_programs(args.children)?,
        rt_bench: std::env::current_exe().context("locating rt-bench")?,
        runs_dir: args.runs_dir.clone(),
        python: args.python.clone(),
    };
    let shutdown = ShutdownFlag::from_signals().context("installing signal handlers")?;
    let text = bench::results::generate(&settings, &shutdown, &mut StderrProgress(0))?;
    bench::results::write_atomically(&args.out, &text)?;
    println!("results: {}", args.out.display());
    Ok(ExitCode::SUCCESS)
}
