//! `[diagnosis]` of `ctrl.toml`: each monitor's debounce, thresholds and reaction.

use amt_core::config::{ConfigError, in_range, non_negative, positive};
use serde::{Deserialize, Serialize};

/// What the TCU does once a DTC is confirmed, mildest first. The TCU keeps the strongest
/// reaction any confirmed DTC asked for until the end of the run (a driving cycle: a real
/// TCU clears it at the next ignition), healed or not.
#[derive(
    Clone, Copy, Debug, Default, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize,
)]
#[serde(rename_all = "snake_case")]
pub enum Reaction {
    /// Nothing but the fault memory entry.
    #[default]
    Record,
    /// Scale every command by `diagnosis.derate_fraction` from now on (less current from a
    /// weak supply, so its sag under a stalled motor stays off the floor) and shift on.
    Derate,
    /// Hold the engaged gear and refuse shifts; in neutral (after an abort), one shift into
    /// the gear the schedule wants is still allowed, so the car drives home.
    LimpHome,
    /// Abort the running shift (clutch open, sleeve to neutral), let the usual abort
    /// recovery engage a gear again, then limp home.
    AbortShift,
    /// Go to neutral with the clutch open and stay there (a gear cannot be held).
    Neutral,
    /// Command 0 V to every motor and hold the sequence (the TCU's passive state).
    SafeState,
}

impl Reaction {
    /// Its name in `ctrl.toml` and the reports.
    pub fn name(self) -> &'static str {
        match self {
            Reaction::Record => "record",
            Reaction::Derate => "derate",
            Reaction::LimpHome => "limp_home",
            Reaction::AbortShift => "abort_shift",
            Reaction::Neutral => "neutral",
            Reaction::SafeState => "safe_state",
        }
    }
}

impl std::fmt::Display for Reaction {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.pad(self.name())
    }
}

/// `[diagnosis.sensor_range]`: a measurement outside what the actuator can give, or not a
/// number (a broken wire's out-of-range code).
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensorRangeConfig {
    /// Time the condition must hold before the DTC is confirmed, s.
    pub debounce_s: f64,
    /// What a confirmed DTC makes the TCU do.
    pub reaction: Reaction,
    /// Positions may lie this far beyond the lookup table's travel, m.
    pub position_margin_m: f64,
    /// Motor speeds up to this many times the no-load speed `V / k` are plausible.
    pub speed_factor: f64,
    /// Motor currents up to this many times the stall current `V / R` are plausible.
    pub current_factor: f64,
}

/// `[diagnosis.position_rate]`: a position step faster than the mechanism can move.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PositionRateConfig {
    /// Time the condition must hold before the DTC is confirmed, s.
    pub debounce_s: f64,
    /// What a confirmed DTC makes the TCU do.
    pub reaction: Reaction,
    /// A step is implausible beyond this many times the no-load travel speed.
    pub speed_factor: f64,
    /// ... plus this, for the sensor's quantization and noise, m.
    pub step_slack_m: f64,
}

/// `[diagnosis.position_motor_mismatch]`: the position sensor against the motor speed
/// integrated through the mechanism ratio.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MismatchConfig {
    /// Time the condition must hold before the DTC is confirmed, s.
    pub debounce_s: f64,
    /// What a confirmed DTC makes the TCU do.
    pub reaction: Reaction,
    /// The observer's pull towards the measured position, s: the integrated motor speed is
    /// trusted over shorter spans, the position sensor over longer ones.
    pub time_constant_s: f64,
    /// Residual (measured less observed position) beyond which the two disagree, m.
    pub threshold_m: f64,
}

/// `[diagnosis.jam]`: current too high with no motion.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct JamConfig {
    /// Time the condition must hold before the DTC is confirmed, s.
    pub debounce_s: f64,
    /// What a confirmed DTC makes the TCU do.
    pub reaction: Reaction,
    /// Current above this, `[clutch, select, shift]`, A (below the current limits the
    /// controllers hold; above what a synchronization presses with)...
    pub current_a: [f64; ipc_types::ACTUATORS],
    /// ... with the motor slower than this, rad/s.
    pub speed_rad_s: f64,
}

