//! The vehicle side of MAVLink for ground stations (QGroundControl, MAVSDK, pymavlink,
//! MAVProxy): identity and telemetry streams, commands with COMMAND_ACK, PX4 flight modes,
//! parameters, and the mission microservice for mission, fence and rally plans.
//!
//! [`GcsServer`] is a pure protocol machine: it is handed decoded frames with the link they
//! came from, the wall-clock time and a read-only [`VehicleView`], and it answers with the
//! messages to send where and the [`Action`]s the vehicle should take (a command, a parameter
//! change, a new plan). The node applies each action to the core and hands the outcome back
//! ([`GcsServer::command_done`], [`GcsServer::param_done`]) for the reply: a COMMAND_ACK
//! carries the vehicle's real verdict. The sockets live in [`io`]; rates and protocol timeouts
//! are on the wall clock because ground stations are. See `docs/GCS-CONTRACT.md` in the shared
//! docs for what each client needs.

// Legacy messages (SET_MODE, MISSION_ITEM, MISSION_REQUEST, PING ...) are served on purpose:
// pymavlink scripts, MAVProxy and QGC still send them.
#![allow(deprecated)]

pub mod ftp;
pub mod io;
pub mod link_fault;
pub mod logs;
pub mod metadata;
pub mod mission;
pub mod offboard;
pub mod telemetry;

use std::collections::HashMap;
use std::time::Duration;

use link::codec::Frame;
use link::common::*;
use link::geo::e7_to_deg;
use link::geo::{Geodetic, LocalFrame};
use link::hil::GpsFix;
use link::mavlink::{MavlinkVersion, MessageData};
use link::MavMessage;
use missions::error::{ItemError, ItemErrorKind, ALT_AMSL_RANGE_M, LAT_RANGE_DEG, LON_RANGE_DEG};
use missions::item::{MissionItem, MissionType, Plan, PlanList};
use nalgebra::Vector3;

use crate::commander::FORCE_MAGIC;
use crate::events::LogEvent;
use crate::navigation::mission::executor::{mission_ned, mission_polyline};
use crate::navigation::mission::CrossTrack;
use crate::navigation::planning::route::RoutePlanner;
use crate::params::ParamStore;
use crate::types::NavState;
use crate::vehicle::{
    CommandOutcome, FlightMode, Home, LandedState, MissionProgress, OffboardAttitude,
    OffboardInput, Severity, VehicleCommand, VehicleEvent,
};
pub use io::{parse_link, LinkSpec, DEFAULT_GCS_LINKS};
use link::param::ParamError;
use mission::MissionService;

/// The vehicle's MAVLink system id unless told otherwise (`GcsServer::with_system_id`; `sitl
/// --instances N` gives instance i the id 1 + i, as PX4's `-i`).
pub const SYSTEM_ID: u8 = 1;
pub const COMPONENT_ID: u8 = 1;

/// Index of a link in the order they were configured.
pub type LinkId = usize;

/// A message to send (queued briefly, a few per step: size is not a concern).
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone)]
pub enum Outgoing {
    Message(MavMessage),
    /// A raw payload for a message the dialect cannot represent (COMMAND_ACK of an unknown
    /// command): message id and payload bytes.
    Raw(u32, Vec<u8>),
}

/// Where a message goes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Dest {
    All,
    Link(LinkId),
}

/// Which sensors the estimator finds healthy (all of them, flying on truth with a state).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SensorHealth {
    /// In use and not found faulty (the estimator's sensor checks).
    pub gyro: bool,
    pub accel: bool,
    pub mag: bool,
    pub baro: bool,
    pub gps: bool,
    /// The attitude and position estimate is valid.
    pub attitude: bool,
}

/// What the server reads of the vehicle: a snapshot the node takes from the core between
/// frames (copies and borrows, cheap to build).
#[derive(Debug, Clone, Copy)]
pub struct VehicleView<'a> {
    /// Simulation time of the latest step, us.
    pub time_us: Option<u64>,
    pub nav: Option<&'a NavState>,
    pub local: Option<&'a LocalFrame>,
    pub home: Option<&'a Home>,
    pub mode: FlightMode,
    pub armed: bool,
    pub landed_state: LandedState,
    /// Current item, item count and state (MISSION_CURRENT).
    pub mission: (u16, u16, MissionProgress),
    pub cross_track: Option<&'a CrossTrack>,
    pub gps: Option<&'a GpsFix>,
    /// Collective thrust, fraction of the rotors' maximum.
    pub throttle: f64,
    pub health: SensorHealth,
    pub ready_to_arm: bool,
    /// The failure detector terminated the flight (HEARTBEAT: MAV_STATE_FLIGHT_TERMINATION).
    pub terminated: bool,
    pub params: &'a ParamStore,
    /// The known obstacles an uploaded mission is checked against (`None`: none known).
    pub route: Option<&'a RoutePlanner>,
    /// The latest IMU frame, and the latest magnetometer and barometer readings.
    pub sensors: Option<&'a link::hil::SensorFrame>,
    pub mag_gauss: Option<Vector3<f64>>,
    pub baro: Option<link::hil::BaroSample>,
    /// The position setpoint flown at the last step.
    pub setpoint: Option<&'a crate::types::PositionSetpoint>,
    /// Orbiting: the circle's centre and signed radius (m, positive clockwise).
    pub orbit: Option<(Geodetic, f64)>,
    /// The ES-EKF's state for ESTIMATOR_STATUS (`None`: flying on truth).
    pub estimator: Option<EstimatorView>,
    /// The battery's reading and the warning level reached (`None`: the simulator sends no
    /// battery).
    pub battery: Option<(
        link::battery::BatteryReading,
        crate::commander::BatteryLevel,
    )>,
    /// The flight time left on the battery, s (None: no reading, or its capacity or current
    /// unknown).
    pub flight_time_left_s: Option<f64>,
    /// The motors' commands, 0..1 in wire order (ACTUATOR_OUTPUT_STATUS).
    pub motors: [f64; 4],
    /// The accelerometer's vibration and clipping (VIBRATION).
    pub vibration: Option<crate::vibration::VibrationMeter>,
    /// The ES-EKF's horizontal wind (north, east) and its sigmas, m/s (WIND_COV).
    pub wind: Option<(nalgebra::Vector2<f64>, nalgebra::Vector2<f64>)>,
}

/// What ESTIMATOR_STATUS reports: the latest test ratios (innovation^2 / (gate^2 variance),
/// above 1 rejected), the position sigmas, and which solutions are valid.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct EstimatorView {
    pub vel_ratio: f64,
    pub pos_horiz_ratio: f64,
    pub pos_vert_ratio: f64,
    pub mag_ratio: f64,
    pub pos_horiz_sigma_m: f64,
    pub pos_vert_sigma_m: f64,
    /// The filter's solution is valid (attitude, velocity, relative position).
    pub valid: bool,
    /// Aligned: the attitude (and the barometric height) hold even when the position does
    /// not (dead reckoning timed out).
    pub aligned: bool,
    /// GPS aids it (absolute horizontal position), the barometer (absolute height).
    pub gps: bool,
    pub baro: bool,
}

/// An upload's last check: with obstacles known, each leg of a mission must have a way
/// around them (from where the mission starts: the vehicle in the air, else home at the
/// take-off height). Before home is known nothing is checked (the legs are planned in flight,
/// and a leg with no way holds there).
pub fn check_plan(
    v: &VehicleView<'_>,
    fence: &[missions::item::FenceItem],
    list: &PlanList,
) -> Result<(), ItemError> {
    let (PlanList::Mission(items), Some(local), Some(home)) = (list, v.local, v.home) else {
        return Ok(());
    };
    check_feasible(v, fence, items, local, home)?;
    let Some(route) = v.route else {
        return Ok(());
    };
    let (start, _) = mission_start(v, items, home);
    let points = mission_polyline(items, local, home, start);
    let polyline: Vec<Vector3<f64>> = points.iter().map(|(_, p)| *p).collect();
    route.check_legs(&polyline).map_err(|e| {
        let seq = points.get(e.leg + 1).and_then(|(s, _)| *s).unwrap_or(0);
        ItemError {
            mission_type: MissionType::Mission,
            seq,
            kind: ItemErrorKind::NoRoute(e.error.to_string()),
        }
    })
}

/// Where a mission starts, and the climb to it: the vehicle in the air (no climb), else above
/// home at the take-off height, the mission's own take-off item's (its climb is from the
/// ground) or, without one first, MIS_TAKEOFF_ALT (as flown).
fn mission_start(v: &VehicleView<'_>, items: &[MissionItem], home: &Home) -> (Vector3<f64>, f64) {
    match v.nav {
        Some(n) if v.landed_state == LandedState::InAir => (n.pos_ned_m, 0.0),
        _ => {
            let first_takeoff = items
                .iter()
                .find(|i| i.is_navigation())
                .and_then(|i| match i {
                    MissionItem::NavTakeoff {
                        alt_m, alt_frame, ..
                    } => Some(match alt_frame {
                        missions::item::AltFrame::Amsl => alt_m - home.geo.alt_amsl_m,
                        _ => *alt_m,
                    }),
                    _ => None,
                });
            let alt = first_takeoff.unwrap_or(v.params.params().nav.takeoff_alt_m);
            (Vector3::new(home.ned.x, home.ned.y, home.ned.z - alt), alt)
        }
    }
}

