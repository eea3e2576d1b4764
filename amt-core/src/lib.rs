//! The seams every amt-hil crate shares, and nothing else:
//! - [`clock`]: the one notion of time. Algorithms never read a clock of their own; a node,
//!   the ticker and the MPC's time budget are handed a [`Clock`]. Real-time runs inject
//!   [`MonotonicClock`]; lock-step runs and tests a [`ManualClock`] that moves only when told
//!   (lock-step moves it to tick × dt);
//! - [`clutch`]: the clutch concept (normally closed or normally open), which decides what an
//!   unpowered clutch actuator does and which the plant, the TCU and the MPC must share;
//! - [`controller`]: the interface between the supervisory layer and an actuator controller
//!   (PID or MPC), and the actuator calibration both are built from, so the MPC crate and
//!   the TCU crate need not know each other;
//! - [`config`]: what every configuration loader shares (the error type, the parser, range
//!   checks, layering).
//!
//! No iceoryx2, no I/O: the plant model, the MPC and the TCU build on it and stay usable
//! without the runtime.

pub mod clock;
pub mod clutch;
pub mod config;
pub mod controller;

pub use clock::{
    Clock, Deadline, ManualClock, MonotonicClock, SteppingClock, WaitClock, monotonic_now_ns,
};
pub use clutch::ClutchConcept;
pub use controller::{
    ActuatorCalibration, ControlInput, Controller, ControllerKind, ControllerStats,
    MotorCalibration,
};
