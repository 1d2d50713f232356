//! The ground-station surface fuzzed while the vehicle flies (issue 18): a bounded run of
//! `fuzz-soak` (tests/src/bin/fuzz-soak.rs), the same generator the long soak runs. The vehicle
//! must fly its mission to the end, keep its HEARTBEAT, and the autopilot must not fall over.
//! And the files the tools read, mutated (`tests/src/file_fuzz.rs`, the long run `fuzz-files`).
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

/// The files users hand the tools, mutated (issue 18; `fuzz-files` is the long run): every
/// plan, waypoint file, world and vehicle in the repository 3000 times each and a flight log
/// 60 times, each parsed and used as the tools do. No input panics, every refusal says
/// something, and each kind is both accepted and refused (the mutations reach past the
/// parsers into the checks).
#[test]
fn mutated_plans_worlds_vehicles_and_logs_are_refused_with_a_reason_never_a_panic() {
    use tests::file_fuzz::{run, Kind, Stats};
    let root = tests::clients::repo_root();
    let dir = tests::clients::scratch("fuzz-files");
    std::fs::create_dir_all(&dir).unwrap();
    let r = tests::clients::run_sitl(
        std::path::Path::new(env!("CARGO_BIN_EXE_sitl")),
        &dir,
        &["--scenario", "hover", "--no-gcs"],
        std::time::Duration::from_secs(60),
    );
    let log = r.summary()["log_path"].as_str().unwrap().to_string();
    let sets: [(Kind, &[&str], u64); 5] = [
        (
            Kind::Plan,
            &[
                "missions/examples/default.plan",
                "missions/examples/square-20m.plan",
                "missions/examples/with-fence.plan",
            ],
            3000,
        ),
        (
            Kind::Wpl,
            &["missions/examples/survey-lawnmower.waypoints"],
            3000,
        ),
        (
            Kind::World,
            &[
                "missions/worlds/pillars.json",
                "missions/worlds/slalom.json",
                "missions/worlds/course/maze.json",
            ],
            3000,
        ),
        (
            Kind::Vehicle,
            &["link/vehicles/x500.toml", "link/vehicles/crazyflie.toml"],
            3000,
        ),
        (Kind::Mcap, &[log.as_str()], 60),
    ];
    for (kind, files, count) in sets {
        let mut s = Stats::default();
        for (i, f) in files.iter().enumerate() {
            let path = if kind == Kind::Mcap {
                std::path::PathBuf::from(f)
            } else {
                root.join(f)
            };
            s.add(&run(kind, &path, 100 + i as u64, count, &dir));
        }
        assert!(s.panics.is_empty(), "{}: {:#?}", kind.name(), s.panics);
        assert_eq!(s.silent_refusals, 0, "{}", kind.name());
        assert!(s.accepted > 0 && s.refused > 0, "{}: {s:?}", kind.name());
    }
}
