//! The scenario file's schema and its reading: every unknown key is refused and every error
//! names the file and the dotted key.

use std::path::{Path, PathBuf};

use amt_core::config::{SetOverride, documents};
use ctrl_rt::ControllerKind;
use ctrl_rt::tcu::TcuMode;
use plant_rt::{InitialCondition, SpeedTrace, TraceSpec};
use serde::Deserialize;

use super::events::{EventFile, timeline};
use super::vary::{Variation, Vary, value_in_force};
use super::{RunDefaults, Scenario, ScenarioError, sha256_hex};
use crate::Execution;
use crate::verdict::{Assertion, Verdicts};

/// Where a scenario's text came from.
#[derive(Clone, Copy)]
pub(super) enum Origin<'a> {
    /// Embedded, by name.
    BuiltIn(&'a str),
    /// A file (trace files are read relative to it).
    File(&'a Path),
}

impl Origin<'_> {
    fn describe(self) -> String {
        match self {
            Origin::BuiltIn(name) => format!("built-in scenario {name}"),
            Origin::File(path) => path.display().to_string(),
        }
    }

    pub(super) fn invalid(self, key: &str, message: impl Into<String>) -> ScenarioError {
        ScenarioError::Invalid {
            origin: self.describe(),
            key: key.to_owned(),
            message: message.into(),
        }
    }
}

