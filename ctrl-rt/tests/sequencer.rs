//! Gear-shift sequencer behaviour on synthetic sensor sequences.

mod common;

use common::{KinematicAmt, NullController};
use ctrl_rt::supervisor::{AbortReason, ShiftOutcome, ShiftRequestError};
use ctrl_rt::{CtrlConfig, ShiftPhase, Tcu, TcuMode, TcuOutput};
use ipc_types::{CLUTCH, SELECT, SHIFT};

const DT: f64 = 1.0e-3;

fn config() -> CtrlConfig {
    common::config_without_diagnosis()
}

/// Run the TCU against the kinematic AMT for at most `max_steps`, stopping `extra_idle`
/// steps after it is back in Idle or Aborted. Returns every output with the sensors it saw.
fn run(
    tcu: &mut Tcu<NullController>,
    amt: &mut KinematicAmt,
    max_steps: usize,
) -> Vec<(ipc_types::Sensors, TcuOutput)> {
    let mut log = Vec::new();
    for _ in 0..max_steps {
        let sensors = amt.sensors();
        let out = tcu.step(&sensors, DT);
        amt.step(&out.reference_m, DT);
        log.push((sensors, out));
        if matches!(out.phase, ShiftPhase::Idle | ShiftPhase::Aborted) && log.len() > 1 {
            break;
        }
    }
    log
}

fn phase_sequence(log: &[(ipc_types::Sensors, TcuOutput)]) -> Vec<ShiftPhase> {
    let mut phases: Vec<ShiftPhase> = Vec::new();
    for (_, out) in log {
        if phases.last() != Some(&out.phase) {
            phases.push(out.phase);
        }
    }
    phases
}

#[test]
fn shift_1_2_runs_the_phases_in_order_with_lookup_references() {
    let config = config();
    let mut amt = KinematicAmt::in_gear(&config, 1);
    let mut tcu = Tcu::new(
        &config,
        TcuMode::ForcedShift { target_gear: 2 },
        NullController,
    )
    .expect("tcu");
    let log = run(&mut tcu, &mut amt, 10_000);

    assert_eq!(
        phase_sequence(&log),
        [
            ShiftPhase::ClutchDisengage,
            ShiftPhase::ShiftOut,
            ShiftPhase::Select,
            ShiftPhase::ShiftIn,
            ShiftPhase::ClutchEngage,
            ShiftPhase::Idle,
        ]
    );
    let open = config.lookup.clutch_disengaged_m;
    let closed = config.lookup.clutch_engaged_m;
    let g1 = *config.lookup.gear(1).expect("gear 1");
    let g2 = *config.lookup.gear(2).expect("gear 2");
    let approach = config.sequencer.approach;
    let kiss = config.sequencer.engage.kiss_point_m;
    for (_, out) in &log {
        let expected = match out.phase {
            ShiftPhase::ClutchDisengage => [open, g1.select_m, g1.shift_m],
            ShiftPhase::ShiftOut => [open, g1.select_m, 0.0],
            ShiftPhase::Select => [open, g2.select_m, 0.0],
            // The approach profile: from short of the ring towards the gear position.
            ShiftPhase::ShiftIn => {
                let shift = out.reference_m[2];
                assert!(
                    shift >= approach.ring_contact_m - approach.start_before_ring_m - 1e-12
                        && shift <= g2.shift_m,
                    "ShiftIn reference {shift}"
                );
                [open, g2.select_m, shift]
            }
            // The slip controller: from the kiss point towards full clamp.
            ShiftPhase::ClutchEngage => {
                let clutch = out.reference_m[0];
                assert!(
                    (kiss..=closed).contains(&clutch),
                    "engage reference {clutch}"
                );
                [clutch, g2.select_m, g2.shift_m]
            }
            ShiftPhase::Idle => [closed, g2.select_m, g2.shift_m],
            ShiftPhase::Aborted => panic!("aborted"),
        };
        assert_eq!(out.reference_m, expected, "phase {:?}", out.phase);
        assert_eq!(out.torque_cut, out.phase != ShiftPhase::Idle);
        assert_eq!(out.target_gear, 2);
    }
    assert_eq!(tcu.current_gear(), 2);
    assert_eq!(amt.engaged_gear(), 2);

    let shifts = tcu.shift_log();
    assert_eq!((shifts.completed(), shifts.aborted()), (1, 0));
    let record = shifts.records()[0];
    assert_eq!((record.from_gear, record.to_gear), (1, 2));
    assert_eq!(record.outcome, ShiftOutcome::Completed);
    // Phases are contiguous, each takes time, and the distances match the geometry. The
    // kinematic gearbox has no shaft speeds (all 0): the clutch counts as locked once the
    // slip controller's minimum slip time has passed, wherever the clutch is beyond the
    // kiss point.
    let clutch_travel_mm = (closed - open) * 1e3;
    let expected_distance_mm = [clutch_travel_mm, 9.8, 9.0, 9.8];
    let mut t = record.start_s;
    for (i, phase) in record.phases.iter().enumerate() {
        let phase = phase.expect("every phase reached");
        assert_eq!(phase.start_s, t);
        assert!(phase.duration_s() > 0.05, "{phase:?}");
        match expected_distance_mm.get(i) {
            Some(expected_mm) => assert!(
                (phase.distance_m() * 1e3 - expected_mm).abs() < 0.3,
                "{phase:?}"
            ),
            None => assert!(
                phase.distance_m() >= kiss - open - 2e-4 && phase.distance_m() <= closed - open,
                "{phase:?}"
            ),
        }
        t = phase.end_s;
    }
    assert_eq!(t, record.end_s);
    // ShiftOut ended only once the gear was out; ShiftIn only once gear 2 was in.
    let shift_in_end = record.phase(ShiftPhase::ShiftIn).expect("shift in").end_s;
    let step = (shift_in_end / DT).round() as usize;
    assert_eq!(log[step].0.engaged_gear, 2);
}

