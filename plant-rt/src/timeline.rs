//! A scenario's timeline of events: what happens to the plant during a run, and when.
//!
//! An event is a trigger, an action and a window. The triggers:
//! - **at a time** ([`Trigger::At`]): the first tick at or after `time_s`;
//! - **relative to a TCU phase** ([`Trigger::Phase`]): `after_s` after the `shift`-th
//!   shift (counting from 1) first shows `phase` ("20 ms after shift_in starts", "at the 2nd
//!   shift's clutch_engage"). The phase is the one the plant applies over a tick (the
//!   command's, as logged): a shift starts when it leaves `idle`, and ends when it is
//!   `idle` again;
//! - **on a signal crossing** ([`Trigger::Crossing`]): `after_s` after a signal of the
//!   plant's truth ([`Signal`]) first goes from below `threshold` to at or above it
//!   (`rises`), or from above to at or below it (`falls`). The first tick only sets the
//!   starting side: a signal that starts above a rising threshold must come down first.
//!
//! The actions:
//! - **pedals** ([`Action::Pedal`]): the driver's pedals are held at the given positions
//!   (a kickdown, a panic brake); the trace follower takes over again at the window's end;
//! - **a parameter change** ([`Action::SetPlant`]): `plant.*` keys, the same as `--set`,
//!   take the given values (a synchronizer going cold, a supply drop): the parameters of
//!   the run with these keys on top, prepared before the run starts (checked, and the
//!   integrator's step checked, so an event cannot fail mid-run), swapped in at once, the
//!   run's own swapped back at the window's end. The sensors' noise stream and history
//!   carry on across the swap. Parameters that only set the initial state (the start's
//!   temperatures) have no effect mid-run. Overlapping changes do not combine: the one that
//!   started last is in force, on top of the run's parameters;
//! - **a supply ramp** ([`Action::SupplyRamp`]): the battery's level ramps from where it
//!   is to a level over a time and stays there for the window (a charger failing, a
//!   battery discharging under load); a ramp in force wins over a `supply.voltage_v` change;
//! - **command loss** ([`Action::CommandLoss`]): the controller's commands do not reach
//!   the plant (a controller that stalls, a dead bus or gateway, as the plant sees it): the
//!   plant holds the last command and its safety logic counts each lost answer as a miss,
//!   so the safe state follows as it would on a real stall. The controller keeps running;
//! - **a sensor fault** ([`Action::Sensor`]): what the TCU measures on one channel is
//!   falsified ([`SensorFault`]: stuck, stuck at a value, offset, gain, extra noise, an
//!   open wire); the plant's truth, and the trajectory, are unchanged;
//! - **an actuator fault** ([`Action::Actuator`]): a motor's winding open (no current
//!   flows, the motor neither drives nor brakes), its H-bridge stuck at one voltage
//!   whatever is commanded (the row logs the voltage applied), its linkage jammed where
//!   it is (the motor stalls, the current rises to what the winding lets through), or the
//!   motor held hot (its resistance and torque constant at that temperature);
//! - **a driveline fault** ([`Action::Driveline`]): a gear's engagement blocked (its
//!   blocker ring does not index: the sleeve stays at ring contact however well the gear
//!   is synchronized).
//!
//! While a fault (command loss, sensor, actuator, driveline) acts, each logged row carries
//! [`FAULT_INJECTED`]; the controller never sees that bit.
//!
//! The window (`duration_s`) starts when the event fires; `None` latches the action to the
//! end of the run.
//!
//! # Timing
//!
//! The timeline is evaluated after each tick on the plant's state at its end (and once on
//! the initial state): an event that fires there acts from the next tick on, and
//! [`EventRecord::fired_at_s`] is that tick's start. Everything is in plant ticks, so the
//! timeline is deterministic in every mode and the same in-process and in lock-step.
//!
//! Plain Rust, no I/O; [`Timeline::update`] neither allocates nor panics.

use amt_core::config::{ConfigError, finite, in_range, non_negative, positive};
use ipc_types::{ACTUATOR_NAMES, ACTUATORS, Sensors, ShiftPhase};
use rand_chacha::ChaCha8Rng;
use rand_chacha::rand_core::SeedableRng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

use crate::plant::{DriverMode, GEARS, Plant, PlantVariant};
use crate::{Pedals, PlantError, PlantParams, PlantState};

/// Highest battery level a supply ramp may go to, V (a 24 V system's load dump is below).
pub const MAX_BATTERY_V: f64 = 60.0;

/// Winding temperatures an overheated motor may be given, deg C (an automotive motor's
/// range, its insulation class H limit above).
pub const MOTOR_TEMPERATURE_RANGE_C: (f64, f64) = (-40.0, 200.0);

/// Events a timeline holds at most.
pub const MAX_EVENTS: usize = 64;

/// Trajectory fault bit: an injected fault (command loss, sensor or actuator fault) acts
/// over this row's tick. Logged only: never in what the controller is sent.
pub const FAULT_INJECTED: u32 = 1 << 8;

/// A measured channel of what the TCU sees ([`Sensors`]) that a sensor fault can falsify.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SensorChannel {
    /// An actuator's position.
    Position(Actuator),
    /// An actuator's motor speed.
    MotorSpeed(Actuator),
    /// An actuator's motor current.
    Current(Actuator),
    /// Engine (clutch input side) speed.
    EngineSpeed,
    /// Input shaft speed.
    InputShaftSpeed,
    /// Output shaft speed.
    OutputShaftSpeed,
    /// Vehicle speed.
    VehicleSpeed,
    /// The supply voltage as the TCU's ADC reads it.
    SupplyVoltage,
}

/// One of the three actuators.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Actuator {
    /// The clutch's.
    Clutch,
    /// The select finger's.
    Select,
    /// The shift finger's.
    Shift,
}

