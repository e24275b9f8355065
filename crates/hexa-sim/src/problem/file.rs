//! The problem file's schema: what serde reads (unknown keys refused) and schemars
//! describes, before any check.

use hexa_control::{
    CascadeGains, ControllerKind, Linearisation, OpenLoopInputs, Se3Settings, SlackPenalty,
    SolverKind,
};
use hexa_model::{Integrator, VehicleParams};
use schemars::JsonSchema;
use serde::Deserialize;

use super::estimation::{EstimatorFile, SensorsFile};
use crate::source::Scalars;

#[derive(Debug, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub(crate) struct File {
    /// The problem's name: the default output directory `out/<name>/` and the name in
    /// summaries. Default: the file's stem.
    pub(super) name: Option<String>,
    /// The plant's vehicle: overrides of the default hexacopter's parameters.
    #[serde(default)]
    pub(super) vehicle: VehicleParams,
    /// The plant simulation: duration, step and integrator.
    pub(super) sim: SimFile,
    /// The reference the controller tracks.
    pub(super) trajectory: TrajectoryFile,
    /// The state the run starts in. Default: hovering at rest at the reference's start
    /// position and heading.
    pub(super) initial: Option<InitialFile>,
    /// The controller that flies.
    #[serde(default)]
    pub(super) controller: ControllerFile,
    /// The disturbances acting from the start: mean wind, turbulence, body force and
    /// moment.
    #[serde(default)]
    pub(super) disturbance: DisturbanceFile,
    /// Changes during the flight, in time order: rotor failures, wind, force and moment
    /// steps, sensor outages.
    #[serde(default)]
    pub(super) events: Vec<EventFile>,
    /// Simulated sensors; with them the controller flies on an estimate. Absent: the
    /// controller reads the true state.
    pub(super) sensors: Option<SensorsFile>,
    /// The estimator on the sensors (or a disturbance observer on the true state).
    pub(super) estimator: Option<EstimatorFile>,
    /// Monte Carlo ranges for `hexa-mpc sweep` (other commands check it and fly without it).
    #[serde(default, rename = "sweep")]
    #[schemars(with = "Option<SweepFile>")]
    pub(super) _sweep: Option<serde::de::IgnoredAny>,
}

#[derive(Debug, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub(super) struct SimFile {
    /// Length of the flight, s; > 0, at most 3600.
    pub(super) duration: f64,
    /// Plant integration step, s; > 0, and the control period must be a whole number of
    /// steps.
    #[serde(default = "default_dt")]
    pub(super) dt: f64,
    /// The plant's integration scheme.
    #[serde(default)]
    pub(super) integrator: Integrator,
}

fn default_dt() -> f64 {
    0.002
}

#[derive(Debug, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub(super) struct TrajectoryFile {
    /// The trajectory's shape; each kind reads only its own keys, any other key is an
    /// error.
    pub(super) kind: hexa_control::trajectory::TrajectoryKind,
    /// `figure8`, `circle`, `helix`: centre [x, y, z], m, E frame (z up).
    pub(super) center: Option<[f64; 3]>,
    /// `figure8`: half-widths [a, b], m: x = cx + a sin(wt), y = cy + b sin(2wt).
    pub(super) size: Option<[f64; 2]>,
    /// `figure8`, `circle`, `helix`: seconds per lap; > 0.
    pub(super) period: Option<f64>,
    /// Heading held along the trajectory, rad (every kind but `waypoints` with
    /// `headings`).
    #[serde(default)]
    pub(super) yaw: f64,
    /// `circle`, `helix`: radius, m; > 0.
    pub(super) radius: Option<f64>,
    /// `helix`: climb rate, m/s.
    pub(super) climb: Option<f64>,
    /// `hover`: the point held [x, y, z], m.
    pub(super) position: Option<[f64; 3]>,
    /// `step`: the start point [x, y, z], m.
    pub(super) from: Option<[f64; 3]>,
    /// `step`: the end point [x, y, z], m.
    pub(super) to: Option<[f64; 3]>,
    /// `step`: time of the step, s; ≥ 0.
    pub(super) at: Option<f64>,
    /// `waypoints`: the points [[x, y, z], ...], m, at least two.
    pub(super) points: Option<Vec<[f64; 3]>>,
    /// `waypoints`: the time of each point, s, increasing from 0.
    pub(super) times: Option<Vec<f64>>,
    /// Waypoints: a heading per point (rad, unwrapped) instead of one `yaw`.
    pub(super) headings: Option<Vec<f64>>,
}

#[derive(Debug, Deserialize, JsonSchema, Default)]
#[serde(deny_unknown_fields)]
pub(super) struct InitialFile {
    /// "reference": the reference's state and thrusts at t0 (no other key then).
    #[schemars(extend("enum" = ["reference"]))]
    pub(super) from: Option<String>,
    /// Start position [x, y, z], m, E frame. Default: the reference's start.
    pub(super) position: Option<[f64; 3]>,
    /// Start velocity [u, v, w], m/s, body frame.
    #[serde(default)]
    pub(super) velocity: [f64; 3],
    /// Start attitude [φ, θ, ψ], rad (Z-Y-X Euler angles). Default: level, at the
    /// reference's heading.
    pub(super) attitude: Option<[f64; 3]>,
    /// Start body rates [p, q, r], rad/s.
    #[serde(default)]
    pub(super) rates: [f64; 3],
}

