//! QP solvers behind one interface, knowing nothing about drones. Two problem forms:
//!
//! - [`Qp`], a sparse QP
//!   ```text
//!   minimise  ½ zᵀ P z + qᵀ z
//!   subject to  A z = b,   lo ≤ C z ≤ hi
//!   ```
//!   solved by [`QpBackend`]s ([`ClarabelBackend`], `OsqpBackend` with the `osqp`
//!   feature);
//! - [`OcpQp`], an optimal-control QP in stage form (see [`ocp`]), solved by
//!   [`OcpBackend`]s: [`RiccatiBackend`] reads the stages directly, and any [`QpBackend`]
//!   takes it through [`Flattened`].
//!
//! The structure (which entries exist, and which sides of each inequality are finite) is
//! fixed when a backend is set up; the values are overwritten in place before each solve.
//! Callers write values in the order of their own triplet lists or stages; each backend
//! keeps an index map into its own storage, so an update copies numbers and allocates
//! nothing.
//!
//! Duals follow one convention for every backend: `P z + q + Aᵀ y_eq + Cᵀ y_in = 0`, with
//! `y_in > 0` on an active upper bound and `< 0` on an active lower bound.
#![allow(non_snake_case)]

mod clarabel_backend;
pub mod csc;
mod flat;
pub mod kkt;
pub mod ocp;
#[cfg(feature = "osqp")]
mod osqp_backend;
pub mod riccati;
mod solve;

pub use clarabel_backend::ClarabelBackend;
pub use csc::Triplets;
pub use flat::{Qp, QpBackend};
pub use kkt::{kkt_residuals, KktResiduals, KktWorkspace};
pub use ocp::{
    BackendReport, FlatReport, Flattened, InputStage, OcpBackend, OcpPattern, OcpQp, RiccatiReport,
    SolvePath, StateBound, StateStage,
};
#[cfg(feature = "osqp")]
pub use osqp_backend::OsqpBackend;
pub use riccati::RiccatiBackend;
pub use solve::{QpError, QpResult, QpSettings, QpStatus, MAX_ITERATIONS};