/// `[diagnosis.open_circuit]`: current too low with a voltage applied to a motor at rest
/// (no back-EMF to explain it; judged at rest so that a supply below nominal cannot look
/// like an open circuit).
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OpenCircuitConfig {
    /// Time the condition must hold before the DTC is confirmed, s.
    pub debounce_s: f64,
    /// What a confirmed DTC makes the TCU do.
    pub reaction: Reaction,
    /// The commanded voltage above this fraction of the supply...
    pub voltage_fraction: f64,
    /// ... with the motor slower than this, rad/s...
    pub speed_rad_s: f64,
    /// ... and the measured current below this fraction of `V / R`.
    pub measured_fraction: f64,
}

/// `[diagnosis.current_plausibility]`: the current against the voltage across the winding
/// `v = V - k w` (the armature equation `v = R i`), by least squares over a sliding window
/// (exponentially weighted sums: the `L di/dt` of the current's rises and falls averages
/// out). Too much current: the resistance `sum(v i) / sum(i^2)` below a fraction of the
/// calibrated one (or negative: a current against the command) while enough current flows
/// (shorted turns, a bridge that drives what it was not told). Too little: the conductance
/// `sum(v i) / sum(v^2)` below a fraction of `1 / R` while enough voltage is across the
/// winding (an open circuit or a dead current sense, in motion too). The back-EMF constant
/// is known only within `back_emf_tolerance` below its calibration (a hot motor's magnets
/// give less): the resistance is fitted together with the back-EMF constant in that band
/// (`u = R i + k w` by least squares), and the conductance is judged with the back-EMF in
/// the band that explains the window best, so a hot motor running fast is neither a
/// shorted nor an open one.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CurrentPlausibilityConfig {
    /// Time the condition must hold before the DTC is confirmed, s.
    pub debounce_s: f64,
    /// What a confirmed DTC makes the TCU do.
    pub reaction: Reaction,
    /// The estimator's window (time constant of its exponential weights), s.
    pub window_s: f64,
    /// Judged only while the window's RMS current is above this fraction of the stall
    /// current `V / R`...
    pub min_current_fraction: f64,
    /// ... and the resistance below this fraction of the calibrated one is too much current.
    pub resistance_fraction: f64,
    /// Judged only while the window's RMS voltage across the winding is above this
    /// fraction of the supply...
    pub min_voltage_fraction: f64,
    /// ... and the conductance below this fraction of `1 / R` is too little current.
    pub conductance_fraction: f64,
    /// The back-EMF constant may be this fraction below its calibration (0 to 0.9).
    pub back_emf_tolerance: f64,
}

/// `[diagnosis.speed_sensor_range]`: the engine, shaft and vehicle speeds as the TCU reads
/// them, not a number (a broken wire) or beyond what the driveline can turn.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SpeedSensorRangeConfig {
    /// Time the condition must hold before the DTC is confirmed, s.
    pub debounce_s: f64,
    /// What a confirmed DTC makes the TCU do.
    pub reaction: Reaction,
    /// Engine and shaft speeds up to this are plausible, rad/s.
    pub max_shaft_speed_rad_s: f64,
    /// Vehicle speeds up to this are plausible, m/s.
    pub max_vehicle_speed_mps: f64,
}

/// `[diagnosis.gear_not_held]`: in gear and idle, the shaft speeds do not have the gear's
/// ratio (the gear jumped out, or another is engaged).
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GearNotHeldConfig {
    /// Time the condition must hold before the DTC is confirmed, s.
    pub debounce_s: f64,
    /// What a confirmed DTC makes the TCU do.
    pub reaction: Reaction,
    /// Relative deviation of `w_input / w_output` from the gear's ratio beyond which the
    /// gear is not held.
    pub ratio_tolerance: f64,
    /// Judged only above this output shaft speed, rad/s (ratios are noise near standstill).
    pub min_output_speed_rad_s: f64,
}

