//! GPS-denied flight on the stereo camera (issue 17), end to end: `sitl` starts both processes,
//! the simulator's camera sends STEREO_FEATURES over UDP, the autopilot's ES-EKF fuses them
//! against the landmark map, and the summary is checked against the simulator's truth.

use std::path::{Path, PathBuf};
use std::time::Duration;

use serde_json::Value;
use tests::clients::{bin_dir, run_sitl, scratch};

fn sitl(name: &str, args: &[&str]) -> (i32, Value, String) {
    let args = [args, &["--no-gcs", "--no-log"]].concat();
    let sitl_bin = Path::new(env!("CARGO_BIN_EXE_sitl"));
    let r = run_sitl(sitl_bin, &scratch(name), &args, Duration::from_secs(180));
    (r.code, r.summary.unwrap_or(Value::Null), r.stderr)
}

fn num(v: &Value, k: &str) -> f64 {
    v[k].as_f64()
        .unwrap_or_else(|| panic!("summary has no number {k}: {v}"))
}

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// A world no shared map is: an L-shaped room (10 x 7 x 3 m) whose start and goal do not see
/// each other, a block in the middle and a low beam on the way, so the flight turns a corner
/// with different walls in view.
const L_ROOM: &str = r#"{
    "bounds": {"extents": [0, 10, 0, 7, 0, 3]},
    "blocks": [
        {"extents": [4, 10, 0, 4, 0, 3], "color": [0.5, 0.5, 0.5]},
        {"extents": [1.5, 2.5, 2, 3, 0, 3], "color": [1, 0, 0]},
        {"extents": [0, 4, 5, 5.3, 2.2, 3], "color": [0, 0, 1]}
    ],
    "start": [1, 1, 1],
    "goal": [8, 5.5, 1.2]
}"#;

#[test]
fn a_world_no_test_was_tuned_on_is_flown_gps_denied_on_the_stereo_camera() {
    bin_dir();
    let dir = scratch("vio-l-room");
    let world = dir.join("l-room.json");
    std::fs::write(&world, L_ROOM).unwrap();
    let w = world.to_str().unwrap();
    let args = ["--world", w, "--vehicle", "crazyflie", "--gps", "off"];
    let (code, s, err) = sitl("vio-l-room-run", &args);
    assert_eq!((code, s["outcome"].as_str()), (0, Some("landed")), "{err}");
    assert_eq!(s["gps"], "off");
    assert_eq!(s["camera"], true);
    assert_eq!(s["collisions"], 0, "{err}");
    // No GPS at all reached the autopilot; the camera's frames did, and were fused.
    let stats = &s["autopilot_report"]["estimator_stats"];
    assert_eq!(stats["gps_pos"]["accepted"], 0, "{stats}");
    assert_eq!(stats["inputs"]["gps_invalid"], 0, "{stats}");
    assert!(s["vision_frames"].as_u64().unwrap() > 100, "{s}");
    assert!(num(&s, "vision_features_per_frame") > 5.0, "{s}");
    assert!(s["simulator_report"]["camera"]["frames"].as_u64().unwrap() > 100);
    // Where it stopped (the truth) and what it believed at the end.
    assert!(num(&s, "goal_error_m") < 0.2, "{s}");
    assert!(num(&s, "est_final_error_m") < 0.2, "{s}");
    assert!(num(&s, "est_rms_horizontal_m") < 0.1, "{s}");
    assert!(num(&s, "est_drift_percent") < 2.0, "{s}");
    // Bit for bit again, whatever frames the simulator resent (a resent frame carries its
    // features again; the autopilot fuses them once).
    let (_, again, err) = sitl("vio-l-room-again", &args);
    assert_eq!(again["truth_hash"], s["truth_hash"], "{err}");
}

/// The default vehicle on the default mission in the open, GPS lost at 15 s: the downward
/// camera sees the ground's landmarks, the mission is flown to the end and the vehicle lands
/// at home, where it was told.
#[test]
fn a_gps_loss_in_the_open_is_flown_through_on_the_ground_camera() {
    bin_dir();
    let plan = repo().join("missions/examples/default.plan");
    let (code, s, err) = sitl(
        "vio-gps-loss",
        &[
            "--mission",
            plan.to_str().unwrap(),
            "--camera",
            "--fault",
            "gps-off@15",
        ],
    );
    assert_eq!((code, s["outcome"].as_str()), (0, Some("landed")), "{err}");
    assert_eq!(s["gps"], "on");
    assert_eq!(s["camera"], true);
    assert_eq!(s["waypoints_reached"], s["waypoints_total"], "{s}");
    assert!(err.contains("fault gps-off injected"), "{err}");
    assert!(num(&s, "vision_features_per_frame") > 30.0, "{s}");
    assert!(num(&s, "est_final_error_m") < 0.3, "{s}");
    assert!(num(&s, "max_cross_track_m") < 1.0, "{s}");
}
