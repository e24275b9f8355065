//! Optimal-control QPs in stage form, `NX` states and `NU` inputs over horizon N:
//! ```text
//! minimise   Σ_{k=0}^{N−1} ( ½ u_kᵀ R_k u_k + r_kᵀ u_k )
//!            + Σ_{k=1}^{N−1} ( ½ x_kᵀ Q_k x_k + u_kᵀ S_k x_k + q_kᵀ x_k ) + ½ x_Nᵀ Q_N x_N + q_Nᵀ x_N
//! subject to x_{k+1} = A_k x_k + B_k u_k + b_k      (x_0 given: A_0 x_0 is part of b_0)
//!            u_lo,k ≤ u_k ≤ u_hi,k                  (every input; an infinite side is absent)
//!            x_lo,k ≤ x_k[j] ≤ x_hi,k  for j ∈ J    (k = 1..N, a fixed set J of states)
//!            du_lo,k ≤ u_k − u_{k−1} ≤ du_hi,k       (optional rate rows; u_{−1} given)
//! ```
//! A bounded state may be *soft* ([`OcpPattern::soft_states`]): each side of its bound at
//! each stage gets its own slack σ ≥ 0, `x_lo − σ_lo ≤ x_k[j] ≤ x_hi + σ_hi`, priced
//! `ρ₁ σ + ½ ρ₂ σ²` (per stage and bound: [`StateBound::slack_linear`],
//! [`StateBound::slack_quadratic`]). The L1 term makes the penalty exact: when the hard
//! problem is feasible and ρ₁ exceeds the largest multiplier of its soft bounds
//! (‖λ*‖_∞, the dual norm of the L1 norm), the soft problem has the hard one's solution
//! with every slack zero (Fletcher; Kerrigan & Maciejowski, 2000). A soft problem is
//! feasible whenever its input and rate bounds can hold.
//! The structure ([`OcpPattern`]: which entries of A_k, B_k, Q_k, R_k, S_k exist, which states
//! are bounded, whether rate rows exist) is fixed when a backend is set up; the values
//! are overwritten in place before each solve, in two kinds of stage numbered as the
//! variables are: input stages k = 0..N−1 ([`InputStage`]: u_k's cost and bounds, the
//! step to x_{k+1}) and state stages k = 1..N ([`StateStage`], [`OcpQp::state`]: x_k's
//! cost and bounds, the terminal being stage N). Q_k, R_k and Q_N are symmetric and only
//! their upper triangles are read.
//!
//! Structure-exploiting backends read the stages directly ([`crate::RiccatiBackend`]);
//! general sparse backends receive the problem through one flattening ([`Flattened`]), which
//! fixes the variable and row order every backend reports its answer in:
//! ```text
//! z         = [u_0, x_1, u_1, x_2, …, u_{N−1}, x_N]
//! equality  rows k·NX … (k+1)·NX − 1:  x_{k+1} − A_k x_k − B_k u_k = b_k
//! bounds    input rows (k-major), then state rows (k = 1..N, J in order), then rate rows,
//!           then one row σ ≥ 0 per slack
//! ```
//! With soft states, z ends with the slacks, `[σ_lo, σ_hi]` per soft bound in state-row
//! order (k = 1..N, soft states of J in order), and a soft state's row reads
//! `x_lo ≤ x_k[j] + σ_lo − σ_hi ≤ x_hi`. (That one row holds both sides: with positive
//! prices at most one slack of a pair is non-zero at a solution, so it is the two-sided
//! soft bound; backends that keep the sides apart report their answer in this form.)

mod backend;
mod flatten;

pub(crate) use backend::us_since;
pub use backend::{BackendReport, FlatReport, Flattened, OcpBackend, RiccatiReport, SolvePath};

use nalgebra::{SMatrix, SVector};

use crate::QpError;

