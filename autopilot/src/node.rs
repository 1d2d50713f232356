//! The autopilot's I/O shell for the simulator link.
//!
//! Receives the simulator's frame datagrams (HIL_SENSOR, HIL_GPS, HIL_STATE_QUATERNION for one
//! time t), steps the core once per new t, and answers with HIL_ACTUATOR_CONTROLS for t.
//!
//! * Until frames arrive it sends a HEARTBEAT to the simulator every 200 ms (wall clock) and says
//!   it is waiting; the simulator answers whoever talks to it.
//! * A repeated frame (the simulator re-sends when an answer was lost) gets the same answer
//!   again without stepping the core.
//! * A frame older than the last one means the simulator restarted: the core is reset.
//! * If the simulator goes silent, the node says so and keeps announcing itself.
//!
//! Ground stations are served from the same thread: their links' receive threads forward
//! datagrams over a channel and wake the simulator socket, the [`GcsServer`] acts on the core,
//! and its answers and telemetry go out on the links. The plan and changed parameters are
//! saved to the data directory whenever they change.
//! * Every stepped frame goes to the [`FlightLogger`] after it is answered (one MCAP file per
//!   flight, see [`crate::log::flight`]); the logs are closed at exit, also on SIGINT/SIGTERM.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use link::codec::{encode, encode_raw_v2, Decoder};
use link::hil::{GpsFix, SensorFrame, TruthState};
use link::mavlink::{MavHeader, MavlinkVersion};
use link::udp::{LockstepSocket, MAX_DATAGRAM};
use link::MavMessage;
use serde::Serialize;

use crate::commander::{FlightMode, ParamStore, VehicleEvent};
use crate::core::{Autopilot, FlightStatus, StepInput};
use crate::datadir::DataDir;
use crate::gcs::io::{LinkSpec, Links};
use crate::gcs::{Dest, GcsServer, GcsStats, Outgoing};

use crate::estimation::eskf::frontend::EstimatorStats;
use crate::log::{FlightLogConfig, FlightLogger};
use crate::observer::FlightObserver;
use crate::score::{EstimatorSummary, ScoreSummary};

#[derive(Debug, Clone)]
pub struct NodeOptions {
    pub sim: SocketAddr,
    pub bind: SocketAddr,
    /// Wall-clock silence after which the simulator is reported missing.
    pub sim_timeout: Duration,
    /// Exit once the scenario has landed and disarmed.
    pub exit_when_landed: bool,
    /// Hold the lockstep from "ready to arm" until a ground station has armed and picked a
    /// mode (at most this long): see [`ArmHold`].
    pub hold_for_arm: Option<Duration>,
    pub report: Option<PathBuf>,
    pub spin: Duration,
    pub vehicle: String,
    /// Ground-station links.
    pub gcs: Vec<LinkSpec>,
    /// Where the plan and parameters persist (None: nothing is stored).
    pub data_dir: Option<PathBuf>,
    /// Flight logs (`None`: none are written).
    pub log: Option<FlightLogConfig>,
}

/// Written as JSON to `--report` at exit.
#[derive(Debug, Clone, Serialize)]
pub struct Report {
    /// `landed` (scenario flown, landed, disarmed) or `stopped`.
    pub outcome: &'static str,
    pub vehicle: String,
    pub scenario: Option<&'static str>,
    pub controller: String,
    pub estimator: &'static str,
    pub sim_time_s: f64,
    pub landed_at_s: Option<f64>,
    /// Simulation time of the first arming.
    pub armed_at_s: Option<f64>,
    /// True distance from the planned path over the waypoint runs of missions, m.
    pub max_cross_track_m: Option<f64>,
    pub rms_cross_track_m: Option<f64>,
    pub frames: u64,
    pub duplicate_frames: u64,
    pub simulator_restarts: u64,
    pub link_bad_crc: u64,
    pub link_truncated: u64,
    pub link_unknown_ids: u64,
    #[serde(flatten)]
    pub score: ScoreSummary,
    #[serde(flatten)]
    pub estimator_score: EstimatorSummary,
    /// Fraction of all GPS, baro and mag fusions whose innovation test ratio was below 1.
    pub innovation_pass_fraction: Option<f64>,
    pub estimator_stats: Option<EstimatorStats>,
    pub gcs: GcsStats,
    /// What the ground-station links' decoders skipped (all links together).
    pub gcs_link_bad_crc: u64,
    pub gcs_link_truncated: u64,
    pub gcs_link_unknown_ids: u64,
    /// Flight mode at exit (PX4 name).
    pub mode: &'static str,
    pub mission_items: usize,
    pub fence_items: usize,
    pub rally_items: usize,
    /// Missions reached, in order (MISSION_ITEM_REACHED seqs).
    pub items_reached: Vec<u16>,
    /// The flight log of this run (the last one when there were several flights).
    pub log_path: Option<String>,
    /// Every flight log of this run, in order.
    pub log_paths: Vec<String>,
}

