//! The SE(3) baseline against independent references: Lee, Leok and McClamroch's law
//! transcribed here from the paper's equations (in this model's z-up frames) on random
//! states; the hover thrusts at hover in closed form; and the allocation's priorities
//! (a demand beyond the rotors' limits gives up yaw first, then collective thrust, and
//! keeps the thrust's direction).

mod common;

use hexa_control::{
    Controller, FlatnessReference, PrioritisedAllocation, Reference, Se3Controller, Se3Gains,
    Trajectory,
};
use hexa_model::{Model, State, NU};
use nalgebra::{Matrix3, Vector3, Vector4};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Lee et al. (2010), eqs. (15)–(16) with their e3 pointing down turned to z up (gravity
/// `−g e3`, thrust `+f R e3`), written from the paper without the library's code: the
/// rotation of Z-Y-X Euler angles, the errors, the desired frame and the moment.
fn lee_wrench(model: &Model, g: &Se3Gains, x: &State, r: &hexa_control::RefPoint) -> Vector4<f64> {
    let p = &model.vehicle.params;
    let jd = Matrix3::from_diagonal(&Vector3::new(p.jx, p.jy, p.jz));
    let rot = |phi: f64, th: f64, psi: f64| {
        let (c, s) = (f64::cos, f64::sin);
        Matrix3::new(
            c(psi) * c(th),
            c(psi) * s(th) * s(phi) - s(psi) * c(phi),
            c(psi) * s(th) * c(phi) + s(psi) * s(phi),
            s(psi) * c(th),
            s(psi) * s(th) * s(phi) + c(psi) * c(phi),
            s(psi) * s(th) * c(phi) - c(psi) * s(phi),
            -s(th),
            c(th) * s(phi),
            c(th) * c(phi),
        )
    };
    let hat = |v: Vector3<f64>| Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0);
    let vee = |m: Matrix3<f64>| Vector3::new(m[(2, 1)], m[(0, 2)], m[(1, 0)]);
    let r_now = rot(x[6], x[7], x[8]);
    let r_d = rot(r.x[6], r.x[7], r.x[8]);
    let e3 = Vector3::new(0.0, 0.0, 1.0);
    // Gains from the bandwidths, as the controller's documentation states them.
    let (wx, wr, z) = (g.position_bandwidth, g.attitude_bandwidth, g.damping);
    let (kx, kv) = (p.m * wx * wx, 2.0 * z * p.m * wx);
    let (k_r, k_w) = (jd * wr * wr, jd * 2.0 * z * wr);
    let ex = Vector3::new(x[0] - r.x[0], x[1] - r.x[1], x[2] - r.x[2]);
    let ev = r_now * Vector3::new(x[3], x[4], x[5]) - Vector3::new(r.xdot[0], r.xdot[1], r.xdot[2]);
    let thrust_d: f64 = (0..NU).map(|i| r.thrusts[i]).sum();
    // −k_x e_x − k_v e_v − m g e3 + m ẍ_d in the paper; here the reference's thrust vector
    // stands for m (ẍ_d + g e3) and the drag it carries.
    let a = -kx * ex - kv * ev + r_d * e3 * thrust_d;
    let f = a.dot(&(r_now * e3));
    let b3c = a / a.norm();
    let b1d = Vector3::new(r.x[8].cos(), r.x[8].sin(), 0.0);
    let b2c = b3c.cross(&b1d) / b3c.cross(&b1d).norm();
    let rc = Matrix3::from_columns(&[b2c.cross(&b3c), b2c, b3c]);
    let omega = Vector3::new(x[9], x[10], x[11]);
    let omega_c = Vector3::new(r.x[9], r.x[10], r.x[11]);
    let domega_c = Vector3::new(r.xdot[9], r.xdot[10], r.xdot[11]);
    let e_r = 0.5 * vee(rc.transpose() * r_now - r_now.transpose() * rc);
    let e_w = omega - r_now.transpose() * rc * omega_c;
    let m = -k_r * e_r - k_w * e_w
        + omega.cross(&(jd * omega))
        - jd * (hat(omega) * r_now.transpose() * rc * omega_c - r_now.transpose() * rc * domega_c)
        // The model's rotational drag −k_r Ω, cancelled.
        + p.kr * omega;
    Vector4::new(f, m.x, m.y, m.z)
}

