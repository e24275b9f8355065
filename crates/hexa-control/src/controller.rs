//! The seam between controllers and whoever runs them (simulator, bench, user code).

use hexa_model::{Disturbance, Model, State, Thrusts, NU};
use hexa_qp::{BackendReport, QpStatus};
use nalgebra::Vector3;
use thiserror::Error;

use crate::flatness::{Flatness, RefPoint};
use crate::trajectory::Trajectory;
use hexa_model::ConfigError;

/// What a controller tracks: states and thrusts of the model along time. Sampled at
/// every stage of every step, so `at` should not allocate.
pub trait Reference<const ROTORS: usize = NU>: Send {
    /// State, thrusts and state derivative of the reference at time `t`, s.
    fn at(&self, t: f64) -> RefPoint<ROTORS>;

    /// The mean wind (E, m/s) has changed; a reference that depends on it re-derives
    /// itself. Default: ignored.
    fn set_wind(&mut self, _wind_e: Vector3<f64>) {}

    /// The disturbance (wind, body force and moment) has changed: an estimator's
    /// estimate. Default: the wind alone.
    fn set_disturbance(&mut self, d: &Disturbance) {
        self.set_wind(d.wind_e);
    }

    /// Only the rotors marked `true` work now; a reference that allocates thrusts
    /// re-allocates over them. Default: ignored.
    fn set_healthy(&mut self, _healthy: [bool; ROTORS]) {}
}

/// The flatness reference: a flat-output trajectory (position and yaw) and the flatness
/// map of one vehicle with a known mean wind that turns it into model states and thrusts.
#[derive(Debug, Clone)]
pub struct FlatnessReference<const ROTORS: usize = NU> {
    trajectory: Trajectory,
    flatness: Flatness<ROTORS>,
}

impl<const ROTORS: usize> FlatnessReference<ROTORS> {
    /// `trajectory` through the flatness map of `model` with the mean wind `wind_e`.
    #[must_use]
    pub fn new(trajectory: Trajectory, model: Model<ROTORS>, wind_e: Vector3<f64>) -> Self {
        Self {
            trajectory,
            flatness: Flatness::new(model, wind_e),
        }
    }

    /// The flat-output trajectory.
    #[must_use]
    pub fn trajectory(&self) -> &Trajectory {
        &self.trajectory
    }

    /// The flatness map.
    #[must_use]
    pub fn flatness(&self) -> &Flatness<ROTORS> {
        &self.flatness
    }
}

impl<const ROTORS: usize> Reference<ROTORS> for FlatnessReference<ROTORS> {
    fn at(&self, t: f64) -> RefPoint<ROTORS> {
        self.flatness.reference(&self.trajectory.sample(t))
    }

    fn set_wind(&mut self, wind_e: Vector3<f64>) {
        self.flatness.set_wind(wind_e);
    }

    fn set_disturbance(&mut self, d: &Disturbance) {
        self.flatness.set_disturbance(d);
    }

    fn set_healthy(&mut self, healthy: [bool; ROTORS]) {
        self.flatness.set_healthy(healthy);
    }
}

/// What acted when the optimiser gave no usable answer.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Fallback {
    /// The previous plan, shifted by one step.
    ShiftedPlan,
    /// The LQR about the reference.
    Lqr,
}

impl Fallback {
    /// Name as in logs.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Self::ShiftedPlan => "shifted-plan",
            Self::Lqr => "lqr",
        }
    }
}

