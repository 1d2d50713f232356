//! Magnetometer aiding: the 3-axis field against the earth-field model (default), or heading
//! only.
//!
//! Input: the body field `m_b` (FRD, gauss).
//!
//! # 3-axis field ([`Eskf::fuse_mag_field`])
//!
//! PX4 EKF2's 3-axis fusion with the earth field taken from a model rather than estimated: the
//! front-end gives the field in NED, `m_n` (the direction of the centred-dipole model at the
//! home latitude, [`link::geo::dipole_field_ned_gauss`], turned by the declination, scaled to
//! the strength measured at alignment; the strength is rotation-invariant, so a tilt error at
//! alignment does not enter it). Model: `m_b = R^T m_n + n`, per body axis, with the Jacobian on
//! the local angle error `H = [0, 0, [R^T m_n]x, 0, 0]` (`R_true^T m_n = Exp(-dtheta) R^T m_n`).
//! Noise: `mag_noise_gauss` per axis. Output: a [`FusionReport`] with three axes (gauss).
//!
//! Why the full vector: rotations about the field are unobservable to it, but every other
//! rotation is. In hover a horizontal accelerometer bias and a tilt are indistinguishable to the
//! IMU and GPS; the field vector measures the tilt about the horizontal axis perpendicular to
//! magnetic north (pitch for a north-facing vehicle) directly, and it measures the combination
//! of heading and roll about north that a tilt error actually produces, where the heading-only
//! Jacobian below charges it all to the heading. The cost: a field disturbance (motors, steel)
//! pulls roll and pitch too, hence the heading-only mode.
//!
//! # Heading only ([`Eskf::fuse_mag_heading`])
//!
//! The measured field is rotated into NED with the estimated attitude, `m_n = R m_b`; its
//! horizontal direction against magnetic north (plus the declination) is the heading error:
//! `innovation = wrap(declination - atan2(m_n.y, m_n.x))`, in rad, positive when the true
//! heading is larger (clockwise, seen from above) than the estimate. It is modelled as a
//! rotation about the NED down axis, `H = [0, 0, e_z^T R, 0, 0]` on the local angle error, so
//! the magnetometer corrects the heading and never the tilt (the tilt compensation takes the
//! estimated roll and pitch as known). Noise: the per-axis field noise over the horizontal field
//! strength, `sigma = max(mag_noise / |m_n,h|, min)`. Output: a [`FusionReport`] with one axis
//! (rad). This is what PX4 does on the ground and with EKF2_MAG_TYPE = heading; it needs no field
//! model, and a disturbed field cannot tilt the estimate.

use link::geo::wrap_pi;
use nalgebra::{UnitQuaternion, Vector3};

use super::{skew, Eskf, FusionError, FusionReport, ScalarObservation, SparseRow, ATT};

/// Horizontal field weaker than this gives no usable heading, gauss.
const MIN_HORIZONTAL_FIELD_GAUSS: f64 = 0.02;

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
    /// Fuses one magnetometer sample (FRD, gauss) as a 3-axis field against the earth field
    /// `field_ned_gauss` (NED, gauss). Gate: `mag_gate_sigma`, per axis.
    pub fn fuse_mag_field(
        &mut self,
        mag_frd_gauss: &Vector3<f64>,
        field_ned_gauss: &Vector3<f64>,
    ) -> Result<FusionReport<3>, FusionError> {
        if !mag_frd_gauss
            .iter()
            .chain(field_ned_gauss.iter())
            .all(|v| v.is_finite())
        {
            return Err(FusionError::NonFinite);
        }
        let predicted = self.x.attitude.inverse_transform_vector(field_ned_gauss);
        let innovation = mag_frd_gauss - predicted;
        let jac = skew(&predicted);
        let r = self.params.mag_noise_gauss.powi(2);
        let axis = |i: usize| ScalarObservation {
            h: (0..3).fold(SparseRow::default(), |h, j| h.with(ATT + j, jac[(i, j)])),
            innovation: innovation[i],
            noise_var: r,
        };
        self.fuse_scalars(&[axis(0), axis(1), axis(2)], self.params.mag_gate_sigma)
    }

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
        // d(heading) / d(local dtheta) = e_z^T R: the third row of R.
        let h = (0..3).fold(SparseRow::default(), |h, j| h.with(ATT + j, r[(2, j)]));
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

    /// The field Jacobian against finite differences of the predicted body field, for a local
    /// angle error on each axis.
    #[test]
    fn field_jacobian_matches_finite_differences() {
        let q = UnitQuaternion::from_euler_angles(0.3, -0.25, 1.0);
        let predict = |q: &UnitQuaternion<f64>| q.inverse_transform_vector(&field_ned());
        let jac = skew(&predict(&q));
        let eps = 1e-7;
        for j in 0..3 {
            let mut d = Vector3::zeros();
            d[j] = eps;
            let numeric = (predict(&(q * UnitQuaternion::from_scaled_axis(d))) - predict(&q)) / eps;
            assert!((numeric - jac.column(j)).norm() < 1e-6, "{j}: {numeric}");
        }
    }

    fn filter_with_attitude_sigmas(sigmas: Vector3<f64>) -> Eskf {
        Eskf::new(
            EskfParams::default(),
            NominalState::at_rest(Vector3::zeros(), UnitQuaternion::identity()),
            &InitialSigmas {
                pos_ned_m: Vector3::repeat(1.0),
                vel_ned_mps: Vector3::repeat(0.5),
                attitude_rad: sigmas,
                accel_bias_mps2: 0.1,
                gyro_bias_radps: 0.01,
            },
        )
    }

    /// A field vector measures every rotation except the one about itself: after fusing, the
    /// estimate matches the field and what is left of the error is a rotation about the field.
    #[test]
    fn field_fusion_corrects_all_but_the_rotation_about_the_field() {
        let truth = UnitQuaternion::from_euler_angles(0.0, 0.02, 0.1);
        let m_b = truth.inverse_transform_vector(&field_ned());
        let mut f = filter_with_attitude_sigmas(Vector3::new(0.05, 0.05, 0.2));
        for _ in 0..50 {
            let r = f.fuse_mag_field(&m_b, &field_ned()).unwrap();
            assert!(r.accepted, "{r:?}");
        }
        let est = f.nominal().attitude;
        let left = (est.inverse() * truth).scaled_axis();
        let axis = m_b.normalize();
        let across = left - axis * left.dot(&axis);
        assert!(across.norm() < 1e-3, "{left} vs field {axis}");
        // The pitch (about the east axis, across the field) is recovered.
        let (_, pitch, _) = est.euler_angles();
        assert!((pitch - 0.02).abs() < 1e-3, "{pitch}");
        let c = f.covariance();
        assert!((c - c.transpose()).norm() < 1e-15 && c.cholesky().is_some());
        // A field 10 sigma off on one axis is gated.
        let before = *f.nominal();
        let r = f
            .fuse_mag_field(&(m_b + Vector3::new(0.1, 0.0, 0.0)), &field_ned())
            .unwrap();
        assert!(!r.accepted && r.test_ratio > 1.0);
        assert_eq!(*f.nominal(), before);
        assert_eq!(
            f.fuse_mag_field(&Vector3::new(f64::NAN, 0.0, 0.0), &field_ned()),
            Err(FusionError::NonFinite)
        );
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
