//! Problem files: the TOML format of docs/problem-files.md (serde, unknown keys refused), read
//! into the library's own checked types: a [`Scenario`], a trajectory and the
//! controller's settings ([`MpcConfig`], [`Weights`], …), which build the reference and
//! the controller. The checks live in those types; the loader adds what only it knows:
//! the file, the key and its line, and unknown keys.

use std::path::Path;

use hexa_control::{
    CascadeController, CascadeGains, ConfigError, ControlError, Controller, ControllerKind,
    FlatnessReference, Linearisation, LqrController, Mpc, MpcConfig, OpenLoopInputs, OpenLoopMixer,
    Reference, Se3Controller, Se3Gains, SlackPenalty, SolverKind, Trajectory, Waypoints, Weights,
};
use hexa_model::{Actuator, Integrator, Model, State, Thrusts, Vehicle, VehicleParams, NU};
use nalgebra::Vector3;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

use crate::estimation_file::{EstimationSettings, EstimatorFile, EstimatorKind, SensorsFile};
use crate::run::{RunOutput, Simulation};
use crate::scenario::{DisturbanceSettings, Event, EventKind, Scenario};
use crate::sensors::SimulatedSensors;
pub use crate::source::ProblemError;
use crate::source::{read_text, Source};
use hexa_estimation::{DisturbanceObserver, Ekf, SensorKind};

// ---------------------------------------------------------------- file schema

#[derive(Debug, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub(crate) struct File {
    /// The problem's name: the default output directory `out/<name>/` and the name in
    /// summaries. Default: the file's stem.
    name: Option<String>,
    /// The plant's vehicle: overrides of the default hexacopter's parameters.
    #[serde(default)]
    vehicle: VehicleParams,
    /// The plant simulation: duration, step and integrator.
    sim: SimFile,
    /// The reference the controller tracks.
    trajectory: TrajectoryFile,
    /// The state the run starts in. Default: hovering at rest at the reference's start
    /// position and heading.
    initial: Option<InitialFile>,
    /// The controller that flies.
    #[serde(default)]
    controller: ControllerFile,
    /// The disturbances acting from the start: mean wind, turbulence, body force and
    /// moment.
    #[serde(default)]
    disturbance: DisturbanceFile,
    /// Changes during the flight, in time order: rotor failures, wind, force and moment
    /// steps, sensor outages.
    #[serde(default)]
    events: Vec<EventFile>,
    /// Simulated sensors; with them the controller flies on an estimate. Absent: the
    /// controller reads the true state.
    sensors: Option<SensorsFile>,
    /// The estimator on the sensors (or a disturbance observer on the true state).
    estimator: Option<EstimatorFile>,
    /// Monte Carlo ranges for `hexa-mpc sweep` (other commands check it and fly without it).
    #[serde(default, rename = "sweep")]
    #[schemars(with = "Option<crate::sweep::SweepFile>")]
    _sweep: Option<serde::de::IgnoredAny>,
}

#[derive(Debug, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
struct SimFile {
    /// Length of the flight, s; > 0, at most 3600.
    duration: f64,
    /// Plant integration step, s; > 0, and the control period must be a whole number of
    /// steps.
    #[serde(default = "default_dt")]
    dt: f64,
    /// The plant's integration scheme.
    #[serde(default)]
    integrator: Integrator,
}

fn default_dt() -> f64 {
    0.002
}

#[derive(Debug, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
struct TrajectoryFile {
    /// The trajectory's shape; each kind reads only its own keys, any other key is an
    /// error.
    kind: hexa_control::trajectory::TrajectoryKind,
    /// `figure8`, `circle`, `helix`: centre [x, y, z], m, E frame (z up).
    center: Option<[f64; 3]>,
    /// `figure8`: half-widths [a, b], m: x = cx + a sin(wt), y = cy + b sin(2wt).
    size: Option<[f64; 2]>,
    /// `figure8`, `circle`, `helix`: seconds per lap; > 0.
    period: Option<f64>,
    /// Heading held along the trajectory, rad (every kind but `waypoints` with
    /// `headings`).
    #[serde(default)]
    yaw: f64,
    /// `circle`, `helix`: radius, m; > 0.
    radius: Option<f64>,
    /// `helix`: climb rate, m/s.
    climb: Option<f64>,
    /// `hover`: the point held [x, y, z], m.
    position: Option<[f64; 3]>,
    /// `step`: the start point [x, y, z], m.
    from: Option<[f64; 3]>,
    /// `step`: the end point [x, y, z], m.
    to: Option<[f64; 3]>,
    /// `step`: time of the step, s; ≥ 0.
    at: Option<f64>,
    /// `waypoints`: the points [[x, y, z], ...], m, at least two.
    points: Option<Vec<[f64; 3]>>,
    /// `waypoints`: the time of each point, s, increasing from 0.
    times: Option<Vec<f64>>,
    /// Waypoints: a heading per point (rad, unwrapped) instead of one `yaw`.
    headings: Option<Vec<f64>>,
}

#[derive(Debug, Deserialize, JsonSchema, Default)]
#[serde(deny_unknown_fields)]
struct InitialFile {
    /// "reference": the reference's state and thrusts at t0 (no other key then).
    #[schemars(extend("enum" = ["reference"]))]
    from: Option<String>,
    /// Start position [x, y, z], m, E frame. Default: the reference's start.
    position: Option<[f64; 3]>,
    /// Start velocity [u, v, w], m/s, body frame.
    #[serde(default)]
    velocity: [f64; 3],
    /// Start attitude [φ, θ, ψ], rad (Z-Y-X Euler angles). Default: level, at the
    /// reference's heading.
    attitude: Option<[f64; 3]>,
    /// Start body rates [p, q, r], rad/s.
    #[serde(default)]
    rates: [f64; 3],
}

