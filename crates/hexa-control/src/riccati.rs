//! Riccati equations and LQR gains, as pure functions (the controller wrapper lives in
//! [`crate::lqr`]). Sign convention: `u = −K x`.
//!
//! - Discrete (DARE): `P = Aᵀ P A − Aᵀ P B (R + Bᵀ P B)⁻¹ Bᵀ P A + Q`,
//!   `K = (R + Bᵀ P B)⁻¹ Bᵀ P A`. Solved by the structure-preserving doubling algorithm
//!   (SDA): only LU solves, quadratic convergence, and no trouble with the unit
//!   eigenvalues the hover model has (integrators) or with a rank-deficient B (six rotors,
//!   four wrench directions), as long as (A, B) is stabilisable and (A, Q) detectable.
//!   Generic over nalgebra dimensions so the MPC's per-step terminal cost stays on the
//!   stack (no allocation) at 12 × 12.
//! - Continuous (CARE): `Aᵀ P + P A − P B R⁻¹ Bᵀ P + Q = 0`, `K = R⁻¹ Bᵀ P`. Solved once
//!   at set-up with faer: the matrix sign function of the Hamiltonian
//!   `H = [[A, −B R⁻¹ Bᵀ], [−Q, −Aᵀ]]` (Newton iteration with determinant scaling), then
//!   `[W₁₂; W₂₂ + I] P = −[W₁₁ + I; W₂₁]` in the least-squares sense.

use nalgebra::allocator::Allocator;
use nalgebra::{DMatrix, DefaultAllocator, Dim, DimMin, OMatrix};
use thiserror::Error;

/// Why a Riccati solve gave no answer.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum RiccatiError {
    /// R is not symmetric positive definite.
    #[error("R is not symmetric positive definite")]
    RNotPositiveDefinite,
    /// A weight matrix that must be symmetric is not (the solvers read one triangle).
    #[error("{name} is not symmetric: |{name}[{row},{col}] - {name}[{col},{row}]| = {gap:e}")]
    NotSymmetric {
        /// Which argument ("Q" or "R").
        name: &'static str,
        /// The worst pair's row.
        row: usize,
        /// Its column.
        col: usize,
        /// How far apart the pair is.
        gap: f64,
    },
    /// A matrix the iteration inverts is singular.
    #[error("singular matrix in the iteration (is (A, B) stabilisable and (A, Q) detectable?)")]
    Singular,
    /// The iteration limit was reached.
    #[error("no convergence after {iterations} iterations (relative change {change:e})")]
    NoConvergence {
        /// Iterations taken.
        iterations: usize,
        /// The last relative change of the iterate.
        change: f64,
    },
    /// The solution has a NaN or infinite entry.
    #[error("non-finite entry in the Riccati solution")]
    NonFinite,
}

/// Relative change at which the iterations stop.
pub const RICCATI_TOL: f64 = 1e-13;
/// Predicted relative error of the DARE iterate at which SDA stops early (see [`dare`]).
const PREDICTED_TOL: f64 = 1e-12;
const MAX_ITER: usize = 100;

