//! End-to-end tests: the real `sitl`, `simulator` and `autopilot` binaries as separate processes
//! over real UDP sockets (every port is chosen by the OS, so tests run in parallel).
//!
//! They need the release binaries: `cargo build --release --workspace` (the README's test
//! command does it first).

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::Duration;

use serde_json::Value;
use tests::clients::{
    self, bin_dir, exit_and_stderr, free_udp_port, run_sitl, scratch, wait_for_exit, wait_until,
    wait_with_deadline,
};

/// Runs `sitl` with the given arguments and returns (exit code, summary, stderr).
fn sitl(name: &str, args: &[&str]) -> (i32, Value, String) {
    // Other tests listen on the default ground-station ports; stay off them.
    let args = [args, &["--no-gcs"]].concat();
    let sitl_bin = Path::new(env!("CARGO_BIN_EXE_sitl"));
    let r = run_sitl(sitl_bin, &scratch(name), &args, Duration::from_secs(120));
    (r.code, r.summary(), r.stderr)
}

fn num(v: &Value, k: &str) -> f64 {
    v[k].as_f64()
        .unwrap_or_else(|| panic!("summary has no number {k}: {v}"))
}

/// The controllers' end-to-end check, on truth state so that it measures control alone (the
/// estimator has its own test below).
#[test]
fn hover_lands_for_every_vehicle_and_controller() {
    bin_dir();
    for vehicle in ["x500", "qball-x4", "crazyflie"] {
        for controller in ["cascade", "se3"] {
            let (code, s, err) = sitl(
                &format!("hover-{vehicle}-{controller}"),
                &[
                    "--scenario",
                    "hover",
                    "--vehicle",
                    vehicle,
                    "--controller",
                    controller,
                    "--speed",
                    "max",
                    "--state-source",
                    "truth",
                ],
            );
            assert_eq!(code, 0, "{vehicle} {controller}: {err}");
            assert_eq!(s["outcome"], "landed");
            assert_eq!(s["vehicle"], vehicle);
            assert_eq!(s["controller"], controller);
            assert_eq!(s["estimator"], "truth");
            assert_eq!(s["seed"], 1);
            for k in [
                "sim_time_s",
                "wall_time_s",
                "real_time_factor",
                "max_tracking_error_m",
                "rms_tracking_error_m",
            ] {
                assert!(num(&s, k).is_finite(), "{k}");
            }
            assert!(
                num(&s, "sim_time_s") > 15.0,
                "take-off, 10 s hold and landing"
            );
            assert!(
                num(&s, "max_tracking_error_m") < 0.1,
                "{vehicle} {controller}: {s}"
            );
            assert!(num(&s, "max_touchdown_speed_mps") < 1.0);
            assert!(num(&s, "real_time_factor") > 1.0);
            println!(
                "{vehicle:10} {controller:8} max {:.3} m rms {:.3} m, {:.0}x real time",
                num(&s, "max_tracking_error_m"),
                num(&s, "rms_tracking_error_m"),
                num(&s, "real_time_factor")
            );
        }
    }
}

#[test]
fn steps_and_box_complete_through_both_processes() {
    bin_dir();
    for scenario in ["step-z", "step-xy", "box"] {
        let (code, s, err) = sitl(
            &format!("scn-{scenario}"),
            &["--scenario", scenario, "--state-source", "truth"],
        );
        assert_eq!(code, 0, "{scenario}: {err}");
        assert_eq!(s["outcome"], "landed");
        let steps = s["steps"].as_array().unwrap();
        assert!(!steps.is_empty());
        if scenario != "box" {
            for st in steps {
                assert!(st["overshoot_pct"].as_f64().unwrap() < 20.0, "{st}");
                assert!(st["settling_time_s"].as_f64().unwrap() < 3.0, "{st}");
            }
        }
    }
}

/// Homes south of the equator and west of Greenwich: a leading minus sign is a value, not an
/// option, in `sitl --home` and in the children it is passed on to; the ES-EKF aligns and flies
/// there (the magnetic field points up in the south: its inclination is negative).
#[test]
fn homes_in_every_hemisphere_fly() {
    bin_dir();
    let mut hashes = std::collections::BTreeSet::new();
    for (name, home) in [
        ("sydney", "-33.8688,151.2093,40"),
        ("santiago", "-33.4489,-70.6693,570"),
        ("boulder", "40.015,-105.2705,1655"),
    ] {
        let (code, s, err) = sitl(
            &format!("home-{name}"),
            &["--scenario", "box", "--home", home, "--speed", "max"],
        );
        assert_eq!(code, 0, "{name}: {err}");
        assert_eq!(s["outcome"], "landed", "{name}: {s}");
        let (h, att) = (
            num(&s, "est_rms_horizontal_m"),
            num(&s, "est_attitude_rms_deg"),
        );
        assert!(h < 0.3 && att < 1.5, "{name}: estimator {h} m, {att} deg");
        hashes.insert(s["truth_hash"].as_str().unwrap().to_string());
    }
    // Each home reached the simulator (its field, its gravity): three different flights.
    assert_eq!(hashes.len(), 3, "{hashes:?}");
}

