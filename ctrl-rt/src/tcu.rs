//! The transmission control unit: supervisory layer plus an actuator controller.
//!
//! # The plant's safe state
//!
//! When the plant (the actuator power stage) enters its safe state it unpowers the motors
//! and sets [`ipc_types::FAULT_SAFE_STATE`] in [`Sensors::fault_flags`]. Commands are then
//! ignored, so a TCU that kept controlling would only wind up its integrators against
//! actuators that cannot move, and count the outage against the shift. While the flag is
//! set, [`Tcu::step`] therefore:
//! - commands 0 V (what the plant applies anyway) and does not step the actuator
//!   controller;
//! - **holds the sequencer**: no phase transitions, no phase timeouts, no new shift
//!   decisions and no abort recovery; references, phase and torque cut stay as they were
//!   (the torque cut stays requested during a held shift: the sleeves may be between gears);
//! - counts the tick ([`SafeStateStats::ticks`]).
//!
//! At the first step without the flag (the plant re-attached the controller) the TCU
//! **resumes bumplessly**: the actuator controller is [reset](Controller::reset), so its
//! first command is what a freshly built one would give for the measurements (the cascaded
//! PID then starts its loops from the measured current, about 0 A after the unpowered
//! hold, so the voltage starts near 0 V instead of at a wound-up limit); the sequencer
//! continues the held phase with its timeout clock moved on by the outage and its settle
//! timer restarted ([`Sequencer::resume`]); the schedule's interval timers are moved on
//! likewise. An outage never aborts a shift by itself: a real TCU cannot blame a phase for
//! time in which its actuators had no power, and the plant, which owns the safe state,
//! decides when it ends. (A phase that still cannot finish once control is back times out
//! as usual.)

use ipc_types::{ACTUATORS, ActuatorCommand, FAULT_SAFE_STATE, Sensors};

use crate::config::CtrlConfig;
use crate::diagnosis::{Diagnosis, Observation, Reaction};
use crate::supervisor::{
    AbortReason, Sequencer, ShiftLog, ShiftOutcome, ShiftPhase, ShiftReport, ShiftRequestError,
    ShiftSchedule,
};
use amt_core::config::{ConfigError, Document};
use amt_core::controller::{ControlInput, Controller, ControllerKind};

/// How the TCU decides on shifts. Written and read as `schedule`, `forced-shift:<gear>` or
/// `shifts:<gear>@<s>,...` (command line, run specification, reports).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(try_from = "String", into = "String")]
pub enum TcuMode {
    /// Normal driving: the shift schedule picks the gear (FTP-75 scenario).
    Schedule,
    /// At the first step, shift from the engaged gear to `target_gear`; no schedule
    /// afterwards (scenario `shift-1-2`).
    ForcedShift {
        /// Gear to shift to.
        target_gear: i32,
    },
    /// Shifts commanded at given TCU times, in order; no schedule. A shift whose time comes
    /// while another runs starts when that one has ended.
    Commanded(CommandedShifts),
}

/// Most shifts a [`TcuMode::Commanded`] list holds.
pub const MAX_COMMANDED_SHIFTS: usize = 16;

/// A list of shifts at times: `(time in whole ms, gear)`, times increasing. Fixed capacity,
/// so the mode stays a plain value.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct CommandedShifts {
    len: usize,
    shifts: [(u32, i32); MAX_COMMANDED_SHIFTS],
}

