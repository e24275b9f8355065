//! Offset-free control on the true state (the disturbance observer) against the targets:
//! what a constant unknown force and moment, a wrong model and an unannounced gust leave
//! behind, with and without the observer (without it, each test's offset is large: the
//! test can tell).

use std::path::Path;

use hexa_control::{ControllerKind, SolverKind};
use hexa_sim::{LogRow, Problem};

fn problem(name: &str) -> Problem {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../problems");
    hexa_sim::load(&dir.join(format!("{name}.toml")))
        .unwrap()
        .with_solver(SolverKind::Riccati)
}

fn without_observer(p: Problem) -> Problem {
    p.with_estimation(None).unwrap()
}

fn fly(p: &Problem) -> Vec<LogRow> {
    let out = p.run(&mut |_, _| {}).unwrap();
    assert!(!out.summary.diverged, "{:?}", out.summary.diverged_reason);
    out.rows
}

fn at(rows: &[LogRow], t: f64) -> &LogRow {
    rows.iter()
        .min_by(|a, b| (a.t - t).abs().total_cmp(&(b.t - t).abs()))
        .unwrap()
}

fn position_error(r: &LogRow) -> f64 {
    (0..3)
        .map(|i| (r.x[i] - r.reference[i]).powi(2))
        .sum::<f64>()
        .sqrt()
}

/// 2 N and 0.02 N m from t = 2 s: 3 s later within 1 mm and 1 mrad (the issue's
/// target). Measured: 0.08 mm and 0.03 mrad; asked: 0.3 mm and 0.15 mrad.
#[test]
fn a_constant_unknown_force_and_moment_leave_no_offset() {
    let p = problem("hover_force_offset_free");
    let rows = fly(&p);
    let r = at(&rows, 5.0);
    let yaw = hexa_model::wrap_angle(r.x[hexa_model::layout::PSI] - r.reference[3]);
    eprintln!(
        "3 s after: position {:.4} mm, yaw {:.4} mrad",
        position_error(r) * 1e3,
        yaw * 1e3
    );
    assert!(position_error(r) < 3e-4 && yaw.abs() < 1.5e-4);
    let plain = fly(&without_observer(p));
    let r = at(&plain, 5.0);
    assert!(
        position_error(r) > 0.05,
        "without the observer the force leaves {} m",
        position_error(r)
    );
}

/// The controller believes +20 % mass, −30 % inertia: last lap ≤ 5 mm with the MPC and
/// ≤ 10 mm with the LQR (the targets). Measured 0.5 and 3.1 mm; asked 2 and 6.
#[test]
fn a_wrong_model_leaves_no_offset() {
    let p = problem("model_mismatch_offset_free");
    let last_lap = |p: &Problem| {
        p.run(&mut |_, _| {})
            .unwrap()
            .summary
            .rms_position_error_last_lap_m
            .unwrap()
    };
    let mpc = last_lap(&p);
    let lqr = last_lap(&p.clone().with_controller_kind(ControllerKind::Lqr).unwrap());
    let plain = last_lap(&without_observer(p));
    eprintln!(
        "last lap: MPC {:.2} mm, LQR {:.2} mm, MPC without the observer {:.1} mm",
        mpc * 1e3,
        lqr * 1e3,
        plain * 1e3
    );
    assert!(mpc < 2e-3 && lqr < 6e-3);
    assert!(plain > 0.04);
}

/// The unannounced gust of `hover_wind.toml`: the mean error over t ≥ 7 s (the offset)
/// ≤ 3 mm (the target; 24 mm without). Measured 1.45 mm; asked 2.5 mm.
#[test]
fn an_unannounced_gust_leaves_no_offset() {
    let offset = |rows: &[LogRow]| {
        let tail: Vec<&LogRow> = rows.iter().filter(|r| r.t >= 7.0).collect();
        let mean = |i: usize| {
            tail.iter().map(|r| r.x[i] - r.reference[i]).sum::<f64>() / tail.len() as f64
        };
        (mean(0).powi(2) + mean(1).powi(2) + mean(2).powi(2)).sqrt()
    };
    let p = problem("hover_wind_offset_free");
    let with = offset(&fly(&p));
    let plain = offset(&fly(&without_observer(p)));
    eprintln!(
        "offset after the gust: {:.2} mm with the observer, {:.1} mm without",
        with * 1e3,
        plain * 1e3
    );
    assert!(with < 2.5e-3);
    assert!(plain > 0.02);
}
