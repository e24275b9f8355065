//! The Newton system both stages solve: residuals at the iterate, the Riccati
//! factorisation with the barrier weights on the diagonal (zero in the active-set step),
//! back-substitution for a right-hand side, and one step of iterative refinement.

use super::*;

impl<const NX: usize, const NU: usize, const NS: usize> RiccatiBackend<NX, NU, NS> {
    /// Residuals at the current iterate; returns (dual, primal-eq, primal-ineq, μ, and the
    /// size of the terms the dual residual sums, to judge it relatively).
    /// `A_k v` for stage k's state deviation; stage 0's state is data (folded into b_0),
    /// so nothing multiplies it.
    pub(super) fn a_mul(&self, k: usize, v: &Vx<NS>) -> Vx<NS> {
        if k > 0 {
            self.a[k] * v
        } else {
            Vx::zeros()
        }
    }

    /// The states by a forward pass of the dynamics from the current inputs, and zero
    /// equality multipliers: the point both stages start from.
    pub(super) fn start_from_inputs(&mut self) {
        for k in 0..self.n {
            let ax = self.a_mul(k, &self.x[k]);
            self.x[k + 1] = ax + self.b[k] * self.u[k] + self.c[k];
        }
        for y in &mut self.y {
            *y = Vx::zeros();
        }
    }

    pub(super) fn residuals(&mut self) -> (f64, f64, f64, f64, f64) {
        let n = self.n;
        let mut dual_scale: f64 = 0.0;
        for k in 0..n {
            let (ru, bty) = (self.r[k] * self.u[k], self.b[k].tr_mul(&self.y[k]));
            dual_scale = dual_scale
                .max(ru.amax())
                .max(bty.amax())
                .max(self.rv[k].amax());
            self.rd_u[k] = ru + self.rv[k] - bty;
            let ax = self.a_mul(k, &self.x[k]);
            self.re[k] = self.x[k + 1] - ax - self.b[k] * self.u[k] - self.c[k];
        }
        for k in 1..=n {
            let qx = self.q[k] * self.x[k];
            dual_scale = dual_scale
                .max(qx.amax())
                .max(self.y[k - 1].amax())
                .max(self.qv[k].amax());
            let mut v = qx + self.qv[k] + self.y[k - 1];
            if k < n {
                let aty = self.a[k].tr_mul(&self.y[k]);
                dual_scale = dual_scale.max(aty.amax());
                v -= aty;
            }
            self.rd_x[k] = v;
        }
        let mut comp = 0.0;
        for (j, e) in self.ineq.iter().enumerate() {
            self.ri[j] = e.lhs(&self.u, &self.x) + self.s[j] - e.h;
            e.scatter(&mut self.rd_u, &mut self.rd_x, self.lam[j]);
            comp += self.s[j] * self.lam[j];
        }
        for k in 0..n {
            for i in 0..NU {
                if self.fixed[k][i].is_some() {
                    self.rd_u[k][i] = 0.0;
                }
            }
        }
        let inf_u = |v: &[Vx<NU>]| v.iter().map(|x| x.amax()).fold(0.0, f64::max);
        let inf_x = |v: &[Vx<NS>]| v.iter().map(|x| x.amax()).fold(0.0, f64::max);
        let rd = inf_u(&self.rd_u).max(inf_x(&self.rd_x[1..]));
        let re = inf_x(&self.re[..n]);
        let ri = self.ri.iter().fold(0.0, |m: f64, v| m.max(v.abs()));
        let mu = if self.ineq.is_empty() {
            0.0
        } else {
            comp / self.ineq.len() as f64
        };
        (rd, re, ri, mu, dual_scale)
    }

