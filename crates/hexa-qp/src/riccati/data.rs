//! The problem's data at the recursion's state size, and reading an [`OcpQp`] into it.

use super::kernels::copy_at;
use super::rows::{Bounds, Ineq, Soft, Var};
use super::{update_error, Mx, RiccatiBackend, Vx};
use crate::ocp::OcpQp;
use crate::QpError;

/// The problem's data per stage, at the recursion's state size `NR`: dynamics
/// `x̃_{k+1} = a_k x̃_k + b_k u_k + c_k`, costs `½ x̃ᵀ q x̃ + uᵀ s x̃ + qvᵀ x̃` (stages 1..N)
/// and `½ uᵀ r u + rvᵀ u`.
pub(super) struct StageData<const NU: usize, const NR: usize> {
    pub(super) a: Vec<Mx<NR, NR>>,
    pub(super) b: Vec<Mx<NR, NU>>,
    pub(super) c: Vec<Vx<NR>>,
    pub(super) q: Vec<Mx<NR, NR>>,
    /// `u_kᵀ s_k x̃_k` (k ≥ 1).
    pub(super) s: Vec<Mx<NU, NR>>,
    pub(super) r: Vec<Mx<NU, NU>>,
    pub(super) qv: Vec<Vx<NR>>,
    pub(super) rv: Vec<Vx<NU>>,
    /// Whether the stage state costs q_1..q_{N−1} are diagonal (the pattern's), so that
    /// [`Self::q_mul`] takes their diagonal alone.
    pub(super) q_diagonal: bool,
}

impl<const NU: usize, const NR: usize> StageData<NU, NR> {
    /// `A_k v` for stage k's state deviation; stage 0's state is data (folded into b_0),
    /// so nothing multiplies it.
    #[inline(always)]
    pub(super) fn a_mul(&self, k: usize, v: &Vx<NR>) -> Vx<NR> {
        if k > 0 {
            self.a[k] * v
        } else {
            Vx::zeros()
        }
    }

    /// `q_k v`. With a diagonal q_k (k < N) its diagonal alone: the dense product adds
    /// only zeros to each diagonal term, so the bits are the same (but for the sign of a
    /// zero).
    #[inline(always)]
    pub(super) fn q_mul(&self, k: usize, v: &Vx<NR>) -> Vx<NR> {
        if self.q_diagonal && k + 1 < self.q.len() {
            self.q[k].diagonal().component_mul(v)
        } else {
            self.q[k] * v
        }
    }

    pub(super) fn new(n: usize, q_diagonal: bool) -> Self {
        Self {
            a: vec![Mx::zeros(); n],
            b: vec![Mx::zeros(); n],
            c: vec![Vx::zeros(); n],
            q: vec![Mx::zeros(); n + 1],
            s: vec![Mx::zeros(); n],
            r: vec![Mx::zeros(); n],
            qv: vec![Vx::zeros(); n + 1],
            rv: vec![Vx::zeros(); n],
            q_diagonal,
        }
    }
}

