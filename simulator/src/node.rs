//! The simulator's I/O shell: the lockstep simulator link over UDP.
//!
//! Per frame: send one datagram with HIL_SENSOR, HIL_GPS (when a fix is due),
//! HIL_STATE_QUATERNION, and the range scan's RANGE_SCAN rows and the stereo camera's
//! STEREO_FEATURES parts when one is due, for time t; wait for HIL_ACTUATOR_CONTROLS answering t (re-sending the
//! frame every 10 ms of wall time, `RESEND_INTERVAL`, in case a datagram was lost or the
//! autopilot holds the frame); integrate to t + dt; repeat.
//!
//! * Before the first contact the simulator waits at t = 0 and says so; the autopilot announces
//!   itself with a HEARTBEAT. Waiting at t = 0 keeps runs deterministic whichever process starts
//!   first.
//! * If the autopilot stays silent for `autopilot_timeout`, the simulator logs it and runs on with
//!   motors off (paced at real time, or the requested speed), sending frames to the last peer;
//!   when an autopilot (the same or a restarted one) talks again, lockstep resumes.
//! * The peer is whoever last sent us a valid MAVLink frame.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use link::codec::{encode, DecodeStats, Decoder};
use link::common::MavMessage;
use link::hil::ActuatorCommand;
use link::mavlink::{MavHeader, MavlinkVersion};
use link::udp::{LockstepSocket, MAX_DATAGRAM};
use serde::Serialize;

use crate::sim::{ContactRecord, Frame, Simulation};

/// How fast simulated time runs against the wall clock.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Speed {
    /// N times real time (1 = real time).
    Factor(f64),
    /// As fast as the lockstep allows.
    Max,
}

impl Speed {
    pub fn parse(s: &str) -> Result<Self, String> {
        if s.eq_ignore_ascii_case("max") {
            return Ok(Speed::Max);
        }
        match s.parse::<f64>() {
            Ok(v) if v.is_finite() && v > 0.0 && v <= 10_000.0 => Ok(Speed::Factor(v)),
            _ => Err(format!(
                "--speed must be a factor like 1, 10 or 0.5 (0 < N <= 10000) or `max`, got {s:?}"
            )),
        }
    }
}

impl std::fmt::Display for Speed {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Speed::Factor(v) => write!(f, "{v}"),
            Speed::Max => write!(f, "max"),
        }
    }
}

#[derive(Debug, Clone)]
pub struct NodeOptions {
    pub bind: SocketAddr,
    pub speed: Speed,
    pub autopilot_timeout: Duration,
    pub max_sim_time_s: Option<f64>,
    pub exit_on_crash: bool,
    pub report: Option<PathBuf>,
    /// Busy-poll window before a blocking receive.
    pub spin: Duration,
    pub vehicle: String,
    pub seed: u64,
    /// Each message in a datagram of its own (as jMAVSim sends), the frame's HIL_SENSOR where
    /// it says; `None`: one datagram per frame.
    pub split_datagrams: Option<SensorAt>,
    /// Send HIL_STATE_QUATERNION only after a SET_MESSAGE_INTERVAL for it (jMAVSim's way).
    pub truth_on_request: bool,
}

/// Where a split frame's HIL_SENSOR goes among its datagrams.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SensorAt {
    First,
    Last,
}

/// How a run ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Outcome {
    /// Stopped by a signal (or the autopilot finishing and the launcher stopping us).
    Stopped,
    Crashed,
    Timeout,
}

