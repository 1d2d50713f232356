//! Failures and what the vehicle does (issue 18): the battery's warning levels and
//! COM_LOW_BAT_ACT, flown end to end with the real binaries; the battery as a pymavlink ground
//! station reads it. (GPS loss is in sitl.rs, beside the crash tests.)
//!
//! They need the release binaries and the venv's clients: `scripts/test.sh` builds and installs
//! both first.

use std::path::Path;
use std::time::Duration;

use serde_json::Value;
use tests::clients::{self, bin_dir, free_udp_port, run_sitl, scratch, ServingSitl};

fn square() -> String {
    clients::repo_root()
        .join("missions/examples/square-20m.plan")
        .display()
        .to_string()
}

fn fly(name: &str, args: &[&str]) -> (i32, Value, String) {
    let args = [args, &["--no-gcs", "--speed", "max"]].concat();
    let r = run_sitl(
        Path::new(env!("CARGO_BIN_EXE_sitl")),
        &scratch(name),
        &args,
        Duration::from_secs(120),
    );
    (r.code, r.summary(), r.stderr)
}

fn kinds(s: &Value) -> Vec<(String, String)> {
    s["failsafes"]
        .as_array()
        .expect("failsafes")
        .iter()
        .map(|f| {
            (
                f["kind"].as_str().unwrap_or("?").to_string(),
                f["action"].as_str().unwrap_or("?").to_string(),
            )
        })
        .collect()
}

fn final_distance_from_home_m(s: &Value) -> f64 {
    let p = &s["simulator_report"]["final_pos_ned_m"];
    p[0].as_f64().unwrap().hypot(p[1].as_f64().unwrap())
}

/// A 20 m square started on a nearly empty pack: warned on the ground (low), then at the
/// critical level COM_LOW_BAT_ACT 3 returns home and the emergency level lands it; 2 lands
/// where the critical level finds it; 0 (PX4's default) only warns. Each says so, in the
/// summary, the STATUSTEXT and the log, and every flight lands.
#[test]
fn the_battery_warns_then_returns_or_lands_as_com_low_bat_act_says() {
    bin_dir();
    let plan = square();
    // return: the critical level comes on the square's second leg.
    let (code, s, err) = fly(
        "battery-return",
        &[
            "--mission",
            &plan,
            "--battery-charge",
            "0.09",
            "--param",
            "COM_LOW_BAT_ACT=3",
            // The levels alone: no flight-time estimate (its own test is below).
            "--param",
            "COM_FLTT_LOW_ACT=0",
        ],
    );
    assert_eq!((code, s["outcome"].as_str()), (0, Some("landed")), "{err}");
    assert_eq!(
        kinds(&s),
        [
            ("battery_low".to_string(), "warn".to_string()),
            ("battery_critical".into(), "rtl".into()),
            ("battery_emergency".into(), "land".into()),
        ]
    );
    assert!(err.contains("Critical battery") && err.contains("returning to launch"));
    let home = final_distance_from_home_m(&s);
    assert!(home < 1.5, "returned home: landed {home:.2} m from it");
    assert!(
        s["waypoints_reached"].as_u64().unwrap() < s["waypoints_total"].as_u64().unwrap(),
        "the mission was cut short"
    );
    // The log has the pack's readings, falling, and the failsafes.
    let log = s["log_path"].as_str().expect("a flight log");
    let (ok, v) = clients::check_flight_log(
        &clients::python(),
        Path::new(log),
        &serde_json::json!({
            "expected_topics": ["/battery", "/vehicle/failsafe"],
            "rates_hz": {"/battery": 10.0},
            "texts": {"/vehicle/failsafe": ["battery_critical", "battery_emergency"]},
        }),
    );
    assert!(ok, "{}", v["failures"]);

    // land: down where the critical level came, far from home.
    let (code, s, err) = fly(
        "battery-land",
        &[
            "--mission",
            &plan,
            "--battery-charge",
            "0.09",
            "--param",
            "COM_LOW_BAT_ACT=2",
            "--param",
            "COM_FLTT_LOW_ACT=0",
        ],
    );
    assert_eq!((code, s["outcome"].as_str()), (0, Some("landed")), "{err}");
    assert_eq!(kinds(&s)[1], ("battery_critical".into(), "land".into()));
    let away = final_distance_from_home_m(&s);
    assert!(away > 5.0, "landed where it was, {away:.2} m from home");

    // warning only (PX4's default): the mission is flown to its end on 8 %.
    let (code, s, err) = fly(
        "battery-warn",
        &[
            "--mission",
            &plan,
            "--battery-charge",
            "0.08",
            "--param",
            "COM_FLTT_LOW_ACT=0",
        ],
    );
    assert_eq!((code, s["outcome"].as_str()), (0, Some("landed")), "{err}");
    assert!(
        kinds(&s).iter().all(|(_, a)| a == "warn"),
        "{:?}",
        kinds(&s)
    );
    assert_eq!(s["waypoints_reached"], s["waypoints_total"]);
    let left = s["simulator_report"]["battery"]["remaining"]
        .as_f64()
        .unwrap();
    assert!(left < 0.05, "{left}");
}

