//! Every topic of the flight log, bound to its message type, with the rate it is kept at.
//!
//! A [`Topic<M>`] ties a topic name to one record type, so the recorder cannot write the wrong
//! type to a topic. `max_rate_hz` is the recorder's decimation for continuous signals (a sample
//! is kept when it opens a new `1/max_rate_hz` slot of simulation time; the 25 Hz slots are
//! aligned to t = 0, so truth, estimate and setpoints pair up exactly, and each 10 Hz or 5 Hz
//! group is shifted by a few frames, [`Topic::shifted_ms`], keeping its own topics paired).
//! Event topics (`None`) keep every message; raw sensors keep every sample. The rates
//! keep a flight under 2 MB per flight minute (see `tests/log_roundtrip.rs`); [`super::RecorderOptions::full_rate`]
//! turns decimation off.

use std::fmt;
use std::marker::PhantomData;

use super::foxglove::{FrameTransform, LocationFix, Log, PoseInFrame, SceneUpdate};
use super::records::*;

/// A topic name bound to its message type.
pub struct Topic<M> {
    /// Dense index of the topic, `0..COUNT` (the recorder's channel table).
    pub id: u8,
    pub name: &'static str,
    /// Decimation for continuous signals; `None` keeps every message.
    pub max_rate_hz: Option<f64>,
    /// Where the decimation's slots start, us after t = 0 (see [`Topic::shifted_ms`]).
    pub phase_us: u64,
    _message: PhantomData<fn(&M)>,
}

impl<M> Topic<M> {
    pub const fn new(id: u8, name: &'static str) -> Self {
        Self {
            id,
            name,
            max_rate_hz: None,
            phase_us: 0,
            _message: PhantomData,
        }
    }

    pub const fn at_most_hz(self, hz: f64) -> Self {
        Self {
            max_rate_hz: Some(hz),
            ..self
        }
    }

    /// Slots start `ms` after t = 0 instead of at it: the 10 Hz and 5 Hz topics are kept a few
    /// 250 Hz frames after the 25 Hz instants, so that no frame carries every decimated topic
    /// at once (a frame's logging must fit in the time the simulator takes for the next one).
    pub const fn shifted_ms(self, ms: u64) -> Self {
        Self {
            phase_us: ms * 1000,
            ..self
        }
    }
}

impl<M> Clone for Topic<M> {
    fn clone(&self) -> Self {
        *self
    }
}

impl<M> Copy for Topic<M> {}

impl<M> fmt::Debug for Topic<M> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "Topic({})", self.name)
    }
}

// Raw sensors, exactly as received, every sample.
/// Batched: see [`ImuBatchRecord`] and [`super::FlightRecorder::record_imu`].
pub const IMU: Topic<ImuBatchRecord> = Topic::new(0, "/sensors/imu");
pub const GPS: Topic<GpsRecord> = Topic::new(1, "/sensors/gps");
/// Batched: see [`SampleBatch`] and [`super::FlightRecorder::record_baro`].
pub const BARO: Topic<SampleBatch<BaroRecord>> = Topic::new(2, "/sensors/baro");
/// Batched: see [`SampleBatch`] and [`super::FlightRecorder::record_mag`].
pub const MAG: Topic<SampleBatch<MagRecord>> = Topic::new(3, "/sensors/mag");

// Estimator.
pub const ESTIMATOR_STATE: Topic<EstimatorStateRecord> =
    Topic::new(4, "/estimator/state").at_most_hz(25.0);
pub const INNOVATIONS_GPS_POS: Topic<InnovationRecord> =
    Topic::new(5, "/estimator/innovations/gps_pos");
pub const INNOVATIONS_GPS_VEL: Topic<InnovationRecord> =
    Topic::new(6, "/estimator/innovations/gps_vel");
/// Batched as the barometer's samples: see [`SampleBatch`] and
/// [`super::FlightRecorder::record_fusions`].
pub const INNOVATIONS_BARO: Topic<SampleBatch<InnovationRecord>> =
    Topic::new(7, "/estimator/innovations/baro");
/// Batched as the magnetometer's samples (heading and 3-axis field fusions alike).
pub const INNOVATIONS_MAG: Topic<SampleBatch<InnovationRecord>> =
    Topic::new(8, "/estimator/innovations/mag");
/// Rotor-drag fusion (specific force along body x and y explained by the air-relative velocity).
pub const INNOVATIONS_DRAG: Topic<InnovationRecord> = Topic::new(30, "/estimator/innovations/drag");
/// One message per stereo frame fused: see [`VisionRecord`].
pub const VISION: Topic<VisionRecord> = Topic::new(31, "/estimator/vision");

// Control cascade.
pub const SETPOINT_POSITION: Topic<PositionSetpointRecord> =
    Topic::new(9, "/setpoint/position").at_most_hz(25.0);
pub const SETPOINT_VELOCITY: Topic<VelocitySetpointRecord> =
    Topic::new(10, "/setpoint/velocity").at_most_hz(25.0);
