//! The run report: the TCU's shift log beside figures computed from the logged trajectory
//! rows, so every mode (in-process, two-process lock-step, real-time) computes it the same
//! way from the same data.
//!
//! - **Phase table**: each shift's phases with duration and the distance its primary
//!   actuator travelled (clutch for the clutch phases, shift for shift out/in, select for
//!   select), as in the paper's Table 3. Its source is the TCU's own shift log
//!   ([`ctrl_rt::ShiftReport`], exact to the control tick); only when there is none (the
//!   controller died, or is not ctrl-rt) is it reconstructed from the trajectory's phase
//!   column, into the same type ([`ShiftSource`] says which).
//! - **Steady-state RMS error** per actuator, as in the paper's Table 4: the RMS of
//!   `reference - position` over the samples where the actuator is holding, i.e. it is not the
//!   actuator the current phase is moving, its reference has not changed for at least
//!   [`ReportSettings::settle_s`], and it has come within [`ReportSettings::arrival_band_m`]
//!   of that reference (an actuator still travelling to it, e.g. the clutch closing to full
//!   clamp after an engagement that ended locked, is not holding).
//! - **Vehicle**: RMS speed error against the driver's trace and the gears used.
//! - **Shift quality** ([`plant_rt::quality`]): torque interruption, jerk, clutch and
//!   synchronizer work, overshoot and dog clashes per shift and summarised. It is not
//!   computed from the rows but by the plant itself on its full state every tick (the rows
//!   hold neither clutch torque nor synchronizer force, and may be decimated); the runner
//!   and the launcher put the plant's figures into [`Report::shift_quality`].

use amt_core::ControllerStats;
use ctrl_rt::{PhaseReport, ShiftPhase, ShiftReport};
use hil_rt::TrajectoryRow;
use ipc_types::ACTUATORS;
use plant_rt::quality::ShiftQualityReport;
use serde::{Deserialize, Serialize};

mod sections;
mod text;

pub use sections::{
    CanSection, ChildExit, ChildrenSection, ExitSection, MpcSection, ProcessSections,
};
pub use text::{
    CLUTCH_ENGAGE_JERK_TARGET_MPS3, deadline_table, failure_text, short_number, verdict_lines,
};

/// How the report reads the trajectory.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ReportSettings {
    /// Time an actuator's reference must have been constant before its error counts as
    /// steady state, s.
    pub settle_s: f64,
    /// ... and the actuator must have come within this of the reference since it changed
    /// (a slow actuator still travelling to a new reference is not holding), m.
    pub arrival_band_m: f64,
}

impl Default for ReportSettings {
    fn default() -> Self {
        // 0.2 mm: the sequencer's position tolerance for clutch and select.
        Self {
            settle_s: 0.05,
            arrival_band_m: 2e-4,
        }
    }
}

/// Where a report's shifts come from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ShiftSource {
    /// The TCU's shift log (the controller's own record).
    Controller,
    /// Reconstructed from the trajectory's phase column (no controller log).
    Trajectory,
}

/// Steady-state RMS error per actuator, mm.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct RmsErrorMm {
    /// Clutch actuator.
    pub clutch: f64,
    /// Select actuator.
    pub select: f64,
    /// Shift actuator.
    pub shift: f64,
}

/// Summary of the shifts of a run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ShiftCounts {
    /// Shifts started.
    pub started: usize,
    /// Shifts completed.
    pub completed: usize,
    /// Shifts aborted by a phase timeout.
    pub aborted: usize,
    /// Median total shift time of the completed shifts, s (0 when none).
    pub median_total_s: f64,
    /// Longest completed shift, s (0 when none).
    pub max_total_s: f64,
}

