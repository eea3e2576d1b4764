//! The report as the terminal shows it at the end of a run: the phase table and headline
//! figures ([`Report::summary_table`]), the shift-quality table, and for a two-process run
//! the deadline and safety lines ([`deadline_table`]).

use std::fmt::Write as _;

use hil_rt::safety::SafetyReport;
use hil_rt::timing::us;
use ipc_types::{ACTUATOR_NAMES, ShiftPhase};
use plant_rt::quality::{MetricStats, ShiftOutcome, ShiftQuality, ShiftQualityReport};

use super::{ChildExit, ProcessSections, Report};

/// Peak clutch-engagement jerk the shift-quality target allows, m/s³.
pub const CLUTCH_ENGAGE_JERK_TARGET_MPS3: f64 = 10.0;

/// A phase's name, `?` when there is none.
fn phase_name(phase: Option<ShiftPhase>) -> &'static str {
    phase.map_or("?", ShiftPhase::name)
}

impl Report {
    /// The optimizing controller's counters as one summary line (from `controller_stats`):
    /// a PID only counts steps, so it gets none.
    pub fn optimizer_line(&self) -> Option<String> {
        let stats = self.controller_stats?;
        (stats.solves > 0).then(|| {
            format!(
                "optimizer: {} steps, {} solves, {} fallbacks ({} over the time budget, {} \
                 not solved), {} horizons switching mode",
                stats.steps,
                stats.solves,
                stats.fallbacks,
                stats.fallbacks_time_budget,
                stats.fallbacks_not_solved,
                stats.switching_horizons
            )
        })
    }

    /// The human-readable summary printed at the end of a run: the phase table of the
    /// first shift and the headline figures.
    pub fn summary_table(&self) -> String {
        let mut out = String::new();
        let _ = writeln!(
            out,
            "scenario {}  controller {}  mode {}  plant {} Hz / controller divisor {}",
            self.scenario,
            self.controller,
            self.run.mode,
            self.run.plant_rate_hz,
            self.run.controller_divisor
        );
        self.write_shift_table(&mut out);
        self.write_headline(&mut out);
        if let Some(bounds) = &self.time_optimal {
            out.push_str(&crate::bounds::time_optimal_table(bounds));
        }
        match &self.shift_quality {
            Some(quality) => out.push_str(&quality_table(quality)),
            None => {
                let _ = writeln!(out, "shift quality: not available (no plant report)");
            }
        }
        self.write_diagnosis(&mut out);
        self.write_timeline(&mut out);
        let _ = writeln!(out, "trajectory_sha256 {}", self.trajectory_sha256);
        out
    }

    /// The diagnosis: a line per confirmed DTC, or that none was.
    fn write_diagnosis(&self, out: &mut String) {
        let Some(d) = &self.diagnosis else {
            return;
        };
        if d.confirmed == 0 {
            let _ = writeln!(out, "diagnosis: no DTC confirmed");
            return;
        }
        for dtc in d.dtcs.iter().filter(|dtc| dtc.occurrences > 0) {
            let _ = writeln!(
                out,
                "dtc {} ({}) confirmed at {:.3} s, {} x, now {}, reaction {}",
                dtc.name,
                dtc.code,
                dtc.first_confirmed_s.unwrap_or(f64::NAN),
                dtc.occurrences,
                dtc.status.name(),
                dtc.reaction
            );
        }
        let _ = writeln!(out, "diagnosis: reaction in force {}", d.reaction);
    }

