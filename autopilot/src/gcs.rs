//! Ground-station telemetry, outbound: what lets QGroundControl, MAVProxy or pymavlink see the
//! vehicle. As PX4 SITL, the autopilot sends to udp 127.0.0.1:14550 (GCS) and 127.0.0.1:14540
//! (API clients) by default. Rates are on the wall clock, because the ground station lives there.
//!
//! Sent: HEARTBEAT 1 Hz (system 1, component 1, MAV_TYPE_QUADROTOR, MAV_AUTOPILOT_PX4, PX4
//! custom mode), ATTITUDE and GLOBAL_POSITION_INT and LOCAL_POSITION_NED at 10 Hz. The
//! vehicle side of the MAVLink services (commands, missions, parameters) is not here yet.

use std::net::{SocketAddr, UdpSocket};
use std::time::{Duration, Instant};

use link::codec::encode;
use link::common::{
    MavAutopilot, MavModeFlag, MavState, MavType, ATTITUDE_DATA, GLOBAL_POSITION_INT_DATA,
    HEARTBEAT_DATA, LOCAL_POSITION_NED_DATA,
};
use link::geo::{deg_to_e7, m_to_mm, LocalFrame};
use link::mavlink::{MavHeader, MavlinkVersion};
use link::MavMessage;

use crate::types::NavState;

/// PX4 custom mode `(sub << 24) | (main << 16)`; the vehicle reports AUTO (4) LOITER (3), PX4's
/// Hold, on the ground and while flying a scenario.
fn px4_custom_mode(main: u32, sub: u32) -> u32 {
    (sub << 24) | (main << 16)
}

/// Parses a `--gcs` link: `udpout:HOST:PORT` or `HOST:PORT`.
pub fn parse_gcs_link(s: &str) -> Result<SocketAddr, String> {
    let addr = s
        .strip_prefix("udpout:")
        .or_else(|| s.strip_prefix("udpout://"))
        .unwrap_or(s);
    addr.parse()
        .map_err(|_| format!("expected udpout:HOST:PORT (e.g. udpout:127.0.0.1:14550), got {s:?}"))
}

/// PX4 SITL's default ground-station links.
pub const DEFAULT_GCS_LINKS: [&str; 2] = ["127.0.0.1:14550", "127.0.0.1:14540"];

/// The vehicle's HEARTBEAT: a PX4 quadrotor, armed or not, in Hold.
pub fn heartbeat(armed: bool) -> MavMessage {
    let mut base_mode = MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED;
    if armed {
        base_mode |= MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED;
    }
    MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode: px4_custom_mode(4, 3),
        mavtype: MavType::MAV_TYPE_QUADROTOR,
        autopilot: MavAutopilot::MAV_AUTOPILOT_PX4,
        base_mode,
        system_status: if armed {
            MavState::MAV_STATE_ACTIVE
        } else {
            MavState::MAV_STATE_STANDBY
        },
        mavlink_version: 3,
    })
}

#[derive(Debug)]
pub struct Telemetry {
    socket: UdpSocket,
    targets: Vec<SocketAddr>,
    seq: u8,
    last_heartbeat: Option<Instant>,
    last_state: Option<Instant>,
    buf: Vec<u8>,
}

impl Telemetry {
    pub fn new(targets: Vec<SocketAddr>) -> std::io::Result<Self> {
        let socket = UdpSocket::bind("0.0.0.0:0")?;
        socket.set_nonblocking(true)?;
        Ok(Self {
            socket,
            targets,
            seq: 0,
            last_heartbeat: None,
            last_state: None,
            buf: Vec::with_capacity(256),
        })
    }

    pub fn targets(&self) -> &[SocketAddr] {
        &self.targets
    }

    fn due(last: &mut Option<Instant>, period: Duration) -> bool {
        if last.is_none_or(|t| t.elapsed() >= period) {
            *last = Some(Instant::now());
            true
        } else {
            false
        }
    }

