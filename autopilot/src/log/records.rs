//! The autopilot's own log records (schema names `autopilot.*`): plain serde structs, one per
//! topic kind, with the frame and unit in every field name so PlotJuggler's and Foxglove's plot
//! paths read as documentation (`/estimator/state/pos_ned_m/x`).
//!
//! Frames: NED earth frame (north, east, down) relative to home, FRD body frame; quaternions
//! rotate body FRD to NED, `{w, x, y, z}` Hamilton; Euler angles are ZYX (yaw, pitch, roll), in
//! degrees for reading. The time of a record is the MCAP `log_time` (simulation time), not a field.
//!
//! Precision: sensor samples are logged exactly as they arrived on the HIL wire (`f32` IMU,
//! barometer and magnetometer values as protobuf `float`, the GPS fix's degE7, mm and cm/s
//! values as `double`), so replaying a log's sensor stream reproduces the estimator bit for bit;
//! IMU samples go [`IMU_BATCH`] to a message ([`ImuBatchRecord`]) to keep the file small.
//! Derived quantities are rounded well below anything that matters. In protobuf (single
//! precision) this still pays: a slowly changing value rounds to the same float message after
//! message, which zstd stores as a match (without the rounding the 10-minute flight's log grew
//! from 1.99 to 2.20 MB per flight minute). Positions 0.1 mm, velocities 0.1 mm/s, quaternion components 1e-6, angles
//! 1e-4 deg, rates 1e-5 rad/s, forces 1e-4 N, torques 1e-6 N m, motor commands 1e-5,
//! variances and test ratios 5 significant digits, standard deviations 3. Nothing is NaN: absent
//! values are omitted.

use link::geo::LocalFrame;
use link::hil::{BaroSample, GpsFix, SensorFrame, TruthState};
use nalgebra::{UnitQuaternion, Vector3};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use serde_json::Value;

use super::schema::{self, LogSchema};
use crate::estimation::eskf::{ErrorSigmas, FusionReport};
use crate::types::{
    AttitudeSetpoint, MotorCommands, NavState, PositionSetpoint, RateSetpoint, ThrustTorque,
    VelocitySetpoint,
};

/// Powers of ten 1e0..=1e22 (all exact in f64): the rounding below runs for every logged
/// value, and a table costs less than `powi` and `log10`.
const POW10: [f64; 23] = [
    1e0, 1e1, 1e2, 1e3, 1e4, 1e5, 1e6, 1e7, 1e8, 1e9, 1e10, 1e11, 1e12, 1e13, 1e14, 1e15, 1e16,
    1e17, 1e18, 1e19, 1e20, 1e21, 1e22,
];

fn pow10(n: i32) -> f64 {
    usize::try_from(n)
        .ok()
        .and_then(|i| POW10.get(i).copied())
        .unwrap_or_else(|| 10f64.powi(n))
}

/// Rounds to `digits` decimal places (the result prints as the short decimal).
pub(crate) fn round_dp(x: f64, digits: i32) -> f64 {
    let s = pow10(digits);
    (x * s).round() / s
}

/// `floor(log10(a))` for a finite `a > 0`: counted against the table for 1e-12..1e22, else
/// `log10`.
fn decimal_exponent(a: f64) -> i32 {
    if (1e-12..1e22).contains(&a) {
        let (mut e, mut s) = (0, a);
        if s < 1.0 {
            // 1e-12 <= s < 1: scale up by whole powers (exact table values).
            while s < 1.0 {
                e -= 1;
                s = a * pow10(-e);
            }
            e
        } else {
            while e < 22 && POW10[(e + 1) as usize] <= s {
                e += 1;
            }
            e
        }
    } else {
        a.log10().floor() as i32
    }
}

/// Rounds to `digits` significant digits.
pub(crate) fn round_sig(x: f64, digits: i32) -> f64 {
    if x == 0.0 || !x.is_finite() {
        return x;
    }
    let e = decimal_exponent(x.abs());
    let d = digits - 1 - e;
    if d >= 0 {
        round_dp(x, d)
    } else {
        let s = pow10(-d);
        (x / s).round() * s
    }
}

const POS_DP: i32 = 4;
const VEL_DP: i32 = 4;
const QUAT_DP: i32 = 6;
const DEG_DP: i32 = 4;
const RATE_DP: i32 = 5;
const FORCE_DP: i32 = 4;
const TORQUE_DP: i32 = 6;
const MOTOR_DP: i32 = 5;
const SIG: i32 = 5;
/// Standard deviations: 3 significant digits (0.1 %) is all a reader uses, and they change
/// slowly, so short values compress well.
const SIGMA_SIG: i32 = 3;
/// Latitude and longitude: 1e-9 deg (0.1 mm); leaves degE7 wire values unchanged.
const LATLON_DP: i32 = 9;

/// A 3-vector `{x, y, z}`; the frame and unit are in the field that holds it.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize, JsonSchema)]
pub struct Vec3 {
    pub x: f64,
    pub y: f64,
    pub z: f64,
}

impl Vec3 {
    pub fn new(x: f64, y: f64, z: f64) -> Self {
        Self { x, y, z }
    }

    /// Rounded to `digits` decimal places.
    pub fn rounded(v: &Vector3<f64>, digits: i32) -> Self {
        Self::new(
            round_dp(v.x, digits),
            round_dp(v.y, digits),
            round_dp(v.z, digits),
        )
    }

    /// Rounded to `digits` significant digits per component.
    pub fn significant(v: &Vector3<f64>, digits: i32) -> Self {
        Self::new(
            round_sig(v.x, digits),
            round_sig(v.y, digits),
            round_sig(v.z, digits),
        )
    }

    pub fn to_vector(self) -> Vector3<f64> {
        Vector3::new(self.x, self.y, self.z)
    }

    fn schema(description: &str) -> Value {
        schema::vec3("", description)
    }
}

/// A 3-vector of single-precision wire values (exact on replay).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Vec3F32 {
    pub x: f32,
    pub y: f32,
    pub z: f32,
}

impl Vec3F32 {
    pub fn from_vector(v: &Vector3<f64>) -> Self {
        Self {
            x: v.x as f32,
            y: v.y as f32,
            z: v.z as f32,
        }
    }

    pub fn to_vector(self) -> Vector3<f64> {
        Vector3::new(self.x as f64, self.y as f64, self.z as f64)
    }
}

/// A unit quaternion `{w, x, y, z}` (the same JSON layout as `foxglove.Quaternion`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Quat {
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub w: f64,
}

impl Quat {
    pub const IDENTITY: Self = Self {
        x: 0.0,
        y: 0.0,
        z: 0.0,
        w: 1.0,
    };

    pub fn from_unit(q: &UnitQuaternion<f64>) -> Self {
        let c = q.quaternion();
        Self {
            x: round_dp(c.i, QUAT_DP),
            y: round_dp(c.j, QUAT_DP),
            z: round_dp(c.k, QUAT_DP),
            w: round_dp(c.w, QUAT_DP),
        }
    }

    pub fn to_unit(self) -> UnitQuaternion<f64> {
        UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(self.w, self.x, self.y, self.z))
    }

    fn schema(description: &str) -> Value {
        schema::quaternion(description)
    }
}

/// ZYX Euler angles in degrees (yaw in (-180, 180]).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct EulerDeg {
    pub roll_deg: f64,
    pub pitch_deg: f64,
    pub yaw_deg: f64,
}

impl EulerDeg {
    pub fn from_unit(q: &UnitQuaternion<f64>) -> Self {
        let (r, p, y) = q.euler_angles();
        Self {
            roll_deg: round_dp(r.to_degrees(), DEG_DP),
            pitch_deg: round_dp(p.to_degrees(), DEG_DP),
            yaw_deg: round_dp(y.to_degrees(), DEG_DP),
        }
    }

    fn schema(description: &str) -> Value {
        schema::object(
            "",
            description,
            vec![
                ("roll_deg", schema::number("roll about body x, deg")),
                ("pitch_deg", schema::number("pitch about body y, deg")),
                ("yaw_deg", schema::number("yaw (heading) from north, deg")),
            ],
            &["roll_deg", "pitch_deg", "yaw_deg"],
        )
    }
}

