//! The TCU's on-board diagnosis: monitors that judge the measurements against the motors'
//! physics and the gearbox, a DTC-like fault memory, and the reaction each confirmed DTC
//! asks of the TCU (`docs/controller.md`, "Diagnosis").
//!
//! Every control step (outside the plant's safe state) [`Diagnosis::update`] runs each
//! monitor on the measurements and the voltages the TCU commanded in the step before (what
//! the motors were given while the measurements came about). A monitor's condition must
//! hold for its debounce time before its DTC is confirmed; the detection time of a fault is
//! that debounce plus the time the fault takes to show in the monitor's condition.
//! The monitors, per actuator unless said:
//! - **sensor range**: position beyond the lookup table's travel plus a margin, motor speed
//!   beyond a multiple of the no-load speed `V / k`, current beyond a multiple of the stall
//!   current `V / R`, or any of them not a number (a broken wire);
//! - **position rate**: a position step faster than the mechanism can travel;
//! - **position / motor speed mismatch**: an observer integrates the motor speed through the
//!   mechanism ratio and is pulled towards the measured position with a time constant; the
//!   residual grows when either sensor is stuck, offset or wrong while the actuator moves;
//! - **jam**: current above a calibrated level with the motor at rest;
//! - **open circuit**: a voltage applied to a motor at rest but almost no current (at
//!   rest there is no back-EMF to explain it, and even a supply well below nominal drives
//!   a current far above the threshold);
//! - **gear not held** (gearbox): idle in a gear but `w_input / w_output` is not its ratio;
//! - **shift timeout**, **engagement blocked** (gearbox): the sequencer's aborts, confirmed
//!   at once;
//! - **current plausibility**: the current against the voltage across the winding (the
//!   commanded voltage less the back-EMF; least squares over a sliding window): more than
//!   the calibrated resistance lets through (shorted turns, a bridge driving what it was
//!   not told) or far less (an open circuit or a dead current sense, also in motion);
//! - **speed sensor range** (gearbox): the engine, shaft or vehicle speed not a number or
//!   beyond what the driveline can turn;
//! - **under- and over-voltage** (supply): the supply as the TCU's ADC reads it below a
//!   floor (or not a number) or above a ceiling.
//!
//! A fault the monitors cannot see (a position sensor stuck while the actuator rests) is
//! not detected: the report's timeline says so.

mod config;
mod memory;

pub use config::{
    AbortConfig, CurrentPlausibilityConfig, DiagnosisConfig, GearNotHeldConfig, JamConfig,
    MismatchConfig, OpenCircuitConfig, PositionRateConfig, Reaction, SensorRangeConfig,
    SpeedSensorRangeConfig, SupplyLimitConfig,
};
pub use memory::{
    Confirmation, DtcId, DtcReport, DtcStatus, FaultMemory, FreezeFrame, MAX_CONFIRMATIONS,
    Monitor, MonitorMargin,
};

use amt_core::controller::MotorCalibration;
use ipc_types::{ACTUATORS, CLUTCH, SELECT, SHIFT, Sensors, ShiftPhase};
use serde::{Deserialize, Serialize};

use crate::config::CtrlConfig;
use crate::supervisor::AbortReason;

/// What one diagnosis step looks at.
#[derive(Clone, Copy, Debug)]
pub struct Observation<'a> {
    /// The measurements of this step.
    pub sensors: &'a Sensors,
    /// The voltages the TCU commanded in the step before, V.
    pub commanded_voltage_v: [f64; ACTUATORS],
    /// The sequencer's phase before this step's transitions.
    pub phase: ShiftPhase,
    /// The gear the TCU believes engaged.
    pub tcu_gear: i32,
    /// TCU time, s.
    pub now_s: f64,
}

