//! Delay compensation: a command computed at `t` that acts only from `t + delay`
//! (computation and transport) is planned for the state the vehicle will be in then.
//!
//! [`DelayCompensated`] wraps any [`Controller`]: it keeps the commands already sent on
//! an actuation [`Timeline`] (when each acts, and with a known rotor lag what the rotors
//! then give), carries the measured state through the thrust that acts until `t + delay`
//! with the model (RK4 in sub-steps of at most 2 ms, broken at every change, with the
//! disturbance the controller assumes), and asks the inner controller for the step at
//! `t + delay` from that predicted state. Its `prepare(t)` is the inner
//! `prepare(t + delay)`.

use hexa_model::{Actuator, Disturbance, Model, State, Thrusts, Timeline, NU};
use nalgebra::Vector3;

use crate::controller::{forward_identity, ControlError, ControlOutput, Controller, Reference};
use hexa_model::ConfigError;

/// Longest prediction sub-step, s.
const SUBSTEP: f64 = 0.002;

/// A controller planning for the time its command will act (module docs).
pub struct DelayCompensated<C: Controller<ROTORS>, const ROTORS: usize = NU> {
    /// The controller that plans.
    pub inner: C,
    /// The reference, for what each step reports as its own (at the step's time, not at
    /// the time its command acts).
    reference: Box<dyn Reference<ROTORS>>,
    model: Model<ROTORS>,
    delay: f64,
    disturbance: Disturbance,
    /// The commands sent and what they do; sized for every command in flight.
    actuation: Timeline<ROTORS>,
}

impl<C: Controller<ROTORS>, const ROTORS: usize> DelayCompensated<C, ROTORS> {
    /// `inner` with commands that act as `actuator` says (its delay, and its rotor lag if
    /// it has one), predicted with `model`; `acting` is the thrust acting at the start,
    /// `reference` what `inner` tracks.
    ///
    /// # Errors
    /// [`ConfigError`] (`controller.delay`, `controller.rate`, …) for an actuator out of
    /// range: a delay that is negative, not finite or longer than a second.
    pub fn new(
        inner: C,
        reference: Box<dyn Reference<ROTORS>>,
        model: Model<ROTORS>,
        actuator: Actuator,
        acting: Thrusts<ROTORS>,
    ) -> Result<Self, ConfigError> {
        actuator.validate()?;
        Ok(Self {
            inner,
            reference,
            model,
            delay: actuator.delay,
            disturbance: Disturbance::none(),
            actuation: Timeline::new(actuator, acting, 0.0),
        })
    }

    /// The delay compensated, s.
    #[must_use]
    pub fn delay(&self) -> f64 {
        self.delay
    }

    /// The actuation timeline it predicts through.
    #[must_use]
    pub fn actuation(&self) -> &Timeline<ROTORS> {
        &self.actuation
    }

    /// `x` at `t` carried to `t + delay` through the thrust that acts meanwhile.
    fn predict(&self, t: f64, x: &State) -> Result<State, ControlError> {
        if self.delay == 0.0 {
            return Ok(*x);
        }
        let (model, d) = (&self.model, &self.disturbance);
        Ok(self
            .actuation
            .integrate(model, x, d, t, t + self.delay, SUBSTEP)?)
    }
}

impl<C: Controller<ROTORS>, const ROTORS: usize> Controller<ROTORS>
    for DelayCompensated<C, ROTORS>
{
    fn prepare(&mut self, t: f64) -> Result<(), ControlError> {
        self.inner.prepare(t + self.delay)
    }

    fn step(&mut self, t: f64, x: &State) -> Result<ControlOutput<ROTORS>, ControlError> {
        // Commands that acted before t are done with, but the one acting now.
        self.actuation.step_to(t);
        let ahead = self.predict(t, x)?;
        let mut out = self.inner.step(t + self.delay, &ahead)?;
        self.actuation.send(t, &out.thrusts);
        out.reference = self.reference.at(t);
        Ok(out)
    }

    fn rotor_failed(&mut self, index: usize) {
        self.actuation.fail_at_next_step(index);
        self.inner.rotor_failed(index);
    }

    fn set_wind(&mut self, wind_e: Vector3<f64>) {
        self.disturbance.wind_e = wind_e;
        self.inner.set_wind(wind_e);
    }

    fn set_disturbance(&mut self, d: &Disturbance) {
        self.disturbance = *d;
        self.inner.set_disturbance(d);
    }

    forward_identity!(inner);
}
