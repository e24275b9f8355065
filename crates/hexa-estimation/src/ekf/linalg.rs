//! The covariance kernels on the filter's fixed sizes, written as loops the compiler
//! vectorises (and inlines into the AVX2 build).

use super::{MatS, VecS, NS};
use nalgebra::SMatrix;

/// `A B`, column by column as sums of A's columns (the loops the compiler vectorises;
/// nalgebra's generic product is not inlined into the AVX2 build).
#[inline(always)]
pub(super) fn mm<const R: usize, const K: usize, const C: usize>(
    a: &SMatrix<f64, R, K>,
    b: &SMatrix<f64, K, C>,
) -> SMatrix<f64, R, C> {
    let mut out = SMatrix::<f64, R, C>::zeros();
    let a = a.as_slice();
    for (oc, bc) in out
        .as_mut_slice()
        .chunks_exact_mut(R)
        .zip(b.as_slice().chunks_exact(K))
    {
        for (ak, &bkj) in a.chunks_exact(R).zip(bc) {
            for (o, &x) in oc.iter_mut().zip(ak) {
                *o += x * bkj;
            }
        }
    }
    out
}

/// `A Bᵀ`, the same way.
#[inline(always)]
pub(super) fn mm_bt<const R: usize, const K: usize, const C: usize>(
    a: &SMatrix<f64, R, K>,
    b: &SMatrix<f64, C, K>,
) -> SMatrix<f64, R, C> {
    let mut out = SMatrix::<f64, R, C>::zeros();
    let a = a.as_slice();
    for (j, oc) in out.as_mut_slice().chunks_exact_mut(R).enumerate() {
        for (k, ak) in a.chunks_exact(R).enumerate() {
            let bjk = b[(j, k)];
            for (o, &x) in oc.iter_mut().zip(ak) {
                *o += x * bjk;
            }
        }
    }
    out
}

/// `P ← P − a bᵀ`, column by column (the loops the compiler vectorises).
#[inline(always)]
pub(super) fn rank_one_down(p: &mut MatS, a: &VecS, b: &VecS) {
    let a: &[f64; NS] = a.as_slice().try_into().expect("NS entries");
    for (col, &c) in p.as_mut_slice().chunks_exact_mut(NS).zip(b.as_slice()) {
        for (pij, ai) in col.iter_mut().zip(a) {
            *pij -= ai * c;
        }
    }
}

/// `P ← (P + Pᵀ) / 2` in place.
#[inline(always)]
pub(super) fn symmetrise(p: &mut MatS) {
    for j in 0..NS {
        for i in 0..j {
            let m = 0.5 * (p[(i, j)] + p[(j, i)]);
            p[(i, j)] = m;
            p[(j, i)] = m;
        }
    }
}
