//! Barometric height aiding.
//!
//! Input: the barometer's pressure altitude (m AMSL, ISA) and the offset between that altitude
//! and the local frame. Model: `alt_baro = -p_z + offset + n`, `H = [0, 0, -1, 0, ...]`.
//! Output: a [`FusionReport`] with one axis (m).
//!
//! The offset is not an ESKF state. [`BaroOffsetEstimator`] learns it from GPS alone,
//! `offset = alt_baro + z_gps` (a scalar Kalman filter on a random-walk offset, like PX4's baro
//! bias estimator with GPS as the height reference), so it never sees the filter's own height
//! and there is no feedback loop. It starts from the alignment's averages.

use super::{Eskf, FusionError, FusionReport, ScalarObservation, SparseRow, POS};

impl Eskf {
    /// Fuses a barometric altitude `alt_amsl_m` (m AMSL) with noise `sigma_m`, given the
    /// barometric offset of the local frame `offset_m` (`alt = -p_z + offset`).
    pub fn fuse_baro(
        &mut self,
        alt_amsl_m: f64,
        offset_m: f64,
        sigma_m: f64,
    ) -> Result<FusionReport<1>, FusionError> {
        let predicted = -self.x.pos_ned_m.z + offset_m;
        self.fuse_scalars(
            &[ScalarObservation {
                h: SparseRow::default().with(POS + 2, -1.0),
                innovation: alt_amsl_m - predicted,
                noise_var: sigma_m * sigma_m,
            }],
            self.params.baro_gate_sigma,
        )
    }
}

/// The barometer's offset to the local frame, `offset = alt_baro + p_z` (m), learned from
/// pairs of a barometer sample and a GPS height taken at about the same time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BaroOffsetEstimator {
    offset_m: f64,
    var_m2: f64,
    /// Random walk of the offset, m^2/s.
    process_m2_per_s: f64,
    last_time_s: Option<f64>,
}

impl BaroOffsetEstimator {
    /// Starts at `offset_m` with standard deviation `sigma_m`; the offset may wander by
    /// `random_walk_m_per_rthz` (m/sqrt(s)).
    pub fn new(offset_m: f64, sigma_m: f64, random_walk_m_per_rthz: f64) -> Self {
        Self {
            offset_m,
            var_m2: sigma_m * sigma_m,
            process_m2_per_s: random_walk_m_per_rthz * random_walk_m_per_rthz,
            last_time_s: None,
        }
    }

    pub fn offset_m(&self) -> f64 {
        self.offset_m
    }

    pub fn sigma_m(&self) -> f64 {
        self.var_m2.sqrt()
    }

    /// One pair at time `t_s`: barometric altitude (m AMSL) and GPS down position (local NED,
    /// m), with the variance of their sum. Non-finite inputs are ignored (returns false).
    pub fn update(&mut self, t_s: f64, alt_baro_m: f64, gps_down_m: f64, var_m2: f64) -> bool {
        let y = alt_baro_m + gps_down_m;
        if !(y.is_finite() && t_s.is_finite() && var_m2.is_finite() && var_m2 > 0.0) {
            return false;
        }
        if let Some(last) = self.last_time_s {
            self.var_m2 += self.process_m2_per_s * (t_s - last).max(0.0);
        }
        self.last_time_s = Some(t_s);
        let k = self.var_m2 / (self.var_m2 + var_m2);
        self.offset_m += k * (y - self.offset_m);
        self.var_m2 *= 1.0 - k;
        true
    }
}

#[cfg(test)]
mod tests {
    use super::super::{EskfParams, InitialSigmas, NominalState};
    use super::*;
    use nalgebra::{UnitQuaternion, Vector3};

    #[test]
    fn baro_pulls_the_height_with_the_right_sign() {
        let mut f = Eskf::new(
            EskfParams::default(),
            NominalState::at_rest(Vector3::new(0.0, 0.0, -2.0), UnitQuaternion::identity()),
            &InitialSigmas {
                pos_ned_m: Vector3::repeat(1.0),
                vel_ned_mps: Vector3::repeat(0.5),
                attitude_rad: Vector3::repeat(0.05),
                accel_bias_mps2: 0.1,
                gyro_bias_radps: 0.01,
            },
        );
        // 2 m up at a 488 m offset predicts 490 m; the barometer says 491 m: higher.
        let r = f.fuse_baro(491.0, 488.0, 0.1).unwrap();
        assert!(r.accepted);
        assert!((r.innovation[0] - 1.0).abs() < 1e-12);
        assert!(
            f.nominal().pos_ned_m.z < -2.9,
            "{}",
            f.nominal().pos_ned_m.z
        );
    }

    #[test]
    fn the_offset_converges_to_the_mean_of_the_pairs() {
        let mut e = BaroOffsetEstimator::new(480.0, 10.0, 0.01);
        for k in 0..600 {
            let noise = if k % 2 == 0 { 0.8 } else { -0.8 };
            // 488 m AMSL origin, vehicle 3 m up: baro 491, GPS down -3 (+ noise).
            assert!(e.update(k as f64 * 0.1, 491.0, -3.0 + noise, 0.65));
        }
        assert!((e.offset_m() - 488.0).abs() < 0.05, "{}", e.offset_m());
        assert!(e.sigma_m() < 0.1);
        assert!(!e.update(61.0, f64::NAN, 0.0, 0.65));
    }
}
