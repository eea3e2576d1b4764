//! `## FTP-75 drive cycle`: the whole cycle in process with the shift schedule, PID and
//! MPC: the shifts, the gears, the speed tracking, and the shift quality over every shift.

use amt_hil::{Execution, Report};
use ctrl_rt::ControllerKind;
use plant_rt::quality::{MetricStats, ShiftOutcome};

use super::markdown::{Table, fixed, reproduce};
use super::runs::{AmtHilRun, Measured, Runner};
use super::{HEADINGS, ResultsError};

/// The section's runs.
pub fn runs() -> [AmtHilRun; 2] {
    [ControllerKind::Pid, ControllerKind::Mpc]
        .map(|c| AmtHilRun::new("ftp75", c, Execution::InProcess))
}

/// Runs the section's runs (none with `quick`) and renders it.
pub fn section(runner: &mut Runner, quick: bool) -> Result<String, ResultsError> {
    let runs = runs();
    let mut md = format!("{}\n\n", HEADINGS[5]);
    if quick {
        md.push_str("skipped (--quick)\n\n");
    } else {
        let pid = runner.in_process(&runs[0])?;
        let mpc = runner.in_process(&runs[1])?;
        md.push_str(
            "The whole FTP-75 cycle in process at 1 kHz with the shift schedule. Shift \
             quality statistics over the completed shifts (the plant's own state, every \
             tick); the ring contact speed over those that met the blocker ring.\n\n",
        );
        md.push_str(&table(&pid, &mpc));
        md.push('\n');
    }
    md.push_str(&reproduce(&runs.map(|r| r.command_line())));
    Ok(md)
}

/// `median / p95 / max` of a statistic.
fn stats3(s: Option<MetricStats>, scale: f64, digits: usize) -> String {
    s.map_or_else(
        || "–".to_owned(),
        |s| {
            [s.median, s.p95, s.max]
                .map(|v| fixed(v * scale, digits))
                .join(" / ")
        },
    )
}

/// `median / max` of a statistic.
fn stats2(s: Option<MetricStats>, digits: usize) -> String {
    s.map_or_else(
        || "–".to_owned(),
        |s| format!("{} / {}", fixed(s.median, digits), fixed(s.max, digits)),
    )
}

/// `min / max` ring contact speed over the completed shifts that met the ring, mm/s, and
/// how many did.
fn ring_contact(report: &Report) -> String {
    let Some(q) = &report.shift_quality else {
        return "–".to_owned();
    };
    let speeds: Vec<f64> = q
        .shifts
        .iter()
        .filter(|s| s.outcome == ShiftOutcome::Completed && s.ring_contact_speed_m_s > 0.0)
        .map(|s| s.ring_contact_speed_m_s * 1e3)
        .collect();
    let min = speeds.iter().copied().reduce(f64::min);
    let max = speeds.iter().copied().reduce(f64::max);
    match min.zip(max) {
        Some((min, max)) => format!(
            "{} / {} ({} shifts)",
            fixed(min, 1),
            fixed(max, 1),
            speeds.len()
        ),
        None => "no shift met the ring".to_owned(),
    }
}

/// One column of figures per run, in the table's row order.
fn column(m: &Measured) -> Vec<String> {
    let r = &m.report;
    let summary = r.shift_quality.as_ref().map(|q| &q.summary);
    let gears: Vec<String> = r.vehicle.gears_used.iter().map(i32::to_string).collect();
    vec![
        format!(
            "{} / {} / {}",
            r.shifts.started, r.shifts.completed, r.shifts.aborted
        ),
        gears.join(", "),
        fixed(r.vehicle.speed_rms_error_mps, 2),
        fixed(r.vehicle.distance_km, 2),
        stats3(summary.and_then(|s| s.clutch_engage_peak_jerk_mps3), 1.0, 2),
        ring_contact(r),
        stats2(summary.and_then(|s| s.sync_time_s), 3),
        fixed(m.wall_s, 1),
    ]
}

/// Metric rows, PID beside MPC.
fn table(pid: &Measured, mpc: &Measured) -> String {
    const ROWS: [&str; 8] = [
        "shifts started / completed / aborted",
        "gears used",
        "speed RMS error (m/s)",
        "distance (km)",
        "peak clutch-engage jerk median / p95 / max (m/s³)",
        "ring contact speed min / max (mm/s)",
        "synchronizing time median / max (s)",
        "wall time of the run (s)",
    ];
    let (p, m) = (column(pid), column(mpc));
    let mut t = Table::new(&["", "PID", "MPC"]);
    for (i, name) in ROWS.iter().enumerate() {
        let cell = |c: &[String]| c.get(i).cloned().unwrap_or_default();
        t.row(vec![(*name).to_owned(), cell(&p), cell(&m)]);
    }
    t.render()
}
