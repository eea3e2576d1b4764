//! The TCU's diagnosis, monitor by monitor, on measurement sequences built from the
//! physics each monitor relies on: a fault's sequence confirms its DTC after the debounce
//! (not before), the healthy sequence beside it confirms nothing; the fault memory's
//! statuses, counts and freeze frame; the reactions through the TCU.

use ctrl_rt::diagnosis::{Diagnosis, DtcStatus, Observation, Reaction};
use ctrl_rt::supervisor::AbortReason;
use ctrl_rt::{CtrlConfig, ShiftPhase};
use ipc_types::{CLUTCH, SELECT, SHIFT, Sensors};

const DT: f64 = 1e-3;

fn config() -> CtrlConfig {
    CtrlConfig::default_embedded().expect("embedded ctrl.toml")
}

/// Idle in 2nd at 50 rad/s on the output shaft, every actuator at rest on its reference.
fn idle_in_second() -> Sensors {
    Sensors {
        position_m: [0.010, 0.009, 0.0098],
        input_shaft_speed_rad_s: 1.81 * 50.0,
        output_shaft_speed_rad_s: 50.0,
        engine_speed_rad_s: 1.81 * 50.0,
        vehicle_speed_mps: 5.0,
        engaged_gear: 2,
        supply_voltage_v: 24.0,
        ..Sensors::default()
    }
}

/// Steps `diagnosis` over `steps` steps of 1 ms from `start_s`, the measurements and the
/// voltages of each from `at(k)`; returns the time of the first confirmation, if any.
fn run(
    diagnosis: &mut Diagnosis,
    start_s: f64,
    steps: usize,
    mut at: impl FnMut(usize) -> (Sensors, [f64; 3]),
) -> Option<f64> {
    let mut first = None;
    for k in 0..steps {
        let (sensors, voltage) = at(k);
        let now_s = start_s + k as f64 * DT;
        let observation = Observation {
            sensors: &sensors,
            commanded_voltage_v: voltage,
            phase: ShiftPhase::Idle,
            tcu_gear: 2,
            now_s,
        };
        if diagnosis.update(&observation).is_some() && first.is_none() {
            first = Some(now_s);
        }
    }
    first
}

fn status(diagnosis: &Diagnosis, name: &str) -> Option<DtcStatus> {
    diagnosis
        .memory()
        .dtcs()
        .into_iter()
        .find(|d| d.name == name)
        .map(|d| d.status)
}

fn assert_healthy(sequence: impl FnMut(usize) -> (Sensors, [f64; 3]), what: &str) {
    let mut d = Diagnosis::new(&config());
    assert_eq!(run(&mut d, 0.0, 2000, sequence), None, "{what}");
    assert_eq!(
        d.memory().confirmed_count(),
        0,
        "{what}: {:?}",
        d.memory().dtcs()
    );
}

#[test]
fn an_actuator_at_rest_in_gear_confirms_nothing() {
    assert_healthy(|_| (idle_in_second(), [0.0; 3]), "at rest");
}

#[test]
fn a_broken_position_wire_is_out_of_range_after_the_debounce() {
    let mut d = Diagnosis::new(&config());
    let confirmed = run(&mut d, 0.0, 50, |k| {
        let mut s = idle_in_second();
        if k >= 10 {
            s.position_m[SHIFT] = f64::NAN;
        }
        (s, [0.0; 3])
    });
    // 10 ms healthy, then 3 ms of debounce.
    let t = confirmed.expect("confirmed");
    assert!((t - 0.013).abs() < 1e-9, "{t}");
    assert_eq!(status(&d, "shift.sensor_range"), Some(DtcStatus::Confirmed));
    assert_eq!(d.reaction(), Reaction::Neutral);
    let report = d.report_section();
    let dtc = report
        .dtcs
        .iter()
        .find(|x| x.name == "shift.sensor_range")
        .expect("the entry");
    assert_eq!(dtc.code, "0x0103");
    let frame = dtc.freeze_frame.expect("a freeze frame");
    assert!(frame.position_m[SHIFT].is_nan() && (frame.time_s - t).abs() < 1e-12);
    // A reading a little beyond the travel is in range; 4 mm beyond is not.
    let mut beyond = Diagnosis::new(&config());
    run(&mut beyond, 0.0, 20, |_| {
        let mut s = idle_in_second();
        s.position_m[CLUTCH] = 0.010 + 0.004;
        (s, [0.0; 3])
    })
    .expect("4 mm beyond the clutch's travel");
    assert_healthy(
        |_| {
            let mut s = idle_in_second();
            s.position_m[CLUTCH] = 0.010 + 0.002;
            (s, [0.0; 3])
        },
        "2 mm beyond",
    );
}

