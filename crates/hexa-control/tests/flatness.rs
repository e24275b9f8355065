//! The flatness map makes references that are trajectories of the model itself.

mod common;

use common::figure8;
use hexa_control::{Flatness, Trajectory, Waypoints};
use hexa_model::layout::*;
use hexa_model::*;
use nalgebra::Vector3;

/// The waypoint trajectories' points (E, m) and times (s).
const POINTS: [[f64; 3]; 4] = [
    [0.0, 0.0, 3.0],
    [2.0, 1.0, 4.0],
    [3.0, -1.0, 3.5],
    [0.0, 0.0, 3.0],
];
const TIMES: [f64; 4] = [0.0, 3.0, 6.0, 10.0];

fn trajectories() -> Vec<Trajectory> {
    vec![
        figure8(0.0),
        figure8(0.7),
        Trajectory::Circle {
            center: Vector3::new(1.0, 0.0, 4.0),
            radius: 2.0,
            period: 8.0,
            yaw: -0.4,
        },
        Trajectory::Helix {
            center: Vector3::new(0.0, 0.0, 2.0),
            radius: 1.5,
            period: 10.0,
            climb: 0.3,
            yaw: 0.0,
        },
        Trajectory::Waypoints(
            Waypoints::new(POINTS.map(Vector3::from).to_vec(), TIMES.to_vec(), 0.3).unwrap(),
        ),
        waypoints_with_headings(),
    ]
}

/// Waypoints with a heading each, turning by more than 2π in all (unwrapped).
fn waypoints_with_headings() -> Trajectory {
    let points = POINTS.map(Vector3::from).to_vec();
    Trajectory::Waypoints(
        Waypoints::with_headings(points, TIMES.to_vec(), vec![0.0, 1.5, 4.0, 7.0]).unwrap(),
    )
}

/// The heading passes through each point's at its time, its rate and acceleration are
/// the central differences of the heading sampled (independent of the polynomial's own
/// derivatives), and a list of the wrong length is refused by name.
#[test]
fn waypoint_headings_are_met_and_smooth() {
    let traj = waypoints_with_headings();
    for (t, h) in [(0.0, 0.0), (3.0, 1.5), (6.0, 4.0), (10.0, 7.0), (12.0, 7.0)] {
        assert!((traj.sample(t).yaw[0] - h).abs() < 1e-12, "t = {t}");
    }
    let e = 1e-4;
    for k in 0..30 {
        let t = 0.13 + 0.31 * k as f64;
        let (m, c, p) = (traj.sample(t - e), traj.sample(t), traj.sample(t + e));
        let rate = (p.yaw[0] - m.yaw[0]) / (2.0 * e);
        let acc = (p.yaw[0] - 2.0 * c.yaw[0] + m.yaw[0]) / (e * e);
        assert!(
            (rate - c.yaw[1]).abs() < 1e-6,
            "t = {t}: {rate} vs {}",
            c.yaw[1]
        );
        assert!(
            (acc - c.yaw[2]).abs() < 1e-3,
            "t = {t}: {acc} vs {}",
            c.yaw[2]
        );
    }
    let err = Waypoints::with_headings(
        vec![Vector3::zeros(), Vector3::new(1.0, 0.0, 0.0)],
        vec![0.0, 1.0],
        vec![0.0],
    )
    .unwrap_err();
    assert_eq!(err.field, "trajectory.headings");
}