/// Issue 15's targets in wind, through both processes on the ES-EKF, the x500, a seed the wind
/// sweep does not fly: the box and the 20 m square in 5 m/s with 1 m/s gusts (Dryden) land,
/// keep the estimate within 0.5 m and half the raw GPS error, the attitude within 1 deg, every
/// kind of fusion within its gate at least 99 % of the time (the drag fusion takes itself out
/// where its model does not hold), and the square within 1 m of its path; in 8 m/s with 2 m/s
/// gusts they land with the estimate within the same bounds. (At 8-10 m/s the attitude and
/// fusion targets are not met on every seed, nor on the qball-x4 and the crazyflie: the
/// table of `sitl-bench --wind-sweep` in BENCHMARKS.md.)
#[test]
fn the_eskf_holds_its_targets_in_wind_and_gusts() {
    bin_dir();
    let square = clients::repo_root().join("missions/examples/square-20m.plan");
    let square = square.to_str().unwrap();
    for (wind, all) in [("5:270:1", true), ("8:0:2", false)] {
        for flight in [["--scenario", "box"], ["--mission", square]] {
            let name = format!(
                "wind-{}-{}",
                flight[0].trim_start_matches('-'),
                wind.replace(':', "_")
            );
            let (code, s, err) = sitl(
                &name,
                &[flight[0], flight[1], "--wind", wind, "--seed", "4"],
            );
            let what = format!("x500 {} in {wind}", flight[1]);
            assert_eq!(
                (code, s["outcome"].as_str()),
                (0, Some("landed")),
                "{what}: {err}"
            );
            let h = num(&s, "est_rms_horizontal_m");
            let gh = num(&s, "gps_rms_horizontal_m");
            assert!(
                h <= 0.5 && h <= 0.5 * gh,
                "{what}: horizontal {h} vs GPS {gh}"
            );
            if !all {
                continue;
            }
            let att = num(&s, "est_attitude_rms_deg");
            assert!(att <= 1.0, "{what}: attitude {att} deg");
            let by = s["innovation_pass_by_kind"].as_object().expect("per kind");
            for k in ["gps_pos", "gps_vel", "baro", "mag"] {
                assert!(by.contains_key(k), "{what}: no {k} fusions: {by:?}");
            }
            for (k, f) in by {
                assert!(f.as_f64().unwrap() >= 0.99, "{what}: {k} {f}");
            }
            if flight[0] == "--mission" {
                let dev = num(&s, "max_cross_track_m");
                assert!(dev <= 1.0, "{what}: path deviation {dev} m");
            }
        }
    }
}

/// Issue 3's targets through both processes, with the ES-EKF flying: estimate vs truth, raw GPS
/// for comparison, innovation test ratios, and hover tracking on the estimate.
#[test]
fn the_eskf_flies_hover_and_box_within_the_estimation_targets() {
    bin_dir();
    for scenario in ["hover", "box"] {
        let (code, s, err) = sitl(&format!("eskf-{scenario}"), &["--scenario", scenario]);
        assert_eq!(code, 0, "{scenario}: {err}");
        assert_eq!(s["estimator"], "eskf");
        let h = num(&s, "est_rms_horizontal_m");
        let v = num(&s, "est_rms_vertical_m");
        let gh = num(&s, "gps_rms_horizontal_m");
        let gv = num(&s["autopilot_report"], "gps_rms_vertical_m");
        let att = num(&s, "est_attitude_rms_deg");
        let pass = num(&s, "innovation_pass_fraction");
        println!(
            "{scenario}: estimate rms horizontal {h:.3} m (raw GPS {gh:.3}), vertical {v:.3} m \
             (raw GPS {gv:.3}), attitude {att:.2} deg, test ratio < 1 in {:.2} %, tracking max {:.3} m",
            pass * 100.0,
            num(&s, "max_tracking_error_m")
        );
        assert!(
            gh >= 0.45,
            "the simulator's GPS noise is at least 0.5 m horizontally: {gh}"
        );
        assert!(
            h <= 0.5 && h <= 0.5 * gh,
            "{scenario}: horizontal {h} vs GPS {gh}"
        );
        assert!(
            v <= 0.5 && v <= 0.5 * gv,
            "{scenario}: vertical {v} vs GPS {gv}"
        );
        assert!(pass >= 0.99, "{scenario}: {pass}");
        assert!(att <= 1.0, "{scenario}: attitude {att} deg");
        if scenario == "hover" {
            assert!(num(&s, "max_tracking_error_m") <= 0.3, "{s}");
        }
    }
}

#[test]
fn same_seed_gives_the_same_flight_bit_for_bit_and_another_seed_differs() {
    bin_dir();
    // Gusts are seeded, so the seed shapes the true trajectory even while control flies on truth.
    let args = |seed: &'static str| ["--scenario", "box", "--wind", "3:45:1", "--seed", seed];
    let (_, a, _) = sitl("det-a", &args("7"));
    let (_, b, _) = sitl("det-b", &args("7"));
    let (_, c, _) = sitl("det-c", &args("8"));
    assert_eq!(a["outcome"], "landed");
    assert_eq!(a["truth_hash"], b["truth_hash"], "same seed, same inputs");
    assert_eq!(a["sim_time_s"], b["sim_time_s"]);
    assert_ne!(
        a["truth_hash"], c["truth_hash"],
        "another seed, other gusts"
    );
}