#[derive(Debug, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
struct ControllerFile {
    /// Which controller flies.
    #[serde(default)]
    kind: ControllerKind,
    /// Control rate, Hz; > 0, and its period a whole number of plant steps.
    #[serde(default = "default_rate")]
    rate: f64,
    /// MPC horizon, stages; 1 to 1000.
    #[serde(default = "default_horizon")]
    horizon: i64,
    /// The MPC's QP backend.
    #[serde(default)]
    solver: SolverKind,
    /// Where the MPC linearises the model along the horizon.
    #[serde(default)]
    linearisation: Linearisation,
    /// How far a stage's linearisation point may move before it is linearised again.
    #[serde(default = "default_linearisation_reuse")]
    linearisation_reuse: f64,
    /// Bound on roll and pitch, rad; > 0, at most 1.5. Absent: no bound.
    max_tilt: Option<f64>,
    /// Which state bounds are soft (`["tilt"]`), priced by `slack`.
    #[serde(default)]
    soft: Vec<SoftBound>,
    /// Prices of violating the soft bounds named in `soft`.
    slack: Option<SlackPenalty>,
    /// Bound on each rotor's thrust rate, N/s; > 0. Absent: no bound.
    max_slew: Option<f64>,
    /// Seconds from computing a command to its acting (a multiple of the plant step).
    #[serde(default)]
    delay: f64,
    /// Whether the controller plans for the state at the time its command acts.
    #[serde(default = "default_true")]
    delay_compensation: bool,
    /// Whether the commands are prefiltered for the rotor lag of the controller's vehicle.
    #[serde(default)]
    lag_compensation: bool,
    /// Check every answer against KKT residuals from the QP data before flying it.
    #[serde(default)]
    verify: bool,
    /// The MPC's and LQR's quadratic weights.
    #[serde(default)]
    weights: WeightsFile,
    /// The controller's own model, if it differs from the plant's (model mismatch): keys
    /// given here override the plant's `[vehicle]`.
    vehicle: Option<VehicleParams>,
    /// The paper's constant mixer inputs, for `kind = "open-loop"`.
    open_loop: Option<OpenLoopInputs>,
    /// The SE(3) controller's bandwidths, flown when `kind = "se3"` (or `--controller
    /// se3`): a file may hold the gains of several controllers to switch between.
    se3: Option<Se3Gains>,
    /// The PX4-style cascade's gains, flown when `kind = "cascade"` (or `--controller
    /// cascade`).
    cascade: Option<CascadeGains>,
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
enum SoftBound {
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

#[derive(Debug, Deserialize, Serialize, JsonSchema, Clone)]
#[serde(untagged)]
pub(crate) enum Scalars {
    One(f64),
    Many(Vec<f64>),
}

#[derive(Debug, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
struct WeightsFile {
    /// Weight on the position error (one number, or three: x, y, z).
    #[serde(default = "w_position")]
    position: Scalars,
    /// Weight on the body-velocity error (one number or three).
    #[serde(default = "w_velocity")]
    velocity: Scalars,
    /// Weight on the attitude error (one number or three: φ, θ, ψ).
    #[serde(default = "w_attitude")]
    attitude: Scalars,
    /// Weight on the body-rate error (one number or three).
    #[serde(default = "w_rates")]
    rates: Scalars,
    /// Weight on each rotor's deviation from the reference thrust (one number or six).
    #[serde(default = "w_thrust")]
    thrust: Scalars,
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
struct DisturbanceFile {
    /// Mean wind [x, y, z], m/s, E frame; enters through the drag.
    #[serde(default)]
    wind: [f64; 3],
    /// Dryden turbulence intensity σ_u = σ_v, m/s; ≥ 0 (0: off).
    #[serde(default)]
    turbulence: f64,
    /// Seed of the turbulence (and of the sensors' errors unless `[sensors] seed`); ≥
    /// 0.
    #[serde(default = "default_seed")]
    seed: i64,
    /// Constant body force [x, y, z], N, body frame.
    #[serde(default)]
    force: [f64; 3],
    /// Constant body moment [x, y, z], N m, body frame.
    #[serde(default)]
    moment: [f64; 3],
}

fn default_seed() -> i64 {
    1
}

#[derive(Debug, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
struct EventFile {
    /// Time of the event, s; ≥ 0, events in time order.
    at: f64,
    /// Rotor index 1–6 that gives no thrust from then on; the controller is told at
    /// once.
    rotor_failure: Option<i64>,
    /// The mean wind from then on [x, y, z], m/s, E frame.
    wind: Option<[f64; 3]>,
    /// The body force from then on [x, y, z], N.
    force: Option<[f64; 3]>,
    /// The body moment from then on [x, y, z], N m.
    moment: Option<[f64; 3]>,
    /// A sensor that stops reading from then on.
    #[schemars(extend("enum" = ["imu", "position", "velocity", "attitude", "heading", "baro"]))]
    sensor_outage: Option<String>,
    /// A sensor that reads again after an outage.
    #[schemars(extend("enum" = ["imu", "position", "velocity", "attitude", "heading", "baro"]))]
    sensor_resume: Option<String>,
}

// ---------------------------------------------------------------- checked problem

/// The controller a problem asks for, in checked types.
#[derive(Debug, Clone, PartialEq)]
pub struct ControllerSettings {
    kind: ControllerKind,
    /// Seconds from computing a command to its acting.
    delay: f64,
    /// Whether the controller compensates the delay.
    delay_compensation: bool,
    /// Whether the commands are prefiltered for the controller vehicle's rotor lag.
    lag_compensation: bool,
    /// The MPC's settings; the LQR reads its weights and period.
    mpc: MpcConfig,
    open_loop: Option<OpenLoopInputs>,
    /// The SE(3) controller's gains (its defaults unless `[controller.se3]`).
    se3: Se3Gains,
    /// The cascade's gains (PX4's defaults unless `[controller.cascade]`).
    cascade: CascadeGains,
}

/// A problem file, read into checked types: a scenario, a trajectory, the controller's
/// settings and its own model. Changed only through methods that check.
#[derive(Debug, Clone)]
pub struct Problem {
    scenario: Scenario,
    trajectory: Trajectory,
    /// The vehicle the controller believes in (the plant's unless `[controller.vehicle]`).
    controller_vehicle: Vehicle,
    controller: ControllerSettings,
    /// Sensors and estimator; `None`: the ideal measurement of the true state.
    estimation: Option<EstimationSettings>,
    /// Whether the run starts on the reference (`[initial] from = "reference"`): its
    /// thrusts act at the start, and the controller's side is told so.
    on_reference: bool,
}

/// Reads and checks a problem file.
///
/// # Errors
/// [`ProblemError`] naming the file, key and line of the first problem found.
pub fn load(path: &Path) -> Result<Problem, ProblemError> {
    let (file, text) = read_text(path)?;
    parse(&file, &text, &stem(path))
}

/// A file's stem: a problem's default name.
pub(crate) fn stem(path: &Path) -> String {
    path.file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default()
}

/// Parses and checks problem text; `file` names it in errors, `stem` is the default name.
///
/// # Errors
/// As [`load`].
pub fn parse(file: &str, text: &str, stem: &str) -> Result<Problem, ProblemError> {
    let doc = toml_edit::Document::parse(text).ok();
    let src = Source { file, text, doc };
    let de = toml::de::Deserializer::parse(text).map_err(|e| src.toml_error(&e, ""))?;
    let raw: File = serde_path_to_error::deserialize(de).map_err(|e| {
        let path = e.path().to_string();
        let inner = e.into_inner();
        src.toml_error(&inner, if path == "." { "" } else { &path })
    })?;
    check(&src, raw, stem)
}

fn finite3(src: &Source, path: &[&str], v: [f64; 3]) -> Result<Vector3<f64>, ProblemError> {
    if let Some(i) = v.iter().position(|x| !x.is_finite()) {
        return Err(src.err(path, format!("entry {} is {}: must be finite", i + 1, v[i])));
    }
    Ok(Vector3::from(v))
}

fn vehicle(src: &Source, table: &str, p: VehicleParams) -> Result<Vehicle, ProblemError> {
    Vehicle::new(p).map_err(|e| match e {
        hexa_model::ModelError::BadParameter { key, value, reason } => {
            let path: Vec<&str> = table.split('.').chain([key]).collect();
            src.err(
                &path,
                format!("{}: {reason}", hexa_model::error::short(value)),
            )
        }
        other => src.err(&[table], other.to_string()),
    })
}

/// The plant's vehicle with the keys of `[controller.vehicle]` laid over it. (The typed
/// parse has already checked those keys and their types.)
fn overlay_vehicle(src: &Source, plant: &VehicleParams) -> Result<VehicleParams, ProblemError> {
    let fail = |m: String| src.err(&["controller", "vehicle"], m);
    let mut base = toml::Table::try_from(plant).map_err(|e| fail(e.to_string()))?;
    let file: toml::Table = toml::from_str(src.text).map_err(|e| fail(e.to_string()))?;
    if let Some(over) = file
        .get("controller")
        .and_then(|c| c.get("vehicle"))
        .and_then(toml::Value::as_table)
    {
        for (k, v) in over {
            base.insert(k.clone(), v.clone());
        }
    }
    toml::Value::Table(base)
        .try_into()
        .map_err(|e: toml::de::Error| fail(e.message().to_string()))
}

fn expand<const N: usize>(src: &Source, key: &str, s: &Scalars) -> Result<[f64; N], ProblemError> {
    expand_at(src, &["controller", "weights", key], s)
}

/// One number for every entry, or `N` numbers; `path` names the key in errors.
pub(crate) fn expand_at<const N: usize>(
    src: &Source,
    path: &[&str],
    s: &Scalars,
) -> Result<[f64; N], ProblemError> {
    let v: [f64; N] = match s {
        Scalars::One(x) => [*x; N],
        Scalars::Many(v) if v.len() == N => std::array::from_fn(|i| v[i]),
        Scalars::Many(v) => {
            return Err(src.err(
                path,
                format!("has {} entries: give one number or {N}", v.len()),
            ))
        }
    };
    Ok(v)
}

fn trajectory(src: &Source, t: &TrajectoryFile) -> Result<Trajectory, ProblemError> {
    use hexa_control::trajectory::TrajectoryKind as K;
    let kind = t.kind;
    let kname = format!("{kind:?}").to_lowercase();
    // Keys each kind reads: a key given for another kind is an error, not ignored.
    let used: &[&str] = match kind {
        K::Hover => &["position"],
        K::Step => &["from", "to", "at"],
        K::Circle => &["center", "radius", "period"],
        K::Figure8 => &["center", "size", "period"],
        K::Helix => &["center", "radius", "period", "climb"],
        K::Waypoints => &["points", "times", "headings"],
    };
    let given = [
        ("center", t.center.is_some()),
        ("size", t.size.is_some()),
        ("period", t.period.is_some()),
        ("radius", t.radius.is_some()),
        ("climb", t.climb.is_some()),
        ("position", t.position.is_some()),
        ("from", t.from.is_some()),
        ("to", t.to.is_some()),
        ("at", t.at.is_some()),
        ("points", t.points.is_some()),
        ("times", t.times.is_some()),
        ("headings", t.headings.is_some()),
    ];
    for (key, present) in given {
        if present && !used.contains(&key) {
            return Err(src.err(
                &["trajectory", key],
                format!(
                    "not used by kind \"{kname}\" (it reads: {})",
                    used.join(", ")
                ),
            ));
        }
    }
    let need = |key: &str| {
        src.err(
            &["trajectory", key],
            format!("required for kind \"{kname}\""),
        )
    };
    // Presence here (only the file knows a key is missing); values in the library type.
    let yaw = t.yaw;
    let v3 = |key: &str, v: Option<[f64; 3]>| v.map(Vector3::from).ok_or_else(|| need(key));
    let num = |key: &str, v: Option<f64>| v.ok_or_else(|| need(key));
    let cfg = |e: ConfigError| src.config("", &e);
    let traj = match kind {
        K::Hover => Trajectory::Hover {
            position: v3("position", t.position)?,
            yaw,
        },
        K::Step => Trajectory::Step {
            from: v3("from", t.from)?,
            to: v3("to", t.to)?,
            at: num("at", t.at)?,
            yaw,
        },
        K::Circle => Trajectory::Circle {
            center: v3("center", t.center)?,
            radius: num("radius", t.radius)?,
            period: num("period", t.period)?,
            yaw,
        },
        K::Figure8 => Trajectory::Figure8 {
            center: v3("center", t.center)?,
            size: t.size.ok_or_else(|| need("size"))?,
            period: num("period", t.period)?,
            yaw,
        },
        K::Helix => Trajectory::Helix {
            center: v3("center", t.center)?,
            radius: num("radius", t.radius)?,
            period: num("period", t.period)?,
            climb: num("climb", t.climb)?,
            yaw,
        },
        K::Waypoints => {
            let points = t.points.clone().ok_or_else(|| need("points"))?;
            let times = t.times.clone().ok_or_else(|| need("times"))?;
            let pts = points.into_iter().map(Vector3::from).collect();
            let w = match &t.headings {
                Some(_) if yaw != 0.0 => {
                    return Err(src.err(
                        &["trajectory", "headings"],
                        "give either headings (one per point) or yaw (one for all), not both",
                    ));
                }
                Some(h) => Waypoints::with_headings(pts, times, h.clone()),
                None => Waypoints::new(pts, times, yaw),
            };
            Trajectory::Waypoints(w.map_err(cfg)?)
        }
    };
    traj.validate().map_err(cfg)?;
    Ok(traj)
}

fn check(src: &Source, raw: File, stem: &str) -> Result<Problem, ProblemError> {
    let name = raw.name.clone().unwrap_or_else(|| stem.to_string());
    if name.is_empty() || name.contains(['/', '\\']) || name.starts_with('.') {
        return Err(src.err(
            &["name"],
            format!("{name:?}: must be a plain, non-empty file name"),
        ));
    }
    let plant = vehicle(src, "vehicle", raw.vehicle.clone())?;
    let controller_vehicle = match raw.controller.vehicle {
        Some(_) => vehicle(
            src,
            "controller.vehicle",
            overlay_vehicle(src, &raw.vehicle)?,
        )?,
        None => plant.clone(),
    };
    let trajectory = trajectory(src, &raw.trajectory)?;
    let cfg = |e: ConfigError| src.config("", &e);
    let initial = initial_state(src, raw.initial.as_ref(), &trajectory)?;
    // Starting on the reference: its state and thrusts at t0, as the controller's
    // reference has them (its vehicle, the known wind).
    let on_reference = match raw.initial.as_ref().and_then(|i| i.from.as_deref()) {
        None => None,
        Some("reference") => {
            let model = Model::new(controller_vehicle.clone());
            let r = FlatnessReference::new(trajectory.clone(), model, Vector3::from(raw.disturbance.wind))
                .at(0.0);
            Some((r.x, r.thrusts))
        }
        Some(other) => {
            return Err(src.err(
                &["initial", "from"],
                format!("{other:?}: \"reference\" is the one start it names (leave it out to start hovering at rest)"),
            ))
        }
    };
    let initial = on_reference.map_or(initial, |r| r.0);
    let s = &raw.sim;
    let c = &raw.controller;
    let mut scenario = Scenario::new(plant, initial, s.duration)
        .and_then(|sc| sc.with_timing(s.dt, c.rate))
        .map_err(cfg)?
        .with_name(name)
        .with_integrator(s.integrator);
    if let Some((_, thrusts)) = on_reference {
        scenario = scenario.with_initial_thrusts(thrusts);
    }
    let d = &raw.disturbance;
    if d.seed < 0 {
        return Err(src.err(
            &["disturbance", "seed"],
            format!("{}: must not be negative", d.seed),
        ));
    }
    let disturbance = DisturbanceSettings {
        wind_e: Vector3::from(d.wind),
        turbulence: d.turbulence,
        seed: d.seed as u64,
        force_b: Vector3::from(d.force),
        moment_b: Vector3::from(d.moment),
    };
    let events = events(src, &raw.events)?;
    let scenario = scenario
        .with_disturbance(disturbance)
        .and_then(|sc| sc.with_events(events))
        .map_err(cfg)?;
    let mut controller = controller_settings(src, c, &scenario)?;
    if c.lag_compensation && controller_vehicle.params.motor_tau <= 0.0 {
        return Err(src.err(
            &["controller", "lag_compensation"],
            "the controller's vehicle has no rotor lag to compensate (vehicle.motor_tau = 0)",
        ));
    }
    if c.lag_compensation && c.max_slew.is_none() {
        // The MPC plans no faster thrust changes than the prefilter can deliver.
        let v = &controller_vehicle.params;
        let slew = hexa_control::followable_slew(
            v.motor_tau,
            controller.mpc.period(),
            v.t_min,
            v.t_max,
            controller_vehicle.hover_thrust(),
        );
        controller.mpc = controller
            .mpc
            .clone()
            .with_max_slew(slew)
            .map_err(|e| src.config("controller", &e))?;
    }
    let estimation = crate::estimation_file::settings(
        src,
        raw.sensors.as_ref(),
        raw.estimator.as_ref(),
        s.dt,
        d.seed as u64,
    )?;
    if estimation
        .as_ref()
        .is_none_or(|e| e.kind == EstimatorKind::Observer)
    {
        if let Some(i) = raw
            .events
            .iter()
            .position(|e| e.sensor_outage.is_some() || e.sensor_resume.is_some())
        {
            return Err(src.err(
                &["events", &i.to_string()],
                "a sensor outage needs [sensors]",
            ));
        }
    }
    Ok(Problem {
        scenario,
        trajectory,
        controller_vehicle,
        controller,
        estimation,
        on_reference: on_reference.is_some(),
    })
}

/// The events as the library types them. Each is checked by `Event::validate` under
/// the file's index (one file event may give several library events); what only the
/// file can get wrong (an event that says nothing, a negative rotor index) is checked here.
fn events(src: &Source, raw: &[EventFile]) -> Result<Vec<Event>, ProblemError> {
    let mut events: Vec<Event> = Vec::new();
    for (i, e) in raw.iter().enumerate() {
        let idx = i.to_string();
        let mut kinds = Vec::new();
        if let Some(r) = e.rotor_failure {
            if !(1..=NU as i64).contains(&r) {
                return Err(src.err(
                    &["events", &idx, "rotor_failure"],
                    format!("{r}: rotor index must be within 1..{NU}"),
                ));
            }
            kinds.push(EventKind::RotorFailure(r as usize - 1));
        }
        kinds.extend(e.wind.map(|w| EventKind::Wind(Vector3::from(w))));
        kinds.extend(e.force.map(|f| EventKind::Force(Vector3::from(f))));
        kinds.extend(e.moment.map(|m| EventKind::Moment(Vector3::from(m))));
        for (key, name, resume) in [
            ("sensor_outage", &e.sensor_outage, false),
            ("sensor_resume", &e.sensor_resume, true),
        ] {
            let Some(name) = name else { continue };
            let kind = SensorKind::from_name(name)
                .filter(|k| *k != SensorKind::State)
                .ok_or_else(|| {
                    src.err(
                        &["events", &idx, key],
                        format!(
                            "{name:?}: not a sensor (imu, position, velocity, attitude, heading, baro)"
                        ),
                    )
                })?;
            kinds.push(if resume {
                EventKind::SensorResume(kind)
            } else {
                EventKind::SensorOutage(kind)
            });
        }
        if kinds.is_empty() {
            return Err(src.err(
                &["events", &idx],
                "says nothing happens: give rotor_failure, wind, force, moment, sensor_outage or sensor_resume",
            ));
        }
        for kind in kinds {
            let ev = Event { at: e.at, kind };
            ev.validate(&format!("events.{i}"))
                .map_err(|err| src.config("", &err))?;
            if events.last().is_some_and(|last| ev.at < last.at) {
                return Err(src.err(&["events", &idx, "at"], "events must be in time order"));
            }
            events.push(ev);
        }
    }
    Ok(events)
}

/// The initial state: explicit, or hovering at rest at the reference's start.
fn initial_state(
    src: &Source,
    ini: Option<&InitialFile>,
    trajectory: &Trajectory,
) -> Result<State, ProblemError> {
    let start = trajectory.sample(0.0);
    if let Some(ini) = ini.filter(|i| i.from.is_some()) {
        let given = [
            ("position", ini.position.is_some()),
            ("velocity", ini.velocity != [0.0; 3]),
            ("attitude", ini.attitude.is_some()),
            ("rates", ini.rates != [0.0; 3]),
        ];
        if let Some((key, _)) = given.iter().find(|g| g.1) {
            return Err(src.err(
                &["initial", key],
                "with from = \"reference\" the start is the reference's: leave this out",
            ));
        }
    }
    let Some(ini) = ini else {
        return Ok(hexa_model::state_from_parts(
            start.pos[0],
            Vector3::zeros(),
            Vector3::new(0.0, 0.0, start.yaw[0]),
            Vector3::zeros(),
        ));
    };
    let p = match ini.position {
        Some(p) => finite3(src, &["initial", "position"], p)?,
        None => start.pos[0],
    };
    let v = finite3(src, &["initial", "velocity"], ini.velocity)?;
    let a = match ini.attitude {
        Some(a) => finite3(src, &["initial", "attitude"], a)?,
        None => Vector3::new(0.0, 0.0, start.yaw[0]),
    };
    let r = finite3(src, &["initial", "rates"], ini.rates)?;
    Ok(hexa_model::state_from_parts(p, v, a, r))
}

/// The controller's settings, each checked by its own type.
fn controller_settings(
    src: &Source,
    c: &ControllerFile,
    scenario: &Scenario,
) -> Result<ControllerSettings, ProblemError> {
    let cfg = |e: ConfigError| src.config("controller", &e);
    let w = &c.weights;
    let weights = Weights::from_blocks(
        expand::<3>(src, "position", &w.position)?,
        expand::<3>(src, "velocity", &w.velocity)?,
        expand::<3>(src, "attitude", &w.attitude)?,
        expand::<3>(src, "rates", &w.rates)?,
        expand::<NU>(src, "thrust", &w.thrust)?,
    )
    .map_err(cfg)?;
    let horizon = usize::try_from(c.horizon).unwrap_or(0);
    if horizon == 0 {
        return Err(src.err(
            &["controller", "horizon"],
            format!(
                "{}: must be between 1 and {}",
                c.horizon,
                hexa_control::MAX_HORIZON
            ),
        ));
    }
    let mpc = MpcConfig::new(horizon, 1.0 / scenario.control_rate(), weights)
        .map_err(cfg)?
        .with_solver(c.solver)
        .with_linearisation(c.linearisation)
        .with_verify(c.verify)
        .with_linearisation_reuse(c.linearisation_reuse)
        .and_then(|m| m.with_max_tilt(c.max_tilt))
        .and_then(|m| m.with_max_slew(c.max_slew))
        .map_err(cfg)?;
    let soft_tilt = c.soft.contains(&SoftBound::Tilt);
    if soft_tilt && c.max_tilt.is_none() {
        return Err(src.err(
            &["controller", "soft"],
            "\"tilt\" is soft only with a tilt bound: set max_tilt",
        ));
    }
    if c.slack.is_some() && c.soft.is_empty() {
        return Err(src.err(
            &["controller", "slack"],
            "prices slack of soft bounds, and none is soft: set soft = [\"tilt\"]",
        ));
    }
    let mpc = mpc
        .with_soft_tilt(soft_tilt.then(|| c.slack.unwrap_or_default()))
        .map_err(cfg)?;
    if c.kind == ControllerKind::Mpc {
        scenario
            .check_stage_steps(horizon)
            .map_err(|e| src.config("", &e))?;
    }
    if c.kind == ControllerKind::OpenLoop && c.open_loop.is_none() {
        return Err(src.err(
            &["controller", "open_loop"],
            "kind \"open-loop\" needs [controller.open_loop] with u_t (and u_p, u_r, u_y), rpm",
        ));
    }
    if let Some(o) = &c.open_loop {
        o.validate().map_err(cfg)?;
    }
    let se3 = c.se3.unwrap_or_default();
    se3.validate().map_err(cfg)?;
    let cascade = c.cascade.unwrap_or_default();
    cascade.validate().map_err(cfg)?;
    let delay = c.delay;
    scenario
        .check_delay(delay)
        .map_err(|e| src.config("", &e))?;
    Ok(ControllerSettings {
        kind: c.kind,
        delay,
        delay_compensation: c.delay_compensation,
        lag_compensation: c.lag_compensation,
        mpc,
        open_loop: c.open_loop,
        se3,
        cascade,
    })
}

/// Reads a vehicle file for `linearize` and `lqr`: a TOML file whose `[vehicle]` table
/// (a problem file works) or, without one, whose top level holds the vehicle keys.
///
/// # Errors
/// [`ProblemError`] naming the file, key and line.
pub fn load_vehicle(path: &Path) -> Result<Vehicle, ProblemError> {
    let (file, text) = read_text(path)?;
    let doc = toml_edit::Document::parse(text.as_str()).ok();
    let src = Source {
        file: &file,
        text: &text,
        doc,
    };
    let table: toml::Table = toml::from_str(&text).map_err(|e| src.toml_error(&e, ""))?;
    let (prefix, value) = match table.get("vehicle") {
        Some(v) => ("vehicle", v.clone()),
        None => ("", toml::Value::Table(table)),
    };
    let params: VehicleParams = serde_path_to_error::deserialize(value).map_err(|e| {
        let key = e.path().to_string();
        let key = if prefix.is_empty() {
            key
        } else {
            format!("{prefix}.{key}")
        };
        let segs: Vec<&str> = key.split('.').collect();
        let mut err = src.err(&segs, e.into_inner().message().to_string());
        err.key = key;
        err
    })?;
    vehicle(
        &src,
        if prefix.is_empty() { "vehicle" } else { prefix },
        params,
    )
}

impl Problem {
    /// The scenario: plant, timing, disturbances, events.
    #[must_use]
    pub fn scenario(&self) -> &Scenario {
        &self.scenario
    }

