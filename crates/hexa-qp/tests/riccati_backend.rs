//! The Riccati interior-point backend on random optimal-control problems: against
//! Clarabel (tight tolerance) and against KKT residuals computed from the data alone.
//! The KKT bounds are about ten times the worst residual measured in each test (at the
//! solvers' tolerance of 1e-10): 3.2e-11 plain, 3.5e-11 from warm starts, 8.4e-10 with
//! rate bounds, 2.0e-9 with cross costs, 2.9e-9 through the real-time split, 4.5e-9 for
//! the interior point alone from a warm start.

use hexa_qp::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const NX: usize = 3;
const NU: usize = 2;

/// A random OCP: dynamics near the identity, diagonal stage costs, a dense terminal cost,
/// linear terms everywhere, input boxes (one input fixed in one stage), and an upper
/// bound on state component 0.
fn ocp(r: &mut ChaCha8Rng, n: usize, fix: bool) -> OcpQp<NX, NU> {
    let all = |rows: usize, cols: usize| -> Vec<(usize, usize)> {
        (0..cols)
            .flat_map(|c| (0..rows).map(move |i| (i, c)))
            .collect()
    };
    let pattern = OcpPattern {
        horizon: n,
        a: all(NX, NX),
        b: all(NX, NU),
        q: (0..NX).map(|i| (i, i)).collect(),
        r: (0..NU).map(|i| (i, i)).collect(),
        s: vec![],
        bounded_states: vec![0],
        rate: false,
        soft_states: vec![],
    };
    let mut qp = OcpQp::<NX, NU>::new(pattern).unwrap();
    // Drawn in the order of the flat layout's rows and columns, as this test always has.
    for k in 0..n {
        for i in 0..NX {
            let st = &mut qp.inputs[k];
            if k > 0 {
                for j in 0..NX {
                    st.a[(i, j)] = (if i == j { 1.0 } else { 0.0 }) + r.random_range(-0.3..0.3);
                }
            }
            for j in 0..NU {
                st.b[(i, j)] = r.random_range(-1.0..1.0);
            }
            st.c[i] = r.random_range(-1.0..1.0);
        }
        for i in 0..NU {
            qp.inputs[k].r[(i, i)] = r.random_range(0.01..1.0);
        }
        if k + 1 < n {
            for i in 0..NX {
                qp.state_mut(k + 1).q[(i, i)] = r.random_range(0.0..10.0);
            }
        }
    }
    // Dense terminal block LᵀL + I.
    let mut l = nalgebra::SMatrix::<f64, NX, NX>::zeros();
    for i in 0..NX {
        for j in 0..NX {
            l[(i, j)] = r.random_range(-1.0..1.0);
        }
    }
    qp.state_mut(n).q = l.transpose() * l + nalgebra::SMatrix::identity();
    for k in 0..n {
        qp.inputs[k].rv = nalgebra::SVector::from_fn(|_, _| r.random_range(-1.0..1.0));
        qp.state_mut(k + 1).qv = nalgebra::SVector::from_fn(|_, _| r.random_range(-1.0..1.0));
    }
    for (k, st) in qp.inputs.iter_mut().enumerate() {
        st.u_lo = nalgebra::SVector::repeat(-0.4);
        st.u_hi = nalgebra::SVector::repeat(0.5);
        if fix && k == 1 {
            st.u_lo[0] = 0.2;
            st.u_hi[0] = 0.2;
        }
    }
    for k in 1..=n {
        qp.state_mut(k).bounds[0].hi = 0.5; // x_k[0] ≤ 0.5, lower side absent
    }
    qp
}

fn tight() -> QpSettings {
    QpSettings {
        eps_abs: 1e-10,
        eps_rel: 1e-10,
        max_iter: 100,
        polish: false,
    }
}

#[test]
fn riccati_matches_clarabel_and_satisfies_kkt() {
    let mut r = ChaCha8Rng::seed_from_u64(99);
    let mut worst: f64 = 0.0;
    let mut infeasible = 0;
    for case in 0..30 {
        let n = [1, 2, 5, 10, 20][case % 5];
        let ocp = ocp(&mut r, n, case % 2 == 0);
        let qp = ocp.flatten();
        let mut ric = RiccatiBackend::<NX, NU>::new(&ocp, &tight()).unwrap();
        let mut cl = ClarabelBackend::new(&qp, &tight()).unwrap();
        let cstatus = cl.solve().status;
        let res = ric.solve();
        if !cstatus.is_usable() {
            // Random bounds can be unreachable: then neither may claim a solution.
            assert!(
                !res.status.is_usable(),
                "case {case}: Clarabel {cstatus:?}, riccati {:?}",
                res.status
            );
            infeasible += 1;
            continue;
        }
        assert_eq!(
            res.status,
            QpStatus::Solved,
            "case {case} (N = {n}) after {} iterations",
            res.iterations
        );
        let kkt = kkt_residuals(&qp, res.x, res.y_eq, res.y_in);
        assert!(kkt.max() < 5e-10, "case {case}: {kkt:?}");
        let xr = res.x.to_vec();
        let obj = res.objective;
        let mut cl = ClarabelBackend::new(&qp, &tight()).unwrap();
        let cres = cl.solve();
        assert!(cres.status.is_usable());
        for (a, b) in xr.iter().zip(cres.x) {
            worst = worst.max((a - b).abs() / (1.0 + b.abs()));
        }
        assert!(
            (obj - cres.objective).abs() <= 1e-8 * (1.0 + obj.abs()),
            "case {case}: objective {obj} vs {}",
            cres.objective
        );
    }
    assert!(
        worst < 1e-6,
        "worst relative difference from Clarabel {worst:e}"
    );
    assert!(
        infeasible < 10,
        "{infeasible} of 30 random problems infeasible: the test would test little"
    );
    eprintln!("worst relative difference {worst:e}; {infeasible} infeasible cases");
}

