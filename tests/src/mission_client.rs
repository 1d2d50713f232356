//! The launcher as a ground station for `sitl --mission FILE`: it listens where the autopilot
//! sends (a `--gcs udpout` link to a port of ours), uploads the plan through the real MAVLink
//! mission protocol (MISSION_COUNT, answering MISSION_REQUEST_INT, MISSION_ACK) for the
//! mission, fence and rally lists, waits until the vehicle is ready to arm, arms, switches to
//! AUTO.MISSION, and watches MISSION_ITEM_REACHED until the vehicle has landed and disarmed.

use std::time::{Duration, Instant};

use anyhow::{anyhow, bail, Result};
use link::codec::{encode, Decoder};
use link::common::*;
use link::mavlink::{MavHeader, MavlinkVersion};
use link::MavMessage;
use missions::item::{MissionType, Plan};
use tokio::net::UdpSocket;

/// What the flight did, as the ground station saw it.
#[derive(Debug, Clone, Default)]
pub struct MissionOutcome {
    pub landed: bool,
    pub reached: Vec<u16>,
    pub total: u16,
    /// Wall seconds from MISSION_START's acceptance to disarm.
    pub wall_s: f64,
    /// Simulated seconds from start to disarm (from SYSTEM_TIME / time_boot_ms).
    pub mission_time_s: Option<f64>,
    pub texts: Vec<String>,
}

/// The vehicle answered an upload with a MISSION_ACK other than ACCEPTED (the error
/// [`fly`] returns then; `sitl` reports it as the outcome `mission_rejected`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct MissionRejected {
    pub kind: MissionType,
    /// The MAV_MISSION_RESULT, e.g. `MAV_MISSION_INVALID_SEQUENCE`.
    pub result: String,
    /// The vehicle's STATUSTEXT about it (empty if it sent none).
    pub reason: String,
}

impl std::fmt::Display for MissionRejected {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "the vehicle rejected the {}: {}", self.kind, self.result)?;
        if !self.reason.is_empty() {
            write!(f, " ({})", self.reason)?;
        }
        Ok(())
    }
}

impl std::error::Error for MissionRejected {}

const GCS_SYS: u8 = 255;
const GCS_COMP: u8 = 190;

/// Loads a `.plan` (QGC JSON) or WPL 110 (`.waypoints`, `.txt`) file. The extension chooses
/// the parser (so an empty or junk `.waypoints` file is reported as a bad WPL file, not as bad
/// JSON); only a file with another extension is told apart by its content.
pub fn load_plan(path: &std::path::Path) -> Result<Plan> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| anyhow!("cannot read mission file {}: {e}", path.display()))?;
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase);
    let wpl = match ext.as_deref() {
        Some("plan") => false,
        Some("waypoints" | "txt") => true,
        _ => text.trim_start().starts_with("QGC WPL"),
    };
    let empty = if text.trim().is_empty() {
        " (the file is empty)"
    } else {
        ""
    };
    if wpl {
        let f = missions::wpl::WaypointFile::parse(&text).map_err(|e| {
            anyhow!(
                "{}: not a valid QGC WPL 110 waypoints file{empty}: {e}",
                path.display()
            )
        })?;
        Ok(f.to_plan())
    } else {
        let plan = missions::plan::parse_plan(&text).map_err(|e| {
            anyhow!(
                "{}: not a valid QGC .plan (JSON) file{empty}: {e}",
                path.display()
            )
        })?;
        if plan.mission.is_empty() {
            bail!("{}: the plan has no mission items", path.display());
        }
        Ok(plan)
    }
}

struct Gcs {
    socket: UdpSocket,
    peer: Option<std::net::SocketAddr>,
    decoder: Decoder,
    seq: u8,
    buf: Vec<u8>,
    rx: Vec<u8>,
    texts: Vec<String>,
    /// The id of a STATUSTEXT whose chunks are still arriving (MAVLink 2 `id`/`chunk_seq`).
    text_open: Option<u16>,
    time_boot_ms: Option<u32>,
    /// Messages decoded from a datagram but not yet returned (a datagram may hold several).
    pending: std::collections::VecDeque<MavMessage>,
    /// The vehicle's system id: the first autopilot (component 1) heard on this link (1 + i for
    /// `sitl --instances` instance i).
    vehicle: Option<u8>,
    /// When our last HEARTBEAT went out: a ground station sends one every second, and a
    /// vehicle with NAV_DLL_ACT set counts COM_DL_LOSS_T of silence as a lost link.
    heartbeat_at: Option<Instant>,
}