#[test]
fn a_position_step_faster_than_the_mechanism_is_implausible() {
    let mut d = Diagnosis::new(&config());
    let confirmed = run(&mut d, 0.0, 40, |k| {
        let mut s = idle_in_second();
        // An offset of 2 mm from step 10 on: one step of 2 mm, then steady.
        if k >= 10 {
            s.position_m[SELECT] += 0.002;
        }
        (s, [0.0; 3])
    });
    // A single implausible step is not confirmed by a 2 ms debounce, but the mismatch
    // monitor sees the offset against the resting motor.
    assert_eq!(status(&d, "select.position_rate"), Some(DtcStatus::Pending));
    assert_eq!(
        status(&d, "select.position_motor_mismatch"),
        Some(DtcStatus::Confirmed)
    );
    assert!(confirmed.is_some());
    // A sensor jumping about for good (a loose contact) is confirmed.
    let mut loose = Diagnosis::new(&config());
    run(&mut loose, 0.0, 40, |k| {
        let mut s = idle_in_second();
        s.position_m[SELECT] += if k % 2 == 0 { 0.0 } else { 0.001 };
        (s, [0.0; 3])
    })
    .expect("confirmed");
    assert_eq!(
        status(&loose, "select.position_rate"),
        Some(DtcStatus::Confirmed)
    );
}

/// The shift sleeve swinging +-8 mm with a 0.5 s period (0.1 m/s at its fastest), the
/// motor speed the derivative through the mechanism ratio, driven by its back-EMF's
/// voltage (no load, no current); with `stuck_from`, the position reads frozen from that
/// step on.
fn shift_travel(k: usize, stuck_from: Option<usize>) -> (Sensors, [f64; 3]) {
    let motor = config().actuators.shift;
    let w = 2.0 * std::f64::consts::PI / 0.5;
    let position = |k: usize| 0.008 * (w * k as f64 * DT).sin();
    let mut s = idle_in_second();
    s.position_m[SHIFT] = position(stuck_from.map_or(k, |from| k.min(from)));
    s.motor_speed_rad_s[SHIFT] = 0.008 * w * (w * k as f64 * DT).cos() / motor.mechanism_m_per_rad;
    let volts = motor.back_emf_v_per_rad_s * s.motor_speed_rad_s[SHIFT];
    (s, [0.0, 0.0, volts])
}

#[test]
fn a_position_that_stops_while_the_motor_turns_is_a_mismatch() {
    assert_healthy(|k| shift_travel(k, None), "travelling");
    let mut d = Diagnosis::new(&config());
    let confirmed = run(&mut d, 0.0, 150, |k| shift_travel(k, Some(20)));
    let t = confirmed.expect("confirmed");
    assert_eq!(
        status(&d, "shift.position_motor_mismatch"),
        Some(DtcStatus::Confirmed)
    );
    // The residual passes 1 mm once the sleeve has moved on ~1 mm unseen (~10 ms at
    // 0.1 m/s), then 20 ms of debounce: within the documented 0.1 s.
    assert!(t > 0.020 + 0.020 && t < 0.020 + 0.1, "{t}");
    assert_eq!(d.reaction(), Reaction::AbortShift);
}

