//! The paper's scenario: constant artificial inputs through its Section VI mixer, no
//! feedback. Rotor speeds in rpm become thrusts `k_T ω²`.

use hexa_model::{paper_mixer, Thrusts};
use nalgebra::Vector3;

use crate::controller::{
    ControlError, ControlOutput, Controller, Reference, StepStats, ThrustLimits,
};

/// Open loop through the paper's mixer.
#[derive(Debug, Clone)]
pub struct OpenLoopMixer {
    reference: Reference,
    thrusts: Thrusts,
    limits: ThrustLimits,
}

impl OpenLoopMixer {
    /// Inputs `u_p, u_r, u_y, u_T` in rpm.
    #[must_use]
    pub fn new(reference: Reference, u_p: f64, u_r: f64, u_y: f64, u_t: f64) -> Self {
        let v = &reference.flatness.model().vehicle;
        let rpm = std::f64::consts::PI / 30.0;
        let omega = paper_mixer(u_p, u_r, u_y, u_t);
        let thrusts = Thrusts::from_fn(|i, _| v.thrust_from_speed(omega[i] * rpm));
        let limits = ThrustLimits::new(v.params.t_min, v.params.t_max);
        Self {
            reference,
            thrusts,
            limits,
        }
    }

    /// The thrusts the mixer gives, N.
    #[must_use]
    pub fn thrusts(&self) -> Thrusts {
        self.thrusts
    }
}

impl Controller for OpenLoopMixer {
    fn step(&mut self, t: f64, _x: &hexa_model::State) -> Result<ControlOutput, ControlError> {
        let mut thrusts = self.thrusts;
        let saturated = self.limits.clip(&mut thrusts);
        Ok(ControlOutput {
            t,
            thrusts,
            reference: self.reference.at(t),
            stats: StepStats {
                saturated,
                ..StepStats::default()
            },
        })
    }

    fn rotor_failed(&mut self, index: usize) {
        self.limits.fail(index);
    }

    fn set_wind(&mut self, _wind_e: Vector3<f64>) {}

    fn name(&self) -> &'static str {
        "open-loop"
    }
}
