//! `rt-bench sweep` end to end through the built binary, on small sweeps:
//!
//! - a lock-step sweep is bit-reproducible: two runs write the same `lockstep.json` bytes;
//! - the report is consistent: the phase durations add up to the shift time, Table 3 and
//!   Table 4 hold what the cells hold, every figure parses as XML (SVG);
//! - with real-time runs, every cell of the miss map has its histograms and they hold one
//!   sample per tick, and `rt-bench report` makes the same tables again from `sweep.json`.
//!
//! Structure only: no time is asserted. A watchdog kills a sweep that hangs and fails.

mod support;

use std::path::Path;
use std::time::Duration;

use bench::rt::sweep::SweepResults;
use serde_json::Value;

/// Generous: a hang, not a slow machine, is what this catches.
const WATCHDOG: Duration = Duration::from_secs(600);

/// Runs `rt-bench <args>`, returns its stdout; fails on a non-zero exit or past the watchdog.
fn rt_bench(args: &[&str], log: &Path) -> String {
    let status =
        support::run_with_watchdog(env!("CARGO_BIN_EXE_rt-bench"), args, log, None, WATCHDOG);
    let stdout = std::fs::read_to_string(log).expect("reading stdout");
    assert!(status.success(), "rt-bench {args:?}: {status}\n{stdout}");
    stdout
}

