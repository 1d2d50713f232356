//! [`FlightRecorder`]: writes one flight to one MCAP file.
//!
//! Contract:
//! * Messages are JSON (`message_encoding = "json"`) with a JSON Schema (`schema encoding =
//!   "jsonschema"`), or for the high-rate records ([`LogSchema::PROTOBUF`]) protobuf with a
//!   binary `FileDescriptorSet` (`"protobuf"` / `"protobuf"`, the message type derived from
//!   the same JSON Schema: [`super::proto`]); each topic's channel and schema are registered
//!   the first time the topic is recorded.
//! * `log_time` and `publish_time` are the SIMULATION time of the record, in ns (from the
//!   caller's `time_us`). Per topic they must not decrease (a decreasing time is refused with
//!   [`RecorderError::TimeWentBack`]; the message is not written).
//! * The container is written by [`super::mcap_writer::McapWriter`]; [`FlightRecorder::end_frame`]
//!   (once per frame) compresses what accumulated a slice at a time.
//! * Chunks are zstd-compressed; a chunk is closed and the file flushed to the OS at least every
//!   [`RecorderOptions::flush_interval`] of WALL time and every
//!   [`RecorderOptions::flush_interval_sim`] of simulated time (1 s each by default), so a killed
//!   process loses at most a second of flight and leaves a file readable up to the last closed
//!   chunk ([`super::review()`] reads such files and says they
//!   were cut off). The recorder reads the wall clock for this, only for this.
//! * [`FlightRecorder::finish`] writes the summary section (statistics, chunk and metadata
//!   indexes) and the footer. Dropping an unfinished recorder finishes the file too, ignoring
//!   errors.
//! * IMU frames go through [`FlightRecorder::record_imu`], barometer and magnetometer samples
//!   through [`FlightRecorder::record_baro`] and [`FlightRecorder::record_mag`], which batch them
//!   (every sample kept, exactly as received).
//! * `sequence` is 0 (MCAP: not used).
//! * Continuous topics are decimated to their [`Topic::max_rate_hz`]; [`FlightRecorder::wants`]
//!   tells the caller beforehand, so it can skip building a record that would be dropped.
//! * Flight metadata (vehicle, controller, seed, version...) goes into an MCAP Metadata record
//!   named [`METADATA_NAME`]; files (mission plan, vehicle file) can be attached.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant};

use serde::{Deserialize, Serialize};

use link::hil::SensorFrame;

use super::mcap_writer::McapWriter;
use super::proto::MessagePlan;
use super::records::{
    BaroRecord, ImuBatcher, InnovationRecord, MagRecord, SampleBatcher, SENSOR_BATCH,
};
use super::schema::{prepared_schema, LogSchema};
use super::topics::{self, Topic};
use crate::estimation::eskf::frontend::StepFusions;

/// Name of the MCAP Metadata record holding [`FlightMetadata`].
pub const METADATA_NAME: &str = "flight";
/// MCAP profile string of our files (no ROS profile: plain JSON).
pub const PROFILE: &str = "";

/// What flew, stored as the MCAP Metadata record [`METADATA_NAME`] (a string map).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct FlightMetadata {
    pub vehicle: String,
    pub controller: String,
    pub estimator: String,
    pub scenario: String,
    pub seed: u64,
    /// Software version (crate version; no git needed).
    pub version: String,
    /// Home position, `"lat,lon,alt"` in deg, deg, m AMSL.
    pub home: String,
    /// Anything else (wind, faults, command line...).
    pub extra: BTreeMap<String, String>,
}

impl FlightMetadata {
    /// Metadata with this crate's version filled in.
    pub fn new(
        vehicle: &str,
        controller: &str,
        estimator: &str,
        scenario: &str,
        seed: u64,
    ) -> Self {
        Self {
            vehicle: vehicle.into(),
            controller: controller.into(),
            estimator: estimator.into(),
            scenario: scenario.into(),
            seed,
            version: concat!("autopilot ", env!("CARGO_PKG_VERSION")).into(),
            ..Self::default()
        }
    }

    /// The string map written to the file.
    pub fn to_map(&self) -> BTreeMap<String, String> {
        let mut m = self.extra.clone();
        for (k, v) in [
            ("vehicle", &self.vehicle),
            ("controller", &self.controller),
            ("estimator", &self.estimator),
            ("scenario", &self.scenario),
            ("version", &self.version),
            ("home", &self.home),
        ] {
            m.insert(k.into(), v.clone());
        }
        m.insert("seed".into(), self.seed.to_string());
        m
    }
}

