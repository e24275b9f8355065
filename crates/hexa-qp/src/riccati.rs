//! A structure-exploiting QP backend for optimal-control problems: a primal-dual
//! interior-point method (Mehrotra predictor-corrector) whose Newton systems are solved by
//! a Riccati recursion over the stages, on fixed-size matrices.
//!
//! It accepts the [`Qp`] of an optimal-control problem in this layout (the one
//! `hexa-control`'s MPC writes), with `NX` states, `NU` inputs and horizon `N`:
//! ```text
//! variables   z = [u_0, x_1, u_1, x_2, …, u_{N−1}, x_N]      (x_0 is data, folded into b_0)
//! equalities  x_{k+1} − A_k x_k − B_k u_k = b_k              (rows k·NX … (k+1)·NX − 1)
//! cost        ½ Σ u_kᵀ R_k u_k + x_kᵀ Q_k x_k + linear terms (blocks within one stage)
//! bounds      lo ≤ a z_i ≤ hi on single variables             (a ≠ 0)
//! rate bounds lo ≤ a u_k,i + a' u_{k−1},i ≤ hi                (with NS = NX + NU only)
//! ```
//! A variable whose bounds coincide (a failed rotor) is fixed at that value and taken out
//! of the Newton systems, rather than squeezed between two barriers.
//!
//! The third type parameter `NS` is the state size the recursion runs on: `NX`, or
//! `NX + NU` for rate (slew) bounds, which couple consecutive stages: the state is then
//! augmented with the last input, `x̃_k = [x_k; u_{k−1}]` (dynamics `x̃_{k+1} = [A_k x_k +
//! B_k u_k + b_k; u_k]`), which makes each rate bound a bound on stage k alone whose barrier
//! couples `u_k` with `x̃_k`. The QP itself keeps its layout; other rows touching two
//! variables are refused at set-up.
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
//! Each iteration eliminates slacks and multipliers, leaving an equality-constrained LQ
//! problem with the barrier Hessian on the diagonal; the Riccati factorisation is done once
//! per iteration and its back-substitution twice (predictor and corrector). Cost per
//! iteration is linear in N. Convergence: primal, dual and complementarity residuals below
//! the tolerance (∞-norms, relative to 1 + the data's norms); "solved" is only ever
//! reported on those measured residuals.

use nalgebra::{SMatrix, SVector};

use crate::{Qp, QpBackend, QpError, QpResult, QpSettings, QpStatus};

/// Stage layout of the problem: horizon N (NX and NU are the backend's type parameters).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct OcpLayout {
    pub horizon: usize,
}

/// Which stage variable a QP column is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Var {
    /// u_k, component i
    U(usize, usize),
    /// x_k (k ≥ 1), component i
    X(usize, usize),
}

/// Where a Qp value goes.
#[derive(Debug, Clone, Copy)]
enum Slot {
    R(usize, usize, usize),
    Q(usize, usize, usize),
    /// −A_k[i, j] (the equality stores −A)
    A(usize, usize, usize),
    B(usize, usize, usize),
    /// The coefficient of x_{k+1} in its own row: must be 1.
    Identity,
}

/// The variables a bound row acts on, as slots into the Qp's C values: one, or for a
/// rate bound `a u_k,i + a' u_{k−1},i` two (the second is then the augmented state).
#[derive(Debug, Clone, Copy)]
struct Row {
    var: Var,
    slot: usize,
    second: Option<(Var, usize)>,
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
}

type Mx<const R: usize, const C: usize> = SMatrix<f64, R, C>;
type Vx<const R: usize> = SVector<f64, R>;

/// Solves `L Lᵀ X = B` in place for a lower-triangular `L` with a positive diagonal (a
/// Cholesky factor). Written out for the small fixed sizes here, where nalgebra's generic
/// triangular solves cost more in bookkeeping than in arithmetic.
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

/// The entry of `var` in a per-stage (inputs, states) pair.
fn at<const NU: usize, const NS: usize>(u: &[Vx<NU>], x: &[Vx<NS>], var: Var) -> f64 {
    match var {
        Var::U(k, i) => u[k][i],
        Var::X(k, i) => x[k][i],
    }
}

/// Adds `v` to the entry of `var` in a per-stage (inputs, states) pair.
fn add_at<const NU: usize, const NS: usize>(u: &mut [Vx<NU>], x: &mut [Vx<NS>], var: Var, v: f64) {
    match var {
        Var::U(k, i) => u[k][i] += v,
        Var::X(k, i) => x[k][i] += v,
    }
}

impl Ineq {
    /// `sign · (a v + a₂ v₂)` at (u, x).
    fn lhs<const NU: usize, const NS: usize>(&self, u: &[Vx<NU>], x: &[Vx<NS>]) -> f64 {
        self.g * at(u, x, self.var) + self.g2 * at(u, x, self.var2)
    }

