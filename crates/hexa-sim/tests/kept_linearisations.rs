//! Kept linearisations (`linearisation_reuse`): a stage keeps its linearisation and ZOH
//! while its point has moved less than the bound. The closed loops they fly against
//! linearising every stage on every step, and how much work they save.

use std::path::PathBuf;

use hexa_control::{SolverKind, DEFAULT_LINEARISATION_REUSE};
use hexa_sim::{load, Problem};

fn problem(name: &str) -> Problem {
    let path =
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(format!("../../problems/{name}.toml"));
    load(&path).unwrap_or_else(|e| panic!("{e}"))
}

fn with_reuse(p: &Problem, bound: f64) -> Problem {
    let cfg = p
        .mpc_config()
        .clone()
        .with_linearisation_reuse(bound)
        .unwrap();
    p.clone().with_mpc_config(cfg).unwrap()
}

/// (RMS position error, stage linearisations per step).
fn fly(p: &Problem) -> (f64, f64) {
    let out = p.run(&mut |_, _| {}).unwrap();
    let s = &out.summary;
    assert!(!s.diverged, "{}: {:?}", s.problem, s.diverged_reason);
    assert_eq!(s.qp_failures, 0, "{}", s.problem);
    (
        s.rms_position_error_m,
        s.stages_linearised as f64 / s.steps as f64,
    )
}

/// Against linearising every stage on every step (bound 0), with the default bound
/// ([`DEFAULT_LINEARISATION_REUSE`], 3e-3): the figure-8, a rotor failure (the plan
/// jumps), two offset-free files (the estimated load changes on every step: kept stages
/// carry it into their drift exactly) and a 20 % mass mismatch. The largest RMS change
/// is 5.9e-6 relative (printed; 2.6e-6 at 1e-3: the change grows as the square of the
/// bound); the test asks for 1e-5 (the issue allows 1 %).
#[test]
fn kept_linearisations_fly_as_fresh_ones_for_a_fraction_of_the_work() {
    let mut worst: f64 = 0.0;
    // With the share of the stages each may linearise per step (measured: 0.070, 0.18,
    // 0.21, 0.28). Under a 20 % mass mismatch the plan is corrected by ~4e-2 m/s on every
    // step and little is kept (measured 0.93): little saving there, and no harm.
    for (name, share) in [
        ("figure8", Some(0.09)),
        ("rotor_failure", Some(0.24)),
        ("model_mismatch_offset_free", Some(0.28)),
        ("hover_wind_offset_free", Some(0.36)),
        ("robustness/mass_plus20", None),
    ] {
        let p = problem(name).with_solver(SolverKind::Riccati);
        let n = p.mpc_config().horizon() as f64;
        let (rms_fresh, per_step_fresh) = fly(&with_reuse(&p, 0.0));
        let (rms_kept, per_step_kept) = fly(&with_reuse(&p, DEFAULT_LINEARISATION_REUSE));
        let change = (rms_kept - rms_fresh).abs() / rms_fresh;
        worst = worst.max(change);
        eprintln!(
            "{name}: RMS {rms_fresh:.6} → {rms_kept:.6} m ({change:.1e} relative); \
             {per_step_fresh:.2} → {per_step_kept:.2} of {n} stages linearised per step"
        );
        // Bound 0: every stage on every step (plus stage 0 again where the measurement
        // was far from the prediction).
        assert!(per_step_fresh >= n && per_step_fresh < n + 0.05, "{name}");
        if let Some(share) = share {
            assert!(
                per_step_kept < share * n,
                "{name}: {per_step_kept} per step"
            );
        }
    }
    assert!(worst < 1e-5, "largest RMS change {worst:e}");
}
