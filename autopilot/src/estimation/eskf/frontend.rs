//! The ESKF's sensor front-end: HIL frames in, [`NavState`] out.
//!
//! Inputs per simulator frame ([`EstimatorFrontEnd::step`]): the [`SensorFrame`] (IMU every
//! frame, mag and baro when updated; `time_us` is now) and optionally a [`GpsFix`] (its
//! `time_us` is the MEASUREMENT time, `latency` before now). Output: the [`NavState`] (local NED
//! position and velocity, attitude body FRD -> NED, FRD rates = gyro minus estimated bias) while
//! [`EstimatorFrontEnd::valid`], else `None`.
//!
//! What it does, in order, each frame:
//! 1. Timestamps: a frame whose time is not after the previous one (duplicate, out of order) is
//!    ignored and counted. The IMU is checked (finite, |accel| <= 20 g, |gyro| <= 35 rad/s);
//!    a bad sample is dropped and counted, and the next good one integrates across it.
//! 2. Alignment (on the ground, before the filter exists): while the vehicle is still
//!    (| |accel| - g | and |gyro| small) for `align_duration_s`, average the accelerometer
//!    (roll and pitch from gravity), the magnetometer (tilt-compensated heading), the barometer
//!    and the GPS fixes (position). Motion restarts the averaging (counted). The local origin
//!    is the home given at construction, or else the first good GPS fix. The barometer's
//!    offset to the local frame starts as `mean(baro) + mean(z_gps)`. The earth field for the
//!    3-axis magnetometer fusion is the direction of the dipole model at the home latitude
//!    ([`link::geo::dipole_field_ned_gauss`]) turned by `mag_declination_rad`, with the strength
//!    of the averaged measurement. Biases start at zero
//!    with their initial uncertainty (PX4-style; the filter learns them on the ground already).
//! 3. Predict with the trapezoidal mean of this and the previous IMU sample. A step longer
//!    than `max_imu_dt_s` is not integrated: the filter coasts at constant velocity with an
//!    inflated covariance ([`Eskf::coast`]) and the gap is counted.
//! 4. Fusions: magnetometer (the 3-axis field against the earth-field model fixed at the
//!    alignment, or the heading: `mag_fusion`), barometer height, GPS position and velocity against the
//!    delayed state (age = filter time - measurement time). The barometer is the height
//!    reference while it is healthy; the GPS height then only calibrates the baro offset
//!    ([`BaroOffsetEstimator`]) and the GPS position fusion is horizontal. GPS positions
//!    rejected for `gps_reset_timeout_s` in a row reset the position to GPS, velocities rejected
//!    for `gps_vel_reset_timeout_s` the velocity (both counted). While the commander says the
//!    vehicle is airborne ([`EstimatorFrontEnd::set_in_air`]) and the parameters hold a drag
//!    model, the accelerometer's body x and y are averaged over `drag_window_s` and fused as drag
//!    ([`super::drag`]).
//! 5. Bookkeeping: the last report of each sensor, accept/reject counters, health.
//!
//! Stereo frames ([`EstimatorFrontEnd::fuse_vision`], after the step of the frame they arrived
//! with; `ev_ctrl` on, a camera and landmark map given by [`EstimatorFrontEnd::set_vision`], and
//! a home given, since the map is placed at home; without one they are counted and not used):
//! each feature's id is looked up in the landmark map (unknown ids are skipped and counted) and
//! the frame fused against the state at its image time ([`super::vision`]); the ids' track
//! lengths are kept for the log. Without GPS: when the alignment has seen stereo frames but no
//! fix, it starts the filter at [`EstimatorFrontEnd::set_initial_position`] (where the vehicle
//! stands: a world's start, or home) with that uncertainty, and vision corrects it.
//!
//! Validity: aligned, at least one GPS position or aiding stereo frame fused since, the last
//! one no older than `dead_reckoning_timeout_s`, and the horizontal position sigma within
//! `max_horizontal_pos_sigma_m`.

use link::geo::{dipole_field_ned_gauss, Geodetic, LocalFrame};
use link::hil::{BaroSample, GpsFix, SensorFrame};
use link::vision::{FeatureFrame, StereoCamera};
use link::GRAVITY_MPS2;
use missions::landmarks::LandmarkMap;
use nalgebra::{UnitQuaternion, Vector3};
use serde::Serialize;

use super::baro::BaroOffsetEstimator;
use super::gps::GpsObservation;
use super::mag::heading_from_mag;
use super::validator::{
    JumpCheck, SensorFault, SensorFaults, StuckCheck, ACCEL_JUMP_MPS2, GYRO_JUMP_RADPS, MISSING_S,
    STUCK_BARO_SAMPLES, STUCK_GPS_FIXES, STUCK_IMU_SAMPLES, STUCK_MAG_SAMPLES,
};
use super::vision::{StereoFeature, VisionReport};
use super::{Eskf, EskfParams, FusionError, FusionReport, InitialSigmas, MagFusion, NominalState};
use crate::types::NavState;

/// Accepted, gated and failed fusions of one sensor. A gated fusion is one whose test ratio
/// exceeded 1, so `accepted / (accepted + rejected)` is the fraction with a test ratio below 1.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct FusionCounters {
    pub accepted: u64,
    /// Gated out (test ratio > 1).
    pub rejected: u64,
    /// Not fusable at all (a typed [`FusionError`]).
    pub failed: u64,
}

impl FusionCounters {
    /// Fraction of gated fusions whose test ratio was below 1 (1 when there were none).
    pub fn pass_fraction(&self) -> f64 {
        let n = self.accepted + self.rejected;
        if n == 0 {
            1.0
        } else {
            self.accepted as f64 / n as f64
        }
    }
}

/// Inputs that were refused or handled before reaching the filter.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct InputCounters {
    pub frames: u64,
    /// Frames with the same time as the previous one (ignored).
    pub duplicate_frames: u64,
    /// Frames older than the previous one (ignored).
    pub out_of_order_frames: u64,
    /// IMU samples with a NaN or infinite component (dropped).
    pub imu_non_finite: u64,
    /// IMU samples beyond `max_accel_mps2` / `max_rate_radps` (dropped).
    pub imu_out_of_range: u64,
    /// IMU steps longer than `max_imu_dt_s` (coasted, not integrated).
    pub imu_gaps: u64,
    /// Alignments restarted because the vehicle moved.
    pub align_restarts: u64,
    /// GPS fixes refused: no 3D fix, too few satellites, poor accuracy, not finite, absurd
    /// velocity, or measured after the filter's time.
    pub gps_invalid: u64,
    /// GPS fixes not newer than the previous one.
    pub gps_stale: u64,
    /// Position resets to GPS after a long rejection.
    pub gps_resets: u64,
    /// Height resets to the barometer after [`BARO_RESET_TIMEOUT_S`] of rejections.
    pub baro_resets: u64,
    /// Velocity resets to GPS after a long rejection.
    pub gps_velocity_resets: u64,
    /// GPS heights that failed the baro-offset gate.
    pub baro_offset_rejected: u64,
    /// Barometer samples refused (not finite, outside -500..10000 m).
    pub baro_invalid: u64,
    /// Magnetometer samples refused (not finite, magnitude out of range).
    pub mag_invalid: u64,
    /// Zero-velocity fusions on the ground (landed and still).
    pub zero_velocity_fusions: u64,
    /// Sensor faults found ([`super::validator`]; each onset counted once).
    pub sensor_faults: u64,
    /// Attitude and IMU-bias uncertainties reopened after a GPS velocity reset or a long
    /// magnetometer rejection ([`Eskf::reopen_imu_errors`]).
    pub imu_error_reopens: u64,
    /// Winds set from the drag model (a probe that failed because the wind was not known).
    pub wind_resets: u64,
}

/// Everything counted, for logs and SYS_STATUS.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct EstimatorStats {
    pub inputs: InputCounters,
    pub gps_pos: FusionCounters,
    pub gps_vel: FusionCounters,
    pub baro: FusionCounters,
    /// Magnetometer fusions of either kind (`mag_fusion`).
    pub mag: FusionCounters,
    pub drag: FusionCounters,
    pub vision: VisionCounters,
}

/// Stereo frames and features, for logs and the summary.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct VisionCounters {
    /// Frames received (with the filter running and `ev_ctrl` on).
    pub frames: u64,
    /// Frames that fused at least [`MIN_VISION_FEATURES`] features.
    pub frames_aiding: u64,
    /// Frames refused whole: taken after the filter's time or before its history.
    pub frames_refused: u64,
    /// Frames not used at all because no home was given: the landmark map is placed at home,
    /// and a local frame made from the first GPS fix is off by that fix's error (metres), so
    /// fusing against it fought the barometer and never let the vehicle arm.
    pub frames_unplaced: u64,
    pub features_fused: u64,
    /// Features gated out.
    pub features_rejected: u64,
    /// Features skipped: an id not in the landmark map, predicted behind the camera.
    pub features_skipped: u64,
    /// Position uncertainty reset after frames of features were gated out for
    /// [`VISION_RESET_TIMEOUT_S`].
    pub resets: u64,
}

/// One aiding source's latest outcome.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct SensorStatus<const N: usize> {
    pub counters: FusionCounters,
    pub last_report: Option<FusionReport<N>>,
    pub last_error: Option<FusionError>,
    /// Frame time of the last accepted fusion, us.
    pub last_accepted_us: Option<u64>,
}

impl<const N: usize> SensorStatus<N> {
    fn record(
        &mut self,
        t_us: u64,
        r: Result<FusionReport<N>, FusionError>,
    ) -> Option<FusionReport<N>> {
        match r {
            Ok(rep) => {
                if rep.accepted {
                    self.counters.accepted += 1;
                    self.last_accepted_us = Some(t_us);
                } else {
                    self.counters.rejected += 1;
                }
                self.last_report = Some(rep);
                Some(rep)
            }
            Err(e) => {
                self.counters.failed += 1;
                self.last_error = Some(e);
                None
            }
        }
    }

    fn fresh(&self, now_us: u64, timeout_s: f64) -> bool {
        within(self.last_accepted_us, now_us, timeout_s)
    }
}

/// `t_us` happened at most `timeout_s` before `now_us`.
fn within(t_us: Option<u64>, now_us: u64, timeout_s: f64) -> bool {
    t_us.is_some_and(|t| (now_us.saturating_sub(t) as f64) * 1e-6 <= timeout_s)
}

/// The fusion reports produced by the latest [`EstimatorFrontEnd::step`] (for logging every
/// innovation and test ratio).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct StepFusions {
    pub gps_pos: Option<FusionReport<3>>,
    pub gps_vel: Option<FusionReport<3>>,
    pub baro: Option<FusionReport<1>>,
    /// Heading fusion (`mag_fusion = heading`).
    pub mag: Option<FusionReport<1>>,
    /// 3-axis field fusion (`mag_fusion = field`).
    pub mag_field: Option<FusionReport<3>>,
    pub drag: Option<FusionReport<2>>,
    pub vision: Option<VisionStep>,
}

/// Upper ends of the track-length histogram's bins, frames (the last bin: longer).
pub const TRACK_BINS: [u32; 8] = [1, 2, 4, 8, 16, 32, 64, u32::MAX];

/// One stereo frame's fusion with its features' tracks.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct VisionStep {
    /// Image time, us.
    pub image_time_us: u64,
    pub report: VisionReport,
    /// Mean over the frame's features of how many consecutive frames each id has been seen.
    pub mean_track_frames: f64,
    /// Tracks that ended with this frame (ids of the previous frame not in it), counted per
    /// length bin ([`TRACK_BINS`]).
    pub ended_tracks: [u32; 8],
}

/// Per-sensor health and the overall validity.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct Health {
    pub aligned: bool,
    /// An IMU sample was integrated within `max_imu_dt_s` of the latest frame.
    pub imu: bool,
    /// A GPS position was accepted within `gps_timeout_s`.
    pub gps: bool,
    /// A barometer sample was accepted within `baro_timeout_s` (it is the height reference).
    pub baro: bool,
    /// A magnetometer sample was accepted within `mag_timeout_s`.
    pub mag: bool,
    /// A stereo frame aided the filter within [`VISION_TIMEOUT_S`].
    pub vision: bool,
    /// Sensors found stuck, implausible or inconsistent, and not used ([`super::validator`]).
    pub faults: SensorFaults,
    /// On the ground without GPS, with stereo frames arriving: the position is held where
    /// the vehicle came to rest ([`EstimatorFrontEnd::fuse_vision`]; PX4's fake position).
    pub at_rest: bool,
    pub valid: bool,
}

