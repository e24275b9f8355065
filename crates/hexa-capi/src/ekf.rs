//! `HexaEkf`: the extended Kalman filter a problem's sensors and `[estimator]` describe,
//! fed readings and commands from C and asked for its estimate.

use hexa_estimation::{Ekf, Estimator, Observation, Reading};
use hexa_model::{Thrusts, NX};
use nalgebra::Vector3;

use crate::ffi::{
    finite_array, give, guard, object, object_mut, rotor_index, take_back, write_optional, Failure,
    HexaStatus, Outcome,
};
use crate::model::HexaDisturbance;
use crate::problem::HexaProblem;
use crate::sensors::HexaReading;
use crate::HEXA_NX;

/// The EKF (opaque). One thread at a time may use it; it may move between threads.
pub struct HexaEkf {
    ekf: Ekf,
}

/// A fix's kind (`HEXA_FIX_*`), and so how many values it has. An integer rather than an
/// enum so that a value outside the list is an error, not undefined behaviour.
pub type HexaFixKind = u32;
/// Position, E, m (3 values).
pub const HEXA_FIX_POSITION: HexaFixKind = 0;
/// Velocity, E, m/s (3 values).
pub const HEXA_FIX_VELOCITY: HexaFixKind = 1;
/// Euler angles φ, θ, ψ, rad (3 values).
pub const HEXA_FIX_ATTITUDE: HexaFixKind = 2;
/// Heading ψ, rad (1 value).
pub const HEXA_FIX_HEADING: HexaFixKind = 3;
/// Barometric altitude, m (1 value).
pub const HEXA_FIX_ALTITUDE: HexaFixKind = 4;

/// The estimate at a control step's time.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct HexaEstimate {
    /// The state to fly on (12).
    pub state: [f64; HEXA_NX],
    /// The disturbance estimated with it (the told wind, the body force and moment): what
    /// to tell the controller for its next step (`hexa_mpc_set_disturbance`).
    pub disturbance: HexaDisturbance,
    /// The time of the fused estimate behind it, s (older than the step's with delayed
    /// fusion).
    pub fused_t: f64,
    /// The fused state's covariance (12 × 12, symmetric).
    pub covariance: [f64; HEXA_NX * HEXA_NX],
}

/// The EKF `problem`'s sensors and `[estimator]` describe, as `track` flies it (on the
/// controller's model, started at t = 0 from the file's initial estimate), into `*out`.
/// A problem without an EKF is refused.
#[no_mangle]
pub unsafe extern "C" fn hexa_ekf_from_problem(
    problem: *const HexaProblem,
    out: *mut *mut HexaEkf,
) -> HexaStatus {
    guard(|| {
        let p = object(problem, "problem")?.six("hexa_ekf_from_problem")?;
        let ekf = p.build_ekf().map_err(Failure::invalid)?;
        give(out, HexaEkf { ekf })
    })
}

fn stamp(taken: f64, arrives: f64) -> Result<(), Failure> {
    if !(taken.is_finite() && arrives.is_finite() && arrives >= taken) {
        return Err(Failure::invalid(format!(
            "taken {taken}, arrives {arrives}: must be finite, arriving no earlier than taken"
        )));
    }
    Ok(())
}

fn read(ekf: *mut HexaEkf, taken: f64, arrives: f64, what: Observation) -> Outcome {
    let e = &mut object_mut(ekf, "ekf")?.ekf;
    stamp(taken, arrives)?;
    e.reading(&Reading {
        taken,
        arrives,
        what,
    })
    .map_err(Failure::invalid)
}

/// An IMU sample taken at `taken` (s) that reaches the filter at `arrives`: body rates
/// `gyro` (3, rad/s) and specific force `accel` (3, m/s²).
#[no_mangle]
pub unsafe extern "C" fn hexa_ekf_imu(
    ekf: *mut HexaEkf,
    taken: f64,
    arrives: f64,
    gyro: *const f64,
    accel: *const f64,
) -> HexaStatus {
    guard(|| {
        let gyro = Vector3::from(finite_array::<3>(gyro, "gyro")?);
        let accel = Vector3::from(finite_array::<3>(accel, "accel")?);
        read(
            ekf,
            taken,
            arrives,
            Observation::Imu {
                gyro,
                accel,
                samples: 1,
            },
        )
    })
}

