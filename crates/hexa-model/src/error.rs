//! The model's typed errors: the domain guard and parameter validation.

use thiserror::Error;

/// What the model refuses to evaluate, and why.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum ModelError {
    /// |cos θ| below the guard: the Euler-rate map S(σ) is singular (gimbal lock).
    #[error("gimbal lock: |cos(theta)| = {cos_theta:.3e} < 1e-6 (theta = {theta} rad)")]
    GimbalLock {
        /// The pitch, rad.
        theta: f64,
        /// Its cosine.
        cos_theta: f64,
    },
    /// A state, input or disturbance entry is NaN or infinite.
    #[error("non-finite {what}[{index}] = {value}")]
    NonFinite {
        /// Which argument ("state", "thrust", "wind", …).
        what: &'static str,
        /// The entry.
        index: usize,
        /// Its value.
        value: f64,
    },
    /// A vehicle parameter is out of its range.
    #[error("vehicle.{key} = {value}: {reason}")]
    BadParameter {
        /// The parameter's key, as under `[vehicle]`.
        key: &'static str,
        /// Its value.
        value: f64,
        /// Why it is refused.
        reason: &'static str,
    },
}