#[test]
fn a_phase_that_never_reaches_tolerance_times_out_to_the_safe_state() {
    let mut config = config();
    // The re-synchronization (next tests) is kept out of the way: a gear blocked for
    // longer than the phase timeout is the timeout's.
    config.sequencer.resync.blocked_time_s = 10.0 * config.sequencer.timeout.shift_in_s;
    config.sequencer.return_to_last_gear = false;
    let mut amt = KinematicAmt::in_gear(&config, 1);
    // The synchronizer never lets the sleeve past 3 mm.
    amt.shift_blocked_at_m = Some(0.003);
    let mut tcu = Tcu::new(
        &config,
        TcuMode::ForcedShift { target_gear: 2 },
        NullController,
    )
    .expect("tcu");
    let log = run(&mut tcu, &mut amt, 10_000);
    let last = log.last().expect("steps").1;
    assert_eq!(last.phase, ShiftPhase::Aborted);

    let record = tcu.shift_log().records()[0];
    assert_eq!(
        record.outcome,
        ShiftOutcome::Aborted {
            phase: ShiftPhase::ShiftIn,
            reason: AbortReason::Timeout
        }
    );
    assert_eq!(tcu.shift_log().aborted(), 1);
    let shift_in = record.phase(ShiftPhase::ShiftIn).expect("reached");
    let timeout = config.sequencer.timeout.shift_in_s;
    assert!(
        (shift_in.duration_s() - timeout).abs() <= 1.5 * DT,
        "{shift_in:?}"
    );
    assert!(record.phase(ShiftPhase::ClutchEngage).is_none());

    // Safe state: clutch open, sleeve to neutral, selector held; torque still cut.
    let select_at_abort = log.last().expect("steps").0.position_m[SELECT];
    assert_eq!(
        last.reference_m,
        [config.lookup.clutch_disengaged_m, select_at_abort, 0.0]
    );
    assert!(last.torque_cut);
    for _ in 0..500 {
        let out = tcu.step(&amt.sensors(), DT);
        assert_eq!(out.phase, ShiftPhase::Aborted);
        assert!(out.torque_cut);
        amt.step(&out.reference_m, DT);
    }
    assert_eq!(amt.engaged_gear(), 0);
    assert!(amt.position_m[CLUTCH] < 0.001);

    // Latched: no new shift until the abort is cleared.
    let sensors = amt.sensors();
    assert_eq!(
        tcu.request_shift(2, &sensors),
        Err(ShiftRequestError::Aborted)
    );
    assert!(tcu.clear_abort(&sensors));
    assert_eq!(tcu.phase(), ShiftPhase::Idle);
    assert_eq!(tcu.current_gear(), 0);
    amt.shift_blocked_at_m = None;
    assert_eq!(tcu.request_shift(2, &sensors), Ok(()));
    let log = run(&mut tcu, &mut amt, 10_000);
    assert_eq!(log.last().expect("steps").1.phase, ShiftPhase::Idle);
    assert_eq!(tcu.current_gear(), 2);
    assert_eq!(tcu.shift_log().completed(), 1);
}

