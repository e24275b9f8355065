//! Controllers for the hexacopter: references with flatness feed-forward, LQR about the
//! reference, and the linear-time-varying MPC.
#![allow(non_snake_case)]

pub mod flatness;
pub mod riccati;
pub mod trajectory;

pub use flatness::{Flatness, RefPoint};
pub use trajectory::{FlatOutput, Trajectory, Waypoints};
