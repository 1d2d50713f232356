//! Reading a flight log back: [`load`] gives the typed series ([`FlightLog`]), [`review`] the
//! numbers ([`ReviewReport`], `Serialize` for `--json`, `Display` for people).
//!
//! Contract:
//! * Reads the file front to back (no index needed), so a file cut off by a killed process is
//!   read up to its last complete record; [`FlightLog::cut_off`] then says where and why, and the
//!   report carries it. A file without the MCAP magic, an empty file, or one whose records are
//!   damaged before its end is an error naming the file ([`ReviewError`]); nothing panics.
//! * Messages decode by their channel's encoding: JSON, or protobuf with the message type read
//!   from the channel's own schema record (a `FileDescriptorSet`, [`super::proto`]). A message
//!   that does not decode as its topic's record (or a channel in an encoding this reader does
//!   not know) is counted per topic ([`TopicSummary::undecodable`]) and skipped.
//! * Times are simulation seconds (MCAP `log_time` / 1e9). Errors are "actual minus reference":
//!   estimator error = estimate - truth, tracking error = truth - position setpoint, per NED axis,
//!   metres. Series are paired by linear interpolation of the reference at the sample's time,
//!   within [`PAIRING_GAP_S`].
//! * Tracking, cross-track and motor statistics count samples while armed when the log has a
//!   `/vehicle/status` (else all); tracking also leaves out position setpoints marked
//!   `scored: false` (a step's settling transient, the landing descent). Estimator and GPS
//!   errors count every sample with a valid estimate, armed or not (the estimator runs on the
//!   ground too). Both are the definitions of the autopilot's own score, so the review of a
//!   flight agrees with the launcher's summary up to the log's sampling rates.

use std::collections::BTreeMap;
use std::fmt;
use std::path::{Path, PathBuf};

use mcap::records::Record;
use mcap::sans_io::linear_reader::{LinearReadEvent, LinearReader, LinearReaderOptions};
use nalgebra::Vector3;
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

use super::foxglove::{Log, LogLevel, SceneUpdate};
use super::proto::{self, MessagePlan};
use super::recorder::METADATA_NAME;
use super::records::*;
use super::topics;

/// Longest gap in a reference series across which it is interpolated, s.
pub const PAIRING_GAP_S: f64 = 0.25;
/// Motors saturated for more than this fraction of the armed time is an anomaly.
pub const SATURATION_ANOMALY_FRACTION: f64 = 0.05;
/// Fewer than this fraction of fusions with a test ratio below 1 is an anomaly (the ES-EKF
/// target is 99 %).
pub const TEST_RATIO_PASS_TARGET: f64 = 0.99;
/// A test ratio above this (twice the gate in sigmas) is a large innovation.
pub const LARGE_TEST_RATIO: f64 = 4.0;
/// Estimator RMS position error above this, per horizontal/vertical, is an anomaly, m.
pub const ESTIMATOR_RMS_ANOMALY_M: f64 = 0.5;
/// An IMU gap longer than this is an anomaly, s.
pub const IMU_GAP_ANOMALY_S: f64 = 0.1;

/// Records up to this long are always accepted, bytes (see [`read_bytes`]).
const MIN_RECORD_LIMIT_BYTES: usize = 64 << 20;

/// Why a file could not be reviewed. Every variant names the file.
#[derive(Debug, thiserror::Error)]
pub enum ReviewError {
    #[error("cannot read flight log {path}: {source}")]
    Open {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("flight log {path} is empty")]
    Empty { path: PathBuf },
    #[error("{path} is not an MCAP file (it does not start with the MCAP magic bytes)")]
    NotMcap { path: PathBuf },
    #[error("flight log {path} is damaged near byte {offset}: {reason}")]
    Corrupt {
        path: PathBuf,
        offset: u64,
        reason: String,
    },
}

/// Why writing a plot or report failed.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    #[error("cannot write {path}: {source}")]
    Write {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("cannot draw {path}: {reason}")]
    Plot { path: PathBuf, reason: String },
}

/// A time series: (simulation time s, value), in time order.
pub type Series<T> = Vec<(f64, T)>;

/// What was read about one topic.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct TopicSummary {
    pub schema: String,
    pub messages: u64,
    /// Messages that did not decode as the topic's record (skipped).
    pub undecodable: u64,
    pub first_s: Option<f64>,
    pub last_s: Option<f64>,
    /// Longest time between two consecutive messages, s.
    pub max_gap_s: f64,
}

impl TopicSummary {
    /// Mean message rate, Hz.
    pub fn rate_hz(&self) -> Option<f64> {
        match (self.first_s, self.last_s) {
            (Some(a), Some(b)) if b > a && self.messages > 1 => {
                Some((self.messages - 1) as f64 / (b - a))
            }
            _ => None,
        }
    }
}

/// A flight log read into typed series (what the plots draw).
#[derive(Debug, Clone, Default)]
pub struct FlightLog {
    pub path: PathBuf,
    pub file_bytes: u64,
    /// The `flight` metadata record.
    pub metadata: BTreeMap<String, String>,
    pub attachments: Vec<String>,
    /// The footer was read: the recorder finished the file.
    pub complete: bool,
    /// Why reading stopped before the end of a complete file (a cut-off file).
    pub cut_off: Option<String>,
    pub topics: BTreeMap<String, TopicSummary>,
    pub truth: Series<TruthStateRecord>,
    pub estimate: Series<EstimatorStateRecord>,
    pub gps: Series<GpsRecord>,
    pub position_setpoints: Series<PositionSetpointRecord>,
    pub velocity_setpoints: Series<VelocitySetpointRecord>,
    pub attitude_setpoints: Series<AttitudeSetpointRecord>,
    pub rate_setpoints: Series<RateSetpointRecord>,
    pub motors: Series<MotorsRecord>,
    /// Per sensor name (`gps_pos`, `gps_vel`, `baro`, `mag`).
    pub innovations: BTreeMap<String, Series<InnovationRecord>>,
    pub status: Series<VehicleStatusRecord>,
    pub mission_events: Series<MissionEventRecord>,
    pub mission_progress: Series<MissionProgressRecord>,
    pub cross_track: Series<CrossTrackRecord>,
    pub failsafes: Series<FailsafeRecord>,
    pub logs: Series<Log>,
    pub gcs_commands: Series<GcsCommandRecord>,
    pub parameters: Series<ParameterRecord>,
    /// One record per stereo frame fused (`/estimator/vision`).
    pub vision: Series<VisionRecord>,
    /// The world's blocks (the `world` entity of `/scene/mission`); empty without a world.
    pub blocks: Vec<LoggedBlock>,
    /// Every route planned around the world's blocks or the fence, in time order (the `route`
    /// entities of `/scene/mission`, each with the `/log` line written with it).
    pub routes: Vec<LoggedRoute>,
}

/// A block of the world the flight was flown in: an axis-aligned box, NED from the local
/// origin, m (read back from the ENU boxes of the 3D scene).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LoggedBlock {
    pub center_ned_m: Vector3<f64>,
    /// Size along N, E, D, m.
    pub size_ned_m: Vector3<f64>,
}

impl LoggedBlock {
    /// `p` is over this block's top: inside its footprint, at or up to 1 mm below the top
    /// (where the simulator stands a vehicle on it).
    pub fn is_under(&self, p: &Vector3<f64>) -> bool {
        let b = missions::world::Aabb {
            min_ned_m: self.min_ned_m(),
            max_ned_m: self.center_ned_m + 0.5 * self.size_ned_m,
        };
        b.is_over_top(p, 1e-3)
    }

    pub fn min_ned_m(&self) -> Vector3<f64> {
        self.center_ned_m - 0.5 * self.size_ned_m
    }

    pub fn max_ned_m(&self) -> Vector3<f64> {
        self.center_ned_m + 0.5 * self.size_ned_m
    }

    /// Is `p` inside the block's footprint grown by `margin_m` (north-east plane)?
    pub fn footprint_contains(&self, p_ned_m: &Vector3<f64>, margin_m: f64) -> bool {
        let (lo, hi) = (self.min_ned_m(), self.max_ned_m());
        (lo.x - margin_m..=hi.x + margin_m).contains(&p_ned_m.x)
            && (lo.y - margin_m..=hi.y + margin_m).contains(&p_ned_m.y)
    }

