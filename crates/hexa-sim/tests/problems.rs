//! Problem files: every shipped file loads; each kind of bad input gets a one-line error
//! naming the file, the key and the line.

use std::path::PathBuf;

use hexa_sim::{load, parse};

fn problems_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../problems")
}

#[test]
fn every_shipped_problem_loads_and_builds_its_controller() {
    let mut n = 0;
    let files = std::fs::read_dir(problems_dir())
        .unwrap()
        .chain(std::fs::read_dir(problems_dir().join("robustness")).unwrap());
    for entry in files {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "toml") {
            let any = hexa_sim::load_any(&path).unwrap_or_else(|e| panic!("{e}"));
            hexa_sim::with_problem!(any, p => {
                assert_eq!(p.name(), path.file_stem().unwrap().to_string_lossy());
                p.build_controller().unwrap();
            });
            n += 1;
        }
    }
    assert!(n >= 18, "only {n} problem files");
}

const GOOD: &str = r#"
[sim]
duration = 2.0

[trajectory]
kind = "figure8"
center = [0.0, 0.0, 5.0]
size = [3.0, 1.5]
period = 12.0
"#;

/// (what is wrong, text, expected key, expected line, words the message must contain)
fn bad_cases() -> Vec<(
    &'static str,
    String,
    &'static str,
    Option<usize>,
    &'static str,
)> {
    vec![
        ("unknown top-level key", format!("{GOOD}\n[controler]\nkind = \"mpc\"\n"), "controler", Some(11), "unknown field `controler`"),
        ("misspelt nested key", format!("{GOOD}\n[vehicle]\nmass = 4.0\n"), "vehicle.mass", Some(12), "unknown field `mass`"),
        ("wrong type", format!("{GOOD}\n[controller]\nhorizon = \"twenty\"\n"), "controller.horizon", Some(12), "invalid type"),
        ("negative mass", format!("{GOOD}\n[vehicle]\nm = -1.0\n"), "vehicle.m", Some(12), "must be positive"),
        ("zero inertia", format!("{GOOD}\n[vehicle]\njz = 0.0\n"), "vehicle.jz", Some(12), "must be positive"),
        ("nan", format!("{GOOD}\n[disturbance]\nwind = [nan, 0.0, 0.0]\n"), "disturbance.wind", Some(12), "finite"),
        ("infinity", "[sim]\nduration = inf\n[trajectory]\nkind = \"hover\"\nposition = [0.0, 0.0, 1.0]\n".into(), "sim.duration", Some(2), "positive finite"),
        ("rotor out of range", format!("{GOOD}\n[[events]]\nat = 1.0\nrotor_failure = 7\n"), "events.0.rotor_failure", Some(13), "within 1..6"),
        ("rotor zero", format!("{GOOD}\n[[events]]\nat = 1.0\nwind = [1.0, 0.0, 0.0]\n\n[[events]]\nat = 2.0\nrotor_failure = 0\n"), "events.1.rotor_failure", Some(17), "within 1..6"),
        ("key of another kind", format!("{GOOD}radius = 2.0\n"), "trajectory.radius", Some(10), "not used by kind \"figure8\""),
        ("missing required key", "[sim]\nduration = 1.0\n[trajectory]\nkind = \"circle\"\ncenter = [0.0, 0.0, 1.0]\nperiod = 3.0\n".into(), "trajectory.radius", None, "required"),
        ("rate not a multiple of dt", format!("{GOOD}\n[controller]\nrate = 33.0\n"), "controller.rate", Some(12), "whole number of plant steps"),
        ("horizon zero", format!("{GOOD}\n[controller]\nhorizon = 0\n"), "controller.horizon", Some(12), "between 1 and"),
        ("absurd horizon", format!("{GOOD}\n[controller]\nhorizon = 100000000\n"), "controller.horizon", Some(12), "between 1 and"),
        ("hours of MPC work", GOOD.replace("duration = 2.0", "duration = 3000.0") + "\n[controller]\nhorizon = 900\n", "controller.horizon", Some(12), "stage-steps"),
        ("absurd duration", GOOD.replace("duration = 2.0", "duration = 1e9"), "sim.duration", Some(3), "limit"),
        ("too many plant steps", GOOD.replace("duration = 2.0", "duration = 3000.0\ndt = 1e-6"), "sim.dt", Some(4), "plant steps"),
        ("unknown kind", GOOD.replace("\"figure8\"", "\"figure9\""), "trajectory.kind", Some(6), "unknown variant"),
        ("unknown solver", format!("{GOOD}\n[controller]\nsolver = \"gurobi\"\n"), "controller.solver", Some(12), "unknown variant"),
        ("weights of wrong length", format!("{GOOD}\n[controller.weights]\nthrust = [1.0, 2.0]\n"), "controller.weights.thrust", Some(12), "one number or 6"),
        ("events out of order", format!("{GOOD}\n[[events]]\nat = 2.0\nwind = [1.0, 0.0, 0.0]\n[[events]]\nat = 1.0\nwind = [0.0, 0.0, 0.0]\n"), "events.1.at", Some(15), "time order"),
        ("malformed toml", "[sim\nduration = 1.0\n".into(), "", Some(1), ""),
        ("empty file", String::new(), "", None, "missing field `sim`"),
        ("open-loop without inputs", format!("{GOOD}\n[controller]\nkind = \"open-loop\"\n"), "controller.open_loop", Some(11), "needs [controller.open_loop]"),
        ("start underground", format!("{GOOD}\n[initial]\nposition = [0.0, 0.0, -1.0]\n"), "initial.position", Some(12), "below the ground"),
        ("unknown sensor preset", format!("{GOOD}\n[sensors]\npreset = \"vicon\"\n"), "sensors.preset", Some(12), "unknown preset"),
        ("misspelt sensor key", format!("{GOOD}\n[sensors]\npreset = \"mocap\"\n[sensors.position]\nsigmas = 0.1\n"), "sensors.position.sigmas", Some(14), "unknown field `sigmas`"),
        ("sensor rate not dividing the IMU's", format!("{GOOD}\n[sensors]\npreset = \"mocap\"\n[sensors.position]\nrate = 300.0\n"), "sensors.position.rate", Some(14), "must divide the IMU rate"),
        ("latency not whole IMU periods", format!("{GOOD}\n[sensors]\npreset = \"gnss_imu\"\n[sensors.baro]\nlatency = 0.003\n"), "sensors.baro.latency", Some(14), "whole number of IMU periods"),
        ("sensor table without a preset, incomplete", format!("{GOOD}\n[sensors.imu]\n[sensors.position]\nrate = 10.0\n"), "sensors.position.sigma", Some(12), "missing"),
        ("no IMU", format!("{GOOD}\n[sensors.position]\nrate = 10.0\nsigma = 0.01\n"), "sensors.imu", None, "IMU"),
        ("negative noise", format!("{GOOD}\n[sensors]\npreset = \"mocap\"\n[sensors.attitude]\nsigma = [0.001, -0.001, 0.001]\n"), "sensors.attitude.sigma", Some(14), "positive"),
        ("unknown estimator", format!("{GOOD}\n[sensors]\npreset = \"mocap\"\n[estimator]\nkind = \"ukf\"\n"), "estimator.kind", Some(14), "unknown estimator"),
        ("estimator without sensors", format!("{GOOD}\n[estimator]\nkind = \"ekf\"\n"), "estimator", Some(11), "needs [sensors]"),
        ("estimator rate not dividing", format!("{GOOD}\n[sensors]\npreset = \"mocap\"\n[estimator]\nrate = 300.0\n"), "estimator.rate", Some(14), "divide the IMU rate"),
        ("outage of a sensor that is not one", format!("{GOOD}\n[sensors]\npreset = \"mocap\"\n[[events]]\nat = 1.0\nsensor_outage = \"gps\"\n"), "events.0.sensor_outage", Some(15), "not a sensor"),
        ("deadline shorter than an iteration", format!("{GOOD}\n[controller]\nsolver = \"riccati\"\ndeadline = 1e-4\n"), "controller.deadline", Some(13), "shorter than one iteration"),
        ("negative deadline", format!("{GOOD}\n[controller]\ndeadline = -1e-3\n"), "controller.deadline", Some(12), "positive finite"),
        ("iteration time without a deadline", format!("{GOOD}\n[controller]\niteration_time = 1e-4\n"), "controller.iteration_time", Some(12), "set deadline"),
        ("zero iteration time", format!("{GOOD}\n[controller]\ndeadline = 1e-3\niteration_time = 0.0\n"), "controller.iteration_time", Some(13), "positive finite"),
        ("outage without sensors", format!("{GOOD}\n[[events]]\nat = 1.0\nsensor_outage = \"position\"\n"), "events.0", Some(11), "needs [sensors]"),
    ]
}

