//! The closed loop: controller at its rate with a zero-order hold on the thrusts, plant at
//! its step, events applied at their times, metrics at every control step.

use std::time::Instant;

use hexa_control::{
    ControlError, Controller, Fallback, Flatness, LqrController, Mpc, MpcConfig, OpenLoopMixer,
    Reference,
};
use hexa_model::{wrap_angle, Model, State, Thrusts, PSI, THETA, Z};
use serde::Serialize;

use crate::plant::Plant;
use crate::problem::{ControllerKind, EventKind, Problem};
use crate::turbulence::Dryden;

/// Pitch beyond which a run counts as diverged, rad (MODEL.md).
pub const DIVERGED_PITCH: f64 = 1.5;

/// One row of `log.csv`: one control step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LogRow {
    pub t: f64,
    pub x: State,
    /// Reference position (E, m) and yaw (rad).
    pub reference: [f64; 4],
    /// Commanded thrusts, N (as held over the step; the plant clips them to what the
    /// rotors can give).
    pub thrusts: Thrusts,
    pub solve_us: f64,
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
    pub p50: f64,
    pub p90: f64,
    pub p99: f64,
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

/// How often each fallback acted.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Default)]
pub struct FallbackCounts {
    pub shifted_plan: usize,
    pub lqr: usize,
}

/// `summary.json`: INTERFACE.md's keys, then extras.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Summary {
    pub problem: String,
    pub controller: String,
    pub solver: Option<String>,
    pub horizon: Option<usize>,
    pub steps: usize,
    pub duration_s: f64,
    pub rms_position_error_m: f64,
    pub max_position_error_m: f64,
    pub final_position_error_m: f64,
    pub rms_yaw_error_rad: f64,
    pub min_altitude_m: f64,
    pub solve_us: Percentiles,
    pub qp_failures: usize,
    pub saturated_fraction: f64,
    pub diverged: bool,
    /// Why the run stopped early, if it did.
    pub diverged_reason: Option<String>,
    /// RMS position error over the last full period of a periodic reference (the second
    /// lap of a two-lap figure-8): disturbance rejection without the start-up transient.
    pub rms_position_error_last_lap_m: Option<f64>,
    pub step_us: Percentiles,
    /// Solver iterations per step (interior-point or ADMM iterations).
    pub qp_iterations: Percentiles,
    pub fallbacks: FallbackCounts,
    /// Wall time of the run, s.
    pub wall_s: f64,
}

/// A run's log and summary.
#[derive(Debug, Clone)]
pub struct RunOutput {
    pub rows: Vec<LogRow>,
    pub summary: Summary,
}

/// Builds the controller the problem asks for, with the controller's own vehicle and
/// the known mean wind.
///
/// # Errors
/// [`ControlError`] on a bad configuration.
pub fn build_controller(p: &Problem) -> Result<Box<dyn Controller>, ControlError> {
    let c = &p.controller;
    let mut ctl: Box<dyn Controller> = match c.kind {
        ControllerKind::Lqr => {
            Box::new(LqrController::new(reference(p), &c.weights, 1.0 / c.rate)?)
        }
        ControllerKind::Mpc => Box::new(build_mpc(p)?),
        ControllerKind::OpenLoop => {
            let reference = reference(p);
            let o = c.open_loop.expect("checked by the loader");
            Box::new(OpenLoopMixer::new(reference, o.u_p, o.u_r, o.u_y, o.u_t))
        }
    };
    ctl.set_wind(p.disturbance.wind_e);
    Ok(ctl)
}

/// The reference the controller tracks: the problem's trajectory through the flatness
/// map of the controller's vehicle, with the known mean wind.
#[must_use]
pub fn reference(p: &Problem) -> Reference {
    Reference {
        trajectory: p.trajectory.clone(),
        flatness: Flatness::new(
            Model::new(p.controller_vehicle.clone()),
            p.disturbance.wind_e,
        ),
    }
}

/// The MPC settings the problem describes.
#[must_use]
pub fn mpc_config(p: &Problem) -> MpcConfig {
    let c = &p.controller;
    let mut cfg = MpcConfig::new(c.horizon, 1.0 / c.rate, c.weights);
    cfg.solver = c.solver;
    cfg.qp = c.solver.default_settings();
    cfg.linearisation = c.linearisation;
    cfg.max_tilt = c.max_tilt;
    cfg.max_slew = c.max_slew;
    cfg
}

