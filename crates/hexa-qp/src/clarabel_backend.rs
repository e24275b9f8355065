//! Clarabel (interior point): equality rows in a zero cone, each finite inequality side a
//! row of a non-negative cone (`C z + s = hi` and `−C z + s = −lo`), absent sides left
//! out. Presolve and zero-dropping off so that values can be overwritten in place, and a
//! solver is built once per structure, never per step. No warm start (interior point).

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettings, DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
};

use crate::csc::CscPattern;
use crate::{Qp, QpBackend, QpError, QpResult, QpSettings, QpStatus};

/// Where each stacked constraint row of Clarabel's `A` comes from.
#[derive(Debug, Clone, Copy)]
enum RowSource {
    Eq(usize),
    Hi(usize),
    Lo(usize),
}

pub struct ClarabelBackend {
    solver: DefaultSolver<f64>,
    p_map: CscPattern,
    /// Stacked `[A; C_hi; −C_lo]`; sources index into the concatenation
    /// `[a_val, c_val]`, with the sign held separately.
    a_map: CscPattern,
    a_sign: Vec<f64>,
    rows: Vec<RowSource>,
    // Buffers reused every update and solve.
    p_buf: Vec<f64>,
    a_src: Vec<f64>,
    a_buf: Vec<f64>,
    b_buf: Vec<f64>,
    y_eq: Vec<f64>,
    y_in: Vec<f64>,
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
        .build()
        .map_err(|e| QpError::Setup(e.to_string()))
}

impl ClarabelBackend {
    /// Fixes the structure of `qp` (including which bound sides exist) and builds the
    /// solver with its current values.
    ///
    /// # Errors
    /// [`QpError`] on a malformed problem or a Clarabel set-up failure.
    pub fn new(qp: &Qp, s: &QpSettings) -> Result<Self, QpError> {
        qp.validate()?;
        let n = qp.n;
        let p_map = CscPattern::from_entries(
            n,
            n,
            (0..qp.p.len())
                .map(|k| (qp.p.rows[k], qp.p.cols[k], k))
                .collect(),
        );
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
        let mut entries = Vec::new();
        let mut signs_by_src = Vec::new();
        for k in 0..qp.a.len() {
            entries.push((qp.a.rows[k], qp.a.cols[k], signs_by_src.len()));
            signs_by_src.push((k, 1.0));
        }
        let na = qp.a.len();
        for k in 0..qp.c.len() {
            let (i, j) = (qp.c.rows[k], qp.c.cols[k]);
            if hi_row[i] != usize::MAX {
                entries.push((hi_row[i], j, signs_by_src.len()));
                signs_by_src.push((na + k, 1.0));
            }
            if lo_row[i] != usize::MAX {
                entries.push((lo_row[i], j, signs_by_src.len()));
                signs_by_src.push((na + k, -1.0));
            }
        }
        let mut a_map = CscPattern::from_entries(rows.len(), n, entries);
        // Re-point sources at the concatenated value array and keep the signs aside.
        let a_sign: Vec<f64> = a_map.source.iter().map(|&s| signs_by_src[s].1).collect();
        for s in &mut a_map.source {
            *s = signs_by_src[*s].0;
        }
        let n_in = rows.len() - n_eq;
        let mut me = Self {
            solver: placeholder_solver()?,
            p_buf: vec![0.0; p_map.source.len()],
            a_src: vec![0.0; na + qp.c.len()],
            a_buf: vec![0.0; a_map.source.len()],
            b_buf: vec![0.0; rows.len()],
            y_eq: vec![0.0; n_eq],
            y_in: vec![0.0; qp.c.nrows],
            p_map,
            a_map,
            a_sign,
            rows,
        };
        me.fill(qp)?;
        let p = CscMatrix::new(
            n,
            n,
            me.p_map.colptr.clone(),
            me.p_map.rowval.clone(),
            me.p_buf.clone(),
        );
        let a = CscMatrix::new(
            me.rows.len(),
            n,
            me.a_map.colptr.clone(),
            me.a_map.rowval.clone(),
            me.a_buf.clone(),
        );
        let mut cones = Vec::new();
        if n_eq > 0 {
            cones.push(SupportedConeT::ZeroConeT(n_eq));
        }
        if n_in > 0 {
            cones.push(SupportedConeT::NonnegativeConeT(n_in));
        }
        me.solver = DefaultSolver::new(&p, &qp.q, &a, &me.b_buf, &cones, settings(s)?)
            .map_err(|e| QpError::Setup(e.to_string()))?;
        Ok(me)
    }

    /// Gathers values into the backend's buffers; checks the sides fixed at set-up stay
    /// finite.
    fn fill(&mut self, qp: &Qp) -> Result<(), QpError> {
        if qp.p_val.len() != self.p_buf.len() || qp.a_val.len() + qp.c_val.len() != self.a_src.len()
        {
            return Err(QpError::Update("structure differs from set-up".into()));
        }
        self.p_map.gather(&qp.p_val, &mut self.p_buf);
        let na = qp.a_val.len();
        self.a_src[..na].copy_from_slice(&qp.a_val);
        self.a_src[na..].copy_from_slice(&qp.c_val);
        self.a_map.gather(&self.a_src, &mut self.a_buf);
        for (v, s) in self.a_buf.iter_mut().zip(&self.a_sign) {
            *v *= s;
        }
        for (b, src) in self.b_buf.iter_mut().zip(&self.rows) {
            *b = match *src {
                RowSource::Eq(i) => qp.b[i],
                RowSource::Hi(i) => qp.hi[i],
                RowSource::Lo(i) => -qp.lo[i],
            };
            if !b.is_finite() {
                return Err(QpError::Update(
                    "a bound that was finite at set-up is not finite now".into(),
                ));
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
        .map_err(|e| QpError::Setup(e.to_string()))?;
    DefaultSolver::new(&p, &[0.0], &a, &[], &[], s).map_err(|e| QpError::Setup(e.to_string()))
}

impl QpBackend for ClarabelBackend {
    fn name(&self) -> &'static str {
        "clarabel"
    }

    fn update(&mut self, qp: &Qp) -> Result<(), QpError> {
        self.fill(qp)?;
        let e = |e: clarabel::solver::DataUpdateError| QpError::Update(e.to_string());
        self.solver.update_P(&self.p_buf).map_err(e)?;
        self.solver.update_q(&qp.q).map_err(e)?;
        self.solver.update_A(&self.a_buf).map_err(e)?;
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
        }
    }
}
