//! A structure-exploiting QP backend for optimal-control problems: a primal-dual
//! interior-point method (Mehrotra predictor-corrector) whose Newton systems are solved by
//! a Riccati recursion over the stages, on fixed-size matrices.
//!
//! It reads an [`OcpQp`] directly, stage by stage (no flat matrices), and reports its
//! answer in the flat layout of [`crate::ocp`]. A cross cost S_k enters the recursion
//! where the input–state coupling of the stage Hessian does.
//!
//! A variable whose bounds coincide (a failed rotor) is fixed at that value and taken out
//! of the Newton systems, rather than squeezed between two barriers.
//!
//! The third type parameter `NR` is the state size the recursion runs on: `NX`, or
//! `NX + NU` for rate rows, which couple consecutive stages: the state is then
//! augmented with the last input, `x̃_k = [x_k; u_{k−1}]` (dynamics `x̃_{k+1} = [A_k x_k +
//! B_k u_k + b_k; u_k]`), which makes each rate row a bound on stage k alone whose barrier
//! couples `u_k` with `x̃_k`. A problem with rate rows is refused by `NR = NX`.
//!
//! Before the interior point runs, an exact active-set step is tried: guess which input
//! and rate rows are active (those the warm start sits on; none without one), hold each
//! by an input (a bound fixes its input at the bound; a rate row past stage 0 makes its
//! input follow the state, `u_k,i = u_{k−1},i ± d`, a change of variables the recursion
//! takes at no extra cost, or, where a bound already holds its input, fixes the input
//! before), solve the remaining equality-constrained LQ problem with one Riccati
//! recursion, and accept it only if it satisfies every KKT condition (all bounds hold,
//! every held row's multiplier has the right sign). Otherwise the guess is corrected
//! (violated rows added, wrongly signed ones dropped; damped without held state rows)
//! a few times, then the interior point solves from the warm start (in the real-time
//! split, before the measurement, its answer then polished: the active set it identifies
//! settled exactly, for the feedback to correct). In MPC the active
//! set changes rarely, so most steps cost one recursion instead of five or more. State
//! rows (those the warm start sits on, or a soft one past) are held by their multipliers
//! through their Schur complement in the guess's Newton system (`held_states`); a soft
//! one whose multiplier exceeds its price is held over its bound, its slack priced.
//!
//! A soft bound's side keeps its slack σ ≥ 0 and the price `ρ₁ σ + ½ ρ₂ σ²` inside the
//! stage: each iteration eliminates σ with the side's own slack and multiplier, so the
//! side enters the recursion as a hard one does, a barrier weight on its state's diagonal
//! (`W (ρ₂ + V) / (ρ₂ + W + V)`, W and V the weights of the side and of σ ≥ 0) and a term
//! of the gradient: the cost per iteration stays linear in N. The active-set step holds a
//! soft side on its bound (σ = 0, multiplier at most ρ₁) or over it (`σ = (λ − ρ₁)/ρ₂`,
//! with ρ₂ > 0).
//!
//! Each iteration eliminates slacks and multipliers, leaving an equality-constrained LQ
//! problem with the barrier Hessian on the diagonal; the Riccati factorisation is done once
//! per iteration and its back-substitution twice (predictor and corrector). Cost per
//! iteration is linear in N. Convergence: primal, dual and complementarity residuals below
//! the tolerance (∞-norms, relative to 1 + the data's norms); "solved" is only ever
//! reported on those measured residuals.
//!
//! # Layout
//!
//! - `rows`: the inequality rows (which stage variable a bound acts on, each side);
//! - `data`: the problem's stages at the recursion's state size, read from an [`OcpQp`];
//! - `point`: a primal-dual point (its update, its longest step inside the bounds), the
//!   KKT residuals and their norms;
//! - `kernels`: the fixed-size dense kernels and the AVX2 dispatch;
//! - `system`: what a Newton system is formed from (borrowed), its residuals and
//!   roll-out;
//! - `newton`: its solver (the factorisation, the step, a refinement), given the point
//!   and right-hand side it works on;
//! - `held_states`: the active-set step's state rows, through their Schur complement;
//! - `active_set`, `interior`: the two ways a solve ends, the solver's algorithm over the
//!   pieces above;
//! - `answer`: the answer in the flat layout;
//! - this module: [`RiccatiBackend`], its set-up and its [`OcpBackend`] face.

