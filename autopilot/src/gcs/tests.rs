//! The ground-station server as a protocol machine: scripted client frames (encoded and
//! decoded as on the wire), a fake wall clock, and a fake vehicle that applies the server's
//! actions. Each test plays what a real client does (MAVSDK, pymavlink, MAVProxy, QGC).

#![allow(deprecated)]

use std::time::Duration;

use link::codec::{encode, encode_raw_v2, Decoder};
use link::common::*;
use link::geo::{Geodetic, LocalFrame};
use link::mavlink::{MavHeader, MavlinkVersion, MessageData};
use link::{command_long, MavMessage};
use missions::item::MissionType;
use nalgebra::{UnitQuaternion, Vector3};

use super::*;
use crate::navigation::planning::route::{RouteParams, RoutePlanner};
use crate::navigation::planning::{Footprint, Prism};
use crate::params::ParamStore;
use crate::types::NavState;
use crate::vehicle::{CommandOutcome, FlightMode, Home, LandedState, MissionProgress};

const HOME: Geodetic = Geodetic {
    lat_deg: 47.397742,
    lon_deg: 8.545594,
    alt_amsl_m: 488.0,
};

/// A ground station: its ids and protocol version.
#[derive(Debug, Clone, Copy)]
struct Client {
    sys: u8,
    comp: u8,
    version: MavlinkVersion,
}

const MAVSDK: Client = Client {
    sys: 245,
    comp: 190,
    version: MavlinkVersion::V2,
};
const PYMAVLINK: Client = Client {
    sys: 255,
    comp: 0,
    version: MavlinkVersion::V1,
};

/// A queued message: decoded, or a raw payload (message id, bytes).
type Sent = Result<MavMessage, (u32, Vec<u8>)>;

/// A vehicle that takes every action and answers as told.
struct Rig {
    server: GcsServer,
    now: Duration,
    params: ParamStore,
    nav: NavState,
    local: LocalFrame,
    home: Home,
    /// The circle being orbited (centre, signed radius).
    orbit: Option<(Geodetic, f64)>,
    /// What the estimator reports (None: flying on truth).
    estimator: Option<EstimatorView>,
    /// The battery (None: no reading).
    battery: Option<(
        link::battery::BatteryReading,
        crate::commander::BatteryLevel,
    )>,
    /// The IMU frame the view shows (level, at rest).
    sensors: link::hil::SensorFrame,
    /// Home is set (else the view has none, as before the first valid position).
    home_set: bool,
    mode: FlightMode,
    armed: bool,
    /// What the vehicle answers to commands (default: accepted).
    answer: Box<dyn Fn(&VehicleCommand) -> CommandOutcome>,
    commands: Vec<VehicleCommand>,
    installed: Vec<MissionType>,
    /// Offboard setpoints handed to the vehicle.
    setpoints: Vec<crate::vehicle::OffboardInput>,
    /// Known obstacles (none by default).
    route: Option<RoutePlanner>,
}

impl Rig {
    fn new(links: usize) -> Self {
        Self {
            server: GcsServer::new(links),
            now: Duration::ZERO,
            params: ParamStore::default(),
            nav: NavState {
                time_us: 10_000_000,
                pos_ned_m: Vector3::zeros(),
                vel_ned_mps: Vector3::zeros(),
                attitude: UnitQuaternion::identity(),
                rates_frd_radps: Vector3::zeros(),
            },
            local: LocalFrame::new(HOME),
            home: Home {
                geo: HOME,
                ned: Vector3::zeros(),
            },
            mode: FlightMode::Hold,
            armed: false,
            answer: Box::new(|_| CommandOutcome::Accepted),
            commands: Vec::new(),
            installed: Vec::new(),
            setpoints: Vec::new(),
            home_set: true,
            orbit: None,
            estimator: None,
            battery: None,
            sensors: link::hil::SensorFrame {
                time_us: 1_000_000,
                accel_frd_mps2: Vector3::new(0.0, 0.0, -9.80665),
                gyro_frd_radps: Vector3::new(0.001, 0.0, 0.0),
                mag_frd_gauss: None,
                baro: None,
            },
            route: None,
        }
    }

    fn view(&self) -> VehicleView<'_> {
        VehicleView {
            time_us: Some(self.nav.time_us),
            nav: Some(&self.nav),
            local: Some(&self.local),
            home: self.home_set.then_some(&self.home),
            mode: self.mode,
            armed: self.armed,
            landed_state: LandedState::OnGround,
            mission: (
                0,
                self.server.plan().mission.len() as u16,
                MissionProgress::NotStarted,
            ),
            cross_track: None,
            gps: None,
            throttle: 0.0,
            health: SensorHealth {
                gyro: true,
                accel: true,
                mag: true,
                baro: true,
                gps: true,
                attitude: true,
            },
            ready_to_arm: true,
            terminated: false,
            params: &self.params,
            sensors: Some(&self.sensors),
            mag_gauss: Some(Vector3::new(0.2, 0.0, 0.4)),
            baro: None,
            setpoint: None,
            orbit: self.orbit,
            estimator: self.estimator,
            battery: self.battery,
            flight_time_left_s: None,
            route: self.route.as_ref(),
            motors: [0.25, 0.5, 0.75, 1.0],
            vibration: Some(crate::vibration::VibrationMeter {
                level_mps2: Vector3::new(0.1, 0.2, 0.3),
                clipped: [0, 0, 7],
                ..Default::default()
            }),
            wind: Some((
                nalgebra::Vector2::new(3.0, -4.0),
                nalgebra::Vector2::new(0.3, 0.4),
            )),
        }
    }

    /// `msg` from `c` on `link`, through the wire; the actions applied as the node does.
    fn send(&mut self, link: LinkId, c: Client, msg: &MavMessage) {
        let mut bytes = Vec::new();
        let h = MavHeader {
            system_id: c.sys.into(),
            component_id: c.comp,
            sequence: 0,
        };
        encode(c.version, h, msg, &mut bytes);
        self.deliver(link, &bytes);
    }

    fn deliver(&mut self, link: LinkId, bytes: &[u8]) {
        let mut actions = Vec::new();
        let mut d = Decoder::new();
        let now = self.now;
        // The view borrows the rig; the server is moved out meanwhile.
        let mut server = std::mem::replace(&mut self.server, GcsServer::new(0));
        d.decode(bytes, |f| {
            actions.extend(server.handle(link, &f, now, &self.view()))
        });
        self.server = server;
        for a in actions {
            match a {
                Action::Command(p) => {
                    let outcome = (self.answer)(&p.command);
                    if let (VehicleCommand::SetMode(m), CommandOutcome::Accepted) =
                        (p.command, &outcome)
                    {
                        self.mode = m;
                    }
                    self.commands.push(p.command);
                    let mut server = std::mem::replace(&mut self.server, GcsServer::new(0));
                    server.command_done(p, outcome, &self.view());
                    self.server = server;
                }
                Action::SetParam(p) => {
                    let r = self.params.set(&p.name, p.value);
                    let mut server = std::mem::replace(&mut self.server, GcsServer::new(0));
                    server.param_done(p, r, &self.view());
                    self.server = server;
                }
                Action::PlanChanged(kind) => self.installed.push(kind),
                Action::Offboard(input) => self.setpoints.push(input),
                Action::OffboardAttitude(_) | Action::Manual(_) | Action::FollowTarget(..) => {}
            }
        }
    }

    /// The fake clock moves on; the server's periodic work runs.
    fn advance(&mut self, dt: Duration) {
        self.now += dt;
        let mut server = std::mem::replace(&mut self.server, GcsServer::new(0));
        server.tick(self.now, 0, &self.view());
        self.server = server;
    }

    /// What the server queued since the last call (raw payloads as (id, bytes)).
    fn out(&mut self) -> Vec<(Dest, Sent)> {
        self.server
            .drain_output()
            .map(|(d, o)| match o {
                Outgoing::Message(m) => (d, Ok(m)),
                Outgoing::Raw(id, p) => (d, Err((id, p))),
            })
            .collect()
    }

    fn messages(&mut self) -> Vec<MavMessage> {
        self.out().into_iter().filter_map(|(_, m)| m.ok()).collect()
    }

    /// The STATUSTEXTs, chunks of one text (same non-zero id) put back together.
    fn texts(msgs: &[MavMessage]) -> Vec<String> {
        let mut out: Vec<(u16, String)> = Vec::new();
        for m in msgs {
            if let MavMessage::STATUSTEXT(t) = m {
                let part = t.text.to_str().unwrap_or("");
                match out.last_mut() {
                    Some((id, text)) if t.id != 0 && *id == t.id => text.push_str(part),
                    _ => out.push((t.id, part.to_string())),
                }
            }
        }
        out.into_iter().map(|(_, t)| t).collect()
    }
}

