//! amt-hil: closed-loop gear-shift rehearsals of an Automated Manual Transmission (AMT).
//!
//! An AMT is a manual gearbox whose clutch and gear lever are worked by three electric
//! actuators: the clutch actuator opens and closes the dry clutch, the select actuator moves
//! the selector finger to the gate of the wanted gear's synchronizer, and the shift actuator
//! pushes that synchronizer's sleeve until the speeds match and the dog teeth engage. A
//! gear shift is the sequence clutch disengage, shift out, select, shift in, clutch engage.
//!
//! This crate runs the plant (`plant-rt`) and the transmission controller (`ctrl-rt`) in a
//! closed loop for a [`scenario::Scenario`] and writes the report: the phase table, RMS
//! tracking errors, vehicle figures and the SHA-256 of the logged trajectory.

pub mod bounds;
pub mod campaign;
pub mod cli;
pub mod execution;
pub mod launch;
pub mod report;
pub mod runner;
pub mod scenario;
pub mod verdict;

pub use execution::Execution;
pub use report::{Report, ReportBuilder, ReportSettings};
pub use runner::{RunError, RunSettings, run_in_process, run_with_controller};
pub use scenario::Scenario;
