//! The exit-code table (README "Exit codes"), end to end through the `amt-hil` binary: each
//! code from a run that ends that way, the report's `exit` section agreeing with it, and
//! the precedence when several apply (a death before a child's own code, a child's own code
//! before a shift that did not complete, an interruption before a death).
//!
//! Codes checked elsewhere through the binary: 2 (bad values, `runtime_integrity.rs`
//! `bad_values_are_refused_up_front_with_the_config_exit_code`), 3 and 5 (a too-short run,
//! the run timeout: `a_short_run_and_a_timed_out_run_have_their_exit_codes`), 7 (the `stop`
//! policy: `the_stop_policy_ends_the_run_at_the_first_miss_with_its_exit_code`). The code of
//! 8 is the controller's own (`ctrl-rt`'s command line: `ctrl-rt/tests/node_plant_watch.rs`);
//! at the launcher it is what the controller reports beside the plant's death (4). 9 needs
//! a second process under the launch's run prefix, which is unique per launch and not a
//! flag of the binary: it is checked through the launcher's library call with the real
//! child processes.
//!
//! Every process runs in its own process group under a watchdog (`tests::process`); no
//! speed is asserted.

mod runtime_support;

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use hil_rt::process::ExitCode;
use runtime_support::OutDir;
use tests::process::GroupChild;

/// Generous: a hang, not a slow machine, is what it catches.
const LIMIT: Duration = Duration::from_secs(180);

/// `amt-hil <args> --out <out>` in its own process group, its output captured.
fn start(out: &OutDir, args: &[&str]) -> GroupChild {
    let mut command = Command::new(runtime_support::bin_dir().join("amt-hil"));
    command
        .args(args)
        .arg("--out")
        .arg(out.path())
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    GroupChild::spawn("amt-hil", command)
}

/// Runs `amt-hil <args>` to its end and checks its exit code is `want`, that the report
/// written says so (two-process runs) and that the non-zero code is named on stderr;
/// returns `report.json`.
fn run_expecting(out: &OutDir, args: &[&str], want: ExitCode) -> serde_json::Value {
    let output = start(out, args).output(LIMIT);
    finished_with(out, &output, want)
}

/// Checks a finished run's exit code against `want` (see [`run_expecting`]).
fn finished_with(out: &OutDir, output: &std::process::Output, want: ExitCode) -> serde_json::Value {
    let stdout = String::from_utf8_lossy(&output.stdout);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(
        output.status.code(),
        Some(want.code()),
        "wanted {} ({}):\n{stdout}\n{stderr}",
        want.code(),
        want.name()
    );
    if want != ExitCode::Success {
        let line = format!("amt-hil: exit code {} ({})", want.code(), want.name());
        assert!(stderr.contains(&line), "{line:?} not in {stderr}");
    }
    let path = out.join("report.json");
    if !path.exists() {
        return serde_json::Value::Null;
    }
    let report = runtime_support::json(&path);
    assert_eq!(report["exit"]["code"], want.code(), "{}", report["exit"]);
    assert_eq!(report["exit"]["name"], want.name(), "{}", report["exit"]);
    report
}

/// The one process whose command line names `role` and the run's output folder.
fn child_pid(role: &str, out: &Path) -> i32 {
    let folder = out.display().to_string();
    let pids = runtime_support::find_processes(&[role, &folder]);
    assert_eq!(pids.len(), 1, "{role} of {folder}: {pids:?}");
    pids[0]
}

/// Process `pid`'s state letter (`/proc/<pid>/stat`), if it exists.
fn process_state(pid: i32) -> Option<char> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    stat[stat.rfind(')')? + 1..].trim_start().chars().next()
}

/// 0: both processes finished normally and the shift completed.
#[test]
fn a_completed_shift_is_success_0() {
    let out = runtime_support::out_dir("exit-0");
    let report = run_expecting(&out, &["--duration-s", "1.5"], ExitCode::Success);
    assert_eq!(report["shift"]["completed"], true);
}

/// 1: a runtime error, here an output folder that cannot be created (its parent is a
/// file; refused for root too): the message names the folder, nothing is started.
#[test]
fn an_output_folder_that_cannot_be_written_is_an_error_1() {
    let base = runtime_support::out_dir("exit-1");
    let file = base.join("a-file");
    std::fs::write(&file, "not a folder").expect("write");
    let out = file.join("out");
    let mut command = Command::new(runtime_support::bin_dir().join("amt-hil"));
    command.args(["--duration-s", "1.5", "--out"]).arg(&out);
    let output = tests::process::output_within("amt-hil", command, LIMIT);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(
        output.status.code(),
        Some(ExitCode::Error.code()),
        "{stderr}"
    );
    assert!(
        stderr.contains(&format!("error: creating {}", out.display())),
        "{stderr}"
    );
    assert!(!out.exists());
}

