//! One closed-loop tick, in one place: the plant process ([`crate::node`]) and the
//! in-process runner (`amt-hil`) both step the loop through [`ClosedLoop`], so the order of
//! operations that makes their trajectories byte-identical is written once:
//!
//! 1. the controller sees the plant's state at tick `k` ([`ClosedLoop::sensors`]) and, on
//!    a control tick ([`ClosedLoop::control_due`]), answers with a new [`Actuation`] (held
//!    in between);
//! 2. the row for tick `k` is logged: the state at `k` beside the actuation applied over the
//!    tick;
//! 3. the plant integrates over the tick with that actuation ([`ClosedLoop::advance`]);
//! 4. the shift-quality monitor takes the plant's state after the tick with the phase and
//!    references applied over it ([`ClosedLoop::quality_report`]): every run mode measures
//!    shift quality on the same truth, tick by tick, not on the (decimated) logged rows;
//! 5. the scenario's timeline ([`crate::timeline`]) is evaluated on that state and phase:
//!    what fires acts from the next tick on, a lost command included
//!    ([`ClosedLoop::command_lost`]).
//!
//! [`ClosedLoop::advance_guarded`] puts the plant process's safety logic around step 3 (the
//! safe state's actuation applied, its flags logged), for every caller alike.
//!
//! Plain Rust: no I/O, no clock; the caller decides what the controller is (a TCU in the
//! same thread, or a process across iceoryx2) and where rows go.

use hil_rt::TrajectoryRow;
use hil_rt::safety::SafetyMonitor;
use ipc_types::{ACTUATORS, ActuatorCommand, Sensors, ShiftPhase};

use crate::quality::{QualitySample, ShiftQualityMonitor, ShiftQualityReport};
use crate::safe_state::SafeState;
use crate::timeline::{EventRecord, FAULT_INJECTED, Timeline};
use crate::{Plant, PlantInputs, PlantState, SyncPhase};

/// What the plant applies over a tick and logs beside its state.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Actuation {
    /// Motor voltages `[clutch, select, shift]`, V.
    pub voltage_v: [f64; ACTUATORS],
    /// Drive torque cut requested by the TCU.
    pub torque_cut: bool,
    /// Engine speed request of the TCU, rad/s (0 = none; see
    /// [`ipc_types::ActuatorCommand::engine_speed_request_rad_s`]).
    pub engine_speed_request_rad_s: f64,
    /// Reference positions the controller tracked, m (logged only).
    pub reference_m: [f64; ACTUATORS],
    /// The gear the TCU is shifting to, 0 when none (logged only).
    pub target_gear: i32,
    /// The shift phase's wire code ([`ShiftPhase::code`]), logged as received; the
    /// shift-quality monitor reads a code that names no phase as [`ShiftPhase::Idle`].
    pub phase: u8,
    /// Bridges switched off (the motor's terminals open, no current): the safe state's way
    /// of dropping a motor's power ([`crate::safe_state`]); never from the controller.
    pub bridge_off: [bool; ACTUATORS],
}

impl Actuation {
    /// A command as applied: a voltage that is not a finite number becomes 0 V on that
    /// motor. Returns whether any was rejected.
    pub fn from_command(c: &ActuatorCommand) -> (Self, bool) {
        let mut rejected = false;
        let voltage_v = c.voltage_v.map(|v| {
            if v.is_finite() {
                v
            } else {
                rejected = true;
                0.0
            }
        });
        let applied = Self {
            voltage_v,
            torque_cut: c.torque_cut != 0,
            engine_speed_request_rad_s: c.engine_speed_request_rad_s,
            reference_m: c.reference_m,
            target_gear: c.target_gear,
            phase: c.phase,
            bridge_off: [false; ACTUATORS],
        };
        (applied, rejected)
    }

