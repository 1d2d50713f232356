//! A real client (pymavlink) flies a mission around fence exclusion zones over UDP: the
//! exclusion circle and polygon it uploads lie across the mission's straight legs, and the
//! positions the vehicle reports never come within its body radius of them. With planning
//! switched off (PLN_ENABLE 0 over MAVLink) the same client check sees the vehicle enter the
//! circle, so the check is shown to catch an entry. Each test runs its own `sitl` on its own
//! port and data directory.

use std::time::Duration;

use link::airframe::{VehicleDoc, DEFAULT_VEHICLE};
use tests::clients::{free_udp_port, run_client, scratch, ServingSitl};

/// `sitl` serving a ground station on `udpout:127.0.0.1:PORT` at 8 times real time (the
/// default vehicle, no world), and the client's output once it ran.
fn fly(name: &str, extra: &[&str]) -> (ServingSitl, bool, String) {
    let port = free_udp_port();
    let args: Vec<String> = vec![
        "--gcs".into(),
        format!("udpout:127.0.0.1:{port}"),
        "--speed".into(),
        "8".into(),
    ];
    let sitl = ServingSitl::serve_in(env!("CARGO_BIN_EXE_sitl").as_ref(), &scratch(name), &args);
    let body = VehicleDoc::load(DEFAULT_VEHICLE)
        .expect("stock vehicle")
        .airframe
        .collision_radius_m();
    let mut client_args = vec![port.to_string(), body.to_string()];
    client_args.extend(extra.iter().map(|s| s.to_string()));
    let (ok, out) = run_client("fence_exclusion.py", &client_args, Duration::from_secs(100));
    (sitl, ok, out)
}

#[test]
fn pymavlink_mission_across_fence_exclusion_zones_goes_around_them_and_reaches_every_item() {
    let (mut sitl, ok, out) = fly("fence-exclusion", &[]);
    let summary = sitl.finish("fence_exclusion.py", ok, &out);
    println!("{out}");
    // The autopilot's own word (it tells ground stations nothing of a route): the run of
    // waypoints across the zones was planned.
    let log = sitl.log();
    assert!(log.contains("route planned to item 2"), "no route:\n{log}");
    // And its report (a serving `sitl` stopped by Ctrl-C is "aborted"; `finish` checked that
    // nothing crashed).
    let ap = &summary["autopilot_report"];
    assert_eq!(ap["routes_planned"], 1, "{summary}");
    assert_eq!(
        ap["items_reached"],
        serde_json::json!([0, 1, 2, 3]),
        "{summary}"
    );
    assert_eq!(ap["fence_items"], 6, "{summary}");
}

#[test]
fn with_planning_off_the_same_check_sees_the_vehicle_enter_the_circle() {
    let (mut sitl, ok, out) = fly("fence-exclusion-off", &["--planning-off"]);
    sitl.stop(Duration::from_secs(10));
    println!("{out}");
    assert!(!ok, "the client passed with planning off:\n{out}");
    assert!(!sitl.log().contains("route planned"), "{}", sitl.log());
    assert!(
        out.contains("planning off (PLN_ENABLE 0)")
            && out.contains("FAIL: the vehicle entered the exclusion circle"),
        "the client failed, but not on entering the circle:\n{out}\n--- sitl ---\n{}",
        sitl.log()
    );
}