/// Fraction of gated fusions (every aiding source) with a test ratio below 1.
pub fn pass_fraction(s: &EstimatorStats) -> f64 {
    let all = [s.gps_pos, s.gps_vel, s.baro, s.mag, s.drag];
    let accepted: u64 = all.iter().map(|c| c.accepted).sum();
    let gated: u64 = all.iter().map(|c| c.accepted + c.rejected).sum();
    if gated == 0 {
        1.0
    } else {
        accepted as f64 / gated as f64
    }
}

const HEARTBEAT_INTERVAL: Duration = Duration::from_millis(200);
const SYSTEM_ID: u32 = 1;
const COMPONENT_ID: u8 = 1;

/// One simulator frame being assembled from a datagram.
#[derive(Debug, Default)]
struct Incoming {
    sensors: Option<SensorFrame>,
    gps: Option<GpsFix>,
    truth: Option<TruthState>,
}

pub fn run(
    ap: &mut Autopilot,
    opts: &NodeOptions,
    stop: Arc<AtomicBool>,
) -> std::io::Result<Report> {
    let mut socket = LockstepSocket::bind(opts.bind, opts.spin)?;
    if let Ok(local) = socket.local_addr() {
        // A stop (stdin closed, SIGTERM) wakes the wait for the simulator's frame.
        link::shutdown::wake_on_stop(local);
    }
    eprintln!(
        "autopilot: {} ({} control, {} state); waiting for the simulator at udp://{}",
        opts.vehicle,
        ap.controller(),
        ap.state_source(),
        opts.sim
    );
    let links = Links::open(&opts.gcs, socket.local_addr().ok())?;
    for (spec, bound) in links.specs().iter().zip(&links.bound) {
        eprintln!("autopilot: ground-station link {spec} (local {bound})");
    }
    let mut gcs = GcsServer::new(links.len());
    gcs.set_link_names(links.specs().iter().map(|s| s.to_string()).collect());
    let mut gcs_decoders: Vec<Decoder> = (0..links.len()).map(|_| Decoder::new()).collect();
    let mut gcs_seq = vec![0u8; links.len()];
    let data = match &opts.data_dir {
        Some(d) => Some(DataDir::open(d).map_err(std::io::Error::other)?),
        None => None,
    };
    if let Some(d) = &data {
        load_data(d, ap, &mut gcs);
    }
    let started = Instant::now();
    let mut last_tick: Option<Instant> = None;
    let mut armed_at_s: Option<f64> = None;
    let mut decoder = Decoder::new();
    let mut rx = [0u8; MAX_DATAGRAM];
    let mut tx = Vec::with_capacity(128);
    let mut seq: u8 = 0;
    let mut last_time: Option<u64> = None;
    let mut last_answer: Vec<u8> = Vec::new();
    let mut last_heard = Instant::now();
    let mut last_heartbeat: Option<Instant> = None;
    let mut connected = false;
    let mut silent_reported = false;
    let (mut frames, mut duplicates, mut restarts) = (0u64, 0u64, 0u64);
    let mut outcome = "stopped";
    let mut obs = FlightObserver::new(ap, FlightLogger::with_config(opts.log.clone()));
    let mut arm_hold = opts.hold_for_arm.map(ArmHold::new);

    while !stop.load(Ordering::Relaxed) {
        let announce = !connected || last_heard.elapsed() > opts.sim_timeout;
        if announce && last_heartbeat.is_none_or(|t| t.elapsed() >= HEARTBEAT_INTERVAL) {
            tx.clear();
            encode(
                MavlinkVersion::V2,
                header(&mut seq),
                &crate::gcs::telemetry::heartbeat(ap),
                &mut tx,
            );
            socket.send_to(&tx, opts.sim)?;
            last_heartbeat = Some(Instant::now());
        }
        if connected && !silent_reported && last_heard.elapsed() > opts.sim_timeout {
            eprintln!(
                "autopilot: simulator silent for {:.1} s; waiting for it at udp://{}",
                opts.sim_timeout.as_secs_f64(),
                opts.sim
            );
            silent_reported = true;
        }
        // Ground stations: what arrived, then streams and timeouts (every 5 ms of wall time).
        let now = started.elapsed();
        let silence = gcs.silence(now).map(|d| d.as_secs_f64());
        ap.commander_mut().set_gcs_silence(silence);
        while let Some((link, bytes)) = links.try_recv() {
            gcs_decoders[link].decode(&bytes, |f| gcs.handle(link, &f, now, ap));
            forward_events(ap, &mut gcs, &mut obs);
        }
        if last_tick.is_none_or(|t| t.elapsed() >= Duration::from_millis(5)) {
            last_tick = Some(Instant::now());
            gcs.tick(now, unix_us(), ap);
            forward_events(ap, &mut gcs, &mut obs);
        }
        flush_gcs(&mut gcs, &links, &mut gcs_seq);
        if let Some(d) = &data {
            persist(d, ap, &mut gcs);
        }
        let wait = if connected && !silent_reported {
            Duration::from_millis(100)
        } else {
            Duration::from_millis(20)
        };
        obs.log.poll();
        let Some((n, from)) = socket.recv(&mut rx, wait)? else {
            continue;
        };
        if Some(from) == links.waker_addr() {
            continue;
        }
        let mut inc = Incoming::default();
        decoder.decode(&rx[..n], |f| match f.message {
            Ok(MavMessage::HIL_SENSOR(m)) => inc.sensors = Some(SensorFrame::from_mavlink(&m)),
            Ok(MavMessage::HIL_GPS(m)) => inc.gps = Some(GpsFix::from_mavlink(&m)),
            Ok(MavMessage::HIL_STATE_QUATERNION(m)) => {
                inc.truth = Some(TruthState::from_mavlink(&m))
            }
            _ => {}
        });
        let Some(sensors) = inc.sensors else { continue };
        last_heard = Instant::now();
        if !connected || silent_reported {
            eprintln!(
                "autopilot: simulator {} at udp://{from}, t = {:.3} s",
                if connected { "is back" } else { "connected" },
                sensors.time_us as f64 * 1e-6
            );
            connected = true;
            silent_reported = false;
        }
        let t = sensors.time_us;
        if let Some(h) = arm_hold.as_mut() {
            if last_time != Some(t) && h.holds(ap) {
                continue;
            }
        }
        match last_time {
            Some(prev) if t == prev => {
                duplicates += 1;
                socket.send_to(&last_answer, from)?;
                continue;
            }
            Some(prev) if t < prev => {
                restarts += 1;
                eprintln!(
                    "autopilot: simulator time went back from {:.3} s to {:.3} s (restarted); resetting",
                    prev as f64 * 1e-6,
                    t as f64 * 1e-6
                );
                ap.reset();
            }
            _ => {}
        }
        last_time = Some(t);
        let input = StepInput {
            sensors: &sensors,
            gps: inc.gps.as_ref(),
            truth: inc.truth.as_ref(),
        };
        let out = ap.step(&input);
        frames += 1;
        if ap.armed() {
            armed_at_s.get_or_insert(t as f64 * 1e-6);
        }
        forward_events(ap, &mut gcs, &mut obs);
        last_answer.clear();
        encode(
            MavlinkVersion::V2,
            header(&mut seq),
            &MavMessage::HIL_ACTUATOR_CONTROLS(out.command.to_mavlink()),
            &mut last_answer,
        );
        socket.send_to(&last_answer, from)?;
        // After answering: the simulator integrates while the frame is scored and logged.
        obs.observe(ap, &input, &out);
        if ap.status() == FlightStatus::Landed && opts.exit_when_landed {
            eprintln!(
                "autopilot: t = {:7.2} s  landed and disarmed",
                t as f64 * 1e-6
            );
            outcome = "landed";
            // Tell the ground stations (the disarm's HEARTBEAT) before leaving.
            flush_gcs(&mut gcs, &links, &mut gcs_seq);
            break;
        }
    }

    let log_paths: Vec<String> = obs
        .log
        .finish()
        .iter()
        .map(|f| f.path.display().to_string())
        .collect();
    let s = decoder.stats;
    let report = Report {
        outcome,
        vehicle: opts.vehicle.clone(),
        scenario: ap.scenario_name(),
        controller: ap.controller().to_string(),
        estimator: ap.state_source(),
        estimator_score: obs.score.estimator(),
        innovation_pass_fraction: ap.estimator_stats().map(|s| pass_fraction(&s)),
        estimator_stats: ap.estimator_stats(),
        sim_time_s: last_time.unwrap_or(0) as f64 * 1e-6,
        landed_at_s: ap.landed_at_s(),
        armed_at_s,
        max_cross_track_m: obs.score.cross_track().map(|c| c.0),
        rms_cross_track_m: obs.score.cross_track().map(|c| c.1),
        frames,
        duplicate_frames: duplicates,
        simulator_restarts: restarts,
        link_bad_crc: s.bad_crc,
        link_truncated: s.truncated,
        link_unknown_ids: s.unknown_id,
        score: obs.score.tracking(),
        gcs: gcs.stats(),
        gcs_link_bad_crc: gcs_decoders.iter().map(|d| d.stats.bad_crc).sum(),
        gcs_link_truncated: gcs_decoders.iter().map(|d| d.stats.truncated).sum(),
        gcs_link_unknown_ids: gcs_decoders.iter().map(|d| d.stats.unknown_id).sum(),
        mode: ap.commander().mode().name(),
        mission_items: gcs.plan().mission.len(),
        fence_items: gcs.plan().fence.len(),
        rally_items: gcs.plan().rally.len(),
        items_reached: obs.items_reached.clone(),
        log_path: log_paths.last().cloned(),
        log_paths,
    };
    if let Some(path) = &opts.report {
        std::fs::write(
            path,
            serde_json::to_string_pretty(&report).expect("report serializes"),
        )?;
    }
    Ok(report)
}