/// A frame aids the filter when it fuses at least this many features.
pub const MIN_VISION_FEATURES: u32 = 3;
/// Frames with features, every one gated out, for this long: the position's uncertainty is
/// reset ([`Eskf::inflate_position`]), s.
pub const VISION_RESET_TIMEOUT_S: f64 = 0.5;
/// The position and velocity uncertainty of that reset, 1 sigma per axis.
const VISION_RESET_SIGMA_M: f64 = 2.0;
const VISION_RESET_SIGMA_MPS: f64 = 1.0;
/// Vision is healthy while a frame has aided within this time, s.
pub const VISION_TIMEOUT_S: f64 = 1.0;
/// At rest on the ground without GPS: the position held, 1 sigma, m (PX4 EKF2's fake position
/// noise is 0.5 m), and the velocity, m/s.
const REST_POSITION_SIGMA_M: f64 = 0.5;
const REST_VELOCITY_SIGMA_MPS: f64 = 0.1;
/// Landed and still: zero velocity is fused this often, with this 1-sigma noise per axis
/// (PX4 EKF2's zero-velocity update: every 200 ms, 0.2 m/s once the tilt is aligned).
const ZERO_VELOCITY_INTERVAL_US: u64 = 200_000;
const ZERO_VELOCITY_SIGMA_MPS: f64 = 0.2;
/// A measured magnetic inclination this far from the dipole model's at home replaces it as the
/// earth field's (the field is not the model's: another simulator's, or the real one).
const MAG_INCLINATION_TRUST_RAD: f64 = 1.5 * std::f64::consts::PI / 180.0;
/// A stereo frame up to this far after the filter's time is taken as current, us.
const VISION_FUTURE_TOLERANCE_US: u64 = 10_000;

/// The camera and the landmarks it sees (the known map, as seed 2's course).
#[derive(Debug, Clone)]
struct VisionSetup {
    camera: StereoCamera,
    landmarks: LandmarkMap,
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct ImuSample {
    time_us: u64,
    accel_frd_mps2: Vector3<f64>,
    gyro_frd_radps: Vector3<f64>,
}

impl ImuSample {
    /// The alignment's stillness test (also the zero-velocity fusion's): specific force
    /// within `align_max_accel_deviation_mps2` of g, rates within `align_max_rate_radps`.
    fn is_still(&self, p: &EskfParams) -> bool {
        (self.accel_frd_mps2.norm() - GRAVITY_MPS2).abs() <= p.align_max_accel_deviation_mps2
            && self.gyro_frd_radps.norm() <= p.align_max_rate_radps
    }
}

/// Averages of a still period.
#[derive(Debug, Clone, Copy, Default)]
struct Alignment {
    start_us: u64,
    imu_n: u32,
    accel_sum: Vector3<f64>,
    mag_n: u32,
    mag_sum: Vector3<f64>,
    baro_n: u32,
    baro_sum_m: f64,
    gps_n: u32,
    gps_pos_sum: Vector3<f64>,
    gps_eph_sum_m: f64,
    gps_epv_sum_m: f64,
    /// Stereo frames received during the alignment.
    vision_frames: u32,
}

/// Recent barometer samples, to pair with a GPS height measured at the same time.
#[derive(Debug, Clone, Copy, Default)]
struct BaroRing {
    samples: [(u64, f64); 16],
    head: usize,
    len: usize,
}

impl BaroRing {
    fn push(&mut self, t_us: u64, alt_m: f64) {
        self.head = (self.head + 1) % self.samples.len();
        self.samples[self.head] = (t_us, alt_m);
        self.len = (self.len + 1).min(self.samples.len());
    }

    /// The sample nearest `t_us`, if within `tol_us`.
    fn near(&self, t_us: u64, tol_us: u64) -> Option<f64> {
        let n = self.samples.len();
        (0..self.len)
            .map(|k| self.samples[(self.head + n - k) % n])
            .min_by_key(|(t, _)| t.abs_diff(t_us))
            .filter(|(t, _)| t.abs_diff(t_us) <= tol_us)
            .map(|(_, a)| a)
    }
}

/// The accelerometer's body x and y summed over the current drag window.
#[derive(Debug, Clone, Copy, Default)]
struct DragWindow {
    start_us: u64,
    n: u32,
    sum_xy_mps2: nalgebra::Vector2<f64>,
}

/// Whether the drag model is trusted now: its averages are fused only after [`DRAG_PROBES`] in
/// a row passed well within their gate as probes (computed on a copy of the filter: neither
/// fused nor counted), and one rejection, or one fusion near the gate, suspends it for
/// [`DRAG_SUSPEND_S`] (doubled by each such fusion up to [`DRAG_SUSPEND_MAX_S`], back to the
/// first after [`DRAG_TRUSTED_S`] of fusing without one), after which it is probed again. The
/// model (body drag in still or steadily moving air, the wind a slow random walk) does not
/// hold in gusts, nor before the wind state knows a strong steady wind; there this keeps it
/// out, where a gated-out run of drag fusions used to cost attitude.
#[derive(Debug, Clone, Copy, PartialEq)]
enum DragTrust {
    Probing(u32),
    Fusing { since_us: u64 },
    Suspended { until_us: u64 },
}

impl Default for DragTrust {
    fn default() -> Self {
        Self::Probing(0)
    }
}

/// Passing probes in a row before the drag is fused (2 s of 0.05 s averages); a probe passes
/// with a test ratio below [`DRAG_PROBE_RATIO`] (half the gate's sigmas) ...
pub const DRAG_PROBES: u32 = 40;
pub const DRAG_PROBE_RATIO: f64 = 0.25;
/// ... and a fusion above this ratio (0.7 of the gate's sigmas) suspends the fusion, before a
/// rejection: a model that stops holding is taken out on its way to the gate.
pub const DRAG_SUSPEND_RATIO: f64 = 0.5;
/// A rejected drag average suspends the drag fusion this long, s ...
pub const DRAG_SUSPEND_S: f64 = 5.0;
/// ... doubled by each rejection up to this ...
pub const DRAG_SUSPEND_MAX_S: f64 = 80.0;
/// ... and back to the first after this long fusing without one.
pub const DRAG_TRUSTED_S: f64 = 30.0;
/// Drag fusions over which their normalised innovation squared is averaged (1 s), from the
/// start of each fusing spell ...
pub const DRAG_NIS_FUSIONS: f64 = 20.0;

/// ... and above this average the drag fusion is suspended as for a rejection: the model does
/// not hold. In smooth air, steady wind or not, the average stays at 0.11-0.15 (the drag noise
/// is conservative); in Dryden gusts of 1-2 m/s sigma it runs at 1.2-3.8, each fusion inside
/// the gate but the innovations twice to five times what the model allows, and fusing them
/// turned the heading (0:0:2, x500, 10 seeds: attitude RMS mean 1.08 deg, worst 1.80, against
/// 0.84 and 1.31 with this check).
pub const DRAG_NIS_MAX: f64 = 0.5;

/// A drag fusion's normalised innovation squared, the mean of its axes'.
fn drag_nis(r: &FusionReport<2>) -> f64 {
    r.innovation
        .component_mul(&r.innovation)
        .component_div(&r.innovation_variance)
        .mean()
}
/// At most one wind reset from the drag model this often, s.
pub const WIND_RESET_S: f64 = 10.0;
/// The wind's sigma after a reset from the drag model, m/s.
const WIND_RESET_SIGMA_MPS: f64 = 1.0;

/// One GPS measurement's (position's or velocity's) rejections in a row: the state is reset
/// to the measurement once they have lasted its reset timeout.
#[derive(Debug, Clone, Copy, Default)]
struct Rejections {
    /// Time of the first rejection of the run, us (`None`: no run).
    since_us: Option<u64>,
}

impl Rejections {
    /// Adds a rejection at `now`; whether the run has lasted `timeout_s`.
    fn lasted(&mut self, now: u64, timeout_s: f64) -> bool {
        let since = *self.since_us.get_or_insert(now);
        (now - since) as f64 * 1e-6 >= timeout_s
    }

