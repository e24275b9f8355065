//! The model against independent references: closed-form hover and free fall, docs/model.md's
//! moment formulas, central finite differences, fine integration, convergence orders.

use hexa_model::layout::*;
use hexa_model::*;
use nalgebra::{Vector3, Vector4};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn rng() -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(20261213)
}

fn uniform(r: &mut ChaCha8Rng, lo: f64, hi: f64) -> f64 {
    r.random_range(lo..hi)
}

/// A random point of the kind the cross-check uses: attitudes up to ±1.2 rad, moving,
/// rotating, thrusts within limits, wind, force and moment.
fn random_point<const N: usize>(
    r: &mut ChaCha8Rng,
    m: &Model<N>,
) -> (State, Thrusts<N>, Disturbance) {
    let mut x = State::zeros();
    for i in 0..3 {
        x[X + i] = uniform(r, -10.0, 10.0);
        x[U + i] = uniform(r, -5.0, 5.0);
        x[PHI + i] = uniform(r, -1.2, 1.2);
        x[P + i] = uniform(r, -3.0, 3.0);
    }
    let tmax = m.vehicle.params.t_max;
    let t = Thrusts::<N>::from_fn(|_, _| uniform(r, 0.0, tmax));
    let d = Disturbance {
        wind_e: Vector3::from_fn(|_, _| uniform(r, -6.0, 6.0)),
        force_b: Vector3::from_fn(|_, _| uniform(r, -2.0, 2.0)),
        moment_b: Vector3::from_fn(|_, _| uniform(r, -0.2, 0.2)),
    };
    (x, t, d)
}

fn quad_drag_model() -> Model {
    let mut p = VehicleParams::default();
    p.drag_area = [0.05, 0.07, 0.12];
    Model::new(Vehicle::new(p).unwrap())
}

#[test]
fn derived_constants_match_model_md() {
    let v = Vehicle::default();
    assert!((v.k_thrust - 3.0116e-5).abs() < 1e-9);
    assert!((v.k_torque - 3.2130e-7).abs() < 1e-11);
    assert!((v.k_torque / v.k_thrust - 0.0106687).abs() < 1e-7);
    assert!((v.hover_thrusts()[0] - 6.5373).abs() < 1e-4);
    let omega = v.speed_from_thrust(v.hover_thrusts()[0]);
    assert!((omega - 465.91).abs() < 0.01, "{omega}");
    assert!((omega * 60.0 / (2.0 * std::f64::consts::PI) - 4449.1).abs() < 0.1);
    assert!((v.thrust_from_speed(omega) - v.hover_thrusts()[0]).abs() < 1e-12);
}

#[test]
fn hover_is_an_equilibrium_at_any_yaw() {
    let m = Model::default();
    for k in 0..16 {
        let psi = -3.0 + 0.4 * k as f64;
        let (x, t) = m.hover(Vector3::new(1.0, -2.0, 5.0), psi);
        let f = m.f(&x, &t, &Disturbance::none()).unwrap();
        assert!(f.amax() < 1e-14, "yaw {psi}: {f}");
    }
}

#[test]
fn rotor_table_gives_model_md_moments() {
    let v = Vehicle::default();
    let (l, kqt) = (v.params.l, v.k_torque / v.k_thrust);
    let mut r = rng();
    for _ in 0..200 {
        let t = Thrusts::from_fn(|_, _| uniform(&mut r, 0.0, 13.0));
        let w = v.rotors.wrench(&t);
        let s3 = 3f64.sqrt();
        let expect = Vector4::new(
            t.sum(),
            s3 / 2.0 * l * (t[2] - t[3] - t[4] + t[5]),
            0.5 * l * (2.0 * t[0] - 2.0 * t[1] + t[2] - t[3] + t[4] - t[5]),
            kqt * (t[0] - t[1] - t[2] + t[3] - t[4] + t[5]),
        );
        assert!((w - expect).amax() < 1e-12, "{w} vs {expect}");
        // And the speed form of Mz.
        let om = t.map(|ti| v.speed_from_thrust(ti));
        let sq = |i: usize| om[i] * om[i];
        let mz = v.k_torque * (sq(0) + sq(3) + sq(5) - sq(1) - sq(2) - sq(4));
        assert!((w[3] - mz).abs() < 1e-12);
    }
}