/// Written as JSON to `--report` at exit.
#[derive(Debug, Clone, Serialize)]
pub struct Report {
    pub outcome: Outcome,
    pub vehicle: String,
    pub seed: u64,
    pub sim_time_s: f64,
    pub wall_time_s: f64,
    pub frames: u64,
    pub truth_hash: String,
    pub crashed: bool,
    pub contacts: Vec<ContactRecord>,
    pub max_touchdown_speed_mps: f64,
    pub autopilot_timeouts: u64,
    pub frames_resent: u64,
    /// Datagrams the `simlink-intermittent` fault lost, both ways.
    pub link_datagrams_lost: u64,
    pub link_bad_crc: u64,
    pub link_truncated: u64,
    pub link_unknown_ids: u64,
    pub final_pos_ned_m: [f64; 3],
    /// With `--world`: the world's keys (`world`, `collisions`, `collision`, `min_clearance_m`,
    /// `goal_error_m`, `time_to_goal_s`, `path_length_m`, ...; see [`crate::world::WorldReport`]).
    #[serde(flatten)]
    pub world: Option<crate::world::WorldReport>,
    /// With `--camera`: frames and features sent.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub camera: Option<CameraCounts>,
    /// The battery's last reading (`voltage_v`, `current_a`, `consumed_mah`, `remaining`, ...;
    /// `null` without `[simulator.battery]`) and when it cut the motors off, s.
    pub battery: Option<link::battery::BatteryReading>,
    pub battery_cut_off_at_s: Option<f64>,
}

/// The stereo camera's counters in the report.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct CameraCounts {
    /// Frames taken.
    pub captured: u64,
    /// Frames delivered (sent with a lockstep frame).
    pub frames: u64,
    /// Features in the frames delivered.
    pub features: u64,
}

/// An unanswered frame is sent again this often (wall clock): a lost datagram, or an autopilot
/// that holds simulated time until a ground station arms it (each resend lets it look again;
/// at 50 ms the scripted arming of `sitl --mission` waited ~110 ms of wall time).
const RESEND_INTERVAL: Duration = Duration::from_millis(10);
const SYSTEM_ID: u8 = 1;
/// MAV_COMP_ID_MISSIONPLANNER-free range: the simulator speaks as component 201 (a "user" id).
const COMPONENT_ID: u8 = 201;

#[derive(Debug, Clone, Copy, PartialEq)]
enum LinkState {
    WaitingForAutopilot,
    Lockstep,
    FreeRunning,
}

