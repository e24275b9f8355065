//! Computation and actuation delay: commands that act 20 ms after they are computed
//! crash both controllers, and planning for the state at the time the command acts
//! (`DelayCompensated`) flies the figure-8 within 11 % of the RMS it flies without a
//! delay, and its last lap within 15 % of that one's.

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

/// How much worse than the ideal (`ideal`: the same figure-8 without the delay or lag) a
/// compensated flight may be: its RMS over the ideal's and its last lap's over the
/// ideal's, at most.
struct Margin {
    rms: f64,
    last_lap: f64,
}

/// Both controllers, flown on `with` and on `without` the compensation named by `what`
/// and on `ideal`: with it each flies the figure-8 within `margin` of the ideal; without
/// it each crashes.
fn flies_only_with(with: &Problem, without: &Problem, ideal: &Problem, what: &str, margin: Margin) {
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
        let i = fly(ideal);
        assert!(!s.diverged, "{kind:?}, {what}: {:?}", s.diverged_reason);
        let lap = s.rms_position_error_last_lap_m.unwrap();
        let ideal_lap = i.rms_position_error_last_lap_m.unwrap();
        let (rms, lap_ratio) = (
            s.rms_position_error_m / i.rms_position_error_m,
            lap / ideal_lap,
        );
        eprintln!(
            "{kind:?} with {what}: rms {:.4} m ({rms:.4} of the ideal's), last lap {:.3} mm ({lap_ratio:.3})",
            s.rms_position_error_m,
            lap * 1e3
        );
        assert!(
            rms <= margin.rms,
            "{kind:?}, {what}: rms {rms} of the ideal's"
        );
        assert!(
            lap_ratio <= margin.last_lap,
            "{kind:?}, {what}: last lap {lap_ratio} of the ideal's"
        );
        let s = fly(without);
        assert!(s.diverged, "{kind:?} without {what} should not fly: {s:?}");
    }
}

/// Measured: MPC RMS 1.1009 of the ideal's (the catch-up from rest, whose first 20 ms act
/// on the initial thrust), last lap 1.097; LQR 1.0731 and 1.086. Asked: 1.11 and 1.12.
#[test]
fn a_compensated_delay_flies_and_an_uncompensated_one_crashes() {
    assert_eq!(problem().delay(), (0.02, true));
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../problems");
    let ideal = hexa_sim::load(&dir.join("figure8.toml"))
        .unwrap()
        .with_solver(SolverKind::Riccati);
    flies_only_with(
        &problem(),
        &parse_with(false),
        &ideal,
        "a 20 ms delay, compensated",
        Margin {
            rms: 1.11,
            last_lap: 1.12,
        },
    );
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
/// figure-8 within a few per cent of the lag-free figure-8 (measured in the output, asked
/// in the margin); without it both hit the ground (`problems/robustness/lag_50ms.toml`).
/// A controller without a lag to compensate is refused by name.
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
    let ideal = hexa_sim::load(&dir.join("figure8.toml"))
        .unwrap()
        .with_solver(SolverKind::Riccati);
    // Measured: MPC RMS 1.0189 of the ideal's, last lap 0.999; LQR 1.0183 and 1.001.
    flies_only_with(
        &with,
        &without,
        &ideal,
        "a 50 ms lag, prefiltered",
        Margin {
            rms: 1.03,
            last_lap: 1.03,
        },
    );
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
/// h = 20 ms). Two plants of the file's 200-run sweep (inertia −20 % and −14 %, written
/// out here) fly with it (measured RMS 0.0498 and 0.0499 m; asked ≤ 0.055 m). They hit the ground without the bound while the terminal DARE was solved
/// anew at each move of the last stage's pair; with its one Riccati step per control
/// step no draw of that sweep without a rotor failure hits the ground without the bound
/// (200 draws flown both ways), so the test no longer asks that.
#[test]
fn the_lag_bounds_the_thrust_rate_the_mpc_plans() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../problems");
    let text = std::fs::read_to_string(dir.join("figure8_lag_compensated.toml")).unwrap();
    let base = hexa_sim::parse("lag.toml", &text, "lag").unwrap();
    let slew = base.mpc_config().max_slew().unwrap();
    let v = base.controller_vehicle();
    let (tau, h) = (v.params.motor_tau, 0.02);
    let a = tau / h * (1.0 - (-h / tau).exp());
    let t_hover = v.hover_thrusts()[0];
    let room = (t_hover - v.params.t_min).min(v.params.t_max - t_hover);
    assert!((slew - (1.0 - a) * room / h).abs() < 1e-9, "{slew}");
    // (wind speed m/s, direction deg, turbulence m/s, seed, mass scale, inertia scale)
    let plants = [
        (
            3.6119933374858757,
            106.16123019202996,
            0.2536240759868468,
            3078106044u64,
            0.936182810965609,
            0.8000093301160875,
        ),
        (
            1.6431375313462953,
            105.88189726252511,
            0.09771668541216816,
            426794782,
            0.9994964781786486,
            0.8586697932986824,
        ),
    ];
    for (k, (speed, dir_deg, turbulence, seed, mass, inertia)) in plants.into_iter().enumerate() {
        let (s_dir, c_dir) = f64::to_radians(dir_deg).sin_cos();
        let d = hexa_model::VehicleParams::default();
        let plant = format!(
            "[vehicle]\nmotor_tau = 0.05\nm = {}\njx = {}\njy = {}\njz = {}\n\
             [controller.vehicle]\nm = {}\njx = {}\njy = {}\njz = {}\n",
            d.m * mass,
            d.jx * inertia,
            d.jy * inertia,
            d.jz * inertia,
            d.m,
            d.jx,
            d.jy,
            d.jz
        );
        let text = text
            .replace("[vehicle]\nmotor_tau = 0.05\n", &plant)
            .replace(
                "wind = [2.0, 0.0, 0.0]",
                &format!("wind = [{}, {}, 0.0]", speed * c_dir, speed * s_dir),
            )
            .replace("turbulence = 0.2", &format!("turbulence = {turbulence}"))
            .replace("seed = 1\n\n[sweep]", &format!("seed = {seed}\n\n[sweep]"));
        let p = hexa_sim::parse("lag.toml", &text, "lag").unwrap();
        assert_eq!(
            p.scenario().vehicle().params.jx,
            d.jx * inertia,
            "the plant is not the draw's"
        );
        assert_eq!(
            p.scenario().disturbance().seed,
            seed,
            "the turbulence is not the draw's"
        );
        let s = p.run(&mut |_, _| {}).unwrap().summary;
        assert!(!s.diverged, "plant {k}: {:?}", s.diverged_reason);
        assert!(
            s.rms_position_error_m <= 0.055,
            "plant {k}: {}",
            s.rms_position_error_m
        );
        eprintln!("plant {k}: RMS {:.4} m", s.rms_position_error_m);
    }
}