/// The steps of `log` in ShiftIn at which the shift reference started back towards the
/// ring (a re-synchronization's retraction), as step indices.
fn retractions(log: &[(ipc_types::Sensors, TcuOutput)]) -> Vec<usize> {
    let mut out = Vec::new();
    for (k, pair) in log.windows(2).enumerate() {
        let (before, after) = (&pair[0].1, &pair[1].1);
        if before.phase == ShiftPhase::ShiftIn
            && after.phase == ShiftPhase::ShiftIn
            && after.reference_m[SHIFT] < before.reference_m[SHIFT] - 1e-3
        {
            out.push(k + 1);
        }
    }
    out
}

#[test]
fn a_blocked_engagement_is_resynchronized_a_bounded_number_of_times_then_aborted() {
    // The kinematic gearbox reads no slip (synchronized at once), but its sleeve stops at
    // 7 mm, short of the dogs' 6.1 mm + flanks: the gear never engages. Every
    // `blocked_time_s` the TCU takes the sleeve back short of the ring and approaches
    // again; after `max_attempts` it aborts for the blocked engagement, long before the
    // phase timeout.
    let config = config();
    let r = config.sequencer.resync;
    assert!(r.max_attempts >= 1);
    let mut amt = KinematicAmt::in_gear(&config, 1);
    amt.dog_engagement_m = 0.0075;
    amt.shift_blocked_at_m = Some(0.007);
    let mut tcu = Tcu::new(
        &config,
        TcuMode::ForcedShift { target_gear: 2 },
        NullController,
    )
    .expect("tcu");
    let log = run(&mut tcu, &mut amt, 10_000);
    let record = tcu.shift_log().records()[0];
    assert_eq!(
        record.outcome,
        ShiftOutcome::Aborted {
            phase: ShiftPhase::ShiftIn,
            reason: AbortReason::EngagementBlocked
        }
    );
    assert_eq!(record.resynchronizations, r.max_attempts);
    let back = retractions(&log);
    assert_eq!(back.len(), r.max_attempts as usize, "{back:?}");
    // Each retraction goes to `retract_below_ring_m` short of the ring.
    let ring = config.sequencer.approach.ring_contact_m;
    for &k in &back {
        let reference = log[k].1.reference_m[SHIFT];
        assert!(
            (reference - (ring - r.retract_below_ring_m)).abs() < 1e-12,
            "step {k}: {reference}"
        );
    }
    // ... and the sleeve really went back below the ring before the next approach.
    for pair in back.windows(2) {
        let lowest = log[pair[0]..pair[1]]
            .iter()
            .map(|(s, _)| s.position_m[SHIFT])
            .fold(f64::INFINITY, f64::min);
        assert!(lowest < ring, "between steps {pair:?}: lowest {lowest}");
    }
    let shift_in = record.phase(ShiftPhase::ShiftIn).expect("reached");
    let attempts = f64::from(r.max_attempts + 1);
    assert!(
        shift_in.duration_s() >= attempts * r.blocked_time_s
            && shift_in.duration_s() < config.sequencer.timeout.shift_in_s,
        "{shift_in:?}"
    );
    // The safe state, as for any abort.
    assert_eq!(log.last().expect("steps").1.reference_m[SHIFT], 0.0);
}

