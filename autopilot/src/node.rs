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
//! datagrams over a channel and wake the simulator socket; the [`GcsServer`] reads a
//! [`VehicleView`] of the core and returns [`Action`]s, which the node applies to the core
//! (handing the outcomes back for the replies), and its answers and telemetry go out on the
//! links. The plan and changed parameters are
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
use link::mavlink::{MavHeader, MavlinkVersion, Message};
use link::udp::MAX_DATAGRAM;
use link::MavMessage;
use missions::item::MissionType;
use serde::Serialize;

use crate::commander::{FlightMode, VehicleEvent};
use crate::core::{Autopilot, FlightStatus, StepInput};
use crate::datadir::DataDir;
use crate::gcs::io::{Incoming as LinkEvent, LinkSpec, Links};
use crate::gcs::link_fault::{LinkFault, LinkState};
use crate::gcs::{Action, Dest, GcsServer, GcsStats, Outgoing, SensorHealth, VehicleView};
use crate::vehicle::Severity;

use crate::estimation::eskf::frontend::EstimatorStats;
use crate::log::{FlightLogConfig, FlightLogger};
use crate::observer::FlightObserver;
use crate::score::{EstimatorSummary, ScoreSummary};
use crate::simlink::{SimLink, SimLinkSpec};

#[derive(Debug, Clone)]
pub struct NodeOptions {
    pub sim: SimLinkSpec,
    /// The UDP socket's local address (port 0: any; a simulator that answers only its first
    /// peer, as jMAVSim, hears a restarted autopilot only on the same port).
    pub bind: SocketAddr,
    /// How HIL_STATE_QUATERNION's `alt` reads.
    pub truth_alt: TruthAltitude,
    /// Parameters set at start (`--param`), over the data directory's.
    pub params: Vec<(String, f32)>,
    /// Ground-station system ids taken (`--gcs-allow`); empty: every one.
    pub gcs_allow: Vec<u8>,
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
    /// The vehicle's MAVLink system id on the ground-station links.
    pub system_id: u8,
    /// `--fault`s the autopilot makes (the ground-station links', [`LinkFault`]), with their
    /// times in simulated s.
    pub faults: Vec<(link::failure::Failure, f64)>,
}

/// How the simulator's HIL_STATE_QUATERNION `alt` reads (`--truth-alt`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum TruthAltitude {
    /// Millimetres above mean sea level: the message's definition, what PX4's
    /// simulator_mavlink reads, what our simulator and Gazebo write.
    #[default]
    Amsl,
    /// Millimetres of NED z (down) from the simulator's origin, which is the autopilot's home
    /// (jMAVSim writes `1000 * position.z`). The truth is used once the home is known.
    LocalDown,
}

impl TruthAltitude {
    pub fn parse(s: &str) -> Result<Self, String> {
        match s {
            "amsl" => Ok(Self::Amsl),
            "local-down" => Ok(Self::LocalDown),
            _ => Err(format!(
                "{s:?}: use amsl (PX4's reading, our simulator, Gazebo) or local-down (jMAVSim)"
            )),
        }
    }
}

/// A first frame stamped at or after this (in us, 2001-09-09) is on the Unix-epoch clock
/// (jMAVSim): times are then counted from that frame.
const EPOCH_CLOCK_US: u64 = 1_000_000_000_000_000;
/// On the epoch clock, a frame this much after the previous one is a restarted simulator.
const EPOCH_RESTART_GAP_US: u64 = 5_000_000;
/// An answer not followed by a frame within this (wall clock) is sent again: a simulator that
/// never resends its frame (jMAVSim) waits for ever when a datagram is lost.
const ANSWER_RESEND: Duration = Duration::from_millis(100);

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
    /// Answers sent again after no frame came for 100 ms (a lost datagram, a simulator that
    /// does not resend).
    pub answer_resends: u64,
    /// Datagrams on the simulator socket from another address than the `--sim` simulator's
    /// (ignored: a stray or hostile sender cannot inject sensor frames).
    pub sim_foreign_datagrams: u64,
    /// The simulator's clock at its first frame, us, when it runs on the Unix epoch (then
    /// every time here counts from that frame); 0 otherwise.
    pub sim_clock_base_us: u64,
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
    /// What MAVLink 2 signing dropped (MAV_SIGN_CFG with a key).
    pub gcs_signing: SigningStats,
    /// Frames from a system id `--gcs-allow` does not list (dropped).
    pub gcs_not_allowed: u64,
    /// Ground-station datagrams a `mavlink-off` / `mavlink-intermittent` fault lost: heard
    /// from the stations, and sent to them.
    pub gcs_datagrams_lost_in: u64,
    pub gcs_datagrams_lost_out: u64,
    /// Flight mode at exit (PX4 name).
    pub mode: &'static str,
    pub mission_items: usize,
    pub fence_items: usize,
    pub rally_items: usize,
    /// Missions reached, in order (MISSION_ITEM_REACHED seqs).
    pub items_reached: Vec<u16>,
    /// Every failsafe's start and end, in order (`t_s`, `kind`, `action`, `active`, `text`).
    pub failsafes: Vec<crate::observer::FailsafeRecord>,
    /// The flight log of this run (the last one when there were several flights).
    pub log_path: Option<String>,
    /// Every flight log of this run, in order.
    pub log_paths: Vec<String>,
    /// The obstacle world planned around (`--world`), its file name.
    pub world: Option<String>,
    /// Routes planned around obstacles (a world's blocks, fence exclusion zones).
    pub routes_planned: usize,
    /// Wall time of the planning, ms, all routes together (`None`: nothing planned). Measured
    /// around the core calls that planned, so it includes the rest of those steps (tens of us).
    pub planning_ms: Option<f64>,
    /// Length of the planned routes, m, together (`None`: nothing planned).
    pub planned_length_m: Option<f64>,
    /// Exploring: plans of the online planner (each move's first included), those made for a
    /// predicted collision, the periodic ones, and those that found no way (`None`: not
    /// exploring).
    pub replans: Option<usize>,
    pub replans_collision: Option<usize>,
    pub replans_periodic: Option<usize>,
    pub replans_failed: Option<usize>,
    /// Exploring: range scans received, and the map's occupied and free voxels at the end.
    pub scans: Option<u64>,
    pub map_occupied_voxels: Option<usize>,
    pub map_free_voxels: Option<usize>,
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

/// What the simulator sent for the next frame, gathered across datagrams: a simulator may send
/// HIL_SENSOR, HIL_GPS and HIL_STATE_QUATERNION in one datagram (ours) or each in its own, in
/// any grouping (jMAVSim: one message per datagram). HIL_SENSOR steps the frame, as PX4's
/// simulator_mavlink does (the lockstep is on its time); a fix or a truth state that came in
/// an earlier datagram is stepped with it.
#[derive(Debug, Default)]
struct Incoming {
    gps: Option<GpsFix>,
    truth: Option<TruthState>,
    battery: Option<link::battery::BatteryReading>,
}

