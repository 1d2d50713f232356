//! The autopilot against a simulator that is not ours: `jmavsim-double`, a lockstep simulator
//! of the test suite that behaves as PX4's jMAVSim does (one message per datagram, the truth
//! only when asked and with jMAVSim's field meanings, GPS stamped when sent for a fix 200 ms
//! old, a fixed magnetic field, 5 ms rotors, no resend, Unix-time stamps, its first peer only,
//! `-tcp` listening), flying its default quad (`--vehicle jmavsim-quad`). Real processes, real
//! sockets; the mission is uploaded by the launcher's ground station over real MAVLink.
//!
//! They need the release binaries: `scripts/test.sh` builds them first.

use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use serde_json::Value;
use tests::clients::{bin_dir, free_tcp_port, scratch, wait_with_deadline};

/// The epoch the double's clock starts at (2026-12-24): reports must count from it.
const EPOCH_US: u64 = 1_798_070_400_000_000;

/// The autopilot's settings for jMAVSim: its truth altitude, its GPS delay and its field's
/// declination (what a PX4 user sets for it too), and an accelerometer noise for its ground,
/// which stops the vehicle with no accelerometer impulse (README, "Against another simulator").
const JMAVSIM_ARGS: [&str; 8] = [
    "--truth-alt",
    "local-down",
    "--param",
    "EKF2_GPS_DELAY=200",
    "--param",
    "EKF2_MAG_DECL=2.72",
    "--param",
    "EKF2_ACC_NOISE=0.03",
];

/// Simulated seconds from the double's touchdown (its truth CSV: back on the ground after
/// flying) to the autopilot's "Landed" (its stderr, same clock: both count from the first
/// frame).
fn landing_delay_s(truth_csv: &Path, stderr: &str) -> f64 {
    let text = std::fs::read_to_string(truth_csv).expect("truth CSV");
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |name: &str| header.iter().position(|h| h.trim() == name).unwrap();
    let (ct, cd) = (col("t_s"), col("d"));
    let mut airborne = false;
    let mut touchdown = None;
    for l in lines {
        let f: Vec<f64> = l.split(',').map(|v| v.trim().parse().unwrap()).collect();
        if f[cd] < -0.5 {
            airborne = true;
        }
        if airborne && f[cd] > -0.005 {
            touchdown = Some(f[ct]);
            break;
        }
    }
    let touchdown = touchdown.expect("the double's truth flew and came down");
    let landed = stderr
        .lines()
        .find(|l| l.ends_with("  Landed"))
        .and_then(|l| l.split("t =").nth(1))
        .and_then(|r| r.split_whitespace().next())
        .and_then(|v| v.parse::<f64>().ok())
        .unwrap_or_else(|| panic!("no Landed line:\n{stderr}"));
    landed - touchdown
}

/// A running double: its stderr lines as they come.
struct Double {
    child: Child,
    lines: Arc<Mutex<Vec<String>>>,
}

impl Double {
    /// Starts `jmavsim-double` with `args` and returns it with the address it prints as
    /// `listening on PREFIX...` (`None` when `listens` is false: it connects instead).
    fn start(args: &[&str], listens: Option<&str>) -> (Self, Option<String>) {
        let mut child = Command::new(bin_dir().join("jmavsim-double"))
            .args(["--epoch-us", &EPOCH_US.to_string(), "--watch-stdin"])
            .args(["--idle-timeout", "60"])
            .args(args)
            .stdin(Stdio::piped())
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .expect("spawn jmavsim-double (cargo build --release --workspace)");
        let lines = Arc::new(Mutex::new(Vec::new()));
        let (tx, rx) = std::sync::mpsc::channel();
        let stderr = child.stderr.take().unwrap();
        let keep = lines.clone();
        let prefix = listens.map(|p| format!("jmavsim-double: listening on {p}"));
        std::thread::spawn(move || {
            for line in BufReader::new(stderr).lines().map_while(Result::ok) {
                if let Some(addr) = prefix.as_ref().and_then(|p| line.strip_prefix(p.as_str())) {
                    let _ = tx.send(addr.to_string());
                }
                keep.lock().unwrap().push(line);
            }
        });
        let addr = listens.map(|_| {
            rx.recv_timeout(Duration::from_secs(10))
                .expect("the double did not print its address within 10 s")
        });
        (Self { child, lines }, addr)
    }