#[test]
fn a_crash_is_detected_and_reported() {
    bin_dir();
    // A quadrotor that loses a motor in the air falls.
    let (code, s, err) = sitl(
        "crash",
        &["--scenario", "hover", "--fault", "motor1-off@18"],
    );
    assert_eq!(s["outcome"], "crashed", "{err}");
    assert_eq!(code, 2);
    assert!(
        err.contains("fault motor1-off injected") && err.contains("CRASH"),
        "{err}"
    );
    // The failure detector saw it first (roll beyond FD_FAIL_R for FD_FAIL_R_TTRI), named the
    // motor and stopped the others; the crash message says so.
    let f = s["failsafes"].as_array().expect("failsafes");
    assert_eq!(f.len(), 1, "{f:?}");
    assert_eq!(
        (f[0]["kind"].as_str(), f[0]["action"].as_str()),
        (Some("attitude_failure"), Some("terminate"))
    );
    let t = f[0]["t_s"].as_f64().unwrap();
    assert!((18.0..19.5).contains(&t), "detected at {t} s");
    let msg = s["message"].as_str().unwrap();
    assert!(
        msg.contains("terminated the flight") && msg.contains("motor 1 commanded"),
        "{msg}"
    );
}

#[test]
fn a_flight_that_does_not_end_in_time_is_a_timeout() {
    bin_dir();
    let (code, s, _) = sitl("timeout", &["--scenario", "hover", "--timeout", "4"]);
    assert_eq!(s["outcome"], "timeout");
    assert_eq!(code, 3);
    assert!((num(&s, "sim_time_s") - 4.0).abs() < 0.01);
}

fn default_plan() -> String {
    clients::repo_root()
        .join("missions/examples/default.plan")
        .display()
        .to_string()
}

/// Issue 18: a mission flight that crashes ended only at the launcher's wall-clock limit (the
/// simulator ran on with the wreck for thousands of simulated seconds and the log grew to
/// 200 MB): a crash now ends every kind of run at once.
#[test]
fn a_mission_that_crashes_ends_at_once_as_crashed() {
    bin_dir();
    let plan = default_plan();
    let started = std::time::Instant::now();
    let (code, s, err) = sitl(
        "mission-crash",
        &[
            "--mission",
            &plan,
            "--fault",
            "motor2-off@20",
            "--speed",
            "max",
        ],
    );
    assert_eq!(s["outcome"], "crashed", "{err}");
    assert_eq!(code, 2);
    assert!(err.contains("CRASH"), "{err}");
    let t = num(&s, "sim_time_s");
    assert!(
        t > 20.0 && t < 120.0,
        "ended at the crash, not later: {t} s"
    );
    assert!(
        started.elapsed() < Duration::from_secs(60),
        "{:?}",
        started.elapsed()
    );
}

/// Issue 18: GPS lost during a mission. The ES-EKF dead-reckons on the IMU for EKF2_NOAID_TOUT
/// (the mission goes on), then its position is invalid: the motors used to stop there and the
/// vehicle fell (8.9 m/s at t = 36 s). Now the commander descends after COM_POS_FS_DELAY on the
/// attitude and the barometer and lands softly, saying so; with GPS back during the descent
/// it lands where it is, on its position again.
#[test]
fn a_gps_lost_in_a_mission_dead_reckons_then_descends_and_lands() {
    bin_dir();
    let square = clients::repo_root()
        .join("missions/examples/square-20m.plan")
        .display()
        .to_string();
    for (name, plan, faults, wind) in [
        ("gps-lost", default_plan(), vec!["gps-off@20"], "0"),
        (
            "gps-back",
            square.clone(),
            vec!["gps-off@14", "gps-on@33"],
            "0",
        ),
        // Found by the soak: in wind the descent's touchdown went past the vertical velocity,
        // every barometer sample after it was rejected and the estimate sank through the
        // ground; the vehicle never saw itself land (a 600 s timeout). The height is reset to
        // the barometer after 2 s of rejections now.
        (
            "gps-lost-wind",
            square.clone(),
            vec!["gps-off@20"],
            "3.98:332:0.65",
        ),
    ] {
        let mut args = vec![
            "--mission",
            &plan,
            "--speed",
            "max",
            "--wind",
            wind,
            "--seed",
            "25",
        ];
        for f in &faults {
            args.extend(["--fault", f]);
        }
        let (code, s, err) = sitl(name, &args);
        assert_eq!(s["outcome"], "landed", "{name}: {err}");
        assert_eq!(code, 0, "{name}");
        assert!(err.contains("GPS lost: dead reckoning"), "{name}: {err}");
        let f = s["failsafes"].as_array().expect("failsafes");
        assert_eq!(f.len(), 1, "{name}: {f:?}");
        assert_eq!(f[0]["kind"], "position_lost", "{name}");
        assert_eq!(f[0]["action"], "land", "{name}");
        let t = f[0]["t_s"].as_f64().unwrap();
        let lost_at: f64 = faults[0][8..].parse().unwrap();
        // EKF2_NOAID_TOUT (15 s) plus COM_POS_FS_DELAY (1 s) after the last fix, give or take
        // the GPS timeout and a frame.
        assert!(
            (lost_at + 15.0..lost_at + 17.5).contains(&t),
            "{name}: failsafe at {t} s"
        );
        assert!(
            num(&s, "max_touchdown_speed_mps") < 1.0,
            "{name}: a soft landing: {s}"
        );
        if faults.len() > 1 {
            assert!(
                err.contains("GPS regained") && err.contains("landing here"),
                "{name}: {err}"
            );
        }
        let ap = &s["autopilot_report"];
        // The report keeps the end too, when the position came back.
        let records = if faults.len() > 1 { 2 } else { 1 };
        assert_eq!(ap["failsafes"].as_array().map(Vec::len), Some(records));
        // The log carries the failsafe and its STATUSTEXT, read back by the independent reader.
        let log = s["log_path"].as_str().expect("a flight log");
        let (ok, v) = clients::check_flight_log(
            &clients::python(),
            Path::new(log),
            &serde_json::json!({
                "expected_topics": ["/vehicle/failsafe"],
                "texts": {
                    "/vehicle/failsafe": ["position estimate lost"],
                    "/log": ["GPS lost: dead reckoning", "descending"],
                },
            }),
        );
        assert!(ok, "{name}: {}", v["failures"]);
    }
}