impl Actuator {
    /// All three, in `[clutch, select, shift]` order.
    pub const ALL: [Actuator; ACTUATORS] = [Actuator::Clutch, Actuator::Select, Actuator::Shift];

    /// Its index in the `[clutch, select, shift]` arrays.
    pub fn index(self) -> usize {
        self as usize
    }

    /// Its name (`clutch`, `select`, `shift`).
    pub fn name(self) -> &'static str {
        ACTUATOR_NAMES
            .get(self.index())
            .copied()
            .unwrap_or_default()
    }

    /// The actuator of that name.
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|a| a.name() == name)
    }
}

impl SensorChannel {
    /// Its name in scenario files and reports (`shift_position`, `clutch_current`,
    /// `vehicle_speed`, ...).
    pub fn name(self) -> String {
        match self {
            SensorChannel::Position(a) => format!("{}_position", a.name()),
            SensorChannel::MotorSpeed(a) => format!("{}_motor_speed", a.name()),
            SensorChannel::Current(a) => format!("{}_current", a.name()),
            SensorChannel::EngineSpeed => "engine_speed".into(),
            SensorChannel::InputShaftSpeed => "input_shaft_speed".into(),
            SensorChannel::OutputShaftSpeed => "output_shaft_speed".into(),
            SensorChannel::VehicleSpeed => "vehicle_speed".into(),
            SensorChannel::SupplyVoltage => "supply_voltage".into(),
        }
    }

    /// Every channel.
    pub fn all() -> Vec<SensorChannel> {
        let mut all: Vec<SensorChannel> = Vec::new();
        for make in [
            SensorChannel::Position as fn(Actuator) -> SensorChannel,
            SensorChannel::MotorSpeed,
            SensorChannel::Current,
        ] {
            all.extend(Actuator::ALL.map(make));
        }
        all.extend([
            SensorChannel::EngineSpeed,
            SensorChannel::InputShaftSpeed,
            SensorChannel::OutputShaftSpeed,
            SensorChannel::VehicleSpeed,
            SensorChannel::SupplyVoltage,
        ]);
        all
    }

    /// The channel of that name.
    pub fn from_name(name: &str) -> Option<Self> {
        Self::all().into_iter().find(|c| c.name() == name)
    }

    /// The channel's value in `s`, in SI units (m, rad/s, A, m/s).
    fn slot(self, s: &mut Sensors) -> Option<&mut f64> {
        match self {
            SensorChannel::Position(a) => s.position_m.get_mut(a.index()),
            SensorChannel::MotorSpeed(a) => s.motor_speed_rad_s.get_mut(a.index()),
            SensorChannel::Current(a) => s.motor_current_a.get_mut(a.index()),
            SensorChannel::EngineSpeed => Some(&mut s.engine_speed_rad_s),
            SensorChannel::InputShaftSpeed => Some(&mut s.input_shaft_speed_rad_s),
            SensorChannel::OutputShaftSpeed => Some(&mut s.output_shaft_speed_rad_s),
            SensorChannel::VehicleSpeed => Some(&mut s.vehicle_speed_mps),
            SensorChannel::SupplyVoltage => Some(&mut s.supply_voltage_v),
        }
    }
}

/// How a sensor fault falsifies its channel (values in the channel's SI unit).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum SensorFault {
    /// Frozen at the value it read when the fault started.
    Stuck,
    /// Reads `value` whatever the truth.
    StuckAt {
        /// The value read.
        value: f64,
    },
    /// Reads the measurement plus `value`.
    Offset {
        /// The offset.
        value: f64,
    },
    /// Reads the measurement times `factor`.
    Gain {
        /// The factor.
        factor: f64,
    },
    /// Reads the measurement plus Gaussian noise of standard deviation `sigma` (drawn once
    /// per tick from the event's own seeded stream: reproducible).
    Noise {
        /// Standard deviation.
        sigma: f64,
    },
    /// No valid reading: a broken wire, read as not-a-number (the interface's "invalid").
    OpenWire,
    /// Reads the measurement of `delay_s` ago (whole ticks, at most [`MAX_DELAY_TICKS`]):
    /// a slow filter or a late bus signal.
    Delay {
        /// The delay, s.
        delay_s: f64,
    },
    /// An encoder whose counter cannot follow faster than `max_rate` (the channel's unit
    /// per s): counts beyond it are lost for good, so after a fast move the reading is
    /// off by the travel it missed (position channels).
    LostCounts {
        /// The fastest change the counter follows, unit/s.
        max_rate: f64,
    },
}

/// Longest [`SensorFault::Delay`] in plant ticks (1 s at 4 kHz).
pub const MAX_DELAY_TICKS: usize = 4096;

impl SensorFault {
    /// Its name in scenario files.
    pub fn name(&self) -> &'static str {
        match self {
            SensorFault::Stuck => "stuck",
            SensorFault::StuckAt { .. } => "stuck_at",
            SensorFault::Offset { .. } => "offset",
            SensorFault::Gain { .. } => "gain",
            SensorFault::Noise { .. } => "noise",
            SensorFault::OpenWire => "open_wire",
            SensorFault::Delay { .. } => "delay",
            SensorFault::LostCounts { .. } => "lost_counts",
        }
    }
}

/// How an actuator fault acts on its motor.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum ActuatorFault {
    /// The winding open: no current flows.
    OpenWinding,
    /// The linkage seized where it is when the fault starts (a jam): the motor stalls and
    /// its current rises to what the winding lets through.
    Jam,
    /// The H-bridge stuck at `voltage_v` (a command of the nominal supply, as commands
    /// are), whatever the controller commands.
    BridgeStuck {
        /// The voltage it is stuck at, V.
        voltage_v: f64,
    },
    /// The motor held at `temperature_c` (hot surroundings, a motor that has been worked
    /// hard): its winding's resistance and its magnets' torque constant at that
    /// temperature; after the window it cools by its thermal model from there.
    Overheated {
        /// The winding's temperature, deg C.
        temperature_c: f64,
    },
}

