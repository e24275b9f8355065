//! The exact active-set step tried before the interior point (see the module docs).

use super::held_states::MAX_HELD;
use super::point::Norms;
use super::rows::{Ineq, Var};
use super::system::{Follows, System};
use super::{RiccatiBackend, Vx};

/// The guesses a solve makes by default (fewer once state rows are held:
/// [`RiccatiBackend::with_guess_attempts`]).
const ATTEMPTS: u32 = 16;

/// A correction made while no state row is held changes only the rows at least this
/// share of the largest change of their kind: violations (added), multipliers of the
/// wrong sign (dropped). Correcting every wrong row at once cycles where the active set
/// moved by many rows (docs/performance.md, "Damped corrections").
const DAMPING: f64 = 0.7;

/// The guesses a polish of the interior point's answer makes: the active set of an
/// answer within the interior point's tolerance is nearly always the exact answer's at
/// once; where none holds, the feedback solves again after the measurement.
const POLISH_ATTEMPTS: u32 = 2;

/// The active-set step's state.
pub(super) struct ActiveSet<const NU: usize> {
    /// Fixed inputs and their values: those the QP fixes (coinciding bounds, `fixed_qp`)
    /// and, during the active-set step, those guessed at a bound.
    pub(super) fixed: Vec<[Option<f64>; NU]>,
    pub(super) fixed_qp: Vec<[Option<f64>; NU]>,
    /// Of the guessed inputs, those held on a rate row (following the state).
    pub(super) follows: Vec<Follows<NU>>,
    /// Per input: the guessed rate row on it held by the input before (its own held
    /// constant by another row), if one is.
    pub(super) by_previous: Vec<[Option<usize>; NU]>,
    /// The guess per bound side (`ineq`'s order); the guesses to make, without and with
    /// held state rows.
    pub(super) guess: Vec<bool>,
    pub(super) attempts: u32,
    pub(super) attempts_held: u32,
    /// Whether the last solve was settled by the active-set step.
    pub(super) solved: bool,
    /// The warm start (flat layout), if one was given for this solve
    /// ([`RiccatiBackend::warm_value`]).
    pub(super) warm_z: Vec<f64>,
    /// The dual residual's scale when the last guess was accepted.
    pub(super) dual_scale: f64,
    /// The recursions `prepare` spent on a guess that held for the provisional stage 0
    /// (its factorisation kept for `feedback`), if one did.
    pub(super) prepared: Option<u32>,
    /// The recursions the guesses of this step's solve have spent so far (its
    /// preparations' and its own), counted against the iteration limit.
    pub(super) spent: u32,
}

impl<const NU: usize> ActiveSet<NU> {
    /// For `n` stages, up to `m_max` bound sides and a flat layout of `flat_n` columns;
    /// `augmented` (rate rows) allows more guesses once state rows are held.
    pub(super) fn new(n: usize, m_max: usize, flat_n: usize, augmented: bool) -> Self {
        Self {
            fixed: vec![[None; NU]; n],
            fixed_qp: vec![[None; NU]; n],
            follows: vec![[None; NU]; n],
            by_previous: vec![[None; NU]; n],
            guess: Vec::with_capacity(m_max),
            attempts: ATTEMPTS,
            attempts_held: if augmented { 8 } else { 3 },
            solved: false,
            warm_z: Vec::with_capacity(flat_n),
            dual_scale: 0.0,
            prepared: None,
            spent: 0,
        }
    }
}

impl<const NX: usize, const NU: usize, const NR: usize> RiccatiBackend<NX, NU, NR> {
    /// The exact active-set step of the module docs. Returns the number of recursions
    /// spent if a guess passed every KKT check (the iterate set; the bounds' slacks and
    /// multipliers are left to [`Self::settle_bounds`], which an answer needs and a
    /// preparation, whose feedback moves the iterate, does not), or `None` to hand over
    /// to the interior point.
    #[inline(always)]
    pub(super) fn active_set_step(&mut self, tol: f64, scale: f64) -> Option<u32> {
        let attempts = match self.step_budget {
            Some(_) => self.active.attempts.min(1),
            None => self.active.attempts,
        };
        if attempts == 0 {
            return None;
        }
        self.active.guess.clear();
        self.held.reset_modes(self.ineq.len());
        for (j, e) in self.ineq.iter().enumerate() {
            // The rows the warm start sits on (a rate row's second variable, x̃_k[NX + i],
            // is u_{k−1},i), and a soft state row past its bound, held over it.
            let on = self.warm && {
                let mut lhs = e.g * self.warm_value(e.var);
                if e.g2 != 0.0 {
                    lhs += e.g2 * self.warm_value(e.var2);
                }
                let (r, near) = (lhs - e.h, 1e-6 * (1.0 + e.h.abs()));
                let over = e.soft.is_some_and(|s| s.quadratic > 0.0) && r > near;
                self.held.over[j] = over;
                r.abs() <= near || over
            };
            self.active.guess.push(on);
        }
        self.settle_guess(tol, scale, attempts)
    }

