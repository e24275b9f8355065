//! The last solution as an absolute plan: what the next step linearises along, warm-starts
//! from, and falls back to.

use hexa_model::{State, Thrusts, NU, NX};

use super::MpcQp;
use crate::controller::{state_error, Fallback};
use crate::flatness::RefPoint;
use crate::lqr::LqrController;

/// The last solution, absolute, aligned with the current step after the shift at the
/// start of a step: `x[k]` ≈ state at stage k, `u[k]` thrust at stage k.
pub(super) struct Plan<const ROTORS: usize = NU> {
    pub(super) x: Vec<State>,
    pub(super) u: Vec<Thrusts<ROTORS>>,
    /// Steps since the plan was computed; the plan is usable while this is < N
    /// (`usize::MAX`: there has been none).
    age: usize,
}

impl<const ROTORS: usize> Plan<ROTORS> {
    /// No plan yet, over `n` stages, hovering at `hover`.
    pub(super) fn new(n: usize, hover: Thrusts<ROTORS>) -> Self {
        Self {
            x: vec![State::zeros(); n + 1],
            u: vec![hover; n],
            age: usize::MAX,
        }
    }

    /// Whether some stage of it is still ahead.
    pub(super) fn usable(&self) -> bool {
        self.age < self.u.len()
    }

    /// Shifts the plan by one step: stage k now holds what was stage k + 1.
    pub(super) fn shift(&mut self) {
        if self.age == usize::MAX {
            return;
        }
        let n = self.u.len();
        self.x.rotate_left(1);
        self.x[n] = self.x[n - 1];
        self.u.rotate_left(1);
        self.u[n - 1] = self.u[n.saturating_sub(2)];
        self.age = self.age.saturating_add(1);
    }

    /// Takes a QP solution `z` (deviations from `refs`, stage 0 from `dx0`) as the plan;
    /// refuses (returns false, the plan then half-written and to be discarded by the
    /// caller's fallback) a solution with a non-finite entry.
    pub(super) fn store(&mut self, refs: &[RefPoint<ROTORS>], dx0: &State, z: &[f64]) -> bool {
        if z.iter().any(|v| !v.is_finite()) {
            return false;
        }
        self.x[0] = refs[0].x + dx0;
        for k in 0..self.u.len() {
            let (u, x) = (MpcQp::<ROTORS>::u_col(k), MpcQp::<ROTORS>::x_col(k + 1));
            self.u[k] = refs[k].thrusts + Thrusts::<ROTORS>::from_fn(|i, _| z[u + i]);
            self.x[k + 1] = refs[k + 1].x + State::from_fn(|i, _| z[x + i]);
        }
        true
    }

    /// Takes an iterate `z` of `qp` stopped before convergence as the plan: its inputs
    /// moved, stage by stage, into the box their thrust and rate bounds leave (an
    /// interior point's iterates need not satisfy them yet), and the states those inputs
    /// give through the QP's dynamics (the iterate's own need not satisfy them either).
    /// What the next step linearises along and starts from is then a trajectory of the
    /// model, not a half-converged point. False (the plan then to be discarded) if `z`
    /// has a non-finite entry.
    pub(super) fn store_within_bounds(
        &mut self,
        qp: &MpcQp<ROTORS>,
        refs: &[RefPoint<ROTORS>],
        dx0: &State,
        z: &[f64],
    ) -> bool {
        if z.iter().any(|v| !v.is_finite()) {
            return false;
        }
        self.x[0] = refs[0].x + dx0;
        let (mut du, mut dx) = (Thrusts::<ROTORS>::zeros(), State::zeros());
        for k in 0..self.u.len() {
            let st = &qp.inputs[k];
            for i in 0..ROTORS {
                let (lo, hi) = qp.input_box(k, i, du[i]);
                // `max` then `min`: an empty box keeps its upper side.
                du[i] = z[MpcQp::<ROTORS>::u_col(k) + i].max(lo).min(hi);
                if k > 0 {
                    du[i] = onto_near_bound(du[i], st.u_lo[i], st.u_hi[i], lo, hi);
                }
            }
            // x_1 = B_0 u_0 + b_0 (b_0 holds A_0 x_0); A_k is read from stage 1.
            dx = if k == 0 {
                st.b * du + st.c
            } else {
                st.a * dx + st.b * du + st.c
            };
            self.u[k] = refs[k].thrusts + du;
            self.x[k + 1] = refs[k + 1].x + dx;
        }
        true
    }

