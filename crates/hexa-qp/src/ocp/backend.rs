//! The interface of an optimal-control QP backend, and any flat backend behind it.

use std::time::Instant;

use nalgebra::SVector;

use super::OcpQp;
use crate::{Qp, QpBackend, QpError, QpResult};

/// What a backend did since its report was last taken ([`OcpBackend::take_report`]), in
/// its own terms: each backend's phases are its own, and a caller that wants one looks
/// for it in the backend's variant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum BackendReport {
    /// A general QP backend behind [`Flattened`] (Clarabel, OSQP).
    Flat(FlatReport),
    /// The Riccati backend ([`crate::RiccatiBackend`]).
    Riccati(RiccatiReport),
}

/// How a backend reached its last answer: what a step's time is explained by.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SolvePath {
    /// The Riccati backend's active-set guess, made and factorised before the
    /// measurement, held for it: one forward pass after the measurement.
    Held,
    /// An active-set guess made after the measurement held (the Riccati backend: one
    /// recursion per guess).
    ActiveSet,
    /// An interior point ran (the Riccati backend's after its guesses failed, in
    /// `prepare` where it can, its answer polished; or Clarabel's).
    InteriorPoint,
    /// ADMM iterations ran (OSQP).
    Admm,
}

impl SolvePath {
    /// Every path, in the order the summary lists them.
    pub const ALL: [Self; 4] = [Self::Held, Self::ActiveSet, Self::InteriorPoint, Self::Admm];

    /// The path's name in `log.csv` and `summary.json`.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Self::Held => "held",
            Self::ActiveSet => "active_set",
            Self::InteriorPoint => "interior_point",
            Self::Admm => "admm",
        }
    }
}

/// A flat backend's time, µs, and how it solved.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct FlatReport {
    /// Writing the stages into the flat form and the backend taking them.
    pub update_us: f64,
    /// The solver's run (Clarabel's interior point, OSQP's ADMM with its own update).
    pub solve_us: f64,
    /// The solver's method ([`QpBackend::path`]), if it solved since the last report.
    pub path: Option<SolvePath>,
}

/// The Riccati backend's phases, µs, and whether its prepared work held.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RiccatiReport {
    /// Taking the values (`update`, and `prepare`'s share of it).
    pub update_us: f64,
    /// In `prepare`: the active-set guess's factorisation and solve, that is the whole
    /// backward recursion (where every guess fails, with the interior point and the
    /// polish of its answer).
    pub backward_us: f64,
    /// In `feedback`: the correction for the measured state (stage-0 gain, a forward
    /// pass, the guess's checks) when the prepared guess holds.
    pub forward_us: f64,
    /// The interior point in `feedback` (when the prepared work fails, after any new
    /// guesses), or a whole `solve`.
    pub solve_us: f64,
    /// Whether the `feedback` since the last report was settled by the work its
    /// `prepare` did (the active-set guess, or the interior point's polished answer, held
    /// for the measured state); `None` if there was none.
    pub prepared_held: Option<bool>,
    /// How the last answer was reached, if there was one since the last report.
    pub path: Option<SolvePath>,
    /// Recursions the active-set guesses took since the last report, before the
    /// measurement and after it.
    pub guesses: u32,
}

impl BackendReport {
    /// Whether the work prepared before the measurement settled the answer, for a backend
    /// that prepares any (the Riccati backend's active-set guess); `None` otherwise.
    #[must_use]
    pub fn prepared_held(&self) -> Option<bool> {
        match self {
            Self::Riccati(r) => r.prepared_held,
            Self::Flat(_) => None,
        }
    }

    /// How the backend reached its last answer, if it gave one since the report began.
    #[must_use]
    pub fn path(&self) -> Option<SolvePath> {
        match self {
            Self::Riccati(r) => r.path,
            Self::Flat(f) => f.path,
        }
    }

    /// This report followed by `later`'s (the same backend): times and guesses added,
    /// the rest `later`'s. A report of another backend's replaces this one.
    #[must_use]
    pub fn then(self, later: Self) -> Self {
        match (self, later) {
            (Self::Flat(a), Self::Flat(b)) => Self::Flat(FlatReport {
                update_us: a.update_us + b.update_us,
                solve_us: a.solve_us + b.solve_us,
                path: b.path.or(a.path),
            }),
            (Self::Riccati(a), Self::Riccati(b)) => Self::Riccati(RiccatiReport {
                update_us: a.update_us + b.update_us,
                backward_us: a.backward_us + b.backward_us,
                forward_us: a.forward_us + b.forward_us,
                solve_us: a.solve_us + b.solve_us,
                prepared_held: b.prepared_held,
                path: b.path.or(a.path),
                guesses: a.guesses + b.guesses,
            }),
            (_, b) => b,
        }
    }
}

/// Microseconds since `start`.
pub(crate) fn us_since(start: Instant) -> f64 {
    start.elapsed().as_secs_f64() * 1e6
}

/// A solver of optimal-control QPs: structure fixed at set-up, values overwritten per
/// solve, status as a value, answers in the flat layout of the module docs.
/// Implementations must not allocate in `update` or `solve` beyond what an underlying
/// solver does itself.
pub trait OcpBackend<const NX: usize, const NU: usize>: Send {
    /// Name as on the command line.
    fn name(&self) -> &'static str;
    /// Copies the values of `ocp` (same structure as at set-up) into the backend.
    ///
    /// # Errors
    /// [`QpError::Update`] if the structure differs or a value that must stay finite is not.
    fn update(&mut self, ocp: &OcpQp<NX, NU>) -> Result<(), QpError>;
    /// Whether [`OcpBackend::warm_start`] does anything.
    fn uses_warm_start(&self) -> bool {
        false
    }
    /// Hints a primal starting point in the flat layout.
    fn warm_start(&mut self, _z: &[f64]) {}
    /// Solves with the current values.
    fn solve(&mut self) -> QpResult<'_>;

