//! What one Newton system is formed from ([`System`], borrowed for the call): the stages,
//! the inequality sides in it, the inputs held fixed or following the state, the state
//! rows held by multipliers; its residuals at an iterate and its roll-out.

use super::data::StageData;
use super::point::{Norms, Point, Residuals};
use super::rows::Ineq;
use super::{Shape, Vx};

/// An input the active-set step holds on a rate row: `u_k,i = v + a x̃_k[c]`, `v` its
/// entry in the fixed values and `(c, a)` here (`c ≥ NX`, the augmented state that is
/// `u_{k−1}`). The stage is solved in the remaining inputs, the held one substituted (a
/// change of variables: it costs the recursion nothing more than a fixed input).
pub(super) type Follows<const NU: usize> = [Option<(usize, f64)>; NU];

/// What one Newton system is formed from, borrowed for the call: the stages, the
/// inequality sides in the system (none in the active-set step, where the guessed ones are
/// fixed inputs), the inputs held fixed, those of them that follow the state (a held rate
/// row; none outside the active-set step: an empty slice), and the structure set up.
#[derive(Clone, Copy)]
pub(super) struct System<'a, const NU: usize, const NR: usize> {
    pub(super) data: &'a StageData<NU, NR>,
    pub(super) ineq: &'a [Ineq],
    pub(super) fixed: &'a [[Option<f64>; NU]],
    pub(super) follows: &'a [Follows<NU>],
    /// State rows the active-set step holds: (stage, state, `g μ`), what each adds to its
    /// state's stationarity.
    pub(super) held_states: &'a [(usize, usize, f64)],
    pub(super) shape: &'a Shape,
}

impl<'a, const NU: usize, const NR: usize> System<'a, NU, NR> {
    pub(super) fn of(
        data: &'a StageData<NU, NR>,
        ineq: &'a [Ineq],
        fixed: &'a [[Option<f64>; NU]],
        shape: &'a Shape,
    ) -> Self {
        Self {
            data,
            ineq,
            fixed,
            follows: &[],
            held_states: &[],
            shape,
        }
    }

    /// The same system with state rows held at their bounds by multipliers.
    pub(super) fn holding(mut self, held_states: &'a [(usize, usize, f64)]) -> Self {
        self.held_states = held_states;
        self
    }

    /// The same system with inputs held on rate rows.
    pub(super) fn following(mut self, follows: &'a [Follows<NU>]) -> Self {
        self.follows = follows;
        self
    }

