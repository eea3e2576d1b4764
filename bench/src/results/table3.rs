//! `## Shift 1→2: phases and time-optimal bounds`: the paper's Table 3 analogue. `shift-1-2`
//! at 1 kHz in process, PID and MPC: per phase the time and distance of each, the three
//! time-optimal bounds (voltage-only; speed-limited at the controller's own motor speed
//! limits; TCU-limited) with each controller's ratio to them, and the shift quality of the
//! two runs.

use std::fmt::Write as _;

use amt_hil::Report;
use amt_hil::bounds::{PhaseBoundReport, TimeOptimalReport};
use ctrl_rt::{ControllerKind, PhaseReport};
use ipc_types::{SHIFT_SEQUENCE, ShiftPhase};
use plant_rt::quality::ShiftQuality;

use super::markdown::{Table, completed_shift_s, fixed, limits, opt, reproduce, triple};
use super::runs::{AmtHilRun, Measured, Runner};
use super::{HEADINGS, ResultsError};

/// The two runs of the section.
pub fn runs() -> [AmtHilRun; 2] {
    [
        AmtHilRun::shift(ControllerKind::Pid),
        AmtHilRun::shift(ControllerKind::Mpc),
    ]
}

/// Runs the section's runs and renders it.
pub fn section(runner: &mut Runner) -> Result<String, ResultsError> {
    let [pid, mpc] = runs();
    let pid = runner.in_process(&pid)?;
    let mpc = runner.in_process(&mpc)?;
    let bounds = |m: &Measured| {
        m.report
            .time_optimal
            .clone()
            .ok_or_else(|| ResultsError::Incomplete {
                run: m.run.name(),
                problem: "no time-optimal bounds".to_owned(),
            })
    };
    let (pid_bounds, mpc_bounds) = (bounds(&pid)?, bounds(&mpc)?);
    let mut md = format!("{}\n\n", HEADINGS[1]);
    md.push_str(&intro(&mpc));
    md.push_str(&phase_table(
        [&pid.report, &mpc.report],
        [&pid_bounds, &mpc_bounds],
    ));
    md.push('\n');
    md.push_str(&bounds_notes(&pid_bounds, &mpc_bounds));
    md.push_str(&quality_table(&pid.report, &mpc.report));
    md.push('\n');
    md.push_str(&reproduce(&[
        pid.run.command_line(),
        mpc.run.command_line(),
    ]));
    Ok(md)
}

/// What ran.
fn intro(mpc: &Measured) -> String {
    format!(
        "`shift-1-2` (the 1→2 upshift at t = 0, cruising at {} m/s in 1st), plant and \
         controller at 1 kHz, in process, the embedded default configuration; the MPC with \
         N = {}. Times in s, distances (the phase's actuator) in mm; a ratio is the \
         controller's time over the bound.\n\n",
        amt_hil::Scenario::shift_1_2().map_or(f64::NAN, |s| s.initial.vehicle_speed_mps),
        horizon(&mpc.report)
    )
}

/// The MPC's horizon as its report gives it.
pub fn horizon(report: &Report) -> String {
    report
        .mpc
        .as_ref()
        .map_or_else(|| "?".to_owned(), |m| m.horizon.to_string())
}

fn phase_of(report: &Report, phase: ShiftPhase) -> Option<&PhaseReport> {
    report
        .shift
        .as_ref()
        .and_then(|s| s.phases.iter().find(|p| p.phase == phase))
}

fn bound_of(bounds: &TimeOptimalReport, phase: ShiftPhase) -> Option<&PhaseBoundReport> {
    bounds.phases.iter().find(|p| p.phase == phase)
}

/// The table's headings, with each controller's speed limits.
fn phase_header(b: [&TimeOptimalReport; 2]) -> Vec<String> {
    let lim = |t: &TimeOptimalReport| t.motor_speed_limit_rad_s.map_or("?".to_owned(), limits);
    let (p, m) = (lim(b[0]), lim(b[1]));
    vec![
        "phase".to_owned(),
        "PID (s)".to_owned(),
        "PID (mm)".to_owned(),
        "MPC (s)".to_owned(),
        "MPC (mm)".to_owned(),
        "voltage-only bound (s)".to_owned(),
        "PID / it".to_owned(),
        "MPC / it".to_owned(),
        format!("speed-limited at the PID's {p} rad/s (s)"),
        "PID / it".to_owned(),
        format!("speed-limited at the MPC's {m} rad/s (s)"),
        "MPC / it".to_owned(),
        "TCU-limited, PID's speeds (s)".to_owned(),
        "PID / it".to_owned(),
        "TCU-limited, MPC's speeds (s)".to_owned(),
        "MPC / it".to_owned(),
    ]
}

/// One phase's row.
fn phase_row(phase: ShiftPhase, r: [&Report; 2], b: [&TimeOptimalReport; 2]) -> Vec<String> {
    let (p, m) = (phase_of(r[0], phase), phase_of(r[1], phase));
    let (pb, mb) = (bound_of(b[0], phase), bound_of(b[1], phase));
    vec![
        phase.name().to_owned(),
        opt(p.map(|x| x.duration_s), 3),
        opt(p.map(|x| x.distance_mm), 2),
        opt(m.map(|x| x.duration_s), 3),
        opt(m.map(|x| x.distance_mm), 2),
        opt(pb.map(|x| x.bound_s), 3),
        opt(pb.and_then(|x| x.ratio), 2),
        opt(mb.and_then(|x| x.ratio), 2),
        opt(pb.and_then(|x| x.speed_limited_bound_s), 3),
        opt(pb.and_then(|x| x.speed_limited_ratio), 2),
        opt(mb.and_then(|x| x.speed_limited_bound_s), 3),
        opt(mb.and_then(|x| x.speed_limited_ratio), 2),
        opt(pb.and_then(|x| x.tcu_limited_bound_s), 3),
        opt(pb.and_then(|x| x.tcu_limited_ratio), 2),
        opt(mb.and_then(|x| x.tcu_limited_bound_s), 3),
        opt(mb.and_then(|x| x.tcu_limited_ratio), 2),
    ]
}