fn unix_us() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_micros() as u64)
}

/// The commander's events to the console, the ground stations and the flight log; then what
/// the ground-station side did (commands, STATUSTEXT, parameters, plans) to the flight log.
fn forward_events(ap: &mut Autopilot, gcs: &mut GcsServer, obs: &mut FlightObserver) {
    let events = ap.commander_mut().drain_events();
    let t = ap.time_us().unwrap_or(0) as f64 * 1e-6;
    for e in &events {
        match e {
            VehicleEvent::Text(_, text) => eprintln!("autopilot: t = {t:7.2} s  {text}"),
            VehicleEvent::ModeChanged(m) => eprintln!("autopilot: t = {t:7.2} s  mode {m}"),
            VehicleEvent::ItemReached(seq) => {
                eprintln!("autopilot: t = {t:7.2} s  mission item {seq} reached")
            }
            _ => {}
        }
        gcs.on_event(e, ap);
    }
    obs.record_events(ap, &events, gcs.take_log_events());
}

/// Holding simulated time while a ground station arms the vehicle.
///
/// A script reacts to "ready to arm" (PREARM_CHECK in SYS_STATUS) after a wall-clock delay, in
/// which a free-running lockstep advances a varying number of frames. Holding the frame after
/// the vehicle became ready (not answering it; the simulator resends it every 50 ms) until the
/// vehicle is armed in a mode other than Hold makes the flight start at the same simulated
/// instant every run. It holds once per process, at most `limit` of wall time.
#[derive(Debug)]
struct ArmHold {
    limit: Duration,
    since: Option<Instant>,
    done: bool,
}