impl CommandedShifts {
    /// The list of `(at_s, gear)`: 1 to [`MAX_COMMANDED_SHIFTS`] entries, times whole
    /// milliseconds, >= 0 and increasing. The error says what is wrong.
    pub fn new(list: &[(f64, i32)]) -> Result<Self, String> {
        if list.is_empty() || list.len() > MAX_COMMANDED_SHIFTS {
            return Err(format!("1 to {MAX_COMMANDED_SHIFTS} shifts"));
        }
        let mut shifts = [(0, 0); MAX_COMMANDED_SHIFTS];
        for (i, &(at_s, gear)) in list.iter().enumerate() {
            let ms = at_s * 1e3;
            if !(ms.is_finite() && ms >= 0.0 && ms <= f64::from(u32::MAX))
                || (ms - ms.round()).abs() > 1e-6
            {
                return Err(format!(
                    "shift {}: {at_s} s is not a whole number of ms >= 0",
                    i + 1
                ));
            }
            let ms = ms.round() as u32;
            if i > 0 && shifts.get(i - 1).is_some_and(|&(before, _)| ms <= before) {
                return Err(format!("shift {}: times must increase", i + 1));
            }
            if let Some(slot) = shifts.get_mut(i) {
                *slot = (ms, gear);
            }
        }
        Ok(Self {
            len: list.len(),
            shifts,
        })
    }

    /// The shifts, `(at_s, gear)`, in order.
    pub fn iter(&self) -> impl Iterator<Item = (f64, i32)> + '_ {
        self.shifts
            .iter()
            .take(self.len)
            .map(|&(ms, gear)| (f64::from(ms) * 1e-3, gear))
    }

    /// The `i`-th shift, `(at_s, gear)`.
    pub fn get(&self, i: usize) -> Option<(f64, i32)> {
        self.iter().nth(i)
    }
}

impl std::fmt::Display for TcuMode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            TcuMode::Schedule => f.write_str("schedule"),
            TcuMode::ForcedShift { target_gear } => write!(f, "forced-shift:{target_gear}"),
            TcuMode::Commanded(list) => {
                f.write_str("shifts:")?;
                for (i, (at_s, gear)) in list.iter().enumerate() {
                    let comma = if i > 0 { "," } else { "" };
                    write!(f, "{comma}{gear}@{at_s}")?;
                }
                Ok(())
            }
        }
    }
}

/// A TCU mode that is not `schedule`, `forced-shift:<gear>` or `shifts:<gear>@<s>,...`.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error(
    "`{0}`: expected `schedule`, `forced-shift:<gear>` or `shifts:<gear>@<s>,...` \
     (e.g. `shifts:2@0,3@2.5`)"
)]
pub struct TcuModeError(pub String);

impl std::str::FromStr for TcuMode {
    type Err = TcuModeError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        if s == "schedule" {
            return Ok(TcuMode::Schedule);
        }
        if let Some(list) = s.strip_prefix("shifts:") {
            let parsed: Option<Vec<(f64, i32)>> = list
                .split(',')
                .map(|item| {
                    let (gear, at) = item.trim().split_once('@')?;
                    Some((at.trim().parse().ok()?, gear.trim().parse().ok()?))
                })
                .collect();
            return parsed
                .and_then(|list| CommandedShifts::new(&list).ok())
                .map(TcuMode::Commanded)
                .ok_or_else(|| TcuModeError(s.to_owned()));
        }
        s.strip_prefix("forced-shift:")
            .and_then(|g| g.parse().ok())
            .map(|target_gear| TcuMode::ForcedShift { target_gear })
            .ok_or_else(|| TcuModeError(s.to_owned()))
    }
}

impl TryFrom<String> for TcuMode {
    type Error = TcuModeError;

    fn try_from(s: String) -> Result<Self, Self::Error> {
        s.parse()
    }
}

impl From<TcuMode> for String {
    fn from(mode: TcuMode) -> Self {
        mode.to_string()
    }
}

/// What the TCU commands in one step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TcuOutput {
    /// Motor voltages `[clutch, select, shift]`, V, within +- the supply voltage.
    pub voltage_v: [f64; ACTUATORS],
    /// Ask the powertrain to ramp drive torque to zero (true from the start of
    /// ClutchDisengage until ClutchEngage completes, and while aborted).
    pub torque_cut: bool,
    /// Sequencer phase after this step.
    pub phase: ShiftPhase,
    /// Gear being shifted to, or the gear held when idle (0 = neutral).
    pub target_gear: i32,
    /// Reference positions `[clutch, select, shift]`, m.
    pub reference_m: [f64; ACTUATORS],
    /// Engine speed request, rad/s (0 = none; see
    /// [`crate::supervisor::SequencerOutput::engine_speed_request_rad_s`]).
    pub engine_speed_request_rad_s: f64,
}

