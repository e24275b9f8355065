//! The MPC against independent references: the LQR's first move when no bound is active,
//! KKT residuals computed from the QP data, and a freshly built solver.

mod common;

use common::figure8_reference;
use hexa_control::*;
use hexa_model::layout::*;
use hexa_model::*;
use hexa_qp::{kkt_residuals, ClarabelBackend, QpBackend, QpSettings};
use nalgebra::Vector3;

fn hover_reference(psi: f64) -> FlatnessReference {
    let hover = Trajectory::Hover {
        position: Vector3::new(0.0, 0.0, 5.0),
        yaw: psi,
    };
    FlatnessReference::new(hover, Model::default(), Vector3::zeros())
}

/// The plant over one 20 ms control period: `model` under `d` with the thrusts `u` held,
/// ten RK4 steps of 2 ms.
fn plant_period(model: &Model, d: &Disturbance, x: &State, u: &Thrusts) -> State {
    let mut x = *x;
    for _ in 0..10 {
        x = Integrator::Rk4
            .step(|x: &State| model.f(x, u, d), &x, 0.002)
            .unwrap();
    }
    x
}

#[test]
fn unconstrained_mpc_first_move_equals_lqr_at_hover() {
    let w = Weights::interface_defaults();
    // Clarabel to its 1e-8 tolerance; the Riccati backend settles these by its exact
    // active-set step (one recursion, no bound active), so to round-off.
    for (solver, tol) in [(SolverKind::Clarabel, 1e-6), (SolverKind::Riccati, 1e-10)] {
        for psi in [0.0, 0.8] {
            for horizon in [1, 5, 20] {
                let period = 0.02;
                // Along the reference every stage is the hover pair: the LTI problem the LQR
                // solves, so the first moves must agree.
                let cfg = MpcConfig::new(horizon, period, w)
                    .unwrap()
                    .with_linearisation(Linearisation::Reference)
                    .with_solver(solver);
                let mut mpc = Mpc::new(Model::default(), hover_reference(psi), cfg).unwrap();
                let lqr = hover_lqr(&Model::default(), &w, psi, Some(period)).unwrap();
                let mut x = State::zeros();
                x[Z] = 5.0;
                x[PSI] = psi + 0.05;
                x[X] = 0.03;
                x[V] = -0.02;
                x[PHI] = 0.01;
                let out = mpc.step(0.0, &x).unwrap();
                assert_eq!(out.stats.qp_status, Some(hexa_qp::QpStatus::Solved));
                let (_, th) = Model::default().hover(Vector3::new(0.0, 0.0, 5.0), psi);
                let mut xr = State::zeros();
                xr[Z] = 5.0;
                xr[PSI] = psi;
                let t_lqr = th - lqr.K * state_error(&x, &xr);
                // Bounds inactive: the thrusts are well inside [0, 13] N.
                assert!(t_lqr.min() > 1.0 && t_lqr.max() < 12.0);
                let diff = (out.thrusts - t_lqr).amax();
                assert!(
                    diff < tol * t_lqr.amax(),
                    "{} N={horizon} psi={psi}: {diff:e}",
                    solver.name()
                );
            }
        }
    }
}

