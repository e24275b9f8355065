//! What the cross-check tests share.

use hexa_control::MpcQp;
use hexa_qp::{ClarabelBackend, QpBackend, QpSettings, QpStatus};

/// Clarabel's answer to an MPC QP, owned.
pub struct Reference {
    pub x: Vec<f64>,
    pub objective: f64,
    pub status: QpStatus,
    /// Whether it is the answer of the QP with its soft bounds hard.
    pub hard: bool,
}

/// Clarabel's answer to `ocp` at `settings`; for a soft QP whose answer has every slack
/// zero, its answer to the hard QP instead. That is the same solution (the penalty is
/// exact) and the sharper reference: soft, every slack row carries a multiplier near the
/// price (1e4), so a relative tolerance on the dual leaves the first move less determined
/// (5.3e-6 from the Riccati answer on one step of the soft file's failure, against 9.0e-7
/// from the hard QP, in session 7; 8.2e-7 from the hard QP now).
pub fn clarabel_reference(ocp: &MpcQp, settings: &QpSettings) -> Reference {
    let solve = |qp: &hexa_qp::Qp, hard: bool| {
        let mut cl = ClarabelBackend::new(qp, settings).unwrap();
        let r = cl.solve();
        Reference {
            x: r.x.to_vec(),
            objective: r.objective,
            status: r.status,
            hard,
        }
    };
    let soft = solve(&ocp.flatten(), false);
    let slacks = &soft.x[ocp.horizon() * <MpcQp>::STAGE..];
    if ocp.soft_bounds() > 0 && soft.status == QpStatus::Solved && slacks.iter().all(|s| *s < 1e-9)
    {
        solve(&ocp.with_hard_bounds().flatten(), true)
    } else {
        soft
    }
}
