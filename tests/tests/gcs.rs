//! Real ground-station clients against the real binaries over UDP: pymavlink and MAVSDK-Python
//! (classic gRPC API). Each test runs its own `sitl` serving ground stations, on its own port
//! and data directory (the pymavlink test uses PX4 SITL's default 14550, as users do; it is
//! the only test on that port).

use std::time::Duration;

use tests::clients::{free_tcp_port, free_udp_port, run_client, scratch, ServingSitl};

fn serve(name: &str, extra: &[&str]) -> ServingSitl {
    let dir = scratch(name);
    let mut args: Vec<String> = vec!["--data-dir".into(), dir.join("data").display().to_string()];
    args.extend(extra.iter().map(|s| s.to_string()));
    ServingSitl::start(env!("CARGO_BIN_EXE_sitl").as_ref(), &dir, &args)
}

fn check(name: &str, sitl: &mut ServingSitl, ok: bool, out: &str) {
    let summary = sitl.stop(Duration::from_secs(10));
    assert!(
        ok,
        "{name} client failed:\n{out}\n--- sitl ---\n{}",
        sitl.log()
    );
    assert_ne!(
        summary["outcome"],
        "crashed",
        "the vehicle crashed:\n{}",
        sitl.log()
    );
}

#[test]
fn pymavlink_uploads_a_wpl_mission_on_14550_flies_it_and_sets_parameters() {
    // Default links (udpout 14550 and 14540), as PX4 SITL.
    let mut sitl = serve("pymavlink", &["--speed", "8"]);
    let work = sitl.dir.display().to_string();
    let (ok, out) = run_client(
        "pymavlink_mission.py",
        &["14550".into(), work],
        Duration::from_secs(150),
    );
    check("pymavlink", &mut sitl, ok, &out);
    // The uploaded mission persisted in the data directory.
    let plan = std::fs::read_to_string(sitl.dir.join("data/plan.plan")).expect("plan saved");
    assert!(plan.contains("\"command\": 16"), "{plan}");
}

#[test]
fn mavsdk_classic_flies_takeoff_land_a_mission_with_rtl_and_uploads_a_fence() {
    let port = free_udp_port();
    let link = format!("udpout:127.0.0.1:{port}");
    let mut sitl = serve("mavsdk-classic", &["--gcs", &link, "--speed", "8"]);
    let (ok, out) = run_client(
        "mavsdk_classic.py",
        &[port.to_string(), free_tcp_port().to_string()],
        Duration::from_secs(170),
    );
    check("MAVSDK classic", &mut sitl, ok, &out);
    let plan = std::fs::read_to_string(sitl.dir.join("data/plan.plan")).expect("plan saved");
    assert!(plan.contains("polygons"), "fence stored: {plan}");
}

/// Runs `sitl` to completion with a deadline; returns (exit code, summary, stderr).
fn sitl_run(name: &str, args: &[&str]) -> (i32, serde_json::Value, String) {
    let dir = scratch(name);
    let summary = dir.join("summary.json");
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_sitl"))
        .args(args)
        .arg("--data-dir")
        .arg(dir.join("data"))
        .arg("--work-dir")
        .arg(dir.join("work"))
        .arg("--summary-json")
        .arg(&summary)
        .stdin(std::process::Stdio::null())
        .stdout(std::process::Stdio::null())
        .stderr(std::fs::File::create(dir.join("err.log")).unwrap())
        .spawn()
        .unwrap();
    let start = std::time::Instant::now();
    let code = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s.code().unwrap_or(-1);
        }
        if start.elapsed() > Duration::from_secs(240) {
            let _ = child.kill();
            panic!("sitl did not finish in 240 s");
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    let err = std::fs::read_to_string(dir.join("err.log")).unwrap_or_default();
    let s = std::fs::read_to_string(&summary)
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok())
        .unwrap_or(serde_json::Value::Null);
    (code, s, err)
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
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_sitl"))
        .args(["--mission", bad.to_str().unwrap(), "--no-gcs"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(err.contains("bad.plan"), "{err}");
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_sitl"))
        .args(["--mission", "/nonexistent/m.plan"])
        .output()
        .unwrap();
    assert!(String::from_utf8_lossy(&out.stderr).contains("cannot read mission file"));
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
