//! Zero-order-hold discretisation of the linearisation, with its affine term.
//!
//! About a point `(x̄, T̄)` with `f̄ = f(x̄, T̄, d)`, the deviation `y = x − x̄` obeys
//! `ẏ = A y + B (T − T̄) + f̄`. Holding T over one period `h` gives exactly
//! ```text
//! x⁺ = x̄ + Γ f̄ + Ad (x − x̄) + Bd (T − T̄),   Ad = e^{A h},  Γ = ∫₀ʰ e^{A s} ds,  Bd = Γ B
//! ```
//! i.e. `x⁺ = Ad x + Bd T + cd` with `cd = x̄ + Γ f̄ − Ad x̄ − Bd T̄`.
//!
//! Two ways to compute it: [`Discretiser::Exact`] exponentiates the augmented matrix
//! `[[A, B, f̄], [0, 0, 0]] h` (19 × 19 for six rotors; Padé with scaling and squaring),
//! and for other rotor counts `[[A, f̄, I], [0, 0, 0]] h`, whose exponential gives Γ and
//! `Bd = Γ B` (the same map, in a matrix whose size does not depend on the count); the hot-path
//! default [`Discretiser::Series`] evaluates Γ by a Horner-form Taylor series, then
//! `Ad = I + A Γ`. At the control periods used (h ≤ 0.05 s) `‖A h‖` is small and A is
//! nearly nilpotent (positions ← velocities ← attitude ← rates), so a handful of terms
//! meets round-off; the tests measure the gap against the exact form.
//!
//! Nothing in the dynamics depends on position, so A's position columns are zero and
//! with z = (velocity, attitude, rates), `A = [[0, A_pz], [0, A_zz]]`. The series then runs
//! on the 9 × 9 block `M = A_zz h` alone (less than half the work of 12 × 12 products):
//! ```text
//! Ad = [[I, h A_pz φ₁], [0, I + M φ₁]],   Γ = [[h I, h² A_pz φ₂], [0, h φ₁]],
//! φ₁ = Σ Mᵏ/(k+1)! = I + M φ₂,   φ₂ = Σ Mᵏ/(k+2)!
//! ```
//! truncated where the full series would be; a Jacobian with a non-zero position
//! column takes the full 12 × 12 series.

use nalgebra::SMatrix;

use crate::dynamics::Jacobians;
use crate::layout::*;

/// `x⁺ ≈ x̄ + drift + Ad (x − x̄) + Bd (T − T̄)` over one hold period.
#[derive(Debug, Clone, PartialEq)]
pub struct DiscreteLinearisation<const ROTORS: usize = NU> {
    /// The discrete state matrix `e^{A h}`.
    pub Ad: MatA,
    /// The discrete input matrix `Γ B`.
    pub Bd: MatB<ROTORS>,
    /// `Γ f̄`: where the linearisation point itself goes in one period, minus `x̄`.
    pub drift: State,
}

impl<const ROTORS: usize> DiscreteLinearisation<ROTORS> {
    /// The affine term of `x⁺ = Ad x + Bd T + cd` for the linearisation point `(x̄, T̄)`.
    #[must_use]
    pub fn cd(&self, x_bar: &State, t_bar: &Thrusts<ROTORS>) -> State {
        x_bar + self.drift - self.Ad * x_bar - self.Bd * t_bar
    }

    /// One-step prediction of the linear model.
    #[must_use]
    pub fn predict(
        &self,
        x_bar: &State,
        t_bar: &Thrusts<ROTORS>,
        x: &State,
        t: &Thrusts<ROTORS>,
    ) -> State {
        x_bar + self.drift + self.Ad * (x - x_bar) + self.Bd * (t - t_bar)
    }
}

/// How the zero-order hold is computed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Discretiser {
    /// Matrix exponential of the augmented matrix: the reference.
    Exact,
    /// Taylor series of Γ with this many terms (`Ad` then carries one more).
    Series(usize),
    /// Taylor series with as many terms as the bound `‖(A h)ᵏ‖ / (k+1)! < tol` asks
    /// (∞-norm, with `‖(Ah)ᵏ‖ ≤ ‖(Ah)²‖^⌊k/2⌋ ‖Ah‖^(k mod 2)`), at most 20.
    Adaptive {
        /// The bound on the first omitted term.
        tol: f64,
    },
}

