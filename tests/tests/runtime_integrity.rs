//! Run integrity: a run that went wrong never looks like one that went right.
//!
//! Late answers are misses (a controller delayed on purpose), a dead plant still leaves a
//! report that names the death, a lock-step controller's death reaches the safe state, a
//! stopped (SIGSTOP) controller is a stall and not a death, Ctrl-C gives a partial report and
//! its exit code, bad values are refused before anything starts, a second controller under
//! the same run prefix is refused, and a NaN voltage over IPC is counted and never applied.
//! No speed is asserted; every wait is bounded by a watchdog.

mod runtime_support;

use crate::runtime_support::{Launch, OutDir, report_json};
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::time::Duration;

use amt_hil::launch::{ChildPrograms, LaunchOutcome, LaunchSettings};
use amt_hil::{RunSettings, Scenario};
use ctrl_rt::ControllerKind;
use hil_rt::RunMode;
use hil_rt::ShutdownFlag;
use hil_rt::process::ExitCode;
use tests::process::{GroupChild, output_within};
use tests::{join_within, with_watchdog};

/// A launch's settings (the PID, `duration_s` of `scenario` in `mode`, the standalone child
/// binaries, a run timeout) and its output folder.
fn settings(
    name: &str,
    scenario: Scenario,
    mode: RunMode,
    duration_s: f64,
) -> (LaunchSettings, OutDir) {
    let mut run = RunSettings::new(scenario, ControllerKind::Pid);
    run.duration_s = Some(duration_s);
    let out = runtime_support::out_dir(name);
    let mut s = LaunchSettings::new(run, mode, out.to_path_buf());
    s.programs = ChildPrograms::Dir(runtime_support::bin_dir());
    s.run_prefix = Some(runtime_support::prefix(name));
    s.run_timeout = Some(Duration::from_secs(150));
    (s, out)
}

/// Launches on a thread; calls `during(out_dir)` once the plant runs (it says so in its
/// log when the controller has attached and its clock runs); returns the outcome. A test
/// that fails meanwhile stops the launch (see [`Launch`]).
fn launch_and(
    settings: LaunchSettings,
    shutdown: ShutdownFlag,
    during: impl FnOnce(&std::path::Path),
) -> LaunchOutcome {
    let out = settings.out_dir.clone();
    let run = Launch::start(settings, shutdown);
    runtime_support::wait_for_log_line(
        &out.join("plant-rt.log"),
        "plant-rt: running",
        Duration::from_secs(60),
    );
    during(&out);
    run.finish(Duration::from_secs(240))
}

fn pid_of(role: &str, run_dir: &str) -> i32 {
    let pids = runtime_support::find_processes(&[role, run_dir]);
    assert_eq!(pids.len(), 1, "{role} {run_dir}: {pids:?}");
    pids[0]
}

fn u(v: &serde_json::Value) -> u64 {
    v.as_u64().unwrap_or_else(|| panic!("not a count: {v}"))
}

fn cause(deadline: &serde_json::Value, name: &str) -> u64 {
    deadline["causes"]
        .as_array()
        .expect("causes")
        .iter()
        .find(|c| c[0] == name)
        .map(|c| u(&c[1]))
        .unwrap_or_else(|| panic!("cause {name} missing"))
}

/// Every 10th answer is delayed past the command window (900 us of an 800 us window) but
/// not past the period: each of those answers is a miss with the cause "compute over
/// budget" (the delay counts as compute time), and none of them is applied as on time.
/// Every compute-over-budget miss is an answer whose compute time was over the budget:
/// on a quiet machine exactly the delayed ones; on a loaded one an answer preempted in its
/// compute may join them, which the plant's compute histogram shows.
#[test]
fn answers_after_the_window_are_misses_and_the_delayed_ones_are_compute_misses() {
    let (mut s, out) = settings(
        "delayed",
        Scenario::shift_1_2().expect("built-in scenario"),
        RunMode::RealTime,
        1.5,
    );
    s.ctrl_overrides.delay_answers = Some("every:10:900".parse().expect("delay"));
    let outcome = launch_and(s, ShutdownFlag::new(), |_| {});
    let d = &report_json(&outcome.report)["deadline"];
    let delayed = u(&report_json(&outcome.report)["ctrl_process"]["answers_delayed"]);
    assert!(delayed >= 100, "only {delayed} answers delayed");
    let compute = cause(d, "compute_over_budget");
    // The last delayed answer may come after the plant's end.
    assert!(
        compute + 1 >= delayed,
        "compute-over-budget misses {compute}, delayed answers {delayed}"
    );
    // The answers the plant received with a compute time over the budget (the plant's
    // `compute_budget_fraction` of its window).
    let plant = outcome.plant_report().expect("the plant's report");
    let fraction = plant_rt::node::NodeConfig::default_embedded()
        .expect("plant-rt config")
        .real_time
        .compute_budget_fraction;
    let budget_ns = (plant.command_window_ns as f64 * fraction) as u64;
    let histogram = runtime_support::hlog_histogram(&out.join("plant-compute.hlog"));
    let over = histogram.count_between(budget_ns + 1, histogram.max().max(budget_ns + 1));
    assert!(
        compute <= over && over + 1 >= delayed,
        "compute-over-budget misses {compute}, answers over the {budget_ns} ns budget {over}, \
         delayed answers {delayed}"
    );
    assert!(u(&d["misses"]) >= compute);
    // The worst miss is at least the delay minus the window late.
    let worst = &d["worst_miss"];
    assert!(u(&worst["lateness_ns"]) >= 50_000, "{worst}");
    assert!(d["longest_miss_run"].as_u64().is_some());
}

