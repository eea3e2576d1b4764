//! `amt-hil campaign` through the binary: every case judged by its scenario's verdicts
//! (a pass, a failed assertion, an expected failure), the three outputs written and
//! consistent with each other (the JUnit file read as XML), the exit code, a case's
//! trajectory the same as the scenario run alone, and Ctrl-C writing the partial report.
//! Every process runs in its own process group under a watchdog; no speed is asserted.

mod runtime_support;

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Duration;

use runtime_support::{OutDir, bin_dir, json, out_dir, run_amt_hil, wait_for_log_line};
use tests::process::GroupChild;

/// Generous: a hang, not a slow machine, is what it catches.
const LIMIT: Duration = Duration::from_secs(300);

fn scenario(dir: &Path, name: &str, body: &str) -> PathBuf {
    let path = dir.join(format!("{name}.toml"));
    std::fs::write(&path, format!("name = \"{name}\"\n{body}")).expect("writing a scenario");
    path
}

/// A 2 -> 3 upshift at 30 km/h lasting `duration_s`, with `expect` as its `[expect]` table.
fn upshift(duration_s: f64, expect: &str) -> String {
    format!(
        "description = \"2 -> 3 at 30 km/h\"\nduration_s = {duration_s}\n[initial]\ngear = 2\n\
         speed_kph = 30.0\n[driver]\nconstant_speed_kph = 30.0\n[tcu]\nmode = \
         \"forced-shift:3\"\n[expect]\n{expect}\n"
    )
}

/// Three scenarios: one every controller passes, one whose assertion no controller meets,
/// one that expects its shift not to finish (the run is too short) and so passes.
fn library(dir: &Path) {
    scenario(
        dir,
        "good",
        &upshift(3.0, "assert = [\"all_shifts[0].completed == true\"]"),
    );
    scenario(
        dir,
        "impossible",
        &upshift(
            3.0,
            "assert = [\"shift_quality.shifts[0].duration_s <= 0.05\"]",
        ),
    );
    scenario(
        dir,
        "cut-short",
        &upshift(
            0.2,
            "exit = \"shift_not_completed\"\nassert = [\"all_shifts[0].completed == false\"]",
        ),
    );
}

fn campaign(out: &OutDir, extra: &[&str]) -> std::process::Output {
    let scenarios = out.join("scenarios");
    let mut args: Vec<String> = vec!["campaign".into(), scenarios.display().to_string()];
    args.extend(extra.iter().map(|s| (*s).to_owned()));
    args.extend(["--out".into(), out.join("campaign").display().to_string()]);
    run_amt_hil(&args, LIMIT)
}

fn case<'a>(report: &'a serde_json::Value, id: &str) -> &'a serde_json::Value {
    report["cases"]
        .as_array()
        .and_then(|cases| cases.iter().find(|c| c["id"] == id))
        .unwrap_or_else(|| panic!("no case {id} in campaign.json"))
}

#[test]
fn a_campaign_judges_every_case_and_its_three_outputs_agree() {
    let out = out_dir("campaign-judges");
    std::fs::create_dir_all(out.join("scenarios")).expect("folder");
    library(&out.join("scenarios"));
    let output = campaign(&out, &["--controller", "pid,mpc", "--jobs", "2"]);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(
        output.status.code(),
        Some(12),
        "verdict_failed; stderr:\n{stderr}"
    );
    let report = json(&out.join("campaign/campaign.json"));
    assert_eq!(report["summary"]["cases"], 6);
    assert_eq!(report["summary"]["passed"], 4);
    assert_eq!(report["summary"]["failed"], 2);
    // What makes the cases besides the scenario files: no campaign-wide override, and the
    // hash of every configuration document they start from.
    assert_eq!(report["sets"], serde_json::json!([]));
    let configs = report["configs"].as_array().expect("configs");
    let documents: Vec<&str> = configs
        .iter()
        .filter_map(|c| c["document"].as_str())
        .collect();
    assert_eq!(
        documents,
        ["plant", "plant-rt", "ctrl", "mpc", "ctrl-rt", "can"]
    );
    assert!(
        configs
            .iter()
            .all(|c| c["sha256"].as_str().is_some_and(|h| h.len() == 64))
    );
    for controller in ["pid", "mpc"] {
        assert_eq!(
            case(&report, &format!("good/{controller}"))["status"],
            "passed"
        );
        let cut = case(&report, &format!("cut-short/{controller}"));
        assert_eq!(cut["status"], "passed", "an expected failure passes: {cut}");
        assert_eq!(cut["run_exit"], "shift_not_completed");
        let bad = case(&report, &format!("impossible/{controller}"));
        assert_eq!(bad["status"], "failed");
        let failed = &bad["verdicts"][1];
        assert_eq!(failed["passed"], false);
        assert_eq!(failed["element"], "shift_quality.shifts[0].duration_s");
        let measured: f64 = failed["measured"]
            .as_str()
            .and_then(|m| m.parse().ok())
            .expect("measured");
        assert!(measured > 0.05, "{failed}");
        assert_eq!(failed["at_s"], 0.0, "the shift started at t = 0");
        // Each case's own report carries its verdicts.
        let case_report =
            json(&PathBuf::from(bad["out"].as_str().expect("out")).join("report.json"));
        assert_eq!(case_report["verdicts"]["passed"], false);
    }
    let md = std::fs::read_to_string(out.join("campaign/campaign.md")).expect("campaign.md");
    let failures = md.find("## Failures").expect("a failures section");
    assert!(
        failures < md.find("## Pass rate").expect("a pass-rate table"),
        "{md}"
    );
    assert!(
        md.contains("| impossible | 0/1 | 0/1 |") && md.contains("| good | 1/1 | 1/1 |"),
        "{md}"
    );
    check_junit(&out.join("campaign/junit.xml"));
}