#[test]
fn an_engagement_that_clears_after_a_resynchronization_completes_the_shift() {
    // Blocked as above on the first approach; the block clears while the sleeve is back
    // short of the ring (the re-synchronized ring lets it through): one
    // re-synchronization, then the shift completes.
    let config = config();
    let mut amt = KinematicAmt::in_gear(&config, 1);
    amt.dog_engagement_m = 0.0075;
    amt.shift_blocked_at_m = Some(0.007);
    let mut tcu = Tcu::new(
        &config,
        TcuMode::ForcedShift { target_gear: 2 },
        NullController,
    )
    .expect("tcu");
    let mut cleared = false;
    for _ in 0..10_000 {
        let sensors = amt.sensors();
        let out = tcu.step(&sensors, DT);
        amt.step(&out.reference_m, DT);
        if out.phase == ShiftPhase::ShiftIn
            && amt.position_m[SHIFT] < config.sequencer.approach.ring_contact_m
            && tcu.shift_log().records().is_empty()
            && !cleared
            && retracting(&out, &config)
        {
            amt.shift_blocked_at_m = None;
            cleared = true;
        }
        if out.phase == ShiftPhase::Idle && cleared {
            break;
        }
    }
    assert!(cleared, "the sleeve was taken back");
    let record = tcu.shift_log().records()[0];
    assert_eq!(record.outcome, ShiftOutcome::Completed);
    assert_eq!(record.resynchronizations, 1);
    assert_eq!(tcu.current_gear(), 2);
}

/// Whether `out` is a ShiftIn reference retracted short of the ring.
fn retracting(out: &TcuOutput, config: &CtrlConfig) -> bool {
    let r = config.sequencer.resync;
    (out.reference_m[SHIFT] - (config.sequencer.approach.ring_contact_m - r.retract_below_ring_m))
        .abs()
        < 1e-12
}

#[test]
fn a_stuck_clutch_aborts_in_clutch_disengage() {
    let config = config();
    let mut amt = KinematicAmt::in_gear(&config, 2);
    amt.rate_m_per_s[CLUTCH] = 0.0;
    let mut tcu = Tcu::new(
        &config,
        TcuMode::ForcedShift { target_gear: 3 },
        NullController,
    )
    .expect("tcu");
    let log = run(&mut tcu, &mut amt, 10_000);
    let record = tcu.shift_log().records()[0];
    assert_eq!(
        record.outcome,
        ShiftOutcome::Aborted {
            phase: ShiftPhase::ClutchDisengage,
            reason: AbortReason::Timeout
        }
    );
    let expected_steps = (config.sequencer.timeout.clutch_disengage_s / DT).round() as usize;
    assert!(
        log.len().abs_diff(expected_steps + 1) <= 1,
        "{} steps",
        log.len()
    );
    // The shift sleeve never moved: the gear stayed in, only the clutch was asked open.
    assert!(log.iter().all(|(s, _)| s.engaged_gear == 2));
}

