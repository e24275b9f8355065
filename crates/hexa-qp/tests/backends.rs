//! Every backend on the same random QPs, each answer checked against KKT residuals
//! computed from the data alone; the backends agree; update-in-place equals a fresh
//! solver.

use hexa_qp::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// A random strictly convex QP with equalities, a box on every variable (one of them of
/// zero width, like a failed rotor), and one-sided general rows.
fn random_qp(r: &mut ChaCha8Rng, n: usize) -> Qp {
    let m_eq = 3;
    let m_gen = 4;
    let mut qp = Qp::new(n, m_eq, n + m_gen);
    // P = LᵀL + I, upper triangle.
    let l: Vec<Vec<f64>> = (0..n)
        .map(|_| (0..n).map(|_| r.random_range(-1.0..1.0)).collect())
        .collect();
    for c in 0..n {
        for rr in 0..=c {
            let v: f64 =
                (0..n).map(|k| l[k][rr] * l[k][c]).sum::<f64>() + if rr == c { 1.0 } else { 0.0 };
            qp.p.push(rr, c);
            qp.p_val.push(v);
        }
    }
    for q in qp.q.iter_mut() {
        *q = r.random_range(-5.0..5.0);
    }
    for i in 0..m_eq {
        for j in 0..n {
            qp.a.push(i, j);
            qp.a_val.push(r.random_range(-1.0..1.0));
        }
        qp.b[i] = r.random_range(-0.5..0.5);
    }
    for j in 0..n {
        qp.c.push(j, j);
        qp.c_val.push(1.0);
        qp.lo[j] = -1.0;
        qp.hi[j] = 1.0;
    }
    qp.lo[n - 1] = 0.2;
    qp.hi[n - 1] = 0.2;
    for i in 0..m_gen {
        for j in 0..n {
            qp.c.push(n + i, j);
            qp.c_val.push(r.random_range(-1.0..1.0));
        }
        if i % 2 == 0 {
            qp.hi[n + i] = 0.3;
        } else {
            qp.lo[n + i] = -0.3;
        }
    }
    qp
}

fn backends(qp: &Qp) -> Vec<(Box<dyn QpBackend>, f64)> {
    let s = QpSettings::default();
    #[allow(unused_mut)]
    let mut v: Vec<(Box<dyn QpBackend>, f64)> =
        vec![(Box::new(ClarabelBackend::new(qp, &s).unwrap()), 1e-6)];
    #[cfg(feature = "osqp")]
    v.push((
        Box::new(OsqpBackend::new(qp, &QpSettings::first_order_accurate()).unwrap()),
        1e-5,
    ));
    v
}

#[test]
fn backends_satisfy_kkt_and_agree() {
    let mut r = ChaCha8Rng::seed_from_u64(7);
    for case in 0..20 {
        let qp = random_qp(&mut r, 12);
        let mut answers: Vec<Vec<f64>> = Vec::new();
        for (mut b, tol) in backends(&qp) {
            let res = b.solve();
            assert_eq!(res.status, QpStatus::Solved, "case {case} {}", b.name());
            let k = kkt_residuals(&qp, res.x, res.y_eq, res.y_in);
            assert!(k.max() < tol, "case {case} {}: {k:?}", b.name());
            assert!(
                (qp.objective(res.x) - res.objective).abs() < 1e-6 * (1.0 + res.objective.abs())
            );
            answers.push(res.x.to_vec());
        }
        // With one backend built in, the KKT residuals above are the independent check;
        // with OSQP (the `osqp` feature, run by .ci/run) the two answers must also agree.
        #[cfg(feature = "osqp")]
        {
            assert!(answers.len() >= 2, "only {} backends", answers.len());
            for a in &answers[1..] {
                let d = a
                    .iter()
                    .zip(&answers[0])
                    .map(|(x, y)| (x - y).abs())
                    .fold(0.0, f64::max);
                assert!(d < 1e-5, "case {case}: backends differ by {d}");
            }
        }
    }
}

