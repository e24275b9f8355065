//! What a checked problem builds: the controller's model and reference, the controller
//! with its wrappers, the estimator, and the loop that flies them.

use hexa_control::{
    CascadeController, ConfigError, ControlError, Controller, ControllerKind, FlatnessReference,
    LqrController, Mpc, OpenLoopMixer, Se3Controller,
};
use hexa_estimation::{DisturbanceObserver, Ekf};
use hexa_model::{Actuator, Model, Thrusts};

use super::{EstimatorKind, Problem};
use crate::run::{RunOutput, Simulation};
use crate::sensors::SimulatedSensors;

impl<const ROTORS: usize> Problem<ROTORS> {
    /// The controller's model.
    #[must_use]
    pub fn controller_model(&self) -> Model<ROTORS> {
        Model::new(self.controller_vehicle.clone())
    }

    /// The reference the controller tracks: the trajectory through the flatness map of
    /// the controller's vehicle, with the known mean wind.
    #[must_use]
    pub fn reference(&self) -> FlatnessReference<ROTORS> {
        FlatnessReference::new(
            self.trajectory.clone(),
            self.controller_model(),
            self.scenario.disturbance().wind_e,
        )
    }

    /// The MPC the problem describes (whatever its controller kind), told the mean wind.
    ///
    /// # Errors
    /// [`ControlError`] for a backend that is not built in or fails to set up.
    fn build_mpc_n(&self) -> Result<Mpc<ROTORS>, ControlError> {
        let mut mpc = Mpc::new(
            self.controller_model(),
            self.reference(),
            self.controller.mpc.clone(),
        )?;
        mpc.set_wind(self.scenario.disturbance().wind_e);
        if self.on_reference {
            mpc.set_acting(&self.initial_thrusts());
        }
        Ok(mpc)
    }

    /// The controller the problem asks for, with the controller's own vehicle and the
    /// known mean wind, wrapped for the rotor lag and the delay where the file asks.
    ///
    /// # Errors
    /// [`ControlError`] when it cannot be built.
    fn build_controller_n(&self) -> Result<Box<dyn Controller<ROTORS>>, ControlError> {
        let model = self.controller_model();
        let ctl: Box<dyn Controller<ROTORS>> = match self.controller.kind {
            ControllerKind::Lqr => {
                if self.controller.lag_compensation && model.vehicle.rotors.lateral() {
                    // Measured: the figure-8 at cant 0.2 rad with a 30 ms lag diverges in
                    // 2 s (the flat hexacopter flies, and cant 0.1 does, 2.3 times its
                    // ideal); rather than guess a safe cant, every lateral airframe is
                    // refused. The MPC bounds the thrust rate to what the rotors follow.
                    return Err(ConfigError::new(
                        "controller.lag_compensation",
                        "the LQR is not flown through the lag prefilter on rotors that give a lateral force (cant, tilted axes): its unconstrained differential-thrust gains saturate the prefiltered rotors and the loop diverges; use kind = \"mpc\", which plans within the rotors' thrust rate",
                    )
                    .into());
                }
                let m = &self.controller.mpc;
                Box::new(LqrController::new(
                    &model,
                    self.reference(),
                    m.weights(),
                    m.period(),
                )?)
            }
            ControllerKind::Mpc => Box::new(self.build_mpc_n()?),
            ControllerKind::OpenLoop => {
                let Some(inputs) = self.controller.open_loop else {
                    return Err(ConfigError::new(
                        "controller.open_loop",
                        "kind \"open-loop\" needs [controller.open_loop] inputs",
                    )
                    .into());
                };
                Box::new(OpenLoopMixer::new(&model, self.reference(), inputs)?)
            }
            ControllerKind::Se3 => {
                let gains = self.controller.se3.gains(
                    self.controller.mpc.period(),
                    self.controller_vehicle.params.motor_tau,
                );
                Box::new(Se3Controller::new(model, self.reference(), gains)?)
            }
            ControllerKind::Cascade => Box::new(CascadeController::new(
                model,
                self.reference(),
                self.controller.cascade,
                self.controller.mpc.period(),
            )?),
        };
        let mut ctl = self.wrapped_n(ctl)?;
        ctl.set_wind(self.scenario.disturbance().wind_e);
        Ok(ctl)
    }

    /// Flies the problem's controller through its scenario; `progress(done, total)` after
    /// each control step.
    ///
    /// # Errors
    /// [`ControlError`] only for a controller that cannot be built; a state leaving the
    /// domain ends the run as diverged (in the summary), it is not an error.
    fn run_n(
        &self,
        progress: &mut dyn FnMut(usize, usize),
    ) -> Result<RunOutput<ROTORS>, ControlError> {
        let mut ctl = self.build_controller_n()?;
        self.run_with_n(ctl.as_mut(), progress)
    }

