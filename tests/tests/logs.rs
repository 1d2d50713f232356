//! End-to-end tests of the flight logs: the real `sitl`, `simulator` and `autopilot` binaries
//! fly, the log is read back by an independent reader (the Python `mcap` package, in the
//! project's venv; `scripts/test.sh` installs it) and by `autopilot review`, and the review's
//! numbers are compared with the launcher's summary of the same flight.
//!
//! Ports are chosen by the OS; every wait has a deadline.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::Duration;

use autopilot::log::topics;
use serde_json::{json, Value};
use tests::clients::{
    autopilot_review, bin_dir, first_line, run_sitl, scratch, start_simulator, wait_for_exit,
    wait_until, wait_with_deadline,
};
use tests::venv::python_with_mcap;

fn sitl_bin() -> &'static Path {
    Path::new(env!("CARGO_BIN_EXE_sitl"))
}

fn run(cmd: &mut Command, limit: Duration) -> Output {
    let child = cmd
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    wait_with_deadline(child, limit)
}

fn num(v: &Value, path: &str) -> f64 {
    v.pointer(path)
        .and_then(Value::as_f64)
        .unwrap_or_else(|| panic!("no number at {path}"))
}

fn close(a: f64, b: f64, rel: f64, abs: f64, what: &str) {
    assert!(
        (a - b).abs() <= rel * b.abs() + abs,
        "{what}: review {a} vs summary {b} (tolerance {rel} relative + {abs})"
    );
}

fn mcap_files(dir: &Path) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .map(|d| {
            d.filter_map(Result::ok)
                .map(|e| e.path())
                .filter(|p| p.extension().is_some_and(|x| x == "mcap"))
                .collect()
        })
        .unwrap_or_default();
    v.sort();
    v
}

/// The simulator's sensor rates for the stock vehicles (README: IMU 250 Hz, baro and mag 50 Hz,
/// GPS 10 Hz; the raw sensors batched per message) and the recorder's rates of continuous topics.
fn expected_rates() -> Value {
    use autopilot::log::records::{IMU_BATCH, SENSOR_BATCH};
    let mut r = serde_json::Map::new();
    r.insert(topics::IMU.name.into(), json!(250.0 / IMU_BATCH as f64));
    r.insert(topics::BARO.name.into(), json!(50.0 / SENSOR_BATCH as f64));
    r.insert(topics::MAG.name.into(), json!(50.0 / SENSOR_BATCH as f64));
    r.insert(topics::GPS.name.into(), json!(10.0));
    r.insert(topics::LOCATION.name.into(), json!(10.0));
    for t in [
        (topics::TRUTH.name, topics::TRUTH.max_rate_hz),
        (
            topics::ESTIMATOR_STATE.name,
            topics::ESTIMATOR_STATE.max_rate_hz,
        ),
        (topics::MOTORS.name, topics::MOTORS.max_rate_hz),
        (
            topics::SETPOINT_POSITION.name,
            topics::SETPOINT_POSITION.max_rate_hz,
        ),
        (topics::POSE_TRUTH.name, topics::POSE_TRUTH.max_rate_hz),
        (topics::TF.name, topics::TF.max_rate_hz),
    ] {
        r.insert(t.0.into(), json!(t.1.unwrap()));
    }
    Value::Object(r)
}

/// Every topic a scenario flight with the ES-EKF and the cascade controller writes: all of
/// them but the ground-station ones (no ground station commands a scenario).
fn scenario_topics() -> Vec<&'static str> {
    topics::all()
        .into_iter()
        .map(|(t, _)| t)
        .filter(|t| *t != topics::GCS_COMMANDS.name && *t != topics::FAILSAFE.name)
        .collect()
}

