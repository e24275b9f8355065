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
    for entry in std::fs::read_dir(problems_dir()).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "toml") {
            let p = load(&path).unwrap_or_else(|e| panic!("{e}"));
            assert_eq!(p.name, path.file_stem().unwrap().to_string_lossy());
            hexa_sim::build_controller(&p).unwrap();
            n += 1;
        }
    }
    assert!(n >= 8, "only {n} problem files");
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
    let p = load(&problems_dir().join("figure8.toml")).unwrap();
    for k in [0usize, 1, 17, 199] {
        let (a, ra) = hexa_sim::sweep::sample(&p, k);
        let (b, rb) = hexa_sim::sweep::sample(&p, k);
        assert_eq!(ra.csv_row(), rb.csv_row());
        assert_eq!(a.disturbance, b.disturbance);
        assert!((0.0..=4.0).contains(&ra.wind_speed));
        assert!((0.9..=1.1).contains(&ra.mass_scale));
        assert!((a.vehicle.params.m - 4.0 * ra.mass_scale).abs() < 1e-12);
        // The controller's model is not scaled: that is the point of the sweep.
        assert_eq!(a.controller_vehicle.params.m, 4.0);
    }
    let (_, r0) = hexa_sim::sweep::sample(&p, 0);
    let (_, r1) = hexa_sim::sweep::sample(&p, 1);
    assert_ne!(r0.csv_row(), r1.csv_row());
    let e = parse("x.toml", "[sim]\nduration = 1.0\n[trajectory]\nkind = \"hover\"\nposition = [0.0, 0.0, 1.0]\n[sweep]\nmass_scale = [1.2, 0.9]\n", "x").unwrap_err();
    assert_eq!(
        (e.key.as_str(), e.line),
        ("sweep.mass_scale", Some(7)),
        "{e}"
    );
}
