//! `HexaProblem`: a problem file or text, checked as `hexa-mpc` checks it; what builds the
//! other handles as `track` builds them.

use std::ffi::c_char;

use hexa_control::FlatnessReference;
use hexa_sim::Problem;

use crate::ffi::{give, guard, object, take_back, text, write, Failure, HexaStatus};
use crate::{HEXA_NU, HEXA_NX};

/// A checked problem (opaque). Immutable once made: it may be shared between threads.
pub struct HexaProblem {
    pub(crate) problem: Problem,
    /// Its reference, built once: sampling it allocates nothing.
    reference: FlatnessReference,
}

/// The timing and the start of a problem.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default)]
pub struct HexaProblemInfo {
    /// Control steps per second, Hz. Step `k` is at `t = k / control_rate` (the loop's
    /// own times: `k * (1 / control_rate)` differs in the last bits).
    pub control_rate: f64,
    /// The plant's integration step, s.
    pub plant_step: f64,
    /// Plant steps per control step.
    pub steps_per_control: usize,
    /// Control steps the problem flies.
    pub control_steps: usize,
    /// Simulated duration, s.
    pub duration: f64,
    /// The initial state (`x y z u v w φ θ ψ p q r`).
    pub initial_state: [f64; HEXA_NX],
    /// The thrusts acting at the start, N.
    pub initial_thrusts: [f64; HEXA_NU],
}

fn checked(p: Result<Problem, hexa_sim::ProblemError>) -> Result<HexaProblem, Failure> {
    p.map(|problem| HexaProblem {
        reference: problem.reference(),
        problem,
    })
    .map_err(|e| Failure::new(HexaStatus::HexaProblemError, e))
}

/// Reads the problem file at `path` (NUL-terminated, UTF-8) into `*out`.
#[no_mangle]
pub unsafe extern "C" fn hexa_problem_load(
    path: *const c_char,
    out: *mut *mut HexaProblem,
) -> HexaStatus {
    guard(|| {
        let path = text(path, "path")?;
        give(out, checked(hexa_sim::load(std::path::Path::new(path)))?)
    })
}

/// Reads problem text (TOML, NUL-terminated) into `*out`; `name` is the problem's name
/// and what errors call the file.
#[no_mangle]
pub unsafe extern "C" fn hexa_problem_parse(
    toml: *const c_char,
    name: *const c_char,
    out: *mut *mut HexaProblem,
) -> HexaStatus {
    guard(|| {
        let (toml, name) = (text(toml, "toml")?, text(name, "name")?);
        give(
            out,
            checked(hexa_sim::parse(&format!("<{name}>"), toml, name))?,
        )
    })
}

/// The problem's timing and start, into `*out`.
#[no_mangle]
pub unsafe extern "C" fn hexa_problem_info(
    problem: *const HexaProblem,
    out: *mut HexaProblemInfo,
) -> HexaStatus {
    guard(|| {
        let sc = object(problem, "problem")?.problem.scenario();
        let info = HexaProblemInfo {
            control_rate: sc.control_rate(),
            plant_step: sc.dt(),
            steps_per_control: sc.steps_per_control(),
            control_steps: sc.control_steps(),
            duration: sc.duration(),
            initial_state: (*sc.initial()).into(),
            initial_thrusts: sc.initial_thrusts().into(),
        };
        let slot = crate::ffi::object_mut(out, "out")?;
        *slot = info;
        Ok(())
    })
}

/// The problem's reference at `t` (s): state (12) into `state`, thrusts (6) into
/// `thrusts` (either may be null).
#[no_mangle]
pub unsafe extern "C" fn hexa_problem_reference(
    problem: *const HexaProblem,
    t: f64,
    state: *mut f64,
    thrusts: *mut f64,
) -> HexaStatus {
    use hexa_control::Reference;
    guard(|| {
        let p = object(problem, "problem")?;
        if !t.is_finite() {
            return Err(Failure::invalid(format!("t: {t}: must be finite")));
        }
        let r = p.reference.at(t);
        if !state.is_null() {
            write(state, "state", r.x.as_slice())?;
        }
        if !thrusts.is_null() {
            write(thrusts, "thrusts", r.thrusts.as_slice())?;
        }
        Ok(())
    })
}

/// Frees a problem (null is ignored).
#[no_mangle]
pub unsafe extern "C" fn hexa_problem_free(problem: *mut HexaProblem) {
    take_back(problem);
}
