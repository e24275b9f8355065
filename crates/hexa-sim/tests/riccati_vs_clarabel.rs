//! At every control step of every MPC problem in problems/ (first second of each), the
//! QP the MPC built is solved again by the Riccati backend and by Clarabel, both at tight
//! tolerance: where both reach full accuracy, first moves agree within 1e-6 relative and
//! objectives within 1e-8 relative; the Riccati answer always passes KKT residuals
//! computed from the data.

use std::path::PathBuf;

use hexa_control::{Inspected, Mpc};
use hexa_model::{NU, NX};
use hexa_qp::{
    kkt_residuals, ClarabelBackend, OcpLayout, QpBackend, QpSettings, QpStatus, RiccatiBackend,
};
use hexa_sim::problem::ControllerKind;

/// What the comparison found over one problem's steps.
#[derive(Default)]
struct Tally {
    worst_move: f64,
    worst_obj: f64,
    compared: usize,
    steps: usize,
}

/// Solves the QP `mpc` just solved again with both backends at tight tolerance.
fn check_step(mpc: &Mpc, t: f64, horizon: usize, tally: &mut Tally) {
    let qp = mpc.qp().clone();
    let ric_s = QpSettings {
        eps_abs: 1e-10,
        eps_rel: 1e-10,
        max_iter: 100,
        ..QpSettings::default()
    };
    let cl_s = QpSettings {
        eps_abs: 1e-12,
        eps_rel: 1e-12,
        max_iter: 200,
        ..QpSettings::default()
    };
    let mut ric = RiccatiBackend::<NX, NU>::new(&qp, OcpLayout { horizon }, &ric_s).unwrap();
    let rr = ric.solve();
    assert!(rr.status.is_usable(), "t = {t}: riccati {:?}", rr.status);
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
    let (rmove, robj, rfull) = (
        rr.x[..NU].to_vec(),
        rr.objective,
        rr.status == QpStatus::Solved,
    );
    let mut cl = ClarabelBackend::new(&qp, &cl_s).unwrap();
    let cr = cl.solve();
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
    } else if cr.status != QpStatus::Solved {
        assert!(
            robj <= cr.objective + 1e-8 * robj.abs(),
            "t = {t}: {robj} vs {:?} {}",
            cr.status,
            cr.objective
        );
    }
    tally.steps += 1;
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
        let mut p = hexa_sim::load(&f).unwrap();
        if p.controller.kind != ControllerKind::Mpc || p.controller.max_slew.is_some() {
            continue;
        }
        // The first second, and for rotor_failure.toml the second after its failure.
        let failure = p.events.iter().map(|e| e.at).fold(f64::NAN, f64::min);
        if failure.is_finite() {
            for e in &mut p.events {
                e.at -= failure - 0.5;
            }
        }
        p.sim.duration = 1.0;
        let horizon = p.controller.horizon;
        let mut c = Tally::default();
        let mut mpc = Inspected::new(hexa_sim::build_mpc(&p).unwrap(), |mpc, out| {
            check_step(mpc, out.t, horizon, &mut c)
        });
        let out = hexa_sim::run_with(&p, &mut mpc, &mut |_, _| {}).unwrap();
        drop(mpc);
        assert!(!out.summary.diverged, "{}", p.name);
        assert!(
            c.compared * 10 >= c.steps * 8,
            "{}: only {} of {} steps compared",
            p.name,
            c.compared,
            c.steps
        );
        assert!(
            c.worst_move < 1e-6,
            "{}: first moves differ by {:e}",
            p.name,
            c.worst_move
        );
        assert!(
            c.worst_obj < 1e-8,
            "{}: objectives differ by {:e}",
            p.name,
            c.worst_obj
        );
        eprintln!(
            "{}: {} steps, {} compared, worst move {:.1e}, worst objective {:.1e}",
            p.name, c.steps, c.compared, c.worst_move, c.worst_obj
        );
        problems += 1;
    }
    assert!(problems >= 7, "only {problems} MPC problems checked");
}
