//! The commander: arming, flight modes, and what each mode flies (take-off, hold, mission,
//! return, land), as a plain struct stepped with time and the navigation state.
//!
//! * Arming is refused with a reason until the pre-arm checks pass (the caller says what is
//!   missing: estimator, sensors, home); force-arming (param2 = 21196) skips them.
//! * Home is set when the position first becomes valid and again at arming, as PX4 does.
//! * A mission without a take-off item first climbs to MIS_TAKEOFF_ALT. At its end the vehicle
//!   holds at the last waypoint (or has landed, after a RTL or LAND item).
//! * Return climbs to RTL_RETURN_ALT (or stays higher), flies home, waits RTL_LAND_DELAY, lands.
//! * After landing the motors idle for COM_DISARM_LAND, then disarm; armed on the ground
//!   without a take-off for COM_DISARM_PRFLT also disarms.
//!
//! Everything a ground station should hear about is queued as [`VehicleEvent`]s.

pub mod failsafe;
pub mod mode;
pub mod params;

use link::geo::{Geodetic, LocalFrame};
use missions::item::{MissionItem, MissionPosition};
use nalgebra::Vector3;
use serde::Serialize;

use crate::navigation::guidance::{GuidanceParams, PathFollower, TrajectoryKind, Waypoint};
use crate::navigation::mission::{Altitude, DoEffect, Loiter, MissionSequence, NavStep};
use crate::navigation::switching::WaypointSwitch;
use crate::navigation::trajectory::MinJerkSegment;
use crate::types::{NavState, PositionSetpoint};
pub use failsafe::{FailsafeAction, FailsafeEvent};
pub use mode::FlightMode;
pub use params::{NavParams, ParamStore};

/// Force value of COMPONENT_ARM_DISARM param2 (PX4 and MAVSDK).
pub const FORCE_MAGIC: f64 = 21196.0;
/// Seconds of motor spin-up on the ground before a take-off climb.
const SPOOL_UP_S: f64 = 1.0;
/// Yaw setpoint slew rate, rad/s.
const YAW_RATE_RADPS: f64 = 1.0;
/// Below this height above home a landing descends at MPC_LAND_SPEED; above, faster.
const LAND_SLOW_HEIGHT_M: f64 = 4.0;

/// Severity of a STATUSTEXT, as MAV_SEVERITY.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum Severity {
    Emergency = 0,
    Alert = 1,
    Critical = 2,
    Error = 3,
    Warning = 4,
    Notice = 5,
    Info = 6,
}

/// Something the ground station should hear about.
#[derive(Debug, Clone, PartialEq)]
pub enum VehicleEvent {
    Text(Severity, String),
    ModeChanged(FlightMode),
    Armed,
    Disarmed(String),
    /// MISSION_ITEM_REACHED.
    ItemReached(u16),
    /// The current mission item or the mission state changed.
    MissionCurrent,
    HomeSet(Geodetic),
    /// A failsafe started or cleared (its STATUSTEXT comes as a `Text` event too).
    Failsafe(FailsafeEvent),
}

/// A command from a ground station, decoded.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum VehicleCommand {
    Arm {
        force: bool,
    },
    Disarm {
        force: bool,
    },
    /// NAV_TAKEOFF; altitude AMSL or `None` for MIS_TAKEOFF_ALT above home.
    Takeoff {
        alt_amsl_m: Option<f64>,
    },
    Land,
    Return,
    SetMode(FlightMode),
    /// MISSION_START from this item (None = the current one).
    MissionStart {
        first: Option<u16>,
    },
    /// DO_REPOSITION: fly to this position (missing parts keep the current) and hold.
    Reposition {
        lat_lon: Option<(f64, f64)>,
        alt_amsl_m: Option<f64>,
        yaw_rad: Option<f64>,
    },
    /// DO_CHANGE_SPEED: ground speed m/s; `None` = the default (MPC_XY_CRUISE).
    ChangeSpeed(Option<f64>),
    /// DO_SET_HOME: `None` = here.
    SetHome(Option<Geodetic>),
    SetMissionCurrent(u16),
}

/// How a command ended (maps to MAV_RESULT).
#[derive(Debug, Clone, PartialEq)]
pub enum CommandOutcome {
    Accepted,
    /// Cannot now, may later (e.g. estimator not ready).
    TemporarilyRejected(String),
    Denied(String),
    Failed(String),
}

/// Where the vehicle is, for EXTENDED_SYS_STATE.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum LandedState {
    OnGround,
    TakingOff,
    InAir,
    Landing,
}

/// MISSION_CURRENT's mission_state.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum MissionProgress {
    NoMission,
    NotStarted,
    Active,
    Paused,
    Complete,
}

/// What the commander wants from the controllers this step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Demand {
    /// Disarmed: motors off.
    Off,
    /// Armed on the ground: motors at idle.
    Idle,
    /// Fly this setpoint. `landing` arms the ground-contact logic of the land detector.
    Fly {
        setpoint: PositionSetpoint,
        landing: bool,
    },
}

/// The home position.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Home {
    pub geo: Geodetic,
    pub ned: Vector3<f64>,
}

/// A straight move of the setpoint on a minimum-jerk profile.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Move {
    seg: MinJerkSegment,
    start_s: f64,
    yaw_rad: f64,
}

impl Move {
    fn new(
        from: Vector3<f64>,
        to: Vector3<f64>,
        t_s: f64,
        p: &NavParams,
        cruise: f64,
        yaw: f64,
    ) -> Self {
        let d = to - from;
        let horizontal = (d.x * d.x + d.y * d.y).sqrt();
        let vz = if d.z < 0.0 {
            p.max_climb_mps
        } else {
            p.max_descent_mps
        };
        // Minimum-jerk peak speed is 1.875 x the mean speed.
        let duration = (1.875 * horizontal / cruise.max(0.1))
            .max(1.875 * d.z.abs() / vz.max(0.1))
            .max(0.2);
        Self {
            seg: MinJerkSegment {
                from,
                to,
                duration_s: duration,
            },
            start_s: t_s,
            yaw_rad: yaw,
        }
    }

    fn setpoint(&self, t_s: f64) -> PositionSetpoint {
        let (p, v, a) = self.seg.sample(t_s - self.start_s);
        PositionSetpoint {
            pos_ned_m: p,
            vel_ff_ned_mps: v,
            acc_ff_ned_mps2: a,
            yaw_rad: self.yaw_rad,
            climb_override_mps: None,
        }
    }

    fn done(&self, t_s: f64) -> bool {
        t_s - self.start_s >= self.seg.duration_s
    }
}

/// Flying a position and waiting there.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Goto {
    mv: Move,
    /// Horizontal acceptance radius, m.
    radius_m: f64,
    arrived_s: Option<f64>,
}