    /// An accepted fusion or a reset ends the run.
    fn end(&mut self) {
        self.since_us = None;
    }
}

/// The barometer, the height reference, rejected this long: the height is reset to it, s.
pub const BARO_RESET_TIMEOUT_S: f64 = 2.0;
/// The vertical velocity's uncertainty after such a reset, 1 sigma, m/s.
const BARO_RESET_VEL_SIGMA_MPS: f64 = 0.5;

/// The velocity's extra process noise while the accelerometer is replaced by its stand-in
/// (what a multirotor's manoeuvres add to one g along body up), m/s^2/sqrt(Hz).
const ACCEL_STAND_IN_NOISE_MPS2_PER_RTHZ: f64 = 1.0;
/// A faulty barometer or magnetometer is probed against the estimate without being fused; it
/// is used again after this long passing its gate, s.
pub const SENSOR_RECOVER_S: f64 = 5.0;
/// The GPS height disagreed with the barometer (their pairing in the baro offset's update)
/// within this long: a barometer rejected for [`BARO_RESET_TIMEOUT_S`] is the one at fault
/// (not reset to), and the GPS becomes the height reference, s (PX4's EKF2 declares a baro
/// fault and falls back to GPS height the same way).
const GPS_HEIGHT_AGREES_S: f64 = 1.0;
/// The magnetometer gated out this long while GPS velocities are accepted: it is faulty, s.
pub const MAG_FAULT_S: f64 = 5.0;
/// The magnetometer gated out this long: the heading and gyro bias are reopened, once per run
/// of rejections, s.
pub const MAG_REOPEN_S: f64 = 2.0;
/// What a velocity reset or a long magnetometer rejection reopens ([`Eskf::reopen_imu_errors`]):
/// tilt and heading, rad (5 and 10 deg), the gyro bias, rad/s (PX4's EKF2_GYR_B_LIM is 0.15), the
/// accelerometer bias, m/s^2 (EKF2_ABL_LIM 0.4).
const REOPEN_TILT_SIGMA_RAD: f64 = 0.087;
const REOPEN_YAW_SIGMA_RAD: f64 = 0.17;
const REOPEN_GYRO_BIAS_SIGMA_RADPS: f64 = 0.1;
const REOPEN_ACCEL_BIAS_SIGMA_MPS2: f64 = 0.5;
/// GPS fix-to-fix consistency: the displacement against the mean velocity times the interval,
/// allowed `GPS_JUMP_SIGMAS` x the reported accuracy plus a metre (and what an acceleration of
/// 5 m/s^2 adds); 3 of the last 10 pairs beyond it make the GPS implausible, 10 good pairs in
/// a row clear it. Fixes further apart than `GPS_PAIR_MAX_S` are not paired.
const GPS_JUMP_SIGMAS: f64 = 5.0;
const GPS_PAIR_MAX_S: f64 = 1.0;
const GPS_BAD_PAIRS: u32 = 3;
const GPS_PAIR_WINDOW: u32 = 10;

/// Baro samples this close to a GPS measurement time pair with it, us.
const BARO_PAIRING_TOLERANCE_US: u64 = 25_000;
/// A GPS fix up to this far after the filter's time is taken as current, us.
const GPS_FUTURE_TOLERANCE_US: u64 = 10_000;
/// Faster GPS velocities are absurd for this vehicle class, m/s.
const MAX_GPS_SPEED_MPS: f64 = 100.0;

/// A faulty sensor's probes against the estimate: it is used again once they have passed for
/// [`SENSOR_RECOVER_S`] in a row.
#[derive(Debug, Clone, Copy, Default)]
struct Probe {
    passing_since_us: Option<u64>,
}

impl Probe {
    /// One probe at `now`; whether the sensor has now passed long enough.
    fn recovered(&mut self, now: u64, passed: bool) -> bool {
        if !passed {
            self.passing_since_us = None;
            return false;
        }
        let since = *self.passing_since_us.get_or_insert(now);
        (now - since) as f64 * 1e-6 >= SENSOR_RECOVER_S
    }
}

/// The sensor checks' state ([`super::validator`] and the innovation-based ones).
#[derive(Debug, Clone)]
struct SensorChecks {
    gyro_stuck: StuckCheck<3>,
    accel_stuck: StuckCheck<3>,
    gyro_jump: JumpCheck,
    accel_jump: JumpCheck,
    mag_stuck: StuckCheck<3>,
    baro_stuck: StuckCheck<1>,
    gps_stuck: StuckCheck<6>,
    /// The previous fix and its NED position, for the pair check.
    gps_last: Option<(GpsFix, Vector3<f64>)>,
    /// The last [`GPS_PAIR_WINDOW`] pairs, a bit set for each inconsistent one (newest lowest).
    gps_bad_pairs: u32,
    gps_implausible: bool,
    /// Magnetometer fusions rejected in a row, and whether that run has reopened the heading.
    mag_rejected: Rejections,
    mag_reopened: bool,
    /// A faulty barometer's or magnetometer's probes.
    baro_probe: Probe,
    mag_probe: Probe,
    /// The latest pairing of a GPS height with a barometer sample (the baro offset's update):
    /// its time, us, and whether the two agreed.
    baro_gps_pair: Option<(u64, bool)>,
    /// The last magnetometer and barometer samples (whatever the checks said of them), us.
    mag_seen_us: Option<u64>,
    baro_seen_us: Option<u64>,
    /// The innovation-based faults (the stuck and implausible ones are the checks' own).
    baro_inconsistent: bool,
    mag_inconsistent: bool,
}

impl Default for SensorChecks {
    fn default() -> Self {
        Self {
            gyro_stuck: StuckCheck::new(STUCK_IMU_SAMPLES),
            accel_stuck: StuckCheck::new(STUCK_IMU_SAMPLES),
            gyro_jump: JumpCheck::new(GYRO_JUMP_RADPS),
            accel_jump: JumpCheck::new(ACCEL_JUMP_MPS2),
            mag_stuck: StuckCheck::new(STUCK_MAG_SAMPLES),
            baro_stuck: StuckCheck::new(STUCK_BARO_SAMPLES),
            gps_stuck: StuckCheck::new(STUCK_GPS_FIXES),
            gps_last: None,
            gps_bad_pairs: 0,
            gps_implausible: false,
            mag_rejected: Rejections::default(),
            mag_reopened: false,
            baro_probe: Probe::default(),
            mag_probe: Probe::default(),
            baro_gps_pair: None,
            mag_seen_us: None,
            baro_seen_us: None,
            baro_inconsistent: false,
            mag_inconsistent: false,
        }
    }
}

/// See the module docs.
#[derive(Debug, Clone)]
pub struct EstimatorFrontEnd {
    params: EskfParams,
    local: Option<LocalFrame>,
    eskf: Option<Eskf>,
    baro_offset: Option<BaroOffsetEstimator>,
    /// The local frame is a given home's, not the first fix's: only then are the landmark
    /// map's positions (placed at home) where the camera sees them.
    home_given: bool,
    align: Alignment,
    baro_ring: BaroRing,
    last_frame_us: Option<u64>,
    /// Last IMU sample integrated (or averaged, before the filter exists).
    last_imu: Option<ImuSample>,
    /// Time of the filter's state, us.
    filter_time_us: u64,
    last_gps_time_us: Option<u64>,
    gps_pos_rejected: Rejections,
    /// Barometer fusions rejected in a row (a height reset after [`BARO_RESET_TIMEOUT_S`]).
    baro_rejected: Rejections,
    /// Stereo frames whose features were gated out, in a row.
    vision_rejected: Rejections,
    gps_vel_rejected: Rejections,
    /// Last GPS position fused or reset to (dead-reckoning timeout), us.
    last_gps_aiding_us: Option<u64>,
    inputs: InputCounters,
    gps_pos: SensorStatus<3>,
    gps_vel: SensorStatus<3>,
    baro: SensorStatus<1>,
    mag: SensorStatus<1>,
    mag_field: SensorStatus<3>,
    /// Earth field for the 3-axis magnetometer fusion, NED, gauss (set at the alignment).
    earth_field_ned_gauss: Option<Vector3<f64>>,
    /// The commander's in-air state (drag is fused only in the air).
    in_air: bool,
    /// Armed (with `in_air`: an armed vehicle on the ground, whose accelerometer the ground
    /// knocks).
    armed: bool,
    /// Disarmed or in ground contact (the land detector's): zero velocity may be fused.
    at_rest: bool,
    drag_window: DragWindow,
    drag_trust: DragTrust,
    /// When the wind was last set from the drag model (filter time, us).
    wind_reset_us: Option<u64>,
    /// The next suspension of the drag fusion, s.
    drag_suspend_s: f64,
    /// The drag fusions' normalised innovation squared per axis (`innovation^2 / variance`,
    /// 1 where the model holds), averaged over about [`DRAG_NIS_FUSIONS`] fusions.
    drag_nis: f64,
    drag: SensorStatus<2>,
    last_step: StepFusions,
    vision: Option<VisionSetup>,
    /// Where the alignment puts the vehicle without GPS (NED, 1-sigma per axis, m).
    initial_position: Option<(Vector3<f64>, f64)>,
    vision_counters: VisionCounters,
    last_vision_report: Option<VisionReport>,
    /// Last frame that aided the filter, us.
    last_vision_aiding_us: Option<u64>,
    /// Feature id -> consecutive frames seen, for the ids of the latest frame.
    tracks: std::collections::BTreeMap<u32, u32>,
    /// Where the vehicle came to rest on the ground without GPS (held there), NED m.
    rest_position: Option<Vector3<f64>>,
    /// Last at-rest position fusion, us.
    last_rest_aiding_us: Option<u64>,
    /// Last zero-velocity fusion on the ground, us.
    last_zero_velocity_us: Option<u64>,
    /// The field's inclination at the alignment, measured and modelled, rad.
    mag_inclination: Option<(f64, f64)>,
    checks: SensorChecks,
    /// What the checks found, as of the latest frame.
    faults: SensorFaults,
}

fn finite3(v: &Vector3<f64>) -> bool {
    v.iter().all(|c| c.is_finite())
}

impl EstimatorFrontEnd {
    /// A front-end with validated `params`; `home` fixes the local origin (otherwise the first
    /// good GPS fix is the origin).
    pub fn new(params: EskfParams, home: Option<Geodetic>) -> Self {
        Self {
            params,
            local: home.map(LocalFrame::new),
            home_given: home.is_some(),
            eskf: None,
            baro_offset: None,
            align: Alignment::default(),
            baro_ring: BaroRing::default(),
            last_frame_us: None,
            last_imu: None,
            filter_time_us: 0,
            last_gps_time_us: None,
            gps_pos_rejected: Rejections::default(),
            baro_rejected: Rejections::default(),
            vision_rejected: Rejections::default(),
            gps_vel_rejected: Rejections::default(),
            last_gps_aiding_us: None,
            inputs: InputCounters::default(),
            gps_pos: SensorStatus::default(),
            gps_vel: SensorStatus::default(),
            baro: SensorStatus::default(),
            mag: SensorStatus::default(),
            mag_field: SensorStatus::default(),
            earth_field_ned_gauss: None,
            in_air: false,
            armed: false,
            at_rest: true,
            drag_window: DragWindow::default(),
            drag_trust: DragTrust::default(),
            wind_reset_us: None,
            drag_suspend_s: DRAG_SUSPEND_S,
            drag_nis: 0.0,
            drag: SensorStatus::default(),
            last_step: StepFusions::default(),
            vision: None,
            initial_position: None,
            vision_counters: VisionCounters::default(),
            last_vision_report: None,
            last_vision_aiding_us: None,
            tracks: std::collections::BTreeMap::new(),
            rest_position: None,
            last_rest_aiding_us: None,
            last_zero_velocity_us: None,
            mag_inclination: None,
            checks: SensorChecks::default(),
            faults: SensorFaults::default(),
        }
    }

    /// Vision aiding: the stereo camera's geometry and the landmark map its feature ids index.
    pub fn set_vision(&mut self, camera: StereoCamera, landmarks: LandmarkMap) {
        self.vision = Some(VisionSetup { camera, landmarks });
    }

    /// Where the vehicle stands when the alignment ends without a GPS fix but with stereo
    /// frames (GPS-denied flight): NED position and its 1-sigma per axis, m.
    pub fn set_initial_position(&mut self, pos_ned_m: Vector3<f64>, sigma_m: f64) {
        self.initial_position = Some((pos_ned_m, sigma_m));
    }

    /// One stereo frame (its `time_us` is the image time, before the latest [`Self::step`]'s).
    /// Before the alignment it only counts towards aligning without GPS.
    pub fn fuse_vision(&mut self, frame: &FeatureFrame) {
        if self.params.ev_ctrl == 0 {
            return;
        }
        if self.vision.is_none() {
            return;
        }
        if !self.home_given {
            self.vision_counters.frames_unplaced += 1;
            return;
        }
        if self.eskf.is_none() {
            self.align.vision_frames += 1;
            return;
        }
        self.hold_at_rest();
        let Some(setup) = &self.vision else {
            return;
        };
        let Some(eskf) = self.eskf.as_mut() else {
            return;
        };
        eskf.set_vision_aided();
        let c = &mut self.vision_counters;
        c.frames += 1;
        if frame.time_us > self.filter_time_us + VISION_FUTURE_TOLERANCE_US {
            c.frames_refused += 1;
            return;
        }
        let mut unknown = 0u32;
        let features: Vec<StereoFeature> = frame
            .features
            .iter()
            .filter_map(|f| {
                let l = setup.landmarks.position(f.id);
                unknown += u32::from(l.is_none());
                Some(StereoFeature {
                    landmark_ned_m: l?,
                    left_px: f.left_px,
                    right_px: f.right_px,
                })
            })
            .collect();
        let mut tracks = std::collections::BTreeMap::new();
        for f in &frame.features {
            tracks.insert(f.id, self.tracks.get(&f.id).map_or(1, |n| n + 1));
        }
        let mut ended_tracks = [0u32; 8];
        for (id, n) in &self.tracks {
            if !tracks.contains_key(id) {
                let bin = TRACK_BINS.iter().position(|&hi| *n <= hi).unwrap_or(7);
                ended_tracks[bin] += 1;
            }
        }
        let mean_track_frames = if tracks.is_empty() {
            0.0
        } else {
            tracks.values().map(|&n| f64::from(n)).sum::<f64>() / tracks.len() as f64
        };
        self.tracks = tracks;
        let age_s = self.filter_time_us.saturating_sub(frame.time_us) as f64 * 1e-6;
        let p = &self.params;
        match eskf.fuse_stereo_frame(
            &setup.camera,
            &features,
            age_s,
            p.vision_noise_px,
            p.vision_gate_sigma,
        ) {
            Ok(mut r) => {
                r.features += unknown;
                r.skipped += unknown;
                c.features_fused += u64::from(r.fused);
                c.features_rejected += u64::from(r.rejected);
                c.features_skipped += u64::from(r.skipped);
                let now = self.filter_time_us;
                if r.fused >= MIN_VISION_FEATURES {
                    c.frames_aiding += 1;
                    self.last_vision_aiding_us = Some(now);
                    self.vision_rejected.end();
                } else if r.rejected >= MIN_VISION_FEATURES
                    && self.vision_rejected.lasted(now, VISION_RESET_TIMEOUT_S)
                {
                    // The camera sees landmarks the filter cannot place: it has drifted (a
                    // take-off without GPS, a GPS glitch fused). Uncertain again, the next
                    // frame's features pass their gates and pull it back.
                    eskf.inflate_position(VISION_RESET_SIGMA_M, VISION_RESET_SIGMA_MPS);
                    c.resets += 1;
                    self.vision_rejected.end();
                }
                self.last_vision_report = Some(r);
                self.last_step.vision = Some(VisionStep {
                    image_time_us: frame.time_us,
                    report: r,
                    mean_track_frames,
                    ended_tracks,
                });
            }
            Err(_) => c.frames_refused += 1,
        }
    }

    /// On the ground without GPS (a downward camera sees nothing there): holds the position
    /// where the vehicle came to rest, `REST_POSITION_SIGMA_M` horizontally, and zero velocity,
    /// at the camera's rate, as PX4's EKF2 fuses a fake position when it has no aiding. In the
    /// air, or with GPS, nothing.
    fn hold_at_rest(&mut self) {
        let now = self.filter_time_us;
        if self.in_air || self.gps_pos.fresh(now, self.params.gps_timeout_s) {
            self.rest_position = None;
            return;
        }
        let Some(eskf) = self.eskf.as_mut() else {
            return;
        };
        let pos = *self.rest_position.get_or_insert(eskf.nominal().pos_ned_m);
        let obs = GpsObservation {
            pos_ned_m: pos,
            vel_ned_mps: Vector3::zeros(),
            pos_sigma_ned_m: Vector3::repeat(REST_POSITION_SIGMA_M),
            vel_sigma_mps: REST_VELOCITY_SIGMA_MPS,
            age_s: 0.0,
        };
        let pos_ok = eskf
            .fuse_gps_position(&obs, false)
            .is_ok_and(|r| r.accepted);
        let vel_ok = eskf.fuse_gps_velocity(&obs).is_ok_and(|r| r.accepted);
        if pos_ok && vel_ok {
            self.last_rest_aiding_us = Some(now);
        }
    }

