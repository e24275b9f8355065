//! `HexaMpcSettings` and `HexaWaypoints`: an MPC described from C (what a problem file's
//! `[controller]` and `[trajectory]` give), checked into the library's own types.

use hexa_control::{MpcConfig, SolverKind, Trajectory, Waypoints, Weights};
use hexa_model::{State, NU};
use nalgebra::Vector3;

use crate::ffi::{guard, object, object_mut, Failure, HexaStatus};
use crate::{HEXA_NU, HEXA_NX};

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

pub(crate) fn trajectory(w: *const HexaWaypoints) -> Result<Trajectory, Failure> {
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
pub(crate) fn weights(
    prefix: &str,
    q: [f64; HEXA_NX],
    r: [f64; HEXA_NU],
) -> Result<Weights, Failure> {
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
        let w = Weights::<NU>::interface_defaults();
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

pub(crate) fn config(s: &HexaMpcSettings) -> Result<MpcConfig, Failure> {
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
