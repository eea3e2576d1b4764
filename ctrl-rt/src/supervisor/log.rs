//! The record of completed and aborted shifts, for the report.

use ipc_types::{SHIFT_SEQUENCE, ShiftPhase};

/// Why a shift was aborted (serialized by its [`AbortReason::name`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AbortReason {
    /// The phase did not reach its end condition within its timeout.
    Timeout,
    /// A measurement the sequencer needs was not finite.
    InvalidSensors,
    /// The new gear stayed blocked after every re-synchronization
    /// ([`crate::config::ResyncConfig`]).
    EngagementBlocked,
    /// The TCU's diagnosis confirmed a DTC whose reaction aborts the shift
    /// ([`crate::diagnosis::Reaction::AbortShift`] and stronger).
    Diagnosis,
}

impl AbortReason {
    /// snake_case name for reports.
    pub fn name(self) -> &'static str {
        match self {
            AbortReason::Timeout => "timeout",
            AbortReason::InvalidSensors => "invalid_sensors",
            AbortReason::EngagementBlocked => "engagement_blocked",
            AbortReason::Diagnosis => "diagnosis",
        }
    }
}

/// How a shift ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ShiftOutcome {
    /// Every phase reached its end condition.
    Completed,
    /// The shift was aborted in `phase`.
    Aborted {
        /// The phase that was running.
        phase: ShiftPhase,
        /// Why.
        reason: AbortReason,
    },
}

/// Timing and travel of one phase of one shift.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PhaseRecord {
    /// Which phase.
    pub phase: ShiftPhase,
    /// TCU time the phase started, s.
    pub start_s: f64,
    /// TCU time the phase ended (or the shift was aborted in it), s.
    pub end_s: f64,
    /// Measured position of the phase's primary actuator at its start, m.
    pub start_position_m: f64,
    /// Measured position of the phase's primary actuator at its end, m.
    pub end_position_m: f64,
}

impl PhaseRecord {
    /// Phase duration, s.
    pub fn duration_s(&self) -> f64 {
        self.end_s - self.start_s
    }

    /// Distance the primary actuator travelled between start and end, m (absolute).
    pub fn distance_m(&self) -> f64 {
        (self.end_position_m - self.start_position_m).abs()
    }
}

/// One shift: from which gear to which, when, and per-phase records.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ShiftRecord {
    /// Gear engaged when the shift started (0 = neutral).
    pub from_gear: i32,
    /// Gear requested.
    pub to_gear: i32,
    /// TCU time the shift started, s.
    pub start_s: f64,
    /// TCU time the shift completed or was aborted, s.
    pub end_s: f64,
    /// How it ended.
    pub outcome: ShiftOutcome,
    /// Per phase, in [`SHIFT_SEQUENCE`] order; `None` for phases never reached.
    pub phases: [Option<PhaseRecord>; SHIFT_SEQUENCE.len()],
    /// Re-synchronizations of a blocked engagement in ShiftIn.
    pub resynchronizations: u32,
    /// The TCU's way back to the gear an aborted shift came from
    /// ([`crate::config::SequencerConfig::return_to_last_gear`]).
    pub return_to_last_gear: bool,
}

impl ShiftRecord {
    /// Total shift time, s.
    pub fn total_s(&self) -> f64 {
        self.end_s - self.start_s
    }

    /// True if the shift completed.
    pub fn completed(&self) -> bool {
        self.outcome == ShiftOutcome::Completed
    }

    /// The record of `phase`, if reached.
    pub fn phase(&self, phase: ShiftPhase) -> Option<&PhaseRecord> {
        phase
            .sequence_index()
            .and_then(|i| self.phases.get(i))
            .and_then(Option::as_ref)
    }
}

/// Completed and aborted shifts, in order. Storage is allocated once at construction;
/// records beyond the capacity are counted in [`ShiftLog::dropped`] but not stored.
#[derive(Clone, Debug)]
pub struct ShiftLog {
    records: Vec<ShiftRecord>,
    completed: u64,
    aborted: u64,
    dropped: u64,
    last: Option<ShiftRecord>,
}

impl ShiftLog {
    /// An empty log that can store `capacity` records.
    pub fn with_capacity(capacity: usize) -> Self {
        Self {
            records: Vec::with_capacity(capacity),
            completed: 0,
            aborted: 0,
            dropped: 0,
            last: None,
        }
    }

    /// Stored records, oldest first.
    pub fn records(&self) -> &[ShiftRecord] {
        &self.records
    }

    /// Number of records the log can store.
    pub fn capacity(&self) -> usize {
        self.records.capacity()
    }

    /// Shifts completed (stored or not).
    pub fn completed(&self) -> u64 {
        self.completed
    }

    /// Shifts aborted (stored or not).
    pub fn aborted(&self) -> u64 {
        self.aborted
    }

    /// Records not stored because the log was full.
    pub fn dropped(&self) -> u64 {
        self.dropped
    }

    /// How the latest shift ended (stored or not).
    pub fn last_outcome(&self) -> Option<ShiftOutcome> {
        self.last.map(|r| r.outcome)
    }

    /// The latest shift (stored or not).
    pub fn last(&self) -> Option<&ShiftRecord> {
        self.last.as_ref()
    }

    /// Add a record (no allocation: dropped when full).
    pub fn push(&mut self, record: ShiftRecord) {
        self.last = Some(record);
        if record.completed() {
            self.completed += 1;
        } else {
            self.aborted += 1;
        }
        if self.records.len() < self.records.capacity() {
            self.records.push(record);
        } else {
            self.dropped += 1;
        }
    }

    /// Forget all records and counters (keeps the storage).
    pub fn clear(&mut self) {
        self.records.clear();
        self.completed = 0;
        self.aborted = 0;
        self.dropped = 0;
        self.last = None;
    }
}