impl TcuOutput {
    /// The output as the wire command `controller` sends: the control fields filled, the
    /// header's sequence, timing and identity fields left 0 for the sender. The in-process
    /// runner and the controller process build their commands here, so both apply the
    /// same command (the plant's non-finite-voltage rule included).
    pub fn to_command(&self, controller: ControllerKind) -> ActuatorCommand {
        ActuatorCommand {
            schema_version: ipc_types::SCHEMA_VERSION,
            controller_kind: controller as u8,
            torque_cut: u8::from(self.torque_cut),
            phase: self.phase.code(),
            voltage_v: self.voltage_v,
            reference_m: self.reference_m,
            target_gear: self.target_gear,
            engine_speed_request_rad_s: self.engine_speed_request_rad_s,
            ..ActuatorCommand::default()
        }
    }
}

/// What the TCU saw of the plant's safe state ([`ipc_types::FAULT_SAFE_STATE`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SafeStateStats {
    /// Steps whose sensors carried the safe-state flag (answered with 0 V, sequence held).
    pub ticks: u64,
    /// Times the flag appeared (a step with it after one without, or at the first step).
    pub entries: u64,
    /// Times the TCU resumed control after the flag cleared (controller reset, sequence
    /// continued).
    pub resumptions: u64,
}

/// Supervisory controller (schedule + sequencer) driving an actuator controller.
///
/// `C` is any [`Controller`]; `Box<dyn Controller>` works too. Time advances by `dt_s` per
/// [`Tcu::step`] (no clock is read); step `k` runs at TCU time `sum(dt)` of the steps
/// before it, starting at 0. See the [module docs](self) for how it reacts to the plant's
/// safe state.
pub struct Tcu<C: Controller> {
    controller: C,
    sequencer: Sequencer,
    schedule: ShiftSchedule,
    mode: TcuMode,
    log: ShiftLog,
    supply_voltage_v: f64,
    min_interval_s: f64,
    time_s: f64,
    last_shift_end_s: f64,
    forced_pending: bool,
    /// The next of a commanded list's shifts.
    next_commanded: usize,
    shift_requests_refused: u64,
    abort_recovery_s: f64,
    abort_recoveries: u64,
    return_to_last_gear: bool,
    returns_to_last_gear: u64,
    /// The shift under way is a return to the last gear (not returned from again).
    in_return_shift: bool,
    /// Gears whose engagement was blocked: bit `g` for gear `g` (Schedule mode skips them).
    blocked_gears: u32,
    in_safe_state: bool,
    safe_state_since_s: f64,
    safe_state: SafeStateStats,
    diagnosis: Diagnosis,
    /// The voltages of the last step (what the motors were given since).
    last_voltage_v: [f64; ACTUATORS],
}

impl<C: Controller> Tcu<C> {
    /// A TCU with `config`'s calibration, deciding shifts by `mode`, commanding `controller`.
    pub fn new(config: &CtrlConfig, mode: TcuMode, controller: C) -> Result<Self, ConfigError> {
        config.validate()?;
        let targets: Vec<i32> = match mode {
            TcuMode::ForcedShift { target_gear } => vec![target_gear],
            TcuMode::Commanded(list) => list.iter().map(|(_, gear)| gear).collect(),
            TcuMode::Schedule => Vec::new(),
        };
        if let Some(gear) = targets.iter().find(|&&g| config.lookup.gear(g).is_none()) {
            return Err(ConfigError::invalid(
                "mode.target_gear",
                format!("gear {gear} is not in lookup.gears"),
            ));
        }
        Ok(Self {
            controller,
            sequencer: Sequencer::new(config),
            schedule: ShiftSchedule::new(&config.schedule, config.lookup.top_gear()),
            mode,
            log: ShiftLog::with_capacity(config.sequencer.shift_log_capacity),
            supply_voltage_v: config.actuators.supply_voltage_v,
            min_interval_s: config.schedule.min_interval_s,
            time_s: 0.0,
            last_shift_end_s: f64::NEG_INFINITY,
            forced_pending: matches!(mode, TcuMode::ForcedShift { .. }),
            next_commanded: 0,
            shift_requests_refused: 0,
            abort_recovery_s: config.sequencer.abort_recovery_s,
            abort_recoveries: 0,
            return_to_last_gear: config.sequencer.return_to_last_gear,
            returns_to_last_gear: 0,
            in_return_shift: false,
            blocked_gears: 0,
            in_safe_state: false,
            safe_state_since_s: 0.0,
            safe_state: SafeStateStats::default(),
            diagnosis: Diagnosis::new(config),
            last_voltage_v: [0.0; ACTUATORS],
        })
    }

