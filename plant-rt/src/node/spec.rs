//! The plant's part of the run specification the launcher writes (`run-spec.json`,
//! section `plant`): what to run, typed, instead of a list of command-line strings.
//!
//! `plant-rt --spec <file>` reads it and resolves it into a [`super::PlantRunSpec`] (ticks
//! counted, trace loaded); flags given beside it still override the node configuration
//! (the launcher passes the user's real-time flags that way).

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::timeline::EventSpec;
use crate::{InitialCondition, TraceSpec};
use hil_rt::RunMode;

use super::NodeOverrides;

pub use hil_rt::spec::SpecError;

/// What the plant process runs.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlantSpec {
    /// iceoryx2 run prefix shared with the controller.
    pub run_prefix: String,
    /// Output folder (trajectory, report, `.hlog`s).
    #[serde(with = "hil_rt::os_path")]
    pub out: PathBuf,
    /// Lock-step or real-time (`run.mode`).
    pub mode: RunMode,
    /// Plant tick rate, Hz (`run.rate_hz`).
    pub rate_hz: f64,
    /// Controller rate = plant rate / this (`run.controller_divisor`).
    pub controller_divisor: u32,
    /// Log a row every this many ticks (`run.log_every_ticks`).
    pub log_every_ticks: u32,
    /// Where the plant starts.
    pub initial: InitialCondition,
    /// The driver's target: `ftp75` or `constant:<m/s>`.
    pub trace: TraceSpec,
    /// Simulated duration, s.
    pub duration_s: f64,
    /// The node configuration file, if any (it holds only what it changes).
    #[serde(with = "hil_rt::os_path::option")]
    pub node_config: Option<PathBuf>,
    /// The plant parameter file, if any.
    #[serde(with = "hil_rt::os_path::option")]
    pub plant_config: Option<PathBuf>,
    /// `--set` overrides of the plant's documents (`plant.*`, `plant-rt.*`).
    pub sets: Vec<String>,
    /// Overrides of single node-configuration keys, as the plant's flags give them (the
    /// command line's flags apply on top).
    #[serde(default)]
    pub overrides: NodeOverrides,
    /// The scenario's timeline of events ([`crate::timeline`]); empty: none.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub timeline: Vec<EventSpec>,
}

impl PlantSpec {
    /// Reads the `plant` section of a run specification.
    pub fn read(path: &Path) -> Result<Self, SpecError> {
        hil_rt::spec::read_section(path, "plant")
    }
}