    /// Distance from `p` to the block's surface, m; negative inside (minus the depth).
    pub fn signed_distance_m(&self, p_ned_m: &Vector3<f64>) -> f64 {
        let d = (p_ned_m - self.center_ned_m).abs() - 0.5 * self.size_ned_m;
        let outside = d.map(|x| x.max(0.0)).norm();
        outside + d.max().min(0.0)
    }
}

/// A route planned during the flight.
#[derive(Debug, Clone, PartialEq)]
pub struct LoggedRoute {
    /// When it was planned (the message's log time), s.
    pub t_s: f64,
    /// The mission item it ends at (`None`: a reposition or a return, or a log without the
    /// route's `/log` line).
    pub to_seq: Option<u32>,
    /// The start, then every point to fly through, NED from the local origin, m (to 0.1 mm).
    pub points_ned_m: Vec<Vector3<f64>>,
}

impl LoggedRoute {
    /// Length of the polyline, m.
    pub fn length_m(&self) -> f64 {
        self.points_ned_m
            .windows(2)
            .map(|w| (w[1] - w[0]).norm())
            .sum()
    }
}

/// Reads the world's blocks and the planned routes from one `/scene/mission` update.
fn read_scene(log: &mut FlightLog, t: f64, data: &[u8], dec: &Decoder) -> bool {
    let Some(update) = decode::<SceneUpdate>(data, dec) else {
        return false;
    };
    // The scene is ENU (x east, y north, z up); the log's other positions are NED.
    let ned = |v: &Vec3| Vector3::new(v.y, v.x, -v.z);
    for e in &update.entities {
        match e.id.as_str() {
            // Written once per file: the same world each time.
            "world" => {
                log.blocks = e
                    .cubes
                    .iter()
                    .map(|c| LoggedBlock {
                        center_ned_m: ned(&c.pose.position),
                        size_ned_m: Vector3::new(c.size.y, c.size.x, c.size.z).abs(),
                    })
                    .collect();
            }
            "route" => {
                for l in &e.lines {
                    log.routes.push(LoggedRoute {
                        t_s: t,
                        to_seq: None,
                        points_ned_m: l.points.iter().map(ned).collect(),
                    });
                }
            }
            _ => {}
        }
    }
    true
}

/// The mission item a route ends at, from the `/log` line the recorder writes with it
/// ("route planned to item N: ...").
fn route_targets(log: &mut FlightLog) {
    for r in &mut log.routes {
        r.to_seq = log
            .logs
            .iter()
            .filter(|(t, _)| (t - r.t_s).abs() < 1e-6)
            .find_map(|(_, l)| {
                let rest = l.message.strip_prefix("route planned to item ")?;
                rest.split(':').next()?.trim().parse().ok()
            });
    }
}

impl FlightLog {
    /// The estimates the filter marked valid (what the error plots and the report compare).
    pub fn valid_estimates(&self) -> Series<EstimatorStateRecord> {
        self.estimate
            .iter()
            .filter(|(_, e)| e.valid)
            .cloned()
            .collect()
    }

    /// First and last message time over all topics, s.
    pub fn time_span(&self) -> Option<(f64, f64)> {
        let first = self
            .topics
            .values()
            .filter_map(|t| t.first_s)
            .reduce(f64::min)?;
        let last = self
            .topics
            .values()
            .filter_map(|t| t.last_s)
            .reduce(f64::max)?;
        Some((first, last))
    }

    /// Is the vehicle armed at `t_s`? `None` when the log has no status.
    pub fn armed_at(&self, t_s: f64) -> Option<bool> {
        if self.status.is_empty() {
            return None;
        }
        let i = self.status.partition_point(|(t, _)| *t <= t_s);
        Some(i > 0 && self.status[i - 1].1.armed)
    }
}

#[derive(Debug, Clone, Copy)]
enum Kind {
    Ignored,
    Truth,
    Estimate,
    Gps,
    PositionSetpoint,
    VelocitySetpoint,
    AttitudeSetpoint,
    RateSetpoint,
    Motors,
    Innovation(usize),
    Status,
    MissionEvent,
    MissionProgress,
    CrossTrack,
    Failsafe,
    Log,
    GcsCommand,
    Parameter,
    Scene,
    Vision,
}

fn kind_of(topic: &str) -> Kind {
    if let Some(i) = topics::INNOVATION_TOPICS
        .iter()
        .position(|(_, t)| *t == topic)
    {
        return Kind::Innovation(i);
    }
    match topic {
        t if t == topics::TRUTH.name => Kind::Truth,
        t if t == topics::ESTIMATOR_STATE.name => Kind::Estimate,
        t if t == topics::GPS.name => Kind::Gps,
        t if t == topics::SETPOINT_POSITION.name => Kind::PositionSetpoint,
        t if t == topics::SETPOINT_VELOCITY.name => Kind::VelocitySetpoint,
        t if t == topics::SETPOINT_ATTITUDE.name => Kind::AttitudeSetpoint,
        t if t == topics::SETPOINT_RATES.name => Kind::RateSetpoint,
        t if t == topics::MOTORS.name => Kind::Motors,
        t if t == topics::VEHICLE_STATUS.name => Kind::Status,
        t if t == topics::MISSION_EVENTS.name => Kind::MissionEvent,
        t if t == topics::MISSION_PROGRESS.name => Kind::MissionProgress,
        t if t == topics::CROSS_TRACK.name => Kind::CrossTrack,
        t if t == topics::FAILSAFE.name => Kind::Failsafe,
        t if t == topics::LOG.name => Kind::Log,
        t if t == topics::GCS_COMMANDS.name => Kind::GcsCommand,
        t if t == topics::PARAMETERS.name => Kind::Parameter,
        t if t == topics::SCENE_MISSION.name => Kind::Scene,
        t if t == topics::VISION.name => Kind::Vision,
        _ => Kind::Ignored,
    }
}

/// How a channel's messages decode.
#[derive(Debug, Clone)]
enum Decoder {
    Json,
    /// The message type from the channel's schema (a `FileDescriptorSet`).
    Protobuf(std::rc::Rc<MessagePlan>),
    /// An encoding or schema this reader cannot decode: every message counts as undecodable.
    Unreadable,
}

fn push<T: DeserializeOwned>(series: &mut Series<T>, t: f64, data: &[u8], dec: &Decoder) -> bool {
    match decode(data, dec) {
        Some(v) => {
            series.push((t, v));
            true
        }
        None => false,
    }
}

/// An innovation topic's message: a batch (baro, mag) or one fusion (the others, and every
/// topic in logs written before the batches).
#[derive(Deserialize)]
#[serde(untagged)]
enum Fusions {
    Batch(SampleBatch<InnovationRecord>),
    One(InnovationRecord),
}

/// Each fusion of an innovation message at its own time.
fn push_fusions(series: &mut Series<InnovationRecord>, t: f64, data: &[u8], dec: &Decoder) -> bool {
    match decode(data, dec) {
        Some(Fusions::One(r)) => series.push((t, r)),
        Some(Fusions::Batch(b)) => {
            let times = b.t_offset_us.iter().map(|&dt| t + f64::from(dt) * 1e-6);
            series.extend(times.zip(b.samples));
        }
        None => return false,
    }
    true
}

fn decode<T: DeserializeOwned>(data: &[u8], dec: &Decoder) -> Option<T> {
    match dec {
        Decoder::Json => serde_json::from_slice(data).ok(),
        Decoder::Protobuf(plan) => proto::decode(data, plan)
            .ok()
            .and_then(|v| serde_json::from_value(v).ok()),
        Decoder::Unreadable => None,
    }
}

/// Reads a flight log (see the module docs for what a cut-off or damaged file gives).
pub fn load(path: &Path) -> Result<FlightLog, ReviewError> {
    let bytes = std::fs::read(path).map_err(|source| ReviewError::Open {
        path: path.to_path_buf(),
        source,
    })?;
    read_bytes(path, &bytes)
}

