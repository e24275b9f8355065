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
    #[error("vehicle.{key} = {}: {reason}", short(*.value))]
    BadParameter {
        /// The parameter's key, as under `[vehicle]`.
        key: &'static str,
        /// Its value.
        value: f64,
        /// Why it is refused.
        reason: &'static str,
    },
    /// The rotor table (or a preset key beside it) is refused.
    #[error("{}", rotor_message(*.rotor, .key, .reason))]
    BadRotors {
        /// The row, from 0; `None` for the table as a whole or a key of `[vehicle]`.
        rotor: Option<usize>,
        /// The key: a row's (`axis`, `efficiency`, …) or `[vehicle]`'s (`airframe`, `cant`).
        key: &'static str,
        /// Why it is refused, starting with the value.
        reason: String,
    },
}

fn rotor_message(rotor: Option<usize>, key: &str, reason: &str) -> String {
    match rotor {
        Some(i) => format!("vehicle.rotors: rotor {} {key} {reason}", i + 1),
        None => format!("vehicle.{key}: {reason}"),
    }
}

/// A setting that is out of its range. `field` is the setting's name as a problem file
/// spells it (`controller.delay`, `estimator.rate`, `horizon`), so that a loader can
/// point at the key.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[error("{field}: {reason}")]
pub struct ConfigError {
    /// The setting, dotted for nested tables.
    pub field: String,
    /// What is wrong with its value, starting with the value.
    pub reason: String,
}

impl ConfigError {
    /// An error for `field`.
    pub fn new(field: impl Into<String>, reason: impl Into<String>) -> Self {
        Self {
            field: field.into(),
            reason: reason.into(),
        }
    }
}

/// `v` if it is a positive finite number, else an error for `field` that shows the value
/// with its `unit` (`" s"`, or `""`).
///
/// # Errors
/// [`ConfigError`] for `field`.
pub fn positive(field: &str, v: f64, unit: &str) -> Result<f64, ConfigError> {
    if !(v.is_finite() && v > 0.0) {
        return Err(ConfigError::new(
            field,
            format!("{v}{unit}: must be a positive finite number"),
        ));
    }
    Ok(v)
}

/// A number as a person reads it: plain when moderate, in scientific notation when very
/// large or small (`1e200`, not two hundred digits).
#[must_use]
pub fn short(v: f64) -> String {
    let a = v.abs();
    if a != 0.0 && a.is_finite() && !(1e-4..1e6).contains(&a) {
        format!("{v:e}")
    } else {
        format!("{v}")
    }
}
