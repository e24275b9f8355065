//! What a run reports about itself: the per-step flags of the log (QP status, what flew,
//! working and clipped rotors), the events of the summary, and clipping counted apart
//! from riding a limit. Judged on the rotor failure of `problems/rotor_failure.toml`,
//! whose times and rotor the test reads from the file, not from the code.

use std::path::PathBuf;

use hexa_control::ControllerKind;
use hexa_sim::{load, Problem, RunOutput};

fn rotor_failure() -> Problem {
    load(&PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../problems/rotor_failure.toml"))
        .unwrap()
}

fn fly(p: &Problem) -> RunOutput {
    let out = p.run(&mut |_, _| {}).unwrap();
    assert!(!out.summary.diverged, "{:?}", out.summary.diverged_reason);
    out
}

/// The file says rotor 3 fails at 8 s: the summary names it, and the log's rotor column
/// changes at that step and at no other.
#[test]
fn the_summary_names_the_failure_and_the_log_the_working_rotors() {
    let out = fly(&rotor_failure());
    let events = &out.summary.events;
    assert_eq!(events.len(), 1, "{events:?}");
    assert_eq!(events[0].at, 8.0);
    assert_eq!(events[0].what, "rotor 3 failed");
    for r in &out.rows {
        let [status, flown, rotors, clipped, ..] = r.flags();
        let expect = if r.t < 8.0 { "123456" } else { "12456" };
        assert_eq!(rotors, expect, "t = {}", r.t);
        assert_eq!(status, "solved", "t = {}", r.t);
        assert_eq!(flown, "plan", "t = {}", r.t);
        assert_eq!(clipped, "-", "t = {}", r.t);
    }
}

/// An MPC plans within the rotors' limits: after the failure a rotor rides a limit on
/// most steps, as planned, and no command is clipped. The LQR knows no limits: flying the
/// same failure, its commands are clipped. A failed rotor held at zero is neither.
#[test]
fn clipping_counts_what_no_plan_asked_for_and_riding_a_limit_is_apart() {
    let p = rotor_failure();
    let mpc = fly(&p).summary;
    assert_eq!(mpc.saturated_fraction, 0.0, "MPC commands clipped");
    // Rotor 3 out, the opposite rotor drops to its lower limit to balance the yaw
    // (seen: 62.8 % of steps, nearly all of the 16 s after the failure, 67 % of the run).
    assert!(
        mpc.at_limit_fraction > 0.5,
        "at a limit on {}",
        mpc.at_limit_fraction
    );

    let p = p.with_controller_kind(ControllerKind::Lqr).unwrap();
    let out = p.run(&mut |_, _| {}).unwrap();
    let clipped_rows = out
        .rows
        .iter()
        .filter(|r| r.clipped.iter().any(|&c| c))
        .count();
    assert!(clipped_rows > 0, "the LQR was never clipped");
    assert_eq!(
        out.summary.saturated_fraction,
        clipped_rows as f64 / out.rows.len() as f64
    );
    // The failed rotor is never among the clipped ones, though the LQR asks it for thrust.
    assert!(
        out.rows.iter().all(|r| !r.clipped[2]),
        "rotor 3 counted as clipped"
    );
}

/// The log's `qp_active_changes` counts the bound sides an answer holds or leaves against
/// the shifted plan it started from, and the Riccati backend's own path agrees with it:
/// on this flight a guess that held at once (one recursion) changed no side, one that
/// needed corrections changed some, and so did every interior-point step (the catch-up
/// from rest). The first step has no plan to compare with; every other has a count, with
/// Clarabel too.
#[test]
fn each_step_counts_the_sides_its_active_set_moved() {
    use hexa_control::SolverKind;
    for solver in [SolverKind::Riccati, SolverKind::Clarabel] {
        let out = fly(&rotor_failure().with_solver(solver));
        assert_eq!(
            out.rows[0].qp_active_changes, None,
            "{solver:?}: no plan yet"
        );
        assert!(out.rows[1..].iter().all(|r| r.qp_active_changes.is_some()));
        if solver != SolverKind::Riccati {
            continue;
        }
        let (mut at_once, mut corrected) = (0, 0);
        for r in &out.rows[1..] {
            let changes = r.qp_active_changes.unwrap();
            match (r.flags()[4].as_str(), r.qp_iterations) {
                ("held" | "active_set", Some(1)) => {
                    assert_eq!(changes, 0, "t = {}: held at once", r.t);
                    at_once += 1;
                }
                _ => {
                    assert!(
                        changes > 0,
                        "t = {}: {} without a change",
                        r.t,
                        r.flags()[4]
                    );
                    corrected += 1;
                }
            }
        }
        assert!(
            at_once > 1000 && corrected > 5,
            "{at_once} held at once, {corrected} not"
        );
    }
}

/// The log says, step by step, how each answer was reached, and the summary's counts are
/// those of the log. The Riccati backend's prepared guess holds on most steps of this
/// flight (its answer then costs no iteration beyond the guess's one recursion, never
/// more than the 16 guesses it may make); Clarabel runs its interior point on every
/// step; the LQR has no QP and says so. The slowest step in the summary is the log's.
#[test]
fn each_step_says_how_its_answer_was_reached() {
    use hexa_control::SolverKind;
    let riccati = fly(&rotor_failure().with_solver(SolverKind::Riccati));
    let clarabel = fly(&rotor_failure().with_solver(SolverKind::Clarabel));
    let lqr = fly(&rotor_failure()
        .with_controller_kind(ControllerKind::Lqr)
        .unwrap());
    for out in [&riccati, &clarabel] {
        let s = &out.summary;
        let mut counted = 0;
        for (name, p) in &s.solve_paths.paths {
            let in_log = out.rows.iter().filter(|r| r.flags()[4] == *name).count();
            assert_eq!(p.steps, in_log, "{name}");
            counted += p.steps;
        }
        assert_eq!(counted, s.steps, "every step of an MPC has a path");
        let w = s.worst_step.expect("a worst step");
        let slowest = out
            .rows
            .iter()
            .max_by(|a, b| a.step_us.total_cmp(&b.step_us))
            .unwrap();
        assert_eq!((w.t, w.step_us), (slowest.t, slowest.step_us));
        assert_eq!(w.path, slowest.flags()[4].as_str().into());
    }
    let paths = |out: &RunOutput| -> Vec<String> {
        out.rows.iter().map(|r| r.flags()[4].clone()).collect()
    };
    let held = paths(&riccati).iter().filter(|p| *p == "held").count();
    assert!(
        held * 10 >= riccati.rows.len() * 9,
        "held on {held} of {}",
        riccati.rows.len()
    );
    for r in &riccati.rows {
        let [_, _, _, _, path, iterations, _] = r.flags();
        let iterations: u32 = iterations.parse().unwrap();
        if path == "held" || path == "active_set" {
            assert!(
                (1..=16).contains(&iterations),
                "t = {}: {path} in {iterations}",
                r.t
            );
        }
    }
    assert_eq!(
        riccati.summary.prepared_misses,
        held.abs_diff(riccati.rows.len()),
        "a miss is a step the prepared guess did not settle"
    );
    assert!(paths(&clarabel).iter().all(|p| p == "interior_point"));
    assert!(clarabel
        .rows
        .iter()
        .all(|r| r.flags()[5].parse::<u32>().unwrap() >= 1));
    for r in &lqr.rows {
        assert_eq!(r.flags()[4..], ["-", "-", "-"], "t = {}", r.t);
    }
    assert!(lqr.summary.solve_paths.paths.is_empty());
}