#[test]
fn each_bad_input_gets_one_line_naming_file_key_and_line() {
    for (what, text, key, line, words) in bad_cases() {
        let e = match parse("bad.toml", &text, "bad") {
            Ok(_) => panic!("{what}: accepted"),
            Err(e) => e,
        };
        let msg = e.to_string();
        assert!(!msg.contains('\n'), "{what}: more than one line: {msg}");
        assert!(msg.starts_with("bad.toml"), "{what}: {msg}");
        assert_eq!(e.key, key, "{what}: {msg}");
        if line.is_some() {
            assert_eq!(e.line, line, "{what}: {msg}");
        }
        assert!(msg.contains(words), "{what}: {msg}");
    }
}

#[test]
fn missing_and_binary_files_are_refused() {
    let e = load(std::path::Path::new("/nonexistent/x.toml"))
        .unwrap_err()
        .to_string();
    assert!(e.starts_with("/nonexistent/x.toml: cannot read"), "{e}");
    let dir = std::env::temp_dir().join(format!("hexa-sim-bin-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let f = dir.join("garbage.toml");
    std::fs::write(&f, [0xff, 0xfe, 0x00, 0x41, 0x9c]).unwrap();
    let e = load(&f).unwrap_err().to_string();
    assert!(e.contains("not UTF-8"), "{e}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn sweep_draws_depend_on_the_index_alone_and_stay_in_range() {
    let sw = hexa_sim::sweep::load(&problems_dir().join("figure8.toml")).unwrap();
    for k in [0usize, 1, 17, 199] {
        let (a, ra) = sw.sample(k).unwrap();
        let (b, rb) = sw.sample(k).unwrap();
        assert_eq!(ra.csv_row(), rb.csv_row());
        assert_eq!(a.scenario().disturbance(), b.scenario().disturbance());
        assert!((0.0..=4.0).contains(&ra.wind_speed));
        assert!((0.9..=1.1).contains(&ra.mass_scale));
        assert!((a.scenario().vehicle().params.m - 4.0 * ra.mass_scale).abs() < 1e-12);
        // The controller's model is not scaled: that is the point of the sweep.
        assert_eq!(a.controller_vehicle().params.m, 4.0);
    }
    let (_, r0) = sw.sample(0).unwrap();
    let (_, r1) = sw.sample(1).unwrap();
    assert_ne!(r0.csv_row(), r1.csv_row());
    let e = hexa_sim::sweep::parse("x.toml", "[sim]\nduration = 1.0\n[trajectory]\nkind = \"hover\"\nposition = [0.0, 0.0, 1.0]\n[sweep]\nmass_scale = [1.2, 0.9]\n", "x").unwrap_err();
    assert_eq!(
        (e.key.as_str(), e.line),
        ("sweep.mass_scale", Some(7)),
        "{e}"
    );
}

#[test]
fn overrides_go_through_the_checks_in_either_order() {
    let p = load(&problems_dir().join("figure8.toml")).unwrap();
    // 900 stages at 50 Hz over 3000 s is 1.35e8 stage-steps: refused whichever is set last.
    let e = p
        .clone()
        .with_duration(3000.0)
        .unwrap()
        .with_horizon(900)
        .unwrap_err();
    assert_eq!(e.field, "controller.horizon");
    assert!(e.reason.contains("stage-steps"), "{}", e.reason);
    let e = p
        .clone()
        .with_horizon(900)
        .unwrap()
        .with_duration(3000.0)
        .unwrap_err();
    assert!(e.reason.contains("stage-steps"), "{}", e.reason);
    // An LQR has no horizon to pay for; switching back to the MPC is checked again.
    let lqr = p
        .clone()
        .with_controller_kind(hexa_control::ControllerKind::Lqr)
        .unwrap()
        .with_duration(3000.0)
        .unwrap()
        .with_horizon(900)
        .unwrap();
    assert!(lqr
        .with_controller_kind(hexa_control::ControllerKind::Mpc)
        .is_err());
    for h in [0, 1001] {
        assert_eq!(p.clone().with_horizon(h).unwrap_err().field, "horizon");
    }
    for d in [0.0, -1.0, f64::NAN, 3601.0] {
        assert_eq!(
            p.clone().with_duration(d).unwrap_err().field,
            "sim.duration"
        );
    }
    let e = p
        .clone()
        .with_controller_kind(hexa_control::ControllerKind::OpenLoop)
        .unwrap_err();
    assert_eq!(e.field, "controller.kind");
}

#[test]
fn a_closed_loop_is_built_without_a_file_and_refuses_hours_of_work() {
    use hexa_control::{FlatnessReference, Mpc, MpcConfig, Trajectory, Weights};
    use hexa_model::{Model, State, Vehicle};
    let mut x0 = State::zeros();
    x0[2] = 3.0;
    let sc = hexa_sim::Scenario::new(Vehicle::default(), x0, 3600.0).unwrap();
    let model = Model::default();
    let hover = Trajectory::Hover {
        position: nalgebra::Vector3::new(0.0, 0.0, 3.0),
        yaw: 0.0,
    };
    let r = FlatnessReference::new(hover, model.clone(), nalgebra::Vector3::zeros());
    let cfg = MpcConfig::new(200, 0.02, Weights::interface_defaults()).unwrap();
    let mut mpc = Mpc::new(model, r, cfg).unwrap();
    // 200 stages × 180 000 steps = 3.6e7 stage-steps > 2.5e7.
    let e = hexa_sim::Simulation::new(&sc, &mut mpc).err().unwrap();
    assert_eq!(e.field, "controller.horizon");
    let sc = sc.with_duration(0.5).unwrap();
    let out = hexa_sim::Simulation::new(&sc, &mut mpc)
        .unwrap()
        .run(&mut |_, _| {});
    assert_eq!(out.summary.steps, 25);
    assert_eq!(out.summary.horizon, Some(200));
    // At rest on a hover reference the loop holds it to round-off.
    assert!(out.summary.max_position_error_m < 1e-9, "{:?}", out.summary);
    // Bad scenarios name their setting.
    let mut under = x0;
    under[2] = -0.1;
    assert_eq!(
        hexa_sim::Scenario::new(Vehicle::default(), under, 1.0)
            .unwrap_err()
            .field,
        "initial.position"
    );
    let e = sc.clone().with_timing(0.002, 33.0).unwrap_err();
    assert_eq!(e.field, "controller.rate");
    let bad = hexa_sim::Event {
        at: 1.0,
        kind: hexa_sim::EventKind::RotorFailure(6),
    };
    assert_eq!(
        sc.with_events(vec![bad]).unwrap_err().field,
        "events.0.rotor_failure"
    );
}

#[test]
fn a_numerically_singular_waypoint_schedule_is_an_error_not_a_panic() {
    // Two times 1e-300 s apart at 1e6 s: increasing in f64, but the segment's Hermite
    // system (powers of the gap up to 7) underflows to singular.
    let text = "[sim]\nduration = 1.0\n[trajectory]\nkind = \"waypoints\"\npoints = [[0.0, 0.0, 1.0], [1.0, 0.0, 1.0]]\ntimes = [0.0, 1e-300]\n";
    let e = parse("w.toml", text, "w").unwrap_err();
    assert_eq!(e.key, "trajectory.times", "{e}");
    assert!(e.message.contains("singular"), "{e}");
}

#[test]
fn sweep_scalings_that_break_the_plant_are_refused_when_loaded() {
    let text = std::fs::read_to_string(problems_dir().join("figure8.toml"))
        .unwrap()
        .replace("mass_scale = [0.9, 1.1]", "mass_scale = [0.5, 10.0]")
        + "\n[vehicle]\nm = 1.5e307\n";
    // The problem alone is valid (10 % heavier would still be)...
    assert!(parse("s.toml", &text, "s").is_ok());
    // ...but ten times heavier is not, and the sweep says so before any run.
    let e = hexa_sim::sweep::parse("s.toml", &text, "s").unwrap_err();
    assert_eq!(
        (e.key.as_str(), e.line),
        ("sweep.mass_scale", Some(40)),
        "{e}"
    );
    assert!(e.message.contains("mass scale 10"), "{e}");
    // Within range it loads, and every run samples.
    let ok = text.replace("mass_scale = [0.5, 10.0]", "mass_scale = [0.5, 1.1]");
    let sw = hexa_sim::sweep::parse("s.toml", &ok, "s").unwrap();
    for k in 0..20 {
        assert!(sw.sample(k).is_ok());
    }
}
