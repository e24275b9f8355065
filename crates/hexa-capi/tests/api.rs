//! The C interface called as C calls it (through the exported functions, from Rust):
//! errors named and outputs untouched, the settings and the model checked against
//! closed forms and finite differences, the EKF against the truth it estimates.

use std::ffi::CString;
use std::ptr::{null, null_mut};

use hexa_capi::*;

mod common;
use common::{default_settings, hold, last_error, ok, parse};

/// `status` is `want` and the message says `says`.
fn refused(status: HexaStatus, want: HexaStatus, says: &str) {
    assert_eq!(status, want, "{}", last_error());
    let msg = last_error();
    assert!(msg.contains(says), "{msg:?} does not say {says:?}");
    assert!(!msg.contains('\n'), "{msg:?}: not one line");
}

const HOVER: &str = r#"
name = "hover"
[sim]
duration = 4.0
dt = 0.002
[trajectory]
kind = "hover"
position = [0.0, 0.0, 5.0]
yaw = 0.0
[controller]
kind = "mpc"
rate = 50.0
horizon = 20
solver = "riccati"
"#;

#[test]
fn bad_input_is_refused_by_name_and_leaves_the_outputs_alone() {
    let mut p = null_mut();
    let (bad, name) = (
        CString::new("[sim]\nduration = -1.0\n").unwrap(),
        CString::new("mine").unwrap(),
    );
    let s = unsafe { hexa_problem_parse(bad.as_ptr(), name.as_ptr(), &mut p) };
    refused(s, HexaStatus::HexaProblemError, "<mine>");
    assert!(p.is_null());
    let missing = CString::new("no/such/file.toml").unwrap();
    let s = unsafe { hexa_problem_load(missing.as_ptr(), &mut p) };
    refused(s, HexaStatus::HexaProblemError, "no/such/file.toml");
    let s = unsafe { hexa_problem_load(null(), &mut p) };
    refused(s, HexaStatus::HexaNullArgument, "path: null pointer");

    let problem = parse(HOVER);
    let s = unsafe { hexa_mpc_from_problem(problem, null_mut()) };
    refused(s, HexaStatus::HexaNullArgument, "out: null pointer");
    let mut mpc = null_mut();
    ok(unsafe { hexa_mpc_from_problem(problem, &mut mpc) });
    let mut info = HexaProblemInfo::default();
    ok(unsafe { hexa_problem_info(problem, &mut info) });
    let x = info.initial_state;
    let mut thrusts = [-1.0; 6];
    let s = unsafe { hexa_mpc_feedback(mpc, x.as_ptr(), thrusts.as_mut_ptr(), null_mut()) };
    refused(s, HexaStatus::HexaControlError, "prepare(t) first");
    let mut nan = x;
    nan[3] = f64::NAN;
    let s = unsafe { hexa_mpc_step(mpc, 0.0, nan.as_ptr(), thrusts.as_mut_ptr(), null_mut()) };
    refused(
        s,
        HexaStatus::HexaInvalidArgument,
        "x[3]: NaN: must be finite",
    );
    let s = unsafe {
        hexa_mpc_step(
            mpc,
            f64::INFINITY,
            x.as_ptr(),
            thrusts.as_mut_ptr(),
            null_mut(),
        )
    };
    refused(s, HexaStatus::HexaInvalidArgument, "t: inf");
    let s = unsafe { hexa_mpc_step(mpc, 0.0, x.as_ptr(), null_mut(), null_mut()) };
    refused(s, HexaStatus::HexaNullArgument, "thrusts: null pointer");
    assert_eq!(thrusts, [-1.0; 6], "a refused call wrote its output");
    let s = unsafe { hexa_mpc_rotor_failed(mpc, 7) };
    refused(
        s,
        HexaStatus::HexaInvalidArgument,
        "rotor: 7: must be within 1..6",
    );
    let s = unsafe { hexa_mpc_rotor_failed(mpc, 0) };
    refused(s, HexaStatus::HexaInvalidArgument, "rotor: 0");
    let wind = HexaDisturbance {
        wind: [1.0, f64::NAN, 0.0],
        ..Default::default()
    };
    let s = unsafe { hexa_mpc_set_disturbance(mpc, &wind) };
    refused(s, HexaStatus::HexaInvalidArgument, "disturbance.wind[1]");
    let s = unsafe { hexa_mpc_prepare(null_mut(), 0.0) };
    refused(s, HexaStatus::HexaNullArgument, "mpc: null pointer");

    // Settings out of range, by field.
    let mut model = null_mut();
    ok(unsafe { hexa_model_default(&mut model) });
    let settings = default_settings();
    let point = [0.0, 0.0, 5.0];
    let reference = hold(&point, 0.0);
    let mut m = null_mut();
    let wrong = HexaMpcSettings {
        solver: 9,
        ..settings
    };
    let s = unsafe { hexa_mpc_new(model, &wrong, &reference, &mut m) };
    refused(s, HexaStatus::HexaInvalidArgument, "settings.solver: 9");
    let wrong = HexaMpcSettings {
        horizon: 0,
        ..settings
    };
    let s = unsafe { hexa_mpc_new(model, &wrong, &reference, &mut m) };
    refused(s, HexaStatus::HexaInvalidArgument, "horizon");
    let mut q = settings.q;
    q[2] = -1.0;
    let wrong = HexaMpcSettings { q, ..settings };
    let s = unsafe { hexa_mpc_new(model, &wrong, &reference, &mut m) };
    refused(s, HexaStatus::HexaInvalidArgument, "settings.q[2]: -1");
    let none = HexaWaypoints {
        count: 0,
        ..reference
    };
    let s = unsafe { hexa_mpc_new(model, &settings, &none, &mut m) };
    refused(s, HexaStatus::HexaInvalidArgument, "reference.count: 0");
    let two = [0.0, 0.0, 5.0, 1.0, 0.0, 5.0];
    let backwards = [1.0, 0.5];
    let path = HexaWaypoints {
        times: backwards.as_ptr(),
        positions: two.as_ptr(),
        count: 2,
        yaw: 0.0,
    };
    let s = unsafe { hexa_mpc_new(model, &settings, &path, &mut m) };
    refused(s, HexaStatus::HexaInvalidArgument, "trajectory.times");
    assert!(m.is_null());

    // An EKF needs sensors; a fix needs a known kind.
    let mut ekf = null_mut();
    let s = unsafe { hexa_ekf_from_problem(problem, &mut ekf) };
    refused(s, HexaStatus::HexaInvalidArgument, "estimator.kind");
    let mut out = 0.0;
    let s = unsafe { hexa_thrust_to_command(3.0, 8.0, 1.5, &mut out) };
    refused(s, HexaStatus::HexaInvalidArgument, "THR_MDL_FAC");
    assert_eq!(out, 0.0);

    unsafe {
        hexa_mpc_free(mpc);
        hexa_model_free(model);
        hexa_problem_free(problem);
        // Null is ignored, as free(NULL) is.
        hexa_mpc_free(null_mut());
        hexa_problem_free(null_mut());
    }
}

