//! What a closed loop flies in, without a file: the plant's vehicle, its initial state,
//! the plant and control timing, the disturbances and the time events. Every value is
//! checked where it is set; the errors name the setting as a problem file spells it
//! (`sim.dt`, `disturbance.wind`, `events.2.at`), so the loader can point at the key.

use hexa_control::ConfigError;
use hexa_estimation::SensorKind;
use hexa_model::{
    layout::{THETA, Z},
    Integrator, State, Thrusts, Vehicle, NU,
};
use nalgebra::Vector3;

/// Longest simulated duration accepted, s (a day of flight is already absurd).
pub const MAX_DURATION: f64 = 3600.0;
/// Most plant steps one run may take.
pub const MAX_PLANT_STEPS: f64 = 2.0e7;
/// Most MPC stage-steps (horizon × control steps) one run may take: a run past it would
/// take hours with an interior-point backend.
pub const MAX_STAGE_STEPS: f64 = 2.5e7;

/// Disturbances from the start of the run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DisturbanceSettings {
    /// Mean wind in E, m/s; known to the controller.
    pub wind_e: Vector3<f64>,
    /// Horizontal turbulence intensity σ_u = σ_v, m/s rms (0: off).
    pub turbulence: f64,
    /// Seed of the turbulence.
    pub seed: u64,
    /// Constant body force, B, N; unknown to the controller.
    pub force_b: Vector3<f64>,
    /// Constant body moment, B, N m; unknown to the controller.
    pub moment_b: Vector3<f64>,
}

impl Default for DisturbanceSettings {
    fn default() -> Self {
        Self {
            wind_e: Vector3::zeros(),
            turbulence: 0.0,
            seed: 1,
            force_b: Vector3::zeros(),
            moment_b: Vector3::zeros(),
        }
    }
}

use hexa_control::config::{finite, finite3};

fn positive(field: &str, v: f64) -> Result<f64, ConfigError> {
    hexa_control::config::positive(field, v, "")
}

impl DisturbanceSettings {
    /// Every vector finite, the turbulence finite and not negative.
    ///
    /// # Errors
    /// [`ConfigError`] naming the setting (`disturbance.wind`, …).
    pub fn validate(&self) -> Result<(), ConfigError> {
        finite3("disturbance.wind", &self.wind_e)?;
        let t = self.turbulence;
        finite("disturbance.turbulence", t)?;
        if t < 0.0 {
            return Err(ConfigError::new(
                "disturbance.turbulence",
                format!("{t}: must not be negative"),
            ));
        }
        finite3("disturbance.force", &self.force_b)?;
        finite3("disturbance.moment", &self.moment_b)
    }
}

/// What happens at an event.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum EventKind {
    /// Rotor index, 0-based (a problem file says 1..6).
    RotorFailure(usize),
    /// The mean wind becomes this, E, m/s (unannounced to the controller).
    Wind(Vector3<f64>),
    /// The body force becomes this, B, N.
    Force(Vector3<f64>),
    /// The body moment becomes this, B, N m.
    Moment(Vector3<f64>),
    /// A sensor stops giving readings.
    SensorOutage(SensorKind),
    /// A sensor gives readings again.
    SensorResume(SensorKind),
}

impl EventKind {
    /// The event in words, as the summary reports it: `rotor 3 failed`, `wind [2, 0, 0]
    /// m/s`, `position outage`.
    #[must_use]
    pub fn describe(&self) -> String {
        let v = |x: &Vector3<f64>| format!("[{}, {}, {}]", x[0], x[1], x[2]);
        match self {
            Self::RotorFailure(i) => format!("rotor {} failed", i + 1),
            Self::Wind(w) => format!("mean wind {} m/s", v(w)),
            Self::Force(f) => format!("body force {} N", v(f)),
            Self::Moment(m) => format!("body moment {} N m", v(m)),
            Self::SensorOutage(s) => format!("{} outage", s.name()),
            Self::SensorResume(s) => format!("{} resumed", s.name()),
        }
    }
}

