//! The loop over real SocketCAN (`vcan0`): run inside the VM (`tools/vcan-vm/run`), where
//! the kernel has CAN. Every test is ignored on the host (no `CONFIG_CAN` there); `.ci/run`
//! runs them in the VM with `--ignored --test-threads=1`.
//!
//! They use the statically built `amt-hil` next to this test binary (`.ci/run` builds it
//! first: the VM has no cargo), which runs all four processes from its own executable.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

use tests::with_watchdog;

const VM_ONLY: &str = "needs SocketCAN vcan0: run in the VM (tools/vcan-vm/run), see README";

/// `amt-hil` beside this test: `<target>/<triple>/<profile>/deps/<test>` →
/// `<target>/<triple>/<profile>/amt-hil`.
fn amt_hil() -> PathBuf {
    let exe = std::env::current_exe().expect("test executable");
    let bin = exe
        .parent()
        .and_then(|d| d.parent())
        .expect("deps folder")
        .join("amt-hil");
    assert!(
        bin.exists(),
        "{} missing: build it first (cargo build --release -p amt-hil with the same target)",
        bin.display()
    );
    bin
}

fn out_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("amt-hil-can-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("output folder");
    dir
}

fn run(args: Vec<String>) -> (std::process::Output, serde_json::Value) {
    let out = args
        .iter()
        .position(|a| a == "--out")
        .and_then(|i| args.get(i + 1))
        .map(PathBuf::from)
        .expect("--out");
    let output = with_watchdog("amt-hil", Duration::from_secs(900), move || {
        Command::new(amt_hil())
            .args(&args)
            .output()
            .expect("running amt-hil")
    });
    let text = std::fs::read_to_string(out.join("report.json")).unwrap_or_else(|e| {
        panic!(
            "no report ({e}); stdout:\n{}\nstderr:\n{}",
            String::from_utf8_lossy(&output.stdout),
            String::from_utf8_lossy(&output.stderr)
        )
    });
    let report = serde_json::from_str(&text).expect("report.json");
    (output, report)
}

fn args(out: &Path, extra: &[&str]) -> Vec<String> {
    let mut a: Vec<String> = ["shift-1-2", "--mode", "lock-step", "--duration-s", "1.5"]
        .iter()
        .map(|s| s.to_string())
        .collect();
    a.extend(extra.iter().map(|s| s.to_string()));
    a.push("--out".into());
    a.push(out.display().to_string());
    a
}

/// A whole 1→2 shift in lock-step over vcan0 gives the very trajectory of the run without
/// the bus (same SHA-256), and every frame was checked and counted on both sides.
#[test]
#[ignore = "needs SocketCAN vcan0: run in the VM (tools/vcan-vm/run), see README"]
fn a_lock_step_shift_over_vcan_equals_the_run_without_the_bus() {
    let _ = VM_ONLY;
    let plain_out = out_dir("plain");
    let (plain, plain_report) = run(args(&plain_out, &[]));
    assert!(plain.status.success(), "{plain:?}");
    let bus_out = out_dir("vcan");
    let (bus, bus_report) = run(args(&bus_out, &["--can", "vcan0"]));
    assert!(
        bus.status.success(),
        "stdout:\n{}\nstderr:\n{}",
        String::from_utf8_lossy(&bus.stdout),
        String::from_utf8_lossy(&bus.stderr)
    );
    assert_eq!(
        bus_report["trajectory_sha256"], plain_report["trajectory_sha256"],
        "the bus changed the trajectory"
    );
    assert_eq!(bus_report["shift"]["completed"], true);
    let can = &bus_report["can"];
    // On a failure below, the bridges' own words (the VM's /tmp is gone afterwards).
    for log in ["can-ecu.log", "can-gateway.log", "candump-ecu.log"] {
        let text = std::fs::read_to_string(bus_out.join(log)).unwrap_or_default();
        let tail: Vec<&str> = text.lines().rev().take(5).collect();
        eprintln!("{log} (last lines, newest first): {tail:?}");
    }
    eprintln!("extra.can: {can}");
    let ecu = &can["ecu"];
    let gateway = &can["gateway"];
    let forwarded = ecu["commands_forwarded"].as_u64().expect("ecu report");
    assert!(forwarded >= 1400, "{forwarded} commands for 1.5 s at 1 kHz");
    assert_eq!(ecu["safe_answers"], 0);
    assert!(
        gateway["states_published"]
            .as_u64()
            .expect("gateway report")
            >= forwarded
    );
    // Every frame one side sent, the other received, and nothing failed its E2E check.
    for (side, other) in [(ecu, gateway), (gateway, ecu)] {
        assert_eq!(
            side["traffic"]["frames_sent"], other["traffic"]["frames_received"],
            "{side}"
        );
        for (name, counters) in side["traffic"]["e2e"].as_object().expect("e2e") {
            for bad in ["crc_errors", "wrong_sequence", "repeated", "wrong_length"] {
                assert_eq!(counters[bad], 0, "{name} {bad}");
            }
        }
    }
    assert!(can["bus_load"]["total"].as_f64().expect("load") < 1.0);
}
