//! `HexaModel`: the vehicle model (`f`, its analytic Jacobians, hover), the disturbance
//! as C passes it, and the map from thrust to the normalised motor command autopilots take.

use hexa_model::motor::ThrustCurve;
use hexa_model::{with_model, AnyModel, Disturbance, Model, State, Thrusts, NX};
use nalgebra::Vector3;

use crate::ffi::{
    finite_array, give, guard, object, object_mut, take_back, write, Failure, HexaStatus,
};
use crate::problem::HexaProblem;

/// The vehicle model (opaque), of any rotor count. Immutable: it may be shared between
/// threads.
pub struct HexaModel {
    model: AnyModel,
}

impl HexaModel {
    /// The hexacopter's model, for what takes six rotors only (`what`: the function,
    /// named in the error another count gets).
    pub(crate) fn six(&self, what: &str) -> Result<&Model, Failure> {
        match &self.model {
            AnyModel::Six(m) => Ok(m),
            other => Err(Failure::invalid(format!(
                "{what}: the model has {} rotors: it takes six-rotor models (hexa_mpc_from_problem and hexa_lqr_from_problem fly 4, 8 and 12)",
                other.rotor_count()
            ))),
        }
    }
}

/// What acts on the body beyond the thrusts.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default)]
pub struct HexaDisturbance {
    /// Wind velocity, E, m/s.
    pub wind: [f64; 3],
    /// Force on the body, B, N.
    pub force: [f64; 3],
    /// Moment on the body, B, N m.
    pub moment: [f64; 3],
}

impl From<&Disturbance> for HexaDisturbance {
    fn from(d: &Disturbance) -> Self {
        Self {
            wind: d.wind_e.into(),
            force: d.force_b.into(),
            moment: d.moment_b.into(),
        }
    }
}

/// The disturbance `d` points at (null: none), every value finite.
pub(crate) fn disturbance(d: *const HexaDisturbance) -> Result<Disturbance, Failure> {
    // SAFETY: null is none; otherwise the caller's contract is one readable struct.
    let Some(d) = (unsafe { d.as_ref() }) else {
        return Ok(Disturbance::none());
    };
    let v = |name: &str, a: &[f64; 3]| finite_array::<3>(a.as_ptr(), name).map(Vector3::from);
    Ok(Disturbance {
        wind_e: v("disturbance.wind", &d.wind)?,
        force_b: v("disturbance.force", &d.force)?,
        moment_b: v("disturbance.moment", &d.moment)?,
    })
}

/// The model of docs/model.md with the default vehicle (the paper's hexacopter), into `*out`.
#[no_mangle]
pub unsafe extern "C" fn hexa_model_default(out: *mut *mut HexaModel) -> HexaStatus {
    guard(|| {
        give(
            out,
            HexaModel {
                model: AnyModel::Six(Model::default()),
            },
        )
    })
}

/// The controller's model of `problem` (its `[controller.vehicle]`, else the plant's),
/// into `*out`.
#[no_mangle]
pub unsafe extern "C" fn hexa_model_from_problem(
    problem: *const HexaProblem,
    out: *mut *mut HexaModel,
) -> HexaStatus {
    guard(|| {
        use hexa_sim::AnyProblem as P;
        let model = match &object(problem, "problem")?.problem {
            P::Four(p) => AnyModel::Four(p.controller_model()),
            P::Six(p) => AnyModel::Six(p.controller_model()),
            P::Eight(p) => AnyModel::Eight(p.controller_model()),
            P::Twelve(p) => AnyModel::Twelve(p.controller_model()),
        };
        give(out, HexaModel { model })
    })
}

/// The model's number of rotors (4, 6, 8 or 12: the length of its thrust arrays), into
/// `*out`.
#[no_mangle]
pub unsafe extern "C" fn hexa_model_rotor_count(
    model: *const HexaModel,
    out: *mut usize,
) -> HexaStatus {
    guard(|| {
        let n = object(model, "model")?.model.rotor_count();
        *object_mut(out, "out")? = n;
        Ok(())
    })
}

/// The state and the thrusts (as many as `_m` has rotors) `x` and `thrusts` point at.
fn point<const ROTORS: usize>(
    _m: &Model<ROTORS>,
    x: *const f64,
    thrusts: *const f64,
) -> Result<(State, Thrusts<ROTORS>), Failure> {
    Ok((
        State::from(finite_array::<NX>(x, "x")?),
        Thrusts::from(finite_array::<ROTORS>(thrusts, "thrusts")?),
    ))
}

