//! The answer in the flat layout of [`crate::ocp`], multipliers in its convention.

use super::*;

impl<const NX: usize, const NU: usize, const NR: usize> RiccatiBackend<NX, NU, NR> {
    /// The iterate in the flat layout, with the multipliers in the flat convention.
    #[inline(always)]
    pub(super) fn answer(&mut self, status: QpStatus, iterations: u32) -> QpResult<'_> {
        let n = self.n;
        for k in 0..n {
            let base = k * self.nstage;
            self.z_out[base..base + NU].copy_from_slice(self.it.u[k].as_slice());
            self.z_out[base + NU..base + self.nstage]
                .copy_from_slice(&self.it.x[k + 1].as_slice()[..NX]);
            self.y_eq[k * NX..(k + 1) * NX].copy_from_slice(&self.it.y[k].as_slice()[..NX]);
        }
        self.z_out[n * self.nstage..].fill(0.0);
        self.y_in.fill(0.0);
        for (j, e) in self.ineq.iter().enumerate() {
            // Qp convention: y_in = λ_upper − λ_lower; our g carries the side's sign.
            let l = self.it.lam[j];
            self.y_in[e.row] += if e.upper { l } else { -l };
            if let Some(soft) = e.soft {
                self.z_out[soft.col] = self.it.sig[j];
            }
        }
        // The flat form's slack rows σ ≥ 0: their multipliers are what each slack's
        // stationarity, ρ₁ + ρ₂ σ ∓ y_row + y = 0 (σ_lo enters its row with +1, σ_hi
        // with −1), leaves over. Both slacks of a soft row exist there, even where one
        // side is absent here.
        let slack_row = self.y_in.len() - (self.z_out.len() - n * self.nstage);
        for (row, r) in self.rows.iter().enumerate() {
            let (Some(i), Bounds::State(k, j)) = (r.soft, r.bounds) else {
                continue;
            };
            let (linear, quadratic) = self.slack_prices[k * self.pattern.bounded_states.len() + j];
            for (upper, sign) in [(false, 1.0), (true, -1.0)] {
                let col = n * self.nstage + 2 * i + usize::from(upper);
                let sig = self.z_out[col];
                self.y_in[slack_row + 2 * i + usize::from(upper)] =
                    -(linear + quadratic * sig + sign * self.y_in[row]);
            }
        }
        // A row that fixes its input: its multiplier is what the input's stationarity
        // leaves over after the other bounds on it (gu, gx are free here).
        for k in 0..n {
            self.gu[k] = Vx::zeros();
        }
        for (j, e) in self.ineq.iter().enumerate() {
            e.scatter(&mut self.gu, &mut self.gx, self.it.lam[j]);
        }
        for (row, r) in self.rows.iter().enumerate() {
            if let (Var::U(stage, i), true) = (r.var, self.fixing[row]) {
                let rest = self.input_stationarity(stage, i) + self.gu[stage][i];
                self.y_in[row] = -rest;
            }
        }
        let objective = self.objective();
        QpResult {
            status,
            x: &self.z_out,
            y_eq: &self.y_eq,
            y_in: &self.y_in,
            objective,
            iterations,
        }
    }
}
