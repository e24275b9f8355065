//! Solver faults mid-flight: a backend that errors, stops at its iteration limit, or
//! returns NaN as "solved" on chosen steps. The MPC falls back (shifted plan, then LQR),
//! counts each failure, and the run finishes; a storm of failures does not crash it.

use std::path::PathBuf;

use hexa_control::{Controller, Mpc};
use hexa_qp::{ClarabelBackend, Flattened, Qp, QpBackend, QpError, QpResult, QpStatus};
use hexa_sim::{load, Problem, Summary};

#[derive(Clone, Copy, Debug)]
enum Fault {
    UpdateError,
    MaxIterations,
    NanSolution,
}

/// Clarabel, except on the steps `fails(k)` picks.
struct Faulty {
    inner: ClarabelBackend,
    fault: Fault,
    fails: fn(usize) -> bool,
    step: usize,
    nan: Vec<f64>,
}

impl QpBackend for Faulty {
    fn name(&self) -> &'static str {
        "faulty"
    }
    fn update(&mut self, qp: &Qp) -> Result<(), QpError> {
        self.step += 1;
        if (self.fails)(self.step - 1) && matches!(self.fault, Fault::UpdateError) {
            return Err(QpError::Update {
                backend: "faulty",
                what: "injected".into(),
            });
        }
        self.inner.update(qp)
    }
    fn solve(&mut self) -> QpResult<'_> {
        let failing = (self.fails)(self.step - 1);
        let mut r = self.inner.solve();
        if failing {
            match self.fault {
                Fault::MaxIterations => r.status = QpStatus::MaxIterations,
                Fault::NanSolution => {
                    self.nan.resize(r.x.len(), f64::NAN);
                    return QpResult {
                        status: QpStatus::Solved,
                        x: &self.nan,
                        ..r
                    };
                }
                Fault::UpdateError => {}
            }
        }
        r
    }
}

fn problem() -> Problem {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../problems/figure8.toml");
    load(&path).unwrap().with_duration(3.0).unwrap()
}

fn fly(fault: Fault, fails: fn(usize) -> bool) -> Summary {
    let p = problem();
    let cfg = p.mpc_config().clone();
    let mut mpc = Mpc::with_backend(p.controller_model(), p.reference(), cfg, |ocp, s| {
        Ok(Box::new(Flattened::new(ocp, |qp| {
            Ok(Faulty {
                inner: ClarabelBackend::new(qp, s)?,
                fault,
                fails,
                step: 0,
                nan: Vec::new(),
            })
        })?))
    })
    .unwrap();
    mpc.set_wind(p.scenario().disturbance().wind_e);
    p.run_with(&mut mpc, &mut |_, _| {}).unwrap().summary
}

#[test]
fn a_few_failures_fall_back_to_the_shifted_plan() {
    for fault in [Fault::UpdateError, Fault::MaxIterations, Fault::NanSolution] {
        let s = fly(fault, |k| (60..66).contains(&k));
        assert!(!s.diverged, "{fault:?}: {s:?}");
        assert_eq!(s.qp_failures, 6, "{fault:?}");
        assert_eq!(s.fallbacks.shifted_plan, 6, "{fault:?}");
        assert_eq!(s.fallbacks.lqr, 0, "{fault:?}");
        assert!(s.rms_position_error_m < 0.2, "{fault:?}: {s:?}");
    }
}

#[test]
fn a_burst_longer_than_the_horizon_ends_on_the_lqr() {
    // 30 failures in a row with N = 20: the plan lasts 19 more steps, then the LQR.
    let s = fly(Fault::MaxIterations, |k| (60..90).contains(&k));
    assert!(!s.diverged, "{s:?}");
    assert_eq!(s.qp_failures, 30);
    assert_eq!(s.fallbacks.shifted_plan, 19);
    assert_eq!(s.fallbacks.lqr, 11);
}

#[test]
fn a_failure_storm_does_not_crash_the_run() {
    for fault in [Fault::UpdateError, Fault::MaxIterations, Fault::NanSolution] {
        let s = fly(fault, |_| true);
        assert_eq!(s.steps, 150, "{fault:?}: {s:?}");
        assert_eq!(s.qp_failures, 150, "{fault:?}");
        assert_eq!(s.fallbacks.lqr, 150, "{fault:?}");
        // Flown by the LQR fallback alone, the figure-8 is still flown.
        assert!(!s.diverged, "{fault:?}: {s:?}");
    }
}