#[test]
fn equations_match_model_md_componentwise() {
    // Written out as docs/model.md prints them, independently of the block form in dynamics.rs.
    let m = Model::default();
    let p = &m.vehicle.params;
    let mut r = rng();
    for _ in 0..50 {
        let (x, t, mut d) = random_point(&mut r, &m);
        d.wind_e = Vector3::zeros();
        let f = m.f(&x, &t, &d).unwrap();
        let (u, v, w) = (x[U], x[V], x[W]);
        let (ph, th) = (x[PHI], x[THETA]);
        let (pp, q, rr) = (x[P], x[Q], x[R]);
        let (jx, jy, jz) = (p.jx, p.jy, p.jz);
        let mm = m.vehicle.rotors.wrench(&t);
        let e = [
            -(p.kt / p.m) * u + p.g * th.sin() - (q * w - rr * v) + d.force_b[0] / p.m,
            -(p.kt / p.m) * v - p.g * ph.sin() * th.cos() - (rr * u - pp * w) + d.force_b[1] / p.m,
            t.sum() / p.m - (p.kt / p.m) * w - p.g * ph.cos() * th.cos() - (pp * v - q * u)
                + d.force_b[2] / p.m,
            (mm[1] - p.kr * pp - q * rr * (jz - jy) + d.moment_b[0]) / jx,
            (mm[2] - p.kr * q - pp * rr * (jx - jz) + d.moment_b[1]) / jy,
            (mm[3] - p.kr * rr - pp * q * (jy - jx) + d.moment_b[2]) / jz,
        ];
        for (k, idx) in [U, V, W, P, Q, R].into_iter().enumerate() {
            assert!(
                (f[idx] - e[k]).abs() < 1e-12,
                "row {idx}: {} vs {}",
                f[idx],
                e[k]
            );
        }
        let tt = th.tan();
        let phid = pp + ph.sin() * tt * q + ph.cos() * tt * rr;
        assert!((f[PHI] - phid).abs() < 1e-12);
    }
}

#[test]
fn free_fall_accelerates_at_minus_g_in_e() {
    let m = Model::default();
    let mut r = rng();
    for _ in 0..20 {
        let mut x = State::zeros();
        for i in 0..3 {
            x[PHI + i] = uniform(&mut r, -1.2, 1.2);
            x[P + i] = uniform(&mut r, -2.0, 2.0);
        }
        let f = m.f(&x, &Thrusts::zeros(), &Disturbance::none()).unwrap();
        // ξ̈ = R (V̇ + Ω × V) and V = 0.
        let rot = dynamics::rotation(&euler(&x));
        let acc = rot * velocity_b(&f);
        assert!(
            (acc - Vector3::new(0.0, 0.0, -m.vehicle.params.g)).amax() < 1e-13,
            "{acc}"
        );
    }
}

fn check_jacobians<const N: usize>(m: &Model<N>, points: usize) {
    let mut r = rng();
    let h = 1e-6;
    let mut worst: f64 = 0.0;
    for _ in 0..points {
        let (x, t, d) = random_point(&mut r, m);
        // (j.f is f from the same evaluation; f itself is checked against CasADi by
        // validation/check_model.py, so no comparison of the two here.)
        let j = m.jacobians(&x, &t, &d).unwrap();
        for c in 0..NX {
            let mut xp = x;
            let mut xm = x;
            xp[c] += h;
            xm[c] -= h;
            let fd = (m.f(&xp, &t, &d).unwrap() - m.f(&xm, &t, &d).unwrap()) / (2.0 * h);
            for row in 0..NX {
                let err = (fd[row] - j.A[(row, c)]).abs() / (1.0 + j.A[(row, c)].abs());
                worst = worst.max(err);
                assert!(
                    err < 1e-6,
                    "A[{row},{c}] = {} vs fd {}",
                    j.A[(row, c)],
                    fd[row]
                );
            }
        }
        for c in 0..N {
            let mut tp = t;
            let mut tm = t;
            tp[c] += h;
            tm[c] -= h;
            let fd = (m.f(&x, &tp, &d).unwrap() - m.f(&x, &tm, &d).unwrap()) / (2.0 * h);
            for row in 0..NX {
                let err = (fd[row] - j.B[(row, c)]).abs() / (1.0 + j.B[(row, c)].abs());
                assert!(
                    err < 1e-6,
                    "B[{row},{c}] = {} vs fd {}",
                    j.B[(row, c)],
                    fd[row]
                );
            }
        }
        for c in 0..3 {
            let mut dp = d;
            let mut dm = d;
            dp.wind_e[c] += h;
            dm.wind_e[c] -= h;
            let fd = (m.f(&x, &t, &dp).unwrap() - m.f(&x, &t, &dm).unwrap()) / (2.0 * h);
            for row in 0..NX {
                assert!((fd[row] - j.Aw[(row, c)]).abs() < 1e-7, "Aw[{row},{c}]");
            }
        }
    }
    assert!(worst > 0.0, "the comparison must have compared something");
}

#[test]
fn analytic_jacobians_match_central_differences() {
    check_jacobians(&Model::default(), 120);
}

#[test]
fn analytic_jacobians_with_quadratic_drag_match_central_differences() {
    check_jacobians(&quad_drag_model(), 100);
}