/// The exact active-set step against the interior point alone: warm-started at the
/// answer it must settle in one recursion where the active set is one of input bounds;
/// from a wrong or no warm start it may take a few guesses or hand over; whenever it
/// claims the answer, the answer is the interior point's and passes KKT.
#[test]
fn active_set_step_agrees_with_interior_point() {
    let mut r = ChaCha8Rng::seed_from_u64(17);
    let (mut by_guess, mut first_time, mut feasible) = (0, 0, 0);
    let mut worst: f64 = 0.0;
    for case in 0..40 {
        let n = [1, 3, 8, 20][case % 4];
        let ocp = ocp(&mut r, n, case % 3 == 0);
        let qp = ocp.flatten();
        let mut ipm = RiccatiBackend::<NX, NU>::new(&ocp, &tight())
            .unwrap()
            .with_guess_attempts(0);
        let reference = ipm.solve();
        if reference.status != QpStatus::Solved {
            continue;
        }
        feasible += 1;
        let z_ipm = reference.x.to_vec();
        let obj_ipm = reference.objective;
        let wrong: Vec<f64> = z_ipm
            .iter()
            .map(|v| v + r.random_range(-0.3..0.3))
            .collect();
        for (warm, exact_start) in [(Some(&z_ipm), true), (Some(&wrong), false), (None, false)] {
            let mut fast = RiccatiBackend::<NX, NU>::new(&ocp, &tight()).unwrap();
            if let Some(z) = warm {
                fast.warm_start(z);
            }
            let res = fast.solve();
            assert_eq!(res.status, QpStatus::Solved, "case {case}");
            let kkt = kkt_residuals(&qp, res.x, res.y_eq, res.y_in);
            assert!(kkt.max() < 5e-10, "case {case}: {kkt:?}");
            for (a, b) in res.x.iter().zip(&z_ipm) {
                worst = worst.max((a - b).abs() / (1.0 + b.abs()));
            }
            assert!((res.objective - obj_ipm).abs() <= 1e-8 * (1.0 + obj_ipm.abs()));
            let iterations = res.iterations;
            if fast.solved_by_active_set() {
                by_guess += 1;
                first_time += usize::from(exact_start && iterations == 1);
            }
        }
    }
    assert!(feasible >= 30, "only {feasible} feasible cases");
    // Warm-started at the answer, the guess is right unless a state bound is active.
    assert!(
        first_time * 2 >= feasible,
        "the exact warm start settled only {first_time} of {feasible} in one recursion"
    );
    assert!(worst < 1e-6, "worst relative difference {worst:e}");
    eprintln!(
        "{by_guess} of {} solves by the active-set step ({first_time} of {feasible} at once \
         from the answer); worst difference {worst:e}",
        3 * feasible
    );
}

/// The interior point warm-started near its answer (the answer moved by up to 1e-3, as a
/// shifted plan is near the next one) takes fewer iterations than from a cold start, and
/// ends at the same answer.
#[test]
fn a_warm_start_shortens_the_interior_point() {
    let mut r = ChaCha8Rng::seed_from_u64(23);
    let (mut cold_total, mut warm_total, mut feasible) = (0, 0, 0);
    let (mut worst_kkt, mut worst): (f64, f64) = (0.0, 0.0);
    for case in 0..40 {
        let n = [3, 8, 20][case % 3];
        let ocp = ocp(&mut r, n, case % 2 == 0);
        let qp = ocp.flatten();
        let ipm = || {
            RiccatiBackend::<NX, NU>::new(&ocp, &tight())
                .unwrap()
                .with_guess_attempts(0)
        };
        let mut cold = ipm();
        let reference = cold.solve();
        if reference.status != QpStatus::Solved {
            continue;
        }
        feasible += 1;
        cold_total += reference.iterations;
        let z = reference.x.to_vec();
        let near: Vec<f64> = z.iter().map(|v| v + r.random_range(-1e-3..1e-3)).collect();
        let mut warm = ipm();
        warm.warm_start(&near);
        let res = warm.solve();
        assert_eq!(res.status, QpStatus::Solved, "case {case}");
        let kkt = kkt_residuals(&qp, res.x, res.y_eq, res.y_in);
        worst_kkt = worst_kkt.max(kkt.max());
        worst = worst.max(rel_diff(res.x, &z));
        warm_total += res.iterations;
    }
    assert!(feasible >= 30, "only {feasible} feasible cases");
    eprintln!(
        "{feasible} problems: {cold_total} iterations cold, {warm_total} warm; worst KKT \
         residual {worst_kkt:e}, worst difference from the cold answer {worst:e}"
    );
    assert!(worst_kkt < 5e-8, "worst KKT residual {worst_kkt:e}");
    assert!(worst < 1e-6, "worst difference {worst:e}");
    assert!(
        warm_total < cold_total,
        "{warm_total} warm against {cold_total} cold"
    );
}

/// A Riccati answer against Clarabel's (`cz`, `cobj`) on the flat problem `qp`: its KKT
/// residual from the data below `kkt_bound` and the objectives within 1e-8 relative;
/// the answers' largest relative difference.
fn agrees(qp: &Qp, res: &QpResult<'_>, cz: &[f64], cobj: f64, kkt_bound: f64, case: usize) -> f64 {
    let kkt = kkt_residuals(qp, res.x, res.y_eq, res.y_in);
    assert!(kkt.max() < kkt_bound, "case {case}: {kkt:?}");
    assert!(
        (res.objective - cobj).abs() <= 1e-8 * (1.0 + cobj.abs()),
        "case {case}: objective {} vs {cobj}",
        res.objective
    );
    rel_diff(res.x, cz)
}

/// The same problem with rate rows |u_k,i − u_{k−1},i| ≤ d (k ≥ 1; the first row absent),
/// rows coupling consecutive stages.
fn with_rate_bounds(base: &OcpQp<NX, NU>, d: f64) -> OcpQp<NX, NU> {
    let mut pattern = base.pattern().clone();
    pattern.rate = true;
    let mut out = base.with_pattern(pattern).unwrap();
    for st in &mut out.inputs[1..] {
        st.du_lo = nalgebra::SVector::repeat(-d);
        st.du_hi = nalgebra::SVector::repeat(d);
    }
    out
}

