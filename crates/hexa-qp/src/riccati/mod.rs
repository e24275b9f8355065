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
//! The third type parameter `NS` is the state size the recursion runs on: `NX`, or
//! `NX + NU` for rate rows, which couple consecutive stages: the state is then
//! augmented with the last input, `x̃_k = [x_k; u_{k−1}]` (dynamics `x̃_{k+1} = [A_k x_k +
//! B_k u_k + b_k; u_k]`), which makes each rate row a bound on stage k alone whose barrier
//! couples `u_k` with `x̃_k`. A problem with rate rows is refused by `NS = NX`.
//!
//! Before the interior point runs, an exact active-set step is tried: guess which input
//! bounds are active (those the warm start sits on; none without one), fix those inputs at
//! their bounds, solve the remaining equality-constrained LQ problem with one Riccati
//! recursion, and accept it only if it satisfies every KKT condition (all bounds hold,
//! every fixed input's multiplier has the right sign). Otherwise the guess is corrected
//! (violated bounds added, wrongly signed ones dropped) a few times, then the interior
//! point solves from the warm start. In MPC the active set changes rarely from one step to
//! the next, so most steps cost one recursion instead of five or more iterations.
//!
//! A soft bound's side keeps its slack σ ≥ 0 and the price `ρ₁ σ + ½ ρ₂ σ²` inside the
//! stage: each iteration eliminates σ with the side's own slack and multiplier, so the
//! side enters the recursion as a hard one does, a barrier weight on its state's diagonal
//! (`W (ρ₂ + V) / (ρ₂ + W + V)`, W and V the weights of the side and of σ ≥ 0) and a term
//! of the gradient: the cost per iteration stays linear in N. The active-set step treats
//! soft bounds as hard ones (a solution with every slack zero is the hard solution); a
//! violated soft bound is the interior point's.
//!
//! Each iteration eliminates slacks and multipliers, leaving an equality-constrained LQ
//! problem with the barrier Hessian on the diagonal; the Riccati factorisation is done once
//! per iteration and its back-substitution twice (predictor and corrector). Cost per
//! iteration is linear in N. Convergence: primal, dual and complementarity residuals below
//! the tolerance (∞-norms, relative to 1 + the data's norms); "solved" is only ever
//! reported on those measured residuals.

mod active_set;
mod interior;
mod newton;

use std::time::Instant;

use nalgebra::{SMatrix, SVector};

use crate::csc::CscPattern;
use crate::ocp::{BackendTimes, OcpBackend, OcpPattern, OcpQp};
use crate::{QpError, QpResult, QpSettings, QpStatus};

/// Which stage variable a QP column is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Var {
    /// u_k, component i
    U(usize, usize),
    /// x_k (k ≥ 1), component i
    X(usize, usize),
}