    /// Riccati factorisation of the Newton system with barrier weights w = λ/s.
    pub(super) fn factor(&mut self) -> Result<(), ()> {
        let n = self.n;
        for k in 0..n {
            self.wu[k] = Vx::zeros();
        }
        for k in 0..=n {
            self.wx[k] = Vx::zeros();
        }
        for k in 0..n {
            self.cross[k] = Mx::zeros();
        }
        self.max_weight = 0.0;
        for (j, e) in self.ineq.iter().enumerate() {
            let w = self.lam[j] / self.s[j];
            self.max_weight = self.max_weight.max(w);
            add_at(&mut self.wu, &mut self.wx, e.var, w * e.g * e.g);
            if e.g2 != 0.0 {
                add_at(&mut self.wu, &mut self.wx, e.var2, w * e.g2 * e.g2);
                // A rate bound couples u_k,i with the augmented state x̃_k[NX + i].
                if let (Var::U(k, i), Var::X(_, c)) = (e.var, e.var2) {
                    self.cross[k][(i, c)] += w * e.g * e.g2;
                }
            }
        }
        let mut p = self.q[n];
        for i in 0..NS {
            p[(i, i)] += self.wx[n][i];
        }
        self.pm[n] = p;
        for k in (0..n).rev() {
            let pb = self.pm[k + 1] * self.b[k];
            let mut hu = self.r[k] + self.b[k].tr_mul(&pb);
            for i in 0..NU {
                hu[(i, i)] += self.wu[k][i];
            }
            let mut gux = if k > 0 {
                pb.tr_mul(&self.a[k]) + self.cross[k]
            } else {
                Mx::zeros()
            };
            for i in 0..NU {
                if self.fixed[k][i].is_some() {
                    hu.row_mut(i).fill(0.0);
                    hu.column_mut(i).fill(0.0);
                    hu[(i, i)] = 1.0;
                    gux.row_mut(i).fill(0.0);
                }
            }
            let l = hu.cholesky().ok_or(())?.l();
            let mut kgain = -gux;
            chol_solve(&l, &mut kgain);
            self.hchol[k] = l;
            self.kk[k] = kgain;
            self.gux[k] = gux;
            if k > 0 {
                let pa = self.pm[k + 1] * self.a[k];
                let mut pk = self.q[k] + self.a[k].tr_mul(&pa) + gux.tr_mul(&kgain);
                for i in 0..NS {
                    pk[(i, i)] += self.wx[k][i];
                }
                self.pm[k] = (pk + pk.transpose()) * 0.5;
            }
        }
        Ok(())
    }

