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

use std::time::Instant;

use hexa_model::{
    layout::{PHI, THETA},
    DiscreteLinearisation, Disturbance, MatA, MatB, Model, State, Thrusts, NU, NX,
};
use hexa_qp::{
    ClarabelBackend, Flattened, OcpBackend, OcpPattern, OcpQp, QpSettings, QpStatus, RiccatiBackend,
};
use nalgebra::Vector3;

pub use crate::config::{Linearisation, MpcConfig, SolverKind};
use crate::controller::{
    state_error, ControlError, ControlOutput, Controller, Fallback, PhaseTimes, Reference,
    StepStats, ThrustLimits,
};
use crate::flatness::RefPoint;
use crate::lqr::{hover_lqr, LqrController};
use crate::riccati;

/// The MPC's QP: NX states, NU inputs per stage.
pub type MpcQp = OcpQp<NX, NU>;
/// A backend for the MPC's QP.
pub type MpcBackend = dyn OcpBackend<NX, NU>;

/// How far above the backend's own tolerance a verified answer's KKT residuals may be,
/// relative to the data's size: interior-point backends stop on scaled residuals, so the
/// unscaled ones of their answers sit within a few orders of the tolerance.
const VERIFY_FACTOR: f64 = 1e3;

/// What checking an answer against its problem needs, allocated once.
struct Check {
    qp: hexa_qp::Qp,
    kkt: hexa_qp::KktWorkspace,
}

impl Check {
    fn new(ocp: &MpcQp) -> Self {
        let qp = ocp.flatten();
        let kkt = hexa_qp::KktWorkspace::new(&qp);
        Self { qp, kkt }
    }

    /// The largest relative KKT residual accepted ([`hexa_qp::KktResiduals::relative`]:
    /// each row against its own terms): the backend's tolerance times
    /// [`VERIFY_FACTOR`].
    fn tolerance(s: &QpSettings) -> f64 {
        VERIFY_FACTOR * s.eps_abs.max(s.eps_rel)
    }
}

/// How far the measured state may be from the one stage 0 was linearised at (largest
/// component, SI units: m, m/s, rad, rad/s) before feedback linearises stage 0 again at
/// the measurement. Predictions are within 1e-4 on every file in `problems/` (turbulence
/// is what the model does not foresee), except on the first step (no prediction: the
/// reference) and at events; an estimate moves by a few 1e-2 between steps (its
/// corrections), which 1e-2 took for a wrong prediction on most steps.
const RELINEARISE: f64 = 5e-2;

/// How far (largest entry change relative to the largest entry, of Ad or Bd) the last
/// stage's pair may move before the terminal DARE is solved again. Solving it every step
/// cost 34 µs of a 140 µs step; with this bound it is solved on a minority of steps and
/// every file in `problems/` flies within 0.4 % of the RMS error of solving it every step
/// (README, "Real-time iteration"). A looser 5e-3 moved one rotor-failure file by 1.3 %.
const TERMINAL_MOVE: f64 = 3e-3;

/// The states with bounds when a tilt bound is set: roll and pitch.
const TILT_STATES: [usize; 2] = [PHI, THETA];

/// Structural sparsity of `A` over every state the model can be in, found by OR-ing the
/// non-zeros of Jacobians at scattered points (wind on), then closed under the matrix
/// exponential: `Ad = e^{Ah}` can be non-zero wherever A's graph (plus I) reaches.
fn zoh_pattern(model: &Model) -> (Vec<(usize, usize)>, Vec<(usize, usize)>) {
    let mut a_nz = [[false; NX]; NX];
    for s in 0..8 {
        let v = |i: usize| ((s * 31 + i * 17) as f64 * 0.7913).sin();
        let x = State::from_fn(|i, _| 0.9 * v(i));
        let t = Thrusts::from_fn(|i, _| 5.0 + v(20 + i));
        let d = Disturbance {
            wind_e: Vector3::new(v(40), v(41), v(42)) * 3.0,
            ..Disturbance::none()
        };
        if let Ok(j) = model.jacobians(&x, &t, &d) {
            for i in 0..NX {
                for c in 0..NX {
                    a_nz[i][c] |= j.A[(i, c)] != 0.0;
                }
            }
        }
    }
    let mut reach = a_nz;
    for i in 0..NX {
        reach[i][i] = true;
    }
    loop {
        let mut next = reach;
        for i in 0..NX {
            for k in 0..NX {
                if reach[i][k] {
                    for c in 0..NX {
                        next[i][c] |= a_nz[k][c];
                    }
                }
            }
        }
        if next == reach {
            break;
        }
        reach = next;
    }
    let b = model.b();
    let ad = (0..NX)
        .flat_map(|c| (0..NX).map(move |i| (i, c)))
        .filter(|&(i, c)| reach[i][c])
        .collect();
    let bd = (0..NU)
        .flat_map(|c| (0..NX).map(move |i| (i, c)))
        .filter(|&(i, c)| (0..NX).any(|k| reach[i][k] && b[(k, c)] != 0.0))
        .collect();
    (ad, bd)
}

