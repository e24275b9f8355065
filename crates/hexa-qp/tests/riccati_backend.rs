//! The Riccati interior-point backend on random optimal-control problems: against
//! Clarabel (tight tolerance) and against KKT residuals computed from the data alone.

use hexa_qp::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const NX: usize = 3;
const NU: usize = 2;

/// An OCP in the MPC's layout: z = [u_0, x_1, …, u_{N−1}, x_N], random dynamics, diagonal
/// stage costs, a dense terminal cost, input boxes (one input fixed in one stage), and a
/// box on state component 0.
fn ocp(r: &mut ChaCha8Rng, n: usize, fix: bool) -> Qp {
    let ns = NX + NU;
    let u = |k: usize| k * ns;
    let x = |k: usize| (k - 1) * ns + NU;
    let m_in = n * NU + n;
    let mut qp = Qp::new(n * ns, n * NX, m_in);
    for k in 0..n {
        for i in 0..NX {
            qp.a.push(k * NX + i, x(k + 1) + i);
            qp.a_val.push(1.0);
            if k > 0 {
                for j in 0..NX {
                    qp.a.push(k * NX + i, x(k) + j);
                    qp.a_val
                        .push(-(if i == j { 1.0 } else { 0.0 } + r.random_range(-0.3..0.3)));
                }
            }
            for j in 0..NU {
                qp.a.push(k * NX + i, u(k) + j);
                qp.a_val.push(-r.random_range(-1.0..1.0));
            }
            qp.b[k * NX + i] = r.random_range(-1.0..1.0);
        }
        for i in 0..NU {
            qp.p.push(u(k) + i, u(k) + i);
            qp.p_val.push(r.random_range(0.01..1.0));
        }
        if k + 1 < n {
            for i in 0..NX {
                qp.p.push(x(k + 1) + i, x(k + 1) + i);
                qp.p_val.push(r.random_range(0.0..10.0));
            }
        }
    }
    // Dense terminal block LᵀL + I.
    let l: Vec<Vec<f64>> = (0..NX)
        .map(|_| (0..NX).map(|_| r.random_range(-1.0..1.0)).collect())
        .collect();
    for c in 0..NX {
        for rr in 0..=c {
            let v: f64 =
                (0..NX).map(|k| l[k][rr] * l[k][c]).sum::<f64>() + if rr == c { 1.0 } else { 0.0 };
            qp.p.push(x(n) + rr, x(n) + c);
            qp.p_val.push(v);
        }
    }
    for v in qp.q.iter_mut() {
        *v = r.random_range(-1.0..1.0);
    }
    let mut row = 0;
    for k in 0..n {
        for i in 0..NU {
            qp.c.push(row, u(k) + i);
            qp.c_val.push(1.0);
            qp.lo[row] = -0.4;
            qp.hi[row] = 0.5;
            if fix && k == 1 && i == 0 {
                qp.lo[row] = 0.2;
                qp.hi[row] = 0.2;
            }
            row += 1;
        }
    }
    for k in 1..=n {
        qp.c.push(row, x(k));
        qp.c_val.push(2.0);
        qp.hi[row] = 1.0; // 2 x ≤ 1, lower side absent
        row += 1;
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
        let qp = ocp(&mut r, n, case % 2 == 0);
        let mut ric =
            RiccatiBackend::<NX, NU>::new(&qp, OcpLayout { horizon: n }, &tight()).unwrap();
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
        assert!(kkt.max() < 1e-7, "case {case}: {kkt:?}");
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
        let qp = ocp(&mut r, n, case % 3 == 0);
        let layout = OcpLayout { horizon: n };
        let mut ipm = RiccatiBackend::<NX, NU>::new(&qp, layout, &tight())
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
            let mut fast = RiccatiBackend::<NX, NU>::new(&qp, layout, &tight()).unwrap();
            if let Some(z) = warm {
                fast.warm_start(z);
            }
            let res = fast.solve();
            assert_eq!(res.status, QpStatus::Solved, "case {case}");
            let kkt = kkt_residuals(&qp, res.x, res.y_eq, res.y_in);
            assert!(kkt.max() < 1e-7, "case {case}: {kkt:?}");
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

/// Appends rate bounds |u_k,i − u_{k−1},i| ≤ d (k ≥ 1), rows coupling consecutive stages.
fn with_rate_bounds(qp: &Qp, n: usize, d: f64) -> Qp {
    let ns = NX + NU;
    let extra = (n - 1) * NU;
    let mut out = qp.clone();
    out.c.nrows += extra;
    let mut row = qp.c.nrows;
    for k in 1..n {
        for i in 0..NU {
            out.c.push(row, k * ns + i);
            out.c_val.push(1.0);
            out.c.push(row, (k - 1) * ns + i);
            out.c_val.push(-1.0);
            out.lo.push(-d);
            out.hi.push(d);
            row += 1;
        }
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
        let qp = with_rate_bounds(&base, n, [0.05, 0.2, 1.0][case % 3]);
        let layout = OcpLayout { horizon: n };
        assert!(matches!(
            RiccatiBackend::<NX, NU>::new(&qp, layout, &tight()),
            Err(QpError::Unsupported { what, .. }) if what.contains("rate bound")
        ));
        let mut cl = ClarabelBackend::new(&qp, &tight()).unwrap();
        let cres = cl.solve();
        let (cz, cobj, cstatus) = (cres.x.to_vec(), cres.objective, cres.status);
        let mut ric = RiccatiBackend::<NX, NU, { NX + NU }>::new(&qp, layout, &tight()).unwrap();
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
        let kkt = kkt_residuals(&qp, res.x, res.y_eq, res.y_in);
        assert!(kkt.max() < 1e-7, "case {case}: {kkt:?}");
        for (a, b) in res.x.iter().zip(&cz) {
            worst = worst.max((a - b).abs() / (1.0 + b.abs()));
        }
        assert!(
            (res.objective - cobj).abs() <= 1e-8 * (1.0 + cobj.abs()),
            "case {case}"
        );
        // Some rate bound active: the case tests the coupling, not just its presence.
        let rate_rows = base.c.nrows..qp.c.nrows;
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

#[test]
fn infeasible_bounds_are_not_reported_solved() {
    let mut r = ChaCha8Rng::seed_from_u64(5);
    let mut qp = ocp(&mut r, 4, false);
    // Input bounds that cannot hold: lo > hi.
    qp.lo[0] = 1.0;
    qp.hi[0] = 0.5;
    let mut ric = RiccatiBackend::<NX, NU>::new(&qp, OcpLayout { horizon: 4 }, &tight()).unwrap();
    let res = ric.solve();
    assert!(!res.status.is_usable(), "{:?}", res.status);
}

#[test]
fn problems_of_another_shape_are_refused() {
    let mut r = ChaCha8Rng::seed_from_u64(6);
    let qp = ocp(&mut r, 3, false);
    assert!(RiccatiBackend::<NX, NU>::new(&qp, OcpLayout { horizon: 4 }, &tight()).is_err());
    let mut two = qp.clone();
    // A row coupling two inputs (like a slew bound).
    two.c.push(0, 1);
    two.c_val.push(-1.0);
    assert!(matches!(
        RiccatiBackend::<NX, NU>::new(&two, OcpLayout { horizon: 3 }, &tight()),
        Err(QpError::Unsupported { .. })
    ));
}
