//! `[initial] from = "reference"`: the run starts on the reference (its state and thrusts
//! at t0) instead of hovering at rest while the reference already moves, so there is no
//! catch-up: the figure-8 is tracked to a third of a millimetre from the first step.

use hexa_sim::{parse, ProblemError};

fn figure8(extra: &str) -> String {
    format!(
        r#"name = "onref"
[sim]
duration = 12.0
[trajectory]
kind = "figure8"
center = [0.0, 0.0, 5.0]
size = [3.0, 1.5]
period = 12.0
[disturbance]
wind = [2.0, 0.0, 0.0]
turbulence = 0.2
seed = 1
{extra}"#
    )
}

fn refused(text: &str) -> ProblemError {
    parse("onref.toml", text, "onref").unwrap_err()
}

/// Measured, largest error over the lap: MPC 0.25 mm (from rest: 0.35 m); LQR 0.27 mm;
/// with a 0.3 s delay the LQR, which tumbles catching up from rest, flies (0.67 mm); with
/// the EKF on motion capture (its prior off the truth) and the rotor lag prefiltered,
/// 4.7 mm. Asked: 1 mm, 1 mm, 1 mm, 1 cm.
#[test]
fn a_run_started_on_the_reference_has_no_catch_up() {
    for (controller, bound) in [
        ("[controller]\nkind = \"mpc\"\nsolver = \"riccati\"", 1e-3),
        ("[controller]\nkind = \"lqr\"", 1e-3),
        ("[controller]\nkind = \"lqr\"\ndelay = 0.3", 1e-3),
        (
            "[controller]\nsolver = \"riccati\"\nlag_compensation = true\n[vehicle]\nmotor_tau = 0.03\n[sensors]\npreset = \"mocap\"",
            1e-2,
        ),
    ] {
        let text = figure8(&format!("[initial]\nfrom = \"reference\"\n{controller}\n"));
        let p = parse("onref.toml", &text, "onref").unwrap();
        let s = p.run(&mut |_, _| {}).unwrap().summary;
        eprintln!("{controller:?}: max {:.5} m", s.max_position_error_m);
        assert!(!s.diverged, "{controller}: {:?}", s.diverged_reason);
        assert!(s.max_position_error_m < bound, "{controller}: {s:?}");
    }
    // From rest the same MPC's largest error is the catch-up's.
    let p = parse("f8.toml", &figure8(""), "f8").unwrap();
    let s = p.run(&mut |_, _| {}).unwrap().summary;
    assert!(s.max_position_error_m > 0.3, "{s:?}");
}

#[test]
fn the_start_is_named_once() {
    let e = refused(&figure8("[initial]\nfrom = \"rest\"\n"));
    assert_eq!(e.key, "initial.from", "{e}");
    assert!(e.to_string().contains("\"reference\""), "{e}");
    let e = refused(&figure8(
        "[initial]\nfrom = \"reference\"\nposition = [0.0, 0.0, 5.0]\n",
    ));
    assert_eq!(e.key, "initial.position", "{e}");
    assert!(e.to_string().contains("leave this out"), "{e}");
}
