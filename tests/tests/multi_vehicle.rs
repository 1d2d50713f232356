//! `sitl --instances N`: several vehicles in one SITL run, each its own simulator and autopilot
//! process, as PX4's `-i`: real clients (pymavlink, MAVSDK classic) over real UDP.
//!
//! They need the release binaries and the venv's clients: `scripts/test.sh` builds and installs
//! both first.

use std::net::UdpSocket;
use std::path::Path;
use std::time::Duration;

use tests::clients::{bin_dir, free_tcp_port, run_sitl, scratch, ServingSitl};

/// A udp port P with P + 1 free too (vehicle i sends to P + i).
fn free_udp_pair() -> u16 {
    for _ in 0..100 {
        let a = UdpSocket::bind("127.0.0.1:0").expect("bind");
        let p = a.local_addr().unwrap().port();
        if p < u16::MAX && UdpSocket::bind(("127.0.0.1", p + 1)).is_ok() {
            return p;
        }
    }
    panic!("no two adjacent free udp ports");
}

#[test]
fn two_instances_are_two_system_ids_on_one_port_and_mavsdk_flies_a_mission_on_each() {
    bin_dir();
    let shared = tests::clients::free_udp_port();
    let api = free_udp_pair();
    let dir = scratch("instances-mavsdk");
    let args: Vec<String> = [
        "--instances".to_string(),
        "2".into(),
        "--gcs".into(),
        format!("udpout:127.0.0.1:{shared}"),
        "--gcs".into(),
        format!("udpout:127.0.0.1:{api}+i"),
        "--speed".into(),
        "4".into(),
    ]
    .to_vec();
    let mut sitl = ServingSitl::serve_in(env!("CARGO_BIN_EXE_sitl").as_ref(), &dir, &args);
    let (out, summary) = sitl.run_and_finish(
        "multi_vehicle.py",
        &[
            shared.to_string(),
            api.to_string(),
            free_tcp_port().to_string(),
            free_tcp_port().to_string(),
        ],
        Duration::from_secs(300),
    );
    for line in [
        "systems 1 and 2 beat",
        "vehicle 0: mission",
        "vehicle 1: mission",
        "homes",
    ] {
        assert!(out.contains(line), "{line:?} missing:\n{out}");
    }
    let instances = summary["instances"].as_array().expect("instances");
    assert_eq!(instances.len(), 2);
    for (i, s) in instances.iter().enumerate() {
        assert_eq!(s["system_id"], i + 1);
        assert_eq!(s["seed"], i + 1, "each vehicle its own seed");
    }
    // Each vehicle kept its own plan.
    assert!(dir.join("data/plan.plan").is_file());
    assert!(dir.join("data-1/plan.plan").is_file());
}

#[test]
fn instances_fly_a_mission_each_and_instance_0_is_the_single_vehicles_flight() {
    bin_dir();
    let sitl_bin: &Path = env!("CARGO_BIN_EXE_sitl").as_ref();
    let plan = tests::clients::repo_root().join("missions/examples/square-20m.plan");
    let plan = plan.to_str().unwrap();
    let two = run_sitl(
        sitl_bin,
        &scratch("instances-mission"),
        &[
            "--instances",
            "2",
            "--mission",
            plan,
            "--no-gcs",
            "--no-log",
        ],
        Duration::from_secs(300),
    );
    assert_eq!(two.code, 0, "{}", two.stderr);
    let s = two.summary();
    assert_eq!(s["outcome"], "landed");
    let inst = s["instances"].as_array().expect("instances");
    assert_eq!(inst.len(), 2);
    for v in inst {
        assert_eq!(v["outcome"], "landed");
        assert_eq!(v["waypoints_reached"], v["waypoints_total"]);
    }
    assert_ne!(inst[0]["truth_hash"], inst[1]["truth_hash"]);
    let one = run_sitl(
        sitl_bin,
        &scratch("instances-single"),
        &["--mission", plan, "--no-gcs", "--no-log"],
        Duration::from_secs(300),
    );
    assert_eq!(one.code, 0, "{}", one.stderr);
    assert_eq!(one.summary()["truth_hash"], inst[0]["truth_hash"]);
    assert!(one.summary()["instances"].is_null());
    // A link that binds cannot be shared by two vehicles.
    let bad = run_sitl(
        sitl_bin,
        &scratch("instances-bad"),
        &[
            "--instances",
            "2",
            "--scenario",
            "hover",
            "--gcs",
            "udpin:127.0.0.1:14999",
        ],
        Duration::from_secs(60),
    );
    assert_eq!(bad.code, 1);
    assert!(bad.stderr.contains("PORT+i"), "{}", bad.stderr);
}