fn circle() -> Trajectory {
    Trajectory::Circle {
        center: Vector3::new(0.0, 0.0, 4.0),
        radius: 2.0,
        period: 6.0,
        yaw: 0.3,
    }
}

#[test]
fn the_law_is_lee_leok_and_mcclamroch_s_on_random_states() {
    let model = Model::default();
    let gains = Se3Gains::default();
    let reference = FlatnessReference::new(circle(), model.clone(), Vector3::new(1.0, -0.5, 0.0));
    let ctl = Se3Controller::new(model.clone(), reference.clone(), gains).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let mut worst: f64 = 0.0;
    for _ in 0..200 {
        let t = rng.random_range(0.0..12.0);
        let r = reference.at(t);
        let mut x = r.x;
        for i in 0..12 {
            let scale = [0.5, 0.5, 0.5, 1.0, 1.0, 1.0, 0.4, 0.4, 1.0, 1.0, 1.0, 1.0][i];
            x[i] += rng.random_range(-scale..scale);
        }
        let want = lee_wrench(&model, &gains, &x, &r);
        let got = ctl.wrench(t, &x);
        let err = (got - want).abs().max() / want.abs().max().max(1.0);
        worst = worst.max(err);
    }
    // The same equations in another order: rounding only (seen 3.2e-15; 1e-12 leaves
    // room for other platforms' libm).
    assert!(worst < 1e-12, "worst relative difference {worst:e}");
}

#[test]
fn at_hover_with_no_error_it_commands_exactly_the_hover_thrusts() {
    let model = Model::default();
    let p = &model.vehicle.params;
    let hover = Trajectory::Hover {
        position: Vector3::new(1.0, -2.0, 3.0),
        yaw: 0.7,
    };
    let reference = FlatnessReference::new(hover, model.clone(), Vector3::zeros());
    let x = reference.at(0.0).x;
    let mut ctl = Se3Controller::new(model.clone(), reference, Se3Gains::default()).unwrap();
    let out = ctl.step(0.0, &x).unwrap();
    let each = p.m * p.g / 6.0;
    for i in 0..NU {
        assert!(
            (out.thrusts[i] - each).abs() < 1e-12,
            "T{} = {}, m g / 6 = {each}",
            i + 1,
            out.thrusts[i]
        );
    }
}

#[test]
fn a_demand_beyond_the_limits_gives_up_yaw_first_and_keeps_roll_pitch_and_thrust() {
    let model = Model::default();
    let p = &model.vehicle.params;
    let alloc = PrioritisedAllocation::new(&model);
    let weight = p.m * p.g;
    // A yaw moment the rotors cannot give beside the rest: roll, pitch and the collective
    // are kept exactly, the yaw moment scaled down to what fits.
    let demand = Vector4::new(weight, 0.4, -0.3, 5.0);
    let (t, pr) = alloc.allocate(&demand);
    let w = alloc.wrench(&t);
    assert!(
        t.iter()
            .all(|&v| v >= p.t_min - 1e-9 && v <= p.t_max + 1e-9),
        "{t}"
    );
    for k in 0..3 {
        assert!(
            (w[k] - demand[k]).abs() < 1e-9,
            "wrench {w} against {demand}"
        );
    }
    assert!(
        pr.yaw > 0.0 && pr.yaw < 1.0 && (w[3] - pr.yaw * demand[3]).abs() < 1e-9,
        "{pr:?} {w}"
    );
    // Within the limits nothing is given up.
    let (t, pr) = alloc.allocate(&Vector4::new(weight, 0.1, 0.1, 0.01));
    assert_eq!(
        (pr.yaw, pr.roll_pitch, pr.collective_shift),
        (1.0, 1.0, 0.0),
        "{t}"
    );
    // A roll moment beyond the rotors at this collective: yaw goes, the collective moves
    // (down from near the top) and the roll moment is kept; the thrust's direction is
    // set by the attitude roll and pitch steer.
    let demand = Vector4::new(6.0 * p.t_max - 1.0, 2.0, 0.0, 0.2);
    let (t, pr) = alloc.allocate(&demand);
    let w = alloc.wrench(&t);
    assert!(
        t.iter()
            .all(|&v| v >= p.t_min - 1e-9 && v <= p.t_max + 1e-9),
        "{t}"
    );
    assert_eq!(pr.roll_pitch, 1.0, "{pr:?}");
    assert!(pr.collective_shift < 0.0, "{pr:?}");
    assert!((w[1] - 2.0).abs() < 1e-9 && w[2].abs() < 1e-9, "{w}");
    // A roll moment beyond any collective: roll and pitch scaled together, in ratio.
    let demand = Vector4::new(weight, 30.0, 15.0, 0.0);
    let (t, pr) = alloc.allocate(&demand);
    let w = alloc.wrench(&t);
    assert!(pr.roll_pitch > 0.0 && pr.roll_pitch < 1.0, "{pr:?}");
    assert!(
        (w[1] / w[2] - 2.0).abs() < 1e-6,
        "roll to pitch {} / {}",
        w[1],
        w[2]
    );
    assert!(
        t.iter()
            .all(|&v| v >= p.t_min - 1e-9 && v <= p.t_max + 1e-9),
        "{t}"
    );
}

