//! Validation: typed errors that name the list, the item and the field, and the MISSION_ACK
//! result each one maps to.
//!
//! Two layers, as in PX4's `MavlinkMissionManager` (per item, as it arrives) and
//! `MissionFeasibilityChecker` (the whole list, before it replaces the stored one):
//! * per item: [`crate::wire::PlanItem::from_fields`] turns the seven params into a typed item
//!   and rejects NaN where a value is needed, coordinates outside +-90 / +-180 degrees,
//!   altitudes outside [`ALT_AMSL_RANGE_M`] / [`ALT_RELATIVE_RANGE_M`], and other values a
//!   command cannot take. A typed item built in code is checked the same way by converting
//!   it to params and back, so the rules live in one place (`ParamCheck`).
//! * per list: [`validate_mission`] (DO_JUMP targets), [`validate_fence`] (polygon vertex runs,
//!   one return point), [`validate_rally`]; [`validate`] runs all three on a [`Plan`].
//!
//! Capacity (MAV_MISSION_NO_SPACE) depends on the vehicle: [`check_capacity`].

use link::common::MavMissionResult;

use crate::item::{
    AltFrame, FenceItem, ItemFrame, LatLon, MissionItem, MissionPosition, MissionType, Plan,
    PlanList, RallyPoint,
};
use crate::wire::{ItemFields, PlanItem};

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
}

/// Why a param value is refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ParamFault {
    #[error("is NaN (unset) but a value is required")]
    Missing,
    #[error("{value} is outside {min}..={max}")]
    OutOfRange { value: f64, min: f64, max: f64 },
    #[error("{0} must be greater than 0")]
    NotPositive(f64),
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
        }
    }
}

fn seq_of(index: usize) -> u16 {
    u16::try_from(index).unwrap_or(u16::MAX)
}

/// MAV_MISSION_NO_SPACE when `count` items of `kind` exceed the vehicle's `capacity`.
pub fn check_capacity(kind: MissionType, count: usize, capacity: usize) -> Result<(), ItemError> {
    if count > capacity {
        return Err(ItemError::new(
            kind,
            seq_of(capacity),
            ItemErrorKind::NoSpace { count, capacity },
        ));
    }
    Ok(())
}

/// Checks every item and the DO_JUMP structure of a mission.
pub fn validate_mission(items: &[MissionItem]) -> Result<(), ItemError> {
    validate_items(items)?;
    let err = |i: usize, fault| {
        ItemError::new(
            MissionType::Mission,
            seq_of(i),
            ItemErrorKind::InvalidSequence(fault),
        )
    };
    for (i, item) in items.iter().enumerate() {
        let MissionItem::DoJump { target_seq, repeat } = *item else {
            continue;
        };
        let target = usize::from(target_seq);
        if target >= items.len() {
            return Err(err(
                i,
                SequenceFault::JumpTargetMissing {
                    target: target_seq,
                    count: items.len(),
                },
            ));
        }
        if target == i {
            return Err(err(i, SequenceFault::JumpToItself));
        }
        if repeat < 0 && target < i && !items[target..i].iter().any(MissionItem::is_navigation) {
            return Err(err(
                i,
                SequenceFault::EndlessJumpLoop { target: target_seq },
            ));
        }
    }
    Ok(())
}

/// Checks every item, the polygon vertex runs and the single return point of a fence.
pub fn validate_fence(items: &[FenceItem]) -> Result<(), ItemError> {
    validate_items(items)?;
    crate::fence::Geofence::from_items(items).map(|_| ())
}

/// Checks every rally point.
pub fn validate_rally(items: &[RallyPoint]) -> Result<(), ItemError> {
    validate_items(items)
}

/// Checks all three lists of a plan.
pub fn validate(plan: &Plan) -> Result<(), ItemError> {
    validate_mission(&plan.mission)?;
    validate_fence(&plan.fence)?;
    validate_rally(&plan.rally)
}

impl PlanList {
    pub fn validate(&self) -> Result<(), ItemError> {
        match self {
            PlanList::Mission(v) => validate_mission(v),
            PlanList::Fence(v) => validate_fence(v),
            PlanList::Rally(v) => validate_rally(v),
        }
    }
}

