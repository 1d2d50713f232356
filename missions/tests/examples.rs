//! The example plans in `missions/examples/` load, validate, are in the form the writers
//! produce, and fly what their names say.

use std::path::{Path, PathBuf};

use link::geo::{Geodetic, LocalFrame};
use missions::{
    load_plan_file, plan, wpl, AltFrame, FenceZone, Geofence, MissionItem, Plan, PlanItem,
};
use nalgebra::Vector3;

fn examples_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("examples")
}

fn example(name: &str) -> Plan {
    load_plan_file(&examples_dir().join(name)).unwrap_or_else(|e| panic!("{e}"))
}

/// North/east offsets from the planned home, m, of every item with a position.
fn offsets_ne_m(plan: &Plan) -> Vec<(f64, f64)> {
    let frame = LocalFrame::new(plan.planned_home.expect("planned home"));
    plan.mission
        .iter()
        .filter_map(MissionItem::position)
        .map(|p| {
            let ned = frame.to_ned(&Geodetic {
                lat_deg: p.lat_deg,
                lon_deg: p.lon_deg,
                alt_amsl_m: frame.home.alt_amsl_m,
            });
            (ned.x, ned.y)
        })
        .collect()
}

#[test]
fn every_example_loads_validates_and_is_in_canonical_form() {
    let mut seen = 0;
    for entry in std::fs::read_dir(examples_dir()).unwrap() {
        let path = entry.unwrap().path();
        let text = std::fs::read_to_string(&path).unwrap();
        let loaded = load_plan_file(&path).unwrap_or_else(|e| panic!("{e}"));
        loaded
            .validate()
            .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        assert!(!loaded.mission.is_empty(), "{}", path.display());
        assert_eq!(
            loaded.planned_home,
            Some(Geodetic::DEFAULT_HOME),
            "{}",
            path.display()
        );
        let rewritten = match path.extension().and_then(|e| e.to_str()) {
            Some("plan") => plan::write_plan(&loaded).unwrap(),
            Some("waypoints") => wpl::WaypointFile::parse(&text).unwrap().to_text().unwrap(),
            _ => panic!("unexpected file {}", path.display()),
        };
        assert_eq!(
            rewritten,
            text,
            "{} is not in canonical form",
            path.display()
        );
        // Every item survives the trip to the vehicle and back exactly (coordinates are degE7).
        for (seq, item) in loaded.mission.iter().enumerate() {
            let m = item.to_mission_item_int(seq as u16, 1, 1);
            assert_eq!(&MissionItem::from_mission_item_int(&m).unwrap(), item);
        }
        seen += 1;
    }
    assert_eq!(seen, 4);
}

#[test]
fn square_is_four_corners_20_m_apart_around_home() {
    let plan = example("square-20m.plan");
    assert!(matches!(
        plan.mission[0],
        MissionItem::NavTakeoff {
            alt_m: 10.0,
            alt_frame: AltFrame::RelativeHome,
            ..
        }
    ));
    assert_eq!(plan.mission.last(), Some(&MissionItem::NavReturnToLaunch));
    let corners: Vec<(f64, f64)> = offsets_ne_m(&plan).into_iter().skip(1).collect();
    assert_eq!(corners.len(), 4);
    for (n, e) in &corners {
        assert!(
            (n.abs() - 10.0).abs() < 0.05 && (e.abs() - 10.0).abs() < 0.05,
            "{n} {e}"
        );
    }
    for w in corners.windows(2) {
        let d = ((w[1].0 - w[0].0).powi(2) + (w[1].1 - w[0].1).powi(2)).sqrt();
        assert!((d - 20.0).abs() < 0.05, "{d}");
    }
}

#[test]
fn default_plan_is_short_and_has_speed_loiter_and_rtl() {
    let plan = example("default.plan");
    assert!(matches!(
        plan.mission[0],
        MissionItem::NavTakeoff { alt_m: 5.0, .. }
    ));
    assert!(plan
        .mission
        .iter()
        .any(|i| matches!(i, MissionItem::DoChangeSpeed { .. })));
    assert!(plan
        .mission
        .iter()
        .any(|i| matches!(i, MissionItem::NavLoiterTime { time_s: 3.0, .. })));
    let waypoints = plan
        .mission
        .iter()
        .filter(|i| matches!(i, MissionItem::NavWaypoint { .. }))
        .count();
    assert!((3..=4).contains(&waypoints));
    assert_eq!(plan.mission.last(), Some(&MissionItem::NavReturnToLaunch));
    for (n, e) in offsets_ne_m(&plan) {
        assert!(n.hypot(e) <= 30.0, "{n} {e}");
    }
}

fn inside(polygon: &[(f64, f64)], (x, y): (f64, f64)) -> bool {
    let mut inside = false;
    let mut j = polygon.len() - 1;
    for i in 0..polygon.len() {
        let ((xi, yi), (xj, yj)) = (polygon[i], polygon[j]);
        if (yi > y) != (yj > y) && x < (xj - xi) * (y - yi) / (yj - yi) + xi {
            inside = !inside;
        }
        j = i;
    }
    inside
}

#[test]
fn fenced_mission_and_rally_point_lie_inside_the_inclusion_polygon() {
    let plan = example("with-fence.plan");
    let fence = Geofence::from_items(&plan.fence).unwrap();
    assert_eq!(fence.polygons.len(), 1);
    assert_eq!(fence.polygons[0].zone, FenceZone::Inclusion { group: 0 });
    assert_eq!(plan.rally.len(), 1);
    let frame = LocalFrame::new(plan.planned_home.unwrap());
    let ne = |lat_deg, lon_deg| {
        let v: Vector3<f64> = frame.to_ned(&Geodetic {
            lat_deg,
            lon_deg,
            alt_amsl_m: frame.home.alt_amsl_m,
        });
        (v.x, v.y)
    };
    let polygon: Vec<(f64, f64)> = fence.polygons[0]
        .vertices
        .iter()
        .map(|v| ne(v.lat_deg, v.lon_deg))
        .collect();
    for p in offsets_ne_m(&plan) {
        assert!(inside(&polygon, p), "{p:?}");
    }
    let r = plan.rally[0].position;
    assert!(inside(&polygon, ne(r.lat_deg, r.lon_deg)));
}

#[test]
fn lawnmower_has_home_line_and_eight_waypoints() {
    let text = std::fs::read_to_string(examples_dir().join("survey-lawnmower.waypoints")).unwrap();
    let file = wpl::WaypointFile::parse(&text).unwrap();
    assert_eq!(file.home.alt_frame, AltFrame::Amsl);
    let waypoints = file
        .mission
        .iter()
        .filter(|i| matches!(i, MissionItem::NavWaypoint { .. }))
        .count();
    assert_eq!(waypoints, 8);
    // MAVProxy uploads the home line too: one more item than the mission.
    let wire = file.to_wire_items(1, 1, missions::ItemEncoding::Int);
    assert_eq!(wire.len(), file.mission.len() + 1);
}