    /// First phase of a real-time step, before the initial state is known: takes the
    /// values of `ocp` (stage 0's affine term `b_0` provisional, from a predicted initial
    /// state) and does whatever part of the solve does not depend on `b_0`. A warm start
    /// is given before this call. The default takes the values and does nothing else.
    ///
    /// # Errors
    /// As [`OcpBackend::update`].
    fn prepare(&mut self, ocp: &OcpQp<NX, NU>) -> Result<(), QpError> {
        self.update(ocp)
    }

    /// Second phase: solves the prepared problem with stage 0's affine term replaced by
    /// `b0` (the only value the measured initial state changes, `A_0 x_0` being part of
    /// it). Called once after each [`OcpBackend::prepare`].
    ///
    /// # Errors
    /// What `prepare` or a backend's update refused (the step has no answer).
    fn feedback(&mut self, b0: &SVector<f64, NX>) -> Result<QpResult<'_>, QpError>;

    /// What the backend did since this was last called (its phases' time, and what else
    /// it reports), and starts again; `None` for a backend that reports nothing.
    fn take_report(&mut self) -> Option<BackendReport> {
        None
    }
}

/// A general sparse [`QpBackend`] solving optimal-control QPs through their flat form:
/// the flat structure is built once, each update rewrites its values in place.
///
/// In the real-time split, `prepare` only writes the flat values; `feedback` is the whole
/// solve (update, warm start, solve): a general backend has no part that does not depend
/// on the initial state.
pub struct Flattened<B: QpBackend> {
    qp: Qp,
    backend: B,
    /// The warm start given before `prepare`, passed on after the update in `feedback`.
    warm: Vec<f64>,
    warm_pending: bool,
    /// What `prepare` did: the values are written (else `feedback` reports the error).
    prepared: Result<(), QpError>,
    times: FlatReport,
}

impl<B: QpBackend> Flattened<B> {
    /// Flattens `ocp` and builds the backend from the flat problem with `make`.
    ///
    /// # Errors
    /// Whatever `make` returns.
    pub fn new<const NX: usize, const NU: usize>(
        ocp: &OcpQp<NX, NU>,
        make: impl FnOnce(&Qp) -> Result<B, QpError>,
    ) -> Result<Self, QpError> {
        let qp = ocp.flatten();
        let backend = make(&qp)?;
        Ok(Self {
            warm: vec![0.0; qp.n],
            warm_pending: false,
            prepared: Ok(()),
            times: FlatReport::default(),
            qp,
            backend,
        })
    }

    /// The flat problem as last written.
    #[must_use]
    pub fn qp(&self) -> &Qp {
        &self.qp
    }

    /// The wrapped backend.
    #[must_use]
    pub fn backend(&self) -> &B {
        &self.backend
    }
}

impl<B: QpBackend, const NX: usize, const NU: usize> OcpBackend<NX, NU> for Flattened<B> {
    fn name(&self) -> &'static str {
        self.backend.name()
    }

    fn update(&mut self, ocp: &OcpQp<NX, NU>) -> Result<(), QpError> {
        let start = Instant::now();
        let done = self.write(ocp).and_then(|()| self.backend.update(&self.qp));
        self.times.update_us += us_since(start);
        done
    }

    fn uses_warm_start(&self) -> bool {
        self.backend.uses_warm_start()
    }

    fn warm_start(&mut self, z: &[f64]) {
        if z.len() == self.warm.len() {
            self.warm.copy_from_slice(z);
            self.warm_pending = true;
        }
    }

    fn solve(&mut self) -> QpResult<'_> {
        let start = Instant::now();
        self.pass_warm_start();
        self.times.path = Some(self.backend.path());
        let result = self.backend.solve();
        self.times.solve_us += us_since(start);
        result
    }

    fn prepare(&mut self, ocp: &OcpQp<NX, NU>) -> Result<(), QpError> {
        let start = Instant::now();
        self.prepared = self.write(ocp);
        self.times.update_us += us_since(start);
        self.prepared.clone()
    }

    fn feedback(&mut self, b0: &SVector<f64, NX>) -> Result<QpResult<'_>, QpError> {
        let start = Instant::now();
        let updated = std::mem::replace(&mut self.prepared, Ok(())).and_then(|()| {
            self.qp.b[..NX].copy_from_slice(b0.as_slice());
            self.backend.update(&self.qp)
        });
        if let Err(e) = updated {
            self.warm_pending = false;
            return Err(e);
        }
        self.pass_warm_start();
        self.times.path = Some(self.backend.path());
        let result = self.backend.solve();
        self.times.solve_us += us_since(start);
        Ok(result)
    }

    fn take_report(&mut self) -> Option<BackendReport> {
        Some(BackendReport::Flat(std::mem::take(&mut self.times)))
    }
}

impl<B: QpBackend> Flattened<B> {
    fn write<const NX: usize, const NU: usize>(
        &mut self,
        ocp: &OcpQp<NX, NU>,
    ) -> Result<(), QpError> {
        if ocp.flat_len() != (self.qp.p_val.len(), self.qp.a_val.len(), self.qp.lo.len()) {
            return Err(QpError::Update {
                backend: self.backend.name(),
                what: "structure differs from set-up".into(),
            });
        }
        ocp.write_values(&mut self.qp);
        Ok(())
    }

    fn pass_warm_start(&mut self) {
        if std::mem::take(&mut self.warm_pending) {
            self.backend.warm_start(&self.warm);
        }
    }
}
