//! Every gear change, up and down and skipping a gear, completes in order with both
//! actuator controllers on the realistic plant (force-limited synchronization, engine speed
//! matching, slip-controlled engagement, sensors on), at the README's controller rates
//! (1000, 500, 100 and 80 Hz, the last on a 2 kHz plant as `--rate-hz 2000
//! --controller-divisor 25`); the phase-overlap option completes them sooner; and a run
//! with the sensor noise on is bit-reproducible.
//!
//! Runs in-process (plant and TCU in one thread, as `--mode in-process`). Phase times are
//! printed (`--nocapture`), not asserted: the targets are figures for the report.

use std::time::Duration;

use amt_core::ManualClock;
use ctrl_rt::{
    ControllerKind, CtrlConfig, ShiftPhase, ShiftReport, Tcu, TcuMode, build_controller,
};
use plant_rt::closed_loop::{Actuation, ClosedLoop};
use plant_rt::{InitialCondition, Plant, PlantParams, SpeedTrace};
use tests::with_watchdog;

/// `(from, to, vehicle speed m/s)`: each neighbouring pair both ways at a speed inside the
/// schedule's hysteresis band, and two skip shifts.
const SHIFTS: [(i32, i32, f64); 10] = [
    (1, 2, 5.0),
    (2, 1, 4.0),
    (2, 3, 9.0),
    (3, 2, 8.0),
    (3, 4, 13.0),
    (4, 3, 12.0),
    (4, 5, 17.0),
    (5, 4, 16.0),
    (1, 3, 7.0),
    (3, 1, 3.0),
];

/// The README's controller rates as `(plant rate Hz, controller divisor)`: 1000, 500 and
/// 100 Hz on the 1 kHz plant, 80 Hz on a 2 kHz plant (`amt-hil --rate-hz 2000
/// --controller-divisor 25`).
const RATES: [(f64, u32); 4] = [(1000.0, 1), (1000.0, 2), (1000.0, 10), (2000.0, 25)];

/// The controller rate of `(plant rate, divisor)`, Hz.
fn controller_hz((plant_hz, divisor): (f64, u32)) -> f64 {
    plant_hz / f64::from(divisor)
}

/// Simulated time a shift may take at most: the scenario's 4 s (`shift-1-2`).
const SHIFT_S: f64 = 4.0;

struct Outcome {
    shift: ShiftReport,
    /// `Debug` of the final plant state: equal runs give equal bytes.
    fingerprint: String,
    dog_clashes: u64,
    /// The plant's peak motor speeds over the shift `[clutch, select, shift]`, rad/s.
    peak_motor_speed_rad_s: [f64; 3],
    /// The plant's peak armature currents over the run `[clutch, select, shift]`, A.
    peak_motor_current_a: [f64; 3],
}

/// One shift at controller divisor `controller_divisor` on the 1 kHz plant.
fn shift(
    kind: ControllerKind,
    case: (i32, i32, f64),
    controller_divisor: u32,
    overlap: bool,
) -> Outcome {
    shift_at(kind, case, (1000.0, controller_divisor), overlap)
}

/// One shift at `rate` (plant rate, controller divisor).
fn shift_at(
    kind: ControllerKind,
    case: (i32, i32, f64),
    rate: (f64, u32),
    overlap: bool,
) -> Outcome {
    let mpc = amt_mpc::MpcConfig::default_embedded().expect("mpc config");
    shift_with(kind, case, rate, overlap, &mpc)
}

