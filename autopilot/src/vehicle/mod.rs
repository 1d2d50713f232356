//! The vehicle's vocabulary, shared by the commander, the flight modes, the ground-station
//! server and the flight log: PX4 flight modes, commands and their outcomes, the events a ground
//! station hears about, the home position, and failsafe actions.

pub mod mode;

use link::geo::Geodetic;
use nalgebra::Vector3;
use serde::Serialize;

pub use mode::FlightMode;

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
    /// A way around known obstacles was planned (for the log, the scene and the report).
    RoutePlanned(PlannedRoute),
    /// Exploring: the online planner planned again (for the log, the scene and the counts).
    Replanned(crate::navigation::planning::explore::Replan),
}

/// A route planned around obstacles: where it starts, its points, what it ends at.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PlannedRoute {
    /// The mission item it ends at (`None`: a reposition or a return).
    pub to_seq: Option<u16>,
    /// The start, then every point flown through, NED from the local origin, m.
    pub points_ned_m: Vec<Vector3<f64>>,
    pub length_m: f64,
    /// Voxels the searches expanded.
    pub nodes_expanded: usize,
    /// The position uncertainty it was planned with, m.
    pub uncertainty_m: f64,
    /// The clearance kept beyond the margin on every leg, m, and what the uncertainty asked
    /// for (less where the way is narrower).
    pub extra_clearance_m: f64,
    pub wanted_extra_m: f64,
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
    /// MAV_CMD_DO_ORBIT: `None` parts keep the current orbit's, else the defaults (10 m, 1 m/s,
    /// nose to the centre, centred here, at this altitude).
    Orbit {
        /// Positive clockwise seen from above, m.
        radius_m: Option<f64>,
        speed_mps: Option<f64>,
        /// ORBIT_YAW_BEHAVIOUR 0..3.
        yaw_behaviour: Option<u8>,
        center_lat_lon: Option<(f64, f64)>,
        alt_amsl_m: Option<f64>,
    },
    /// MAV_CMD_INJECT_FAILURE: FAILURE_UNIT, FAILURE_TYPE, instance (0: all).
    InjectFailure {
        unit: u16,
        kind: u8,
        instance: u8,
    },
    /// MAV_CMD_PREFLIGHT_CALIBRATION (None: every parameter 0, cancel one under way).
    Calibrate(Option<Calibration>),
}

/// What MAV_CMD_PREFLIGHT_CALIBRATION asks for (one at a time, as PX4 takes it).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Calibration {
    /// param1 1.
    Gyro,
    /// param2 1.
    Mag,
    /// param3 1 (PX4: the barometer's offset).
    Baro,
    /// param5 1 or 4 (simple).
    Accel,
    /// param5 2: the board's level horizon.
    Level,
}

impl Calibration {
    /// The name in PX4's `[cal]` texts.
    pub fn name(self) -> &'static str {
        match self {
            Self::Gyro => "gyro",
            Self::Mag => "mag",
            Self::Baro => "baro",
            Self::Accel => "accel",
            Self::Level => "level",
        }
    }
}

impl VehicleCommand {
    /// It flies somewhere (or holds a place): not taken without a position estimate.
    pub fn needs_position(&self) -> bool {
        match self {
            Self::Takeoff { .. }
            | Self::Return
            | Self::MissionStart { .. }
            | Self::Reposition { .. }
            | Self::Orbit { .. }
            | Self::SetMissionCurrent(_) => true,
            Self::SetMode(m) => *m != FlightMode::Land,
            Self::Arm { .. }
            | Self::Disarm { .. }
            | Self::Land
            | Self::ChangeSpeed(_)
            | Self::SetHome(_)
            | Self::InjectFailure { .. }
            | Self::Calibrate(_) => false,
        }
    }
}

/// A failure the simulator is asked to make (over the simulator link, MAV_CMD_INJECT_FAILURE).
pub use link::failure::Failure as SimFault;

/// The frame an offboard setpoint is given in (SET_POSITION_TARGET_LOCAL_NED's and
/// _GLOBAL_INT's `coordinate_frame`, as MAVLink defines them).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum OffboardFrame {
    /// MAV_FRAME_LOCAL_NED: from the local origin, north-east-down.
    LocalNed,
    /// MAV_FRAME_LOCAL_OFFSET_NED: the position from where the vehicle is; velocities NED.
    LocalOffsetNed,
    /// MAV_FRAME_BODY_NED: the position as LOCAL_NED; velocity and acceleration in the
    /// heading-aligned frame (forward, right, down).
    BodyNed,
    /// MAV_FRAME_BODY_OFFSET_NED: the position from where the vehicle is, and velocity and
    /// acceleration, in the heading-aligned frame.
    BodyOffsetNed,
    /// MAV_FRAME_GLOBAL(_INT): latitude, longitude (deg) and altitude AMSL (m); velocities NED.
    GlobalAmsl,
    /// MAV_FRAME_GLOBAL_RELATIVE_ALT(_INT), and _TERRAIN_ALT (the ground here is flat at home's
    /// altitude): altitude above home.
    GlobalRelativeHome,
}