/// The plant dies by SIGKILL mid-run: report.json is still built from what is known (the
/// trajectory streamed so far, the controller's report), the plant is named as DIED, and the
/// exit code says a child died.
#[test]
fn a_killed_plant_still_gives_a_report_that_names_the_death() {
    let (s, _out) = settings(
        "plantkill",
        Scenario::shift_1_2().expect("built-in scenario"),
        RunMode::RealTime,
        4.0,
    );
    // The children's command line names the run by its specification's folder.
    let run_dir = s.out_dir.display().to_string();
    let outcome = launch_and(s, ShutdownFlag::new(), move |_| {
        std::thread::sleep(Duration::from_millis(600));
        runtime_support::signal(pid_of("plant-rt", &run_dir), libc::SIGKILL);
    });
    assert!(outcome.plant.died_early, "{:?}", outcome.plant);
    assert_eq!(outcome.plant.signal, Some(libc::SIGKILL));
    assert!(
        !outcome.ctrl.as_ref().expect("ctrl-rt ran").died_early,
        "blame only the plant: {:?}",
        outcome.ctrl
    );
    assert!(outcome.plant_report().is_none());
    assert_eq!(outcome.exit, ExitCode::ChildDied);
    // The trajectory up to the death: more than the first flush, less than the whole run.
    let rows = outcome.report.trajectory_rows;
    assert!((100..4000).contains(&rows), "{rows} rows");
    let table = amt_hil::report::deadline_table(&outcome.report);
    assert!(table.contains("plant-rt (pid"), "{table}");
    assert!(table.contains("DIED during the run"), "{table}");
    assert_eq!(
        report_json(&outcome.report)["children"]["plant_report_missing"],
        true
    );
    assert_eq!(report_json(&outcome.report)["exit"]["name"], "child_died");
}

/// Lock-step: when the controller dies, the plant notices (its process is gone), records the
/// loss, enters its safe state and ends the run itself; the report says so.
#[test]
fn a_lock_step_controller_death_reaches_the_safe_state() {
    let (s, _out) = settings(
        "lsdeath",
        Scenario::ftp75().expect("built-in scenario"),
        RunMode::LockStep,
        600.0,
    );
    // The children's command line names the run by its specification's folder.
    let run_dir = s.out_dir.display().to_string();
    let outcome = launch_and(s, ShutdownFlag::new(), move |_| {
        std::thread::sleep(Duration::from_millis(300));
        runtime_support::signal(pid_of("ctrl-rt", &run_dir), libc::SIGKILL);
    });
    assert!(
        outcome.ctrl.as_ref().expect("ctrl-rt ran").died_early,
        "{:?}",
        outcome.ctrl
    );
    assert_eq!(outcome.exit, ExitCode::ChildDied);
    let plant = outcome.plant_report().expect("the plant's report");
    assert_eq!(plant.ended, plant_rt::node::PlantEnd::ControllerLost);
    assert!(
        !outcome.plant.stopped_by_launcher,
        "the plant ended by itself"
    );
    assert_eq!(outcome.plant.code, Some(ExitCode::SafeState.code()));
    assert_eq!(plant.safety.safe_state_entries, 1);
    assert!(plant.safety.ended_in_safe_state);
    assert_eq!(
        plant.safety.events[0].reason,
        Some(hil_rt::safety::SafetyReason::ControllerLost)
    );
    assert!(plant.ticks_run < plant.ticks_planned);
}

/// SIGSTOP of the controller for 50 ms and then for 2 s (real time): both stalls are
/// counted as misses, the long one takes the plant to its safe state and it re-attaches
/// afterwards; the controller is not reported dead and does not give up on the plant.
#[test]
fn a_stopped_controller_is_a_stall_with_misses_not_a_death() {
    let (s, _out) = settings(
        "sigstop",
        Scenario::shift_1_2().expect("built-in scenario"),
        RunMode::RealTime,
        4.0,
    );
    // The children's command line names the run by its specification's folder.
    let run_dir = s.out_dir.display().to_string();
    let out_dir = s.out_dir.clone();
    let outcome = launch_and(s, ShutdownFlag::new(), move |_| {
        let ctrl = pid_of("ctrl-rt", &run_dir);
        std::thread::sleep(Duration::from_millis(200));
        runtime_support::signal(ctrl, libc::SIGSTOP);
        std::thread::sleep(Duration::from_millis(50));
        runtime_support::signal(ctrl, libc::SIGCONT);
        std::thread::sleep(Duration::from_millis(300));
        runtime_support::signal(ctrl, libc::SIGSTOP);
        std::thread::sleep(Duration::from_secs(2));
        runtime_support::signal(ctrl, libc::SIGCONT);
    });
    assert!(
        !outcome.ctrl.as_ref().expect("ctrl-rt ran").died_early,
        "{:?}",
        outcome.ctrl
    );
    assert!(!outcome.plant.died_early, "{:?}", outcome.plant);
    let plant = outcome.plant_report().expect("the plant's report");
    // 2.05 s of stops at 1 kHz: well over a thousand missed deadlines (a lower bound).
    assert!(
        plant.deadline.misses >= 1500,
        "{} misses",
        plant.deadline.misses
    );
    assert!(plant.deadline.longest_miss_run >= 1000);
    assert!(plant.safety.safe_state_entries >= 1);
    assert!(plant.safety.reattachments >= 1, "{:?}", plant.safety);
    assert_eq!(
        report_json(&outcome.report)["ctrl_process"]["ended"],
        "finished"
    );
    // The trajectory's fault_flags column carries the runtime's bits of those ticks.
    let flags: Vec<u32> = runtime_support::rows(&out_dir.join("trajectory.csv"))
        .iter()
        .map(|r| r.fault_flags)
        .collect();
    let with = |bit: u32| flags.iter().filter(|f| *f & bit != 0).count();
    assert!(with(ipc_types::FAULT_SAFE_STATE) >= 1, "no safe-state row");
    assert!(
        with(ipc_types::FAULT_COMMAND_HELD) >= 1,
        "no held-command row"
    );
    assert!(
        with(ipc_types::FAULT_SAFE_STATE) < flags.len(),
        "always in the safe state"
    );
}

