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

use std::time::Instant;

use std::collections::VecDeque;

use hexa_control::{ConfigError, ControlOutput, Controller, Fallback, QpStatus};
use hexa_estimation::{
    Estimate, Estimator, Fused, PassThrough, Reading, ReadingError, SensorStats,
};
use hexa_model::{
    layout::{PHI, PSI, THETA, U, Z},
    wrap_angle, Actuator, Model, State, Thrusts, Timeline, NU,
};
use serde::Serialize;

use crate::plant::Plant;
use crate::scenario::{EventKind, Scenario};
use crate::sensors::{Sensors, TrueState};
use crate::turbulence::Dryden;

/// Pitch beyond which a run counts as diverged, rad (docs/model.md).
pub const DIVERGED_PITCH: f64 = 1.5;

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
    /// What the estimator gave, when it is more than the measured state.
    pub estimation: Option<EstimationRecord<'a>>,
    /// Which of the plant's rotors work.
    pub working: [bool; NU],
}

/// An estimator's step, for the recorder.
#[derive(Debug, Clone, Copy)]
pub struct EstimationRecord<'a> {
    /// The estimate flown on, with its fused part.
    pub estimate: &'a Estimate,
    /// The fused estimate, and the plant's state and equivalent disturbance (body force,
    /// body moment) at its time, if the loop still had them.
    pub fused_truth: Option<(&'a Fused, &'a State, [f64; 6])>,
    /// Wall time of the estimator's step, µs.
    pub estimate_us: f64,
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
    /// The estimate, when an estimator flew.
    pub estimate: Option<EstimateRow>,
    /// The QP's outcome, if the controller solved one.
    pub qp_status: Option<QpStatus>,
    /// The fallback flown instead of this step's answer, if one was.
    pub fallback: Option<Fallback>,
    /// Which of the plant's rotors work.
    pub working: [bool; NU],
    /// Which commands were clipped to the rotors' limits ([`hexa_control::Clip::cut`]).
    pub clipped: [bool; NU],
}

/// The estimator's columns of a log row.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EstimateRow {
    /// The state the controller flew on.
    pub x: State,
    /// Body force (B, N) and moment (B, N m) estimates.
    pub disturbance: [f64; 6],
    /// Standard deviations of position (m) and attitude (rad) of the fused estimate.
    pub sigma: [f64; 6],
    /// Standard deviations of the force and moment estimates.
    pub disturbance_sigma: [f64; 6],
    /// The lumped body force and moment the estimator's model lacks at the fused
    /// estimate's time ([`Plant::lumped_disturbance`]; NaN where the loop no longer had it).
    pub disturbance_truth: [f64; 6],
}

/// The log's column names, in order: t, the states, the reference, the thrusts, `solve_us`, `step_us`.
#[must_use]
pub fn log_header() -> Vec<&'static str> {
    let mut h = vec!["t"];
    h.extend(hexa_model::STATE_NAMES);
    h.extend(["x_ref", "y_ref", "z_ref", "psi_ref"]);
    h.extend(hexa_model::THRUST_NAMES);
    h.extend(["solve_us", "step_us"]);
    h
}

/// The columns an estimator adds after [`log_header`]'s: the estimated states
/// (`x_est` … `r_est`), disturbance (`Fx_est` … `Mz_est`), the σ of position and
/// attitude (`sigma_x` … `sigma_psi`) and of the disturbance (`sigma_Fx` … `sigma_Mz`),
/// and the plant's equivalent disturbance at the fused time (`Fx_true` … `Mz_true`).
#[must_use]
pub fn estimate_header() -> Vec<&'static str> {
    vec![
        "x_est",
        "y_est",
        "z_est",
        "u_est",
        "v_est",
        "w_est",
        "phi_est",
        "theta_est",
        "psi_est",
        "p_est",
        "q_est",
        "r_est",
        "Fx_est",
        "Fy_est",
        "Fz_est",
        "Mx_est",
        "My_est",
        "Mz_est",
        "sigma_x",
        "sigma_y",
        "sigma_z",
        "sigma_phi",
        "sigma_theta",
        "sigma_psi",
        "sigma_Fx",
        "sigma_Fy",
        "sigma_Fz",
        "sigma_Mx",
        "sigma_My",
        "sigma_Mz",
        "Fx_true",
        "Fy_true",
        "Fz_true",
        "Mx_true",
        "My_true",
        "Mz_true",
    ]
}

