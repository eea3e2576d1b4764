//! The campaign's outputs: `campaign.json` (everything, for tools), `campaign.md` (the
//! verdict table for a person: failures first, pass rate per scenario and controller) and
//! `junit.xml` (one testsuite per scenario, one testcase per case, for a CI server).

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Duration;

use hil_rt::process::ExitCode;
use serde::{Deserialize, Serialize};

use super::{CampaignError, CaseResult, CaseStatus};
use crate::report::{failure_text, short_number};
use crate::scenario::Scenario;

/// The machine a campaign ran on.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Machine {
    /// Host name.
    pub hostname: String,
    /// Logical CPUs.
    pub cpus: usize,
    /// Kernel release (`uname -r`).
    pub kernel: String,
}

impl Machine {
    /// This machine.
    pub fn this() -> Self {
        let read = |path: &str| {
            std::fs::read_to_string(path)
                .map(|s| s.trim().to_owned())
                .unwrap_or_default()
        };
        Self {
            hostname: read("/proc/sys/kernel/hostname"),
            cpus: std::thread::available_parallelism().map_or(1, std::num::NonZeroUsize::get),
            kernel: read("/proc/sys/kernel/osrelease"),
        }
    }
}

/// A scenario as the campaign read it.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct ScenarioEntry {
    /// Its name.
    pub name: String,
    /// Its file.
    pub file: PathBuf,
    /// SHA-256 of the file's text.
    pub sha256: String,
    /// What it rehearses.
    pub description: String,
}

/// A configuration document a campaign's cases start from.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct ConfigEntry {
    /// The document's name (as in `--set`).
    pub document: String,
    /// SHA-256 of its text.
    pub sha256: String,
}

impl ConfigEntry {
    /// The embedded default of every document, in the README's order.
    pub fn embedded() -> Vec<Self> {
        use amt_core::config::{Document, documents};
        let texts = [
            (documents::PLANT, plant_rt::PlantParams::DEFAULT_TOML),
            (documents::PLANT_NODE, plant_rt::node::DEFAULT_NODE_TOML),
            (documents::CTRL, ctrl_rt::CtrlConfig::DEFAULT_TOML),
            (documents::MPC, amt_mpc::MpcConfig::DEFAULT_TOML),
            (documents::CTRL_NODE, ctrl_rt::node::DEFAULT_NODE_TOML),
            (documents::CAN, can_bridge::node::DEFAULT_CAN_TOML),
        ];
        texts
            .into_iter()
            .map(|(document, text)| Self {
                document: document.to_owned(),
                sha256: crate::scenario::sha256_hex(text),
            })
            .collect()
    }
}

/// Case counts.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct CaseSummary {
    /// Cases.
    pub cases: usize,
    /// Cases whose every verdict held.
    pub passed: usize,
    /// Cases with a failed verdict.
    pub failed: usize,
    /// Cases that could not run.
    pub errors: usize,
    /// Cases not run (interrupted).
    pub not_run: usize,
}

impl CaseSummary {
    /// The counts of these results.
    pub fn of<'a>(results: impl IntoIterator<Item = &'a CaseResult>) -> Self {
        let mut s = Self::default();
        for r in results {
            s.cases += 1;
            match r.status {
                CaseStatus::Passed => s.passed += 1,
                CaseStatus::Failed => s.failed += 1,
                CaseStatus::Error => s.errors += 1,
                CaseStatus::NotRun => s.not_run += 1,
            }
        }
        s
    }
}

/// `campaign.json`.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct CampaignReport {
    /// The amt-hil version that ran it.
    pub version: String,
    /// The git commit of the working directory's checkout, when there is one.
    pub commit: Option<String>,
    /// Where it ran.
    pub machine: Machine,
    /// Cases run at once.
    pub jobs: usize,
    /// Wall time, s.
    pub wall_s: f64,
    /// Whether Ctrl-C ended it early (the cases not run are listed as such).
    pub interrupted: bool,
    /// The slice this report holds (`--shard I/N`); absent for a whole campaign.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub shard: Option<super::Shard>,
    /// Cases of the whole campaign (all shards together).
    pub total_cases: usize,
    /// The counts.
    pub summary: CaseSummary,
    /// The scenarios, with their files' hashes.
    pub scenarios: Vec<ScenarioEntry>,
    /// The campaign's own `--set` overrides, in order (each case applies them after its
    /// scenario's).
    #[serde(default)]
    pub sets: Vec<String>,
    /// The configuration documents every case starts from (the embedded defaults), with
    /// their texts' hashes: with the scenario files' hashes, the `sets` and a case's seed,
    /// what makes the case.
    #[serde(default)]
    pub configs: Vec<ConfigEntry>,
    /// Per scenario and controller with more than one case (sweeps, seeds): pass rate and
    /// the spread of shift time and engagement jerk.
    pub distributions: Vec<Distribution>,
    /// Every case, in scenario and controller order.
    pub cases: Vec<CaseResult>,
}

