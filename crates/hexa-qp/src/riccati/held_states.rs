//! State rows in the active-set step: held at their bounds by multipliers found through
//! the rows' Schur complement in the guess's Newton system.
//!
//! A state row cannot be held by an input, as an input or rate row is. With the guess's
//! factorisation K (inputs fixed or following, no state row), the step that also puts the
//! held rows `C z = h` on their bounds is `Δz = Δz₀ + W μ`, `W = −K⁻¹ Cᵀ`, with
//! `(C K⁻¹ Cᵀ) μ = C (z + Δz₀) − h`: one back-substitution per held row for the columns
//! of W's rows in C (the matrix is m × m, m the held rows; each needs the states alone,
//! from the row's stage down), a dense Cholesky, and one more back-substitution with the
//! multipliers in the right-hand side. The cost stays
//! linear in N per held row; the rows held are few (a tilt bound over the stages it is
//! active on), and more than [`MAX_HELD`] are left to the interior point.

use super::newton::Newton;
use super::point::{Point, Residuals};
use super::rows::{Ineq, Var};
use super::system::System;
use super::Vx;

/// The most state rows one guess holds (the Schur matrix is kept for that many).
pub(super) const MAX_HELD: usize = 48;

/// The held state rows of the current guess and what holding them keeps: the rows, their
/// Schur matrix's Cholesky factor (kept for the real-time feedback), their multipliers,
/// and the scratch right-hand side and step of the back-substitutions.
pub(super) struct HeldStates<const NU: usize, const NR: usize> {
    /// Indices into the inequality sides.
    pub(super) rows: Vec<usize>,
    /// Per held row: (stage, state, `g μ`), as the residuals take them.
    pub(super) terms: Vec<(usize, usize, f64)>,
    /// Per inequality side: the multiplier of a held row (0 for the others).
    pub(super) mu_of: Vec<f64>,
    /// Per inequality side: a held soft row over its bound, its slack
    /// `σ = (μ − ρ₁)/ρ₂` priced (the row then `g x − σ = h`), rather than on it.
    pub(super) over: Vec<bool>,
    mu: Vec<f64>,
    schur: Vec<f64>,
    rhs: Residuals<NU, NR>,
    step: Point<NU, NR>,
}

impl<const NU: usize, const NR: usize> HeldStates<NU, NR> {
    pub(super) fn new(n: usize, m_max: usize) -> Self {
        Self {
            rows: Vec::with_capacity(MAX_HELD),
            terms: Vec::with_capacity(MAX_HELD),
            mu_of: Vec::with_capacity(m_max),
            over: Vec::with_capacity(m_max),
            mu: Vec::with_capacity(MAX_HELD),
            schur: Vec::with_capacity(MAX_HELD * MAX_HELD),
            rhs: Residuals::new(n, 0),
            step: Point::new(n, 0),
        }
    }

    /// Every row on its bound (none over it), `m` inequality sides: a new solve's.
    pub(super) fn reset_modes(&mut self, m: usize) {
        self.over.clear();
        self.over.resize(m, false);
    }

    /// A held row's slack past its bound: `(μ − ρ₁)/ρ₂` over it, else 0.
    pub(super) fn slack(&self, j: usize, e: &Ineq) -> f64 {
        match (e.soft, self.over.get(j)) {
            (Some(soft), Some(true)) => (self.mu_of[j] - soft.linear) / soft.quadratic,
            _ => 0.0,
        }
    }

    /// No state row held, `m` inequality sides.
    pub(super) fn clear(&mut self, m: usize) {
        self.rows.clear();
        self.terms.clear();
        self.mu_of.clear();
        self.mu_of.resize(m, 0.0);
    }

    /// The (stage, state) a state row acts on.
    fn at(e: &Ineq) -> (usize, usize) {
        match e.var {
            Var::X(k, c) => (k, c),
            Var::U(..) => unreachable!("a held state row acts on a state"),
        }
    }

    fn zero_rhs(&mut self) {
        for v in &mut self.rhs.d_u {
            *v = Vx::zeros();
        }
        for v in self.rhs.d_x.iter_mut().chain(self.rhs.e.iter_mut()) {
            *v = Vx::zeros();
        }
    }

    /// The Schur matrix `C K⁻¹ Cᵀ` of the held rows with the factorisation in `newton`,
    /// factored in place; false if it is not positive definite (dependent rows).
    fn factor(
        &mut self,
        newton: &mut Newton<NU, NR>,
        sys: &System<'_, NU, NR>,
        it: &Point<NU, NR>,
        ineq: &[Ineq],
    ) -> bool {
        let m = self.rows.len();
        self.schur.clear();
        self.schur.resize(m * m, 0.0);
        for r in 0..m {
            let e = &ineq[self.rows[r]];
            let (k, c) = Self::at(e);
            self.zero_rhs();
            self.rhs.d_x[k][c] = e.g;
            newton.solve_states(sys, it, &self.rhs, &mut self.step, k);
            for q in 0..m {
                let eq = &ineq[self.rows[q]];
                let (kq, cq) = Self::at(eq);
                self.schur[q * m + r] = -eq.g * self.step.x[kq][cq];
            }
            // Over its bound the row is `g x − (μ − ρ₁)/ρ₂ = h`: 1/ρ₂ more on the diagonal.
            if let (Some(soft), true) = (e.soft, self.over[self.rows[r]]) {
                self.schur[r * m + r] += 1.0 / soft.quadratic;
            }
        }
        cholesky(&mut self.schur, m)
    }