impl Default for Discretiser {
    /// Adaptive to a bound of 1e-10 on the first omitted term: the bound is loose, and
    /// the tests measure at most 7e-12 relative against [`Discretiser::Exact`] at 100, 50
    /// and 20 Hz on harsh random points (1.2 rad attitudes, 3 rad/s rates), far under the
    /// QP tolerances (1e-8, 1e-9). A bound of 1e-13 measures 2e-15 for two more terms.
    fn default() -> Self {
        Self::Adaptive { tol: 1e-10 }
    }
}

/// Number of series terms the bound `‖M‖ᵏ / (k+1)! < tol` asks for.
/// Number of series terms for which the first omitted one is below `tol`, bounding
/// `‖Mᵏ‖ ≤ ‖M²‖^⌊k/2⌋ ‖M‖^(k mod 2)`: for the nearly nilpotent A of this model (positions
/// ← velocities ← attitude ← rates) `‖M²‖` is far below `‖M‖²`, and the plain bound
/// `‖M‖ᵏ` would ask for two or three terms more than needed.
fn terms_for(norm1: f64, norm2: f64, tol: f64) -> usize {
    let mut factorial = 1.0;
    for k in 1..=20 {
        factorial *= (k + 1) as f64;
        let odd = if k % 2 == 1 { norm1 } else { 1.0 };
        if norm2.powi((k / 2) as i32) * odd / factorial < tol {
            return k;
        }
    }
    20
}

/// ∞-norm (largest absolute row sum).
fn norm_inf<const N: usize>(m: &SMatrix<f64, N, N>) -> f64 {
    m.row_iter().map(|r| r.abs().sum()).fold(0.0, f64::max)
}

/// The six-rotor augmented matrix `[[A, B, f̄], [0, 0, 0]]`.
const NA: usize = NX + NU + 1;
/// The augmented matrix with Γ's identity columns as well.
const NG: usize = NA + NX;
/// `[[A, f̄, I], [0, 0, 0]]`, for any rotor count.
const NF: usize = NX + 1 + NX;
/// Positions lead the state; z is the rest.
const NP: usize = 3;
const NZ: usize = NX - NP;
type MatZ = SMatrix<f64, NZ, NZ>;

/// Whether no state derivative depends on position.
fn position_free(a: &MatA) -> bool {
    // The first NP columns, contiguous in the column-major storage.
    a.as_slice()[..NP * NX].iter().all(|&v| v == 0.0)
}

/// Whether M is block upper-triangular in (velocity, attitude, rates): rates do not
/// depend on velocity or attitude, attitude does not depend on velocity. docs/model.md's
/// equations give that structure (the attitude kinematics read attitude and rates, the
/// rate equations rates alone); a Jacobian without it takes the dense products.
fn block_upper(m: &MatZ) -> bool {
    [(1, 0), (2, 0), (2, 1)]
        .iter()
        .all(|&(i, j)| m.fixed_view::<3, 3>(3 * i, 3 * j).iter().all(|&v| v == 0.0))
}

/// `a b` for 9 × 9 matrices block upper-triangular in 3 × 3 blocks (so is the product):
/// 10 block products instead of 27.
#[inline(always)]
fn mul_block_upper(a: &MatZ, b: &MatZ) -> MatZ {
    let mut c = MatZ::zeros();
    for i in 0..3 {
        for j in i..3 {
            let mut s = a.fixed_view::<3, 3>(3 * i, 3 * i) * b.fixed_view::<3, 3>(3 * i, 3 * j);
            for k in i + 1..=j {
                s += a.fixed_view::<3, 3>(3 * i, 3 * k) * b.fixed_view::<3, 3>(3 * k, 3 * j);
            }
            c.fixed_view_mut::<3, 3>(3 * i, 3 * j).copy_from(&s);
        }
    }
    c
}