impl Plan {
    pub fn validate(&self) -> Result<(), ItemError> {
        validate(self)
    }
}

/// Per-item rules for an item built in code: the same as for one received, by converting it
/// to params and back.
fn validate_items<T: PlanItem>(items: &[T]) -> Result<(), ItemError> {
    for (i, item) in items.iter().enumerate() {
        T::from_fields(seq_of(i), &item.to_fields())?;
    }
    Ok(())
}

/// Reads the params of one item and refuses values the command cannot take; each refusal
/// names the param and what it means for this command.
#[derive(Debug, Clone, Copy)]
pub(crate) struct ParamCheck<'a> {
    kind: MissionType,
    seq: u16,
    fields: &'a ItemFields,
}

impl<'a> ParamCheck<'a> {
    pub(crate) fn new(kind: MissionType, seq: u16, fields: &'a ItemFields) -> Self {
        Self { kind, seq, fields }
    }

    pub(crate) fn error(&self, kind: ItemErrorKind) -> ItemError {
        ItemError::new(self.kind, self.seq, kind)
    }

    fn fault(&self, param: u8, field: &'static str, fault: ParamFault) -> ItemError {
        self.error(ItemErrorKind::InvalidParam {
            param,
            field,
            fault,
        })
    }

    pub(crate) fn unsupported_command(&self) -> ItemError {
        self.error(ItemErrorKind::UnsupportedCommand {
            command: self.fields.command,
        })
    }

    fn raw(&self, param: u8) -> f64 {
        self.fields.params[usize::from(param - 1)]
    }

    fn check_range(
        &self,
        param: u8,
        field: &'static str,
        value: f64,
        (min, max): (f64, f64),
    ) -> Result<f64, ItemError> {
        if (min..=max).contains(&value) {
            Ok(value)
        } else {
            Err(self.fault(param, field, ParamFault::OutOfRange { value, min, max }))
        }
    }

    /// A value that must be given.
    pub(crate) fn required(
        &self,
        param: u8,
        field: &'static str,
        range: (f64, f64),
    ) -> Result<f64, ItemError> {
        let v = self.raw(param);
        if v.is_nan() {
            return Err(self.fault(param, field, ParamFault::Missing));
        }
        self.check_range(param, field, v, range)
    }

    /// A value that may be NaN (unset).
    pub(crate) fn optional(
        &self,
        param: u8,
        field: &'static str,
        range: (f64, f64),
    ) -> Result<Option<f64>, ItemError> {
        let v = self.raw(param);
        if v.is_nan() {
            return Ok(None);
        }
        self.check_range(param, field, v, range).map(Some)
    }

    /// A strictly positive value that must be given.
    pub(crate) fn positive(
        &self,
        param: u8,
        field: &'static str,
        max: f64,
    ) -> Result<f64, ItemError> {
        let v = self.required(param, field, (f64::NEG_INFINITY, max))?;
        if v > 0.0 {
            Ok(v)
        } else {
            Err(self.fault(param, field, ParamFault::NotPositive(v)))
        }
    }

    /// A whole number that must be given (MAVLink sends counts and indices as floats).
    pub(crate) fn whole(
        &self,
        param: u8,
        field: &'static str,
        range: (f64, f64),
    ) -> Result<i64, ItemError> {
        let v = self.required(param, field, range)?;
        if v.fract() != 0.0 {
            return Err(self.fault(param, field, ParamFault::NotWhole(v)));
        }
        Ok(v as i64)
    }

    /// A whole number where NaN means `default`.
    pub(crate) fn whole_or(
        &self,
        param: u8,
        field: &'static str,
        range: (f64, f64),
        default: i64,
    ) -> Result<i64, ItemError> {
        if self.raw(param).is_nan() {
            Ok(default)
        } else {
            self.whole(param, field, range)
        }
    }

    /// MAV_BOOL: exactly 0 or 1.
    pub(crate) fn flag(&self, param: u8, field: &'static str) -> Result<bool, ItemError> {
        let v = self.raw(param);
        match v {
            0.0 => Ok(false),
            1.0 => Ok(true),
            _ => Err(self.fault(
                param,
                field,
                ParamFault::NotOneOf {
                    value: v,
                    allowed: "0, 1",
                },
            )),
        }
    }