/// The columns that end every log row, after the numbers: what happened at the step, as
/// words ([`LogRow::flags`]).
pub const FLAG_HEADER: [&str; 4] = ["qp_status", "flown", "rotors", "clipped"];

/// Rotors as the digits of those set (`"12456"`), `-` for none.
fn rotor_digits(set: &[bool; NU]) -> String {
    let s: String = (0..NU)
        .filter(|&i| set[i])
        .map(|i| char::from_digit(i as u32 + 1, 10).unwrap_or('?'))
        .collect();
    if s.is_empty() {
        "-".into()
    } else {
        s
    }
}

impl LogRow {
    /// The step's [`FLAG_HEADER`] columns: the QP's status (`solved`, `almost_solved`,
    /// `max_iterations`, …; `-` without a QP), what flew (`plan`, or the fallback:
    /// `shifted-plan`, `lqr`), the working rotors and the clipped ones as digits.
    #[must_use]
    pub fn flags(&self) -> [String; 4] {
        [
            self.qp_status.map_or("-", QpStatus::name).to_string(),
            self.fallback.map_or("plan", Fallback::name).to_string(),
            rotor_digits(&self.working),
            rotor_digits(&self.clipped),
        ]
    }

    /// The row's values in [`log_header`] order, then [`estimate_header`]'s if it has
    /// an estimate.
    #[must_use]
    pub fn values(&self) -> Vec<f64> {
        let mut v = Vec::with_capacity(63);
        v.push(self.t);
        v.extend(self.x.iter());
        v.extend(self.reference);
        v.extend(self.thrusts.iter());
        v.push(self.solve_us);
        v.push(self.step_us);
        if let Some(e) = &self.estimate {
            v.extend(e.x.iter());
            v.extend(e.disturbance);
            v.extend(e.sigma);
            v.extend(e.disturbance_sigma);
            v.extend(e.disturbance_truth);
        }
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
/// [`hexa_control::PhaseTimes`]: reference, linearise, terminal and `qp_prepare` before
/// the measurement, `qp_feedback` and verify after it; the last four are parts of the
/// two `qp_` phases).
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
    /// Inside `qp_prepare`: the backend taking the values.
    pub qp_update: f64,
    /// Inside `qp_prepare`: Riccati's backward recursion for the active-set guess.
    pub qp_backward: f64,
    /// Inside `qp_feedback`: Riccati's forward pass from the measured state.
    pub qp_forward: f64,
    /// Inside `qp_feedback`: the iterative solve (interior point or ADMM), where there is
    /// one; its median is 0 where the prepared guess holds on most steps.
    pub qp_solve: f64,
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
            qp_update: p50(|p| p.qp_update_us),
            qp_backward: p50(|p| p.qp_backward_us),
            qp_forward: p50(|p| p.qp_forward_us),
            qp_solve: p50(|p| p.qp_solve_us),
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

/// `summary.json`: the keys of docs/cli.md.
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
    /// Fraction of steps whose command was clipped: some rotor asked for more (or less)
    /// than it can give and was cut to its limit. A plan at a limit, as an MPC makes
    /// one, is not clipped; nor is a failed rotor held at zero.
    pub saturated_fraction: f64,
    /// Fraction of steps with some working rotor at a limit, planned or clipped.
    pub at_limit_fraction: f64,
    /// The events of the run that happened before it ended, in time order.
    pub events: Vec<EventRecord>,
    /// Largest roll or pitch flown (true state), rad.
    pub max_tilt_rad: f64,
    /// Steps whose answer flown violates a soft bound somewhere in its plan (a slack
    /// above [`SLACK_ACTIVE`]).
    pub slack_active_steps: usize,
    /// The largest planned violation of a soft bound (slack) over the run, in its unit
    /// (rad for tilt); `None` without soft bounds.
    pub max_slack: Option<f64>,
    /// Whether the run stopped early.
    pub diverged: bool,
    /// Why the run stopped early, if it did.
    pub diverged_reason: Option<String>,
    /// RMS position error over the last full period of a periodic reference (the second
    /// lap of a two-lap figure-8): disturbance rejection without the start-up transient.
    pub rms_position_error_last_lap_m: Option<f64>,
    /// RMS position error over the second half of the run, m: the settled figure, the
    /// catch-up from the start over (`None` for a run that stopped early).
    pub rms_position_error_second_half_m: Option<f64>,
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
    /// Stage linearisations and ZOHs computed over the flight (of N per step: the others
    /// were kept, their points not having moved; see `linearisation_reuse`).
    pub stages_linearised: usize,
    /// Steps whose measured state was so far from the prediction that stage 0 was
    /// linearised again at it in the feedback (the first step; events).
    pub relinearised_steps: usize,
    /// Solver iterations per step (interior-point or ADMM iterations).
    pub qp_iterations: Percentiles,
    /// How often each fallback flew.
    pub fallbacks: FallbackCounts,
    /// The estimator's figures, when one flew (absent with the ideal measurement).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub estimation: Option<EstimationSummary>,
    /// Wall time of the run, s.
    pub wall_s: f64,
}

/// An event that happened, as the summary names it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EventRecord {
    /// When, s.
    pub at: f64,
    /// What, in words ([`crate::EventKind::describe`]).
    pub what: String,
}

