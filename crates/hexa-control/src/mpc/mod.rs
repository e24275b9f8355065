//! Linear-time-varying MPC over the six rotor thrusts.
//!
//! Each control step, with horizon N and stage length h = the control period:
//! ```text
//! minimise   ½ Σ_{k=0}^{N−1} ( δx_kᵀ Q δx_k + δu_kᵀ R δu_k ) + ½ δx_Nᵀ P_N δx_N
//! over       δu_0 … δu_{N−1},  δx_1 … δx_N         (δx = x − x_ref, δu = T − T_ref)
//! subject to δx_{k+1} = Ad_k δx_k + Bd_k δu_k + e_k,   δx_0 = x − x_ref(t) (yaw wrapped)
//!            T_min ≤ T_ref,k + δu_k ≤ T_max,i          (a failed rotor: both bounds 0)
//!            |φ|, |θ| ≤ tilt_max                        (optional; optionally soft:
//!                                                        ≤ tilt_max + σ, σ ≥ 0 priced
//!                                                        ρ₁ σ + ½ ρ₂ σ² per side, stage)
//!            |T_k − T_{k−1}| ≤ slew_max h               (optional; T_{−1} = last command,
//!                                                        within the current limits)
//! ```
//! where `(Ad_k, Bd_k)` is the zero-order-hold discretisation of the Jacobians at stage k's
//! linearisation point `(x̄_k, T̄_k)`, `e_k = x̄_k + Γ_k f̄_k + Ad_k (x_ref,k − x̄_k) +
//! Bd_k (T_ref,k − T̄_k) − x_ref,k+1` its affine term in deviation coordinates, and P_N the
//! DARE solution of the last stage's pair. The references come from differential
//! flatness, so along an exact reference `e_k` is only the discretisation residual.
//!
//! # Kept linearisations
//!
//! Real-time iteration linearises stage k + 1 of one step and stage k of the next at
//! nearly the same point: the plan shifted by one step. Each stage keeps its
//! linearisation and ZOH in a ring that turns with the plan, and computes them again only
//! when its point has moved by more than [`MpcConfig::linearisation_reuse`] (default
//! 3e-3: largest change of a non-position state, SI units; nothing depends on position)
//! since they were computed. The thrust and the body load need no bound: f is affine in
//! both with constant Jacobians, so the model about another thrust is the same affine
//! model, and a new load estimate moves the drift by exactly `Γ E ΔF`. The state alone
//! carries the approximation, second order in the distance moved. A new last stage, a
//! jump of the plan or a change of wind is computed afresh.
//!
//! The QP is an [`OcpQp`] in stage form (states kept as variables), so its size and the
//! solve time grow linearly in N. Its structure is built once; each step overwrites the
//! values of `Ad_k`, `Bd_k`, `P_N`, `e_k` and the bounds in place. The Riccati backend
//! reads the stages; Clarabel and OSQP get them flattened ([`hexa_qp::Flattened`]).
//!
//! # Layout
//!
//! - `transcription`: each step's QP written in place (reference, stages, terminal cost,
//!   bounds), with what it keeps from step to step;
//! - `kept`: the kept linearisations' ring;
//! - `plan`: the last solution as an absolute plan (linearisation point, warm start,
//!   fallback);
//! - `verify`: an answer checked against its QP from the data;
//! - this module: [`Mpc`], whose `prepare` and `feedback` are the step's two phases.

use std::time::Instant;

use hexa_model::{Disturbance, Model, State, Thrusts, NU, NX};
use hexa_qp::{
    ClarabelBackend, Flattened, OcpBackend, OcpQp, QpError, QpSettings, QpStatus, RiccatiBackend,
};
use nalgebra::Vector3;

pub use crate::config::{Linearisation, MpcConfig, SolverKind};
use crate::controller::{
    state_error, ControlError, ControlOutput, Controller, PhaseTimes, Reference, StepStats,
};
use crate::lqr::hover_lqr;

mod inspected;
mod kept;
mod plan;
mod transcription;
mod verify;

pub use inspected::Inspected;
use plan::Plan;
use transcription::{Measured, Transcription};
use verify::Check;