/// A fix of kind `kind` (`HEXA_FIX_*`; its values in `values`: 3 or 1, as the kind says).
#[no_mangle]
pub unsafe extern "C" fn hexa_ekf_fix(
    ekf: *mut HexaEkf,
    kind: HexaFixKind,
    taken: f64,
    arrives: f64,
    values: *const f64,
) -> HexaStatus {
    guard(|| {
        let three = || finite_array::<3>(values, "values").map(Vector3::from);
        let one = || finite_array::<1>(values, "values").map(|v| v[0]);
        let what = match kind {
            HEXA_FIX_POSITION => Observation::Position(three()?),
            HEXA_FIX_VELOCITY => Observation::Velocity(three()?),
            HEXA_FIX_ATTITUDE => Observation::Attitude(three()?),
            HEXA_FIX_HEADING => Observation::Heading(one()?),
            HEXA_FIX_ALTITUDE => Observation::Altitude(one()?),
            _ => {
                return Err(Failure::invalid(format!(
                    "kind: {kind}: not a HEXA_FIX_ value (0..4)"
                )))
            }
        };
        read(ekf, taken, arrives, what)
    })
}

/// The command `thrusts` (6, N) sent at `t` (s): the prediction's input from then on.
#[no_mangle]
pub unsafe extern "C" fn hexa_ekf_command(
    ekf: *mut HexaEkf,
    t: f64,
    thrusts: *const f64,
) -> HexaStatus {
    guard(|| {
        let e = &mut object_mut(ekf, "ekf")?.ekf;
        let u = Thrusts::from(finite_array::<6>(thrusts, "thrusts")?);
        if !t.is_finite() {
            return Err(Failure::invalid(format!("t: {t}: must be finite")));
        }
        e.command(t, &u);
        Ok(())
    })
}

/// Rotor `rotor` (1 to 6) failed at `t` (s).
#[no_mangle]
pub unsafe extern "C" fn hexa_ekf_rotor_failed(
    ekf: *mut HexaEkf,
    t: f64,
    rotor: u32,
) -> HexaStatus {
    guard(|| {
        let i = rotor_index(rotor, hexa_model::NU)?;
        object_mut(ekf, "ekf")?.ekf.rotor_failed(t, i);
        Ok(())
    })
}

/// The estimate at `t` (s) into `*out` (before any reading: the prior, predicted). A
/// filter whose state has left the model's domain returns `HEXA_CONTROL_ERROR`.
#[no_mangle]
pub unsafe extern "C" fn hexa_ekf_estimate(
    ekf: *mut HexaEkf,
    t: f64,
    out: *mut HexaEstimate,
) -> HexaStatus {
    guard(|| {
        let e = &mut object_mut(ekf, "ekf")?.ekf;
        if out.is_null() {
            return Err(crate::ffi::null("out"));
        }
        let est = e
            .estimate(t)
            .ok_or_else(|| Failure::control(format!("no estimate at t = {t}")))?;
        let d = est
            .disturbance
            .unwrap_or_else(hexa_model::Disturbance::none);
        let mut answer = HexaEstimate {
            state: est.state.into(),
            disturbance: HexaDisturbance::from(&d),
            fused_t: f64::NAN,
            covariance: [f64::NAN; NX * NX],
        };
        if let Some(f) = est.fused {
            answer.fused_t = f.t;
            answer.covariance.copy_from_slice(f.cov.as_slice());
        }
        write_optional(out, answer);
        Ok(())
    })
}

/// A reading as the simulated sensors give it (`hexa_sensors_sample`).
#[no_mangle]
pub unsafe extern "C" fn hexa_ekf_reading(
    ekf: *mut HexaEkf,
    reading: *const HexaReading,
) -> HexaStatus {
    guard(|| {
        let r = crate::sensors::reading(object(reading, "reading")?)?;
        stamp(r.taken, r.arrives)?;
        object_mut(ekf, "ekf")?
            .ekf
            .reading(&r)
            .map_err(Failure::invalid)
    })
}

/// The disturbance the filter assumes now, into `*out`: what the loop tells the
/// controller when the filter joins it, before the first step.
#[no_mangle]
pub unsafe extern "C" fn hexa_ekf_disturbance(
    ekf: *const HexaEkf,
    out: *mut HexaDisturbance,
) -> HexaStatus {
    guard(|| {
        let d = object(ekf, "ekf")?
            .ekf
            .disturbance()
            .unwrap_or_else(hexa_model::Disturbance::none);
        *object_mut(out, "out")? = HexaDisturbance::from(&d);
        Ok(())
    })
}

/// Frees an EKF (null is ignored).
#[no_mangle]
pub unsafe extern "C" fn hexa_ekf_free(ekf: *mut HexaEkf) {
    take_back(ekf);
}