fn shift_with(
    kind: ControllerKind,
    (from, to, speed): (i32, i32, f64),
    (plant_hz, controller_divisor): (f64, u32),
    overlap: bool,
    mpc: &amt_mpc::MpcConfig,
) -> Outcome {
    // The plant's clutch is the one the MPC's model assumes (the launcher refuses another).
    let mut params = PlantParams::default_embedded();
    params.clutch.concept = mpc.model.clutch.concept;
    let mut ctrl = CtrlConfig::default_embedded().expect("ctrl config");
    ctrl.sequencer.overlap.enabled = overlap;
    let initial = InitialCondition {
        gear: from,
        vehicle_speed_mps: speed,
    };
    let plant = Plant::new(&params, &initial, SpeedTrace::Constant(speed)).expect("plant");
    params.check_step(1.0 / plant_hz).expect("a stable step");
    let mut looped = ClosedLoop::new(plant, 1.0 / plant_hz, controller_divisor, 1000);
    let controller =
        build_controller(kind, &ctrl, mpc, Box::new(ManualClock::new(0))).expect("controller");
    let mut tcu =
        Tcu::new(&ctrl, TcuMode::ForcedShift { target_gear: to }, controller).expect("tcu");
    let mut applied = Actuation::default();
    let mut peak_motor_current_a = [0.0f64; 3];
    for _ in 0..(SHIFT_S * plant_hz) as u64 {
        if looped.control_due() {
            let out = tcu.step(&looped.sensors(), looped.control_dt_s());
            applied = Actuation {
                voltage_v: out.voltage_v,
                torque_cut: out.torque_cut,
                engine_speed_request_rad_s: out.engine_speed_request_rad_s,
                reference_m: out.reference_m,
                target_gear: out.target_gear,
                phase: out.phase as u8,
                ..Actuation::default()
            };
        }
        looped.advance(&applied);
        for (peak, a) in peak_motor_current_a
            .iter_mut()
            .zip(looped.plant().state().actuators)
        {
            *peak = peak.max(a.motor.current_a.abs());
        }
        if tcu.phase() == ShiftPhase::Idle && tcu.shift_log().completed() == 1 {
            break;
        }
    }
    let shift = tcu
        .shift_reports(&looped.sensors())
        .into_iter()
        .next()
        .expect("the shift started");
    let peak_motor_speed_rad_s = looped
        .quality_report()
        .shifts
        .first()
        .expect("the monitor saw the shift")
        .peak_motor_speed_rad_s;
    Outcome {
        shift,
        fingerprint: format!("{:?}", looped.plant().state()),
        dog_clashes: looped.plant().state().counters.dog_clashes,
        peak_motor_speed_rad_s,
        peak_motor_current_a,
    }
}

fn assert_complete(kind: ControllerKind, divisor: u32, case: (i32, i32, f64), o: &Outcome) {
    assert_complete_at(kind, (1000.0, divisor), case, o);
}

fn assert_complete_at(kind: ControllerKind, rate: (f64, u32), case: (i32, i32, f64), o: &Outcome) {
    let label = format!(
        "{kind:?} at {} Hz, {}->{}",
        controller_hz(rate),
        case.0,
        case.1
    );
    assert!(
        o.shift.completed && !o.shift.aborted,
        "{label}: {:?}",
        o.shift
    );
    let names: Vec<&str> = o.shift.phases.iter().map(|p| p.phase.name()).collect();
    assert_eq!(
        names,
        [
            "clutch_disengage",
            "shift_out",
            "select",
            "shift_in",
            "clutch_engage"
        ],
        "{label}"
    );
    // The TCU passes the sleeve only synchronized, so it never ratchets from tooth to
    // tooth; but a tip that lands next to a tooth apex with the ring's residual slip
    // (below 3 rad/s) driving against it is pushed over that one apex before it finds the
    // gap: at most one ratchet (plant-rt's synchronizer tests: "at most over the apex it
    // met"). Measured: one, on the MPC's 3->1 at 80 Hz.
    assert!(
        o.dog_clashes <= 1,
        "{label}: {} dog clashes: the sleeve ratcheted over the dogs",
        o.dog_clashes
    );
}

fn row(label: &str, o: &Outcome) -> String {
    let phases: Vec<String> = o
        .shift
        .phases
        .iter()
        .map(|p| format!("{:.3}", p.duration_s))
        .collect();
    format!(
        "  {label:<22} {}  total {:.3} s\n",
        phases.join(" "),
        o.shift.total_s
    )
}

/// The README's claim in full: every shift of [`SHIFTS`] at every rate of [`RATES`], for
/// one controller (the two controllers are two tests, so they run side by side).
fn every_shift_at_every_rate(kind: ControllerKind) {
    let table = with_watchdog("shift matrix", Duration::from_secs(1200), move || {
        let mut table = String::new();
        for rate in RATES {
            for case in SHIFTS {
                let o = shift_at(kind, case, rate, false);
                assert_complete_at(kind, rate, case, &o);
                let label = format!("{kind:?} {} Hz {}->{}", controller_hz(rate), case.0, case.1);
                table.push_str(&row(&label, &o));
            }
        }
        table
    });
    eprintln!("phase times (s) by controller rate:\n{table}");
}

