//! The controllers' settings as checked types: every choice is one enum (the problem file
//! deserialises into it, the CLI parses it with the `clap` feature), and every value is
//! checked where it is set, so no caller (a problem file, a CLI override, a program)
//! can hold an unchecked configuration.

use hexa_model::{Discretiser, NU};
use hexa_qp::{QpError, QpSettings};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

use crate::deadline::Deadline;
use crate::weights::Weights;

/// Longest MPC horizon accepted, stages.
pub const MAX_HORIZON: usize = 1000;
/// Largest tilt bound accepted, rad (the simulator stops a run at 1.5 rad of pitch).
pub const MAX_TILT_LIMIT: f64 = 1.5;

pub use hexa_model::ConfigError;

/// Which controller flies.
#[derive(Debug, Deserialize, Serialize, JsonSchema, Clone, Copy, PartialEq, Eq, Default)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "kebab-case")]
pub enum ControllerKind {
    /// The linear-time-varying MPC (default).
    #[default]
    Mpc,
    /// The LQR about hover, on the flatness reference.
    Lqr,
    /// The paper's Section VI mixer with constant inputs (its Fig. 3 scenario).
    OpenLoop,
    /// The geometric tracking controller on SE(3) of Lee, Leok and McClamroch, on the
    /// flatness reference: a baseline.
    Se3,
    /// A PX4-style cascade (position, velocity, attitude, rates), on the flatness
    /// reference: a baseline.
    Cascade,
}

impl ControllerKind {
    /// Every kind, in the order the docs list them.
    pub const ALL: [Self; 5] = [
        Self::Mpc,
        Self::Lqr,
        Self::OpenLoop,
        Self::Se3,
        Self::Cascade,
    ];

    /// Name as in problem files, summaries and on the command line.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Self::Mpc => "mpc",
            Self::Lqr => "lqr",
            Self::OpenLoop => "open-loop",
            Self::Se3 => "se3",
            Self::Cascade => "cascade",
        }
    }
}

/// Which QP backend solves the MPC's problem.
#[derive(Debug, Deserialize, Serialize, JsonSchema, Clone, Copy, PartialEq, Eq, Default)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "lowercase")]
pub enum SolverKind {
    /// Clarabel's interior point (default).
    #[default]
    Clarabel,
    /// OSQP's ADMM, warm-started (needs the `osqp` cargo feature).
    Osqp,
    /// An exact active-set step, then an interior point, both by Riccati recursions over
    /// the stages (on the state augmented with the last thrusts when slew bounds are on).
    Riccati,
}

impl SolverKind {
    /// Name as in problem files, summaries and on the command line.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Self::Clarabel => "clarabel",
            Self::Osqp => "osqp",
            Self::Riccati => "riccati",
        }
    }

    /// The tolerances this backend runs with by default.
    #[must_use]
    pub fn default_settings(self) -> QpSettings {
        match self {
            Self::Clarabel => QpSettings::default(),
            Self::Osqp => QpSettings::first_order(),
            Self::Riccati => QpSettings {
                eps_abs: 1e-9,
                eps_rel: 1e-9,
                max_iter: 60,
                polish: false,
            },
        }
    }

    /// What one iteration of this backend costs on the reference machine (the 2-core
    /// machine of the docs' timings), s, at horizon N, with or without slew bounds:
    /// `fixed + per_stage · N`, fitted to the p99 over the interior-point (OSQP: ADMM)
    /// steps of the rotor-failure files at N = 20 and N = 80 of the whole step's time
    /// divided by its iterations (docs/performance.md, "The deadline", has the
    /// measurements and the command). With slew bounds the Riccati recursion runs on 18
    /// states instead of 12, and every backend has twice the rows.
    #[must_use]
    pub fn reference_iteration_time(self, horizon: usize, slew: bool) -> f64 {
        let (fixed, per_stage) = match (self, slew) {
            (Self::Riccati, false) => (90e-6, 3.6e-6),
            (Self::Riccati, true) => (130e-6, 8.4e-6),
            (Self::Clarabel, false) => (150e-6, 15e-6),
            (Self::Clarabel, true) => (150e-6, 27e-6),
            (Self::Osqp, _) => (0.0, 2.5e-6),
        };
        fixed + per_stage * horizon as f64
    }

    /// The backends this build carries.
    #[must_use]
    pub fn available() -> &'static [SolverKind] {
        if cfg!(feature = "osqp") {
            &[Self::Clarabel, Self::Osqp, Self::Riccati]
        } else {
            &[Self::Clarabel, Self::Riccati]
        }
    }
}

