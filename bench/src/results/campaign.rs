//! `## Campaign: the shipped scenarios`: `amt-hil campaign scenarios/` with the PID and the
//! MPC in process — which scenario each controller passes, and for a failure the first
//! check that failed with its measured value.

use std::path::{Path, PathBuf};

use amt_hil::campaign::{CampaignCli, CampaignReport, CaseResult, CaseStatus};
use amt_hil::report::failure_text;
use clap::Parser;

use super::markdown::{Table, reproduce};
use super::{HEADINGS, ResultsError};

/// The shipped library.
fn library() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios")
}

/// Runs `args` (after `amt-hil campaign`) into `out` and reads its report.
fn campaign(args: &[String], out: &Path, run: &str) -> Result<CampaignReport, ResultsError> {
    let mut all = vec!["amt-hil campaign".to_owned()];
    all.extend(args.iter().cloned());
    all.extend(["--out".to_owned(), out.display().to_string()]);
    let cli = CampaignCli::try_parse_from(&all).map_err(|e| ResultsError::Args {
        run: run.to_owned(),
        message: e.to_string(),
    })?;
    amt_hil::campaign::run(&cli).map_err(|e| ResultsError::Incomplete {
        run: run.to_owned(),
        problem: e.to_string(),
    })?;
    let path = out.join("campaign.json");
    std::fs::read_to_string(&path)
        .ok()
        .and_then(|text| serde_json::from_str(&text).ok())
        .ok_or_else(|| ResultsError::Incomplete {
            run: run.to_owned(),
            problem: format!("no readable {}", path.display()),
        })
}

/// Runs the library (without the scenarios longer than a minute with `quick`) and the
/// robustness scenarios over 20 seeds (3 with `quick`) into `runs_dir`, and renders the
/// section.
pub fn section(runs_dir: &Path, quick: bool) -> Result<String, ResultsError> {
    let dir = library().display().to_string();
    let mut args = vec![dir.clone(), "--mode".to_owned(), "in-process".to_owned()];
    if quick {
        args.extend(["--filter".to_owned(), "shift".to_owned()]);
    }
    let run = "amt-hil campaign scenarios --mode in-process".to_owned();
    let library_report = campaign(&args, &runs_dir.join("campaign"), &run)?;
    let seeds = if quick { "3" } else { "20" };
    let robustness = format!("{dir}/robustness");
    let args = [
        robustness,
        "--mode".into(),
        "in-process".into(),
        "--seeds".into(),
        seeds.into(),
    ];
    let spread_run =
        format!("amt-hil campaign scenarios/robustness --mode in-process --seeds {seeds}");
    let spread = campaign(&args, &runs_dir.join("campaign-robustness"), &spread_run)?;
    Ok(render(&library_report, &spread, quick, &[run, spread_run]))
}

fn verdict(case: Option<&CaseResult>) -> String {
    match case {
        None => "–".to_owned(),
        Some(c) => match c.status {
            CaseStatus::Passed => "pass".to_owned(),
            CaseStatus::NotRun => "not run".to_owned(),
            CaseStatus::Error => format!("**error**: {}", c.error.lines().next().unwrap_or("")),
            CaseStatus::Failed => c.verdicts.iter().find(|v| !v.passed).map_or_else(
                || "**fail**".to_owned(),
                |v| format!("**fail**: {}", failure_text(v)),
            ),
        },
    }
}

fn render(
    report: &CampaignReport,
    spread: &CampaignReport,
    quick: bool,
    runs: &[String],
) -> String {
    let mut md = format!("{}\n\n", HEADINGS[12]);
    let s = &report.summary;
    md.push_str(&format!(
        "Every shipped scenario (`scenarios/`, docs/scenarios.md) with both controllers, in \
         process at 1 kHz, judged by its own verdicts{}: {} of {} cases passed in {:.0} s \
         ({} at once). A failure shows the first check that failed and the value measured.\n\n",
        if quick {
            " (--quick: the shift scenarios only)"
        } else {
            ""
        },
        s.passed,
        s.cases,
        report.wall_s,
        report.jobs
    ));
    let mut table = Table::new(&["scenario", "PID", "MPC"]);
    for scenario in &report.scenarios {
        let of = |controller: &str| {
            report
                .cases
                .iter()
                .find(|c| c.scenario == scenario.name && c.controller == controller)
        };
        table.row(vec![
            scenario.name.clone(),
            verdict(of("pid")),
            verdict(of("mpc")),
        ]);
    }
    md.push_str(&table.render());
    md.push_str(&format!(
        "\nThe robustness scenarios over {} seeds: each seed draws one plant (motor \
         resistances, synchronizer friction), the same for both controllers; the TCU's \
         calibration stays nominal. Shift time is each case's longest shift, jerk its largest \
         clutch-engage jerk.\n\n",
        spread
            .cases
            .iter()
            .filter(|c| c.controller == "pid")
            .count()
    ));
    amt_hil::campaign::distribution_table(&mut md, &spread.distributions);
    md.push('\n');
    md.push_str(&reproduce(runs));
    md
}