/// One offboard setpoint as a companion computer or MAVSDK's Offboard plugin streams it: each
/// component is NaN when it is not controlled (its ignore bit set), else finite.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OffboardInput {
    pub frame: OffboardFrame,
    /// Position: metres in the local frames; (lat deg, lon deg, alt m) in the global ones.
    pub position: Vector3<f64>,
    pub velocity_mps: Vector3<f64>,
    pub acceleration_mps2: Vector3<f64>,
    pub yaw_rad: f64,
    pub yaw_rate_radps: f64,
}

/// An offboard attitude or body-rate setpoint (SET_ATTITUDE_TARGET; MAVSDK's
/// `set_attitude` and `set_attitude_rate`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OffboardAttitude {
    /// Body to NED (`None`: fly the rates).
    pub attitude: Option<nalgebra::UnitQuaternion<f64>>,
    /// Body rates, FRD, rad/s (NaN: not controlled); flown when no attitude is given.
    pub body_rates_radps: Vector3<f64>,
    /// Collective thrust, 0..1 of the rotors' maximum.
    pub thrust: f64,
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

/// The home position.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Home {
    pub geo: Geodetic,
    pub ned: Vector3<f64>,
}

/// What a failsafe does, from NAV_DLL_ACT / GF_ACTION.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FailsafeAction {
    None,
    Warn,
    Hold,
    Return,
    Land,
    /// Flight termination: the motors are stopped (the failure detector's, not offered by
    /// the link-loss, manual-loss or fence parameters here).
    Terminate,
    /// The vehicle is handed to the pilot's sticks in a stick mode (COM_OBL_RC_ACT 0-2 with
    /// MANUAL_CONTROL streaming).
    Pilot,
}

impl FailsafeAction {
    /// NAV_DLL_ACT: 0 none, 1 hold, 2 return, 3 land.
    pub fn from_link_loss_param(v: u8) -> Self {
        match v {
            1 => Self::Hold,
            2 => Self::Return,
            3 => Self::Land,
            _ => Self::None,
        }
    }

    /// GF_ACTION: 0 none, 1 warning, 2 hold, 3 return, 5 land (4, terminate, is not offered).
    pub fn from_fence_param(v: u8) -> Self {
        match v {
            1 => Self::Warn,
            2 => Self::Hold,
            3 => Self::Return,
            5 => Self::Land,
            _ => Self::None,
        }
    }

    /// NAV_DLL_ACT's code (Warn, which it has not, reads as none).
    pub fn link_loss_code(self) -> u8 {
        match self {
            Self::None | Self::Warn | Self::Terminate | Self::Pilot => 0,
            Self::Hold => 1,
            Self::Return => 2,
            Self::Land => 3,
        }
    }

    /// NAV_RCL_ACT: 1 hold, 2 return, 3 land.
    pub fn from_manual_loss_param(v: u8) -> Self {
        match v {
            1 => Self::Hold,
            3 => Self::Land,
            _ => Self::Return,
        }
    }

    /// NAV_RCL_ACT's code.
    pub fn manual_loss_code(self) -> u8 {
        match self {
            Self::Hold | Self::None | Self::Warn | Self::Terminate | Self::Pilot => 1,
            Self::Land => 3,
            Self::Return => 2,
        }
    }

    /// GF_ACTION's code.
    pub fn fence_code(self) -> u8 {
        match self {
            Self::None | Self::Pilot => 0,
            Self::Warn => 1,
            Self::Hold => 2,
            Self::Return => 3,
            Self::Terminate => 4,
            Self::Land => 5,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Self::None => "none",
            Self::Warn => "warn",
            Self::Hold => "hold",
            Self::Return => "rtl",
            Self::Land => "land",
            Self::Terminate => "terminate",
            Self::Pilot => "pilot",
        }
    }
}

/// A failsafe that started (`active`) or cleared.
#[derive(Debug, Clone, PartialEq)]
pub struct FailsafeEvent {
    /// `"gcs_lost"`, `"geofence"`, `"offboard_lost"`, `"position_lost"`.
    pub kind: &'static str,
    pub action: FailsafeAction,
    pub active: bool,
    /// What to tell the pilot.
    pub text: String,
}
