//! `amt-hil campaign`: many scenarios, each with each controller, run unattended and
//! judged by their verdicts; one folder per case, and `campaign.json`, `campaign.md` and
//! `junit.xml` for the whole (docs/scenarios.md).
//!
//! In-process and lock-step cases run on `--jobs` workers at once (they are deterministic,
//! so sharing the machine changes only how long they take); real-time cases afterwards, one
//! at a time, so they do not disturb each other's deadlines. Ctrl-C lets the running cases
//! end (a two-process case is stopped) and writes the campaign report of what ran.

use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

use clap::Parser;
use ctrl_rt::ControllerKind;
use hil_rt::process::ExitCode;
use hil_rt::{RunMode, ShutdownFlag};
use serde::{Deserialize, Serialize};

use crate::Execution;
use crate::cli::{Cli, execute};
use crate::scenario::{Scenario, ScenarioError};
use crate::verdict::VerdictResult;

mod merge;
mod output;

pub use merge::{MERGE_COMMAND, MergeCli, merge};
pub use output::{CampaignReport, CaseSummary, Distribution, Machine, distribution_table};

/// The first argument that runs a campaign: `amt-hil campaign ARGS`.
pub const CAMPAIGN_COMMAND: &str = "campaign";

/// Runs many scenarios with each controller and judges every run by its verdicts.
#[derive(Debug, Parser)]
#[command(name = "amt-hil campaign", version)]
pub struct CampaignCli {
    /// Scenario files, and folders searched for `*.toml` (recursively).
    #[arg(default_value = "scenarios")]
    pub paths: Vec<PathBuf>,
    /// The controllers every scenario runs with.
    #[arg(long, value_enum, value_delimiter = ',', default_value = "pid,mpc")]
    pub controller: Vec<ControllerKind>,
    /// Run every case in this mode [default: each scenario's `run.mode`, else in-process].
    #[arg(long, value_enum)]
    pub mode: Option<Execution>,
    /// Cases run at once (in-process and lock-step) [default: the machine's cores].
    #[arg(long)]
    pub jobs: Option<usize>,
    /// The campaign folder.
    #[arg(long, default_value = "out/campaign")]
    pub out: PathBuf,
    /// Only the scenarios whose name contains this.
    #[arg(long)]
    pub filter: Option<String>,
    /// Override a configuration key in every case (`DOC.KEY=VALUE`, as for a run).
    #[arg(long = "set", value_name = "DOC.KEY=VALUE")]
    pub sets: Vec<String>,
    /// Run only the I-th of N deterministic slices of the case list (0-based: `0/4` ..
    /// `3/4`); `amt-hil campaign merge` joins the slices' folders into one report.
    #[arg(long, value_name = "I/N")]
    pub shard: Option<Shard>,
    /// Draws of each scenario's spreads (`[[vary]]` with `range` or `spread`): seeds 0 to
    /// K-1, the same draw for every controller. Scenarios without a spread run once.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..))]
    pub seeds: u64,
}

/// One of N deterministic slices of a campaign's case list: case `k` (scenarios in file
/// order, each with the controllers in the order given) belongs to slice `k mod N`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Shard {
    /// This slice, 0-based.
    pub index: usize,
    /// How many slices.
    pub count: usize,
}

impl Shard {
    /// Whether case `k` of the full list is in this slice.
    pub fn holds(self, k: usize) -> bool {
        k % self.count == self.index
    }
}

impl std::str::FromStr for Shard {
    type Err = String;

    fn from_str(text: &str) -> Result<Self, Self::Err> {
        let parsed = text
            .split_once('/')
            .and_then(|(i, n)| Some((i.trim().parse().ok()?, n.trim().parse().ok()?)));
        match parsed {
            Some((index, count)) if count > 0 && index < count => Ok(Self { index, count }),
            _ => Err(format!("`{text}`: expected I/N with 0 <= I < N (e.g. 0/4)")),
        }
    }
}

