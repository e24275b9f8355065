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
    /// The largest residual of any one row relative to the size of that row's own terms
    /// (`r_i / (1 + Σ|terms_i|)`): what a tolerance compares with, so that a large entry
    /// elsewhere (a soft bound's slack price) does not loosen the check of every row.
    pub relative: f64,
}

impl KktResiduals {
    #[must_use]
    /// The largest of the four residuals; NaN if any is NaN (an answer with a NaN in it
    /// fails every check).
    pub fn max(&self) -> f64 {
        worst(
            worst(self.stationarity, self.equality),
            worst(self.inequality, self.complementarity),
        )
    }
}

/// The larger of two residuals, NaN if either is: `f64::max` would drop a NaN.
fn worst(a: f64, b: f64) -> f64 {
    if a.is_nan() || b.is_nan() {
        f64::NAN
    } else {
        a.max(b)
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
    /// Per row, the sum of the magnitudes of the terms of `grad`, `az` and `cz`.
    grad_size: Vec<f64>,
    az_size: Vec<f64>,
    cz_size: Vec<f64>,
}

impl KktWorkspace {
    /// A workspace for problems of `qp`'s sizes.
    #[must_use]
    pub fn new(qp: &Qp) -> Self {
        Self {
            grad: vec![0.0; qp.n],
            az: vec![0.0; qp.a.nrows],
            cz: vec![0.0; qp.c.nrows],
            grad_size: vec![0.0; qp.n],
            az_size: vec![0.0; qp.a.nrows],
            cz_size: vec![0.0; qp.c.nrows],
        }
    }

    /// Residuals of `(z, y_eq, y_in)` for `qp` (of the sizes this workspace was made for).
    #[must_use]
    pub fn residuals(&mut self, qp: &Qp, z: &[f64], y_eq: &[f64], y_in: &[f64]) -> KktResiduals {
        let (grad, grad_size) = (&mut self.grad, &mut self.grad_size);
        grad.copy_from_slice(&qp.q);
        for (g, q) in grad_size.iter_mut().zip(&qp.q) {
            *g = q.abs();
        }
        for (k, (&i, &j)) in qp.p.rows.iter().zip(&qp.p.cols).enumerate() {
            let v = qp.p_val[k];
            grad[i] += v * z[j];
            grad_size[i] += (v * z[j]).abs();
            if i != j {
                grad[j] += v * z[i];
                grad_size[j] += (v * z[i]).abs();
            }
        }
        let (az, az_size) = (&mut self.az, &mut self.az_size);
        az.fill(0.0);
        for (a, b) in az_size.iter_mut().zip(&qp.b) {
            *a = b.abs();
        }
        for (k, (&i, &j)) in qp.a.rows.iter().zip(&qp.a.cols).enumerate() {
            az[i] += qp.a_val[k] * z[j];
            az_size[i] += (qp.a_val[k] * z[j]).abs();
            grad[j] += qp.a_val[k] * y_eq[i];
            grad_size[j] += (qp.a_val[k] * y_eq[i]).abs();
        }
        let (cz, cz_size) = (&mut self.cz, &mut self.cz_size);
        cz.fill(0.0);
        cz_size.fill(0.0);
        for (k, (&i, &j)) in qp.c.rows.iter().zip(&qp.c.cols).enumerate() {
            cz[i] += qp.c_val[k] * z[j];
            cz_size[i] += (qp.c_val[k] * z[j]).abs();
            grad[j] += qp.c_val[k] * y_in[i];
            grad_size[j] += (qp.c_val[k] * y_in[i]).abs();
        }
        let finite = |v: f64| if v.is_finite() { v.abs() } else { 0.0 };
        let (mut ineq, mut comp, mut relative) = (0.0f64, 0.0f64, 0.0f64);
        for i in 0..qp.c.nrows {
            let size = 1.0 + cz_size[i] + finite(qp.lo[i]).max(finite(qp.hi[i]));
            let violation = worst(qp.lo[i] - cz[i], cz[i] - qp.hi[i]);
            ineq = worst(ineq, violation);
            let y = y_in[i];
            let c = if y > 0.0 {
                if qp.hi[i].is_finite() {
                    y * (qp.hi[i] - cz[i]).abs()
                } else {
                    y
                }
            } else if y < 0.0 {
                if qp.lo[i].is_finite() {
                    -y * (cz[i] - qp.lo[i]).abs()
                } else {
                    -y
                }
            } else {
                // NaN stays NaN; zero is complementary to anything.
                y.abs()
            };
            comp = worst(comp, c);
            relative = worst(relative, worst(violation, 0.0) / size);
            relative = worst(relative, c / ((1.0 + y.abs()) * size));
        }
        let mut inf = 0.0f64;
        for (r, size) in grad.iter().zip(grad_size.iter()) {
            inf = worst(inf, r.abs());
            relative = worst(relative, r.abs() / (1.0 + size));
        }
        let stationarity = inf;
        let mut inf = 0.0f64;
        for ((a, b), size) in az.iter().zip(&qp.b).zip(az_size.iter()) {
            inf = worst(inf, (a - b).abs());
            relative = worst(relative, (a - b).abs() / (1.0 + size));
        }
        KktResiduals {
            stationarity,
            equality: inf,
            inequality: worst(ineq, 0.0),
            complementarity: comp,
            relative,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// min ½ (z₀² + z₁²) − z₀ + price·z₁ s.t. z₀ + z₁ = 1, z₁ ≥ 0: the answer z = (1, 0),
    /// y_eq = 0, y_in = −price (z₁'s bound is active at its lower side), whatever the
    /// price, like a soft bound's slack.
    fn priced(price: f64) -> Qp {
        let mut qp = Qp::new(2, 1, 1);
        qp.p.push(0, 0);
        qp.p.push(1, 1);
        qp.p_val = vec![1.0, 1.0];
        qp.q = vec![-1.0, price];
        qp.a.push(0, 0);
        qp.a.push(0, 1);
        qp.a_val = vec![1.0, 1.0];
        qp.b = vec![1.0];
        qp.c.push(0, 1);
        qp.c_val = vec![1.0];
        qp.lo = vec![0.0];
        qp
    }

    #[test]
    fn the_exact_answer_has_no_residual() {
        let qp = priced(1e4);
        let r = kkt_residuals(&qp, &[1.0, 0.0], &[0.0], &[-1e4]);
        assert_eq!(r.max(), 0.0);
        assert_eq!(r.relative, 0.0);
    }

    #[test]
    fn a_nan_anywhere_fails_every_check() {
        let qp = priced(1.0);
        for (z, y) in [([f64::NAN, 0.0], [-1.0]), ([1.0, 0.0], [f64::NAN])] {
            let r = kkt_residuals(&qp, &z, &[0.0], &y);
            assert!(r.max().is_nan(), "{r:?}");
            assert!(r.relative.is_nan(), "{r:?}");
            assert!(!(r.relative <= 1.0));
        }
    }

    #[test]
    fn a_large_price_elsewhere_does_not_loosen_a_row() {
        // z₀ off by 1e-3 (the equality and z₀'s stationarity are wrong by that): the
        // relative residual sees it as 1e-3 of rows whose terms are of size one, however
        // large z₁'s price; a tolerance scaled by the largest cost entry (1e4) would not.
        for price in [1.0, 1e4] {
            let qp = priced(price);
            let r = kkt_residuals(&qp, &[1.001, 0.0], &[0.0], &[-price]);
            assert!((r.max() - 1e-3).abs() < 1e-12, "{r:?}");
            assert!(r.relative > 3e-4 && r.relative < 1e-3, "{r:?}");
        }
    }
}