/// Ctrl-C (the launcher's shutdown flag, as its SIGINT handler raises it): both children stop
/// cleanly, the partial report is written, and the exit code is 130.
#[test]
fn an_interrupt_gives_a_partial_report_and_its_exit_code() {
    let (s, _out) = settings(
        "sigint",
        Scenario::shift_1_2().expect("built-in scenario"),
        RunMode::RealTime,
        30.0,
    );
    let shutdown = ShutdownFlag::new();
    let flag = shutdown.clone();
    let outcome = launch_and(s, shutdown, move |_| {
        std::thread::sleep(Duration::from_millis(500));
        flag.raise();
    });
    assert!(outcome.interrupted);
    assert_eq!(outcome.exit, ExitCode::Interrupted);
    assert_eq!(ExitCode::Interrupted.code(), 130);
    let plant = outcome.plant_report().expect("the plant's report");
    assert_eq!(plant.ended, plant_rt::node::PlantEnd::Signal);
    assert!(plant.ticks_run > 0 && plant.ticks_run < plant.ticks_planned);
    assert_eq!(outcome.report.trajectory_rows, plant.trajectory.rows);
}

/// `amt-hil <args> --out <a fresh folder>` under the watchdog (its process group killed
/// past `limit`).
fn amt_hil(args: &[&str], limit: Duration) -> std::process::Output {
    let out = runtime_support::out_dir(&format!("cli-{}", args.join("-").replace('/', "_")));
    let mut all: Vec<std::ffi::OsString> = args.iter().map(Into::into).collect();
    all.extend(["--out".into(), out.as_os_str().to_owned()]);
    runtime_support::run_amt_hil(all, limit)
}

/// Bad values are refused before anything is spawned, with the key named and exit code 2.
#[test]
fn bad_values_are_refused_up_front_with_the_config_exit_code() {
    // Build (or check) the binaries outside the watchdogs.
    let _ = runtime_support::bin_dir();
    for (args, needle) in [
        (&["--rate-hz", "0"][..], "rate"),
        (&["--rate-hz", "1e9"][..], "rate"),
        (&["--controller-divisor", "0"][..], "controller_divisor"),
        (&["--log-every", "0"][..], "log_every"),
        (&["--duration-s", "1e300"][..], "duration"),
        (&["--duration-s", "nan"][..], "duration"),
        (&["--settle-s", "nan"][..], "settle_s"),
        (&["--run-timeout-s", "-1"][..], "run-timeout-s"),
        (&["--run-timeout-s", "nan"][..], "run-timeout-s"),
        (&["--command-wait", "sometimes"][..], "command-wait"),
        (&["--ctrl-fifo-priority", "200"][..], "fifo"),
        (&["--ctrl-delay", "every:0:5"][..], "delay"),
        (
            &["--plant-config", "/nonexistent/plant.toml"][..],
            "/nonexistent/plant.toml",
        ),
        // `--set` overrides: a bad value, a misspelt key, an unknown document, a node
        // configuration in-process, and bad values for either child's node configuration
        // (checked by the child's own validator before anything is spawned).
        (
            &["--set", "plant.clutch.clamp_force_n=-1"][..],
            "clutch.clamp_force_n",
        ),
        (&["--set", "ctrl.pid.clutch.position.kpp=3"][..], "kpp"),
        (&["--set", "mpc.mpc.horizon_steps=0"][..], "horizon_steps"),
        (&["--set", "plnt.clutch.x=1"][..], "plnt"),
        (&["--set", "noequals"][..], "document.key=value"),
        (
            &[
                "--mode",
                "in-process",
                "--set",
                "ctrl-rt.wait.lock_step=event",
            ][..],
            "two-process",
        ),
        (&["--set", "plant-rt.run.rate_hz=0"][..], "rate_hz"),
        (
            &["--set", "ctrl-rt.wait.lock_step=sometimes"][..],
            "sometimes",
        ),
    ] {
        let output = amt_hil(args, Duration::from_secs(60));
        let stderr = String::from_utf8_lossy(&output.stderr);
        assert_eq!(
            output.status.code(),
            Some(ExitCode::Config.code()),
            "{args:?}: {stderr}"
        );
        assert!(
            stderr.to_lowercase().contains(needle),
            "{args:?}: {needle:?} not named in {stderr}"
        );
    }
}