#[test]
fn passing_through_the_tolerance_at_speed_does_not_end_a_phase() {
    let config = config();
    let mut tcu = Tcu::new(
        &config,
        TcuMode::ForcedShift { target_gear: 2 },
        NullController,
    )
    .expect("tcu");
    let amt = KinematicAmt::in_gear(&config, 1);
    let mut sensors = amt.sensors();
    assert_eq!(tcu.step(&sensors, DT).phase, ShiftPhase::ClutchDisengage);
    // Clutch exactly at its reference but moving at 30 mm/s: not arrived.
    sensors.position_m[CLUTCH] = config.lookup.clutch_disengaged_m;
    sensors.motor_speed_rad_s[CLUTCH] = 0.030 / amt.mechanism_m_per_rad[CLUTCH];
    for _ in 0..20 {
        assert_eq!(tcu.step(&sensors, DT).phase, ShiftPhase::ClutchDisengage);
    }
    // At rest: the phase ends once the condition has held for settle_time_s (3 ms).
    sensors.motor_speed_rad_s[CLUTCH] = 0.0;
    let settle_steps = (config.sequencer.settle_time_s / DT).round() as usize;
    for _ in 0..settle_steps {
        assert_eq!(tcu.step(&sensors, DT).phase, ShiftPhase::ClutchDisengage);
    }
    assert_eq!(tcu.step(&sensors, DT).phase, ShiftPhase::ShiftOut);
    // ShiftOut needs the gear sensed out, not just the position: sleeve at neutral while
    // the sensor still reports gear 1 does not end it.
    sensors.position_m[SHIFT] = 0.0;
    sensors.engaged_gear = 1;
    for _ in 0..50 {
        assert_eq!(tcu.step(&sensors, DT).phase, ShiftPhase::ShiftOut);
    }
    sensors.engaged_gear = 0;
    let mut phase = ShiftPhase::ShiftOut;
    for _ in 0..=settle_steps {
        phase = tcu.step(&sensors, DT).phase;
    }
    assert_eq!(phase, ShiftPhase::Select);
}

#[test]
fn non_finite_sensors_abort_the_shift() {
    let config = config();
    let mut amt = KinematicAmt::in_gear(&config, 1);
    let mut tcu = Tcu::new(
        &config,
        TcuMode::ForcedShift { target_gear: 2 },
        NullController,
    )
    .expect("tcu");
    for _ in 0..50 {
        let out = tcu.step(&amt.sensors(), DT);
        amt.step(&out.reference_m, DT);
    }
    let mut sensors = amt.sensors();
    sensors.position_m[SELECT] = f64::NAN;
    let out = tcu.step(&sensors, DT);
    assert_eq!(out.phase, ShiftPhase::Aborted);
    assert!(out.reference_m.iter().all(|r| r.is_finite()));
    assert_eq!(
        tcu.shift_log().records()[0].outcome,
        ShiftOutcome::Aborted {
            phase: ShiftPhase::ClutchDisengage,
            reason: AbortReason::InvalidSensors
        }
    );
}

#[test]
fn a_shift_within_one_gate_passes_select_at_once() {
    // 1 -> 4 share sleeve A's gate: Select has nothing to move and ends after the settle
    // time; ShiftIn crosses from +9.8 mm to -9.8 mm via neutral.
    let config = config();
    let mut amt = KinematicAmt::in_gear(&config, 1);
    let mut tcu = Tcu::new(
        &config,
        TcuMode::ForcedShift { target_gear: 4 },
        NullController,
    )
    .expect("tcu");
    let log = run(&mut tcu, &mut amt, 10_000);
    assert_eq!(log.last().expect("steps").1.phase, ShiftPhase::Idle);
    let record = tcu.shift_log().records()[0];
    let select = record.phase(ShiftPhase::Select).expect("select");
    assert!(
        select.duration_s() <= config.sequencer.settle_time_s + 1.5 * DT,
        "{select:?}"
    );
    assert!(select.distance_m() < 1.0e-9);
    assert_eq!(amt.engaged_gear(), 4);
}

