//! QP solvers behind one interface, knowing nothing about drones. Two problem forms:
//!
//! - [`Qp`], a sparse QP
//!   ```text
//!   minimise  ½ zᵀ P z + qᵀ z
//!   subject to  A z = b,   lo ≤ C z ≤ hi
//!   ```
//!   solved by [`QpBackend`]s ([`ClarabelBackend`], `OsqpBackend` with the `osqp`
//!   feature);
//! - [`OcpQp`], an optimal-control QP in stage form (see [`ocp`]), solved by
//!   [`OcpBackend`]s: [`RiccatiBackend`] reads the stages directly, and any [`QpBackend`]
//!   takes it through [`Flattened`].
//!
//! The structure (which entries exist, and which sides of each inequality are finite) is
//! fixed when a backend is set up; the values are overwritten in place before each solve.
//! Callers write values in the order of their own triplet lists or stages; each backend
//! keeps an index map into its own storage, so an update copies numbers and allocates
//! nothing.
//!
//! Duals follow one convention for every backend: `P z + q + Aᵀ y_eq + Cᵀ y_in = 0`, with
//! `y_in > 0` on an active upper bound and `< 0` on an active lower bound.
#![allow(non_snake_case)]

mod clarabel_backend;
pub mod csc;
pub mod kkt;
pub mod ocp;
#[cfg(feature = "osqp")]
mod osqp_backend;
pub mod riccati;

pub use clarabel_backend::ClarabelBackend;
pub use csc::Triplets;
pub use kkt::{kkt_residuals, KktResiduals, KktWorkspace};
pub use ocp::{BackendTimes, Flattened, OcpBackend, OcpPattern, OcpQp, OcpStage, OcpTerminal};
#[cfg(feature = "osqp")]
pub use osqp_backend::OsqpBackend;
pub use riccati::RiccatiBackend;

use thiserror::Error;

/// A QP's structure and current values. See the crate docs for the form.
#[derive(Debug, Clone, PartialEq)]
pub struct Qp {
    /// Number of variables.
    pub n: usize,
    /// Upper-triangular entries of P (row ≤ column), values in `p_val`.
    pub p: Triplets,
    /// Values of the entries of `p`, in its order.
    pub p_val: Vec<f64>,
    /// Linear cost.
    pub q: Vec<f64>,
    /// Equality rows.
    pub a: Triplets,
    /// Values of the entries of `a`, in its order.
    pub a_val: Vec<f64>,
    /// Right-hand side of the equalities.
    pub b: Vec<f64>,
    /// Inequality rows; a side that is infinite at set-up is left out of the problem.
    pub c: Triplets,
    /// Values of the entries of `c`, in its order.
    pub c_val: Vec<f64>,
    /// Lower sides of the inequalities (−∞: absent).
    pub lo: Vec<f64>,
    /// Upper sides of the inequalities (+∞: absent).
    pub hi: Vec<f64>,
}

impl Qp {
    /// An empty problem over `n` variables with `m_eq` equality and `m_in` inequality rows.
    #[must_use]
    pub fn new(n: usize, m_eq: usize, m_in: usize) -> Self {
        Self {
            n,
            p: Triplets::new(n, n),
            p_val: Vec::new(),
            q: vec![0.0; n],
            a: Triplets::new(m_eq, n),
            a_val: Vec::new(),
            b: vec![0.0; m_eq],
            c: Triplets::new(m_in, n),
            c_val: Vec::new(),
            lo: vec![f64::NEG_INFINITY; m_in],
            hi: vec![f64::INFINITY; m_in],
        }
    }

    /// Objective value at `z`.
    #[must_use]
    pub fn objective(&self, z: &[f64]) -> f64 {
        let mut v: f64 = self.q.iter().zip(z).map(|(q, z)| q * z).sum();
        for (k, (&i, &j)) in self.p.rows.iter().zip(&self.p.cols).enumerate() {
            let w = self.p_val[k] * z[i] * z[j];
            v += if i == j { 0.5 * w } else { w };
        }
        v
    }

    /// Checks sizes, index ranges, upper-triangularity of P and finiteness of values.
    ///
    /// # Errors
    /// [`QpError::Structure`] naming what is wrong.
    pub fn validate(&self) -> Result<(), QpError> {
        let bad = |what: String| Err(QpError::Structure { what });
        if self.p_val.len() != self.p.len()
            || self.a_val.len() != self.a.len()
            || self.c_val.len() != self.c.len()
        {
            return bad("values and triplets differ in length".into());
        }
        if self.q.len() != self.n || self.b.len() != self.a.nrows {
            return bad("q or b has the wrong length".into());
        }
        if self.lo.len() != self.c.nrows || self.hi.len() != self.c.nrows {
            return bad("lo or hi has the wrong length".into());
        }
        if self.p.rows.iter().zip(&self.p.cols).any(|(i, j)| i > j) {
            return bad("P entries must be upper triangular".into());
        }
        for t in [&self.p, &self.a, &self.c] {
            t.check()?;
        }
        Ok(())
    }
}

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

/// A QP backend: structure fixed at set-up, values overwritten per solve, status as a
/// value. Implementations must not allocate in `update` or `solve` beyond what the
/// underlying solver does itself.
pub trait QpBackend: Send {
    /// Name as on the command line.
    fn name(&self) -> &'static str;
    /// Copies the values of `qp` (same structure as at set-up) into the backend.
    ///
    /// # Errors
    /// [`QpError::Update`] if the structure differs or a value that must stay finite is not.
    fn update(&mut self, qp: &Qp) -> Result<(), QpError>;
    /// Whether [`QpBackend::warm_start`] does anything: callers skip building a starting
    /// point for a backend that would ignore it.
    fn uses_warm_start(&self) -> bool {
        false
    }
    /// Hints a primal starting point (ignored unless [`QpBackend::uses_warm_start`]).
    fn warm_start(&mut self, _x: &[f64]) {}
    /// Solves with the current values.
    fn solve(&mut self) -> QpResult<'_>;
}