/// Rate bounds through the augmented backend (state x̃ = [x; u_prev]) against Clarabel and
/// KKT residuals; the plain backend refuses them with the reason.
#[test]
fn rate_bounds_through_the_augmented_state() {
    let mut r = ChaCha8Rng::seed_from_u64(23);
    let (mut solved, mut active) = (0, 0);
    let mut worst: f64 = 0.0;
    for case in 0..24 {
        let n = [2, 5, 12][case % 3];
        let base = ocp(&mut r, n, case % 2 == 0);
        let ocp = with_rate_bounds(&base, [0.05, 0.2, 1.0][case % 3]);
        let qp = ocp.flatten();
        assert!(matches!(
            RiccatiBackend::<NX, NU>::new(&ocp, &tight()),
            Err(QpError::Unsupported { what, .. }) if what.contains("rate bound")
        ));
        let mut cl = ClarabelBackend::new(&qp, &tight()).unwrap();
        let cres = cl.solve();
        let (cz, cobj, cstatus) = (cres.x.to_vec(), cres.objective, cres.status);
        let mut ric = RiccatiBackend::<NX, NU, { NX + NU }>::new(&ocp, &tight()).unwrap();
        let res = ric.solve();
        if !cstatus.is_usable() {
            assert!(
                !res.status.is_usable(),
                "case {case}: Clarabel {cstatus:?}, riccati {:?}",
                res.status
            );
            continue;
        }
        assert_eq!(res.status, QpStatus::Solved, "case {case} (N = {n})");
        worst = worst.max(agrees(&qp, &res, &cz, cobj, 1e-8, case));
        // Some rate bound active: the case tests the coupling, not just its presence.
        let rate_rows = ocp.row_offsets().1..qp.c.nrows;
        active += usize::from(res.y_in[rate_rows].iter().any(|y| y.abs() > 1e-6));
        solved += 1;
    }
    assert!(solved >= 16, "only {solved} feasible cases");
    assert!(
        active * 2 >= solved,
        "rate bounds active in only {active} of {solved}"
    );
    assert!(
        worst < 1e-6,
        "worst relative difference from Clarabel {worst:e}"
    );
    eprintln!("{solved} solved, rate bounds active in {active}; worst difference {worst:e}");
}

/// Rate rows held by the active-set step: warm-started at the answer of a problem whose
/// active set has rate rows and no state bound, the guess (rate rows included: by their
/// input, or by the input before where a bound holds theirs) settles most at once, and
/// every answer is Clarabel's with multipliers that pass KKT from the data. Measured: 14
/// of 18 at once, several of them with rate rows held by the input before; the others
/// guess rows the answer only touches (within 1e-6 of a bound, multiplier of the wrong
/// sign) and take more attempts or the interior point. When only input bounds could be
/// guessed, none of these settled in the active-set step.
#[test]
fn rate_rows_are_held_by_the_active_set_step() {
    let mut r = ChaCha8Rng::seed_from_u64(29);
    let (mut cases, mut at_once) = (0, 0);
    let mut worst: f64 = 0.0;
    for case in 0..60 {
        let n = [3, 8, 20][case % 3];
        // No input fixed by the QP: a rate row on a fixed input bounds the input before
        // it, which the guess does not hold (the interior point's; after a rotor
        // failure the failed rotor's rate rows are inactive, its thrust 0 at every stage).
        let base = ocp(&mut r, n, false);
        let ocp = with_rate_bounds(&base, [0.05, 0.2][case % 2]);
        let qp = ocp.flatten();
        let mut cl = ClarabelBackend::new(&qp, &tight()).unwrap();
        let cres = cl.solve();
        if cres.status != QpStatus::Solved {
            continue;
        }
        let (cz, cobj) = (cres.x.to_vec(), cres.objective);
        let (state_rows, rate_rows) = (
            ocp.row_offsets().0..ocp.row_offsets().1,
            ocp.row_offsets().1..qp.c.nrows,
        );
        let rate_active = cres.y_in[rate_rows].iter().any(|y| y.abs() > 1e-6);
        let state_active = cres.y_in[state_rows].iter().any(|y| y.abs() > 1e-9);
        if !rate_active || state_active {
            continue;
        }
        cases += 1;
        let mut ric = RiccatiBackend::<NX, NU, { NX + NU }>::new(&ocp, &tight()).unwrap();
        ric.warm_start(&cz);
        let res = ric.solve();
        assert_eq!(res.status, QpStatus::Solved, "case {case}");
        worst = worst.max(agrees(&qp, &res, &cz, cobj, 1e-9, case));
        let one = res.iterations == 1;
        at_once += usize::from(ric.solved_by_active_set() && one);
    }
    assert!(
        cases >= 10,
        "only {cases} cases with rate rows and no state bound active"
    );
    assert!(
        3 * at_once >= 2 * cases,
        "the guess settled {at_once} of {cases} at once"
    );
    assert!(
        worst < 1e-6,
        "worst relative difference from Clarabel {worst:e}"
    );
    eprintln!("{cases} cases with active rate rows, {at_once} settled at once; worst {worst:e}");
}

#[test]
fn infeasible_bounds_are_not_reported_solved() {
    let mut r = ChaCha8Rng::seed_from_u64(5);
    let mut qp = ocp(&mut r, 4, false);
    // Input bounds that cannot hold: lo > hi.
    qp.inputs[0].u_lo[0] = 1.0;
    qp.inputs[0].u_hi[0] = 0.5;
    let mut ric = RiccatiBackend::<NX, NU>::new(&qp, &tight()).unwrap();
    let res = ric.solve();
    assert!(!res.status.is_usable(), "{:?}", res.status);
}

#[test]
fn problems_of_another_shape_are_refused() {
    let mut r = ChaCha8Rng::seed_from_u64(6);
    let qp = ocp(&mut r, 3, false);
    let mut ric = RiccatiBackend::<NX, NU>::new(&qp, &tight()).unwrap();
    // Updates must keep the structure set up.
    let longer = ocp(&mut r, 4, false);
    assert!(matches!(ric.update(&longer), Err(QpError::Update { .. })));
    let mut flat = Flattened::new(&qp, |f| ClarabelBackend::new(f, &tight())).unwrap();
    assert!(matches!(flat.update(&longer), Err(QpError::Update { .. })));
    // Only NX and NX + NU are state sizes the recursion knows.
    assert!(matches!(
        RiccatiBackend::<NX, NU, 4>::new(&qp, &tight()),
        Err(QpError::Unsupported { .. })
    ));
    // A pattern naming entries outside the matrices is refused when the problem is built.
    let mut bad = qp.pattern().clone();
    bad.a.push((NX, 0));
    assert!(matches!(
        OcpQp::<NX, NU>::new(bad),
        Err(QpError::Structure { .. })
    ));
}