/// Refuses a matrix that is not symmetric to rounding (`1e-12` of its largest entry): a
/// Cholesky factor reads one triangle, so `[[1, 5], [0, 1]]` would pass for the identity.
fn symmetric<R: Dim, C: Dim>(name: &'static str, m: &OMatrix<f64, R, C>) -> Result<(), RiccatiError>
where
    DefaultAllocator: Allocator<R, C>,
{
    let scale = m.iter().fold(0.0f64, |a, v| a.max(v.abs()));
    let n = m.nrows().min(m.ncols());
    let mut worst = (0, 0, 0.0f64);
    for j in 0..m.ncols() {
        for i in 0..m.nrows() {
            let gap = if i < n && j < n {
                (m[(i, j)] - m[(j, i)]).abs()
            } else {
                f64::INFINITY
            };
            if !(gap <= worst.2) {
                worst = (i, j, gap);
            }
        }
    }
    if !(worst.2 <= 1e-12 * scale) {
        let (row, col, gap) = worst;
        return Err(RiccatiError::NotSymmetric {
            name,
            row,
            col,
            gap,
        });
    }
    Ok(())
}

/// Stabilising solution of the DARE (see the module docs).
///
/// # Errors
/// [`RiccatiError`] when Q or R is not symmetric, R is not positive definite or the
/// iteration fails.
pub fn dare<N, M>(
    a: &OMatrix<f64, N, N>,
    b: &OMatrix<f64, N, M>,
    q: &OMatrix<f64, N, N>,
    r: &OMatrix<f64, M, M>,
) -> Result<OMatrix<f64, N, N>, RiccatiError>
where
    N: Dim + DimMin<N, Output = N>,
    M: Dim,
    DefaultAllocator: Allocator<N, N> + Allocator<N, M> + Allocator<M, M> + Allocator<M, N>,
    DefaultAllocator: Allocator<N> + Allocator<M>,
{
    let (n, _) = a.shape_generic();
    symmetric("Q", q)?;
    symmetric("R", r)?;
    let chol = r
        .clone()
        .cholesky()
        .ok_or(RiccatiError::RNotPositiveDefinite)?;
    // G = B R⁻¹ Bᵀ
    let rinv_bt = chol.solve(&b.transpose());
    let mut g = b * rinv_bt;
    let mut ak = a.clone();
    let mut h = q.clone();
    let eye = OMatrix::<f64, N, N>::identity_generic(n, n);
    let mut last_change = f64::INFINITY;
    for it in 0..MAX_ITER {
        let w = &eye + &g * &h;
        let lu = w.lu();
        let winv_a = lu.solve(&ak).ok_or(RiccatiError::Singular)?;
        let at = ak.transpose();
        let h_next = &h + &at * (&h * &winv_a);
        // Largest entries by a fold over the contiguous values (nalgebra's matrix iterator
        // took a fifth of each iteration here).
        let (hn, hv) = (h_next.as_slice(), h.as_slice());
        let step = hn
            .iter()
            .zip(hv)
            .fold(0.0, |m: f64, (a, b)| m.max((a - b).abs()));
        let size = hn.iter().fold(0.0, |m: f64, a| m.max(a.abs()));
        let change = step / size.max(f64::MIN_POSITIVE);
        h = h_next;
        if !change.is_finite() {
            return Err(RiccatiError::NonFinite);
        }
        // SDA converges quadratically: once the changes are small, the error of the new
        // iterate is about c·change² with c = change / last_change², measured. Stopping
        // when that prediction is below PREDICTED_TOL saves the one or two iterations
        // that would only confirm it (1.6e-13 measured where 1.1e-13 was predicted).
        let predicted = change / (last_change * last_change) * change * change;
        if change < RICCATI_TOL || (change < 1e-5 && predicted < PREDICTED_TOL) {
            let p = (&h + h.transpose()) * 0.5;
            return Ok(p);
        }
        last_change = change;
        let winv_g = lu.solve(&g).ok_or(RiccatiError::Singular)?;
        g = &g + &ak * winv_g * at;
        ak = &ak * winv_a;
        if it + 1 == MAX_ITER {
            return Err(RiccatiError::NoConvergence {
                iterations: MAX_ITER,
                change,
            });
        }
    }
    unreachable!("the loop returns")
}

/// Discrete LQR gain for a DARE solution P: `K = (R + Bᵀ P B)⁻¹ Bᵀ P A`.
///
/// # Errors
/// [`RiccatiError`] when R is not symmetric or `R + Bᵀ P B` is not positive definite.
pub fn dlqr_gain<N, M>(
    a: &OMatrix<f64, N, N>,
    b: &OMatrix<f64, N, M>,
    r: &OMatrix<f64, M, M>,
    p: &OMatrix<f64, N, N>,
) -> Result<OMatrix<f64, M, N>, RiccatiError>
where
    N: Dim,
    M: Dim,
    DefaultAllocator: Allocator<N, N> + Allocator<N, M> + Allocator<M, M> + Allocator<M, N>,
    DefaultAllocator: Allocator<M>,
{
    symmetric("R", r)?;
    let btp = b.transpose() * p;
    let s = r + &btp * b;
    let chol = s.cholesky().ok_or(RiccatiError::RNotPositiveDefinite)?;
    Ok(chol.solve(&(btp * a)))
}

fn to_faer(m: &DMatrix<f64>) -> faer::Mat<f64> {
    faer::Mat::from_fn(m.nrows(), m.ncols(), |i, j| m[(i, j)])
}

/// Stabilising solution of the CARE (see the module docs).
///
/// # Errors
/// [`RiccatiError`] when Q or R is not symmetric, R is not positive definite or the sign
/// iteration fails.
pub fn care(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
) -> Result<DMatrix<f64>, RiccatiError> {
    use faer::linalg::solvers::{DenseSolveCore, SolveLstsq};
    let n = a.nrows();
    symmetric("Q", q)?;
    symmetric("R", r)?;
    let chol = r
        .clone()
        .cholesky()
        .ok_or(RiccatiError::RNotPositiveDefinite)?;
    let g = b * chol.solve(&b.transpose());
    let mut ham = DMatrix::zeros(2 * n, 2 * n);
    ham.view_mut((0, 0), (n, n)).copy_from(a);
    ham.view_mut((0, n), (n, n)).copy_from(&(-&g));
    ham.view_mut((n, 0), (n, n)).copy_from(&(-q));
    ham.view_mut((n, n), (n, n)).copy_from(&(-a.transpose()));
    let mut z = to_faer(&ham);
    let dim = 2 * n;
    let mut converged = false;
    let mut change = f64::INFINITY;
    for _ in 0..MAX_ITER {
        let lu = z.partial_piv_lu();
        let zinv = lu.inverse();
        let det = z.determinant();
        if !det.is_finite() || det == 0.0 {
            return Err(RiccatiError::Singular);
        }
        let c = det.abs().powf(1.0 / dim as f64);
        let next = (&z * (1.0 / c) + &zinv * c) * 0.5;
        let diff = (&next - &z).norm_l1();
        change = diff / next.norm_l1();
        z = next;
        if !change.is_finite() {
            return Err(RiccatiError::NonFinite);
        }
        if change < 1e-14 {
            converged = true;
            break;
        }
    }
    if !converged {
        // The sign iteration stalls at round-off rather than reaching 1e-14 on some
        // problems; accept a small stall, refuse a real failure.
        if change > 1e-9 {
            return Err(RiccatiError::NoConvergence {
                iterations: MAX_ITER,
                change,
            });
        }
    }
    // [W12; W22 + I] P = −[W11 + I; W21]
    let mut lhs = faer::Mat::<f64>::zeros(dim, n);
    let mut rhs = faer::Mat::<f64>::zeros(dim, n);
    for i in 0..n {
        for j in 0..n {
            lhs[(i, j)] = z[(i, n + j)];
            lhs[(n + i, j)] = z[(n + i, n + j)] + if i == j { 1.0 } else { 0.0 };
            rhs[(i, j)] = -(z[(i, j)] + if i == j { 1.0 } else { 0.0 });
            rhs[(n + i, j)] = -z[(n + i, j)];
        }
    }
    let qr = lhs.qr();
    qr.solve_lstsq_in_place(&mut rhs);
    let p = DMatrix::from_fn(n, n, |i, j| 0.5 * (rhs[(i, j)] + rhs[(j, i)]));
    if p.iter().any(|v| !v.is_finite()) {
        return Err(RiccatiError::NonFinite);
    }
    Ok(p)
}

/// Continuous LQR gain `K = R⁻¹ Bᵀ P`.
///
/// # Errors
/// [`RiccatiError::RNotPositiveDefinite`].
pub fn lqr_gain(
    b: &DMatrix<f64>,
    r: &DMatrix<f64>,
    p: &DMatrix<f64>,
) -> Result<DMatrix<f64>, RiccatiError> {
    symmetric("R", r)?;
    let chol = r
        .clone()
        .cholesky()
        .ok_or(RiccatiError::RNotPositiveDefinite)?;
    Ok(chol.solve(&(b.transpose() * p)))
}