impl Gcs {
    async fn send(&mut self, msg: MavMessage) -> Result<()> {
        let Some(peer) = self.peer else {
            bail!("no vehicle heard yet");
        };
        self.buf.clear();
        let h = MavHeader {
            system_id: GCS_SYS.into(),
            component_id: GCS_COMP,
            sequence: self.seq,
        };
        self.seq = self.seq.wrapping_add(1);
        encode(MavlinkVersion::V2, h, &msg, &mut self.buf);
        self.socket.send_to(&self.buf, peer).await?;
        Ok(())
    }

    /// The vehicle's (system, component) to address.
    fn target(&self) -> (u8, u8) {
        (self.vehicle.unwrap_or(1), 1)
    }

    /// Next message from the vehicle within `timeout` (None on timeout); our HEARTBEAT goes
    /// out meanwhile whenever a second has passed.
    async fn recv(&mut self, timeout: Duration) -> Result<Option<MavMessage>> {
        let deadline = tokio::time::Instant::now() + timeout;
        loop {
            if self.peer.is_some()
                && self
                    .heartbeat_at
                    .is_none_or(|t| t.elapsed() >= Duration::from_secs(1))
            {
                self.heartbeat_at = Some(Instant::now());
                self.send(MavMessage::HEARTBEAT(HEARTBEAT_DATA {
                    custom_mode: 0,
                    mavtype: MavType::MAV_TYPE_GCS,
                    autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
                    base_mode: MavModeFlag::empty(),
                    system_status: MavState::MAV_STATE_ACTIVE,
                    mavlink_version: 3,
                }))
                .await?;
            }
            if let Some(m) = self.pending.pop_front() {
                match &m {
                    MavMessage::STATUSTEXT(t) => {
                        let text = t.text.to_str().unwrap_or("").trim_end_matches('\0');
                        // A long text comes in 50-character chunks of one id: joined.
                        match self.texts.last_mut() {
                            Some(last)
                                if t.id != 0 && self.text_open == Some(t.id) && t.chunk_seq > 0 =>
                            {
                                last.push_str(text)
                            }
                            _ => self.texts.push(text.to_string()),
                        }
                        if text.len() < 50 || t.id == 0 {
                            self.text_open = None;
                            eprintln!("sitl: vehicle says: {}", self.texts.last().expect("pushed"));
                        } else {
                            self.text_open = Some(t.id);
                        }
                    }
                    MavMessage::GLOBAL_POSITION_INT(g) => self.time_boot_ms = Some(g.time_boot_ms),
                    MavMessage::ATTITUDE(a) => self.time_boot_ms = Some(a.time_boot_ms),
                    _ => {}
                }
                return Ok(Some(m));
            }
            let left = deadline.saturating_duration_since(tokio::time::Instant::now());
            if left.is_zero() {
                return Ok(None);
            }
            let Ok(r) = tokio::time::timeout(left, self.socket.recv_from(&mut self.rx)).await
            else {
                return Ok(None);
            };
            let (n, from) = r?;
            self.peer.get_or_insert(from);
            let pending = &mut self.pending;
            let vehicle = &mut self.vehicle;
            self.decoder.decode(&self.rx[..n], |f| {
                let sys = f.header.system_id as u8;
                if f.header.component_id == 1 && *vehicle.get_or_insert(sys) == sys {
                    if let Ok(m) = f.message {
                        pending.push_back(m);
                    }
                }
            });
        }
    }

    /// [`Self::command`], an error naming `what` and the last STATUSTEXT unless it is accepted.
    async fn command_accepted(&mut self, cmd: MavCmd, p: [f32; 7], what: &str) -> Result<()> {
        let r = self.command(cmd, p).await?;
        if r != MavResult::MAV_RESULT_ACCEPTED {
            bail!(
                "{what} refused ({r:?}): {}",
                self.texts.last().cloned().unwrap_or_default()
            );
        }
        Ok(())
    }

    async fn command(&mut self, cmd: MavCmd, p: [f32; 7]) -> Result<MavResult> {
        // Sent again after 400 ms without an answer, 10 times (a lossy link loses the command
        // or its ACK; every command the launcher sends may be repeated).
        for _ in 0..10 {
            self.send(link::command_long(cmd, p, self.target())).await?;
            let until = Instant::now() + Duration::from_millis(400);
            while Instant::now() < until {
                if let Some(MavMessage::COMMAND_ACK(a)) = self
                    .recv(until.saturating_duration_since(Instant::now()))
                    .await?
                {
                    if a.command == cmd {
                        return Ok(a.result);
                    }
                }
            }
        }
        bail!("no COMMAND_ACK for {cmd:?} after 10 tries")
    }