/// A time event.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Event {
    /// When, s from the start.
    pub at: f64,
    /// What.
    pub kind: EventKind,
}

impl Event {
    /// Time finite and not negative, rotor index within a vehicle of `rotors` rotors,
    /// vectors finite. `field` names the event in errors (`events.3`).
    ///
    /// # Errors
    /// [`ConfigError`] naming the event's key.
    pub fn validate(&self, field: &str, rotors: usize) -> Result<(), ConfigError> {
        let at = self.at;
        finite(&format!("{field}.at"), at)?;
        if at < 0.0 {
            return Err(ConfigError::new(
                format!("{field}.at"),
                format!("{at}: must not be negative"),
            ));
        }
        match self.kind {
            EventKind::RotorFailure(i) if i >= rotors => Err(ConfigError::new(
                format!("{field}.rotor_failure"),
                format!("{}: rotor index must be within 1..{rotors}", i + 1),
            )),
            EventKind::RotorFailure(_) => Ok(()),
            EventKind::Wind(w) => finite3(&format!("{field}.wind"), &w),
            EventKind::Force(f) => finite3(&format!("{field}.force"), &f),
            EventKind::Moment(m) => finite3(&format!("{field}.moment"), &m),
            EventKind::SensorOutage(_) | EventKind::SensorResume(_) => Ok(()),
        }
    }
}

/// A closed loop's world: plant vehicle, initial state, timing, disturbances, events.
///
/// ```
/// use hexa_model::{Vehicle, state_from_parts};
/// use hexa_sim::Scenario;
/// use nalgebra::Vector3;
/// let x0 = state_from_parts(Vector3::new(0.0, 0.0, 2.0), Vector3::zeros(), Vector3::zeros(), Vector3::zeros());
/// let s = Scenario::new(Vehicle::default(), x0, 1.0)?.with_timing(0.002, 50.0)?;
/// assert_eq!(s.steps_per_control(), 10);
/// assert!(s.clone().with_timing(0.002, 33.0).is_err()); // not a whole number of plant steps
/// # Ok::<(), hexa_control::ConfigError>(())
/// ```
#[derive(Debug, Clone)]
pub struct Scenario<const ROTORS: usize = NU> {
    name: String,
    vehicle: Vehicle<ROTORS>,
    initial: State,
    /// The rotors' thrusts at the start; `None`: hovering.
    initial_thrusts: Option<Thrusts<ROTORS>>,
    duration: f64,
    dt: f64,
    integrator: Integrator,
    control_rate: f64,
    disturbance: DisturbanceSettings,
    events: Vec<Event>,
}

impl<const ROTORS: usize> Scenario<ROTORS> {
    /// `vehicle` starting in `initial`, flown for `duration` s; plant step 2 ms with RK4,
    /// control at 50 Hz, no disturbance, no event, named "scenario".
    ///
    /// # Errors
    /// [`ConfigError`] for a duration outside (0, [`MAX_DURATION`]] or an initial state
    /// that is not finite, underground or pitched to 1.5 rad or more.
    pub fn new(
        vehicle: Vehicle<ROTORS>,
        initial: State,
        duration: f64,
    ) -> Result<Self, ConfigError> {
        if let Some(i) = initial.iter().position(|v| !v.is_finite()) {
            return Err(ConfigError::new(
                "initial",
                format!("entry {} is {}: must be finite", i + 1, initial[i]),
            ));
        }
        if initial[THETA].abs() >= 1.5 {
            return Err(ConfigError::new(
                "initial.attitude",
                "pitch must be below 1.5 rad",
            ));
        }
        if initial[Z] < 0.0 {
            return Err(ConfigError::new(
                "initial.position",
                "starts below the ground (z < 0)",
            ));
        }
        Self {
            name: "scenario".into(),
            vehicle,
            initial,
            initial_thrusts: None,
            duration: 0.0,
            dt: 0.002,
            integrator: Integrator::default(),
            control_rate: 50.0,
            disturbance: DisturbanceSettings::default(),
            events: Vec::new(),
        }
        .with_duration(duration)
    }

