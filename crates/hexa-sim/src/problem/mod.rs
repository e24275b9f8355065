//! Problem files: the TOML format of docs/problem-files.md (serde, unknown keys refused), read
//! into the library's own checked types: a [`Scenario`], a trajectory and the
//! controller's settings ([`MpcConfig`], [`Weights`](hexa_control::Weights), …), which
//! build the reference and the controller. The checks live in those types; the loader
//! adds what only it knows: the file, the key and its line, and unknown keys.
//!
//! - `file`: the schema serde reads and schemars describes;
//! - `estimation`: the `[sensors]` and `[estimator]` tables, read and checked;
//! - `vehicle`: the `[vehicle]` table, and vehicle files read alone;
//! - `check`: the rest of the file read into checked types;
//! - `build`: what a checked problem builds and flies;
//! - `any`: a problem and its controller of any rotor count.

mod any;
pub use any::{AnyController, AnyProblem};
mod build;
pub use build::Flight;
mod check;
mod estimation;
mod file;
mod vehicle;

use hexa_control::{
    CascadeGains, ConfigError, ControllerKind, MpcConfig, OpenLoopInputs, Se3Settings, SolverKind,
    Trajectory,
};
use hexa_model::{Vehicle, NU};

use crate::scenario::Scenario;
pub use crate::source::ProblemError;

pub(crate) use check::stem;
pub use check::{load, load_any, parse, parse_any, parse_trajectory};
pub use estimation::{EstimationSettings, EstimatorKind};
pub(crate) use file::{File, SweepFile};
pub use vehicle::{load_any_vehicle, load_vehicle};

/// The controller a problem asks for, in checked types.
#[derive(Debug, Clone, PartialEq)]
pub struct ControllerSettings<const ROTORS: usize = NU> {
    kind: ControllerKind,
    /// Seconds from computing a command to its acting.
    delay: f64,
    /// Whether the controller compensates the delay.
    delay_compensation: bool,
    /// Whether the commands are prefiltered for the controller vehicle's rotor lag.
    lag_compensation: bool,
    /// The MPC's settings; the LQR reads its weights and period.
    mpc: MpcConfig<ROTORS>,
    open_loop: Option<OpenLoopInputs>,
    /// The SE(3) controller's bandwidths the file gives (the rule's for the others, at
    /// the controller's rate and rotor lag when it is built).
    se3: Se3Settings,
    /// The cascade's gains (PX4's defaults unless `[controller.cascade]`).
    cascade: CascadeGains,
}

/// A problem file, read into checked types: a scenario, a trajectory, the controller's
/// settings and its own model. Changed only through methods that check.
#[derive(Debug, Clone)]
pub struct Problem<const ROTORS: usize = NU> {
    scenario: Scenario<ROTORS>,
    trajectory: Trajectory,
    /// The vehicle the controller believes in (the plant's unless `[controller.vehicle]`).
    controller_vehicle: Vehicle<ROTORS>,
    controller: ControllerSettings<ROTORS>,
    /// Sensors and estimator; `None`: the ideal measurement of the true state.
    estimation: Option<EstimationSettings>,
    /// Whether the run starts on the reference (`[initial] from = "reference"`): its
    /// thrusts act at the start, and the controller's side is told so.
    on_reference: bool,
}

impl<const ROTORS: usize> Problem<ROTORS> {
    /// The scenario: plant, timing, disturbances, events.
    #[must_use]
    pub fn scenario(&self) -> &Scenario<ROTORS> {
        &self.scenario
    }

    /// The problem's name (the file's stem unless it says otherwise).
    #[must_use]
    pub fn name(&self) -> &str {
        self.scenario.name()
    }

    /// The flat-output trajectory the controller tracks.
    #[must_use]
    pub fn trajectory(&self) -> &Trajectory {
        &self.trajectory
    }

    /// The vehicle the controller believes in.
    #[must_use]
    pub fn controller_vehicle(&self) -> &Vehicle<ROTORS> {
        &self.controller_vehicle
    }

    /// The controller kind.
    #[must_use]
    pub fn controller_kind(&self) -> ControllerKind {
        self.controller.kind
    }

    /// The MPC's settings (the LQR reads its weights and period).
    #[must_use]
    pub fn mpc_config(&self) -> &MpcConfig<ROTORS> {
        &self.controller.mpc
    }

    /// The open-loop inputs, if the file gives them.
    #[must_use]
    pub fn open_loop(&self) -> Option<OpenLoopInputs> {
        self.controller.open_loop
    }