#[test]
fn requests_are_refused_while_shifting_and_for_unknown_or_same_gears() {
    let config = config();
    let amt = KinematicAmt::in_gear(&config, 1);
    let sensors = amt.sensors();
    assert!(
        Tcu::new(
            &config,
            TcuMode::ForcedShift { target_gear: 7 },
            NullController
        )
        .is_err()
    );
    let mut tcu = Tcu::new(
        &config,
        TcuMode::ForcedShift { target_gear: 2 },
        NullController,
    )
    .expect("tcu");
    tcu.step(&sensors, DT);
    assert_eq!(tcu.request_shift(3, &sensors), Err(ShiftRequestError::Busy));

    let mut manual = Tcu::new(
        &config,
        TcuMode::ForcedShift { target_gear: 1 },
        NullController,
    )
    .expect("tcu");
    // Forced shift to the engaged gear: refused, counted, no shift.
    let out = manual.step(&sensors, DT);
    assert_eq!(out.phase, ShiftPhase::Idle);
    assert_eq!(manual.shift_requests_refused(), 1);
    assert_eq!(
        manual.request_shift(1, &sensors),
        Err(ShiftRequestError::AlreadyInGear(1))
    );
    assert_eq!(
        manual.request_shift(9, &sensors),
        Err(ShiftRequestError::UnknownGear(9))
    );
}

#[test]
fn shift_log_storage_is_fixed_at_start_up() {
    let mut config = config();
    config.sequencer.shift_log_capacity = 2;
    let mut amt = KinematicAmt::in_gear(&config, 1);
    let mut tcu = Tcu::new(
        &config,
        TcuMode::ForcedShift { target_gear: 2 },
        NullController,
    )
    .expect("tcu");
    run(&mut tcu, &mut amt, 10_000);
    for gear in [3, 4, 5] {
        tcu.request_shift(gear, &amt.sensors()).expect("idle");
        let log = run(&mut tcu, &mut amt, 10_000);
        assert_eq!(log.last().expect("steps").1.phase, ShiftPhase::Idle);
    }
    let shifts = tcu.shift_log();
    assert_eq!(shifts.completed(), 4);
    assert_eq!(shifts.records().len(), 2);
    assert_eq!(shifts.capacity(), 2);
    assert_eq!(shifts.dropped(), 2);
    assert_eq!(amt.engaged_gear(), 5);
}

#[test]
fn schedule_mode_resumes_driving_after_an_abort_once_the_safe_state_is_held() {
    let mut config = config();
    config.sequencer.abort_recovery_s = 0.5;
    config.sequencer.return_to_last_gear = false;
    // In 1st at a speed where the schedule wants 2nd.
    let mut amt = KinematicAmt::in_gear(&config, 1);
    amt.vehicle_speed_mps = 8.0;
    amt.accel_pedal = 0.2;
    amt.shift_blocked_at_m = Some(0.003);
    let mut tcu = Tcu::new(&config, TcuMode::Schedule, NullController).expect("tcu");

    // The first attempt times out in shift_in and aborts.
    let mut aborted_at = None;
    let mut steps = 0;
    while aborted_at.is_none() && steps < 20_000 {
        let out = tcu.step(&amt.sensors(), DT);
        amt.step(&out.reference_m, DT);
        if out.phase == ShiftPhase::Aborted {
            aborted_at = Some(tcu.time_s());
        }
        steps += 1;
    }
    let aborted_at = aborted_at.expect("the blocked shift aborts");
    assert_eq!(tcu.shift_log().aborted(), 1);
    amt.shift_blocked_at_m = None;

    // The safe state is held for abort_recovery_s, then the schedule shifts again, from
    // neutral, and this time completes.
    let mut left_abort_at = None;
    for _ in 0..20_000 {
        let out = tcu.step(&amt.sensors(), DT);
        amt.step(&out.reference_m, DT);
        if left_abort_at.is_none() && out.phase != ShiftPhase::Aborted {
            left_abort_at = Some(tcu.time_s());
        }
        if tcu.shift_log().completed() == 1 && out.phase == ShiftPhase::Idle {
            break;
        }
    }
    let held = left_abort_at.expect("left the safe state") - aborted_at;
    assert!(held >= 0.5 - 1.5 * DT, "safe state held only {held} s");
    assert_eq!(tcu.abort_recoveries(), 1);
    assert_eq!(tcu.shift_log().completed(), 1);
    let retry = tcu.shift_log().records()[1];
    assert_eq!(retry.from_gear, 0, "the retry starts from neutral");
    assert_eq!(tcu.current_gear(), retry.to_gear);
    assert!(retry.to_gear >= 2);
}