/// How well the state and disturbance were estimated.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EstimationSummary {
    /// How far the fused estimate lags the control step (the delayed horizon), s.
    pub horizon_s: f64,
    /// RMS of the position error of the state flown on, m.
    pub rms_position_error_m: f64,
    /// RMS of its body-velocity error, m/s.
    pub rms_velocity_error_m_s: f64,
    /// RMS of its attitude error (Euler angles, yaw wrapped), rad.
    pub rms_attitude_error_rad: f64,
    /// RMS of the fused body-force error against the lumped force the estimator's model
    /// lacks (see [`Plant::lumped_disturbance`]), N; `None` for an estimator without a
    /// fused estimate (the disturbance observer).
    pub rms_force_error_n: Option<f64>,
    /// RMS of the fused body-moment error, N m, likewise.
    pub rms_moment_error_nm: Option<f64>,
    /// Mean NEES of the fused twelve vehicle states against the truth at its time
    /// (χ² of 12 degrees of freedom when consistent: mean 12); `None` without a fused
    /// estimate and its covariance.
    pub mean_nees: Option<f64>,
    /// Its degrees of freedom.
    pub nees_dof: usize,
    /// Per sensor: readings fused, refused by the gate, too late, and the mean NIS.
    pub sensors: Vec<SensorSummary>,
    /// Wall time of the estimator's work per control step, µs.
    pub estimate_us: Percentiles,
    /// The estimator's work per filter period (prediction and the fusion of its
    /// readings, one averaged IMU reading among them), µs: `estimate_us` over the periods
    /// of a control step.
    pub estimate_us_per_period_p50: f64,
    /// The whole step with the estimator: prepare, estimate, feedback, µs.
    pub step_with_estimate_us: Percentiles,
}

/// One sensor's line of [`EstimationSummary`].
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SensorSummary {
    /// The sensor.
    pub sensor: String,
    /// Readings fused.
    pub fused: usize,
    /// Readings refused by the χ² gate.
    pub rejected: usize,
    /// Readings too late for the delayed horizon.
    pub late: usize,
    /// Readings fused although the gate refused them, after ten refusals in a row.
    pub forced: usize,
    /// Mean NIS of the fused readings.
    pub mean_nis: Option<f64>,
    /// Degrees of freedom of each reading's NIS.
    pub nis_dof: usize,
}