/// Waypoints given with velocities and accelerations pass through each point with them:
/// the position, and its rate and acceleration by central differences of the positions
/// sampled about the point (independent of the polynomial's own derivatives). A list of
/// the wrong length, or a NaN in it, is refused by name.
#[test]
fn waypoints_follow_the_velocities_and_accelerations_given() {
    let points = POINTS.map(Vector3::from).to_vec();
    let vel = vec![
        Vector3::new(0.0, 0.0, 0.0),
        Vector3::new(0.8, -0.2, 0.1),
        Vector3::new(-0.3, -0.5, 0.0),
        Vector3::new(0.0, 0.0, 0.0),
    ];
    let acc = vec![
        Vector3::new(0.0, 0.0, 0.0),
        Vector3::new(0.1, 0.3, -0.2),
        Vector3::new(-0.4, 0.2, 0.05),
        Vector3::new(0.0, 0.0, 0.0),
    ];
    let w = Waypoints::with_derivatives(
        points.clone(),
        TIMES.to_vec(),
        vec![0.0; 4],
        Some(vel.clone()),
        Some(acc.clone()),
    )
    .unwrap();
    let traj = Trajectory::Waypoints(w);
    let e = 1e-4;
    for i in 1..3 {
        let t = TIMES[i];
        let (m, c, p) = (traj.sample(t - e), traj.sample(t), traj.sample(t + e));
        assert!((c.pos[0] - points[i]).amax() < 1e-12);
        let rate = (p.pos[0] - m.pos[0]) / (2.0 * e);
        let second = (p.pos[0] - 2.0 * c.pos[0] + m.pos[0]) / (e * e);
        assert!(
            (rate - vel[i]).amax() < 1e-7,
            "point {i}: {rate} vs {}",
            vel[i]
        );
        assert!(
            (second - acc[i]).amax() < 1e-4,
            "point {i}: {second} vs {}",
            acc[i]
        );
    }
    let short = Waypoints::with_derivatives(
        points.clone(),
        TIMES.to_vec(),
        vec![0.0; 4],
        Some(vel[..3].to_vec()),
        None,
    )
    .unwrap_err();
    assert_eq!(short.field, "trajectory.velocities");
    let mut nan = acc;
    nan[2][1] = f64::NAN;
    let bad = Waypoints::with_derivatives(points, TIMES.to_vec(), vec![0.0; 4], None, Some(nan))
        .unwrap_err();
    assert_eq!(bad.field, "trajectory.accelerations.2");
}

/// The airframes whose differential thrust also pushes across z_B: the canted hexacopter,
/// the canted Y6 with weaker lower rotors, a rotor table with tilted axes.
fn tilted_models() -> Vec<Model> {
    let table: String = (0..NU)
        .map(|i| {
            // Tilted towards the spin's tangent by 0.1 to 0.25, hubs 2 cm above the plane.
            let a = i as f64 * std::f64::consts::FRAC_PI_3;
            let k = if i % 2 == 0 { 1.0 } else { -1.0 } * (0.1 + 0.03 * i as f64);
            format!(
                "[[rotors]]\nposition = [{}, {}, 0.02]\naxis = [{}, {}, 1.0]\nspin = \"{}\"\n",
                0.36 * a.cos(),
                0.36 * a.sin(),
                -k * a.sin(),
                k * a.cos(),
                if i % 2 == 0 { "cw" } else { "ccw" }
            )
        })
        .collect();
    [
        "cant = 0.3",
        "airframe = \"coax_y6\"\ncoax_efficiency = 0.8\ncant = 0.1\ndrag_area = [0.1, 0.12, 0.15]",
        &table,
    ]
    .iter()
    .map(|text| Model::new(Vehicle::new(toml::from_str(text).unwrap()).unwrap()))
    .collect()
}

/// With tilted rotors too the reference is a trajectory of the model (quadratic drag and a
/// body force included): the rotors' lateral force takes the drag and the body force.
#[test]
fn reference_of_tilted_rotors_satisfies_the_model() {
    let wind = Vector3::new(2.0, -0.5, 0.0);
    let d = Disturbance {
        wind_e: wind,
        force_b: Vector3::new(0.3, -0.2, 0.1),
        moment_b: Vector3::new(0.01, 0.0, -0.02),
    };
    for model in tilted_models() {
        assert!(model.vehicle.rotors.lateral());
        let mut flat = Flatness::new(model, wind);
        flat.set_disturbance(&d);
        check_tilted(&flat, &d);
    }
}

fn check_tilted(flat: &Flatness, d: &Disturbance) {
    for traj in trajectories() {
        for k in 0..20 {
            let t = 0.2 + 0.437 * k as f64;
            let r = flat.reference(&traj.sample(t));
            let f = flat.model().f(&r.x, &r.thrusts, d).unwrap();
            let scale = 1.0 + r.xdot.amax();
            assert!(
                (f - r.xdot).amax() < 1e-10 * scale,
                "{traj:?} t={t}: f - xdot = {}",
                f - r.xdot
            );
        }
    }
}

