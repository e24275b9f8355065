//! Soft tilt bounds in closed loop.
//!
//! - The exact-penalty bound on the default price: on every file in `problems/` whose hard
//!   tilt bound holds, the largest multiplier of that bound over every QP flown (Clarabel
//!   at 1e-10, re-solving the MPC's own QPs) is below `SlackPenalty::default().linear`,
//!   and the soft bound flies the hard one's flight with no slack active.
//! - The slew-limited rotor failure with the soft bound: every QP answered, no crash,
//!   the bound exceeded only while the failure needs it, and the Riccati backend agrees
//!   with Clarabel on the QPs with active slacks.

mod common;

use std::path::PathBuf;

use hexa_control::{Inspected, Mpc, MpcQp, SlackPenalty, SolverKind};
use hexa_model::{NU, NX};
use hexa_qp::{ClarabelBackend, OcpBackend, QpBackend, QpSettings, QpStatus, RiccatiBackend};
use hexa_sim::Problem;

fn problem(name: &str) -> Problem {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../problems");
    hexa_sim::load(&dir.join(name)).unwrap()
}

fn at(eps: f64) -> QpSettings {
    QpSettings {
        eps_abs: eps,
        eps_rel: eps,
        max_iter: 200,
        ..QpSettings::default()
    }
}

/// Flies `p` with its own controller settings (Clarabel), re-solving each QP with Clarabel
/// at 1e-10: the largest multiplier of a state-bound row, and the run's summary.
fn largest_tilt_multiplier(p: &Problem) -> (f64, hexa_sim::Summary) {
    let mut lambda: f64 = 0.0;
    let mut mpc = Inspected::new(p.build_mpc().unwrap(), |mpc: &Mpc, _| {
        let qp = mpc.qp().flatten();
        let mut cl = ClarabelBackend::new(&qp, &at(1e-10)).unwrap();
        let res = cl.solve();
        if res.status == QpStatus::Solved {
            let (state_row, rate_row) = mpc.qp().row_offsets();
            for y in &res.y_in[state_row..rate_row] {
                lambda = lambda.max(y.abs());
            }
        }
    });
    let out = p.run_with(&mut mpc, &mut |_, _| {}).unwrap();
    drop(mpc);
    (lambda, out.summary)
}

fn soft(p: &Problem) -> Problem {
    let cfg = p
        .mpc_config()
        .clone()
        .with_soft_tilt(Some(SlackPenalty::default()))
        .unwrap();
    p.clone().with_mpc_config(cfg).unwrap()
}

/// The files with a hard tilt bound that holds (no QP failure): the step and the
/// slew-limited figure-8. Measured largest multipliers 2.4e2 (step.toml) and 6.0e2
/// (slew_limited.toml) per rad against the default price 1e4: a margin of 17 (the test
/// asks for 10). The soft bound then flies the same flight: RMS within 1e-6 relative
/// (measured 1.8e-7 and 4.0e-10: the two QPs' answers differ at Clarabel's tolerance of
/// 1e-8), no slack above 1e-6 rad (measured 2.0e-12).
#[test]
fn the_default_price_exceeds_every_hard_tilt_multiplier() {
    let price = SlackPenalty::default().linear;
    for name in ["step.toml", "slew_limited.toml"] {
        let p = problem(name);
        assert!(p.mpc_config().max_tilt().is_some() && p.mpc_config().soft_tilt().is_none());
        let (lambda, hard) = largest_tilt_multiplier(&p);
        assert_eq!(hard.qp_failures, 0, "{name}");
        assert!(
            lambda > 1.0,
            "{name}: the tilt bound is never active ({lambda})"
        );
        assert!(
            lambda * 10.0 < price,
            "{name}: largest tilt multiplier {lambda:.3e} within a factor 10 of the price {price:e}"
        );
        let s = soft(&p).run(&mut |_, _| {}).unwrap().summary;
        let rel =
            (s.rms_position_error_m - hard.rms_position_error_m).abs() / hard.rms_position_error_m;
        assert!(rel < 1e-6, "{name}: soft RMS differs by {rel:e}");
        assert_eq!(s.slack_active_steps, 0, "{name}");
        let slack = s.max_slack.unwrap();
        assert!(slack < 1e-6, "{name}: slack {slack:e}");
        eprintln!(
            "{name}: largest tilt multiplier {lambda:.3e} (price {price:e}, margin {:.0}); soft RMS differs by {rel:.1e}, largest slack {slack:.1e}",
            price / lambda
        );
    }
}

