//! The Newton system both stages solve: residuals at the iterate, the Riccati
//! factorisation with the barrier weights on the diagonal (zero in the active-set step),
//! back-substitution for a right-hand side, and one step of iterative refinement.

use super::kernels::{mul_sparse, tr_mul_to, with_avx2, Cholesky};
use super::point::Norms;
use super::rows::{add_at, Ineq, Var};
use super::{Mx, RiccatiBackend, Vx};

/// How one inequality enters the reduced Newton system (its slack and multiplier, and a
/// soft side's σ with the slack and multiplier of `σ ≥ 0`, eliminated): its barrier
/// weight on the diagonal, and the coefficient its row scatters into the gradient; for a
/// soft side also what recovering Δσ takes (see [`RiccatiBackend::reduced`]).
struct Reduced {
    w: f64,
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

impl<const NX: usize, const NU: usize, const NR: usize> RiccatiBackend<NX, NU, NR> {
    /// `A_k v` for stage k's state deviation; stage 0's state is data (folded into b_0),
    /// so nothing multiplies it.
    #[inline(always)]
    pub(super) fn a_mul(&self, k: usize, v: &Vx<NR>) -> Vx<NR> {
        if k > 0 {
            self.data.a[k] * v
        } else {
            Vx::zeros()
        }
    }

    /// The states by a forward pass of the dynamics from the current inputs, and zero
    /// equality multipliers: the point both stages start from.
    #[inline(always)]
    pub(super) fn start_from_inputs(&mut self) {
        for k in 0..self.n {
            let ax = self.a_mul(k, &self.it.x[k]);
            self.it.x[k + 1] = ax + self.data.b[k] * self.it.u[k] + self.data.c[k];
        }
        for y in &mut self.it.y {
            *y = Vx::zeros();
        }
    }