/// How the recorder writes.
#[derive(Debug, Clone, PartialEq)]
pub struct RecorderOptions {
    /// Target uncompressed chunk size, bytes.
    pub chunk_size_bytes: u64,
    /// Longest wall time between flushes.
    pub flush_interval: Duration,
    /// Longest simulated time between flushes (by the records' times), so that faster than
    /// real time too a killed process loses at most this much of the flight.
    pub flush_interval_sim: Duration,
    /// zstd level (0 = zstd's default, 3; negative: zstd's fast levels, no entropy coding of
    /// literals).
    pub compression_level: i32,
    /// Bytes compressed per [`FlightRecorder::end_frame`] (0: each chunk in one go when it
    /// closes). Each slice ends in a zstd block, so small slices cost ratio.
    pub compress_slice_bytes: usize,
    /// Ignore the topics' decimation and keep every message.
    pub full_rate: bool,
}

impl Default for RecorderOptions {
    fn default() -> Self {
        Self {
            chunk_size_bytes: 1024 * 1024,
            flush_interval: Duration::from_secs(1),
            flush_interval_sim: Duration::from_secs(1),
            compression_level: 0,
            compress_slice_bytes: 0,
            full_rate: false,
        }
    }
}

/// Why recording failed. Every variant names the file.
#[derive(Debug, thiserror::Error)]
pub enum RecorderError {
    #[error("cannot create flight log {path}: {source}")]
    Create {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("writing flight log {path}: {source}")]
    Write {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("flight log {path}: cannot encode a `{topic}` message: {source}")]
    Encode {
        path: PathBuf,
        topic: String,
        source: Box<dyn std::error::Error + Send + Sync>,
    },
    #[error(
        "flight log {path}: `{topic}` time went back from {last_us} us to {time_us} us \
         (one file per flight: start a new recorder after a simulator restart)"
    )]
    TimeWentBack {
        path: PathBuf,
        topic: String,
        last_us: u64,
        time_us: u64,
    },
}

/// What [`FlightRecorder::finish`] wrote.
#[derive(Debug, Clone, PartialEq)]
pub struct RecordingSummary {
    pub path: PathBuf,
    pub messages: u64,
    pub bytes: u64,
    /// Messages per topic.
    pub topics: BTreeMap<String, u64>,
}

#[derive(Debug)]
struct ChannelState {
    id: u16,
    last_time_us: Option<u64>,
    /// Next decimation slot start, us.
    next_due_us: u64,
    messages: u64,
    /// The protobuf message type, for a protobuf topic.
    plan: Option<Arc<MessagePlan>>,
}

/// The estimator fusions that are batched as their sensors' samples (50 Hz).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BatchedFusion {
    /// The barometer height, on [`topics::INNOVATIONS_BARO`].
    Baro,
    /// The magnetometer (heading or 3-axis field), on [`topics::INNOVATIONS_MAG`].
    Mag,
}

/// Writes one flight to one MCAP file. See the module docs for the contract.
pub struct FlightRecorder {
    writer: McapWriter<BufWriter<File>>,
    path: PathBuf,
    options: RecorderOptions,
    /// Indexed by [`Topic::id`].
    channels: Vec<Option<ChannelState>>,
    /// Topic names by [`Topic::id`], for the summary.
    names: Vec<&'static str>,
    last_flush: Instant,
    /// The latest record's time at the last flush (simulated), us.
    last_flush_sim_us: Option<u64>,
    /// The latest record's time, us.
    latest_us: u64,
    messages: u64,
    imu: ImuBatcher,
    baro: SampleBatcher<BaroRecord>,
    mag: SampleBatcher<MagRecord>,
    baro_fusions: SampleBatcher<InnovationRecord>,
    mag_fusions: SampleBatcher<InnovationRecord>,
}

impl std::fmt::Debug for FlightRecorder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FlightRecorder")
            .field("path", &self.path)
            .field("messages", &self.messages)
            .field("channels", &self.channels.len())
            .finish_non_exhaustive()
    }
}

impl FlightRecorder {
    /// Creates (truncates) `path` and writes the header and the metadata record.
    pub fn create(
        path: impl AsRef<Path>,
        metadata: &FlightMetadata,
    ) -> Result<Self, RecorderError> {
        Self::create_with_options(path, metadata, RecorderOptions::default())
    }