/// `--set` overrides reach both children: a lock-step run with the MPC's horizon and the
/// controller's wait changed gives the same trajectory as the in-process run with the same
/// override (and not the default one's), and the controller reports the wait it used. A
/// partial configuration file changes only its keys.
#[test]
fn set_overrides_and_partial_files_reach_both_processes() {
    let _ = runtime_support::bin_dir();
    let dir = runtime_support::out_dir("set-overrides");
    let file = dir.join("horizon.toml");
    std::fs::write(&file, "[mpc]\nhorizon_steps = 10\n").expect("write");
    // Runs amt-hil with the MPC into `dir/<name>` and returns its trajectory hash.
    let run = |name: &str, args: &[&str]| -> (String, PathBuf) {
        let out = dir.join(name);
        let args: Vec<String> = ["--controller", "mpc", "--out"]
            .iter()
            .map(|s| s.to_string())
            .chain([out.display().to_string()])
            .chain(args.iter().map(|s| s.to_string()))
            .collect();
        let output = runtime_support::run_amt_hil(&args, Duration::from_secs(120));
        let stdout = String::from_utf8_lossy(&output.stdout).into_owned();
        let stderr = String::from_utf8_lossy(&output.stderr);
        assert_eq!(output.status.code(), Some(0), "{name}: {stdout}{stderr}");
        let hash = stdout
            .lines()
            .find_map(|l| l.strip_prefix("trajectory_sha256 ").map(str::to_owned))
            .expect("hash line");
        (hash, out)
    };
    let (default, _) = run("default", &["--mode", "in-process"]);
    let (in_process, _) = run(
        "in-process",
        &["--mode", "in-process", "--set", "mpc.mpc.horizon_steps=10"],
    );
    assert_ne!(in_process, default, "the override changed nothing");
    let (lock_step, out) = run(
        "lock-step",
        &[
            "--mode",
            "lock-step",
            "--set",
            "mpc.mpc.horizon_steps=10",
            "--set",
            "ctrl-rt.wait.lock_step=event",
        ],
    );
    assert_eq!(lock_step, in_process);
    let report = runtime_support::json(&out.join("report.json"));
    assert_eq!(report["ctrl_process"]["wait_strategy"], "event");
    assert_eq!(report["mpc"]["horizon"], 10);
    // A file holding one key: the rest comes from the embedded defaults.
    let file = file.display().to_string();
    let (from_file, _) = run(
        "from-file",
        &["--mode", "in-process", "--mpc-config", file.as_str()],
    );
    assert_eq!(from_file, in_process);
    // A bad value in the user's file names the file, the document and the key.
    let bad = dir.join("bad-plant.toml");
    std::fs::write(&bad, "[clutch]\nclamp_force_n = -1\n").expect("write");
    let bad_arg = bad.display().to_string();
    let output = runtime_support::run_amt_hil(
        ["--mode", "in-process", "--plant-config", bad_arg.as_str()],
        Duration::from_secs(60),
    );
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(
        output.status.code(),
        Some(ExitCode::Config.code()),
        "{stderr}"
    );
    let named = format!(
        "--plant-config {}: plant: clutch.clamp_force_n",
        bad.display()
    );
    assert!(stderr.contains(&named), "{named:?} not in {stderr}");
}

