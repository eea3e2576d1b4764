//! The report's steady-state RMS error (README, `rms_error_mm`): the RMS of reference −
//! position over the rows where the actuator is holding: not the one the current phase
//! moves, its reference unchanged for `settle_s` (0.05 s), and within 0.2 mm of it at some
//! row since it changed. Checked on constructed rows whose windows and errors are known,
//! against the answer worked out by hand.

use amt_hil::{ReportBuilder, ReportSettings, RunSettings, Scenario};
use ctrl_rt::ControllerKind;
use hil_rt::TrajectoryRow;

/// Rows every 1/128 s: a power of two, so every time is exact and no row sits on the
/// 0.05 s settling boundary (rows 6 and 7 are at 0.0469 and 0.0547 s).
const DT_S: f64 = 1.0 / 128.0;
const ROWS: usize = 60;
const MM: f64 = 1e-3;

/// The rows, with the errors (reference − position, mm) each actuator has on each row:
///
/// - clutch, reference 10 mm throughout: 0.15 mm on rows 0–6 (within the band, so arrived,
///   but not settled yet), then +0.1 mm on even and −0.05 mm on odd rows; rows 20–29 are a
///   clutch phase (phase 1: the clutch is moving, not holding) with 0.18 mm;
/// - select, reference 5 mm, 8 mm from row 30 on: 0.02 mm up to row 29; on its way to the
///   new reference on rows 30–39 (3 mm: settled from row 37 on, but not arrived); −0.04 mm
///   from row 40;
/// - shift, reference 0: always 1 mm off, never within the band (never holding).
fn rows() -> Vec<TrajectoryRow> {
    (0..ROWS)
        .map(|k| {
            let clutch_error = match k {
                0..=6 => 0.15,
                20..=29 => 0.18,
                _ if k % 2 == 0 => 0.1,
                _ => -0.05,
            };
            let (select_ref, select_error) = match k {
                0..=29 => (5.0, 0.02),
                30..=39 => (8.0, 3.0),
                _ => (8.0, -0.04),
            };
            let reference = [10.0 * MM, select_ref * MM, 0.0];
            let error = [clutch_error * MM, select_error * MM, 1.0 * MM];
            TrajectoryRow {
                time_s: k as f64 * DT_S,
                reference_m: reference,
                position_m: std::array::from_fn(|a| reference[a] - error[a]),
                phase: if (20..=29).contains(&k) { 1 } else { 0 },
                engaged_gear: 1,
                ..TrajectoryRow::default()
            }
        })
        .collect()
}

#[test]
fn the_rms_error_counts_only_the_rows_where_an_actuator_holds() {
    let mut builder = ReportBuilder::new(ReportSettings::default());
    for row in rows() {
        builder.observe(&row);
    }
    let info = RunSettings::new(
        Scenario::shift_1_2().expect("built-in scenario"),
        ControllerKind::Pid,
    )
    .run_info("test");
    let report = builder.finish(info, String::new(), None);
    let rms = report.rms_error_mm;

    // Clutch: rows 7–19 and 30–59 (settled from row 7; rows 20–29 are its own phase):
    // 21 even rows at 0.1 mm and 22 odd rows at 0.05 mm.
    let clutch = ((21.0 * 0.1_f64.powi(2) + 22.0 * 0.05_f64.powi(2)) / 43.0).sqrt();
    // Select: rows 7–29 (23 at 0.02 mm) and 40–59 (20 at 0.04 mm); rows 30–39 travel to
    // the new reference (37–39 are settled but have not arrived).
    let select = ((23.0 * 0.02_f64.powi(2) + 20.0 * 0.04_f64.powi(2)) / 43.0).sqrt();
    // The worked numbers: 0.0785 and 0.0310 mm.
    assert!((clutch - 0.078_504).abs() < 1e-6 && (select - 0.030_954).abs() < 1e-6);
    assert!(
        (rms.clutch - clutch).abs() < 1e-9,
        "clutch {} mm, want {clutch}",
        rms.clutch
    );
    assert!(
        (rms.select - select).abs() < 1e-9,
        "select {} mm, want {select}",
        rms.select
    );
    // Never within 0.2 mm of its reference: never holding, and an empty window is 0.
    assert_eq!(rms.shift, 0.0);
    assert_eq!(report.trajectory_rows, ROWS as u64);
}

/// The settling time is the report's setting: with none, the clutch's first rows count
/// too (seven more at 0.15 mm), and the select rows right after its reference changed
/// still do not, until it has arrived.
#[test]
fn the_settling_time_is_the_reports_setting() {
    let settings = ReportSettings {
        settle_s: 0.0,
        ..ReportSettings::default()
    };
    let mut builder = ReportBuilder::new(settings);
    for row in rows() {
        builder.observe(&row);
    }
    let info = RunSettings::new(
        Scenario::shift_1_2().expect("built-in scenario"),
        ControllerKind::Pid,
    )
    .run_info("test");
    let rms = builder.finish(info, String::new(), None).rms_error_mm;
    // Rows 0–6: 0.15 mm; 7–19, 30–59: as above.
    let clutch =
        ((7.0 * 0.15_f64.powi(2) + 21.0 * 0.1_f64.powi(2) + 22.0 * 0.05_f64.powi(2)) / 50.0).sqrt();
    // Rows 0–29 (30 at 0.02 mm) and 40–59.
    let select = ((30.0 * 0.02_f64.powi(2) + 20.0 * 0.04_f64.powi(2)) / 50.0).sqrt();
    assert!(
        (rms.clutch - clutch).abs() < 1e-9,
        "clutch {} mm, want {clutch}",
        rms.clutch
    );
    assert!(
        (rms.select - select).abs() < 1e-9,
        "select {} mm, want {select}",
        rms.select
    );
}