/// What the ground-station server may read of the vehicle now.
pub fn view(ap: &Autopilot) -> VehicleView<'_> {
    let c = ap.commander();
    let health = match ap.estimator() {
        Some(est) => {
            let h = est.health();
            let f = h.faults;
            SensorHealth {
                gyro: h.imu && f.gyro.is_none(),
                accel: h.imu && f.accel.is_none(),
                mag: h.mag && f.mag.is_none(),
                baro: h.baro && f.baro.is_none(),
                gps: h.gps && f.gps.is_none(),
                attitude: h.valid,
            }
        }
        // Flying on truth: every sensor "healthy" once there is a state.
        None => {
            let fresh = ap.nav().is_some();
            SensorHealth {
                gyro: fresh,
                accel: fresh,
                mag: fresh,
                baro: fresh,
                gps: fresh,
                attitude: fresh,
            }
        }
    };
    VehicleView {
        time_us: ap.time_us(),
        nav: ap.nav(),
        local: ap.local_frame(),
        home: c.home(),
        mode: c.mode(),
        armed: c.armed(),
        landed_state: c.landed_state(),
        mission: c.mission_status(),
        cross_track: c.cross_track(),
        gps: ap.last_gps(),
        throttle: ap.throttle_fraction(),
        health,
        ready_to_arm: ap.prearm_failure_now().is_none(),
        terminated: c.terminated(),
        params: ap.param_store(),
        sensors: ap.last_sensors(),
        mag_gauss: ap.last_mag_baro().0,
        baro: ap.last_mag_baro().1,
        setpoint: c.last_setpoint(),
        orbit: c.orbit_circle(),
        estimator: ap.estimator().map(|est| {
            let h = est.health();
            let ratio = |r: Option<f64>| r.unwrap_or(0.0);
            let sig = est.eskf().map(|e| e.sigmas().pos_ned_m);
            crate::gcs::EstimatorView {
                vel_ratio: ratio(est.gps_velocity_status().last_report.map(|r| r.test_ratio)),
                pos_horiz_ratio: ratio(est.gps_position_status().last_report.map(|r| r.test_ratio)),
                pos_vert_ratio: ratio(est.baro_status().last_report.map(|r| r.test_ratio)),
                mag_ratio: ratio(est.mag_status().last_report.map(|r| r.test_ratio)),
                pos_horiz_sigma_m: sig.map_or(0.0, |s| s.x.hypot(s.y)),
                pos_vert_sigma_m: sig.map_or(0.0, |s| s.z),
                valid: h.valid,
                aligned: h.aligned,
                gps: h.gps,
                baro: h.baro,
            }
        }),
        route: Some(c.route_planner()).filter(|r| r.active()),
        battery: ap.battery().map(|b| (*b, c.battery_level())),
        motors: ap.last_motors(),
        vibration: ap.last_sensors().map(|_| *ap.vibration()),
        wind: ap
            .estimator()
            .and_then(|est| est.eskf())
            .map(|e| (e.nominal().wind_ne_mps, e.wind_sigma_ne_mps())),
        flight_time_left_s: c.flight_time_left_s(),
    }
}

/// MAVLink 2 signing on the ground-station links: the data directory's key (SETUP_SIGNING
/// writes it), used while MAV_SIGN_CFG is not 0.
#[derive(Debug)]
struct GcsSigning {
    signer: link::signing::Signer,
    verifier: link::signing::Verifier,
}

impl GcsSigning {
    fn new(key: [u8; 32], initial_timestamp: u64) -> Self {
        Self {
            signer: link::signing::Signer::new(key, initial_timestamp),
            verifier: link::signing::Verifier::new(key),
        }
    }
}

/// What the signing check dropped.
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct SigningStats {
    /// Unsigned frames dropped (HEARTBEAT and RADIO_STATUS pass, as in PX4).
    pub unsigned_dropped: u64,
    /// Frames signed with another key, or altered.
    pub bad_signatures: u64,
    /// Frames whose timestamp did not advance (a replay).
    pub replays: u64,
    /// SETUP_SIGNING refused (armed, not from this machine, no data directory).
    pub setups_refused: u64,
}

/// The node's state: the core, its links and what it has counted.
struct Node<'a> {
    ap: &'a mut Autopilot,
    opts: &'a NodeOptions,
    socket: SimLink,
    links: Links,
    gcs: GcsServer,
    gcs_decoders: Vec<Decoder>,
    gcs_seq: Vec<u8>,
    signing: Option<GcsSigning>,
    signing_stats: SigningStats,
    gcs_not_allowed: u64,
    /// `mavlink-off` / `mavlink-intermittent` (the ground-station links' own failure).
    link_fault: LinkFault,
    data: Option<DataDir>,
    obs: FlightObserver,
    arm_hold: Option<ArmHold>,
    started: Instant,
    last_tick: Option<Instant>,
    decoder: Decoder,
    /// The range sensor's rows, assembled into scans.
    scans: link::range::ScanAssembler,
    /// A complete scan not stepped yet (its rows may come before the frame's HIL_SENSOR).
    pending_scan: Option<link::range::RangeScan>,
    /// The stereo camera's messages, assembled into frames.
    features: link::vision::FeatureAssembler,
    /// A complete stereo frame not stepped yet.
    pending_features: Option<link::vision::FeatureFrame>,
    /// A fix and a truth state not stepped yet ([`Incoming`]).
    incoming: Incoming,
    /// A HIL_STATE_QUATERNION has come: the simulator sends the truth without being asked
    /// (ours does; jMAVSim only after a SET_MESSAGE_INTERVAL for it, which each answer
    /// carries until then).
    truth_heard: bool,
    seq: u8,
    tx: Vec<u8>,
    last_time: Option<u64>,
    last_answer: Vec<u8>,
    /// When the last answer went out (wall clock), for [`ANSWER_RESEND`].
    answered_at: Option<Instant>,
    answer_resends: u64,
    sim_foreign_datagrams: u64,
    /// The simulator's clock at its first frame when that is the Unix epoch ([`EPOCH_CLOCK_US`]),
    /// else 0; `None` before the first frame.
    time_base_us: Option<u64>,
    /// The last frame's time as sent (before the epoch base is taken off).
    last_raw_time: Option<u64>,
    last_heard: Instant,
    /// Where the last frame came from (answers resent go there).
    last_peer: Option<SocketAddr>,
    last_heartbeat: Option<Instant>,
    connected: bool,
    silent_reported: bool,
    frames: u64,
    duplicates: u64,
    restarts: u64,
    armed_at_s: Option<f64>,
    /// Wall time spent in the core since the events were last forwarded.
    core_wall: Duration,
    /// Wall time of the core calls that planned a route (they include the rest of that step
    /// or command, tens of microseconds).
    planning_wall: Duration,
}

/// What a simulator frame led to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Flow {
    Continue,
    /// The flight ended (landed and disarmed, with `exit_when_landed`).
    Landed,
}

pub fn run(
    ap: &mut Autopilot,
    opts: &NodeOptions,
    stop: Arc<AtomicBool>,
) -> std::io::Result<Report> {
    let mut node = Node::open(ap, opts)?;
    let mut rx = [0u8; MAX_DATAGRAM];
    let mut outcome = "stopped";
    while !stop.load(Ordering::Relaxed) {
        node.announce()?;
        node.on_gcs();
        let wait = if node.connected && !node.silent_reported {
            Duration::from_millis(100)
        } else {
            Duration::from_millis(20)
        };
        node.obs.log.poll();
        let Some((n, from)) = node.socket.recv(&mut rx, wait)? else {
            node.resend_if_stale()?;
            continue;
        };
        if node.on_sim_datagram(&rx[..n], from)? == Flow::Landed {
            outcome = "landed";
            break;
        }
    }
    node.finish(outcome)
}

