//! [`FlightLogger`]: what the node records, one MCAP file per flight.
//!
//! The node owns one logger and calls [`FlightLogger::on_step`] after every core step,
//! [`FlightLogger::poll`] every loop turn, [`FlightLogger::on_event`] for what happens outside
//! the core (ground-station commands, modes, missions, STATUSTEXT...), and
//! [`FlightLogger::finish`] at exit. A disabled logger ([`FlightLogger::disabled`]) takes the same
//! calls and does nothing, so callers never branch on it.
//!
//! Files:
//! * A file opens at the first frame after the previous one closed (at start-up: the first
//!   frame), so it holds the ground time before arming (the estimator's alignment, the arming
//!   checks). It closes [`FlightLogConfig::ground_after_disarm_s`] of simulated time after
//!   disarming, at exit, or when the simulator restarts (its time went back). Several
//!   arm/disarm cycles therefore give several files; a scenario flight is one file.
//! * At exit, a file in which the vehicle never armed is removed when an earlier file of the
//!   process holds a flight (it is only the ground time after the last flight, whose first
//!   [`FlightLogConfig::ground_after_disarm_s`] are already in that flight's file). A process
//!   that never armed keeps its one ground log.
//! * Names: `flight-<UTC wall time of opening, YYYYMMDDTHHMMSSZ>-p<pid>-<n>.mcap` in
//!   [`FlightLogConfig::dir`] (created if needed).
//!
//! Timestamps are the simulation time of the frame (`StepInput.sensors.time_us`). Events are
//! stamped with the time given, but never earlier than the latest record on the event topics
//! (status, log, mission, commands, parameters, failsafes), so a ground-station event that
//! reads a slightly older simulation time cannot make a topic's time go back.
//!
//! Threading ([`FlightLogConfig::background`]): each step is first copied into a [`Snapshot`] of
//! plain values (about 1.5 kB). By default the snapshot is logged right away in the caller's
//! thread (records, protobuf/JSON, zstd, file): the node calls [`FlightLogger::on_step`] after answering
//! the frame, so this overlaps with the simulator computing the next one. With `background`, a
//! `flight-log` thread does all of that from batches of [`BATCH_FRAMES`] snapshots; the caller
//! then pays about 600 instructions per frame, a full queue (a worker far behind) slows the
//! flight instead of growing memory, and a killed process also loses the batch in transit. The
//! thread pays off where a core is free; on a 2-core machine whose both cores the lockstep pair
//! keeps busy (both processes spin while waiting) its work comes straight out of the lockstep's
//! time, and inline logging cost less (see `sitl-bench --log-compare`).
//!
//! A write error (disk full...) is printed once and stops logging for the rest of the process;
//! it never stops the flight.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::mpsc::{self, Receiver, RecvTimeoutError, SyncSender};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use link::geo::LocalFrame;
use link::hil::{GpsFix, SensorFrame, TruthState};
use nalgebra::Vector3;

use super::foxglove::{
    FrameTransform, LocationFix, Log, LogLevel, MissionScene, PoseInFrame, SceneUpdate,
};
use super::recorder::{
    FlightMetadata, FlightRecorder, RecorderError, RecorderOptions, METADATA_NAME,
};
use super::records::*;
use super::topics;
use crate::estimation::eskf::frontend::StepFusions;
use crate::estimation::eskf::ErrorSigmas;
use crate::estimation::eskf::EstimatorFrontEnd;
pub use crate::events::LogEvent;
use crate::score::FrameScore;
use crate::step::{FlightStatus, StepInput, StepOutput};
use crate::types::NavState;

/// Simulated seconds of ground time a flight's file keeps after disarming.
pub const DEFAULT_GROUND_AFTER_DISARM_S: f64 = 5.0;
/// Radius of the sphere drawn around each waypoint in the 3D scene, m.
pub const ACCEPTANCE_RADIUS_M: f64 = 0.3;
/// Events held while no file is open (before the first frame), at most.
const MAX_PENDING_EVENTS: usize = 10_000;
/// The flight mode reported before any is known: the vehicle's HEARTBEAT says PX4 Hold.
const INITIAL_MODE: &str = "AUTO.LOITER";
/// zstd input per frame at most ([`RecorderOptions::compress_slice_bytes`]), two or three
/// frames' worth: each slice is one zstd block, compressed after the frame's answer is sent, and
/// must fit in the ~10 us the simulator takes to compute the next frame: whatever outlasts it
/// stalls the lockstep. Between frames the caches go cold: a 512-byte block takes ~9.5 us, 1 kB
/// ~15 us, 2 kB ~27 us (a hover flight, log on vs off: 512 B -1..-4 % of the real-time factor,
/// 1 kB -3..-6 %, 2 kB -5..-13 %). Smaller blocks cost ratio and a fixed ~18k instructions each
/// (zstd's entropy tables): the 10-minute flight's log is 1.92 MB per flight minute with 512 B
/// blocks, 1.88 with 1 kB, 1.87 with 2 kB. See docs/NOTES.md.
pub const DEFAULT_COMPRESS_SLICE_BYTES: usize = 512;
/// zstd level of the flight log: -1 is level 1 without Huffman coding of literals, which on
/// these logs (mostly protobuf floats, few matches) costs ~4 % of size and saves ~30 % of the
/// compression time, and more on small blocks (1 kB: 5.9 us against level 1's 13.7 us).
pub const DEFAULT_ZSTD_LEVEL: i32 = -1;
/// Frames per batch handed to the worker.
pub const BATCH_FRAMES: usize = 25;
/// A batch is handed over at least this often (wall clock), for flights at real-time speed.
const BATCH_MAX_AGE: Duration = Duration::from_millis(100);
/// Batches in flight before the flight loop waits for the worker.
const QUEUE_BATCHES: usize = 64;

/// Where and how flights are logged.
#[derive(Debug, Clone, PartialEq)]
pub struct FlightLogConfig {
    /// Directory of the files (created if needed).
    pub dir: PathBuf,
    pub recorder: RecorderOptions,
    /// Simulated seconds of ground time kept after disarming before the file closes.
    pub ground_after_disarm_s: f64,
    /// Vehicle name for the metadata.
    pub vehicle: String,
    /// More metadata (`seed`, `wind`, the command line...); a numeric `seed` also fills
    /// [`FlightMetadata::seed`].
    pub extra_metadata: BTreeMap<String, String>,
    /// Log on a `flight-log` thread of its own (true) or in the caller's thread, right in
    /// [`FlightLogger::on_step`] (false, the default: see the module docs).
    pub background: bool,
}

