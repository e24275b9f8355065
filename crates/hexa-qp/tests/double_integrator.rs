//! A double integrator as an optimal-control QP against a closed form, through every backend.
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

/// The QP in stage form: x_0 folded into b_0; bounds ±1e3 on every input, `a_0 ≥ a0_min`
/// on the first.
fn qp(n: usize, h: f64, rho: f64, p0: f64, v0: f64, a0_min: f64) -> OcpQp<NX, NU> {
    let pattern = OcpPattern {
        horizon: n,
        a: vec![(0, 0), (0, 1), (1, 0), (1, 1)],
        b: vec![(0, 0), (1, 0)],
        q: vec![],
        r: vec![(0, 0)],
        s: vec![],
        bounded_states: vec![],
        rate: false,
        soft_states: vec![],
    };
    let mut qp = OcpQp::<NX, NU>::new(pattern).unwrap();
    for (k, st) in qp.inputs.iter_mut().enumerate() {
        st.a = nalgebra::Matrix2::new(1.0, h, 0.0, 1.0);
        st.b = nalgebra::Vector2::new(h * h / 2.0, h);
        st.r[(0, 0)] = 1.0;
        st.u_lo[0] = if k == 0 { a0_min } else { -1e3 };
        st.u_hi[0] = 1e3;
    }
    // b_0 = A x_0.
    qp.inputs[0].c = nalgebra::Vector2::new(p0 + h * v0, v0);
    let n = qp.horizon();
    qp.state_mut(n).q = nalgebra::Matrix2::identity() * rho;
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
fn backends(qp: &OcpQp<NX, NU>) -> Vec<(Box<dyn OcpBackend<NX, NU>>, f64)> {
    let riccati = || RiccatiBackend::<NX, NU>::new(qp, &settings()).unwrap();
    let clarabel = Flattened::new(qp, |flat| ClarabelBackend::new(flat, &settings())).unwrap();
    let v: Vec<(Box<dyn OcpBackend<NX, NU>>, f64)> = vec![
        (Box::new(clarabel), 1e-6),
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
        let osqp = Flattened::new(qp, |flat| OsqpBackend::new(flat, &s)).unwrap();
        v.push((Box::new(osqp), 1e-4));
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
        for (mut be, tol) in backends(&problem) {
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
    for (mut be, tol) in backends(&problem) {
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