    /// The same under another name (summaries and output folders use it).
    #[must_use]
    pub fn with_name(mut self, name: impl Into<String>) -> Self {
        self.name = name.into();
        self
    }

    /// The same flown for `duration` s.
    ///
    /// # Errors
    /// [`ConfigError`] (`sim.duration`, `sim.dt`) for a duration outside
    /// (0, [`MAX_DURATION`]] or more than [`MAX_PLANT_STEPS`] plant steps.
    pub fn with_duration(mut self, duration: f64) -> Result<Self, ConfigError> {
        let duration = positive("sim.duration", duration)?;
        if duration > MAX_DURATION {
            return Err(ConfigError::new(
                "sim.duration",
                format!("{duration} s is more than the limit of {MAX_DURATION} s"),
            ));
        }
        self.duration = duration;
        self.check_plant_steps()?;
        Ok(self)
    }

    /// The same with plant step `dt` (s) and control rate (Hz); the control period must
    /// be a whole number of plant steps.
    ///
    /// # Errors
    /// [`ConfigError`] (`sim.dt`, `controller.rate`).
    pub fn with_timing(mut self, dt: f64, control_rate: f64) -> Result<Self, ConfigError> {
        let dt = positive("sim.dt", dt)?;
        let rate = positive("controller.rate", control_rate)?;
        self.dt = dt;
        self.check_plant_steps()?;
        let ratio = 1.0 / (rate * dt);
        if ratio < 1.0 - 1e-9 || (ratio - ratio.round()).abs() > 1e-6 {
            return Err(ConfigError::new(
                "controller.rate",
                format!("{rate} Hz: the control period 1/rate must be a whole number of plant steps (sim.dt = {dt} s)"),
            ));
        }
        self.control_rate = rate;
        Ok(self)
    }

    fn check_plant_steps(&self) -> Result<(), ConfigError> {
        let steps = self.duration / self.dt;
        if steps > MAX_PLANT_STEPS {
            return Err(ConfigError::new(
                "sim.dt",
                format!(
                    "{} s over {} s is {steps:.3e} plant steps, more than the limit of {MAX_PLANT_STEPS:.0e}",
                    self.dt, self.duration
                ),
            ));
        }
        Ok(())
    }

    /// The same with another integrator for the plant.
    #[must_use]
    pub fn with_integrator(mut self, integrator: Integrator) -> Self {
        self.integrator = integrator;
        self
    }

    /// The same with these disturbances from the start.
    ///
    /// # Errors
    /// As [`DisturbanceSettings::validate`].
    pub fn with_disturbance(mut self, d: DisturbanceSettings) -> Result<Self, ConfigError> {
        d.validate()?;
        self.disturbance = d;
        Ok(self)
    }

    /// The same with these events, which must be in time order.
    ///
    /// # Errors
    /// As [`Event::validate`] (`events.i`), or `events.i.at` out of order.
    pub fn with_events(mut self, events: Vec<Event>) -> Result<Self, ConfigError> {
        for (i, e) in events.iter().enumerate() {
            e.validate(&format!("events.{i}"), ROTORS)?;
            if i > 0 && e.at < events[i - 1].at {
                return Err(ConfigError::new(
                    format!("events.{i}.at"),
                    "events must be in time order",
                ));
            }
        }
        self.events = events;
        Ok(self)
    }

    /// The same with the plant's vehicle replaced (a sweep's scaled plant).
    #[must_use]
    pub fn with_vehicle(mut self, vehicle: Vehicle<ROTORS>) -> Self {
        self.vehicle = vehicle;
        self
    }