/// PX4's MissionFeasibilityChecker, for a multicopter: every positioned item inside the
/// geofence (GF_MAX_HOR_DIST / GF_MAX_VER_DIST from home and the uploaded fence's zones,
/// unless GF_ACTION is none), the first waypoint within MIS_DIST_1WP of home (of the vehicle,
/// in the air), consecutive waypoints within MIS_DIST_WPS. The first item that fails is named.
fn check_feasible(
    v: &VehicleView<'_>,
    fence_items: &[missions::item::FenceItem],
    items: &[MissionItem],
    local: &LocalFrame,
    home: &Home,
) -> Result<(), ItemError> {
    let c = &v.params.params().commander;
    let refuse = |seq: usize, why: String| ItemError {
        mission_type: MissionType::Mission,
        seq: seq as u16,
        kind: ItemErrorKind::Infeasible(why),
    };
    let fence = crate::commander::failsafe::Fence::new(fence_items, local);
    let in_air = v.landed_state == LandedState::InAir;
    let mut last: Option<(usize, Vector3<f64>)> = None;
    for (seq, item) in items.iter().enumerate() {
        let Some(pos) = item.position() else {
            continue;
        };
        let p = crate::navigation::mission::executor::mission_ned(local, home, &pos);
        let d = p - home.ned;
        let horizontal = d.xy().norm();
        if c.fence_action != crate::vehicle::FailsafeAction::None {
            if c.fence_max_horizontal_m > 0.0 && horizontal > c.fence_max_horizontal_m {
                return Err(refuse(
                    seq,
                    format!(
                        "outside the geofence: {horizontal:.0} m from home (GF_MAX_HOR_DIST {:.0} m)",
                        c.fence_max_horizontal_m
                    ),
                ));
            }
            let above = -d.z;
            let altitude_given = !matches!(item, MissionItem::NavLand { .. });
            if altitude_given && c.fence_max_vertical_m > 0.0 && above > c.fence_max_vertical_m {
                return Err(refuse(
                    seq,
                    format!(
                        "outside the geofence: {above:.0} m above home (GF_MAX_VER_DIST {:.0} m)",
                        c.fence_max_vertical_m
                    ),
                ));
            }
            if let Some(why) = fence.breach(&Vector3::new(p.x, p.y, home.ned.z)) {
                return Err(refuse(seq, format!("outside the geofence: {why}")));
            }
        }
        if !item.is_navigation() {
            continue;
        }
        match last {
            None if c.mission_first_wp_max_m > 0.0 => {
                let from = match v.nav {
                    Some(n) if in_air => n.pos_ned_m,
                    _ => home.ned,
                };
                let dist = (p - from).xy().norm();
                if dist > c.mission_first_wp_max_m {
                    return Err(refuse(
                        seq,
                        format!(
                            "the first waypoint is {dist:.0} m from {} (MIS_DIST_1WP {:.0} m)",
                            if in_air { "the vehicle" } else { "home" },
                            c.mission_first_wp_max_m
                        ),
                    ));
                }
            }
            Some((prev, q)) if c.mission_wp_spacing_max_m > 0.0 => {
                let dist = (p - q).xy().norm();
                if dist > c.mission_wp_spacing_max_m {
                    return Err(refuse(
                        seq,
                        format!(
                            "{dist:.0} m from item {prev} (MIS_DIST_WPS {:.0} m)",
                            c.mission_wp_spacing_max_m
                        ),
                    ));
                }
            }
            _ => {}
        }
        last = Some((seq, p));
    }
    check_flight_time(v, items, local, home)
}

/// ... and the battery: flown to each navigation item in turn (at MPC_XY_CRUISE, a stop at
/// each, loiters and holds included) and returned from it, within the flight time left
/// (RTL_TIME_FACTOR x the time + RTL_TIME_MARGIN, as the flight-time-low failsafe counts it);
/// the first item that is not is named. Not checked without a battery reading, a capacity or
/// a current to count with, or with COM_FLTT_LOW_ACT 0.
fn check_flight_time(
    v: &VehicleView<'_>,
    items: &[MissionItem],
    local: &LocalFrame,
    home: &Home,
) -> Result<(), ItemError> {
    use crate::commander::flight_time::{mission_time_s, return_time_s, with_safety};
    let all = v.params.params();
    // Not enforced in flight (COM_FLTT_LOW_ACT 0), not refused at upload either.
    let (Some(left), true) = (
        v.flight_time_left_s,
        all.commander.flight_time_low_action != 0,
    ) else {
        return Ok(());
    };
    let (nav, p) = (&all.nav, all.commander.flight_time());
    let (start, climb_m) = mission_start(v, items, home);
    let climb = climb_m / nav.takeoff_speed_mps.max(0.1);
    let points = crate::navigation::mission::executor::mission_polyline(items, local, home, start);
    let mut flown = climb;
    for w in points.windows(2) {
        let (Some(seq), to) = w[1] else {
            continue;
        };
        let hold = match items.get(usize::from(seq)) {
            Some(MissionItem::NavWaypoint { hold_s, .. }) => *hold_s,
            Some(MissionItem::NavLoiterTime { time_s, .. }) => *time_s,
            _ => 0.0,
        };
        flown += mission_time_s(&[w[0].1, to], hold, nav);
        let need = with_safety(flown + return_time_s(&to, &home.ned, nav), &p);
        if need > left {
            return Err(ItemError {
                mission_type: MissionType::Mission,
                seq,
                kind: ItemErrorKind::Infeasible(format!(
                    "beyond the battery: flying there and back needs about {need:.0} s \
                     (RTL_TIME_FACTOR {:.1}, RTL_TIME_MARGIN {:.0} s), the battery has about \
                     {left:.0} s left",
                    p.rtl_time_factor, p.rtl_time_margin_s
                )),
            });
        }
    }
    Ok(())
}

/// What the vehicle should do for a ground station; the node applies it and reports back.
#[derive(Debug, Clone, PartialEq)]
pub enum Action {
    /// Apply this command, then hand its outcome to [`GcsServer::command_done`].
    Command(PendingCommand),
    /// Set this parameter, then hand the result to [`GcsServer::param_done`].
    SetParam(PendingParam),
    /// The stored list of this kind changed (a complete upload or a clear): install
    /// [`GcsServer::plan`]'s list on the vehicle.
    PlanChanged(MissionType),
    /// An offboard setpoint for the commander (no reply; a refusal goes to
    /// [`GcsServer::setpoint_refused`]).
    Offboard(OffboardInput),
    /// An offboard attitude or body-rate setpoint (SET_ATTITUDE_TARGET).
    OffboardAttitude(OffboardAttitude),
    /// Sticks (MANUAL_CONTROL) for the stick modes.
    Manual(crate::navigation::modes::manual::Sticks),
    /// FOLLOW_TARGET: the target's position and velocity NED, for Follow Me.
    FollowTarget(Geodetic, Vector3<f64>),
}

/// How a command is answered once the vehicle has decided.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Reply {
    /// COMMAND_ACK for this command (number `id`).
    Ack { cmd: MavCmd, id: u16 },
    /// SET_MODE: no ACK; a HEARTBEAT with the mode in force (QGC checks it).
    SetMode { custom_mode: u32 },
    /// MISSION_SET_CURRENT: MISSION_CURRENT.
    MissionSetCurrent,
}

/// A command for the vehicle, waiting for its outcome.
#[derive(Debug, Clone, PartialEq)]
pub struct PendingCommand {
    pub command: VehicleCommand,
    link: LinkId,
    from: (u8, u8),
    reply: Reply,
}

/// A PARAM_SET for the vehicle, waiting for its result.
#[derive(Debug, Clone, PartialEq)]
pub struct PendingParam {
    pub name: String,
    pub value: f32,
    link: LinkId,
}

/// Most bytes of telemetry streams a second to one peer (a link's channel). The default
/// streams take ~3 kB/s, MAVSDK's `set_rate_imu(200)` adds 15 kB/s and its odometry at
/// 50 Hz 12 kB/s; the cap keeps one datagram from a spoofed source (SET_MESSAGE_INTERVAL for
/// every stream at 10 kHz) from turning into megabytes a second at a third party. Messages
/// over it wait for the next tick (the stream slows down); answers to requests, and what
/// goes to every station (HEARTBEAT, STATUSTEXT), are not counted.
pub const STREAM_BYTES_PER_S: f64 = 50_000.0;
/// What a peer's stream budget holds at most (a fifth of a second's worth), bytes.
const STREAM_BURST_BYTES: f64 = 10_000.0;