    /// Adds `v` times the row's coefficients into a per-stage (inputs, states) pair.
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
    p_slots: Vec<Slot>,
    a_slots: Vec<Slot>,
    /// Per C row, and its (first) coefficient as last written.
    rows: Vec<Row>,
    coef: Vec<f64>,
    /// Rows whose coinciding bounds fix their input (not in `ineq`).
    fixing: Vec<bool>,
    // Problem data, per stage.
    a: Vec<Mx<NS, NS>>,
    b: Vec<Mx<NS, NU>>,
    c: Vec<Vx<NS>>,
    q: Vec<Mx<NS, NS>>,
    r: Vec<Mx<NU, NU>>,
    qv: Vec<Vx<NS>>,
    rv: Vec<Vx<NU>>,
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
    // Iterate.
    u: Vec<Vx<NU>>,
    x: Vec<Vx<NS>>,
    y: Vec<Vx<NS>>,
    s: Vec<f64>,
    lam: Vec<f64>,
    // Newton work.
    du: Vec<Vx<NU>>,
    dx: Vec<Vx<NS>>,
    dy: Vec<Vx<NS>>,
    ds: Vec<f64>,
    dlam: Vec<f64>,
    ds_aff: Vec<f64>,
    dlam_aff: Vec<f64>,
    rd_u: Vec<Vx<NU>>,
    rd_x: Vec<Vx<NS>>,
    re: Vec<Vx<NS>>,
    ri: Vec<f64>,
    rc: Vec<f64>,
    gu: Vec<Vx<NU>>,
    gx: Vec<Vx<NS>>,
    wu: Vec<Vx<NU>>,
    wx: Vec<Vx<NS>>,
    pm: Vec<Mx<NS, NS>>,
    pv: Vec<Vx<NS>>,
    kk: Vec<Mx<NU, NS>>,
    kv: Vec<Vx<NU>>,
    hchol: Vec<Mx<NU, NU>>,
    gux: Vec<Mx<NU, NS>>,
    /// Barrier coupling of u_k with x̃_k from rate bounds.
    cross: Vec<Mx<NU, NS>>,
    // Iterative refinement: the step before correction, and the residuals of the Newton
    // system it leaves, swapped in as right-hand sides.
    step_u: Vec<Vx<NU>>,
    step_x: Vec<Vx<NS>>,
    step_y: Vec<Vx<NS>>,
    step_s: Vec<f64>,
    step_l: Vec<f64>,
    res_u: Vec<Vx<NU>>,
    res_x: Vec<Vx<NS>>,
    res_e: Vec<Vx<NS>>,
    res_i: Vec<f64>,
    res_c: Vec<f64>,
    // Output in Qp order.
    z_out: Vec<f64>,
    y_eq: Vec<f64>,
    y_in: Vec<f64>,
    warm: bool,
    /// Largest barrier weight λ/s of the current factorisation.
    max_weight: f64,
    // The best interior-point iterate so far and its score (see `interior_point`).
    best_score: f64,
    best_u: Vec<Vx<NU>>,
    best_x: Vec<Vx<NS>>,
    best_y: Vec<Vx<NS>>,
    best_s: Vec<f64>,
    best_l: Vec<f64>,
}