/// The flat form reports the same objective as the stage form it came from, and
/// rewriting its values in place gives the same problem as flattening afresh.
#[test]
fn flattening_in_place_equals_flattening_afresh() {
    let mut r = ChaCha8Rng::seed_from_u64(8);
    let a = with_rate_bounds(&ocp(&mut r, 5, true), 0.3);
    let b = with_rate_bounds(&ocp(&mut r, 5, false), 0.1);
    let mut flat = a.flatten();
    b.write_values(&mut flat);
    assert_eq!(flat, b.flatten());
}

/// Cross costs u_kᵀ S_k x_k: the same random problems with a dense S_k and Q_k raised by
/// Sᵀ R⁻¹ S (so that each stage Hessian stays positive semidefinite), through the
/// Riccati recursion against Clarabel on the flat form and KKT residuals from the data.
#[test]
fn cross_costs_through_the_recursion() {
    let mut r = ChaCha8Rng::seed_from_u64(31);
    let (mut solved, mut worst): (usize, f64) = (0, 0.0);
    let mut at_once = 0;
    for case in 0..20 {
        let n = [2, 5, 12, 20][case % 4];
        let base = ocp(&mut r, n, case % 2 == 0);
        let mut pattern = base.pattern().clone();
        pattern.s = (0..NX).flat_map(|j| (0..NU).map(move |i| (i, j))).collect();
        pattern.q = (0..NX).flat_map(|j| (0..=j).map(move |i| (i, j))).collect();
        let mut qp = base.with_pattern(pattern).unwrap();
        for k in 1..n {
            let st = &mut qp.inputs[k];
            st.s = nalgebra::SMatrix::from_fn(|_, _| r.random_range(-0.5..0.5));
            let convex = st.s.transpose() * st.r.try_inverse().unwrap() * st.s;
            qp.state_mut(k).q += convex;
        }
        let flat = qp.flatten();
        let mut cl = ClarabelBackend::new(&flat, &tight()).unwrap();
        let cres = cl.solve();
        let (cz, cobj, cstatus) = (cres.x.to_vec(), cres.objective, cres.status);
        let mut ric = RiccatiBackend::<NX, NU>::new(&qp, &tight()).unwrap();
        let res = ric.solve();
        if !cstatus.is_usable() {
            assert!(!res.status.is_usable(), "case {case}");
            continue;
        }
        assert!(res.status.is_usable(), "case {case}: {:?}", res.status);
        let kkt = kkt_residuals(&flat, res.x, res.y_eq, res.y_in);
        assert!(kkt.max() < 2e-8, "case {case}: {kkt:?}");
        for (a, b) in res.x.iter().zip(&cz) {
            worst = worst.max((a - b).abs() / (1.0 + b.abs()));
        }
        assert!(
            (res.objective - cobj).abs() <= 1e-8 * (1.0 + cobj.abs()),
            "case {case}: {} vs {cobj}",
            res.objective
        );
        // The objective the backend reports is the flat problem's at its answer.
        assert!((flat.objective(res.x) - res.objective).abs() <= 1e-9 * (1.0 + cobj.abs()));
        solved += 1;
        // Warm-started at the answer, the exact active-set step settles it in one
        // recursion whenever only input bounds are active: its single Newton step (the
        // multipliers' recursion with the S_k terms included) must be exact.
        let mut warm = RiccatiBackend::<NX, NU>::new(&qp, &tight()).unwrap();
        warm.warm_start(&cz);
        let (wstatus, witerations) = {
            let w = warm.solve();
            (w.status, w.iterations)
        };
        assert!(wstatus.is_usable(), "case {case}: warm {wstatus:?}");
        if warm.solved_by_active_set() && witerations == 1 {
            at_once += 1;
        }
    }
    assert!(solved >= 14, "only {solved} feasible cases");
    assert!(
        at_once * 3 >= solved,
        "the active-set step settled only {at_once} of {solved} at once"
    );
    assert!(
        worst < 1e-6,
        "worst relative difference from Clarabel {worst:e}"
    );
    eprintln!("{solved} solved with cross costs ({at_once} at once from the answer); worst difference {worst:e}");
}

/// A warm start that sits on a bound the optimum does not touch: the active-set step
/// guesses that bound active, must find its multiplier of the wrong sign and drop it, so
/// the answer is still the optimum (not the constrained point the guess would give).
#[test]
fn a_wrongly_guessed_bound_is_dropped() {
    let mut r = ChaCha8Rng::seed_from_u64(41);
    let (mut tried, mut settled) = (0, 0);
    for case in 0..40 {
        let n = [3, 8, 20][case % 3];
        let qp = ocp(&mut r, n, false);
        let mut ipm = RiccatiBackend::<NX, NU>::new(&qp, &tight())
            .unwrap()
            .with_guess_attempts(0);
        let best = ipm.solve();
        if best.status != QpStatus::Solved {
            continue;
        }
        let (z, obj) = (best.x.to_vec(), best.objective);
        // The first input comfortably inside its bounds at the optimum, moved onto its upper
        // bound in the warm start.
        let Some(k) = (0..n).find(|&k| (qp.inputs[k].u_hi[0] - z[k * (NX + NU)]) > 0.1) else {
            continue;
        };
        let mut warm = z.clone();
        warm[k * (NX + NU)] = qp.inputs[k].u_hi[0];
        let mut fast = RiccatiBackend::<NX, NU>::new(&qp, &tight()).unwrap();
        fast.warm_start(&warm);
        let res = fast.solve();
        assert_eq!(res.status, QpStatus::Solved, "case {case}");
        assert!(
            (res.objective - obj).abs() <= 1e-8 * (1.0 + obj.abs()),
            "case {case}: {} against the optimum {obj}",
            res.objective
        );
        let dz = (res.x[k * (NX + NU)] - z[k * (NX + NU)]).abs();
        assert!(dz < 1e-6, "case {case}: u_{k} moved {dz} from the optimum");
        tried += 1;
        settled += usize::from(fast.solved_by_active_set());
    }
    assert!(tried >= 20, "only {tried} cases");
    // The point of the test: the active-set step itself settles some of them (after
    // dropping the wrong guess), rather than always handing over to the interior point.
    assert!(
        settled >= 5,
        "the active-set step settled only {settled} of {tried}"
    );
    eprintln!("{tried} wrong warm starts, {settled} settled by the active-set step");
}