    pub fn create_with_options(
        path: impl AsRef<Path>,
        metadata: &FlightMetadata,
        options: RecorderOptions,
    ) -> Result<Self, RecorderError> {
        let path = path.as_ref().to_path_buf();
        let file = File::create(&path).map_err(|source| RecorderError::Create {
            path: path.clone(),
            source,
        })?;
        let mut writer = McapWriter::new(
            BufWriter::with_capacity(256 * 1024, file),
            PROFILE,
            concat!("autopilot ", env!("CARGO_PKG_VERSION")),
            options.compression_level,
            options.chunk_size_bytes as usize,
            options.compress_slice_bytes,
        )
        .map_err(|source| RecorderError::Write {
            path: path.clone(),
            source,
        })?;
        writer
            .write_metadata(METADATA_NAME, &metadata.to_map())
            .and_then(|()| writer.flush())
            .map_err(|source| RecorderError::Write {
                path: path.clone(),
                source,
            })?;
        Ok(Self {
            writer,
            path,
            options,
            channels: (0..topics::COUNT).map(|_| None).collect(),
            names: vec![""; topics::COUNT],
            last_flush: Instant::now(),
            last_flush_sim_us: None,
            latest_us: 0,
            messages: 0,
            imu: ImuBatcher::default(),
            baro: SampleBatcher::new(SENSOR_BATCH),
            mag: SampleBatcher::new(SENSOR_BATCH),
            baro_fusions: SampleBatcher::new(SENSOR_BATCH),
            mag_fusions: SampleBatcher::new(SENSOR_BATCH),
        })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Messages written so far.
    pub fn messages(&self) -> u64 {
        self.messages
    }

    /// Would a message on `topic` at `time_us` be kept (not decimated away)?
    pub fn wants<M>(&self, topic: Topic<M>, time_us: u64) -> bool {
        if self.options.full_rate || topic.max_rate_hz.is_none() {
            return true;
        }
        self.channel(topic).is_none_or(|c| time_us >= c.next_due_us)
    }

    /// Records `message` on `topic` at simulation time `time_us`. Returns `Ok(false)` when the
    /// topic's decimation dropped it.
    pub fn record<M: LogSchema>(
        &mut self,
        topic: Topic<M>,
        time_us: u64,
        message: &M,
    ) -> Result<bool, RecorderError> {
        self.write(topic, time_us, message, false)
    }

    /// Records a batch that a batcher completed (`None`: nothing yet).
    fn record_batch<M: LogSchema>(
        &mut self,
        topic: Topic<M>,
        batch: Option<(u64, M)>,
    ) -> Result<(), RecorderError> {
        if let Some((t_us, batch)) = batch {
            self.record(topic, t_us, &batch)?;
        }
        Ok(())
    }

    /// [`Self::record`] bypassing the topic's decimation, for an event on a topic that also
    /// carries a decimated stream (e.g. a ground station's MISSION_CURRENT on
    /// `/mission/progress`); the stream's own slots are unchanged.
    pub fn record_event<M: LogSchema>(
        &mut self,
        topic: Topic<M>,
        time_us: u64,
        message: &M,
    ) -> Result<(), RecorderError> {
        self.write(topic, time_us, message, true).map(|_| ())
    }

    fn channel<M>(&self, topic: Topic<M>) -> Option<&ChannelState> {
        self.channels.get(usize::from(topic.id))?.as_ref()
    }

    fn write<M: LogSchema>(
        &mut self,
        topic: Topic<M>,
        time_us: u64,
        message: &M,
        event: bool,
    ) -> Result<bool, RecorderError> {
        if let Some(last) = self
            .channel(topic)
            .and_then(|c| c.last_time_us)
            .filter(|&last| time_us < last)
        {
            return Err(RecorderError::TimeWentBack {
                path: self.path.clone(),
                topic: topic.name.into(),
                last_us: last,
                time_us,
            });
        }
        if !event && !self.wants(topic, time_us) {
            return Ok(false);
        }
        let slot = usize::from(topic.id);
        if self.channels[slot].is_none() {
            let (id, plan) = self.register::<M>(topic.name)?;
            self.channels[slot] = Some(ChannelState {
                id,
                last_time_us: None,
                next_due_us: 0,
                messages: 0,
                plan,
            });
            self.names[slot] = topic.name;
        }
        let ch = self.channels[slot].as_mut().expect("registered just above");
        let time_ns = time_us.saturating_mul(1000);
        // MCAP's `sequence` is 0 ("not used"): a per-channel counter would cost about 2 bytes
        // per message after compression, for gaps that cannot happen here.
        let plan = ch.plan.as_deref();
        self.writer
            .write_message(ch.id, time_ns, |buf| match plan {
                Some(plan) => super::proto::encode(message, plan, buf).map_err(Into::into),
                None => serde_json::to_writer(buf, message).map_err(Into::into),
            })
            .map_err(
                |source: Box<dyn std::error::Error + Send + Sync>| RecorderError::Encode {
                    path: self.path.clone(),
                    topic: topic.name.into(),
                    source,
                },
            )?;
        ch.last_time_us = Some(time_us);
        ch.messages += 1;
        if let (Some(hz), false, false) = (topic.max_rate_hz, self.options.full_rate, event) {
            let period_us = ((1e6 / hz).round() as u64).max(1);
            let phase = topic.phase_us % period_us;
            ch.next_due_us = match time_us.checked_sub(phase) {
                Some(since) => (since / period_us + 1) * period_us + phase,
                None => phase,
            };
        }
        self.messages += 1;
        if self.writer.chunk_full() {
            self.writer
                .finish_chunk()
                .map_err(|e| self.write_error(e))?;
        }
        self.latest_us = self.latest_us.max(time_us);
        let since_sim = self.latest_us - *self.last_flush_sim_us.get_or_insert(self.latest_us);
        if self.last_flush.elapsed() >= self.options.flush_interval
            || since_sim >= self.options.flush_interval_sim.as_micros() as u64
        {
            self.flush()?;
        }
        Ok(true)
    }

    fn write_error(&self, source: std::io::Error) -> RecorderError {
        RecorderError::Write {
            path: self.path.clone(),
            source,
        }
    }

    /// Compresses one slice of what accumulated ([`RecorderOptions::compress_slice_bytes`]):
    /// call it once per frame, so the compression spreads over the frames instead of landing
    /// on one. Without it, a chunk is compressed in one go when it closes.
    pub fn end_frame(&mut self) -> Result<(), RecorderError> {
        self.writer.compress_some().map_err(|e| self.write_error(e))
    }

    /// Records one IMU frame on [`topics::IMU`](super::topics::IMU): frames are batched
    /// ([`ImuBatcher`], [`super::records::IMU_BATCH`] per message) and written when a batch is
    /// full; [`Self::finish`] writes the last, partial one.
    pub fn record_imu(&mut self, frame: &SensorFrame) -> Result<(), RecorderError> {
        if let Some((t_us, batch)) = self.imu.push(frame) {
            let written = self.record(super::topics::IMU, t_us, &batch);
            self.imu.recycle(batch);
            written?;
        }
        Ok(())
    }

    /// Records one barometer sample taken at `time_us` on [`topics::BARO`](super::topics::BARO),
    /// batched as IMU frames are ([`SampleBatcher`], [`SENSOR_BATCH`] per message).
    pub fn record_baro(&mut self, time_us: u64, sample: BaroRecord) -> Result<(), RecorderError> {
        let batch = self.baro.push(time_us, sample);
        self.record_batch(super::topics::BARO, batch)
    }

    /// Records one magnetometer sample, as [`Self::record_baro`].
    pub fn record_mag(&mut self, time_us: u64, sample: MagRecord) -> Result<(), RecorderError> {
        let batch = self.mag.push(time_us, sample);
        self.record_batch(super::topics::MAG, batch)
    }

    /// Records the fusions of one estimator step on `/estimator/innovations/*`: one message
    /// per GPS and drag fusion, the 50 Hz barometer and magnetometer fusions batched
    /// ([`SENSOR_BATCH`] per message, as their sensors' samples).
    pub fn record_fusions(&mut self, time_us: u64, f: &StepFusions) -> Result<(), RecorderError> {
        use super::records::InnovationRecord as I;
        use super::topics as t;
        if let Some(r) = &f.gps_pos {
            self.record(t::INNOVATIONS_GPS_POS, time_us, &I::from_report(r))?;
        }
        if let Some(r) = &f.gps_vel {
            self.record(t::INNOVATIONS_GPS_VEL, time_us, &I::from_report(r))?;
        }
        if let Some(r) = &f.baro {
            self.record_batched_fusion(BatchedFusion::Baro, time_us, I::from_report(r))?;
        }
        if let Some(r) = &f.mag {
            self.record_batched_fusion(BatchedFusion::Mag, time_us, I::from_report(r))?;
        }
        if let Some(r) = &f.mag_field {
            self.record_batched_fusion(BatchedFusion::Mag, time_us, I::from_report(r))?;
        }
        if let Some(r) = &f.drag {
            self.record(t::INNOVATIONS_DRAG, time_us, &I::from_report(r))?;
        }
        if let Some(v) = &f.vision {
            self.record(
                t::VISION,
                time_us,
                &super::records::VisionRecord::from_step(v),
            )?;
        }
        Ok(())
    }

    /// Records one barometer or magnetometer fusion (heading or 3-axis field) on its
    /// `/estimator/innovations/*` topic, batched as the sensor's samples are (see
    /// [`Self::record_baro`]).
    pub fn record_batched_fusion(
        &mut self,
        sensor: BatchedFusion,
        time_us: u64,
        fusion: InnovationRecord,
    ) -> Result<(), RecorderError> {
        let (batcher, topic) = match sensor {
            BatchedFusion::Baro => (&mut self.baro_fusions, topics::INNOVATIONS_BARO),
            BatchedFusion::Mag => (&mut self.mag_fusions, topics::INNOVATIONS_MAG),
        };
        let batch = batcher.push(time_us, fusion);
        self.record_batch(topic, batch)
    }

    /// Registers `topic`'s schema and channel: the channel id, and the protobuf message type
    /// of a protobuf topic.
    fn register<M: LogSchema>(
        &mut self,
        topic: &str,
    ) -> Result<(u16, Option<Arc<MessagePlan>>), RecorderError> {
        let schema = prepared_schema::<M>().map_err(|source| RecorderError::Encode {
            path: self.path.clone(),
            topic: topic.into(),
            source: source.into(),
        })?;
        let (encoding, message_encoding) = if schema.plan.is_some() {
            ("protobuf", "protobuf")
        } else {
            ("jsonschema", "json")
        };
        let schema_id = self
            .writer
            .add_schema(M::SCHEMA_NAME, encoding, &schema.data);
        let id = self.writer.add_channel(schema_id, topic, message_encoding);
        Ok((id, schema.plan.clone()))
    }

    /// Attaches a file (mission plan, vehicle description...) at simulation time `time_us`.
    pub fn attach(
        &mut self,
        time_us: u64,
        name: &str,
        media_type: &str,
        data: &[u8],
    ) -> Result<(), RecorderError> {
        let t = time_us.saturating_mul(1000);
        self.writer
            .attach(t, t, name, media_type, data)
            .map_err(|e| self.write_error(e))
    }

    /// Writes another metadata record (e.g. a `flight` record with the home position once it
    /// is known; readers merge records of the same name).
    pub fn add_metadata(
        &mut self,
        name: &str,
        metadata: BTreeMap<String, String>,
    ) -> Result<(), RecorderError> {
        self.writer
            .write_metadata(name, &metadata)
            .map_err(|e| self.write_error(e))
    }

    /// Flushes when the flush interval has passed since the last flush; for callers that may
    /// stop recording for a while (a paused or silent simulator), so the file on disk stays
    /// current.
    pub fn flush_if_due(&mut self) -> Result<(), RecorderError> {
        if self.last_flush.elapsed() >= self.options.flush_interval {
            self.flush()?;
        }
        Ok(())
    }

    /// Closes the current chunk and hands everything to the OS.
    pub fn flush(&mut self) -> Result<(), RecorderError> {
        self.last_flush = Instant::now();
        self.last_flush_sim_us = Some(self.latest_us);
        self.writer.flush().map_err(|e| self.write_error(e))
    }

    /// Writes the summary section and footer and closes the file.
    pub fn finish(mut self) -> Result<RecordingSummary, RecorderError> {
        let batch = self.imu.take();
        self.record_batch(super::topics::IMU, batch)?;
        let batch = self.baro.take();
        self.record_batch(super::topics::BARO, batch)?;
        let batch = self.mag.take();
        self.record_batch(super::topics::MAG, batch)?;
        let batch = self.baro_fusions.take();
        self.record_batch(super::topics::INNOVATIONS_BARO, batch)?;
        let batch = self.mag_fusions.take();
        self.record_batch(super::topics::INNOVATIONS_MAG, batch)?;
        let path = self.path.clone();
        let topics = (self.names.iter().zip(&self.channels))
            .filter_map(|(name, c)| Some((name.to_string(), c.as_ref()?.messages)))
            .collect();
        let messages = self.messages;
        let inner = self
            .writer
            .finish()
            .map_err(|source| RecorderError::Write {
                path: path.clone(),
                source,
            })?;
        let file = inner.into_inner().map_err(|e| RecorderError::Write {
            path: path.clone(),
            source: e.into_error(),
        })?;
        drop(file);
        let bytes = std::fs::metadata(&path)
            .map_err(|source| RecorderError::Write {
                path: path.clone(),
                source,
            })?
            .len();
        Ok(RecordingSummary {
            path,
            messages,
            bytes,
            topics,
        })
    }
}