    /// Stops it (stdin closed) and returns its stderr.
    fn stop(mut self) -> String {
        drop(self.child.stdin.take());
        let _ = wait_with_deadline(self.child, Duration::from_secs(10));
        std::thread::sleep(Duration::from_millis(50));
        self.lines.lock().unwrap().join("\n")
    }
}

/// Runs the autopilot with `args` to its end (a scenario lands and exits) and returns its
/// report and stderr.
fn autopilot(dir: &Path, args: &[&str]) -> (Value, String) {
    let report = dir.join("report.json");
    let out = wait_with_deadline(
        Command::new(bin_dir().join("autopilot"))
            .args(["--vehicle", "jmavsim-quad", "--no-log"])
            .args(["--data-dir", dir.join("data").to_str().unwrap()])
            .args(["--report", report.to_str().unwrap()])
            .args(args)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("spawn autopilot"),
        Duration::from_secs(180),
    );
    let stderr = String::from_utf8_lossy(&out.stderr).to_string();
    assert!(out.status.success(), "autopilot failed:\n{stderr}");
    let text = std::fs::read_to_string(&report).unwrap_or_else(|e| panic!("{e}:\n{stderr}"));
    (serde_json::from_str(&text).expect("report JSON"), stderr)
}

fn num(r: &Value, key: &str) -> f64 {
    r[key]
        .as_f64()
        .unwrap_or_else(|| panic!("{key} missing in {r:#}"))
}

/// What every flight against the double shows: landed, times counted from the first frame
/// of the epoch clock, the truth read with jMAVSim's meanings (read as AMSL the vehicle would
/// be ~490 m from where it is), and the estimator within `est_m` of it.
fn assert_flew(r: &Value, stderr: &str, max_track_m: f64, est_m: f64) {
    assert_eq!(r["outcome"], "landed", "{r:#}\n{stderr}");
    assert!(
        stderr.contains("the simulator's clock is the Unix time"),
        "{stderr}"
    );
    let base = r["sim_clock_base_us"].as_u64().unwrap();
    assert!(
        (EPOCH_US..EPOCH_US + 2_000_000).contains(&base),
        "clock base {base}"
    );
    let t = num(r, "sim_time_s");
    assert!(
        (10.0..300.0).contains(&t),
        "sim time {t} s from the first frame"
    );
    let track = num(r, "max_tracking_error_m");
    assert!(track < max_track_m, "tracking {track} m\n{stderr}");
    let (h, v, att) = (
        num(r, "est_rms_horizontal_m"),
        num(r, "est_rms_vertical_m"),
        num(r, "est_attitude_rms_deg"),
    );
    println!(
        "tracking max {track:.3} m, rms {:.3} m; estimator rms horizontal {h:.3} m, vertical \
         {v:.3} m, attitude {att:.2} deg; innovation pass {:.3}; answers resent {}",
        num(r, "rms_tracking_error_m"),
        num(r, "innovation_pass_fraction"),
        r["answer_resends"]
    );
    assert!(h < est_m && v < est_m, "estimator rms {h} / {v} m");
    assert!(att < 1.5, "attitude rms {att} deg");
    assert!(num(r, "innovation_pass_fraction") > 0.95, "{r:#}");
}