/// Told a wind, the canted hexacopter's reference holds level and hovers on differential
/// thrust whose lateral force is the wind's drag, where the flat hexacopter's leans into
/// it; with a rotor failed it leans too.
#[test]
fn a_canted_reference_holds_level_against_a_known_wind() {
    let wind = Vector3::new(4.0, -3.0, 0.0);
    let hover = Trajectory::Hover {
        position: Vector3::new(0.0, 0.0, 5.0),
        yaw: 0.5,
    }
    .sample(1.0);
    let text = "cant = 0.3\ndrag_area = [0.1, 0.1, 0.15]";
    let canted = Model::new(Vehicle::new(toml::from_str(text).unwrap()).unwrap());
    let flat_text = "drag_area = [0.1, 0.1, 0.15]";
    let flat_model = Model::new(Vehicle::new(toml::from_str(flat_text).unwrap()).unwrap());
    let tilt = |r: &hexa_control::RefPoint| r.x[PHI].hypot(r.x[THETA]);
    let level = Flatness::new(canted.clone(), wind).reference(&hover);
    let leaning = Flatness::new(flat_model, wind).reference(&hover);
    assert!(tilt(&level) < 1e-12, "{}", tilt(&level));
    assert!(tilt(&leaning) > 0.03, "{}", tilt(&leaning));
    // The rotors' lateral force is the drag of the wind (½ ρ C_D A |w| w plus k_t w, in B).
    let w = canted.vehicle.rotors.wrench_map() * level.thrusts;
    let p = &canted.vehicle.params;
    let (s, c) = 0.5f64.sin_cos();
    let wind_b = Vector3::new(c * wind.x + s * wind.y, -s * wind.x + c * wind.y, 0.0);
    let drag = wind_b * p.kt + wind_b * (0.5 * p.rho * 0.1 * wind_b.norm());
    assert!(
        (w[0] + drag.x).abs() < 1e-9 && (w[1] + drag.y).abs() < 1e-9,
        "{w} vs {drag}"
    );
    let mut failed = Flatness::new(canted, wind);
    failed.set_healthy([true, true, false, true, true, true]);
    assert!(tilt(&failed.reference(&hover)) > 0.03);
}

#[test]
fn reference_satisfies_the_model_at_random_times() {
    let wind = Vector3::new(2.0, -0.5, 0.0);
    let flat = Flatness::new(Model::default(), wind);
    let d = Disturbance {
        wind_e: wind,
        ..Disturbance::none()
    };
    for traj in trajectories() {
        for k in 0..40 {
            let t = 0.2 + 0.237 * k as f64;
            let r = flat.reference(&traj.sample(t));
            let f = flat.model().f(&r.x, &r.thrusts, &d).unwrap();
            let scale = 1.0 + r.xdot.amax();
            assert!(
                (f - r.xdot).amax() < 1e-10 * scale,
                "{traj:?} t={t}: f - xdot = {}",
                f - r.xdot
            );
            // And ẋ_ref is the time derivative of x_ref (central difference, independent).
            let h = 1e-5;
            let xp = flat.reference(&traj.sample(t + h)).x;
            let xm = flat.reference(&traj.sample(t - h)).x;
            let fd = (xp - xm) / (2.0 * h);
            assert!(
                (fd - r.xdot).amax() < 1e-6 * scale,
                "{traj:?} t={t}: fd {} vs {}",
                fd,
                r.xdot
            );
        }
    }
}

#[test]
fn hover_reference_is_equal_thrusts() {
    let flat = Flatness::new(Model::default(), Vector3::zeros());
    let r = flat.reference(
        &Trajectory::Hover {
            position: Vector3::new(1.0, 2.0, 3.0),
            yaw: 0.5,
        }
        .sample(1.0),
    );
    let th = flat.model().vehicle.hover_thrusts();
    assert!((r.thrusts - th).amax() < 1e-12);
    assert!((r.x[PSI] - 0.5).abs() < 1e-15);
}

/// Each preset's hover reference against its closed form: equal thrusts
/// `m g / (n_eff cos c)` (the minimum-norm thrusts balancing the weight with no moment
/// are equal for every preset: for the Y6 the yaw row makes each pair's two equal), for
/// every rotor count. The X8 is the exception: its arms alternate their pairs' spins, so
/// yaw cancels across arms and the least norm puts `a = W / (4 (1 + η²))` on each upper
/// rotor and `η a` on each lower one.
#[test]
fn each_presets_hover_reference_is_its_closed_form() {
    fn check<const N: usize>(text: &str, closed_form: impl Fn(usize) -> f64) {
        let model = Model::<N>::new(Vehicle::new(toml::from_str(text).unwrap()).unwrap());
        let flat = Flatness::new(model, Vector3::zeros());
        let r = flat.reference(
            &Trajectory::Hover {
                position: Vector3::new(1.0, 2.0, 3.0),
                yaw: 0.5,
            }
            .sample(1.0),
        );
        let expected = Thrusts::<N>::from_fn(|i, _| closed_form(i));
        assert!(
            (r.thrusts - expected).amax() < 1e-12,
            "{text}: {} vs {expected}",
            r.thrusts
        );
    }
    let p = VehicleParams::default();
    let weight = p.m * p.g;
    for (text, closed_form) in [
        ("airframe = \"hexa_x\"", weight / 6.0),
        ("cant = 0.25", weight / (6.0 * 0.25f64.cos())),
        (
            "airframe = \"coax_y6\"\ncoax_efficiency = 0.8",
            weight / (3.0 * 1.8),
        ),
        (
            "airframe = \"coax_y6\"\ncant = 0.2",
            weight / (6.0 * 0.2f64.cos()),
        ),
    ] {
        check::<6>(text, |_| closed_form);
    }
    check::<4>("airframe = \"quad_x\"", |_| weight / 4.0);
    check::<4>("airframe = \"quad_plus\"", |_| weight / 4.0);
    check::<8>("airframe = \"octo_x\"", |_| weight / 8.0);
    let upper = weight / (4.0 * (1.0 + 0.8 * 0.8));
    check::<8>("airframe = \"coax_x8\"\ncoax_efficiency = 0.8", |i| {
        // Upper and lower rotors alternate in the preset's table.
        if i % 2 == 0 {
            upper
        } else {
            0.8 * upper
        }
    });
}