pub const SETPOINT_ATTITUDE: Topic<AttitudeSetpointRecord> =
    Topic::new(11, "/setpoint/attitude").at_most_hz(25.0);
pub const SETPOINT_RATES: Topic<RateSetpointRecord> = Topic::new(12, "/setpoint/rates")
    .at_most_hz(10.0)
    .shifted_ms(12);
pub const THRUST_TORQUE: Topic<ThrustTorqueRecord> = Topic::new(13, "/control/thrust_torque")
    .at_most_hz(10.0)
    .shifted_ms(12);
pub const MOTORS: Topic<MotorsRecord> = Topic::new(14, "/actuators/motors").at_most_hz(25.0);

// Vehicle, mission, navigation, ground station.
pub const VEHICLE_STATUS: Topic<VehicleStatusRecord> = Topic::new(15, "/vehicle/status");
pub const FAILSAFE: Topic<FailsafeRecord> = Topic::new(16, "/vehicle/failsafe");
pub const MISSION_PROGRESS: Topic<MissionProgressRecord> = Topic::new(17, "/mission/progress")
    .at_most_hz(5.0)
    .shifted_ms(24);
pub const MISSION_EVENTS: Topic<MissionEventRecord> = Topic::new(18, "/mission/events");
pub const CROSS_TRACK: Topic<CrossTrackRecord> = Topic::new(19, "/navigation/cross_track")
    .at_most_hz(10.0)
    .shifted_ms(8);
pub const LOG: Topic<Log> = Topic::new(20, "/log");
pub const GCS_COMMANDS: Topic<GcsCommandRecord> = Topic::new(21, "/gcs/commands");
pub const PARAMETERS: Topic<ParameterRecord> = Topic::new(22, "/parameters");

// Ground truth.
pub const TRUTH: Topic<TruthStateRecord> = Topic::new(23, "/truth/state").at_most_hz(25.0);

// Foxglove's well-known schemas, for its Map and 3D panels.
pub const LOCATION: Topic<LocationFix> = Topic::new(24, "/location");
pub const LOCATION_ESTIMATE: Topic<LocationFix> = Topic::new(25, "/location/estimate")
    .at_most_hz(5.0)
    .shifted_ms(24);
pub const POSE_ESTIMATE: Topic<PoseInFrame> = Topic::new(26, "/pose/estimate")
    .at_most_hz(10.0)
    .shifted_ms(8);
pub const POSE_TRUTH: Topic<PoseInFrame> =
    Topic::new(27, "/pose/truth").at_most_hz(10.0).shifted_ms(8);
pub const TF: Topic<FrameTransform> = Topic::new(28, "/tf").at_most_hz(10.0).shifted_ms(8);
pub const SCENE_MISSION: Topic<SceneUpdate> = Topic::new(29, "/scene/mission");
/// The battery's readings.
pub const BATTERY: Topic<BatteryRecord> = Topic::new(32, "/battery");

/// Number of topics: every [`Topic::id`] is below it.
pub const COUNT: usize = 33;

/// Every topic name with its schema name, in the order above (for docs, checks and tests).
pub fn all() -> Vec<(&'static str, &'static str)> {
    all_with_encoding()
        .into_iter()
        .map(|(t, s, _)| (t, s))
        .collect()
}

/// The topics whose messages are protobuf (the others are JSON).
pub fn protobuf() -> Vec<&'static str> {
    all_with_encoding()
        .into_iter()
        .filter_map(|(t, _, p)| p.then_some(t))
        .collect()
}

/// Something done for every topic with its record type (Rust has no generic closures).
pub trait TopicVisitor {
    fn topic<M: super::schema::LogSchema>(&mut self, topic: Topic<M>);
}

/// Calls `v` for every topic, in the order above: the one list the per-topic loops share.
pub fn visit_all(v: &mut impl TopicVisitor) {
    v.topic(IMU);
    v.topic(GPS);
    v.topic(BARO);
    v.topic(MAG);
    v.topic(ESTIMATOR_STATE);
    v.topic(INNOVATIONS_GPS_POS);
    v.topic(INNOVATIONS_GPS_VEL);
    v.topic(INNOVATIONS_BARO);
    v.topic(INNOVATIONS_MAG);
    v.topic(INNOVATIONS_DRAG);
    v.topic(VISION);
    v.topic(SETPOINT_POSITION);
    v.topic(SETPOINT_VELOCITY);
    v.topic(SETPOINT_ATTITUDE);
    v.topic(SETPOINT_RATES);
    v.topic(THRUST_TORQUE);
    v.topic(MOTORS);
    v.topic(VEHICLE_STATUS);
    v.topic(FAILSAFE);
    v.topic(MISSION_PROGRESS);
    v.topic(MISSION_EVENTS);
    v.topic(CROSS_TRACK);
    v.topic(LOG);
    v.topic(GCS_COMMANDS);
    v.topic(PARAMETERS);
    v.topic(TRUTH);
    v.topic(LOCATION);
    v.topic(LOCATION_ESTIMATE);
    v.topic(POSE_ESTIMATE);
    v.topic(POSE_TRUTH);
    v.topic(TF);
    v.topic(SCENE_MISSION);
    v.topic(BATTERY);
}

