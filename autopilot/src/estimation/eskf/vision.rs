//! Stereo visual aiding (seed 2, section VI): the pixel coordinates of known 3-D landmarks in
//! the left and right images, against the state at the image time.
//!
//! Inputs: the camera's geometry ([`StereoCamera`], the vehicle file's `[camera]`), one frame's
//! features with their landmarks' positions ([`StereoFeature`]), the frame's age (filter time
//! minus the image time), the pixel noise and the gate. Output: a [`VisionReport`].
//!
//! # Model
//!
//! A landmark `L` (NED) is seen from the delayed pose `(p, q)`: in the body frame
//! `x_b = R(q)^T (L - p)`, in the left camera frame `x_c = C^T (x_b - o)` (`C` the camera axes
//! in the body frame, `o` the left camera's centre), at `u_l = f x/z + cx`, `v_l = f y/z + cy`,
//! `u_r = f (x - b)/z + cx`, `v_r = v_l`. The measurement is the four pixel coordinates, each
//! with variance `sigma_px^2` (the simulator's noise is independent per coordinate).
//!
//! Jacobians (local attitude error, `R_true = R (I + [dtheta]x)`): `dx_b/dp = -R^T`,
//! `dx_b/dtheta = [x_b]x`; projection `d(u, v)/dx_c = f/z [[1, 0, -x'/z], [0, 1, -y/z]]` with
//! `x' = x` (left) or `x - b` (right). The delayed errors map to the current ones as the GPS
//! position's do, `dp(t - a) = dp(t) - a dv(t)`, and the attitude's as
//! `dtheta(t - a) = R(D) dtheta(t)` ([`Eskf::delayed_attitude`]).
//!
//! # Update
//!
//! Every feature is linearised about the delayed pose and gated on its own (`gate_sigma` per
//! coordinate against `S_kk = h_k P h_k^T + r`: an outlier or a mismatched id never moves the
//! state); features behind the camera or nearer than 0.1 m in the prediction are skipped and
//! counted. The accepted ones are then fused in ONE update, seed 2's
//! `K = P H^T (H P H^T + Q)^-1` with the Joseph form for the stacked `H` of all of them: as
//! every row touches only the six-dimensional delayed pose error `e = T dx`, the frame's
//! information `H6^T R^-1 H6` (6 x 6) and `H6^T R^-1 nu` are summed per feature, and fused as
//! at most six whitened scalar observations of `e` (its eigen-directions) through
//! [`Eskf::fuse_scalars`] — the same posterior as the stacked update of the linearised model,
//! at a cost of about 0.1 us per feature instead of a 17-state update each. (A first version
//! fused feature by feature: 2.6 us per feature, 0.39 ms per 150-feature frame.)

use link::vision::StereoCamera;
use nalgebra::{
    Matrix3, Matrix6, SMatrix, SymmetricEigen, UnitQuaternion, Vector2, Vector3, Vector6,
};
use serde::Serialize;

use super::{skew, Eskf, FusionError, ScalarObservation, SparseRow, ATT, ERROR_DIM, POS, VEL};

/// A feature seen in both images, with its landmark.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StereoFeature {
    pub landmark_ned_m: Vector3<f64>,
    pub left_px: Vector2<f64>,
    pub right_px: Vector2<f64>,
}

/// The outcome of one frame's fusion.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct VisionReport {
    /// Features offered.
    pub features: u32,
    /// Features fused.
    pub fused: u32,
    /// Features gated out (test ratio above 1).
    pub rejected: u32,
    /// Features skipped: predicted behind the camera, or the fusion refused numerically.
    pub skipped: u32,
    /// Largest test ratio of the frame (fused or not).
    pub max_test_ratio: f64,
    /// RMS of the fused features' innovations over their four coordinates, px.
    pub innovation_rms_px: f64,
    /// Mean over the fused features of `sum nu_k^2 / S_kk` over their four coordinates (about
    /// 4 for a consistent filter; a little below, as each feature is fused on the state the
    /// previous ones corrected).
    pub mean_nis: f64,
}

/// Nearest predicted depth a feature may have, m.
const MIN_DEPTH_M: f64 = 0.1;

/// A landmark's predicted pixels `[u_l, v_l, u_r, v_r]` from the pose `(p, q)` and their
/// derivatives with respect to the position (NED) and the local attitude error of that pose.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Projection {
    pub pixels: [f64; 4],
    pub d_pos: [Vector3<f64>; 4],
    pub d_att: [Vector3<f64>; 4],
}

