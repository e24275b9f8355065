//! The interior point's vectors: a primal-dual point, the KKT residuals (or a Newton
//! right-hand side), and their norms.

use super::Vx;

/// A primal-dual point, stage by stage: inputs u_0..u_{N−1}, states x_0..x_N, equality
/// multipliers y_0..y_N, per inequality its slack and multiplier, and per soft side its
/// slack variable σ with the slack `t` and multiplier `nu` of `σ ≥ 0` (zero for a hard
/// side). One type serves the iterate, the Newton step, the step kept while refining, and
/// the best iterate.
#[derive(Clone)]
pub(super) struct Point<const NU: usize, const NR: usize> {
    pub(super) u: Vec<Vx<NU>>,
    pub(super) x: Vec<Vx<NR>>,
    pub(super) y: Vec<Vx<NR>>,
    pub(super) s: Vec<f64>,
    pub(super) lam: Vec<f64>,
    pub(super) sig: Vec<f64>,
    pub(super) t: Vec<f64>,
    pub(super) nu: Vec<f64>,
}

impl<const NU: usize, const NR: usize> Point<NU, NR> {
    pub(super) fn new(n: usize, m_max: usize) -> Self {
        Self {
            u: vec![Vx::zeros(); n],
            x: vec![Vx::zeros(); n + 1],
            y: vec![Vx::zeros(); n + 1],
            s: Vec::with_capacity(m_max),
            lam: Vec::with_capacity(m_max),
            sig: Vec::with_capacity(m_max),
            t: Vec::with_capacity(m_max),
            nu: Vec::with_capacity(m_max),
        }
    }

    /// The per-inequality parts, each `m` long and zero.
    pub(super) fn reset_bounds(&mut self, m: usize) {
        for v in [
            &mut self.s,
            &mut self.lam,
            &mut self.sig,
            &mut self.t,
            &mut self.nu,
        ] {
            v.clear();
            v.resize(m, 0.0);
        }
    }

    /// `self += alpha · step` on the stage variables (inputs u_0..u_{N−1}, states
    /// x_1..x_N, multipliers y_0..y_{N−1}: x_0 and y_N are data) and on the first
    /// `bounds` entries of each per-inequality part.
    #[inline(always)]
    pub(super) fn add_scaled(&mut self, alpha: f64, step: &Self, bounds: usize) {
        for k in 0..self.u.len() {
            self.u[k] += step.u[k] * alpha;
            self.x[k + 1] += step.x[k + 1] * alpha;
            self.y[k] += step.y[k] * alpha;
        }
        for j in 0..bounds {
            self.s[j] += alpha * step.s[j];
            self.lam[j] += alpha * step.lam[j];
            self.sig[j] += alpha * step.sig[j];
            self.t[j] += alpha * step.t[j];
            self.nu[j] += alpha * step.nu[j];
        }
    }

    /// Largest step along `step` in (0, 1] keeping the slacks and multipliers positive (fraction to
    /// the boundary τ): s and λ of every inequality, t and ν of every soft side's `σ ≥ 0`
    /// (zero, with zero steps, for a hard side).
    pub(super) fn max_step(&self, step: &Self, tau: f64) -> f64 {
        let it = self;
        let mut a: f64 = 1.0;
        for (v, dv) in [
            (&it.s, &step.s),
            (&it.lam, &step.lam),
            (&it.t, &step.t),
            (&it.nu, &step.nu),
        ] {
            for (v, dv) in v.iter().zip(dv.iter()) {
                if *dv < 0.0 {
                    a = a.min(-tau * v / dv);
                }
            }
        }
        a
    }

    /// Copies `other` into `self` (same sizes up to the per-inequality parts).
    pub(super) fn copy_from(&mut self, other: &Self) {
        self.u.copy_from_slice(&other.u);
        self.x.copy_from_slice(&other.x);
        self.y.copy_from_slice(&other.y);
        for (to, from) in [
            (&mut self.s, &other.s),
            (&mut self.lam, &other.lam),
            (&mut self.sig, &other.sig),
            (&mut self.t, &other.t),
            (&mut self.nu, &other.nu),
        ] {
            to.clear();
            to.extend_from_slice(from);
        }
    }
}

/// Residuals of the KKT conditions, or a right-hand side of the Newton system: dual
/// (inputs, states), dynamics, inequalities, complementarity, and per soft side the dual
/// residual of σ, the residual of `σ ≥ 0` and its complementarity.
pub(super) struct Residuals<const NU: usize, const NR: usize> {
    pub(super) d_u: Vec<Vx<NU>>,
    pub(super) d_x: Vec<Vx<NR>>,
    pub(super) e: Vec<Vx<NR>>,
    pub(super) i: Vec<f64>,
    pub(super) c: Vec<f64>,
    pub(super) d_sig: Vec<f64>,
    pub(super) t: Vec<f64>,
    pub(super) c_t: Vec<f64>,
}

impl<const NU: usize, const NR: usize> Residuals<NU, NR> {
    pub(super) fn new(n: usize, m_max: usize) -> Self {
        Self {
            d_u: vec![Vx::zeros(); n],
            d_x: vec![Vx::zeros(); n + 1],
            e: vec![Vx::zeros(); n + 1],
            i: Vec::with_capacity(m_max),
            c: Vec::with_capacity(m_max),
            d_sig: Vec::with_capacity(m_max),
            t: Vec::with_capacity(m_max),
            c_t: Vec::with_capacity(m_max),
        }
    }

    /// The per-inequality parts, each `m` long and zero.
    pub(super) fn reset_bounds(&mut self, m: usize) {
        for v in [
            &mut self.i,
            &mut self.c,
            &mut self.d_sig,
            &mut self.t,
            &mut self.c_t,
        ] {
            v.clear();
            v.resize(m, 0.0);
        }
    }
}

/// The sizes of the residuals at an iterate (∞-norms), and of the terms the dual one
/// sums, to judge it relatively.
#[derive(Debug, Clone, Copy)]
pub(super) struct Norms {
    pub(super) dual: f64,
    pub(super) equality: f64,
    pub(super) inequality: f64,
    pub(super) mu: f64,
    pub(super) dual_scale: f64,
}
