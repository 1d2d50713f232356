//! Validation, reported as the typed errors of [`crate::error`] (re-exported here), which name
//! the list, the item and the field, with the MISSION_ACK result each one maps to.
//!
//! Two layers, as in PX4's `MavlinkMissionManager` (per item, as it arrives) and
//! `MissionFeasibilityChecker` (the whole list, before it replaces the stored one):
//! * per item: [`crate::wire::PlanItem::from_fields`] turns the seven params into a typed item
//!   and rejects NaN where a value is needed, coordinates outside +-90 / +-180 degrees,
//!   altitudes outside [`ALT_AMSL_RANGE_M`] / [`ALT_RELATIVE_RANGE_M`], and other values a
//!   command cannot take. A typed item built in code is checked the same way by converting
//!   it to params and back, so the rules live in one place (`ParamCheck`, beside the decoder in
//!   [`crate::wire`]).
//! * per list: [`validate_mission`] (DO_JUMP targets), [`validate_fence`] (polygon vertex runs,
//!   one return point), [`validate_rally`]; [`validate`] runs all three on a [`Plan`].
//!
//! Capacity (MAV_MISSION_NO_SPACE) depends on the vehicle: [`check_capacity`].

pub use crate::error::{
    ItemError, ItemErrorKind, ParamFault, SequenceFault, ALT_AMSL_RANGE_M, ALT_RELATIVE_RANGE_M,
    LAT_RANGE_DEG, LON_RANGE_DEG,
};
use crate::item::{FenceItem, MissionItem, MissionType, Plan, PlanList, RallyPoint};
use crate::wire::PlanItem;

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

#[cfg(test)]
mod tests {
    use link::common::MavMissionResult;

    use super::*;
    use crate::item::{ChangeTo, FenceZone, LatLon, MissionPosition, SpeedType};
    use crate::wire::ItemFields;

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
        crate::error::assert_unsupported(&e, 31_337);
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