    /// The problem's name (the file's stem unless it says otherwise).
    #[must_use]
    pub fn name(&self) -> &str {
        self.scenario.name()
    }

    /// The flat-output trajectory the controller tracks.
    #[must_use]
    pub fn trajectory(&self) -> &Trajectory {
        &self.trajectory
    }

    /// The vehicle the controller believes in.
    #[must_use]
    pub fn controller_vehicle(&self) -> &Vehicle {
        &self.controller_vehicle
    }

    /// The controller kind.
    #[must_use]
    pub fn controller_kind(&self) -> ControllerKind {
        self.controller.kind
    }

    /// The MPC's settings (the LQR reads its weights and period).
    #[must_use]
    pub fn mpc_config(&self) -> &MpcConfig {
        &self.controller.mpc
    }

    /// The open-loop inputs, if the file gives them.
    #[must_use]
    pub fn open_loop(&self) -> Option<OpenLoopInputs> {
        self.controller.open_loop
    }

    /// The same flown by another kind of controller.
    ///
    /// # Errors
    /// [`ConfigError`] for `open-loop` without inputs, or an MPC whose work over the
    /// run is beyond the limit.
    pub fn with_controller_kind(mut self, kind: ControllerKind) -> Result<Self, ConfigError> {
        if kind == ControllerKind::OpenLoop && self.controller.open_loop.is_none() {
            return Err(ConfigError::new(
                "controller.kind",
                format!(
                    "open-loop: {} has no [controller.open_loop] inputs",
                    self.name()
                ),
            ));
        }
        self.controller.kind = kind;
        self.check_budget()?;
        Ok(self)
    }