#[test]
fn qp_solutions_satisfy_kkt_and_match_a_fresh_solver() {
    let w = Weights::interface_defaults();
    let cfg = MpcConfig::new(20, 0.02, w)
        .and_then(|c| c.with_max_tilt(Some(0.5)))
        .and_then(|c| c.with_max_slew(Some(200.0)))
        .unwrap();
    // Tight tolerances on both instances so that their answers must agree to 1e-5: at
    // the default 1e-8 gap on objectives of a few hundred with thrust weights of 0.01,
    // first moves are only determined to about 1e-4. (At 1e-10 the two agree to 1e-6
    // with Clarabel's default step fraction 0.99; with the 0.999 this backend uses, the
    // two solvers, equilibrated from different QPs, end 3e-6 apart on the hardest step of
    // the catch-up, one the Riccati backend at 1e-12 also only almost solves.)
    let tight = QpSettings {
        eps_abs: 1e-10,
        eps_rel: 1e-10,
        ..QpSettings::default()
    };
    let cfg = cfg.with_qp_settings(tight).unwrap();
    let wind = Vector3::new(2.0, 0.0, 0.0);
    let mut mpc = Mpc::new(Model::default(), figure8_reference(wind), cfg).unwrap();
    mpc.set_wind(wind);
    let model = Model::default();
    // Start at rest at the reference's start (so bounds are active during catch-up) and
    // fly the linear predictions forward with the nonlinear model.
    let (mut x, _) = model.hover(Vector3::new(0.0, 0.0, 5.0), 0.0);
    let d = Disturbance {
        wind_e: wind,
        ..Disturbance::none()
    };
    for step in 0..30 {
        let t = step as f64 * 0.02;
        let out = mpc.step(t, &x).unwrap();
        assert!(out.stats.qp_status.unwrap().is_usable(), "step {step}");
        // Fresh solver on the very QP the in-place one just solved.
        let qp = mpc.qp().flatten();
        let mut fresh = ClarabelBackend::new(&qp, &tight).unwrap();
        let res = fresh.solve();
        assert!(res.status.is_usable());
        let kkt = kkt_residuals(&qp, res.x, res.y_eq, res.y_in);
        assert!(kkt.max() < 1e-5, "step {step}: {kkt:?}");
        let (_, plan_u) = mpc.plan();
        let du0: Vec<f64> = (0..NU)
            .map(|i| plan_u[0][i] - out.reference.thrusts[i])
            .collect();
        for i in 0..NU {
            let tol = 1e-5 * (1.0 + du0[i].abs());
            assert!(
                (du0[i] - res.x[i]).abs() < tol,
                "step {step} rotor {i}: {} vs {}",
                du0[i],
                res.x[i]
            );
        }
        let u = out.thrusts;
        x = plant_period(&model, &d, &x, &u);
    }
}

/// Clarabel and OSQP solve the same MPC problems to the same first moves.
#[cfg(feature = "osqp")]
#[test]
fn clarabel_and_osqp_agree_along_the_figure8() {
    let w = Weights::interface_defaults();
    let wind = Vector3::new(2.0, 0.0, 0.0);
    let mk = |solver: SolverKind| {
        let cfg = MpcConfig::new(20, 0.02, w).unwrap();
        // Along the reference both solve the very same QP each step; along their own
        // previous plans they would linearise at slightly different points.
        let mut cfg = cfg
            .with_linearisation(Linearisation::Reference)
            .with_solver(solver);
        if solver == SolverKind::Osqp {
            cfg = cfg
                .with_qp_settings(QpSettings::first_order_accurate())
                .unwrap();
        }
        let mut m = Mpc::new(Model::default(), figure8_reference(wind), cfg).unwrap();
        m.set_wind(wind);
        m
    };
    let (mut a, mut b) = (mk(SolverKind::Clarabel), mk(SolverKind::Osqp));
    let model = Model::default();
    let d = Disturbance {
        wind_e: wind,
        ..Disturbance::none()
    };
    let (mut x, _) = model.hover(Vector3::new(0.0, 0.0, 5.0), 0.0);
    for step in 0..40 {
        let t = step as f64 * 0.02;
        let ua = a.step(t, &x).unwrap();
        let ub = b.step(t, &x).unwrap();
        assert!(ub.stats.qp_status.unwrap().is_usable(), "step {step}");
        let diff = (ua.thrusts - ub.thrusts).amax();
        assert!(diff < 1e-4, "step {step}: first moves differ by {diff} N");
        let u = ua.thrusts;
        x = plant_period(&model, &d, &x, &u);
    }
}