impl Goto {
    fn arrived(&mut self, t_s: f64, nav: &NavState) -> Option<f64> {
        if self.arrived_s.is_none() && self.mv.done(t_s) {
            let d = nav.pos_ned_m - self.mv.seg.to;
            let horizontal = (d.x * d.x + d.y * d.y).sqrt();
            if horizontal <= self.radius_m && d.z.abs() <= self.radius_m.max(1.0) {
                self.arrived_s = Some(t_s);
            }
        }
        self.arrived_s.map(|a| t_s - a)
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum RtlPhase {
    Climb(Move),
    Return(Move),
    Wait { since_s: f64, pos: Vector3<f64> },
    Land,
}

/// What a mission step is doing.
#[derive(Debug, Clone, Copy, PartialEq)]
enum StepExec {
    /// `item`: a TAKEOFF item (else the climb PX4 adds before a mission without one).
    Takeoff {
        t: Takeoff,
        item: Option<u16>,
    },
    Goto {
        goto: Goto,
        step: NavStep,
    },
    Delay {
        until_s: f64,
        pos: Vector3<f64>,
    },
    /// Following a run of waypoints with [`Commander::path`] (fly-by/fly-over, trajectory).
    Path,
    /// Holding at a waypoint already reported (its hold time), then on to the next item.
    HoldThere {
        until_s: f64,
        pos: Vector3<f64>,
    },
    /// Flying to the landing point, then landing.
    LandAt(Move),
    Landing,
    Return(RtlPhase),
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct Takeoff {
    spool_until_s: f64,
    target: Vector3<f64>,
    climb: Option<Move>,
}

/// What the vehicle is doing.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Activity {
    /// On the ground (disarmed, or armed and idle).
    Ground,
    Takeoff(Takeoff),
    Hold(Vector3<f64>),
    Goto(Goto),
    Mission(Option<StepExec>),
    /// Holding at the end of the mission, or paused.
    MissionHold(Vector3<f64>),
    Return(RtlPhase),
    /// Landing at this horizontal position.
    Land(Vector3<f64>),
    /// Landed, motors idle until the disarm delay.
    Landed {
        since_s: f64,
    },
}

#[derive(Debug, Clone)]
pub struct Commander {
    params: NavParams,
    mode: FlightMode,
    armed: bool,
    armed_at_s: f64,
    activity: Activity,
    home: Option<Home>,
    mission: MissionSequence,
    progress: MissionProgress,
    /// DO_CHANGE_SPEED / command override of MPC_XY_CRUISE.
    cruise_override: Option<f64>,
    yaw_sp: Option<f64>,
    last_setpoint: Option<PositionSetpoint>,
    events: Vec<VehicleEvent>,
    t_s: f64,
    nav: Option<NavState>,
    local: Option<LocalFrame>,
    /// The caller's pre-arm verdict (None = ready).
    prearm_failure: Option<String>,
    /// The waypoint run being flown.
    path: Option<PathRun>,
    /// dZ and path deviation of the latest step on a waypoint run.
    cross_track: Option<CrossTrack>,
    failsafes: failsafe::Failsafes,
    fence_items: Vec<missions::item::FenceItem>,
    /// `fence_items` placed in the local frame (built at the first update after a change).
    fence: Option<failsafe::Fence>,
    gcs_silence_s: Option<f64>,
}

/// A run of mission waypoints flown as one path.
#[derive(Debug, Clone)]
struct PathRun {
    follower: PathFollower,
    seqs: Vec<u16>,
    speeds: Vec<Option<f64>>,
    last_hold_s: f64,
    last_pos: Vector3<f64>,
}

/// Seed 1's signed lateral deviation from the current leg (dZ, left positive) and the
/// distance from the whole planned path, from the navigation state.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct CrossTrack {
    pub dz_m: f64,
    pub path_deviation_m: f64,
    /// Distance to the waypoint being flown to, m.
    pub wp_distance_m: f64,
    /// Seq of that waypoint.
    pub target_seq: u16,
    /// Seq of the waypoint the leg starts from (the target's own seq on the first leg).
    pub from_seq: u16,
    /// The current leg, NED from the local origin, m.
    pub leg_from_ned_m: Vector3<f64>,
    pub leg_to_ned_m: Vector3<f64>,
    /// Below the current leg positive, m.
    pub vertical_m: f64,
    /// Progress along the current leg from its start, m.
    pub along_track_m: f64,
}

impl Commander {
    pub fn new(params: NavParams) -> Self {
        Self {
            params,
            mode: FlightMode::Hold,
            armed: false,
            armed_at_s: 0.0,
            activity: Activity::Ground,
            home: None,
            mission: MissionSequence::default(),
            progress: MissionProgress::NoMission,
            cruise_override: None,
            yaw_sp: None,
            last_setpoint: None,
            events: Vec::new(),
            t_s: 0.0,
            nav: None,
            local: None,
            prearm_failure: Some("no navigation state yet".into()),
            path: None,
            cross_track: None,
            failsafes: failsafe::Failsafes::default(),
            fence_items: Vec::new(),
            fence: None,
            gcs_silence_s: None,
        }
    }

    /// The uploaded fence plan (placed in the local frame once there is one).
    pub fn set_fence(&mut self, items: Vec<missions::item::FenceItem>) {
        self.fence_items = items;
        self.fence = None;
    }

    /// Wall-clock time since any ground station was heard (`None`: never), for the link-loss
    /// failsafe; the node measures it.
    pub fn set_gcs_silence(&mut self, s: Option<f64>) {
        self.gcs_silence_s = s;
    }

    /// The geofence to draw, NED at home's height: the uploaded fence's first zone, else the
    /// GF_MAX_HOR_DIST circle around home; empty when there is neither (or no home yet).
    pub fn fence_outline_ned_m(&self) -> Vec<Vector3<f64>> {
        let Some(home) = self.home else {
            return Vec::new();
        };
        let outline = self
            .fence
            .as_ref()
            .and_then(failsafe::Fence::first_outline)
            .or_else(|| {
                let r = self.params.fence_max_horizontal_m;
                (r > 0.0).then(|| failsafe::circle(&home.ned.xy(), r))
            })
            .unwrap_or_default();
        outline
            .iter()
            .map(|p| Vector3::new(p.x, p.y, home.ned.z))
            .collect()
    }

    /// Failsafes active now: (link lost, geofence breached).
    pub fn failsafes_active(&self) -> (bool, bool) {
        (self.failsafes.link_lost(), self.failsafes.fence_breached())
    }

    fn run_failsafes(&mut self, nav: &NavState) {
        let in_air = self.in_air() && self.in_air_now(nav);
        let Some(fence) = self.fence.as_ref() else {
            return;
        };
        let p = failsafe::FailsafeParams {
            link_loss_s: self.params.link_loss_s,
            link_loss_action: FailsafeAction::from_link_loss_param(self.params.link_loss_action),
            fence_action: FailsafeAction::from_fence_param(self.params.fence_action),
            fence_max_horizontal_m: self.params.fence_max_horizontal_m,
            fence_max_vertical_m: self.params.fence_max_vertical_m,
        };
        let input = failsafe::FailsafeInput {
            t_s: self.t_s,
            in_air,
            pos_ned_m: nav.pos_ned_m,
            home_ned_m: self.home.map(|h| h.ned),
            gcs_silence_s: self.gcs_silence_s,
            fence,
        };
        let events = self.failsafes.check(&p, &input);
        for ev in events {
            let sev = if ev.active {
                Severity::Critical
            } else {
                Severity::Info
            };
            self.text(sev, ev.text.clone());
            if ev.active {
                let outcome = match ev.action {
                    // Already in Hold (a reposition flies in Hold): stop the move here.
                    FailsafeAction::Hold if self.mode == FlightMode::Hold => {
                        self.activity = Activity::Hold(self.hold_position());
                        None
                    }
                    FailsafeAction::Hold => Some(self.switch_mode(FlightMode::Hold)),
                    FailsafeAction::Return => match self.switch_mode(FlightMode::Return) {
                        CommandOutcome::Accepted => Some(CommandOutcome::Accepted),
                        _ => Some(self.switch_mode(FlightMode::Land)),
                    },
                    FailsafeAction::Land => Some(self.switch_mode(FlightMode::Land)),
                    FailsafeAction::None | FailsafeAction::Warn => None,
                };
                if let Some(CommandOutcome::Denied(w) | CommandOutcome::Failed(w)) = outcome {
                    self.text(Severity::Critical, format!("Failsafe action failed: {w}"));
                }
            }
            self.events.push(VehicleEvent::Failsafe(ev));
        }
    }

    pub fn params(&self) -> &NavParams {
        &self.params
    }

    pub fn set_params(&mut self, p: NavParams) {
        self.params = p;
    }

    pub fn mode(&self) -> FlightMode {
        self.mode
    }

    pub fn armed(&self) -> bool {
        self.armed
    }

    pub fn home(&self) -> Option<&Home> {
        self.home.as_ref()
    }

    pub fn landed_state(&self) -> LandedState {
        match self.activity {
            Activity::Ground | Activity::Landed { .. } => LandedState::OnGround,
            Activity::Takeoff(_) => LandedState::TakingOff,
            Activity::Land(_)
            | Activity::Return(RtlPhase::Land)
            | Activity::Mission(Some(StepExec::Landing))
            | Activity::Mission(Some(StepExec::Return(RtlPhase::Land))) => LandedState::Landing,
            Activity::Mission(Some(StepExec::Takeoff { .. })) => LandedState::TakingOff,
            _ => LandedState::InAir,
        }
    }