/// Jx ≠ Jy ≠ Jz: the gyroscopic terms with (Jy − Jx) vanish for the default, symmetric
/// vehicle, so only an asymmetric one checks them (mutation testing found them unchecked).
#[test]
fn analytic_jacobians_of_an_asymmetric_vehicle_match_central_differences() {
    let mut p = VehicleParams::default();
    p.jx *= 0.9;
    p.jy *= 1.2;
    p.drag_area = [0.05, 0.07, 0.12];
    check_jacobians(&Model::new(Vehicle::<NU>::new(p).unwrap()), 60);
}

/// A random rotor table of `n` rows with axes tilted up to `tilt` (x and y parts of an
/// axis whose z part is 1), off-plane hubs and per-rotor coefficients and efficiencies,
/// hubs near radius 0.36 m every 360°/n, spins alternating.
fn tilted_table(r: &mut ChaCha8Rng, n: usize, tilt: f64) -> VehicleParams {
    let rows: Vec<String> = (0..n)
        .map(|i| {
            let a = i as f64 * std::f64::consts::TAU / n as f64 + uniform(r, -0.2, 0.2);
            format!(
                "[[rotors]]\nposition = [{}, {}, {}]\naxis = [{}, {}, 1.0]\nspin = \"{}\"\nk_torque = {}\nefficiency = {}\n",
                0.36 * a.cos(),
                0.36 * a.sin(),
                uniform(r, -0.05, 0.05),
                tilt * uniform(r, -1.0, 1.0),
                tilt * uniform(r, -1.0, 1.0),
                if i % 2 == 0 { "cw" } else { "ccw" },
                uniform(r, 2e-7, 5e-7),
                uniform(r, 0.7, 1.0),
            )
        })
        .collect();
    let mut p: VehicleParams = toml::from_str(&rows.concat()).unwrap();
    p.drag_area = [0.05, 0.07, 0.12];
    p
}

/// Rotors tilted every which way (a random rotor table, off-plane hubs, per-rotor
/// coefficients and efficiencies): B gains lateral-force rows and the moments their
/// lever arms; the analytic A, B, Aw still agree with central differences of f.
#[test]
fn analytic_jacobians_of_a_tilted_rotor_table_match_central_differences() {
    let m = Model::new(Vehicle::<NU>::new(tilted_table(&mut rng(), NU, 0.4)).unwrap());
    assert!(m.vehicle.rotors.lateral());
    assert!(
        m.b().fixed_rows::<2>(U).amax() > 0.01,
        "lateral force rows: {}",
        m.b()
    );
    check_jacobians(&m, 60);
}

/// The same for four, eight and twelve tilted rotors, and for the presets of four and
/// eight: the model and its Jacobians are one piece of code for every count.
#[test]
fn analytic_jacobians_of_every_rotor_count_match_central_differences() {
    let mut r = rng();
    // Four rotors have four thrusts for the six equations of hover: tilted at random they
    // leave a lateral force no thrust cancels (refused), so their axes stay along z_B.
    check_jacobians(
        &Model::new(Vehicle::<4>::new(tilted_table(&mut r, 4, 0.0)).unwrap()),
        30,
    );
    check_jacobians(
        &Model::new(Vehicle::<8>::new(tilted_table(&mut r, 8, 0.4)).unwrap()),
        30,
    );
    check_jacobians(
        &Model::new(Vehicle::<12>::new(tilted_table(&mut r, 12, 0.4)).unwrap()),
        30,
    );
    for text in [
        "airframe = \"quad_x\"\ncant = 0.2",
        "airframe = \"coax_x8\"",
    ] {
        let p: VehicleParams = toml::from_str(text).unwrap();
        match p.rotor_count() {
            4 => check_jacobians(&Model::new(Vehicle::<4>::new(p).unwrap()), 20),
            8 => check_jacobians(&Model::new(Vehicle::<8>::new(p).unwrap()), 20),
            n => panic!("{text}: {n} rotors"),
        }
    }
}

/// At rest in still air the airspeed is exactly zero, where the quadratic drag's
/// Jacobian has a removable singularity (`v vᵀ / |v|`): it must be finite there and equal
/// the central differences (zero for the quadratic part), and B must be ∂f/∂T.
#[test]
fn jacobians_at_zero_airspeed_and_the_input_matrix() {
    let m = quad_drag_model();
    let (x, t) = m.hover(Vector3::new(0.0, 0.0, 5.0), 0.3);
    let d = Disturbance::none();
    let j = m.jacobians(&x, &t, &d).unwrap();
    assert!(
        j.A.iter().all(|v| v.is_finite()),
        "A at zero airspeed: {}",
        j.A
    );
    let h = 1e-6;
    for c in 0..NX {
        let (mut xp, mut xm) = (x, x);
        xp[c] += h;
        xm[c] -= h;
        let fd = (m.f(&xp, &t, &d).unwrap() - m.f(&xm, &t, &d).unwrap()) / (2.0 * h);
        assert!((fd - j.A.column(c)).amax() < 1e-7, "A column {c}");
    }
    for c in 0..NU {
        let (mut tp, mut tm) = (t, t);
        tp[c] += h;
        tm[c] -= h;
        let fd = (m.f(&x, &tp, &d).unwrap() - m.f(&x, &tm, &d).unwrap()) / (2.0 * h);
        assert!((fd - m.b().column(c)).amax() < 1e-7, "b() column {c}");
    }
}