/// Per-step statistics.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepStats<const ROTORS: usize = NU> {
    /// Time in the QP solver call alone, µs (0 for controllers without one).
    pub solve_us: f64,
    /// QP outcome, if a QP was solved.
    pub qp_status: Option<QpStatus>,
    /// The QP's objective at the solver's answer (deviation coordinates).
    pub objective: Option<f64>,
    /// Solver iterations (interior-point or ADMM iterations, active-set recursions).
    pub iterations: u32,
    /// Set when the command did not come from this step's optimisation.
    pub fallback: Option<Fallback>,
    /// Some working rotor's thrust sits at a limit (within 1e-6 N), planned or clipped.
    pub saturated: bool,
    /// The rotors whose command was clipped: beyond a limit, cut to it ([`Clip::cut`]).
    /// An MPC plans within the limits, so this is what no plan asked for.
    pub clipped: [bool; ROTORS],
    /// The largest KKT residual of the answer, from the problem's data, when it was checked
    /// (every answer with `MpcConfig::with_verify`, and every inexact one).
    pub kkt_residual: Option<f64>,
    /// The backend said solved, but the answer failed the KKT check (not flown).
    pub verify_failed: bool,
    /// Where the step's time went, phase by phase (zero for phases a controller lacks).
    pub phases: PhaseTimes,
    /// The measured state was too far from the prediction stage 0 was linearised at, so
    /// feedback linearised it again at the measurement (and the backend prepared again).
    pub relinearised: bool,
    /// The solve stopped at the deadline's iteration budget and its best iterate was
    /// flown, its thrusts moved into their bounds (its KKT residual in
    /// `kkt_residual`).
    pub deadline_exit: bool,
    /// The largest slack of the answer flown, in its bound's unit (rad for tilt): how far
    /// the plan violates a soft bound; `None` without soft bounds or without an answer.
    pub max_slack: Option<f64>,
    /// How many bound sides the answer flown holds that the shifted plan it started from
    /// did not, or leaves that the plan held (rows of thrust, tilt and slew bounds, each
    /// side within 1e-6 of its bound, relative to 1 + |bound|): how far the active set
    /// moved in one step, what an active-set guess from the plan has to find. `None`
    /// without a plan to start from or without an answer flown.
    pub active_changes: Option<usize>,
}

// By hand: an array's `Default` is not derived for a generic length.
impl<const ROTORS: usize> Default for StepStats<ROTORS> {
    fn default() -> Self {
        Self {
            solve_us: 0.0,
            qp_status: None,
            objective: None,
            iterations: 0,
            fallback: None,
            saturated: false,
            clipped: [false; ROTORS],
            kkt_residual: None,
            verify_failed: false,
            phases: PhaseTimes::default(),
            relinearised: false,
            deadline_exit: false,
            max_slack: None,
            active_changes: None,
        }
    }
}

impl<const ROTORS: usize> StepStats<ROTORS> {
    /// Takes in what a clip of the command did.
    pub fn note(&mut self, clip: Clip<ROTORS>) {
        self.saturated |= clip.at_limit;
        for (c, cut) in self.clipped.iter_mut().zip(clip.cut) {
            *c |= cut;
        }
    }
}

/// Wall time of each phase of a real-time step, µs. The first four run in
/// [`Controller::prepare`], before the measurement; the last two in [`Controller::step`],
/// between the measurement and the command.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PhaseTimes {
    /// Sampling the reference over the horizon.
    pub reference_us: f64,
    /// Linearising and discretising the stages (ZOH) and writing them into the QP.
    pub linearise_us: f64,
    /// The terminal cost.
    pub terminal_us: f64,
    /// The backend's preparation: taking the values, and (Riccati) the active-set
    /// guess's factorisation, the whole backward recursion.
    pub qp_prepare_us: f64,
    /// The backend's answer for the measured state: a back-substitution and a forward
    /// pass when the guess holds, else the whole solve (Clarabel and OSQP: always).
    pub qp_feedback_us: f64,
    /// Checking the answer's KKT residuals against the QP data.
    pub verify_us: f64,
    /// What the QP backend reports of its part of the two phases, in its own terms
    /// (its phases' time; for the Riccati backend whether the prepared work held for the
    /// measured state); `None` for a controller without a backend.
    pub backend: Option<BackendReport>,
    /// Whether the terminal cost was updated this step (the MPC's: one Riccati step
    /// towards the DARE of the last stage's pair, every step).
    pub terminal_solved: bool,
    /// Stages whose linearisation and ZOH were computed this step (the others kept
    /// theirs: their points had not moved).
    pub stages_linearised: usize,
}

/// One control step's result.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControlOutput<const ROTORS: usize = NU> {
    /// The time the command is for, s.
    pub t: f64,
    /// The command, N, within the rotor limits.
    pub thrusts: Thrusts<ROTORS>,
    /// The reference at this step's time.
    pub reference: RefPoint<ROTORS>,
    /// What the step cost and how it ended.
    pub stats: StepStats<ROTORS>,
}

