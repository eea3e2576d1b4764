//! Closed-loop behaviour of plant + TCU in one process: the 1→2 shift with PID (at 1 kHz and
//! lower controller rates) and MPC, determinism, and the FTP-75 drive cycle.

use std::time::Duration;

use amt_hil::{Report, RunSettings, Scenario, run_in_process};
use amt_mpc::MpcConfig;
use ctrl_rt::{ControllerKind, CtrlConfig};
use plant_rt::PlantParams;
use plant_rt::quality::{ShiftOutcome, ShiftQualityReport};
use tests::with_watchdog;

fn run(settings: RunSettings) -> Report {
    run_with(
        settings,
        CtrlConfig::default_embedded().expect("embedded controller config"),
    )
}

/// [`run`] with the TCU calibration `ctrl`.
fn run_with(settings: RunSettings, ctrl: CtrlConfig) -> Report {
    with_watchdog("closed loop", Duration::from_secs(900), move || {
        let plant = PlantParams::default_embedded();
        let mpc = MpcConfig::default_embedded().expect("embedded MPC config");
        run_in_process(&plant, &ctrl, &mpc, &settings, std::io::sink())
            .expect("run")
            .0
    })
}

/// The first shift's quality record.
fn first_quality(report: &Report) -> &plant_rt::quality::ShiftQuality {
    report
        .shift_quality
        .as_ref()
        .and_then(|q| q.shifts.first())
        .expect("the shift's quality record")
}

/// The steady-state RMS errors at 1 kHz, clutch / select / shift, mm, as docs/results.md
/// states them (its Table 4 analogue, printed to 3 decimals; regenerate both together).
const DOCUMENTED_RMS_PID_MM: [f64; 3] = [0.020, 0.010, 0.015];
const DOCUMENTED_RMS_MPC_MM: [f64; 3] = [0.004, 0.001, 0.001];

/// A deterministic run's RMS error against the documented figure: above zero (an actuator
/// that never holds, or a window that counts nothing, gives 0) and at most a quarter above
/// the figure plus its rounding (a regression of the tracking fails; the printed digits
/// pass).
fn assert_rms_as_documented(rms: &amt_hil::report::RmsErrorMm, documented: [f64; 3], who: &str) {
    for (name, got, want) in [
        ("clutch", rms.clutch, documented[0]),
        ("select", rms.select, documented[1]),
        ("shift", rms.shift, documented[2]),
    ] {
        assert!(
            got > 0.0 && got <= 1.25 * want + 0.0005,
            "{who} {name}: RMS {got:.4} mm, docs/results.md says {want:.3} mm"
        );
    }
}

/// The TCU's synchronizing force (`sequencer.approach.sync_force_n`, 0.9 kN) and ring
/// contact speed (`sequencer.approach.speed_m_per_s`, 40 mm/s).
fn approach_limits() -> (f64, f64) {
    let approach = CtrlConfig::default_embedded()
        .expect("ctrl config")
        .sequencer
        .approach;
    (approach.sync_force_n, approach.speed_m_per_s)
}

/// How far above the TCU's pressing force the linkage may carry: the force reference
/// ends at the limit and the actuator tracks it through the 1 kN/mm linkage, so a
/// tracking error of tens of um is tens of N (measured on the FTP-75's 126 shifts: the
/// MPC's up to 927 N with the motors' torque constant fixed; with it following the
/// winding's temperature one 2→1 at 952 N, the rest below 927 N); 8 % = 72 N. Pressing
/// with the supply's full ~4 kN, or a force limit that is not applied, fails.
const FORCE_TOLERANCE: f64 = 1.08;
/// How far above the approach speed the sleeve may meet the ring: where the contact falls
/// between two plant ticks (as in the MPC's check below).
const CONTACT_TOLERANCE: f64 = 1.05;

/// The TCU's comfort target for the clutch engagement (docs/controller.md, shift quality).
const ENGAGE_JERK_TARGET: f64 = amt_hil::report::CLUTCH_ENGAGE_JERK_TARGET_MPS3;