#[test]
fn domain_guard_returns_typed_errors() {
    let m = Model::default();
    let (mut x, t) = m.hover(Vector3::zeros(), 0.0);
    x[THETA] = std::f64::consts::FRAC_PI_2;
    assert!(matches!(
        m.f(&x, &t, &Disturbance::none()),
        Err(ModelError::GimbalLock { .. })
    ));
    assert!(m.jacobians(&x, &t, &Disturbance::none()).is_err());
    let (mut x, t) = m.hover(Vector3::zeros(), 0.0);
    x[Q] = f64::NAN;
    assert!(matches!(
        m.f(&x, &t, &Disturbance::none()),
        Err(ModelError::NonFinite {
            what: "state",
            index: Q,
            ..
        })
    ));
    let mut d = Disturbance::none();
    d.wind_e[1] = f64::INFINITY;
    let (x, t) = m.hover(Vector3::zeros(), 0.0);
    match m.f(&x, &t, &d) {
        Err(ModelError::NonFinite {
            what: "wind",
            index: 1,
            ..
        }) => {}
        other => panic!("{other:?}"),
    }
    let mut t2 = t;
    t2[4] = f64::NEG_INFINITY;
    assert!(matches!(
        m.f(&x, &t2, &Disturbance::none()),
        Err(ModelError::NonFinite {
            what: "thrust",
            index: 4,
            ..
        })
    ));
}

/// Error of one integrator over 1 s of a tumbling, drifting flight against a very fine RK4.
fn integration_error(integ: Integrator, dt: f64) -> f64 {
    let m = Model::default();
    let mut r = rng();
    // A manoeuvring flight that stays well inside the domain for the whole second.
    let (mut x0, _, d) = random_point(&mut r, &m);
    x0.fixed_rows_mut::<3>(PHI)
        .copy_from(&Vector3::new(0.2, -0.3, 1.0));
    x0.fixed_rows_mut::<3>(P)
        .copy_from(&Vector3::new(0.5, -0.4, 0.3));
    let t = Thrusts::from_fn(|i, _| m.vehicle.hover_thrusts()[0] + 0.02 * (i as f64 - 2.5));
    let rhs = |x: &State| m.f(x, &t, &d);
    let run = |integ: Integrator, dt: f64| {
        let n = (1.0 / dt).round() as usize;
        let mut x = x0;
        for _ in 0..n {
            x = integ.step(rhs, &x, dt).unwrap();
        }
        x
    };
    let truth = run(Integrator::Rk4, 1e-4);
    (run(integ, dt) - truth).norm()
}

#[test]
fn rk4_is_fourth_order_and_rk2_second_order() {
    let r4 = integration_error(Integrator::Rk4, 0.02) / integration_error(Integrator::Rk4, 0.01);
    assert!((12.0..20.0).contains(&r4), "RK4 ratio {r4}");
    let r2 = integration_error(Integrator::Rk2, 0.02) / integration_error(Integrator::Rk2, 0.01);
    assert!((3.5..4.5).contains(&r2), "RK2 ratio {r2}");
    let r1 =
        integration_error(Integrator::Euler, 0.002) / integration_error(Integrator::Euler, 0.001);
    assert!((1.8..2.2).contains(&r1), "Euler ratio {r1}");
}

#[test]
fn zoh_matches_fine_integration_of_the_linear_system() {
    check_zoh(&Model::default());
    // Other counts take the exact ZOH from Γ (`Bd = Γ B`), not from B in the exponential.
    let quad: VehicleParams = toml::from_str("airframe = \"quad_plus\"").unwrap();
    check_zoh(&Model::new(Vehicle::<4>::new(quad).unwrap()));
    check_zoh(&Model::new(
        Vehicle::<12>::new(tilted_table(&mut rng(), 12, 0.4)).unwrap(),
    ));
}

