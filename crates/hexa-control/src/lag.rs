//! Rotor lag known to the controller, compensated by a prefilter: each rotor's thrust
//! follows its command through `Ṫ = (u − T)/τ`, so a command held over a control period
//! h gives, on average over that period, `u + (T₀ − u) a` with `a = (τ/h)(1 − e^{−h/τ})`.
//! [`LagCompensated`] sends `u = (T_des − a T₀)/(1 − a)`, clipped to the rotor limits, so
//! that the thrust the controller asked for is the period's mean, and reads `T₀` from an
//! actuation [`Timeline`] of the commands it sent (no measurement of the rotors). A
//! prefilter rather than the rotor thrusts as six more states: the controllers keep their
//! twelve, and any controller can be wrapped.
//!
//! What it returns is the command sent, not a thrust: whoever predicts with it (the delay
//! compensation, an estimator) reads the rotors' thrust from a timeline with the same lag.

use hexa_model::{Actuator, Disturbance, State, Thrusts, Timeline, NU};
use nalgebra::Vector3;

use crate::controller::{forward_identity, ControlError, ControlOutput, Controller, ThrustLimits};
use hexa_model::ConfigError;

/// The thrust rate (N/s) the prefilter can always deliver from hover: over one period h it
/// moves the period's mean thrust by `(1 − a)(u − T₀)` at most, with u within the rotor
/// limits, so from the hover thrusts by `(1 − a) min_i min(T_hover,i − T_min, T_max −
/// T_hover,i)`.
/// An MPC that asks for faster changes gets saturated commands whose mean is not what it
/// planned with (the prefilter amplifies a change by `1/(1 − a)`: 5.7 for τ = 50 ms,
/// h = 20 ms), and the loop can ring; bounded to this rate, it plans only what the lagged
/// rotors follow. `None` for a lag or period that is not positive and finite.
#[must_use]
pub fn followable_slew<const ROTORS: usize>(
    tau: f64,
    h: f64,
    t_min: f64,
    t_max: f64,
    t_hover: &Thrusts<ROTORS>,
) -> Option<f64> {
    if !(tau.is_finite() && tau > 0.0 && h.is_finite() && h > 0.0) {
        return None;
    }
    let a = tau / h * (1.0 - (-h / tau).exp());
    let room = t_hover
        .iter()
        .map(|t| (t - t_min).min(t_max - t))
        .fold(f64::INFINITY, f64::min);
    (room > 0.0).then(|| (1.0 - a) * room / h)
}

/// A controller whose commands are prefiltered for a first-order rotor lag (module docs).
pub struct LagCompensated<C: Controller<ROTORS>, const ROTORS: usize = NU> {
    /// The controller that plans.
    pub inner: C,
    /// `a` of the module docs.
    mean_of_start: f64,
    limits: ThrustLimits<ROTORS>,
    /// The commands sent, in the time the inner controller is asked for, and the
    /// rotors' thrusts they give.
    actuation: Timeline<ROTORS>,
}

impl<C: Controller<ROTORS>, const ROTORS: usize> LagCompensated<C, ROTORS> {
    /// `inner` at the control period `h` (s), for rotors of time constant `tau` (s)
    /// between `t_min` and `t_max` (N), starting at the thrusts `actual`.
    ///
    /// # Errors
    /// [`ConfigError`] (`vehicle.motor_tau`, `controller.rate`) for a lag or period that
    /// is not positive and finite.
    pub fn new(
        inner: C,
        tau: f64,
        h: f64,
        t_min: f64,
        t_max: f64,
        actual: Thrusts<ROTORS>,
    ) -> Result<Self, ConfigError> {
        if !(tau.is_finite() && tau > 0.0) {
            return Err(ConfigError::new(
                "vehicle.motor_tau",
                format!("{tau} s: lag compensation needs a positive rotor time constant"),
            ));
        }
        if !(h.is_finite() && h > 0.0) {
            return Err(ConfigError::new(
                "controller.rate",
                format!("period {h} s: must be positive"),
            ));
        }
        let decay = (-h / tau).exp();
        let actuator = Actuator::immediate(t_min, t_max, 1.0 / h).with_lag(tau);
        actuator.validate()?;
        Ok(Self {
            inner,
            mean_of_start: tau / h * (1.0 - decay),
            limits: ThrustLimits::new(t_min, t_max),
            actuation: Timeline::new(actuator, actual, 0.0),
        })
    }
}

impl<C: Controller<ROTORS>, const ROTORS: usize> Controller<ROTORS> for LagCompensated<C, ROTORS> {
    fn prepare(&mut self, t: f64) -> Result<(), ControlError> {
        self.inner.prepare(t)
    }

    fn step(&mut self, t: f64, x: &State) -> Result<ControlOutput<ROTORS>, ControlError> {
        let mut out = self.inner.step(t, x)?;
        self.actuation.step_to(t);
        let a = self.mean_of_start;
        let start = self.actuation.thrust_at(t);
        let mut u = (out.thrusts - start * a) / (1.0 - a);
        out.stats.note(self.limits.clip(&mut u));
        self.actuation.send(t, &u);
        out.thrusts = u;
        Ok(out)
    }

    fn rotor_failed(&mut self, index: usize) {
        self.limits.fail(index);
        self.actuation.fail_at_next_step(index);
        self.inner.rotor_failed(index);
    }

    fn set_wind(&mut self, wind_e: Vector3<f64>) {
        self.inner.set_wind(wind_e);
    }

    fn set_disturbance(&mut self, d: &Disturbance) {
        self.inner.set_disturbance(d);
    }

    forward_identity!(inner);
}
