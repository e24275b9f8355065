//! A problem and its controller of any rotor count the types are built for, chosen when
//! the file is read: what code that does not know the count holds (the CLI, the Python
//! and C interfaces), each use dispatched once per count by the macros.

use hexa_control::{ConfigError, ControlError, Controller, ControllerKind};

use super::Problem;

/// A problem of any rotor count the types are built for, as [`load_any`](super::load_any)
/// reads it.
#[derive(Debug, Clone)]
pub enum AnyProblem {
    /// A quadrotor (or any four-rotor table).
    Four(Problem<4>),
    /// A hexacopter, the paper's by default.
    Six(Problem<6>),
    /// An octocopter or X8.
    Eight(Problem<8>),
    /// Twelve rotors (a table).
    Twelve(Problem<12>),
}

/// Runs `$body` with `$p` bound to the problem inside an [`AnyProblem`], whatever its
/// rotor count (the body is compiled once per count).
#[macro_export]
macro_rules! with_problem {
    ($any:expr, $p:ident => $body:expr) => {
        match $any {
            $crate::AnyProblem::Four($p) => $body,
            $crate::AnyProblem::Six($p) => $body,
            $crate::AnyProblem::Eight($p) => $body,
            $crate::AnyProblem::Twelve($p) => $body,
        }
    };
}

/// The [`AnyProblem`] `$f` makes of the problem `$p` an [`AnyProblem`] holds (moved):
/// `$f` is a `Result<Problem<N>, E>` of the same count, and so is the answer.
#[macro_export]
macro_rules! map_problem {
    ($any:expr, $p:ident => $f:expr) => {
        match $any {
            $crate::AnyProblem::Four($p) => $f.map($crate::AnyProblem::Four),
            $crate::AnyProblem::Six($p) => $f.map($crate::AnyProblem::Six),
            $crate::AnyProblem::Eight($p) => $f.map($crate::AnyProblem::Eight),
            $crate::AnyProblem::Twelve($p) => $f.map($crate::AnyProblem::Twelve),
        }
    };
}

/// A controller of any rotor count, as [`AnyProblem::build_controller`] builds it.
pub enum AnyController {
    /// Commanding four rotors.
    Four(Box<dyn Controller<4>>),
    /// Commanding six.
    Six(Box<dyn Controller<6>>),
    /// Commanding eight.
    Eight(Box<dyn Controller<8>>),
    /// Commanding twelve.
    Twelve(Box<dyn Controller<12>>),
}

/// Runs `$body` with `$c` bound to the controller inside an [`AnyController`].
#[macro_export]
macro_rules! with_controller {
    ($any:expr, $c:ident => $body:expr) => {
        match $any {
            $crate::AnyController::Four($c) => $body,
            $crate::AnyController::Six($c) => $body,
            $crate::AnyController::Eight($c) => $body,
            $crate::AnyController::Twelve($c) => $body,
        }
    };
}

impl AnyProblem {
    /// The rotor count of the plant's vehicle.
    #[must_use]
    pub fn rotor_count(&self) -> usize {
        with_problem!(self, p => p.scenario().vehicle().rotors.count())
    }

    /// The same problem flown by a controller of `kind`.
    ///
    /// # Errors
    /// As [`Problem::with_controller_kind`].
    pub fn with_controller_kind(self, kind: ControllerKind) -> Result<Self, ConfigError> {
        map_problem!(self, p => p.with_controller_kind(kind))
    }

    /// The controller the problem asks for, as [`Problem::build_controller`] builds it.
    ///
    /// # Errors
    /// As [`Problem::build_controller`].
    pub fn build_controller(&self) -> Result<AnyController, ControlError> {
        Ok(match self {
            Self::Four(p) => AnyController::Four(p.build_controller()?),
            Self::Six(p) => AnyController::Six(p.build_controller()?),
            Self::Eight(p) => AnyController::Eight(p.build_controller()?),
            Self::Twelve(p) => AnyController::Twelve(p.build_controller()?),
        })
    }
}

impl AnyController {
    /// The rotor count the controller commands.
    #[must_use]
    pub fn rotor_count(&self) -> usize {
        fn count<const ROTORS: usize>(_: &dyn Controller<ROTORS>) -> usize {
            ROTORS
        }
        with_controller!(self, c => count(c.as_ref()))
    }
}
