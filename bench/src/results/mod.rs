//! `rt-bench results`: the project's measured figures in one generated file,
//! `docs/results.md`.
//!
//! Every number in that file comes from a run made by [`generate`] (nothing is typed in or
//! copied from elsewhere), except the seed paper's published figures, which are labelled as
//! the paper's ([`table4::PAPER_TABLE4`]). The README and the other docs link to its
//! sections ([`HEADINGS`]) instead of copying numbers, so a figure lives in one place and
//! is rewritten, not edited, when the code changes.
//!
//! The sections, in order, each in its own module, each ending with the command line that
//! makes its figures alone:
//!
//! 1. [`header`]: the date, the commit and the environment block
//!    ([`crate::report::environment`]);
//! 2. [`table3`]: `shift-1-2` per phase, PID and MPC, against the three time-optimal
//!    bounds, and the two runs' shift quality (the paper's Table 3);
//! 3. [`table4`]: shift time and steady-state RMS error at four controller rates (Table 4);
//! 4. [`overlap`]: sequential against overlapped phases;
//! 5. [`matching`]: engine speed matching on and off;
//! 6. [`ftp75`]: the whole drive cycle (skipped with `--quick`);
//! 7. [`processes`]: two-process lock-step against in-process (hashes, wall time) and the
//!    real-time runs' deadline figures, with [`outside`]: a Python controller on a served
//!    plant beside ctrl-rt;
//! 8. [`transport`]: a short `rt-bench ipc` run;
//! 9. [`mpc`]: `mpc-bench`'s backend table (solve times per horizon, backend and workload,
//!    and the unconstrained floors), made through [`crate::mpc`];
//! 10. [`tick`]: a short `rt-bench tick` run (wake-up lateness per real-time configuration,
//!     with what the machine granted);
//! 11. [`waits`]: a short `rt-bench wait-accuracy --min-timer-slack` run;
//! 12. [`sweep`]: the summary of an earlier `rt-bench sweep`, when given its folder;
//! 13. [`campaign`]: the shipped scenario library with both controllers and its verdicts.
//!
//! The runs are made by [`runs::Runner`]: each run is an `amt-hil` command line
//! ([`runs::AmtHilRun`]), parsed by `amt-hil`'s own parser, so the `Reproduce:` line of a
//! section is exactly what ran; the benchmarks made through the library (transport, MPC,
//! tick, waits) print the command line of the benchmark that gives the same figures.

pub mod campaign;
pub mod clock;
pub mod ftp75;
pub mod header;
pub mod markdown;
pub mod matching;
pub mod mpc;
pub mod outside;
pub mod overlap;
pub mod processes;
pub mod runs;
pub mod sweep;
pub mod table3;
pub mod table4;
pub mod tick;
pub mod transport;
pub mod waits;

use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

use amt_hil::launch::ChildPrograms;
use hil_rt::ShutdownFlag;

use crate::report::environment::Environment;
pub use runs::{AmtHilRun, Measured, Progress, Runner};

/// The section headings, in file order (the README links to their anchors).
pub const HEADINGS: [&str; 13] = [
    "# Measured results",
    "## Shift 1→2: phases and time-optimal bounds",
    "## Shift time and tracking at four controller rates",
    "## Phase overlap",
    "## Engine speed matching",
    "## FTP-75 drive cycle",
    "## Two processes",
    "## Transport round trip",
    "## MPC solve times",
    "## Wake-up lateness",
    "## Timed waits",
    "## Deadline sweep (N × rate)",
    "## Campaign: the shipped scenarios",
];

/// What to run and where.
#[derive(Clone, Debug)]
pub struct ResultsSettings {
    /// The file to write (named in its header).
    pub out: PathBuf,
    /// Skip the FTP-75 runs and shorten the transport, MPC, tick and wait runs.
    pub quick: bool,
    /// The folder of an earlier `rt-bench sweep` to summarise.
    pub sweep: Option<PathBuf>,
    /// Which executables the two-process runs start.
    pub programs: ChildPrograms,
    /// The executable whose `ipc-echo` subcommand answers the transport run (`rt-bench`).
    pub rt_bench: PathBuf,
    /// Folder for the two-process runs' files (reports, logs, `.hlog`s).
    pub runs_dir: PathBuf,
    /// The Python interpreter (with the PyPI `iceoryx2`) that runs the outside controller.
    pub python: PathBuf,
}