/// The real-time split: `prepare` on a problem with a provisional b_0, then `feedback`
/// with another b_0, must give the answer of a fresh solve of the problem with that b_0
/// (Clarabel, tight), whether the prepared active-set guess holds (small changes of b_0:
/// the correction from the kept factorisation) or not (large ones: the whole solve
/// again); with rate rows too (the augmented backend), and through `Flattened`.
#[test]
fn prepare_then_feedback_equals_a_fresh_solve() {
    let mut r = ChaCha8Rng::seed_from_u64(2027);
    let (mut held, mut missed, mut cases, mut exact_apart) = (0, 0, 0, 0);
    let mut worst: f64 = 0.0;
    for case in 0..48 {
        let n = [1, 4, 10, 20][case % 4];
        let base = ocp(&mut r, n, case % 3 == 0);
        let base = if case % 2 == 1 {
            with_rate_bounds(&base, 0.3)
        } else {
            base
        };
        let mut moved = base.clone();
        let size = [0.0, 1e-4, 1e-2, 1.0][(case / 4) % 4];
        for i in 0..NX {
            moved.inputs[0].c[i] += size * r.random_range(-1.0..1.0);
        }
        let flat = moved.flatten();
        let mut cl = ClarabelBackend::new(&flat, &tight()).unwrap();
        let fresh = cl.solve();
        if fresh.status != QpStatus::Solved {
            continue;
        }
        cases += 1;
        let (z_ref, obj_ref) = (fresh.x.to_vec(), fresh.objective);
        // Warm start: the base problem's answer (as the shifted plan would be).
        let mut one_shot = RiccatiBackend::<NX, NU, { NX + NU }>::new(&base, &tight()).unwrap();
        let warm = one_shot.solve().x.to_vec();
        let mut backends: Vec<Box<dyn OcpBackend<NX, NU>>> = vec![Box::new(
            Flattened::new(&base, |q| ClarabelBackend::new(q, &tight())).unwrap(),
        )];
        if base.pattern().rate {
            backends.push(Box::new(
                RiccatiBackend::<NX, NU, { NX + NU }>::new(&base, &tight()).unwrap(),
            ));
        } else {
            backends.push(Box::new(
                RiccatiBackend::<NX, NU>::new(&base, &tight()).unwrap(),
            ));
        }
        for b in &mut backends {
            let name = b.name();
            // What the one-call path says of the moved problem, from the same warm start.
            b.update(&moved).unwrap();
            b.warm_start(&warm);
            let one_call = b.solve().status;
            assert!(one_call.is_usable(), "case {case}, {}: {one_call:?}", name);
            b.warm_start(&warm);
            b.prepare(&base).unwrap();
            let res = b.feedback(&moved.inputs[0].c).unwrap();
            // The split may settle on the prepared guess where the one call needed the
            // interior point (whose answer at 1e-10 can be AlmostSolved), never worse.
            assert!(
                res.status == one_call || res.status == QpStatus::Solved,
                "case {case}, {}: {:?}, one call {one_call:?}",
                name,
                res.status
            );
            let kkt = kkt_residuals(&flat, res.x, res.y_eq, res.y_in);
            assert!(kkt.max() < 3e-8, "case {case}, {}: {kkt:?}", name);
            if res.status != QpStatus::Solved {
                continue; // reduced accuracy: the KKT bound above is what it promises
            }
            let mut diff: f64 = 0.0;
            for (a, c) in res.x.iter().zip(&z_ref) {
                diff = diff.max((a - c).abs() / (1.0 + c.abs()));
            }
            let obj = res.objective;
            assert!(
                (obj - obj_ref).abs() <= 1e-8 * (1.0 + obj_ref.abs()),
                "case {case}, {}: objective {obj} vs {obj_ref}",
                name
            );
            // An exact answer (the active-set step's, KKT at round-off) may sit further
            // from Clarabel's than Clarabel's own accuracy where an active row's
            // multiplier is near zero; it is then the better answer: no higher objective.
            if diff > 1e-6 && kkt.max() <= 1e-12 && obj <= obj_ref + 1e-12 * (1.0 + obj_ref.abs()) {
                exact_apart += 1;
            } else {
                worst = worst.max(diff);
            }
            match b.take_report() {
                Some(hexa_qp::BackendReport::Riccati(r)) => match r.prepared_held {
                    Some(true) => held += 1,
                    Some(false) => missed += 1,
                    None => panic!("case {case}: the Riccati backend's feedback left no verdict"),
                },
                _ => assert_eq!(name, "clarabel"),
            }
        }
    }
    assert!(cases >= 30, "only {cases} feasible cases");
    // Both paths of the feedback must have been exercised for the test to mean anything.
    assert!(held >= 8 && missed >= 3, "held {held}, missed {missed}");
    assert!(
        worst < 1e-6,
        "worst relative difference from Clarabel {worst:e}"
    );
    assert!(
        exact_apart <= 2,
        "{exact_apart} exact answers away from Clarabel's"
    );
    eprintln!(
        "{held} feedbacks on the prepared guess, {missed} re-solved; worst {worst:e}; \
         {exact_apart} exact answers further from Clarabel's"
    );
}