impl CampaignReport {
    /// The report of a campaign's results.
    pub fn new(
        scenarios: &[(PathBuf, Scenario)],
        sets: &[String],
        cases: Vec<CaseResult>,
        jobs: usize,
        wall_s: f64,
        interrupted: bool,
    ) -> Self {
        Self {
            version: env!("CARGO_PKG_VERSION").to_owned(),
            commit: git_commit(),
            machine: Machine::this(),
            jobs,
            wall_s,
            interrupted,
            shard: None,
            total_cases: cases.len(),
            summary: CaseSummary::of(&cases),
            sets: sets.to_vec(),
            configs: ConfigEntry::embedded(),
            scenarios: scenarios
                .iter()
                .map(|(file, s)| ScenarioEntry {
                    name: s.name.clone(),
                    file: file.clone(),
                    sha256: s.text_sha256.clone(),
                    description: s.description.clone(),
                })
                .collect(),
            distributions: distributions(&cases),
            cases,
        }
    }

    /// 0 when every case passed; 130 when interrupted; else 12 (`verdict_failed`).
    pub fn exit_code(&self) -> ExitCode {
        if self.interrupted {
            ExitCode::Interrupted
        } else if self.summary.passed == self.summary.cases {
            ExitCode::Success
        } else {
            ExitCode::VerdictFailed
        }
    }
}

/// One scenario's cases with one controller, over its sweeps and seeds.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Distribution {
    /// Scenario name.
    pub scenario: String,
    /// Controller name.
    pub controller: String,
    /// Cases that ran.
    pub cases: usize,
    /// Cases whose every verdict held.
    pub passed: usize,
    /// Median of the cases' longest shift, s.
    pub shift_time_p50_s: Option<f64>,
    /// 95th percentile of the cases' longest shift, s (nearest rank).
    pub shift_time_p95_s: Option<f64>,
    /// 95th percentile of the cases' largest clutch-engage jerk, m/s^3.
    pub engage_jerk_p95_mps3: Option<f64>,
}

/// Nearest-rank percentile `p` (0..=100) of `values`.
fn percentile(mut values: Vec<f64>, p: f64) -> Option<f64> {
    values.retain(|v| v.is_finite());
    values.sort_by(f64::total_cmp);
    let rank = ((p / 100.0) * values.len() as f64).ceil() as usize;
    values.get(rank.clamp(1, values.len().max(1)) - 1).copied()
}

/// The distributions of every scenario and controller with more than one case that ran.
pub fn distributions(cases: &[CaseResult]) -> Vec<Distribution> {
    let mut groups: Vec<(&str, &str)> = Vec::new();
    for c in cases {
        if !groups.contains(&(c.scenario.as_str(), c.controller.as_str())) {
            groups.push((&c.scenario, &c.controller));
        }
    }
    groups
        .into_iter()
        .filter_map(|(scenario, controller)| {
            let of: Vec<&CaseResult> = cases
                .iter()
                .filter(|c| c.scenario == scenario && c.controller == controller)
                .filter(|c| !matches!(c.status, CaseStatus::NotRun))
                .collect();
            (of.len() > 1).then(|| {
                let times: Vec<f64> = of.iter().filter_map(|c| c.shift_time_s).collect();
                let jerks: Vec<f64> = of.iter().filter_map(|c| c.engage_jerk_mps3).collect();
                Distribution {
                    scenario: scenario.to_owned(),
                    controller: controller.to_owned(),
                    cases: of.len(),
                    passed: of.iter().filter(|c| c.status == CaseStatus::Passed).count(),
                    shift_time_p50_s: percentile(times.clone(), 50.0),
                    shift_time_p95_s: percentile(times, 95.0),
                    engage_jerk_p95_mps3: percentile(jerks, 95.0),
                }
            })
        })
        .collect()
}

