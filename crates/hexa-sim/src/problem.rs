//! Problem files: the TOML schema of INTERFACE.md (serde, unknown keys refused), checked
//! into a [`Problem`] whose every number has been validated. Errors name the file, the
//! key and its line.

use std::fmt;
use std::path::Path;

use hexa_control::{Linearisation, SolverKind, Trajectory, Waypoints, Weights};
use hexa_model::{Integrator, State, Vehicle, VehicleParams, NU};
use nalgebra::Vector3;
use serde::Deserialize;

/// Longest simulated duration accepted, s (a day of flight is already absurd).
pub const MAX_DURATION: f64 = 3600.0;
/// Most plant steps one run may take.
pub const MAX_PLANT_STEPS: f64 = 2.0e7;
/// Longest MPC horizon accepted.
pub const MAX_HORIZON: usize = 1000;
/// Most MPC stage-steps (horizon × control steps) one run may take: about half an hour
/// with Clarabel on this project's reference machine (~70 µs per stage-step).
pub const MAX_STAGE_STEPS: f64 = 2.5e7;

/// A problem-file error: `file:line: key: message`, one line.
#[derive(Debug, Clone, PartialEq)]
pub struct ProblemError {
    pub file: String,
    pub key: String,
    pub line: Option<usize>,
    pub message: String,
}

impl fmt::Display for ProblemError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.file)?;
        if let Some(l) = self.line {
            write!(f, ":{l}")?;
        }
        if !self.key.is_empty() {
            write!(f, ": {}", self.key)?;
        }
        // Keep it to one line whatever the parser said.
        let msg: String = self
            .message
            .split_whitespace()
            .collect::<Vec<_>>()
            .join(" ");
        write!(f, ": {msg}")
    }
}

impl std::error::Error for ProblemError {}

// ---------------------------------------------------------------- file schema

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct File {
    name: Option<String>,
    #[serde(default)]
    vehicle: VehicleParams,
    sim: SimFile,
    trajectory: TrajectoryFile,
    initial: Option<InitialFile>,
    #[serde(default)]
    controller: ControllerFile,
    #[serde(default)]
    disturbance: DisturbanceFile,
    #[serde(default)]
    events: Vec<EventFile>,
    sweep: Option<crate::sweep::SweepFile>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct SimFile {
    duration: f64,
    #[serde(default = "default_dt")]
    dt: f64,
    #[serde(default)]
    integrator: Integrator,
}

fn default_dt() -> f64 {
    0.002
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct TrajectoryFile {
    kind: hexa_control::trajectory::TrajectoryKind,
    center: Option<[f64; 3]>,
    size: Option<[f64; 2]>,
    period: Option<f64>,
    #[serde(default)]
    yaw: f64,
    radius: Option<f64>,
    climb: Option<f64>,
    position: Option<[f64; 3]>,
    from: Option<[f64; 3]>,
    to: Option<[f64; 3]>,
    at: Option<f64>,
    points: Option<Vec<[f64; 3]>>,
    times: Option<Vec<f64>>,
}

#[derive(Debug, Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct InitialFile {
    position: Option<[f64; 3]>,
    #[serde(default)]
    velocity: [f64; 3],
    attitude: Option<[f64; 3]>,
    #[serde(default)]
    rates: [f64; 3],
}

#[derive(Debug, Deserialize, Clone, Copy, PartialEq, Eq, Default)]
#[serde(rename_all = "kebab-case")]
pub enum ControllerKind {
    #[default]
    Mpc,
    Lqr,
    /// The paper's Section VI mixer with constant inputs (its Fig. 3 scenario).
    OpenLoop,
}

impl ControllerKind {
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Self::Mpc => "mpc",
            Self::Lqr => "lqr",
            Self::OpenLoop => "open-loop",
        }
    }
}

#[derive(Debug, Deserialize, Clone, Copy, PartialEq, Eq, Default)]
#[serde(rename_all = "lowercase")]
enum SolverFile {
    #[default]
    Clarabel,
    Osqp,
    Riccati,
}