/// Checks one shift's synchronizer and engagement against the TCU's limits and target.
fn assert_within_the_tcus_limits(q: &plant_rt::quality::ShiftQuality, who: &str) {
    let (force, speed) = approach_limits();
    assert!(
        q.peak_sync_axial_force_n > 0.0 && q.peak_sync_axial_force_n <= FORCE_TOLERANCE * force,
        "{who}: pressed with {:.1} N, the TCU's limit is {force} N",
        q.peak_sync_axial_force_n
    );
    assert!(
        q.ring_contact_speed_m_s > 0.0 && q.ring_contact_speed_m_s <= CONTACT_TOLERANCE * speed,
        "{who}: met the ring at {:.4} m/s, the approach is {speed} m/s",
        q.ring_contact_speed_m_s
    );
    assert!(
        q.clutch_engage_peak_jerk_mps3 > 0.0
            && q.clutch_engage_peak_jerk_mps3 <= ENGAGE_JERK_TARGET,
        "{who}: clutch-engage jerk {:.2} m/s^3, the target is {ENGAGE_JERK_TARGET}",
        q.clutch_engage_peak_jerk_mps3
    );
}

const PHASES: [&str; 5] = [
    "clutch_disengage",
    "shift_out",
    "select",
    "shift_in",
    "clutch_engage",
];

#[test]
fn shift_1_2_with_pid_completes_every_phase() {
    let report = run(RunSettings::new(
        Scenario::shift_1_2().expect("built-in scenario"),
        ControllerKind::Pid,
    ));
    println!("{}", report.summary_table());
    let shift = report.shift.as_ref().expect("a shift started");
    assert_eq!((shift.from_gear, shift.to_gear), (1, 2));
    assert!(shift.completed, "shift not completed: {shift:?}");
    assert!(!shift.aborted);
    let names: Vec<&str> = shift.phases.iter().map(|p| p.phase.name()).collect();
    assert_eq!(names, PHASES, "phases out of order or missing");
    // Each phase moves its actuator by the distance the geometry asks for (the paper's
    // Table 3: about 10, 9.8, 9, 9.8 mm), within the sequencer's tolerances. The clutch
    // engagement ends when the clutch is locked, past the 4 mm kiss point and short of the
    // 10 mm full clamp (which it reaches afterwards).
    let expected_mm = [10.0, 9.8, 9.0, 9.8];
    for (phase, want) in shift.phases.iter().zip(expected_mm) {
        assert!(phase.duration_s > 0.0, "{phase:?}");
        assert!(
            (phase.distance_mm - want).abs() < 1.5,
            "{}: travelled {:.2} mm, expected about {want} mm",
            phase.phase,
            phase.distance_mm
        );
    }
    let engage = &shift.phases[4];
    assert!(
        (4.0..10.0).contains(&engage.distance_mm),
        "clutch_engage ends locked between kiss point and full clamp: {engage:?}"
    );
    let sum: f64 = shift.phases.iter().map(|p| p.duration_s).sum();
    assert!((sum - shift.total_s).abs() < 1e-9);
    // After the shift the new gear is held and tracking is as tight as documented.
    assert_eq!(report.shifts.completed, 1);
    assert_rms_as_documented(&report.rms_error_mm, DOCUMENTED_RMS_PID_MM, "PID");
    assert!(report.vehicle.gears_used.contains(&2));

    // Shift quality, measured by the plant on its own state.
    let quality = report.shift_quality.as_ref().expect("shift quality");
    assert_eq!((quality.summary.shifts, quality.summary.completed), (1, 1));
    let q = quality.shifts.first().expect("the shift measured");
    assert_eq!(q.outcome, ShiftOutcome::Completed);
    assert_eq!((q.from_gear, q.to_gear, q.end_gear), (1, 2, 2));
    // The plant's phase times are the TCU's (the controller runs at the plant rate).
    for ((name, plant_s), tcu) in q.phase_durations_s.named().into_iter().zip(&shift.phases) {
        assert_eq!(name, tcu.phase);
        assert!(
            (plant_s - tcu.duration_s).abs() < 1e-9,
            "{name}: {plant_s} vs {tcu:?}"
        );
    }
    assert!((q.start_s - shift.start_s).abs() < 1e-12);
    assert!((q.duration_s - shift.total_s).abs() < 1e-9);
    // The clutch opens for most of the shift, slips while it closes, and the synchronizer
    // works during shift-in.
    assert!(
        q.torque_interruption_s > 0.5 * q.duration_s && q.torque_interruption_s < q.duration_s,
        "{q:?}"
    );
    // With engine speed matching the clutch locks on a matched engine: next to no heat
    // (under 1 J, docs/controller.md) and a comfortable engagement (the 10 m/s^3 target).
    assert!(
        q.clutch_friction_energy_j > 0.0 && q.clutch_friction_energy_j < 1.0,
        "{q:?}"
    );
    assert!(q.sync_time_s > 0.0 && q.sync_time_s <= q.phase_durations_s.shift_in);
    assert_within_the_tcus_limits(q, "PID 1->2");
    assert!(q.peak_jerk_mps3 >= q.clutch_engage_peak_jerk_mps3);
    assert!((q.settling_tail_s - quality.settings.settling_tail_s).abs() < 1e-9);
    assert_eq!(q.dog_clashes, 0);
    // What the launcher reads back from plant-report.json is bit for bit what was written.
    let json = serde_json::to_string(quality).expect("serialize");
    let back: ShiftQualityReport = serde_json::from_str(&json).expect("deserialize");
    assert_eq!(&back, quality);
    let value: serde_json::Value = serde_json::from_str(&json).expect("json");
    assert_eq!(value["shifts"][0]["outcome"], "completed");
}