    /// The interior point's answer polished: the sides it holds (multiplier above slack;
    /// a soft side over its bound where its slack σ exceeds σ ≥ 0's multiplier) taken
    /// as the guess and settled exactly, with up to [`POLISH_ATTEMPTS`] guesses.
    /// Returns the guesses spent if one held.
    pub(super) fn polish(&mut self, tol: f64, scale: f64) -> Option<u32> {
        self.active.guess.clear();
        self.held.reset_modes(self.ineq.len());
        for (j, e) in self.ineq.iter().enumerate() {
            let over = e.soft.is_some_and(|s| s.quadratic > 0.0) && self.it.t[j] > self.it.nu[j];
            self.held.over[j] = over;
            self.active
                .guess
                .push(self.it.lam[j] > self.it.s[j] || over);
        }
        self.settle_guess(tol, scale, POLISH_ATTEMPTS)
    }

    /// The guess in `active.guess` settled: held, solved exactly, judged and corrected,
    /// up to `attempts` times.
    #[inline(always)]
    fn settle_guess(&mut self, tol: f64, scale: f64, attempts: u32) -> Option<u32> {
        let n = self.n;
        // The bounds are not in the Newton system (`&[]`): the guessed ones hold inputs
        // (or, state rows, their multipliers), and the rest are checked after.
        let ineq = std::mem::take(&mut self.ineq);
        let mut accepted = None;
        for attempt in 1..=attempts {
            // The last guess held state rows: past the backend's count, the interior
            // point is the cheaper way on.
            if attempt > self.active.attempts_held && !self.held.rows.is_empty() {
                break;
            }
            self.hold_guess(&ineq);
            // One Newton step from a point with the fixed values and the dynamics
            // satisfied solves the equality-constrained problem exactly.
            for k in 0..n {
                self.it.u[k] = Vx::from_fn(|i, _| self.active.fixed[k][i].unwrap_or(0.0));
            }
            let sys = System::of(&self.data, &[], &self.active.fixed, &self.shape)
                .following(&self.active.follows);
            sys.roll_out_with_residuals(&mut self.it, &mut self.rhs);
            self.active.spent += 1;
            self.times.guesses += 1;
            if self.newton.factor(&sys, &self.it).is_err() {
                break;
            }
            self.newton.solve(&sys, &self.it, &self.rhs, &mut self.step);
            let held = &mut self.held;
            if !held.hold(
                &mut self.newton,
                &sys,
                &self.it,
                &mut self.rhs,
                &mut self.step,
                &ineq,
            ) {
                break;
            }
            // The exact step (length 1) on the stage variables; the bounds are set after.
            self.it.add_scaled(1.0, &self.step, 0);
            let damping = if self.held.rows.is_empty() {
                DAMPING
            } else {
                0.0
            };
            match self.judge_guess(&ineq, tol, scale, damping) {
                Verdict::Holds => {
                    accepted = Some(attempt);
                    break;
                }
                Verdict::Changed => {}
                Verdict::Hopeless => break,
            }
        }
        self.ineq = ineq;
        accepted
    }