    /// The same with the MPC on another QP backend (at its default tolerances).
    #[must_use]
    pub fn with_solver(mut self, solver: SolverKind) -> Self {
        self.controller.mpc = self.controller.mpc.clone().with_solver(solver);
        self
    }

    /// The same with horizon N.
    ///
    /// # Errors
    /// [`ConfigError`] for a horizon outside 1..=[`hexa_control::MAX_HORIZON`] or more
    /// MPC work over the run than the limit.
    pub fn with_horizon(mut self, horizon: usize) -> Result<Self, ConfigError> {
        self.controller.mpc = self.controller.mpc.clone().with_horizon(horizon)?;
        self.check_budget()?;
        Ok(self)
    }

    /// The same with other MPC settings; the period must stay the control period.
    ///
    /// # Errors
    /// [`ConfigError`] for another period, or more MPC work than the limit.
    pub fn with_mpc_config(mut self, cfg: MpcConfig) -> Result<Self, ConfigError> {
        if cfg.period() != self.controller.mpc.period() {
            return Err(ConfigError::new(
                "controller.rate",
                format!(
                    "the MPC's period {} s is not the control period {} s",
                    cfg.period(),
                    self.controller.mpc.period()
                ),
            ));
        }
        self.controller.mpc = cfg;
        self.check_budget()?;
        Ok(self)
    }