mod active_set;
mod answer;
mod data;
mod held_states;
mod interior;
mod kernels;
mod newton;
mod point;
mod rows;
mod system;

use std::time::Instant;

use nalgebra::{SMatrix, SVector};

use crate::csc::CscPattern;
use crate::ocp::{
    us_since, BackendReport, OcpBackend, OcpPattern, OcpQp, RiccatiReport, SolvePath,
};
use crate::{QpError, QpResult, QpSettings, QpStatus};

use active_set::ActiveSet;
use data::StageData;
use held_states::HeldStates;
use interior::InteriorWork;
use kernels::{structure, with_avx2, PatternOffsets};
use newton::Newton;
use point::{Point, Residuals};
use rows::{Bounds, Ineq, Row, Var};

const NAME: &str = "riccati";

fn update_error(what: String) -> QpError {
    QpError::Update {
        backend: NAME,
        what,
    }
}

type Mx<const R: usize, const C: usize> = SMatrix<f64, R, C>;
type Vx<const R: usize> = SVector<f64, R>;

/// The Riccati-structured interior-point backend.
pub struct RiccatiBackend<const NX: usize, const NU: usize, const NR: usize = NX> {
    n: usize,
    settings: QpSettings,
    /// The structure set up, fixed for the backend's life.
    shape: Shape,
    data: StageData<NU, NR>,
    /// Each finite side of each bound row, with its current values.
    ineq: Vec<Ineq>,
    /// The active-set step's guess and what it keeps between the two phases.
    active: ActiveSet<NU>,
    /// The current iterate and the Newton step.
    it: Point<NU, NR>,
    step: Point<NU, NR>,
    /// The Newton system's right-hand side (the residuals at the iterate).
    rhs: Residuals<NU, NR>,
    /// What the interior point keeps across its iterations.
    ip: InteriorWork<NU, NR>,
    /// The Newton system's factorisation and the solver's storage for it.
    newton: Newton<NU, NR>,
    /// The state rows the active-set step holds, and what holding them keeps.
    held: HeldStates<NU, NR>,
    /// The answer in the flat layout.
    out: FlatAnswer,
    /// Whether a warm start was given for this solve.
    warm: bool,
    /// Recursions per step's solve, if bounded ([`Self::with_step_budget`]).
    step_budget: Option<u32>,
    times: RiccatiReport,
}

/// The structure a backend is set up for.
struct Shape {
    /// Variables per stage, NX + NU.
    nstage: usize,
    /// The pattern set up, checked against every update.
    pattern: OcpPattern,
    /// The structural non-zeros of A_k and B_k at the recursion's state size, column by
    /// column: what the factorisation multiplies by.
    a_nz: CscPattern,
    b_nz: CscPattern,
    /// Where `update` reads and writes each entry of the pattern: offsets into the
    /// column-major values of the QP's matrices and of the recursion's (a symmetric
    /// cost's entry twice, for both triangles).
    copy: PatternOffsets,
    /// Whether the stage costs have cross terms S_k (the arithmetic skips them otherwise).
    has_cross: bool,
    /// Per flat bound row.
    rows: Vec<Row>,
    /// Rows whose coinciding bounds fix their input (not in `ineq`).
    fixing: Vec<bool>,
    /// Slack prices (ρ₁, ρ₂) of x_k's bounded state j at `k · |J| + j` (soft ones).
    slack_prices: Vec<(f64, f64)>,
}

/// How a solve ended: what its [`QpResult`] reports.
#[derive(Debug, Clone, Copy)]
struct Ending {
    status: QpStatus,
    iterations: u32,
    /// Stopped by the iteration limit (see [`QpResult::limit_reached`]).
    limit_reached: bool,
}

impl Ending {
    /// An ending before any limit.
    fn of(status: QpStatus, iterations: u32) -> Self {
        Self {
            status,
            iterations,
            limit_reached: false,
        }
    }
}

/// The answer in the flat layout of [`crate::ocp`].
struct FlatAnswer {
    z: Vec<f64>,
    y_eq: Vec<f64>,
    y_in: Vec<f64>,
}

