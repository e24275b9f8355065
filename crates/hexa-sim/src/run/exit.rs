//! Why a flight ends before its duration.

use std::fmt;

use hexa_model::{
    layout::{THETA, Z},
    State,
};

/// Pitch beyond which a run counts as diverged, rad (docs/model.md).
pub const DIVERGED_PITCH: f64 = 1.5;

/// Why a run stopped before its duration: an outcome of the flight, not an error of the
/// program. Its text (`Display`) is `summary.json`'s `diverged_reason`.
#[derive(Debug, Clone, PartialEq)]
pub enum ExitReason {
    /// The true state left the flight envelope at `t`.
    Envelope {
        /// Simulated time, s.
        t: f64,
        /// Which limit.
        limit: Envelope,
    },
    /// The plant's model refused to step from `t` (a domain guard of the model).
    Model {
        /// Simulated time, s.
        t: f64,
        /// The model's error, in words.
        error: String,
    },
    /// The controller returned an error at `t`.
    Controller {
        /// Simulated time, s.
        t: f64,
        /// Its error, in words.
        error: String,
    },
    /// The estimator had no state to give at `t`.
    NoEstimate {
        /// Simulated time, s.
        t: f64,
    },
    /// The estimator refused a reading delivered at `t`.
    Reading {
        /// Simulated time, s.
        t: f64,
        /// Its error, in words.
        error: String,
    },
}

/// The limits of the flight envelope a state can leave.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Envelope {
    /// Some state entry is NaN or infinite.
    NonFinite,
    /// |θ| reached [`DIVERGED_PITCH`]; the pitch's magnitude, rad.
    Pitch(f64),
    /// Below the ground; the altitude, m.
    Ground(f64),
}

impl Envelope {
    /// The limit `x` is beyond, if any (checked in this order).
    #[must_use]
    pub fn left_by(x: &State) -> Option<Self> {
        if x.iter().any(|v| !v.is_finite()) {
            return Some(Self::NonFinite);
        }
        if x[THETA].abs() >= DIVERGED_PITCH {
            return Some(Self::Pitch(x[THETA].abs()));
        }
        if x[Z] < 0.0 {
            return Some(Self::Ground(x[Z]));
        }
        None
    }
}

impl fmt::Display for Envelope {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::NonFinite => write!(f, "non-finite state"),
            Self::Pitch(theta) => write!(
                f,
                "pitch |theta| = {theta:.3} rad reached the limit of {DIVERGED_PITCH} rad"
            ),
            Self::Ground(z) => write!(f, "hit the ground (z = {z:.3} m)"),
        }
    }
}

impl fmt::Display for ExitReason {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Envelope { t, limit } => write!(f, "{limit} at t = {t:.3} s"),
            Self::Model { t, error } => write!(f, "model domain left at t = {t:.3} s: {error}"),
            Self::Controller { t, error } => {
                write!(f, "controller stopped at t = {t:.3} s: {error}")
            }
            Self::NoEstimate { t } => write!(f, "the estimator has no state at t = {t:.3} s"),
            Self::Reading { t, error } => {
                write!(
                    f,
                    "the estimator refused a reading at t = {t:.3} s: {error}"
                )
            }
        }
    }
}

/// Serialises as its text, the form `summary.json` has always had.
impl serde::Serialize for ExitReason {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(self)
    }
}