/// Which entries of an optimal-control QP exist: the same for every stage.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct OcpPattern {
    /// Horizon N, stages.
    pub horizon: usize,
    /// Entries `(row, col)` of A_k that may be non-zero (read for k ≥ 1).
    pub a: Vec<(usize, usize)>,
    /// Entries of B_k that may be non-zero.
    pub b: Vec<(usize, usize)>,
    /// Upper-triangle entries `(i, j)`, i ≤ j, of the stage state costs Q_k (k = 1..N−1).
    pub q: Vec<(usize, usize)>,
    /// Upper-triangle entries of the input costs R_k.
    pub r: Vec<(usize, usize)>,
    /// Entries `(input, state)` of the cross costs S_k (k = 1..N−1).
    pub s: Vec<(usize, usize)>,
    /// The states bounded at every stage k = 1..N, in row order.
    pub bounded_states: Vec<usize>,
    /// Whether rate rows `u_k − u_{k−1}` exist.
    pub rate: bool,
    /// The bounded states whose bounds are soft (a subset of `bounded_states`).
    pub soft_states: Vec<usize>,
}

impl OcpPattern {
    /// Entries in range, upper-triangular costs, no entry twice, at least one stage.
    ///
    /// # Errors
    /// [`QpError::Structure`] naming what is wrong.
    pub fn validate<const NX: usize, const NU: usize>(&self) -> Result<(), QpError> {
        let bad = |what: String| Err(QpError::Structure { what });
        if self.horizon == 0 {
            return bad("an optimal-control QP needs at least one stage".into());
        }
        let blocks: [(&str, &[(usize, usize)], usize, usize, bool); 5] = [
            ("A", &self.a, NX, NX, false),
            ("B", &self.b, NX, NU, false),
            ("Q", &self.q, NX, NX, true),
            ("R", &self.r, NU, NU, true),
            ("S", &self.s, NU, NX, false),
        ];
        for (name, entries, rows, cols, upper) in blocks {
            let mut seen = entries.to_vec();
            seen.sort_unstable();
            seen.dedup();
            if seen.len() != entries.len() {
                return bad(format!("{name} pattern lists an entry twice"));
            }
            if let Some(&(i, j)) = entries.iter().find(|&&(i, j)| i >= rows || j >= cols) {
                return bad(format!(
                    "{name} entry ({i}, {j}) is outside {rows} x {cols}"
                ));
            }
            if upper && entries.iter().any(|&(i, j)| i > j) {
                return bad(format!("{name} pattern must list the upper triangle only"));
            }
        }
        let mut seen = self.bounded_states.clone();
        seen.sort_unstable();
        seen.dedup();
        if seen.len() != self.bounded_states.len() || seen.iter().any(|&j| j >= NX) {
            return bad("bounded states must be distinct state indices".into());
        }
        let mut soft = self.soft_states.clone();
        soft.sort_unstable();
        soft.dedup();
        if soft.len() != self.soft_states.len()
            || soft.iter().any(|j| !self.bounded_states.contains(j))
        {
            return bad("soft states must be distinct bounded states".into());
        }
        Ok(())
    }

    /// Soft bounds per stage: the soft states.
    #[must_use]
    pub fn soft_per_stage(&self) -> usize {
        self.soft_states.len()
    }

    /// Which soft bound of its stage bounded state number `j` (in `bounded_states` order)
    /// is, if its bound is soft.
    #[must_use]
    pub fn soft_slot(&self, j: usize) -> Option<usize> {
        let state = *self.bounded_states.get(j)?;
        if !self.soft_states.contains(&state) {
            return None;
        }
        Some(
            self.bounded_states[..j]
                .iter()
                .filter(|s| self.soft_states.contains(s))
                .count(),
        )
    }
}