    /// The guessed rows held by the inputs they fix: bounds on one input first (constant
    /// values); then rate rows past stage 0 whose input is held constant, from the last
    /// stage back, by the input before it (`u_{k−1},i = (h − g u_k,i)/g₂`, constant too:
    /// a rate row and a thrust bound active on one input, or a run of rate rows from
    /// one); then the other rate rows by their own input, which follows the state
    /// (`u_k,i = h/g − (g₂/g) x̃_k[c]`). One row per input: a row left without one is
    /// dropped from the guess and checked like any other.
    #[inline(always)]
    fn hold_guess(&mut self, ineq: &[Ineq]) {
        let nx = NR - NU;
        self.active.fixed.copy_from_slice(&self.active.fixed_qp);
        self.active.follows.fill([None; NU]);
        self.active.by_previous.fill([None; NU]);
        for (e, on) in ineq.iter().zip(self.active.guess.iter_mut()) {
            if let (Var::U(k, i), true) = (e.var, *on) {
                if e.g2 != 0.0 {
                    continue;
                }
                match self.active.fixed[k][i] {
                    Some(_) => *on = false,
                    None => self.active.fixed[k][i] = Some(e.h / e.g),
                }
            }
        }
        self.held.clear(ineq.len());
        // Under a step budget a guess counts as one recursion, and a held state row costs
        // a back-substitution more: none are held there (the interior point's, as the
        // budget's cost figures assume).
        let most = if self.step_budget.is_some() {
            0
        } else {
            MAX_HELD
        };
        for (j, e) in ineq.iter().enumerate() {
            if let (Var::X(..), true) = (e.var, self.active.guess[j]) {
                if self.held.rows.len() < most {
                    self.held.rows.push(j);
                } else {
                    self.active.guess[j] = false;
                }
            }
        }
        let rate = |e: &Ineq| match (e.var, e.var2) {
            (Var::U(k, i), Var::X(_, c)) if e.g2 != 0.0 => Some((k, i, c)),
            _ => None,
        };
        for (j, e) in ineq.iter().enumerate().rev() {
            let (Some((k, i, c)), true) = (rate(e), self.active.guess[j]) else {
                continue;
            };
            if let (Some(v), None) = (self.active.fixed[k][i], self.active.fixed[k - 1][c - nx]) {
                self.active.fixed[k - 1][c - nx] = Some((e.h - e.g * v) / e.g2);
                self.active.by_previous[k][i] = Some(j);
            }
        }
        for (j, e) in ineq.iter().enumerate() {
            let (Some((k, i, c)), true) = (rate(e), self.active.guess[j]) else {
                continue;
            };
            if self.active.by_previous[k][i] == Some(j) {
                continue;
            }
            if self.active.fixed[k][i].is_none() {
                self.active.fixed[k][i] = Some(e.h / e.g);
                self.active.follows[k][i] = Some((c, -e.g2 / e.g));
            } else {
                self.active.guess[j] = false;
            }
        }
    }

    /// A guessed row's multiplier: what the stationarity of the input holding it leaves
    /// for it to balance, after the share of a rate row that input also carries (one held
    /// by the input before: [`Self::earlier_share`]).
    #[inline(always)]
    fn guessed_multiplier(&self, ineq: &[Ineq], j: usize) -> f64 {
        let e = &ineq[j];
        let Var::U(k, i) = e.var else { return 0.0 };
        if self.active.by_previous[k][i] == Some(j) {
            -(self.input_stationarity(k - 1, i) + self.earlier_share(ineq, k - 1, i)) / e.g2
        } else {
            -(self.input_stationarity(k, i) + self.earlier_share(ineq, k, i)) / e.g
        }
    }

    /// `g λ` of the rate row on u_k,i held by u_{k−1},i, if there is one: what it adds to
    /// u_k,i's stationarity (a run of such rows back from a bound: each one's multiplier
    /// is what the input it holds leaves after the next one's share).
    fn earlier_share(&self, ineq: &[Ineq], k: usize, i: usize) -> f64 {
        match self.active.by_previous[k][i] {
            Some(r) => {
                let row = &ineq[r];
                let lam = -(self.input_stationarity(k - 1, i) + self.earlier_share(ineq, k - 1, i))
                    / row.g2;
                row.g * lam
            }
            None => 0.0,
        }
    }

    /// After an accepted guess and a change `dc` of stage 0's affine term only (the
    /// real-time feedback): the exact solution for the new term from the factorisation
    /// already done. The guess's problem is an equality-constrained LQ problem, so the
    /// change of its solution is linear in `dc` and takes only the stage-0 gain and a
    /// forward pass of the closed loop (every other stage's right-hand side is zero), and
    /// the multipliers' change a backward pass of the states' stationarity. True if the
    /// new point passes the bound and sign checks the guess passed.
    #[inline(always)]
    pub(super) fn correct_for_initial_state(&mut self, dc: &Vx<NR>, tol: f64, scale: f64) -> bool {
        if self.held.rows.is_empty() {
            self.step_for_initial_state(dc);
        } else {
            // Held state rows' multipliers move with the measurement: two
            // back-substitutions and the kept Schur factor.
            let sys = System::of(&self.data, &[], &self.active.fixed, &self.shape)
                .following(&self.active.follows);
            let ineq = std::mem::take(&mut self.ineq);
            self.held
                .correct(&mut self.newton, &sys, &self.it, dc, &mut self.step, &ineq);
            self.ineq = ineq;
        }
        self.it.add_scaled(1.0, &self.step, 0);
        let ineq = std::mem::take(&mut self.ineq);
        // The dual scale the guess was judged with stands: the data but b_0 are unchanged.
        let holds =
            self.judge_bounds(&ineq, tol, scale, self.active.dual_scale, 0.0) == Verdict::Holds;
        self.ineq = ineq;
        if holds {
            self.settle_bounds();
        }
        holds
    }

