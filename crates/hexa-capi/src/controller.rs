//! `HexaMpc` and `HexaLqr`: the controllers, built from a problem (as `track` flies them)
//! or from settings, stepped from C in the real-time split or in one call.

use hexa_control::{
    ControlOutput, Controller, Fallback, FlatnessReference, LqrController, Mpc, MpcConfig,
    QpStatus, SolvePath, SolverKind, Trajectory, Waypoints, Weights,
};
use hexa_model::{State, NU, NX};
use nalgebra::Vector3;

use crate::ffi::{
    array, finite_array, give, guard, object, object_mut, rotor_index, take_back, write,
    write_optional, Failure, HexaStatus, Outcome,
};
use crate::model::{disturbance, HexaDisturbance, HexaModel};
use crate::problem::HexaProblem;
use crate::{HEXA_NU, HEXA_NX};

/// A controller and its real-time split: the time `prepare` was called for, until its
/// `feedback`.
struct Stepped {
    ctl: Box<dyn Controller>,
    prepared: Option<f64>,
}

/// The MPC (opaque). One thread at a time may use it; it may move between threads.
pub struct HexaMpc(Stepped);

/// The LQR about hover (opaque). One thread at a time may use it; it may move between
/// threads.
pub struct HexaLqr(Stepped);

/// A QP's outcome in a step.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum HexaQpStatus {
    /// No QP was solved (the LQR).
    HexaQpNone = 0,
    /// Converged to the tolerances.
    HexaQpSolved = 1,
    /// Converged to the reduced tolerances only (flown, counted as inexact).
    HexaQpAlmostSolved = 2,
    /// Stopped at the iteration limit (with a deadline: the budget).
    HexaQpMaxIterations = 3,
    /// The constraints cannot all hold.
    HexaQpPrimalInfeasible = 4,
    /// The objective is unbounded below.
    HexaQpDualInfeasible = 5,
    /// The solver lost accuracy.
    HexaQpNumericalError = 6,
    /// Any other outcome.
    HexaQpOther = 7,
}

/// Which path the QP backend took in a step.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum HexaSolvePath {
    /// No QP, or a backend that does not say.
    HexaPathNone = 0,
    /// The Riccati backend's guess, prepared before the measurement, held.
    HexaPathHeld = 1,
    /// An active-set guess after the measurement held.
    HexaPathActiveSet = 2,
    /// An interior point ran.
    HexaPathInteriorPoint = 3,
    /// ADMM iterations ran (OSQP).
    HexaPathAdmm = 4,
}

/// What acted when the optimiser gave no usable answer.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum HexaFallback {
    /// The step's own answer was flown.
    HexaFallbackNone = 0,
    /// The previous plan, shifted by one step.
    HexaFallbackShiftedPlan = 1,
    /// The LQR about the reference.
    HexaFallbackLqr = 2,
}

/// One step's statistics (what `log.csv` records per step).
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct HexaStepStats {
    /// The QP's outcome.
    pub qp_status: HexaQpStatus,
    /// The backend's path.
    pub qp_path: HexaSolvePath,
    /// Solver iterations.
    pub iterations: u32,
    /// Time in the QP solver, µs.
    pub solve_us: f64,
    /// Set when the command is a fallback's.
    pub fallback: HexaFallback,
    /// A working rotor's command sits at a limit.
    pub saturated: bool,
    /// The solve stopped at the deadline's budget and its best iterate was flown.
    pub deadline_exit: bool,
    /// The measurement was far from the prediction: stage 0 was linearised again.
    pub relinearised: bool,
    /// The answer's largest KKT residual when it was checked, else NaN.
    pub kkt_residual: f64,
    /// The QP's objective at the answer, else NaN.
    pub objective: f64,
}

