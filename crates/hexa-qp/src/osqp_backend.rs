//! OSQP 0.6 (ADMM, first order; the crate vendors its C sources, so it builds offline
//! with cmake, where OSQP 1.x's build fetches a dependency from the network): `l ≤ [A; C] z ≤ u` with equality rows as `l = u = b` and an
//! absent side as ±1e30 (OSQP's infinity). Matrices and vectors updated in place,
//! warm-started from a primal guess (the shifted previous plan). Polishing (a solve on
//! the identified active set for a high-accuracy answer) as the settings say.

use std::borrow::Cow;

use osqp::{CscMatrix, Problem, Settings, Status};

use crate::csc::{CscPattern, Gathered};
use crate::{Qp, QpBackend, QpError, QpResult, QpSettings, QpStatus};

const OSQP_INF: f64 = 1e30;

/// OSQP's ADMM behind [`QpBackend`]: equalities as rows with equal bounds, warm-started
/// from the caller's point, matrices updated in one call (each separate update
/// refactorises its KKT system).
pub struct OsqpBackend {
    problem: Problem,
    /// P and the stacked `[A; C]`.
    m: Gathered,
    n_eq: usize,
    l_buf: Vec<f64>,
    u_buf: Vec<f64>,
    x: Vec<f64>,
    y_eq: Vec<f64>,
    y_in: Vec<f64>,
    /// The iteration limit it was set up with (a stop there is `limit_reached`).
    max_iter: u32,
}

fn settings(s: &QpSettings) -> Settings {
    Settings::default()
        .verbose(false)
        .eps_abs(s.eps_abs)
        .eps_rel(s.eps_rel)
        .max_iter(s.max_iter)
        .polish(s.polish)
        .warm_start(true)
        // Checking every 10 iterations (OSQP's default is 25): warm-started solves of a few
        // tens of iterations stop close to where they converge.
        .check_termination(Some(10))
}

fn borrowed<'a>(m: &'a CscPattern, data: &'a [f64]) -> CscMatrix<'a> {
    CscMatrix {
        nrows: m.nrows,
        ncols: m.ncols,
        indptr: Cow::Borrowed(&m.colptr),
        indices: Cow::Borrowed(&m.rowval),
        data: Cow::Borrowed(data),
    }
}

impl OsqpBackend {
    /// # Errors
    /// [`QpError`] on a malformed problem or an OSQP set-up failure.
    pub fn new(qp: &Qp, s: &QpSettings) -> Result<Self, QpError> {
        s.validate()?;
        qp.validate()?;
        let n = qp.n;
        let n_eq = qp.a.nrows;
        let na = qp.a.len();
        let mut stacked: Vec<(usize, usize, usize, f64)> = (0..na)
            .map(|k| (qp.a.rows[k], qp.a.cols[k], k, 1.0))
            .collect();
        stacked.extend((0..qp.c.len()).map(|k| (n_eq + qp.c.rows[k], qp.c.cols[k], na + k, 1.0)));
        let m = n_eq + qp.c.nrows;
        let mut me = Self {
            problem: placeholder()?,
            m: Gathered::new(qp, m, stacked),
            l_buf: vec![0.0; m],
            u_buf: vec![0.0; m],
            x: vec![0.0; n],
            y_eq: vec![0.0; n_eq],
            y_in: vec![0.0; qp.c.nrows],
            n_eq,
            max_iter: s.max_iter,
        };
        me.fill(qp)?;
        me.problem = Problem::new(
            borrowed(&me.m.p_map, &me.m.p_buf),
            &qp.q,
            borrowed(&me.m.a_map, &me.m.a_buf),
            &me.l_buf,
            &me.u_buf,
            &settings(s),
        )
        .map_err(|e| QpError::Setup {
            backend: NAME,
            what: format!("{e:?}"),
        })?;
        Ok(me)
    }