#[test]
fn forced_shift_mode_keeps_an_abort_latched() {
    let mut config = config();
    config.sequencer.abort_recovery_s = 0.5;
    config.sequencer.return_to_last_gear = false;
    let mut amt = KinematicAmt::in_gear(&config, 1);
    amt.shift_blocked_at_m = Some(0.003);
    let mut tcu = Tcu::new(
        &config,
        TcuMode::ForcedShift { target_gear: 2 },
        NullController,
    )
    .expect("tcu");
    let log = run(&mut tcu, &mut amt, 10_000);
    assert_eq!(log.last().expect("steps").1.phase, ShiftPhase::Aborted);
    for _ in 0..3_000 {
        let out = tcu.step(&amt.sensors(), DT);
        amt.step(&out.reference_m, DT);
        assert_eq!(out.phase, ShiftPhase::Aborted);
    }
    assert_eq!(tcu.abort_recoveries(), 0);
}

/// Steps the TCU against the AMT until `until` holds for its output (at most `max_steps`);
/// returns the steps taken.
fn step_until(
    tcu: &mut Tcu<NullController>,
    amt: &mut KinematicAmt,
    max_steps: usize,
    until: impl Fn(&TcuOutput) -> bool,
) -> usize {
    for k in 0..max_steps {
        let out = tcu.step(&amt.sensors(), DT);
        amt.step(&out.reference_m, DT);
        if until(&out) {
            return k;
        }
    }
    panic!("not within {max_steps} steps");
}

/// The shift's new gear will not engage (its sleeve stops short of the dogs): after the
/// re-synchronizations the shift aborts, and the TCU shifts back to the gear it came from
/// at once; that gear engages. Kept blocked, the return aborts too and is not retried.
#[test]
fn a_shift_whose_gear_would_not_engage_returns_to_the_last_gear_once() {
    let config = config();
    assert!(config.sequencer.return_to_last_gear);
    for block_the_return in [false, true] {
        let mut amt = KinematicAmt::in_gear(&config, 1);
        amt.dog_engagement_m = 0.0075;
        amt.shift_blocked_at_m = Some(0.007);
        let mut tcu = Tcu::new(
            &config,
            TcuMode::ForcedShift { target_gear: 2 },
            NullController,
        )
        .expect("tcu");
        step_until(&mut tcu, &mut amt, 10_000, |o| {
            o.phase == ShiftPhase::Aborted
        });
        if !block_the_return {
            amt.shift_blocked_at_m = None;
        }
        // The return starts at the next step.
        let out = tcu.step(&amt.sensors(), DT);
        amt.step(&out.reference_m, DT);
        assert_eq!(out.phase, ShiftPhase::ClutchDisengage);
        assert_eq!(tcu.returns_to_last_gear(), 1);
        let end = if block_the_return {
            ShiftPhase::Aborted
        } else {
            ShiftPhase::Idle
        };
        step_until(&mut tcu, &mut amt, 10_000, |o| o.phase == end);
        let records = tcu.shift_log().records();
        assert_eq!(
            records[0].outcome,
            ShiftOutcome::Aborted {
                phase: ShiftPhase::ShiftIn,
                reason: AbortReason::EngagementBlocked
            }
        );
        let back = records[1];
        assert!(back.return_to_last_gear);
        assert_eq!((back.from_gear, back.to_gear), (0, 1));
        if block_the_return {
            assert!(!back.completed());
            for _ in 0..3_000 {
                let out = tcu.step(&amt.sensors(), DT);
                amt.step(&out.reference_m, DT);
                assert_eq!(out.phase, ShiftPhase::Aborted, "latched");
            }
            assert_eq!(tcu.returns_to_last_gear(), 1, "not retried");
            assert_eq!(amt.engaged_gear(), 0);
        } else {
            assert!(back.completed());
            assert_eq!((tcu.current_gear(), amt.engaged_gear()), (1, 1));
        }
    }
}