impl FlightLogConfig {
    /// For a flight in one process (the pure simulator stepped in the caller's loop, as the
    /// benchmarks and the in-process tests fly): no peer waits between frames, so nothing is
    /// paced, and each chunk is compressed in one go when it closes (one zstd block per 128 kB
    /// instead of one per [`DEFAULT_COMPRESS_SLICE_BYTES`]: the entropy tables are built once
    /// per block, which was half of the logger's cost there). With a second core the logging
    /// runs on its own thread ([`Self::background`]): no lockstep peer competes for that core
    /// here, so the flight loop keeps only the snapshot's copy (hover, 2 cores: the logger's
    /// cost fell from +61..70 % of the batch flight to +10..20 %).
    pub fn in_process(dir: impl Into<PathBuf>, vehicle: &str) -> Self {
        let mut c = Self::new(dir, vehicle);
        c.recorder.compress_slice_bytes = 0;
        c.background = std::thread::available_parallelism().is_ok_and(|n| n.get() >= 2);
        c
    }

    pub fn new(dir: impl Into<PathBuf>, vehicle: &str) -> Self {
        Self {
            dir: dir.into(),
            recorder: RecorderOptions {
                compression_level: DEFAULT_ZSTD_LEVEL,
                compress_slice_bytes: DEFAULT_COMPRESS_SLICE_BYTES,
                ..RecorderOptions::default()
            },
            ground_after_disarm_s: DEFAULT_GROUND_AFTER_DISARM_S,
            vehicle: vehicle.into(),
            extra_metadata: BTreeMap::new(),
            background: false,
        }
    }
}

/// The default log directory: `$XDG_STATE_HOME/autopilot/logs`, else
/// `$HOME/.local/state/autopilot/logs` (the XDG default), else `logs` in the working directory.
pub fn default_log_dir() -> PathBuf {
    let non_empty = |k: &str| std::env::var_os(k).filter(|v| !v.is_empty());
    if let Some(d) = non_empty("XDG_STATE_HOME") {
        return PathBuf::from(d).join("autopilot/logs");
    }
    if let Some(h) = non_empty("HOME") {
        return PathBuf::from(h).join(".local/state/autopilot/logs");
    }
    PathBuf::from("logs")
}

/// One file the logger wrote.
#[derive(Debug, Clone, PartialEq)]
pub struct LoggedFlight {
    pub path: PathBuf,
    pub messages: u64,
    pub bytes: u64,
    /// The vehicle armed in it.
    pub armed: bool,
}

/// The file being written and what belongs to it alone.
#[derive(Debug)]
struct OpenLog {
    rec: FlightRecorder,
    /// Latest time on the event topics, us.
    event_floor_us: u64,
    ever_armed: bool,
    disarmed_at_us: Option<u64>,
    home_written: bool,
    /// The latest frame's cascade output and time, recorded with the next frame: on the
    /// frames where the 25 Hz and 10 Hz slots open, this splits the work over two frames, so
    /// each fits better in the flight loop's wait for the simulator (times and values are
    /// the frame's own).
    cascade_due: Option<(u64, StepOutput, bool)>,
    /// Chunks of the explored map drawn so far (entity ids "map-N").
    map_chunks: u64,
}

/// What does not change during a run: the node describes it before the first step.
#[derive(Debug, Clone, Default)]
pub struct RunInfo {
    pub controller: String,
    pub state_source: &'static str,
    /// The scenario the autopilot flies by itself, if any.
    pub scenario: Option<&'static str>,
    /// Every numeric parameter, `a.b[i]` names.
    pub parameters: Vec<(String, f64)>,
    /// A world's blocks (centre, size along N, E, D; NED, m), drawn in the 3D scene.
    pub obstacles_ned_m: Vec<(Vector3<f64>, Vector3<f64>)>,
}

impl RunInfo {
    /// `params`: the typed parameters, every numeric leaf of which is recorded at the start.
    pub fn new(
        controller: String,
        state_source: &'static str,
        scenario: Option<&'static str>,
        params: &impl serde::Serialize,
    ) -> Self {
        let mut parameters = Vec::new();
        if let Ok(v) = serde_json::to_value(params) {
            flatten_parameters("", &v, &mut parameters);
        }
        Self {
            controller,
            state_source,
            scenario,
            parameters,
            obstacles_ned_m: Vec::new(),
        }
    }
}

/// What the node adds to a step for the log: the estimator's internals, the local frame, and
/// how the frame was scored against truth.
#[derive(Debug, Clone, Copy)]
pub struct StepContext<'a> {
    pub estimator: Option<&'a EstimatorFrontEnd>,
    pub local: Option<&'a LocalFrame>,
    pub score: &'a FrameScore,
}

/// The estimator's part of a step.
#[derive(Debug, Clone, Copy)]
struct EstimatorSnapshot {
    /// The estimate whether valid or not (`None` before the alignment).
    nav: Option<NavState>,
    valid: bool,
    /// Biases and 1-sigma uncertainties (after the alignment).
    filter: Option<(Vector3<f64>, Vector3<f64>, ErrorSigmas)>,
    fusions: StepFusions,
}

/// Everything one step published, as plain values (what the worker logs).
#[derive(Debug, Clone, Copy)]
struct Snapshot {
    sensors: SensorFrame,
    gps: Option<GpsFix>,
    truth: Option<TruthState>,
    battery: Option<link::battery::BatteryReading>,
    out: StepOutput,
    estimator: Option<EstimatorSnapshot>,
    local: Option<LocalFrame>,
    score: FrameScore,
}

impl Snapshot {
    fn of(input: &StepInput<'_>, out: &StepOutput, ctx: &StepContext<'_>) -> Self {
        Self {
            sensors: *input.sensors,
            gps: input.gps.copied(),
            truth: input.truth.copied(),
            battery: input.battery.copied(),
            out: *out,
            estimator: ctx.estimator.map(|est| EstimatorSnapshot {
                nav: est.nav_state(),
                valid: est.valid(),
                filter: est.eskf().map(|e| {
                    let x = e.nominal();
                    (x.accel_bias_frd_mps2, x.gyro_bias_frd_radps, e.sigmas())
                }),
                fusions: *est.last_step(),
            }),
            local: ctx.local.copied(),
            score: *ctx.score,
        }
    }
}

/// What the flight loop hands the worker, in order. (Nearly every item is a step, so steps are
/// stored inline: boxing them would cost an allocation per frame.)
#[allow(clippy::large_enum_variant)]
#[derive(Debug)]
enum Item {
    Info(Box<RunInfo>),
    Step(Snapshot),
    Event(u64, LogEvent),
    /// Answer once everything before has been handled.
    Sync(mpsc::Sender<()>),
}

/// Which flight-log file is open ([`FlightLogger::open_file_watch`]).
#[derive(Debug, Clone)]
pub struct OpenFileWatch(Arc<Mutex<Shared>>);

impl OpenFileWatch {
    /// The file being written now, as of its last open or close.
    pub fn current(&self) -> Option<PathBuf> {
        self.0.lock().ok()?.current.clone()
    }
}