/// A pack at or below the critical level is refused: the launcher says why and ends the run.
#[test]
fn a_critical_battery_is_refused_at_arming_and_the_run_says_why() {
    bin_dir();
    let (code, s, err) = fly(
        "battery-refused",
        &[
            "--mission",
            &square(),
            "--battery-charge",
            "0.06",
            "--param",
            "COM_FLTT_LOW_ACT=0",
        ],
    );
    assert_eq!(s["outcome"], "aborted", "{err}");
    assert_eq!(code, 4);
    let msg = s["message"].as_str().unwrap();
    assert!(
        msg.contains("not become ready to arm") && msg.contains("Critical battery: 6 %"),
        "{msg}"
    );
    assert!(s["sim_time_s"].as_f64().unwrap() < 90.0, "{s}");
}

/// PX4's flight-time estimate (BAT1_CAPACITY, BAT_AVRG_CURRENT; RTL_TIME_FACTOR x the
/// return's time + RTL_TIME_MARGIN): a mission the pack cannot fly and come back from is
/// refused at upload, naming the first item beyond it, and the old plan kept; one the
/// expected current made look possible returns home once the current drawn in flight says it
/// is not (COM_FLTT_LOW_ACT 3, PX4's default).
#[test]
fn the_flight_time_left_refuses_a_mission_it_cannot_fly_and_returns_in_time() {
    bin_dir();
    let survey = clients::repo_root()
        .join("missions/examples/survey-lawnmower.waypoints")
        .display()
        .to_string();
    let (code, s, err) = fly(
        "flight-time-refused",
        &["--mission", &survey, "--battery-charge", "0.18"],
    );
    assert_eq!(
        (code, s["outcome"].as_str()),
        (5, Some("mission_rejected")),
        "{err}"
    );
    let msg = s["message"].as_str().unwrap();
    assert!(
        msg.contains("mission item")
            && msg.contains("beyond the battery")
            && msg.contains("previous plan kept"),
        "{msg}"
    );
    // A bigger pack flies it whole.
    let (code, s, err) = fly(
        "flight-time-enough",
        &[
            "--mission",
            &survey,
            "--battery-charge",
            "0.35",
            "--seed",
            "3",
        ],
    );
    assert_eq!((code, s["outcome"].as_str()), (0, Some("landed")), "{err}");
    assert_eq!(s["waypoints_reached"], s["waypoints_total"]);
    assert!(
        kinds(&s).iter().all(|(k, _)| k != "flight_time_low"),
        "{:?}",
        kinds(&s)
    );
    // Told to expect a third of the current it draws: accepted, then the in-flight average
    // says the truth and it returns home with time to land.
    let (code, s, err) = fly(
        "flight-time-return",
        &[
            "--mission",
            &survey,
            "--battery-charge",
            "0.18",
            "--param",
            "BAT_AVRG_CURRENT=6",
            "--wind",
            "3:60:0.5",
        ],
    );
    assert_eq!((code, s["outcome"].as_str()), (0, Some("landed")), "{err}");
    let k = kinds(&s);
    assert!(
        k.contains(&("flight_time_low".to_string(), "rtl".to_string())),
        "{k:?}"
    );
    assert!(err.contains("Remaining flight time low"), "{err}");
    let home = final_distance_from_home_m(&s);
    assert!(home < 1.5, "returned home: landed {home:.2} m from it");
    assert!(s["waypoints_reached"].as_u64().unwrap() < s["waypoints_total"].as_u64().unwrap());
    let left = s["simulator_report"]["battery"]["remaining"]
        .as_f64()
        .unwrap();
    assert!(left > 0.03, "landed with charge left: {left}");
}

/// pymavlink reads the pack in BATTERY_STATUS and SYS_STATUS, sets COM_LOW_BAT_ACT as an
/// INT32, and sees the rotors' current and the sag in the air.
#[test]
fn a_ground_station_reads_the_battery_and_its_load() {
    bin_dir();
    let port = free_udp_port();
    let dir = scratch("battery-gcs");
    let args: Vec<String> = vec![
        "--gcs".into(),
        format!("udpout:127.0.0.1:{port}"),
        "--speed".into(),
        "4".into(),
        "--battery-charge".into(),
        "0.5".into(),
    ];
    let mut sitl = ServingSitl::serve_in(env!("CARGO_BIN_EXE_sitl").as_ref(), &dir, &args);
    let (out, summary) = sitl.run_and_finish(
        "battery.py",
        &[port.to_string(), "0.5".into(), "4".into()],
        Duration::from_secs(180),
    );
    println!("{out}");
    let b = &summary["simulator_report"]["battery"];
    assert!(b["consumed_mah"].as_f64().unwrap() > 1.0, "{b}");
}

