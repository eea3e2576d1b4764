//! The seam between the supervisory layer and an actuator controller (PID or MPC).

use ipc_types::{ACTUATORS, Sensors};

/// Which actuator controller produced a command (carried in IPC messages and reports).
#[repr(u8)]
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ControllerKind {
    /// Cascaded PID: position, speed and current loop per actuator.
    Pid = 1,
    /// Linear MPC re-linearized every control step, solved as a QP.
    Mpc = 2,
}

impl ControllerKind {
    /// Lower-case name used in reports and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            ControllerKind::Pid => "pid",
            ControllerKind::Mpc => "mpc",
        }
    }
}

/// Everything an actuator controller gets for one control step.
#[derive(Clone, Copy, Debug)]
pub struct ControlInput<'a> {
    /// The latest measurements.
    pub sensors: &'a Sensors,
    /// Reference positions `[clutch, select, shift]`, m, from the supervisory layer.
    pub reference_m: [f64; ACTUATORS],
    /// Gear whose synchronizer the shift actuator is working on (its ratio matters to the
    /// synchronizer model); 0 when none.
    pub target_gear: i32,
    /// Control period, s (plant tick times the controller divisor).
    pub dt_s: f64,
}

/// Counters an actuator controller keeps for the report (PID counts only its steps).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct ControllerStats {
    /// Control steps computed.
    pub steps: u64,
    /// Optimizations attempted (MPC only).
    pub solves: u64,
    /// Steps where the fallback law was applied instead of the optimizer's plan.
    pub fallbacks: u64,
    /// Fallbacks because the solve exceeded its time budget.
    pub fallbacks_time_budget: u64,
    /// Fallbacks because the solver did not report a solution.
    pub fallbacks_not_solved: u64,
}

/// An actuator controller: measurements and references in, three motor voltages out.
///
/// Implementations allocate in their constructor only; `update` and `reset` run on the
/// real-time path and must not allocate.
pub trait Controller {
    /// Which kind this is.
    fn kind(&self) -> ControllerKind;
    /// Forget internal state (integrators, filters, previous plans, the previous input), so
    /// that the next [`Controller::update`] commands what a freshly built controller would
    /// for the same input. The TCU calls it when the plant leaves its safe state (the motors
    /// were unpowered, so nothing learned while they were is valid). Must not allocate.
    /// Counters ([`Controller::stats`]) are kept.
    fn reset(&mut self);
    /// One control step: returns motor voltages `[clutch, select, shift]`, V, already
    /// limited to the supply voltage.
    fn update(&mut self, input: &ControlInput<'_>) -> [f64; ACTUATORS];
    /// Counters for the report.
    fn stats(&self) -> ControllerStats {
        ControllerStats::default()
    }
}

/// A boxed controller is a controller (lets [`crate::Tcu`] hold `Box<dyn Controller>`).
impl<C: Controller + ?Sized> Controller for Box<C> {
    fn kind(&self) -> ControllerKind {
        (**self).kind()
    }

    fn reset(&mut self) {
        (**self).reset();
    }

    fn update(&mut self, input: &ControlInput<'_>) -> [f64; ACTUATORS] {
        (**self).update(input)
    }

    fn stats(&self) -> ControllerStats {
        (**self).stats()
    }
}