/// What the worker tells the flight loop.
#[derive(Debug, Default)]
struct Shared {
    current: Option<PathBuf>,
    written: Vec<LoggedFlight>,
}

/// The worker thread and the batch being filled; or, inline, the files themselves.
#[derive(Debug)]
struct Worker {
    /// Logging in the flight loop's thread ([`FlightLogConfig::background`] false).
    inline: Option<Box<Files>>,
    tx: Option<SyncSender<Vec<Item>>>,
    batch: Vec<Item>,
    frames_in_batch: usize,
    last_send: Instant,
    thread: Option<std::thread::JoinHandle<()>>,
    shared: Arc<Mutex<Shared>>,
}

/// Records flights; see the module docs.
#[derive(Debug)]
pub struct FlightLogger {
    worker: Option<Worker>,
    info_sent: bool,
    last_step_us: Option<u64>,
    /// After [`Self::finish`]: every file written.
    finished: Option<Vec<LoggedFlight>>,
}

/// The worker's side: files and what the log knows about the flight.
#[derive(Debug)]
struct Files {
    config: Option<FlightLogConfig>,
    info: Option<RunInfo>,
    open: Option<OpenLog>,
    written: Vec<LoggedFlight>,
    pending: Vec<(u64, LogEvent)>,
    files_opened: u32,
    last_step_us: Option<u64>,
    /// Why the next file opens, for its log line (e.g. a simulator restart).
    next_open_reason: Option<String>,
    armed: bool,
    mode: String,
    flight_status: &'static str,
    /// Last known value of each parameter.
    parameters: BTreeMap<String, f64>,
    gcs_mission_seq: Option<u32>,
    /// Items in the mission flown (from MISSION_CURRENT).
    gcs_mission_total: u32,
    shared: Arc<Mutex<Shared>>,
}

fn status_name(s: FlightStatus) -> &'static str {
    match s {
        FlightStatus::Waiting => "waiting",
        FlightStatus::Flying => "flying",
        FlightStatus::Landed => "landed",
        FlightStatus::Terminated => "terminated",
    }
}

/// `YYYYMMDDTHHMMSSZ` of a UNIX time (proleptic Gregorian, UTC).
fn utc_stamp(unix_s: u64) -> String {
    let days = (unix_s / 86_400) as i64;
    let secs = unix_s % 86_400;
    // Howard Hinnant's civil_from_days.
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!(
        "{y:04}{m:02}{d:02}T{:02}{:02}{:02}Z",
        secs / 3600,
        secs / 60 % 60,
        secs % 60
    )
}

/// The UNIX time a flight log's name says it opened (`flight-YYYYMMDDTHHMMSSZ-...`, what
/// [`utc_stamp`] wrote); `None` for any other name.
pub fn log_name_time(name: &str) -> Option<u64> {
    let s = name.strip_prefix("flight-")?.get(..16)?;
    let b = s.as_bytes();
    if b[8] != b'T' || b[15] != b'Z' {
        return None;
    }
    let num = |r: std::ops::Range<usize>| s.get(r)?.parse::<i64>().ok();
    let (y, m, d) = (num(0..4)?, num(4..6)?, num(6..8)?);
    let (hh, mm, ss) = (num(9..11)?, num(11..13)?, num(13..15)?);
    if !(1..=12).contains(&m) || !(1..=31).contains(&d) || hh > 23 || mm > 59 || ss > 59 {
        return None;
    }
    // Howard Hinnant's days_from_civil, the inverse of utc_stamp's.
    let y = if m <= 2 { y - 1 } else { y };
    let era = y.div_euclid(400);
    let yoe = y - era * 400;
    let doy = (153 * ((m + 9) % 12) + 2) / 5 + d - 1;
    let doe = yoe * 365 + yoe / 4 - yoe / 100 + doy;
    let days = era * 146_097 + doe - 719_468;
    u64::try_from(days * 86_400 + hh * 3600 + mm * 60 + ss).ok()
}

/// Every numeric leaf of a serialized parameter struct, as `a.b[i]` names.
fn flatten_parameters(prefix: &str, v: &serde_json::Value, out: &mut Vec<(String, f64)>) {
    use serde_json::Value;
    match v {
        Value::Number(n) => {
            if let Some(x) = n.as_f64() {
                out.push((prefix.to_string(), x));
            }
        }
        Value::Bool(b) => out.push((prefix.to_string(), f64::from(u8::from(*b)))),
        Value::Array(a) => {
            for (i, x) in a.iter().enumerate() {
                flatten_parameters(&format!("{prefix}[{i}]"), x, out);
            }
        }
        Value::Object(m) => {
            for (k, x) in m {
                let name = if prefix.is_empty() {
                    k.clone()
                } else {
                    format!("{prefix}.{k}")
                };
                flatten_parameters(&name, x, out);
            }
        }
        // Strings (the controller and state-source choices) are in the metadata.
        Value::String(_) | Value::Null => {}
    }
}

impl FlightLogger {
    /// A logger writing into `config.dir`.
    pub fn new(config: FlightLogConfig) -> Self {
        Self::with_config(Some(config))
    }

    /// A logger that records nothing (`--no-log`).
    pub fn disabled() -> Self {
        Self::with_config(None)
    }

    /// [`Self::new`] or [`Self::disabled`]. Starts the worker thread (if it cannot start, the
    /// logger says so and records nothing).
    pub fn with_config(config: Option<FlightLogConfig>) -> Self {
        let worker = config.and_then(|c| match Worker::start(c) {
            Ok(w) => Some(w),
            Err(e) => {
                eprintln!("autopilot: cannot start the flight-log thread: {e}; no flight log");
                None
            }
        });
        Self {
            worker,
            info_sent: false,
            last_step_us: None,
            finished: None,
        }
    }

    /// A handle that tells, from another part of the node, which file is being written now
    /// (`None` when logging is off).
    pub fn open_file_watch(&self) -> Option<OpenFileWatch> {
        self.worker
            .as_ref()
            .map(|w| OpenFileWatch(Arc::clone(&w.shared)))
    }

    pub fn enabled(&self) -> bool {
        self.worker.is_some()
    }

    /// The file being written (waits for the worker to catch up).
    pub fn current_path(&mut self) -> Option<PathBuf> {
        let w = self.worker.as_mut()?;
        w.sync();
        w.shared.lock().ok()?.current.clone()
    }

    /// The files closed so far (waits for the worker to catch up; after [`Self::finish`]: all).
    pub fn written(&mut self) -> Vec<LoggedFlight> {
        if let Some(f) = &self.finished {
            return f.clone();
        }
        let Some(w) = self.worker.as_mut() else {
            return Vec::new();
        };
        w.sync();
        w.shared
            .lock()
            .map(|s| s.written.clone())
            .unwrap_or_default()
    }