#[test]
fn every_shift_completes_with_the_pid_at_1000_500_100_and_80_hz() {
    every_shift_at_every_rate(ControllerKind::Pid);
}

#[test]
fn every_shift_completes_with_the_mpc_at_1000_500_100_and_80_hz() {
    every_shift_at_every_rate(ControllerKind::Mpc);
}

#[test]
fn phase_overlap_completes_every_shift_sooner_than_the_sequence() {
    let table = with_watchdog("overlap", Duration::from_secs(600), || {
        let mut table = String::new();
        for kind in [ControllerKind::Pid, ControllerKind::Mpc] {
            for case in [SHIFTS[0], SHIFTS[3], SHIFTS[6], SHIFTS[8]] {
                let sequential = shift(kind, case, 1, false);
                let overlapped = shift(kind, case, 1, true);
                assert_complete(kind, 1, case, &overlapped);
                assert!(
                    overlapped.shift.total_s < sequential.shift.total_s,
                    "{kind:?} {case:?}: overlap {} s, sequential {} s",
                    overlapped.shift.total_s,
                    sequential.shift.total_s
                );
                table.push_str(&row(
                    &format!("{kind:?} {}->{} seq", case.0, case.1),
                    &sequential,
                ));
                table.push_str(&row(
                    &format!("{kind:?} {}->{} overlap", case.0, case.1),
                    &overlapped,
                ));
            }
        }
        table
    });
    eprintln!("sequential against overlapped phases (s):\n{table}");
}

#[test]
fn a_shift_with_sensor_noise_on_is_bit_reproducible() {
    let params = PlantParams::default_embedded();
    assert!(
        params.sensors.enabled,
        "the default plant measures through its sensors"
    );
    let (a, b) = with_watchdog("determinism", Duration::from_secs(300), || {
        (
            shift(ControllerKind::Mpc, SHIFTS[0], 1, false),
            shift(ControllerKind::Mpc, SHIFTS[0], 1, false),
        )
    });
    assert_eq!(a.fingerprint, b.fingerprint);
    assert_eq!(a.shift, b.shift);
}

/// How far above its limit the MPC may let a motor run on the plant at controller divisor
/// `divisor` (plant 1 kHz): the speed it measures is a count difference over the last 1 ms
/// tick (plant.toml sensors: 3.14 rad/s resolution, 1 % of the limit, half a tick late),
/// plus 1 % for what the model misses; at 100 and 83 Hz one more percent, the limit binding
/// only at samples 10-12 ms apart, longer than the motors' 6-9 ms mechanical time constants.
fn speed_limit_tolerance(divisor: u32) -> f64 {
    if divisor <= 2 { 0.02 } else { 0.03 }
}

fn worst_speed_excess(o: &Outcome, limits: &[f64; 3]) -> (usize, f64) {
    (0..3)
        .map(|a| (a, o.peak_motor_speed_rad_s[a] / limits[a] - 1.0))
        .max_by(|x, y| x.1.total_cmp(&y.1))
        .expect("three motors")
}

/// How far the plant's motor torque may exceed the MPC's torque rows (the current lags the
/// voltage the rows are written on by L/R).
const TORQUE_TOLERANCE: f64 = 1.02;

