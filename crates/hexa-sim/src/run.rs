//! The closed loop, in named stages: plant → measurement → estimate → controller →
//! command. The controller runs at its rate with a zero-order hold on the thrusts, the
//! plant at its step; events act at their times; a [`Recorder`] sees every control step.
//!
//! Today's measurement is the true state ([`TrueState`]) and today's estimate is that
//! measurement ([`PassThrough`]): an idealisation, and the two seams where sensors and
//! an estimator plug in.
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

use std::time::Instant;

use hexa_control::{ConfigError, ControlOutput, Controller, Fallback};
use hexa_model::{
    layout::{PSI, THETA, Z},
    wrap_angle, Model, State, Thrusts,
};
use serde::Serialize;

use crate::plant::Plant;
use crate::scenario::{EventKind, Scenario};
use crate::turbulence::Dryden;

/// Pitch beyond which a run counts as diverged, rad (MODEL.md).
pub const DIVERGED_PITCH: f64 = 1.5;

/// What the controller's side learns of the plant at a control step.
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub struct Measurement {
    /// When it was taken, s.
    pub t: f64,
    /// The full state, if the sensors give it.
    pub state: Option<State>,
}

impl Measurement {
    /// A measurement taken at `t` that gives the full state (or, with `None`, nothing).
    #[must_use]
    pub fn new(t: f64, state: Option<State>) -> Self {
        Self { t, state }
    }
}

/// The sensors: a measurement of the plant at a control step.
pub trait Sensors {
    /// What the sensors read at `t` from `plant`.
    fn measure(&mut self, t: f64, plant: &Plant) -> Measurement;
}

/// The state estimator: turns measurements and the commands sent into the state the
/// controller flies on.
pub trait Estimator {
    /// The estimate after `m`, with `last_command` the thrusts held since the last
    /// control step. `None` when it has no estimate (the run then stops as diverged).
    fn estimate(&mut self, m: &Measurement, last_command: &Thrusts) -> Option<State>;
}

impl<S: Sensors + ?Sized> Sensors for Box<S> {
    fn measure(&mut self, t: f64, plant: &Plant) -> Measurement {
        (**self).measure(t, plant)
    }
}

impl<E: Estimator + ?Sized> Estimator for Box<E> {
    fn estimate(&mut self, m: &Measurement, last_command: &Thrusts) -> Option<State> {
        (**self).estimate(m, last_command)
    }
}

/// Ideal sensors: the true state, exactly, at once.
#[derive(Debug, Clone, Copy, Default)]
pub struct TrueState;

impl Sensors for TrueState {
    fn measure(&mut self, t: f64, plant: &Plant) -> Measurement {
        Measurement::new(t, Some(plant.x))
    }
}

/// No estimator: the measured state is the estimate.
#[derive(Debug, Clone, Copy, Default)]
pub struct PassThrough;

impl Estimator for PassThrough {
    fn estimate(&mut self, m: &Measurement, _last_command: &Thrusts) -> Option<State> {
        m.state
    }
}

/// One control step as the loop saw it, handed to a [`Recorder`].
#[derive(Debug, Clone, Copy)]
pub struct StepRecord<'a> {
    /// Control step index.
    pub k: usize,
    /// Time, s.
    pub t: f64,
    /// The plant's true state.
    pub truth: &'a State,
    /// The state the controller flew on.
    pub estimate: &'a State,
    /// What the controller returned.
    pub output: &'a ControlOutput,
    /// Wall time of the controller's step, µs: `prepare_us + feedback_us`.
    pub step_us: f64,
    /// Wall time of [`Controller::prepare`], before the measurement, µs.
    pub prepare_us: f64,
    /// Wall time from the estimate to the command ([`Controller::step`] after the
    /// prepare), µs.
    pub feedback_us: f64,
}