/// 4: a controller that panics (the rehearsed crash, exit 101) is a child that died. In
/// lock-step the plant notices, takes its safe state and ends the run with its own code 6;
/// the death comes first in the precedence.
#[test]
fn a_controller_that_panics_is_a_child_that_died_4_before_the_plants_own_code() {
    let out = runtime_support::out_dir("exit-4");
    let report = run_expecting(
        &out,
        &[
            "--duration-s",
            "2",
            "--set",
            "ctrl-rt.rehearsal.panic_after_answers=300",
        ],
        ExitCode::ChildDied,
    );
    let ctrl = &report["children"]["ctrl"];
    assert_eq!(ctrl["code"], 101, "Rust's panic exit code: {ctrl}");
    assert_eq!(ctrl["died_early"], true, "{ctrl}");
    let plant = &report["children"]["plant"];
    assert_eq!(plant["code"], ExitCode::SafeState.code(), "{plant}");
    assert_eq!(plant["died_early"], false, "{plant}");
    assert_eq!(report["plant_process"]["ended"], "controller_lost");
    assert!(
        report["ctrl_process"].is_null(),
        "a dead controller writes no report"
    );
    let log = std::fs::read_to_string(out.join("ctrl-rt.log")).expect("ctrl-rt.log");
    assert!(log.contains("rehearsed crash after 300 answers"), "{log}");
}

/// 6: every answer 20 ms late (past the plant's 10 ms watchdog and every command window)
/// with the `safe-state` policy: the plant takes its safe state and ends the run in it. Its
/// own code comes before the shift that did not complete (3).
#[test]
fn a_controller_past_the_watchdog_ends_the_run_in_the_safe_state_6() {
    let out = runtime_support::out_dir("exit-6");
    let report = run_expecting(
        &out,
        &[
            "--mode",
            "real-time",
            "--duration-s",
            "1",
            "--overrun-policy",
            "safe-state",
            "--ctrl-delay",
            "fixed:20000",
        ],
        ExitCode::SafeState,
    );
    let safety = &report["safety"];
    assert_eq!(safety["ended_in_safe_state"], true, "{safety}");
    assert!(safety["safe_state_entries"].as_u64() >= Some(1), "{safety}");
    assert_eq!(
        safety["reattachments"], 0,
        "no answer was ever on time: {safety}"
    );
    assert_eq!(report["shift"]["completed"], false);
    assert_eq!(
        report["children"]["plant"]["code"],
        ExitCode::SafeState.code()
    );
}

/// 4 with the controller's 8: the plant killed mid-run is a death (4); the controller,
/// which watches the plant's process, ends by itself with its own `plant_lost` (8), which
/// the report shows beside the death. (The controller's plant timeout is cut to 200 ms so
/// that it decides well before the launcher's 2 s end-of-run grace would stop it.)
#[test]
fn a_killed_plant_is_4_and_the_controller_reports_plant_lost_8() {
    let out = runtime_support::out_dir("exit-8");
    let launcher = start(
        &out,
        &[
            "--mode",
            "real-time",
            "--duration-s",
            "30",
            "--set",
            "ctrl-rt.plant_watch.plant_timeout_ms=200",
        ],
    );
    // Once the controller has answered a state (a row with the shift's phase, which comes
    // from its answer): before its first state the controller waits for a plant with its
    // 10 s start-up timeout, not the plant timeout.
    runtime_support::wait_for_row(
        &out.join("trajectory.csv"),
        |row| row.phase != 0,
        Duration::from_secs(60),
    );
    runtime_support::signal(child_pid("plant-rt", &out), libc::SIGKILL);
    let output = launcher.output(LIMIT);
    let report = finished_with(&out, &output, ExitCode::ChildDied);
    let plant = &report["children"]["plant"];
    assert_eq!(plant["died_early"], true, "{plant}");
    assert_eq!(plant["signal"], libc::SIGKILL, "{plant}");
    let ctrl = &report["children"]["ctrl"];
    assert_eq!(ctrl["code"], ExitCode::PlantLost.code(), "{ctrl}");
    assert_eq!(ctrl["stopped_by_launcher"], false, "{ctrl}");
    assert_eq!(report["ctrl_process"]["ended"], "plant_lost");
    assert_eq!(
        report["ctrl_process"]["exit_code"],
        ExitCode::PlantLost.code()
    );
}

