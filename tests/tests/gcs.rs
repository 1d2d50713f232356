//! Real ground-station clients against the real binaries over UDP: pymavlink and MAVSDK-Python
//! (classic gRPC API). Each test runs its own `sitl` serving ground stations, on its own port
//! and data directory (the pymavlink test uses PX4 SITL's default 14550, as users do; it is
//! the only test on that port, and runs in a network namespace of its own where it can, so a
//! `sitl` elsewhere on the machine, which sends to 14550 by default, cannot disturb it).

use std::time::Duration;

use tests::clients::{
    exit_and_stderr, free_tcp_port, free_udp_port, in_own_network_namespace, run_sitl, scratch,
    ServingSitl,
};

fn serve(name: &str, extra: &[&str]) -> ServingSitl {
    let extra: Vec<String> = extra.iter().map(|s| s.to_string()).collect();
    ServingSitl::serve_in(env!("CARGO_BIN_EXE_sitl").as_ref(), &scratch(name), &extra)
}

#[test]
fn pymavlink_uploads_a_wpl_mission_on_14550_flies_it_and_sets_parameters() {
    // 14550 is every sitl's default: alone on it in a network namespace of its own, as root.
    if !in_own_network_namespace(
        "pymavlink_uploads_a_wpl_mission_on_14550_flies_it_and_sets_parameters",
    ) {
        return;
    }
    // Default links (udpout 14550 and 14540), as PX4 SITL.
    let mut sitl = serve("pymavlink", &["--speed", "8"]);
    let work = sitl.dir.display().to_string();
    sitl.run_and_finish(
        "pymavlink_mission.py",
        &["14550".into(), work],
        Duration::from_secs(150),
    );
    // The uploaded mission persisted in the data directory.
    sitl.assert_saved_mission();
}

#[test]
fn mavsdk_classic_flies_takeoff_land_a_mission_with_rtl_and_uploads_a_fence() {
    let port = free_udp_port();
    let link = format!("udpout:127.0.0.1:{port}");
    let mut sitl = serve("mavsdk-classic", &["--gcs", &link, "--speed", "8"]);
    sitl.run_and_finish(
        "mavsdk_classic.py",
        &[port.to_string(), free_tcp_port().to_string()],
        Duration::from_secs(170),
    );
    let plan = sitl.saved_plan();
    assert!(plan.contains("polygons"), "fence stored: {plan}");
}

/// Runs `sitl` to completion with a deadline; returns (exit code, summary, stderr).
fn sitl_run(name: &str, args: &[&str]) -> (i32, serde_json::Value, String) {
    sitl_run_in(&scratch(name), args)
}

/// [`sitl_run`] in a prepared scratch directory (its `data/` is the vehicle's data dir).
fn sitl_run_in(dir: &std::path::Path, args: &[&str]) -> (i32, serde_json::Value, String) {
    let sitl_bin = std::path::Path::new(env!("CARGO_BIN_EXE_sitl"));
    let r = run_sitl(sitl_bin, dir, args, Duration::from_secs(240));
    (r.code, r.summary.unwrap_or_default(), r.stderr)
}

#[test]
fn sitl_mission_uploads_over_mavlink_flies_every_item_and_exits_landed() {
    let plan = tests::clients::repo_root().join("missions/examples/default.plan");
    let (code, s, err) = sitl_run(
        "mission-default",
        &["--mission", plan.to_str().unwrap(), "--no-gcs"],
    );
    assert_eq!(code, 0, "{s}\n{err}");
    assert_eq!(s["outcome"], "landed", "{err}");
    assert!(s["waypoints_total"].as_u64().unwrap() >= 4, "{s}");
    assert_eq!(s["waypoints_reached"], s["waypoints_total"], "{err}");
    let t = s["mission_time_s"].as_f64().unwrap();
    assert!(t > 20.0 && t < 200.0, "mission time {t}");
    assert!(err.contains("uploaded"), "{err}");
}