impl ActuatorFault {
    /// Its name in scenario files.
    pub fn name(&self) -> &'static str {
        match self {
            ActuatorFault::OpenWinding => "open_winding",
            ActuatorFault::Jam => "jam",
            ActuatorFault::BridgeStuck { .. } => "bridge_stuck",
            ActuatorFault::Overheated { .. } => "overheated",
        }
    }
}

/// How a driveline fault acts on a gear.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DrivelineFault {
    /// The gear's engagement is blocked: its blocker ring does not index, however well
    /// synchronized (a ring seized on its cone, teeth butting), so the sleeve stays at
    /// ring contact. A sleeve already past the ring carries on.
    EngagementBlocked,
}

impl DrivelineFault {
    /// Its name in scenario files.
    pub fn name(self) -> &'static str {
        match self {
            DrivelineFault::EngagementBlocked => "engagement_blocked",
        }
    }
}

/// A signal of the plant's truth that a crossing can trigger on.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Signal {
    /// Vehicle speed, km/h.
    VehicleSpeedKph,
    /// Vehicle speed, m/s.
    VehicleSpeedMps,
    /// Engine (clutch input side) speed, rpm.
    EngineSpeedRpm,
    /// Input shaft speed, rpm.
    InputShaftSpeedRpm,
    /// Clutch slip (input side minus output side), rad/s.
    ClutchSlipRadS,
    /// Clutch actuator position, mm.
    ClutchPositionMm,
    /// Select actuator position, mm.
    SelectPositionMm,
    /// Shift actuator position, mm.
    ShiftPositionMm,
    /// Accelerator pedal, 0..=1.
    AccelPedal,
    /// Brake pedal, 0..=1.
    BrakePedal,
    /// The engaged gear (0 = neutral).
    EngagedGear,
    /// The actuators' supply bus at the bridges, V.
    BusVoltageV,
}

impl Signal {
    /// Every signal, in the order the documentation lists them.
    pub const ALL: [Signal; 12] = [
        Signal::VehicleSpeedKph,
        Signal::VehicleSpeedMps,
        Signal::EngineSpeedRpm,
        Signal::InputShaftSpeedRpm,
        Signal::ClutchSlipRadS,
        Signal::ClutchPositionMm,
        Signal::SelectPositionMm,
        Signal::ShiftPositionMm,
        Signal::AccelPedal,
        Signal::BrakePedal,
        Signal::EngagedGear,
        Signal::BusVoltageV,
    ];

    /// The name in scenario files and reports.
    pub fn name(self) -> &'static str {
        match self {
            Signal::VehicleSpeedKph => "vehicle_speed_kph",
            Signal::VehicleSpeedMps => "vehicle_speed_mps",
            Signal::EngineSpeedRpm => "engine_speed_rpm",
            Signal::InputShaftSpeedRpm => "input_shaft_speed_rpm",
            Signal::ClutchSlipRadS => "clutch_slip_rad_s",
            Signal::ClutchPositionMm => "clutch_position_mm",
            Signal::SelectPositionMm => "select_position_mm",
            Signal::ShiftPositionMm => "shift_position_mm",
            Signal::AccelPedal => "accel_pedal",
            Signal::BrakePedal => "brake_pedal",
            Signal::EngagedGear => "engaged_gear",
            Signal::BusVoltageV => "bus_voltage_v",
        }
    }

    /// The signal of that name.
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|s| s.name() == name)
    }

    /// Its value in `state`.
    pub fn value(self, state: &PlantState) -> f64 {
        const RPM_PER_RAD_S: f64 = 60.0 / std::f64::consts::TAU;
        let mm = |a: usize| {
            state
                .actuators
                .get(a)
                .map_or(f64::NAN, |x| x.position_m * 1e3)
        };
        match self {
            Signal::VehicleSpeedKph => state.vehicle.speed_mps * 3.6,
            Signal::VehicleSpeedMps => state.vehicle.speed_mps,
            Signal::EngineSpeedRpm => state.shafts.engine_rad_s * RPM_PER_RAD_S,
            Signal::InputShaftSpeedRpm => state.shafts.input_rad_s * RPM_PER_RAD_S,
            Signal::ClutchSlipRadS => state.clutch.slip_rad_s,
            Signal::ClutchPositionMm => mm(0),
            Signal::SelectPositionMm => mm(1),
            Signal::ShiftPositionMm => mm(2),
            Signal::AccelPedal => state.driver.pedals.accel,
            Signal::BrakePedal => state.driver.pedals.brake,
            Signal::EngagedGear => f64::from(state.shafts.engaged_gear),
            Signal::BusVoltageV => state.bus_voltage_v,
        }
    }
}

/// Which way a signal must cross its threshold.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Direction {
    /// From below the threshold to at or above it.
    Rises,
    /// From above the threshold to at or below it.
    Falls,
}

/// When an event fires.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum Trigger {
    /// At the first tick at or after `time_s`.
    At {
        /// Simulated time, s.
        time_s: f64,
    },
    /// `after_s` after the `shift`-th shift first shows `phase`.
    Phase {
        /// The TCU phase.
        phase: ShiftPhase,
        /// Which shift, counting from 1.
        shift: u32,
        /// Delay after the phase started, s.
        after_s: f64,
    },
    /// `after_s` after `signal` first crosses `threshold` in `direction`.
    Crossing {
        /// The signal.
        signal: Signal,
        /// Which way.
        direction: Direction,
        /// The threshold, in the signal's unit.
        threshold: f64,
        /// Delay after the crossing, s.
        after_s: f64,
    },
}