    pub fn in_air(&self) -> bool {
        !matches!(self.landed_state(), LandedState::OnGround)
    }

    /// Current mission item, item count and state, for MISSION_CURRENT.
    pub fn mission_status(&self) -> (u16, u16, MissionProgress) {
        let total = self.mission.len() as u16;
        let seq = (self.mission.current() as u16).min(total.saturating_sub(1));
        (seq, total, self.progress)
    }

    pub fn mission_items(&self) -> &[MissionItem] {
        self.mission.items()
    }

    /// The cruise speed in force, m/s.
    pub fn cruise_mps(&self) -> f64 {
        self.cruise_override.unwrap_or(self.params.cruise_mps)
    }

    /// Everything queued since the last call.
    pub fn drain_events(&mut self) -> Vec<VehicleEvent> {
        std::mem::take(&mut self.events)
    }

    fn text(&mut self, sev: Severity, s: impl Into<String>) {
        self.events.push(VehicleEvent::Text(sev, s.into()));
    }

    fn set_mode(&mut self, m: FlightMode) {
        if self.mode != m {
            self.mode = m;
            self.events.push(VehicleEvent::ModeChanged(m));
        }
    }

    fn set_progress(&mut self, p: MissionProgress) {
        if self.progress != p {
            self.progress = p;
            self.events.push(VehicleEvent::MissionCurrent);
        }
    }

    /// A new mission replaced the stored one (a completed upload or a restart's reload).
    pub fn set_mission(&mut self, items: Vec<MissionItem>) {
        let flying_it = matches!(self.activity, Activity::Mission(_));
        self.mission = MissionSequence::new(items);
        self.progress = if self.mission.is_empty() {
            MissionProgress::NoMission
        } else {
            MissionProgress::NotStarted
        };
        self.events.push(VehicleEvent::MissionCurrent);
        if flying_it {
            let p = self.hold_position();
            self.activity = Activity::MissionHold(p);
            self.text(
                Severity::Warning,
                "Mission replaced in flight: holding; start it again",
            );
            self.set_progress(if self.mission.is_empty() {
                MissionProgress::NoMission
            } else {
                MissionProgress::Paused
            });
        }
    }

    fn hold_position(&self) -> Vector3<f64> {
        self.last_setpoint
            .map(|s| s.pos_ned_m)
            .or(self.nav.map(|n| n.pos_ned_m))
            .unwrap_or_else(Vector3::zeros)
    }

    fn current_yaw(&self) -> f64 {
        self.yaw_sp
            .or(self.nav.map(|n| n.attitude.euler_angles().2))
            .unwrap_or(0.0)
    }

    fn set_home_here(&mut self) {
        if let (Some(nav), Some(local)) = (self.nav, self.local) {
            let geo = local.to_geodetic(&nav.pos_ned_m);
            self.home = Some(Home {
                geo,
                ned: nav.pos_ned_m,
            });
            self.events.push(VehicleEvent::HomeSet(geo));
        }
    }

    fn set_home_at(&mut self, geo: Geodetic) {
        if let Some(local) = self.local {
            self.home = Some(Home {
                geo,
                ned: local.to_ned(&geo),
            });
            self.events.push(VehicleEvent::HomeSet(geo));
        }
    }

    /// The mission's positions in the local NED frame, by seq (empty before home is set).
    pub fn mission_waypoints_ned(&self) -> Vec<(u32, Vector3<f64>)> {
        (0..self.mission.len())
            .filter_map(|i| Some((i as u32, self.mission_item_ned(i)?)))
            .collect()
    }

    /// The local NED position of mission item `seq`, where it has one (and home is set).
    pub fn mission_item_ned(&self, seq: usize) -> Option<Vector3<f64>> {
        self.mission_ned(&self.mission.items().get(seq)?.position()?)
    }

    /// NED position of a mission position (relative altitudes refer to home).
    fn mission_ned(&self, p: &MissionPosition) -> Option<Vector3<f64>> {
        let local = self.local?;
        let home = self.home?;
        let alt = match p.alt_frame {
            missions::item::AltFrame::Amsl => p.alt_m,
            _ => home.geo.alt_amsl_m + p.alt_m,
        };
        Some(local.to_ned(&Geodetic {
            lat_deg: p.lat_deg,
            lon_deg: p.lon_deg,
            alt_amsl_m: alt,
        }))
    }

    fn home_z(&self) -> f64 {
        self.home.map_or(0.0, |h| h.ned.z)
    }

    /// Handles a ground-station command.
    pub fn command(&mut self, cmd: VehicleCommand) -> CommandOutcome {
        use CommandOutcome::*;
        match cmd {
            VehicleCommand::Arm { force } => self.arm(force),
            VehicleCommand::Disarm { force } => {
                if !self.armed {
                    return Accepted;
                }
                if self.in_air() && !force {
                    return Denied("Disarming denied: not landed (force with 21196)".into());
                }
                self.disarm(if force {
                    "forced by ground station"
                } else {
                    "by ground station"
                });
                Accepted
            }
            VehicleCommand::SetMode(m) => self.switch_mode(m),
            VehicleCommand::Takeoff { alt_amsl_m } => {
                if !self.armed {
                    return Denied("Takeoff denied: disarmed (arm first)".into());
                }
                let rel = match alt_amsl_m {
                    Some(a) => {
                        let home_alt = self.home.map_or(0.0, |h| h.geo.alt_amsl_m);
                        if a > home_alt {
                            a - home_alt
                        } else {
                            return Denied(format!(
                                "Takeoff denied: altitude {a:.1} m AMSL is not above home ({home_alt:.1} m)"
                            ));
                        }
                    }
                    None => self.params.takeoff_alt_m,
                };
                if matches!(self.activity, Activity::Takeoff(_)) {
                    return Accepted;
                }
                self.start_takeoff(rel);
                self.set_mode(FlightMode::Takeoff);
                Accepted
            }
            VehicleCommand::Land => self.switch_mode(FlightMode::Land),
            VehicleCommand::Return => self.switch_mode(FlightMode::Return),
            VehicleCommand::MissionStart { first } => {
                if self.mission.is_empty() {
                    return Denied("Mission start denied: no mission uploaded".into());
                }
                if let Some(f) = first {
                    if let Err(e) = self.mission.set_current(usize::from(f)) {
                        return Denied(format!("Mission start denied: {e}"));
                    }
                    self.events.push(VehicleEvent::MissionCurrent);
                }
                self.switch_mode(FlightMode::Mission)
            }
            VehicleCommand::Reposition {
                lat_lon,
                alt_amsl_m,
                yaw_rad,
            } => {
                if !self.in_air() {
                    return Denied("Reposition denied: not flying".into());
                }
                let (Some(local), Some(nav)) = (self.local, self.nav) else {
                    return TemporarilyRejected("Reposition: no position estimate".into());
                };
                let here = local.to_geodetic(&self.hold_position());
                let target = Geodetic {
                    lat_deg: lat_lon.map_or(here.lat_deg, |l| l.0),
                    lon_deg: lat_lon.map_or(here.lon_deg, |l| l.1),
                    alt_amsl_m: alt_amsl_m.unwrap_or(here.alt_amsl_m),
                };
                let to = local.to_ned(&target);
                let yaw = yaw_rad.unwrap_or_else(|| self.current_yaw());
                let from = self.hold_position();
                let _ = nav;
                self.activity = Activity::Goto(Goto {
                    mv: Move::new(from, to, self.t_s, &self.params, self.cruise_mps(), yaw),
                    radius_m: self.params.acceptance_radius_m,
                    arrived_s: None,
                });
                self.set_mode(FlightMode::Hold);
                Accepted
            }
            VehicleCommand::ChangeSpeed(v) => {
                match v {
                    Some(v) if !(v.is_finite() && v > 0.0 && v <= 20.0) => {
                        return Denied(format!("Speed {v} m/s is out of range (0, 20]"))
                    }
                    _ => self.cruise_override = v,
                }
                Accepted
            }
            VehicleCommand::SetHome(g) => {
                match g {
                    None => self.set_home_here(),
                    Some(g) => self.set_home_at(g),
                }
                if self.home.is_none() {
                    return TemporarilyRejected("Home not set: no position estimate yet".into());
                }
                Accepted
            }
            VehicleCommand::SetMissionCurrent(seq) => {
                match self.mission.set_current(usize::from(seq)) {
                    Ok(()) => {
                        self.events.push(VehicleEvent::MissionCurrent);
                        if let Activity::Mission(_) = self.activity {
                            self.activity = Activity::Mission(None);
                        }
                        if self.progress == MissionProgress::Complete {
                            self.set_progress(MissionProgress::NotStarted);
                        }
                        Accepted
                    }
                    Err(e) => Denied(format!("Set current denied: {e}")),
                }
            }
        }
    }

