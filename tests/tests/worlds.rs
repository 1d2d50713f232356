//! Obstacle worlds end to end: `sitl --world` with the real `simulator` and `autopilot`
//! processes over UDP, the mission uploaded through the MAVLink mission protocol.
//!
//! The collision check itself (a vehicle driven into a block, the block named, the floor not a
//! wall) is tested in the simulator crate on the pure `Simulation`; these tests are about what
//! the launcher and the processes make of a world: a clear course flown and scored, broken or
//! unflyable files refused naming the file and the field, and `impossible.json` read as it is.
//!
//! They need the release binaries: `cargo build --release --workspace`.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

use serde_json::Value;
use tests::clients::{bin_dir, exit_and_stderr, run_sitl, scratch};

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// Runs `sitl --no-gcs` with `args`; (exit code, summary or null, stderr).
fn sitl(name: &str, args: &[&str]) -> (i32, Value, String) {
    let args = [args, &["--no-gcs", "--no-log"]].concat();
    let sitl_bin = Path::new(env!("CARGO_BIN_EXE_sitl"));
    let r = run_sitl(sitl_bin, &scratch(name), &args, Duration::from_secs(120));
    (r.code, r.summary.unwrap_or(Value::Null), r.stderr)
}

fn num(v: &Value, k: &str) -> f64 {
    v[k].as_f64()
        .unwrap_or_else(|| panic!("summary has no number {k}: {v}"))
}

/// `missions/worlds/pillars.json`: an 8 x 4 x 3 m hall, start (1.5, 2, 1) and goal
/// (6.5, 2, 1); two pillars 1 m to either side of the straight line and a lintel 1 m above
/// it. Without planning the vehicle flies that straight line.
const PILLARS: &str = "missions/worlds/pillars.json";

#[test]
fn a_clear_world_is_flown_from_start_to_goal_and_scored() {
    bin_dir();
    let world = repo().join(PILLARS);
    let w = world.to_str().unwrap();
    let (code, s, err) = sitl("world-pillars", &["--world", w, "--vehicle", "crazyflie"]);
    assert_eq!((code, s["outcome"].as_str()), (0, Some("landed")), "{err}");
    assert_eq!(s["world"], w);
    assert_eq!(s["collisions"], 0, "{err}");
    assert!(s["collision"].is_null());
    assert_eq!(s["waypoints_reached"], 3, "take-off, goal, land: {s}");
    // Stopped near the goal: the crazyflie carries its stereo camera, so the ES-EKF fuses the
    // hall's landmarks beside GPS and is within centimetres (0.008-0.042 m over seeds 1-5;
    // on GPS alone, `--camera off`, 0.11-0.15 m).
    assert_eq!(s["camera"], true, "the vehicle file's camera");
    let goal_error = num(&s, "goal_error_m");
    assert!(goal_error < 0.1, "{goal_error}");
    // The nearest obstacles are 1 m from the straight line; the body is 0.1 m.
    let clearance = num(&s, "min_clearance_m");
    assert!(clearance > 0.5 && clearance < 0.95, "{clearance}");
    // 5 m at the crazyflie's cruise speed, from the start of the horizontal flight.
    let t = num(&s, "time_to_goal_s");
    assert!(t > 1.0 && t < 15.0, "{t}");
    // The 5 m leg, plus what the body wanders on the estimate at the goal until it holds
    // still there (< 0.05 m/s): 5.03-5.33 m over seeds 1-5 (on GPS alone 5.1-6.2 m).
    let path = num(&s, "path_length_m");
    assert!(path > 4.5 && path < 5.8, "{path}");
    assert!(
        s.get("planning_ms").is_some(),
        "the key is there (null until planning reports)"
    );
    // The simulator started the vehicle on the floor below start and says where.
    let r = &s["simulator_report"];
    assert_eq!(r["spawn_world_m"], serde_json::json!([1.5, 2.0, 0.0]));
    assert_eq!(r["body_radius_m"], 0.1);
    let left = r["left_start_at_s"].as_f64().unwrap();
    let stopped = r["stopped_at_goal_s"].as_f64().unwrap();
    assert!((stopped - left - t).abs() < 1e-9);
    assert!(
        err.contains("world") && err.contains("0 collision(s)"),
        "{err}"
    );

    // Bit for bit again.
    let (_, again, err) = sitl(
        "world-pillars-again",
        &["--world", w, "--vehicle", "crazyflie"],
    );
    assert_eq!(again["truth_hash"], s["truth_hash"], "{err}");
    assert_eq!(again["time_to_goal_s"], s["time_to_goal_s"]);
}