#[test]
fn current_without_motion_is_a_jam_after_its_debounce_only() {
    let jam = config().diagnosis.jam;
    let stalled = |current: f64| {
        move |_| {
            let mut s = idle_in_second();
            s.motor_current_a[SHIFT] = current;
            (s, [0.0, 0.0, 10.0])
        }
    };
    let mut d = Diagnosis::new(&config());
    let confirmed = run(&mut d, 0.0, 400, stalled(jam.current_a[SHIFT] * 1.2));
    let t = confirmed.expect("confirmed");
    assert!((t - jam.debounce_s).abs() < 1.5e-3, "{t}");
    assert_eq!(status(&d, "shift.jam"), Some(DtcStatus::Confirmed));
    // The same current for less than the debounce (a synchronization) stays pending.
    let mut short = Diagnosis::new(&config());
    let steps = (0.8 * jam.debounce_s / DT) as usize;
    assert_eq!(
        run(&mut short, 0.0, steps, stalled(jam.current_a[SHIFT] * 1.2)),
        None
    );
    assert_eq!(status(&short, "shift.jam"), Some(DtcStatus::Pending));
    assert_healthy(stalled(jam.current_a[SHIFT] * 0.8), "below the jam current");
}

#[test]
fn a_voltage_on_a_resting_motor_without_current_is_an_open_circuit() {
    let r = config().actuators.clutch.resistance_ohm;
    let driven = |current: f64| {
        move |_| {
            let mut s = idle_in_second();
            s.motor_current_a[CLUTCH] = current;
            (s, [12.0, 0.0, 0.0])
        }
    };
    let mut d = Diagnosis::new(&config());
    let t = run(&mut d, 0.0, 100, driven(0.0)).expect("confirmed");
    assert!((t - 0.010).abs() < 1.5e-3, "{t}");
    assert_eq!(
        status(&d, "clutch.open_circuit"),
        Some(DtcStatus::Confirmed)
    );
    // A supply at half its nominal voltage still drives half of V/R: no open circuit.
    assert_healthy(driven(0.5 * 12.0 / r), "a low supply");
}

/// The clutch motor at `speed` (its position following through the mechanism ratio) with
/// `volts` commanded and the current a winding of `resistance_ohm` lets through:
/// `V - k w = R i`.
fn clutch_driven(
    motor: &amt_core::controller::MotorCalibration,
    k: usize,
    speed: f64,
    volts: f64,
    resistance_ohm: f64,
) -> (Sensors, [f64; 3]) {
    let mut s = idle_in_second();
    s.position_m[CLUTCH] = 0.002 + motor.mechanism_m_per_rad * speed * k as f64 * DT;
    s.motor_speed_rad_s[CLUTCH] = speed;
    s.motor_current_a[CLUTCH] = (volts - motor.back_emf_v_per_rad_s * speed) / resistance_ohm;
    (s, [volts, 0.0, 0.0])
}