/// The diagnosis as reported (`ctrl-report.json`, `report.json`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DiagnosisReport {
    /// Whether the monitors ran.
    pub enabled: bool,
    /// The strongest reaction in force at the end.
    pub reaction: Reaction,
    /// DTCs confirmed at least once.
    pub confirmed: usize,
    /// Every DTC whose condition was seen, in code order.
    pub dtcs: Vec<DtcReport>,
    /// Every confirmation in time order (the first [`MAX_CONFIRMATIONS`]).
    pub confirmations: Vec<Confirmation>,
    /// Confirmations beyond those.
    pub confirmations_not_logged: u64,
    /// Each debounced DTC's longest condition against its debounce.
    pub margins: Vec<MonitorMargin>,
}

/// Per-actuator figures the monitors need, from the calibration.
#[derive(Clone, Copy, Debug)]
struct ActuatorLimits {
    motor: MotorCalibration,
    /// Lookup-table travel, `(lowest, highest)`, m.
    travel_m: (f64, f64),
}

/// The exponentially weighted sums over the current plausibility's window of the voltage
/// applied to the motor `u`, its current `i` and its speed `w`: the products the
/// armature equation `u = R i + k w` is fitted by.
#[derive(Clone, Copy, Debug, Default)]
struct WindingWindow {
    ii: f64,
    iw: f64,
    ww: f64,
    ui: f64,
    uw: f64,
    uu: f64,
}

impl WindingWindow {
    /// The window after one more sample, `weight` its share.
    fn add(&mut self, u: f64, i: f64, w: f64, weight: f64) {
        let mix = |sum: &mut f64, x: f64| *sum += weight * (x - *sum);
        mix(&mut self.ii, i * i);
        mix(&mut self.iw, i * w);
        mix(&mut self.ww, w * w);
        mix(&mut self.ui, u * i);
        mix(&mut self.uw, u * w);
        mix(&mut self.uu, u * u);
    }

    /// The back-EMF constant within `band` that, with its best resistance, fits the window
    /// best (least squares; pulled towards `k_cal` as far as the speed does not tell it,
    /// so a standstill or a speed that follows the current leaves it at the calibration).
    fn fitted_k(&self, k_cal: f64, band: (f64, f64)) -> f64 {
        let ridge = 0.01 * self.ww + 1e-12;
        let det = self.ii * (self.ww + ridge) - self.iw * self.iw;
        let k = if det > 0.0 {
            (self.ii * (self.uw + ridge * k_cal) - self.iw * self.ui) / det
        } else {
            k_cal
        };
        k.clamp(band.0, band.1)
    }

    /// The resistance that fits the window best with back-EMF constant `k`, ohm.
    fn resistance_ohm(&self, k: f64) -> f64 {
        (self.ui - k * self.iw) / self.ii
    }

    /// The back-EMF constant within `band` the conductance test is kindest with (the
    /// largest `R sum(v i) - g sum(v^2)` of `v = u - k w`), and that margin with the
    /// window's `sum(v^2)`.
    fn conductance_margin(&self, r: f64, g: f64, band: (f64, f64)) -> (f64, f64) {
        let k = if self.ww > 0.0 {
            ((2.0 * g * self.uw - r * self.iw) / (2.0 * g * self.ww)).clamp(band.0, band.1)
        } else {
            band.1
        };
        let vi = self.ui - k * self.iw;
        let vv = self.uu - 2.0 * k * self.uw + k * k * self.ww;
        (r * vi - g * vv, vv)
    }
}

/// The monitors' state and the fault memory.
#[derive(Clone, Debug)]
pub struct Diagnosis {
    config: DiagnosisConfig,
    supply_voltage_v: f64,
    actuators: [ActuatorLimits; ACTUATORS],
    ratios: Vec<(i32, f64)>,
    memory: FaultMemory,
    /// Fault memory index of each monitor's DTC, `[monitor][actuator]` (gearbox monitors
    /// in column 0).
    slots: [[usize; ACTUATORS]; Monitor::ALL.len()],
    observed_m: [Option<f64>; ACTUATORS],
    last_position_m: [Option<f64>; ACTUATORS],
    last_speed_rad_s: [f64; ACTUATORS],
    last_time_s: Option<f64>,
    /// The current plausibility's window per actuator.
    winding: [WindingWindow; ACTUATORS],
    reaction: Reaction,
    /// A DTC asked for [`Reaction::Derate`] (kept for the drive, as reactions are).
    derating: bool,
}

