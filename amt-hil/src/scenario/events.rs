//! A scenario file's `[[event]]` entries: the timeline ([`plant_rt::timeline`]) as a user
//! writes it, each entry one trigger and one action, every error naming `event[i].<key>`.

use amt_core::config::{ConfigError, Document, SetOverride, documents};
use ipc_types::ShiftPhase;
use plant_rt::PlantParams;
use plant_rt::timeline::{
    Action, Actuator, ActuatorFault, Direction, DrivelineFault, EventSpec, MAX_EVENTS,
    SensorChannel, SensorFault, Signal, Trigger,
};
use serde::Deserialize;

use super::ScenarioError;
use super::file::{Origin, flatten};

/// One `[[event]]` as written.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct EventFile {
    name: Option<String>,
    at_s: Option<f64>,
    phase: Option<String>,
    shift: Option<u32>,
    after_s: Option<f64>,
    signal: Option<String>,
    rises_to: Option<f64>,
    falls_to: Option<f64>,
    for_s: Option<f64>,
    pedal: Option<PedalFile>,
    set: Option<toml::Table>,
    command_loss: Option<bool>,
    sensor: Option<SensorFile>,
    actuator: Option<ActuatorFile>,
    driveline: Option<DrivelineFile>,
    supply_ramp: Option<SupplyRampFile>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SensorFile {
    channel: String,
    fault: String,
    value: Option<f64>,
    factor: Option<f64>,
    sigma: Option<f64>,
    delay_s: Option<f64>,
    max_rate: Option<f64>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ActuatorFile {
    actuator: String,
    fault: String,
    voltage_v: Option<f64>,
    temperature_c: Option<f64>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SupplyRampFile {
    to_v: f64,
    #[serde(default)]
    over_s: f64,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct DrivelineFile {
    gear: i32,
    fault: String,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct PedalFile {
    #[serde(default)]
    accel: f64,
    #[serde(default)]
    brake: f64,
}

/// The timeline of `raw`, checked: one trigger and one action each, names unique, a
/// parameter change's keys loaded on top of the scenario's `sets` (so a misspelt key or a
/// bad value is refused here, by its key).
pub(super) fn timeline(
    raw: &[EventFile],
    sets: &[SetOverride],
    origin: Origin<'_>,
) -> Result<Vec<EventSpec>, ScenarioError> {
    if raw.len() > MAX_EVENTS {
        return Err(origin.invalid("event", format!("at most {MAX_EVENTS} events")));
    }
    let mut out: Vec<EventSpec> = Vec::with_capacity(raw.len());
    for (i, e) in raw.iter().enumerate() {
        let at = |field: &str| format!("event[{i}].{field}");
        let action = action(e, sets, origin, &at)?;
        let name = e
            .name
            .clone()
            .unwrap_or_else(|| format!("{}-{}", action.name(), i + 1));
        if out.iter().any(|o| o.name == name) {
            return Err(origin.invalid(&at("name"), format!("`{name}` names an earlier event")));
        }
        let spec = EventSpec {
            name,
            trigger: trigger(e, origin, &at)?,
            action,
            duration_s: e.for_s,
        };
        spec.validate(&format!("event[{i}]")).map_err(|err| {
            let message = match &err {
                ConfigError::Parse { message, .. } => message.clone(),
                ConfigError::Invalid { reason, .. } => reason.clone(),
            };
            origin.invalid(err.key(), message)
        })?;
        out.push(spec);
    }
    Ok(out)
}

fn trigger(
    e: &EventFile,
    origin: Origin<'_>,
    at: &dyn Fn(&str) -> String,
) -> Result<Trigger, ScenarioError> {
    let after_s = e.after_s.unwrap_or(0.0);
    match (e.at_s, &e.phase, &e.signal) {
        (Some(time_s), None, None) => {
            if e.after_s.is_some() || e.shift.is_some() {
                return Err(origin.invalid(
                    &at(if e.shift.is_some() {
                        "shift"
                    } else {
                        "after_s"
                    }),
                    "belongs to a phase or signal trigger, not to at_s",
                ));
            }
            Ok(Trigger::At { time_s })
        }
        (None, Some(phase), None) => {
            let phase = ShiftPhase::ALL
                .into_iter()
                .find(|p| p.name() == phase)
                .ok_or_else(|| {
                    let names: Vec<&str> = ShiftPhase::ALL.iter().map(|p| p.name()).collect();
                    origin.invalid(
                        &at("phase"),
                        format!("`{phase}` is not a phase (one of {})", names.join(", ")),
                    )
                })?;
            Ok(Trigger::Phase {
                phase,
                shift: e.shift.unwrap_or(1),
                after_s,
            })
        }
        (None, None, Some(signal)) => {
            let signal = Signal::from_name(signal).ok_or_else(|| {
                let names: Vec<&str> = Signal::ALL.iter().map(|s| s.name()).collect();
                origin.invalid(
                    &at("signal"),
                    format!("`{signal}` is not a signal (one of {})", names.join(", ")),
                )
            })?;
            if e.shift.is_some() {
                return Err(origin.invalid(&at("shift"), "belongs to a phase trigger"));
            }
            let (direction, threshold) = match (e.rises_to, e.falls_to) {
                (Some(t), None) => (Direction::Rises, t),
                (None, Some(t)) => (Direction::Falls, t),
                _ => {
                    return Err(
                        origin.invalid(&at("signal"), "give exactly one of rises_to, falls_to")
                    );
                }
            };
            Ok(Trigger::Crossing {
                signal,
                direction,
                threshold,
                after_s,
            })
        }
        _ => Err(origin.invalid(
            &at("at_s"),
            "give exactly one trigger: at_s, phase or signal",
        )),
    }
}

fn action(
    e: &EventFile,
    sets: &[SetOverride],
    origin: Origin<'_>,
    at: &dyn Fn(&str) -> String,
) -> Result<Action, ScenarioError> {
    let given = [
        e.pedal.is_some(),
        e.set.is_some(),
        e.command_loss.is_some(),
        e.sensor.is_some(),
        e.actuator.is_some(),
        e.driveline.is_some(),
        e.supply_ramp.is_some(),
    ];
    if given.iter().filter(|&&g| g).count() != 1 {
        return Err(origin.invalid(
            &at("pedal"),
            "give exactly one action: pedal, set, supply_ramp, command_loss, sensor, actuator or driveline",
        ));
    }
    if let Some(p) = &e.pedal {
        return Ok(Action::Pedal {
            accel: p.accel,
            brake: p.brake,
        });
    }
    if let Some(table) = &e.set {
        return plant_change(table, sets, origin, at);
    }
    if let Some(sensor) = &e.sensor {
        return sensor_fault(sensor, origin, at);
    }
    if let Some(actuator) = &e.actuator {
        return actuator_fault(actuator, origin, at);
    }
    if let Some(r) = &e.supply_ramp {
        return Ok(Action::SupplyRamp {
            to_v: r.to_v,
            over_s: r.over_s,
        });
    }
    if let Some(d) = &e.driveline {
        let fault = match d.fault.as_str() {
            "engagement_blocked" => DrivelineFault::EngagementBlocked,
            other => {
                return Err(origin.invalid(
                    &at("driveline.fault"),
                    format!("`{other}` is not a driveline fault (engagement_blocked)"),
                ));
            }
        };
        return Ok(Action::Driveline {
            gear: d.gear,
            fault,
        });
    }
    // Exactly one was given: it is command_loss.
    match e.command_loss {
        Some(true) => Ok(Action::CommandLoss),
        _ => Err(origin.invalid(
            &at("command_loss"),
            "only `true` means something (leave the key out otherwise)",
        )),
    }
}

/// A `set` table: its keys loaded on the scenario's parameters (so the key and its value
/// are checked now), kept as `key=value` overrides of the plant document.
fn plant_change(
    table: &toml::Table,
    sets: &[SetOverride],
    origin: Origin<'_>,
    at: &dyn Fn(&str) -> String,
) -> Result<Action, ScenarioError> {
    let mut changes = Vec::new();
    flatten(documents::PLANT, "", table, &mut changes);
    let layered: Vec<SetOverride> = sets.iter().chain(&changes).cloned().collect();
    PlantParams::load(None, &layered).map_err(|err| origin.invalid(&at("set"), err.to_string()))?;
    Ok(Action::SetPlant {
        sets: changes
            .iter()
            .map(|c| format!("{}={}", c.key, c.value))
            .collect(),
    })
}

fn sensor_fault(
    f: &SensorFile,
    origin: Origin<'_>,
    at: &dyn Fn(&str) -> String,
) -> Result<Action, ScenarioError> {
    let channel = SensorChannel::from_name(&f.channel).ok_or_else(|| {
        let names: Vec<String> = SensorChannel::all().iter().map(|c| c.name()).collect();
        origin.invalid(
            &at("sensor.channel"),
            format!(
                "`{}` is not a channel (one of {})",
                f.channel,
                names.join(", ")
            ),
        )
    })?;
    let needs = |what: Option<f64>, key: &str| {
        what.ok_or_else(|| {
            origin.invalid(
                &at(&format!("sensor.{key}")),
                format!("a `{}` fault needs {key}", f.fault),
            )
        })
    };
    let fault = match f.fault.as_str() {
        "stuck" => SensorFault::Stuck,
        "stuck_at" => SensorFault::StuckAt {
            value: needs(f.value, "value")?,
        },
        "offset" => SensorFault::Offset {
            value: needs(f.value, "value")?,
        },
        "gain" => SensorFault::Gain {
            factor: needs(f.factor, "factor")?,
        },
        "noise" => SensorFault::Noise {
            sigma: needs(f.sigma, "sigma")?,
        },
        "open_wire" => SensorFault::OpenWire,
        "delay" => SensorFault::Delay {
            delay_s: needs(f.delay_s, "delay_s")?,
        },
        "lost_counts" => SensorFault::LostCounts {
            max_rate: needs(f.max_rate, "max_rate")?,
        },
        other => {
            return Err(origin.invalid(
                &at("sensor.fault"),
                format!(
                    "`{other}` is not a sensor fault (stuck, stuck_at, offset, gain, noise, \
                     open_wire, delay, lost_counts)"
                ),
            ));
        }
    };
    let used = [
        (
            "value",
            f.value.is_some(),
            matches!(
                fault,
                SensorFault::StuckAt { .. } | SensorFault::Offset { .. }
            ),
        ),
        (
            "factor",
            f.factor.is_some(),
            matches!(fault, SensorFault::Gain { .. }),
        ),
        (
            "sigma",
            f.sigma.is_some(),
            matches!(fault, SensorFault::Noise { .. }),
        ),
        (
            "delay_s",
            f.delay_s.is_some(),
            matches!(fault, SensorFault::Delay { .. }),
        ),
        (
            "max_rate",
            f.max_rate.is_some(),
            matches!(fault, SensorFault::LostCounts { .. }),
        ),
    ];
    if let Some((key, _, _)) = used.iter().find(|(_, given, wanted)| *given && !*wanted) {
        return Err(origin.invalid(
            &at(&format!("sensor.{key}")),
            format!("means nothing to a `{}` fault", f.fault),
        ));
    }
    Ok(Action::Sensor { channel, fault })
}

fn actuator_fault(
    f: &ActuatorFile,
    origin: Origin<'_>,
    at: &dyn Fn(&str) -> String,
) -> Result<Action, ScenarioError> {
    let actuator = Actuator::from_name(&f.actuator).ok_or_else(|| {
        origin.invalid(
            &at("actuator.actuator"),
            format!(
                "`{}` is not an actuator (clutch, select, shift)",
                f.actuator
            ),
        )
    })?;
    if f.temperature_c.is_some() && f.fault != "overheated" {
        return Err(origin.invalid(
            &at("actuator.temperature_c"),
            format!("means nothing to a `{}` fault", f.fault),
        ));
    }
    let fault = match (f.fault.as_str(), f.voltage_v) {
        ("open_winding", None) => ActuatorFault::OpenWinding,
        ("jam", None) => ActuatorFault::Jam,
        ("bridge_stuck", Some(voltage_v)) => ActuatorFault::BridgeStuck { voltage_v },
        ("overheated", None) => ActuatorFault::Overheated {
            temperature_c: f.temperature_c.ok_or_else(|| {
                origin.invalid(
                    &at("actuator.temperature_c"),
                    "an overheated motor needs its temperature",
                )
            })?,
        },
        ("open_winding" | "jam" | "overheated", Some(_)) => {
            return Err(origin.invalid(
                &at("actuator.voltage_v"),
                format!("means nothing to a `{}` fault", f.fault),
            ));
        }
        ("bridge_stuck", None) => {
            return Err(origin.invalid(
                &at("actuator.voltage_v"),
                "a stuck bridge needs the voltage it is stuck at",
            ));
        }
        (other, _) => {
            return Err(origin.invalid(
                &at("actuator.fault"),
                format!(
                    "`{other}` is not an actuator fault (open_winding, jam, bridge_stuck, overheated)"
                ),
            ));
        }
    };
    Ok(Action::Actuator { actuator, fault })
}