/// Input stage k = 0..N−1: what u_k enters, its bounds, and the step to x_{k+1}.
///
/// x_0 is data, not a variable: at k = 0, A_0 x_0 is part of b_0 and S_0 x_0 of r_0, so
/// `a` and `s` are read for k ≥ 1 only.
#[derive(Debug, Clone, PartialEq)]
pub struct InputStage<const NX: usize, const NU: usize> {
    /// A_k (read for k ≥ 1).
    pub a: SMatrix<f64, NX, NX>,
    /// B_k.
    pub b: SMatrix<f64, NX, NU>,
    /// b_k, the affine term (at k = 0 it includes A_0 x_0).
    pub c: SVector<f64, NX>,
    /// S_k, the cost `u_kᵀ S_k x_k` (read for k ≥ 1).
    pub s: SMatrix<f64, NU, NX>,
    /// R_k (upper triangle read).
    pub r: SMatrix<f64, NU, NU>,
    /// r_k.
    pub rv: SVector<f64, NU>,
    /// Input bounds.
    pub u_lo: SVector<f64, NU>,
    /// Input bounds.
    pub u_hi: SVector<f64, NU>,
    /// Rate bounds of `u_k − u_{k−1}` (with `u_{−1}` = [`OcpQp::u_prev`]).
    pub du_lo: SVector<f64, NU>,
    /// As `du_lo`.
    pub du_hi: SVector<f64, NU>,
}

impl<const NX: usize, const NU: usize> Default for InputStage<NX, NU> {
    fn default() -> Self {
        let inf = SVector::repeat(f64::INFINITY);
        Self {
            a: SMatrix::zeros(),
            b: SMatrix::zeros(),
            c: SVector::zeros(),
            s: SMatrix::zeros(),
            r: SMatrix::zeros(),
            rv: SVector::zeros(),
            u_lo: -inf,
            u_hi: inf,
            du_lo: -inf,
            du_hi: inf,
        }
    }
}

/// State stage k = 1..N: x_k's cost and bounds. The terminal cost is stage N's, whose Q_N
/// is dense; Q_k for k < N has the pattern's entries.
#[derive(Debug, Clone, PartialEq)]
pub struct StateStage<const NX: usize> {
    /// Q_k (upper triangle read).
    pub q: SMatrix<f64, NX, NX>,
    /// q_k.
    pub qv: SVector<f64, NX>,
    /// One bound per bounded state, in [`OcpPattern::bounded_states`] order.
    pub bounds: Vec<StateBound>,
}

/// The bound of one bounded state at one stage, and its slack prices if it is soft.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StateBound {
    /// Lower bound (−∞ for none).
    pub lo: f64,
    /// Upper bound (+∞ for none).
    pub hi: f64,
    /// ρ₁, the price per unit of either side's slack (read for soft states only).
    pub slack_linear: f64,
    /// ρ₂, the quadratic price `½ ρ₂ σ²` (read for soft states only).
    pub slack_quadratic: f64,
}

impl Default for StateBound {
    fn default() -> Self {
        Self {
            lo: f64::NEG_INFINITY,
            hi: f64::INFINITY,
            slack_linear: 0.0,
            slack_quadratic: 0.0,
        }
    }
}

/// An optimal-control QP: its structure and its current values. See the module docs.
#[derive(Debug, Clone, PartialEq)]
pub struct OcpQp<const NX: usize, const NU: usize> {
    pattern: OcpPattern,
    /// The upper triangle, column by column: the entries of the dense Q_N.
    dense_upper: Vec<(usize, usize)>,
    /// Input stages k = 0..N−1, at index k.
    pub inputs: Vec<InputStage<NX, NU>>,
    /// State stages k = 1..N, at index k − 1: reached through [`OcpQp::state`] so that
    /// every reader numbers them by k.
    states: Vec<StateStage<NX>>,
    /// u_{−1}, the input before the horizon (for the first rate row).
    pub u_prev: SVector<f64, NU>,
}

impl<const NX: usize, const NU: usize> OcpQp<NX, NU> {
    /// A problem of this structure with every value zero and every bound absent.
    ///
    /// # Errors
    /// As [`OcpPattern::validate`].
    pub fn new(pattern: OcpPattern) -> Result<Self, QpError> {
        pattern.validate::<NX, NU>()?;
        let state = StateStage {
            q: SMatrix::zeros(),
            qv: SVector::zeros(),
            bounds: vec![StateBound::default(); pattern.bounded_states.len()],
        };
        Ok(Self {
            dense_upper: (0..NX).flat_map(|j| (0..=j).map(move |i| (i, j))).collect(),
            inputs: vec![InputStage::default(); pattern.horizon],
            states: vec![state; pattern.horizon],
            u_prev: SVector::zeros(),
            pattern,
        })
    }

