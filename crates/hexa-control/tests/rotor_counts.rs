//! The controllers at every rotor count (4, 6, 8 and 12 rotors): the Riccati backend
//! against a freshly built Clarabel on the MPC's QPs, with and without
//! slew rows (the recursion on `[x; T_prev]`), and closed loops on the nonlinear model of
//! the same airframe against the reference they track.

mod common;

use common::figure8;
use hexa_control::*;
use hexa_model::*;
use hexa_qp::{
    kkt_residuals, ClarabelBackend, OcpBackend, QpBackend, QpSettings, QpStatus, RiccatiBackend,
};
use nalgebra::Vector3;

fn model<const N: usize>(text: &str) -> Model<N> {
    Model::new(Vehicle::new(toml::from_str(text).unwrap()).unwrap())
}

/// A 12-rotor table: two hexacopters' worth of arms, canted alternately (a full B).
fn twelve() -> Model<12> {
    let mut text = String::new();
    for i in 0..12 {
        let a = i as f64 * std::f64::consts::TAU / 12.0;
        let cant = if i % 2 == 0 { 0.1 } else { -0.1 };
        let (s, c) = a.sin_cos();
        text += &format!(
            "[[rotors]]\nposition = [{}, {}, 0.0]\naxis = [{}, {}, 1.0]\nspin = \"{}\"\n",
            0.3 * c,
            0.3 * s,
            cant * -s,
            cant * c,
            if i % 2 == 0 { "ccw" } else { "cw" }
        );
    }
    model(&text)
}

/// The plant over one 20 ms control period: `model` under `d` with the thrusts `u` held,
/// ten RK4 steps of 2 ms.
fn plant_period<const N: usize>(
    model: &Model<N>,
    d: &Disturbance,
    x: &State,
    u: &Thrusts<N>,
) -> State {
    let mut x = *x;
    for _ in 0..10 {
        x = Integrator::Rk4
            .step(|x: &State| model.f(x, u, d), &x, 0.002)
            .unwrap();
    }
    x
}

fn config<const N: usize>(solver: SolverKind, slew: Option<f64>) -> MpcConfig<N> {
    MpcConfig::new(20, 0.02, Weights::interface_defaults())
        .and_then(|c| c.with_max_tilt(Some(0.3)))
        .and_then(|c| c.with_max_slew(slew))
        .unwrap()
        .with_linearisation(Linearisation::Reference)
        .with_solver(solver)
}

