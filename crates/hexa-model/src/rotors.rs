//! Rotor geometry as data (positions in the x_B–y_B plane, spin signs) and the wrench map
//! that follows from it, plus the paper's Section VI mixer (for replaying its scenario).

use nalgebra::{SMatrix, Vector4};

use crate::layout::{Thrusts, NU};

/// The 4×6 wrench-effectiveness matrix: `[ΣT, Mx, My, Mz]ᵀ = E T`.
pub type Allocation = SMatrix<f64, 4, NU>;

/// Most sweeps of the SVD behind the inverse (a 4 × 6 matrix converges in a few dozen).
const SVD_MAX_ITERATIONS: usize = 1000;

/// `E⁺` of a wrench map (failed rotors' columns zeroed), by SVD: with a failed rotor `E`
/// may lose rank (yaw authority), where `EEᵀ` is singular, and the pseudo-inverse then
/// gives the least-squares wrench. The SVD's iterations are bounded: a vehicle checks its
/// wrench map finite, but should an SVD still not converge the inverse is NaN, which the
/// model refuses downstream with a typed error, rather than a loop that never ends.
#[must_use]
pub fn pseudo_inverse(e: &Allocation) -> SMatrix<f64, NU, 4> {
    e.try_svd_unordered(true, true, 5.0 * f64::EPSILON, SVD_MAX_ITERATIONS)
        .and_then(|svd| svd.pseudo_inverse(1e-12).ok())
        .unwrap_or_else(|| SMatrix::repeat(f64::NAN))
}

/// Where the rotors sit and which way their reaction torque acts.
#[derive(Debug, Clone, PartialEq)]
pub struct RotorLayout {
    /// Hub positions in B, m: `(x_B, y_B)`; all thrust along +z_B.
    pub positions: [(f64, f64); NU],
    /// Reaction-torque sign about z_B: +1 gives `+k_Q ω²`.
    pub spin: [f64; NU],
    /// Reaction torque per unit thrust, m: `k_Q / k_T`.
    pub torque_per_thrust: f64,
    /// Derived from the fields above by [`RotorLayout::new`].
    allocation: Allocation,
}

impl RotorLayout {
    /// Builds a layout and its wrench map: rotor i at `(xi, yi)` thrusting `Ti` along +z_B
    /// gives the moment `(yi Ti, −xi Ti, si (k_Q/k_T) Ti)`.
    #[must_use]
    pub fn new(positions: [(f64, f64); NU], spin: [f64; NU], torque_per_thrust: f64) -> Self {
        let mut allocation = Allocation::zeros();
        for i in 0..NU {
            let (x, y) = positions[i];
            allocation[(0, i)] = 1.0;
            allocation[(1, i)] = y;
            allocation[(2, i)] = -x;
            allocation[(3, i)] = spin[i] * torque_per_thrust;
        }
        Self {
            positions,
            spin,
            torque_per_thrust,
            allocation,
        }
    }

    /// The paper's numbering (docs/model.md's rotor table): by angle from +x_B the rotors run
    /// 2, 6, 3, 1, 5, 4.
    #[must_use]
    pub fn paper_hexacopter(l: f64, torque_per_thrust: f64) -> Self {
        let h = 3f64.sqrt() / 2.0 * l;
        let positions = [
            (-l, 0.0),
            (l, 0.0),
            (-l / 2.0, h),
            (l / 2.0, -h),
            (-l / 2.0, -h),
            (l / 2.0, h),
        ];
        let spin = [1.0, -1.0, -1.0, 1.0, -1.0, 1.0];
        Self::new(positions, spin, torque_per_thrust)
    }

    /// Number of rotors.
    #[must_use]
    pub fn count(&self) -> usize {
        NU
    }

    /// `E`: rows `[ΣT, Mx, My, Mz]`.
    #[must_use]
    pub fn allocation(&self) -> &Allocation {
        &self.allocation
    }

    /// Total thrust and body moments `[ΣT, Mx, My, Mz]` for the given thrusts.
    #[must_use]
    pub fn wrench(&self, t: &Thrusts) -> Vector4<f64> {
        self.allocation * t
    }
}

/// The paper's Section VI mixer, kept only to replay its Fig. 3 scenario: rotor speeds
/// from the artificial inputs `U = [u_p u_r u_y u_T]`, in whatever unit they are given
/// (the paper uses rpm). docs/model.md's errata: its roll rows give a *negative* Mx for a
/// positive u_r under the moment equations; the toolkit's own allocation never uses it.
#[must_use]
pub fn paper_mixer(u_p: f64, u_r: f64, u_y: f64, u_t: f64) -> [f64; NU] {
    [
        u_t + u_p + u_y,
        u_t - u_p - u_y,
        u_t + 0.5 * u_p - 0.866 * u_r - u_y,
        u_t - 0.5 * u_p + 0.866 * u_r + u_y,
        u_t + 0.5 * u_p + 0.866 * u_r - u_y,
        u_t - 0.5 * u_p - 0.866 * u_r + u_y,
    ]
}
