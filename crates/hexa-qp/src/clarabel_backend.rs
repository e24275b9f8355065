//! Clarabel (interior point): equality rows in a zero cone, each finite inequality side a
//! row of a non-negative cone (`C z + s = hi` and `−C z + s = −lo`), absent sides left
//! out. Presolve and zero-dropping off so that values can be overwritten in place, and a
//! solver is built once per structure, never per step. No warm start (interior point).

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettings, DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
};

use crate::csc::Gathered;
use crate::{Qp, QpBackend, QpError, QpResult, QpSettings, QpStatus};

/// Where each stacked constraint row of Clarabel's `A` comes from.
#[derive(Debug, Clone, Copy)]
enum RowSource {
    Eq(usize),
    Hi(usize),
    Lo(usize),
}

/// Clarabel's interior point behind [`QpBackend`]: equalities in a zero cone, the finite
/// sides of the inequalities in a non-negative cone, data updated in place.
pub struct ClarabelBackend {
    solver: DefaultSolver<f64>,
    /// P and the stacked `[A; C_hi; −C_lo]`.
    m: Gathered,
    rows: Vec<RowSource>,
    // Buffers reused every update and solve.
    b_buf: Vec<f64>,
    y_eq: Vec<f64>,
    y_in: Vec<f64>,
    /// The iteration limit it was set up with (a stop there is `limit_reached`).
    max_iter: u32,
}

/// Fraction of the step to the cone boundary Clarabel takes (its default 0.99). On
/// well-scaled optimal-control QPs a longer step saves an interior-point iteration or two
/// without losing robustness (docs/controllers.md, "LQR and MPC").
const MAX_STEP_FRACTION: f64 = 0.999;

/// Relative tolerance of Clarabel's iterative refinement of each linear solve: two orders
/// below the QP tolerance, within Clarabel's default 1e-13 and 1e-10, so no refinement
/// pass buys digits the answer does not use; tight tolerances keep the default.
fn refinement_reltol(s: &QpSettings) -> f64 {
    (1e-2 * s.eps_abs.min(s.eps_rel)).clamp(1e-13, 1e-10)
}

fn settings(s: &QpSettings) -> Result<DefaultSettings<f64>, QpError> {
    DefaultSettingsBuilder::default()
        .verbose(false)
        .presolve_enable(false)
        .input_sparse_dropzeros(false)
        .max_iter(s.max_iter)
        .tol_gap_abs(s.eps_abs)
        .tol_gap_rel(s.eps_rel)
        .tol_feas(s.eps_abs)
        .max_step_fraction(MAX_STEP_FRACTION)
        .iterative_refinement_reltol(refinement_reltol(s))
        .build()
        .map_err(setup_error)
}

impl ClarabelBackend {
    /// Fixes the structure of `qp` (including which bound sides exist) and builds the
    /// solver with its current values.
    ///
    /// # Errors
    /// [`QpError`] on a malformed problem or a Clarabel set-up failure.
    pub fn new(qp: &Qp, s: &QpSettings) -> Result<Self, QpError> {
        s.validate()?;
        qp.validate()?;
        let n = qp.n;
        let n_eq = qp.a.nrows;
        let mut rows: Vec<RowSource> = (0..n_eq).map(RowSource::Eq).collect();
        let mut hi_row = vec![usize::MAX; qp.c.nrows];
        let mut lo_row = vec![usize::MAX; qp.c.nrows];
        for i in 0..qp.c.nrows {
            if qp.hi[i].is_finite() {
                hi_row[i] = rows.len();
                rows.push(RowSource::Hi(i));
            }
        }
        for i in 0..qp.c.nrows {
            if qp.lo[i].is_finite() {
                lo_row[i] = rows.len();
                rows.push(RowSource::Lo(i));
            }
        }
        let na = qp.a.len();
        let mut stacked: Vec<(usize, usize, usize, f64)> = (0..na)
            .map(|k| (qp.a.rows[k], qp.a.cols[k], k, 1.0))
            .collect();
        for k in 0..qp.c.len() {
            let (i, j) = (qp.c.rows[k], qp.c.cols[k]);
            if hi_row[i] != usize::MAX {
                stacked.push((hi_row[i], j, na + k, 1.0));
            }
            if lo_row[i] != usize::MAX {
                stacked.push((lo_row[i], j, na + k, -1.0));
            }
        }
        let n_in = rows.len() - n_eq;
        let mut me = Self {
            solver: placeholder_solver()?,
            m: Gathered::new(qp, rows.len(), stacked),
            b_buf: vec![0.0; rows.len()],
            y_eq: vec![0.0; n_eq],
            y_in: vec![0.0; qp.c.nrows],
            rows,
            max_iter: s.max_iter,
        };
        me.fill(qp)?;
        let g = &me.m;
        let p = CscMatrix::new(
            n,
            n,
            g.p_map.colptr.clone(),
            g.p_map.rowval.clone(),
            g.p_buf.clone(),
        );
        let a = CscMatrix::new(
            me.rows.len(),
            n,
            g.a_map.colptr.clone(),
            g.a_map.rowval.clone(),
            g.a_buf.clone(),
        );
        let mut cones = Vec::new();
        if n_eq > 0 {
            cones.push(SupportedConeT::ZeroConeT(n_eq));
        }
        if n_in > 0 {
            cones.push(SupportedConeT::NonnegativeConeT(n_in));
        }
        me.solver = DefaultSolver::new(&p, &qp.q, &a, &me.b_buf, &cones, settings(s)?)
            .map_err(setup_error)?;
        Ok(me)
    }