#[test]
fn the_mpc_holds_its_motor_speed_and_torque_limits_on_the_plant() {
    let mpc = amt_mpc::MpcConfig::default_embedded().expect("mpc config");
    let limits = mpc.limits.motors().map(|m| m.motor_speed_rad_s);
    let torque_limits = mpc.limits.motors().map(|m| m.motor_torque_n_m);
    let torque_constants = CtrlConfig::default_embedded()
        .expect("ctrl config")
        .actuators
        .motors()
        .map(|m| m.torque_constant_n_m_per_a());
    let table = with_watchdog("speed limits", Duration::from_secs(600), move || {
        let mut table = String::new();
        let mut over = Vec::new();
        let mut cases: Vec<(u32, (i32, i32, f64))> = SHIFTS.iter().map(|&c| (1, c)).collect();
        for divisor in [2, 10, 12] {
            cases.extend([
                (divisor, SHIFTS[0]),
                (divisor, SHIFTS[7]),
                (divisor, SHIFTS[9]),
            ]);
        }
        for (divisor, case) in cases {
            let o = shift(ControllerKind::Mpc, case, divisor, false);
            assert_complete(ControllerKind::Mpc, divisor, case, &o);
            let (a, excess) = worst_speed_excess(&o, &limits);
            // The torque rows (eq. 15-17) hold too, on k_t i of the plant's armature current,
            // within 2 %: also where the sleeve meets the ring with the largest slip (the
            // ring stops the motor and its back-EMF goes), which the hybrid prediction sees
            // coming.
            for m in 0..3 {
                let torque = torque_constants[m] * o.peak_motor_current_a[m];
                if torque > torque_limits[m] * TORQUE_TOLERANCE {
                    over.push(format!(
                        "{} Hz {}->{}: motor {m} torque {torque:.3} N m, limit {} N m",
                        1000 / divisor,
                        case.0,
                        case.1,
                        torque_limits[m]
                    ));
                }
            }
            table.push_str(&format!(
                "  {:>4} Hz {}->{}  peak {:?} rad/s, {:?} N m\n",
                1000 / divisor,
                case.0,
                case.1,
                o.peak_motor_speed_rad_s.map(|w| (w * 10.0).round() / 10.0),
                std::array::from_fn::<f64, 3, _>(|m| {
                    (torque_constants[m] * o.peak_motor_current_a[m] * 1000.0).round() / 1000.0
                })
            ));
            if excess > speed_limit_tolerance(divisor) {
                over.push(format!(
                    "{} Hz {}->{}: motor {a} peaked at {:.1} rad/s",
                    1000 / divisor,
                    case.0,
                    case.1,
                    o.peak_motor_speed_rad_s[a]
                ));
            }
        }
        // The torque check can fail, and the rows are what hold it: with the shift motor's
        // row at its stall torque (k_t V / R: never binding) the same 2->1 draws well over
        // the limit.
        let mut without_row = mpc.clone();
        without_row.limits.shift.motor_torque_n_m = 1.27;
        let o = shift_with(
            ControllerKind::Mpc,
            SHIFTS[1],
            (1000.0, 1),
            false,
            &without_row,
        );
        let unbounded_torque = torque_constants[2] * o.peak_motor_current_a[2];
        table.push_str(&format!(
            "  no torque row 2->1  peak shift torque {unbounded_torque:.3} N m\n"
        ));
        assert!(
            unbounded_torque > torque_limits[2] * TORQUE_TOLERANCE,
            "without its torque row the MPC was expected to pass the shift torque limit, \
             peaked {unbounded_torque:.3} N m"
        );
        // The check can fail: planned on the model alone (no current-lag compensation, no
        // disturbance observer), the normally-open clutch opens under its 4 kN spring well
        // past the limit (the normally-closed one's diaphragm pushes against the release,
        // which leaves its motor at 302 rad/s, inside the tolerance).
        let mut model_only = mpc.clone();
        model_only.model.clutch.concept = amt_core::ClutchConcept::NormallyOpen;
        model_only.mpc.current_lag_compensation = false;
        model_only.mpc.disturbance_observer = false;
        let o = shift_with(
            ControllerKind::Mpc,
            SHIFTS[0],
            (1000.0, 1),
            false,
            &model_only,
        );
        let (_, excess) = worst_speed_excess(&o, &limits);
        table.push_str(&format!(
            "  model only 1->2  peak {:?} rad/s, {:?} N m\n",
            o.peak_motor_speed_rad_s.map(|w| (w * 10.0).round() / 10.0),
            std::array::from_fn::<f64, 3, _>(|m| {
                (torque_constants[m] * o.peak_motor_current_a[m] * 1000.0).round() / 1000.0
            })
        ));
        assert!(
            excess > speed_limit_tolerance(1),
            "the model-only MPC was expected to pass its limit, peaked {:?}",
            o.peak_motor_speed_rad_s
        );
        assert!(
            over.is_empty(),
            "over the limit:\n{}\n{table}",
            over.join("\n")
        );
        table
    });
    eprintln!("MPC peak motor speeds on the plant (limits 300 rad/s):\n{table}");
}