macro_rules! log_schema {
    ($ty:ty, $name:literal, $schema:expr) => {
        impl LogSchema for $ty {
            const SCHEMA_NAME: &'static str = $name;
            fn json_schema() -> Value {
                $schema
            }
        }
    };
    (protobuf $ty:ty, $name:literal, $schema:expr) => {
        impl LogSchema for $ty {
            const SCHEMA_NAME: &'static str = $name;
            const PROTOBUF: bool = true;
            fn json_schema() -> Value {
                $schema
            }
        }
    };
    // JSON, the schema derived from the type (its doc comments are the descriptions).
    (derived $ty:ty, $name:literal) => {
        impl LogSchema for $ty {
            const SCHEMA_NAME: &'static str = $name;
            fn json_schema() -> Value {
                schema::derived::<$ty>($name)
            }
        }
    };
}

// ---------------------------------------------------------------------------------------------
// Raw sensors

/// IMU samples per `/sensors/imu` message (25 messages/s at 250 Hz).
pub const IMU_BATCH: usize = 10;

/// One IMU sample as received (HIL_SENSOR), exact.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ImuSample {
    /// Sample time after the message's log time (the first sample's time), us.
    pub t_offset_us: u32,
    /// Specific force, body FRD, m/s^2 (level at rest: z = -g).
    pub accel_frd_mps2: Vec3F32,
    pub gyro_frd_radps: Vec3F32,
}

impl ImuSample {
    pub fn from_frame(f: &SensorFrame, t_offset_us: u32) -> Self {
        Self {
            t_offset_us,
            accel_frd_mps2: Vec3F32::from_vector(&f.accel_frd_mps2),
            gyro_frd_radps: Vec3F32::from_vector(&f.gyro_frd_radps),
        }
    }
}

/// Per-axis columns of single-precision wire values: `x[i]`, `y[i]`, `z[i]` are sample `i`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Vec3Columns {
    pub x: Vec<f32>,
    pub y: Vec<f32>,
    pub z: Vec<f32>,
}

impl Vec3Columns {
    fn push(&mut self, v: Vec3F32) {
        self.x.push(v.x);
        self.y.push(v.y);
        self.z.push(v.z);
    }

    fn get(&self, i: usize) -> Option<Vec3F32> {
        Some(Vec3F32 {
            x: *self.x.get(i)?,
            y: *self.y.get(i)?,
            z: *self.z.get(i)?,
        })
    }

    fn schema(description: &str) -> Value {
        let col =
            |axis: &str| schema::array(schema::number(axis), &format!("{axis} of each sample"));
        schema::object(
            "",
            description,
            vec![("x", col("x")), ("y", col("y")), ("z", col("z"))],
            &["x", "y", "z"],
        )
    }
}

/// Consecutive IMU samples (`/sensors/imu`): every sample, exactly as received, [`IMU_BATCH`]
/// per message, in columns (`accel_frd_mps2.x[i]` is sample `i`, taken `t_offset_us[i]` after
/// the log time; index 0 is at the log time: plot `accel_frd_mps2.x[0]` for a 25 Hz view).
/// Batching and columns keep the full-rate log under 2 MB per flight minute: MCAP spends about
/// 30 bytes per message (header and index) whatever its size, and repeated field names cost
/// serialization and compression time.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct ImuBatchRecord {
    pub t_offset_us: Vec<u32>,
    /// Specific force, body FRD, m/s^2 (level at rest: z = -g).
    pub accel_frd_mps2: Vec3Columns,
    pub gyro_frd_radps: Vec3Columns,
}

impl ImuBatchRecord {
    pub fn push(&mut self, s: ImuSample) {
        self.t_offset_us.push(s.t_offset_us);
        self.accel_frd_mps2.push(s.accel_frd_mps2);
        self.gyro_frd_radps.push(s.gyro_frd_radps);
    }

    pub fn len(&self) -> usize {
        self.t_offset_us.len()
    }

    /// Empties every column, keeping the capacity.
    pub fn clear(&mut self) {
        self.t_offset_us.clear();
        for c in [&mut self.accel_frd_mps2, &mut self.gyro_frd_radps] {
            c.x.clear();
            c.y.clear();
            c.z.clear();
        }
    }

    pub fn is_empty(&self) -> bool {
        self.t_offset_us.is_empty()
    }

    /// Sample `i`, if every column has it.
    pub fn sample(&self, i: usize) -> Option<ImuSample> {
        Some(ImuSample {
            t_offset_us: *self.t_offset_us.get(i)?,
            accel_frd_mps2: self.accel_frd_mps2.get(i)?,
            gyro_frd_radps: self.gyro_frd_radps.get(i)?,
        })
    }

    /// The samples in time order.
    pub fn samples(&self) -> Vec<ImuSample> {
        (0..self.len()).filter_map(|i| self.sample(i)).collect()
    }
}

log_schema!(
    protobuf ImuBatchRecord,
    "autopilot.ImuBatch",
    schema::object(
        "autopilot.ImuBatch",
        "consecutive IMU samples as received (HIL_SENSOR), in columns; index 0 at the log time",
        vec![
            (
                "t_offset_us",
                schema::array(
                    schema::unsigned("us"),
                    "each sample's time after the log time, us"
                )
            ),
            (
                "accel_frd_mps2",
                Vec3Columns::schema("specific force, body FRD, m/s^2")
            ),
            (
                "gyro_frd_radps",
                Vec3Columns::schema("angular rate, body FRD, rad/s")
            ),
        ],
        &["t_offset_us", "accel_frd_mps2", "gyro_frd_radps"],
    )
);

/// Collects IMU frames into [`ImuBatchRecord`]s of `size` samples.
#[derive(Debug, Clone)]
pub struct ImuBatcher {
    size: usize,
    start_us: u64,
    batch: ImuBatchRecord,
}

impl Default for ImuBatcher {
    fn default() -> Self {
        Self::new(IMU_BATCH)
    }
}

impl ImuBatcher {
    pub fn new(size: usize) -> Self {
        Self {
            size: size.max(1),
            start_us: 0,
            batch: ImuBatchRecord::default(),
        }
    }

    /// Adds a frame; returns (log time us, batch) when `size` samples are collected, or when
    /// this frame cannot join the batch (time went back or jumped more than 1 s).
    pub fn push(&mut self, frame: &SensorFrame) -> Option<(u64, ImuBatchRecord)> {
        let mut done = None;
        if !self.batch.is_empty()
            && (frame.time_us < self.start_us || frame.time_us - self.start_us > 1_000_000)
        {
            done = self.take();
        }
        if self.batch.is_empty() {
            self.start_us = frame.time_us;
        }
        let offset = (frame.time_us - self.start_us) as u32;
        self.batch.push(ImuSample::from_frame(frame, offset));
        if done.is_none() && self.batch.len() >= self.size {
            done = self.take();
        }
        done
    }

    /// The samples collected so far, if any (at the end of a flight).
    pub fn take(&mut self) -> Option<(u64, ImuBatchRecord)> {
        if self.batch.is_empty() {
            return None;
        }
        Some((self.start_us, std::mem::take(&mut self.batch)))
    }

    /// Hands a written batch back for reuse (its columns keep their capacity, so the next
    /// batch does not grow seven vectors again).
    pub fn recycle(&mut self, mut done: ImuBatchRecord) {
        if self.batch.is_empty() {
            done.clear();
            self.batch = done;
        }
    }
}

/// One GPS fix as received (`/sensors/gps`); the log time is when it arrived.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GpsRecord {
    /// When the fix was measured (it arrives `latency` later), simulation time, us.
    pub measured_time_us: u64,
    pub lat_deg: f64,
    pub lon_deg: f64,
    pub alt_amsl_m: f64,
    /// The fix relative to home, when home is known.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pos_ned_m: Option<Vec3>,
    pub vel_ned_mps: Vec3,
    /// 1-sigma horizontal / vertical accuracy, m.
    pub eph_m: f64,
    pub epv_m: f64,
    pub fix_type: u8,
    pub satellites: u8,
}

impl GpsRecord {
    pub fn new(fix: &GpsFix, frame: Option<&LocalFrame>) -> Self {
        let exact = |v: &Vector3<f64>| Vec3::new(v.x, v.y, v.z);
        Self {
            measured_time_us: fix.time_us,
            lat_deg: fix.position.lat_deg,
            lon_deg: fix.position.lon_deg,
            alt_amsl_m: fix.position.alt_amsl_m,
            pos_ned_m: frame.map(|f| Vec3::rounded(&f.to_ned(&fix.position), POS_DP)),
            vel_ned_mps: exact(&fix.vel_ned_mps),
            eph_m: fix.eph_m,
            epv_m: fix.epv_m,
            fix_type: fix.fix_type,
            satellites: fix.satellites,
        }
    }
}