    /// What the plant applies in its safe state: the actuator ECU's fallback `ecu`
    /// ([`crate::safe_state::safe_state`]: 0 V for a normally-open clutch; for a
    /// normally-closed one neutral first where a closing clutch would launch the car, then
    /// the clutch's bridge off), no torque cut and no speed request, so the driver keeps
    /// control; the logged references and phase stay those of the last command.
    pub fn safe_state(&self, ecu: SafeState) -> Self {
        Self {
            voltage_v: ecu.voltage_v,
            bridge_off: ecu.bridge_off,
            torque_cut: false,
            engine_speed_request_rad_s: 0.0,
            ..*self
        }
    }
}

/// What the shift-quality monitor takes of the plant's state after a tick of `dt_s` (0 for
/// the state before the first tick) with `applied`.
fn quality_sample(state: &PlantState, applied: &Actuation, dt_s: f64) -> QualitySample {
    // The sleeve the shift finger works on, by the plant's own rule: the latched gate while
    // the finger is in one, else the gate the select finger is at.
    let active = state
        .selector
        .latched_gate
        .or(state.selector.finger_gate)
        .and_then(|g| state.sleeves.get(g));
    QualitySample {
        time_s: state.time_s,
        dt_s,
        phase: ShiftPhase::from_code(applied.phase).unwrap_or_default(),
        target_gear: applied.target_gear,
        engaged_gear: state.shafts.engaged_gear,
        vehicle_speed_mps: state.vehicle.speed_mps,
        clutch_torque_n_m: state.clutch.torque_n_m,
        clutch_slip_rad_s: state.clutch.slip_rad_s,
        drive_torque_n_m: state.torque_source.torque_n_m,
        sync_axial_force_n: active.map_or(0.0, |s| s.axial_force_n),
        synchronizing: active.is_some_and(|s| s.phase == SyncPhase::Synchronizing),
        sleeve_speed_m_s: active.map_or(0.0, |s| s.speed_m_s),
        position_m: state.actuators.map(|a| a.position_m),
        reference_m: applied.reference_m,
        motor_speed_rad_s: state.actuators.map(|a| a.motor.speed_rad_s),
        dog_clashes: state.counters.dog_clashes,
    }
}

/// The plant with its tick counter, step, logging decimation and shift-quality monitor.
#[derive(Clone, Debug)]
pub struct ClosedLoop {
    plant: Plant,
    dt_s: f64,
    controller_divisor: u64,
    log_every_ticks: u64,
    tick: u64,
    quality: ShiftQualityMonitor,
    timeline: Timeline,
}

impl ClosedLoop {
    /// A loop stepping `plant` by `dt_s`, the controller answering every
    /// `controller_divisor`-th tick, a row logged every `log_every_ticks`-th (both >= 1;
    /// 0 counts as 1).
    ///
    /// The shift-quality monitor has the default settings and its room for shifts is
    /// allocated here.
    pub fn new(plant: Plant, dt_s: f64, controller_divisor: u32, log_every_ticks: u32) -> Self {
        let mut quality = ShiftQualityMonitor::default();
        // The state before the first tick: what a shift starting at once departs from.
        quality.observe(&quality_sample(plant.state(), &Actuation::default(), 0.0));
        Self {
            plant,
            dt_s,
            controller_divisor: u64::from(controller_divisor.max(1)),
            log_every_ticks: u64::from(log_every_ticks.max(1)),
            tick: 0,
            quality,
            timeline: Timeline::default(),
        }
    }

    /// Gives the loop a scenario's timeline (built for this plant and tick) and evaluates
    /// it on the initial state, so an event at 0 s acts from the first tick.
    pub fn set_timeline(&mut self, timeline: Timeline) {
        self.timeline = timeline;
        self.timeline
            .update(&mut self.plant, ShiftPhase::Idle, self.tick, self.dt_s);
    }

    /// Whether the controller's answer at this tick is lost to a timeline event; counted
    /// against the event when a command is due. The caller then applies the held command.
    pub fn command_lost(&mut self) -> bool {
        let due = self.control_due();
        self.timeline.command_lost(due)
    }

