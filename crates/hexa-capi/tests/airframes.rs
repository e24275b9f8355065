//! Vehicles of other rotor counts through the C interface: a problem of 4 or 8 rotors
//! says its count, its model and reference have one thrust per rotor, and its MPC flies
//! it. Checked against closed-form hover, central differences of `f`, a plant integrated
//! here from `hexa_model_f`, and `track`'s own flight.

use std::ffi::CString;
use std::ptr::{null, null_mut};

use hexa_capi::*;

mod common;
use common::{last_error, ok, parse};

fn root() -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn load(file: &str) -> *mut HexaProblem {
    let path = CString::new(root().join(file).to_str().unwrap()).unwrap();
    let mut p = null_mut();
    ok(unsafe { hexa_problem_load(path.as_ptr(), &mut p) });
    p
}

fn refused(status: HexaStatus, says: &str) {
    assert_ne!(status, HexaStatus::HexaOk, "{says}: accepted");
    let msg = last_error();
    assert!(msg.contains(says), "{msg:?} does not say {says:?}");
}

/// The quad-X figure-8 without its turbulence (the plant's wind is then the mean wind,
/// which the integration below applies), for 3 s, by the Riccati backend.
fn quad_text() -> String {
    std::fs::read_to_string(root().join("problems/quad_x_figure8.toml"))
        .unwrap()
        .replace("duration = 24.0", "duration = 3.0")
        .replace("turbulence = 0.2", "turbulence = 0.0")
        .replace("horizon = 20", "horizon = 20\nsolver = \"riccati\"")
}

const WIND: HexaDisturbance = HexaDisturbance {
    wind: [2.0, 0.0, 0.0],
    force: [0.0; 3],
    moment: [0.0; 3],
};

fn f<const N: usize>(model: *const HexaModel, x: &[f64; 12], u: &[f64; N]) -> [f64; 12] {
    let mut dx = [0.0; 12];
    ok(unsafe { hexa_model_f(model, x.as_ptr(), u.as_ptr(), &WIND, dx.as_mut_ptr()) });
    dx
}

/// The problem says its count; its start is the closed-form hover of a symmetric quad
/// (m g / 4 on each rotor, the rest of the array zero); the model's f is zero there and
/// its B (12 × 4) is the central difference of f to 1e-6 of the entry's scale.
#[test]
fn a_quadrotor_problem_gives_four_thrusts_and_its_model() {
    let problem = load("problems/quad_x_figure8.toml");
    let mut info = HexaProblemInfo::default();
    ok(unsafe { hexa_problem_info(problem, &mut info) });
    assert_eq!(info.rotors, 4);
    // docs/model.md: the paper's 4 kg, g = 9.806 m/s².
    for (i, t) in info.initial_thrusts.iter().enumerate() {
        let want = if i < 4 { 4.0 * 9.806 / 4.0 } else { 0.0 };
        assert!((t - want).abs() < 1e-12, "initial_thrusts[{i}] = {t}");
    }
    let mut model = null_mut();
    ok(unsafe { hexa_model_from_problem(problem, &mut model) });
    let mut n = 0;
    ok(unsafe { hexa_model_rotor_count(model, &mut n) });
    assert_eq!(n, 4);
    let mut hover = [0.0; 4];
    ok(unsafe { hexa_model_hover_thrusts(model, hover.as_mut_ptr()) });
    assert_eq!(&hover, &info.initial_thrusts[..4]);
    let mut dx = [0.0; 12];
    ok(unsafe {
        hexa_model_f(
            model,
            info.initial_state.as_ptr(),
            hover.as_ptr(),
            null(),
            dx.as_mut_ptr(),
        )
    });
    assert!(dx.iter().all(|v| v.abs() < 1e-12), "{dx:?}");

    let x = [
        0.3, -0.2, 4.0, 1.2, -0.7, 0.3, 0.2, -0.15, 0.8, 0.3, -0.2, 0.1,
    ];
    let u = [9.0, 10.5, 8.7, 11.2];
    let mut b = [0.0; 48];
    ok(unsafe {
        hexa_model_jacobians(
            model,
            x.as_ptr(),
            u.as_ptr(),
            &WIND,
            null_mut(),
            b.as_mut_ptr(),
        )
    });
    let h = 1e-6;
    for j in 0..4 {
        let (mut up, mut um) = (u, u);
        up[j] += h;
        um[j] -= h;
        let (fp, fm) = (f(model, &x, &up), f(model, &x, &um));
        for i in 0..12 {
            let num = (fp[i] - fm[i]) / (2.0 * h);
            assert!(
                (b[i * 4 + j] - num).abs() < 1e-6 * (1.0 + num.abs()),
                "B[{i}][{j}]"
            );
        }
    }
    // The reference's four thrusts fly its states in the model with the told wind: f at
    // the reference against a central difference of its state (step 1e-4 s: truncation
    // about 1e-8 on the figure-8's derivatives), to 1e-6.
    let at = |t: f64| {
        let (mut xr, mut ur) = ([0.0; 12], [0.0; 4]);
        ok(unsafe { hexa_problem_reference(problem, t, xr.as_mut_ptr(), ur.as_mut_ptr()) });
        (xr, ur)
    };
    for t in [0.7, 2.3, 5.1] {
        let (xr, ur) = at(t);
        let dt = 1e-4;
        let (xp, xm) = (at(t + dt).0, at(t - dt).0);
        let fx = f(model, &xr, &ur);
        for i in 0..12 {
            let fd = (xp[i] - xm[i]) / (2.0 * dt);
            assert!(
                (fx[i] - fd).abs() < 1e-6,
                "t {t}: ẋ[{i}] {} against {fd}",
                fx[i]
            );
        }
    }
    unsafe {
        hexa_model_free(model);
        hexa_problem_free(problem);
    }
}

