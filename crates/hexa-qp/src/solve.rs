//! What every solve is told and what it answers: settings, status, result, errors.

use thiserror::Error;

/// How a solve ended. Only [`QpStatus::Solved`] and [`QpStatus::AlmostSolved`] carry a
/// usable solution.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum QpStatus {
    /// Converged to the tolerances.
    Solved,
    /// Converged to the reduced tolerances only.
    AlmostSolved,
    /// Stopped at the iteration limit.
    MaxIterations,
    /// The constraints cannot all hold.
    PrimalInfeasible,
    /// The objective is unbounded below.
    DualInfeasible,
    /// The solver lost accuracy (a failed factorisation, a non-finite iterate).
    NumericalError,
    /// Any other outcome (time limit, insufficient progress, …).
    Other,
}

impl QpStatus {
    /// Name as in logs: `solved`, `almost_solved`, `max_iterations`, `primal_infeasible`,
    /// `dual_infeasible`, `numerical_error`, `other`.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Self::Solved => "solved",
            Self::AlmostSolved => "almost_solved",
            Self::MaxIterations => "max_iterations",
            Self::PrimalInfeasible => "primal_infeasible",
            Self::DualInfeasible => "dual_infeasible",
            Self::NumericalError => "numerical_error",
            Self::Other => "other",
        }
    }

    #[must_use]
    /// Whether the answer may be used.
    pub fn is_usable(self) -> bool {
        matches!(self, Self::Solved | Self::AlmostSolved)
    }
}

/// The result of one solve. The vectors are owned by the backend and overwritten by the
/// next solve.
#[derive(Debug, Clone, Copy)]
pub struct QpResult<'a> {
    /// How the solve ended.
    pub status: QpStatus,
    /// The primal solution.
    pub x: &'a [f64],
    /// Multipliers of the equalities.
    pub y_eq: &'a [f64],
    /// Multipliers of the inequalities (> 0 on an active upper side).
    pub y_in: &'a [f64],
    /// The objective at `x`.
    pub objective: f64,
    /// Iterations taken.
    pub iterations: u32,
    /// Stopped by the iteration limit ([`QpSettings::max_iter`], or a step's budget):
    /// the answer is an iterate the solve had when it stopped, whatever `status` says
    /// (`MaxIterations`, or `AlmostSolved` where that iterate met the reduced tolerances).
    pub limit_reached: bool,
}

/// Errors at set-up or update: misuse, not solver outcomes (those are [`QpStatus`]).
/// Each says what failed and where (the backend, or the setting).
#[derive(Debug, Clone, PartialEq, Error)]
pub enum QpError {
    /// The problem's sizes, indices or values are inconsistent (any backend).
    #[error("QP structure: {what}")]
    Structure {
        /// What is inconsistent.
        what: String,
    },
    /// A well-formed problem the backend cannot take (a layout it does not read).
    #[error("QP structure not supported by the {backend} backend: {what}")]
    Unsupported {
        /// The backend's name.
        backend: &'static str,
        /// What it refuses.
        what: String,
    },
    /// New values do not fit the structure set up, or a value that must stay finite is not.
    #[error("QP update ({backend}): {what}")]
    Update {
        /// The backend's name.
        backend: &'static str,
        /// What does not fit.
        what: String,
    },
    /// The underlying solver refused its set-up.
    #[error("QP backend set-up failed ({backend}): {what}")]
    Setup {
        /// The backend's name.
        backend: &'static str,
        /// The solver's own message.
        what: String,
    },
    /// A setting is out of its range.
    #[error("QP setting {field}: {reason}")]
    Settings {
        /// The setting's name, as the field of [`QpSettings`].
        field: &'static str,
        /// What is wrong, starting with the value.
        reason: String,
    },
}

/// Backend tolerances. Defaults (interior point): 1e-8 absolute and relative on gap and
/// feasibility, 100 iterations. [`QpSettings::validate`] says whether a set is usable;
/// the backends call it at set-up.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct QpSettings {
    /// Absolute tolerance on feasibility and gap.
    pub eps_abs: f64,
    /// Relative tolerance on feasibility and gap.
    pub eps_rel: f64,
    /// Iteration limit: a solve that reaches it ends in [`QpStatus::MaxIterations`].
    pub max_iter: u32,
    /// OSQP only: polish the ADMM answer on its active set.
    pub polish: bool,
}

impl Default for QpSettings {
    fn default() -> Self {
        Self {
            eps_abs: 1e-8,
            eps_rel: 1e-8,
            max_iter: 100,
            polish: false,
        }
    }
}

/// Most iterations a setting may ask for: every solve must end in bounded time.
pub const MAX_ITERATIONS: u32 = 1_000_000;

impl QpSettings {
    /// Tolerances positive, finite and below 1 (a relative tolerance of 1 accepts
    /// anything); at least one and at most [`MAX_ITERATIONS`] iterations.
    ///
    /// # Errors
    /// [`QpError::Settings`] naming the field.
    pub fn validate(&self) -> Result<(), QpError> {
        for (field, v) in [("eps_abs", self.eps_abs), ("eps_rel", self.eps_rel)] {
            if !(v.is_finite() && v > 0.0 && v < 1.0) {
                return Err(QpError::Settings {
                    field,
                    reason: format!("{v}: must be a positive number below 1"),
                });
            }
        }
        if self.max_iter == 0 || self.max_iter > MAX_ITERATIONS {
            return Err(QpError::Settings {
                field: "max_iter",
                reason: format!("{}: must be between 1 and {MAX_ITERATIONS}", self.max_iter),
            });
        }
        Ok(())
    }

    /// For a first-order method (OSQP): 1e-4 absolute and relative, 4000 iterations, no
    /// polishing: about as accurate in closed loop as an interior point at 1e-8 on the
    /// MPC problems of this project, at a fraction of the iterations (docs/performance.md has the
    /// measurements).
    #[must_use]
    pub fn first_order() -> Self {
        Self {
            eps_abs: 1e-4,
            eps_rel: 1e-4,
            max_iter: 4000,
            polish: false,
        }
    }

    /// High accuracy for a first-order method (cross-checks): 1e-9, polishing on.
    #[must_use]
    pub fn first_order_accurate() -> Self {
        Self {
            eps_abs: 1e-9,
            eps_rel: 1e-9,
            max_iter: 20000,
            polish: true,
        }
    }
}
