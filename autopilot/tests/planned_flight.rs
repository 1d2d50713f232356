//! Missions flown through obstacle worlds by the pure autopilot against the pure simulator (no
//! sockets): the autopilot knows the world and plans each leg around its blocks; the test
//! measures the true body's clearance from the blocks at every frame.
//!
//! The simulator knows the world too (it stands the vehicle below `start` and scores the
//! flight, as `sitl --world` does); the autopilot's local origin is the world's origin.

mod common;

use std::ops::ControlFlow;

use autopilot::core::{Autopilot, FlightStatus};
use autopilot::log::{FlightLogConfig, FlightLogger};
use autopilot::observer::FlightObserver;
use autopilot::params::StateSourceKind;
use autopilot::vehicle::{CommandOutcome, FlightMode, VehicleCommand};
use link::airframe::VehicleDoc;
use link::geo::{Geodetic, LocalFrame};
use missions::item::{AltFrame, MissionItem, MissionPosition, MissionType, Plan};
use missions::world::World;
use nalgebra::Vector3;
use simulator::{SimConfig, Simulation};

const ORIGIN: Geodetic = Geodetic {
    lat_deg: 47.397742,
    lon_deg: 8.545594,
    alt_amsl_m: 488.0,
};

struct Flown {
    landed: bool,
    collisions: u64,
    /// Smallest true clearance of the body (centre distance minus radius) while airborne.
    min_clearance_m: f64,
    goal_error_m: f64,
    routes: usize,
    texts: Vec<String>,
}

fn worlds_dir() -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../missions/worlds/course")
}

/// The simulator with `vehicle` and `world` (on the ground below its start), and the autopilot
/// on `source` knowing the world, its local origin the world's origin.
fn in_world(
    world: &World,
    vehicle: &str,
    source: StateSourceKind,
) -> (VehicleDoc, Simulation, Autopilot) {
    let doc = VehicleDoc::load(vehicle).unwrap();
    // The world placed at the origin: the simulator stands the vehicle on the ground below
    // `start` (the floor, or a block's top) and turns a touch of a block into a crash.
    let config = SimConfig {
        home: ORIGIN,
        world: Some(world.clone()),
        ..SimConfig::default()
    };
    let sim = Simulation::from_vehicle(&doc, config).unwrap();
    let mut ap = Autopilot::new(&doc, None, Some(source), Some(ORIGIN), None).unwrap();
    ap.set_world(world.clone());
    (doc, sim, ap)
}

/// Flies takeoff -> goal -> land in `world` with `vehicle`, extra waypoints (world NED) first.
fn fly(world: &World, vehicle: &str, source: StateSourceKind, via: &[Vector3<f64>]) -> Flown {
    let (_doc, mut sim, mut ap) = in_world(world, vehicle, source);
    let world_frame = LocalFrame::new(ORIGIN);
    let start = world.start_ned_m.unwrap();
    let goal = world.goal_ned_m.unwrap();
    // AMSL: home is where the vehicle stands, which may be a block's top.
    let at = |p: &Vector3<f64>| {
        let g = world_frame.to_geodetic(p);
        MissionPosition {
            lat_deg: g.lat_deg,
            lon_deg: g.lon_deg,
            alt_m: g.alt_amsl_m,
            alt_frame: AltFrame::Amsl,
        }
    };
    let mut mission = vec![MissionItem::takeoff(
        ORIGIN.alt_amsl_m - start.z,
        AltFrame::Amsl,
    )];
    for p in via {
        mission.push(MissionItem::waypoint(at(p), 0.0, Some(0.05)));
    }
    // As the launcher's world mission: a second's hold at the goal before the landing.
    mission.push(MissionItem::waypoint(at(&goal), 1.0, Some(0.05)));
    mission.push(MissionItem::land_here());
    let plan = Plan {
        mission,
        ..Plan::default()
    };
    ap.install_plan(MissionType::Mission, &plan);
    let mut obs = FlightObserver::new(&ap, FlightLogger::disabled());
    let mut started = false;
    let mut texts = Vec::new();
    common::fly(&mut sim, &mut ap, 120.0, |ap, s| {
        let events = ap.drain_events();
        for e in &events {
            if let autopilot::vehicle::VehicleEvent::Text(_, t) = e {
                texts.push(t.clone());
            }
        }
        obs.record_events(ap, &events, Vec::new());
        if !started && common::may_arm(ap, s.t_s) {
            assert_eq!(
                ap.command(VehicleCommand::Arm { force: false }),
                CommandOutcome::Accepted
            );
            assert_eq!(
                ap.command(VehicleCommand::SetMode(FlightMode::Mission)),
                CommandOutcome::Accepted
            );
            started = true;
        }
        ControlFlow::Continue(())
    });
    // The simulator's own scoring: the true body against the blocks and the walls while
    // airborne (a block's top under the vehicle is ground), and the stop at the goal.
    let report = sim.world().unwrap().report();
    Flown {
        landed: ap.status() == FlightStatus::Landed && !sim.crashed(),
        collisions: report.collisions,
        min_clearance_m: report.min_clearance_m.unwrap_or(f64::NAN),
        goal_error_m: report.goal_error_m.unwrap_or(f64::NAN),
        routes: obs.routes.len(),
        texts,
    }
}