    /// `ctl` wrapped as the file asks: the rotor-lag prefilter, then the delay
    /// compensation (outermost: it plans for when the prefiltered command acts). For a
    /// controller built outside the file (an inspected MPC, another backend) that should
    /// fly as the file's would.
    ///
    /// # Errors
    /// [`ControlError`] when a wrapper refuses the file's lag or delay.
    fn wrapped_n<'a>(
        &self,
        ctl: Box<dyn Controller<ROTORS> + 'a>,
    ) -> Result<Box<dyn Controller<ROTORS> + 'a>, ControlError> {
        let mut ctl = ctl;
        let v = &self.controller_vehicle;
        let hover = self.initial_thrusts();
        if self.controller.lag_compensation {
            ctl = Box::new(hexa_control::LagCompensated::new(
                ctl,
                v.params.motor_tau,
                self.controller.mpc.period(),
                v.params.t_min,
                v.params.t_max,
                hover,
            )?);
        }
        let delay = self.controller.delay;
        if delay > 0.0 && self.controller.delay_compensation {
            ctl = Box::new(hexa_control::DelayCompensated::new(
                ctl,
                Box::new(self.reference()),
                self.controller_model(),
                self.actuator(),
                hover,
            )?);
        }
        Ok(ctl)
    }

    /// The thrusts the controller's side knows to act at the start: the reference's when
    /// the run starts on it, else its own vehicle's hover thrust.
    #[must_use]
    pub fn initial_thrusts(&self) -> Thrusts<ROTORS> {
        if self.on_reference {
            self.scenario.initial_thrusts()
        } else {
            self.controller_vehicle.hover_thrusts()
        }
    }

    /// How the controller's side knows its commands to act: after the file's delay,
    /// through the controller vehicle's rotor lag when it compensates it (an
    /// uncompensated lag is a model error it does not know of), within its thrust limits,
    /// at the control rate. The delay predictor, the lag prefilter and the estimators all
    /// read the thrust that acts from a timeline of this actuator.
    #[must_use]
    pub fn actuator(&self) -> Actuator {
        let p = &self.controller_vehicle.params;
        let tau = if self.controller.lag_compensation {
            p.motor_tau
        } else {
            0.0
        };
        Actuator::immediate(p.t_min, p.t_max, self.scenario.control_rate())
            .with_delay(self.controller.delay)
            .with_lag(tau)
    }

    /// Seconds from computing a command to its acting, and whether the controller
    /// compensates it.
    #[must_use]
    pub fn delay(&self) -> (f64, bool) {
        (self.controller.delay, self.controller.delay_compensation)
    }

    /// The EKF the problem's `[estimator]` asks for, as the loop flies it: on the
    /// controller's model and the file's sensors, started at t = 0 from the file's
    /// initial estimate, reading the commands through [`Problem::actuator`].
    ///
    /// # Errors
    /// [`ConfigError`] (`estimator.kind`) for a problem without an EKF, and as
    /// [`Ekf::new`].
    fn build_ekf_n(&self) -> Result<Ekf<ROTORS>, ConfigError> {
        let e = self
            .estimation
            .as_ref()
            .filter(|e| e.kind == EstimatorKind::Ekf)
            .ok_or_else(|| {
                ConfigError::new("estimator.kind", "the problem has no EKF (kind = \"ekf\")")
            })?;
        let x0 = e.initial_estimate(self.scenario.initial());
        Ekf::new(
            self.controller_model(),
            e.spec,
            e.ekf,
            0.0,
            &x0,
            self.initial_thrusts(),
        )?
        .with_actuator(self.actuator())
    }

    /// The disturbance observer as the loop flies it with `[estimator] kind =
    /// "observer"`: on the controller's model, told the mean wind, with the file's time
    /// constant (the default one for a file that asks for another estimator or none),
    /// reading the commands through [`Problem::actuator`].
    ///
    /// # Errors
    /// As [`DisturbanceObserver::new`].
    fn build_observer_n(&self) -> Result<DisturbanceObserver<ROTORS>, ConfigError> {
        let time_constant = self
            .estimation
            .as_ref()
            .filter(|e| e.kind == EstimatorKind::Observer)
            .map_or(super::estimation::OBSERVER_TIME_CONSTANT, |e| {
                e.time_constant
            });
        DisturbanceObserver::new(
            self.controller_model(),
            self.scenario.disturbance().wind_e,
            time_constant,
            self.initial_thrusts(),
        )?
        .with_actuator(self.actuator())
    }

    /// As [`Problem::run`], with a controller the caller built (tests inject faulty ones).
    ///
    /// # Errors
    /// As [`Problem::run`], and the work limit for the controller's horizon.
    fn run_with_n(
        &self,
        ctl: &mut dyn Controller<ROTORS>,
        progress: &mut dyn FnMut(usize, usize),
    ) -> Result<RunOutput<ROTORS>, ControlError> {
        let sim = Simulation::new(&self.scenario, ctl)?
            .with_lap(self.lap())
            .with_delay(self.controller.delay)?;
        let Some(e) = &self.estimation else {
            return Ok(sim.run(progress));
        };
        if e.kind == EstimatorKind::Observer {
            return Ok(sim.with_estimator(self.build_observer_n()?).run(progress));
        }
        let sim = sim.with_sensors(SimulatedSensors::new(e.spec, e.seed));
        Ok(match e.kind {
            EstimatorKind::Truth | EstimatorKind::Observer => sim.run(progress),
            EstimatorKind::Ekf => sim.with_estimator(self.build_ekf_n()?).run(progress),
        })
    }
}

