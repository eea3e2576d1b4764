//! The AMT controller: what a transmission control unit (TCU) runs.
//!
//! Two layers, as in section 2.2 of the paper:
//! - the **supervisory controller** picks the gear (shift schedule) and sequences a gear shift:
//!   clutch disengage, shift out of the old gear, select the new gate, shift in (the
//!   synchronizer matches speeds first), clutch engage; each phase gets reference positions
//!   from a per-gear lookup table;
//! - the **actuator controller** turns those reference positions into three motor voltages:
//!   cascaded PID (position, speed and current loop per actuator: nine loops) or MPC.
//!
//! Everything here but [`node`] is plain Rust: measurements and `dt` in, voltages out. No
//! I/O, no clocks. The MPC is the crate `amt-mpc`; the controller interface both implement
//! is `amt_core::controller`. The process (`node`, `src/main.rs`: iceoryx2, the runtime)
//! is the default feature `node`; `default-features = false` gives the TCU alone.

pub mod build;
pub mod config;
pub mod diagnosis;
#[cfg(feature = "node")]
pub mod node;
pub mod pid;
pub mod supervisor;
pub mod tcu;

pub use amt_core::controller::{ControlInput, Controller, ControllerKind, ControllerStats};
pub use build::{ControllerBuildError, build_controller};
pub use config::{CtrlConfig, DEFAULT_CTRL_TOML};
pub use pid::{AntiWindup, CascadedPid, Pid, PidGains};
pub use supervisor::{PhaseReport, ShiftLog, ShiftPhase, ShiftRecord, ShiftReport};
pub use tcu::{CommandedShifts, Tcu, TcuMode, TcuOutput};