/// Where a bound row's bounds are in the [`OcpQp`].
#[derive(Debug, Clone, Copy)]
enum Bounds {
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
struct Row {
    var: Var,
    second: Option<Var>,
    bounds: Bounds,
    /// The soft bound this state row is ([`OcpQp::soft_index`]), if it is soft.
    soft: Option<usize>,
}

/// One side of a bound: `sign · (a v + a₂ v₂) ≤ h` (a₂ = 0 for a single variable).
#[derive(Debug, Clone, Copy)]
struct Ineq {
    var: Var,
    /// Coefficient `sign · a`.
    g: f64,
    var2: Var,
    g2: f64,
    h: f64,
    /// C row, and whether this is its upper (+) or lower (−) side.
    row: usize,
    upper: bool,
    /// For a soft side: its slack's flat column and prices, `sign · (…) − σ ≤ h`.
    soft: Option<Soft>,
}

/// A soft side's slack σ: its column in the flat layout and its price `ρ₁ σ + ½ ρ₂ σ²`.
#[derive(Debug, Clone, Copy)]
struct Soft {
    col: usize,
    linear: f64,
    quadratic: f64,
}

const NAME: &str = "riccati";

fn update_error(what: String) -> QpError {
    QpError::Update {
        backend: NAME,
        what,
    }
}

type Mx<const R: usize, const C: usize> = SMatrix<f64, R, C>;
type Vx<const R: usize> = SVector<f64, R>;

/// Solves `L Lᵀ X = B` in place for a lower-triangular `L` with a positive diagonal (a
/// Cholesky factor). Written out for the small fixed sizes here, where nalgebra's generic
/// triangular solves cost more in bookkeeping than in arithmetic.
#[inline(always)]
fn chol_solve<const N: usize, const C: usize>(l: &Mx<N, N>, b: &mut Mx<N, C>) {
    for c in 0..C {
        for i in 0..N {
            let mut v = b[(i, c)];
            for j in 0..i {
                v -= l[(i, j)] * b[(j, c)];
            }
            b[(i, c)] = v / l[(i, i)];
        }
        for i in (0..N).rev() {
            let mut v = b[(i, c)];
            for j in i + 1..N {
                v -= l[(j, i)] * b[(j, c)];
            }
            b[(i, c)] = v / l[(i, i)];
        }
    }
}

/// Defines `$name`, which runs `$body` compiled for AVX2 where the CPU has it (through
/// the `#[target_feature]` twin `$twin`), else as built. A portable binary is built for
/// SSE2 only; the stage loops run at twice its vector width with AVX2. Only what is
/// inlined into the twin is compiled for AVX2, so the functions of the hot path are
/// `#[inline(always)]`. Neither build reorders or fuses floating-point operations, so
/// both give the same bits.
macro_rules! with_avx2 {
    ($(#[$doc:meta])* $vis:vis fn $name:ident / $twin:ident => $body:ident ($($arg:ident: $ty:ty),*) -> $ret:ty) => {
        $(#[$doc])*
        $vis fn $name(&mut self, $($arg: $ty),*) -> $ret {
            #[cfg(target_arch = "x86_64")]
            if std::arch::is_x86_feature_detected!("avx2") {
                // SAFETY: the CPU has AVX2, checked just above.
                return unsafe { self.$twin($($arg),*) };
            }
            self.$body($($arg),*)
        }

        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = "avx2")]
        fn $twin(&mut self, $($arg: $ty),*) -> $ret {
            self.$body($($arg),*)
        }
    };
}
use with_avx2;

/// Flat `(source, destination)` offsets of a pattern's entries, for the update's copies.
struct PatternOffsets {
    a: Vec<(usize, usize)>,
    b: Vec<(usize, usize)>,
    q: Vec<(usize, usize)>,
    r: Vec<(usize, usize)>,
    s: Vec<(usize, usize)>,
}

impl PatternOffsets {
    fn new<const NX: usize, const NU: usize, const NS: usize>(p: &OcpPattern) -> Self {
        // From a matrix of `from` rows to one of `to` rows, column-major.
        let at = |from: usize, to: usize, symmetric: bool, entries: &[(usize, usize)]| {
            let mut v = Vec::with_capacity(2 * entries.len());
            for &(i, j) in entries {
                v.push((i + j * from, i + j * to));
                if symmetric && i != j {
                    v.push((i + j * from, j + i * to));
                }
            }
            v
        };
        Self {
            a: at(NX, NS, false, &p.a),
            b: at(NX, NS, false, &p.b),
            q: at(NX, NS, true, &p.q),
            r: at(NU, NU, true, &p.r),
            s: at(NU, NU, false, &p.s),
        }
    }
}

/// `dst[d] = src[s]` at each offset pair.
#[inline(always)]
fn copy_at(src: &[f64], dst: &mut [f64], at: &[(usize, usize)]) {
    for &(s, d) in at {
        dst[d] = src[s];
    }
}

/// The CSC structure of the (row, column) positions given (each once).
fn structure(nrows: usize, ncols: usize, nz: impl Iterator<Item = (usize, usize)>) -> CscPattern {
    CscPattern::from_entries(nrows, ncols, nz.map(|(i, j)| (i, j, 0)).collect())
}

/// `out = m · s` for an `s` whose non-zeros are at most at `nz`: each column of `out`
/// sums m's columns scaled by that column's entries, in order, in registers, over m's
/// rows at a fixed length the compiler vectorises. Skipping `s`'s structural zeros
/// changes no bit of a finite result.
#[inline(always)]
fn mul_sparse<const R: usize, const K: usize, const C: usize>(
    m: &Mx<R, K>,
    s: &Mx<K, C>,
    nz: &CscPattern,
    out: &mut Mx<R, C>,
) {
    let (m, s, o) = (m.as_slice(), s.as_slice(), out.as_mut_slice());
    for j in 0..C {
        let mut acc = [0.0; R];
        for &k in &nz.rowval[nz.colptr[j]..nz.colptr[j + 1]] {
            let v = s[j * K + k];
            let src: &[f64; R] = m[k * R..k * R + R].try_into().expect("column of m");
            for i in 0..R {
                acc[i] += src[i] * v;
            }
        }
        o[j * R..j * R + R].copy_from_slice(&acc);
    }
}

/// `out = xᵀ · y`: x transposed once into rows, then each column of `out` summed as in
/// [`mul_sparse`] (columns of xᵀ scaled by y's entries, at a fixed length the compiler
/// vectorises), in four partial sums over `k mod 4` added pairwise at the end: a
/// fraction of the dot products' instructions. (A sequential sum, as `mul_sparse`'s,
/// stalled one random rate-bounded QP of `rate_bounds_through_the_augmented_state` at a
/// KKT residual of 4e-9 instead of 1.3e-9 when it ran in the interior point.)
#[inline(always)]
fn tr_mul_blocked<const R: usize, const K: usize, const C: usize>(
    x: &Mx<K, R>,
    y: &Mx<K, C>,
    out: &mut Mx<R, C>,
) {
    let mut xt = [[0.0; R]; K];
    for (i, col) in x.as_slice().chunks_exact(K).enumerate() {
        for (k, v) in col.iter().enumerate() {
            xt[k][i] = *v;
        }
    }
    let (y, o) = (y.as_slice(), out.as_mut_slice());
    for j in 0..C {
        let mut acc = [[0.0; R]; 4];
        for k in 0..K {
            let v = y[j * K + k];
            let a = &mut acc[k % 4];
            for i in 0..R {
                a[i] += xt[k][i] * v;
            }
        }
        for i in 0..R {
            o[j * R + i] = (acc[0][i] + acc[1][i]) + (acc[2][i] + acc[3][i]);
        }
    }
}

/// `out = xᵀ · y` by [`tr_mul_blocked`] or by nalgebra's dot products (see the
/// factorisation for which, when).
#[inline(always)]
fn tr_mul_to<const R: usize, const K: usize, const C: usize>(
    blocked: bool,
    x: &Mx<K, R>,
    y: &Mx<K, C>,
    out: &mut Mx<R, C>,
) {
    if blocked {
        tr_mul_blocked(x, y, out);
    } else {
        x.tr_mul_to(y, out);
    }
}

/// The entry of `var` in a per-stage (inputs, states) pair.
#[inline(always)]
fn at<const NU: usize, const NS: usize>(u: &[Vx<NU>], x: &[Vx<NS>], var: Var) -> f64 {
    match var {
        Var::U(k, i) => u[k][i],
        Var::X(k, i) => x[k][i],
    }
}

/// Adds `v` to the entry of `var` in a per-stage (inputs, states) pair.
#[inline(always)]
fn add_at<const NU: usize, const NS: usize>(u: &mut [Vx<NU>], x: &mut [Vx<NS>], var: Var, v: f64) {
    match var {
        Var::U(k, i) => u[k][i] += v,
        Var::X(k, i) => x[k][i] += v,
    }
}

impl Ineq {
    /// `sign · (a v + a₂ v₂)` at (u, x).
    #[inline(always)]
    fn lhs<const NU: usize, const NS: usize>(&self, u: &[Vx<NU>], x: &[Vx<NS>]) -> f64 {
        self.g * at(u, x, self.var) + self.g2 * at(u, x, self.var2)
    }