#[test]
fn the_course_maps_are_flown_to_the_goal_without_touching_a_block() {
    // over_under starts and ends over blocks (the vehicle stands on its first wall, and the
    // descent at the goal passes the last one's side: the landing moves aside); window's goal
    // lands on the block below it.
    for name in ["maze", "over_under", "window", "forest"] {
        let world = World::load(&worlds_dir().join(format!("{name}.json"))).unwrap();
        for source in [StateSourceKind::Truth, StateSourceKind::Eskf] {
            let f = fly(&world, "crazyflie", source, &[]);
            let what = format!("{name} on {source:?}: {:?}", f.texts);
            assert!(f.landed, "{what}");
            assert_eq!(f.collisions, 0, "{what}");
            assert!(f.routes >= 1, "{what}");
            assert!(
                f.min_clearance_m > 0.0,
                "{what}: clearance {}",
                f.min_clearance_m
            );
            assert!(
                f.goal_error_m < 0.2,
                "{what}: goal error {}",
                f.goal_error_m
            );
            eprintln!(
                "{name} {source:?}: clearance {:.3} m, goal error {:.3} m",
                f.min_clearance_m, f.goal_error_m
            );
        }
    }
}

/// Takes off at the maze's start, repositions to its goal (a ground station's "go to"), then
/// returns: both go around the walls.
#[test]
fn a_reposition_and_a_return_in_a_world_go_around_the_blocks() {
    let world = World::load(&worlds_dir().join("maze.json")).unwrap();
    let (doc, mut sim, mut ap) = in_world(&world, "crazyflie", StateSourceKind::Truth);
    let world_frame = LocalFrame::new(ORIGIN);
    let (start, goal) = (world.start_ned_m.unwrap(), world.goal_ned_m.unwrap());
    let dir = std::env::temp_dir().join(format!("planned-flight-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let mut obs = FlightObserver::new(
        &ap,
        FlightLogger::new(FlightLogConfig::new(dir.clone(), "crazyflie")),
    );
    let radius = doc.airframe.collision_radius_m();
    let goal_geo = world_frame.to_geodetic(&goal);
    #[derive(PartialEq, Debug)]
    enum Phase {
        Ground,
        TakingOff,
        Going,
        Returning,
    }
    let mut phase = Phase::Ground;
    let (mut min_clearance, mut closest_to_goal) = (f64::INFINITY, f64::INFINITY);
    common::fly(&mut sim, &mut ap, 120.0, |ap, s| {
        obs.after_step(ap, s.input, s.out);
        let p = world_frame.to_ned(&s.frame.truth.position);
        let still = s.frame.truth.vel_ned_mps.norm() < 0.05;
        match phase {
            Phase::Ground if common::may_arm(ap, s.t_s) => {
                ap.command(VehicleCommand::Arm { force: false });
                let tk = VehicleCommand::Takeoff {
                    alt_amsl_m: Some(ORIGIN.alt_amsl_m - start.z),
                };
                assert_eq!(ap.command(tk), CommandOutcome::Accepted);
                phase = Phase::TakingOff;
            }
            Phase::TakingOff if ap.commander().mode() == FlightMode::Hold && still => {
                let go = VehicleCommand::Reposition {
                    lat_lon: Some((goal_geo.lat_deg, goal_geo.lon_deg)),
                    alt_amsl_m: Some(goal_geo.alt_amsl_m),
                    yaw_rad: None,
                };
                assert_eq!(ap.command(go), CommandOutcome::Accepted);
                phase = Phase::Going;
            }
            Phase::Going if (p - goal).norm() < 0.3 && still => {
                assert_eq!(ap.command(VehicleCommand::Return), CommandOutcome::Accepted);
                phase = Phase::Returning;
            }
            _ => {}
        }
        if phase == Phase::Going {
            closest_to_goal = closest_to_goal.min((p - goal).norm());
        }
        if -p.z > radius + 0.05 && !s.out.landing {
            min_clearance = min_clearance.min(world.clearance(&p).distance_m - radius);
        }
        ControlFlow::Continue(())
    });
    assert_eq!(
        phase,
        Phase::Returning,
        "closest to the goal {closest_to_goal:.2} m"
    );
    assert!(ap.status() == FlightStatus::Landed, "landed back");
    let routes = obs.routes.len();
    assert!(
        routes >= 2,
        "the reposition and the return were planned ({routes})"
    );
    assert!(min_clearance > 0.0, "clearance {min_clearance}");
    let home = world_frame.to_ned(&sim.frame().truth.position);
    assert!(
        ((home - start).xy()).norm() < 0.3,
        "landed at the start: {home:?}"
    );
    // The log's 3D scene has the world's blocks and each planned route.
    let path = obs.log.finish()[0].path.clone();
    let bytes = std::fs::read(&path).unwrap();
    let scene: Vec<String> = mcap::MessageStream::new(&bytes)
        .unwrap()
        .map(|m| m.unwrap())
        .filter(|m| m.channel.topic == "/scene/mission")
        .map(|m| String::from_utf8_lossy(&m.data).into_owned())
        .collect();
    assert!(
        scene.iter().any(|s| s.contains("world")),
        "the world's blocks are drawn"
    );
    // A route's own update names only it (a mission's names its entities, "fence" among them).
    let drawn = scene
        .iter()
        .filter(|s| s.contains("route") && !s.contains("fence"))
        .count();
    assert!(drawn >= routes, "{drawn} route updates for {routes} routes");
    // The review reads the world and the routes back: the blocks flown among and every route
    // planned, as planned (to the scene's 0.1 mm), and draws the top and side views.
    let log = autopilot::log::load(&path).unwrap();
    assert_eq!(log.blocks.len(), world.blocks.len());
    for (b, w) in log.blocks.iter().zip(&world.blocks) {
        let (c, s) = (w.aabb.center_ned_m(), w.aabb.size_m());
        assert!((b.center_ned_m - c).norm() < 1e-4, "{b:?} vs {c} {s}");
        assert!((b.size_ned_m - s).norm() < 1e-9, "{b:?} vs {c} {s}");
    }
    assert_eq!(log.routes.len(), obs.routes.len());
    for (a, b) in log.routes.iter().zip(&obs.routes) {
        assert_eq!(a.to_seq, b.to_seq.map(u32::from));
        assert_eq!(a.points_ned_m.len(), b.points_ned_m.len());
        for (p, q) in a.points_ned_m.iter().zip(&b.points_ned_m) {
            assert!((p - q).norm() < 1e-4, "{p} vs {q}");
        }
        assert!((a.length_m() - b.length_m).abs() < 1e-3);
    }
    let report = autopilot::log::ReviewReport::from_log(&log);
    let w = report.world.as_ref().unwrap();
    assert_eq!((w.blocks, w.routes_planned), (world.blocks.len(), routes));
    let planned: f64 = obs.routes.iter().map(|r| r.length_m).sum();
    assert!((w.planned_length_m - planned).abs() < 1e-3);
    // The true position stayed out of the blocks (the clearance above, with the body radius).
    assert!(w.closest_block_distance_m.unwrap() > radius);
    let plots = autopilot::log::write_plots(&log, &dir.join("plots")).unwrap();
    for view in ["world_top.png", "world_side.png"] {
        let p = dir.join("plots").join(view);
        assert!(plots.contains(&p), "{plots:?}");
        assert!(std::fs::metadata(&p).unwrap().len() > 10_000, "{view}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// An x500 mission in open space with a fence exclusion circle across its straight leg: the
/// leg is planned around it, and the vehicle never enters it (nor comes within its body).
#[test]
fn a_mission_leg_across_a_fence_exclusion_zone_goes_around_it() {
    use missions::item::{FenceItem, FenceZone, LatLon};
    let config = SimConfig::default();
    let frame = LocalFrame::new(config.home);
    let (doc, mut sim, mut ap) = common::sim_and_autopilot("x500", config, StateSourceKind::Eskf);
    let at = |n: f64, e: f64, up: f64| {
        let g = frame.to_geodetic(&Vector3::new(n, e, 0.0));
        MissionPosition::relative_home(g.lat_deg, g.lon_deg, up)
    };
    let (centre, radius) = (Vector3::new(20.0, 1.0, 0.0), 6.0);
    let c = frame.to_geodetic(&centre);
    let plan = Plan {
        mission: vec![
            MissionItem::takeoff(5.0, AltFrame::RelativeHome),
            MissionItem::waypoint(at(40.0, 0.0, 5.0), 0.0, None),
            MissionItem::land_here(),
        ],
        fence: vec![FenceItem::Circle {
            zone: FenceZone::Exclusion,
            center: LatLon {
                lat_deg: c.lat_deg,
                lon_deg: c.lon_deg,
            },
            radius_m: radius,
        }],
        ..Plan::default()
    };
    ap.install_plan(MissionType::Fence, &plan);
    ap.install_plan(MissionType::Mission, &plan);
    let mut obs = FlightObserver::new(&ap, FlightLogger::disabled());
    let (mut started, mut closest, mut far_north) = (false, f64::INFINITY, 0.0f64);
    common::fly(&mut sim, &mut ap, 120.0, |ap, s| {
        obs.after_step(ap, s.input, s.out);
        if !started && common::may_arm(ap, s.t_s) {
            ap.command(VehicleCommand::Arm { force: false });
            ap.command(VehicleCommand::SetMode(FlightMode::Mission));
            started = true;
        }
        let p = frame.to_ned(&s.frame.truth.position);
        closest = closest.min((p - centre).xy().norm() - radius);
        far_north = far_north.max(p.x);
        ControlFlow::Continue(())
    });
    assert_eq!(ap.status(), FlightStatus::Landed);
    assert!(
        far_north > 39.0,
        "reached the waypoint 40 m north ({far_north:.1})"
    );
    assert_eq!(obs.routes.len(), 1, "the leg was planned");
    let body = doc.airframe.collision_radius_m();
    assert!(
        closest > body,
        "closest approach to the zone {closest:.2} m (body {body} m)"
    );
}