#[test]
fn sitl_mission_with_a_bad_file_says_what_is_wrong() {
    let dir = scratch("mission-bad");
    let bad = dir.join("bad.plan");
    std::fs::write(&bad, "{\"fileType\": \"Plan\", \"mission\": 3}").unwrap();
    let sitl = || std::process::Command::new(env!("CARGO_BIN_EXE_sitl"));
    let (code, err) =
        exit_and_stderr(sitl().args(["--mission", bad.to_str().unwrap(), "--no-gcs"]));
    assert_eq!(code, Some(1), "{err}");
    assert!(err.contains("bad.plan"), "{err}");
    let (_, err) = exit_and_stderr(sitl().args(["--mission", "/nonexistent/m.plan"]));
    assert!(err.contains("cannot read mission file"));
    // Issue 18: an empty .waypoints file is a bad WPL file, not bad JSON.
    let empty = dir.join("empty.waypoints");
    std::fs::write(&empty, "").unwrap();
    let (code, err) =
        exit_and_stderr(sitl().args(["--mission", empty.to_str().unwrap(), "--no-gcs"]));
    assert_eq!(code, Some(1), "{err}");
    assert!(
        err.contains("empty.waypoints: not a valid QGC WPL 110 waypoints file (the file is empty)")
            && !err.contains("JSON"),
        "{err}"
    );
}

#[test]
fn the_20m_square_at_5ms_in_5ms_wind_stays_within_1m_of_the_track_through_the_mission_protocol() {
    let plan = tests::clients::repo_root().join("missions/examples/square-20m.plan");
    let (code, s, err) = sitl_run(
        "mission-square-wind",
        &[
            "--mission",
            plan.to_str().unwrap(),
            "--wind",
            "5:270",
            "--no-gcs",
        ],
    );
    assert_eq!(code, 0, "{s}\n{err}");
    assert_eq!(s["estimator"], "eskf");
    assert_eq!(s["waypoints_reached"], s["waypoints_total"], "{err}");
    let max = s["max_cross_track_m"].as_f64().expect("max_cross_track_m");
    let rms = s["rms_cross_track_m"].as_f64().expect("rms_cross_track_m");
    assert!(max <= 1.0, "max cross-track {max} m (rms {rms} m)");
    assert!(rms < max && rms > 0.0, "rms {rms}");

    // The flight log tells the same story: modes and arming from the commander, the launcher's
    // commands, every item reached, and the true path deviation the summary scored.
    let r = review_json(&s);
    let timeline = r["timeline"].as_array().unwrap();
    let modes: Vec<&str> = timeline
        .iter()
        .map(|c| c["mode"].as_str().unwrap())
        .collect();
    assert_eq!(modes.first(), Some(&"AUTO.LOITER"), "{modes:?}");
    assert!(modes.contains(&"AUTO.MISSION"), "{modes:?}");
    let armed_at = timeline
        .iter()
        .find(|c| c["armed"] == true)
        .map(|c| c["t_s"].as_f64().unwrap())
        .expect("armed in the log");
    let summary_armed = s["autopilot_report"]["armed_at_s"].as_f64().unwrap();
    assert!(
        (armed_at - summary_armed).abs() < 0.05,
        "{armed_at} vs {summary_armed}"
    );
    assert_eq!(timeline.last().unwrap()["armed"], false);
    let commands: Vec<String> = r["gcs_commands"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c["text"].as_str().unwrap_or_default().to_string())
        .collect();
    assert!(
        commands
            .iter()
            .any(|c| c.contains("MAV_CMD_COMPONENT_ARM_DISARM") && c.contains("ACCEPTED")),
        "{commands:?}"
    );
    let reached = r["mission_items"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|it| it["reached_s"].is_number())
        .count() as u64;
    assert_eq!(
        Some(reached),
        s["waypoints_reached"].as_u64(),
        "{}",
        r["mission_items"]
    );
    // The commander's setpoints are logged: the review scores tracking as the summary does.
    let track = r["tracking_error"]["total"]["max_abs"].as_f64();
    let summary_track = s["max_tracking_error_m"].as_f64().unwrap();
    assert!(
        track.is_some_and(|t| t <= summary_track + 1e-3 && t > 0.8 * summary_track),
        "review tracking {track:?} vs summary {summary_track}"
    );
    let dev = &r["cross_track"]["path_deviation"];
    let (lmax, lrms) = (
        dev["max_abs"].as_f64().unwrap(),
        dev["rms"].as_f64().unwrap(),
    );
    // The log keeps 25 of the score's 250 samples a second.
    assert!(
        lmax <= max + 1e-3 && lmax >= max - 0.1,
        "log max {lmax} vs summary {max}"
    );
    assert!(
        (lrms - rms).abs() <= 0.1 * rms,
        "log rms {lrms} vs summary {rms}"
    );
}

