//! The seam between controllers and whoever runs them (simulator, bench, user code).

use hexa_model::{State, Thrusts, NU};
use hexa_qp::QpStatus;
use nalgebra::Vector3;
use thiserror::Error;

use crate::flatness::{Flatness, RefPoint};
use crate::trajectory::Trajectory;

/// The reference a controller tracks: a flat-output trajectory and the flatness map that
/// turns it into model states and thrusts.
#[derive(Debug, Clone)]
pub struct Reference {
    pub trajectory: Trajectory,
    pub flatness: Flatness,
}

impl Reference {
    /// State, thrusts and state derivative of the reference at time `t`, s.
    #[must_use]
    pub fn at(&self, t: f64) -> RefPoint {
        self.flatness.reference(&self.trajectory.sample(t))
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
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Self::ShiftedPlan => "shifted-plan",
            Self::Lqr => "lqr",
        }
    }
}

/// Per-step statistics.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct StepStats {
    /// Time in the QP solver call alone, µs (0 for controllers without one).
    pub solve_us: f64,
    /// QP outcome, if a QP was solved.
    pub qp_status: Option<QpStatus>,
    /// The QP's objective at the solver's answer (deviation coordinates).
    pub objective: Option<f64>,
    pub iterations: u32,
    /// Set when the command did not come from this step's optimisation.
    pub fallback: Option<Fallback>,
    /// Some thrust sits at a limit (within 1e-6 N).
    pub saturated: bool,
}

/// One control step's result.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControlOutput {
    /// The time the command is for, s.
    pub t: f64,
    pub thrusts: Thrusts,
    /// The reference at this step's time.
    pub reference: RefPoint,
    pub stats: StepStats,
}

/// Errors that stop a controller (bad configuration or a state outside the model's
/// domain); solver failures are not errors, they are handled by fallbacks.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum ControlError {
    #[error(transparent)]
    Model(#[from] hexa_model::ModelError),
    #[error(transparent)]
    Riccati(#[from] crate::riccati::RiccatiError),
    #[error(transparent)]
    Qp(#[from] hexa_qp::QpError),
    #[error("{0}")]
    Config(String),
}

/// A feedback controller: owns its workspace, allocates nothing per step.
pub trait Controller {
    /// Command for the measured state `x` at time `t`, s.
    ///
    /// # Errors
    /// [`ControlError`] when the state is outside the model's domain; solver failures
    /// are handled inside (fallback) and reported in the stats.
    fn step(&mut self, t: f64, x: &State) -> Result<ControlOutput, ControlError>;

    /// Rotor `index` (0-based) has failed: plan with its thrust bound at zero from now on.
    fn rotor_failed(&mut self, index: usize);

    /// The mean wind the controller assumes, E, m/s.
    fn set_wind(&mut self, wind_e: Vector3<f64>);

    /// Name as in summaries: "mpc", "lqr", "open-loop".
    fn name(&self) -> &'static str;
}

/// State error `x − x_ref` with the yaw error wrapped to (−π, π].
#[must_use]
pub fn state_error(x: &State, x_ref: &State) -> State {
    let mut e = x - x_ref;
    e[hexa_model::PSI] = hexa_model::wrap_angle(e[hexa_model::PSI]);
    e
}

/// Per-rotor thrust limits, N. A failed rotor has both at zero.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ThrustLimits {
    pub lo: Thrusts,
    pub hi: Thrusts,
}

impl ThrustLimits {
    #[must_use]
    pub fn new(t_min: f64, t_max: f64) -> Self {
        Self {
            lo: Thrusts::repeat(t_min),
            hi: Thrusts::repeat(t_max),
        }
    }

    pub fn fail(&mut self, index: usize) {
        self.lo[index] = 0.0;
        self.hi[index] = 0.0;
    }

    #[must_use]
    pub fn healthy(&self) -> [bool; NU] {
        std::array::from_fn(|i| self.hi[i] > 0.0)
    }

    /// Clips to the limits; returns whether any working rotor's thrust was at or beyond
    /// one (a failed rotor, pinned at zero, does not count).
    pub fn clip(&self, t: &mut Thrusts) -> bool {
        let mut sat = false;
        for i in 0..NU {
            let working = self.hi[i] > self.lo[i];
            if working && (t[i] <= self.lo[i] + 1e-6 || t[i] >= self.hi[i] - 1e-6) {
                sat = true;
            }
            t[i] = t[i].clamp(self.lo[i], self.hi[i]);
        }
        sat
    }
}