    /// The diagnosis: monitors, fault memory, the reaction in force.
    pub fn diagnosis(&self) -> &Diagnosis {
        &self.diagnosis
    }

    /// The decision mode.
    pub fn mode(&self) -> TcuMode {
        self.mode
    }

    /// TCU time, s (sum of the `dt_s` of all steps so far).
    pub fn time_s(&self) -> f64 {
        self.time_s
    }

    /// Current sequencer phase.
    pub fn phase(&self) -> ShiftPhase {
        self.sequencer.phase()
    }

    /// Gear the TCU believes engaged (the old gear during a shift).
    pub fn current_gear(&self) -> i32 {
        self.sequencer.current_gear()
    }

    /// Completed and aborted shifts.
    pub fn shift_log(&self) -> &ShiftLog {
        &self.log
    }

    /// Times the TCU left an aborted safe state by itself (`sequencer.abort_recovery_s`).
    pub fn abort_recoveries(&self) -> u64 {
        self.abort_recoveries
    }

    /// Times the TCU shifted back to the gear an aborted shift came from
    /// (`sequencer.return_to_last_gear`).
    pub fn returns_to_last_gear(&self) -> u64 {
        self.returns_to_last_gear
    }

    /// Whether `gear`'s engagement was blocked in this run (Schedule mode no longer
    /// chooses it).
    pub fn gear_blocked(&self, gear: i32) -> bool {
        gear_bit(gear).is_some_and(|bit| self.blocked_gears & bit != 0)
    }

    /// Whether the last step saw the plant's safe-state flag (sequence held, 0 V commanded).
    pub fn in_safe_state(&self) -> bool {
        self.in_safe_state
    }

    /// Safe-state ticks, entries and resumptions seen so far.
    pub fn safe_state_stats(&self) -> SafeStateStats {
        self.safe_state
    }

    /// Shift requests the sequencer refused (e.g. a forced target equal to the engaged gear).
    pub fn shift_requests_refused(&self) -> u64 {
        self.shift_requests_refused
    }

    /// The shifts for a report: every shift of the log, then the one still in progress (if
    /// any) closed at the TCU's time with `last_sensors`, the last measurements it stepped on.
    pub fn shift_reports(&self, last_sensors: &Sensors) -> Vec<ShiftReport> {
        let mut shifts: Vec<ShiftReport> =
            self.log.records().iter().map(ShiftReport::from).collect();
        shifts.extend(self.sequencer.unfinished_shift(last_sensors, self.time_s));
        shifts
    }

    /// The actuator controller.
    pub fn controller(&self) -> &C {
        &self.controller
    }

    /// The shift schedule (for its filtered pedal and lines).
    pub fn schedule(&self) -> &ShiftSchedule {
        &self.schedule
    }

    /// Request a shift now (manual command); refused while a shift runs or after an abort.
    pub fn request_shift(
        &mut self,
        to_gear: i32,
        sensors: &Sensors,
    ) -> Result<(), ShiftRequestError> {
        self.sequencer.start_shift(to_gear, sensors, self.time_s)
    }

    /// Leave the aborted safe state (see [`Sequencer::clear_abort`]); the schedule may then
    /// start a new shift. Returns false unless aborted.
    pub fn clear_abort(&mut self, sensors: &Sensors) -> bool {
        let cleared = self.sequencer.clear_abort(sensors);
        if cleared {
            self.last_shift_end_s = self.time_s;
        }
        cleared
    }

