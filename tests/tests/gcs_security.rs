//! The ground-station surface's security: MAVLink 2 signing end to end with a real pymavlink
//! client (tests/python/gcs/signing.py): the key set by SETUP_SIGNING from this machine and
//! kept in the data directory for the owner only, a signed station flying a mission, unsigned
//! and wrongly signed stations refused everything but the vehicle's HEARTBEAT.
//!
//! They need the release binaries and the venv's clients: `scripts/test.sh` builds and installs
//! both first.

use std::os::unix::fs::PermissionsExt;
use std::time::Duration;

use tests::clients::{bin_dir, free_udp_port, scratch, ServingSitl};

#[test]
fn a_signed_station_flies_a_mission_and_unsigned_or_wrongly_signed_ones_are_refused() {
    bin_dir();
    let (pa, pb) = (free_udp_port(), free_udp_port());
    let dir = scratch("signing");
    let args: Vec<String> = vec![
        "--gcs".into(),
        format!("udpout:127.0.0.1:{pa}"),
        "--gcs".into(),
        format!("udpout:127.0.0.1:{pb}"),
        "--speed".into(),
        "4".into(),
    ];
    let mut sitl = ServingSitl::serve_in(env!("CARGO_BIN_EXE_sitl").as_ref(), &dir, &args);
    let (out, summary) = sitl.run_and_finish(
        "signing.py",
        &[pa.to_string(), pb.to_string()],
        Duration::from_secs(240),
    );
    for line in [
        "vehicle signs",
        "unsigned station: refused",
        "station with a wrong key: refused",
        "signed upload accepted",
        "setup refused while armed",
        "mission flown signed",
    ] {
        assert!(out.contains(line), "{line:?} missing:\n{out}");
    }
    // The key as MAVProxy derives it from the passphrase, stored for the owner only.
    let key_file = dir.join("data/signing.key");
    let stored = std::fs::read_to_string(&key_file).expect("signing.key");
    let want = out
        .lines()
        .find_map(|l| l.strip_prefix("key "))
        .expect("the client printed its key");
    assert_eq!(stored.trim(), want.trim());
    let mode = std::fs::metadata(&key_file).unwrap().permissions().mode();
    assert_eq!(mode & 0o777, 0o600, "signing.key mode {mode:o}");
    let s = &summary["autopilot_report"]["gcs_signing"];
    println!("signing counters: {s}");
    assert!(s["unsigned_dropped"].as_u64().unwrap() >= 3, "{s}");
    assert!(s["bad_signatures"].as_u64().unwrap() >= 3, "{s}");
    assert_eq!(s["setups_refused"], 1, "{s}");
}

/// MAVProxy's own `signing setup`, typed at its console: it sets the key, arms and disarms
/// signed, while an unsigned pymavlink station on the other link is refused.
#[test]
fn mavproxy_signing_setup_arms_signed_and_an_unsigned_station_is_refused() {
    bin_dir();
    let (pm, po) = (free_udp_port(), free_udp_port());
    let dir = scratch("signing-mavproxy");
    let args: Vec<String> = vec![
        "--gcs".into(),
        format!("udpout:127.0.0.1:{pm}"),
        "--gcs".into(),
        format!("udpout:127.0.0.1:{po}"),
    ];
    let mut sitl = ServingSitl::serve_in(env!("CARGO_BIN_EXE_sitl").as_ref(), &dir, &args);
    let (out, summary) = sitl.run_and_finish(
        "mavproxy_signing.py",
        &[pm.to_string(), po.to_string(), dir.display().to_string()],
        Duration::from_secs(120),
    );
    for line in [
        "MAVProxy set the key",
        "unsigned station refused",
        "MAVProxy armed, signed",
    ] {
        assert!(out.contains(line), "{line:?} missing:\n{out}");
    }
    assert!(dir.join("data/signing.key").exists());
    let s = &summary["autopilot_report"]["gcs_signing"];
    assert!(s["unsigned_dropped"].as_u64().unwrap() >= 1, "{s}");
}

/// `sitl --gcs-allow 255`: the listed system is served, another is ignored entirely.
#[test]
fn gcs_allow_serves_the_listed_system_only() {
    bin_dir();
    let (pa, pc) = (free_udp_port(), free_udp_port());
    let dir = scratch("gcs-allow");
    let args: Vec<String> = vec![
        "--gcs".into(),
        format!("udpout:127.0.0.1:{pa}"),
        "--gcs".into(),
        format!("udpout:127.0.0.1:{pc}"),
        "--gcs-allow".into(),
        "255".into(),
        "--speed".into(),
        "4".into(),
    ];
    let mut sitl = ServingSitl::serve_in(env!("CARGO_BIN_EXE_sitl").as_ref(), &dir, &args);
    let (out, summary) = sitl.run_and_finish(
        "gcs_allow.py",
        &[pa.to_string(), pc.to_string()],
        Duration::from_secs(120),
    );
    for line in ["system 200 ignored", "system 255 served"] {
        assert!(out.contains(line), "{line:?} missing:\n{out}");
    }
    let r = &summary["autopilot_report"];
    assert!(
        r["gcs_not_allowed"].as_u64().unwrap() >= 3,
        "{}",
        r["gcs_not_allowed"]
    );
}
