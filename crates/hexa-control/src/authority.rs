//! What the rotors can do at hover: the largest total thrust the working rotors give
//! within their limits while balancing the moments, against the weight. Above one the
//! vehicle can hold altitude; the margin above one is what is left for control. With a
//! rotor failed, balancing the yaw moment may be out of reach while roll and pitch are
//! not: the vehicle then holds altitude only spinning (yaw given up).
//!
//! Each figure is a linear programme (maximise the force along z_B subject to the moment
//! rows of the wrench map being zero and `t_min ≤ Tᵢ ≤ t_max`, a failed rotor at zero),
//! solved by Clarabel. Where rotors are tilted the force may have a part across z_B: the
//! vehicle then hovers tilted so that the whole force is vertical, and its size is at
//! least the force along z_B, so the figure is a sufficient condition (conservative by
//! the cosine of that tilt).

use hexa_model::Model;
use hexa_qp::{ClarabelBackend, Qp, QpBackend, QpError, QpSettings};

/// The largest total thrust over the weight, with every moment balanced and with only
/// roll and pitch balanced; `None` where no thrust within the limits balances them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HoverAuthority {
    /// Roll, pitch and yaw moments balanced.
    pub balanced: Option<f64>,
    /// Roll and pitch balanced, the yaw moment free.
    pub yaw_free: Option<f64>,
}

impl HoverAuthority {
    /// Whether the vehicle can hold altitude without spinning.
    #[must_use]
    pub fn holds(&self) -> bool {
        self.balanced.is_some_and(|r| r >= 1.0)
    }

    /// Whether it can hold altitude at all (spinning if it must).
    #[must_use]
    pub fn holds_spinning(&self) -> bool {
        self.yaw_free.is_some_and(|r| r >= 1.0)
    }
}

/// The hover authority of `model`'s vehicle with the rotors `failed` giving nothing.
///
/// # Errors
/// [`QpError`] if Clarabel cannot be set up (not for an infeasible balance: that is
/// `None`).
pub fn hover_authority<const ROTORS: usize>(
    model: &Model<ROTORS>,
    failed: [bool; ROTORS],
) -> Result<HoverAuthority, QpError> {
    // Rows of W: F_x, F_y, F_z, Mx, My, Mz.
    let w = model.vehicle.rotors.wrench_map();
    let p = &model.vehicle.params;
    let weight = p.m * p.g;
    let best = |moments: &[usize]| -> Result<Option<f64>, QpError> {
        let mut qp = Qp::new(ROTORS, moments.len(), ROTORS);
        qp.q = (0..ROTORS).map(|j| -w[(2, j)]).collect();
        for (row, &k) in moments.iter().enumerate() {
            for j in 0..ROTORS {
                qp.a.push(row, j);
                qp.a_val.push(w[(k, j)]);
            }
        }
        for j in 0..ROTORS {
            qp.c.push(j, j);
            qp.c_val.push(1.0);
            let (lo, hi) = if failed[j] {
                (0.0, 0.0)
            } else {
                (p.t_min, p.t_max)
            };
            qp.lo[j] = lo;
            qp.hi[j] = hi;
        }
        let mut solver = ClarabelBackend::new(&qp, &QpSettings::default())?;
        let r = solver.solve();
        Ok(r.status.is_usable().then(|| {
            let lift: f64 = (0..ROTORS).map(|j| w[(2, j)] * r.x[j]).sum();
            lift / weight
        }))
    };
    Ok(HoverAuthority {
        balanced: best(&[3, 4, 5])?,
        yaw_free: best(&[3, 4])?,
    })
}