#[test]
fn shift_1_2_is_bit_reproducible() {
    let a = run(RunSettings::new(
        Scenario::shift_1_2().expect("built-in scenario"),
        ControllerKind::Pid,
    ));
    let b = run(RunSettings::new(
        Scenario::shift_1_2().expect("built-in scenario"),
        ControllerKind::Pid,
    ));
    assert_eq!(a.trajectory_rows, b.trajectory_rows);
    assert_eq!(a.trajectory_sha256.len(), 64);
    assert_eq!(a.trajectory_sha256, b.trajectory_sha256);
    // A different run gives a different hash (the hash does see the trajectory).
    let mut other = RunSettings::new(
        Scenario::shift_1_2().expect("built-in scenario"),
        ControllerKind::Pid,
    );
    other.controller_divisor = 2;
    let c = run(other);
    assert_ne!(a.trajectory_sha256, c.trajectory_sha256);
}

#[test]
fn ftp75_with_pid_tracks_the_trace_and_uses_all_gears() {
    let report = run(RunSettings::new(
        Scenario::ftp75().expect("built-in scenario"),
        ControllerKind::Pid,
    ));
    println!("{}", report.summary_table());
    println!(
        "FTP-75 with PID: speed RMS error {:.3} m/s, max {:.3} m/s, {:.2} km, shifts {:?}",
        report.vehicle.speed_rms_error_mps,
        report.vehicle.speed_max_error_mps,
        report.vehicle.distance_km,
        report.shifts
    );
    assert!(report.duration_s > 1870.0);
    assert_eq!(report.vehicle.gears_used, vec![1, 2, 3, 4, 5]);
    // The cycle is 17.77 km; the driver follows it closely.
    assert!(
        (report.vehicle.distance_km - 17.77).abs() < 0.3,
        "{:?}",
        report.vehicle
    );
    assert!(
        report.vehicle.speed_rms_error_mps < 0.5,
        "speed RMS error {:.3} m/s",
        report.vehicle.speed_rms_error_mps
    );
    assert_ftp75_as_documented(&report, 130, 0.31);
}