/// Issue 18 / 20: sensor failures (PX4's FAILURE_TYPE stuck, garbage, wrong, made by the
/// simulator) during a mission. Before the estimator's sensor checks, a barometer stepped 20 m
/// kept the vehicle hovering 20 m "above" the ground until the timeout, garbage GPS fixes were
/// fused until it crashed, a stuck GPS drifted it 11 km away, and a stuck accelerometer
/// dropped it. Now each is found, said, recorded and answered as the commander's table says;
/// the flights are on two plans, two seeds and in wind.
#[test]
fn sensor_failures_are_found_said_and_answered() {
    bin_dir();
    let square = clients::repo_root()
        .join("missions/examples/square-20m.plan")
        .display()
        .to_string();
    // (name, plan, fault, wind, outcome, failsafe kinds with their actions, said)
    type Case<'a> = (
        &'a str,
        String,
        &'a str,
        &'a str,
        &'a str,
        &'a [(&'a str, &'a str)],
        &'a str,
    );
    let cases: [Case; 8] = [
        (
            "mag-off",
            default_plan(),
            "mag-off@20",
            "0",
            "landed",
            &[("mag_failure", "warn")],
            "Magnetometer failed: no data",
        ),
        (
            "battery-off",
            square.clone(),
            "battery-off@12",
            "2:10:0.3",
            "landed",
            &[("battery_missing", "warn")],
            "Battery: no reading",
        ),
        (
            "baro-wrong",
            default_plan(),
            "baro-wrong@20",
            "0",
            "landed",
            &[("baro_failure", "warn")],
            "Barometer failed: inconsistent",
        ),
        (
            "baro-garbage-wind",
            square.clone(),
            "baro-garbage@15",
            "4:120:0.8",
            "landed",
            &[("baro_failure", "warn")],
            "height from GPS",
        ),
        (
            "gps-garbage",
            default_plan(),
            "gps-garbage@20",
            "0",
            "landed",
            &[("gps_failure", "warn"), ("position_lost", "land")],
            "GPS failed: implausible",
        ),
        (
            "gps-stuck-wind",
            square.clone(),
            "gps-stuck@18",
            "3:45:0.5",
            "landed",
            &[("gps_failure", "warn"), ("position_lost", "land")],
            "GPS failed: stuck",
        ),
        (
            "accel-stuck",
            square.clone(),
            "accel-stuck@16",
            "0",
            "landed",
            &[("accel_failure", "land")],
            "Accelerometer failed: stuck",
        ),
        (
            "gyro-stuck",
            default_plan(),
            "gyro-stuck@20",
            "0",
            "crashed",
            &[("gyro_failure", "terminate")],
            "Gyro failed: stuck",
        ),
    ];
    for (i, (name, plan, fault, wind, outcome, kinds, said)) in cases.iter().enumerate() {
        let seed = (31 + i).to_string();
        let (code, s, err) = sitl(
            name,
            &[
                "--mission",
                plan,
                "--speed",
                "max",
                "--wind",
                wind,
                "--seed",
                &seed,
                "--fault",
                fault,
            ],
        );
        assert_eq!(s["outcome"], *outcome, "{name}: {err}");
        assert_eq!(code, if *outcome == "landed" { 0 } else { 2 }, "{name}");
        let f = s["failsafes"].as_array().expect("failsafes");
        let got: Vec<(&str, &str)> = f
            .iter()
            .map(|x| (x["kind"].as_str().unwrap(), x["action"].as_str().unwrap()))
            .collect();
        assert_eq!(got, *kinds, "{name}: {f:?}");
        let at: f64 = fault.split('@').nth(1).unwrap().parse().unwrap();
        let t = f[0]["t_s"].as_f64().unwrap();
        // Stuck: 0.2-1 s of repeats; implausible: a few bad pairs; inconsistent: the baro's
        // 2 s of rejections; missing: 1 s (the battery's reading: 5 s).
        assert!((at..at + 5.5).contains(&t), "{name}: found at {t} s");
        assert!(err.contains(said), "{name}: {err}");
        if *outcome == "landed" {
            assert!(
                num(&s, "max_touchdown_speed_mps") < 1.0,
                "{name}: a soft landing: {s}"
            );
            // Not where the failure would have put it (a stuck GPS drifted the estimate 11 km,
            // garbage 1 km, a stepped barometer 20 m): near the truth. Without GPS, 15 s of
            // dead reckoning and the descent after it drift a few metres in wind.
            let bound = if fault.starts_with("gps") { 10.0 } else { 3.0 };
            let off = num(&s, "est_final_error_m");
            assert!(off < bound, "{name}: the estimate ended {off:.2} m off");
        } else {
            assert!(
                s["message"].as_str().unwrap().contains("terminat"),
                "{name}: {s}"
            );
        }
    }
    // A bias step (PX4's FAILURE_TYPE_WRONG on the IMU) is no fault to find: the estimator
    // must learn it. The gyro's crashed the vehicle (the bias random walk cannot follow a step);
    // the velocity resets and the long magnetometer rejection now reopen the attitude and bias
    // uncertainties, and the filter learns it.
    for (name, plan, fault, wind) in [
        ("gyro-wrong", default_plan(), "gyro-wrong@20", "0"),
        (
            "gyro-wrong-wind",
            square.clone(),
            "gyro-wrong@12",
            "3:300:0.5",
        ),
        ("accel-wrong", square.clone(), "accel-wrong@15", "0"),
    ] {
        let (code, s, err) = sitl(
            name,
            &[
                "--mission",
                &plan,
                "--speed",
                "max",
                "--wind",
                wind,
                "--seed",
                "44",
                "--fault",
                fault,
            ],
        );
        assert_eq!(
            (code, s["outcome"].as_str()),
            (0, Some("landed")),
            "{name}: {err}"
        );
        assert_eq!(
            s["failsafes"].as_array().map(Vec::len),
            Some(0),
            "{name}: {s}"
        );
        assert!(num(&s, "est_final_error_m") < 1.0, "{name}: {s}");
        let reopens = &s["autopilot_report"]["estimator_stats"]["inputs"]["imu_error_reopens"];
        assert!(reopens.as_u64().unwrap() >= 1, "{name}: {reopens}");
    }
    // The log of one carries the failure and its STATUSTEXT, read by the independent reader.
    let (_, s, _) = sitl(
        "baro-stuck-log",
        &[
            "--mission",
            &square,
            "--speed",
            "max",
            "--fault",
            "baro-stuck@15",
        ],
    );
    assert_eq!(s["outcome"], "landed");
    let log = s["log_path"].as_str().expect("a flight log");
    let (ok, v) = clients::check_flight_log(
        &clients::python(),
        Path::new(log),
        &serde_json::json!({
            "expected_topics": ["/vehicle/failsafe"],
            "texts": {
                "/vehicle/failsafe": ["Barometer failed: stuck"],
                "/log": ["Barometer failed: stuck", "height from GPS"],
            },
        }),
    );
    assert!(ok, "{}", v["failures"]);
}