/// How far a linearisation point has moved, for reuse: the largest change of a
/// non-position state. Nothing in the dynamics depends on position (docs/model.md; A's
/// position columns are zero), and the thrusts enter affinely with a constant B, so a
/// linearisation about another thrust is the same affine model: only these states
/// change Ad, Bd and Γ.
fn moved(a: &State, b: &State) -> f64 {
    (a - b).rows(3, NX - 3).amax()
}

/// The body force and moment of a disturbance, `[F_d; M_d]`: what `f` is affine in with
/// constant Jacobians ([`Model::disturbance_matrix`]).
fn load(d: &Disturbance) -> nalgebra::Vector6<f64> {
    let mut v = nalgebra::Vector6::zeros();
    v.fixed_rows_mut::<3>(0).copy_from(&d.force_b);
    v.fixed_rows_mut::<3>(3).copy_from(&d.moment_b);
    v
}

/// A stage's linearisation as computed, kept for the steps after (module docs, "Kept
/// linearisations").
#[derive(Clone)]
struct Kept {
    /// Whether the slot holds one.
    valid: bool,
    /// The point it was computed at.
    x: State,
    t: Thrusts,
    /// The body load its drift is for.
    load: nalgebra::Vector6<f64>,
    d: DiscreteLinearisation,
    /// `Γ E`: how the drift moves with the load.
    gamma_e: nalgebra::SMatrix<f64, NX, 6>,
}

/// The kept linearisations, one slot per stage, in a ring that turns with the plan.
struct KeptStages {
    slots: Vec<Kept>,
    /// The slot of stage 0.
    head: usize,
}

impl KeptStages {
    fn new(n: usize) -> Self {
        let empty = Kept {
            valid: false,
            x: State::zeros(),
            t: Thrusts::zeros(),
            load: nalgebra::Vector6::zeros(),
            d: DiscreteLinearisation {
                Ad: MatA::identity(),
                Bd: MatB::zeros(),
                drift: State::zeros(),
            },
            gamma_e: nalgebra::SMatrix::zeros(),
        };
        Self {
            slots: vec![empty; n],
            head: 0,
        }
    }

    fn slot(&self, k: usize) -> usize {
        (self.head + k) % self.slots.len()
    }

    fn stage(&self, k: usize) -> &Kept {
        &self.slots[self.slot(k)]
    }

    fn stage_mut(&mut self, k: usize) -> &mut Kept {
        let i = self.slot(k);
        &mut self.slots[i]
    }

    /// Stage k + 1 becomes stage k; the new last stage has none.
    fn shift(&mut self) {
        self.head = self.slot(1);
        let n = self.slots.len();
        self.stage_mut(n - 1).valid = false;
    }

    /// Forgets them all (the wind changed: the Jacobians depend on it).
    fn forget(&mut self) {
        for s in &mut self.slots {
            s.valid = false;
        }
    }
}

/// Turns a QP solution into the absolute plan; refuses (returns false, plan untouched
/// for the caller to discard) a solution with a non-finite entry.
fn store_plan(
    refs: &[RefPoint],
    dx0: &State,
    z: &[f64],
    plan_x: &mut [State],
    plan_u: &mut [Thrusts],
) -> bool {
    if z.iter().any(|v| !v.is_finite()) {
        return false;
    }
    plan_x[0] = refs[0].x + dx0;
    for k in 0..plan_u.len() {
        let (u, x) = (MpcQp::u_col(k), MpcQp::x_col(k + 1));
        plan_u[k] = refs[k].thrusts + Thrusts::from_fn(|i, _| z[u + i]);
        plan_x[k + 1] = refs[k + 1].x + State::from_fn(|i, _| z[x + i]);
    }
    true
}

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
/// let hover_thrust = hexa_model::Vehicle::default().hover_thrust();
/// assert!(out.thrusts.iter().all(|t| *t > hover_thrust));
/// # Ok::<(), hexa_control::ControlError>(())
/// ```
pub struct Mpc {
    cfg: MpcConfig,
    reference: Box<dyn Reference>,
    model: Model,
    disturbance: Disturbance,
    limits: ThrustLimits,
    /// LQR gain for the last fallback and the terminal cost when a stage DARE fails.
    lqr_k: nalgebra::SMatrix<f64, NU, NX>,
    hover_p: MatA,
    qp: MpcQp,
    /// Always `Some` after `new`.
    backend: Option<Box<MpcBackend>>,
    /// The flat form and a workspace, to check answers against the data.
    check: Check,
    refs: Vec<RefPoint>,
    /// The time each of `refs` was sampled at (NaN: to be sampled), turned with them: a
    /// step's horizon shares all but its last sample with the one before.
    ref_times: Vec<f64>,
    /// The last solution, absolute, aligned with the current step after the shift at the
    /// start of a step: `plan_x[k]` ≈ state at stage k, `plan_u[k]` thrust at stage k.
    plan_x: Vec<State>,
    plan_u: Vec<Thrusts>,
    /// Steps since the plan was computed; the plan is usable while this is < N.
    plan_age: usize,
    last_command: Thrusts,
    last_terminal_dare_failed: bool,
    /// The last stage's pair the terminal cost was last solved for.
    terminal_pair: Option<(MatA, MatB)>,
    /// Warm-start point for backends that use one, in QP coordinates.
    warm: Vec<f64>,
    /// Stage 0's affine term is `b0_base + ad0 · δx_0`: what the measured state changes.
    ad0: MatA,
    b0_base: State,
    /// The last measured state, its time and the command then sent: the start of the
    /// next step's prediction (the command as flown, before a rotor failure clipped
    /// `last_command`: the rotor failed at the end of that interval, not before).
    last_measured: Option<(f64, State, Thrusts)>,
    /// The step prepared, if any: its time, whether the backend took it, its phase times.
    prepared: Option<Prepared>,
    /// The plan is shifted once per step, by the first prepare after a feedback.
    shift_due: bool,
    /// The state stage 0 was linearised at in the last prepare.
    predicted: State,
    /// Each stage's last linearisation, shifted with the plan.
    kept: KeptStages,
    /// `∂f/∂(F_d, M_d)`, constant.
    e_load: nalgebra::SMatrix<f64, NX, 6>,
}