/// The series ZOH on the z block (module docs), with as many terms as the full series
/// would take for `series` (a [`Discretiser::Series`] or [`Discretiser::Adaptive`]).
#[inline(always)]
fn series_position_free<const ROTORS: usize>(
    j: &Jacobians<ROTORS>,
    h: f64,
    series: Discretiser,
) -> (DiscreteLinearisation<ROTORS>, MatA) {
    let m: MatZ = j.A.fixed_view::<NZ, NZ>(NP, NP) * h;
    let a_pz = j.A.fixed_view::<NP, NZ>(0, NP);
    let eye = MatZ::identity();
    let upper = block_upper(&m);
    let mul = |a: &MatZ, b: &MatZ| if upper { mul_block_upper(a, b) } else { a * b };
    let terms = match series {
        Discretiser::Series(k) => k.max(1),
        Discretiser::Adaptive { tol } => terms_for(norm_inf(&m), norm_inf(&mul(&m, &m)), tol),
        Discretiser::Exact => unreachable!("the exact ZOH takes no series"),
    };
    // φ₂ with terms − 1 terms by Horner: ½ (I + M/3 (I + M/4 (… (I + M/terms)))), from
    // its innermost factor I + M/terms, which takes no product (M I is M, bit for bit).
    let phi2 = if terms < 2 {
        MatZ::zeros()
    } else {
        let mut g = if terms >= 3 {
            eye + m * (1.0 / terms as f64)
        } else {
            eye
        };
        for k in (3..terms).rev() {
            g = eye + mul(&m, &g) * (1.0 / k as f64);
        }
        g * 0.5
    };
    let phi1 = eye + mul(&m, &phi2);
    let gamma_zz = phi1 * h;
    let gamma_pz = a_pz * phi2 * (h * h);
    let (b_p, b_z) = (j.B.fixed_rows::<NP>(0), j.B.fixed_rows::<NZ>(NP));
    let (f_p, f_z) = (j.f.fixed_rows::<NP>(0), j.f.fixed_rows::<NZ>(NP));
    let mut ad = MatA::identity();
    ad.fixed_view_mut::<NP, NZ>(0, NP)
        .copy_from(&(a_pz * phi1 * h));
    ad.fixed_view_mut::<NZ, NZ>(NP, NP)
        .copy_from(&(eye + mul(&m, &phi1)));
    let mut bd = MatB::<ROTORS>::zeros();
    bd.fixed_rows_mut::<NP>(0)
        .copy_from(&(b_p * h + gamma_pz * b_z));
    bd.fixed_rows_mut::<NZ>(NP).copy_from(&(gamma_zz * b_z));
    let mut drift = State::zeros();
    drift
        .fixed_rows_mut::<NP>(0)
        .copy_from(&(f_p * h + gamma_pz * f_z));
    drift.fixed_rows_mut::<NZ>(NP).copy_from(&(gamma_zz * f_z));
    let mut gamma = MatA::identity() * h;
    gamma.fixed_view_mut::<NP, NZ>(0, NP).copy_from(&gamma_pz);
    gamma.fixed_view_mut::<NZ, NZ>(NP, NP).copy_from(&gamma_zz);
    (
        DiscreteLinearisation {
            Ad: ad,
            Bd: bd,
            drift,
        },
        gamma,
    )
}

/// The exact ZOH without Γ: the exponential of the 19 × 19 augmented matrix for six
/// rotors, else as [`exact_with_gamma`].
fn exact<const ROTORS: usize>(j: &Jacobians<ROTORS>, h: f64) -> DiscreteLinearisation<ROTORS> {
    if ROTORS != NU {
        return exact_with_gamma(j, h).0;
    }
    let mut m = SMatrix::<f64, NA, NA>::zeros();
    m.fixed_view_mut::<NX, NX>(0, 0).copy_from(&(j.A * h));
    put_b(&mut m, j, h);
    m.fixed_view_mut::<NX, 1>(0, NX + NU).copy_from(&(j.f * h));
    let e = m.exp();
    DiscreteLinearisation {
        Ad: e.fixed_view::<NX, NX>(0, 0).into_owned(),
        Bd: MatB::<ROTORS>::from_fn(|i, c| e[(i, NX + c)]),
        drift: e.fixed_view::<NX, 1>(0, NX + NU).into_owned(),
    }
}