#[derive(Debug, Deserialize, Clone, Copy, PartialEq, Eq, Default)]
#[serde(rename_all = "lowercase")]
enum LinearisationFile {
    Reference,
    #[default]
    Previous,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct ControllerFile {
    #[serde(default)]
    kind: ControllerKind,
    #[serde(default = "default_rate")]
    rate: f64,
    #[serde(default = "default_horizon")]
    horizon: i64,
    #[serde(default)]
    solver: SolverFile,
    #[serde(default)]
    linearisation: LinearisationFile,
    max_tilt: Option<f64>,
    max_slew: Option<f64>,
    #[serde(default)]
    weights: WeightsFile,
    /// The controller's own model, if it differs from the plant's (model mismatch): keys
    /// given here override the plant's `[vehicle]`.
    vehicle: Option<VehicleParams>,
    open_loop: Option<OpenLoopFile>,
}

impl Default for ControllerFile {
    fn default() -> Self {
        Self {
            kind: ControllerKind::default(),
            rate: default_rate(),
            horizon: default_horizon(),
            solver: SolverFile::default(),
            linearisation: LinearisationFile::default(),
            max_tilt: None,
            max_slew: None,
            weights: WeightsFile::default(),
            vehicle: None,
            open_loop: None,
        }
    }
}

fn default_rate() -> f64 {
    50.0
}
fn default_horizon() -> i64 {
    20
}

#[derive(Debug, Deserialize, Clone)]
#[serde(untagged)]
enum Scalars {
    One(f64),
    Many(Vec<f64>),
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct WeightsFile {
    #[serde(default = "w_position")]
    position: Scalars,
    #[serde(default = "w_velocity")]
    velocity: Scalars,
    #[serde(default = "w_attitude")]
    attitude: Scalars,
    #[serde(default = "w_rates")]
    rates: Scalars,
    #[serde(default = "w_thrust")]
    thrust: Scalars,
}

fn w_position() -> Scalars {
    Scalars::One(50.0)
}
fn w_velocity() -> Scalars {
    Scalars::One(5.0)
}
fn w_attitude() -> Scalars {
    Scalars::One(5.0)
}
fn w_rates() -> Scalars {
    Scalars::One(0.5)
}
fn w_thrust() -> Scalars {
    Scalars::One(0.01)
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

/// The paper's artificial inputs, rpm.
#[derive(Debug, Deserialize, Clone, Copy, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct OpenLoopFile {
    #[serde(default)]
    pub u_p: f64,
    #[serde(default)]
    pub u_r: f64,
    #[serde(default)]
    pub u_y: f64,
    pub u_t: f64,
}

#[derive(Debug, Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct DisturbanceFile {
    #[serde(default)]
    wind: [f64; 3],
    #[serde(default)]
    turbulence: f64,
    #[serde(default = "default_seed")]
    seed: i64,
    #[serde(default)]
    force: [f64; 3],
    #[serde(default)]
    moment: [f64; 3],
}

fn default_seed() -> i64 {
    1
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct EventFile {
    at: f64,
    rotor_failure: Option<i64>,
    wind: Option<[f64; 3]>,
    force: Option<[f64; 3]>,
    moment: Option<[f64; 3]>,
}

// ---------------------------------------------------------------- checked problem

/// The simulation settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SimSettings {
    pub duration: f64,
    pub dt: f64,
    pub integrator: Integrator,
}

/// The controller settings.
#[derive(Debug, Clone, PartialEq)]
pub struct ControllerSettings {
    pub kind: ControllerKind,
    pub rate: f64,
    pub horizon: usize,
    pub solver: SolverKind,
    pub linearisation: Linearisation,
    pub max_tilt: Option<f64>,
    pub max_slew: Option<f64>,
    pub weights: Weights,
    pub open_loop: Option<OpenLoopFile>,
}

/// Disturbances from the start of the run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DisturbanceSettings {
    /// Mean wind in E, m/s; known to the controller.
    pub wind_e: Vector3<f64>,
    /// Horizontal turbulence intensity σ_u = σ_v, m/s rms (0: off).
    pub turbulence: f64,
    pub seed: u64,
    /// Constant body force (B, N) and moment (B, N m); unknown to the controller.
    pub force_b: Vector3<f64>,
    pub moment_b: Vector3<f64>,
}

/// A time event.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum EventKind {
    /// Rotor index, 0-based (the file says 1..6).
    RotorFailure(usize),
    Wind(Vector3<f64>),
    Force(Vector3<f64>),
    Moment(Vector3<f64>),
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Event {
    pub at: f64,
    pub kind: EventKind,
}

