//! The closed loop, in named stages: plant → measurement → estimate → controller →
//! command. The controller runs at its rate with a zero-order hold on the thrusts, the
//! plant at its step; events act at their times; a [`Recorder`] sees every control step.
//!
//! Sensors ([`Sensors`]) are sampled after every plant step and their readings reach
//! the estimator ([`Estimator`]) when their latency has passed; at each control step the
//! estimator gives the state the controller flies on and, if it estimates one, the
//! disturbance the controller assumes from its next step on. Without sensors the loop
//! measures the true state exactly ([`TrueState`]) and flies on it ([`PassThrough`]),
//! told the mean wind: an idealisation.
//!
//! ```
//! use hexa_control::{FlatnessReference, Mpc, MpcConfig, Trajectory, Weights};
//! use hexa_model::{state_from_parts, Model, Vehicle};
//! use hexa_sim::{Scenario, Simulation};
//! use nalgebra::Vector3;
//!
//! let vehicle = Vehicle::default();
//! let start = Vector3::new(0.0, 0.0, 2.0);
//! let x0 = state_from_parts(start, Vector3::zeros(), Vector3::zeros(), Vector3::zeros());
//! let scenario = Scenario::new(vehicle.clone(), x0, 1.0)?.with_name("hop");
//! let model = Model::new(vehicle);
//! let hop = Trajectory::Step { from: start, to: start + Vector3::new(0.0, 0.0, 0.5), at: 0.1, yaw: 0.0 };
//! let reference = FlatnessReference::new(hop, model.clone(), Vector3::zeros());
//! let mut mpc = Mpc::new(model, reference, MpcConfig::new(10, 0.02, Weights::interface_defaults())?)?;
//! let out = Simulation::new(&scenario, &mut mpc)?.run(&mut |_, _| {});
//! assert!(!out.summary.diverged);
//! assert_eq!(out.summary.steps, 50);
//! assert_eq!(out.summary.solver.as_deref(), Some("clarabel"));
//! assert!(out.summary.final_position_error_m < 0.05);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

mod exit;
mod log;
mod recorder;
mod summary;

pub use exit::{Envelope, ExitReason, DIVERGED_PITCH};
pub use log::{
    estimate_header, log_header, EstimateRow, EstimationRecord, LogRow, Recorder, StepRecord,
    FLAG_HEADER, TIMED_COLUMNS,
};
pub use recorder::{FlightRecorder, LoopEnd, RunOutput, SLACK_ACTIVE};
pub use summary::{
    EstimationSummary, EventRecord, FallbackCounts, Percentiles, PhasePercentiles, SensorSummary,
    Summary,
};

use std::collections::VecDeque;
use std::time::Instant;

use hexa_control::{ConfigError, Controller};
use hexa_estimation::{Estimator, PassThrough, Reading, ReadingError};
use hexa_model::{Actuator, Model, State, Timeline, NU};

use crate::plant::Plant;
use crate::scenario::{Event, EventKind, Scenario};
use crate::sensors::{Sensors, TrueState};

/// A closed loop ready to fly: a scenario, a controller and the stages between them.
pub struct Simulation<'a, const ROTORS: usize = NU> {
    scenario: &'a Scenario<ROTORS>,
    controller: &'a mut dyn Controller<ROTORS>,
    sensors: Box<dyn Sensors<ROTORS> + 'a>,
    estimator: Box<dyn Estimator<ROTORS> + 'a>,
    /// Whether the estimator is more than the measured state (then the loop keeps the
    /// recent truth for its consistency figures).
    estimating: bool,
    lap: Option<f64>,
    /// Seconds from computing a command to its acting.
    delay: f64,
}

/// The plant at one past instant, for judging a delayed estimate.
#[derive(Debug, Clone, Copy)]
struct Past {
    t: f64,
    x: State,
    disturbance: [f64; 6],
}

/// How much past the loop keeps for delayed estimates, s: a latency is at most 1 s, and
/// the delayed horizon rounds it up to a whole filter period.
const TRUTH_KEPT_S: f64 = 1.1;