    /// The same with another turbulence seed (and sensor seed, with sensors).
    #[must_use]
    pub fn with_seed(mut self, seed: u64) -> Self {
        self.scenario.disturbance_mut().seed = seed;
        if let Some(e) = &mut self.estimation {
            e.seed = seed;
        }
        self
    }

    /// The sensors and estimator, if the problem has them.
    #[must_use]
    pub fn estimation(&self) -> Option<&EstimationSettings> {
        self.estimation.as_ref()
    }

    /// The same with other sensors and estimator (`None`: the ideal measurement).
    ///
    /// # Errors
    /// [`ConfigError`] when the sensors do not check against the plant step.
    pub fn with_estimation(mut self, e: Option<EstimationSettings>) -> Result<Self, ConfigError> {
        if let Some(e) = e.as_ref().filter(|e| e.kind != EstimatorKind::Observer) {
            e.spec.validate(self.scenario.dt())?;
            e.ekf.validate()?;
            hexa_estimation::ekf::filter_rate(&e.spec, &e.ekf)?;
        }
        self.estimation = e;
        Ok(self)
    }

    /// The same flown for `duration` s.
    ///
    /// # Errors
    /// As [`Scenario::with_duration`], or more MPC work than the limit.
    pub fn with_duration(mut self, duration: f64) -> Result<Self, ConfigError> {
        self.scenario = self.scenario.with_duration(duration)?;
        self.check_budget()?;
        Ok(self)
    }