impl ArmHold {
    fn new(limit: Duration) -> Self {
        Self {
            limit,
            since: None,
            done: false,
        }
    }

    /// Whether to leave the next frame unanswered for now. Judged on the state after the last
    /// step (what the ground stations were told), so the frame after the first "ready" is held.
    fn holds(&mut self, ap: &Autopilot) -> bool {
        if self.done {
            return false;
        }
        let Some(t_us) = ap.time_us() else {
            return false;
        };
        let t = t_us as f64 * 1e-6;
        // The commander's state: ground-station commands apply between steps.
        let armed = ap.commander().armed();
        if armed && ap.commander().mode() != FlightMode::Hold {
            if self.since.is_some() {
                eprintln!(
                    "autopilot: t = {t:7.2} s  armed in {}; simulated time runs on",
                    ap.commander().mode()
                );
            }
            self.done = true;
            return false;
        }
        if !armed && ap.prearm_failure(t).is_some() {
            return false;
        }
        let since = *self.since.get_or_insert_with(|| {
            eprintln!(
                "autopilot: t = {t:7.2} s  ready to arm; holding simulated time until a ground station arms (at most {:.1} s)",
                self.limit.as_secs_f64()
            );
            Instant::now()
        });
        if since.elapsed() >= self.limit {
            eprintln!(
                "autopilot: t = {t:7.2} s  not armed within {:.1} s; simulated time runs on",
                self.limit.as_secs_f64()
            );
            self.done = true;
            return false;
        }
        true
    }
}