#[derive(Debug, Default)]
struct LinkState {
    /// Served (a peer is there); a closed link streams nothing.
    open: bool,
    /// Stream bytes this peer may still be sent ([`STREAM_BYTES_PER_S`]), and when that was
    /// worked out.
    stream_budget: f64,
    budget_at: Option<Duration>,
    /// Stream interval overrides from SET_MESSAGE_INTERVAL (`None` = stopped).
    intervals: HashMap<u32, Option<Duration>>,
    last_sent: HashMap<u32, Duration>,
    /// Last time anything arrived from a ground station on this link.
    last_heard: Option<Duration>,
    /// A client spoke MAVLink 1 only so far.
    seen_v2: bool,
}

impl LinkState {
    /// A link with a peer there, its stream budget full.
    fn opened() -> Self {
        Self {
            open: true,
            stream_budget: STREAM_BURST_BYTES,
            ..Self::default()
        }
    }
}

/// A MAVLink 2 frame's bytes on the wire for `m` (header, payload with its trailing zeros
/// cut, checksum).
fn frame_bytes(m: &MavMessage) -> f64 {
    let mut buf = Vec::with_capacity(280);
    link::codec::encode(
        MavlinkVersion::V2,
        link::mavlink::MavHeader::default(),
        m,
        &mut buf,
    );
    buf.len() as f64
}

/// Counters for the report and the log.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct GcsStats {
    pub frames: u64,
    pub commands: u64,
    pub commands_unsupported: u64,
    pub not_for_us: u64,
    pub undecodable: u64,
    pub uploads_accepted: u64,
    pub uploads_rejected: u64,
    pub uploads_timed_out: u64,
    pub params_set: u64,
    /// Offboard setpoints taken, and refused (undecodable or unusable).
    pub setpoints: u64,
    pub setpoints_refused: u64,
    /// Stream messages held back by a peer's [`STREAM_BYTES_PER_S`].
    pub streams_rate_limited: u64,
}

#[derive(Debug)]
pub struct GcsServer {
    links: Vec<LinkState>,
    out: Vec<(Dest, Outgoing)>,
    missions: MissionService,
    stats: GcsStats,
    plan_dirty: bool,
    params_dirty: bool,
    /// What the flight log should record: commands and their results, STATUSTEXT, parameter
    /// changes, plan uploads.
    log: Vec<LogEvent>,
    link_names: Vec<String>,
    mission_current_dirty: bool,
    /// Messages a command asked for, sent right after its COMMAND_ACK (as PX4 does).
    after_ack: Vec<(Dest, MavMessage)>,
    /// Id of the next chunked STATUSTEXT (never 0).
    next_text_id: u16,
    /// Last time anything arrived on any link (outlives a pruned peer's link).
    last_heard: Option<Duration>,
    /// When a refused offboard setpoint was last reported (a stream of bad ones is reported
    /// once every [`SETPOINT_WARNING_EVERY`]).
    setpoint_warned: Option<Duration>,
    /// Log download (LOG_REQUEST_LIST / _DATA / _END, LOG_ERASE).
    logs: logs::LogService,
    /// MAVLink FTP, read-only.
    ftp: ftp::FtpService,
    /// The component metadata COMPONENT_METADATA names (served on FTP by the file tree).
    metadata: Option<metadata::ComponentMetadata>,
    /// This vehicle's MAVLink system id.
    system_id: u8,
}

/// PARAM_ERROR for a refused PARAM_SET of `name` (parameter `index`, if it exists).
fn param_error(name: &str, index: Option<usize>, e: &ParamError) -> MavMessage {
    let error = match e {
        ParamError::Unknown(_) => MavParamError::MAV_PARAM_ERROR_DOES_NOT_EXIST,
        ParamError::ReadOnly { .. } => MavParamError::MAV_PARAM_ERROR_READ_ONLY,
        ParamError::OutOfRange { .. }
        | ParamError::NotInteger { .. }
        | ParamError::NotFinite { .. }
        | ParamError::NotPlain { .. }
        | ParamError::NotAChoice { .. } => MavParamError::MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE,
    };
    MavMessage::PARAM_ERROR(PARAM_ERROR_DATA {
        param_index: index.and_then(|i| i16::try_from(i).ok()).unwrap_or(-1),
        target_system: 0,
        target_component: 0,
        // PARAM_SET's own 16-byte name, so it fits.
        param_id: name.into(),
        error,
    })
}

/// How often a stream of refused offboard setpoints is reported.
const SETPOINT_WARNING_EVERY: Duration = Duration::from_secs(5);

impl GcsServer {
    pub fn new(links: usize) -> Self {
        Self {
            links: (0..links).map(|_| LinkState::opened()).collect(),
            out: Vec::new(),
            missions: MissionService::default(),
            stats: GcsStats::default(),
            plan_dirty: false,
            params_dirty: false,
            log: Vec::new(),
            link_names: (0..links).map(|i| format!("link {i}")).collect(),
            mission_current_dirty: false,
            after_ack: Vec::new(),
            next_text_id: 1,
            last_heard: None,
            setpoint_warned: None,
            logs: logs::LogService::default(),
            ftp: ftp::FtpService::default(),
            metadata: None,
            system_id: SYSTEM_ID,
        }
    }

    /// The server of the vehicle with MAVLink system id `id` (1..=250; PX4's MAV_SYS_ID).
    pub fn with_system_id(mut self, id: u8) -> Self {
        self.system_id = id;
        self
    }

    /// This vehicle's MAVLink system id.
    pub fn system_id(&self) -> u8 {
        self.system_id
    }

    /// A new peer on link `id` (maybe the id of one that left): served from scratch, with
    /// default message rates, no upload under way; `name` goes into log records.
    pub fn open_link(&mut self, id: LinkId, name: String) {
        if self.links.len() <= id {
            self.links.resize_with(id + 1, LinkState::default);
            self.link_names.resize_with(id + 1, String::new);
        }
        self.links[id] = LinkState::opened();
        self.link_names[id] = name;
        self.missions.forget_link(id);
    }

    /// The peer on link `id` left: nothing more is sent to it, its upload (if any) ends.
    pub fn close_link(&mut self, id: LinkId) {
        if let Some(l) = self.links.get_mut(id) {
            *l = LinkState::default();
        }
        self.missions.forget_link(id);
    }

    pub fn stats(&self) -> GcsStats {
        self.stats
    }

    pub fn plan(&self) -> &Plan {
        self.missions.plan()
    }

    /// Takes a stored plan (from the data directory) as the one served; the node installs it
    /// on the vehicle.
    pub fn load_plan(&mut self, plan: Plan) {
        self.missions.set_plan(plan);
    }

    /// The plan changed since the last call (to persist it).
    pub fn take_plan_dirty(&mut self) -> bool {
        std::mem::take(&mut self.plan_dirty)
    }

    /// A parameter changed since the last call.
    pub fn take_params_dirty(&mut self) -> bool {
        std::mem::take(&mut self.params_dirty)
    }

    /// Names the links in log records (e.g. `udpout:127.0.0.1:14550`), by link id.
    pub fn set_link_names(&mut self, names: Vec<String>) {
        self.link_names = names;
    }

    /// Flight-log events since the last call, in order.
    pub fn take_log_events(&mut self) -> Vec<LogEvent> {
        std::mem::take(&mut self.log)
    }

    fn log_command(&mut self, link: LinkId, from: (u8, u8), id: u16, name: String, result: &str) {
        let link = self
            .link_names
            .get(link)
            .cloned()
            .unwrap_or_else(|| format!("link {link}"));
        self.log.push(LogEvent::GcsCommand {
            command_id: id,
            name,
            result: result.to_string(),
            link,
            source_system: from.0,
            source_component: from.1,
        });
    }

