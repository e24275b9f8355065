//! `HexaMpc` and `HexaLqr`: the controllers, built from a problem (as `track` flies them)
//! or from settings, stepped from C in the real-time split or in one call.

use hexa_control::{ControllerKind, FlatnessReference, LqrController, Mpc};
use hexa_model::{State, NU, NX};
use hexa_sim::{with_controller, AnyController};
use nalgebra::Vector3;

use crate::ffi::{
    array, finite_array, give, guard, object, object_mut, rotor_index, take_back, write,
    write_optional, Failure, HexaStatus, Outcome,
};
use crate::model::{disturbance, HexaDisturbance, HexaModel};
use crate::problem::HexaProblem;
use crate::settings::{config, trajectory, weights, HexaMpcSettings, HexaWaypoints};
use crate::stats::HexaStepStats;

/// A controller and its real-time split: the time `prepare` was called for, until its
/// `feedback`.
struct Stepped {
    ctl: AnyController,
    prepared: Option<f64>,
}

/// The MPC (opaque). One thread at a time may use it; it may move between threads.
pub struct HexaMpc(Stepped);

/// The LQR about hover (opaque). One thread at a time may use it; it may move between
/// threads.
pub struct HexaLqr(Stepped);

impl Stepped {
    /// The controller of `kind` `problem` describes, built and wrapped as `track` flies it.
    fn from_problem(problem: *const HexaProblem, kind: ControllerKind) -> Result<Self, Failure> {
        let p = object(problem, "problem")?.problem.clone();
        let p = p.with_controller_kind(kind).map_err(Failure::invalid)?;
        Ok(Self::new(p.build_controller().map_err(Failure::control)?))
    }

    fn new(ctl: AnyController) -> Self {
        Self {
            ctl,
            prepared: None,
        }
    }

    fn prepare(&mut self, t: f64) -> Outcome {
        let t = time(t)?;
        self.prepared = None;
        with_controller!(&mut self.ctl, c => c.prepare(t)).map_err(Failure::control)?;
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
        with_controller!(&mut self.ctl, c => {
            let out = c.step(t, x).map_err(Failure::control)?;
            write(thrusts, "thrusts", out.thrusts.as_slice())?;
            write_optional(stats, HexaStepStats::of(&out));
        });
        Ok(())
    }

    fn rotor_failed(&mut self, rotor: u32) -> Outcome {
        let i = rotor_index(rotor, self.ctl.rotor_count())?;
        self.prepared = None;
        with_controller!(&mut self.ctl, c => c.rotor_failed(i));
        Ok(())
    }

    fn set_disturbance(&mut self, d: *const HexaDisturbance) -> Outcome {
        let d = disturbance(d)?;
        self.prepared = None;
        with_controller!(&mut self.ctl, c => c.set_disturbance(&d));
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

/// The MPC `problem` describes, built as `track` flies it (its controller vehicle,
/// reference and settings, told the mean wind, wrapped for the file's delay and rotor
/// lag), into `*out`. Its thrusts are as many as the problem's rotors
/// (`HexaProblemInfo::rotors`).
#[no_mangle]
pub unsafe extern "C" fn hexa_mpc_from_problem(
    problem: *const HexaProblem,
    out: *mut *mut HexaMpc,
) -> HexaStatus {
    guard(|| {
        give(
            out,
            HexaMpc(Stepped::from_problem(problem, ControllerKind::Mpc)?),
        )
    })
}

/// An MPC of `model` (six rotors) with `settings`, tracking `reference` (no wind told:
/// see `hexa_mpc_set_disturbance`), into `*out`.
#[no_mangle]
pub unsafe extern "C" fn hexa_mpc_new(
    model: *const HexaModel,
    settings: *const HexaMpcSettings,
    reference: *const HexaWaypoints,
    out: *mut *mut HexaMpc,
) -> HexaStatus {
    guard(|| {
        let model = object(model, "model")?.six("hexa_mpc_new")?.clone();
        let cfg = config(object(settings, "settings")?)?;
        let reference =
            FlatnessReference::new(trajectory(reference)?, model.clone(), Vector3::zeros());
        let mpc = Mpc::new(model, reference, cfg).map_err(Failure::control)?;
        give(
            out,
            HexaMpc(Stepped::new(AnyController::Six(Box::new(mpc)))),
        )
    })
}

/// The real-time step's first half at `t` (s), before the state is measured.
#[no_mangle]
pub unsafe extern "C" fn hexa_mpc_prepare(mpc: *mut HexaMpc, t: f64) -> HexaStatus {
    guard(|| object_mut(mpc, "mpc")?.0.prepare(t))
}

/// The second half: from the measured state `x` (12) to the command `thrusts` (one per
/// rotor, N);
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

/// Rotor `rotor` (1 to the rotor count) gives no thrust from the next step on.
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
        let n = with_controller!(&object(mpc, "mpc")?.0.ctl, c => c.horizon()).unwrap_or_default();
        *object_mut(out, "out")? = n;
        Ok(())
    })
}

/// The last step's plan: `states` gets (horizon + 1) × 12 doubles, `thrusts` horizon ×
/// the rotor count, stage by stage (either may be null). Before the first step: the plan
/// the MPC starts from.
#[no_mangle]
pub unsafe extern "C" fn hexa_mpc_plan(
    mpc: *const HexaMpc,
    states: *mut f64,
    thrusts: *mut f64,
) -> HexaStatus {
    guard(|| {
        with_controller!(&object(mpc, "mpc")?.0.ctl, ctl => {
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
                    // SAFETY: the caller's contract is room for horizon × rotors doubles.
                    write(unsafe { thrusts.add(k * u.len()) }, "thrusts", u.as_slice())?;
                }
            }
        });
        Ok(())
    })
}

/// Frees an MPC (null is ignored).
#[no_mangle]
pub unsafe extern "C" fn hexa_mpc_free(mpc: *mut HexaMpc) {
    take_back(mpc);
}

/// The LQR `problem` describes (its weights and control period, about hover at the
/// reference's initial yaw, wrapped as the file asks; as many thrusts as the problem's
/// rotors), into `*out`.
#[no_mangle]
pub unsafe extern "C" fn hexa_lqr_from_problem(
    problem: *const HexaProblem,
    out: *mut *mut HexaLqr,
) -> HexaStatus {
    guard(|| {
        give(
            out,
            HexaLqr(Stepped::from_problem(problem, ControllerKind::Lqr)?),
        )
    })
}

/// The discrete LQR of `model` (six rotors) at `period` (s) with weights `q` (12) and
/// `r` (6), about hover at the reference's initial yaw, tracking `reference`, into
/// `*out`.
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
        let model = object(model, "model")?.six("hexa_lqr_new")?.clone();
        let w = weights("", array::<NX>(q, "q")?, array::<NU>(r, "r")?)?;
        if !(period.is_finite() && period > 0.0) {
            return Err(Failure::invalid(format!(
                "period: {period}: must be positive"
            )));
        }
        let reference =
            FlatnessReference::new(trajectory(reference)?, model.clone(), Vector3::zeros());
        let lqr = LqrController::new(&model, reference, &w, period).map_err(Failure::control)?;
        give(
            out,
            HexaLqr(Stepped::new(AnyController::Six(Box::new(lqr)))),
        )
    })
}

/// One step at `t` (s) from `x` (12) to `thrusts` (one per rotor, N); `stats` may be
/// null.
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

/// Rotor `rotor` (1 to the rotor count) gives no thrust from the next step on.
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
