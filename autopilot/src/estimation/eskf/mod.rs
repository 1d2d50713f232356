//! Seed 2, section VI: the error-state EKF (ES-EKF), after Sola, "Quaternion kinematics for the
//! error-state Kalman filter" (2017), with the global-frame gravity held fixed.
//!
//! # State
//!
//! * Nominal state [`NominalState`]: position `p` (NED, m), velocity `v` (NED, m/s), attitude `q`
//!   (unit quaternion, body FRD -> NED), accelerometer bias `a_b` (FRD, m/s^2), gyro bias `w_b`
//!   (FRD, rad/s), horizontal wind `w` (north, east, m/s; a random walk that only the drag
//!   fusion observes, as PX4 EKF2's wind states). Gravity is `g = (0, 0, link::GRAVITY_MPS2)` in
//!   NED.
//! * Error state (17): `[dp, dv, dtheta, da_b, dw_b, dw]`, indices [`POS`], [`VEL`], [`ATT`],
//!   [`ACCEL_BIAS`], [`GYRO_BIAS`], [`WIND`]. The angular error is LOCAL (body frame):
//!   `q_true = q ⊗ Exp(dtheta)` (Sola sec. 5.3.3, 7.1).
//!
//! # Predict ([`Eskf::predict`]), at the IMU rate
//!
//! Inputs: specific force `a_m` (FRD, m/s^2) and rate `w_m` (FRD, rad/s) averaged over the step,
//! step `dt_s`. Nominal kinematics (Sola eq. 260, local-error form):
//! `p += v dt + 1/2 (R(a_m - a_b) + g) dt^2`, `v += (R(a_m - a_b) + g) dt`,
//! `q = q ⊗ Exp((w_m - w_b) dt)`; the specific force is rotated with the mid-step attitude.
//! Covariance: `P = Fx P Fx^T + Fi Qi Fi^T` (Sola eq. 269-270) with
//! `dv/dtheta = -R [a_m - a_b]x dt`, `dv/da_b = -R dt`, `dtheta/dtheta = R((w_m - w_b) dt)^T`,
//! `dtheta/dw_b = -I dt`, `dw/dw = I`, and
//! `Qi = diag(s_a^2 dt, s_w^2 dt, s_ab^2 dt, s_wb^2 dt, s_wind^2 dt)` from the continuous noise
//! densities of [`EskfParams`]. `Fx` is applied by its non-identity blocks only (see
//! `propagate_covariance`), so a predict is about 700 multiply-adds, allocation-free.
//!
//! # Fusions (one file per aiding source)
//!
//! [`gps`] (position and velocity, against the delayed state), [`baro`] (height above the
//! barometric reference), [`mag`] (3-axis field against the earth-field model, or heading),
//! [`drag`] (the horizontal specific force of a multicopter in flight: rotor and body drag on
//! the air-relative velocity plus the accelerometer bias). Each fusion computes all innovations
//! and their variances `S = H P H^T + R` first and gates them PX4-style:
//! `test_ratio = nu^2 / (gate^2 S)` per axis, the largest is reported, and above 1 the whole
//! measurement is rejected ([`FusionReport::accepted`] false, nothing changes). Accepted
//! measurements are fused one scalar at a time (equivalent to the batch update for a diagonal
//! `R`): with `u = P h` (from the columns of `P` where `h` is not zero: a GPS axis has two),
//! `s = h u + r`, `K = u / s`, the covariance update is `P - u u^T / s`, which for this optimal
//! gain equals seed 2's Joseph form `(I - K H) P (I - K H)^T + K R K^T` (a property test checks
//! both that and positive definiteness). The scalars' updates are expressed on the prior `P`
//! and applied in one pass over its upper triangle, refused (`NumericalFailure`, nothing
//! changes) if a variance would not stay positive, as PX4 EKF2 does. The summed error estimate
//! is then injected into the nominal state and the error is reset with
//! `G = diag(I, I, I - [dtheta/2]x, I, I, I)`, `P = G P G^T` (Sola sec. 6.2-6.3), which changes
//! only the attitude rows and columns; the upper triangle is then mirrored, so `P` is exactly
//! symmetric after every fusion, as after every predict. After every step its diagonal is
//! bounded (see [`Eskf::covariance`]).
//!
//! # Measurement delay
//!
//! The filter keeps a short ring of past nominal positions and velocities ([`HISTORY_LEN`]
//! predict steps, about 0.25 s at 250 Hz). A delayed measurement (GPS: measured `age_s` before
//! now) is compared with the buffered nominal state at its measurement time, shifted by every
//! correction injected since (the corrections are assumed constant over the short delay), and
//! fused into the CURRENT error state with `H_pos = [I, -age I, 0, 0, 0]` (first order:
//! `dp(t - age) = dp(t) - age dv(t)`) and `H_vel = [0, I, 0, 0, 0]`. This is the simple
//! alternative to PX4's delayed-horizon filter; its error is second order in the delay.
//!
//! The sensor front-end that turns HIL frames into these calls (timestamps, validation,
//! alignment, bookkeeping) is [`frontend::EstimatorFrontEnd`].

pub mod baro;
pub mod drag;
pub mod frontend;
pub mod gps;
mod history;
pub mod mag;
pub mod params;
pub mod validator;
pub mod vision;

use link::GRAVITY_MPS2;
use nalgebra::{Matrix3, SMatrix, SVector, UnitQuaternion, Vector2, Vector3};
use serde::{Deserialize, Serialize};

use history::History;

pub use frontend::EstimatorFrontEnd;
pub use history::HISTORY_LEN;

/// Dimension of the error state.
pub const ERROR_DIM: usize = 17;
/// Index of `dp` (NED, m) in the error state.
pub const POS: usize = 0;
/// Index of `dv` (NED, m/s).
pub const VEL: usize = 3;
/// Index of `dtheta` (local/body rotation vector, rad).
pub const ATT: usize = 6;
/// Index of `da_b` (FRD, m/s^2).
pub const ACCEL_BIAS: usize = 9;
/// Index of `dw_b` (FRD, rad/s).
pub const GYRO_BIAS: usize = 12;
/// Index of the horizontal wind error `dw` (north, east; m/s).
pub const WIND: usize = 15;

/// Error-state covariance.
pub type Covariance = SMatrix<f64, ERROR_DIM, ERROR_DIM>;
/// An error-state vector (or a measurement Jacobian row).
pub type ErrorVector = SVector<f64, ERROR_DIM>;

/// Longest step [`Eskf::predict`] integrates, s. Longer gaps are the front-end's business
/// ([`Eskf::coast`]).
pub const MAX_PREDICT_DT_S: f64 = 0.1;

/// Bounds on the diagonal of `P`, per error block `[min, max]` variance (units squared of the
/// block; the wind's two states are the sixth). The minimum keeps the filter from locking; the
/// maximum keeps an unaided filter's numbers sane (100 m, 100 m/s, 1 rad, 1 m/s^2, 0.1 rad/s,
/// 10 m/s).
const VARIANCE_BOUNDS: [[f64; 2]; 6] = [
    [1e-6, 1e4],
    [1e-6, 1e4],
    [1e-10, 1.0],
    [1e-12, 1.0],
    [1e-14, 1e-2],
    [1e-6, 1e2],
];

/// How the magnetometer is fused (see [`mag`]).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MagFusion {
    /// The 3-axis field against the earth-field model: corrects heading and tilt.
    #[default]
    Field,
    /// The heading only: a disturbed field can never tilt the estimate.
    Heading,
}