impl<'a> Node<'a> {
    fn open(ap: &'a mut Autopilot, opts: &'a NodeOptions) -> std::io::Result<Self> {
        let socket = SimLink::open(opts.sim, opts.bind, opts.spin)?;
        if let Some(local) = socket.wake_addr() {
            // A stop (stdin closed, SIGTERM) wakes the wait for the simulator's frame.
            link::shutdown::wake_on_stop(local);
        }
        let local = socket
            .local_addr()
            .map_or_else(|_| "?".to_string(), |a| a.to_string());
        match opts.sim {
            SimLinkSpec::Udp(_) => eprintln!(
                "autopilot: {} ({} control, {} state); waiting for the simulator at {} (local udp://{local})",
                opts.vehicle,
                ap.controller(),
                ap.state_source(),
                opts.sim
            ),
            SimLinkSpec::Tcp(_) => eprintln!(
                "autopilot: {} ({} control, {} state); connecting to the simulator at {}",
                opts.vehicle,
                ap.controller(),
                ap.state_source(),
                opts.sim
            ),
            SimLinkSpec::TcpIn(_) => eprintln!(
                "autopilot: {} ({} control, {} state); waiting for the simulator to connect to tcp://{local}",
                opts.vehicle,
                ap.controller(),
                ap.state_source(),
            ),
        }
        let links = Links::open(&opts.gcs, socket.wake_addr())?;
        for (spec, bound) in links.specs().iter().zip(&links.bound) {
            eprintln!("autopilot: ground-station link {spec} (local {bound})");
        }
        // One server link per peer (channel); they open as the peers come (udpout's at once).
        let mut gcs = GcsServer::new(0).with_system_id(opts.system_id);
        let data = match &opts.data_dir {
            Some(d) => Some(DataDir::open(d).map_err(std::io::Error::other)?),
            None => None,
        };
        if let Some(d) = &data {
            load_data(d, ap, &mut gcs);
        }
        let signing = match data.as_ref().map(DataDir::load_signing_key) {
            Some(Ok(Some(key))) => {
                let cfg = ap.param_store().get("MAV_SIGN_CFG").unwrap_or(0.0);
                eprintln!(
                    "autopilot: MAVLink 2 signing key loaded ({}, MAV_SIGN_CFG {cfg})",
                    if cfg > 0.0 {
                        "frames signed, unsigned ones dropped"
                    } else {
                        "not used while MAV_SIGN_CFG is 0"
                    }
                );
                Some(GcsSigning::new(key, signing_now()))
            }
            Some(Err(e)) => {
                eprintln!("autopilot: warning: {e}");
                None
            }
            _ => None,
        };
        for (name, v) in &opts.params {
            // Checked by the caller already; over what the data directory restored.
            if let Err(e) = ap.set_param(name, *v) {
                eprintln!("autopilot: --param {name}: {e}");
            }
        }
        let logger = FlightLogger::with_config(opts.log.clone());
        if let (Some(cfg), Some(watch)) = (&opts.log, logger.open_file_watch()) {
            gcs.set_log_store(Box::new(LogDir::new(cfg.dir.clone(), watch)));
        }
        // MAVLink FTP, read-only: /logs (the flight logs) and /data (the data directory).
        let mut roots = Vec::new();
        if let Some(cfg) = &opts.log {
            roots.push(("logs", cfg.dir.clone()));
        }
        if let Some(d) = &opts.data_dir {
            roots.push(("data", d.clone()));
        }
        // /meta: the component metadata (the parameter table, with this vehicle's defaults).
        let meta = crate::gcs::metadata::ComponentMetadata::new(ap.param_store().metadata_json());
        gcs.set_component_metadata(meta.clone());
        gcs.set_file_tree(Box::new(FtpDirs {
            roots,
            meta: Some(meta),
        }));
        let obs = FlightObserver::new(ap, logger);
        Ok(Self {
            gcs_decoders: Vec::new(),
            gcs_seq: Vec::new(),
            signing,
            signing_stats: SigningStats::default(),
            gcs_not_allowed: 0,
            link_fault: LinkFault::new(&opts.faults, u64::from(opts.system_id)),
            ap,
            opts,
            socket,
            links,
            gcs,
            data,
            obs,
            arm_hold: opts.hold_for_arm.map(ArmHold::new),
            started: Instant::now(),
            last_tick: None,
            decoder: Decoder::new(),
            scans: link::range::ScanAssembler::default(),
            pending_scan: None,
            features: link::vision::FeatureAssembler::default(),
            pending_features: None,
            incoming: Incoming::default(),
            truth_heard: false,
            seq: 0,
            tx: Vec::with_capacity(128),
            last_time: None,
            last_answer: Vec::new(),
            answered_at: None,
            answer_resends: 0,
            sim_foreign_datagrams: 0,
            time_base_us: None,
            last_raw_time: None,
            last_heard: Instant::now(),
            last_peer: None,
            last_heartbeat: None,
            connected: false,
            silent_reported: false,
            frames: 0,
            duplicates: 0,
            restarts: 0,
            armed_at_s: None,
            core_wall: Duration::ZERO,
            planning_wall: Duration::ZERO,
        })
    }

    /// A key is stored and MAV_SIGN_CFG is not 0: frames are signed and checked.
    fn signing_required(&self) -> bool {
        self.signing.is_some() && required_now(self.ap)
    }

    /// SETUP_SIGNING (it reached here signed with the current key if one is in use): taken
    /// only while disarmed and from this machine (a remote station cannot set or change the
    /// key: PX4 takes it over USB only), and kept in the data directory (mode 0600). A zero
    /// key and timestamp clear it. No answer is defined; a STATUSTEXT says what happened.
    fn setup_signing(&mut self, link: usize, m: &link::common::SETUP_SIGNING_DATA) {
        let ours = m.target_system == 0 || m.target_system == self.gcs.system_id();
        if !ours {
            return;
        }
        let local = self
            .links
            .peer_addr(link)
            .is_some_and(|a| a.ip().is_loopback());
        let refused = if self.ap.armed() {
            Some("armed")
        } else if !local {
            Some("only a ground station on this machine may set the key")
        } else if self.data.is_none() {
            Some("no data directory to keep the key in")
        } else {
            None
        };
        if let Some(why) = refused {
            self.signing_stats.setups_refused += 1;
            self.gcs
                .say(Severity::Warning, &format!("Signing setup refused: {why}"));
            return;
        }
        let Some(d) = &self.data else {
            return;
        };
        let clear = m.secret_key.iter().all(|b| *b == 0) && m.initial_timestamp == 0;
        let saved = d.save_signing_key((!clear).then_some(&m.secret_key));
        match (saved, clear) {
            (Err(e), _) => {
                eprintln!("autopilot: {e}");
                self.gcs.say(
                    Severity::Error,
                    "Signing setup failed: the key could not be stored",
                );
            }
            (Ok(()), true) => {
                self.signing = None;
                self.gcs.say(Severity::Info, "Signing key cleared");
            }
            (Ok(()), false) => {
                let start = m.initial_timestamp.max(signing_now());
                self.signing = Some(GcsSigning::new(m.secret_key, start));
                let text = if required_now(self.ap) {
                    "Signing key set: frames signed, unsigned ones dropped"
                } else {
                    "Signing key set; set MAV_SIGN_CFG 1 to require it"
                };
                self.gcs.say(Severity::Info, text);
            }
        }
    }