    /// Sends whatever is due. `local` converts the NED state to latitude/longitude.
    pub fn poll(&mut self, armed: bool, nav: Option<&NavState>, local: Option<&LocalFrame>) {
        if self.targets.is_empty() {
            return;
        }
        self.buf.clear();
        if Self::due(&mut self.last_heartbeat, Duration::from_secs(1)) {
            self.push(&heartbeat(armed));
        }
        if let (Some(n), Some(l)) = (nav, local) {
            if Self::due(&mut self.last_state, Duration::from_millis(100)) {
                let t_ms = (n.time_us / 1000) as u32;
                let (roll, pitch, yaw) = n.attitude.euler_angles();
                self.push(&MavMessage::ATTITUDE(ATTITUDE_DATA {
                    time_boot_ms: t_ms,
                    roll: roll as f32,
                    pitch: pitch as f32,
                    yaw: yaw as f32,
                    rollspeed: n.rates_frd_radps.x as f32,
                    pitchspeed: n.rates_frd_radps.y as f32,
                    yawspeed: n.rates_frd_radps.z as f32,
                }));
                let g = l.to_geodetic(&n.pos_ned_m);
                let v = n.vel_ned_mps;
                self.push(&MavMessage::GLOBAL_POSITION_INT(GLOBAL_POSITION_INT_DATA {
                    time_boot_ms: t_ms,
                    lat: deg_to_e7(g.lat_deg),
                    lon: deg_to_e7(g.lon_deg),
                    alt: m_to_mm(g.alt_amsl_m),
                    relative_alt: m_to_mm(-n.pos_ned_m.z),
                    vx: link::geo::mps_to_cmps_i16(v.x),
                    vy: link::geo::mps_to_cmps_i16(v.y),
                    vz: link::geo::mps_to_cmps_i16(v.z),
                    hdg: (yaw.to_degrees().rem_euclid(360.0) * 100.0).round() as u16,
                }));
                self.push(&MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
                    time_boot_ms: t_ms,
                    x: n.pos_ned_m.x as f32,
                    y: n.pos_ned_m.y as f32,
                    z: n.pos_ned_m.z as f32,
                    vx: v.x as f32,
                    vy: v.y as f32,
                    vz: v.z as f32,
                }));
            }
        }
        if !self.buf.is_empty() {
            for t in &self.targets {
                // Nobody listening is normal (no ground station running).
                let _ = self.socket.send_to(&self.buf, t);
            }
        }
    }

    fn push(&mut self, msg: &MavMessage) {
        let header = MavHeader {
            system_id: 1,
            component_id: 1,
            sequence: self.seq,
        };
        self.seq = self.seq.wrapping_add(1);
        encode(MavlinkVersion::V2, header, msg, &mut self.buf);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use link::codec::Decoder;

    #[test]
    fn a_listener_receives_a_px4_quadrotor_heartbeat() {
        let listener = UdpSocket::bind("127.0.0.1:0").unwrap();
        listener
            .set_read_timeout(Some(Duration::from_secs(2)))
            .unwrap();
        let mut t = Telemetry::new(vec![listener.local_addr().unwrap()]).unwrap();
        t.poll(false, None, None);
        let mut buf = [0u8; 512];
        let (n, _) = listener.recv_from(&mut buf).unwrap();
        let mut got = None;
        Decoder::new().decode(&buf[..n], |f| {
            if let Ok(MavMessage::HEARTBEAT(h)) = f.message {
                got = Some((f.header.system_id, f.header.component_id, h));
            }
        });
        let (sys, comp, h) = got.unwrap();
        assert_eq!((sys, comp), (1, 1));
        assert_eq!(h.autopilot, MavAutopilot::MAV_AUTOPILOT_PX4);
        assert_eq!(h.mavtype, MavType::MAV_TYPE_QUADROTOR);
        assert_eq!(h.custom_mode, 0x0304_0000, "AUTO.LOITER (Hold)");
    }
}
