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

use super::{Eskf, FusionError, FusionReport, ScalarObservation, SparseRow, POS, VEL};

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

impl Eskf {
    /// Sets the height to the barometer's (`p_z = offset - alt`) with variance `sigma_m^2`, and
    /// gives the vertical velocity back its uncertainty (`vel_sigma_mps`), both uncorrelated:
    /// what PX4 does when its height reference has been rejected for too long (a touchdown
    /// the filter did not follow, dead-reckoning without GPS).
    pub fn reset_height_to_baro(
        &mut self,
        alt_amsl_m: f64,
        offset_m: f64,
        sigma_m: f64,
        vel_sigma_mps: f64,
    ) -> Result<(), FusionError> {
        let z = offset_m - alt_amsl_m;
        let jump = z - self.x.pos_ned_m.z;
        if !jump.is_finite() || !sigma_m.is_finite() || !vel_sigma_mps.is_finite() {
            return Err(FusionError::NonFinite);
        }
        self.x.pos_ned_m.z = z;
        self.corr_pos_m.z += jump;
        for (idx, sigma) in [(POS + 2, sigma_m), (VEL + 2, vel_sigma_mps)] {
            self.p.row_mut(idx).fill(0.0);
            self.p.column_mut(idx).fill(0.0);
            self.p[(idx, idx)] = sigma * sigma;
        }
        self.condition_covariance();
        Ok(())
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
    use super::super::{EskfParams, NominalState};
    use super::*;
    use nalgebra::{UnitQuaternion, Vector3};

    #[test]
    fn baro_pulls_the_height_with_the_right_sign() {
        let mut f = Eskf::new(
            EskfParams::default(),
            NominalState::at_rest(Vector3::new(0.0, 0.0, -2.0), UnitQuaternion::identity()),
            &super::super::TEST_SIGMAS,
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