/// The ES-EKF's parameters, loaded once (serde, all fields default) and validated once
/// ([`EskfParams::validate`]). The IMU noise defaults are the simulator's sensor defaults.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EskfParams {
    // ---- process noise (continuous densities) ----
    /// Accelerometer white noise density, m/s^2/sqrt(Hz).
    pub accel_noise_mps2_per_rthz: f64,
    /// Gyro white noise density, rad/s/sqrt(Hz).
    pub gyro_noise_radps_per_rthz: f64,
    /// Accelerometer bias random walk, m/s^3/sqrt(Hz).
    pub accel_bias_random_walk_mps3_per_rthz: f64,
    /// Gyro bias random walk, rad/s^2/sqrt(Hz).
    pub gyro_bias_random_walk_radps2_per_rthz: f64,
    /// Horizontal wind random walk, m/s^2/sqrt(Hz) (PX4 EKF2_WIND_NSD).
    pub wind_random_walk_mps2_per_rthz: f64,

    // ---- initial uncertainty after alignment ----
    /// 1-sigma initial velocity uncertainty per axis, m/s.
    pub init_vel_sigma_mps: f64,
    /// 1-sigma initial roll and pitch uncertainty besides the accelerometer bias's share, rad
    /// (the front-end adds that share, correlated with the bias:
    /// [`Eskf::couple_alignment_to_accel_bias`]).
    pub init_tilt_sigma_rad: f64,
    /// 1-sigma initial heading uncertainty, rad.
    pub init_yaw_sigma_rad: f64,
    /// 1-sigma initial accelerometer bias per axis, m/s^2 (PX4 EKF2_ABIAS_INIT, 0.2 there for
    /// uncalibrated IMUs; the simulated IMU's turn-on bias is 0.03 per axis). On the ground and
    /// in hover a horizontal bias and a tilt are indistinguishable to IMU and GPS; the drag fusion
    /// then splits the measured offset between bias and wind in the ratio of this variance to
    /// the wind's (`init_wind_sigma_mps` times the drag slope): 0.1 gives the bias about 80% on
    /// the x500 (0.05 gave it a third).
    pub init_accel_bias_sigma_mps2: f64,
    /// 1-sigma initial gyro bias per axis, rad/s (PX4 EKF2_GBIAS_INIT; simulated turn-on 0.002).
    pub init_gyro_bias_sigma_radps: f64,
    /// 1-sigma initial wind per horizontal axis, m/s (PX4 starts its wind states at zero with
    /// 1 m/s). In hover a steady wind and a horizontal accelerometer bias both offset the
    /// measured drag; this and `init_accel_bias_sigma_mps2` decide how the offset is shared.
    pub init_wind_sigma_mps: f64,

    // ---- measurement noise ----
    /// Floor on the GPS position noise (the fix's eph/epv are used when larger), m.
    pub gps_pos_noise_min_m: f64,
    /// GPS velocity noise per axis (HIL_GPS carries no speed accuracy), m/s.
    pub gps_vel_noise_mps: f64,
    /// Barometric altitude noise, m.
    pub baro_noise_m: f64,
    /// Magnetometer noise per axis, gauss; the heading noise is this over the horizontal field.
    pub mag_noise_gauss: f64,
    /// Floor on the heading noise, rad.
    pub mag_heading_noise_min_rad: f64,
    /// Magnetic declination (true heading = magnetic heading + declination), rad. The
    /// simulator's dipole field has none.
    pub mag_declination_rad: f64,
    /// Random walk of the barometer's offset to the local frame, m/sqrt(s).
    pub baro_offset_random_walk_m_per_rthz: f64,

    // ---- drag model (see [`drag`]; all zero, the default, has none; the coefficients also
    // serve the cascade's MPC_DRAG_FF) ----
    /// Fuse the drag model where it holds (EKF2_DRAG_CTRL; the front end probes it first and
    /// suspends it on a rejection: in gusts and before the wind is known it is out).
    pub drag_fusion: bool,
    /// Linear drag per unit mass along body x and y, 1/s (PX4 EKF2_MCOEF, rotor momentum drag).
    pub drag_linear_per_s: [f64; 2],
    /// Quadratic drag per unit mass along body x and y, 1/m (PX4's bluff-body term,
    /// `rho / (2 EKF2_BCOEF)`), applied per axis as `k |u| u`.
    pub drag_quadratic_per_m: [f64; 2],
    /// Noise of the averaged horizontal specific force, per axis, m/s^2 (PX4 EKF2_DRAG_NOISE).
    pub drag_noise_mps2: f64,
    /// The accelerometer is averaged this long for each drag fusion, s.
    pub drag_window_s: f64,

    // ---- innovation gates: a test ratio above 1 means an innovation beyond this many
    // standard deviations of its predicted spread ----
    /// GPS position gate, sigma (PX4 EKF2_GPS_P_GATE).
    pub gps_pos_gate_sigma: f64,
    /// How long before its HIL_GPS timestamp a fix was measured, s (PX4 EKF2_GPS_DELAY, in
    /// ms there). 0 for our simulator, which stamps a fix with its measurement time; a
    /// simulator that stamps at send time (jMAVSim: a fix ~200 ms old) needs its age here.
    /// At most [`MAX_GPS_DELAY_S`]: the delayed-state history is that long.
    pub gps_delay_s: f64,
    /// GPS velocity gate, sigma (PX4 EKF2_GPS_V_GATE).
    pub gps_vel_gate_sigma: f64,
    /// Barometer gate, sigma (PX4 EKF2_BARO_GATE); also gates the baro-offset learning.
    pub baro_gate_sigma: f64,
    /// Magnetometer gate, sigma (PX4 EKF2_MAG_GATE / EKF2_HDG_GATE), per axis of the field or
    /// on the heading.
    pub mag_gate_sigma: f64,
    /// Drag gate, sigma (PX4 uses 5).
    pub drag_gate_sigma: f64,

    // ---- vision (see [`vision`]) ----
    /// Vision aiding (PX4 EKF2_EV_CTRL's role): 1 fuses the stereo camera's features of known
    /// landmarks when frames arrive, 0 ignores them.
    pub ev_ctrl: u8,
    /// Pixel noise per image coordinate of a stereo feature, px (the simulator's is 1).
    pub vision_noise_px: f64,
    /// Stereo feature gate, sigma per coordinate.
    pub vision_gate_sigma: f64,
    /// Scale of the four IMU process-noise variances (white noise and bias random walks) in
    /// `Qi`: seed 2's lesson, made a parameter. Above 1 the filter trusts its prediction less and
    /// the aiding more (seed 2 used 9 against a confidently wrong VIO estimate). 0 (the
    /// default) is automatic: [`AUTO_VISION_IMU_NOISE_SCALE`] once stereo frames aid the filter
    /// ([`Eskf::set_vision_aided`]), else 1. The simulated IMU is sampled, not integrated, at
    /// the frame rate, so the prediction misses the rotor-rate wiggle between samples; against
    /// 1 px features at 20 Hz that made the VIO estimate confidently wrong (position NEES 136
    /// for 3, 2 of 5 box flights lost), against GPS it does not matter (and 9 let a crazyflie's
    /// take-off wander with the GPS noise). BENCHMARKS.md, `cargo bench -p autopilot --bench vio`.
    pub imu_noise_scale: f64,
    /// How the magnetometer is fused: `field` (3-axis, against the earth-field model) or
    /// `heading` (PX4 EKF2_MAG_TYPE). See [`mag`].
    pub mag_fusion: MagFusion,

    // ---- front-end ----
    /// Seconds of stillness averaged for the alignment (tilt from gravity, heading from mag).
    pub align_duration_s: f64,
    /// Stillness: largest | |accel| - g | during the alignment, m/s^2.
    pub align_max_accel_deviation_mps2: f64,
    /// Stillness: largest |gyro| during the alignment, rad/s.
    pub align_max_rate_radps: f64,
    /// IMU steps longer than this are gaps: not integrated, coasted and counted, s.
    pub max_imu_dt_s: f64,
    /// At most this much of a gap is coasted at constant velocity, s.
    pub max_coast_s: f64,
    /// Unknown acceleration assumed during a gap (velocity uncertainty growth), m/s^2.
    pub coast_accel_sigma_mps2: f64,
    /// Unknown rotation rate assumed during a gap (attitude uncertainty growth), rad/s.
    pub coast_rate_sigma_radps: f64,
    /// Accelerometer samples above this magnitude are rejected as absurd, m/s^2 (20 g).
    pub max_accel_mps2: f64,
    /// Gyro samples above this magnitude are rejected as absurd, rad/s.
    pub max_rate_radps: f64,
    /// GPS fixes with a worse horizontal accuracy are not used, m.
    pub gps_max_eph_m: f64,
    /// GPS fixes with fewer satellites are not used (PX4 EKF2_REQ_NSATS).
    pub gps_min_satellites: u8,
    /// After GPS positions have been rejected this long, the position is reset to GPS, s.
    pub gps_reset_timeout_s: f64,
    /// After GPS velocities have been rejected this long, the velocity is reset to GPS, s.
    /// (The simulator stops a landing vehicle within one physics step without an accelerometer
    /// impulse; a real touchdown is milder but a stuck velocity must not outlive it.)
    pub gps_vel_reset_timeout_s: f64,
    /// The estimate stays valid this long without an accepted GPS position, s. PX4's
    /// EKF2_NOAID_TOUT is 5 s; this IMU dead-reckons 10 s at 5 m/s within about 1 m.
    pub dead_reckoning_timeout_s: f64,
    /// The estimate is invalid while the horizontal position uncertainty exceeds this, m.
    pub max_horizontal_pos_sigma_m: f64,
    /// GPS is healthy while a position has been fused within this time, s.
    pub gps_timeout_s: f64,
    /// The barometer is healthy (and the height reference) while fused within this time, s.
    pub baro_timeout_s: f64,
    /// The magnetometer is healthy while a heading has been fused within this time, s.
    pub mag_timeout_s: f64,
    /// Magnetometer samples weaker than this are rejected, gauss.
    pub mag_min_gauss: f64,
    /// Magnetometer samples stronger than this are rejected, gauss.
    pub mag_max_gauss: f64,
}

/// Longest GPS delay (`EskfParams::gps_delay_s`): the delayed-state history (64 frames at
/// 250 Hz, 0.256 s) less a frame.
pub const MAX_GPS_DELAY_S: f64 = 0.25;

impl Default for EskfParams {
    fn default() -> Self {
        Self {
            accel_noise_mps2_per_rthz: 3.0e-3,
            gyro_noise_radps_per_rthz: 3.0e-4,
            accel_bias_random_walk_mps3_per_rthz: 3.0e-4,
            gyro_bias_random_walk_radps2_per_rthz: 2.0e-5,
            wind_random_walk_mps2_per_rthz: 0.05,
            init_vel_sigma_mps: 0.5,
            init_tilt_sigma_rad: 0.005,
            init_yaw_sigma_rad: 0.05,
            init_accel_bias_sigma_mps2: 0.1,
            init_gyro_bias_sigma_radps: 0.01,
            init_wind_sigma_mps: 1.0,
            gps_pos_noise_min_m: 0.3,
            gps_vel_noise_mps: 0.1,
            baro_noise_m: 0.1,
            mag_noise_gauss: 0.005,
            mag_heading_noise_min_rad: 0.005,
            mag_declination_rad: 0.0,
            baro_offset_random_walk_m_per_rthz: 0.01,
            drag_fusion: true,
            drag_linear_per_s: [0.0; 2],
            drag_quadratic_per_m: [0.0; 2],
            drag_noise_mps2: 0.05,
            drag_window_s: 0.05,
            gps_pos_gate_sigma: 5.0,
            gps_delay_s: 0.0,
            gps_vel_gate_sigma: 5.0,
            baro_gate_sigma: 5.0,
            mag_gate_sigma: 5.0,
            drag_gate_sigma: 5.0,
            ev_ctrl: 1,
            vision_noise_px: 1.0,
            vision_gate_sigma: 5.0,
            imu_noise_scale: 0.0,
            mag_fusion: MagFusion::Field,
            align_duration_s: 2.0,
            align_max_accel_deviation_mps2: 1.0,
            align_max_rate_radps: 0.2,
            max_imu_dt_s: 0.1,
            max_coast_s: 1.0,
            coast_accel_sigma_mps2: 3.0,
            coast_rate_sigma_radps: 0.1,
            max_accel_mps2: 20.0 * GRAVITY_MPS2,
            max_rate_radps: 35.0,
            gps_max_eph_m: 5.0,
            gps_min_satellites: 6,
            gps_reset_timeout_s: 5.0,
            gps_vel_reset_timeout_s: 1.0,
            dead_reckoning_timeout_s: 15.0,
            max_horizontal_pos_sigma_m: 5.0,
            gps_timeout_s: 1.0,
            baro_timeout_s: 0.5,
            mag_timeout_s: 0.5,
            mag_min_gauss: 0.05,
            mag_max_gauss: 2.0,
        }
    }
}