/// What [`Mpc::prepare`] left for [`Mpc::feedback`].
#[derive(Debug, Clone, Copy)]
struct Prepared {
    t: f64,
    backend_ok: bool,
    phases: PhaseTimes,
}

/// The backend, which `Mpc::with_backend` always builds (it is an `Option` only because
/// it is made from the first QP the MPC writes). A function of the field, not of `self`,
/// so that the QP can be borrowed beside it.
fn built(backend: &mut Option<Box<MpcBackend>>) -> &mut MpcBackend {
    match backend {
        Some(b) => b.as_mut(),
        None => unreachable!("the backend is built in new"),
    }
}

/// Microseconds since `start`.
fn us_since(start: Instant) -> f64 {
    start.elapsed().as_secs_f64() * 1e6
}

fn make_backend(
    kind: SolverKind,
    slew: bool,
    qp: &MpcQp,
    s: &QpSettings,
) -> Result<Box<MpcBackend>, ControlError> {
    match kind {
        SolverKind::Clarabel => Ok(Box::new(Flattened::new(qp, |flat| {
            ClarabelBackend::new(flat, s)
        })?)),
        // Slew rows couple consecutive inputs: the recursion runs on x̃ = [x; T_prev].
        SolverKind::Riccati if slew => {
            Ok(Box::new(RiccatiBackend::<NX, NU, { NX + NU }>::new(qp, s)?))
        }
        SolverKind::Riccati => Ok(Box::new(RiccatiBackend::<NX, NU>::new(qp, s)?)),
        #[cfg(feature = "osqp")]
        SolverKind::Osqp => Ok(Box::new(Flattened::new(qp, |flat| {
            hexa_qp::OsqpBackend::new(flat, s)
        })?)),
        #[cfg(not(feature = "osqp"))]
        SolverKind::Osqp => Err(crate::config::ConfigError::new(
            "solver",
            "\"osqp\" needs a build with the `osqp` cargo feature (cargo build --features osqp)",
        )
        .into()),
    }
}

impl Mpc {
    /// Builds the QP structure and the backend: `model` predicts, `reference` is tracked,
    /// `cfg` (checked when it was built) says how.
    ///
    /// # Errors
    /// [`ControlError::Config`] for a backend this build does not carry;
    /// [`ControlError::Qp`] if the backend's set-up fails; [`ControlError::Riccati`] if
    /// the hover LQR (the fallback) has no solution.
    pub fn new(
        model: Model,
        reference: impl Reference + 'static,
        cfg: MpcConfig,
    ) -> Result<Self, ControlError> {
        let (kind, slew) = (cfg.solver(), cfg.max_slew().is_some());
        Self::with_backend(model, reference, cfg, |qp, s| {
            make_backend(kind, slew, qp, s)
        })
    }

