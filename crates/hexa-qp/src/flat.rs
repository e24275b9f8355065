//! The sparse QP form and the interface its backends implement.

use crate::csc::Triplets;
use crate::{QpError, QpResult};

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
    /// How it solves, for the step's record (default: an interior point).
    fn path(&self) -> crate::SolvePath {
        crate::SolvePath::InteriorPoint
    }
}