/// Runs the simulation until stopped, crashed (with `exit_on_crash`) or out of time.
pub fn run(
    mut sim: Simulation,
    opts: &NodeOptions,
    stop: Arc<AtomicBool>,
) -> std::io::Result<Report> {
    let mut socket = LockstepSocket::bind(opts.bind, opts.spin)?;
    let local = socket.local_addr()?;
    // A stop (stdin closed, SIGTERM) wakes the wait for the autopilot's answer.
    link::shutdown::wake_on_stop(local);
    // The launcher reads this line to learn the port (the simulator may bind port 0).
    println!("simulator: listening on udp://{local}");
    eprintln!(
        "simulator: {} seed {} speed {}; waiting for the autopilot to connect to udp://{local}",
        opts.vehicle, opts.seed, opts.speed
    );

    let wall_start = Instant::now();
    let mut decoder = Decoder::new();
    let mut datagram = Vec::with_capacity(512);
    // `split_datagrams`: the frame's messages, one datagram each.
    let mut parts: Vec<Vec<u8>> = Vec::new();
    // `truth_on_request`: a SET_MESSAGE_INTERVAL for HIL_STATE_QUATERNION (115) has come.
    let mut truth_requested = false;
    let mut rx = [0u8; MAX_DATAGRAM];
    let mut peer: Option<SocketAddr> = None;
    let mut state = LinkState::WaitingForAutopilot;
    let mut seq: u8 = 0;
    let mut battery_said = false;
    let mut frames = 0u64;
    let mut timeouts = 0u64;
    let mut resent = 0u64;
    let mut outcome = Outcome::Stopped;
    // Pacing: wall time at which sim time `pace_sim0` was reached.
    let mut pace_wall0 = Instant::now();
    let mut pace_sim0 = 0.0;
    let mut last_wait_notice = Instant::now();
    let mut loss = LinkLoss::new(opts.seed);

    while !stop.load(Ordering::Relaxed) {
        if let Some(limit) = opts.max_sim_time_s {
            if sim.time_s() >= limit {
                eprintln!("simulator: reached the time limit of {limit} s of simulated time");
                outcome = Outcome::Timeout;
                break;
            }
        }
        // Pace to the wall clock.
        let factor = match (opts.speed, state) {
            (Speed::Factor(f), _) => Some(f),
            (Speed::Max, LinkState::FreeRunning) => Some(1.0),
            (Speed::Max, _) => None,
        };
        if let Some(f) = factor {
            let due = pace_wall0 + Duration::from_secs_f64((sim.time_s() - pace_sim0) / f);
            let now = Instant::now();
            if due > now {
                std::thread::sleep(due - now);
            }
        }

        let with_truth = !opts.truth_on_request || truth_requested;
        if let Some(at) = opts.split_datagrams {
            parts = encode_sim_frame_split(sim.frame(), &mut seq, at, with_truth);
        } else {
            encode_frame(&sim, &mut datagram, &mut seq, with_truth);
        }
        let t_us = sim.time_us();
        loss.active = sim.link_lossy();
        if let Some(p) = peer {
            send_frame(
                &socket,
                opts.split_datagrams.is_some(),
                &datagram,
                &parts,
                p,
                &mut loss,
            )?;
        }

        // Wait for the answer to this frame.
        let mut command: Option<ActuatorCommand> = None;
        let mut injected: Vec<link::failure::Failure> = Vec::new();
        let wait_start = Instant::now();
        let mut last_send = Instant::now();
        loop {
            if stop.load(Ordering::Relaxed) {
                break;
            }
            let budget = match state {
                LinkState::FreeRunning => Duration::ZERO,
                _ => RESEND_INTERVAL.saturating_sub(last_send.elapsed()),
            };
            let got = socket.recv(&mut rx, budget)?.filter(|_| !loss.lose());
            if let Some((n, from)) = got {
                let mut heard = false;
                decoder.decode(&rx[..n], |f| {
                    heard = true;
                    match &f.message {
                        Ok(MavMessage::HIL_ACTUATOR_CONTROLS(m)) if m.time_usec == t_us => {
                            command = Some(ActuatorCommand::from_mavlink(m));
                        }
                        Ok(MavMessage::COMMAND_LONG(c))
                            if c.command == link::common::MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL
                                && c.param1 == 115.0 =>
                        {
                            if !truth_requested && opts.truth_on_request {
                                eprintln!("simulator: HIL_STATE_QUATERNION asked for; sending it from now on");
                            }
                            truth_requested = true;
                        }
                        // A ground station's failure injection, forwarded by the autopilot.
                        Ok(MavMessage::COMMAND_LONG(c))
                            if c.command == link::common::MavCmd::MAV_CMD_INJECT_FAILURE =>
                        {
                            injected.extend(crate::fault::from_inject_failure(
                                c.param1 as u16,
                                c.param2 as u8,
                                c.param3 as u8,
                            ));
                        }
                        _ => {}
                    }
                });
                if heard {
                    if peer != Some(from) {
                        eprintln!(
                            "simulator: autopilot connected from udp://{from} at t = {:.3} s",
                            sim.time_s()
                        );
                        peer = Some(from);
                    }
                    match state {
                        LinkState::WaitingForAutopilot => {
                            state = LinkState::Lockstep;
                            pace_wall0 = Instant::now();
                            pace_sim0 = sim.time_s();
                            break; // send frame t to the new peer
                        }
                        LinkState::FreeRunning => {
                            eprintln!(
                                "simulator: autopilot is back at t = {:.3} s; lockstep resumes",
                                sim.time_s()
                            );
                            state = LinkState::Lockstep;
                            pace_wall0 = Instant::now();
                            pace_sim0 = sim.time_s();
                        }
                        LinkState::Lockstep => {}
                    }
                }
                if command.is_some() {
                    break;
                }
                continue;
            }
            match state {
                LinkState::WaitingForAutopilot => {
                    if last_wait_notice.elapsed() > Duration::from_secs(5) {
                        eprintln!("simulator: still waiting for the autopilot on udp://{local}");
                        last_wait_notice = Instant::now();
                    }
                    break;
                }
                LinkState::FreeRunning => break,
                LinkState::Lockstep => {
                    if wait_start.elapsed() >= opts.autopilot_timeout {
                        timeouts += 1;
                        eprintln!(
                            "simulator: autopilot silent for {:.1} s at t = {:.3} s; continuing with motors off",
                            opts.autopilot_timeout.as_secs_f64(),
                            sim.time_s()
                        );
                        state = LinkState::FreeRunning;
                        pace_wall0 = Instant::now();
                        pace_sim0 = sim.time_s();
                        break;
                    }
                    if let Some(p) = peer {
                        send_frame(
                            &socket,
                            opts.split_datagrams.is_some(),
                            &datagram,
                            &parts,
                            p,
                            &mut loss,
                        )?;
                        resent += 1;
                    }
                    last_send = Instant::now();
                }
            }
        }
        if state == LinkState::WaitingForAutopilot
            || (state == LinkState::Lockstep && command.is_none())
        {
            // Not answered yet (first contact, or a stop request): do not advance time.
            continue;
        }
        let motors = command.map(|c| c.motors).unwrap_or([0.0; 4]);
        let now = sim.time_s();
        let due: Vec<crate::fault::Fault> = injected
            .drain(..)
            .map(|kind| crate::fault::Fault { kind, at_s: now })
            .collect();
        sim.schedule_faults(&due);
        let seen = sim.contacts.len();
        let faults_seen = sim.applied_faults.len();
        sim.advance(&motors);
        for (t, what) in &sim.applied_faults[faults_seen..] {
            eprintln!("simulator: fault {what} injected at t = {t:.2} s");
        }
        if sim.battery_cut_off_at_s.is_some() && !battery_said {
            battery_said = true;
            eprintln!(
                "simulator: BATTERY EMPTY at t = {:.2} s: the ESCs lost power, the motors stopped",
                sim.time_s()
            );
        }
        frames += 1;
        let mut crashed_now = false;
        for c in &sim.contacts[seen..] {
            match c.kind {
                "crash" => {
                    crashed_now = true;
                    eprintln!(
                        "simulator: CRASH at t = {:.2} s: hit the ground at {:.2} m/s down, {:.2} m/s horizontal, tilt {:.0} deg",
                        c.time_s, c.vertical_speed_mps, c.horizontal_speed_mps, c.tilt_deg
                    );
                }
                "collision" => {
                    crashed_now = true;
                    if let Some((w, hit)) =
                        sim.world().and_then(|w| Some((w, w.first_collision()?)))
                    {
                        eprintln!(
                            "simulator: CRASH at t = {:.3} s: collision with {} at world ({:.2}, {:.2}, {:.2}) m, {:.2} m/s",
                            hit.time_s,
                            w.describe(hit),
                            hit.pos_world_m[0],
                            hit.pos_world_m[1],
                            hit.pos_world_m[2],
                            hit.speed_mps
                        );
                    }
                }
                "touchdown" => eprintln!(
                    "simulator: touchdown at t = {:.2} s, {:.2} m/s down",
                    c.time_s, c.vertical_speed_mps
                ),
                _ => {}
            }
        }
        if crashed_now && opts.exit_on_crash {
            outcome = Outcome::Crashed;
            break;
        }
    }

    let s = decoder.stats;
    let mut report = make_report(&sim, opts, outcome, wall_start, frames, timeouts, resent, s);
    report.link_datagrams_lost = loss.loss.lost;
    if let Some(path) = &opts.report {
        let text = serde_json::to_string_pretty(&report).expect("report serializes");
        std::fs::write(path, text)?;
    }
    Ok(report)
}