/// Why a campaign could not start.
#[derive(Debug, thiserror::Error)]
pub enum CampaignError {
    /// A path is neither a scenario file nor a folder, or a folder cannot be read.
    #[error("{}: {reason}", path.display())]
    Path {
        /// The path.
        path: PathBuf,
        /// What is wrong with it.
        reason: String,
    },
    /// A scenario file is invalid (the error names the file and key).
    #[error(transparent)]
    Scenario(#[from] ScenarioError),
    /// Two files give the same scenario name: case names would collide.
    #[error("scenario `{name}` is given by both {} and {}", first.display(), second.display())]
    DuplicateName {
        /// The name.
        name: String,
        /// One file.
        first: PathBuf,
        /// The other.
        second: PathBuf,
    },
    /// Nothing to run.
    #[error("no scenario to run (paths {paths}{filter})")]
    Empty {
        /// The paths searched.
        paths: String,
        /// The filter, if any.
        filter: String,
    },
    /// An output could not be written.
    #[error("{what}: {source}")]
    Write {
        /// What was being written.
        what: String,
        /// The OS error.
        source: std::io::Error,
    },
    /// The signal handlers could not be installed.
    #[error("installing signal handlers: {0}")]
    Signal(#[from] hil_rt::shutdown::SignalError),
}

/// One run of a campaign: a scenario with a controller.
#[derive(Clone, Debug)]
pub struct Case {
    /// Its place in the whole campaign's case list (the same in every shard).
    pub index: usize,
    /// `scenario/controller`, then `/label` for a varied case.
    pub id: String,
    /// What is varied in this case (`seed=3`, `mass_kg=1950`), empty when nothing is.
    pub label: String,
    /// The seed of its draw, when the scenario has spreads.
    pub seed: Option<u64>,
    /// The varied values, as `--set` overrides (before the campaign's own `--set`).
    pub overrides: Vec<amt_core::config::SetOverride>,
    /// The scenario.
    pub scenario: Scenario,
    /// Its file (what the case's command line names).
    pub file: PathBuf,
    /// The controller.
    pub controller: ControllerKind,
    /// How it runs.
    pub mode: Execution,
    /// Its folder.
    pub out: PathBuf,
}

/// How a case ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CaseStatus {
    /// Every verdict held.
    Passed,
    /// A verdict did not hold.
    Failed,
    /// The case could not run (the message says why).
    Error,
    /// Not run: the campaign was interrupted first.
    NotRun,
}

/// What one case produced.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CaseResult {
    /// Its place in the whole campaign's case list.
    pub index: usize,
    /// `scenario/controller`, then `/label` for a varied case.
    pub id: String,
    /// What is varied in this case (`seed=3,cone_friction=0.08`); empty when nothing is.
    #[serde(default, skip_serializing_if = "String::is_empty")]
    pub label: String,
    /// The varied values, as the `--set` arguments the case ran with.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub overrides: Vec<String>,
    /// The longest shift of the run, s (the plant's `shift_quality.shifts[*].duration_s`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub shift_time_s: Option<f64>,
    /// The largest clutch-engage jerk of the run, m/s^3.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub engage_jerk_mps3: Option<f64>,
    /// Scenario name.
    pub scenario: String,
    /// Controller name.
    pub controller: String,
    /// Execution (`in-process`, `lock-step`, `real-time`).
    pub mode: String,
    /// The case's folder (report.json, trajectory.csv).
    pub out: PathBuf,
    /// How it ended.
    pub status: CaseStatus,
    /// How the run ended (exit code name), if it ran.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub run_exit: Option<String>,
    /// Every verdict check.
    pub verdicts: Vec<VerdictResult>,
    /// SHA-256 of the case's trajectory (the same files give the same hash).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub trajectory_sha256: Option<String>,
    /// Wall time of the case, s.
    pub wall_s: f64,
    /// Why the case could not run.
    #[serde(default, skip_serializing_if = "String::is_empty")]
    pub error: String,
}