    /// The same problem with its soft bounds hard (no slacks). Where the soft problem's
    /// answer has every slack zero, it is this one's answer (the penalty is exact), and
    /// this one is better scaled for checking it: no multiplier near the slack price.
    #[must_use]
    pub fn with_hard_bounds(&self) -> Self {
        let mut hard = self.clone();
        hard.pattern.soft_states.clear();
        hard
    }

    /// The same values under another structure: entries the new pattern lacks are not
    /// read, entries it adds are zero until written.
    ///
    /// # Errors
    /// As [`OcpPattern::validate`], and [`QpError::Structure`] if the horizon or the
    /// bounded states differ (the values would not fit).
    pub fn with_pattern(&self, pattern: OcpPattern) -> Result<Self, QpError> {
        pattern.validate::<NX, NU>()?;
        if pattern.horizon != self.pattern.horizon
            || pattern.bounded_states != self.pattern.bounded_states
        {
            return Err(QpError::Structure {
                what:
                    "another structure for these values needs the same horizon and bounded states"
                        .into(),
            });
        }
        let mut out = self.clone();
        out.pattern = pattern;
        Ok(out)
    }

    /// The structure.
    #[must_use]
    pub fn pattern(&self) -> &OcpPattern {
        &self.pattern
    }

    /// State stage k, k = 1..N (k = N: the terminal cost and bounds).
    ///
    /// # Panics
    /// If k is 0 (x_0 is data) or past N.
    #[must_use]
    pub fn state(&self, k: usize) -> &StateStage<NX> {
        assert!(k >= 1, "x_0 is data: state stages are k = 1..N");
        &self.states[k - 1]
    }

    /// State stage k, to write its values in place.
    ///
    /// # Panics
    /// As [`OcpQp::state`].
    pub fn state_mut(&mut self, k: usize) -> &mut StateStage<NX> {
        assert!(k >= 1, "x_0 is data: state stages are k = 1..N");
        &mut self.states[k - 1]
    }

    /// The entries of Q_k read, k = 1..N: the pattern's, and the whole upper triangle for
    /// the terminal Q_N.
    #[must_use]
    pub fn state_cost_entries(&self, k: usize) -> &[(usize, usize)] {
        if k == self.horizon() {
            &self.dense_upper
        } else {
            &self.pattern.q
        }
    }

    /// Horizon N.
    #[must_use]
    pub fn horizon(&self) -> usize {
        self.pattern.horizon
    }

    /// Variables per stage in the flat layout (`NU + NX`).
    pub const STAGE: usize = NX + NU;

    /// Column of u_k in the flat layout.
    #[must_use]
    pub fn u_col(k: usize) -> usize {
        k * Self::STAGE
    }

    /// Column of x_k (k ≥ 1) in the flat layout.
    #[must_use]
    pub fn x_col(k: usize) -> usize {
        (k - 1) * Self::STAGE + NU
    }

    /// First flat bound row of the state bounds, and of the rate rows.
    #[must_use]
    pub fn row_offsets(&self) -> (usize, usize) {
        let n = self.horizon();
        let state = n * NU;
        (state, state + n * self.pattern.bounded_states.len())
    }

    /// Soft bounds over the horizon (each with two slacks).
    #[must_use]
    pub fn soft_bounds(&self) -> usize {
        self.horizon() * self.pattern.soft_per_stage()
    }

    /// Variables in the flat layout: the stages, then two slacks per soft bound.
    #[must_use]
    pub fn flat_vars(&self) -> usize {
        self.horizon() * Self::STAGE + 2 * self.soft_bounds()
    }

    /// First flat bound row of the slack rows `σ ≥ 0` (after the rate rows).
    #[must_use]
    pub fn slack_row(&self) -> usize {
        let (_, rate) = self.row_offsets();
        rate + if self.pattern.rate {
            self.horizon() * NU
        } else {
            0
        }
    }

