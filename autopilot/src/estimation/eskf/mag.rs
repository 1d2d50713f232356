//! Magnetometer aiding: heading only.
//!
//! Input: the body field `m_b` (FRD, gauss). The measured field is rotated into NED with the
//! estimated attitude, `m_n = R m_b`; its horizontal direction against magnetic north (plus the
//! declination) is the heading error: `innovation = wrap(declination - atan2(m_n.y, m_n.x))`, in
//! rad, positive when the true heading is larger (clockwise, seen from above) than the estimate.
//! It is modelled as a rotation about the NED down axis, `H = [0, 0, e_z^T R, 0, 0]` on the
//! local angle error, so the magnetometer corrects the heading and never the tilt (the tilt
//! compensation takes the estimated roll and pitch as known). Noise: the per-axis field noise
//! over the horizontal field strength, `sigma = max(mag_noise / |m_n,h|, min)`. Output: a
//! [`FusionReport`] with one axis (rad).
//!
//! Why heading-only rather than the 3-axis field: the earth field would have to be learned at
//! alignment from an attitude whose tilt came from an unbiased-assumed accelerometer, and a
//! field disturbance (motors, steel) would then pull roll and pitch too. Heading fusion is what
//! PX4 does on the ground and in its default multicopter mode.

use nalgebra::{UnitQuaternion, Vector3};

use super::{ErrorVector, Eskf, FusionError, FusionReport, ScalarObservation, ATT};

/// Horizontal field weaker than this gives no usable heading, gauss.
const MIN_HORIZONTAL_FIELD_GAUSS: f64 = 0.02;

fn wrap_pi(a: f64) -> f64 {
    (a + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI
}

/// The heading innovation for attitude `attitude` and body field `mag_frd_gauss` (rad), and the
/// horizontal field strength (gauss).
pub fn heading_innovation(
    attitude: &UnitQuaternion<f64>,
    mag_frd_gauss: &Vector3<f64>,
    declination_rad: f64,
) -> (f64, f64) {
    let m_n = attitude * mag_frd_gauss;
    let horizontal = m_n.x.hypot(m_n.y);
    (wrap_pi(declination_rad - m_n.y.atan2(m_n.x)), horizontal)
}

/// Heading (yaw, rad) of a vehicle with roll `roll_rad` and pitch `pitch_rad` measuring the
/// body field `mag_frd_gauss` (tilt-compensated; for the alignment).
pub fn heading_from_mag(
    mag_frd_gauss: &Vector3<f64>,
    roll_rad: f64,
    pitch_rad: f64,
    declination_rad: f64,
) -> f64 {
    let level = UnitQuaternion::from_euler_angles(roll_rad, pitch_rad, 0.0);
    let (innovation, _) = heading_innovation(&level, mag_frd_gauss, declination_rad);
    wrap_pi(innovation)
}

impl Eskf {
    /// Fuses one magnetometer sample (FRD, gauss) as a heading. Gate: `mag_gate_sigma`.
    pub fn fuse_mag_heading(
        &mut self,
        mag_frd_gauss: &Vector3<f64>,
    ) -> Result<FusionReport<1>, FusionError> {
        if !mag_frd_gauss.iter().all(|v| v.is_finite()) {
            return Err(FusionError::NonFinite);
        }
        let p = &self.params;
        let (innovation, horizontal) =
            heading_innovation(&self.x.attitude, mag_frd_gauss, p.mag_declination_rad);
        if horizontal < MIN_HORIZONTAL_FIELD_GAUSS {
            return Err(FusionError::WeakHorizontalField(horizontal));
        }
        let sigma = (p.mag_noise_gauss / horizontal).max(p.mag_heading_noise_min_rad);
        let r = self.x.attitude.to_rotation_matrix();
        let mut h = ErrorVector::zeros();
        // d(heading) / d(local dtheta) = e_z^T R: the third row of R.
        for j in 0..3 {
            h[ATT + j] = r[(2, j)];
        }
        self.fuse_scalars(
            &[ScalarObservation {
                h,
                innovation,
                noise_var: sigma * sigma,
            }],
            p.mag_gate_sigma,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::super::{EskfParams, InitialSigmas, NominalState};
    use super::*;

    /// The simulator's dipole field at 47.4 N: 0.203 gauss north, 0.44 gauss down.
    fn field_ned() -> Vector3<f64> {
        Vector3::new(0.203, 0.0, 0.442)
    }

    #[test]
    fn tilt_compensated_heading_recovers_the_yaw() {
        for (roll, pitch, yaw) in [(0.0, 0.0, 0.5), (0.3, -0.2, -2.5), (-0.4, 0.35, 3.0)] {
            let q = UnitQuaternion::from_euler_angles(roll, pitch, yaw);
            let m_b = q.inverse() * field_ned();
            let got = heading_from_mag(&m_b, roll, pitch, 0.0);
            assert!(wrap_pi(got - yaw).abs() < 1e-12, "{got} vs {yaw}");
        }
    }

    /// The Jacobian row: turning the estimate about NED down by eps changes the innovation by
    /// -eps (innovation = measured - predicted), also when tilted.
    #[test]
    fn heading_jacobian_matches_a_rotation_about_down() {
        let q = UnitQuaternion::from_euler_angles(0.3, -0.25, 1.0);
        let m_b = q.inverse() * field_ned();
        let (nu0, _) = heading_innovation(&q, &m_b, 0.0);
        assert!(nu0.abs() < 1e-12);
        let eps = 1e-6;
        let turned = UnitQuaternion::from_scaled_axis(Vector3::z() * eps) * q;
        let (nu1, _) = heading_innovation(&turned, &m_b, 0.0);
        assert!(((nu1 - nu0) / eps + 1.0).abs() < 1e-6);
        // The same perturbation as a local angle error dtheta = R^T e_z eps has h . dtheta = eps.
        let r = q.to_rotation_matrix();
        let dtheta = r.inverse() * Vector3::z() * eps;
        let h = Vector3::new(r[(2, 0)], r[(2, 1)], r[(2, 2)]);
        assert!((h.dot(&dtheta) - eps).abs() < 1e-15);
    }

    #[test]
    fn heading_fusion_turns_a_wrong_heading_towards_the_field() {
        let truth = UnitQuaternion::from_euler_angles(0.0, 0.0, 0.5);
        let m_b = truth.inverse() * field_ned();
        let mut f = Eskf::new(
            EskfParams::default(),
            NominalState::at_rest(Vector3::zeros(), UnitQuaternion::identity()),
            &InitialSigmas {
                pos_ned_m: Vector3::repeat(1.0),
                vel_ned_mps: Vector3::repeat(0.5),
                attitude_rad: Vector3::new(0.02, 0.02, 0.6),
                accel_bias_mps2: 0.1,
                gyro_bias_radps: 0.01,
            },
        );
        let r = f.fuse_mag_heading(&m_b).unwrap();
        assert!(r.accepted);
        assert!((r.innovation[0] - 0.5).abs() < 1e-12);
        let (roll, pitch, yaw) = f.nominal().attitude.euler_angles();
        assert!((yaw - 0.5).abs() < 0.01, "{yaw}");
        assert!(roll.abs() < 1e-9 && pitch.abs() < 1e-9, "tilt untouched");
        assert!(matches!(
            f.fuse_mag_heading(&Vector3::new(0.0, 0.0, 0.5)),
            Err(FusionError::WeakHorizontalField(_))
        ));
    }
}