    /// Adds `v` times the row's coefficients into a per-stage (inputs, states) pair.
    #[inline(always)]
    fn scatter<const NU: usize, const NS: usize>(
        &self,
        u: &mut [Vx<NU>],
        x: &mut [Vx<NS>],
        v: f64,
    ) {
        add_at(u, x, self.var, self.g * v);
        if self.g2 != 0.0 {
            add_at(u, x, self.var2, self.g2 * v);
        }
    }
}

/// The Riccati-structured interior-point backend.
pub struct RiccatiBackend<const NX: usize, const NU: usize, const NS: usize = NX> {
    n: usize,
    settings: QpSettings,
    nstage: usize,
    /// The structure set up, checked against every update.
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
    data: StageData<NU, NS>,
    ineq: Vec<Ineq>,
    /// Fixed inputs and their values: those the QP fixes (coinciding bounds, `fixed_qp`)
    /// and, during the active-set step, those guessed at a bound.
    fixed: Vec<[Option<f64>; NU]>,
    fixed_qp: Vec<[Option<f64>; NU]>,
    /// Active-set guess per input bound (same order as `ineq`), and how many guesses to
    /// try before the interior point.
    guess: Vec<bool>,
    guess_attempts: u32,
    by_active_set: bool,
    /// The inputs of the warm start, if one was given for this solve.
    warm_u: Vec<Vx<NU>>,
    /// The current iterate, the Newton step, the step kept while refining it, and the
    /// best interior-point iterate so far (with its score, see `interior_point`).
    it: Point<NU, NS>,
    step: Point<NU, NS>,
    saved: Point<NU, NS>,
    best: Point<NU, NS>,
    best_score: f64,
    /// The predictor's slack and multiplier steps, for the corrector: one per
    /// complementarity pair (an inequality, and a soft side's slack), so room for twice
    /// the inequalities.
    ds_aff: Vec<f64>,
    dlam_aff: Vec<f64>,
    /// The Newton system's right-hand side (the residuals at the iterate), and the
    /// residuals a refinement leaves, swapped in as right-hand sides.
    rhs: Residuals<NU, NS>,
    refine_rhs: Residuals<NU, NS>,
    /// Scratch gradients, per stage.
    gu: Vec<Vx<NU>>,
    gx: Vec<Vx<NS>>,
    fact: Factorisation<NU, NS>,
    // Output in Qp order.
    z_out: Vec<f64>,
    y_eq: Vec<f64>,
    y_in: Vec<f64>,
    warm: bool,
    /// The active-set recursions `prepare` spent on a guess that held for the provisional
    /// stage 0 (its factorisation kept for `feedback`), if one did.
    prepared: Option<u32>,
    /// Whether the last `feedback` was settled by that guess.
    prepared_held: Option<bool>,
    times: BackendTimes,
    /// The dual residual's scale when the last guess was accepted.
    dual_scale: f64,
}

/// The problem's data per stage, at the recursion's state size `NS`: dynamics
/// `x̃_{k+1} = a_k x̃_k + b_k u_k + c_k`, costs `½ x̃ᵀ q x̃ + uᵀ s x̃ + qvᵀ x̃` (stages 1..N)
/// and `½ uᵀ r u + rvᵀ u`.
struct StageData<const NU: usize, const NS: usize> {
    a: Vec<Mx<NS, NS>>,
    b: Vec<Mx<NS, NU>>,
    c: Vec<Vx<NS>>,
    q: Vec<Mx<NS, NS>>,
    /// `u_kᵀ s_k x̃_k` (k ≥ 1).
    s: Vec<Mx<NU, NS>>,
    r: Vec<Mx<NU, NU>>,
    qv: Vec<Vx<NS>>,
    rv: Vec<Vx<NU>>,
}

impl<const NU: usize, const NS: usize> StageData<NU, NS> {
    fn new(n: usize) -> Self {
        Self {
            a: vec![Mx::zeros(); n],
            b: vec![Mx::zeros(); n],
            c: vec![Vx::zeros(); n],
            q: vec![Mx::zeros(); n + 1],
            s: vec![Mx::zeros(); n],
            r: vec![Mx::zeros(); n],
            qv: vec![Vx::zeros(); n + 1],
            rv: vec![Vx::zeros(); n],
        }
    }
}

/// A primal-dual point, stage by stage: inputs u_0..u_{N−1}, states x_0..x_N, equality
/// multipliers y_0..y_N, per inequality its slack and multiplier, and per soft side its
/// slack variable σ with the slack `t` and multiplier `nu` of `σ ≥ 0` (zero for a hard
/// side). One type serves the iterate, the Newton step, the step kept while refining, and
/// the best iterate.
#[derive(Clone)]
struct Point<const NU: usize, const NS: usize> {
    u: Vec<Vx<NU>>,
    x: Vec<Vx<NS>>,
    y: Vec<Vx<NS>>,
    s: Vec<f64>,
    lam: Vec<f64>,
    sig: Vec<f64>,
    t: Vec<f64>,
    nu: Vec<f64>,
}

impl<const NU: usize, const NS: usize> Point<NU, NS> {
    fn new(n: usize, m_max: usize) -> Self {
        Self {
            u: vec![Vx::zeros(); n],
            x: vec![Vx::zeros(); n + 1],
            y: vec![Vx::zeros(); n + 1],
            s: Vec::with_capacity(m_max),
            lam: Vec::with_capacity(m_max),
            sig: Vec::with_capacity(m_max),
            t: Vec::with_capacity(m_max),
            nu: Vec::with_capacity(m_max),
        }
    }

