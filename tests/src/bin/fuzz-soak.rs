//! `fuzz-soak`: structure-aware fuzzing of the autopilot's ground-station surface while it flies
//! a mission, over a real UDP link, as a misbehaving second ground station would.
//!
//! It starts `sitl --mission FILE --gcs udpin:127.0.0.1:PORT` (the launcher's own ground
//! station flies the mission on its own link) and, once the vehicle is armed, sends `--frames`
//! seeded frames to PORT: random bytes, valid frames with a flipped byte or cut short, MAVLink 1
//! frames, unknown message ids, and well-formed messages with hostile fields (NaN, infinities,
//! huge and negative values, absurd counts, unknown parameter names, FTP and log-download
//! requests with random offsets, message-interval requests), addressed to the vehicle where the
//! vehicle must refuse them and to other systems where it must ignore them; and, to the
//! autopilot's simulator socket, sensor frames with hostile values from a stranger's address.
//! Meanwhile it
//! measures the gaps between the HEARTBEATs the vehicle sends it. At the end it prints what was
//! sent by kind, what the autopilot counted, the largest HEARTBEAT gap and the flight's outcome;
//! it exits 1 unless the mission was flown to its end and landed and no HEARTBEAT gap exceeded
//! 2.5 s (the vehicle's HEARTBEAT to a udpin peer is 1 Hz).
//!
//! Not sent to the vehicle: frames that would legitimately change the flight (arming,
//! disarming, modes, take-off, reposition, a valid mission, parameter changes, signing setup):
//! those go to system ids that are not the vehicle's, which it must ignore.

use std::net::UdpSocket;
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use clap::Parser;
use link::codec::{encode, Decoder};
use link::common::*;
use link::mavlink::types::CharArray;
use link::mavlink::{MavHeader, MavlinkVersion};
use link::rng::Rng;
use link::MavMessage;

#[derive(Debug, Parser)]
#[command(about = "Fuzz the ground-station link of a flying vehicle; report and check the outcome")]
struct Args {
    /// Frames to send.
    #[arg(long, default_value_t = 1_000_000)]
    frames: u64,
    /// Seed of the frame generator.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// The mission the launcher flies meanwhile.
    #[arg(long, default_value = "missions/examples/survey-lawnmower.waypoints")]
    mission: PathBuf,
    /// sitl --speed of the flight (1: real time, so that the flight lasts while frames go).
    #[arg(long, default_value = "1")]
    speed: String,
    /// At most this many frames per second (0: as fast as the socket takes them).
    #[arg(long, default_value_t = 200_000)]
    rate: u64,
    /// Work directory (sitl's, the summary).
    #[arg(long, default_value = "out/fuzz-soak")]
    work_dir: PathBuf,
}

/// What a generated frame is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
enum Kind {
    RandomBytes,
    FlippedByte,
    Truncated,
    MavlinkV1,
    UnknownId,
    HostileToVehicle,
    ActionForOthers,
    /// To the autopilot's simulator socket, from a stranger: sensor frames with hostile
    /// values (HIL_SENSOR, HIL_GPS, BATTERY_STATUS) and broken frames.
    SimLink,
}

const KINDS: [Kind; 8] = [
    Kind::RandomBytes,
    Kind::FlippedByte,
    Kind::Truncated,
    Kind::MavlinkV1,
    Kind::UnknownId,
    Kind::HostileToVehicle,
    Kind::ActionForOthers,
    Kind::SimLink,
];

/// A ground station's HEARTBEAT.
fn gcs_heartbeat(custom_mode: u32) -> MavMessage {
    MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode,
        mavtype: MavType::MAV_TYPE_GCS,
        autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
        base_mode: MavModeFlag::empty(),
        system_status: MavState::MAV_STATE_ACTIVE,
        mavlink_version: 3,
    })
}

struct Gen {
    rng: Rng,
    seq: u8,
}

impl Gen {
    fn below(&mut self, n: u64) -> u64 {
        self.rng.next_u64() % n.max(1)
    }

