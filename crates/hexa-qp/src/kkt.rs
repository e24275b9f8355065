//! KKT residuals computed from the problem data alone, independently of any backend, to
//! check what a backend returns.

use crate::Qp;

/// Infinity norms of the optimality conditions.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct KktResiduals {
    /// `‖P z + q + Aᵀ y_eq + Cᵀ y_in‖∞`
    pub stationarity: f64,
    /// `‖A z − b‖∞`
    pub equality: f64,
    /// Largest bound violation of `lo ≤ C z ≤ hi`.
    pub inequality: f64,
    /// Largest `|y_in,i| · distance of (C z)_i from the bound its sign names`, and any
    /// dual of the wrong sign for an infinite side.
    pub complementarity: f64,
}

impl KktResiduals {
    #[must_use]
    /// The largest of the four residuals.
    pub fn max(&self) -> f64 {
        self.stationarity
            .max(self.equality)
            .max(self.inequality)
            .max(self.complementarity)
    }
}

/// Residuals of `(z, y_eq, y_in)` for `qp` (allocates its workspace; see
/// [`KktWorkspace`] for repeated checks).
#[must_use]
pub fn kkt_residuals(qp: &Qp, z: &[f64], y_eq: &[f64], y_in: &[f64]) -> KktResiduals {
    KktWorkspace::new(qp).residuals(qp, z, y_eq, y_in)
}

/// The vectors a KKT check needs, sized for one problem structure, so that checking an
/// answer every control step allocates nothing.
#[derive(Debug, Clone)]
pub struct KktWorkspace {
    grad: Vec<f64>,
    az: Vec<f64>,
    cz: Vec<f64>,
}

impl KktWorkspace {
    /// A workspace for problems of `qp`'s sizes.
    #[must_use]
    pub fn new(qp: &Qp) -> Self {
        Self {
            grad: vec![0.0; qp.n],
            az: vec![0.0; qp.a.nrows],
            cz: vec![0.0; qp.c.nrows],
        }
    }

    /// Residuals of `(z, y_eq, y_in)` for `qp` (of the sizes this workspace was made for).
    #[must_use]
    pub fn residuals(&mut self, qp: &Qp, z: &[f64], y_eq: &[f64], y_in: &[f64]) -> KktResiduals {
        let grad = &mut self.grad;
        grad.copy_from_slice(&qp.q);
        for (k, (&i, &j)) in qp.p.rows.iter().zip(&qp.p.cols).enumerate() {
            let v = qp.p_val[k];
            grad[i] += v * z[j];
            if i != j {
                grad[j] += v * z[i];
            }
        }
        let az = &mut self.az;
        az.fill(0.0);
        for (k, (&i, &j)) in qp.a.rows.iter().zip(&qp.a.cols).enumerate() {
            az[i] += qp.a_val[k] * z[j];
            grad[j] += qp.a_val[k] * y_eq[i];
        }
        let cz = &mut self.cz;
        cz.fill(0.0);
        for (k, (&i, &j)) in qp.c.rows.iter().zip(&qp.c.cols).enumerate() {
            cz[i] += qp.c_val[k] * z[j];
            grad[j] += qp.c_val[k] * y_in[i];
        }
        let mut ineq: f64 = 0.0;
        let mut comp: f64 = 0.0;
        for i in 0..qp.c.nrows {
            ineq = ineq.max(qp.lo[i] - cz[i]).max(cz[i] - qp.hi[i]);
            let y = y_in[i];
            if y > 0.0 {
                comp = comp.max(if qp.hi[i].is_finite() {
                    y * (qp.hi[i] - cz[i]).abs()
                } else {
                    y
                });
            } else if y < 0.0 {
                comp = comp.max(if qp.lo[i].is_finite() {
                    -y * (cz[i] - qp.lo[i]).abs()
                } else {
                    -y
                });
            }
        }
        let inf = |v: &mut dyn Iterator<Item = f64>| v.fold(0.0, |m: f64, x| m.max(x.abs()));
        KktResiduals {
            stationarity: inf(&mut grad.iter().copied()),
            equality: inf(&mut az.iter().zip(&qp.b).map(|(a, b)| a - b)),
            inequality: ineq.max(0.0),
            complementarity: comp,
        }
    }
}