    /// As [`Mpc::new`], with the QP backend built by `make` from the first QP (tests
    /// inject faulty backends this way; users may bring their own solver). The backend
    /// is warm-started from the shifted plan if it says it uses a warm start.
    ///
    /// # Errors
    /// As [`Mpc::new`], and whatever `make` returns.
    pub fn with_backend(
        model: Model,
        reference: impl Reference + 'static,
        cfg: MpcConfig,
        make: impl FnOnce(&MpcQp, &QpSettings) -> Result<Box<MpcBackend>, ControlError>,
    ) -> Result<Self, ControlError> {
        let n = cfg.horizon();
        let psi0 = reference.at(0.0).x[hexa_model::layout::PSI];
        let lqr = hover_lqr(&model, cfg.weights(), psi0, Some(cfg.period()))?;
        let p = &model.vehicle.params;
        let limits = ThrustLimits::new(p.t_min, p.t_max);
        let (ad, bd) = zoh_pattern(&model);
        let pattern = OcpPattern {
            horizon: n,
            a: ad,
            b: bd,
            q: (0..NX).map(|i| (i, i)).collect(),
            r: (0..NU).map(|i| (i, i)).collect(),
            s: Vec::new(),
            bounded_states: if cfg.max_tilt().is_some() {
                TILT_STATES.to_vec()
            } else {
                Vec::new()
            },
            rate: cfg.max_slew().is_some(),
            soft_states: if cfg.soft_tilt().is_some() {
                TILT_STATES.to_vec()
            } else {
                Vec::new()
            },
        };
        let mut qp = MpcQp::new(pattern)?;
        // Costs: R on every δu_k, Q on δx_1..δx_{N−1} (constant), P_N from a DARE per step.
        let w = cfg.weights();
        for (k, st) in qp.stages.iter_mut().enumerate() {
            st.r = nalgebra::SMatrix::from_diagonal(w.r());
            if k > 0 {
                st.q = MatA::from_diagonal(w.q());
            }
        }
        qp.terminal.q = lqr.P;
        let hover_t = Thrusts::repeat(model.vehicle.hover_thrust());
        let mut mpc = Self {
            refs: vec![reference.at(0.0); n + 1],
            ref_times: vec![f64::NAN; n + 1],
            plan_x: vec![State::zeros(); n + 1],
            plan_u: vec![hover_t; n],
            plan_age: usize::MAX,
            last_command: hover_t,
            last_terminal_dare_failed: false,
            terminal_pair: None,
            warm: vec![0.0; qp.flat_vars()],
            ad0: MatA::identity(),
            b0_base: State::zeros(),
            last_measured: None,
            prepared: None,
            shift_due: false,
            predicted: State::zeros(),
            kept: KeptStages::new(n),
            e_load: model.disturbance_matrix(),
            lqr_k: lqr.K,
            hover_p: lqr.P,
            disturbance: Disturbance::none(),
            cfg,
            reference: Box::new(reference),
            model,
            limits,
            check: Check::new(&qp),
            qp,
            backend: None,
        };
        // Build the backend from a real QP (the reference's start, at rest on it) so that
        // its equilibration is scaled by representative values, not placeholders.
        mpc.write_qp(0.0)?;
        mpc.backend = Some(make(&mpc.qp, mpc.cfg.qp())?);
        Ok(mpc)
    }

    /// Tracks `reference` from the next step on, without rebuilding the QP (replanning).
    /// The previous plan is kept as the next linearisation point; the reference is told
    /// the mean wind and the failed rotors this MPC knows of.
    pub fn set_reference(&mut self, reference: impl Reference + 'static) {
        self.prepared = None;
        self.forget_reference();
        self.reference = Box::new(reference);
        self.reference.set_wind(self.disturbance.wind_e);
        self.reference.set_healthy(self.limits.healthy());
    }

    /// The QP as last written, in stage form (for export and checks; `flatten()` gives
    /// the sparse form the general backends solve).
    #[must_use]
    pub fn qp(&self) -> &MpcQp {
        &self.qp
    }

    #[must_use]
    /// The settings it was built with.
    pub fn config(&self) -> &MpcConfig {
        &self.cfg
    }

    /// The last plan's predicted states, absolute (valid after a successful step).
    #[must_use]
    pub fn plan(&self) -> (&[State], &[Thrusts]) {
        (&self.plan_x, &self.plan_u)
    }

    /// The rotors give `thrusts` before the first step (hover is assumed otherwise): the
    /// last command its slew bounds and its prediction to the first stage start from.
    pub fn set_acting(&mut self, thrusts: &Thrusts) {
        self.prepared = None;
        self.last_command = *thrusts;
        self.limits.clip(&mut self.last_command);
    }

    /// Whether the last step's terminal DARE failed (hover P used instead).
    #[must_use]
    pub fn terminal_dare_failed(&self) -> bool {
        self.last_terminal_dare_failed
    }

    /// The reference changed: every sample is taken again at the next step.
    fn forget_reference(&mut self) {
        self.ref_times.fill(f64::NAN);
    }

    fn plan_usable(&self) -> bool {
        self.plan_age < self.cfg.horizon()
    }