/// The MPC's QP: NX states, NU inputs per stage.
pub type MpcQp<const ROTORS: usize = NU> = OcpQp<NX, ROTORS>;
/// A backend for the MPC's QP.
pub type MpcBackend<const ROTORS: usize = NU> = dyn OcpBackend<NX, ROTORS>;

/// How far the measured state may be from the one stage 0 was linearised at (largest
/// component, SI units: m, m/s, rad, rad/s) before feedback linearises stage 0 again at
/// the measurement. Predictions are within 1e-4 on every file in `problems/` (turbulence
/// is what the model does not foresee), except on the first step (no prediction: the
/// reference) and at events; an estimate moves by a few 1e-2 between steps (its
/// corrections), which 1e-2 took for a wrong prediction on most steps.
const RELINEARISE: f64 = 5e-2;

/// The LTV-MPC controller. Built once; [`Controller::step`] allocates nothing.
///
/// ```
/// use hexa_control::{Controller, FlatnessReference, Mpc, MpcConfig, Trajectory, Weights};
/// use hexa_model::{Model, State};
/// use nalgebra::Vector3;
///
/// let model = Model::default();
/// let hover = Trajectory::Hover { position: Vector3::new(0.0, 0.0, 2.0), yaw: 0.0 };
/// let reference = FlatnessReference::new(hover, model.clone(), Vector3::zeros());
/// let cfg = MpcConfig::new(10, 0.02, Weights::interface_defaults())?;
/// let mut mpc = Mpc::new(model, reference, cfg)?;
/// // 10 cm below the set-point: the MPC asks for more than the hover thrust.
/// let mut x = State::zeros();
/// x[2] = 1.9;
/// let out = mpc.step(0.0, &x)?;
/// let hover = hexa_model::Vehicle::default().hover_thrusts();
/// assert!(out.thrusts.iter().zip(hover.iter()).all(|(t, h)| t > h));
/// # Ok::<(), hexa_control::ControlError>(())
/// ```
pub struct Mpc<const ROTORS: usize = NU> {
    /// What writes each step's QP.
    tr: Transcription<ROTORS>,
    backend: Box<MpcBackend<ROTORS>>,
    /// The flat form and a workspace, to check answers against the data.
    check: Check,
    plan: Plan<ROTORS>,
    /// The hover LQR's gain: the last fallback.
    lqr_k: nalgebra::SMatrix<f64, ROTORS, NX>,
    last_command: Thrusts<ROTORS>,
    /// The last measured state, its time and the command then sent: the start of the
    /// next step's prediction (the command as flown, before a rotor failure clipped
    /// `last_command`: the rotor failed at the end of that interval, not before).
    last_measured: Option<Measured<ROTORS>>,
    /// The shifted plan in QP coordinates: the warm start of backends that use one.
    warm: Vec<f64>,
    /// The bound sides the shifted plan sits on ([`MpcQp::sides_on`], row by row), and
    /// the answer's: what `active_changes` compares.
    sides: ActiveSides,
    /// The step prepared, if any: its time, whether the backend took it, its phase times.
    prepared: Option<Prepared>,
    /// The plan is shifted once per step, by the first prepare after a feedback.
    shift_due: bool,
    /// The deadline's iteration budget, if a deadline is set.
    budget: Option<u32>,
}

/// What [`Mpc::prepare`] left for [`Mpc::feedback`].
#[derive(Debug, Clone, Copy)]
struct Prepared {
    t: f64,
    backend_ok: bool,
    phases: PhaseTimes,
    /// Whether the step started from a plan (its sides in `sides.plan`).
    from_plan: bool,
}

/// The bound sides a point sits on, row by row (+1 upper, −1 lower, 0 neither).
struct ActiveSides {
    plan: Vec<i8>,
    answer: Vec<i8>,
}

/// How near its bound a side must be to count as held, relative to `1 + |bound|`: what
/// an active-set guess from a warm start takes as held.
const ON_BOUND: f64 = 1e-6;

/// Microseconds since `start`.
fn us_since(start: Instant) -> f64 {
    start.elapsed().as_secs_f64() * 1e6
}