impl<const NX: usize, const NU: usize, const NR: usize> RiccatiBackend<NX, NU, NR> {
    /// [`OcpBackend::update`]: the values of `ocp` into the backend's stages and rows.
    #[inline(always)]
    pub(super) fn take_values(&mut self, ocp: &OcpQp<NX, NU>) -> Result<(), QpError> {
        self.active.prepared = None;
        self.ip.prepared = None;
        if *ocp.pattern() != self.shape.pattern {
            return Err(update_error("structure differs from set-up".into()));
        }
        let n = self.n;
        let c = &self.shape.copy;
        // Q, R symmetric: the upper triangle is read and mirrored.
        for k in 0..n {
            self.data.r[k] = Mx::zeros();
            copy_at(
                ocp.inputs[k].r.as_slice(),
                self.data.r[k].as_mut_slice(),
                &c.r,
            );
        }
        for k in 0..=n {
            self.data.q[k] = Mx::zeros();
        }
        for k in 1..n {
            let q = &ocp.state(k).q;
            copy_at(q.as_slice(), self.data.q[k].as_mut_slice(), &c.q);
            let s = &ocp.inputs[k].s;
            copy_at(s.as_slice(), self.data.s[k].as_mut_slice(), &c.s);
        }
        let terminal = &ocp.state(n).q;
        for j in 0..NX {
            for i in 0..=j {
                let v = terminal[(i, j)];
                self.data.q[n][(i, j)] = v;
                self.data.q[n][(j, i)] = v;
            }
        }
        for (k, st) in ocp.inputs.iter().enumerate() {
            if k > 0 {
                copy_at(st.a.as_slice(), self.data.a[k].as_mut_slice(), &c.a);
            }
            copy_at(st.b.as_slice(), self.data.b[k].as_mut_slice(), &c.b);
            // The augmented part of x̃ (if any) has no affine term and no linear cost.
            self.data.c[k].fixed_rows_mut::<NX>(0).copy_from(&st.c);
            self.data.rv[k] = st.rv;
            self.data.qv[k + 1]
                .fixed_rows_mut::<NX>(0)
                .copy_from(&ocp.state(k + 1).qv);
        }
        // Bounds: coinciding bounds on an input fix it; every other finite side is an
        // inequality.
        for f in &mut self.active.fixed_qp {
            *f = [None; NU];
        }
        self.ineq.clear();
        let nb = self.shape.pattern.bounded_states.len();
        let slack_prices = &mut self.shape.slack_prices;
        for (row, r) in self.shape.rows.iter().enumerate() {
            let var = r.var;
            let a = 1.0;
            let (var2, a2) = match r.second {
                Some(v) => (v, -1.0),
                None => (var, 0.0),
            };
            let (lo, hi) = match r.bounds {
                Bounds::Input(k, i) => (ocp.inputs[k].u_lo[i], ocp.inputs[k].u_hi[i]),
                Bounds::State(k, j) => {
                    let b = &ocp.state(k).bounds[j];
                    (b.lo, b.hi)
                }
                Bounds::Rate(k, i) => ocp.rate_bounds(k, i),
            };
            if lo.is_nan() || hi.is_nan() {
                return Err(update_error(format!("bound row {row} is degenerate")));
            }
            let mut soft = |upper: bool| -> Result<Option<Soft>, QpError> {
                let (Some(i), Bounds::State(k, j)) = (r.soft, r.bounds) else {
                    return Ok(None);
                };
                let b = &ocp.state(k).bounds[j];
                let (linear, quadratic) = (b.slack_linear, b.slack_quadratic);
                slack_prices[k * nb + j] = (linear, quadratic);
                let ok = |v: f64| v.is_finite() && v >= 0.0;
                if !(ok(linear) && ok(quadratic) && linear + quadratic > 0.0) {
                    return Err(update_error(format!(
                        "soft bound row {row}: slack prices ({linear}, {quadratic}) must be finite, non-negative and not both zero"
                    )));
                }
                Ok(Some(Soft {
                    col: ocp.slack_col(i, upper),
                    linear,
                    quadratic,
                }))
            };
            let zero_width =
                lo.is_finite() && hi.is_finite() && (hi - lo).abs() <= 1e-12 * (1.0 + hi.abs());
            self.shape.fixing[row] = false;
            if let (Var::U(stage, i), None, true) = (var, r.second, zero_width) {
                self.active.fixed_qp[stage][i] = Some(0.5 * (lo + hi) / a);
                self.shape.fixing[row] = true;
                continue;
            }
            if hi.is_finite() {
                self.ineq.push(Ineq {
                    var,
                    g: a,
                    var2,
                    g2: a2,
                    h: hi,
                    row,
                    upper: true,
                    soft: soft(true)?,
                });
            }
            if lo.is_finite() {
                self.ineq.push(Ineq {
                    var,
                    g: -a,
                    var2,
                    g2: -a2,
                    h: -lo,
                    row,
                    upper: false,
                    soft: soft(false)?,
                });
            }
        }
        Ok(())
    }
}
