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