/// The readings `sensors` take at `t`, put on their way (none is dropped: the queue
/// starts with room for a second of fast sensors and grows past it if it must).
fn sample<const ROTORS: usize>(
    sensors: &mut dyn Sensors<ROTORS>,
    t: f64,
    plant: &Plant<ROTORS>,
    in_flight: &mut Vec<Reading>,
) {
    sensors.sample(t, plant, &mut |r| in_flight.push(r));
}

/// Hands `estimator` the readings that have arrived by `t`, in the order taken.
fn deliver<const ROTORS: usize>(
    estimator: &mut dyn Estimator<ROTORS>,
    t: f64,
    in_flight: &mut Vec<Reading>,
) -> Result<(), ReadingError> {
    let mut i = 0;
    while i < in_flight.len() {
        if in_flight[i].arrives <= t + 1e-9 {
            let r = in_flight.remove(i);
            estimator.reading(&r)?;
        } else {
            i += 1;
        }
    }
    Ok(())
}

impl<'a, const ROTORS: usize> Simulation<'a, ROTORS> {
    /// `controller` flying `scenario` on the true state, told the scenario's mean wind.
    ///
    /// # Errors
    /// [`ConfigError`] when the controller's horizon over the scenario's control steps
    /// is more MPC work than [`crate::scenario::MAX_STAGE_STEPS`].
    pub fn new(
        scenario: &'a Scenario<ROTORS>,
        controller: &'a mut dyn Controller<ROTORS>,
    ) -> Result<Self, ConfigError> {
        if let Some(h) = controller.horizon() {
            scenario.check_stage_steps(h)?;
        }
        controller.set_wind(scenario.disturbance().wind_e);
        Ok(Self {
            scenario,
            controller,
            sensors: Box::new(TrueState),
            estimator: Box::new(PassThrough::default()),
            estimating: false,
            lap: None,
            delay: 0.0,
        })
    }

    /// The same with other sensors.
    #[must_use]
    pub fn with_sensors(mut self, sensors: impl Sensors<ROTORS> + 'a) -> Self {
        self.sensors = Box::new(sensors);
        self
    }

    /// The same with an estimator: the controller flies on its estimate, and where it
    /// estimates a disturbance, assumes that in place of the mean wind it was told.
    #[must_use]
    pub fn with_estimator(mut self, estimator: impl Estimator<ROTORS> + 'a) -> Self {
        if let Some(d) = estimator.disturbance() {
            self.controller.set_disturbance(&d);
        }
        self.estimator = Box::new(estimator);
        self.estimating = true;
        self
    }

    /// The same with commands that act `delay` s after they are computed (computation
    /// and transport; a whole number of plant steps). The controller is not told: wrap
    /// it in a [`hexa_control::DelayCompensated`] to plan for it.
    ///
    /// # Errors
    /// [`ConfigError`] (`controller.delay`) for a delay that is not a whole number of
    /// plant steps between 0 and 1 s.
    pub fn with_delay(mut self, delay: f64) -> Result<Self, ConfigError> {
        self.scenario.check_delay(delay)?;
        self.delay = delay;
        Ok(self)
    }

    /// The same with the reference's period, for the last-lap error of the summary.
    #[must_use]
    pub fn with_lap(mut self, period: Option<f64>) -> Self {
        self.lap = period;
        self
    }

    /// Flies the loop, recording with a [`FlightRecorder`]; `progress(done, total)` is
    /// called after each control step. A state leaving the domain, or a controller that
    /// stops, ends the run as diverged (in the summary): that is an outcome, not an error.
    pub fn run(mut self, progress: &mut dyn FnMut(usize, usize)) -> RunOutput<ROTORS> {
        let mut rec = FlightRecorder::with_capacity(self.scenario.control_steps());
        let end = self.fly(&mut rec, progress);
        rec.set_sensor_stats(self.estimator.sensor_stats());
        rec.finish(self.scenario, self.controller, self.lap, end)
    }