impl EskfParams {
    /// Checks every value; the error is `(field, message)`.
    pub fn validate(&self) -> Result<(), (String, String)> {
        for (n, v) in [
            ("accel_noise_mps2_per_rthz", self.accel_noise_mps2_per_rthz),
            ("gyro_noise_radps_per_rthz", self.gyro_noise_radps_per_rthz),
            (
                "accel_bias_random_walk_mps3_per_rthz",
                self.accel_bias_random_walk_mps3_per_rthz,
            ),
            (
                "gyro_bias_random_walk_radps2_per_rthz",
                self.gyro_bias_random_walk_radps2_per_rthz,
            ),
            (
                "wind_random_walk_mps2_per_rthz",
                self.wind_random_walk_mps2_per_rthz,
            ),
            ("init_wind_sigma_mps", self.init_wind_sigma_mps),
            ("init_vel_sigma_mps", self.init_vel_sigma_mps),
            ("init_tilt_sigma_rad", self.init_tilt_sigma_rad),
            ("init_yaw_sigma_rad", self.init_yaw_sigma_rad),
            (
                "init_accel_bias_sigma_mps2",
                self.init_accel_bias_sigma_mps2,
            ),
            (
                "init_gyro_bias_sigma_radps",
                self.init_gyro_bias_sigma_radps,
            ),
            ("gps_pos_noise_min_m", self.gps_pos_noise_min_m),
            ("gps_vel_noise_mps", self.gps_vel_noise_mps),
            ("baro_noise_m", self.baro_noise_m),
            ("mag_noise_gauss", self.mag_noise_gauss),
            ("mag_heading_noise_min_rad", self.mag_heading_noise_min_rad),
            (
                "baro_offset_random_walk_m_per_rthz",
                self.baro_offset_random_walk_m_per_rthz,
            ),
            ("gps_pos_gate_sigma", self.gps_pos_gate_sigma),
            ("gps_vel_gate_sigma", self.gps_vel_gate_sigma),
            ("baro_gate_sigma", self.baro_gate_sigma),
            ("mag_gate_sigma", self.mag_gate_sigma),
            ("drag_gate_sigma", self.drag_gate_sigma),
            ("vision_noise_px", self.vision_noise_px),
            ("vision_gate_sigma", self.vision_gate_sigma),
            ("drag_noise_mps2", self.drag_noise_mps2),
            ("drag_window_s", self.drag_window_s),
            ("align_duration_s", self.align_duration_s),
            (
                "align_max_accel_deviation_mps2",
                self.align_max_accel_deviation_mps2,
            ),
            ("align_max_rate_radps", self.align_max_rate_radps),
            ("max_imu_dt_s", self.max_imu_dt_s),
            ("max_coast_s", self.max_coast_s),
            ("coast_accel_sigma_mps2", self.coast_accel_sigma_mps2),
            ("coast_rate_sigma_radps", self.coast_rate_sigma_radps),
            ("max_accel_mps2", self.max_accel_mps2),
            ("max_rate_radps", self.max_rate_radps),
            ("gps_max_eph_m", self.gps_max_eph_m),
            ("gps_reset_timeout_s", self.gps_reset_timeout_s),
            ("gps_vel_reset_timeout_s", self.gps_vel_reset_timeout_s),
            ("dead_reckoning_timeout_s", self.dead_reckoning_timeout_s),
            (
                "max_horizontal_pos_sigma_m",
                self.max_horizontal_pos_sigma_m,
            ),
            ("gps_timeout_s", self.gps_timeout_s),
            ("baro_timeout_s", self.baro_timeout_s),
            ("mag_timeout_s", self.mag_timeout_s),
            ("mag_min_gauss", self.mag_min_gauss),
            ("mag_max_gauss", self.mag_max_gauss),
        ] {
            link::validate::positive(format_args!("eskf.{n}"), v)?;
        }
        for (name, k) in [
            ("drag_linear_per_s", self.drag_linear_per_s),
            ("drag_quadratic_per_m", self.drag_quadratic_per_m),
        ] {
            if !k.iter().all(|v| v.is_finite() && *v >= 0.0) {
                return Err((
                    format!("eskf.{name}"),
                    format!("must be finite numbers >= 0, got {k:?}"),
                ));
            }
        }
        if !(self.gps_delay_s.is_finite() && (0.0..=MAX_GPS_DELAY_S).contains(&self.gps_delay_s)) {
            return Err((
                "eskf.gps_delay_s".into(),
                format!(
                    "must be within 0..{MAX_GPS_DELAY_S} s (the delayed-state history), got {}",
                    self.gps_delay_s
                ),
            ));
        }
        if !self.mag_declination_rad.is_finite()
            || self.mag_declination_rad.abs() > std::f64::consts::PI
        {
            return Err((
                "eskf.mag_declination_rad".into(),
                format!("must be within -pi..pi, got {}", self.mag_declination_rad),
            ));
        }
        if self.max_imu_dt_s > MAX_PREDICT_DT_S {
            return Err((
                "eskf.max_imu_dt_s".into(),
                format!(
                    "must be at most {MAX_PREDICT_DT_S} s, got {}",
                    self.max_imu_dt_s
                ),
            ));
        }
        if !(self.imu_noise_scale == 0.0 || (0.1..=100.0).contains(&self.imu_noise_scale)) {
            return Err((
                "eskf.imu_noise_scale".into(),
                format!(
                    "must be 0 (automatic) or 0.1..=100, got {}",
                    self.imu_noise_scale
                ),
            ));
        }
        if self.ev_ctrl > 1 {
            return Err((
                "eskf.ev_ctrl".into(),
                format!(
                    "must be 0 (off) or 1 (stereo features), got {}",
                    self.ev_ctrl
                ),
            ));
        }
        if self.mag_min_gauss >= self.mag_max_gauss {
            return Err((
                "eskf.mag_min_gauss".into(),
                format!(
                    "must be below mag_max_gauss ({}), got {}",
                    self.mag_max_gauss, self.mag_min_gauss
                ),
            ));
        }
        Ok(())
    }
}

/// The nominal (large-signal) state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NominalState {
    pub pos_ned_m: Vector3<f64>,
    pub vel_ned_mps: Vector3<f64>,
    /// Body (FRD) to NED.
    pub attitude: UnitQuaternion<f64>,
    pub accel_bias_frd_mps2: Vector3<f64>,
    pub gyro_bias_frd_radps: Vector3<f64>,
    /// Horizontal wind, north and east, m/s (the velocity of the air over ground).
    pub wind_ne_mps: Vector2<f64>,
}

impl NominalState {
    /// At rest at `pos_ned_m` with attitude `attitude`, zero biases and still air.
    pub fn at_rest(pos_ned_m: Vector3<f64>, attitude: UnitQuaternion<f64>) -> Self {
        Self {
            pos_ned_m,
            vel_ned_mps: Vector3::zeros(),
            attitude,
            accel_bias_frd_mps2: Vector3::zeros(),
            gyro_bias_frd_radps: Vector3::zeros(),
            wind_ne_mps: Vector2::zeros(),
        }
    }

    fn is_finite(&self) -> bool {
        let v = |x: &Vector3<f64>| x.iter().all(|c| c.is_finite());
        v(&self.pos_ned_m)
            && v(&self.vel_ned_mps)
            && self.attitude.coords.iter().all(|c| c.is_finite())
            && v(&self.accel_bias_frd_mps2)
            && v(&self.gyro_bias_frd_radps)
            && self.wind_ne_mps.iter().all(|c| c.is_finite())
    }
}

/// The initial uncertainty the fusion unit tests start from.
#[cfg(test)]
pub(crate) const TEST_SIGMAS: InitialSigmas = InitialSigmas {
    pos_ned_m: Vector3::new(1.0, 1.0, 1.0),
    vel_ned_mps: Vector3::new(0.5, 0.5, 0.5),
    attitude_rad: Vector3::new(0.05, 0.05, 0.05),
    accel_bias_mps2: 0.1,
    gyro_bias_radps: 0.01,
};

/// 1-sigma uncertainty of an initial state (a diagonal `P`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct InitialSigmas {
    /// m, per NED axis.
    pub pos_ned_m: Vector3<f64>,
    /// m/s, per NED axis.
    pub vel_ned_mps: Vector3<f64>,
    /// rad, per local (body) axis; the third is the heading for a level vehicle.
    pub attitude_rad: Vector3<f64>,
    /// m/s^2, per axis.
    pub accel_bias_mps2: f64,
    /// rad/s, per axis.
    pub gyro_bias_radps: f64,
}

/// 1-sigma uncertainties read back from `P` (square roots of its diagonal).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ErrorSigmas {
    pub pos_ned_m: Vector3<f64>,
    pub vel_ned_mps: Vector3<f64>,
    pub attitude_rad: Vector3<f64>,
    pub accel_bias_frd_mps2: Vector3<f64>,
    pub gyro_bias_frd_radps: Vector3<f64>,
}

/// Diagnostics of one fusion of an `N`-axis measurement.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct FusionReport<const N: usize> {
    /// Measurement minus prediction, per axis, in the measurement's units.
    pub innovation: SVector<f64, N>,
    /// Innovation variance `H P H^T + R` per axis (the diagonal of `S`), units squared.
    pub innovation_variance: SVector<f64, N>,
    /// Largest `innovation^2 / (gate^2 * variance)` over the axes; above 1 rejects.
    pub test_ratio: f64,
    /// The measurement passed the gate and was fused.
    pub accepted: bool,
}

/// Why a predict could not run (the state is left unchanged).
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum EskfError {
    #[error("time step {0} s is not in (0, {MAX_PREDICT_DT_S}] s")]
    BadTimeStep(f64),
    #[error("IMU sample is not finite")]
    NonFiniteImu,
}

/// Why a measurement could not be fused at all (as opposed to gated: see
/// [`FusionReport::accepted`]). The state is left unchanged.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum FusionError {
    #[error("measurement is not finite")]
    NonFinite,
    #[error("measurement noise {0} is not a positive finite number")]
    BadNoise(f64),
    #[error("measurement taken {age_s:.3} s ago is outside the {span_s:.3} s state history")]
    OutsideHistory { age_s: f64, span_s: f64 },
    #[error("innovation variance {0} is not positive")]
    BadInnovationVariance(f64),
    #[error("horizontal magnetic field {0:.3} gauss is too weak for a heading")]
    WeakHorizontalField(f64),
    #[error("no drag model: every drag coefficient is zero")]
    NoDragModel,
    #[error("the update produced a non-finite state")]
    NumericalFailure,
}

/// One scalar observation of the error state: `innovation = z - h(x)`, the Jacobian row `h`
/// with respect to the error state (by its non-zero entries), noise variance `noise_var`.
#[derive(Debug, Clone, Copy)]
pub(crate) struct ScalarObservation {
    pub h: SparseRow,
    pub innovation: f64,
    pub noise_var: f64,
}

/// A measurement Jacobian row by its non-zero entries (a GPS axis has two, the barometer one),
/// so that `P h` reads only those columns of `P` and dot products cost a few multiplies.
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct SparseRow {
    len: usize,
    index: [u8; ERROR_DIM],
    value: [f64; ERROR_DIM],
}

impl SparseRow {
    /// The row with `value` at error-state index `j` added (each index at most once; zeros are
    /// left out).
    pub fn with(mut self, j: usize, value: f64) -> Self {
        assert!(j < ERROR_DIM && self.len < ERROR_DIM, "row entry {j}");
        if value != 0.0 {
            self.index[self.len] = j as u8;
            self.value[self.len] = value;
            self.len += 1;
        }
        self
    }

    /// The non-zero entries of a dense row.
    #[cfg(test)]
    pub fn from_dense(h: &ErrorVector) -> Self {
        h.iter()
            .enumerate()
            .fold(Self::default(), |row, (j, &v)| row.with(j, v))
    }

    fn entries(&self) -> impl Iterator<Item = (usize, f64)> + '_ {
        self.index[..self.len]
            .iter()
            .zip(&self.value[..self.len])
            .map(|(&j, &v)| (usize::from(j), v))
    }

    fn is_finite(&self) -> bool {
        self.value[..self.len].iter().all(|v| v.is_finite())
    }

    fn dot(&self, v: &ErrorVector) -> f64 {
        self.entries().map(|(j, h)| h * v[j]).sum()
    }

    /// `P h`.
    fn times(&self, p: &Covariance) -> ErrorVector {
        let mut u = ErrorVector::zeros();
        let ps = p.as_slice();
        for (j, h) in self.entries() {
            let col = &ps[j * ERROR_DIM..(j + 1) * ERROR_DIM];
            for (ui, &pij) in u.as_mut_slice().iter_mut().zip(col) {
                *ui += pij * h;
            }
        }
        u
    }
}

/// The error-state EKF. Pure: time enters only as `dt_s` and measurement ages.
#[derive(Debug, Clone)]
pub struct Eskf {
    params: EskfParams,
    x: NominalState,
    p: Covariance,
    history: History,
    /// Filter time: the sum of every predicted or coasted step, s.
    elapsed_s: f64,
    /// Sums of every position and velocity correction injected (for the delayed state).
    corr_pos_m: Vector3<f64>,
    corr_vel_mps: Vector3<f64>,
    /// Product of every gyro increment integrated (for the delayed attitude).
    gyro_rotation: UnitQuaternion<f64>,
    /// Stereo frames aid the filter (the automatic IMU noise scale).
    vision_aided: bool,
    /// Extra velocity process noise while the accelerometer is replaced by a stand-in
    /// ([`Eskf::set_accel_stand_in`]), m/s^2/sqrt(Hz).
    stand_in_noise_mps2_per_rthz: f64,
}