impl Trigger {
    /// A one-line description (`at 1.5 s`, `20 ms after shift 1's shift_in`,
    /// `vehicle_speed_kph rises to 30`).
    pub fn describe(&self) -> String {
        let after = |s: f64| {
            if s > 0.0 {
                format!("{} ms after ", fmt_ms(s))
            } else {
                String::from("at ")
            }
        };
        match *self {
            Trigger::At { time_s } => format!("at {time_s} s"),
            Trigger::Phase {
                phase,
                shift,
                after_s,
            } => format!("{}shift {shift}'s {}", after(after_s), phase.name()),
            Trigger::Crossing {
                signal,
                direction,
                threshold,
                after_s,
            } => {
                let verb = match direction {
                    Direction::Rises => "rises to",
                    Direction::Falls => "falls to",
                };
                let delay = if after_s > 0.0 {
                    format!(" (+{} ms)", fmt_ms(after_s))
                } else {
                    String::new()
                };
                format!("{} {verb} {threshold}{delay}", signal.name())
            }
        }
    }
}

fn fmt_ms(s: f64) -> String {
    let ms = s * 1e3;
    if (ms - ms.round()).abs() < 1e-9 {
        format!("{}", ms.round())
    } else {
        format!("{ms}")
    }
}

/// What an event does while it is active.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum Action {
    /// The driver's pedals held at these positions (0..=1).
    Pedal {
        /// Accelerator.
        accel: f64,
        /// Brake.
        brake: f64,
    },
    /// Plant parameters changed: `key=value` pairs of the `plant` document (as `--set`
    /// takes them without the `plant.` prefix), in order.
    SetPlant {
        /// The overrides.
        sets: Vec<String>,
    },
    /// The battery's level ramps linearly from where it is when the event fires to `to_v`
    /// over `over_s` (0: a step), then stays there to the window's end; afterwards the
    /// battery is back at `supply.voltage_v` at once.
    SupplyRamp {
        /// The level it ramps to, V.
        to_v: f64,
        /// How long the ramp takes, s.
        over_s: f64,
    },
    /// The controller's commands do not reach the plant.
    CommandLoss,
    /// A sensor channel falsified.
    Sensor {
        /// Which channel.
        channel: SensorChannel,
        /// How.
        fault: SensorFault,
    },
    /// An actuator's motor or bridge failed.
    Actuator {
        /// Which actuator.
        actuator: Actuator,
        /// How.
        fault: ActuatorFault,
    },
    /// A gear of the gearbox failed.
    Driveline {
        /// Which gear, 1..=5.
        gear: i32,
        /// How.
        fault: DrivelineFault,
    },
}

impl Action {
    /// The action's name in scenario files and reports.
    pub fn name(&self) -> &'static str {
        match self {
            Action::Pedal { .. } => "pedal",
            Action::SetPlant { .. } => "set",
            Action::SupplyRamp { .. } => "supply_ramp",
            Action::CommandLoss => "command_loss",
            Action::Sensor { .. } => "sensor",
            Action::Actuator { .. } => "actuator",
            Action::Driveline { .. } => "driveline",
        }
    }

    /// What it does, in a few words (`accel 1, brake 0`, `supply.voltage_v=16`,
    /// `shift_position stuck`, `shift bridge_stuck at 6 V`).
    pub fn describe(&self) -> String {
        match self {
            Action::Pedal { accel, brake } => format!("accel {accel}, brake {brake}"),
            Action::SetPlant { sets } => sets.join(", "),
            Action::SupplyRamp { to_v, over_s } => {
                format!("battery to {to_v} V over {} ms", fmt_ms(*over_s))
            }
            Action::CommandLoss => "commands lost at the plant".to_owned(),
            Action::Sensor { channel, fault } => {
                let amount = match *fault {
                    SensorFault::StuckAt { value } | SensorFault::Offset { value } => {
                        format!(" {value}")
                    }
                    SensorFault::Gain { factor } => format!(" x{factor}"),
                    SensorFault::Noise { sigma } => format!(" sigma {sigma}"),
                    SensorFault::Delay { delay_s } => format!(" {delay_s} s"),
                    SensorFault::LostCounts { max_rate } => format!(" above {max_rate}/s"),
                    SensorFault::Stuck | SensorFault::OpenWire => String::new(),
                };
                format!("{} {}{amount}", channel.name(), fault.name())
            }
            Action::Actuator { actuator, fault } => match fault {
                ActuatorFault::OpenWinding => format!("{} open_winding", actuator.name()),
                ActuatorFault::Jam => format!("{} jam", actuator.name()),
                ActuatorFault::BridgeStuck { voltage_v } => {
                    format!("{} bridge_stuck at {voltage_v} V", actuator.name())
                }
                ActuatorFault::Overheated { temperature_c } => {
                    format!("{} overheated at {temperature_c} degC", actuator.name())
                }
            },
            Action::Driveline { gear, fault } => format!("gear {gear} {}", fault.name()),
        }
    }

    /// Whether it is an injected fault (marked [`FAULT_INJECTED`] in the rows).
    pub fn is_fault(&self) -> bool {
        matches!(
            self,
            Action::CommandLoss
                | Action::Sensor { .. }
                | Action::Actuator { .. }
                | Action::Driveline { .. }
        )
    }
}

/// One event of a timeline.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EventSpec {
    /// Name in the report (unique in a timeline).
    pub name: String,
    /// When it fires.
    pub trigger: Trigger,
    /// What it does.
    pub action: Action,
    /// How long it acts, s; `None` = to the end of the run.
    pub duration_s: Option<f64>,
}

