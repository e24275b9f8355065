//! Closed-loop simulation of the hexacopter: the plant (the full nonlinear model with
//! disturbances, rotor limits, failures and optional rotor lag), Dryden turbulence, time
//! events, the loop in named stages with its metrics and log, and problem files that
//! build all of it from TOML.
//!
//! Layers, each using only those before it: [`scenario`] and [`plant`] (the world),
//! [`run`] (the loop), [`problem`] (a file format that builds a scenario, a reference and
//! a controller), [`sweep`] (many problems drawn from one).

pub mod plant;
pub mod problem;
pub mod run;
pub mod scenario;
pub mod schema;
pub mod sensors;
mod source;
pub mod sweep;
pub mod turbulence;

pub use hexa_estimation::{Estimate, Estimator, PassThrough, Reading};
pub use problem::{
    load, load_any, load_any_vehicle, load_vehicle, parse, parse_any, parse_trajectory,
    AnyController, AnyProblem, ControllerSettings, Flight, Problem, ProblemError,
};
pub use problem::{EstimationSettings, EstimatorKind};
pub use run::{
    estimate_header, log_header, Envelope, EstimateRow, EstimationRecord, EstimationSummary,
    EventRecord, ExitReason, FlightRecorder, LogRow, LoopEnd, Percentiles, PhasePercentiles,
    Recorder, RunOutput, SensorSummary, Simulation, StepRecord, Summary, TIMED_COLUMNS,
};
pub use scenario::{DisturbanceSettings, Event, EventKind, Scenario};
pub use sensors::{Sensors, SimulatedSensors, TrueState};
