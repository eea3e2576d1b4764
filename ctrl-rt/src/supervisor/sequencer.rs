//! The gear-shift sequencer of section 2.2.

use ipc_types::{ACTUATORS, CLUTCH, SELECT, SHIFT, Sensors};
use thiserror::Error;

use super::log::{AbortReason, PhaseRecord, ShiftLog, ShiftOutcome, ShiftRecord};
use super::profiles::{ApproachProfile, EngageSlipControl};
use super::report::ShiftReport;
use crate::config::{
    ApproachConfig, CtrlConfig, EngageConfig, GearPosition, OverlapConfig, PhaseTimeouts,
    ResyncConfig, ToleranceConfig,
};
use ipc_types::{SHIFT_SEQUENCE, ShiftPhase};

/// A shift request was refused.
#[derive(Clone, Copy, Debug, Error, PartialEq, Eq)]
pub enum ShiftRequestError {
    /// A shift is already running.
    #[error("a shift is already running")]
    Busy,
    /// The sequencer is in the aborted safe state; clear the abort first.
    #[error("the sequencer is aborted; clear the abort first")]
    Aborted,
    /// The requested gear is not in the lookup table.
    #[error("gear {0} is not in the lookup table")]
    UnknownGear(i32),
    /// The requested gear is the gear already engaged.
    #[error("gear {0} is already engaged")]
    AlreadyInGear(i32),
}

/// What the sequencer asks for in one step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SequencerOutput {
    /// Current phase (after this step's transitions).
    pub phase: ShiftPhase,
    /// Reference positions `[clutch, select, shift]`, m.
    pub reference_m: [f64; ACTUATORS],
    /// Ask the powertrain to cut drive torque.
    pub torque_cut: bool,
    /// Gear being shifted to, or the gear held when idle (0 = neutral).
    pub target_gear: i32,
    /// Gear whose synchronizer the shift actuator works on (old gear while shifting out,
    /// new gear while shifting in, else 0), for [`crate::ControlInput::target_gear`].
    pub synchronizer_gear: i32,
    /// Clutch input speed the powertrain is asked to hold, rad/s (0 = no request): the
    /// new gear's input speed `ratio * w_os` from ShiftOut until the clutch has locked.
    pub engine_speed_request_rad_s: f64,
}

/// The shift in progress.
#[derive(Clone, Copy, Debug)]
struct ActiveShift {
    record: ShiftRecord,
    phase_start_s: f64,
    condition_since_s: Option<f64>,
    from_select_m: f64,
    from_shift_m: f64,
    to: GearPosition,
    /// ShiftIn's approach to the blocker ring and the shift reference it gives, m.
    approach: ApproachProfile,
    approach_reference_m: f64,
    /// When the TCU last saw the new gear synchronized but not engaged (ShiftIn), s.
    synchronized_since_s: Option<f64>,
    /// ClutchEngage's slip control and the clutch reference it gives, m.
    engage: EngageSlipControl,
    engage_reference_m: f64,
}