impl<const NX: usize, const NU: usize, const NR: usize> RiccatiBackend<NX, NU, NR> {
    /// Sets up for problems of `ocp`'s structure and takes its values.
    ///
    /// # Errors
    /// [`QpError::Unsupported`] for rate rows with `NR = NX`, a stage cost coupling a state
    /// with an input, or an `NR` other than `NX` and `NX + NU`; [`QpError::Settings`].
    pub fn new(ocp: &OcpQp<NX, NU>, settings: &QpSettings) -> Result<Self, QpError> {
        settings.validate()?;
        let pattern = ocp.pattern().clone();
        let n = pattern.horizon;
        let nstage = NX + NU;
        let bad = |what: String| {
            Err(QpError::Unsupported {
                backend: NAME,
                what,
            })
        };
        let augmented = NR == NX + NU;
        if NR != NX && !augmented {
            return bad(format!(
                "internal state size {NR} is neither {NX} nor {}",
                NX + NU
            ));
        }
        if pattern.rate && !augmented {
            return bad(
                "a rate bound couples an input across stages: it needs the augmented backend RiccatiBackend<NX, NU, {NX + NU}>".into(),
            );
        }
        let mut rows = Vec::new();
        for k in 0..n {
            for i in 0..NU {
                rows.push(Row {
                    var: Var::U(k, i),
                    second: None,
                    bounds: Bounds::Input(k, i),
                    soft: None,
                });
            }
        }
        for k in 1..=n {
            for (j, &state) in pattern.bounded_states.iter().enumerate() {
                rows.push(Row {
                    var: Var::X(k, state),
                    second: None,
                    bounds: Bounds::State(k, j),
                    soft: ocp.soft_index(k, j),
                });
            }
        }
        if pattern.rate {
            for k in 0..n {
                for i in 0..NU {
                    // k ≥ 1: u_k,i − u_{k−1},i, with u_{k−1} the augmented part of x̃_k.
                    rows.push(Row {
                        var: Var::U(k, i),
                        second: (k > 0).then_some(Var::X(k, NX + i)),
                        bounds: Bounds::Rate(k, i),
                        soft: None,
                    });
                }
            }
        }
        let flat_n = ocp.flat_vars();
        let flat_eq = n * NX;
        let m_rows = ocp.slack_row() + 2 * ocp.soft_bounds();
        let m_max = 2 * rows.len();
        let nb = pattern.bounded_states.len();
        let q_diagonal = pattern.q.iter().all(|&(i, j)| i == j);
        Self {
            n,
            settings: *settings,
            shape: Shape {
                nstage,
                has_cross: !pattern.s.is_empty(),
                a_nz: structure(NR, NR, pattern.a.iter().copied()),
                b_nz: structure(
                    NR,
                    NU,
                    // The augmented state's copy of the inputs (`with_augmentation`).
                    pattern
                        .b
                        .iter()
                        .copied()
                        .chain((0..NR - NX).map(|i| (NX + i, i))),
                ),
                copy: PatternOffsets::new::<NX, NU, NR>(&pattern),
                pattern,
                fixing: vec![false; rows.len()],
                slack_prices: vec![(0.0, 0.0); (n + 1) * nb],
                rows,
            },
            data: StageData::new(n, q_diagonal),
            ineq: Vec::with_capacity(m_max),
            active: ActiveSet::new(n, m_max, flat_n, NR > NX),
            it: Point::new(n, m_max),
            step: Point::new(n, m_max),
            rhs: Residuals::new(n, m_max),
            ip: InteriorWork::new(n, m_max),
            newton: Newton::new(n, m_max),
            held: HeldStates::new(n, m_max),
            out: FlatAnswer {
                z: vec![0.0; flat_n],
                y_eq: vec![0.0; flat_eq],
                y_in: vec![0.0; m_rows],
            },
            warm: false,
            step_budget: None,
            times: RiccatiReport::default(),
        }
        .with_augmentation()
        .with_values(ocp)
    }

    /// The augmented state's copy of the inputs, `x̃_{k+1}[NX + i] = u_k,i`: fixed, so
    /// written once (updates only write the entries the QP carries).
    fn with_augmentation(mut self) -> Self {
        for b in &mut self.data.b {
            for i in 0..NR - NX {
                b[(NX + i, i)] = 1.0;
            }
        }
        self
    }

    /// How many active-set guesses to try before the interior point (0 runs the interior
    /// point alone; this sets both counts). Default 16, and once a guess holds state rows
    /// 3, or 8 with rate rows: each of those costs a back-substitution per held row more
    /// (docs/performance.md, "Damped corrections").
    #[must_use]
    pub fn with_guess_attempts(mut self, attempts: u32) -> Self {
        self.active.attempts = attempts;
        self.active.attempts_held = attempts;
        self
    }