/// Errors that stop a controller (bad configuration or a state outside the model's
/// domain); solver failures are not errors, they are handled by fallbacks.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum ControlError {
    /// A state outside the model's domain.
    #[error(transparent)]
    Model(#[from] hexa_model::ModelError),
    /// A Riccati equation of a design has no usable solution.
    #[error(transparent)]
    Riccati(#[from] crate::riccati::RiccatiError),
    /// The QP backend refused its set-up.
    #[error(transparent)]
    Qp(#[from] hexa_qp::QpError),
    /// A setting out of range, or a backend this build does not carry.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// The second phase of a real-time step was asked for without the first.
    #[error("feedback without a prepared step: call prepare(t) first")]
    NotPrepared,
}

/// A feedback controller: owns its workspace, allocates nothing per step.
///
/// A step can be split the way real-time iteration intends: [`Controller::prepare`]
/// before the measurement arrives, then [`Controller::step`] with it, which then does only
/// what needs the state. Calling `step` alone does both.
pub trait Controller<const ROTORS: usize = NU>: Send {
    /// Everything of the step at time `t` that does not need the measured state (for the
    /// MPC: the reference, the linearisation along the shifted plan, the QP, and with the
    /// Riccati backend the backward recursion). Default: nothing to prepare.
    ///
    /// # Errors
    /// [`ControlError`] when the prediction and the reference leave the model's domain.
    fn prepare(&mut self, _t: f64) -> Result<(), ControlError> {
        Ok(())
    }

    /// Command for the measured state `x` at time `t`, s (after [`Controller::prepare`]
    /// for the same `t`, the rest of that step; otherwise the whole step).
    ///
    /// # Errors
    /// [`ControlError`] when the state is outside the model's domain; solver failures
    /// are handled inside (fallback) and reported in the stats.
    fn step(&mut self, t: f64, x: &State) -> Result<ControlOutput<ROTORS>, ControlError>;

    /// Rotor `index` (0-based) has failed: plan with its thrust bound at zero from now on.
    fn rotor_failed(&mut self, index: usize);

    /// The mean wind the controller assumes, E, m/s.
    fn set_wind(&mut self, wind_e: Vector3<f64>);

    /// The disturbance the controller assumes from its next [`Controller::prepare`] on:
    /// wind (E), body force and moment (B), as an estimator estimates them each step.
    /// Default: the wind alone (for controllers that model no force or moment).
    fn set_disturbance(&mut self, d: &Disturbance) {
        self.set_wind(d.wind_e);
    }

    /// Name as in summaries: "mpc", "lqr", "open-loop".
    fn name(&self) -> &'static str;

    /// The QP backend that solves this controller's problem, if it has one.
    fn backend(&self) -> Option<&'static str> {
        None
    }

    /// The prediction horizon in stages, if the controller has one.
    fn horizon(&self) -> Option<usize> {
        None
    }

    /// The iterations a solve may take before the step's deadline, if it has one.
    fn iteration_budget(&self) -> Option<u32> {
        None
    }

    /// The plan of the last step, for a controller that plans ahead: the predicted states
    /// (N + 1, from the step's state) and thrusts (N). `None` otherwise.
    fn plan(&self) -> Option<(&[State], &[Thrusts<ROTORS>])> {
        None
    }
}

impl<const ROTORS: usize, C: Controller<ROTORS> + ?Sized> Controller<ROTORS> for Box<C> {
    fn prepare(&mut self, t: f64) -> Result<(), ControlError> {
        (**self).prepare(t)
    }
    fn step(&mut self, t: f64, x: &State) -> Result<ControlOutput<ROTORS>, ControlError> {
        (**self).step(t, x)
    }
    fn rotor_failed(&mut self, index: usize) {
        (**self).rotor_failed(index);
    }
    fn set_wind(&mut self, wind_e: Vector3<f64>) {
        (**self).set_wind(wind_e);
    }
    fn set_disturbance(&mut self, d: &Disturbance) {
        (**self).set_disturbance(d);
    }
    fn name(&self) -> &'static str {
        (**self).name()
    }
    fn backend(&self) -> Option<&'static str> {
        (**self).backend()
    }
    fn horizon(&self) -> Option<usize> {
        (**self).horizon()
    }
    fn iteration_budget(&self) -> Option<u32> {
        (**self).iteration_budget()
    }
    fn plan(&self) -> Option<(&[State], &[Thrusts<ROTORS>])> {
        (**self).plan()
    }
}

