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
    /// The right answer, reported as solved to the reduced tolerances only.
    Inexact,
    /// "Solved", with a finite answer 0.5 away from the right one in every entry.
    WrongSolved,
    /// "Solved", 1e-4 away in every entry: wrong by far more than the tolerance the
    /// check accepts (1e3 × 1e-8 × (1 + the data's size), ~1e-4 here) but by residuals
    /// well below 1.
    SlightlyWrong,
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
                Fault::Inexact => r.status = QpStatus::AlmostSolved,
                Fault::WrongSolved | Fault::SlightlyWrong => {
                    let off = if matches!(self.fault, Fault::WrongSolved) {
                        0.5
                    } else {
                        1e-4
                    };
                    self.nan.clear();
                    self.nan.extend(r.x.iter().map(|v| v + off));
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
    fly_checked(fault, fails, false)
}

fn fly_checked(fault: Fault, fails: fn(usize) -> bool, verify: bool) -> Summary {
    let p = problem();
    let cfg = p.mpc_config().clone().with_verify(verify);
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

#[test]
fn inexact_answers_are_flown_and_counted_with_their_residual() {
    let s = fly(Fault::Inexact, |k| (60..66).contains(&k));
    assert_eq!(s.qp_inexact, 6, "{s:?}");
    assert_eq!(s.qp_failures, 0);
    assert_eq!(s.fallbacks.shifted_plan + s.fallbacks.lqr, 0);
    // The answers are Clarabel's at 1e-8: their residuals from the data are small.
    let r = s.qp_worst_kkt_residual.unwrap();
    assert!(r > 0.0 && r < 1e-5, "{r}");
    let exact = fly(Fault::Inexact, |_| false);
    assert_eq!((exact.qp_inexact, exact.qp_worst_kkt_residual), (0, None));
}

#[test]
fn a_wrong_solved_answer_is_flown_unless_verified() {
    // Unchecked, a finite wrong answer is flown: nothing tells it apart.
    let s = fly(Fault::WrongSolved, |k| (60..66).contains(&k));
    assert_eq!(s.qp_failures, 0);
    assert_eq!(s.fallbacks.shifted_plan, 0);
    // Verified, each is refused, counted and replaced by the shifted plan.
    let v = fly_checked(Fault::WrongSolved, |k| (60..66).contains(&k), true);
    assert_eq!(v.qp_failures, 6, "{v:?}");
    assert_eq!(v.fallbacks.shifted_plan, 6);
    assert!(!v.diverged);
    // The right answers pass the check (their worst residual is recorded, and small).
    let ok = fly_checked(Fault::WrongSolved, |_| false, true);
    assert_eq!(ok.qp_failures, 0);
    assert!(ok.qp_worst_kkt_residual.unwrap() < 1e-5, "{ok:?}");
    // The check's threshold is the tolerance's, not merely "residuals below 1": an answer
    // off by 1e-4 (KKT residual ~0.2, from the terminal cost) is refused too.
    let slight = fly_checked(Fault::SlightlyWrong, |k| (60..66).contains(&k), true);
    assert_eq!(slight.qp_failures, 6, "{slight:?}");
    let r = slight.qp_worst_kkt_residual.unwrap();
    assert!(
        r > 1e-3 && r < 1.0,
        "the slightly wrong answers' residual {r:e}"
    );
}
