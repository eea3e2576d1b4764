//! Builds the actuator controller a run asks for, the same way in every binary.

use crate::config::{ConfigError, CtrlConfig};
use crate::controller::{Controller, ControllerKind};
use crate::mpc::{FrozenClock, MonotonicClock, MpcBuildError, MpcConfig, MpcController};
use crate::pid::CascadedPid;

/// Which clock measures the MPC's solve time against its budget.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BudgetClock {
    /// Never advances: the budget never triggers a fallback. For lock-step and in-process
    /// runs, which must be bit-reproducible whatever the machine's speed.
    Frozen,
    /// CLOCK_MONOTONIC: real-time runs, where a late plan is a real fault.
    Monotonic,
}

/// Why the controller could not be built.
#[derive(Debug, thiserror::Error)]
pub enum ControllerBuildError {
    /// The controller calibration is invalid.
    #[error("{0}")]
    Config(#[from] ConfigError),
    /// The MPC could not be built.
    #[error("MPC: {0}")]
    Mpc(#[from] MpcBuildError),
}

/// Builds the `kind` controller: PID from `ctrl`, MPC from `mpc` with its solve time
/// measured on `budget_clock`.
pub fn build_controller(
    kind: ControllerKind,
    ctrl: &CtrlConfig,
    mpc: &MpcConfig,
    budget_clock: BudgetClock,
) -> Result<Box<dyn Controller>, ControllerBuildError> {
    Ok(match kind {
        ControllerKind::Pid => Box::new(CascadedPid::new(ctrl)?),
        ControllerKind::Mpc => {
            let clock: Box<dyn crate::mpc::SolveClock> = match budget_clock {
                BudgetClock::Frozen => Box::new(FrozenClock),
                BudgetClock::Monotonic => Box::new(MonotonicClock::new()),
            };
            Box::new(MpcController::new(mpc, clock)?)
        }
    })
}