    /// Shifts the plan by one step: stage k now holds what was stage k + 1.
    fn shift_plan(&mut self) {
        if self.plan_age == usize::MAX {
            return;
        }
        self.plan_x.rotate_left(1);
        let n = self.cfg.horizon();
        self.plan_x[n] = self.plan_x[n - 1];
        self.plan_u.rotate_left(1);
        self.plan_u[n - 1] = self.plan_u[n.saturating_sub(2)];
        self.plan_age = self.plan_age.saturating_add(1);
    }

    /// Linearisation point of stage k.
    fn linearisation_point(&self, k: usize, dx0: &State) -> (State, Thrusts) {
        let r = &self.refs[k];
        match self.cfg.linearisation() {
            Linearisation::Reference => (r.x, r.thrusts),
            Linearisation::PreviousSolution => {
                let u = if self.plan_usable() {
                    self.plan_u[k]
                } else {
                    r.thrusts
                };
                if k == 0 {
                    (r.x + dx0, u)
                } else if self.plan_usable() {
                    (self.plan_x[k], u)
                } else {
                    (r.x, r.thrusts)
                }
            }
        }
    }

    fn discretise(
        &self,
        x_bar: &State,
        t_bar: &Thrusts,
    ) -> Result<(DiscreteLinearisation, MatA), ControlError> {
        let j = self.model.jacobians(x_bar, t_bar, &self.disturbance)?;
        Ok(self
            .cfg
            .discretiser()
            .discretise_with_gamma(&j, self.cfg.period()))
    }

    /// Makes stage k's kept slot hold a linearisation for the stage's point: the one kept
    /// if the point has moved by at most the reuse bound since it was computed, else a
    /// new one (module docs, "Kept linearisations"). Returns whether it computed one.
    fn linearise_stage(&mut self, k: usize, dx0: &State) -> Result<bool, ControlError> {
        let (xb, tb) = self.linearisation_point(k, dx0);
        let load_now = load(&self.disturbance);
        let bound = self.cfg.linearisation_reuse();
        let kept = self.kept.stage_mut(k);
        if kept.valid && bound > 0.0 && moved(&kept.x, &xb) <= bound {
            if kept.load != load_now {
                // f is affine in the load with constant Jacobians: only the drift moves.
                kept.d.drift += kept.gamma_e * (load_now - kept.load);
                kept.load = load_now;
            }
            return Ok(false);
        }
        let r = &self.refs[k];
        let (xb, tb, (d, gamma)) = match self.discretise(&xb, &tb) {
            Ok(lin) => (xb, tb, lin),
            // A plan point (or stage 0's prediction) outside the model's domain: fall back
            // to the reference there.
            Err(_) if (xb, tb) != (r.x, r.thrusts) => {
                let (xr, tr) = (r.x, r.thrusts);
                (xr, tr, self.discretise(&xr, &tr)?)
            }
            Err(e) => return Err(e),
        };
        *self.kept.stage_mut(k) = Kept {
            valid: true,
            x: xb,
            t: tb,
            load: load_now,
            gamma_e: gamma * self.e_load,
            d,
        };
        Ok(true)
    }

    /// Writes stage k's dynamics into the QP from its linearisation; returns whether that
    /// was computed afresh.
    fn write_stage(&mut self, k: usize, dx0: &State) -> Result<bool, ControlError> {
        let fresh = self.linearise_stage(k, dx0)?;
        let Kept {
            x: xb, t: tb, d, ..
        } = self.kept.stage(k);
        let (r0, r1) = (&self.refs[k], &self.refs[k + 1]);
        let mut e = xb + d.drift + d.Ad * (r0.x - xb) + d.Bd * (r0.thrusts - tb) - r1.x;
        let (pattern, stage) = self.qp.pattern_and_stage_mut(k);
        if k == 0 {
            // x_0 is data: A_0 δx_0 is part of b_0, the one value the measurement changes.
            self.b0_base = e;
            self.ad0 = d.Ad;
            e += d.Ad * dx0;
        } else {
            for &(i, c) in &pattern.a {
                stage.a[(i, c)] = d.Ad[(i, c)];
            }
        }
        for &(i, c) in &pattern.b {
            stage.b[(i, c)] = d.Bd[(i, c)];
        }
        stage.c = e;
        Ok(fresh)
    }