/// The overrun policy `hold`, end to end (real time, a controller that stalls 20 ms on
/// every 300th answer, i.e. three times during the shift): each stall is a run of misses
/// far longer than the `safe-state` policy's `max_consecutive_misses`, and the plant holds
/// the last command through it without taking its safe state; the shift completes and the
/// run exits 0. The watchdog, the one way to the safe state `hold` keeps, is set to 200 ms
/// (ten times a stall) so that only the misses are tested.
#[test]
fn the_hold_policy_holds_through_misses_without_a_safe_state() {
    let out = runtime_support::out_dir("hold");
    let mut args: Vec<std::ffi::OsString> = [
        "--mode",
        "real-time",
        "--duration-s",
        "1.5",
        "--overrun-policy",
        "hold",
        "--ctrl-delay",
        "every:300:20000",
        "--set",
        "plant-rt.safety.watchdog_ms=200",
        "--out",
    ]
    .iter()
    .map(Into::into)
    .collect();
    args.push(out.as_os_str().to_owned());
    let output = runtime_support::run_amt_hil(args, Duration::from_secs(120));
    let stdout = String::from_utf8_lossy(&output.stdout);
    assert_eq!(
        output.status.code(),
        Some(ExitCode::Success.code()),
        "{stdout}\n{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let report = runtime_support::json(&out.join("report.json"));
    let safety = &report["safety"];
    assert_eq!(safety["policy"], "hold", "{safety}");
    assert_eq!(safety["safe_state_entries"], 0, "{safety}");
    assert_eq!(safety["ended_in_safe_state"], false, "{safety}");
    let d = &report["deadline"];
    let max_misses = plant_rt::node::NodeConfig::default_embedded()
        .expect("plant-rt config")
        .safety
        .max_consecutive_misses;
    assert!(
        u(&d["longest_miss_run"]) >= u64::from(max_misses),
        "a stall shorter than the safe-state policy's limit tests nothing: {d}"
    );
    // Every miss held the last command (a held tick per missed deadline, at least).
    assert!(
        u(&safety["held_ticks"]) >= u(&d["longest_miss_run"]),
        "{safety}"
    );
    assert!(u(&report["ctrl_process"]["answers_delayed"]) >= 3);
    assert_eq!(report["shift"]["completed"], true);
}

/// The overrun policy `stop` ends the run at the first miss, writes the report, and gives its
/// own exit code.
#[test]
fn the_stop_policy_ends_the_run_at_the_first_miss_with_its_exit_code() {
    let _ = runtime_support::bin_dir();
    let output = amt_hil(
        &[
            "--mode",
            "real-time",
            "--overrun-policy",
            "stop",
            "--ctrl-delay",
            "every:50:900",
        ],
        Duration::from_secs(120),
    );
    let stdout = String::from_utf8_lossy(&output.stdout);
    assert_eq!(
        output.status.code(),
        Some(ExitCode::StoppedOnMiss.code()),
        "{stdout}\n{}",
        String::from_utf8_lossy(&output.stderr)
    );
    assert!(stdout.contains("STOPPED by the overrun policy"), "{stdout}");
}

/// One controller and one plant per run prefix: a second ctrl-rt or plant-rt is refused with a
/// clear message and its own exit code, and the first one is unaffected.
#[test]
fn a_second_controller_or_plant_under_the_same_prefix_is_refused() {
    let bins = runtime_support::bin_dir();
    let out = runtime_support::out_dir("second-ctrl");
    let prefix = runtime_support::prefix("second-ctrl");
    // Each process in its own group (killed on drop if an assertion fails first), its
    // stderr into `<name>.log`.
    let start = |program: &str, name: &str, args: &[&str]| {
        let mut command = Command::new(bins.join(program));
        command
            .args(["--run-prefix", &prefix])
            .args(args)
            .arg("--out")
            .arg(out.join(name))
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(out.join(format!("{name}.log"))).expect("log"));
        GroupChild::spawn(name, command)
    };
    let plant_args = [
        "--mode",
        "real-time",
        "--trace",
        "constant:5",
        "--duration-s",
        "3",
    ];
    let mut first = start("ctrl-rt", "a", &[]);
    let mut first_plant = start("plant-rt", "plant-a", &plant_args);
    // The first pair holds the prefix's ports once the plant says it runs (the controller
    // has attached).
    runtime_support::wait_for_log_line(
        &out.join("plant-a.log"),
        "plant-rt: running",
        Duration::from_secs(60),
    );
    for (role, program, name, args) in [
        ("controller", "ctrl-rt", "b", &[][..]),
        ("plant", "plant-rt", "plant-b", &plant_args[..]),
    ] {
        let mut second = start(program, name, args);
        let exit = second.wait_within(Duration::from_secs(60));
        let stderr = std::fs::read_to_string(out.join(format!("{name}.log"))).expect("log");
        assert_eq!(
            exit.status.code(),
            Some(ExitCode::AlreadyAttached.code()),
            "{role}: {stderr}"
        );
        assert!(
            stderr.contains(&format!("another {role} is already attached")),
            "{stderr}"
        );
    }
    // The first pair runs its 3 s scenario to the end, undisturbed (a noisy machine may
    // end it in the safe state, but it finishes), and the controller ends with the plant.
    let status = first_plant.wait_within(Duration::from_secs(60)).status;
    assert!(
        [ExitCode::Success.code(), ExitCode::SafeState.code()]
            .contains(&status.code().unwrap_or(-1)),
        "first plant: {status:?}"
    );
    let status = first.wait_within(Duration::from_secs(60)).status;
    assert!(status.success(), "first controller: {status:?}");
}

/// The rest of the exit-code table: a run too short for the shift is 3, a run stopped by
/// the run timeout is 5.
#[test]
fn a_short_run_and_a_timed_out_run_have_their_exit_codes() {
    let _ = runtime_support::bin_dir();
    let cases: [(&[&str], ExitCode); 2] = [
        (&["--duration-s", "0.3"], ExitCode::ShiftNotCompleted),
        (
            &[
                "--mode",
                "real-time",
                "--duration-s",
                "60",
                "--run-timeout-s",
                "1.5",
            ],
            ExitCode::TimedOut,
        ),
    ];
    for (args, want) in cases {
        let output = amt_hil(args, Duration::from_secs(120));
        assert_eq!(
            output.status.code(),
            Some(want.code()),
            "{args:?}: {}",
            String::from_utf8_lossy(&output.stderr)
        );
    }
}

/// A controller that answers every state with a NaN clutch voltage and an infinite shift
/// voltage: the plant node rejects both (0 V on those motors), counts every such command as
/// invalid, logs the voltage it applied, and applies the finite select voltage as sent.
#[test]
fn a_non_finite_voltage_over_ipc_is_counted_and_zero_volts_applied() {
    use ipc_types::{ActuatorCommand, SCHEMA_VERSION};

    const TICKS: u64 = 300;
    let prefix = runtime_support::prefix("nan-cmd");
    let out = runtime_support::out_dir("nan-cmd");
    let names = ipc_types::ServiceNames::new(&prefix).expect("prefix");
    let mut sequence = 0;
    let controller =
        runtime_support::spawn_client(names, std::process::id(), 1, move |ports, state| {
            sequence += 1;
            ports
                .publish_command(ActuatorCommand {
                    schema_version: SCHEMA_VERSION,
                    answers_tick: state.tick,
                    sequence,
                    voltage_v: [f64::NAN, 1.5, f64::INFINITY],
                    controller_pid: std::process::id(),
                    state_publish_ns: state.publish_ns,
                    publish_ns: hil_rt::monotonic_now_ns(),
                    ..ActuatorCommand::default()
                })
                .expect("command");
            true
        });
    let csv = out.join("trajectory.csv");
    let report = runtime_support::run_plant_node(prefix, TICKS, Some(csv.clone()), |_| {});
    join_within("controller", controller, Duration::from_secs(60));
    assert_eq!(report.ticks_run, TICKS);
    assert_eq!(report.safety.invalid_commands, TICKS);
    let rows = runtime_support::rows(&csv);
    assert_eq!(rows.len() as u64, TICKS);
    // From the first applied command on (tick 0's row shows the initial 0 V).
    for row in &rows[1..] {
        assert_eq!(row.voltage_v, [0.0, 1.5, 0.0], "t = {}", row.time_s);
    }
    assert!(
        rows.iter()
            .all(|r| r.position_m.iter().all(|p| p.is_finite()))
    );
}

