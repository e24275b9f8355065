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
        let [status, flown, rotors, clipped] = r.flags();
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