    /// A budget of recursions for each step's solve (a deadline's, [`QpSettings::max_iter`]
    /// being one solve's): the active-set step makes one guess, in the preparation when
    /// there is one (not again after the measurement), and the interior point takes what
    /// is left, at least one iteration. `None` (the default): the guesses of
    /// [`Self::with_guess_attempts`] in the preparation, and after the measurement again
    /// only where the prepared guess held before it; the iteration limit for the interior
    /// point alone.
    #[must_use]
    pub fn with_step_budget(mut self, budget: Option<u32>) -> Self {
        self.step_budget = budget;
        self
    }

    /// Whether the last solve's answer is the active-set step's (a guess, or the interior
    /// point's polished answer), exact; else the interior point's.
    #[must_use]
    pub fn solved_by_active_set(&self) -> bool {
        self.active.solved
    }

    fn with_values(mut self, ocp: &OcpQp<NX, NU>) -> Result<Self, QpError> {
        self.update(ocp)?;
        Ok(self)
    }

    #[inline(always)]
    fn objective(&self) -> f64 {
        let mut v = 0.0;
        for k in 0..self.n {
            v += 0.5 * self.it.u[k].dot(&(self.data.r[k] * self.it.u[k]))
                + self.data.rv[k].dot(&self.it.u[k]);
            if self.shape.has_cross {
                v += self.it.u[k].dot(&(self.data.s[k] * self.it.x[k]));
            }
        }
        for k in 1..=self.n {
            v += 0.5 * self.it.x[k].dot(&self.data.q_mul(k, &self.it.x[k]))
                + self.data.qv[k].dot(&self.it.x[k]);
        }
        for (j, e) in self.ineq.iter().enumerate() {
            if let Some(soft) = e.soft {
                let sig = self.it.sig[j];
                v += soft.linear * sig + 0.5 * soft.quadratic * sig * sig;
            }
        }
        v
    }

    /// The convergence tolerance, and the size of the data the primal residuals are
    /// judged against.
    #[inline(always)]
    fn tolerance_and_scale(&self) -> (f64, f64) {
        let tol = self.settings.eps_abs.max(1e-14);
        let mut scale = 1.0;
        for k in 0..self.n {
            scale = f64::max(scale, self.data.c[k].amax());
        }
        for e in &self.ineq {
            scale = scale.max(e.h.abs());
        }
        (tol, scale)
    }

    /// The whole solve (the guesses if `guess`, then the interior point), timed as the
    /// iterative solve.
    fn run(&mut self, guess: bool) -> Ending {
        let start = Instant::now();
        let (tol, scale) = self.tolerance_and_scale();
        let attempt = if guess {
            self.active_set_step(tol, scale)
        } else {
            None
        };
        if attempt.is_some() {
            self.settle_bounds();
        }
        self.active.solved = attempt.is_some();
        self.times.path = Some(if attempt.is_some() {
            SolvePath::ActiveSet
        } else {
            SolvePath::InteriorPoint
        });
        let result = match attempt {
            Some(attempts) => Ending::of(QpStatus::Solved, attempts),
            None => {
                self.active.fixed.copy_from_slice(&self.active.fixed_qp);
                // A step budget counts every recursion of the step: the guesses' come
                // off the interior point's.
                let limit = match self.step_budget {
                    Some(b) => b.saturating_sub(self.active.spent).max(1),
                    None => self.settings.max_iter,
                };
                self.interior_point(tol, scale, limit)
            }
        };
        self.active.spent = 0;
        self.warm = false;
        self.times.solve_us += us_since(start);
        result
    }

    /// The warm start's value of a stage variable (an augmented state `x̃_k[NX + i]` is
    /// `u_{k−1},i`).
    #[inline(always)]
    fn warm_value(&self, var: Var) -> f64 {
        let nstage = self.shape.nstage;
        match var {
            Var::U(k, i) => self.active.warm_z[k * nstage + i],
            Var::X(k, c) if c < NX => self.active.warm_z[(k - 1) * nstage + NU + c],
            Var::X(k, c) => self.active.warm_z[(k - 1) * nstage + c - NX],
        }
    }

