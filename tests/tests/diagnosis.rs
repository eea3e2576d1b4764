//! The TCU's diagnosis end to end through the binary: a shipped fault scenario detected and
//! answered alike in-process and in lock-step (the same trajectory hash, the same fault
//! memory), and each reaction doing what `docs/controller.md` promises on a scheduled drive.
//! Every process runs under a watchdog; no speed is asserted.

mod runtime_support;

use std::path::{Path, PathBuf};
use std::time::Duration;

use hil_rt::TrajectoryRow;
use ipc_types::ShiftPhase;
use runtime_support::{json, out_dir, rows, run_amt_hil};
use serde_json::Value;

const LIMIT: Duration = Duration::from_secs(300);

fn run(scenario: &Path, out: &Path, extra: &[&str]) -> (Value, Vec<TrajectoryRow>) {
    let mut args: Vec<String> = vec![
        scenario.display().to_string(),
        "--controller".into(),
        "pid".into(),
        "--out".into(),
        out.display().to_string(),
    ];
    args.extend(extra.iter().map(|s| s.to_string()));
    let output = run_amt_hil(&args, LIMIT);
    let report = json(&out.join("report.json"));
    assert_eq!(
        report["verdicts"]["passed"].as_bool(),
        report["verdicts"].as_object().map(|_| true),
        "{args:?}: {}\n{}",
        report["verdicts"],
        String::from_utf8_lossy(&output.stderr)
    );
    (report, rows(&out.join("trajectory.csv")))
}

#[test]
fn a_jammed_shift_linkage_is_detected_and_answered_with_neutral_alike_in_every_deterministic_mode()
{
    let out = out_dir("diagnosis-jam");
    let scenario = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../scenarios/faults/shift-linkage-jam-shift-in.toml");
    let in_process = run(&scenario, &out.join("in"), &["--mode", "in-process"]);
    let lock_step = run(&scenario, &out.join("ls"), &["--mode", "lock-step"]);
    assert_eq!(
        in_process.0["trajectory_sha256"],
        lock_step.0["trajectory_sha256"]
    );
    assert_eq!(in_process.0["diagnosis"], lock_step.0["diagnosis"]);
    assert_eq!(in_process.0["timeline"], lock_step.0["timeline"]);

    let (report, trajectory) = lock_step;
    let event = &report["timeline"][0];
    assert_eq!(event["detected_by"], "shift.jam", "{event}");
    let fired = event["fired_at_s"].as_f64().expect("fired");
    let after = event["detected_after_s"].as_f64().expect("detected");
    assert!(
        (0.15..=0.2).contains(&after),
        "{after}: the 0.15 s debounce and the rise"
    );
    let dtc = report["diagnosis"]["dtcs"]
        .as_array()
        .expect("dtcs")
        .iter()
        .find(|d| d["name"] == "shift.jam")
        .expect("the jam's entry");
    assert_eq!(dtc["status"], "confirmed");
    assert_eq!(dtc["code"], "0x0403");
    let frame = &dtc["freeze_frame"];
    assert!(
        frame["motor_current_a"][2].as_f64().expect("current") > 5.0,
        "{frame}"
    );
    assert!(frame["motor_speed_rad_s"][2].as_f64().expect("speed").abs() < 10.0);
    // From shortly after detection: the sequencer's safe state (clutch reference open,
    // sleeve reference neutral), held to the end; no gear engaged.
    let detected = fired + after;
    let held: Vec<&TrajectoryRow> = trajectory
        .iter()
        .filter(|r| r.time_s > detected + 0.01)
        .collect();
    assert!(!held.is_empty());
    for r in &held {
        assert_eq!(r.phase, ShiftPhase::Aborted.code(), "{r:?}");
        assert_eq!(r.reference_m[0], 0.0, "clutch open");
        assert_eq!(r.reference_m[2], 0.0, "sleeve to neutral");
        assert_eq!(r.engaged_gear, 0);
    }
    assert_eq!(report["diagnosis"]["reaction"], "neutral");
}

/// FTP-75's first 60 s; at 28 s (idle in 2nd, the next scheduled shift at 30.5 s) the
/// input shaft speed sensor starts reading 20 % low, which the gear-not-held monitor sees.
const SLOW_INPUT_SENSOR: &str = r#"
name = "input-speed-gain-ftp75-start"
description = "FTP-75's first 60 s; from 28 s the input shaft speed sensor reads 20 % low."
duration_s = 60.0
log_every_ticks = 10
[initial]
gear = 1
speed_mps = 0.0
[driver]
trace = "ftp75"
[tcu]
mode = "schedule"
[[event]]
name = "gain"
at_s = 28.0
sensor = { channel = "input_shaft_speed", fault = "gain", factor = 0.8 }
"#;

#[test]
fn each_reaction_does_what_it_promises() {
    let out = out_dir("diagnosis-reactions");
    let scenario = out.join("input-speed-gain.toml");
    std::fs::write(&scenario, SLOW_INPUT_SENSOR).expect("scenario written");
    let mut seen = Vec::new();
    for reaction in ["neutral", "limp_home", "safe_state"] {
        let set = format!("ctrl.diagnosis.gear_not_held.reaction=\"{reaction}\"");
        let (report, trajectory) = run(
            &scenario,
            &out.join(reaction),
            &["--mode", "in-process", "--set", &set],
        );
        let event = &report["timeline"][0];
        assert_eq!(event["detected_by"], "gearbox.gear_not_held", "{event}");
        let after = event["detected_after_s"].as_f64().expect("detected");
        assert!((after - 0.1).abs() < 2e-3, "{reaction}: {after}");
        assert_eq!(report["diagnosis"]["reaction"], reaction);
        let shifts = report["all_shifts"].as_array().expect("shifts");
        assert_eq!(
            shifts.len(),
            1,
            "{reaction}: only the 1->2 before the fault"
        );
        let later: Vec<&TrajectoryRow> = trajectory.iter().filter(|r| r.time_s > 28.3).collect();
        let last = later.last().expect("rows after the fault");
        match reaction {
            "neutral" => {
                assert!(
                    later
                        .iter()
                        .all(|r| r.engaged_gear == 0 && r.phase == ShiftPhase::Aborted.code())
                );
            }
            "limp_home" => {
                // The gear held, no shift, the car still on the trace.
                assert!(
                    later
                        .iter()
                        .all(|r| r.engaged_gear == 2 && r.phase == ShiftPhase::Idle.code())
                );
                assert!(
                    (last.vehicle_speed_mps - last.target_speed_mps).abs() < 1.0,
                    "{last:?}"
                );
            }
            _ => {
                assert!(later.iter().all(|r| r.voltage_v == [0.0; 3]), "0 V");
            }
        }
        seen.push(last.vehicle_speed_mps);
    }
    // Only limp-home still drives: in neutral and unpowered the car falls behind.
    assert!(
        seen[1] > seen[0] + 3.0 && seen[1] > seen[2] + 3.0,
        "{seen:?}"
    );
}