/// The JUnit file as a CI server reads it: one suite per scenario, one case per
/// controller, the failed assertion with its measured value as the failure's message.
fn check_junit(path: &Path) {
    let text = std::fs::read_to_string(path).expect("junit.xml");
    let doc = roxmltree::Document::parse(&text).expect("junit.xml is XML");
    let root = doc.root_element();
    assert_eq!(root.tag_name().name(), "testsuites");
    assert_eq!(root.attribute("tests"), Some("6"));
    assert_eq!(root.attribute("failures"), Some("2"));
    let suites: Vec<_> = root
        .children()
        .filter(|n| n.has_tag_name("testsuite"))
        .collect();
    let names: Vec<_> = suites.iter().filter_map(|s| s.attribute("name")).collect();
    assert_eq!(names, ["cut-short", "good", "impossible"]);
    let impossible = suites
        .iter()
        .find(|s| s.attribute("name") == Some("impossible"))
        .expect("suite");
    for testcase in impossible.children().filter(|n| n.has_tag_name("testcase")) {
        let failure = testcase
            .children()
            .find(|n| n.has_tag_name("failure"))
            .expect("a failure");
        let message = failure.attribute("message").expect("message");
        assert!(
            message.contains("shift_quality.shifts[0].duration_s <= 0.05")
                && message.contains(" = "),
            "{message}"
        );
        assert_eq!(testcase.attribute("classname"), Some("amt-hil.impossible"));
    }
}

#[test]
fn a_case_gives_the_trajectory_of_its_scenario_run_alone_every_time() {
    let out = out_dir("campaign-repro");
    std::fs::create_dir_all(out.join("scenarios")).expect("folder");
    let file = scenario(
        &out.join("scenarios"),
        "good",
        &upshift(3.0, "assert = [\"all_shifts[0].completed == true\"]"),
    );
    let hashes: Vec<String> = (0..2)
        .map(|k| {
            let dir = out.join(format!("campaign-{k}"));
            let output = run_amt_hil(
                [
                    "campaign",
                    &out.join("scenarios").display().to_string(),
                    "--controller",
                    "pid",
                    "--out",
                    &dir.display().to_string(),
                ],
                LIMIT,
            );
            assert!(
                output.status.success(),
                "{}",
                String::from_utf8_lossy(&output.stderr)
            );
            let report = json(&dir.join("campaign.json"));
            case(&report, "good/pid")["trajectory_sha256"]
                .as_str()
                .expect("hash")
                .to_owned()
        })
        .collect();
    assert_eq!(hashes[0], hashes[1]);
    let alone = out.join("alone");
    let output = run_amt_hil(
        [
            file.display().to_string(),
            "--mode".into(),
            "in-process".into(),
            "--out".into(),
            alone.display().to_string(),
        ],
        LIMIT,
    );
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    assert_eq!(
        json(&alone.join("report.json"))["trajectory_sha256"],
        hashes[0].as_str()
    );
    // A lock-step case is the same run.
    let dir = out.join("campaign-lock-step");
    let output = run_amt_hil(
        [
            "campaign",
            &file.display().to_string(),
            "--controller",
            "pid",
            "--mode",
            "lock-step",
            "--out",
            &dir.display().to_string(),
        ],
        LIMIT,
    );
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let report = json(&dir.join("campaign.json"));
    assert_eq!(case(&report, "good/pid")["mode"], "lock-step");
    assert_eq!(
        case(&report, "good/pid")["trajectory_sha256"],
        hashes[0].as_str()
    );
}