/// The automatic `imu_noise_scale` while stereo frames aid the filter: seed 2's 9.
pub const AUTO_VISION_IMU_NOISE_SCALE: f64 = 9.0;

fn skew(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

fn gravity_ned() -> Vector3<f64> {
    Vector3::new(0.0, 0.0, GRAVITY_MPS2)
}

fn all_finite<const R: usize, const C: usize>(m: &SMatrix<f64, R, C>) -> bool {
    m.as_slice().iter().all(|v| v.is_finite())
}

impl Eskf {
    /// New noise and gate parameters from the next call on; the state and covariance stay.
    pub fn set_params(&mut self, p: &EskfParams) {
        self.params = p.clone();
    }
}

impl Eskf {
    /// A filter at `nominal` with a diagonal covariance from `sigmas`.
    pub fn new(params: EskfParams, nominal: NominalState, sigmas: &InitialSigmas) -> Self {
        let mut f = Self {
            params,
            x: nominal,
            p: Covariance::zeros(),
            history: History::default(),
            elapsed_s: 0.0,
            corr_pos_m: Vector3::zeros(),
            corr_vel_mps: Vector3::zeros(),
            gyro_rotation: UnitQuaternion::identity(),
            vision_aided: false,
            stand_in_noise_mps2_per_rthz: 0.0,
        };
        f.reset(nominal, sigmas);
        f
    }

    /// Re-initialises the state and covariance (the time base continues; the delay history
    /// restarts).
    pub fn reset(&mut self, nominal: NominalState, sigmas: &InitialSigmas) {
        self.x = nominal;
        self.p = Covariance::zeros();
        for i in 0..3 {
            self.p[(POS + i, POS + i)] = sigmas.pos_ned_m[i].powi(2);
            self.p[(VEL + i, VEL + i)] = sigmas.vel_ned_mps[i].powi(2);
            self.p[(ATT + i, ATT + i)] = sigmas.attitude_rad[i].powi(2);
            self.p[(ACCEL_BIAS + i, ACCEL_BIAS + i)] = sigmas.accel_bias_mps2.powi(2);
            self.p[(GYRO_BIAS + i, GYRO_BIAS + i)] = sigmas.gyro_bias_radps.powi(2);
        }
        for i in 0..2 {
            self.p[(WIND + i, WIND + i)] = self.params.init_wind_sigma_mps.powi(2);
        }
        self.condition_covariance();
        self.history.clear();
        self.record();
    }

    /// Adds to `P` the attitude error that levelling on the accelerometer inherits from its
    /// bias, correlated with the bias: call after [`Eskf::new`] at the attitude of an alignment
    /// that took roll and pitch from the mean specific force and the heading from the mean body
    /// field `mag_frd_gauss` through that tilt. (Levelling reads a bias `b` as a tilt,
    /// `dtheta = -[z_b]x b / g` with `z_b` the down axis in body axes, and the tilt-compensated
    /// heading turns with the tilt about magnetic north, by the field's down-to-north ratio.)
    /// Without the correlation the filter would take the tilt as known to `init_tilt_sigma_rad`
    /// on its own and move it with every GPS velocity and magnetometer sample; with it, the
    /// part of the tilt that is the bias moves only with the bias.
    pub fn couple_alignment_to_accel_bias(&mut self, mag_frd_gauss: &Vector3<f64>) {
        let r = *self.x.attitude.to_rotation_matrix().matrix();
        let down = Vector3::z();
        let z_b = r.transpose() * down;
        let m = r * mag_frd_gauss;
        let horizontal = Vector3::new(m.x, m.y, 0.0);
        let east = down.cross(&horizontal.normalize());
        let strength = down.cross(&m).dot(&east);
        if !(strength.is_finite() && strength > 1e-9) {
            return;
        }
        // Column k: the local attitude error (true minus estimate) left by a unit bias on body
        // axis k. phi is the NED rotation from the truth to the estimate.
        let column = |k: usize| {
            let phi_tilt = r * z_b.cross(&Vector3::ith(k, 1.0)) / GRAVITY_MPS2;
            let phi_heading = -phi_tilt.cross(&m).dot(&east) / strength;
            -(r.transpose() * (phi_tilt + down * phi_heading))
        };
        let g = Matrix3::from_columns(&[column(0), column(1), column(2)]);
        let p_bb = self
            .p
            .fixed_view::<3, 3>(ACCEL_BIAS, ACCEL_BIAS)
            .into_owned();
        let p_tb = g * p_bb;
        let p_tt = p_tb * g.transpose() + self.p.fixed_view::<3, 3>(ATT, ATT);
        self.p.fixed_view_mut::<3, 3>(ATT, ATT).copy_from(&p_tt);
        self.p
            .fixed_view_mut::<3, 3>(ATT, ACCEL_BIAS)
            .copy_from(&p_tb);
        self.p
            .fixed_view_mut::<3, 3>(ACCEL_BIAS, ATT)
            .copy_from(&p_tb.transpose());
        self.condition_covariance();
    }

    pub fn params(&self) -> &EskfParams {
        &self.params
    }

    pub fn nominal(&self) -> &NominalState {
        &self.x
    }

    /// The error-state covariance: symmetric, with its diagonal within per-block bounds
    /// (position 1e-3..100 m, velocity 1e-3..100 m/s, attitude 1e-5..1 rad, accel bias
    /// 1e-6..1 m/s^2, gyro bias 1e-7..0.1 rad/s, wind 1e-3..10 m/s, as standard deviations).
    pub fn covariance(&self) -> &Covariance {
        &self.p
    }

    /// The position's standard deviation along its worst direction, m: the square root of the
    /// largest eigenvalue of the position covariance (what a distance to an obstacle, measured
    /// along one direction, can be off by at 1 sigma; the norm of the per-axis sigmas
    /// overstates it by up to sqrt(3)).
    pub fn worst_position_sigma_m(&self) -> f64 {
        let block = self.p.fixed_view::<3, 3>(POS, POS).into_owned();
        let block = (block + block.transpose()) * 0.5;
        block
            .symmetric_eigenvalues()
            .iter()
            .fold(0.0f64, |m, &l| m.max(l))
            .sqrt()
    }

    /// Standard deviations of the error state.
    pub fn sigmas(&self) -> ErrorSigmas {
        let s = |i: usize| {
            Vector3::new(
                self.p[(i, i)].sqrt(),
                self.p[(i + 1, i + 1)].sqrt(),
                self.p[(i + 2, i + 2)].sqrt(),
            )
        };
        ErrorSigmas {
            pos_ned_m: s(POS),
            vel_ned_mps: s(VEL),
            attitude_rad: s(ATT),
            accel_bias_frd_mps2: s(ACCEL_BIAS),
            gyro_bias_frd_radps: s(GYRO_BIAS),
        }
    }

    /// Standard deviation of the wind estimate, north and east, m/s.
    pub fn wind_sigma_ne_mps(&self) -> Vector2<f64> {
        Vector2::new(
            self.p[(WIND, WIND)].sqrt(),
            self.p[(WIND + 1, WIND + 1)].sqrt(),
        )
    }

    /// Filter time (sum of all steps), s.
    pub fn elapsed_s(&self) -> f64 {
        self.elapsed_s
    }

    /// IMU propagation over `dt_s` with the specific force `accel_frd_mps2` and rate
    /// `gyro_frd_radps` (both averaged over the step, bias not removed).
    pub fn predict(
        &mut self,
        accel_frd_mps2: &Vector3<f64>,
        gyro_frd_radps: &Vector3<f64>,
        dt_s: f64,
    ) -> Result<(), EskfError> {
        if !(dt_s.is_finite() && dt_s > 0.0 && dt_s <= MAX_PREDICT_DT_S) {
            return Err(EskfError::BadTimeStep(dt_s));
        }
        if !all_finite(accel_frd_mps2) || !all_finite(gyro_frd_radps) {
            return Err(EskfError::NonFiniteImu);
        }
        let dt = dt_s;
        let a = accel_frd_mps2 - self.x.accel_bias_frd_mps2;
        let w = gyro_frd_radps - self.x.gyro_bias_frd_radps;
        let r0 = *self.x.attitude.to_rotation_matrix().matrix();
        let dq = UnitQuaternion::from_scaled_axis(w * dt);
        let q_mid = self.x.attitude * UnitQuaternion::from_scaled_axis(w * (0.5 * dt));
        let acc_ned = q_mid * a + gravity_ned();
        self.x.pos_ned_m += self.x.vel_ned_mps * dt + acc_ned * (0.5 * dt * dt);
        self.x.vel_ned_mps += acc_ned * dt;
        self.x.attitude = UnitQuaternion::new_normalize((self.x.attitude * dq).into_inner());
        self.gyro_rotation = UnitQuaternion::new_normalize((self.gyro_rotation * dq).into_inner());

        let dv_dtheta = -(r0 * skew(&a)) * dt;
        let dv_dab = -r0 * dt;
        let dtheta_dtheta = dq.to_rotation_matrix().matrix().transpose();
        propagate_covariance(&mut self.p, dt, &dv_dtheta, &dv_dab, &dtheta_dtheta);

        let p = &self.params;
        let k = self.imu_noise_scale() * dt;
        let q_diag = [
            (VEL, p.accel_noise_mps2_per_rthz.powi(2) * k),
            (ATT, p.gyro_noise_radps_per_rthz.powi(2) * k),
            (
                ACCEL_BIAS,
                p.accel_bias_random_walk_mps3_per_rthz.powi(2) * k,
            ),
            (
                GYRO_BIAS,
                p.gyro_bias_random_walk_radps2_per_rthz.powi(2) * k,
            ),
        ];
        for (i, q) in q_diag {
            for k in i..i + 3 {
                self.p[(k, k)] += q;
            }
        }
        let q_stand_in = self.stand_in_noise_mps2_per_rthz.powi(2) * dt;
        for k in VEL..VEL + 3 {
            self.p[(k, k)] += q_stand_in;
        }
        let q_wind = p.wind_random_walk_mps2_per_rthz.powi(2) * dt;
        self.p[(WIND, WIND)] += q_wind;
        self.p[(WIND + 1, WIND + 1)] += q_wind;
        // propagate_covariance keeps P exactly symmetric.
        self.bound_variances();
        self.elapsed_s += dt;
        self.record();
        Ok(())
    }

    /// Bridges an IMU gap of `gap_s` without integrating the IMU: the position moves at the
    /// current velocity for at most `max_motion_s`, and the covariance grows as if the vehicle
    /// had accelerated with `accel_sigma_mps2` and rotated with `rate_sigma_radps` (1 sigma,
    /// unknown) for the whole gap.
    pub fn coast(
        &mut self,
        gap_s: f64,
        max_motion_s: f64,
        accel_sigma_mps2: f64,
        rate_sigma_radps: f64,
    ) -> Result<(), EskfError> {
        if !(gap_s.is_finite() && gap_s > 0.0) {
            return Err(EskfError::BadTimeStep(gap_s));
        }
        let motion_s = gap_s.min(max_motion_s.max(0.0));
        self.x.pos_ned_m += self.x.vel_ned_mps * motion_s;
        // dp' = dp + t dv: P_pp += t (P_vp + P_pv) + t^2 P_vv, P_pv += t P_vv (and rows).
        let t = motion_s;
        let pv_rows = self.p.fixed_rows::<3>(VEL).into_owned();
        let mut new_rows = self.p.fixed_rows::<3>(POS).into_owned();
        new_rows += pv_rows * t;
        self.p.fixed_rows_mut::<3>(POS).copy_from(&new_rows);
        let pv_cols = self.p.fixed_columns::<3>(VEL).into_owned();
        let mut new_cols = self.p.fixed_columns::<3>(POS).into_owned();
        new_cols += pv_cols * t;
        self.p.fixed_columns_mut::<3>(POS).copy_from(&new_cols);
        let vel_var = (accel_sigma_mps2 * gap_s).powi(2);
        let att_var = (rate_sigma_radps * gap_s).powi(2);
        for k in 0..3 {
            self.p[(POS + k, POS + k)] += 0.25 * vel_var * motion_s * motion_s;
            self.p[(VEL + k, VEL + k)] += vel_var;
            self.p[(ATT + k, ATT + k)] += att_var;
        }
        self.condition_covariance();
        self.elapsed_s += gap_s;
        self.record();
        Ok(())
    }

    /// Gates and fuses `N` scalar observations of the current error state (see the module
    /// docs), then injects the correction and resets the error.
    pub(crate) fn fuse_scalars<const N: usize>(
        &mut self,
        obs: &[ScalarObservation; N],
        gate_sigma: f64,
    ) -> Result<FusionReport<N>, FusionError> {
        let mut innovation = SVector::<f64, N>::zeros();
        let mut variance = SVector::<f64, N>::zeros();
        let mut test_ratio: f64 = 0.0;
        // u_n = P h_n on the prior P, for the gate and as the start of the sequential update.
        let mut u = [ErrorVector::zeros(); N];
        for (i, o) in obs.iter().enumerate() {
            if !o.innovation.is_finite() || !o.h.is_finite() {
                return Err(FusionError::NonFinite);
            }
            if !(o.noise_var.is_finite() && o.noise_var > 0.0) {
                return Err(FusionError::BadNoise(o.noise_var));
            }
            u[i] = o.h.times(&self.p);
            let s = o.h.dot(&u[i]) + o.noise_var;
            if !(s.is_finite() && s > 0.0) {
                return Err(FusionError::BadInnovationVariance(s));
            }
            innovation[i] = o.innovation;
            variance[i] = s;
            test_ratio =
                test_ratio.max(o.innovation * o.innovation / (gate_sigma * gate_sigma * s));
        }
        let report = FusionReport {
            innovation,
            innovation_variance: variance,
            test_ratio,
            accepted: test_ratio <= 1.0,
        };
        if !report.accepted {
            return Ok(report);
        }
        // Sequential scalar updates, each against the covariance the previous ones left,
        // expressed on the prior: P_n = P_{n-1} - u_n u_n^T / s_n, so
        // u_n = P_{n-1} h_n = P h_n - sum_{m<n} u_m (u_m . h_n) / s_m.
        let mut inv_s = [0.0; N];
        let mut dx = ErrorVector::zeros();
        for n in 0..N {
            let h = &obs[n].h;
            for m in 0..n {
                let c = h.dot(&u[m]) * inv_s[m];
                let um = u[m];
                u[n].axpy(-c, &um, 1.0);
            }
            let s = h.dot(&u[n]) + obs[n].noise_var;
            if !(s.is_finite() && s > 0.0) {
                return Err(FusionError::BadInnovationVariance(s));
            }
            inv_s[n] = 1.0 / s;
            dx.axpy((obs[n].innovation - h.dot(&dx)) * inv_s[n], &u[n], 1.0);
        }
        if !all_finite(&dx) {
            return Err(FusionError::NumericalFailure);
        }
        // Every variance must stay positive (it does in exact arithmetic: u_i^2 <= P_ii s);
        // otherwise (or if a u is not finite) the update is refused, as PX4's EKF2 refuses an
        // unhealthy one.
        let healthy = (0..ERROR_DIM).all(|i| {
            let drop: f64 = u.iter().zip(&inv_s).map(|(u, w)| u[i] * u[i] * w).sum();
            drop < self.p[(i, i)]
        });
        if !healthy {
            return Err(FusionError::NumericalFailure);
        }
        let Some(x) = self.injected(&dx) else {
            return Err(FusionError::NumericalFailure);
        };
        // P -= sum_n u_n u_n^T / s_n, on the upper triangle (the reset below works on it too,
        // and then mirrors it: P stays exactly symmetric).
        let un: [[f64; ERROR_DIM]; N] = std::array::from_fn(|n| u[n].into());
        for (j, col) in self
            .p
            .as_mut_slice()
            .chunks_exact_mut(ERROR_DIM)
            .enumerate()
        {
            let uw: [f64; N] = std::array::from_fn(|n| un[n][j] * inv_s[n]);
            for (i, c) in col[..=j].iter_mut().enumerate() {
                let mut d = 0.0;
                for n in 0..N {
                    d += un[n][i] * uw[n];
                }
                *c -= d;
            }
        }
        self.commit_injection(x, &dx);
        Ok(report)
    }

    /// The nominal state `x ⊕ dx` (Sola sec. 6.2), if finite.
    fn injected(&self, dx: &ErrorVector) -> Option<NominalState> {
        let x = &self.x;
        let next = NominalState {
            pos_ned_m: x.pos_ned_m + dx.fixed_rows::<3>(POS),
            vel_ned_mps: x.vel_ned_mps + dx.fixed_rows::<3>(VEL),
            attitude: UnitQuaternion::new_normalize(
                (x.attitude
                    * UnitQuaternion::from_scaled_axis(dx.fixed_rows::<3>(ATT).into_owned()))
                .into_inner(),
            ),
            accel_bias_frd_mps2: x.accel_bias_frd_mps2 + dx.fixed_rows::<3>(ACCEL_BIAS),
            gyro_bias_frd_radps: x.gyro_bias_frd_radps + dx.fixed_rows::<3>(GYRO_BIAS),
            wind_ne_mps: x.wind_ne_mps + dx.fixed_rows::<2>(WIND),
        };
        next.is_finite().then_some(next)
    }

    /// Error injection `x = x ⊕ dx` and the ESKF reset `P = G P G^T` (Sola sec. 6.2-6.3).
    #[cfg(test)]
    fn inject_and_reset(&mut self, dx: &ErrorVector) {
        if let Some(x) = self.injected(dx) {
            self.commit_injection(x, dx);
        }
    }

    /// Takes the injected state `x` (from [`Self::injected`] with `dx`) and resets the error:
    /// `G = diag(I, I, I - [dtheta/2]x, I, I, I)`, so only the attitude rows and columns of `P`
    /// change, `P_aj = G P_aj` and `P_aa = G P_aa G^T`. Reads and writes the upper triangle of
    /// `P` only (the fusion's update leaves the lower one stale), then mirrors it.
    fn commit_injection(&mut self, x: NominalState, dx: &ErrorVector) {
        const D: usize = ERROR_DIM;
        self.corr_pos_m += x.pos_ned_m - self.x.pos_ned_m;
        self.corr_vel_mps += x.vel_ned_mps - self.x.vel_ned_mps;
        self.x = x;
        let g = Matrix3::identity() - skew(&(dx.fixed_rows::<3>(ATT) * 0.5));
        let ps = self.p.as_mut_slice();
        // Above the attitude block: rows 0..ATT of the attitude columns, times G^T.
        let old: [[f64; ATT]; 3] =
            std::array::from_fn(|m| std::array::from_fn(|i| ps[(ATT + m) * D + i]));
        for k in 0..3 {
            let (g0, g1, g2) = (g[(k, 0)], g[(k, 1)], g[(k, 2)]);
            for (i, c) in ps[(ATT + k) * D..(ATT + k) * D + ATT]
                .iter_mut()
                .enumerate()
            {
                *c = g0 * old[0][i] + g1 * old[1][i] + g2 * old[2][i];
            }
        }
        // Right of it: the attitude rows of every later column, G times them.
        for col in ps.chunks_exact_mut(D).skip(ATT + 3) {
            let a = Vector3::new(col[ATT], col[ATT + 1], col[ATT + 2]);
            let b = g * a;
            col[ATT..ATT + 3].copy_from_slice(b.as_slice());
        }
        // The block itself (its upper triangle read as the symmetric block).
        let blk = Matrix3::from_fn(|r, c| {
            let (r, c) = (r.min(c), r.max(c));
            ps[(ATT + c) * D + ATT + r]
        });
        let b = g * blk * g.transpose();
        for c in 0..3 {
            for r in 0..=c {
                ps[(ATT + c) * D + ATT + r] = 0.5 * (b[(r, c)] + b[(c, r)]);
            }
        }
        mirror_upper(&mut self.p);
        self.bound_variances();
    }

    /// Sets the position (`VEL = false`: position; `true`: velocity) to `value` as it was
    /// `age_s` ago (the current value moves by the same amount), with variance `sigma^2` and no
    /// correlation to the rest.
    pub(crate) fn reset_pos_or_vel<const VELOCITY: bool>(
        &mut self,
        value: &Vector3<f64>,
        sigma: &Vector3<f64>,
        age_s: f64,
    ) -> Result<(), FusionError> {
        let (then_pos, then_vel) = self.delayed_pos_vel(age_s)?;
        let jump = value - if VELOCITY { then_vel } else { then_pos };
        if !all_finite(&jump) || !all_finite(sigma) {
            return Err(FusionError::NonFinite);
        }
        let idx = if VELOCITY {
            self.x.vel_ned_mps += jump;
            self.corr_vel_mps += jump;
            VEL
        } else {
            self.x.pos_ned_m += jump;
            self.corr_pos_m += jump;
            POS
        };
        self.p.fixed_rows_mut::<3>(idx).fill(0.0);
        self.p.fixed_columns_mut::<3>(idx).fill(0.0);
        for k in 0..3 {
            self.p[(idx + k, idx + k)] = sigma[k].powi(2);
        }
        self.condition_covariance();
        Ok(())
    }

    /// Stereo frames aid the filter from now on: an automatic `imu_noise_scale` becomes
    /// [`AUTO_VISION_IMU_NOISE_SCALE`].
    pub fn set_vision_aided(&mut self) {
        self.vision_aided = true;
    }

    /// The IMU process-noise scale in use (`imu_noise_scale`, or its automatic value).
    /// The accelerometer has failed and [`Eskf::predict`] is given a stand-in (the specific
    /// force of unaccelerated flight): the velocity's process noise grows by what the stand-in
    /// misses (`noise` m/s^2/sqrt(Hz); 0 when the accelerometer is back), so that the GPS and
    /// barometer carry the velocity.
    pub fn set_accel_stand_in(&mut self, noise_mps2_per_rthz: f64) {
        self.stand_in_noise_mps2_per_rthz = noise_mps2_per_rthz;
    }

    pub fn imu_noise_scale(&self) -> f64 {
        match self.params.imu_noise_scale {
            s if s > 0.0 => s,
            _ if self.vision_aided => AUTO_VISION_IMU_NOISE_SCALE,
            _ => 1.0,
        }
    }

    /// Gives the position (and velocity) back its uncertainty, `sigma_pos_m` and
    /// `sigma_vel_mps` per axis with no correlation to the rest, keeping the estimate: after
    /// an aiding source's measurements have been rejected for too long the filter, not the
    /// source, is likely wrong, and the next measurements may then pull it back (PX4 resets to
    /// the source; with features of known landmarks the filter re-converges on them instead).
    pub fn inflate_position(&mut self, sigma_pos_m: f64, sigma_vel_mps: f64) {
        for (idx, sigma) in [(POS, sigma_pos_m), (VEL, sigma_vel_mps)] {
            self.p.fixed_rows_mut::<3>(idx).fill(0.0);
            self.p.fixed_columns_mut::<3>(idx).fill(0.0);
            for k in 0..3 {
                self.p[(idx + k, idx + k)] = sigma * sigma;
            }
        }
        self.condition_covariance();
    }

    /// Reopens the states that drive the velocity and heading (the attitude, `att_sigma_rad`
    /// per axis, and the IMU biases) to at least these 1-sigma uncertainties, keeping the
    /// estimate and its correlations (adding to the diagonal keeps P positive definite): after
    /// a long rejection the filter, not the sensor, is likely wrong, and its own confidence in
    /// an attitude or a bias that a step in the IMU has made wrong would otherwise keep it so
    /// (the bias random walks cannot follow a step).
    pub fn reopen_imu_errors(
        &mut self,
        att_sigma_rad: &Vector3<f64>,
        gyro_bias_sigma_radps: f64,
        accel_bias_sigma_mps2: f64,
    ) {
        for k in 0..3 {
            for (i, sigma) in [
                (ATT + k, att_sigma_rad[k]),
                (GYRO_BIAS + k, gyro_bias_sigma_radps),
                (ACCEL_BIAS + k, accel_bias_sigma_mps2),
            ] {
                let want = sigma * sigma;
                if self.p[(i, i)] < want {
                    self.p[(i, i)] = want;
                }
            }
        }
        self.condition_covariance();
    }

    /// The nominal position and velocity `age_s` ago, corrected by everything injected since.
    pub(crate) fn delayed_pos_vel(
        &self,
        age_s: f64,
    ) -> Result<(Vector3<f64>, Vector3<f64>), FusionError> {
        if !age_s.is_finite() {
            return Err(FusionError::NonFinite);
        }
        let span_s = self.history.span_s();
        let Some(s) = self.history.at(self.elapsed_s - age_s.max(0.0)) else {
            return Err(FusionError::OutsideHistory { age_s, span_s });
        };
        Ok((
            s.pos_ned_m + (self.corr_pos_m - s.corr_pos_m),
            s.vel_ned_mps + (self.corr_vel_mps - s.corr_vel_mps),
        ))
    }

    fn record(&mut self) {
        self.history.push(history::Snapshot {
            t_s: self.elapsed_s,
            pos_ned_m: self.x.pos_ned_m,
            vel_ned_mps: self.x.vel_ned_mps,
            corr_pos_m: self.corr_pos_m,
            corr_vel_mps: self.corr_vel_mps,
            gyro_rotation: self.gyro_rotation,
        });
    }

    /// The attitude `age_s` ago (the current one turned back by the gyro rotation since, so
    /// every attitude correction injected since applies to it too), and the rotation `R(D)`
    /// that maps the current local attitude error to that one's: `dtheta(t - age) = R(D)
    /// dtheta(t)`, with `D` the gyro rotation from then to now (`q_then = q_now D^-1`, so
    /// `q_now Exp(dtheta) D^-1 = q_then Exp(R(D) dtheta)`).
    pub(crate) fn delayed_attitude(
        &self,
        age_s: f64,
    ) -> Result<(UnitQuaternion<f64>, Matrix3<f64>), FusionError> {
        if !age_s.is_finite() {
            return Err(FusionError::NonFinite);
        }
        let span_s = self.history.span_s();
        let Some(s) = self.history.at(self.elapsed_s - age_s.max(0.0)) else {
            return Err(FusionError::OutsideHistory { age_s, span_s });
        };
        let since = s.gyro_rotation.inverse() * self.gyro_rotation;
        Ok((
            self.x.attitude * since.inverse(),
            *since.to_rotation_matrix().matrix(),
        ))
    }

    /// Symmetrises `P` and bounds its diagonal: a variance below its block's minimum (or not
    /// finite) is set to the minimum with its correlations removed; one above the maximum is
    /// scaled down with its row and column, which keeps every correlation coefficient.
    fn condition_covariance(&mut self) {
        self.clear_non_finite();
        self.symmetrize();
        self.bound_variances();
    }

    fn symmetrize(&mut self) {
        let p = &mut self.p;
        for i in 0..ERROR_DIM {
            for j in (i + 1)..ERROR_DIM {
                let m = 0.5 * (p[(i, j)] + p[(j, i)]);
                p[(i, j)] = m;
                p[(j, i)] = m;
            }
        }
    }

    /// The per-block bounds on the diagonal (the hot paths: predict and fusions, which keep `P`
    /// finite and exactly symmetric themselves).
    fn bound_variances(&mut self) {
        let p = &mut self.p;
        // The usual case first: every variance within its block's bounds (NaN fails).
        let inside = |p: &Covariance| {
            VARIANCE_BOUNDS.iter().enumerate().all(|(b, &[lo, hi])| {
                (3 * b..(3 * b + 3).min(ERROR_DIM)).all(|i| {
                    let d = p[(i, i)];
                    d >= lo && d <= hi
                })
            })
        };
        if inside(p) {
            return;
        }
        for i in 0..ERROR_DIM {
            let [lo, hi] = VARIANCE_BOUNDS[i / 3];
            let d = p[(i, i)];
            if !(d.is_finite() && d >= lo) {
                p.row_mut(i).fill(0.0);
                p.column_mut(i).fill(0.0);
                p[(i, i)] = lo;
            } else if d > hi {
                let s = (hi / d).sqrt();
                p.row_mut(i).scale_mut(s);
                p.column_mut(i).scale_mut(s);
            }
        }
    }

    /// Off-diagonals that are not finite are zeroed (only after a numerical failure upstream).
    fn clear_non_finite(&mut self) {
        for v in self.p.iter_mut() {
            if !v.is_finite() {
                *v = 0.0;
            }
        }
    }
}

/// Copies the upper triangle of `P` onto the lower one.
fn mirror_upper(p: &mut Covariance) {
    const D: usize = ERROR_DIM;
    let ps = p.as_mut_slice();
    for j in 1..D {
        for i in 0..j {
            ps[i * D + j] = ps[j * D + i];
        }
    }
}

/// `P = Fx P Fx^T` for the ESKF transition, by columns. With 3x3 blocks (p, v, theta, a_b,
/// w_b; the wind's two states follow) `Fx = [[I, dt I, 0, 0, 0], [0, I, A, B, 0],
/// [0, 0, C, 0, -dt I], [0, 0, 0, I, 0], [0, 0, 0, 0, I]]` (and `I` for the wind), only the
/// p, v and theta columns of `X = P Fx^T` differ from `P`'s; `P' = Fx X` then differs from `X`
/// only in the p, v and theta rows, so the rows below of those nine columns are final (and,
/// mirrored, their columns to the right) and only the top-left 9x9 block needs the second
/// product; it is averaged with its transpose, which makes `P'` exactly symmetric. The bias and
/// wind blocks do not change. About 700 multiply-adds, on contiguous columns.
fn propagate_covariance(
    p: &mut Covariance,
    dt: f64,
    a: &Matrix3<f64>,
    b: &Matrix3<f64>,
    c: &Matrix3<f64>,
) {
    // X = P Fx^T, its p, v and theta columns: X_p = P_p + dt P_v, X_v = P_v + P_theta A^T +
    // P_ab B^T, X_theta = P_theta C^T - dt P_wb (column k of P_blk M^T is sum_m M[k, m] P_blk,m).
    let mut x = SMatrix::<f64, ERROR_DIM, 9>::zeros();
    for k in 0..3 {
        let mut xp = x.column_mut(POS + k);
        xp.copy_from(&p.column(POS + k));
        xp.axpy(dt, &p.column(VEL + k), 1.0);
        let mut xv = x.column_mut(VEL + k);
        xv.copy_from(&p.column(VEL + k));
        for m in 0..3 {
            xv.axpy(a[(k, m)], &p.column(ATT + m), 1.0);
            xv.axpy(b[(k, m)], &p.column(ACCEL_BIAS + m), 1.0);
        }
        let mut xt = x.column_mut(ATT + k);
        xt.copy_from(&p.column(GYRO_BIAS + k));
        xt.scale_mut(-dt);
        for m in 0..3 {
            xt.axpy(c[(k, m)], &p.column(ATT + m), 1.0);
        }
    }
    // P' = Fx X, rows p, v, theta of the nine columns.
    let mut top = SMatrix::<f64, 9, 9>::zeros();
    for j in 0..9 {
        let xj = x.column(j);
        for k in 0..3 {
            let mut v = xj[VEL + k];
            let mut t = -dt * xj[GYRO_BIAS + k];
            for m in 0..3 {
                v += a[(k, m)] * xj[ATT + m] + b[(k, m)] * xj[ACCEL_BIAS + m];
                t += c[(k, m)] * xj[ATT + m];
            }
            top[(POS + k, j)] = xj[POS + k] + dt * xj[VEL + k];
            top[(VEL + k, j)] = v;
            top[(ATT + k, j)] = t;
        }
    }
    for j in 0..9 {
        for i in 0..9 {
            p[(i, j)] = 0.5 * (top[(i, j)] + top[(j, i)]);
        }
        for i in 9..ERROR_DIM {
            let v = x[(i, j)];
            p[(i, j)] = v;
            p[(j, i)] = v;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn level_filter() -> Eskf {
        Eskf::new(
            EskfParams::default(),
            NominalState::at_rest(Vector3::zeros(), UnitQuaternion::identity()),
            &TEST_SIGMAS,
        )
    }

    fn rest_accel() -> Vector3<f64> {
        Vector3::new(0.0, 0.0, -GRAVITY_MPS2)
    }

    /// The worst-direction position sigma is the largest axis sigma for an uncorrelated
    /// covariance (not their norm), and follows a correlation off the axes.
    #[test]
    fn the_worst_position_sigma_is_the_largest_eigenvalues_root() {
        let sigmas = InitialSigmas {
            pos_ned_m: Vector3::new(0.3, 0.4, 0.1),
            ..TEST_SIGMAS
        };
        let x = NominalState::at_rest(Vector3::zeros(), UnitQuaternion::identity());
        let mut f = Eskf::new(EskfParams::default(), x, &sigmas);
        assert!((f.worst_position_sigma_m() - 0.4).abs() < 1e-12);
        assert!(f.sigmas().pos_ned_m.norm() > 0.5);
        // North and east errors fully correlated (0.3 and 0.4 m): one 0.5 m direction.
        f.p[(POS, POS + 1)] = 0.12;
        f.p[(POS + 1, POS)] = 0.12;
        assert!((f.worst_position_sigma_m() - 0.5).abs() < 1e-9);
    }

    #[test]
    fn a_resting_filter_stays_at_rest_with_noise_free_inputs() {
        let mut f = level_filter();
        for _ in 0..2500 {
            f.predict(&rest_accel(), &Vector3::zeros(), 0.004).unwrap();
        }
        let x = f.nominal();
        assert!(x.pos_ned_m.norm() < 1e-9, "{}", x.pos_ned_m);
        assert!(x.vel_ned_mps.norm() < 1e-9);
        assert!(x.attitude.angle() < 1e-12);
        assert!((f.elapsed_s() - 10.0).abs() < 1e-9);
    }

    #[test]
    fn uncertainty_grows_without_aiding() {
        let mut f = level_filter();
        let before = f.sigmas();
        for _ in 0..250 {
            f.predict(&rest_accel(), &Vector3::zeros(), 0.004).unwrap();
        }
        let after = f.sigmas();
        assert!(after.pos_ned_m.x > before.pos_ned_m.x);
        assert!(after.vel_ned_mps.x > before.vel_ned_mps.x);
        assert!(after.attitude_rad.z > before.attitude_rad.z);
    }

    /// `x ⊕ dx`.
    fn plus(x: &NominalState, dx: &ErrorVector) -> NominalState {
        NominalState {
            pos_ned_m: x.pos_ned_m + dx.fixed_rows::<3>(POS),
            vel_ned_mps: x.vel_ned_mps + dx.fixed_rows::<3>(VEL),
            attitude: x.attitude
                * UnitQuaternion::from_scaled_axis(dx.fixed_rows::<3>(ATT).into_owned()),
            accel_bias_frd_mps2: x.accel_bias_frd_mps2 + dx.fixed_rows::<3>(ACCEL_BIAS),
            gyro_bias_frd_radps: x.gyro_bias_frd_radps + dx.fixed_rows::<3>(GYRO_BIAS),
            wind_ne_mps: x.wind_ne_mps + dx.fixed_rows::<2>(WIND),
        }
    }

    /// `x_t ⊖ x`.
    fn minus(xt: &NominalState, x: &NominalState) -> ErrorVector {
        let mut d = ErrorVector::zeros();
        d.fixed_rows_mut::<3>(POS)
            .copy_from(&(xt.pos_ned_m - x.pos_ned_m));
        d.fixed_rows_mut::<3>(VEL)
            .copy_from(&(xt.vel_ned_mps - x.vel_ned_mps));
        d.fixed_rows_mut::<3>(ATT)
            .copy_from(&(x.attitude.inverse() * xt.attitude).scaled_axis());
        d.fixed_rows_mut::<3>(ACCEL_BIAS)
            .copy_from(&(xt.accel_bias_frd_mps2 - x.accel_bias_frd_mps2));
        d.fixed_rows_mut::<3>(GYRO_BIAS)
            .copy_from(&(xt.gyro_bias_frd_radps - x.gyro_bias_frd_radps));
        d.fixed_rows_mut::<2>(WIND)
            .copy_from(&(xt.wind_ne_mps - x.wind_ne_mps));
        d
    }

    fn dense_fx(
        x: &NominalState,
        accel: &Vector3<f64>,
        gyro: &Vector3<f64>,
        dt: f64,
    ) -> Covariance {
        let a = accel - x.accel_bias_frd_mps2;
        let w = gyro - x.gyro_bias_frd_radps;
        let r = *x.attitude.to_rotation_matrix().matrix();
        let mut f = Covariance::identity();
        f.fixed_view_mut::<3, 3>(POS, VEL)
            .copy_from(&(Matrix3::identity() * dt));
        f.fixed_view_mut::<3, 3>(VEL, ATT)
            .copy_from(&(-(r * skew(&a)) * dt));
        f.fixed_view_mut::<3, 3>(VEL, ACCEL_BIAS)
            .copy_from(&(-r * dt));
        f.fixed_view_mut::<3, 3>(ATT, ATT).copy_from(
            &UnitQuaternion::from_scaled_axis(w * dt)
                .to_rotation_matrix()
                .matrix()
                .transpose(),
        );
        f.fixed_view_mut::<3, 3>(ATT, GYRO_BIAS)
            .copy_from(&(-Matrix3::identity() * dt));
        f
    }

    fn tilted_state() -> NominalState {
        NominalState {
            pos_ned_m: Vector3::new(1.0, -2.0, -3.0),
            vel_ned_mps: Vector3::new(2.0, 1.0, -0.5),
            attitude: UnitQuaternion::from_euler_angles(0.2, -0.3, 1.1),
            accel_bias_frd_mps2: Vector3::new(0.05, -0.02, 0.1),
            gyro_bias_frd_radps: Vector3::new(0.01, -0.02, 0.005),
            wind_ne_mps: Vector2::new(1.5, -0.5),
        }
    }

    /// Propagating a perturbed state and differencing agrees with `Fx dx` to first order.
    #[test]
    fn error_transition_matches_finite_differences() {
        let x0 = tilted_state();
        let accel = Vector3::new(1.5, -0.7, -10.5);
        let gyro = Vector3::new(0.8, -0.4, 0.6);
        let dt = 0.004;
        let fx = dense_fx(&x0, &accel, &gyro, dt);
        let step = |x: &NominalState| {
            let mut f = Eskf::new(
                EskfParams::default(),
                *x,
                &InitialSigmas {
                    pos_ned_m: Vector3::repeat(1.0),
                    vel_ned_mps: Vector3::repeat(1.0),
                    attitude_rad: Vector3::repeat(0.1),
                    accel_bias_mps2: 0.1,
                    gyro_bias_radps: 0.01,
                },
            );
            f.predict(&accel, &gyro, dt).unwrap();
            *f.nominal()
        };
        let x1 = step(&x0);
        let eps = 1e-6;
        for j in 0..ERROR_DIM {
            let mut dx = ErrorVector::zeros();
            dx[j] = eps;
            let x1p = step(&plus(&x0, &dx));
            let numeric = minus(&x1p, &x1) / eps;
            let analytic = fx.column(j);
            let err = (numeric - analytic).norm();
            // Sola's Fx drops the O(dt^2) terms of the position row (and of the mid-step
            // rotation), so agreement is to about g dt^2.
            assert!(err < 2e-4, "column {j}: {err}\n{numeric}\n{analytic}");
        }
    }

    #[test]
    fn blockwise_propagation_equals_the_dense_product() {
        let mut f = level_filter();
        f.x = tilted_state();
        // A full, correlated P.
        let mut p = Covariance::zeros();
        for i in 0..ERROR_DIM {
            for j in 0..ERROR_DIM {
                p[(i, j)] = ((i * 7 + j * 3) % 11) as f64 * 0.01;
            }
        }
        f.p = p * p.transpose() + Covariance::identity() * 0.1;
        let p0 = f.p;
        let x0 = f.x;
        let accel = Vector3::new(1.5, -0.7, -10.5);
        let gyro = Vector3::new(0.8, -0.4, 0.6);
        let dt = 0.004;
        f.predict(&accel, &gyro, dt).unwrap();
        let fx = dense_fx(&x0, &accel, &gyro, dt);
        let mut expect = fx * p0 * fx.transpose();
        let prm = EskfParams::default();
        // The IMU's four noise variances are scaled by EKF2_IMU_QSCALE (1 without vision).
        let q = f.imu_noise_scale() * dt;
        for k in 0..3 {
            expect[(VEL + k, VEL + k)] += prm.accel_noise_mps2_per_rthz.powi(2) * q;
            expect[(ATT + k, ATT + k)] += prm.gyro_noise_radps_per_rthz.powi(2) * q;
            expect[(ACCEL_BIAS + k, ACCEL_BIAS + k)] +=
                prm.accel_bias_random_walk_mps3_per_rthz.powi(2) * q;
            expect[(GYRO_BIAS + k, GYRO_BIAS + k)] +=
                prm.gyro_bias_random_walk_radps2_per_rthz.powi(2) * q;
        }
        for k in 0..2 {
            expect[(WIND + k, WIND + k)] += prm.wind_random_walk_mps2_per_rthz.powi(2) * dt;
        }
        // The gyro-bias block of this synthetic P exceeds its bound and is scaled (with its
        // rows and columns); compare the rest.
        let d = f.p - expect;
        let diff = d.fixed_view::<12, 12>(0, 0).norm()
            + d.fixed_view::<2, 12>(WIND, 0).norm()
            + d.fixed_view::<2, 2>(WIND, WIND).norm();
        assert!(diff < 1e-12, "{diff}");
    }

    /// Levelling a biased accelerometer and taking the heading through the resulting tilt
    /// leaves exactly the attitude error the coupling predicts from the bias (to first order).
    #[test]
    fn alignment_coupling_predicts_the_attitude_error_of_a_biased_levelling() {
        let field = Vector3::new(0.203, 0.0, 0.442);
        let truth = UnitQuaternion::from_euler_angles(0.1, -0.05, 0.7);
        let bias = Vector3::new(0.05, -0.08, 0.02);
        // What the front-end's alignment computes from the mean specific force and field.
        let f = truth.inverse_transform_vector(&-gravity_ned()) + bias;
        let m_b = truth.inverse_transform_vector(&field);
        let roll = (-f.y).atan2(-f.z);
        let pitch = f.x.atan2(f.y.hypot(f.z));
        let yaw = mag::heading_from_mag(&m_b, roll, pitch, 0.0);
        let aligned = UnitQuaternion::from_euler_angles(roll, pitch, yaw);
        let sigma_b = 0.1;
        let mut eskf = Eskf::new(
            EskfParams::default(),
            NominalState::at_rest(Vector3::zeros(), aligned),
            &InitialSigmas {
                pos_ned_m: Vector3::repeat(1.0),
                vel_ned_mps: Vector3::repeat(0.5),
                attitude_rad: Vector3::repeat(0.005),
                accel_bias_mps2: sigma_b,
                gyro_bias_radps: 0.01,
            },
        );
        eskf.couple_alignment_to_accel_bias(&m_b);
        let p = eskf.covariance();
        let g = p.fixed_view::<3, 3>(ATT, ACCEL_BIAS) / (sigma_b * sigma_b);
        let actual = (aligned.inverse() * truth).scaled_axis();
        let predicted = g * bias;
        assert!(
            (actual - predicted).norm() < 0.02 * actual.norm(),
            "{actual} vs {predicted}"
        );
        // The attitude block grew by exactly the bias's share.
        let expect_tt =
            g * g.transpose() * sigma_b * sigma_b + Matrix3::from_diagonal_element(0.005 * 0.005);
        assert!((p.fixed_view::<3, 3>(ATT, ATT) - expect_tt).norm() < 1e-15);
        assert!((p - p.transpose()).norm() < 1e-18 && p.cholesky().is_some());
    }

    fn position_obs(axis: usize, innovation: f64, r: f64) -> ScalarObservation {
        let mut h = ErrorVector::zeros();
        h[POS + axis] = 1.0;
        ScalarObservation {
            h: SparseRow::from_dense(&h),
            innovation,
            noise_var: r,
        }
    }

    #[test]
    fn a_fusion_reduces_the_covariance_and_moves_the_state_towards_the_measurement() {
        let mut f = level_filter();
        for _ in 0..100 {
            f.predict(&rest_accel(), &Vector3::zeros(), 0.004).unwrap();
        }
        let before = *f.covariance();
        let r = f.fuse_scalars(&[position_obs(0, 1.0, 0.25)], 5.0).unwrap();
        assert!(r.accepted && r.test_ratio < 1.0);
        assert!((r.innovation_variance[0] - (before[(0, 0)] + 0.25)).abs() < 1e-12);
        let after = f.covariance();
        assert!(after[(0, 0)] < before[(0, 0)]);
        // No position or velocity variance grows (the reset may rotate the attitude block's
        // axes a little, so its diagonal can shift); the trace drops.
        for i in 0..ATT {
            assert!(
                after[(i, i)] <= before[(i, i)] * (1.0 + 1e-12),
                "{i}: {} -> {}",
                before[(i, i)],
                after[(i, i)]
            );
        }
        assert!(after.trace() < before.trace());
        let expect_gain = before[(0, 0)] / (before[(0, 0)] + 0.25);
        assert!((f.nominal().pos_ned_m.x - expect_gain).abs() < 1e-9);
        // Symmetric and positive definite.
        assert!((after - after.transpose()).norm() < 1e-15);
        assert!(after.cholesky().is_some());
    }

    /// A synthetic, correlated covariance within every block's bounds.
    fn correlated_covariance() -> Covariance {
        let mut p = Covariance::zeros();
        for i in 0..ERROR_DIM {
            for j in 0..ERROR_DIM {
                p[(i, j)] = ((i * 5 + j * 2) % 7) as f64 * 0.02;
            }
        }
        (p * p.transpose() + Covariance::identity() * 0.05) * 0.03
    }

    /// The Joseph form, by its definition.
    fn joseph(p: &Covariance, h: &ErrorVector, r: f64) -> Covariance {
        let s = h.dot(&(p * h)) + r;
        let k = p * h / s;
        let a = Covariance::identity() - k * h.transpose();
        a * p * a.transpose() + k * k.transpose() * r
    }

    fn filter_with_covariance(p: Covariance) -> Eskf {
        let mut f = level_filter();
        f.p = p;
        f
    }

    /// The covariance update (`P - u u^T / s` per scalar, applied once for all of them) equals
    /// the Joseph form of each scalar in turn, and therefore the batch update.
    #[test]
    fn the_update_equals_the_joseph_form_and_the_batch_update() {
        let p0 = correlated_covariance();
        let mut h = [ErrorVector::zeros(); 3];
        h[0][POS] = 1.0;
        h[0][VEL] = -0.05;
        h[1][POS + 1] = 1.0;
        h[1][VEL + 1] = -0.05;
        h[2][ATT] = 0.3;
        h[2][ATT + 2] = -0.8;
        h[2][ACCEL_BIAS] = 1.0;
        let r = [0.25, 0.09, 0.01];
        // Zero innovations: no correction, so the reset is the identity and P is the update's.
        let obs: [ScalarObservation; 3] = std::array::from_fn(|n| ScalarObservation {
            h: SparseRow::from_dense(&h[n]),
            innovation: 0.0,
            noise_var: r[n],
        });
        let mut f = filter_with_covariance(p0);
        assert!(f.fuse_scalars(&obs, 5.0).unwrap().accepted);
        let mut sequential = p0;
        for n in 0..3 {
            sequential = joseph(&sequential, &h[n], r[n]);
        }
        let hm = SMatrix::<f64, 3, ERROR_DIM>::from_rows(&[
            h[0].transpose(),
            h[1].transpose(),
            h[2].transpose(),
        ]);
        let s = hm * p0 * hm.transpose() + Matrix3::from_diagonal(&Vector3::from(r));
        let batch = p0 - p0 * hm.transpose() * s.try_inverse().unwrap() * hm * p0;
        assert!(
            (f.p - sequential).norm() < 1e-14,
            "{}",
            (f.p - sequential).norm()
        );
        assert!((f.p - batch).norm() < 1e-14, "{}", (f.p - batch).norm());
        assert_eq!(f.p, f.p.transpose(), "exactly symmetric");
    }

    #[test]
    fn an_outlier_is_gated_and_changes_nothing() {
        let mut f = level_filter();
        let x = *f.nominal();
        let p = *f.covariance();
        let r = f.fuse_scalars(&[position_obs(0, 50.0, 0.25)], 5.0).unwrap();
        assert!(!r.accepted);
        assert!(r.test_ratio > 1.0);
        assert_eq!(*f.nominal(), x);
        assert_eq!(*f.covariance(), p);
        assert_eq!(
            f.fuse_scalars(&[position_obs(0, f64::NAN, 0.25)], 5.0),
            Err(FusionError::NonFinite)
        );
        assert!(matches!(
            f.fuse_scalars(&[position_obs(0, 1.0, 0.0)], 5.0),
            Err(FusionError::BadNoise(_))
        ));
    }

    #[test]
    fn reset_rotates_the_attitude_covariance_with_the_correction() {
        let mut f = level_filter();
        let mut dx = ErrorVector::zeros();
        dx[ATT + 2] = 0.2;
        let p = f.p;
        f.inject_and_reset(&dx);
        let g = Matrix3::identity() - skew(&Vector3::new(0.0, 0.0, 0.1));
        let expect = g * p.fixed_view::<3, 3>(ATT, ATT) * g.transpose();
        assert!((f.p.fixed_view::<3, 3>(ATT, ATT) - expect).norm() < 1e-15);
        assert!((f.nominal().attitude.euler_angles().2 - 0.2).abs() < 1e-12);
    }

    #[test]
    fn bad_predict_inputs_are_refused_without_touching_the_state() {
        let mut f = level_filter();
        let x = *f.nominal();
        assert_eq!(
            f.predict(&rest_accel(), &Vector3::zeros(), 0.5),
            Err(EskfError::BadTimeStep(0.5))
        );
        assert!(f.predict(&rest_accel(), &Vector3::zeros(), -1.0).is_err());
        assert!(f
            .predict(&rest_accel(), &Vector3::zeros(), f64::NAN)
            .is_err());
        assert_eq!(
            f.predict(&Vector3::new(f64::NAN, 0.0, 0.0), &Vector3::zeros(), 0.004),
            Err(EskfError::NonFiniteImu)
        );
        assert_eq!(*f.nominal(), x);
    }

    #[test]
    fn covariance_bounds_hold() {
        let mut f = level_filter();
        f.p[(0, 0)] = 1e9;
        f.p[(0, 3)] = 1e3;
        f.p[(3, 0)] = 1e3;
        f.p[(7, 7)] = -1.0;
        f.condition_covariance();
        assert!((f.p[(0, 0)] - 1e4).abs() < 1e-6);
        assert!(f.p[(0, 3)] < 1e3, "the row is scaled with the variance");
        assert_eq!(f.p[(7, 7)], VARIANCE_BOUNDS[2][0]);
    }

    #[test]
    fn coasting_moves_at_constant_velocity_and_inflates_the_covariance() {
        let mut f = level_filter();
        f.x.vel_ned_mps = Vector3::new(2.0, 0.0, 0.0);
        let before = f.sigmas();
        f.coast(0.5, 1.0, 3.0, 0.5).unwrap();
        assert!((f.nominal().pos_ned_m.x - 1.0).abs() < 1e-12);
        assert!(f.sigmas().vel_ned_mps.x > before.vel_ned_mps.x);
        assert!(f.sigmas().pos_ned_m.x > before.pos_ned_m.x);
        assert!((f.elapsed_s() - 0.5).abs() < 1e-12);
        // Capped motion for a very long gap.
        f.coast(100.0, 1.0, 3.0, 0.5).unwrap();
        assert!((f.nominal().pos_ned_m.x - 3.0).abs() < 1e-12);
        assert!(f.covariance().cholesky().is_some());
    }

    #[test]
    fn default_params_validate() {
        assert!(EskfParams::default().validate().is_ok());
        let p = EskfParams {
            gps_pos_gate_sigma: 0.0,
            ..EskfParams::default()
        };
        assert_eq!(p.validate().unwrap_err().0, "eskf.gps_pos_gate_sigma");
        let p: EskfParams = serde_json::from_str(r#"{"baro_noise_m": 0.5}"#).unwrap();
        assert_eq!(p.baro_noise_m, 0.5);
        assert!(serde_json::from_str::<EskfParams>(r#"{"bogus": 1}"#).is_err());
    }

    /// A measurement row with `entries` (index, value) pairs.
    fn row(entries: &[(usize, f64)]) -> ErrorVector {
        let mut h = ErrorVector::zeros();
        for &(j, v) in entries {
            h[j] = v;
        }
        h
    }

    fn random_covariance(l: &[f64]) -> Covariance {
        let l = Covariance::from_column_slice(l);
        // Every variance within its block's bounds (up to 17 * 5e-4 + 1e-4 < 1e-2).
        l * l.transpose() * 5e-4 + Covariance::identity() * 1e-4
    }

    fn entries_strategy() -> impl Strategy<Value = Vec<(usize, f64)>> {
        prop::collection::vec((0..ERROR_DIM, -2.0f64..2.0), 1..5)
    }

    proptest! {
        /// The symmetric update equals the Joseph form of each scalar in turn, and leaves `P`
        /// exactly symmetric and positive definite, for any correlated `P`, measurement rows
        /// and noises.
        #[test]
        fn fusion_equals_the_joseph_form_and_keeps_p_symmetric_positive_definite(
            l in prop::collection::vec(-1.0f64..1.0, ERROR_DIM * ERROR_DIM),
            rows in prop::array::uniform3(entries_strategy()),
            r in prop::array::uniform3(1e-4f64..1.0),
        ) {
            let p0 = random_covariance(&l);
            let h: [ErrorVector; 3] = std::array::from_fn(|n| row(&rows[n]));
            let obs: [ScalarObservation; 3] = std::array::from_fn(|n| ScalarObservation {
                h: SparseRow::from_dense(&h[n]),
                innovation: 0.0,
                noise_var: r[n],
            });
            let mut f = filter_with_covariance(p0);
            let rep = f.fuse_scalars(&obs, 5.0).unwrap();
            prop_assert!(rep.accepted);
            let mut joseph_p = p0;
            for n in 0..3 {
                joseph_p = joseph(&joseph_p, &h[n], r[n]);
            }
            prop_assert!((f.p - joseph_p).norm() <= 1e-12 * p0.norm(), "{}", (f.p - joseph_p).norm());
            prop_assert_eq!(f.p, f.p.transpose());
            prop_assert!(f.p.cholesky().is_some());
        }

        /// With innovations (so the correction is injected and the attitude rows reset), through
        /// many fusions and predicts: `P` stays exactly symmetric and positive definite.
        #[test]
        fn fusions_and_predicts_keep_p_symmetric_positive_definite(
            l in prop::collection::vec(-1.0f64..1.0, ERROR_DIM * ERROR_DIM),
            steps in prop::collection::vec(
                (entries_strategy(), -1.0f64..1.0, 1e-4f64..1.0, prop::array::uniform3(-1.0f64..1.0)),
                1..40,
            ),
        ) {
            let mut f = filter_with_covariance(random_covariance(&l));
            for (entries, nu, r, w) in steps {
                let h = row(&entries);
                let s = h.dot(&(f.p * h)) + r;
                // An innovation inside the gate.
                let obs = [ScalarObservation {
                    h: SparseRow::from_dense(&h),
                    innovation: nu * s.sqrt(),
                    noise_var: r,
                }];
                let rep = f.fuse_scalars(&obs, 5.0).unwrap();
                prop_assert!(rep.accepted);
                f.predict(&(rest_accel() + Vector3::from(w)), &(Vector3::from(w) * 0.5), 0.004)
                    .unwrap();
                prop_assert_eq!(f.p, f.p.transpose());
                prop_assert!(f.p.cholesky().is_some(), "not positive definite: {}", f.p);
            }
        }
    }
}