    /// Flies the loop, handing every control step to `recorder`.
    pub fn fly(
        &mut self,
        recorder: &mut dyn Recorder<ROTORS>,
        progress: &mut dyn FnMut(usize, usize),
    ) -> LoopEnd {
        let wall = Instant::now();
        let mut world = World::new(self);
        let total = self.scenario.control_steps();
        // The initial instant's readings, then the control steps.
        let exit = world.sense(self, 0.0).and_then(|()| {
            (0..total).try_for_each(|k| {
                let t = world.control_step(self, k, recorder)?;
                world.hold(self, k, t)?;
                progress(k + 1, total);
                Ok(())
            })
        });
        LoopEnd {
            exit: exit.err(),
            wall_s: wall.elapsed().as_secs_f64(),
        }
    }
}

/// What the loop carries from step to step: the plant, the commands on their way to it,
/// the readings on their way to the estimator, and the recent truth.
struct World<const ROTORS: usize = NU> {
    plant: Plant<ROTORS>,
    /// The commands sent and when each acts (the delay later). The plant integrates its
    /// own rotors' lag, so this timeline has none: what it gives is what they follow.
    acting: Timeline<ROTORS>,
    next_event: usize,
    /// Readings on their way (taken, not yet arrived).
    in_flight: Vec<Reading>,
    /// The recent truth (only while estimating), at most `kept` instants.
    past: VecDeque<Past>,
    kept: usize,
    /// The estimate's disturbance is judged against what the estimator's own model
    /// lacks (with the wind it was told), not against the plant's loads alone: a mass
    /// error it estimates correctly is then no error.
    judge: Model<ROTORS>,
    told_wind: nalgebra::Vector3<f64>,
}

impl<const ROTORS: usize> World<ROTORS> {
    fn new(sim: &Simulation<'_, ROTORS>) -> Self {
        let sc = sim.scenario;
        let plant = Plant::for_scenario(sc);
        let kept = if sim.estimating {
            (TRUTH_KEPT_S / sc.dt()).ceil() as usize + 2
        } else {
            0
        };
        let judge = sim.estimator.model().unwrap_or(&plant.model).clone();
        let told_wind = sim
            .estimator
            .disturbance()
            .map_or_else(nalgebra::Vector3::zeros, |d| d.wind_e);
        let p = &sc.vehicle().params;
        let actuator =
            Actuator::immediate(p.t_min, p.t_max, sc.control_rate()).with_delay(sim.delay);
        let acting = Timeline::new(actuator, plant.thrusts, 0.0);
        Self {
            plant,
            acting,
            next_event: 0,
            in_flight: Vec::with_capacity(4096),
            past: VecDeque::with_capacity(kept),
            kept,
            judge,
            told_wind,
        }
    }

    /// Samples the sensors at `t`, delivers what has arrived, and remembers the truth.
    fn sense(&mut self, sim: &mut Simulation<'_, ROTORS>, t: f64) -> Result<(), ExitReason> {
        sample(sim.sensors.as_mut(), t, &self.plant, &mut self.in_flight);
        deliver(sim.estimator.as_mut(), t, &mut self.in_flight).map_err(|e| {
            ExitReason::Reading {
                t,
                error: e.to_string(),
            }
        })?;
        self.remember(t);
        Ok(())
    }

    fn remember(&mut self, t: f64) {
        if self.kept == 0 {
            return;
        }
        if self.past.len() == self.kept {
            self.past.pop_front();
        }
        let disturbance = self
            .plant
            .lumped_disturbance(&self.judge, &self.told_wind)
            .unwrap_or([f64::NAN; 6]);
        self.past.push_back(Past {
            t,
            x: self.plant.x,
            disturbance,
        });
    }

