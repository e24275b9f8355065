//! The exact active-set step tried before the interior point (see the module docs).

use super::*;

impl<const NX: usize, const NU: usize, const NS: usize> RiccatiBackend<NX, NU, NS> {
    /// The exact active-set step of the module docs. Returns the number of recursions
    /// spent if a guess passed every KKT check (iterate, slacks and multipliers set), or
    /// `None` to hand over to the interior point.
    pub(super) fn active_set_step(&mut self, tol: f64, scale: f64) -> Option<u32> {
        if self.guess_attempts == 0 {
            return None;
        }
        let n = self.n;
        self.guess.clear();
        for e in &self.ineq {
            let on = match e.var {
                Var::U(k, i) if self.warm && e.g2 == 0.0 => {
                    (e.g * self.warm_u[k][i] - e.h).abs() <= 1e-6 * (1.0 + e.h.abs())
                }
                _ => false,
            };
            self.guess.push(on);
        }
        // The bounds leave the Newton system while the guessed ones are fixed inputs.
        let ineq = std::mem::take(&mut self.ineq);
        let mut accepted = None;
        for attempt in 1..=self.guess_attempts {
            self.fixed.copy_from_slice(&self.fixed_qp);
            for (e, on) in ineq.iter().zip(self.guess.iter_mut()) {
                if let (Var::U(k, i), true) = (e.var, *on) {
                    // One guessed row per input (a thrust bound and a slew bound on u_0
                    // can coincide); a second is dropped and checked like any other.
                    if self.fixed[k][i].is_some() {
                        *on = false;
                    } else {
                        self.fixed[k][i] = Some(e.h / e.g);
                    }
                }
            }
            // One Newton step from a point with the fixed values and the dynamics
            // satisfied solves the equality-constrained problem exactly.
            for k in 0..n {
                self.it.u[k] = Vx::from_fn(|i, _| self.fixed[k][i].unwrap_or(0.0));
            }
            self.start_from_inputs();
            self.residuals();
            if self.factor().is_err() {
                break;
            }
            self.solve_step();
            for k in 0..n {
                self.it.u[k] += self.step.u[k];
                self.it.x[k + 1] += self.step.x[k + 1];
                self.it.y[k] += self.step.y[k];
            }
            let Norms {
                dual: rd,
                equality: re,
                dual_scale,
                ..
            } = self.residuals();
            if !(rd <= tol * (1.0 + dual_scale) && re <= tol * scale) {
                break;
            }
            let (mut changed, mut hopeless) = (false, false);
            for (j, e) in ineq.iter().enumerate() {
                let violated = e.lhs(&self.it.u, &self.it.x) - e.h > tol * scale;
                match (e.var, self.guess[j]) {
                    // Rate bounds and state bounds cannot be fixed here: the interior
                    // point's job.
                    _ if e.g2 != 0.0 => hopeless |= violated,
                    (Var::U(k, i), true) => {
                        // A guessed row holds with equality by construction; anything
                        // else is a conflict no guess can mend.
                        hopeless |= (e.lhs(&self.it.u, &self.it.x) - e.h).abs() > tol * scale;
                        if -self.input_stationarity(k, i) / e.g < -tol * (1.0 + dual_scale) {
                            self.guess[j] = false;
                            changed = true;
                        }
                    }
                    (Var::U(k, i), false) if violated => {
                        // An input another row already holds (or the QP fixes) cannot
                        // take this bound too.
                        hopeless |= self.fixed[k][i].is_some();
                        self.guess[j] = true;
                        changed = true;
                    }
                    (Var::X(..), _) => hopeless |= violated,
                    _ => {}
                }
            }
            if hopeless {
                break;
            }
            if !changed {
                accepted = Some(attempt);
                break;
            }
        }
        self.ineq = ineq;
        let attempts = accepted?;
        self.it.s.clear();
        self.it.lam.clear();
        for (j, e) in self.ineq.iter().enumerate() {
            self.it
                .s
                .push((e.h - e.lhs(&self.it.u, &self.it.x)).max(0.0));
            self.it.lam.push(match (e.var, self.guess[j]) {
                (Var::U(k, i), true) => (-self.input_stationarity(k, i) / e.g).max(0.0),
                _ => 0.0,
            });
        }
        Some(attempts)
    }
}