    async fn upload(&mut self, plan: &Plan, kind: MissionType) -> Result<()> {
        let count = plan.count(kind) as u16;
        // The mission protocol's retry, as MAVSDK's: when the vehicle is silent for a step's
        // timeout the last message goes again (a lost MISSION_COUNT, item or request), up
        // to RETRIES times in a row; each answer starts the count afresh.
        const STEP: Duration = Duration::from_millis(400);
        const RETRIES: u32 = 12;
        let mut last_sent = MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
            count,
            target_system: self.target().0,
            target_component: 1,
            mission_type: kind.to_mav(),
            opaque_id: 0,
        });
        self.send(last_sent.clone()).await?;
        let mut silent = 0;
        let mut last = Instant::now();
        loop {
            if last.elapsed() > STEP {
                silent += 1;
                if silent > RETRIES {
                    bail!(
                        "{kind} upload: the vehicle did not answer ({RETRIES} tries of {} ms, {})",
                        STEP.as_millis(),
                        match &last_sent {
                            MavMessage::MISSION_COUNT(_) => "MISSION_COUNT".to_string(),
                            MavMessage::MISSION_ITEM_INT(i) => format!("item {}", i.seq),
                            _ => "?".to_string(),
                        }
                    );
                }
                self.send(last_sent.clone()).await?;
                last = Instant::now();
            }
            let Some(m) = self.recv(Duration::from_millis(100)).await? else {
                continue;
            };
            match m {
                MavMessage::MISSION_REQUEST_INT(r) if r.mission_type == kind.to_mav() => {
                    last = Instant::now();
                    silent = 0;
                    let item = plan
                        .mission_item_int(kind, r.seq, self.target().0, 1)
                        .ok_or_else(|| anyhow!("vehicle asked for item {} of {count}", r.seq))?;
                    last_sent = MavMessage::MISSION_ITEM_INT(item);
                    self.send(last_sent.clone()).await?;
                }
                MavMessage::MISSION_ACK(a) if a.mission_type == kind.to_mav() => {
                    if a.mavtype == MavMissionResult::MAV_MISSION_ACCEPTED {
                        return Ok(());
                    }
                    // The vehicle's STATUSTEXT with the reason comes just before or
                    // just after its MISSION_ACK.
                    let mut reason = self.texts.last().cloned();
                    let until = Instant::now() + Duration::from_millis(300);
                    while Instant::now() < until {
                        let left = until.saturating_duration_since(Instant::now());
                        if let Some(MavMessage::STATUSTEXT(_)) = self.recv(left).await? {
                            reason = self.texts.last().cloned();
                            if self.text_open.is_none() {
                                break;
                            }
                        }
                    }
                    return Err(MissionRejected {
                        kind,
                        result: format!("{:?}", a.mavtype),
                        reason: reason.unwrap_or_default(),
                    }
                    .into());
                }
                _ => {}
            }
        }
    }
}

/// How long a vehicle may take to become ready to arm, simulated ms.
const READY_WITHIN_MS: u32 = 60_000;

