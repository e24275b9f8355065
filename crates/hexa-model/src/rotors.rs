//! Rotors as data (hub position, thrust axis, reaction torque, efficiency, in B) and the
//! wrench map that follows from them, plus the paper's Section VI mixer (for replaying its
//! scenario). The presets and the problem file's rotor table are in [`crate::airframe`].

use nalgebra::{Matrix3, SMatrix, Vector3, Vector4};

use crate::layout::{Thrusts, NU};

/// The 4 × R map of the thrust along z_B and the body moments: `[F_z, Mx, My, Mz]ᵀ = E T`.
/// For rotors thrusting along z_B, `F_z = ΣTᵢ`.
pub type Allocation<const ROTORS: usize = NU> = SMatrix<f64, 4, ROTORS>;

/// The 6 × R wrench map: `[F_x, F_y, F_z, Mx, My, Mz]ᵀ = W T`, force and moment in B.
pub type WrenchMap<const ROTORS: usize = NU> = SMatrix<f64, 6, ROTORS>;

/// Most sweeps of the SVD behind the inverse (a 4 × 6 matrix converges in a few dozen).
const SVD_MAX_ITERATIONS: usize = 1000;

/// The pseudo-inverse of a `K × R` matrix by a bounded SVD, NaN where it does not
/// converge. The SVD is taken on the concrete size of each rotor count the crate is built
/// for (stable Rust cannot state its bounds for a generic one); the copies in and out are
/// exact, so six rotors get the bits they always had.
fn svd_pseudo_inverse<const K: usize, const ROTORS: usize>(
    m: &SMatrix<f64, K, ROTORS>,
) -> SMatrix<f64, ROTORS, K> {
    macro_rules! at {
        ($k:literal, $r:literal) => {{
            let c = SMatrix::<f64, $k, $r>::from_fn(|i, j| m[(i, j)]);
            match c
                .try_svd_unordered(true, true, 5.0 * f64::EPSILON, SVD_MAX_ITERATIONS)
                .and_then(|svd| svd.pseudo_inverse(1e-12).ok())
            {
                Some(p) => SMatrix::<f64, ROTORS, K>::from_fn(|i, j| p[(i, j)]),
                None => SMatrix::repeat(f64::NAN),
            }
        }};
    }
    match (K, ROTORS) {
        (4, 4) => at!(4, 4),
        (4, 6) => at!(4, 6),
        (4, 8) => at!(4, 8),
        (4, 12) => at!(4, 12),
        (6, 4) => at!(6, 4),
        (6, 6) => at!(6, 6),
        (6, 8) => at!(6, 8),
        (6, 12) => at!(6, 12),
        _ => SMatrix::repeat(f64::NAN),
    }
}

/// `E⁺` of a wrench map (failed rotors' columns zeroed), by SVD: with a failed rotor `E`
/// may lose rank (yaw authority), where `EEᵀ` is singular, and the pseudo-inverse then
/// gives the least-squares wrench. The SVD's iterations are bounded: a vehicle checks its
/// wrench map finite, but should an SVD still not converge the inverse is NaN, which the
/// model refuses downstream with a typed error, rather than a loop that never ends.
#[must_use]
pub fn pseudo_inverse<const ROTORS: usize>(e: &Allocation<ROTORS>) -> SMatrix<f64, ROTORS, 4> {
    svd_pseudo_inverse(e)
}

/// `W⁺` of the whole wrench map, as [`pseudo_inverse`] does it.
#[must_use]
pub fn wrench_pseudo_inverse<const ROTORS: usize>(
    w: &WrenchMap<ROTORS>,
) -> SMatrix<f64, ROTORS, 6> {
    svd_pseudo_inverse(w)
}

/// The singular values' largest over smallest of a `K × R` matrix (∞ where the SVD does
/// not converge or a rotor count is not one the crate is built for).
#[must_use]
pub fn condition<const K: usize, const ROTORS: usize>(m: &SMatrix<f64, K, ROTORS>) -> f64 {
    macro_rules! at {
        ($k:literal, $r:literal) => {{
            SMatrix::<f64, $k, $r>::from_fn(|i, j| m[(i, j)])
                .try_svd_unordered(false, false, 5.0 * f64::EPSILON, SVD_MAX_ITERATIONS)
                .map(|svd| svd.singular_values.max() / svd.singular_values.min())
                .unwrap_or(f64::INFINITY)
        }};
    }
    match (K, ROTORS) {
        (4, 4) => at!(4, 4),
        (4, 6) => at!(4, 6),
        (4, 8) => at!(4, 8),
        (4, 12) => at!(4, 12),
        _ => f64::INFINITY,
    }
}

/// One rotor, in the body frame B.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rotor {
    /// Hub position, m.
    pub position: Vector3<f64>,
    /// Thrust direction, a unit vector (`+z_B` for a rotor in the frame's plane).
    pub axis: Vector3<f64>,
    /// Reaction torque on the body per unit thrust, along the axis, m: `+k_Q/k_T` for a
    /// rotor turning clockwise seen from above its disc (its angular velocity along
    /// `−axis`), `−k_Q/k_T` counter-clockwise.
    pub torque_per_thrust: f64,
    /// The share of its thrust the rotor delivers to the body (1; less for the lower rotor
    /// of a coaxial pair, working in the upper one's wake). Its reaction torque is that of
    /// the thrust it is commanded.
    pub efficiency: f64,
    /// Thrust per squared rotor speed, N s²: `T = k_T ω²`.
    pub k_thrust: f64,
}