    /// The latest stereo frame's fusion.
    pub fn last_vision_report(&self) -> Option<&VisionReport> {
        self.last_vision_report.as_ref()
    }

    /// One simulator frame (see the module docs). Returns the state while valid.
    pub fn step(&mut self, sensors: &SensorFrame, gps: Option<&GpsFix>) -> Option<NavState> {
        // EKF2_GPS_DELAY: the fix was measured that long before its stamp.
        let delayed = gps.map(|g| GpsFix {
            time_us: g
                .time_us
                .saturating_sub((self.params.gps_delay_s * 1e6).round() as u64),
            ..*g
        });
        let gps = delayed.as_ref();
        self.last_step = StepFusions::default();
        self.inputs.frames += 1;
        let t_us = sensors.time_us;
        if let Some(prev) = self.last_frame_us {
            if t_us == prev {
                self.inputs.duplicate_frames += 1;
                return self.output();
            }
            if t_us < prev {
                self.inputs.out_of_order_frames += 1;
                return self.output();
            }
        }
        self.last_frame_us = Some(t_us);
        let imu = self.check_imu(sensors);
        let frame = self.checked_frame(sensors);
        let sensors = &frame;
        if self.eskf.is_none() {
            self.align_step(t_us, imu, sensors, gps);
        } else {
            if let Some(imu) = imu {
                self.propagate(&imu);
                self.fuse_drag(&imu);
            }
            if let Some(m) = sensors.mag_frd_gauss {
                self.fuse_mag(&m);
            }
            if let Some(b) = sensors.baro {
                self.fuse_baro(t_us, &b);
            }
            if let Some(g) = gps {
                self.fuse_gps(g);
            }
            if let Some(imu) = imu {
                self.fuse_zero_velocity(&imu);
            }
        }
        self.update_faults();
        self.output()
    }

    /// The frame with a stuck magnetometer's or barometer's sample taken out.
    fn checked_frame(&mut self, s: &SensorFrame) -> SensorFrame {
        let c = &mut self.checks;
        let mut out = *s;
        if s.mag_frd_gauss.is_some() {
            c.mag_seen_us = Some(s.time_us);
        }
        if s.baro.is_some() {
            c.baro_seen_us = Some(s.time_us);
        }
        if let Some(m) = s.mag_frd_gauss {
            if c.mag_stuck.update([m.x, m.y, m.z]) {
                out.mag_frd_gauss = None;
            }
        }
        if let Some(b) = s.baro {
            if c.baro_stuck.update([b.pressure_alt_m]) {
                out.baro = None;
            }
        }
        out
    }

    /// The faults as the checks now stand; each onset counted.
    fn update_faults(&mut self) {
        let c = &self.checks;
        let t_us = self.last_frame_us.unwrap_or(0);
        let missing = |seen: Option<u64>| {
            seen.is_some_and(|t| (t_us.saturating_sub(t)) as f64 * 1e-6 >= MISSING_S)
                .then_some(SensorFault::Missing)
        };
        let pick = |stuck: bool, other: Option<SensorFault>| {
            if stuck {
                Some(SensorFault::Stuck)
            } else {
                other
            }
        };
        let now = SensorFaults {
            gyro: pick(
                c.gyro_stuck.stuck(),
                c.gyro_jump.faulty().then_some(SensorFault::Implausible),
            ),
            accel: pick(
                c.accel_stuck.stuck(),
                c.accel_jump.faulty().then_some(SensorFault::Implausible),
            ),
            mag: pick(
                c.mag_stuck.stuck(),
                c.mag_inconsistent
                    .then_some(SensorFault::Inconsistent)
                    .or(missing(c.mag_seen_us)),
            ),
            baro: pick(
                c.baro_stuck.stuck(),
                c.baro_inconsistent
                    .then_some(SensorFault::Inconsistent)
                    .or(missing(c.baro_seen_us)),
            ),
            gps: pick(
                c.gps_stuck.stuck(),
                c.gps_implausible.then_some(SensorFault::Implausible),
            ),
        };
        let onsets = now
            .iter()
            .zip(self.faults.iter())
            .filter(|((_, n), (_, b))| n.is_some() && b.is_none())
            .count();
        self.inputs.sensor_faults += onsets as u64;
        self.faults = now;
    }

    /// The sensors found faulty ([`super::validator`]), as of the latest frame.
    pub fn sensor_faults(&self) -> SensorFaults {
        self.faults
    }

    /// At rest (disarmed, or in the land detector's ground contact: [`Self::set_at_rest`]; not
    /// merely out of the air, which the last metre of a landing is) and still (the alignment's
    /// stillness test), zero velocity every [`ZERO_VELOCITY_INTERVAL_US`], as PX4's EKF2 does
    /// with its land detector's at-rest flag: a simulator whose ground contact stops the
    /// vehicle with no accelerometer impulse (jMAVSim) otherwise leaves the estimate moving
    /// after touchdown until the delayed GPS velocity catches up.
    fn fuse_zero_velocity(&mut self, imu: &ImuSample) {
        let p = &self.params;
        let still = imu.is_still(p);
        let now = self.filter_time_us;
        let due = self
            .last_zero_velocity_us
            .is_none_or(|t| now >= t + ZERO_VELOCITY_INTERVAL_US);
        if self.in_air || !self.at_rest || !still || !due {
            return;
        }
        let Some(eskf) = self.eskf.as_mut() else {
            return;
        };
        let obs = GpsObservation {
            pos_ned_m: Vector3::zeros(),
            vel_ned_mps: Vector3::zeros(),
            pos_sigma_ned_m: Vector3::repeat(f64::INFINITY),
            vel_sigma_mps: ZERO_VELOCITY_SIGMA_MPS,
            age_s: 0.0,
        };
        if eskf.fuse_gps_velocity(&obs).is_ok_and(|r| r.accepted) {
            self.inputs.zero_velocity_fusions += 1;
        }
        self.last_zero_velocity_us = Some(now);
    }

    fn check_imu(&mut self, s: &SensorFrame) -> Option<ImuSample> {
        if !finite3(&s.accel_frd_mps2) || !finite3(&s.gyro_frd_radps) {
            self.inputs.imu_non_finite += 1;
            return None;
        }
        if s.accel_frd_mps2.norm() > self.params.max_accel_mps2
            || s.gyro_frd_radps.norm() > self.params.max_rate_radps
        {
            self.inputs.imu_out_of_range += 1;
            return None;
        }
        let c = &mut self.checks;
        let (g, a) = (s.gyro_frd_radps, s.accel_frd_mps2);
        c.gyro_stuck.update([g.x, g.y, g.z]);
        c.gyro_jump.update([g.x, g.y, g.z]);
        let accel_stuck = c.accel_stuck.update([a.x, a.y, a.z]);
        let knocks = self.armed && !self.in_air;
        let accel_jumps = c.accel_jump.update_counting([a.x, a.y, a.z], !knocks);
        // A failed accelerometer is replaced by the specific force of unaccelerated flight
        // (thrust along body up, one g): a multirotor's is close to it outside manoeuvres, and
        // the GPS and barometer fusions correct the rest. The gyro has no stand-in.
        let accel = if accel_stuck || accel_jumps {
            Vector3::new(0.0, 0.0, -GRAVITY_MPS2)
        } else {
            a
        };
        Some(ImuSample {
            time_us: s.time_us,
            accel_frd_mps2: accel,
            gyro_frd_radps: g,
        })
    }

    fn baro_ok(&mut self, b: &BaroSample) -> bool {
        let ok = b.pressure_alt_m.is_finite() && (-500.0..=10_000.0).contains(&b.pressure_alt_m);
        if !ok {
            self.inputs.baro_invalid += 1;
        }
        ok
    }

    fn mag_ok(&mut self, m: &Vector3<f64>) -> bool {
        let n = m.norm();
        let ok =
            n.is_finite() && (self.params.mag_min_gauss..=self.params.mag_max_gauss).contains(&n);
        if !ok {
            self.inputs.mag_invalid += 1;
        }
        ok
    }

    /// The fix in the local frame (creating the frame at the first good fix), or `None` if it
    /// is unusable (counted).
    fn gps_ned(&mut self, g: &GpsFix) -> Option<Vector3<f64>> {
        let p = &self.params;
        let ok = g.has_3d_fix()
            && g.satellites >= p.gps_min_satellites
            && g.eph_m.is_finite()
            && g.epv_m.is_finite()
            && g.eph_m <= p.gps_max_eph_m
            && g.position.lat_deg.is_finite()
            && g.position.lon_deg.is_finite()
            && g.position.alt_amsl_m.is_finite()
            && (-90.0..=90.0).contains(&g.position.lat_deg)
            && (-180.0..=180.0).contains(&g.position.lon_deg)
            && finite3(&g.vel_ned_mps)
            && g.vel_ned_mps.norm() <= MAX_GPS_SPEED_MPS;
        if !ok {
            self.inputs.gps_invalid += 1;
            return None;
        }
        if self.last_gps_time_us.is_some_and(|t| g.time_us <= t) {
            self.inputs.gps_stale += 1;
            return None;
        }
        let local = *self
            .local
            .get_or_insert_with(|| LocalFrame::new(g.position));
        let pos = local.to_ned(&g.position);
        if !finite3(&pos) {
            self.inputs.gps_invalid += 1;
            return None;
        }
        self.gps_plausible(g, &pos).then_some(pos)
    }

    /// The GPS checks ([`super::validator`]): the same fix over and over is stuck; fixes whose
    /// positions do not follow their own velocities are implausible. Whether the fix is usable.
    fn gps_plausible(&mut self, g: &GpsFix, pos: &Vector3<f64>) -> bool {
        let c = &mut self.checks;
        let v = g.vel_ned_mps;
        let stuck = c.gps_stuck.update([
            g.position.lat_deg,
            g.position.lon_deg,
            g.position.alt_amsl_m,
            v.x,
            v.y,
            v.z,
        ]);
        if let Some((g0, p0)) = c.gps_last {
            let dt = g.time_us.saturating_sub(g0.time_us) as f64 * 1e-6;
            if dt > 0.0 && dt <= GPS_PAIR_MAX_S {
                let miss = pos - p0 - (v + g0.vel_ned_mps) * (0.5 * dt);
                let slack = 1.0 + 2.5 * dt * dt;
                let h_tol = GPS_JUMP_SIGMAS * g0.eph_m.max(g.eph_m) + slack;
                let v_tol = GPS_JUMP_SIGMAS * g0.epv_m.max(g.epv_m) + slack;
                let bad = miss.xy().norm() > h_tol || miss.z.abs() > v_tol;
                c.gps_bad_pairs =
                    ((c.gps_bad_pairs << 1) | u32::from(bad)) & ((1 << GPS_PAIR_WINDOW) - 1);
                if c.gps_bad_pairs.count_ones() >= GPS_BAD_PAIRS {
                    c.gps_implausible = true;
                } else if c.gps_bad_pairs == 0 {
                    c.gps_implausible = false;
                }
            }
        }
        c.gps_last = Some((*g, *pos));
        !stuck && !c.gps_implausible
    }

