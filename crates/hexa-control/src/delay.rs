//! Delay compensation: a command computed at `t` that acts only from `t + delay`
//! (computation and transport) is planned for the state the vehicle will be in then.
//!
//! [`DelayCompensated`] wraps any [`Controller`]: it keeps the commands already sent
//! that have not yet started to act, carries the measured state through them with the
//! model (RK4 in sub-steps of at most 2 ms, with the disturbance the controller assumes),
//! and asks the inner controller for the step at `t + delay` from that predicted state.
//! Its `prepare(t)` is the inner `prepare(t + delay)`.

use std::collections::VecDeque;

use hexa_model::{Disturbance, Integrator, Model, State, Thrusts};
use nalgebra::Vector3;

use crate::config::ConfigError;
use crate::controller::{forward_identity, ControlError, ControlOutput, Controller, Reference};

/// Most commands in flight (a delay of many control periods is refused before this).
const IN_FLIGHT: usize = 64;
/// Longest prediction sub-step, s.
const SUBSTEP: f64 = 0.002;

/// A controller planning for the time its command will act (module docs).
pub struct DelayCompensated<C: Controller> {
    /// The controller that plans.
    pub inner: C,
    /// The reference, for what each step reports as its own (at the step's time, not at
    /// the time its command acts).
    reference: Box<dyn Reference>,
    model: Model,
    delay: f64,
    disturbance: Disturbance,
    /// Commands sent, with the time each starts to act; the first is acting now.
    sent: VecDeque<(f64, Thrusts)>,
}

impl<C: Controller> DelayCompensated<C> {
    /// `inner` with commands that act `delay` s after they are computed, predicted with
    /// `model`; `acting` is the command acting at the start, `reference` what `inner`
    /// tracks.
    ///
    /// # Errors
    /// [`ConfigError`] (`controller.delay`) for a delay that is negative, not finite or
    /// longer than a second.
    pub fn new(
        inner: C,
        reference: Box<dyn Reference>,
        model: Model,
        delay: f64,
        acting: Thrusts,
    ) -> Result<Self, ConfigError> {
        if !(delay.is_finite() && (0.0..=1.0).contains(&delay)) {
            return Err(ConfigError::new(
                "controller.delay",
                format!("{delay} s: must be between 0 and 1 s"),
            ));
        }
        let mut sent = VecDeque::with_capacity(IN_FLIGHT);
        sent.push_back((f64::NEG_INFINITY, acting));
        Ok(Self {
            inner,
            reference,
            model,
            delay,
            disturbance: Disturbance::none(),
            sent,
        })
    }

    /// The delay compensated, s.
    #[must_use]
    pub fn delay(&self) -> f64 {
        self.delay
    }

    /// The command acting at `t`.
    fn acting(&self, t: f64) -> Thrusts {
        let mut u = self.sent[0].1;
        for &(from, c) in &self.sent {
            if from <= t + 1e-9 {
                u = c;
            }
        }
        u
    }

    /// `x` at `t` carried to `t + delay` through the commands that act meanwhile.
    fn predict(&self, t: f64, x: &State) -> Result<State, ControlError> {
        if self.delay == 0.0 {
            return Ok(*x);
        }
        let n = (self.delay / SUBSTEP).ceil().max(1.0) as usize;
        let h = self.delay / n as f64;
        let mut x = *x;
        for k in 0..n {
            let u = self.acting(t + k as f64 * h);
            let (model, d) = (&self.model, &self.disturbance);
            x = Integrator::Rk4.step(|x: &State| model.f(x, &u, d), &x, h)?;
        }
        Ok(x)
    }
}

impl<C: Controller> Controller for DelayCompensated<C> {
    fn prepare(&mut self, t: f64) -> Result<(), ControlError> {
        self.inner.prepare(t + self.delay)
    }

    fn step(&mut self, t: f64, x: &State) -> Result<ControlOutput, ControlError> {
        // Commands that acted before t are done with, but the one acting now.
        while self.sent.len() > 1 && self.sent[1].0 <= t + 1e-9 {
            self.sent.pop_front();
        }
        let ahead = self.predict(t, x)?;
        let mut out = self.inner.step(t + self.delay, &ahead)?;
        if self.sent.len() == self.sent.capacity() {
            self.sent.pop_front();
        }
        self.sent.push_back((t + self.delay, out.thrusts));
        out.reference = self.reference.at(t);
        Ok(out)
    }

    fn rotor_failed(&mut self, index: usize) {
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