    fn arm(&mut self, force: bool) -> CommandOutcome {
        if self.armed {
            return CommandOutcome::Accepted;
        }
        if !force {
            if let Some(why) = &self.prearm_failure {
                return CommandOutcome::Denied(format!("Arming denied: {why}"));
            }
        }
        if self.nav.is_none() {
            return CommandOutcome::TemporarilyRejected(
                "Arming denied: no navigation state".into(),
            );
        }
        self.armed = true;
        self.armed_at_s = self.t_s;
        self.set_home_here();
        self.events.push(VehicleEvent::Armed);
        self.text(Severity::Info, "Armed");
        self.activity = Activity::Ground;
        // A mode selected while disarmed starts now.
        match self.mode {
            FlightMode::Takeoff => self.start_takeoff(self.params.takeoff_alt_m),
            FlightMode::Mission => {
                let _ = self.start_mission();
            }
            _ => {}
        }
        CommandOutcome::Accepted
    }

    fn disarm(&mut self, why: &str) {
        self.armed = false;
        self.activity = Activity::Ground;
        self.last_setpoint = None;
        self.yaw_sp = None;
        self.events.push(VehicleEvent::Disarmed(why.to_string()));
        self.text(Severity::Info, format!("Disarmed ({why})"));
        if self.mode != FlightMode::Mission {
            self.set_mode(FlightMode::Hold);
        }
    }

    fn switch_mode(&mut self, m: FlightMode) -> CommandOutcome {
        use CommandOutcome::*;
        if m == self.mode && self.armed {
            // Idempotent (MAVSDK resends). A mission that completed may be restarted from
            // MISSION_SET_CURRENT only.
            return Accepted;
        }
        match m {
            FlightMode::Hold => {
                match self.activity {
                    Activity::Ground | Activity::Landed { .. } => {}
                    Activity::Mission(_) => {
                        self.activity = Activity::MissionHold(self.hold_position());
                        self.set_progress(MissionProgress::Paused);
                    }
                    _ => self.activity = Activity::Hold(self.hold_position()),
                }
                self.set_mode(m);
            }
            FlightMode::Takeoff => {
                if self.armed && !self.in_air() {
                    self.start_takeoff(self.params.takeoff_alt_m);
                } else if self.in_air() {
                    self.activity = Activity::Hold(self.hold_position());
                }
                self.set_mode(m);
            }
            FlightMode::Mission => {
                if self.mission.is_empty() {
                    return Denied("Mission mode denied: no mission uploaded".into());
                }
                self.set_mode(m);
                if self.armed {
                    if let Err(e) = self.start_mission() {
                        return Denied(e);
                    }
                } else {
                    self.text(Severity::Info, "Mission mode: arm to start");
                }
            }
            FlightMode::Return => {
                if !self.in_air() {
                    return Denied("Return denied: not flying".into());
                }
                if self.home.is_none() {
                    return Denied("Return denied: no home position".into());
                }
                self.activity = Activity::Return(self.start_rtl());
                self.set_mode(m);
            }
            FlightMode::Land => {
                if self.in_air() {
                    self.activity = Activity::Land(self.hold_position());
                }
                self.set_mode(m);
            }
        }
        Accepted
    }

    fn start_takeoff(&mut self, rel_alt_m: f64) {
        let pos = self.hold_position();
        let z = self.home_z().min(pos.z) - rel_alt_m;
        let t = Takeoff {
            spool_until_s: if self.in_air() {
                self.t_s
            } else {
                self.t_s + SPOOL_UP_S
            },
            target: Vector3::new(pos.x, pos.y, z),
            climb: None,
        };
        self.activity = Activity::Takeoff(t);
        self.text(Severity::Info, format!("Taking off to {rel_alt_m:.1} m"));
    }

    fn start_mission(&mut self) -> Result<(), String> {
        if self.mission.finished() {
            self.mission.set_current(0)?;
        }
        self.set_progress(MissionProgress::Active);
        self.events.push(VehicleEvent::MissionCurrent);
        if !self.in_air() && !self.mission.starts_with_takeoff() {
            // As PX4: a mission that does not start with a take-off climbs first.
            let t = {
                self.start_takeoff(self.params.takeoff_alt_m);
                match self.activity {
                    Activity::Takeoff(t) => t,
                    _ => unreachable!("start_takeoff sets a take-off"),
                }
            };
            self.activity = Activity::Mission(Some(StepExec::Takeoff { t, item: None }));
        } else {
            self.activity = Activity::Mission(None);
        }
        self.text(Severity::Info, "Mission started");
        Ok(())
    }

    fn start_rtl(&mut self) -> RtlPhase {
        let from = self.hold_position();
        let z = (self.home_z() - self.params.rtl_return_alt_m).min(from.z);
        let to = Vector3::new(from.x, from.y, z);
        self.text(Severity::Info, "Returning to launch");
        RtlPhase::Climb(Move::new(
            from,
            to,
            self.t_s,
            &self.params,
            self.cruise_mps(),
            self.current_yaw(),
        ))
    }
}

/// Inputs of one commander step besides the navigation state.
#[derive(Debug, Clone, Copy)]
pub struct StepContext<'a> {
    pub local: &'a LocalFrame,
    /// Why arming would be refused now (`None` = ready to arm).
    pub prearm_failure: Option<&'a str>,
    /// The land detector confirmed touch-down.
    pub landed: bool,
}

fn wrap_pi(a: f64) -> f64 {
    (a + std::f64::consts::PI).rem_euclid(2.0 * std::f64::consts::PI) - std::f64::consts::PI
}

impl Commander {
    /// One step at `t_s`: returns what the controllers should do.
    pub fn update(&mut self, t_s: f64, nav: &NavState, ctx: &StepContext<'_>) -> Demand {
        let dt = (t_s - self.t_s).clamp(0.0, 0.1);
        self.t_s = t_s;
        self.nav = Some(*nav);
        self.local = Some(*ctx.local);
        if self.fence.is_none() {
            self.fence = Some(failsafe::Fence::new(&self.fence_items, ctx.local));
        }
        self.prearm_failure = ctx.prearm_failure.map(str::to_string);
        if self.home.is_none() && ctx.prearm_failure.is_none() {
            self.set_home_here();
        }
        if !self.armed {
            return Demand::Off;
        }
        self.run_failsafes(nav);
        let out = self.fly(t_s, nav, ctx.landed);
        match out {
            None => {
                self.last_setpoint = None;
                if self.armed {
                    Demand::Idle
                } else {
                    Demand::Off
                }
            }
            Some((mut sp, landing)) => {
                // Slew the yaw setpoint.
                let prev = self.yaw_sp.unwrap_or_else(|| nav.attitude.euler_angles().2);
                let err = wrap_pi(sp.yaw_rad - prev);
                let step = YAW_RATE_RADPS * dt;
                let yaw = wrap_pi(prev + err.clamp(-step, step));
                self.yaw_sp = Some(yaw);
                sp.yaw_rad = yaw;
                self.last_setpoint = Some(sp);
                Demand::Fly {
                    setpoint: sp,
                    landing,
                }
            }
        }
    }