/// See [`Projection`]; `None` when the landmark is predicted behind the camera (or nearer than
/// [`MIN_DEPTH_M`] along its axis).
pub(crate) fn project_with_jacobian(
    camera: &StereoCamera,
    landmark_ned_m: &Vector3<f64>,
    pos_ned_m: &Vector3<f64>,
    attitude: &UnitQuaternion<f64>,
) -> Option<Projection> {
    let ct = camera.camera_axes_frd().transpose();
    let rt = attitude.to_rotation_matrix().matrix().transpose();
    let x_b = rt * (landmark_ned_m - pos_ned_m);
    let x_c = ct * (x_b - camera.left_origin_frd_m());
    if !x_c.iter().all(|v| v.is_finite()) || x_c.z <= MIN_DEPTH_M {
        return None;
    }
    let (f, b, z) = (camera.focal_px, camera.baseline_m, x_c.z);
    let dxc_dp: Matrix3<f64> = -(ct * rt);
    let dxc_dth: Matrix3<f64> = ct * skew(&x_b);
    // d(u)/dx_c for a column at camera x `xx`, d(v)/dx_c.
    let du = |xx: f64| Vector3::new(f / z, 0.0, -f * xx / (z * z));
    let dv = Vector3::new(0.0, f / z, -f * x_c.y / (z * z));
    let rows = [du(x_c.x), dv, du(x_c.x - b), dv];
    Some(Projection {
        pixels: [
            f * x_c.x / z + camera.cx_px,
            f * x_c.y / z + camera.cy_px,
            f * (x_c.x - b) / z + camera.cx_px,
            f * x_c.y / z + camera.cy_px,
        ],
        d_pos: rows.map(|j| dxc_dp.transpose() * j),
        d_att: rows.map(|j| dxc_dth.transpose() * j),
    })
}

impl Eskf {
    /// Fuses one stereo frame taken `age_s` ago (see the module docs).
    pub fn fuse_stereo_frame(
        &mut self,
        camera: &StereoCamera,
        features: &[StereoFeature],
        age_s: f64,
        sigma_px: f64,
        gate_sigma: f64,
    ) -> Result<VisionReport, FusionError> {
        if !(sigma_px.is_finite() && sigma_px > 0.0) {
            return Err(FusionError::BadNoise(sigma_px));
        }
        let (q_then, r_delta) = self.delayed_attitude(age_s)?;
        let (p_then, _) = self.delayed_pos_vel(age_s)?;
        let age = age_s.max(0.0);
        let r = sigma_px * sigma_px;
        // The covariance of the delayed pose error e = (dp - age dv, R(D) dtheta).
        let t = self.delayed_pose_map(age, &r_delta);
        let p6: Matrix6<f64> = t * self.p * t.transpose();
        let mut rep = VisionReport {
            features: features.len() as u32,
            ..Default::default()
        };
        let mut info = Matrix6::<f64>::zeros();
        let mut rhs = Vector6::<f64>::zeros();
        let (mut sq_sum, mut nis_sum) = (0.0, 0.0);
        for feat in features {
            let Some(m) = project_with_jacobian(camera, &feat.landmark_ned_m, &p_then, &q_then)
            else {
                rep.skipped += 1;
                continue;
            };
            let measured = [
                feat.left_px.x,
                feat.left_px.y,
                feat.right_px.x,
                feat.right_px.y,
            ];
            let mut rows = [Vector6::zeros(); 4];
            let mut nu = [0.0; 4];
            let mut ratio: f64 = 0.0;
            let mut nis = 0.0;
            for k in 0..4 {
                rows[k] = Vector6::new(
                    m.d_pos[k].x,
                    m.d_pos[k].y,
                    m.d_pos[k].z,
                    m.d_att[k].x,
                    m.d_att[k].y,
                    m.d_att[k].z,
                );
                nu[k] = measured[k] - m.pixels[k];
                let s = (p6 * rows[k]).dot(&rows[k]) + r;
                ratio = ratio.max(nu[k] * nu[k] / (gate_sigma * gate_sigma * s));
                nis += nu[k] * nu[k] / s;
            }
            if !(ratio.is_finite() && nu.iter().all(|v| v.is_finite())) {
                rep.skipped += 1;
                continue;
            }
            rep.max_test_ratio = rep.max_test_ratio.max(ratio);
            if ratio > 1.0 {
                rep.rejected += 1;
                continue;
            }
            rep.fused += 1;
            nis_sum += nis;
            for k in 0..4 {
                info += rows[k] * rows[k].transpose() / r;
                rhs += rows[k] * (nu[k] / r);
                sq_sum += nu[k] * nu[k];
            }
        }
        if rep.fused == 0 {
            return Ok(rep);
        }
        rep.innovation_rms_px = (sq_sum / (4.0 * f64::from(rep.fused))).sqrt();
        rep.mean_nis = nis_sum / f64::from(rep.fused);
        // The frame's information on the pose, as (at most) six whitened scalar observations:
        // with info = V L V^T, row i is sqrt(l_i) v_i^T e = v_i^T rhs / sqrt(l_i), unit noise
        // (directions the frame says nothing about are left out).
        let eig = SymmetricEigen::new(info);
        let l_max = eig.eigenvalues.max();
        let obs: [ScalarObservation; 6] = std::array::from_fn(|i| {
            let l = eig.eigenvalues[i];
            let v = eig.eigenvectors.column(i);
            if !(l > 1e-9 * l_max && l.is_finite()) {
                return ScalarObservation {
                    h: SparseRow::default(),
                    innovation: 0.0,
                    noise_var: 1.0,
                };
            }
            let sl = l.sqrt();
            let w_p = Vector3::new(v[0], v[1], v[2]) * sl;
            let w_t = r_delta.transpose() * Vector3::new(v[3], v[4], v[5]) * sl;
            let mut h = SparseRow::default();
            for j in 0..3 {
                h = h
                    .with(POS + j, w_p[j])
                    .with(VEL + j, -age * w_p[j])
                    .with(ATT + j, w_t[j]);
            }
            ScalarObservation {
                h,
                innovation: v.dot(&rhs) / sl,
                noise_var: 1.0,
            }
        });
        // Every feature has passed its own gate; the combined update is not gated again.
        self.fuse_scalars(&obs, f64::INFINITY)?;
        Ok(rep)
    }