/// A C loop around a quad: the problem's MPC, a plant integrated here (RK4 of
/// `hexa_model_f`, the file's 2 ms steps, its wind), flies `track`'s flight over 3 s.
/// The two integrations sum in different orders (about 1e-15 a step); with the Riccati
/// backend's exact answers that stays 1e-13 (measured: states 9.8e-14, commands
/// 9.1e-14 N), bound 1e-11. (Clarabel's iterates carry it to 3e-7 N, within its
/// tolerance.)
#[test]
fn a_quadrotor_flies_through_the_interface_as_in_track() {
    let text = quad_text();
    let want = hexa_sim::parse_any("<quad>", &text, "quad").unwrap();
    let hexa_sim::AnyProblem::Four(want) = want else {
        panic!("a quad has four rotors")
    };
    let want = want.run(&mut |_, _| {}).unwrap();
    let problem = parse(&text);
    let (mut model, mut mpc) = (null_mut(), null_mut());
    let mut info = HexaProblemInfo::default();
    unsafe {
        ok(hexa_problem_info(problem, &mut info));
        ok(hexa_model_from_problem(problem, &mut model));
        ok(hexa_mpc_from_problem(problem, &mut mpc));
    }
    let mut x = info.initial_state;
    let mut u = [0.0; 4];
    let (mut worst_x, mut worst_u) = (0.0_f64, 0.0_f64);
    for (k, row) in want.rows.iter().enumerate() {
        let t = k as f64 / info.control_rate;
        ok(unsafe { hexa_mpc_step(mpc, t, x.as_ptr(), u.as_mut_ptr(), null_mut()) });
        worst_x = (0..12).fold(worst_x, |w, i| w.max((x[i] - row.x[i]).abs()));
        worst_u = (0..4).fold(worst_u, |w, i| w.max((u[i] - row.thrusts[i]).abs()));
        let h = info.plant_step;
        for _ in 0..info.steps_per_control {
            let add =
                |a: &[f64; 12], b: &[f64; 12], s: f64| std::array::from_fn(|i| a[i] + s * b[i]);
            let k1 = f(model, &x, &u);
            let k2 = f(model, &add(&x, &k1, h / 2.0), &u);
            let k3 = f(model, &add(&x, &k2, h / 2.0), &u);
            let k4 = f(model, &add(&x, &k3, h), &u);
            x = std::array::from_fn(|i| {
                x[i] + h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
            });
        }
    }
    assert_eq!(want.rows.len(), info.control_steps);
    assert!(worst_x < 1e-11, "states differ by {worst_x}");
    assert!(worst_u < 1e-11, "commands differ by {worst_u}");
    unsafe {
        hexa_mpc_free(mpc);
        hexa_model_free(model);
        hexa_problem_free(problem);
    }
}