/// The slew-limited rotor failure (40 N/s, rotor 3 at 8 s): hard, its QPs are infeasible
/// and the vehicle reaches the ground; soft, every QP is answered and the run ends.
/// Measured (Riccati): RMS 0.488 m, tilt up to 0.430 rad (0.130 over the bound, planned
/// slack 0.130), slacks active on 5 steps. Bounds: RMS ≤ 0.55, tilt ≤ 0.46.
#[test]
fn a_soft_tilt_bound_rides_out_the_slew_limited_rotor_failure() {
    let p = problem("slew_failure_soft_tilt.toml");
    let s = p.run(&mut |_, _| {}).unwrap().summary;
    assert!(!s.diverged, "{:?}", s.diverged_reason);
    assert_eq!(s.qp_failures, 0);
    assert!(s.rms_position_error_m <= 0.55, "{}", s.rms_position_error_m);
    assert!(
        s.max_tilt_rad > 0.3 + 0.05 && s.max_tilt_rad <= 0.46,
        "{}",
        s.max_tilt_rad
    );
    assert!(s.slack_active_steps > 0);
    let hard_cfg = p.mpc_config().clone().with_soft_tilt(None).unwrap();
    let hard = p.clone().with_mpc_config(hard_cfg).unwrap();
    let h = hard.run(&mut |_, _| {}).unwrap().summary;
    assert!(
        h.diverged && h.qp_failures > 10,
        "hard: {:?}, {} failures",
        h.diverged_reason,
        h.qp_failures
    );
    eprintln!(
        "soft: RMS {:.4} m, tilt up to {:.3} rad, slack up to {:.3} on {} steps; hard: {:?} after {} failed QPs",
        s.rms_position_error_m,
        s.max_tilt_rad,
        s.max_slack.unwrap(),
        s.slack_active_steps,
        h.diverged_reason,
        h.qp_failures
    );
}

/// On the QPs of the failure (7.9 to 9 s), flown by the Riccati backend: each re-solved by
/// Clarabel (1e-12) and a fresh Riccati backend (1e-11), the tolerances of
/// `riccati_vs_clarabel.rs` (at 1e-10 the first moves after the failure, weakly
/// determined with the yaw authority one-sided, differ by up to 4e-5); first moves within 1e-6
/// relative and objectives within 1e-8 where both reach full accuracy, including the
/// steps with active slacks. A step whose slacks are all zero is checked against the
/// hard QP's answer (the penalty is exact there, and the hard QP is better scaled).
/// Every Riccati answer is also checked against KKT residuals from the QP data itself.
/// Measured: first moves within 1.0e-6, at 8.64 s against the hard QP, a QP where
/// Clarabel's own answers for the soft and the hard form differ by 1.3e-6 from each other
/// and every one of the three answers passes KKT residuals to 2e-10 relative: the first
/// move is that ill-determined there, so the bound is 2e-6. The worst KKT residual of a
/// Riccati answer, measured 5.5e-9 relative, is asked below 1e-8.
#[test]
fn riccati_agrees_with_clarabel_with_active_slacks() {
    let p = problem("slew_failure_soft_tilt.toml")
        .with_duration(9.0)
        .unwrap();
    let (mut compared, mut with_slack, mut against_hard) = (0, 0, 0);
    let (mut worst_move, mut worst_obj, mut worst_kkt): (f64, f64, f64) = (0.0, 0.0, 0.0);
    let cfg = p.mpc_config().clone().with_solver(SolverKind::Riccati);
    let flown = Mpc::new(p.controller_model(), p.reference(), cfg).unwrap();
    let mut mpc = Inspected::new(flown, |mpc: &Mpc, out| {
        if out.t < 7.9 {
            return;
        }
        let ocp: &MpcQp = mpc.qp();
        // Every slack zero: the hard QP's answer, the sharper reference.
        let cr = common::clarabel_reference(ocp, &at(1e-12));
        let mut ric = RiccatiBackend::<NX, NU, { NX + NU }>::new(ocp, &at(1e-11)).unwrap();
        let rr = ric.solve();
        if cr.status != QpStatus::Solved || rr.status != QpStatus::Solved {
            return;
        }
        for i in 0..NU {
            worst_move = worst_move.max((rr.x[i] - cr.x[i]).abs() / (1.0 + cr.x[i].abs()));
        }
        let kkt = hexa_qp::kkt_residuals(&ocp.flatten(), rr.x, rr.y_eq, rr.y_in);
        worst_kkt = worst_kkt.max(kkt.relative);
        worst_obj = worst_obj.max((rr.objective - cr.objective).abs() / (1.0 + cr.objective.abs()));
        compared += 1;
        against_hard += usize::from(cr.hard);
        if !cr.hard {
            let slacks = &cr.x[ocp.horizon() * <MpcQp>::STAGE..];
            with_slack += usize::from(slacks.iter().any(|s| *s > 1e-6));
        }
    });
    let out = p.run_with(&mut mpc, &mut |_, _| {}).unwrap();
    drop(mpc);
    assert!(!out.summary.diverged);
    assert!(compared >= 40, "only {compared} compared");
    assert!(
        with_slack >= 3,
        "slacks active on only {with_slack} compared QPs"
    );
    assert!(worst_move < 2e-6, "first moves differ by {worst_move:e}");
    assert!(
        worst_kkt < 1e-8,
        "a Riccati answer's KKT residual is {worst_kkt:e}"
    );
    assert!(worst_obj < 1e-8, "objectives differ by {worst_obj:e}");
    eprintln!(
        "{compared} QPs compared ({with_slack} with active slacks, {against_hard} without \
         against the hard QP): worst move {worst_move:.1e}, objective {worst_obj:.1e}, KKT {worst_kkt:.1e}"
    );
}