/// The exact ZOH of `m` against a fine RK4 integration of its linear system.
fn check_zoh<const N: usize>(m: &Model<N>) {
    let mut r = rng();
    for _ in 0..10 {
        let (x, t, d) = random_point(&mut r, &m);
        let j = m.jacobians(&x, &t, &d).unwrap();
        let h = 0.02;
        let exact = Discretiser::Exact.discretise(&j, h);
        // Integrate the augmented linear system [y; T; 1] with fine RK4, one column at a
        // time: Ad's columns from unit initial deviations, Bd's from unit thrust steps,
        // the drift from the affine term alone.
        let n = 2000;
        let dt = h / n as f64;
        let lin = |y: &State, du: &Thrusts<N>, aff: f64| j.A * y + j.B * du + j.f * aff;
        let flow = |y0: State, du: Thrusts<N>, aff: f64| {
            let mut y = y0;
            for _ in 0..n {
                y = Integrator::Rk4
                    .step(|y: &State| Ok::<_, ()>(lin(y, &du, aff)), &y, dt)
                    .unwrap();
            }
            y
        };
        for c in 0..NX {
            let col = flow(State::ith(c, 1.0), Thrusts::<N>::zeros(), 0.0);
            assert!((col - exact.Ad.column(c)).amax() < 1e-12, "Ad col {c}");
        }
        for c in 0..N {
            let col = flow(
                State::zeros(),
                Thrusts::<N>::from_fn(|i, _| f64::from(u8::from(i == c))),
                0.0,
            );
            assert!((col - exact.Bd.column(c)).amax() < 1e-12, "Bd col {c}");
        }
        let drift = flow(State::zeros(), Thrusts::<N>::zeros(), 1.0);
        assert!((drift - exact.drift).amax() < 1e-12);
        // predict() from another state and thrust: the linear flow of all three at once.
        let dx = State::from_fn(|i, _| 0.01 * ((i + 1) as f64).sin());
        let du = Thrusts::<N>::from_fn(|i, _| 0.3 * ((i + 2) as f64).cos());
        let moved = flow(dx, du, 1.0);
        let predicted = exact.predict(&x, &t, &(x + dx), &(t + du));
        assert!((predicted - (x + moved)).amax() < 1e-11, "predict");
        // cd closes the affine form: x⁺ = Ad x + Bd T + cd at the linearisation point.
        let xp = exact.Ad * x + exact.Bd * t + exact.cd(&x, &t);
        assert!((xp - (x + exact.drift)).amax() < 1e-9);
    }
}

#[test]
fn series_zoh_is_far_below_qp_tolerance() {
    let m = quad_drag_model();
    let mut r = rng();
    let mut worst: f64 = 0.0;
    for _ in 0..100 {
        let (x, t, d) = random_point(&mut r, &m);
        let j = m.jacobians(&x, &t, &d).unwrap();
        for h in [0.01, 0.02, 0.05] {
            let e = Discretiser::Exact.discretise(&j, h);
            let s = Discretiser::default().discretise(&j, h);
            let rel = |a: f64, b: f64| (a - b).abs() / (1.0 + b.abs());
            for (a, b) in s.Ad.iter().zip(e.Ad.iter()) {
                worst = worst.max(rel(*a, *b));
            }
            for (a, b) in s.Bd.iter().zip(e.Bd.iter()) {
                worst = worst.max(rel(*a, *b));
            }
            for (a, b) in s.drift.iter().zip(e.drift.iter()) {
                worst = worst.max(rel(*a, *b));
            }
        }
    }
    // These random points spin at up to 3 rad/s with attitudes of 1.2 rad: harsher than
    // any flight in problems/. Still far below the QP tolerance of 1e-8.
    assert!(worst < 1e-11, "series ZOH error {worst:e}");
    // A shorter series must be visibly worse: the test can tell.
    let (x, t, d) = random_point(&mut r, &m);
    let j = m.jacobians(&x, &t, &d).unwrap();
    let e = Discretiser::Exact.discretise(&j, 0.05);
    let s2 = Discretiser::Series(2).discretise(&j, 0.05);
    assert!((s2.Ad - e.Ad).amax() > 1e-6);
    // Each term counts: the error of k terms falls by at least ten with each one more
    // (‖A h‖ ≈ 0.2 here), from the first on.
    let err = |k: usize| {
        let s = Discretiser::Series(k).discretise(&j, 0.05);
        (s.Ad - e.Ad).amax().max((s.Bd - e.Bd).amax())
    };
    for k in 1..5 {
        assert!(
            err(k + 1) < 0.1 * err(k),
            "{k} terms {:e}, {} terms {:e}",
            err(k),
            k + 1,
            err(k + 1)
        );
    }
}

/// The series runs on the 9 × 9 block when A's position columns are zero (as this model's
/// always are) and on the full matrix otherwise: both against the exact exponential.
#[test]
fn series_zoh_with_and_without_position_dependence() {
    let m = quad_drag_model();
    let mut r = rng();
    let rel = |a: &DiscreteLinearisation, b: &DiscreteLinearisation| {
        let d = |x: f64, y: f64| (x - y).abs() / (1.0 + y.abs());
        let ad = a.Ad.iter().zip(b.Ad.iter()).map(|(x, y)| d(*x, *y));
        let bd = a.Bd.iter().zip(b.Bd.iter()).map(|(x, y)| d(*x, *y));
        let dr = a.drift.iter().zip(b.drift.iter()).map(|(x, y)| d(*x, *y));
        ad.chain(bd).chain(dr).fold(0.0, f64::max)
    };
    for _ in 0..20 {
        let (x, t, d) = random_point(&mut r, &m);
        let mut j = m.jacobians(&x, &t, &d).unwrap();
        assert!(j.A.columns(0, 3).iter().all(|&v| v == 0.0));
        let h = 0.02;
        let block = rel(
            &Discretiser::default().discretise(&j, h),
            &Discretiser::Exact.discretise(&j, h),
        );
        // Couple the velocity to the position, as terrain-following drag might.
        j.A[(3, 0)] = 0.8;
        j.A[(11, 2)] = -0.5;
        let full = rel(
            &Discretiser::default().discretise(&j, h),
            &Discretiser::Exact.discretise(&j, h),
        );
        let fixed = rel(
            &Discretiser::Series(10).discretise(&j, h),
            &Discretiser::Exact.discretise(&j, h),
        );
        assert!(
            block < 1e-11 && full < 1e-11 && fixed < 1e-11,
            "block {block:e}, full {full:e}, fixed-length series {fixed:e}"
        );
    }
}