#[test]
fn a_current_the_voltage_across_the_winding_cannot_drive_is_implausible() {
    let motor = config().actuators.clutch;
    let r = motor.resistance_ohm;
    let plausibility = config().diagnosis.current_plausibility;
    let (debounce_s, window_s) = (plausibility.debounce_s, plausibility.window_s);
    let confirmed = |speed: f64, volts: f64, resistance_ohm: f64, sign: f64| {
        let mut d = Diagnosis::new(&config());
        let t = run(&mut d, 0.0, 100, |k| {
            let (mut s, v) = clutch_driven(&motor, k, speed, volts, resistance_ohm);
            s.motor_current_a[CLUTCH] *= sign;
            (s, v)
        });
        (t, d)
    };
    // At rest (6 V: 17 A, below the jam current) and turning at 50 rad/s (11 V, 3.8 V of
    // it back-EMF): the sound winding, and one at -40 deg C (74 % of its resistance), are
    // plausible; a quarter of the resistance (shorted turns) and a current against the
    // command (a bridge driving the other way) are not, after the debounce.
    for (speed, volts) in [(0.0, 6.0), (50.0, 11.0)] {
        for resistance_ohm in [r, 0.74 * r] {
            let (t, d) = confirmed(speed, volts, resistance_ohm, 1.0);
            assert_eq!(
                t,
                None,
                "{speed} rad/s, {resistance_ohm} ohm: {:?}",
                d.memory().dtcs()
            );
        }
        for (resistance_ohm, sign) in [(0.25 * r, 1.0), (r, -1.0)] {
            let (t, d) = confirmed(speed, volts, resistance_ohm, sign);
            // The debounce, after the window has filled enough to judge (a 17 A current
            // passes 20 % of V/R in RMS after ~10 ms of the 10 ms window).
            let t = t.expect("confirmed");
            assert!(
                t >= debounce_s && t <= debounce_s + 2.0 * window_s,
                "{speed} rad/s, {resistance_ohm} ohm, sign {sign}: {t}"
            );
            assert_eq!(
                status(&d, "clutch.current_plausibility"),
                Some(DtcStatus::Confirmed)
            );
            assert_eq!(d.reaction(), Reaction::AbortShift);
        }
    }
    // A dead current sense (or an open circuit) in motion: 7 V across the winding, 0 A.
    let (t, d) = confirmed(50.0, 11.0, r, 0.0);
    assert!(t.is_some_and(|t| t <= debounce_s + 2.0 * window_s), "{t:?}");
    assert_eq!(
        status(&d, "clutch.current_plausibility"),
        Some(DtcStatus::Confirmed)
    );
    // Too little current to judge (a short at 0.5 V: 5.6 A, under 20 % of V/R) is not.
    assert_healthy(
        |k| clutch_driven(&motor, k, 0.0, 0.5, 0.25 * r),
        "too little current",
    );
}

/// The clutch motor opening the clutch at about 260 rad/s on about 14 A, speed and current
/// varying out of step (neither a multiple of the other), its winding of `resistance_ohm`
/// and back-EMF constant `k`: it is commanded the armature equation's `u = R i + k w`.
fn clutch_opening(step: usize, resistance_ohm: f64, k: f64) -> (Sensors, [f64; 3]) {
    use std::f64::consts::TAU;
    let motor = config().actuators.clutch;
    let t = step as f64 * DT;
    let (period, swing) = (0.02, 15.0);
    let speed = 260.0 + swing * (TAU * t / period).sin();
    let turned_rad = 260.0 * t + swing * period / TAU * (1.0 - (TAU * t / period).cos());
    let current = 14.0 + 1.5 * (TAU * t / 0.013).cos();
    let mut s = idle_in_second();
    s.motor_speed_rad_s[CLUTCH] = speed;
    s.motor_current_a[CLUTCH] = current;
    s.position_m[CLUTCH] = motor.mechanism_m_per_rad * turned_rad;
    (s, [resistance_ohm * current + k * speed, 0.0, 0.0])
}

/// A hot motor (copper +0.39 %/K, ferrite magnets -0.2 %/K: at 170 deg C R x 1.57 and
/// k x 0.71) running fast on a moderate current is neither a shorted nor an open winding:
/// the back-EMF constant is fitted with the resistance. With the back-EMF fixed at its
/// calibration the same motor would be called shorted; the same motion with a quarter of
/// the resistance and the calibrated back-EMF is shorted turns.
#[test]
fn a_hot_motor_running_fast_is_not_a_shorted_one() {
    let motor = config().actuators.clutch;
    let (r, k) = (motor.resistance_ohm, motor.back_emf_v_per_rad_s);
    let hot = 170.0 - 25.0;
    let (r_hot, k_hot) = (r * (1.0 + 0.00393 * hot), k * (1.0 - 0.002 * hot));
    let confirmed = |config: &CtrlConfig, resistance_ohm: f64, k: f64| {
        let mut d = Diagnosis::new(config);
        let t = run(&mut d, 0.0, 80, |n| clutch_opening(n, resistance_ohm, k));
        (t, d.memory().dtcs())
    };
    for (what, resistance_ohm, k) in [("hot", r_hot, k_hot), ("as calibrated", r, k)] {
        let (t, dtcs) = confirmed(&config(), resistance_ohm, k);
        assert_eq!(t, None, "{what}: {dtcs:?}");
    }
    let (t, dtcs) = confirmed(&config(), 0.25 * r, k);
    assert!(t.is_some(), "shorted turns: {dtcs:?}");
    assert!(
        dtcs.iter()
            .any(|d| d.name == "clutch.current_plausibility" && d.status == DtcStatus::Confirmed)
    );
    let mut fixed = config();
    fixed.diagnosis.current_plausibility.back_emf_tolerance = 0.0;
    let (t, dtcs) = confirmed(&fixed, r_hot, k_hot);
    assert!(t.is_some(), "the back-EMF fixed: {dtcs:?}");
}

