//! The real-plant gear-shift replay that `mpc-bench` times: it must be the closed loop the
//! main job runs (same trajectory hash), record one input per MPC step, complete the shift
//! and cover the hold after it, and replay bit-identically through a fresh MPC.

use std::sync::OnceLock;
use std::sync::mpsc;
use std::time::Duration;

use amt_hil::runner::{RunError, RunSettings, run_with_controller};
use amt_hil::{Scenario, run_in_process};
use amt_mpc::{MpcConfig, MpcController};
use bench::mpc::{ReplaySource, ShiftReplay, record_model_shift, record_plant_shift};
use ctrl_rt::supervisor::SHIFT_SEQUENCE;
use ctrl_rt::{CascadedPid, Controller, ControllerKind, CtrlConfig};
use plant_rt::{Plant, PlantParams};

const HOLD_S: f64 = 0.2;

/// Runs `f` on its own thread and fails the test if it has not finished within `limit`
/// (a hang fails instead of blocking the suite; this is not a speed requirement).
fn with_watchdog<T: Send + 'static>(limit: Duration, f: impl FnOnce() -> T + Send + 'static) -> T {
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        let _ = tx.send(f());
    });
    rx.recv_timeout(limit)
        .expect("watchdog: the closed-loop run did not finish")
}

fn configs() -> (PlantParams, CtrlConfig, MpcConfig) {
    (
        PlantParams::default_embedded(),
        CtrlConfig::default_embedded().expect("embedded ctrl config"),
        MpcConfig::default_embedded().expect("embedded MPC config"),
    )
}

/// The default replay, recorded once per test binary.
fn replay() -> &'static ShiftReplay {
    static REPLAY: OnceLock<ShiftReplay> = OnceLock::new();
    REPLAY.get_or_init(|| {
        with_watchdog(Duration::from_secs(300), || {
            let (plant, ctrl, mpc) = configs();
            record_plant_shift(&plant, &ctrl, &mpc, HOLD_S).expect("record the shift")
        })
    })
}

#[test]
fn plant_replay_completes_every_phase_in_order() {
    let r = replay();
    assert_eq!(r.source, ReplaySource::Plant);
    assert!(r.completed, "shift did not complete: {:?}", r.phase_end_s);
    let mut previous = 0.0;
    for (phase, end) in SHIFT_SEQUENCE.iter().zip(r.phase_end_s) {
        let end = end.unwrap_or_else(|| panic!("{} did not end", phase.name()));
        assert!(
            end > previous,
            "{} ended at {end} s, before {previous} s",
            phase.name()
        );
        previous = end;
    }
    let report = r.report.as_ref().expect("plant replays carry the report");
    let shift = report.shift.as_ref().expect("a shift started");
    assert_eq!((shift.from_gear, shift.to_gear), (1, 2));
    assert!(shift.completed && !shift.aborted);
    assert_eq!(
        r.controller_stats.fallbacks, 0,
        "frozen budget clock: no fallback"
    );
}

