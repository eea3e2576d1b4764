//! The two bridge processes (feature `node`): the actuator-ECU emulator in front of plant-rt
//! and the TCU gateway in front of ctrl-rt, bound to iceoryx2 and a [`CanTransport`].
//!
//! ```text
//! plant-rt ⇄ iceoryx2 (run prefix P) ⇄ ECU emulator ⇄ CAN ⇄ TCU gateway ⇄ iceoryx2 (P.tcu) ⇄ ctrl-rt
//! ```
//!
//! Neither plant-rt nor ctrl-rt knows the bus is there: the ECU emulator takes the
//! controller's role on the plant's services, the gateway the plant's role on the
//! controller's (a second run prefix, [`tcu_run_prefix`]); run control is forwarded by the
//! gateway, the controller's heartbeat travels as the `TCU_Alive` frame.
//!
//! [`CanTransport`]: crate::transport::CanTransport

pub mod cli;
pub mod config;
pub mod ecu;
pub mod endpoint;
pub mod gateway;
pub mod legs;
pub mod report;
pub mod spec;

pub use config::{CanConfig, DEFAULT_CAN_TOML};
pub use spec::CanSpec;

/// The run prefix of the controller's side of a run over the bus.
pub fn tcu_run_prefix(run_prefix: &str) -> String {
    format!("{run_prefix}.tcu")
}