fn make_backend<const ROTORS: usize>(
    kind: SolverKind,
    slew: bool,
    budget: Option<u32>,
    qp: &MpcQp<ROTORS>,
    s: &QpSettings,
) -> Result<Box<MpcBackend<ROTORS>>, ControlError> {
    match kind {
        SolverKind::Clarabel => Ok(Box::new(Flattened::new(qp, |flat| {
            ClarabelBackend::new(flat, s)
        })?)),
        // Slew rows couple consecutive inputs: the recursion runs on x̃ = [x; T_prev].
        // A deadline's budget bounds the step's recursions, the guesses' included.
        SolverKind::Riccati if slew => augmented_riccati(qp, s, budget),
        SolverKind::Riccati => Ok(Box::new(
            RiccatiBackend::<NX, ROTORS>::new(qp, s)?.with_step_budget(budget),
        )),
        #[cfg(feature = "osqp")]
        SolverKind::Osqp => Ok(Box::new(Flattened::new(qp, |flat| {
            hexa_qp::OsqpBackend::new(flat, s)
        })?)),
        #[cfg(not(feature = "osqp"))]
        SolverKind::Osqp => Err(hexa_model::ConfigError::new(
            "solver",
            "\"osqp\" needs a build with the `osqp` cargo feature (cargo build --features osqp)",
        )
        .into()),
    }
}

/// The Riccati backend with slew rows, whose recursion runs on `x̃ = [x; T_prev]`: its
/// state size `NX + ROTORS` is named per rotor count (a sum of const parameters is not a
/// type in stable Rust), and the backend built for that count handed back as this one.
fn augmented_riccati<const ROTORS: usize>(
    qp: &MpcQp<ROTORS>,
    s: &QpSettings,
    budget: Option<u32>,
) -> Result<Box<MpcBackend<ROTORS>>, ControlError> {
    use std::any::Any;
    /// The backend for `R` rotors, if `qp` is a QP of `R` rotors (as a `Box<MpcBackend<R>>`).
    fn build<const R: usize, const NR: usize>(
        qp: &dyn Any,
        s: &QpSettings,
        budget: Option<u32>,
    ) -> Option<Result<Box<dyn Any>, QpError>> {
        let qp = qp.downcast_ref::<MpcQp<R>>()?;
        Some(RiccatiBackend::<NX, R, NR>::new(qp, s).map(|b| {
            let b: Box<MpcBackend<R>> = Box::new(b.with_step_budget(budget));
            Box::new(b) as Box<dyn Any>
        }))
    }
    let built = build::<4, { NX + 4 }>(qp, s, budget)
        .or_else(|| build::<6, { NX + 6 }>(qp, s, budget))
        .or_else(|| build::<8, { NX + 8 }>(qp, s, budget))
        .or_else(|| build::<12, { NX + 12 }>(qp, s, budget))
        .transpose()?;
    built
        .and_then(|b| b.downcast::<Box<MpcBackend<ROTORS>>>().ok())
        .map(|b| *b)
        .ok_or_else(|| {
            hexa_model::ConfigError::new(
                "vehicle.rotors",
                format!("{ROTORS} rotors: the MPC is built for 4, 6, 8 or 12"),
            )
            .into()
        })
}

impl<const ROTORS: usize> Mpc<ROTORS> {
    /// Builds the QP structure and the backend: `model` predicts, `reference` is tracked,
    /// `cfg` (checked when it was built) says how.
    ///
    /// # Errors
    /// [`ControlError::Config`] for a backend this build does not carry;
    /// [`ControlError::Qp`] if the backend's set-up fails; [`ControlError::Riccati`] if
    /// the hover LQR (the fallback) has no solution.
    pub fn new(
        model: Model<ROTORS>,
        reference: impl Reference<ROTORS> + 'static,
        cfg: MpcConfig<ROTORS>,
    ) -> Result<Self, ControlError> {
        let (kind, slew) = (cfg.solver(), cfg.max_slew().is_some());
        let budget = cfg.iteration_budget()?;
        Self::with_backend(model, reference, cfg, |qp, s| {
            make_backend(kind, slew, budget, qp, s)
        })
    }