    /// Solves for the multipliers that put the held rows on their bounds from `it` after
    /// the step `step` (the guess's step without them), and replaces `step` by the step
    /// with them (`rhs`, the residuals `step` was solved from, gains `Cᵀ μ`). False if the
    /// rows cannot all be held (their Schur matrix is singular).
    pub(super) fn hold(
        &mut self,
        newton: &mut Newton<NU, NR>,
        sys: &System<'_, NU, NR>,
        it: &Point<NU, NR>,
        rhs: &mut Residuals<NU, NR>,
        step: &mut Point<NU, NR>,
        ineq: &[Ineq],
    ) -> bool {
        if self.rows.is_empty() {
            return true;
        }
        if !self.factor(newton, sys, it, ineq) {
            return false;
        }
        self.mu.clear();
        for &j in &self.rows {
            let e = &ineq[j];
            let (k, c) = Self::at(e);
            let mut v = e.g * (it.x[k][c] + step.x[k][c]) - e.h;
            if let (Some(soft), true) = (e.soft, self.over[j]) {
                v += soft.linear / soft.quadratic;
            }
            self.mu.push(v);
        }
        cholesky_solve(&self.schur, self.rows.len(), &mut self.mu);
        self.terms.clear();
        for (r, &j) in self.rows.iter().enumerate() {
            let e = &ineq[j];
            let (k, c) = Self::at(e);
            rhs.d_x[k][c] += e.g * self.mu[r];
            self.terms.push((k, c, e.g * self.mu[r]));
            self.mu_of[j] = self.mu[r];
        }
        newton.solve(sys, it, rhs, step);
        true
    }

    /// The real-time feedback's correction with held state rows: the step for a change
    /// `dc` of stage 0's affine term from the kept factorisation and Schur factor (the
    /// multipliers move with it), into `step`; the held terms updated.
    pub(super) fn correct(
        &mut self,
        newton: &mut Newton<NU, NR>,
        sys: &System<'_, NU, NR>,
        it: &Point<NU, NR>,
        dc: &Vx<NR>,
        step: &mut Point<NU, NR>,
        ineq: &[Ineq],
    ) {
        // The step for the new stage-0 term alone: its dynamics residual is −dc.
        self.zero_rhs();
        self.rhs.e[0] = -dc;
        newton.solve(sys, it, &self.rhs, step);
        let m = self.rows.len();
        self.mu.clear();
        for &j in &self.rows {
            let e = &ineq[j];
            let (k, c) = Self::at(e);
            self.mu.push(e.g * step.x[k][c]);
        }
        cholesky_solve(&self.schur, m, &mut self.mu);
        for r in 0..m {
            let j = self.rows[r];
            let e = &ineq[j];
            let (k, c) = Self::at(e);
            self.rhs.d_x[k][c] += e.g * self.mu[r];
            self.mu_of[j] += self.mu[r];
            self.terms[r].2 = e.g * self.mu_of[j];
        }
        newton.solve(sys, it, &self.rhs, step);
    }
}

/// In-place Cholesky of the symmetric positive definite `m × m` matrix `a` (row-major,
/// lower triangle used and overwritten with L); false if it is not positive definite.
fn cholesky(a: &mut [f64], m: usize) -> bool {
    for j in 0..m {
        let mut d = a[j * m + j];
        for k in 0..j {
            d -= a[j * m + k] * a[j * m + k];
        }
        if !(d > 1e-14 * (1.0 + a[j * m + j].abs())) {
            return false;
        }
        let d = d.sqrt();
        a[j * m + j] = d;
        for i in j + 1..m {
            let mut v = a[i * m + j];
            for k in 0..j {
                v -= a[i * m + k] * a[j * m + k];
            }
            a[i * m + j] = v / d;
        }
    }
    true
}

/// Solves `L Lᵀ x = b` in place with the factor of [`cholesky`].
fn cholesky_solve(l: &[f64], m: usize, b: &mut [f64]) {
    for i in 0..m {
        let mut v = b[i];
        for k in 0..i {
            v -= l[i * m + k] * b[k];
        }
        b[i] = v / l[i * m + i];
    }
    for i in (0..m).rev() {
        let mut v = b[i];
        for k in i + 1..m {
            v -= l[k * m + i] * b[k];
        }
        b[i] = v / l[i * m + i];
    }
}

#[cfg(test)]
mod tests {
    use super::{cholesky, cholesky_solve};

    /// Against a system solved by hand: A = [[4, 2, 0], [2, 5, 1], [0, 1, 3]], x = (1, −1, 2).
    #[test]
    fn the_dense_cholesky_solves_a_small_system() {
        let mut a = [4.0, 2.0, 0.0, 2.0, 5.0, 1.0, 0.0, 1.0, 3.0];
        let mut b = [4.0 - 2.0, 2.0 - 5.0 + 2.0, -1.0 + 6.0];
        assert!(cholesky(&mut a, 3));
        cholesky_solve(&a, 3, &mut b);
        for (x, want) in b.iter().zip([1.0, -1.0, 2.0]) {
            assert!((x - want).abs() < 1e-14, "{x} against {want}");
        }
        let mut singular = [1.0, 1.0, 1.0, 1.0];
        assert!(!cholesky(&mut singular, 2));
    }
}