fn read_json(path: &Path) -> Value {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

fn read_results(dir: &Path) -> SweepResults {
    let text = std::fs::read_to_string(dir.join("sweep.json")).expect("sweep.json");
    serde_json::from_str(&text).expect("sweep.json parses as SweepResults")
}

/// Every SVG the report lists parses as XML with an `svg` root of positive size.
fn check_svgs(dir: &Path, report: &Value) -> Vec<String> {
    let files: Vec<String> = report["files"]
        .as_array()
        .expect("files")
        .iter()
        .map(|f| f.as_str().expect("file name").to_owned())
        .collect();
    for name in &files {
        let text = std::fs::read_to_string(dir.join(name)).expect("figure");
        let doc =
            roxmltree::Document::parse(&text).unwrap_or_else(|e| panic!("{name} is not XML: {e}"));
        let root = doc.root_element();
        assert_eq!(root.tag_name().name(), "svg", "{name}");
        for attr in ["width", "height"] {
            let v: f64 = root
                .attribute(attr)
                .and_then(|v| v.trim_end_matches("px").parse().ok())
                .unwrap_or_else(|| panic!("{name}: no {attr}"));
            assert!(v > 0.0, "{name}: {attr} {v}");
        }
        assert!(!text.contains("NaN"), "{name} holds NaN");
    }
    files
}

/// Phases add up to the shift; Table 3 and Table 4 agree with the cells.
fn check_tables(results: &SweepResults, report: &Value) {
    for cell in &results.cells {
        let Some(ls) = &cell.lock_step else { continue };
        let shift = ls
            .shift
            .as_ref()
            .unwrap_or_else(|| panic!("{}: no 1->2 shift", cell.id));
        assert!(shift.completed, "{}: the shift did not complete", cell.id);
        let sum: f64 = shift.phases.iter().map(|p| p.duration_s).sum();
        assert!(
            (sum - shift.total_s).abs() < 1e-9,
            "{}: phases add up to {sum} s, the shift took {} s",
            cell.id,
            shift.total_s
        );
        assert_eq!(shift.phases.len(), 5, "{}", cell.id);
    }
    let table4 = report["table4"].as_array().expect("table4");
    assert_eq!(
        table4.len(),
        results.cells.len(),
        "one Table 4 row per cell"
    );
    for (row, cell) in table4.iter().zip(&results.cells) {
        assert_eq!(row["id"], cell.id.as_str());
        if let Some(shift) = cell.lock_step.as_ref().and_then(|l| l.shift.as_ref()) {
            assert_eq!(row["shift_s"].as_f64(), Some(shift.total_s), "{}", cell.id);
        }
        assert_eq!(
            row["real_time"].is_null(),
            cell.real_time.is_none(),
            "{}",
            cell.id
        );
    }
    let table3 = report["table3"].as_array().expect("table3");
    assert_eq!(table3.len(), 6, "five phases and the total");
    let total = &table3[5];
    assert_eq!(total["phase"], "total");
    let phase_sum: f64 = table3[..5]
        .iter()
        .map(|r| r["pid_s"].as_f64().expect("pid_s"))
        .sum();
    let pid_total = total["pid_s"].as_f64().expect("PID total");
    assert!(
        (phase_sum - pid_total).abs() < 1e-9,
        "{phase_sum} vs {pid_total}"
    );
    let bound_sum: f64 = table3[..5]
        .iter()
        .map(|r| r["bound_s"].as_f64().expect("bound"))
        .sum();
    let bound_total = total["bound_s"].as_f64().expect("bound total");
    assert!(
        (bound_sum - bound_total).abs() < 1e-9,
        "{bound_sum} vs {bound_total}"
    );
    for r in &table3[..5] {
        // The MPC's speed limit only lengthens the bound.
        let limited = r["mpc_limited_bound_s"]
            .as_f64()
            .expect("speed-limited bound");
        assert!(limited >= r["bound_s"].as_f64().expect("bound"), "{r}");
        // The TCU's limits only lengthen it further.
        let tcu = r["mpc_tcu_limited_bound_s"]
            .as_f64()
            .expect("TCU-limited bound");
        assert!(tcu >= limited - 1e-12, "{r}");
        // Nothing beats the time-optimal stroke.
        for key in ["pid_ratio", "mpc_ratio"] {
            let ratio = r[key]
                .as_f64()
                .unwrap_or_else(|| panic!("{key} of {}", r["phase"]));
            assert!(ratio >= 1.0, "{} {key} {ratio} below the bound", r["phase"]);
        }
    }
}

#[test]
fn a_lock_step_sweep_is_bit_reproducible_and_its_report_consistent() {
    let dir = support::scratch_dir("sweep", "lockstep");
    let args = |out: &str| {
        vec![
            "sweep".to_owned(),
            "--horizons".to_owned(),
            "5,10".to_owned(),
            "--rates-hz".to_owned(),
            "100,1000".to_owned(),
            "--real-time-s".to_owned(),
            "0".to_owned(),
            "--lock-step-s".to_owned(),
            "2.5".to_owned(),
            "--figure-horizon".to_owned(),
            "10".to_owned(),
            "--no-progress".to_owned(),
            "--out".to_owned(),
            dir.join(out).display().to_string(),
        ]
    };
    let run = |out: &str| {
        let a = args(out);
        let a: Vec<&str> = a.iter().map(String::as_str).collect();
        rt_bench(&a, &dir.join(format!("{out}.stdout")))
    };
    let stdout = run("a");
    run("b");
    let a = std::fs::read(dir.join("a/lockstep.json")).expect("lockstep.json a");
    let b = std::fs::read(dir.join("b/lockstep.json")).expect("lockstep.json b");
    assert!(a == b, "two lock-step sweeps differ");

    let results = read_results(&dir.join("a"));
    assert_eq!(results.cells.len(), 6, "PID and two horizons at two rates");
    assert!(!results.interrupted);
    let report = read_json(&dir.join("a/report.json"));
    check_tables(&results, &report);
    let files = check_svgs(&dir.join("a"), &report);
    for f in ["fig6-positions.svg", "fig7-voltages.svg", "shift-time.svg"] {
        assert!(files.iter().any(|n| n == f), "{f} missing from {files:?}");
    }
    assert!(
        !files.iter().any(|n| n == "miss-map.svg"),
        "no miss map without real-time runs"
    );
    let md = std::fs::read_to_string(dir.join("a/report.md")).expect("report.md");
    for heading in [
        "## Environment",
        "Table 3 analogue",
        "Table 4 analogue",
        "fig6-positions.svg",
    ] {
        assert!(md.contains(heading), "report.md lacks {heading}");
    }
    assert!(stdout.contains("mpc-n10-1000hz"), "{stdout}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_real_time_sweep_has_a_histogram_per_cell_matching_its_ticks() {
    let dir = support::scratch_dir("sweep", "realtime");
    let out = dir.join("sweep");
    let out_s = out.display().to_string();
    let stdout = rt_bench(
        &[
            "sweep",
            "--horizons",
            "5",
            "--rates-hz",
            "80,1000",
            "--real-time-s",
            "0.5",
            "--lock-step-s",
            "2.6",
            "--figure-horizon",
            "5",
            "--children",
            "self",
            "--no-progress",
            "--out",
            &out_s,
        ],
        &dir.join("sweep.stdout"),
    );
    assert!(!stdout.contains("histogram check:"), "{stdout}");
    let results = read_results(&out);
    assert_eq!(results.cells.len(), 4);
    let problems = bench::rt::sweep::report::check_histograms(&results, &out);
    assert!(problems.is_empty(), "{problems:?}");
    for cell in &results.cells {
        let rt = cell
            .real_time
            .as_ref()
            .unwrap_or_else(|| panic!("{}: no real-time run", cell.id));
        assert!(rt.deadline.ticks > 0, "{}", cell.id);
        // The controller was in charge: a controller slower than the plant's watchdog time
        // (80 Hz against 10 ms) must not take the plant to its safe state between on-time
        // answers (the watchdog is at least two controller periods). So every safe-state
        // entry follows a run of missed deadlines (the `hold` policy goes safe by the
        // watchdog alone), and a run without misses has none. (How long a safe state lasts
        // is the machine's: on a loaded one, a late answer at 80 Hz costs the ten on-time
        // answers of a re-attachment, 125 ms, a quarter of this run.)
        let miss_runs: u64 = rt.deadline.miss_runs.iter().map(|(_, n)| n).sum();
        assert!(
            rt.safety.safe_state_entries <= miss_runs,
            "{}: {} safe-state entries for {miss_runs} runs of misses ({} of {} ticks in the \
             safe state)",
            cell.id,
            rt.safety.safe_state_entries,
            rt.safety.ticks_in_safe_state,
            rt.deadline.ticks
        );
        if rt.deadline.misses == 0 {
            assert_eq!(rt.safety.ticks_in_safe_state, 0, "{}", cell.id);
        }
        // The TCU steps its actuator controller for every answer, except while the plant's
        // safe-state flag is set (0 V, the controllers held): without a safe state every
        // answer the plant received was a step; with one (a loaded machine can keep an
        // 80 Hz cell in it for most of a short run), at least the first answer was.
        let steps = rt.controller_stats.map_or(0, |s| s.steps);
        let received = bench::rt::sweep::metric(&rt.deadline, hil_rt::Metric::Compute)
            .map_or(0, |m| m.percentiles.count);
        let least = if rt.safety.safe_state_entries == 0 {
            received
        } else {
            1
        };
        assert!(
            steps >= least,
            "{}: the actuator controller stepped {steps} times for {received} answers \
             received ({} safe-state entries)",
            cell.id,
            rt.safety.safe_state_entries
        );
        assert_eq!(
            rt.deadline.deadlines,
            rt.deadline.commands_due + rt.deadline.plant_overruns,
            "{}",
            cell.id
        );
        let by_cause: u64 = rt.deadline.causes.iter().map(|(_, n)| n).sum();
        assert_eq!(
            by_cause, rt.deadline.misses,
            "{}: causes add up to the misses",
            cell.id
        );
        for metric in ["wake_lateness", "compute", "turnaround"] {
            let file = rt
                .hlogs
                .get(metric)
                .unwrap_or_else(|| panic!("{}: no {metric} histogram", cell.id));
            assert!(out.join(file).is_file(), "{}: {file}", cell.id);
        }
        // The plant records a compute sample for every answer it receives (on time or
        // late), and a deadline whose answer never came is a `no_command` miss: together
        // they are every command due. An answer is counted both ways only if it came after
        // the plant had given its miss up, more than 64 misses later (the plant keeps the
        // last 64 unanswered): then there was a run of 64 misses or more.
        let compute = bench::rt::sweep::metric(&rt.deadline, hil_rt::Metric::Compute)
            .expect("compute summary");
        let never = rt
            .deadline
            .causes
            .iter()
            .find(|(c, _)| *c == hil_rt::MissCause::NoCommand)
            .map_or(0, |(_, n)| *n);
        let accounted = compute.percentiles.count + never;
        if rt.deadline.longest_miss_run < 64 {
            assert_eq!(
                accounted, rt.deadline.commands_due,
                "{}: {} answers received + {never} never arrived",
                cell.id, compute.percentiles.count
            );
        } else {
            assert!(
                accounted >= rt.deadline.commands_due
                    && compute.percentiles.count <= rt.deadline.commands_due,
                "{}: {} answers received + {never} never arrived, {} due",
                cell.id,
                compute.percentiles.count,
                rt.deadline.commands_due
            );
        }
    }
    let report = read_json(&out.join("report.json"));
    check_tables(&results, &report);
    let files = check_svgs(&out, &report);
    for f in [
        "miss-map.svg",
        "compute-map.svg",
        "latency-compute.svg",
        "latency-transport.svg",
    ] {
        assert!(files.iter().any(|n| n == f), "{f} missing from {files:?}");
    }
    // Every heat-map cell has a value: one cell rectangle per sweep cell (PID + N=5 at two
    // rates) carrying its text.
    let map = std::fs::read_to_string(out.join("miss-map.svg")).expect("miss map");
    let doc = roxmltree::Document::parse(&map).expect("miss map XML");
    let texts: Vec<String> = doc
        .descendants()
        .filter(|n| n.has_tag_name("text"))
        .map(|n| n.text().unwrap_or("").trim().to_owned())
        .collect();
    for cell in &results.cells {
        let rate = cell.real_time.as_ref().expect("rt").deadline.miss_rate * 100.0;
        let text = if rate == 0.0 {
            "0".to_owned()
        } else {
            format!("{rate:.2}%")
        };
        assert!(
            texts.contains(&text),
            "{}: {text} not in the map {texts:?}",
            cell.id
        );
    }
    assert_eq!(
        report["frontier"].as_array().map(Vec::len),
        Some(2),
        "one frontier row per rate"
    );
    let env = &report["environment"];
    assert!(env["cpus"].as_u64().is_some_and(|n| n >= 1));
    assert!(
        env["plant_rt_settings"]
            .as_array()
            .is_some_and(|a| !a.is_empty()),
        "the settings the plant obtained are reported"
    );

    // The report again from sweep.json: the same tables.
    let before = std::fs::read_to_string(out.join("report.md")).expect("report.md");
    rt_bench(&["report", &out_s], &dir.join("report.stdout"));
    let again = read_json(&out.join("report.json"));
    assert_eq!(again["table4"], report["table4"]);
    assert_eq!(again["table3"], report["table3"]);
    let after = std::fs::read_to_string(out.join("report.md")).expect("report.md");
    let tables = |md: &str| md[md.find("## Time per").expect("table 3")..].to_owned();
    assert_eq!(tables(&before), tables(&after));
    std::fs::remove_dir_all(&dir).ok();
}