impl EventSpec {
    /// Checks the numbers; errors are named `<prefix>.<key>` (e.g. `event[2].after_s`).
    pub fn validate(&self, prefix: &str) -> Result<(), ConfigError> {
        let key = |k: &str| format!("{prefix}.{k}");
        if self.name.trim().is_empty() {
            return Err(ConfigError::invalid(key("name"), "must not be empty"));
        }
        match self.trigger {
            Trigger::At { time_s } => non_negative(&key("at_s"), time_s)?,
            Trigger::Phase { shift, after_s, .. } => {
                if shift == 0 {
                    return Err(ConfigError::invalid(key("shift"), "counts from 1"));
                }
                non_negative(&key("after_s"), after_s)?;
            }
            Trigger::Crossing {
                threshold, after_s, ..
            } => {
                finite(&key("threshold"), threshold)?;
                non_negative(&key("after_s"), after_s)?;
            }
        }
        if let Some(d) = self.duration_s {
            positive(&key("for_s"), d)?;
        }
        match &self.action {
            Action::Pedal { accel, brake } => {
                in_range(&key("pedal.accel"), *accel, (0.0, 1.0))?;
                in_range(&key("pedal.brake"), *brake, (0.0, 1.0))?;
            }
            Action::SetPlant { sets } if sets.is_empty() => {
                return Err(ConfigError::invalid(key("set"), "names no parameter"));
            }
            Action::Sensor { fault, .. } => match *fault {
                SensorFault::StuckAt { value } | SensorFault::Offset { value } => {
                    finite(&key("sensor.value"), value)?;
                }
                SensorFault::Gain { factor } => finite(&key("sensor.factor"), factor)?,
                SensorFault::Noise { sigma } => positive(&key("sensor.sigma"), sigma)?,
                SensorFault::Delay { delay_s } => positive(&key("sensor.delay_s"), delay_s)?,
                SensorFault::LostCounts { max_rate } => {
                    positive(&key("sensor.max_rate"), max_rate)?;
                }
                SensorFault::Stuck | SensorFault::OpenWire => {}
            },
            Action::Actuator {
                fault: ActuatorFault::BridgeStuck { voltage_v },
                ..
            } => finite(&key("actuator.voltage_v"), *voltage_v)?,
            Action::Actuator {
                fault: ActuatorFault::Overheated { temperature_c },
                ..
            } => in_range(
                &key("actuator.temperature_c"),
                *temperature_c,
                MOTOR_TEMPERATURE_RANGE_C,
            )?,
            Action::SupplyRamp { to_v, over_s } => {
                in_range(&key("supply_ramp.to_v"), *to_v, (0.0, MAX_BATTERY_V))?;
                non_negative(&key("supply_ramp.over_s"), *over_s)?;
            }
            Action::Driveline { gear, .. } => {
                if !(1..=5).contains(gear) {
                    return Err(ConfigError::invalid(
                        key("driveline.gear"),
                        format!("must be a gear 1 to 5, got {gear}"),
                    ));
                }
            }
            Action::SetPlant { .. } | Action::CommandLoss | Action::Actuator { .. } => {}
        }
        Ok(())
    }
}

/// What became of one event, for the report.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EventRecord {
    /// The event's name.
    pub name: String,
    /// The action's name ([`Action::name`]).
    pub action: String,
    /// What the action does ([`Action::describe`]).
    pub detail: String,
    /// The trigger, described ([`Trigger::describe`]).
    pub trigger: String,
    /// When it started to act, s (`None`: it never fired).
    pub fired_at_s: Option<f64>,
    /// The plant tick it started to act at.
    pub fired_tick: Option<u64>,
    /// When its window ended, s (`None`: never fired, or active to the end).
    pub ended_at_s: Option<f64>,
    /// Commands lost to it (command loss only).
    pub commands_lost: u64,
}