    /// Until frames arrive (or while the simulator is silent), a HEARTBEAT every 200 ms.
    fn announce(&mut self) -> std::io::Result<()> {
        let silent = self.last_heard.elapsed() > self.opts.sim_timeout;
        let announce = !self.connected || silent;
        if announce
            && self
                .last_heartbeat
                .is_none_or(|t| t.elapsed() >= HEARTBEAT_INTERVAL)
        {
            self.tx.clear();
            let hb = crate::gcs::telemetry::heartbeat(&view(self.ap));
            encode(MavlinkVersion::V2, header(&mut self.seq), &hb, &mut self.tx);
            if !self.connected {
                // Motors off, for no frame (time u64::MAX): a simulator that matches answers to
                // its frames (ours) ignores it; one that steps on any answer and never resends
                // (jMAVSim) is released from waiting for the answer of an autopilot that died.
                let idle = link::hil::ActuatorCommand {
                    time_us: u64::MAX,
                    motors: [0.0; link::airframe::MOTOR_COUNT],
                    armed: false,
                };
                encode(
                    MavlinkVersion::V2,
                    header(&mut self.seq),
                    &MavMessage::HIL_ACTUATOR_CONTROLS(idle.to_mavlink()),
                    &mut self.tx,
                );
            }
            self.socket.send_to(&self.tx, self.opts.sim.addr())?;
            self.last_heartbeat = Some(Instant::now());
        }
        if self.connected && !self.silent_reported && silent {
            eprintln!(
                "autopilot: simulator silent for {:.1} s; waiting for it at {}",
                self.opts.sim_timeout.as_secs_f64(),
                self.opts.sim
            );
            self.silent_reported = true;
        }
        if !self.connected
            && !self.silent_reported
            && self.started.elapsed() > Duration::from_secs(5)
        {
            let hint = match self.opts.sim {
                SimLinkSpec::Udp(_) if self.opts.bind.port() == 0 => {
                    "; is it running there? (A simulator that answers only its first peer, as \
                     jMAVSim -udp, never hears an autopilot restarted on a new port: restart it \
                     too, or give the autopilot a fixed --bind 127.0.0.1:PORT)"
                }
                SimLinkSpec::Udp(_) => "; is it running there?",
                SimLinkSpec::Tcp(_) => {
                    "; is it listening there? (jMAVSim: -tcp; Gazebo Classic: the PX4 plugin's \
                     mavlink_tcp_port, 4560)"
                }
                SimLinkSpec::TcpIn(_) => "; is it connecting to this address?",
            };
            eprintln!(
                "autopilot: no frames from the simulator at {} after 5 s{hint}",
                self.opts.sim
            );
            self.silent_reported = true;
        }
        Ok(())
    }

    /// No frame since the last answer for [`ANSWER_RESEND`]: the answer (or the frame) was
    /// lost, and a simulator that never resends (jMAVSim) waits for ever. Sends the answer
    /// again; a simulator that resends its frames matches answers to them and ignores this.
    fn resend_if_stale(&mut self) -> std::io::Result<()> {
        let stale = self
            .answered_at
            .is_some_and(|t| t.elapsed() >= ANSWER_RESEND);
        if self.connected && stale && !self.last_answer.is_empty() {
            if let Some(peer) = self.last_peer {
                self.socket.send_to(&self.last_answer, peer)?;
                self.answered_at = Some(Instant::now());
                self.answer_resends += 1;
            }
        }
        Ok(())
    }

    /// Ground stations: what arrived, then streams and timeouts (every 5 ms of wall time); the
    /// answers go out, a changed plan or parameter is saved.
    fn on_gcs(&mut self) {
        let now = self.started.elapsed();
        let sim_now_s = self.ap.time_us().map_or(0.0, |t| t as f64 * 1e-6);
        for s in self.link_fault.step(sim_now_s) {
            eprintln!(
                "autopilot: fault at t = {sim_now_s:.2} s: the ground-station links {}",
                describe_link_state(s)
            );
        }
        let wall = self.gcs.silence(now).map(|d| d.as_secs_f64());
        let silence = self.link_fault.silence_s(wall, sim_now_s);
        self.ap.set_gcs_silence(silence);
        while let Some(incoming) = self.links.try_recv() {
            let (link, bytes) = match incoming {
                LinkEvent::Opened(ch, name) => {
                    if self.gcs_decoders.len() <= ch {
                        self.gcs_decoders.resize_with(ch + 1, Decoder::new);
                        self.gcs_seq.resize(ch + 1, 0);
                    }
                    self.gcs_decoders[ch] = Decoder::new();
                    self.gcs_seq[ch] = 0;
                    self.gcs.open_link(ch, name);
                    continue;
                }
                LinkEvent::Closed(ch) => {
                    self.gcs.close_link(ch);
                    continue;
                }
                LinkEvent::Data(_, _) if !self.link_fault.pass_in() => continue,
                LinkEvent::Data(ch, bytes) => (ch, bytes),
            };
            if link >= self.gcs_decoders.len() {
                continue;
            }
            let mut actions = Vec::new();
            let mut setups = Vec::new();
            let required = self.signing_required();
            let now_ts = signing_now();
            let (gcs, ap) = (&mut self.gcs, &*self.ap);
            let (signing, stats) = (&mut self.signing, &mut self.signing_stats);
            let (allow, not_allowed) = (&self.opts.gcs_allow, &mut self.gcs_not_allowed);
            let t0 = Instant::now();
            self.gcs_decoders[link].decode(&bytes, |f| {
                if !allow.is_empty() && !allow.contains(&(f.header.system_id as u8)) {
                    *not_allowed += 1;
                    return;
                }
                if let Some(sg) = signing.as_mut().filter(|_| required) {
                    use link::signing::Rejection;
                    match sg.verifier.check(&f, now_ts) {
                        Ok(()) => {}
                        // What PX4 lets through unsigned: discovery and the radio's status.
                        Err(Rejection::Unsigned)
                            if matches!(
                                f.message,
                                Ok(MavMessage::HEARTBEAT(_) | MavMessage::RADIO_STATUS(_))
                            ) => {}
                        Err(Rejection::Unsigned) => {
                            stats.unsigned_dropped += 1;
                            return;
                        }
                        Err(Rejection::BadSignature) => {
                            stats.bad_signatures += 1;
                            return;
                        }
                        Err(Rejection::Replayed) => {
                            stats.replays += 1;
                            return;
                        }
                    }
                }
                if let Ok(MavMessage::SETUP_SIGNING(m)) = &f.message {
                    setups.push(m.clone());
                    return;
                }
                actions.extend(gcs.handle(link, &f, now, &view(ap)));
            });
            for m in setups {
                self.setup_signing(link, &m);
            }
            self.apply(actions);
            self.core_wall += t0.elapsed();
            self.forward_events();
        }
        if self
            .last_tick
            .is_none_or(|t| t.elapsed() >= Duration::from_millis(5))
        {
            self.last_tick = Some(Instant::now());
            self.gcs.tick(now, unix_us(), &view(self.ap));
            self.forward_events();
        }
        self.flush_gcs();
        if let Some(d) = &self.data {
            persist(d, self.ap, &mut self.gcs);
        }
    }

