//! The small dense kernels of the recursion on fixed-size matrices, the copies of a
//! pattern's entries, and the AVX2 dispatch.

use super::Mx;
use crate::csc::CscPattern;
use crate::ocp::OcpPattern;

/// The Cholesky factor `L` (lower triangular, positive diagonal) of a small symmetric
/// positive-definite matrix `H = L Lᵀ`, which owns its storage and solves with it.
#[derive(Debug, Clone, Copy)]
pub(super) struct Cholesky<const N: usize>(Mx<N, N>);

impl<const N: usize> Cholesky<N> {
    /// No factor yet (zeros: solving with it gives no number).
    pub(super) fn unset() -> Self {
        Self(Mx::zeros())
    }

    /// `h`'s factor (nalgebra's factorisation), or `None` where `h` is not positive
    /// definite.
    #[inline(always)]
    pub(super) fn of(h: Mx<N, N>) -> Option<Self> {
        Some(Self(h.cholesky()?.l()))
    }

    /// The factor `L`.
    #[cfg(test)]
    pub(super) fn l(&self) -> &Mx<N, N> {
        &self.0
    }

    /// Solves `H X = B` in place. Written out for the small fixed sizes here, where
    /// nalgebra's generic triangular solves cost more in bookkeeping than in arithmetic.
    #[inline(always)]
    pub(super) fn solve<const C: usize>(&self, b: &mut Mx<N, C>) {
        let l = &self.0;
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
pub(super) use with_avx2;

/// Where a pattern's entries go in the update's copies: runs of entries contiguous in
/// both matrices (column-major: a column's consecutive rows), each `(source, destination,
/// length)` in flat offsets.
pub(super) struct PatternOffsets {
    pub(super) a: Vec<(usize, usize, usize)>,
    pub(super) b: Vec<(usize, usize, usize)>,
    pub(super) q: Vec<(usize, usize, usize)>,
    pub(super) r: Vec<(usize, usize, usize)>,
    pub(super) s: Vec<(usize, usize, usize)>,
}

impl PatternOffsets {
    pub(super) fn new<const NX: usize, const NU: usize, const NR: usize>(p: &OcpPattern) -> Self {
        // From a matrix of `from` rows to one of `to` rows, column-major; a symmetric
        // one's upper entries are mirrored below.
        let at = |from: usize, to: usize, symmetric: bool, entries: &[(usize, usize)]| {
            let mut pairs = Vec::with_capacity(2 * entries.len());
            for &(i, j) in entries {
                pairs.push((i + j * from, i + j * to));
                if symmetric && i != j {
                    pairs.push((i + j * from, j + i * to));
                }
            }
            pairs.sort_unstable_by_key(|&(_, d)| d);
            let mut runs: Vec<(usize, usize, usize)> = Vec::with_capacity(pairs.len());
            for (s, d) in pairs {
                match runs.last_mut() {
                    Some((s0, d0, len)) if *s0 + *len == s && *d0 + *len == d => *len += 1,
                    _ => runs.push((s, d, 1)),
                }
            }
            runs
        };
        Self {
            a: at(NX, NR, false, &p.a),
            b: at(NX, NR, false, &p.b),
            q: at(NX, NR, true, &p.q),
            r: at(NU, NU, true, &p.r),
            s: at(NU, NU, false, &p.s),
        }
    }
}

/// `dst[d..d + len] = src[s..s + len]` for each run (a single entry without the block
/// copy's call: a diagonal's runs are all single).
#[inline(always)]
pub(super) fn copy_at(src: &[f64], dst: &mut [f64], runs: &[(usize, usize, usize)]) {
    for &(s, d, len) in runs {
        if len == 1 {
            dst[d] = src[s];
        } else {
            dst[d..d + len].copy_from_slice(&src[s..s + len]);
        }
    }
}

/// The CSC structure of the (row, column) positions given (each once).
pub(super) fn structure(
    nrows: usize,
    ncols: usize,
    nz: impl Iterator<Item = (usize, usize)>,
) -> CscPattern {
    CscPattern::from_entries(nrows, ncols, nz.map(|(i, j)| (i, j, 0)).collect())
}

/// `out = m · s` for an `s` whose non-zeros are at most at `nz`: each column of `out`
/// sums m's columns scaled by that column's entries, in order, in registers, over m's
/// rows at a fixed length the compiler vectorises. Skipping `s`'s structural zeros
/// changes no bit of a finite result.
#[inline(always)]
pub(super) fn mul_sparse<const R: usize, const K: usize, const C: usize>(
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
pub(super) fn tr_mul_blocked<const R: usize, const K: usize, const C: usize>(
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
pub(super) fn tr_mul_to<const R: usize, const K: usize, const C: usize>(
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
