//! `HexaProblem`: a problem file or text, checked as `hexa-mpc` checks it; what builds the
//! other handles as `track` builds them.

use std::ffi::c_char;

use hexa_control::{FlatnessReference, Reference};
use hexa_sim::{AnyProblem, Problem};

use crate::ffi::{give, guard, object, take_back, text, write, Failure, HexaStatus};
use crate::{HEXA_MAX_ROTORS, HEXA_NX};

/// A checked problem (opaque), of any rotor count. Immutable once made: it may be shared
/// between threads.
pub struct HexaProblem {
    pub(crate) problem: AnyProblem,
    /// Its reference, built once: sampling it allocates nothing.
    reference: AnyReference,
}

/// A problem's reference, of its rotor count.
enum AnyReference {
    Four(FlatnessReference<4>),
    Six(FlatnessReference<6>),
    Eight(FlatnessReference<8>),
    Twelve(FlatnessReference<12>),
}

impl HexaProblem {
    /// The hexacopter's problem, for what flies six rotors only (`what`: the function,
    /// named in the error another count gets).
    pub(crate) fn six(&self, what: &str) -> Result<&Problem, Failure> {
        match &self.problem {
            AnyProblem::Six(p) => Ok(p),
            other => Err(Failure::invalid(format!(
                "{what}: the problem's vehicle has {} rotors: it takes six-rotor vehicles (the model, the reference, the MPC and the LQR of a problem take 4, 8 and 12)",
                other.rotor_count()
            ))),
        }
    }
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
    /// The vehicle's number of rotors (4, 6, 8 or 12): the length of every thrust array
    /// of this problem's model, reference and controllers.
    pub rotors: usize,
    /// The thrusts acting at the start, N: the first `rotors` entries (the rest 0).
    pub initial_thrusts: [f64; HEXA_MAX_ROTORS],
}

fn checked(p: Result<AnyProblem, hexa_sim::ProblemError>) -> Result<HexaProblem, Failure> {
    let problem = p.map_err(|e| Failure::new(HexaStatus::HexaProblemError, e))?;
    let reference = match &problem {
        AnyProblem::Four(p) => AnyReference::Four(p.reference()),
        AnyProblem::Six(p) => AnyReference::Six(p.reference()),
        AnyProblem::Eight(p) => AnyReference::Eight(p.reference()),
        AnyProblem::Twelve(p) => AnyReference::Twelve(p.reference()),
    };
    Ok(HexaProblem { problem, reference })
}

/// Reads the problem file at `path` (NUL-terminated, UTF-8; a vehicle of 4, 6, 8 or 12
/// rotors) into `*out`.
#[no_mangle]
pub unsafe extern "C" fn hexa_problem_load(
    path: *const c_char,
    out: *mut *mut HexaProblem,
) -> HexaStatus {
    guard(|| {
        let path = text(path, "path")?;
        give(
            out,
            checked(hexa_sim::load_any(std::path::Path::new(path)))?,
        )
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
            checked(hexa_sim::parse_any(&format!("<{name}>"), toml, name))?,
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
        let info = hexa_sim::with_problem!(&object(problem, "problem")?.problem, p => {
            let sc = p.scenario();
            let thrusts = sc.initial_thrusts();
            let mut initial_thrusts = [0.0; HEXA_MAX_ROTORS];
            initial_thrusts[..thrusts.len()].copy_from_slice(thrusts.as_slice());
            HexaProblemInfo {
                control_rate: sc.control_rate(),
                plant_step: sc.dt(),
                steps_per_control: sc.steps_per_control(),
                control_steps: sc.control_steps(),
                duration: sc.duration(),
                initial_state: (*sc.initial()).into(),
                rotors: thrusts.len(),
                initial_thrusts,
            }
        });
        let slot = crate::ffi::object_mut(out, "out")?;
        *slot = info;
        Ok(())
    })
}

/// The problem's reference at `t` (s): state (12) into `state`, thrusts (one per rotor:
/// `HexaProblemInfo::rotors`) into `thrusts` (either may be null).
#[no_mangle]
pub unsafe extern "C" fn hexa_problem_reference(
    problem: *const HexaProblem,
    t: f64,
    state: *mut f64,
    thrusts: *mut f64,
) -> HexaStatus {
    guard(|| {
        let p = object(problem, "problem")?;
        if !t.is_finite() {
            return Err(Failure::invalid(format!("t: {t}: must be finite")));
        }
        match &p.reference {
            AnyReference::Four(r) => sample(r, t, state, thrusts),
            AnyReference::Six(r) => sample(r, t, state, thrusts),
            AnyReference::Eight(r) => sample(r, t, state, thrusts),
            AnyReference::Twelve(r) => sample(r, t, state, thrusts),
        }
    })
}

fn sample<const ROTORS: usize>(
    r: &FlatnessReference<ROTORS>,
    t: f64,
    state: *mut f64,
    thrusts: *mut f64,
) -> crate::ffi::Outcome {
    let r = r.at(t);
    if !state.is_null() {
        write(state, "state", r.x.as_slice())?;
    }
    if !thrusts.is_null() {
        write(thrusts, "thrusts", r.thrusts.as_slice())?;
    }
    Ok(())
}

/// Frees a problem (null is ignored).
#[no_mangle]
pub unsafe extern "C" fn hexa_problem_free(problem: *mut HexaProblem) {
    take_back(problem);
}