/// [`load`] on bytes already in memory; `path` is only for messages.
pub fn read_bytes(path: &Path, bytes: &[u8]) -> Result<FlightLog, ReviewError> {
    if bytes.is_empty() {
        return Err(ReviewError::Empty {
            path: path.to_path_buf(),
        });
    }
    let head = &bytes[..bytes.len().min(mcap::MAGIC.len())];
    if !mcap::MAGIC.starts_with(head) {
        return Err(ReviewError::NotMcap {
            path: path.to_path_buf(),
        });
    }
    let mut log = FlightLog {
        path: path.to_path_buf(),
        file_bytes: bytes.len() as u64,
        ..FlightLog::default()
    };
    log.innovations = topics::INNOVATION_TOPICS
        .iter()
        .map(|(name, _)| (name.to_string(), Vec::new()))
        .collect();
    let innovation_names: Vec<String> = topics::INNOVATION_TOPICS
        .iter()
        .map(|(n, _)| n.to_string())
        .collect();

    // Schema id -> (name, the protobuf message type of a protobuf schema that parses).
    let mut schemas: BTreeMap<u16, (String, Option<std::rc::Rc<MessagePlan>>)> = BTreeMap::new();
    let mut channels: BTreeMap<u16, (String, Kind, Decoder)> = BTreeMap::new();
    // A damaged length field must not make the reader allocate gigabytes: no record of a
    // well-formed file is longer than the file, nor than a chunk (1 MiB by default).
    let record_limit = bytes.len().max(MIN_RECORD_LIMIT_BYTES);
    let mut reader = LinearReader::new_with_options(
        LinearReaderOptions::default()
            .with_validate_chunk_crcs(true)
            .with_record_length_limit(record_limit),
    );
    let mut fed = 0usize;
    let outcome: Result<(), mcap::McapError> = loop {
        let event = match reader.next_event() {
            None => break Ok(()),
            Some(Err(e)) => break Err(e),
            Some(Ok(e)) => e,
        };
        match event {
            LinearReadEvent::ReadRequest(need) => {
                let n = need.min(bytes.len() - fed);
                reader.insert(n).copy_from_slice(&bytes[fed..fed + n]);
                reader.notify_read(n);
                fed += n;
            }
            LinearReadEvent::Record { data, opcode } => {
                let record = match mcap::parse_record(opcode, data) {
                    Ok(r) => r,
                    Err(e) => break Err(e),
                };
                match record {
                    Record::Schema { header, data } => {
                        let plan = (header.encoding == "protobuf")
                            .then(|| MessagePlan::from_file_descriptor_set(&data, &header.name))
                            .and_then(Result::ok)
                            .map(std::rc::Rc::new);
                        schemas.insert(header.id, (header.name, plan));
                    }
                    Record::Channel(c) => {
                        let (schema, plan) = schemas.get(&c.schema_id).cloned().unwrap_or_default();
                        let entry = log.topics.entry(c.topic.clone()).or_default();
                        entry.schema = schema;
                        let decoder = match (c.message_encoding.as_str(), plan) {
                            ("json", _) => Decoder::Json,
                            ("protobuf", Some(plan)) => Decoder::Protobuf(plan),
                            _ => Decoder::Unreadable,
                        };
                        channels.insert(c.id, (c.topic.clone(), kind_of(&c.topic), decoder));
                    }
                    Record::Message { header, data } => {
                        let t = header.log_time as f64 * 1e-9;
                        let Some((topic, kind, dec)) = channels.get(&header.channel_id) else {
                            continue;
                        };
                        let summary = log.topics.entry(topic.clone()).or_default();
                        summary.messages += 1;
                        if let Some(last) = summary.last_s {
                            summary.max_gap_s = summary.max_gap_s.max(t - last);
                        }
                        summary.first_s.get_or_insert(t);
                        summary.last_s = Some(t);
                        let ok = match *kind {
                            Kind::Ignored => true,
                            Kind::Truth => push(&mut log.truth, t, &data, dec),
                            Kind::Estimate => push(&mut log.estimate, t, &data, dec),
                            Kind::Gps => push(&mut log.gps, t, &data, dec),
                            Kind::PositionSetpoint => {
                                push(&mut log.position_setpoints, t, &data, dec)
                            }
                            Kind::VelocitySetpoint => {
                                push(&mut log.velocity_setpoints, t, &data, dec)
                            }
                            Kind::AttitudeSetpoint => {
                                push(&mut log.attitude_setpoints, t, &data, dec)
                            }
                            Kind::RateSetpoint => push(&mut log.rate_setpoints, t, &data, dec),
                            Kind::Motors => push(&mut log.motors, t, &data, dec),
                            Kind::Innovation(i) => push_fusions(
                                log.innovations
                                    .get_mut(&innovation_names[i])
                                    .expect("all innovation sensors inserted above"),
                                t,
                                &data,
                                dec,
                            ),
                            Kind::Status => push(&mut log.status, t, &data, dec),
                            Kind::MissionEvent => push(&mut log.mission_events, t, &data, dec),
                            Kind::MissionProgress => push(&mut log.mission_progress, t, &data, dec),
                            Kind::CrossTrack => push(&mut log.cross_track, t, &data, dec),
                            Kind::Failsafe => push(&mut log.failsafes, t, &data, dec),
                            Kind::Log => push(&mut log.logs, t, &data, dec),
                            Kind::GcsCommand => push(&mut log.gcs_commands, t, &data, dec),
                            Kind::Parameter => push(&mut log.parameters, t, &data, dec),
                            Kind::Scene => read_scene(&mut log, t, &data, dec),
                            Kind::Vision => push(&mut log.vision, t, &data, dec),
                        };
                        if !ok {
                            if let Some(s) = log.topics.get_mut(topic) {
                                s.undecodable += 1;
                            }
                        }
                    }
                    Record::Metadata(m) if m.name == METADATA_NAME || log.metadata.is_empty() => {
                        log.metadata.extend(m.metadata);
                    }
                    Record::Attachment { header, .. } => log.attachments.push(header.name),
                    Record::Footer(_) => log.complete = true,
                    _ => {}
                }
            }
        }
    };
    if let Err(e) = outcome {
        // Running out of bytes before the footer is a cut-off file, whatever record was being
        // read (a record, a chunk, or a compressed stream inside one); anything else is damage.
        let at_end = fed == bytes.len();
        let eof_like = matches!(
            e,
            mcap::McapError::UnexpectedEof
                | mcap::McapError::UnexpectedEoc
                | mcap::McapError::DecompressionError(_)
                | mcap::McapError::BadChunkLength { .. }
                | mcap::McapError::Parse(_)
        );
        if at_end && eof_like {
            log.cut_off = Some(format!(
                "the file ends after {} bytes before the MCAP footer ({e}): the recorder did not \
                 finish it (killed or crashed); everything up to the last complete record was read",
                bytes.len()
            ));
        } else {
            return Err(ReviewError::Corrupt {
                path: path.to_path_buf(),
                offset: fed as u64,
                reason: e.to_string(),
            });
        }
    } else if !log.complete {
        log.cut_off = Some(format!(
            "the file ends after {} bytes without the MCAP footer (the recorder did not finish)",
            bytes.len()
        ));
    }
    sort_all(&mut log);
    route_targets(&mut log);
    Ok(log)
}

fn sort_series<T>(s: &mut Series<T>) {
    if !s.is_sorted_by(|a, b| a.0 <= b.0) {
        s.sort_by(|a, b| a.0.total_cmp(&b.0));
    }
}

fn sort_all(log: &mut FlightLog) {
    sort_series(&mut log.truth);
    sort_series(&mut log.estimate);
    sort_series(&mut log.gps);
    sort_series(&mut log.position_setpoints);
    sort_series(&mut log.velocity_setpoints);
    sort_series(&mut log.attitude_setpoints);
    sort_series(&mut log.rate_setpoints);
    sort_series(&mut log.motors);
    for s in log.innovations.values_mut() {
        sort_series(s);
    }
    sort_series(&mut log.status);
    sort_series(&mut log.mission_events);
    sort_series(&mut log.mission_progress);
    sort_series(&mut log.cross_track);
    sort_series(&mut log.failsafes);
    sort_series(&mut log.logs);
    sort_series(&mut log.gcs_commands);
    sort_series(&mut log.parameters);
    sort_series(&mut log.vision);
    if !log.routes.is_sorted_by(|a, b| a.t_s <= b.t_s) {
        log.routes.sort_by(|a, b| a.t_s.total_cmp(&b.t_s));
    }
}

// ---------------------------------------------------------------------------------------------
// Statistics

/// Statistics of one error signal.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct ErrorStats {
    pub samples: usize,
    pub mean: f64,
    pub rms: f64,
    /// Largest absolute value and when it happened, s.
    pub max_abs: f64,
    pub max_at_s: f64,
}