    /// The step of [`Self::correct_for_initial_state`] without held state rows, into
    /// `self.step`: the stage-0 gain, a forward pass, the multipliers' backward pass.
    #[inline(always)]
    fn step_for_initial_state(&mut self, dc: &Vx<NR>) {
        let n = self.n;
        // Stage 0: Δu_0 = −H_0⁻¹ B_0ᵀ P_1 Δc (fixed inputs do not move); Δx_0 = 0.
        let sys = System::of(&self.data, &[], &self.active.fixed, &self.shape)
            .following(&self.active.follows);
        let mut hu_rhs = self.data.b[0].tr_mul(&(self.newton.fact.p[1] * dc));
        for i in 0..NU {
            if self.active.fixed[0][i].is_some() {
                hu_rhs[i] = 0.0;
            }
        }
        let mut du = -hu_rhs;
        self.newton.fact.hchol[0].solve(&mut du);
        self.step.u[0] = du;
        self.step.x[1] = self.data.b[0] * du + dc;
        for k in 1..n {
            self.step.u[k] = self.newton.fact.k[k] * self.step.x[k];
            self.step.x[k + 1] = self.data.a[k] * self.step.x[k] + self.data.b[k] * self.step.u[k];
        }
        // Δy_{k−1} = A_kᵀ Δy_k − Q_k Δx_k (− S_kᵀ Δu_k, − the held rate rows'), as in
        // the Newton step.
        for k in (1..=n).rev() {
            let mut v = -self.data.q_mul(k, &self.step.x[k]);
            if k < n {
                v += self.data.a[k].tr_mul(&self.step.y[k]);
                if self.shape.has_cross {
                    v -= self.data.s[k].tr_mul(&self.step.u[k]);
                }
                sys.held_rows_change(k, &self.step, &mut v);
            }
            self.step.y[k - 1] = v;
        }
    }

    /// Whether the iterate, the exact solution for the fixed inputs, satisfies every KKT
    /// condition; corrects the guess where it does not (violated bounds added, wrongly
    /// signed ones dropped).
    #[inline(always)]
    fn judge_guess(&mut self, ineq: &[Ineq], tol: f64, scale: f64, damping: f64) -> Verdict {
        let Norms {
            dual: rd,
            equality: re,
            dual_scale,
            ..
        } = System::of(&self.data, &[], &self.active.fixed, &self.shape)
            .following(&self.active.follows)
            .holding(&self.held.terms)
            .residuals(&self.it, &mut self.rhs);
        if !(rd <= tol * (1.0 + dual_scale) && re <= tol * scale) {
            return Verdict::Hopeless;
        }
        self.active.dual_scale = dual_scale;
        self.judge_bounds(ineq, tol, scale, dual_scale, damping)
    }