    /// The setpoint of the current activity; `None` on the ground.
    fn fly(&mut self, t_s: f64, nav: &NavState, landed: bool) -> Option<(PositionSetpoint, bool)> {
        let hold = |p: Vector3<f64>, yaw: f64| Some((PositionSetpoint::hold(p, yaw), false));
        let yaw = self.current_yaw();
        match self.activity {
            Activity::Ground => {
                let limit = self.params.disarm_preflight_s;
                if limit > 0.0 && t_s - self.armed_at_s >= limit {
                    self.disarm("no take-off after arming");
                }
                None
            }
            Activity::Landed { since_s } => {
                if t_s - since_s >= self.params.disarm_land_s {
                    self.disarm("landed");
                }
                None
            }
            Activity::Takeoff(mut t) => {
                let (sp, done) = self.takeoff_setpoint(&mut t, t_s, nav);
                self.activity = Activity::Takeoff(t);
                if done {
                    self.activity = Activity::Hold(t.target);
                    self.text(Severity::Info, "Takeoff complete: holding");
                    self.set_mode(FlightMode::Hold);
                }
                Some((sp, false))
            }
            Activity::Hold(p) | Activity::MissionHold(p) => hold(p, yaw),
            Activity::Goto(mut g) => {
                let sp = g.mv.setpoint(t_s);
                g.arrived(t_s, nav);
                self.activity = Activity::Goto(g);
                Some((sp, false))
            }
            Activity::Land(p) => {
                if landed {
                    self.touchdown(t_s);
                    return None;
                }
                Some((self.land_setpoint(p, yaw, nav), true))
            }
            Activity::Return(phase) => match self.rtl(phase, t_s, nav, landed) {
                Ok((phase, out)) => {
                    self.activity = Activity::Return(phase);
                    Some(out)
                }
                Err(()) => {
                    self.touchdown(t_s);
                    None
                }
            },
            Activity::Mission(exec) => self.fly_mission(exec, t_s, nav, landed),
        }
    }

    fn touchdown(&mut self, t_s: f64) {
        self.activity = Activity::Landed { since_s: t_s };
        self.text(Severity::Info, "Landed");
    }

    fn takeoff_setpoint(
        &self,
        t: &mut Takeoff,
        t_s: f64,
        nav: &NavState,
    ) -> (PositionSetpoint, bool) {
        let yaw = self.current_yaw();
        if t_s < t.spool_until_s {
            let mut p = t.target;
            p.z = nav.pos_ned_m.z.max(self.home_z());
            return (PositionSetpoint::hold(p, yaw), false);
        }
        let climb = *t.climb.get_or_insert_with(|| {
            let mut from = t.target;
            from.z = self
                .last_setpoint
                .map_or(nav.pos_ned_m.z, |s| s.pos_ned_m.z)
                .max(nav.pos_ned_m.z.min(self.home_z()));
            let mut p = self.params;
            p.max_climb_mps = p.takeoff_speed_mps;
            Move::new(from, t.target, t_s, &p, self.cruise_mps(), yaw)
        });
        let mut sp = climb.setpoint(t_s);
        sp.yaw_rad = yaw;
        let done = climb.done(t_s) && (nav.pos_ned_m.z - t.target.z).abs() < 0.5;
        (sp, done)
    }

    fn land_setpoint(&self, p: Vector3<f64>, yaw: f64, nav: &NavState) -> PositionSetpoint {
        let height = self.home_z() - nav.pos_ned_m.z;
        let speed = if height > LAND_SLOW_HEIGHT_M {
            self.params.max_descent_mps.max(self.params.land_speed_mps)
        } else {
            self.params.land_speed_mps
        };
        let mut sp = PositionSetpoint::hold(Vector3::new(p.x, p.y, nav.pos_ned_m.z), yaw);
        sp.climb_override_mps = Some(speed);
        sp
    }

    /// Steps the return; `Err` when it has landed.
    #[allow(clippy::result_unit_err)]
    fn rtl(
        &mut self,
        phase: RtlPhase,
        t_s: f64,
        nav: &NavState,
        landed: bool,
    ) -> Result<(RtlPhase, (PositionSetpoint, bool)), ()> {
        let home = self.home.map_or(Vector3::zeros(), |h| h.ned);
        match phase {
            RtlPhase::Climb(mv) => {
                if mv.done(t_s) {
                    let to = Vector3::new(home.x, home.y, mv.seg.to.z);
                    let d = to - mv.seg.to;
                    let yaw = if (d.x * d.x + d.y * d.y).sqrt() > 2.0 {
                        d.y.atan2(d.x)
                    } else {
                        self.current_yaw()
                    };
                    let next = RtlPhase::Return(Move::new(
                        mv.seg.to,
                        to,
                        t_s,
                        &self.params,
                        self.cruise_mps(),
                        yaw,
                    ));
                    return self.rtl(next, t_s, nav, landed);
                }
                Ok((phase, (mv.setpoint(t_s), false)))
            }
            RtlPhase::Return(mv) => {
                if mv.done(t_s) {
                    let next = RtlPhase::Wait {
                        since_s: t_s,
                        pos: mv.seg.to,
                    };
                    return self.rtl(next, t_s, nav, landed);
                }
                Ok((phase, (mv.setpoint(t_s), false)))
            }
            RtlPhase::Wait { since_s, pos } => {
                if t_s - since_s >= self.params.rtl_land_delay_s {
                    self.text(Severity::Info, "Landing at home");
                    return self.rtl(RtlPhase::Land, t_s, nav, false);
                }
                Ok((
                    phase,
                    (PositionSetpoint::hold(pos, self.current_yaw()), false),
                ))
            }
            RtlPhase::Land => {
                if landed {
                    return Err(());
                }
                Ok((
                    phase,
                    (self.land_setpoint(home, self.current_yaw(), nav), true),
                ))
            }
        }
    }

    fn apply(&mut self, fx: &[DoEffect]) {
        for e in fx {
            match *e {
                DoEffect::CruiseSpeed(v) => self.cruise_override = v,
                DoEffect::SetHome(None) => self.set_home_here(),
                DoEffect::SetHome(Some(p)) => {
                    let alt = match p.alt_frame {
                        missions::item::AltFrame::Amsl => p.alt_m,
                        _ => self.home.map_or(0.0, |h| h.geo.alt_amsl_m) + p.alt_m,
                    };
                    self.set_home_at(Geodetic {
                        lat_deg: p.lat_deg,
                        lon_deg: p.lon_deg,
                        alt_amsl_m: alt,
                    })
                }
                DoEffect::NotExecuted(cmd, seq) => self.text(
                    Severity::Notice,
                    format!("Mission item {seq}: command {cmd} has no payload here; skipped"),
                ),
            }
        }
    }