impl Diagnosis {
    /// The diagnosis of `config` (validated): its `[diagnosis]` table, the actuators'
    /// motors and supply, the lookup table's travel and ratios.
    pub fn new(config: &CtrlConfig) -> Self {
        let d = config.diagnosis;
        let ids = DtcId::all();
        let settings: Vec<(DtcId, f64, Reaction)> = ids
            .iter()
            .map(|&id| {
                let (debounce_s, reaction) = monitor_settings(&d, id.monitor);
                (id, debounce_s, reaction)
            })
            .collect();
        let memory = FaultMemory::new(&settings, d.heal_time_s);
        let mut slots = [[0; ACTUATORS]; Monitor::ALL.len()];
        for (row, &monitor) in slots.iter_mut().zip(Monitor::ALL.iter()) {
            for (a, slot) in row.iter_mut().enumerate() {
                let actuator = monitor.per_actuator().then_some(a);
                *slot = memory.index(DtcId { monitor, actuator }).unwrap_or(0);
            }
        }
        let motors = config.actuators.motors();
        let travel = travel_m(config);
        let actuators = std::array::from_fn(|a| ActuatorLimits {
            motor: motors[a],
            travel_m: travel[a],
        });
        Self {
            config: d,
            supply_voltage_v: config.actuators.supply_voltage_v,
            actuators,
            ratios: config
                .lookup
                .gears
                .iter()
                .map(|g| (g.gear, g.ratio))
                .collect(),
            memory,
            slots,
            observed_m: [None; ACTUATORS],
            last_position_m: [None; ACTUATORS],
            last_speed_rad_s: [0.0; ACTUATORS],
            last_time_s: None,
            winding: [WindingWindow::default(); ACTUATORS],
            reaction: Reaction::Record,
            derating: false,
        }
    }

    /// The strongest reaction asked for by any DTC confirmed so far.
    pub fn reaction(&self) -> Reaction {
        self.reaction
    }

    /// The share of each command the motors are to get: `derate_fraction` once a DTC asked
    /// for [`Reaction::Derate`] (whatever stronger reaction came later), else 1.
    pub fn output_scale(&self) -> f64 {
        if self.derating {
            self.config.derate_fraction
        } else {
            1.0
        }
    }

    /// The fault memory.
    pub fn memory(&self) -> &FaultMemory {
        &self.memory
    }

    /// Forget the monitors' history (not the fault memory): after a span without
    /// diagnosis (the plant's safe state), the next step starts the observers afresh.
    pub fn restart(&mut self) {
        self.observed_m = [None; ACTUATORS];
        self.last_position_m = [None; ACTUATORS];
        self.last_time_s = None;
        self.winding = [WindingWindow::default(); ACTUATORS];
    }

    /// One diagnosis step. Returns the strongest reaction of the DTCs confirmed in it.
    pub fn update(&mut self, obs: &Observation<'_>) -> Option<Reaction> {
        if !self.config.enabled {
            return None;
        }
        let dt_s = self
            .last_time_s
            .map_or(0.0, |last| (obs.now_s - last).max(0.0));
        self.last_time_s = Some(obs.now_s);
        let mut newly = None;
        for a in 0..ACTUATORS {
            let conditions = [
                (Monitor::SensorRange, self.out_of_range(obs.sensors, a)),
                (
                    Monitor::PositionRate,
                    self.position_step(obs.sensors, a, dt_s),
                ),
                (
                    Monitor::PositionMotorMismatch,
                    self.mismatch(obs.sensors, a, dt_s),
                ),
                (Monitor::Jam, self.jammed(obs.sensors, a)),
                (Monitor::OpenCircuit, self.open_circuit(obs, a)),
                (
                    Monitor::CurrentPlausibility,
                    self.current_plausibility(obs, a, dt_s),
                ),
            ];
            for (monitor, condition) in conditions {
                newly = newly.max(self.report(monitor, a, condition, obs));
            }
            self.last_position_m[a] = finite(obs.sensors.position_m[a]);
            self.last_speed_rad_s[a] = obs.sensors.motor_speed_rad_s[a];
        }
        let speeds = self.speed_out_of_range(obs.sensors);
        newly = newly.max(self.report(Monitor::SpeedSensorRange, 0, speeds, obs));
        let not_held = self.gear_not_held(obs);
        newly = newly.max(self.report(Monitor::GearNotHeld, 0, not_held, obs));
        let supply = obs.sensors.supply_voltage_v;
        // An unreadable supply is under-voltage.
        let under = supply.is_nan() || supply < self.config.under_voltage.limit_v;
        newly = newly.max(self.report(Monitor::UnderVoltage, 0, under, obs));
        let over = supply > self.config.over_voltage.limit_v;
        newly = newly.max(self.report(Monitor::OverVoltage, 0, over, obs));
        let low = supply.is_nan() || supply < self.config.low_supply.limit_v;
        newly = newly.max(self.report(Monitor::LowSupply, 0, low, obs));
        for monitor in [Monitor::ShiftTimeout, Monitor::EngagementBlocked] {
            // An abort is an instant: absent at every step after it (so it can heal).
            newly = newly.max(self.report(monitor, 0, false, obs));
        }
        newly
    }