#[derive(Debug, Clone, Copy, Default)]
struct Accumulator {
    n: usize,
    sum: f64,
    sum_sq: f64,
    max_abs: f64,
    max_at_s: f64,
}

impl Accumulator {
    fn add(&mut self, t_s: f64, x: f64) {
        self.n += 1;
        self.sum += x;
        self.sum_sq += x * x;
        if x.abs() > self.max_abs || self.n == 1 {
            self.max_abs = x.abs();
            self.max_at_s = t_s;
        }
    }

    fn stats(&self) -> ErrorStats {
        let n = self.n.max(1) as f64;
        ErrorStats {
            samples: self.n,
            mean: self.sum / n,
            rms: (self.sum_sq / n).sqrt(),
            max_abs: self.max_abs,
            max_at_s: self.max_at_s,
        }
    }
}

/// A 3-D error per NED axis, horizontal and total (norms), m or m/s.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct AxisErrors {
    pub north: ErrorStats,
    pub east: ErrorStats,
    pub down: ErrorStats,
    pub horizontal: ErrorStats,
    pub total: ErrorStats,
}

#[derive(Debug, Clone, Copy, Default)]
struct AxisAccumulator([Accumulator; 5]);

impl AxisAccumulator {
    fn add(&mut self, t_s: f64, e: &Vector3<f64>) {
        self.0[0].add(t_s, e.x);
        self.0[1].add(t_s, e.y);
        self.0[2].add(t_s, e.z);
        self.0[3].add(t_s, e.xy().norm());
        self.0[4].add(t_s, e.norm());
    }

    fn stats(&self) -> Option<AxisErrors> {
        (self.0[0].n > 0).then(|| AxisErrors {
            north: self.0[0].stats(),
            east: self.0[1].stats(),
            down: self.0[2].stats(),
            horizontal: self.0[3].stats(),
            total: self.0[4].stats(),
        })
    }
}

/// Linear interpolation in a time-ordered series, for increasing query times.
struct Interpolator<'a, T> {
    series: &'a [(f64, T)],
    get: fn(&T) -> Vector3<f64>,
    i: usize,
}

impl<'a, T> Interpolator<'a, T> {
    fn new(series: &'a [(f64, T)], get: fn(&T) -> Vector3<f64>) -> Self {
        Self { series, get, i: 0 }
    }

    fn at(&mut self, t: f64) -> Option<Vector3<f64>> {
        let s = self.series;
        if s.is_empty() {
            return None;
        }
        while self.i + 1 < s.len() && s[self.i + 1].0 <= t {
            self.i += 1;
        }
        let (t0, ref a) = s[self.i];
        if (t - t0).abs() < 1e-9 {
            return Some((self.get)(a));
        }
        if t < t0 || self.i + 1 >= s.len() {
            return None;
        }
        let (t1, ref b) = s[self.i + 1];
        if t1 - t0 > PAIRING_GAP_S {
            return None;
        }
        let w = (t - t0) / (t1 - t0);
        Some((self.get)(a) * (1.0 - w) + (self.get)(b) * w)
    }
}

/// Pairs each sample of `series` with `reference` at the same time: (t, sample - reference).
pub fn paired_errors<A, B>(
    series: &[(f64, A)],
    value: fn(&A) -> Vector3<f64>,
    reference: &[(f64, B)],
    ref_value: fn(&B) -> Vector3<f64>,
) -> Vec<(f64, Vector3<f64>)> {
    let mut interp = Interpolator::new(reference, ref_value);
    series
        .iter()
        .filter_map(|(t, a)| interp.at(*t).map(|r| (*t, value(a) - r)))
        .collect()
}

pub(crate) fn truth_pos(r: &TruthStateRecord) -> Vector3<f64> {
    r.pos_ned_m.to_vector()
}
pub(crate) fn truth_vel(r: &TruthStateRecord) -> Vector3<f64> {
    r.vel_ned_mps.to_vector()
}
pub(crate) fn est_pos(r: &EstimatorStateRecord) -> Vector3<f64> {
    r.pos_ned_m.to_vector()
}
pub(crate) fn est_vel(r: &EstimatorStateRecord) -> Vector3<f64> {
    r.vel_ned_mps.to_vector()
}
pub(crate) fn sp_pos(r: &PositionSetpointRecord) -> Vector3<f64> {
    r.pos_ned_m.to_vector()
}

/// The estimator error in one time window.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ErrorWindow {
    /// Window start, s.
    pub t_s: f64,
    pub rms_north_m: f64,
    pub rms_east_m: f64,
    pub rms_down_m: f64,
    pub max_horizontal_m: f64,
}

/// One change of mode or arming.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StatusChange {
    pub t_s: f64,
    pub mode: String,
    pub armed: bool,
    pub flight_status: String,
}

/// One mission item and when things happened to it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MissionItemReport {
    pub seq: u32,
    pub item: String,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub target_ned_m: Option<[f64; 3]>,
    pub started_s: Option<f64>,
    pub reached_s: Option<f64>,
    pub skipped: bool,
}

/// Deviation from the mission legs.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct CrossTrackStats {
    pub horizontal: ErrorStats,
    pub vertical: ErrorStats,
    /// The true position's distance from the planned path (mission flights with ground truth):
    /// what the launcher's `max_cross_track_m` / `rms_cross_track_m` measure.
    pub path_deviation: Option<ErrorStats>,
}

/// One sensor's fusion outcomes.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct InnovationStats {
    pub fusions: usize,
    pub accepted: usize,
    /// Gated out.
    pub rejected: usize,
    /// Could not be fused at all.
    pub failed: usize,
    /// Of the fusions with a test ratio, the fraction below 1.
    pub fraction_below_1: f64,
    pub max_test_ratio: f64,
    pub max_test_ratio_at_s: f64,
    /// RMS innovation per axis, in the measurement's units.
    pub rms_innovation: Vec<f64>,
}

/// Motor outputs while armed.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MotorStats {
    pub samples: usize,
    pub saturated_fraction: f64,
    pub longest_saturation_s: f64,
    pub mean_command: Vec<f64>,
    pub max_command: f64,
}

/// A timed event line (failsafe, command, log message, parameter change).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Event {
    pub t_s: f64,
    pub text: String,
}

/// Something a reviewer should look at.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Anomaly {
    /// Stable identifier, e.g. `motors_saturated`, `large_innovation`, `log_cut_off`.
    pub kind: String,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub t_s: Option<f64>,
    pub detail: String,
}

/// One planned route.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RouteReport {
    /// When it was planned, s.
    pub t_s: f64,
    /// The mission item it ends at (`null`: a reposition or a return).
    pub to_seq: Option<u32>,
    /// The start and every point to fly through.
    pub vertices: usize,
    pub from_ned_m: [f64; 3],
    pub to_ned_m: [f64; 3],
    pub length_m: f64,
}

/// The obstacle world and the routes planned in it, when the log has them.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct WorldReport {
    /// The world's blocks.
    pub blocks: usize,
    pub routes_planned: usize,
    /// Sum of the planned routes' lengths (a leg planned again counts again), m.
    pub planned_length_m: f64,
    pub routes: Vec<RouteReport>,
    /// Closest the true position came to a block's surface while armed, m (the vehicle's
    /// centre: subtract its body radius for the clearance; negative inside a block; a block
    /// whose top the vehicle is over does not count: that top is ground).
    pub closest_block_distance_m: Option<f64>,
    pub closest_block_at_s: Option<f64>,
}