fn requests(msgs: &[MavMessage]) -> Vec<u16> {
    msgs.iter()
        .filter_map(|m| match m {
            MavMessage::MISSION_REQUEST_INT(r) => Some(r.seq),
            _ => None,
        })
        .collect()
}

fn acks(msgs: &[MavMessage]) -> Vec<MavMissionResult> {
    msgs.iter()
        .filter_map(|m| match m {
            MavMessage::MISSION_ACK(a) => Some(a.mavtype),
            _ => None,
        })
        .collect()
}

fn count(n: u16, kind: MavMissionType) -> MavMessage {
    MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
        count: n,
        target_system: 1,
        target_component: 1,
        mission_type: kind,
        opaque_id: 0,
    })
}

/// A relative-altitude waypoint `n` metres north of home, as MAVSDK sends it.
fn waypoint(seq: u16, n: f64) -> MavMessage {
    let g = LocalFrame::new(HOME).to_geodetic(&Vector3::new(n, 0.0, 0.0));
    MavMessage::MISSION_ITEM_INT(MISSION_ITEM_INT_DATA {
        param1: 0.0,
        param2: 1.0,
        param3: 0.0,
        param4: f32::NAN,
        x: (g.lat_deg * 1e7).round() as i32,
        y: (g.lon_deg * 1e7).round() as i32,
        z: 10.0,
        seq,
        command: MavCmd::MAV_CMD_NAV_WAYPOINT,
        target_system: 1,
        target_component: 1,
        frame: MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
        current: 0,
        autocontinue: 1,
        mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
    })
}

/// A circular exclusion zone of 5 m around a point `n` metres north of home.
fn fence_circle(seq: u16, n: f64) -> MavMessage {
    let g = LocalFrame::new(HOME).to_geodetic(&Vector3::new(n, 0.0, 0.0));
    MavMessage::MISSION_ITEM_INT(MISSION_ITEM_INT_DATA {
        param1: 5.0,
        x: (g.lat_deg * 1e7).round() as i32,
        y: (g.lon_deg * 1e7).round() as i32,
        seq,
        command: MavCmd::MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION,
        target_system: 1,
        target_component: 1,
        frame: MavFrame::MAV_FRAME_GLOBAL_INT,
        autocontinue: 1,
        mission_type: MavMissionType::MAV_MISSION_TYPE_FENCE,
        ..MISSION_ITEM_INT_DATA::default()
    })
}

fn upload(rig: &mut Rig, link: LinkId, c: Client, norths: &[f64]) -> Vec<MavMessage> {
    rig.send(
        link,
        c,
        &count(
            norths.len() as u16,
            MavMissionType::MAV_MISSION_TYPE_MISSION,
        ),
    );
    for (i, n) in norths.iter().enumerate() {
        rig.send(link, c, &waypoint(i as u16, *n));
    }
    rig.messages()
}

#[test]
fn an_upload_requests_every_item_in_order_acks_once_and_installs_the_plan() {
    let mut r = Rig::new(1);
    r.send(
        0,
        MAVSDK,
        &count(3, MavMissionType::MAV_MISSION_TYPE_MISSION),
    );
    let m = r.messages();
    assert_eq!(requests(&m), [0]);
    match &m[0] {
        MavMessage::MISSION_REQUEST_INT(q) => {
            assert_eq!(
                (q.target_system, q.target_component),
                (245, 190),
                "to the uploader"
            );
        }
        other => panic!("{other:?}"),
    }
    r.send(0, MAVSDK, &waypoint(0, 10.0));
    r.send(0, MAVSDK, &waypoint(1, 20.0));
    assert_eq!(requests(&r.messages()), [1, 2]);
    assert!(
        r.installed.is_empty(),
        "nothing replaced before the last item"
    );
    r.send(0, MAVSDK, &waypoint(2, 30.0));
    let m = r.messages();
    assert_eq!(acks(&m), [MavMissionResult::MAV_MISSION_ACCEPTED]);
    assert_eq!(r.installed, [MissionType::Mission]);
    assert_eq!(r.server.plan().mission.len(), 3);
    assert!(r.server.take_plan_dirty());
    assert_eq!(r.server.stats().uploads_accepted, 1);
}

#[test]
fn a_lost_item_is_requested_again_and_a_client_that_goes_quiet_keeps_the_previous_plan() {
    let mut r = Rig::new(1);
    upload(&mut r, 0, MAVSDK, &[5.0, 6.0]);
    r.installed.clear();
    r.send(
        0,
        MAVSDK,
        &count(3, MavMissionType::MAV_MISSION_TYPE_MISSION),
    );
    r.send(0, MAVSDK, &waypoint(0, 10.0));
    assert_eq!(requests(&r.messages()), [0, 1]);
    // Item 1 lost: after the item timeout (250 ms) it is requested again, and again.
    r.advance(Duration::from_millis(100));
    assert!(requests(&r.messages()).is_empty(), "not before the timeout");
    r.advance(Duration::from_millis(200));
    assert_eq!(requests(&r.messages()), [1]);
    r.advance(Duration::from_millis(260));
    assert_eq!(requests(&r.messages()), [1]);
    // The client never answers: the upload is cancelled, the old plan stays.
    let mut all = Vec::new();
    for _ in 0..20 {
        r.advance(Duration::from_millis(260));
        all.extend(r.messages());
    }
    assert_eq!(
        acks(&all),
        [MavMissionResult::MAV_MISSION_OPERATION_CANCELLED]
    );
    assert!(
        Rig::texts(&all).iter().any(|t| t.contains("timed out")),
        "{:?}",
        Rig::texts(&all)
    );
    assert!(r.installed.is_empty());
    assert_eq!(r.server.plan().mission.len(), 2, "previous plan kept");
    assert_eq!(r.server.stats().uploads_timed_out, 1);
}

#[test]
fn duplicates_and_items_ahead_of_a_lost_one_get_the_missing_item_requested() {
    let mut r = Rig::new(1);
    r.send(
        0,
        MAVSDK,
        &count(3, MavMissionType::MAV_MISSION_TYPE_MISSION),
    );
    r.send(0, MAVSDK, &waypoint(0, 10.0));
    r.messages();
    r.send(0, MAVSDK, &waypoint(0, 10.0));
    assert_eq!(
        requests(&r.messages()),
        [1],
        "a duplicate: ask for the next one"
    );
    r.send(0, MAVSDK, &waypoint(2, 30.0));
    assert_eq!(
        requests(&r.messages()),
        [1],
        "ahead of the lost one: ask for it"
    );
    r.send(0, MAVSDK, &waypoint(1, 20.0));
    r.send(0, MAVSDK, &waypoint(2, 30.0));
    assert_eq!(
        acks(&r.messages()),
        [MavMissionResult::MAV_MISSION_ACCEPTED]
    );
    // Our ACK was lost and the client sends its last item again: the same ACK again.
    r.send(0, MAVSDK, &waypoint(2, 30.0));
    assert_eq!(
        acks(&r.messages()),
        [MavMissionResult::MAV_MISSION_ACCEPTED]
    );
    assert_eq!(r.installed, [MissionType::Mission], "installed once");
}