/// A checked problem.
#[derive(Debug, Clone)]
pub struct Problem {
    pub name: String,
    /// The plant's vehicle.
    pub vehicle: Vehicle,
    /// The vehicle the controller believes in (the plant's unless `[controller.vehicle]`).
    pub controller_vehicle: Vehicle,
    pub sim: SimSettings,
    pub trajectory: Trajectory,
    /// Explicit initial state; `None`: hovering at rest at the reference's start.
    pub initial: Option<State>,
    pub controller: ControllerSettings,
    pub disturbance: DisturbanceSettings,
    pub events: Vec<Event>,
    /// What `hexa-mpc sweep` varies (only the seed when the file has no `[sweep]`).
    pub sweep: crate::sweep::SweepSettings,
}

// ---------------------------------------------------------------- loading

/// Where a key sits in the file, for error messages.
struct Source<'a> {
    file: &'a str,
    text: &'a str,
    doc: Option<toml_edit::Document<&'a str>>,
}

impl Source<'_> {
    fn line_of_offset(&self, offset: usize) -> usize {
        self.text[..offset.min(self.text.len())]
            .matches('\n')
            .count()
            + 1
    }

    /// Line of `path` (segments: table keys or array indices), or of the closest parent
    /// that exists.
    fn line_of(&self, path: &[&str]) -> Option<usize> {
        use toml_edit::Item;
        #[derive(Clone, Copy)]
        enum Node<'n> {
            Item(&'n Item),
            Table(&'n toml_edit::Table),
        }
        let doc = self.doc.as_ref()?;
        let mut node = Node::Table(doc.as_table());
        let mut best = None;
        for seg in path {
            let next = match (node, seg.parse::<usize>()) {
                (Node::Item(Item::ArrayOfTables(a)), Ok(i)) => a.get(i).map(Node::Table),
                (Node::Item(it), Ok(i)) => it.get(i).map(Node::Item),
                (Node::Item(it), Err(_)) => it.get(seg).map(Node::Item),
                (Node::Table(t), Err(_)) => t.get(seg).map(Node::Item),
                (Node::Table(_), Ok(_)) => None,
            };
            let Some(n) = next else { break };
            let span = match n {
                Node::Item(i) => i.span(),
                Node::Table(t) => t.span(),
            };
            if span.is_some() {
                best = span;
            }
            node = n;
        }
        best.map(|s| self.line_of_offset(s.start))
    }

    fn err(&self, path: &[&str], message: impl Into<String>) -> ProblemError {
        ProblemError {
            file: self.file.to_string(),
            key: path.join("."),
            line: self.line_of(path),
            message: message.into(),
        }
    }
}

/// A file's name (for messages) and its text, or an error saying why it has none.
fn read_text(path: &Path) -> Result<(String, String), ProblemError> {
    let file = path.display().to_string();
    let whole_file = |message: String| ProblemError {
        file: file.clone(),
        key: String::new(),
        line: None,
        message,
    };
    let bytes = std::fs::read(path).map_err(|e| whole_file(format!("cannot read: {e}")))?;
    let text = String::from_utf8(bytes).map_err(|e| {
        whole_file(format!(
            "not UTF-8 text (byte {})",
            e.utf8_error().valid_up_to()
        ))
    })?;
    Ok((file, text))
}

/// Reads and checks a problem file.
///
/// # Errors
/// [`ProblemError`] naming the file, key and line of the first problem found.
pub fn load(path: &Path) -> Result<Problem, ProblemError> {
    let (file, text) = read_text(path)?;
    let stem = path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    parse(&file, &text, &stem)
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

impl Source<'_> {
    fn toml_error(&self, e: &toml::de::Error, path: &str) -> ProblemError {
        let line = e.span().map(|s| self.line_of_offset(s.start)).or_else(|| {
            let segs: Vec<&str> = path
                .split(['.', '[', ']'])
                .filter(|s| !s.is_empty())
                .collect();
            self.line_of(&segs)
        });
        ProblemError {
            file: self.file.to_string(),
            key: path.to_string(),
            line,
            message: e.message().to_string(),
        }
    }
}