    /// One line per timeline event: what, when it fired and ended, what followed.
    fn write_timeline(&self, out: &mut String) {
        for e in &self.timeline {
            let r = &e.record;
            let when = match (r.fired_at_s, r.ended_at_s) {
                (None, _) => "never fired".to_owned(),
                (Some(t), Some(end)) => format!("{t:.3} s to {end:.3} s"),
                (Some(t), None) => format!("from {t:.3} s"),
            };
            let lost = if r.commands_lost > 0 {
                format!(", {} commands lost", r.commands_lost)
            } else {
                String::new()
            };
            let safe = e.safe_state_after_s.map_or(String::new(), |s| {
                format!(", safe state {:.1} ms after", s * 1e3)
            });
            let detected = match (&e.detected_by, e.detected_after_s) {
                (Some(name), Some(after)) => {
                    format!(", detected by {name} {:.1} ms after", after * 1e3)
                }
                _ if r.fired_at_s.is_some() && self.diagnosis.is_some() => {
                    ", not detected".to_owned()
                }
                _ => String::new(),
            };
            let _ = writeln!(
                out,
                "event {} ({}: {}), {}: {when}{lost}{safe}{detected}",
                r.name, r.action, r.detail, r.trigger
            );
        }
    }

    /// The first shift's phase table.
    fn write_shift_table(&self, out: &mut String) {
        let Some(shift) = &self.shift else {
            let _ = writeln!(out, "\nno shift started");
            return;
        };
        let outcome = if shift.completed {
            "completed".to_string()
        } else if shift.aborted {
            format!("ABORTED in {}", phase_name(shift.unfinished_phase))
        } else {
            format!(
                "NOT completed (run ended in {})",
                phase_name(shift.unfinished_phase)
            )
        };
        let _ = writeln!(
            out,
            "\nshift {} -> {} at t = {:.3} s: {outcome}",
            shift.from_gear, shift.to_gear, shift.start_s
        );
        let _ = writeln!(
            out,
            "  {:<18} {:>10} {:>13}  actuator",
            "phase", "time (s)", "distance (mm)"
        );
        for p in &shift.phases {
            let _ = writeln!(
                out,
                "  {:<18} {:>10.3} {:>13.2}  {}",
                p.phase, p.duration_s, p.distance_mm, p.actuator
            );
        }
        let _ = writeln!(out, "  {:<18} {:>10.3}", "total", shift.total_s);
    }

    /// Shift counts, tracking errors, vehicle figures and the optimizer line.
    fn write_headline(&self, out: &mut String) {
        let _ = writeln!(
            out,
            "\nshifts: {} started, {} completed, {} aborted; median {:.3} s, max {:.3} s",
            self.shifts.started,
            self.shifts.completed,
            self.shifts.aborted,
            self.shifts.median_total_s,
            self.shifts.max_total_s
        );
        let _ = writeln!(
            out,
            "steady-state RMS error (mm): clutch {:.3}  select {:.3}  shift {:.3}",
            self.rms_error_mm.clutch, self.rms_error_mm.select, self.rms_error_mm.shift
        );
        let _ = writeln!(
            out,
            "vehicle: speed RMS error {:.3} m/s (max {:.3}), {:.3} km, gears used {:?}",
            self.vehicle.speed_rms_error_mps,
            self.vehicle.speed_max_error_mps,
            self.vehicle.distance_km,
            self.vehicle.gears_used
        );
        if let Some(line) = self.optimizer_line() {
            let _ = writeln!(out, "{line}");
        }
    }
}

/// One row of the shift-quality table: a metric of one shift and its statistics.
struct QualityRow<'a> {
    name: String,
    /// Printed value = value × scale (units of the name).
    scale: f64,
    value: Box<dyn Fn(&ShiftQuality) -> f64 + 'a>,
    stats: Option<MetricStats>,
}

impl<'a> QualityRow<'a> {
    fn new(
        name: &str,
        scale: f64,
        value: impl Fn(&ShiftQuality) -> f64 + 'a,
        stats: Option<MetricStats>,
    ) -> Self {
        Self {
            name: name.to_owned(),
            scale,
            value: Box::new(value),
            stats,
        }
    }
}

