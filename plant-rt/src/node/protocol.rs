//! The plant's audit of what its controller sends against the interface protocol
//! (docs/interface.md): a controller may be ctrl-rt, the CAN gateway or a client written
//! outside this project, so every command is judged before it can touch the plant.
//!
//! A command of another `schema_version`, or one that answers a tick the plant never asked
//! for (a later tick, or one whose state was not `command_due`), is refused: never applied,
//! counted, the first one kept with its ticks, and the run ends with exit code 10
//! (`protocol_violation`) unless a graver end applies. Answers to a tick already answered
//! are what a controller sends when it answers a re-sent state; they are counted, not
//! refused.
//!
//! The plant times answers with the stamps a command echoes (`state_publish_ns`,
//! `state_received_ns`, `compute_ns`, `publish_ns`); stamps that cannot be true
//! ([`stamps_plausible`]) are counted as `implausible_stamps` and kept out of the latency
//! histograms, which then hold the plant's own measure of that answer only (turnaround).

use ipc_types::{ActuatorCommand, SCHEMA_VERSION};
use serde::{Deserialize, Serialize};

/// Why a command was refused.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Violation {
    /// `schema_version` is not the plant's [`SCHEMA_VERSION`].
    WrongSchema,
    /// `answers_tick` is a tick the plant has not published yet, or one it asked nothing for.
    UnaskedTick,
}

/// The first refused command, as the report shows it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct FirstViolation {
    /// Why it was refused.
    pub kind: Violation,
    /// The plant's tick when it arrived.
    pub plant_tick: u64,
    /// The tick it said it answered.
    pub answers_tick: u64,
    /// The schema version it carried.
    pub schema_version: u32,
}

/// The report's `protocol` section.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct ProtocolReport {
    /// Commands of another schema version, refused.
    pub wrong_schema: u64,
    /// Answers for a tick never asked, refused.
    pub unasked_ticks: u64,
    /// Answers to a tick already answered (lock-step: after a re-sent state), ignored.
    pub repeated_answers: u64,
    /// The first refused command.
    pub first_violation: Option<FirstViolation>,
    /// Answers whose echoed stamps cannot be true ([`stamps_plausible`]): applied, but kept
    /// out of the latency histograms.
    #[serde(default)]
    pub implausible_stamps: u64,
    /// The plant tick at which the first of them arrived.
    #[serde(default)]
    pub first_implausible_tick: Option<u64>,
}

/// Whether a command's echoed stamps can be true, all ns on `CLOCK_MONOTONIC`: the state
/// was published no earlier than the plant first published the state answered
/// (`state_published_ns`), then received, computed on and answered in that order, and the
/// answer published before the plant received it (`received_ns`).
pub fn stamps_plausible(c: &ActuatorCommand, state_published_ns: u64, received_ns: u64) -> bool {
    state_published_ns <= c.state_publish_ns
        && c.state_publish_ns <= c.state_received_ns
        && c.state_received_ns <= c.publish_ns
        && c.publish_ns <= received_ns
        && c.compute_ns <= c.publish_ns - c.state_received_ns
}

impl ProtocolReport {
    /// Refused commands in all.
    pub fn violations(&self) -> u64 {
        self.wrong_schema + self.unasked_ticks
    }
}

/// What to do with a received command.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CommandVerdict {
    /// It answers the tick being waited for.
    Current,
    /// It answers an earlier tick the plant asked for (late, or a repeat).
    Earlier,
    /// Refused: never applied.
    Refused,
}

/// Judges commands against the plant's tick; allocation-free.
#[derive(Clone, Copy, Debug)]
pub struct ProtocolAudit {
    controller_divisor: u64,
    report: ProtocolReport,
}

impl ProtocolAudit {
    /// An audit for a plant that asks every `controller_divisor`-th tick (0 is taken as 1).
    pub fn new(controller_divisor: u64) -> Self {
        Self {
            controller_divisor: controller_divisor.max(1),
            report: ProtocolReport::default(),
        }
    }