/// The checkout's commit (`git rev-parse HEAD`), if the working directory is in one.
fn git_commit() -> Option<String> {
    let out = std::process::Command::new("git")
        .args(["rev-parse", "HEAD"])
        .stderr(std::process::Stdio::null())
        .output()
        .ok()?;
    out.status
        .success()
        .then(|| String::from_utf8_lossy(&out.stdout).trim().to_owned())
}

/// The line printed as each case ends.
pub fn progress_line(r: &CaseResult) -> String {
    let status = match r.status {
        CaseStatus::Passed => "pass",
        CaseStatus::Failed => "FAIL",
        CaseStatus::Error => "ERROR",
        CaseStatus::NotRun => "not run",
    };
    let mut line = format!("{status:>5}  {:<40} {:>7.1} s", r.id, r.wall_s);
    if let Some(first) = r.verdicts.iter().find(|v| !v.passed) {
        let _ = write!(line, "  {}", failure_text(first));
    }
    if !r.error.is_empty() {
        let _ = write!(line, "  {}", r.error.lines().next().unwrap_or_default());
    }
    line
}

/// The lines printed at the end.
pub fn summary_text(report: &CampaignReport) -> String {
    let s = &report.summary;
    format!(
        "CAMPAIGN {}  {} cases: {} passed, {} failed, {} errors, {} not run ({:.0} s)\n",
        if report.exit_code() == ExitCode::Success {
            "pass"
        } else {
            "FAIL"
        },
        s.cases,
        s.passed,
        s.failed,
        s.errors,
        s.not_run,
        report.wall_s
    )
}

/// Writes `campaign.json`, `campaign.md` and `junit.xml` into `dir`; returns their paths.
pub fn write_all(report: &CampaignReport, dir: &Path) -> Result<Vec<PathBuf>, CampaignError> {
    let write = |name: &str, text: String| {
        let path = dir.join(name);
        std::fs::write(&path, text)
            .map(|()| path.clone())
            .map_err(|source| CampaignError::Write {
                what: format!("writing {}", path.display()),
                source,
            })
    };
    let json = serde_json::to_string_pretty(report).map_err(|e| CampaignError::Write {
        what: "serializing campaign.json".to_owned(),
        source: std::io::Error::other(e),
    })?;
    Ok(vec![
        write("campaign.json", json + "\n")?,
        write("campaign.md", markdown(report))?,
        write("junit.xml", junit(report)?)?,
    ])
}

/// `campaign.md`.
pub fn markdown(report: &CampaignReport) -> String {
    let s = &report.summary;
    let mut md = format!(
        "# Campaign: {} of {} cases passed\n\n{} failed, {} errors, {} not run; {:.0} s on {} \
         ({} CPUs, {} at once), amt-hil {}{}{}.\n\n",
        s.passed,
        s.cases,
        s.failed,
        s.errors,
        s.not_run,
        report.wall_s,
        report.machine.hostname,
        report.machine.cpus,
        report.jobs,
        report.version,
        report
            .commit
            .as_ref()
            .map(|c| format!(", commit {c}"))
            .unwrap_or_default(),
        if report.interrupted {
            "; INTERRUPTED: partial"
        } else {
            ""
        },
    );
    let failing: Vec<&CaseResult> = report
        .cases
        .iter()
        .filter(|c| matches!(c.status, CaseStatus::Failed | CaseStatus::Error))
        .collect();
    if !failing.is_empty() {
        md.push_str("## Failures\n\n| case | check | element | measured | at (s) | why |\n|---|---|---|---|---|---|\n");
        for case in failing {
            failure_rows(&mut md, case);
        }
        md.push('\n');
    }
    pass_rates(&mut md, report);
    if !report.distributions.is_empty() {
        md.push_str("\n## Distributions over sweeps and seeds\n\n");
        distribution_table(&mut md, &report.distributions);
    }
    md.push_str("\n## Every case\n\n| case | mode | status | run ended | checks held | wall (s) | trajectory |\n|---|---|---|---|---|---|---|\n");
    for c in &report.cases {
        let held = c.verdicts.iter().filter(|v| v.passed).count();
        let _ = writeln!(
            md,
            "| {} | {} | {} | {} | {held}/{} | {:.1} | `{}` |",
            c.id,
            c.mode,
            status_word(c.status),
            c.run_exit.as_deref().unwrap_or("-"),
            c.verdicts.len(),
            c.wall_s,
            c.trajectory_sha256
                .as_deref()
                .map_or("-", |h| &h[..h.len().min(12)]),
        );
    }
    md
}

