//! The errors of a plan: typed, naming the list, the item and the field, with the MISSION_ACK
//! result each one maps to; and the value ranges the per-item checks use. Below both
//! [`crate::wire`] (per item) and [`crate::validate`] (per list), which use them.

use link::common::MavMissionResult;

use crate::item::MissionType;

/// Latitude bounds, degrees.
pub const LAT_RANGE_DEG: (f64, f64) = (-90.0, 90.0);
/// Longitude bounds, degrees.
pub const LON_RANGE_DEG: (f64, f64) = (-180.0, 180.0);
/// Plausible altitudes above mean sea level for a multicopter, m (as `link::geo::Geodetic`).
pub const ALT_AMSL_RANGE_M: (f64, f64) = (-500.0, 10_000.0);
/// Plausible altitudes above home or terrain, m.
pub const ALT_RELATIVE_RANGE_M: (f64, f64) = (-1_000.0, 10_000.0);

/// A list item that cannot be stored or flown.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{mission_type} item {seq}: {kind}")]
pub struct ItemError {
    pub mission_type: MissionType,
    /// Index of the item in its list (the wire `seq`).
    pub seq: u16,
    pub kind: ItemErrorKind,
}

/// What is wrong with an item.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ItemErrorKind {
    #[error("command {command} is not supported in this list")]
    UnsupportedCommand { command: u16 },
    #[error("frame {frame} is not supported for command {command} (needs a global frame: 0, 3, 5, 6, 10 or 11)")]
    UnsupportedFrame { command: u16, frame: u8 },
    #[error("param{param} ({field}) {fault}")]
    InvalidParam {
        /// 1..=7; 5/6/7 are x/latitude, y/longitude, z/altitude.
        param: u8,
        field: &'static str,
        fault: ParamFault,
    },
    #[error("{0}")]
    InvalidSequence(SequenceFault),
    #[error("{count} items do not fit; the vehicle stores at most {capacity}")]
    NoSpace { count: usize, capacity: usize },
    /// The vehicle knows obstacles (a world, fence exclusion zones) and finds no way to the
    /// item from the one before it.
    #[error("no way around the obstacles from the item before: {0}")]
    NoRoute(String),
    /// The vehicle cannot or may not fly it (PX4's MissionFeasibilityChecker): outside the
    /// geofence, too far from home or from the item before.
    #[error("{0}")]
    Infeasible(String),
}

/// Why a param value is refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ParamFault {
    #[error("is NaN (unset) but a value is required")]
    Missing,
    #[error("{value} is outside {min}..={max}")]
    OutOfRange { value: f64, min: f64, max: f64 },
    #[error("{0} is not a whole number")]
    NotWhole(f64),
    #[error("{value} is not one of {allowed}")]
    NotOneOf { value: f64, allowed: &'static str },
    #[error("{0}")]
    Unsupported(&'static str),
    #[error(
        "declares {declared} vertices but {found} consecutive vertices of this polygon follow"
    )]
    VertexRun { declared: u16, found: usize },
}

/// Why a list, as a whole, cannot be flown.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SequenceFault {
    #[error("DO_JUMP targets item {target} but the mission has {count} items")]
    JumpTargetMissing { target: u16, count: usize },
    #[error("DO_JUMP targets itself")]
    JumpToItself,
    #[error("DO_JUMP back to item {target} repeats forever with no navigation item in the loop")]
    EndlessJumpLoop { target: u16 },
    #[error("second fence return point (the first is item {first})")]
    SecondReturnPoint { first: u16 },
}

impl ItemError {
    pub fn new(mission_type: MissionType, seq: u16, kind: ItemErrorKind) -> Self {
        Self {
            mission_type,
            seq,
            kind,
        }
    }

    /// The MISSION_ACK `type` that reports this error.
    pub fn to_mav_mission_result(&self) -> MavMissionResult {
        use MavMissionResult::*;
        match &self.kind {
            ItemErrorKind::UnsupportedCommand { .. } => MAV_MISSION_UNSUPPORTED,
            ItemErrorKind::UnsupportedFrame { .. } => MAV_MISSION_UNSUPPORTED_FRAME,
            ItemErrorKind::InvalidParam { param, .. } => match param {
                1 => MAV_MISSION_INVALID_PARAM1,
                2 => MAV_MISSION_INVALID_PARAM2,
                3 => MAV_MISSION_INVALID_PARAM3,
                4 => MAV_MISSION_INVALID_PARAM4,
                5 => MAV_MISSION_INVALID_PARAM5_X,
                6 => MAV_MISSION_INVALID_PARAM6_Y,
                7 => MAV_MISSION_INVALID_PARAM7,
                _ => MAV_MISSION_INVALID,
            },
            ItemErrorKind::InvalidSequence(_) => MAV_MISSION_INVALID_SEQUENCE,
            ItemErrorKind::NoSpace { .. } => MAV_MISSION_NO_SPACE,
            ItemErrorKind::NoRoute(_) | ItemErrorKind::Infeasible(_) => MAV_MISSION_ERROR,
        }
    }
}

/// Asserts that `e` refuses `command` as unsupported, and that the MISSION_ACK says so.
#[cfg(test)]
pub(crate) fn assert_unsupported(e: &ItemError, command: u16) {
    assert_eq!(e.kind, ItemErrorKind::UnsupportedCommand { command });
    assert_eq!(
        e.to_mav_mission_result(),
        MavMissionResult::MAV_MISSION_UNSUPPORTED
    );
}