    /// The server's output to the ground stations (signed when signing is in force, through
    /// the links' own failure when one is injected).
    fn flush_gcs(&mut self) {
        let signing = self.signing.as_mut().filter(|_| required_now(self.ap));
        flush_gcs(
            &mut self.gcs,
            &self.links,
            &mut self.gcs_seq,
            signing,
            &mut self.link_fault,
        );
    }

    /// What the ground-station server asked of the vehicle, applied, with the outcome back to
    /// the server for its replies.
    fn apply(&mut self, actions: Vec<Action>) {
        for a in actions {
            match a {
                Action::Command(p) => {
                    let outcome = self.ap.command(p.command);
                    self.gcs.command_done(p, outcome, &view(self.ap));
                }
                Action::SetParam(p) => {
                    let result = self.ap.set_param(&p.name, p.value);
                    self.gcs.param_done(p, result, &view(self.ap));
                }
                Action::PlanChanged(kind) => self.ap.install_plan(kind, self.gcs.plan()),
                Action::OffboardAttitude(a) => self.ap.offboard_attitude(&a),
                Action::Manual(sticks) => self.ap.manual_input(sticks),
                Action::FollowTarget(g, v) => self.ap.follow_target(g, v),
                Action::Offboard(input) => {
                    if let Err(why) = self.ap.offboard_setpoint(&input) {
                        self.gcs.setpoint_refused(&why, self.started.elapsed());
                    }
                }
            }
        }
    }

    /// The vehicle's events to the console, the ground stations and the flight log; then what
    /// the ground-station side did (commands, STATUSTEXT, parameters, plans) to the log.
    fn forward_events(&mut self) {
        let events = self.ap.drain_events();
        if events
            .iter()
            .any(|e| matches!(e, VehicleEvent::RoutePlanned(_)))
        {
            self.planning_wall += self.core_wall;
        }
        self.core_wall = Duration::ZERO;
        let t = self.ap.time_us().unwrap_or(0) as f64 * 1e-6;
        for e in &events {
            match e {
                VehicleEvent::Text(_, text) => eprintln!("autopilot: t = {t:7.2} s  {text}"),
                VehicleEvent::ModeChanged(m) => eprintln!("autopilot: t = {t:7.2} s  mode {m}"),
                VehicleEvent::ItemReached(seq) => {
                    eprintln!("autopilot: t = {t:7.2} s  mission item {seq} reached")
                }
                VehicleEvent::RoutePlanned(r) => eprintln!(
                    "autopilot: t = {t:7.2} s  route planned{}: {} points, {:.1} m, \
                     {:.2} m extra clearance for {:.2} m position uncertainty{}",
                    r.to_seq.map_or(String::new(), |s| format!(" to item {s}")),
                    r.points_ned_m.len() - 1,
                    r.length_m,
                    r.extra_clearance_m,
                    r.uncertainty_m,
                    if r.extra_clearance_m < r.wanted_extra_m {
                        format!(" (wanted {:.2} m: narrower there)", r.wanted_extra_m)
                    } else {
                        String::new()
                    }
                ),
                _ => {}
            }
            self.gcs.on_event(e, &view(self.ap));
        }
        self.obs
            .record_events(self.ap, &events, self.gcs.take_log_events());
    }

    /// Takes the epoch base off a frame's time ([`EPOCH_CLOCK_US`]): jMAVSim stamps its frames
    /// with the Unix time, and reports, logs and the summary count from the first frame.
    fn rebase(&mut self, t: &mut u64) {
        let raw = *t;
        let base = match self.time_base_us {
            None => {
                let base = if raw >= EPOCH_CLOCK_US { raw } else { 0 };
                if base > 0 {
                    eprintln!(
                        "autopilot: the simulator's clock is the Unix time ({:.3} s at its first \
                         frame); times here count from that frame",
                        raw as f64 * 1e-6
                    );
                }
                self.time_base_us = Some(base);
                base
            }
            Some(base)
                if base > 0
                    && self
                        .last_raw_time
                        .is_some_and(|p| raw > p.saturating_add(EPOCH_RESTART_GAP_US)) =>
            {
                // A simulator on the epoch clock that restarted starts later, not earlier:
                // count from this frame (the time going back then resets the core).
                self.time_base_us = Some(raw);
                raw
            }
            Some(base) => base,
        };
        self.last_raw_time = Some(raw);
        *t = raw.saturating_sub(base);
    }

    /// The fix and the truth of frame `t` on the frames' clock, and the truth's altitude read
    /// as `--truth-alt` says. A fix's stamp is its measurement time when it is on that clock
    /// (not after the frame it came with, at most 1 s before it: ours, jMAVSim's); any other
    /// (a UTC time, as PX4's simulator_mavlink reads HIL_GPS.time_usec, or none) is replaced
    /// by the frame's time, its arrival. EKF2_GPS_DELAY is taken off either.
    fn place_in_time(&self, inc: &mut Incoming, t: u64) {
        const WINDOW_US: u64 = 1_000_000;
        let base = self.time_base_us.unwrap_or(0);
        let on_clock = |stamp: u64| {
            let rel = stamp.saturating_sub(base);
            if stamp >= base && rel <= t && rel + WINDOW_US >= t {
                rel
            } else {
                t
            }
        };
        if let Some(g) = inc.gps.as_mut() {
            g.time_us = on_clock(g.time_us);
        }
        if let Some(tr) = inc.truth.as_mut() {
            tr.time_us = on_clock(tr.time_us);
        }
        if self.opts.truth_alt == TruthAltitude::LocalDown {
            inc.truth = match self.ap.local_frame() {
                Some(l) => inc
                    .truth
                    .map(|tr| tr.with_local_down_altitude(l.home.alt_amsl_m)),
                // Not placeable before the home is known.
                None => None,
            };
        }
    }