/// Gear-shift sequencer: phases ClutchDisengage -> ShiftOut -> Select -> ShiftIn ->
/// ClutchEngage, references from the lookup table.
///
/// A phase ends when its primary actuator is within the position tolerance of its
/// reference, moving slower than the speed tolerance, for `settle_time_s` (ShiftOut also
/// needs the sensed gear to be neutral, ShiftIn the target gear). ClutchEngage ends when the
/// clutch has been locked for `engage.lock_time_s` (the slip controller,
/// [`EngageSlipControl`]), wherever the actuator is. With `overlap.enabled` the other phases
/// hand over earlier, as soon as the next one can safely start ([`OverlapConfig`]). Several
/// phases can end in one step when their conditions already hold (e.g. Select when both
/// gears share a gate).
///
/// Inside ShiftIn the shift reference follows the approach profile ([`ApproachProfile`]);
/// from ShiftOut until the clutch has locked the sequencer asks for the new gear's input
/// speed ([`SequencerOutput::engine_speed_request_rad_s`]).
///
/// On a timeout (or non-finite sensor values) the shift is aborted and recorded, and the
/// sequencer holds the **safe state** until [`Sequencer::clear_abort`]: clutch reference
/// open (the gearbox then carries no torque whatever the sleeves do; a normally-open clutch
/// also goes there unpowered, a normally-closed one closes unpowered, which the neutral
/// sleeve then makes harmless), shift sleeve reference neutral (no gear can be
/// half-engaged under load; every gear is reachable from there), selector held where it was
/// (moving it with the sleeve off neutral would only fight the interlock), torque cut kept.
#[derive(Clone, Debug)]
pub struct Sequencer {
    gears: Vec<GearPosition>,
    clutch_engaged_m: f64,
    clutch_disengaged_m: f64,
    shift_neutral_m: f64,
    tolerance: ToleranceConfig,
    mechanism_m_per_rad: [f64; ACTUATORS],
    settle_time_s: f64,
    timeout: PhaseTimeouts,
    approach: ApproachConfig,
    resync: ResyncConfig,
    engage: EngageConfig,
    overlap: OverlapConfig,
    engine_speed_matching: bool,
    phase: ShiftPhase,
    current_gear: i32,
    hold_select_m: f64,
    active: Option<ActiveShift>,
    initialized: bool,
    last_step_s: Option<f64>,
    engine_speed_request_rad_s: f64,
}

fn all_finite(values: &[f64]) -> bool {
    values.iter().all(|v| v.is_finite())
}

impl Sequencer {
    /// A sequencer with the lookup table, tolerances and timeouts of `config` (assumed
    /// validated). It takes the engaged gear and selector position from the first sensors.
    pub fn new(config: &CtrlConfig) -> Self {
        Self {
            gears: config.lookup.gears.clone(),
            clutch_engaged_m: config.lookup.clutch_engaged_m,
            clutch_disengaged_m: config.lookup.clutch_disengaged_m,
            shift_neutral_m: config.lookup.shift_neutral_m,
            tolerance: config.sequencer.tolerance,
            mechanism_m_per_rad: config.actuators.motors().map(|m| m.mechanism_m_per_rad),
            settle_time_s: config.sequencer.settle_time_s,
            timeout: config.sequencer.timeout,
            approach: config.sequencer.approach,
            resync: config.sequencer.resync,
            engage: config.sequencer.engage,
            overlap: config.sequencer.overlap,
            engine_speed_matching: config.sequencer.engine_speed_matching,
            phase: ShiftPhase::Idle,
            current_gear: 0,
            hold_select_m: 0.0,
            active: None,
            initialized: false,
            last_step_s: None,
            engine_speed_request_rad_s: 0.0,
        }
    }

    /// Current phase.
    pub fn phase(&self) -> ShiftPhase {
        self.phase
    }

    /// Gear the sequencer believes engaged (0 = neutral); during a shift, the old gear.
    pub fn current_gear(&self) -> i32 {
        self.current_gear
    }

    /// Gear being shifted to (the current gear when idle).
    pub fn target_gear(&self) -> i32 {
        self.active.map_or(self.current_gear, |a| a.to.gear)
    }

    /// True once the first sensors have been seen.
    pub fn is_initialized(&self) -> bool {
        self.initialized
    }

    /// Take the engaged gear and the selector position from the sensors (done by the first
    /// [`Sequencer::step`] if not called before).
    pub fn initialize(&mut self, sensors: &Sensors) {
        self.current_gear = if self.gear(sensors.engaged_gear).is_some() {
            sensors.engaged_gear
        } else {
            0
        };
        let select = sensors.position_m[SELECT];
        self.hold_select_m = if select.is_finite() { select } else { 0.0 };
        self.initialized = true;
    }

    fn gear(&self, gear: i32) -> Option<GearPosition> {
        self.gears.iter().copied().find(|g| g.gear == gear)
    }