    /// Every file of this process, in order: the closed ones, then the open one.
    pub fn paths(&mut self) -> Vec<PathBuf> {
        let mut v: Vec<PathBuf> = self.written().into_iter().map(|w| w.path).collect();
        if let Some(p) = self.current_path() {
            v.push(p);
        }
        v
    }

    /// The simulation time of the latest step, us (0 before the first), for events whose
    /// caller has no simulation time at hand.
    pub fn now_us(&self) -> u64 {
        self.last_step_us.unwrap_or(0)
    }

    /// Describes the run (before the first step; the first file's metadata and parameters).
    pub fn set_info(&mut self, info: RunInfo) {
        if let Some(w) = self.worker.as_mut() {
            self.info_sent = true;
            w.push(Item::Info(Box::new(info)));
        }
    }

    /// Records one core step: the frame's sensors and truth, the estimator, every stage of
    /// the control cascade, motors, status, cross-track (see the module docs for what goes
    /// into which file). The modes, arming and mission progress come as events.
    pub fn on_step(&mut self, input: &StepInput<'_>, out: &StepOutput, ctx: &StepContext<'_>) {
        let Some(w) = self.worker.as_mut() else {
            return;
        };
        if !self.info_sent {
            self.info_sent = true;
            w.push(Item::Info(Box::default()));
        }
        self.last_step_us = Some(input.sensors.time_us);
        w.push(Item::Step(Snapshot::of(input, out, ctx)));
        w.frames_in_batch += 1;
        if w.frames_in_batch >= BATCH_FRAMES {
            w.send();
        }
    }

    /// Records an event from outside the core (see [`LogEvent`]) at simulation time `time_us`
    /// (use the latest frame's, or [`Self::now_us`]). Before the first frame, events wait and
    /// go into the first file.
    pub fn on_event(&mut self, time_us: u64, event: LogEvent) {
        if let Some(w) = self.worker.as_mut() {
            w.push(Item::Event(time_us, event));
        }
    }

    /// Hands a batch older than 100 ms of wall time to the worker (call it every loop turn,
    /// so a slow or paused flight still reaches the disk; the worker flushes the file every second).
    pub fn poll(&mut self) {
        if let Some(w) = self.worker.as_mut() {
            if let Some(files) = &mut w.inline {
                files.poll();
            } else if !w.batch.is_empty() && w.last_send.elapsed() >= BATCH_MAX_AGE {
                w.send();
            }
        }
    }

    /// Closes the open file (summary and index written), stops the worker and returns every
    /// file written. Safe to call more than once.
    pub fn finish(&mut self) -> &[LoggedFlight] {
        if self.finished.is_none() {
            let written = self.worker.take().map(Worker::finish).unwrap_or_default();
            self.finished = Some(written);
        }
        self.finished.as_deref().unwrap_or_default()
    }
}

impl Worker {
    fn start(config: FlightLogConfig) -> std::io::Result<Self> {
        // Before the first frame: the schemas of every topic (see `prepare_schemas`).
        if let Err(e) = topics::prepare_schemas() {
            eprintln!("autopilot: flight log schemas: {e}");
        }
        let shared = Arc::new(Mutex::new(Shared::default()));
        let background = config.background;
        let files = Files::new(config, Arc::clone(&shared));
        if !background {
            return Ok(Self {
                inline: Some(Box::new(files)),
                tx: None,
                batch: Vec::new(),
                frames_in_batch: 0,
                last_send: Instant::now(),
                thread: None,
                shared,
            });
        }
        let (tx, rx) = mpsc::sync_channel::<Vec<Item>>(QUEUE_BATCHES);
        let thread = std::thread::Builder::new()
            .name("flight-log".into())
            .spawn(move || files.run(rx))?;
        Ok(Self {
            inline: None,
            tx: Some(tx),
            batch: Vec::with_capacity(BATCH_FRAMES + 8),
            frames_in_batch: 0,
            last_send: Instant::now(),
            thread: Some(thread),
            shared,
        })
    }

    fn push(&mut self, item: Item) {
        match &mut self.inline {
            Some(files) => files.handle(item),
            None => self.batch.push(item),
        }
    }

    fn send(&mut self) {
        self.frames_in_batch = 0;
        self.last_send = Instant::now();
        if self.batch.is_empty() {
            return;
        }
        let batch = std::mem::replace(&mut self.batch, Vec::with_capacity(BATCH_FRAMES + 8));
        if let Some(tx) = &self.tx {
            if tx.send(batch).is_err() {
                // The worker is gone (it printed why); stop handing it work.
                self.tx = None;
            }
        }
    }

    /// Waits until the worker has handled everything sent so far (at most 30 s).
    fn sync(&mut self) {
        let (ack_tx, ack_rx) = mpsc::channel();
        self.push(Item::Sync(ack_tx));
        self.send();
        let _ = ack_rx.recv_timeout(Duration::from_secs(30));
    }

    fn finish(mut self) -> Vec<LoggedFlight> {
        if let Some(mut files) = self.inline.take() {
            files.close("the autopilot stopped", true);
            files.publish();
        }
        self.send();
        drop(self.tx.take());
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
        self.shared
            .lock()
            .map(|s| s.written.clone())
            .unwrap_or_default()
    }
}