/// Issue 18: through a lossy link, a rejecting MISSION_ACK that was lost left the client
/// re-sending the refused item to silence until it gave up (> 60 s).
#[test]
fn a_refused_item_sent_again_after_a_lost_ack_gets_the_same_refusal_again() {
    let mut r = Rig::new(1);
    upload(&mut r, 0, MAVSDK, &[5.0, 6.0]);
    r.installed.clear();
    r.send(
        0,
        MAVSDK,
        &count(3, MavMissionType::MAV_MISSION_TYPE_MISSION),
    );
    r.send(0, MAVSDK, &waypoint(0, 10.0));
    r.messages();
    let bad = |seq| match waypoint(seq, 20.0) {
        MavMessage::MISSION_ITEM_INT(mut w) => {
            w.param1 = -5.0; // a negative hold time
            MavMessage::MISSION_ITEM_INT(w)
        }
        _ => unreachable!(),
    };
    r.send(0, MAVSDK, &bad(1));
    let refusal = [MavMissionResult::MAV_MISSION_INVALID_PARAM1];
    let m = r.messages();
    assert_eq!(acks(&m), refusal);
    assert!(requests(&m).is_empty());
    // That ACK is lost: the client sends item 1 again, and again.
    for _ in 0..3 {
        r.advance(Duration::from_millis(300));
        r.send(0, MAVSDK, &bad(1));
        let m = r.messages();
        assert_eq!(acks(&m), refusal, "{m:?}");
        assert!(requests(&m).is_empty(), "no new upload started: {m:?}");
    }
    // Another item, another client or another list is not answered for it.
    r.send(0, MAVSDK, &waypoint(0, 10.0));
    r.send(0, PYMAVLINK, &bad(1));
    assert!(acks(&r.messages()).is_empty());
    assert!(r.installed.is_empty());
    assert_eq!(r.server.plan().mission.len(), 2, "previous plan kept");
    // A new upload starts afresh.
    upload(&mut r, 0, MAVSDK, &[1.0]);
    assert_eq!(r.server.plan().mission.len(), 1);
}

#[test]
fn two_clients_on_two_links_upload_a_mission_and_a_fence_interleaved() {
    let mut r = Rig::new(2);
    let qgc = Client {
        sys: 255,
        comp: 190,
        version: MavlinkVersion::V2,
    };
    r.send(
        0,
        MAVSDK,
        &count(2, MavMissionType::MAV_MISSION_TYPE_MISSION),
    );
    r.send(1, qgc, &count(1, MavMissionType::MAV_MISSION_TYPE_FENCE));
    r.send(0, MAVSDK, &waypoint(0, 10.0));
    r.send(1, qgc, &fence_circle(0, 40.0));
    r.send(0, MAVSDK, &waypoint(1, 20.0));
    let out = r.out();
    let acked: Vec<(Dest, MavMissionType)> = out
        .iter()
        .filter_map(|(d, m)| match m {
            Ok(MavMessage::MISSION_ACK(a)) => {
                assert_eq!(a.mavtype, MavMissionResult::MAV_MISSION_ACCEPTED);
                Some((*d, a.mission_type))
            }
            _ => None,
        })
        .collect();
    assert_eq!(
        acked,
        [
            (Dest::Link(1), MavMissionType::MAV_MISSION_TYPE_FENCE),
            (Dest::Link(0), MavMissionType::MAV_MISSION_TYPE_MISSION),
        ]
    );
    assert_eq!(r.installed, [MissionType::Fence, MissionType::Mission]);
    assert_eq!(
        (r.server.plan().mission.len(), r.server.plan().fence.len()),
        (2, 1)
    );
}

#[test]
fn a_second_client_on_a_link_with_an_upload_under_way_is_denied() {
    let mut r = Rig::new(1);
    r.send(
        0,
        MAVSDK,
        &count(2, MavMissionType::MAV_MISSION_TYPE_MISSION),
    );
    r.messages();
    r.send(
        0,
        PYMAVLINK,
        &count(1, MavMissionType::MAV_MISSION_TYPE_MISSION),
    );
    let m = r.messages();
    assert_eq!(acks(&m), [MavMissionResult::MAV_MISSION_DENIED]);
    assert!(
        Rig::texts(&m)[0].contains("another upload"),
        "{:?}",
        Rig::texts(&m)
    );
    // The first upload goes on.
    r.send(0, MAVSDK, &waypoint(0, 10.0));
    r.send(0, MAVSDK, &waypoint(1, 20.0));
    assert_eq!(
        acks(&r.messages()),
        [MavMissionResult::MAV_MISSION_ACCEPTED]
    );
}

#[test]
fn a_mavlink1_client_uploads_float_items_without_a_mission_type() {
    // pymavlink starts in MAVLink 1: no extension fields, so no mission_type (= mission).
    let mut r = Rig::new(1);
    r.send(
        0,
        PYMAVLINK,
        &count(1, MavMissionType::MAV_MISSION_TYPE_MISSION),
    );
    assert_eq!(requests(&r.messages()), [0]);
    let g = LocalFrame::new(HOME).to_geodetic(&Vector3::new(10.0, 0.0, 0.0));
    r.send(
        0,
        PYMAVLINK,
        &MavMessage::MISSION_ITEM(MISSION_ITEM_DATA {
            x: g.lat_deg as f32,
            y: g.lon_deg as f32,
            z: 10.0,
            seq: 0,
            command: MavCmd::MAV_CMD_NAV_WAYPOINT,
            target_system: 1,
            target_component: 0,
            frame: MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT,
            autocontinue: 1,
            ..MISSION_ITEM_DATA::default()
        }),
    );
    assert_eq!(
        acks(&r.messages()),
        [MavMissionResult::MAV_MISSION_ACCEPTED]
    );
    assert_eq!(r.installed, [MissionType::Mission]);
}

#[test]
fn a_download_answers_count_then_each_item_in_the_relative_altitude_int_frame() {
    let mut r = Rig::new(1);
    upload(&mut r, 0, MAVSDK, &[10.0, 20.0]);
    r.send(
        0,
        MAVSDK,
        &MavMessage::MISSION_REQUEST_LIST(MISSION_REQUEST_LIST_DATA {
            target_system: 1,
            target_component: 1,
            mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
        }),
    );
    let m = r.messages();
    assert!(matches!(&m[..], [MavMessage::MISSION_COUNT(c)] if c.count == 2));
    for seq in [1, 0] {
        r.send(
            0,
            MAVSDK,
            &MavMessage::MISSION_REQUEST_INT(MISSION_REQUEST_INT_DATA {
                seq,
                target_system: 1,
                target_component: 1,
                mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
            }),
        );
        match &r.messages()[..] {
            [MavMessage::MISSION_ITEM_INT(it)] => {
                assert_eq!(it.seq, seq);
                assert_eq!(it.frame, MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT);
            }
            other => panic!("{other:?}"),
        }
    }
}

#[test]
fn clearing_the_mission_clears_it_on_the_vehicle_too() {
    let mut r = Rig::new(1);
    upload(&mut r, 0, MAVSDK, &[10.0]);
    r.installed.clear();
    r.send(
        0,
        MAVSDK,
        &MavMessage::MISSION_CLEAR_ALL(MISSION_CLEAR_ALL_DATA {
            target_system: 1,
            target_component: 1,
            mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
        }),
    );
    assert_eq!(
        acks(&r.messages()),
        [MavMissionResult::MAV_MISSION_ACCEPTED]
    );
    assert_eq!(r.installed, [MissionType::Mission]);
    assert!(r.server.plan().mission.is_empty());
}

/// (name, value, index, count) of each PARAM_VALUE, an INT32 one's value decoded from its bytes.
fn param_values(msgs: &[MavMessage]) -> Vec<(String, f32, u16, u16)> {
    msgs.iter()
        .filter_map(|m| match m {
            MavMessage::PARAM_VALUE(p) => Some((
                p.param_id.to_str().unwrap_or("").to_string(),
                match p.param_type {
                    MavParamType::MAV_PARAM_TYPE_INT32 => p.param_value.to_bits() as i32 as f32,
                    _ => p.param_value,
                },
                p.param_index,
                p.param_count,
            )),
            _ => None,
        })
        .collect()
}