    /// The same in another scenario (its control rate must stay the problem's).
    ///
    /// # Errors
    /// [`ConfigError`] for another control rate, or more MPC work than the limit.
    pub fn with_scenario(mut self, scenario: Scenario) -> Result<Self, ConfigError> {
        if scenario.control_rate() != self.scenario.control_rate() {
            return Err(ConfigError::new(
                "controller.rate",
                format!(
                    "{} Hz: the scenario's control rate must stay {} Hz",
                    scenario.control_rate(),
                    self.scenario.control_rate()
                ),
            ));
        }
        self.scenario = scenario;
        self.check_budget()?;
        Ok(self)
    }

    pub(crate) fn scenario_mut(&mut self) -> &mut Scenario {
        &mut self.scenario
    }

    fn check_budget(&self) -> Result<(), ConfigError> {
        if self.controller.kind == ControllerKind::Mpc {
            self.scenario
                .check_stage_steps(self.controller.mpc.horizon())?;
        }
        Ok(())
    }

    /// The period of a periodic reference (a lap), s.
    #[must_use]
    pub fn lap(&self) -> Option<f64> {
        self.trajectory.period()
    }

    /// The controller's model.
    #[must_use]
    pub fn controller_model(&self) -> Model {
        Model::new(self.controller_vehicle.clone())
    }