#[test]
fn bad_vehicle_values_are_refused_with_their_key() {
    let bad = [
        ("m = -4.0", "vehicle.m = -4"),
        ("jx = 0.0", "vehicle.jx = 0"),
        ("t_max = nan", "vehicle.t_max = NaN"),
        ("t_min = 20.0", "vehicle.t_min = 20"),
        ("kt = -1.0", "vehicle.kt = -1"),
    ];
    for (line, expect) in bad {
        let p: VehicleParams = toml::from_str(line).unwrap();
        let e = Vehicle::<NU>::new(p).unwrap_err().to_string();
        assert!(e.starts_with(expect), "{line}: {e}");
    }
    let e = toml::from_str::<VehicleParams>("mass = 4.0")
        .unwrap_err()
        .to_string();
    assert!(e.contains("unknown field `mass`"), "{e}");
    let p: VehicleParams = toml::from_str("m = 5.0\nR = 0.2").unwrap();
    assert_eq!((p.m, p.r), (5.0, 0.2));
}

/// Every input finite and positive, what they give not: k_T overflows (R² past the
/// largest double), k_Q underflows, m g overflows. Each is refused naming the input
/// furthest from 1, and the values print readably.
#[test]
fn derived_quantities_outside_the_floating_point_range_are_refused() {
    let bad = [
        ("R = 1e200", "vehicle.R = 1e200: gives k_T"),
        ("R = 1e-200", "vehicle.R = 1e-200: gives k_T"),
        ("cq = 1e-320", "vehicle.cq = 1e-320: gives k_Q"),
        (
            "m = 1e300\ng = 1e10",
            "vehicle.m = 1e300: gives a hover thrust",
        ),
    ];
    for (line, expect) in bad {
        let p: VehicleParams = toml::from_str(line).unwrap();
        let e = Vehicle::<NU>::new(p).unwrap_err().to_string();
        assert!(e.starts_with(expect), "{line}: {e}");
    }
    // Finite and normal but hopeless: moment arms or yaw authority 1e-300 of the thrust.
    for (line, key) in [
        (
            "l = 1e-300",
            "vehicle.l = 1e-300: gives a wrench map too ill-conditioned",
        ),
        (
            "cq = 1e-290",
            "vehicle.cq = 1e-290: gives a wrench map too ill-conditioned",
        ),
    ] {
        let p: VehicleParams = toml::from_str(line).unwrap();
        let e = Vehicle::<NU>::new(p).unwrap_err().to_string();
        assert!(e.starts_with(key), "{line}: {e}");
    }
    // Large but representable is fine, and so is the model it gives.
    let p: VehicleParams = toml::from_str("rho = 1e100").unwrap();
    let v = Vehicle::<NU>::new(p).unwrap();
    assert!(v.k_thrust.is_finite() && v.rotors.allocation().iter().all(|x| x.is_finite()));
}

/// The mixer against the paper's printed equations (Section VI, the six ω_i rows),
/// column by column: the rotor speeds of a unit u_p, u_r, u_y and u_T.
#[test]
fn paper_mixer_is_the_papers_table() {
    let paper: [[f64; 4]; 6] = [
        // u_p,  u_r,    u_y,  u_T
        [1.0, 0.0, 1.0, 1.0],
        [-1.0, 0.0, -1.0, 1.0],
        [0.5, -0.866, -1.0, 1.0],
        [-0.5, 0.866, 1.0, 1.0],
        [0.5, 0.866, -1.0, 1.0],
        [-0.5, -0.866, 1.0, 1.0],
    ];
    for input in 0..4 {
        let mut u = [0.0; 4];
        u[input] = 1.0;
        let w = paper_mixer(u[0], u[1], u[2], u[3]);
        for (rotor, row) in paper.iter().enumerate() {
            assert_eq!(
                w[rotor],
                row[input],
                "ω{} per unit of input {input}",
                rotor + 1
            );
        }
    }
    // Linear: a combination is the sum of its parts.
    let w = paper_mixer(2.0, -3.0, 0.5, 1000.0);
    for (rotor, row) in paper.iter().enumerate() {
        let sum = 2.0 * row[0] - 3.0 * row[1] + 0.5 * row[2] + 1000.0 * row[3];
        assert!((w[rotor] - sum).abs() < 1e-12);
    }
}

