//! Drag aiding: the horizontal specific force of a multicopter in flight, after PX4 EKF2's
//! multirotor drag fusion (`drag_fusion.cpp`, EKF2_DRAG_CTRL) and ArduPilot EKF3's
//! `FuseDragForces`.
//!
//! A multicopter's rotors push along body z, so in flight the accelerometer's body x and y axes
//! measure only the air's push on the vehicle, plus their biases. Input: the accelerometer's
//! specific force along body x and y averaged over a short window (m/s^2, bias not removed),
//! while the vehicle is airborne (the front-end's in-air flag, from the commander; on the ground
//! the contact force pushes sideways too). Model, per axis `i` of x, y:
//! `f_i = a_b,i + d_i(u_i) + n`, with `u = R^T (v - [w_n, w_e, 0])` the air-relative velocity in
//! body axes and `d_i(u) = -(k1_i u + k2_i |u| u)` the linear (rotor momentum) and quadratic
//! (bluff body) drag per unit mass, `drag_linear_per_s` and `drag_quadratic_per_m` (the form
//! the simulator applies per body axis). Jacobian, with `s_i = d'_i(u_i) = -(k1_i + 2 k2_i
//! |u_i|)`: velocity `s_i (R e_i)^T`, wind `-s_i (R e_i)_{n,e}^T`, local angle error
//! `s_i ([u]x)_i` (`u_true = Exp(-dtheta) u`), accelerometer bias `e_i^T`. Noise:
//! `drag_noise_mps2` per axis. Output: a [`FusionReport`] with two axes (m/s^2).
//!
//! Why: in hover a horizontal accelerometer bias and a tilt are indistinguishable to the IMU and
//! GPS (the tilt error is bias / g), and through the magnetometer the tilt error about north
//! becomes a heading error tan(inclination) times larger. The drag model measures the bias
//! directly, up to a steady wind, whose drag is a constant body-frame offset too: the offset is
//! shared between bias and wind by their uncertainties (`init_accel_bias_sigma_mps2`,
//! `init_wind_sigma_mps`) until manoeuvres or turns separate them.

use nalgebra::Vector2;

use super::{
    skew, Eskf, FusionError, FusionReport, ScalarObservation, SparseRow, ACCEL_BIAS, ATT, VEL, WIND,
};

impl Eskf {
    /// The drag model is configured (a coefficient is not zero).
    pub fn has_drag_model(&self) -> bool {
        let p = &self.params;
        p.drag_linear_per_s
            .iter()
            .chain(p.drag_quadratic_per_m.iter())
            .any(|&k| k > 0.0)
    }

    /// The body x and y specific force (m/s^2) predicted by the drag model and the bias, and
    /// the air-relative body velocity (m/s).
    pub fn predicted_specific_force_xy(&self) -> (Vector2<f64>, nalgebra::Vector3<f64>) {
        let p = &self.params;
        let w = self.x.wind_ne_mps;
        let air_ned = self.x.vel_ned_mps - nalgebra::Vector3::new(w.x, w.y, 0.0);
        let u = self.x.attitude.inverse_transform_vector(&air_ned);
        let f = Vector2::from_fn(|i, _| {
            self.x.accel_bias_frd_mps2[i]
                - (p.drag_linear_per_s[i] * u[i] + p.drag_quadratic_per_m[i] * u[i].abs() * u[i])
        });
        (f, u)
    }

    /// The horizontal wind (north, east, m/s) that makes the drag model explain the body x
    /// and y specific force `f` (m/s^2) at the current velocity, attitude and accelerometer
    /// bias: each axis's drag `-(k1 u + k2 |u| u)` inverted for the air-relative body velocity
    /// (the body z one kept as estimated), turned to NED and taken from the ground velocity.
    pub fn wind_from_drag(&self, f: &Vector2<f64>) -> Option<Vector2<f64>> {
        if !self.has_drag_model() || !f.iter().all(|v| v.is_finite()) {
            return None;
        }
        let p = &self.params;
        // The body z air velocity depends on the wind through the tilt: a few rounds of
        // inverting x and y with z from the previous round's wind (converges at once in
        // level flight).
        let mut w = self.x.wind_ne_mps;
        for _ in 0..4 {
            let air = self.x.vel_ned_mps - nalgebra::Vector3::new(w.x, w.y, 0.0);
            let mut u = self.x.attitude.inverse_transform_vector(&air);
            for i in 0..2 {
                let (k1, k2) = (p.drag_linear_per_s[i], p.drag_quadratic_per_m[i]);
                // k2 |u| u + k1 u = g, g the drag's push reversed.
                let g = -(f[i] - self.x.accel_bias_frd_mps2[i]);
                u[i] = if k2 > 0.0 {
                    g.signum() * (-k1 + (k1 * k1 + 4.0 * k2 * g.abs()).sqrt()) / (2.0 * k2)
                } else if k1 > 0.0 {
                    g / k1
                } else {
                    return None;
                };
            }
            let air_ned = self.x.attitude.transform_vector(&u);
            w = self.x.vel_ned_mps.xy() - air_ned.xy();
        }
        w.iter().all(|v| v.is_finite()).then_some(w)
    }