/// Sees every control step of a loop.
pub trait Recorder {
    /// Called once per control step, after the controller and before the plant moves.
    fn record(&mut self, step: &StepRecord<'_>);
}

/// One row of `log.csv`: one control step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LogRow {
    /// Time, s.
    pub t: f64,
    /// The plant's state.
    pub x: State,
    /// Reference position (E, m) and yaw (rad).
    pub reference: [f64; 4],
    /// Commanded thrusts, N (as held over the step; the plant clips them to what the
    /// rotors can give).
    pub thrusts: Thrusts,
    /// Time in the QP solver call, µs.
    pub solve_us: f64,
    /// Time of the whole controller step, µs.
    pub step_us: f64,
}

/// The log's column names, in order: INTERFACE.md's, then `step_us`.
#[must_use]
pub fn log_header() -> Vec<&'static str> {
    let mut h = vec!["t"];
    h.extend(hexa_model::STATE_NAMES);
    h.extend(["x_ref", "y_ref", "z_ref", "psi_ref"]);
    h.extend(hexa_model::THRUST_NAMES);
    h.extend(["solve_us", "step_us"]);
    h
}

impl LogRow {
    /// The row's values in [`log_header`] order.
    #[must_use]
    pub fn values(&self) -> Vec<f64> {
        let mut v = Vec::with_capacity(27);
        v.push(self.t);
        v.extend(self.x.iter());
        v.extend(self.reference);
        v.extend(self.thrusts.iter());
        v.push(self.solve_us);
        v.push(self.step_us);
        v
    }
}

/// Median and tail of a set of timings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Default)]
pub struct Percentiles {
    /// Median.
    pub p50: f64,
    /// 90th percentile.
    pub p90: f64,
    /// 99th percentile.
    pub p99: f64,
    /// Largest.
    pub max: f64,
}

impl Percentiles {
    /// Nearest-rank percentiles; zeros for an empty set.
    #[must_use]
    pub fn of(values: &[f64]) -> Self {
        if values.is_empty() {
            return Self::default();
        }
        let mut v = values.to_vec();
        v.sort_by(f64::total_cmp);
        let at = |q: f64| v[((q * v.len() as f64).ceil() as usize).clamp(1, v.len()) - 1];
        Self {
            p50: at(0.5),
            p90: at(0.9),
            p99: at(0.99),
            max: v[v.len() - 1],
        }
    }
}

/// The median of each phase of the controller's steps, µs (see
/// [`hexa_control::PhaseTimes`]: the first four before the measurement, the last two
/// after it).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Default)]
pub struct PhasePercentiles {
    /// Sampling the reference.
    pub reference: f64,
    /// Linearisation and ZOH of the stages.
    pub linearise: f64,
    /// Terminal cost and bounds.
    pub terminal: f64,
    /// The backend's preparation (values; Riccati: the backward recursion).
    pub qp_prepare: f64,
    /// The backend's answer for the measured state.
    pub qp_feedback: f64,
    /// KKT verification.
    pub verify: f64,
}

impl PhasePercentiles {
    fn of(phases: &[hexa_control::PhaseTimes]) -> Self {
        let p50 = |f: fn(&hexa_control::PhaseTimes) -> f64| {
            Percentiles::of(&phases.iter().map(f).collect::<Vec<_>>()).p50
        };
        Self {
            reference: p50(|p| p.reference_us),
            linearise: p50(|p| p.linearise_us),
            terminal: p50(|p| p.terminal_us),
            qp_prepare: p50(|p| p.qp_prepare_us),
            qp_feedback: p50(|p| p.qp_feedback_us),
            verify: p50(|p| p.verify_us),
        }
    }
}

/// How often each fallback acted.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Default)]
pub struct FallbackCounts {
    /// Steps flown on the previous plan, shifted.
    pub shifted_plan: usize,
    /// Steps flown on the LQR.
    pub lqr: usize,
}

