//! Computation and actuation delay: commands that act 20 ms after they are computed
//! crash both controllers, and planning for the state at the time the command acts
//! (`DelayCompensated`) flies the figure-8 as if there were none, to a last lap of
//! 0.25 mm.

use std::path::Path;

use hexa_control::{ControllerKind, SolverKind};
use hexa_sim::Problem;

fn problem() -> Problem {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../problems");
    hexa_sim::load(&dir.join("figure8_delay.toml"))
        .unwrap()
        .with_solver(SolverKind::Riccati)
}

fn parse_with(compensation: bool) -> Problem {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../problems");
    let text = std::fs::read_to_string(dir.join("figure8_delay.toml"))
        .unwrap()
        .replace(
            "delay = 0.02",
            &format!("delay = 0.02\ndelay_compensation = {compensation}"),
        );
    hexa_sim::parse("figure8_delay.toml", &text, "figure8_delay")
        .unwrap()
        .with_solver(SolverKind::Riccati)
}

/// Both controllers, flown on `with` and on `without` the compensation named by `what`:
/// with it each flies the figure-8 to a last lap under 1 mm; without it each crashes.
fn flies_only_with(with: &Problem, without: &Problem, what: &str) {
    for kind in [ControllerKind::Mpc, ControllerKind::Lqr] {
        let fly = |p: &Problem| {
            p.clone()
                .with_controller_kind(kind)
                .unwrap()
                .run(&mut |_, _| {})
                .unwrap()
                .summary
        };
        let s = fly(with);
        assert!(!s.diverged, "{kind:?}, {what}: {:?}", s.diverged_reason);
        let lap = s.rms_position_error_last_lap_m.unwrap();
        eprintln!(
            "{kind:?} with {what}: rms {:.4} m, last lap {:.2} mm",
            s.rms_position_error_m,
            lap * 1e3
        );
        assert!(lap < 1e-3);
        let s = fly(without);
        assert!(s.diverged, "{kind:?} without {what} should not fly: {s:?}");
    }
}

#[test]
fn a_compensated_delay_flies_and_an_uncompensated_one_crashes() {
    assert_eq!(problem().delay(), (0.02, true));
    // Measured last laps 0.25 and 0.27 mm (no delay: 0.23); asked 1 mm.
    flies_only_with(&problem(), &parse_with(false), "a 20 ms delay, compensated");
}

#[test]
fn delays_that_are_not_whole_plant_steps_are_refused() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../problems");
    let text = std::fs::read_to_string(dir.join("figure8_delay.toml")).unwrap();
    for bad in ["0.003", "-0.002", "2.0"] {
        let e = hexa_sim::parse(
            "d.toml",
            &text.replace("delay = 0.02", &format!("delay = {bad}")),
            "d",
        )
        .unwrap_err();
        assert_eq!(e.key, "controller.delay", "{bad}: {e}");
        assert!(e.to_string().contains("whole number of plant steps"), "{e}");
    }
}

/// A 50 ms rotor lag the controller knows: with the prefilter both controllers fly the
/// figure-8 (last lap 0.23 and 0.25 mm measured, RMS 0.0497 and 0.0852 m; asked 1 mm);
/// without it both hit the
/// ground (`problems/robustness/lag_50ms.toml`). A controller without a lag to
/// compensate is refused by name.
#[test]
fn a_known_rotor_lag_is_compensated_by_the_prefilter() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../problems");
    let text = std::fs::read_to_string(dir.join("figure8_lag_compensated.toml")).unwrap();
    let with = hexa_sim::parse("lag.toml", &text, "lag")
        .unwrap()
        .with_solver(SolverKind::Riccati);
    let without = hexa_sim::parse(
        "lag.toml",
        &text.replace("lag_compensation = true", "lag_compensation = false"),
        "lag",
    )
    .unwrap()
    .with_solver(SolverKind::Riccati);
    flies_only_with(&with, &without, "a 50 ms lag, prefiltered");
    let e = hexa_sim::parse(
        "lag.toml",
        &text.replace("motor_tau = 0.05", "motor_tau = 0.0"),
        "lag",
    )
    .unwrap_err();
    assert_eq!(e.key, "controller.lag_compensation", "{e}");
}

/// With the lag known, the MPC bounds its thrust rate to what the prefilter can deliver
/// from hover (`hexa_control::followable_slew`: 56.8 N/s for this vehicle, τ = 50 ms,
/// h = 20 ms). The
/// two draws of the file's 200-run sweep that hit the ground without the bound (runs 141
/// and 172: plant inertia −20 % and −14 %, the catch-up's commands saturating and the
/// loop ringing) fly with it (measured RMS 0.051 and 0.050 m; asked ≤ 0.08), and still
/// hit the ground with it taken away, so the bound is what carries them.
#[test]
fn the_lag_bounds_the_thrust_rate_the_mpc_plans() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../problems");
    let sw = hexa_sim::sweep::load(&dir.join("figure8_lag_compensated.toml")).unwrap();
    let slew = sw.problem.mpc_config().max_slew().unwrap();
    let v = sw.problem.controller_vehicle();
    let (tau, h) = (v.params.motor_tau, 0.02);
    let a = tau / h * (1.0 - (-h / tau).exp());
    let t_hover = v.hover_thrust();
    let room = (t_hover - v.params.t_min).min(v.params.t_max - t_hover);
    assert!((slew - (1.0 - a) * room / h).abs() < 1e-9, "{slew}");
    for k in [141, 172] {
        let (p, _) = sw.sample(k).unwrap();
        let s = p.run(&mut |_, _| {}).unwrap().summary;
        assert!(!s.diverged, "run {k}: {:?}", s.diverged_reason);
        assert!(
            s.rms_position_error_m <= 0.08,
            "run {k}: {}",
            s.rms_position_error_m
        );
        let cfg = p.mpc_config().clone().with_max_slew(None).unwrap();
        let unbounded = p
            .with_mpc_config(cfg)
            .unwrap()
            .run(&mut |_, _| {})
            .unwrap()
            .summary;
        assert!(unbounded.diverged, "run {k} flies without the bound too");
    }
}
