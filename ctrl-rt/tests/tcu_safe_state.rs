//! The TCU's reaction to the plant's safe state (`ipc_types::FAULT_SAFE_STATE`): 0 V while
//! flagged, the sequence held (no timeouts counted for the outage), the actuator controller
//! reset, and a bumpless resume once the flag clears. Closed loop on the test gearbox (PID)
//! and on the kinematic AMT (sequencer timing).

mod common;

use common::gearbox::{DT, Gearbox};
use common::{KinematicAmt, NullController};
use ctrl_rt::supervisor::{AbortReason, ShiftOutcome};
use ctrl_rt::tcu::SafeStateStats;
use ctrl_rt::{CascadedPid, ControlInput, Controller, CtrlConfig, ShiftPhase, Tcu, TcuMode};
use ipc_types::{CLUTCH, FAULT_SAFE_STATE, SHIFT, Sensors};

fn config() -> CtrlConfig {
    common::config_without_diagnosis()
}

fn flagged(mut sensors: Sensors) -> Sensors {
    sensors.fault_flags |= FAULT_SAFE_STATE;
    sensors
}

fn max_abs(v: &[f64; 3]) -> f64 {
    v.iter().fold(0.0_f64, |m, x| m.max(x.abs()))
}

/// The outage mid-shift: 2.5 s in ShiftIn (longer than its 2 s timeout) with the sleeve at
/// the synchronizer ring. While flagged the TCU commands 0 V and holds ShiftIn; the plant
/// applies 0 V. After the flag clears the first command is exactly what a freshly built PID
/// commands for the same measurements (well below the limit), while a PID that had kept
/// running through the outage commands the supply limit (wound up). The shift then completes; ShiftIn's
/// logged duration includes the outage without an abort.
#[test]
fn pid_tcu_holds_a_shift_through_the_safe_state_and_resumes_without_wind_up() {
    let config = config();
    let supply = config.actuators.supply_voltage_v;
    let mut gearbox = Gearbox::new(&config);
    let pid = CascadedPid::new(&config).expect("pid");
    let mut tcu = Tcu::new(&config, TcuMode::ForcedShift { target_gear: 2 }, pid).expect("tcu");

    // Normal control until 20 ms into ShiftIn (the sleeve pushing on the ring).
    let mut shift_in_steps = 0;
    let mut steps = 0;
    let mut last = None;
    while shift_in_steps < 20 {
        assert!(steps < 5_000, "ShiftIn not reached");
        let out = tcu.step(&gearbox.sensors(), DT);
        assert_ne!(out.phase, ShiftPhase::Aborted);
        if out.phase == ShiftPhase::ShiftIn {
            shift_in_steps += 1;
        }
        gearbox.step(&out.voltage_v);
        last = Some(out);
        steps += 1;
    }
    let before = last.expect("steps");
    assert!(
        max_abs(&before.voltage_v) > 1.0,
        "premise: the shift actuator is working when the outage starts: {:?}",
        before.voltage_v
    );

    // An unaware controller, for comparison: a copy that keeps running through the outage.
    let mut unaware = tcu.controller().clone();
    let outage_steps = 2_500;
    let timeout_steps = (config.sequencer.timeout.shift_in_s / DT) as usize;
    assert!(
        outage_steps > timeout_steps,
        "premise: outage > ShiftIn timeout"
    );
    for _ in 0..outage_steps {
        let sensors = flagged(gearbox.sensors());
        let out = tcu.step(&sensors, DT);
        assert_eq!(
            out.voltage_v, [0.0; 3],
            "voltage commanded in the safe state"
        );
        assert_eq!(out.phase, ShiftPhase::ShiftIn, "sequence held");
        assert_eq!(out.reference_m, before.reference_m);
        assert!(out.torque_cut);
        assert!(tcu.in_safe_state());
        unaware.update(&ControlInput {
            sensors: &sensors,
            reference_m: out.reference_m,
            target_gear: 2,
            dt_s: DT,
        });
        // The plant's safe state: no voltage, whatever was commanded.
        gearbox.step(&[0.0; 3]);
    }
    assert_eq!(
        tcu.safe_state_stats(),
        SafeStateStats {
            ticks: outage_steps as u64,
            entries: 1,
            resumptions: 0,
        }
    );

    // Re-attached: the first command equals a fresh controller's, and is small.
    let sensors = gearbox.sensors();
    let input = ControlInput {
        sensors: &sensors,
        reference_m: before.reference_m,
        target_gear: 2,
        dt_s: DT,
    };
    let fresh_v = CascadedPid::new(&config).expect("pid").update(&input);
    let unaware_v = unaware.update(&input);
    let out = tcu.step(&sensors, DT);
    assert!(!tcu.in_safe_state());
    assert_eq!(tcu.safe_state_stats().resumptions, 1);
    assert_eq!(out.phase, ShiftPhase::ShiftIn);
    for a in 0..3 {
        assert!(
            (out.voltage_v[a] - fresh_v[a]).abs() <= 1e-9,
            "actuator {a}: {:?} vs fresh {fresh_v:?}",
            out.voltage_v
        );
    }
    println!(
        "first command after resume {:?} V, fresh {fresh_v:?} V, unaware {unaware_v:?} V",
        out.voltage_v
    );
    // Bounded: the fresh cascade starts from the measured ~0 A; its speed integrator is
    // primed within its current limit, so the sleeve gets a moderate push (about 5.6 V
    // here), never the wound-up supply limit.
    assert!(
        max_abs(&out.voltage_v) < 0.3 * supply,
        "bump at resume: {:?}",
        out.voltage_v
    );
    // Premise: without the reset the integrators would have wound up to the limit.
    assert!(
        unaware_v[SHIFT].abs() >= 0.9 * supply,
        "premise: the unaware controller winds up: {unaware_v:?}"
    );
    gearbox.step(&out.voltage_v);

    // The shift completes, not aborted, with the outage inside ShiftIn.
    let mut steps = 0;
    loop {
        assert!(steps < 5_000, "shift did not finish after the outage");
        let out = tcu.step(&gearbox.sensors(), DT);
        assert_ne!(out.phase, ShiftPhase::Aborted);
        assert!(max_abs(&out.voltage_v) <= supply);
        gearbox.step(&out.voltage_v);
        steps += 1;
        if out.phase == ShiftPhase::Idle {
            break;
        }
    }
    let log = tcu.shift_log();
    assert_eq!((log.completed(), log.aborted()), (1, 0));
    let record = log.records()[0];
    assert!(record.completed(), "{record:?}");
    let shift_in = record.phase(ShiftPhase::ShiftIn).expect("shift in");
    assert!(
        shift_in.duration_s() > outage_steps as f64 * DT,
        "ShiftIn's duration includes the outage: {shift_in:?}"
    );
    assert!(shift_in.duration_s() > config.sequencer.timeout.shift_in_s);
    assert_eq!(gearbox.engaged_gear(), 2);
    assert_eq!(
        tcu.safe_state_stats(),
        SafeStateStats {
            ticks: outage_steps as u64,
            entries: 1,
            resumptions: 1,
        }
    );
}