log_schema!(
    protobuf GpsRecord,
    "autopilot.GpsFix",
    schema::object(
        "autopilot.GpsFix",
        "GPS fix as received (HIL_GPS); log time = arrival",
        vec![
            (
                "measured_time_us",
                schema::unsigned("measurement time, simulation us")
            ),
            ("lat_deg", schema::double("latitude, deg")),
            ("lon_deg", schema::double("longitude, deg")),
            (
                "alt_amsl_m",
                schema::double("altitude above mean sea level, m")
            ),
            ("pos_ned_m", Vec3::schema("fix relative to home, NED, m")),
            (
                "vel_ned_mps",
                schema::object(
                    "",
                    "velocity, NED, m/s (double: exact wire cm/s)",
                    vec![
                        ("x", schema::double("x")),
                        ("y", schema::double("y")),
                        ("z", schema::double("z"))
                    ],
                    &["x", "y", "z"],
                )
            ),
            ("eph_m", schema::double("horizontal accuracy (1 sigma), m")),
            ("epv_m", schema::double("vertical accuracy (1 sigma), m")),
            ("fix_type", schema::unsigned("0-1 none, 2 2D, 3 3D")),
            ("satellites", schema::unsigned("satellites visible")),
        ],
        &[
            "measured_time_us",
            "lat_deg",
            "lon_deg",
            "alt_amsl_m",
            "vel_ned_mps",
            "eph_m",
            "epv_m",
            "fix_type",
            "satellites"
        ],
    )
);

/// One barometer sample (`/sensors/baro`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct BaroRecord {
    pub pressure_hpa: f32,
    /// ISA pressure altitude, m AMSL.
    pub pressure_alt_m: f32,
    pub temperature_c: f32,
}

impl BaroRecord {
    pub fn new(b: &BaroSample) -> Self {
        Self {
            pressure_hpa: b.abs_pressure_hpa as f32,
            pressure_alt_m: b.pressure_alt_m as f32,
            temperature_c: b.temperature_c as f32,
        }
    }
}

log_schema!(
    BaroRecord,
    "autopilot.Baro",
    schema::object(
        "autopilot.Baro",
        "barometer sample as received",
        vec![
            ("pressure_hpa", schema::number("absolute pressure, hPa")),
            (
                "pressure_alt_m",
                schema::number("ISA pressure altitude, m AMSL")
            ),
            ("temperature_c", schema::number("temperature, deg C")),
        ],
        &["pressure_hpa", "pressure_alt_m", "temperature_c"],
    )
);

/// One magnetometer sample (`/sensors/mag`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MagRecord {
    pub field_frd_gauss: Vec3F32,
}

impl MagRecord {
    pub fn new(field_frd_gauss: &Vector3<f64>) -> Self {
        Self {
            field_frd_gauss: Vec3F32::from_vector(field_frd_gauss),
        }
    }
}

log_schema!(
    MagRecord,
    "autopilot.Mag",
    schema::object(
        "autopilot.Mag",
        "magnetometer sample as received",
        vec![(
            "field_frd_gauss",
            Vec3::schema("magnetic field, body FRD, gauss")
        )],
        &["field_frd_gauss"],
    )
);

/// Barometer and magnetometer samples per `/sensors/baro` and `/sensors/mag` message (10
/// messages/s at 50 Hz).
pub const SENSOR_BATCH: usize = 5;

/// A sample record that is logged in [`SampleBatch`]es, and the batch's schema name.
pub trait BatchedSample: LogSchema {
    const BATCH_SCHEMA_NAME: &'static str;
}

impl BatchedSample for BaroRecord {
    const BATCH_SCHEMA_NAME: &'static str = "autopilot.BaroBatch";
}

impl BatchedSample for MagRecord {
    const BATCH_SCHEMA_NAME: &'static str = "autopilot.MagBatch";
}

/// The 50 Hz fusions (barometer, magnetometer) are batched as their sensors are: at one
/// message per fusion, MCAP's header and index would weigh more than the fusion.
impl BatchedSample for InnovationRecord {
    const BATCH_SCHEMA_NAME: &'static str = "autopilot.InnovationBatch";
}

/// Consecutive samples of one sensor (`/sensors/baro`, `/sensors/mag`): every sample, exactly as
/// received, [`SENSOR_BATCH`] per message; `samples[i]` was taken `t_offset_us[i]` after the log
/// time (index 0 at the log time). The same for the fusions of those sensors
/// (`/estimator/innovations/baro`, `/estimator/innovations/mag`). One message per sample would spend more on MCAP's ~30 bytes
/// of header and index per message than on the sample.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SampleBatch<T> {
    pub t_offset_us: Vec<u32>,
    pub samples: Vec<T>,
}

impl<T> Default for SampleBatch<T> {
    fn default() -> Self {
        Self {
            t_offset_us: Vec::new(),
            samples: Vec::new(),
        }
    }
}

impl<T> SampleBatch<T> {
    pub fn len(&self) -> usize {
        self.samples.len()
    }

    pub fn is_empty(&self) -> bool {
        self.samples.is_empty()
    }

    /// (time offset us, sample) pairs in time order.
    pub fn iter(&self) -> impl Iterator<Item = (u32, &T)> {
        self.t_offset_us.iter().copied().zip(&self.samples)
    }
}

impl<T: BatchedSample> LogSchema for SampleBatch<T> {
    const SCHEMA_NAME: &'static str = T::BATCH_SCHEMA_NAME;
    const PROTOBUF: bool = true;
    fn json_schema() -> Value {
        schema::object(
            T::BATCH_SCHEMA_NAME,
            "consecutive samples as received; samples[i] at t_offset_us[i] after the log time",
            vec![
                (
                    "t_offset_us",
                    schema::array(
                        schema::unsigned("us"),
                        "each sample's time after the log time, us",
                    ),
                ),
                (
                    "samples",
                    schema::array(T::json_schema(), "samples in time order"),
                ),
            ],
            &["t_offset_us", "samples"],
        )
    }
}

/// Collects samples into [`SampleBatch`]es of `size`, as [`ImuBatcher`] does for the IMU.
#[derive(Debug, Clone)]
pub struct SampleBatcher<T> {
    size: usize,
    start_us: u64,
    batch: SampleBatch<T>,
}

impl<T> SampleBatcher<T> {
    pub fn new(size: usize) -> Self {
        Self {
            size: size.max(1),
            start_us: 0,
            batch: SampleBatch::default(),
        }
    }

    /// Adds a sample taken at `time_us`; returns (log time us, batch) when `size` samples are
    /// collected, or when this one cannot join the batch (time went back or jumped over 1 s).
    pub fn push(&mut self, time_us: u64, sample: T) -> Option<(u64, SampleBatch<T>)> {
        let mut done = None;
        if !self.batch.is_empty()
            && (time_us < self.start_us || time_us - self.start_us > 1_000_000)
        {
            done = self.take();
        }
        if self.batch.is_empty() {
            self.start_us = time_us;
        }
        self.batch
            .t_offset_us
            .push((time_us - self.start_us) as u32);
        self.batch.samples.push(sample);
        if done.is_none() && self.batch.len() >= self.size {
            done = self.take();
        }
        done
    }

    /// The samples collected so far, if any (at the end of a flight).
    pub fn take(&mut self) -> Option<(u64, SampleBatch<T>)> {
        if self.batch.is_empty() {
            return None;
        }
        Some((self.start_us, std::mem::take(&mut self.batch)))
    }
}

// ---------------------------------------------------------------------------------------------
// Estimator

/// 1-sigma uncertainties: square roots of the covariance diagonal, in the state's units.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct StateSigmas {
    pub pos_ned_m: Vec3,
    pub vel_ned_mps: Vec3,
    /// Attitude error about the body axes, rad.
    pub attitude_rad: Vec3,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub accel_bias_frd_mps2: Option<Vec3>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gyro_bias_frd_radps: Option<Vec3>,
}

impl StateSigmas {
    pub fn new(
        pos_ned_m: &Vector3<f64>,
        vel_ned_mps: &Vector3<f64>,
        attitude_rad: &Vector3<f64>,
    ) -> Self {
        Self {
            pos_ned_m: Vec3::significant(pos_ned_m, SIGMA_SIG),
            vel_ned_mps: Vec3::significant(vel_ned_mps, SIGMA_SIG),
            attitude_rad: Vec3::significant(attitude_rad, SIGMA_SIG),
            accel_bias_frd_mps2: None,
            gyro_bias_frd_radps: None,
        }
    }