/// Vehicle-level figures.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct VehicleSummary {
    /// RMS of `target - actual` vehicle speed over the run, m/s.
    pub speed_rms_error_mps: f64,
    /// Largest absolute speed error, m/s.
    pub speed_max_error_mps: f64,
    /// Distance driven, km (trapezoidal integral of the logged speed).
    pub distance_km: f64,
    /// Gears seen engaged, ascending.
    pub gears_used: Vec<i32>,
    /// Time spent with each gear 0..=5 engaged (index = gear, 0 = neutral), s.
    pub time_in_gear_s: Vec<f64>,
}

/// What the report needs to know about the run besides the trajectory.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunInfo {
    /// Scenario name (`shift-1-2`, `ftp75`).
    pub scenario: String,
    /// Actuator controller (`pid`, `mpc`).
    pub controller: String,
    /// How plant and controller were run (`in-process`, `two-process-lock-step`,
    /// `two-process-real-time`).
    pub mode: String,
    /// Plant tick rate, Hz.
    pub plant_rate_hz: f64,
    /// Controller rate = plant rate / this divisor.
    pub controller_divisor: u32,
    /// A trajectory row was logged every this many plant ticks.
    pub log_every_ticks: u32,
}

/// The whole `report.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Report {
    /// Scenario name.
    pub scenario: String,
    /// Actuator controller name.
    pub controller: String,
    /// Run mode and rates.
    pub run: RunInfo,
    /// Simulated duration, s.
    pub duration_s: f64,
    /// The first shift of the run (the scenario's shift for `shift-1-2`); `None` if no
    /// shift started.
    pub shift: Option<ShiftReport>,
    /// Counts over all shifts.
    pub shifts: ShiftCounts,
    /// Every shift of the run.
    pub all_shifts: Vec<ShiftReport>,
    /// Where the shifts come from.
    pub shifts_source: ShiftSource,
    /// Steady-state RMS tracking error per actuator.
    pub rms_error_mm: RmsErrorMm,
    /// Vehicle figures.
    pub vehicle: VehicleSummary,
    /// Shift quality measured by the plant on its own state; `None` when the plant wrote no
    /// report (it died: the trajectory alone does not hold what the metrics need).
    pub shift_quality: Option<ShiftQualityReport>,
    /// The time-optimal bound of each phase of the scenario's shift beside the
    /// controller's times (`shift-1-2` only: its start is known).
    pub time_optimal: Option<crate::bounds::TimeOptimalReport>,
    /// SHA-256 of the trajectory CSV bytes.
    pub trajectory_sha256: String,
    /// Rows in the trajectory.
    pub trajectory_rows: u64,
    /// The actuator controller's counters (`null` when the controller wrote no report).
    pub controller_stats: Option<ControllerStats>,
    /// What an MPC run solved and how (MPC runs only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mpc: Option<MpcSection>,
    /// What a two-process run adds: the children's reports and how they ended (absent
    /// in-process); flattened, so each section is a top-level key of `report.json`.
    #[serde(flatten)]
    pub processes: Option<ProcessSections>,
    /// The plant's safety monitor (the plant process's; in-process, the same logic run
    /// beside the loop); absent when the plant wrote no report.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub safety: Option<hil_rt::safety::SafetyReport>,
    /// The TCU's diagnosis (DTCs, confirmations, reaction, margins); absent when the
    /// controller wrote no report or is not ours (an outside controller).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub diagnosis: Option<ctrl_rt::diagnosis::DiagnosisReport>,
    /// What the scenario's timeline events did (absent without events).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub timeline: Vec<TimelineEvent>,
    /// The scenario's verdicts on this run (the exit code it expects first, then its
    /// assertions, `docs/scenarios.md`); absent when the scenario has none to check.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub verdicts: Option<VerdictSection>,
}