/// A controller that breaks the interface protocol after attaching: before each valid
/// answer it sends a command of another schema version (9 V) and an answer for the next
/// tick, which the plant has not asked for yet (7 V), and after it the same answer again.
/// The plant applies only the valid answers, refuses and counts the others, keeps the
/// first, counts the repeats, runs to the end and exits 10 (`protocol_violation`).
#[test]
fn commands_of_another_schema_and_for_unasked_ticks_are_refused_counted_and_exit_10() {
    use ipc_types::{ActuatorCommand, SCHEMA_VERSION};
    use plant_rt::node::protocol::Violation;

    const TICKS: u64 = 200;
    let prefix = runtime_support::prefix("protocol");
    let out = runtime_support::out_dir("protocol");
    let names = ipc_types::ServiceNames::new(&prefix).expect("prefix");
    let (mut sequence, mut last_answered) = (0, None);
    let controller =
        runtime_support::spawn_client(names, std::process::id(), 1, move |ports, state| {
            if last_answered == Some(state.tick) {
                return true;
            }
            let valid = ActuatorCommand {
                schema_version: SCHEMA_VERSION,
                answers_tick: state.tick,
                voltage_v: [1.0, 1.5, 2.0],
                controller_pid: std::process::id(),
                state_publish_ns: state.publish_ns,
                publish_ns: hil_rt::monotonic_now_ns(),
                ..ActuatorCommand::default()
            };
            let other_schema = ActuatorCommand {
                schema_version: SCHEMA_VERSION + 1,
                voltage_v: [9.0; 3],
                ..valid
            };
            let unasked = ActuatorCommand {
                answers_tick: state.tick + 1,
                voltage_v: [7.0; 3],
                ..valid
            };
            for c in [other_schema, unasked, valid, valid] {
                sequence += 1;
                ports
                    .publish_command(ActuatorCommand { sequence, ..c })
                    .expect("command");
            }
            last_answered = Some(state.tick);
            true
        });
    let csv = out.join("trajectory.csv");
    let report = runtime_support::run_plant_node(prefix, TICKS, Some(csv.clone()), |_| {});
    join_within("controller", controller, Duration::from_secs(60));
    assert_eq!(report.ticks_run, TICKS);
    let p = report.protocol;
    // Each due state: one of another schema, one unasked (the next tick's answer, read
    // while the plant still waits on this one); the repeat of each valid answer is read
    // on the next tick, the last one's never.
    assert_eq!(p.wrong_schema, TICKS, "{p:?}");
    assert_eq!(p.unasked_ticks, TICKS, "{p:?}");
    assert!(p.repeated_answers >= TICKS - 1, "{p:?}");
    let first = p.first_violation.expect("the first violation");
    assert_eq!(first.kind, Violation::WrongSchema);
    assert_eq!((first.plant_tick, first.answers_tick), (0, 0));
    assert_eq!(first.schema_version, SCHEMA_VERSION + 1);
    assert_eq!(report.safety.invalid_commands, 0);
    assert_eq!(
        plant_rt::node::cli::exit_code_for(&report),
        ExitCode::ProtocolViolation
    );
    let rows = runtime_support::rows(&csv);
    assert_eq!(rows.len() as u64, TICKS);
    for row in &rows[1..] {
        assert_eq!(row.voltage_v, [1.0, 1.5, 2.0], "t = {}", row.time_s);
    }
}

/// A controller that gives no process id (`controller_pid = 0`, as from another PID
/// namespace) cannot be checked with `kill(pid, 0)`: in lock-step the plant takes it as
/// gone once its heartbeat has been silent for `lock_step.heartbeat_timeout_ms`. The client
/// answers 50 due states, then goes quiet while its thread lives on; with the command
/// timeout at 600 s (past the plant node's 120 s watchdog), only the heartbeat can end the
/// run, which ends `controller_lost` at the 51st tick.
#[test]
fn a_controller_without_a_pid_is_lost_when_its_heartbeat_goes_silent() {
    use ipc_types::{ActuatorCommand, SCHEMA_VERSION};
    use plant_rt::node::PlantEnd;

    const ANSWERED: u64 = 50;
    let prefix = runtime_support::prefix("no-pid");
    let names = ipc_types::ServiceNames::new(&prefix).expect("prefix");
    let mut answered = 0;
    // Beats (pid 0, kind 0) until it has answered ANSWERED states, then falls silent.
    let controller = runtime_support::spawn_client(names, 0, 0, move |ports, state| {
        if state.resend == 0 && answered < ANSWERED {
            answered += 1;
            ports
                .publish_command(ActuatorCommand {
                    schema_version: SCHEMA_VERSION,
                    answers_tick: state.tick,
                    sequence: answered,
                    controller_pid: 0,
                    state_publish_ns: state.publish_ns,
                    publish_ns: hil_rt::monotonic_now_ns(),
                    ..ActuatorCommand::default()
                })
                .expect("command");
        }
        answered < ANSWERED
    });
    let report = runtime_support::run_plant_node(prefix, 1000, None, |config| {
        config.lock_step.command_timeout_ms = 600_000.0;
        config.lock_step.heartbeat_timeout_ms = 200.0;
    });
    join_within("controller", controller, Duration::from_secs(30));
    assert_eq!(report.ended, PlantEnd::ControllerLost);
    assert_eq!(report.ticks_run, ANSWERED);
    assert!(report.safety.ended_in_safe_state, "{:?}", report.safety);
}