/// The scenario files under `paths` (folders searched recursively for `*.toml`), sorted,
/// read and checked; a name given twice is refused.
pub fn load_scenarios(
    paths: &[PathBuf],
    filter: Option<&str>,
) -> Result<Vec<(PathBuf, Scenario)>, CampaignError> {
    let mut files = Vec::new();
    for path in paths {
        if path.is_dir() {
            collect_toml(path, &mut files)?;
        } else if path.is_file() {
            files.push(path.clone());
        } else {
            return Err(CampaignError::Path {
                path: path.clone(),
                reason: "no such scenario file or folder".to_owned(),
            });
        }
    }
    files.sort();
    files.dedup();
    let mut scenarios: Vec<(PathBuf, Scenario)> = Vec::new();
    for file in files {
        let scenario = Scenario::from_file(&file)?;
        if let Some((first, _)) = scenarios.iter().find(|(_, s)| s.name == scenario.name) {
            return Err(CampaignError::DuplicateName {
                name: scenario.name,
                first: first.clone(),
                second: file,
            });
        }
        if filter.is_none_or(|f| scenario.name.contains(f)) {
            scenarios.push((file, scenario));
        }
    }
    Ok(scenarios)
}

fn collect_toml(dir: &Path, files: &mut Vec<PathBuf>) -> Result<(), CampaignError> {
    let entries = std::fs::read_dir(dir).map_err(|e| CampaignError::Path {
        path: dir.to_path_buf(),
        reason: e.to_string(),
    })?;
    for entry in entries.flatten() {
        let path = entry.path();
        if path.is_dir() {
            collect_toml(&path, files)?;
        } else if path.extension().is_some_and(|e| e == "toml") {
            files.push(path);
        }
    }
    Ok(())
}

/// The cases of a campaign: every scenario (in file order), every point of its sweeps,
/// every seed of its spreads (`--seeds`; once without spreads), every controller.
pub fn cases(cli: &CampaignCli, scenarios: &[(PathBuf, Scenario)]) -> Vec<Case> {
    use crate::scenario::vary::{draw, sweep_points};
    let mut cases = Vec::new();
    for (file, scenario) in scenarios {
        let drawn = scenario.varies.iter().any(crate::scenario::Vary::is_drawn);
        let seeds: Vec<Option<u64>> = if drawn {
            (0..cli.seeds).map(Some).collect()
        } else {
            vec![None]
        };
        let mode = cli
            .mode
            .or(scenario.defaults.mode)
            .unwrap_or(Execution::InProcess);
        for point in sweep_points(&scenario.varies) {
            for &seed in &seeds {
                let mut overrides = point.clone();
                if let Some(seed) = seed {
                    overrides.extend(draw(&scenario.name, seed, &scenario.varies));
                }
                let label = case_label(&point, seed, scenario);
                for &controller in &cli.controller {
                    let suffix = if label.is_empty() {
                        String::new()
                    } else {
                        format!("-{}", label.replace([',', '='], "-"))
                    };
                    cases.push(Case {
                        index: cases.len(),
                        id: if label.is_empty() {
                            format!("{}/{}", scenario.name, controller.name())
                        } else {
                            format!("{}/{}/{label}", scenario.name, controller.name())
                        },
                        label: label.clone(),
                        seed,
                        overrides: overrides.clone(),
                        scenario: scenario.clone(),
                        file: file.clone(),
                        controller,
                        mode,
                        out: cli.out.join("cases").join(format!(
                            "{}-{}{suffix}",
                            scenario.name,
                            controller.name()
                        )),
                    });
                }
            }
        }
    }
    cases
}

/// `seed=3,mass_kg=1950`: the seed and each swept key's short name and value.
fn case_label(
    point: &[amt_core::config::SetOverride],
    seed: Option<u64>,
    scenario: &Scenario,
) -> String {
    let mut parts: Vec<String> = seed.map(|s| format!("seed={s}")).into_iter().collect();
    for set in point {
        let short = scenario
            .varies
            .iter()
            .find(|v| v.document == set.document && v.key == set.key)
            .map_or(set.key.as_str(), crate::scenario::Vary::short_name);
        parts.push(format!("{short}={}", set.value));
    }
    parts.join(",")
}