/// Where the dynamics are linearised along the horizon.
///
/// Along the reference the prediction is linearised where the vehicle is not while it
/// catches up; the shifted plan is where it is going, hence the default (docs/controllers.md
/// compares the two).
#[derive(Debug, Deserialize, Serialize, JsonSchema, Clone, Copy, PartialEq, Eq, Default)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
pub enum Linearisation {
    /// Along the flatness reference (x_ref,k, T_ref,k).
    #[serde(rename = "reference")]
    Reference,
    /// Stage 0 at the measured state, later stages along the previous solution shifted
    /// by one step (real-time-iteration style); the reference where there is none.
    #[default]
    #[serde(rename = "previous")]
    PreviousSolution,
}

/// MPC settings, checked when set; see [`crate::mpc`] for the problem they define. The
/// rotor count is that of the weights' R (six unless the type says otherwise, as in
/// `MpcConfig<4>`).
///
/// ```
/// use hexa_control::{MpcConfig, SolverKind, Weights};
/// let cfg: MpcConfig = MpcConfig::new(20, 0.02, Weights::interface_defaults())?
///     .with_solver(SolverKind::Riccati)
///     .with_max_tilt(Some(0.35))?;
/// assert_eq!(cfg.horizon(), 20);
/// assert!(MpcConfig::<6>::new(0, 0.02, Weights::interface_defaults()).is_err());
/// assert!(cfg.clone().with_max_tilt(Some(2.0)).is_err());
/// # Ok::<(), hexa_control::ConfigError>(())
/// ```
#[derive(Debug, Clone, PartialEq)]
pub struct MpcConfig<const ROTORS: usize = NU> {
    horizon: usize,
    period: f64,
    weights: Weights<ROTORS>,
    solver: SolverKind,
    linearisation: Linearisation,
    linearisation_reuse: f64,
    max_tilt: Option<f64>,
    soft_tilt: Option<SlackPenalty>,
    max_slew: Option<f64>,
    discretiser: Discretiser,
    qp: QpSettings,
    verify: bool,
    deadline: Option<Deadline>,
}

/// The price of violating a soft bound: `linear σ + ½ quadratic σ²` for a violation σ
/// (in the bound's unit: rad for tilt) on each side of the bound at each stage, in the
/// MPC's cost units (those of its weights).
///
/// The linear term makes the penalty exact: wherever the hard bound can hold and
/// `linear` exceeds the largest multiplier the hard bound has (its shadow price,
/// cost per unit of bound), the soft MPC flies exactly the hard one's plan; only where
/// the hard problem is infeasible (or would pay more than `linear` per unit) does it
/// violate the bound, by as little as that costs. The quadratic term keeps the slack's
/// price strictly convex, so the violation is unique.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct SlackPenalty {
    /// Price per unit of violation, per side and stage.
    #[serde(default = "SlackPenalty::default_linear")]
    pub linear: f64,
    /// Quadratic price, `½ quadratic σ²`.
    #[serde(default = "SlackPenalty::default_quadratic")]
    pub quadratic: f64,
}

impl SlackPenalty {
    fn default_linear() -> f64 {
        Self::default().linear
    }

    fn default_quadratic() -> f64 {
        Self::default().quadratic
    }