    /// The per-inequality parts, each `m` long and zero.
    fn reset_bounds(&mut self, m: usize) {
        for v in [
            &mut self.s,
            &mut self.lam,
            &mut self.sig,
            &mut self.t,
            &mut self.nu,
        ] {
            v.clear();
            v.resize(m, 0.0);
        }
    }

    /// Copies `other` into `self` (same sizes up to the per-inequality parts).
    fn copy_from(&mut self, other: &Self) {
        self.u.copy_from_slice(&other.u);
        self.x.copy_from_slice(&other.x);
        self.y.copy_from_slice(&other.y);
        for (to, from) in [
            (&mut self.s, &other.s),
            (&mut self.lam, &other.lam),
            (&mut self.sig, &other.sig),
            (&mut self.t, &other.t),
            (&mut self.nu, &other.nu),
        ] {
            to.clear();
            to.extend_from_slice(from);
        }
    }
}

/// Residuals of the KKT conditions, or a right-hand side of the Newton system: dual
/// (inputs, states), dynamics, inequalities, complementarity, and per soft side the dual
/// residual of σ, the residual of `σ ≥ 0` and its complementarity.
struct Residuals<const NU: usize, const NS: usize> {
    d_u: Vec<Vx<NU>>,
    d_x: Vec<Vx<NS>>,
    e: Vec<Vx<NS>>,
    i: Vec<f64>,
    c: Vec<f64>,
    d_sig: Vec<f64>,
    t: Vec<f64>,
    c_t: Vec<f64>,
}

impl<const NU: usize, const NS: usize> Residuals<NU, NS> {
    fn new(n: usize, m_max: usize) -> Self {
        Self {
            d_u: vec![Vx::zeros(); n],
            d_x: vec![Vx::zeros(); n + 1],
            e: vec![Vx::zeros(); n + 1],
            i: Vec::with_capacity(m_max),
            c: Vec::with_capacity(m_max),
            d_sig: Vec::with_capacity(m_max),
            t: Vec::with_capacity(m_max),
            c_t: Vec::with_capacity(m_max),
        }
    }

