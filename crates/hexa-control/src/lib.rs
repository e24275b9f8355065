//! Controllers for the hexacopter: references with flatness feed-forward, LQR about the
//! reference, and the linear-time-varying MPC.
#![allow(non_snake_case)]

pub mod allocation;
pub mod authority;
pub mod cascade;
pub mod config;
pub mod controller;
pub mod deadline;
pub mod delay;
pub mod flatness;
pub mod lag;
pub mod lqr;
pub mod mpc;
pub mod open_loop;
pub mod riccati;
pub mod se3;
pub mod trajectory;
pub mod weights;

pub use allocation::{Priorities, PrioritisedAllocation};
pub use authority::{hover_authority, HoverAuthority};
pub use cascade::{CascadeController, CascadeGains};
pub use config::{
    ConfigError, ControllerKind, Linearisation, MpcConfig, SlackPenalty, SolverKind,
    DEFAULT_LINEARISATION_REUSE, MAX_HORIZON,
};
pub use controller::{
    state_error, Clip, ControlError, ControlOutput, Controller, Fallback, FlatnessReference,
    PhaseTimes, Reference, StepStats, ThrustLimits, CLIP_TOLERANCE,
};
pub use deadline::Deadline;
pub use delay::DelayCompensated;
pub use flatness::{Flatness, RefPoint};
/// Re-exported: the QP types in [`Mpc`]'s signatures, so users need not depend on
/// `hexa-qp` themselves.
pub use hexa_qp::{
    BackendReport, FlatReport, Flattened, OcpBackend, OcpPattern, OcpQp, Qp, QpBackend, QpError,
    QpSettings, QpStatus, RiccatiReport, SolvePath, Triplets,
};
pub use lag::{followable_slew, LagCompensated};
pub use lqr::{hover_lqr, LqrController, LqrDesign};
pub use mpc::{Inspected, Mpc, MpcBackend, MpcQp};
pub use open_loop::{OpenLoopInputs, OpenLoopMixer};
pub use se3::{Se3Controller, Se3Gains, Se3Settings};
pub use trajectory::{FlatOutput, Trajectory, Waypoints};
pub use weights::Weights;