/// One timeline event of the run and how the plant's safety logic answered it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TimelineEvent {
    /// What the plant recorded of it.
    #[serde(flatten)]
    pub record: plant_rt::timeline::EventRecord,
    /// From its firing to the first safe-state entry at or after it, s (`null`: it did not
    /// fire, or no safe state followed): "safe state within 20 ms of the event".
    pub safe_state_after_s: Option<f64>,
    /// From its firing to the first DTC the TCU confirmed at or after it, s (`null`: it did
    /// not fire, the TCU detected nothing after it, or the run has no diagnosis section):
    /// "detected within 50 ms".
    pub detected_after_s: Option<f64>,
    /// That DTC's name (`shift.jam`).
    pub detected_by: Option<String>,
}

impl Report {
    /// Sets the timeline section from the plant's records, each with the time to the
    /// first safe-state entry and to the first DTC confirmed after it (from the report's
    /// `safety` and `diagnosis`, set before).
    pub fn set_timeline(&mut self, records: Vec<plant_rt::timeline::EventRecord>) {
        let confirmations: Vec<(f64, String)> = self
            .diagnosis
            .as_ref()
            .map(|d| {
                d.confirmations
                    .iter()
                    .map(|c| (c.time_s, c.name.clone()))
                    .collect()
            })
            .unwrap_or_default();
        let entries: Vec<f64> = self
            .safety
            .as_ref()
            .map(|s| {
                s.events
                    .iter()
                    .filter(|e| e.kind == hil_rt::safety::SafetyEventKind::SafeState)
                    .map(|e| e.time_s)
                    .collect()
            })
            .unwrap_or_default();
        self.timeline = records
            .into_iter()
            .map(|record| {
                let detection = record.fired_at_s.and_then(|fired| {
                    confirmations
                        .iter()
                        .find(|(t, _)| *t >= fired - 1e-9)
                        .map(|(t, name)| (t - fired, name.clone()))
                });
                TimelineEvent {
                    safe_state_after_s: record.fired_at_s.and_then(|fired| {
                        entries
                            .iter()
                            .find(|&&t| t >= fired - 1e-12)
                            .map(|t| t - fired)
                    }),
                    detected_after_s: detection.as_ref().map(|(after, _)| after.max(0.0)),
                    detected_by: detection.map(|(_, name)| name),
                    record,
                }
            })
            .collect();
    }
}

/// What the scenario's verdicts found.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct VerdictSection {
    /// Whether every check held.
    pub passed: bool,
    /// Every check, in order.
    pub results: Vec<crate::verdict::VerdictResult>,
}

impl VerdictSection {
    /// The section of these results.
    pub fn of(results: Vec<crate::verdict::VerdictResult>) -> Self {
        Self {
            passed: results.iter().all(|r| r.passed),
            results,
        }
    }
}

/// A shift being observed.
struct OpenShift {
    record: ShiftReport,
    phase: ShiftPhase,
    phase_start_s: f64,
    phase_start_pos_m: f64,
}

/// Folds trajectory rows into a [`Report`], one row at a time.
pub struct ReportBuilder {
    settings: ReportSettings,
    shifts: Vec<ShiftReport>,
    open: Option<OpenShift>,
    last_reference_m: [f64; ACTUATORS],
    reference_since_s: [f64; ACTUATORS],
    arrived: [bool; ACTUATORS],
    sq_error_sum: [f64; ACTUATORS],
    error_samples: [u64; ACTUATORS],
    speed_sq_error_sum: f64,
    speed_max_error: f64,
    speed_samples: u64,
    distance_m: f64,
    time_in_gear_s: [f64; 6],
    previous: Option<TrajectoryRow>,
    rows: u64,
    first_time_s: f64,
}

impl ReportBuilder {
    /// An empty builder.
    pub fn new(settings: ReportSettings) -> Self {
        Self {
            settings,
            shifts: Vec::new(),
            open: None,
            last_reference_m: [f64::NAN; ACTUATORS],
            reference_since_s: [0.0; ACTUATORS],
            arrived: [false; ACTUATORS],
            sq_error_sum: [0.0; ACTUATORS],
            error_samples: [0; ACTUATORS],
            speed_sq_error_sum: 0.0,
            speed_max_error: 0.0,
            speed_samples: 0,
            distance_m: 0.0,
            time_in_gear_s: [0.0; 6],
            previous: None,
            rows: 0,
            first_time_s: 0.0,
        }
    }

