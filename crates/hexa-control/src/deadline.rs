//! A deadline on the MPC's step, kept as an iteration budget.
//!
//! A step whose solve would run past the deadline must not send a late command. Checking
//! the clock inside the solver would do that, but two runs of one file would then fly
//! different bits (the clock is not the same twice). The deadline is instead turned once
//! into a number of solver iterations: the deadline divided by the time one iteration
//! costs, measured beforehand (`hexa-mpc bench` prints it per path as
//! `us_per_iteration`). A solve that reaches the budget stops there and its best iterate
//! is flown, its thrusts moved into their bounds and counted (`deadline_exits`, with its
//! KKT residual). The Riccati backend counts its active-set guess in the budget.

use crate::config::{positive, ConfigError, SolverKind};

/// What one iteration of each backend costs on the reference machine, s: `fixed +
/// per_stage · N`, fitted to the p99 over the interior-point (OSQP: ADMM) steps of the
/// rotor-failure files at N = 20 and N = 80 of the whole step's time divided by its
/// iterations (docs/performance.md, "The deadline", has the measurements and the
/// command). The step's fixed work (the linearisation, the active-set guesses) is in the
/// figure, spread over the iterations. With slew bounds the Riccati recursion runs on 18
/// states instead of 12 and every backend has twice the rows.
fn reference_cost(solver: SolverKind, slew: bool) -> (f64, f64) {
    match (solver, slew) {
        (SolverKind::Riccati, false) => (90e-6, 3.6e-6),
        (SolverKind::Riccati, true) => (130e-6, 8.4e-6),
        (SolverKind::Clarabel, false) => (150e-6, 15e-6),
        (SolverKind::Clarabel, true) => (150e-6, 27e-6),
        (SolverKind::Osqp, _) => (0.0, 2.5e-6),
    }
}

/// A deadline on the step's solve, s, and what one iteration costs (given, or the
/// reference machine's figure for the backend and horizon).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Deadline {
    time: f64,
    iteration_time: Option<f64>,
}

impl Deadline {
    /// A deadline of `time` seconds, with one iteration costing `iteration_time` seconds
    /// (`None`: the reference machine's cost for the backend and horizon flown).
    ///
    /// # Errors
    /// [`ConfigError`] for `deadline` or `iteration_time` unless positive and finite.
    pub fn new(time: f64, iteration_time: Option<f64>) -> Result<Self, ConfigError> {
        positive("deadline", time, " s")?;
        if let Some(t) = iteration_time {
            positive("iteration_time", t, " s")?;
        }
        Ok(Self {
            time,
            iteration_time,
        })
    }

    /// The deadline, s.
    #[must_use]
    pub fn time(&self) -> f64 {
        self.time
    }

    /// What one iteration costs, s: as given, or the reference machine's figure.
    #[must_use]
    pub fn iteration_time(&self, solver: SolverKind, horizon: usize, slew: bool) -> f64 {
        self.iteration_time.unwrap_or_else(|| {
            let (fixed, per_stage) = reference_cost(solver, slew);
            fixed + per_stage * horizon as f64
        })
    }

    /// How many iterations fit before the deadline: at least one.
    ///
    /// # Errors
    /// [`ConfigError`] for `deadline` when not one iteration fits.
    pub fn budget(&self, solver: SolverKind, horizon: usize, slew: bool) -> Result<u32, ConfigError> {
        let each = self.iteration_time(solver, horizon, slew);
        // Below one part in 1e9 of an iteration, a quotient is a whole number (0.3 / 0.1).
        let fits = (self.time / each * (1.0 + 1e-9)).floor();
        if fits < 1.0 {
            return Err(ConfigError::new(
                "deadline",
                format!(
                    "{} s is shorter than one iteration of {} at horizon {horizon} ({each:.3e} s): \
                     lengthen it, shorten the horizon, or give iteration_time as measured",
                    self.time,
                    solver.name()
                ),
            ));
        }
        Ok(fits.min(f64::from(u32::MAX)) as u32)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_budget_is_the_whole_iterations_that_fit() {
        let d = Deadline::new(1e-3, Some(1e-4)).unwrap();
        assert_eq!(d.budget(SolverKind::Riccati, 20, false).unwrap(), 10);
        let d = Deadline::new(0.3, Some(0.1)).unwrap();
        assert_eq!(d.budget(SolverKind::Clarabel, 5, true).unwrap(), 3);
        let d = Deadline::new(1.99e-4, Some(1e-4)).unwrap();
        assert_eq!(d.budget(SolverKind::Riccati, 20, false).unwrap(), 1);
        // The reference machine's cost grows with the horizon and the slew bound.
        let d = Deadline::new(1e-3, None).unwrap();
        let plain = d.budget(SolverKind::Riccati, 20, false).unwrap();
        assert!(plain > d.budget(SolverKind::Riccati, 40, false).unwrap());
        assert!(plain > d.budget(SolverKind::Riccati, 20, true).unwrap());
        assert!(plain > d.budget(SolverKind::Clarabel, 20, false).unwrap());
    }

    #[test]
    fn a_deadline_shorter_than_an_iteration_is_refused_by_name() {
        let d = Deadline::new(5e-5, Some(1e-4)).unwrap();
        let e = d.budget(SolverKind::Riccati, 20, false).unwrap_err();
        assert_eq!(e.field, "deadline");
        assert!(e.to_string().contains("shorter than one iteration"), "{e}");
        for (time, it) in [(0.0, None), (f64::NAN, None), (1e-3, Some(-1.0))] {
            let e = Deadline::new(time, it).unwrap_err();
            let want = if time > 0.0 { "iteration_time" } else { "deadline" };
            assert_eq!(e.field, want);
        }
    }
}
