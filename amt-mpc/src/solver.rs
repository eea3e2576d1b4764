//! The seam between the MPC and a QP backend.

use super::problem::{CondensedQp, HorizonLayout, QpConstants, StepData};
use amt_core::Deadline;

/// How a solve ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum QpStatus {
    /// Converged to the requested tolerance.
    Solved,
    /// Converged only to a reduced accuracy (Clarabel's `AlmostSolved`).
    AlmostSolved,
    /// Iteration cap reached.
    MaxIterations,
    /// Deadline reached during the solve.
    MaxTime,
    /// The solver reports (primal or dual) infeasibility.
    Infeasible,
    /// A factorization or step failed.
    NumericalError,
}

impl QpStatus {
    /// Whether the plan may be used.
    pub fn is_solved(self) -> bool {
        matches!(self, QpStatus::Solved | QpStatus::AlmostSolved)
    }
}

/// Result of one solve.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct QpReport {
    /// Outcome.
    pub status: QpStatus,
    /// Interior-point iterations taken.
    pub iterations: u32,
}

/// The report of an interior point that must stop before `iterations + 1`: the iteration
/// cap is reached or the deadline has passed (checked in that order). `None` = go on.
pub fn iteration_limit(
    iterations: u32,
    max_iter: u32,
    deadline: &Deadline<'_>,
) -> Option<QpReport> {
    let status = if iterations >= max_iter {
        QpStatus::MaxIterations
    } else if deadline.passed() {
        QpStatus::MaxTime
    } else {
        return None;
    };
    Some(QpReport { status, iterations })
}

/// Everything a backend may read for one control step.
pub struct QpProblem<'a> {
    /// Horizon and move blocks.
    pub layout: &'a HorizonLayout,
    /// Weights and limits.
    pub constants: &'a QpConstants,
    /// Model, state, references of this step.
    pub step: &'a StepData,
    /// The condensed QP (built only when the backend asks for it).
    pub condensed: &'a CondensedQp,
}

/// A QP backend. Built once at start-up for a fixed layout; `solve` must not allocate.
pub trait QpSolver {
    /// Short name for reports (`clarabel-condensed`, `fast`, ...).
    fn name(&self) -> &'static str;
    /// Whether [`QpProblem::condensed`] must be built before calling [`Self::solve`].
    fn needs_condensed(&self) -> bool;
    /// Solves the step's QP. The plan is available through [`Self::solution`] when solved.
    fn solve(&mut self, problem: &QpProblem<'_>, deadline: &Deadline<'_>) -> QpReport;
    /// Scaled decision vector `z` (voltage / supply per actuator and block) of the last solve.
    fn solution(&self) -> &[f64];
}