    /// The per-inequality parts, each `m` long and zero.
    fn reset_bounds(&mut self, m: usize) {
        for v in [
            &mut self.i,
            &mut self.c,
            &mut self.d_sig,
            &mut self.t,
            &mut self.c_t,
        ] {
            v.clear();
            v.resize(m, 0.0);
        }
    }
}

/// The Riccati recursion's workspace: the barrier weights on the diagonal (and the
/// input–state coupling that rate bounds add), the value function `½ x̃ᵀ p x̃ + pvᵀ x̃` per
/// stage, the feedback `u = k x̃ + kv`, and the Cholesky factor of each input Hessian.
struct Factorisation<const NU: usize, const NS: usize> {
    wu: Vec<Vx<NU>>,
    wx: Vec<Vx<NS>>,
    cross: Vec<Mx<NU, NS>>,
    p: Vec<Mx<NS, NS>>,
    pv: Vec<Vx<NS>>,
    k: Vec<Mx<NU, NS>>,
    kv: Vec<Vx<NU>>,
    hchol: Vec<Mx<NU, NU>>,
    gux: Vec<Mx<NU, NS>>,
    /// Largest barrier weight λ/s.
    max_weight: f64,
}

impl<const NU: usize, const NS: usize> Factorisation<NU, NS> {
    fn new(n: usize) -> Self {
        Self {
            wu: vec![Vx::zeros(); n],
            wx: vec![Vx::zeros(); n + 1],
            cross: vec![Mx::zeros(); n],
            p: vec![Mx::zeros(); n + 1],
            pv: vec![Vx::zeros(); n + 1],
            k: vec![Mx::zeros(); n],
            kv: vec![Vx::zeros(); n],
            hchol: vec![Mx::zeros(); n],
            gux: vec![Mx::zeros(); n],
            max_weight: 0.0,
        }
    }
}

/// The sizes of the residuals at an iterate (∞-norms), and of the terms the dual one
/// sums, to judge it relatively.
#[derive(Debug, Clone, Copy)]
struct Norms {
    dual: f64,
    equality: f64,
    inequality: f64,
    mu: f64,
    dual_scale: f64,
}

impl<const NX: usize, const NU: usize, const NS: usize> RiccatiBackend<NX, NU, NS> {
    /// Sets up for problems of `ocp`'s structure and takes its values.
    ///
    /// # Errors
    /// [`QpError::Unsupported`] for rate rows with `NS = NX`, a stage cost coupling a state
    /// with an input, or an `NS` other than `NX` and `NX + NU`; [`QpError::Settings`].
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
        let augmented = NS == NX + NU;
        if NS != NX && !augmented {
            return bad(format!(
                "internal state size {NS} is neither {NX} nor {}",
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
        let zx = || vec![Vx::<NS>::zeros(); n + 1];
        let zu = || vec![Vx::<NU>::zeros(); n];
        Self {
            n,
            settings: *settings,
            nstage,
            has_cross: !pattern.s.is_empty(),
            a_nz: structure(NS, NS, pattern.a.iter().copied()),
            b_nz: structure(
                NS,
                NU,
                // The augmented state's copy of the inputs (`with_augmentation`).
                pattern
                    .b
                    .iter()
                    .copied()
                    .chain((0..NS - NX).map(|i| (NX + i, i))),
            ),
            copy: PatternOffsets::new::<NX, NU, NS>(&pattern),
            pattern,
            fixing: vec![false; rows.len()],
            slack_prices: vec![(0.0, 0.0); (n + 1) * nb],
            rows,
            data: StageData::new(n),
            ineq: Vec::with_capacity(m_max),
            fixed: vec![[None; NU]; n],
            fixed_qp: vec![[None; NU]; n],
            guess: Vec::with_capacity(m_max),
            guess_attempts: 3,
            by_active_set: false,
            warm_u: zu(),
            it: Point::new(n, m_max),
            step: Point::new(n, m_max),
            saved: Point::new(n, m_max),
            best: Point::new(n, m_max),
            best_score: f64::INFINITY,
            ds_aff: Vec::with_capacity(2 * m_max),
            dlam_aff: Vec::with_capacity(2 * m_max),
            rhs: Residuals::new(n, m_max),
            refine_rhs: Residuals::new(n, m_max),
            gu: zu(),
            gx: zx(),
            fact: Factorisation::new(n),
            z_out: vec![0.0; flat_n],
            y_eq: vec![0.0; flat_eq],
            y_in: vec![0.0; m_rows],
            warm: false,
            prepared: None,
            prepared_held: None,
            times: BackendTimes::default(),
            dual_scale: 0.0,
        }
        .with_augmentation()
        .with_values(ocp)
    }

    /// The augmented state's copy of the inputs, `x̃_{k+1}[NX + i] = u_k,i`: fixed, so
    /// written once (updates only write the entries the QP carries).
    fn with_augmentation(mut self) -> Self {
        for b in &mut self.data.b {
            for i in 0..NS - NX {
                b[(NX + i, i)] = 1.0;
            }
        }
        self
    }

    /// How many active-set guesses to try before the interior point (default 3; 0 runs
    /// the interior point alone).
    #[must_use]
    pub fn with_guess_attempts(mut self, attempts: u32) -> Self {
        self.guess_attempts = attempts;
        self
    }

    /// Whether the last solve was settled by the active-set step (else the interior point).
    #[must_use]
    pub fn solved_by_active_set(&self) -> bool {
        self.by_active_set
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
            if self.has_cross {
                v += self.it.u[k].dot(&(self.data.s[k] * self.it.x[k]));
            }
        }
        for k in 1..=self.n {
            v += 0.5 * self.it.x[k].dot(&(self.data.q[k] * self.it.x[k]))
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

    /// The whole solve (guesses, then the interior point), timed as the iterative solve.
    fn run(&mut self) -> (QpStatus, u32) {
        let start = Instant::now();
        let (tol, scale) = self.tolerance_and_scale();
        let attempt = self.active_set_step(tol, scale);
        self.by_active_set = attempt.is_some();
        let result = match attempt {
            Some(attempts) => (QpStatus::Solved, attempts),
            None => {
                self.fixed.copy_from_slice(&self.fixed_qp);
                self.interior_point(tol, scale)
            }
        };
        self.warm = false;
        self.times.solve_us += BackendTimes::since(start);
        result
    }

    /// (R u + r − Bᵀ y)_i at stage k: what a bound multiplier on u_k,i must balance.
    #[inline(always)]
    fn input_stationarity(&self, k: usize, i: usize) -> f64 {
        let mut v = self.data.r[k].row(i).dot(&self.it.u[k].transpose()) + self.data.rv[k][i]
            - self.data.b[k].column(i).dot(&self.it.y[k]);
        if self.has_cross {
            v += self.data.s[k].row(i).dot(&self.it.x[k].transpose());
        }
        v
    }
}

impl<const NX: usize, const NU: usize, const NS: usize> OcpBackend<NX, NU>
    for RiccatiBackend<NX, NU, NS>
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
        self.times.update_us += BackendTimes::since(start);
        done
    }

    fn warm_start(&mut self, z: &[f64]) {
        if z.len() != self.z_out.len() || z.iter().any(|v| !v.is_finite()) {
            return;
        }
        for k in 0..self.n {
            let base = k * self.nstage;
            self.warm_u[k] = Vx::from_column_slice(&z[base..base + NU]);
        }
        self.warm = true;
    }

    fn solve(&mut self) -> QpResult<'_> {
        self.prepared = None;
        self.prepared_held = None;
        let (status, iterations) = self.run();
        self.answer(status, iterations)
    }