/// Guesses the preparation lost are not made again: the interior point runs in the
/// preparation, on the provisional b_0, and its answer is polished there (the active set
/// it identifies settled exactly); the feedback corrects that for the measured b_0 as it
/// does a held guess, and solves afresh only if the correction breaks the active set.
/// Either way the answer is Clarabel's for the measured b_0; moves of b_0 up to 1e-4
/// keep the polished active set (the correction is exact while it holds), or the
/// polish or its correction is wrong.
#[test]
fn guesses_lost_before_the_measurement_go_to_the_interior_point_before_it() {
    let mut r = ChaCha8Rng::seed_from_u64(31);
    let (mut lost, mut corrected, mut resolved) = (0, 0, 0);
    for case in 0..48 {
        let n = [4, 10, 20][case % 3];
        let qp = ocp(&mut r, n, case % 2 == 0);
        let size = [0.0, 1e-6, 1e-4, 1e-1][(case / 3) % 4];
        let mut measured = qp.clone();
        for i in 0..NX {
            measured.inputs[0].c[i] += size * r.random_range(-1.0..1.0);
        }
        let mut cl = ClarabelBackend::new(&measured.flatten(), &tight()).unwrap();
        let fresh = cl.solve();
        if fresh.status != QpStatus::Solved {
            continue;
        }
        let z_ref = fresh.x.to_vec();
        // One guess and no warm start: the guess holds no bound, and loses wherever the
        // problem's answer sits on one.
        let mut b = RiccatiBackend::<NX, NU>::new(&qp, &tight())
            .unwrap()
            .with_guess_attempts(1);
        b.take_report();
        b.prepare(&qp).unwrap();
        let res = b.feedback(&measured.inputs[0].c).unwrap();
        assert_eq!(res.status, QpStatus::Solved, "case {case}");
        let diff = res
            .x
            .iter()
            .zip(&z_ref)
            .fold(0.0f64, |m, (a, c)| m.max((a - c).abs() / (1.0 + c.abs())));
        // Clarabel's and the interior point's answers at their tolerance of 1e-10.
        assert!(diff < 1e-6, "case {case}: {diff:e} from Clarabel");
        let Some(BackendReport::Riccati(report)) = b.take_report() else {
            panic!("case {case}: no Riccati report");
        };
        if report.path != Some(SolvePath::InteriorPoint) {
            assert_eq!(report.guesses, 1, "case {case}");
            continue; // the guess held
        }
        lost += 1;
        match report.prepared_held {
            // The lost guess and the polish's one or two.
            Some(true) => {
                corrected += 1;
                assert!((2..=3).contains(&report.guesses), "case {case}: {report:?}");
                assert!(b.solved_by_active_set(), "case {case}: not exact");
            }
            Some(false) => resolved += 1,
            None => panic!("case {case}: no verdict on the prepared answer"),
        }
        if size <= 1e-4 {
            assert_eq!(
                report.prepared_held,
                Some(true),
                "case {case}: a move of {size:e} lost the polished active set"
            );
        }
    }
    assert!(lost >= 16, "only {lost} steps lost their guess");
    assert!(
        corrected >= 12 && resolved >= 1,
        "{corrected} polished answers corrected, {resolved} re-solved"
    );
    eprintln!("{lost} lost guesses: {corrected} polished answers corrected, {resolved} re-solved");
}

/// `base` with its state bound two-sided, |x_k[0]| ≤ `bound`.
fn two_sided(base: &OcpQp<NX, NU>, bound: f64) -> OcpQp<NX, NU> {
    let mut out = base.clone();
    for k in 1..=out.horizon() {
        let b = &mut out.state_mut(k).bounds[0];
        (b.lo, b.hi) = (-bound, bound);
    }
    out
}

/// `hard` with its state bound soft, both sides priced `linear σ + ½ quadratic σ²`.
fn softened(hard: &OcpQp<NX, NU>, linear: f64, quadratic: f64) -> OcpQp<NX, NU> {
    let mut pattern = hard.pattern().clone();
    pattern.soft_states = pattern.bounded_states.clone();
    let mut out = hard.with_pattern(pattern).unwrap();
    for k in 1..=out.horizon() {
        let b = &mut out.state_mut(k).bounds[0];
        (b.slack_linear, b.slack_quadratic) = (linear, quadratic);
    }
    out
}

/// A solve of `ocp` by Clarabel and by the Riccati backend (rate rows: the augmented
/// one), both at 1e-10: (Clarabel's answer and objective, the Riccati answer, objective
/// and flat KKT residual), or `None` if Clarabel finds no solution (then the Riccati
/// backend must not claim one either).
fn both(ocp: &OcpQp<NX, NU>) -> Option<(Vec<f64>, f64, Vec<f64>, f64, f64)> {
    let qp = ocp.flatten();
    let mut cl = ClarabelBackend::new(&qp, &tight()).unwrap();
    let cres = cl.solve();
    let (cz, cobj, cstatus) = (cres.x.to_vec(), cres.objective, cres.status);
    let (status, z, obj, kkt) = if ocp.pattern().rate {
        let mut ric = RiccatiBackend::<NX, NU, { NX + NU }>::new(ocp, &tight()).unwrap();
        let res = ric.solve();
        let kkt = kkt_residuals(&qp, res.x, res.y_eq, res.y_in).max();
        (res.status, res.x.to_vec(), res.objective, kkt)
    } else {
        let mut ric = RiccatiBackend::<NX, NU>::new(ocp, &tight()).unwrap();
        let res = ric.solve();
        let kkt = kkt_residuals(&qp, res.x, res.y_eq, res.y_in).max();
        (res.status, res.x.to_vec(), res.objective, kkt)
    };
    if !cstatus.is_usable() {
        assert!(
            !status.is_usable(),
            "Clarabel {cstatus:?}, riccati {status:?}"
        );
        return None;
    }
    assert!(status.is_usable(), "{status:?}");
    Some((cz, cobj, z, obj, kkt))
}

/// Clarabel's answer of `ocp` (tight) and the largest multiplier of its state bounds
/// (‖λ*‖_∞), or `None` if it is not solved (`fully`) or not usable.
fn state_bound_multiplier(ocp: &OcpQp<NX, NU>, fully: bool) -> Option<(Vec<f64>, f64)> {
    let qp = ocp.flatten();
    let mut cl = ClarabelBackend::new(&qp, &tight()).unwrap();
    let res = cl.solve();
    if !res.status.is_usable() || (fully && res.status != QpStatus::Solved) {
        return None;
    }
    let (state_row, rate_row) = ocp.row_offsets();
    let lambda = res.y_in[state_row..rate_row]
        .iter()
        .fold(0.0, |m: f64, y| m.max(y.abs()));
    Some((res.x.to_vec(), lambda))
}

/// Largest relative difference of two answers.
fn rel_diff(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(a, b)| (a - b).abs() / (1.0 + b.abs()))
        .fold(0.0, f64::max)
}