/// The [`Controller`] methods a wrapper passes through unchanged (what flies: its
/// name, backend, horizon, iteration budget and plan) to the wrapped controller in `self.$field`.
macro_rules! forward_identity {
    ($field:ident) => {
        fn name(&self) -> &'static str {
            self.$field.name()
        }

        fn backend(&self) -> Option<&'static str> {
            self.$field.backend()
        }

        fn horizon(&self) -> Option<usize> {
            self.$field.horizon()
        }

        fn iteration_budget(&self) -> Option<u32> {
            self.$field.iteration_budget()
        }

        fn plan(&self) -> Option<(&[hexa_model::State], &[hexa_model::Thrusts<ROTORS>])> {
            $crate::controller::Controller::plan(&self.$field)
        }
    };
}
pub(crate) use forward_identity;

/// State error `x − x_ref` with the yaw error wrapped to (−π, π].
#[must_use]
pub fn state_error(x: &State, x_ref: &State) -> State {
    let mut e = x - x_ref;
    e[hexa_model::layout::PSI] = hexa_model::wrap_angle(e[hexa_model::layout::PSI]);
    e
}

/// Per-rotor thrust limits, N. A failed rotor has both at zero.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ThrustLimits<const ROTORS: usize = NU> {
    /// Lower limits.
    pub lo: Thrusts<ROTORS>,
    /// Upper limits.
    pub hi: Thrusts<ROTORS>,
}

impl<const ROTORS: usize> ThrustLimits<ROTORS> {
    /// The same limits on every rotor.
    #[must_use]
    pub fn new(t_min: f64, t_max: f64) -> Self {
        Self {
            lo: Thrusts::<ROTORS>::repeat(t_min),
            hi: Thrusts::<ROTORS>::repeat(t_max),
        }
    }

    /// Rotor `index` (0-based) gives no thrust from now on.
    pub fn fail(&mut self, index: usize) {
        self.lo[index] = 0.0;
        self.hi[index] = 0.0;
    }

    /// Which rotors still work.
    #[must_use]
    pub fn healthy(&self) -> [bool; ROTORS] {
        std::array::from_fn(|i| self.hi[i] > 0.0)
    }

    /// A step's output commanding `thrusts` clipped to these limits, with what the clip
    /// did in its statistics (for controllers whose law knows no limits).
    #[must_use]
    pub fn output(
        &self,
        t: f64,
        mut thrusts: Thrusts<ROTORS>,
        reference: RefPoint<ROTORS>,
    ) -> ControlOutput<ROTORS> {
        let mut stats = StepStats::default();
        stats.note(self.clip(&mut thrusts));
        ControlOutput {
            t,
            thrusts,
            reference,
            stats,
        }
    }

    /// Clips to the limits, saying what that did.
    pub fn clip(&self, t: &mut Thrusts<ROTORS>) -> Clip<ROTORS> {
        let mut c = Clip::default();
        for i in 0..ROTORS {
            let working = self.hi[i] > self.lo[i];
            if working && (t[i] <= self.lo[i] + 1e-6 || t[i] >= self.hi[i] - 1e-6) {
                c.at_limit = true;
            }
            let clipped = t[i].clamp(self.lo[i], self.hi[i]);
            c.cut[i] = working && (clipped - t[i]).abs() > CLIP_TOLERANCE;
            t[i] = clipped;
        }
        c
    }
}

/// How far beyond a limit a command must lie to count as clipped, N: far below what
/// matters to a flight, above the feasibility tolerance of every QP backend (a plan at
/// its bound comes back within 1e-6 N of it from the interior points, 1e-4 N from OSQP).
pub const CLIP_TOLERANCE: f64 = 1e-3;

/// What clipping a command to the rotors' limits did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Clip<const ROTORS: usize = NU> {
    /// Some working rotor's thrust is at a limit (within 1e-6 N), as planned or cut to it.
    /// A failed rotor, pinned at zero, does not count.
    pub at_limit: bool,
    /// The working rotors whose command lay beyond a limit by more than
    /// [`CLIP_TOLERANCE`] and was cut to it: what the controller asked for and did not
    /// get (a failed rotor's command is set to zero, not counted).
    pub cut: [bool; ROTORS],
}

impl<const ROTORS: usize> Default for Clip<ROTORS> {
    fn default() -> Self {
        Self {
            at_limit: false,
            cut: [false; ROTORS],
        }
    }
}