    /// Schedule mode: resume driving after an abort once the safe state has been held for
    /// `abort_recovery_s` and the sleeve reads neutral (no gear can be half engaged then).
    fn recover_from_abort(&mut self, sensors: &Sensors) {
        let due = self.abort_recovery_s > 0.0
            && self.diagnosis.reaction() < Reaction::Neutral
            && self.mode == TcuMode::Schedule
            && self.sequencer.phase() == ShiftPhase::Aborted
            && sensors.engaged_gear == 0
            && self.time_s - self.last_shift_end_s >= self.abort_recovery_s;
        if due && self.clear_abort(sensors) {
            self.abort_recoveries += 1;
        }
    }

    fn decide(&mut self, sensors: &Sensors) {
        if self.sequencer.phase() != ShiftPhase::Idle {
            return;
        }
        // Limp-home holds a gear; from neutral it may still engage one.
        let reaction = self.diagnosis.reaction();
        if reaction >= Reaction::Neutral
            || (reaction >= Reaction::LimpHome && self.sequencer.current_gear() != 0)
        {
            return;
        }
        let request = match self.mode {
            TcuMode::ForcedShift { target_gear } => {
                if !self.forced_pending {
                    return;
                }
                self.forced_pending = false;
                target_gear
            }
            TcuMode::Commanded(list) => {
                // A microsecond of slack: the TCU's time is a sum of control periods.
                match list.get(self.next_commanded) {
                    Some((at_s, gear)) if self.time_s + 1e-6 >= at_s => {
                        self.next_commanded += 1;
                        gear
                    }
                    _ => return,
                }
            }
            TcuMode::Schedule => {
                if self.time_s - self.last_shift_end_s < self.min_interval_s {
                    return;
                }
                let current = self.sequencer.current_gear();
                let wanted = self.schedule.desired_gear(
                    current,
                    sensors.vehicle_speed_mps,
                    self.schedule.pedal_filtered(),
                );
                match self.available_gear(wanted, current) {
                    Some(gear) if gear != current => gear,
                    _ => return,
                }
            }
        };
        if self
            .sequencer
            .start_shift(request, sensors, self.time_s)
            .is_err()
        {
            self.shift_requests_refused += 1;
        }
    }

    fn advance_time(&mut self, dt_s: f64) {
        if dt_s.is_finite() && dt_s > 0.0 {
            self.time_s += dt_s;
        }
    }

    /// A step while the plant is in its safe state: 0 V, sequence held.
    fn hold(&mut self, dt_s: f64) -> TcuOutput {
        if !self.in_safe_state {
            self.in_safe_state = true;
            self.safe_state_since_s = self.time_s;
            self.safe_state.entries += 1;
        }
        self.safe_state.ticks += 1;
        self.passive(dt_s)
    }

    /// A step without control: 0 V, sequence held (the plant's safe state, or the
    /// diagnosis's [`Reaction::SafeState`]).
    fn passive(&mut self, dt_s: f64) -> TcuOutput {
        let seq = self.sequencer.output();
        self.last_voltage_v = [0.0; ACTUATORS];
        self.advance_time(dt_s);
        TcuOutput {
            voltage_v: [0.0; ACTUATORS],
            torque_cut: seq.torque_cut,
            phase: seq.phase,
            target_gear: seq.target_gear,
            reference_m: seq.reference_m,
            // Unpowered: nothing to match.
            engine_speed_request_rad_s: 0.0,
        }
    }

    /// The first step after the safe state: forget the controller's state, continue the
    /// held sequence with its timers moved on by the outage.
    fn resume(&mut self, sensors: &Sensors) {
        self.in_safe_state = false;
        self.safe_state.resumptions += 1;
        let (since, now) = (self.safe_state_since_s, self.time_s);
        self.sequencer.resume(sensors, since, now);
        // The schedule's interval and abort-recovery timers count controlled time only.
        let held_s = now - since.max(self.last_shift_end_s);
        if held_s.is_finite() && held_s > 0.0 {
            self.last_shift_end_s += held_s;
        }
        self.controller.reset();
        self.diagnosis.restart();
    }

