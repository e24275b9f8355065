//! Checking an answer against the QP it answers, from the data (not the backend's word).

use std::time::Instant;

use hexa_qp::{QpResult, QpSettings, QpStatus};

use super::{us_since, MpcQp};
use crate::config::MpcConfig;
use crate::controller::StepStats;

/// How far above the backend's own tolerance a verified answer's KKT residuals may be,
/// relative to the data's size: interior-point backends stop on scaled residuals, so the
/// unscaled ones of their answers sit within a few orders of the tolerance.
const VERIFY_FACTOR: f64 = 1e3;

/// What checking an answer against its problem needs, allocated once.
pub(super) struct Check {
    pub(super) qp: hexa_qp::Qp,
    pub(super) kkt: hexa_qp::KktWorkspace,
}

impl Check {
    pub(super) fn new<const ROTORS: usize>(ocp: &MpcQp<ROTORS>) -> Self {
        let qp = ocp.flatten();
        let kkt = hexa_qp::KktWorkspace::new(&qp);
        Self { qp, kkt }
    }

    /// The largest relative KKT residual accepted ([`hexa_qp::KktResiduals::relative`]:
    /// each row against its own terms): the backend's tolerance times
    /// [`VERIFY_FACTOR`].
    pub(super) fn tolerance(s: &QpSettings) -> f64 {
        VERIFY_FACTOR * s.eps_abs.max(s.eps_rel)
    }
}

impl Check {
    /// Whether an answer `res` of `ocp` (usable, or stopped at the deadline's budget) may
    /// be flown. Its KKT residuals are computed from the data for every answer when `cfg`
    /// asks to verify, and always for an inexact one or one stopped at the deadline (so
    /// that what is flown is measured), into `stats`; with `verify` on, an answer said to
    /// be solved that does not satisfy its own problem is refused (a deadline's iterate
    /// does not claim to: it is flown, its residual reported).
    pub(super) fn accepts<const ROTORS: usize>(
        &mut self,
        ocp: &MpcQp<ROTORS>,
        cfg: &MpcConfig<ROTORS>,
        res: &QpResult<'_>,
        stats: &mut StepStats<ROTORS>,
    ) -> bool {
        let verify = cfg.verify();
        let inexact = res.status != QpStatus::Solved;
        if !(verify || inexact) {
            return true;
        }
        let start = Instant::now();
        ocp.write_values(&mut self.qp);
        let kkt = self.kkt.residuals(&self.qp, res.x, res.y_eq, res.y_in);
        stats.kkt_residual = Some(kkt.max());
        let mut accepted = true;
        let claims_solved = res.status.is_usable() && !stats.deadline_exit;
        if verify && claims_solved && !(kkt.relative <= Self::tolerance(cfg.qp())) {
            // A "solved" answer that does not satisfy its own problem: never fly it (a
            // deadline's iterate claims nothing: it is measured and flown).
            accepted = false;
            stats.verify_failed = true;
        }
        stats.phases.verify_us = us_since(start);
        accepted
    }
}
