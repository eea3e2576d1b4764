//! Shift schedule: upshift/downshift lines, hysteresis, pedal, standstill, and the TCU's
//! timing rules (one shift at a time, minimum interval).

mod common;

use common::{KinematicAmt, NullController};
use ctrl_rt::supervisor::ShiftSchedule;
use ctrl_rt::{CtrlConfig, ShiftPhase, Tcu, TcuMode};

const DT: f64 = 1.0e-3;

fn config() -> CtrlConfig {
    common::config_without_diagnosis()
}

#[test]
fn lines_hysteresis_pedal_and_standstill() {
    let config = config();
    let s = &config.schedule;
    let schedule = ShiftSchedule::new(s, 5);
    for g in 1..5_i32 {
        let i = (g - 1) as usize;
        let (up0, up1) = (s.upshift_mps_pedal0[i], s.upshift_mps_pedal1[i]);
        let (down0, down1) = (s.downshift_mps_pedal0[i], s.downshift_mps_pedal1[i]);
        // Up at the upshift line, not below it.
        assert_eq!(schedule.desired_gear(g, up0 + 0.01, 0.0), g + 1);
        assert_eq!(schedule.desired_gear(g, up0 - 0.01, 0.0), g);
        assert_eq!(schedule.desired_gear(g, up1 + 0.01, 1.0), g + 1);
        assert_eq!(schedule.desired_gear(g, up1 - 0.01, 1.0), g);
        // Down at the downshift line, not above it.
        assert_eq!(schedule.desired_gear(g + 1, down0 - 0.01, 0.0), g);
        assert_eq!(schedule.desired_gear(g + 1, down0 + 0.01, 0.0), g + 1);
        assert_eq!(schedule.desired_gear(g + 1, down1 - 0.01, 1.0), g);
        // Hysteresis: between the lines both gears stay.
        let between = 0.5 * (down0 + up0);
        assert_eq!(schedule.desired_gear(g, between, 0.0), g);
        assert_eq!(schedule.desired_gear(g + 1, between, 0.0), g + 1);
        // Half pedal: halfway line.
        let half = 0.5 * (up0 + up1);
        assert_eq!(schedule.desired_gear(g, half + 0.01, 0.5), g + 1);
        assert_eq!(schedule.desired_gear(g, half - 0.01, 0.5), g);
    }
    // Several steps at once; standstill means gear 1; neutral picks from speed.
    assert_eq!(schedule.desired_gear(5, 3.0, 0.0), 2);
    assert_eq!(schedule.desired_gear(3, 0.2, 0.0), 1);
    assert_eq!(schedule.desired_gear(0, 10.0, 0.0), 3);
    assert_eq!(schedule.desired_gear(0, 0.0, 0.0), 1);
    assert_eq!(schedule.desired_gear(5, 40.0, 1.0), 5);
}

#[test]
fn pedal_filter_is_first_order() {
    let config = config();
    let mut schedule = ShiftSchedule::new(&config.schedule, 5);
    schedule.update_pedal(0.0, DT);
    let tau = config.schedule.pedal_filter_time_s;
    let steps = (tau / DT).round() as usize;
    for _ in 0..steps {
        schedule.update_pedal(1.0, DT);
    }
    // After one time constant: 1 - 1/e = 0.632 (backward-Euler discretization, 1 ms steps).
    assert!(
        (schedule.pedal_filtered() - 0.632).abs() < 0.005,
        "{}",
        schedule.pedal_filtered()
    );
    schedule.update_pedal(f64::NAN, DT);
    assert!(schedule.pedal_filtered().is_finite());
}

/// Drive the TCU with a speed ramp on the kinematic AMT; return (start time, vehicle speed,
/// from, to) of every shift started.
fn shifts_on_ramp(speed_at: impl Fn(f64) -> f64, duration_s: f64) -> Vec<(f64, f64, i32, i32)> {
    shifts_and_records(speed_at, duration_s).0
}

type Started = Vec<(f64, f64, i32, i32)>;