#[allow(clippy::too_many_arguments)]
fn make_report(
    sim: &Simulation,
    opts: &NodeOptions,
    outcome: Outcome,
    wall_start: Instant,
    frames: u64,
    timeouts: u64,
    resent: u64,
    s: DecodeStats,
) -> Report {
    let p = sim.pos_ned_m();
    Report {
        outcome,
        vehicle: opts.vehicle.clone(),
        seed: opts.seed,
        sim_time_s: sim.time_s(),
        wall_time_s: wall_start.elapsed().as_secs_f64(),
        frames,
        truth_hash: sim.truth_hash(),
        crashed: sim.crashed(),
        contacts: sim.contacts.clone(),
        max_touchdown_speed_mps: sim
            .contacts
            .iter()
            .filter(|c| matches!(c.kind, "touchdown" | "crash"))
            .map(|c| c.vertical_speed_mps)
            .fold(0.0, f64::max),
        autopilot_timeouts: timeouts,
        frames_resent: resent,
        link_datagrams_lost: 0,
        link_bad_crc: s.bad_crc,
        link_truncated: s.truncated,
        link_unknown_ids: s.unknown_id,
        final_pos_ned_m: [p.x, p.y, p.z],
        world: sim.world().map(|w| w.report()),
        camera: sim.camera().map(|c| CameraCounts {
            captured: c.captured,
            frames: c.frames,
            features: c.features,
        }),
        battery: sim.battery_reading(),
        battery_cut_off_at_s: sim.battery_cut_off_at_s,
    }
}