/// A sensor that fails before take-off refuses the arming, naming it.
#[test]
fn a_sensor_failed_on_the_ground_refuses_the_arming() {
    bin_dir();
    let plan = default_plan();
    let (code, s, err) = sitl(
        "prearm-mag",
        &[
            "--mission",
            &plan,
            "--speed",
            "max",
            "--fault",
            "mag-stuck@0.5",
        ],
    );
    assert_eq!(s["outcome"], "aborted", "{err}");
    assert_eq!(code, 4);
    let msg = s["message"].as_str().unwrap();
    assert!(
        msg.contains("ready to arm") && msg.contains("Magnetometer failed: stuck"),
        "{msg}"
    );
    assert_eq!(s["failsafes"][0]["kind"], "mag_failure");
    assert_eq!(s["failsafes"][0]["action"], "warn");
}

/// ... and a mission flight ends at its simulated-time limit like a scenario.
#[test]
fn a_mission_that_does_not_end_in_time_is_a_timeout() {
    bin_dir();
    let plan = default_plan();
    let (code, s, err) = sitl("mission-timeout", &["--mission", &plan, "--timeout", "20"]);
    assert_eq!(s["outcome"], "timeout", "{err}");
    assert_eq!(code, 3);
    assert!((num(&s, "sim_time_s") - 20.0).abs() < 0.01, "{s}");
}

