//! A double integrator in the MPC's QP layout against a closed form, through every backend.
//!
//! `p̈ = a`, ZOH at h: `A = [[1, h], [0, 1]]`, `B = [h²/2, h]`. Cost `½ Σ a_k²` plus a
//! terminal `½ ρ |x_N|²`, no stage cost on the state, input bounds far away. Writing the
//! final state as `x_N = Aᴺ x_0 + W a` with `W = [A^{N−1}B … B]`, the optimum is
//! `a = −Wᵀ (ρ⁻¹ I + W Wᵀ)⁻¹ Aᴺ x_0`, where `A^m B = [h²(m + ½), h]` and
//! `W Wᵀ = [[h⁴ S₂, h³ S₁], [h³ S₁, N h²]]`, `S₁ = N²/2`, `S₂ = N (4N² − 1)/12`: all
//! written out below, none of it from the code under test.
//!
//! A second case bounds the first input from below a little above its unconstrained
//! optimum: a convex problem whose unconstrained optimum violates its only binding bound
//! has that bound active, so the first input must be exactly `a_min` there.

use hexa_qp::*;

const NX: usize = 2;
const NU: usize = 1;

fn closed_form(n: usize, h: f64, rho: f64, p0: f64, v0: f64) -> Vec<f64> {
    let nf = n as f64;
    let (s1, s2) = (nf * nf / 2.0, nf * (4.0 * nf * nf - 1.0) / 12.0);
    // M = ρ⁻¹ I + W Wᵀ, inverted by hand.
    let (m11, m12, m22) = (
        1.0 / rho + h.powi(4) * s2,
        h.powi(3) * s1,
        1.0 / rho + nf * h * h,
    );
    let det = m11 * m22 - m12 * m12;
    let (i11, i12, i22) = (m22 / det, -m12 / det, m11 / det);
    let (f1, f2) = (p0 + nf * h * v0, v0); // Aᴺ x_0
    let (g1, g2) = (i11 * f1 + i12 * f2, i12 * f1 + i22 * f2);
    (0..n)
        .map(|k| {
            let m = (n - 1 - k) as f64;
            -(h * h * (m + 0.5) * g1 + h * g2)
        })
        .collect()
}

/// The QP in the MPC's layout: z = [a_0, x_1, a_1, …, x_N], x_0 folded into b_0; bounds
/// ±1e3 on every input, `a_0 ≥ a0_min` on the first.
fn qp(n: usize, h: f64, rho: f64, p0: f64, v0: f64, a0_min: f64) -> Qp {
    let ns = NX + NU;
    let u = |k: usize| k * ns;
    let x = |k: usize| (k - 1) * ns + NU;
    let mut qp = Qp::new(n * ns, n * NX, n);
    let (a, b) = ([[1.0, h], [0.0, 1.0]], [h * h / 2.0, h]);
    for k in 0..n {
        for i in 0..NX {
            qp.a.push(k * NX + i, x(k + 1) + i);
            qp.a_val.push(1.0);
            if k > 0 {
                for j in 0..NX {
                    qp.a.push(k * NX + i, x(k) + j);
                    qp.a_val.push(-a[i][j]);
                }
            }
            qp.a.push(k * NX + i, u(k));
            qp.a_val.push(-b[i]);
        }
        qp.p.push(u(k), u(k));
        qp.p_val.push(1.0);
        qp.c.push(k, u(k));
        qp.c_val.push(1.0);
        qp.lo[k] = if k == 0 { a0_min } else { -1e3 };
        qp.hi[k] = 1e3;
    }
    // b_0 = A x_0.
    qp.b[0] = p0 + h * v0;
    qp.b[1] = v0;
    for i in 0..NX {
        qp.p.push(x(n) + i, x(n) + i);
        qp.p_val.push(rho);
    }
    qp
}

fn settings() -> QpSettings {
    QpSettings {
        eps_abs: 1e-10,
        eps_rel: 1e-10,
        max_iter: 200,
        polish: true,
    }
}

/// Every backend, with the relative accuracy its answers are held to.
fn backends(qp: &Qp, n: usize) -> Vec<(Box<dyn QpBackend>, f64)> {
    let layout = OcpLayout { horizon: n };
    let riccati = || RiccatiBackend::<NX, NU>::new(qp, layout, &settings()).unwrap();
    let v: Vec<(Box<dyn QpBackend>, f64)> = vec![
        (
            Box::new(ClarabelBackend::new(qp, &settings()).unwrap()),
            1e-6,
        ),
        (Box::new(riccati()), 1e-6),
        (Box::new(riccati().with_guess_attempts(0)), 1e-6),
    ];
    // OSQP (first order) at 1e-6 with polishing on the active set it identifies.
    #[cfg(feature = "osqp")]
    let v = {
        let mut v = v;
        let s = QpSettings {
            eps_abs: 1e-6,
            eps_rel: 1e-6,
            max_iter: 100_000,
            polish: true,
        };
        v.push((Box::new(OsqpBackend::new(qp, &s).unwrap()), 1e-4));
        v
    };
    v
}

#[test]
fn double_integrator_matches_the_closed_form() {
    for (n, h, rho) in [
        (1, 0.1, 10.0),
        (5, 0.05, 100.0),
        (20, 0.02, 1e3),
        (60, 0.02, 1e4),
    ] {
        let (p0, v0) = (1.0, -0.5);
        let exact = closed_form(n, h, rho, p0, v0);
        let problem = qp(n, h, rho, p0, v0, -1e3);
        for (mut be, tol) in backends(&problem, n) {
            let name = be.name();
            let res = be.solve();
            assert_eq!(res.status, QpStatus::Solved, "{name} N = {n}");
            let scale = exact.iter().fold(1.0f64, |m, v| m.max(v.abs()));
            for k in 0..n {
                let got = res.x[k * (NX + NU)];
                assert!(
                    (got - exact[k]).abs() < tol * scale,
                    "{name} N = {n}, a_{k}: {got} vs {}",
                    exact[k]
                );
            }
        }
    }
}

#[test]
fn double_integrator_with_an_active_bound_sits_on_it() {
    let (n, h, rho, p0, v0) = (20, 0.02, 1e3, 1.0, -0.5);
    let exact = closed_form(n, h, rho, p0, v0);
    let a_min = exact[0] + 0.1 * exact[0].abs();
    let problem = qp(n, h, rho, p0, v0, a_min);
    for (mut be, tol) in backends(&problem, n) {
        let name = be.name();
        let res = be.solve();
        assert_eq!(res.status, QpStatus::Solved, "{name}");
        let a0 = res.x[0];
        assert!(
            (a0 - a_min).abs() < tol * a_min.abs(),
            "{name}: a_0 = {a0} vs {a_min}"
        );
        // Its multiplier pushes up (the lower side active): y_in = λ_up − λ_lo < 0.
        assert!(res.y_in[0] < 0.0, "{name}: y_in[0] = {}", res.y_in[0]);
        // The others re-plan around it: the same final-state trade-off with a_0 given,
        // i.e. the closed form on the remaining N − 1 stages from x_1 = A x_0 + B a_min.
        let (p1, v1) = (p0 + h * v0 + h * h / 2.0 * a_min, v0 + h * a_min);
        let rest = closed_form(n - 1, h, rho, p1, v1);
        for k in 1..n {
            let got = res.x[k * (NX + NU)];
            assert!(
                (got - rest[k - 1]).abs() < tol * a_min.abs(),
                "{name} a_{k}: {got} vs {}",
                rest[k - 1]
            );
        }
    }
}