    /// What the timeline's events did so far.
    pub fn timeline_records(&self) -> Vec<EventRecord> {
        self.timeline.records()
    }

    /// The tick about to run (ticks completed so far).
    pub fn tick(&self) -> u64 {
        self.tick
    }

    /// The plant tick, s.
    pub fn dt_s(&self) -> f64 {
        self.dt_s
    }

    /// The control period, s (plant tick × controller divisor).
    pub fn control_dt_s(&self) -> f64 {
        self.dt_s * self.controller_divisor as f64
    }

    /// The plant.
    pub fn plant(&self) -> &Plant {
        &self.plant
    }

    /// What the controller sees at this tick: the plant's measurement, falsified by the
    /// timeline's active sensor faults.
    pub fn sensors(&self) -> Sensors {
        self.timeline.sensors(&self.plant)
    }

    /// Whether the controller answers at this tick.
    pub fn control_due(&self) -> bool {
        self.tick.is_multiple_of(self.controller_divisor)
    }

    /// Logs this tick (when due) and integrates the plant over it with `commanded` as the
    /// timeline's actuator faults leave it; returns the row. Allocation-free.
    pub fn advance(&mut self, commanded: &Actuation) -> Option<TrajectoryRow> {
        let mut faulted = *commanded;
        self.timeline
            .actuate(&mut faulted.voltage_v, &mut faulted.bridge_off);
        let applied = &faulted;
        let injected = if self.timeline.fault_active() {
            FAULT_INJECTED
        } else {
            0
        };
        let row = self.tick.is_multiple_of(self.log_every_ticks).then(|| {
            let time_s = self.plant.time_s();
            let mut row = TrajectoryRow {
                torque_cut: u8::from(applied.torque_cut),
                engine_speed_request_rad_s: applied.engine_speed_request_rad_s,
                ..TrajectoryRow::from_sensors(
                    time_s,
                    &self.plant.true_sensors(),
                    applied.reference_m,
                    applied.voltage_v,
                    applied.target_gear,
                    applied.phase,
                    self.plant.trace().target_mps(time_s),
                )
            };
            row.fault_flags |= injected;
            row
        });
        self.plant.set_bridges_off(applied.bridge_off);
        self.plant.step(
            &PlantInputs {
                voltage_v: applied.voltage_v,
                torque_cut: applied.torque_cut,
                engine_speed_request_rad_s: (applied.engine_speed_request_rad_s != 0.0)
                    .then_some(applied.engine_speed_request_rad_s),
            },
            self.dt_s,
        );
        self.quality
            .observe(&quality_sample(self.plant.state(), applied, self.dt_s));
        self.tick += 1;
        let phase = ShiftPhase::from_code(applied.phase).unwrap_or_default();
        self.timeline
            .update(&mut self.plant, phase, self.tick, self.dt_s);
        row
    }

    /// [`Self::advance`] under the plant process's safety logic: the safe state's actuation
    /// instead of `commanded` while `safety` holds it, the monitor's bits in the row, the
    /// tick ended in the monitor. Allocation-free.
    pub fn advance_guarded(
        &mut self,
        commanded: &Actuation,
        safety: &mut SafetyMonitor,
    ) -> Option<TrajectoryRow> {
        let tick = self.tick;
        let applied = if safety.in_safe_state() {
            commanded.safe_state(crate::safe_state::safe_state(&self.plant))
        } else {
            *commanded
        };
        let row = self.advance(&applied).map(|mut row| {
            // The runtime's bits of this tick (safe state, command held, watchdog) beside
            // the plant model's: what the row's command went through.
            row.fault_flags |= safety.fault_flags();
            row
        });
        safety.end_tick(tick, self.plant.time_s());
        row
    }

    /// The shift-quality monitor fed so far.
    pub fn quality(&self) -> &ShiftQualityMonitor {
        &self.quality
    }