    /// The active-set step with the provisional stage 0: with the guess accepted, its
    /// factorisation (the whole backward recursion of the matrices) is what `feedback`
    /// reuses.
    fn prepare(&mut self, ocp: &OcpQp<NX, NU>) -> Result<(), QpError> {
        self.prepare_dispatch(ocp)
    }

    /// One back-substitution and a forward pass from the new stage 0 when the prepared
    /// guess still holds; otherwise the whole solve (guesses again, then the interior
    /// point).
    fn feedback(&mut self, b0: &Vx<NX>) -> Result<QpResult<'_>, QpError> {
        self.feedback_dispatch(b0)
    }

    fn prepared_work_held(&self) -> Option<bool> {
        self.prepared_held
    }

    fn take_times(&mut self) -> BackendTimes {
        std::mem::take(&mut self.times)
    }
}

/// The real-time split's two halves, compiled for AVX2 where the CPU has it with
/// everything the active-set step and the feedback call ([`with_avx2`]).
impl<const NX: usize, const NU: usize, const NS: usize> RiccatiBackend<NX, NU, NS> {
    with_avx2!(fn prepare_dispatch / prepare_avx2 => prepare_portable(ocp: &OcpQp<NX, NU>) -> Result<(), QpError>);
    with_avx2!(fn feedback_dispatch / feedback_avx2 => feedback_portable(b0: &Vx<NX>) -> Result<QpResult<'_>, QpError>);

    #[inline(always)]
    fn prepare_portable(&mut self, ocp: &OcpQp<NX, NU>) -> Result<(), QpError> {
        self.prepared = None;
        self.update(ocp)?;
        let start = Instant::now();
        let (tol, scale) = self.tolerance_and_scale();
        self.prepared = self.active_set_step(tol, scale);
        self.times.backward_us += BackendTimes::since(start);
        Ok(())
    }

    #[inline(always)]
    fn feedback_portable(&mut self, b0: &Vx<NX>) -> Result<QpResult<'_>, QpError> {
        if !b0.iter().all(|v| v.is_finite()) {
            self.prepared = None;
            return Err(update_error("stage 0's affine term is not finite".into()));
        }
        let start = Instant::now();
        let mut dc = Vx::<NS>::zeros();
        dc.fixed_rows_mut::<NX>(0)
            .copy_from(&(b0 - self.data.c[0].fixed_rows::<NX>(0)));
        self.data.c[0].fixed_rows_mut::<NX>(0).copy_from(b0);
        let (tol, scale) = self.tolerance_and_scale();
        let held = match self.prepared.take() {
            Some(attempts) if self.correct_for_initial_state(&dc, tol, scale) => Some(attempts),
            _ => None,
        };
        self.times.forward_us += BackendTimes::since(start);
        self.prepared_held = Some(held.is_some());
        let (status, iterations) = match held {
            Some(attempts) => {
                self.by_active_set = true;
                self.warm = false;
                (QpStatus::Solved, attempts)
            }
            None => self.run(),
        };
        Ok(self.answer(status, iterations))
    }
}

