//! Fixed-step explicit integrators, generic over the state dimension so that the plant
//! can carry extra states (rotor lag) beside the model's twelve.

use nalgebra::SVector;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// The plant's integration scheme.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Serialize, JsonSchema, Default)]
#[serde(rename_all = "lowercase")]
pub enum Integrator {
    /// Explicit Euler, order 1.
    Euler,
    /// Heun's method (explicit trapezoid), order 2: the paper's "Runge-Kutta 2".
    Rk2,
    /// The classical fourth-order Runge-Kutta method.
    #[default]
    Rk4,
}

impl Integrator {
    /// One step of length `dt` of `ẋ = f(x)`.
    ///
    /// # Errors
    /// Whatever `f` returns at any stage.
    pub fn step<const N: usize, E>(
        self,
        mut f: impl FnMut(&SVector<f64, N>) -> Result<SVector<f64, N>, E>,
        x: &SVector<f64, N>,
        dt: f64,
    ) -> Result<SVector<f64, N>, E> {
        Ok(match self {
            Self::Euler => x + f(x)? * dt,
            Self::Rk2 => {
                let k1 = f(x)?;
                let k2 = f(&(x + k1 * dt))?;
                x + (k1 + k2) * (0.5 * dt)
            }
            Self::Rk4 => {
                let k1 = f(x)?;
                let k2 = f(&(x + k1 * (0.5 * dt)))?;
                let k3 = f(&(x + k2 * (0.5 * dt)))?;
                let k4 = f(&(x + k3 * dt))?;
                x + (k1 + (k2 + k3) * 2.0 + k4) * (dt / 6.0)
            }
        })
    }

    /// Name as in problem files.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Self::Euler => "euler",
            Self::Rk2 => "rk2",
            Self::Rk4 => "rk4",
        }
    }
}