/// An outage while idle in gear: the unpowered clutch is opened by its spring; after the
/// flag clears the TCU closes it again from a fresh controller state, and no shift is
/// started or aborted.
#[test]
fn an_outage_while_idle_lets_the_clutch_open_and_control_closes_it_again() {
    let config = config();
    let engaged = config.lookup.clutch_engaged_m;
    let gear_1 = *config.lookup.gear(1).expect("gear 1");
    let mut gearbox = Gearbox::new(&config);
    let pid = CascadedPid::new(&config).expect("pid");
    let mut tcu = Tcu::new(&config, TcuMode::Schedule, pid).expect("tcu");
    for _ in 0..300 {
        let out = tcu.step(&gearbox.sensors(), DT);
        assert_eq!(out.phase, ShiftPhase::Idle);
        gearbox.step(&out.voltage_v);
    }
    assert!((gearbox.actuators[CLUTCH].position_m - engaged).abs() < 1e-4);
    for cycle in 1..=2_u64 {
        for _ in 0..400 {
            let out = tcu.step(&flagged(gearbox.sensors()), DT);
            assert_eq!(out.voltage_v, [0.0; 3]);
            assert_eq!(out.phase, ShiftPhase::Idle);
            gearbox.step(&[0.0; 3]);
        }
        let open = gearbox.actuators[CLUTCH].position_m;
        assert!(open < 0.5 * engaged, "the spring opens the clutch: {open}");
        let sensors = gearbox.sensors();
        let fresh_v = CascadedPid::new(&config)
            .expect("pid")
            .update(&ControlInput {
                sensors: &sensors,
                reference_m: [engaged, gear_1.select_m, gear_1.shift_m],
                target_gear: 0,
                dt_s: DT,
            });
        let out = tcu.step(&sensors, DT);
        assert_eq!(out.voltage_v, fresh_v);
        gearbox.step(&out.voltage_v);
        for _ in 0..600 {
            let out = tcu.step(&gearbox.sensors(), DT);
            assert_eq!(out.phase, ShiftPhase::Idle);
            gearbox.step(&out.voltage_v);
        }
        let closed = gearbox.actuators[CLUTCH].position_m;
        assert!((closed - engaged).abs() < 1e-4, "cycle {cycle}: {closed}");
        let stats = tcu.safe_state_stats();
        assert_eq!((stats.entries, stats.resumptions), (cycle, cycle));
    }
    assert_eq!(tcu.safe_state_stats().ticks, 2 * 400);
    assert_eq!(tcu.shift_log().records().len(), 0);
}