#[test]
fn a_broken_or_implausible_shaft_speed_is_out_of_range_after_the_debounce() {
    let c = config().diagnosis.speed_sensor_range;
    for (speed, dtc) in [
        (f64::NAN, true),
        (1.2 * c.max_shaft_speed_rad_s, true),
        (0.9 * c.max_shaft_speed_rad_s, false),
    ] {
        let mut d = Diagnosis::new(&config());
        let t = run(&mut d, 0.0, 50, |k| {
            let mut s = idle_in_second();
            if k >= 10 {
                s.output_shaft_speed_rad_s = speed;
            }
            (s, [0.0; 3])
        });
        if dtc {
            let t = t.expect("confirmed");
            assert!((t - 0.010 - c.debounce_s).abs() < 1e-9, "{speed}: {t}");
            assert_eq!(
                status(&d, "gearbox.speed_sensor_range"),
                Some(DtcStatus::Confirmed)
            );
            assert_eq!(d.reaction(), Reaction::LimpHome);
        } else {
            assert_eq!(t, None, "{speed}");
        }
    }
    let mut d = Diagnosis::new(&config());
    run(&mut d, 0.0, 20, |_| {
        let mut s = idle_in_second();
        s.vehicle_speed_mps = f64::NAN;
        (s, [0.0; 3])
    })
    .expect("a broken vehicle speed");
}

#[test]
fn in_gear_without_the_gears_ratio_the_gear_is_not_held() {
    let mut d = Diagnosis::new(&config());
    let t = run(&mut d, 0.0, 300, |k| {
        let mut s = idle_in_second();
        if k >= 50 {
            // The sleeve jumped out: the input shaft runs free of the output.
            s.input_shaft_speed_rad_s = 1.3 * 50.0;
        }
        (s, [0.0; 3])
    })
    .expect("confirmed");
    let debounce = config().diagnosis.gear_not_held.debounce_s;
    assert!((t - (0.050 + debounce)).abs() < 1.5e-3, "{t}");
    assert_eq!(
        status(&d, "gearbox.gear_not_held"),
        Some(DtcStatus::Confirmed)
    );
    // 3 % off the ratio (driveline shuffle) is held.
    assert_healthy(
        |_| {
            let mut s = idle_in_second();
            s.input_shaft_speed_rad_s = 1.03 * 1.81 * 50.0;
            (s, [0.0; 3])
        },
        "shuffle",
    );
}

#[test]
fn the_fault_memory_confirms_heals_and_counts_occurrences() {
    let heal = config().diagnosis.heal_time_s;
    let mut d = Diagnosis::new(&config());
    let broken = |on: bool| {
        let mut s = idle_in_second();
        if on {
            s.position_m[SELECT] = f64::NAN;
        }
        (s, [0.0; 3])
    };
    // Two ms of a broken wire: seen, not confirmed.
    run(&mut d, 0.0, 2, |_| broken(true));
    run(&mut d, 0.002, 10, |_| broken(false));
    assert_eq!(status(&d, "select.sensor_range"), Some(DtcStatus::Pending));
    // Confirmed, then absent past the heal time: healed; the reaction stays.
    run(&mut d, 0.012, 10, |_| broken(true)).expect("confirmed");
    let heal_steps = (heal / DT) as usize + 5;
    run(&mut d, 0.022, heal_steps, |_| broken(false));
    assert_eq!(status(&d, "select.sensor_range"), Some(DtcStatus::Healed));
    assert_eq!(d.reaction(), Reaction::Neutral);
    // Again: a second occurrence, the freeze frame still the first one's.
    let again = 0.022 + heal_steps as f64 * DT;
    run(&mut d, again, 10, |_| broken(true)).expect("confirmed again");
    let report = d.report_section();
    let dtc = report
        .dtcs
        .iter()
        .find(|x| x.name == "select.sensor_range")
        .expect("entry");
    assert_eq!(dtc.status, DtcStatus::Confirmed);
    assert_eq!(dtc.occurrences, 2);
    assert!((dtc.first_confirmed_s.expect("first") - 0.015).abs() < 1e-9);
    assert!(dtc.last_confirmed_s.expect("last") > again);
    assert!((dtc.freeze_frame.expect("frame").time_s - 0.015).abs() < 1e-9);
    assert_eq!(report.confirmations.len(), 2);
    assert_eq!(report.confirmed, 1);
}