    /// Both prices finite, `linear` positive, `quadratic` non-negative.
    ///
    /// # Errors
    /// [`ConfigError`] for `slack.linear` or `slack.quadratic`.
    pub fn validate(&self) -> Result<(), ConfigError> {
        positive("slack.linear", self.linear, "")?;
        if !(self.quadratic.is_finite() && self.quadratic >= 0.0) {
            return Err(ConfigError::new(
                "slack.quadratic",
                format!("{}: must be a non-negative finite number", self.quadratic),
            ));
        }
        Ok(())
    }
}

impl Default for SlackPenalty {
    /// For the tilt bound with the default weights: `linear` 1e4 per rad, 17 times the
    /// largest tilt multiplier measured on the files in `problems/` where the hard bound
    /// holds (6.0e2 per rad, `slew_limited.toml`; docs/controllers.md, "Soft state bounds");
    /// `quadratic` 1e3 per rad².
    fn default() -> Self {
        Self {
            linear: 1e4,
            quadratic: 1e3,
        }
    }
}

fn check_horizon(horizon: usize) -> Result<usize, ConfigError> {
    if horizon == 0 || horizon > MAX_HORIZON {
        return Err(ConfigError::new(
            "horizon",
            format!("{horizon}: must be between 1 and {MAX_HORIZON}"),
        ));
    }
    Ok(horizon)
}

/// `Ok` if `v` is finite, else an error for `field`.
///
/// # Errors
/// [`ConfigError`] for `field`.
pub fn finite(field: &str, v: f64) -> Result<(), ConfigError> {
    if !v.is_finite() {
        return Err(ConfigError::new(field, format!("{v}: must be finite")));
    }
    Ok(())
}

/// `Ok` if every entry of `v` is finite, else an error for `field` naming the entry.
///
/// # Errors
/// [`ConfigError`] for `field`.
pub fn finite3(field: &str, v: &nalgebra::Vector3<f64>) -> Result<(), ConfigError> {
    match v.iter().position(|x| !x.is_finite()) {
        Some(i) => Err(ConfigError::new(
            field,
            format!("entry {} is {}: must be finite", i + 1, v[i]),
        )),
        None => Ok(()),
    }
}

/// The default of [`MpcConfig::with_linearisation_reuse`] (docs/performance.md, "Kept
/// linearisations"). The closed loops' change against linearising every stage grows as
/// the square of the bound (the kept model's error is second order in the distance
/// moved): at 3e-3 the files of the `kept_linearisations` test stay within 5.9e-6 of
/// their RMS and the first 20 draws of the figure-8's sweep within 3.5e-5, and under model
/// mismatch about twice as many stages are kept as at 1e-3.
pub const DEFAULT_LINEARISATION_REUSE: f64 = 3e-3;

pub use hexa_model::error::positive;

impl<const ROTORS: usize> MpcConfig<ROTORS> {
    /// Horizon N (stages), stage length = control period (s), weights; Clarabel, the
    /// previous-solution linearisation, no tilt or slew bound, the series ZOH.
    ///
    /// # Errors
    /// [`ConfigError`] for a horizon outside 1..=[`MAX_HORIZON`] or a period that is not
    /// a positive finite number of seconds.
    pub fn new(horizon: usize, period: f64, weights: Weights<ROTORS>) -> Result<Self, ConfigError> {
        Ok(Self {
            horizon: check_horizon(horizon)?,
            period: positive("period", period, " s")?,
            weights,
            solver: SolverKind::default(),
            linearisation: Linearisation::default(),
            linearisation_reuse: DEFAULT_LINEARISATION_REUSE,
            max_tilt: None,
            soft_tilt: None,
            max_slew: None,
            discretiser: Discretiser::default(),
            qp: SolverKind::default().default_settings(),
            verify: false,
            deadline: None,
        })
    }

