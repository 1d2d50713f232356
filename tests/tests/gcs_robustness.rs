//! The vehicle's mission and command services against misbehaving and lossy ground links
//! (pymavlink, tests/python/gcs/robustness.py). Each case runs its own `sitl` on its own port.

use std::time::Duration;

use tests::clients::{free_udp_port, scratch, ServingSitl};

/// Runs robustness.py CASE against a fresh sitl; returns the client output and the summary.
fn run_case(case: &str, limit: Duration) -> (String, serde_json::Value) {
    let dir = scratch(&format!("robust-{case}"));
    run_case_in(case, &dir, limit, "8")
}

/// Same, with a given scratch directory (its `data/` is the autopilot's data directory).
fn run_case_in(
    case: &str,
    dir: &std::path::Path,
    limit: Duration,
    speed: &str,
) -> (String, serde_json::Value) {
    let port = free_udp_port();
    let args: Vec<String> = vec![
        "--gcs".into(),
        format!("udpout:127.0.0.1:{port}"),
        "--speed".into(),
        speed.into(),
    ];
    let mut sitl = ServingSitl::serve_in(env!("CARGO_BIN_EXE_sitl").as_ref(), dir, &args);
    sitl.run_and_finish("robustness.py", &[case.into(), port.to_string()], limit)
}

/// Runs CASE (60 s); the autopilot's ground-station report counts `key` at least `n` times.
fn counts_at_least(case: &str, key: &str, n: u64) {
    let (_, s) = run_case(case, Duration::from_secs(60));
    assert!(s["autopilot_report"]["gcs"][key].as_u64() >= Some(n), "{s}");
}

#[test]
fn unsupported_mission_command_is_nacked_and_the_old_plan_kept() {
    counts_at_least("unsupported", "uploads_rejected", 1);
}

#[test]
fn abandoned_upload_is_cancelled_within_3_s_and_the_old_plan_kept() {
    counts_at_least("abandoned", "uploads_timed_out", 1);
}

#[test]
fn mission_count_above_capacity_gets_no_space() {
    run_case("nospace", Duration::from_secs(60));
}

#[test]
fn nan_and_out_of_range_coordinates_get_invalid_param_naming_the_item() {
    counts_at_least("badcoords", "uploads_rejected", 3);
}

#[test]
fn upload_through_a_lossy_link_completes_or_fails_cleanly() {
    run_case("lossy", Duration::from_secs(120));
}

#[test]
fn unknown_command_long_gets_command_ack_unsupported() {
    counts_at_least("unknowncmd", "commands_unsupported", 1);
}

#[test]
fn corrupt_unknown_and_truncated_frames_during_a_hover_are_counted_and_ignored() {
    let (out, s) = run_case("garbage", Duration::from_secs(120));
    let sent = |k: &str| -> u64 {
        out.split_whitespace()
            .find_map(|w| w.strip_prefix(&format!("{k}=")))
            .and_then(|v| v.parse().ok())
            .unwrap_or_else(|| panic!("no {k}= in:\n{out}"))
    };
    let gcs = &s["autopilot_report"]["gcs"];
    // Frames with a valid CRC but an undecodable payload are counted as such ...
    assert_eq!(
        gcs["undecodable"].as_u64(),
        Some(sent("undecodable")),
        "{s}"
    );
    // ... bad-CRC, truncated and unknown-id frames in the ground-station links' counters ...
    let ap = &s["autopilot_report"];
    let counted = |k: &str| ap[k].as_u64().unwrap_or_else(|| panic!("no {k}: {s}"));
    assert!(counted("gcs_link_bad_crc") >= sent("bad_crc"), "{s}");
    assert!(counted("gcs_link_truncated") >= 1, "{s}");
    assert!(counted("gcs_link_unknown_ids") >= sent("unknown_id"), "{s}");
    // ... and none of it counts as frames (only the client's few commands and the
    // undecodable ones do).
    let garbage = sent("bad_crc") + sent("truncated") + sent("unknown_id");
    let frames = gcs["frames"].as_u64().expect("gcs.frames");
    assert!(
        frames < sent("undecodable") + 50,
        "garbage counted as frames ({frames}, {garbage} bad sent): {s}"
    );
    assert_eq!(s["autopilot_report"]["outcome"], "stopped", "{s}");
}

#[test]
fn arming_is_refused_with_a_reason_until_ready_then_accepted_and_auto_disarmed() {
    // Real time: the estimator needs about 8 s of simulated time before arming is allowed,
    // far more than the client needs to start and ask, even on a loaded machine.
    let dir = scratch("robust-prearm");
    run_case_in("prearm", &dir, Duration::from_secs(120), "1");
}

#[test]
fn the_plan_and_parameters_survive_an_autopilot_restart() {
    let dir = scratch("robust-restart");
    run_case_in("store", &dir, Duration::from_secs(60), "8");
    let plan = std::fs::read_to_string(dir.join("data/plan.plan")).expect("plan stored");
    assert!(plan.contains("\"command\": 16"), "{plan}");
    run_case_in("restored", &dir, Duration::from_secs(60), "8");
}