    /// (R u + r − Bᵀ y)_i at stage k: what a bound multiplier on u_k,i must balance.
    #[inline(always)]
    fn input_stationarity(&self, k: usize, i: usize) -> f64 {
        let mut v = self.data.r[k].row(i).dot(&self.it.u[k].transpose()) + self.data.rv[k][i]
            - self.data.b[k].column(i).dot(&self.it.y[k]);
        if self.shape.has_cross {
            v += self.data.s[k].row(i).dot(&self.it.x[k].transpose());
        }
        v
    }
}

impl<const NX: usize, const NU: usize, const NR: usize> OcpBackend<NX, NU>
    for RiccatiBackend<NX, NU, NR>
{
    fn name(&self) -> &'static str {
        NAME
    }

    fn uses_warm_start(&self) -> bool {
        true
    }

    #[inline(always)]
    fn update(&mut self, ocp: &OcpQp<NX, NU>) -> Result<(), QpError> {
        let start = Instant::now();
        let done = self.take_values(ocp);
        self.times.update_us += us_since(start);
        done
    }

    fn warm_start(&mut self, z: &[f64]) {
        if z.len() != self.out.z.len() || z.iter().any(|v| !v.is_finite()) {
            return;
        }
        self.active.warm_z.clear();
        self.active.warm_z.extend_from_slice(z);
        self.warm = true;
    }

    fn solve(&mut self) -> QpResult<'_> {
        self.active.prepared = None;
        self.ip.prepared = None;
        self.active.spent = 0;
        self.times.prepared_held = None;
        let ending = self.run(true);
        self.answer(ending)
    }

    /// The active-set step with the provisional stage 0: with the guess accepted, its
    /// factorisation (the whole backward recursion of the matrices) is what `feedback`
    /// reuses. Where every guess fails, the interior point, and its answer polished into
    /// an exact active-set answer whose factorisation `feedback` reuses the same way
    /// (not under a step budget, whose recursions are the feedback's, nor without
    /// guesses).
    fn prepare(&mut self, ocp: &OcpQp<NX, NU>) -> Result<(), QpError> {
        self.prepare_dispatch(ocp)
    }

    /// One back-substitution and a forward pass from the new stage 0 when the prepared
    /// guess (or polished answer) still holds; when a guess held before the measurement
    /// but not after, the whole solve (guesses again, then the interior point); when the
    /// preparation's guesses failed (and its polished answer, if any), the interior point
    /// alone.
    fn feedback(&mut self, b0: &Vx<NX>) -> Result<QpResult<'_>, QpError> {
        self.feedback_dispatch(b0)
    }

    fn take_report(&mut self) -> Option<BackendReport> {
        Some(BackendReport::Riccati(std::mem::take(&mut self.times)))
    }
}

/// The real-time split's two halves, compiled for AVX2 where the CPU has it with
/// everything the active-set step and the feedback call ([`with_avx2`]).
impl<const NX: usize, const NU: usize, const NR: usize> RiccatiBackend<NX, NU, NR> {
    with_avx2!(fn prepare_dispatch / prepare_avx2 => prepare_portable(ocp: &OcpQp<NX, NU>) -> Result<(), QpError>);
    with_avx2!(fn feedback_dispatch / feedback_avx2 => feedback_portable(b0: &Vx<NX>) -> Result<QpResult<'_>, QpError>);

    #[inline(always)]
    fn prepare_portable(&mut self, ocp: &OcpQp<NX, NU>) -> Result<(), QpError> {
        self.active.prepared = None;
        self.update(ocp)?;
        let start = Instant::now();
        let (tol, scale) = self.tolerance_and_scale();
        self.active.prepared = self.active_set_step(tol, scale);
        // Without guesses (`with_guess_attempts(0)`) the interior point is the answer,
        // unpolished, and it runs after the measurement.
        if self.active.prepared.is_none() && self.step_budget.is_none() && self.active.attempts > 0
        {
            if let Some((ending, guesses)) = self.interior_before_measurement(tol, scale) {
                (self.ip.prepared, self.active.prepared) = (Some(ending), Some(guesses));
            }
        }
        self.times.backward_us += us_since(start);
        Ok(())
    }

    #[inline(always)]
    fn feedback_portable(&mut self, b0: &Vx<NX>) -> Result<QpResult<'_>, QpError> {
        if !b0.iter().all(|v| v.is_finite()) {
            self.active.prepared = None;
            self.ip.prepared = None;
            return Err(update_error("stage 0's affine term is not finite".into()));
        }
        let start = Instant::now();
        let mut dc = Vx::<NR>::zeros();
        dc.fixed_rows_mut::<NX>(0)
            .copy_from(&(b0 - self.data.c[0].fixed_rows::<NX>(0)));
        self.data.c[0].fixed_rows_mut::<NX>(0).copy_from(b0);
        let (tol, scale) = self.tolerance_and_scale();
        let prepared = self.active.prepared.take();
        let interior = self.ip.prepared.take();
        let held = match prepared {
            Some(attempts) if self.correct_for_initial_state(&dc, tol, scale) => Some(attempts),
            _ => None,
        };
        self.times.forward_us += us_since(start);
        self.times.prepared_held = Some(held.is_some());
        let ending = match (held, interior) {
            (Some(attempts), interior) => {
                (self.active.solved, self.active.spent, self.warm) = (true, 0, false);
                // The interior point's polished answer (`interior_before_measurement`),
                // corrected as a held guess is: exact, its iterations the path's.
                let (path, iterations) = match interior {
                    Some(ip) => (SolvePath::InteriorPoint, ip.iterations + attempts),
                    None => (SolvePath::Held, attempts),
                };
                self.times.path = Some(path);
                Ending::of(QpStatus::Solved, iterations)
            }
            // After the measurement the guesses go again where the preparation's held for
            // the provisional stage 0 (its correction is what failed) or none was made.
            // Guesses the preparation lost start again from the same warm start and lose
            // again (docs/performance.md, "Guesses lost before the measurement"), so the
            // interior point runs at once, as it does where they were lost and the polished
            // answer then lost to the measurement; under a step budget no guess is made
            // twice (the interior point gets its recursions).
            (None, interior) => {
                let again = prepared.is_some() && interior.is_none() && self.step_budget.is_none();
                self.run(again || self.active.spent == 0)
            }
        };
        Ok(self.answer(ending))
    }
}