    fn align_step(
        &mut self,
        t_us: u64,
        imu: Option<ImuSample>,
        s: &SensorFrame,
        gps: Option<&GpsFix>,
    ) {
        let Some(imu) = imu else {
            return;
        };
        let p = &self.params;
        let still = imu.is_still(p);
        if !still {
            if self.align.imu_n > 0 {
                self.inputs.align_restarts += 1;
            }
            self.align = Alignment::default();
            return;
        }
        if self.align.imu_n == 0 {
            self.align.start_us = t_us;
        }
        self.align.imu_n += 1;
        self.align.accel_sum += imu.accel_frd_mps2;
        self.last_imu = Some(imu);
        self.filter_time_us = t_us;
        if let Some(m) = s.mag_frd_gauss {
            if self.mag_ok(&m) {
                self.align.mag_n += 1;
                self.align.mag_sum += m;
            }
        }
        if let Some(b) = s.baro {
            if self.baro_ok(&b) {
                self.baro_ring.push(t_us, b.pressure_alt_m);
                self.align.baro_n += 1;
                self.align.baro_sum_m += b.pressure_alt_m;
            }
        }
        if let Some(g) = gps {
            if let Some(pos) = self.gps_ned(g) {
                self.last_gps_time_us = Some(g.time_us);
                self.align.gps_n += 1;
                self.align.gps_pos_sum += pos;
                self.align.gps_eph_sum_m += g.eph_m;
                self.align.gps_epv_sum_m += g.epv_m;
            }
        }
        let a = &self.align;
        let long_enough = (t_us - a.start_us) as f64 * 1e-6 >= self.params.align_duration_s;
        let vision_start = a.vision_frames > 0 && self.initial_position.is_some();
        if long_enough && a.mag_n > 0 && (a.gps_n > 0 || vision_start) {
            self.initialise();
        }
    }

    fn initialise(&mut self) {
        let p = &self.params;
        let a = &self.align;
        let f = a.accel_sum / f64::from(a.imu_n);
        let roll = (-f.y).atan2(-f.z);
        let pitch = f.x.atan2(f.y.hypot(f.z));
        let mag = a.mag_sum / f64::from(a.mag_n);
        let yaw = heading_from_mag(&mag, roll, pitch, p.mag_declination_rad);
        // The field's inclination as measured (the averaged field levelled by the averaged
        // roll and pitch), its declination from EKF2_MAG_DECL: a simulator's (or the real)
        // field need not be the dipole model's at home (jMAVSim's is fixed at 63.4 deg, the
        // model's 65.4 at Zurich: 2 deg of pitch error fused into every 3-axis update).
        let levelled = UnitQuaternion::from_euler_angles(roll, pitch, 0.0) * mag;
        let measured = levelled.z.atan2(levelled.x.hypot(levelled.y));
        // A GPS fix has been averaged, so the local frame exists.
        let model = dipole_field_ned_gauss(self.local.map_or(0.0, |l| l.home.lat_deg));
        let modelled = model.z.atan2(model.x);
        // Within the levelling's own error (an accelerometer bias of 0.1 m/s^2 tilts it by
        // 0.6 deg) the model is the better reference: the field fusion then observes that
        // tilt and the bias behind it.
        let inclination = if (measured - modelled).abs() > MAG_INCLINATION_TRUST_RAD {
            measured
        } else {
            modelled
        };
        self.mag_inclination = Some((measured, modelled));
        let field_dir = UnitQuaternion::from_euler_angles(0.0, 0.0, p.mag_declination_rad)
            * Vector3::new(inclination.cos(), 0.0, inclination.sin());
        self.earth_field_ned_gauss = Some(field_dir * mag.norm());
        let (pos, eph, epv) = match (a.gps_n, self.initial_position) {
            // GPS-denied, with stereo frames: the position given, for vision to correct.
            (0, Some((pos, sigma))) => (pos, sigma, sigma),
            _ => {
                let n = f64::from(a.gps_n.max(1));
                (
                    a.gps_pos_sum / n,
                    (a.gps_eph_sum_m / n).max(p.gps_pos_noise_min_m) / n.sqrt(),
                    (a.gps_epv_sum_m / n).max(p.gps_pos_noise_min_m) / n.sqrt(),
                )
            }
        };
        let nominal =
            NominalState::at_rest(pos, UnitQuaternion::from_euler_angles(roll, pitch, yaw));
        let sigmas = InitialSigmas {
            pos_ned_m: Vector3::new(eph, eph, epv),
            vel_ned_mps: Vector3::repeat(p.init_vel_sigma_mps),
            attitude_rad: Vector3::new(
                p.init_tilt_sigma_rad,
                p.init_tilt_sigma_rad,
                p.init_yaw_sigma_rad,
            ),
            accel_bias_mps2: p.init_accel_bias_sigma_mps2,
            gyro_bias_radps: p.init_gyro_bias_sigma_radps,
        };
        if a.baro_n > 0 {
            let nb = f64::from(a.baro_n);
            let offset = a.baro_sum_m / nb + pos.z;
            let sigma = (epv * epv + p.baro_noise_m.powi(2) / nb).sqrt();
            self.baro_offset = Some(BaroOffsetEstimator::new(
                offset,
                sigma,
                p.baro_offset_random_walk_m_per_rthz,
            ));
        }
        let mut eskf = Eskf::new(p.clone(), nominal, &sigmas);
        eskf.couple_alignment_to_accel_bias(&mag);
        self.eskf = Some(eskf);
    }

    fn propagate(&mut self, imu: &ImuSample) {
        let accel_failed = self.checks.accel_stuck.stuck() || self.checks.accel_jump.faulty();
        let (Some(prev), Some(eskf)) = (self.last_imu, self.eskf.as_mut()) else {
            return;
        };
        eskf.set_accel_stand_in(if accel_failed {
            ACCEL_STAND_IN_NOISE_MPS2_PER_RTHZ
        } else {
            0.0
        });
        let p = &self.params;
        let dt = (imu.time_us.saturating_sub(prev.time_us)) as f64 * 1e-6;
        let result = if dt > p.max_imu_dt_s {
            self.inputs.imu_gaps += 1;
            eskf.coast(
                dt,
                p.max_coast_s,
                p.coast_accel_sigma_mps2,
                p.coast_rate_sigma_radps,
            )
        } else {
            eskf.predict(
                &((prev.accel_frd_mps2 + imu.accel_frd_mps2) * 0.5),
                &((prev.gyro_frd_radps + imu.gyro_frd_radps) * 0.5),
                dt,
            )
        };
        match result {
            Ok(()) => {
                self.last_imu = Some(*imu);
                self.filter_time_us = imu.time_us;
            }
            // Unreachable after the checks above (dt > 0, finite); never integrate it anyway.
            Err(_) => self.inputs.imu_non_finite += 1,
        }
    }

    /// Averages the accelerometer's body x and y over `drag_window_s` while in the air and
    /// fuses each average as drag.
    fn fuse_drag(&mut self, imu: &ImuSample) {
        let Some(eskf) = self.eskf.as_mut() else {
            return;
        };
        let accel_failed = self.checks.accel_stuck.stuck() || self.checks.accel_jump.faulty();
        if !self.in_air || !self.params.drag_fusion || !eskf.has_drag_model() || accel_failed {
            self.drag_window = DragWindow::default();
            self.drag_trust = DragTrust::default();
            return;
        }
        let w = &mut self.drag_window;
        if w.n == 0 {
            w.start_us = imu.time_us;
        }
        w.n += 1;
        w.sum_xy_mps2 += imu.accel_frd_mps2.xy();
        if (imu.time_us.saturating_sub(w.start_us) as f64) * 1e-6 + 1e-9 < self.params.drag_window_s
        {
            return;
        }
        let mean = w.sum_xy_mps2 / f64::from(w.n);
        self.drag_window = DragWindow::default();
        let t = self.filter_time_us;
        let suspend = DragTrust::Suspended {
            until_us: t + (self.drag_suspend_s * 1e6) as u64,
        };
        match self.drag_trust {
            DragTrust::Suspended { until_us } if t < until_us => {}
            DragTrust::Suspended { .. } | DragTrust::Probing(_) => {
                let n = match self.drag_trust {
                    DragTrust::Probing(n) => n,
                    _ => 0,
                };
                let passed = matches!(eskf.clone().fuse_drag(&mean),
                    Ok(r) if r.accepted && r.test_ratio < DRAG_PROBE_RATIO);
                // A probe that fails for a wind the filter has not learnt (it learns the wind
                // only from drag, which it does not fuse while the probes fail: a steady wind
                // would keep it out for good): the wind is set to what the drag model says,
                // while GPS velocities are accepted, and the probes start again. A wind
                // within 3 sigma of the estimate is not the probe's trouble.
                let reset_due = self
                    .wind_reset_us
                    .is_none_or(|at| (t.saturating_sub(at) as f64) * 1e-6 >= WIND_RESET_S);
                let new_wind = (!passed && reset_due && self.gps_vel.fresh(t, 1.0))
                    .then(|| eskf.wind_from_drag(&mean))
                    .flatten()
                    .filter(|w| {
                        let d = w - eskf.nominal().wind_ne_mps;
                        let s = eskf.wind_sigma_ne_mps();
                        (d.x / s.x).hypot(d.y / s.y) > 3.0
                    });
                if let Some(w) = new_wind {
                    eskf.reset_wind(&w, WIND_RESET_SIGMA_MPS);
                    self.wind_reset_us = Some(t);
                    self.inputs.wind_resets += 1;
                    self.drag_trust = DragTrust::Probing(0);
                    return;
                }
                self.drag_trust = match (passed, n + 1 >= DRAG_PROBES) {
                    (false, _) => suspend,
                    (true, true) => {
                        self.drag_nis = 0.0;
                        DragTrust::Fusing { since_us: t }
                    }
                    (true, false) => DragTrust::Probing(n + 1),
                };
            }
            DragTrust::Fusing { since_us } => {
                let r = eskf.fuse_drag(&mean);
                if let Ok(x) = &r {
                    self.drag_nis += (drag_nis(x) - self.drag_nis) / DRAG_NIS_FUSIONS;
                }
                let unsteady = self.drag_nis > DRAG_NIS_MAX;
                if unsteady
                    || matches!(r, Ok(ref x) if !x.accepted || x.test_ratio > DRAG_SUSPEND_RATIO)
                {
                    self.drag_trust = suspend;
                    self.drag_suspend_s = (2.0 * self.drag_suspend_s).min(DRAG_SUSPEND_MAX_S);
                } else if (t.saturating_sub(since_us) as f64) * 1e-6 >= DRAG_TRUSTED_S {
                    self.drag_suspend_s = DRAG_SUSPEND_S;
                }
                self.last_step.drag = self.drag.record(t, r);
            }
        }
    }

    /// Disarmed, or the land detector's ground contact: with a still IMU, zero velocity is
    /// fused ([`ZERO_VELOCITY_INTERVAL_US`]). On by default (a front-end alone is on the ground).
    pub fn set_at_rest(&mut self, at_rest: bool) {
        self.at_rest = at_rest;
    }

    /// The commander's in-air state (PX4's land detector): the drag model holds only in the
    /// air, where nothing but the rotors and the air pushes on the vehicle.
    pub fn set_in_air(&mut self, in_air: bool) {
        self.in_air = in_air;
    }

    /// Whether the vehicle is armed. Armed and not in the air (spooling up, touching down, a
    /// landed vehicle rocked by the wind before it disarms), the ground's knocks make the
    /// accelerometer jump as a faulty one does, so its jumps are not counted then; disarmed
    /// or in the air they are. Off by default.
    pub fn set_armed(&mut self, armed: bool) {
        self.armed = armed;
    }

    fn fuse_mag(&mut self, m: &Vector3<f64>) {
        if !self.mag_ok(m) {
            return;
        }
        let Some(eskf) = self.eskf.as_mut() else {
            return;
        };
        let t = self.filter_time_us;
        // The 3-axis field where asked for and known, else the heading alone.
        let field = match (self.params.mag_fusion, self.earth_field_ned_gauss) {
            (MagFusion::Field, Some(field)) => Some(field),
            _ => None,
        };
        let fuse = |eskf: &mut Eskf| match field {
            Some(field) => eskf.fuse_mag_field(m, &field).map(|r| r.accepted),
            None => eskf.fuse_mag_heading(m).map(|r| r.accepted),
        };
        let c = &mut self.checks;
        if c.mag_inconsistent {
            // Probed on a copy of the filter, not fused.
            if c.mag_probe
                .recovered(t, fuse(&mut eskf.clone()).unwrap_or(false))
            {
                c.mag_inconsistent = false;
                c.mag_rejected.end();
            }
            return;
        }
        let accepted = match field {
            Some(field) => {
                let r = eskf.fuse_mag_field(m, &field);
                self.last_step.mag_field = self.mag_field.record(t, r);
                self.last_step.mag_field.map(|r| r.accepted)
            }
            None => {
                let r = eskf.fuse_mag_heading(m);
                self.last_step.mag = self.mag.record(t, r);
                self.last_step.mag.map(|r| r.accepted)
            }
        };
        match accepted {
            Some(true) => {
                c.mag_rejected.end();
                c.mag_reopened = false;
            }
            Some(false) => {
                // Gated out for a while: the heading and the gyro bias behind it are reopened
                // once (a gyro bias step turns the heading away from a good magnetometer,
                // which then agrees again); gated out for long still, while the GPS
                // velocities (which see a heading error once the vehicle moves) keep being
                // accepted: the magnetometer is at fault.
                let since = c.mag_rejected.since_us.unwrap_or(t);
                let lasted_s = (t - since) as f64 * 1e-6;
                if lasted_s >= MAG_REOPEN_S && !c.mag_reopened && self.in_air {
                    c.mag_reopened = true;
                    eskf.reopen_imu_errors(
                        &Vector3::new(0.0, 0.0, REOPEN_YAW_SIGMA_RAD),
                        REOPEN_GYRO_BIAS_SIGMA_RADPS,
                        0.0,
                    );
                    self.inputs.imu_error_reopens += 1;
                }
                let gps_agrees = self.gps_vel.fresh(t, 1.0);
                if c.mag_rejected.lasted(t, MAG_FAULT_S) && gps_agrees {
                    c.mag_inconsistent = true;
                    c.mag_probe = Probe::default();
                }
            }
            None => {}
        }
    }