impl SensorSummary {
    fn of(s: &SensorStats) -> Self {
        Self {
            sensor: s.kind.name().to_string(),
            fused: s.fused,
            rejected: s.rejected,
            late: s.late,
            forced: s.forced,
            mean_nis: s.mean_nis(),
            nis_dof: s.kind.dim(),
        }
    }
}

/// Running sums of the estimation errors.
#[derive(Debug, Clone, Default)]
struct EstimationSums {
    /// Filter periods per control step (from the fused times' spacing).
    periods_per_step: f64,
    last_fused_t: Option<f64>,
    steps: usize,
    horizon_s: f64,
    position: f64,
    velocity: f64,
    attitude: f64,
    fused: usize,
    force: f64,
    moment: f64,
    nees: f64,
    nees_count: usize,
    times: Vec<f64>,
    loop_times: Vec<f64>,
}

impl EstimationSums {
    fn add(&mut self, t: f64, step_us: f64, truth: &State, e: &EstimationRecord<'_>) {
        self.loop_times.push(step_us + e.estimate_us);
        let mut err = e.estimate.state - truth;
        err[PSI] = wrap_angle(err[PSI]);
        let n2 = |i: usize| err.fixed_rows::<3>(i).norm_squared();
        self.steps += 1;
        self.position += n2(0);
        self.velocity += n2(U);
        self.attitude += n2(PHI);
        self.times.push(e.estimate_us);
        if let Some((fused, x_true, d_true)) = e.fused_truth {
            self.horizon_s = self.horizon_s.max(t - fused.t);
            if let Some(last) = self.last_fused_t {
                self.periods_per_step = self.periods_per_step.max((fused.t - last) / fused.period);
            }
            self.last_fused_t = Some(fused.t);
            self.fused += 1;
            let d = fused.disturbance;
            self.force += (0..3).map(|k| (d[k] - d_true[k]).powi(2)).sum::<f64>();
            self.moment += (3..6).map(|k| (d[k] - d_true[k]).powi(2)).sum::<f64>();
            let mut ef = fused.state - x_true;
            ef[PSI] = wrap_angle(ef[PSI]);
            if let Some(ch) = fused.cov.cholesky() {
                self.nees += ef.dot(&ch.solve(&ef));
                self.nees_count += 1;
            }
        }
    }

    fn summary(&self, sensors: &[SensorStats]) -> EstimationSummary {
        let rms = |s: f64, n: usize| (s / n.max(1) as f64).sqrt();
        EstimationSummary {
            horizon_s: self.horizon_s,
            rms_position_error_m: rms(self.position, self.steps),
            rms_velocity_error_m_s: rms(self.velocity, self.steps),
            rms_attitude_error_rad: rms(self.attitude, self.steps),
            rms_force_error_n: (self.fused > 0).then(|| rms(self.force, self.fused)),
            rms_moment_error_nm: (self.fused > 0).then(|| rms(self.moment, self.fused)),
            mean_nees: (self.nees_count > 0).then(|| self.nees / self.nees_count as f64),
            nees_dof: hexa_model::NX,
            sensors: sensors.iter().map(SensorSummary::of).collect(),
            estimate_us: Percentiles::of(&self.times),
            estimate_us_per_period_p50: Percentiles::of(&self.times).p50
                / self.periods_per_step.max(1.0),
            step_with_estimate_us: Percentiles::of(&self.loop_times),
        }
    }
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

/// A slack above this (in its bound's unit: 1e-6 rad for tilt) counts as a violation:
/// three orders above the interior points' answers for an inactive soft bound.
pub const SLACK_ACTIVE: f64 = 1e-6;

/// The standard recorder: the log rows and the counts behind [`Summary`].
#[derive(Debug, Clone, Default)]
pub struct FlightRecorder {
    rows: Vec<LogRow>,
    qp_failures: usize,
    qp_inexact: usize,
    worst_kkt: Option<f64>,
    clipped: usize,
    at_limit: usize,
    fallbacks: FallbackCounts,
    solve: Vec<f64>,
    step_times: Vec<f64>,
    prepare_times: Vec<f64>,
    feedback_times: Vec<f64>,
    feedback_missed: Vec<f64>,
    relinearised: usize,
    slack_active: usize,
    max_slack: Option<f64>,
    phases: Vec<hexa_control::PhaseTimes>,
    iterations: Vec<f64>,
    estimation: Option<EstimationSums>,
    sensors: Vec<SensorStats>,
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