/// 9: a controller already attached under the run prefix. The launch's own controller is
/// refused when it opens its ports and exits with 9; its plant waits for a controller in
/// vain and is stopped by the launcher, which passes the controller's code on. (Through
/// the launcher's library call: the binary's run prefix is unique per launch.)
#[test]
fn a_controller_already_attached_under_the_prefix_is_9() {
    use amt_hil::launch::{ChildPrograms, LaunchSettings};
    use amt_hil::{RunSettings, Scenario};
    use ctrl_rt::ControllerKind;
    use hil_rt::{RunMode, ShutdownFlag};

    let out = runtime_support::out_dir("exit-9");
    let prefix = runtime_support::prefix("exit-9");
    // The squatter: a controller's ports under the prefix, held by this test (open returns
    // once they exist, so there is nothing to wait for).
    let names = ipc_types::ServiceNames::new(&prefix).expect("prefix");
    let squatter = hil_rt::ipc::CtrlPorts::open(&names).expect("the first controller's ports");
    let mut run = RunSettings::new(
        Scenario::shift_1_2().expect("built-in scenario"),
        ControllerKind::Pid,
    );
    run.duration_s = Some(1.5);
    let mut settings = LaunchSettings::new(run, RunMode::LockStep, out.to_path_buf());
    settings.programs = ChildPrograms::Dir(runtime_support::bin_dir());
    settings.run_prefix = Some(prefix);
    settings.run_timeout = Some(Duration::from_secs(120));
    let outcome = runtime_support::Launch::start(settings, ShutdownFlag::new()).finish(LIMIT);
    drop(squatter);
    assert_eq!(
        outcome.exit,
        ExitCode::AlreadyAttached,
        "{:?}",
        outcome.ctrl
    );
    assert_eq!(
        outcome.ctrl.as_ref().expect("ctrl-rt ran").code,
        Some(ExitCode::AlreadyAttached.code())
    );
    assert!(outcome.plant.stopped_by_launcher, "{:?}", outcome.plant);
    let log = std::fs::read_to_string(out.join("ctrl-rt.log")).expect("ctrl-rt.log");
    assert!(
        log.contains("another controller is already attached"),
        "{log}"
    );
    assert_eq!(
        runtime_support::report_json(&outcome.report)["exit"]["name"],
        "already_attached"
    );
}

/// 130: a real SIGINT to the launcher (as Ctrl-C delivers it, here to the launcher alone:
/// it stops its children itself) gives the partial report and 130.
#[test]
fn a_sigint_to_the_launcher_is_130_with_a_partial_report() {
    let out = runtime_support::out_dir("exit-130");
    let launcher = start(&out, &["--mode", "real-time", "--duration-s", "30"]);
    // Once the run has rows (the plant streams them), so the partial report has some.
    runtime_support::wait_for_row(
        &out.join("trajectory.csv"),
        |_| true,
        Duration::from_secs(60),
    );
    launcher.signal(libc::SIGINT);
    let output = launcher.output(LIMIT);
    let report = finished_with(&out, &output, ExitCode::Interrupted);
    assert!(
        String::from_utf8_lossy(&output.stdout).contains("run interrupted: partial report written")
    );
    assert_eq!(report["children"]["interrupted"], true);
    assert_eq!(report["plant_process"]["ended"], "signal");
    let rows = report["trajectory_rows"].as_u64().expect("rows");
    assert!(rows > 0 && rows < 30_000, "{rows} rows: a partial run");
}

/// The precedence end to end: SIGINT while a child is dead gives 130, not 4. The launcher
/// is held (SIGSTOP) while the plant is killed, so both facts are there when it looks
/// again: the plant dead and not yet reaped, the interrupt pending.
#[test]
fn a_sigint_while_a_child_is_dead_is_130() {
    let out = runtime_support::out_dir("exit-130-dead");
    let launcher = start(&out, &["--mode", "real-time", "--duration-s", "30"]);
    // Once the run has rows: a plant that dies before it wrote anything is a launch that
    // failed (exit 1), another case.
    runtime_support::wait_for_row(
        &out.join("trajectory.csv"),
        |_| true,
        Duration::from_secs(60),
    );
    let plant = child_pid("plant-rt", &out);
    launcher.signal(libc::SIGSTOP);
    runtime_support::signal(plant, libc::SIGKILL);
    // Dead: a zombie its stopped parent has not reaped yet.
    let t0 = Instant::now();
    while process_state(plant) != Some('Z') {
        assert!(
            t0.elapsed() < Duration::from_secs(60),
            "the plant did not die"
        );
        std::thread::sleep(Duration::from_millis(2));
    }
    launcher.signal(libc::SIGINT);
    launcher.signal(libc::SIGCONT);
    let output = launcher.output(LIMIT);
    let report = finished_with(&out, &output, ExitCode::Interrupted);
    let dead = &report["children"]["plant"];
    assert_eq!(
        dead["died_early"], true,
        "the plant's death was seen: {dead}"
    );
    assert_eq!(dead["signal"], libc::SIGKILL, "{dead}");
    assert_eq!(report["children"]["interrupted"], true);
}
