//! `summary.json`: the run's metrics, and the sums they are made from.

use std::collections::BTreeMap;

use hexa_control::{BackendReport, SolvePath};
use hexa_estimation::SensorStats;
use hexa_model::{
    layout::{PHI, PSI, U},
    wrap_angle, State,
};
use serde::Serialize;

use super::exit::ExitReason;
use super::log::{EstimationRecord, LogRow};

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
    pub(super) fn of(phases: &[hexa_control::PhaseTimes]) -> Self {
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
            qp_update: p50(|p| backend_phases(p.backend)[0]),
            qp_backward: p50(|p| backend_phases(p.backend)[1]),
            qp_forward: p50(|p| backend_phases(p.backend)[2]),
            qp_solve: p50(|p| backend_phases(p.backend)[3]),
        }
    }
}

/// The backend's phases as the summary names them (`qp_update`, `qp_backward`,
/// `qp_forward`, `qp_solve`) from its report: a flat backend has the first and the last;
/// no backend, none.
fn backend_phases(report: Option<BackendReport>) -> [f64; 4] {
    match report {
        Some(BackendReport::Riccati(r)) => [r.update_us, r.backward_us, r.forward_us, r.solve_us],
        Some(BackendReport::Flat(f)) => [f.update_us, 0.0, 0.0, f.solve_us],
        None => [0.0; 4],
    }
}

/// The steps that took one path, and their whole-step times.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PathSteps {
    /// Steps.
    pub steps: usize,
    /// Their share of the run's steps.
    pub fraction: f64,
    /// Their whole-step times, µs.
    pub step_us: Percentiles,
    /// Their whole-step times over their solver iterations, µs: what one iteration
    /// costs with the step's fixed work spread over them (a deadline's `iteration_time`
    /// is this figure's p99, in s).
    pub us_per_iteration: Percentiles,
    /// The bound sides their answers held or left against the shifted plans they started
    /// from (`qp_active_changes`): how far the active set moved on those steps.
    pub active_changes: Percentiles,
}

impl PathSteps {
    fn of<const ROTORS: usize>(rows: &[&LogRow<ROTORS>], total: usize) -> Self {
        let times: Vec<f64> = rows.iter().map(|r| r.step_us).collect();
        let per_iteration: Vec<f64> = rows
            .iter()
            .filter_map(|r| {
                let n = r.qp_iterations.filter(|&n| n > 0)?;
                Some(r.step_us / f64::from(n))
            })
            .collect();
        let changes: Vec<f64> = rows
            .iter()
            .filter_map(|r| r.qp_active_changes.map(|n| n as f64))
            .collect();
        Self {
            steps: rows.len(),
            active_changes: Percentiles::of(&changes),
            fraction: rows.len() as f64 / total.max(1) as f64,
            step_us: Percentiles::of(&times),
            us_per_iteration: Percentiles::of(&per_iteration),
        }
    }
}

/// What the step times are explained by: the path each QP answer took. Paths no step
/// took are absent.
#[derive(Debug, Clone, PartialEq, Serialize, Default)]
pub struct PathSummary {
    /// Per [`SolvePath::name`], the steps that took it.
    pub paths: BTreeMap<&'static str, PathSteps>,
}

impl PathSummary {
    pub(super) fn of<const ROTORS: usize>(rows: &[LogRow<ROTORS>]) -> Self {
        let mut paths = BTreeMap::new();
        for path in SolvePath::ALL {
            let on: Vec<&LogRow<ROTORS>> =
                rows.iter().filter(|r| r.qp_path == Some(path)).collect();
            if !on.is_empty() {
                paths.insert(path.name(), PathSteps::of(&on, rows.len()));
            }
        }
        Self { paths }
    }
}

/// The slowest step of a run.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct WorstStep {
    /// Its time, s.
    pub t: f64,
    /// Its whole-step time, µs.
    pub step_us: f64,
    /// How its QP's answer was reached ([`SolvePath::name`]).
    pub path: Option<&'static str>,
    /// Its solver's iterations.
    pub iterations: Option<u32>,
}

impl WorstStep {
    pub(super) fn of<const ROTORS: usize>(rows: &[LogRow<ROTORS>]) -> Option<Self> {
        let r = rows.iter().max_by(|a, b| a.step_us.total_cmp(&b.step_us))?;
        Some(Self {
            t: r.t,
            step_us: r.step_us,
            path: r.qp_path.map(SolvePath::name),
            iterations: r.qp_iterations,
        })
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
    /// (`AlmostSolved`, OSQP's `SolvedInaccurate`), a deadline's stops apart.
    pub qp_inexact: usize,
    /// The largest KKT residual (from the QP data) of an answer that was checked: every
    /// inexact one, and every one with `verify` on.
    pub qp_worst_kkt_residual: Option<f64>,
    /// The iterations a solve may take before the step's deadline (`deadline` over
    /// `iteration_time`); `None` without a deadline.
    pub iteration_budget: Option<u32>,
    /// Steps whose solve stopped at that budget and flew its best iterate, projected into
    /// their thrust and slew bounds: every stop there, whatever the iterate's status (one
    /// within the reduced tolerances too; not counted in `qp_failures` nor `qp_inexact`).
    pub deadline_exits: usize,
    /// The largest KKT residual (from the QP data) of those iterates: how far from
    /// optimal the worst one flown was.
    pub deadline_worst_kkt_residual: Option<f64>,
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
    /// above [`SLACK_ACTIVE`](super::SLACK_ACTIVE)).
    pub slack_active_steps: usize,
    /// The largest planned violation of a soft bound (slack) over the run, in its unit
    /// (rad for tilt); `None` without soft bounds.
    pub max_slack: Option<f64>,
    /// Whether the run stopped early.
    pub diverged: bool,
    /// Why the run stopped early, if it did (in `summary.json`, its text).
    pub diverged_reason: Option<ExitReason>,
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
    /// Steps on which the terminal cost was updated (the MPC's: every step).
    pub terminal_solves: usize,
    /// Per way the QP's answers were reached (`held`, `active_set`, `interior_point`,
    /// `admm`), the steps that took it and their whole-step times.
    pub solve_paths: PathSummary,
    /// The slowest step: when, how long, and what it ran.
    pub worst_step: Option<WorstStep>,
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
    /// lacks (see [`Plant::lumped_disturbance`](crate::plant::Plant::lumped_disturbance)), N; `None` for an estimator without a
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
    pub(super) fn of(s: &SensorStats) -> Self {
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
pub(super) struct EstimationSums {
    /// Filter periods per control step (from the fused times' spacing).
    pub(super) periods_per_step: f64,
    pub(super) last_fused_t: Option<f64>,
    pub(super) steps: usize,
    pub(super) horizon_s: f64,
    pub(super) position: f64,
    pub(super) velocity: f64,
    pub(super) attitude: f64,
    pub(super) fused: usize,
    pub(super) force: f64,
    pub(super) moment: f64,
    pub(super) nees: f64,
    pub(super) nees_count: usize,
    pub(super) times: Vec<f64>,
    pub(super) loop_times: Vec<f64>,
}

impl EstimationSums {
    pub(super) fn add(&mut self, t: f64, step_us: f64, truth: &State, e: &EstimationRecord<'_>) {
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

    pub(super) fn summary(&self, sensors: &[SensorStats]) -> EstimationSummary {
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