    fn fill(&mut self, qp: &Qp) -> Result<(), QpError> {
        self.m.fill(NAME, qp)?;
        self.l_buf[..self.n_eq].copy_from_slice(&qp.b);
        self.u_buf[..self.n_eq].copy_from_slice(&qp.b);
        for (i, (lo, hi)) in qp.lo.iter().zip(&qp.hi).enumerate() {
            self.l_buf[self.n_eq + i] = lo.max(-OSQP_INF);
            self.u_buf[self.n_eq + i] = hi.min(OSQP_INF);
        }
        if self.l_buf.iter().chain(&self.u_buf).any(|v| v.is_nan()) {
            return Err(QpError::Update {
                backend: NAME,
                what: "NaN bound".into(),
            });
        }
        Ok(())
    }
}

/// OSQP has no empty constructor; a one-variable problem fills the slot until set-up.
fn placeholder() -> Result<Problem, QpError> {
    let p = CscMatrix {
        nrows: 1,
        ncols: 1,
        indptr: Cow::Owned(vec![0, 1]),
        indices: Cow::Owned(vec![0]),
        data: Cow::Owned(vec![1.0]),
    };
    let a = CscMatrix {
        nrows: 1,
        ncols: 1,
        indptr: Cow::Owned(vec![0, 1]),
        indices: Cow::Owned(vec![0]),
        data: Cow::Owned(vec![1.0]),
    };
    Problem::new(
        p,
        &[0.0],
        a,
        &[-1.0],
        &[1.0],
        &Settings::default().verbose(false),
    )
    .map_err(|e| QpError::Setup {
        backend: NAME,
        what: format!("{e:?}"),
    })
}

impl QpBackend for OsqpBackend {
    fn name(&self) -> &'static str {
        NAME
    }

    fn path(&self) -> crate::SolvePath {
        crate::SolvePath::Admm
    }

    fn uses_warm_start(&self) -> bool {
        true
    }

    fn update(&mut self, qp: &Qp) -> Result<(), QpError> {
        self.fill(qp)?;
        // One call for both: each separate matrix update refactorises the KKT system.
        self.problem.update_P_A(
            borrowed(&self.m.p_map, &self.m.p_buf),
            borrowed(&self.m.a_map, &self.m.a_buf),
        );
        self.problem.update_lin_cost(&qp.q);
        self.problem.update_bounds(&self.l_buf, &self.u_buf);
        Ok(())
    }

    fn warm_start(&mut self, x: &[f64]) {
        if x.len() == self.x.len() && x.iter().all(|v| v.is_finite()) {
            self.problem.warm_start_x(x);
        }
    }

    fn solve(&mut self) -> QpResult<'_> {
        let status = self.problem.solve();
        let (st, sol) = match &status {
            Status::Solved(s) => (QpStatus::Solved, Some(s)),
            Status::SolvedInaccurate(s) => (QpStatus::AlmostSolved, Some(s)),
            Status::MaxIterationsReached(s) => (QpStatus::MaxIterations, Some(s)),
            Status::TimeLimitReached(s) => (QpStatus::Other, Some(s)),
            Status::PrimalInfeasible(_) | Status::PrimalInfeasibleInaccurate(_) => {
                (QpStatus::PrimalInfeasible, None)
            }
            Status::DualInfeasible(_) | Status::DualInfeasibleInaccurate(_) => {
                (QpStatus::DualInfeasible, None)
            }
            _ => (QpStatus::NumericalError, None),
        };
        let iterations = status.iter();
        let mut objective = f64::NAN;
        let mut st = st;
        if let Some(s) = sol {
            self.x.copy_from_slice(s.x());
            let y = s.y();
            self.y_eq.copy_from_slice(&y[..self.n_eq]);
            self.y_in.copy_from_slice(&y[self.n_eq..]);
            objective = s.obj_val();
            if self.x.iter().any(|v| !v.is_finite()) {
                st = QpStatus::NumericalError;
            }
        } else {
            self.x.fill(f64::NAN);
        }
        QpResult {
            status: st,
            x: &self.x,
            y_eq: &self.y_eq,
            y_in: &self.y_in,
            objective,
            iterations,
            // OSQP reports a stop at `max_iter` within its inaccurate tolerances as
            // SolvedInaccurate.
            limit_reached: st != QpStatus::Solved && iterations >= self.max_iter,
        }
    }
}

const NAME: &str = "osqp";