#[test]
fn a_box_flight_leaves_one_log_that_reads_back_and_agrees_with_the_summary() {
    bin_dir();
    let dir = scratch("box");
    let logs = dir.join("logs");
    // With the stereo camera beside GPS, so that every topic (`/estimator/vision` too) is in
    // the log the independent reader checks.
    let args = [
        "--scenario",
        "box",
        "--camera",
        "--no-gcs",
        "--log-dir",
        logs.to_str().unwrap(),
    ];
    let run = run_sitl(sitl_bin(), &dir, &args, Duration::from_secs(120));
    let stderr = &run.stderr;
    assert_eq!(run.code, 0, "{stderr}");
    let s = run.summary();

    // One file, named in the summary, the autopilot's report and on stderr.
    let files = mcap_files(&logs);
    assert_eq!(files.len(), 1, "{files:?}");
    let log = &files[0];
    let log_s = log.display().to_string();
    assert_eq!(s["log_path"], log_s.as_str());
    assert_eq!(s["log_paths"], json!([log_s.as_str()]));
    assert_eq!(s["autopilot_report"]["log_path"], log_s.as_str());
    assert!(stderr.contains(&format!("flight log {log_s}")), "{stderr}");
    let sim_time_s = num(&s, "/sim_time_s");

    // The independent reader.
    if let Some(py) = python_with_mcap() {
        let spec = json!({
            "expected_topics": scenario_topics(),
            "rates_hz": expected_rates(),
            "max_time_s": sim_time_s,
            "protobuf_topics": topics::protobuf(),
        });
        let (ok, v) = tests::clients::check_flight_log(&py, log, &spec);
        println!("python: {} messages, rates {}", v["messages"], v["rates"]);
        assert!(ok, "check_flight_log.py failed: {}", v["failures"]);
        assert_eq!(v["complete"], true);
        for (topic, schema) in topics::all() {
            if let Some(got) = v["schemas"].get(topic) {
                assert_eq!(got, schema, "{topic}");
            }
        }
        assert!(
            num(&v, "/first_s/~1sensors~1imu") < 0.01,
            "the log starts at the first frame"
        );
    }

    // The review, as a command: JSON, plots, HTML.
    let plots = dir.join("plots");
    let html = dir.join("review.html");
    let out = autopilot_review(&[
        &log_s,
        "--json",
        "--plots",
        plots.to_str().unwrap(),
        "--html",
        html.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let r: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(r["complete"], true);
    assert!(r["cut_off"].is_null());

    // Agreement with the launcher's summary of the same flight. The autopilot scores every
    // 250 Hz frame; the log keeps truth and estimate at 50 Hz and setpoints at 25 Hz.
    close(num(&r, "/end_s"), sim_time_s, 0.0, 0.05, "end time");
    close(num(&r, "/duration_s"), sim_time_s, 0.0, 0.05, "duration");
    // (review, summary, relative and absolute tolerance, what)
    for (review, summary, rel, abs, what) in [
        (
            "/estimator_position_error/horizontal/rms",
            "/est_rms_horizontal_m",
            0.05,
            0.005,
            "estimator horizontal RMS",
        ),
        (
            "/estimator_position_error/down/rms",
            "/est_rms_vertical_m",
            0.05,
            0.005,
            "estimator vertical RMS",
        ),
        (
            "/estimator_attitude_error_deg/rms",
            "/est_attitude_rms_deg",
            0.05,
            0.01,
            "estimator attitude RMS",
        ),
        (
            "/tracking_error/total/rms",
            "/rms_tracking_error_m",
            0.05,
            0.005,
            "tracking RMS",
        ),
        (
            "/tracking_error/total/max_abs",
            "/max_tracking_error_m",
            0.10,
            0.01,
            "tracking max",
        ),
    ] {
        close(num(&r, review), num(&s, summary), rel, abs, what);
    }
    let inn = r["innovations"].as_object().unwrap();
    let (acc, gated): (f64, f64) = inn.values().fold((0.0, 0.0), |(a, g), i| {
        (
            a + num(i, "/accepted"),
            g + num(i, "/accepted") + num(i, "/rejected"),
        )
    });
    close(
        acc / gated,
        num(&s, "/innovation_pass_fraction"),
        0.0,
        0.002,
        "innovation pass fraction",
    );

    // What happened: modes, arming, every scenario item reached, no anomaly.
    let modes: Vec<&str> = r["timeline"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c["mode"].as_str().unwrap())
        .collect();
    // A scenario is a mission: on the ground in Hold, then its take-off, corners and landing
    // in AUTO.MISSION (as PX4 flies a mission's take-off and land items).
    let mut seen = modes.clone();
    seen.dedup();
    assert_eq!(seen, ["AUTO.LOITER", "AUTO.MISSION"], "{modes:?}");
    let armed: Vec<bool> = r["timeline"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c["armed"].as_bool().unwrap())
        .collect();
    assert_eq!(armed.first(), Some(&false));
    assert_eq!(armed.last(), Some(&false));
    assert!(armed.contains(&true));
    let items = r["mission_items"].as_array().unwrap();
    assert_eq!(items.len(), 7, "take-off, 5 corners, land: {items:?}");
    for it in items {
        assert!(it["reached_s"].is_number(), "{it}");
    }
    assert!(r["mission_completed_s"].is_number());
    assert!(r["cross_track"]["horizontal"]["max_abs"].as_f64().unwrap() < 1.0);
    assert!(r["parameters_at_start"].as_u64().unwrap() > 50);
    assert!(
        r["anomalies"].as_array().unwrap().is_empty(),
        "{}",
        r["anomalies"]
    );
    assert_eq!(r["metadata"]["seed"], "1");
    assert_eq!(r["metadata"]["scenario"], "box");
    assert!(r["metadata"]["home"].as_str().unwrap().starts_with("47.39"));
    let per_min = num(&r, "/bytes_per_flight_minute");
    println!(
        "log {:.0} kB, {:.3} MB per flight minute",
        num(&r, "/file_bytes") / 1e3,
        per_min / 1e6
    );
    assert!(per_min <= 2.0e6, "{per_min} bytes per flight minute");

    let pngs: Vec<String> = std::fs::read_dir(&plots)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert_eq!(pngs.len(), 7, "{pngs:?}");
    let page = std::fs::read_to_string(&html).unwrap();
    assert!(page.contains("data:image/png;base64,iVBOR") && page.contains("Mission items"));

    // The text form says the same.
    let out = autopilot_review(&[&log_s]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success());
    for needle in [
        "Mode and arming:",
        "Mission items:",
        "estimator position",
        "Innovations:",
    ] {
        assert!(text.contains(needle), "{needle}: {text}");
    }
}

/// `autopilot` with `args` against a new simulator at `speed`, without ground stations, its
/// flight logs in the scratch directory `name`'s `logs/` (returned); its stderr is piped.
fn fly_against_simulator(name: &str, speed: &str, args: &[&str]) -> (Child, Child, PathBuf) {
    let logs = scratch(name).join("logs");
    let (sim, addr) = start_simulator(&["--speed", speed], Stdio::null());
    let ap = Command::new(bin_dir().join("autopilot"))
        .args(["--sim", &addr, "--no-gcs", "--log-dir"])
        .arg(&logs)
        .args(args)
        .stdin(Stdio::piped())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    (sim, ap, logs)
}

fn stop_simulator(mut sim: Child) {
    drop(sim.stdin.take());
    let _ = sim.kill();
    let _ = sim.wait();
}

#[test]
fn a_killed_autopilot_leaves_a_log_readable_up_to_its_last_flush() {
    bin_dir();
    let data = std::env::temp_dir().join(format!("logs-e2e-{}-data", std::process::id()));
    // Five times real time: arming at about 10 s simulated, the box until about 41 s.
    let (sim, mut ap, logs) = fly_against_simulator(
        "kill",
        "5",
        &["--scenario", "box", "--data-dir", data.to_str().unwrap()],
    );
    // Mid-flight: once the second corner is under way (17.8 s simulated), and then long
    // enough for the recorder's flush (every second) to have written it.
    first_line(ap.stderr.take().unwrap(), Duration::from_secs(60), |l| {
        l.contains("mission item 2 reached")
    })
    .expect("the autopilot did not reach the second corner within 60 s");
    std::thread::sleep(Duration::from_millis(2500));
    assert!(
        ap.try_wait().unwrap().is_none(),
        "the autopilot ended early"
    );
    ap.kill().unwrap(); // SIGKILL: no summary, no index, no destructor
    ap.wait().unwrap();
    stop_simulator(sim);

    let files = mcap_files(&logs);
    assert_eq!(files.len(), 1, "{files:?}");
    let log = &files[0];
    let log_s = log.display().to_string();

    let python_messages = python_with_mcap().map(|py| {
        let spec = json!({"allow_truncated": true, "expected_topics": ["/sensors/imu", "/estimator/state", "/vehicle/status"]});
        let (ok, v) = tests::clients::check_flight_log(&py, log, &spec);
        assert!(ok, "check_flight_log.py failed on the cut-off log: {}", v["failures"]);
        assert_eq!(v["complete"], false, "a killed recorder wrote no footer");
        v["messages"].as_u64().unwrap()
    });

    let out = autopilot_review(&[&log_s, "--json"]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(stderr.contains("cut off"), "{stderr}");
    let r: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(r["complete"], false);
    assert!(
        r["cut_off"].as_str().unwrap().contains("did not finish"),
        "{}",
        r["cut_off"]
    );
    assert!(r["anomalies"]
        .as_array()
        .unwrap()
        .iter()
        .any(|a| a["kind"] == "log_cut_off"));
    let duration = num(&r, "/duration_s");
    println!("cut-off log: {duration:.1} s of flight read");
    assert!(duration >= 17.0, "{duration} s read");
    // Mid-flight: it armed, and the last status read is armed.
    let timeline = r["timeline"].as_array().unwrap();
    assert_eq!(timeline.last().unwrap()["armed"], true, "{timeline:?}");
    let messages: u64 = r["topics"]
        .as_object()
        .unwrap()
        .values()
        .map(|t| t["messages"].as_u64().unwrap())
        .sum();
    if let Some(n) = python_messages {
        assert_eq!(n, messages, "both readers read the same prefix");
    }
}

#[test]
fn review_refuses_what_is_not_a_flight_log_and_help_explains_both_uses() {
    let dir = scratch("bad");
    let text = dir.join("notes.txt");
    std::fs::write(&text, "this is not an MCAP file\n").unwrap();
    let out = autopilot_review(&[text.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(
        err.contains("notes.txt") && err.contains("is not an MCAP file"),
        "{err}"
    );
    assert!(out.stdout.is_empty());

    let empty = dir.join("empty.mcap");
    std::fs::write(&empty, b"").unwrap();
    let out = autopilot_review(&[empty.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1));
    assert!(
        err.contains("empty.mcap") && err.contains("is empty"),
        "{err}"
    );

    let out = autopilot_review(&[dir.join("missing.mcap").to_str().unwrap()]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1));
    assert!(err.contains("missing.mcap"), "{err}");

    let help = run(
        Command::new(bin_dir().join("autopilot")).arg("--help"),
        Duration::from_secs(10),
    );
    let h = String::from_utf8_lossy(&help.stdout);
    for needle in [
        "review",
        "--scenario",
        "--log-dir",
        "--no-log",
        "Flight logs",
    ] {
        assert!(h.contains(needle), "{needle} not in --help:\n{h}");
    }
    let help = run(
        Command::new(bin_dir().join("autopilot")).args(["review", "--help"]),
        Duration::from_secs(10),
    );
    let h = String::from_utf8_lossy(&help.stdout);
    for needle in ["--plots", "--html", "--json"] {
        assert!(h.contains(needle), "{needle} not in review --help:\n{h}");
    }
    // Flying options and the subcommand do not mix.
    let out = run(
        Command::new(bin_dir().join("autopilot")).args(["--scenario", "hover", "review", "x.mcap"]),
        Duration::from_secs(10),
    );
    assert_eq!(out.status.code(), Some(2));
}

#[test]
fn no_log_writes_nothing_and_the_summary_says_so() {
    bin_dir();
    let dir = scratch("nolog");
    let args = [
        "--scenario",
        "hover",
        "--state-source",
        "truth",
        "--no-log",
        "--no-gcs",
    ];
    let run = run_sitl(sitl_bin(), &dir, &args, Duration::from_secs(120));
    assert_eq!(run.code, 0, "{}", run.stderr);
    let s = run.summary();
    assert!(s["log_path"].is_null());
    assert_eq!(s["log_paths"], json!([]));
    assert!(mcap_files(&dir.join("work/logs")).is_empty());
}

#[test]
fn sigterm_closes_the_log_with_its_summary_and_index() {
    bin_dir();
    // No scenario: the vehicle waits on the ground, a ground-only log.
    let (sim, mut ap, logs) = fly_against_simulator("sigterm", "max", &[]);
    wait_until(
        Duration::from_secs(30),
        Duration::from_millis(50),
        || !mcap_files(&logs).is_empty(),
        || "no log file within 30 s".into(),
    );
    std::thread::sleep(Duration::from_millis(1000));
    Command::new("kill")
        .args(["-TERM", &ap.id().to_string()])
        .status()
        .unwrap();
    wait_for_exit(
        &mut ap,
        Duration::from_secs(10),
        "the autopilot did not stop on SIGTERM",
    );
    let mut err = String::new();
    std::io::Read::read_to_string(&mut ap.stderr.take().unwrap(), &mut err).unwrap();
    stop_simulator(sim);
    let files = mcap_files(&logs);
    assert_eq!(files.len(), 1, "{files:?}");
    assert!(err.contains("closed (the autopilot stopped)"), "{err}");
    if let Some(py) = python_with_mcap() {
        let (ok, v) = tests::clients::check_flight_log(&py, &files[0], &json!({}));
        assert!(ok, "{}", v["failures"]);
        assert_eq!(v["complete"], true, "summary, index and footer written");
    }
    let out = autopilot_review(&[files[0].to_str().unwrap(), "--json"]);
    let r: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(r["complete"], true);
    assert!(num(&r, "/duration_s") > 1.0);
}