/// The FTP-75 figures of docs/results.md for one controller: every shift of the schedule
/// completes (`shifts` of them: the run is deterministic, so the count is exact), none
/// aborted, the speed RMS error at most a tenth above the documented `speed_rms_mps`, and
/// every shift within the TCU's limits: the ring met at the approach speed, pressed with
/// at most the synchronizing force, the clutch engaged within the jerk target.
fn assert_ftp75_as_documented(report: &Report, shifts: u64, speed_rms_mps: f64) {
    let who = &report.controller;
    assert_eq!(report.shifts.aborted, 0, "{who}: {:?}", report.shifts);
    assert_eq!(
        report.shifts.completed as u64, shifts,
        "{who}: {:?}",
        report.shifts
    );
    assert_eq!(report.shifts.completed, report.shifts.started);
    assert!(
        report.vehicle.speed_rms_error_mps <= 1.1 * speed_rms_mps,
        "{who}: speed RMS error {:.3} m/s, docs/results.md says {speed_rms_mps}",
        report.vehicle.speed_rms_error_mps
    );
    let quality = report.shift_quality.as_ref().expect("shift quality");
    assert_eq!(quality.summary.completed, shifts, "{who}");
    assert_eq!(quality.summary.aborted, 0, "{who}");
    for q in &quality.shifts {
        assert_eq!(q.outcome, ShiftOutcome::Completed, "{who}: {q:?}");
        let label = format!("{who} {}->{} at {:.1} s", q.from_gear, q.to_gear, q.start_s);
        assert_within_the_tcus_limits(q, &label);
    }
    let jerk = quality
        .summary
        .clutch_engage_peak_jerk_mps3
        .as_ref()
        .expect("engage jerk statistics");
    assert!(jerk.max <= ENGAGE_JERK_TARGET, "{who}: {jerk:?}");
    // The TCU's diagnosis, on a healthy cycle with sensor noise: not one DTC, and no
    // monitor's condition held for more than 3/4 of its debounce.
    let diagnosis = report.diagnosis.as_ref().expect("the diagnosis section");
    assert!(diagnosis.enabled);
    assert_eq!(
        diagnosis.confirmed, 0,
        "{who}: false DTCs {:?}",
        diagnosis.dtcs
    );
    assert_eq!(
        diagnosis.reaction,
        ctrl_rt::diagnosis::Reaction::Record,
        "{who}"
    );
    for m in &diagnosis.margins {
        assert!(
            m.longest_condition_s <= 0.75 * m.debounce_s,
            "{who}: {} held {:.3} s of its {:.3} s debounce",
            m.name,
            m.longest_condition_s,
            m.debounce_s
        );
    }
}

/// The whole FTP-75 cycle with the MPC, in-process (the same loop as lock-step): the
/// 126 shifts of docs/results.md, none aborted, all gears, each within the TCU's limits and the
/// engagement within its jerk target; the QP solved at every step.
#[test]
fn ftp75_with_mpc_completes_every_shift_within_the_tcus_limits() {
    let report = run(RunSettings::new(
        Scenario::ftp75().expect("built-in scenario"),
        ControllerKind::Mpc,
    ));
    println!("{}", report.summary_table());
    assert!(report.duration_s > 1870.0);
    assert_eq!(report.vehicle.gears_used, vec![1, 2, 3, 4, 5]);
    assert_ftp75_as_documented(&report, 126, 0.28);
    let stats = report.controller_stats.expect("controller stats");
    assert_eq!(stats.fallbacks, 0, "{stats:?}");
    assert_eq!(stats.solves, stats.steps, "{stats:?}");
}

/// Engine speed matching, as docs/controller.md states it: without it the clutch closes on the
/// slip between the coasting engine and the new gear and heats and jerks (~600 J and
/// ~24 m/s^3 with the PID); with it the heat is under 1 J and the engagement within the
/// 10 m/s^3 target. The bounds are the design's, not the measured values: hundreds of J
/// (a switch that no longer switches the matching off gives next to 0 J and fails) and
/// over the target without it; under 1 J and within the target with it.
#[test]
fn engine_speed_matching_turns_hundreds_of_joules_into_less_than_one() {
    let mut unmatched = CtrlConfig::default_embedded().expect("ctrl config");
    unmatched.sequencer.engine_speed_matching = false;
    let off = run_with(
        RunSettings::new(
            Scenario::shift_1_2().expect("built-in scenario"),
            ControllerKind::Pid,
        ),
        unmatched,
    );
    let on = run(RunSettings::new(
        Scenario::shift_1_2().expect("built-in scenario"),
        ControllerKind::Pid,
    ));
    let (off_q, on_q) = (first_quality(&off), first_quality(&on));
    assert!(
        off.shift.as_ref().is_some_and(|s| s.completed),
        "{:?}",
        off.shift
    );
    assert!(
        off_q.clutch_friction_energy_j >= 300.0,
        "without matching: {:.1} J",
        off_q.clutch_friction_energy_j
    );
    assert!(
        off_q.clutch_engage_peak_jerk_mps3 > ENGAGE_JERK_TARGET,
        "without matching: {:.2} m/s^3",
        off_q.clutch_engage_peak_jerk_mps3
    );
    assert!(
        on_q.clutch_friction_energy_j < 1.0,
        "with matching: {:.3} J",
        on_q.clutch_friction_energy_j
    );
    assert!(
        on_q.clutch_engage_peak_jerk_mps3 <= ENGAGE_JERK_TARGET,
        "with matching: {:.2} m/s^3",
        on_q.clutch_engage_peak_jerk_mps3
    );
    // Matching shortens the engagement too (about 0.58 s without, 0.13 s with).
    assert!(on_q.phase_durations_s.clutch_engage < off_q.phase_durations_s.clutch_engage);
}