/// The MPC built from settings holds a point: from 0.5 m off, within 0.5 mm in 3 s
/// (measured 0.07 mm), on the closed-form hover thrust `m g / 6` to 2e-4 N at the end,
/// with every step solved.
#[test]
fn an_mpc_from_settings_holds_a_point_on_the_hover_thrust() {
    let mut model = null_mut();
    ok(unsafe { hexa_model_default(&mut model) });
    let mut hovers = [0.0; 6];
    ok(unsafe { hexa_model_hover_thrusts(model, hovers.as_mut_ptr()) });
    let p = hexa_model::VehicleParams::default();
    assert!(hovers.iter().all(|h| (h - p.m * p.g / 6.0).abs() < 1e-12));
    let hover = hovers[0];
    for solver in [HEXA_SOLVER_CLARABEL, HEXA_SOLVER_RICCATI] {
        let settings = HexaMpcSettings {
            solver,
            max_tilt: 0.5,
            ..default_settings()
        };
        let point = [1.0, -2.0, 5.0];
        let reference = hold(&point, 0.3);
        let mut mpc = null_mut();
        ok(unsafe { hexa_mpc_new(model, &settings, &reference, &mut mpc) });
        let mut n = 0;
        ok(unsafe { hexa_mpc_horizon(mpc, &mut n) });
        assert_eq!(n, 20);
        // A plant on the default vehicle, stepped by hand with the model (RK4 at 2 ms).
        let mut x = [0.0; 12];
        x[..3].copy_from_slice(&[1.5, -2.0, 5.0]);
        x[8] = 0.3;
        let mut u = [0.0; 6];
        let mut stats = std::mem::MaybeUninit::<HexaStepStats>::uninit();
        for k in 0..150 {
            let t = k as f64 * 0.02;
            ok(unsafe { hexa_mpc_step(mpc, t, x.as_ptr(), u.as_mut_ptr(), stats.as_mut_ptr()) });
            let st = unsafe { stats.assume_init() };
            assert_eq!(st.qp_status, HexaQpStatus::HexaQpSolved, "step {k}");
            assert_eq!(st.fallback, HexaFallback::HexaFallbackNone);
            assert!(u
                .iter()
                .all(|&t| (p.t_min - 1e-9..=p.t_max + 1e-9).contains(&t)));
            for _ in 0..10 {
                x = rk4(model, &x, &u, 0.002);
            }
        }
        let off = ((x[0] - 1.0).powi(2) + (x[1] + 2.0).powi(2) + (x[2] - 5.0).powi(2)).sqrt();
        assert!(off < 5e-4, "solver {solver}: {off} m off after 3 s"); // measured 6.9e-5
        assert!((x[8] - 0.3).abs() < 1e-3, "yaw {}", x[8]);
        for t in u {
            // Measured 3.5e-5 N (the drag of the last of the approach).
            assert!(
                (t - hover).abs() < 2e-4,
                "solver {solver}: {u:?} against hover {hover}"
            );
        }
        let mut plan_x = vec![f64::NAN; 21 * 12];
        let mut plan_u = vec![f64::NAN; 20 * 6];
        ok(unsafe { hexa_mpc_plan(mpc, plan_x.as_mut_ptr(), plan_u.as_mut_ptr()) });
        assert!(plan_x.iter().chain(&plan_u).all(|v| v.is_finite()));
        // The plan's first thrusts are the command flown.
        assert_eq!(&plan_u[..6], &u);
        unsafe { hexa_mpc_free(mpc) };
    }
    unsafe { hexa_model_free(model) };
}