/// A controller of another message schema is refused at attach, by name, before a tick
/// runs (the schema version is checked on its first heartbeat).
#[test]
fn a_controller_of_another_schema_is_refused_at_attach() {
    use hil_rt::ipc::CtrlPorts;
    use ipc_types::{Heartbeat, SCHEMA_VERSION};
    use plant_rt::node::{NodeConfig, NodeError, PlantNode, PlantRunSpec};
    use plant_rt::{InitialCondition, PlantParams, SpeedTrace};

    let prefix = runtime_support::prefix("schema");
    let names = ipc_types::ServiceNames::new(&prefix).expect("prefix");
    let stop = ShutdownFlag::new();
    let stop_controller = stop.clone();
    let controller = std::thread::spawn(move || {
        let ports = CtrlPorts::open(&names).expect("controller ports");
        while !stop_controller.is_raised() {
            ports
                .publish_heartbeat(Heartbeat {
                    schema_version: SCHEMA_VERSION + 1,
                    controller_pid: std::process::id(),
                    ..Heartbeat::default()
                })
                .expect("heartbeat");
            std::thread::sleep(Duration::from_millis(2));
        }
    });
    let error = with_watchdog("plant node", Duration::from_secs(60), move || {
        let spec = PlantRunSpec {
            initial: InitialCondition {
                gear: 1,
                vehicle_speed_mps: 5.0,
            },
            trace: SpeedTrace::Constant(5.0),
            ticks: 100,
            run_prefix: prefix,
        };
        let mut node = PlantNode::new(
            &PlantParams::default_embedded(),
            NodeConfig::default_embedded().expect("config"),
            spec,
            Box::new(std::io::sink()),
            ShutdownFlag::new(),
        )
        .expect("plant node");
        let error = node.start().expect_err("a foreign schema must be refused");
        assert_eq!(node.ticks_run(), 0);
        error
    });
    stop.raise();
    join_within("controller", controller, Duration::from_secs(60));
    assert!(
        matches!(error, NodeError::Runtime(hil_rt::RuntimeError::Schema(_))),
        "{error:?}"
    );
    let text = error.to_string();
    assert!(
        // The plant cannot know whose heartbeat it is (ctrl-rt, the CAN gateway, an
        // outside client): it names the role and both versions.
        text.contains("the controller speaks message schema")
            && text.contains(&format!("v{}", SCHEMA_VERSION + 1)),
        "{text}"
    );
}

/// The plant itself stalls (SIGSTOP for 2.5 s): the deadlines it skipped are plant overruns,
/// one each, counted first and with their own cause; simulated time falls behind the wall
/// clock by as much; and the controller, which waits while the plant's process lives, is not
/// reported dead and ends normally.
#[test]
fn a_stalled_plant_is_plant_overruns_and_nobody_died() {
    let (s, _out) = settings(
        "plantstop",
        Scenario::shift_1_2().expect("built-in scenario"),
        RunMode::RealTime,
        4.0,
    );
    // The children's command line names the run by its specification's folder.
    let run_dir = s.out_dir.display().to_string();
    let outcome = launch_and(s, ShutdownFlag::new(), move |_| {
        let plant = pid_of("plant-rt", &run_dir);
        std::thread::sleep(Duration::from_millis(300));
        runtime_support::signal(plant, libc::SIGSTOP);
        std::thread::sleep(Duration::from_millis(2500));
        runtime_support::signal(plant, libc::SIGCONT);
    });
    assert!(
        !outcome.ctrl.as_ref().expect("ctrl-rt ran").died_early,
        "{:?}",
        outcome.ctrl
    );
    assert!(!outcome.plant.died_early, "{:?}", outcome.plant);
    let plant = outcome.plant_report().expect("the plant's report");
    let d = &plant.deadline;
    // 2.5 s at 1 kHz: at least 2000 skipped deadlines (a lower bound), each a miss with the
    // cause plant_overrun, and the miss rate's denominator counts them.
    assert!(d.plant_overruns >= 2000, "{} overruns", d.plant_overruns);
    assert_eq!(plant.overruns.skipped_deadlines, d.plant_overruns);
    // Divisor 1: a skipped tick is a skipped controller deadline.
    assert_eq!(plant.overruns.skipped_ticks, d.plant_overruns);
    let overrun_cause = d
        .causes
        .iter()
        .find(|(c, _)| *c == hil_rt::timing::MissCause::PlantOverrun)
        .map(|(_, n)| *n);
    assert_eq!(overrun_cause, Some(d.plant_overruns));
    assert_eq!(d.deadlines, d.commands_due + d.plant_overruns);
    assert!(plant.overruns.sim_time_lag_s >= 2.0);
    assert!(plant.overruns.wall_minus_sim_s >= 2.0);
    // The stall is not blamed on the controller: no safe state from misses.
    assert_eq!(plant.ended, plant_rt::node::PlantEnd::Finished);
    assert_eq!(
        report_json(&outcome.report)["ctrl_process"]["ended"],
        "finished"
    );
}