#[test]
fn integrator_names_are_the_problem_file_spellings() {
    #[derive(serde::Deserialize)]
    struct File {
        integrator: Integrator,
    }
    for i in [Integrator::Euler, Integrator::Rk2, Integrator::Rk4] {
        let f: File = toml::from_str(&format!("integrator = \"{}\"", i.name())).unwrap();
        assert_eq!(f.integrator, i);
    }
    assert_eq!(Integrator::Rk4.name(), "rk4");
}

#[test]
fn paper_mixer_rows_and_its_roll_sign_erratum() {
    let v = Vehicle::default();
    // Pure u_T: six equal speeds.
    let w = paper_mixer(0.0, 0.0, 0.0, 1230.0);
    assert!(w.iter().all(|&wi| wi == 1230.0));
    // A positive u_r through the paper's mixer gives a negative roll moment (the erratum).
    let rpm = std::f64::consts::PI / 30.0;
    let omega = paper_mixer(0.0, 50.0, 0.0, 4000.0);
    let t = Thrusts::from_fn(|i, _| v.thrust_from_speed(omega[i] * rpm));
    assert!(v.rotors.wrench(&t)[1] < 0.0);
    // A positive u_p pitches nose-up by docs/model.md's My (rotors 1, 3, 5 speed up).
    let omega = paper_mixer(50.0, 0.0, 0.0, 4000.0);
    let t = Thrusts::from_fn(|i, _| v.thrust_from_speed(omega[i] * rpm));
    assert!(v.rotors.wrench(&t)[2] > 0.0);
}

#[test]
fn disturbance_columns_match_central_differences() {
    let m = quad_drag_model();
    let e = m.disturbance_matrix();
    let mut r = rng();
    let h = 1e-6;
    for _ in 0..40 {
        let (x, t, d) = random_point(&mut r, &m);
        for c in 0..6 {
            let (mut dp, mut dm) = (d, d);
            if c < 3 {
                dp.force_b[c] += h;
                dm.force_b[c] -= h;
            } else {
                dp.moment_b[c - 3] += h;
                dm.moment_b[c - 3] -= h;
            }
            let fd = (m.f(&x, &t, &dp).unwrap() - m.f(&x, &t, &dm).unwrap()) / (2.0 * h);
            for row in 0..NX {
                assert!(
                    (fd[row] - e[(row, c)]).abs() < 1e-7,
                    "E[{row},{c}]: {} vs {}",
                    e[(row, c)],
                    fd[row]
                );
            }
        }
    }
    // Not a zero matrix by accident: 1/m on the velocity rows, 1/J on the rate rows.
    assert_eq!(e[(W, 2)], 1.0 / m.vehicle.params.m);
    assert_eq!(e[(R, 5)], 1.0 / m.vehicle.inertia[2]);
}

#[test]
fn the_accelerometer_reads_zero_in_free_fall_and_g_at_hover() {
    let m = Model::default();
    let none = Disturbance::none();
    // Free fall: no thrust, at rest in still air (no drag), any attitude.
    let mut x = State::zeros();
    x[PHI] = 0.4;
    x[THETA] = -0.3;
    x[Z] = 10.0;
    let a = m.specific_force(&x, &Thrusts::zeros(), &none).unwrap();
    assert!(a.amax() < 1e-15, "free fall reads {a}");
    // Hover: +g along z_B, whatever the yaw.
    let (xh, th) = m.hover(Vector3::new(1.0, 2.0, 3.0), 0.7);
    let a = m.specific_force(&xh, &th, &none).unwrap();
    let g = m.vehicle.params.g;
    assert!(
        (a - Vector3::new(0.0, 0.0, g)).amax() < 1e-12,
        "hover reads {a}"
    );
    // With motion and wind: the specific force is the velocity derivative's non-gravity
    // part, f_V + Ω × V − g_B (a different formula, the same physics).
    let mut r = rng();
    let qm = quad_drag_model();
    for _ in 0..20 {
        let (x, t, d) = random_point(&mut r, &qm);
        let f = qm.f(&x, &t, &d).unwrap();
        let (sf, cf) = x[PHI].sin_cos();
        let (st, ct) = x[THETA].sin_cos();
        let g_b = Vector3::new(g * st, -g * sf * ct, -g * cf * ct);
        let om = rates_b(&x);
        let expect = f.fixed_rows::<3>(U) + om.cross(&velocity_b(&x)) - g_b;
        let a = qm.specific_force(&x, &t, &d).unwrap();
        assert!((a - expect).amax() < 1e-12);
        // Its velocity Jacobian (no wind) against central differences.
        let dnw = Disturbance {
            wind_e: Vector3::zeros(),
            ..d
        };
        let jv = qm.specific_force_velocity_jacobian(&x);
        for c in 0..3 {
            let (mut xp, mut xm) = (x, x);
            xp[U + c] += 1e-6;
            xm[U + c] -= 1e-6;
            let fd = (qm.specific_force(&xp, &t, &dnw).unwrap()
                - qm.specific_force(&xm, &t, &dnw).unwrap())
                / 2e-6;
            assert!((fd - jv.column(c)).amax() < 1e-7);
        }
    }
}