impl HexaStepStats {
    fn of(out: &ControlOutput) -> Self {
        let s = &out.stats;
        let qp_status = match s.qp_status {
            None => HexaQpStatus::HexaQpNone,
            Some(QpStatus::Solved) => HexaQpStatus::HexaQpSolved,
            Some(QpStatus::AlmostSolved) => HexaQpStatus::HexaQpAlmostSolved,
            Some(QpStatus::MaxIterations) => HexaQpStatus::HexaQpMaxIterations,
            Some(QpStatus::PrimalInfeasible) => HexaQpStatus::HexaQpPrimalInfeasible,
            Some(QpStatus::DualInfeasible) => HexaQpStatus::HexaQpDualInfeasible,
            Some(QpStatus::NumericalError) => HexaQpStatus::HexaQpNumericalError,
            Some(QpStatus::Other) => HexaQpStatus::HexaQpOther,
        };
        let qp_path = match s.phases.backend.and_then(|b| b.path()) {
            None => HexaSolvePath::HexaPathNone,
            Some(SolvePath::Held) => HexaSolvePath::HexaPathHeld,
            Some(SolvePath::ActiveSet) => HexaSolvePath::HexaPathActiveSet,
            Some(SolvePath::InteriorPoint) => HexaSolvePath::HexaPathInteriorPoint,
            Some(SolvePath::Admm) => HexaSolvePath::HexaPathAdmm,
        };
        let fallback = match s.fallback {
            None => HexaFallback::HexaFallbackNone,
            Some(Fallback::ShiftedPlan) => HexaFallback::HexaFallbackShiftedPlan,
            Some(Fallback::Lqr) => HexaFallback::HexaFallbackLqr,
        };
        Self {
            qp_status,
            qp_path,
            iterations: s.iterations,
            solve_us: s.solve_us,
            fallback,
            saturated: s.saturated,
            deadline_exit: s.deadline_exit,
            relinearised: s.relinearised,
            kkt_residual: s.kkt_residual.unwrap_or(f64::NAN),
            objective: s.objective.unwrap_or(f64::NAN),
        }
    }
}

impl Stepped {
    fn new(ctl: Box<dyn Controller>) -> Self {
        Self {
            ctl,
            prepared: None,
        }
    }

    fn prepare(&mut self, t: f64) -> Outcome {
        let t = time(t)?;
        self.prepared = None;
        self.ctl.prepare(t).map_err(Failure::control)?;
        self.prepared = Some(t);
        Ok(())
    }

    fn feedback(&mut self, x: *const f64, thrusts: *mut f64, stats: *mut HexaStepStats) -> Outcome {
        let x = state(x)?;
        let t = self
            .prepared
            .ok_or_else(|| Failure::control(hexa_control::ControlError::NotPrepared))?;
        self.answer(t, &x, thrusts, stats)
    }

    fn step(
        &mut self,
        t: f64,
        x: *const f64,
        thrusts: *mut f64,
        stats: *mut HexaStepStats,
    ) -> Outcome {
        let (t, x) = (time(t)?, state(x)?);
        self.answer(t, &x, thrusts, stats)
    }

    fn answer(
        &mut self,
        t: f64,
        x: &State,
        thrusts: *mut f64,
        stats: *mut HexaStepStats,
    ) -> Outcome {
        if thrusts.is_null() {
            return Err(crate::ffi::null("thrusts"));
        }
        self.prepared = None;
        let out = self.ctl.step(t, x).map_err(Failure::control)?;
        write(thrusts, "thrusts", out.thrusts.as_slice())?;
        write_optional(stats, HexaStepStats::of(&out));
        Ok(())
    }

    fn rotor_failed(&mut self, rotor: u32) -> Outcome {
        let i = rotor_index(rotor)?;
        self.prepared = None;
        self.ctl.rotor_failed(i);
        Ok(())
    }

    fn set_disturbance(&mut self, d: *const HexaDisturbance) -> Outcome {
        let d = disturbance(d)?;
        self.prepared = None;
        self.ctl.set_disturbance(&d);
        Ok(())
    }
}

fn time(t: f64) -> Result<f64, Failure> {
    if t.is_finite() {
        Ok(t)
    } else {
        Err(Failure::invalid(format!("t: {t}: must be finite")))
    }
}

fn state(x: *const f64) -> Result<State, Failure> {
    Ok(State::from(finite_array::<NX>(x, "x")?))
}

/// The QP backend of an MPC built from settings (`HEXA_SOLVER_*`; an integer so that a
/// value outside the list is an error, not undefined behaviour).
pub type HexaSolver = u32;
/// Clarabel's interior point.
pub const HEXA_SOLVER_CLARABEL: HexaSolver = 0;
/// OSQP (only in a build with the `osqp` feature; refused otherwise).
pub const HEXA_SOLVER_OSQP: HexaSolver = 1;
/// hexa-mpc's Riccati-structured active-set and interior-point solver.
pub const HEXA_SOLVER_RICCATI: HexaSolver = 2;