    /// One datagram on the simulator socket: a frame is stepped and answered (a repeated one
    /// answered again, an older one resets the core), then scored and logged.
    fn on_sim_datagram(&mut self, bytes: &[u8], from: SocketAddr) -> std::io::Result<Flow> {
        if Some(from) == self.links.waker_addr() {
            return Ok(Flow::Continue);
        }
        if let SimLinkSpec::Udp(sim) = self.opts.sim {
            if from != sim {
                if self.sim_foreign_datagrams == 0 {
                    eprintln!(
                        "autopilot: datagrams from {from} on the simulator link are ignored: the simulator is {sim} (--sim)"
                    );
                }
                self.sim_foreign_datagrams += 1;
                return Ok(Flow::Continue);
            }
        }
        let mut sensors = None;
        let inc = &mut self.incoming;
        let scans = &mut self.scans;
        let pending_scan = &mut self.pending_scan;
        let features = &mut self.features;
        let pending_features = &mut self.pending_features;
        self.decoder.decode(bytes, |f| match f.message {
            _ if f.sitl.is_some() => match &f.sitl {
                Some(link::sitl::MavMessage::RANGE_SCAN(m)) => {
                    if let Some(scan) = scans.push(m) {
                        *pending_scan = Some(scan);
                    }
                }
                Some(link::sitl::MavMessage::STEREO_FEATURES(m)) => {
                    if let Some(frame) = features.push(m) {
                        *pending_features = Some(frame);
                    }
                }
                _ => {}
            },
            Ok(MavMessage::HIL_SENSOR(m)) => sensors = Some(SensorFrame::from_mavlink(&m)),
            Ok(MavMessage::HIL_GPS(m)) => inc.gps = Some(GpsFix::from_mavlink(&m)),
            Ok(MavMessage::BATTERY_STATUS(m)) => {
                inc.battery = link::battery::BatteryReading::from_mavlink(&m)
            }
            Ok(MavMessage::HIL_STATE_QUATERNION(m)) => {
                inc.truth = Some(TruthState::from_mavlink(&m))
            }
            _ => {}
        });
        let Some(mut sensors) = sensors else {
            return Ok(Flow::Continue);
        };
        self.rebase(&mut sensors.time_us);
        self.last_heard = Instant::now();
        self.last_peer = Some(from);
        if !self.connected || self.silent_reported {
            eprintln!(
                "autopilot: simulator {} at {}://{from}, t = {:.3} s",
                if self.connected {
                    "is back"
                } else {
                    "connected"
                },
                match self.opts.sim {
                    SimLinkSpec::Udp(_) => "udp",
                    SimLinkSpec::Tcp(_) | SimLinkSpec::TcpIn(_) => "tcp",
                },
                sensors.time_us as f64 * 1e-6
            );
            self.connected = true;
            self.silent_reported = false;
        }
        let t = sensors.time_us;
        if let Some(h) = self.arm_hold.as_mut() {
            if self.last_time != Some(t) && h.holds(self.ap) {
                return Ok(Flow::Continue);
            }
        }
        match self.last_time {
            Some(prev) if t == prev => {
                self.duplicates += 1;
                // A resent frame's scan was stepped with the frame the first time: inserting
                // it again, a step later, would make the map depend on wall-clock resends.
                self.pending_scan = None;
                self.pending_features = None;
                self.incoming = Incoming::default();
                self.socket.send_to(&self.last_answer, from)?;
                self.answered_at = Some(Instant::now());
                return Ok(Flow::Continue);
            }
            Some(prev) if t < prev => {
                self.restarts += 1;
                eprintln!(
                    "autopilot: simulator time went back from {:.3} s to {:.3} s (restarted); resetting",
                    prev as f64 * 1e-6,
                    t as f64 * 1e-6
                );
                self.ap.reset();
            }
            _ => {}
        }
        self.last_time = Some(t);
        let scan = self.pending_scan.take();
        let features = self.pending_features.take();
        let mut inc = std::mem::take(&mut self.incoming);
        self.truth_heard |= inc.truth.is_some();
        self.place_in_time(&mut inc, t);
        let input = StepInput {
            sensors: &sensors,
            gps: inc.gps.as_ref(),
            truth: inc.truth.as_ref(),
            scan: scan.as_ref(),
            features: features.as_ref(),
            battery: inc.battery.as_ref(),
        };
        let t0 = Instant::now();
        let out = self.ap.step(&input);
        self.core_wall += t0.elapsed();
        self.frames += 1;
        if self.ap.armed() {
            self.armed_at_s.get_or_insert(t as f64 * 1e-6);
        }
        self.forward_events();
        self.last_answer.clear();
        encode(
            MavlinkVersion::V2,
            header(&mut self.seq),
            &MavMessage::HIL_ACTUATOR_CONTROLS(out.command.to_mavlink()),
            &mut self.last_answer,
        );
        // Injected failures ride in the same datagram (a re-sent answer repeats them; each is
        // idempotent in the simulator).
        for f in self.ap.take_sim_faults() {
            if let Some(s) = crate::gcs::link_fault::state_of(f) {
                // The ground-station links' failure is the autopilot's own to make.
                self.link_fault.set(s, t as f64 * 1e-6);
                eprintln!(
                    "autopilot: fault injected at t = {:.2} s: the ground-station links {}",
                    t as f64 * 1e-6,
                    describe_link_state(s)
                );
                continue;
            }
            let (unit, kind, instance) = f.to_mavlink();
            encode(
                MavlinkVersion::V2,
                header(&mut self.seq),
                &link::command_long(
                    link::common::MavCmd::MAV_CMD_INJECT_FAILURE,
                    [
                        f32::from(unit),
                        f32::from(kind),
                        f32::from(instance),
                        0.0,
                        0.0,
                        0.0,
                        0.0,
                    ],
                    (0, 0),
                ),
                &mut self.last_answer,
            );
        }
        if !self.truth_heard {
            // Ask for the truth at the frame rate (PX4's lockstep rate; jMAVSim sends
            // HIL_STATE_QUATERNION only when asked).
            encode(
                MavlinkVersion::V2,
                header(&mut self.seq),
                &link::command_long(
                    link::common::MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
                    [115.0, 4000.0, 0.0, 0.0, 0.0, 0.0, 0.0],
                    (0, 0),
                ),
                &mut self.last_answer,
            );
        }
        self.socket.send_to(&self.last_answer, from)?;
        self.answered_at = Some(Instant::now());
        // After answering: the simulator integrates while the frame is scored and logged.
        self.obs.observe(self.ap, &input, &out);
        if self.ap.status() == FlightStatus::Landed && self.opts.exit_when_landed {
            eprintln!(
                "autopilot: t = {:7.2} s  landed and disarmed",
                t as f64 * 1e-6
            );
            // Tell the ground stations (the disarm's HEARTBEAT) before leaving.
            self.flush_gcs();
            return Ok(Flow::Landed);
        }
        Ok(Flow::Continue)
    }