#[test]
fn plant_replay_records_one_input_per_controller_step_and_the_hold() {
    let r = replay();
    // 4 s at 1 kHz with the controller at the plant rate: one MPC step per tick.
    assert_eq!(r.steps_run, 4000);
    assert_eq!(r.dropped, 0);
    assert_eq!(r.controller_stats.steps, 4000);
    assert_eq!(r.controller_stats.solves, 4000);
    assert_eq!(r.inputs.len(), r.voltage_v.len());
    assert!(r.inputs.iter().all(|i| i.dt_s == 1e-3));

    // Cut at the end of the hold after the last phase.
    let last_end_s = r.phase_end_s[4].expect("clutch engage ended");
    let expected = ((last_end_s + HOLD_S) / r.dt_s).round() as usize;
    assert_eq!(r.inputs.len(), expected);
    assert!(r.inputs.len() < r.steps_run);

    // The first input is the plant's initial state, unmodified.
    let (plant_params, _, _) = configs();
    let scenario = Scenario::shift_1_2().expect("built-in scenario");
    let plant = Plant::new(
        &plant_params,
        &scenario.initial,
        scenario.speed_trace().expect("trace"),
    )
    .expect("plant");
    assert_eq!(r.inputs[0].sensors, plant.sensors());
    assert_eq!(r.inputs[0].sensors.engaged_gear, 1);

    // The MPC was told which synchronizer it works on: the old gear's while shifting out,
    // the new gear's while shifting in, none otherwise.
    let [out_from, out_to, in_from, in_to, hold_from] = r
        .phase_end_s
        .map(|end| (end.expect("phase ended") / r.dt_s).round() as usize);
    assert!(
        r.inputs[out_from..out_to]
            .iter()
            .all(|i| i.target_gear == 1)
    );
    assert!(r.inputs[in_from..in_to].iter().all(|i| i.target_gear == 2));
    assert!(r.inputs[..out_from].iter().all(|i| i.target_gear == 0));
    assert!(r.inputs[out_to..in_from].iter().all(|i| i.target_gear == 0));

    // Through the hold the new gear is engaged, no synchronizer is worked and the references
    // no longer change.
    let hold = &r.inputs[hold_from..];
    assert_eq!(hold.len(), (HOLD_S / r.dt_s).round() as usize);
    assert!(hold.iter().all(|i| i.sensors.engaged_gear == 2));
    assert!(hold.iter().all(|i| i.reference_m == hold[0].reference_m));
    assert!(hold.iter().all(|i| i.target_gear == 0));
}

#[test]
fn recording_does_not_change_the_closed_loop() {
    let r = replay();
    let recorded_hash = r
        .report
        .as_ref()
        .expect("plant replays carry the report")
        .trajectory_sha256
        .clone();
    let main_hash = with_watchdog(Duration::from_secs(300), || {
        let (plant, ctrl, mpc) = configs();
        let settings = RunSettings::new(
            Scenario::shift_1_2().expect("built-in scenario"),
            ControllerKind::Mpc,
        );
        let (report, _) =
            run_in_process(&plant, &ctrl, &mpc, &settings, std::io::sink()).expect("run");
        report.trajectory_sha256
    });
    assert_eq!(recorded_hash, main_hash);
}

#[test]
fn replaying_the_inputs_through_a_fresh_mpc_gives_the_same_voltages_bitwise() {
    let r = replay();
    let (_, ctrl, mpc) = configs();
    let mut fresh = MpcController::new(
        &mpc,
        &ctrl.actuators,
        Box::new(amt_core::ManualClock::default()),
    )
    .expect("MPC");
    for (k, (input, recorded)) in r.inputs.iter().zip(&r.voltage_v).enumerate() {
        let u = fresh.update(&input.as_input());
        assert_eq!(
            u.map(f64::to_bits),
            recorded.map(f64::to_bits),
            "step {k}: replayed {u:?}, recorded {recorded:?}"
        );
    }
    // The shift really moves the motors: the check is not over all-zero voltages.
    assert!(r.voltage_v.iter().any(|u| u.iter().any(|v| v.abs() > 1.0)));
}

#[test]
fn model_replay_is_still_available_and_completes() {
    let (_, ctrl, mpc) = configs();
    let r = with_watchdog(Duration::from_secs(300), move || {
        record_model_shift(&mpc, &ctrl.actuators, 4000, 200).expect("record")
    });
    assert_eq!(r.source, ReplaySource::Model);
    assert!(r.completed, "{:?}", r.phase_end_s);
    let last = r.phase_end_s[4].expect("last phase ended");
    assert_eq!(r.inputs.len(), (last / r.dt_s).round() as usize + 200);
}

#[test]
fn injected_controller_must_match_the_settings() {
    let (plant, ctrl, _) = configs();
    let settings = RunSettings::new(
        Scenario::shift_1_2().expect("built-in scenario"),
        ControllerKind::Mpc,
    );
    let pid = CascadedPid::new(&ctrl).expect("PID");
    assert_eq!(pid.kind(), ControllerKind::Pid);
    let err = run_with_controller(&plant, &ctrl, &settings, pid, std::io::sink())
        .expect_err("a PID labelled as MPC must be refused");
    assert!(
        matches!(&err, RunError::Setting(e) if e.key() == "controller"),
        "{err}"
    );
}