    /// Takes the next row (rows must come in time order).
    pub fn observe(&mut self, row: &TrajectoryRow) {
        if self.rows == 0 {
            self.first_time_s = row.time_s;
        }
        self.rows += 1;
        let phase = ShiftPhase::from_code(row.phase).unwrap_or(ShiftPhase::Idle);
        self.track_phase(row, phase);
        self.track_errors(row, phase);
        if let Some(prev) = self.previous {
            let dt = row.time_s - prev.time_s;
            self.distance_m += 0.5 * (row.vehicle_speed_mps + prev.vehicle_speed_mps) * dt;
            if let Some(slot) = usize::try_from(prev.engaged_gear)
                .ok()
                .and_then(|g| self.time_in_gear_s.get_mut(g))
            {
                *slot += dt;
            }
        }
        self.previous = Some(*row);
    }

    fn track_phase(&mut self, row: &TrajectoryRow, phase: ShiftPhase) {
        let shifting = |p: ShiftPhase| p.is_shifting();
        if let Some(open) = self.open.as_mut() {
            if phase != open.phase {
                close_phase(open, row);
                if shifting(phase) {
                    open.phase = phase;
                    open.phase_start_s = row.time_s;
                    open.phase_start_pos_m = primary_position(phase, row);
                } else {
                    let mut done = match self.open.take() {
                        Some(done) => done,
                        None => return,
                    };
                    done.record.aborted = phase == ShiftPhase::Aborted;
                    done.record.completed =
                        !done.record.aborted && row.engaged_gear == done.record.to_gear;
                    if !done.record.completed {
                        done.record.unfinished_phase = Some(done.phase);
                    }
                    done.record.total_s = row.time_s - done.record.start_s;
                    self.shifts.push(done.record);
                }
            }
        } else if shifting(phase) {
            self.open = Some(OpenShift {
                record: ShiftReport {
                    start_s: row.time_s,
                    from_gear: row.engaged_gear,
                    to_gear: row.target_gear,
                    completed: false,
                    aborted: false,
                    unfinished_phase: None,
                    abort_reason: None,
                    total_s: 0.0,
                    resynchronizations: 0,
                    return_to_last_gear: false,
                    phases: Vec::new(),
                },
                phase,
                phase_start_s: row.time_s,
                phase_start_pos_m: primary_position(phase, row),
            });
        }
    }

    fn track_errors(&mut self, row: &TrajectoryRow, phase: ShiftPhase) {
        for a in 0..ACTUATORS {
            if row.reference_m[a] != self.last_reference_m[a] {
                self.last_reference_m[a] = row.reference_m[a];
                self.reference_since_s[a] = row.time_s;
                self.arrived[a] = false;
            }
            let e = row.reference_m[a] - row.position_m[a];
            self.arrived[a] |= e.abs() <= self.settings.arrival_band_m;
            let moving = phase.primary_actuator() == Some(a);
            let settled = row.time_s - self.reference_since_s[a] >= self.settings.settle_s;
            if !moving && settled && self.arrived[a] {
                self.sq_error_sum[a] += e * e;
                self.error_samples[a] += 1;
            }
        }
        let speed_error = row.target_speed_mps - row.vehicle_speed_mps;
        self.speed_sq_error_sum += speed_error * speed_error;
        self.speed_max_error = self.speed_max_error.max(speed_error.abs());
        self.speed_samples += 1;
    }