/// An octo's MPC from its problem, stepped on the states `track` logged and told the
/// file's rotor failure at the step it falls on (8 s), commands `track`'s eight thrusts
/// bit for bit; its plan has eight thrusts a stage, the first stage's the command.
#[test]
fn an_octocopters_mpc_commands_what_track_flew() {
    let path = root().join("problems/octo_two_failures.toml");
    let hexa_sim::AnyProblem::Eight(want) = hexa_sim::load_any(&path).unwrap() else {
        panic!("an octo has eight rotors")
    };
    let want = want
        .with_duration(8.4)
        .unwrap()
        .run(&mut |_, _| {})
        .unwrap();
    let problem = load("problems/octo_two_failures.toml");
    let (mut mpc, mut horizon) = (null_mut(), 0);
    let mut info = HexaProblemInfo::default();
    unsafe {
        ok(hexa_problem_info(problem, &mut info));
        ok(hexa_mpc_from_problem(problem, &mut mpc));
        ok(hexa_mpc_horizon(mpc, &mut horizon));
    }
    assert_eq!(info.rotors, 8);
    let mut u = [0.0; 8];
    let mut plan_u = vec![0.0; horizon * 8];
    for (k, row) in want.rows.iter().enumerate() {
        if k == 400 {
            ok(unsafe { hexa_mpc_rotor_failed(mpc, 1) });
        }
        let x: [f64; 12] = row.x.into();
        let t = k as f64 / info.control_rate;
        // As track steps it: prepared before the state is measured.
        ok(unsafe { hexa_mpc_prepare(mpc, t) });
        ok(unsafe { hexa_mpc_feedback(mpc, x.as_ptr(), u.as_mut_ptr(), null_mut()) });
        assert_eq!(u, <[f64; 8]>::from(row.thrusts), "command at step {k}");
    }
    assert_eq!(u[0], 0.0, "rotor 1 failed at 8 s");
    ok(unsafe { hexa_mpc_plan(mpc, null_mut(), plan_u.as_mut_ptr()) });
    // The command is the plan's first stage within the rotors' limits (the failed rotor's
    // planned thrust, zero to the QP's tolerance, flown as 0).
    for (planned, flown) in plan_u[..8].iter().zip(&u) {
        assert_eq!(planned.clamp(0.0, 13.0), *flown);
    }
    unsafe {
        hexa_mpc_free(mpc);
        hexa_problem_free(problem);
    }
}

/// What takes six rotors only refuses another count by name, and a rotor past the count
/// is refused by number.
#[test]
fn what_takes_six_rotors_refuses_another_count_by_name() {
    let problem = load("problems/quad_x_figure8.toml");
    let (mut plant, mut ekf, mut sensors, mut mpc, mut model) =
        (null_mut(), null_mut(), null_mut(), null_mut(), null_mut());
    unsafe {
        refused(
            hexa_plant_from_problem(problem, &mut plant),
            "hexa_plant_from_problem: the problem's vehicle has 4 rotors",
        );
        refused(
            hexa_ekf_from_problem(problem, &mut ekf),
            "hexa_ekf_from_problem: the problem's vehicle has 4 rotors",
        );
        refused(
            hexa_sensors_from_problem(problem, &mut sensors),
            "hexa_sensors_from_problem: the problem's vehicle has 4 rotors",
        );
        ok(hexa_model_from_problem(problem, &mut model));
        let settings = common::default_settings();
        let point = [0.0, 0.0, 5.0];
        let hold = common::hold(&point, 0.0);
        refused(
            hexa_mpc_new(model, &settings, &hold, &mut mpc),
            "hexa_mpc_new: the model has 4 rotors",
        );
        assert!(mpc.is_null() && plant.is_null() && ekf.is_null() && sensors.is_null());
        ok(hexa_mpc_from_problem(problem, &mut mpc));
        refused(
            hexa_mpc_rotor_failed(mpc, 5),
            "rotor: 5: must be within 1..4",
        );
        ok(hexa_mpc_rotor_failed(mpc, 4));
        hexa_mpc_free(mpc);
        hexa_model_free(model);
        hexa_problem_free(problem);
    }
}