    pub fn with_biases(
        mut self,
        accel_frd_mps2: &Vector3<f64>,
        gyro_frd_radps: &Vector3<f64>,
    ) -> Self {
        self.accel_bias_frd_mps2 = Some(Vec3::significant(accel_frd_mps2, SIGMA_SIG));
        self.gyro_bias_frd_radps = Some(Vec3::significant(gyro_frd_radps, SIGMA_SIG));
        self
    }

    /// From the ES-EKF's `sqrt(diag(P))`.
    pub fn from_eskf(s: &ErrorSigmas) -> Self {
        Self::new(&s.pos_ned_m, &s.vel_ned_mps, &s.attitude_rad)
            .with_biases(&s.accel_bias_frd_mps2, &s.gyro_bias_frd_radps)
    }

    fn schema() -> Value {
        schema::object(
            "",
            "1-sigma uncertainty: sqrt of the covariance diagonal",
            vec![
                ("pos_ned_m", Vec3::schema("position sigma, NED, m")),
                ("vel_ned_mps", Vec3::schema("velocity sigma, NED, m/s")),
                (
                    "attitude_rad",
                    Vec3::schema("attitude error sigma, body axes, rad"),
                ),
                (
                    "accel_bias_frd_mps2",
                    Vec3::schema("accelerometer bias sigma, m/s^2"),
                ),
                (
                    "gyro_bias_frd_radps",
                    Vec3::schema("gyro bias sigma, rad/s"),
                ),
            ],
            &["pos_ned_m", "vel_ned_mps", "attitude_rad"],
        )
    }
}

/// The estimator's output (`/estimator/state`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct EstimatorStateRecord {
    /// The estimate is valid for control.
    pub valid: bool,
    pub pos_ned_m: Vec3,
    pub vel_ned_mps: Vec3,
    /// Body FRD to NED.
    pub attitude: Quat,
    pub euler_deg: EulerDeg,
    pub rates_frd_radps: Vec3,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub accel_bias_frd_mps2: Option<Vec3>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gyro_bias_frd_radps: Option<Vec3>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sigma: Option<StateSigmas>,
}

impl EstimatorStateRecord {
    pub fn from_nav(nav: &NavState, valid: bool) -> Self {
        Self {
            valid,
            pos_ned_m: Vec3::rounded(&nav.pos_ned_m, POS_DP),
            vel_ned_mps: Vec3::rounded(&nav.vel_ned_mps, VEL_DP),
            attitude: Quat::from_unit(&nav.attitude),
            euler_deg: EulerDeg::from_unit(&nav.attitude),
            rates_frd_radps: Vec3::rounded(&nav.rates_frd_radps, RATE_DP),
            accel_bias_frd_mps2: None,
            gyro_bias_frd_radps: None,
            sigma: None,
        }
    }

    pub fn with_biases(
        mut self,
        accel_frd_mps2: &Vector3<f64>,
        gyro_frd_radps: &Vector3<f64>,
    ) -> Self {
        self.accel_bias_frd_mps2 = Some(Vec3::rounded(accel_frd_mps2, 6));
        self.gyro_bias_frd_radps = Some(Vec3::rounded(gyro_frd_radps, 7));
        self
    }

    pub fn with_sigma(mut self, sigma: StateSigmas) -> Self {
        self.sigma = Some(sigma);
        self
    }
}

log_schema!(
    protobuf EstimatorStateRecord,
    "autopilot.EstimatorState",
    schema::object(
        "autopilot.EstimatorState",
        "estimated vehicle state and its uncertainty",
        vec![
            (
                "valid",
                schema::boolean("the estimate is valid for control")
            ),
            (
                "pos_ned_m",
                Vec3::schema("position relative to home, NED, m")
            ),
            ("vel_ned_mps", Vec3::schema("velocity, NED, m/s")),
            ("attitude", Quat::schema("body FRD to NED")),
            (
                "euler_deg",
                EulerDeg::schema("attitude as ZYX Euler angles, deg")
            ),
            ("rates_frd_radps", Vec3::schema("body rates, FRD, rad/s")),
            (
                "accel_bias_frd_mps2",
                Vec3::schema("accelerometer bias, FRD, m/s^2")
            ),
            ("gyro_bias_frd_radps", Vec3::schema("gyro bias, FRD, rad/s")),
            ("sigma", StateSigmas::schema()),
        ],
        &[
            "valid",
            "pos_ned_m",
            "vel_ned_mps",
            "attitude",
            "euler_deg",
            "rates_frd_radps"
        ],
    )
);

/// One fusion of one aiding measurement (`/estimator/innovations/<sensor>`). Units of the
/// per-axis arrays are the measurement's: `gps_pos` m (N, E, D), `gps_vel` m/s (N, E, D),
/// `baro` m (height), `mag` rad (heading fusion) or gauss (body FRD, 3-axis field fusion),
/// `drag` m/s^2 (body x, y specific force).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct InnovationRecord {
    /// Measurement minus prediction, per axis.
    pub innovation: Vec<f64>,
    /// Innovation variance `H P H^T + R` per axis, units squared.
    pub innovation_variance: Vec<f64>,
    /// Largest `innovation^2 / (gate^2 variance)` over the axes; above 1 rejects. Absent when
    /// the fusion failed before gating.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub test_ratio: Option<f64>,
    /// Passed the gate and was fused.
    pub accepted: bool,
    /// Why the measurement could not be fused at all (not a gate rejection).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
}

impl InnovationRecord {
    pub fn new(innovation: &[f64], variance: &[f64], test_ratio: f64, accepted: bool) -> Self {
        Self {
            innovation: innovation.iter().map(|&x| round_sig(x, SIG)).collect(),
            innovation_variance: variance.iter().map(|&x| round_sig(x, SIG)).collect(),
            test_ratio: Some(round_sig(test_ratio, SIG)),
            accepted,
            error: None,
        }
    }

    /// A measurement that could not be fused (non-finite, outside the history, ...).
    pub fn failed(error: impl std::fmt::Display) -> Self {
        Self {
            innovation: Vec::new(),
            innovation_variance: Vec::new(),
            test_ratio: None,
            accepted: false,
            error: Some(error.to_string()),
        }
    }

    /// From the ES-EKF's diagnostics of one fusion.
    pub fn from_report<const N: usize>(r: &FusionReport<N>) -> Self {
        Self::new(
            r.innovation.as_slice(),
            r.innovation_variance.as_slice(),
            r.test_ratio,
            r.accepted,
        )
    }

    /// Gated out (a rejection), as opposed to accepted or failed.
    pub fn rejected(&self) -> bool {
        !self.accepted && self.error.is_none()
    }
}

log_schema!(
    protobuf InnovationRecord,
    "autopilot.Innovation",
    schema::object(
        "autopilot.Innovation",
        "one fusion's innovation, variance, test ratio and outcome (units: the measurement's)",
        vec![
            (
                "innovation",
                schema::array(schema::number("per axis"), "measurement minus prediction")
            ),
            (
                "innovation_variance",
                schema::array(schema::number("per axis"), "H P H^T + R, units squared")
            ),
            (
                "test_ratio",
                schema::number("innovation^2 / (gate^2 variance), max over axes; > 1 rejects")
            ),
            ("accepted", schema::boolean("passed the gate and was fused")),
            ("error", schema::string("why it could not be fused at all")),
        ],
        &["innovation", "innovation_variance", "accepted"],
    )
);

/// One stereo frame's fusion (`/estimator/vision`): how many features were offered, fused,
/// gated and skipped, the innovations' size and consistency, and how long the features had
/// been tracked.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct VisionRecord {
    /// Image time, simulation us (the log time is the fusion's, a latency later).
    pub image_time_us: u64,
    pub features: u32,
    pub fused: u32,
    pub rejected: u32,
    pub skipped: u32,
    pub max_test_ratio: f64,
    pub innovation_rms_px: f64,
    /// Mean over fused features of sum(nu^2 / S) over their four coordinates (about 4).
    pub mean_nis: f64,
    /// Mean length of this frame's feature tracks (consecutive frames each id has been seen).
    pub mean_track_frames: f64,
    /// Tracks that ended with this frame, counted per length bin: 1, 2, 3-4, 5-8, 9-16,
    /// 17-32, 33-64, more frames.
    pub ended_tracks: Vec<u32>,
}