    /// A heading in degrees; NaN = keep the vehicle's yaw mode.
    pub(crate) fn yaw(&self, param: u8) -> Result<Option<f64>, ItemError> {
        self.optional(param, "yaw, deg", (-360.0, 360.0))
    }

    pub(crate) fn refuse(&self, param: u8, field: &'static str, why: &'static str) -> ItemError {
        self.fault(param, field, ParamFault::Unsupported(why))
    }

    pub(crate) fn vertex_run(&self, declared: u16, found: usize) -> ItemError {
        self.fault(1, "vertex count", ParamFault::VertexRun { declared, found })
    }

    /// The altitude reference of a positional item (MAV_MISSION_UNSUPPORTED_FRAME otherwise).
    pub(crate) fn alt_frame(&self) -> Result<AltFrame, ItemError> {
        match crate::wire::item_frame(self.fields.frame) {
            Some(ItemFrame::Global(f)) => Ok(f),
            _ => Err(self.error(ItemErrorKind::UnsupportedFrame {
                command: self.fields.command,
                frame: self.fields.frame,
            })),
        }
    }

    /// Latitude (p5) and longitude (p6), both required.
    pub(crate) fn lat_lon(&self) -> Result<LatLon, ItemError> {
        Ok(LatLon {
            lat_deg: self.required(5, "latitude, deg", LAT_RANGE_DEG)?,
            lon_deg: self.required(6, "longitude, deg", LON_RANGE_DEG)?,
        })
    }

    /// Latitude and longitude where both 0 or both NaN mean "where the vehicle is".
    pub(crate) fn lat_lon_or_here(&self) -> Result<Option<LatLon>, ItemError> {
        let (lat, lon) = (self.raw(5), self.raw(6));
        if (lat == 0.0 && lon == 0.0) || (lat.is_nan() && lon.is_nan()) {
            return Ok(None);
        }
        self.lat_lon().map(Some)
    }

    /// Altitude (p7) in `frame`, required.
    pub(crate) fn alt(&self, frame: AltFrame) -> Result<f64, ItemError> {
        let range = match frame {
            AltFrame::Amsl => ALT_AMSL_RANGE_M,
            AltFrame::RelativeHome | AltFrame::Terrain => ALT_RELATIVE_RANGE_M,
        };
        self.required(7, "altitude, m", range)
    }