    /// The bound and multiplier-sign part of [`Self::judge_guess`], for an iterate whose
    /// stationarity and dynamics hold.
    #[inline(always)]
    fn judge_bounds(
        &mut self,
        ineq: &[Ineq],
        tol: f64,
        scale: f64,
        dual_scale: f64,
        damping: f64,
    ) -> Verdict {
        let (mut changed, mut hopeless) = (false, false);
        // Damped ([`DAMPING`]): a row is added or dropped only if its violation, or its
        // multiplier's wrong sign, is at least `damping` of the largest one (the largest
        // always is, so a guess that is wrong always changes).
        let (mut most_over, mut most_wrong) = (0.0f64, 0.0f64);
        if damping > 0.0 {
            for (j, e) in ineq.iter().enumerate() {
                match (e.var, self.active.guess[j]) {
                    (Var::U(..), true) => {
                        most_wrong = most_wrong.max(-self.guessed_multiplier(ineq, j));
                    }
                    (Var::X(..), true) => most_wrong = most_wrong.max(-self.held.mu_of[j]),
                    (_, false) => most_over = most_over.max(e.lhs(&self.it.u, &self.it.x) - e.h),
                }
            }
        }
        for (j, e) in ineq.iter().enumerate() {
            let r = e.lhs(&self.it.u, &self.it.x) - e.h;
            let violated = r > tol * scale && r >= damping * most_over;
            match (e.var, self.active.guess[j]) {
                // Input and rate rows are held by an input ([`Self::hold_guess`]),
                // state rows by their multipliers (`held_states`).
                (Var::U(..), true) => {
                    // A guessed row holds with equality by construction; anything
                    // else is a conflict no guess can mend.
                    hopeless |= (e.lhs(&self.it.u, &self.it.x) - e.h).abs() > tol * scale;
                    let lam = self.guessed_multiplier(ineq, j);
                    if lam < -tol * (1.0 + dual_scale) && -lam >= damping * most_wrong {
                        self.active.guess[j] = false;
                        changed = true;
                    }
                }
                (Var::U(k, i), false) if violated => {
                    // A bound on an input the QP fixes cannot hold (a rate row there
                    // can, by the input before it); one another row holds takes its
                    // turn in the next guess ([`Self::hold_guess`]).
                    hopeless |= e.g2 == 0.0 && self.active.fixed_qp[k][i].is_some();
                    self.active.guess[j] = true;
                    changed = true;
                }
                (Var::X(..), true) => {
                    // Held by its multiplier: on its bound (or, over it, at its slack)
                    // by construction, the multiplier's sign right; a soft row's
                    // multiplier above its price goes over its bound, and one over it
                    // whose slack would be negative comes back onto it.
                    let mu = self.held.mu_of[j];
                    let dual_tol = tol * (1.0 + dual_scale);
                    let sigma = self.held.slack(j, e);
                    hopeless |= (e.lhs(&self.it.u, &self.it.x) - e.h - sigma).abs() > tol * scale;
                    match (e.soft, self.held.over[j]) {
                        (_, false) if mu < -dual_tol && -mu >= damping * most_wrong => {
                            self.active.guess[j] = false;
                            changed = true;
                        }
                        (Some(soft), false) if mu > soft.linear + dual_tol => {
                            // Over its bound needs a priced slack (ρ₂ > 0); an L1 price
                            // alone leaves σ undetermined here: the interior point's.
                            hopeless |= !(soft.quadratic > 0.0);
                            self.held.over[j] = true;
                            changed = true;
                        }
                        (_, true) if sigma < -tol * scale => {
                            self.held.over[j] = false;
                            changed = true;
                        }
                        _ => {}
                    }
                }
                (Var::X(..), false) if violated => {
                    self.active.guess[j] = true;
                    changed = true;
                }
                _ => {}
            }
        }
        match (hopeless, changed) {
            (true, _) => Verdict::Hopeless,
            (false, true) => Verdict::Changed,
            (false, false) => Verdict::Holds,
        }
    }

    /// Slacks and multipliers of the bounds for an accepted guess, for its answer.
    /// Every soft side's slack is zero (the guess holds only where no state bound is
    /// violated), so `σ ≥ 0` is active with ν = ρ₁ − λ (σ's stationarity; λ ≤ ρ₁ is
    /// checked, and 0 but on a held row).
    #[inline(always)]
    pub(super) fn settle_bounds(&mut self) {
        self.it.reset_bounds(self.ineq.len());
        for (j, e) in self.ineq.iter().enumerate() {
            let sigma = if self.active.guess[j] {
                self.held.slack(j, e)
            } else {
                0.0
            };
            self.it.s[j] = (e.h - e.lhs(&self.it.u, &self.it.x) + sigma.max(0.0)).max(0.0);
            self.it.lam[j] = match (e.var, self.active.guess[j]) {
                (Var::U(..), true) => self.guessed_multiplier(&self.ineq, j).max(0.0),
                (Var::X(..), true) => self.held.mu_of[j].max(0.0),
                _ => 0.0,
            };
            if let Some(soft) = e.soft {
                let over = self.active.guess[j] && self.held.over[j];
                let sigma = if over {
                    self.held.slack(j, e).max(0.0)
                } else {
                    0.0
                };
                (self.it.sig[j], self.it.t[j]) = (sigma, sigma);
                self.it.nu[j] = if over {
                    0.0
                } else {
                    (soft.linear - self.it.lam[j]).max(0.0)
                };
            }
        }
    }
}

/// What the KKT checks say of a guess.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Verdict {
    /// Every condition holds: the guess is the active set.
    Holds,
    /// Some bound was added or dropped: try again.
    Changed,
    /// No guess can mend it (a conflict with what the QP fixes, a soft row over its
    /// bound at an L1 price alone, a singular system).
    Hopeless,
}
