//! `rt-bench results --quick` end to end through the built binary: it exits 0 and writes a
//! file whose structure the README's links rely on: every section heading, in order, each
//! section ending with its `Reproduce:` line; a Table 3 row per gear-shift phase with
//! figures; the two-process lock-step hashes equal to the in-process ones; a commit line in
//! the header; an MPC row per (horizon, backend, workload) the quick run asks for, floors
//! included; a wake-up row per tick configuration, saying whether it was applied; a
//! timed-wait row per length and method; a campaign row per shipped shift scenario, with a
//! verdict for each controller, and the robustness distribution per controller.
//!
//! Structure and exact things only (headings, phase names, row counts, hashes): no speed or
//! time is asserted. A watchdog kills a run that hangs and fails.

mod support;

use std::time::Duration;

/// Generous: a hang, not a slow machine, is what this catches.
const WATCHDOG: Duration = Duration::from_secs(900);

/// The headings the README links to, in file order.
const HEADINGS: [&str; 13] = [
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

const PHASES: [&str; 5] = [
    "clutch_disengage",
    "shift_out",
    "select",
    "shift_in",
    "clutch_engage",
];

/// The file split at its headings: (heading, the lines under it).
fn sections(text: &str) -> Vec<(String, Vec<String>)> {
    let mut out: Vec<(String, Vec<String>)> = Vec::new();
    for line in text.lines() {
        if line.starts_with("# ") || line.starts_with("## ") {
            out.push((line.to_owned(), Vec::new()));
        } else if let Some((_, body)) = out.last_mut() {
            body.push(line.to_owned());
        }
    }
    out
}

/// The cells of a Markdown table row.
fn cells(row: &str) -> Vec<String> {
    row.trim()
        .trim_matches('|')
        .split(" | ")
        .map(|c| c.trim().to_owned())
        .collect()
}

fn is_sha256(s: &str) -> bool {
    s.len() == 64 && s.bytes().all(|b| b.is_ascii_hexdigit())
}

fn check_table3(body: &[String]) {
    for phase in PHASES {
        let rows: Vec<&String> = body
            .iter()
            .filter(|l| l.starts_with(&format!("| {phase} |")))
            .collect();
        assert_eq!(rows.len(), 1, "one Table 3 row for {phase}");
        let c = cells(rows[0]);
        // Time and distance of each controller, then the bounds and ratios: all figures.
        for (i, cell) in c.iter().enumerate().skip(1) {
            assert!(cell.parse::<f64>().is_ok(), "{phase}: cell {i} {cell:?}");
        }
    }
    assert!(
        body.iter().any(|l| l.starts_with("| total |")),
        "a total row"
    );
}

fn check_lock_step_hashes(body: &[String]) {
    let rows: Vec<Vec<String>> = body
        .iter()
        .filter(|l| l.starts_with("| PID | `") || l.starts_with("| MPC | `"))
        .map(|l| cells(l))
        .collect();
    assert_eq!(rows.len(), 2, "a lock-step row per controller");
    for c in rows {
        let (in_process, lock_step) = (c[1].trim_matches('`'), c[2].trim_matches('`'));
        assert!(is_sha256(in_process) && is_sha256(lock_step), "{c:?}");
        assert_eq!(in_process, lock_step, "{}: lock-step hash", c[0]);
        assert_eq!(c[3], "equal", "{c:?}");
    }
}

/// The rows of the first table under a heading whose first cell is `first`, as cells (the
/// heading row and the rule left out).
fn table_rows(body: &[String], first: &str) -> Vec<Vec<String>> {
    let start = body
        .iter()
        .position(|l| l.starts_with(&format!("| {first} |")))
        .unwrap_or_else(|| panic!("a table headed {first:?}"));
    body[start + 2..]
        .iter()
        .take_while(|l| l.starts_with('|'))
        .map(|l| cells(l))
        .collect()
}

/// `--quick`'s MPC plan: horizons 10 and 20, the fast backend and Clarabel condensed on both
/// workloads, and the two floors on the random problems.
fn check_mpc(body: &[String]) {
    let rows = table_rows(body, "N");
    let found: Vec<(String, String, String)> = rows
        .iter()
        .map(|c| {
            (
                c[0].clone(),
                c[1].trim_matches('`').to_owned(),
                c[2].clone(),
            )
        })
        .collect();
    let mut expected = Vec::new();
    for n in ["10", "20"] {
        for floor in ["unconstrained", "unconstrained-lqr"] {
            expected.push((n.to_owned(), floor.to_owned(), "random".to_owned()));
        }
        for backend in ["fast", "clarabel-condensed"] {
            for workload in ["random", "replay"] {
                expected.push((n.to_owned(), backend.to_owned(), workload.to_owned()));
            }
        }
    }
    assert_eq!(
        found, expected,
        "a row per (N, backend, workload), in order"
    );
    for c in &rows {
        assert_eq!(c.len(), 12, "{c:?}");
        for (i, cell) in c.iter().enumerate().skip(3).take(8) {
            assert!(cell.parse::<f64>().is_ok(), "{c:?}: cell {i} {cell:?}");
        }
    }
    assert!(
        body.iter().any(|l| l.contains("`mpc.time_budget_s`")),
        "how to read it against the time budget"
    );
}

/// A row per tick configuration, each saying whether its settings were applied, and the
/// RT-throttling and load lines.
fn check_tick(body: &[String]) {
    let rows = table_rows(body, "configuration");
    let names: Vec<&str> = rows.iter().map(|c| c[0].trim_matches('`')).collect();
    assert_eq!(names, ["baseline", "timer-slack", "fifo", "all"]);
    for c in &rows {
        assert_eq!(c.len(), 10, "{c:?}");
        let applied = &c[9];
        assert!(
            applied == "nothing requested"
                || applied.starts_with("yes (")
                || applied.starts_with("NO: "),
            "{c:?}"
        );
        if c[0] != "`baseline`" && applied.starts_with("NO: ") {
            assert!(applied.contains("NOT APPLIED ("), "{c:?}");
        }
    }
    assert_eq!(rows[0][9], "nothing requested");
    assert!(body.iter().any(|l| l.starts_with("- RT throttling: ")));
    assert!(body.iter().any(|l| l.starts_with("- Load average ")));
}

/// A lateness row per wait length and method, and a ratio row per length.
fn check_waits(body: &[String]) {
    let rows = table_rows(body, "wait (µs)");
    assert_eq!(rows.len(), 4 * 3, "{rows:?}");
    for (i, length) in ["50", "200", "780", "3000"].iter().enumerate() {
        for c in &rows[3 * i..3 * i + 3] {
            assert_eq!(&c[0], length, "{c:?}");
        }
    }
    let ratio_heading = body
        .iter()
        .filter(|l| l.starts_with("| wait (µs) |"))
        .count();
    assert_eq!(ratio_heading, 2, "the lateness table and the ratios");
}

fn check_header(body: &[String]) {
    let commit = body
        .iter()
        .find(|l| l.starts_with("- Commit: "))
        .expect("a commit line");
    let hash = commit.split('`').nth(1).expect("the commit in backquotes");
    assert!(
        hash.len() == 40 && hash.bytes().all(|b| b.is_ascii_hexdigit()),
        "{commit}"
    );
    assert!(
        body.iter().any(|l| l.starts_with("- Date: ")),
        "a date line"
    );
    assert!(
        body.iter()
            .any(|l| l.contains("generated") || l.contains("Generated")),
        "the generated-file notice"
    );
}

#[test]
fn a_quick_run_writes_every_section_in_order_with_equal_hashes() {
    let dir = support::scratch_dir("results", "quick");
    let out = dir.join("results.md");
    let runs = dir.join("runs");
    let args = [
        "results",
        "--quick",
        "--out",
        out.to_str().expect("utf-8 path"),
        "--runs-dir",
        runs.to_str().expect("utf-8 path"),
    ];
    let (stdout, stderr) = (dir.join("stdout"), dir.join("stderr"));
    let status = support::run_with_watchdog(
        env!("CARGO_BIN_EXE_rt-bench"),
        &args,
        &stdout,
        Some(&stderr),
        WATCHDOG,
    );
    let log = std::fs::read_to_string(&stderr).unwrap_or_default();
    assert!(status.success(), "rt-bench results: {status}\n{log}");
    let text = std::fs::read_to_string(&out).expect("the results file");
    let found = sections(&text);
    let headings: Vec<&str> = found.iter().map(|(h, _)| h.as_str()).collect();
    assert_eq!(headings, HEADINGS, "the sections, in order");
    for (heading, body) in found.iter().skip(1) {
        let last = body.iter().rev().find(|l| !l.trim().is_empty());
        assert!(
            last.is_some_and(|l| l.starts_with("Reproduce: `")),
            "{heading} ends with its Reproduce line"
        );
    }
    check_header(&found[0].1);
    check_table3(&found[1].1);
    assert!(found[5].1.iter().any(|l| l == "skipped (--quick)"));
    check_lock_step_hashes(&found[6].1);
    check_mpc(&found[8].1);
    check_tick(&found[9].1);
    check_waits(&found[10].1);
    check_campaign(&found[12].1);
    assert!(
        log.contains("results: [1]"),
        "progress lines on stderr:\n{log}"
    );
    let leftovers: Vec<String> = std::fs::read_dir(&dir)
        .expect("the scratch folder")
        .filter_map(|e| e.ok())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with(".results.md.tmp"))
        .collect();
    assert!(leftovers.is_empty(), "temporary files left: {leftovers:?}");
}

