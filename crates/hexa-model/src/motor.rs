//! The map between a rotor's thrust and the normalised command (0 to 1) an autopilot's
//! motor output takes: PX4's thrust model, `THR_MDL_FAC` = f,
//! `thrust / t_max = f · s² + (1 − f) · s` (f = 0: linear in the command, f = 1: quadratic,
//! as thrust is in rotor speed when the command sets speed).

use crate::error::{positive, ConfigError};

/// One rotor's thrust curve.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ThrustCurve {
    t_max: f64,
    factor: f64,
}

impl ThrustCurve {
    /// A rotor of maximum thrust `t_max` (N, at command 1) with PX4's model factor
    /// `factor` (0 to 1).
    ///
    /// # Errors
    /// [`ConfigError`] naming `t_max` unless positive and finite, `factor` outside 0..1.
    pub fn new(t_max: f64, factor: f64) -> Result<Self, ConfigError> {
        positive("t_max", t_max, " N")?;
        if !(0.0..=1.0).contains(&factor) {
            return Err(ConfigError::new(
                "factor",
                format!("{factor}: must be within 0..1 (PX4's THR_MDL_FAC)"),
            ));
        }
        Ok(Self { t_max, factor })
    }

    /// The thrust command `s` gives, N (`s` clamped to 0..1).
    #[must_use]
    pub fn thrust(&self, s: f64) -> f64 {
        let s = s.clamp(0.0, 1.0);
        self.t_max * (self.factor * s * s + (1.0 - self.factor) * s)
    }

    /// The command that gives `thrust` (clamped to 0..t_max): the root in 0..1 of
    /// `f s² + (1 − f) s − T/t_max = 0`.
    #[must_use]
    pub fn command(&self, thrust: f64) -> f64 {
        let rel = (thrust / self.t_max).clamp(0.0, 1.0);
        let b = 1.0 - self.factor;
        // The root written without the cancelling difference −b + √(b² + 4 f rel), so that
        // it holds its accuracy for f → 0 (where it is `rel`).
        let s = 2.0 * rel / (b + (b * b + 4.0 * self.factor * rel).sqrt());
        if s.is_finite() {
            s.min(1.0)
        } else {
            // f = 1 and rel = 0: the 0/0 of the form above; the root is 0.
            0.0
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// PX4's formula, written out: the command found for a thrust gives it back, and the
    /// solution is the one PX4's own compensation (the quadratic's positive root) gives.
    #[test]
    fn the_command_inverts_px4s_thrust_model() {
        for factor in [0.0, 0.1, 0.3, 0.5, 0.8, 1.0] {
            let c = ThrustCurve::new(8.0, factor).unwrap();
            for k in 0..=100 {
                let s = f64::from(k) / 100.0;
                let thrust = 8.0 * (factor * s * s + (1.0 - factor) * s);
                assert!((c.thrust(s) - thrust).abs() <= 1e-14 * 8.0);
                assert!((c.command(thrust) - s).abs() <= 1e-12, "f {factor} s {s}");
                if factor > 0.0 {
                    // The textbook root, −b/2a + √(b²/4a² + rel/a).
                    let (a, b, rel) = (factor, 1.0 - factor, thrust / 8.0);
                    let textbook = -b / (2.0 * a) + (b * b / (4.0 * a * a) + rel / a).sqrt();
                    assert!((c.command(thrust) - textbook).abs() <= 1e-9);
                }
            }
        }
        // Outside the rotor's range: clamped.
        let c = ThrustCurve::new(8.0, 0.3).unwrap();
        assert_eq!(c.command(-1.0), 0.0);
        assert_eq!(c.command(9.0), 1.0);
        assert_eq!(c.thrust(1.5), 8.0);
    }

    #[test]
    fn bad_curves_are_refused_by_name() {
        assert!(ThrustCurve::new(0.0, 0.3)
            .unwrap_err()
            .to_string()
            .contains("t_max"));
        assert!(ThrustCurve::new(8.0, 1.2)
            .unwrap_err()
            .to_string()
            .contains("THR_MDL_FAC"));
        assert!(ThrustCurve::new(8.0, f64::NAN).is_err());
    }
}
