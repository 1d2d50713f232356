//! The plan model: one enum variant per supported MAVLink mission command, and the three lists
//! a vehicle stores (mission, geofence, rally points).
//!
//! Modelled on ArduPilot's `AP_Mission::Mission_Command`: a tagged union whose variants carry
//! typed, unit-suffixed fields instead of seven anonymous params. Conversions to and from the
//! wire (`wire`), QGC `.plan` files (`plan`) and QGC WPL text (`wpl`) all go through these types;
//! a command that has no variant is a typed error, never skipped.
//!
//! Conventions:
//! * Latitude and longitude are WGS-84 degrees (`f64`, exact for `degE7` integers and for the
//!   decimals in files). Altitudes are metres in the frame named by [`AltFrame`], which is kept
//!   so that files round-trip exactly (QGC and MAVProxy files mix relative and AMSL items).
//! * Values MAVLink encodes as NaN ("unset") are `Option`s here.
//! * Parameters that only apply to fixed-wing vehicles (take-off pitch, loiter heading/xtrack
//!   exit) and NAV_LAND's precision-landing mode are read, not modelled, and written as 0.
//! * MAVLink's `autocontinue` is not modelled: every item continues, as in ArduPilot's
//!   `AP_Mission`, which ignores the field (pymavlink scripts often send 0). Items are sent and
//!   written with `autocontinue = 1`.
//! * `DoJump::target_seq` is the 0-based index in [`Plan::mission`], i.e. the wire `seq` of the
//!   target in a PX4-style mission without a home item. The file formats convert their own
//!   numbering (QGC `doJumpId`, WPL line numbers that count the home line) at the edge.

// Legacy camera/gimbal commands (DO_SET_ROI, DO_MOUNT_*) are still what ground stations send.
#![allow(deprecated)]

use link::common::MavCmd;

/// Reference of an altitude.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum AltFrame {
    /// Above mean sea level (MAV_FRAME_GLOBAL / GLOBAL_INT).
    Amsl,
    /// Above the home position (MAV_FRAME_GLOBAL_RELATIVE_ALT / _INT).
    RelativeHome,
    /// Above the terrain under the item (MAV_FRAME_GLOBAL_TERRAIN_ALT / _INT).
    Terrain,
}

/// Coordinate frame of a mission item as a whole.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ItemFrame {
    /// MAV_FRAME_MISSION: the item carries no position; params 5-7 are plain values.
    Mission,
    /// A global frame: params 5/6 are latitude/longitude, param 7 an altitude in this reference.
    Global(AltFrame),
}

/// A horizontal position, WGS-84 degrees.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LatLon {
    pub lat_deg: f64,
    pub lon_deg: f64,
}

/// A 3-D mission position: WGS-84 degrees and an altitude in metres in `alt_frame`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MissionPosition {
    pub lat_deg: f64,
    pub lon_deg: f64,
    pub alt_m: f64,
    pub alt_frame: AltFrame,
}

impl MissionPosition {
    /// A position with its altitude above home (the frame ground stations use by default).
    pub fn relative_home(lat_deg: f64, lon_deg: f64, alt_m: f64) -> Self {
        Self {
            lat_deg,
            lon_deg,
            alt_m,
            alt_frame: AltFrame::RelativeHome,
        }
    }

    /// A position with its altitude above mean sea level.
    pub fn amsl(lat_deg: f64, lon_deg: f64, alt_m: f64) -> Self {
        Self {
            lat_deg,
            lon_deg,
            alt_m,
            alt_frame: AltFrame::Amsl,
        }
    }

    pub fn lat_lon(&self) -> LatLon {
        LatLon {
            lat_deg: self.lat_deg,
            lon_deg: self.lon_deg,
        }
    }
}

/// What DO_CHANGE_SPEED param 1 says the speed applies to (MAVLink `SPEED_TYPE`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum SpeedType {
    Airspeed,
    Groundspeed,
    Climb,
    Descent,
}

/// A DO_CHANGE_SPEED setting: `-1` on the wire is "no change", `-2` "vehicle default".
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ChangeTo {
    NoChange,
    VehicleDefault,
    Value(f64),
}