    fn begin_step(&mut self, step: NavStep, t_s: f64, nav: &NavState) -> StepExec {
        let from = self.hold_position();
        let cruise = self.cruise_mps();
        match step {
            NavStep::Takeoff { seq, alt, yaw_deg } => {
                let rel = match alt {
                    Altitude::RelativeHome(a) => a,
                    Altitude::Amsl(a) => a - self.home.map_or(0.0, |h| h.geo.alt_amsl_m),
                };
                let in_air = self.in_air_now(nav);
                let target_z = self.home_z() - rel.max(0.5);
                let target = Vector3::new(
                    from.x,
                    from.y,
                    target_z.min(if in_air { from.z } else { target_z }),
                );
                if let Some(y) = yaw_deg {
                    self.yaw_sp = Some(y.to_radians());
                }
                StepExec::Takeoff {
                    t: Takeoff {
                        spool_until_s: if in_air { t_s } else { t_s + SPOOL_UP_S },
                        target,
                        climb: None,
                    },
                    item: Some(seq),
                }
            }
            NavStep::Waypoint {
                loiter: Loiter::No,
                yaw_deg: None,
                ..
            } if self.start_path(from).is_some() => StepExec::Path,
            NavStep::Waypoint {
                position,
                acceptance_radius_m,
                yaw_deg,
                ..
            } => {
                let to = self.mission_ned(&position).unwrap_or(from);
                let d = to - from;
                let yaw = match yaw_deg {
                    Some(y) => y.to_radians(),
                    None if self.params.yaw_to_waypoint && (d.x * d.x + d.y * d.y).sqrt() > 2.0 => {
                        d.y.atan2(d.x)
                    }
                    None => self.current_yaw(),
                };
                StepExec::Goto {
                    goto: Goto {
                        mv: Move::new(from, to, t_s, &self.params, cruise, yaw),
                        radius_m: acceptance_radius_m.unwrap_or(self.params.acceptance_radius_m),
                        arrived_s: None,
                    },
                    step,
                }
            }
            NavStep::Delay { seconds, .. } => StepExec::Delay {
                until_s: t_s + seconds.max(0.0),
                pos: from,
            },
            NavStep::Land { lat_lon, .. } => {
                let to = lat_lon
                    .and_then(|ll| {
                        self.mission_ned(&MissionPosition::relative_home(
                            ll.lat_deg, ll.lon_deg, 0.0,
                        ))
                    })
                    .map_or(from, |p| Vector3::new(p.x, p.y, from.z));
                StepExec::LandAt(Move::new(
                    from,
                    to,
                    t_s,
                    &self.params,
                    cruise,
                    self.current_yaw(),
                ))
            }
            NavStep::Return { .. } => StepExec::Return(self.start_rtl()),
        }
    }

    /// Builds the path follower for the waypoint run at the current item; `None` when it
    /// cannot (no home, no run, or the follower refused the legs: then the waypoint is flown as
    /// a single move).
    fn start_path(&mut self, from: Vector3<f64>) -> Option<()> {
        let run = self.mission.waypoint_run(64);
        if run.is_empty() {
            return None;
        }
        let mut legs = Vec::with_capacity(run.len());
        for w in &run {
            legs.push(Waypoint {
                pos_ned_m: self.mission_ned(&w.position)?,
                acceptance_radius_m: w
                    .acceptance_radius_m
                    .unwrap_or(self.params.acceptance_radius_m)
                    .max(0.1),
                speed_mps: w.speed_mps.or(self.cruise_override),
            });
        }
        let params = GuidanceParams {
            switching: if self.params.fly_over {
                WaypointSwitch::FlyOver
            } else {
                WaypointSwitch::FlyBy
            },
            trajectory: if self.params.min_jerk {
                TrajectoryKind::MinJerk
            } else {
                TrajectoryKind::ConstantVelocity
            },
            cruise_speed_mps: self.cruise_mps(),
            max_climb_mps: self.params.max_climb_mps,
            max_descent_mps: self.params.max_descent_mps,
            ..GuidanceParams::default()
        };
        let mut follower = PathFollower::new(params).ok()?;
        follower.set_legs(&legs, from).ok()?;
        let last = run.last().expect("non-empty");
        self.path = Some(PathRun {
            follower,
            seqs: run.iter().map(|w| w.seq).collect(),
            speeds: run.iter().map(|w| w.speed_mps).collect(),
            last_hold_s: last.hold_s,
            last_pos: legs.last().expect("non-empty").pos_ned_m,
        });
        Some(())
    }

    /// The latest cross-track deviation while flying a waypoint run.
    pub fn cross_track(&self) -> Option<&CrossTrack> {
        // Only while a waypoint run is flown (a paused or abandoned run keeps its last value).
        match self.activity {
            Activity::Mission(Some(StepExec::Path)) => self.cross_track.as_ref(),
            _ => None,
        }
    }

    /// Distance of `pos` from the waypoint run being flown (to score the true position).
    pub fn path_deviation_m(&self, pos: &Vector3<f64>) -> Option<f64> {
        match self.activity {
            Activity::Mission(Some(StepExec::Path)) => {
                self.path.as_ref().map(|p| p.follower.path_deviation_m(pos))
            }
            _ => None,
        }
    }

    fn in_air_now(&self, nav: &NavState) -> bool {
        self.home_z() - nav.pos_ned_m.z > 0.5
    }

    fn reached(&mut self, seq: u16) {
        self.events.push(VehicleEvent::ItemReached(seq));
    }

    fn fly_mission(
        &mut self,
        mut exec: Option<StepExec>,
        t_s: f64,
        nav: &NavState,
        landed: bool,
    ) -> Option<(PositionSetpoint, bool)> {
        // Several steps may end in one call (DO items, zero-length moves); bounded.
        for _ in 0..16 {
            let Some(step) = exec else {
                let mut fx = Vec::new();
                let next = self.mission.next_step(&mut fx);
                self.apply(&fx);
                self.events.push(VehicleEvent::MissionCurrent);
                match next {
                    Some(s) => {
                        exec = Some(self.begin_step(s, t_s, nav));
                        continue;
                    }
                    None => {
                        self.set_progress(MissionProgress::Complete);
                        self.text(Severity::Info, "Mission finished: holding");
                        let p = self.hold_position();
                        self.activity = Activity::MissionHold(p);
                        return Some((PositionSetpoint::hold(p, self.current_yaw()), false));
                    }
                }
            };
            match step {
                StepExec::Takeoff { mut t, item } => {
                    let (sp, done) = self.takeoff_setpoint(&mut t, t_s, nav);
                    if !done {
                        self.activity = Activity::Mission(Some(StepExec::Takeoff { t, item }));
                        return Some((sp, false));
                    }
                    self.last_setpoint = Some(PositionSetpoint::hold(t.target, sp.yaw_rad));
                    if let Some(seq) = item {
                        self.reached(seq);
                        self.mission.complete();
                    }
                    exec = None;
                }
                StepExec::Goto { mut goto, step } => {
                    let sp = goto.mv.setpoint(t_s);
                    let was_arrived = goto.arrived_s.is_some();
                    let since = goto.arrived(t_s, nav);
                    let seq = step.seq();
                    if since.is_some() && !was_arrived {
                        self.reached(seq);
                    }
                    let wait = match step {
                        NavStep::Waypoint { hold_s, loiter, .. } => match loiter {
                            Loiter::No => Some(hold_s.max(0.0)),
                            Loiter::Time(s) => Some(s.max(0.0)),
                            Loiter::Unlimited => None,
                        },
                        _ => Some(0.0),
                    };
                    match (since, wait) {
                        (Some(s), Some(w)) if s >= w => {
                            self.last_setpoint =
                                Some(PositionSetpoint::hold(goto.mv.seg.to, sp.yaw_rad));
                            self.mission.complete();
                            exec = None;
                        }
                        _ => {
                            self.activity = Activity::Mission(Some(StepExec::Goto { goto, step }));
                            return Some((sp, false));
                        }
                    }
                }
                StepExec::Path => {
                    let Some(run) = self.path.as_mut() else {
                        exec = None;
                        continue;
                    };
                    let g = run.follower.update(t_s, nav);
                    let target = g.target.unwrap_or(0).min(run.seqs.len() - 1);
                    let wp = run.follower.waypoints()[target].pos_ned_m;
                    let leg = run.follower.tracks().get(target).copied();
                    self.cross_track = Some(CrossTrack {
                        dz_m: g.cross_track_m,
                        path_deviation_m: run.follower.path_deviation_m(&nav.pos_ned_m),
                        wp_distance_m: (wp - nav.pos_ned_m).norm(),
                        target_seq: run.seqs[target],
                        from_seq: run.seqs[target.saturating_sub(1)],
                        leg_from_ned_m: leg.map_or(wp, |l| l.from_ned_m),
                        leg_to_ned_m: leg.map_or(wp, |l| l.to_ned_m),
                        vertical_m: g.vertical_m,
                        along_track_m: g.along_track_m,
                    });
                    let mut reached = None;
                    let mut speed = None;
                    if let Some(i) = g.reached {
                        reached = Some(run.seqs[i]);
                        speed = run.speeds.get(i + 1).copied().flatten();
                    }
                    let finished = g.finished;
                    let (hold_s, last_pos) = (run.last_hold_s, run.last_pos);
                    if let Some(seq) = reached {
                        self.reached(seq);
                        self.mission.advance_past(seq);
                        self.events.push(VehicleEvent::MissionCurrent);
                        if speed.is_some() {
                            self.cruise_override = speed;
                        }
                    }
                    if finished {
                        self.path = None;
                        self.cross_track = None;
                        self.last_setpoint =
                            Some(PositionSetpoint::hold(last_pos, g.setpoint.yaw_rad));
                        exec = (hold_s > 0.0).then_some(StepExec::HoldThere {
                            until_s: t_s + hold_s,
                            pos: last_pos,
                        });
                        continue;
                    }
                    self.activity = Activity::Mission(Some(StepExec::Path));
                    return Some((g.setpoint, false));
                }
                StepExec::HoldThere { until_s, pos } => {
                    if t_s >= until_s {
                        exec = None;
                        continue;
                    }
                    self.activity = Activity::Mission(Some(step));
                    return Some((PositionSetpoint::hold(pos, self.current_yaw()), false));
                }
                StepExec::Delay { until_s, pos } => {
                    if t_s >= until_s {
                        let seq = self.mission.complete();
                        self.reached(seq);
                        exec = None;
                        continue;
                    }
                    self.activity = Activity::Mission(Some(step));
                    return Some((PositionSetpoint::hold(pos, self.current_yaw()), false));
                }
                StepExec::LandAt(mv) => {
                    if mv.done(t_s) {
                        self.last_setpoint = Some(PositionSetpoint::hold(mv.seg.to, mv.yaw_rad));
                        exec = Some(StepExec::Landing);
                        continue;
                    }
                    self.activity = Activity::Mission(Some(step));
                    return Some((mv.setpoint(t_s), false));
                }
                StepExec::Landing => {
                    if landed {
                        self.mission_landed(t_s);
                        return None;
                    }
                    self.activity = Activity::Mission(Some(step));
                    let p = self.hold_position();
                    return Some((self.land_setpoint(p, self.current_yaw(), nav), true));
                }
                StepExec::Return(phase) => match self.rtl(phase, t_s, nav, landed) {
                    Ok((phase, out)) => {
                        self.activity = Activity::Mission(Some(StepExec::Return(phase)));
                        return Some(out);
                    }
                    Err(()) => {
                        self.mission_landed(t_s);
                        return None;
                    }
                },
            }
        }
        self.activity = Activity::Mission(exec);
        let p = self.hold_position();
        Some((PositionSetpoint::hold(p, self.current_yaw()), false))
    }