/// Issue 18: a simulator killed mid-flight writes no report; the summary said `sim_time_s 0.0`
/// though the autopilot had flown on to 14 s. It reports the autopilot's last frame now.
#[test]
fn a_killed_simulator_leaves_the_autopilots_sim_time_in_the_summary() {
    bin_dir();
    let dir = scratch("kill-sim");
    let work = dir.join("work");
    let summary = dir.join("summary.json");
    let sitl = Command::new(env!("CARGO_BIN_EXE_sitl"))
        .args(["--scenario", "box", "--speed", "5", "--no-gcs", "--no-log"])
        .arg("--work-dir")
        .arg(&work)
        .arg("--summary-json")
        .arg(&summary)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let needle = work.display().to_string();
    let simulator = || {
        processes_mentioning(&needle).into_iter().find(|pid| {
            std::fs::read(format!("/proc/{pid}/cmdline"))
                .map(|c| {
                    c.split(|b| *b == 0)
                        .next()
                        .unwrap_or(&[])
                        .ends_with(b"simulator")
                })
                .unwrap_or(false)
        })
    };
    wait_until(
        Duration::from_secs(10),
        Duration::from_millis(50),
        || simulator().is_some(),
        || "the simulator did not start".into(),
    );
    // About 10 s simulated at five times real time (the launch itself takes a moment).
    std::thread::sleep(Duration::from_secs(3));
    let pid = simulator().expect("the simulator is running");
    Command::new("kill").args(["-9", &pid]).status().unwrap();
    let out = wait_with_deadline(sitl, Duration::from_secs(30));
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(4), "aborted: {err}");
    let s: Value = serde_json::from_str(&std::fs::read_to_string(&summary).unwrap()).unwrap();
    assert_eq!(s["outcome"], "aborted");
    assert!(
        s["message"]
            .as_str()
            .unwrap()
            .contains("simulator killed by a signal"),
        "{s}"
    );
    let t = num(&s, "sim_time_s");
    assert!(t > 8.0 && t < 20.0, "the autopilot's last frame: {t} s");
    assert_eq!(t, num(&s["autopilot_report"], "sim_time_s"));
}

struct Sim {
    child: Child,
    addr: String,
    stderr: std::thread::JoinHandle<String>,
}

fn start_simulator(extra: &[&str], report: &Path) -> Sim {
    let report = report.to_str().unwrap();
    let args: Vec<&str> = ["--speed", "max", "--report", report]
        .into_iter()
        .chain(extra.iter().copied())
        .collect();
    let (mut child, addr) = clients::start_simulator(&args, Stdio::piped());
    let err = child.stderr.take().unwrap();
    let stderr = std::thread::spawn(move || {
        let mut s = String::new();
        for l in BufReader::new(err).lines().map_while(Result::ok) {
            s.push_str(&l);
            s.push('\n');
        }
        s
    });
    Sim {
        child,
        addr,
        stderr,
    }
}

fn autopilot(args: &[&str]) -> Command {
    let mut c = Command::new(bin_dir().join("autopilot"));
    let data = std::env::temp_dir().join(format!("sitl-e2e-{}-ap-data", std::process::id()));
    // Flight logs go to a scratch directory, not the user's state directory.
    c.arg("--log-dir")
        .arg(std::env::temp_dir().join(format!("sitl-e2e-{}-autopilot-logs", std::process::id())))
        .args(args)
        .arg("--no-gcs")
        .arg("--data-dir")
        .arg(data)
        .stdin(Stdio::piped())
        .stdout(Stdio::null())
        .stderr(Stdio::piped());
    c
}

fn stop_simulator(sim: Sim) -> (String, Value, PathBuf) {
    let Sim {
        mut child, stderr, ..
    } = sim;
    drop(child.stdin.take());
    let _ = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status();
    wait_for_exit(
        &mut child,
        Duration::from_secs(10),
        "simulator did not stop",
    );
    (stderr.join().unwrap(), Value::Null, PathBuf::new())
}

#[test]
fn the_autopilot_may_start_first_and_the_simulator_waits_for_it_otherwise() {
    let dir = scratch("order");
    // Autopilot first: it announces itself to a port nobody listens on yet.
    let port = free_udp_port();
    let sim_addr = format!("127.0.0.1:{port}");
    let ap = autopilot(&["--sim", &sim_addr, "--scenario", "hover"])
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_millis(500));
    let report = dir.join("sim.json");
    let mut sim = Command::new(bin_dir().join("simulator"))
        .args([
            "--port",
            &port.to_string(),
            "--speed",
            "max",
            "--report",
            report.to_str().unwrap(),
        ])
        .stdin(Stdio::piped())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let out = wait_with_deadline(ap, Duration::from_secs(60));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(err.contains("waiting for the simulator"), "{err}");
    assert!(err.contains("landed and disarmed"), "{err}");
    drop(sim.stdin.take());
    let _ = Command::new("kill")
        .args(["-INT", &sim.id().to_string()])
        .status();
    let sim_out = wait_with_deadline(sim, Duration::from_secs(10));
    assert!(String::from_utf8_lossy(&sim_out.stderr).contains("autopilot connected"));
}

