//! What the filter did with each sensor's readings, and the gate's χ² bound.

use crate::reading::SensorKind;

/// What the filter did with one sensor's readings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensorStats {
    /// Which sensor.
    pub kind: SensorKind,
    /// Readings fused.
    pub fused: usize,
    /// Readings the χ² gate refused.
    pub rejected: usize,
    /// Readings that came later than the delayed horizon allows (dropped).
    pub late: usize,
    /// Readings fused although the gate would refuse them, after [`GATE_PATIENCE`](super::GATE_PATIENCE)
    /// refusals in a row (counted in `fused` too).
    pub forced: usize,
    /// Refusals since the last reading fused.
    pub refused_in_a_row: usize,
    /// Sum of the NIS of the fused readings (each of `kind.dim()` degrees of freedom).
    pub nis_sum: f64,
}

impl SensorStats {
    /// Mean NIS per fused reading (χ² with `kind.dim()` degrees of freedom when the
    /// filter is consistent: its mean is the dimension).
    #[must_use]
    pub fn mean_nis(&self) -> Option<f64> {
        (self.fused > 0).then(|| self.nis_sum / self.fused as f64)
    }
}

/// The χ² quantile of `k` degrees of freedom with the upper tail of `z` σ of a normal
/// (Wilson–Hilferty: good to a few per cent from k = 1 on, better above).
#[must_use]
pub fn chi2_quantile(k: usize, z: f64) -> f64 {
    let k = k as f64;
    let c = 2.0 / (9.0 * k);
    k * (1.0 - c + z * c.sqrt()).powi(3)
}