impl Drop for Worker {
    fn drop(&mut self) {
        if let Some(mut files) = self.inline.take() {
            files.close("the autopilot stopped", true);
        }
        self.send();
        drop(self.tx.take());
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

impl Files {
    fn new(config: FlightLogConfig, shared: Arc<Mutex<Shared>>) -> Self {
        Self {
            config: Some(config),
            info: None,
            open: None,
            written: Vec::new(),
            pending: Vec::new(),
            files_opened: 0,
            last_step_us: None,
            next_open_reason: None,
            armed: false,
            mode: INITIAL_MODE.into(),
            flight_status: status_name(FlightStatus::Waiting),
            parameters: BTreeMap::new(),
            gcs_mission_seq: None,
            gcs_mission_total: 0,
            shared,
        }
    }

    /// The worker thread: handles batches in order; flushes while idle; closes the files when
    /// the flight loop finishes (or goes away).
    fn run(mut self, rx: Receiver<Vec<Item>>) {
        loop {
            match rx.recv_timeout(Duration::from_millis(250)) {
                Ok(batch) => {
                    for item in batch {
                        self.handle(item);
                    }
                    self.poll();
                }
                Err(RecvTimeoutError::Timeout) => self.poll(),
                Err(RecvTimeoutError::Disconnected) => break,
            }
        }
        self.close("the autopilot stopped", true);
        self.publish();
    }

    fn handle(&mut self, item: Item) {
        match item {
            Item::Info(i) => self.info = Some(*i),
            Item::Step(s) => self.on_step(&s),
            Item::Event(t, e) => self.on_event(t, e),
            Item::Sync(ack) => {
                self.publish();
                let _ = ack.send(());
            }
        }
    }

    /// Tells the flight loop which files exist.
    fn publish(&self) {
        if let Ok(mut s) = self.shared.lock() {
            s.current = self.open.as_ref().map(|o| o.rec.path().to_path_buf());
            s.written = self.written.clone();
        }
    }

    fn on_step(&mut self, snap: &Snapshot) {
        if self.config.is_none() {
            return;
        }
        let t = snap.sensors.time_us;
        if self.last_step_us.is_some_and(|last| t < last) {
            let why = format!(
                "the simulator restarted (time went back from {:.3} s to {:.3} s)",
                self.last_step_us.unwrap_or(0) as f64 * 1e-6,
                t as f64 * 1e-6
            );
            self.close(&why, false);
            self.next_open_reason = Some(why);
            self.armed = false;
        }
        self.last_step_us = Some(t);
        if self.open.is_none() {
            if let Err(e) = self.open_file(t, snap) {
                self.fail(e);
                return;
            }
            self.publish();
        }
        if let Err(e) = self
            .record_step(t, snap)
            .and_then(|()| self.open.as_mut().map_or(Ok(()), |o| o.rec.end_frame()))
        {
            self.fail(e);
            return;
        }
        let after_us = self
            .config
            .as_ref()
            .map_or(0, |c| (c.ground_after_disarm_s.max(0.0) * 1e6) as u64);
        let close_now = self.open.as_ref().is_some_and(|o| {
            o.disarmed_at_us
                .is_some_and(|d| t.saturating_sub(d) >= after_us)
        });
        if close_now {
            self.close(
                &format!("{:.1} s after disarming", after_us as f64 * 1e-6),
                false,
            );
            self.publish();
        }
    }

    fn on_event(&mut self, time_us: u64, event: LogEvent) {
        if self.config.is_none() {
            return;
        }
        if self.open.is_none() {
            if self.pending.len() < MAX_PENDING_EVENTS {
                self.pending.push((time_us, event));
            }
            return;
        }
        if let Err(e) = self.write_event(time_us, event) {
            self.fail(e);
        }
    }

    /// Flushes the open file when its flush interval has passed.
    fn poll(&mut self) {
        if let Some(o) = &mut self.open {
            if let Err(e) = o.rec.flush_if_due() {
                self.fail(e);
            }
        }
    }

    fn fail(&mut self, e: RecorderError) {
        eprintln!("autopilot: flight log error: {e}; logging stopped for this run");
        if let Some(o) = self.open.take() {
            // Dropping the recorder finishes what it can of the file.
            let path = o.rec.path().to_path_buf();
            drop(o);
            self.written.push(LoggedFlight {
                path,
                messages: 0,
                bytes: 0,
                armed: self.armed,
            });
        }
        self.config = None;
        self.publish();
    }

    fn open_file(&mut self, t_us: u64, snap: &Snapshot) -> Result<(), RecorderError> {
        let (Some(config), Some(info)) = (&self.config, &self.info) else {
            return Ok(());
        };
        self.files_opened += 1;
        let unix_s = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_secs());
        let path = config.dir.join(format!(
            "flight-{}-p{}-{}.mcap",
            utc_stamp(unix_s),
            std::process::id(),
            self.files_opened
        ));
        std::fs::create_dir_all(&config.dir).map_err(|source| RecorderError::Create {
            path: config.dir.clone(),
            source,
        })?;
        let seed = config
            .extra_metadata
            .get("seed")
            .and_then(|s| s.parse().ok())
            .unwrap_or(0);
        let mut meta = FlightMetadata::new(
            &config.vehicle,
            &info.controller,
            info.state_source,
            info.scenario.unwrap_or(""),
            seed,
        );
        meta.extra = config.extra_metadata.clone();
        meta.extra.remove("seed");
        meta.extra
            .insert("file_index".into(), self.files_opened.to_string());
        if let Some(l) = &snap.local {
            meta.home = format!(
                "{},{},{}",
                l.home.lat_deg, l.home.lon_deg, l.home.alt_amsl_m
            );
        }
        let rec = FlightRecorder::create_with_options(&path, &meta, config.recorder.clone())?;
        eprintln!("autopilot: flight log {}", path.display());
        self.open = Some(OpenLog {
            rec,
            event_floor_us: t_us,
            ever_armed: false,
            disarmed_at_us: None,
            home_written: snap.local.is_some(),
            cascade_due: None,
            map_chunks: 0,
        });

        let why = self
            .next_open_reason
            .take()
            .map_or(String::new(), |w| format!(" after {w}"));
        let status = self.status_record();
        let o = self.open.as_mut().expect("opened above");
        o.rec.record(
            topics::LOG,
            t_us,
            &Log::new(
                t_us,
                LogLevel::Info,
                "autopilot",
                format!("flight log {} opened{why}", self.files_opened),
            ),
        )?;
        // The world's blocks in the 3D scene, for the whole file.
        if let Some(info) = self.info.as_ref().filter(|i| !i.obstacles_ned_m.is_empty()) {
            o.rec.record(
                topics::SCENE_MISSION,
                t_us,
                &SceneUpdate::world(t_us, &info.obstacles_ned_m),
            )?;
        }
        // Parameters at start: every numeric field of the typed parameters (their values now).
        let params = self
            .info
            .as_ref()
            .map(|i| i.parameters.clone())
            .unwrap_or_default();
        for (name, value) in params {
            let known = self.parameters.entry(name.clone()).or_insert(value);
            o.rec.record(
                topics::PARAMETERS,
                t_us,
                &ParameterRecord {
                    name,
                    value: *known,
                    previous: None,
                    reason: ParameterReason::Initial,
                    source: None,
                },
            )?;
        }
        o.rec.record(topics::VEHICLE_STATUS, t_us, &status)?;
        for (t, ev) in std::mem::take(&mut self.pending) {
            self.write_event(t, ev)?;
        }
        Ok(())
    }

    fn status_record(&self) -> VehicleStatusRecord {
        VehicleStatusRecord {
            mode: self.mode.clone(),
            armed: self.armed,
            flight_status: self.flight_status.into(),
            state_source: self.info.as_ref().map(|i| i.state_source.into()),
        }
    }

    /// Closes the open file. `at_exit`: a file that never armed is dropped when an earlier one
    /// holds a flight.
    fn close(&mut self, why: &str, at_exit: bool) {
        let Some(mut o) = self.open.take() else {
            return;
        };
        if let Some((tp, prev, scored)) = o.cascade_due.take() {
            let _ = Self::record_cascade(&mut o.rec, tp, &prev, scored);
        }
        let t = o.event_floor_us.max(self.last_step_us.unwrap_or(0));
        let _ = o.rec.record(
            topics::LOG,
            t,
            &Log::new(
                t,
                LogLevel::Info,
                "autopilot",
                format!("flight log closed: {why}"),
            ),
        );
        let path = o.rec.path().to_path_buf();
        let armed = o.ever_armed;
        match o.rec.finish() {
            Ok(s) => {
                let redundant = at_exit && !armed && self.written.iter().any(|w| w.armed);
                if redundant && std::fs::remove_file(&path).is_ok() {
                    return;
                }
                eprintln!(
                    "autopilot: flight log {} closed ({why}): {} messages, {:.1} kB",
                    path.display(),
                    s.messages,
                    s.bytes as f64 / 1000.0
                );
                self.written.push(LoggedFlight {
                    path,
                    messages: s.messages,
                    bytes: s.bytes,
                    armed,
                });
            }
            Err(e) => {
                eprintln!("autopilot: flight log error: {e}");
                self.written.push(LoggedFlight {
                    path,
                    messages: 0,
                    bytes: 0,
                    armed,
                });
            }
        }
    }

    /// A time for the event topics: never before the latest one written there.
    fn stamp(o: &mut OpenLog, t_us: u64) -> u64 {
        let t = t_us.max(o.event_floor_us);
        o.event_floor_us = t;
        t
    }

    fn log_line(
        o: &mut OpenLog,
        t_us: u64,
        level: LogLevel,
        text: String,
    ) -> Result<(), RecorderError> {
        let t = Self::stamp(o, t_us);
        o.rec
            .record(topics::LOG, t, &Log::new(t, level, "autopilot", text))?;
        Ok(())
    }

    /// Arming changed (from a step or an event): status, log line, the file's lifecycle.
    fn set_armed(
        &mut self,
        t_us: u64,
        armed: bool,
        reason: &str,
        state_source: Option<String>,
    ) -> Result<(), RecorderError> {
        let Some(o) = self.open.as_mut() else {
            return Ok(());
        };
        if armed == self.armed {
            if !reason.is_empty() {
                let what = if armed { "armed" } else { "disarmed" };
                Self::log_line(o, t_us, LogLevel::Info, format!("{what}: {reason}"))?;
            }
            return Ok(());
        }
        self.armed = armed;
        if armed {
            o.ever_armed = true;
            o.disarmed_at_us = None;
        } else {
            o.disarmed_at_us = Some(t_us);
        }
        let t = Self::stamp(o, t_us);
        o.rec.record(
            topics::VEHICLE_STATUS,
            t,
            &VehicleStatusRecord {
                mode: self.mode.clone(),
                armed,
                flight_status: self.flight_status.into(),
                state_source,
            },
        )?;
        let what = if armed { "armed" } else { "disarmed" };
        let text = if reason.is_empty() {
            what.to_string()
        } else {
            format!("{what}: {reason}")
        };
        Self::log_line(o, t, LogLevel::Info, text)
    }

    fn write_status(
        &mut self,
        t_us: u64,
        state_source: Option<String>,
    ) -> Result<(), RecorderError> {
        let Some(o) = self.open.as_mut() else {
            return Ok(());
        };
        let t = Self::stamp(o, t_us);
        o.rec.record(
            topics::VEHICLE_STATUS,
            t,
            &VehicleStatusRecord {
                mode: self.mode.clone(),
                armed: self.armed,
                flight_status: self.flight_status.into(),
                state_source,
            },
        )?;
        Ok(())
    }

    fn record_step(&mut self, t: u64, snap: &Snapshot) -> Result<(), RecorderError> {
        let local = snap.local;
        let out = &snap.out;
        {
            let o = self.open.as_mut().expect("open during a step");
            Self::record_sensors(o, t, &snap.sensors, snap.gps.as_ref(), local.as_ref())?;
            if !o.home_written {
                if let Some(l) = &local {
                    let mut m = BTreeMap::new();
                    m.insert(
                        "home".to_string(),
                        format!(
                            "{},{},{}",
                            l.home.lat_deg, l.home.lon_deg, l.home.alt_amsl_m
                        ),
                    );
                    o.rec.add_metadata(METADATA_NAME, m)?;
                    o.home_written = true;
                }
            }
            let rec = &mut o.rec;
            if let Some(b) = &snap.battery {
                rec.record(topics::BATTERY, t, &BatteryRecord::new(b))?;
            }

            // Estimator.
            if let Some(est) = &snap.estimator {
                rec.record_fusions(t, &est.fusions)?;
                let want_state = rec.wants(topics::ESTIMATOR_STATE, t);
                let want_pose = rec.wants(topics::POSE_ESTIMATE, t);
                let want_tf = rec.wants(topics::TF, t);
                let want_fix = rec.wants(topics::LOCATION_ESTIMATE, t);
                if want_state || want_pose || want_tf || want_fix {
                    if let Some(nav) = est.nav {
                        if want_state {
                            let mut r = EstimatorStateRecord::from_nav(&nav, est.valid);
                            if let Some((accel_bias, gyro_bias, sigmas)) = &est.filter {
                                r = r
                                    .with_biases(accel_bias, gyro_bias)
                                    .with_sigma(StateSigmas::from_eskf(sigmas));
                            }
                            rec.record(topics::ESTIMATOR_STATE, t, &r)?;
                        }
                        if want_pose {
                            rec.record(
                                topics::POSE_ESTIMATE,
                                t,
                                &PoseInFrame::from_ned(t, &nav.pos_ned_m, &nav.attitude),
                            )?;
                        }
                        if want_tf {
                            rec.record(
                                topics::TF,
                                t,
                                &FrameTransform::body_from_ned(t, &nav.pos_ned_m, &nav.attitude),
                            )?;
                        }
                        if let (true, Some(l)) = (want_fix, &local) {
                            let g = l.to_geodetic(&nav.pos_ned_m);
                            let s = est.filter.map(|(_, _, s)| s.pos_ned_m);
                            let (sh, sv) = s.map_or((f64::NAN, f64::NAN), |s| (s.x.max(s.y), s.z));
                            rec.record(
                                topics::LOCATION_ESTIMATE,
                                t,
                                &LocationFix::new(t, g.lat_deg, g.lon_deg, g.alt_amsl_m, sh, sv),
                            )?;
                        }
                    }
                }
            }

            // Ground truth.
            if let (Some(tr), Some(l)) = (&snap.truth, &local) {
                if rec.wants(topics::TRUTH, t) {
                    rec.record(topics::TRUTH, t, &TruthStateRecord::new(tr, l))?;
                }
                if rec.wants(topics::POSE_TRUTH, t) {
                    rec.record(
                        topics::POSE_TRUTH,
                        t,
                        &PoseInFrame::from_ned(t, &l.to_ned(&tr.position), &tr.attitude),
                    )?;
                }
            }

            // The cascade, top to bottom: the previous frame's (see `OpenLog::cascade_due`).
            if let Some((tp, prev, scored)) = o.cascade_due.take() {
                Self::record_cascade(&mut o.rec, tp, &prev, scored)?;
            }
            o.cascade_due = Some((t, *out, snap.score.scored));
        }

        // Status and arming (the mode comes as an event; arming too, with its reason: a step
        // that finds it changed without one records it here).
        let state_source = || self.info.as_ref().map(|i| i.state_source.to_string());
        let flight_status = status_name(out.status);
        let status_changed = flight_status != self.flight_status;
        self.flight_status = flight_status;
        if out.command.armed != self.armed {
            let state_source = state_source();
            self.set_armed(t, out.command.armed, "commander", state_source)?;
        } else if status_changed {
            let state_source = state_source();
            self.write_status(t, state_source)?;
        }
        if let Some(c) = &out.cross_track {
            let o = self.open.as_mut().expect("open during a step");
            if o.rec.wants(topics::CROSS_TRACK, t) {
                let r = CrossTrackRecord::from_commander(c, snap.score.path_deviation_m);
                o.rec.record(topics::CROSS_TRACK, t, &r)?;
            }
            if o.rec.wants(topics::MISSION_PROGRESS, t) {
                let r = MissionProgressRecord {
                    current_seq: u32::from(c.target_seq),
                    total_items: self.gcs_mission_total,
                    item: "waypoint".into(),
                    target_ned_m: Some(Vec3::rounded(&c.leg_to_ned_m, 4)),
                    distance_to_target_m: Some(round_dp(c.wp_distance_m, 4)),
                };
                o.rec.record(topics::MISSION_PROGRESS, t, &r)?;
            }
        }
        Ok(())
    }

    /// The control cascade's records of one frame (setpoints at every stage, wrench, motors).
    fn record_cascade(
        rec: &mut FlightRecorder,
        t: u64,
        out: &StepOutput,
        scored: bool,
    ) -> Result<(), RecorderError> {
        if let Some(s) = &out.setpoint {
            if rec.wants(topics::SETPOINT_POSITION, t) {
                rec.record(
                    topics::SETPOINT_POSITION,
                    t,
                    &PositionSetpointRecord::new(s).with_scored(scored),
                )?;
            }
        }
        if let Some(st) = &out.stages {
            if rec.wants(topics::SETPOINT_VELOCITY, t) {
                rec.record(
                    topics::SETPOINT_VELOCITY,
                    t,
                    &VelocitySetpointRecord::new(&st.velocity),
                )?;
            }
            if rec.wants(topics::SETPOINT_ATTITUDE, t) {
                rec.record(
                    topics::SETPOINT_ATTITUDE,
                    t,
                    &AttitudeSetpointRecord::new(&st.attitude),
                )?;
            }
            if let Some(r) = &st.rates {
                if rec.wants(topics::SETPOINT_RATES, t) {
                    rec.record(topics::SETPOINT_RATES, t, &RateSetpointRecord::new(r))?;
                }
            }
        }
        if let Some(w) = &out.wrench {
            if rec.wants(topics::THRUST_TORQUE, t) {
                rec.record(topics::THRUST_TORQUE, t, &ThrustTorqueRecord::new(w))?;
            }
        }
        if rec.wants(topics::MOTORS, t) {
            rec.record(topics::MOTORS, t, &MotorsRecord::new(&out.motors))?;
        }
        Ok(())
    }

    fn record_sensors(
        o: &mut OpenLog,
        t: u64,
        sensors: &SensorFrame,
        gps: Option<&GpsFix>,
        local: Option<&LocalFrame>,
    ) -> Result<(), RecorderError> {
        let rec = &mut o.rec;
        rec.record_imu(sensors)?;
        if let Some(b) = &sensors.baro {
            rec.record_baro(t, BaroRecord::new(b))?;
        }
        if let Some(m) = &sensors.mag_frd_gauss {
            rec.record_mag(t, MagRecord::new(m))?;
        }
        if let Some(g) = gps {
            rec.record(topics::GPS, t, &GpsRecord::new(g, local))?;
            rec.record(
                topics::LOCATION,
                t,
                &LocationFix::new(
                    t,
                    g.position.lat_deg,
                    g.position.lon_deg,
                    g.position.alt_amsl_m,
                    g.eph_m,
                    g.epv_m,
                ),
            )?;
        }
        Ok(())
    }

    fn write_event(&mut self, time_us: u64, event: LogEvent) -> Result<(), RecorderError> {
        match event {
            LogEvent::Armed { reason } => return self.set_armed(time_us, true, &reason, None),
            LogEvent::Disarmed { reason } => return self.set_armed(time_us, false, &reason, None),
            LogEvent::ModeChanged { mode } => {
                if mode != self.mode {
                    self.mode = mode;
                    self.write_status(time_us, None)?;
                    let text = format!("mode {}", self.mode);
                    if let Some(o) = self.open.as_mut() {
                        Self::log_line(o, time_us, LogLevel::Info, text)?;
                    }
                }
                return Ok(());
            }
            _ => {}
        }
        let Some(o) = self.open.as_mut() else {
            return Ok(());
        };
        let t = Self::stamp(o, time_us);
        match event {
            LogEvent::Armed { .. } | LogEvent::Disarmed { .. } | LogEvent::ModeChanged { .. } => {}
            LogEvent::MissionItemReached {
                seq,
                item,
                target_ned_m,
            } => {
                o.rec.record(
                    topics::MISSION_EVENTS,
                    t,
                    &MissionEventRecord {
                        seq,
                        event: MissionEventKind::Reached,
                        item,
                        target_ned_m: target_ned_m.map(|p| Vec3::rounded(&p, 4)),
                        detail: None,
                    },
                )?;
            }
            LogEvent::MissionCurrent {
                seq,
                total,
                item,
                target_ned_m,
            } => {
                self.gcs_mission_total = total;
                if self.gcs_mission_seq != Some(seq) {
                    self.gcs_mission_seq = Some(seq);
                    o.rec.record(
                        topics::MISSION_EVENTS,
                        t,
                        &MissionEventRecord {
                            seq,
                            event: if seq >= total {
                                MissionEventKind::Completed
                            } else {
                                MissionEventKind::Started
                            },
                            item: item.clone(),
                            target_ned_m: target_ned_m.map(|p| Vec3::rounded(&p, 4)),
                            detail: Some(format!("current item {seq} of {total}")),
                        },
                    )?;
                }
                o.rec.record_event(
                    topics::MISSION_PROGRESS,
                    t,
                    &MissionProgressRecord {
                        current_seq: seq,
                        total_items: total,
                        item,
                        target_ned_m: target_ned_m.map(|p| Vec3::rounded(&p, 4)),
                        distance_to_target_m: None,
                    },
                )?;
            }
            LogEvent::StatusText { severity, text } => {
                o.rec.record(
                    topics::LOG,
                    t,
                    &Log::new(t, LogLevel::from_mav_severity(severity), "STATUSTEXT", text),
                )?;
            }
            LogEvent::GcsCommand {
                command_id,
                name,
                result,
                link,
                source_system,
                source_component,
            } => {
                o.rec.record(
                    topics::GCS_COMMANDS,
                    t,
                    &GcsCommandRecord {
                        command: name,
                        command_id: Some(u32::from(command_id)),
                        params: Vec::new(),
                        source_system,
                        source_component,
                        result,
                        link: Some(link),
                        detail: None,
                    },
                )?;
            }
            LogEvent::ParameterSet { name, value } => {
                let previous = self.parameters.insert(name.clone(), value);
                o.rec.record(
                    topics::PARAMETERS,
                    t,
                    &ParameterRecord {
                        name,
                        value,
                        previous,
                        reason: ParameterReason::Changed,
                        source: None,
                    },
                )?;
            }
            LogEvent::Failsafe {
                kind,
                action,
                active,
                text,
            } => {
                let line = format!(
                    "failsafe {kind} {}: {action}{}",
                    if active { "triggered" } else { "cleared" },
                    if text.is_empty() {
                        String::new()
                    } else {
                        format!(" ({text})")
                    }
                );
                o.rec.record(
                    topics::FAILSAFE,
                    t,
                    &FailsafeRecord {
                        kind,
                        action,
                        active,
                        detail: text,
                    },
                )?;
                let level = if active {
                    LogLevel::Warning
                } else {
                    LogLevel::Info
                };
                o.rec
                    .record(topics::LOG, t, &Log::new(t, level, "autopilot", line))?;
            }
            LogEvent::PlanUploaded {
                mission_type,
                items,
                waypoints_ned_m,
            } => {
                o.rec.record(
                    topics::MISSION_EVENTS,
                    t,
                    &MissionEventRecord {
                        seq: 0,
                        event: MissionEventKind::Loaded,
                        item: mission_type.clone(),
                        target_ned_m: None,
                        detail: Some(format!("{items} items uploaded")),
                    },
                )?;
                o.rec.record(
                    topics::LOG,
                    t,
                    &Log::new(
                        t,
                        LogLevel::Info,
                        "autopilot",
                        format!("{mission_type} plan uploaded: {items} items"),
                    ),
                )?;
                if !waypoints_ned_m.is_empty() {
                    Self::write_mission_scene(o, t, waypoints_ned_m, Vec::new())?;
                }
            }
            LogEvent::MissionPath {
                waypoints_ned_m,
                fence_ned_m,
            } => {
                Self::write_mission_scene(o, t, waypoints_ned_m, fence_ned_m)?;
            }
            LogEvent::RoutePlanned {
                to_seq,
                points_ned_m,
                length_m,
            } => {
                let to = to_seq.map_or(String::new(), |s| format!(" to item {s}"));
                o.rec.record(
                    topics::LOG,
                    t,
                    &Log::new(
                        t,
                        LogLevel::Info,
                        "autopilot",
                        format!(
                            "route planned{to}: {} points, {length_m:.2} m",
                            points_ned_m.len().saturating_sub(1)
                        ),
                    ),
                )?;
                o.rec.record(
                    topics::SCENE_MISSION,
                    t,
                    &SceneUpdate::route(t, &points_ned_m),
                )?;
            }
            LogEvent::Replanned {
                reason,
                points_ned_m,
                local_goal_ned_m,
                trajectory,
                new_occupied_ned_m,
                voxel_m,
            } => {
                o.rec.record(
                    topics::LOG,
                    t,
                    &Log::new(
                        t,
                        LogLevel::Debug,
                        "autopilot",
                        format!(
                            "replanned ({reason}): {} points to the local goal ({:.2}, {:.2}, {:.2}) NED, {trajectory}",
                            points_ned_m.len().saturating_sub(1),
                            local_goal_ned_m.x,
                            local_goal_ned_m.y,
                            local_goal_ned_m.z
                        ),
                    ),
                )?;
                o.rec.record(
                    topics::SCENE_MISSION,
                    t,
                    &SceneUpdate::replan(t, &points_ned_m, &local_goal_ned_m),
                )?;
                if !new_occupied_ned_m.is_empty() {
                    o.map_chunks += 1;
                    o.rec.record(
                        topics::SCENE_MISSION,
                        t,
                        &SceneUpdate::map_voxels(t, o.map_chunks, &new_occupied_ned_m, voxel_m),
                    )?;
                }
            }
        }
        Ok(())
    }

    /// The mission's waypoints (and the geofence) in Foxglove's 3D panel.
    fn write_mission_scene(
        o: &mut OpenLog,
        t: u64,
        waypoints: Vec<(u32, Vector3<f64>)>,
        fence_ned_m: Vec<Vector3<f64>>,
    ) -> Result<(), RecorderError> {
        let scene = MissionScene {
            waypoints,
            acceptance_radius_m: ACCEPTANCE_RADIUS_M,
            fence_ned_m,
            ..MissionScene::default()
        };
        o.rec
            .record(topics::SCENE_MISSION, t, &SceneUpdate::mission(t, &scene))?;
        Ok(())
    }
}

impl Drop for FlightLogger {
    fn drop(&mut self) {
        self.finish();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_log_name_gives_back_the_utc_second_its_stamp_was_written_for() {
        for t in [0, 951_782_400, 1_798_099_187, 4_102_444_799] {
            let name = format!("flight-{}-p1-1.mcap", utc_stamp(t));
            assert_eq!(log_name_time(&name), Some(t), "{name}");
        }
        assert_eq!(log_name_time("notes.mcap"), None);
        assert_eq!(log_name_time("flight-20261324T075947Z-p1-1.mcap"), None);
    }

    #[test]
    fn utc_stamps_match_known_dates() {
        assert_eq!(utc_stamp(0), "19700101T000000Z");
        assert_eq!(utc_stamp(951_782_400), "20000229T000000Z");
        assert_eq!(utc_stamp(1_700_000_000), "20231114T221320Z");
    }

    #[test]
    fn parameters_flatten_to_dotted_names() {
        let v = serde_json::json!({"a": 1.5, "b": {"c": [1, 2], "d": true, "e": "x"}});
        let mut out = Vec::new();
        flatten_parameters("", &v, &mut out);
        assert_eq!(
            out,
            vec![
                ("a".to_string(), 1.5),
                ("b.c[0]".to_string(), 1.0),
                ("b.c[1]".to_string(), 2.0),
                ("b.d".to_string(), 1.0),
            ]
        );
    }
}
