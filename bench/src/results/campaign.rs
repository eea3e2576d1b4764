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
    let faults = fault_table(&library_report);
    Ok(render(
        &library_report,
        &spread,
        &faults,
        quick,
        &[run, spread_run],
    ))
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

/// A case's `report.json`, read from its run folder (as the campaign wrote it, from this
/// process's working directory).
fn case_report(case: &CaseResult) -> Option<serde_json::Value> {
    let text = std::fs::read_to_string(case.out.join("report.json")).ok()?;
    serde_json::from_str(&text).ok()
}

/// What the TCU made of a case's first timeline event: the DTC that detected it and how
/// long after, the reaction in force at the end, and how the first shift ended.
fn fault_cell(report: &serde_json::Value) -> String {
    let event = &report["timeline"][0];
    let detected = match (
        event["detected_by"].as_str(),
        event["detected_after_s"].as_f64(),
    ) {
        (Some(name), Some(after)) => format!("`{name}` after {:.0} ms", after * 1e3),
        _ => "not detected".to_owned(),
    };
    let reaction = report["diagnosis"]["reaction"].as_str().unwrap_or("–");
    let shift = &report["all_shifts"][0];
    let outcome = if shift["completed"].as_bool() == Some(true) {
        "shift completed".to_owned()
    } else if let Some(reason) = shift["abort_reason"].as_str() {
        format!("shift aborted ({reason})")
    } else {
        "no shift".to_owned()
    };
    format!("{detected}; {reaction}; {outcome}")
}

/// Fault × controller: each library scenario whose timeline injects a fault (any event but
/// a pedal one),
/// with what the TCU's diagnosis detected, its reaction and the outcome.
fn fault_table(report: &CampaignReport) -> String {
    let mut table = Table::new(&["scenario (event)", "PID", "MPC"]);
    let mut rows = 0;
    for scenario in &report.scenarios {
        let cell = |controller: &str| {
            report
                .cases
                .iter()
                .find(|c| c.scenario == scenario.name && c.controller == controller)
                .and_then(case_report)
                // A pedal event is the driver's, not a fault.
                .filter(|r| r["timeline"][0].is_object() && r["timeline"][0]["action"] != "pedal")
        };
        let (Some(pid), mpc) = (cell("pid"), cell("mpc")) else {
            continue;
        };
        let event = &pid["timeline"][0];
        let what = format!(
            "{} ({}: {})",
            scenario.name,
            event["action"].as_str().unwrap_or("?"),
            event["detail"].as_str().unwrap_or("?")
        );
        let mpc = mpc.as_ref().map_or_else(|| "–".to_owned(), fault_cell);
        table.row(vec![what, fault_cell(&pid), mpc]);
        rows += 1;
    }
    if rows == 0 {
        return String::new();
    }
    format!(
        "\nFaults and events against the TCU's diagnosis (docs/controller.md, \"Diagnosis\"): \
         per scenario with a timeline event, the DTC the TCU confirmed first at or after the \
         event and how long after it fired, the reaction in force at the end, and how the \
         first shift ended.\n\n{}",
        table.render()
    )
}

fn render(
    report: &CampaignReport,
    spread: &CampaignReport,
    faults: &str,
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
    md.push_str(faults);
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
