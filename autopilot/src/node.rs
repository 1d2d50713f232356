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

use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use link::codec::{encode, Decoder};
use link::hil::{GpsFix, SensorFrame, TruthState};
use link::mavlink::{MavHeader, MavlinkVersion};
use link::udp::{LockstepSocket, MAX_DATAGRAM};
use link::MavMessage;
use serde::Serialize;

use crate::core::{Autopilot, FlightStatus, StepInput};

use crate::estimation::eskf::frontend::EstimatorStats;
use crate::navigation::scenario::Phase;
use crate::score::{EstimatorSummary, ScoreSummary};

#[derive(Debug, Clone)]
pub struct NodeOptions {
    pub sim: SocketAddr,
    pub bind: SocketAddr,
    /// Wall-clock silence after which the simulator is reported missing.
    pub sim_timeout: Duration,
    /// Exit once the scenario has landed and disarmed.
    pub exit_when_landed: bool,
    pub report: Option<PathBuf>,
    pub spin: Duration,
    pub vehicle: String,
    /// Ground-station telemetry destinations.
    pub gcs: Vec<SocketAddr>,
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
    eprintln!(
        "autopilot: {} ({} control, {} state); waiting for the simulator at udp://{}",
        opts.vehicle,
        ap.controller(),
        ap.state_source(),
        opts.sim
    );
    let mut telemetry = crate::gcs::Telemetry::new(opts.gcs.clone())?;
    let mut last_nav = None;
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
    let mut last_phase: Option<Phase> = None;
    let mut outcome = "stopped";

    while !stop.load(Ordering::Relaxed) {
        let announce = !connected || last_heard.elapsed() > opts.sim_timeout;
        if announce && last_heartbeat.is_none_or(|t| t.elapsed() >= HEARTBEAT_INTERVAL) {
            tx.clear();
            encode(
                MavlinkVersion::V2,
                header(&mut seq),
                &crate::gcs::heartbeat(ap.armed()),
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
        telemetry.poll(ap.armed(), last_nav.as_ref(), ap.local_frame());
        let Some((n, from)) = socket.recv(&mut rx, Duration::from_millis(100))? else {
            continue;
        };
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
                last_phase = None;
            }
            _ => {}
        }
        last_time = Some(t);
        let out = ap.step(&StepInput {
            sensors: &sensors,
            gps: inc.gps.as_ref(),
            truth: inc.truth.as_ref(),
        });
        frames += 1;
        if out.nav.is_some() {
            last_nav = out.nav;
        }
        let phase = out.guidance.map(|g| g.phase);
        if phase.is_some() && phase != last_phase {
            if let Some(p) = phase {
                eprintln!("autopilot: t = {:7.2} s  {}", t as f64 * 1e-6, describe(p));
            }
            last_phase = phase;
        }
        last_answer.clear();
        encode(
            MavlinkVersion::V2,
            header(&mut seq),
            &MavMessage::HIL_ACTUATOR_CONTROLS(out.command.to_mavlink()),
            &mut last_answer,
        );
        socket.send_to(&last_answer, from)?;
        if ap.status() == FlightStatus::Landed && opts.exit_when_landed {
            eprintln!(
                "autopilot: t = {:7.2} s  landed and disarmed",
                t as f64 * 1e-6
            );
            outcome = "landed";
            break;
        }
    }

    let s = decoder.stats;
    let report = Report {
        outcome,
        vehicle: opts.vehicle.clone(),
        scenario: ap.scenario_name(),
        controller: ap.controller().to_string(),
        estimator: ap.state_source(),
        estimator_score: ap.estimator_score(),
        innovation_pass_fraction: ap.estimator_stats().map(|s| pass_fraction(&s)),
        estimator_stats: ap.estimator_stats(),
        sim_time_s: last_time.unwrap_or(0) as f64 * 1e-6,
        landed_at_s: ap.landed_at_s(),
        frames,
        duplicate_frames: duplicates,
        simulator_restarts: restarts,
        link_bad_crc: s.bad_crc,
        link_truncated: s.truncated,
        link_unknown_ids: s.unknown_id,
        score: ap.score(),
    };
    if let Some(path) = &opts.report {
        std::fs::write(
            path,
            serde_json::to_string_pretty(&report).expect("report serializes"),
        )?;
    }
    Ok(report)
}

fn describe(p: Phase) -> String {
    match p {
        Phase::Takeoff => "taking off".into(),
        Phase::Hold(i) => format!("holding setpoint of leg {i}"),
        Phase::Land => "landing".into(),
        Phase::Done => "scenario complete".into(),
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