/// The numbers of one flight (see the module docs for definitions).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ReviewReport {
    pub file: String,
    pub file_bytes: u64,
    pub complete: bool,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub cut_off: Option<String>,
    pub metadata: BTreeMap<String, String>,
    pub topics: BTreeMap<String, TopicSummary>,
    pub start_s: f64,
    pub end_s: f64,
    pub duration_s: f64,
    /// File size per minute of simulated flight, bytes.
    pub bytes_per_flight_minute: Option<f64>,
    /// Path length of the true trajectory, m.
    pub distance_flown_m: Option<f64>,
    /// Highest true altitude above home, m.
    pub max_altitude_m: Option<f64>,
    pub armed_time_s: f64,
    pub timeline: Vec<StatusChange>,
    pub mission_items: Vec<MissionItemReport>,
    pub mission_completed_s: Option<f64>,
    pub cross_track: Option<CrossTrackStats>,
    /// Truth minus position setpoint, m.
    pub tracking_error: Option<AxisErrors>,
    /// Estimate minus truth, m.
    pub estimator_position_error: Option<AxisErrors>,
    /// Estimate minus truth, m/s.
    pub estimator_velocity_error: Option<AxisErrors>,
    /// Angle between the estimated and the true attitude, deg.
    pub estimator_attitude_error_deg: Option<ErrorStats>,
    /// GPS fix minus truth at the measurement time, m (what the estimator improves on).
    pub gps_position_error: Option<AxisErrors>,
    pub estimator_error_over_time: Vec<ErrorWindow>,
    pub innovations: BTreeMap<String, InnovationStats>,
    pub motors: Option<MotorStats>,
    pub failsafes: Vec<Event>,
    pub gcs_commands: Vec<Event>,
    /// Log messages at WARNING or above.
    pub warnings: Vec<Event>,
    pub parameters_at_start: usize,
    pub parameter_changes: Vec<Event>,
    pub anomalies: Vec<Anomaly>,
    /// The world's blocks and the planned routes (`null`: the log has neither).
    pub world: Option<WorldReport>,
    /// The stereo camera's fusion and the estimate's drift over distance (`null`: no
    /// `/estimator/vision`).
    pub vision: Option<VisionReview>,
}

/// What `/estimator/vision` says about a flight, and how the estimate drifted with distance.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct VisionReview {
    pub frames: u64,
    /// Frames that fused no feature.
    pub frames_without_features: u64,
    pub features_per_frame: f64,
    pub fused_per_frame: f64,
    pub rejected: u64,
    pub skipped: u64,
    /// Mean over frames with features fused.
    pub innovation_rms_px: f64,
    pub mean_nis: f64,
    /// Tracks ended per length bin: 1, 2, 3-4, 5-8, 9-16, 17-32, 33-64, more frames.
    pub ended_tracks: [u64; 8],
    /// (true distance flown so far, m; 3-D estimate error there, m) at every tenth of the
    /// flight's distance.
    pub drift: Vec<(f64, f64)>,
}

fn vision_review(log: &FlightLog, est_pos_err: &[(f64, Vector3<f64>)]) -> Option<VisionReview> {
    if log.vision.is_empty() {
        return None;
    }
    let v = &log.vision;
    let n = v.len() as f64;
    let with: Vec<&VisionRecord> = v.iter().map(|(_, r)| r).filter(|r| r.fused > 0).collect();
    let mean = |f: &dyn Fn(&VisionRecord) -> f64| {
        with.iter().map(|r| f(r)).sum::<f64>() / with.len().max(1) as f64
    };
    let mut ended_tracks = [0u64; 8];
    for (_, r) in v {
        for (k, c) in r.ended_tracks.iter().enumerate().take(8) {
            ended_tracks[k] += u64::from(*c);
        }
    }
    // The true distance flown up to each estimate-error sample, then a sample per tenth.
    let mut drift = Vec::new();
    if log.truth.len() >= 2 && !est_pos_err.is_empty() {
        let mut dist = Vec::with_capacity(log.truth.len());
        let mut d = 0.0;
        dist.push((log.truth[0].0, 0.0));
        for w in log.truth.windows(2) {
            d += (truth_pos(&w[1].1) - truth_pos(&w[0].1)).norm();
            dist.push((w[1].0, d));
        }
        let total = d;
        let at = |t: f64| {
            let k = dist.partition_point(|(ti, _)| *ti <= t);
            dist[k.saturating_sub(1)].1
        };
        let mut next = 0.0;
        for (t, e) in est_pos_err {
            let s = at(*t);
            if s >= next {
                drift.push((s, e.norm()));
                next = s + total / 10.0;
                if total <= 0.0 {
                    break;
                }
            }
        }
        if let Some((t, e)) = est_pos_err.last() {
            if drift.last().is_some_and(|(s, _)| *s < at(*t)) {
                drift.push((at(*t), e.norm()));
            }
        }
    }
    Some(VisionReview {
        frames: v.len() as u64,
        frames_without_features: v.iter().filter(|(_, r)| r.fused == 0).count() as u64,
        features_per_frame: v.iter().map(|(_, r)| f64::from(r.features)).sum::<f64>() / n,
        fused_per_frame: v.iter().map(|(_, r)| f64::from(r.fused)).sum::<f64>() / n,
        rejected: v.iter().map(|(_, r)| u64::from(r.rejected)).sum(),
        skipped: v.iter().map(|(_, r)| u64::from(r.skipped)).sum(),
        innovation_rms_px: mean(&|r| r.innovation_rms_px),
        mean_nis: mean(&|r| r.mean_nis),
        ended_tracks,
        drift,
    })
}

/// Reads `path` and computes its report.
pub fn review(path: &Path) -> Result<ReviewReport, ReviewError> {
    Ok(ReviewReport::from_log(&load(path)?))
}

impl ReviewReport {
    pub fn from_log(log: &FlightLog) -> Self {
        let (start_s, end_s) = log.time_span().unwrap_or((0.0, 0.0));
        let duration_s = end_s - start_s;
        let counts = |t: f64| log.armed_at(t).unwrap_or(true);

        let timeline = status_timeline(log);
        let armed_time_s = armed_time(&timeline, end_s);

        let distance_flown_m = (log.truth.len() >= 2).then(|| {
            log.truth
                .windows(2)
                .map(|w| (truth_pos(&w[1].1) - truth_pos(&w[0].1)).norm())
                .sum()
        });
        let max_altitude_m = log
            .truth
            .iter()
            .map(|(_, r)| -r.pos_ned_m.z)
            .reduce(f64::max);

        let axis_where = |errs: &[(f64, Vector3<f64>)], keep: &dyn Fn(f64) -> bool| {
            let mut acc = AxisAccumulator::default();
            for (t, e) in errs.iter().filter(|(t, _)| keep(*t)) {
                acc.add(*t, e);
            }
            acc.stats()
        };
        let axis = |errs: &[(f64, Vector3<f64>)]| axis_where(errs, &counts);
        let always = |_: f64| true;
        let scored: Vec<_> = log
            .position_setpoints
            .iter()
            .filter(|(_, s)| s.is_scored())
            .cloned()
            .collect();
        let tracking: Vec<_> = paired_errors(&log.truth, truth_pos, &scored, sp_pos);
        let valid_estimates = log.valid_estimates();
        let est_pos_err = paired_errors(&valid_estimates, est_pos, &log.truth, truth_pos);
        let est_vel_err = paired_errors(&valid_estimates, est_vel, &log.truth, truth_vel);
        let gps_err = gps_errors(log);

        let report = Self {
            file: log.path.display().to_string(),
            file_bytes: log.file_bytes,
            complete: log.complete,
            cut_off: log.cut_off.clone(),
            metadata: log.metadata.clone(),
            topics: log.topics.clone(),
            start_s,
            end_s,
            duration_s,
            bytes_per_flight_minute: (duration_s > 0.0)
                .then(|| log.file_bytes as f64 * 60.0 / duration_s),
            distance_flown_m,
            max_altitude_m,
            armed_time_s,
            timeline,
            mission_items: mission_items(log),
            mission_completed_s: log
                .mission_events
                .iter()
                .find(|(_, e)| e.event == MissionEventKind::Completed)
                .map(|(t, _)| *t),
            cross_track: cross_track_stats(log, &counts),
            tracking_error: axis(&tracking),
            estimator_position_error: axis_where(&est_pos_err, &always),
            estimator_velocity_error: axis_where(&est_vel_err, &always),
            estimator_attitude_error_deg: attitude_errors(&valid_estimates, &log.truth),
            gps_position_error: axis_where(&gps_err, &always),
            estimator_error_over_time: error_windows(&est_pos_err, start_s, duration_s),
            innovations: log
                .innovations
                .iter()
                .filter(|(_, s)| !s.is_empty())
                .map(|(k, s)| (k.clone(), innovation_stats(s)))
                .collect(),
            motors: motor_stats(log, &counts),
            failsafes: log
                .failsafes
                .iter()
                .map(|(t, f)| Event {
                    t_s: *t,
                    text: format!(
                        "{} {} -> {}{}",
                        f.kind,
                        if f.active { "triggered" } else { "cleared" },
                        f.action,
                        if f.detail.is_empty() {
                            String::new()
                        } else {
                            format!(" ({})", f.detail)
                        }
                    ),
                })
                .collect(),
            gcs_commands: log
                .gcs_commands
                .iter()
                .map(|(t, c)| Event {
                    t_s: *t,
                    text: format!(
                        "{} from {}/{}: {}{}",
                        c.command,
                        c.source_system,
                        c.source_component,
                        c.result,
                        c.detail
                            .as_ref()
                            .map(|d| format!(" ({d})"))
                            .unwrap_or_default()
                    ),
                })
                .collect(),
            warnings: log
                .logs
                .iter()
                .filter(|(_, l)| l.level >= LogLevel::Warning as u8)
                .map(|(t, l)| Event {
                    t_s: *t,
                    text: format!("{} {}: {}", LogLevel::name(l.level), l.name, l.message),
                })
                .collect(),
            parameters_at_start: log
                .parameters
                .iter()
                .filter(|(_, p)| p.reason == ParameterReason::Initial)
                .count(),
            parameter_changes: log
                .parameters
                .iter()
                .filter(|(_, p)| p.reason != ParameterReason::Initial)
                .map(|(t, p)| Event {
                    t_s: *t,
                    text: match p.previous {
                        Some(prev) => format!("{} {} -> {}", p.name, prev, p.value),
                        None => format!("{} = {}", p.name, p.value),
                    },
                })
                .collect(),
            anomalies: Vec::new(),
            world: world_report(log, &counts),
            vision: vision_review(log, &est_pos_err),
        };
        let anomalies = anomalies(log, &report);
        Self {
            anomalies,
            ..report
        }
    }
}