/// `summary.json`: INTERFACE.md's keys, then extras.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Summary {
    /// The scenario's name.
    pub problem: String,
    /// The controller that flew.
    pub controller: String,
    /// Its QP backend, if it has one.
    pub solver: Option<String>,
    /// Its horizon, if it has one.
    pub horizon: Option<usize>,
    /// Control steps flown.
    pub steps: usize,
    /// Simulated time flown, s.
    pub duration_s: f64,
    /// RMS of the position error over the run, m.
    pub rms_position_error_m: f64,
    /// Largest position error, m.
    pub max_position_error_m: f64,
    /// Position error at the last control step, m.
    pub final_position_error_m: f64,
    /// RMS of the wrapped yaw error, rad.
    pub rms_yaw_error_rad: f64,
    /// Lowest altitude, m.
    pub min_altitude_m: f64,
    /// QP solve times, µs.
    pub solve_us: Percentiles,
    /// Steps whose QP gave no usable answer.
    pub qp_failures: usize,
    /// Steps that flew an answer solved to the backend's reduced tolerances only
    /// (`AlmostSolved`, OSQP's `SolvedInaccurate`).
    pub qp_inexact: usize,
    /// The largest KKT residual (from the QP data) of an answer that was checked: every
    /// inexact one, and every one with `verify` on.
    pub qp_worst_kkt_residual: Option<f64>,
    /// Fraction of steps with some thrust at a limit.
    pub saturated_fraction: f64,
    /// Whether the run stopped early.
    pub diverged: bool,
    /// Why the run stopped early, if it did.
    pub diverged_reason: Option<String>,
    /// RMS position error over the last full period of a periodic reference (the second
    /// lap of a two-lap figure-8): disturbance rejection without the start-up transient.
    pub rms_position_error_last_lap_m: Option<f64>,
    /// Whole controller step times, µs: `prepare_us` + `feedback_us` of each step.
    pub step_us: Percentiles,
    /// Time of the work before the measurement (reference, linearisation, QP, and with
    /// the Riccati backend the backward recursion), µs.
    pub prepare_us: Percentiles,
    /// Time from the state estimate to the command, µs.
    pub feedback_us: Percentiles,
    /// Phase by phase, the p50 of each (see [`hexa_control::PhaseTimes`]).
    pub phases_p50_us: PhasePercentiles,
    /// Steps whose prepared work did not settle the answer (the Riccati active-set guess
    /// failed for the measured state: it solved again, guessing anew, then by the
    /// interior point if that fails); 0 for backends without such work.
    pub prepared_misses: usize,
    /// `feedback_us` of those steps.
    pub feedback_us_missed: Percentiles,
    /// Steps on which the terminal cost was solved again.
    pub terminal_solves: usize,
    /// Steps whose measured state was so far from the prediction that stage 0 was
    /// linearised again at it in the feedback (the first step; events).
    pub relinearised_steps: usize,
    /// Solver iterations per step (interior-point or ADMM iterations).
    pub qp_iterations: Percentiles,
    /// How often each fallback flew.
    pub fallbacks: FallbackCounts,
    /// Wall time of the run, s.
    pub wall_s: f64,
}

/// A run's log and summary.
#[derive(Debug, Clone)]
pub struct RunOutput {
    /// One row per control step.
    pub rows: Vec<LogRow>,
    /// The metrics.
    pub summary: Summary,
}

/// How a loop ended.
#[derive(Debug, Clone, PartialEq)]
pub struct LoopEnd {
    /// Why it stopped before the end, if it did.
    pub diverged_reason: Option<String>,
    /// Wall time, s.
    pub wall_s: f64,
}

/// The standard recorder: the log rows and the counts behind [`Summary`].
#[derive(Debug, Clone, Default)]
pub struct FlightRecorder {
    rows: Vec<LogRow>,
    qp_failures: usize,
    qp_inexact: usize,
    worst_kkt: Option<f64>,
    saturated: usize,
    fallbacks: FallbackCounts,
    solve: Vec<f64>,
    step_times: Vec<f64>,
    prepare_times: Vec<f64>,
    feedback_times: Vec<f64>,
    feedback_missed: Vec<f64>,
    relinearised: usize,
    phases: Vec<hexa_control::PhaseTimes>,
    iterations: Vec<f64>,
}