    /// The plan was just solved for and flown.
    pub(super) fn flown(&mut self) {
        self.age = 0;
    }

    /// The plan in QP (deviation) coordinates about `refs`, for warm-starting.
    pub(super) fn warm_start(&self, refs: &[RefPoint<ROTORS>], warm: &mut [f64]) {
        for k in 0..self.u.len() {
            let (u, x) = (MpcQp::<ROTORS>::u_col(k), MpcQp::<ROTORS>::x_col(k + 1));
            for i in 0..ROTORS {
                warm[u + i] = self.u[k][i] - refs[k].thrusts[i];
            }
            let dx = state_error(&self.x[k + 1], &refs[k + 1].x);
            for i in 0..NX {
                warm[x + i] = dx[i];
            }
        }
    }

    /// What flies when the QP gives no answer: the plan's next thrust while it lasts,
    /// else the hover LQR `k` about `r` at `x`.
    pub(super) fn fallback(
        &self,
        k: &nalgebra::SMatrix<f64, ROTORS, NX>,
        x: &State,
        r: &RefPoint<ROTORS>,
    ) -> (Thrusts<ROTORS>, Fallback) {
        if self.usable() {
            (self.u[0], Fallback::ShiftedPlan)
        } else {
            (LqrController::law(k, x, &r.x, &r.thrusts), Fallback::Lqr)
        }
    }
}

/// How near (relative to the bound's size) a stopped iterate's input must be to its
/// thrust bound to be put on it.
const NEAR_BOUND: f64 = 1e-2;

/// `u` put on the thrust bound `u_lo` or `u_hi` it is within [`NEAR_BOUND`] of, if that
/// lies in the box `[lo, hi]` it must stay in. An interior point stopped early holds the
/// inputs it is driving onto a bound just inside it; on the bound, the next step's
/// active-set guess (the warm start's inputs that sit on a bound) starts from the set the
/// iterate was approaching instead of discovering it a stage per attempt. Not applied to
/// the flown stage (the next step's warm start starts one stage later).
fn onto_near_bound(u: f64, u_lo: f64, u_hi: f64, lo: f64, hi: f64) -> f64 {
    let near = |b: f64| (u - b).abs() <= NEAR_BOUND * (1.0 + b.abs()) && (lo..=hi).contains(&b);
    if near(u_hi) {
        u_hi
    } else if near(u_lo) {
        u_lo
    } else {
        u
    }
}

#[cfg(test)]
mod tests {
    use super::onto_near_bound;

    /// Put on a thrust bound within 1e-2 × (1 + |bound|) of it, never out of the box the
    /// rate bound leaves, and left alone elsewhere.
    #[test]
    fn a_stopped_input_is_put_on_the_bound_it_is_near() {
        let (lo, hi) = (-4.0, 6.0);
        // 1e-2 × (1 + 6) = 0.07 from the upper bound, 0.05 from the lower.
        assert_eq!(onto_near_bound(5.94, lo, hi, lo, hi), hi);
        assert_eq!(onto_near_bound(5.92, lo, hi, lo, hi), 5.92);
        assert_eq!(onto_near_bound(-3.96, lo, hi, lo, hi), lo);
        assert_eq!(onto_near_bound(-3.94, lo, hi, lo, hi), -3.94);
        assert_eq!(onto_near_bound(1.0, lo, hi, lo, hi), 1.0);
        // A rate bound leaves [5.0, 5.95]: the thrust bound is out of reach.
        assert_eq!(onto_near_bound(5.94, lo, hi, 5.0, 5.95), 5.94);
    }
}