#[derive(Debug, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub(super) struct ControllerFile {
    /// Which controller flies.
    #[serde(default)]
    pub(super) kind: ControllerKind,
    /// Control rate, Hz; > 0, and its period a whole number of plant steps.
    #[serde(default = "default_rate")]
    pub(super) rate: f64,
    /// MPC horizon, stages; 1 to 1000.
    #[serde(default = "default_horizon")]
    pub(super) horizon: i64,
    /// The MPC's QP backend.
    #[serde(default)]
    pub(super) solver: SolverKind,
    /// Where the MPC linearises the model along the horizon.
    #[serde(default)]
    pub(super) linearisation: Linearisation,
    /// How far a stage's linearisation point may move before it is linearised again.
    #[serde(default = "default_linearisation_reuse")]
    pub(super) linearisation_reuse: f64,
    /// Bound on roll and pitch, rad; > 0, at most 1.5. Absent: no bound.
    pub(super) max_tilt: Option<f64>,
    /// Which state bounds are soft (`["tilt"]`), priced by `slack`.
    #[serde(default)]
    pub(super) soft: Vec<SoftBound>,
    /// Prices of violating the soft bounds named in `soft`.
    pub(super) slack: Option<SlackPenalty>,
    /// Bound on each rotor's thrust rate, N/s; > 0. Absent: no bound.
    pub(super) max_slew: Option<f64>,
    /// Seconds from computing a command to its acting (a multiple of the plant step).
    #[serde(default)]
    pub(super) delay: f64,
    /// Whether the controller plans for the state at the time its command acts.
    #[serde(default = "default_true")]
    pub(super) delay_compensation: bool,
    /// Whether the commands are prefiltered for the rotor lag of the controller's vehicle.
    #[serde(default)]
    pub(super) lag_compensation: bool,
    /// Check every answer against KKT residuals from the QP data before flying it.
    #[serde(default)]
    pub(super) verify: bool,
    /// Deadline on each MPC step's solve, s; > 0. Absent: none. The solve stops after the
    /// iterations that fit (the deadline over `iteration_time`, at least one) and flies
    /// its best iterate, its thrusts moved into their bounds, counted
    /// (`deadline_exits`).
    pub(super) deadline: Option<f64>,
    /// What one solver iteration costs on the computer that flies, s; > 0, only with
    /// `deadline` (`hexa-mpc bench` measures it: `us_per_iteration`). Absent: the
    /// reference machine's cost for the solver and horizon.
    pub(super) iteration_time: Option<f64>,
    /// The MPC's and LQR's quadratic weights.
    #[serde(default)]
    pub(super) weights: WeightsFile,
    /// The controller's own model, if it differs from the plant's (model mismatch): keys
    /// given here override the plant's `[vehicle]`.
    pub(super) vehicle: Option<VehicleParams>,
    /// The paper's constant mixer inputs, for `kind = "open-loop"`.
    pub(super) open_loop: Option<OpenLoopInputs>,
    /// The SE(3) controller's bandwidths, flown when `kind = "se3"` (or `--controller
    /// se3`): a file may hold the gains of several controllers to switch between.
    pub(super) se3: Option<Se3Settings>,
    /// The PX4-style cascade's gains, flown when `kind = "cascade"` (or `--controller
    /// cascade`).
    pub(super) cascade: Option<CascadeGains>,
}

impl Default for ControllerFile {
    fn default() -> Self {
        Self {
            kind: ControllerKind::default(),
            rate: default_rate(),
            horizon: default_horizon(),
            solver: SolverKind::default(),
            linearisation: Linearisation::default(),
            linearisation_reuse: default_linearisation_reuse(),
            max_tilt: None,
            soft: Vec::new(),
            slack: None,
            max_slew: None,
            delay: 0.0,
            delay_compensation: true,
            lag_compensation: false,
            verify: false,
            deadline: None,
            iteration_time: None,
            weights: WeightsFile::default(),
            vehicle: None,
            open_loop: None,
            se3: None,
            cascade: None,
        }
    }
}

/// A state bound a problem file can make soft.
#[derive(Debug, Deserialize, JsonSchema, Clone, Copy, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub(super) enum SoftBound {
    /// `max_tilt`.
    Tilt,
}

fn default_true() -> bool {
    true
}

fn default_linearisation_reuse() -> f64 {
    hexa_control::DEFAULT_LINEARISATION_REUSE
}

fn default_rate() -> f64 {
    50.0
}
fn default_horizon() -> i64 {
    20
}