/// An MPC's settings (what `[controller]` gives in a problem file). Fill it with
/// `hexa_mpc_settings_default`, then change what differs.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct HexaMpcSettings {
    /// Stages of the horizon.
    pub horizon: usize,
    /// The control period (and stage length), s.
    pub period: f64,
    /// State weights (12, the state's order).
    pub q: [f64; HEXA_NX],
    /// Thrust weights (6).
    pub r: [f64; HEXA_NU],
    /// The QP backend (`HEXA_SOLVER_*`).
    pub solver: HexaSolver,
    /// Hard bound on tilt (rad); 0: none.
    pub max_tilt: f64,
    /// Bound on each thrust's rate of change (N/s); 0: none.
    pub max_slew: f64,
    /// The step's deadline (s; its iteration budget at the reference machine's cost per
    /// iteration); 0: none.
    pub deadline: f64,
}

/// The reference to track: `count` points `positions` (3 each, E, m) reached at `times`
/// (s, increasing), at heading `yaw` (rad). One point: hold it.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct HexaWaypoints {
    /// `count` times, s (ignored for one point).
    pub times: *const f64,
    /// `3 × count` coordinates, point by point.
    pub positions: *const f64,
    /// How many points (at least 1).
    pub count: usize,
    /// Heading, rad.
    pub yaw: f64,
}

fn trajectory(w: *const HexaWaypoints) -> Result<Trajectory, Failure> {
    let w = object(w, "reference")?;
    let n = w.count;
    if n == 0 || n > 1_000_000 {
        return Err(Failure::invalid(format!(
            "reference.count: {n}: must be within 1..1000000"
        )));
    }
    if w.positions.is_null() {
        return Err(crate::ffi::null("reference.positions"));
    }
    // SAFETY: non-null; the caller's contract is 3 × count readable doubles.
    let coords = unsafe { std::slice::from_raw_parts(w.positions, 3 * n) };
    let points: Vec<Vector3<f64>> = coords.chunks(3).map(Vector3::from_column_slice).collect();
    let invalid = |e: hexa_control::ConfigError| Failure::invalid(format!("reference: {e}"));
    if n == 1 {
        if !(points[0].iter().all(|v| v.is_finite()) && w.yaw.is_finite()) {
            return Err(Failure::invalid(
                "reference: the point and yaw must be finite",
            ));
        }
        return Ok(Trajectory::Hover {
            position: points[0],
            yaw: w.yaw,
        });
    }
    if w.times.is_null() {
        return Err(crate::ffi::null("reference.times"));
    }
    // SAFETY: non-null; the caller's contract is `count` readable doubles.
    let times = unsafe { std::slice::from_raw_parts(w.times, n) }.to_vec();
    Ok(Trajectory::Waypoints(
        Waypoints::new(points, times, w.yaw).map_err(invalid)?,
    ))
}

/// The weights `q` and `r`, named `{prefix}q` and `{prefix}r` in errors.
fn weights(prefix: &str, q: [f64; HEXA_NX], r: [f64; HEXA_NU]) -> Result<Weights, Failure> {
    for (name, v) in [("q", &q[..]), ("r", &r[..])] {
        if let Some(i) = v.iter().position(|w| !(w.is_finite() && *w >= 0.0)) {
            return Err(Failure::invalid(format!(
                "{prefix}{name}[{i}]: {}: must be finite and not negative",
                v[i]
            )));
        }
    }
    Weights::new(State::from(q), hexa_model::Thrusts::from(r)).map_err(Failure::invalid)
}

/// The interface defaults: 20 stages at 50 Hz, the documented weights, Clarabel, no
/// tilt, slew or deadline bound.
#[no_mangle]
pub unsafe extern "C" fn hexa_mpc_settings_default(out: *mut HexaMpcSettings) -> HexaStatus {
    guard(|| {
        let w = Weights::interface_defaults();
        let s = HexaMpcSettings {
            horizon: 20,
            period: 0.02,
            q: (*w.q()).into(),
            r: (*w.r()).into(),
            solver: HEXA_SOLVER_CLARABEL,
            max_tilt: 0.0,
            max_slew: 0.0,
            deadline: 0.0,
        };
        *object_mut(out, "out")? = s;
        Ok(())
    })
}

fn config(s: &HexaMpcSettings) -> Result<MpcConfig, Failure> {
    let solver = match s.solver {
        HEXA_SOLVER_CLARABEL => SolverKind::Clarabel,
        HEXA_SOLVER_OSQP => SolverKind::Osqp,
        HEXA_SOLVER_RICCATI => SolverKind::Riccati,
        other => {
            return Err(Failure::invalid(format!(
                "settings.solver: {other}: not a HEXA_SOLVER_ value (0..2)"
            )))
        }
    };
    let optional = |v: f64| (v != 0.0).then_some(v);
    let deadline = optional(s.deadline)
        .map(|d| hexa_control::Deadline::new(d, None))
        .transpose()
        .map_err(Failure::invalid)?;
    MpcConfig::new(s.horizon, s.period, weights("settings.", s.q, s.r)?)
        .map(|c| c.with_solver(solver))
        .and_then(|c| c.with_max_tilt(optional(s.max_tilt)))
        .and_then(|c| c.with_max_slew(optional(s.max_slew)))
        .and_then(|c| c.with_deadline(deadline))
        .map_err(Failure::invalid)
}