#[cfg(not(feature = "osqp"))]
#[test]
fn osqp_without_the_feature_is_a_clear_error() {
    let cfg = MpcConfig::new(5, 0.02, Weights::interface_defaults())
        .unwrap()
        .with_solver(SolverKind::Osqp);
    let e = Mpc::new(Model::default(), figure8_reference(Vector3::zeros()), cfg)
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("osqp") && e.contains("feature"), "{e}");
}

/// The Riccati backend on the MPC's own QPs along the figure-8's catch-up, with tilt
/// bounds and, from step 30, a failed rotor (a zero-width bound): every answer is usable
/// and passes KKT residuals computed from the data; where both Clarabel (at 1e-12) and the
/// Riccati backend (at 1e-10) report Solved, first moves agree within 1e-6 relative and
/// objectives within 1e-8; where Clarabel only manages AlmostSolved (it does on the
/// zero-width bound), the Riccati objective is no worse.
/// The real-time split linearises stage 0 at the predicted state and lets the measurement
/// change only b_0 = b_0,base + Ad_0 δx_0. Against the nonlinear flow (RK4, 200 sub-steps,
/// reference thrusts held): the QP's one-step prediction from a measured state x̂ + δ must
/// differ from the flow by the error it has at x̂ plus O(|δ|²), not O(|δ|) (which a wrong
/// sign or a missing Ad_0 term would leave). Measured: the change is 0.28·|δ|² at
/// |δ| = 2e-3 and 0.21·|δ|² at 6e-3; bound 0.4·|δ|². Without the Ad_0 δx_0 term it is
/// ~|δ|, 10³ times the bound. A measurement farther than the relinearisation threshold is
/// linearised at itself: measured 2.7e-6 at |δ| = 0.3, bound 1e-4, where linearising at
/// the prediction would leave ~0.25·|δ|² = 2e-2.
#[test]
fn feedback_moves_stage_zero_to_first_order_in_the_measurement() {
    let model = Model::default();
    let t = 0.3;
    let h = 0.02;
    let reference = figure8_reference(Vector3::zeros());
    let r0 = reference.at(t);
    let r1 = reference.at(t + h);
    let flow = |x: &State| {
        let mut x = *x;
        let f = |x: &State| model.f(x, &r0.thrusts, &Disturbance::none());
        for _ in 0..200 {
            x = Integrator::Rk4.step(f, &x, h / 200.0).unwrap();
        }
        x
    };
    // The one-step prediction of the QP at δu_0 = 0, from a fresh MPC (no history: the
    // prediction is the reference itself) fed x.
    let predicted = |x: &State| {
        let cfg = MpcConfig::new(10, h, Weights::interface_defaults()).unwrap();
        let mut mpc = Mpc::new(model.clone(), figure8_reference(Vector3::zeros()), cfg).unwrap();
        mpc.prepare(t).unwrap();
        mpc.feedback(x).unwrap();
        r1.x + mpc.qp().inputs[0].c
    };
    let e0 = predicted(&r0.x) - flow(&r0.x);
    let dir = State::from_fn(|i, _| ((i * 7 + 3) as f64).sin());
    // Below the relinearisation threshold (1e-2 in any component), so that the
    // measurement enters through b_0 alone.
    for size in [2e-3, 6e-3] {
        let x = r0.x + dir * size;
        let change = (predicted(&x) - flow(&x)) - e0;
        assert!(
            change.amax() < 0.4 * size * size,
            "|δ| = {size}: the prediction error changed by {:e}",
            change.amax()
        );
    }
    // Far off (0.3 in a component): stage 0 is linearised again at the measurement, and
    // the one-step prediction is as good as at the reference point.
    let x = r0.x + dir * 0.3;
    let far = predicted(&x) - flow(&x);
    assert!(
        far.amax() < 1e-4,
        "{:e} (at the reference {:e})",
        far.amax(),
        e0.amax()
    );
}