/// The exact-penalty bound, on random problems whose hard state bound is feasible and
/// active: with ρ₁ 10 % above the largest multiplier of the hard bounds (‖λ*‖_∞) the soft
/// problem's answer is the hard one and every slack is zero; with ρ₁ at half of it some
/// slack is positive and the answer differs (the bound is tight, so the test can fail).
/// On both, the Riccati backend agrees with Clarabel (answer 1e-6 relative, objective
/// 1e-8; measured 4.9e-9) and satisfies the flat problem's KKT conditions (measured worst
/// 5.7e-10; bound 2e-9). With and without rate rows.
#[test]
fn soft_bounds_are_exact_above_the_largest_multiplier() {
    let mut r = ChaCha8Rng::seed_from_u64(31);
    let (mut cases, mut worst, mut worst_kkt): (usize, f64, f64) = (0, 0.0, 0.0);
    for case in 0..80 {
        let n = [2, 5, 10, 20][case % 4];
        let mut hard = two_sided(&ocp(&mut r, n, case % 3 == 0), 0.3);
        if case % 2 == 1 {
            hard = with_rate_bounds(&hard, 0.3);
        }
        let Some((z_hard, lambda)) = state_bound_multiplier(&hard, false) else {
            continue;
        };
        if lambda < 1e-3 {
            continue; // the state bound inactive: nothing to test
        }
        cases += 1;
        let nz = z_hard.len();
        for (factor, exact) in [(1.1, true), (0.5, false)] {
            let soft = softened(&hard, factor * lambda, 1e-3);
            let (cz, cobj, z, obj, kkt) = both(&soft).expect("a soft problem is feasible");
            worst = worst.max(rel_diff(&z, &cz));
            worst_kkt = worst_kkt.max(kkt);
            assert!(kkt < 2e-9, "case {case}: KKT residual {kkt:e}");
            assert!(
                (obj - cobj).abs() <= 1e-8 * (1.0 + cobj.abs()),
                "case {case}: objective {obj} vs {cobj}"
            );
            let slack = z[nz..].iter().fold(0.0, |m: f64, s| m.max(*s));
            if exact {
                assert!(slack < 1e-8, "case {case}: slack {slack:e} above the bound");
                let d = rel_diff(&z[..nz], &z_hard);
                assert!(d < 1e-6, "case {case}: soft differs from hard by {d:e}");
            } else {
                assert!(
                    slack > 1e-6,
                    "case {case}: no slack below the bound ({slack:e})"
                );
            }
        }
    }
    assert!(cases >= 12, "only {cases} cases with an active state bound");
    assert!(worst < 1e-6, "worst difference from Clarabel {worst:e}");
    eprintln!("{cases} cases; worst difference {worst:e}, worst KKT {worst_kkt:e}");
}

/// State rows held by the active-set step through their Schur complement: warm-started
/// at Clarabel's answer of a problem whose two-sided state bound is active (hard, or soft
/// with ρ₁ at half the largest multiplier, so that the answer buys violation: rows held
/// over their bound, their slack priced), the guess settles most of them, and every
/// answer is Clarabel's with a KKT residual from the data at round-off and its slacks.
/// Measured: all 18 cases, hard and soft, settled by the guess (asked: 9 in 10). When
/// state rows were not guessed, none of these were.
#[test]
fn state_rows_are_held_by_the_active_set_step() {
    let mut r = ChaCha8Rng::seed_from_u64(41);
    let (mut cases, mut by_guess_hard, mut by_guess_soft) = (0, 0, 0);
    let mut worst: f64 = 0.0;
    for case in 0..60 {
        let n = [3, 8, 20][case % 3];
        let hard = two_sided(&ocp(&mut r, n, false), 0.3);
        let Some((_, lambda)) = state_bound_multiplier(&hard, true) else {
            continue;
        };
        if lambda < 1e-3 {
            continue; // the state bound inactive: nothing to test
        }
        cases += 1;
        for (ocp, soft) in [
            (hard.clone(), false),
            (softened(&hard, 0.5 * lambda, 1.0), true),
        ] {
            let flat = ocp.flatten();
            let mut cl = ClarabelBackend::new(&flat, &tight()).unwrap();
            let cres = cl.solve();
            assert_eq!(cres.status, QpStatus::Solved, "case {case}");
            let (cz, cobj) = (cres.x.to_vec(), cres.objective);
            let mut ric = RiccatiBackend::<NX, NU>::new(&ocp, &tight()).unwrap();
            ric.warm_start(&cz);
            let res = ric.solve();
            assert_eq!(res.status, QpStatus::Solved, "case {case}");
            let kkt = kkt_residuals(&flat, res.x, res.y_eq, res.y_in);
            worst = worst.max(rel_diff(res.x, &cz));
            assert!(
                (res.objective - cobj).abs() <= 1e-8 * (1.0 + cobj.abs()),
                "case {case} (soft {soft})"
            );
            let guess = ric.solved_by_active_set();
            if guess {
                assert!(kkt.max() < 1e-9, "case {case} (soft {soft}): {kkt:?}");
            }
            if soft {
                by_guess_soft += usize::from(guess);
            } else {
                by_guess_hard += usize::from(guess);
            }
        }
    }
    assert!(cases >= 15, "only {cases} cases with an active state bound");
    assert!(
        10 * by_guess_hard >= 9 * cases && 10 * by_guess_soft >= 9 * cases,
        "settled by the guess: {by_guess_hard} hard, {by_guess_soft} soft of {cases}"
    );
    assert!(worst < 1e-6, "worst difference from Clarabel {worst:e}");
    eprintln!(
        "{cases} cases; by the guess {by_guess_hard} hard, {by_guess_soft} soft; worst {worst:e}"
    );
}