/// `[diagnosis.under_voltage]`, `[diagnosis.over_voltage]`, `[diagnosis.low_supply]`: the
/// supply as the TCU's ADC
/// reads it beyond a limit (an unreadable supply counts as under-voltage).
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SupplyLimitConfig {
    /// Time the condition must hold before the DTC is confirmed, s.
    pub debounce_s: f64,
    /// What a confirmed DTC makes the TCU do.
    pub reaction: Reaction,
    /// The limit, V: under-voltage below it, over-voltage above it.
    pub limit_v: f64,
}

/// `[diagnosis.shift_timeout]`, `[diagnosis.engagement_blocked]`: an abort of the sequencer
/// (a phase that did not finish in its time, synchronization taking too long among them;
/// a blocked engagement after its re-synchronizations) confirmed as a DTC at once.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AbortConfig {
    /// What a confirmed DTC makes the TCU do (besides the abort itself).
    pub reaction: Reaction,
}

/// `[diagnosis]`: the TCU's monitors and fault memory.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DiagnosisConfig {
    /// Monitors run (false: no DTC is ever set, no reaction taken).
    pub enabled: bool,
    /// A confirmed DTC whose condition has been absent this long is healed, s.
    pub heal_time_s: f64,
    /// The share of each command the motors get once a DTC asked for
    /// [`Reaction::Derate`] (0, 1].
    pub derate_fraction: f64,
    /// Measurements in range.
    pub sensor_range: SensorRangeConfig,
    /// Position steps.
    pub position_rate: PositionRateConfig,
    /// Position against motor speed.
    pub position_motor_mismatch: MismatchConfig,
    /// Jammed mechanism.
    pub jam: JamConfig,
    /// Open winding or connection.
    pub open_circuit: OpenCircuitConfig,
    /// Engaged gear by the shaft speeds.
    pub gear_not_held: GearNotHeldConfig,
    /// Sequencer timeouts.
    pub shift_timeout: AbortConfig,
    /// Blocked engagements.
    pub engagement_blocked: AbortConfig,
    /// The supply's floor.
    pub under_voltage: SupplyLimitConfig,
    /// The supply's ceiling.
    pub over_voltage: SupplyLimitConfig,
    /// The supply low enough to derate.
    pub low_supply: SupplyLimitConfig,
    /// The current against the voltage across a winding.
    pub current_plausibility: CurrentPlausibilityConfig,
    /// Engine, shaft and vehicle speeds in range.
    pub speed_sensor_range: SpeedSensorRangeConfig,
}

impl DiagnosisConfig {
    /// The table the diagnosis is read from; the prefix of every key its errors name.
    pub const TABLE: &str = "diagnosis";

