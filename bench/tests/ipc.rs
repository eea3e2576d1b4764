//! `rt-bench ipc` end to end through the built binary: every transport reports exactly the
//! requested sample count, the percentiles are ordered and positive, the printed table, the
//! JSON and the `.hlog` files carry the same numbers, and no socket folder is left behind.
//! Behaviour only: no time is asserted. A watchdog kills the benchmark if it hangs, and the
//! test fails.

mod support;

use std::path::Path;
use std::time::Duration;

use bench::rt::ipc::{IpcBenchSummary, TRANSPORTS, TransportSummary};
use support::{hlog_histogram, scratch_dir};

const SAMPLES: u64 = 200;
const WARMUP: u64 = 20;
/// Generous: a hang, not a slow machine, is what this catches.
const WATCHDOG: Duration = Duration::from_secs(180);

/// Runs `rt-bench ipc` and returns its stdout and process id; the watchdog kills it past
/// [`WATCHDOG`].
fn run_bench(json: &Path, hlog_dir: &Path) -> (String, u32) {
    let out_path = json.with_extension("stdout");
    let (samples, warmup) = (SAMPLES.to_string(), WARMUP.to_string());
    let (json, hlog_dir) = (
        json.to_str().expect("utf-8 path"),
        hlog_dir.to_str().expect("utf-8 path"),
    );
    let args = [
        "ipc",
        "--samples",
        &samples,
        "--warmup",
        &warmup,
        "--json",
        json,
        "--hlog-dir",
        hlog_dir,
    ];
    let (status, pid) = support::run_with_watchdog_pid(
        env!("CARGO_BIN_EXE_rt-bench"),
        &args,
        &out_path,
        None,
        WATCHDOG,
    );
    let stdout = std::fs::read_to_string(&out_path).expect("reading stdout");
    assert!(
        status.success(),
        "rt-bench ipc failed ({status}):\n{stdout}"
    );
    (stdout, pid)
}

fn check_ordered(t: &TransportSummary) {
    let values = [
        t.percentiles.p50_ns,
        t.percentiles.p90_ns,
        t.percentiles.p99_ns,
        t.percentiles.p999_ns,
        t.percentiles.max_ns,
    ];
    assert!(values.iter().all(|&v| v > 0), "{}: {values:?}", t.transport);
    assert!(
        values.windows(2).all(|w| w[0] <= w[1]),
        "{}: percentiles not monotone: {values:?}",
        t.transport
    );
    assert!(t.p50_ratio > 0.0 && t.p99_ratio > 0.0, "{t:?}");
}

#[test]
fn every_transport_reports_the_requested_samples_in_table_json_and_hlog() {
    let dir = scratch_dir("ipc", "outputs");
    let json_path = dir.join("ipc.json");
    let hlog_dir = dir.join("hlog");
    let (stdout, pid) = run_bench(&json_path, &hlog_dir);

    let summary: IpcBenchSummary =
        serde_json::from_str(&std::fs::read_to_string(&json_path).expect("reading the JSON"))
            .expect("parsing the JSON");
    assert_eq!(summary.samples, SAMPLES);
    assert_eq!(summary.warmup, WARMUP);
    assert_eq!(summary.state_bytes, 192);
    assert_eq!(summary.command_bytes, 120);
    let names: Vec<&str> = summary
        .transports
        .iter()
        .map(|t| t.transport.as_str())
        .collect();
    let expected: Vec<&str> = TRANSPORTS.iter().map(|t| t.name()).collect();
    assert_eq!(names, expected);
    // The reference of the ratios is the first transport.
    assert_eq!(summary.transports[0].p50_ratio, 1.0);
    assert_eq!(summary.transports[0].p99_ratio, 1.0);

    for t in &summary.transports {
        assert_eq!(t.percentiles.count, SAMPLES, "{}", t.transport);
        check_ordered(t);

        // The printed row shows the same count and percentiles (µs, two decimals).
        let row = stdout
            .lines()
            .find(|l| l.split_whitespace().next() == Some(t.transport.as_str()))
            .unwrap_or_else(|| panic!("no table row for {}:\n{stdout}", t.transport));
        let cols: Vec<&str> = row.split_whitespace().collect();
        assert_eq!(cols[2], t.percentiles.count.to_string(), "{row}");
        assert_eq!(
            cols[3],
            format!("{:.2}", t.percentiles.p50_ns as f64 / 1e3),
            "{row}"
        );
        assert_eq!(
            cols[5],
            format!("{:.2}", t.percentiles.p99_ns as f64 / 1e3),
            "{row}"
        );

        // The .hlog holds the same histogram.
        let h = hlog_histogram(&hlog_dir.join(format!("ipc-{}.hlog", t.transport)));
        assert_eq!(h.len(), t.percentiles.count, "{}", t.transport);
        assert_eq!(
            h.value_at_quantile(0.5),
            t.percentiles.p50_ns,
            "{}",
            t.transport
        );
        assert_eq!(
            h.value_at_quantile(0.99),
            t.percentiles.p99_ns,
            "{}",
            t.transport
        );
        assert_eq!(h.max(), t.percentiles.max_ns, "{}", t.transport);
    }

    // The per-run socket folders (named from the run prefix, which holds rt-bench's pid)
    // are gone.
    let marker = format!("rt-bench-ipc-run-{pid}-");
    let left: Vec<String> = std::fs::read_dir(std::env::temp_dir())
        .expect("temp folder")
        .filter_map(|e| e.ok())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with(&marker))
        .collect();
    assert!(left.is_empty(), "left behind: {left:?}");
    let _ = std::fs::remove_dir_all(&dir);
}