/// Hover and the box over UDP as jMAVSim's `-udp` speaks it; the box again with a frame and
/// an answer lost (the double never resends: the autopilot's resent answer goes on).
#[test]
fn hover_and_box_fly_against_a_jmavsim_like_simulator_over_udp() {
    for (seed, scenario, drops) in [
        ("1", "hover", vec![]),
        ("2", "box", vec![]),
        (
            "3",
            "box",
            vec!["--drop-datagram-at", "12.5", "--drop-answer-at", "30"],
        ),
    ] {
        let dir = scratch(&format!("jmavsim-udp-{scenario}-{seed}"));
        let truth = dir.join("truth.csv");
        let mut args = vec!["--udp", "0", "--seed", seed];
        args.extend(["--truth-csv", truth.to_str().unwrap()]);
        args.extend(drops.iter().copied());
        let (double, addr) = Double::start(&args, Some("udp://"));
        let addr = addr.unwrap();
        let mut ap = vec!["--sim", addr.as_str(), "--scenario", scenario, "--no-gcs"];
        ap.extend(JMAVSIM_ARGS);
        let (r, stderr) = autopilot(&dir, &ap);
        let log = double.stop();
        println!("{scenario}, seed {seed}, drops {drops:?}:");
        assert_flew(&r, &stderr, 0.5, 0.25);
        // The ground stops the vehicle with no accelerometer impulse: the estimate must see it
        // stop (its GPS velocity 200 ms late), the land detector say so, and zero velocity hold
        // it there. Measured 1.2-1.5 s (4 s with the IMU's own noise density as the filter's).
        let delay = landing_delay_s(&truth, &stderr);
        println!("landed {delay:.2} s after touching down");
        assert!(
            (0.5..2.5).contains(&delay),
            "landed {delay} s after touchdown"
        );
        assert!(
            log.contains("ignored peers 0"),
            "one peer only talked to it:\n{log}"
        );
        // A resend is due after 100 ms of wall time without a frame: one per loss, and on a
        // loaded machine perhaps one more now and then (which the double steps as an answer).
        let resends = r["answer_resends"].as_u64().unwrap();
        if drops.is_empty() {
            assert!(resends <= 2, "resends with nothing lost: {resends}");
        } else {
            assert!(log.contains("dropped 2"), "{log}");
            assert!(
                (2..=6).contains(&resends),
                "one resend per loss (100 ms apart): {resends}"
            );
        }
    }
}

/// Over TCP both ways: the double listening as jMAVSim's `-tcp` (the autopilot connects, as
/// PX4 does to 4560: `--sim tcp:`), and connecting to an autopilot that listens (`tcpin:`).
#[test]
fn hover_flies_against_a_jmavsim_like_simulator_over_tcp_either_way() {
    let dir = scratch("jmavsim-tcp");
    let (double, addr) = Double::start(&["--tcp", "127.0.0.1:0", "--seed", "4"], Some("tcp://"));
    let sim = format!("tcp:{}", addr.unwrap());
    let mut ap = vec!["--sim", sim.as_str(), "--scenario", "hover", "--no-gcs"];
    ap.extend(JMAVSIM_ARGS);
    let (r, stderr) = autopilot(&dir, &ap);
    double.stop();
    assert!(stderr.contains("simulator connected at tcp://"), "{stderr}");
    assert_flew(&r, &stderr, 0.3, 0.25);

    let dir = scratch("jmavsim-tcpin");
    let port = free_tcp_port();
    let listen = format!("tcpin:127.0.0.1:{port}");
    let connect = format!("127.0.0.1:{port}");
    let ap_dir = dir.clone();
    let flight = std::thread::spawn(move || {
        let mut ap = vec!["--sim", listen.as_str(), "--scenario", "hover", "--no-gcs"];
        ap.extend(JMAVSIM_ARGS);
        autopilot(&ap_dir, &ap)
    });
    let (double, _) = Double::start(&["--tcp-connect", &connect, "--seed", "5"], None);
    let (r, stderr) = flight.join().expect("autopilot thread");
    double.stop();
    assert_flew(&r, &stderr, 0.3, 0.25);
}

