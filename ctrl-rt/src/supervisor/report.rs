//! The shift log in the form reports carry: one type for the controller's
//! `ctrl-report.json`, the launcher's and the in-process runner's `report.json`, and the
//! trajectory-based reconstruction a report falls back on when no controller log exists (a
//! controller that died, or one that is not ctrl-rt).

use ipc_types::ACTUATOR_NAMES;
use serde::{Deserialize, Serialize};

use super::log::{AbortReason, ShiftOutcome, ShiftRecord};
use ipc_types::ShiftPhase;

/// One gear shift, for the report.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ShiftReport {
    /// Time the shift started, s (the TCU's clock: simulated time).
    pub start_s: f64,
    /// Gear engaged when the shift started.
    pub from_gear: i32,
    /// Gear the shift was heading for.
    pub to_gear: i32,
    /// Whether every phase reached its end condition.
    pub completed: bool,
    /// Whether the sequencer aborted the shift.
    pub aborted: bool,
    /// The phase that was running when the shift aborted or the run ended.
    pub unfinished_phase: Option<ShiftPhase>,
    /// Why an aborted shift was aborted (`timeout`, `invalid_sensors`,
    /// `engagement_blocked`).
    pub abort_reason: Option<AbortReason>,
    /// From the start of the shift to its end (or to the end of the run), s.
    pub total_s: f64,
    /// Re-synchronizations of a blocked dog engagement in ShiftIn (0 in a report rebuilt
    /// from the trajectory, which does not see them).
    #[serde(default)]
    pub resynchronizations: u32,
    /// The TCU's way back to the gear an aborted shift came from (`false` in a report
    /// rebuilt from the trajectory).
    #[serde(default)]
    pub return_to_last_gear: bool,
    /// The phases reached, in order.
    pub phases: Vec<PhaseReport>,
}

/// One phase of a shift, for the report.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PhaseReport {
    /// The phase (`clutch_disengage`, `shift_out`, `select`, `shift_in`, `clutch_engage`;
    /// `name` in the JSON).
    #[serde(rename = "name")]
    pub phase: ShiftPhase,
    /// The phase's primary actuator (`clutch`, `select`, `shift`).
    pub actuator: String,
    /// Time the phase started, s.
    pub start_s: f64,
    /// Time spent in the phase, s.
    pub duration_s: f64,
    /// Distance its primary actuator travelled, mm.
    pub distance_mm: f64,
}

impl PhaseReport {
    /// A phase from its start and end time and its primary actuator's positions, m.
    pub fn new(phase: ShiftPhase, start_s: f64, end_s: f64, start_m: f64, end_m: f64) -> Self {
        let actuator = phase.primary_actuator().unwrap_or(0);
        Self {
            phase,
            actuator: ACTUATOR_NAMES
                .get(actuator)
                .copied()
                .unwrap_or("?")
                .to_owned(),
            start_s,
            duration_s: end_s - start_s,
            distance_mm: 1e3 * (end_m - start_m).abs(),
        }
    }
}

impl From<&ShiftRecord> for ShiftReport {
    fn from(r: &ShiftRecord) -> Self {
        let (completed, aborted, unfinished_phase, abort_reason) = match r.outcome {
            ShiftOutcome::Completed => (true, false, None, None),
            ShiftOutcome::Aborted { phase, reason } => (false, true, Some(phase), Some(reason)),
        };
        Self {
            start_s: r.start_s,
            from_gear: r.from_gear,
            to_gear: r.to_gear,
            completed,
            aborted,
            unfinished_phase,
            abort_reason,
            total_s: r.total_s(),
            resynchronizations: r.resynchronizations,
            return_to_last_gear: r.return_to_last_gear,
            phases: r
                .phases
                .iter()
                .flatten()
                .map(|p| {
                    PhaseReport::new(
                        p.phase,
                        p.start_s,
                        p.end_s,
                        p.start_position_m,
                        p.end_position_m,
                    )
                })
                .collect(),
        }
    }
}

impl ShiftReport {
    /// A shift still running in `phase` when the run ended (`record` closed at the end).
    pub fn unfinished(record: &ShiftRecord, phase: ShiftPhase) -> Self {
        Self {
            completed: false,
            aborted: false,
            unfinished_phase: Some(phase),
            abort_reason: None,
            ..Self::from(record)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::supervisor::log::PhaseRecord;
    use ipc_types::SHIFT_SEQUENCE;

    fn record(outcome: ShiftOutcome, reached: usize) -> ShiftRecord {
        let mut phases = [None; SHIFT_SEQUENCE.len()];
        for (i, (slot, phase)) in phases
            .iter_mut()
            .zip(SHIFT_SEQUENCE)
            .enumerate()
            .take(reached)
        {
            *slot = Some(PhaseRecord {
                phase,
                start_s: 0.1 * i as f64,
                end_s: 0.1 * (i + 1) as f64,
                start_position_m: 0.0,
                end_position_m: 0.009,
            });
        }
        ShiftRecord {
            from_gear: 1,
            to_gear: 2,
            start_s: 0.0,
            end_s: 0.1 * reached as f64,
            outcome,
            phases,
            resynchronizations: 0,
            return_to_last_gear: false,
        }
    }

    #[test]
    fn a_completed_shift_lists_its_phases_with_actuator_time_and_travel() {
        let r = ShiftReport::from(&record(ShiftOutcome::Completed, SHIFT_SEQUENCE.len()));
        assert!(r.completed && !r.aborted && r.unfinished_phase.is_none());
        let phases: Vec<ShiftPhase> = r.phases.iter().map(|p| p.phase).collect();
        assert_eq!(phases, SHIFT_SEQUENCE);
        // The JSON keeps the phase's name under `name`, and the reason's name.
        let json = serde_json::to_value(&r).unwrap();
        assert_eq!(json["phases"][3]["name"], "shift_in");
        assert_eq!(r.phases[2].actuator, "select");
        assert!((r.phases[1].distance_mm - 9.0).abs() < 1e-9);
        let sum: f64 = r.phases.iter().map(|p| p.duration_s).sum();
        assert!((sum - r.total_s).abs() < 1e-12);
    }

    #[test]
    fn aborted_and_unfinished_shifts_name_their_phase() {
        let aborted = ShiftReport::from(&record(
            ShiftOutcome::Aborted {
                phase: ShiftPhase::ShiftIn,
                reason: AbortReason::Timeout,
            },
            4,
        ));
        assert!(aborted.aborted && !aborted.completed);
        assert_eq!(aborted.unfinished_phase, Some(ShiftPhase::ShiftIn));
        assert_eq!(aborted.abort_reason, Some(AbortReason::Timeout));
        let json = serde_json::to_value(&aborted).unwrap();
        assert_eq!(json["unfinished_phase"], "shift_in");
        assert_eq!(json["abort_reason"], "timeout");
        let running =
            ShiftReport::unfinished(&record(ShiftOutcome::Completed, 2), ShiftPhase::ShiftOut);
        assert!(!running.aborted && !running.completed);
        assert_eq!(running.unfinished_phase, Some(ShiftPhase::ShiftOut));
        assert_eq!(running.phases.len(), 2);
    }
}