#[test]
fn zoh_gamma_matches_the_exact_integral() {
    let m = quad_drag_model();
    let mut r = rng();
    for _ in 0..30 {
        let (x, t, d) = random_point(&mut r, &m);
        let j = m.jacobians(&x, &t, &d).unwrap();
        for h in [0.002, 0.02] {
            let (exact, g_exact) = Discretiser::Exact.discretise_with_gamma(&j, h);
            // Γ is the integral of e^{As}: A Γ = Ad − I and Γ B = Bd.
            assert!((j.A * g_exact - (exact.Ad - MatA::identity())).amax() < 1e-12);
            assert!((g_exact * j.B - exact.Bd).amax() < 1e-12);
            let (s, g) = Discretiser::default().discretise_with_gamma(&j, h);
            assert!(
                (g - g_exact).amax() < 1e-12 * h.max(1.0),
                "Γ series vs exact"
            );
            assert_eq!(s, Discretiser::default().discretise(&j, h));
            // The full series (a position-dependent A would take it) gives the same Γ.
            let mut jp = j.clone();
            jp.A[(U, X)] = 1e-30;
            let (_, gfull) = Discretiser::default().discretise_with_gamma(&jp, h);
            assert!((gfull - g_exact).amax() < 1e-12);
        }
    }
}

/// What a kept linearisation (hexa-control, `linearisation_reuse`) relies on: about a
/// state x̄, the ZOH model does not depend on the thrust or the body load it was taken
/// at. Ad, Bd and Γ are the same bits, and the model about (x̄, T̄₁) with its drift
/// carried by `Γ E ΔF` to the load F₂ predicts what a fresh one about (x̄, T̄₂) under F₂
/// does, at any (x, T) (f is affine in both, with the constant B and E). Random points,
/// wind on: within 1e-12 relative to the predicted state (measured: printed).
#[test]
fn the_zoh_model_about_a_state_is_the_same_at_any_thrust_and_load() {
    let m = Model::default();
    let mut r = rng();
    let d = Discretiser::default();
    let h = 0.02;
    let e = m.disturbance_matrix();
    let load = |d: &Disturbance| {
        nalgebra::Vector6::new(
            d.force_b.x,
            d.force_b.y,
            d.force_b.z,
            d.moment_b.x,
            d.moment_b.y,
            d.moment_b.z,
        )
    };
    let mut worst: f64 = 0.0;
    for _ in 0..200 {
        let (xb, t1, d1) = random_point(&mut r, &m);
        let (x, t2, mut d2) = random_point(&mut r, &m);
        let (_, t, _) = random_point(&mut r, &m);
        d2.wind_e = d1.wind_e;
        let (l1, g1) = d.discretise_with_gamma(&m.jacobians(&xb, &t1, &d1).unwrap(), h);
        let (l2, g2) = d.discretise_with_gamma(&m.jacobians(&xb, &t2, &d2).unwrap(), h);
        assert_eq!((&l1.Ad, &l1.Bd, &g1), (&l2.Ad, &l2.Bd, &g2));
        let kept = l1.predict(&xb, &t1, &x, &t) + g1 * e * (load(&d2) - load(&d1));
        let fresh = l2.predict(&xb, &t2, &x, &t);
        worst = worst.max((kept - fresh).amax() / (1.0 + fresh.amax()));
    }
    eprintln!("kept vs fresh ZOH model: worst {worst:.1e} relative");
    assert!(worst < 1e-12, "worst {worst:e}");
}

/// The series ZOH multiplies block upper-triangular (velocity, attitude, rates) blocks
/// of A h as such: docs/model.md's rates do not depend on velocity or attitude, nor its
/// attitude kinematics on velocity. Checked at random points, wind, load and quadratic
/// drag on, so that the fast path is the one flown.
#[test]
fn a_is_block_upper_triangular_in_velocity_attitude_and_rates() {
    let mut r = rng();
    for m in [Model::default(), quad_drag_model()] {
        for _ in 0..100 {
            let (x, t, d) = random_point(&mut r, &m);
            let a = m.jacobians(&x, &t, &d).unwrap().A;
            for (rows, cols) in [(PHI, U), (P, U), (P, PHI)] {
                let block = a.fixed_view::<3, 3>(rows, cols);
                assert!(block.iter().all(|&v| v == 0.0), "{block}");
            }
        }
    }
}