fn model_error(e: hexa_model::ModelError) -> Failure {
    Failure::new(HexaStatus::HexaModelError, e)
}

/// `ẋ = f(x, T, d)` into `xdot` (12), `thrusts` one per rotor; `disturbance` may be
/// null (none).
#[no_mangle]
pub unsafe extern "C" fn hexa_model_f(
    model: *const HexaModel,
    x: *const f64,
    thrusts: *const f64,
    disturbance: *const HexaDisturbance,
    xdot: *mut f64,
) -> HexaStatus {
    guard(|| {
        with_model!(&object(model, "model")?.model, m => {
            let (x, t) = point(m, x, thrusts)?;
            let d = self::disturbance(disturbance)?;
            let f = m.f(&x, &t, &d).map_err(model_error)?;
            write(xdot, "xdot", f.as_slice())
        })
    })
}

/// The analytic Jacobians at (x, T, d): `a` = ∂f/∂x (12 × 12) and `b` = ∂f/∂T (12 × the
/// rotor count), row-major (either may be null).
#[no_mangle]
pub unsafe extern "C" fn hexa_model_jacobians(
    model: *const HexaModel,
    x: *const f64,
    thrusts: *const f64,
    disturbance: *const HexaDisturbance,
    a: *mut f64,
    b: *mut f64,
) -> HexaStatus {
    guard(|| {
        with_model!(&object(model, "model")?.model, m => {
            let (x, t) = point(m, x, thrusts)?;
            let d = self::disturbance(disturbance)?;
            let j = m.jacobians(&x, &t, &d).map_err(model_error)?;
            if !a.is_null() {
                write(a, "a", j.A.transpose().as_slice())?;
            }
            if !b.is_null() {
                write(b, "b", j.B.transpose().as_slice())?;
            }
        });
        Ok(())
    })
}

/// The rotors' thrusts in hover, N (one per rotor: the weight shared by six for the
/// paper's hexacopter), into `out`.
#[no_mangle]
pub unsafe extern "C" fn hexa_model_hover_thrusts(
    model: *const HexaModel,
    out: *mut f64,
) -> HexaStatus {
    guard(|| {
        with_model!(&object(model, "model")?.model, m => {
            write(out, "out", m.vehicle.hover_thrusts().as_slice())
        })
    })
}

/// Frees a model (null is ignored).
#[no_mangle]
pub unsafe extern "C" fn hexa_model_free(model: *mut HexaModel) {
    take_back(model);
}

fn curve(t_max: f64, factor: f64) -> Result<ThrustCurve, Failure> {
    ThrustCurve::new(t_max, factor).map_err(Failure::invalid)
}

/// The normalised motor command (0 to 1) that gives `thrust` (N) from a rotor of
/// maximum thrust `t_max` (N) under PX4's thrust model with factor `factor`
/// (`THR_MDL_FAC`: thrust / t_max = factor · s² + (1 − factor) · s), into `*out`. A
/// thrust outside 0..t_max is clamped to it.
#[no_mangle]
pub unsafe extern "C" fn hexa_thrust_to_command(
    thrust: f64,
    t_max: f64,
    factor: f64,
    out: *mut f64,
) -> HexaStatus {
    guard(|| {
        if !thrust.is_finite() {
            return Err(Failure::invalid(format!(
                "thrust: {thrust}: must be finite"
            )));
        }
        let s = curve(t_max, factor)?.command(thrust);
        *object_mut(out, "out")? = s;
        Ok(())
    })
}

/// The thrust (N) a normalised motor command `command` (0 to 1, clamped to it) gives
/// under the same model, into `*out`.
#[no_mangle]
pub unsafe extern "C" fn hexa_command_to_thrust(
    command: f64,
    t_max: f64,
    factor: f64,
    out: *mut f64,
) -> HexaStatus {
    guard(|| {
        if !command.is_finite() {
            return Err(Failure::invalid(format!(
                "command: {command}: must be finite"
            )));
        }
        let t = curve(t_max, factor)?.thrust(command);
        *object_mut(out, "out")? = t;
        Ok(())
    })
}