    /// Gathers values into the backend's buffers; checks the sides fixed at set-up stay
    /// finite.
    fn fill(&mut self, qp: &Qp) -> Result<(), QpError> {
        self.m.fill(NAME, qp)?;
        for (b, src) in self.b_buf.iter_mut().zip(&self.rows) {
            *b = match *src {
                RowSource::Eq(i) => qp.b[i],
                RowSource::Hi(i) => qp.hi[i],
                RowSource::Lo(i) => -qp.lo[i],
            };
            if !b.is_finite() {
                return Err(QpError::Update {
                    backend: NAME,
                    what: "a bound that was finite at set-up is not finite now".into(),
                });
            }
        }
        Ok(())
    }
}

/// Clarabel has no empty constructor; a trivial solver fills the slot until the real one
/// is built a few lines later.
fn placeholder_solver() -> Result<DefaultSolver<f64>, QpError> {
    let p = CscMatrix::new(1, 1, vec![0, 0], vec![], vec![]);
    let a = CscMatrix::new(0, 1, vec![0, 0], vec![], vec![]);
    let s = DefaultSettingsBuilder::default()
        .verbose(false)
        .build()
        .map_err(setup_error)?;
    DefaultSolver::new(&p, &[0.0], &a, &[], &[], s).map_err(setup_error)
}

impl QpBackend for ClarabelBackend {
    fn name(&self) -> &'static str {
        NAME
    }

    fn update(&mut self, qp: &Qp) -> Result<(), QpError> {
        self.fill(qp)?;
        let e = |e: clarabel::solver::DataUpdateError| QpError::Update {
            backend: NAME,
            what: e.to_string(),
        };
        self.solver.update_P(&self.m.p_buf).map_err(e)?;
        self.solver.update_q(&qp.q).map_err(e)?;
        self.solver.update_A(&self.m.a_buf).map_err(e)?;
        self.solver.update_b(&self.b_buf).map_err(e)?;
        Ok(())
    }

    fn solve(&mut self) -> QpResult<'_> {
        self.solver.solve();
        let sol = &self.solver.solution;
        let status = match sol.status {
            SolverStatus::Solved => QpStatus::Solved,
            SolverStatus::AlmostSolved => QpStatus::AlmostSolved,
            SolverStatus::MaxIterations => QpStatus::MaxIterations,
            SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible => {
                QpStatus::PrimalInfeasible
            }
            SolverStatus::DualInfeasible | SolverStatus::AlmostDualInfeasible => {
                QpStatus::DualInfeasible
            }
            SolverStatus::NumericalError => QpStatus::NumericalError,
            _ => QpStatus::Other,
        };
        self.y_in.fill(0.0);
        for (k, src) in self.rows.iter().enumerate() {
            match *src {
                RowSource::Eq(i) => self.y_eq[i] = sol.z[k],
                RowSource::Hi(i) => self.y_in[i] += sol.z[k],
                RowSource::Lo(i) => self.y_in[i] -= sol.z[k],
            }
        }
        let finite = sol.x.iter().all(|v| v.is_finite());
        QpResult {
            status: if finite {
                status
            } else {
                QpStatus::NumericalError
            },
            x: &sol.x,
            y_eq: &self.y_eq,
            y_in: &self.y_in,
            objective: sol.obj_val,
            iterations: sol.iterations,
            // Clarabel reports a stop at `max_iter` within its reduced tolerances as
            // AlmostSolved.
            limit_reached: status != QpStatus::Solved && sol.iterations >= self.max_iter,
        }
    }
}

const NAME: &str = "clarabel";

fn setup_error(e: impl std::fmt::Display) -> QpError {
    QpError::Setup {
        backend: NAME,
        what: e.to_string(),
    }
}