    /// `T` with `e = T dx`: the delayed pose error `(dp - age dv, R(D) dtheta)` from the
    /// current error state.
    fn delayed_pose_map(&self, age: f64, r_delta: &Matrix3<f64>) -> SMatrix<f64, 6, ERROR_DIM> {
        let mut t = SMatrix::<f64, 6, ERROR_DIM>::zeros();
        for i in 0..3 {
            t[(i, POS + i)] = 1.0;
            t[(i, VEL + i)] = -age;
        }
        t.fixed_view_mut::<3, 3>(3, ATT).copy_from(r_delta);
        t
    }
}

#[cfg(test)]
mod tests {
    use super::super::{EskfParams, InitialSigmas, NominalState};
    use super::*;
    use link::rng::Rng;
    use link::GRAVITY_MPS2;
    use nalgebra::UnitQuaternion;

    fn camera() -> StereoCamera {
        StereoCamera::default()
    }

    /// Landmarks on a wall 3 m north of the origin (the camera looks north), a 0.5 m grid.
    fn wall() -> Vec<Vector3<f64>> {
        let mut v = Vec::new();
        for i in -4..=4 {
            for k in -3..=3 {
                v.push(Vector3::new(
                    3.0,
                    0.5 * f64::from(i),
                    -1.5 + 0.4 * f64::from(k),
                ));
            }
        }
        v
    }

    fn view(
        cam: &StereoCamera,
        pos: &Vector3<f64>,
        att: &UnitQuaternion<f64>,
        noise: Option<&mut Rng>,
    ) -> Vec<StereoFeature> {
        let mut noise = noise;
        wall()
            .into_iter()
            .filter_map(|l| {
                let xb = att.inverse() * (l - pos);
                let (mut a, mut b) = cam.project(&cam.body_to_camera(&xb))?;
                if let Some(r) = noise.as_deref_mut() {
                    a += Vector2::new(r.normal(), r.normal());
                    b += Vector2::new(r.normal(), r.normal());
                }
                (cam.in_image(&a) && cam.in_image(&b)).then_some(StereoFeature {
                    landmark_ned_m: l,
                    left_px: a,
                    right_px: b,
                })
            })
            .collect()
    }

    fn filter_at(pos: Vector3<f64>, sigma_pos: f64) -> Eskf {
        Eskf::new(
            EskfParams::default(),
            NominalState::at_rest(pos, UnitQuaternion::identity()),
            &InitialSigmas {
                pos_ned_m: Vector3::repeat(sigma_pos),
                vel_ned_mps: Vector3::repeat(0.5),
                // Tilt from gravity, heading from the magnetometer (as the alignment leaves them).
                attitude_rad: Vector3::new(0.005, 0.005, 0.05),
                accel_bias_mps2: 0.1,
                gyro_bias_radps: 0.01,
            },
        )
    }

