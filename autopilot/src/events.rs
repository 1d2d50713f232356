//! The flight's events as the flight log records them ([`LogEvent`]): what the vehicle said
//! happened (modes, arming, mission items, failsafes, STATUSTEXT) and what the ground-station
//! side did (commands, parameters, plans). The ground-station server and the observer produce
//! them, [`crate::log::FlightLogger::on_event`] consumes them; neither side depends on the other.

use nalgebra::Vector3;

/// Something that happened outside the core's step output, for the log
/// ([`crate::log::FlightLogger::on_event`]).
#[derive(Debug, Clone, PartialEq)]
pub enum LogEvent {
    /// The flight mode changed; `mode` is PX4's name, e.g. `"AUTO.MISSION"`, `"POSCTL"`,
    /// `"AUTO.RTL"`.
    ModeChanged { mode: String },
    /// Armed, and why (e.g. `"MAV_CMD_COMPONENT_ARM_DISARM from 255/190"`).
    Armed { reason: String },
    /// Disarmed, and why (e.g. `"landed"`, `"kill switch"`).
    Disarmed { reason: String },
    /// Mission item `seq` was reached (MISSION_ITEM_REACHED).
    /// `item` names its kind (`"waypoint"`, `"takeoff"`, ...); `target_ned_m` is its position
    /// in the local frame where it has one.
    MissionItemReached {
        seq: u32,
        item: String,
        target_ned_m: Option<Vector3<f64>>,
    },
    /// The current mission item is `seq` of `total` (MISSION_CURRENT).
    MissionCurrent {
        seq: u32,
        total: u32,
        item: String,
        target_ned_m: Option<Vector3<f64>>,
    },
    /// A STATUSTEXT sent to the ground station; `severity` is MAV_SEVERITY (0 emergency ..
    /// 7 debug). Also goes to `/log` as a `foxglove.Log`.
    StatusText { severity: u8, text: String },
    /// A ground-station command and the autopilot's answer.
    GcsCommand {
        /// MAV_CMD number (COMMAND_LONG/INT), or the message id for other requests.
        command_id: u16,
        /// e.g. `"MAV_CMD_NAV_TAKEOFF"`, `"SET_MODE"`.
        name: String,
        /// MAV_RESULT name, e.g. `"ACCEPTED"`, `"DENIED"`.
        result: String,
        /// The link it came in on, e.g. `"udp:14550"`.
        link: String,
        source_system: u8,
        source_component: u8,
    },
    /// A parameter was set (PARAM_SET); the previous value is looked up by name.
    ParameterSet { name: String, value: f64 },
    /// A failsafe triggered (`active`) or cleared.
    Failsafe {
        /// What tripped, e.g. `"gcs_lost"`, `"gps_lost"`, `"geofence"`.
        kind: String,
        /// What the vehicle does, e.g. `"rtl"`, `"land"`, `"hold"`, `"none"`.
        action: String,
        active: bool,
        text: String,
    },
    /// A plan was uploaded: `mission_type` is MAV_MISSION_TYPE's name (`"mission"`, `"fence"`,
    /// `"rally"`); `waypoints_ned_m` (seq, NED position relative to home) draws it in Foxglove's
    /// 3D panel and may be empty.
    PlanUploaded {
        mission_type: String,
        items: u32,
        waypoints_ned_m: Vec<(u32, Vector3<f64>)>,
    },
    /// The mission's positions in the local frame (seq, NED from home), for Foxglove's 3D
    /// panel: sent at arming, when home is known (a plan uploaded before the vehicle had a
    /// position cannot be placed yet).
    MissionPath {
        waypoints_ned_m: Vec<(u32, Vector3<f64>)>,
        /// The geofence outline to draw (NED, m); may be empty.
        fence_ned_m: Vec<Vector3<f64>>,
    },
    /// A route was planned around known obstacles: its start, then its points (NED, m).
    RoutePlanned {
        /// The mission item it ends at (`None`: a reposition or a return).
        to_seq: Option<u32>,
        points_ned_m: Vec<Vector3<f64>>,
        length_m: f64,
    },
    /// Exploring: the online planner planned again (`reason`: start, collision, periodic);
    /// its points (start first; empty: no way, stopping), the local goal, how the trajectory
    /// was made, and the map's voxels that became occupied since the last replan (centres,
    /// `voxel_m` edge), which draw the map as it grows.
    Replanned {
        reason: String,
        points_ned_m: Vec<Vector3<f64>>,
        local_goal_ned_m: Vector3<f64>,
        trajectory: String,
        new_occupied_ned_m: Vec<Vector3<f64>>,
        voxel_m: f64,
    },
}
