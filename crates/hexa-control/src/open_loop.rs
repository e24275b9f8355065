//! The paper's scenario: constant artificial inputs through its Section VI mixer, no
//! feedback. Rotor speeds in rpm become thrusts `k_T ω²`.

use hexa_model::{paper_mixer, Model, Thrusts, NU};
use nalgebra::Vector3;
use schemars::JsonSchema;
use serde::Deserialize;

use crate::controller::{ControlError, ControlOutput, Controller, Reference, ThrustLimits};
use hexa_model::ConfigError;

/// The paper's artificial inputs (pitch, roll, yaw, collective), rpm; as
/// `[controller.open_loop]` of a problem file writes them.
#[derive(Debug, Deserialize, JsonSchema, Clone, Copy, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct OpenLoopInputs {
    /// Pitch input, rpm.
    #[serde(default)]
    pub u_p: f64,
    /// Roll input, rpm.
    #[serde(default)]
    pub u_r: f64,
    /// Yaw input, rpm.
    #[serde(default)]
    pub u_y: f64,
    /// Collective, rpm.
    pub u_t: f64,
}

impl OpenLoopInputs {
    /// Every input finite.
    ///
    /// # Errors
    /// [`ConfigError`] naming the input (`open_loop.u_p`, …).
    pub fn validate(&self) -> Result<(), ConfigError> {
        for (k, v) in [
            ("u_p", self.u_p),
            ("u_r", self.u_r),
            ("u_y", self.u_y),
            ("u_t", self.u_t),
        ] {
            if !v.is_finite() {
                return Err(ConfigError::new(
                    format!("open_loop.{k}"),
                    format!("{v}: must be finite"),
                ));
            }
        }
        Ok(())
    }
}

/// Open loop through the paper's mixer.
pub struct OpenLoopMixer<const ROTORS: usize = NU> {
    reference: Box<dyn Reference<ROTORS>>,
    thrusts: Thrusts<ROTORS>,
    limits: ThrustLimits<ROTORS>,
}

impl<const ROTORS: usize> OpenLoopMixer<ROTORS> {
    /// Constant `inputs` through the mixer into `model`'s rotors; `reference` is only
    /// reported (the loop measures the error against it).
    ///
    /// # Errors
    /// [`ControlError::Config`] for a non-finite input, or a vehicle of other than six
    /// rotors (the paper's mixer is the hexacopter's).
    pub fn new(
        model: &Model<ROTORS>,
        reference: impl Reference<ROTORS> + 'static,
        inputs: OpenLoopInputs,
    ) -> Result<Self, ControlError> {
        inputs.validate()?;
        if ROTORS != NU {
            return Err(ConfigError::new(
                "controller.kind",
                format!(
                    "\"open-loop\" is the paper's mixer of six rotors: this vehicle has {ROTORS}"
                ),
            )
            .into());
        }
        let v = &model.vehicle;
        let rpm = std::f64::consts::PI / 30.0;
        let OpenLoopInputs { u_p, u_r, u_y, u_t } = inputs;
        let omega = paper_mixer(u_p, u_r, u_y, u_t);
        // Each rotor's own k_T (a rotor table may give them apart; the presets share one).
        let rotors = v.rotors.rotors();
        let thrusts = Thrusts::<ROTORS>::from_fn(|i, _| rotors[i].thrust(omega[i] * rpm));
        let limits = ThrustLimits::new(v.params.t_min, v.params.t_max);
        Ok(Self {
            reference: Box::new(reference),
            thrusts,
            limits,
        })
    }

    /// The thrusts the mixer gives, N.
    #[must_use]
    pub fn thrusts(&self) -> Thrusts<ROTORS> {
        self.thrusts
    }
}

impl<const ROTORS: usize> Controller<ROTORS> for OpenLoopMixer<ROTORS> {
    fn step(
        &mut self,
        t: f64,
        _x: &hexa_model::State,
    ) -> Result<ControlOutput<ROTORS>, ControlError> {
        Ok(self.limits.output(t, self.thrusts, self.reference.at(t)))
    }

    fn rotor_failed(&mut self, index: usize) {
        self.limits.fail(index);
    }

    fn set_wind(&mut self, _wind_e: Vector3<f64>) {}

    fn name(&self) -> &'static str {
        "open-loop"
    }
}
