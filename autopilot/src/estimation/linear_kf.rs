//! Seed 1, section III-D: the discrete linear Kalman filter (eqs. 16-18).
//!
//! Model (eq. 16): `x(k) = F x(k-1) + w`, `z(k) = H x(k) + v`, `w ~ N(0, Q)`, `v ~ N(0, R)`, with
//! constant `F`, `H`, `Q`, `R`. [`LinearKf`] is generic over the state dimension `N` and the
//! measurement dimension `M`; all quantities are in the caller's units.
//!
//! * [`LinearKf::predict`]: `x = F x`, `P = F P F^T + Q` (the time update of Fig. 5).
//! * [`LinearKf::update`]: innovation `y = z - H x`, its covariance `S = H P H^T + R`, gain
//!   `K = P H^T S^-1`, `x += K y`, and the covariance in the Joseph form
//!   `P = (I - K H) P (I - K H)^T + K R K^T` (equal to the paper's `(I - K H) P` in exact
//!   arithmetic, but it stays symmetric positive definite under rounding), then `P = (P + P^T)/2`.
//! * [`LinearKf::update_gated`]: the same, after an innovation gate. The normalized innovation
//!   squared `NIS = y^T S^-1 y` is chi-square with `M` degrees of freedom (mean `M`) when the
//!   filter is consistent; the **test ratio** is `NIS / (gate_sigma^2 * M)` and a ratio above 1
//!   rejects the measurement without touching the state (PX4 style). For `M = 1` this is exactly
//!   PX4's `y^2 / (gate^2 S)`; for `M > 1` it gates the per-axis mean of the normalized
//!   squares jointly.
//!
//! Every fallible step checks its inputs and its result: a non-finite measurement, a
//! non-positive-definite `S` or a step that would overflow is a typed [`KfError`] and leaves the
//! state as it was, so no NaN ever enters `x` or `P`.
//!
//! [`LinearKf::constant_velocity`] builds the paper's planar constant-velocity model (eqs. 17-18):
//! state `(x_m, vx_mps, y_m, vy_mps)`, positions observed, sample time `T`; and
//! [`filter_position_track`] runs it over a sampled position track (seed 1 section IV).

use nalgebra::{Matrix2, SMatrix, SVector, Vector2, Vector4};
use thiserror::Error;

