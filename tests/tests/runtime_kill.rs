//! Killing the controller mid-shift: the plant reaches its safe state within a few ticks,
//! the clutch spring opens the clutch, the launcher reports the death; a restarted
//! controller re-attaches.

mod runtime_support;

use crate::runtime_support::{Launch, report_json};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use amt_hil::launch::{ChildPrograms, LaunchSettings};
use amt_hil::{RunSettings, Scenario};
use ctrl_rt::ControllerKind;
use hil_rt::RunMode;
use hil_rt::ShutdownFlag;
use tests::process::GroupChild;

/// Consecutive misses before the safe state (the plant's default `safety.max_consecutive_misses`).
const MAX_MISSES: u64 = 5;

fn sigkill(pid: i32) {
    // SAFETY: kill(2) on a pid found by its unique run folder.
    let rc = unsafe { libc::kill(pid, libc::SIGKILL) };
    assert_eq!(rc, 0, "kill {pid}");
}

/// Waits (bounded) for exactly one process whose command line has all `needles`.
fn wait_for_process(needles: &[&str], limit: Duration) -> i32 {
    let t0 = Instant::now();
    loop {
        let pids = runtime_support::find_processes(needles);
        if let [pid] = pids[..] {
            return pid;
        }
        assert!(
            t0.elapsed() < limit,
            "process {needles:?} not found: {pids:?}"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
}

#[test]
fn sigkill_of_the_controller_mid_shift_puts_the_plant_in_its_safe_state() {
    let bins = runtime_support::bin_dir();
    let out = runtime_support::out_dir("kill");
    let prefix = runtime_support::prefix("kill");
    let mut run = RunSettings::new(
        Scenario::shift_1_2().expect("built-in scenario"),
        ControllerKind::Pid,
    );
    run.duration_s = Some(4.0);
    let mut settings = LaunchSettings::new(run, RunMode::RealTime, out.to_path_buf());
    settings.programs = ChildPrograms::Dir(bins);
    settings.run_prefix = Some(prefix.clone());
    settings.run_timeout = Some(Duration::from_secs(120));
    // Let the plant run on after the controller's death long enough to show the safe state,
    // also on a loaded machine (late wake-ups skip deadlines: fewer ticks per second).
    settings.controller_death_grace = Duration::from_millis(1500);
    let launcher = Launch::start(settings, ShutdownFlag::new());

    // The children's command line names the run by its specification's folder.
    let run_dir = out.display().to_string();
    let ctrl = wait_for_process(&["ctrl-rt", &run_dir], Duration::from_secs(60));
    // Kill once the shift is under way, as the plant's streamed trajectory shows it (rows
    // reach the file within a few ms): the sequencer is past clutch_disengage, in
    // shift_out (the forced 1->2 shift starts at t = 0 and shift_out lasts ~0.2 s, the
    // rest of the shift ~0.6 s more).
    runtime_support::wait_for_row(
        &out.join("trajectory.csv"),
        |row| row.phase == 2,
        Duration::from_secs(60),
    );
    sigkill(ctrl);

    let outcome = launcher.finish(Duration::from_secs(180));
    // The launcher saw the controller die by SIGKILL and said so.
    assert!(
        outcome.ctrl.as_ref().expect("ctrl-rt ran").died_early,
        "{:?}",
        outcome.ctrl
    );
    assert_eq!(
        outcome.ctrl.as_ref().expect("ctrl-rt ran").signal,
        Some(libc::SIGKILL)
    );
    assert!(
        amt_hil::report::deadline_table(&outcome.report).contains("DIED during the run"),
        "report does not name the death"
    );

    let safety = &report_json(&outcome.report)["safety"];
    let events = safety["events"].as_array().expect("safety events");
    let last = events.last().expect("a safety event");
    assert_eq!(last["kind"], "safe_state", "{events:?}");
    assert!(safety["ended_in_safe_state"].as_bool().unwrap());
    // Within a few ticks of the last command (the miss limit; a tick more if the state the
    // controller died on had been answered late).
    let ticks_after = last["ticks_since_last_command"].as_u64().unwrap();
    assert!(
        (1..=MAX_MISSES + 1).contains(&ticks_after),
        "safe state {ticks_after} ticks after the last command"
    );
    // Mid-shift: the killed controller was in a shift phase when it last answered.
    let rows = runtime_support::rows(&out.join("trajectory.csv"));
    let entry_tick = last["tick"].as_u64().unwrap() as usize;
    let before = rows[entry_tick - ticks_after as usize];
    assert!(
        (1..=5).contains(&before.phase),
        "not mid-shift: phase {}",
        before.phase
    );
    // Safe state = zero motor voltage from the entry on (at speed, the default
    // normally-closed clutch's bridge off: plant.md "Safe state"), and the diaphragm spring
    // closes the clutch: it ends past the kiss point whatever it was doing when the
    // controller died.
    let after = &rows[entry_tick..];
    assert!(
        after.len() > 50,
        "plant stopped too soon after the safe state"
    );
    assert!(after.iter().all(|r| r.voltage_v == [0.0; 3]));
    let clutch_at_entry = after[0].position_m[0];
    let clutch_end = after.last().unwrap().position_m[0];
    let kiss_m = plant_rt::PlantParams::default_embedded()
        .clutch
        .kiss_point_m;
    assert!(
        clutch_end > kiss_m,
        "the unpowered clutch did not close: {clutch_at_entry} -> {clutch_end}"
    );
}

/// Starts `bin` in its own process group (killed on drop: a failed assertion leaves
/// nothing running), stderr into `log`.
fn spawn(bin: &str, args: &[&str], log: &std::path::Path) -> GroupChild {
    let file = std::fs::File::create(log).expect("log file");
    let mut command = Command::new(runtime_support::bin_dir().join(bin));
    command
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(file);
    GroupChild::spawn(bin, command)
}

#[test]
fn a_restarted_controller_re_attaches() {
    let _ = runtime_support::bin_dir();
    let out = runtime_support::out_dir("reattach");
    let prefix = runtime_support::prefix("reattach");
    let o = out.display().to_string();
    let ctrl_a_out = out.join("a").display().to_string();
    let ctrl_b_out = out.join("b").display().to_string();
    let ctrl_args = |dir: &str| {
        vec![
            "--run-prefix".to_string(),
            prefix.clone(),
            "--tcu-mode".into(),
            "schedule".into(),
            "--out".into(),
            dir.to_string(),
        ]
    };
    let a_args = ctrl_args(&ctrl_a_out);
    let mut ctrl_a = spawn(
        "ctrl-rt",
        &a_args.iter().map(String::as_str).collect::<Vec<_>>(),
        &out.join("ctrl-a.log"),
    );
    let mut plant = spawn(
        "plant-rt",
        &[
            "--run-prefix",
            &prefix,
            "--mode",
            "real-time",
            "--initial-gear",
            "1",
            "--initial-speed-mps",
            "5",
            "--trace",
            "constant:5",
            "--duration-s",
            "2.5",
            "--out",
            &o,
        ],
        &out.join("plant.log"),
    );
    let b_args = ctrl_args(&ctrl_b_out);
    let b_log = out.join("ctrl-b.log");
    let plant_log = out.join("plant.log");
    // Kill A once the plant has applied one of its commands (a row driven by a voltage,
    // on time: none of the runtime's safe-state, held or watchdog bits), so that both
    // controllers' commands were applied.
    runtime_support::wait_for_log_line(&plant_log, "plant-rt: running", Duration::from_secs(60));
    let runtime_bits =
        ipc_types::FAULT_SAFE_STATE | ipc_types::FAULT_COMMAND_HELD | ipc_types::FAULT_WATCHDOG;
    runtime_support::wait_for_row(
        &out.join("trajectory.csv"),
        |row| row.voltage_v != [0.0; 3] && row.fault_flags & runtime_bits == 0,
        Duration::from_secs(60),
    );
    ctrl_a.signal(libc::SIGKILL);
    ctrl_a.wait_within(Duration::from_secs(60));
    // Start B once the plant has taken its safe state without A (its trajectory shows it),
    // so that B's answers are a re-attachment.
    runtime_support::wait_for_row(
        &out.join("trajectory.csv"),
        |row| row.fault_flags & ipc_types::FAULT_SAFE_STATE != 0,
        Duration::from_secs(60),
    );
    let mut ctrl_b = spawn(
        "ctrl-rt",
        &b_args.iter().map(String::as_str).collect::<Vec<_>>(),
        &b_log,
    );
    let plant_status = plant.wait_within(Duration::from_secs(180)).status;
    let b_status = ctrl_b.wait_within(Duration::from_secs(60)).status;
    let b_pid = ctrl_b.id();
    assert!(plant_status.success(), "plant: {plant_status:?}");
    assert!(
        b_status.success(),
        "controller B: {b_status:?} (should exit on the plant's finish)"
    );

    let report = runtime_support::json(&out.join("plant-report.json"));
    let safety = &report["safety"];
    assert!(safety["safe_state_entries"].as_u64().unwrap() >= 1);
    assert!(safety["reattachments"].as_u64().unwrap() >= 1, "{safety}");
    assert_eq!(safety["ended_in_safe_state"], false);
    let pids: Vec<u64> = safety["controller_pids"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p.as_u64().unwrap())
        .collect();
    assert_eq!(
        pids.len(),
        2,
        "commands of both controllers applied: {pids:?}"
    );
    assert_eq!(pids[1], u64::from(b_pid));
    let last = safety["events"].as_array().unwrap().last().unwrap().clone();
    assert_eq!(last["kind"], "reattached");
    assert_eq!(last["controller_pid"], u64::from(b_pid));
    // After re-attaching, B's voltages drive the plant again.
    let rows = runtime_support::rows(&out.join("trajectory.csv"));
    let from = last["tick"].as_u64().unwrap() as usize;
    assert!(rows[from..].iter().any(|r| r.voltage_v != [0.0; 3]));
    let b = runtime_support::json(&out.join("b").join("ctrl-report.json"));
    assert!(b["commands_sent"].as_u64().unwrap() > 100);
    assert_eq!(b["ended"], "finished");
}

#[test]
fn leftovers_of_a_killed_run_do_not_block_the_next_run_with_the_same_prefix() {
    let _ = runtime_support::bin_dir();
    let out = runtime_support::out_dir("leftovers");
    let prefix = runtime_support::prefix("leftovers");
    let o = out.join("crashed").display().to_string();
    let mut ctrl = spawn(
        "ctrl-rt",
        &["--run-prefix", &prefix, "--out", &o],
        &out.join("ctrl-crashed.log"),
    );
    let mut plant = spawn(
        "plant-rt",
        &[
            "--run-prefix",
            &prefix,
            "--mode",
            "real-time",
            "--trace",
            "constant:5",
            "--initial-speed-mps",
            "5",
            "--duration-s",
            "30",
            "--out",
            &o,
        ],
        &out.join("plant-crashed.log"),
    );
    // Both die by SIGKILL mid-run (once the plant says it runs: both have their iceoryx2
    // nodes, ports and shared memory, which stay behind).
    runtime_support::wait_for_log_line(
        &out.join("plant-crashed.log"),
        "plant-rt: running",
        Duration::from_secs(60),
    );
    plant.signal(libc::SIGKILL);
    ctrl.signal(libc::SIGKILL);
    plant.wait_within(Duration::from_secs(60));
    ctrl.wait_within(Duration::from_secs(60));

    let mut run = RunSettings::new(
        Scenario::shift_1_2().expect("built-in scenario"),
        ControllerKind::Pid,
    );
    run.duration_s = Some(0.5);
    let mut settings = LaunchSettings::new(run, RunMode::LockStep, out.join("next"));
    settings.programs = ChildPrograms::Dir(runtime_support::bin_dir());
    settings.run_prefix = Some(prefix);
    settings.run_timeout = Some(Duration::from_secs(120));
    let outcome = Launch::start(settings, ShutdownFlag::new()).finish(Duration::from_secs(180));
    assert_eq!(outcome.plant.code, Some(0), "{:?}", outcome.plant);
    assert_eq!(
        outcome.ctrl.as_ref().expect("ctrl-rt ran").code,
        Some(0),
        "{:?}",
        outcome.ctrl
    );
    assert_eq!(outcome.report.trajectory_rows, 500);
    assert_eq!(report_json(&outcome.report)["deadline"]["misses"], 0);
}
