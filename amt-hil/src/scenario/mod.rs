//! The closed-loop scenarios a run can rehearse, as data: a TOML file (`scenarios/*.toml`,
//! the schema in `docs/scenarios.md`) gives where the plant starts, what the driver follows,
//! how the TCU decides shifts, how long the run lasts, the run settings it defaults to, the
//! configuration overrides it needs, and the verdicts that judge it. `shift-1-2` and `ftp75`
//! are built in: their files are embedded, so a name and a path run the same scenario.

use std::fmt;
use std::path::{Path, PathBuf};
use std::str::FromStr;

use amt_core::config::SetOverride;
use ctrl_rt::ControllerKind;
use ctrl_rt::tcu::TcuMode;
use plant_rt::{InitialCondition, SpeedTrace, TraceError, TraceSpec};
use sha2::{Digest, Sha256};

use crate::Execution;
use crate::verdict::Verdicts;

mod events;
mod file;
pub mod vary;

pub use vary::{Variation, Vary};

/// The shipped `shift-1-2` scenario (`scenarios/shift-1-2.toml`).
pub const SHIFT_1_2_TOML: &str = include_str!("../../../scenarios/shift-1-2.toml");
/// The shipped `ftp75` scenario (`scenarios/ftp75.toml`).
pub const FTP75_TOML: &str = include_str!("../../../scenarios/ftp75.toml");

/// The built-in scenarios: name and embedded file, in the order the CLI lists them.
pub const BUILT_IN: [(&str, &str); 2] = [("shift-1-2", SHIFT_1_2_TOML), ("ftp75", FTP75_TOML)];

/// The run settings a scenario asks for; the command line's flags win.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RunDefaults {
    /// How plant and controller run.
    pub mode: Option<Execution>,
    /// The actuator controller.
    pub controller: Option<ControllerKind>,
    /// Plant tick rate, Hz.
    pub plant_rate_hz: Option<f64>,
    /// Controller rate = plant rate / this.
    pub controller_divisor: Option<u32>,
}

/// A scenario: where the plant starts, what the driver follows, how the TCU decides shifts,
/// and how the run is judged.
#[derive(Clone, Debug, PartialEq)]
pub struct Scenario {
    /// Command-line and report name.
    pub name: String,
    /// What it rehearses and what a good controller does in it.
    pub description: String,
    /// The file it was read from; `None` for a built-in one.
    pub file: Option<PathBuf>,
    /// SHA-256 of the file's text (the embedded text for a built-in one): a campaign
    /// records it so a case can be reproduced.
    pub text_sha256: String,
    /// The plant's initial steady state.
    pub initial: InitialCondition,
    /// The driver's speed trace.
    pub trace: TraceSpec,
    /// How the TCU decides on shifts.
    pub tcu_mode: TcuMode,
    /// Simulated duration, s.
    pub duration_s: f64,
    /// Log a trajectory row every this many plant ticks.
    pub log_every_ticks: u32,
    /// Run settings the scenario asks for.
    pub defaults: RunDefaults,
    /// Configuration overrides (`--set` keys), applied before the command line's.
    pub sets: Vec<SetOverride>,
    /// Whether the report gets the time-optimal bounds of the first shift (a single
    /// shift from a steady state, as `shift-1-2`).
    pub time_optimal_bound: bool,
    /// How the run is judged.
    pub verdicts: Verdicts,
    /// What a campaign varies across its cases (`[[vary]]`): sweeps and spreads.
    pub varies: Vec<Vary>,
    /// The timeline of events (`[[event]]`): pedal steps, parameter changes, lost
    /// commands, at a time, a phase or a signal crossing ([`plant_rt::timeline`]).
    pub timeline: Vec<plant_rt::timeline::EventSpec>,
}

/// Why a scenario could not be read.
#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    /// The name is not a built-in scenario and not a path to a file.
    #[error(
        "unknown scenario `{0}` (expected shift-1-2, ftp75, or the path of a scenario file \
         ending in .toml)"
    )]
    Unknown(String),
    /// The file (or a trace file it names) could not be read.
    #[error("{}: {source}", path.display())]
    Read {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// The file is not valid TOML, a key is unknown, or a value is wrong.
    #[error("{origin}: {key}: {message}")]
    Invalid {
        /// The file (or `built-in scenario <name>`).
        origin: String,
        /// The dotted key (`driver.constant_speed_kph`, `expect.assert[2]`).
        key: String,
        /// What is wrong with it.
        message: String,
    },
}

impl Scenario {
    /// A built-in scenario by name.
    pub fn built_in(name: &str) -> Result<Self, ScenarioError> {
        let (_, text) = BUILT_IN
            .iter()
            .find(|(n, _)| *n == name)
            .ok_or_else(|| ScenarioError::Unknown(name.to_owned()))?;
        file::parse(text, file::Origin::BuiltIn(name))
    }

    /// `shift-1-2`: a single 1 -> 2 upshift commanded at t = 0 while cruising in 1st.
    pub fn shift_1_2() -> Result<Self, ScenarioError> {
        Self::built_in("shift-1-2")
    }

    /// `ftp75`: the whole FTP-75 drive cycle with the shift schedule.
    pub fn ftp75() -> Result<Self, ScenarioError> {
        Self::built_in("ftp75")
    }

    /// Reads a scenario file; a trace file it names is read relative to it.
    pub fn from_file(path: &Path) -> Result<Self, ScenarioError> {
        let text = std::fs::read_to_string(path).map_err(|source| ScenarioError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        file::parse(&text, file::Origin::File(path))
    }

    /// A built-in name, or else a path to a scenario file.
    pub fn named_or_file(arg: &str) -> Result<Self, ScenarioError> {
        if BUILT_IN.iter().any(|(n, _)| *n == arg) {
            return Self::built_in(arg);
        }
        let path = Path::new(arg);
        if path.extension().is_some_and(|e| e == "toml") || path.is_file() {
            return Self::from_file(path);
        }
        Err(ScenarioError::Unknown(arg.to_owned()))
    }

    /// The driver's speed trace.
    pub fn speed_trace(&self) -> Result<SpeedTrace, TraceError> {
        self.trace.load()
    }

    /// Whether the scenario commands a shift, so a run without one failed (exit code 3); a
    /// scheduled drive fails only on an aborted shift.
    pub fn requires_shift(&self) -> bool {
        matches!(
            self.tcu_mode,
            TcuMode::ForcedShift { .. } | TcuMode::Commanded(_)
        )
    }
}

/// SHA-256 of a text, lower-case hex.
pub(crate) fn sha256_hex(text: &str) -> String {
    Sha256::digest(text.as_bytes())
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

impl fmt::Display for Scenario {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.name)
    }
}

impl FromStr for Scenario {
    type Err = ScenarioError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::named_or_file(s)
    }
}