    /// What the TCU does when the diagnosis confirms a DTC asking for `reaction` (the
    /// reaction in force, the strongest so far, is applied by [`Tcu::decide`] and the
    /// abort recovery too).
    fn react(&mut self, reaction: Reaction, sensors: &Sensors) {
        let abort = match reaction {
            Reaction::Record | Reaction::Derate | Reaction::LimpHome => false,
            Reaction::AbortShift => self.sequencer.phase().is_shifting(),
            Reaction::Neutral | Reaction::SafeState => true,
        };
        if abort {
            // The sequencer is in its safe state afterwards: the recovery counts from here.
            self.sequencer
                .abort_for_diagnosis(sensors, self.time_s, &mut self.log);
            self.last_shift_end_s = self.time_s;
        }
    }

    /// What the diagnosis judges this step by, `phase` being the sequencer's phase it is
    /// judged in.
    fn observation<'a>(&self, sensors: &'a Sensors, phase: ShiftPhase) -> Observation<'a> {
        Observation {
            sensors,
            commanded_voltage_v: self.last_voltage_v,
            phase,
            tcu_gear: self.sequencer.current_gear(),
            now_s: self.time_s,
        }
    }

    /// The gear to shift to for the schedule's `wanted` one, leaving blocked gears out: in
    /// a gear the TCU holds it; from neutral the nearest other gear, the lower first.
    fn available_gear(&self, wanted: i32, current: i32) -> Option<i32> {
        if !self.gear_blocked(wanted) {
            return Some(wanted);
        }
        if current != 0 {
            return Some(current);
        }
        let top = self.schedule.top_gear();
        (1..top)
            .flat_map(|d| [wanted - d, wanted + d])
            .find(|&g| (1..=top).contains(&g) && !self.gear_blocked(g))
    }

    /// A shift just aborted because its new gear would not engage: back to the gear it
    /// came from, unless that is off (`sequencer.return_to_last_gear`), the shift was a
    /// return itself, it came from neutral, or the diagnosis asks for neutral or more.
    fn return_to_last_gear(&mut self, sensors: &Sensors) {
        let was_return = std::mem::take(&mut self.in_return_shift);
        let Some(&record) = self.log.last() else {
            return;
        };
        let ShiftOutcome::Aborted { phase, reason } = record.outcome else {
            return;
        };
        if self.return_to_last_gear
            && reason == AbortReason::EngagementBlocked
            && let Some(bit) = gear_bit(record.to_gear)
        {
            self.blocked_gears |= bit;
        }
        let would_not_engage = reason == AbortReason::EngagementBlocked
            || (reason == AbortReason::Timeout
                && matches!(phase, ShiftPhase::Select | ShiftPhase::ShiftIn));
        if !self.return_to_last_gear
            || was_return
            || !would_not_engage
            || record.from_gear == 0
            || self.diagnosis.reaction() >= Reaction::Neutral
        {
            return;
        }
        if self
            .sequencer
            .start_return_shift(record.from_gear, sensors, self.time_s)
            .is_ok()
        {
            self.returns_to_last_gear += 1;
            self.in_return_shift = true;
        }
    }

    /// Runs the diagnosis on this step's measurements and reacts to what it confirms; tells
    /// the controller the share of its commands the motors get (derating).
    fn diagnose(&mut self, sensors: &Sensors) {
        let observation = self.observation(sensors, self.sequencer.phase());
        if let Some(reaction) = self.diagnosis.update(&observation) {
            self.react(reaction, sensors);
        }
        self.controller
            .set_output_scale(self.diagnosis.output_scale());
    }

    /// A shift the sequencer has just aborted, judged by the diagnosis.
    fn diagnose_abort(&mut self, sensors: &Sensors, phase: ShiftPhase) {
        let Some(ShiftOutcome::Aborted { reason, .. }) = self.log.last_outcome() else {
            return;
        };
        let observation = self.observation(sensors, phase);
        if let Some(reaction) = self.diagnosis.record_abort(reason, &observation) {
            self.react(reaction, sensors);
        }
    }

    /// One TCU step: shift decision, sequencer, actuator controller. `dt_s` is the control
    /// period (also the time by which the TCU clock advances). While `sensors` carry
    /// [`ipc_types::FAULT_SAFE_STATE`] the step commands 0 V and holds the sequence (see the
    /// [module docs](self)).
    pub fn step(&mut self, sensors: &Sensors, dt_s: f64) -> TcuOutput {
        if !self.sequencer.is_initialized() {
            self.sequencer.initialize(sensors);
        }
        self.schedule.update_pedal(sensors.accel_pedal, dt_s);
        if sensors.fault_flags & FAULT_SAFE_STATE != 0 {
            return self.hold(dt_s);
        }
        if self.in_safe_state {
            self.resume(sensors);
        }
        self.diagnose(sensors);
        if self.diagnosis.reaction() == Reaction::SafeState {
            return self.passive(dt_s);
        }
        self.recover_from_abort(sensors);
        self.decide(sensors);
        let before = self.log.completed() + self.log.aborted();
        let aborted_before = self.log.aborted();
        let phase_before = self.sequencer.phase();
        let seq = self.sequencer.step(sensors, self.time_s, &mut self.log);
        let finished = self.log.completed() + self.log.aborted() != before;
        if finished {
            self.last_shift_end_s = self.time_s;
        }
        if self.log.aborted() != aborted_before {
            self.diagnose_abort(sensors, phase_before);
            self.return_to_last_gear(sensors);
        } else if finished {
            self.in_return_shift = false;
        }
        let raw = self.controller.update(&ControlInput {
            sensors,
            reference_m: seq.reference_m,
            target_gear: seq.synchronizer_gear,
            dt_s,
        });
        let limit = self.supply_voltage_v;
        let scale = self.diagnosis.output_scale();
        let voltage_v = raw.map(|v| {
            if v.is_finite() {
                (scale * v).clamp(-limit, limit)
            } else {
                0.0
            }
        });
        self.last_voltage_v = voltage_v;
        self.advance_time(dt_s);
        TcuOutput {
            voltage_v,
            torque_cut: seq.torque_cut,
            phase: seq.phase,
            target_gear: seq.target_gear,
            reference_m: seq.reference_m,
            engine_speed_request_rad_s: seq.engine_speed_request_rad_s,
        }
    }
}