    /// The events due by `t`, applied to the plant, the sensors, the controller and the
    /// estimator.
    fn apply_events(&mut self, sim: &mut Simulation<'_, ROTORS>, events: &[Event], t: f64) {
        while self.next_event < events.len() && events[self.next_event].at <= t + 1e-9 {
            match events[self.next_event].kind {
                EventKind::RotorFailure(i) => {
                    self.plant.healthy[i] = false;
                    self.acting.fail(t, i);
                    sim.controller.rotor_failed(i);
                    sim.estimator.rotor_failed(t, i);
                }
                EventKind::Wind(w) => self.plant.mean_wind_e = w,
                EventKind::Force(f) => self.plant.force_b = f,
                EventKind::Moment(m) => self.plant.moment_b = m,
                EventKind::SensorOutage(s) => sim.sensors.set_available(s, false),
                EventKind::SensorResume(s) => sim.sensors.set_available(s, true),
            }
            self.next_event += 1;
        }
    }

    /// Control step `k`: events, the envelope, the controller's two phases on the
    /// estimate, the record, and the command sent. Returns the step's time.
    fn control_step(
        &mut self,
        sim: &mut Simulation<'_, ROTORS>,
        k: usize,
        recorder: &mut dyn Recorder<ROTORS>,
    ) -> Result<f64, ExitReason> {
        // k / rate rather than k * period: exact decimals in the log (0.6, not 0.6000000000000001).
        let t = k as f64 / sim.scenario.control_rate();
        let events = sim.scenario.events();
        self.apply_events(sim, events, t);
        if let Some(limit) = Envelope::left_by(&self.plant.x) {
            return Err(ExitReason::Envelope { t, limit });
        }
        let stopped = |e: hexa_control::ControlError| ExitReason::Controller {
            t,
            error: e.to_string(),
        };
        // Real-time split: what does not need the state is done before it is measured.
        let start = Instant::now();
        sim.controller.prepare(t).map_err(stopped)?;
        let prepare_us = start.elapsed().as_secs_f64() * 1e6;
        let start = Instant::now();
        let estimate = sim
            .estimator
            .estimate(t)
            .ok_or(ExitReason::NoEstimate { t })?;
        let estimate_us = start.elapsed().as_secs_f64() * 1e6;
        let start = Instant::now();
        let out = sim.controller.step(t, &estimate.state).map_err(stopped)?;
        let feedback_us = start.elapsed().as_secs_f64() * 1e6;
        let half_dt = 0.5 * sim.scenario.dt();
        let fused_truth = estimate.fused.as_ref().and_then(|f| {
            self.past
                .iter()
                .rev()
                .find(|p| (p.t - f.t).abs() < half_dt)
                .map(|p| (f, &p.x, p.disturbance))
        });
        recorder.record(&StepRecord {
            k,
            t,
            truth: &self.plant.x,
            estimate: &estimate.state,
            output: &out,
            step_us: prepare_us + feedback_us,
            prepare_us,
            feedback_us,
            estimation: sim.estimating.then_some(EstimationRecord {
                estimate: &estimate,
                fused_truth,
                estimate_us,
            }),
            working: self.plant.healthy,
        });
        let command = out.thrusts;
        sim.estimator.command(t, &command);
        self.acting.forget_before(t);
        self.acting.send(t, &command);
        // What the estimator found holds from the controller's next step on: its
        // prepared work for this one stays valid.
        if let Some(d) = &estimate.disturbance {
            sim.controller.set_disturbance(d);
        }
        Ok(t)
    }

    /// The plant steps of control period `k` (from `t`), with the sensors between them.
    fn hold(
        &mut self,
        sim: &mut Simulation<'_, ROTORS>,
        k: usize,
        t: f64,
    ) -> Result<(), ExitReason> {
        let sc = sim.scenario;
        let (per, dt) = (sc.steps_per_control(), sc.dt());
        for s in 0..per {
            let step_start = (k * per + s) as f64 * dt;
            self.plant
                .step(&self.acting.target_at(step_start), dt)
                .map_err(|e| ExitReason::Model {
                    t: t + s as f64 * dt,
                    error: e.to_string(),
                })?;
            let ts = (k * per + s + 1) as f64 * dt;
            if let Some(limit) = Envelope::left_by(&self.plant.x) {
                return Err(ExitReason::Envelope { t: ts, limit });
            }
            self.sense(sim, ts)?;
        }
        Ok(())
    }
}