#[test]
fn a_sequencer_abort_is_a_dtc_at_once_and_diagnosis_can_be_switched_off() {
    let sensors = idle_in_second();
    let observation = Observation {
        sensors: &sensors,
        commanded_voltage_v: [0.0; 3],
        phase: ShiftPhase::ShiftIn,
        tcu_gear: 2,
        now_s: 1.0,
    };
    let mut d = Diagnosis::new(&config());
    assert_eq!(
        d.record_abort(AbortReason::Timeout, &observation),
        Some(Reaction::Record)
    );
    assert_eq!(
        status(&d, "gearbox.shift_timeout"),
        Some(DtcStatus::Confirmed)
    );
    assert_eq!(
        d.record_abort(AbortReason::InvalidSensors, &observation),
        None
    );

    let mut off = config();
    off.diagnosis.enabled = false;
    let mut d = Diagnosis::new(&off);
    assert_eq!(d.record_abort(AbortReason::Timeout, &observation), None);
    let mut broken = sensors;
    broken.position_m[SHIFT] = f64::NAN;
    assert_eq!(run(&mut d, 0.0, 50, |_| (broken, [0.0; 3])), None);
    assert!(!d.report_section().enabled);
}

#[test]
fn the_supply_below_its_floor_or_unreadable_is_under_voltage_and_above_its_ceiling_over() {
    let c = config().diagnosis;
    let at = |volts: f64| {
        move |_| {
            let mut s = idle_in_second();
            s.supply_voltage_v = volts;
            (s, [0.0; 3])
        }
    };
    for (volts, dtc, reaction) in [
        (
            c.under_voltage.limit_v - 0.5,
            "supply.under_voltage",
            Reaction::LimpHome,
        ),
        (f64::NAN, "supply.under_voltage", Reaction::LimpHome),
        (
            c.over_voltage.limit_v + 0.5,
            "supply.over_voltage",
            Reaction::Record,
        ),
    ] {
        let mut d = Diagnosis::new(&config());
        let t = run(&mut d, 0.0, 200, at(volts)).expect("confirmed");
        assert!(
            (t - c.under_voltage.debounce_s).abs() < 1.5e-3,
            "{volts}: {t}"
        );
        assert_eq!(status(&d, dtc), Some(DtcStatus::Confirmed), "{volts}");
        assert_eq!(d.reaction(), reaction);
        let frame = d.report_section().dtcs[0].freeze_frame.expect("frame");
        assert_eq!(frame.supply_voltage_v.to_bits(), volts.to_bits());
    }
    // Just above the floor: low enough to derate, not to refuse shifts.
    let mut d = Diagnosis::new(&config());
    run(&mut d, 0.0, 200, at(c.under_voltage.limit_v + 0.5)).expect("derating");
    assert_eq!(status(&d, "supply.under_voltage"), None, "above the floor");
    assert_eq!(d.reaction(), Reaction::Derate);
    assert_healthy(at(c.over_voltage.limit_v - 0.5), "just below the ceiling");
}