    /// Finishes the report; `trajectory_sha256` comes from the writer. `controller_shifts`
    /// is the TCU's shift log ([`ctrl_rt::Tcu::shift_reports`]): the report's shifts when
    /// given; without it they are reconstructed from the trajectory.
    pub fn finish(
        mut self,
        info: RunInfo,
        trajectory_sha256: String,
        controller_shifts: Option<Vec<ShiftReport>>,
    ) -> Report {
        if let (Some(mut open), Some(last)) = (self.open.take(), self.previous) {
            close_phase(&mut open, &last);
            open.record.unfinished_phase = Some(open.phase);
            open.record.total_s = last.time_s - open.record.start_s;
            self.shifts.push(open.record);
        }
        let shifts_source = match controller_shifts {
            Some(shifts) => {
                self.shifts = shifts;
                ShiftSource::Controller
            }
            None => ShiftSource::Trajectory,
        };
        let duration_s = self.previous.map_or(0.0, |p| p.time_s - self.first_time_s);
        Report {
            scenario: info.scenario.clone(),
            controller: info.controller.clone(),
            run: info,
            duration_s,
            shift: self.shifts.first().cloned(),
            shifts: ShiftCounts::of(&self.shifts),
            rms_error_mm: self.rms_error_mm(),
            vehicle: self.vehicle(),
            all_shifts: self.shifts,
            shifts_source,
            shift_quality: None,
            time_optimal: None,
            trajectory_sha256,
            trajectory_rows: self.rows,
            controller_stats: None,
            mpc: None,
            processes: None,
            safety: None,
            diagnosis: None,
            timeline: Vec::new(),
            verdicts: None,
        }
    }
}

impl ReportBuilder {
    /// The steady-state RMS error per actuator, mm (0 for an actuator never holding).
    fn rms_error_mm(&self) -> RmsErrorMm {
        let rms = |a: usize| {
            if self.error_samples[a] == 0 {
                0.0
            } else {
                1e3 * (self.sq_error_sum[a] / self.error_samples[a] as f64).sqrt()
            }
        };
        RmsErrorMm {
            clutch: rms(ipc_types::CLUTCH),
            select: rms(ipc_types::SELECT),
            shift: rms(ipc_types::SHIFT),
        }
    }

    /// The vehicle figures of the rows seen.
    fn vehicle(&self) -> VehicleSummary {
        VehicleSummary {
            speed_rms_error_mps: if self.speed_samples == 0 {
                0.0
            } else {
                (self.speed_sq_error_sum / self.speed_samples as f64).sqrt()
            },
            speed_max_error_mps: self.speed_max_error,
            distance_km: self.distance_m / 1e3,
            gears_used: (1..6i32)
                .filter(|&g| self.time_in_gear_s[g as usize] > 0.0)
                .collect(),
            time_in_gear_s: self.time_in_gear_s.to_vec(),
        }
    }
}

impl ShiftCounts {
    /// The counts of `shifts`, the median and longest over the completed ones.
    fn of(shifts: &[ShiftReport]) -> Self {
        let mut completed_totals: Vec<f64> = shifts
            .iter()
            .filter(|s| s.completed)
            .map(|s| s.total_s)
            .collect();
        completed_totals.sort_by(f64::total_cmp);
        Self {
            started: shifts.len(),
            completed: completed_totals.len(),
            aborted: shifts.iter().filter(|s| s.aborted).count(),
            median_total_s: completed_totals
                .get(completed_totals.len() / 2)
                .copied()
                .unwrap_or(0.0),
            max_total_s: completed_totals.last().copied().unwrap_or(0.0),
        }
    }
}

fn primary_position(phase: ShiftPhase, row: &TrajectoryRow) -> f64 {
    phase
        .primary_actuator()
        .and_then(|a| row.position_m.get(a).copied())
        .unwrap_or(0.0)
}

fn close_phase(open: &mut OpenShift, row: &TrajectoryRow) {
    open.record.phases.push(PhaseReport::new(
        open.phase,
        open.phase_start_s,
        row.time_s,
        open.phase_start_pos_m,
        primary_position(open.phase, row),
    ));
}