    fn timeout_s(&self, phase: ShiftPhase) -> f64 {
        match phase {
            ShiftPhase::ClutchDisengage => self.timeout.clutch_disengage_s,
            ShiftPhase::ShiftOut => self.timeout.shift_out_s,
            ShiftPhase::Select => self.timeout.select_s,
            ShiftPhase::ShiftIn => self.timeout.shift_in_s,
            ShiftPhase::ClutchEngage => self.timeout.clutch_engage_s,
            ShiftPhase::Idle | ShiftPhase::Aborted => f64::INFINITY,
        }
    }

    /// Start a shift to `to_gear` at TCU time `now_s`.
    pub fn start_shift(
        &mut self,
        to_gear: i32,
        sensors: &Sensors,
        now_s: f64,
    ) -> Result<(), ShiftRequestError> {
        if !self.initialized {
            self.initialize(sensors);
        }
        match self.phase {
            ShiftPhase::Idle => {}
            ShiftPhase::Aborted => return Err(ShiftRequestError::Aborted),
            _ => return Err(ShiftRequestError::Busy),
        }
        let to = self
            .gear(to_gear)
            .ok_or(ShiftRequestError::UnknownGear(to_gear))?;
        if to_gear == self.current_gear {
            return Err(ShiftRequestError::AlreadyInGear(to_gear));
        }
        let (from_select_m, from_shift_m) = match self.gear(self.current_gear) {
            Some(from) => (from.select_m, from.shift_m),
            None => (self.hold_select_m, self.shift_neutral_m),
        };
        let mut phases = [None; SHIFT_SEQUENCE.len()];
        if let Some(first) = phases.first_mut() {
            *first = Some(PhaseRecord {
                phase: ShiftPhase::ClutchDisengage,
                start_s: now_s,
                end_s: now_s,
                start_position_m: sensors.position_m[CLUTCH],
                end_position_m: sensors.position_m[CLUTCH],
            });
        }
        self.active = Some(ActiveShift {
            record: ShiftRecord {
                from_gear: self.current_gear,
                to_gear,
                start_s: now_s,
                end_s: now_s,
                outcome: ShiftOutcome::Completed,
                phases,
                resynchronizations: 0,
                return_to_last_gear: false,
            },
            phase_start_s: now_s,
            condition_since_s: None,
            from_select_m,
            from_shift_m,
            to,
            approach: ApproachProfile::new(&self.approach),
            approach_reference_m: to.shift_m,
            synchronized_since_s: None,
            engage: EngageSlipControl::new(&self.engage, self.clutch_engaged_m),
            engage_reference_m: self.engage.kiss_point_m,
        });
        self.phase = ShiftPhase::ClutchDisengage;
        Ok(())
    }

    /// Leave the aborted safe state: back to `Idle`, taking the engaged gear and the
    /// selector position from `sensors`. Returns false (and does nothing) unless aborted.
    pub fn clear_abort(&mut self, sensors: &Sensors) -> bool {
        if self.phase != ShiftPhase::Aborted {
            return false;
        }
        self.initialize(sensors);
        self.phase = ShiftPhase::Idle;
        true
    }

    /// From the aborted safe state, start the shift back to `gear`, the one the aborted
    /// shift came from (its record says so): the abort is cleared first, taking the
    /// engaged gear and the selector from `sensors`. Fails as [`Self::start_shift`] does
    /// (and stays aborted), and with [`ShiftRequestError::Busy`] unless aborted.
    pub fn start_return_shift(
        &mut self,
        gear: i32,
        sensors: &Sensors,
        now_s: f64,
    ) -> Result<(), ShiftRequestError> {
        if !self.clear_abort(sensors) {
            return Err(ShiftRequestError::Busy);
        }
        if let Err(e) = self.start_shift(gear, sensors, now_s) {
            self.current_gear = 0;
            self.phase = ShiftPhase::Aborted;
            return Err(e);
        }
        if let Some(a) = self.active.as_mut() {
            a.record.return_to_last_gear = true;
        }
        Ok(())
    }