    /// As [`Mpc::new`], with the QP backend built by `make` from the first QP (tests
    /// inject faulty backends this way; users may bring their own solver). The backend
    /// is warm-started from the shifted plan if it says it uses a warm start.
    ///
    /// # Errors
    /// As [`Mpc::new`], and whatever `make` returns.
    pub fn with_backend(
        model: Model<ROTORS>,
        reference: impl Reference<ROTORS> + 'static,
        cfg: MpcConfig<ROTORS>,
        make: impl FnOnce(&MpcQp<ROTORS>, &QpSettings) -> Result<Box<MpcBackend<ROTORS>>, ControlError>,
    ) -> Result<Self, ControlError> {
        let n = cfg.horizon();
        let psi0 = reference.at(0.0).x[hexa_model::layout::PSI];
        let lqr = hover_lqr(&model, cfg.weights(), psi0, Some(cfg.period()))?;
        let hover = model.vehicle.hover_thrusts();
        let plan = Plan::new(n, hover);
        let mut tr = Transcription::new(model, Box::new(reference), cfg, lqr.P)?;
        // The backend is built from a real QP (the reference's start, at rest on it) so
        // that its equilibration is scaled by representative values, not placeholders.
        tr.write_qp(0.0, false, &plan, &hover, None)?;
        let backend = make(&tr.qp, &tr.cfg.solve_settings()?)?;
        Ok(Self {
            budget: tr.cfg.iteration_budget()?,
            check: Check::new(&tr.qp),
            warm: vec![0.0; tr.qp.flat_vars()],
            sides: ActiveSides {
                plan: Vec::with_capacity(tr.qp.slack_row()),
                answer: Vec::with_capacity(tr.qp.slack_row()),
            },
            tr,
            backend,
            plan,
            lqr_k: lqr.K,
            last_command: hover,
            last_measured: None,
            prepared: None,
            shift_due: false,
        })
    }

    /// Tracks `reference` from the next step on, without rebuilding the QP (replanning).
    /// The previous plan is kept as the next linearisation point; the reference is told
    /// the mean wind and the failed rotors this MPC knows of.
    pub fn set_reference(&mut self, reference: impl Reference<ROTORS> + 'static) {
        self.prepared = None;
        let tr = &mut self.tr;
        tr.forget_reference();
        tr.reference = Box::new(reference);
        tr.reference.set_wind(tr.disturbance.wind_e);
        tr.reference.set_healthy(tr.limits.healthy());
    }

    /// The QP as last written, in stage form (for export and checks; `flatten()` gives
    /// the sparse form the general backends solve).
    #[must_use]
    pub fn qp(&self) -> &MpcQp<ROTORS> {
        &self.tr.qp
    }

    /// The settings it was built with.
    #[must_use]
    pub fn config(&self) -> &MpcConfig<ROTORS> {
        &self.tr.cfg
    }

    /// The last plan's predicted states, absolute (valid after a successful step).
    #[must_use]
    pub fn plan(&self) -> (&[State], &[Thrusts<ROTORS>]) {
        (&self.plan.x, &self.plan.u)
    }

    /// The rotors give `thrusts` before the first step (hover is assumed otherwise): the
    /// last command its slew bounds and its prediction to the first stage start from.
    pub fn set_acting(&mut self, thrusts: &Thrusts<ROTORS>) {
        self.prepared = None;
        self.last_command = *thrusts;
        self.tr.limits.clip(&mut self.last_command);
    }

    /// Whether the last step's terminal cost update failed (the hover cost-to-go used
    /// instead).
    #[must_use]
    pub fn terminal_dare_failed(&self) -> bool {
        self.tr.last_terminal_failed
    }