/// `B h` into the columns after A's, entry by entry: the six-rotor matrices are built for
/// one count while `j` is generic over it (the copies are exact).
fn put_b<const N: usize, const ROTORS: usize>(
    m: &mut SMatrix<f64, N, N>,
    j: &Jacobians<ROTORS>,
    h: f64,
) {
    for c in 0..ROTORS {
        for i in 0..NX {
            m[(i, NX + c)] = j.B[(i, c)] * h;
        }
    }
}

/// The exact ZOH with Γ. Six rotors: `[[A, B, f̄, I], [0, 0, 0, 0]] h`, whose last block
/// column's exponential is Γ itself (the bits every six-rotor flight was recorded with).
/// Any other count: `[[A, f̄, I], [0, 0, 0]] h` gives `Ad`, `Γ f̄` and Γ, and `Bd = Γ B`.
fn exact_with_gamma<const ROTORS: usize>(
    j: &Jacobians<ROTORS>,
    h: f64,
) -> (DiscreteLinearisation<ROTORS>, MatA) {
    if ROTORS == NU {
        let mut m = SMatrix::<f64, NG, NG>::zeros();
        m.fixed_view_mut::<NX, NX>(0, 0).copy_from(&(j.A * h));
        put_b(&mut m, j, h);
        m.fixed_view_mut::<NX, 1>(0, NX + NU).copy_from(&(j.f * h));
        m.fixed_view_mut::<NX, NX>(0, NA)
            .copy_from(&(MatA::identity() * h));
        let e = m.exp();
        return (
            DiscreteLinearisation {
                Ad: e.fixed_view::<NX, NX>(0, 0).into_owned(),
                Bd: MatB::<ROTORS>::from_fn(|i, c| e[(i, NX + c)]),
                drift: e.fixed_view::<NX, 1>(0, NX + NU).into_owned(),
            },
            e.fixed_view::<NX, NX>(0, NA).into_owned(),
        );
    }
    let mut m = SMatrix::<f64, NF, NF>::zeros();
    m.fixed_view_mut::<NX, NX>(0, 0).copy_from(&(j.A * h));
    m.fixed_view_mut::<NX, 1>(0, NX).copy_from(&(j.f * h));
    m.fixed_view_mut::<NX, NX>(0, NX + 1)
        .copy_from(&(MatA::identity() * h));
    let e = m.exp();
    let gamma: MatA = e.fixed_view::<NX, NX>(0, NX + 1).into_owned();
    (
        DiscreteLinearisation {
            Ad: e.fixed_view::<NX, NX>(0, 0).into_owned(),
            Bd: gamma * j.B,
            drift: e.fixed_view::<NX, 1>(0, NX).into_owned(),
        },
        gamma,
    )
}

impl Discretiser {
    /// Discretises `j` over the hold period `h`, s. Compiled twice, and the AVX2 version
    /// run where the CPU has it (as the Riccati factorisation is): the same operations in
    /// the same order, so the same bits, in fewer instructions.
    #[must_use]
    pub fn discretise<const ROTORS: usize>(
        self,
        j: &Jacobians<ROTORS>,
        h: f64,
    ) -> DiscreteLinearisation<ROTORS> {
        if self == Self::Exact {
            return exact(j, h);
        }
        self.discretise_with_gamma(j, h).0
    }

    /// As [`Discretiser::discretise`], with `Γ = ∫₀ʰ e^{A s} ds` itself: any other input
    /// held over the period (the estimator's disturbance columns `E`) enters as `Γ E`.
    #[must_use]
    pub fn discretise_with_gamma<const ROTORS: usize>(
        self,
        j: &Jacobians<ROTORS>,
        h: f64,
    ) -> (DiscreteLinearisation<ROTORS>, MatA) {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU has AVX2, checked just above.
            return unsafe { self.discretise_avx2(j, h) };
        }
        self.discretise_portable(j, h)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn discretise_avx2<const ROTORS: usize>(
        self,
        j: &Jacobians<ROTORS>,
        h: f64,
    ) -> (DiscreteLinearisation<ROTORS>, MatA) {
        self.discretise_portable(j, h)
    }

