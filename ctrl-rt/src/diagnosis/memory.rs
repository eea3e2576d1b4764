//! The fault memory: one entry per diagnostic trouble code (DTC), DTC-like statuses,
//! occurrence counts and the freeze frame of the first confirmation.

use ipc_types::{ACTUATOR_NAMES, ACTUATORS, Sensors, ShiftPhase};
use serde::{Deserialize, Serialize};

use super::Reaction;

/// What a monitor judges. Per-actuator monitors give one DTC per actuator.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Monitor {
    /// Position, motor speed or current out of range, or not a number.
    SensorRange,
    /// A position step faster than the mechanism can move.
    PositionRate,
    /// The position sensor disagrees with the integrated motor speed.
    PositionMotorMismatch,
    /// High current with no motion.
    Jam,
    /// No current with a voltage applied.
    OpenCircuit,
    /// Idle in gear, but the shaft speeds lack the gear's ratio.
    GearNotHeld,
    /// A shift phase did not finish within its timeout.
    ShiftTimeout,
    /// The new gear stayed blocked after every re-synchronization.
    EngagementBlocked,
    /// The supply below its floor (or unreadable).
    UnderVoltage,
    /// The supply above its ceiling.
    OverVoltage,
    /// More current than the commanded voltage can drive through the calibrated winding
    /// (shorted turns, a bridge driving what it was not told).
    CurrentPlausibility,
    /// A shaft or vehicle speed not a number or beyond what the driveline can turn.
    SpeedSensorRange,
    /// The supply low enough to derate (or unreadable).
    LowSupply,
}

impl Monitor {
    /// Every monitor, in code order.
    pub const ALL: [Monitor; 13] = [
        Monitor::SensorRange,
        Monitor::PositionRate,
        Monitor::PositionMotorMismatch,
        Monitor::Jam,
        Monitor::OpenCircuit,
        Monitor::GearNotHeld,
        Monitor::ShiftTimeout,
        Monitor::EngagementBlocked,
        Monitor::UnderVoltage,
        Monitor::OverVoltage,
        Monitor::CurrentPlausibility,
        Monitor::SpeedSensorRange,
        Monitor::LowSupply,
    ];

    /// snake_case name (the `[diagnosis.<name>]` table).
    pub fn name(self) -> &'static str {
        match self {
            Monitor::SensorRange => "sensor_range",
            Monitor::PositionRate => "position_rate",
            Monitor::PositionMotorMismatch => "position_motor_mismatch",
            Monitor::Jam => "jam",
            Monitor::OpenCircuit => "open_circuit",
            Monitor::GearNotHeld => "gear_not_held",
            Monitor::ShiftTimeout => "shift_timeout",
            Monitor::EngagementBlocked => "engagement_blocked",
            Monitor::UnderVoltage => "under_voltage",
            Monitor::OverVoltage => "over_voltage",
            Monitor::CurrentPlausibility => "current_plausibility",
            Monitor::SpeedSensorRange => "speed_sensor_range",
            Monitor::LowSupply => "low_supply",
        }
    }

    /// What a monitor that is not per actuator judges: `gearbox` or `supply`.
    pub fn scope(self) -> &'static str {
        match self {
            Monitor::UnderVoltage | Monitor::OverVoltage | Monitor::LowSupply => "supply",
            _ => "gearbox",
        }
    }

    /// True when the monitor judges each actuator on its own.
    pub fn per_actuator(self) -> bool {
        matches!(
            self,
            Monitor::SensorRange
                | Monitor::PositionRate
                | Monitor::PositionMotorMismatch
                | Monitor::Jam
                | Monitor::OpenCircuit
                | Monitor::CurrentPlausibility
        )
    }

    /// Its place in [`Monitor::ALL`].
    pub(crate) fn index(self) -> usize {
        Monitor::ALL.iter().position(|&m| m == self).unwrap_or(0)
    }
}

/// One DTC: a monitor, and the actuator it judged (`None`: the gearbox).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct DtcId {
    /// The monitor.
    pub monitor: Monitor,
    /// Actuator index ([`ipc_types::CLUTCH`], ...) of a per-actuator monitor.
    pub actuator: Option<usize>,
}

impl DtcId {
    /// `<actuator>.<monitor>` (`shift.jam`), `gearbox.<monitor>` or `supply.<monitor>`.
    pub fn name(self) -> String {
        let scope = self
            .actuator
            .and_then(|a| ACTUATOR_NAMES.get(a).copied())
            .unwrap_or(self.monitor.scope());
        format!("{scope}.{}", self.monitor.name())
    }

    /// The numeric code: `0x0100 * (monitor + 1) + (actuator + 1)`, actuator 0 for the
    /// gearbox and the supply (`shift.jam` = 0x0403, `supply.under_voltage` = 0x0900).
    pub fn code(self) -> u16 {
        let monitor = self.monitor.index() as u16 + 1;
        let scope = self.actuator.map_or(0, |a| a as u16 + 1);
        monitor * 0x0100 + scope
    }