fn world_report(log: &FlightLog, counts: &dyn Fn(f64) -> bool) -> Option<WorldReport> {
    if log.blocks.is_empty() && log.routes.is_empty() {
        return None;
    }
    let arr = |v: Option<&Vector3<f64>>| v.map_or([f64::NAN; 3], |v| [v.x, v.y, v.z]);
    let routes: Vec<RouteReport> = log
        .routes
        .iter()
        .map(|r| RouteReport {
            t_s: r.t_s,
            to_seq: r.to_seq,
            vertices: r.points_ned_m.len(),
            from_ned_m: arr(r.points_ned_m.first()),
            to_ned_m: arr(r.points_ned_m.last()),
            length_m: r.length_m(),
        })
        .collect();
    let closest = log
        .truth
        .iter()
        .filter(|(t, _)| counts(*t))
        .filter_map(|(t, s)| {
            let p = truth_pos(s);
            // A block's top under the vehicle is ground (standing or landing on it), as the
            // simulator counts it: not a block there.
            let d = log
                .blocks
                .iter()
                .filter(|b| !b.is_under(&p))
                .map(|b| b.signed_distance_m(&p))
                .reduce(f64::min)?;
            Some((*t, d))
        })
        .min_by(|a, b| a.1.total_cmp(&b.1));
    Some(WorldReport {
        blocks: log.blocks.len(),
        routes_planned: routes.len(),
        planned_length_m: routes.iter().map(|r| r.length_m).sum(),
        routes,
        closest_block_distance_m: closest.map(|c| c.1),
        closest_block_at_s: closest.map(|c| c.0),
    })
}

fn status_timeline(log: &FlightLog) -> Vec<StatusChange> {
    let mut out: Vec<StatusChange> = Vec::new();
    for (t, s) in &log.status {
        let same = out.last().is_some_and(|l| {
            l.mode == s.mode && l.armed == s.armed && l.flight_status == s.flight_status
        });
        if !same {
            let c = StatusChange {
                t_s: *t,
                mode: s.mode.clone(),
                armed: s.armed,
                flight_status: s.flight_status.clone(),
            };
            // Changes at the same instant (arming, then the mode the command asked for) are
            // one row: the state they leave.
            match out.last_mut() {
                Some(l) if (*t - l.t_s).abs() < 1e-6 => *l = c,
                _ => out.push(c),
            }
        }
    }
    out
}

fn armed_time(timeline: &[StatusChange], end_s: f64) -> f64 {
    timeline
        .iter()
        .enumerate()
        .filter(|(_, c)| c.armed)
        .map(|(i, c)| timeline.get(i + 1).map_or(end_s, |n| n.t_s) - c.t_s)
        .sum()
}

fn mission_items(log: &FlightLog) -> Vec<MissionItemReport> {
    let mut items: BTreeMap<u32, MissionItemReport> = BTreeMap::new();
    for (t, e) in &log.mission_events {
        if matches!(e.event, MissionEventKind::Loaded | MissionEventKind::Other) {
            continue;
        }
        if e.event == MissionEventKind::Completed && !items.contains_key(&e.seq) {
            continue;
        }
        let it = items.entry(e.seq).or_insert_with(|| MissionItemReport {
            seq: e.seq,
            item: e.item.clone(),
            target_ned_m: None,
            started_s: None,
            reached_s: None,
            skipped: false,
        });
        if let Some(p) = e.target_ned_m {
            it.target_ned_m = Some([p.x, p.y, p.z]);
        }
        match e.event {
            MissionEventKind::Started => {
                it.started_s.get_or_insert(*t);
            }
            MissionEventKind::Reached => {
                it.reached_s.get_or_insert(*t);
            }
            MissionEventKind::Skipped => it.skipped = true,
            _ => {}
        }
    }
    items.into_values().collect()
}

fn cross_track_stats(log: &FlightLog, counts: &dyn Fn(f64) -> bool) -> Option<CrossTrackStats> {
    let (mut h, mut v, mut p) = (
        Accumulator::default(),
        Accumulator::default(),
        Accumulator::default(),
    );
    for (t, c) in log.cross_track.iter().filter(|(t, _)| counts(*t)) {
        h.add(*t, c.cross_track_m);
        v.add(*t, c.vertical_m);
        if let Some(d) = c.path_deviation_m {
            p.add(*t, d);
        }
    }
    (h.n > 0).then(|| CrossTrackStats {
        horizontal: h.stats(),
        vertical: v.stats(),
        path_deviation: (p.n > 0).then(|| p.stats()),
    })
}

/// GPS fix minus truth interpolated at the fix's measurement time.
pub(crate) fn gps_errors(log: &FlightLog) -> Vec<(f64, Vector3<f64>)> {
    let mut measured: Vec<(f64, Vector3<f64>)> = log
        .gps
        .iter()
        .filter_map(|(_, g)| {
            g.pos_ned_m
                .map(|p| (g.measured_time_us as f64 * 1e-6, p.to_vector()))
        })
        .collect();
    sort_series(&mut measured);
    paired_errors(&measured, |p| *p, &log.truth, truth_pos)
}

/// Angle between estimated and true attitude at the instants both were logged (the recorder's
/// decimation keeps the same instants for topics of the same rate), deg.
fn attitude_errors(
    estimates: &[(f64, EstimatorStateRecord)],
    truth: &[(f64, TruthStateRecord)],
) -> Option<ErrorStats> {
    let mut acc = Accumulator::default();
    let mut j = 0;
    for (t, e) in estimates {
        while j + 1 < truth.len() && truth[j].0 < t - 1e-7 {
            j += 1;
        }
        if let Some((tt, tr)) = truth.get(j) {
            if (tt - t).abs() < 1e-6 {
                let a = e
                    .attitude
                    .to_unit()
                    .angle_to(&tr.attitude.to_unit())
                    .to_degrees();
                acc.add(*t, a);
            }
        }
    }
    (acc.n > 0).then(|| acc.stats())
}

fn error_windows(errs: &[(f64, Vector3<f64>)], start_s: f64, duration_s: f64) -> Vec<ErrorWindow> {
    if errs.is_empty() {
        return Vec::new();
    }
    let window = (duration_s / 200.0).max(1.0).ceil();
    let mut out = Vec::new();
    let mut k = 0;
    while k < errs.len() {
        let w0 = start_s + ((errs[k].0 - start_s) / window).floor() * window;
        let (mut n, mut sq, mut hmax) = (0usize, Vector3::zeros(), 0.0f64);
        while k < errs.len() && errs[k].0 < w0 + window {
            let e = errs[k].1;
            sq += e.component_mul(&e);
            hmax = hmax.max(e.xy().norm());
            n += 1;
            k += 1;
        }
        let rms = (sq / n as f64).map(f64::sqrt);
        out.push(ErrorWindow {
            t_s: w0,
            rms_north_m: rms.x,
            rms_east_m: rms.y,
            rms_down_m: rms.z,
            max_horizontal_m: hmax,
        });
    }
    out
}