    /// First phase of the step at `t`, before the measurement: the reference, the stages
    /// linearised along the shifted plan from the predicted state, the terminal cost,
    /// the bounds, and the backend's preparation (Riccati: the whole backward recursion
    /// for the active-set guess). [`Mpc::feedback`] then needs only the measured state.
    ///
    /// # Errors
    /// [`ControlError::Model`] when the reference leaves the model's domain.
    pub fn prepare(&mut self, t: f64) -> Result<(), ControlError> {
        self.prepared = None;
        let shift = std::mem::take(&mut self.shift_due);
        if shift {
            self.plan.shift();
        }
        let mut phases =
            self.tr
                .write_qp(t, shift, &self.plan, &self.last_command, self.last_measured)?;
        let from_plan = self.plan.usable();
        if from_plan {
            self.plan.warm_start(&self.tr.refs, &mut self.warm);
            self.tr
                .qp
                .sides_on(&self.warm, ON_BOUND, &mut self.sides.plan);
        }
        let warm = self.backend.uses_warm_start() && from_plan;
        let start = Instant::now();
        // What the backend did before this step (set-up, a step that stopped on an
        // error) is not this step's.
        self.backend.take_report();
        if warm {
            self.backend.warm_start(&self.warm);
        }
        let backend_ok = self.backend.prepare(&self.tr.qp).is_ok();
        phases.qp_prepare_us = us_since(start);
        phases.backend = self.backend.take_report();
        self.prepared = Some(Prepared {
            t,
            backend_ok,
            phases,
            from_plan,
        });
        Ok(())
    }

    /// Second phase of the prepared step: the measured state `x` into stage 0, the
    /// backend's answer (Riccati: a back-substitution and a forward pass when the prepared
    /// guess holds), its verification if asked for, and the command: the plan's first
    /// thrust, or the fallback's when the answer cannot be flown.
    ///
    /// # Errors
    /// [`ControlError::NotPrepared`] without a [`Mpc::prepare`] since the last feedback;
    /// [`ControlError::Model`] when `x` is outside the model's domain.
    pub fn feedback(&mut self, x: &State) -> Result<ControlOutput<ROTORS>, ControlError> {
        let prepared = self.prepared.take().ok_or(ControlError::NotPrepared)?;
        // The stages were linearised at the prediction: the measurement itself must be in
        // the model's domain too.
        self.tr
            .model
            .f(x, &self.last_command, &self.tr.disturbance)?;
        let t = prepared.t;
        let mut stats = StepStats {
            phases: prepared.phases,
            ..StepStats::default()
        };
        let dx0 = state_error(x, &self.tr.refs[0].x);
        self.shift_due = true;
        let start = Instant::now();
        let backend_ok = self.relinearise_if_off(x, &dx0, prepared.backend_ok, &mut stats)?;
        let b0 = self.tr.b0_base + self.tr.ad0 * dx0;
        self.tr.qp.inputs[0].c = b0;
        let answer = if backend_ok {
            self.backend.feedback(&b0)
        } else {
            Err(hexa_qp::QpError::Update {
                backend: self.backend.name(),
                what: "the prepared values were refused".into(),
            })
        };
        stats.phases.qp_feedback_us = us_since(start);
        stats.solve_us = stats.phases.qp_prepare_us + stats.phases.qp_feedback_us;
        let solved = match answer {
            // A backend that refuses the values has failed this step like a bad solve.
            Err(_) => {
                stats.qp_status = Some(QpStatus::NumericalError);
                false
            }
            Ok(res) => {
                stats.qp_status = Some(res.status);
                stats.iterations = res.iterations;
                stats.objective = Some(res.objective);
                // Stopped by the deadline's budget: the best iterate is flown (measured,
                // its inputs moved into their bounds and rolled out), not a late command.
                // Whatever its status: one stopped within the reduced tolerances is
                // still a stop at the budget, not an answer.
                stats.deadline_exit = self.budget.is_some() && res.limit_reached;
                let accepted = (res.status.is_usable() || stats.deadline_exit)
                    && self
                        .check
                        .accepts(&self.tr.qp, &self.tr.cfg, &res, &mut stats);
                if accepted && prepared.from_plan {
                    self.tr.qp.sides_on(res.x, ON_BOUND, &mut self.sides.answer);
                    let (plan, answer) = (&self.sides.plan, &self.sides.answer);
                    stats.active_changes =
                        Some(plan.iter().zip(answer).filter(|(a, b)| a != b).count());
                }
                if accepted && self.tr.qp.soft_bounds() > 0 {
                    let slacks = &res.x[self.tr.cfg.horizon() * MpcQp::<ROTORS>::STAGE..];
                    stats.max_slack = Some(slacks.iter().fold(0.0, |m: f64, s| m.max(*s)));
                }
                accepted
                    && if stats.deadline_exit {
                        self.plan
                            .store_within_bounds(&self.tr.qp, &self.tr.refs, &dx0, res.x)
                    } else {
                        self.plan.store(&self.tr.refs, &dx0, res.x)
                    }
            }
        };
        let answered = self.backend.take_report();
        let ph = &mut stats.phases;
        ph.backend = match (ph.backend, answered) {
            (Some(prepared), Some(answered)) => Some(prepared.then(answered)),
            (prepared, answered) => answered.or(prepared),
        };
        let mut thrusts = if solved {
            self.plan.flown();
            self.plan.u[0]
        } else {
            stats.deadline_exit = false;
            if stats.qp_status.is_some_and(QpStatus::is_usable) {
                // "Solved" with a non-finite plan, or one that failed its verification:
                // never fly it.
                stats.qp_status = Some(QpStatus::NumericalError);
            }
            let (t_fb, which) = self.plan.fallback(&self.lqr_k, x, &self.tr.refs[0]);
            stats.fallback = Some(which);
            t_fb
        };
        stats.note(self.tr.limits.clip(&mut thrusts));
        self.last_command = thrusts;
        self.last_measured = Some((t, *x, thrusts));
        Ok(ControlOutput {
            t,
            thrusts,
            reference: self.tr.refs[0],
            stats,
        })
    }