    /// A shift the sequencer aborted for `reason` (at `obs`): its DTC, confirmed at once.
    /// Returns the reaction it asks for (`None` for aborts another monitor already judges:
    /// invalid sensors, the diagnosis's own).
    pub fn record_abort(&mut self, reason: AbortReason, obs: &Observation<'_>) -> Option<Reaction> {
        if !self.config.enabled {
            return None;
        }
        let monitor = match reason {
            AbortReason::Timeout => Monitor::ShiftTimeout,
            AbortReason::EngagementBlocked => Monitor::EngagementBlocked,
            AbortReason::InvalidSensors | AbortReason::Diagnosis => return None,
        };
        self.report(monitor, 0, true, obs)
    }

    /// The report of the run so far.
    pub fn report_section(&self) -> DiagnosisReport {
        let (confirmations, confirmations_not_logged) = self.memory.confirmations();
        DiagnosisReport {
            enabled: self.config.enabled,
            reaction: self.reaction,
            confirmed: self.memory.confirmed_count(),
            dtcs: self.memory.dtcs(),
            confirmations,
            confirmations_not_logged,
            margins: self.memory.margins(),
        }
    }

    fn report(
        &mut self,
        monitor: Monitor,
        actuator: usize,
        condition: bool,
        obs: &Observation<'_>,
    ) -> Option<Reaction> {
        let slot = self
            .slots
            .get(monitor.index())
            .and_then(|row| row.get(actuator))
            .copied()?;
        let frame = || {
            FreezeFrame::of(
                obs.sensors,
                obs.now_s,
                obs.phase,
                obs.tcu_gear,
                obs.commanded_voltage_v,
            )
        };
        let confirmed = self.memory.report(slot, condition, obs.now_s, frame)?;
        self.reaction = self.reaction.max(confirmed);
        self.derating |= confirmed == Reaction::Derate;
        Some(confirmed)
    }

    fn no_load_speed_rad_s(&self, a: usize) -> f64 {
        self.supply_voltage_v / self.actuators[a].motor.back_emf_v_per_rad_s
    }

    fn stall_current_a(&self, a: usize) -> f64 {
        self.supply_voltage_v / self.actuators[a].motor.resistance_ohm
    }

    fn out_of_range(&self, s: &Sensors, a: usize) -> bool {
        let c = &self.config.sensor_range;
        let (lo, hi) = self.actuators[a].travel_m;
        let position = s.position_m[a];
        let speed = s.motor_speed_rad_s[a];
        let current = s.motor_current_a[a];
        let position_ok =
            position >= lo - c.position_margin_m && position <= hi + c.position_margin_m;
        let speed_ok = speed.abs() <= c.speed_factor * self.no_load_speed_rad_s(a);
        let current_ok = current.abs() <= c.current_factor * self.stall_current_a(a);
        // NaN fails every comparison: a broken wire is out of range.
        !(position_ok && speed_ok && current_ok)
    }