fn innovation_stats(s: &Series<InnovationRecord>) -> InnovationStats {
    let mut st = InnovationStats {
        fusions: s.len(),
        accepted: 0,
        rejected: 0,
        failed: 0,
        fraction_below_1: 0.0,
        max_test_ratio: 0.0,
        max_test_ratio_at_s: 0.0,
        rms_innovation: Vec::new(),
    };
    let (mut with_ratio, mut below) = (0usize, 0usize);
    let mut sq: Vec<f64> = Vec::new();
    let mut n_innov = 0usize;
    for (t, r) in s {
        if r.accepted {
            st.accepted += 1;
        } else if r.error.is_some() {
            st.failed += 1;
        } else {
            st.rejected += 1;
        }
        if let Some(tr) = r.test_ratio {
            with_ratio += 1;
            if tr < 1.0 {
                below += 1;
            }
            if tr > st.max_test_ratio {
                st.max_test_ratio = tr;
                st.max_test_ratio_at_s = *t;
            }
        }
        if !r.innovation.is_empty() {
            if sq.len() < r.innovation.len() {
                sq.resize(r.innovation.len(), 0.0);
            }
            for (a, x) in sq.iter_mut().zip(&r.innovation) {
                *a += x * x;
            }
            n_innov += 1;
        }
    }
    st.fraction_below_1 = if with_ratio > 0 {
        below as f64 / with_ratio as f64
    } else {
        0.0
    };
    st.rms_innovation = sq
        .iter()
        .map(|a| (a / n_innov.max(1) as f64).sqrt())
        .collect();
    st
}

fn motor_stats(log: &FlightLog, counts: &dyn Fn(f64) -> bool) -> Option<MotorStats> {
    let samples: Vec<&(f64, MotorsRecord)> =
        log.motors.iter().filter(|(t, _)| counts(*t)).collect();
    if samples.is_empty() {
        return None;
    }
    let n_motors = samples
        .iter()
        .map(|(_, m)| m.motors.len())
        .max()
        .unwrap_or(0);
    let mut sum = vec![0.0; n_motors];
    let mut max_command = 0.0f64;
    let mut saturated = 0usize;
    let (mut longest, mut run_start): (f64, Option<f64>) = (0.0, None);
    for (t, m) in &samples {
        for (s, u) in sum.iter_mut().zip(&m.motors) {
            *s += u;
            max_command = max_command.max(*u);
        }
        if m.saturated {
            saturated += 1;
            let s = *run_start.get_or_insert(*t);
            longest = longest.max(t - s);
        } else {
            run_start = None;
        }
    }
    let n = samples.len() as f64;
    Some(MotorStats {
        samples: samples.len(),
        saturated_fraction: saturated as f64 / n,
        longest_saturation_s: longest,
        mean_command: sum.iter().map(|s| s / n).collect(),
        max_command,
    })
}

fn anomalies(log: &FlightLog, r: &ReviewReport) -> Vec<Anomaly> {
    let mut out = Vec::new();
    let mut add = |kind: &str, t_s: Option<f64>, detail: String| {
        out.push(Anomaly {
            kind: kind.into(),
            t_s,
            detail,
        })
    };
    if let Some(why) = &r.cut_off {
        add("log_cut_off", Some(r.end_s), why.clone());
    }
    for (topic, s) in &r.topics {
        if s.undecodable > 0 {
            add(
                "undecodable_messages",
                None,
                format!(
                    "{} of {} messages on {topic} did not decode",
                    s.undecodable, s.messages
                ),
            );
        }
    }
    if let Some(imu) = r.topics.get(topics::IMU.name) {
        if imu.max_gap_s > IMU_GAP_ANOMALY_S {
            add(
                "sensor_gap",
                None,
                format!("IMU samples stopped for {:.3} s", imu.max_gap_s),
            );
        }
    }
    if let Some(m) = &r.motors {
        if m.saturated_fraction > SATURATION_ANOMALY_FRACTION {
            add(
                "motors_saturated",
                None,
                format!(
                    "motors saturated {:.1} % of the armed time (longest {:.2} s)",
                    100.0 * m.saturated_fraction,
                    m.longest_saturation_s
                ),
            );
        }
    }
    for (sensor, s) in &r.innovations {
        if s.max_test_ratio > LARGE_TEST_RATIO {
            add(
                "large_innovation",
                Some(s.max_test_ratio_at_s),
                format!("{sensor} test ratio reached {:.2}", s.max_test_ratio),
            );
        }
        if s.fusions >= 20 && s.fraction_below_1 < TEST_RATIO_PASS_TARGET {
            add(
                "innovations_gated",
                None,
                format!(
                    "{sensor}: only {:.1} % of test ratios below 1 (target {:.0} %), {} rejected",
                    100.0 * s.fraction_below_1,
                    100.0 * TEST_RATIO_PASS_TARGET,
                    s.rejected
                ),
            );
        }
        if s.failed > 0 {
            let first = log
                .innovations
                .get(sensor)
                .and_then(|v| v.iter().find(|(_, x)| x.error.is_some()));
            add(
                "fusion_failed",
                first.map(|(t, _)| *t),
                format!(
                    "{sensor}: {} measurements could not be fused ({})",
                    s.failed,
                    first.and_then(|(_, x)| x.error.clone()).unwrap_or_default()
                ),
            );
        }
    }
    if let Some(e) = &r.estimator_position_error {
        let h_rms = (e.north.rms.powi(2) + e.east.rms.powi(2)).sqrt();
        if h_rms > ESTIMATOR_RMS_ANOMALY_M || e.down.rms > ESTIMATOR_RMS_ANOMALY_M {
            add(
                "estimator_error",
                Some(e.total.max_at_s),
                format!(
                    "estimator RMS error {:.2} m horizontal, {:.2} m vertical (max {:.2} m)",
                    h_rms, e.down.rms, e.total.max_abs
                ),
            );
        }
    }
    let invalid_armed = log
        .estimate
        .iter()
        .find(|(t, e)| !e.valid && log.armed_at(*t) == Some(true));
    if let Some((t, _)) = invalid_armed {
        add(
            "estimator_invalid",
            Some(*t),
            "the estimate was invalid while armed".into(),
        );
    }
    for it in &r.mission_items {
        if it.reached_s.is_none() && !it.skipped {
            add(
                "item_not_reached",
                it.started_s,
                format!("mission item {} ({}) was never reached", it.seq, it.item),
            );
        }
    }
    if let Some(w) = &r.world {
        if let (Some(d), Some(t)) = (w.closest_block_distance_m, w.closest_block_at_s) {
            if d < 0.0 {
                add(
                    "inside_block",
                    Some(t),
                    format!(
                        "the true position was {:.3} m inside a block of the world",
                        -d
                    ),
                );
            }
        }
    }
    for f in log.failsafes.iter().filter(|(_, f)| f.active) {
        add(
            "failsafe",
            Some(f.0),
            format!("{} -> {}", f.1.kind, f.1.action),
        );
    }
    for (t, l) in log
        .logs
        .iter()
        .filter(|(_, l)| l.level >= LogLevel::Error as u8)
    {
        add(
            "error_message",
            Some(*t),
            format!("{}: {}", l.name, l.message),
        );
    }
    for (t, c) in log
        .gcs_commands
        .iter()
        .filter(|(_, c)| !c.result.eq_ignore_ascii_case("ACCEPTED"))
    {
        add(
            "command_not_accepted",
            Some(*t),
            format!("{}: {}", c.command, c.result),
        );
    }
    out
}

// ---------------------------------------------------------------------------------------------
// Text

fn fmt_stats(f: &mut fmt::Formatter<'_>, name: &str, unit: &str, e: &AxisErrors) -> fmt::Result {
    writeln!(
        f,
        "  {name:<26} RMS N {:.3} E {:.3} D {:.3} {unit}; max N {:.3} E {:.3} D {:.3} {unit}; \
         horizontal RMS {:.3} max {:.3} {unit} (t {:.1} s); {} samples",
        e.north.rms,
        e.east.rms,
        e.down.rms,
        e.north.max_abs,
        e.east.max_abs,
        e.down.max_abs,
        e.horizontal.rms,
        e.horizontal.max_abs,
        e.horizontal.max_at_s,
        e.north.samples
    )
}