    fn write_bounds(&mut self) {
        let n = self.cfg.horizon();
        for k in 0..n {
            let tr = self.refs[k].thrusts;
            let st = &mut self.qp.stages[k];
            st.u_lo = self.limits.lo - tr;
            st.u_hi = self.limits.hi - tr;
        }
        if let Some(tilt) = self.cfg.max_tilt() {
            for k in 1..=n {
                let xr = self.refs[k].x;
                let (lo, hi) = if k < n {
                    let st = &mut self.qp.stages[k];
                    (&mut st.x_lo, &mut st.x_hi)
                } else {
                    let t = &mut self.qp.terminal;
                    (&mut t.x_lo, &mut t.x_hi)
                };
                for (j, &state) in TILT_STATES.iter().enumerate() {
                    lo[j] = -tilt - xr[state];
                    hi[j] = tilt - xr[state];
                }
            }
            if let Some(p) = self.cfg.soft_tilt() {
                let (stages, terminal) = (&mut self.qp.stages[1..], &mut self.qp.terminal);
                let prices = stages
                    .iter_mut()
                    .map(|s| (&mut s.slack_linear, &mut s.slack_quadratic))
                    .chain([(&mut terminal.slack_linear, &mut terminal.slack_quadratic)]);
                for (linear, quadratic) in prices {
                    for j in 0..TILT_STATES.len() {
                        (linear[j], quadratic[j]) = (p.linear, p.quadratic);
                    }
                }
            }
        }
        if let Some(slew) = self.cfg.max_slew() {
            let dmax = slew * self.cfg.period();
            // δu_k − δu_{k−1} ∈ ±Δ − (T_ref,k − T_ref,k−1); before the horizon the last
            // command, in deviation coordinates of stage 0.
            self.qp.u_prev = self.last_command - self.refs[0].thrusts;
            for k in 0..n {
                let st = &mut self.qp.stages[k];
                if k == 0 {
                    st.du_lo = Thrusts::repeat(-dmax);
                    st.du_hi = Thrusts::repeat(dmax);
                } else {
                    let offset = self.refs[k].thrusts - self.refs[k - 1].thrusts;
                    st.du_lo = Thrusts::from_fn(|i, _| -dmax - offset[i]);
                    st.du_hi = Thrusts::from_fn(|i, _| dmax - offset[i]);
                }
            }
        }
    }

    /// The terminal cost: the DARE solution of the last stage's pair, re-solved only when
    /// that pair has moved by more than [`TERMINAL_MOVE`] since it was last solved for
    /// (returns whether it was re-solved).
    fn write_terminal(&mut self) -> bool {
        let last = &self.kept.stage(self.cfg.horizon() - 1).d;
        if let Some((a, b)) = &self.terminal_pair {
            let moved = ((last.Ad - a).amax() / a.amax()).max((last.Bd - b).amax() / b.amax());
            if moved <= TERMINAL_MOVE {
                return false;
            }
        }
        self.terminal_pair = Some((last.Ad, last.Bd));
        let q = self.cfg.weights().q_matrix();
        let r = self.cfg.weights().r_matrix();
        let pn = match riccati::dare(&last.Ad, &last.Bd, &q, &r) {
            Ok(p) => {
                self.last_terminal_dare_failed = false;
                p
            }
            Err(_) => {
                self.terminal_pair = None;
                self.last_terminal_dare_failed = true;
                self.hover_p
            }
        };
        self.qp.terminal.q = pn;
        true
    }

    /// The state the step at `t` is expected to start from: the last measured state
    /// carried through the model with the last command (one RK4 step), or the reference
    /// when there is none (the first step, a gap in the calls, a prediction leaving the
    /// model's domain).
    fn predicted_state(&self, t: f64) -> State {
        let h = self.cfg.period();
        let Some((t_last, x_last, sent)) = self.last_measured else {
            return self.refs[0].x;
        };
        let dt = t - t_last;
        if !(dt > 0.0 && dt <= 2.0 * h) {
            return self.refs[0].x;
        }
        let f = |x: &State| self.model.f(x, &sent, &self.disturbance);
        match hexa_model::Integrator::Rk4.step(f, &x_last, dt) {
            Ok(x) if x.iter().all(|v| v.is_finite()) => x,
            _ => self.refs[0].x,
        }
    }