impl FlightRecorder {
    /// Room for `steps` control steps.
    #[must_use]
    pub fn with_capacity(steps: usize) -> Self {
        Self {
            rows: Vec::with_capacity(steps),
            solve: Vec::with_capacity(steps),
            step_times: Vec::with_capacity(steps),
            prepare_times: Vec::with_capacity(steps),
            feedback_times: Vec::with_capacity(steps),
            phases: Vec::with_capacity(steps),
            iterations: Vec::with_capacity(steps),
            ..Self::default()
        }
    }

    /// The summary and log of a run of `scenario` flown by `controller`, ended as `end`;
    /// `lap` is the reference's period, for the last-lap error.
    #[must_use]
    pub fn finish(
        self,
        scenario: &Scenario,
        controller: &dyn Controller,
        lap: Option<f64>,
        end: LoopEnd,
    ) -> RunOutput {
        let rows = &self.rows;
        let err = |r: &LogRow| {
            ((r.x[0] - r.reference[0]).powi(2)
                + (r.x[1] - r.reference[1]).powi(2)
                + (r.x[2] - r.reference[2]).powi(2))
            .sqrt()
        };
        let n = rows.len().max(1) as f64;
        let rms = (rows.iter().map(|r| err(r).powi(2)).sum::<f64>() / n).sqrt();
        let max = rows.iter().map(err).fold(0.0, f64::max);
        let fin = rows.last().map(err).unwrap_or(0.0);
        let yaw = (rows
            .iter()
            .map(|r| wrap_angle(r.x[PSI] - r.reference[3]).powi(2))
            .sum::<f64>()
            / n)
            .sqrt();
        let min_alt = rows.iter().map(|r| r.x[Z]).fold(f64::INFINITY, f64::min);
        let duration = scenario.duration();
        let last_lap = lap
            .filter(|l| *l <= duration && end.diverged_reason.is_none())
            .map(|l| {
                let from = duration - l - 1e-9;
                let tail: Vec<f64> = rows.iter().filter(|r| r.t >= from).map(err).collect();
                (tail.iter().map(|e| e * e).sum::<f64>() / tail.len().max(1) as f64).sqrt()
            });
        let period = scenario.steps_per_control() as f64 * scenario.dt();
        let summary = Summary {
            problem: scenario.name().to_string(),
            controller: controller.name().to_string(),
            solver: controller.backend().map(str::to_string),
            horizon: controller.horizon(),
            steps: rows.len(),
            duration_s: rows.len() as f64 * period,
            rms_position_error_m: rms,
            max_position_error_m: max,
            final_position_error_m: fin,
            rms_yaw_error_rad: yaw,
            min_altitude_m: if min_alt.is_finite() { min_alt } else { 0.0 },
            solve_us: Percentiles::of(&self.solve),
            qp_failures: self.qp_failures,
            qp_inexact: self.qp_inexact,
            qp_worst_kkt_residual: self.worst_kkt,
            saturated_fraction: self.saturated as f64 / n,
            diverged: end.diverged_reason.is_some(),
            diverged_reason: end.diverged_reason,
            rms_position_error_last_lap_m: last_lap,
            step_us: Percentiles::of(&self.step_times),
            prepare_us: Percentiles::of(&self.prepare_times),
            feedback_us: Percentiles::of(&self.feedback_times),
            phases_p50_us: PhasePercentiles::of(&self.phases),
            prepared_misses: self.feedback_missed.len(),
            feedback_us_missed: Percentiles::of(&self.feedback_missed),
            terminal_solves: self.phases.iter().filter(|p| p.terminal_solved).count(),
            relinearised_steps: self.relinearised,
            qp_iterations: Percentiles::of(&self.iterations),
            fallbacks: self.fallbacks,
            wall_s: end.wall_s,
        };
        RunOutput {
            rows: self.rows,
            summary,
        }
    }
}

