//! The controller process of the HIL stack: the TCU behind iceoryx2 shared memory.
//!
//! Waits for each [`ipc_types::PlantState`] (sleeping on the iceoryx2 state event or
//! busy-polling, [`WaitStrategy`]), runs the TCU (supervisor + PID or MPC) on the states the
//! plant marks as due (controller rate = plant rate / divisor, chosen by the plant) and
//! publishes the [`ipc_types::ActuatorCommand`] with its compute time. Re-sent states are
//! answered with the same command, so the TCU is stepped exactly once per state: that keeps
//! the two-process lock-step run bit-identical to the in-process one. Exits with a report
//! when the plant says the run is over, when the plant disappears (no state within
//! `plant_watch.plant_timeout_ms`) or on SIGINT/SIGTERM.

pub mod cli;
pub mod config;
pub mod run;

pub use config::{DEFAULT_NODE_TOML, NodeConfig, NodeConfigError, WaitStrategy};
pub use run::{CtrlEnd, CtrlNode, CtrlNodeError};