    /// Builds the QP of the step at `t` in place, stage 0 from the predicted initial
    /// state (the measurement then changes only `b_0`); returns the phase times.
    fn write_qp(&mut self, t: f64) -> Result<PhaseTimes, ControlError> {
        let mut phases = PhaseTimes::default();
        let start = Instant::now();
        let n = self.cfg.horizon();
        let shift = std::mem::take(&mut self.shift_due);
        if shift {
            self.refs.rotate_left(1);
            self.ref_times.rotate_left(1);
            self.ref_times[n] = f64::NAN;
        }
        let h = self.cfg.period();
        for k in 0..=n {
            // Times of two steps' common samples agree to rounding (t + k h, t' + (k−1) h):
            // the reference does not move in 1e-9 of a period.
            let tk = t + k as f64 * h;
            if !((self.ref_times[k] - tk).abs() <= 1e-9 * h) {
                self.refs[k] = self.reference.at(tk);
                self.ref_times[k] = tk;
            }
        }
        phases.reference_us = us_since(start);
        let start = Instant::now();
        if shift {
            self.shift_plan();
            self.kept.shift();
        }
        self.predicted = self.predicted_state(t);
        let dx0 = state_error(&self.predicted, &self.refs[0].x);
        for k in 0..n {
            phases.stages_linearised += usize::from(self.write_stage(k, &dx0)?);
        }
        phases.linearise_us = us_since(start);
        let start = Instant::now();
        phases.terminal_solved = self.write_terminal();
        self.write_bounds();
        phases.terminal_us = us_since(start);
        Ok(phases)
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
        let mut phases = self.write_qp(t)?;
        let uses_warm = built(&mut self.backend).uses_warm_start();
        let warm = uses_warm && self.plan_usable();
        if warm {
            self.fill_warm_start();
        }
        let start = Instant::now();
        let backend = built(&mut self.backend);
        // What the backend did before this step (set-up, a step that stopped on an
        // error) is not this step's.
        backend.take_times();
        if warm {
            backend.warm_start(&self.warm);
        }
        let backend_ok = backend.prepare(&self.qp).is_ok();
        phases.qp_prepare_us = us_since(start);
        let inside = backend.take_times();
        phases.qp_update_us = inside.update_us;
        phases.qp_backward_us = inside.backward_us;
        self.prepared = Some(Prepared {
            t,
            backend_ok,
            phases,
        });
        Ok(())
    }

    /// The shifted plan in QP (deviation) coordinates, for warm-starting.
    fn fill_warm_start(&mut self) {
        for k in 0..self.cfg.horizon() {
            let (u, x) = (MpcQp::u_col(k), MpcQp::x_col(k + 1));
            for i in 0..NU {
                self.warm[u + i] = self.plan_u[k][i] - self.refs[k].thrusts[i];
            }
            let dx = state_error(&self.plan_x[k + 1], &self.refs[k + 1].x);
            for i in 0..NX {
                self.warm[x + i] = dx[i];
            }
        }
    }

    fn fallback(&mut self, x: &State) -> (Thrusts, Fallback) {
        if self.plan_usable() {
            (self.plan_u[0], Fallback::ShiftedPlan)
        } else {
            let r = &self.refs[0];
            (
                LqrController::law(&self.lqr_k, x, &r.x, &r.thrusts),
                Fallback::Lqr,
            )
        }
    }
}

impl Mpc {
    /// Second phase of the prepared step: the measured state `x` into stage 0, the
    /// backend's answer (Riccati: a back-substitution and a forward pass when the prepared
    /// guess holds), its verification if asked for, and the command.
    ///
    /// # Errors
    /// [`ControlError::NotPrepared`] without a [`Mpc::prepare`] since the last feedback;
    /// [`ControlError::Model`] when `x` is outside the model's domain.
    pub fn feedback(&mut self, x: &State) -> Result<ControlOutput, ControlError> {
        let prepared = self.prepared.take().ok_or(ControlError::NotPrepared)?;
        // The stages were linearised at the prediction: the measurement itself must be in
        // the model's domain too.
        self.model.f(x, &self.last_command, &self.disturbance)?;
        let t = prepared.t;
        let mut stats = StepStats {
            phases: prepared.phases,
            ..StepStats::default()
        };
        let dx0 = state_error(x, &self.refs[0].x);
        self.shift_due = true;
        let start = Instant::now();
        let mut backend_ok = prepared.backend_ok;
        let at_prediction = self.cfg.linearisation() == Linearisation::PreviousSolution;
        if at_prediction && state_error(x, &self.predicted).amax() > RELINEARISE {
            // A prediction far off (the first step, an event the model did not foresee):
            // stage 0 linearised at the measurement instead, and the backend's
            // preparation done again for it.
            stats.phases.stages_linearised += usize::from(self.write_stage(0, &dx0)?);
            stats.relinearised = true;
            let backend = built(&mut self.backend);
            backend_ok = backend.prepare(&self.qp).is_ok();
        }
        let b0 = self.b0_base + self.ad0 * dx0;
        self.qp.stages[0].c = b0;
        let backend = built(&mut self.backend);
        let answer = if backend_ok {
            backend.feedback(&b0)
        } else {
            Err(hexa_qp::QpError::Update {
                backend: backend.name(),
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
                // KKT residuals from the data: for every answer when asked to verify, and
                // always for an inexact one (so that what is flown is measured).
                let verify = self.cfg.verify();
                let mut accepted = res.status.is_usable();
                if accepted && (verify || res.status == QpStatus::AlmostSolved) {
                    let start = Instant::now();
                    self.qp.write_values(&mut self.check.qp);
                    let kkt = self
                        .check
                        .kkt
                        .residuals(&self.check.qp, res.x, res.y_eq, res.y_in);
                    stats.kkt_residual = Some(kkt.max());
                    if verify && !(kkt.relative <= Check::tolerance(self.cfg.qp())) {
                        // A "solved" answer that does not satisfy its own problem: never fly it.
                        accepted = false;
                        stats.verify_failed = true;
                    }
                    stats.phases.verify_us = us_since(start);
                }
                if accepted && self.qp.soft_bounds() > 0 {
                    let slacks = &res.x[self.cfg.horizon() * MpcQp::STAGE..];
                    stats.max_slack = Some(slacks.iter().fold(0.0, |m: f64, s| m.max(*s)));
                }
                accepted && store_plan(&self.refs, &dx0, res.x, &mut self.plan_x, &mut self.plan_u)
            }
        };
        stats.prepared_held = backend.prepared_work_held();
        let inside = built(&mut self.backend).take_times();
        let ph = &mut stats.phases;
        ph.qp_update_us += inside.update_us;
        ph.qp_backward_us += inside.backward_us;
        ph.qp_forward_us = inside.forward_us;
        ph.qp_solve_us = inside.solve_us;
        let mut thrusts = if solved {
            self.plan_age = 0;
            self.plan_u[0]
        } else {
            if stats.qp_status.is_some_and(QpStatus::is_usable) {
                // "Solved" with a non-finite plan, or one that failed its verification:
                // never fly it.
                stats.qp_status = Some(QpStatus::NumericalError);
            }
            let (t_fb, which) = self.fallback(x);
            stats.fallback = Some(which);
            t_fb
        };
        stats.note(self.limits.clip(&mut thrusts));
        self.last_command = thrusts;
        self.last_measured = Some((t, *x, thrusts));
        Ok(ControlOutput {
            t,
            thrusts,
            reference: self.refs[0],
            stats,
        })
    }
}

impl Controller for Mpc {
    fn prepare(&mut self, t: f64) -> Result<(), ControlError> {
        Mpc::prepare(self, t)
    }