/// In `Schedule` mode a gear whose engagement was blocked is left out: back in 1st at a
/// speed where the schedule wants 2nd, the TCU holds 1st.
#[test]
fn schedule_mode_does_not_choose_a_blocked_gear_again() {
    let config = config();
    let mut amt = KinematicAmt::in_gear(&config, 1);
    amt.vehicle_speed_mps = 8.0;
    amt.accel_pedal = 0.2;
    amt.dog_engagement_m = 0.0075;
    amt.shift_blocked_at_m = Some(0.007);
    let mut tcu = Tcu::new(&config, TcuMode::Schedule, NullController).expect("tcu");
    step_until(&mut tcu, &mut amt, 20_000, |o| {
        o.phase == ShiftPhase::Aborted
    });
    assert!(tcu.gear_blocked(2));
    amt.shift_blocked_at_m = None;
    step_until(&mut tcu, &mut amt, 10_000, |o| o.phase == ShiftPhase::Idle);
    assert_eq!(tcu.current_gear(), 1);
    for _ in 0..5_000 {
        let out = tcu.step(&amt.sensors(), DT);
        amt.step(&out.reference_m, DT);
        assert_eq!(out.phase, ShiftPhase::Idle, "no new attempt at 2nd");
    }
    assert_eq!(tcu.shift_log().completed() + tcu.shift_log().aborted(), 2);
    assert_eq!(amt.engaged_gear(), 1);
}

/// The engine speed request holds from ShiftOut through the whole of ClutchEngage (its
/// slip phase after the kiss point included), so the clutch locks on an engine that
/// follows the driveline by its own speed loop; none before the clutch is open, none
/// after the shift, none at all with matching off.
#[test]
fn the_engine_speed_request_runs_from_shift_out_until_the_clutch_has_locked() {
    for matching in [true, false] {
        let mut config = config();
        config.sequencer.engine_speed_matching = matching;
        let mut amt = KinematicAmt::in_gear(&config, 1);
        let mut tcu = Tcu::new(
            &config,
            TcuMode::ForcedShift { target_gear: 2 },
            NullController,
        )
        .expect("tcu");
        let output_rad_s = 60.0;
        let ratio = config.lookup.gear(2).expect("gear 2").ratio;
        let kiss = config.sequencer.engage.kiss_point_m;
        let mut requests_past_kiss = 0;
        let mut phases = Vec::new();
        for step in 0..10_000 {
            // Shafts at the new gear's speeds: the ring synchronizes and the clutch locks
            // as soon as the sequencer lets them.
            let mut sensors = amt.sensors();
            sensors.output_shaft_speed_rad_s = output_rad_s;
            sensors.input_shaft_speed_rad_s = output_rad_s * ratio;
            sensors.engine_speed_rad_s = output_rad_s * ratio;
            let out = tcu.step(&sensors, DT);
            amt.step(&out.reference_m, DT);
            if phases.last() != Some(&out.phase) {
                phases.push(out.phase);
            }
            let requested = matching
                && matches!(
                    out.phase,
                    ShiftPhase::ShiftOut
                        | ShiftPhase::Select
                        | ShiftPhase::ShiftIn
                        | ShiftPhase::ClutchEngage
                );
            let expected = if requested { output_rad_s * ratio } else { 0.0 };
            assert_eq!(
                out.engine_speed_request_rad_s, expected,
                "matching {matching}, {:?} at step {step}",
                out.phase
            );
            if out.phase == ShiftPhase::ClutchEngage
                && sensors.position_m[CLUTCH] > kiss + 1e-4
                && out.engine_speed_request_rad_s > 0.0
            {
                requests_past_kiss += 1;
            }
            if out.phase == ShiftPhase::Idle && step > 0 {
                break;
            }
        }
        assert_eq!(phases.last(), Some(&ShiftPhase::Idle), "{phases:?}");
        assert_eq!(phases.len(), 6, "{phases:?}");
        assert_eq!(
            requests_past_kiss > 0,
            matching,
            "past the kiss point: {requests_past_kiss} steps with a request"
        );
    }
}