#[test]
fn shift_1_2_with_mpc_completes_every_phase_sooner_than_pid() {
    let pid = run(RunSettings::new(
        Scenario::shift_1_2().expect("built-in scenario"),
        ControllerKind::Pid,
    ));
    let mpc = run(RunSettings::new(
        Scenario::shift_1_2().expect("built-in scenario"),
        ControllerKind::Mpc,
    ));
    println!("PID:\n{}", pid.summary_table());
    println!("MPC:\n{}", mpc.summary_table());
    assert_eq!(mpc.controller, "mpc");
    assert_eq!(mpc.mpc.as_ref().expect("the mpc section").horizon, 20);
    let stats = mpc.controller_stats.expect("controller stats");
    assert_eq!(stats.solves, stats.steps, "one QP per control step");
    // In-process the budget clock is frozen: a fallback could only come from the solver.
    assert_eq!(stats.fallbacks_time_budget, 0);
    // The hybrid prediction sees the ring contact and the synchronization coming on some
    // steps of the shift (not on all: most of the time nothing switches within 20 ms).
    let switching = stats.switching_horizons;
    assert!(
        switching > 0 && switching * 4 < stats.steps,
        "{switching} switching horizons: {stats:?}"
    );
    let line = mpc.optimizer_line().expect("the MPC's summary line");
    assert!(line.contains("0 fallbacks"), "{line}");
    assert!(pid.optimizer_line().is_none(), "a PID solves nothing");
    let (p, m) = (
        pid.shift.as_ref().expect("PID shift"),
        mpc.shift.as_ref().expect("MPC shift"),
    );
    assert!(m.completed, "MPC shift not completed: {m:?}");
    let names: Vec<&str> = m.phases.iter().map(|ph| ph.phase.name()).collect();
    assert_eq!(names, PHASES);
    for phase in &m.phases {
        // Clutch engagement ends locked, past the 4 mm kiss point.
        let least = if phase.phase.name() == "clutch_engage" {
            4.0
        } else {
            8.0
        };
        assert!(phase.distance_mm > least, "{phase:?}");
    }
    assert!(
        m.total_s < p.total_s,
        "MPC {:.3} s is not sooner than PID {:.3} s",
        m.total_s,
        p.total_s
    );
    assert_rms_as_documented(&mpc.rms_error_mm, DOCUMENTED_RMS_MPC_MM, "MPC");
    let q = first_quality(&mpc);
    assert!(q.clutch_friction_energy_j < 1.0, "{q:?}");
    assert_within_the_tcus_limits(q, "MPC 1->2");

    // No phase beats the time-optimal stroke under the MPC's own speed limits, which is
    // longer than the voltage-only one (a phase may end up to a tolerance band, 0.2-0.3 mm
    // = 2-3 ms at the limit speed, short of the bound's target: 3 % slack).
    let mpc_config = MpcConfig::default_embedded().expect("mpc config");
    let limits = mpc_config.limits.motors().map(|l| l.motor_speed_rad_s);
    let bounds = amt_hil::bounds::time_optimal_report(
        &PlantParams::default_embedded(),
        &CtrlConfig::default_embedded().expect("ctrl config"),
        &Scenario::shift_1_2().expect("built-in scenario").initial,
        2,
        Some(m),
        1e-3,
        Some(limits),
    )
    .expect("bounds");
    print!("{}", amt_hil::bounds::time_optimal_table(&bounds));
    for phase in &bounds.phases {
        let limited = phase.speed_limited_bound_s.expect("speed-limited bound");
        assert!(limited >= phase.bound_s, "{phase:?}");
        let ratio = phase.speed_limited_ratio.expect("MPC time");
        assert!(ratio > 0.97, "{phase:?}");
        // The TCU's limits (ring contact speed and pressing force, the engage dwell) only
        // add to it, and the MPC, which keeps them, does not beat that bound either.
        let tcu = phase.tcu_limited_bound_s.expect("TCU-limited bound");
        assert!(tcu >= limited - 1e-12, "{phase:?}");
        assert!(
            phase.tcu_limited_ratio.expect("MPC time") > 0.97,
            "{phase:?}"
        );
    }
    let shift_in = bounds.phases.iter().find(|p| p.phase.name() == "shift_in");
    assert!(
        shift_in.is_some_and(|p| p.tcu_limited_bound_s > p.speed_limited_bound_s),
        "the synchronizer limits cost time in shift_in"
    );
    // The MPC kept the contact-speed limit the TCU-limited bound assumes (5 % for where the
    // contact falls between two plant ticks).
    let quality = mpc
        .shift_quality
        .as_ref()
        .and_then(|q| q.shifts.first())
        .expect("the MPC shift's quality record");
    let limit = CtrlConfig::default_embedded()
        .expect("ctrl config")
        .sequencer
        .approach
        .speed_m_per_s;
    assert!(
        quality.ring_contact_speed_m_s > 0.5 * limit
            && quality.ring_contact_speed_m_s <= 1.05 * limit,
        "ring contact at {} m/s, limit {limit}",
        quality.ring_contact_speed_m_s
    );
    let sum: f64 = bounds
        .phases
        .iter()
        .filter_map(|p| p.speed_limited_bound_s)
        .sum();
    assert!((bounds.speed_limited_total_s.expect("total") - sum).abs() < 1e-12);
}

