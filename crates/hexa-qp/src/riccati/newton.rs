//! The Newton system both ways of solving use (the active-set step, the interior point),
//! formed from a [`System`]: [`Newton`], the Riccati factorisation with the barrier
//! weights on the diagonal (none in the active-set step), back-substitution for a
//! right-hand side, and one step of iterative refinement.
//! Each takes what it reads and writes as arguments: the solver's iterate, step and
//! right-hand side stay the solver's.

use super::kernels::{mul_sparse, tr_mul_to, with_avx2, Cholesky};
use super::point::{Point, Residuals};
use super::rows::{add_at, Ineq, Var};
use super::system::System;
use super::{Mx, Vx};

/// How one inequality enters the reduced Newton system's right-hand side (its slack and
/// multiplier, and a soft side's σ with the slack and multiplier of `σ ≥ 0`, eliminated):
/// the coefficient its row scatters into the gradient, and for a soft side what recovering
/// Δσ takes (see [`reduced`]). Its weight on the diagonal is [`weight`].
struct Reduced {
    phi: f64,
    /// The side's own weight λ/s.
    w_side: f64,
    /// `psi − r_σ` and `d` of σ's Newton row (`d = 0`: a hard side).
    rest: f64,
    d: f64,
}

/// The Riccati recursion's workspace: the barrier weights on the diagonal (and the
/// input–state coupling that rate bounds add), the value function `½ x̃ᵀ p x̃ + pvᵀ x̃` per
/// stage, the feedback `u = k x̃ + kv`, and the Cholesky factor of each input Hessian.
pub(super) struct Factorisation<const NU: usize, const NR: usize> {
    pub(super) wu: Vec<Vx<NU>>,
    pub(super) wx: Vec<Vx<NR>>,
    pub(super) cross: Vec<Mx<NU, NR>>,
    pub(super) p: Vec<Mx<NR, NR>>,
    pub(super) pv: Vec<Vx<NR>>,
    pub(super) k: Vec<Mx<NU, NR>>,
    pub(super) kv: Vec<Vx<NU>>,
    pub(super) hchol: Vec<Cholesky<NU>>,
    pub(super) gux: Vec<Mx<NU, NR>>,
    /// Largest barrier weight λ/s.
    pub(super) max_weight: f64,
}

impl<const NU: usize, const NR: usize> Factorisation<NU, NR> {
    pub(super) fn new(n: usize) -> Self {
        Self {
            wu: vec![Vx::zeros(); n],
            wx: vec![Vx::zeros(); n + 1],
            cross: vec![Mx::zeros(); n],
            p: vec![Mx::zeros(); n + 1],
            pv: vec![Vx::zeros(); n + 1],
            k: vec![Mx::zeros(); n],
            kv: vec![Vx::zeros(); n],
            hchol: vec![Cholesky::unset(); n],
            gux: vec![Mx::zeros(); n],
            max_weight: 0.0,
        }
    }
}

/// The Newton solver's own storage: the factorisation, the reduced problem's gradients,
/// and what a refinement keeps (the step it corrects, the residuals it leaves).
pub(super) struct Newton<const NU: usize, const NR: usize> {
    pub(super) fact: Factorisation<NU, NR>,
    /// The reduced problem's gradients per stage; free between solves (the answer's
    /// multipliers use them as scratch).
    pub(super) gu: Vec<Vx<NU>>,
    pub(super) gx: Vec<Vx<NR>>,
    saved: Point<NU, NR>,
    refine_rhs: Residuals<NU, NR>,
}

impl<const NU: usize, const NR: usize> Newton<NU, NR> {
    pub(super) fn new(n: usize, m_max: usize) -> Self {
        Self {
            fact: Factorisation::new(n),
            gu: vec![Vx::zeros(); n],
            gx: vec![Vx::zeros(); n + 1],
            saved: Point::new(n, m_max),
            refine_rhs: Residuals::new(n, m_max),
        }
    }