/// Camera, gimbal and region-of-interest commands: accepted in a mission so that plans made
/// for camera vehicles upload, and reported as not executed when reached (this vehicle has no
/// payload). The wire id is the enum discriminant.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u16)]
pub enum PayloadCommand {
    DoSetRoiLocation = 195,
    DoSetRoiWpnextOffset = 196,
    DoSetRoiNone = 197,
    DoSetRoiSysid = 198,
    DoControlVideo = 200,
    DoSetRoi = 201,
    DoDigicamControl = 203,
    DoMountConfigure = 204,
    DoMountControl = 205,
    DoSetCamTriggDist = 206,
    DoSetCamTriggInterval = 214,
    DoMountControlQuat = 220,
    SetCameraMode = 530,
    SetCameraZoom = 531,
    SetCameraFocus = 532,
    DoGimbalManagerPitchyaw = 1000,
    DoGimbalManagerConfigure = 1001,
    ImageStartCapture = 2000,
    ImageStopCapture = 2001,
    DoTriggerControl = 2003,
    VideoStartCapture = 2500,
    VideoStopCapture = 2501,
}

impl PayloadCommand {
    /// Every accepted payload command.
    pub const ALL: [PayloadCommand; 22] = [
        Self::DoSetRoiLocation,
        Self::DoSetRoiWpnextOffset,
        Self::DoSetRoiNone,
        Self::DoSetRoiSysid,
        Self::DoControlVideo,
        Self::DoSetRoi,
        Self::DoDigicamControl,
        Self::DoMountConfigure,
        Self::DoMountControl,
        Self::DoSetCamTriggDist,
        Self::DoSetCamTriggInterval,
        Self::DoMountControlQuat,
        Self::SetCameraMode,
        Self::SetCameraZoom,
        Self::SetCameraFocus,
        Self::DoGimbalManagerPitchyaw,
        Self::DoGimbalManagerConfigure,
        Self::ImageStartCapture,
        Self::ImageStopCapture,
        Self::DoTriggerControl,
        Self::VideoStartCapture,
        Self::VideoStopCapture,
    ];

    /// The MAV_CMD id.
    pub fn id(self) -> u16 {
        self as u16
    }

    pub fn from_id(id: u16) -> Option<Self> {
        Self::ALL.into_iter().find(|c| c.id() == id)
    }

    pub fn mav_cmd(self) -> MavCmd {
        use MavCmd::*;
        match self {
            Self::DoSetRoiLocation => MAV_CMD_DO_SET_ROI_LOCATION,
            Self::DoSetRoiWpnextOffset => MAV_CMD_DO_SET_ROI_WPNEXT_OFFSET,
            Self::DoSetRoiNone => MAV_CMD_DO_SET_ROI_NONE,
            Self::DoSetRoiSysid => MAV_CMD_DO_SET_ROI_SYSID,
            Self::DoControlVideo => MAV_CMD_DO_CONTROL_VIDEO,
            Self::DoSetRoi => MAV_CMD_DO_SET_ROI,
            Self::DoDigicamControl => MAV_CMD_DO_DIGICAM_CONTROL,
            Self::DoMountConfigure => MAV_CMD_DO_MOUNT_CONFIGURE,
            Self::DoMountControl => MAV_CMD_DO_MOUNT_CONTROL,
            Self::DoSetCamTriggDist => MAV_CMD_DO_SET_CAM_TRIGG_DIST,
            Self::DoSetCamTriggInterval => MAV_CMD_DO_SET_CAM_TRIGG_INTERVAL,
            Self::DoMountControlQuat => MAV_CMD_DO_MOUNT_CONTROL_QUAT,
            Self::SetCameraMode => MAV_CMD_SET_CAMERA_MODE,
            Self::SetCameraZoom => MAV_CMD_SET_CAMERA_ZOOM,
            Self::SetCameraFocus => MAV_CMD_SET_CAMERA_FOCUS,
            Self::DoGimbalManagerPitchyaw => MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW,
            Self::DoGimbalManagerConfigure => MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE,
            Self::ImageStartCapture => MAV_CMD_IMAGE_START_CAPTURE,
            Self::ImageStopCapture => MAV_CMD_IMAGE_STOP_CAPTURE,
            Self::DoTriggerControl => MAV_CMD_DO_TRIGGER_CONTROL,
            Self::VideoStartCapture => MAV_CMD_VIDEO_START_CAPTURE,
            Self::VideoStopCapture => MAV_CMD_VIDEO_STOP_CAPTURE,
        }
    }
}