/// The MPC `problem` describes, built as `track` flies it (its controller vehicle,
/// reference and settings, told the mean wind, wrapped for the file's delay and rotor
/// lag), into `*out`.
#[no_mangle]
pub unsafe extern "C" fn hexa_mpc_from_problem(
    problem: *const HexaProblem,
    out: *mut *mut HexaMpc,
) -> HexaStatus {
    guard(|| {
        let p = object(problem, "problem")?.problem.clone();
        let p = p
            .with_controller_kind(hexa_control::ControllerKind::Mpc)
            .map_err(Failure::invalid)?;
        let ctl = p.build_controller().map_err(Failure::control)?;
        give(out, HexaMpc(Stepped::new(ctl)))
    })
}

/// An MPC of `model` with `settings`, tracking `reference` (no wind told: see
/// `hexa_mpc_set_disturbance`), into `*out`.
#[no_mangle]
pub unsafe extern "C" fn hexa_mpc_new(
    model: *const HexaModel,
    settings: *const HexaMpcSettings,
    reference: *const HexaWaypoints,
    out: *mut *mut HexaMpc,
) -> HexaStatus {
    guard(|| {
        let model = object(model, "model")?.model.clone();
        let cfg = config(object(settings, "settings")?)?;
        let reference =
            FlatnessReference::new(trajectory(reference)?, model.clone(), Vector3::zeros());
        let mpc = Mpc::new(model, reference, cfg).map_err(Failure::control)?;
        give(out, HexaMpc(Stepped::new(Box::new(mpc))))
    })
}

/// The real-time step's first half at `t` (s), before the state is measured.
#[no_mangle]
pub unsafe extern "C" fn hexa_mpc_prepare(mpc: *mut HexaMpc, t: f64) -> HexaStatus {
    guard(|| object_mut(mpc, "mpc")?.0.prepare(t))
}

/// The second half: from the measured state `x` (12) to the command `thrusts` (6, N);
/// `stats` (may be null) gets the step's statistics. Needs `hexa_mpc_prepare` first.
#[no_mangle]
pub unsafe extern "C" fn hexa_mpc_feedback(
    mpc: *mut HexaMpc,
    x: *const f64,
    thrusts: *mut f64,
    stats: *mut HexaStepStats,
) -> HexaStatus {
    guard(|| object_mut(mpc, "mpc")?.0.feedback(x, thrusts, stats))
}

/// One whole step at `t` (s) from `x` (12): `hexa_mpc_prepare` then `hexa_mpc_feedback`.
#[no_mangle]
pub unsafe extern "C" fn hexa_mpc_step(
    mpc: *mut HexaMpc,
    t: f64,
    x: *const f64,
    thrusts: *mut f64,
    stats: *mut HexaStepStats,
) -> HexaStatus {
    guard(|| object_mut(mpc, "mpc")?.0.step(t, x, thrusts, stats))
}

/// Rotor `rotor` (1 to 6) gives no thrust from the next step on.
#[no_mangle]
pub unsafe extern "C" fn hexa_mpc_rotor_failed(mpc: *mut HexaMpc, rotor: u32) -> HexaStatus {
    guard(|| object_mut(mpc, "mpc")?.0.rotor_failed(rotor))
}

/// The disturbance the MPC plans with from its next step (null: none).
#[no_mangle]
pub unsafe extern "C" fn hexa_mpc_set_disturbance(
    mpc: *mut HexaMpc,
    disturbance: *const HexaDisturbance,
) -> HexaStatus {
    guard(|| object_mut(mpc, "mpc")?.0.set_disturbance(disturbance))
}

/// The horizon's stage count, into `*out`.
#[no_mangle]
pub unsafe extern "C" fn hexa_mpc_horizon(mpc: *const HexaMpc, out: *mut usize) -> HexaStatus {
    guard(|| {
        let n = object(mpc, "mpc")?.0.ctl.horizon().unwrap_or_default();
        *object_mut(out, "out")? = n;
        Ok(())
    })
}