fn param_set(name: &str, value: f32) -> MavMessage {
    MavMessage::PARAM_SET(PARAM_SET_DATA {
        param_value: value,
        target_system: 1,
        target_component: 1,
        param_id: name.into(),
        param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
    })
}

#[test]
fn the_parameter_list_has_stable_indices_and_reads_by_name_and_by_index() {
    let mut r = Rig::new(1);
    r.send(
        0,
        MAVSDK,
        &MavMessage::PARAM_REQUEST_LIST(PARAM_REQUEST_LIST_DATA {
            target_system: 1,
            target_component: 0,
        }),
    );
    let list = param_values(&r.messages());
    let n = r.params.len();
    assert_eq!(list.len(), n);
    for (i, (_, _, index, count)) in list.iter().enumerate() {
        assert_eq!((*index as usize, *count as usize), (i, n));
    }
    let (name, value, index, _) = list[3].clone();
    r.send(
        0,
        PYMAVLINK,
        &MavMessage::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA {
            param_index: -1,
            target_system: 1,
            target_component: 1,
            param_id: name.as_str().into(),
        }),
    );
    assert_eq!(
        param_values(&r.messages()),
        [(name.clone(), value, index, n as u16)]
    );
    r.send(
        0,
        PYMAVLINK,
        &MavMessage::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA {
            param_index: index as i16,
            target_system: 1,
            target_component: 1,
            param_id: "".into(),
        }),
    );
    assert_eq!(param_values(&r.messages())[0].0, name);
}

#[test]
fn a_parameter_set_is_answered_with_its_value_taken_or_refused() {
    let mut r = Rig::new(2);
    r.send(0, MAVSDK, &param_set("MPC_XY_CRUISE", 7.5));
    let out = r.out();
    let to_all: Vec<_> = out
        .iter()
        .filter(|(d, m)| *d == Dest::All && matches!(m, Ok(MavMessage::PARAM_VALUE(_))))
        .collect();
    assert_eq!(to_all.len(), 1, "every link hears of a change");
    assert_eq!(r.params.get("MPC_XY_CRUISE"), Some(7.5));
    assert!(r.server.take_params_dirty());
    // Out of range: refused with a reason, the old value answered on the asking link.
    r.send(1, PYMAVLINK, &param_set("MPC_XY_CRUISE", 500.0));
    let out = r.out();
    let msgs: Vec<MavMessage> = out.iter().filter_map(|(_, m)| m.clone().ok()).collect();
    assert!(
        Rig::texts(&msgs)[0].contains("out of range"),
        "{:?}",
        Rig::texts(&msgs)
    );
    let answered: Vec<_> = out
        .iter()
        .filter_map(|(d, m)| match m {
            Ok(MavMessage::PARAM_VALUE(p)) => Some((*d, p.param_value)),
            _ => None,
        })
        .collect();
    assert_eq!(answered, [(Dest::Link(1), 7.5)]);
    assert_eq!(r.params.get("MPC_XY_CRUISE"), Some(7.5));
    assert!(!r.server.take_params_dirty());
}

fn command_acks(msgs: &[MavMessage]) -> Vec<(MavCmd, MavResult)> {
    msgs.iter()
        .filter_map(|m| match m {
            MavMessage::COMMAND_ACK(a) => Some((a.command, a.result)),
            _ => None,
        })
        .collect()
}