/// One item of the main mission (MAV_MISSION_TYPE_MISSION).
#[derive(Debug, Clone, PartialEq)]
pub enum MissionItem {
    /// MAV_CMD_NAV_WAYPOINT (16).
    NavWaypoint {
        position: MissionPosition,
        /// p1: time to hold at the waypoint, s (NaN on the wire reads as 0).
        hold_s: f64,
        /// p2: acceptance radius, m; `None` (0 or NaN) uses the vehicle's NAV_ACC_RAD.
        acceptance_radius_m: Option<f64>,
        /// p3: 0 flies through; > 0 passes at this distance (clockwise), < 0 counter-clockwise.
        pass_radius_m: f64,
        /// p4: heading at the waypoint, deg; `None` (NaN) keeps the vehicle's yaw mode.
        yaw_deg: Option<f64>,
    },
    /// MAV_CMD_NAV_LOITER_UNLIM (17): hold at the position until the mission is advanced.
    NavLoiterUnlim {
        position: MissionPosition,
        /// p3: loiter radius for forward-flying vehicles, m (sign = direction).
        radius_m: f64,
        /// p4: heading, deg; `None` (NaN) keeps the vehicle's yaw mode.
        yaw_deg: Option<f64>,
    },
    /// MAV_CMD_NAV_LOITER_TIME (19): hold at the position for `time_s` once reached.
    NavLoiterTime {
        position: MissionPosition,
        /// p1: s.
        time_s: f64,
        /// p3: loiter radius for forward-flying vehicles, m (sign = direction).
        radius_m: f64,
    },
    /// MAV_CMD_NAV_RETURN_TO_LAUNCH (20).
    NavReturnToLaunch,
    /// MAV_CMD_NAV_LAND (21).
    NavLand {
        /// p5/p6; `None` (0/0 or NaN) lands where the vehicle is.
        lat_lon: Option<LatLon>,
        /// p7: ground altitude at the landing point, m in `alt_frame`.
        alt_m: f64,
        alt_frame: AltFrame,
        /// p1: minimum altitude if the landing is aborted, m; `None` (0 or NaN) = vehicle default.
        abort_alt_m: Option<f64>,
        /// p4: heading, deg; `None` (NaN) keeps the vehicle's yaw mode.
        yaw_deg: Option<f64>,
    },
    /// MAV_CMD_NAV_TAKEOFF (22).
    NavTakeoff {
        /// p5/p6; `None` (0/0 or NaN) climbs where the vehicle is.
        lat_lon: Option<LatLon>,
        /// p7: m in `alt_frame`.
        alt_m: f64,
        alt_frame: AltFrame,
        /// p4: heading, deg; `None` (NaN) keeps the current heading.
        yaw_deg: Option<f64>,
    },
    /// MAV_CMD_NAV_DELAY (93) with a relative delay (time-of-day delays are rejected).
    NavDelay { seconds: f64 },
    /// MAV_CMD_DO_JUMP (177).
    DoJump {
        /// p1: index of the target in the mission.
        target_seq: u16,
        /// p2: how many times to jump; -1 jumps forever.
        repeat: i32,
    },
    /// MAV_CMD_DO_CHANGE_SPEED (178).
    DoChangeSpeed {
        speed_type: SpeedType,
        /// p2: m/s.
        speed_mps: ChangeTo,
        /// p3: percent.
        throttle_pct: ChangeTo,
    },
    /// MAV_CMD_DO_SET_HOME (179).
    DoSetHome {
        /// p1 = 1 (`None`): the vehicle's current position; p1 = 0: this position.
        position: Option<MissionPosition>,
    },
    /// A camera/gimbal command, accepted and reported as not executed. Params are kept as
    /// sent (NaN = `None`; p5/p6 in degrees when the frame is global).
    Accepted {
        command: PayloadCommand,
        frame: ItemFrame,
        params: [Option<f64>; 7],
    },
}

impl MissionItem {
    /// NAV_TAKEOFF where the vehicle stands, to `alt_m` in `alt_frame`, keeping its heading.
    pub fn takeoff(alt_m: f64, alt_frame: AltFrame) -> Self {
        Self::NavTakeoff {
            lat_lon: None,
            alt_m,
            alt_frame,
            yaw_deg: None,
        }
    }

    /// NAV_WAYPOINT at `position`, flown through (no pass radius) in the vehicle's yaw mode;
    /// `acceptance_radius_m` `None` uses the vehicle's NAV_ACC_RAD.
    pub fn waypoint(
        position: MissionPosition,
        hold_s: f64,
        acceptance_radius_m: Option<f64>,
    ) -> Self {
        Self::NavWaypoint {
            position,
            hold_s,
            acceptance_radius_m,
            pass_radius_m: 0.0,
            yaw_deg: None,
        }
    }

