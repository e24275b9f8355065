//! The interior point: Mehrotra predictor-corrector steps on the Newton system of
//! `newton`, from the warm start, keeping the best iterate.

use super::point::{Norms, Point};
use super::rows::Var;
use super::system::System;
use super::{Ending, RiccatiBackend, Vx};
use crate::QpStatus;

/// What the interior point keeps across its iterations, and across the real-time split.
pub(super) struct InteriorWork<const NU: usize, const NR: usize> {
    /// The best iterate so far, with its score (see `iterate`).
    pub(super) best: Point<NU, NR>,
    pub(super) best_score: f64,
    /// The predictor's slack and multiplier steps, for the corrector: one per
    /// complementarity pair (an inequality, and a soft side's slack), so room for twice
    /// the inequalities.
    pub(super) ds_aff: Vec<f64>,
    pub(super) dlam_aff: Vec<f64>,
    /// How the interior point run by `prepare` ended, where its answer was polished
    /// (the polish's recursions are `active.prepared`, its factorisation the one
    /// `feedback` corrects: [`RiccatiBackend::interior_before_measurement`]).
    pub(super) prepared: Option<Ending>,
}

impl<const NU: usize, const NR: usize> InteriorWork<NU, NR> {
    pub(super) fn new(n: usize, m_max: usize) -> Self {
        Self {
            best: Point::new(n, m_max),
            best_score: f64::INFINITY,
            ds_aff: Vec::with_capacity(2 * m_max),
            dlam_aff: Vec::with_capacity(2 * m_max),
            prepared: None,
        }
    }
}

/// From a warm start, the least slack a side starts with, and the complementarity
/// `s λ` every side starts at (a cold start has `s ≥ 1`, `λ = 1`).
const WARM_SLACK: f64 = 0.1;
const WARM_MU: f64 = 10.0;

impl<const NX: usize, const NU: usize, const NR: usize> RiccatiBackend<NX, NU, NR> {
    /// Initial point: the equality-constrained minimiser (no bounds) or the warm start,
    /// with fixed inputs at their values and slacks pushed inside: to at least 1 from a
    /// cold start, to at least [`WARM_SLACK`] from a warm one.
    pub(super) fn initialise(&mut self) {
        let n = self.n;
        for k in 0..n {
            self.it.u[k] = if self.warm {
                Vx::from_fn(|i, _| self.warm_value(Var::U(k, i)))
            } else {
                Vx::zeros()
            };
        }
        for k in 0..n {
            for i in 0..NU {
                if let Some(v) = self.active.fixed[k][i] {
                    self.it.u[k][i] = v;
                }
            }
        }
        // Make the dynamics hold exactly.
        System::of(&self.data, &self.ineq, &self.active.fixed, &self.shape).roll_out(&mut self.it);
        let m = self.ineq.len();
        self.it.reset_bounds(m);
        for (j, e) in self.ineq.iter().enumerate() {
            // A soft side starts at ν = ρ₁ (σ's stationarity with λ = 0: an inactive side,
            // the common case) and σ = t = ρ₁^(−1/2), so that t ν = √ρ₁ is not far from
            // the sides' s λ ≥ 1 (measured on slew_failure_soft_tilt.toml: 13 iterations
            // p50 against 19 from σ = ν = 1).
            let price = e.soft.map_or(1.0, |soft| soft.linear.max(1.0));
            let sig = if e.soft.is_some() {
                price.sqrt().recip()
            } else {
                0.0
            };
            let slack = e.h - e.lhs(&self.it.u, &self.it.x) + sig;
            (self.it.s[j], self.it.lam[j]) = if self.warm {
                // The warm start says which rows sit near their bounds: their slack is
                // kept small and their multiplier made large, every pair at the one
                // complementarity WARM_MU (docs/performance.md, "The interior point's
                // start").
                let s = slack.max(WARM_SLACK);
                (s, WARM_MU / s)
            } else {
                (slack.max(1.0), 1.0)
            };
            if e.soft.is_some() {
                (self.it.sig[j], self.it.t[j], self.it.nu[j]) = (sig, sig, price);
            }
        }
        self.step.reset_bounds(m);
        self.rhs.reset_bounds(m);
        self.newton.reset_bounds(m);
        for v in [&mut self.ip.ds_aff, &mut self.ip.dlam_aff] {
            v.clear();
            v.resize(2 * m, 0.0);
        }
    }

    /// At most `limit` iterations from the initial point.
    pub(super) fn interior_point(&mut self, tol: f64, scale: f64, limit: u32) -> Ending {
        self.initialise();
        self.iterate(tol, scale, limit)
    }

    /// The interior point of a preparation whose guesses failed, on the provisional
    /// stage 0, then its answer polished: the active set it identifies settled exactly
    /// ([`Self::polish`]), whose factorisation `feedback` corrects for the measured
    /// stage 0 as it does a held guess's. Returns how the interior point ended and the
    /// polish's guesses; `None` (the feedback then solves afresh) if the interior point
    /// ended on a numerical error or its active set did not hold.
    pub(super) fn interior_before_measurement(
        &mut self,
        tol: f64,
        scale: f64,
    ) -> Option<(Ending, u32)> {
        self.active.fixed.copy_from_slice(&self.active.fixed_qp);
        let ending = self.interior_point(tol, scale, self.settings.max_iter);
        if ending.status == QpStatus::NumericalError {
            return None;
        }
        Some((ending, self.polish(tol, scale)?))
    }