    fn position_step(&self, s: &Sensors, a: usize, dt_s: f64) -> bool {
        let c = &self.config.position_rate;
        let (Some(last), Some(now)) = (self.last_position_m[a], finite(s.position_m[a])) else {
            return false;
        };
        let max_speed_m_s = c.speed_factor
            * self.no_load_speed_rad_s(a)
            * self.actuators[a].motor.mechanism_m_per_rad;
        (now - last).abs() > max_speed_m_s * dt_s + c.step_slack_m
    }

    fn mismatch(&mut self, s: &Sensors, a: usize, dt_s: f64) -> bool {
        let c = self.config.position_motor_mismatch;
        let (Some(position), Some(speed)) =
            (finite(s.position_m[a]), finite(s.motor_speed_rad_s[a]))
        else {
            self.observed_m[a] = None;
            return false;
        };
        let Some(observed) = self.observed_m[a] else {
            self.observed_m[a] = Some(position);
            return false;
        };
        let last_speed = finite(self.last_speed_rad_s[a]).unwrap_or(speed);
        let travel =
            self.actuators[a].motor.mechanism_m_per_rad * 0.5 * (speed + last_speed) * dt_s;
        let predicted = observed + travel;
        let residual = position - predicted;
        let gain = (dt_s / c.time_constant_s).min(1.0);
        self.observed_m[a] = Some(predicted + gain * residual);
        residual.abs() > c.threshold_m
    }

    fn jammed(&self, s: &Sensors, a: usize) -> bool {
        let c = &self.config.jam;
        s.motor_current_a[a].abs() > c.current_a[a] && s.motor_speed_rad_s[a].abs() < c.speed_rad_s
    }

    fn open_circuit(&self, obs: &Observation<'_>, a: usize) -> bool {
        let c = &self.config.open_circuit;
        let s = obs.sensors;
        let voltage = obs.commanded_voltage_v[a].abs();
        let at_rest_a = voltage / self.actuators[a].motor.resistance_ohm;
        voltage > c.voltage_fraction * self.supply_voltage_v
            && s.motor_speed_rad_s[a].abs() < c.speed_rad_s
            && s.motor_current_a[a].abs() < c.measured_fraction * at_rest_a
    }

    /// Updates the winding window of actuator `a` and judges it. The voltage at the
    /// winding is the command (of the nominal supply, as the bridge takes it) times the
    /// measured over the nominal supply, less the back-EMF.
    fn current_plausibility(&mut self, obs: &Observation<'_>, a: usize, dt_s: f64) -> bool {
        let c = self.config.current_plausibility;
        let s = obs.sensors;
        let motor = self.actuators[a].motor;
        let nominal = self.supply_voltage_v;
        let min_current_a = c.min_current_fraction * self.stall_current_a(a);
        let min_voltage_v = c.min_voltage_fraction * nominal;
        let command = obs.commanded_voltage_v[a].clamp(-nominal, nominal);
        let applied_v = command * s.supply_voltage_v / nominal;
        let (current, speed) = (s.motor_current_a[a], s.motor_speed_rad_s[a]);
        let w = &mut self.winding[a];
        if !(applied_v.is_finite() && current.is_finite() && speed.is_finite()) {
            // Unreadable: the range monitor's to judge; the window starts afresh.
            *w = WindingWindow::default();
            return false;
        }
        w.add(applied_v, current, speed, (dt_s / c.window_s).min(1.0));
        let r = motor.resistance_ohm;
        let k_cal = motor.back_emf_v_per_rad_s;
        let band = ((1.0 - c.back_emf_tolerance) * k_cal, k_cal);
        // The fitted resistance below a fraction of the calibration (or negative) ...
        let too_much = w.ii > min_current_a * min_current_a
            && w.resistance_ohm(w.fitted_k(k_cal, band)) < c.resistance_fraction * r;
        // ... or the conductance sum(v i) / sum(v^2) below a fraction of 1 / R, for every
        // back-EMF in the band.
        let (margin, vv) = w.conductance_margin(r, c.conductance_fraction, band);
        let too_little = vv > min_voltage_v * min_voltage_v && margin < 0.0;
        too_much || too_little
    }

