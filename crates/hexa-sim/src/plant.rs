//! The plant: the full nonlinear model, integrated at the plant step, with the rotor
//! limits applied physically (a failed rotor gives no thrust), optional first-order rotor
//! lag, mean wind plus Dryden turbulence, and constant body force and moment.

use hexa_model::layout::{P, U};
use hexa_model::{Disturbance, Integrator, Model, ModelError, State, Thrusts, NU};
use nalgebra::Vector3;

use crate::scenario::Scenario;
use crate::turbulence::Dryden;

/// The plant's state beyond the model: what the disturbances and rotors are doing.
#[derive(Debug, Clone)]
pub struct Plant<const ROTORS: usize = NU> {
    /// The true model (the plant's vehicle).
    pub model: Model<ROTORS>,
    /// How it is integrated.
    pub integrator: Integrator,
    /// The true state.
    pub x: State,
    /// Actual rotor thrusts, N (differ from the command only with rotor lag).
    pub thrusts: Thrusts<ROTORS>,
    /// Which rotors work.
    pub healthy: [bool; ROTORS],
    /// Mean wind, E, m/s (turbulence comes on top).
    pub mean_wind_e: Vector3<f64>,
    /// Body force, B, N.
    pub force_b: Vector3<f64>,
    /// Body moment, B, N m.
    pub moment_b: Vector3<f64>,
    turbulence: Dryden,
    /// The last wind the vehicle felt (mean + turbulence), E, m/s.
    pub wind_e: Vector3<f64>,
}

impl<const ROTORS: usize> Plant<ROTORS> {
    #[must_use]
    /// The plant at `x0`, hovering thrusts, no wind, force or moment.
    pub fn new(
        model: Model<ROTORS>,
        integrator: Integrator,
        x0: State,
        turbulence: Dryden,
    ) -> Self {
        let hover = model.vehicle.hover_thrusts();
        Self {
            model,
            integrator,
            x: x0,
            thrusts: hover,
            healthy: [true; ROTORS],
            mean_wind_e: Vector3::zeros(),
            force_b: Vector3::zeros(),
            moment_b: Vector3::zeros(),
            turbulence,
            wind_e: Vector3::zeros(),
        }
    }

    /// The plant `scenario` starts from: its vehicle, integrator, initial state and
    /// thrusts, mean wind, body force and moment, and turbulence with its seed (events
    /// are the loop's to apply).
    #[must_use]
    pub fn for_scenario(scenario: &Scenario<ROTORS>) -> Self {
        let d = scenario.disturbance();
        let mut plant = Self::new(
            Model::new(scenario.vehicle().clone()),
            scenario.integrator(),
            *scenario.initial(),
            Dryden::new(d.turbulence, d.seed),
        );
        plant.thrusts = scenario.initial_thrusts();
        plant.mean_wind_e = d.wind_e;
        plant.force_b = d.force_b;
        plant.moment_b = d.moment_b;
        plant
    }

    /// What the rotors can physically give for a command.
    fn realisable(&self, cmd: &Thrusts<ROTORS>) -> Thrusts<ROTORS> {
        let p = &self.model.vehicle.params;
        Thrusts::from_fn(|i, _| {
            if self.healthy[i] {
                cmd[i].clamp(p.t_min, p.t_max)
            } else {
                0.0
            }
        })
    }

    /// Advances by `dt` with the command held.
    ///
    /// # Errors
    /// [`ModelError`] when the state leaves the model's domain during the step.
    pub fn step(&mut self, cmd: &Thrusts<ROTORS>, dt: f64) -> Result<(), ModelError> {
        let target = self.realisable(cmd);
        let airspeed = (self.model_velocity_e() - self.mean_wind_e).norm();
        let gust = self.turbulence.step(
            dt,
            self.x[hexa_model::layout::Z],
            airspeed,
            &self.mean_wind_e,
        );
        self.wind_e = self.mean_wind_e + gust;
        let d = Disturbance {
            wind_e: self.wind_e,
            force_b: self.force_b,
            moment_b: self.moment_b,
        };
        let tau = self.model.vehicle.params.motor_tau;
        if tau > 0.0 {
            // Rotor lag: Ṫ = (T_cmd − T)/τ, integrated with the rigid body.
            let model = &self.model;
            let rhs = |(x, t): &(State, Thrusts<ROTORS>)| -> Result<_, ModelError> {
                Ok((model.f(x, t, &d)?, (target - t) / tau))
            };
            (self.x, self.thrusts) = self.integrator.step(rhs, &(self.x, self.thrusts), dt)?;
        } else {
            self.thrusts = target;
            let model = &self.model;
            let t = self.thrusts;
            self.x = self
                .integrator
                .step(|x: &State| model.f(x, &t, &d), &self.x, dt)?;
        }
        Ok(())
    }

    /// What an accelerometer reads now: the specific force in B of the thrusts on the
    /// rotors, the drag at the wind last felt and the body force ([`Model::specific_force`]).
    ///
    /// # Errors
    /// [`ModelError`] outside the model's domain.
    pub fn specific_force(&self) -> Result<Vector3<f64>, ModelError> {
        self.model
            .specific_force(&self.x, &self.thrusts, &self.disturbance())
    }

    /// What the body feels now beyond the commands: the wind last felt, force, moment.
    #[must_use]
    pub fn disturbance(&self) -> Disturbance {
        Disturbance {
            wind_e: self.wind_e,
            force_b: self.force_b,
            moment_b: self.moment_b,
        }
    }

    /// The lumped disturbance an estimator built on `model` is meant to estimate: the
    /// body force (B, N) and moment (B, N m) that make `model`, with the mean wind
    /// `wind_e` it was told, accelerate as the plant does now at the plant's state and the
    /// thrusts its rotors give. It holds the wind and loads the model was not told and
    /// the model's own errors: a model 10 % heavier than the plant needs
    /// `F_z = (m_model − m_plant) g` in hover.
    ///
    /// # Errors
    /// [`ModelError`] outside the model's domain.
    pub fn lumped_disturbance(
        &self,
        model: &Model<ROTORS>,
        wind_e: &Vector3<f64>,
    ) -> Result<[f64; 6], ModelError> {
        let truth = self.model.f(&self.x, &self.thrusts, &self.disturbance())?;
        let told = Disturbance {
            wind_e: *wind_e,
            ..Disturbance::none()
        };
        let believed = model.f(&self.x, &self.thrusts, &told)?;
        // The force enters the body-velocity rows as F/m and the moment the rate rows
        // as M/J (diagonal inertia): the shortfall in acceleration, scaled back.
        let p = &model.vehicle.params;
        let dv = truth.fixed_rows::<3>(U) - believed.fixed_rows::<3>(U);
        let dw = truth.fixed_rows::<3>(P) - believed.fixed_rows::<3>(P);
        Ok([
            p.m * dv[0],
            p.m * dv[1],
            p.m * dv[2],
            p.jx * dw[0],
            p.jy * dw[1],
            p.jz * dw[2],
        ])
    }

    /// Velocity in E, m/s.
    #[must_use]
    pub fn velocity_e(&self) -> Vector3<f64> {
        self.model_velocity_e()
    }

    fn model_velocity_e(&self) -> Vector3<f64> {
        hexa_model::dynamics::rotation(&hexa_model::euler(&self.x))
            * hexa_model::velocity_b(&self.x)
    }
}