/// Along a figure-8 in wind (with rotor `fail` out from step 30): both controllers build
/// the same QP, the Riccati backend's answer satisfies its KKT conditions to 1e-6 and
/// agrees with a tight Clarabel's to 1e-6 (first move, relative) and 1e-8 (objective)
/// wherever both solve to full accuracy, and the two controllers fly the same to 1e-2 N.
/// `riccati` builds the fresh Riccati backend (with slew rows, the augmented one, whose
/// state size only a concrete count can name). Returns the worst first-move difference
/// and the steps compared.
fn riccati_matches_clarabel<const N: usize>(
    model: &Model<N>,
    slew: Option<f64>,
    fail: Option<usize>,
    riccati: impl Fn(&MpcQp<N>, &QpSettings) -> Box<dyn OcpBackend<NX, N>>,
) -> (f64, usize) {
    let wind = Vector3::new(2.0, 0.0, 0.0);
    let mk = |solver| {
        let reference = FlatnessReference::new(figure8(0.0), model.clone(), wind);
        let mut m = Mpc::new(model.clone(), reference, config::<N>(solver, slew)).unwrap();
        m.set_wind(wind);
        m
    };
    let (mut a, mut b) = (mk(SolverKind::Clarabel), mk(SolverKind::Riccati));
    let clarabel_tight = QpSettings {
        eps_abs: 1e-12,
        eps_rel: 1e-12,
        max_iter: 200,
        ..QpSettings::default()
    };
    let riccati_tight = QpSettings {
        eps_abs: 1e-10,
        eps_rel: 1e-10,
        max_iter: 100,
        ..QpSettings::default()
    };
    let d = Disturbance {
        wind_e: wind,
        ..Disturbance::none()
    };
    let (mut x, _) = model.hover(Vector3::new(0.0, 0.0, 5.0), 0.0);
    let (mut worst, mut compared): (f64, usize) = (0.0, 0);
    for step in 0..60 {
        if step == 30 {
            if let Some(i) = fail {
                a.rotor_failed(i);
                b.rotor_failed(i);
            }
        }
        let t = step as f64 * 0.02;
        let ua = a.step(t, &x).unwrap();
        let ub = b.step(t, &x).unwrap();
        assert!(
            ub.stats.qp_status.is_some_and(QpStatus::is_usable) && ub.stats.fallback.is_none(),
            "{N} rotors, step {step}: {:?}",
            ub.stats
        );
        // Slew rows start from the last command, which the two flew apart by their
        // tolerances: the QPs are the same only without them.
        assert!(
            slew.is_some() || a.qp() == b.qp(),
            "{N} rotors, step {step}: different QPs"
        );
        let q = b.qp().flatten();
        let mut ric = riccati(b.qp(), &riccati_tight);
        let rr = ric.solve();
        assert!(
            rr.status.is_usable(),
            "{N} rotors, step {step}: {:?}",
            rr.status
        );
        let full = rr.status == QpStatus::Solved;
        let kkt = kkt_residuals(&q, rr.x, rr.y_eq, rr.y_in);
        // A solve stopped at reduced accuracy is held to its relative residual.
        assert!(
            if full { kkt.max() } else { kkt.relative } < 1e-6,
            "{N} rotors, step {step}: {:?} {kkt:?}",
            rr.status
        );
        let (r_move, r_obj) = (rr.x[..N].to_vec(), rr.objective);
        let mut cl = ClarabelBackend::new(&q, &clarabel_tight).unwrap();
        let cr = cl.solve();
        if cr.status == QpStatus::Solved && full {
            for i in 0..N {
                worst = worst.max((r_move[i] - cr.x[i]).abs() / (1.0 + cr.x[i].abs()));
            }
            assert!(
                (r_obj - cr.objective).abs() <= 1e-8 * (1.0 + r_obj.abs()),
                "{N} rotors, step {step}: {r_obj} vs {}",
                cr.objective
            );
            compared += 1;
        } else if cr.status != QpStatus::Solved {
            // Clarabel at reduced accuracy (on a zero-width bound): the Riccati answer is
            // at least as good.
            assert!(
                r_obj <= cr.objective + 1e-8 * r_obj.abs(),
                "{N} rotors, step {step}: {r_obj} vs Clarabel's {:?} {}",
                cr.status,
                cr.objective
            );
        }
        assert!(
            (ua.thrusts - ub.thrusts).amax() < 1e-2,
            "{N} rotors, step {step}: {} vs {}",
            ua.thrusts,
            ub.thrusts
        );
        x = plant_period(model, &d, &x, &ua.thrusts);
    }
    (worst, compared)
}

/// The Riccati backend of `N` rotors, plain or augmented (`NR = NX + N`).
macro_rules! riccati {
    ($n:literal) => {
        |q: &MpcQp<$n>, s: &QpSettings| -> Box<dyn OcpBackend<NX, $n>> {
            Box::new(RiccatiBackend::<NX, $n>::new(q, s).unwrap())
        }
    };
    ($n:literal, augmented) => {
        |q: &MpcQp<$n>, s: &QpSettings| -> Box<dyn OcpBackend<NX, $n>> {
            Box::new(RiccatiBackend::<NX, $n, { NX + $n }>::new(q, s).unwrap())
        }
    };
}

/// First moves to 1e-6 relative without slew rows (measured: 2.3e-9 for the quad, 1.5e-7
/// for the octo with a rotor out, 3.2e-7 for twelve canted rotors), 2e-5 with them
/// (1.2e-6, 5.9e-8 and 5.5e-6: the augmented recursion stops at 1e-10 on a problem whose
/// thrusts have up to eight directions priced only by R); 50 of the 60 steps at least
/// where both solve to full accuracy (54 to 59 measured).
fn assert_agree((worst, compared): (f64, usize), bound: f64) {
    assert!(compared >= 50, "{compared} steps compared");
    assert!(worst < bound, "first moves differ by {worst:e} relative");
}

/// The paper's hexacopter, rotor 3 out from step 30 (measured: 5.2e-8 over 57 of the 60
/// steps; on the other three one of the two solvers stops at reduced accuracy, Clarabel on
/// the failed rotor's zero-width bound or the Riccati backend at its round-off floor, and
/// the answers are checked by KKT residuals and objective instead).
#[test]
fn riccati_matches_clarabel_for_the_hexacopter() {
    let hexa = Model::default();
    assert_agree(
        riccati_matches_clarabel(&hexa, None, Some(2), riccati!(6)),
        1e-6,
    );
    // Slew rows without the failure: a rotor that stops within a slew bound leaves the
    // others a step they may not make in one period, and the MPC flies a fallback there
    // (the X8's case below flies its failure without one).
    let slew = riccati_matches_clarabel(&hexa, Some(40.0), None, riccati!(6, augmented));
    assert_agree(slew, 2e-5);
}