impl<const NX: usize, const NU: usize, const NS: usize> RiccatiBackend<NX, NU, NS> {
    /// [`OcpBackend::update`]: the values of `ocp` into the backend's stages and rows.
    #[inline(always)]
    fn take_values(&mut self, ocp: &OcpQp<NX, NU>) -> Result<(), QpError> {
        self.prepared = None;
        if *ocp.pattern() != self.pattern {
            return Err(update_error("structure differs from set-up".into()));
        }
        let n = self.n;
        let c = &self.copy;
        // Q, R symmetric: the upper triangle is read and mirrored.
        for k in 0..n {
            self.data.r[k] = Mx::zeros();
            copy_at(
                ocp.stages[k].r.as_slice(),
                self.data.r[k].as_mut_slice(),
                &c.r,
            );
        }
        for k in 0..=n {
            self.data.q[k] = Mx::zeros();
        }
        for k in 1..n {
            let st = &ocp.stages[k];
            copy_at(st.q.as_slice(), self.data.q[k].as_mut_slice(), &c.q);
            copy_at(st.s.as_slice(), self.data.s[k].as_mut_slice(), &c.s);
        }
        for j in 0..NX {
            for i in 0..=j {
                let v = ocp.terminal.q[(i, j)];
                self.data.q[n][(i, j)] = v;
                self.data.q[n][(j, i)] = v;
            }
        }
        for k in 0..n {
            let st = &ocp.stages[k];
            if k > 0 {
                copy_at(st.a.as_slice(), self.data.a[k].as_mut_slice(), &c.a);
            }
            copy_at(st.b.as_slice(), self.data.b[k].as_mut_slice(), &c.b);
            // The augmented part of x̃ (if any) has no affine term and no linear cost.
            self.data.c[k].fixed_rows_mut::<NX>(0).copy_from(&st.c);
            self.data.rv[k] = st.rv;
            let qv = if k + 1 < n {
                &ocp.stages[k + 1].qv
            } else {
                &ocp.terminal.qv
            };
            self.data.qv[k + 1].fixed_rows_mut::<NX>(0).copy_from(qv);
        }
        // Bounds: coinciding bounds on an input fix it; every other finite side is an
        // inequality.
        for f in &mut self.fixed_qp {
            *f = [None; NU];
        }
        self.ineq.clear();
        let nb = self.pattern.bounded_states.len();
        let slack_prices = &mut self.slack_prices;
        for (row, r) in self.rows.iter().enumerate() {
            let var = r.var;
            let a = 1.0;
            let (var2, a2) = match r.second {
                Some(v) => (v, -1.0),
                None => (var, 0.0),
            };
            let (lo, hi) = match r.bounds {
                Bounds::Input(k, i) => (ocp.stages[k].u_lo[i], ocp.stages[k].u_hi[i]),
                Bounds::State(k, j) => ocp.state_bounds(k, j),
                Bounds::Rate(k, i) => ocp.rate_bounds(k, i),
            };
            if lo.is_nan() || hi.is_nan() {
                return Err(update_error(format!("bound row {row} is degenerate")));
            }
            let mut soft = |upper: bool| -> Result<Option<Soft>, QpError> {
                let (Some(i), Bounds::State(k, j)) = (r.soft, r.bounds) else {
                    return Ok(None);
                };
                let (linear, quadratic) = ocp.slack_prices(k, j);
                slack_prices[k * nb + j] = (linear, quadratic);
                let ok = |v: f64| v.is_finite() && v >= 0.0;
                if !(ok(linear) && ok(quadratic) && linear + quadratic > 0.0) {
                    return Err(update_error(format!(
                        "soft bound row {row}: slack prices ({linear}, {quadratic}) must be finite, non-negative and not both zero"
                    )));
                }
                Ok(Some(Soft {
                    col: ocp.slack_col(i, upper),
                    linear,
                    quadratic,
                }))
            };
            let zero_width =
                lo.is_finite() && hi.is_finite() && (hi - lo).abs() <= 1e-12 * (1.0 + hi.abs());
            self.fixing[row] = false;
            if let (Var::U(stage, i), None, true) = (var, r.second, zero_width) {
                self.fixed_qp[stage][i] = Some(0.5 * (lo + hi) / a);
                self.fixing[row] = true;
                continue;
            }
            if hi.is_finite() {
                self.ineq.push(Ineq {
                    var,
                    g: a,
                    var2,
                    g2: a2,
                    h: hi,
                    row,
                    upper: true,
                    soft: soft(true)?,
                });
            }
            if lo.is_finite() {
                self.ineq.push(Ineq {
                    var,
                    g: -a,
                    var2,
                    g2: -a2,
                    h: -lo,
                    row,
                    upper: false,
                    soft: soft(false)?,
                });
            }
        }
        Ok(())
    }
}

