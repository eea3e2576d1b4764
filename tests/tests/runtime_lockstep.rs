//! Two processes in lock-step give exactly the in-process trajectory (same SHA-256).

mod runtime_support;

use std::time::Duration;

use amt_hil::launch::{ChildPrograms, LaunchSettings};
use amt_hil::{RunSettings, Scenario, run_in_process};
use amt_mpc::MpcConfig;
use ctrl_rt::{ControllerKind, CtrlConfig};
use hil_rt::RunMode;
use hil_rt::ShutdownFlag;
use plant_rt::PlantParams;
use tests::with_watchdog;

#[test]
fn two_process_lock_step_equals_in_process_run() {
    check(ControllerKind::Pid, 1);
}

#[test]
fn two_process_lock_step_equals_in_process_run_with_a_slower_controller() {
    // Controller at a third of the plant rate: the plant holds each command for 3 ticks.
    check(ControllerKind::Pid, 3);
}

#[test]
fn two_process_lock_step_equals_in_process_run_with_mpc() {
    // The MPC's solve-time budget runs on a frozen clock in lock-step, so wall time cannot
    // change a single voltage.
    check(ControllerKind::Mpc, 1);
}

fn check(controller: ControllerKind, controller_divisor: u32) {
    let bins = runtime_support::bin_dir();
    let name = format!("lockstep-{}-d{controller_divisor}", controller.name());
    let out = runtime_support::out_dir(&name);
    let mut settings = RunSettings::new(
        Scenario::shift_1_2().expect("built-in scenario"),
        controller,
    );
    settings.controller_divisor = controller_divisor;

    let in_process = {
        let settings = settings.clone();
        with_watchdog("in-process", Duration::from_secs(300), move || {
            let plant = PlantParams::default_embedded();
            let ctrl = CtrlConfig::default_embedded().expect("embedded controller config");
            let mpc = MpcConfig::default_embedded().expect("embedded MPC config");
            run_in_process(&plant, &ctrl, &mpc, &settings, Vec::new()).expect("in-process run")
        })
    };
    let (in_report, in_csv) = in_process;

    let mut launch_settings = LaunchSettings::new(settings, RunMode::LockStep, out.to_path_buf());
    launch_settings.programs = ChildPrograms::Dir(bins);
    launch_settings.run_prefix = Some(runtime_support::prefix(&name));
    // A watchdog on the children: a hang stops them and fails below, never blocks CI.
    launch_settings.run_timeout = Some(Duration::from_secs(240));
    let outcome = runtime_support::Launch::start(launch_settings, ShutdownFlag::new())
        .finish(Duration::from_secs(300));
    assert!(!outcome.timed_out, "the two-process run hung");
    assert_eq!(outcome.plant.code, Some(0), "{:?}", outcome.plant);
    assert_eq!(
        outcome.ctrl.as_ref().expect("ctrl-rt ran").code,
        Some(0),
        "{:?}",
        outcome.ctrl
    );

    let two = &outcome.report;
    assert_eq!(two.trajectory_sha256, in_report.trajectory_sha256);
    let two_csv = std::fs::read(out.join("trajectory.csv")).expect("trajectory.csv");
    assert_eq!(two_csv, in_csv, "CSV bytes differ");
    // The report rebuilt from the plant's CSV matches the in-process one.
    assert_eq!(two.rms_error_mm, in_report.rms_error_mm);
    let shift = two.shift.as_ref().expect("a shift");
    assert_eq!(Some(shift), in_report.shift.as_ref());
    // Shift quality comes from the plant process's report, measured on the same ticks.
    assert!(two.shift_quality.is_some(), "no shift quality");
    assert_eq!(two.shift_quality, in_report.shift_quality);
    if controller_divisor == 1 {
        // (Whether the PID tuned for 1 kHz completes the shift at a lower rate is the
        // controller's business; here only the equality of the two runs matters.)
        assert!(shift.completed, "{shift:?}");
    }
    // Lock-step never misses: every state got its answer.
    let sections = two.processes.as_ref().expect("two-process sections");
    let deadline = sections.deadline.as_ref().expect("deadline accounting");
    assert_eq!(deadline.misses, 0);
    assert_eq!(
        deadline.commands_due,
        deadline.ticks.div_ceil(u64::from(controller_divisor))
    );
    let safety = two.safety.as_ref().expect("safety");
    assert_eq!(safety.safe_state_entries, 0);
}