    /// What to send, in order.
    pub fn drain_output(&mut self) -> std::vec::Drain<'_, (Dest, Outgoing)> {
        self.out.drain(..)
    }

    fn send(&mut self, dest: Dest, msg: MavMessage) {
        self.out.push((dest, Outgoing::Message(msg)));
    }

    /// Says something of the server's own to every ground station (STATUSTEXT), and logs it.
    pub fn say(&mut self, sev: Severity, text: &str) {
        self.send_text(sev, text);
        self.log.push(LogEvent::StatusText {
            severity: sev as u8,
            text: text.to_string(),
        });
    }

    /// STATUSTEXT to every ground station (the vehicle's own texts are logged where they
    /// come from).
    fn send_text(&mut self, sev: Severity, text: &str) {
        let id = self.next_text_id;
        self.next_text_id = self.next_text_id.checked_add(1).unwrap_or(1);
        for m in telemetry::statustext_chunks(sev, text, id) {
            self.send(Dest::All, m);
        }
    }

    /// The commander's events: STATUSTEXT, MISSION_ITEM_REACHED, MISSION_CURRENT, and an
    /// immediate HEARTBEAT on mode or arming changes (QGC reads the mode from it).
    pub fn on_event(&mut self, e: &VehicleEvent, v: &VehicleView<'_>) {
        match e {
            VehicleEvent::Text(sev, text) => self.send_text(*sev, text),
            VehicleEvent::ModeChanged(_) | VehicleEvent::Armed | VehicleEvent::Disarmed(_) => {
                self.send(Dest::All, telemetry::heartbeat(v));
                self.send(Dest::All, telemetry::extended_sys_state(v));
            }
            VehicleEvent::ItemReached(seq) => {
                self.send(
                    Dest::All,
                    MavMessage::MISSION_ITEM_REACHED(MISSION_ITEM_REACHED_DATA { seq: *seq }),
                );
                self.mission_current_dirty = true;
            }
            VehicleEvent::MissionCurrent => self.mission_current_dirty = true,
            VehicleEvent::HomeSet(_) => {
                if let Some(m) = telemetry::home_position(v) {
                    self.send(Dest::All, m);
                }
            }
            // Its STATUSTEXT is a Text event of its own; the mode change follows as usual.
            VehicleEvent::Failsafe(_) => {}
            // Its STATUSTEXT (points, length, clearance) is a Text event of its own; the route
            // itself is drawn in the flight log's 3D scene (MAVLink has no message for it).
            VehicleEvent::RoutePlanned(_) | VehicleEvent::Replanned(_) => {}
        }
    }

    /// Periodic work: telemetry streams, mission-transfer timeouts. `unix_us` stamps
    /// SYSTEM_TIME.
    pub fn tick(&mut self, now: Duration, unix_us: u64, v: &VehicleView<'_>) {
        if std::mem::take(&mut self.mission_current_dirty) {
            self.send(Dest::All, telemetry::mission_current(v));
        }
        let mut sent = Vec::new();
        self.logs.tick(&mut sent);
        self.ftp.tick(&mut sent);
        self.send_all(sent);
        let notes = self.missions.tick(now);
        // A tick only re-requests items and times uploads out: no plan changes here.
        let _ = self.apply_mission_notes(notes, v);
        for link in 0..self.links.len() {
            if !self.links[link].open {
                continue;
            }
            // The default streams at their rates unless changed or stopped, then the streams a
            // client asked for that are not default ones.
            let l = &self.links[link];
            let streams: Vec<(u32, Duration)> = telemetry::DEFAULT_STREAMS
                .iter()
                .filter_map(|&(id, ms)| match l.intervals.get(&id) {
                    Some(set) => set.map(|i| (id, i)),
                    None => Some((id, Duration::from_millis(ms))),
                })
                .chain(
                    l.intervals
                        .iter()
                        .filter(|(id, _)| telemetry::default_interval(**id).is_none())
                        .filter_map(|(id, i)| i.map(|i| (*id, i))),
                )
                .collect();
            // The longest-waiting first: when the budget runs short every stream slows
            // alike, none starves behind the ones listed before it.
            let mut streams = streams;
            let l = &self.links[link];
            streams.sort_by_key(|(id, _)| l.last_sent.get(id).copied());
            let l = &mut self.links[link];
            let dt = l
                .budget_at
                .map_or(0.0, |t| now.saturating_sub(t).as_secs_f64());
            l.stream_budget = (l.stream_budget + dt * STREAM_BYTES_PER_S).min(STREAM_BURST_BYTES);
            l.budget_at = Some(now);
            for (id, interval) in streams {
                let last = self.links[link].last_sent.get(&id).copied();
                if last.is_some_and(|l| now.saturating_sub(l) < interval) {
                    continue;
                }
                if let Some(m) = telemetry::build(id, v, unix_us) {
                    let bytes = frame_bytes(&m);
                    let l = &mut self.links[link];
                    if l.stream_budget < bytes {
                        self.stats.streams_rate_limited += 1;
                        continue;
                    }
                    l.stream_budget -= bytes;
                    l.last_sent.insert(id, now);
                    self.send(Dest::Link(link), m);
                }
            }
        }
    }

    /// Where downloadable logs come from (none until the node sets its log directory).
    pub fn set_log_store(&mut self, store: Box<dyn logs::LogStore>) {
        self.logs = logs::LogService::new(store);
    }

    /// What MAVLink FTP serves (nothing until the node sets its directories).
    pub fn set_file_tree(&mut self, tree: Box<dyn ftp::FileTree>) {
        self.ftp = ftp::FtpService::new(tree);
    }

    /// Answers REQUEST_MESSAGE(COMPONENT_METADATA) with `m`'s general file (which the file tree
    /// must serve under `/meta`); without it the request is UNSUPPORTED.
    pub fn set_component_metadata(&mut self, m: metadata::ComponentMetadata) {
        self.metadata = Some(m);
    }

    /// LOG_DATA packets sent so far.
    pub fn log_packets(&self) -> u64 {
        self.logs.packets
    }

    fn send_all(&mut self, msgs: Vec<(Dest, MavMessage)>) {
        for (d, m) in msgs {
            self.send(d, m);
        }
    }

    /// Seconds since any ground station was heard on any link (None: never).
    pub fn silence(&self, now: Duration) -> Option<Duration> {
        self.last_heard.map(|t| now.saturating_sub(t))
    }

    /// One frame from a ground station on `link`: what to send goes to the output queue, what
    /// the vehicle should do is returned.
    pub fn handle(
        &mut self,
        link: LinkId,
        frame: &Frame<'_>,
        now: Duration,
        v: &VehicleView<'_>,
    ) -> Vec<Action> {
        self.stats.frames += 1;
        self.last_heard = Some(now);
        if let Some(l) = self.links.get_mut(link) {
            l.last_heard = Some(now);
            l.seen_v2 |= frame.version == MavlinkVersion::V2;
        }
        let from = (frame.header.system_id as u8, frame.header.component_id);
        let msg = match &frame.message {
            Ok(m) => m,
            Err(_) => return self.handle_undecodable(link, frame, from, now, v),
        };
        if let Some((ts, tc)) = target_of(msg) {
            if !for_us(self.system_id, ts, tc) {
                self.stats.not_for_us += 1;
                return Vec::new();
            }
        }
        let mut sent = Vec::new();
        if let MavMessage::FILE_TRANSFER_PROTOCOL(m) = msg {
            self.ftp.handle(link, from, m, &mut sent);
            self.send_all(sent);
            return Vec::new();
        }
        if let Some(notes) = self.logs.handle(link, msg, v.armed, &mut sent) {
            self.send_all(sent);
            for logs::LogNote::Text(sev, t) in notes {
                self.say(sev, &t);
            }
            return Vec::new();
        }
        let pending = |command, reply| {
            vec![Action::Command(PendingCommand {
                command,
                link,
                from,
                reply,
            })]
        };
        match msg {
            MavMessage::COMMAND_LONG(c) => {
                let p = [
                    c.param1, c.param2, c.param3, c.param4, c.param5, c.param6, c.param7,
                ];
                self.command(link, from, c.command as u16, p, None, v)
            }
            MavMessage::COMMAND_INT(c) => {
                let p = [
                    c.param1, c.param2, c.param3, c.param4, c.x as f32, c.y as f32, c.z,
                ];
                self.command(
                    link,
                    from,
                    c.command as u16,
                    p,
                    Some((c.x, c.y, c.frame)),
                    v,
                )
            }
            MavMessage::SET_MODE(m) => {
                // QGC: no ACK; it checks the next HEARTBEAT.
                let reply = Reply::SetMode {
                    custom_mode: m.custom_mode,
                };
                match FlightMode::from_custom_mode(m.custom_mode) {
                    Ok(mode) => pending(VehicleCommand::SetMode(mode), reply),
                    Err(why) => {
                        let outcome = CommandOutcome::Denied(format!("Mode change denied: {why}"));
                        self.finish(link, from, reply, outcome, v);
                        Vec::new()
                    }
                }
            }
            MavMessage::PARAM_REQUEST_LIST(_) => {
                for i in 0..v.params.len() {
                    if let Some(m) = param_value(v.params, i) {
                        self.send(Dest::Link(link), m);
                    }
                }
                Vec::new()
            }
            MavMessage::PARAM_REQUEST_READ(r) => {
                let index = if r.param_index >= 0 {
                    Some(r.param_index as usize)
                } else {
                    ParamStore::index_of(param_name(&r.param_id))
                };
                if let Some(m) = index.and_then(|i| param_value(v.params, i)) {
                    self.send(Dest::Link(link), m);
                }
                Vec::new()
            }
            MavMessage::PARAM_SET(s) => {
                let name = param_name(&s.param_id).to_string();
                vec![Action::SetParam(PendingParam {
                    value: param_set_value(&name, s.param_value, s.param_type),
                    name,
                    link,
                })]
            }
            MavMessage::PING(p) => {
                if p.target_system == 0 {
                    self.send(
                        Dest::Link(link),
                        MavMessage::PING(PING_DATA {
                            time_usec: p.time_usec,
                            seq: p.seq,
                            target_system: from.0,
                            target_component: from.1,
                        }),
                    );
                }
                Vec::new()
            }
            MavMessage::TIMESYNC(t) => {
                if t.tc1 == 0 {
                    let now_ns = v.time_us.unwrap_or(0) as i64 * 1000;
                    self.send(
                        Dest::Link(link),
                        MavMessage::TIMESYNC(TIMESYNC_DATA {
                            tc1: now_ns,
                            ts1: t.ts1,
                            target_system: from.0,
                            target_component: from.1,
                        }),
                    );
                }
                Vec::new()
            }
            MavMessage::MISSION_SET_CURRENT(m) => pending(
                VehicleCommand::SetMissionCurrent(m.seq),
                Reply::MissionSetCurrent,
            ),
            MavMessage::SET_POSITION_TARGET_LOCAL_NED(m) => {
                self.setpoint(offboard::decode_local(m), now)
            }
            MavMessage::SET_POSITION_TARGET_GLOBAL_INT(m) => {
                self.setpoint(offboard::decode_global(m), now)
            }
            MavMessage::SET_ATTITUDE_TARGET(m) => match offboard::decode_attitude(m) {
                Ok(a) => {
                    self.stats.setpoints += 1;
                    vec![Action::OffboardAttitude(a)]
                }
                Err(why) => {
                    self.setpoint_refused(&why, now);
                    Vec::new()
                }
            },
            MavMessage::MANUAL_CONTROL(m) => {
                // Each axis over 1000 (INT16_MAX: not given, centred); z is the throttle 0..1000.
                let axis = |v: i16, centre: f64| {
                    if v == i16::MAX {
                        centre
                    } else {
                        (f64::from(v) / 1000.0).clamp(-1.0, 1.0)
                    }
                };
                vec![Action::Manual(crate::navigation::modes::manual::Sticks {
                    forward: axis(m.x, 0.0),
                    right: axis(m.y, 0.0),
                    throttle: axis(m.z, 0.5).clamp(0.0, 1.0),
                    yaw: axis(m.r, 0.0),
                })]
            }
            MavMessage::FOLLOW_TARGET(t) => {
                let (lat, lon) = (e7_to_deg(t.lat), e7_to_deg(t.lon));
                let vel = if t.est_capabilities & 2 != 0 && t.vel.iter().all(|v| v.is_finite()) {
                    Vector3::new(
                        f64::from(t.vel[0]),
                        f64::from(t.vel[1]),
                        f64::from(t.vel[2]),
                    )
                } else {
                    Vector3::zeros()
                };
                let ok = (LAT_RANGE_DEG.0..=LAT_RANGE_DEG.1).contains(&lat)
                    && (LON_RANGE_DEG.0..=LON_RANGE_DEG.1).contains(&lon)
                    && t.alt.is_finite()
                    && (t.lat != 0 || t.lon != 0);
                if ok {
                    vec![Action::FollowTarget(
                        Geodetic {
                            lat_deg: lat,
                            lon_deg: lon,
                            alt_amsl_m: f64::from(t.alt),
                        },
                        vel,
                    )]
                } else {
                    self.setpoint_refused(
                        &format!("FOLLOW_TARGET at {lat}, {lon}, {} m refused", t.alt),
                        now,
                    );
                    Vec::new()
                }
            }
            MavMessage::HEARTBEAT(_) => Vec::new(),
            other => {
                let check = |p: &Plan, l: &PlanList| check_plan(v, &p.fence, l);
                let notes = self.missions.handle(link, from, frame, other, now, &check);
                self.apply_mission_notes(notes, v)
            }
        }
    }

    fn setpoint(&mut self, decoded: Result<OffboardInput, String>, now: Duration) -> Vec<Action> {
        match decoded {
            Ok(input) => {
                self.stats.setpoints += 1;
                vec![Action::Offboard(input)]
            }
            Err(why) => {
                self.setpoint_refused(&why, now);
                Vec::new()
            }
        }
    }

    /// An offboard setpoint that could not be used (`why`): counted, and said in a STATUSTEXT
    /// at most every 5 s (a companion streams at 20-50 Hz).
    pub fn setpoint_refused(&mut self, why: &str, now: Duration) {
        self.stats.setpoints_refused += 1;
        if self
            .setpoint_warned
            .is_none_or(|t| now.saturating_sub(t) >= SETPOINT_WARNING_EVERY)
        {
            self.setpoint_warned = Some(now);
            self.say(Severity::Warning, &format!("Offboard: {why}"));
        }
    }

    /// The vehicle's verdict on a command from [`Action::Command`]: the reply (COMMAND_ACK,
    /// or what SET_MODE / MISSION_SET_CURRENT answer with), a STATUSTEXT saying why when it
    /// was refused, and the log record. `v` is the vehicle after the command.
    pub fn command_done(
        &mut self,
        p: PendingCommand,
        outcome: CommandOutcome,
        v: &VehicleView<'_>,
    ) {
        self.finish(p.link, p.from, p.reply, outcome, v);
    }

    /// The vehicle's answer to a PARAM_SET from [`Action::SetParam`]: the parameter's index
    /// when it took, else why not. Always answered with PARAM_VALUE (the current value tells
    /// a client whose value was refused that it did not take).
    pub fn param_done(
        &mut self,
        p: PendingParam,
        result: Result<usize, ParamError>,
        v: &VehicleView<'_>,
    ) {
        match result {
            Ok(i) => {
                self.stats.params_set += 1;
                self.params_dirty = true;
                self.log.push(LogEvent::ParameterSet {
                    name: p.name.clone(),
                    value: f64::from(p.value),
                });
                // The answer to the client that set it, then the change announced to every
                // link, as PX4 announces a changed parameter (MAVSDK's parameter
                // subscriptions, e.g. its Failure plugin's SYS_FAILURE_EN, follow those).
                if let Some(m) = param_value(v.params, i) {
                    self.send(Dest::Link(p.link), m.clone());
                    self.send(Dest::All, m);
                }
            }
            Err(e) => {
                self.say(Severity::Warning, &format!("Param set refused: {e}"));
                // PARAM_ERROR first, which ends MAVSDK's retries with the reason (without it
                // a client retries an unknown name until its timeout); then the value in force.
                let index = ParamStore::index_of(&p.name);
                self.send(Dest::Link(p.link), param_error(&p.name, index, &e));
                if let Some(m) = index.and_then(|i| param_value(v.params, i)) {
                    self.send(Dest::Link(p.link), m);
                }
            }
        }
    }

    fn finish(
        &mut self,
        link: LinkId,
        from: (u8, u8),
        reply: Reply,
        outcome: CommandOutcome,
        v: &VehicleView<'_>,
    ) {
        match reply {
            Reply::Ack { cmd, id } => self.ack_outcome(link, from, cmd, id, Ok(outcome)),
            Reply::SetMode { custom_mode } => {
                let result = match outcome {
                    CommandOutcome::Accepted => "ACCEPTED",
                    CommandOutcome::Denied(why)
                    | CommandOutcome::TemporarilyRejected(why)
                    | CommandOutcome::Failed(why) => {
                        self.say(Severity::Warning, &why);
                        "DENIED"
                    }
                };
                let name = format!("SET_MODE {custom_mode:#x}");
                self.log_command(link, from, SET_MODE_DATA::ID as u16, name, result);
                self.send(Dest::All, telemetry::heartbeat(v));
            }
            Reply::MissionSetCurrent => {
                if let CommandOutcome::Denied(why) = outcome {
                    self.say(Severity::Warning, &why);
                }
                self.send(Dest::All, telemetry::mission_current(v));
            }
        }
    }

    fn apply_mission_notes(
        &mut self,
        notes: Vec<mission::Note>,
        v: &VehicleView<'_>,
    ) -> Vec<Action> {
        let mut actions = Vec::new();
        for n in notes {
            match n {
                mission::Note::Send(link, m) => self.send(Dest::Link(link), m),
                mission::Note::Accepted(kind) => {
                    self.stats.uploads_accepted += 1;
                    self.plan_dirty = true;
                    actions.push(Action::PlanChanged(kind));
                    let count = self.missions.plan().count(kind);
                    self.say(Severity::Info, &format!("{kind} of {count} items accepted"));
                    let waypoints_ned_m = match (kind, v.local, v.home) {
                        (MissionType::Mission, Some(local), Some(home)) => self
                            .missions
                            .plan()
                            .mission
                            .iter()
                            .enumerate()
                            .filter_map(|(i, it)| {
                                let p = mission_ned(local, home, &it.position()?);
                                Some((i as u32, p))
                            })
                            .collect(),
                        _ => Vec::new(),
                    };
                    self.log.push(LogEvent::PlanUploaded {
                        mission_type: kind.to_string(),
                        items: count as u32,
                        waypoints_ned_m,
                    });
                }
                mission::Note::Cleared(kinds) => {
                    self.plan_dirty = true;
                    actions.extend(kinds.into_iter().map(Action::PlanChanged));
                }
                mission::Note::Rejected(text) => {
                    self.stats.uploads_rejected += 1;
                    self.say(Severity::Error, &text);
                }
                mission::Note::TimedOut(text) => {
                    self.stats.uploads_timed_out += 1;
                    self.say(Severity::Warning, &text);
                }
            }
        }
        actions
    }

    /// A frame the dialect could not decode: an unknown command gets COMMAND_ACK UNSUPPORTED,
    /// a mission item with an unknown command goes to the mission service (UNSUPPORTED).
    fn handle_undecodable(
        &mut self,
        link: LinkId,
        frame: &Frame<'_>,
        from: (u8, u8),
        now: Duration,
        v: &VehicleView<'_>,
    ) -> Vec<Action> {
        self.stats.undecodable += 1;
        match frame.message_id {
            COMMAND_LONG_DATA::ID | COMMAND_INT_DATA::ID => {
                let mut p = [0u8; 35];
                let n = frame.payload.len().min(p.len());
                p[..n].copy_from_slice(&frame.payload[..n]);
                let command = u16::from_le_bytes([p[28], p[29]]);
                let (ts, tc) = (p[30], p[31]);
                if !for_us(self.system_id, ts, tc) {
                    self.stats.not_for_us += 1;
                    return Vec::new();
                }
                self.stats.commands += 1;
                self.stats.commands_unsupported += 1;
                self.ack_raw(link, from, command, MavResult::MAV_RESULT_UNSUPPORTED);
                let name = format!("MAV_CMD {command}");
                self.log_command(link, from, command, name, "UNSUPPORTED");
                Vec::new()
            }
            _ => {
                let check = |p: &Plan, l: &PlanList| check_plan(v, &p.fence, l);
                let notes =
                    self.missions
                        .handle_raw(link, from, frame, now, &check, self.system_id);
                self.apply_mission_notes(notes, v)
            }
        }
    }

    fn ack_raw(&mut self, link: LinkId, to: (u8, u8), command: u16, result: MavResult) {
        let mut p = vec![0u8; 10];
        p[..2].copy_from_slice(&command.to_le_bytes());
        p[2] = result as u8;
        p[8] = to.0;
        p[9] = to.1;
        self.out
            .push((Dest::Link(link), Outgoing::Raw(COMMAND_ACK_DATA::ID, p)));
    }

    fn ack(&mut self, link: LinkId, to: (u8, u8), command: MavCmd, result: MavResult) {
        self.send(
            Dest::Link(link),
            MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
                command,
                result,
                progress: 0,
                result_param2: 0,
                target_system: to.0,
                target_component: to.1,
            }),
        );
    }

    /// COMMAND_ACK with the result, what the command asked to be sent after it, a STATUSTEXT
    /// saying why it was refused, and the log record.
    fn ack_outcome(
        &mut self,
        link: LinkId,
        from: (u8, u8),
        cmd: MavCmd,
        id: u16,
        outcome: Result<CommandOutcome, MavResult>,
    ) {
        let (result, why) = match outcome {
            Ok(CommandOutcome::Accepted) => (MavResult::MAV_RESULT_ACCEPTED, None),
            Ok(CommandOutcome::Denied(w)) => (MavResult::MAV_RESULT_DENIED, Some(w)),
            Ok(CommandOutcome::TemporarilyRejected(w)) => {
                (MavResult::MAV_RESULT_TEMPORARILY_REJECTED, Some(w))
            }
            Ok(CommandOutcome::Failed(w)) => (MavResult::MAV_RESULT_FAILED, Some(w)),
            Err(r) => (r, None),
        };
        if result == MavResult::MAV_RESULT_UNSUPPORTED {
            self.stats.commands_unsupported += 1;
        }
        self.ack(link, from, cmd, result);
        for (dest, m) in std::mem::take(&mut self.after_ack) {
            self.send(dest, m);
        }
        if let Some(w) = why {
            self.say(Severity::Critical, &w);
        }
        self.log_command(link, from, id, format!("{cmd:?}"), result_name(result));
    }

    /// COMMAND_LONG / COMMAND_INT. `int` carries COMMAND_INT's x, y (degE7 in global frames)
    /// and frame. A command for the vehicle is returned as an action (ACKed once applied);
    /// the others are answered here.
    fn command(
        &mut self,
        link: LinkId,
        from: (u8, u8),
        id: u16,
        p: [f32; 7],
        int: Option<(i32, i32, MavFrame)>,
        v: &VehicleView<'_>,
    ) -> Vec<Action> {
        self.stats.commands += 1;
        let Some(cmd) = num_traits::FromPrimitive::from_u16(id) else {
            self.ack_raw(link, from, id, MavResult::MAV_RESULT_UNSUPPORTED);
            return Vec::new();
        };
        let cmd: MavCmd = cmd;
        match self.decode_command(link, cmd, p, int, v) {
            Ok(command) => vec![Action::Command(PendingCommand {
                command,
                link,
                from,
                reply: Reply::Ack { cmd, id },
            })],
            Err(outcome) => {
                self.ack_outcome(link, from, cmd, id, outcome);
                Vec::new()
            }
        }
    }

    /// The vehicle command a COMMAND_LONG/INT asks for, or (`Err`) the answer to one the
    /// server handles itself or refuses.
    fn decode_command(
        &mut self,
        link: LinkId,
        cmd: MavCmd,
        p: [f32; 7],
        int: Option<(i32, i32, MavFrame)>,
        v: &VehicleView<'_>,
    ) -> Result<VehicleCommand, Result<CommandOutcome, MavResult>> {
        use MavCmd::*;
        let f = |i: usize| -> Option<f64> {
            let v = f64::from(p[i]);
            v.is_finite().then_some(v)
        };
        let done = |o: CommandOutcome| Err(Ok(o));
        match cmd {
            MAV_CMD_COMPONENT_ARM_DISARM => {
                let force = f(1).is_some_and(|v| v == FORCE_MAGIC || v == 2989.0);
                Ok(if f(0).unwrap_or(0.0) >= 0.5 {
                    VehicleCommand::Arm { force }
                } else {
                    VehicleCommand::Disarm { force }
                })
            }
            MAV_CMD_NAV_TAKEOFF => {
                let deny =
                    |why: String| done(CommandOutcome::Denied(format!("Takeoff denied: {why}")));
                match ranged("altitude (param7), m AMSL", p[6], ALT_AMSL_RANGE_M) {
                    Ok(alt) => Ok(VehicleCommand::Takeoff {
                        alt_amsl_m: alt.filter(|a| *a != 0.0),
                    }),
                    Err(why) => deny(why),
                }
            }
            MAV_CMD_NAV_LAND => Ok(VehicleCommand::Land),
            MAV_CMD_NAV_RETURN_TO_LAUNCH => Ok(VehicleCommand::Return),
            MAV_CMD_DO_SET_MODE => {
                let byte = |i: usize| f(i).unwrap_or(0.0) as u8;
                match FlightMode::from_px4_request(byte(0), byte(1), byte(2)) {
                    Ok(m) => Ok(VehicleCommand::SetMode(m)),
                    Err(why) => done(CommandOutcome::Denied(format!("Mode change denied: {why}"))),
                }
            }
            MAV_CMD_MISSION_START => {
                let first = f(0).filter(|v| *v > 0.0).map(|v| v as u16);
                Ok(VehicleCommand::MissionStart { first })
            }
            MAV_CMD_PREFLIGHT_CALIBRATION => {
                use crate::vehicle::Calibration as C;
                let on = |i: usize| f(i).unwrap_or(0.0);
                let asked: Vec<C> = [
                    (on(0) == 1.0, C::Gyro),
                    (on(1) == 1.0, C::Mag),
                    (on(2) == 1.0, C::Baro),
                    (on(4) == 1.0 || on(4) == 4.0, C::Accel),
                    (on(4) == 2.0, C::Level),
                ]
                .into_iter()
                .filter_map(|(a, c)| a.then_some(c))
                .collect();
                let others = [3, 5, 6].iter().any(|&i| on(i) != 0.0);
                match (asked.as_slice(), others) {
                    ([], false) => Ok(VehicleCommand::Calibrate(None)),
                    ([c], false) => Ok(VehicleCommand::Calibrate(Some(*c))),
                    _ => done(CommandOutcome::Denied(
                        "Calibration denied: one sensor at a time (gyro, mag, baro, accel, level)"
                            .into(),
                    )),
                }
            }
            MAV_CMD_DO_SET_MISSION_CURRENT => {
                let seq = f(0).unwrap_or(-1.0);
                if seq < 0.0 {
                    done(CommandOutcome::Accepted)
                } else {
                    Ok(VehicleCommand::SetMissionCurrent(seq as u16))
                }
            }
            MAV_CMD_INJECT_FAILURE => {
                let code = |i: usize, field: &str, max: f64| -> Result<f64, String> {
                    match ranged(field, p[i], (0.0, max))? {
                        Some(v) if v.fract() == 0.0 => Ok(v),
                        Some(v) => Err(format!("{field} {v} is not whole")),
                        None => Ok(0.0),
                    }
                };
                let checked = || -> Result<VehicleCommand, String> {
                    Ok(VehicleCommand::InjectFailure {
                        unit: code(0, "failure unit (param1)", 65535.0)? as u16,
                        kind: code(1, "failure type (param2)", 255.0)? as u8,
                        instance: code(2, "instance (param3)", 255.0)? as u8,
                    })
                };
                checked().or_else(|why| {
                    done(CommandOutcome::Denied(format!(
                        "Failure injection denied: {why}"
                    )))
                })
            }
            MAV_CMD_DO_ORBIT => {
                let checked = || -> Result<VehicleCommand, String> {
                    let radius = ranged("radius (param1), m", p[0], (-1000.0, 1000.0))?;
                    let speed = ranged("speed (param2), m/s", p[1], (0.0, 100.0))?;
                    let yaw = ranged("yaw behaviour (param3)", p[2], (0.0, 255.0))?;
                    Ok(VehicleCommand::Orbit {
                        radius_m: radius,
                        speed_mps: speed,
                        yaw_behaviour: yaw.map(|y| y as u8),
                        center_lat_lon: lat_lon_of(int, &p)?,
                        alt_amsl_m: ranged("altitude (param7), m AMSL", p[6], ALT_AMSL_RANGE_M)?,
                    })
                };
                checked()
                    .or_else(|why| done(CommandOutcome::Denied(format!("Orbit denied: {why}"))))
            }
            MAV_CMD_DO_REPOSITION => {
                let checked = || -> Result<VehicleCommand, String> {
                    Ok(VehicleCommand::Reposition {
                        lat_lon: lat_lon_of(int, &p)?,
                        alt_amsl_m: ranged("altitude (param7), m AMSL", p[6], ALT_AMSL_RANGE_M)?,
                        yaw_rad: ranged("yaw (param4), rad", p[3], YAW_RANGE_RAD)?,
                    })
                };
                checked().or_else(|why| {
                    done(CommandOutcome::Denied(format!("Reposition denied: {why}")))
                })
            }
            MAV_CMD_DO_CHANGE_SPEED => {
                if p[1].is_infinite() {
                    return done(CommandOutcome::Denied(format!(
                        "Speed change denied: speed (param2) {} is not a number of m/s",
                        p[1]
                    )));
                }
                let v = f(1).unwrap_or(-1.0);
                if v == -1.0 {
                    done(CommandOutcome::Accepted)
                } else if v == -2.0 {
                    Ok(VehicleCommand::ChangeSpeed(None))
                } else {
                    Ok(VehicleCommand::ChangeSpeed(Some(v)))
                }
            }
            MAV_CMD_DO_SET_HOME => {
                if f(0).unwrap_or(0.0) >= 0.5 {
                    return Ok(VehicleCommand::SetHome(None));
                }
                let checked = || -> Result<Geodetic, String> {
                    let required = |field: &str, v: Result<Option<f64>, String>| {
                        v?.ok_or_else(|| format!("{field} is missing (NaN)"))
                    };
                    const LAT: &str = "latitude (param5), deg";
                    const LON: &str = "longitude (param6), deg";
                    let (lat, lon) = match int {
                        Some((x, y, _)) => (
                            ranged_f64(LAT, e7_to_deg(x), LAT_RANGE_DEG),
                            ranged_f64(LON, e7_to_deg(y), LON_RANGE_DEG),
                        ),
                        None => (
                            ranged(LAT, p[4], LAT_RANGE_DEG),
                            ranged(LON, p[5], LON_RANGE_DEG),
                        ),
                    };
                    const ALT: &str = "altitude (param7), m AMSL";
                    Ok(Geodetic {
                        lat_deg: required(LAT, lat)?,
                        lon_deg: required(LON, lon)?,
                        alt_amsl_m: required(ALT, ranged(ALT, p[6], ALT_AMSL_RANGE_M))?,
                    })
                };
                match checked() {
                    Ok(g) => Ok(VehicleCommand::SetHome(Some(g))),
                    Err(why) => done(CommandOutcome::Denied(format!("Set home denied: {why}"))),
                }
            }
            MAV_CMD_REQUEST_MESSAGE => {
                let id = f(0).unwrap_or(-1.0);
                if id < 0.0 {
                    Err(Err(MavResult::MAV_RESULT_DENIED))
                } else if id as u32 == AVAILABLE_MODES_DATA::ID {
                    // param2: the mode's index, 1..n, or 0 for all of them.
                    let index = f(1).unwrap_or(0.0);
                    let modes = telemetry::available_modes();
                    let n = modes.len();
                    if index == 0.0 {
                        for m in modes {
                            self.after_ack.push((Dest::Link(link), m));
                        }
                        done(CommandOutcome::Accepted)
                    } else if index >= 1.0 && index <= n as f64 && index.fract() == 0.0 {
                        let m = modes.into_iter().nth(index as usize - 1);
                        self.after_ack.extend(m.map(|m| (Dest::Link(link), m)));
                        done(CommandOutcome::Accepted)
                    } else {
                        done(CommandOutcome::Denied(format!(
                            "AVAILABLE_MODES: mode index (param2) {index} is not 0..{n}"
                        )))
                    }
                } else {
                    Err(self.request_message(link, id as u32, v))
                }
            }
            MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES => {
                Err(self.request_message(link, AUTOPILOT_VERSION_DATA::ID, v))
            }
            MAV_CMD_GET_HOME_POSITION => Err(self.request_message(link, HOME_POSITION_DATA::ID, v)),
            MAV_CMD_REQUEST_PROTOCOL_VERSION => {
                Err(self.request_message(link, PROTOCOL_VERSION_DATA::ID, v))
            }
            MAV_CMD_SET_MESSAGE_INTERVAL => {
                let id = f(0).unwrap_or(-1.0);
                let us = f(1).unwrap_or(0.0);
                if id < 0.0
                    || telemetry::build(id as u32, v, 0).is_none()
                        && telemetry::default_interval(id as u32).is_none()
                {
                    return Err(Err(MavResult::MAV_RESULT_UNSUPPORTED));
                }
                let id = id as u32;
                let interval = if us < 0.0 {
                    None
                } else if us == 0.0 {
                    telemetry::default_interval(id)
                } else {
                    Some(Duration::from_micros(us as u64))
                };
                if let Some(l) = self.links.get_mut(link) {
                    l.intervals.insert(id, interval);
                    l.last_sent.remove(&id);
                }
                done(CommandOutcome::Accepted)
            }
            MAV_CMD_GET_MESSAGE_INTERVAL => {
                let id = f(0).unwrap_or(0.0) as u32;
                let interval = self
                    .links
                    .get(link)
                    .and_then(|l| l.intervals.get(&id).copied())
                    .unwrap_or_else(|| telemetry::default_interval(id));
                self.after_ack.push((
                    Dest::Link(link),
                    MavMessage::MESSAGE_INTERVAL(MESSAGE_INTERVAL_DATA {
                        interval_us: interval.map_or(-1, |d| d.as_micros() as i32),
                        message_id: id as u16,
                    }),
                ));
                done(CommandOutcome::Accepted)
            }
            _ => Err(Err(MavResult::MAV_RESULT_UNSUPPORTED)),
        }
    }

    /// REQUEST_MESSAGE and its legacy forms: send the message now on this link.
    fn request_message(
        &mut self,
        link: LinkId,
        id: u32,
        v: &VehicleView<'_>,
    ) -> Result<CommandOutcome, MavResult> {
        if id == HOME_POSITION_DATA::ID && v.home.is_none() {
            // As PX4: TEMPORARILY_REJECTED and no STATUSTEXT (MAVSDK asks every second until
            // home is set; a CRITICAL line each time is noise).
            return Err(MavResult::MAV_RESULT_TEMPORARILY_REJECTED);
        }
        if id == COMPONENT_METADATA_DATA::ID {
            if let Some(meta) = &self.metadata {
                let t_ms = telemetry::time_boot_ms(v);
                self.after_ack.push((Dest::Link(link), meta.message(t_ms)));
                return Ok(CommandOutcome::Accepted);
            }
        }
        match telemetry::build(id, v, 0) {
            Some(m) => {
                self.after_ack.push((Dest::Link(link), m));
                Ok(CommandOutcome::Accepted)
            }
            None if MavMessage::default_message_from_id(id).is_some() => {
                Err(MavResult::MAV_RESULT_UNSUPPORTED)
            }
            None => Err(MavResult::MAV_RESULT_DENIED),
        }
    }
}