/// A state bound no input can meet (|x_k[0]| ≤ 0.01 with the dynamics' offsets of up to
/// 1): infeasible hard, solved soft by both backends alike, with positive slacks that
/// are the violations.
#[test]
fn soft_bounds_make_an_unreachable_bound_feasible() {
    let mut r = ChaCha8Rng::seed_from_u64(37);
    let mut infeasible_hard = 0;
    for case in 0..12 {
        let n = [3, 10, 20][case % 3];
        let hard = two_sided(&ocp(&mut r, n, false), 0.01);
        let hard = if case % 2 == 1 {
            with_rate_bounds(&hard, 0.05)
        } else {
            hard
        };
        infeasible_hard += usize::from(both(&hard).is_none());
        let soft = softened(&hard, 10.0, 1.0);
        let (cz, cobj, z, obj, kkt) = both(&soft).expect("a soft problem is feasible");
        // Unscaled residuals of answers the backend judges relative to the data (ρ₁ = 10
        // and the multipliers it balances): without rate rows, worst 4.4e-9 (others
        // below 4e-12); with them one case of six ends "almost solved" (its input dual
        // residual stalls just above 1e-10 relative, as barrier weights reach 1e17) at
        // 3.4e-8, the others below 7e-12.
        let bound = if hard.pattern().rate { 2e-7 } else { 2e-8 };
        assert!(kkt < bound, "case {case}: KKT residual {kkt:e}");
        assert!(rel_diff(&z, &cz) < 1e-6, "case {case}");
        assert!(
            (obj - cobj).abs() <= 1e-8 * (1.0 + cobj.abs()),
            "case {case}"
        );
        // Each slack is the violation of its side: x + σ_lo − σ_hi within the bound.
        let nz = OcpQp::<NX, NU>::STAGE * n;
        let mut violated = 0;
        for k in 1..=n {
            let i = soft.soft_index(k, 0).unwrap();
            let (lo, hi) = (soft.slack_col(i, false), soft.slack_col(i, true));
            let x = z[OcpQp::<NX, NU>::x_col(k)];
            assert!(z[lo] >= -1e-9 && z[hi] >= -1e-9);
            assert!(
                (x + z[lo] - z[hi]).abs() <= 0.01 + 1e-8,
                "case {case} stage {k}"
            );
            assert!(z[lo].min(z[hi]) < 1e-8, "case {case}: both sides slack");
            violated += usize::from(x.abs() > 0.01 + 1e-6);
        }
        assert!(violated > 0 && z.len() == nz + 2 * n, "case {case}");
    }
    assert!(
        infeasible_hard >= 6,
        "only {infeasible_hard} of 12 infeasible hard"
    );
}

/// Bad slack prices are refused at update with the row named.
#[test]
fn negative_or_missing_slack_prices_are_refused() {
    let mut r = ChaCha8Rng::seed_from_u64(41);
    let hard = two_sided(&ocp(&mut r, 3, false), 0.3);
    for (l1, l2) in [
        (-1.0, 0.0),
        (0.0, 0.0),
        (f64::NAN, 1.0),
        (1.0, f64::INFINITY),
    ] {
        let soft = softened(&hard, l1, l2);
        let err = RiccatiBackend::<NX, NU>::new(&soft, &tight()).err();
        assert!(
            matches!(&err, Some(QpError::Update { what, .. }) if what.contains("slack prices")),
            "({l1}, {l2}): {err:?}"
        );
    }
}

/// OSQP (polished, 1e-9) on the soft problems of the two tests above, through the flat
/// form's slack variables: the answer Clarabel gives, within 1e-6 relative (measured
/// 2.0e-8).
#[cfg(feature = "osqp")]
#[test]
fn osqp_solves_soft_bounds_through_the_flat_form() {
    let mut r = ChaCha8Rng::seed_from_u64(43);
    let mut worst: f64 = 0.0;
    for case in 0..12 {
        let n = [3, 10, 20][case % 3];
        let mut hard = two_sided(&ocp(&mut r, n, false), [0.01, 0.3][case % 2]);
        if case % 4 >= 2 {
            hard = with_rate_bounds(&hard, 0.2);
        }
        let soft = softened(&hard, 10.0, 1.0);
        let qp = soft.flatten();
        let mut cl = ClarabelBackend::new(&qp, &tight()).unwrap();
        let cz = cl.solve().x.to_vec();
        let mut os = OsqpBackend::new(&qp, &QpSettings::first_order_accurate()).unwrap();
        let res = os.solve();
        assert!(res.status.is_usable(), "case {case}: {:?}", res.status);
        worst = worst.max(rel_diff(res.x, &cz));
    }
    assert!(worst < 1e-6, "OSQP differs from Clarabel by {worst:e}");
    eprintln!("OSQP on soft bounds: worst difference from Clarabel {worst:e}");
}

/// `OcpQp::sides_on` against the flat form's rows: at random problems' answers (with
/// rate rows, many sides held) and at points moved off them, each row's value from the
/// flat matrix `C z` and its sides `lo`, `hi` say which side it holds, and the two agree
/// on every row (the slack rows excepted: they are not the bounds' rows).
#[test]
fn the_sides_a_point_holds_are_those_of_the_flat_rows() {
    let mut r = ChaCha8Rng::seed_from_u64(41);
    let tol = 1e-6;
    let (mut held, mut compared) = (0, 0);
    for case in 0..12 {
        let n = [2, 5, 12][case % 3];
        let ocp = with_rate_bounds(&ocp(&mut r, n, case % 2 == 0), [0.05, 0.2, 1.0][case % 3]);
        let flat = ocp.flatten();
        let mut cl = ClarabelBackend::new(&flat, &tight()).unwrap();
        let answer = cl.solve().x.to_vec();
        // The answer, and the answer moved by up to 1e-3: sides held and sides left.
        let moved: Vec<f64> = answer
            .iter()
            .map(|v| v + r.random_range(-1e-3..1e-3))
            .collect();
        for z in [&answer, &moved] {
            let mut cz = vec![0.0; flat.lo.len()];
            for ((&row, &col), v) in flat.c.rows.iter().zip(&flat.c.cols).zip(&flat.c_val) {
                cz[row] += v * z[col];
            }
            let mut sides = Vec::new();
            ocp.sides_on(z, tol, &mut sides);
            assert_eq!(sides.len(), ocp.slack_row(), "case {case}");
            for (row, &side) in sides.iter().enumerate() {
                let (lo, hi) = (flat.lo[row], flat.hi[row]);
                let want = if hi.is_finite() && cz[row] >= hi - tol * (1.0 + hi.abs()) {
                    1
                } else if lo.is_finite() && cz[row] <= lo + tol * (1.0 + lo.abs()) {
                    -1
                } else {
                    0
                };
                assert_eq!(side, want, "case {case}, row {row}: C z = {}", cz[row]);
                held += usize::from(side != 0);
                compared += 1;
            }
        }
    }
    assert!(
        held * 10 > compared,
        "{held} of {compared} rows held: too few to test"
    );
}