    /// The filter starts 0.3 m off; frames of the wall seen from the true pose pull it back to
    /// within a few centimetres, and the Jacobian matches finite differences (a wrong sign
    /// would push it away).
    #[test]
    fn frames_of_known_landmarks_correct_an_offset_position() {
        let cam = camera();
        let truth = Vector3::new(0.0, 0.0, -1.5);
        let mut f = filter_at(truth + Vector3::new(-0.2, 0.15, 0.1), 0.5);
        let mut rng = Rng::new(3);
        let g = Vector3::new(0.0, 0.0, -GRAVITY_MPS2);
        let mut last = VisionReport::default();
        for _ in 0..20 {
            for _ in 0..12 {
                f.predict(&g, &Vector3::zeros(), 0.004).unwrap();
            }
            let feats = view(&cam, &truth, &UnitQuaternion::identity(), Some(&mut rng));
            assert!(feats.len() > 30, "{}", feats.len());
            last = f.fuse_stereo_frame(&cam, &feats, 0.0, 1.0, 5.0).unwrap();
        }
        let err = (f.nominal().pos_ned_m - truth).norm();
        assert!(err < 0.03, "error {err} m");
        assert_eq!(last.rejected, 0);
        assert!(last.fused as usize == last.features as usize);
        // Settled: innovations are the pixel noise.
        assert!(last.innovation_rms_px < 1.6, "{last:?}");
        assert!(f.sigmas().pos_ned_m.max() < 0.05);
    }

    #[test]
    fn a_delayed_frame_is_compared_with_the_pose_at_its_time() {
        let cam = camera();
        // Yawing at 1 rad/s for 0.4 s: a frame taken 0.1 s ago, seen from the pose of then.
        let mut f = filter_at(Vector3::new(0.0, 0.0, -1.5), 0.01);
        let g = Vector3::new(0.0, 0.0, -GRAVITY_MPS2);
        let w = Vector3::new(0.0, 0.0, 1.0);
        let mut atts = Vec::new();
        for _ in 0..100 {
            f.predict(&g, &w, 0.004).unwrap();
            atts.push(f.nominal().attitude);
        }
        let then = atts[100 - 1 - 25];
        let (q, _) = f.delayed_attitude(0.1).unwrap();
        assert!(q.angle_to(&then) < 1e-6, "{}", q.angle_to(&then));
        let feats = view(&cam, &f.nominal().pos_ned_m, &then, None);
        let before = f.nominal().pos_ned_m;
        let r = f.fuse_stereo_frame(&cam, &feats, 0.1, 1.0, 5.0).unwrap();
        assert!(r.innovation_rms_px < 1e-3, "{r:?}");
        assert!((f.nominal().pos_ned_m - before).norm() < 1e-3);
        // The same frame taken as current is 0.1 rad off: 45 px.
        let mut g2 = f.clone();
        let r = g2.fuse_stereo_frame(&cam, &feats, 0.0, 1.0, 5.0).unwrap();
        assert!(r.rejected > 0 || r.innovation_rms_px > 5.0, "{r:?}");
        // A frame older than the history is refused whole.
        assert!(matches!(
            f.fuse_stereo_frame(&cam, &feats, 5.0, 1.0, 5.0),
            Err(FusionError::OutsideHistory { .. })
        ));
    }

    #[test]
    fn an_outlier_is_gated_and_a_landmark_behind_is_skipped() {
        let cam = camera();
        let truth = Vector3::new(0.0, 0.0, -1.5);
        let mut f = filter_at(truth, 0.02);
        let mut feats = view(&cam, &truth, &UnitQuaternion::identity(), None);
        // 60 px down in the left image (the tilt is known to 0.005 rad, 2.3 px: an outlier; along
        // u a 0.05 rad heading doubt would make 60 px plausible).
        feats[0].left_px.y += 60.0;
        feats.push(StereoFeature {
            landmark_ned_m: Vector3::new(-3.0, 0.0, -1.5),
            left_px: Vector2::new(300.0, 200.0),
            right_px: Vector2::new(290.0, 200.0),
        });
        let r = f.fuse_stereo_frame(&cam, &feats, 0.0, 1.0, 5.0).unwrap();
        assert_eq!(r.rejected, 1, "{r:?}");
        assert_eq!(r.skipped, 1, "{r:?}");
        assert!((f.nominal().pos_ned_m - truth).norm() < 1e-3);
    }