#[test]
fn broken_or_unflyable_world_files_are_refused_naming_the_file_and_the_field() {
    let dir = scratch("world-broken");
    let broken = dir.join("broken.json");
    std::fs::write(
        &broken,
        r#"{"bounds": {"extents": [0, 10, 0, 10, 0, 3]},
            "blocks": [{"extents": [5, 4, 0, 1, 0, 1]}], "start": [1, 1, 1], "goal": [9, 9, 1]}"#,
    )
    .unwrap();
    // Start 0.2 m from the west wall: fine for a crazyflie (0.1 m), not for an x500 (0.37 m).
    let tight = dir.join("tight.json");
    std::fs::write(
        &tight,
        r#"{"bounds": {"extents": [0, 10, 0, 10, 0, 3]}, "blocks": [],
            "start": [0.2, 5, 1], "goal": [9, 5, 1]}"#,
    )
    .unwrap();
    let cases: [(&Path, &str, &str); 3] = [
        (
            &broken,
            "x500",
            "broken.json: blocks[0].extents: xmin 5 > xmax 4",
        ),
        (
            &tight,
            "x500",
            "tight.json: start: the vehicle's body (radius 0.37 m)",
        ),
        (
            Path::new("/nonexistent/w.json"),
            "x500",
            "/nonexistent/w.json: ",
        ),
    ];
    for (file, vehicle, message) in cases {
        let f = file.to_str().unwrap();
        let sitl = PathBuf::from(env!("CARGO_BIN_EXE_sitl"));
        let mut runs = vec![
            ("", sitl, vec!["--vehicle", vehicle, "--no-gcs", "--no-log"]),
            // The simulator alone says the same.
            (
                "simulator: ",
                bin_dir().join("simulator"),
                vec!["--vehicle", vehicle, "--port", "0"],
            ),
        ];
        // And the autopilot reads the file the same way (the tight start is the simulator's
        // business: the autopilot does not check the body against the walls).
        if file != tight {
            let args = vec!["--no-gcs", "--no-log", "--sim", "127.0.0.1:9"];
            runs.push(("autopilot: ", bin_dir().join("autopilot"), args));
        }
        for (who, bin, args) in runs {
            let (code, err) = exit_and_stderr(Command::new(bin).args(["--world", f]).args(args));
            assert_eq!(code, Some(1), "{err}");
            assert!(err.contains(message), "{who}{err} lacks {message:?}");
        }
    }
    // A world with a scenario: refused by the command line.
    let out = Command::new(env!("CARGO_BIN_EXE_sitl"))
        .args(["--world", tight.to_str().unwrap(), "--scenario", "hover"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2), "clap's usage error");
    assert!(String::from_utf8_lossy(&out.stderr).contains("--scenario"));
}

/// `impossible.json` has the non-JSON `Infinity` the course's files use and a wall across the
/// whole hall between start and goal. It loads, and the vehicle refuses the mission because
/// no path exists: never flown.
#[test]
fn impossible_json_loads_and_its_flight_never_lands() {
    bin_dir();
    let shared = repo().join("missions/worlds/course/impossible.json");
    let (code, s, err) = sitl(
        "world-impossible",
        &[
            "--world",
            shared.to_str().unwrap(),
            "--vehicle",
            "crazyflie",
        ],
    );
    // The autopilot finds no way to the goal and refuses the mission at upload, naming the
    // item; nothing is flown.
    assert_eq!(s["outcome"], "mission_rejected", "{s}\n{err}");
    assert_eq!(code, 5, "{err}");
    let message = s["message"].as_str().unwrap();
    assert!(
        message.contains("mission item 1") && message.contains("no way around the obstacles"),
        "{message}"
    );
    assert_eq!(s["collisions"], 0, "{s}");
}