    /// Every DTC there is, in code order.
    pub fn all() -> Vec<DtcId> {
        Monitor::ALL
            .iter()
            .flat_map(|&monitor| {
                let scopes: Vec<Option<usize>> = if monitor.per_actuator() {
                    (0..ACTUATORS).map(Some).collect()
                } else {
                    vec![None]
                };
                scopes
                    .into_iter()
                    .map(move |actuator| DtcId { monitor, actuator })
            })
            .collect()
    }
}

/// Where a DTC stands.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DtcStatus {
    /// Its condition was seen but never held for the debounce time.
    Pending,
    /// Its condition held for the debounce time (and has not been absent for the heal
    /// time since).
    Confirmed,
    /// Confirmed before; its condition has been absent for the heal time.
    Healed,
}

impl DtcStatus {
    /// Its name in the reports (`pending`, `confirmed`, `healed`).
    pub fn name(self) -> &'static str {
        match self {
            DtcStatus::Pending => "pending",
            DtcStatus::Confirmed => "confirmed",
            DtcStatus::Healed => "healed",
        }
    }
}

/// The measurements and TCU state when a DTC was first confirmed.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct FreezeFrame {
    /// TCU time, s.
    pub time_s: f64,
    /// Sequencer phase.
    pub phase: ShiftPhase,
    /// Gear the TCU believed engaged.
    pub tcu_gear: i32,
    /// Voltages the TCU commanded in the step before, `[clutch, select, shift]`, V.
    pub commanded_voltage_v: [f64; ACTUATORS],
    /// Measured positions, m.
    pub position_m: [f64; ACTUATORS],
    /// Measured motor speeds, rad/s.
    pub motor_speed_rad_s: [f64; ACTUATORS],
    /// Measured motor currents, A.
    pub motor_current_a: [f64; ACTUATORS],
    /// Measured input shaft speed, rad/s.
    pub input_shaft_speed_rad_s: f64,
    /// Measured output shaft speed, rad/s.
    pub output_shaft_speed_rad_s: f64,
    /// Measured vehicle speed, m/s.
    pub vehicle_speed_mps: f64,
    /// Engaged gear as sensed.
    pub engaged_gear: i32,
    /// Measured supply voltage, V.
    pub supply_voltage_v: f64,
}

impl FreezeFrame {
    /// The frame of `sensors` at `time_s`.
    pub fn of(
        sensors: &Sensors,
        time_s: f64,
        phase: ShiftPhase,
        tcu_gear: i32,
        commanded_voltage_v: [f64; ACTUATORS],
    ) -> Self {
        Self {
            time_s,
            phase,
            tcu_gear,
            commanded_voltage_v,
            position_m: sensors.position_m,
            motor_speed_rad_s: sensors.motor_speed_rad_s,
            motor_current_a: sensors.motor_current_a,
            input_shaft_speed_rad_s: sensors.input_shaft_speed_rad_s,
            output_shaft_speed_rad_s: sensors.output_shaft_speed_rad_s,
            vehicle_speed_mps: sensors.vehicle_speed_mps,
            engaged_gear: sensors.engaged_gear,
            supply_voltage_v: sensors.supply_voltage_v,
        }
    }
}

/// One entry of the fault memory.
#[derive(Clone, Copy, Debug)]
struct Entry {
    id: DtcId,
    debounce_s: f64,
    reaction: Reaction,
    status: Option<DtcStatus>,
    condition_since_s: Option<f64>,
    absent_since_s: Option<f64>,
    first_seen_s: f64,
    first_confirmed_s: Option<f64>,
    last_confirmed_s: Option<f64>,
    occurrences: u32,
    longest_condition_s: f64,
    freeze_frame: Option<FreezeFrame>,
}

/// A DTC as reported (`ctrl-report.json`, `report.json`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DtcReport {
    /// `<actuator>.<monitor>` or `gearbox.<monitor>`.
    pub name: String,
    /// [`DtcId::code`], as `0x0403`.
    pub code: String,
    /// Where it stands at the end of the run.
    pub status: DtcStatus,
    /// What its confirmation makes the TCU do.
    pub reaction: Reaction,
    /// TCU time its condition was first seen, s.
    pub first_seen_s: f64,
    /// TCU time it was first confirmed, s (`null`: never).
    pub first_confirmed_s: Option<f64>,
    /// TCU time it was last confirmed, s.
    pub last_confirmed_s: Option<f64>,
    /// Times it was confirmed (again after healing).
    pub occurrences: u32,
    /// Longest time its condition held at a stretch, s.
    pub longest_condition_s: f64,
    /// The measurements at its first confirmation.
    pub freeze_frame: Option<FreezeFrame>,
}

/// A monitor's margin on this run: how long its condition held at most, against the
/// debounce that confirms it (a healthy run's margin is how far it stayed from a false DTC).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MonitorMargin {
    /// The DTC's name.
    pub name: String,
    /// Debounce time, s.
    pub debounce_s: f64,
    /// Longest time the condition held, s.
    pub longest_condition_s: f64,
}

/// One confirmation: when, and which DTC (the fault memory keeps the first
/// [`MAX_CONFIRMATIONS`] of a run).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Confirmation {
    /// TCU time, s.
    pub time_s: f64,
    /// The DTC's name.
    pub name: String,
}

