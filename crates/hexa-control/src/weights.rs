//! Quadratic weights on the state error and thrust deviation, shared by LQR and MPC.

use hexa_model::{MatA, State, Thrusts, NU, NX};
use nalgebra::SMatrix;

use hexa_model::ConfigError;

/// Diagonal weights `Q = diag(q)` ≥ 0 and `R = diag(r)` > 0, checked when built.
///
/// ```
/// use hexa_control::Weights;
/// let w = Weights::from_blocks([50.0; 3], [5.0; 3], [5.0; 3], [0.5; 3], [0.01; 6])?;
/// assert_eq!(w, Weights::interface_defaults());
/// let e = Weights::from_blocks([50.0; 3], [5.0; 3], [5.0; 3], [0.5; 3], [0.0; 6]).unwrap_err();
/// assert_eq!(e.field, "weights.thrust");
/// # Ok::<(), hexa_control::ConfigError>(())
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Weights<const ROTORS: usize = NU> {
    q: State,
    r: Thrusts<ROTORS>,
}

/// The block names of Q, as a problem file's `[controller.weights]` spells them.
const Q_BLOCKS: [&str; 4] = ["position", "velocity", "attitude", "rates"];

impl<const ROTORS: usize> Weights<ROTORS> {
    /// From the diagonals of Q (12, not negative) and R (one per rotor, positive), all
    /// finite.
    ///
    /// # Errors
    /// [`ConfigError`] naming the block (`weights.position`, …, `weights.thrust`) and
    /// the entry that is out of range.
    pub fn new(q: State, r: Thrusts<ROTORS>) -> Result<Self, ConfigError> {
        for (i, v) in q.iter().enumerate() {
            if !(v.is_finite() && *v >= 0.0) {
                return Err(ConfigError::new(
                    format!("weights.{}", Q_BLOCKS[i / 3]),
                    format!(
                        "entry {} is {v}: must be finite and not negative (Q >= 0)",
                        i % 3 + 1
                    ),
                ));
            }
        }
        for (i, v) in r.iter().enumerate() {
            if !(v.is_finite() && *v > 0.0) {
                return Err(ConfigError::new(
                    "weights.thrust",
                    format!("entry {} is {v}: must be positive (R > 0)", i + 1),
                ));
            }
        }
        Ok(Self { q, r })
    }

    /// From per-block weights: position, velocity, attitude, rates (3 each), thrust (one
    /// per rotor).
    ///
    /// # Errors
    /// As [`Weights::new`].
    pub fn from_blocks(
        position: [f64; 3],
        velocity: [f64; 3],
        attitude: [f64; 3],
        rates: [f64; 3],
        thrust: [f64; ROTORS],
    ) -> Result<Self, ConfigError> {
        let mut q = State::zeros();
        for i in 0..3 {
            q[i] = position[i];
            q[3 + i] = velocity[i];
            q[6 + i] = attitude[i];
            q[9 + i] = rates[i];
        }
        Self::new(q, Thrusts::<ROTORS>::from_column_slice(&thrust))
    }

    /// The diagonal of Q.
    #[must_use]
    pub fn q(&self) -> &State {
        &self.q
    }

    /// The diagonal of R.
    #[must_use]
    pub fn r(&self) -> &Thrusts<ROTORS> {
        &self.r
    }

    #[must_use]
    /// `Q = diag(q)`.
    pub fn q_matrix(&self) -> MatA {
        MatA::from_diagonal(&self.q)
    }

    #[must_use]
    /// `R = diag(r)`.
    pub fn r_matrix(&self) -> SMatrix<f64, ROTORS, ROTORS> {
        SMatrix::<f64, ROTORS, ROTORS>::from_diagonal(&self.r)
    }

    /// The default weights: position 50, velocity 5, attitude 5, rates 0.5,
    /// thrust 0.01.
    #[must_use]
    pub fn interface_defaults() -> Self {
        let [p, v, a, w, t] = DEFAULT_BLOCKS;
        let mut q = State::zeros();
        for (b, value) in [p, v, a, w].into_iter().enumerate() {
            q.fixed_rows_mut::<3>(3 * b).fill(value);
        }
        Self {
            q,
            r: Thrusts::<ROTORS>::repeat(t),
        }
    }
}

/// The default of each weight block: position, velocity, attitude, rates,
/// thrust (the one place these numbers are written).
pub const DEFAULT_BLOCKS: [f64; 5] = [50.0, 5.0, 5.0, 0.5, 0.01];

const _: () = assert!(NX == 12);