    /// Closes the logs and writes the report.
    fn finish(mut self, outcome: &'static str) -> std::io::Result<Report> {
        let log_paths: Vec<String> = self
            .obs
            .log
            .finish()
            .iter()
            .map(|f| f.path.display().to_string())
            .collect();
        let ap = &*self.ap;
        let explore = ap.commander().explore_map();
        let s = self.decoder.stats;
        let decoders = &self.gcs_decoders;
        let report = Report {
            outcome,
            vehicle: self.opts.vehicle.clone(),
            scenario: ap.scenario_name(),
            controller: ap.controller().to_string(),
            estimator: ap.state_source(),
            estimator_score: self.obs.score.estimator(),
            innovation_pass_fraction: ap.estimator_stats().map(|s| pass_fraction(&s)),
            estimator_stats: ap.estimator_stats(),
            sim_time_s: self.last_time.unwrap_or(0) as f64 * 1e-6,
            landed_at_s: ap.landed_at_s(),
            armed_at_s: self.armed_at_s,
            max_cross_track_m: self.obs.score.cross_track().map(|c| c.0),
            rms_cross_track_m: self.obs.score.cross_track().map(|c| c.1),
            frames: self.frames,
            duplicate_frames: self.duplicates,
            simulator_restarts: self.restarts,
            answer_resends: self.answer_resends,
            sim_foreign_datagrams: self.sim_foreign_datagrams,
            sim_clock_base_us: self.time_base_us.unwrap_or(0),
            link_bad_crc: s.bad_crc,
            link_truncated: s.truncated,
            link_unknown_ids: s.unknown_id,
            score: self.obs.score.tracking(),
            gcs: self.gcs.stats(),
            gcs_link_bad_crc: decoders.iter().map(|d| d.stats.bad_crc).sum(),
            gcs_link_truncated: decoders.iter().map(|d| d.stats.truncated).sum(),
            gcs_link_unknown_ids: decoders.iter().map(|d| d.stats.unknown_id).sum(),
            gcs_signing: self.signing_stats,
            gcs_not_allowed: self.gcs_not_allowed,
            gcs_datagrams_lost_in: self.link_fault.lost_in,
            gcs_datagrams_lost_out: self.link_fault.lost_out,
            mode: ap.commander().mode().name(),
            mission_items: self.gcs.plan().mission.len(),
            fence_items: self.gcs.plan().fence.len(),
            rally_items: self.gcs.plan().rally.len(),
            items_reached: self.obs.items_reached.clone(),
            failsafes: self.obs.failsafes.clone(),
            log_path: log_paths.last().cloned(),
            log_paths,
            world: ap.world().map(|w| w.name.clone()),
            routes_planned: self.obs.routes.len(),
            planning_ms: (!self.obs.routes.is_empty())
                .then_some(self.planning_wall.as_secs_f64() * 1e3),
            planned_length_m: (!self.obs.routes.is_empty())
                .then(|| self.obs.routes.iter().map(|r| r.length_m).sum()),
            replans: explore.map(|_| self.obs.replans.replans),
            replans_collision: explore.map(|_| self.obs.replans.collision),
            replans_periodic: explore.map(|_| self.obs.replans.periodic),
            replans_failed: explore.map(|_| self.obs.replans.failed),
            scans: explore.map(|m| m.scans),
            map_occupied_voxels: explore.map(|m| m.occupied_count()),
            map_free_voxels: explore.map(|m| m.free_count()),
        };
        if let Some(path) = &self.opts.report {
            std::fs::write(
                path,
                serde_json::to_string_pretty(&report).expect("report serializes"),
            )?;
        }
        Ok(report)
    }
}

fn unix_us() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_micros() as u64)
}

/// Holding simulated time while a ground station arms the vehicle.
///
/// A script reacts to "ready to arm" (PREARM_CHECK in SYS_STATUS) after a wall-clock delay, in
/// which a free-running lockstep advances a varying number of frames. Holding the frame after
/// the vehicle became ready (not answering it; the simulator resends it every 10 ms) until the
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
/// MAV_SIGN_CFG is not 0.
fn required_now(ap: &Autopilot) -> bool {
    ap.param_store().get("MAV_SIGN_CFG").unwrap_or(0.0) > 0.0
}

/// The signing timestamp now (wall clock, as the spec wants).
fn signing_now() -> u64 {
    link::signing::timestamp_from_unix_us(unix_us())
}

fn flush_gcs(
    gcs: &mut GcsServer,
    links: &Links,
    seq: &mut [u8],
    mut signing: Option<&mut GcsSigning>,
    fault: &mut LinkFault,
) {
    let now_ts = signing.as_ref().map_or(0, |_| signing_now());
    let mut buf = Vec::with_capacity(280);
    let out: Vec<_> = gcs.drain_output().collect();
    for (dest, msg) in out {
        let targets: Vec<usize> = match dest {
            Dest::All => links.open_channels(),
            Dest::Link(l) => vec![l],
        };
        for l in targets {
            if l >= seq.len() {
                continue; // not announced to the server yet
            }
            buf.clear();
            let h = MavHeader {
                system_id: gcs.system_id().into(),
                component_id: crate::gcs::COMPONENT_ID,
                sequence: seq[l],
            };
            seq[l] = seq[l].wrapping_add(1);
            let id = match &msg {
                Outgoing::Message(m) => {
                    encode(MavlinkVersion::V2, h, m, &mut buf);
                    m.message_id()
                }
                Outgoing::Raw(id, payload) => {
                    let _ = encode_raw_v2(h, *id, payload, &mut buf);
                    *id
                }
            };
            if let Some(sg) = signing.as_deref_mut() {
                let extra = MavMessage::extra_crc(id);
                sg.signer.sign(&mut buf, 0, extra, l as u8, now_ts);
            }
            if fault.pass_out() {
                links.send(l, &buf);
            }
        }
    }
}

fn describe_link_state(s: LinkState) -> &'static str {
    match s {
        LinkState::Off => "are off (mavlink-off: nothing sent or heard)",
        LinkState::Intermittent => {
            "lose a quarter of their datagrams each way (mavlink-intermittent)"
        }
        LinkState::Ok => "are back (mavlink-ok)",
    }
}