fn f(model: *const HexaModel, x: &[f64; 12], u: &[f64; 6]) -> [f64; 12] {
    let mut dx = [0.0; 12];
    ok(unsafe { hexa_model_f(model, x.as_ptr(), u.as_ptr(), null(), dx.as_mut_ptr()) });
    dx
}

fn rk4(model: *const HexaModel, x: &[f64; 12], u: &[f64; 6], h: f64) -> [f64; 12] {
    let add = |a: &[f64; 12], b: &[f64; 12], s: f64| std::array::from_fn(|i| a[i] + s * b[i]);
    let k1 = f(model, x, u);
    let k2 = f(model, &add(x, &k1, h / 2.0), u);
    let k3 = f(model, &add(x, &k2, h / 2.0), u);
    let k4 = f(model, &add(x, &k3, h), u);
    std::array::from_fn(|i| x[i] + h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]))
}

/// `f` is zero in hover at the hover thrust; the Jacobians, row-major, agree with central
/// differences of `f` itself to 1e-6 (relative to the entry's scale) at a tilted, moving,
/// windy point.
#[test]
fn the_model_agrees_with_closed_form_hover_and_finite_differences() {
    let mut model = null_mut();
    ok(unsafe { hexa_model_default(&mut model) });
    let mut hover = [0.0; 6];
    ok(unsafe { hexa_model_hover_thrusts(model, hover.as_mut_ptr()) });
    let mut x = [0.0; 12];
    x[2] = 5.0;
    let dx = f(model, &x, &hover);
    assert!(dx.iter().all(|v| v.abs() < 1e-12), "{dx:?}");

    let x = [
        0.3, -0.2, 4.0, 1.2, -0.7, 0.3, 0.2, -0.15, 0.8, 0.3, -0.2, 0.1,
    ];
    let u = [5.0, 6.5, 7.0, 4.2, 5.5, 6.1];
    let d = HexaDisturbance {
        wind: [2.0, -1.0, 0.5],
        force: [0.5, 0.0, -1.0],
        moment: [0.0, 0.02, 0.0],
    };
    let (mut a, mut b) = ([0.0; 144], [0.0; 72]);
    ok(unsafe {
        hexa_model_jacobians(
            model,
            x.as_ptr(),
            u.as_ptr(),
            &d,
            a.as_mut_ptr(),
            b.as_mut_ptr(),
        )
    });
    let fd = |x: &[f64; 12], u: &[f64; 6]| {
        let mut out = [0.0; 12];
        ok(unsafe { hexa_model_f(model, x.as_ptr(), u.as_ptr(), &d, out.as_mut_ptr()) });
        out
    };
    let h = 1e-6;
    for j in 0..12 {
        let (mut xp, mut xm) = (x, x);
        xp[j] += h;
        xm[j] -= h;
        let (fp, fm) = (fd(&xp, &u), fd(&xm, &u));
        for i in 0..12 {
            let num = (fp[i] - fm[i]) / (2.0 * h);
            assert!(
                (a[i * 12 + j] - num).abs() < 1e-6 * (1.0 + num.abs()),
                "A[{i}][{j}]"
            );
        }
    }
    for j in 0..6 {
        let (mut up, mut um) = (u, u);
        up[j] += h;
        um[j] -= h;
        let (fp, fm) = (fd(&x, &up), fd(&x, &um));
        for i in 0..12 {
            let num = (fp[i] - fm[i]) / (2.0 * h);
            assert!(
                (b[i * 6 + j] - num).abs() < 1e-6 * (1.0 + num.abs()),
                "B[{i}][{j}]"
            );
        }
    }
    unsafe { hexa_model_free(model) };
}