    fn step(&mut self, t: f64, x: &State) -> Result<ControlOutput, ControlError> {
        if self.prepared.map(|p| p.t) != Some(t) {
            Mpc::prepare(self, t)?;
        }
        self.feedback(x)
    }

    fn rotor_failed(&mut self, index: usize) {
        self.prepared = None;
        self.limits.fail(index);
        // The failed rotor gives 0 N whatever it was last commanded: the slew bound of the
        // next step starts from there (from the old command it would be infeasible).
        self.limits.clip(&mut self.last_command);
        self.reference.set_healthy(self.limits.healthy());
        self.forget_reference();
    }

    fn set_wind(&mut self, wind_e: Vector3<f64>) {
        self.prepared = None;
        if wind_e != self.disturbance.wind_e {
            self.kept.forget();
        }
        self.disturbance.wind_e = wind_e;
        self.reference.set_wind(wind_e);
        self.forget_reference();
    }

    fn set_disturbance(&mut self, d: &Disturbance) {
        self.prepared = None;
        if d.wind_e != self.disturbance.wind_e {
            self.kept.forget();
        }
        self.disturbance = *d;
        self.reference.set_disturbance(d);
        self.forget_reference();
    }

    fn name(&self) -> &'static str {
        "mpc"
    }

    fn backend(&self) -> Option<&'static str> {
        self.backend.as_ref().map(|b| b.name())
    }

    fn horizon(&self) -> Option<usize> {
        Some(self.cfg.horizon())
    }

    fn plan(&self) -> Option<(&[State], &[Thrusts])> {
        Some(Mpc::plan(self))
    }
}

/// An [`Mpc`] that hands itself and each step's output to `inspect` after the step: for
/// exporting the QPs it solved, cross-checking backends on them, or logging.
pub struct Inspected<F: FnMut(&Mpc, &ControlOutput)> {
    /// The MPC that flies.
    pub mpc: Mpc,
    inspect: F,
}

impl<F: FnMut(&Mpc, &ControlOutput)> Inspected<F> {
    /// `mpc`, with `inspect` called after each of its steps.
    pub fn new(mpc: Mpc, inspect: F) -> Self {
        Self { mpc, inspect }
    }
}

impl<F: FnMut(&Mpc, &ControlOutput) + Send> Controller for Inspected<F> {
    fn prepare(&mut self, t: f64) -> Result<(), ControlError> {
        self.mpc.prepare(t)
    }

    fn step(&mut self, t: f64, x: &State) -> Result<ControlOutput, ControlError> {
        let out = self.mpc.step(t, x)?;
        (self.inspect)(&self.mpc, &out);
        Ok(out)
    }

    fn rotor_failed(&mut self, index: usize) {
        self.mpc.rotor_failed(index);
    }

    fn set_wind(&mut self, wind_e: Vector3<f64>) {
        self.mpc.set_wind(wind_e);
    }

    fn set_disturbance(&mut self, d: &Disturbance) {
        self.mpc.set_disturbance(d);
    }

    crate::controller::forward_identity!(mpc);
}