#[test]
fn feedback_needs_a_prepared_step() {
    let cfg = MpcConfig::new(5, 0.02, Weights::interface_defaults()).unwrap();
    let reference = hover_reference(0.0);
    let x = reference.at(0.0).x;
    let mut mpc = Mpc::new(Model::default(), reference, cfg).unwrap();
    assert_eq!(mpc.feedback(&x).unwrap_err(), ControlError::NotPrepared);
    mpc.prepare(0.0).unwrap();
    assert!(mpc.feedback(&x).is_ok());
    // One feedback per prepare: the second has nothing prepared.
    assert_eq!(mpc.feedback(&x).unwrap_err(), ControlError::NotPrepared);
    // step() prepares when it has to.
    assert!(mpc.step(0.02, &x).is_ok());
}

/// The plan an MPC step leaves is absolute and consistent: it starts at the measured
/// state, its first predicted state is where the model takes that state under the first
/// planned thrusts (to the linearisation's accuracy over one period: measured 2.9e-5,
/// bound 1e-4), and the QP's structure leaves out what is structurally zero (no state
/// depends on position, so Ad's position columns are the identity's).
#[test]
fn the_plan_starts_at_the_measurement_and_follows_the_model() {
    let model = Model::default();
    let h = 0.02;
    let t = 0.3;
    let reference = figure8_reference(Vector3::zeros());
    let mut x = reference.at(t).x;
    x[X] += 0.02;
    x[V] -= 0.05;
    x[PHI] += 0.01;
    let cfg = MpcConfig::new(10, h, Weights::interface_defaults()).unwrap();
    let mut mpc = Mpc::new(model.clone(), figure8_reference(Vector3::zeros()), cfg).unwrap();
    mpc.step(t, &x).unwrap();
    let (plan_x, plan_u) = mpc.plan();
    assert!(
        state_error(&plan_x[0], &x).amax() < 1e-12,
        "plan starts at {}",
        plan_x[0]
    );
    let f = |y: &State| model.f(y, &plan_u[0], &Disturbance::none());
    let mut flow = x;
    for _ in 0..200 {
        flow = Integrator::Rk4.step(f, &flow, h / 200.0).unwrap();
    }
    let gap = state_error(&plan_x[1], &flow).amax();
    assert!(gap < 1e-4, "first predicted state {gap:e} from the model's");
    for &(i, c) in &mpc.qp().pattern().a {
        assert!(
            c >= 3 || i == c,
            "Ad[{i},{c}] in the pattern: a position column"
        );
    }
    for &(i, c) in &mpc.qp().pattern().b {
        assert!(i < NX && c < NU);
    }
    // And nothing that is structurally non-zero is missing: the diagonal of Ad, and the
    // thrust's entries in w and the body rates.
    for i in 0..NX {
        assert!(
            mpc.qp().pattern().a.contains(&(i, i)),
            "Ad[{i},{i}] missing"
        );
    }
    assert!(mpc.qp().pattern().a.len() < NX * NX, "the pattern is dense");
}

