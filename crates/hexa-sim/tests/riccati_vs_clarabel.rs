//! At every control step of every MPC problem in problems/ (first second of each), flown
//! by the Riccati backend (warm-started, as in `track`), the QP the MPC built is solved
//! again by Clarabel and by fresh Riccati backends (with the active-set step, and by the
//! interior point alone), all at tight tolerance: where both reach full accuracy, first
//! moves agree within 1e-6 relative and objectives within 1e-8 relative; every Riccati
//! answer passes KKT residuals computed from the data; the command the closed loop flew
//! is Clarabel's first move.

mod common;

use std::path::PathBuf;

use hexa_control::ControllerKind;
use hexa_control::{ControlOutput, Controller, Inspected, Mpc, MpcQp, SolverKind};
use hexa_model::{NU, NX};
use hexa_qp::{kkt_residuals, OcpBackend, QpSettings, QpStatus, RiccatiBackend};

/// What the comparison found over one problem's steps.
#[derive(Default)]
struct Tally {
    worst_move: f64,
    worst_obj: f64,
    /// Worst difference between the command flown and Clarabel's first move.
    worst_flown: f64,
    compared: usize,
    steps: usize,
    /// Steps the fresh backend solved by its active-set step.
    active_set: usize,
    /// Soft steps compared with the hard QP's answer (all slacks zero).
    hard_references: usize,
}

fn ric_settings() -> QpSettings {
    QpSettings {
        eps_abs: 1e-11,
        eps_rel: 1e-11,
        max_iter: 100,
        ..QpSettings::default()
    }
}

/// Solves `qp` with a fresh Riccati backend and checks its answer's KKT residuals;
/// returns (first move, objective, fully solved, by the active-set step).
/// `NS` is the backend's internal state size: NX, or NX + NU with slew bounds.
fn riccati_answer<const NS: usize>(
    ocp: &MpcQp,
    attempts: u32,
    t: f64,
) -> (Vec<f64>, f64, bool, bool) {
    let mut ric = RiccatiBackend::<NX, NU, NS>::new(ocp, &ric_settings())
        .unwrap()
        .with_guess_attempts(attempts);
    let qp = ocp.flatten();
    let rr = ric.solve();
    assert!(
        rr.status.is_usable(),
        "t = {t}: riccati {:?} after {} (attempts {attempts})",
        rr.status,
        rr.iterations
    );
    let kkt = kkt_residuals(&qp, rr.x, rr.y_eq, rr.y_in);
    // Stationarity sums terms as large as the multipliers: judge it relative to them.
    let ymax = rr
        .y_eq
        .iter()
        .chain(rr.y_in)
        .fold(1.0f64, |m, v| m.max(v.abs()));
    // A reduced-accuracy answer (AlmostSolved: within 1e3 of the tolerance) is held to
    // what it claims.
    let loose = if rr.status == QpStatus::Solved {
        1.0
    } else {
        1e3
    };
    assert!(
        kkt.stationarity < 1e-9 * loose * ymax && kkt.equality.max(kkt.inequality) < 1e-8 * loose,
        "t = {t}: {kkt:?} (|y| up to {ymax:.1e}), {:?} after {}",
        rr.status,
        rr.iterations
    );
    assert!(kkt.complementarity < 1e-6, "t = {t}: {kkt:?}");
    let answer = (
        rr.x[..NU].to_vec(),
        rr.objective,
        rr.status == QpStatus::Solved,
    );
    (answer.0, answer.1, answer.2, ric.solved_by_active_set())
}

