//! Controllers for the hexacopter: references with flatness feed-forward, LQR about the
//! reference, and the linear-time-varying MPC.
#![allow(non_snake_case)]

pub mod controller;
pub mod flatness;
pub mod lqr;
pub mod mpc;
pub mod open_loop;
pub mod riccati;
pub mod trajectory;
pub mod weights;

pub use controller::{
    state_error, ControlError, ControlOutput, Controller, Fallback, Reference, StepStats,
    ThrustLimits,
};
pub use flatness::{Flatness, RefPoint};
pub use lqr::{hover_lqr, LqrController, LqrDesign};
pub use mpc::{Inspected, Linearisation, Mpc, MpcConfig, SolverKind};
pub use open_loop::OpenLoopMixer;
pub use trajectory::{FlatOutput, Trajectory, Waypoints};
pub use weights::Weights;