/// The command line of one case, as a user would type it to run it alone.
pub fn case_args(case: &Case, sets: &[String]) -> Vec<String> {
    let mut args = vec![
        "amt-hil".to_owned(),
        case.file.display().to_string(),
        "--controller".to_owned(),
        case.controller.name().to_owned(),
        "--mode".to_owned(),
        case.mode.name().to_owned(),
        "--out".to_owned(),
        case.out.display().to_string(),
    ];
    for set in case.overrides.iter().map(|o| &o.arg).chain(sets) {
        args.push("--set".to_owned());
        args.push(set.clone());
    }
    args
}

/// Runs one case and judges it.
fn run_case(case: &Case, sets: &[String], shutdown: &ShutdownFlag) -> CaseResult {
    let started = Instant::now();
    let mut result = not_run(case);
    result.status = CaseStatus::Error;
    let executed = Cli::try_parse_from(case_args(case, sets))
        .map_err(|e| e.to_string())
        .and_then(|cli| execute(&cli, shutdown, false).map_err(|e| e.to_string()));
    match executed {
        Ok(done) => {
            result.status = if done.verdicts_passed {
                CaseStatus::Passed
            } else {
                CaseStatus::Failed
            };
            result.run_exit = Some(done.run_exit.name().to_owned());
            result.verdicts = done.report.verdicts.map(|v| v.results).unwrap_or_default();
            if let Some(q) = &done.report.shift_quality {
                let max = |f: fn(&plant_rt::quality::ShiftQuality) -> f64| {
                    q.shifts.iter().map(f).reduce(f64::max)
                };
                result.shift_time_s = max(|s| s.duration_s);
                result.engage_jerk_mps3 = max(|s| s.clutch_engage_peak_jerk_mps3);
            }
            result.trajectory_sha256 = Some(done.report.trajectory_sha256);
        }
        Err(e) => result.error = e,
    }
    result.wall_s = started.elapsed().as_secs_f64();
    result
}

/// What the workers share: the next case to take, the results, the progress line.
struct Shared<'a> {
    cases: &'a [Case],
    next: AtomicUsize,
    results: Mutex<Vec<Option<CaseResult>>>,
    progress: indicatif::ProgressBar,
    sets: &'a [String],
    shutdown: &'a ShutdownFlag,
}

impl Shared<'_> {
    /// Takes cases until none is left or a stop was requested.
    fn work(&self, which: &[usize]) {
        loop {
            let k = self.next.fetch_add(1, Ordering::Relaxed);
            let Some(&index) = which.get(k) else { return };
            if self.shutdown.is_raised() {
                return;
            }
            let Some(case) = self.cases.get(index) else {
                return;
            };
            let result = run_case(case, self.sets, self.shutdown);
            let line = output::progress_line(&result);
            // A hidden bar (no terminal) prints nothing: the log still gets every case.
            if self.progress.is_hidden() {
                eprintln!("{line}");
            } else {
                self.progress.println(line);
            }
            self.progress.inc(1);
            if let Ok(mut results) = self.results.lock()
                && let Some(slot) = results.get_mut(index)
            {
                *slot = Some(result);
            }
        }
    }
}