impl VisionRecord {
    pub fn from_step(v: &crate::estimation::eskf::frontend::VisionStep) -> Self {
        let r = &v.report;
        Self {
            image_time_us: v.image_time_us,
            features: r.features,
            fused: r.fused,
            rejected: r.rejected,
            skipped: r.skipped,
            max_test_ratio: round_sig(r.max_test_ratio, SIG),
            innovation_rms_px: round_sig(r.innovation_rms_px, SIG),
            mean_nis: round_sig(r.mean_nis, SIG),
            mean_track_frames: round_sig(v.mean_track_frames, SIG),
            ended_tracks: v.ended_tracks.to_vec(),
        }
    }
}

log_schema!(
    protobuf VisionRecord,
    "autopilot.Vision",
    schema::object(
        "autopilot.Vision",
        "one stereo frame's fusion: features offered, fused, gated, skipped; innovations; tracks",
        vec![
            ("image_time_us", schema::unsigned("image time, simulation us")),
            ("features", schema::unsigned("features offered")),
            ("fused", schema::unsigned("features fused")),
            ("rejected", schema::unsigned("features gated out (test ratio > 1)")),
            (
                "skipped",
                schema::unsigned("features skipped (unknown landmark, predicted behind)")
            ),
            ("max_test_ratio", schema::number("largest test ratio of the frame")),
            ("innovation_rms_px", schema::number("RMS innovation of the fused features, px")),
            (
                "mean_nis",
                schema::number("mean normalised innovation squared per feature (about 4)")
            ),
            (
                "mean_track_frames",
                schema::number("mean track length of the frame's features, frames")
            ),
            (
                "ended_tracks",
                schema::array(
                    schema::unsigned("tracks"),
                    "tracks ended with this frame per length bin: 1, 2, 3-4, 5-8, 9-16, 17-32, 33-64, more frames"
                )
            ),
        ],
        &["image_time_us", "features", "fused", "rejected", "skipped"],
    )
);

// ---------------------------------------------------------------------------------------------
// Setpoints and actuators

/// Navigation's request to the position controller (`/setpoint/position`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PositionSetpointRecord {
    pub pos_ned_m: Vec3,
    pub vel_ff_ned_mps: Vec3,
    pub acc_ff_ned_mps2: Vec3,
    pub yaw_deg: f64,
    /// Vertical speed (down positive) tracked instead of the vertical position, m/s.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub climb_override_mps: Option<f64>,
    /// Whether this setpoint counts in the tracking score (false during a step's settling
    /// transient and the landing descent, as in the autopilot's own score). Absent: it counts.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub scored: Option<bool>,
}

impl PositionSetpointRecord {
    pub fn new(s: &PositionSetpoint) -> Self {
        Self {
            pos_ned_m: Vec3::rounded(&s.pos_ned_m, POS_DP),
            vel_ff_ned_mps: Vec3::rounded(&s.vel_ff_ned_mps, VEL_DP),
            acc_ff_ned_mps2: Vec3::rounded(&s.acc_ff_ned_mps2, VEL_DP),
            yaw_deg: round_dp(s.yaw_rad.to_degrees(), DEG_DP),
            climb_override_mps: s.climb_override_mps.map(|v| round_dp(v, VEL_DP)),
            scored: None,
        }
    }

    pub fn with_scored(self, scored: bool) -> Self {
        Self {
            scored: Some(scored),
            ..self
        }
    }

    /// Counts in the tracking score.
    pub fn is_scored(&self) -> bool {
        self.scored.unwrap_or(true)
    }
}

log_schema!(
    protobuf PositionSetpointRecord,
    "autopilot.PositionSetpoint",
    schema::object(
        "autopilot.PositionSetpoint",
        "position setpoint with trajectory feed-forward",
        vec![
            ("pos_ned_m", Vec3::schema("position, NED, m")),
            (
                "vel_ff_ned_mps",
                Vec3::schema("feed-forward velocity, NED, m/s")
            ),
            (
                "acc_ff_ned_mps2",
                Vec3::schema("feed-forward acceleration, NED, m/s^2")
            ),
            ("yaw_deg", schema::number("heading, deg from north")),
            (
                "climb_override_mps",
                schema::number("vertical speed tracked instead of height (down positive), m/s")
            ),
            (
                "scored",
                schema::boolean("counts in the tracking score (absent: true)")
            ),
        ],
        &["pos_ned_m", "vel_ff_ned_mps", "acc_ff_ned_mps2", "yaw_deg"],
    )
);

/// The velocity loop's reference and the acceleration it demands (`/setpoint/velocity`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct VelocitySetpointRecord {
    pub vel_ned_mps: Vec3,
    /// Demanded acceleration before the tilt and thrust limits.
    pub acc_ned_mps2: Vec3,
}

impl VelocitySetpointRecord {
    pub fn new(s: &VelocitySetpoint) -> Self {
        Self {
            vel_ned_mps: Vec3::rounded(&s.vel_ned_mps, VEL_DP),
            acc_ned_mps2: Vec3::rounded(&s.acc_ned_mps2, VEL_DP),
        }
    }
}

log_schema!(
    protobuf VelocitySetpointRecord,
    "autopilot.VelocitySetpoint",
    schema::object(
        "autopilot.VelocitySetpoint",
        "velocity setpoint of the position loop and the acceleration the velocity loop demands",
        vec![
            ("vel_ned_mps", Vec3::schema("velocity setpoint, NED, m/s")),
            (
                "acc_ned_mps2",
                Vec3::schema("demanded acceleration before the limits, NED, m/s^2")
            ),
        ],
        &["vel_ned_mps", "acc_ned_mps2"],
    )
);

/// The position loop's output (`/setpoint/attitude`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct AttitudeSetpointRecord {
    /// Desired body FRD to NED.
    pub attitude: Quat,
    pub euler_deg: EulerDeg,
    /// Collective thrust along body -z, N.
    pub thrust_n: f64,
}

impl AttitudeSetpointRecord {
    pub fn new(s: &AttitudeSetpoint) -> Self {
        Self {
            attitude: Quat::from_unit(&s.attitude),
            euler_deg: EulerDeg::from_unit(&s.attitude),
            thrust_n: round_dp(s.thrust_n, FORCE_DP),
        }
    }
}

log_schema!(
    protobuf AttitudeSetpointRecord,
    "autopilot.AttitudeSetpoint",
    schema::object(
        "autopilot.AttitudeSetpoint",
        "desired attitude and collective thrust",
        vec![
            ("attitude", Quat::schema("desired body FRD to NED")),
            (
                "euler_deg",
                EulerDeg::schema("desired ZYX Euler angles, deg")
            ),
            (
                "thrust_n",
                schema::number("collective thrust along body -z, N")
            ),
        ],
        &["attitude", "euler_deg", "thrust_n"],
    )
);

/// The attitude loop's output (`/setpoint/rates`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RateSetpointRecord {
    pub rates_frd_radps: Vec3,
}

impl RateSetpointRecord {
    pub fn new(s: &RateSetpoint) -> Self {
        Self {
            rates_frd_radps: Vec3::rounded(&s.rates_frd_radps, RATE_DP),
        }
    }
}

log_schema!(
    protobuf RateSetpointRecord,
    "autopilot.RateSetpoint",
    schema::object(
        "autopilot.RateSetpoint",
        "desired body rates",
        vec![("rates_frd_radps", Vec3::schema("body rates, FRD, rad/s"))],
        &["rates_frd_radps"],
    )
);

/// The wrench asked of the mixer (`/control/thrust_torque`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ThrustTorqueRecord {
    pub thrust_n: f64,
    pub torque_frd_nm: Vec3,
}

impl ThrustTorqueRecord {
    pub fn new(w: &ThrustTorque) -> Self {
        Self {
            thrust_n: round_dp(w.thrust_n, FORCE_DP),
            torque_frd_nm: Vec3::rounded(&w.torque_frd_nm, TORQUE_DP),
        }
    }
}

log_schema!(
    protobuf ThrustTorqueRecord,
    "autopilot.ThrustTorque",
    schema::object(
        "autopilot.ThrustTorque",
        "collective thrust and body torque asked of the mixer",
        vec![
            (
                "thrust_n",
                schema::number("collective thrust along body -z, N")
            ),
            ("torque_frd_nm", Vec3::schema("body torque, FRD, N m")),
        ],
        &["thrust_n", "torque_frd_nm"],
    )
);