/// The campaign table: a row per shipped scenario the quick run keeps (the names with
/// `shift`), each with a verdict per controller.
fn check_campaign(body: &[String]) {
    let all: Vec<Vec<String>> = body
        .iter()
        .filter(|l| l.starts_with("| ") && !l.starts_with("| scenario"))
        .map(|l| cells(l))
        .collect();
    // The distributions of the robustness scenario over --quick's 3 seeds, one row per
    // controller: scenario, controller, cases, passed, shift time, jerk.
    let (distributions, rows): (Vec<_>, Vec<_>) = all.into_iter().partition(|r| r.len() == 6);
    let controllers: Vec<&str> = distributions.iter().map(|r| r[1].as_str()).collect();
    assert_eq!(controllers, ["pid", "mpc"], "{distributions:?}");
    assert!(
        distributions.iter().all(|r| r[2] == "3"),
        "{distributions:?}"
    );
    let shipped = std::fs::read_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/../scenarios/matrix"))
        .expect("scenarios/matrix")
        .count();
    assert!(
        rows.len() > shipped,
        "{} campaign rows, {shipped} matrix files",
        rows.len()
    );
    // The fault table's rows: per controller "<detected>; <reaction>; <outcome>".
    let (faults, rows): (Vec<_>, Vec<_>) = rows
        .into_iter()
        .partition(|r| r.iter().skip(1).all(|c| c.split("; ").count() == 3));
    assert!(
        faults
            .iter()
            .any(|r| r[1].starts_with("`shift.") && r[1].contains(" ms; ")),
        "a fault scenario detected by the TCU: {faults:?}"
    );
    for row in &faults {
        assert_eq!(row.len(), 3, "{row:?}");
        for cell in &row[1..] {
            let parts: Vec<&str> = cell.split("; ").collect();
            let reactions = [
                "record",
                "limp_home",
                "abort_shift",
                "neutral",
                "safe_state",
            ];
            assert!(reactions.contains(&parts[1]), "{row:?}");
        }
    }
    for row in rows {
        assert_eq!(row.len(), 3, "{row:?}");
        assert!(
            row[0].contains("shift"),
            "--quick keeps the shift scenarios: {row:?}"
        );
        for verdict in &row[1..] {
            assert!(
                verdict == "pass" || verdict.starts_with("**fail**: "),
                "{row:?}"
            );
        }
    }
}
