//! The mission `sitl --world FILE` uploads: what a ground station would send to fly a course
//! map from its `start` to its `goal` (pure: a world and a home in, a plan out).
//!
//! 1. NAV_TAKEOFF where the vehicle stands (on the floor below `start`) to `start`'s height;
//! 2. NAV_WAYPOINT at `goal`, acceptance radius [`GOAL_ACCEPTANCE_M`], hold [`GOAL_HOLD_S`]
//!    (seed 2's course ended hovering at the goal: the vehicle stops there before it lands);
//! 3. NAV_LAND where it is (at the goal).
//!
//! The world is placed at home (its origin is `home`; x east, y north, z up, see
//! `missions::world`), so positions are AMSL: `home`'s altitude plus the world's z, converted
//! exactly as the autopilot converts them back into its local frame (origin `home`).

use anyhow::{anyhow, Result};
use link::geo::{Geodetic, LocalFrame};
use missions::item::{AltFrame, MissionItem, MissionPosition, Plan};
use missions::world::World;

/// Acceptance radius of the goal waypoint, m: small, so the vehicle flies to the goal itself.
pub const GOAL_ACCEPTANCE_M: f64 = 0.05;
/// Hold at the goal before the landing, s: a fast arrival that overshoots comes back to it
/// (the descent would otherwise start at the overshoot).
pub const GOAL_HOLD_S: f64 = 1.0;

/// The plan for flying `world` from its start to its goal with the world placed at `home`.
pub fn plan(world: &World, home: Geodetic) -> Result<Plan> {
    let start = world
        .start_ned_m
        .ok_or_else(|| anyhow!("{}: start: missing (needed to fly the world)", world.name))?;
    let goal = world.goal_ned_m.ok_or_else(|| {
        anyhow!(
            "{}: goal: missing (give a --mission to fly a world without one)",
            world.name
        )
    })?;
    let local = LocalFrame::new(home);
    let g = local.to_geodetic(&goal);
    Ok(Plan {
        planned_home: Some(home),
        mission: vec![
            MissionItem::takeoff(home.alt_amsl_m - start.z, AltFrame::Amsl),
            MissionItem::waypoint(
                MissionPosition::amsl(g.lat_deg, g.lon_deg, g.alt_amsl_m),
                GOAL_HOLD_S,
                Some(GOAL_ACCEPTANCE_M),
            ),
            MissionItem::land_here(),
        ],
        fence: vec![],
        rally: vec![],
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    #[test]
    fn takeoff_to_start_height_waypoint_at_the_goal_then_land() {
        let w = World::parse(
            r#"{"bounds": {"extents": [0, 10, 0, 5, 0, 3]}, "blocks": [],
                "start": [1, 1, 1.5], "goal": [9, 4, 2]}"#,
            "w.json",
        )
        .unwrap();
        let home = Geodetic::DEFAULT_HOME;
        let p = plan(&w, home).unwrap();
        assert_eq!(p.mission.len(), 3);
        let MissionItem::NavTakeoff { alt_m, .. } = p.mission[0] else {
            panic!("{:?}", p.mission[0])
        };
        assert!((alt_m - (home.alt_amsl_m + 1.5)).abs() < 1e-9);
        let MissionItem::NavWaypoint {
            position,
            acceptance_radius_m,
            hold_s,
            ..
        } = p.mission[1]
        else {
            panic!("{:?}", p.mission[1])
        };
        assert_eq!((acceptance_radius_m, hold_s), (Some(0.05), GOAL_HOLD_S));
        // Goal [9, 4, 2]: 9 m east, 4 m north, 2 m up of home.
        let ned = LocalFrame::new(home).to_ned(&Geodetic {
            lat_deg: position.lat_deg,
            lon_deg: position.lon_deg,
            alt_amsl_m: position.alt_m,
        });
        assert!((ned - Vector3::new(4.0, 9.0, -2.0)).norm() < 1e-6, "{ned}");
        assert!(matches!(
            p.mission[2],
            MissionItem::NavLand { lat_lon: None, .. }
        ));
        let no_goal = World::parse(
            r#"{"bounds": {"extents": [0, 10, 0, 5, 0, 3]}, "blocks": [], "start": [1, 1, 1]}"#,
            "n.json",
        )
        .unwrap();
        let e = plan(&no_goal, home).unwrap_err().to_string();
        assert!(e.starts_with("n.json: goal: missing"), "{e}");
    }
}