#[derive(Debug, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub(super) struct WeightsFile {
    /// Weight on the position error (one number, or three: x, y, z).
    #[serde(default = "w_position")]
    pub(super) position: Scalars,
    /// Weight on the body-velocity error (one number or three).
    #[serde(default = "w_velocity")]
    pub(super) velocity: Scalars,
    /// Weight on the attitude error (one number or three: φ, θ, ψ).
    #[serde(default = "w_attitude")]
    pub(super) attitude: Scalars,
    /// Weight on the body-rate error (one number or three).
    #[serde(default = "w_rates")]
    pub(super) rates: Scalars,
    /// Weight on each rotor's deviation from the reference thrust (one number or six).
    #[serde(default = "w_thrust")]
    pub(super) thrust: Scalars,
}

use hexa_control::weights::DEFAULT_BLOCKS;
fn w_position() -> Scalars {
    Scalars::One(DEFAULT_BLOCKS[0])
}
fn w_velocity() -> Scalars {
    Scalars::One(DEFAULT_BLOCKS[1])
}
fn w_attitude() -> Scalars {
    Scalars::One(DEFAULT_BLOCKS[2])
}
fn w_rates() -> Scalars {
    Scalars::One(DEFAULT_BLOCKS[3])
}
fn w_thrust() -> Scalars {
    Scalars::One(DEFAULT_BLOCKS[4])
}

impl Default for WeightsFile {
    fn default() -> Self {
        Self {
            position: w_position(),
            velocity: w_velocity(),
            attitude: w_attitude(),
            rates: w_rates(),
            thrust: w_thrust(),
        }
    }
}

#[derive(Debug, Deserialize, JsonSchema, Default)]
#[serde(deny_unknown_fields)]
pub(super) struct DisturbanceFile {
    /// Mean wind [x, y, z], m/s, E frame; enters through the drag.
    #[serde(default)]
    pub(super) wind: [f64; 3],
    /// Dryden turbulence intensity σ_u = σ_v, m/s; ≥ 0 (0: off).
    #[serde(default)]
    pub(super) turbulence: f64,
    /// Seed of the turbulence (and of the sensors' errors unless `[sensors] seed`); ≥
    /// 0.
    #[serde(default = "default_seed")]
    pub(super) seed: i64,
    /// Constant body force [x, y, z], N, body frame.
    #[serde(default)]
    pub(super) force: [f64; 3],
    /// Constant body moment [x, y, z], N m, body frame.
    #[serde(default)]
    pub(super) moment: [f64; 3],
}

fn default_seed() -> i64 {
    1
}

#[derive(Debug, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub(super) struct EventFile {
    /// Time of the event, s; ≥ 0, events in time order.
    pub(super) at: f64,
    /// Rotor index 1–6 that gives no thrust from then on; the controller is told at
    /// once.
    pub(super) rotor_failure: Option<i64>,
    /// The mean wind from then on [x, y, z], m/s, E frame.
    pub(super) wind: Option<[f64; 3]>,
    /// The body force from then on [x, y, z], N.
    pub(super) force: Option<[f64; 3]>,
    /// The body moment from then on [x, y, z], N m.
    pub(super) moment: Option<[f64; 3]>,
    /// A sensor that stops reading from then on.
    #[schemars(extend("enum" = ["imu", "position", "velocity", "attitude", "heading", "baro"]))]
    pub(super) sensor_outage: Option<String>,
    /// A sensor that reads again after an outage.
    #[schemars(extend("enum" = ["imu", "position", "velocity", "attitude", "heading", "baro"]))]
    pub(super) sensor_resume: Option<String>,
}

/// The `[sweep]` table: uniform ranges `[lo, hi]`.
#[derive(Debug, Deserialize, JsonSchema, Default)]
#[serde(deny_unknown_fields)]
pub(crate) struct SweepFile {
    /// Mean horizontal wind speed range [lo, hi], m/s; ≥ 0.
    pub(crate) wind_speed: Option<[f64; 2]>,
    /// Direction the wind blows towards, range [lo, hi], degrees from +x towards +y.
    pub(crate) wind_direction: Option<[f64; 2]>,
    /// Turbulence intensity range [lo, hi], m/s; ≥ 0.
    pub(crate) turbulence: Option<[f64; 2]>,
    /// Multiplier of the plant's mass, range [lo, hi]; > 0 (the controller keeps its
    /// model).
    pub(crate) mass_scale: Option<[f64; 2]>,
    /// Multiplier of the plant's three inertias, range [lo, hi]; > 0.
    pub(crate) inertia_scale: Option<[f64; 2]>,
    /// When the drawn rotor failure happens, range [lo, hi], s.
    pub(crate) rotor_failure_time: Option<[f64; 2]>,
    /// Which rotor fails, range [lo, hi], 1–6.
    pub(crate) rotor_failure_index: Option<[i64; 2]>,
    /// Probability that a run loses one rotor; 0 to 1.
    #[serde(default)]
    pub(crate) rotor_failure_probability: f64,
    /// Seed of the draws: run i draws from (seed, i); ≥ 0.
    #[serde(default = "default_seed")]
    pub(crate) seed: i64,
}