/// `autopilot review --json` of the flight's log.
fn review_json(summary: &serde_json::Value) -> serde_json::Value {
    let log = summary["log_path"].as_str().expect("log_path");
    let out = tests::clients::autopilot_review(&[log, "--json"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

#[test]
fn a_geofence_breach_during_a_mission_returns_home_and_the_log_shows_why() {
    // pymavlink uploads a 20 m square with no fence, then sets GF_MAX_HOR_DIST 12 m and
    // GF_ACTION 3 (return): the same square is refused at upload now (PX4's feasibility
    // check) and the stored one kept; flown, it leaves the fence on its first leg.
    let port = tests::clients::free_udp_port();
    let dir = scratch("mission-geofence");
    let args: Vec<String> = vec![
        "--gcs".into(),
        format!("udpout:127.0.0.1:{port}"),
        "--speed".into(),
        "4".into(),
    ];
    let mut sitl =
        tests::clients::ServingSitl::serve_in(env!("CARGO_BIN_EXE_sitl").as_ref(), &dir, &args);
    let (out, s) = sitl.run_and_finish(
        "geofence_breach.py",
        &[port.to_string()],
        Duration::from_secs(240),
    );
    for line in [
        "accepted without a fence",
        "item 1: outside the geofence: 20 m from home (GF_MAX_HOR_DIST 12 m)",
        "(MIS_DIST_1WP 5 m)",
        "the stored mission is the one accepted before",
        "in flight: Geofence breached",
    ] {
        assert!(out.contains(line), "{line:?} missing:\n{out}");
    }
    let end = &s["simulator_report"]["final_pos_ned_m"];
    let home_dist = (end[0].as_f64().unwrap().powi(2) + end[1].as_f64().unwrap().powi(2)).sqrt();
    assert!(home_dist < 1.5, "landed {home_dist} m from home");

    let r = review_json(&s);
    let failsafes = r["failsafes"].as_array().unwrap();
    assert_eq!(failsafes.len(), 2, "triggered, then cleared: {failsafes:?}");
    let first = failsafes[0]["text"].as_str().unwrap();
    assert!(
        first.contains("geofence") && first.contains("rtl"),
        "{first}"
    );
    let timeline = r["timeline"].as_array().unwrap();
    let t_rtl = timeline
        .iter()
        .find(|c| c["mode"] == "AUTO.RTL")
        .map(|c| c["t_s"].as_f64().unwrap())
        .expect("AUTO.RTL in the mode timeline");
    let t_breach = failsafes[0]["t_s"].as_f64().unwrap();
    assert!(
        (t_rtl - t_breach).abs() < 0.05,
        "RTL at {t_rtl} s, breach at {t_breach} s"
    );

    // Foxglove's 3D panel gets the fence: the GF_MAX_HOR_DIST circle around home (radius about
    // its centre; home is where the position first became valid, near the origin), read back
    // with the independent `mcap` reader.
    let script = r#"
import json, math, sys
from mcap.reader import make_reader
with open(sys.argv[1], 'rb') as f:
    for _, ch, m in make_reader(f).iter_messages(topics=['/scene/mission']):
        for e in json.loads(m.data)['entities']:
            if e['id'] == 'fence':
                pts = e['lines'][0]['points']
                cx = sum(p['x'] for p in pts) / len(pts)
                cy = sum(p['y'] for p in pts) / len(pts)
                r = [math.hypot(p['x'] - cx, p['y'] - cy) for p in pts]
                print(len(pts), min(r), max(r))
"#;
    let out = std::process::Command::new(tests::clients::python())
        .args(["-c", script, s["log_path"].as_str().unwrap()])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    let line = text.lines().last().unwrap_or_default();
    let v: Vec<f64> = line
        .split_whitespace()
        .filter_map(|x| x.parse().ok())
        .collect();
    assert!(
        v.len() == 3 && v[0] >= 36.0 && (v[1] - 12.0).abs() < 0.01 && (v[2] - 12.0).abs() < 0.01,
        "fence in /scene/mission: {text} {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn a_mission_flown_through_the_mission_protocol_repeats_bit_for_bit() {
    let plan = tests::clients::repo_root().join("missions/examples/default.plan");
    let args = ["--mission", plan.to_str().unwrap(), "--no-gcs", "--no-log"];
    let (c1, a, e1) = sitl_run("mission-repeat-1", &args);
    let (c2, b, e2) = sitl_run("mission-repeat-2", &args);
    assert_eq!((c1, c2), (0, 0), "{e1}\n{e2}");
    assert_eq!(a["outcome"], "landed", "{e1}");
    for key in [
        "truth_hash",
        "sim_time_s",
        "max_cross_track_m",
        "mission_time_s",
    ] {
        assert_eq!(a[key], b[key], "{key} differs between two runs");
    }
    assert!(e1.contains("holding simulated time"), "{e1}");
}

#[test]
fn sitl_replays_seed_1_section_iv_with_figures_and_a_table() {
    let dir = scratch("qball-paper");
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_sitl"))
        .args(["--scenario", "qball-paper", "--work-dir"])
        .arg(dir.join("fig"))
        .arg("--summary-json")
        .arg(dir.join("s.json"))
        .output()
        .unwrap();
    let table = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    for needle in ["   75   fly-by", "  100 fly-over", "noise + KF"] {
        assert!(table.contains(needle), "{needle:?} not in\n{table}");
    }
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("s.json")).unwrap()).unwrap();
    let figures = s["figures"].as_array().unwrap();
    assert!(figures.len() >= 6, "{s}");
    for f in figures {
        let p = std::path::Path::new(f.as_str().unwrap());
        let bytes = std::fs::read(p).unwrap();
        assert!(
            bytes.starts_with(b"\x89PNG") && bytes.len() > 10_000,
            "{}",
            p.display()
        );
    }
}

/// VIBRATION, ACTUATOR_OUTPUT_STATUS and WIND_COV on request (issue 20's telemetry streams),
/// read by pymavlink through a hover in a 4 m/s wind from the west: the motors near hover,
/// nothing clipped, the estimator's wind within 1.5 m/s of the simulated one.
#[test]
fn vibration_actuator_outputs_and_the_estimated_wind_stream_on_request() {
    let port = tests::clients::free_udp_port();
    let dir = scratch("streams-wind");
    let args: Vec<String> = [
        "--gcs",
        &format!("udpout:127.0.0.1:{port}"),
        "--speed",
        "4",
        "--wind",
        "4:270",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    let mut sitl =
        tests::clients::ServingSitl::serve_in(env!("CARGO_BIN_EXE_sitl").as_ref(), &dir, &args);
    let (out, _) = sitl.run_and_finish(
        "streams.py",
        &[port.to_string(), "0".into(), "4".into()],
        Duration::from_secs(120),
    );
    assert!(out.contains("hover: motors"), "{out}");
}