/// Loads the stored plan and parameters; problems are reported, and what is readable loads.
fn load_data(d: &DataDir, ap: &mut Autopilot, gcs: &mut GcsServer) {
    match d.load_params() {
        Ok(saved) => {
            for e in ap.load_saved_params(&saved) {
                eprintln!(
                    "autopilot: data dir {}: parameter not restored: {e}",
                    d.path().display()
                );
            }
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
            for kind in [MissionType::Mission, MissionType::Fence] {
                ap.install_plan(kind, &plan);
            }
            // Restored, not news: nobody hears of it.
            ap.drain_events();
            gcs.load_plan(plan);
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

/// The log directory as ground stations download it (LOG_REQUEST_LIST / _DATA, LOG_ERASE): its
/// `*.mcap` flight logs by name (their names start with the UTC time they opened), the one
/// being written left out.
struct LogDir {
    dir: std::path::PathBuf,
    open: crate::log::OpenFileWatch,
    listed: Vec<std::path::PathBuf>,
    /// The file last read from, kept open across a transfer's 90-byte reads.
    reading: Option<(usize, std::fs::File)>,
}

impl LogDir {
    fn new(dir: std::path::PathBuf, open: crate::log::OpenFileWatch) -> Self {
        Self {
            dir,
            open,
            listed: Vec::new(),
            reading: None,
        }
    }
}

impl crate::gcs::logs::LogStore for LogDir {
    fn list(&mut self) -> Vec<crate::gcs::logs::LogFileInfo> {
        let open = self.open.current();
        let mut files: Vec<(std::path::PathBuf, std::fs::Metadata)> = std::fs::read_dir(&self.dir)
            .into_iter()
            .flatten()
            .flatten()
            .map(|e| e.path())
            .filter(|p| p.extension().is_some_and(|x| x == "mcap"))
            .filter(|p| open.as_ref() != Some(p))
            .filter_map(|p| std::fs::metadata(&p).ok().map(|m| (p, m)))
            .filter(|(_, m)| m.is_file() && m.len() <= u64::from(u32::MAX))
            .collect();
        files.sort_by(|a, b| a.0.cmp(&b.0));
        files.truncate(usize::from(u16::MAX));
        self.reading = None;
        self.listed = files.iter().map(|(p, _)| p.clone()).collect();
        files
            .iter()
            .map(|(p, m)| crate::gcs::logs::LogFileInfo {
                size: m.len() as u32,
                time_utc: p
                    .file_name()
                    .and_then(|n| n.to_str())
                    .and_then(crate::log::flight::log_name_time)
                    .and_then(|t| u32::try_from(t).ok())
                    .unwrap_or(0),
            })
            .collect()
    }

    fn read(&mut self, index: usize, ofs: u64, buf: &mut [u8]) -> std::io::Result<usize> {
        if self.reading.as_ref().is_none_or(|(i, _)| *i != index) {
            let path = self
                .listed
                .get(index)
                .ok_or_else(|| std::io::Error::other("no such log"))?;
            self.reading = Some((index, std::fs::File::open(path)?));
        }
        let Some((_, f)) = self.reading.as_mut() else {
            return Ok(0);
        };
        read_at(f, ofs, buf)
    }

    fn erase(&mut self) -> std::io::Result<usize> {
        self.reading = None;
        let mut n = 0;
        for p in std::mem::take(&mut self.listed) {
            std::fs::remove_file(&p)?;
            n += 1;
        }
        Ok(n)
    }
}

/// MAVLink FTP's read-only tree: each root a directory of this machine under `/NAME`, and the
/// generated component metadata under `/meta`. Paths with `..` or a root not listed are not
/// found; symbolic links are not followed out of it.
struct FtpDirs {
    roots: Vec<(&'static str, std::path::PathBuf)>,
    meta: Option<crate::gcs::metadata::ComponentMetadata>,
}

impl FtpDirs {
    /// The file or directory a served path names.
    fn resolve(&self, path: &str) -> Option<std::path::PathBuf> {
        let mut parts = path.split('/').filter(|p| !p.is_empty() && *p != ".");
        let root = parts.next()?;
        let (_, dir) = self.roots.iter().find(|(n, _)| *n == root)?;
        let mut p = dir.clone();
        for part in parts {
            // The signing key is never served (a station that read it could sign as anyone).
            if part == ".." || part.contains('\\') || part == crate::datadir::SIGNING_KEY_FILE {
                return None;
            }
            p.push(part);
        }
        let meta = std::fs::symlink_metadata(&p).ok()?;
        (!meta.file_type().is_symlink()).then_some(p)
    }
}

impl FtpDirs {
    /// The generated file at `path`, if it names one.
    fn meta_file(&self, path: &str) -> Option<&[u8]> {
        self.meta.as_ref()?.file(path)
    }
}

impl crate::gcs::ftp::FileTree for FtpDirs {
    fn list(&mut self, path: &str) -> Option<Vec<crate::gcs::ftp::Entry>> {
        use crate::gcs::ftp::Entry;
        if path.split('/').all(|p| p.is_empty() || p == ".") {
            let mut names: Vec<&str> = self.roots.iter().map(|(n, _)| *n).collect();
            if self.meta.is_some() {
                names.push("meta");
            }
            return Some(
                names
                    .into_iter()
                    .map(|n| Entry::Dir {
                        name: n.to_string(),
                    })
                    .collect(),
            );
        }
        if let Some(meta) = &self.meta {
            if path.trim_matches('/') == "meta" {
                return Some(
                    meta.listing()
                        .into_iter()
                        .map(|(name, size)| Entry::File {
                            name: name.to_string(),
                            size: size as u32,
                        })
                        .collect(),
                );
            }
        }
        let dir = self.resolve(path)?;
        let mut entries: Vec<Entry> = std::fs::read_dir(&dir)
            .ok()?
            .flatten()
            .filter_map(|e| {
                let name = e.file_name().to_str()?.to_string();
                if name == crate::datadir::SIGNING_KEY_FILE {
                    return None;
                }
                let meta = std::fs::symlink_metadata(e.path()).ok()?;
                if meta.is_dir() {
                    Some(Entry::Dir { name })
                } else if meta.is_file() {
                    Some(Entry::File {
                        name,
                        size: u32::try_from(meta.len()).unwrap_or(u32::MAX),
                    })
                } else {
                    None
                }
            })
            .collect();
        entries.sort_by(|a, b| {
            let key = |e: &Entry| match e {
                Entry::Dir { name } | Entry::File { name, .. } => name.clone(),
            };
            key(a).cmp(&key(b))
        });
        Some(entries)
    }

    fn size(&mut self, path: &str) -> Option<u32> {
        if let Some(f) = self.meta_file(path) {
            return Some(f.len() as u32);
        }
        let meta = std::fs::metadata(self.resolve(path)?).ok()?;
        meta.is_file()
            .then(|| u32::try_from(meta.len()).unwrap_or(u32::MAX))
    }

    fn read(&mut self, path: &str, offset: u32, buf: &mut [u8]) -> std::io::Result<usize> {
        if let Some(f) = self.meta_file(path) {
            let rest = f.get(offset as usize..).unwrap_or_default();
            let n = rest.len().min(buf.len());
            buf[..n].copy_from_slice(&rest[..n]);
            return Ok(n);
        }
        let p = self
            .resolve(path)
            .ok_or_else(|| std::io::Error::other("not found"))?;
        read_at(&mut std::fs::File::open(p)?, u64::from(offset), buf)
    }
}

/// Fills `buf` from `f` at byte `ofs`, short only at the end of the file: the bytes read.
fn read_at(f: &mut std::fs::File, ofs: u64, buf: &mut [u8]) -> std::io::Result<usize> {
    use std::io::{Read, Seek, SeekFrom};
    f.seek(SeekFrom::Start(ofs))?;
    let mut n = 0;
    while n < buf.len() {
        match f.read(&mut buf[n..])? {
            0 => break,
            k => n += k,
        }
    }
    Ok(n)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gcs::ftp::{Entry, FileTree};

    /// MAVLink FTP serves the data directory, but never the signing key.
    #[test]
    fn ftp_never_serves_the_signing_key() {
        let dir = std::env::temp_dir().join(format!("ftp-key-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let d = DataDir::open(&dir).unwrap();
        d.save_signing_key(Some(&[1; 32])).unwrap();
        std::fs::write(dir.join("params.json"), "{}").unwrap();
        let mut ftp = FtpDirs {
            roots: vec![("data", dir.clone())],
            meta: None,
        };
        let names: Vec<String> = ftp
            .list("/data")
            .unwrap()
            .into_iter()
            .map(|e| match e {
                Entry::Dir { name } | Entry::File { name, .. } => name,
            })
            .collect();
        assert_eq!(names, vec!["params.json".to_string()]);
        assert_eq!(ftp.size("/data/signing.key"), None);
        let mut buf = [0u8; 64];
        assert!(ftp.read("/data/signing.key", 0, &mut buf).is_err());
        assert!(ftp.read("/data/./signing.key", 0, &mut buf).is_err());
        assert_eq!(ftp.size("/data/params.json"), Some(2));
    }
}
