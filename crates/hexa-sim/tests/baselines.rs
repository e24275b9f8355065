//! The baselines in closed loop on the nonlinear plant: the SE(3) tracker and the
//! PX4-style cascade fly the figure-8, the circle and the set-point step without
//! diverging; at hover with no error both command the hover thrusts (closed form); the
//! SE(3) tracker survives the rotor failure by re-allocation; the cascade's integrators
//! remove the offset of an unannounced body force.

use std::path::PathBuf;

use hexa_control::ControllerKind;
use hexa_sim::{load, parse, Problem, RunOutput};

fn problem(name: &str) -> Problem {
    load(
        &PathBuf::from(env!("CARGO_MANIFEST_DIR"))
            .join("../../problems")
            .join(name),
    )
    .unwrap()
}

fn fly(p: Problem, kind: ControllerKind) -> RunOutput {
    let out = p
        .with_controller_kind(kind)
        .unwrap()
        .run(&mut |_, _| {})
        .unwrap();
    assert!(
        !out.summary.diverged,
        "{} with {kind:?}: {:?}",
        out.summary.problem, out.summary.diverged_reason
    );
    out
}

#[test]
fn both_baselines_fly_the_figure8_the_circle_and_the_step() {
    for name in ["figure8.toml", "circle.toml", "step.toml"] {
        for kind in [ControllerKind::Se3, ControllerKind::Cascade] {
            let s = fly(problem(name), kind).summary;
            // Both settle: the second half within 0.25 m of the reference (seen: SE(3)
            // 0.1 mm on the periodic courses; the cascade 0.20 m on the figure-8, whose
            // attitude loop has no roll-pitch rate feed-forward, as PX4's has none).
            let settled = s.rms_position_error_second_half_m.unwrap();
            assert!(settled < 0.25, "{name} {kind:?}: second half {settled} m");
        }
    }
}

#[test]
fn the_se3_tracker_follows_the_figure8_to_a_millimetre_and_survives_the_rotor_failure() {
    let s = fly(problem("figure8.toml"), ControllerKind::Se3).summary;
    // Seen 0.1 mm over the second lap.
    assert!(
        s.rms_position_error_last_lap_m.unwrap() < 1e-3,
        "{:?}",
        s.rms_position_error_last_lap_m
    );
    let s = fly(problem("rotor_failure.toml"), ControllerKind::Se3).summary;
    // Rotor 3 out at 8 s: the allocation uses the remaining redundancy (seen 0.1 mm
    // over the last lap, yaw RMS 0.07 rad).
    assert!(
        s.rms_position_error_last_lap_m.unwrap() < 1e-2,
        "{:?}",
        s.rms_position_error_last_lap_m
    );
}

#[test]
fn at_hover_both_command_the_hover_thrusts() {
    let text =
        "[sim]\nduration = 0.1\n[trajectory]\nkind = \"hover\"\nposition = [0.0, 0.0, 2.0]\n";
    for kind in [ControllerKind::Se3, ControllerKind::Cascade] {
        let out = fly(parse("hover.toml", text, "hover").unwrap(), kind);
        let each = 4.0 * 9.806 / 6.0;
        for r in &out.rows {
            for &t in r.thrusts.iter() {
                assert!(
                    (t - each).abs() < 1e-9,
                    "{kind:?} t = {}: {t} N, m g / 6 = {each}",
                    r.t
                );
            }
        }
    }
}

#[test]
fn the_cascade_s_integrators_remove_the_offset_of_an_unannounced_force() {
    let text = r#"
[sim]
duration = 30.0
[trajectory]
kind = "hover"
position = [0.0, 0.0, 5.0]
[[events]]
at = 2.0
force = [1.5, -1.0, 0.5]
"#;
    let out = fly(
        parse("force.toml", text, "force").unwrap(),
        ControllerKind::Cascade,
    );
    let err = |r: &hexa_sim::LogRow| {
        (0..3)
            .map(|i| (r.x[i] - r.reference[i]).powi(2))
            .sum::<f64>()
            .sqrt()
    };
    let peak = out.rows.iter().map(err).fold(0.0, f64::max);
    let last = err(out.rows.last().unwrap());
    // PX4's velocity integrators take it out with a time constant of about 4.6 s:
    // 0.22 m at the peak, 1.1 mm after 26 s (3 mm allowed). A controller without integral
    // action keeps the offset.
    assert!(peak > 0.1, "peak {peak} m");
    assert!(last < 3e-3, "offset left after 28 s: {last} m");
    let se3 = fly(
        parse("force.toml", text, "force").unwrap(),
        ControllerKind::Se3,
    );
    assert!(
        err(se3.rows.last().unwrap()) > 0.01,
        "the SE(3) tracker has no integrator"
    );
}

/// The default rule's reason: at 25 Hz behind a 30 ms rotor lag, prefiltered, the SE(3)
/// tracker at a fixed 26 rad/s hit the ground at 2.1 s; at the rule's π × 25 / 6 =
/// 13.1 rad/s it flies the short figure-8 (measured: RMS 0.13 m, second half 0.3 mm).
#[test]
fn the_se3_tracker_s_default_gains_fly_a_slow_loop_behind_a_rotor_lag() {
    let text = r#"
[sim]
duration = 8.0
dt = 0.002
[trajectory]
kind = "figure8"
center = [0.0, 0.0, 5.0]
size = [3.0, 1.5]
period = 12.0
[controller]
kind = "se3"
rate = 25.0
lag_compensation = true
[vehicle]
motor_tau = 0.03
[disturbance]
wind = [2.0, 0.0, 0.0]
turbulence = 0.2
seed = 1
"#;
    let p = parse("slow.toml", text, "slow").unwrap();
    let out = p.run(&mut |_, _| {}).unwrap();
    let s = &out.summary;
    eprintln!(
        "SE(3), 25 Hz behind a 30 ms lag, default gains: rms {:.3} m, second half {:.4} m",
        s.rms_position_error_m,
        s.rms_position_error_second_half_m.unwrap_or(f64::NAN)
    );
    assert!(!s.diverged, "{:?}", s.diverged_reason);
    // 0.13 m measured; the start from rest dominates it.
    assert!(s.rms_position_error_m < 0.2, "{s:?}");
    let fixed = text.to_owned() + "[controller.se3]\nattitude_bandwidth = 26.0\n";
    let s = parse("slow.toml", &fixed, "slow")
        .unwrap()
        .run(&mut |_, _| {})
        .unwrap()
        .summary;
    assert!(s.diverged, "26 rad/s at 25 Hz behind the lag flew: {s:?}");
}