    /// The same with the rotors giving `thrusts` at the start (clipped to the plant's
    /// limits as every command is) instead of the hover thrust.
    #[must_use]
    pub fn with_initial_thrusts(mut self, thrusts: Thrusts<ROTORS>) -> Self {
        self.initial_thrusts = Some(thrusts);
        self
    }

    /// The rotors' thrusts at the start: as set, else each rotor's share of the weight.
    #[must_use]
    pub fn initial_thrusts(&self) -> Thrusts<ROTORS> {
        self.initial_thrusts
            .unwrap_or_else(|| self.vehicle.hover_thrusts())
    }

    /// Name.
    #[must_use]
    pub fn name(&self) -> &str {
        &self.name
    }
    /// The plant's vehicle.
    #[must_use]
    pub fn vehicle(&self) -> &Vehicle<ROTORS> {
        &self.vehicle
    }
    /// The state the run starts in.
    #[must_use]
    pub fn initial(&self) -> &State {
        &self.initial
    }
    /// Simulated duration, s.
    #[must_use]
    pub fn duration(&self) -> f64 {
        self.duration
    }
    /// Plant step, s.
    #[must_use]
    pub fn dt(&self) -> f64 {
        self.dt
    }
    /// The plant's integrator.
    #[must_use]
    pub fn integrator(&self) -> Integrator {
        self.integrator
    }
    /// Control rate, Hz.
    #[must_use]
    pub fn control_rate(&self) -> f64 {
        self.control_rate
    }
    /// Disturbances from the start.
    #[must_use]
    pub fn disturbance(&self) -> &DisturbanceSettings {
        &self.disturbance
    }
    /// Time events, in order.
    #[must_use]
    pub fn events(&self) -> &[Event] {
        &self.events
    }

    /// Plant steps per control step.
    #[must_use]
    pub fn steps_per_control(&self) -> usize {
        (1.0 / (self.control_rate * self.dt)).round() as usize
    }

    /// Control steps in the run.
    #[must_use]
    pub fn control_steps(&self) -> usize {
        let period = self.steps_per_control() as f64 * self.dt;
        (self.duration / period).round() as usize
    }

    /// Refuses a run whose MPC work (`horizon` stages at every control step) would take
    /// hours: more than [`MAX_STAGE_STEPS`].
    ///
    /// # Errors
    /// [`ConfigError`] for `controller.horizon`.
    pub fn check_stage_steps(&self, horizon: usize) -> Result<(), ConfigError> {
        let stage_steps = horizon as f64 * self.duration * self.control_rate;
        if stage_steps > MAX_STAGE_STEPS {
            return Err(ConfigError::new(
                "controller.horizon",
                format!(
                    "{horizon} stages over {} s at {} Hz is {stage_steps:.2e} stage-steps, more than the limit of {MAX_STAGE_STEPS:.1e}",
                    self.duration, self.control_rate
                ),
            ));
        }
        Ok(())
    }

    /// Checks a command delay (`controller.delay`): a whole number of plant steps between
    /// 0 and 1 s.
    ///
    /// # Errors
    /// [`ConfigError`] naming `controller.delay`.
    pub fn check_delay(&self, delay: f64) -> Result<(), ConfigError> {
        let steps = delay / self.dt();
        if !(delay.is_finite() && (0.0..=1.0).contains(&delay))
            || (steps - steps.round()).abs() > 1e-6
        {
            return Err(ConfigError::new(
                "controller.delay",
                format!(
                    "{delay} s: must be a whole number of plant steps ({} s), at most 1 s",
                    self.dt()
                ),
            ));
        }
        Ok(())
    }

    pub(crate) fn disturbance_mut(&mut self) -> &mut DisturbanceSettings {
        &mut self.disturbance
    }

    pub(crate) fn events_mut(&mut self) -> &mut Vec<Event> {
        &mut self.events
    }
}