use link::mavlink::Message;

/// Yaw of a command, radians (as PX4 and MAVSDK send DO_REPOSITION's param4): one turn either way.
const YAW_RANGE_RAD: (f64, f64) = (-std::f64::consts::TAU, std::f64::consts::TAU);

/// A command parameter within `range` (the mission items' ranges, `missions::error`): NaN is
/// "not given" (`None`); a value outside, an infinity included, is refused naming the field.
/// A command's latitude and longitude (COMMAND_INT's x, y in degE7; COMMAND_LONG's param5,
/// param6 in degrees): `None` when both are 0 or NaN (not given), an error when out of range or
/// only one is given.
fn lat_lon_of(
    int: Option<(i32, i32, MavFrame)>,
    p: &[f32; 7],
) -> Result<Option<(f64, f64)>, String> {
    const LAT: &str = "latitude (param5), deg";
    const LON: &str = "longitude (param6), deg";
    match int {
        Some((x, y, _)) if x != 0 || y != 0 => {
            let (lat, lon) = (e7_to_deg(x), e7_to_deg(y));
            ranged_f64(LAT, lat, LAT_RANGE_DEG)?;
            ranged_f64(LON, lon, LON_RANGE_DEG)?;
            Ok(Some((lat, lon)))
        }
        Some(_) => Ok(None),
        None if p[4].is_nan() && p[5].is_nan() => Ok(None),
        None if p[4] == 0.0 && p[5] == 0.0 => Ok(None),
        None if p[4].is_nan() || p[5].is_nan() => {
            Err("latitude and longitude must be given together".into())
        }
        None => Ok(ranged(LAT, p[4], LAT_RANGE_DEG)?.zip(ranged(LON, p[5], LON_RANGE_DEG)?)),
    }
}

