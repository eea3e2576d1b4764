//! The outside controller's part of `## Two processes`: a controller this project did not
//! write — `examples/python/simple_controller.py` over the PyPI `iceoryx2` binding — on a
//! served plant (`amt-hil serve shift-1-2 --mode real-time`), beside `ctrl-rt`'s PID on the
//! same scenario, run after run in alternation on the same machine, so the ratio of their
//! turnarounds holds even where the absolute figures depend on the load.
//!
//! The figures are the plant's (its deadline accounting of whoever answers): turnaround,
//! the controller's own compute as it reports it, misses and their causes.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use amt_hil::Execution;
use ctrl_rt::ControllerKind;
use hil_rt::timing::us;
use hil_rt::{DeadlineSummary, Metric, RunMode};

use super::ResultsError;
use super::markdown::{Table, fixed, reproduce};
use super::runs::{AmtHilRun, Measured, Runner};

/// Pairs of runs (ctrl-rt, then the outside client), alternated (one with `--quick`).
pub const PAIRS: usize = 3;

/// The client's script, from the repository root.
pub const CLIENT_SCRIPT: &str = "examples/python/simple_controller.py";

/// How long the client may outlive its plant before it is killed.
const CLIENT_GRACE: Duration = Duration::from_secs(10);

/// What the part measured.
pub struct Outside {
    /// Each pair: ctrl-rt's run and the outside client's.
    pub pairs: Vec<(Measured, Measured)>,
    /// Why nothing was measured (no Python with `iceoryx2`).
    pub not_measured: Option<String>,
    /// The interpreter that ran the client.
    pub python: PathBuf,
}

/// The repository root (the bench crate's parent folder).
fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .map_or_else(|| PathBuf::from("."), Path::to_path_buf)
}

/// Whether `python` imports the `iceoryx2` binding.
fn has_iceoryx2(python: &Path) -> bool {
    Command::new(python)
        .args(["-c", "import iceoryx2"])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .is_ok_and(|s| s.success())
}

/// The client for a served run under `prefix`, its output into `log`.
fn spawn_client(python: &Path, prefix: &str, log: &Path) -> Result<Child, ResultsError> {
    let io_err = |source| ResultsError::Write {
        path: log.to_path_buf(),
        source,
    };
    if let Some(dir) = log.parent() {
        std::fs::create_dir_all(dir).map_err(io_err)?;
    }
    let out = std::fs::File::create(log).map_err(io_err)?;
    let err = out.try_clone().map_err(io_err)?;
    Command::new(python)
        .arg(repo_root().join(CLIENT_SCRIPT))
        .args(["--run-prefix", prefix, "--real-time"])
        .stdin(Stdio::null())
        .stdout(out)
        .stderr(err)
        .spawn()
        .map_err(io_err)
}