/// Sends what the server queued, each link with its own sequence numbers.
fn flush_gcs(gcs: &mut GcsServer, links: &Links, seq: &mut [u8]) {
    let mut buf = Vec::with_capacity(280);
    let out: Vec<_> = gcs.drain_output().collect();
    for (dest, msg) in out {
        let targets: Vec<usize> = match dest {
            Dest::All => (0..links.len()).collect(),
            Dest::Link(l) => vec![l],
        };
        for l in targets {
            buf.clear();
            let h = MavHeader {
                system_id: crate::gcs::SYSTEM_ID.into(),
                component_id: crate::gcs::COMPONENT_ID,
                sequence: seq[l],
            };
            seq[l] = seq[l].wrapping_add(1);
            match &msg {
                Outgoing::Message(m) => encode(MavlinkVersion::V2, h, m, &mut buf),
                Outgoing::Raw(id, payload) => {
                    let _ = encode_raw_v2(h, *id, payload, &mut buf);
                }
            }
            links.send(l, &buf);
        }
    }
}

/// Loads the stored plan and parameters; problems are reported, and what is readable loads.
fn load_data(d: &DataDir, ap: &mut Autopilot, gcs: &mut GcsServer) {
    match d.load_params() {
        Ok(saved) => {
            let mut store = ParamStore::default();
            for e in store.load(&saved) {
                eprintln!(
                    "autopilot: data dir {}: parameter not restored: {e}",
                    d.path().display()
                );
            }
            ap.load_params(store);
        }
        Err(e) => eprintln!("autopilot: warning: {e}; using default parameters"),
    }
    match d.load_plan() {
        Ok(Some(plan)) => {
            eprintln!(
                "autopilot: restored plan from {}: {} mission, {} fence, {} rally items",
                d.path().display(),
                plan.mission.len(),
                plan.fence.len(),
                plan.rally.len()
            );
            gcs.load_plan(plan, ap);
        }
        Ok(None) => {}
        Err(e) => eprintln!("autopilot: warning: {e}; starting with no plan"),
    }
}

fn persist(d: &DataDir, ap: &Autopilot, gcs: &mut GcsServer) {
    if gcs.take_plan_dirty() {
        if let Err(e) = d.save_plan(gcs.plan(), ap.commander().home().map(|h| h.geo)) {
            eprintln!("autopilot: warning: {e}");
        }
    }
    if gcs.take_params_dirty() {
        if let Err(e) = d.save_params(&ap.param_store().saved()) {
            eprintln!("autopilot: warning: {e}");
        }
    }
}

fn header(seq: &mut u8) -> MavHeader {
    let h = MavHeader {
        system_id: SYSTEM_ID,
        component_id: COMPONENT_ID,
        sequence: *seq,
    };
    *seq = seq.wrapping_add(1);
    h
}