#[test]
fn ctrl_c_ends_the_campaign_with_the_partial_report() {
    let out = out_dir("campaign-sigint");
    let dir = out.join("scenarios");
    std::fs::create_dir_all(&dir).expect("folder");
    let ftp75 = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/ftp75.toml"),
    )
    .expect("the shipped ftp75 scenario");
    // Three full drive cycles one after the other: the first is running when Ctrl-C comes.
    for k in 0..3 {
        let text = ftp75.replace("name = \"ftp75\"", &format!("name = \"cycle-{k}\""));
        std::fs::write(dir.join(format!("cycle-{k}.toml")), text).expect("writing");
    }
    let log = out.join("stderr.log");
    let mut command = Command::new(bin_dir().join("amt-hil"));
    command
        .args([
            "campaign",
            &dir.display().to_string(),
            "--controller",
            "pid",
            "--jobs",
            "1",
        ])
        .arg("--out")
        .arg(out.join("campaign"))
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(&log).expect("log"));
    let mut child = GroupChild::spawn("amt-hil campaign", command);
    // The first line comes after the signal handlers are in place; the first case's folder
    // once a worker has taken it (a drive cycle takes seconds: it is still running).
    wait_for_log_line(&log, "campaign: 3 scenarios", LIMIT);
    let first_case = out.join("campaign/cases/cycle-0-pid");
    let t0 = std::time::Instant::now();
    while !first_case.is_dir() {
        assert!(
            t0.elapsed() < LIMIT,
            "{} never appeared",
            first_case.display()
        );
        std::thread::sleep(Duration::from_millis(5));
    }
    child.signal(libc::SIGINT);
    let exit = child.wait_within(LIMIT);
    let stderr = std::fs::read_to_string(&log).unwrap_or_default();
    assert_eq!(
        exit.status.code(),
        Some(130),
        "interrupted; stderr:\n{stderr}"
    );
    let report = json(&out.join("campaign/campaign.json"));
    assert_eq!(report["interrupted"], true);
    assert!(
        report["summary"]["not_run"].as_u64() >= Some(1),
        "{}",
        report["summary"]
    );
    // The case that was running when Ctrl-C came finished and was judged.
    assert_eq!(case(&report, "cycle-0/pid")["status"], "passed", "{stderr}");
    let text = std::fs::read_to_string(out.join("campaign/junit.xml")).expect("junit.xml");
    let doc = roxmltree::Document::parse(&text).expect("junit.xml is XML");
    let skipped = doc
        .descendants()
        .filter(|n| n.has_tag_name("skipped"))
        .count();
    assert_eq!(Some(skipped as u64), report["summary"]["not_run"].as_u64());
    assert!(
        std::fs::read_to_string(out.join("campaign/campaign.md"))
            .expect("md")
            .contains("INTERRUPTED")
    );
}

/// What must be equal between a merged and an unsharded campaign, case for case.
fn comparable(report: &serde_json::Value) -> Vec<serde_json::Value> {
    report["cases"]
        .as_array()
        .expect("cases")
        .iter()
        .map(|c| {
            serde_json::json!([
                c["index"],
                c["id"],
                c["status"],
                c["run_exit"],
                c["verdicts"],
                c["trajectory_sha256"]
            ])
        })
        .collect()
}

#[test]
fn shards_merged_equal_the_whole_campaign() {
    let out = out_dir("campaign-shards");
    std::fs::create_dir_all(out.join("scenarios")).expect("folder");
    library(&out.join("scenarios"));
    let scenarios = out.join("scenarios").display().to_string();
    // A slice passes (0) or holds a failing case (12).
    let run = |extra: &[&str], dir: &str| {
        let mut args = vec!["campaign", scenarios.as_str(), "--controller", "pid,mpc"];
        args.extend_from_slice(extra);
        let folder = out.join(dir).display().to_string();
        args.extend(["--out", folder.as_str()]);
        let output = run_amt_hil(&args, LIMIT);
        assert!(
            matches!(output.status.code(), Some(0 | 12)),
            "{}",
            String::from_utf8_lossy(&output.stderr)
        );
    };
    run(&[], "whole");
    let mut shard_dirs = Vec::new();
    for i in 0..4 {
        let shard = format!("{i}/4");
        run(&["--shard", &shard], &format!("shard-{i}"));
        shard_dirs.push(out.join(format!("shard-{i}")).display().to_string());
    }
    let merge = |dirs: &[String], to: &str| {
        let mut args = vec!["campaign".to_owned(), "merge".to_owned()];
        args.extend(dirs.iter().cloned());
        args.extend(["--out".to_owned(), out.join(to).display().to_string()]);
        run_amt_hil(&args, LIMIT)
    };
    let output = merge(&shard_dirs, "merged");
    assert_eq!(
        output.status.code(),
        Some(12),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let whole = json(&out.join("whole/campaign.json"));
    let merged = json(&out.join("merged/campaign.json"));
    assert_eq!(comparable(&merged), comparable(&whole));
    assert_eq!(merged["summary"], whole["summary"]);
    assert!(merged.get("shard").is_none(), "a merged report is whole");
    let junit = std::fs::read_to_string(out.join("merged/junit.xml")).expect("junit.xml");
    let doc = roxmltree::Document::parse(&junit).expect("XML");
    assert_eq!(doc.root_element().attribute("tests"), Some("6"));
    // A missing slice, a slice twice, a whole campaign: refused, nothing written.
    for (dirs, reason) in [
        (shard_dirs[..3].to_vec(), "shard 3/4 is missing"),
        (
            [&shard_dirs[..], &shard_dirs[..1]].concat(),
            "is given twice",
        ),
        (vec![out.join("whole").display().to_string()], "not a shard"),
    ] {
        let output = merge(&dirs, "refused");
        assert_eq!(output.status.code(), Some(2));
        let stderr = String::from_utf8_lossy(&output.stderr);
        assert!(stderr.contains(reason), "{reason}: {stderr}");
        assert!(!out.join("refused/campaign.json").exists());
    }
}
