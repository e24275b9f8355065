//! The recorder every run uses: the log rows, and the summary when the loop ends.

use hexa_control::{Controller, Fallback};
use hexa_estimation::SensorStats;
use hexa_model::layout::{PHI, PSI, THETA, Z};
use hexa_model::{wrap_angle, NU};

use super::exit::ExitReason;
use super::log::{EstimateRow, LogRow, Recorder, StepRecord};
use super::summary::{
    EstimationSums, EventRecord, FallbackCounts, PathSummary, Percentiles, PhasePercentiles,
    Summary, WorstStep,
};
use crate::scenario::Scenario;

/// A run's log and summary.
#[derive(Debug, Clone)]
pub struct RunOutput<const ROTORS: usize = NU> {
    /// One row per control step.
    pub rows: Vec<LogRow<ROTORS>>,
    /// The metrics.
    pub summary: Summary,
}

/// How a loop ended.
#[derive(Debug, Clone, PartialEq)]
pub struct LoopEnd {
    /// Why it stopped before the end, if it did.
    pub exit: Option<ExitReason>,
    /// Wall time, s.
    pub wall_s: f64,
}

/// A slack above this (in its bound's unit: 1e-6 rad for tilt) counts as a violation:
/// three orders above the interior points' answers for an inactive soft bound.
pub const SLACK_ACTIVE: f64 = 1e-6;

/// The standard recorder: the log rows and the counts behind [`Summary`].
#[derive(Debug, Clone, Default)]
pub struct FlightRecorder<const ROTORS: usize = NU> {
    rows: Vec<LogRow<ROTORS>>,
    qp_failures: usize,
    qp_inexact: usize,
    worst_kkt: Option<f64>,
    deadline_exits: usize,
    deadline_worst_kkt: Option<f64>,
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

impl<const ROTORS: usize> FlightRecorder<ROTORS> {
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
        scenario: &Scenario<ROTORS>,
        controller: &dyn Controller<ROTORS>,
        lap: Option<f64>,
        end: LoopEnd,
    ) -> RunOutput<ROTORS> {
        let rows = &self.rows;
        let err = |r: &LogRow<ROTORS>| {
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
            .filter(|l| *l <= duration && end.exit.is_none())
            .map(|l| {
                let from = duration - l - 1e-9;
                let tail: Vec<f64> = rows.iter().filter(|r| r.t >= from).map(err).collect();
                (tail.iter().map(|e| e * e).sum::<f64>() / tail.len().max(1) as f64).sqrt()
            });
        // The settled figure: the second half of a run that flew to its end, where the
        // catch-up from the start is over.
        let second_half = end.exit.is_none().then(|| {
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
            iteration_budget: controller.iteration_budget(),
            deadline_exits: self.deadline_exits,
            deadline_worst_kkt_residual: self.deadline_worst_kkt,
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
            diverged: end.exit.is_some(),
            diverged_reason: end.exit,
            rms_position_error_last_lap_m: last_lap,
            rms_position_error_second_half_m: second_half,
            step_us: Percentiles::of(&self.step_times),
            prepare_us: Percentiles::of(&self.prepare_times),
            feedback_us: Percentiles::of(&self.feedback_times),
            phases_p50_us: PhasePercentiles::of(&self.phases),
            prepared_misses: self.feedback_missed.len(),
            feedback_us_missed: Percentiles::of(&self.feedback_missed),
            terminal_solves: self.phases.iter().filter(|p| p.terminal_solved).count(),
            solve_paths: PathSummary::of(rows),
            worst_step: WorstStep::of(rows),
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

impl<const ROTORS: usize> Recorder<ROTORS> for FlightRecorder<ROTORS> {
    fn record(&mut self, s: &StepRecord<'_, ROTORS>) {
        let st = s.output.stats;
        if let Some(status) = st.qp_status {
            if !(status.is_usable() || st.deadline_exit) {
                self.qp_failures += 1;
            }
            self.solve.push(st.solve_us);
            self.iterations.push(f64::from(st.iterations));
        }
        if st.qp_status.is_none() && st.fallback.is_some() {
            self.qp_failures += 1;
        }
        // A stop at the deadline's budget is counted as that, whatever its status.
        let inexact = st.qp_status == Some(hexa_control::QpStatus::AlmostSolved);
        if st.fallback.is_none() && inexact && !st.deadline_exit {
            self.qp_inexact += 1;
        }
        let worst = |w: Option<f64>, r: f64| Some(w.map_or(r, |w: f64| w.max(r)));
        self.deadline_exits += usize::from(st.deadline_exit);
        if let Some(r) = st.kkt_residual {
            if st.deadline_exit {
                self.deadline_worst_kkt = worst(self.deadline_worst_kkt, r);
            } else {
                self.worst_kkt = worst(self.worst_kkt, r);
            }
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
        if st.phases.backend.and_then(|b| b.prepared_held()) == Some(false) {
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
            prepare_us: s.prepare_us,
            feedback_us: s.feedback_us,
            estimate,
            qp_status: st.qp_status,
            fallback: st.fallback,
            deadline_exit: st.deadline_exit,
            working: s.working,
            clipped: st.clipped,
            qp_path: st.phases.backend.and_then(|b| b.path()),
            qp_iterations: st.qp_status.map(|_| st.iterations),
            qp_active_changes: st.active_changes,
        });
    }
}