impl Rotor {
    /// Force and moment on the body per unit thrust: `η a` and `η (r × a) + τ a`.
    fn wrench(&self) -> (Vector3<f64>, Vector3<f64>) {
        let force = self.axis * self.efficiency;
        let moment =
            self.position.cross(&self.axis) * self.efficiency + self.axis * self.torque_per_thrust;
        (force, moment)
    }

    /// Rotor speed for a thrust, rad/s: `ω = √(T / k_T)` (negative thrust clamps to 0).
    #[must_use]
    pub fn speed(&self, thrust: f64) -> f64 {
        (thrust.max(0.0) / self.k_thrust).sqrt()
    }

    /// Thrust for a rotor speed, N: `T = k_T ω²`, with this rotor's `k_T`.
    #[must_use]
    pub fn thrust(&self, omega: f64) -> f64 {
        self.k_thrust * omega * omega
    }
}

/// The rotors of one vehicle and the maps that follow from them.
#[derive(Debug, Clone, PartialEq)]
pub struct RotorLayout<const ROTORS: usize = NU> {
    rotors: [Rotor; ROTORS],
    wrench_map: WrenchMap<ROTORS>,
    allocation: Allocation<ROTORS>,
    lateral: bool,
}

impl<const ROTORS: usize> RotorLayout<ROTORS> {
    /// The layout of `rotors` and its wrench map: rotor i thrusting `Tᵢ` gives the force
    /// `ηᵢ aᵢ Tᵢ` and the moment `(ηᵢ rᵢ × aᵢ + τᵢ aᵢ) Tᵢ`. For the paper's hexacopter
    /// (`rᵢ = (xᵢ, yᵢ, 0)`, `aᵢ = e_z`, `ηᵢ = 1`) these are exactly docs/model.md's
    /// `(yᵢ Tᵢ, −xᵢ Tᵢ, τᵢ Tᵢ)`.
    #[must_use]
    pub fn new(rotors: [Rotor; ROTORS]) -> Self {
        let mut wrench_map = WrenchMap::<ROTORS>::zeros();
        for (i, rotor) in rotors.iter().enumerate() {
            let (force, moment) = rotor.wrench();
            wrench_map.fixed_view_mut::<3, 1>(0, i).copy_from(&force);
            wrench_map.fixed_view_mut::<3, 1>(3, i).copy_from(&moment);
        }
        let allocation = wrench_map.fixed_rows::<4>(2).into_owned();
        let lateral = wrench_map.fixed_rows::<2>(0).iter().any(|v| *v != 0.0);
        Self {
            rotors,
            wrench_map,
            allocation,
            lateral,
        }
    }

    /// The rotors, in their numbering (rotor 1 first).
    #[must_use]
    pub fn rotors(&self) -> &[Rotor; ROTORS] {
        &self.rotors
    }

    /// Number of rotors.
    #[must_use]
    pub fn count(&self) -> usize {
        ROTORS
    }

    /// `W`: rows `[F_x, F_y, F_z, Mx, My, Mz]`, in B.
    #[must_use]
    pub fn wrench_map(&self) -> &WrenchMap<ROTORS> {
        &self.wrench_map
    }

    /// `E`: rows `[F_z, Mx, My, Mz]` of the wrench map, what a controller that steers the
    /// thrust along z_B (and takes any lateral force as a disturbance) allocates with.
    #[must_use]
    pub fn allocation(&self) -> &Allocation<ROTORS> {
        &self.allocation
    }

    /// Whether any rotor's force has a part across z_B (tilted or canted axes).
    #[must_use]
    pub fn lateral(&self) -> bool {
        self.lateral
    }

    /// The rotors' force along z_B for the given thrusts, N (`ΣTᵢ` for rotors along z_B).
    #[must_use]
    pub fn lift(&self, t: &Thrusts<ROTORS>) -> f64 {
        (0..ROTORS).map(|i| self.allocation[(0, i)] * t[i]).sum()
    }

    /// The rotors' force in E for the attitude `rot` (body to E), N: `R e3 · lift` for
    /// rotors along z_B (computed so, to the bit), `R W_F T` with the part across z_B where
    /// rotors are tilted.
    #[must_use]
    pub fn force_in_e(&self, rot: &Matrix3<f64>, t: &Thrusts<ROTORS>) -> Vector3<f64> {
        if self.lateral {
            rot * (self.wrench_map.fixed_rows::<3>(0) * t)
        } else {
            rot * Vector3::z() * self.lift(t)
        }
    }

    /// Thrust along z_B and body moments `[F_z, Mx, My, Mz]` for the given thrusts.
    #[must_use]
    pub fn wrench(&self, t: &Thrusts<ROTORS>) -> Vector4<f64> {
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