/// The mixer's output (`/actuators/motors`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MotorsRecord {
    /// Normalised commands 0..1 in wire (PX4) motor order.
    pub motors: Vec<f64>,
    /// Some motor hit a limit.
    pub saturated: bool,
    /// Fraction of the requested yaw torque delivered (1 = all).
    pub yaw_fraction: f64,
}

impl MotorsRecord {
    pub fn new(m: &MotorCommands) -> Self {
        Self {
            motors: m.motors.iter().map(|&u| round_dp(u, MOTOR_DP)).collect(),
            saturated: m.saturated,
            yaw_fraction: round_dp(m.yaw_fraction, 4),
        }
    }
}

log_schema!(
    protobuf MotorsRecord,
    "autopilot.Motors",
    schema::object(
        "autopilot.Motors",
        "motor commands and mixer saturation",
        vec![
            (
                "motors",
                schema::array(schema::number("0..1"), "commands in wire (PX4) motor order")
            ),
            ("saturated", schema::boolean("some motor hit a limit")),
            (
                "yaw_fraction",
                schema::number("fraction of the requested yaw torque delivered")
            ),
        ],
        &["motors", "saturated", "yaw_fraction"],
    )
);

// ---------------------------------------------------------------------------------------------
// Vehicle, mission, navigation

/// Flight mode and arming (`/vehicle/status`): logged on every change (and may be repeated).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct VehicleStatusRecord {
    /// Flight mode name, e.g. `"takeoff"`, `"mission"`, `"rtl"`, `"land"`.
    pub mode: String,
    /// Motors armed.
    pub armed: bool,
    /// Commander state, e.g. `"waiting"`, `"flying"`, `"landed"`.
    pub flight_status: String,
    /// Where the control state comes from, e.g. `"eskf"`, `"truth"`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub state_source: Option<String>,
}

log_schema!(derived VehicleStatusRecord, "autopilot.VehicleStatus");

/// Where the mission is (`/mission/progress`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct MissionProgressRecord {
    /// Index of the current item.
    pub current_seq: u32,
    /// Items in the mission.
    pub total_items: u32,
    /// Kind of the current item, e.g. `"waypoint"`.
    pub item: String,
    /// Target of the current item, NED, m.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub target_ned_m: Option<Vec3>,
    /// Distance to the target, m.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub distance_to_target_m: Option<f64>,
}

log_schema!(derived MissionProgressRecord, "autopilot.MissionProgress");

/// What happened to a mission item.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum MissionEventKind {
    /// A mission was uploaded or replaced.
    Loaded,
    /// The item became current.
    Started,
    /// Its target was reached (acceptance radius, hold time done).
    Reached,
    /// The item was passed over without being reached.
    Skipped,
    /// The last item finished.
    Completed,
    /// The mission was stopped before its end.
    Aborted,
    /// Any kind this build does not know (read side only: never written, not in the schema).
    #[serde(other)]
    #[schemars(skip)]
    Other,
}

/// One mission item event (`/mission/events`): an item started, was reached, skipped, ...
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct MissionEventRecord {
    /// Item index.
    pub seq: u32,
    /// What happened.
    pub event: MissionEventKind,
    /// Kind of the item, e.g. `"waypoint"`, `"takeoff"`, `"land"`.
    pub item: String,
    /// Target of the item, NED, m.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub target_ned_m: Option<Vec3>,
    /// Free text.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub detail: Option<String>,
}

log_schema!(derived MissionEventRecord, "autopilot.MissionEvent");

/// Deviation from the current mission leg (`/navigation/cross_track`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CrossTrackRecord {
    /// Horizontal distance from the leg line, positive right of the direction of travel, m.
    pub cross_track_m: f64,
    /// Vertical deviation from the leg, positive below it (NED down), m.
    pub vertical_m: f64,
    /// Progress along the leg from its start, m.
    pub along_track_m: f64,
    pub leg_length_m: f64,
    /// Mission items the leg joins.
    pub from_seq: u32,
    pub to_seq: u32,
    /// Seed 1's dZ: the same horizontal distance signed the paper's way, + LEFT of travel, m.
    #[serde(default)]
    pub dz_m: f64,
    /// Distance of the TRUE position from the whole planned path (what the launcher's
    /// `max_cross_track_m` / `rms_cross_track_m` score), m; absent without ground truth or
    /// outside a waypoint run.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub path_deviation_m: Option<f64>,
}

impl CrossTrackRecord {
    /// Deviation of `pos_ned_m` from the leg `from -> to` (NED, m).
    pub fn from_leg(
        from_ned_m: &Vector3<f64>,
        to_ned_m: &Vector3<f64>,
        pos_ned_m: &Vector3<f64>,
        from_seq: u32,
        to_seq: u32,
    ) -> Self {
        let leg = to_ned_m - from_ned_m;
        let rel = pos_ned_m - from_ned_m;
        let horiz = nalgebra::Vector2::new(leg.x, leg.y);
        let len_h = horiz.norm();
        let (cross, along) = if len_h > 1e-6 {
            let u = horiz / len_h;
            // Right of travel in NED: (north, east) x direction -> (-u.y, u.x) points right.
            let right = nalgebra::Vector2::new(-u.y, u.x);
            let r = nalgebra::Vector2::new(rel.x, rel.y);
            (r.dot(&right), r.dot(&u))
        } else {
            (nalgebra::Vector2::new(rel.x, rel.y).norm(), 0.0)
        };
        // Progress along the leg: horizontal for a leg that goes somewhere, vertical for a climb
        // or a descent (so being on a vertical leg is no vertical deviation).
        let (frac, along) = if len_h > 1e-6 {
            ((along / len_h).clamp(0.0, 1.0), along)
        } else if leg.z.abs() > 1e-6 {
            let f = (rel.z / leg.z).clamp(0.0, 1.0);
            (f, rel.z * leg.z.signum())
        } else {
            (0.0, along)
        };
        let path_d = from_ned_m.z + frac * leg.z;
        Self {
            cross_track_m: round_dp(cross, POS_DP),
            vertical_m: round_dp(pos_ned_m.z - path_d, POS_DP),
            along_track_m: round_dp(along, POS_DP),
            leg_length_m: round_dp(leg.norm(), POS_DP),
            from_seq,
            to_seq,
            dz_m: round_dp(-cross, POS_DP),
            path_deviation_m: None,
        }
    }

    /// The commander's deviation from the waypoint run being flown (its dZ is the guidance's
    /// own, from the estimate), with the true position's distance from the planned path.
    pub fn from_commander(
        c: &crate::navigation::mission::CrossTrack,
        true_deviation_m: Option<f64>,
    ) -> Self {
        Self {
            cross_track_m: round_dp(-c.dz_m, POS_DP),
            vertical_m: round_dp(c.vertical_m, POS_DP),
            along_track_m: round_dp(c.along_track_m, POS_DP),
            leg_length_m: round_dp((c.leg_to_ned_m - c.leg_from_ned_m).norm(), POS_DP),
            from_seq: u32::from(c.from_seq),
            to_seq: u32::from(c.target_seq),
            dz_m: round_dp(c.dz_m, POS_DP),
            path_deviation_m: true_deviation_m.map(|d| round_dp(d, POS_DP)),
        }
    }
}

log_schema!(
    protobuf CrossTrackRecord,
    "autopilot.CrossTrack",
    schema::object(
        "autopilot.CrossTrack",
        "deviation from the current mission leg",
        vec![
            (
                "cross_track_m",
                schema::number("horizontal distance from the leg, + right of travel, m")
            ),
            (
                "vertical_m",
                schema::number("vertical deviation, + below the leg, m")
            ),
            ("along_track_m", schema::number("progress along the leg, m")),
            ("leg_length_m", schema::number("leg length, m")),
            ("from_seq", schema::unsigned("item the leg starts at")),
            ("to_seq", schema::unsigned("item the leg ends at")),
            (
                "dz_m",
                schema::number(
                    "seed 1's dZ: horizontal distance from the leg, + left of travel, m"
                )
            ),
            (
                "path_deviation_m",
                schema::number("true position's distance from the planned path, m")
            ),
        ],
        &[
            "cross_track_m",
            "vertical_m",
            "along_track_m",
            "leg_length_m",
            "from_seq",
            "to_seq",
            "dz_m"
        ],
    )
);