    /// When the measurement is far from the prediction stage 0 was linearised at (the
    /// first step, an event the model did not foresee), stage 0 linearised at the
    /// measurement instead and the backend's preparation done again for it. Returns
    /// whether the backend holds a preparation.
    fn relinearise_if_off(
        &mut self,
        x: &State,
        dx0: &State,
        backend_ok: bool,
        stats: &mut StepStats<ROTORS>,
    ) -> Result<bool, ControlError> {
        let at_prediction = self.tr.cfg.linearisation() == Linearisation::PreviousSolution;
        if !(at_prediction && state_error(x, &self.tr.predicted).amax() > RELINEARISE) {
            return Ok(backend_ok);
        }
        stats.phases.stages_linearised += usize::from(self.tr.write_stage(0, dx0, &self.plan)?);
        stats.relinearised = true;
        Ok(self.backend.prepare(&self.tr.qp).is_ok())
    }
}

impl<const ROTORS: usize> Controller<ROTORS> for Mpc<ROTORS> {
    fn prepare(&mut self, t: f64) -> Result<(), ControlError> {
        Mpc::prepare(self, t)
    }

    fn step(&mut self, t: f64, x: &State) -> Result<ControlOutput<ROTORS>, ControlError> {
        if self.prepared.map(|p| p.t) != Some(t) {
            Mpc::prepare(self, t)?;
        }
        self.feedback(x)
    }

    fn rotor_failed(&mut self, index: usize) {
        self.prepared = None;
        let tr = &mut self.tr;
        tr.limits.fail(index);
        // The failed rotor gives 0 N whatever it was last commanded: the slew bound of the
        // next step starts from there (from the old command it would be infeasible).
        tr.limits.clip(&mut self.last_command);
        tr.reference.set_healthy(tr.limits.healthy());
        tr.forget_reference();
    }

    fn set_wind(&mut self, wind_e: Vector3<f64>) {
        self.prepared = None;
        self.tr.set_wind(wind_e);
    }

    fn set_disturbance(&mut self, d: &Disturbance) {
        self.prepared = None;
        self.tr.set_disturbance(d);
    }

    fn name(&self) -> &'static str {
        "mpc"
    }

    fn backend(&self) -> Option<&'static str> {
        Some(self.backend.name())
    }

    fn horizon(&self) -> Option<usize> {
        Some(self.tr.cfg.horizon())
    }

    fn iteration_budget(&self) -> Option<u32> {
        self.budget
    }

    fn plan(&self) -> Option<(&[State], &[Thrusts<ROTORS>])> {
        Some(Mpc::plan(self))
    }
}
