//! `HexaStepStats`: what one control step cost and how it ended, as `log.csv` records it.

use hexa_control::{ControlOutput, Fallback, QpStatus, SolvePath};

/// A QP's outcome in a step.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum HexaQpStatus {
    /// No QP was solved (the LQR).
    HexaQpNone = 0,
    /// Converged to the tolerances.
    HexaQpSolved = 1,
    /// Converged to the reduced tolerances only (flown, counted as inexact).
    HexaQpAlmostSolved = 2,
    /// Stopped at the iteration limit (with a deadline: the budget).
    HexaQpMaxIterations = 3,
    /// The constraints cannot all hold.
    HexaQpPrimalInfeasible = 4,
    /// The objective is unbounded below.
    HexaQpDualInfeasible = 5,
    /// The solver lost accuracy.
    HexaQpNumericalError = 6,
    /// Any other outcome.
    HexaQpOther = 7,
}

/// Which path the QP backend took in a step.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum HexaSolvePath {
    /// No QP, or a backend that does not say.
    HexaPathNone = 0,
    /// The Riccati backend's guess, prepared before the measurement, held.
    HexaPathHeld = 1,
    /// An active-set guess after the measurement held.
    HexaPathActiveSet = 2,
    /// An interior point ran.
    HexaPathInteriorPoint = 3,
    /// ADMM iterations ran (OSQP).
    HexaPathAdmm = 4,
}

/// What acted when the optimiser gave no usable answer.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum HexaFallback {
    /// The step's own answer was flown.
    HexaFallbackNone = 0,
    /// The previous plan, shifted by one step.
    HexaFallbackShiftedPlan = 1,
    /// The LQR about the reference.
    HexaFallbackLqr = 2,
}

/// One step's statistics (what `log.csv` records per step).
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct HexaStepStats {
    /// The QP's outcome.
    pub qp_status: HexaQpStatus,
    /// The backend's path.
    pub qp_path: HexaSolvePath,
    /// Solver iterations.
    pub iterations: u32,
    /// Time in the QP solver, µs.
    pub solve_us: f64,
    /// Set when the command is a fallback's.
    pub fallback: HexaFallback,
    /// A working rotor's command sits at a limit.
    pub saturated: bool,
    /// The solve stopped at the deadline's budget and its best iterate was flown.
    pub deadline_exit: bool,
    /// The measurement was far from the prediction: stage 0 was linearised again.
    pub relinearised: bool,
    /// The answer's largest KKT residual when it was checked, else NaN.
    pub kkt_residual: f64,
    /// The QP's objective at the answer, else NaN.
    pub objective: f64,
    /// The bound sides the answer holds or leaves against the shifted plan it started
    /// from (rows within 1e-6 of a bound, relative to 1 + |bound|); −1 without a plan or
    /// an answer flown.
    pub active_changes: i64,
}

impl HexaStepStats {
    pub(crate) fn of<const ROTORS: usize>(out: &ControlOutput<ROTORS>) -> Self {
        let s = &out.stats;
        let qp_status = match s.qp_status {
            None => HexaQpStatus::HexaQpNone,
            Some(QpStatus::Solved) => HexaQpStatus::HexaQpSolved,
            Some(QpStatus::AlmostSolved) => HexaQpStatus::HexaQpAlmostSolved,
            Some(QpStatus::MaxIterations) => HexaQpStatus::HexaQpMaxIterations,
            Some(QpStatus::PrimalInfeasible) => HexaQpStatus::HexaQpPrimalInfeasible,
            Some(QpStatus::DualInfeasible) => HexaQpStatus::HexaQpDualInfeasible,
            Some(QpStatus::NumericalError) => HexaQpStatus::HexaQpNumericalError,
            Some(QpStatus::Other) => HexaQpStatus::HexaQpOther,
        };
        let qp_path = match s.phases.backend.and_then(|b| b.path()) {
            None => HexaSolvePath::HexaPathNone,
            Some(SolvePath::Held) => HexaSolvePath::HexaPathHeld,
            Some(SolvePath::ActiveSet) => HexaSolvePath::HexaPathActiveSet,
            Some(SolvePath::InteriorPoint) => HexaSolvePath::HexaPathInteriorPoint,
            Some(SolvePath::Admm) => HexaSolvePath::HexaPathAdmm,
        };
        let fallback = match s.fallback {
            None => HexaFallback::HexaFallbackNone,
            Some(Fallback::ShiftedPlan) => HexaFallback::HexaFallbackShiftedPlan,
            Some(Fallback::Lqr) => HexaFallback::HexaFallbackLqr,
        };
        Self {
            qp_status,
            qp_path,
            iterations: s.iterations,
            solve_us: s.solve_us,
            fallback,
            saturated: s.saturated,
            deadline_exit: s.deadline_exit,
            relinearised: s.relinearised,
            kkt_residual: s.kkt_residual.unwrap_or(f64::NAN),
            objective: s.objective.unwrap_or(f64::NAN),
            active_changes: s
                .active_changes
                .and_then(|n| i64::try_from(n).ok())
                .unwrap_or(-1),
        }
    }
}