/// The metrics of the table, in print order.
fn quality_rows(q: &ShiftQualityReport) -> Vec<QualityRow<'_>> {
    let s = &q.summary;
    let mut rows = vec![
        QualityRow::new("shift time (s)", 1.0, |x| x.duration_s, s.duration_s),
        QualityRow::new(
            "torque interruption (s)",
            1.0,
            |x| x.torque_interruption_s,
            s.torque_interruption_s,
        ),
        QualityRow::new(
            "peak jerk, shift + tail (m/s^3)",
            1.0,
            |x| x.peak_jerk_mps3,
            s.peak_jerk_mps3,
        ),
        QualityRow::new(
            "peak jerk, clutch engage (m/s^3)",
            1.0,
            |x| x.clutch_engage_peak_jerk_mps3,
            s.clutch_engage_peak_jerk_mps3,
        ),
        QualityRow::new(
            "peak accel change, shift + tail (m/s^2)",
            1.0,
            |x| x.peak_accel_change_mps2,
            s.peak_accel_change_mps2,
        ),
        QualityRow::new(
            "peak accel change, engage (m/s^2)",
            1.0,
            |x| x.clutch_engage_peak_accel_change_mps2,
            s.clutch_engage_peak_accel_change_mps2,
        ),
        QualityRow::new(
            "clutch friction energy (J)",
            1.0,
            |x| x.clutch_friction_energy_j,
            s.clutch_friction_energy_j,
        ),
        QualityRow::new(
            "synchronizing time (s)",
            1.0,
            |x| x.sync_time_s,
            s.sync_time_s,
        ),
        QualityRow::new(
            "peak sync axial force (N)",
            1.0,
            |x| x.peak_sync_axial_force_n,
            s.peak_sync_axial_force_n,
        ),
        QualityRow::new(
            "ring contact speed (mm/s)",
            1e3,
            |x| x.ring_contact_speed_m_s,
            s.ring_contact_speed_m_s,
        ),
    ];
    rows.extend(per_phase_and_actuator_rows(q));
    rows.push(QualityRow::new(
        "dog clashes",
        1.0,
        |x| x.dog_clashes as f64,
        s.dog_clashes,
    ));
    rows
}

/// The overshoot of each phase and the peak speed of each motor.
fn per_phase_and_actuator_rows(q: &ShiftQualityReport) -> Vec<QualityRow<'_>> {
    let s = &q.summary;
    let mut rows = Vec::new();
    for (phase, stats) in s.overshoot_m.named() {
        rows.push(QualityRow::new(
            &format!("overshoot {phase} (mm)"),
            1e3,
            move |x| x.overshoot_m.get(phase).copied().unwrap_or(0.0),
            *stats,
        ));
    }
    for (a, name) in ACTUATOR_NAMES.into_iter().enumerate() {
        rows.push(QualityRow::new(
            &format!("peak motor speed {name} (rad/s)"),
            1.0,
            move |x| x.peak_motor_speed_rad_s[a],
            s.peak_motor_speed_rad_s[a],
        ));
    }
    rows
}