#[cfg(test)]
mod tests {
    use super::kernels::tr_mul_blocked;
    use super::system::System;
    use super::*;

    /// Entries of mixed signs and magnitudes from a fixed sequence.
    fn filled<const R: usize, const C: usize>(seed: f64) -> Mx<R, C> {
        Mx::from_fn(|i, j| {
            ((i * 7 + j * 13) as f64 + seed).sin() * 10f64.powi((i + j) as i32 % 5 - 2)
        })
    }

    /// A dense 6-stage problem with input bounds, most of them active at its solution,
    /// and a bounded state.
    fn bounded_ocp() -> OcpQp<4, 2> {
        let all = |rows: usize, cols: usize| -> Vec<(usize, usize)> {
            (0..cols)
                .flat_map(|c| (0..rows).map(move |i| (i, c)))
                .collect()
        };
        let pattern = OcpPattern {
            horizon: 6,
            a: all(4, 4),
            b: all(4, 2),
            q: (0..4).map(|i| (i, i)).collect(),
            r: (0..2).map(|i| (i, i)).collect(),
            s: vec![],
            bounded_states: vec![0],
            rate: false,
            soft_states: vec![],
        };
        let mut qp = OcpQp::<4, 2>::new(pattern).expect("valid pattern");
        for (k, st) in qp.inputs.iter_mut().enumerate() {
            let seed = k as f64;
            st.a = Mx::identity() + filled::<4, 4>(seed) * 0.03;
            st.b = filled::<4, 2>(seed + 0.25) * 0.1;
            st.c = filled::<4, 1>(seed + 0.5) * 0.3;
            st.r = Mx::identity() * 0.1;
            st.u_lo = Vx::repeat(-0.3);
            st.u_hi = Vx::repeat(0.3);
        }
        let n = qp.horizon();
        for k in 1..=n {
            let st = qp.state_mut(k);
            st.q = if k < n {
                Mx::identity()
            } else {
                Mx::identity() * 10.0
            };
            st.bounds[0].hi = 2.0;
        }
        qp
    }