    /// The analytic Jacobian of every coordinate against finite differences of the model.
    #[test]
    fn the_jacobian_matches_finite_differences() {
        let cam = StereoCamera {
            pitch_down_deg: 30.0,
            position_frd_m: [0.05, 0.01, 0.02],
            ..camera()
        };
        let att = UnitQuaternion::from_euler_angles(0.1, -0.2, 0.7);
        let pos = Vector3::new(1.0, -0.5, -2.0);
        let l = pos + att * (cam.camera_axes_frd() * Vector3::new(0.3, -0.2, 2.5));
        let model = |p: &Vector3<f64>, q: &UnitQuaternion<f64>| {
            let xc = cam.body_to_camera(&(q.inverse() * (l - p)));
            let (a, b) = cam.project(&xc).unwrap();
            [a.x, a.y, b.x, b.y]
        };
        let y0 = model(&pos, &att);
        let eps = 1e-6;
        let mut fd = [[0.0; 6]; 4];
        for j in 0..3 {
            let dp = Vector3::ith(j, eps);
            let yp = model(&(pos + dp), &att);
            let dq = att * UnitQuaternion::from_scaled_axis(Vector3::ith(j, eps));
            let yq = model(&pos, &dq);
            for k in 0..4 {
                fd[k][j] = (yp[k] - y0[k]) / eps;
                fd[k][3 + j] = (yq[k] - y0[k]) / eps;
            }
        }
        let m = project_with_jacobian(&cam, &l, &pos, &att).unwrap();
        for k in 0..4 {
            assert!((m.pixels[k] - y0[k]).abs() < 1e-9);
            for i in 0..3 {
                let (hp, ht) = (m.d_pos[k][i], m.d_att[k][i]);
                assert!((hp - fd[k][i]).abs() < 1e-3 * (1.0 + hp.abs()), "p {k} {i}");
                assert!(
                    (ht - fd[k][3 + i]).abs() < 1e-3 * (1.0 + ht.abs()),
                    "th {k} {i}"
                );
            }
        }
    }

    /// The whitened 6-row update leaves the covariance the stacked update of every feature's
    /// four rows would: seed 2's `K = P H^T (H P H^T + Q)^-1`, Joseph form, with the dense
    /// `4n x 17` Jacobian (zero innovations, so the attitude reset is the identity).
    #[test]
    fn the_frame_update_is_the_stacked_kalman_update() {
        let cam = camera();
        let truth = Vector3::new(0.2, -0.1, -1.4);
        let mut f = filter_at(truth, 0.2);
        let g = Vector3::new(0.0, 0.0, -GRAVITY_MPS2);
        for _ in 0..50 {
            f.predict(&g, &Vector3::new(0.0, 0.0, 0.3), 0.004).unwrap();
        }
        let age = 0.04;
        let (q_then, r_delta) = f.delayed_attitude(age).unwrap();
        let (p_then, _) = f.delayed_pos_vel(age).unwrap();
        let feats: Vec<_> = view(&cam, &p_then, &q_then, None)
            .into_iter()
            .take(12)
            .collect();
        let n = feats.len();
        let mut h = nalgebra::DMatrix::<f64>::zeros(4 * n, ERROR_DIM);
        for (i, ft) in feats.iter().enumerate() {
            let m = project_with_jacobian(&cam, &ft.landmark_ned_m, &p_then, &q_then).unwrap();
            for k in 0..4 {
                let th = r_delta.transpose() * m.d_att[k];
                for j in 0..3 {
                    h[(4 * i + k, POS + j)] = m.d_pos[k][j];
                    h[(4 * i + k, VEL + j)] = -age * m.d_pos[k][j];
                    h[(4 * i + k, ATT + j)] = th[j];
                }
            }
        }
        let p =
            nalgebra::DMatrix::from_column_slice(ERROR_DIM, ERROR_DIM, f.covariance().as_slice());
        let rr = nalgebra::DMatrix::<f64>::identity(4 * n, 4 * n);
        let s = &h * &p * h.transpose() + &rr;
        let k = &p * h.transpose() * s.try_inverse().unwrap();
        let i_kh = nalgebra::DMatrix::<f64>::identity(ERROR_DIM, ERROR_DIM) - &k * &h;
        let expected = &i_kh * &p * i_kh.transpose() + &k * &rr * k.transpose();
        let rep = f.fuse_stereo_frame(&cam, &feats, age, 1.0, 5.0).unwrap();
        assert_eq!(rep.fused as usize, n);
        let got = f.covariance();
        for r in 0..ERROR_DIM {
            for c in 0..ERROR_DIM {
                let scale = (expected[(r, r)] * expected[(c, c)]).sqrt().max(1e-12);
                assert!(
                    (got[(r, c)] - expected[(r, c)]).abs() <= 1e-6 * scale,
                    "P[{r},{c}] {} vs {}",
                    got[(r, c)],
                    expected[(r, c)]
                );
            }
        }
    }
}