    fn speed_out_of_range(&self, s: &Sensors) -> bool {
        let c = &self.config.speed_sensor_range;
        let shaft_ok = |w: f64| w.abs() <= c.max_shaft_speed_rad_s;
        // NaN fails every comparison: a broken wire is out of range.
        !(shaft_ok(s.engine_speed_rad_s)
            && shaft_ok(s.input_shaft_speed_rad_s)
            && shaft_ok(s.output_shaft_speed_rad_s)
            && s.vehicle_speed_mps.abs() <= c.max_vehicle_speed_mps)
    }

    fn gear_not_held(&self, obs: &Observation<'_>) -> bool {
        let c = &self.config.gear_not_held;
        if obs.phase != ShiftPhase::Idle || obs.tcu_gear == 0 {
            return false;
        }
        let Some(&(_, ratio)) = self.ratios.iter().find(|(g, _)| *g == obs.tcu_gear) else {
            return false;
        };
        let s = obs.sensors;
        let output = s.output_shaft_speed_rad_s;
        // A NaN speed is the range monitor's to judge.
        if output.is_nan() || output.abs() <= c.min_output_speed_rad_s {
            return false;
        }
        let expected = ratio * output;
        (s.input_shaft_speed_rad_s - expected).abs() > c.ratio_tolerance * expected.abs()
    }
}

fn finite(value: f64) -> Option<f64> {
    value.is_finite().then_some(value)
}

/// A monitor's debounce time and reaction from `[diagnosis]`.
fn monitor_settings(d: &DiagnosisConfig, monitor: Monitor) -> (f64, Reaction) {
    match monitor {
        Monitor::SensorRange => (d.sensor_range.debounce_s, d.sensor_range.reaction),
        Monitor::PositionRate => (d.position_rate.debounce_s, d.position_rate.reaction),
        Monitor::PositionMotorMismatch => (
            d.position_motor_mismatch.debounce_s,
            d.position_motor_mismatch.reaction,
        ),
        Monitor::Jam => (d.jam.debounce_s, d.jam.reaction),
        Monitor::OpenCircuit => (d.open_circuit.debounce_s, d.open_circuit.reaction),
        Monitor::GearNotHeld => (d.gear_not_held.debounce_s, d.gear_not_held.reaction),
        Monitor::ShiftTimeout => (0.0, d.shift_timeout.reaction),
        Monitor::EngagementBlocked => (0.0, d.engagement_blocked.reaction),
        Monitor::UnderVoltage => (d.under_voltage.debounce_s, d.under_voltage.reaction),
        Monitor::OverVoltage => (d.over_voltage.debounce_s, d.over_voltage.reaction),
        Monitor::LowSupply => (d.low_supply.debounce_s, d.low_supply.reaction),
        Monitor::SpeedSensorRange => (
            d.speed_sensor_range.debounce_s,
            d.speed_sensor_range.reaction,
        ),
        Monitor::CurrentPlausibility => (
            d.current_plausibility.debounce_s,
            d.current_plausibility.reaction,
        ),
    }
}

/// Each actuator's travel in the lookup table, `(lowest, highest)`, m: the clutch between
/// engaged and disengaged, the selector over the gates, the sleeve over the gears and
/// neutral.
fn travel_m(config: &CtrlConfig) -> [(f64, f64); ACTUATORS] {
    let l = &config.lookup;
    let span = |values: &mut dyn Iterator<Item = f64>| {
        values.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        })
    };
    let mut travel = [(0.0, 0.0); ACTUATORS];
    travel[CLUTCH] = span(&mut [l.clutch_engaged_m, l.clutch_disengaged_m].into_iter());
    travel[SELECT] = span(&mut l.gears.iter().map(|g| g.select_m));
    travel[SHIFT] = span(
        &mut l
            .gears
            .iter()
            .map(|g| g.shift_m)
            .chain(std::iter::once(l.shift_neutral_m)),
    );
    travel
}