/// The totals: each controller's shift time against the sums of the phase bounds.
fn total_row(r: [&Report; 2], b: [&TimeOptimalReport; 2]) -> Vec<String> {
    let (p, m) = (completed_shift_s(r[0]), completed_shift_s(r[1]));
    let ratio = |t: Option<f64>, bound: Option<f64>| t.zip(bound).map(|(t, b)| t / b);
    vec![
        "total".to_owned(),
        opt(p, 3),
        "–".to_owned(),
        opt(m, 3),
        "–".to_owned(),
        fixed(b[0].total_bound_s, 3),
        opt(ratio(p, Some(b[0].total_bound_s)), 2),
        opt(ratio(m, Some(b[1].total_bound_s)), 2),
        opt(b[0].speed_limited_total_s, 3),
        opt(ratio(p, b[0].speed_limited_total_s), 2),
        opt(b[1].speed_limited_total_s, 3),
        opt(ratio(m, b[1].speed_limited_total_s), 2),
        opt(b[0].tcu_limited_total_s, 3),
        opt(ratio(p, b[0].tcu_limited_total_s), 2),
        opt(b[1].tcu_limited_total_s, 3),
        opt(ratio(m, b[1].tcu_limited_total_s), 2),
    ]
}

/// Per phase and the totals.
fn phase_table(r: [&Report; 2], b: [&TimeOptimalReport; 2]) -> String {
    let mut t = Table::with_header(phase_header(b));
    for phase in SHIFT_SEQUENCE {
        t.row(phase_row(phase, r, b));
    }
    t.row(total_row(r, b));
    t.render()
}

/// What the bounds are, with the limits they keep, from the bounds' own report.
fn bounds_notes(pid: &TimeOptimalReport, mpc: &TimeOptimalReport) -> String {
    let mut md = String::from(
        "The voltage-only bound is the voltage-limited bang-bang stroke of each phase's \
         actuator on the same plant, chained from the shift's start (`plant_rt::time_optimal`, \
         `amt_hil::bounds`), or the speed-limited stroke where that is shorter (an admissible \
         input too: in shift_in the sleeve meets the ring through a compliant linkage on a \
         sagging supply, where full voltage need not be quickest); the speed-limited bound also holds each motor at the \
         controller's own speed limit once it reaches it (bang, hold, bang: the PID's \
         `ctrl.pid.<actuator>.max_speed_rad_s`, the MPC's `mpc.limits`); the TCU-limited \
         bound also keeps the TCU's limits",
    );
    if let Some(s) = &mpc.synchronizer_limit {
        let _ = write!(
            md,
            ": shift_in meets the blocker ring at no more than {:.0} mm/s and presses it \
             with no more than {:.0} N",
            s.limit.contact_speed_m_s * 1e3,
            s.limit.axial_force_n
        );
    }
    if let Some(dwell) = mpc.engage_dwell_s {
        let _ = write!(
            md,
            ", and clutch_engage adds the sequencer's shortest slip time and lock \
             confirmation ({dwell:.3} s) to the stroke to the kiss point"
        );
    }
    md.push_str(". clutch_engage's other bounds are the stroke to the kiss point only.");
    if pid.total_bound_s != mpc.total_bound_s {
        md.push_str(" (The voltage-only column is the PID run's; the MPC's ratios use its own.)");
    }
    md.push_str("\n\n");
    md
}

/// A shift-quality metric of the first shift: its name and its value as text.
type QualityMetric = (&'static str, fn(&ShiftQuality) -> String);

/// The shift-quality metrics the section shows, as the plant measured them.
const QUALITY: [QualityMetric; 6] = [
    ("ring contact speed (mm/s)", |q| {
        fixed(q.ring_contact_speed_m_s * 1e3, 1)
    }),
    ("synchronizing time (s)", |q| fixed(q.sync_time_s, 3)),
    ("peak synchronizer axial force (N)", |q| {
        fixed(q.peak_sync_axial_force_n, 0)
    }),
    ("peak jerk, clutch engage (m/s³)", |q| {
        fixed(q.clutch_engage_peak_jerk_mps3, 2)
    }),
    ("peak jerk, shift + settling tail (m/s³)", |q| {
        fixed(q.peak_jerk_mps3, 2)
    }),
    ("peak motor speed clutch / select / shift (rad/s)", |q| {
        triple(q.peak_motor_speed_rad_s, 1)
    }),
];

/// The first shift's quality, PID beside MPC.
fn quality_table(pid: &Report, mpc: &Report) -> String {
    let first = |r: &Report| {
        r.shift_quality
            .as_ref()
            .and_then(|q| q.shifts.first().copied())
    };
    let (p, m) = (first(pid), first(mpc));
    let mut t = Table::new(&[
        "shift quality (the plant's own state, every tick)",
        "PID",
        "MPC",
    ]);
    for (name, value) in QUALITY {
        let cell = |q: Option<ShiftQuality>| q.as_ref().map_or_else(|| "–".to_owned(), value);
        t.row(vec![name.to_owned(), cell(p), cell(m)]);
    }
    t.render()
}