/// Most confirmations a run's log keeps (later ones are counted, not logged).
pub const MAX_CONFIRMATIONS: usize = 256;

/// The fault memory: every DTC's entry, allocated once.
#[derive(Clone, Debug)]
pub struct FaultMemory {
    heal_time_s: f64,
    entries: Vec<Entry>,
    confirmations: Vec<(f64, usize)>,
    confirmations_dropped: u64,
}

impl FaultMemory {
    /// A memory for `dtcs`, each with its debounce time and reaction; a confirmed DTC heals
    /// once its condition has been absent for `heal_time_s`.
    pub fn new(dtcs: &[(DtcId, f64, Reaction)], heal_time_s: f64) -> Self {
        let entries = dtcs
            .iter()
            .map(|&(id, debounce_s, reaction)| Entry {
                id,
                debounce_s,
                reaction,
                status: None,
                condition_since_s: None,
                absent_since_s: None,
                first_seen_s: 0.0,
                first_confirmed_s: None,
                last_confirmed_s: None,
                occurrences: 0,
                longest_condition_s: 0.0,
                freeze_frame: None,
            })
            .collect();
        Self {
            heal_time_s,
            entries,
            confirmations: Vec::with_capacity(MAX_CONFIRMATIONS),
            confirmations_dropped: 0,
        }
    }

    /// The entry index of `id`, if the memory has it.
    pub fn index(&self, id: DtcId) -> Option<usize> {
        self.entries.iter().position(|e| e.id == id)
    }

    /// Reports the condition of entry `index` at `now_s`; `frame` gives the freeze frame
    /// should this confirm the DTC. Returns the reaction when the DTC was confirmed by this
    /// call (at most once per occurrence).
    pub fn report(
        &mut self,
        index: usize,
        condition: bool,
        now_s: f64,
        frame: impl FnOnce() -> FreezeFrame,
    ) -> Option<Reaction> {
        let heal_time_s = self.heal_time_s;
        let entry = self.entries.get_mut(index)?;
        if !condition {
            entry.condition_since_s = None;
            if entry.status == Some(DtcStatus::Confirmed) {
                let since = *entry.absent_since_s.get_or_insert(now_s);
                if now_s - since >= heal_time_s {
                    entry.status = Some(DtcStatus::Healed);
                }
            }
            return None;
        }
        entry.absent_since_s = None;
        let since = *entry.condition_since_s.get_or_insert(now_s);
        let held_s = now_s - since;
        entry.longest_condition_s = entry.longest_condition_s.max(held_s);
        match entry.status {
            None => {
                entry.status = Some(DtcStatus::Pending);
                entry.first_seen_s = now_s;
            }
            Some(DtcStatus::Healed) => entry.status = Some(DtcStatus::Pending),
            Some(_) => {}
        }
        if entry.status != Some(DtcStatus::Pending) || held_s + 1e-9 < entry.debounce_s {
            return None;
        }
        entry.status = Some(DtcStatus::Confirmed);
        entry.occurrences = entry.occurrences.saturating_add(1);
        entry.first_confirmed_s.get_or_insert(now_s);
        entry.last_confirmed_s = Some(now_s);
        if entry.freeze_frame.is_none() {
            entry.freeze_frame = Some(frame());
        }
        if self.confirmations.len() < MAX_CONFIRMATIONS {
            self.confirmations.push((now_s, index));
        } else {
            self.confirmations_dropped += 1;
        }
        Some(entry.reaction)
    }

    /// DTCs confirmed at least once.
    pub fn confirmed_count(&self) -> usize {
        self.entries.iter().filter(|e| e.occurrences > 0).count()
    }

    /// Every entry whose condition was ever seen, in code order.
    pub fn dtcs(&self) -> Vec<DtcReport> {
        self.entries
            .iter()
            .filter_map(|e| {
                Some(DtcReport {
                    name: e.id.name(),
                    code: format!("{:#06x}", e.id.code()),
                    status: e.status?,
                    reaction: e.reaction,
                    first_seen_s: e.first_seen_s,
                    first_confirmed_s: e.first_confirmed_s,
                    last_confirmed_s: e.last_confirmed_s,
                    occurrences: e.occurrences,
                    longest_condition_s: e.longest_condition_s,
                    freeze_frame: e.freeze_frame,
                })
            })
            .collect()
    }

    /// Every debounced DTC's margin, in code order.
    pub fn margins(&self) -> Vec<MonitorMargin> {
        self.entries
            .iter()
            .filter(|e| e.debounce_s > 0.0)
            .map(|e| MonitorMargin {
                name: e.id.name(),
                debounce_s: e.debounce_s,
                longest_condition_s: e.longest_condition_s,
            })
            .collect()
    }

    /// The confirmations in time order, and how many were not logged.
    pub fn confirmations(&self) -> (Vec<Confirmation>, u64) {
        let log = self
            .confirmations
            .iter()
            .filter_map(|&(time_s, index)| {
                Some(Confirmation {
                    time_s,
                    name: self.entries.get(index)?.id.name(),
                })
            })
            .collect();
        (log, self.confirmations_dropped)
    }
}
