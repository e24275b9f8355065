//! The answer in the flat layout of [`crate::ocp`], multipliers in its convention.

use super::rows::{Bounds, Var};
use super::{Ending, RiccatiBackend, Vx};
use crate::QpResult;

impl<const NX: usize, const NU: usize, const NR: usize> RiccatiBackend<NX, NU, NR> {
    /// The iterate in the flat layout, with the multipliers in the flat convention.
    #[inline(always)]
    pub(super) fn answer(&mut self, ending: Ending) -> QpResult<'_> {
        let n = self.n;
        for k in 0..n {
            let base = k * self.shape.nstage;
            self.out.z[base..base + NU].copy_from_slice(self.it.u[k].as_slice());
            self.out.z[base + NU..base + self.shape.nstage]
                .copy_from_slice(&self.it.x[k + 1].as_slice()[..NX]);
            self.out.y_eq[k * NX..(k + 1) * NX].copy_from_slice(&self.it.y[k].as_slice()[..NX]);
        }
        self.out.z[n * self.shape.nstage..].fill(0.0);
        self.out.y_in.fill(0.0);
        for (j, e) in self.ineq.iter().enumerate() {
            // Qp convention: y_in = λ_upper − λ_lower; our g carries the side's sign.
            let l = self.it.lam[j];
            self.out.y_in[e.row] += if e.upper { l } else { -l };
            if let Some(soft) = e.soft {
                self.out.z[soft.col] = self.it.sig[j];
            }
        }
        // The flat form's slack rows σ ≥ 0: their multipliers are what each slack's
        // stationarity, ρ₁ + ρ₂ σ ∓ y_row + y = 0 (σ_lo enters its row with +1, σ_hi
        // with −1), leaves over. Both slacks of a soft row exist there, even where one
        // side is absent here.
        let slack_row = self.out.y_in.len() - (self.out.z.len() - n * self.shape.nstage);
        for (row, r) in self.shape.rows.iter().enumerate() {
            let (Some(i), Bounds::State(k, j)) = (r.soft, r.bounds) else {
                continue;
            };
            let (linear, quadratic) =
                self.shape.slack_prices[k * self.shape.pattern.bounded_states.len() + j];
            for (upper, sign) in [(false, 1.0), (true, -1.0)] {
                let col = n * self.shape.nstage + 2 * i + usize::from(upper);
                let sig = self.out.z[col];
                self.out.y_in[slack_row + 2 * i + usize::from(upper)] =
                    -(linear + quadratic * sig + sign * self.out.y_in[row]);
            }
        }
        // A row that fixes its input: its multiplier is what the input's stationarity
        // leaves over after the other bounds on it (gu, gx are free here).
        let (gu, gx) = (&mut self.newton.gu, &mut self.newton.gx);
        for g in gu.iter_mut() {
            *g = Vx::zeros();
        }
        for (j, e) in self.ineq.iter().enumerate() {
            e.scatter(gu, gx, self.it.lam[j]);
        }
        for (row, r) in self.shape.rows.iter().enumerate() {
            if let (Var::U(stage, i), true) = (r.var, self.shape.fixing[row]) {
                let rest = self.input_stationarity(stage, i) + self.newton.gu[stage][i];
                self.out.y_in[row] = -rest;
            }
        }
        let objective = self.objective();
        QpResult {
            status: ending.status,
            x: &self.out.z,
            y_eq: &self.out.y_eq,
            y_in: &self.out.y_in,
            objective,
            iterations: ending.iterations,
            limit_reached: ending.limit_reached,
        }
    }
}
