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

use hexa_model::error::positive;
use hexa_model::ConfigError;

/// A deadline on the step's solve, s, and what one iteration costs, if given (else the
/// reference machine's figure for the backend and horizon flown,
/// [`crate::SolverKind::reference_iteration_time`]).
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

    /// What one iteration costs, s, as given.
    #[must_use]
    pub fn iteration_time(&self) -> Option<f64> {
        self.iteration_time
    }

    /// How many iterations fit before the deadline when one costs `iteration_time` as
    /// given, else `default_iteration_time` (s): at least one. `what` names the solver in
    /// the error.
    ///
    /// # Errors
    /// [`ConfigError`] for `deadline` when not one iteration fits.
    pub fn budget(&self, default_iteration_time: f64, what: &str) -> Result<u32, ConfigError> {
        let each = self.iteration_time.unwrap_or(default_iteration_time);
        // Below one part in 1e9 of an iteration, a quotient is a whole number (0.3 / 0.1).
        let fits = (self.time / each * (1.0 + 1e-9)).floor();
        if fits < 1.0 {
            return Err(ConfigError::new(
                "deadline",
                format!(
                    "{} s is shorter than one iteration of {what} ({each:.3e} s): \
                     lengthen it, shorten the horizon, or give iteration_time as measured",
                    self.time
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
        assert_eq!(
            d.budget(5e-4, "riccati").unwrap(),
            10,
            "the given time wins"
        );
        let d = Deadline::new(0.3, None).unwrap();
        assert_eq!(d.budget(0.1, "clarabel").unwrap(), 3);
        let d = Deadline::new(1.99e-4, Some(1e-4)).unwrap();
        assert_eq!(d.budget(1.0, "riccati").unwrap(), 1);
    }

    #[test]
    fn a_deadline_shorter_than_an_iteration_is_refused_by_name() {
        let d = Deadline::new(5e-5, Some(1e-4)).unwrap();
        let e = d.budget(1e-6, "riccati at horizon 20").unwrap_err();
        assert_eq!(e.field, "deadline");
        assert!(e.to_string().contains("shorter than one iteration"), "{e}");
        for (time, it) in [(0.0, None), (f64::NAN, None), (1e-3, Some(-1.0))] {
            let e = Deadline::new(time, it).unwrap_err();
            let want = if time > 0.0 {
                "iteration_time"
            } else {
                "deadline"
            };
            assert_eq!(e.field, want);
        }
    }
}
