//! The phases of a gear shift.

use ipc_types::{CLUTCH, SELECT, SHIFT};

/// Where the gear-shift sequencer is. The discriminant is the phase code carried in logs
/// and IPC messages.
#[repr(u8)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum ShiftPhase {
    /// No shift running: the clutch is held engaged, the gear held in.
    #[default]
    Idle = 0,
    /// Opening the clutch (torque cut requested from here on).
    ClutchDisengage = 1,
    /// Shift sleeve of the old gear back to neutral.
    ShiftOut = 2,
    /// Selector finger to the new gear's gate.
    Select = 3,
    /// Shift sleeve towards the new gear: synchronize, then engage the dog teeth.
    ShiftIn = 4,
    /// Closing the clutch.
    ClutchEngage = 5,
    /// A phase timed out or the sensors were invalid: safe state held (clutch open, shift
    /// sleeve to neutral, selector held) until the abort is cleared.
    Aborted = 6,
}

/// The five moving phases of a shift, in order.
pub const SHIFT_SEQUENCE: [ShiftPhase; 5] = [
    ShiftPhase::ClutchDisengage,
    ShiftPhase::ShiftOut,
    ShiftPhase::Select,
    ShiftPhase::ShiftIn,
    ShiftPhase::ClutchEngage,
];

impl ShiftPhase {
    /// snake_case name for reports ("clutch_disengage", "shift_out", ...).
    pub fn name(self) -> &'static str {
        match self {
            ShiftPhase::Idle => "idle",
            ShiftPhase::ClutchDisengage => "clutch_disengage",
            ShiftPhase::ShiftOut => "shift_out",
            ShiftPhase::Select => "select",
            ShiftPhase::ShiftIn => "shift_in",
            ShiftPhase::ClutchEngage => "clutch_engage",
            ShiftPhase::Aborted => "aborted",
        }
    }

    /// Index of the actuator that moves in this phase (`ipc_types::{CLUTCH, SELECT,
    /// SHIFT}`); `None` for `Idle` and `Aborted`.
    pub fn primary_actuator(self) -> Option<usize> {
        match self {
            ShiftPhase::ClutchDisengage | ShiftPhase::ClutchEngage => Some(CLUTCH),
            ShiftPhase::ShiftOut | ShiftPhase::ShiftIn => Some(SHIFT),
            ShiftPhase::Select => Some(SELECT),
            ShiftPhase::Idle | ShiftPhase::Aborted => None,
        }
    }

    /// Position of this phase in [`SHIFT_SEQUENCE`]; `None` for `Idle` and `Aborted`.
    pub fn sequence_index(self) -> Option<usize> {
        SHIFT_SEQUENCE.iter().position(|&p| p == self)
    }

    /// The phase with this code, if any.
    pub fn from_code(code: u8) -> Option<Self> {
        [
            ShiftPhase::Idle,
            ShiftPhase::ClutchDisengage,
            ShiftPhase::ShiftOut,
            ShiftPhase::Select,
            ShiftPhase::ShiftIn,
            ShiftPhase::ClutchEngage,
            ShiftPhase::Aborted,
        ]
        .into_iter()
        .find(|p| *p as u8 == code)
    }

    /// True for the five moving phases.
    pub fn is_shifting(self) -> bool {
        self.sequence_index().is_some()
    }
}