/// Only controlled time counts against a phase: a sleeve blocked by the synchronizer times
/// ShiftIn out `shift_in_s` after it started, plus exactly the outage in between.
#[test]
fn a_phase_timeout_counts_controlled_time_only() {
    let mut config = config();
    // The sleeve stopped at the ring with no slip would count as a blocked engagement and
    // be re-synchronized (sequencer.rs tests that): kept out of the way here, a gear
    // blocked for longer than the phase timeout is the timeout's.
    config.sequencer.resync.blocked_time_s = 10.0 * config.sequencer.timeout.shift_in_s;
    let timeout_s = config.sequencer.timeout.shift_in_s;
    let abort_time = |outage_steps: usize| {
        let mut amt = KinematicAmt::in_gear(&config, 1);
        amt.shift_blocked_at_m = Some(0.003);
        let mut tcu = Tcu::new(
            &config,
            TcuMode::ForcedShift { target_gear: 2 },
            NullController,
        )
        .expect("tcu");
        let mut shift_in_steps = 0;
        for _ in 0..20_000 {
            let sensors = amt.sensors();
            let in_outage = shift_in_steps >= 500 && shift_in_steps < 500 + outage_steps;
            let out = if in_outage {
                tcu.step(&flagged(sensors), DT)
            } else {
                tcu.step(&sensors, DT)
            };
            if out.phase == ShiftPhase::ShiftIn {
                shift_in_steps += 1;
            }
            if out.phase == ShiftPhase::Aborted {
                let record = tcu.shift_log().records()[0];
                assert_eq!(
                    record.outcome,
                    ShiftOutcome::Aborted {
                        phase: ShiftPhase::ShiftIn,
                        reason: AbortReason::Timeout,
                    }
                );
                return record
                    .phase(ShiftPhase::ShiftIn)
                    .expect("shift in")
                    .duration_s();
            }
            if !in_outage {
                amt.step(&out.reference_m, DT);
            }
        }
        panic!("no abort");
    };
    let plain = abort_time(0);
    assert!((plain - timeout_s).abs() <= 1.5 * DT, "{plain}");
    let with_outage = abort_time(1_500);
    assert!(
        (with_outage - plain - 1.5).abs() <= 1.5 * DT,
        "plain {plain} s, with a 1.5 s outage {with_outage} s"
    );
}

/// A forced shift waits for the end of a safe state that is already on at start-up, then
/// runs through.
#[test]
fn a_shift_does_not_start_while_the_plant_is_in_its_safe_state() {
    let config = config();
    let mut amt = KinematicAmt::in_gear(&config, 1);
    let mut tcu = Tcu::new(
        &config,
        TcuMode::ForcedShift { target_gear: 2 },
        NullController,
    )
    .expect("tcu");
    for _ in 0..200 {
        let out = tcu.step(&flagged(amt.sensors()), DT);
        assert_eq!(out.phase, ShiftPhase::Idle);
        assert!(!out.torque_cut);
    }
    assert_eq!(tcu.safe_state_stats().entries, 1);
    let out = tcu.step(&amt.sensors(), DT);
    assert_eq!(out.phase, ShiftPhase::ClutchDisengage);
    amt.step(&out.reference_m, DT);
    for _ in 0..10_000 {
        let out = tcu.step(&amt.sensors(), DT);
        amt.step(&out.reference_m, DT);
        if out.phase == ShiftPhase::Idle {
            break;
        }
    }
    let record = tcu.shift_log().records()[0];
    assert!(record.completed());
    assert!((record.start_s - 0.2).abs() < 1e-9, "{}", record.start_s);
}

/// The MPC's reset forgets its plan and previous input: the next command is the one a
/// freshly built MPC gives for the same input (same QP, same solver, same answer).
#[test]
fn mpc_reset_commands_what_a_fresh_mpc_commands() {
    use amt_mpc::sim::upshift_plant;
    use amt_mpc::{ControlModel, MpcConfig, MpcController};
    let cfg = MpcConfig::default_embedded().expect("mpc config");
    let calibration = config().actuators;
    let build = || {
        MpcController::new(
            &cfg,
            &calibration,
            Box::new(amt_core::ManualClock::default()),
        )
        .expect("mpc")
    };
    let mut used = build();
    let mut plant = upshift_plant(ControlModel::new(&cfg.model, &calibration), 5.0);
    let reference_m = [0.0, 0.0, 0.0];
    for _ in 0..60 {
        let sensors = plant.sensors();
        let u = used.update(&ControlInput {
            sensors: &sensors,
            reference_m,
            target_gear: 1,
            dt_s: 1e-3,
        });
        plant.step(u, 1e-3);
    }
    let sensors = plant.sensors();
    let input = ControlInput {
        sensors: &sensors,
        reference_m: [0.0, 0.009, 0.0098],
        target_gear: 2,
        dt_s: 1e-3,
    };
    used.reset();
    let after_reset = used.update(&input);
    let fresh = build().update(&input);
    assert_eq!(after_reset, fresh);
    assert_eq!(used.stats().steps, 61, "counters survive a reset");
}