#[test]
fn a_silent_autopilot_is_reported_and_a_restarted_one_takes_over() {
    let dir = scratch("restart");
    let report = dir.join("sim.json");
    let sim = start_simulator(&["--autopilot-timeout", "0.3"], &report);
    // First autopilot: no scenario, it just answers; then it is killed.
    let mut first = autopilot(&["--sim", &sim.addr]).spawn().unwrap();
    std::thread::sleep(Duration::from_millis(400));
    first.kill().unwrap();
    first.wait().unwrap();
    // The simulator notices, runs on with motors off, and then a new autopilot flies.
    std::thread::sleep(Duration::from_millis(700));
    let second = autopilot(&["--sim", &sim.addr, "--scenario", "hover"])
        .spawn()
        .unwrap();
    let out = wait_with_deadline(second, Duration::from_secs(60));
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let (err, _, _) = stop_simulator(sim);
    assert!(err.contains("autopilot silent"), "{err}");
    assert!(
        err.contains("autopilot is back") || err.matches("autopilot connected").count() >= 2,
        "{err}"
    );
    let r: Value = serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    assert!(r["autopilot_timeouts"].as_u64().unwrap() >= 1);
    assert_eq!(r["crashed"], false);
}

#[test]
fn bad_files_and_options_get_errors_that_say_what_is_wrong() {
    let dir = scratch("bad");
    let path = dir.join("broken.toml");
    std::fs::write(
        &path,
        include_str!("../../link/vehicles/x500.toml")
            .replace("mass_kg = 2.064", "mass_kg = \"heavy\""),
    )
    .unwrap();
    let simulator = || Command::new(bin_dir().join("simulator"));
    let (code, err) =
        exit_and_stderr(simulator().args(["--vehicle", path.to_str().unwrap(), "--port", "0"]));
    assert_eq!(code, Some(1));
    assert!(
        err.contains("broken.toml") && err.contains("airframe.mass_kg"),
        "{err}"
    );

    // Issue 18: NaN says the field and that it must be a finite number.
    std::fs::write(
        &path,
        include_str!("../../link/vehicles/x500.toml").replace("mass_kg = 2.064", "mass_kg = nan"),
    )
    .unwrap();
    let (code, err) =
        exit_and_stderr(simulator().args(["--vehicle", path.to_str().unwrap(), "--port", "0"]));
    assert_eq!(code, Some(1));
    assert!(
        err.contains("airframe.mass_kg") && err.contains("must be a finite number"),
        "{err}"
    );
    assert!(!err.contains("invalid type"), "{err}");

    let (_, err) = exit_and_stderr(simulator().args(["--speed", "fast"]));
    assert!(err.contains("--speed"), "bad speed");
    let (_, err) = exit_and_stderr(simulator().args(["--home", "95,0,0"]));
    assert!(err.contains("latitude"));
    let (code, err) =
        exit_and_stderr(Command::new(env!("CARGO_BIN_EXE_sitl")).args(["--scenario", "loop"]));
    assert_eq!(code, Some(1));
    assert!(
        err.contains("unknown scenario") && err.contains("hover"),
        "{err}"
    );
}

/// Processes whose command line mentions `needle` (the per-test work directory).
fn processes_mentioning(needle: &str) -> Vec<String> {
    let out = Command::new("pgrep").args(["-f", needle]).output().unwrap();
    String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(str::to_string)
        .collect()
}

fn wait_until_gone(needle: &str, limit: Duration) {
    wait_until(
        limit,
        Duration::from_millis(50),
        || processes_mentioning(needle).is_empty(),
        || format!("processes left behind: {:?}", processes_mentioning(needle)),
    );
}

fn start_serving_sitl(dir: &Path) -> Child {
    let child = Command::new(env!("CARGO_BIN_EXE_sitl"))
        .arg("--work-dir")
        .arg(dir.join("work"))
        .arg("--no-gcs")
        .arg("--data-dir")
        .arg(dir.join("data"))
        .args(["--speed", "max"])
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Both children are up once they mention the work dir in their command lines.
    let needle = dir.join("work").display().to_string();
    wait_until(
        Duration::from_secs(10),
        Duration::from_millis(50),
        || processes_mentioning(&needle).len() >= 2,
        || "children did not start".into(),
    );
    child
}

#[test]
fn ctrl_c_stops_both_children_cleanly() {
    bin_dir();
    let dir = scratch("ctrl-c");
    let sitl = start_serving_sitl(&dir);
    std::thread::sleep(Duration::from_millis(500));
    Command::new("kill")
        .args(["-INT", &sitl.id().to_string()])
        .status()
        .unwrap();
    let out = wait_with_deadline(sitl, Duration::from_secs(15));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("interrupted"), "{err}");
    assert_eq!(out.status.code(), Some(4), "aborted");
    wait_until_gone(
        &dir.join("work").display().to_string(),
        Duration::from_secs(5),
    );
    // Both wrote their reports on the way out: a clean stop, not a kill.
    assert!(dir.join("work/simulator-report.json").exists());
    assert!(dir.join("work/autopilot-report.json").exists());
}