    #[inline(always)]
    fn discretise_portable<const ROTORS: usize>(
        self,
        j: &Jacobians<ROTORS>,
        h: f64,
    ) -> (DiscreteLinearisation<ROTORS>, MatA) {
        match self {
            Self::Exact => exact_with_gamma(j, h),
            Self::Series(_) | Self::Adaptive { .. } if position_free(&j.A) => {
                series_position_free(j, h, self)
            }
            Self::Series(_) | Self::Adaptive { .. } => {
                let ah = j.A * h;
                let terms = match self {
                    Self::Series(k) => k.max(1),
                    Self::Adaptive { tol } => terms_for(norm_inf(&ah), norm_inf(&(ah * ah)), tol),
                    Self::Exact => unreachable!(),
                };
                let eye = MatA::identity();
                // Σ_{k<terms} (A h)^k / (k+1)!  by Horner: I + M/2 (I + M/3 (… (I + M/terms))).
                let mut g = eye;
                for k in (2..=terms).rev() {
                    g = eye + ah * g * (1.0 / k as f64);
                }
                let gamma = g * h;
                (
                    DiscreteLinearisation {
                        Ad: eye + j.A * gamma,
                        Bd: gamma * j.B,
                        drift: gamma * j.f,
                    },
                    gamma,
                )
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The bound `‖M²‖^⌊k/2⌋ ‖M‖^(k mod 2) / (k+1)!` of the k-th term, written directly.
    fn bound(norm1: f64, norm2: f64, k: usize) -> f64 {
        let factorial: f64 = (1..=k + 1).map(|i| i as f64).product();
        norm2.powi((k / 2) as i32) * norm1.powi((k % 2) as i32) / factorial
    }

    #[test]
    fn terms_for_is_the_first_term_below_the_tolerance() {
        for (norm1, norm2) in [
            (0.05, 0.001),
            (0.2, 0.03),
            (0.5, 0.25),
            (1.0, 0.4),
            (2.0, 4.0),
        ] {
            for tol in [1e-6, 1e-10, 1e-13] {
                let k = terms_for(norm1, norm2, tol);
                assert!(
                    bound(norm1, norm2, k) < tol,
                    "{norm1} {norm2} {tol}: k = {k}"
                );
                assert!(
                    k == 1 || bound(norm1, norm2, k - 1) >= tol,
                    "{norm1} {norm2} {tol}: k = {k} is not the first"
                );
            }
        }
        // Never more than 20 terms, however large the norm.
        assert_eq!(terms_for(1e3, 1e6, 1e-13), 20);
    }

    /// The dispatched build (AVX2 where the CPU has it) and the portable one give the same
    /// bits: no reordering, no fusing.
    #[test]
    fn the_avx2_and_portable_builds_agree_bit_for_bit() {
        let m = crate::Model::default();
        for k in 0..20 {
            let v = |i: usize| ((k * 13 + i * 7) as f64 * 0.37).sin();
            let x = State::from_fn(|i, _| v(i));
            let t = Thrusts::from_fn(|i, _| 6.0 + v(20 + i));
            let j = m.jacobians(&x, &t, &crate::Disturbance::none()).unwrap();
            for d in [
                Discretiser::default(),
                Discretiser::Series(6),
                Discretiser::Exact,
            ] {
                assert_eq!(d.discretise(&j, 0.02), d.discretise_portable(&j, 0.02).0);
            }
        }
    }

    #[test]
    fn norm_inf_is_the_largest_absolute_row_sum() {
        let m = SMatrix::<f64, 2, 2>::new(1.0, -2.0, 0.5, 0.25);
        assert_eq!(norm_inf(&m), 3.0);
        assert_eq!(norm_inf(&(m * 2.0)), 6.0);
    }
}