/// The paper's Table 4 varies the MPC's rate: at 500, 200 and 100 Hz (the model discretized
/// with the longer period) the 1 -> 2 shift still completes every phase with the full
/// travel, holds the actuators within a tenth of a millimetre afterwards, and answers every
/// control step with a solved QP.
#[test]
fn shift_1_2_with_mpc_completes_at_lower_controller_rates() {
    for divisor in [2, 5, 10] {
        let mut settings = RunSettings::new(
            Scenario::shift_1_2().expect("built-in scenario"),
            ControllerKind::Mpc,
        );
        settings.controller_divisor = divisor;
        let report = run(settings);
        let shift = report.shift.as_ref().expect("MPC shift");
        assert!(shift.completed, "divisor {divisor}: {shift:?}");
        let names: Vec<&str> = shift.phases.iter().map(|ph| ph.phase.name()).collect();
        assert_eq!(names, PHASES, "divisor {divisor}");
        for phase in &shift.phases {
            let least = if phase.phase.name() == "clutch_engage" {
                4.0
            } else {
                8.0
            };
            assert!(phase.distance_mm > least, "divisor {divisor}: {phase:?}");
        }
        let rms = &report.rms_error_mm;
        assert!(
            rms.clutch < 0.1 && rms.select < 0.1 && rms.shift < 0.1,
            "divisor {divisor}: {rms:?}"
        );
        let stats = report.controller_stats.expect("controller stats");
        assert_eq!(stats.fallbacks, 0, "divisor {divisor}: {stats:?}");
        assert_eq!(stats.solves, stats.steps, "divisor {divisor}");
    }
}