    /// NAV_LAND where the vehicle is (ground at home's altitude, the vehicle's abort altitude
    /// and yaw mode).
    pub fn land_here() -> Self {
        Self::NavLand {
            lat_lon: None,
            alt_m: 0.0,
            alt_frame: AltFrame::RelativeHome,
            abort_alt_m: None,
            yaw_deg: None,
        }
    }

    /// Whether the item moves the vehicle or waits (a NAV command) rather than acting (DO).
    pub fn is_navigation(&self) -> bool {
        matches!(
            self,
            Self::NavWaypoint { .. }
                | Self::NavLoiterUnlim { .. }
                | Self::NavLoiterTime { .. }
                | Self::NavReturnToLaunch
                | Self::NavLand { .. }
                | Self::NavTakeoff { .. }
                | Self::NavDelay { .. }
        )
    }

    /// The full position the item flies to, where it has one.
    pub fn position(&self) -> Option<MissionPosition> {
        match self {
            Self::NavWaypoint { position, .. }
            | Self::NavLoiterUnlim { position, .. }
            | Self::NavLoiterTime { position, .. } => Some(*position),
            Self::NavLand {
                lat_lon: Some(ll),
                alt_m,
                alt_frame,
                ..
            }
            | Self::NavTakeoff {
                lat_lon: Some(ll),
                alt_m,
                alt_frame,
                ..
            } => Some(MissionPosition {
                lat_deg: ll.lat_deg,
                lon_deg: ll.lon_deg,
                alt_m: *alt_m,
                alt_frame: *alt_frame,
            }),
            _ => None,
        }
    }

    /// The MAV_CMD this item is sent as.
    pub fn mav_cmd(&self) -> MavCmd {
        use MavCmd::*;
        match self {
            Self::NavWaypoint { .. } => MAV_CMD_NAV_WAYPOINT,
            Self::NavLoiterUnlim { .. } => MAV_CMD_NAV_LOITER_UNLIM,
            Self::NavLoiterTime { .. } => MAV_CMD_NAV_LOITER_TIME,
            Self::NavReturnToLaunch => MAV_CMD_NAV_RETURN_TO_LAUNCH,
            Self::NavLand { .. } => MAV_CMD_NAV_LAND,
            Self::NavTakeoff { .. } => MAV_CMD_NAV_TAKEOFF,
            Self::NavDelay { .. } => MAV_CMD_NAV_DELAY,
            Self::DoJump { .. } => MAV_CMD_DO_JUMP,
            Self::DoChangeSpeed { .. } => MAV_CMD_DO_CHANGE_SPEED,
            Self::DoSetHome { .. } => MAV_CMD_DO_SET_HOME,
            Self::Accepted { command, .. } => command.mav_cmd(),
        }
    }

    /// The MAV_CMD id this item is sent as.
    pub fn command_id(&self) -> u16 {
        self.mav_cmd() as u16
    }
}

/// Which side of a fence zone the vehicle must stay on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum FenceZone {
    /// Stay inside. MAVLink inclusion group (p2): the vehicle must be inside all inclusion
    /// zones of one group and inside at least one group. QGC always sends group 0.
    Inclusion { group: u8 },
    /// Stay outside.
    Exclusion,
}

/// One item of the geofence list (MAV_MISSION_TYPE_FENCE). Polygons travel as runs of
/// `vertex_count` consecutive vertex items; [`crate::fence::Geofence`] is the grouped view.
#[derive(Debug, Clone, PartialEq)]
pub enum FenceItem {
    /// MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION (5001) / _EXCLUSION (5002).
    PolygonVertex {
        zone: FenceZone,
        /// p1: vertices in this polygon (the same on each of its items).
        vertex_count: u16,
        position: LatLon,
    },
    /// MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION (5003) / _EXCLUSION (5004).
    Circle {
        zone: FenceZone,
        center: LatLon,
        /// p1: m.
        radius_m: f64,
    },
    /// MAV_CMD_NAV_FENCE_RETURN_POINT (5000): where to go on a breach (at most one).
    ReturnPoint { position: MissionPosition },
}