fn opt_s(t: Option<f64>) -> String {
    t.map_or_else(|| "-".into(), |t| format!("{t:.2} s"))
}

impl fmt::Display for ReviewReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "Flight log {} ({:.1} kB)",
            self.file,
            self.file_bytes as f64 / 1000.0
        )?;
        if let Some(why) = &self.cut_off {
            writeln!(f, "  CUT OFF: {why}")?;
        }
        if !self.metadata.is_empty() {
            let m: Vec<String> = self
                .metadata
                .iter()
                .filter(|(_, v)| !v.is_empty())
                .map(|(k, v)| format!("{k}={v}"))
                .collect();
            writeln!(f, "  {}", m.join(", "))?;
        }
        writeln!(
            f,
            "  time {:.2} .. {:.2} s ({:.1} s simulated, {:.1} s armed){}",
            self.start_s,
            self.end_s,
            self.duration_s,
            self.armed_time_s,
            self.bytes_per_flight_minute
                .map(|b| format!(", {:.0} kB per flight minute", b / 1000.0))
                .unwrap_or_default()
        )?;
        if let Some(d) = self.distance_flown_m {
            writeln!(
                f,
                "  distance flown {d:.1} m (truth), max altitude {:.1} m",
                self.max_altitude_m.unwrap_or(0.0)
            )?;
        }
        if let Some(v) = &self.vision {
            writeln!(
                f,
                "Vision: {} stereo frames ({} without a feature fused), {:.1} features per frame, {:.1} fused; {} gated, {} skipped; innovation {:.2} px RMS, NIS {:.2} (about 4)",
                v.frames,
                v.frames_without_features,
                v.features_per_frame,
                v.fused_per_frame,
                v.rejected,
                v.skipped,
                v.innovation_rms_px,
                v.mean_nis
            )?;
            let bins = ["1", "2", "3-4", "5-8", "9-16", "17-32", "33-64", ">64"];
            let hist: Vec<String> = bins
                .iter()
                .zip(&v.ended_tracks)
                .map(|(b, c)| format!("{b}: {c}"))
                .collect();
            writeln!(
                f,
                "  feature tracks ended, by length in frames: {}",
                hist.join(", ")
            )?;
            let drift: Vec<String> = v
                .drift
                .iter()
                .map(|(d, e)| format!("{e:.3} m at {d:.1} m"))
                .collect();
            writeln!(
                f,
                "  estimate error over distance flown: {}",
                drift.join(", ")
            )?;
        }
        if let Some(w) = &self.world {
            writeln!(
                f,
                "World: {} blocks; {} route(s) planned, {:.2} m in all{}",
                w.blocks,
                w.routes_planned,
                w.planned_length_m,
                w.closest_block_distance_m
                    .zip(w.closest_block_at_s)
                    .map(|(d, t)| format!(
                        "; true position at least {d:.3} m from a block (t {t:.1} s)"
                    ))
                    .unwrap_or_default()
            )?;
            for r in &w.routes {
                writeln!(
                    f,
                    "  {:>8.2} s  route to {}: {} vertices, {:.2} m, from N {:.2} E {:.2} to N {:.2} E {:.2} m",
                    r.t_s,
                    r.to_seq
                        .map_or_else(|| "a position".into(), |s| format!("item {s}")),
                    r.vertices,
                    r.length_m,
                    r.from_ned_m[0],
                    r.from_ned_m[1],
                    r.to_ned_m[0],
                    r.to_ned_m[1]
                )?;
            }
        }
        if !self.timeline.is_empty() {
            writeln!(f, "Mode and arming:")?;
            for c in &self.timeline {
                writeln!(
                    f,
                    "  {:>8.2} s  {:<12} {:<9} {}",
                    c.t_s,
                    c.mode,
                    if c.armed { "armed" } else { "disarmed" },
                    c.flight_status
                )?;
            }
        }
        if !self.mission_items.is_empty() {
            writeln!(f, "Mission items:")?;
            for it in &self.mission_items {
                writeln!(
                    f,
                    "  #{:<3} {:<12} started {:>10}  reached {:>10}{}",
                    it.seq,
                    it.item,
                    opt_s(it.started_s),
                    opt_s(it.reached_s),
                    if it.skipped { "  (skipped)" } else { "" }
                )?;
            }
            if let Some(t) = self.mission_completed_s {
                writeln!(f, "  mission completed at {t:.2} s")?;
            }
        }
        writeln!(f, "Errors:")?;
        if let Some(c) = &self.cross_track {
            writeln!(
                f,
                "  {:<26} max {:.3} m, RMS {:.3} m (t {:.1} s); vertical max {:.3} m, RMS {:.3} m",
                "cross-track (dZ, own leg)",
                c.horizontal.max_abs,
                c.horizontal.rms,
                c.horizontal.max_at_s,
                c.vertical.max_abs,
                c.vertical.rms
            )?;
            if let Some(p) = &c.path_deviation {
                writeln!(
                    f,
                    "  {:<26} max {:.3} m, RMS {:.3} m (t {:.1} s)",
                    "path deviation (true)", p.max_abs, p.rms, p.max_at_s
                )?;
            }
        }
        if let Some(e) = &self.tracking_error {
            fmt_stats(f, "tracking (truth - setpoint)", "m", e)?;
        }
        if let Some(e) = &self.estimator_position_error {
            fmt_stats(f, "estimator position", "m", e)?;
        }
        if let Some(e) = &self.estimator_velocity_error {
            fmt_stats(f, "estimator velocity", "m/s", e)?;
        }
        if let Some(e) = &self.estimator_attitude_error_deg {
            writeln!(
                f,
                "  {:<26} RMS {:.3} deg, max {:.3} deg (t {:.1} s); {} samples",
                "estimator attitude", e.rms, e.max_abs, e.max_at_s, e.samples
            )?;
        }
        if let Some(e) = &self.gps_position_error {
            fmt_stats(f, "GPS fix (measured)", "m", e)?;
        }
        if !self.innovations.is_empty() {
            writeln!(f, "Innovations:")?;
            for (s, i) in &self.innovations {
                writeln!(
                    f,
                    "  {s:<8} {} fusions: {} accepted, {} rejected, {} failed; test ratio < 1 \
                     in {:.2} %, max {:.3} (t {:.1} s)",
                    i.fusions,
                    i.accepted,
                    i.rejected,
                    i.failed,
                    100.0 * i.fraction_below_1,
                    i.max_test_ratio,
                    i.max_test_ratio_at_s
                )?;
            }
        }
        if let Some(m) = &self.motors {
            let mean: Vec<String> = m.mean_command.iter().map(|u| format!("{u:.3}")).collect();
            writeln!(
                f,
                "Motors: mean [{}], max {:.3}, saturated {:.1} % (longest {:.2} s)",
                mean.join(", "),
                m.max_command,
                100.0 * m.saturated_fraction,
                m.longest_saturation_s
            )?;
        }
        for (title, events) in [
            ("Failsafes", &self.failsafes),
            ("Ground-station commands", &self.gcs_commands),
            ("Warnings", &self.warnings),
            ("Parameter changes", &self.parameter_changes),
        ] {
            if !events.is_empty() {
                writeln!(f, "{title}:")?;
                for e in events {
                    writeln!(f, "  {:>8.2} s  {}", e.t_s, e.text)?;
                }
            }
        }
        if self.anomalies.is_empty() {
            writeln!(f, "Anomalies: none")?;
        } else {
            writeln!(f, "Anomalies:")?;
            for a in &self.anomalies {
                writeln!(
                    f,
                    "  [{}]{} {}",
                    a.kind,
                    a.t_s.map(|t| format!(" at {t:.2} s:")).unwrap_or_default(),
                    a.detail
                )?;
            }
        }
        writeln!(f, "Topics:")?;
        for (name, t) in &self.topics {
            writeln!(
                f,
                "  {name:<32} {:>8} msgs {:>8}  {}",
                t.messages,
                t.rate_hz()
                    .map(|r| format!("{r:.1} Hz"))
                    .unwrap_or_default(),
                t.schema
            )?;
        }
        Ok(())
    }
}