    /// The same with horizon N.
    ///
    /// # Errors
    /// As [`MpcConfig::new`].
    pub fn with_horizon(mut self, horizon: usize) -> Result<Self, ConfigError> {
        self.horizon = check_horizon(horizon)?;
        Ok(self)
    }

    /// The same with another backend, at that backend's default tolerances.
    #[must_use]
    pub fn with_solver(mut self, solver: SolverKind) -> Self {
        self.solver = solver;
        self.qp = solver.default_settings();
        self
    }

    /// The same with other weights (always valid: [`Weights`] checks itself).
    #[must_use]
    pub fn with_weights(mut self, weights: Weights<ROTORS>) -> Self {
        self.weights = weights;
        self
    }

    /// The same with another linearisation.
    #[must_use]
    pub fn with_linearisation(mut self, linearisation: Linearisation) -> Self {
        self.linearisation = linearisation;
        self
    }

    /// The same with another bound on how far (largest non-position state component,
    /// SI units) a stage's linearisation point may move before its linearisation is
    /// computed again; 0 computes every stage on every step ([`crate::mpc`], "Kept
    /// linearisations").
    ///
    /// # Errors
    /// [`ConfigError`] unless the bound is a non-negative finite number.
    pub fn with_linearisation_reuse(mut self, bound: f64) -> Result<Self, ConfigError> {
        if !(bound.is_finite() && bound >= 0.0) {
            return Err(ConfigError::new(
                "linearisation_reuse",
                format!("{bound}: must be a non-negative finite number"),
            ));
        }
        self.linearisation_reuse = bound;
        Ok(self)
    }

    /// The same with a bound on |φ| and |θ| (rad), or none.
    ///
    /// # Errors
    /// [`ConfigError`] unless the bound is positive and below [`MAX_TILT_LIMIT`].
    pub fn with_max_tilt(mut self, max_tilt: Option<f64>) -> Result<Self, ConfigError> {
        if let Some(t) = max_tilt {
            positive("max_tilt", t, " rad")?;
            if t >= MAX_TILT_LIMIT {
                return Err(ConfigError::new(
                    "max_tilt",
                    format!("{t} rad: must be below {MAX_TILT_LIMIT}"),
                ));
            }
        }
        self.max_tilt = max_tilt;
        Ok(self)
    }

    /// The same with the tilt bound soft (priced by `penalty`) or hard (`None`, the
    /// default). Only a tilt bound that is set is softened.
    ///
    /// # Errors
    /// [`ConfigError`] as [`SlackPenalty::validate`].
    pub fn with_soft_tilt(mut self, penalty: Option<SlackPenalty>) -> Result<Self, ConfigError> {
        if let Some(p) = &penalty {
            p.validate()?;
        }
        self.soft_tilt = penalty;
        Ok(self)
    }

    /// The same with a bound on each rotor's rate of change of thrust (N/s), or none.
    ///
    /// # Errors
    /// [`ConfigError`] unless the bound is a positive finite number.
    pub fn with_max_slew(mut self, max_slew: Option<f64>) -> Result<Self, ConfigError> {
        if let Some(s) = max_slew {
            positive("max_slew", s, " N/s")?;
        }
        self.max_slew = max_slew;
        Ok(self)
    }

    /// The same with another ZOH discretiser.
    #[must_use]
    pub fn with_discretiser(mut self, discretiser: Discretiser) -> Self {
        self.discretiser = discretiser;
        self
    }

    /// The same with other QP tolerances.
    ///
    /// # Errors
    /// [`ConfigError`] naming the setting (`qp.eps_abs`, …) that [`QpSettings::validate`]
    /// refuses.
    pub fn with_qp_settings(mut self, qp: QpSettings) -> Result<Self, ConfigError> {
        qp.validate().map_err(|e| match e {
            QpError::Settings { field, reason } => ConfigError::new(format!("qp.{field}"), reason),
            other => ConfigError::new("qp", other.to_string()),
        })?;
        self.qp = qp;
        Ok(self)
    }