impl<const NX: usize, const NU: usize, const NS: usize> RiccatiBackend<NX, NU, NS> {
    /// Reads the stage structure of `qp` (see the module docs).
    ///
    /// # Errors
    /// [`QpError::Structure`] when `qp` is not an optimal-control problem of this layout.
    pub fn new(qp: &Qp, layout: OcpLayout, settings: &QpSettings) -> Result<Self, QpError> {
        qp.validate()?;
        let n = layout.horizon;
        let nstage = NX + NU;
        let bad = |m: String| Err(QpError::Structure(format!("riccati backend: {m}")));
        if n == 0 || qp.n != n * nstage || qp.a.nrows != n * NX {
            return bad(format!(
                "{} variables and {} equality rows do not fit N = {n}",
                qp.n, qp.a.nrows
            ));
        }
        let var = |col: usize| -> Var {
            let (k, i) = (col / nstage, col % nstage);
            if i < NU {
                Var::U(k, i)
            } else {
                Var::X(k + 1, i - NU)
            }
        };
        let mut p_slots = Vec::with_capacity(qp.p.len());
        for (&i, &j) in qp.p.rows.iter().zip(&qp.p.cols) {
            p_slots.push(match (var(i), var(j)) {
                (Var::U(k, a), Var::U(l, b)) if k == l => Slot::R(k, a, b),
                (Var::X(k, a), Var::X(l, b)) if k == l => Slot::Q(k, a, b),
                _ => {
                    return bad(format!(
                        "cost entry ({i}, {j}) couples two stages or a state with an input"
                    ))
                }
            });
        }
        let mut a_slots = Vec::with_capacity(qp.a.len());
        for (&row, &col) in qp.a.rows.iter().zip(&qp.a.cols) {
            let (k, i) = (row / NX, row % NX);
            a_slots.push(match var(col) {
                Var::X(l, j) if l == k + 1 && j == i => Slot::Identity,
                Var::X(l, j) if l == k && k > 0 => Slot::A(k, i, j),
                Var::U(l, j) if l == k => Slot::B(k, i, j),
                _ => {
                    return bad(format!(
                        "equality entry ({row}, {col}) is not of x_(k+1) = A x_k + B u_k + b"
                    ))
                }
            });
        }
        let augmented = NS == NX + NU;
        if NS != NX && !augmented {
            return bad(format!(
                "internal state size {NS} is neither {NX} nor {}",
                NX + NU
            ));
        }
        let mut first: Vec<Option<(Var, usize)>> = vec![None; qp.c.nrows];
        let mut second: Vec<Option<(Var, usize)>> = vec![None; qp.c.nrows];
        for (slot, (&row, &col)) in qp.c.rows.iter().zip(&qp.c.cols).enumerate() {
            match (first[row], second[row]) {
                (None, _) => first[row] = Some((var(col), slot)),
                (Some(_), None) => second[row] = Some((var(col), slot)),
                _ => return bad(format!("bound row {row} touches more than two variables")),
            }
        }
        let mut rows = Vec::with_capacity(qp.c.nrows);
        for (row, (f, s2)) in first.iter().zip(&second).enumerate() {
            let Some((v1, slot1)) = *f else {
                return bad(format!("bound row {row} has no entry"));
            };
            let Some((v2, slot2)) = *s2 else {
                rows.push(Row {
                    var: v1,
                    slot: slot1,
                    second: None,
                });
                continue;
            };
            // Two entries: the same input in consecutive stages (a rate bound), which the
            // augmented state x̃_k = [x_k; u_{k−1}] turns into a bound on stage k alone.
            let rate = match (v1, v2) {
                (Var::U(k, i), Var::U(l, j)) if i == j && (k == l + 1 || l == k + 1) => {
                    let ((kc, sc), sp) = if k > l {
                        ((k, slot1), slot2)
                    } else {
                        ((l, slot2), slot1)
                    };
                    Some(Row {
                        var: Var::U(kc, i),
                        slot: sc,
                        second: Some((Var::X(kc, NX + i), sp)),
                    })
                }
                _ => None,
            };
            match rate {
                Some(r) if augmented => rows.push(r),
                Some(_) => {
                    return bad(format!(
                        "bound row {row} couples an input across stages: a rate bound needs the augmented backend RiccatiBackend<NX, NU, {{NX + NU}}>"
                    ))
                }
                None => {
                    return bad(format!(
                        "bound row {row} couples two variables other than one input in consecutive stages"
                    ))
                }
            }
        }
        let m_max = 2 * qp.c.nrows;
        let zx = || vec![Vx::<NS>::zeros(); n + 1];
        let zu = || vec![Vx::<NU>::zeros(); n];
        Ok(Self {
            n,
            settings: *settings,
            nstage,
            p_slots,
            a_slots,
            coef: vec![0.0; rows.len()],
            fixing: vec![false; rows.len()],
            rows,
            a: vec![Mx::zeros(); n],
            b: vec![Mx::zeros(); n],
            c: vec![Vx::zeros(); n],
            q: vec![Mx::zeros(); n + 1],
            r: vec![Mx::zeros(); n],
            qv: zx(),
            rv: zu(),
            ineq: Vec::with_capacity(m_max),
            fixed: vec![[None; NU]; n],
            fixed_qp: vec![[None; NU]; n],
            guess: Vec::with_capacity(m_max),
            guess_attempts: 3,
            by_active_set: false,
            warm_u: zu(),
            u: zu(),
            x: zx(),
            y: zx(),
            s: Vec::with_capacity(m_max),
            lam: Vec::with_capacity(m_max),
            du: zu(),
            dx: zx(),
            dy: zx(),
            ds: Vec::with_capacity(m_max),
            dlam: Vec::with_capacity(m_max),
            ds_aff: Vec::with_capacity(m_max),
            dlam_aff: Vec::with_capacity(m_max),
            rd_u: zu(),
            rd_x: zx(),
            re: zx(),
            ri: Vec::with_capacity(m_max),
            rc: Vec::with_capacity(m_max),
            gu: zu(),
            gx: zx(),
            wu: zu(),
            wx: zx(),
            pm: vec![Mx::zeros(); n + 1],
            pv: zx(),
            kk: vec![Mx::zeros(); n],
            kv: zu(),
            hchol: vec![Mx::zeros(); n],
            gux: vec![Mx::zeros(); n],
            cross: vec![Mx::zeros(); n],
            step_u: zu(),
            step_x: zx(),
            step_y: zx(),
            step_s: Vec::with_capacity(m_max),
            step_l: Vec::with_capacity(m_max),
            res_u: zu(),
            res_x: zx(),
            res_e: zx(),
            res_i: Vec::with_capacity(m_max),
            res_c: Vec::with_capacity(m_max),
            z_out: vec![0.0; qp.n],
            y_eq: vec![0.0; qp.a.nrows],
            y_in: vec![0.0; qp.c.nrows],
            warm: false,
            max_weight: 0.0,
            best_score: f64::INFINITY,
            best_u: zu(),
            best_x: zx(),
            best_y: zx(),
            best_s: Vec::with_capacity(m_max),
            best_l: Vec::with_capacity(m_max),
        }
        .with_values(qp)?)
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

    fn with_values(mut self, qp: &Qp) -> Result<Self, QpError> {
        self.update(qp)?;
        Ok(self)
    }

    /// Residuals at the current iterate; returns (dual, primal-eq, primal-ineq, μ, and the
    /// size of the terms the dual residual sums, to judge it relatively).
    fn residuals(&mut self) -> (f64, f64, f64, f64, f64) {
        let n = self.n;
        let mut dual_scale: f64 = 0.0;
        for k in 0..n {
            let (ru, bty) = (self.r[k] * self.u[k], self.b[k].tr_mul(&self.y[k]));
            dual_scale = dual_scale
                .max(ru.amax())
                .max(bty.amax())
                .max(self.rv[k].amax());
            self.rd_u[k] = ru + self.rv[k] - bty;
            let ax = if k > 0 {
                self.a[k] * self.x[k]
            } else {
                Vx::zeros()
            };
            self.re[k] = self.x[k + 1] - ax - self.b[k] * self.u[k] - self.c[k];
        }
        for k in 1..=n {
            let qx = self.q[k] * self.x[k];
            dual_scale = dual_scale
                .max(qx.amax())
                .max(self.y[k - 1].amax())
                .max(self.qv[k].amax());
            let mut v = qx + self.qv[k] + self.y[k - 1];
            if k < n {
                let aty = self.a[k].tr_mul(&self.y[k]);
                dual_scale = dual_scale.max(aty.amax());
                v -= aty;
            }
            self.rd_x[k] = v;
        }
        let mut comp = 0.0;
        for (j, e) in self.ineq.iter().enumerate() {
            self.ri[j] = e.lhs(&self.u, &self.x) + self.s[j] - e.h;
            e.scatter(&mut self.rd_u, &mut self.rd_x, self.lam[j]);
            comp += self.s[j] * self.lam[j];
        }
        for k in 0..n {
            for i in 0..NU {
                if self.fixed[k][i].is_some() {
                    self.rd_u[k][i] = 0.0;
                }
            }
        }
        let inf_u = |v: &[Vx<NU>]| v.iter().map(|x| x.amax()).fold(0.0, f64::max);
        let inf_x = |v: &[Vx<NS>]| v.iter().map(|x| x.amax()).fold(0.0, f64::max);
        let rd = inf_u(&self.rd_u).max(inf_x(&self.rd_x[1..]));
        let re = inf_x(&self.re[..n]);
        let ri = self.ri.iter().fold(0.0, |m: f64, v| m.max(v.abs()));
        let mu = if self.ineq.is_empty() {
            0.0
        } else {
            comp / self.ineq.len() as f64
        };
        (rd, re, ri, mu, dual_scale)
    }

    /// Riccati factorisation of the Newton system with barrier weights w = λ/s.
    fn factor(&mut self) -> Result<(), ()> {
        let n = self.n;
        for k in 0..n {
            self.wu[k] = Vx::zeros();
        }
        for k in 0..=n {
            self.wx[k] = Vx::zeros();
        }
        for k in 0..n {
            self.cross[k] = Mx::zeros();
        }
        self.max_weight = 0.0;
        for (j, e) in self.ineq.iter().enumerate() {
            let w = self.lam[j] / self.s[j];
            self.max_weight = self.max_weight.max(w);
            add_at(&mut self.wu, &mut self.wx, e.var, w * e.g * e.g);
            if e.g2 != 0.0 {
                add_at(&mut self.wu, &mut self.wx, e.var2, w * e.g2 * e.g2);
                // A rate bound couples u_k,i with the augmented state x̃_k[NX + i].
                if let (Var::U(k, i), Var::X(_, c)) = (e.var, e.var2) {
                    self.cross[k][(i, c)] += w * e.g * e.g2;
                }
            }
        }
        let mut p = self.q[n];
        for i in 0..NS {
            p[(i, i)] += self.wx[n][i];
        }
        self.pm[n] = p;
        for k in (0..n).rev() {
            let pb = self.pm[k + 1] * self.b[k];
            let mut hu = self.r[k] + self.b[k].tr_mul(&pb);
            for i in 0..NU {
                hu[(i, i)] += self.wu[k][i];
            }
            let mut gux = if k > 0 {
                pb.tr_mul(&self.a[k]) + self.cross[k]
            } else {
                Mx::zeros()
            };
            for i in 0..NU {
                if self.fixed[k][i].is_some() {
                    hu.row_mut(i).fill(0.0);
                    hu.column_mut(i).fill(0.0);
                    hu[(i, i)] = 1.0;
                    gux.row_mut(i).fill(0.0);
                }
            }
            let l = hu.cholesky().ok_or(())?.l();
            let mut kgain = -gux;
            chol_solve(&l, &mut kgain);
            self.hchol[k] = l;
            self.kk[k] = kgain;
            self.gux[k] = gux;
            if k > 0 {
                let pa = self.pm[k + 1] * self.a[k];
                let mut pk = self.q[k] + self.a[k].tr_mul(&pa) + gux.tr_mul(&kgain);
                for i in 0..NS {
                    pk[(i, i)] += self.wx[k][i];
                }
                self.pm[k] = (pk + pk.transpose()) * 0.5;
            }
        }
        Ok(())
    }

    /// Back-substitution for the current right-hand side (`self.rc` holds r_c); writes
    /// the full step into du, dx, dy, dlam, ds.
    fn solve_step(&mut self) {
        let n = self.n;
        // Gradient of the reduced problem: r_d + Gᵀ (W r_i − S⁻¹ r_c).
        for k in 0..n {
            self.gu[k] = self.rd_u[k];
        }
        for k in 1..=n {
            self.gx[k] = self.rd_x[k];
        }
        for (j, e) in self.ineq.iter().enumerate() {
            let w = self.lam[j] / self.s[j];
            e.scatter(
                &mut self.gu,
                &mut self.gx,
                w * self.ri[j] - self.rc[j] / self.s[j],
            );
        }
        for k in 0..n {
            for i in 0..NU {
                if self.fixed[k][i].is_some() {
                    self.gu[k][i] = 0.0;
                }
            }
        }
        // Backward: value function gradient p_k; affine term of the step dynamics −r_e.
        self.pv[n] = self.gx[n];
        for k in (0..n).rev() {
            let cbar = -self.re[k];
            let t = self.pm[k + 1] * cbar + self.pv[k + 1];
            let mut hu_rhs = self.gu[k] + self.b[k].tr_mul(&t);
            for i in 0..NU {
                if self.fixed[k][i].is_some() {
                    hu_rhs[i] = 0.0;
                }
            }
            // k_k = −H_u⁻¹ h_u with H_u = L Lᵀ.
            let mut kv = -hu_rhs;
            chol_solve(&self.hchol[k], &mut kv);
            self.kv[k] = kv;
            if k > 0 {
                self.pv[k] = self.gx[k] + self.a[k].tr_mul(&t) + self.gux[k].tr_mul(&kv);
            }
        }
        // Forward.
        self.dx[0] = Vx::zeros();
        for k in 0..n {
            self.du[k] = self.kk[k] * self.dx[k] + self.kv[k];
            let ax = if k > 0 {
                self.a[k] * self.dx[k]
            } else {
                Vx::zeros()
            };
            self.dx[k + 1] = ax + self.b[k] * self.du[k] - self.re[k];
        }
        // Multipliers and slacks of the bounds, then Gᵀ Δλ (gu and gx are free now; only
        // the state part is used).
        for k in 0..n {
            self.gu[k] = Vx::zeros();
        }
        for k in 1..=n {
            self.gx[k] = Vx::zeros();
        }
        for (j, e) in self.ineq.iter().enumerate() {
            let w = self.lam[j] / self.s[j];
            self.dlam[j] = w * (e.lhs(&self.du, &self.dx) + self.ri[j]) - self.rc[j] / self.s[j];
            self.ds[j] = -(self.rc[j] + self.s[j] * self.dlam[j]) / self.lam[j];
            e.scatter(&mut self.gu, &mut self.gx, self.dlam[j]);
        }
        // Equality multipliers from the states' stationarity, run backward without the
        // barrier terms: Δy_{k−1} = A_kᵀ Δy_k − (Q_k Δx_k + r_d,x + Gᵀ Δλ). The costate form
        // −(P Δx + p) would subtract numbers carrying barrier weights of 1e10 near the end.
        for k in (1..=n).rev() {
            let mut v = -(self.q[k] * self.dx[k] + self.rd_x[k] + self.gx[k]);
            if k < n {
                v += self.a[k].tr_mul(&self.dy[k]);
            }
            self.dy[k - 1] = v;
        }
    }

    /// One step of iterative refinement of the last solve: the residual of the full
    /// (unreduced) Newton system for the step found, solved for with the same
    /// factorisation and subtracted. Near the end the barrier weights reach 1e10 and the
    /// reduced solve alone leaves residuals of ~1e-8; one refinement takes them to
    /// round-off.
    fn refine(&mut self) {
        let n = self.n;
        // Residuals of: H Δz + Eᵀ Δy + Gᵀ Δλ = −r_d, E Δz = −r_e, G Δz + Δs = −r_i,
        // Λ Δs + S Δλ = −r_c, for the step in du, dx, dy, dlam, ds.
        for k in 0..n {
            self.res_u[k] = self.r[k] * self.du[k] - self.b[k].tr_mul(&self.dy[k]) + self.rd_u[k];
            let ax = if k > 0 {
                self.a[k] * self.dx[k]
            } else {
                Vx::zeros()
            };
            self.res_e[k] = self.dx[k + 1] - ax - self.b[k] * self.du[k] + self.re[k];
        }
        for k in 1..=n {
            let mut v = self.q[k] * self.dx[k] + self.dy[k - 1] + self.rd_x[k];
            if k < n {
                v -= self.a[k].tr_mul(&self.dy[k]);
            }
            self.res_x[k] = v;
        }
        for (j, e) in self.ineq.iter().enumerate() {
            e.scatter(&mut self.res_u, &mut self.res_x, self.dlam[j]);
            self.res_i[j] = e.lhs(&self.du, &self.dx) + self.ds[j] + self.ri[j];
            self.res_c[j] = self.lam[j] * self.ds[j] + self.s[j] * self.dlam[j] + self.rc[j];
        }
        for k in 0..n {
            for i in 0..NU {
                if self.fixed[k][i].is_some() {
                    self.res_u[k][i] = 0.0;
                }
            }
        }
        // Keep the step, solve for the correction with the residuals as right-hand sides.
        self.step_u.copy_from_slice(&self.du);
        self.step_x.copy_from_slice(&self.dx);
        self.step_y.copy_from_slice(&self.dy);
        self.step_s.copy_from_slice(&self.ds);
        self.step_l.copy_from_slice(&self.dlam);
        self.swap_rhs();
        self.solve_step();
        self.swap_rhs();
        for k in 0..n {
            self.du[k] = self.step_u[k] - self.du[k];
            self.dy[k] = self.step_y[k] - self.dy[k];
        }
        for k in 1..=n {
            self.dx[k] = self.step_x[k] - self.dx[k];
        }
        for j in 0..self.ineq.len() {
            self.ds[j] = self.step_s[j] - self.ds[j];
            self.dlam[j] = self.step_l[j] - self.dlam[j];
        }
    }

    fn swap_rhs(&mut self) {
        std::mem::swap(&mut self.rd_u, &mut self.res_u);
        std::mem::swap(&mut self.rd_x, &mut self.res_x);
        std::mem::swap(&mut self.re, &mut self.res_e);
        std::mem::swap(&mut self.ri, &mut self.res_i);
        std::mem::swap(&mut self.rc, &mut self.res_c);
    }

    /// Largest step in (0, 1] keeping s and λ positive (fraction to the boundary τ).
    fn max_step(s: &[f64], ds: &[f64], lam: &[f64], dlam: &[f64], tau: f64) -> f64 {
        let mut a: f64 = 1.0;
        for j in 0..s.len() {
            if ds[j] < 0.0 {
                a = a.min(-tau * s[j] / ds[j]);
            }
            if dlam[j] < 0.0 {
                a = a.min(-tau * lam[j] / dlam[j]);
            }
        }
        a
    }

    fn objective(&self) -> f64 {
        let mut v = 0.0;
        for k in 0..self.n {
            v += 0.5 * self.u[k].dot(&(self.r[k] * self.u[k])) + self.rv[k].dot(&self.u[k]);
        }
        for k in 1..=self.n {
            v += 0.5 * self.x[k].dot(&(self.q[k] * self.x[k])) + self.qv[k].dot(&self.x[k]);
        }
        v
    }

    /// Initial point: the equality-constrained minimiser (no bounds) or the warm start,
    /// with fixed inputs at their values and slacks pushed inside.
    fn initialise(&mut self) {
        let n = self.n;
        for k in 0..n {
            self.u[k] = if self.warm {
                self.warm_u[k]
            } else {
                Vx::zeros()
            };
        }
        for k in 0..n {
            for i in 0..NU {
                if let Some(v) = self.fixed[k][i] {
                    self.u[k][i] = v;
                }
            }
        }
        // Make the dynamics hold exactly by a forward pass from the inputs.
        for k in 0..n {
            let ax = if k > 0 {
                self.a[k] * self.x[k]
            } else {
                Vx::zeros()
            };
            self.x[k + 1] = ax + self.b[k] * self.u[k] + self.c[k];
        }
        for k in 0..=n {
            self.y[k] = Vx::zeros();
        }
        self.s.clear();
        self.lam.clear();
        for e in &self.ineq {
            let slack = e.h - e.lhs(&self.u, &self.x);
            self.s.push(slack.max(1.0));
            self.lam.push(1.0);
        }
        let m = self.ineq.len();
        for v in [
            &mut self.ds,
            &mut self.dlam,
            &mut self.ds_aff,
            &mut self.dlam_aff,
            &mut self.ri,
            &mut self.rc,
            &mut self.step_s,
            &mut self.step_l,
            &mut self.res_i,
            &mut self.res_c,
        ] {
            v.clear();
            v.resize(m, 0.0);
        }
    }

    fn run(&mut self) -> (QpStatus, u32) {
        let tol = self.settings.eps_abs.max(1e-14);
        let mut scale = 1.0;
        for k in 0..self.n {
            scale = f64::max(scale, self.c[k].amax());
        }
        for e in &self.ineq {
            scale = scale.max(e.h.abs());
        }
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
        result
    }

    /// (R u + r − Bᵀ y)_i at stage k: what a bound multiplier on u_k,i must balance.
    fn input_stationarity(&self, k: usize, i: usize) -> f64 {
        self.r[k].row(i).dot(&self.u[k].transpose()) + self.rv[k][i]
            - self.b[k].column(i).dot(&self.y[k])
    }

    /// The exact active-set step of the module docs. Returns the number of recursions
    /// spent if a guess passed every KKT check (iterate, slacks and multipliers set), or
    /// `None` to hand over to the interior point.
    fn active_set_step(&mut self, tol: f64, scale: f64) -> Option<u32> {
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
                self.u[k] = Vx::from_fn(|i, _| self.fixed[k][i].unwrap_or(0.0));
                let ax = if k > 0 {
                    self.a[k] * self.x[k]
                } else {
                    Vx::zeros()
                };
                self.x[k + 1] = ax + self.b[k] * self.u[k] + self.c[k];
            }
            for k in 0..=n {
                self.y[k] = Vx::zeros();
            }
            self.residuals();
            if self.factor().is_err() {
                break;
            }
            self.solve_step();
            for k in 0..n {
                self.u[k] += self.du[k];
                self.x[k + 1] += self.dx[k + 1];
                self.y[k] += self.dy[k];
            }
            let (rd, re, _, _, dual_scale) = self.residuals();
            if !(rd <= tol * (1.0 + dual_scale) && re <= tol * scale) {
                break;
            }
            let (mut changed, mut hopeless) = (false, false);
            for (j, e) in ineq.iter().enumerate() {
                let violated = e.lhs(&self.u, &self.x) - e.h > tol * scale;
                match (e.var, self.guess[j]) {
                    // Rate bounds and state bounds cannot be fixed here: the interior
                    // point's job.
                    _ if e.g2 != 0.0 => hopeless |= violated,
                    (Var::U(k, i), true) => {
                        // A guessed row holds with equality by construction; anything
                        // else is a conflict no guess can mend.
                        hopeless |= (e.lhs(&self.u, &self.x) - e.h).abs() > tol * scale;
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
        self.s.clear();
        self.lam.clear();
        for (j, e) in self.ineq.iter().enumerate() {
            self.s.push((e.h - e.lhs(&self.u, &self.x)).max(0.0));
            self.lam.push(match (e.var, self.guess[j]) {
                (Var::U(k, i), true) => (-self.input_stationarity(k, i) / e.g).max(0.0),
                _ => 0.0,
            });
        }
        Some(attempts)
    }

    fn interior_point(&mut self, tol: f64, scale: f64) -> (QpStatus, u32) {
        self.initialise();
        let m = self.ineq.len().max(1) as f64;
        // The best iterate so far, by its worst residual in units of its tolerance: near
        // the end, barrier weights of 1e12 and more can make the last iterates worse than
        // an earlier one, which is then the answer (at reduced accuracy, if within 1e3).
        self.best_score = f64::INFINITY;
        let mut status = QpStatus::MaxIterations;
        let mut iterations = self.settings.max_iter;
        for it in 0..self.settings.max_iter {
            let (rd, re, ri, mu, dual_scale) = self.residuals();
            if ![rd, re, ri, mu].iter().all(|v| v.is_finite()) {
                (status, iterations) = (QpStatus::NumericalError, it);
                break;
            }
            // Primal residuals relative to the data (b, bounds), the dual one relative to
            // the terms it sums (as Clarabel does), complementarity to the data.
            // μ two orders below the residuals: with weakly weighted inputs the first moves
            // are the least determined part of the answer, and they follow μ most.
            let score = f64::max(
                (rd / (1.0 + dual_scale)).max(re / scale).max(ri / scale),
                mu / (1e-2 * scale),
            ) / tol;
            if score <= 1.0 {
                return (QpStatus::Solved, it);
            }
            if score < self.best_score {
                self.save_best(score);
            }
            if self.factor().is_err() {
                (status, iterations) = (QpStatus::NumericalError, it);
                break;
            }
            // Predictor (affine scaling).
            for j in 0..self.ineq.len() {
                self.rc[j] = self.s[j] * self.lam[j];
            }
            // Refinement pays only once barrier weights are large enough to cost accuracy.
            let refine = self.max_weight > 1e6;
            self.solve_step();
            if refine {
                self.refine();
            }
            let a_aff = Self::max_step(&self.s, &self.ds, &self.lam, &self.dlam, 1.0);
            let mut mu_aff = 0.0;
            for j in 0..self.ineq.len() {
                mu_aff += (self.s[j] + a_aff * self.ds[j]) * (self.lam[j] + a_aff * self.dlam[j]);
            }
            mu_aff /= m;
            let sigma = if mu > 0.0 {
                (mu_aff / mu).clamp(0.0, 1.0).powi(3)
            } else {
                0.0
            };
            self.ds_aff.copy_from_slice(&self.ds);
            self.dlam_aff.copy_from_slice(&self.dlam);
            // Corrector.
            for j in 0..self.ineq.len() {
                self.rc[j] =
                    self.s[j] * self.lam[j] + self.ds_aff[j] * self.dlam_aff[j] - sigma * mu;
            }
            self.solve_step();
            if refine {
                self.refine();
            }
            let alpha = Self::max_step(&self.s, &self.ds, &self.lam, &self.dlam, 0.995);
            for k in 0..self.n {
                self.u[k] += self.du[k] * alpha;
                self.x[k + 1] += self.dx[k + 1] * alpha;
                self.y[k] += self.dy[k] * alpha;
            }
            for j in 0..self.ineq.len() {
                self.s[j] += alpha * self.ds[j];
                self.lam[j] += alpha * self.dlam[j];
            }
            if alpha < 1e-10 {
                (status, iterations) = (QpStatus::NumericalError, it + 1);
                break;
            }
        }
        if self.best_score <= 1e3 {
            self.restore_best();
            status = QpStatus::AlmostSolved;
        }
        (status, iterations)
    }

    fn save_best(&mut self, score: f64) {
        self.best_score = score;
        self.best_u.copy_from_slice(&self.u);
        self.best_x.copy_from_slice(&self.x);
        self.best_y.copy_from_slice(&self.y);
        self.best_s.clear();
        self.best_s.extend_from_slice(&self.s);
        self.best_l.clear();
        self.best_l.extend_from_slice(&self.lam);
    }

    fn restore_best(&mut self) {
        self.u.copy_from_slice(&self.best_u);
        self.x.copy_from_slice(&self.best_x);
        self.y.copy_from_slice(&self.best_y);
        self.s.copy_from_slice(&self.best_s);
        self.lam.copy_from_slice(&self.best_l);
    }
}

impl<const NX: usize, const NU: usize, const NS: usize> QpBackend for RiccatiBackend<NX, NU, NS> {
    fn name(&self) -> &'static str {
        "riccati"
    }

    fn update(&mut self, qp: &Qp) -> Result<(), QpError> {
        if qp.p_val.len() != self.p_slots.len()
            || qp.a_val.len() != self.a_slots.len()
            || qp.c.len() != qp.c_val.len()
            || qp.c.nrows != self.rows.len()
        {
            return Err(QpError::Update("structure differs from set-up".into()));
        }
        let n = self.n;
        for k in 0..n {
            self.r[k] = Mx::zeros();
        }
        for k in 0..=n {
            self.q[k] = Mx::zeros();
        }
        for (slot, &v) in self.p_slots.iter().zip(&qp.p_val) {
            match *slot {
                Slot::R(k, a, b) => {
                    self.r[k][(a, b)] = v;
                    self.r[k][(b, a)] = v;
                }
                Slot::Q(k, a, b) => {
                    self.q[k][(a, b)] = v;
                    self.q[k][(b, a)] = v;
                }
                _ => {}
            }
        }
        for (slot, &v) in self.a_slots.iter().zip(&qp.a_val) {
            match *slot {
                Slot::A(k, i, j) => self.a[k][(i, j)] = -v,
                Slot::B(k, i, j) => self.b[k][(i, j)] = -v,
                Slot::Identity if v != 1.0 => {
                    return Err(QpError::Update(
                        "riccati backend: x_(k+1) must have coefficient 1".into(),
                    ))
                }
                _ => {}
            }
        }
        // Augmented state: x̃_{k+1}[NX + i] = u_k,i.
        for k in 0..n {
            for i in 0..NS - NX {
                self.b[k][(NX + i, i)] = 1.0;
            }
        }
        for k in 0..n {
            // The augmented part of x̃ (if any) has no affine term and no linear cost.
            self.c[k]
                .fixed_rows_mut::<NX>(0)
                .copy_from_slice(&qp.b[k * NX..(k + 1) * NX]);
            let base = k * self.nstage;
            self.rv[k] = Vx::from_column_slice(&qp.q[base..base + NU]);
            self.qv[k + 1]
                .fixed_rows_mut::<NX>(0)
                .copy_from_slice(&qp.q[base + NU..base + self.nstage]);
        }
        // Bounds: coinciding bounds on an input fix it; every other finite side is an
        // inequality.
        for f in &mut self.fixed_qp {
            *f = [None; NU];
        }
        self.ineq.clear();
        for (row, r) in self.rows.iter().enumerate() {
            let var = r.var;
            let a = qp.c_val[r.slot];
            self.coef[row] = a;
            let (var2, a2) = match r.second {
                Some((v, slot)) => (v, qp.c_val[slot]),
                None => (var, 0.0),
            };
            let (lo, hi) = (qp.lo[row], qp.hi[row]);
            if a == 0.0 || lo.is_nan() || hi.is_nan() {
                return Err(QpError::Update(format!(
                    "riccati backend: bound row {row} is degenerate"
                )));
            }
            let zero_width = (hi - lo).abs() <= 1e-12 * (1.0 + hi.abs());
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
                });
            }
        }
        Ok(())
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
        let (status, iterations) = self.run();
        let n = self.n;
        for k in 0..n {
            let base = k * self.nstage;
            self.z_out[base..base + NU].copy_from_slice(self.u[k].as_slice());
            self.z_out[base + NU..base + self.nstage]
                .copy_from_slice(&self.x[k + 1].as_slice()[..NX]);
            self.y_eq[k * NX..(k + 1) * NX].copy_from_slice(&self.y[k].as_slice()[..NX]);
        }
        self.y_in.fill(0.0);
        for (j, e) in self.ineq.iter().enumerate() {
            // Qp convention: y_in = λ_upper − λ_lower; our g carries the side's sign.
            let l = self.lam[j];
            self.y_in[e.row] += if e.upper { l } else { -l };
        }
        // A row that fixes its input: its multiplier is what the input's stationarity
        // leaves over after the other bounds on it (gu, gx are free here).
        for k in 0..n {
            self.gu[k] = Vx::zeros();
        }
        for (j, e) in self.ineq.iter().enumerate() {
            e.scatter(&mut self.gu, &mut self.gx, self.lam[j]);
        }
        for (row, r) in self.rows.iter().enumerate() {
            if let (Var::U(stage, i), true) = (r.var, self.fixing[row]) {
                let rest = self.input_stationarity(stage, i) + self.gu[stage][i];
                self.y_in[row] = -rest / self.coef[row];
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