#[test]
fn riccati_matches_clarabel_for_a_quadrotor() {
    let quad = model::<4>("airframe = \"quad_x\"");
    assert_agree(
        riccati_matches_clarabel(&quad, None, None, riccati!(4)),
        1e-6,
    );
    let slew = riccati_matches_clarabel(&quad, Some(40.0), None, riccati!(4, augmented));
    assert_agree(slew, 2e-5);
}

#[test]
fn riccati_matches_clarabel_for_an_octocopter_losing_a_rotor() {
    let octo = model::<8>("airframe = \"octo_x\"");
    assert_agree(
        riccati_matches_clarabel(&octo, None, Some(2), riccati!(8)),
        1e-6,
    );
    let x8 = model::<8>("airframe = \"coax_x8\"\ncoax_efficiency = 0.8");
    let slew = riccati_matches_clarabel(&x8, Some(40.0), Some(5), riccati!(8, augmented));
    assert_agree(slew, 2e-5);
}

#[test]
fn riccati_matches_clarabel_for_twelve_canted_rotors() {
    let plain = riccati_matches_clarabel(&twelve(), None, Some(0), riccati!(12));
    assert_agree(plain, 1e-6);
    let slew = riccati_matches_clarabel(&twelve(), Some(40.0), None, riccati!(12, augmented));
    assert_agree(slew, 2e-5);
}

/// One lap of the figure-8 (12 s at 50 Hz) on the nonlinear model of the same airframe in
/// a 2 m/s wind the controller is not told of, from 0.3 m beside the reference's start,
/// with rotors `failed` out from the start (the plant's thrust zero, the controller told):
/// the RMS and worst position error against the reference over the lap's second half, and
/// the steps that did not fly their QP's answer.
fn figure8_lap<const N: usize>(
    model: &Model<N>,
    slew: Option<f64>,
    failed: &[usize],
) -> (f64, f64, usize) {
    let reference = FlatnessReference::new(figure8(0.0), model.clone(), Vector3::zeros());
    let truth = reference.clone();
    let mut x = reference.at(0.0).x;
    x[1] += 0.3;
    let cfg =
        config::<N>(SolverKind::Riccati, slew).with_linearisation(Linearisation::PreviousSolution);
    let mut mpc = Mpc::new(model.clone(), reference, cfg).unwrap();
    for &i in failed {
        mpc.rotor_failed(i);
    }
    let wind = Disturbance {
        wind_e: Vector3::new(2.0, 0.0, 0.0),
        ..Disturbance::none()
    };
    let (mut sum, mut worst, mut unsolved) = (0.0, 0.0f64, 0);
    let steps = 600;
    for step in 0..steps {
        let t = step as f64 * 0.02;
        let out = mpc.step(t, &x).unwrap();
        unsolved += usize::from(out.stats.fallback.is_some());
        let mut u = out.thrusts;
        for &i in failed {
            u[i] = 0.0;
        }
        x = plant_period(model, &wind, &x, &u);
        if step >= steps / 2 {
            let e = (x.fixed_rows::<3>(0) - truth.at(t + 0.02).x.fixed_rows::<3>(0)).norm();
            sum += e * e;
            worst = worst.max(e);
        }
    }
    ((sum / (steps / 2) as f64).sqrt(), worst, unsolved)
}

/// The translational dynamics do not depend on the airframe (mass, drag and weights the
/// same), so where the rotors can give what the reference asks, every airframe keeps the
/// hexacopter's tracking error in the unknown wind. Measured (RMS, worst; mm): hexacopter
/// 3.0128, 3.170; quad-X 3.0130, 3.171; octo-X without rotors 1 and 4, slew-bounded,
/// 3.0121, 3.169. Bounds: 1 % of the hexacopter's RMS and worst, no fallback; and the
/// hexacopter's own lap under 4 mm RMS (the figure the whole comparison rests on).
#[test]
fn a_quadrotor_and_an_octocopter_without_two_rotors_fly_the_figure8() {
    let hexa = figure8_lap(&Model::default(), None, &[]);
    assert!(hexa.0 < 4e-3 && hexa.2 == 0, "hexacopter {hexa:?}");
    let quad = figure8_lap(&model::<4>("airframe = \"quad_x\""), None, &[]);
    let octo = figure8_lap(&model::<8>("airframe = \"octo_x\""), Some(40.0), &[0, 3]);
    for (name, lap) in [("quad-X", quad), ("octo-X without two rotors", octo)] {
        assert_eq!(lap.2, 0, "{name}: {} steps fell back", lap.2);
        assert!(
            (lap.0 - hexa.0).abs() < 0.01 * hexa.0 && (lap.1 - hexa.1).abs() < 0.01 * hexa.1,
            "{name}: {lap:?} against the hexacopter's {hexa:?}"
        );
    }
}