/// Flies `plan`: upload, arm, mission, until disarmed after landing or `limit` wall time.
pub async fn fly(socket: UdpSocket, plan: Plan, limit: Duration) -> Result<MissionOutcome> {
    let mut g = Gcs {
        socket,
        peer: None,
        decoder: Decoder::new(),
        seq: 0,
        buf: Vec::with_capacity(300),
        rx: vec![0u8; 65_536],
        texts: Vec::new(),
        text_open: None,
        time_boot_ms: None,
        pending: std::collections::VecDeque::new(),
        vehicle: None,
        heartbeat_at: None,
    };
    let wall = Instant::now();
    let deadline = wall + limit;
    // The vehicle speaks first (HEARTBEAT), as PX4.
    loop {
        if Instant::now() > deadline {
            bail!("no HEARTBEAT from the vehicle");
        }
        if let Some(MavMessage::HEARTBEAT(_)) = g.recv(Duration::from_secs(1)).await? {
            break;
        }
    }
    // SYS_STATUS (PREARM_CHECK) at 50 Hz of wall time instead of 2 Hz: at --speed max the
    // default rate would leave tens of simulated seconds between readiness and arming.
    let sys_status_id = 1.0;
    let r = g
        .command(
            MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
            [sys_status_id, 20_000.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        )
        .await?;
    if r != MavResult::MAV_RESULT_ACCEPTED {
        eprintln!("sitl: the vehicle refused a faster SYS_STATUS ({r:?}); arming may start late");
    }
    // Ready to arm: PREARM_CHECK healthy in SYS_STATUS, within a minute of simulated time
    // (the estimator needs about 8 s): a vehicle that refuses (a critical battery, a sensor
    // that never comes up) says why in a STATUSTEXT, which the error repeats.
    let mut first_ms = None;
    loop {
        if Instant::now() > deadline {
            bail!("the vehicle did not become ready to arm");
        }
        if let Some(now) = g.time_boot_ms {
            let since = now.saturating_sub(*first_ms.get_or_insert(now));
            if since > READY_WITHIN_MS {
                bail!(
                    "the vehicle did not become ready to arm within {} s of simulated time{}",
                    READY_WITHIN_MS / 1000,
                    g.texts
                        .last()
                        .map(|t| format!(" (it said: {t})"))
                        .unwrap_or_default()
                );
            }
        }
        if let Some(MavMessage::SYS_STATUS(s)) = g.recv(Duration::from_secs(1)).await? {
            if s.onboard_control_sensors_health
                .contains(MavSysStatusSensor::MAV_SYS_STATUS_PREARM_CHECK)
            {
                break;
            }
        }
    }
    // Uploaded once the vehicle is ready to arm: it then knows where it is, so it checks the
    // mission's legs against the obstacles it knows (the fence first, whose exclusion zones
    // are among them).
    for kind in [MissionType::Fence, MissionType::Rally, MissionType::Mission] {
        if plan.count(kind) > 0 || kind == MissionType::Mission {
            g.upload(&plan, kind).await?;
            eprintln!("sitl: uploaded {} {kind} items", plan.count(kind));
        }
    }
    let arm = [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
    g.command_accepted(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, arm, "arming")
        .await?;
    let mission_mode = [1.0, 4.0, 4.0, 0.0, 0.0, 0.0, 0.0];
    g.command_accepted(MavCmd::MAV_CMD_DO_SET_MODE, mission_mode, "mission start")
        .await?;
    let start_wall = Instant::now();
    let start_ms = g.time_boot_ms;
    eprintln!("sitl: armed, mission started");
    let mut out = MissionOutcome {
        total: plan.mission.len() as u16,
        ..MissionOutcome::default()
    };
    let mut was_armed = true;
    while Instant::now() < deadline {
        let Some(m) = g.recv(Duration::from_secs(1)).await? else {
            continue;
        };
        match m {
            MavMessage::MISSION_ITEM_REACHED(r) if !out.reached.contains(&r.seq) => {
                out.reached.push(r.seq);
            }
            MavMessage::HEARTBEAT(h) => {
                let armed = h
                    .base_mode
                    .contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED);
                // A flight termination (the failure detector stopped the motors in the air)
                // is no landing: the run ends with the crash that follows.
                let terminated = h.system_status == MavState::MAV_STATE_FLIGHT_TERMINATION;
                if was_armed && !armed && !terminated {
                    out.landed = true;
                    break;
                }
                was_armed = armed;
            }
            _ => {}
        }
    }
    out.wall_s = start_wall.elapsed().as_secs_f64();
    out.mission_time_s = match (start_ms, g.time_boot_ms) {
        (Some(a), Some(b)) => Some(f64::from(b.saturating_sub(a)) * 1e-3),
        _ => None,
    };
    out.texts = g.texts;
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Issue 18: an empty or junk `.waypoints` file was reported as "not valid JSON".
    #[test]
    fn the_extension_chooses_the_parser_and_the_error_says_which_format() {
        let dir = std::env::temp_dir().join(format!("load-plan-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let write = |name: &str, text: &str| {
            let p = dir.join(name);
            std::fs::write(&p, text).unwrap();
            p
        };
        let err = |p: &std::path::Path| format!("{:#}", load_plan(p).unwrap_err());
        let e = err(&write("empty.waypoints", ""));
        assert!(
            e.contains("not a valid QGC WPL 110 waypoints file (the file is empty)")
                && e.contains("QGC WPL 110"),
            "{e}"
        );
        let e = err(&write("junk.waypoints", "hello\nworld\n"));
        assert!(
            e.contains("not a valid QGC WPL 110 waypoints file: line 1") && !e.contains("JSON"),
            "{e}"
        );
        let e = err(&write("junk.txt", "{}"));
        assert!(e.contains("WPL"), "{e}");
        let e = err(&write("junk.plan", "QGC WPL 110\n"));
        assert!(e.contains("not a valid QGC .plan (JSON) file"), "{e}");
        // Another extension: the content decides.
        let wpl = "QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\t0\t47.397742\t8.545594\t488\t1\n\
                   1\t0\t3\t22\t0\t0\t0\t0\t0\t0\t10\t1\n";
        assert!(load_plan(&write("m.mission", wpl)).is_ok());
        let e = err(&write("m.mission", "nonsense"));
        assert!(e.contains("JSON"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