fn ranged(field: &str, v: f32, range: (f64, f64)) -> Result<Option<f64>, String> {
    check_range(field, f64::from(v), range, || short(v))
}

fn ranged_f64(field: &str, v: f64, range: (f64, f64)) -> Result<Option<f64>, String> {
    check_range(field, v, range, || short(v))
}

fn check_range(
    field: &str,
    v: f64,
    (lo, hi): (f64, f64),
    shown: impl Fn() -> String,
) -> Result<Option<f64>, String> {
    if v.is_nan() {
        Ok(None)
    } else if (lo..=hi).contains(&v) {
        Ok(Some(v))
    } else {
        Err(format!("{field} {} is outside {lo}..={hi}", shown()))
    }
}

/// A number as a person writes it: 3.4e38, not 39 digits.
fn short<T: std::fmt::Display + std::fmt::LowerExp + Into<f64> + Copy>(v: T) -> String {
    let x: f64 = v.into();
    if x != 0.0 && x.is_finite() && !(1e-4..1e7).contains(&x.abs()) {
        format!("{v:e}")
    } else {
        format!("{v}")
    }
}

fn result_name(r: MavResult) -> &'static str {
    match r {
        MavResult::MAV_RESULT_ACCEPTED => "ACCEPTED",
        MavResult::MAV_RESULT_TEMPORARILY_REJECTED => "TEMPORARILY_REJECTED",
        MavResult::MAV_RESULT_DENIED => "DENIED",
        MavResult::MAV_RESULT_UNSUPPORTED => "UNSUPPORTED",
        MavResult::MAV_RESULT_FAILED => "FAILED",
        MavResult::MAV_RESULT_IN_PROGRESS => "IN_PROGRESS",
        _ => "OTHER",
    }
}

