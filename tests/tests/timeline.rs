//! A scenario's timeline through the binary, in-process and as two lock-step processes: a
//! controller stall during clutch_engage (commands lost at the plant) holds the last
//! command, then takes the safe state and hands control back, the same tick for tick in
//! both modes (the same trajectory hash), judged by the scenario's verdicts. Every process
//! runs under a watchdog; no speed is asserted.

mod runtime_support;

use std::path::PathBuf;
use std::time::Duration;

use ipc_types::{FAULT_COMMAND_HELD, FAULT_SAFE_STATE};
use runtime_support::{json, out_dir, rows, run_amt_hil};

const LIMIT: Duration = Duration::from_secs(300);

fn shipped(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../scenarios/events")
        .join(format!("{name}.toml"))
}

#[test]
fn a_stall_during_clutch_engage_holds_then_takes_the_safe_state_alike_in_every_deterministic_mode()
{
    let out = out_dir("timeline-stall");
    let scenario = shipped("controller-stall-clutch-engage");
    let mut reports = Vec::new();
    for mode in ["in-process", "lock-step"] {
        let dir = out.join(mode);
        let output = run_amt_hil(
            [
                scenario.display().to_string(),
                "--controller".into(),
                "pid".into(),
                "--mode".into(),
                mode.into(),
                "--out".into(),
                dir.display().to_string(),
            ],
            LIMIT,
        );
        assert!(
            output.status.success(),
            "{mode}: {}",
            String::from_utf8_lossy(&output.stderr)
        );
        reports.push((
            json(&dir.join("report.json")),
            rows(&dir.join("trajectory.csv")),
        ));
    }
    let (in_process, lock_step) = (&reports[0], &reports[1]);
    assert_eq!(
        in_process.0["trajectory_sha256"], lock_step.0["trajectory_sha256"],
        "the same ticks in both modes"
    );
    assert_eq!(in_process.0["timeline"], lock_step.0["timeline"]);
    for key in ["safe_state_entries", "held_ticks", "reattachments"] {
        assert_eq!(
            in_process.0["safety"][key], lock_step.0["safety"][key],
            "{key}"
        );
    }

    let (report, trajectory) = lock_step;
    let stall = &report["timeline"][0];
    assert_eq!(stall["name"], "stall");
    assert_eq!(stall["commands_lost"], 50, "{stall}");
    let fired = stall["fired_tick"].as_u64().expect("it fired") as usize;
    // It fired 10 ms (10 ticks) into the first shift's clutch_engage.
    let engage_start = trajectory
        .iter()
        .position(|r| r.phase == ipc_types::ShiftPhase::ClutchEngage.code())
        .expect("the shift reaches clutch_engage");
    assert_eq!(fired, engage_start + 10);
    // Before the safe state the plant holds the last command it applied: the same volts.
    let held = &trajectory[fired..fired + 4];
    assert!(held.iter().all(|r| r.fault_flags & FAULT_COMMAND_HELD != 0));
    assert!(
        held.iter()
            .all(|r| r.voltage_v == trajectory[fired - 1].voltage_v)
    );
    let safe_from = trajectory[fired..]
        .iter()
        .position(|r| r.fault_flags & FAULT_SAFE_STATE != 0)
        .expect("the safe state follows");
    assert!(
        safe_from <= 20,
        "safe state {safe_from} ticks after the stall"
    );
    let after = stall["safe_state_after_s"].as_f64().expect("measured");
    assert!(after <= 0.020, "{stall}");
    // Control comes back after the stall: the run does not end in the safe state.
    assert!(
        trajectory
            .last()
            .is_some_and(|r| r.fault_flags & FAULT_SAFE_STATE == 0)
    );
    assert_eq!(report["verdicts"]["passed"], true, "{}", report["verdicts"]);
}