/// The MPC the problem describes (whatever its controller kind), told the mean wind.
///
/// # Errors
/// [`ControlError`] on a bad configuration or an unavailable backend.
pub fn build_mpc(p: &Problem) -> Result<Mpc, ControlError> {
    let mut mpc = Mpc::new(reference(p), mpc_config(p))?;
    mpc.set_wind(p.disturbance.wind_e);
    Ok(mpc)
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

/// Flies the closed loop. `progress(done, total)` is called after each control step.
///
/// # Errors
/// [`ControlError`] only for a controller that cannot be built; a state leaving the
/// domain ends the run as diverged (in the summary), it is not an error.
pub fn run(p: &Problem, progress: &mut dyn FnMut(usize, usize)) -> Result<RunOutput, ControlError> {
    let mut ctl = build_controller(p)?;
    run_with(p, ctl.as_mut(), progress)
}

/// As [`run`], with a controller the caller built (tests inject faulty ones).
///
/// # Errors
/// As [`run`].
pub fn run_with(
    p: &Problem,
    ctl: &mut dyn Controller,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<RunOutput, ControlError> {
    let wall = Instant::now();
    let model = Model::new(p.vehicle.clone());
    let d = &p.disturbance;
    let mut plant = Plant::new(
        model,
        p.sim.integrator,
        p.initial_state(),
        Dryden::new(d.turbulence, d.seed),
    );
    plant.mean_wind_e = d.wind_e;
    plant.force_b = d.force_b;
    plant.moment_b = d.moment_b;
    let per = p.steps_per_control();
    let period = per as f64 * p.sim.dt;
    let total = (p.sim.duration / period).round() as usize;
    let mut rows = Vec::with_capacity(total);
    let mut next_event = 0;
    let mut diverged_reason = None;
    let mut qp_failures = 0;
    let mut saturated = 0;
    let mut fallbacks = FallbackCounts::default();
    let mut solve = Vec::with_capacity(total);
    let mut step_times = Vec::with_capacity(total);
    let mut iterations = Vec::with_capacity(total);
    'control: for k in 0..total {
        // k / rate rather than k * period: exact decimals in the log (0.6, not 0.6000000000000001).
        let t = k as f64 / p.controller.rate;
        while next_event < p.events.len() && p.events[next_event].at <= t + 1e-9 {
            match p.events[next_event].kind {
                EventKind::RotorFailure(i) => {
                    plant.healthy[i] = false;
                    ctl.rotor_failed(i);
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
        let start = Instant::now();
        let out = match ctl.step(t, &plant.x) {
            Ok(o) => o,
            Err(e) => {
                diverged_reason = Some(format!("controller stopped at t = {t:.3} s: {e}"));
                break;
            }
        };
        let step_us = start.elapsed().as_secs_f64() * 1e6;
        let st = out.stats;
        if let Some(s) = st.qp_status {
            if !s.is_usable() {
                qp_failures += 1;
            }
            solve.push(st.solve_us);
            iterations.push(f64::from(st.iterations));
        }
        if st.qp_status.is_none() && st.fallback.is_some() {
            qp_failures += 1;
        }
        match st.fallback {
            Some(Fallback::ShiftedPlan) => fallbacks.shifted_plan += 1,
            Some(Fallback::Lqr) => fallbacks.lqr += 1,
            None => {}
        }
        saturated += usize::from(st.saturated);
        step_times.push(step_us);
        let r = &out.reference.x;
        rows.push(LogRow {
            t,
            x: plant.x,
            reference: [r[0], r[1], r[2], r[PSI]],
            thrusts: out.thrusts,
            solve_us: st.solve_us,
            step_us,
        });
        for s in 0..per {
            if let Err(e) = plant.step(&out.thrusts, p.sim.dt) {
                diverged_reason = Some(format!(
                    "model domain left at t = {:.3} s: {e}",
                    t + s as f64 * p.sim.dt
                ));
                break 'control;
            }
            if let Some(why) = out_of_domain(&plant.x) {
                diverged_reason = Some(format!(
                    "{why} at t = {:.3} s",
                    t + (s + 1) as f64 * p.sim.dt
                ));
                break 'control;
            }
        }
        progress(k + 1, total);
    }
    let summary = summarise(
        p,
        &iterations,
        ctl.name(),
        &rows,
        qp_failures,
        saturated,
        fallbacks,
        &solve,
        &step_times,
        diverged_reason,
        period,
        wall.elapsed().as_secs_f64(),
    );
    Ok(RunOutput { rows, summary })
}

#[allow(clippy::too_many_arguments)]
fn summarise(
    p: &Problem,
    iterations: &[f64],
    controller: &str,
    rows: &[LogRow],
    qp_failures: usize,
    saturated: usize,
    fallbacks: FallbackCounts,
    solve: &[f64],
    step_times: &[f64],
    diverged_reason: Option<String>,
    period: f64,
    wall_s: f64,
) -> Summary {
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
    let lap = match &p.trajectory {
        hexa_control::Trajectory::Circle { period, .. }
        | hexa_control::Trajectory::Helix { period, .. }
        | hexa_control::Trajectory::Figure8 { period, .. } => Some(*period),
        _ => None,
    };
    let last_lap = lap
        .filter(|l| *l <= p.sim.duration && diverged_reason.is_none())
        .map(|l| {
            let from = p.sim.duration - l - 1e-9;
            let tail: Vec<f64> = rows.iter().filter(|r| r.t >= from).map(err).collect();
            (tail.iter().map(|e| e * e).sum::<f64>() / tail.len().max(1) as f64).sqrt()
        });
    let mpc = p.controller.kind == ControllerKind::Mpc;
    Summary {
        problem: p.name.clone(),
        controller: controller.to_string(),
        solver: mpc.then(|| p.controller.solver.name().to_string()),
        horizon: mpc.then_some(p.controller.horizon),
        steps: rows.len(),
        duration_s: rows.len() as f64 * period,
        rms_position_error_m: rms,
        max_position_error_m: max,
        final_position_error_m: fin,
        rms_yaw_error_rad: yaw,
        min_altitude_m: if min_alt.is_finite() { min_alt } else { 0.0 },
        solve_us: Percentiles::of(solve),
        qp_failures,
        saturated_fraction: saturated as f64 / n,
        diverged: diverged_reason.is_some(),
        diverged_reason,
        rms_position_error_last_lap_m: last_lap,
        step_us: Percentiles::of(step_times),
        qp_iterations: Percentiles::of(iterations),
        fallbacks,
        wall_s,
    }
}