    fn references(&self) -> [f64; ACTUATORS] {
        let idle_reference = || match self.gear(self.current_gear) {
            Some(g) => [self.clutch_engaged_m, g.select_m, g.shift_m],
            None => [
                self.clutch_engaged_m,
                self.hold_select_m,
                self.shift_neutral_m,
            ],
        };
        let Some(a) = self.active else {
            return match self.phase {
                ShiftPhase::Aborted => [
                    self.clutch_disengaged_m,
                    self.hold_select_m,
                    self.shift_neutral_m,
                ],
                _ => idle_reference(),
            };
        };
        let open = self.clutch_disengaged_m;
        match self.phase {
            ShiftPhase::ClutchDisengage => [open, a.from_select_m, a.from_shift_m],
            ShiftPhase::ShiftOut => [open, a.from_select_m, self.shift_neutral_m],
            ShiftPhase::Select => [open, a.to.select_m, self.shift_neutral_m],
            ShiftPhase::ShiftIn => [open, a.to.select_m, a.approach_reference_m],
            ShiftPhase::ClutchEngage => [a.engage_reference_m, a.to.select_m, a.to.shift_m],
            ShiftPhase::Idle | ShiftPhase::Aborted => idle_reference(),
        }
    }

    fn end_condition(&self, sensors: &Sensors, reference_m: &[f64; ACTUATORS]) -> bool {
        if self.phase == ShiftPhase::ClutchEngage {
            // Ends when the clutch is locked, wherever the actuator is.
            return self.active.is_some_and(|a| a.engage.locked());
        }
        if self.overlap.enabled
            && let Some(a) = self.active.as_ref()
        {
            let o = &self.overlap;
            return match self.phase {
                ShiftPhase::ClutchDisengage => {
                    sensors.position_m[CLUTCH] <= self.engage.kiss_point_m - o.clutch_below_kiss_m
                }
                ShiftPhase::ShiftOut => {
                    sensors.engaged_gear == 0
                        && (sensors.position_m[SHIFT] - self.shift_neutral_m).abs()
                            <= o.neutral_window_m
                }
                ShiftPhase::Select => {
                    (sensors.position_m[SELECT] - a.to.select_m).abs() <= o.gate_window_m
                }
                ShiftPhase::ShiftIn => sensors.engaged_gear == a.to.gear,
                _ => false,
            };
        }
        let Some(actuator) = self.phase.primary_actuator() else {
            return false;
        };
        let (Some(&x), Some(&w), Some(&r), Some(&tol), Some(&k_mech)) = (
            sensors.position_m.get(actuator),
            sensors.motor_speed_rad_s.get(actuator),
            reference_m.get(actuator),
            self.tolerance.position_m().get(actuator),
            self.mechanism_m_per_rad.get(actuator),
        ) else {
            return false;
        };
        let in_position =
            (x - r).abs() <= tol && (w * k_mech).abs() <= self.tolerance.speed_m_per_s;
        let gear_ok = match self.phase {
            ShiftPhase::ShiftOut => sensors.engaged_gear == 0,
            ShiftPhase::ShiftIn => self
                .active
                .is_some_and(|a| sensors.engaged_gear == a.to.gear),
            _ => true,
        };
        in_position && gear_ok
    }

    fn primary_position(&self, sensors: &Sensors) -> f64 {
        self.phase
            .primary_actuator()
            .and_then(|i| sensors.position_m.get(i).copied())
            .unwrap_or(f64::NAN)
    }

    fn close_phase(&mut self, sensors: &Sensors, now_s: f64) {
        let end_position = self.primary_position(sensors);
        let index = self.phase.sequence_index();
        if let (Some(a), Some(i)) = (self.active.as_mut(), index)
            && let Some(Some(record)) = a.record.phases.get_mut(i)
        {
            record.end_s = now_s;
            record.end_position_m = end_position;
        }
    }