    /// Times finite and >= 0 (the observer's time constant > 0), thresholds and factors
    /// finite and > 0, fractions within (0, 1]; the error names the key
    /// (`diagnosis.jam.current_fraction`).
    pub fn validate(&self) -> Result<(), ConfigError> {
        let key = |table: &str, leaf: &str| format!("{}.{table}.{leaf}", Self::TABLE);
        non_negative(&format!("{}.heal_time_s", Self::TABLE), self.heal_time_s)?;
        for (table, debounce) in [
            ("sensor_range", self.sensor_range.debounce_s),
            ("position_rate", self.position_rate.debounce_s),
            (
                "position_motor_mismatch",
                self.position_motor_mismatch.debounce_s,
            ),
            ("jam", self.jam.debounce_s),
            ("open_circuit", self.open_circuit.debounce_s),
            ("gear_not_held", self.gear_not_held.debounce_s),
            ("under_voltage", self.under_voltage.debounce_s),
            ("over_voltage", self.over_voltage.debounce_s),
            ("low_supply", self.low_supply.debounce_s),
            ("current_plausibility", self.current_plausibility.debounce_s),
            ("speed_sensor_range", self.speed_sensor_range.debounce_s),
        ] {
            non_negative(&key(table, "debounce_s"), debounce)?;
        }
        let r = &self.sensor_range;
        non_negative(
            &key("sensor_range", "position_margin_m"),
            r.position_margin_m,
        )?;
        at_least_one(&key("sensor_range", "speed_factor"), r.speed_factor)?;
        at_least_one(&key("sensor_range", "current_factor"), r.current_factor)?;
        at_least_one(
            &key("position_rate", "speed_factor"),
            self.position_rate.speed_factor,
        )?;
        non_negative(
            &key("position_rate", "step_slack_m"),
            self.position_rate.step_slack_m,
        )?;
        let m = &self.position_motor_mismatch;
        positive(
            &key("position_motor_mismatch", "time_constant_s"),
            m.time_constant_s,
        )?;
        positive(
            &key("position_motor_mismatch", "threshold_m"),
            m.threshold_m,
        )?;
        for (name, current) in ipc_types::ACTUATOR_NAMES.iter().zip(self.jam.current_a) {
            positive(&format!("{}.jam.current_a.{name}", Self::TABLE), current)?;
        }
        positive(&key("jam", "speed_rad_s"), self.jam.speed_rad_s)?;
        let o = &self.open_circuit;
        fraction(&key("open_circuit", "voltage_fraction"), o.voltage_fraction)?;
        positive(&key("open_circuit", "speed_rad_s"), o.speed_rad_s)?;
        fraction(
            &key("open_circuit", "measured_fraction"),
            o.measured_fraction,
        )?;
        let w = &self.current_plausibility;
        positive(&key("current_plausibility", "window_s"), w.window_s)?;
        fraction(
            &key("current_plausibility", "min_current_fraction"),
            w.min_current_fraction,
        )?;
        fraction(
            &key("current_plausibility", "resistance_fraction"),
            w.resistance_fraction,
        )?;
        fraction(
            &key("current_plausibility", "min_voltage_fraction"),
            w.min_voltage_fraction,
        )?;
        fraction(
            &key("current_plausibility", "conductance_fraction"),
            w.conductance_fraction,
        )?;
        in_range(
            &key("current_plausibility", "back_emf_tolerance"),
            w.back_emf_tolerance,
            (0.0, 0.9),
        )?;
        let r = &self.speed_sensor_range;
        positive(
            &key("speed_sensor_range", "max_shaft_speed_rad_s"),
            r.max_shaft_speed_rad_s,
        )?;
        positive(
            &key("speed_sensor_range", "max_vehicle_speed_mps"),
            r.max_vehicle_speed_mps,
        )?;
        positive(&key("under_voltage", "limit_v"), self.under_voltage.limit_v)?;
        positive(&key("over_voltage", "limit_v"), self.over_voltage.limit_v)?;
        if self.over_voltage.limit_v <= self.under_voltage.limit_v {
            return Err(ConfigError::invalid(
                key("over_voltage", "limit_v"),
                "must be above diagnosis.under_voltage.limit_v",
            ));
        }
        let low = self.low_supply.limit_v;
        if !(low > self.under_voltage.limit_v && low < self.over_voltage.limit_v) {
            return Err(ConfigError::invalid(
                key("low_supply", "limit_v"),
                "must lie between diagnosis.under_voltage.limit_v and over_voltage.limit_v",
            ));
        }
        fraction(
            &format!("{}.derate_fraction", Self::TABLE),
            self.derate_fraction,
        )?;
        let g = &self.gear_not_held;
        fraction(&key("gear_not_held", "ratio_tolerance"), g.ratio_tolerance)?;
        positive(
            &key("gear_not_held", "min_output_speed_rad_s"),
            g.min_output_speed_rad_s,
        )
    }
}

fn fraction(key: &str, value: f64) -> Result<(), ConfigError> {
    if value > 0.0 && value <= 1.0 {
        Ok(())
    } else {
        Err(ConfigError::invalid(
            key,
            format!("must be within (0, 1], got {value}"),
        ))
    }
}

fn at_least_one(key: &str, value: f64) -> Result<(), ConfigError> {
    if value.is_finite() && value >= 1.0 {
        Ok(())
    } else {
        Err(ConfigError::invalid(
            key,
            format!("must be finite and >= 1, got {value}"),
        ))
    }
}
