//! What an NMPC step did, as a value: braking is the controller working, not an error.
use std::fmt;

use clarabel::solver::SolverStatus;

/// Why a QP solve gave no usable solution.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum QpFailure {
    /// The interior-point iteration limit was reached.
    MaxIterations,
    /// `qp_time_limit_s` was reached.
    MaxTime,
    /// The linearized problem has no feasible point.
    PrimalInfeasible,
    /// The linearized problem is unbounded.
    DualInfeasible,
    /// The solver hit a numerical error or stopped making progress.
    Numerical,
    /// The solver refused the in-place data update (a sparsity-pattern mismatch: a bug).
    UpdateRejected,
    /// The QP data (linearization) or its solution had a NaN or infinity.
    NonFinite,
}

impl QpFailure {
    /// The failure for a clarabel status, `None` for `Solved` and `AlmostSolved`.
    pub(crate) fn from_clarabel(status: SolverStatus) -> Option<Self> {
        match status {
            SolverStatus::Solved | SolverStatus::AlmostSolved => None,
            SolverStatus::MaxIterations => Some(Self::MaxIterations),
            SolverStatus::MaxTime => Some(Self::MaxTime),
            SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible => {
                Some(Self::PrimalInfeasible)
            }
            SolverStatus::DualInfeasible | SolverStatus::AlmostDualInfeasible => {
                Some(Self::DualInfeasible)
            }
            SolverStatus::Unsolved
            | SolverStatus::NumericalError
            | SolverStatus::InsufficientProgress
            | SolverStatus::CallbackTerminated => Some(Self::Numerical),
        }
    }
}

/// The outcome of one SQP solve (one or more QPs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SqpOutcome {
    /// `None` when every QP solved; otherwise why the last one failed.
    pub failure: Option<QpFailure>,
    /// QPs solved (the failed one included).
    pub sqp_iterations: usize,
    /// Interior-point iterations summed over the QPs.
    pub qp_iterations: u32,
    /// Largest change of any variable in the last QP (∞ before any).
    pub last_step_inf: f64,
    /// In `converge` mode, whether the step fell below the tolerance.
    pub converged: bool,
}

/// Why the NMPC is braking instead of following its solution.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BrakeReason {
    /// No waypoints have been given.
    NoReference,
    /// The robot state had a NaN or infinity.
    NonFiniteState,
    /// The QP failed.
    Solver(QpFailure),
    /// The last waypoint is reached.
    GoalReached,
}

/// What one [`super::NmpcExpert::step`] did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum NmpcStatus {
    /// The command is the first input of the solution.
    Solved(SqpOutcome),
    /// The command decelerates to rest within the rate limits.
    Braking(BrakeReason),
}

impl NmpcStatus {
    /// True when braking.
    pub fn is_braking(&self) -> bool {
        matches!(self, Self::Braking(_))
    }
}

impl fmt::Display for QpFailure {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Self::MaxIterations => "QP iteration limit",
            Self::MaxTime => "QP time limit",
            Self::PrimalInfeasible => "QP infeasible",
            Self::DualInfeasible => "QP unbounded",
            Self::Numerical => "QP numerical failure",
            Self::UpdateRejected => "QP data update rejected",
            Self::NonFinite => "non-finite QP data or solution",
        })
    }
}

impl fmt::Display for NmpcStatus {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Solved(o) => write!(
                f,
                "solved ({} QP, {} IP iterations)",
                o.sqp_iterations, o.qp_iterations
            ),
            Self::Braking(BrakeReason::NoReference) => write!(f, "braking: no waypoints"),
            Self::Braking(BrakeReason::NonFiniteState) => write!(f, "braking: non-finite state"),
            Self::Braking(BrakeReason::Solver(e)) => write!(f, "braking: {e}"),
            Self::Braking(BrakeReason::GoalReached) => write!(f, "braking: goal reached"),
        }
    }
}