#[test]
fn feed_forward_alone_flies_the_first_second_of_the_figure8() {
    let model = Model::default();
    let flat = Flatness::new(model.clone(), Vector3::zeros());
    let traj = figure8(0.0);
    let d = Disturbance::none();
    let dt = 0.002;
    let mut x = flat.reference(&traj.sample(0.0)).x;
    let mut worst: f64 = 0.0;
    for k in 0..500 {
        let t = k as f64 * dt;
        // Thrusts held over each plant step at their mid-step value.
        let u = flat.reference(&traj.sample(t + 0.5 * dt)).thrusts;
        x = Integrator::Rk4
            .step(|x: &State| model.f(x, &u, &d), &x, dt)
            .unwrap();
        let r = flat.reference(&traj.sample(t + dt)).x;
        worst = worst.max((position(&x) - position(&r)).norm());
    }
    assert!(
        worst < 3e-3,
        "open-loop feed-forward drifted {worst} m in 1 s"
    );
}

/// With an estimated body force and moment the reference holds them off: the moment
/// exactly (it enters the wrench linearly), the force to the fixed point's two passes
/// (the attitude the force's direction in E depends on), and with neither the map is
/// the plain one.
#[test]
fn reference_compensates_a_body_force_and_moment() {
    let d = Disturbance {
        wind_e: Vector3::new(1.0, 0.5, 0.0),
        force_b: Vector3::new(0.6, -0.4, 1.5),
        moment_b: Vector3::new(0.02, -0.01, 0.015),
    };
    let mut flat = Flatness::new(Model::default(), Vector3::zeros());
    flat.set_disturbance(&d);
    let mut worst_v: f64 = 0.0;
    for traj in trajectories() {
        for k in 0..40 {
            let t = 0.2 + 0.237 * k as f64;
            let r = flat.reference(&traj.sample(t));
            let f = flat.model().f(&r.x, &r.thrusts, &d).unwrap();
            let scale = 1.0 + r.xdot.amax();
            // Position and attitude kinematics are exact whatever the force.
            for i in (0..3).chain(6..9) {
                assert!(
                    (f[i] - r.xdot[i]).abs() < 1e-10 * scale,
                    "{traj:?} t={t} row {i}"
                );
            }
            for i in 3..6 {
                worst_v = worst_v.max((f[i] - r.xdot[i]).abs());
            }
            // Without compensation the force would show in full: 1.5 N / 4 kg.
            let plain = Flatness::new(Model::default(), d.wind_e).reference(&traj.sample(t));
            let fp = flat.model().f(&plain.x, &plain.thrusts, &d).unwrap();
            assert!((fp[5] - plain.xdot[5]).abs() > 0.3, "the force must matter");
        }
    }
    // Six passes of a contraction of ratio about 0.04 (2.6e-4 after two, measured).
    assert!(worst_v < 3e-9, "velocity rows off by {worst_v:e}");
    eprintln!("velocity rows off by at most {worst_v:e}");
    // Hover with only a moment: the thrusts hold the moment off exactly.
    let mut hov = Flatness::new(Model::default(), Vector3::zeros());
    let only_moment = Disturbance {
        moment_b: d.moment_b,
        ..Disturbance::none()
    };
    hov.set_disturbance(&only_moment);
    let traj = Trajectory::Hover {
        position: Vector3::new(0.0, 0.0, 2.0),
        yaw: 0.0,
    };
    let r = hov.reference(&traj.sample(1.0));
    let f = hov.model().f(&r.x, &r.thrusts, &only_moment).unwrap();
    assert!(f.amax() < 1e-12, "hover with a moment: {f}");
}
