//! Dryden turbulence, MIL-F-8785C / MIL-HDBK-1797 low-altitude forms, as filtered
//! Gaussian white noise, seeded and deterministic.
//!
//! With h the altitude in feet (floored at 10 ft, where the low-altitude forms start):
//! ```text
//! L_w = h,   L_u = L_v = h / (0.177 + 0.000823 h)^1.2          (ft, converted to m)
//! σ_u = σ_v = intensity,   σ_w = σ_u (0.177 + 0.000823 h)^0.4
//! H_u(s) = σ_u √(2 L_u / (π V)) / (1 + (L_u/V) s)
//! H_v(s) = σ_v √(L_v / (π V)) (1 + √3 (L_v/V) s) / (1 + (L_v/V) s)²   (and w alike)
//! ```
//! u runs along the horizontal mean-wind direction (x_E when the mean wind is calm), v
//! across it, w vertical (up). The forms assume forward flight: V is the airspeed
//! relative to the mean wind, floored at [`AIRSPEED_FLOOR`] so that in hover the
//! turbulence stays correlated over L/V = L / (1 m/s) seconds instead of freezing.
//! The u filter is discretised exactly (first-order Gauss-Markov); v and w, second
//! order, by Euler-Maruyama at the plant step (their time constants, ≥ 1 s at 5 m, are
//! hundreds of plant steps). The noise is held over each plant step.

use nalgebra::Vector3;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

/// Airspeed floor for the Dryden time constants, m/s.
pub const AIRSPEED_FLOOR: f64 = 1.0;
const FT: f64 = 0.3048;

/// The turbulence state and its random source.
#[derive(Debug, Clone)]
pub struct Dryden {
    intensity: f64,
    rng: ChaCha8Rng,
    u: f64,
    /// Second-order filter states for v and w: (x1, x2).
    v: (f64, f64),
    w: (f64, f64),
}

/// Scale lengths (m) and intensities (m/s) at altitude `z`, m.
#[must_use]
pub fn low_altitude(z: f64, intensity: f64) -> ([f64; 3], [f64; 3]) {
    let h = (z / FT).max(10.0);
    let k = 0.177 + 0.000823 * h;
    let l_uv = h / k.powf(1.2) * FT;
    let l_w = h * FT;
    let s_w = intensity * k.powf(0.4);
    ([l_uv, l_uv, l_w], [intensity, intensity, s_w])
}

impl Dryden {
    #[must_use]
    /// Dryden turbulence of horizontal intensity `intensity` (m/s rms; 0: off), seeded.
    pub fn new(intensity: f64, seed: u64) -> Self {
        Self {
            intensity,
            rng: ChaCha8Rng::seed_from_u64(seed),
            u: 0.0,
            v: (0.0, 0.0),
            w: (0.0, 0.0),
        }
    }

    /// Advances by `dt` at altitude `z` (m) with airspeed `airspeed` relative to the
    /// mean wind (m/s), and returns the turbulent wind in E, m/s.
    pub fn step(
        &mut self,
        dt: f64,
        z: f64,
        airspeed: f64,
        mean_wind_e: &Vector3<f64>,
    ) -> Vector3<f64> {
        if self.intensity == 0.0 {
            return Vector3::zeros();
        }
        let v_air = airspeed.max(AIRSPEED_FLOOR);
        let (l, s) = low_altitude(z, self.intensity);
        let mut n = || -> f64 { StandardNormal.sample(&mut self.rng) };
        let (nu, nv, nw) = (n(), n(), n());
        // u: exact first-order Gauss-Markov with variance σ_u² and time constant L_u/V.
        let a = (-v_air * dt / l[0]).exp();
        self.u = a * self.u + s[0] * (1.0 - a * a).sqrt() * nu;
        let second = |state: &mut (f64, f64), tc: f64, sigma: f64, noise: f64| -> f64 {
            // ẋ1 = x2, ẋ2 = −x1/T² − 2 x2/T + n (unit-intensity white noise),
            // y = σ √T (x1/T² + √3 x2/T): variance σ² in steady state.
            let (x1, x2) = *state;
            let x2n = x2 + (-x1 / (tc * tc) - 2.0 * x2 / tc) * dt + dt.sqrt() * noise;
            let x1n = x1 + x2n * dt;
            *state = (x1n, x2n);
            sigma * tc.sqrt() * (x1n / (tc * tc) + 3f64.sqrt() * x2n / tc)
        };
        let gv = second(&mut self.v, l[1] / v_air, s[1], nv);
        let gw = second(&mut self.w, l[2] / v_air, s[2], nw);
        let horiz = Vector3::new(mean_wind_e.x, mean_wind_e.y, 0.0);
        let along = if horiz.norm() > 1e-9 {
            horiz.normalize()
        } else {
            Vector3::x()
        };
        let across = Vector3::z().cross(&along);
        along * self.u + across * gv + Vector3::z() * gw
    }
}