    /// The reference the controller tracks: the trajectory through the flatness map of
    /// the controller's vehicle, with the known mean wind.
    #[must_use]
    pub fn reference(&self) -> FlatnessReference {
        FlatnessReference::new(
            self.trajectory.clone(),
            self.controller_model(),
            self.scenario.disturbance().wind_e,
        )
    }

    /// The MPC the problem describes (whatever its controller kind), told the mean wind.
    ///
    /// # Errors
    /// [`ControlError`] for a backend that is not built in or fails to set up.
    pub fn build_mpc(&self) -> Result<Mpc, ControlError> {
        let mut mpc = Mpc::new(
            self.controller_model(),
            self.reference(),
            self.controller.mpc.clone(),
        )?;
        mpc.set_wind(self.scenario.disturbance().wind_e);
        if self.on_reference {
            mpc.set_acting(&self.initial_thrusts());
        }
        Ok(mpc)
    }

    /// The controller the problem asks for, with the controller's own vehicle and the
    /// known mean wind, wrapped for the rotor lag and the delay where the file asks.
    ///
    /// # Errors
    /// [`ControlError`] when it cannot be built.
    pub fn build_controller(&self) -> Result<Box<dyn Controller>, ControlError> {
        let model = self.controller_model();
        let ctl: Box<dyn Controller> = match self.controller.kind {
            ControllerKind::Lqr => {
                let m = &self.controller.mpc;
                Box::new(LqrController::new(
                    &model,
                    self.reference(),
                    m.weights(),
                    m.period(),
                )?)
            }
            ControllerKind::Mpc => Box::new(self.build_mpc()?),
            ControllerKind::OpenLoop => {
                let Some(inputs) = self.controller.open_loop else {
                    return Err(ConfigError::new(
                        "controller.open_loop",
                        "kind \"open-loop\" needs [controller.open_loop] inputs",
                    )
                    .into());
                };
                Box::new(OpenLoopMixer::new(&model, self.reference(), inputs)?)
            }
            ControllerKind::Se3 => Box::new(Se3Controller::new(
                model,
                self.reference(),
                self.controller.se3,
            )?),
            ControllerKind::Cascade => Box::new(CascadeController::new(
                model,
                self.reference(),
                self.controller.cascade,
                self.controller.mpc.period(),
            )?),
        };
        let mut ctl = self.wrapped(ctl)?;
        ctl.set_wind(self.scenario.disturbance().wind_e);
        Ok(ctl)
    }