    fn open_phase(&mut self, phase: ShiftPhase, sensors: &Sensors, now_s: f64) {
        self.phase = phase;
        let start_position = self.primary_position(sensors);
        if let (Some(a), Some(i)) = (self.active.as_mut(), phase.sequence_index()) {
            a.phase_start_s = now_s;
            a.condition_since_s = None;
            match phase {
                ShiftPhase::ShiftIn => {
                    a.approach = ApproachProfile::new(&self.approach);
                    a.synchronized_since_s = None;
                    let travel = self.approach.ring_contact_m - self.approach.start_before_ring_m;
                    a.approach_reference_m = a.to.shift_m.signum() * travel.min(a.to.shift_m.abs());
                }
                ShiftPhase::ClutchEngage => {
                    a.engage = EngageSlipControl::new(&self.engage, self.clutch_engaged_m);
                    a.engage_reference_m = self.engage.kiss_point_m;
                }
                _ => {}
            }
            if let Some(slot) = a.record.phases.get_mut(i) {
                *slot = Some(PhaseRecord {
                    phase,
                    start_s: now_s,
                    end_s: now_s,
                    start_position_m: start_position,
                    end_position_m: start_position,
                });
            }
        }
    }

    fn finish(&mut self, outcome: ShiftOutcome, sensors: &Sensors, now_s: f64, log: &mut ShiftLog) {
        self.close_phase(sensors, now_s);
        if let Some(mut a) = self.active.take() {
            a.record.end_s = now_s;
            a.record.outcome = outcome;
            log.push(a.record);
            match outcome {
                ShiftOutcome::Completed => {
                    self.current_gear = a.to.gear;
                    self.hold_select_m = a.to.select_m;
                    self.phase = ShiftPhase::Idle;
                }
                ShiftOutcome::Aborted { .. } => {
                    let select = sensors.position_m[SELECT];
                    self.hold_select_m = if select.is_finite() {
                        select
                    } else {
                        a.to.select_m
                    };
                    self.current_gear = 0;
                    self.phase = ShiftPhase::Aborted;
                }
            }
        }
    }

    fn abort(&mut self, reason: AbortReason, sensors: &Sensors, now_s: f64, log: &mut ShiftLog) {
        let outcome = ShiftOutcome::Aborted {
            phase: self.phase,
            reason,
        };
        self.finish(outcome, sensors, now_s, log);
    }

    /// Go to the aborted safe state for the diagnosis (clutch open, sleeve to neutral,
    /// selector held): a running shift is aborted and logged ([`AbortReason::Diagnosis`]);
    /// from idle the sequencer enters the safe state without a shift record (a gear that
    /// cannot be held). Nothing happens when already aborted.
    pub fn abort_for_diagnosis(&mut self, sensors: &Sensors, now_s: f64, log: &mut ShiftLog) {
        if self.phase.is_shifting() {
            self.abort(AbortReason::Diagnosis, sensors, now_s, log);
        } else if self.phase == ShiftPhase::Idle {
            if let Some(gear) = self.gear(self.current_gear) {
                self.hold_select_m = gear.select_m;
            }
            self.current_gear = 0;
            self.phase = ShiftPhase::Aborted;
        }
    }

    /// The shift in progress, if any, closed at `now_s` with the measurements `sensors` (the
    /// last ones the sequencer saw): for a report at the end of a run.
    pub fn unfinished_shift(&self, sensors: &Sensors, now_s: f64) -> Option<ShiftReport> {
        let active = self.active.as_ref()?;
        let mut record = active.record;
        if let Some(i) = self.phase.sequence_index()
            && let Some(Some(phase)) = record.phases.get_mut(i)
        {
            phase.end_s = now_s;
            phase.end_position_m = self.primary_position(sensors);
        }
        record.end_s = now_s;
        Some(ShiftReport::unfinished(&record, self.phase))
    }

