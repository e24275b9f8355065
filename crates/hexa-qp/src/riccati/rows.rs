//! The inequality rows: which stage variable a bound acts on, and each side of it.

use super::Vx;

/// Which stage variable a QP column is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Var {
    /// u_k, component i
    U(usize, usize),
    /// x_k (k ≥ 1), component i
    X(usize, usize),
}

/// Where a bound row's bounds are in the [`OcpQp`].
#[derive(Debug, Clone, Copy)]
pub(super) enum Bounds {
    /// Stage k, input i.
    Input(usize, usize),
    /// x_k, bounded state number j (in pattern order).
    State(usize, usize),
    /// Rate row of stage k, input i.
    Rate(usize, usize),
}

/// The variables a bound row acts on: one (coefficient 1), or for a rate row
/// `u_k,i − u_{k−1},i` two (the second, coefficient −1, is then the augmented state).
#[derive(Debug, Clone, Copy)]
pub(super) struct Row {
    pub(super) var: Var,
    pub(super) second: Option<Var>,
    pub(super) bounds: Bounds,
    /// The soft bound this state row is ([`OcpQp::soft_index`]), if it is soft.
    pub(super) soft: Option<usize>,
}

/// One side of a bound: `sign · (a v + a₂ v₂) ≤ h` (a₂ = 0 for a single variable).
#[derive(Debug, Clone, Copy)]
pub(super) struct Ineq {
    pub(super) var: Var,
    /// Coefficient `sign · a`.
    pub(super) g: f64,
    pub(super) var2: Var,
    pub(super) g2: f64,
    pub(super) h: f64,
    /// C row, and whether this is its upper (+) or lower (−) side.
    pub(super) row: usize,
    pub(super) upper: bool,
    /// For a soft side: its slack's flat column and prices, `sign · (…) − σ ≤ h`.
    pub(super) soft: Option<Soft>,
}

/// A soft side's slack σ: its column in the flat layout and its price `ρ₁ σ + ½ ρ₂ σ²`.
#[derive(Debug, Clone, Copy)]
pub(super) struct Soft {
    pub(super) col: usize,
    pub(super) linear: f64,
    pub(super) quadratic: f64,
}

/// The entry of `var` in a per-stage (inputs, states) pair.
#[inline(always)]
pub(super) fn at<const NU: usize, const NR: usize>(u: &[Vx<NU>], x: &[Vx<NR>], var: Var) -> f64 {
    match var {
        Var::U(k, i) => u[k][i],
        Var::X(k, i) => x[k][i],
    }
}

/// Adds `v` to the entry of `var` in a per-stage (inputs, states) pair.
#[inline(always)]
pub(super) fn add_at<const NU: usize, const NR: usize>(
    u: &mut [Vx<NU>],
    x: &mut [Vx<NR>],
    var: Var,
    v: f64,
) {
    match var {
        Var::U(k, i) => u[k][i] += v,
        Var::X(k, i) => x[k][i] += v,
    }
}

impl Ineq {
    /// `sign · (a v + a₂ v₂)` at (u, x).
    #[inline(always)]
    pub(super) fn lhs<const NU: usize, const NR: usize>(&self, u: &[Vx<NU>], x: &[Vx<NR>]) -> f64 {
        self.g * at(u, x, self.var) + self.g2 * at(u, x, self.var2)
    }

    /// Adds `v` times the row's coefficients into a per-stage (inputs, states) pair.
    #[inline(always)]
    pub(super) fn scatter<const NU: usize, const NR: usize>(
        &self,
        u: &mut [Vx<NU>],
        x: &mut [Vx<NR>],
        v: f64,
    ) {
        add_at(u, x, self.var, self.g * v);
        if self.g2 != 0.0 {
            add_at(u, x, self.var2, self.g2 * v);
        }
    }
}