/// The last step's plan: `states` gets (horizon + 1) × 12 doubles, `thrusts` horizon × 6,
/// stage by stage (either may be null). Before the first step: the plan the MPC starts
/// from.
#[no_mangle]
pub unsafe extern "C" fn hexa_mpc_plan(
    mpc: *const HexaMpc,
    states: *mut f64,
    thrusts: *mut f64,
) -> HexaStatus {
    guard(|| {
        let ctl = &object(mpc, "mpc")?.0.ctl;
        let (xs, us) = ctl
            .plan()
            .filter(|(xs, _)| !xs.is_empty())
            .ok_or_else(|| Failure::control("the controller has no plan"))?;
        if !states.is_null() {
            for (k, x) in xs.iter().enumerate() {
                // SAFETY: the caller's contract is room for (horizon + 1) × 12 doubles.
                write(unsafe { states.add(k * NX) }, "states", x.as_slice())?;
            }
        }
        if !thrusts.is_null() {
            for (k, u) in us.iter().enumerate() {
                // SAFETY: the caller's contract is room for horizon × 6 doubles.
                write(unsafe { thrusts.add(k * NU) }, "thrusts", u.as_slice())?;
            }
        }
        Ok(())
    })
}

/// Frees an MPC (null is ignored).
#[no_mangle]
pub unsafe extern "C" fn hexa_mpc_free(mpc: *mut HexaMpc) {
    take_back(mpc);
}

/// The LQR `problem` describes (its weights and control period, about hover at the
/// reference's initial yaw, wrapped as the file asks), into `*out`.
#[no_mangle]
pub unsafe extern "C" fn hexa_lqr_from_problem(
    problem: *const HexaProblem,
    out: *mut *mut HexaLqr,
) -> HexaStatus {
    guard(|| {
        let p = object(problem, "problem")?.problem.clone();
        let p = p
            .with_controller_kind(hexa_control::ControllerKind::Lqr)
            .map_err(Failure::invalid)?;
        let ctl = p.build_controller().map_err(Failure::control)?;
        give(out, HexaLqr(Stepped::new(ctl)))
    })
}

/// The discrete LQR of `model` at `period` (s) with weights `q` (12) and `r` (6), about
/// hover at the reference's initial yaw, tracking `reference`, into `*out`.
#[no_mangle]
pub unsafe extern "C" fn hexa_lqr_new(
    model: *const HexaModel,
    q: *const f64,
    r: *const f64,
    period: f64,
    reference: *const HexaWaypoints,
    out: *mut *mut HexaLqr,
) -> HexaStatus {
    guard(|| {
        let model = object(model, "model")?.model.clone();
        let w = weights("", array::<NX>(q, "q")?, array::<NU>(r, "r")?)?;
        if !(period.is_finite() && period > 0.0) {
            return Err(Failure::invalid(format!(
                "period: {period}: must be positive"
            )));
        }
        let reference =
            FlatnessReference::new(trajectory(reference)?, model.clone(), Vector3::zeros());
        let lqr = LqrController::new(&model, reference, &w, period).map_err(Failure::control)?;
        give(out, HexaLqr(Stepped::new(Box::new(lqr))))
    })
}

/// One step at `t` (s) from `x` (12) to `thrusts` (6, N); `stats` may be null.
#[no_mangle]
pub unsafe extern "C" fn hexa_lqr_step(
    lqr: *mut HexaLqr,
    t: f64,
    x: *const f64,
    thrusts: *mut f64,
    stats: *mut HexaStepStats,
) -> HexaStatus {
    guard(|| object_mut(lqr, "lqr")?.0.step(t, x, thrusts, stats))
}

/// Rotor `rotor` (1 to 6) gives no thrust from the next step on.
#[no_mangle]
pub unsafe extern "C" fn hexa_lqr_rotor_failed(lqr: *mut HexaLqr, rotor: u32) -> HexaStatus {
    guard(|| object_mut(lqr, "lqr")?.0.rotor_failed(rotor))
}

/// The disturbance the LQR's reference is computed with (null: none).
#[no_mangle]
pub unsafe extern "C" fn hexa_lqr_set_disturbance(
    lqr: *mut HexaLqr,
    disturbance: *const HexaDisturbance,
) -> HexaStatus {
    guard(|| object_mut(lqr, "lqr")?.0.set_disturbance(disturbance))
}

/// Frees an LQR (null is ignored).
#[no_mangle]
pub unsafe extern "C" fn hexa_lqr_free(lqr: *mut HexaLqr) {
    take_back(lqr);
}