    /// One sequencer step at TCU time `now_s`: phase transitions, then the references of
    /// the (new) phase. Finished shifts go to `log`.
    pub fn step(&mut self, sensors: &Sensors, now_s: f64, log: &mut ShiftLog) -> SequencerOutput {
        if !self.initialized {
            self.initialize(sensors);
        }
        if self.phase.is_shifting() {
            let finite = all_finite(&sensors.position_m) && all_finite(&sensors.motor_speed_rad_s);
            if !finite {
                self.abort(AbortReason::InvalidSensors, sensors, now_s, log);
            }
        }
        let dt_s = self.last_step_s.map_or(0.0, |last| now_s - last);
        self.last_step_s = Some(now_s);
        self.update_profiles(sensors, dt_s);
        self.check_engagement(sensors, now_s, log);
        // Bounded: at most one pass per phase of the sequence.
        for _ in 0..SHIFT_SEQUENCE.len() {
            if !self.phase.is_shifting() {
                break;
            }
            let reference = self.references();
            let Some(phase_start) = self.active.map(|a| a.phase_start_s) else {
                break;
            };
            let holds = self.end_condition(sensors, &reference);
            let settled = match self.active.as_mut() {
                Some(a) if holds => {
                    let since = *a.condition_since_s.get_or_insert(now_s);
                    now_s - since >= self.settle_time_s
                }
                Some(a) => {
                    a.condition_since_s = None;
                    false
                }
                None => false,
            };
            if settled {
                let next = self
                    .phase
                    .sequence_index()
                    .and_then(|i| SHIFT_SEQUENCE.get(i + 1));
                match next {
                    Some(&next) => {
                        self.close_phase(sensors, now_s);
                        self.open_phase(next, sensors, now_s);
                    }
                    None => {
                        self.finish(ShiftOutcome::Completed, sensors, now_s, log);
                        break;
                    }
                }
            } else {
                if now_s - phase_start >= self.timeout_s(self.phase) {
                    self.abort(AbortReason::Timeout, sensors, now_s, log);
                }
                break;
            }
        }
        self.engine_speed_request_rad_s = self.speed_request(sensors);
        self.output()
    }

    /// ShiftIn: a new gear the TCU has seen synchronized that is still not engaged
    /// `resync.blocked_time_s` later is blocked (drag rebuilt the slip before the dogs,
    /// which ratchet or stall the sleeve): re-synchronize, at most `resync.max_attempts`
    /// times in a shift, then abort ([`AbortReason::EngagementBlocked`]).
    fn check_engagement(&mut self, sensors: &Sensors, now_s: f64, log: &mut ShiftLog) {
        if self.phase != ShiftPhase::ShiftIn {
            return;
        }
        let r = self.resync;
        let Some(a) = self.active.as_mut() else {
            return;
        };
        let lost = a.approach.synchronization_lost(r.lost_slip_rad_s);
        if !lost {
            if !a.approach.synchronized() || sensors.engaged_gear == a.to.gear {
                a.synchronized_since_s = None;
                return;
            }
            let since = *a.synchronized_since_s.get_or_insert(now_s);
            if now_s - since < r.blocked_time_s {
                return;
            }
        }
        if a.record.resynchronizations < r.max_attempts {
            a.record.resynchronizations += 1;
            a.synchronized_since_s = None;
            a.approach.resynchronize(r.retract_below_ring_m);
        } else {
            self.abort(AbortReason::EngagementBlocked, sensors, now_s, log);
        }
    }

    /// Steps the reference profile of the running phase (ShiftIn's approach, ClutchEngage's
    /// slip control) by `dt_s` with the measurements.
    fn update_profiles(&mut self, sensors: &Sensors, dt_s: f64) {
        let phase = self.phase;
        let Some(a) = self.active.as_mut() else {
            return;
        };
        match phase {
            ShiftPhase::ShiftIn => {
                let side = a.to.shift_m.signum();
                let measured = side * sensors.position_m[SHIFT];
                let slip =
                    sensors.input_shaft_speed_rad_s / a.to.ratio - sensors.output_shaft_speed_rad_s;
                let travel = a.approach.step(measured, slip, dt_s, a.to.shift_m.abs());
                a.approach_reference_m = side * travel;
            }
            ShiftPhase::ClutchEngage => {
                let slip = sensors.engine_speed_rad_s - sensors.input_shaft_speed_rad_s;
                a.engage_reference_m = a.engage.step(sensors.position_m[CLUTCH], slip, dt_s);
            }
            _ => {}
        }
    }