    /// At most `limit` iterations from the current point.
    fn iterate(&mut self, tol: f64, scale: f64, limit: u32) -> Ending {
        let sys = System::of(&self.data, &self.ineq, &self.active.fixed, &self.shape);
        let m = sys.pairs().max(1) as f64;
        // The best iterate so far, by its worst residual in units of its tolerance: near
        // the end, barrier weights of 1e12 and more can make the last iterates worse than
        // an earlier one, which is then the answer (at reduced accuracy, if within 1e3).
        self.ip.best_score = f64::INFINITY;
        let mut status = QpStatus::MaxIterations;
        let mut iterations = limit;
        for it in 0..limit {
            let norms = sys.residuals(&self.it, &mut self.rhs);
            let Some(score) = score(&norms, tol, scale) else {
                (status, iterations) = (QpStatus::NumericalError, it);
                break;
            };
            let mu = norms.mu;
            if score <= 1.0 {
                return Ending::of(QpStatus::Solved, it);
            }
            if score < self.ip.best_score {
                self.ip.best_score = score;
                self.ip.best.copy_from(&self.it);
            }
            if self.newton.factor(&sys, &self.it).is_err() {
                (status, iterations) = (QpStatus::NumericalError, it);
                break;
            }
            // Predictor (affine scaling).
            for j in 0..self.ineq.len() {
                self.rhs.c[j] = self.it.s[j] * self.it.lam[j];
                self.rhs.c_t[j] = self.it.t[j] * self.it.nu[j];
            }
            // Refinement pays only once barrier weights are large enough to cost accuracy.
            let refine = self.newton.fact.max_weight > 1e6;
            self.newton.solve(&sys, &self.it, &self.rhs, &mut self.step);
            if refine {
                self.newton
                    .refine(&sys, &self.it, &mut self.rhs, &mut self.step);
            }
            let a_aff = self.it.max_step(&self.step, 1.0);
            let mut mu_aff = 0.0;
            for j in 0..self.ineq.len() {
                mu_aff += (self.it.s[j] + a_aff * self.step.s[j])
                    * (self.it.lam[j] + a_aff * self.step.lam[j])
                    + (self.it.t[j] + a_aff * self.step.t[j])
                        * (self.it.nu[j] + a_aff * self.step.nu[j]);
            }
            mu_aff /= m;
            let sigma = if mu > 0.0 {
                (mu_aff / mu).clamp(0.0, 1.0).powi(3)
            } else {
                0.0
            };
            let m_ineq = self.ineq.len();
            self.ip.ds_aff[..m_ineq].copy_from_slice(&self.step.s);
            self.ip.ds_aff[m_ineq..].copy_from_slice(&self.step.t);
            self.ip.dlam_aff[..m_ineq].copy_from_slice(&self.step.lam);
            self.ip.dlam_aff[m_ineq..].copy_from_slice(&self.step.nu);
            // Corrector.
            for (j, e) in self.ineq.iter().enumerate() {
                self.rhs.c[j] = self.it.s[j] * self.it.lam[j]
                    + self.ip.ds_aff[j] * self.ip.dlam_aff[j]
                    - sigma * mu;
                if e.soft.is_some() {
                    let (dt, dnu) = (self.ip.ds_aff[m_ineq + j], self.ip.dlam_aff[m_ineq + j]);
                    self.rhs.c_t[j] = self.it.t[j] * self.it.nu[j] + dt * dnu - sigma * mu;
                }
            }
            self.newton.solve(&sys, &self.it, &self.rhs, &mut self.step);
            if refine {
                self.newton
                    .refine(&sys, &self.it, &mut self.rhs, &mut self.step);
            }
            let alpha = self.it.max_step(&self.step, 0.995);
            self.it.add_scaled(alpha, &self.step, self.ineq.len());
            if alpha < 1e-10 {
                (status, iterations) = (QpStatus::NumericalError, it + 1);
                break;
            }
        }
        let limit_reached = status == QpStatus::MaxIterations;
        if limit_reached {
            // Stopped by the iteration limit (a deadline's budget): the last step's iterate
            // is scored too, and the best of all is the answer.
            let last = score(&sys.residuals(&self.it, &mut self.rhs), tol, scale);
            if last.is_some_and(|v| v < self.ip.best_score) {
                self.ip.best_score = last.unwrap_or(f64::INFINITY);
                self.ip.best.copy_from(&self.it);
            }
            if self.ip.best_score.is_finite() {
                self.it.copy_from(&self.ip.best);
            }
        }
        if self.ip.best_score <= 1e3 {
            self.it.copy_from(&self.ip.best);
            status = QpStatus::AlmostSolved;
        }
        Ending {
            status,
            iterations,
            limit_reached,
        }
    }
}

/// An iterate's worst residual in units of its tolerance (`None` if one is not finite).
/// Primal residuals relative to the data (b, bounds), the dual one relative to the terms
/// it sums (as Clarabel does), complementarity to the data; μ two orders below the
/// residuals: with weakly weighted inputs the first moves are the least determined part
/// of the answer, and they follow μ most.
#[inline(always)]
fn score(n: &Norms, tol: f64, scale: f64) -> Option<f64> {
    let Norms {
        dual: rd,
        equality: re,
        inequality: ri,
        mu,
        dual_scale,
    } = *n;
    if ![rd, re, ri, mu].iter().all(|v| v.is_finite()) {
        return None;
    }
    Some(
        f64::max(
            (rd / (1.0 + dual_scale)).max(re / scale).max(ri / scale),
            mu / (1e-2 * scale),
        ) / tol,
    )
}
