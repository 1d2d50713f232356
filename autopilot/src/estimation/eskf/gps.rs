//! GPS aiding: position and velocity in the local NED frame, measured `age_s` before now.
//!
//! Inputs: a [`GpsObservation`] (the front-end converts the fix to local NED and picks the
//! noise). Outputs: one [`FusionReport`] for the position and one for the velocity.
//!
//! Both are compared with the nominal state at the measurement time (the filter's history, see
//! the delay section of [`super`]) and fused into the current error state:
//! position `z = p(t - age) + n`, `H = [I, -age I, 0, 0, 0]`; velocity `z = v(t - age) + n`,
//! `H = [0, I, 0, 0, 0]`. When the barometer is the height reference (the front-end's choice,
//! as PX4's EKF2_HGT_REF = baro) the vertical position axis is not fused: its innovation and
//! variance are reported as 0 and it does not enter the test ratio.

use nalgebra::Vector3;

use super::{Eskf, FusionError, FusionReport, ScalarObservation, SparseRow, POS, VEL};

/// One GPS fix in the filter's frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GpsObservation {
    /// Position, local NED, m.
    pub pos_ned_m: Vector3<f64>,
    /// Velocity, NED, m/s.
    pub vel_ned_mps: Vector3<f64>,
    /// 1-sigma position noise per NED axis, m.
    pub pos_sigma_ned_m: Vector3<f64>,
    /// 1-sigma velocity noise per axis, m/s.
    pub vel_sigma_mps: f64,
    /// How long before the filter's current time the fix was measured, s (>= 0).
    pub age_s: f64,
}

impl Eskf {
    /// Fuses the GPS position (all three axes, or only north and east when `fuse_vertical` is
    /// false). Gate: `gps_pos_gate_sigma`.
    pub fn fuse_gps_position(
        &mut self,
        obs: &GpsObservation,
        fuse_vertical: bool,
    ) -> Result<FusionReport<3>, FusionError> {
        let (then_pos, _) = self.delayed_pos_vel(obs.age_s)?;
        let innovation = obs.pos_ned_m - then_pos;
        let age = obs.age_s.max(0.0);
        let axis = |i: usize| ScalarObservation {
            h: SparseRow::default().with(POS + i, 1.0).with(VEL + i, -age),
            innovation: innovation[i],
            noise_var: obs.pos_sigma_ned_m[i].powi(2),
        };
        let gate = self.params.gps_pos_gate_sigma;
        if fuse_vertical {
            self.fuse_scalars(&[axis(0), axis(1), axis(2)], gate)
        } else {
            let r = self.fuse_scalars(&[axis(0), axis(1)], gate)?;
            Ok(FusionReport {
                innovation: Vector3::new(r.innovation[0], r.innovation[1], 0.0),
                innovation_variance: Vector3::new(
                    r.innovation_variance[0],
                    r.innovation_variance[1],
                    0.0,
                ),
                test_ratio: r.test_ratio,
                accepted: r.accepted,
            })
        }
    }

    /// Fuses the GPS velocity (three axes). Gate: `gps_vel_gate_sigma`.
    pub fn fuse_gps_velocity(
        &mut self,
        obs: &GpsObservation,
    ) -> Result<FusionReport<3>, FusionError> {
        let (_, then_vel) = self.delayed_pos_vel(obs.age_s)?;
        let innovation = obs.vel_ned_mps - then_vel;
        let r = obs.vel_sigma_mps.powi(2);
        let axis = |i: usize| ScalarObservation {
            h: SparseRow::default().with(VEL + i, 1.0),
            innovation: innovation[i],
            noise_var: r,
        };
        self.fuse_scalars(&[axis(0), axis(1), axis(2)], self.params.gps_vel_gate_sigma)
    }

    /// Resets the position to the GPS fix (after its innovations have been rejected for too
    /// long, PX4-style: then the filter, not the GPS, is more likely wrong). The position
    /// variance becomes the fix's and its correlations are cleared.
    pub fn reset_position_to_gps(&mut self, obs: &GpsObservation) -> Result<(), FusionError> {
        self.reset_pos_or_vel::<false>(&obs.pos_ned_m, &obs.pos_sigma_ned_m, obs.age_s)
    }