    /// A LAND or RTL item touched down: the item is reached and the mission is over.
    fn mission_landed(&mut self, t_s: f64) {
        let seq = self.mission.complete();
        self.reached(seq);
        // Anything after a landing is not flown.
        let _ = self
            .mission
            .set_current(self.mission.len().saturating_sub(1));
        self.mission.complete();
        self.set_progress(MissionProgress::Complete);
        self.events.push(VehicleEvent::MissionCurrent);
        self.text(Severity::Info, "Mission finished: landed");
        self.touchdown(t_s);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::UnitQuaternion;

    const HOME: Geodetic = Geodetic {
        lat_deg: 47.397742,
        lon_deg: 8.545594,
        alt_amsl_m: 488.0,
    };

    /// A vehicle that is exactly where the commander asks (landing: sinks at the commanded
    /// rate until the ground at z = 0).
    struct Rig {
        c: Commander,
        local: LocalFrame,
        pos: Vector3<f64>,
        t: f64,
        landing_on_ground: bool,
    }

    impl Rig {
        fn new() -> Self {
            Self {
                c: Commander::new(NavParams::default()),
                local: LocalFrame::new(HOME),
                pos: Vector3::zeros(),
                t: 0.0,
                landing_on_ground: false,
            }
        }

        fn step(&mut self, dt: f64) -> Demand {
            self.t += dt;
            let nav = NavState {
                time_us: (self.t * 1e6) as u64,
                pos_ned_m: self.pos,
                vel_ned_mps: Vector3::zeros(),
                attitude: UnitQuaternion::identity(),
                rates_frd_radps: Vector3::zeros(),
            };
            let d = self.c.update(
                self.t,
                &nav,
                &StepContext {
                    local: &self.local,
                    prearm_failure: None,
                    landed: self.landing_on_ground,
                },
            );
            match d {
                Demand::Fly { setpoint, landing } => {
                    if let Some(v) = setpoint.climb_override_mps {
                        self.pos.x = setpoint.pos_ned_m.x;
                        self.pos.y = setpoint.pos_ned_m.y;
                        self.pos.z = (self.pos.z + v * dt).min(0.0);
                    } else {
                        self.pos = setpoint.pos_ned_m;
                    }
                    self.landing_on_ground = landing && self.pos.z >= -1e-9;
                }
                _ => self.landing_on_ground = false,
            }
            d
        }

        /// Steps until `f` holds; panics after `limit_s`.
        fn until(&mut self, limit_s: f64, what: &str, f: impl Fn(&Self) -> bool) {
            let end = self.t + limit_s;
            while !f(self) {
                assert!(
                    self.t < end,
                    "{what}: not within {limit_s} s (pos {:?}, mode {})",
                    self.pos,
                    self.c.mode()
                );
                self.step(0.02);
            }
        }

        /// DO_REPOSITION to `ned` (horizontal; altitude kept).
        fn reposition(&mut self, ned: &Vector3<f64>) -> CommandOutcome {
            let g = self.local.to_geodetic(ned);
            self.c.command(VehicleCommand::Reposition {
                lat_lon: Some((g.lat_deg, g.lon_deg)),
                alt_amsl_m: None,
                yaw_rad: None,
            })
        }

        fn texts(&mut self) -> Vec<String> {
            self.c
                .drain_events()
                .into_iter()
                .filter_map(|e| match e {
                    VehicleEvent::Text(_, t) => Some(t),
                    _ => None,
                })
                .collect()
        }
    }

    fn wp(local: &LocalFrame, n: f64, e: f64, alt: f64) -> MissionItem {
        let g = local.to_geodetic(&Vector3::new(n, e, 0.0));
        MissionItem::NavWaypoint {
            position: MissionPosition::relative_home(g.lat_deg, g.lon_deg, alt),
            hold_s: 0.0,
            acceptance_radius_m: Some(1.0),
            pass_radius_m: 0.0,
            yaw_deg: None,
        }
    }

    #[test]
    fn return_climbs_to_rtl_return_alt_flies_home_lands_and_disarms() {
        let mut r = Rig::new();
        r.step(0.02);
        assert_eq!(
            r.c.command(VehicleCommand::Arm { force: false }),
            CommandOutcome::Accepted
        );
        r.c.command(VehicleCommand::Takeoff { alt_amsl_m: None });
        r.until(30.0, "takeoff", |r| {
            r.c.mode() == FlightMode::Hold && r.c.in_air()
        });
        assert!((r.pos.z + NavParams::default().takeoff_alt_m).abs() < 0.01);
        // Move away, then return.
        let away = HOME_OFFSET;
        r.reposition(&away);
        r.until(30.0, "reposition", |r| {
            (r.pos - Vector3::new(away.x, away.y, r.pos.z)).norm() < 0.01
        });
        assert_eq!(
            r.c.command(VehicleCommand::Return),
            CommandOutcome::Accepted
        );
        let rtl_alt = NavParams::default().rtl_return_alt_m;
        // Climb first, above the start point: horizontal position unchanged until at altitude.
        r.until(30.0, "climb", |r| r.pos.z <= -rtl_alt + 0.01);
        assert!((r.pos.x - away.x).abs() < 0.01 && (r.pos.y - away.y).abs() < 0.01);
        r.until(60.0, "return", |r| {
            r.pos.x.abs() < 0.01 && r.pos.y.abs() < 0.01
        });
        assert!(
            (r.pos.z + rtl_alt).abs() < 0.01,
            "returns at RTL_RETURN_ALT"
        );
        r.until(120.0, "landing", |r| {
            r.c.landed_state() == LandedState::OnGround
        });
        assert!(r.c.armed(), "motors idle until COM_DISARM_LAND");
        r.until(5.0, "auto-disarm", |r| !r.c.armed());
        let texts = r.texts();
        assert!(
            texts.iter().any(|t| t.contains("Disarmed (landed)")),
            "{texts:?}"
        );
    }

    const HOME_OFFSET: Vector3<f64> = Vector3::new(20.0, 10.0, 0.0);

    fn airborne_rig(params: NavParams) -> Rig {
        let mut r = Rig::new();
        r.c.set_params(params);
        r.step(0.02);
        r.c.command(VehicleCommand::Arm { force: false });
        r.c.command(VehicleCommand::Takeoff { alt_amsl_m: None });
        r.until(30.0, "takeoff", |r| {
            r.c.mode() == FlightMode::Hold && r.c.in_air()
        });
        r
    }

    fn failsafes(r: &mut Rig) -> Vec<FailsafeEvent> {
        r.c.drain_events()
            .into_iter()
            .filter_map(|e| match e {
                VehicleEvent::Failsafe(f) => Some(f),
                _ => None,
            })
            .collect()
    }

    #[test]
    fn a_geofence_breach_switches_to_return_once_and_says_why() {
        let params = NavParams {
            fence_max_horizontal_m: 15.0,
            fence_action: 3,
            ..NavParams::default()
        };
        let mut r = airborne_rig(params);
        r.c.drain_events();
        r.reposition(&HOME_OFFSET);
        r.until(30.0, "breach", |r| r.c.mode() == FlightMode::Return);
        let horizontal = Vector3::new(r.pos.x, r.pos.y, 0.0).norm();
        assert!(
            (15.0..15.5).contains(&horizontal),
            "breached at {horizontal} m"
        );
        let f = failsafes(&mut r);
        assert_eq!(f.len(), 1, "{f:?}");
        assert_eq!(
            (f[0].kind, f[0].action, f[0].active),
            ("geofence", FailsafeAction::Return, true)
        );
        assert!(f[0].text.contains("GF_MAX_HOR_DIST 15 m"), "{}", f[0].text);
        // It flies home (back inside: cleared, once) and lands.
        r.until(120.0, "landed", |r| !r.c.armed());
        let f = failsafes(&mut r);
        assert_eq!(f.len(), 1, "{f:?}");
        assert!(!f[0].active);
        assert!(r.pos.x.abs() < 0.01 && r.pos.y.abs() < 0.01);
    }

    #[test]
    fn a_fence_polygon_from_the_plan_holds_the_vehicle_at_the_edge() {
        let params = NavParams {
            fence_action: 2,
            ..NavParams::default()
        };
        let mut r = airborne_rig(params);
        let corner = |n: f64, e: f64| {
            let g = r.local.to_geodetic(&Vector3::new(n, e, 0.0));
            missions::item::FenceItem::PolygonVertex {
                zone: missions::item::FenceZone::Inclusion { group: 0 },
                vertex_count: 4,
                position: missions::item::LatLon {
                    lat_deg: g.lat_deg,
                    lon_deg: g.lon_deg,
                },
            }
        };
        let fence = vec![
            corner(-10.0, -10.0),
            corner(-10.0, 10.0),
            corner(10.0, 10.0),
            corner(10.0, -10.0),
        ];
        r.c.set_fence(fence);
        r.c.drain_events();
        r.reposition(&HOME_OFFSET);
        // (A reposition flies in Hold mode, as PX4's: the breach ends the move.)
        r.until(30.0, "breach", |r| r.c.failsafes_active().1);
        let f = failsafes(&mut r);
        assert_eq!(
            (f[0].kind, f[0].action),
            ("geofence", FailsafeAction::Hold),
            "{f:?}"
        );
        let edge = r.pos;
        assert!(edge.x > 10.0 && edge.x < 10.5, "breached at {edge:?}");
        r.step(5.0);
        r.until(10.0, "stopped", |r| (r.pos - edge).norm() < 0.5);
        assert_eq!(r.c.mode(), FlightMode::Hold);
    }

    #[test]
    fn losing_the_ground_station_lands_when_nav_dll_act_says_so() {
        let params = NavParams {
            link_loss_action: 3,
            ..NavParams::default()
        };
        let mut r = airborne_rig(params);
        r.c.set_gcs_silence(Some(2.0));
        r.step(0.02);
        assert_eq!(r.c.mode(), FlightMode::Hold, "2 s is no loss");
        r.c.set_gcs_silence(Some(10.5));
        r.step(0.02);
        assert_eq!(r.c.mode(), FlightMode::Land);
        assert!(r.texts().iter().any(|t| t.contains("no ground station")));
        r.c.set_gcs_silence(Some(0.1));
        r.step(0.02);
        assert_eq!(
            r.c.mode(),
            FlightMode::Land,
            "stays landing; the pilot takes over"
        );
        r.until(60.0, "landed", |r| !r.c.armed());
    }

    #[test]
    fn a_mission_without_takeoff_climbs_first_pauses_resumes_and_reports_each_item_once() {
        let mut r = Rig::new();
        r.step(0.02);
        let l = r.local;
        r.c.set_mission(vec![
            wp(&l, 10.0, 0.0, 5.0),
            wp(&l, 10.0, 10.0, 5.0),
            wp(&l, 0.0, 10.0, 5.0),
            MissionItem::NavReturnToLaunch,
        ]);
        assert_eq!(
            r.c.command(VehicleCommand::SetMode(FlightMode::Mission)),
            CommandOutcome::Accepted
        );
        r.c.command(VehicleCommand::Arm { force: false });
        r.until(30.0, "initial climb", |r| {
            r.pos.z <= -NavParams::default().takeoff_alt_m + 0.01
        });
        let mut reached = Vec::new();
        let collect = |r: &mut Rig, reached: &mut Vec<u16>| {
            for e in r.c.drain_events() {
                if let VehicleEvent::ItemReached(s) = e {
                    reached.push(s);
                }
            }
        };
        r.until(60.0, "first waypoint", |r| r.c.mission_status().0 >= 1);
        collect(&mut r, &mut reached);
        // Pause: the vehicle holds where it is.
        r.c.command(VehicleCommand::SetMode(FlightMode::Hold));
        assert_eq!(r.c.mission_status().2, MissionProgress::Paused);
        let held = r.pos;
        for _ in 0..200 {
            r.step(0.02);
        }
        assert!((r.pos - held).norm() < 1e-9, "holds while paused");
        // Resume from the current item.
        r.c.command(VehicleCommand::SetMode(FlightMode::Mission));
        r.until(300.0, "mission end", |r| {
            r.c.mission_status().2 == MissionProgress::Complete
        });
        collect(&mut r, &mut reached);
        assert_eq!(
            reached,
            vec![0, 1, 2, 3],
            "each item reached once, in order"
        );
        r.until(10.0, "disarm after the RTL landing", |r| !r.c.armed());
    }

    #[test]
    fn arming_is_refused_with_the_reason_and_takeoff_needs_arming() {
        let mut r = Rig::new();
        let nav = NavState {
            time_us: 0,
            pos_ned_m: Vector3::zeros(),
            vel_ned_mps: Vector3::zeros(),
            attitude: UnitQuaternion::identity(),
            rates_frd_radps: Vector3::zeros(),
        };
        r.c.update(
            0.0,
            &nav,
            &StepContext {
                local: &r.local,
                prearm_failure: Some("estimator not ready (GPS not healthy)"),
                landed: false,
            },
        );
        match r.c.command(VehicleCommand::Arm { force: false }) {
            CommandOutcome::Denied(why) => assert!(why.contains("GPS"), "{why}"),
            other => panic!("{other:?}"),
        }
        assert!(matches!(
            r.c.command(VehicleCommand::Takeoff { alt_amsl_m: None }),
            CommandOutcome::Denied(_)
        ));
        assert_eq!(
            r.c.command(VehicleCommand::Arm { force: true }),
            CommandOutcome::Accepted
        );
    }
}