    fn fuse_baro(&mut self, t_us: u64, b: &BaroSample) {
        if !self.baro_ok(b) {
            return;
        }
        self.baro_ring.push(t_us, b.pressure_alt_m);
        let (Some(eskf), Some(offset)) = (self.eskf.as_mut(), self.baro_offset) else {
            return;
        };
        let now = self.filter_time_us;
        let c = &mut self.checks;
        if c.baro_inconsistent {
            // Probed against the estimate (now on the GPS height), not fused.
            let innovation = b.pressure_alt_m - (offset.offset_m() - eskf.nominal().pos_ned_m.z);
            let var = eskf.sigmas().pos_ned_m.z.powi(2) + self.params.baro_noise_m.powi(2);
            let gate = self.params.baro_gate_sigma;
            if c.baro_probe
                .recovered(now, innovation * innovation <= gate * gate * var)
            {
                c.baro_inconsistent = false;
                self.baro_rejected.end();
            }
            return;
        }
        let r = eskf.fuse_baro(
            b.pressure_alt_m,
            offset.offset_m(),
            self.params.baro_noise_m,
        );
        self.last_step.baro = self.baro.record(now, r);
        match self.last_step.baro {
            Some(rep) if rep.accepted => self.baro_rejected.end(),
            Some(_)
                if self.baro_rejected.lasted(now, BARO_RESET_TIMEOUT_S)
                    && matches!(c.baro_gps_pair, Some((t, false))
                        if within(Some(t), now, GPS_HEIGHT_AGREES_S)) =>
            {
                // The barometer disagrees with the estimate and with the GPS height: two
                // against one, the barometer is at fault (when the barometer and the GPS agree,
                // the estimate is, and it is reset below). The GPS becomes the height
                // reference.
                c.baro_inconsistent = true;
                c.baro_probe = Probe::default();
            }
            Some(_) => {
                // A run of rejections of the height reference does not end by itself: the
                // filter believes its own height (PX4 resets to the reference then). Seen on a
                // GPS-less descent whose touchdown the vertical velocity missed: every baro
                // sample after it was rejected and the estimate sank through the ground.
                let due = self.baro_rejected.lasted(now, BARO_RESET_TIMEOUT_S);
                if due
                    && eskf
                        .reset_height_to_baro(
                            b.pressure_alt_m,
                            offset.offset_m(),
                            self.params.baro_noise_m,
                            BARO_RESET_VEL_SIGMA_MPS,
                        )
                        .is_ok()
                {
                    self.inputs.baro_resets += 1;
                    self.baro_rejected.end();
                }
            }
            None => {}
        }
    }

    fn fuse_gps(&mut self, g: &GpsFix) {
        let Some(pos) = self.gps_ned(g) else {
            return;
        };
        if g.time_us > self.filter_time_us + GPS_FUTURE_TOLERANCE_US {
            self.inputs.gps_invalid += 1;
            return;
        }
        self.last_gps_time_us = Some(g.time_us);
        let p = &self.params;
        let floor = p.gps_pos_noise_min_m;
        let obs = GpsObservation {
            pos_ned_m: pos,
            vel_ned_mps: g.vel_ned_mps,
            pos_sigma_ned_m: Vector3::new(
                g.eph_m.max(floor),
                g.eph_m.max(floor),
                g.epv_m.max(floor),
            ),
            vel_sigma_mps: p.gps_vel_noise_mps,
            age_s: self.filter_time_us.saturating_sub(g.time_us) as f64 * 1e-6,
        };
        self.update_baro_offset(g.time_us, &obs);
        let now = self.filter_time_us;
        let baro_is_reference = self.baro_offset.is_some()
            && self.baro.fresh(now, self.params.baro_timeout_s)
            && !self.checks.baro_inconsistent;
        let Some(eskf) = self.eskf.as_mut() else {
            return;
        };
        let p = &self.params;
        let r = eskf.fuse_gps_position(&obs, !baro_is_reference);
        let pos_report = self.gps_pos.record(now, r);
        self.last_step.gps_pos = pos_report;
        match pos_report {
            Some(rep) if rep.accepted => {
                self.gps_pos_rejected.end();
                self.last_gps_aiding_us = Some(now);
            }
            Some(_) => {
                let due = self.gps_pos_rejected.lasted(now, p.gps_reset_timeout_s);
                if due && eskf.reset_position_to_gps(&obs).is_ok() {
                    self.inputs.gps_resets += 1;
                    self.gps_pos_rejected.end();
                    self.last_gps_aiding_us = Some(now);
                }
            }
            None => {}
        }
        let r = eskf.fuse_gps_velocity(&obs);
        let vel_report = self.gps_vel.record(now, r);
        self.last_step.gps_vel = vel_report;
        match vel_report {
            Some(rep) if rep.accepted => self.gps_vel_rejected.end(),
            Some(_) => {
                let due = self.gps_vel_rejected.lasted(now, p.gps_vel_reset_timeout_s);
                if due && eskf.reset_velocity_to_gps(&obs).is_ok() {
                    self.inputs.gps_velocity_resets += 1;
                    self.gps_vel_rejected.end();
                    // What made the velocity wrong for that long: a tilt, or a bias step. Not
                    // on the ground or in a landing's last metre: a touchdown's impulse is
                    // what made it wrong there, and an attitude let loose at the touchdown
                    // tips the vehicle over.
                    if self.in_air {
                        eskf.reopen_imu_errors(
                            &Vector3::new(REOPEN_TILT_SIGMA_RAD, REOPEN_TILT_SIGMA_RAD, 0.0),
                            REOPEN_GYRO_BIAS_SIGMA_RADPS,
                            REOPEN_ACCEL_BIAS_SIGMA_MPS2,
                        );
                        self.inputs.imu_error_reopens += 1;
                    }
                }
            }
            None => {}
        }
    }

    /// Pairs the GPS height with the barometer sample of the same time; gated at the baro gate.
    fn update_baro_offset(&mut self, gps_time_us: u64, obs: &GpsObservation) {
        let Some(alt) = self.baro_ring.near(gps_time_us, BARO_PAIRING_TOLERANCE_US) else {
            return;
        };
        let var = obs.pos_sigma_ned_m.z.powi(2) + self.params.baro_noise_m.powi(2);
        let t_s = gps_time_us as f64 * 1e-6;
        match self.baro_offset.as_mut() {
            Some(e) => {
                let y = alt + obs.pos_ned_m.z;
                let gate = self.params.baro_gate_sigma;
                let s = e.sigma_m().powi(2) + var;
                let agrees = (y - e.offset_m()).powi(2) <= gate * gate * s;
                if agrees {
                    e.update(t_s, alt, obs.pos_ned_m.z, var);
                } else {
                    self.inputs.baro_offset_rejected += 1;
                }
                self.checks.baro_gps_pair = Some((gps_time_us, agrees));
            }
            None => {
                let mut e = BaroOffsetEstimator::new(
                    alt + obs.pos_ned_m.z,
                    var.sqrt(),
                    self.params.baro_offset_random_walk_m_per_rthz,
                );
                e.update(t_s, alt, obs.pos_ned_m.z, var);
                self.baro_offset = Some(e);
            }
        }
    }

    fn output(&self) -> Option<NavState> {
        if self.valid() {
            self.nav_state()
        } else {
            None
        }
    }

    /// The current estimate whether valid or not (`None` before the alignment).
    pub fn nav_state(&self) -> Option<NavState> {
        let eskf = self.eskf.as_ref()?;
        let x = eskf.nominal();
        let gyro = self
            .last_imu
            .map_or_else(Vector3::zeros, |i| i.gyro_frd_radps);
        Some(NavState {
            time_us: self.filter_time_us,
            pos_ned_m: x.pos_ned_m,
            vel_ned_mps: x.vel_ned_mps,
            attitude: x.attitude,
            rates_frd_radps: gyro - x.gyro_bias_frd_radps,
        })
    }

    /// Aligned, GPS-aided, not dead-reckoning for longer than `dead_reckoning_timeout_s`, and
    /// the horizontal position uncertainty within `max_horizontal_pos_sigma_m`.
    pub fn valid(&self) -> bool {
        let Some(eskf) = &self.eskf else {
            return false;
        };
        let p = &self.params;
        let s = eskf.sigmas().pos_ned_m;
        let recent = |t: Option<u64>| within(t, self.filter_time_us, p.dead_reckoning_timeout_s);
        // Held at rest counts as aided: a take-off then dead-reckons until the camera sees
        // the ground (or GPS returns), within the same timeout.
        (recent(self.last_gps_aiding_us)
            || recent(self.last_vision_aiding_us)
            || recent(self.last_rest_aiding_us))
            && s.x.max(s.y) <= p.max_horizontal_pos_sigma_m
    }

    pub fn aligned(&self) -> bool {
        self.eskf.is_some()
    }

    pub fn health(&self) -> Health {
        let p = &self.params;
        let now = self.filter_time_us;
        let frame = self.last_frame_us.unwrap_or(0);
        Health {
            aligned: self.aligned(),
            imu: self
                .last_imu
                .is_some_and(|i| (frame.saturating_sub(i.time_us) as f64) * 1e-6 <= p.max_imu_dt_s),
            gps: self.gps_pos.fresh(now, p.gps_timeout_s),
            baro: self.baro.fresh(now, p.baro_timeout_s),
            mag: self.mag.fresh(now, p.mag_timeout_s) || self.mag_field.fresh(now, p.mag_timeout_s),
            vision: within(self.last_vision_aiding_us, now, VISION_TIMEOUT_S),
            at_rest: !self.in_air && within(self.last_rest_aiding_us, now, VISION_TIMEOUT_S),
            faults: self.faults,
            valid: self.valid(),
        }
    }

    pub fn stats(&self) -> EstimatorStats {
        EstimatorStats {
            inputs: self.inputs,
            gps_pos: self.gps_pos.counters,
            gps_vel: self.gps_vel.counters,
            baro: self.baro.counters,
            mag: FusionCounters {
                accepted: self.mag.counters.accepted + self.mag_field.counters.accepted,
                rejected: self.mag.counters.rejected + self.mag_field.counters.rejected,
                failed: self.mag.counters.failed + self.mag_field.counters.failed,
            },
            drag: self.drag.counters,
            vision: self.vision_counters,
        }
    }

    /// The reports of the latest step.
    pub fn last_step(&self) -> &StepFusions {
        &self.last_step
    }

    pub fn gps_position_status(&self) -> &SensorStatus<3> {
        &self.gps_pos
    }

    pub fn gps_velocity_status(&self) -> &SensorStatus<3> {
        &self.gps_vel
    }

    pub fn baro_status(&self) -> &SensorStatus<1> {
        &self.baro
    }

    /// The heading fusion's status (`mag_fusion = heading`).
    pub fn mag_status(&self) -> &SensorStatus<1> {
        &self.mag
    }

    /// The 3-axis field fusion's status (`mag_fusion = field`).
    pub fn mag_field_status(&self) -> &SensorStatus<3> {
        &self.mag_field
    }

    pub fn drag_status(&self) -> &SensorStatus<2> {
        &self.drag
    }

    /// The earth field the 3-axis magnetometer fusion compares with, NED, gauss (after the
    /// alignment).
    /// The magnetic inclination at the alignment, (measured, dipole model at home), rad: the
    /// measured one is the earth field's when they differ by more than 1.5 deg.
    pub fn mag_inclination(&self) -> Option<(f64, f64)> {
        self.mag_inclination
    }