/// PX4's model `T/T_max = f s² + (1 − f) s`, its inverse through the interface.
#[test]
fn the_thrust_curve_is_px4s() {
    for factor in [0.0, 0.25, 0.6, 1.0] {
        for s in [0.0, 0.1, 0.37, 0.8, 1.0] {
            let thrust = 9.0 * (factor * s * s + (1.0 - factor) * s);
            let (mut got_s, mut got_t) = (f64::NAN, f64::NAN);
            ok(unsafe { hexa_thrust_to_command(thrust, 9.0, factor, &mut got_s) });
            ok(unsafe { hexa_command_to_thrust(s, 9.0, factor, &mut got_t) });
            assert!((got_s - s).abs() < 1e-12, "f {factor}: {got_s} against {s}");
            assert!((got_t - thrust).abs() < 1e-12);
        }
    }
}

/// The LQR from a problem and from weights both hold the hover point: from 0.4 m off,
/// within 0.02 mm in 4 s (measured 0.002 mm).
#[test]
fn the_lqr_holds_hover_from_a_problem_and_from_weights() {
    let problem = parse(HOVER);
    let mut from_problem = null_mut();
    ok(unsafe { hexa_lqr_from_problem(problem, &mut from_problem) });
    let mut model = null_mut();
    ok(unsafe { hexa_model_from_problem(problem, &mut model) });
    let settings = default_settings();
    let point = [0.0, 0.0, 5.0];
    let reference = hold(&point, 0.0);
    let mut from_weights = null_mut();
    ok(unsafe {
        hexa_lqr_new(
            model,
            settings.q.as_ptr(),
            settings.r.as_ptr(),
            0.02,
            &reference,
            &mut from_weights,
        )
    });
    for lqr in [from_problem, from_weights] {
        let mut x = [0.0; 12];
        x[..3].copy_from_slice(&[0.3, -0.2, 4.8]);
        let mut u = [0.0; 6];
        for k in 0..200 {
            ok(unsafe {
                hexa_lqr_step(lqr, k as f64 * 0.02, x.as_ptr(), u.as_mut_ptr(), null_mut())
            });
            for _ in 0..10 {
                x = rk4(model, &x, &u, 0.002);
            }
        }
        let off = (x[0].powi(2) + x[1].powi(2) + (x[2] - 5.0).powi(2)).sqrt();
        assert!(off < 2e-5, "{off} m off after 4 s"); // measured 2.2e-6
        unsafe { hexa_lqr_free(lqr) };
    }
    unsafe {
        hexa_model_free(model);
        hexa_problem_free(problem);
    }
}

