//! The plant process of the HIL stack: the AMT plant model behind iceoryx2 shared memory.
//!
//! Each tick the plant publishes its sensors as [`ipc_types::PlantState`], gets the
//! controller's [`ipc_types::ActuatorCommand`] answering that state and integrates one tick
//! with it. Two modes ([`hil_rt::RunMode`]):
//! - **lock-step**: wait for each answer (bounded by `lock_step.command_timeout_ms`); as
//!   fast as possible and bit-reproducible: the trajectory equals the in-process runner's.
//! - **real-time**: absolute-deadline ticks on `CLOCK_MONOTONIC`. After publishing, the plant
//!   waits up to `real_time.command_window_fraction` of the period for the answer (a precise
//!   wait, see [`hil_rt::ipc`]); an answer received after the window end is a deadline miss,
//!   whether or not it is already queued when the plant looks (the miss definition and its
//!   causes: [`hil_rt::timing`]). On a miss the previous command is held (zero-order hold)
//!   and the overrun policy decides the rest ([`hil_rt::safety`]): hold, the safe state after
//!   `safety.max_consecutive_misses` misses (zero motor voltage: the clutch spring opens the
//!   clutch), or stop. No command for `safety.watchdog_ms` also means the safe state;
//!   `safety.reattach_ticks` on-time answers in a row (e.g. from a restarted controller) end
//!   it. A deadline the plant skipped itself is a plant overrun, counted first of all.
//!
//! The trajectory is streamed to disk by a writer thread as the run goes, so a plant that
//! dies leaves its trajectory up to then.

pub mod cli;
pub mod config;
pub mod overrides;
pub mod protocol;
pub mod run;
pub mod spec;

pub use config::{DEFAULT_NODE_TOML, NodeConfig};
pub use overrides::NodeOverrides;
pub use run::{
    NodeError, OverrunReport, PlantEnd, PlantNode, PlantReport, PlantRunSpec, TickOutcome,
};
pub use spec::{PlantSpec, SpecError};