/// Why the file could not be made. A run that fails is an error naming the run.
#[derive(Debug, thiserror::Error)]
pub enum ResultsError {
    /// A run's `amt-hil` command line did not parse (a bug here, not the user's).
    #[error("{run}: the amt-hil command line did not parse: {message}")]
    Args {
        /// The run.
        run: String,
        /// The parser's message.
        message: String,
    },
    /// A run's configuration documents did not load.
    #[error("{run}: configuration")]
    Config {
        /// The run.
        run: String,
        /// What the loader said.
        #[source]
        source: amt_hil::cli::CliError,
    },
    /// An in-process run failed.
    #[error("{run}")]
    InProcess {
        /// The run.
        run: String,
        /// What the runner said.
        #[source]
        source: amt_hil::RunError,
    },
    /// The time-optimal bounds of a run could not be computed.
    #[error("{run}: time-optimal bounds")]
    Bound {
        /// The run.
        run: String,
        /// What the bound said.
        #[source]
        source: plant_rt::BoundError,
    },
    /// A two-process run could not be launched.
    #[error("{run}")]
    Launch {
        /// The run.
        run: String,
        /// What the launcher said.
        #[source]
        source: amt_hil::launch::LaunchError,
    },
    /// A run ended without the figures its section needs.
    #[error("{run}: {problem}")]
    Incomplete {
        /// The run.
        run: String,
        /// What is missing.
        problem: String,
    },
    /// The transport run failed.
    #[error("{run}")]
    Ipc {
        /// The run.
        run: String,
        /// What the benchmark said.
        #[source]
        source: crate::rt::ipc::IpcBenchError,
    },
    /// The MPC benchmark failed.
    #[error("{run}")]
    Mpc {
        /// The run (its `mpc-bench` command line).
        run: String,
        /// What the benchmark said.
        #[source]
        source: crate::mpc::MpcBenchError,
    },
    /// The wake-up lateness run failed.
    #[error("{run}")]
    Tick {
        /// The run.
        run: String,
        /// What the benchmark said.
        #[source]
        source: crate::rt::tick::TickError,
    },
    /// The timed-wait run failed.
    #[error("{run}")]
    Wait {
        /// The run.
        run: String,
        /// What the benchmark said.
        #[source]
        source: crate::rt::wait::WaitError,
    },
    /// Ctrl-C stopped a run.
    #[error("interrupted during {run}")]
    Interrupted {
        /// The run.
        run: String,
    },
    /// The sweep folder could not be read.
    #[error("sweep folder {}: {message}", dir.display())]
    Sweep {
        /// The folder.
        dir: PathBuf,
        /// What was wrong.
        message: String,
    },
    /// The embedded configuration's hash could not be made.
    #[error("embedded configuration")]
    Embedded(#[source] crate::rt::sweep::SweepError),
    /// The file could not be written.
    #[error("writing {}", path.display())]
    Write {
        /// The file.
        path: PathBuf,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
}

/// Runs everything the sections report and returns the Markdown file.
///
/// Runs go in section order; the header is rendered last, since its environment block
/// holds the real-time settings the processes obtained and the load at the end.
pub fn generate(
    settings: &ResultsSettings,
    shutdown: &ShutdownFlag,
    progress: &mut dyn Progress,
) -> Result<String, ResultsError> {
    let started = Instant::now();
    let config_sha256 = crate::rt::sweep::SweepConfig::embedded()
        .map_err(ResultsError::Embedded)?
        .sha256();
    // The sweep folder first: a bad one is refused before minutes of runs.
    let sweep = sweep::section(settings.sweep.as_deref())?;
    let mut runner = Runner::new(settings, shutdown, progress);
    let mut body = vec![
        table3::section(&mut runner)?,
        table4::section(&mut runner)?,
        overlap::section(&mut runner)?,
        matching::section(&mut runner)?,
        ftp75::section(&mut runner, settings.quick)?,
    ];
    let two_process = processes::measure(&mut runner)?;
    let outside_controller = outside::measure(
        &mut runner,
        &settings.python,
        &settings.runs_dir,
        settings.quick,
    )?;
    let ipc = transport::measure(&mut runner, settings.quick)?;
    let mpc_times = mpc::measure(&mut runner, settings.quick)?;
    let wake_ups = tick::measure(&mut runner, settings.quick)?;
    let timed_waits = waits::measure(&mut runner, settings.quick)?;
    let (plant_rt, ctrl_rt) = two_process.rt_settings();
    let environment = Environment::probe(plant_rt, ctrl_rt);
    body.push(processes::render(&two_process, &environment));
    body.push(outside::render(&outside_controller));
    body.push(transport::render(&ipc));
    body.push(mpc::render(&mpc_times));
    body.push(tick::render(&wake_ups));
    body.push(waits::render(&timed_waits));
    body.push(sweep);
    body.push(campaign::section(&settings.runs_dir, settings.quick)?);
    let head = header::render(&header::Header {
        environment: &environment,
        config_sha256: &config_sha256,
        generated_at: clock::now_utc(),
        out: &settings.out,
        quick: settings.quick,
        sweep: settings.sweep.as_deref(),
        elapsed_s: started.elapsed().as_secs_f64(),
    });
    Ok(std::iter::once(head)
        .chain(body)
        .collect::<Vec<_>>()
        .join("\n"))
}

/// Writes `text` to `path` through a temporary file in the same folder and a rename, so
/// a reader (or an interrupted run) never sees half a file.
pub fn write_atomically(path: &Path, text: &str) -> Result<(), ResultsError> {
    let write_err = |source| ResultsError::Write {
        path: path.to_path_buf(),
        source,
    };
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    };
    std::fs::create_dir_all(&dir).map_err(write_err)?;
    let name = path
        .file_name()
        .map_or_else(|| "results.md".into(), |n| n.to_string_lossy().into_owned());
    let tmp = dir.join(format!(".{name}.tmp-{}", std::process::id()));
    let result = std::fs::File::create(&tmp)
        .and_then(|mut f| f.write_all(text.as_bytes()).and_then(|()| f.sync_all()))
        .and_then(|()| std::fs::rename(&tmp, path));
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result.map_err(write_err)
}