/// Sends a frame: the one datagram, or its parts one by one.
fn send_frame(
    socket: &LockstepSocket,
    split: bool,
    datagram: &[u8],
    parts: &[Vec<u8>],
    to: SocketAddr,
    loss: &mut LinkLoss,
) -> std::io::Result<()> {
    if split {
        for p in parts {
            if !loss.lose() {
                socket.send_to(p, to)?;
            }
        }
        Ok(())
    } else if loss.lose() {
        Ok(())
    } else {
        socket.send_to(datagram, to)
    }
}

/// `simlink-intermittent`: while `active`, each datagram either way is lost with probability
/// [`LinkLoss::P`] ([`link::loss::RandomLoss`]).
struct LinkLoss {
    loss: link::loss::RandomLoss,
    active: bool,
}

impl LinkLoss {
    /// One datagram in twenty: at 250 frames a second each loss costs a 10 ms resend, so a
    /// lossy link flies at ~5-10x real time instead of hundreds.
    const P: f64 = 0.05;

    fn new(seed: u64) -> Self {
        Self {
            loss: link::loss::RandomLoss::new(seed ^ 0x5157_4c4f_5353_0000, Self::P),
            active: false,
        }
    }

    /// Whether the next datagram is lost.
    fn lose(&mut self) -> bool {
        self.active && self.loss.lose()
    }
}

/// `f` as one datagram per message (jMAVSim's way), the same messages with the same sequence
/// numbers as [`encode_sim_frame`] puts in one: HIL_SENSOR (which steps the frame: PX4's
/// simulator_mavlink locksteps on its time) first or last, then or before it HIL_GPS,
/// HIL_STATE_QUATERNION, the scan's rows and the feature frame's parts.
pub fn encode_sim_frame_split(
    f: &Frame,
    seq: &mut u8,
    sensor: SensorAt,
    with_truth: bool,
) -> Vec<Vec<u8>> {
    let mut one = Vec::new();
    encode_sim_frame(f, &mut one, seq, with_truth);
    let mut frames = Vec::new();
    Decoder::new().decode(&one, |fr| frames.push(fr.raw.to_vec()));
    // HIL_SENSOR is the first message of the datagram.
    if sensor == SensorAt::Last && !frames.is_empty() {
        let s = frames.remove(0);
        frames.push(s);
    }
    frames
}

/// One lockstep frame as one datagram.
pub fn encode_frame(sim: &Simulation, out: &mut Vec<u8>, seq: &mut u8, with_truth: bool) {
    encode_sim_frame(sim.frame(), out, seq, with_truth);
}