    /// Resets the velocity to the GPS fix, likewise (e.g. after an unmodelled velocity step).
    pub fn reset_velocity_to_gps(&mut self, obs: &GpsObservation) -> Result<(), FusionError> {
        self.reset_pos_or_vel::<true>(
            &obs.vel_ned_mps,
            &Vector3::repeat(obs.vel_sigma_mps),
            obs.age_s,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::super::{EskfParams, InitialSigmas, NominalState};
    use super::*;
    use link::GRAVITY_MPS2;
    use nalgebra::UnitQuaternion;

    /// [`moving_filter`] after 0.4 s of flight (100 predictions, level, unaccelerated).
    fn flown_north() -> Eskf {
        let mut f = moving_filter();
        let g = Vector3::new(0.0, 0.0, -GRAVITY_MPS2);
        for _ in 0..100 {
            f.predict(&g, &Vector3::zeros(), 0.004).unwrap();
        }
        f
    }

    fn moving_filter() -> Eskf {
        let mut x = NominalState::at_rest(Vector3::zeros(), UnitQuaternion::identity());
        x.vel_ned_mps = Vector3::new(5.0, 0.0, 0.0);
        Eskf::new(
            EskfParams::default(),
            x,
            &InitialSigmas {
                pos_ned_m: Vector3::repeat(2.0),
                vel_ned_mps: Vector3::repeat(0.5),
                attitude_rad: Vector3::repeat(0.05),
                accel_bias_mps2: 0.1,
                gyro_bias_radps: 0.01,
            },
        )
    }

    fn obs(pos: Vector3<f64>, age_s: f64) -> GpsObservation {
        GpsObservation {
            pos_ned_m: pos,
            vel_ned_mps: Vector3::new(5.0, 0.0, 0.0),
            pos_sigma_ned_m: Vector3::new(0.5, 0.5, 0.8),
            vel_sigma_mps: 0.1,
            age_s,
        }
    }

    /// Flying north at 5 m/s, a fix taken 0.05 s ago at the position the filter had then is
    /// consistent (zero innovation), although the vehicle is 0.25 m further on now.
    #[test]
    fn a_delayed_fix_is_compared_with_the_state_at_its_measurement_time() {
        let mut f = flown_north();
        let now = f.nominal().pos_ned_m;
        let then = now - Vector3::new(0.25, 0.0, 0.0);
        let r = f.fuse_gps_position(&obs(then, 0.05), true).unwrap();
        assert!(r.accepted);
        assert!(r.innovation.norm() < 1e-9, "{}", r.innovation);
        assert!((f.nominal().pos_ned_m - now).norm() < 1e-9);
        // Comparing with the current state instead would have seen a 0.25 m innovation.
        let r = f.fuse_gps_position(&obs(then, 0.0), true).unwrap();
        assert!((r.innovation.x + 0.25).abs() < 1e-9);
    }

    #[test]
    fn corrections_since_the_measurement_shift_the_delayed_state() {
        let mut f = flown_north();
        let then = f.delayed_pos_vel(0.05).unwrap().0;
        // A 1 m correction now...
        f.fuse_gps_position(&obs(f.nominal().pos_ned_m + Vector3::x(), 0.0), true)
            .unwrap();
        let moved = f.delayed_pos_vel(0.05).unwrap().0 - then;
        // ...moves the delayed state by the same amount.
        assert!(moved.x > 0.5, "{moved}");
        assert!(
            (moved.x - (f.nominal().pos_ned_m.x - (then.x + 0.25))).abs() < 1e-6,
            "{moved}"
        );
    }

    #[test]
    fn a_fix_older_than_the_history_is_refused_and_a_glitch_is_gated() {
        let mut f = moving_filter();
        assert!(matches!(
            f.fuse_gps_position(&obs(Vector3::zeros(), 1.0), true),
            Err(FusionError::OutsideHistory { .. })
        ));
        let r = f
            .fuse_gps_position(&obs(Vector3::new(50.0, 0.0, 0.0), 0.0), true)
            .unwrap();
        assert!(!r.accepted && r.test_ratio > 1.0);
        assert_eq!(f.nominal().pos_ned_m, Vector3::zeros());
    }

    #[test]
    fn without_the_vertical_axis_the_height_is_untouched() {
        let mut f = moving_filter();
        let r = f
            .fuse_gps_position(&obs(Vector3::new(0.3, 0.2, -2.0), 0.0), false)
            .unwrap();
        assert!(r.accepted);
        assert_eq!(r.innovation.z, 0.0);
        assert!(f.nominal().pos_ned_m.z.abs() < 1e-12);
        assert!(f.nominal().pos_ned_m.x > 0.1);
    }

    #[test]
    fn velocity_fusion_and_position_reset() {
        let mut f = moving_filter();
        let mut o = obs(Vector3::new(30.0, 0.0, 0.0), 0.0);
        o.vel_ned_mps = Vector3::new(5.5, 0.0, 0.0);
        let r = f.fuse_gps_velocity(&o).unwrap();
        assert!(r.accepted && (r.innovation.x - 0.5).abs() < 1e-12);
        assert!(f.nominal().vel_ned_mps.x > 5.3);
        f.reset_position_to_gps(&o).unwrap();
        assert!((f.nominal().pos_ned_m - o.pos_ned_m).norm() < 1e-12);
        assert!((f.sigmas().pos_ned_m.x - 0.5).abs() < 1e-12);
        assert_eq!(f.covariance()[(POS, VEL)], 0.0);
        f.reset_velocity_to_gps(&o).unwrap();
        assert!((f.nominal().vel_ned_mps - o.vel_ned_mps).norm() < 1e-12);
        assert!((f.sigmas().vel_ned_mps.x - 0.1).abs() < 1e-12);
    }
}
