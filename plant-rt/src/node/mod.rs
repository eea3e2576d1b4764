//! The plant process of the HIL stack: the AMT plant model behind iceoryx2 shared memory.
//!
//! Each tick the plant publishes its sensors as [`ipc_types::PlantState`], gets the
//! controller's [`ipc_types::ActuatorCommand`] answering that state and integrates one tick
//! with it. Two modes ([`RunMode`](crate::node::RunMode)):
//! - **lock-step**: wait for each answer (bounded by `lock_step.command_timeout_ms`); as
//!   fast as possible and bit-reproducible: the trajectory equals the in-process runner's.
//! - **real-time**: absolute-deadline ticks on `CLOCK_MONOTONIC`. After publishing, the plant
//!   waits up to `real_time.command_window_fraction` of the period for the answer; if it is
//!   not there that is a deadline miss: the previous command is held (zero-order hold),
//!   counted and later attributed to its cause; after `safety.max_consecutive_misses`
//!   misses, or no command for `safety.watchdog_ms`, the plant goes to its safe state (zero
//!   motor voltage: the clutch spring opens the clutch). `safety.reattach_ticks` on-time
//!   answers in a row (e.g. from a restarted controller) end the safe state.

pub mod cli;
pub mod config;
pub mod run;

pub use config::{CommandWait, DEFAULT_NODE_TOML, NodeConfig, NodeConfigError, RunMode};
pub use run::{
    NodeError, PlantNode, PlantReport, PlantRunSpec, SafetyEvent, SafetyReason, SafetyReport,
    TickOutcome,
};