/// Every topic name with its schema name and whether it is protobuf ([`LogSchema::PROTOBUF`]).
///
/// [`LogSchema::PROTOBUF`]: super::schema::LogSchema::PROTOBUF
pub fn all_with_encoding() -> Vec<(&'static str, &'static str, bool)> {
    struct Collect(Vec<(&'static str, &'static str, bool)>);
    impl TopicVisitor for Collect {
        fn topic<M: super::schema::LogSchema>(&mut self, t: Topic<M>) {
            self.0.push((t.name, M::SCHEMA_NAME, M::PROTOBUF));
        }
    }
    let mut c = Collect(Vec::with_capacity(COUNT));
    visit_all(&mut c);
    c.0
}

/// Builds every topic's schema ([`super::schema::prepared_schema`]) now, so that no flight
/// frame pays for it; the first error (a record whose JSON Schema has no protobuf form).
pub fn prepare_schemas() -> Result<(), String> {
    struct Prepare(Result<(), String>);
    impl TopicVisitor for Prepare {
        fn topic<M: super::schema::LogSchema>(&mut self, _: Topic<M>) {
            if self.0.is_ok() {
                self.0 = super::schema::prepared_schema::<M>().map(|_| ());
            }
        }
    }
    let mut p = Prepare(Ok(()));
    visit_all(&mut p);
    p.0
}

/// The innovation topics (sensor name the review reports them under, topic name); baro and
/// mag carry [`SampleBatch`]es of [`InnovationRecord`], the others one record per message.
pub const INNOVATION_TOPICS: [(&str, &str); 5] = [
    ("gps_pos", INNOVATIONS_GPS_POS.name),
    ("gps_vel", INNOVATIONS_GPS_VEL.name),
    ("baro", INNOVATIONS_BARO.name),
    ("mag", INNOVATIONS_MAG.name),
    ("drag", INNOVATIONS_DRAG.name),
];

#[cfg(test)]
mod tests {
    use super::*;

    /// Every protobuf topic's message type derives from its JSON Schema, and the descriptor
    /// set written into the file reads back as the same type.
    #[test]
    fn protobuf_topics_have_descriptors_that_read_back() {
        use super::super::proto::MessagePlan;
        use super::super::schema::LogSchema;
        struct Check(usize);
        impl TopicVisitor for Check {
            fn topic<M: LogSchema>(&mut self, t: Topic<M>) {
                if !M::PROTOBUF {
                    return;
                }
                let plan = MessagePlan::from_json_schema(M::SCHEMA_NAME, &M::json_schema())
                    .unwrap_or_else(|e| panic!("{}: {e}", t.name));
                let fds = plan.file_descriptor_set();
                let back = MessagePlan::from_file_descriptor_set(&fds, M::SCHEMA_NAME).unwrap();
                assert_eq!(back, plan, "{}", t.name);
                self.0 += 1;
            }
        }
        let mut c = Check(0);
        visit_all(&mut c);
        assert_eq!(c.0, 19, "the high-rate records are protobuf");
        assert_eq!(protobuf().len(), 19, "{:?}", protobuf());
        for event in [VEHICLE_STATUS.name, MISSION_PROGRESS.name, LOG.name] {
            assert!(!protobuf().contains(&event), "{event} stays JSON");
        }
    }

    /// The ids index the recorder's channel table: one per topic, all below [`COUNT`].
    #[test]
    fn topic_ids_are_distinct_and_below_count() {
        macro_rules! ids {
            ($($t:expr),* $(,)?) => { vec![$(($t.id, $t.name)),*] };
        }
        let mut v = ids![
            IMU,
            GPS,
            BARO,
            MAG,
            ESTIMATOR_STATE,
            INNOVATIONS_GPS_POS,
            INNOVATIONS_GPS_VEL,
            INNOVATIONS_BARO,
            INNOVATIONS_MAG,
            INNOVATIONS_DRAG,
            VISION,
            SETPOINT_POSITION,
            SETPOINT_VELOCITY,
            SETPOINT_ATTITUDE,
            SETPOINT_RATES,
            THRUST_TORQUE,
            MOTORS,
            VEHICLE_STATUS,
            FAILSAFE,
            MISSION_PROGRESS,
            MISSION_EVENTS,
            CROSS_TRACK,
            LOG,
            GCS_COMMANDS,
            PARAMETERS,
            TRUTH,
            LOCATION,
            LOCATION_ESTIMATE,
            POSE_ESTIMATE,
            POSE_TRUTH,
            TF,
            SCENE_MISSION,
            BATTERY,
        ];
        assert_eq!(v.len(), all().len(), "every topic of all() is listed here");
        assert_eq!(v.len(), COUNT);
        v.sort();
        for (i, (id, name)) in v.iter().enumerate() {
            assert_eq!(usize::from(*id), i, "{name}");
        }
    }
}