/// A failsafe triggered or cleared (`/vehicle/failsafe`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct FailsafeRecord {
    /// What tripped, e.g. `"gps_lost"`, `"gcs_lost"`, `"geofence"`, `"estimator_invalid"`.
    pub kind: String,
    /// What the vehicle does about it, e.g. `"rtl"`, `"land"`, `"hold"`, `"none"`.
    pub action: String,
    /// Triggered (true) or cleared (false).
    pub active: bool,
    /// Free text (may be empty).
    #[serde(default)]
    pub detail: String,
}

log_schema!(derived FailsafeRecord, "autopilot.Failsafe");

/// The battery as the simulator reads it (`/battery`, at its rate, 10 Hz by default).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct BatteryRecord {
    /// Terminal voltage under the present load, V.
    pub voltage_v: f64,
    /// Current drawn, A.
    pub current_a: f64,
    /// Charge drawn since the start, mAh.
    pub consumed_mah: f64,
    /// Charge left, 0..1.
    pub remaining: f64,
    /// Series cells.
    pub cells: u8,
}

impl BatteryRecord {
    pub fn new(b: &link::battery::BatteryReading) -> Self {
        Self {
            voltage_v: b.voltage_v,
            current_a: b.current_a,
            consumed_mah: b.consumed_mah,
            remaining: b.remaining,
            cells: b.cells,
        }
    }
}

log_schema!(derived BatteryRecord, "autopilot.Battery");

/// A ground-station command and the autopilot's answer (`/gcs/commands`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct GcsCommandRecord {
    /// Command name, e.g. `"MAV_CMD_NAV_TAKEOFF"`, `"SET_MODE"`, `"MISSION_UPLOAD"`.
    pub command: String,
    /// MAVLink command id, when it is a COMMAND_LONG/INT.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub command_id: Option<u32>,
    /// Command parameters (left out when there are none).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub params: Vec<f64>,
    /// Sender's MAVLink system id.
    pub source_system: u8,
    /// Sender's MAVLink component id.
    pub source_component: u8,
    /// The answer, e.g. `"ACCEPTED"`, `"DENIED"`, `"UNSUPPORTED"`.
    pub result: String,
    /// The ground-station link it came in on, e.g. `"udp:14550"`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub link: Option<String>,
    /// Free text.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub detail: Option<String>,
}

log_schema!(derived GcsCommandRecord, "autopilot.GcsCommand");

/// Why a parameter is logged.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum ParameterReason {
    /// Its value at start.
    Initial,
    /// Changed during the flight.
    Changed,
    /// Any reason this build does not know (read side only: never written, not in the schema).
    #[serde(other)]
    #[schemars(skip)]
    Other,
}

/// One parameter value (`/parameters`): all at start, then each change.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct ParameterRecord {
    /// MAVLink parameter name.
    pub name: String,
    /// Value.
    pub value: f64,
    /// Value before the change.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub previous: Option<f64>,
    /// Why it is logged.
    pub reason: ParameterReason,
    /// Who changed it, e.g. `"gcs 255/190"`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub source: Option<String>,
}

log_schema!(derived ParameterRecord, "autopilot.Parameter");

/// The simulator's ground truth (`/truth/state`): scoring and review only.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TruthStateRecord {
    pub pos_ned_m: Vec3,
    pub vel_ned_mps: Vec3,
    /// Body FRD to NED.
    pub attitude: Quat,
    pub euler_deg: EulerDeg,
    pub rates_frd_radps: Vec3,
    pub accel_frd_mps2: Vec3,
    pub lat_deg: f64,
    pub lon_deg: f64,
    pub alt_amsl_m: f64,
    /// Kinematic acceleration, NED (HIL_STATE_QUATERNION's xacc..zacc as PX4 reads them).
    #[serde(default)]
    pub accel_ned_mps2: Vec3,
}

impl TruthStateRecord {
    pub fn new(t: &TruthState, frame: &LocalFrame) -> Self {
        Self {
            pos_ned_m: Vec3::rounded(&frame.to_ned(&t.position), POS_DP),
            vel_ned_mps: Vec3::rounded(&t.vel_ned_mps, VEL_DP),
            attitude: Quat::from_unit(&t.attitude),
            euler_deg: EulerDeg::from_unit(&t.attitude),
            rates_frd_radps: Vec3::rounded(&t.rates_frd_radps, RATE_DP),
            accel_frd_mps2: Vec3::rounded(&t.specific_force_frd(), 4),
            lat_deg: round_dp(t.position.lat_deg, LATLON_DP),
            lon_deg: round_dp(t.position.lon_deg, LATLON_DP),
            alt_amsl_m: round_dp(t.position.alt_amsl_m, POS_DP),
            accel_ned_mps2: Vec3::rounded(&t.accel_ned_mps2, 4),
        }
    }
}

log_schema!(
    protobuf TruthStateRecord,
    "autopilot.TruthState",
    schema::object(
        "autopilot.TruthState",
        "the simulator's ground truth (HIL_STATE_QUATERNION)",
        vec![
            (
                "pos_ned_m",
                Vec3::schema("position relative to home, NED, m")
            ),
            ("vel_ned_mps", Vec3::schema("velocity, NED, m/s")),
            ("attitude", Quat::schema("body FRD to NED")),
            ("euler_deg", EulerDeg::schema("ZYX Euler angles, deg")),
            ("rates_frd_radps", Vec3::schema("body rates, FRD, rad/s")),
            (
                "accel_frd_mps2",
                Vec3::schema("specific force, body FRD, m/s^2")
            ),
            ("lat_deg", schema::double("latitude, deg")),
            ("lon_deg", schema::double("longitude, deg")),
            ("alt_amsl_m", schema::number("altitude AMSL, m")),
            (
                "accel_ned_mps2",
                Vec3::schema("kinematic acceleration, NED, m/s^2")
            ),
        ],
        &[
            "pos_ned_m",
            "vel_ned_mps",
            "attitude",
            "euler_deg",
            "rates_frd_radps",
            "accel_frd_mps2",
            "lat_deg",
            "lon_deg",
            "alt_amsl_m"
        ],
    )
);

#[cfg(test)]
mod tests {
    use super::*;
    use crate::log::schema::assert_holds_to_schema as holds_to_schema;

    #[test]
    fn rounding_prints_short_decimals() {
        assert_eq!(
            serde_json::to_string(&round_dp(0.1 + 0.2, 4)).unwrap(),
            "0.3"
        );
        assert_eq!(round_sig(123_456.0, 3), 123_000.0);
        assert_eq!(
            serde_json::to_string(&round_sig(0.000_123_456, 3)).unwrap(),
            "0.000123"
        );
        assert_eq!(round_sig(0.0, 3), 0.0);
    }

    /// The table-based exponent agrees with `floor(log10)` over the range it covers and
    /// beyond (away from the exact powers, where `log10` itself may round either way).
    #[test]
    fn the_decimal_exponent_matches_log10() {
        let mut a = 3.7e-15;
        while a < 1e25 {
            for x in [a, a * 1.0001, a * 0.9999] {
                assert_eq!(decimal_exponent(x), x.log10().floor() as i32, "{x:e}");
            }
            a *= 1.37;
        }
        for (i, p) in POW10.iter().enumerate() {
            assert_eq!(decimal_exponent(*p), i as i32, "1e{i}");
        }
        assert_eq!(round_sig(-0.012_345_6, 3), -0.0123);
        assert_eq!(round_sig(98_765.4, 2), 99_000.0);
    }

    fn baro_sample() -> BaroSample {
        BaroSample {
            abs_pressure_hpa: 1013.25,
            pressure_alt_m: 10.0,
            temperature_c: 15.0,
        }
    }

