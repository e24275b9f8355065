//! Shared set-up for the benches: the figure-8 problem and seeded states along its
//! closed loop, so every bench sees realistic, repeatable inputs.

use hexa_model::State;
use hexa_sim::Problem;

/// The shipped figure-8 problem.
///
/// # Panics
/// If the shipped file does not load (a test catches that first).
#[must_use]
pub fn figure8() -> Problem {
    let text = include_str!("../problems/figure8.toml");
    hexa_sim::parse("figure8.toml", text, "figure8").expect("shipped problem is valid")
}

/// `(t, x)` at each control step of `steps` steps of the figure-8 flown by the MPC
/// (seed 1): the catch-up from rest and the start of the lap.
///
/// # Panics
/// If the figure-8 does not fly.
#[must_use]
pub fn closed_loop_states(steps: usize) -> Vec<(f64, State)> {
    let p = figure8();
    let p = p
        .clone()
        .with_duration(steps as f64 / p.scenario().control_rate())
        .expect("a short run is within the limits");
    let out = p.run(&mut |_, _| {}).expect("figure-8 flies");
    out.rows.iter().map(|r| (r.t, r.x)).collect()
}

/// Criterion settings for a 2-core shared machine: few, long-enough samples.
#[must_use]
pub fn criterion() -> criterion::Criterion {
    criterion::Criterion::default()
        .sample_size(20)
        .warm_up_time(std::time::Duration::from_secs(1))
        .measurement_time(std::time::Duration::from_secs(4))
}
