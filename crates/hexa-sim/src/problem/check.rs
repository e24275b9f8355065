//! Reading a problem file into checked types: the file, key and line of the first
//! problem found.

use std::path::Path;

use hexa_control::{
    ConfigError, ControllerKind, Deadline, FlatnessReference, MpcConfig, Reference, Trajectory,
    Waypoints, Weights,
};
use hexa_estimation::SensorKind;
use hexa_model::{Model, State};
use nalgebra::Vector3;

use super::estimation;
use super::file::{ControllerFile, EventFile, File, InitialFile, SoftBound, TrajectoryFile};
use super::vehicle::{overlay_vehicle, vehicle};
use super::{AnyProblem, ControllerSettings, EstimatorKind, Problem};
use crate::scenario::{DisturbanceSettings, Event, EventKind, Scenario};
use crate::source::{expand_at, read_text, ProblemError, Scalars, Source};

/// Reads and checks a problem file of a six-rotor vehicle ([`load_any`] takes every count).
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
    let src = Source::new(file, text);
    let raw: File = deserialize(&src)?;
    check(&src, raw, stem)
}

/// Reads and checks a problem file of any rotor count the types are built for (4, 6, 8
/// or 12: as many as its `[vehicle]` table or preset has).
///
/// # Errors
/// As [`load`].
pub fn load_any(path: &Path) -> Result<AnyProblem, ProblemError> {
    let (file, text) = read_text(path)?;
    parse_any(&file, &text, &stem(path))
}

/// As [`parse`], with as many rotors as the file's vehicle has.
///
/// # Errors
/// As [`load`].
pub fn parse_any(file: &str, text: &str, stem: &str) -> Result<AnyProblem, ProblemError> {
    let src = Source::new(file, text);
    let raw: File = deserialize(&src)?;
    // A count no type is built for goes to six, whose vehicle refuses it by name.
    Ok(match raw.vehicle.rotor_count() {
        4 => AnyProblem::Four(check(&src, raw, stem)?),
        8 => AnyProblem::Eight(check(&src, raw, stem)?),
        12 => AnyProblem::Twelve(check(&src, raw, stem)?),
        _ => AnyProblem::Six(check(&src, raw, stem)?),
    })
}

/// A `[trajectory]` table alone, checked as in a problem file: `text` is TOML holding that
/// one table, `file` names it in errors.
///
/// # Errors
/// As [`load`], for the table's keys.
pub fn parse_trajectory(file: &str, text: &str) -> Result<Trajectory, ProblemError> {
    #[derive(serde::Deserialize)]
    #[serde(deny_unknown_fields)]
    struct Only {
        trajectory: TrajectoryFile,
    }
    let src = Source::new(file, text);
    let raw: Only = deserialize(&src)?;
    trajectory(&src, &raw.trajectory)
}

/// `src`'s text read into `T`, an error naming the key it was at.
fn deserialize<T: serde::de::DeserializeOwned>(src: &Source) -> Result<T, ProblemError> {
    let de = toml::de::Deserializer::parse(src.text).map_err(|e| src.toml_error(&e, ""))?;
    serde_path_to_error::deserialize(de).map_err(|e| {
        let path = e.path().to_string();
        let inner = e.into_inner();
        src.toml_error(&inner, if path == "." { "" } else { &path })
    })
}

fn finite3(src: &Source, path: &[&str], v: [f64; 3]) -> Result<Vector3<f64>, ProblemError> {
    if let Some(i) = v.iter().position(|x| !x.is_finite()) {
        return Err(src.err(path, format!("entry {} is {}: must be finite", i + 1, v[i])));
    }
    Ok(Vector3::from(v))
}

fn expand<const N: usize>(src: &Source, key: &str, s: &Scalars) -> Result<[f64; N], ProblemError> {
    expand_at(src, &["controller", "weights", key], s)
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

fn check<const ROTORS: usize>(
    src: &Source,
    raw: File,
    stem: &str,
) -> Result<Problem<ROTORS>, ProblemError> {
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
    let events = events(src, &raw.events, ROTORS)?;
    let scenario = scenario
        .with_disturbance(disturbance)
        .and_then(|sc| sc.with_events(events))
        .map_err(cfg)?;
    let mut controller = controller_settings(src, c, &scenario)?;
    controller
        .se3
        .gains(controller.mpc.period(), controller_vehicle.params.motor_tau)
        .validate()
        .map_err(|e| src.config("controller", &e))?;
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
            &controller_vehicle.hover_thrusts(),
        );
        controller.mpc = controller
            .mpc
            .clone()
            .with_max_slew(slew)
            .map_err(|e| src.config("controller", &e))?;
    }
    let estimation = estimation::settings(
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
fn events(src: &Source, raw: &[EventFile], rotors: usize) -> Result<Vec<Event>, ProblemError> {
    let mut events: Vec<Event> = Vec::new();
    for (i, e) in raw.iter().enumerate() {
        let idx = i.to_string();
        let mut kinds = Vec::new();
        if let Some(r) = e.rotor_failure {
            if !(1..=rotors as i64).contains(&r) {
                return Err(src.err(
                    &["events", &idx, "rotor_failure"],
                    format!("{r}: rotor index must be within 1..{rotors}"),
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
            ev.validate(&format!("events.{i}"), rotors)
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
fn controller_settings<const ROTORS: usize>(
    src: &Source,
    c: &ControllerFile,
    scenario: &Scenario<ROTORS>,
) -> Result<ControllerSettings<ROTORS>, ProblemError> {
    let cfg = |e: ConfigError| src.config("controller", &e);
    let w = &c.weights;
    let weights = Weights::from_blocks(
        expand::<3>(src, "position", &w.position)?,
        expand::<3>(src, "velocity", &w.velocity)?,
        expand::<3>(src, "attitude", &w.attitude)?,
        expand::<3>(src, "rates", &w.rates)?,
        expand::<ROTORS>(src, "thrust", &w.thrust)?,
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
    if c.iteration_time.is_some() && c.deadline.is_none() {
        return Err(src.err(
            &["controller", "iteration_time"],
            "sets the deadline's iteration budget, and there is no deadline: set deadline",
        ));
    }
    let deadline = c
        .deadline
        .map(|d| Deadline::new(d, c.iteration_time))
        .transpose()
        .map_err(cfg)?;
    let mpc = mpc
        .with_soft_tilt(soft_tilt.then(|| c.slack.unwrap_or_default()))
        .and_then(|m| m.with_deadline(deadline))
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