/// Messages addressed to system 0 (broadcast) or ours (`system_id`), component 0 or 1, are ours.
fn for_us(system_id: u8, target_system: u8, target_component: u8) -> bool {
    (target_system == 0 || target_system == system_id)
        && (target_component == 0 || target_component == COMPONENT_ID)
}

/// The addressee of a targeted message.
fn target_of(msg: &MavMessage) -> Option<(u8, u8)> {
    Some(match msg {
        MavMessage::COMMAND_LONG(m) => (m.target_system, m.target_component),
        MavMessage::COMMAND_INT(m) => (m.target_system, m.target_component),
        MavMessage::PARAM_REQUEST_LIST(m) => (m.target_system, m.target_component),
        MavMessage::PARAM_REQUEST_READ(m) => (m.target_system, m.target_component),
        MavMessage::PARAM_SET(m) => (m.target_system, m.target_component),
        MavMessage::MISSION_COUNT(m) => (m.target_system, m.target_component),
        MavMessage::MISSION_ITEM(m) => (m.target_system, m.target_component),
        MavMessage::MISSION_ITEM_INT(m) => (m.target_system, m.target_component),
        MavMessage::MISSION_REQUEST(m) => (m.target_system, m.target_component),
        MavMessage::MISSION_REQUEST_INT(m) => (m.target_system, m.target_component),
        MavMessage::MISSION_REQUEST_LIST(m) => (m.target_system, m.target_component),
        MavMessage::MISSION_ACK(m) => (m.target_system, m.target_component),
        MavMessage::MISSION_CLEAR_ALL(m) => (m.target_system, m.target_component),
        MavMessage::MISSION_SET_CURRENT(m) => (m.target_system, m.target_component),
        MavMessage::SET_MODE(m) => (m.target_system, 0),
        MavMessage::SET_POSITION_TARGET_LOCAL_NED(m) => (m.target_system, m.target_component),
        MavMessage::SET_POSITION_TARGET_GLOBAL_INT(m) => (m.target_system, m.target_component),
        MavMessage::SET_ATTITUDE_TARGET(m) => (m.target_system, m.target_component),
        MavMessage::MANUAL_CONTROL(m) => (m.target, 0),
        MavMessage::FILE_TRANSFER_PROTOCOL(m) => (m.target_system, m.target_component),
        MavMessage::LOG_REQUEST_LIST(m) => (m.target_system, m.target_component),
        MavMessage::LOG_REQUEST_DATA(m) => (m.target_system, m.target_component),
        MavMessage::LOG_REQUEST_END(m) => (m.target_system, m.target_component),
        MavMessage::LOG_ERASE(m) => (m.target_system, m.target_component),
        _ => return None,
    })
}