/// Why a filter step was refused. The filter state is unchanged whenever one is returned.
#[derive(Debug, Clone, Copy, PartialEq, Error)]
pub enum KfError {
    #[error("{matrix} has a non-finite entry")]
    NonFiniteModel { matrix: &'static str },
    #[error("{matrix} is not symmetric")]
    NotSymmetric { matrix: &'static str },
    #[error("{name} = {value} is out of range")]
    InvalidParameter { name: &'static str, value: f64 },
    #[error("measurement component {index} is not finite ({value})")]
    NonFiniteMeasurement { index: usize, value: f64 },
    #[error("the innovation gate must be finite and positive, got {gate_sigma}")]
    InvalidGate { gate_sigma: f64 },
    #[error("the innovation covariance S = H P H^T + R is not positive definite")]
    InnovationNotPositiveDefinite,
    #[error("measurement rejected by the gate: test ratio {test_ratio:.3} > 1 (NIS {nis:.3})")]
    Rejected { nis: f64, test_ratio: f64 },
    #[error("the {step} step produced a non-finite state and was discarded")]
    Diverged { step: &'static str },
}

/// Diagnostics of one accepted measurement update.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct KfUpdate<const M: usize> {
    /// `y = z - H x`, against the state before the update.
    pub innovation: SVector<f64, M>,
    /// `S = H P H^T + R`.
    pub innovation_cov: SMatrix<f64, M, M>,
    /// Normalized innovation squared `y^T S^-1 y`.
    pub nis: f64,
    /// `NIS / (gate_sigma^2 M)` from [`LinearKf::update_gated`]; `None` from an ungated update.
    pub test_ratio: Option<f64>,
}

/// A discrete linear Kalman filter with `N` states and `M` measured quantities.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinearKf<const N: usize, const M: usize> {
    x: SVector<f64, N>,
    p: SMatrix<f64, N, N>,
    f: SMatrix<f64, N, N>,
    h: SMatrix<f64, M, N>,
    q: SMatrix<f64, N, N>,
    r: SMatrix<f64, M, M>,
}

impl<const N: usize, const M: usize> LinearKf<N, M> {
    /// A filter at the prior `(x0, p0)` with transition `f`, observation `h`, process noise `q`
    /// and measurement noise `r`. Everything must be finite and `p0`, `q`, `r` symmetric.
    pub fn new(
        x0: SVector<f64, N>,
        p0: SMatrix<f64, N, N>,
        f: SMatrix<f64, N, N>,
        h: SMatrix<f64, M, N>,
        q: SMatrix<f64, N, N>,
        r: SMatrix<f64, M, M>,
    ) -> Result<Self, KfError> {
        check_finite("x0", x0.as_slice())?;
        check_finite("F", f.as_slice())?;
        check_finite("H", h.as_slice())?;
        check_symmetric("P0", &p0)?;
        check_symmetric("Q", &q)?;
        check_symmetric("R", &r)?;
        Ok(Self {
            x: x0,
            p: p0,
            f,
            h,
            q,
            r,
        })
    }

    pub fn state(&self) -> &SVector<f64, N> {
        &self.x
    }

    pub fn covariance(&self) -> &SMatrix<f64, N, N> {
        &self.p
    }

    /// Replaces the state and its covariance (e.g. after a reset), with the checks of [`Self::new`].
    pub fn reset(&mut self, x: SVector<f64, N>, p: SMatrix<f64, N, N>) -> Result<(), KfError> {
        check_finite("x", x.as_slice())?;
        check_symmetric("P", &p)?;
        self.x = x;
        self.p = p;
        Ok(())
    }

    /// Time update: `x = F x`, `P = F P F^T + Q`.
    pub fn predict(&mut self) -> Result<(), KfError> {
        let x = self.f * self.x;
        let p = symmetrized(self.f * self.p * self.f.transpose() + self.q);
        if !all_finite(x.as_slice()) || !all_finite(p.as_slice()) {
            return Err(KfError::Diverged { step: "predict" });
        }
        self.x = x;
        self.p = p;
        Ok(())
    }

    /// Measurement update without a gate.
    pub fn update(&mut self, z: &SVector<f64, M>) -> Result<KfUpdate<M>, KfError> {
        let innovation = self.innovation(z)?;
        self.apply(innovation)?;
        Ok(innovation.report)
    }

    /// Measurement update behind an innovation gate of `gate_sigma` (see the module doc):
    /// rejected with [`KfError::Rejected`] when `NIS / (gate_sigma^2 M) > 1`.
    pub fn update_gated(
        &mut self,
        z: &SVector<f64, M>,
        gate_sigma: f64,
    ) -> Result<KfUpdate<M>, KfError> {
        if !(gate_sigma.is_finite() && gate_sigma > 0.0) {
            return Err(KfError::InvalidGate { gate_sigma });
        }
        let mut innovation = self.innovation(z)?;
        let test_ratio = innovation.report.nis / (gate_sigma * gate_sigma * M as f64);
        if test_ratio > 1.0 {
            return Err(KfError::Rejected {
                nis: innovation.report.nis,
                test_ratio,
            });
        }
        innovation.report.test_ratio = Some(test_ratio);
        self.apply(innovation)?;
        Ok(innovation.report)
    }

    fn innovation(&self, z: &SVector<f64, M>) -> Result<Innovation<N, M>, KfError> {
        if let Some((index, value)) = first_non_finite(z.as_slice()) {
            return Err(KfError::NonFiniteMeasurement { index, value });
        }
        let y = z - self.h * self.x;
        let s = symmetrized(self.h * self.p * self.h.transpose() + self.r);
        let s_chol = s.cholesky().ok_or(KfError::InnovationNotPositiveDefinite)?;
        let nis = y.dot(&s_chol.solve(&y));
        // K = P H^T S^-1, computed as (S^-1 H P)^T since P and S are symmetric.
        let gain = s_chol.solve(&(self.h * self.p)).transpose();
        Ok(Innovation {
            report: KfUpdate {
                innovation: y,
                innovation_cov: s,
                nis,
                test_ratio: None,
            },
            gain,
        })
    }

    fn apply(&mut self, innovation: Innovation<N, M>) -> Result<(), KfError> {
        let k = innovation.gain;
        let x = self.x + k * innovation.report.innovation;
        let i_kh = SMatrix::<f64, N, N>::identity() - k * self.h;
        let p = symmetrized(i_kh * self.p * i_kh.transpose() + k * self.r * k.transpose());
        if !all_finite(x.as_slice()) || !all_finite(p.as_slice()) {
            return Err(KfError::Diverged { step: "update" });
        }
        self.x = x;
        self.p = p;
        Ok(())
    }
}

/// An innovation with the gain that would apply it.
#[derive(Debug, Clone, Copy)]
struct Innovation<const N: usize, const M: usize> {
    report: KfUpdate<M>,
    gain: SMatrix<f64, N, M>,
}

impl LinearKf<4, 2> {
    /// Seed 1's planar constant-velocity model. State `(x_m, vx_mps, y_m, vy_mps)`:
    ///
    /// * `F` (eq. 17): per axis `[[1, T], [0, 1]]`, `T = dt_s`;
    /// * `H` (eq. 18): the two positions;
    /// * `Q`: continuous white-noise acceleration of power spectral density `accel_psd_m2ps3`
    ///   (m^2/s^3) on each axis, integrated exactly over `T`: per axis
    ///   `q [[T^3/3, T^2/2], [T^2/2, T]]` (Bar-Shalom, *Estimation with Applications to Tracking
    ///   and Navigation*, 6.2.2). Unlike a piecewise-constant acceleration it is positive definite
    ///   and does not depend on where in the sample the acceleration changes;
    /// * `R = pos_sigma_m^2 I`.
    ///
    /// The prior `(x0, p0)` is the caller's, e.g. [`cv_two_point_prior`].
    pub fn constant_velocity(
        dt_s: f64,
        accel_psd_m2ps3: f64,
        pos_sigma_m: f64,
        x0: Vector4<f64>,
        p0: SMatrix<f64, 4, 4>,
    ) -> Result<Self, KfError> {
        if !(dt_s.is_finite() && dt_s > 0.0) {
            return Err(KfError::InvalidParameter {
                name: "dt_s",
                value: dt_s,
            });
        }
        if !(accel_psd_m2ps3.is_finite() && accel_psd_m2ps3 >= 0.0) {
            return Err(KfError::InvalidParameter {
                name: "accel_psd_m2ps3",
                value: accel_psd_m2ps3,
            });
        }
        if !(pos_sigma_m.is_finite() && pos_sigma_m > 0.0) {
            return Err(KfError::InvalidParameter {
                name: "pos_sigma_m",
                value: pos_sigma_m,
            });
        }
        let t = dt_s;
        let f_axis = Matrix2::new(1.0, t, 0.0, 1.0);
        let q_axis = accel_psd_m2ps3 * Matrix2::new(t.powi(3) / 3.0, t * t / 2.0, t * t / 2.0, t);
        let mut f = SMatrix::<f64, 4, 4>::zeros();
        let mut q = SMatrix::<f64, 4, 4>::zeros();
        for axis in 0..2 {
            f.fixed_view_mut::<2, 2>(2 * axis, 2 * axis)
                .copy_from(&f_axis);
            q.fixed_view_mut::<2, 2>(2 * axis, 2 * axis)
                .copy_from(&q_axis);
        }
        #[rustfmt::skip]
        let h = SMatrix::<f64, 2, 4>::new(
            1.0, 0.0, 0.0, 0.0,
            0.0, 0.0, 1.0, 0.0,
        );
        let r = Matrix2::identity() * (pos_sigma_m * pos_sigma_m);
        Self::new(x0, p0, f, h, q, r)
    }
}

/// The two-point prior for the constant-velocity state at the time of `second_fix_m`: position
/// from that fix, velocity from the difference of the two, and the covariance those two
/// independent fixes of standard deviation `pos_sigma_m` imply, per axis
/// `r^2 [[1, 1/T], [1/T, 2/T^2]]` (Bar-Shalom 5.5.3). No velocity guess is needed.
pub fn cv_two_point_prior(
    first_fix_m: [f64; 2],
    second_fix_m: [f64; 2],
    dt_s: f64,
    pos_sigma_m: f64,
) -> (Vector4<f64>, SMatrix<f64, 4, 4>) {
    let t = dt_s;
    let r2 = pos_sigma_m * pos_sigma_m;
    let x0 = Vector4::new(
        second_fix_m[0],
        (second_fix_m[0] - first_fix_m[0]) / t,
        second_fix_m[1],
        (second_fix_m[1] - first_fix_m[1]) / t,
    );
    let p_axis = r2 * Matrix2::new(1.0, 1.0 / t, 1.0 / t, 2.0 / (t * t));
    let mut p0 = SMatrix::<f64, 4, 4>::zeros();
    for axis in 0..2 {
        p0.fixed_view_mut::<2, 2>(2 * axis, 2 * axis)
            .copy_from(&p_axis);
    }
    (x0, p0)
}

/// Why [`filter_position_track`] stopped.
#[derive(Debug, Clone, Copy, PartialEq, Error)]
pub enum TrackError {
    #[error("constant-velocity model: {0}")]
    Model(KfError),
    #[error("position fix {index}: {source}")]
    Fix {
        index: usize,
        #[source]
        source: KfError,
    },
}

/// Filters a planar position track sampled every `dt_s` with the constant-velocity model of
/// [`LinearKf::constant_velocity`] (seed 1 section IV), returning one position estimate per fix.
/// The filter starts from [`cv_two_point_prior`] on the first two fixes (so the first two
/// estimates are those fixes) and then predicts and updates once per fix, ungated.
pub fn filter_position_track(
    fixes_m: &[[f64; 2]],
    dt_s: f64,
    accel_psd_m2ps3: f64,
    pos_sigma_m: f64,
) -> Result<Vec<[f64; 2]>, TrackError> {
    for (index, fix) in fixes_m.iter().take(2).enumerate() {
        if let Some((component, value)) = first_non_finite(fix) {
            return Err(TrackError::Fix {
                index,
                source: KfError::NonFiniteMeasurement {
                    index: component,
                    value,
                },
            });
        }
    }
    let [first, second, ..] = fixes_m else {
        return Ok(fixes_m.to_vec());
    };
    let (x0, p0) = cv_two_point_prior(*first, *second, dt_s, pos_sigma_m);
    let mut kf = LinearKf::constant_velocity(dt_s, accel_psd_m2ps3, pos_sigma_m, x0, p0)
        .map_err(TrackError::Model)?;
    let mut estimates = Vec::with_capacity(fixes_m.len());
    estimates.extend_from_slice(&fixes_m[..2]);
    for (index, fix) in fixes_m.iter().enumerate().skip(2) {
        let fail = |source| TrackError::Fix { index, source };
        kf.predict().map_err(fail)?;
        kf.update(&Vector2::from(*fix)).map_err(fail)?;
        estimates.push([kf.state()[0], kf.state()[2]]);
    }
    Ok(estimates)
}

fn first_non_finite(values: &[f64]) -> Option<(usize, f64)> {
    values
        .iter()
        .copied()
        .enumerate()
        .find(|(_, v)| !v.is_finite())
}

fn all_finite(values: &[f64]) -> bool {
    values.iter().all(|v| v.is_finite())
}

fn check_finite(matrix: &'static str, values: &[f64]) -> Result<(), KfError> {
    if all_finite(values) {
        Ok(())
    } else {
        Err(KfError::NonFiniteModel { matrix })
    }
}

fn check_symmetric<const D: usize>(
    matrix: &'static str,
    m: &SMatrix<f64, D, D>,
) -> Result<(), KfError> {
    check_finite(matrix, m.as_slice())?;
    let asymmetry = (m - m.transpose()).amax();
    if asymmetry > 1e-9 * m.amax().max(1.0) {
        return Err(KfError::NotSymmetric { matrix });
    }
    Ok(())
}

fn symmetrized<const D: usize>(m: SMatrix<f64, D, D>) -> SMatrix<f64, D, D> {
    (m + m.transpose()) * 0.5
}

#[cfg(test)]
mod tests {
    use super::*;
    use link::rng::SplitMix64;
    use nalgebra::{Matrix1, Vector1};
    use proptest::prelude::*;

    /// A 1-D constant-velocity filter with numbers small enough to do by hand.
    #[test]
    fn two_steps_match_the_hand_computation() {
        // State (position, velocity), T = 1: F = [[1, 1], [0, 1]], H = [1, 0],
        // Q = diag(0, 1), R = 1, x0 = (0, 0), P0 = I.
        let mut kf = LinearKf::<2, 1>::new(
            SVector::<f64, 2>::zeros(),
            SMatrix::<f64, 2, 2>::identity(),
            SMatrix::<f64, 2, 2>::new(1.0, 1.0, 0.0, 1.0),
            SMatrix::<f64, 1, 2>::new(1.0, 0.0),
            SMatrix::<f64, 2, 2>::new(0.0, 0.0, 0.0, 1.0),
            Matrix1::new(1.0),
        )
        .unwrap();
        let close = |a: f64, b: f64| assert!((a - b).abs() < 1e-12, "{a} != {b}");

        // Predict 1: x = (0, 0); F P F^T = [[2, 1], [1, 1]], + Q = [[2, 1], [1, 2]].
        kf.predict().unwrap();
        close(kf.covariance()[(0, 0)], 2.0);
        close(kf.covariance()[(0, 1)], 1.0);
        close(kf.covariance()[(1, 1)], 2.0);

        // Update 1 with z = 1: y = 1, S = 2 + 1 = 3, K = (2, 1)/3, x = (2/3, 1/3),
        // P = P - K S K^T = [[2 - 4/3, 1 - 2/3], [1 - 2/3, 2 - 1/3]] = [[2/3, 1/3], [1/3, 5/3]].
        let u1 = kf.update(&Vector1::new(1.0)).unwrap();
        close(u1.innovation[0], 1.0);
        close(u1.innovation_cov[(0, 0)], 3.0);
        close(u1.nis, 1.0 / 3.0);
        assert_eq!(u1.test_ratio, None);
        close(kf.state()[0], 2.0 / 3.0);
        close(kf.state()[1], 1.0 / 3.0);
        close(kf.covariance()[(0, 0)], 2.0 / 3.0);
        close(kf.covariance()[(0, 1)], 1.0 / 3.0);
        close(kf.covariance()[(1, 1)], 5.0 / 3.0);

        // Predict 2: x = (2/3 + 1/3, 1/3) = (1, 1/3);
        // F P = [[1, 2], [1/3, 5/3]], F P F^T = [[3, 2], [2, 5/3]], + Q = [[3, 2], [2, 8/3]].
        kf.predict().unwrap();
        close(kf.state()[0], 1.0);
        close(kf.state()[1], 1.0 / 3.0);
        close(kf.covariance()[(0, 0)], 3.0);
        close(kf.covariance()[(1, 0)], 2.0);
        close(kf.covariance()[(1, 1)], 8.0 / 3.0);

        // Update 2 with z = 3, gated at 2 sigma: y = 2, S = 4, NIS = 4/4 = 1,
        // test ratio = 1 / (2^2 * 1) = 1/4; K = (3/4, 1/2), x = (1 + 3/2, 1/3 + 1) = (5/2, 4/3),
        // P = [[3 - 9/4, 2 - 3/2], [2 - 3/2, 8/3 - 1]] = [[3/4, 1/2], [1/2, 5/3]].
        let u2 = kf.update_gated(&Vector1::new(3.0), 2.0).unwrap();
        close(u2.innovation[0], 2.0);
        close(u2.innovation_cov[(0, 0)], 4.0);
        close(u2.nis, 1.0);
        close(u2.test_ratio.unwrap(), 0.25);
        close(kf.state()[0], 2.5);
        close(kf.state()[1], 4.0 / 3.0);
        close(kf.covariance()[(0, 0)], 0.75);
        close(kf.covariance()[(0, 1)], 0.5);
        close(kf.covariance()[(1, 0)], 0.5);
        close(kf.covariance()[(1, 1)], 5.0 / 3.0);
    }

    fn cv_filter() -> LinearKf<4, 2> {
        let (x0, p0) = cv_two_point_prior([0.0, 0.0], [1.0, 2.0], 0.02, 3.0);
        LinearKf::constant_velocity(0.02, 10.0, 3.0, x0, p0).unwrap()
    }

    #[test]
    fn constant_velocity_model_is_eqs_17_and_18() {
        let kf = cv_filter();
        let t = 0.02;
        #[rustfmt::skip]
        let f = SMatrix::<f64, 4, 4>::new(
            1.0, t, 0.0, 0.0,
            0.0, 1.0, 0.0, 0.0,
            0.0, 0.0, 1.0, t,
            0.0, 0.0, 0.0, 1.0,
        );
        assert_eq!(kf.f, f);
        assert_eq!(
            kf.h * Vector4::new(1.0, 2.0, 3.0, 4.0),
            Vector2::new(1.0, 3.0)
        );
        assert_eq!(kf.r, Matrix2::identity() * 9.0);
        assert!((kf.q[(0, 0)] - 10.0 * t.powi(3) / 3.0).abs() < 1e-18);
        assert!((kf.q[(2, 3)] - 10.0 * t * t / 2.0).abs() < 1e-18);
        assert_eq!(kf.q[(0, 2)], 0.0, "axes independent");
        // The two-point prior: velocity (1, 2) m / 0.02 s.
        assert_eq!(*kf.state(), Vector4::new(1.0, 50.0, 2.0, 100.0));
    }

    #[test]
    fn an_outlier_is_rejected_by_the_gate_and_leaves_the_state_alone() {
        let mut kf = cv_filter();
        kf.predict().unwrap();
        let before = kf;
        let err = kf
            .update_gated(&Vector2::new(1000.0, 2.0), 5.0)
            .unwrap_err();
        assert!(matches!(err, KfError::Rejected { test_ratio, .. } if test_ratio > 1.0));
        assert_eq!(kf, before);
        // A fix near the prediction passes the same gate.
        let ok = kf.update_gated(&Vector2::new(2.0, 4.0), 5.0).unwrap();
        assert!(ok.test_ratio.unwrap() < 1.0);
    }

    #[test]
    fn non_finite_inputs_are_typed_errors_and_never_reach_the_state() {
        let mut kf = cv_filter();
        let before = kf;
        assert!(matches!(
            kf.update(&Vector2::new(1.0, f64::NAN)),
            Err(KfError::NonFiniteMeasurement { index: 1, value }) if value.is_nan()
        ));
        assert!(matches!(
            kf.update(&Vector2::new(f64::INFINITY, 0.0)),
            Err(KfError::NonFiniteMeasurement { index: 0, .. })
        ));
        assert!(matches!(
            kf.update_gated(&Vector2::new(1.0, 2.0), f64::NAN),
            Err(KfError::InvalidGate { .. })
        ));
        assert_eq!(kf, before);
        let (x0, p0) = cv_two_point_prior([0.0, 0.0], [1.0, 2.0], 0.02, 3.0);
        assert!(matches!(
            LinearKf::constant_velocity(0.0, 1.0, 3.0, x0, p0),
            Err(KfError::InvalidParameter { name: "dt_s", .. })
        ));
        assert!(matches!(
            filter_position_track(&[[0.0, 0.0], [0.0, 1.0], [f64::NAN, 0.0]], 0.02, 1.0, 3.0),
            Err(TrackError::Fix { index: 2, .. })
        ));
    }

    proptest! {
        /// Joseph form plus symmetrization: P stays symmetric positive definite through any
        /// sequence of predicts and updates with finite measurements, however wild.
        #[test]
        fn covariance_stays_symmetric_positive_definite(
            dt_s in 1e-3f64..1.0,
            accel_psd_m2ps3 in 1e-3f64..1e3,
            pos_sigma_m in 0.1f64..100.0,
            first_fix_m in prop::array::uniform2(-1e4f64..1e4),
            second_fix_m in prop::array::uniform2(-1e4f64..1e4),
            steps in prop::collection::vec(
                (any::<bool>(), prop::array::uniform2(-1e5f64..1e5)),
                1..200,
            ),
        ) {
            let (x0, p0) = cv_two_point_prior(first_fix_m, second_fix_m, dt_s, pos_sigma_m);
            let mut kf =
                LinearKf::constant_velocity(dt_s, accel_psd_m2ps3, pos_sigma_m, x0, p0).unwrap();
            for (predict, z) in steps {
                if predict {
                    kf.predict().unwrap();
                } else {
                    kf.update(&Vector2::from(z)).unwrap();
                }
                let p = kf.covariance();
                prop_assert_eq!(p, &p.transpose());
                prop_assert!(p.cholesky().is_some(), "not positive definite: {}", p);
                prop_assert!(kf.state().iter().all(|v| v.is_finite()));
            }
        }
    }

    /// Seed 1 section IV: start (0, -1000) m, then waypoints A (0, 0), B (4000, 2000),
    /// C (0, 4000) m.
    const PAPER_PATH_M: [[f64; 2]; 4] =
        [[0.0, -1000.0], [0.0, 0.0], [4000.0, 2000.0], [0.0, 4000.0]];
    const PAPER_DT_S: f64 = 0.02;

    /// The path flown at constant speed, sampled every `PAPER_DT_S` until C: piecewise-constant
    /// velocity along the segments (the kinematic truth, without the paper's turn dynamics).
    fn paper_truth(speed_mps: f64) -> Vec<[f64; 2]> {
        let segments: Vec<([f64; 2], [f64; 2], f64)> = PAPER_PATH_M
            .windows(2)
            .map(|w| (w[0], w[1], (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1])))
            .collect();
        let length_m: f64 = segments.iter().map(|s| s.2).sum();
        let mut samples = Vec::new();
        for k in 0.. {
            let mut along_m = speed_mps * PAPER_DT_S * k as f64;
            if along_m > length_m {
                break;
            }
            for &(from, to, seg_m) in &segments {
                if along_m <= seg_m {
                    let frac = along_m / seg_m;
                    samples.push([
                        from[0] + frac * (to[0] - from[0]),
                        from[1] + frac * (to[1] - from[1]),
                    ]);
                    break;
                }
                along_m -= seg_m;
            }
        }
        samples
    }

    fn position_rmse_m(estimates: &[[f64; 2]], truth: &[[f64; 2]]) -> f64 {
        let sum_sq: f64 = estimates
            .iter()
            .zip(truth)
            .map(|(e, t)| (e[0] - t[0]).powi(2) + (e[1] - t[1]).powi(2))
            .sum();
        (sum_sq / truth.len() as f64).sqrt()
    }

    /// Seed 1 section IV: the A -> B -> C path at 75 and 100 m/s, T = 0.02 s, with Gaussian
    /// position noise of 30 m per axis (the paper gives no value; 30 m is a coarse GPS-like fix,
    /// large against a 1.5-2 m step so the filter has something to do). The acceleration PSD,
    /// 100 m^2/s^3, is set for the corners, which are velocity steps of up to 134 m/s (75 m/s
    /// through B's 127 degree turn); a quieter model smooths the legs better but lags at B.
    #[test]
    fn paper_scenario_filter_beats_the_raw_fixes() {
        const POS_SIGMA_M: f64 = 30.0;
        const ACCEL_PSD_M2PS3: f64 = 100.0;
        for (speed_mps, seed) in [(75.0, 75), (100.0, 100)] {
            let truth = paper_truth(speed_mps);
            let mut rng = SplitMix64::new(seed);
            let fixes: Vec<[f64; 2]> = truth
                .iter()
                .map(|t| {
                    [
                        t[0] + POS_SIGMA_M * rng.standard_normal(),
                        t[1] + POS_SIGMA_M * rng.standard_normal(),
                    ]
                })
                .collect();
            let estimates =
                filter_position_track(&fixes, PAPER_DT_S, ACCEL_PSD_M2PS3, POS_SIGMA_M).unwrap();
            assert_eq!(estimates.len(), truth.len());
            let raw_rmse_m = position_rmse_m(&fixes, &truth);
            let kf_rmse_m = position_rmse_m(&estimates, &truth);
            println!(
                "seed 1 path at {speed_mps} m/s ({} fixes): raw RMSE {raw_rmse_m:.2} m, \
                 filtered RMSE {kf_rmse_m:.2} m, ratio {:.3}",
                truth.len(),
                kf_rmse_m / raw_rmse_m
            );
            // Raw 2-D RMSE should be sqrt(2) sigma.
            assert!((raw_rmse_m / (POS_SIGMA_M * 2f64.sqrt()) - 1.0).abs() < 0.05);
            assert!(kf_rmse_m <= 0.4 * raw_rmse_m, "{kf_rmse_m} vs {raw_rmse_m}");
        }
    }
}
