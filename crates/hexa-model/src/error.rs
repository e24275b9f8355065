//! The model's typed errors: the domain guard and parameter validation.

use thiserror::Error;

/// What the model refuses to evaluate, and why.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum ModelError {
    /// |cos θ| below the guard: the Euler-rate map S(σ) is singular (gimbal lock).
    #[error("gimbal lock: |cos(theta)| = {cos_theta:.3e} < 1e-6 (theta = {theta} rad)")]
    GimbalLock { theta: f64, cos_theta: f64 },
    /// A state, input or disturbance entry is NaN or infinite.
    #[error("non-finite {what}[{index}] = {value}")]
    NonFinite {
        what: &'static str,
        index: usize,
        value: f64,
    },
    /// A vehicle parameter is out of its range.
    #[error("vehicle.{key} = {value}: {reason}")]
    BadParameter {
        key: &'static str,
        value: f64,
        reason: &'static str,
    },
}
