//! The transcription: each step's QP written in place from the reference, the kept
//! linearisations along the plan, the terminal cost and the bounds (the module docs of
//! [`super`]).

use std::time::Instant;

use hexa_model::{
    layout::{PHI, THETA},
    DiscreteLinearisation, Disturbance, MatA, Model, State, Thrusts, NU, NX,
};
use hexa_qp::OcpPattern;
use nalgebra::Vector3;

use super::kept::{Kept, KeptStages};
use super::plan::Plan;
use super::{us_since, MpcQp};
use crate::config::{Linearisation, MpcConfig};
use crate::controller::{state_error, ControlError, PhaseTimes, Reference, ThrustLimits};
use crate::flatness::RefPoint;

/// The last measured state, its time and the command then sent.
pub(super) type Measured<const ROTORS: usize = NU> = (f64, State, Thrusts<ROTORS>);

/// The states with bounds when a tilt bound is set: roll and pitch.
const TILT_STATES: [usize; 2] = [PHI, THETA];

/// Structural sparsity of `A` over every state the model can be in, found by OR-ing the
/// non-zeros of Jacobians at scattered points (wind on), then closed under the matrix
/// exponential: `Ad = e^{Ah}` can be non-zero wherever A's graph (plus I) reaches.
fn zoh_pattern<const ROTORS: usize>(
    model: &Model<ROTORS>,
) -> (Vec<(usize, usize)>, Vec<(usize, usize)>) {
    let mut a_nz = [[false; NX]; NX];
    for s in 0..8 {
        let v = |i: usize| ((s * 31 + i * 17) as f64 * 0.7913).sin();
        let x = State::from_fn(|i, _| 0.9 * v(i));
        let t = Thrusts::<ROTORS>::from_fn(|i, _| 5.0 + v(20 + i));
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
    let bd = (0..ROTORS)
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

/// What writes the MPC's QP, and what it keeps from step to step to write the next.
pub(super) struct Transcription<const ROTORS: usize = NU> {
    pub(super) cfg: MpcConfig<ROTORS>,
    pub(super) reference: Box<dyn Reference<ROTORS>>,
    pub(super) model: Model<ROTORS>,
    pub(super) disturbance: Disturbance,
    pub(super) limits: ThrustLimits<ROTORS>,
    /// The hover LQR's cost-to-go: where the terminal cost starts, and what it falls back
    /// to should an update fail.
    hover_p: MatA,
    pub(super) qp: MpcQp<ROTORS>,
    pub(super) refs: Vec<RefPoint<ROTORS>>,
    /// The time each of `refs` was sampled at (NaN: to be sampled), turned with them: a
    /// step's horizon shares all but its last sample with the one before.
    ref_times: Vec<f64>,
    pub(super) last_terminal_failed: bool,
    /// Stage 0's affine term is `b0_base + ad0 · δx_0`: what the measured state changes.
    pub(super) ad0: MatA,
    pub(super) b0_base: State,
    /// The state stage 0 was linearised at in the last prepare.
    pub(super) predicted: State,
    /// Each stage's last linearisation, shifted with the plan.
    kept: KeptStages<ROTORS>,
    /// `∂f/∂(F_d, M_d)`, constant.
    e_load: nalgebra::SMatrix<f64, NX, 6>,
}

/// `m · s` over s's non-zero entries alone: each column of the product sums m's columns
/// scaled by that column's entries in order, as nalgebra's product does, so skipping the
/// zeros changes no bit of a finite result. For `Γ E`, whose E has a handful of non-zeros
/// (forces enter the velocities, moments the rates).
fn mul_skipping_zeros<const R: usize, const K: usize, const C: usize>(
    m: &nalgebra::SMatrix<f64, R, K>,
    s: &nalgebra::SMatrix<f64, K, C>,
) -> nalgebra::SMatrix<f64, R, C> {
    let mut out = nalgebra::SMatrix::<f64, R, C>::zeros();
    for j in 0..C {
        for k in 0..K {
            let v = s[(k, j)];
            if v != 0.0 {
                for i in 0..R {
                    out[(i, j)] += m[(i, k)] * v;
                }
            }
        }
    }
    out
}

impl<const ROTORS: usize> Transcription<ROTORS> {
    /// The QP's structure for `cfg` on `model`, its constant costs (the terminal cost
    /// `hover_p` until a stage DARE replaces it), tracking `reference`.
    ///
    /// # Errors
    /// [`ControlError::Qp`] if the structure is refused.
    pub(super) fn new(
        model: Model<ROTORS>,
        reference: Box<dyn Reference<ROTORS>>,
        cfg: MpcConfig<ROTORS>,
        hover_p: MatA,
    ) -> Result<Self, ControlError> {
        let n = cfg.horizon();
        let p = &model.vehicle.params;
        let limits = ThrustLimits::new(p.t_min, p.t_max);
        let (ad, bd) = zoh_pattern(&model);
        let pattern = OcpPattern {
            horizon: n,
            a: ad,
            b: bd,
            q: (0..NX).map(|i| (i, i)).collect(),
            r: (0..ROTORS).map(|i| (i, i)).collect(),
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
        let mut qp = MpcQp::<ROTORS>::new(pattern)?;
        // Costs: R on every δu_k, Q on δx_1..δx_{N−1} (constant), P_N from the hover DARE
        // on, one Riccati step per control step (`write_terminal`).
        let w = cfg.weights();
        for st in &mut qp.inputs {
            st.r = nalgebra::SMatrix::from_diagonal(w.r());
        }
        for k in 1..n {
            qp.state_mut(k).q = MatA::from_diagonal(w.q());
        }
        qp.state_mut(n).q = hover_p;
        Ok(Self {
            refs: vec![reference.at(0.0); n + 1],
            ref_times: vec![f64::NAN; n + 1],
            last_terminal_failed: false,
            ad0: MatA::identity(),
            b0_base: State::zeros(),
            predicted: State::zeros(),
            kept: KeptStages::new(n),
            e_load: model.disturbance_matrix(),
            hover_p,
            disturbance: Disturbance::none(),
            cfg,
            reference,
            model,
            limits,
            qp,
        })
    }

    /// The reference changed: every sample is taken again at the next step.
    pub(super) fn forget_reference(&mut self) {
        self.ref_times.fill(f64::NAN);
    }

    /// Another disturbance from the next step on; a change of wind also forgets the kept
    /// linearisations (the Jacobians depend on it, not on the load).
    pub(super) fn set_disturbance(&mut self, d: &Disturbance) {
        if d.wind_e != self.disturbance.wind_e {
            self.kept.forget();
        }
        self.disturbance = *d;
        self.reference.set_disturbance(d);
        self.forget_reference();
    }

    /// Another mean wind from the next step on.
    pub(super) fn set_wind(&mut self, wind_e: Vector3<f64>) {
        if wind_e != self.disturbance.wind_e {
            self.kept.forget();
        }
        self.disturbance.wind_e = wind_e;
        self.reference.set_wind(wind_e);
        self.forget_reference();
    }

    /// Linearisation point of stage k.
    fn linearisation_point(
        &self,
        k: usize,
        dx0: &State,
        plan: &Plan<ROTORS>,
    ) -> (State, Thrusts<ROTORS>) {
        let r = &self.refs[k];
        match self.cfg.linearisation() {
            Linearisation::Reference => (r.x, r.thrusts),
            Linearisation::PreviousSolution => {
                let u = if plan.usable() { plan.u[k] } else { r.thrusts };
                if k == 0 {
                    (r.x + dx0, u)
                } else if plan.usable() {
                    (plan.x[k], u)
                } else {
                    (r.x, r.thrusts)
                }
            }
        }
    }

    fn discretise(
        &self,
        x_bar: &State,
        t_bar: &Thrusts<ROTORS>,
    ) -> Result<(DiscreteLinearisation<ROTORS>, MatA), ControlError> {
        let j = self.model.jacobians(x_bar, t_bar, &self.disturbance)?;
        Ok(self
            .cfg
            .discretiser()
            .discretise_with_gamma(&j, self.cfg.period()))
    }

    /// Makes stage k's kept slot hold a linearisation for the stage's point: the one kept
    /// if the point has moved by at most the reuse bound since it was computed, else a
    /// new one (module docs, "Kept linearisations"). Returns whether it computed one.
    fn linearise_stage(
        &mut self,
        k: usize,
        dx0: &State,
        plan: &Plan<ROTORS>,
    ) -> Result<bool, ControlError> {
        let (xb, tb) = self.linearisation_point(k, dx0, plan);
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
            gamma_e: mul_skipping_zeros(&gamma, &self.e_load),
            d,
        };
        Ok(true)
    }

    /// Writes stage k's dynamics into the QP from its linearisation; returns whether that
    /// was computed afresh.
    pub(super) fn write_stage(
        &mut self,
        k: usize,
        dx0: &State,
        plan: &Plan<ROTORS>,
    ) -> Result<bool, ControlError> {
        let fresh = self.linearise_stage(k, dx0, plan)?;
        let Kept {
            x: xb, t: tb, d, ..
        } = self.kept.stage(k);
        let (r0, r1) = (&self.refs[k], &self.refs[k + 1]);
        let mut e = xb + d.drift + d.Ad * (r0.x - xb) + d.Bd * (r0.thrusts - tb) - r1.x;
        let stage = &mut self.qp.inputs[k];
        // The QP reads A_k and B_k at its pattern's entries only, and outside them Ad and
        // Bd are zero (the pattern is their structure), so they are copied whole: one
        // block move rather than an indexed write per entry.
        if k == 0 {
            // x_0 is data: A_0 δx_0 is part of b_0, the one value the measurement changes.
            self.b0_base = e;
            self.ad0 = d.Ad;
            e += d.Ad * dx0;
        } else {
            stage.a = d.Ad;
        }
        stage.b = d.Bd;
        stage.c = e;
        Ok(fresh)
    }

    /// The thrust, tilt and slew bounds of every stage; the slew bound's first row from
    /// `last_command`.
    fn write_bounds(&mut self, last_command: &Thrusts<ROTORS>) {
        let n = self.cfg.horizon();
        for k in 0..n {
            let tr = self.refs[k].thrusts;
            let st = &mut self.qp.inputs[k];
            st.u_lo = self.limits.lo - tr;
            st.u_hi = self.limits.hi - tr;
        }
        if let Some(tilt) = self.cfg.max_tilt() {
            for k in 1..=n {
                let xr = self.refs[k].x;
                let prices = self.cfg.soft_tilt();
                let bounds = &mut self.qp.state_mut(k).bounds;
                for (bound, &state) in bounds.iter_mut().zip(&TILT_STATES) {
                    (bound.lo, bound.hi) = (-tilt - xr[state], tilt - xr[state]);
                    if let Some(p) = prices {
                        (bound.slack_linear, bound.slack_quadratic) = (p.linear, p.quadratic);
                    }
                }
            }
        }
        if let Some(slew) = self.cfg.max_slew() {
            let dmax = slew * self.cfg.period();
            // δu_k − δu_{k−1} ∈ ±Δ − (T_ref,k − T_ref,k−1); before the horizon the last
            // command, in deviation coordinates of stage 0.
            self.qp.u_prev = last_command - self.refs[0].thrusts;
            for k in 0..n {
                let st = &mut self.qp.inputs[k];
                if k == 0 {
                    st.du_lo = Thrusts::<ROTORS>::repeat(-dmax);
                    st.du_hi = Thrusts::<ROTORS>::repeat(dmax);
                } else {
                    let offset = self.refs[k].thrusts - self.refs[k - 1].thrusts;
                    st.du_lo = Thrusts::<ROTORS>::from_fn(|i, _| -dmax - offset[i]);
                    st.du_hi = Thrusts::<ROTORS>::from_fn(|i, _| dmax - offset[i]);
                }
            }
        }
    }

    /// The terminal cost: one Riccati step from the last one's, for the last stage's pair,
    ///
    /// ```text
    /// P ← Q + Aᵀ P A − Aᵀ P B (R + Bᵀ P B)⁻¹ Bᵀ P A,
    /// ```
    ///
    /// so that P follows the DARE solution of the moving pair (for a pair that stays, it
    /// converges to it, at the closed loop's rate; the hover DARE is where it starts).
    /// The same small cost every step, where solving the DARE anew whenever the pair had
    /// moved cost a third of the steps it fell on (docs/performance.md, "The terminal
    /// cost"). Returns whether the cost was updated (false: it failed, and the hover
    /// cost-to-go is used).
    fn write_terminal(&mut self) -> bool {
        let last = &self.kept.stage(self.cfg.horizon() - 1).d;
        let n = self.qp.horizon();
        let (a, b) = (&last.Ad, &last.Bd);
        let p = &self.qp.state(n).q;
        let (pa, pb) = (p * a, p * b);
        let h = self.cfg.weights().r_matrix() + b.transpose() * pb;
        let next = h
            .cholesky()
            .map(|h| {
                let gain = h.solve(&(pb.transpose() * a));
                self.cfg.weights().q_matrix() + a.transpose() * pa - (a.transpose() * pb) * gain
            })
            .filter(|p| p.iter().all(|v| v.is_finite()));
        self.last_terminal_failed = next.is_none();
        self.qp.state_mut(n).q = next.map_or(self.hover_p, |p| (p + p.transpose()) * 0.5);
        next.is_some()
    }

    /// The state the step at `t` is expected to start from: the last measured state
    /// carried through the model with the last command (one RK4 step), or the reference
    /// when there is none (the first step, a gap in the calls, a prediction leaving the
    /// model's domain).
    fn predicted_state(&self, t: f64, last_measured: Option<Measured<ROTORS>>) -> State {
        let h = self.cfg.period();
        let Some((t_last, x_last, sent)) = last_measured else {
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

    /// Builds the QP of the step at `t` in place, stage 0 from the state predicted from
    /// `last_measured` (the measurement then changes only `b_0`), along `plan` (already
    /// shifted to this step when `shift`), the slew bound from `last_command`; returns
    /// the phase times.
    pub(super) fn write_qp(
        &mut self,
        t: f64,
        shift: bool,
        plan: &Plan<ROTORS>,
        last_command: &Thrusts<ROTORS>,
        last_measured: Option<Measured<ROTORS>>,
    ) -> Result<PhaseTimes, ControlError> {
        let mut phases = PhaseTimes::default();
        let start = Instant::now();
        let n = self.cfg.horizon();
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
            self.kept.shift();
        }
        self.predicted = self.predicted_state(t, last_measured);
        let dx0 = state_error(&self.predicted, &self.refs[0].x);
        for k in 0..n {
            phases.stages_linearised += usize::from(self.write_stage(k, &dx0, plan)?);
        }
        phases.linearise_us = us_since(start);
        let start = Instant::now();
        phases.terminal_solved = self.write_terminal();
        self.write_bounds(last_command);
        phases.terminal_us = us_since(start);
        Ok(phases)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use hexa_model::{Discretiser, Vehicle};

    /// What `write_stage` copies whole is zero outside the QP's pattern: the default
    /// discretiser's Ad and Bd, at points and winds the pattern was not sampled at
    /// (harsh attitudes and rates, thrusts across the range), on the flat, canted and
    /// coaxial airframes, are exactly 0.0 wherever the pattern has no entry.
    #[test]
    fn discretised_stages_are_zero_outside_the_pattern() {
        let airframes = [
            "",
            "cant = 0.3\ndrag_area = [0.1, 0.1, 0.15]",
            "airframe = \"coax_y6\"\ncoax_efficiency = 0.8\ndrag_area = [0.1, 0.12, 0.15]",
        ];
        for text in airframes {
            let model = Model::<6>::new(Vehicle::new(toml::from_str(text).unwrap()).unwrap());
            let (ad, bd) = zoh_pattern(&model);
            let mut checked = 0;
            for s in 0..40 {
                let v = |i: usize| ((s * 53 + i * 29) as f64 * 1.3171).cos();
                let x = State::from_fn(|i, _| 1.2 * v(i));
                let t = Thrusts::<6>::from_fn(|i, _| 8.0 + 7.0 * v(30 + i));
                let d = Disturbance {
                    wind_e: Vector3::new(v(50), v(51), v(52)) * 6.0,
                    ..Disturbance::none()
                };
                let j = model.jacobians(&x, &t, &d).unwrap();
                let lin = Discretiser::default().discretise(&j, 0.02);
                for (i, c) in (0..NX).flat_map(|c| (0..NX).map(move |i| (i, c))) {
                    if !ad.contains(&(i, c)) {
                        assert_eq!(lin.Ad[(i, c)], 0.0, "{text:?}: Ad[({i}, {c})]");
                        checked += 1;
                    }
                }
                for (i, c) in (0..6).flat_map(|c| (0..NX).map(move |i| (i, c))) {
                    if !bd.contains(&(i, c)) {
                        assert_eq!(lin.Bd[(i, c)], 0.0, "{text:?}: Bd[({i}, {c})]");
                        checked += 1;
                    }
                }
            }
            // The pattern leaves entries out (the position columns off the diagonal,
            // at least): the test checks something.
            assert!(
                checked >= 40 * 33,
                "{text:?}: only {checked} entries outside"
            );
        }
    }
}