fn shifts_and_records(
    speed_at: impl Fn(f64) -> f64,
    duration_s: f64,
) -> (Started, Vec<ctrl_rt::ShiftRecord>) {
    let config = config();
    let mut amt = KinematicAmt::in_gear(&config, 1);
    amt.rate_m_per_s = [0.2; 3];
    let mut tcu = Tcu::new(&config, TcuMode::Schedule, NullController).expect("tcu");
    let mut started = Vec::new();
    let mut previous = ShiftPhase::Idle;
    let steps = (duration_s / DT).round() as usize;
    for k in 0..steps {
        let t = k as f64 * DT;
        amt.vehicle_speed_mps = speed_at(t);
        let sensors = amt.sensors();
        let out = tcu.step(&sensors, DT);
        assert_ne!(out.phase, ShiftPhase::Aborted);
        if previous == ShiftPhase::Idle && out.phase == ShiftPhase::ClutchDisengage {
            started.push((
                t,
                sensors.vehicle_speed_mps,
                tcu.current_gear(),
                out.target_gear,
            ));
        }
        previous = out.phase;
        amt.step(&out.reference_m, DT);
    }
    assert_eq!(tcu.shift_log().aborted(), 0);
    (started, tcu.shift_log().records().to_vec())
}

#[test]
fn tcu_upshifts_and_downshifts_at_the_configured_speeds() {
    let config = config();
    let s = &config.schedule;
    // 0 -> 20 m/s in 40 s, hold, then back to 0 in 40 s, pedal 0.
    let ramp = |t: f64| {
        if t < 40.0 {
            0.5 * t
        } else if t < 45.0 {
            20.0
        } else {
            (20.0 - 0.5 * (t - 45.0)).max(0.0)
        }
    };
    let shifts = shifts_on_ramp(ramp, 90.0);
    let gears: Vec<(i32, i32)> = shifts.iter().map(|s| (s.2, s.3)).collect();
    assert_eq!(
        gears,
        [
            (1, 2),
            (2, 3),
            (3, 4),
            (4, 5),
            (5, 4),
            (4, 3),
            (3, 2),
            (2, 1)
        ]
    );
    // Each shift starts within one step of speed change (0.5 mm/s per ms) of its line.
    let lines = [
        s.upshift_mps_pedal0[0],
        s.upshift_mps_pedal0[1],
        s.upshift_mps_pedal0[2],
        s.upshift_mps_pedal0[3],
        s.downshift_mps_pedal0[3],
        s.downshift_mps_pedal0[2],
        s.downshift_mps_pedal0[1],
        s.downshift_mps_pedal0[0],
    ];
    for (shift, line) in shifts.iter().zip(lines) {
        assert!(
            (shift.1 - line).abs() <= 0.5 * DT + 1e-9,
            "{shift:?} vs line {line}"
        );
    }
}

#[test]
fn minimum_interval_and_one_shift_at_a_time() {
    let config = config();
    let min_interval = config.schedule.min_interval_s;
    // 0 -> 20 m/s in 2 s: the lines are crossed faster than shifts can run.
    let ramp = |t: f64| (10.0 * t).min(20.0);
    let (starts, records) = shifts_and_records(ramp, 12.0);
    assert_eq!(starts.last().map(|s| s.3), Some(5));
    assert_eq!(shifts_and_records(ramp, 12.0).0, starts, "deterministic");
    // Shifts never overlap; the next one starts exactly when the minimum interval after the
    // previous one's end has passed (the schedule wanted it all along).
    for pair in records.windows(2) {
        let gap = pair[1].start_s - pair[0].end_s;
        assert!(gap >= min_interval - 1e-9, "{gap}");
        assert!(gap <= min_interval + 1.5 * DT, "{gap}");
    }
    // The schedule skips gears when it asks for more than one step at once.
    assert!(records.len() < 4, "{records:?}");
    assert!(
        records.iter().any(|r| r.to_gear - r.from_gear > 1),
        "{records:?}"
    );
}
