//! Fixed-step explicit integrators, generic over the state ([`FlowState`]) so that the
//! plant can carry extra states (rotor lag) beside the model's twelve.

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

/// What the integrators step: a vector space's two operations. The plant's state with
/// rotor lag is the pair (model state, rotor thrusts), whose size `NX + ROTORS` no const
/// parameter can name; a pair steps entry by entry exactly as the stacked vector would.
pub trait FlowState: Sized {
    /// `self + k h`.
    #[must_use]
    fn plus_scaled(&self, k: &Self, h: f64) -> Self;
    /// `self + other`.
    #[must_use]
    fn plus(&self, other: &Self) -> Self;
}

impl<const N: usize> FlowState for SVector<f64, N> {
    fn plus_scaled(&self, k: &Self, h: f64) -> Self {
        self + k * h
    }
    fn plus(&self, other: &Self) -> Self {
        self + other
    }
}

impl<A: FlowState, B: FlowState> FlowState for (A, B) {
    fn plus_scaled(&self, k: &Self, h: f64) -> Self {
        (self.0.plus_scaled(&k.0, h), self.1.plus_scaled(&k.1, h))
    }
    fn plus(&self, other: &Self) -> Self {
        (self.0.plus(&other.0), self.1.plus(&other.1))
    }
}

impl Integrator {
    /// One step of length `dt` of `ẋ = f(x)`.
    ///
    /// # Errors
    /// Whatever `f` returns at any stage.
    pub fn step<S: FlowState, E>(
        self,
        mut f: impl FnMut(&S) -> Result<S, E>,
        x: &S,
        dt: f64,
    ) -> Result<S, E> {
        Ok(match self {
            Self::Euler => x.plus_scaled(&f(x)?, dt),
            Self::Rk2 => {
                let k1 = f(x)?;
                let k2 = f(&x.plus_scaled(&k1, dt))?;
                x.plus_scaled(&k1.plus(&k2), 0.5 * dt)
            }
            Self::Rk4 => {
                // x + (k1 + (k2 + k3) 2 + k4) dt/6, in the order the terms were always summed.
                let k1 = f(x)?;
                let k2 = f(&x.plus_scaled(&k1, 0.5 * dt))?;
                let k3 = f(&x.plus_scaled(&k2, 0.5 * dt))?;
                let k4 = f(&x.plus_scaled(&k3, dt))?;
                let sum = k1.plus_scaled(&k2.plus(&k3), 2.0).plus(&k4);
                x.plus_scaled(&sum, dt / 6.0)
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