/// The shift-quality table of the summary: the first shift beside median / p95 / max over
/// the completed shifts.
fn quality_table(q: &ShiftQualityReport) -> String {
    let s = &q.summary;
    let mut out = String::new();
    let _ = writeln!(
        out,
        "\nshift quality (from the plant's state, every tick)\n  shifts {}: {} completed, {} \
         aborted, {} in a wrong gear, {} unfinished; statistics over the {} completed\n  \
         dog clashes {} over all shifts (aborted and unfinished ones included)",
        s.shifts,
        s.completed,
        s.aborted,
        s.ended_in_wrong_gear,
        s.unfinished,
        s.shifts_in_statistics,
        s.dog_clashes_total
    );
    let first = q.shifts.first();
    if let Some(f) = first
        && f.outcome != ShiftOutcome::Completed
    {
        let outcome = match f.outcome {
            ShiftOutcome::Completed => "completed",
            ShiftOutcome::EndedInWrongGear => "ended in a wrong gear",
            ShiftOutcome::Aborted => "aborted",
            ShiftOutcome::Unfinished => "unfinished",
        };
        let _ = writeln!(out, "  first shift: {outcome}");
    }
    let _ = writeln!(
        out,
        "  {:<40} {:>9} {:>9} {:>9} {:>9}",
        "metric", "first", "median", "p95", "max"
    );
    for row in quality_rows(q) {
        let cell =
            |v: Option<f64>| v.map_or_else(|| "-".to_owned(), |v| format!("{:.3}", v * row.scale));
        let _ = writeln!(
            out,
            "  {:<40} {:>9} {:>9} {:>9} {:>9}",
            row.name,
            cell(first.map(|f| (row.value)(f))),
            cell(row.stats.map(|m| m.median)),
            cell(row.stats.map(|m| m.p95)),
            cell(row.stats.map(|m| m.max)),
        );
    }
    if let Some(max) = s.clutch_engage_peak_jerk_mps3.map(|m| m.max) {
        let met = if max <= CLUTCH_ENGAGE_JERK_TARGET_MPS3 {
            "met"
        } else {
            "NOT met"
        };
        let _ = writeln!(
            out,
            "  clutch-engage jerk target <= {CLUTCH_ENGAGE_JERK_TARGET_MPS3} m/s^3: {met}"
        );
    }
    out
}

/// The `deadline` and `safety` sections of a two-process report as a text table (µs), and
/// any child that died; empty for an in-process report.
pub fn deadline_table(report: &Report) -> String {
    let mut out = String::new();
    let Some(p) = &report.processes else {
        return out;
    };
    match &p.deadline {
        Some(summary) => out.push_str(&summary.table()),
        None => {
            let _ = writeln!(
                out,
                "no deadline accounting: the plant wrote no report (see children below)"
            );
        }
    }
    write_safety_lines(&mut out, report.safety.as_ref(), p);
    write_can_legs(&mut out, p);
    write_children(&mut out, p);
    let _ = writeln!(out, "exit code {} ({})", p.exit.code, p.exit.name);
    out
}

/// The plant's safety monitor and what the controller saw of it.
fn write_safety_lines(out: &mut String, safety: Option<&SafetyReport>, p: &ProcessSections) {
    if let Some(s) = safety {
        let _ = writeln!(
            out,
            "safe-state entries {}, ticks in safe state {}, held ticks {}, re-attachments {}, \
             invalid commands {}{}{}",
            s.safe_state_entries,
            s.ticks_in_safe_state,
            s.held_ticks,
            s.reattachments,
            s.invalid_commands,
            if s.ended_in_safe_state {
                "; ENDED IN SAFE STATE"
            } else {
                ""
            },
            if s.stopped_by_policy {
                "; STOPPED by the overrun policy"
            } else {
                ""
            },
        );
    }
    if let Some(r) = p.plant_process.as_ref().map(|p| &p.protocol)
        && r.violations() > 0
    {
        let first = r.first_violation.map_or(String::new(), |f| {
            format!(
                "; the first at plant tick {}: {:?}, answers_tick {}, schema_version {}",
                f.plant_tick, f.kind, f.answers_tick, f.schema_version
            )
        });
        let _ = writeln!(
            out,
            "PROTOCOL: the controller's commands refused {} (another schema version {}, \
             ticks never asked {}){first}",
            r.violations(),
            r.wrong_schema,
            r.unasked_ticks,
        );
    }
    if let Some(r) = p.plant_process.as_ref().map(|p| &p.protocol)
        && r.implausible_stamps > 0
    {
        let _ = writeln!(
            out,
            "STAMPS: {} answers echoed timestamps that cannot be true (first at plant tick {}): \
             applied, but only the plant's own turnaround of them is in the histograms",
            r.implausible_stamps,
            json_or_null(r.first_implausible_tick),
        );
    }
    if let Some(c) = &p.ctrl_process {
        let _ = writeln!(
            out,
            "controller: answers delayed {} ({}), safe-state ticks seen {}, resumptions {}, \
             plant stalls {} (longest silence {} ms)",
            c.answers_delayed,
            c.delay_answers,
            c.safe_state.ticks,
            c.safe_state.resumptions,
            c.plant_watch.plant_stalls,
            c.plant_watch.longest_silence_ms,
        );
    }
}