/// Waits for the client (bounded), killing it past the grace.
fn reap(mut client: Child) {
    let until = Instant::now() + CLIENT_GRACE;
    while Instant::now() < until {
        if client.try_wait().ok().flatten().is_some() {
            return;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let _ = client.kill();
    let _ = client.wait();
}

/// The served run of the outside client under the run prefix `prefix`.
fn served(
    runner: &mut Runner,
    python: &Path,
    prefix: &str,
    runs_dir: &Path,
) -> Result<Measured, ResultsError> {
    let run =
        AmtHilRun::shift(ControllerKind::External).in_mode(Execution::Processes(RunMode::RealTime));
    let client = spawn_client(python, prefix, &runs_dir.join(format!("{prefix}.log")))?;
    let measured = runner.launched_with(&run, |launch| {
        launch.run_prefix = Some(prefix.to_owned());
        launch.plant_overrides.startup_timeout_ms = Some(30_000.0);
    });
    reap(client);
    measured
}

/// Runs the pairs, or says why not (no interpreter with the binding at `python`).
pub fn measure(
    runner: &mut Runner,
    python: &Path,
    runs_dir: &Path,
    quick: bool,
) -> Result<Outside, ResultsError> {
    let mut data = Outside {
        pairs: Vec::new(),
        not_measured: None,
        python: python.to_path_buf(),
    };
    if !has_iceoryx2(python) {
        data.not_measured = Some(format!(
            "not measured: `{}` does not import `iceoryx2` (make the venv with \
             `examples/python/check.sh`, or pass `rt-bench results --python`)",
            python.display()
        ));
        return Ok(data);
    }
    let own =
        AmtHilRun::shift(ControllerKind::Pid).in_mode(Execution::Processes(RunMode::RealTime));
    for k in 0..if quick { 1 } else { PAIRS } {
        let ours = runner.launched(&own)?;
        let prefix = format!("outside-{}-{k}", std::process::id());
        let theirs = served(runner, python, &prefix, runs_dir)?;
        data.pairs.push((ours, theirs));
    }
    Ok(data)
}

fn deadline(m: &Measured) -> Option<&DeadlineSummary> {
    m.report
        .processes
        .as_ref()
        .and_then(|p| p.deadline.as_ref())
}

fn p50_us(m: &Measured, metric: Metric) -> Option<f64> {
    deadline(m)
        .and_then(|d| crate::rt::sweep::metric(d, metric))
        .map(|s| us(s.percentiles.p50_ns))
}

fn median(mut v: Vec<f64>) -> Option<f64> {
    v.sort_by(f64::total_cmp);
    v.get(v.len() / 2).copied()
}

/// The part's Markdown (a paragraph, a table, the median ratio, the commands).
pub fn render(data: &Outside) -> String {
    let mut md = String::from(
        "**An outside controller** (`examples/python/simple_controller.py`: a sequencer and \
         a PD loop per motor in Python over the PyPI `iceoryx2` binding, on a served plant, \
         `amt-hil serve shift-1-2 --mode real-time`) beside `ctrl-rt`'s PID on the same \
         scenario, alternated run by run on this machine. Turnaround is the plant's: from \
         its state's publication to its receipt of the answer; compute is what each \
         controller reports of its own step.\n\n",
    );
    let own =
        AmtHilRun::shift(ControllerKind::Pid).in_mode(Execution::Processes(RunMode::RealTime));
    let served =
        AmtHilRun::shift(ControllerKind::External).in_mode(Execution::Processes(RunMode::RealTime));
    let commands = [
        own.command_line(),
        format!(
            "{} --run-prefix P & {} {CLIENT_SCRIPT} --run-prefix P --real-time",
            served.command_line(),
            data.python.display()
        ),
    ];
    if let Some(why) = &data.not_measured {
        md.push_str(why);
        md.push_str("\n\n");
        md.push_str(&reproduce(&commands));
        return md;
    }
    let mut t = Table::new(&[
        "run",
        "controller",
        "missed / deadlines",
        "turnaround p50 / p99 / max (µs)",
        "compute p50 (µs)",
        "shift completed",
        "exit",
    ]);
    let mut ratios = Vec::new();
    for (k, (ours, theirs)) in data.pairs.iter().enumerate() {
        for (name, m) in [("ctrl-rt PID", ours), ("Python (outside)", theirs)] {
            let d = deadline(m);
            let cell = |f: &dyn Fn(&DeadlineSummary) -> String| d.map_or_else(|| "–".to_owned(), f);
            let exit = m.report.processes.as_ref().map_or_else(
                || "–".to_owned(),
                |p| format!("{} {}", p.exit.code, p.exit.name),
            );
            t.row(vec![
                (k + 1).to_string(),
                name.to_owned(),
                cell(&|d| format!("{} / {}", d.misses, d.deadlines)),
                cell(&|d| {
                    crate::rt::sweep::metric(d, Metric::Turnaround).map_or_else(
                        || "–".to_owned(),
                        |s| {
                            let p = &s.percentiles;
                            [p.p50_ns, p.p99_ns, p.max_ns]
                                .map(|ns| fixed(us(ns), 1))
                                .join(" / ")
                        },
                    )
                }),
                p50_us(m, Metric::Compute).map_or_else(|| "–".to_owned(), |v| fixed(v, 1)),
                m.report
                    .shift
                    .as_ref()
                    .map_or("no shift", |s| if s.completed { "yes" } else { "no" })
                    .to_owned(),
                exit,
            ]);
        }
        if let (Some(a), Some(b)) = (
            p50_us(ours, Metric::Turnaround),
            p50_us(theirs, Metric::Turnaround),
        ) && a > 0.0
        {
            ratios.push(b / a);
        }
    }
    md.push_str(&t.render());
    if let Some(r) = median(ratios) {
        md.push_str(&format!(
            "\nMedian over the pairs of the outside client's turnaround p50 over ctrl-rt's: \
             {}×.\n\n",
            fixed(r, 1)
        ));
    }
    md.push_str(&reproduce(&commands));
    md
}
