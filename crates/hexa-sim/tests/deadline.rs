//! A deadline on the MPC's solve: the budget it becomes, what a step that reaches it
//! flies, and that two runs fly the same bits.

use hexa_sim::problem::parse;
use hexa_sim::RunOutput;

/// `problems/FILE` flown 12 s (of its 24) with `extra` lines at the top of its
/// `[controller]` table; the text flown and the flight.
fn flight(file: &str, extra: &str) -> (String, RunOutput) {
    let path = format!("{}/../../problems/{file}", env!("CARGO_MANIFEST_DIR"));
    let mut text = std::fs::read_to_string(path).unwrap();
    text = text.replacen("duration = 24.0", "duration = 12.0", 1);
    assert!(
        text.contains("duration = 12.0"),
        "{file}: the file's duration moved"
    );
    text = text.replacen("[controller]\n", &format!("[controller]\n{extra}\n"), 1);
    let out = parse(file, &text, "flight")
        .unwrap()
        .run(&mut |_, _| {})
        .unwrap();
    (text, out)
}

/// The rotor failure under a 100 N/s slew bound and a 0.3 rad tilt bound, flown 12 s: the
/// interior point runs on most steps after the failure at 8 s, and the deadline's budget
/// is short of what it needs there (it flies on the stopped iterates: docs/performance.md,
/// "The deadline").
fn slew_tilt_failure(deadline: Option<&str>) -> (String, RunOutput) {
    flight(
        "robustness/slew100_tilt_failure.toml",
        deadline.unwrap_or_default(),
    )
}

/// 2 ms at the default cost of a Riccati iteration with slew bounds at N = 20
/// (130 µs + 20 × 8.4 µs = 298 µs): 6 recursions, from the formula, not the code, of
/// which the guess before the measurement takes one.
#[test]
fn a_deadline_bounds_every_solve_and_its_exits_fly_inside_the_bounds() {
    let (text, out) = slew_tilt_failure(Some("deadline = 2e-3"));
    assert!(
        text.contains("solver = \"riccati\""),
        "the file's solver moved"
    );
    let s = &out.summary;
    let budget = (2e-3 / (130e-6 + 20.0 * 8.4e-6)) as u32;
    assert_eq!(budget, 6);
    assert_eq!(s.iteration_budget, Some(budget));
    assert!(!s.diverged, "{:?}", s.diverged_reason);
    assert_eq!(s.qp_failures, 0);
    let exits: Vec<_> = out.rows.iter().filter(|r| r.deadline_exit).collect();
    assert_eq!(exits.len(), s.deadline_exits);
    // It binds: the interior point needs about 12 iterations after the failure (measured:
    // 70 of the 600 steps stop at the budget, most after the failure).
    assert!(s.deadline_exits > 30, "{} exits", s.deadline_exits);
    assert!(s.deadline_worst_kkt_residual.is_some());
    for r in &out.rows {
        // The interior point's iterations after the guess's recursion.
        let n = r.qp_iterations.unwrap();
        assert!(n < budget, "t = {}: {n} iterations", r.t);
        assert_eq!(r.flags()[1] == "best-iterate", r.deadline_exit);
    }
    // Every command inside the thrust limits and the slew bound from the last one
    // (a failed rotor: 0): max_slew × the period, with the interior points' 1e-6 N.
    let slew: f64 = 100.0 * 0.02;
    let t_max = hexa_model::Vehicle::default().params.t_max;
    for w in out.rows.windows(2) {
        for i in 0..6 {
            let (prev, now) = (w[0].thrusts[i], w[1].thrusts[i]);
            assert!(
                (0.0..=t_max + 1e-9).contains(&now),
                "t = {}: T{} = {now}",
                w[1].t,
                i + 1
            );
            let failed = !w[1].working[i];
            assert!(
                failed || (now - prev).abs() <= slew + 1e-6,
                "t = {}: T{} moved {} N in a period",
                w[1].t,
                i + 1,
                now - prev
            );
        }
    }
    // The same flight again: the budget is a count, not the clock, so the bits repeat.
    let (_, again) = slew_tilt_failure(Some("deadline = 2e-3"));
    assert_eq!(again.rows.len(), out.rows.len());
    for (a, b) in out.rows.iter().zip(&again.rows) {
        let bits = |r: &hexa_sim::LogRow| r.thrusts.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(a), bits(b), "t = {}", a.t);
    }
}