    /// The same, checking (`true`) every answer against KKT residuals computed from the
    /// QP data before flying it: an answer the backend calls solved but that fails the
    /// check is treated as a failed solve (fallback, counted).
    #[must_use]
    pub fn with_verify(mut self, verify: bool) -> Self {
        self.verify = verify;
        self
    }

    /// The same with a deadline on each step's solve, or none (the default): the solve
    /// stops after the iterations that fit ([`Deadline`]) and its best iterate is flown,
    /// its thrusts moved into their bounds, and counted.
    ///
    /// # Errors
    /// [`ConfigError`] for `deadline` when not one iteration of the backend fits at this
    /// horizon (checked again by [`MpcConfig::iteration_budget`] when either changes).
    pub fn with_deadline(mut self, deadline: Option<Deadline>) -> Result<Self, ConfigError> {
        self.deadline = deadline;
        self.iteration_budget()?;
        Ok(self)
    }

    /// The deadline, if one is set.
    #[must_use]
    pub fn deadline(&self) -> Option<Deadline> {
        self.deadline
    }

    /// The iterations a solve may take before the deadline, if one is set.
    ///
    /// # Errors
    /// As [`Deadline::budget`].
    pub fn iteration_budget(&self) -> Result<Option<u32>, ConfigError> {
        let slew = self.max_slew.is_some();
        let each = self.solver.reference_iteration_time(self.horizon, slew);
        let what = format!("{} at horizon {}", self.solver.name(), self.horizon);
        self.deadline.map(|d| d.budget(each, &what)).transpose()
    }

    /// The backend's tolerances with the iteration limit cut to the deadline's budget.
    ///
    /// # Errors
    /// As [`Deadline::budget`].
    pub fn solve_settings(&self) -> Result<QpSettings, ConfigError> {
        let mut qp = self.qp;
        if let Some(budget) = self.iteration_budget()? {
            qp.max_iter = qp.max_iter.min(budget);
        }
        Ok(qp)
    }

    /// Whether every answer is checked before it is flown.
    #[must_use]
    pub fn verify(&self) -> bool {
        self.verify
    }

    /// Horizon N, stages.
    #[must_use]
    pub fn horizon(&self) -> usize {
        self.horizon
    }
    /// Stage length = control period, s.
    #[must_use]
    pub fn period(&self) -> f64 {
        self.period
    }
    /// The stage weights (the terminal weight comes from a DARE).
    #[must_use]
    pub fn weights(&self) -> &Weights<ROTORS> {
        &self.weights
    }
    /// The QP backend.
    #[must_use]
    pub fn solver(&self) -> SolverKind {
        self.solver
    }
    /// Where the dynamics are linearised.
    #[must_use]
    pub fn linearisation(&self) -> Linearisation {
        self.linearisation
    }
    /// How far a stage's linearisation point may move before it is linearised again.
    #[must_use]
    pub fn linearisation_reuse(&self) -> f64 {
        self.linearisation_reuse
    }
    /// Bound on |φ| and |θ|, rad.
    #[must_use]
    pub fn max_tilt(&self) -> Option<f64> {
        self.max_tilt
    }
    /// The price of violating the tilt bound, if it is soft.
    #[must_use]
    pub fn soft_tilt(&self) -> Option<SlackPenalty> {
        self.soft_tilt.filter(|_| self.max_tilt.is_some())
    }
    /// Bound on each rotor's thrust rate of change, N/s.
    #[must_use]
    pub fn max_slew(&self) -> Option<f64> {
        self.max_slew
    }
    /// How the ZOH is computed.
    #[must_use]
    pub fn discretiser(&self) -> Discretiser {
        self.discretiser
    }
    /// The backend's tolerances.
    #[must_use]
    pub fn qp(&self) -> &QpSettings {
        &self.qp
    }
}