    /// Residuals at the current iterate (into `rhs`), and their sizes.
    #[inline(always)]
    pub(super) fn residuals(&mut self) -> Norms {
        let n = self.n;
        let mut dual_scale: f64 = 0.0;
        for k in 0..n {
            let (ru, bty) = (
                self.data.r[k] * self.it.u[k],
                self.data.b[k].tr_mul(&self.it.y[k]),
            );
            dual_scale = dual_scale
                .max(ru.amax())
                .max(bty.amax())
                .max(self.data.rv[k].amax());
            self.rhs.d_u[k] = ru + self.data.rv[k] - bty;
            if self.shape.has_cross {
                let sx = self.data.s[k] * self.it.x[k];
                dual_scale = dual_scale.max(sx.amax());
                self.rhs.d_u[k] += sx;
            }
            let ax = self.a_mul(k, &self.it.x[k]);
            self.rhs.e[k] = self.it.x[k + 1] - ax - self.data.b[k] * self.it.u[k] - self.data.c[k];
        }
        for k in 1..=n {
            let qx = self.data.q[k] * self.it.x[k];
            dual_scale = dual_scale
                .max(qx.amax())
                .max(self.it.y[k - 1].amax())
                .max(self.data.qv[k].amax());
            let mut v = qx + self.data.qv[k] + self.it.y[k - 1];
            if k < n {
                let aty = self.data.a[k].tr_mul(&self.it.y[k]);
                dual_scale = dual_scale.max(aty.amax());
                v -= aty;
                if self.shape.has_cross {
                    let su = self.data.s[k].tr_mul(&self.it.u[k]);
                    dual_scale = dual_scale.max(su.amax());
                    v += su;
                }
            }
            self.rhs.d_x[k] = v;
        }
        let mut comp = 0.0;
        let (mut rd_sig, mut ri_t): (f64, f64) = (0.0, 0.0);
        for (j, e) in self.ineq.iter().enumerate() {
            let lhs = e.lhs(&self.it.u, &self.it.x) - self.it.sig[j];
            self.rhs.i[j] = lhs + self.it.s[j] - e.h;
            e.scatter(&mut self.rhs.d_u, &mut self.rhs.d_x, self.it.lam[j]);
            comp += self.it.s[j] * self.it.lam[j];
            if let Some(soft) = e.soft {
                let (sig, lam, nu) = (self.it.sig[j], self.it.lam[j], self.it.nu[j]);
                let d = soft.quadratic * sig + soft.linear - lam - nu;
                self.rhs.d_sig[j] = d;
                self.rhs.t[j] = self.it.t[j] - sig;
                rd_sig = rd_sig.max(d.abs());
                ri_t = ri_t.max(self.rhs.t[j].abs());
                dual_scale = dual_scale
                    .max(soft.quadratic * sig)
                    .max(soft.linear)
                    .max(lam)
                    .max(nu);
                comp += self.it.t[j] * nu;
            }
        }
        for k in 0..n {
            for i in 0..NU {
                if self.active.fixed[k][i].is_some() {
                    self.rhs.d_u[k][i] = 0.0;
                }
            }
        }
        let inf_u = |v: &[Vx<NU>]| v.iter().map(|x| x.amax()).fold(0.0, f64::max);
        let inf_x = |v: &[Vx<NR>]| v.iter().map(|x| x.amax()).fold(0.0, f64::max);
        let rd = inf_u(&self.rhs.d_u)
            .max(inf_x(&self.rhs.d_x[1..]))
            .max(rd_sig);
        let re = inf_x(&self.rhs.e[..n]);
        let ri = self.rhs.i.iter().fold(ri_t, |m: f64, v| m.max(v.abs()));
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

    with_avx2!(
        /// Riccati factorisation of the Newton system with barrier weights w = λ/s: the
        /// solver's largest cost, compiled for AVX2 where the CPU has it (the active-set
        /// step that calls it is compiled so already, the interior point is not).
        pub(super) fn factor / factor_avx2 => factor_portable() -> Result<(), ()>
    );

    #[inline(always)]
    pub(super) fn factor_portable(&mut self) -> Result<(), ()> {
        let n = self.n;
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
        for (j, e) in self.ineq.iter().enumerate() {
            let w = self.reduced(j, e).w;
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
        let mut p = self.data.q[n];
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
        for k in (0..n).rev() {
            let (p1, a, b) = (&self.fact.p[k + 1], &self.data.a[k], &self.data.b[k]);
            mul_sparse(p1, b, &self.shape.b_nz, &mut pb);
            // H = R + Bᵀ (P B).
            tr_mul_to(blocked, b, &pb, &mut hu);
            hu += self.data.r[k];
            for i in 0..NU {
                hu[(i, i)] += self.fact.wu[k][i];
            }
            // G = (P B)ᵀ A (stage 0's state is data: none).
            if k > 0 {
                tr_mul_to(blocked, &pb, a, &mut gux);
                gux += self.fact.cross[k];
                if self.shape.has_cross {
                    gux += self.data.s[k];
                }
            } else {
                gux.fill(0.0);
            }
            for i in 0..NU {
                if self.active.fixed[k][i].is_some() {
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
                mul_sparse(p1, a, &self.shape.a_nz, &mut pa);
                tr_mul_to(blocked, a, &pa, &mut apa);
                apa += self.data.q[k];
                tr_mul_to(blocked, &gux, &self.fact.k[k], &mut gk);
                apa += gk;
                for i in 0..NR {
                    apa[(i, i)] += self.fact.wx[k][i];
                }
                let pk = &mut self.fact.p[k];
                for j in 0..NR {
                    for i in 0..NR {
                        pk[(i, j)] = (apa[(i, j)] + apa[(j, i)]) * 0.5;
                    }
                }
            }
        }
        Ok(())
    }

    /// Back-substitution for the current right-hand side (`self.rhs.c` holds r_c); writes
    /// the full step into du, dx, dy, dlam, ds.
    #[inline(always)]
    pub(super) fn solve_step(&mut self) {
        let n = self.n;
        // Gradient of the reduced problem: r_d + Gᵀ (W r_i − S⁻¹ r_c).
        for k in 0..n {
            self.gu[k] = self.rhs.d_u[k];
        }
        for k in 1..=n {
            self.gx[k] = self.rhs.d_x[k];
        }
        for (j, e) in self.ineq.iter().enumerate() {
            let phi = self.reduced(j, e).phi;
            e.scatter(&mut self.gu, &mut self.gx, phi);
        }
        for k in 0..n {
            for i in 0..NU {
                if self.active.fixed[k][i].is_some() {
                    self.gu[k][i] = 0.0;
                }
            }
        }
        // Backward: value function gradient p_k; affine term of the step dynamics −r_e.
        self.fact.pv[n] = self.gx[n];
        for k in (0..n).rev() {
            let cbar = -self.rhs.e[k];
            let t = self.fact.p[k + 1] * cbar + self.fact.pv[k + 1];
            let mut hu_rhs = self.gu[k] + self.data.b[k].tr_mul(&t);
            for i in 0..NU {
                if self.active.fixed[k][i].is_some() {
                    hu_rhs[i] = 0.0;
                }
            }
            // k_k = −H_u⁻¹ h_u with H_u = L Lᵀ.
            let mut kv = -hu_rhs;
            self.fact.hchol[k].solve(&mut kv);
            self.fact.kv[k] = kv;
            if k > 0 {
                self.fact.pv[k] =
                    self.gx[k] + self.data.a[k].tr_mul(&t) + self.fact.gux[k].tr_mul(&kv);
            }
        }
        // Forward.
        self.step.x[0] = Vx::zeros();
        for k in 0..n {
            self.step.u[k] = self.fact.k[k] * self.step.x[k] + self.fact.kv[k];
            let ax = self.a_mul(k, &self.step.x[k]);
            self.step.x[k + 1] = ax + self.data.b[k] * self.step.u[k] - self.rhs.e[k];
        }
        // Multipliers and slacks of the bounds, then Gᵀ Δλ (gu and gx are free now; only
        // the state part is used).
        for k in 0..n {
            self.gu[k] = Vx::zeros();
        }
        for k in 1..=n {
            self.gx[k] = Vx::zeros();
        }
        for (j, e) in self.ineq.iter().enumerate() {
            // Δλ = W (GΔz − Δσ + r_i) − r_c/s, the sum formed before the weight (of up to
            // 1e17 near the end) multiplies it.
            let red = self.reduced(j, e);
            let gdz = e.lhs(&self.step.u, &self.step.x);
            let (s, lam) = (self.it.s[j], self.it.lam[j]);
            let hard = red.w_side * (gdz + self.rhs.i[j]) - self.rhs.c[j] / s;
            self.step.lam[j] = if e.soft.is_some() {
                let dsig = (hard + red.rest) / red.d;
                let (t, nu) = (self.it.t[j], self.it.nu[j]);
                let dnu = nu / t * (self.rhs.t[j] - dsig) - self.rhs.c_t[j] / t;
                self.step.sig[j] = dsig;
                self.step.nu[j] = dnu;
                self.step.t[j] = -(self.rhs.c_t[j] + t * dnu) / nu;
                hard - red.w_side * dsig
            } else {
                hard
            };
            self.step.s[j] = -(self.rhs.c[j] + s * self.step.lam[j]) / lam;
            e.scatter(&mut self.gu, &mut self.gx, self.step.lam[j]);
        }
        // Equality multipliers from the states' stationarity, run backward without the
        // barrier terms: Δy_{k−1} = A_kᵀ Δy_k − (Q_k Δx_k + r_d,x + Gᵀ Δλ). The costate form
        // −(P Δx + p) would subtract numbers carrying barrier weights of 1e10 near the end.
        for k in (1..=n).rev() {
            let mut v = -(self.data.q[k] * self.step.x[k] + self.rhs.d_x[k] + self.gx[k]);
            if k < n {
                v += self.data.a[k].tr_mul(&self.step.y[k]);
                if self.shape.has_cross {
                    v -= self.data.s[k].tr_mul(&self.step.u[k]);
                }
            }
            self.step.y[k - 1] = v;
        }
    }

    /// One step of iterative refinement of the last solve: the residual of the full
    /// (unreduced) Newton system for the step found, solved for with the same
    /// factorisation and subtracted. Near the end the barrier weights reach 1e10 and the
    /// reduced solve alone leaves residuals of ~1e-8; one refinement takes them to
    /// round-off.
    pub(super) fn refine(&mut self) {
        let n = self.n;
        // Residuals of: H Δz + Eᵀ Δy + Gᵀ Δλ = −r_d, E Δz = −r_e, G Δz + Δs = −r_i,
        // Λ Δs + S Δλ = −r_c, for the step in du, dx, dy, dlam, ds.
        for k in 0..n {
            self.ip.refine_rhs.d_u[k] = self.data.r[k] * self.step.u[k]
                - self.data.b[k].tr_mul(&self.step.y[k])
                + self.rhs.d_u[k];
            if self.shape.has_cross {
                self.ip.refine_rhs.d_u[k] += self.data.s[k] * self.step.x[k];
            }
            let ax = self.a_mul(k, &self.step.x[k]);
            self.ip.refine_rhs.e[k] =
                self.step.x[k + 1] - ax - self.data.b[k] * self.step.u[k] + self.rhs.e[k];
        }
        for k in 1..=n {
            let mut v = self.data.q[k] * self.step.x[k] + self.step.y[k - 1] + self.rhs.d_x[k];
            if k < n {
                v -= self.data.a[k].tr_mul(&self.step.y[k]);
                if self.shape.has_cross {
                    v += self.data.s[k].tr_mul(&self.step.u[k]);
                }
            }
            self.ip.refine_rhs.d_x[k] = v;
        }
        for (j, e) in self.ineq.iter().enumerate() {
            e.scatter(
                &mut self.ip.refine_rhs.d_u,
                &mut self.ip.refine_rhs.d_x,
                self.step.lam[j],
            );
            let (step, it, rhs) = (&self.step, &self.it, &self.rhs);
            self.ip.refine_rhs.i[j] = e.lhs(&step.u, &step.x) - step.sig[j] + step.s[j] + rhs.i[j];
            self.ip.refine_rhs.c[j] = it.lam[j] * step.s[j] + it.s[j] * step.lam[j] + rhs.c[j];
            if let Some(soft) = e.soft {
                self.ip.refine_rhs.d_sig[j] =
                    soft.quadratic * step.sig[j] - step.lam[j] - step.nu[j] + rhs.d_sig[j];
                self.ip.refine_rhs.t[j] = step.t[j] - step.sig[j] + rhs.t[j];
                self.ip.refine_rhs.c_t[j] =
                    it.nu[j] * step.t[j] + it.t[j] * step.nu[j] + rhs.c_t[j];
            }
        }
        for k in 0..n {
            for i in 0..NU {
                if self.active.fixed[k][i].is_some() {
                    self.ip.refine_rhs.d_u[k][i] = 0.0;
                }
            }
        }
        // Keep the step, solve for the correction with the residuals as right-hand sides.
        self.ip.saved.copy_from(&self.step);
        self.swap_rhs();
        self.solve_step();
        self.swap_rhs();
        for k in 0..n {
            self.step.u[k] = self.ip.saved.u[k] - self.step.u[k];
            self.step.y[k] = self.ip.saved.y[k] - self.step.y[k];
        }
        for k in 1..=n {
            self.step.x[k] = self.ip.saved.x[k] - self.step.x[k];
        }
        for j in 0..self.ineq.len() {
            self.step.s[j] = self.ip.saved.s[j] - self.step.s[j];
            self.step.lam[j] = self.ip.saved.lam[j] - self.step.lam[j];
            self.step.sig[j] = self.ip.saved.sig[j] - self.step.sig[j];
            self.step.t[j] = self.ip.saved.t[j] - self.step.t[j];
            self.step.nu[j] = self.ip.saved.nu[j] - self.step.nu[j];
        }
    }

    /// Inequality `j`'s place in the reduced system at the current iterate and
    /// right-hand side (see [`Reduced`]). A hard side: `w = W = λ/s`, `phi = W r_i −
    /// r_c/s`, and after the solve `Δλ = W (GΔz + r_i) − r_c/s`. A soft side
    /// `G z − σ ≤ h` with `σ ≥ 0` (weight V = ν/t, `psi = V r_t − r_ct/t`) and σ's dual
    /// residual `r_σ = ρ₂ σ + ρ₁ − λ − ν`: σ's Newton row is
    /// `d Δσ = phi + W GΔz + psi − r_σ`, `d = ρ₂ + W + V`, and Δλ loses `W Δσ`;
    /// substituted, `w = W (ρ₂ + V) / d` and `phi − W (phi + psi − r_σ) / d`.
    #[inline(always)]
    fn reduced(&self, j: usize, e: &Ineq) -> Reduced {
        let (s, lam) = (self.it.s[j], self.it.lam[j]);
        let w = lam / s;
        let phi = w * self.rhs.i[j] - self.rhs.c[j] / s;
        let Some(soft) = e.soft else {
            return Reduced {
                w,
                phi,
                w_side: w,
                rest: 0.0,
                d: 0.0,
            };
        };
        let (t, nu) = (self.it.t[j], self.it.nu[j]);
        let v = nu / t;
        let rest = v * self.rhs.t[j] - self.rhs.c_t[j] / t - self.rhs.d_sig[j];
        let d = soft.quadratic + w + v;
        Reduced {
            w: w * (soft.quadratic + v) / d,
            phi: phi - w * (phi + rest) / d,
            w_side: w,
            rest,
            d,
        }
    }

    pub(super) fn swap_rhs(&mut self) {
        std::mem::swap(&mut self.rhs, &mut self.ip.refine_rhs);
    }

    /// Largest step in (0, 1] keeping the slacks and multipliers positive (fraction to
    /// the boundary τ): s and λ of every inequality, t and ν of every soft side's `σ ≥ 0`
    /// (zero, with zero steps, for a hard side).
    pub(super) fn max_step(&self, tau: f64) -> f64 {
        let (it, step) = (&self.it, &self.step);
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
}