impl<const NX: usize, const NU: usize, const NS: usize> RiccatiBackend<NX, NU, NS> {
    /// The iterate in the flat layout, with the multipliers in the flat convention.
    #[inline(always)]
    fn answer(&mut self, status: QpStatus, iterations: u32) -> QpResult<'_> {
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

#[cfg(test)]
mod tests {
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
        for (k, st) in qp.stages.iter_mut().enumerate() {
            let seed = k as f64;
            st.a = Mx::identity() + filled::<4, 4>(seed) * 0.03;
            st.b = filled::<4, 2>(seed + 0.25) * 0.1;
            st.c = filled::<4, 1>(seed + 0.5) * 0.3;
            st.q = Mx::identity();
            st.r = Mx::identity() * 0.1;
            st.u_lo = Vx::repeat(-0.3);
            st.u_hi = Vx::repeat(0.3);
            st.x_hi[0] = 2.0;
        }
        qp.terminal.q = Mx::identity() * 10.0;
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
        let b0 = qp.stages[0].c + Vx::<4>::from_column_slice(&[0.02, -0.01, 0.01, 0.0]);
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
            let f = &be.fact;
            let mut v = Vec::new();
            for k in 0..be.n {
                v.extend(f.k[k].iter().chain(f.hchol[k].iter()).map(|x| x.to_bits()));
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
            dispatched.factor().expect("factored");
            portable.factor_portable().expect("factored");
            assert_eq!(dispatched.fact.max_weight > 0.0, weighted);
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
