//! An MPC that shows each step to a closure: for exporting QPs, cross-checks, logging.

use hexa_model::{Disturbance, State};
use nalgebra::Vector3;

use super::Mpc;
use crate::controller::{ControlError, ControlOutput, Controller};

/// An [`Mpc`] that hands itself and each step's output to `inspect` after the step: for
/// exporting the QPs it solved, cross-checking backends on them, or logging.
pub struct Inspected<const ROTORS: usize, F: FnMut(&Mpc<ROTORS>, &ControlOutput<ROTORS>)> {
    /// The MPC that flies.
    pub mpc: Mpc<ROTORS>,
    inspect: F,
}

impl<const ROTORS: usize, F: FnMut(&Mpc<ROTORS>, &ControlOutput<ROTORS>)> Inspected<ROTORS, F> {
    /// `mpc`, with `inspect` called after each of its steps.
    pub fn new(mpc: Mpc<ROTORS>, inspect: F) -> Self {
        Self { mpc, inspect }
    }
}

impl<const ROTORS: usize, F: FnMut(&Mpc<ROTORS>, &ControlOutput<ROTORS>) + Send> Controller<ROTORS>
    for Inspected<ROTORS, F>
{
    fn prepare(&mut self, t: f64) -> Result<(), ControlError> {
        self.mpc.prepare(t)
    }

    fn step(&mut self, t: f64, x: &State) -> Result<ControlOutput<ROTORS>, ControlError> {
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