    /// The split's AVX2 build gives the bits of its portable build (the same operations in
    /// the same order at another vector width): prepare and feedback on one QP, the answer
    /// compared exactly. (On a CPU without AVX2 both run the portable build.)
    #[test]
    fn the_avx2_build_gives_the_portable_bits() {
        let qp = bounded_ocp();
        let settings = QpSettings::default();
        let mut dispatched = RiccatiBackend::<4, 2>::new(&qp, &settings).expect("set up");
        let mut portable = RiccatiBackend::<4, 2>::new(&qp, &settings).expect("set up");
        // The measurement moves stage 0's affine term a little from the prepared one.
        let b0 = qp.inputs[0].c + Vx::<4>::from_column_slice(&[0.02, -0.01, 0.01, 0.0]);
        // Warm-started from a first solve (the interior point: 9 of 12 inputs sit on a
        // bound), as the MPC's next step is.
        let first = dispatched.solve().x.to_vec();
        dispatched.warm_start(&first);
        portable.warm_start(&first);
        dispatched.prepare(&qp).expect("prepared");
        portable.prepare_portable(&qp).expect("prepared");
        let a = dispatched.feedback(&b0).expect("answered");
        let (a_status, a_x, a_y) = (a.status, a.x.to_vec(), a.y_in.to_vec());
        let b = portable.feedback_portable(&b0).expect("answered");
        assert_eq!(a_status, QpStatus::Solved);
        assert_eq!(b.status, a_status);
        assert!(
            dispatched.solved_by_active_set(),
            "the guess should hold here"
        );
        assert!(
            a_y.iter().any(|&y| y != 0.0),
            "no bound active: nothing tested"
        );
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&a_x), bits(b.x));
        assert_eq!(bits(&a_y), bits(b.y_in));

        // The factorisation runs its AVX2 build inside both halves above; its portable
        // build against it here, on the active-set step's system (no barrier weights:
        // the blocked kernel) and on an interior-point one (weights λ/s on the diagonal:
        // nalgebra's dot products).
        let factors = |be: &RiccatiBackend<4, 2>| {
            let f = &be.newton.fact;
            let mut v = Vec::new();
            for k in 0..be.n {
                v.extend(
                    f.k[k]
                        .iter()
                        .chain(f.hchol[k].l().iter())
                        .map(|x| x.to_bits()),
                );
            }
            for p in &f.p {
                v.extend(p.iter().map(|x| x.to_bits()));
            }
            v
        };
        for weighted in [true, false] {
            for be in [&mut dispatched, &mut portable] {
                if weighted {
                    be.rhs.reset_bounds(be.ineq.len());
                    for (j, (s, lam)) in be.it.s.iter_mut().zip(&mut be.it.lam).enumerate() {
                        (*s, *lam) = (0.1 + 0.01 * j as f64, 0.5);
                    }
                } else {
                    be.ineq.clear();
                }
            }
            for (be, dispatch) in [(&mut dispatched, true), (&mut portable, false)] {
                let sys = System::of(&be.data, &be.ineq, &be.active.fixed, &be.shape);
                let factored = if dispatch {
                    be.newton.factor(&sys, &be.it)
                } else {
                    be.newton.factor_portable(&sys, &be.it)
                };
                factored.expect("factored");
            }
            assert_eq!(dispatched.newton.fact.max_weight > 0.0, weighted);
            assert_eq!(
                factors(&dispatched),
                factors(&portable),
                "weighted: {weighted}"
            );
        }
    }

    /// The blocked kernel is a product by the transpose: against nalgebra's (dot products)
    /// at the recursion's four shapes, to a few units of rounding of the terms' sizes
    /// (measured 4.4e-16 of |x|ᵀ |y|; bound 1e-14, for the 18 × 18 of the rate-bounded
    /// backend too).
    #[test]
    fn the_blocked_kernel_is_the_product_by_the_transpose() {
        fn check<const R: usize, const K: usize, const C: usize>(seed: f64) {
            let (x, y) = (filled::<K, R>(seed), filled::<K, C>(seed + 0.5));
            let mut out = Mx::<R, C>::zeros();
            tr_mul_blocked(&x, &y, &mut out);
            let reference = x.tr_mul(&y);
            // The size of the terms each entry sums: |x|ᵀ |y|.
            let scale = x.abs().tr_mul(&y.abs());
            for (i, (o, r)) in out.iter().zip(reference.iter()).enumerate() {
                assert!(
                    (o - r).abs() <= 1e-14 * scale[i],
                    "{R}x{K}ᵀ·{K}x{C} entry {i}: {o} against {r}"
                );
            }
        }
        for seed in [0.0, 1.3, 2.9] {
            check::<6, 12, 6>(seed);
            check::<6, 12, 12>(seed);
            check::<12, 12, 12>(seed);
            check::<12, 6, 12>(seed);
            check::<18, 18, 18>(seed);
        }
    }
}
