//! The ground-station surface fuzzed while the vehicle flies (issue 18): a bounded run of
//! `fuzz-soak` (tests/src/bin/fuzz-soak.rs), the same generator the long soak runs. The vehicle
//! must fly its mission to the end, keep its HEARTBEAT, and the autopilot must not fall over.
//!
//! Needs the release binaries: `scripts/test.sh` builds them first.

use std::process::Command;
use std::time::Duration;

use tests::clients::{bin_dir, repo_root, scratch, wait_with_deadline};

#[test]
fn a_flying_vehicle_takes_hostile_frames_and_flies_its_mission_to_the_end() {
    bin_dir();
    let dir = scratch("fuzz");
    let child = Command::new(env!("CARGO_BIN_EXE_fuzz-soak"))
        .args([
            "--frames", "300000", "--rate", "100000", "--speed", "2", "--seed", "7",
        ])
        .arg("--mission")
        .arg(repo_root().join("missions/examples/square-20m.plan"))
        .arg("--work-dir")
        .arg(&dir)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("fuzz-soak");
    let out = wait_with_deadline(child, Duration::from_secs(240));
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    println!("{text}");
    assert!(out.status.success(), "{text}");
    assert!(text.contains("\nOK"), "{text}");
    // Every kind of frame went, and the decoder saw a good part of them.
    for kind in [
        "RandomBytes",
        "FlippedByte",
        "Truncated",
        "MavlinkV1",
        "UnknownId",
        "HostileToVehicle",
        "ActionForOthers",
    ] {
        assert!(text.contains(kind), "{kind}: {text}");
    }
    let seen: u64 = text
        .lines()
        .find_map(|l| l.strip_prefix("the autopilot's decoder saw "))
        .and_then(|l| l.split_whitespace().next())
        .and_then(|n| n.parse().ok())
        .expect("the decoder's count");
    assert!(seen > 50_000, "{seen}");
    let foreign: u64 = text
        .lines()
        .find_map(|l| l.strip_prefix("simulator link: "))
        .and_then(|l| l.split_whitespace().next())
        .and_then(|n| n.parse().ok())
        .expect("the simulator link's count");
    assert!(foreign > 1_000, "{foreign}");
    // Nothing of it reached the flight: the same truth, bit for bit, as without the stranger.
    let plain = tests::clients::run_sitl(
        std::path::Path::new(env!("CARGO_BIN_EXE_sitl")),
        &scratch("fuzz-plain"),
        &[
            "--mission",
            repo_root()
                .join("missions/examples/square-20m.plan")
                .to_str()
                .unwrap(),
            "--no-gcs",
            "--no-log",
        ],
        Duration::from_secs(120),
    )
    .summary();
    let hash = plain["truth_hash"].as_str().expect("a truth hash");
    assert!(
        text.contains(&format!("truth hash \"{hash}\"")),
        "the fuzzed flight differs from the plain one ({hash}): {text}"
    );
}