/// km/h per m/s.
const KPH_PER_MPS: f64 = 3.6;

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ScenarioFile {
    name: Option<String>,
    description: String,
    duration_s: Option<f64>,
    log_every_ticks: Option<u32>,
    #[serde(default)]
    time_optimal_bound: bool,
    initial: InitialFile,
    driver: DriverFile,
    tcu: TcuFile,
    #[serde(default)]
    run: RunFile,
    #[serde(default)]
    set: toml::Table,
    #[serde(default)]
    expect: ExpectFile,
    #[serde(default)]
    vary: Vec<VaryFile>,
    #[serde(default)]
    event: Vec<EventFile>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct VaryFile {
    key: String,
    values: Option<Vec<toml::Value>>,
    range: Option<[f64; 2]>,
    spread: Option<f64>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct InitialFile {
    gear: i32,
    speed_mps: Option<f64>,
    speed_kph: Option<f64>,
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct DriverFile {
    trace: Option<String>,
    constant_speed_mps: Option<f64>,
    constant_speed_kph: Option<f64>,
    points_kph: Option<Vec<[f64; 2]>>,
    trace_file: Option<PathBuf>,
    #[serde(default)]
    time_column: usize,
    #[serde(default = "default_speed_column")]
    speed_column: usize,
    #[serde(default)]
    speed_unit: SpeedUnit,
}

fn default_speed_column() -> usize {
    1
}

#[derive(Deserialize, Default, Clone, Copy, PartialEq)]
#[serde(rename_all = "snake_case")]
enum SpeedUnit {
    #[default]
    Mps,
    Kph,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct TcuFile {
    mode: String,
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct RunFile {
    mode: Option<String>,
    controller: Option<String>,
    plant_rate_hz: Option<f64>,
    controller_divisor: Option<u32>,
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct ExpectFile {
    exit: Option<String>,
    #[serde(default)]
    assert: Vec<String>,
}

/// Reads a scenario's text.
pub(super) fn parse(text: &str, origin: Origin<'_>) -> Result<Scenario, ScenarioError> {
    let de =
        toml::Deserializer::parse(text).map_err(|e| origin.invalid("<document>", e.message()))?;
    let raw: ScenarioFile = serde_path_to_error::deserialize(de).map_err(|e| {
        let key = match e.path().to_string().as_str() {
            "." => "<document>".to_owned(),
            path => path.to_owned(),
        };
        origin.invalid(&key, e.into_inner().message())
    })?;
    let name = match (&raw.name, origin) {
        (Some(name), _) => name.clone(),
        (None, Origin::File(path)) => path
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default(),
        (None, Origin::BuiltIn(name)) => name.to_owned(),
    };
    if name.is_empty() || name.contains(['/', '\\']) || name.trim() != name {
        return Err(origin.invalid(
            "name",
            format!("`{name}` is not a usable name (no slashes)"),
        ));
    }
    let initial = initial_condition(&raw.initial, origin)?;
    let trace = trace(&raw.driver, origin)?;
    let tcu_mode: TcuMode = raw
        .tcu
        .mode
        .parse()
        .map_err(|e| origin.invalid("tcu.mode", format!("{e}")))?;
    let duration_s = duration(raw.duration_s, &trace, origin)?;
    let log_every_ticks = raw
        .log_every_ticks
        .unwrap_or(if duration_s > 60.0 { 10 } else { 1 });
    if log_every_ticks == 0 {
        return Err(origin.invalid("log_every_ticks", "must be at least 1"));
    }
    let sets = sets(&raw.set, origin)?;
    let varies = varies(&raw.vary, &sets, origin)?;
    let timeline = timeline(&raw.event, &sets, origin)?;
    Ok(Scenario {
        name,
        description: raw.description.trim().to_owned(),
        file: match origin {
            Origin::File(path) => Some(path.to_path_buf()),
            Origin::BuiltIn(_) => None,
        },
        text_sha256: sha256_hex(text),
        initial,
        trace,
        tcu_mode,
        duration_s,
        log_every_ticks,
        defaults: run_defaults(&raw.run, origin)?,
        sets,
        time_optimal_bound: raw.time_optimal_bound,
        verdicts: verdicts(&raw.expect, origin)?,
        varies,
        timeline,
    })
}

/// `[[vary]]` entries: a `document.key` of a known document, varied one way; a spread's
/// (and a range's) key must be a number of the plant, ctrl or mpc document.
fn varies(
    raw: &[VaryFile],
    sets: &[SetOverride],
    origin: Origin<'_>,
) -> Result<Vec<Vary>, ScenarioError> {
    let mut out: Vec<Vary> = Vec::new();
    for (i, v) in raw.iter().enumerate() {
        let at = |field: &str| format!("vary[{i}].{field}");
        let (document, key) = v
            .key
            .split_once('.')
            .filter(|(d, k)| !k.is_empty() && documents::ALL.contains(d))
            .ok_or_else(|| {
                origin.invalid(
                    &at("key"),
                    format!(
                        "`{}`: expected DOC.KEY with DOC one of {}",
                        v.key,
                        documents::ALL.join(", ")
                    ),
                )
            })?;
        let in_force =
            || value_in_force(document, key, sets).map_err(|e| origin.invalid(&at("key"), e));
        let variation = match (&v.values, v.range, v.spread) {
            (Some(values), None, None) if !values.is_empty() => Variation::Values(values.clone()),
            (Some(_), None, None) => return Err(origin.invalid(&at("values"), "an empty list")),
            (None, Some([min, max]), None) if min.is_finite() && max.is_finite() && min < max => {
                in_force()?;
                Variation::Range { min, max }
            }
            (None, Some(_), None) => {
                return Err(origin.invalid(&at("range"), "expected [min, max], finite, min < max"));
            }
            (None, None, Some(fraction)) if fraction > 0.0 && fraction < 1.0 => Variation::Spread {
                fraction,
                base: in_force()?,
            },
            (None, None, Some(_)) => {
                return Err(
                    origin.invalid(&at("spread"), "must be a fraction in (0, 1): 0.2 is +-20 %")
                );
            }
            _ => {
                return Err(origin.invalid(
                    &format!("vary[{i}]"),
                    "give exactly one of values, range, spread",
                ));
            }
        };
        if out.iter().any(|o| o.document == document && o.key == key) {
            return Err(origin.invalid(&at("key"), format!("`{}` is varied twice", v.key)));
        }
        out.push(Vary {
            document: document.to_owned(),
            key: key.to_owned(),
            variation,
        });
    }
    Ok(out)
}

/// Exactly one of two optional keys, or none.
fn one_of<T: Copy>(
    origin: Origin<'_>,
    keys: [(&str, Option<T>); 2],
) -> Result<Option<(usize, T)>, ScenarioError> {
    match keys {
        [(a, Some(_)), (b, Some(_))] => {
            Err(origin.invalid(b, format!("give {a} or {b}, not both")))
        }
        [(_, Some(v)), _] => Ok(Some((0, v))),
        [_, (_, Some(v))] => Ok(Some((1, v))),
        _ => Ok(None),
    }
}

fn to_mps(index_and_value: (usize, f64)) -> f64 {
    match index_and_value {
        (0, mps) => mps,
        (_, kph) => kph / KPH_PER_MPS,
    }
}

fn initial_condition(
    raw: &InitialFile,
    origin: Origin<'_>,
) -> Result<InitialCondition, ScenarioError> {
    let speed = one_of(
        origin,
        [
            ("initial.speed_mps", raw.speed_mps),
            ("initial.speed_kph", raw.speed_kph),
        ],
    )?
    .ok_or_else(|| origin.invalid("initial", "give speed_mps or speed_kph"))?;
    let vehicle_speed_mps = to_mps(speed);
    let key = ["initial.speed_mps", "initial.speed_kph"][speed.0];
    if !(vehicle_speed_mps.is_finite() && vehicle_speed_mps >= 0.0) {
        return Err(origin.invalid(key, format!("must be a speed >= 0, got {}", speed.1)));
    }
    if !(0..=5).contains(&raw.gear) {
        return Err(origin.invalid(
            "initial.gear",
            format!("must be 0 (neutral) to 5, got {}", raw.gear),
        ));
    }
    Ok(InitialCondition {
        gear: raw.gear,
        vehicle_speed_mps,
    })
}

fn trace(raw: &DriverFile, origin: Origin<'_>) -> Result<TraceSpec, ScenarioError> {
    let constant = one_of(
        origin,
        [
            ("driver.constant_speed_mps", raw.constant_speed_mps),
            ("driver.constant_speed_kph", raw.constant_speed_kph),
        ],
    )?;
    let given = [
        ("driver.trace", raw.trace.is_some()),
        ("driver.constant_speed_*", constant.is_some()),
        ("driver.points_kph", raw.points_kph.is_some()),
        ("driver.trace_file", raw.trace_file.is_some()),
    ];
    let named: Vec<&str> = given.iter().filter(|(_, g)| *g).map(|(k, _)| *k).collect();
    if named.len() != 1 {
        return Err(origin.invalid(
            "driver",
            format!(
                "give exactly one of trace, constant_speed_mps/kph, points_kph, trace_file \
                 (got {})",
                if named.is_empty() {
                    "none".to_owned()
                } else {
                    named.join(", ")
                }
            ),
        ));
    }
    let spec = if let Some(name) = &raw.trace {
        match name.as_str() {
            "ftp75" => TraceSpec::Ftp75,
            other => {
                return Err(origin.invalid(
                    "driver.trace",
                    format!("`{other}`: the named traces are: ftp75"),
                ));
            }
        }
    } else if let Some(speed) = constant {
        TraceSpec::Constant(to_mps(speed))
    } else if let Some(points) = &raw.points_kph {
        TraceSpec::Table {
            time_s: points.iter().map(|p| p[0]).collect(),
            speed_mps: points.iter().map(|p| p[1] / KPH_PER_MPS).collect(),
        }
    } else {
        trace_file(raw, origin)?
    };
    let key = named.first().copied().unwrap_or("driver");
    spec.load()
        .map_err(|e| origin.invalid(key, e.to_string()))?;
    Ok(spec)
}

fn trace_file(raw: &DriverFile, origin: Origin<'_>) -> Result<TraceSpec, ScenarioError> {
    let Some(relative) = &raw.trace_file else {
        return Err(origin.invalid("driver.trace_file", "missing"));
    };
    let path = match origin {
        Origin::File(scenario) => scenario.parent().unwrap_or(Path::new(".")).join(relative),
        Origin::BuiltIn(_) => relative.clone(),
    };
    let text = std::fs::read_to_string(&path)
        .map_err(|e| origin.invalid("driver.trace_file", format!("{}: {e}", path.display())))?;
    let table = SpeedTrace::from_csv(&text, raw.time_column, raw.speed_column)
        .map_err(|e| origin.invalid("driver.trace_file", format!("{}: {e}", path.display())))?;
    let SpeedTrace::Table { time_s, speed_mps } = table else {
        return Err(origin.invalid("driver.trace_file", "not a table"));
    };
    let scale = match raw.speed_unit {
        SpeedUnit::Mps => 1.0,
        SpeedUnit::Kph => 1.0 / KPH_PER_MPS,
    };
    Ok(TraceSpec::Table {
        time_s,
        speed_mps: speed_mps.into_iter().map(|v| v * scale).collect(),
    })
}

fn duration(
    given: Option<f64>,
    trace: &TraceSpec,
    origin: Origin<'_>,
) -> Result<f64, ScenarioError> {
    let duration_s = match (given, trace) {
        (Some(d), _) => d,
        (None, TraceSpec::Constant(_)) => {
            return Err(origin.invalid("duration_s", "required with a constant-speed driver"));
        }
        (None, spec) => spec
            .load()
            .map(|t| t.duration_s())
            .map_err(|e| origin.invalid("driver", e.to_string()))?,
    };
    if duration_s.is_finite() && duration_s > 0.0 {
        Ok(duration_s)
    } else {
        Err(origin.invalid("duration_s", format!("must be > 0 s, got {duration_s}")))
    }
}

fn run_defaults(raw: &RunFile, origin: Origin<'_>) -> Result<RunDefaults, ScenarioError> {
    use clap::ValueEnum;
    let mode = raw
        .mode
        .as_deref()
        .map(|m| {
            Execution::from_str(m, false).map_err(|_| {
                origin.invalid(
                    "run.mode",
                    format!("`{m}`: expected in-process, lock-step or real-time"),
                )
            })
        })
        .transpose()?;
    let controller = raw
        .controller
        .as_deref()
        .map(|c| match ControllerKind::from_str(c, false) {
            Ok(ControllerKind::External) | Err(_) => {
                Err(origin.invalid("run.controller", format!("`{c}`: expected pid or mpc")))
            }
            Ok(kind) => Ok(kind),
        })
        .transpose()?;
    if raw.controller_divisor == Some(0) {
        return Err(origin.invalid("run.controller_divisor", "must be at least 1"));
    }
    if let Some(rate) = raw.plant_rate_hz
        && !(rate.is_finite() && rate > 0.0)
    {
        return Err(origin.invalid("run.plant_rate_hz", format!("must be > 0 Hz, got {rate}")));
    }
    Ok(RunDefaults {
        mode,
        controller,
        plant_rate_hz: raw.plant_rate_hz,
        controller_divisor: raw.controller_divisor,
    })
}

/// `[set.<document>]` tables as `--set` overrides, leaf by leaf (a dotted key and a nested
/// table say the same thing).
fn sets(raw: &toml::Table, origin: Origin<'_>) -> Result<Vec<SetOverride>, ScenarioError> {
    let mut out = Vec::new();
    for (document, value) in raw {
        let key = format!("set.{document}");
        if !documents::ALL.contains(&document.as_str()) {
            return Err(origin.invalid(
                &key,
                format!("unknown document (known: {})", documents::ALL.join(", ")),
            ));
        }
        let toml::Value::Table(table) = value else {
            return Err(origin.invalid(&key, "must be a table of the document's keys"));
        };
        flatten(document, "", table, &mut out);
    }
    Ok(out)
}

pub(super) fn flatten(
    document: &str,
    prefix: &str,
    table: &toml::Table,
    out: &mut Vec<SetOverride>,
) {
    for (key, value) in table {
        let path = if prefix.is_empty() {
            key.clone()
        } else {
            format!("{prefix}.{key}")
        };
        match value {
            toml::Value::Table(inner) => flatten(document, &path, inner, out),
            leaf => out.push(SetOverride::new(document, &path, leaf.clone())),
        }
    }
}

fn verdicts(raw: &ExpectFile, origin: Origin<'_>) -> Result<Verdicts, ScenarioError> {
    let exit = match &raw.exit {
        None => hil_rt::process::ExitCode::Success,
        Some(name) => hil_rt::process::ExitCode::ALL
            .into_iter()
            .find(|c| c.name() == name)
            .ok_or_else(|| {
                let names: Vec<&str> = hil_rt::process::ExitCode::ALL
                    .iter()
                    .map(|c| c.name())
                    .collect();
                origin.invalid(
                    "expect.exit",
                    format!("`{name}`: expected one of {}", names.join(", ")),
                )
            })?,
    };
    let assertions = raw
        .assert
        .iter()
        .enumerate()
        .map(|(i, text)| {
            text.parse::<Assertion>()
                .map_err(|e| origin.invalid(&format!("expect.assert[{i}]"), e.to_string()))
        })
        .collect::<Result<Vec<_>, _>>()?;
    Ok(Verdicts { exit, assertions })
}