#[test]
fn killing_the_launcher_leaves_no_orphans() {
    bin_dir();
    let dir = scratch("kill-9");
    let mut sitl = start_serving_sitl(&dir);
    sitl.kill().unwrap(); // SIGKILL: no chance to clean up
    sitl.wait().unwrap();
    wait_until_gone(
        &dir.join("work").display().to_string(),
        Duration::from_secs(5),
    );
}

#[test]
fn a_restarted_simulator_resets_the_autopilot() {
    let dir = scratch("sim-restart");
    let port = free_udp_port();
    let sim_cmd = || {
        Command::new(bin_dir().join("simulator"))
            .args(["--port", &port.to_string(), "--speed", "max", "--report"])
            .arg(dir.join("sim.json"))
            .stdin(Stdio::piped())
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap()
    };
    let mut first = sim_cmd();
    let mut ap = autopilot(&[
        "--sim",
        &format!("127.0.0.1:{port}"),
        "--sim-timeout",
        "0.3",
    ])
    .spawn()
    .unwrap();
    std::thread::sleep(Duration::from_millis(700));
    first.kill().unwrap();
    first.wait().unwrap();
    std::thread::sleep(Duration::from_millis(800));
    let mut second = sim_cmd();
    std::thread::sleep(Duration::from_millis(700));
    drop(ap.stdin.take());
    drop(second.stdin.take());
    let _ = Command::new("kill")
        .args(["-INT", &ap.id().to_string()])
        .status();
    let out = wait_with_deadline(ap, Duration::from_secs(10));
    let _ = second.kill();
    let _ = second.wait();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("simulator silent"), "{err}");
    assert!(err.contains("simulator is back"), "{err}");
    assert!(err.contains("restarted); resetting"), "{err}");
}

/// Issue 19: a simulator may send HIL_SENSOR, HIL_GPS and HIL_STATE_QUATERNION each in its own
/// datagram (jMAVSim does). Ours does so with `--split-datagrams`: with HIL_SENSOR last the
/// flight is bit for bit the one-datagram flight; with it first, a fix reaches the estimator
/// with the next frame, and the flight still aligns, arms and lands on the estimate. With
/// `--truth-on-request` the simulator sends the truth only once asked (jMAVSim's way): the
/// autopilot's SET_MESSAGE_INTERVAL for it gets it, so the estimate is still scored.
#[test]
fn a_simulator_that_sends_each_message_in_its_own_datagram_is_flown() {
    bin_dir();
    let run = |name: &str, extra: &[&str]| {
        let mut args = vec!["--scenario", "box", "--no-log"];
        args.extend_from_slice(extra);
        let (code, s, err) = sitl(name, &args);
        assert_eq!(code, 0, "{name}: {err}");
        assert_eq!(s["outcome"], "landed", "{name}");
        s
    };
    let one = run("split-none", &[]);
    let last = run("split-last", &["--simulator-arg=--split-datagrams"]);
    assert_eq!(one["truth_hash"], last["truth_hash"]);
    let first = run(
        "split-first",
        &[
            "--simulator-arg=--split-datagrams=sensor-first",
            "--simulator-arg=--truth-on-request",
        ],
    );
    assert!(num(&first, "est_rms_horizontal_m") < 0.5, "{first}");
    assert!(num(&first, "max_tracking_error_m") < 1.0, "{first}");
}

/// Issue 19: a simulator that stamps HIL_GPS when it sends it (jMAVSim) rather than when the
/// fix was measured. EKF2_GPS_DELAY set to the fixes' age (52 ms here: 50 ms of latency, sent
/// with the next 4 ms frame) gives back the measurement times, and the flight is bit for bit
/// the one against a simulator that stamps them; without it the estimator fuses each fix
/// against the wrong state, and the flight differs.
#[test]
fn ekf2_gps_delay_undoes_a_simulator_that_stamps_its_fixes_when_sent() {
    bin_dir();
    let sitl_bin = Path::new(env!("CARGO_BIN_EXE_sitl"));
    let fly = |name: &str, delay_ms: Option<f64>, stamped_at_send: bool| {
        let dir = scratch(name);
        if let Some(d) = delay_ms {
            std::fs::create_dir_all(dir.join("data")).unwrap();
            std::fs::write(
                dir.join("data/params.json"),
                format!("{{\"EKF2_GPS_DELAY\": {d}}}"),
            )
            .unwrap();
        }
        let mut args = vec!["--scenario", "box", "--no-gcs", "--no-log"];
        if stamped_at_send {
            args.push("--simulator-arg=--gps-stamped-at-send");
        }
        let r = run_sitl(sitl_bin, &dir, &args, Duration::from_secs(120));
        assert_eq!(r.code, 0, "{name}: {}", r.stderr);
        r.summary()["truth_hash"].as_str().unwrap().to_string()
    };
    let measured = fly("gps-stamp-measured", None, false);
    let undone = fly("gps-stamp-delay", Some(52.0), true);
    let ignored = fly("gps-stamp-no-delay", None, true);
    assert_eq!(measured, undone);
    assert_ne!(measured, ignored);
}