    /// Sets the wind to `w` (north, east, m/s) with `sigma_mps` per axis, uncorrelated with
    /// the rest of the state (a reset, as PX4's wind reset).
    pub fn reset_wind(&mut self, w: &Vector2<f64>, sigma_mps: f64) {
        self.x.wind_ne_mps = *w;
        for k in 0..2 {
            let i = WIND + k;
            for j in 0..self.p.ncols() {
                self.p[(i, j)] = 0.0;
                self.p[(j, i)] = 0.0;
            }
            self.p[(i, i)] = sigma_mps * sigma_mps;
        }
        self.condition_covariance();
    }

    /// Fuses the body x and y specific force averaged over a window ending now (m/s^2, as the
    /// accelerometer reads it). Gate: `drag_gate_sigma`.
    pub fn fuse_drag(
        &mut self,
        specific_force_xy_frd_mps2: &Vector2<f64>,
    ) -> Result<FusionReport<2>, FusionError> {
        if !specific_force_xy_frd_mps2.iter().all(|v| v.is_finite()) {
            return Err(FusionError::NonFinite);
        }
        if !self.has_drag_model() {
            return Err(FusionError::NoDragModel);
        }
        let p = &self.params;
        let (predicted, u) = self.predicted_specific_force_xy();
        let r = self.x.attitude.to_rotation_matrix();
        let u_cross = skew(&u);
        let noise_var = p.drag_noise_mps2.powi(2);
        let axis = |i: usize| {
            let slope = -(p.drag_linear_per_s[i] + 2.0 * p.drag_quadratic_per_m[i] * u[i].abs());
            let h = (0..3)
                .fold(SparseRow::default(), |h, k| {
                    h.with(VEL + k, slope * r[(k, i)])
                        .with(ATT + k, slope * u_cross[(i, k)])
                })
                .with(WIND, -slope * r[(0, i)])
                .with(WIND + 1, -slope * r[(1, i)])
                .with(ACCEL_BIAS + i, 1.0);
            ScalarObservation {
                h,
                innovation: specific_force_xy_frd_mps2[i] - predicted[i],
                noise_var,
            }
        };
        self.fuse_scalars(&[axis(0), axis(1)], p.drag_gate_sigma)
    }
}

#[cfg(test)]
mod tests {
    use super::super::{ErrorVector, EskfParams, NominalState, ERROR_DIM, POS};
    use super::*;
    use nalgebra::{UnitQuaternion, Vector3};

    fn params() -> EskfParams {
        EskfParams {
            drag_linear_per_s: [0.05, 0.06],
            drag_quadratic_per_m: [0.02, 0.03],
            ..EskfParams::default()
        }
    }

    fn state() -> NominalState {
        NominalState {
            pos_ned_m: Vector3::new(1.0, 2.0, -5.0),
            vel_ned_mps: Vector3::new(3.0, -1.5, 0.4),
            attitude: UnitQuaternion::from_euler_angles(0.1, -0.15, 0.8),
            accel_bias_frd_mps2: Vector3::new(0.03, -0.02, 0.01),
            gyro_bias_frd_radps: Vector3::zeros(),
            wind_ne_mps: Vector2::new(-1.0, 2.0),
        }
    }

    fn filter(p: EskfParams, x: NominalState) -> Eskf {
        Eskf::new(p, x, &super::super::TEST_SIGMAS)
    }

    #[test]
    fn the_wind_from_drag_explains_the_specific_force_it_came_from() {
        let truth = filter(params(), state());
        let (f, _) = truth.predicted_specific_force_xy();
        // A filter that knows everything but the wind (zero): inverting the drag finds it.
        let mut x = state();
        x.wind_ne_mps = Vector2::zeros();
        let mut e = filter(params(), x);
        let w = e.wind_from_drag(&f).unwrap();
        assert!((w - state().wind_ne_mps).norm() < 1e-3, "{w}");
        e.reset_wind(&w, 0.5);
        let (g, _) = e.predicted_specific_force_xy();
        assert!((g - f).norm() < 1e-3);
        assert!((e.wind_sigma_ne_mps() - Vector2::new(0.5, 0.5)).norm() < 1e-12);
    }