    /// Stage k's inputs that follow the state, if any does.
    #[inline(always)]
    pub(super) fn follows_at(&self, k: usize) -> Option<&'a Follows<NU>> {
        self.follows
            .get(k)
            .filter(|f| f.iter().any(Option::is_some))
    }

    /// The change, through a step, of what stage k's held rate rows add to its state's
    /// stationarity (subtracted from `v`): a held row's multiplier balances its input's
    /// stationarity (`g λ = −(R u + r − Bᵀ y + S x)_i`) and enters the state's with `g₂`,
    /// so `a` times the change of that stationarity, `(R Δu − Bᵀ Δy + S Δx)_i`.
    #[inline(always)]
    pub(super) fn held_rows_change(&self, k: usize, step: &Point<NU, NR>, v: &mut Vx<NR>) {
        let Some(f) = self.follows_at(k) else { return };
        for (i, fi) in f.iter().enumerate() {
            let Some((c, a)) = *fi else { continue };
            let mut d = self.data.r[k].row(i).dot(&step.u[k].transpose())
                - self.data.b[k].column(i).dot(&step.y[k]);
            if self.shape.has_cross {
                d += self.data.s[k].row(i).dot(&step.x[k].transpose());
            }
            v[c] -= a * d;
        }
    }

    /// Horizon N.
    #[inline(always)]
    pub(super) fn stages(&self) -> usize {
        self.data.b.len()
    }

    /// Complementarity pairs: one per inequality, and one more per soft side (`σ ≥ 0`).
    pub(super) fn pairs(&self) -> usize {
        self.ineq.len() + self.ineq.iter().filter(|e| e.soft.is_some()).count()
    }

    /// The states of `it` by a forward pass of the dynamics from its inputs, and zero
    /// equality multipliers: the point both ways of solving start from.
    #[inline(always)]
    pub(super) fn roll_out(&self, it: &mut Point<NU, NR>) {
        for k in 0..self.stages() {
            self.follow(k, it);
            let ax = self.data.a_mul(k, &it.x[k]);
            it.x[k + 1] = ax + self.data.b[k] * it.u[k] + self.data.c[k];
        }
        for y in &mut it.y {
            *y = Vx::zeros();
        }
    }

    /// [`Self::roll_out`] and the residuals at the point it gives (into `rhs`), for a
    /// system without inequality sides or held state rows: where the active-set step
    /// starts. The equality multipliers are zero there, so `Bᵀ y` and `Aᵀ y` add nothing,
    /// and the dynamics' residuals reuse the roll-out's products: the residuals of
    /// [`Self::residuals`] to the bit (but for the sign of a zero), without their norms.
    #[inline(always)]
    pub(super) fn roll_out_with_residuals(
        &self,
        it: &mut Point<NU, NR>,
        rhs: &mut Residuals<NU, NR>,
    ) {
        debug_assert!(self.ineq.is_empty() && self.held_states.is_empty());
        let n = self.stages();
        for k in 0..n {
            self.follow(k, it);
            let ax = self.data.a_mul(k, &it.x[k]);
            let bu = self.data.b[k] * it.u[k];
            it.x[k + 1] = ax + bu + self.data.c[k];
            rhs.e[k] = it.x[k + 1] - ax - bu - self.data.c[k];
            rhs.d_u[k] = self.data.r[k] * it.u[k] + self.data.rv[k];
            if self.shape.has_cross {
                rhs.d_u[k] += self.data.s[k] * it.x[k];
            }
        }
        for y in &mut it.y {
            *y = Vx::zeros();
        }
        for k in 1..=n {
            let mut v = self.data.q_mul(k, &it.x[k]) + self.data.qv[k];
            if k < n && self.shape.has_cross {
                v += self.data.s[k].tr_mul(&it.u[k]);
            }
            rhs.d_x[k] = v;
        }
        self.reduce_inputs(rhs);
    }

    /// Stage k's inputs held on a rate row, from the state they follow.
    #[inline(always)]
    fn follow(&self, k: usize, it: &mut Point<NU, NR>) {
        if let Some(f) = self.follows_at(k) {
            for (i, fi) in f.iter().enumerate() {
                if let (Some((c, a)), Some(v)) = (fi, self.fixed[k][i]) {
                    it.u[k][i] = v + a * it.x[k][*c];
                }
            }
        }
    }

    /// The inputs' stationarity in the reduced problem: a held rate row's input is a
    /// function of the state, so its stationarity is part of that state's; a fixed
    /// input has none.
    #[inline(always)]
    fn reduce_inputs(&self, rhs: &mut Residuals<NU, NR>) {
        for k in 0..self.stages() {
            if let Some(f) = self.follows_at(k) {
                for (i, fi) in f.iter().enumerate() {
                    if let Some((c, a)) = fi {
                        rhs.d_x[k][*c] += a * rhs.d_u[k][i];
                    }
                }
            }
            for i in 0..NU {
                if self.fixed[k][i].is_some() {
                    rhs.d_u[k][i] = 0.0;
                }
            }
        }
    }

    /// Residuals at `it` (into `rhs`), and their sizes.
    #[inline(always)]
    pub(super) fn residuals(&self, it: &Point<NU, NR>, rhs: &mut Residuals<NU, NR>) -> Norms {
        let n = self.stages();
        let mut dual_scale: f64 = 0.0;
        for k in 0..n {
            let (ru, bty) = (self.data.r[k] * it.u[k], self.data.b[k].tr_mul(&it.y[k]));
            dual_scale = dual_scale
                .max(ru.amax())
                .max(bty.amax())
                .max(self.data.rv[k].amax());
            rhs.d_u[k] = ru + self.data.rv[k] - bty;
            if self.shape.has_cross {
                let sx = self.data.s[k] * it.x[k];
                dual_scale = dual_scale.max(sx.amax());
                rhs.d_u[k] += sx;
            }
            let ax = self.data.a_mul(k, &it.x[k]);
            rhs.e[k] = it.x[k + 1] - ax - self.data.b[k] * it.u[k] - self.data.c[k];
        }
        for k in 1..=n {
            let qx = self.data.q_mul(k, &it.x[k]);
            dual_scale = dual_scale
                .max(qx.amax())
                .max(it.y[k - 1].amax())
                .max(self.data.qv[k].amax());
            let mut v = qx + self.data.qv[k] + it.y[k - 1];
            if k < n {
                let aty = self.data.a[k].tr_mul(&it.y[k]);
                dual_scale = dual_scale.max(aty.amax());
                v -= aty;
                if self.shape.has_cross {
                    let su = self.data.s[k].tr_mul(&it.u[k]);
                    dual_scale = dual_scale.max(su.amax());
                    v += su;
                }
            }
            rhs.d_x[k] = v;
        }
        for &(k, c, v) in self.held_states {
            rhs.d_x[k][c] += v;
        }
        let mut comp = 0.0;
        let (mut rd_sig, mut ri_t): (f64, f64) = (0.0, 0.0);
        for (j, e) in self.ineq.iter().enumerate() {
            let lhs = e.lhs(&it.u, &it.x) - it.sig[j];
            rhs.i[j] = lhs + it.s[j] - e.h;
            e.scatter(&mut rhs.d_u, &mut rhs.d_x, it.lam[j]);
            comp += it.s[j] * it.lam[j];
            if let Some(soft) = e.soft {
                let (sig, lam, nu) = (it.sig[j], it.lam[j], it.nu[j]);
                let d = soft.quadratic * sig + soft.linear - lam - nu;
                rhs.d_sig[j] = d;
                rhs.t[j] = it.t[j] - sig;
                rd_sig = rd_sig.max(d.abs());
                ri_t = ri_t.max(rhs.t[j].abs());
                dual_scale = dual_scale
                    .max(soft.quadratic * sig)
                    .max(soft.linear)
                    .max(lam)
                    .max(nu);
                comp += it.t[j] * nu;
            }
        }
        self.reduce_inputs(rhs);
        let inf_u = |v: &[Vx<NU>]| v.iter().map(|x| x.amax()).fold(0.0, f64::max);
        let inf_x = |v: &[Vx<NR>]| v.iter().map(|x| x.amax()).fold(0.0, f64::max);
        let rd = inf_u(&rhs.d_u).max(inf_x(&rhs.d_x[1..])).max(rd_sig);
        let re = inf_x(&rhs.e[..n]);
        let ri = rhs.i.iter().fold(ri_t, |m: f64, v| m.max(v.abs()));
        let mu = if self.ineq.is_empty() {
            0.0
        } else {
            comp / self.pairs() as f64
        };
        Norms {
            dual: rd,
            equality: re,
            inequality: ri,
            mu,
            dual_scale,
        }
    }
}