    /// The soft bound of x_k's bounded state number `j`, numbered over the horizon in
    /// state-row order (its slacks are `σ_lo`, `σ_hi` at columns [`OcpQp::slack_col`]),
    /// if its bound is soft.
    #[must_use]
    pub fn soft_index(&self, k: usize, j: usize) -> Option<usize> {
        let slot = self.pattern.soft_slot(j)?;
        Some((k - 1) * self.pattern.soft_per_stage() + slot)
    }

    /// Column of soft bound `i`'s lower (`upper = false`) or upper slack.
    #[must_use]
    pub fn slack_col(&self, i: usize, upper: bool) -> usize {
        self.horizon() * Self::STAGE + 2 * i + usize::from(upper)
    }

    /// The box the bounds on `u_k,i` leave it when `u_{k−1},i` is `prev` (at k = 0 the
    /// rate row is about [`OcpQp::u_prev`] and `prev` is not read): its own bounds and
    /// its rate row's. Empty only where no input satisfies both.
    #[must_use]
    pub fn input_box(&self, k: usize, i: usize, prev: f64) -> (f64, f64) {
        let s = &self.inputs[k];
        let (lo, hi) = match (self.pattern.rate, k) {
            (false, _) => (f64::NEG_INFINITY, f64::INFINITY),
            (true, 0) => self.rate_bounds(0, i),
            (true, _) => (prev + s.du_lo[i], prev + s.du_hi[i]),
        };
        (lo.max(s.u_lo[i]), hi.min(s.u_hi[i]))
    }

    /// Which side of each bound row (the flat layout's order, the slack rows excepted)
    /// `z` sits on, into `sides`: +1 its upper bound, −1 its lower, 0 neither, each
    /// within `tol · (1 + |bound|)`; past a side counts as on it (a soft row over its
    /// bound; a row whose bounds coincide is on its upper). Two points' sides differ
    /// where a bound one holds the other leaves: how far an active-set guess from one
    /// starts from the other.
    pub fn sides_on(&self, z: &[f64], tol: f64, sides: &mut Vec<i8>) {
        // An infinite side compares with NaN (∞ − ∞): never held.
        let side = |v: f64, lo: f64, hi: f64| -> i8 {
            if v >= hi - tol * (1.0 + hi.abs()) {
                1
            } else if v <= lo + tol * (1.0 + lo.abs()) {
                -1
            } else {
                0
            }
        };
        let n = self.horizon();
        sides.clear();
        sides.resize(self.slack_row(), 0);
        let mut row = 0;
        for (k, st) in self.inputs.iter().enumerate() {
            let u = &z[Self::u_col(k)..Self::u_col(k) + NU];
            for i in 0..NU {
                sides[row + i] = side(u[i], st.u_lo[i], st.u_hi[i]);
            }
            row += NU;
        }
        for k in 1..=n {
            let x = &z[Self::x_col(k)..Self::x_col(k) + NX];
            for (b, &j) in self
                .state(k)
                .bounds
                .iter()
                .zip(&self.pattern.bounded_states)
            {
                sides[row] = side(x[j], b.lo, b.hi);
                row += 1;
            }
        }
        if self.pattern.rate {
            for k in 0..n {
                for i in 0..NU {
                    let before = if k == 0 {
                        0.0
                    } else {
                        z[Self::u_col(k - 1) + i]
                    };
                    let (lo, hi) = self.rate_bounds(k, i);
                    sides[row] = side(z[Self::u_col(k) + i] - before, lo, hi);
                    row += 1;
                }
            }
        }
    }

    /// Bounds of rate row (k, i) as a bound on the row's terms: on `u_0,i` alone at k = 0
    /// (shifted by u_{−1}), on `u_k,i − u_{k−1},i` after.
    #[must_use]
    pub fn rate_bounds(&self, k: usize, i: usize) -> (f64, f64) {
        let s = &self.inputs[k];
        if k == 0 {
            (s.du_lo[i] + self.u_prev[i], s.du_hi[i] + self.u_prev[i])
        } else {
            (s.du_lo[i], s.du_hi[i])
        }
    }
}
