//! Quadratic weights on the state error and thrust deviation, shared by LQR and MPC.

use hexa_model::{MatA, State, Thrusts, NU, NX};
use nalgebra::SMatrix;

/// Diagonal weights: `Q = diag(q)`, `R = diag(r)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Weights {
    pub q: State,
    pub r: Thrusts,
}

impl Weights {
    /// From per-block weights: position, velocity, attitude, rates (3 each), thrust (6).
    #[must_use]
    pub fn from_blocks(
        position: [f64; 3],
        velocity: [f64; 3],
        attitude: [f64; 3],
        rates: [f64; 3],
        thrust: [f64; NU],
    ) -> Self {
        let mut q = State::zeros();
        for i in 0..3 {
            q[i] = position[i];
            q[3 + i] = velocity[i];
            q[6 + i] = attitude[i];
            q[9 + i] = rates[i];
        }
        Self {
            q,
            r: Thrusts::from_column_slice(&thrust),
        }
    }

    #[must_use]
    pub fn q_matrix(&self) -> MatA {
        MatA::from_diagonal(&self.q)
    }

    #[must_use]
    pub fn r_matrix(&self) -> SMatrix<f64, NU, NU> {
        SMatrix::<f64, NU, NU>::from_diagonal(&self.r)
    }

    /// The INTERFACE.md defaults: position 50, velocity 5, attitude 5, rates 0.5,
    /// thrust 0.01.
    #[must_use]
    pub fn interface_defaults() -> Self {
        Self::from_blocks([50.0; 3], [5.0; 3], [5.0; 3], [0.5; 3], [0.01; NU])
    }

    /// Every weight finite; Q ≥ 0, R > 0.
    #[must_use]
    pub fn is_valid(&self) -> bool {
        self.q.iter().all(|v| v.is_finite() && *v >= 0.0)
            && self.r.iter().all(|v| v.is_finite() && *v > 0.0)
    }
}

const _: () = assert!(NX == 12);