    fn hostile_f32(&mut self) -> f32 {
        match self.below(8) {
            0 => f32::NAN,
            1 => f32::INFINITY,
            2 => f32::NEG_INFINITY,
            3 => f32::MAX,
            4 => -f32::MAX,
            5 => f32::MIN_POSITIVE / 2.0,
            6 => -0.0,
            _ => (self.rng.normal() * 1e4) as f32,
        }
    }

    fn header(&mut self) -> MavHeader {
        self.seq = self.seq.wrapping_add(1);
        MavHeader {
            system_id: 200 + self.below(50) as u32,
            component_id: self.below(256) as u8,
            sequence: self.seq,
        }
    }

    fn name(&mut self) -> CharArray<16> {
        let mut b = [0u8; 16];
        let n = self.below(17) as usize;
        for c in b.iter_mut().take(n) {
            *c = self.below(256) as u8;
        }
        CharArray::new(b)
    }

    /// A well-formed message the vehicle must refuse or answer without changing its flight.
    fn hostile(&mut self) -> MavMessage {
        let target = if self.below(4) == 0 { 0 } else { 1 };
        let f = |g: &mut Self| g.hostile_f32();
        match self.below(9) {
            0 => MavMessage::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA {
                param_index: self.below(65_536) as i16,
                target_system: target,
                target_component: 1,
                param_id: self.name(),
            }),
            1 => MavMessage::PARAM_SET(PARAM_SET_DATA {
                param_value: f(self),
                target_system: target,
                target_component: 1,
                // Names no parameter has (a random name), so nothing is changed.
                param_id: {
                    let mut n = self.name();
                    n.as_mut()[0] = b'~';
                    n
                },
                param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
            }),
            2 => MavMessage::MISSION_REQUEST_LIST(MISSION_REQUEST_LIST_DATA {
                target_system: target,
                target_component: 1,
                mission_type: MavMissionType::MAV_MISSION_TYPE_ALL,
            }),
            3 => MavMessage::MISSION_REQUEST_INT(MISSION_REQUEST_INT_DATA {
                seq: self.below(65_536) as u16,
                target_system: target,
                target_component: 1,
                mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
            }),
            4 => MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
                param1: f(self),
                param2: f(self),
                param3: f(self),
                param4: f(self),
                param5: f(self),
                param6: f(self),
                param7: f(self),
                // Unknown commands, and requests for messages and intervals.
                command: match self.below(3) {
                    0 => MavCmd::MAV_CMD_REQUEST_MESSAGE,
                    1 => MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
                    _ => MavCmd::MAV_CMD_DO_SET_SERVO,
                },
                target_system: target,
                target_component: 1,
                confirmation: self.below(256) as u8,
            }),
            5 => MavMessage::FILE_TRANSFER_PROTOCOL(FILE_TRANSFER_PROTOCOL_DATA {
                target_network: 0,
                target_system: target,
                target_component: 1,
                payload: std::array::from_fn(|_| self.below(256) as u8),
            }),
            6 => MavMessage::LOG_REQUEST_DATA(LOG_REQUEST_DATA_DATA {
                ofs: self.rng.next_u64() as u32,
                count: self.rng.next_u64() as u32,
                id: self.below(65_536) as u16,
                target_system: target,
                target_component: 1,
            }),
            7 => MavMessage::MISSION_ITEM_INT(MISSION_ITEM_INT_DATA {
                // No upload is open: an item out of the blue.
                param1: f(self),
                param2: f(self),
                param3: f(self),
                param4: f(self),
                x: self.rng.next_u64() as i32,
                y: self.rng.next_u64() as i32,
                z: f(self),
                seq: self.below(65_536) as u16,
                command: MavCmd::MAV_CMD_NAV_WAYPOINT,
                target_system: target,
                target_component: 1,
                frame: MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT,
                current: 0,
                autocontinue: 1,
                mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
            }),
            _ => gcs_heartbeat(self.rng.next_u64() as u32),
        }
    }

    /// A message that would change the flight, addressed to a system that is not the vehicle.
    #[allow(deprecated)] // SET_MODE: still what old ground stations send.
    fn action_for_others(&mut self) -> MavMessage {
        let target = 2 + self.below(250) as u8;
        let f = |g: &mut Self| g.hostile_f32();
        match self.below(4) {
            0 => link::command_long(
                match self.below(5) {
                    0 => MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
                    1 => MavCmd::MAV_CMD_NAV_TAKEOFF,
                    2 => MavCmd::MAV_CMD_DO_SET_MODE,
                    3 => MavCmd::MAV_CMD_DO_REPOSITION,
                    _ => MavCmd::MAV_CMD_NAV_LAND,
                },
                [
                    f(self),
                    21196.0,
                    f(self),
                    f(self),
                    f(self),
                    f(self),
                    f(self),
                ],
                (target, 1),
            ),
            1 => MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
                count: self.below(65_536) as u16,
                target_system: target,
                target_component: 1,
                mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
                opaque_id: 0,
            }),
            2 => MavMessage::SET_MODE(SET_MODE_DATA {
                custom_mode: self.rng.next_u64() as u32,
                target_system: target,
                base_mode: MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED,
            }),
            _ => MavMessage::MISSION_CLEAR_ALL(MISSION_CLEAR_ALL_DATA {
                target_system: target,
                target_component: 1,
                mission_type: MavMissionType::MAV_MISSION_TYPE_ALL,
            }),
        }
    }

    /// A simulator message with hostile values, as a stranger would inject it.
    fn sim_message(&mut self) -> MavMessage {
        let f = |g: &mut Self| f64::from(g.hostile_f32());
        match self.below(3) {
            0 => MavMessage::HIL_SENSOR(
                link::hil::SensorFrame {
                    time_us: self.rng.next_u64() >> self.below(64),
                    accel_frd_mps2: nalgebra::Vector3::new(f(self), f(self), f(self)),
                    gyro_frd_radps: nalgebra::Vector3::new(f(self), f(self), f(self)),
                    mag_frd_gauss: Some(nalgebra::Vector3::new(f(self), f(self), f(self))),
                    baro: None,
                }
                .to_mavlink(),
            ),
            1 => MavMessage::HIL_GPS(HIL_GPS_DATA {
                time_usec: self.rng.next_u64(),
                lat: self.rng.next_u64() as i32,
                lon: self.rng.next_u64() as i32,
                alt: self.rng.next_u64() as i32,
                fix_type: 3,
                satellites_visible: 12,
                ..Default::default()
            }),
            _ => MavMessage::BATTERY_STATUS(BATTERY_STATUS_DATA {
                voltages: [self.below(65_536) as u16; 10],
                battery_remaining: self.below(256) as i8,
                current_battery: self.below(65_536) as i16,
                ..Default::default()
            }),
        }
    }

    fn frame(&mut self, kind: Kind, out: &mut Vec<u8>) {
        out.clear();
        match kind {
            Kind::SimLink => {
                if self.below(2) == 0 {
                    let m = self.sim_message();
                    let h = self.header();
                    encode(MavlinkVersion::V2, h, &m, out);
                } else {
                    let k = KINDS[self.below(5) as usize];
                    self.frame(k, out);
                }
            }
            Kind::RandomBytes => {
                let n = 1 + self.below(300) as usize;
                // Half of them start like a MAVLink frame, to reach past the magic byte.
                for i in 0..n {
                    out.push(self.below(256) as u8);
                    if i == 0 && self.below(2) == 0 {
                        out[0] = if self.below(2) == 0 { 0xFD } else { 0xFE };
                    }
                }
            }
            Kind::FlippedByte | Kind::Truncated => {
                let m = self.hostile();
                let h = self.header();
                encode(MavlinkVersion::V2, h, &m, out);
                if kind == Kind::FlippedByte {
                    let i = self.below(out.len() as u64) as usize;
                    out[i] ^= 1 << self.below(8);
                } else {
                    let n = self.below(out.len() as u64) as usize;
                    out.truncate(n.max(1));
                }
            }
            Kind::MavlinkV1 => {
                let m = self.hostile();
                let h = self.header();
                encode(MavlinkVersion::V1, h, &m, out);
            }
            Kind::UnknownId => {
                let m = self.hostile();
                let h = self.header();
                encode(MavlinkVersion::V2, h, &m, out);
                // Another message id (bytes 7..10): unknown, or known with the wrong CRC extra.
                if out.len() > 10 {
                    out[7] = self.below(256) as u8;
                    out[8] = self.below(256) as u8;
                    out[9] = 0;
                }
            }
            Kind::HostileToVehicle => {
                let m = self.hostile();
                let h = self.header();
                encode(MavlinkVersion::V2, h, &m, out);
            }
            Kind::ActionForOthers => {
                let m = self.action_for_others();
                let h = self.header();
                encode(MavlinkVersion::V2, h, &m, out);
            }
        }
    }
}

