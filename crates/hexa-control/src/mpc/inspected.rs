//! An MPC that shows each step to a closure: for exporting QPs, cross-checks, logging.

use hexa_model::{Disturbance, State};
use nalgebra::Vector3;

use super::Mpc;
use crate::controller::{ControlError, ControlOutput, Controller};

/// An [`Mpc`] that hands itself and each step's output to `inspect` after the step: for
/// exporting the QPs it solved, cross-checking backends on them, or logging.
pub struct Inspected<F: FnMut(&Mpc, &ControlOutput)> {
    /// The MPC that flies.
    pub mpc: Mpc,
    inspect: F,
}

impl<F: FnMut(&Mpc, &ControlOutput)> Inspected<F> {
    /// `mpc`, with `inspect` called after each of its steps.
    pub fn new(mpc: Mpc, inspect: F) -> Self {
        Self { mpc, inspect }
    }
}

impl<F: FnMut(&Mpc, &ControlOutput) + Send> Controller for Inspected<F> {
    fn prepare(&mut self, t: f64) -> Result<(), ControlError> {
        self.mpc.prepare(t)
    }

    fn step(&mut self, t: f64, x: &State) -> Result<ControlOutput, ControlError> {
        let out = self.mpc.step(t, x)?;
        (self.inspect)(&self.mpc, &out);
        Ok(out)
    }

    fn rotor_failed(&mut self, index: usize) {
        self.mpc.rotor_failed(index);
    }

    fn set_wind(&mut self, wind_e: Vector3<f64>) {
        self.mpc.set_wind(wind_e);
    }

    fn set_disturbance(&mut self, d: &Disturbance) {
        self.mpc.set_disturbance(d);
    }

    crate::controller::forward_identity!(mpc);
}