    /// The shift-quality report of the ticks so far (a shift still running is reported as
    /// unfinished). Allocates: call it once the run is over.
    pub fn quality_report(&self) -> ShiftQualityReport {
        self.quality.report()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{InitialCondition, PlantParams, SpeedTrace};

    fn plant() -> Plant {
        let params = PlantParams::default_embedded();
        let initial = InitialCondition {
            gear: 1,
            vehicle_speed_mps: 3.0,
        };
        Plant::new(&params, &initial, SpeedTrace::Constant(3.0)).expect("plant")
    }

    #[test]
    fn rows_are_logged_before_the_step_at_the_decimation() {
        let mut looped = ClosedLoop::new(plant(), 1e-3, 2, 3);
        let applied = Actuation {
            voltage_v: [1.0, 0.0, 0.0],
            ..Actuation::default()
        };
        let mut logged = Vec::new();
        let mut due = Vec::new();
        for _ in 0..7 {
            due.push(looped.control_due());
            let time_before = looped.plant().time_s();
            if let Some(row) = looped.advance(&applied) {
                assert_eq!(
                    row.time_s, time_before,
                    "the row is the state before the step"
                );
                assert_eq!(row.voltage_v, applied.voltage_v);
                logged.push(looped.tick() - 1);
            }
        }
        assert_eq!(logged, [0, 3, 6]);
        assert_eq!(due, [true, false, true, false, true, false, true]);
        assert!((looped.plant().time_s() - 7e-3).abs() < 1e-12);
        assert!((looped.control_dt_s() - 2e-3).abs() < 1e-15);
    }

    #[test]
    fn the_quality_monitor_takes_every_tick_from_the_state_before_the_first() {
        let mut looped = ClosedLoop::new(plant(), 1e-3, 1, 10);
        let initial_torque = looped.plant().state().clutch.torque_n_m.abs();
        let shifting = Actuation {
            phase: ShiftPhase::ClutchDisengage.code(),
            target_gear: 2,
            ..Actuation::default()
        };
        // A shift from the very first tick departs from the initial state.
        for _ in 0..20 {
            looped.advance(&shifting);
        }
        for _ in 0..5 {
            looped.advance(&Actuation::default());
        }
        for _ in 0..7 {
            looped.advance(&shifting);
        }
        let report = looped.quality_report();
        assert_eq!(report.shifts.len(), 2, "{report:?}");
        let (first, second) = (report.shifts[0], report.shifts[1]);
        assert_eq!(first.start_s, 0.0);
        assert_eq!(first.pre_shift_clutch_torque_n_m, initial_torque);
        assert_eq!((first.from_gear, first.to_gear), (1, 2));
        assert!((first.duration_s - 20e-3).abs() < 1e-12);
        // Its settling tail was cut by the next shift, 5 ticks later.
        assert!((first.settling_tail_s - 5e-3).abs() < 1e-12);
        assert!((second.start_s - 25e-3).abs() < 1e-12);
        assert!((second.duration_s - 7e-3).abs() < 1e-12);
        assert_eq!(
            second.outcome,
            crate::quality::ShiftOutcome::Unfinished,
            "still running"
        );
    }

    #[test]
    fn non_finite_voltages_are_rejected_to_zero_and_the_safe_state_applies_the_ecu_fallback() {
        let command = ActuatorCommand {
            voltage_v: [f64::NAN, 3.0, f64::INFINITY],
            torque_cut: 1,
            ..ActuatorCommand::default()
        };
        let (applied, rejected) = Actuation::from_command(&command);
        assert!(rejected);
        assert_eq!(applied.voltage_v, [0.0, 3.0, 0.0]);
        assert!(applied.torque_cut);
        let fallback = SafeState {
            voltage_v: [-1.5, 0.0, 4.0],
            bridge_off: [true, false, false],
        };
        let safe = applied.safe_state(fallback);
        assert_eq!(safe.voltage_v, fallback.voltage_v);
        assert_eq!(safe.bridge_off, fallback.bridge_off);
        assert!(!safe.torque_cut);
        assert_eq!(safe.reference_m, applied.reference_m);
    }
}