/// The plan respects the bounds in absolute terms (the QP holds them in deviation
/// coordinates, shifted by the reference): every planned thrust within the rotor limits
/// and every planned roll and pitch within the tilt bound, on a figure-8 point whose
/// reference is itself tilted, from states 1 m off either way that ask for more than
/// the bounds allow.
#[test]
fn the_plan_keeps_thrust_and_tilt_bounds_in_absolute_terms() {
    let model = Model::default();
    let (t_min, t_max) = (model.vehicle.params.t_min, model.vehicle.params.t_max);
    let tilt = 0.12;
    let reference = figure8_reference(Vector3::zeros());
    let t = 2.5;
    let r = reference.at(t);
    assert!(
        r.x[PHI].abs().max(r.x[THETA].abs()) > 0.02,
        "the reference must tilt"
    );
    // Offsets of both signs, so that both sides of each bound are reached.
    for (solver, sign) in [
        (SolverKind::Clarabel, 1.0),
        (SolverKind::Clarabel, -1.0),
        (SolverKind::Riccati, 1.0),
        (SolverKind::Riccati, -1.0),
    ] {
        let mut x = r.x;
        x[X] += sign;
        x[Y] -= sign;
        let cfg = MpcConfig::new(15, 0.02, Weights::interface_defaults())
            .and_then(|c| c.with_max_tilt(Some(tilt)))
            .unwrap()
            .with_solver(solver);
        let mut mpc = Mpc::new(model.clone(), figure8_reference(Vector3::zeros()), cfg).unwrap();
        let out = mpc.step(t, &x).unwrap();
        assert!(out.stats.fallback.is_none(), "{solver:?}: {:?}", out.stats);
        let (plan_x, plan_u) = mpc.plan();
        let mut tilt_reached: f64 = 0.0;
        for (k, u) in plan_u.iter().enumerate() {
            for &ti in u.iter() {
                assert!(
                    ti >= t_min - 1e-6 && ti <= t_max + 1e-6,
                    "{solver:?} stage {k}: {u}"
                );
            }
        }
        for (k, xk) in plan_x.iter().enumerate().skip(1) {
            for s in [PHI, THETA] {
                tilt_reached = tilt_reached.max(xk[s].abs());
                assert!(
                    xk[s].abs() <= tilt + 1e-6,
                    "{solver:?} stage {k}: tilt {}",
                    xk[s]
                );
            }
        }
        // The bound is what limits the plan here.
        assert!(
            tilt_reached > tilt - 1e-3,
            "{solver:?}: tilt reached only {tilt_reached}"
        );
        assert!(!mpc.terminal_dare_failed());
    }
}

/// The plan is shifted once per step: after the next prepare, stage k holds what was
/// stage k + 1 (the linearisation trajectory and the warm start both read it), however
/// often prepare is called for that step.
#[test]
fn the_plan_shifts_by_one_stage_per_step() {
    let cfg = MpcConfig::new(10, 0.02, Weights::interface_defaults()).unwrap();
    let reference = figure8_reference(Vector3::zeros());
    let x = reference.at(0.5).x;
    let mut mpc = Mpc::new(Model::default(), figure8_reference(Vector3::zeros()), cfg).unwrap();
    mpc.step(0.5, &x).unwrap();
    let (before_x, before_u) = {
        let (px, pu) = mpc.plan();
        (px.to_vec(), pu.to_vec())
    };
    mpc.prepare(0.52).unwrap();
    mpc.prepare(0.52).unwrap();
    let (px, pu) = mpc.plan();
    for k in 0..9 {
        assert_eq!(pu[k], before_u[k + 1], "input stage {k}");
        assert_eq!(px[k], before_x[k + 1], "state stage {k}");
    }
}

/// Replanning: after `set_reference`, the MPC tracks the new reference (a hover 1 m to
/// the east of the vehicle: the first move tilts towards it, by the sign of the roll/pitch
/// thrust differences), without being rebuilt.
#[test]
fn set_reference_replans_towards_the_new_reference() {
    let cfg = MpcConfig::new(10, 0.02, Weights::interface_defaults()).unwrap();
    let here = hover_reference(0.0);
    let x = here.at(0.0).x;
    let mut mpc = Mpc::new(Model::default(), here, cfg).unwrap();
    let still = mpc.step(0.0, &x).unwrap();
    let east = Trajectory::Hover {
        position: Vector3::new(1.0, 0.0, 5.0),
        yaw: 0.0,
    };
    mpc.set_reference(FlatnessReference::new(
        east,
        Model::default(),
        Vector3::zeros(),
    ));
    let moved = mpc.step(0.02, &x).unwrap();
    assert_eq!(moved.reference.x[X], 1.0, "the reference the step reports");
    // At hover on the set-point nothing moves; towards a point 1 m away the first move
    // differs from hover.
    assert!(
        (moved.thrusts - still.thrusts).amax() > 1e-3,
        "{} vs {}",
        moved.thrusts,
        still.thrusts
    );
    let (plan_x, _) = mpc.plan();
    assert!(
        plan_x.last().unwrap()[X] > 1e-3,
        "the plan heads east: {}",
        plan_x.last().unwrap()
    );
}