fn param_name(id: &link::mavlink::types::CharArray<16>) -> &str {
    let bytes: &[u8] = &id[..];
    let end = bytes.iter().position(|b| *b == 0).unwrap_or(bytes.len());
    std::str::from_utf8(&bytes[..end]).unwrap_or("")
}

/// Whole-numbered parameters (integers, flags, codes) travel as PX4's INT32 parameters do: typed
/// MAV_PARAM_TYPE_INT32, the integer's bytes in the REAL32 field
/// (MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE, which MAVSDK, QGroundControl and MAVProxy
/// use with PX4). Real ones are REAL32 values.
fn wire_type(kind: link::param::ParamKind) -> MavParamType {
    match kind {
        link::param::ParamKind::Real => MavParamType::MAV_PARAM_TYPE_REAL32,
        _ => MavParamType::MAV_PARAM_TYPE_INT32,
    }
}

/// A PARAM_SET's value as a number: for a whole-numbered parameter sent with an integer type,
/// the integer in its bytes (bytewise, as PX4 reads it); sent as REAL32 (a script that writes
/// `param_set_send(name, 2.0, REAL32)`), the float itself, which must then be whole. An unknown
/// name keeps the value as sent (it is refused by name).
fn param_set_value(name: &str, value: f32, sent_as: MavParamType) -> f32 {
    let whole = ParamStore::index_of(name)
        .and_then(ParamStore::def)
        .is_some_and(|d| wire_type(d.kind) == MavParamType::MAV_PARAM_TYPE_INT32);
    let bits = value.to_bits();
    match sent_as {
        MavParamType::MAV_PARAM_TYPE_REAL32 | MavParamType::MAV_PARAM_TYPE_REAL64 => value,
        _ if !whole => value,
        MavParamType::MAV_PARAM_TYPE_UINT8 => (bits & 0xff) as f32,
        MavParamType::MAV_PARAM_TYPE_INT8 => f32::from(bits as u8 as i8),
        MavParamType::MAV_PARAM_TYPE_UINT16 => (bits & 0xffff) as f32,
        MavParamType::MAV_PARAM_TYPE_INT16 => f32::from(bits as u16 as i16),
        MavParamType::MAV_PARAM_TYPE_UINT32 => bits as f32,
        _ => bits as i32 as f32,
    }
}

fn param_value(store: &ParamStore, index: usize) -> Option<MavMessage> {
    let def = ParamStore::def(index)?;
    let value = store.value(index)?;
    let param_type = wire_type(def.kind);
    let param_value = if param_type == MavParamType::MAV_PARAM_TYPE_INT32 {
        f32::from_bits(value as i32 as u32)
    } else {
        value
    };
    Some(MavMessage::PARAM_VALUE(PARAM_VALUE_DATA {
        param_value,
        param_count: store.len() as u16,
        param_index: index as u16,
        param_id: def.name.into(),
        param_type,
    }))
}

#[cfg(test)]
mod tests;