    pub fn earth_field_ned_gauss(&self) -> Option<&Vector3<f64>> {
        self.earth_field_ned_gauss.as_ref()
    }

    /// The filter (after the alignment).
    pub fn eskf(&self) -> Option<&Eskf> {
        self.eskf.as_ref()
    }

    /// The filter, for tests and re-initialisation.
    pub fn eskf_mut(&mut self) -> Option<&mut Eskf> {
        self.eskf.as_mut()
    }

    pub fn local_frame(&self) -> Option<&LocalFrame> {
        self.local.as_ref()
    }

    pub fn baro_offset(&self) -> Option<&BaroOffsetEstimator> {
        self.baro_offset.as_ref()
    }

    /// New parameters (a ground station's PARAM_SET), used from the next step on; the filter's
    /// state stays.
    pub fn set_params(&mut self, p: &EskfParams) {
        self.params = p.clone();
        if let Some(e) = &mut self.eskf {
            e.set_params(p);
        }
    }

    pub fn params(&self) -> &EskfParams {
        &self.params
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const HOME: Geodetic = Geodetic::DEFAULT_HOME;

    fn frame(t_us: u64) -> SensorFrame {
        SensorFrame {
            time_us: t_us,
            accel_frd_mps2: Vector3::new(0.0, 0.0, -GRAVITY_MPS2),
            gyro_frd_radps: Vector3::zeros(),
            mag_frd_gauss: t_us
                .is_multiple_of(20_000)
                .then(|| dipole_field_ned_gauss(HOME.lat_deg)),
            baro: t_us.is_multiple_of(20_000).then_some(BaroSample {
                abs_pressure_hpa: 955.0,
                pressure_alt_m: HOME.alt_amsl_m,
                temperature_c: 12.0,
            }),
        }
    }

    fn fix(t_us: u64) -> GpsFix {
        GpsFix {
            time_us: t_us,
            position: HOME,
            vel_ned_mps: Vector3::zeros(),
            eph_m: 0.5,
            epv_m: 0.8,
            fix_type: 3,
            satellites: 12,
        }
    }

    /// Noise-free sensors of a vehicle at rest at home, GPS at 10 Hz with 50 ms latency.
    fn run(fe: &mut EstimatorFrontEnd, from_us: u64, frames: u64) -> Option<NavState> {
        let mut out = None;
        for k in 0..frames {
            let t = from_us + k * 4000;
            // Measured every 100 ms, delivered with the first frame 50 ms later.
            let g = (t % 100_000 == 52_000).then(|| fix(t - 52_000));
            out = fe.step(&frame(t), g.as_ref());
        }
        out
    }

    /// At rest with a little noise on every sensor (so that the stuck checks arm), the
    /// barometer offset by `baro_step(t)` and GPS fixes only while `gps(t)`.
    fn run_noisy(
        fe: &mut EstimatorFrontEnd,
        from_us: u64,
        frames: u64,
        baro_step: impl Fn(u64) -> f64,
        gps: impl Fn(u64) -> bool,
    ) {
        let mut rng = link::rng::Rng::new(from_us + 3);
        for k in 0..frames {
            let t = from_us + k * 4000;
            let mut f = frame(t);
            f.accel_frd_mps2 += rng.normal3(0.01);
            f.gyro_frd_radps += rng.normal3(0.001);
            f.mag_frd_gauss = f.mag_frd_gauss.map(|m| m + rng.normal3(0.001));
            f.baro = f.baro.map(|b| BaroSample {
                pressure_alt_m: b.pressure_alt_m + 0.05 * rng.normal() + baro_step(t),
                ..b
            });
            let g = (t % 100_000 == 52_000 && gps(t)).then(|| {
                let mut g = fix(t - 52_000);
                let n = rng.normal3(0.3);
                g.position = LocalFrame::new(HOME).to_geodetic(&n);
                g
            });
            fe.step(&f, g.as_ref());
        }
    }

    /// A barometer that steps 20 m while the GPS height agrees with the estimate is the one at
    /// fault: not reset to, the GPS height carries the estimate, and once the barometer agrees
    /// again for 5 s it is used again. Without GPS the same step is believed (the height reset,
    /// as before: nothing else knows better).
    #[test]
    fn a_barometer_the_gps_disagrees_with_is_faulty_and_one_without_gps_is_believed() {
        let mut fe = EstimatorFrontEnd::new(EskfParams::default(), Some(HOME));
        let step = |t: u64| {
            if (10_000_000..25_000_000).contains(&t) {
                20.0
            } else {
                0.0
            }
        };
        run_noisy(&mut fe, 0, 2500, step, |_| true);
        assert!(fe.valid());
        assert_eq!(fe.sensor_faults(), SensorFaults::default());
        run_noisy(&mut fe, 10_000_000, 1000, step, |_| true);
        assert_eq!(fe.sensor_faults().baro, Some(SensorFault::Inconsistent));
        assert_eq!(fe.stats().inputs.baro_resets, 0);
        run_noisy(&mut fe, 14_000_000, 2750, step, |_| true);
        let z = fe.nav_state().unwrap().pos_ned_m.z;
        assert!(z.abs() < 1.0, "the height stayed on GPS: {z}");
        assert!(!fe.health().baro, "not fused");
        run_noisy(&mut fe, 25_000_000, 2000, step, |_| true);
        assert_eq!(fe.sensor_faults().baro, None, "back after agreeing for 5 s");
        assert!(fe.health().baro);
        assert_eq!(fe.stats().inputs.sensor_faults, 1);

        let mut fe = EstimatorFrontEnd::new(EskfParams::default(), Some(HOME));
        run_noisy(&mut fe, 0, 2500, step, |_| true);
        run_noisy(&mut fe, 10_000_000, 1000, step, |_| false);
        assert_eq!(fe.sensor_faults().baro, None);
        assert_eq!(fe.stats().inputs.baro_resets, 1);
    }

    /// The accelerometer's jump check: a run of jumps (a knocked or failing sensor) is a fault
    /// disarmed or in the air, and is not counted while the vehicle is armed on the ground
    /// (the ground's knocks at a touchdown in wind).
    #[test]
    fn accelerometer_jumps_are_a_fault_except_when_armed_on_the_ground() {
        let knocked = |fe: &mut EstimatorFrontEnd, from_us: u64| {
            for k in 0..100u64 {
                let t = from_us + k * 4000;
                let mut f = frame(t);
                f.accel_frd_mps2.x += if k % 2 == 0 { 25.0 } else { -25.0 };
                fe.step(&f, None);
            }
            fe.sensor_faults().accel
        };
        for (armed, in_air, fault) in [
            (false, false, Some(SensorFault::Implausible)),
            (true, true, Some(SensorFault::Implausible)),
            (true, false, None),
        ] {
            let mut fe = EstimatorFrontEnd::new(EskfParams::default(), Some(HOME));
            run_noisy(&mut fe, 0, 2500, |_| 0.0, |_| true);
            assert_eq!(fe.sensor_faults().accel, None);
            fe.set_armed(armed);
            fe.set_in_air(in_air);
            assert_eq!(
                knocked(&mut fe, 10_000_000),
                fault,
                "armed {armed}, in air {in_air}"
            );
        }
    }

    /// The GPS checks: the same fix over and over is stuck, fixes that jump about are
    /// implausible; neither is fused, and good fixes clear them.
    #[test]
    fn a_stuck_or_jumping_gps_is_not_fused() {
        let mut fe = EstimatorFrontEnd::new(EskfParams::default(), Some(HOME));
        run_noisy(&mut fe, 0, 2500, |_| 0.0, |_| true);
        assert_eq!(fe.sensor_faults().gps, None);
        // Stuck: the same fix with new times.
        let frozen = fix(0);
        for k in 0..500u64 {
            let t = 10_000_000 + k * 4000;
            let g = (t % 100_000 == 52_000).then(|| GpsFix {
                time_us: t - 52_000,
                ..frozen
            });
            fe.step(&frame(t), g.as_ref());
        }
        assert_eq!(fe.sensor_faults().gps, Some(SensorFault::Stuck));
        assert!(!fe.health().gps, "not fused");
        run_noisy(&mut fe, 12_000_000, 250, |_| 0.0, |_| true);
        assert_eq!(fe.sensor_faults().gps, None);
        // Jumping: 50 m back and forth.
        for k in 0..250u64 {
            let t = 14_000_000 + k * 4000;
            let g = (t % 100_000 == 52_000).then(|| {
                let mut g = fix(t - 52_000);
                let east = if (t / 100_000) % 2 == 0 { 50.0 } else { -50.0 };
                g.position = LocalFrame::new(HOME).to_geodetic(&Vector3::new(0.0, east, 0.0));
                g
            });
            fe.step(&frame(t), g.as_ref());
        }
        assert_eq!(fe.sensor_faults().gps, Some(SensorFault::Implausible));
        let p = fe.nav_state().unwrap().pos_ned_m;
        assert!(p.xy().norm() < 1.0, "not pulled about: {p}");
    }

    /// A front-end with a drag model, aligned with GPS on the ground for 3.2 s and now in the
    /// air; and the time of its next frame, us.
    fn aligned_with_drag_in_air() -> (EstimatorFrontEnd, u64) {
        let params = EskfParams {
            drag_linear_per_s: [0.05, 0.05],
            drag_quadratic_per_m: [0.02, 0.02],
            ..EskfParams::default()
        };
        let mut fe = EstimatorFrontEnd::new(params, Some(HOME));
        run(&mut fe, 0, 800);
        assert!(fe.health().valid);
        fe.set_in_air(true);
        (fe, 800 * 4000)
    }

    /// The drag fusion's guard: in the air it is only probed for its first 2 s (nothing
    /// fused or counted), then fused; a sideways push the model cannot explain (a gust) stops it
    /// at once, with at most one fusion counted as rejected, and nothing is fused while it is
    /// suspended.
    #[test]
    fn the_drag_is_probed_before_it_is_fused_and_suspended_by_a_gust() {
        let (mut fe, mut t) = aligned_with_drag_in_air();
        let mut fly = |fe: &mut EstimatorFrontEnd, frames: u64, push_mps2: f64| {
            for _ in 0..frames {
                let mut f = frame(t);
                f.accel_frd_mps2.x += push_mps2;
                let g = (t % 100_000 == 52_000).then(|| fix(t - 52_000));
                fe.step(&f, g.as_ref());
                t += 4000;
            }
        };
        fly(&mut fe, 375, 0.0);
        let d = fe.stats().drag;
        assert_eq!((d.accepted, d.rejected), (0, 0), "1.5 s in: still probing");
        fly(&mut fe, 500, 0.0);
        let d = fe.stats().drag;
        assert!(d.accepted > 10 && d.rejected == 0, "{d:?}");
        fly(&mut fe, 250, 2.0);
        let pushed = fe.stats().drag;
        assert!(pushed.rejected <= 1, "{pushed:?}");
        assert!(pushed.accepted <= d.accepted + 1, "{pushed:?} after {d:?}");
        fly(&mut fe, 750, 0.0);
        assert_eq!(fe.stats().drag, pushed, "suspended for 5 s");
    }

    /// Turbulence: drag averages each inside the gate (about 2 sigma) but all of them large,
    /// one way then the other, as gusts push: the mean normalised innovation squared shows the
    /// model does not hold, and the fusion is suspended within a second of it.
    #[test]
    fn drag_innovations_consistently_larger_than_the_model_allows_suspend_the_drag_fusion() {
        let (mut fe, mut t) = aligned_with_drag_in_air();
        let mut fly = |fe: &mut EstimatorFrontEnd, frames: u64, gust_mps2: f64| {
            for k in 0..frames {
                let mut f = frame(t);
                // Each 0.05 s average pushed one way, the next the other, on both axes.
                let push = if (k / 13) % 2 == 0 {
                    gust_mps2
                } else {
                    -gust_mps2
                };
                f.accel_frd_mps2.x += push;
                f.accel_frd_mps2.y -= push;
                let g = (t % 100_000 == 52_000).then(|| fix(t - 52_000));
                fe.step(&f, g.as_ref());
                t += 4000;
            }
        };
        fly(&mut fe, 1000, 0.0);
        let calm = fe.stats().drag;
        assert!(calm.accepted > 20 && calm.rejected == 0, "{calm:?}");
        let ratio = fe.drag_status().last_report.unwrap().test_ratio;
        assert!(ratio < 0.05, "smooth air: {ratio}");
        fly(&mut fe, 250, 0.1);
        let gusty = fe.stats().drag;
        assert!(gusty.rejected == 0, "each inside the gate: {gusty:?}");
        assert!(
            gusty.accepted > calm.accepted && gusty.accepted <= calm.accepted + 20,
            "{gusty:?} after {calm:?}"
        );
        fly(&mut fe, 1000, 0.1);
        assert_eq!(fe.stats().drag, gusty, "suspended");
    }

    #[test]
    fn aligns_at_rest_then_becomes_valid_with_gps() {
        let mut fe = EstimatorFrontEnd::new(EskfParams::default(), Some(HOME));
        assert!(run(&mut fe, 0, 400).is_none(), "1.6 s: still aligning");
        assert!(!fe.aligned());
        let nav = run(&mut fe, 400 * 4000, 400).expect("valid after alignment and GPS");
        assert!(nav.pos_ned_m.norm() < 1e-6, "{}", nav.pos_ned_m);
        assert!(nav.attitude.angle() < 1e-6);
        let h = fe.health();
        assert!(
            h.aligned && h.imu && h.gps && h.baro && h.mag && h.valid,
            "{h:?}"
        );
        let s = fe.stats();
        assert!(s.gps_pos.accepted > 0 && s.baro.accepted > 0 && s.mag.accepted > 0);
        assert_eq!(s.gps_pos.rejected + s.gps_vel.rejected + s.baro.rejected, 0);
        assert!((fe.baro_offset().unwrap().offset_m() - HOME.alt_amsl_m).abs() < 1e-9);
        // The barometer is the height reference: GPS position fusion is horizontal.
        assert_eq!(
            fe.gps_position_status().last_report.unwrap().innovation.z,
            0.0
        );
    }

    /// A field unlike the dipole model's (jMAVSim's fixed one: inclination 63.4 deg, the
    /// model's 65.4 at home) is taken as measured; the model's own is kept.
    #[test]
    fn the_earth_field_inclination_is_measured_when_it_is_not_the_models() {
        let jmavsim = Vector3::new(0.21506, 0.01021, 0.42974);
        let mut fe = EstimatorFrontEnd::new(EskfParams::default(), Some(HOME));
        for k in 0..800u64 {
            let t = k * 4000;
            let mut f = frame(t);
            f.mag_frd_gauss = f.mag_frd_gauss.map(|_| jmavsim);
            let g = (t % 100_000 == 52_000).then(|| fix(t - 52_000));
            fe.step(&f, g.as_ref());
        }
        let (measured, modelled) = fe.mag_inclination().expect("aligned");
        assert!((measured.to_degrees() - 63.4).abs() < 0.05, "{measured}");
        assert!((modelled.to_degrees() - 65.4).abs() < 0.1, "{modelled}");
        let e = fe.earth_field_ned_gauss().unwrap();
        assert!((e.z.atan2(e.x.hypot(e.y)) - measured).abs() < 1e-9, "{e}");
        assert!((e.norm() - jmavsim.norm()).abs() < 1e-9);

        let mut fe = EstimatorFrontEnd::new(EskfParams::default(), Some(HOME));
        run(&mut fe, 0, 800);
        let e = fe.earth_field_ned_gauss().unwrap();
        let model = dipole_field_ned_gauss(HOME.lat_deg);
        assert!((e.normalize() - model.normalize()).norm() < 1e-9, "{e}");
    }

    /// At rest and still, zero velocity is fused every 200 ms; in the air, or out of it but
    /// not at rest (a landing's last metre), never. A
    /// velocity error on the ground (a touchdown the accelerometer did not see) is removed.
    #[test]
    fn zero_velocity_is_fused_on_the_ground_only() {
        let mut fe = EstimatorFrontEnd::new(EskfParams::default(), Some(HOME));
        run(&mut fe, 0, 800);
        let before = fe.stats().inputs.zero_velocity_fusions;
        assert!(before > 0);
        // 0.5 m/s downwards in the state, as after an unseen touchdown; GPS velocity is zero
        // too, so the check is how fast: the zero-velocity fusions add to it.
        let wrong = GpsObservation {
            pos_ned_m: Vector3::zeros(),
            vel_ned_mps: Vector3::new(0.0, 0.0, 0.5),
            pos_sigma_ned_m: Vector3::repeat(1.0),
            vel_sigma_mps: 0.3,
            age_s: 0.0,
        };
        fe.eskf_mut()
            .unwrap()
            .reset_velocity_to_gps(&wrong)
            .unwrap();
        let nav = run(&mut fe, 800 * 4000, 125).unwrap();
        let after = fe.stats().inputs.zero_velocity_fusions;
        assert!((2..=3).contains(&(after - before)), "{}", after - before);
        assert!(nav.vel_ned_mps.norm() < 0.1, "{}", nav.vel_ned_mps);
        fe.set_in_air(true);
        fe.set_at_rest(false);
        run(&mut fe, 925 * 4000, 250);
        assert_eq!(fe.stats().inputs.zero_velocity_fusions, after);
        // The last metre of a landing: not in the air for the drag model, not at rest either.
        fe.set_in_air(false);
        run(&mut fe, 1175 * 4000, 250);
        assert_eq!(fe.stats().inputs.zero_velocity_fusions, after);
    }

    /// The ground grid as a downward camera 3 m up sees it from `pos`, noise-free, at `t_us`.
    fn ground_frame(
        cam: &StereoCamera,
        map: &LandmarkMap,
        pos: &Vector3<f64>,
        t_us: u64,
    ) -> FeatureFrame {
        let mut near = Vec::new();
        map.within(pos, cam.max_range_m, &mut near);
        FeatureFrame {
            time_us: t_us,
            features: near
                .iter()
                .filter_map(|(id, l)| {
                    let (a, b) = cam.project(&cam.body_to_camera(&(l - pos)))?;
                    (cam.in_image(&a) && cam.in_image(&b)).then_some(link::vision::Feature {
                        id: *id,
                        left_px: a,
                        right_px: b,
                    })
                })
                .collect(),
        }
    }

    /// A downward stereo camera (0.3..10 m), the ground grid every 0.5 m, the vehicle's true
    /// position 3 m up, and a front-end without GPS given both.
    fn downward_vision() -> (StereoCamera, LandmarkMap, Vector3<f64>, EstimatorFrontEnd) {
        let cam = StereoCamera {
            pitch_down_deg: 90.0,
            min_range_m: 0.3,
            max_range_m: 10.0,
            ..StereoCamera::default()
        };
        let map = LandmarkMap::new(None, 0.5);
        let mut fe = EstimatorFrontEnd::new(EskfParams::default(), Some(HOME));
        fe.set_vision(cam.clone(), map.clone());
        (cam, map, Vector3::new(0.0, 0.0, -3.0), fe)
    }

    /// No GPS at all, a downward stereo camera over the ground grid: the alignment starts the
    /// filter at the position given, 0.2 m off the truth, and the frames (30 ms old, at 20 Hz)
    /// make it valid and pull it onto the truth; a frame from the future and ids not in the map
    /// are refused and counted.
    #[test]
    fn aligns_without_gps_on_stereo_frames_and_vision_corrects_the_start() {
        let (cam, map, truth, mut fe) = downward_vision();
        fe.set_initial_position(truth + Vector3::new(0.2, -0.1, 0.1), 0.3);
        let mut valid_at = None;
        for k in 0..1000u64 {
            let t = k * 4000;
            let out = fe.step(&frame(t), None);
            if out.is_some() && valid_at.is_none() {
                valid_at = Some(t);
            }
            if k % 12 == 11 {
                fe.fuse_vision(&ground_frame(&cam, &map, &truth, t - 28_000));
            }
        }
        assert!(fe.aligned());
        let t = valid_at.expect("valid on vision alone");
        assert!(t < 2_400_000, "valid at {t} us");
        let nav = fe.nav_state().unwrap();
        assert!((nav.pos_ned_m - truth).norm() < 0.01, "{}", nav.pos_ned_m);
        let h = fe.health();
        assert!(h.vision && h.valid && !h.gps, "{h:?}");
        let v = fe.stats().vision;
        assert!(v.frames_aiding > 10 && v.features_rejected == 0, "{v:?}");
        let r = fe.last_vision_report().unwrap();
        assert!(r.fused > 20, "{r:?}");
        // Noise-free frames at 1 px assumed noise: innovations well below a pixel.
        assert!(r.innovation_rms_px < 0.5, "{r:?}");
        let track = fe.last_step().vision.map(|v| v.mean_track_frames);
        assert!(track.is_none(), "the last step fused no frame");
        // From the future: refused whole.
        let before = fe.stats().vision.frames_refused;
        fe.fuse_vision(&ground_frame(&cam, &map, &truth, 10_000_000));
        assert_eq!(fe.stats().vision.frames_refused, before + 1);
        // Ids the map does not have are skipped.
        let mut f = ground_frame(&cam, &map, &truth, 3_990_000);
        f.features[0].id = 7;
        fe.fuse_vision(&f);
        assert_eq!(fe.last_vision_report().unwrap().skipped, 1);
        assert!(fe.last_step().vision.unwrap().mean_track_frames > 10.0);
    }

    /// Without a home the landmark map cannot be placed (the first fix makes the origin, off
    /// by that fix's error), so the frames are counted and not used: the same frames that
    /// align and aid the filter with a home neither start it nor count as aiding.
    #[test]
    fn without_a_home_stereo_frames_are_not_used() {
        let (cam, map, truth, _) = downward_vision();
        let mut fe = EstimatorFrontEnd::new(EskfParams::default(), None);
        fe.set_vision(cam.clone(), map.clone());
        fe.set_initial_position(truth, 0.3);
        for k in 0..1000u64 {
            let t = k * 4000;
            let _ = fe.step(&frame(t), None);
            if k % 12 == 11 {
                fe.fuse_vision(&ground_frame(&cam, &map, &truth, t - 28_000));
            }
        }
        assert!(
            !fe.aligned(),
            "no GPS, no placed map: nothing to start from"
        );
        let v = fe.stats().vision;
        assert_eq!(v.frames_unplaced, 83, "{v:?}");
        assert_eq!(
            (v.frames, v.frames_aiding, v.features_fused),
            (0, 0, 0),
            "{v:?}"
        );
    }

    /// An estimate that has drifted 1.5 m (the frames now come from elsewhere) sees every
    /// feature gated out; after 0.5 s of that its position is uncertain again and the frames
    /// pull it onto the landmarks.
    #[test]
    fn features_gated_out_for_half_a_second_reset_the_position_uncertainty() {
        let (cam, map, truth, mut fe) = downward_vision();
        fe.set_initial_position(truth, 0.3);
        let moved = truth + Vector3::new(1.5, 0.0, 0.0);
        let mut rejected_frames = 0;
        for k in 0..1500u64 {
            let t = k * 4000;
            fe.step(&frame(t), None);
            if k % 12 == 11 {
                let from = if k < 750 { truth } else { moved };
                fe.fuse_vision(&ground_frame(&cam, &map, &from, t - 28_000));
                if k >= 750 && fe.last_vision_report().is_some_and(|r| r.fused == 0) {
                    rejected_frames += 1;
                }
            }
        }
        let v = fe.stats().vision;
        assert_eq!(v.resets, 1, "{v:?}");
        // 0.5 s at 20 Hz, give or take the frame that starts the run.
        assert!((9..=12).contains(&rejected_frames), "{rejected_frames}");
        let nav = fe.nav_state().unwrap();
        assert!((nav.pos_ned_m - moved).norm() < 0.02, "{}", nav.pos_ned_m);
    }

    #[test]
    fn motion_restarts_the_alignment() {
        let mut fe = EstimatorFrontEnd::new(EskfParams::default(), Some(HOME));
        run(&mut fe, 0, 200);
        let mut moving = frame(200 * 4000);
        moving.gyro_frd_radps = Vector3::new(1.0, 0.0, 0.0);
        fe.step(&moving, None);
        assert_eq!(fe.stats().inputs.align_restarts, 1);
        run(&mut fe, 201 * 4000, 400);
        assert!(!fe.aligned(), "needs a full still period after the motion");
        run(&mut fe, 601 * 4000, 200);
        assert!(fe.aligned());
    }

    #[test]
    fn the_first_fix_is_the_origin_without_a_home() {
        let mut fe = EstimatorFrontEnd::new(EskfParams::default(), None);
        run(&mut fe, 0, 800);
        assert_eq!(fe.local_frame().unwrap().home, HOME);
    }
}
