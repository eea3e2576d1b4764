//! can-bridge: the actuator-ECU bus of the AMT, in the loop.
//!
//! `ctrl-rt ⇄ TCU gateway ⇄ CAN FD ⇄ actuator-ECU emulator ⇄ plant-rt`
//!
//! The pure parts (no I/O, no clock reads): [`frame`] (one CAN / CAN FD frame), [`bus`]
//! (the bus definition read from the DBC), [`codec`], [`busload`], [`e2e`] (AUTOSAR profile 5
//! and the receiver state machine), [`inbox`], [`ecu`] (the actuator ECU's decisions, and
//! their replay from a log), [`faults`] and [`candump`]. The transports ([`transport`]:
//! SocketCAN, an in-memory bus for unit tests) sit behind one trait; the two processes are
//! `node` (default feature `node`).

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