    /// The same flown by another kind of controller.
    ///
    /// # Errors
    /// [`ConfigError`] for `open-loop` without inputs, or an MPC whose work over the
    /// run is beyond the limit.
    pub fn with_controller_kind(mut self, kind: ControllerKind) -> Result<Self, ConfigError> {
        if kind == ControllerKind::OpenLoop && self.controller.open_loop.is_none() {
            return Err(ConfigError::new(
                "controller.kind",
                format!(
                    "open-loop: {} has no [controller.open_loop] inputs",
                    self.name()
                ),
            ));
        }
        self.controller.kind = kind;
        self.check_budget()?;
        Ok(self)
    }

    /// The same with the MPC on another QP backend (at its default tolerances).
    #[must_use]
    pub fn with_solver(mut self, solver: SolverKind) -> Self {
        self.controller.mpc = self.controller.mpc.clone().with_solver(solver);
        self
    }

    /// The same with horizon N.
    ///
    /// # Errors
    /// [`ConfigError`] for a horizon outside 1..=[`hexa_control::MAX_HORIZON`] or more
    /// MPC work over the run than the limit.
    pub fn with_horizon(mut self, horizon: usize) -> Result<Self, ConfigError> {
        self.controller.mpc = self.controller.mpc.clone().with_horizon(horizon)?;
        self.check_budget()?;
        Ok(self)
    }

    /// The same with other MPC settings; the period must stay the control period.
    ///
    /// # Errors
    /// [`ConfigError`] for another period, or more MPC work than the limit.
    pub fn with_mpc_config(mut self, cfg: MpcConfig<ROTORS>) -> Result<Self, ConfigError> {
        if cfg.period() != self.controller.mpc.period() {
            return Err(ConfigError::new(
                "controller.rate",
                format!(
                    "the MPC's period {} s is not the control period {} s",
                    cfg.period(),
                    self.controller.mpc.period()
                ),
            ));
        }
        self.controller.mpc = cfg;
        self.check_budget()?;
        Ok(self)
    }

    /// The same with another turbulence seed (and sensor seed, with sensors).
    #[must_use]
    pub fn with_seed(mut self, seed: u64) -> Self {
        self.scenario.disturbance_mut().seed = seed;
        if let Some(e) = &mut self.estimation {
            e.seed = seed;
        }
        self
    }

    /// The sensors and estimator, if the problem has them.
    #[must_use]
    pub fn estimation(&self) -> Option<&EstimationSettings> {
        self.estimation.as_ref()
    }

    /// The same with other sensors and estimator (`None`: the ideal measurement).
    ///
    /// # Errors
    /// [`ConfigError`] when the sensors do not check against the plant step.
    pub fn with_estimation(mut self, e: Option<EstimationSettings>) -> Result<Self, ConfigError> {
        if let Some(e) = e.as_ref().filter(|e| e.kind != EstimatorKind::Observer) {
            e.spec.validate(self.scenario.dt())?;
            e.ekf.validate()?;
            hexa_estimation::ekf::filter_rate(&e.spec, &e.ekf)?;
        }
        self.estimation = e;
        Ok(self)
    }

    /// The same flown for `duration` s.
    ///
    /// # Errors
    /// As [`Scenario::with_duration`], or more MPC work than the limit.
    pub fn with_duration(mut self, duration: f64) -> Result<Self, ConfigError> {
        self.scenario = self.scenario.with_duration(duration)?;
        self.check_budget()?;
        Ok(self)
    }

    /// The same in another scenario (its control rate must stay the problem's).
    ///
    /// # Errors
    /// [`ConfigError`] for another control rate, or more MPC work than the limit.
    pub fn with_scenario(mut self, scenario: Scenario<ROTORS>) -> Result<Self, ConfigError> {
        if scenario.control_rate() != self.scenario.control_rate() {
            return Err(ConfigError::new(
                "controller.rate",
                format!(
                    "{} Hz: the scenario's control rate must stay {} Hz",
                    scenario.control_rate(),
                    self.scenario.control_rate()
                ),
            ));
        }
        self.scenario = scenario;
        self.check_budget()?;
        Ok(self)
    }

    pub(crate) fn scenario_mut(&mut self) -> &mut Scenario<ROTORS> {
        &mut self.scenario
    }

    fn check_budget(&self) -> Result<(), ConfigError> {
        if self.controller.kind == ControllerKind::Mpc {
            self.scenario
                .check_stage_steps(self.controller.mpc.horizon())?;
        }
        Ok(())
    }

    /// The period of a periodic reference (a lap), s.
    #[must_use]
    pub fn lap(&self) -> Option<f64> {
        self.trajectory.period()
    }
}