/// Runs the cases: in-process and lock-step on `jobs` workers, then real-time one at a
/// time. A case not run (Ctrl-C) is reported as such.
pub fn run_cases(
    cases: &[Case],
    sets: &[String],
    jobs: usize,
    shutdown: &ShutdownFlag,
) -> Vec<CaseResult> {
    let progress = indicatif::ProgressBar::new(cases.len() as u64);
    progress.set_style(
        indicatif::ProgressStyle::with_template(
            "{bar:30} {pos}/{len} cases  {elapsed} elapsed, ~{eta} left",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let shared = Shared {
        cases,
        next: AtomicUsize::new(0),
        results: Mutex::new(vec![None; cases.len()]),
        progress,
        sets,
        shutdown,
    };
    let (real_time, parallel): (Vec<usize>, Vec<usize>) =
        (0..cases.len()).partition(|&i| cases[i].mode == Execution::Processes(RunMode::RealTime));
    std::thread::scope(|scope| {
        for _ in 0..jobs.max(1).min(parallel.len().max(1)) {
            scope.spawn(|| shared.work(&parallel));
        }
    });
    shared.next.store(0, Ordering::Relaxed);
    shared.work(&real_time);
    shared.progress.finish_and_clear();
    let results = shared.results.into_inner().unwrap_or_default();
    results
        .into_iter()
        .zip(cases)
        .map(|(result, case)| result.unwrap_or_else(|| not_run(case)))
        .collect()
}

/// The result of a case before (or without) its run: nothing measured, `not_run`.
fn not_run(case: &Case) -> CaseResult {
    CaseResult {
        index: case.index,
        id: case.id.clone(),
        label: case.label.clone(),
        overrides: case.overrides.iter().map(|o| o.arg.clone()).collect(),
        shift_time_s: None,
        engage_jerk_mps3: None,
        scenario: case.scenario.name.clone(),
        controller: case.controller.name().to_owned(),
        mode: case.mode.name().to_owned(),
        out: case.out.clone(),
        status: CaseStatus::NotRun,
        run_exit: None,
        verdicts: Vec::new(),
        trajectory_sha256: None,
        wall_s: 0.0,
        error: String::new(),
    }
}

/// Parses `amt-hil campaign ARGS` (program name first), runs the campaign, writes its
/// outputs and returns the exit code: 0 when every case passed, 12 (`verdict_failed`)
/// otherwise, 130 when interrupted, 2 for a bad scenario file or flag.
pub fn main_with_args(args: Vec<std::ffi::OsString>) -> ExitCode {
    if args.get(1).is_some_and(|a| a == MERGE_COMMAND) {
        return merge::main_with_args(args);
    }
    let cli = match CampaignCli::try_parse_from(args) {
        Ok(cli) => cli,
        Err(e) => return crate::cli::clap_exit(&e),
    };
    match run(&cli) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e}");
            match e {
                CampaignError::Write { .. } | CampaignError::Signal(_) => ExitCode::Error,
                _ => ExitCode::Config,
            }
        }
    }
}

/// Runs a parsed campaign.
pub fn run(cli: &CampaignCli) -> Result<ExitCode, CampaignError> {
    let scenarios = load_scenarios(&cli.paths, cli.filter.as_deref())?;
    let all = cases(cli, &scenarios);
    let total_cases = all.len();
    let cases: Vec<Case> = all
        .into_iter()
        .filter(|c| cli.shard.is_none_or(|s| s.holds(c.index)))
        .collect();
    if cases.is_empty() {
        return Err(CampaignError::Empty {
            paths: cli
                .paths
                .iter()
                .map(|p| p.display().to_string())
                .collect::<Vec<_>>()
                .join(", "),
            filter: cli
                .filter
                .as_ref()
                .map(|f| format!(", filter `{f}`"))
                .unwrap_or_default(),
        });
    }
    let shutdown = ShutdownFlag::from_signals()?;
    let jobs = cli.jobs.unwrap_or_else(|| {
        std::thread::available_parallelism().map_or(1, std::num::NonZeroUsize::get)
    });
    std::fs::create_dir_all(&cli.out).map_err(|source| CampaignError::Write {
        what: format!("creating {}", cli.out.display()),
        source,
    })?;
    let shard = cli
        .shard
        .map(|s| {
            format!(
                " (shard {}/{}: {} of {total_cases})",
                s.index,
                s.count,
                cases.len()
            )
        })
        .unwrap_or_default();
    eprintln!(
        "campaign: {} scenarios x {} controllers = {} cases{shard}, {jobs} at once, into {}",
        scenarios.len(),
        cli.controller.len(),
        total_cases,
        cli.out.display()
    );
    let started = Instant::now();
    let results = run_cases(&cases, &cli.sets, jobs, &shutdown);
    let mut report = CampaignReport::new(
        &scenarios,
        &cli.sets,
        results,
        jobs,
        started.elapsed().as_secs_f64(),
        shutdown.is_raised(),
    );
    report.shard = cli.shard;
    report.total_cases = total_cases;
    let written = output::write_all(&report, &cli.out)?;
    print!("{}", output::summary_text(&report));
    for path in written {
        println!("wrote {}", path.display());
    }
    Ok(report.exit_code())
}