/// Without a deadline nothing exits, and a deadline long enough for every solve flies the
/// same flight: the same QPs' answers, reached another way. Under a budget a step makes
/// one guess and holds no state row, so after the failure, where the tilt bound is active,
/// the interior point answers (to its 1e-9) QPs that the guesses answer exactly without
/// the deadline; after the failure the first moves are weakly determined and the loop
/// carries each difference on. Measured over the 600 steps: commands within 4.0e-5 N
/// (1.1e-7 N when neither flight held state rows); bound 1e-4 N, against thrusts of
/// 3 to 8 N.
#[test]
fn a_deadline_that_never_binds_flies_the_same_flight() {
    let (_, free) = slew_tilt_failure(None);
    let (_, long) = slew_tilt_failure(Some("deadline = 1.0\niteration_time = 1e-2"));
    assert_eq!(free.summary.iteration_budget, None);
    assert_eq!(long.summary.iteration_budget, Some(100));
    assert_eq!(free.summary.deadline_exits + long.summary.deadline_exits, 0);
    assert_eq!(free.rows.len(), long.rows.len());
    let mut worst: f64 = 0.0;
    for (a, b) in free.rows.iter().zip(&long.rows) {
        for i in 0..6 {
            worst = worst.max((a.thrusts[i] - b.thrusts[i]).abs());
        }
    }
    eprintln!("never-binding deadline: commands within {worst:e} N");
    assert!(worst < 1e-4, "commands differ by {worst:e} N");
}

/// The rotor failure without a slew bound, 12 s, by the Riccati backend, with and
/// without a deadline.
fn plain_failure(deadline: Option<&str>) -> RunOutput {
    let extra = format!("solver = \"riccati\"\n{}", deadline.unwrap_or_default());
    flight("rotor_failure.toml", &extra).1
}

/// 1 ms at the default cost of a Riccati iteration at N = 20 (90 µs + 20 × 3.6 µs =
/// 162 µs): 6 recursions, the guess's one and 5 for the interior point. The failure at
/// 8 s makes the interior point run, and its 5 iterations are short of the 10 or 11 it
/// needs there. Every solve stopped there is an exit, whatever status its iterate earned
/// (one within the reduced tolerances is `almost_solved`, and used to be counted as an
/// inexact answer instead). And the stopped iterates' plans must not keep the guess from
/// holding again: the last 2 s are held on every step, as without the deadline (measured
/// 100 of 100; 0 of 100 when a stopped plan's inputs were left just inside their bounds),
/// and the flight is the deadline-free one's to 1 % RMS (measured −0.2 %).
#[test]
fn every_stop_at_the_budget_is_an_exit_and_the_guess_holds_again_after_it() {
    let free = plain_failure(None);
    let out = plain_failure(Some("deadline = 1e-3"));
    let s = &out.summary;
    let budget = (1e-3 / (90e-6 + 20.0 * 3.6e-6)) as u32;
    assert_eq!(budget, 6);
    assert_eq!(s.iteration_budget, Some(budget));
    assert!(!s.diverged, "{:?}", s.diverged_reason);
    let stopped = |r: &&hexa_sim::LogRow| {
        r.qp_path == Some(hexa_control::SolvePath::InteriorPoint)
            && r.qp_iterations == Some(budget - 1)
            && r.qp_status != Some(hexa_control::QpStatus::Solved)
    };
    let stops = out.rows.iter().filter(stopped).count();
    assert!(stops > 10, "{stops} stops: the deadline does not bind");
    for r in out.rows.iter().filter(stopped) {
        assert!(
            r.deadline_exit,
            "t = {}: a stop at the budget not counted",
            r.t
        );
    }
    assert_eq!(s.deadline_exits, stops);
    assert_eq!(s.qp_inexact, 0);
    let late: Vec<_> = out.rows.iter().filter(|r| r.t >= 10.0).collect();
    let held = late
        .iter()
        .filter(|r| r.qp_path == Some(hexa_control::SolvePath::Held))
        .count();
    assert_eq!(
        held,
        late.len(),
        "held on {held} of the last {} steps",
        late.len()
    );
    let (a, b) = (free.summary.rms_position_error_m, s.rms_position_error_m);
    assert!(
        (b - a).abs() <= 0.01 * a,
        "rms {a} without the deadline, {b} with it"
    );
}