    /// The new gear's input speed from ShiftOut until the clutch has locked (the end of
    /// ClutchEngage), rad/s; 0 otherwise.
    ///
    /// Through the slip phase too: the engine's speed loop then follows the driveline's
    /// acceleration with its own torque, so the clutch locks without having to pick up the
    /// engine side's inertia torque `J_e dw/dt` (on a coasting 2->1 that step is ~0.2 m/s^2
    /// at the wheels, 11-12 m/s^3 over a 20 ms slip). The slip controller and the speed
    /// loop both drive the slip to zero.
    fn speed_request(&self, sensors: &Sensors) -> f64 {
        let Some(a) = self.active.as_ref() else {
            return 0.0;
        };
        let matching_phase = matches!(
            self.phase,
            ShiftPhase::ShiftOut
                | ShiftPhase::Select
                | ShiftPhase::ShiftIn
                | ShiftPhase::ClutchEngage
        );
        let target = a.to.ratio * sensors.output_shaft_speed_rad_s;
        // Below 1 rad/s (standstill) there is nothing to match.
        if self.engine_speed_matching && matching_phase && target.is_finite() && target >= 1.0 {
            target
        } else {
            0.0
        }
    }

    /// What the sequencer asks for in its present phase, without evaluating transitions or
    /// timeouts (what [`Sequencer::step`] returns after its transitions). The TCU uses it
    /// to hold the sequence while the plant is in its safe state.
    pub fn output(&self) -> SequencerOutput {
        let synchronizer_gear = match (self.phase, self.active) {
            (ShiftPhase::ShiftOut, Some(a)) => a.record.from_gear,
            (ShiftPhase::ShiftIn, Some(a)) => a.to.gear,
            _ => 0,
        };
        SequencerOutput {
            phase: self.phase,
            reference_m: self.references(),
            torque_cut: self.phase != ShiftPhase::Idle,
            target_gear: self.target_gear(),
            synchronizer_gear,
            engine_speed_request_rad_s: if self.phase.is_shifting() {
                self.engine_speed_request_rad_s
            } else {
                0.0
            },
        }
    }

    /// Continue at TCU time `now_s` after the sequence was held since `held_from_s` while
    /// the actuators were unpowered (the plant's safe state), without stepping in between.
    ///
    /// - The running phase keeps its place in the sequence, but its timeout clock is moved
    ///   on by the time it was held (`now_s - max(held_from_s, phase start)`): only time
    ///   under control counts against a phase, so an outage never aborts a shift by itself
    ///   (a phase that still cannot finish once control is back times out as usual). The
    ///   phase record keeps its real start, so its duration in the shift log includes the
    ///   outage.
    /// - The settle timer of the end condition restarts: the condition must hold again
    ///   under control before the phase ends.
    /// - A selector reference that holds a measured position (aborted safe state, or idle
    ///   without a known gear) is re-taken from `sensors`: the selector may have drifted
    ///   while unpowered, and moving it back would gain nothing. References from the
    ///   lookup table stay as they are (they are where the gear and clutch must be).
    pub fn resume(&mut self, sensors: &Sensors, held_from_s: f64, now_s: f64) {
        if let Some(a) = self.active.as_mut() {
            let held_s = now_s - held_from_s.max(a.phase_start_s);
            if held_s.is_finite() && held_s > 0.0 {
                a.phase_start_s += held_s;
            }
            a.condition_since_s = None;
        }
        let holds_measured_select = match self.phase {
            ShiftPhase::Aborted => true,
            ShiftPhase::Idle => self.gear(self.current_gear).is_none(),
            _ => false,
        };
        let select = sensors.position_m[SELECT];
        if holds_measured_select && select.is_finite() {
            self.hold_select_m = select;
        }
    }
}