/// A mission uploaded by a ground station (the launcher's, real MAVLink over UDP), its legs
/// not from home, flown and landed against the double.
#[test]
fn a_mission_flies_against_a_jmavsim_like_simulator() {
    let dir = scratch("jmavsim-mission");
    // A triangle north-east of home, 8 m up, then land at its last corner.
    let plan = r#"{"fileType": "Plan", "version": 1, "groundStation": "test",
      "geoFence": {"circles": [], "polygons": [], "version": 2},
      "rallyPoints": {"points": [], "version": 2},
      "mission": {"version": 2, "firmwareType": 12, "vehicleType": 2, "cruiseSpeed": 5,
        "hoverSpeed": 4, "globalPlanAltitudeMode": 1,
        "plannedHomePosition": [47.397742, 8.545594, 488.0],
        "items": [
          {"type": "SimpleItem", "autoContinue": true, "command": 22, "doJumpId": 1,
           "frame": 3, "params": [0, 0, 0, null, 47.397742, 8.545594, 8]},
          {"type": "SimpleItem", "autoContinue": true, "command": 16, "doJumpId": 2,
           "frame": 3, "params": [0, 2, 0, null, 47.397922, 8.545727, 8]},
          {"type": "SimpleItem", "autoContinue": true, "command": 16, "doJumpId": 3,
           "frame": 3, "params": [0, 2, 0, null, 47.397922, 8.545993, 8]},
          {"type": "SimpleItem", "autoContinue": true, "command": 16, "doJumpId": 4,
           "frame": 3, "params": [0, 2, 0, null, 47.398057, 8.545860, 8]},
          {"type": "SimpleItem", "autoContinue": true, "command": 21, "doJumpId": 5,
           "frame": 3, "params": [0, 0, 0, null, 47.398057, 8.545860, 0]}
        ]}}"#;
    let path = dir.join("triangle.plan");
    std::fs::write(&path, plan).unwrap();
    let plan = tests::mission_client::load_plan(&path).expect("plan");
    let (double, addr) = Double::start(&["--udp", "0", "--seed", "6"], Some("udp://"));
    let addr = addr.unwrap();

    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    let socket = rt
        .block_on(tokio::net::UdpSocket::bind("127.0.0.1:0"))
        .expect("bind");
    let gcs = format!("udpout:{}", socket.local_addr().unwrap());
    let report = dir.join("report.json");
    let mut ap = Command::new(bin_dir().join("autopilot"));
    ap.args(["--vehicle", "jmavsim-quad", "--no-log", "--sim", &addr])
        .args(["--gcs", &gcs, "--exit-when-landed"])
        .args(["--data-dir", dir.join("data").to_str().unwrap()])
        .args(["--report", report.to_str().unwrap()])
        .args(JMAVSIM_ARGS)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped());
    let child = ap.spawn().expect("spawn autopilot");
    let outcome = rt
        .block_on(tests::mission_client::fly(
            socket,
            plan,
            Duration::from_secs(120),
        ))
        .expect("the mission flew");
    let out = wait_with_deadline(child, Duration::from_secs(30));
    let stderr = String::from_utf8_lossy(&out.stderr).to_string();
    double.stop();
    assert!(outcome.landed, "{outcome:?}\n{stderr}");
    assert_eq!(
        outcome.reached.len(),
        usize::from(outcome.total),
        "{outcome:?}"
    );
    let r: Value = serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    assert_flew(&r, &stderr, 1.0, 0.3);
    let xt = num(&r, "max_cross_track_m");
    println!(
        "cross-track max {xt:.3} m, rms {:.3} m",
        num(&r, "rms_cross_track_m")
    );
    assert!(xt < 1.0, "cross-track {xt} m");
}

/// The double answers its first peer only (jMAVSim's `-udp`): an autopilot restarted on the
/// same `--bind` port is heard again, and its motors-off answer before the first frame
/// releases the double, which was waiting for the answer the first autopilot never sent.
#[test]
fn a_restarted_autopilot_on_its_port_is_heard_again_by_a_first_peer_simulator() {
    let dir = scratch("jmavsim-restart");
    let (double, addr) = Double::start(&["--udp", "0", "--seed", "7"], Some("udp://"));
    let addr = addr.unwrap();
    let bind = format!("127.0.0.1:{}", tests::clients::free_udp_port());
    // The first autopilot waits on the ground (no scenario) and is killed mid-lockstep.
    let mut first = Command::new(bin_dir().join("autopilot"))
        .args(["--vehicle", "jmavsim-quad", "--no-log", "--no-gcs"])
        .args(["--sim", &addr, "--bind", &bind])
        .args(["--data-dir", dir.join("data1").to_str().unwrap()])
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn autopilot");
    let connected =
        tests::clients::first_line(first.stderr.take().unwrap(), Duration::from_secs(20), |l| {
            l.contains("simulator connected")
        });
    assert!(connected.is_some(), "the first autopilot never connected");
    std::thread::sleep(Duration::from_millis(500));
    first.kill().unwrap();
    let _ = first.wait();
    let mut ap = vec!["--sim", addr.as_str(), "--bind", bind.as_str()];
    ap.extend(["--scenario", "hover", "--no-gcs"]);
    ap.extend(JMAVSIM_ARGS);
    let (r, stderr) = autopilot(&dir, &ap);
    let log = double.stop();
    assert_eq!(r["outcome"], "landed", "{r:#}\n{stderr}\n{log}");
    assert!(log.contains("ignored peers 0"), "{log}");
}