    /// The estimator's own counts, for the summary (call before [`FlightRecorder::finish`]).
    pub fn set_sensor_stats(&mut self, stats: Vec<SensorStats>) {
        self.sensors = stats;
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
        // The settled figure: the second half of a run that flew to its end, where the
        // catch-up from the start is over.
        let second_half = end.diverged_reason.is_none().then(|| {
            let half = &rows[rows.len() / 2..];
            (half.iter().map(|r| err(r).powi(2)).sum::<f64>() / half.len().max(1) as f64).sqrt()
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
            saturated_fraction: self.clipped as f64 / n,
            at_limit_fraction: self.at_limit as f64 / n,
            events: scenario
                .events()
                .iter()
                .filter(|e| rows.last().is_some_and(|r| e.at <= r.t + 1e-9))
                .map(|e| EventRecord {
                    at: e.at,
                    what: e.kind.describe(),
                })
                .collect(),
            max_tilt_rad: rows
                .iter()
                .map(|r| r.x[PHI].abs().max(r.x[THETA].abs()))
                .fold(0.0, f64::max),
            slack_active_steps: self.slack_active,
            max_slack: self.max_slack,
            diverged: end.diverged_reason.is_some(),
            diverged_reason: end.diverged_reason,
            rms_position_error_last_lap_m: last_lap,
            rms_position_error_second_half_m: second_half,
            step_us: Percentiles::of(&self.step_times),
            prepare_us: Percentiles::of(&self.prepare_times),
            feedback_us: Percentiles::of(&self.feedback_times),
            phases_p50_us: PhasePercentiles::of(&self.phases),
            prepared_misses: self.feedback_missed.len(),
            feedback_us_missed: Percentiles::of(&self.feedback_missed),
            terminal_solves: self.phases.iter().filter(|p| p.terminal_solved).count(),
            stages_linearised: self.phases.iter().map(|p| p.stages_linearised).sum(),
            relinearised_steps: self.relinearised,
            qp_iterations: Percentiles::of(&self.iterations),
            fallbacks: self.fallbacks,
            estimation: self.estimation.as_ref().map(|e| e.summary(&self.sensors)),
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
        self.clipped += usize::from(st.clipped.iter().any(|&c| c));
        self.at_limit += usize::from(st.saturated);
        self.step_times.push(s.step_us);
        self.prepare_times.push(s.prepare_us);
        self.feedback_times.push(s.feedback_us);
        self.phases.push(st.phases);
        self.relinearised += usize::from(st.relinearised);
        if let Some(slack) = st.max_slack {
            self.slack_active += usize::from(slack > SLACK_ACTIVE);
            self.max_slack = Some(self.max_slack.map_or(slack, |m: f64| m.max(slack)));
        }
        if st.prepared_held == Some(false) {
            self.feedback_missed.push(s.feedback_us);
        }
        let estimate = s.estimation.map(|e| {
            self.estimation
                .get_or_insert_with(|| EstimationSums {
                    times: Vec::with_capacity(self.rows.capacity()),
                    loop_times: Vec::with_capacity(self.rows.capacity()),
                    ..EstimationSums::default()
                })
                .add(s.t, s.step_us, s.truth, &e);
            let est = e.estimate;
            let (disturbance, sigma, disturbance_sigma) = match &est.fused {
                Some(f) => {
                    let sd = |i: usize| f.cov[(i, i)].max(0.0).sqrt();
                    let sigma = [sd(0), sd(1), sd(2), sd(PHI), sd(PHI + 1), sd(PSI)];
                    (f.disturbance, sigma, f.disturbance_sigma)
                }
                None => ([0.0; 6], [0.0; 6], [0.0; 6]),
            };
            EstimateRow {
                x: est.state,
                disturbance,
                sigma,
                disturbance_sigma,
                disturbance_truth: e.fused_truth.map_or([f64::NAN; 6], |f| f.2),
            }
        });
        let r = &s.output.reference.x;
        self.rows.push(LogRow {
            t: s.t,
            x: *s.truth,
            reference: [r[0], r[1], r[2], r[PSI]],
            thrusts: s.output.thrusts,
            solve_us: st.solve_us,
            step_us: s.step_us,
            estimate,
            qp_status: st.qp_status,
            fallback: st.fallback,
            working: s.working,
            clipped: st.clipped,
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
fn sample(sensors: &mut dyn Sensors, t: f64, plant: &Plant, in_flight: &mut Vec<Reading>) {
    sensors.sample(t, plant, &mut |r| in_flight.push(r));
}

/// Hands `estimator` the readings that have arrived by `t`, in the order taken.
fn deliver(
    estimator: &mut dyn Estimator,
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
            estimator: Box::new(PassThrough::default()),
            estimating: false,
            lap: None,
            delay: 0.0,
        })
    }

    /// The same with other sensors.
    #[must_use]
    pub fn with_sensors(mut self, sensors: impl Sensors + 'a) -> Self {
        self.sensors = Box::new(sensors);
        self
    }

    /// The same with an estimator: the controller flies on its estimate, and where it
    /// estimates a disturbance, assumes that in place of the mean wind it was told.
    #[must_use]
    pub fn with_estimator(mut self, estimator: impl Estimator + 'a) -> Self {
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
    pub fn run(mut self, progress: &mut dyn FnMut(usize, usize)) -> RunOutput {
        let mut rec = FlightRecorder::with_capacity(self.scenario.control_steps());
        let end = self.fly(&mut rec, progress);
        rec.set_sensor_stats(self.estimator.sensor_stats());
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
        plant.thrusts = sc.initial_thrusts();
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
        // Readings on their way (taken, not yet arrived), and the recent truth.
        let mut in_flight: Vec<Reading> = Vec::with_capacity(4096);
        let kept = if self.estimating {
            (TRUTH_KEPT_S / dt).ceil() as usize + 2
        } else {
            0
        };
        let mut past: VecDeque<Past> = VecDeque::with_capacity(kept);
        // The estimate's disturbance is judged against what the estimator's own model
        // lacks (with the wind it was told), not against the plant's loads alone: a mass
        // error it estimates correctly is then no error.
        let judge = self.estimator.model().unwrap_or(&plant.model).clone();
        let told_wind = self
            .estimator
            .disturbance()
            .map_or_else(nalgebra::Vector3::zeros, |d| d.wind_e);
        // The commands sent and when each acts (the delay later). The plant integrates its
        // own rotors' lag, so this timeline has none: what it gives is what they follow.
        let p = &sc.vehicle().params;
        let actuator = Actuator::immediate(p.t_min, p.t_max, rate).with_delay(self.delay);
        let mut acting = Timeline::new(actuator, plant.thrusts, 0.0);
        let remember = |t: f64, plant: &Plant, past: &mut VecDeque<Past>| {
            if kept == 0 {
                return;
            }
            if past.len() == kept {
                past.pop_front();
            }
            let disturbance = plant
                .lumped_disturbance(&judge, &told_wind)
                .unwrap_or([f64::NAN; 6]);
            past.push_back(Past {
                t,
                x: plant.x,
                disturbance,
            });
        };
        let refused = |t: f64, e: ReadingError| {
            format!("the estimator refused a reading at t = {t:.3} s: {e}")
        };
        sample(self.sensors.as_mut(), 0.0, &plant, &mut in_flight);
        if let Err(e) = deliver(self.estimator.as_mut(), 0.0, &mut in_flight) {
            return LoopEnd {
                diverged_reason: Some(refused(0.0, e)),
                wall_s: wall.elapsed().as_secs_f64(),
            };
        }
        remember(0.0, &plant, &mut past);
        'control: for k in 0..total {
            // k / rate rather than k * period: exact decimals in the log (0.6, not 0.6000000000000001).
            let t = k as f64 / rate;
            while next_event < events.len() && events[next_event].at <= t + 1e-9 {
                match events[next_event].kind {
                    EventKind::RotorFailure(i) => {
                        plant.healthy[i] = false;
                        acting.fail(t, i);
                        self.controller.rotor_failed(i);
                        self.estimator.rotor_failed(t, i);
                    }
                    EventKind::Wind(w) => plant.mean_wind_e = w,
                    EventKind::Force(f) => plant.force_b = f,
                    EventKind::Moment(m) => plant.moment_b = m,
                    EventKind::SensorOutage(s) => self.sensors.set_available(s, false),
                    EventKind::SensorResume(s) => self.sensors.set_available(s, true),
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
            let start = Instant::now();
            let Some(estimate) = self.estimator.estimate(t) else {
                diverged_reason = Some(format!("the estimator has no state at t = {t:.3} s"));
                break;
            };
            let estimate_us = start.elapsed().as_secs_f64() * 1e6;
            let start = Instant::now();
            let out = match self.controller.step(t, &estimate.state) {
                Ok(o) => o,
                Err(e) => {
                    diverged_reason = Some(format!("controller stopped at t = {t:.3} s: {e}"));
                    break;
                }
            };
            let feedback_us = start.elapsed().as_secs_f64() * 1e6;
            let fused_truth = estimate.fused.as_ref().and_then(|f| {
                past.iter()
                    .rev()
                    .find(|p| (p.t - f.t).abs() < 0.5 * dt)
                    .map(|p| (f, &p.x, p.disturbance))
            });
            recorder.record(&StepRecord {
                k,
                t,
                truth: &plant.x,
                estimate: &estimate.state,
                output: &out,
                step_us: prepare_us + feedback_us,
                prepare_us,
                feedback_us,
                estimation: self.estimating.then_some(EstimationRecord {
                    estimate: &estimate,
                    fused_truth,
                    estimate_us,
                }),
                working: plant.healthy,
            });
            let command = out.thrusts;
            self.estimator.command(t, &command);
            acting.forget_before(t);
            acting.send(t, &command);
            // What the estimator found holds from the controller's next step on: its
            // prepared work for this one stays valid.
            if let Some(d) = &estimate.disturbance {
                self.controller.set_disturbance(d);
            }
            for s in 0..per {
                let step_start = (k * per + s) as f64 * dt;
                if let Err(e) = plant.step(&acting.target_at(step_start), dt) {
                    diverged_reason = Some(format!(
                        "model domain left at t = {:.3} s: {e}",
                        t + s as f64 * dt
                    ));
                    break 'control;
                }
                let ts = (k * per + s + 1) as f64 * dt;
                if let Some(why) = out_of_domain(&plant.x) {
                    diverged_reason = Some(format!("{why} at t = {ts:.3} s"));
                    break 'control;
                }
                sample(self.sensors.as_mut(), ts, &plant, &mut in_flight);
                if let Err(e) = deliver(self.estimator.as_mut(), ts, &mut in_flight) {
                    diverged_reason = Some(refused(ts, e));
                    break 'control;
                }
                remember(ts, &plant, &mut past);
            }
            progress(k + 1, total);
        }
        LoopEnd {
            diverged_reason,
            wall_s: wall.elapsed().as_secs_f64(),
        }
    }
}