/// The autopilot's own port on the simulator link, from the launcher's log ("... (local
/// udp://127.0.0.1:PORT)").
fn autopilot_sim_port(log: &std::path::Path) -> Option<u16> {
    let text = std::fs::read_to_string(log).ok()?;
    let line = text
        .lines()
        .find(|l| l.contains("waiting for the simulator") && l.contains("(local udp://"))?;
    let rest = line.split("(local udp://").nth(1)?;
    rest.split(')').next()?.rsplit(':').next()?.parse().ok()
}

fn main() -> Result<()> {
    let args = Args::parse();
    let sitl = tests::sibling_binary_dir()?.join("sitl");
    std::fs::create_dir_all(&args.work_dir)?;
    let port = {
        let s = UdpSocket::bind("127.0.0.1:0")?;
        s.local_addr()?.port()
    };
    let summary = args.work_dir.join("summary.json");
    let _ = std::fs::remove_file(&summary);
    eprintln!(
        "fuzz-soak: flying {} at --speed {} and sending {} frames to udpin:127.0.0.1:{port} (seed {})",
        args.mission.display(),
        args.speed,
        args.frames,
        args.seed
    );
    let mut child = Command::new(&sitl)
        .arg("--mission")
        .arg(&args.mission)
        .args(["--speed", &args.speed, "--no-log", "--gcs"])
        .arg(format!("udpin:127.0.0.1:{port}"))
        .arg("--work-dir")
        .arg(&args.work_dir)
        .arg("--data-dir")
        .arg(args.work_dir.join("data"))
        .arg("--summary-json")
        .arg(&summary)
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(args.work_dir.join("sitl.log"))?)
        .spawn()
        .with_context(|| format!("starting {}", sitl.display()))?;

    let sim_sock = UdpSocket::bind("127.0.0.1:0")?;
    sim_sock.set_nonblocking(true)?;
    let mut sim_port: Option<u16> = None;
    let sock = UdpSocket::bind("127.0.0.1:0")?;
    sock.connect(("127.0.0.1", port))?;
    sock.set_nonblocking(true)?;
    let mut g = Gen {
        rng: Rng::new(args.seed),
        seq: 0,
    };
    let mut decoder = Decoder::new();
    let mut rx = vec![0u8; 65_536];
    let mut buf = Vec::with_capacity(400);
    let mut sent = std::collections::BTreeMap::<Kind, u64>::new();
    let (mut last_hb, mut max_gap, mut armed_seen) = (None::<Instant>, Duration::ZERO, false);
    let (mut total, mut refused_by_socket) = (0u64, 0u64);
    let start = Instant::now();
    let mut fuzz_start = None;
    let deadline = start + Duration::from_secs(3600);
    let mut announced = 0u64;
    loop {
        if Instant::now() > deadline {
            let _ = child.kill();
            bail!("no end within an hour");
        }
        if let Some(status) = child.try_wait()? {
            eprintln!("fuzz-soak: sitl exited ({status})");
            break;
        }
        // Read what the vehicle sends us: HEARTBEATs (gaps) and whether it is armed.
        while let Ok(n) = sock.recv(&mut rx) {
            decoder.decode(&rx[..n], |f| {
                if let Ok(MavMessage::HEARTBEAT(h)) = &f.message {
                    if f.header.system_id == 1 {
                        let now = Instant::now();
                        if let Some(prev) = last_hb {
                            max_gap = max_gap.max(now - prev);
                        }
                        last_hb = Some(now);
                        armed_seen |= h
                            .base_mode
                            .contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED);
                    }
                }
            });
        }
        // A HEARTBEAT of our own so that the vehicle keeps us as a peer, then the frames once
        // it flies.
        if last_hb.is_none() || !armed_seen || total >= args.frames {
            let hb = gcs_heartbeat(0);
            buf.clear();
            let h = g.header();
            encode(MavlinkVersion::V2, h, &hb, &mut buf);
            let _ = sock.send(&buf);
            std::thread::sleep(Duration::from_millis(100));
            continue;
        }
        let t0 = *fuzz_start.get_or_insert_with(Instant::now);
        if sim_port.is_none() {
            sim_port = autopilot_sim_port(&args.work_dir.join("sitl.log"));
        }
        for _ in 0..1000 {
            let kind = KINDS[g.below(KINDS.len() as u64) as usize];
            g.frame(kind, &mut buf);
            let r = match (kind, sim_port) {
                (Kind::SimLink, Some(p)) => sim_sock.send_to(&buf, ("127.0.0.1", p)),
                (Kind::SimLink, None) => continue,
                _ => sock.send(&buf),
            };
            match r {
                Ok(_) => {
                    *sent.entry(kind).or_default() += 1;
                    total += 1;
                }
                Err(_) => refused_by_socket += 1,
            }
        }
        if args.rate > 0 {
            let due = Duration::from_secs_f64(total as f64 / args.rate as f64);
            if let Some(wait) = due.checked_sub(t0.elapsed()) {
                std::thread::sleep(wait);
            }
        }
        if total >= announced + 1_000_000 || total >= args.frames {
            announced = total;
            eprintln!(
                "fuzz-soak: {total} frames sent in {:.0} s, largest HEARTBEAT gap {:.2} s",
                t0.elapsed().as_secs_f64(),
                max_gap.as_secs_f64()
            );
        }
    }
    let s: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(&summary).context("reading the flight's summary")?,
    )?;
    let ap = &s["autopilot_report"];
    println!("fuzz-soak: seed {}, {total} frames sent", args.seed);
    for (k, n) in &sent {
        println!("  {:<18} {n}", format!("{k:?}"));
    }
    println!("  (the socket refused {refused_by_socket} sends: a full buffer)");
    let n = |v: &serde_json::Value| v.as_u64().unwrap_or(0);
    let seen = n(&ap["gcs"]["frames"])
        + n(&ap["gcs_link_bad_crc"])
        + n(&ap["gcs_link_truncated"])
        + n(&ap["gcs_link_unknown_ids"]);
    println!(
        "the autopilot's decoder saw {seen} frames (the rest the kernel dropped: a UDP socket's buffer is finite)"
    );
    println!(
        "autopilot counted: {} frames decoded, {} bad CRC, {} truncated, {} unknown ids, {} not for it; {} commands ({} unsupported)",
        ap["gcs"]["frames"],
        ap["gcs_link_bad_crc"],
        ap["gcs_link_truncated"],
        ap["gcs_link_unknown_ids"],
        ap["gcs"]["not_for_us"],
        ap["gcs"]["commands"],
        ap["gcs"]["commands_unsupported"]
    );
    println!(
        "largest HEARTBEAT gap {:.2} s; flight: {} ({}), {}/{} waypoints",
        max_gap.as_secs_f64(),
        s["outcome"],
        s["message"].as_str().unwrap_or(""),
        s["waypoints_reached"],
        s["waypoints_total"]
    );
    println!(
        "simulator link: {} datagrams from the stranger ignored (not from the simulator's address), truth hash {}",
        ap["sim_foreign_datagrams"], s["truth_hash"]
    );
    let flown = s["outcome"] == "landed" && s["waypoints_reached"] == s["waypoints_total"];
    if !flown {
        bail!("the mission was not flown to its end: {}", s["message"]);
    }
    if total < args.frames {
        bail!(
            "only {total} of {} frames were sent before the flight ended",
            args.frames
        );
    }
    if max_gap > Duration::from_millis(2500) {
        bail!("a HEARTBEAT gap of {:.2} s", max_gap.as_secs_f64());
    }
    println!("OK");
    Ok(())
}