/// The PID's gains are designed for the controller's rate (`ctrl_rt::pid::tuning`): at
/// 500, 100 and 80 Hz (behind a voltage feed-forward instead of the 1 kHz current loop) the
/// 1 -> 2 shift completes every phase with the full travel (the clutch engagement until
/// the clutch locks), and the actuators are held
/// within the sequencer's 0.2 mm afterwards. 80 Hz runs the plant at 2 kHz (divisor 25).
/// The phase times are printed (`--nocapture`), not asserted: the sequencer's timeouts
/// are the only time limits.
#[test]
fn shift_1_2_with_pid_completes_at_lower_controller_rates() {
    let mut table = String::from("rate     ");
    for name in PHASES {
        table.push_str(&format!("{name:>17}"));
    }
    table.push_str("     total\n");
    for (plant_rate_hz, divisor) in [(1000.0, 1), (1000.0, 2), (1000.0, 10), (2000.0, 25)] {
        let rate = plant_rate_hz / f64::from(divisor);
        let mut settings = RunSettings::new(
            Scenario::shift_1_2().expect("built-in scenario"),
            ControllerKind::Pid,
        );
        settings.plant_rate_hz = plant_rate_hz;
        settings.controller_divisor = divisor;
        let report = run(settings);
        let shift = report.shift.as_ref().expect("PID shift");
        assert!(shift.completed && !shift.aborted, "{rate} Hz: {shift:?}");
        let names: Vec<&str> = shift.phases.iter().map(|ph| ph.phase.name()).collect();
        assert_eq!(names, PHASES, "{rate} Hz");
        for phase in &shift.phases {
            // Clutch engagement ends locked, past the 4 mm kiss point.
            let least = if phase.phase.name() == "clutch_engage" {
                4.0
            } else {
                8.0
            };
            assert!(phase.distance_mm > least, "{rate} Hz: {phase:?}");
        }
        let rms = &report.rms_error_mm;
        assert!(
            rms.clutch < 0.2 && rms.select < 0.2 && rms.shift < 0.2,
            "{rate} Hz: {rms:?}"
        );
        assert!(report.vehicle.gears_used.contains(&2), "{rate} Hz");
        table.push_str(&format!("{rate:>4} Hz  "));
        for phase in &shift.phases {
            table.push_str(&format!("{:>15.3} s", phase.duration_s));
        }
        table.push_str(&format!(
            "{:>8.3} s   (RMS after: {:.3} / {:.3} / {:.3} mm)\n",
            shift.total_s, rms.clutch, rms.select, rms.shift
        ));
    }
    eprintln!("PID 1 -> 2 shift by controller rate:\n{table}");
}

/// The report's two sources of shifts agree: the TCU's shift log (what reports use) and
/// the reconstruction from the trajectory's phase column (what they fall back on without a
/// controller log) give the same phases, times and distances on a run logged every tick,
/// and the report says which source it used.
#[test]
fn the_tcu_shift_log_and_the_trajectory_reconstruction_agree() {
    use amt_hil::report::{ReportBuilder, ShiftSource};
    use hil_rt::TrajectoryRow;

    let settings = RunSettings::new(
        Scenario::shift_1_2().expect("built-in scenario"),
        ControllerKind::Pid,
    );
    let (report, csv) = with_watchdog("closed loop", Duration::from_secs(300), {
        let settings = settings.clone();
        move || {
            let plant = PlantParams::default_embedded();
            let ctrl = CtrlConfig::default_embedded().expect("embedded controller config");
            let mpc = MpcConfig::default_embedded().expect("embedded MPC config");
            run_in_process(&plant, &ctrl, &mpc, &settings, Vec::new()).expect("run")
        }
    });
    assert_eq!(report.shifts_source, ShiftSource::Controller);
    let text = String::from_utf8(csv).expect("utf-8");
    let mut builder = ReportBuilder::new(settings.report);
    for line in text.lines().skip(1) {
        builder.observe(&TrajectoryRow::parse_csv_line(line).expect("row"));
    }
    let rebuilt = builder.finish(settings.run_info("in-process"), String::new(), None);
    assert_eq!(rebuilt.shifts_source, ShiftSource::Trajectory);
    let (tcu, rows) = (
        report.shift.as_ref().expect("TCU shift"),
        rebuilt.shift.as_ref().expect("reconstructed shift"),
    );
    assert_eq!((tcu.completed, rows.completed), (true, true));
    assert_eq!(tcu.phases.len(), rows.phases.len());
    for (a, b) in tcu.phases.iter().zip(&rows.phases) {
        assert_eq!((&a.phase, &a.actuator), (&b.phase, &b.actuator));
        // TCU time is a sum of control periods, row time the plant's: equal to rounding.
        assert!((a.duration_s - b.duration_s).abs() < 1e-9, "{a:?} vs {b:?}");
        // The TCU measures through its encoders (1 um counts), the rows are the truth.
        assert!(
            (a.distance_mm - b.distance_mm).abs() < 2.1e-3,
            "{a:?} vs {b:?}"
        );
    }
    assert!((tcu.total_s - rows.total_s).abs() < 1e-9);
    assert_eq!(report.rms_error_mm, rebuilt.rms_error_mm);
}