#[test]
fn update_in_place_equals_a_fresh_solver() {
    let mut r = ChaCha8Rng::seed_from_u64(11);
    let first = random_qp(&mut r, 10);
    let mut solvers = backends(&first);
    for case in 0..10 {
        // Same structure, new values.
        let mut next = random_qp(&mut r, 10);
        next.hi[3] = 0.5 + case as f64 * 0.01;
        for (b, tol) in solvers.iter_mut() {
            b.update(&next).unwrap();
            let updated = b.solve().x.to_vec();
            let mut fresh: Box<dyn QpBackend> = match b.name() {
                "clarabel" => {
                    Box::new(ClarabelBackend::new(&next, &QpSettings::default()).unwrap())
                }
                #[cfg(feature = "osqp")]
                _ => {
                    Box::new(OsqpBackend::new(&next, &QpSettings::first_order_accurate()).unwrap())
                }
                #[cfg(not(feature = "osqp"))]
                _ => unreachable!(),
            };
            let f = fresh.solve();
            let d = updated
                .iter()
                .zip(f.x)
                .map(|(x, y)| (x - y).abs())
                .fold(0.0, f64::max);
            assert!(
                d < 10.0 * *tol,
                "case {case} {}: in-place and fresh differ by {d}",
                b.name()
            );
        }
    }
}

#[test]
fn misuse_is_an_error_not_a_panic() {
    let mut r = ChaCha8Rng::seed_from_u64(3);
    let qp = random_qp(&mut r, 6);
    let mut bad = qp.clone();
    bad.p.push(3, 1); // lower triangle
    bad.p_val.push(0.0);
    assert!(matches!(
        ClarabelBackend::new(&bad, &QpSettings::default()),
        Err(QpError::Structure { .. })
    ));
    let mut b = ClarabelBackend::new(&qp, &QpSettings::default()).unwrap();
    let mut changed = qp.clone();
    changed.hi[0] = f64::INFINITY; // a side that existed at set-up must stay finite
    assert!(matches!(b.update(&changed), Err(QpError::Update { .. })));
    let mut shorter = qp.clone();
    shorter.p_val.pop();
    shorter.p.rows.pop();
    shorter.p.cols.pop();
    assert!(b.update(&shorter).is_err());
}

#[test]
fn infeasible_problems_report_a_status() {
    // x0 >= 1 and x0 <= 0: no point satisfies both.
    let mut qp = Qp::new(2, 0, 2);
    for j in 0..2 {
        qp.p.push(j, j);
        qp.p_val.push(1.0);
    }
    qp.c.push(0, 0);
    qp.c.push(1, 0);
    qp.c_val.extend([1.0, 1.0]);
    qp.lo[0] = 1.0;
    qp.hi[0] = 2.0;
    qp.hi[1] = 0.0;
    for (mut b, _) in backends(&qp) {
        let name = b.name();
        let res = b.solve();
        assert_eq!(res.status, QpStatus::PrimalInfeasible, "{name}");
    }
}

/// A solve cut short by its iteration limit says so, whatever status its last iterate
/// earned (Clarabel and OSQP report a stop at `max_iter` within their reduced
/// tolerances as almost solved); a solve that converges does not.
#[test]
fn a_stop_at_the_iteration_limit_is_reported() {
    let mut r = ChaCha8Rng::seed_from_u64(11);
    let qp = random_qp(&mut r, 12);
    let limited = |max_iter: u32, s: QpSettings| QpSettings { max_iter, ..s };
    #[allow(unused_mut)]
    let mut short: Vec<(Box<dyn QpBackend>, u32)> = vec![(
        Box::new(ClarabelBackend::new(&qp, &limited(2, QpSettings::default())).unwrap()),
        2,
    )];
    #[cfg(feature = "osqp")]
    short.push((
        Box::new(OsqpBackend::new(&qp, &limited(3, QpSettings::first_order_accurate())).unwrap()),
        3,
    ));
    for (mut b, limit) in short {
        let name = b.name();
        let res = b.solve();
        assert_ne!(res.status, QpStatus::Solved, "{name}");
        assert_eq!(res.iterations, limit, "{name}");
        assert!(res.limit_reached, "{name}: {:?}", res.status);
    }
    for (mut b, _) in backends(&qp) {
        let name = b.name();
        let res = b.solve();
        assert_eq!(res.status, QpStatus::Solved, "{name}");
        assert!(!res.limit_reached, "{name}");
    }
}