#[test]
fn a_command_is_acked_with_the_vehicles_verdict_and_a_refusal_says_why() {
    let mut r = Rig::new(1);
    r.answer = Box::new(|c| match c {
        VehicleCommand::Arm { .. } => {
            CommandOutcome::Denied("Arming denied: estimator not ready".into())
        }
        _ => CommandOutcome::Accepted,
    });
    let arm = command_long(
        MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
        [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        (1, 1),
    );
    r.send(0, MAVSDK, &arm);
    let m = r.messages();
    assert_eq!(
        command_acks(&m),
        [(
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            MavResult::MAV_RESULT_DENIED
        )]
    );
    assert_eq!(Rig::texts(&m), ["Arming denied: estimator not ready"]);
    // MAVSDK resends without bumping `confirmation`: each gets its answer.
    r.send(0, MAVSDK, &arm);
    r.send(0, MAVSDK, &arm);
    assert_eq!(command_acks(&r.messages()).len(), 2);
    assert_eq!(r.commands, vec![VehicleCommand::Arm { force: false }; 3]);
    // Force-arming (21196) reaches the vehicle as such; a takeoff's NaN altitude is unset.
    r.send(
        0,
        MAVSDK,
        &command_long(
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            [1.0, 21196.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            (1, 1),
        ),
    );
    r.send(
        0,
        MAVSDK,
        &command_long(
            MavCmd::MAV_CMD_NAV_TAKEOFF,
            [0.0, 0.0, 0.0, f32::NAN, f32::NAN, f32::NAN, f32::NAN],
            (1, 0),
        ),
    );
    assert_eq!(
        &r.commands[3..],
        [
            VehicleCommand::Arm { force: true },
            VehicleCommand::Takeoff { alt_amsl_m: None }
        ]
    );
    assert_eq!(
        command_acks(&r.messages())[1],
        (MavCmd::MAV_CMD_NAV_TAKEOFF, MavResult::MAV_RESULT_ACCEPTED)
    );
}

/// Issue 18: a takeoff to 3.4e38 m, a reposition to latitude 214.7 deg (COMMAND_INT x =
/// i32::MAX) or 1e30, a home at an absurd altitude were all accepted. They are denied with
/// the field named, the vehicle never sees them; sane ones still pass.
#[test]
fn commands_with_values_out_of_range_are_denied_naming_the_field() {
    let mut r = Rig::new(1);
    let long = |cmd, p: [f32; 7]| command_long(cmd, p, (1, 1));
    let reposition_int = |x: i32, y: i32, z: f32| {
        MavMessage::COMMAND_INT(COMMAND_INT_DATA {
            param1: -1.0,
            param2: 0.0,
            param3: 0.0,
            param4: f32::NAN,
            x,
            y,
            z,
            command: MavCmd::MAV_CMD_DO_REPOSITION,
            target_system: 1,
            target_component: 1,
            frame: MavFrame::MAV_FRAME_GLOBAL_INT,
            current: 0,
            autocontinue: 0,
        })
    };
    let nan = f32::NAN;
    use MavCmd::*;
    let cases: Vec<(MavMessage, MavCmd, &str)> = vec![
        (
            long(MAV_CMD_NAV_TAKEOFF, [0.0, 0.0, 0.0, nan, nan, nan, 3.4e38]),
            MAV_CMD_NAV_TAKEOFF,
            "Takeoff denied: altitude (param7), m AMSL 3.4e38 is outside -500..=10000",
        ),
        (
            long(
                MAV_CMD_NAV_TAKEOFF,
                [0.0, 0.0, 0.0, nan, nan, nan, f32::INFINITY],
            ),
            MAV_CMD_NAV_TAKEOFF,
            "Takeoff denied: altitude (param7), m AMSL inf is outside",
        ),
        (
            reposition_int(i32::MAX, 85_455_940, 500.0),
            MAV_CMD_DO_REPOSITION,
            "Reposition denied: latitude (param5), deg 214.7483647 is outside -90..=90",
        ),
        (
            long(
                MAV_CMD_DO_REPOSITION,
                [-1.0, 0.0, 0.0, nan, 1e30, 8.5, 500.0],
            ),
            MAV_CMD_DO_REPOSITION,
            "Reposition denied: latitude (param5), deg 1e30 is outside",
        ),
        (
            long(MAV_CMD_DO_REPOSITION, [-1.0, 0.0, 0.0, nan, nan, nan, -1e9]),
            MAV_CMD_DO_REPOSITION,
            "Reposition denied: altitude (param7), m AMSL -1e9 is outside",
        ),
        (
            long(MAV_CMD_DO_REPOSITION, [-1.0, 0.0, 0.0, 90.0, nan, nan, nan]),
            MAV_CMD_DO_REPOSITION,
            "Reposition denied: yaw (param4), rad 90 is outside",
        ),
        (
            long(MAV_CMD_DO_REPOSITION, [-1.0, 0.0, 0.0, nan, 47.4, nan, nan]),
            MAV_CMD_DO_REPOSITION,
            "Reposition denied: latitude and longitude must be given together",
        ),
        (
            long(MAV_CMD_DO_SET_HOME, [0.0, 0.0, 0.0, 0.0, 47.4, 8.5, 1e30]),
            MAV_CMD_DO_SET_HOME,
            "Set home denied: altitude (param7), m AMSL 1e30 is outside",
        ),
        (
            long(MAV_CMD_DO_SET_HOME, [0.0, 0.0, 0.0, 0.0, 47.4, 8.5, nan]),
            MAV_CMD_DO_SET_HOME,
            "Set home denied: altitude (param7), m AMSL is missing",
        ),
        (
            long(
                MAV_CMD_DO_CHANGE_SPEED,
                [1.0, f32::INFINITY, -1.0, 0.0, 0.0, 0.0, 0.0],
            ),
            MAV_CMD_DO_CHANGE_SPEED,
            "Speed change denied: speed (param2) inf",
        ),
    ];
    for (msg, cmd, text) in cases {
        r.send(0, MAVSDK, &msg);
        let m = r.messages();
        assert_eq!(
            command_acks(&m),
            [(cmd, MavResult::MAV_RESULT_DENIED)],
            "{text}"
        );
        let texts = Rig::texts(&m);
        assert!(
            texts.len() == 1 && texts[0].starts_with(text),
            "{texts:?} should start with {text:?}"
        );
    }
    assert!(r.commands.is_empty(), "{:?}", r.commands);
    // In range they reach the vehicle.
    r.send(
        0,
        MAVSDK,
        &long(MAV_CMD_NAV_TAKEOFF, [0.0, 0.0, 0.0, nan, nan, nan, 498.0]),
    );
    r.send(0, MAVSDK, &reposition_int(473_977_420, 85_455_940, 500.0));
    r.send(
        0,
        MAVSDK,
        &long(MAV_CMD_DO_SET_HOME, [0.0, 0.0, 0.0, 0.0, 47.4, 8.5, 490.0]),
    );
    assert_eq!(r.commands.len(), 3, "{:?}", r.commands);
    assert_eq!(
        r.commands[0],
        VehicleCommand::Takeoff {
            alt_amsl_m: Some(498.0)
        }
    );
}

/// ... and the same values in mission items are refused at upload, the old plan kept.
#[test]
fn mission_items_with_values_out_of_range_are_refused_at_upload() {
    let mut r = Rig::new(1);
    upload(&mut r, 0, MAVSDK, &[5.0, 6.0]);
    r.installed.clear();
    let with = |seq, f: &dyn Fn(&mut MISSION_ITEM_INT_DATA)| match waypoint(seq, 10.0) {
        MavMessage::MISSION_ITEM_INT(mut w) => {
            f(&mut w);
            MavMessage::MISSION_ITEM_INT(w)
        }
        _ => unreachable!(),
    };
    let cases: Vec<(MavMessage, MavMissionResult, &str)> = vec![
        (
            with(0, &|w| {
                w.command = MavCmd::MAV_CMD_NAV_TAKEOFF;
                w.z = 3.4e38;
            }),
            MavMissionResult::MAV_MISSION_INVALID_PARAM7,
            "altitude",
        ),
        (
            with(0, &|w| w.x = i32::MAX),
            MavMissionResult::MAV_MISSION_INVALID_PARAM5_X,
            "latitude",
        ),
        (
            with(0, &|w| {
                w.command = MavCmd::MAV_CMD_DO_SET_HOME;
                w.param1 = 0.0;
                w.z = 1e30;
            }),
            MavMissionResult::MAV_MISSION_INVALID_PARAM7,
            "altitude",
        ),
    ];
    for (item, result, field) in cases {
        r.send(
            0,
            MAVSDK,
            &count(1, MavMissionType::MAV_MISSION_TYPE_MISSION),
        );
        r.send(0, MAVSDK, &item);
        let m = r.messages();
        assert_eq!(acks(&m), [result]);
        let texts = Rig::texts(&m);
        assert!(
            texts
                .iter()
                .any(|t| t.contains(field) && t.contains("previous plan kept")),
            "{texts:?}"
        );
    }
    assert!(r.installed.is_empty());
    assert_eq!(r.server.plan().mission.len(), 2, "previous plan kept");
}

/// PARAM_SET of a value that is an integer sent bytewise (1e-45 is the bit pattern of 1, -0.0
/// that of i32::MIN) was taken and saved; it is refused for every parameter, the value kept.
#[test]
fn a_parameter_set_to_negative_zero_or_a_subnormal_is_refused_and_not_saved() {
    let mut r = Rig::new(1);
    let before = (r.params.get("GF_MAX_HOR_DIST"), r.params.get("GF_ACTION"));
    for (name, value, why) in [
        ("GF_MAX_HOR_DIST", f32::from_bits(1), "subnormal"),
        ("GF_ACTION", -0.0, "negative zero"),
        ("MPC_XY_CRUISE", -0.0, "negative zero"),
    ] {
        r.send(0, MAVSDK, &param_set(name, value));
        let m = r.messages();
        let texts = Rig::texts(&m);
        assert!(
            texts.len() == 1 && texts[0].contains(name) && texts[0].contains(why),
            "{texts:?}"
        );
        let answered = param_values(&m);
        assert_eq!(answered.len(), 1);
        assert_eq!(
            f64::from(answered[0].1),
            r.params.get(name).unwrap(),
            "the value in force"
        );
    }
    assert_eq!(
        (r.params.get("GF_MAX_HOR_DIST"), r.params.get("GF_ACTION")),
        before
    );
    assert!(!r.server.take_params_dirty());
    assert!(r.params.saved().is_empty());
}

#[test]
fn commands_for_another_vehicle_are_ignored_and_unknown_ones_get_unsupported() {
    let mut r = Rig::new(1);
    r.send(
        0,
        MAVSDK,
        &command_long(MavCmd::MAV_CMD_NAV_LAND, [0.0; 7], (2, 1)),
    );
    assert!(r.out().is_empty());
    assert!(r.commands.is_empty());
    assert_eq!(r.server.stats().not_for_us, 1);
    // A command number the dialect does not know: the raw frame still gets its ACK.
    let mut payload = vec![0u8; 33];
    payload[28..30].copy_from_slice(&31_999u16.to_le_bytes());
    payload[30] = 1;
    payload[31] = 1;
    let mut bytes = Vec::new();
    let h = MavHeader {
        system_id: 245,
        component_id: 190,
        sequence: 0,
    };
    encode_raw_v2(h, COMMAND_LONG_DATA::ID, &payload, &mut bytes).unwrap();
    r.deliver(0, &bytes);
    match &r.out()[..] {
        [(Dest::Link(0), Err((id, p)))] => {
            assert_eq!(*id, COMMAND_ACK_DATA::ID);
            assert_eq!(u16::from_le_bytes([p[0], p[1]]), 31_999);
            assert_eq!(p[2], MavResult::MAV_RESULT_UNSUPPORTED as u8);
            assert_eq!((p[8], p[9]), (245, 190), "to the sender");
        }
        other => panic!("{other:?}"),
    }
    assert!(r.commands.is_empty());
}

#[test]
fn a_requested_message_follows_its_ack_and_a_message_interval_changes_the_stream() {
    let mut r = Rig::new(1);
    r.send(
        0,
        MAVSDK,
        &command_long(
            MavCmd::MAV_CMD_REQUEST_MESSAGE,
            [
                AUTOPILOT_VERSION_DATA::ID as f32,
                0.0,
                0.0,
                0.0,
                0.0,
                0.0,
                0.0,
            ],
            (1, 1),
        ),
    );
    let m = r.messages();
    assert!(matches!(
        &m[..],
        [MavMessage::COMMAND_ACK(a), MavMessage::AUTOPILOT_VERSION(_)]
            if a.result == MavResult::MAV_RESULT_ACCEPTED
    ));
    // ATTITUDE streams at 20 Hz by default; asked for 1 Hz, 2 s bring about 2.
    r.send(
        0,
        MAVSDK,
        &command_long(
            MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
            [ATTITUDE_DATA::ID as f32, 1e6, 0.0, 0.0, 0.0, 0.0, 0.0],
            (1, 1),
        ),
    );
    r.messages();
    let mut attitudes = 0;
    for _ in 0..400 {
        r.advance(Duration::from_millis(5));
        attitudes += r
            .messages()
            .iter()
            .filter(|m| matches!(m, MavMessage::ATTITUDE(_)))
            .count();
    }
    assert!((2..=3).contains(&attitudes), "{attitudes}");
}

#[test]
fn set_mode_has_no_ack_but_a_heartbeat_with_the_mode_in_force() {
    let mut r = Rig::new(1);
    r.send(
        0,
        MAVSDK,
        &MavMessage::SET_MODE(SET_MODE_DATA {
            custom_mode: FlightMode::Mission.custom_mode(),
            target_system: 1,
            base_mode: MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
        }),
    );
    let m = r.messages();
    assert!(command_acks(&m).is_empty());
    match &m[..] {
        [MavMessage::HEARTBEAT(h)] => {
            assert_eq!(h.custom_mode, FlightMode::Mission.custom_mode())
        }
        other => panic!("{other:?}"),
    }
    // A PX4 mode this vehicle cannot fly (AUTO.PRECLAND): refused with the reason, the
    // heartbeat unchanged.
    r.send(
        0,
        MAVSDK,
        &MavMessage::SET_MODE(SET_MODE_DATA {
            custom_mode: (9 << 24) | (4 << 16),
            target_system: 1,
            base_mode: MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
        }),
    );
    let m = r.messages();
    assert!(
        Rig::texts(&m)
            .first()
            .is_some_and(|t| t.contains("sub-mode 9")),
        "{m:?}"
    );
    assert!(m.iter().any(|x| matches!(x, MavMessage::HEARTBEAT(h) if h.custom_mode == FlightMode::Mission.custom_mode())));
}

#[test]
fn a_mission_leg_with_no_way_around_known_obstacles_is_refused_naming_the_item() {
    let mut r = Rig::new(1);
    // An exclusion zone of 5 m around a point 30 m north of home, as an uploaded fence gives.
    let mut route = RoutePlanner::new(None, 0.37, RouteParams::default());
    route.set_zones(vec![Prism {
        footprint: Footprint::Circle {
            center_ne_m: nalgebra::Vector2::new(30.0, 0.0),
            radius_m: 5.0,
        },
        top_down_m: f64::NEG_INFINITY,
        bottom_down_m: f64::INFINITY,
    }]);
    r.route = Some(route);
    // Across the zone: planned around it in flight, so accepted.
    let m = upload(&mut r, 0, MAVSDK, &[10.0, 60.0]);
    assert_eq!(acks(&m), [MavMissionResult::MAV_MISSION_ACCEPTED]);
    assert_eq!(r.server.plan().mission.len(), 2);
    // Item 2 inside it: refused with the item named, the previous mission kept.
    let m = upload(&mut r, 0, MAVSDK, &[10.0, 60.0, 30.0]);
    assert_eq!(acks(&m), [MavMissionResult::MAV_MISSION_ERROR]);
    let texts = Rig::texts(&m);
    assert!(
        texts
            .iter()
            .any(|t| t.contains("item 2") && t.contains("no way around")),
        "{texts:?}"
    );
    assert_eq!(r.server.plan().mission.len(), 2);
    // Without obstacles known the same mission is taken.
    r.route = None;
    let m = upload(&mut r, 0, MAVSDK, &[10.0, 60.0, 30.0]);
    assert_eq!(acks(&m), [MavMissionResult::MAV_MISSION_ACCEPTED]);
}

fn position_target(x: f32, frame: MavFrame, target: (u8, u8)) -> MavMessage {
    MavMessage::SET_POSITION_TARGET_LOCAL_NED(SET_POSITION_TARGET_LOCAL_NED_DATA {
        x,
        y: 0.0,
        z: -5.0,
        type_mask: PositionTargetTypemask::from_bits_truncate(0b0000_1101_1111_1000),
        target_system: target.0,
        target_component: target.1,
        coordinate_frame: frame,
        ..Default::default()
    })
}

#[test]
fn offboard_setpoints_reach_the_vehicle_and_a_stream_of_bad_ones_is_reported_every_5_s() {
    let mut r = Rig::new(1);
    r.send(
        0,
        MAVSDK,
        &position_target(3.0, MavFrame::MAV_FRAME_LOCAL_NED, (1, 1)),
    );
    assert_eq!(r.setpoints.len(), 1);
    assert_eq!(r.setpoints[0].position, Vector3::new(3.0, 0.0, -5.0));
    assert!(r.out().is_empty(), "a setpoint has no reply");
    // For another vehicle: not taken.
    r.send(
        0,
        MAVSDK,
        &position_target(3.0, MavFrame::MAV_FRAME_LOCAL_NED, (2, 1)),
    );
    assert_eq!(r.setpoints.len(), 1);
    // A frame the message does not take, 50 times in a second: one warning naming it.
    for _ in 0..50 {
        r.send(
            0,
            MAVSDK,
            &position_target(3.0, MavFrame::MAV_FRAME_GLOBAL_INT, (1, 1)),
        );
        r.now += Duration::from_millis(20);
    }
    let msgs = r.messages();
    let texts = Rig::texts(&msgs);
    assert_eq!(texts.len(), 1, "{texts:?}");
    assert!(texts[0].contains("MAV_FRAME_GLOBAL_INT"), "{}", texts[0]);
    assert_eq!(r.setpoints.len(), 1);
    assert_eq!(r.server.stats().setpoints_refused, 50);
    r.now += Duration::from_secs(5);
    r.send(
        0,
        MAVSDK,
        &position_target(f32::NAN, MavFrame::MAV_FRAME_BODY_OFFSET_NED, (1, 1)),
    );
    assert_eq!(r.setpoints.len(), 2, "NaN: that axis is not controlled");
    r.send(
        0,
        MAVSDK,
        &position_target(f32::INFINITY, MavFrame::MAV_FRAME_LOCAL_NED, (1, 1)),
    );
    let msgs = r.messages();
    assert_eq!(Rig::texts(&msgs).len(), 1, "5 s later: said again");
}

#[test]
fn home_asked_for_before_there_is_one_is_temporarily_rejected_without_a_statustext() {
    let mut r = Rig::new(1);
    r.home_set = false;
    let ask = command_long(
        MavCmd::MAV_CMD_REQUEST_MESSAGE,
        [HOME_POSITION_DATA::ID as f32, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        (1, 1),
    );
    r.send(0, MAVSDK, &ask);
    let m = r.messages();
    assert!(
        matches!(&m[..], [MavMessage::COMMAND_ACK(a)]
            if a.result == MavResult::MAV_RESULT_TEMPORARILY_REJECTED),
        "{m:?}"
    );
    r.home_set = true;
    r.send(0, MAVSDK, &ask);
    assert!(matches!(
        &r.messages()[..],
        [MavMessage::COMMAND_ACK(_), MavMessage::HOME_POSITION(_)]
    ));
}

#[test]
fn imu_and_odometry_streams_start_at_the_rate_a_client_asks_for() {
    let mut r = Rig::new(1);
    let interval = |id: u32, us: f32| {
        command_long(
            MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
            [id as f32, us, 0.0, 0.0, 0.0, 0.0, 0.0],
            (1, 1),
        )
    };
    // MAVSDK's set_rate_imu(200), set_rate_scaled_imu(10), set_rate_odometry(50).
    for (id, us) in [
        (HIGHRES_IMU_DATA::ID, 5_000.0),
        (SCALED_IMU_DATA::ID, 100_000.0),
        (ODOMETRY_DATA::ID, 20_000.0),
    ] {
        r.send(0, MAVSDK, &interval(id, us));
        assert_eq!(
            command_acks(&r.messages()),
            vec![(
                MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
                MavResult::MAV_RESULT_ACCEPTED
            )]
        );
    }
    let (mut hi, mut scaled, mut odo) = (0, 0, 0);
    for _ in 0..200 {
        r.advance(Duration::from_millis(5));
        for m in r.messages() {
            match m {
                MavMessage::HIGHRES_IMU(i) => {
                    hi += 1;
                    assert_eq!((i.zacc, i.xgyro, i.zmag), (-9.80665, 0.001, 0.4));
                }
                MavMessage::SCALED_IMU(i) => {
                    scaled += 1;
                    assert_eq!(
                        (i.zacc, i.xgyro, i.xmag),
                        (-1000, 1, 200),
                        "mg, mrad/s, mgauss"
                    );
                }
                MavMessage::ODOMETRY(o) => {
                    odo += 1;
                    assert_eq!(o.frame_id, MavFrame::MAV_FRAME_LOCAL_NED);
                }
                _ => {}
            }
        }
    }
    // One second of ticks every 5 ms.
    assert!((190..=201).contains(&hi), "HIGHRES_IMU at 200 Hz: {hi}");
    assert!((9..=11).contains(&scaled), "SCALED_IMU at 10 Hz: {scaled}");
    assert!((45..=51).contains(&odo), "ODOMETRY at 50 Hz: {odo}");
}

#[test]
fn orbit_execution_status_streams_while_orbiting_only() {
    let mut r = Rig::new(1);
    let statuses = |r: &mut Rig| {
        let mut n = Vec::new();
        for _ in 0..200 {
            r.advance(Duration::from_millis(5));
            n.extend(r.messages().into_iter().filter_map(|m| match m {
                MavMessage::ORBIT_EXECUTION_STATUS(s) => Some(s),
                _ => None,
            }));
        }
        n
    };
    assert!(statuses(&mut r).is_empty());
    r.orbit = Some((HOME, -12.5));
    let s = statuses(&mut r);
    assert!((2..=3).contains(&s.len()), "2 Hz: {}", s.len());
    assert_eq!(s[0].radius, -12.5);
    assert_eq!(
        (s[0].x, s[0].frame),
        (473_977_420, MavFrame::MAV_FRAME_GLOBAL)
    );
}

#[test]
fn whole_parameters_travel_as_px4_int32_bytewise_and_reals_as_real32() {
    let mut r = Rig::new(1);
    let read = |r: &mut Rig, name: &str| {
        r.send(
            0,
            MAVSDK,
            &MavMessage::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA {
                param_index: -1,
                target_system: 1,
                target_component: 1,
                param_id: name.into(),
            }),
        );
        match &r.messages()[..] {
            [MavMessage::PARAM_VALUE(p)] => (p.param_type, p.param_value),
            other => panic!("{other:?}"),
        }
    };
    assert_eq!(
        read(&mut r, "GF_ACTION"),
        (MavParamType::MAV_PARAM_TYPE_INT32, f32::from_bits(1)),
        "warn (1), its bytes"
    );
    assert_eq!(
        read(&mut r, "MPC_XY_CRUISE"),
        (MavParamType::MAV_PARAM_TYPE_REAL32, 5.0)
    );
    // MAVSDK's set_param_int("GF_ACTION", 3): INT32, the integer's bytes.
    let set = |r: &mut Rig, name: &str, value: f32, t: MavParamType| {
        r.send(
            0,
            MAVSDK,
            &MavMessage::PARAM_SET(PARAM_SET_DATA {
                param_value: value,
                target_system: 1,
                target_component: 1,
                param_id: name.into(),
                param_type: t,
            }),
        );
    };
    set(
        &mut r,
        "GF_ACTION",
        f32::from_bits(3),
        MavParamType::MAV_PARAM_TYPE_INT32,
    );
    assert_eq!(r.params.get("GF_ACTION"), Some(3.0));
    // A plain script's REAL32 2.0: taken as the number.
    set(
        &mut r,
        "GF_ACTION",
        2.0,
        MavParamType::MAV_PARAM_TYPE_REAL32,
    );
    assert_eq!(r.params.get("GF_ACTION"), Some(2.0));
    // An 8-bit type's bytes (pymavlink's mavparm for UINT8).
    set(
        &mut r,
        "GF_ACTION",
        f32::from_bits(5),
        MavParamType::MAV_PARAM_TYPE_UINT8,
    );
    assert_eq!(r.params.get("GF_ACTION"), Some(5.0));
}

#[test]
fn available_modes_lists_the_modes_this_vehicle_flies_one_by_one_or_all() {
    let mut r = Rig::new(1);
    let ask = |r: &mut Rig, index: f32| {
        r.send(
            0,
            MAVSDK,
            &command_long(
                MavCmd::MAV_CMD_REQUEST_MESSAGE,
                [
                    AVAILABLE_MODES_DATA::ID as f32,
                    index,
                    0.0,
                    0.0,
                    0.0,
                    0.0,
                    0.0,
                ],
                (1, 1),
            ),
        );
        r.messages()
    };
    // QGC asks for index 1, reads number_modes, then asks for each.
    let m = ask(&mut r, 1.0);
    let first = match &m[..] {
        [MavMessage::COMMAND_ACK(a), MavMessage::AVAILABLE_MODES(m)]
            if a.result == MavResult::MAV_RESULT_ACCEPTED =>
        {
            m.clone()
        }
        other => panic!("{other:?}"),
    };
    assert_eq!(first.mode_index, 1);
    let all: Vec<AVAILABLE_MODES_DATA> = ask(&mut r, 0.0)
        .into_iter()
        .filter_map(|m| match m {
            MavMessage::AVAILABLE_MODES(m) => Some(m),
            _ => None,
        })
        .collect();
    assert_eq!(all.len(), usize::from(first.number_modes));
    for m in &all {
        // Every selectable one is a mode SET_MODE takes; Orbit is entered with DO_ORBIT.
        if m.properties
            .contains(MavModeProperty::MAV_MODE_PROPERTY_NOT_USER_SELECTABLE)
        {
            assert_eq!(m.mode_name.to_str().unwrap(), "Orbit");
            continue;
        }
        let mode = FlightMode::from_custom_mode(m.custom_mode).expect("a mode it flies");
        assert_eq!(m.mode_name.to_str().unwrap(), mode.name());
    }
    assert!(all
        .iter()
        .any(|m| m.custom_mode == FlightMode::Mission.custom_mode()
            && m.standard_mode == MavStandardMode::MAV_STANDARD_MODE_MISSION));
    let past = ask(&mut r, f32::from(first.number_modes) + 1.0);
    assert_eq!(
        command_acks(&past),
        vec![(
            MavCmd::MAV_CMD_REQUEST_MESSAGE,
            MavResult::MAV_RESULT_DENIED
        )]
    );
}

#[test]
fn estimator_status_reports_ratios_accuracy_and_which_solutions_are_valid() {
    let mut r = Rig::new(1);
    let ask = |r: &mut Rig| {
        r.send(
            0,
            MAVSDK,
            &command_long(
                MavCmd::MAV_CMD_REQUEST_MESSAGE,
                [
                    ESTIMATOR_STATUS_DATA::ID as f32,
                    0.0,
                    0.0,
                    0.0,
                    0.0,
                    0.0,
                    0.0,
                ],
                (1, 1),
            ),
        );
        r.messages()
    };
    // On truth there is no estimator: nothing to send.
    assert_eq!(
        command_acks(&ask(&mut r)),
        vec![(
            MavCmd::MAV_CMD_REQUEST_MESSAGE,
            MavResult::MAV_RESULT_UNSUPPORTED
        )]
    );
    r.estimator = Some(EstimatorView {
        vel_ratio: 0.1,
        pos_horiz_ratio: 0.25,
        pos_vert_ratio: 0.5,
        mag_ratio: 0.05,
        pos_horiz_sigma_m: 0.4,
        pos_vert_sigma_m: 0.3,
        valid: true,
        aligned: true,
        gps: false,
        baro: true,
    });
    let m = ask(&mut r);
    let Some(MavMessage::ESTIMATOR_STATUS(s)) = m.get(1) else {
        panic!("{m:?}")
    };
    assert_eq!((s.pos_horiz_ratio, s.pos_horiz_accuracy), (0.25, 0.4));
    assert!(s.flags.contains(EstimatorStatusFlags::ESTIMATOR_ATTITUDE));
    assert!(s
        .flags
        .contains(EstimatorStatusFlags::ESTIMATOR_POS_VERT_ABS));
    assert!(
        !s.flags
            .contains(EstimatorStatusFlags::ESTIMATOR_POS_HORIZ_ABS),
        "no GPS: no absolute horizontal position"
    );
    // Dead reckoning timed out: the attitude and the height hold, the horizontal does not.
    r.estimator = r.estimator.map(|e| EstimatorView { valid: false, ..e });
    let m = ask(&mut r);
    let Some(MavMessage::ESTIMATOR_STATUS(s)) = m.get(1) else {
        panic!("{m:?}")
    };
    assert!(s.flags.contains(EstimatorStatusFlags::ESTIMATOR_ATTITUDE));
    assert!(s
        .flags
        .contains(EstimatorStatusFlags::ESTIMATOR_POS_VERT_ABS));
    assert!(!s
        .flags
        .contains(EstimatorStatusFlags::ESTIMATOR_POS_HORIZ_REL));
}

/// PX4's MissionFeasibilityChecker: the first item that leaves the geofence (distance and
/// height from home, the uploaded zones) or breaks MIS_DIST_1WP / MIS_DIST_WPS is named.
#[test]
fn infeasible_missions_are_refused_naming_the_item_and_the_limit() {
    let mut r = Rig::new(1);
    let local = r.local;
    let wp = |n: f64, e: f64, alt: f64| {
        let g = local.to_geodetic(&Vector3::new(n, e, 0.0));
        MissionItem::NavWaypoint {
            position: missions::item::MissionPosition::relative_home(g.lat_deg, g.lon_deg, alt),
            hold_s: 0.0,
            acceptance_radius_m: Some(1.0),
            pass_radius_m: 0.0,
            yaw_deg: None,
        }
    };
    let check = |r: &Rig, items: Vec<MissionItem>, fence: &[missions::item::FenceItem]| {
        check_plan(&r.view(), fence, &PlanList::Mission(items))
            .err()
            .map(|e| e.to_string())
    };
    let square = || vec![wp(20.0, 0.0, 5.0), wp(20.0, 20.0, 30.0), wp(0.0, 20.0, 5.0)];
    assert_eq!(check(&r, square(), &[]), None);
    for (name, value) in [("GF_MAX_HOR_DIST", 25.0), ("GF_MAX_VER_DIST", 10.0)] {
        r.params.set(name, value).unwrap();
    }
    let e = check(&r, square(), &[]).expect("refused");
    assert!(
        e.contains("item 1") && e.contains("28 m from home (GF_MAX_HOR_DIST 25 m)"),
        "{e}"
    );
    r.params.set("GF_MAX_HOR_DIST", 50.0).unwrap();
    let e = check(&r, square(), &[]).expect("refused");
    assert!(
        e.contains("item 1") && e.contains("GF_MAX_VER_DIST 10 m"),
        "{e}"
    );
    // A fence whose action is none is not enforced, so not checked either.
    r.params.set("GF_ACTION", 0.0).unwrap();
    assert_eq!(check(&r, square(), &[]), None);
    r.params.set("GF_ACTION", 1.0).unwrap();
    r.params.set("GF_MAX_VER_DIST", 0.0).unwrap();
    // The uploaded fence: an inclusion circle of 15 m around home.
    let circle = missions::item::FenceItem::Circle {
        zone: missions::item::FenceZone::Inclusion { group: 0 },
        radius_m: 15.0,
        center: missions::item::LatLon {
            lat_deg: local.home.lat_deg,
            lon_deg: local.home.lon_deg,
        },
    };
    let e = check(&r, square(), std::slice::from_ref(&circle)).expect("refused");
    assert!(
        e.contains("item 0") && e.contains("outside the geofence"),
        "{e}"
    );
    // Distances: the first waypoint from home, then between waypoints.
    r.params.set("MIS_DIST_1WP", 10.0).unwrap();
    let e = check(&r, square(), &[]).expect("refused");
    assert!(
        e.contains("item 0") && e.contains("20 m from home (MIS_DIST_1WP 10 m)"),
        "{e}"
    );
    r.params.set("MIS_DIST_1WP", 0.0).unwrap();
    r.params.set("MIS_DIST_WPS", 15.0).unwrap();
    let e = check(&r, square(), &[]).expect("refused");
    assert!(
        e.contains("item 1") && e.contains("20 m from item 0 (MIS_DIST_WPS 15 m)"),
        "{e}"
    );
}

/// One peer asking for every stream at 10 kHz (one spoofed datagram each) gets at most
/// STREAM_BYTES_PER_S of them; the streams slow down rather than stop, and another peer's
/// default streams are untouched.
#[test]
fn a_peer_asking_for_everything_at_10_khz_gets_no_more_than_its_stream_budget() {
    let mut r = Rig::new(2);
    let every: Vec<u32> = telemetry::DEFAULT_STREAMS
        .iter()
        .map(|(id, _)| *id)
        .chain([
            HIGHRES_IMU_DATA::ID,
            ODOMETRY_DATA::ID,
            SCALED_IMU_DATA::ID,
            ESTIMATOR_STATUS_DATA::ID,
            POSITION_TARGET_LOCAL_NED_DATA::ID,
        ])
        .collect();
    for id in every {
        r.send(
            0,
            PYMAVLINK,
            &command_long(
                MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
                [id as f32, 100.0, 0.0, 0.0, 0.0, 0.0, 0.0],
                (1, 1),
            ),
        );
    }
    r.out();
    let (mut bytes, mut imu) = ([0.0f64; 2], 0);
    let mut other_attitude = 0;
    let mut per_id = std::collections::BTreeMap::<u32, u32>::new();
    for _ in 0..400 {
        r.advance(Duration::from_millis(5));
        for (d, m) in r.out() {
            let Ok(m) = m else { continue };
            let Dest::Link(l) = d else { continue };
            bytes[l] += frame_bytes(&m);
            if l == 0 {
                *per_id.entry(m.message_id()).or_default() += 1;
            }
            match (l, &m) {
                (0, MavMessage::HIGHRES_IMU(_)) => imu += 1,
                (1, MavMessage::ATTITUDE(_)) => other_attitude += 1,
                _ => {}
            }
        }
    }
    // Two seconds: at most the budget's rate and its burst.
    let cap = 2.0 * STREAM_BYTES_PER_S + STREAM_BURST_BYTES;
    assert!(
        bytes[0] <= cap,
        "{} bytes in 2 s to the greedy peer",
        bytes[0]
    );
    assert!(
        bytes[0] > 0.8 * 2.0 * STREAM_BYTES_PER_S,
        "{} bytes",
        bytes[0]
    );
    assert!(imu >= 100, "slowed, not stopped: {imu} HIGHRES_IMU");
    assert!(r.server.stats().streams_rate_limited > 100);
    // Each stream slowed alike: none starves behind the others.
    for id in [
        ATTITUDE_DATA::ID,
        SYS_STATUS_DATA::ID,
        VFR_HUD_DATA::ID,
        SYSTEM_TIME_DATA::ID,
        ODOMETRY_DATA::ID,
        HIGHRES_IMU_DATA::ID,
    ] {
        let n = per_id.get(&id).copied().unwrap_or(0);
        assert!(n >= 100, "message {id}: {n} in 2 s ({per_id:?})");
    }
    // The other peer's default ATTITUDE (50 Hz at PX4's rate here, or the stream default).
    let default_hz = 1000.0
        / telemetry::default_interval(ATTITUDE_DATA::ID)
            .unwrap()
            .as_millis() as f64;
    assert!(
        (f64::from(other_attitude) - 2.0 * default_hz).abs() <= 2.0,
        "{other_attitude} ATTITUDE at {default_hz} Hz"
    );
}