/// An output folder whose name is not UTF-8 reaches the children unchanged: the report and
/// the children's files land in that very folder.
#[test]
fn a_non_utf8_output_folder_is_used_as_given() {
    use std::os::unix::ffi::OsStrExt;
    let base = runtime_support::out_dir("non-utf8");
    let out = base.join(std::ffi::OsStr::from_bytes(b"run-\xff\xfe"));
    let mut args: Vec<std::ffi::OsString> = ["shift-1-2", "--duration-s", "1.2", "--out"]
        .iter()
        .map(Into::into)
        .collect();
    args.push(out.into_os_string());
    let output = runtime_support::run_amt_hil(args, Duration::from_secs(120));
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let out = base.join(std::ffi::OsStr::from_bytes(b"run-\xff\xfe"));
    for f in [
        "report.json",
        "plant-report.json",
        "ctrl-report.json",
        "trajectory.csv",
    ] {
        assert!(out.join(f).exists(), "{f} not in the non-UTF-8 folder");
    }
    // Nothing went to a lossily renamed sibling.
    let entries: Vec<_> = std::fs::read_dir(&base).expect("base").collect();
    assert_eq!(entries.len(), 1);
}

/// The children are started with a typed run specification, not a list of values: the
/// launcher's `run-spec.json` reads back as the same `RunSpec` and both children accept it;
/// a specification with a bad field is refused by the child with the field named and the
/// configuration exit code, and so is a run flag given beside a specification.
#[test]
fn the_children_get_a_typed_run_specification() {
    use amt_hil::launch::RunSpec;
    use hil_rt::OutputFiles;

    let bins = runtime_support::bin_dir();
    let dir = runtime_support::out_dir("run-spec");
    let mut settings = LaunchSettings::new(
        RunSettings::new(
            Scenario::shift_1_2().expect("built-in scenario"),
            ControllerKind::Mpc,
        ),
        RunMode::LockStep,
        dir.to_path_buf(),
    );
    settings.sets = vec![
        "mpc.mpc.horizon_steps=12".parse().expect("set"),
        "plant.clutch.clamp_force_n=4.2e3".parse().expect("set"),
    ];
    let spec = RunSpec::new(&settings, "spec-test").expect("spec");
    assert_eq!(spec.plant.sets, ["plant.clutch.clamp_force_n=4.2e3"]);
    assert_eq!(spec.ctrl.sets, ["mpc.mpc.horizon_steps=12"]);
    // The controller learns the mode from the specification, and waits as the mode asks.
    assert_eq!(spec.ctrl.mode, Some(RunMode::LockStep));
    let path = dir.join(OutputFiles::RUN_SPEC);
    spec.write(&path).expect("write");
    let text = std::fs::read_to_string(&path).expect("read");
    let back: RunSpec = serde_json::from_str(&text).expect("parse");
    assert_eq!(back, spec);
    let spec_arg = path.display().to_string();
    plant_rt::node::cli::check_args(["plant-rt", "--spec", spec_arg.as_str()])
        .expect("the plant accepts the specification");
    ctrl_rt::node::cli::check_args(["ctrl-rt", "--spec", spec_arg.as_str()])
        .expect("the controller accepts the specification");

    let mut bad: serde_json::Value = serde_json::from_str(&text).expect("json");
    bad["plant"]["rate_hz"] = "fast".into();
    bad["ctrl"]["controller"] = "fuzzy".into();
    let bad_path = dir.join("bad-spec.json");
    std::fs::write(&bad_path, bad.to_string()).expect("write");
    let child = |program: &str, args: Vec<String>| {
        let mut command = Command::new(bins.join(program));
        command.args(args);
        output_within(program, command, Duration::from_secs(60))
    };
    let bad_arg = bad_path.display().to_string();
    for (program, needle) in [("plant-rt", "rate_hz"), ("ctrl-rt", "fuzzy")] {
        let output = child(program, vec!["--spec".into(), bad_arg.clone()]);
        let stderr = String::from_utf8_lossy(&output.stderr);
        assert_eq!(
            output.status.code(),
            Some(ExitCode::Config.code()),
            "{program}: {stderr}"
        );
        assert!(
            stderr.contains(needle),
            "{program}: {needle} not named in {stderr}"
        );
    }
    // `--run-prefix` and `--out` replace the specification's: one file serves new runs; a
    // bad prefix given beside it is the flag's, refused by the flag's name.
    for program in ["plant-rt", "ctrl-rt"] {
        let with = |prefix: &str| {
            vec![
                program.to_owned(),
                "--spec".into(),
                spec_arg.clone(),
                "--run-prefix".into(),
                prefix.into(),
                "--out".into(),
                dir.join("elsewhere").display().to_string(),
            ]
        };
        let checked = match program {
            "plant-rt" => {
                plant_rt::node::cli::check_args(with("another-run")).map_err(|e| e.to_string())
            }
            _ => ctrl_rt::node::cli::check_args(with("another-run")).map_err(|e| e.to_string()),
        };
        checked.unwrap_or_else(|e| panic!("{program}: --spec with --run-prefix/--out: {e}"));
        let output = child(program, with("not a prefix!")[1..].to_vec());
        assert_eq!(
            output.status.code(),
            Some(ExitCode::Config.code()),
            "{program}"
        );
        let stderr = String::from_utf8_lossy(&output.stderr);
        assert!(stderr.contains("not a prefix!"), "{program}: {stderr}");
    }
}
