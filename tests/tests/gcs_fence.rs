//! A real client (pymavlink) flies a mission around fence exclusion zones over UDP: the
//! exclusion circle and polygon it uploads lie across the mission's straight legs, and the
//! positions the vehicle reports never come within its body radius of them. With planning
//! switched off (PLN_ENABLE 0 over MAVLink) the same client check sees the vehicle enter the
//! circle, so the check is shown to catch an entry. The true path in the flight log (every
//! sample the log keeps, read back with the review's reader) is checked against the same zones,
//! so a stretch between two reported positions the client cannot vouch for (its streams run on
//! the wall clock; a busy machine stalls them) is still covered. Each test runs its own `sitl`
//! on its own port and data directory.

use std::time::Duration;

use autopilot::log::review;
use link::airframe::{VehicleDoc, DEFAULT_VEHICLE};
use link::geo::{Geodetic, LocalFrame};
use nalgebra::{Vector2, Vector3};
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
    let mut client_args = vec![
        port.to_string(),
        body.to_string(),
        "--log-checked".to_string(),
    ];
    client_args.extend(extra.iter().map(|s| s.to_string()));
    let (ok, out) = run_client("fence_exclusion.py", &client_args, Duration::from_secs(100));
    (sitl, ok, out)
}

/// The body's least clearance from each zone over the flight log's true path, m (negative:
/// inside), with the number of samples; the zones from the client's `ZONES` line (lat/lon).
fn true_clearances(out: &str, summary: &serde_json::Value) -> ((f64, f64), usize) {
    let line = out
        .lines()
        .find_map(|l| l.strip_prefix("ZONES "))
        .unwrap_or_else(|| panic!("no ZONES line:\n{out}"));
    let z: serde_json::Value = serde_json::from_str(line).expect("ZONES json");
    let f = |v: &serde_json::Value| v.as_f64().expect("number");
    let frame = LocalFrame::new(Geodetic::new(f(&z["home"][0]), f(&z["home"][1]), 0.0).unwrap());
    let ne = |lat: f64, lon: f64| {
        let p = frame.to_ned(&Geodetic::new(lat, lon, 0.0).unwrap());
        Vector2::new(p.x, p.y)
    };
    let c = &z["circle"];
    let centre = ne(f(&c["center"][0]), f(&c["center"][1]));
    let radius = f(&c["radius_m"]);
    let poly: Vec<Vector2<f64>> = z["polygon"]
        .as_array()
        .expect("polygon")
        .iter()
        .map(|v| ne(f(&v[0]), f(&v[1])))
        .collect();
    let polygon_distance = |p: Vector2<f64>| {
        let mut inside = false;
        let mut d = f64::INFINITY;
        for k in 0..poly.len() {
            let (a, b) = (poly[k], poly[(k + 1) % poly.len()]);
            if (a.y > p.y) != (b.y > p.y) && p.x < a.x + (p.y - a.y) * (b.x - a.x) / (b.y - a.y) {
                inside = !inside;
            }
            let t = ((p - a).dot(&(b - a)) / (b - a).norm_squared()).clamp(0.0, 1.0);
            d = d.min((p - a - (b - a) * t).norm());
        }
        if inside {
            -d
        } else {
            d
        }
    };
    let path = summary["log_path"].as_str().expect("log_path");
    let log = review::load(path.as_ref()).expect("flight log");
    let body = VehicleDoc::load(DEFAULT_VEHICLE)
        .expect("stock vehicle")
        .airframe
        .collision_radius_m();
    let mut worst = (f64::INFINITY, f64::INFINITY);
    let mut prev: Option<(f64, Vector3<f64>)> = None;
    for (t, s) in &log.truth {
        let p = ne(s.lat_deg, s.lon_deg);
        worst.0 = worst.0.min((p - centre).norm() - radius - body);
        worst.1 = worst.1.min(polygon_distance(p) - body);
        let here = Vector3::new(p.x, p.y, 0.0);
        if let Some((t0, p0)) = prev {
            // Samples close enough that nothing slips between them.
            assert!(
                (here - p0).norm() < 0.5 && t - t0 < 0.2,
                "true path samples {:.2} m, {:.2} s apart at t = {t:.2} s",
                (here - p0).norm(),
                t - t0
            );
        }
        prev = Some((*t, here));
    }
    (worst, log.truth.len())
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
    // The true path, every sample of it, kept out of both zones by the body radius.
    let ((circle, polygon), samples) = true_clearances(&out, &summary);
    println!(
        "true path: {samples} samples, clearance {circle:.2} m (circle), {polygon:.2} m (pentagon)"
    );
    assert!(samples > 500, "{samples} true samples");
    assert!(circle > 0.0 && polygon > 0.0, "{circle} {polygon}");
}

#[test]
fn with_planning_off_the_same_check_sees_the_vehicle_enter_the_circle() {
    let (mut sitl, ok, out) = fly("fence-exclusion-off", &["--planning-off"]);
    let summary = sitl.stop(Duration::from_secs(10));
    println!("{out}");
    assert!(!ok, "the client passed with planning off:\n{out}");
    assert!(!sitl.log().contains("route planned"), "{}", sitl.log());
    assert!(
        out.contains("planning off (PLN_ENABLE 0)")
            && out.contains("FAIL: the vehicle entered the exclusion circle"),
        "the client failed, but not on entering the circle:\n{out}\n--- sitl ---\n{}",
        sitl.log()
    );
    // And the flight log's true path shows it inside (the log check can fail too).
    let ((circle, _), _) = true_clearances(&out, &summary);
    assert!(
        circle < 0.0,
        "the true path kept {circle:.2} m out of the circle"
    );
}