    /// Judges `c`, received while the plant is at `tick`.
    pub fn judge(&mut self, c: &ActuatorCommand, tick: u64) -> CommandVerdict {
        let kind = if c.schema_version != SCHEMA_VERSION {
            self.report.wrong_schema += 1;
            Violation::WrongSchema
        } else if c.answers_tick > tick || !c.answers_tick.is_multiple_of(self.controller_divisor) {
            self.report.unasked_ticks += 1;
            Violation::UnaskedTick
        } else if c.answers_tick == tick {
            return CommandVerdict::Current;
        } else {
            return CommandVerdict::Earlier;
        };
        self.report.first_violation.get_or_insert(FirstViolation {
            kind,
            plant_tick: tick,
            answers_tick: c.answers_tick,
            schema_version: c.schema_version,
        });
        CommandVerdict::Refused
    }

    /// Counts an answer to a tick already answered.
    pub fn repeated(&mut self) {
        self.report.repeated_answers += 1;
    }

    /// Counts an answer with implausible stamps, received at plant tick `tick`.
    pub fn implausible(&mut self, tick: u64) {
        self.report.implausible_stamps += 1;
        self.report.first_implausible_tick.get_or_insert(tick);
    }

    /// The counts so far.
    pub fn report(&self) -> ProtocolReport {
        self.report
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn answer(tick: u64) -> ActuatorCommand {
        ActuatorCommand {
            schema_version: SCHEMA_VERSION,
            answers_tick: tick,
            ..ActuatorCommand::default()
        }
    }

    #[test]
    fn another_schema_and_unasked_ticks_are_refused_and_the_first_is_kept() {
        let mut audit = ProtocolAudit::new(2);
        assert_eq!(audit.judge(&answer(4), 4), CommandVerdict::Current);
        assert_eq!(audit.judge(&answer(2), 4), CommandVerdict::Earlier);
        let other = ActuatorCommand {
            schema_version: SCHEMA_VERSION + 1,
            ..answer(4)
        };
        assert_eq!(audit.judge(&other, 4), CommandVerdict::Refused);
        // A later tick, and an earlier one that was not due (divisor 2).
        assert_eq!(audit.judge(&answer(6), 4), CommandVerdict::Refused);
        assert_eq!(audit.judge(&answer(3), 4), CommandVerdict::Refused);
        audit.repeated();
        let r = audit.report();
        assert_eq!(
            (r.wrong_schema, r.unasked_ticks, r.repeated_answers),
            (1, 2, 1)
        );
        assert_eq!(r.violations(), 3);
        assert_eq!(
            r.first_violation,
            Some(FirstViolation {
                kind: Violation::WrongSchema,
                plant_tick: 4,
                answers_tick: 4,
                schema_version: SCHEMA_VERSION + 1,
            })
        );
    }

    #[test]
    fn stamps_out_of_order_or_before_the_state_are_implausible() {
        let honest = ActuatorCommand {
            state_publish_ns: 1_000,
            state_received_ns: 1_100,
            compute_ns: 50,
            publish_ns: 1_200,
            ..answer(4)
        };
        assert!(stamps_plausible(&honest, 1_000, 1_300));
        // A re-sent state's later stamp is echoed: still true.
        assert!(stamps_plausible(&honest, 900, 1_200));
        for liar in [
            ActuatorCommand {
                state_publish_ns: 0,
                state_received_ns: 0,
                publish_ns: 0,
                compute_ns: 0,
                ..honest
            },
            ActuatorCommand {
                state_received_ns: 1_300,
                ..honest
            },
            ActuatorCommand {
                publish_ns: 5_000,
                ..honest
            },
            ActuatorCommand {
                compute_ns: 101,
                ..honest
            },
        ] {
            assert!(!stamps_plausible(&liar, 1_000, 1_300), "{liar:?}");
        }
        let mut audit = ProtocolAudit::new(1);
        audit.implausible(7);
        audit.implausible(9);
        let r = audit.report();
        assert_eq!(
            (r.implausible_stamps, r.first_implausible_tick),
            (2, Some(7))
        );
        assert_eq!(r.violations(), 0, "applied, not refused");
    }

    #[test]
    fn a_divisor_of_zero_asks_every_tick() {
        let mut audit = ProtocolAudit::new(0);
        assert_eq!(audit.judge(&answer(7), 7), CommandVerdict::Current);
        assert_eq!(audit.report().violations(), 0);
    }
}