/// `f` as one datagram: HIL_SENSOR, HIL_GPS, HIL_STATE_QUATERNION (unless not `with_truth`),
/// RANGE_SCAN rows, STEREO_FEATURES parts.
pub fn encode_sim_frame(f: &Frame, out: &mut Vec<u8>, seq: &mut u8, with_truth: bool) {
    out.clear();
    let mut next_header = || {
        let header = MavHeader {
            system_id: u32::from(SYSTEM_ID),
            component_id: COMPONENT_ID,
            sequence: *seq,
        };
        *seq = seq.wrapping_add(1);
        header
    };
    for msg in [
        Some(MavMessage::HIL_SENSOR(f.sensors.to_mavlink())),
        f.gps.as_ref().map(|g| MavMessage::HIL_GPS(g.to_mavlink())),
        with_truth.then(|| MavMessage::HIL_STATE_QUATERNION(f.truth.to_mavlink())),
    ]
    .into_iter()
    .flatten()
    {
        encode(MavlinkVersion::V2, next_header(), &msg, out);
    }
    // A scan's rows and a feature frame's parts ride in the same datagram (at most 64 rows
    // and 13 parts of 263 bytes each: 20.5 kB with the rest, within MAX_DATAGRAM).
    if let Some(scan) = &f.scan {
        for row in scan.to_mavlink() {
            let msg = link::sitl::MavMessage::RANGE_SCAN(row);
            encode(MavlinkVersion::V2, next_header(), &msg, out);
        }
    }
    if let Some(frame) = &f.features {
        for part in frame.to_mavlink() {
            let msg = link::sitl::MavMessage::STEREO_FEATURES(part);
            encode(MavlinkVersion::V2, next_header(), &msg, out);
        }
    }
    if let Some(b) = &f.battery {
        encode(
            MavlinkVersion::V2,
            next_header(),
            &b.to_mavlink(0, b.pack_state()),
            out,
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use link::airframe::VehicleDoc;
    use link::range::{RangeScan, ScanRow};
    use link::vision::{Feature, FeatureAssembler, FeatureFrame};
    use nalgebra::Vector2;

    use crate::SimConfig;

    /// The largest datagram: a GPS fix, a full scan (64 rows of 100 rays) and a full feature
    /// frame (255 features, 13 parts) with the frame; decoded back whole.
    #[test]
    fn the_largest_frame_fits_one_datagram_and_decodes() {
        let doc = VehicleDoc::load("x500").unwrap();
        let sim = Simulation::from_vehicle(
            &doc,
            SimConfig {
                camera: true,
                range_sensor: true,
                ..SimConfig::default()
            },
        )
        .unwrap();
        let mut f = sim.frame().clone();
        // The first frame has both (at t = 0 with no latency on the scan).
        assert!(f.scan.is_some());
        f.gps = Some(link::hil::GpsFix {
            time_us: 0,
            position: sim.config().home,
            vel_ned_mps: nalgebra::Vector3::zeros(),
            eph_m: 1.0,
            epv_m: 1.0,
            fix_type: 3,
            satellites: 12,
        });
        f.scan = Some(RangeScan {
            time_us: 0,
            max_range_m: 5.0,
            rows: (0..link::range::MAX_ROWS)
                .map(|k| ScanRow {
                    elevation_rad: k as f64 * 0.01,
                    azimuth_start_rad: 0.0,
                    azimuth_step_rad: 0.01,
                    ranges_m: vec![Some(1.0); link::range::MAX_RAYS_PER_ROW],
                })
                .collect(),
        });
        let features = FeatureFrame {
            time_us: 0,
            features: (0..255)
                .map(|i| Feature {
                    id: i,
                    left_px: Vector2::new(f64::from(i), 10.0),
                    right_px: Vector2::new(f64::from(i) * 0.5, 10.0),
                })
                .collect(),
        };
        f.features = Some(features.clone());
        let mut out = Vec::new();
        let mut seq = 0;
        encode_sim_frame(&f, &mut out, &mut seq, true);
        // 3 + 64 + 13 messages, and the battery's.
        assert!(f.battery.is_some());
        assert_eq!(seq, 81);
        assert!(out.len() < MAX_DATAGRAM, "{} bytes", out.len());
        assert!(out.len() < 64 * 1024);
        let mut d = Decoder::new();
        let mut a = FeatureAssembler::default();
        let (mut got, mut sensor) = (None, false);
        d.decode(&out, |m| {
            if let Ok(MavMessage::HIL_SENSOR(_)) = &m.message {
                sensor = true;
            }
            if let Some(link::sitl::MavMessage::STEREO_FEATURES(p)) = &m.sitl {
                if let Some(frame) = a.push(p) {
                    got = Some(frame);
                }
            }
        });
        assert!(sensor);
        assert_eq!(d.stats.frames, 81);
        assert_eq!(got.map(|g| g.features.len()), Some(255));
    }
}