/// The vehicle NACKs an upload (here: more items than it holds); the launcher says so, with the
/// vehicle's result and reason, and exits 5.
#[test]
fn a_mission_the_vehicle_rejects_is_reported_with_its_reason() {
    bin_dir();
    let dir = scratch("world-rejected");
    let mut text =
        String::from("QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\t0\t47.397742\t8.545594\t488\t1\n");
    for i in 1..=2001 {
        text.push_str(&format!(
            "{i}\t0\t3\t16\t0\t0\t0\t0\t47.3978\t8.5456\t5\t1\n"
        ));
    }
    let file = dir.join("big.waypoints");
    std::fs::write(&file, text).unwrap();
    let (code, s, err) = sitl("world-rejected-run", &["--mission", file.to_str().unwrap()]);
    assert_eq!(
        (code, s["outcome"].as_str()),
        (5, Some("mission_rejected")),
        "{err}"
    );
    let m = s["message"].as_str().unwrap();
    assert!(
        m.starts_with("the vehicle rejected the mission: MAV_MISSION_NO_SPACE")
            && m.contains("mission upload rejected"),
        "{m}"
    );
}

/// A world the vehicle does not know: an 8 x 6 x 3 m room with a wall across the straight
/// line from start to goal, its gap at the east end; and a pocket (a U of walls open towards
/// the start) in front of the wall, so that the local goal straight ahead leads into a dead end.
const UNKNOWN_ROOM: &str = r#"{
    "bounds": {"extents": [0, 8, 0, 7, 0, 3]},
    "blocks": [
        {"extents": [0.0, 6.0, 4.4, 4.6, 0.0, 3.0], "color": [1, 0, 0]},
        {"extents": [2.5, 5.5, 3.2, 3.4, 0.0, 3.0]},
        {"extents": [2.5, 2.7, 2.2, 3.4, 0.0, 3.0]},
        {"extents": [5.3, 5.5, 2.2, 3.4, 0.0, 3.0]}
    ],
    "start": [4.0, 1.0, 1.0],
    "goal": [4.0, 6.0, 1.0]
}"#;

#[test]
fn an_unknown_world_is_explored_with_the_range_sensor_and_flown_without_a_collision() {
    bin_dir();
    let dir = scratch("world-explore");
    let world = dir.join("unknown-room.json");
    std::fs::write(&world, UNKNOWN_ROOM).unwrap();
    let w = world.to_str().unwrap();
    let (code, s, err) = sitl(
        "world-explore-run",
        &["--world", w, "--explore", "--vehicle", "crazyflie"],
    );
    assert_eq!((code, s["outcome"].as_str()), (0, Some("landed")), "{err}");
    assert_eq!(s["explore"], true);
    // The crazyflie's carried camera stays off: there is no landmark map to fuse it against.
    assert_eq!(s["camera"], false);
    assert_eq!(s["collisions"], 0, "{err}");
    let ap = &s["autopilot_report"];
    // The autopilot was told the bounds only, and found the walls with its scans.
    assert!(ap["world"].is_null(), "{ap}");
    assert!(ap["scans"].as_u64().unwrap() > 50, "{ap}");
    assert!(ap["map_occupied_voxels"].as_u64().unwrap() > 500, "{ap}");
    // The straight line runs into the pocket and the wall: the plan changed on the way.
    let replans = s["replans"].as_u64().unwrap();
    let collision = s["replans_collision"].as_u64().unwrap();
    let periodic = s["replans_periodic"].as_u64().unwrap();
    assert!(collision >= 1 && periodic >= 1, "{s}");
    assert!(replans >= collision + periodic, "{s}");
    assert!(num(&s, "goal_error_m") < 0.3, "{s}");
    // Out of the pocket and round the wall's east end (at least 2 x 2.2 m further than the
    // 5 m straight line).
    assert!(num(&s, "path_length_m") > 8.0, "{s}");
    assert!(num(&s, "min_clearance_m") > 0.0, "{s}");
    // The same flight again, bit for bit, whatever frames the simulator had to resend (a
    // resent frame carries its scan again).
    let (_, again, err) = sitl(
        "world-explore-again",
        &["--world", w, "--explore", "--vehicle", "crazyflie"],
    );
    assert_eq!(again["truth_hash"], s["truth_hash"], "{err}");
    assert_eq!(again["replans"], s["replans"]);
}