    /// Flies the problem's controller through its scenario; `progress(done, total)` after
    /// each control step.
    ///
    /// # Errors
    /// [`ControlError`] only for a controller that cannot be built; a state leaving the
    /// domain ends the run as diverged (in the summary), it is not an error.
    pub fn run(&self, progress: &mut dyn FnMut(usize, usize)) -> Result<RunOutput, ControlError> {
        let mut ctl = self.build_controller()?;
        self.run_with(ctl.as_mut(), progress)
    }

    /// `ctl` wrapped as the file asks: the rotor-lag prefilter, then the delay
    /// compensation (outermost: it plans for when the prefiltered command acts). For a
    /// controller built outside the file (an inspected MPC, another backend) that should
    /// fly as the file's would.
    ///
    /// # Errors
    /// [`ControlError`] when a wrapper refuses the file's lag or delay.
    pub fn wrapped<'a>(
        &self,
        ctl: Box<dyn Controller + 'a>,
    ) -> Result<Box<dyn Controller + 'a>, ControlError> {
        let mut ctl = ctl;
        let v = &self.controller_vehicle;
        let hover = self.initial_thrusts();
        if self.controller.lag_compensation {
            ctl = Box::new(hexa_control::LagCompensated::new(
                ctl,
                v.params.motor_tau,
                self.controller.mpc.period(),
                v.params.t_min,
                v.params.t_max,
                hover,
            )?);
        }
        let delay = self.controller.delay;
        if delay > 0.0 && self.controller.delay_compensation {
            ctl = Box::new(hexa_control::DelayCompensated::new(
                ctl,
                Box::new(self.reference()),
                self.controller_model(),
                self.actuator(),
                hover,
            )?);
        }
        Ok(ctl)
    }

    /// The thrusts the controller's side knows to act at the start: the reference's when
    /// the run starts on it, else its own vehicle's hover thrust.
    #[must_use]
    pub fn initial_thrusts(&self) -> Thrusts {
        if self.on_reference {
            self.scenario.initial_thrusts()
        } else {
            Thrusts::repeat(self.controller_vehicle.hover_thrust())
        }
    }

    /// How the controller's side knows its commands to act: after the file's delay,
    /// through the controller vehicle's rotor lag when it compensates it (an
    /// uncompensated lag is a model error it does not know of), within its thrust limits,
    /// at the control rate. The delay predictor, the lag prefilter and the estimators all
    /// read the thrust that acts from a timeline of this actuator.
    #[must_use]
    pub fn actuator(&self) -> Actuator {
        let p = &self.controller_vehicle.params;
        let tau = if self.controller.lag_compensation {
            p.motor_tau
        } else {
            0.0
        };
        Actuator::immediate(p.t_min, p.t_max, self.scenario.control_rate())
            .with_delay(self.controller.delay)
            .with_lag(tau)
    }

    /// Seconds from computing a command to its acting, and whether the controller
    /// compensates it.
    #[must_use]
    pub fn delay(&self) -> (f64, bool) {
        (self.controller.delay, self.controller.delay_compensation)
    }

    /// As [`Problem::run`], with a controller the caller built (tests inject faulty ones).
    ///
    /// # Errors
    /// As [`Problem::run`], and the work limit for the controller's horizon.
    pub fn run_with(
        &self,
        ctl: &mut dyn Controller,
        progress: &mut dyn FnMut(usize, usize),
    ) -> Result<RunOutput, ControlError> {
        let sim = Simulation::new(&self.scenario, ctl)?
            .with_lap(self.lap())
            .with_delay(self.controller.delay)?;
        let Some(e) = &self.estimation else {
            return Ok(sim.run(progress));
        };
        if e.kind == EstimatorKind::Observer {
            let observer = DisturbanceObserver::new(
                self.controller_model(),
                self.scenario.disturbance().wind_e,
                e.time_constant,
                self.initial_thrusts(),
            )?
            .with_actuator(self.actuator())?;
            return Ok(sim.with_estimator(observer).run(progress));
        }
        let sim = sim.with_sensors(SimulatedSensors::new(e.spec, e.seed));
        Ok(match e.kind {
            EstimatorKind::Truth | EstimatorKind::Observer => sim.run(progress),
            EstimatorKind::Ekf => {
                let model = self.controller_model();
                let x0 = e.initial_estimate(self.scenario.initial());
                let ekf = Ekf::new(model, e.spec, e.ekf, 0.0, &x0, self.initial_thrusts())?
                    .with_actuator(self.actuator())?;
                sim.with_estimator(ekf).run(progress)
            }
        })
    }
}