    /// A full position: global frame, latitude, longitude and altitude.
    pub(crate) fn position(&self) -> Result<MissionPosition, ItemError> {
        let alt_frame = self.alt_frame()?;
        let ll = self.lat_lon()?;
        Ok(MissionPosition {
            lat_deg: ll.lat_deg,
            lon_deg: ll.lon_deg,
            alt_m: self.alt(alt_frame)?,
            alt_frame,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::item::{ChangeTo, FenceZone, SpeedType};

    fn wp(lat: f64, lon: f64, alt: f64) -> MissionItem {
        MissionItem::NavWaypoint {
            position: MissionPosition::relative_home(lat, lon, alt),
            hold_s: 0.0,
            acceptance_radius_m: None,
            pass_radius_m: 0.0,
            yaw_deg: None,
        }
    }

    fn fields(command: u16, frame: u8, params: [f64; 7]) -> ItemFields {
        ItemFields {
            command,
            frame,
            params,
            autocontinue: true,
        }
    }

    fn mission_error(f: &ItemFields) -> ItemError {
        MissionItem::from_fields(4, f).unwrap_err()
    }

    const NAN: f64 = f64::NAN;

    #[test]
    fn nan_latitude_on_a_waypoint_is_invalid_param5() {
        let e = mission_error(&fields(16, 6, [0.0, 0.0, 0.0, NAN, NAN, 8.5, 10.0]));
        assert_eq!(e.seq, 4);
        assert_eq!(
            e.kind,
            ItemErrorKind::InvalidParam {
                param: 5,
                field: "latitude, deg",
                fault: ParamFault::Missing
            }
        );
        assert_eq!(
            e.to_mav_mission_result(),
            MavMissionResult::MAV_MISSION_INVALID_PARAM5_X
        );
        assert_eq!(
            e.to_string(),
            "mission item 4: param5 (latitude, deg) is NaN (unset) but a value is required"
        );
    }

    #[test]
    fn out_of_range_coordinates_name_the_param() {
        let lat = mission_error(&fields(16, 3, [0.0, 0.0, 0.0, NAN, 91.0, 8.5, 10.0]));
        assert_eq!(
            lat.to_mav_mission_result(),
            MavMissionResult::MAV_MISSION_INVALID_PARAM5_X
        );
        let lon = mission_error(&fields(16, 3, [0.0, 0.0, 0.0, NAN, 47.0, -180.5, 10.0]));
        assert_eq!(
            lon.to_mav_mission_result(),
            MavMissionResult::MAV_MISSION_INVALID_PARAM6_Y
        );
        let alt = mission_error(&fields(16, 0, [0.0, 0.0, 0.0, NAN, 47.0, 8.5, 20_000.0]));
        assert_eq!(
            alt.to_mav_mission_result(),
            MavMissionResult::MAV_MISSION_INVALID_PARAM7
        );
        let nan_alt = mission_error(&fields(22, 3, [0.0, 0.0, 0.0, NAN, 0.0, 0.0, NAN]));
        assert_eq!(
            nan_alt.to_mav_mission_result(),
            MavMissionResult::MAV_MISSION_INVALID_PARAM7
        );
        let inf = mission_error(&fields(
            16,
            3,
            [0.0, 0.0, 0.0, NAN, 47.0, f64::INFINITY, 1.0],
        ));
        assert_eq!(
            inf.to_mav_mission_result(),
            MavMissionResult::MAV_MISSION_INVALID_PARAM6_Y
        );
    }

    #[test]
    fn unknown_and_wrong_list_commands_are_unsupported() {
        let e = mission_error(&fields(31_337, 2, [0.0; 7]));
        assert_eq!(
            e.kind,
            ItemErrorKind::UnsupportedCommand { command: 31_337 }
        );
        assert_eq!(
            e.to_mav_mission_result(),
            MavMissionResult::MAV_MISSION_UNSUPPORTED
        );
        // A fence vertex in the mission list, and a waypoint in the fence list.
        let vertex = fields(5001, 0, [4.0, 0.0, 0.0, 0.0, 47.0, 8.0, 0.0]);
        assert!(matches!(
            mission_error(&vertex).kind,
            ItemErrorKind::UnsupportedCommand { command: 5001 }
        ));
        let waypoint = fields(16, 3, [0.0, 0.0, 0.0, NAN, 47.0, 8.0, 10.0]);
        let e = FenceItem::from_fields(0, &waypoint).unwrap_err();
        assert_eq!(e.mission_type, MissionType::Fence);
        assert!(e.to_string().starts_with("fence item 0: command 16"));
    }

    #[test]
    fn positional_items_need_a_global_frame() {
        let e = mission_error(&fields(16, 1, [0.0, 0.0, 0.0, NAN, 47.0, 8.0, 10.0]));
        assert_eq!(
            e.to_mav_mission_result(),
            MavMissionResult::MAV_MISSION_UNSUPPORTED_FRAME
        );
        let e = mission_error(&fields(16, 2, [0.0, 0.0, 0.0, NAN, 47.0, 8.0, 10.0]));
        assert!(matches!(
            e.kind,
            ItemErrorKind::UnsupportedFrame {
                command: 16,
                frame: 2
            }
        ));
    }

    #[test]
    fn jump_to_a_missing_item_is_an_invalid_sequence() {
        let mission = vec![
            wp(47.0, 8.0, 10.0),
            MissionItem::DoJump {
                target_seq: 5,
                repeat: 2,
            },
        ];
        let e = validate_mission(&mission).unwrap_err();
        assert_eq!(e.seq, 1);
        assert_eq!(
            e.kind,
            ItemErrorKind::InvalidSequence(SequenceFault::JumpTargetMissing {
                target: 5,
                count: 2
            })
        );
        assert_eq!(
            e.to_mav_mission_result(),
            MavMissionResult::MAV_MISSION_INVALID_SEQUENCE
        );
    }

    #[test]
    fn jump_to_itself_and_endless_loops_without_navigation_are_refused() {
        let itself = vec![MissionItem::DoJump {
            target_seq: 0,
            repeat: 1,
        }];
        assert!(matches!(
            validate_mission(&itself).unwrap_err().kind,
            ItemErrorKind::InvalidSequence(SequenceFault::JumpToItself)
        ));
        let speed = MissionItem::DoChangeSpeed {
            speed_type: SpeedType::Groundspeed,
            speed_mps: ChangeTo::Value(3.0),
            throttle_pct: ChangeTo::NoChange,
        };
        let endless = vec![
            speed.clone(),
            MissionItem::DoJump {
                target_seq: 0,
                repeat: -1,
            },
        ];
        assert!(matches!(
            validate_mission(&endless).unwrap_err().kind,
            ItemErrorKind::InvalidSequence(SequenceFault::EndlessJumpLoop { target: 0 })
        ));
        let flying_loop = vec![
            wp(47.0, 8.0, 10.0),
            speed,
            MissionItem::DoJump {
                target_seq: 0,
                repeat: -1,
            },
        ];
        assert_eq!(validate_mission(&flying_loop), Ok(()));
    }

    #[test]
    fn items_built_in_code_are_checked_like_received_ones() {
        let plan = Plan {
            mission: vec![wp(47.0, 8.0, 10.0), wp(47.0, 200.0, 10.0)],
            ..Plan::default()
        };
        let e = validate(&plan).unwrap_err();
        assert_eq!((e.mission_type, e.seq), (MissionType::Mission, 1));
        assert_eq!(
            e.to_mav_mission_result(),
            MavMissionResult::MAV_MISSION_INVALID_PARAM6_Y
        );
        let rally = Plan {
            rally: vec![RallyPoint {
                position: MissionPosition::relative_home(47.0, 8.0, f64::NAN),
            }],
            ..Plan::default()
        };
        assert_eq!(
            validate(&rally).unwrap_err().to_mav_mission_result(),
            MavMissionResult::MAV_MISSION_INVALID_PARAM7
        );
    }

    #[test]
    fn fence_polygons_must_be_complete_runs() {
        let vertex = |n| FenceItem::PolygonVertex {
            zone: FenceZone::Inclusion { group: 0 },
            vertex_count: n,
            position: LatLon {
                lat_deg: 47.0,
                lon_deg: 8.0,
            },
        };
        let e = validate_fence(&[vertex(4), vertex(4), vertex(4)]).unwrap_err();
        assert_eq!(e.mission_type, MissionType::Fence);
        assert_eq!(
            e.to_mav_mission_result(),
            MavMissionResult::MAV_MISSION_INVALID_PARAM1
        );
        assert!(e.to_string().contains("declares 4 vertices but 3"), "{e}");
        let e = validate_fence(&[vertex(2), vertex(2)]).unwrap_err();
        assert_eq!(
            e.to_mav_mission_result(),
            MavMissionResult::MAV_MISSION_INVALID_PARAM1
        );
        assert_eq!(validate_fence(&[vertex(3), vertex(3), vertex(3)]), Ok(()));
    }

    #[test]
    fn one_fence_return_point_at_most() {
        let rp = FenceItem::ReturnPoint {
            position: MissionPosition::relative_home(47.0, 8.0, 20.0),
        };
        let e = validate_fence(&[rp.clone(), rp]).unwrap_err();
        assert_eq!(e.seq, 1);
        assert_eq!(
            e.kind,
            ItemErrorKind::InvalidSequence(SequenceFault::SecondReturnPoint { first: 0 })
        );
    }

    #[test]
    fn capacity_is_no_space() {
        assert_eq!(check_capacity(MissionType::Rally, 3, 3), Ok(()));
        let e = check_capacity(MissionType::Mission, 501, 500).unwrap_err();
        assert_eq!(
            e.to_mav_mission_result(),
            MavMissionResult::MAV_MISSION_NO_SPACE
        );
        assert!(e.to_string().contains("501 items"), "{e}");
    }
}