/// The distributions table (nothing when no scenario has more than one case).
pub fn distribution_table(md: &mut String, distributions: &[Distribution]) {
    if distributions.is_empty() {
        return;
    }
    let ms = |v: Option<f64>| v.map_or_else(|| "-".to_owned(), |s| format!("{:.3}", s));
    md.push_str("| scenario | controller | cases | passed | shift time p50 / p95 (s) | engage jerk p95 (m/s³) |\n|---|---|---|---|---|---|\n");
    for d in distributions {
        let _ = writeln!(
            md,
            "| {} | {} | {} | {} ({:.0} %) | {} / {} | {} |",
            d.scenario,
            d.controller,
            d.cases,
            d.passed,
            100.0 * d.passed as f64 / d.cases.max(1) as f64,
            ms(d.shift_time_p50_s),
            ms(d.shift_time_p95_s),
            d.engage_jerk_p95_mps3
                .map_or_else(|| "-".to_owned(), |j| format!("{j:.2}")),
        );
    }
}

fn status_word(status: CaseStatus) -> &'static str {
    match status {
        CaseStatus::Passed => "pass",
        CaseStatus::Failed => "**FAIL**",
        CaseStatus::Error => "**ERROR**",
        CaseStatus::NotRun => "not run",
    }
}

fn failure_rows(md: &mut String, case: &CaseResult) {
    let cell = |s: &str| s.replace('|', "\\|");
    if case.status == CaseStatus::Error {
        let _ = writeln!(
            md,
            "| {} | could not run | | | | {} |",
            case.id,
            cell(&case.error)
        );
        return;
    }
    for v in case.verdicts.iter().filter(|v| !v.passed) {
        let _ = writeln!(
            md,
            "| {} | `{}` | {} | {} | {} | {} |",
            case.id,
            cell(&v.check),
            v.element.as_deref().unwrap_or(""),
            cell(&v.measured.as_deref().map(short_number).unwrap_or_default()),
            v.at_s.map(|t| format!("{t:.3}")).unwrap_or_default(),
            cell(&v.message),
        );
    }
}

/// The pass-rate table: one row per scenario, one column per controller.
fn pass_rates(md: &mut String, report: &CampaignReport) {
    // In the order the campaign ran them (`--controller pid,mpc`).
    let mut controllers: Vec<&str> = Vec::new();
    for case in &report.cases {
        if !controllers.contains(&case.controller.as_str()) {
            controllers.push(&case.controller);
        }
    }
    let _ = writeln!(
        md,
        "## Pass rate per scenario\n\n| scenario | {} |",
        controllers.join(" | ")
    );
    let _ = writeln!(md, "|---|{}", "---|".repeat(controllers.len()));
    for scenario in &report.scenarios {
        let mut row = format!("| {} |", scenario.name);
        for controller in &controllers {
            let of: Vec<&CaseResult> = report
                .cases
                .iter()
                .filter(|c| c.scenario == scenario.name && c.controller == *controller)
                .collect();
            let s = CaseSummary::of(of.iter().copied());
            let _ = write!(row, " {}/{} |", s.passed, s.cases);
        }
        let _ = writeln!(md, "{row}");
    }
    let mut total = String::from("| **all** |");
    for controller in &controllers {
        let s = CaseSummary::of(report.cases.iter().filter(|c| c.controller == *controller));
        let _ = write!(total, " {}/{} |", s.passed, s.cases);
    }
    let _ = writeln!(md, "{total}");
}

