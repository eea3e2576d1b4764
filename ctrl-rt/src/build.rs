//! Builds the actuator controller a run asks for, the same way in every binary.

use amt_core::Clock;
use amt_core::config::ConfigError;
use amt_core::controller::{Controller, ControllerKind};
use amt_mpc::{MpcBuildError, MpcConfig, MpcController};

use crate::config::CtrlConfig;
use crate::pid::CascadedPid;

/// Why the controller could not be built.
#[derive(Debug, thiserror::Error)]
pub enum ControllerBuildError {
    /// The controller calibration is invalid.
    #[error("{0}")]
    Config(#[from] ConfigError),
    /// The MPC could not be built.
    #[error("MPC: {0}")]
    Mpc(#[from] MpcBuildError),
    /// `external` names a controller of the user's own, attached to a served plant; this
    /// process runs `pid` or `mpc`.
    #[error(
        "the `external` controller is one of your own, attached to `amt-hil serve`: ctrl-rt \
         runs `pid` or `mpc`"
    )]
    External,
}

/// Builds the `kind` controller: PID from `ctrl`, MPC from `mpc` and `ctrl`'s actuator
/// calibration (the one source of the supply voltage and the motor constants for both),
/// with its solve time measured on `budget_clock`. Lock-step and in-process runs pass a
/// [`amt_core::ManualClock`] moved to tick × dt (it stands still during a solve, so the
/// budget never triggers and runs stay bit-reproducible whatever the machine's speed);
/// real-time runs pass [`amt_core::MonotonicClock`], where a late plan is a real fault.
pub fn build_controller(
    kind: ControllerKind,
    ctrl: &CtrlConfig,
    mpc: &MpcConfig,
    budget_clock: Box<dyn Clock>,
) -> Result<Box<dyn Controller>, ControllerBuildError> {
    Ok(match kind {
        ControllerKind::Pid => Box::new(CascadedPid::new(ctrl)?),
        ControllerKind::Mpc => Box::new(MpcController::new(mpc, &ctrl.actuators, budget_clock)?),
        ControllerKind::External => return Err(ControllerBuildError::External),
    })
}