/// A timeline could not be built.
#[derive(Debug, thiserror::Error)]
pub enum TimelineError {
    /// An event is invalid (the error names its key).
    #[error(transparent)]
    Invalid(#[from] ConfigError),
    /// More events than [`MAX_EVENTS`].
    #[error("{0} events: at most {MAX_EVENTS}")]
    TooMany(usize),
    /// A parameter change's parameters do not make a plant at this step.
    #[error("event `{event}`: {source}")]
    Plant {
        /// The event's name.
        event: String,
        /// Why (boxed: the error stays small on the good path).
        source: Box<PlantError>,
    },
    /// A parameter change's parameters were not given (a caller's error).
    #[error("event `{0}` changes parameters but none were prepared for it")]
    Unprepared(String),
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum Progress {
    /// Waiting for its trigger.
    Waiting,
    /// Triggered; acts from `at_s` on.
    Due { at_s: f64 },
    /// Acting until `until_s` (infinite: latched).
    Active { until_s: f64 },
    /// Over.
    Done,
}

#[derive(Clone, Debug)]
struct LiveEvent {
    spec: EventSpec,
    progress: Progress,
    /// The signal's value at the last evaluation (crossings).
    last_value: f64,
    /// Start order among the events (which change or pedal is the latest).
    started_order: u64,
    /// A parameter change's plant parts; the run's own while this change is in force.
    variant: Option<PlantVariant>,
    /// A stuck sensor's frozen reading; a supply ramp's starting level, V.
    held: f64,
    /// A noisy sensor's stream (seeded by the event's place in the timeline).
    rng: ChaCha8Rng,
    /// A delayed sensor's past readings: a ring of delay + 1 ticks, written every tick
    /// from the start of the run.
    history: Vec<f64>,
    history_next: usize,
    /// An encoder losing counts: the measurement at the last tick.
    last_measured: f64,
    record: EventRecord,
}

/// The events of a run and what they have done. Built at start-up (allocates), then
/// [`Timeline::update`]d after every tick (does not).
#[derive(Clone, Debug, Default)]
pub struct Timeline {
    events: Vec<LiveEvent>,
    /// Shifts started so far (phase left idle).
    shifts_started: u32,
    in_shift: bool,
    /// The phase seen at the last evaluation, to find where one starts.
    last_phase: ShiftPhase,
    starts: u64,
    /// The event whose parameter change is in force.
    parameters_of: Option<usize>,
    pedals_of: Option<usize>,
    /// What the TCU sees this tick when a sensor fault acts (`None`: the plant's
    /// measurement as it is).
    falsified: Option<Sensors>,
    /// Whether an injected fault acts this tick.
    fault_active: bool,
    /// The plant's tick, s.
    dt_s: f64,
}

/// The noise streams' base seed (each event's is this xor its index).
const NOISE_SEED: u64 = 0x5e45_0a5e_fa17_0000;

impl Timeline {
    /// A timeline of `specs` for a plant stepped by `dt_s`; `parameters[i]` holds the
    /// parameters of event `i` if it changes them (`None` otherwise): the run's with its
    /// keys on top, which the caller layers (see [`plant_sets`]). Checks every event and
    /// prepares each change (its integrator step checked at `dt_s`).
    pub fn new(
        specs: &[EventSpec],
        parameters: Vec<Option<PlantParams>>,
        dt_s: f64,
    ) -> Result<Self, TimelineError> {
        if specs.len() > MAX_EVENTS {
            return Err(TimelineError::TooMany(specs.len()));
        }
        let mut parameters = parameters.into_iter();
        let mut events = Vec::with_capacity(specs.len());
        for (i, spec) in specs.iter().enumerate() {
            spec.validate(&format!("event[{i}]"))?;
            if specs[..i].iter().any(|s| s.name == spec.name) {
                return Err(ConfigError::invalid(
                    format!("event[{i}].name"),
                    format!("`{}` names an earlier event too", spec.name),
                )
                .into());
            }
            let params = parameters.next().flatten();
            let variant = match (&spec.action, params) {
                (Action::SetPlant { .. }, Some(p)) => {
                    let plant_error = |source| TimelineError::Plant {
                        event: spec.name.clone(),
                        source: Box::new(source),
                    };
                    p.check_step(dt_s).map_err(plant_error)?;
                    Some(PlantVariant::new(&p).map_err(plant_error)?)
                }
                (Action::SetPlant { .. }, None) => {
                    return Err(TimelineError::Unprepared(spec.name.clone()));
                }
                _ => None,
            };
            let delay_ticks = match spec.action {
                Action::Sensor {
                    fault: SensorFault::Delay { delay_s },
                    ..
                } => delay_in_ticks(delay_s, dt_s, &format!("event[{i}].sensor.delay_s"))?,
                _ => 0,
            };
            events.push(LiveEvent {
                history: vec![f64::NAN; delay_ticks + usize::from(delay_ticks > 0)],
                history_next: 0,
                last_measured: f64::NAN,
                record: EventRecord {
                    name: spec.name.clone(),
                    action: spec.action.name().to_owned(),
                    detail: spec.action.describe(),
                    trigger: spec.trigger.describe(),
                    fired_at_s: None,
                    fired_tick: None,
                    ended_at_s: None,
                    commands_lost: 0,
                },
                spec: spec.clone(),
                progress: Progress::Waiting,
                last_value: f64::NAN,
                started_order: 0,
                variant,
                held: f64::NAN,
                rng: ChaCha8Rng::seed_from_u64(NOISE_SEED ^ i as u64),
            });
        }
        Ok(Self {
            events,
            dt_s,
            ..Self::default()
        })
    }

    /// Evaluates the triggers on `plant`'s state (at the start of tick `tick`), with
    /// `phase` the phase applied over the tick that just ended and `dt_s` the tick; fires
    /// and ends events and applies their actions to `plant`. Allocation-free.
    pub fn update(&mut self, plant: &mut Plant, phase: ShiftPhase, tick: u64, dt_s: f64) {
        if self.events.is_empty() {
            return;
        }
        let now_s = plant.time_s();
        // The phase was applied over the tick that started one step ago.
        let phase_start_s = now_s - dt_s;
        let shift_began = phase != ShiftPhase::Idle && !self.in_shift;
        if shift_began {
            self.shifts_started += 1;
        }
        self.in_shift = phase != ShiftPhase::Idle;
        let phase_began = shift_began || phase != self.last_phase;
        self.last_phase = phase;
        // Half a tick of tolerance: a time given as a multiple of the tick fires at it.
        let reached = |at_s: f64| now_s + 0.5 * dt_s >= at_s;
        let mut changed = false;
        for event in &mut self.events {
            if event.progress == Progress::Waiting {
                event.progress = match event.spec.trigger {
                    Trigger::At { time_s } => Progress::Due { at_s: time_s },
                    Trigger::Phase {
                        phase: wanted,
                        shift,
                        after_s,
                    } if phase_began && phase == wanted && self.shifts_started == shift => {
                        Progress::Due {
                            at_s: phase_start_s + after_s,
                        }
                    }
                    Trigger::Crossing {
                        signal,
                        direction,
                        threshold,
                        after_s,
                    } => {
                        let value = signal.value(plant.state());
                        let before = std::mem::replace(&mut event.last_value, value);
                        let crossed = match direction {
                            Direction::Rises => before < threshold && value >= threshold,
                            Direction::Falls => before > threshold && value <= threshold,
                        };
                        if crossed {
                            Progress::Due {
                                at_s: now_s + after_s,
                            }
                        } else {
                            Progress::Waiting
                        }
                    }
                    Trigger::Phase { .. } => Progress::Waiting,
                };
            }
            match event.progress {
                Progress::Due { at_s } if reached(at_s) => {
                    if let Action::Sensor { channel, .. } = event.spec.action {
                        let mut seen = plant.sensors();
                        event.held = channel.slot(&mut seen).map_or(f64::NAN, |v| *v);
                        // A counter losing counts starts from this reading.
                        event.last_measured = event.held;
                    }
                    if let Action::SupplyRamp { .. } = event.spec.action {
                        event.held = plant.battery_voltage_v();
                    }
                    self.starts += 1;
                    event.started_order = self.starts;
                    event.record.fired_at_s = Some(now_s);
                    event.record.fired_tick = Some(tick);
                    let until_s = event.spec.duration_s.map_or(f64::INFINITY, |d| now_s + d);
                    event.progress = Progress::Active { until_s };
                    changed = true;
                }
                Progress::Active { until_s } if reached(until_s) => {
                    event.record.ended_at_s = Some(now_s);
                    event.progress = Progress::Done;
                    changed = true;
                }
                _ => {}
            }
        }
        if changed {
            self.apply(plant);
        }
        self.ramp_supply(plant, now_s);
        self.heat_windings(plant);
        self.falsify(plant);
    }

    /// The windings of overheated motors at their temperature for the coming tick.
    fn heat_windings(&self, plant: &mut Plant) {
        for action in self.active_actions() {
            if let Action::Actuator {
                actuator,
                fault: ActuatorFault::Overheated { temperature_c },
            } = action
                && let Some(a) = plant.state_mut().actuators.get_mut(actuator.index())
            {
                a.winding_temperature_c = *temperature_c;
            }
        }
    }

    /// The actions of the events acting now, in timeline order.
    fn active_actions(&self) -> impl Iterator<Item = &Action> + '_ {
        self.events
            .iter()
            .filter(|e| matches!(e.progress, Progress::Active { .. }))
            .map(|e| &e.spec.action)
    }

    /// The battery's level under the latest-started supply ramp in force (none: the
    /// parameters' `supply.voltage_v`).
    fn ramp_supply(&self, plant: &mut Plant, now_s: f64) {
        let ramp = self
            .latest_active(|a| matches!(a, Action::SupplyRamp { .. }))
            .and_then(|i| self.events.get(i));
        let level = ramp.and_then(|e| {
            let Action::SupplyRamp { to_v, over_s } = e.spec.action else {
                return None;
            };
            let since_s = now_s - e.record.fired_at_s?;
            let done = if over_s > 0.0 {
                (since_s / over_s).clamp(0.0, 1.0)
            } else {
                1.0
            };
            Some(e.held + (to_v - e.held) * done)
        });
        plant.set_battery_override(level);
    }

    /// What the TCU sees this tick under the active sensor faults, in timeline order.
    fn falsify(&mut self, plant: &Plant) {
        self.fault_active = false;
        let measured = plant.sensors();
        let mut seen = measured;
        let mut any_sensor = false;
        let max_step = |rate: f64| rate * self.dt_s;
        for e in &mut self.events {
            // A delay and a counter need the channel's past, fault or not.
            if let Action::Sensor { channel, fault } = e.spec.action {
                let mut now = measured;
                let value = channel.slot(&mut now).map_or(f64::NAN, |v| *v);
                remember(e, fault, value, max_step);
            }
            if !matches!(e.progress, Progress::Active { .. }) {
                continue;
            }
            self.fault_active |= e.spec.action.is_fault();
            let Action::Sensor { channel, fault } = e.spec.action else {
                continue;
            };
            any_sensor = true;
            if let Some(v) = channel.slot(&mut seen) {
                *v = match fault {
                    SensorFault::Stuck => e.held,
                    SensorFault::StuckAt { value } => value,
                    SensorFault::Offset { value } => *v + value,
                    SensorFault::Gain { factor } => *v * factor,
                    SensorFault::Noise { sigma } => {
                        let z: f64 = StandardNormal.sample(&mut e.rng);
                        *v + sigma * z
                    }
                    SensorFault::OpenWire => f64::NAN,
                    SensorFault::Delay { .. } => {
                        e.history.get(e.history_next).copied().unwrap_or(*v)
                    }
                    SensorFault::LostCounts { .. } => e.held,
                };
            }
        }
        self.falsified = any_sensor.then_some(seen);
    }

    /// What the TCU sees this tick: the plant's measurement, falsified by the active
    /// sensor faults.
    pub fn sensors(&self, plant: &Plant) -> Sensors {
        self.falsified.unwrap_or_else(|| plant.sensors())
    }

    /// Whether an injected fault acts over the coming tick ([`FAULT_INJECTED`]).
    pub fn fault_active(&self) -> bool {
        self.fault_active
    }

    /// The voltages and bridge states applied over the coming tick as the active actuator
    /// faults change them: an open winding's bridge off, a stuck bridge's voltage.
    pub fn actuate(&self, voltage_v: &mut [f64; ACTUATORS], bridge_off: &mut [bool; ACTUATORS]) {
        for action in self.active_actions() {
            if let Action::Actuator { actuator, fault } = *action {
                let a = actuator.index();
                match fault {
                    ActuatorFault::OpenWinding => {
                        if let Some(off) = bridge_off.get_mut(a) {
                            *off = true;
                        }
                    }
                    ActuatorFault::BridgeStuck { voltage_v: stuck_v } => {
                        if let Some(v) = voltage_v.get_mut(a) {
                            *v = stuck_v;
                        }
                    }
                    // Held by the plant itself (see `apply`), or its state (`update`).
                    ActuatorFault::Jam | ActuatorFault::Overheated { .. } => {}
                }
            }
        }
    }

    /// The latest-started active event with an action of `kind`'s sort.
    fn latest_active(&self, matches: impl Fn(&Action) -> bool) -> Option<usize> {
        self.events
            .iter()
            .enumerate()
            .filter(|(_, e)| {
                matches!(e.progress, Progress::Active { .. }) && matches(&e.spec.action)
            })
            .max_by_key(|(_, e)| e.started_order)
            .map(|(i, _)| i)
    }

    /// Puts the actions in force on `plant`: the latest pedal hold and parameter change.
    fn apply(&mut self, plant: &mut Plant) {
        let pedals = self.latest_active(|a| matches!(a, Action::Pedal { .. }));
        if pedals != self.pedals_of {
            self.pedals_of = pedals;
            let mode = match pedals
                .and_then(|i| self.events.get(i))
                .map(|e| &e.spec.action)
            {
                Some(Action::Pedal { accel, brake }) => DriverMode::Fixed(Pedals {
                    accel: *accel,
                    brake: *brake,
                }),
                _ => DriverMode::FollowTrace,
            };
            plant.set_driver_mode(mode);
        }
        let mut seized = [false; ACTUATORS];
        let mut blocked = [false; GEARS];
        for action in self.active_actions() {
            let flag = match *action {
                Action::Actuator {
                    actuator,
                    fault: ActuatorFault::Jam,
                } => seized.get_mut(actuator.index()),
                Action::Driveline {
                    gear,
                    fault: DrivelineFault::EngagementBlocked,
                } => usize::try_from(gear - 1)
                    .ok()
                    .and_then(|k| blocked.get_mut(k)),
                _ => None,
            };
            if let Some(flag) = flag {
                *flag = true;
            }
        }
        plant.set_linkages_seized(seized);
        plant.set_engagements_blocked(blocked);
        let parameters = self.latest_active(|a| matches!(a, Action::SetPlant { .. }));
        if parameters != self.parameters_of {
            // Back to the run's own parts first (they sit in the change in force), then
            // the new change's: one swap each, no allocation.
            for index in [self.parameters_of, parameters].into_iter().flatten() {
                if let Some(variant) = self.events.get_mut(index).and_then(|e| e.variant.as_mut()) {
                    plant.swap_variant(variant);
                }
            }
            self.parameters_of = parameters;
        }
    }

    /// Whether the controller's commands are lost at this tick (a command-loss event is
    /// active); counts the loss against it when `count` (a command was due).
    pub fn command_lost(&mut self, count: bool) -> bool {
        let lost = self.latest_active(|a| matches!(a, Action::CommandLoss));
        if let (Some(i), true) = (lost, count)
            && let Some(e) = self.events.get_mut(i)
        {
            e.record.commands_lost += 1;
        }
        lost.is_some()
    }

    /// What each event did so far, in the timeline's order.
    pub fn records(&self) -> Vec<EventRecord> {
        self.events.iter().map(|e| e.record.clone()).collect()
    }
}

/// Keeps a delayed sensor's ring and an encoder's count up to date with this tick's
/// measurement `value`: the ring's next slot then holds the reading of `delay_ticks` ago;
/// a counter losing counts (its reading in `held` once active, from the value at its start)
/// follows the change by at most `max_step(max_rate)`.
fn remember(e: &mut LiveEvent, fault: SensorFault, value: f64, max_step: impl Fn(f64) -> f64) {
    match fault {
        SensorFault::Delay { .. } => {
            let len = e.history.len();
            if let Some(slot) = e.history.get_mut(e.history_next) {
                *slot = value;
            }
            if len > 0 {
                e.history_next = (e.history_next + 1) % len;
            }
        }
        SensorFault::LostCounts { max_rate } => {
            if matches!(e.progress, Progress::Active { .. }) && e.last_measured.is_finite() {
                let limit = max_step(max_rate);
                e.held += (value - e.last_measured).clamp(-limit, limit);
            }
            e.last_measured = value;
        }
        _ => {}
    }
}

/// A delay in whole plant ticks: at least one, at most [`MAX_DELAY_TICKS`].
fn delay_in_ticks(delay_s: f64, dt_s: f64, key: &str) -> Result<usize, TimelineError> {
    let ticks = (delay_s / dt_s).round();
    if ticks >= 1.0 && ticks <= MAX_DELAY_TICKS as f64 {
        Ok(ticks as usize)
    } else {
        Err(ConfigError::invalid(
            key,
            format!("must be 1 to {MAX_DELAY_TICKS} plant ticks of {dt_s} s, got {delay_s} s"),
        )
        .into())
    }
}

/// The `--set` overrides of a parameter change: `plant.<key>=<value>` for each of its
/// pairs, in order, to layer on the run's own (later ones win). Empty for other actions.
pub fn plant_sets(spec: &EventSpec) -> Result<Vec<amt_core::config::SetOverride>, ConfigError> {
    match &spec.action {
        Action::SetPlant { sets } => sets
            .iter()
            .map(|s| {
                format!("{}.{s}", amt_core::config::documents::PLANT)
                    .parse()
                    .map_err(|e: amt_core::config::SetError| {
                        ConfigError::invalid(format!("event `{}`.set", spec.name), e.reason)
                    })
            })
            .collect(),
        _ => Ok(Vec::new()),
    }
}

/// The parameters of each event of `specs` that changes them (`None` for the others):
/// `load` layers an event's overrides ([`plant_sets`]) on the run's own and loads them, as
/// the run's parameters were loaded; its error names the document and key.
pub fn event_parameters<E: From<amt_core::config::DocumentError>>(
    specs: &[EventSpec],
    mut load: impl FnMut(&[amt_core::config::SetOverride]) -> Result<PlantParams, E>,
) -> Result<Vec<Option<PlantParams>>, E> {
    specs
        .iter()
        .map(|spec| match spec.action {
            Action::SetPlant { .. } => {
                let sets = plant_sets(spec)
                    .map_err(|e| E::from(e.in_document(amt_core::config::documents::PLANT)))?;
                load(&sets).map(Some)
            }
            _ => Ok(None),
        })
        .collect()
}