impl FenceItem {
    pub fn mav_cmd(&self) -> MavCmd {
        use MavCmd::*;
        match self {
            Self::PolygonVertex {
                zone: FenceZone::Inclusion { .. },
                ..
            } => MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
            Self::PolygonVertex {
                zone: FenceZone::Exclusion,
                ..
            } => MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION,
            Self::Circle {
                zone: FenceZone::Inclusion { .. },
                ..
            } => MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION,
            Self::Circle {
                zone: FenceZone::Exclusion,
                ..
            } => MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION,
            Self::ReturnPoint { .. } => MAV_CMD_NAV_FENCE_RETURN_POINT,
        }
    }
}

/// One rally point (MAV_MISSION_TYPE_RALLY, MAV_CMD_NAV_RALLY_POINT 5100): an alternative
/// place to return to instead of home.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RallyPoint {
    pub position: MissionPosition,
}

/// The three lists of the MAVLink mission protocol (`mission_type` 0, 1, 2 on the wire).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum MissionType {
    Mission = 0,
    Fence = 1,
    Rally = 2,
}

impl MissionType {
    pub const ALL: [MissionType; 3] = [Self::Mission, Self::Fence, Self::Rally];

    /// From the wire value; `None` for MAV_MISSION_TYPE_ALL (255, only valid in
    /// MISSION_CLEAR_ALL) and unknown values.
    pub fn from_wire(value: u8) -> Option<Self> {
        Self::ALL.into_iter().find(|t| *t as u8 == value)
    }

    pub fn from_mav(value: link::common::MavMissionType) -> Option<Self> {
        Self::from_wire(value as u8)
    }

    pub fn to_mav(self) -> link::common::MavMissionType {
        use link::common::MavMissionType::*;
        match self {
            Self::Mission => MAV_MISSION_TYPE_MISSION,
            Self::Fence => MAV_MISSION_TYPE_FENCE,
            Self::Rally => MAV_MISSION_TYPE_RALLY,
        }
    }
}

impl std::fmt::Display for MissionType {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::Mission => "mission",
            Self::Fence => "fence",
            Self::Rally => "rally",
        })
    }
}

/// A flight plan: what a vehicle stores and what a `.plan` file holds.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Plan {
    /// The home the plan was made for (QGC's `plannedHomePosition`, a WPL file's line 0). Not
    /// sent to the vehicle; relative altitudes refer to the vehicle's actual home.
    pub planned_home: Option<link::geo::Geodetic>,
    pub mission: Vec<MissionItem>,
    pub fence: Vec<FenceItem>,
    pub rally: Vec<RallyPoint>,
}

/// One of a plan's lists, as a transfer of one `mission_type` delivers it.
#[derive(Debug, Clone, PartialEq)]
pub enum PlanList {
    Mission(Vec<MissionItem>),
    Fence(Vec<FenceItem>),
    Rally(Vec<RallyPoint>),
}

impl PlanList {
    pub fn empty(kind: MissionType) -> Self {
        match kind {
            MissionType::Mission => Self::Mission(Vec::new()),
            MissionType::Fence => Self::Fence(Vec::new()),
            MissionType::Rally => Self::Rally(Vec::new()),
        }
    }

    pub fn mission_type(&self) -> MissionType {
        match self {
            Self::Mission(_) => MissionType::Mission,
            Self::Fence(_) => MissionType::Fence,
            Self::Rally(_) => MissionType::Rally,
        }
    }

    pub fn len(&self) -> usize {
        match self {
            Self::Mission(v) => v.len(),
            Self::Fence(v) => v.len(),
            Self::Rally(v) => v.len(),
        }
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

impl Plan {
    /// Number of items in one list.
    pub fn count(&self, kind: MissionType) -> usize {
        match kind {
            MissionType::Mission => self.mission.len(),
            MissionType::Fence => self.fence.len(),
            MissionType::Rally => self.rally.len(),
        }
    }

    /// A copy of one list.
    pub fn list(&self, kind: MissionType) -> PlanList {
        match kind {
            MissionType::Mission => PlanList::Mission(self.mission.clone()),
            MissionType::Fence => PlanList::Fence(self.fence.clone()),
            MissionType::Rally => PlanList::Rally(self.rally.clone()),
        }
    }

    /// Replaces the list of the same type (a completed upload).
    pub fn replace(&mut self, list: PlanList) {
        match list {
            PlanList::Mission(v) => self.mission = v,
            PlanList::Fence(v) => self.fence = v,
            PlanList::Rally(v) => self.rally = v,
        }
    }

    /// Empties one list (MISSION_CLEAR_ALL for that type).
    pub fn clear(&mut self, kind: MissionType) {
        self.replace(PlanList::empty(kind));
    }
}