/// The EKF of a motion-capture problem fed from the C plant (its IMU: the true rates and
/// specific force; pose fixes at 100 Hz) while the MPC holds hover: its estimate follows
/// the truth to 0.05 mm (measured 0.008 mm) and its covariance is positive.
#[test]
fn the_ekf_follows_the_plant_it_is_fed() {
    let text = format!("{HOVER}\n[sensors]\npreset = \"mocap\"\n");
    let problem = parse(&text);
    let (mut ekf, mut mpc, mut plant) = (null_mut(), null_mut(), null_mut());
    ok(unsafe { hexa_ekf_from_problem(problem, &mut ekf) });
    ok(unsafe { hexa_mpc_from_problem(problem, &mut mpc) });
    ok(unsafe { hexa_plant_from_problem(problem, &mut plant) });
    let s = unsafe { hexa_ekf_fix(ekf, 9, 0.0, 0.0, [0.0; 3].as_ptr()) };
    refused(s, HexaStatus::HexaInvalidArgument, "kind: 9");
    let mut x = [0.0; 12];
    let mut u = [0.0; 6];
    let mut est = std::mem::MaybeUninit::<HexaEstimate>::uninit();
    let mut accel = [0.0; 3];
    let mut worst: f64 = 0.0;
    for k in 0..150 {
        let t = k as f64 * 0.02;
        ok(unsafe { hexa_ekf_estimate(ekf, t, est.as_mut_ptr()) });
        let e = unsafe { est.assume_init() };
        ok(unsafe { hexa_plant_state(plant, x.as_mut_ptr()) });
        if t >= 1.0 {
            let err = (0..3)
                .map(|i| (e.state[i] - x[i]).powi(2))
                .sum::<f64>()
                .sqrt();
            worst = worst.max(err);
            assert!((0..12).all(|i| e.covariance[i * 12 + i] > 0.0));
        }
        ok(unsafe { hexa_mpc_step(mpc, t, e.state.as_ptr(), u.as_mut_ptr(), null_mut()) });
        ok(unsafe { hexa_ekf_command(ekf, t, u.as_ptr()) });
        for s in 1..=10 {
            ok(unsafe { hexa_plant_step(plant, u.as_ptr()) });
            let ts = t + s as f64 * 0.002;
            ok(unsafe { hexa_plant_state(plant, x.as_mut_ptr()) });
            ok(unsafe { hexa_plant_sense(plant, accel.as_mut_ptr(), null_mut()) });
            ok(unsafe { hexa_ekf_imu(ekf, ts, ts, x[9..].as_ptr(), accel.as_ptr()) });
            if s % 5 == 0 {
                ok(unsafe { hexa_ekf_fix(ekf, HEXA_FIX_POSITION, ts, ts, x.as_ptr()) });
                ok(unsafe { hexa_ekf_fix(ekf, HEXA_FIX_ATTITUDE, ts, ts, x[6..].as_ptr()) });
            }
        }
    }
    // Measured 7.9e-6 m (exact readings: what is left is the filter's own lag).
    assert!(worst < 5e-5, "estimate {worst} m off the truth");
    unsafe {
        hexa_ekf_free(ekf);
        hexa_mpc_free(mpc);
        hexa_plant_free(plant);
        hexa_problem_free(problem);
    }
}

/// What the header states of threads, checked by the compiler.
#[test]
fn handles_are_send_and_the_immutable_ones_sync() {
    fn send<T: Send>() {}
    fn sync<T: Sync>() {}
    send::<HexaMpc>();
    send::<HexaLqr>();
    send::<HexaEkf>();
    send::<HexaPlant>();
    sync::<HexaProblem>();
    sync::<HexaModel>();
}