/// The links as faults (issue 18's soak). A simulator link that loses 1 datagram in 20 flies
/// the same flight bit for bit (the lockstep's resend recovers every loss); so does a
/// ground-station link that loses a quarter each way from the start, through the launcher's
/// upload, arming and mission start. Ground-station links that go off for longer than
/// COM_DL_LOSS_T bring the vehicle home under NAV_DLL_ACT 2 (the loss counted in simulated
/// time, since it happens in the simulation), said in the summary and the log; links back
/// within COM_DL_LOSS_T change nothing.
#[test]
fn lost_datagrams_change_no_flight_and_a_lost_ground_station_brings_the_vehicle_home() {
    bin_dir();
    let plan = square();
    let base = ["--mission", &plan, "--seed", "4", "--wind", "3:60:0.5"];
    let (code, clean, err) = fly("links-clean", &base);
    assert_eq!(code, 0, "{err}");
    let hash = clean["truth_hash"].as_str().unwrap().to_string();
    for (name, faults) in [
        (
            "links-simlink-lossy",
            &["simlink-intermittent@4", "simlink-ok@40"][..],
        ),
        ("links-mavlink-lossy", &["mavlink-intermittent@0"][..]),
    ] {
        let args: Vec<&str> = base
            .iter()
            .copied()
            .chain(faults.iter().flat_map(|f| ["--fault", *f]))
            .collect();
        let (code, s, err) = fly(name, &args);
        assert_eq!(
            (code, s["outcome"].as_str()),
            (0, Some("landed")),
            "{name}: {err}"
        );
        assert_eq!(s["truth_hash"], hash.as_str(), "{name}: the same flight");
        let lost = if name.contains("simlink") {
            s["simulator_report"]["link_datagrams_lost"]
                .as_u64()
                .unwrap()
        } else {
            s["autopilot_report"]["gcs_datagrams_lost_out"]
                .as_u64()
                .unwrap()
        };
        assert!(lost >= 10, "{name}: {lost} datagrams lost");
    }

    let default_plan = clients::repo_root()
        .join("missions/examples/default.plan")
        .display()
        .to_string();
    let lost = [
        "--mission",
        &default_plan,
        "--param",
        "NAV_DLL_ACT=2",
        "--fault",
        "mavlink-off@20",
    ];
    let (code, s, err) = fly("links-mavlink-off", &lost);
    assert_eq!((code, s["outcome"].as_str()), (0, Some("landed")), "{err}");
    assert_eq!(kinds(&s), [("gcs_lost".to_string(), "rtl".to_string())]);
    let t = s["failsafes"][0]["t_s"].as_f64().unwrap();
    assert!(
        (30.0..30.5).contains(&t),
        "lost 10 simulated s after 20 s: {t}"
    );
    assert!(
        s["message"]
            .as_str()
            .unwrap()
            .contains("after the gcs_lost failsafe (rtl)"),
        "{}",
        s["message"]
    );
    let home = final_distance_from_home_m(&s);
    assert!(home < 1.5, "returned home: landed {home:.2} m from it");
    assert!(s["waypoints_reached"].as_u64().unwrap() < s["waypoints_total"].as_u64().unwrap());
    assert!(
        s["autopilot_report"]["gcs_datagrams_lost_out"]
            .as_u64()
            .unwrap()
            > 10
    );
    let log = s["log_path"].as_str().expect("log_path");
    let out = clients::autopilot_review(&[log, "--json"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let review: Value = serde_json::from_slice(&out.stdout).unwrap();
    let said = review["failsafes"].to_string();
    assert!(said.contains("gcs_lost triggered -> rtl"), "{said}");
    assert!(
        review["metadata"].to_string().contains("mavlink-off@20"),
        "{}",
        review["metadata"]
    );

    // Found by the soak: the launcher's own ground station fell silent after arming, so a
    // flight longer than COM_DL_LOSS_T of wall time (a loaded machine, a slow --speed) was
    // "lost" with no fault at all. It sends its HEARTBEAT every second now.
    let slow = clients::run_sitl(
        Path::new(env!("CARGO_BIN_EXE_sitl")),
        &scratch("links-slow-launcher"),
        &[
            "--mission",
            &plan,
            "--param",
            "NAV_DLL_ACT=2",
            "--no-gcs",
            "--speed",
            "5",
        ],
        Duration::from_secs(120),
    );
    let s = slow.summary();
    assert_eq!(s["outcome"], "landed", "{}", slow.stderr);
    assert!(
        s["wall_time_s"].as_f64().unwrap() > 12.0,
        "longer than COM_DL_LOSS_T"
    );
    assert!(kinds(&s).is_empty(), "{:?}", kinds(&s));
    assert_eq!(s["waypoints_reached"], s["waypoints_total"]);

    // Back 6 s later: no failsafe, the whole mission.
    let back = [&lost[..], &["--fault", "mavlink-ok@26"]].concat();
    let (code, s, err) = fly("links-mavlink-back", &back);
    assert_eq!((code, s["outcome"].as_str()), (0, Some("landed")), "{err}");
    assert!(kinds(&s).is_empty(), "{:?}", kinds(&s));
    assert_eq!(s["waypoints_reached"], s["waypoints_total"]);
}
