//! Closed-loop simulation of the hexacopter: problem files, the plant (the full
//! nonlinear model with disturbances, rotor limits, failures and optional rotor lag),
//! Dryden turbulence, time events, metrics and the per-step log.

pub mod plant;
pub mod problem;
pub mod run;
pub mod sweep;
pub mod turbulence;

pub use problem::{load, load_vehicle, parse, Problem, ProblemError};
pub use run::{
    build_controller, build_mpc, log_header, mpc_config, reference, run, run_with, LogRow,
    Percentiles, RunOutput, Summary,
};
