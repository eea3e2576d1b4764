//! can-bridge: the actuator-ECU bus of the AMT, in the loop.
//!
//! `ctrl-rt ⇄ TCU gateway ⇄ CAN FD ⇄ actuator-ECU emulator ⇄ plant-rt`
//!
//! The pure parts (no I/O, no clock reads): [`frame`] (one CAN / CAN FD frame),
//! the bus definition read from the DBC, the E2E protection and its receiver state machine,
//! the fault injector and the candump log format. The transports (SocketCAN, an in-memory
//! bus for unit tests) sit behind one trait.

pub mod bus;
pub mod busload;
pub mod candump;
pub mod codec;
pub mod e2e;
pub mod ecu;
pub mod faults;
pub mod frame;
pub mod inbox;
#[cfg(feature = "node")]
pub mod node;
pub mod transport;

pub use frame::{CanFrame, FrameError};