/// Under the low-supply limit (or unreadable) for the debounce: `supply.low_supply`, and the
/// TCU derates from then on, also once a stronger reaction (the floor's limp-home) follows.
#[test]
fn a_low_supply_derates_for_the_drive() {
    let c = config().diagnosis;
    assert!(c.low_supply.limit_v > c.under_voltage.limit_v);
    let at = |volts: f64| {
        move |_| {
            let mut s = idle_in_second();
            s.supply_voltage_v = volts;
            (s, [0.0; 3])
        }
    };
    for volts in [c.low_supply.limit_v - 0.5, f64::NAN] {
        let mut d = Diagnosis::new(&config());
        assert_eq!(d.output_scale(), 1.0);
        let t = run(&mut d, 0.0, 200, at(volts)).expect("confirmed");
        assert!((t - c.low_supply.debounce_s).abs() < 1.5e-3, "{volts}: {t}");
        assert_eq!(status(&d, "supply.low_supply"), Some(DtcStatus::Confirmed));
        assert_eq!(d.output_scale(), c.derate_fraction, "{volts}");
    }
    let mut d = Diagnosis::new(&config());
    run(&mut d, 0.0, 200, at(c.low_supply.limit_v - 0.5)).expect("derating");
    run(&mut d, 0.2, 200, at(c.under_voltage.limit_v - 0.5)).expect("the floor");
    assert_eq!(d.reaction(), Reaction::LimpHome);
    assert_eq!(d.output_scale(), c.derate_fraction, "still derating");
    // Healed, the drive stays derated (as reactions stay).
    run(&mut d, 0.4, 2000, at(24.0));
    assert_eq!(status(&d, "supply.low_supply"), Some(DtcStatus::Healed));
    assert_eq!(d.output_scale(), c.derate_fraction);
    assert_healthy(at(c.low_supply.limit_v + 0.5), "just above the limit");
}

/// Asks for a fixed voltage and keeps what it is told of the derating.
struct FixedVolts {
    volts: [f64; 3],
    told_scale: std::rc::Rc<std::cell::Cell<f64>>,
}

impl ctrl_rt::Controller for FixedVolts {
    fn kind(&self) -> ctrl_rt::ControllerKind {
        ctrl_rt::ControllerKind::Pid
    }
    fn reset(&mut self) {}
    fn update(&mut self, _input: &ctrl_rt::ControlInput<'_>) -> [f64; 3] {
        self.volts
    }
    fn set_output_scale(&mut self, scale: f64) {
        self.told_scale.set(scale);
    }
}

/// Derating: once `supply.low_supply` is confirmed the TCU commands the controller's
/// voltages times `derate_fraction` and tells the controller so; before, as asked.
#[test]
fn a_derating_tcu_scales_every_command_and_tells_its_controller() {
    let told = std::rc::Rc::new(std::cell::Cell::new(1.0));
    let controller = FixedVolts {
        volts: [6.0, -4.0, 12.0],
        told_scale: told.clone(),
    };
    let config = config();
    let low_v = config.diagnosis.low_supply.limit_v - 1.0;
    let fraction = config.diagnosis.derate_fraction;
    let mut tcu = ctrl_rt::Tcu::new(&config, ctrl_rt::TcuMode::Schedule, controller).expect("tcu");
    let mut sensors = idle_in_second();
    let out = tcu.step(&sensors, DT);
    assert_eq!(out.voltage_v, [6.0, -4.0, 12.0]);
    sensors.supply_voltage_v = low_v;
    let mut derated_at: Option<usize> = None;
    for k in 0..200 {
        let out = tcu.step(&sensors, DT);
        if out.voltage_v != [6.0, -4.0, 12.0] {
            derated_at.get_or_insert(k);
            assert_eq!(out.voltage_v, [6.0, -4.0, 12.0].map(|v| fraction * v));
        }
    }
    let k = derated_at.expect("derated");
    let debounce_steps = (config.diagnosis.low_supply.debounce_s / DT).round() as usize;
    assert!(k.abs_diff(debounce_steps) <= 1, "derated at step {k}");
    assert_eq!(told.get(), fraction);
    // (The motors do not move under these voltages: other monitors call that out too.)
    assert_eq!(
        status(tcu.diagnosis(), "supply.low_supply"),
        Some(DtcStatus::Confirmed)
    );
}