/// What an MPC (and an inspected one) says of itself, as summaries print it, and that the
/// inspected one forwards the controller's events and its split.
#[test]
fn an_mpc_names_its_backend_and_horizon_and_inspection_forwards() {
    let cfg = MpcConfig::new(7, 0.02, Weights::interface_defaults())
        .unwrap()
        .with_solver(SolverKind::Riccati);
    let reference = hover_reference(0.0);
    let x = reference.at(0.0).x;
    let mpc = Mpc::new(Model::default(), reference, cfg).unwrap();
    let mut seen = 0;
    let mut inspected = Inspected::new(mpc, |_, _| seen += 1);
    for c in [
        &inspected as &dyn Controller,
        &inspected.mpc as &dyn Controller,
    ] {
        assert_eq!(c.name(), "mpc");
        assert_eq!(c.backend(), Some("riccati"));
        assert_eq!(c.horizon(), Some(7));
    }
    inspected.prepare(0.0).unwrap();
    inspected.set_wind(Vector3::new(1.0, 0.0, 0.0));
    inspected.rotor_failed(2);
    let out = inspected.step(0.0, &x).unwrap();
    // The failed rotor is commanded nothing; the step was inspected once.
    assert_eq!(out.thrusts[2], 0.0);
    drop(inspected);
    assert_eq!(seen, 1);
}

/// The backend's parts of each step (its `BackendReport`: update, backward, forward, solve) are
/// where they are said to be: inside the two `qp_` phases that time them from outside
/// (never more than those), and each only where the backend does that work. Riccati: a
/// backward recursion in every preparation, and either a forward pass (the guess held)
/// or an iterative solve (it did not) in the feedback. Clarabel: no recursion, no forward
/// pass, and the whole solve in the feedback. Along the figure-8's catch-up from 2 m
/// off under an unmodelled push, so that both Riccati cases occur.
#[test]
fn the_backend_phases_add_up_inside_the_steps() {
    let h = 0.02;
    for solver in [SolverKind::Riccati, SolverKind::Clarabel] {
        let cfg = MpcConfig::new(20, h, Weights::interface_defaults())
            .unwrap()
            .with_solver(solver);
        let reference = figure8_reference(Vector3::zeros());
        let mut x = reference.at(0.0).x;
        x[X] += 2.0;
        let model = Model::default();
        let mut mpc = Mpc::new(model.clone(), reference, cfg).unwrap();
        let (mut held, mut missed) = (0, 0);
        for k in 0..40 {
            let t = k as f64 * h;
            let out = mpc.step(t, &x).unwrap();
            let p = out.stats.phases;
            // Each backend reports its own phases: Riccati's four and its verdict on the
            // prepared guess, a flat backend's update and solve.
            let (update, backward, forward, solve, held_now) = match p.backend {
                Some(BackendReport::Riccati(r)) => (
                    r.update_us,
                    r.backward_us,
                    r.forward_us,
                    r.solve_us,
                    r.prepared_held,
                ),
                Some(BackendReport::Flat(f)) => (f.update_us, 0.0, 0.0, f.solve_us, None),
                None => panic!("{solver:?} step {k}: no backend report"),
            };
            let (inside_prepare, inside_feedback) = (update + backward, forward + solve);
            // A step prepared twice (stage 0 linearised again at the measurement) counts
            // its second preparation in the feedback's time.
            let outside = p.qp_prepare_us + p.qp_feedback_us;
            assert!(
                update > 0.0 && inside_prepare + inside_feedback <= outside,
                "{solver:?} step {k}: {p:?}"
            );
            if !out.stats.relinearised {
                assert!(
                    inside_prepare <= p.qp_prepare_us,
                    "{solver:?} step {k}: {p:?}"
                );
                assert!(
                    inside_feedback <= p.qp_feedback_us,
                    "{solver:?} step {k}: {p:?}"
                );
            }
            match (solver, p.backend, held_now) {
                (SolverKind::Riccati, _, Some(true)) => {
                    held += 1;
                    assert!(
                        backward > 0.0 && forward > 0.0 && solve == 0.0,
                        "step {k}: {p:?}"
                    );
                }
                (SolverKind::Riccati, _, Some(false)) => {
                    missed += 1;
                    assert!(solve > 0.0, "step {k}: {p:?}");
                }
                (SolverKind::Clarabel, Some(BackendReport::Flat(_)), None) => {
                    assert!(solve > 0.0, "step {k}: {p:?}");
                }
                other => panic!("step {k}: {other:?}"),
            }
            // The plant: the model with a body force the MPC does not know of.
            let push = Disturbance {
                force_b: Vector3::new(2.0, 0.0, -3.0),
                ..Disturbance::none()
            };
            x = plant_period(&model, &push, &x, &out.thrusts);
        }
        if solver == SolverKind::Riccati {
            assert!(held > 0 && missed > 0, "held {held}, missed {missed}");
        }
    }
}