impl Recorder for FlightRecorder {
    fn record(&mut self, s: &StepRecord<'_>) {
        let st = s.output.stats;
        if let Some(status) = st.qp_status {
            if !status.is_usable() {
                self.qp_failures += 1;
            }
            self.solve.push(st.solve_us);
            self.iterations.push(f64::from(st.iterations));
        }
        if st.qp_status.is_none() && st.fallback.is_some() {
            self.qp_failures += 1;
        }
        if st.fallback.is_none() && st.qp_status == Some(hexa_control::QpStatus::AlmostSolved) {
            self.qp_inexact += 1;
        }
        if let Some(r) = st.kkt_residual {
            self.worst_kkt = Some(self.worst_kkt.map_or(r, |w: f64| w.max(r)));
        }
        match st.fallback {
            Some(Fallback::ShiftedPlan) => self.fallbacks.shifted_plan += 1,
            Some(Fallback::Lqr) => self.fallbacks.lqr += 1,
            None => {}
        }
        self.saturated += usize::from(st.saturated);
        self.step_times.push(s.step_us);
        self.prepare_times.push(s.prepare_us);
        self.feedback_times.push(s.feedback_us);
        self.phases.push(st.phases);
        self.relinearised += usize::from(st.relinearised);
        if st.prepared_held == Some(false) {
            self.feedback_missed.push(s.feedback_us);
        }
        let r = &s.output.reference.x;
        self.rows.push(LogRow {
            t: s.t,
            x: *s.truth,
            reference: [r[0], r[1], r[2], r[PSI]],
            thrusts: s.output.thrusts,
            solve_us: st.solve_us,
            step_us: s.step_us,
        });
    }
}

/// Why a state is outside the model's domain, if it is.
fn out_of_domain(x: &State) -> Option<String> {
    if x.iter().any(|v| !v.is_finite()) {
        return Some("non-finite state".into());
    }
    if x[THETA].abs() >= DIVERGED_PITCH {
        return Some(format!(
            "pitch |theta| = {:.3} rad reached the limit of {DIVERGED_PITCH} rad",
            x[THETA].abs()
        ));
    }
    if x[Z] < 0.0 {
        return Some(format!("hit the ground (z = {:.3} m)", x[Z]));
    }
    None
}

/// A closed loop ready to fly: a scenario, a controller and the stages between them.
pub struct Simulation<'a> {
    scenario: &'a Scenario,
    controller: &'a mut dyn Controller,
    sensors: Box<dyn Sensors + 'a>,
    estimator: Box<dyn Estimator + 'a>,
    lap: Option<f64>,
}

impl<'a> Simulation<'a> {
    /// `controller` flying `scenario` on the true state, told the scenario's mean wind.
    ///
    /// # Errors
    /// [`ConfigError`] when the controller's horizon over the scenario's control steps
    /// is more MPC work than [`crate::scenario::MAX_STAGE_STEPS`].
    pub fn new(
        scenario: &'a Scenario,
        controller: &'a mut dyn Controller,
    ) -> Result<Self, ConfigError> {
        if let Some(h) = controller.horizon() {
            scenario.check_stage_steps(h)?;
        }
        controller.set_wind(scenario.disturbance().wind_e);
        Ok(Self {
            scenario,
            controller,
            sensors: Box::new(TrueState),
            estimator: Box::new(PassThrough),
            lap: None,
        })
    }

    /// The same with other sensors.
    #[must_use]
    pub fn with_sensors(mut self, sensors: impl Sensors + 'a) -> Self {
        self.sensors = Box::new(sensors);
        self
    }