#[test]
fn after_a_rotor_failure_the_allocation_gives_the_wrench_without_it() {
    let model = Model::default();
    let p = &model.vehicle.params;
    let mut alloc = PrioritisedAllocation::new(&model);
    alloc.fail(2);
    // Hover with yaw given up where it must be: rotor 3 out, the others hold the weight
    // with roll and pitch balanced.
    let (t, pr) = alloc.allocate(&Vector4::new(p.m * p.g, 0.0, 0.0, 0.0));
    let w = alloc.wrench(&t);
    assert_eq!(t[2], 0.0);
    assert!(
        (w[0] - p.m * p.g).abs() < 1e-9 && w[1].abs() < 1e-9 && w[2].abs() < 1e-9,
        "{w} {pr:?}"
    );
}

#[test]
fn the_default_bandwidths_follow_the_loop_rate_and_the_rotor_lag() {
    use hexa_control::Se3Settings;
    use std::f64::consts::PI;
    let rule = Se3Settings::default();
    // (period s, motor_tau s, attitude bandwidth rad/s): 26 rad/s where the loop and the
    // rotors allow it, else π/(6 h), else 1/τ.
    for (h, tau, attitude) in [
        (0.02, 0.0, 26.0),
        (0.02, 0.03, 26.0),
        (0.004, 0.0, 26.0),
        (0.04, 0.0, PI / 0.24),
        (0.04, 0.03, PI / 0.24),
        (0.004, 0.05, 20.0),
        (0.008, 0.045, 1.0 / 0.045),
    ] {
        let g = rule.gains(h, tau);
        assert!(
            (g.attitude_bandwidth - attitude).abs() < 1e-12,
            "h {h}, tau {tau}: {g:?}"
        );
        assert!(
            (g.position_bandwidth - attitude / 5.0).abs() < 1e-12,
            "{g:?}"
        );
        assert_eq!(g.damping, 0.8);
        g.validate().unwrap();
    }
    // The 50 Hz default is the documented one, bit for bit.
    assert_eq!(
        Se3Gains::default(),
        Se3Gains {
            position_bandwidth: 5.2,
            attitude_bandwidth: 26.0,
            damping: 0.8
        }
    );
    // What a file gives stands; the position loop follows a given attitude bandwidth.
    let given = Se3Settings {
        attitude_bandwidth: Some(40.0),
        ..Se3Settings::default()
    }
    .gains(0.04, 0.03);
    assert_eq!(
        (given.attitude_bandwidth, given.position_bandwidth),
        (40.0, 8.0)
    );
    let all = Se3Settings {
        position_bandwidth: Some(3.0),
        attitude_bandwidth: Some(30.0),
        damping: Some(1.0),
    }
    .gains(0.04, 0.03);
    assert_eq!(
        (all.position_bandwidth, all.attitude_bandwidth, all.damping),
        (3.0, 30.0, 1.0)
    );
}