/// `junit.xml`: one testsuite per scenario, one testcase per case (named by its
/// controller, class `amt-hil.<scenario>`); a failed verdict is a failure whose message is
/// the first failing check, an unrunnable case an error, a case not run skipped.
pub fn junit(report: &CampaignReport) -> Result<String, CampaignError> {
    use quick_junit::{NonSuccessKind, TestCase, TestCaseStatus, TestSuite};
    let mut junit = quick_junit::Report::new("amt-hil campaign");
    junit.set_time(Duration::from_secs_f64(report.wall_s.max(0.0)));
    for scenario in &report.scenarios {
        let mut suite = TestSuite::new(scenario.name.as_str());
        for case in report.cases.iter().filter(|c| c.scenario == scenario.name) {
            let status = match case.status {
                CaseStatus::Passed => TestCaseStatus::success(),
                CaseStatus::NotRun => {
                    let mut s = TestCaseStatus::skipped();
                    s.set_message("not run: the campaign was interrupted");
                    s
                }
                CaseStatus::Error => {
                    let mut s = TestCaseStatus::non_success(NonSuccessKind::Error);
                    s.set_message(case.error.lines().next().unwrap_or_default());
                    s.set_description(case.error.as_str());
                    s
                }
                CaseStatus::Failed => {
                    let failed: Vec<String> = case
                        .verdicts
                        .iter()
                        .filter(|v| !v.passed)
                        .map(failure_text)
                        .collect();
                    let mut s = TestCaseStatus::non_success(NonSuccessKind::Failure);
                    s.set_message(failed.first().cloned().unwrap_or_default());
                    s.set_type("verdict");
                    s.set_description(failed.join("\n"));
                    s
                }
            };
            let name = if case.label.is_empty() {
                case.controller.clone()
            } else {
                format!("{} [{}]", case.controller, case.label)
            };
            let mut test = TestCase::new(name.as_str(), status);
            test.set_classname(format!("amt-hil.{}", scenario.name));
            test.set_time(Duration::from_secs_f64(case.wall_s.max(0.0)));
            test.set_system_out(format!("case folder: {}", case.out.display()));
            suite.add_test_case(test);
        }
        junit.add_test_suite(suite);
    }
    junit.to_string().map_err(|e| CampaignError::Write {
        what: "serializing junit.xml".to_owned(),
        source: std::io::Error::other(e),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn case(controller: &str, status: CaseStatus, time: f64, jerk: f64) -> CaseResult {
        CaseResult {
            index: 0,
            id: format!("s/{controller}"),
            label: "seed=0".into(),
            overrides: Vec::new(),
            shift_time_s: Some(time),
            engage_jerk_mps3: Some(jerk),
            scenario: "s".into(),
            controller: controller.into(),
            mode: "in-process".into(),
            out: PathBuf::new(),
            status,
            run_exit: None,
            verdicts: Vec::new(),
            trajectory_sha256: None,
            wall_s: 0.0,
            error: String::new(),
        }
    }

    #[test]
    fn percentiles_are_nearest_rank() {
        let v: Vec<f64> = (1..=20).map(f64::from).collect();
        assert_eq!(percentile(v.clone(), 50.0), Some(10.0));
        assert_eq!(percentile(v.clone(), 95.0), Some(19.0));
        assert_eq!(percentile(v, 100.0), Some(20.0));
        assert_eq!(percentile(vec![3.0], 95.0), Some(3.0));
        assert_eq!(percentile(Vec::new(), 50.0), None);
    }

    #[test]
    fn a_distribution_per_scenario_and_controller_with_more_than_one_case() {
        let mut cases: Vec<CaseResult> = (0..10)
            .map(|k| {
                let status = if k < 7 {
                    CaseStatus::Passed
                } else {
                    CaseStatus::Failed
                };
                case("pid", status, 1.0 + 0.01 * f64::from(k), f64::from(k))
            })
            .collect();
        cases.push(case("mpc", CaseStatus::Passed, 0.6, 1.0));
        cases.push(case("mpc", CaseStatus::NotRun, 9.0, 9.0));
        let d = distributions(&cases);
        assert_eq!(d.len(), 1, "one MPC case ran: no distribution: {d:?}");
        assert_eq!(
            (d[0].controller.as_str(), d[0].cases, d[0].passed),
            ("pid", 10, 7)
        );
        assert_eq!(d[0].shift_time_p50_s, Some(1.04));
        assert_eq!(d[0].engage_jerk_p95_mps3, Some(9.0));
    }
}