/// Solves the QP `mpc` just solved again with Clarabel and fresh Riccati backends at
/// tight tolerance, and compares the command flown (`out`) with Clarabel's first move.
fn check_step(mpc: &Mpc, out: &ControlOutput, tally: &mut Tally) {
    let t = out.t;
    let cl_s = QpSettings {
        eps_abs: 1e-12,
        eps_rel: 1e-12,
        max_iter: 200,
        ..QpSettings::default()
    };
    let cr = common::clarabel_reference(mpc.qp(), &cl_s);
    tally.hard_references += usize::from(cr.hard);
    for attempts in [3, 0] {
        let (rmove, robj, rfull, by_active_set) = if mpc.config().max_slew().is_some() {
            riccati_answer::<{ NX + NU }>(mpc.qp(), attempts, t)
        } else {
            riccati_answer::<NX>(mpc.qp(), attempts, t)
        };
        tally.active_set += usize::from(by_active_set);
        if rfull && cr.status == QpStatus::Solved {
            for i in 0..NU {
                tally.worst_move = tally
                    .worst_move
                    .max((rmove[i] - cr.x[i]).abs() / (1.0 + cr.x[i].abs()));
            }
            tally.worst_obj = tally
                .worst_obj
                .max((robj - cr.objective).abs() / (1.0 + cr.objective.abs()));
            tally.compared += 1;
        } else if cr.status == QpStatus::AlmostSolved {
            // Clarabel short of its tolerance: its point is near-optimal, so the
            // (KKT-checked) Riccati answer must not cost more. A Clarabel that stopped
            // without an answer (at 1e-12 it can lose progress on the soft QPs after a
            // failure, priced 1e4 per rad) has no point to compare: the Riccati answer's
            // own KKT residuals, checked above, are what holds.
            assert!(
                robj <= cr.objective + 1e-8 * robj.abs(),
                "t = {t}: {robj} vs {:?} {}",
                cr.status,
                cr.objective
            );
        }
        tally.steps += 1;
    }
    // The command flown, where the closed loop's own solve claimed full accuracy.
    if cr.status == QpStatus::Solved && out.stats.qp_status == Some(QpStatus::Solved) {
        for i in 0..NU {
            let clarabel = out.reference.thrusts[i] + cr.x[i];
            tally.worst_flown = tally
                .worst_flown
                .max((out.thrusts[i] - clarabel).abs() / (1.0 + clarabel.abs()));
        }
    }
}

#[test]
fn riccati_agrees_with_clarabel_on_every_problem() {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../problems");
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    files.retain(|p| p.extension().is_some_and(|e| e == "toml"));
    files.sort();
    let mut problems = 0;
    for f in files {
        // The six-rotor files; the other counts' QPs are compared in hexa-control's
        // tests/rotor_counts.rs (the quad, octo, X8 and twelve rotors, slew rows too).
        let hexa_sim::AnyProblem::Six(p) = hexa_sim::load_any(&f).unwrap() else {
            continue;
        };
        if p.controller_kind() != ControllerKind::Mpc {
            continue;
        }
        // The first second, and for rotor_failure.toml the second after its failure.
        let mut events = p.scenario().events().to_vec();
        let failure = events.iter().map(|e| e.at).fold(f64::NAN, f64::min);
        if failure.is_finite() {
            for e in &mut events {
                e.at -= failure - 0.5;
            }
        }
        let sc = p.scenario().clone().with_events(events).unwrap();
        let p = p.with_scenario(sc).unwrap().with_duration(1.0).unwrap();
        let cfg = p
            .mpc_config()
            .clone()
            .with_solver(SolverKind::Riccati)
            .with_qp_settings(ric_settings())
            .unwrap();
        let mut flown = Mpc::new(p.controller_model(), p.reference(), cfg).unwrap();
        flown.set_wind(p.scenario().disturbance().wind_e);
        let mut c = Tally::default();
        // Flown as the file describes: with its lag prefilter and delay compensation.
        let inspected = Inspected::new(flown, |mpc, out| check_step(mpc, out, &mut c));
        let mut ctl = p.wrapped(Box::new(inspected)).unwrap();
        let out = p.run_with(ctl.as_mut(), &mut |_, _| {}).unwrap();
        drop(ctl);
        assert!(!out.summary.diverged, "{}", p.name());
        assert!(
            c.compared * 10 >= c.steps * 8,
            "{}: only {} of {} steps compared",
            p.name(),
            c.compared,
            c.steps
        );
        assert!(
            c.worst_move < 1e-6,
            "{}: first moves differ by {:e}",
            p.name(),
            c.worst_move
        );
        assert!(
            c.worst_obj < 1e-8,
            "{}: objectives differ by {:e}",
            p.name(),
            c.worst_obj
        );
        assert!(
            c.worst_flown < 1e-6,
            "{}: the command flown differs from Clarabel's by {:e}",
            p.name(),
            c.worst_flown
        );
        eprintln!(
            "{}: {} solves ({} by the active-set step), {} compared, worst move {:.1e}, \
             worst objective {:.1e}, worst flown {:.1e}{}",
            p.name(),
            c.steps,
            c.active_set,
            c.compared,
            c.worst_move,
            c.worst_obj,
            c.worst_flown,
            if c.hard_references > 0 {
                format!(" ({} soft steps against the hard QP)", c.hard_references)
            } else {
                String::new()
            }
        );
        problems += 1;
    }
    assert!(problems >= 7, "only {problems} MPC problems checked");
}
