//! The planner on seed 2's course maps (`../shared/worlds/`) and on small made-up maps.

use std::path::Path;

use missions::world::{Aabb, World};
use nalgebra::{Vector2, Vector3};

use super::*;
use crate::navigation::guidance::{GuidanceParams, TrajectoryKind};

const COURSE: [&str; 4] = ["maze.json", "over_under.json", "window.json", "forest.json"];

fn world(name: &str) -> World {
    let p = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../missions/worlds/course")
        .join(name);
    World::load(&p).unwrap_or_else(|e| panic!("{e}"))
}

fn planner(w: &World, params: PlanParams) -> Planner {
    Planner::new(KnownMap::from_world(w), params).unwrap()
}

/// The CrazyFlie's body, rounded up (arms 43 mm plus propellers).
const BODY_RADIUS_M: f64 = 0.1;

/// The smallest clearance from a world's blocks and walls along a polyline, sampled at 1 cm,
/// measured with the world's own geometry (not the planner's).
fn polyline_clearance_m(w: &World, points: &[Vector3<f64>]) -> f64 {
    let mut worst = f64::INFINITY;
    for s in points.windows(2) {
        let n = ((s[1] - s[0]).norm() / 0.01).ceil().max(1.0) as usize;
        for k in 0..=n {
            let p = s[0] + (s[1] - s[0]) * (k as f64 / n as f64);
            worst = worst.min(w.clearance(&p).distance_m);
        }
    }
    worst
}

/// Both trajectory kinds, gentle (2 m/s, 0.5 m acceptance radius) and aggressive (5 m/s,
/// 1.5 m; on these maps the blends are then limited by half the legs, not the radius).
fn followers() -> Vec<(String, FollowerReference)> {
    let mut out = Vec::new();
    for (cruise_speed_mps, radius_m) in [(2.0, 0.5), (5.0, 1.5)] {
        for trajectory in TrajectoryKind::ALL {
            let params = GuidanceParams {
                trajectory,
                cruise_speed_mps,
                ..GuidanceParams::default()
            };
            out.push((
                format!("{trajectory} {cruise_speed_mps} m/s r {radius_m} m"),
                FollowerReference::new(params, radius_m).unwrap(),
            ));
        }
    }
    out
}

#[test]
fn every_course_map_has_a_path_that_clears_its_blocks() {
    for name in COURSE {
        let w = world(name);
        let p = planner(&w, PlanParams::default());
        let (from, to) = (w.start_ned_m.unwrap(), w.goal_ned_m.unwrap());
        let path = p.plan(from, to).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(path.dense_ned_m[0], from);
        assert_eq!(*path.dense_ned_m.last().unwrap(), to);
        assert_eq!(path.waypoints_ned_m[0], from);
        assert_eq!(*path.waypoints_ned_m.last().unwrap(), to);
        // Every point of the search's path is in a free voxel, so farther than the margin
        // from every block (voxel centres) or within half a voxel of such a centre.
        for q in &path.dense_ned_m[1..path.dense_ned_m.len() - 1] {
            assert!(w.clearance(q).distance_m > 0.2 - 1e-9, "{name}: {q}");
        }
        let dense = polyline_clearance_m(&w, &path.dense_ned_m);
        let sparse = polyline_clearance_m(&w, &path.waypoints_ned_m);
        let straight = (to - from).norm();
        println!(
            "{name}: {} waypoints, {:.2} m (dense {:.2} m, straight {:.2} m), {} nodes, \
             clearance dense {dense:.3} m, waypoints {sparse:.3} m",
            path.waypoints_ned_m.len(),
            path.length_m,
            path.dense_length_m,
            straight,
            path.nodes_expanded,
        );
        assert!(
            dense > BODY_RADIUS_M,
            "{name}: dense path clearance {dense}"
        );
        assert!(
            sparse > BODY_RADIUS_M,
            "{name}: waypoint clearance {sparse}"
        );
        assert!(path.length_m >= straight - 1e-9);
        assert!(path.length_m <= path.dense_length_m + 1e-9);
        assert!(path.waypoints_ned_m.len() < path.dense_ned_m.len());
    }
}

#[test]
fn the_checked_trajectory_clears_every_block_with_the_body_radius() {
    let check = TrajectoryCheckParams {
        body_radius_m: BODY_RADIUS_M,
        ..TrajectoryCheckParams::default()
    };
    for name in COURSE {
        let w = world(name);
        let p = planner(&w, PlanParams::default());
        let (from, to) = (w.start_ned_m.unwrap(), w.goal_ned_m.unwrap());
        for (kind, follower) in followers() {
            let path = p
                .plan_checked(from, to, &follower, &check)
                .unwrap_or_else(|e| panic!("{name} {kind}: {e}"));
            let report = path.trajectory.unwrap();
            // Resampled here, finer than the check did, and judged with the world's own
            // sphere test.
            let samples = follower.sample_positions(&path.waypoints_ned_m, 0.005);
            let hit = samples.iter().find(|q| w.sphere_collides(q, BODY_RADIUS_M));
            assert!(
                hit.is_none(),
                "{name} {kind}: {:?}",
                hit.map(|q| w.clearance(q))
            );
            assert!((samples[0] - from).norm() < 1e-9);
            assert!(
                (samples.last().unwrap() - to).norm() < 1e-6,
                "{name} {kind}"
            );
            println!(
                "{name} {kind}: {} waypoints, {} inserted in {} rounds, min clearance {:.3} m",
                path.waypoints_ned_m.len(),
                report.inserted,
                report.rounds,
                report.min_clearance_m
            );
        }
    }
}