    /// The per-inequality parts of what a refinement keeps, each `m` long and zero.
    pub(super) fn reset_bounds(&mut self, m: usize) {
        self.saved.reset_bounds(m);
        self.refine_rhs.reset_bounds(m);
    }

    with_avx2!(
        /// Riccati factorisation of the Newton system with barrier weights w = λ/s: the
        /// solver's largest cost, compiled for AVX2 where the CPU has it (the active-set
        /// step that calls it is compiled so already, the interior point is not).
        pub(super) fn factor / factor_avx2 => factor_portable(sys: &System<'_, NU, NR>, it: &Point<NU, NR>) -> Result<(), ()>
    );

    #[inline(always)]
    pub(super) fn factor_portable(
        &mut self,
        sys: &System<'_, NU, NR>,
        it: &Point<NU, NR>,
    ) -> Result<(), ()> {
        let n = sys.stages();
        for k in 0..n {
            self.fact.wu[k] = Vx::zeros();
        }
        for k in 0..=n {
            self.fact.wx[k] = Vx::zeros();
        }
        for k in 0..n {
            self.fact.cross[k] = Mx::zeros();
        }
        self.fact.max_weight = 0.0;
        for (j, e) in sys.ineq.iter().enumerate() {
            let w = weight(it, j, e);
            self.fact.max_weight = self.fact.max_weight.max(w);
            add_at(&mut self.fact.wu, &mut self.fact.wx, e.var, w * e.g * e.g);
            if e.g2 != 0.0 {
                add_at(
                    &mut self.fact.wu,
                    &mut self.fact.wx,
                    e.var2,
                    w * e.g2 * e.g2,
                );
                // A rate bound couples u_k,i with the augmented state x̃_k[NX + i].
                if let (Var::U(k, i), Var::X(_, c)) = (e.var, e.var2) {
                    self.fact.cross[k][(i, c)] += w * e.g * e.g2;
                }
            }
        }
        let mut p = sys.data.q[n];
        for i in 0..NR {
            p[(i, i)] += self.fact.wx[n][i];
        }
        self.fact.p[n] = p;
        // Workspaces on the stack, written in place. The products by B and A (P B, P A)
        // skip their structural zeros. Those by a transpose: with no barrier weight on
        // the diagonal (the active-set step, nearly every factorisation) there is nothing
        // for the sums to cancel, and the blocked kernel takes 28 % fewer instructions;
        // with them (the interior point, weights up to 1e17 near its end) they stay
        // nalgebra's dot products, whose rounding its stopping tests were settled with
        // (with the blocked kernel there, one soft QP of `riccati_vs_clarabel` ended at
        // a complementarity of 2.8e-6 instead of below 1e-6).
        let blocked = self.fact.max_weight == 0.0;
        let mut pb = Mx::<NR, NU>::zeros();
        let mut pa = Mx::<NR, NR>::zeros();
        let mut apa = Mx::<NR, NR>::zeros();
        let mut hu = Mx::<NU, NU>::zeros();
        let mut gux = Mx::<NU, NR>::zeros();
        let mut gk = Mx::<NR, NR>::zeros();
        let mut qm = Mx::<NR, NR>::zeros();
        for k in (0..n).rev() {
            let (p1, a, b) = (&self.fact.p[k + 1], &sys.data.a[k], &sys.data.b[k]);
            mul_sparse(p1, b, &sys.shape.b_nz, &mut pb);
            // H = R + Bᵀ (P B).
            tr_mul_to(blocked, b, &pb, &mut hu);
            hu += sys.data.r[k];
            for i in 0..NU {
                hu[(i, i)] += self.fact.wu[k][i];
            }
            // G = (P B)ᵀ A (stage 0's state is data: none).
            if k > 0 {
                tr_mul_to(blocked, &pb, a, &mut gux);
                gux += self.fact.cross[k];
                if sys.shape.has_cross {
                    gux += sys.data.s[k];
                }
            } else {
                gux.fill(0.0);
            }
            // Inputs held on a rate row, u = M x̃ + (the rest): the stage's Hessian in
            // (x̃, rest) is G' = G + H M and Q̄' = Q̄ + Mᵀ G + Gᵀ M + Mᵀ H M (the last
            // three in `qm`, added to Q̄ below), and the gain K' + M.
            let follows = if k > 0 { sys.follows_at(k) } else { None };
            if let Some(f) = follows {
                qm.fill(0.0);
                let g = gux;
                for (i, fi) in f.iter().enumerate() {
                    let Some((c, a)) = *fi else { continue };
                    for r in 0..NU {
                        gux[(r, c)] += a * hu[(r, i)];
                    }
                    for col in 0..NR {
                        qm[(c, col)] += a * g[(i, col)];
                        qm[(col, c)] += a * g[(i, col)];
                    }
                    for (j, fj) in f.iter().enumerate() {
                        if let Some((c2, a2)) = *fj {
                            qm[(c, c2)] += a * a2 * hu[(i, j)];
                        }
                    }
                }
            }
            for i in 0..NU {
                if sys.fixed[k][i].is_some() {
                    hu.row_mut(i).fill(0.0);
                    hu.column_mut(i).fill(0.0);
                    hu[(i, i)] = 1.0;
                    gux.row_mut(i).fill(0.0);
                }
            }
            let l = Cholesky::of(hu).ok_or(())?;
            let kgain = &mut self.fact.k[k];
            kgain.copy_from(&gux);
            kgain.neg_mut();
            l.solve(kgain);
            self.fact.hchol[k] = l;
            self.fact.gux[k].copy_from(&gux);
            if k > 0 {
                // P_k = Q + Aᵀ P A + Gᵀ K.
                mul_sparse(p1, a, &sys.shape.a_nz, &mut pa);
                tr_mul_to(blocked, a, &pa, &mut apa);
                apa += sys.data.q[k];
                tr_mul_to(blocked, &gux, &self.fact.k[k], &mut gk);
                apa += gk;
                for i in 0..NR {
                    apa[(i, i)] += self.fact.wx[k][i];
                }
                if let Some(f) = follows {
                    apa += qm;
                    for (i, fi) in f.iter().enumerate() {
                        if let Some((c, a)) = *fi {
                            self.fact.k[k][(i, c)] += a;
                        }
                    }
                }
                // Symmetrised: each pair once (the sum is the same either way round).
                let pk = &mut self.fact.p[k];
                for j in 0..NR {
                    for i in j..NR {
                        let v = (apa[(i, j)] + apa[(j, i)]) * 0.5;
                        pk[(i, j)] = v;
                        pk[(j, i)] = v;
                    }
                }
            }
        }
        Ok(())
    }

    /// Back-substitution for the right-hand side `rhs` (`rhs.c` holds r_c) with the last
    /// factorisation: the full step into `step`.
    #[inline(always)]
    pub(super) fn solve(
        &mut self,
        sys: &System<'_, NU, NR>,
        it: &Point<NU, NR>,
        rhs: &Residuals<NU, NR>,
        step: &mut Point<NU, NR>,
    ) {
        let n = sys.stages();
        self.reduced_gradient(sys, it, rhs);
        self.backward(sys, rhs, n);
        self.forward(sys, rhs, step);
        self.multipliers(sys, it, rhs, step);
    }

    /// The step's states alone (not its multipliers) for a right-hand side of the
    /// equality-constrained system (no inequality sides) that is zero past stage `last`
    /// and on every dynamics residual: what a held state row's column of the Schur matrix
    /// reads. The backward pass starts at `last`, where above it everything is zero; the
    /// states have the bits [`Self::solve`] gives them (but for the sign of a zero).
    #[inline(always)]
    pub(super) fn solve_states(
        &mut self,
        sys: &System<'_, NU, NR>,
        it: &Point<NU, NR>,
        rhs: &Residuals<NU, NR>,
        step: &mut Point<NU, NR>,
        last: usize,
    ) {
        self.reduced_gradient(sys, it, rhs);
        self.backward(sys, rhs, last);
        for kv in &mut self.fact.kv[last..] {
            *kv = Vx::zeros();
        }
        self.forward(sys, rhs, step);
    }

    /// Gradient of the reduced problem into `gu`, `gx`: r_d + Gᵀ (W r_i − S⁻¹ r_c).
    #[inline(always)]
    fn reduced_gradient(
        &mut self,
        sys: &System<'_, NU, NR>,
        it: &Point<NU, NR>,
        rhs: &Residuals<NU, NR>,
    ) {
        let n = sys.stages();
        for k in 0..n {
            self.gu[k] = rhs.d_u[k];
        }
        for k in 1..=n {
            self.gx[k] = rhs.d_x[k];
        }
        for (j, e) in sys.ineq.iter().enumerate() {
            let phi = reduced(it, rhs, j, e).phi;
            e.scatter(&mut self.gu, &mut self.gx, phi);
        }
        for k in 0..n {
            for i in 0..NU {
                if sys.fixed[k][i].is_some() {
                    self.gu[k][i] = 0.0;
                }
            }
        }
    }

    /// Backward pass from stage `top` (N for a whole solve): the value function gradient
    /// p_k and the feedforward k_k of stages below it; the affine term of the step
    /// dynamics is −r_e.
    #[inline(always)]
    fn backward(&mut self, sys: &System<'_, NU, NR>, rhs: &Residuals<NU, NR>, top: usize) {
        self.fact.pv[top] = self.gx[top];
        for k in (0..top).rev() {
            let cbar = -rhs.e[k];
            let t = self.fact.p[k + 1] * cbar + self.fact.pv[k + 1];
            let mut hu_rhs = self.gu[k] + sys.data.b[k].tr_mul(&t);
            // A held rate row's input: its gradient is its state's (`Mᵀ h_u`).
            let mut held = Vx::<NR>::zeros();
            if let Some(f) = if k > 0 { sys.follows_at(k) } else { None } {
                for (i, fi) in f.iter().enumerate() {
                    if let Some((c, a)) = *fi {
                        held[c] += a * hu_rhs[i];
                    }
                }
            }
            for i in 0..NU {
                if sys.fixed[k][i].is_some() {
                    hu_rhs[i] = 0.0;
                }
            }
            // k_k = −H_u⁻¹ h_u with H_u = L Lᵀ.
            let mut kv = -hu_rhs;
            self.fact.hchol[k].solve(&mut kv);
            self.fact.kv[k] = kv;
            if k > 0 {
                self.fact.pv[k] =
                    self.gx[k] + sys.data.a[k].tr_mul(&t) + self.fact.gux[k].tr_mul(&kv) + held;
            }
        }
    }

    /// Forward pass of the closed loop: the step's inputs and states.
    #[inline(always)]
    fn forward(&self, sys: &System<'_, NU, NR>, rhs: &Residuals<NU, NR>, step: &mut Point<NU, NR>) {
        step.x[0] = Vx::zeros();
        for k in 0..sys.stages() {
            step.u[k] = self.fact.k[k] * step.x[k] + self.fact.kv[k];
            let ax = sys.data.a_mul(k, &step.x[k]);
            step.x[k + 1] = ax + sys.data.b[k] * step.u[k] - rhs.e[k];
        }
    }

    /// The step's multipliers, of the bounds and of the dynamics, from its states and
    /// inputs.
    #[inline(always)]
    fn multipliers(
        &mut self,
        sys: &System<'_, NU, NR>,
        it: &Point<NU, NR>,
        rhs: &Residuals<NU, NR>,
        step: &mut Point<NU, NR>,
    ) {
        let n = sys.stages();
        // Multipliers and slacks of the bounds, then Gᵀ Δλ (gu and gx are free now; only
        // the state part is used).
        for k in 0..n {
            self.gu[k] = Vx::zeros();
        }
        for k in 1..=n {
            self.gx[k] = Vx::zeros();
        }
        for (j, e) in sys.ineq.iter().enumerate() {
            // Δλ = W (GΔz − Δσ + r_i) − r_c/s, the sum formed before the weight (of up to
            // 1e17 near the end) multiplies it.
            let red = reduced(it, rhs, j, e);
            let gdz = e.lhs(&step.u, &step.x);
            let (s, lam) = (it.s[j], it.lam[j]);
            let hard = red.w_side * (gdz + rhs.i[j]) - rhs.c[j] / s;
            step.lam[j] = if e.soft.is_some() {
                let dsig = (hard + red.rest) / red.d;
                let (t, nu) = (it.t[j], it.nu[j]);
                let dnu = nu / t * (rhs.t[j] - dsig) - rhs.c_t[j] / t;
                step.sig[j] = dsig;
                step.nu[j] = dnu;
                step.t[j] = -(rhs.c_t[j] + t * dnu) / nu;
                hard - red.w_side * dsig
            } else {
                hard
            };
            step.s[j] = -(rhs.c[j] + s * step.lam[j]) / lam;
            e.scatter(&mut self.gu, &mut self.gx, step.lam[j]);
        }
        // Equality multipliers from the states' stationarity, run backward without the
        // barrier terms: Δy_{k−1} = A_kᵀ Δy_k − (Q_k Δx_k + r_d,x + Gᵀ Δλ). The costate form
        // −(P Δx + p) would subtract numbers carrying barrier weights of 1e10 near the end.
        for k in (1..=n).rev() {
            let mut v = -(sys.data.q_mul(k, &step.x[k]) + rhs.d_x[k] + self.gx[k]);
            if k < n {
                v += sys.data.a[k].tr_mul(&step.y[k]);
                if sys.shape.has_cross {
                    v -= sys.data.s[k].tr_mul(&step.u[k]);
                }
                sys.held_rows_change(k, step, &mut v);
            }
            step.y[k - 1] = v;
        }
    }

    /// One step of iterative refinement of the last solve: the residual of the full
    /// (unreduced) Newton system for the step found, solved for with the same
    /// factorisation and subtracted. Near the end the barrier weights reach 1e10 and the
    /// reduced solve alone leaves residuals of ~1e-8; one refinement takes them to
    /// round-off.
    pub(super) fn refine(
        &mut self,
        sys: &System<'_, NU, NR>,
        it: &Point<NU, NR>,
        rhs: &mut Residuals<NU, NR>,
        step: &mut Point<NU, NR>,
    ) {
        let n = sys.stages();
        // Residuals of: H Δz + Eᵀ Δy + Gᵀ Δλ = −r_d, E Δz = −r_e, G Δz + Δs = −r_i,
        // Λ Δs + S Δλ = −r_c, for the step in du, dx, dy, dlam, ds.
        for k in 0..n {
            self.refine_rhs.d_u[k] =
                sys.data.r[k] * step.u[k] - sys.data.b[k].tr_mul(&step.y[k]) + rhs.d_u[k];
            if sys.shape.has_cross {
                self.refine_rhs.d_u[k] += sys.data.s[k] * step.x[k];
            }
            let ax = sys.data.a_mul(k, &step.x[k]);
            self.refine_rhs.e[k] = step.x[k + 1] - ax - sys.data.b[k] * step.u[k] + rhs.e[k];
        }
        for k in 1..=n {
            let mut v = sys.data.q_mul(k, &step.x[k]) + step.y[k - 1] + rhs.d_x[k];
            if k < n {
                v -= sys.data.a[k].tr_mul(&step.y[k]);
                if sys.shape.has_cross {
                    v += sys.data.s[k].tr_mul(&step.u[k]);
                }
            }
            self.refine_rhs.d_x[k] = v;
        }
        for (j, e) in sys.ineq.iter().enumerate() {
            e.scatter(
                &mut self.refine_rhs.d_u,
                &mut self.refine_rhs.d_x,
                step.lam[j],
            );
            self.refine_rhs.i[j] = e.lhs(&step.u, &step.x) - step.sig[j] + step.s[j] + rhs.i[j];
            self.refine_rhs.c[j] = it.lam[j] * step.s[j] + it.s[j] * step.lam[j] + rhs.c[j];
            if let Some(soft) = e.soft {
                self.refine_rhs.d_sig[j] =
                    soft.quadratic * step.sig[j] - step.lam[j] - step.nu[j] + rhs.d_sig[j];
                self.refine_rhs.t[j] = step.t[j] - step.sig[j] + rhs.t[j];
                self.refine_rhs.c_t[j] = it.nu[j] * step.t[j] + it.t[j] * step.nu[j] + rhs.c_t[j];
            }
        }
        for k in 0..n {
            for i in 0..NU {
                if sys.fixed[k][i].is_some() {
                    self.refine_rhs.d_u[k][i] = 0.0;
                }
            }
        }
        // Keep the step, solve for the correction with the residuals as right-hand sides.
        self.saved.copy_from(step);
        std::mem::swap(rhs, &mut self.refine_rhs);
        self.solve(sys, it, rhs, step);
        std::mem::swap(rhs, &mut self.refine_rhs);
        for k in 0..n {
            step.u[k] = self.saved.u[k] - step.u[k];
            step.y[k] = self.saved.y[k] - step.y[k];
        }
        for k in 1..=n {
            step.x[k] = self.saved.x[k] - step.x[k];
        }
        for j in 0..sys.ineq.len() {
            step.s[j] = self.saved.s[j] - step.s[j];
            step.lam[j] = self.saved.lam[j] - step.lam[j];
            step.sig[j] = self.saved.sig[j] - step.sig[j];
            step.t[j] = self.saved.t[j] - step.t[j];
            step.nu[j] = self.saved.nu[j] - step.nu[j];
        }
    }
}

/// Inequality `j`'s barrier weight on the diagonal of the reduced system at `it` (see
/// [`reduced`]).
#[inline(always)]
fn weight<const NU: usize, const NR: usize>(it: &Point<NU, NR>, j: usize, e: &Ineq) -> f64 {
    let w = it.lam[j] / it.s[j];
    let Some(soft) = e.soft else {
        return w;
    };
    let v = it.nu[j] / it.t[j];
    w * (soft.quadratic + v) / (soft.quadratic + w + v)
}

/// Inequality `j`'s place in the reduced system at the current iterate and
/// right-hand side (see [`Reduced`]). A hard side: `w = W = λ/s`, `phi = W r_i −
/// r_c/s`, and after the solve `Δλ = W (GΔz + r_i) − r_c/s`. A soft side
/// `G z − σ ≤ h` with `σ ≥ 0` (weight V = ν/t, `psi = V r_t − r_ct/t`) and σ's dual
/// residual `r_σ = ρ₂ σ + ρ₁ − λ − ν`: σ's Newton row is
/// `d Δσ = phi + W GΔz + psi − r_σ`, `d = ρ₂ + W + V`, and Δλ loses `W Δσ`;
/// substituted, `w = W (ρ₂ + V) / d` and `phi − W (phi + psi − r_σ) / d`.
#[inline(always)]
fn reduced<const NU: usize, const NR: usize>(
    it: &Point<NU, NR>,
    rhs: &Residuals<NU, NR>,
    j: usize,
    e: &Ineq,
) -> Reduced {
    let (s, lam) = (it.s[j], it.lam[j]);
    let w = lam / s;
    let phi = w * rhs.i[j] - rhs.c[j] / s;
    let Some(soft) = e.soft else {
        return Reduced {
            phi,
            w_side: w,
            rest: 0.0,
            d: 0.0,
        };
    };
    let (t, nu) = (it.t[j], it.nu[j]);
    let v = nu / t;
    let rest = v * rhs.t[j] - rhs.c_t[j] / t - rhs.d_sig[j];
    let d = soft.quadratic + w + v;
    Reduced {
        phi: phi - w * (phi + rest) / d,
        w_side: w,
        rest,
        d,
    }
}