/// The bus legs of a run over CAN.
fn write_can_legs(out: &mut String, p: &ProcessSections) {
    let Some(legs) = p.can.as_ref().and_then(|c| c.legs.as_ref()) else {
        return;
    };
    let leg = |name: &str, l: &can_bridge::node::report::Latency| {
        let p = l.percentiles();
        format!(
            "{name} p50 {} p99 {} max {}",
            us(p.p50_ns),
            us(p.p99_ns),
            us(p.max_ns)
        )
    };
    let _ = writeln!(
        out,
        "CAN legs (us, {} ticks): {}; {}; {}",
        legs.ticks_joined,
        leg("bus_ecu_to_tcu", &legs.bus_ecu_to_tcu),
        leg("tcu_turnaround", &legs.tcu_turnaround),
        leg("bus_tcu_to_ecu", &legs.bus_tcu_to_ecu)
    );
}

/// Children that died, and a missing plant report.
fn write_children(out: &mut String, p: &ProcessSections) {
    let died = |c: &ChildExit| c.died_early;
    for c in std::iter::once(&p.children.plant)
        .chain(&p.children.ctrl)
        .filter(|c| died(c))
    {
        let _ = writeln!(
            out,
            "{} (pid {}) DIED during the run: exit code {}, signal {}",
            c.name,
            c.pid,
            json_or_null(c.code),
            json_or_null(c.signal)
        );
    }
    if p.children.plant_report_missing {
        let _ = writeln!(
            out,
            "plant-rt wrote no report: the figures above come from its trajectory up to the \
             end"
        );
    }
}

/// An optional number as the JSON value the old report printed (`null` when absent).
fn json_or_null<T: std::fmt::Display>(v: Option<T>) -> String {
    v.map_or_else(|| "null".to_owned(), |v| v.to_string())
}

/// The verdict lines printed after a run: `VERDICTS pass|FAIL`, then one line per check
/// that failed, naming the element, the value measured and the time.
pub fn verdict_lines(scenario: &str, section: &super::VerdictSection) -> String {
    let held = section.results.iter().filter(|r| r.passed).count();
    let mut text = format!(
        "VERDICTS {}  {scenario}: {held} of {} checks held\n",
        if section.passed { "pass" } else { "FAIL" },
        section.results.len()
    );
    for r in section.results.iter().filter(|r| !r.passed) {
        let _ = writeln!(text, "  FAILED {}", failure_text(r));
    }
    text
}

/// One failed check in words: `<check>: <element> = <measured> at t = <s> s: <why>`.
pub fn failure_text(r: &crate::verdict::VerdictResult) -> String {
    let mut text = r.check.clone();
    if let Some(element) = &r.element {
        let _ = write!(text, ": {element}");
        if let Some(measured) = &r.measured {
            let _ = write!(text, " = {}", short_number(measured));
        }
    }
    if let Some(at) = r.at_s {
        let _ = write!(text, " at t = {at:.3} s");
    }
    if !r.message.is_empty() {
        let _ = write!(text, " ({})", r.message);
    }
    text
}

/// A measured value as a person reads it: numbers to 6 significant digits (`1.10699`
/// for `1.1069999999999889`), anything else as it is.
pub fn short_number(measured: &str) -> String {
    match measured.parse::<f64>() {
        Ok(v) if v.is_finite() && v != 0.0 && v.fract() != 0.0 => {
            let digits = (5 - v.abs().log10().floor() as i32).clamp(0, 12) as usize;
            let text = format!("{v:.digits$}");
            text.trim_end_matches('0').trim_end_matches('.').to_owned()
        }
        _ => measured.to_owned(),
    }
}