#[test]
fn impossible_json_has_no_path_with_either_algorithm() {
    let w = world("impossible.json");
    for algorithm in Algorithm::ALL {
        for (resolution_m, margin_m) in [(0.25, 0.2), (0.5, 0.1), (0.1, 0.0)] {
            let params = PlanParams {
                resolution_m,
                margin_m,
                algorithm,
                ..PlanParams::default()
            };
            let e = planner(&w, params)
                .plan(w.start_ned_m.unwrap(), w.goal_ned_m.unwrap())
                .unwrap_err();
            assert!(matches!(e, PlanError::NoPath { .. }), "{algorithm}: {e}");
            assert!(e.to_string().starts_with("no path exists"));
        }
    }
}

#[test]
fn astar_matches_dijkstra_on_the_course_and_expands_fewer_nodes() {
    for name in COURSE {
        let w = world(name);
        let (from, to) = (w.start_ned_m.unwrap(), w.goal_ned_m.unwrap());
        let run = |algorithm| {
            planner(
                &w,
                PlanParams {
                    algorithm,
                    ..PlanParams::default()
                },
            )
            .plan(from, to)
            .unwrap()
        };
        let (a, d) = (run(Algorithm::AStar), run(Algorithm::Dijkstra));
        assert!(
            (a.search_cost_m - d.search_cost_m).abs() < 1e-4 * d.search_cost_m,
            "{name}: {} vs {}",
            a.search_cost_m,
            d.search_cost_m
        );
        assert!(a.nodes_expanded < d.nodes_expanded, "{name}");
        println!(
            "{name}: cost {:.3} m, A* {} nodes, Dijkstra {} nodes",
            a.search_cost_m, a.nodes_expanded, d.nodes_expanded
        );
    }
}

fn open_box() -> KnownMap {
    KnownMap::empty(Aabb {
        min_ned_m: Vector3::new(0.0, 0.0, -5.0),
        max_ned_m: Vector3::new(30.0, 10.0, 0.0),
    })
}

#[test]
fn an_open_map_gives_the_straight_line_as_two_waypoints() {
    let p = Planner::new(open_box(), PlanParams::default()).unwrap();
    let (a, b) = (Vector3::new(1.1, 2.3, -2.0), Vector3::new(28.7, 7.9, -3.1));
    let path = p.plan(a, b).unwrap();
    assert_eq!(path.waypoints_ned_m, [a, b]);
    assert!((path.length_m - (b - a).norm()).abs() < 1e-9);
}

#[test]
fn a_fence_zone_across_a_straight_leg_is_flown_around() {
    // A cylinder over every altitude across the line from (2, 5) to (28, 5).
    let zone = Prism {
        footprint: Footprint::Circle {
            center_ne_m: Vector2::new(15.0, 5.0),
            radius_m: 2.0,
        },
        top_down_m: f64::NEG_INFINITY,
        bottom_down_m: f64::INFINITY,
    };
    // A polygon too: a wall from the west side to 7 m east, at 22 m north.
    let wall = Prism {
        footprint: Footprint::Polygon(vec![
            Vector2::new(22.0, 0.0),
            Vector2::new(22.5, 0.0),
            Vector2::new(22.5, 7.0),
            Vector2::new(22.0, 7.0),
        ]),
        top_down_m: f64::NEG_INFINITY,
        bottom_down_m: f64::INFINITY,
    };
    let map = open_box().with_prisms(vec![zone, wall]).unwrap();
    let p = Planner::new(map.clone(), PlanParams::default()).unwrap();
    let (a, b) = (Vector3::new(2.0, 5.0, -2.5), Vector3::new(28.0, 5.0, -2.5));
    let check = TrajectoryCheckParams::default();
    for (kind, follower) in followers() {
        let path = p.plan_checked(a, b, &follower, &check).unwrap();
        let samples = follower.sample_positions(&path.waypoints_ned_m, 0.01);
        let worst = samples
            .iter()
            .map(|q| map.clearance(q).distance_m)
            .fold(f64::INFINITY, f64::min);
        assert!(worst >= check.body_radius_m, "{kind}: {worst}");
        // It went round the zone, not through it, and east of the wall's end.
        assert!(samples
            .iter()
            .all(|q| (q.xy() - Vector2::new(15.0, 5.0)).norm() > 2.0));
        assert!(samples
            .iter()
            .any(|q| (22.0..=22.5).contains(&q.x) && q.y > 7.0));
    }
}