/// What a problem builds and flies, for code generic over the rotor count (`where
/// Problem<N>: Flight<N>`). Each count's problem has the same methods as its own, and
/// both are compiled here once per count: a crate that flies a problem does not compile
/// the controllers, the estimators and the loop again.
pub trait Flight<const ROTORS: usize> {
    /// As [`Problem::build_mpc`].
    ///
    /// # Errors
    /// As [`Problem::build_mpc`].
    fn build_mpc(&self) -> Result<Mpc<ROTORS>, ControlError>;
    /// As [`Problem::build_controller`].
    ///
    /// # Errors
    /// As [`Problem::build_controller`].
    fn build_controller(&self) -> Result<Box<dyn Controller<ROTORS>>, ControlError>;
    /// As [`Problem::run`].
    ///
    /// # Errors
    /// As [`Problem::run`].
    fn run(
        &self,
        progress: &mut dyn FnMut(usize, usize),
    ) -> Result<RunOutput<ROTORS>, ControlError>;
    /// As [`Problem::run_with`].
    ///
    /// # Errors
    /// As [`Problem::run_with`].
    fn run_with(
        &self,
        ctl: &mut dyn Controller<ROTORS>,
        progress: &mut dyn FnMut(usize, usize),
    ) -> Result<RunOutput<ROTORS>, ControlError>;
}

/// The flying methods of the problems of each rotor count, as inherent methods (no import
/// needed) and as [`Flight`].
macro_rules! flights {
    ($($n:literal),*) => {$(
        impl Problem<$n> {
            /// The MPC the problem describes (whatever its controller kind), told the mean
            /// wind.
            ///
            /// # Errors
            /// [`ControlError`] for a backend that is not built in or fails to set up.
            pub fn build_mpc(&self) -> Result<Mpc<$n>, ControlError> {
                self.build_mpc_n()
            }

            /// The controller the problem asks for, with the controller's own vehicle and
            /// the known mean wind, wrapped for the rotor lag and the delay where the file
            /// asks.
            ///
            /// # Errors
            /// [`ControlError`] when it cannot be built.
            pub fn build_controller(&self) -> Result<Box<dyn Controller<$n>>, ControlError> {
                self.build_controller_n()
            }

            /// Flies the problem's controller through its scenario; `progress(done,
            /// total)` after each control step.
            ///
            /// # Errors
            /// [`ControlError`] only for a controller that cannot be built; a state leaving
            /// the domain ends the run as diverged (in the summary), it is not an error.
            pub fn run(
                &self,
                progress: &mut dyn FnMut(usize, usize),
            ) -> Result<RunOutput<$n>, ControlError> {
                self.run_n(progress)
            }

            /// `ctl` wrapped as the file asks: the rotor-lag prefilter, then the delay
            /// compensation (outermost: it plans for when the prefiltered command acts).
            /// For a controller built outside the file (an inspected MPC, another
            /// backend) that should fly as the file's would.
            ///
            /// # Errors
            /// [`ControlError`] when a wrapper refuses the file's lag or delay.
            pub fn wrapped<'a>(
                &self,
                ctl: Box<dyn Controller<$n> + 'a>,
            ) -> Result<Box<dyn Controller<$n> + 'a>, ControlError> {
                self.wrapped_n(ctl)
            }

            /// The EKF the problem's `[estimator]` describes.
            ///
            /// # Errors
            /// [`ConfigError`] without an EKF in the problem, or for its settings.
            pub fn build_ekf(&self) -> Result<Ekf<$n>, ConfigError> {
                self.build_ekf_n()
            }

            /// The disturbance observer on the controller's model.
            ///
            /// # Errors
            /// [`ConfigError`] for its settings.
            pub fn build_observer(&self) -> Result<DisturbanceObserver<$n>, ConfigError> {
                self.build_observer_n()
            }

            /// Flies `ctl` (built outside the problem) through the problem's scenario,
            /// with its sensors and estimator.
            ///
            /// # Errors
            /// As [`Problem::run`].
            pub fn run_with(
                &self,
                ctl: &mut dyn Controller<$n>,
                progress: &mut dyn FnMut(usize, usize),
            ) -> Result<RunOutput<$n>, ControlError> {
                self.run_with_n(ctl, progress)
            }
        }

        impl Flight<$n> for Problem<$n> {
            fn build_mpc(&self) -> Result<Mpc<$n>, ControlError> {
                self.build_mpc_n()
            }
            fn build_controller(&self) -> Result<Box<dyn Controller<$n>>, ControlError> {
                self.build_controller_n()
            }
            fn run(
                &self,
                progress: &mut dyn FnMut(usize, usize),
            ) -> Result<RunOutput<$n>, ControlError> {
                self.run_n(progress)
            }
            fn run_with(
                &self,
                ctl: &mut dyn Controller<$n>,
                progress: &mut dyn FnMut(usize, usize),
            ) -> Result<RunOutput<$n>, ControlError> {
                self.run_with_n(ctl, progress)
            }
        }
    )*};
}

flights!(4, 6, 8, 12);