    /// Back-substitution for the current right-hand side (`self.rc` holds r_c); writes
    /// the full step into du, dx, dy, dlam, ds.
    pub(super) fn solve_step(&mut self) {
        let n = self.n;
        // Gradient of the reduced problem: r_d + Gᵀ (W r_i − S⁻¹ r_c).
        for k in 0..n {
            self.gu[k] = self.rd_u[k];
        }
        for k in 1..=n {
            self.gx[k] = self.rd_x[k];
        }
        for (j, e) in self.ineq.iter().enumerate() {
            let w = self.lam[j] / self.s[j];
            e.scatter(
                &mut self.gu,
                &mut self.gx,
                w * self.ri[j] - self.rc[j] / self.s[j],
            );
        }
        for k in 0..n {
            for i in 0..NU {
                if self.fixed[k][i].is_some() {
                    self.gu[k][i] = 0.0;
                }
            }
        }
        // Backward: value function gradient p_k; affine term of the step dynamics −r_e.
        self.pv[n] = self.gx[n];
        for k in (0..n).rev() {
            let cbar = -self.re[k];
            let t = self.pm[k + 1] * cbar + self.pv[k + 1];
            let mut hu_rhs = self.gu[k] + self.b[k].tr_mul(&t);
            for i in 0..NU {
                if self.fixed[k][i].is_some() {
                    hu_rhs[i] = 0.0;
                }
            }
            // k_k = −H_u⁻¹ h_u with H_u = L Lᵀ.
            let mut kv = -hu_rhs;
            chol_solve(&self.hchol[k], &mut kv);
            self.kv[k] = kv;
            if k > 0 {
                self.pv[k] = self.gx[k] + self.a[k].tr_mul(&t) + self.gux[k].tr_mul(&kv);
            }
        }
        // Forward.
        self.dx[0] = Vx::zeros();
        for k in 0..n {
            self.du[k] = self.kk[k] * self.dx[k] + self.kv[k];
            let ax = self.a_mul(k, &self.dx[k]);
            self.dx[k + 1] = ax + self.b[k] * self.du[k] - self.re[k];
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
            let w = self.lam[j] / self.s[j];
            self.dlam[j] = w * (e.lhs(&self.du, &self.dx) + self.ri[j]) - self.rc[j] / self.s[j];
            self.ds[j] = -(self.rc[j] + self.s[j] * self.dlam[j]) / self.lam[j];
            e.scatter(&mut self.gu, &mut self.gx, self.dlam[j]);
        }
        // Equality multipliers from the states' stationarity, run backward without the
        // barrier terms: Δy_{k−1} = A_kᵀ Δy_k − (Q_k Δx_k + r_d,x + Gᵀ Δλ). The costate form
        // −(P Δx + p) would subtract numbers carrying barrier weights of 1e10 near the end.
        for k in (1..=n).rev() {
            let mut v = -(self.q[k] * self.dx[k] + self.rd_x[k] + self.gx[k]);
            if k < n {
                v += self.a[k].tr_mul(&self.dy[k]);
            }
            self.dy[k - 1] = v;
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
            self.res_u[k] = self.r[k] * self.du[k] - self.b[k].tr_mul(&self.dy[k]) + self.rd_u[k];
            let ax = self.a_mul(k, &self.dx[k]);
            self.res_e[k] = self.dx[k + 1] - ax - self.b[k] * self.du[k] + self.re[k];
        }
        for k in 1..=n {
            let mut v = self.q[k] * self.dx[k] + self.dy[k - 1] + self.rd_x[k];
            if k < n {
                v -= self.a[k].tr_mul(&self.dy[k]);
            }
            self.res_x[k] = v;
        }
        for (j, e) in self.ineq.iter().enumerate() {
            e.scatter(&mut self.res_u, &mut self.res_x, self.dlam[j]);
            self.res_i[j] = e.lhs(&self.du, &self.dx) + self.ds[j] + self.ri[j];
            self.res_c[j] = self.lam[j] * self.ds[j] + self.s[j] * self.dlam[j] + self.rc[j];
        }
        for k in 0..n {
            for i in 0..NU {
                if self.fixed[k][i].is_some() {
                    self.res_u[k][i] = 0.0;
                }
            }
        }
        // Keep the step, solve for the correction with the residuals as right-hand sides.
        self.step_u.copy_from_slice(&self.du);
        self.step_x.copy_from_slice(&self.dx);
        self.step_y.copy_from_slice(&self.dy);
        self.step_s.copy_from_slice(&self.ds);
        self.step_l.copy_from_slice(&self.dlam);
        self.swap_rhs();
        self.solve_step();
        self.swap_rhs();
        for k in 0..n {
            self.du[k] = self.step_u[k] - self.du[k];
            self.dy[k] = self.step_y[k] - self.dy[k];
        }
        for k in 1..=n {
            self.dx[k] = self.step_x[k] - self.dx[k];
        }
        for j in 0..self.ineq.len() {
            self.ds[j] = self.step_s[j] - self.ds[j];
            self.dlam[j] = self.step_l[j] - self.dlam[j];
        }
    }

    pub(super) fn swap_rhs(&mut self) {
        std::mem::swap(&mut self.rd_u, &mut self.res_u);
        std::mem::swap(&mut self.rd_x, &mut self.res_x);
        std::mem::swap(&mut self.re, &mut self.res_e);
        std::mem::swap(&mut self.ri, &mut self.res_i);
        std::mem::swap(&mut self.rc, &mut self.res_c);
    }

    /// Largest step in (0, 1] keeping s and λ positive (fraction to the boundary τ).
    pub(super) fn max_step(s: &[f64], ds: &[f64], lam: &[f64], dlam: &[f64], tau: f64) -> f64 {
        let mut a: f64 = 1.0;
        for j in 0..s.len() {
            if ds[j] < 0.0 {
                a = a.min(-tau * s[j] / ds[j]);
            }
            if dlam[j] < 0.0 {
                a = a.min(-tau * lam[j] / dlam[j]);
            }
        }
        a
    }
}