/// Gear `gear`'s bit in a set of gears (`None` for a negative or too large one).
fn gear_bit(gear: i32) -> Option<u32> {
    u32::try_from(gear).ok().and_then(|g| 1u32.checked_shl(g))
}

#[cfg(test)]
mod tests {
    use super::{CommandedShifts, TcuMode};

    #[test]
    fn the_mode_is_written_and_read_by_its_name() {
        for (mode, text) in [
            (TcuMode::Schedule, "schedule"),
            (TcuMode::ForcedShift { target_gear: 2 }, "forced-shift:2"),
            (TcuMode::ForcedShift { target_gear: 0 }, "forced-shift:0"),
            (
                TcuMode::Commanded(CommandedShifts::new(&[(0.0, 2), (2.5, 3)]).unwrap()),
                "shifts:2@0,3@2.5",
            ),
        ] {
            assert_eq!(mode.to_string(), text);
            assert_eq!(text.parse::<TcuMode>(), Ok(mode));
            let json = serde_json::to_string(&mode).unwrap();
            assert_eq!(json, format!("\"{text}\""));
            assert_eq!(serde_json::from_str::<TcuMode>(&json).unwrap(), mode);
        }
        for bad in [
            "",
            "forced-shift:",
            "forced-shift:two",
            "shift:2",
            "Schedule",
            "shifts:",
            "shifts:2",
            "shifts:2@1,3@1",
            "shifts:2@0.0005",
            "shifts:2@-1",
        ] {
            let e = bad.parse::<TcuMode>().unwrap_err().to_string();
            assert!(e.contains("forced-shift:<gear>"), "{bad}: {e}");
        }
    }
}