/// `track`'s loop with its EKF, through the C interface: the plant, its simulated sensors
/// (each reading delivered when it arrives), the EKF and the MPC, as a C program would
/// write it, fly `track`'s flight on motion capture bit for bit.
#[test]
fn the_loop_with_sensors_and_the_ekf_through_the_interface_is_tracks() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let path = root.join("problems/figure8_mocap.toml");
    let want = hexa_sim::load(&path)
        .unwrap()
        .with_duration(4.0)
        .unwrap()
        .run(&mut |_, _| {})
        .unwrap();
    let text = std::fs::read_to_string(&path)
        .unwrap()
        .replace("duration = 24.0", "duration = 4.0");
    let problem = parse(&text);
    let (mut mpc, mut plant, mut sensors, mut ekf) =
        (null_mut(), null_mut(), null_mut(), null_mut());
    let mut info = HexaProblemInfo::default();
    unsafe {
        ok(hexa_problem_info(problem, &mut info));
        ok(hexa_mpc_from_problem(problem, &mut mpc));
        ok(hexa_plant_from_problem(problem, &mut plant));
        ok(hexa_sensors_from_problem(problem, &mut sensors));
        ok(hexa_ekf_from_problem(problem, &mut ekf));
    }
    let mut in_flight: Vec<HexaReading> = Vec::new();
    let mut buf = [HexaReading::default(); HEXA_MAX_READINGS];
    let mut sense = |t: f64, in_flight: &mut Vec<HexaReading>| {
        let mut n = 0;
        ok(unsafe { hexa_sensors_sample(sensors, t, plant, buf.as_mut_ptr(), buf.len(), &mut n) });
        in_flight.extend_from_slice(&buf[..n]);
        in_flight.retain(|r| {
            let arrived = r.arrives <= t + 1e-9;
            if arrived {
                ok(unsafe { hexa_ekf_reading(ekf, r) });
            }
            !arrived
        });
    };
    let mut d = HexaDisturbance::default();
    unsafe {
        ok(hexa_ekf_disturbance(ekf, &mut d));
        ok(hexa_mpc_set_disturbance(mpc, &d));
    }
    sense(0.0, &mut in_flight);
    let mut est = std::mem::MaybeUninit::<HexaEstimate>::uninit();
    let (mut x, mut u) = ([0.0; 12], [0.0; 6]);
    let per = info.steps_per_control;
    for k in 0..info.control_steps {
        let t = k as f64 / info.control_rate;
        unsafe {
            ok(hexa_mpc_prepare(mpc, t));
            ok(hexa_ekf_estimate(ekf, t, est.as_mut_ptr()));
            let e = est.assume_init();
            ok(hexa_mpc_feedback(
                mpc,
                e.state.as_ptr(),
                u.as_mut_ptr(),
                null_mut(),
            ));
            ok(hexa_plant_state(plant, x.as_mut_ptr()));
            ok(hexa_ekf_command(ekf, t, u.as_ptr()));
            ok(hexa_mpc_set_disturbance(mpc, &e.disturbance));
        }
        let row = &want.rows[k];
        assert_eq!(x, <[f64; 12]>::from(row.x), "state at step {k}");
        assert_eq!(u, <[f64; 6]>::from(row.thrusts), "command at step {k}");
        for s in 0..per {
            ok(unsafe { hexa_plant_step(plant, u.as_ptr()) });
            sense((k * per + s + 1) as f64 * info.plant_step, &mut in_flight);
        }
    }
    assert_eq!(info.control_steps, want.rows.len());
    // A reading of an unknown sensor, or with the wrong count, is refused by name.
    let mut bad = buf[0];
    bad.sensor = 9;
    refused(
        unsafe { hexa_ekf_reading(ekf, &bad) },
        HexaStatus::HexaInvalidArgument,
        "reading.sensor: 9",
    );
    bad.sensor = HEXA_SENSOR_POSITION;
    bad.count = 2;
    refused(
        unsafe { hexa_ekf_reading(ekf, &bad) },
        HexaStatus::HexaInvalidArgument,
        "reading.count: 2",
    );
    let mut n = 0;
    refused(
        unsafe { hexa_sensors_sample(sensors, 5.0, plant, buf.as_mut_ptr(), 3, &mut n) },
        HexaStatus::HexaInvalidArgument,
        "capacity: 3",
    );
    unsafe {
        hexa_ekf_free(ekf);
        hexa_sensors_free(sensors);
        hexa_plant_free(plant);
        hexa_mpc_free(mpc);
        hexa_problem_free(problem);
    }
}
