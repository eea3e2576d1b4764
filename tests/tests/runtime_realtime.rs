//! A short real-time run over iceoryx2 completes and its latency histograms are consistent.

mod runtime_support;

use crate::runtime_support::report_json;
use std::time::Duration;

use amt_hil::launch::{ChildPrograms, LaunchSettings};
use amt_hil::{RunSettings, Scenario};
use ctrl_rt::ControllerKind;
use hil_rt::RunMode;
use hil_rt::ShutdownFlag;

fn u(v: &serde_json::Value) -> u64 {
    v.as_u64().unwrap_or_else(|| panic!("not a count: {v}"))
}

#[test]
fn short_real_time_run_reports_plausible_histograms() {
    let bins = runtime_support::bin_dir();
    let out = runtime_support::out_dir("realtime");
    let mut run = RunSettings::new(
        Scenario::shift_1_2().expect("built-in scenario"),
        ControllerKind::Pid,
    );
    run.duration_s = Some(1.0);
    let mut settings = LaunchSettings::new(run, RunMode::RealTime, out.to_path_buf());
    settings.programs = ChildPrograms::Dir(bins);
    settings.run_prefix = Some(runtime_support::prefix("realtime"));
    settings.run_timeout = Some(Duration::from_secs(120));
    let outcome = runtime_support::Launch::start(settings, ShutdownFlag::new())
        .finish(Duration::from_secs(180));
    assert!(!outcome.timed_out);
    assert!(!outcome.plant.died_early, "{:?}", outcome.plant);
    assert_eq!(
        report_json(&outcome.report)["plant_process"]["ended"],
        "finished",
        "{:?}",
        outcome.plant
    );
    let d = &report_json(&outcome.report)["deadline"];
    let ticks = u(&d["ticks"]);
    assert_eq!(ticks, 1000, "every tick of the 1 s run is accounted");
    assert_eq!(u(&d["commands_due"]), 1000);

    // Every tick records its wake-up lateness.
    let wake = runtime_support::metric(d, "wake_lateness");
    assert_eq!(u(&wake["count"]), ticks);
    // Answers: on time ones plus late ones; at least the on-time ones are there.
    let misses = u(&d["misses"]);
    let turnaround = runtime_support::metric(d, "turnaround");
    assert!(u(&turnaround["count"]) >= ticks - misses);
    // Every deadline is accounted: the overruns the plant itself caused are deadlines too.
    assert_eq!(
        u(&d["deadlines"]),
        u(&d["commands_due"]) + u(&d["plant_overruns"])
    );
    // Causes add up to the misses.
    let causes: u64 = d["causes"]
        .as_array()
        .expect("causes")
        .iter()
        .map(|c| u(&c[1]))
        .sum();
    assert_eq!(causes, misses);

    for name in [
        "wake_lateness",
        "state_transport",
        "compute",
        "command_transport",
        "turnaround",
        "execution",
    ] {
        let m = runtime_support::metric(d, name);
        let q: Vec<u64> = ["p50_ns", "p90_ns", "p99_ns", "p999_ns", "max_ns"]
            .iter()
            .map(|k| u(&m[*k]))
            .collect();
        assert!(
            q.windows(2).all(|w| w[0] <= w[1]),
            "{name}: percentiles not ordered {q:?}"
        );
    }
    // Each answer's turnaround is its state transport + compute + command transport, so its
    // quantiles dominate each part's (HdrHistogram keeps 3 digits: allow 0.2 %).
    let p = |name: &str, k: &str| u(&runtime_support::metric(d, name)[k]) as f64;
    for k in ["p50_ns", "p99_ns", "max_ns"] {
        for part in ["state_transport", "compute", "command_transport"] {
            assert!(
                p("turnaround", k) * 1.002 >= p(part, k),
                "turnaround {k} below {part}"
            );
        }
    }
    // The control law itself takes a measurable time (how long is the bench's business).
    assert!(p("compute", "p50_ns") > 0.0);
    // The plant's own execution time is recorded for every tick.
    assert_eq!(u(&runtime_support::metric(d, "execution")["count"]), ticks);

    // The .hlog files exist and are interval logs with one tagged histogram.
    for name in ["turnaround", "wake_lateness"] {
        let text = std::fs::read_to_string(out.join(format!("plant-{name}.hlog"))).expect("hlog");
        assert!(text.lines().any(|l| l.starts_with("#[StartTime:")));
        assert_eq!(
            text.lines()
                .filter(|l| l.starts_with(&format!("Tag={name},")))
                .count(),
            1
        );
    }
    // The report says which real-time settings took effect: none requested here but the
    // minimal timer slack, which real-time mode always asks for.
    let report = report_json(&outcome.report);
    let rt = report["plant_process"]["rt_settings"]
        .as_array()
        .expect("rt settings");
    assert_eq!(rt.len(), 5);
    for s in rt {
        let wanted = s["name"] == "timer_slack";
        assert_eq!(s["requested"], wanted, "{s}");
        assert_eq!(s["applied"], wanted, "{s}");
    }
}