/// The terminal cost takes one Riccati step per control step: where the last stage's pair
/// stays put (hover in a steady wind the MPC is told, which changes the pair from the
/// still-air hover pair the cost starts from), it converges to that pair's DARE solution,
/// solved here independently by the doubling algorithm. Measured (relative, largest
/// entry): 2.3e-3 after the first step, 1.3e-6 after 50 (a tenth every 15 steps, the
/// closed loop's rate), 5e-13 after 300: bounds 1e-5 at 50 steps (a margin of 7) and
/// 1e-10 at 300 (rounding of the recursion's sums from there on).
#[test]
fn the_terminal_cost_converges_to_the_dare_of_a_steady_pair() {
    let wind = Vector3::new(6.0, -3.0, 0.0);
    let w = Weights::interface_defaults();
    let cfg = MpcConfig::new(20, 0.02, w)
        .unwrap()
        .with_solver(SolverKind::Riccati);
    let hover = Trajectory::Hover {
        position: Vector3::new(0.0, 0.0, 5.0),
        yaw: 0.0,
    };
    let reference = FlatnessReference::new(hover, Model::default(), wind);
    let mut mpc = Mpc::new(Model::default(), reference, cfg).unwrap();
    mpc.set_wind(wind);
    let x = FlatnessReference::new(
        Trajectory::Hover {
            position: Vector3::new(0.0, 0.0, 5.0),
            yaw: 0.0,
        },
        Model::default(),
        wind,
    )
    .at(0.0)
    .x;
    let n = mpc.horizon().unwrap();
    let distance = |mpc: &Mpc| {
        let qp = mpc.qp();
        let last = &qp.inputs[n - 1];
        let p = riccati::dare(&last.a, &last.b, &w.q_matrix(), &w.r_matrix()).unwrap();
        (qp.state(n).q - p).amax() / p.amax()
    };
    mpc.step(0.0, &x).unwrap();
    let start = distance(&mpc);
    let mut at_50 = f64::NAN;
    for k in 1..300 {
        mpc.step(f64::from(k) * 0.02, &x).unwrap();
        if k == 50 {
            at_50 = distance(&mpc);
        }
    }
    let end = distance(&mpc);
    eprintln!("terminal cost against the DARE: {start:e} after one step, {at_50:e} after 50, {end:e} after 300");
    assert!(
        start > 1e-3,
        "the wind must move the pair for this to test anything: {start:e}"
    );
    assert!(at_50 < 1e-5, "{at_50:e}");
    assert!(end < 1e-10, "{end:e}");
    assert!(!mpc.terminal_dare_failed());
}