    #[test]
    fn every_record_matches_its_schema() {
        let q = UnitQuaternion::from_euler_angles(0.1, -0.2, 2.0);
        let nav = NavState {
            time_us: 1,
            pos_ned_m: Vector3::new(1.0, 2.0, -3.0),
            vel_ned_mps: Vector3::new(0.1, 0.2, 0.3),
            attitude: q,
            rates_frd_radps: Vector3::new(0.01, 0.02, 0.03),
        };
        let v = Vector3::new(0.1, 0.2, 0.3);
        let full = EstimatorStateRecord::from_nav(&nav, true)
            .with_biases(&v, &v)
            .with_sigma(StateSigmas::new(&v, &v, &v).with_biases(&v, &v));
        holds_to_schema(&full);
        holds_to_schema(&EstimatorStateRecord::from_nav(&nav, false));
        let frame = SensorFrame {
            time_us: 8000,
            accel_frd_mps2: v,
            gyro_frd_radps: v,
            mag_frd_gauss: None,
            baro: None,
        };
        let mut batch = ImuBatchRecord::default();
        batch.push(ImuSample::from_frame(&frame, 0));
        batch.push(ImuSample::from_frame(&frame, 4000));
        holds_to_schema(&batch);
        holds_to_schema(&MagRecord::new(&v));
        let mut baros = SampleBatcher::new(2);
        assert!(baros
            .push(20_000, BaroRecord::new(&baro_sample()))
            .is_none());
        let (t, batch) = baros.push(40_000, BaroRecord::new(&baro_sample())).unwrap();
        assert_eq!(
            (t, batch.t_offset_us.as_slice()),
            (20_000, &[0, 20_000][..])
        );
        holds_to_schema(&batch);
        let mut mags = SampleBatcher::new(5);
        assert!(mags.push(20_000, MagRecord::new(&v)).is_none());
        let (_, batch) = mags.take().unwrap();
        holds_to_schema(&batch);
        holds_to_schema(&BaroRecord {
            pressure_hpa: 1013.25,
            pressure_alt_m: 10.0,
            temperature_c: 15.0,
        });
        holds_to_schema(&InnovationRecord::new(
            &[0.1, 0.2, 0.3],
            &[1.0, 1.0, 2.0],
            0.5,
            true,
        ));
        holds_to_schema(&InnovationRecord::failed("not finite"));
        let sp = PositionSetpoint::hold(Vector3::new(1.0, 2.0, -3.0), 0.5);
        holds_to_schema(&PositionSetpointRecord::new(&sp));
        holds_to_schema(&PositionSetpointRecord::new(&PositionSetpoint {
            climb_override_mps: Some(0.5),
            acceleration_only: [false; 3],
            ..sp
        }));
        holds_to_schema(&AttitudeSetpointRecord::new(&AttitudeSetpoint {
            attitude: q,
            thrust_n: 9.8,
        }));
        holds_to_schema(&RateSetpointRecord::new(&RateSetpoint {
            rates_frd_radps: v,
        }));
        holds_to_schema(&ThrustTorqueRecord::new(&ThrustTorque {
            torque_frd_nm: v,
            thrust_n: 9.8,
        }));
        holds_to_schema(&MotorsRecord::new(&MotorCommands::OFF));
        holds_to_schema(&VehicleStatusRecord {
            mode: "mission".into(),
            armed: true,
            flight_status: "flying".into(),
            state_source: Some("eskf".into()),
        });
        holds_to_schema(&MissionProgressRecord {
            current_seq: 1,
            total_items: 4,
            item: "waypoint".into(),
            target_ned_m: Some(Vec3::new(1.0, 2.0, 3.0)),
            distance_to_target_m: Some(3.0),
        });
        holds_to_schema(&MissionEventRecord {
            seq: 1,
            event: MissionEventKind::Reached,
            item: "waypoint".into(),
            target_ned_m: None,
            detail: Some("within 0.5 m".into()),
        });
        holds_to_schema(&CrossTrackRecord::from_leg(
            &Vector3::zeros(),
            &Vector3::new(10.0, 0.0, 0.0),
            &Vector3::new(5.0, 1.0, 0.5),
            0,
            1,
        ));
        holds_to_schema(&FailsafeRecord {
            kind: "gps_lost".into(),
            action: "land".into(),
            active: true,
            detail: String::new(),
        });
        holds_to_schema(&GcsCommandRecord {
            command: "MAV_CMD_NAV_TAKEOFF".into(),
            command_id: Some(22),
            params: vec![0.0; 7],
            source_system: 255,
            source_component: 190,
            result: "ACCEPTED".into(),
            link: Some("udp:14550".into()),
            detail: None,
        });
        holds_to_schema(&VelocitySetpointRecord::new(&VelocitySetpoint {
            vel_ned_mps: v,
            acc_ned_mps2: v,
        }));
        holds_to_schema(&PositionSetpointRecord::new(&sp).with_scored(false));
        holds_to_schema(&ParameterRecord {
            name: "MPC_XY_VEL_MAX".into(),
            value: 5.0,
            previous: Some(4.0),
            reason: ParameterReason::Changed,
            source: None,
        });
    }

    #[test]
    fn estimator_diagnostics_convert() {
        let r = FusionReport::<3> {
            innovation: nalgebra::SVector::<f64, 3>::new(0.1, -0.2, 0.3),
            innovation_variance: nalgebra::SVector::<f64, 3>::new(0.25, 0.25, 0.64),
            test_ratio: 1.25,
            accepted: false,
        };
        let i = InnovationRecord::from_report(&r);
        assert_eq!(i.innovation, [0.1, -0.2, 0.3]);
        assert_eq!(i.innovation_variance, [0.25, 0.25, 0.64]);
        assert_eq!(
            (i.test_ratio, i.accepted, i.rejected()),
            (Some(1.25), false, true)
        );
        let v = Vector3::new(0.5, 0.5, 0.8);
        let s = StateSigmas::from_eskf(&ErrorSigmas {
            pos_ned_m: v,
            vel_ned_mps: v,
            attitude_rad: v,
            accel_bias_frd_mps2: v,
            gyro_bias_frd_radps: v,
        });
        assert_eq!(s.gyro_bias_frd_radps, Some(Vec3::new(0.5, 0.5, 0.8)));
    }

    #[test]
    fn imu_batches_hold_every_sample_in_order() {
        let mut b = ImuBatcher::new(3);
        let frame = |t: u64| SensorFrame {
            time_us: t,
            accel_frd_mps2: Vector3::new(t as f64, 0.0, 0.0),
            gyro_frd_radps: Vector3::zeros(),
            mag_frd_gauss: None,
            baro: None,
        };
        assert!(b.push(&frame(4000)).is_none());
        assert!(b.push(&frame(8000)).is_none());
        let (t, batch) = b.push(&frame(12_000)).unwrap();
        assert_eq!(t, 4000);
        let offsets: Vec<u32> = batch.samples().iter().map(|s| s.t_offset_us).collect();
        assert_eq!(offsets, [0, 4000, 8000]);
        assert!(b.push(&frame(16_000)).is_none());
        // Time going back closes the batch before the new sample.
        let (t, batch) = b.push(&frame(100)).unwrap();
        assert_eq!((t, batch.len()), (16_000, 1));
        let (t, batch) = b.take().unwrap();
        assert_eq!((t, batch.sample(0).unwrap().accel_frd_mps2.x), (100, 100.0));
        assert!(b.take().is_none());
    }

    #[test]
    fn cross_track_is_positive_right_of_travel_and_below() {
        // Flying north; east of the line is right of travel.
        let c = CrossTrackRecord::from_leg(
            &Vector3::new(0.0, 0.0, -5.0),
            &Vector3::new(10.0, 0.0, -5.0),
            &Vector3::new(4.0, 1.5, -4.0),
            0,
            1,
        );
        assert_eq!(c.cross_track_m, 1.5);
        assert_eq!(c.along_track_m, 4.0);
        assert_eq!(c.vertical_m, 1.0);
        // Climbing 5 m straight up: 0.2 m east of the line, 3 m up it, on it vertically.
        let c = CrossTrackRecord::from_leg(
            &Vector3::zeros(),
            &Vector3::new(0.0, 0.0, -5.0),
            &Vector3::new(0.0, 0.2, -3.0),
            0,
            1,
        );
        assert_eq!(
            (c.cross_track_m, c.vertical_m, c.along_track_m),
            (0.2, 0.0, 3.0)
        );
    }

    #[test]
    fn sensor_values_round_trip_exactly_through_json() {
        let frame = SensorFrame {
            time_us: 4000,
            accel_frd_mps2: Vector3::new(
                0.123_456_79_f32 as f64,
                -9.806_65_f32 as f64,
                1e-7_f32 as f64,
            ),
            gyro_frd_radps: Vector3::new(1.0e-3_f32 as f64, 3.3_f32 as f64, -0.7_f32 as f64),
            mag_frd_gauss: None,
            baro: None,
        };
        let rec = ImuSample::from_frame(&frame, 0);
        let back: ImuSample = serde_json::from_str(&serde_json::to_string(&rec).unwrap()).unwrap();
        assert_eq!(back.accel_frd_mps2.to_vector(), frame.accel_frd_mps2);
        assert_eq!(back.gyro_frd_radps.to_vector(), frame.gyro_frd_radps);
    }
}