    /// `x ⊕ dx` for the states the drag model reads.
    fn plus(x: &NominalState, dx: &ErrorVector) -> NominalState {
        NominalState {
            vel_ned_mps: x.vel_ned_mps + dx.fixed_rows::<3>(VEL),
            attitude: x.attitude
                * UnitQuaternion::from_scaled_axis(dx.fixed_rows::<3>(ATT).into_owned()),
            accel_bias_frd_mps2: x.accel_bias_frd_mps2 + dx.fixed_rows::<3>(ACCEL_BIAS),
            wind_ne_mps: x.wind_ne_mps + dx.fixed_rows::<2>(WIND),
            ..*x
        }
    }

    /// The Jacobian rows used by the fusion agree with finite differences of the model.
    #[test]
    fn drag_jacobian_matches_finite_differences() {
        let x0 = state();
        let f0 = filter(params(), x0);
        let (pred0, _) = f0.predicted_specific_force_xy();
        // Recover the rows: a fusion with a huge noise leaves the state almost unchanged, so read
        // H from a finite-difference of the prediction instead and compare with the analytic
        // rows rebuilt the way fuse_drag builds them.
        let eps = 1e-7;
        let mut numeric = [ErrorVector::zeros(); 2];
        for j in 0..ERROR_DIM {
            let mut dx = ErrorVector::zeros();
            dx[j] = eps;
            let fj = filter(params(), plus(&x0, &dx));
            let (pj, _) = fj.predicted_specific_force_xy();
            for i in 0..2 {
                numeric[i][j] = (pj[i] - pred0[i]) / eps;
            }
        }
        let p = params();
        let (_, u) = f0.predicted_specific_force_xy();
        let r = x0.attitude.to_rotation_matrix();
        for (i, row) in numeric.iter().enumerate() {
            let slope = -(p.drag_linear_per_s[i] + 2.0 * p.drag_quadratic_per_m[i] * u[i].abs());
            let mut h = ErrorVector::zeros();
            for k in 0..3 {
                h[VEL + k] = slope * r[(k, i)];
                h[ATT + k] = slope * skew(&u)[(i, k)];
            }
            h[WIND] = -slope * r[(0, i)];
            h[WIND + 1] = -slope * r[(1, i)];
            h[ACCEL_BIAS + i] = 1.0;
            assert!((row - h).norm() < 1e-5, "axis {i}:\n{row}\n{h}");
            assert_eq!(row[POS], 0.0);
        }
    }

    /// In still air at rest, a measured sideways specific force is an accelerometer bias (and a
    /// little wind); nothing moves without a drag model.
    #[test]
    fn a_sideways_force_in_hover_is_learnt_as_bias_and_wind() {
        let x = NominalState::at_rest(Vector3::zeros(), UnitQuaternion::identity());
        let mut f = filter(params(), x);
        for _ in 0..200 {
            let r = f.fuse_drag(&Vector2::new(0.0, 0.08)).unwrap();
            assert!(r.accepted);
        }
        let (pred, _) = f.predicted_specific_force_xy();
        assert!((pred.y - 0.08).abs() < 2e-3, "{pred}");
        let n = f.nominal();
        assert!(n.accel_bias_frd_mps2.y > 0.02, "{}", n.accel_bias_frd_mps2);
        assert!(n.accel_bias_frd_mps2.x.abs() < 1e-3);
        // A push towards +y (east) on a still vehicle is air moving east.
        assert!(n.wind_ne_mps.y > 0.1, "{}", n.wind_ne_mps);
        let c = f.covariance();
        assert!((c - c.transpose()).norm() < 1e-15 && c.cholesky().is_some());

        let mut off = filter(EskfParams::default(), x);
        assert_eq!(
            off.fuse_drag(&Vector2::new(0.0, 0.08)),
            Err(FusionError::NoDragModel)
        );
        assert_eq!(
            f.fuse_drag(&Vector2::new(f64::NAN, 0.0)),
            Err(FusionError::NonFinite)
        );
        // 5 m/s^2 sideways is no drag: gated.
        let r = f.fuse_drag(&Vector2::new(5.0, 0.0)).unwrap();
        assert!(!r.accepted && r.test_ratio > 1.0);
    }
}