#[test]
fn blocked_and_outside_ends_are_named() {
    let w = world("maze.json");
    let p = planner(&w, PlanParams::default());
    let start = w.start_ned_m.unwrap();
    // maze.json blocks[1] is the wall x 0..0.1, y 1..6: a start inside it is refused.
    let in_wall = Vector3::new(3.0, 0.05, -1.5);
    match p.plan(in_wall, w.goal_ned_m.unwrap()).unwrap_err() {
        PlanError::Blocked {
            what: "start",
            nearest: Some(c),
            ..
        } => {
            assert_eq!(c.obstacle, ObstacleId::Block(1));
            assert!((c.distance_m + 0.05).abs() < 1e-9, "{}", c.distance_m);
        }
        other => panic!("{other}"),
    }
    // 0.1 m east of it is within the 0.2 m margin (an occupied voxel): the path leads out of
    // the margin first, through the nearest free voxel's centre, then on to the goal.
    let near_wall = Vector3::new(3.0, 0.2, -1.5);
    assert!(!p.grid().is_free_at(&near_wall));
    let out = p.plan(near_wall, w.goal_ned_m.unwrap()).unwrap();
    assert_eq!(out.dense_ned_m[0], near_wall);
    let first = out.dense_ned_m[1];
    assert!(p.grid().is_free_at(&first));
    assert!((first - near_wall).norm() < 0.25 * 3f64.sqrt(), "{first}");
    assert!(KnownMap::from_world(&w).clearance(&first).distance_m > 0.2);
    assert_eq!(out.dense_ned_m.last(), w.goal_ned_m.as_ref());
    // Deeper in the margin than a neighbouring voxel leads out of (0.12 m from a wall, a 0.6 m
    // margin at 0.25 m voxels): led out to the nearest free voxel along a segment that gets no
    // closer to the wall than the start, then on.
    let map = open_box();
    let wide = Planner::new(
        map.clone(),
        PlanParams {
            margin_m: 0.6,
            ..PlanParams::default()
        },
    )
    .unwrap();
    let deep = Vector3::new(15.0, 0.12, -2.5);
    let out = wide.plan(deep, Vector3::new(15.0, 8.0, -2.5)).unwrap();
    assert_eq!(out.dense_ned_m[0], deep);
    assert!(map.clearance(&out.dense_ned_m[1]).distance_m >= 0.6);
    let worst = out
        .waypoints_ned_m
        .windows(2)
        .flat_map(|s| (0..=100).map(move |k| s[0] + (s[1] - s[0]) * (f64::from(k) / 100.0)))
        .map(|q| map.clearance(&q).distance_m)
        .fold(f64::INFINITY, f64::min);
    assert!(worst >= 0.12 - 1e-9, "{worst}");
    // A goal that keeps the margin (0.48 m from the wall, a 0.45 m margin) in a voxel whose
    // centre does not (0.375 m): led in from the nearest free voxel, and the path ends on it.
    let mid = Planner::new(
        map.clone(),
        PlanParams {
            margin_m: 0.45,
            ..PlanParams::default()
        },
    )
    .unwrap();
    let goal = Vector3::new(15.0, 9.52, -2.5);
    assert!(!mid.grid().is_free_at(&goal));
    let path = mid.plan(Vector3::new(15.0, 2.0, -2.5), goal).unwrap();
    assert_eq!(path.waypoints_ned_m.last(), Some(&goal));
    // A goal within the margin stays refused: the vehicle would have to stop there.
    assert!(matches!(
        p.plan(w.start_ned_m.unwrap(), near_wall),
        Err(PlanError::Blocked { what: "goal", .. })
    ));
    assert!(matches!(
        p.plan(start, Vector3::new(5.0, 5.0, -10.0)),
        Err(PlanError::Outside { what: "goal", .. })
    ));
    // A grid built at other values than the parameters is refused.
    let other = OccupancyGrid::build(&KnownMap::from_world(&w), 0.5, 0.2).unwrap();
    assert!(matches!(
        plan(&other, start, start, &PlanParams::default()),
        Err(PlanError::GridMismatch { .. })
    ));
    // From and to in the same voxel: one leg.
    let path = p.plan(start, start + Vector3::new(0.05, 0.0, 0.0)).unwrap();
    assert_eq!(path.waypoints_ned_m.len(), 2);
}

#[test]
fn parameters_default_to_seed_2_and_are_validated() {
    let d = PlanParams::default();
    assert_eq!(
        (d.resolution_m, d.margin_m, d.rdp_epsilon_m, d.algorithm),
        (0.25, 0.2, 0.1, Algorithm::AStar)
    );
    let bad = PlanParams {
        rdp_epsilon_m: f64::NAN,
        ..d
    };
    assert!(matches!(
        Planner::new(open_box(), bad),
        Err(PlanError::InvalidParameter {
            name: "rdp_epsilon_m",
            ..
        })
    ));
    let parsed: PlanParams = serde_json::from_str(r#"{"algorithm": "dijkstra"}"#).unwrap();
    assert_eq!(parsed.algorithm, Algorithm::Dijkstra);
    assert_eq!(parsed.resolution_m, 0.25);
}