    /// The same with another estimator.
    #[must_use]
    pub fn with_estimator(mut self, estimator: impl Estimator + 'a) -> Self {
        self.estimator = Box::new(estimator);
        self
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
    pub fn run(mut self, progress: &mut dyn FnMut(usize, usize)) -> RunOutput {
        let mut rec = FlightRecorder::with_capacity(self.scenario.control_steps());
        let end = self.fly(&mut rec, progress);
        rec.finish(self.scenario, self.controller, self.lap, end)
    }

    /// Flies the loop, handing every control step to `recorder`.
    pub fn fly(
        &mut self,
        recorder: &mut dyn Recorder,
        progress: &mut dyn FnMut(usize, usize),
    ) -> LoopEnd {
        let wall = Instant::now();
        let sc = self.scenario;
        let d = sc.disturbance();
        let mut plant = Plant::new(
            Model::new(sc.vehicle().clone()),
            sc.integrator(),
            *sc.initial(),
            Dryden::new(d.turbulence, d.seed),
        );
        plant.mean_wind_e = d.wind_e;
        plant.force_b = d.force_b;
        plant.moment_b = d.moment_b;
        let per = sc.steps_per_control();
        let dt = sc.dt();
        let rate = sc.control_rate();
        let total = sc.control_steps();
        let events = sc.events();
        let mut next_event = 0;
        let mut diverged_reason = None;
        let mut command = plant.thrusts;
        'control: for k in 0..total {
            // k / rate rather than k * period: exact decimals in the log (0.6, not 0.6000000000000001).
            let t = k as f64 / rate;
            while next_event < events.len() && events[next_event].at <= t + 1e-9 {
                match events[next_event].kind {
                    EventKind::RotorFailure(i) => {
                        plant.healthy[i] = false;
                        self.controller.rotor_failed(i);
                    }
                    EventKind::Wind(w) => plant.mean_wind_e = w,
                    EventKind::Force(f) => plant.force_b = f,
                    EventKind::Moment(m) => plant.moment_b = m,
                }
                next_event += 1;
            }
            if let Some(why) = out_of_domain(&plant.x) {
                diverged_reason = Some(format!("{why} at t = {t:.3} s"));
                break;
            }
            // Real-time split: what does not need the state is done before it is measured.
            let start = Instant::now();
            if let Err(e) = self.controller.prepare(t) {
                diverged_reason = Some(format!("controller stopped at t = {t:.3} s: {e}"));
                break;
            }
            let prepare_us = start.elapsed().as_secs_f64() * 1e6;
            let measurement = self.sensors.measure(t, &plant);
            let Some(estimate) = self.estimator.estimate(&measurement, &command) else {
                diverged_reason = Some(format!("the estimator has no state at t = {t:.3} s"));
                break;
            };
            let start = Instant::now();
            let out = match self.controller.step(t, &estimate) {
                Ok(o) => o,
                Err(e) => {
                    diverged_reason = Some(format!("controller stopped at t = {t:.3} s: {e}"));
                    break;
                }
            };
            let feedback_us = start.elapsed().as_secs_f64() * 1e6;
            recorder.record(&StepRecord {
                k,
                t,
                truth: &plant.x,
                estimate: &estimate,
                output: &out,
                step_us: prepare_us + feedback_us,
                prepare_us,
                feedback_us,
            });
            command = out.thrusts;
            for s in 0..per {
                if let Err(e) = plant.step(&command, dt) {
                    diverged_reason = Some(format!(
                        "model domain left at t = {:.3} s: {e}",
                        t + s as f64 * dt
                    ));
                    break 'control;
                }
                if let Some(why) = out_of_domain(&plant.x) {
                    diverged_reason =
                        Some(format!("{why} at t = {:.3} s", t + (s + 1) as f64 * dt));
                    break 'control;
                }
            }
            progress(k + 1, total);
        }
        LoopEnd {
            diverged_reason,
            wall_s: wall.elapsed().as_secs_f64(),
        }
    }
}