fn finite3(src: &Source, path: &[&str], v: [f64; 3]) -> Result<Vector3<f64>, ProblemError> {
    if let Some(i) = v.iter().position(|x| !x.is_finite()) {
        return Err(src.err(path, format!("entry {} is {}: must be finite", i + 1, v[i])));
    }
    Ok(Vector3::from(v))
}

fn positive(src: &Source, path: &[&str], v: f64) -> Result<f64, ProblemError> {
    if !v.is_finite() || v <= 0.0 {
        return Err(src.err(path, format!("{v}: must be a positive finite number")));
    }
    Ok(v)
}

fn finite(src: &Source, path: &[&str], v: f64) -> Result<f64, ProblemError> {
    if !v.is_finite() {
        return Err(src.err(path, format!("{v}: must be finite")));
    }
    Ok(v)
}

fn vehicle(src: &Source, table: &str, p: VehicleParams) -> Result<Vehicle, ProblemError> {
    Vehicle::new(p).map_err(|e| match e {
        hexa_model::ModelError::BadParameter { key, value, reason } => {
            let path: Vec<&str> = table.split('.').chain([key]).collect();
            src.err(&path, format!("{value}: {reason}"))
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
    let path = ["controller", "weights", key];
    let v: [f64; N] = match s {
        Scalars::One(x) => [*x; N],
        Scalars::Many(v) if v.len() == N => std::array::from_fn(|i| v[i]),
        Scalars::Many(v) => {
            return Err(src.err(
                &path,
                format!("has {} entries: give one number or {N}", v.len()),
            ))
        }
    };
    if let Some(x) = v.iter().find(|x| !x.is_finite() || **x < 0.0) {
        return Err(src.err(
            &path,
            format!("{x}: weights must be finite and not negative"),
        ));
    }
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
        K::Waypoints => &["points", "times"],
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
    let yaw = finite(src, &["trajectory", "yaw"], t.yaw)?;
    let v3 = |key: &str, v: Option<[f64; 3]>| -> Result<Vector3<f64>, ProblemError> {
        finite3(src, &["trajectory", key], v.ok_or_else(|| need(key))?)
    };
    let pos = |key: &str, v: Option<f64>| -> Result<f64, ProblemError> {
        positive(src, &["trajectory", key], v.ok_or_else(|| need(key))?)
    };
    Ok(match kind {
        K::Hover => Trajectory::Hover {
            position: v3("position", t.position)?,
            yaw,
        },
        K::Step => Trajectory::Step {
            from: v3("from", t.from)?,
            to: v3("to", t.to)?,
            at: finite(src, &["trajectory", "at"], t.at.ok_or_else(|| need("at"))?)?,
            yaw,
        },
        K::Circle => Trajectory::Circle {
            center: v3("center", t.center)?,
            radius: pos("radius", t.radius)?,
            period: pos("period", t.period)?,
            yaw,
        },
        K::Figure8 => {
            let size = t.size.ok_or_else(|| need("size"))?;
            for (i, s) in size.iter().enumerate() {
                if !s.is_finite() || *s < 0.0 {
                    return Err(src.err(
                        &["trajectory", "size"],
                        format!("entry {} is {s}: must be finite and not negative", i + 1),
                    ));
                }
            }
            Trajectory::Figure8 {
                center: v3("center", t.center)?,
                size,
                period: pos("period", t.period)?,
                yaw,
            }
        }
        K::Helix => Trajectory::Helix {
            center: v3("center", t.center)?,
            radius: pos("radius", t.radius)?,
            period: pos("period", t.period)?,
            climb: finite(
                src,
                &["trajectory", "climb"],
                t.climb.ok_or_else(|| need("climb"))?,
            )?,
            yaw,
        },
        K::Waypoints => {
            let points = t.points.clone().ok_or_else(|| need("points"))?;
            let times = t.times.clone().ok_or_else(|| need("times"))?;
            if points.len() < 2 {
                return Err(src.err(&["trajectory", "points"], "needs at least 2 points"));
            }
            if times.len() != points.len() {
                return Err(src.err(
                    &["trajectory", "times"],
                    format!("has {} entries for {} points", times.len(), points.len()),
                ));
            }
            let mut pts = Vec::with_capacity(points.len());
            for (i, p) in points.iter().enumerate() {
                let idx = i.to_string();
                pts.push(finite3(src, &["trajectory", "points", &idx], *p)?);
            }
            for (i, w) in times.windows(2).enumerate() {
                if !(w[0].is_finite() && w[1].is_finite() && w[1] > w[0]) {
                    return Err(src.err(
                        &["trajectory", "times"],
                        format!(
                            "entries {} and {} must be finite and increasing",
                            i + 1,
                            i + 2
                        ),
                    ));
                }
            }
            Trajectory::Waypoints(Waypoints::new(pts, times, yaw))
        }
    })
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
    let s = &raw.sim;
    let duration = positive(src, &["sim", "duration"], s.duration)?;
    if duration > MAX_DURATION {
        return Err(src.err(
            &["sim", "duration"],
            format!("{duration} s is more than the limit of {MAX_DURATION} s"),
        ));
    }
    let dt = positive(src, &["sim", "dt"], s.dt)?;
    if duration / dt > MAX_PLANT_STEPS {
        return Err(src.err(
            &["sim", "dt"],
            format!(
                "{dt} s over {duration} s is {:.3e} plant steps, more than the limit of {MAX_PLANT_STEPS:.0e}",
                duration / dt
            ),
        ));
    }
    let trajectory = trajectory(src, &raw.trajectory)?;
    let c = &raw.controller;
    let rate = positive(src, &["controller", "rate"], c.rate)?;
    let ratio = 1.0 / (rate * dt);
    if ratio < 1.0 - 1e-9 || (ratio - ratio.round()).abs() > 1e-6 {
        return Err(src.err(
            &["controller", "rate"],
            format!("{rate} Hz: the control period 1/rate must be a whole number of plant steps (sim.dt = {dt} s)"),
        ));
    }
    if c.horizon < 1 || c.horizon as usize > MAX_HORIZON {
        return Err(src.err(
            &["controller", "horizon"],
            format!("{}: must be between 1 and {MAX_HORIZON}", c.horizon),
        ));
    }
    let stage_steps = c.horizon as f64 * duration * rate;
    if c.kind == ControllerKind::Mpc && stage_steps > MAX_STAGE_STEPS {
        return Err(src.err(
            &["controller", "horizon"],
            format!(
                "{} stages over {duration} s at {rate} Hz is {stage_steps:.2e} stage-steps, more than the limit of {MAX_STAGE_STEPS:.1e}",
                c.horizon
            ),
        ));
    }
    let w = &c.weights;
    let weights = Weights::from_blocks(
        expand::<3>(src, "position", &w.position)?,
        expand::<3>(src, "velocity", &w.velocity)?,
        expand::<3>(src, "attitude", &w.attitude)?,
        expand::<3>(src, "rates", &w.rates)?,
        expand::<NU>(src, "thrust", &w.thrust)?,
    );
    if weights.r.iter().any(|&r| r <= 0.0) {
        return Err(src.err(
            &["controller", "weights", "thrust"],
            "must be positive (R > 0)",
        ));
    }
    if let Some(t) = c.max_tilt {
        let t = positive(src, &["controller", "max_tilt"], t)?;
        if t >= 1.5 {
            return Err(src.err(
                &["controller", "max_tilt"],
                format!("{t} rad: must be below 1.5"),
            ));
        }
    }
    if let Some(sl) = c.max_slew {
        positive(src, &["controller", "max_slew"], sl)?;
    }
    let solver = match c.solver {
        SolverFile::Clarabel => SolverKind::Clarabel,
        SolverFile::Osqp => SolverKind::Osqp,
        SolverFile::Riccati => SolverKind::Riccati,
    };
    if c.kind == ControllerKind::OpenLoop && c.open_loop.is_none() {
        return Err(src.err(
            &["controller", "open_loop"],
            "kind \"open-loop\" needs [controller.open_loop] with u_t (and u_p, u_r, u_y), rpm",
        ));
    }
    if let Some(o) = &c.open_loop {
        for (k, v) in [
            ("u_p", o.u_p),
            ("u_r", o.u_r),
            ("u_y", o.u_y),
            ("u_t", o.u_t),
        ] {
            finite(src, &["controller", "open_loop", k], v)?;
        }
    }
    let controller = ControllerSettings {
        kind: c.kind,
        rate,
        horizon: c.horizon as usize,
        solver,
        linearisation: match c.linearisation {
            LinearisationFile::Reference => Linearisation::Reference,
            LinearisationFile::Previous => Linearisation::PreviousSolution,
        },
        max_tilt: c.max_tilt,
        max_slew: c.max_slew,
        weights,
        open_loop: c.open_loop,
    };
    let d = &raw.disturbance;
    let turbulence = finite(src, &["disturbance", "turbulence"], d.turbulence)?;
    if turbulence < 0.0 {
        return Err(src.err(
            &["disturbance", "turbulence"],
            format!("{turbulence}: must not be negative"),
        ));
    }
    if d.seed < 0 {
        return Err(src.err(
            &["disturbance", "seed"],
            format!("{}: must not be negative", d.seed),
        ));
    }
    let disturbance = DisturbanceSettings {
        wind_e: finite3(src, &["disturbance", "wind"], d.wind)?,
        turbulence,
        seed: d.seed as u64,
        force_b: finite3(src, &["disturbance", "force"], d.force)?,
        moment_b: finite3(src, &["disturbance", "moment"], d.moment)?,
    };
    let mut events = Vec::new();
    let mut last_at = f64::NEG_INFINITY;
    for (i, e) in raw.events.iter().enumerate() {
        let idx = i.to_string();
        let at = finite(src, &["events", &idx, "at"], e.at)?;
        if at < 0.0 {
            return Err(src.err(
                &["events", &idx, "at"],
                format!("{at}: must not be negative"),
            ));
        }
        if at < last_at {
            return Err(src.err(&["events", &idx, "at"], "events must be in time order"));
        }
        last_at = at;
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
        if let Some(w) = e.wind {
            kinds.push(EventKind::Wind(finite3(src, &["events", &idx, "wind"], w)?));
        }
        if let Some(f) = e.force {
            kinds.push(EventKind::Force(finite3(
                src,
                &["events", &idx, "force"],
                f,
            )?));
        }
        if let Some(m) = e.moment {
            kinds.push(EventKind::Moment(finite3(
                src,
                &["events", &idx, "moment"],
                m,
            )?));
        }
        if kinds.is_empty() {
            return Err(src.err(
                &["events", &idx],
                "says nothing happens: give rotor_failure, wind, force or moment",
            ));
        }
        events.extend(kinds.into_iter().map(|kind| Event { at, kind }));
    }
    let initial = match &raw.initial {
        None => None,
        Some(ini) => {
            let start = trajectory.sample(0.0);
            let p = match ini.position {
                Some(p) => finite3(src, &["initial", "position"], p)?,
                None => start.pos[0],
            };
            let v = finite3(src, &["initial", "velocity"], ini.velocity)?;
            let a = match ini.attitude {
                Some(a) => finite3(src, &["initial", "attitude"], a)?,
                None => Vector3::new(0.0, 0.0, start.yaw[0]),
            };
            if a[1].abs() >= 1.5 {
                return Err(src.err(&["initial", "attitude"], "pitch must be below 1.5 rad"));
            }
            let r = finite3(src, &["initial", "rates"], ini.rates)?;
            if p.z < 0.0 {
                return Err(src.err(&["initial", "position"], "starts below the ground (z < 0)"));
            }
            Some(hexa_model::state_from_parts(p, v, a, r))
        }
    };
    let sweep = match &raw.sweep {
        Some(sw) => crate::sweep::check(sw, &|path, msg| src.err(path, msg))?,
        None => crate::sweep::SweepSettings::default(),
    };
    Ok(Problem {
        sweep,
        name,
        vehicle: plant,
        controller_vehicle,
        sim: SimSettings {
            duration,
            dt,
            integrator: s.integrator,
        },
        trajectory,
        initial,
        controller,
        disturbance,
        events,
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
    /// The state the run starts in.
    #[must_use]
    pub fn initial_state(&self) -> State {
        self.initial.unwrap_or_else(|| {
            let s = self.trajectory.sample(0.0);
            hexa_model::state_from_parts(
                s.pos[0],
                Vector3::zeros(),
                Vector3::new(0.0, 0.0, s.yaw[0]),
                Vector3::zeros(),
            )
        })
    }

    /// Plant steps per control step.
    #[must_use]
    pub fn steps_per_control(&self) -> usize {
        (1.0 / (self.controller.rate * self.sim.dt)).round() as usize
    }
}
