//! SITL launcher and end-to-end harness.
//!
//! [`launch`] starts `simulator` and `autopilot` as separate child processes (found next to the
//! running executable), wires the simulator link's port between them, waits for the flight to
//! end, stops both, and merges their reports into one [`Summary`]. The `sitl` binary is a thin
//! command line over it; the end-to-end tests call the binary, as a user would.
//!
//! Children are stopped by closing their standard input (each runs with `--watch-stdin`): a
//! clean stop that writes their reports, and one that also happens when the launcher dies.

pub mod campaign;
pub mod clients;
pub mod file_fuzz;
pub mod jmavsim_double;
pub mod mission_client;
pub mod readme;
pub mod venv;
pub mod world_mission;

use std::path::{Path, PathBuf};
use std::process::Stdio;
use std::time::{Duration, Instant};

use anyhow::{anyhow, bail, Context, Result};
use serde::Serialize;
use serde_json::Value;
use tokio::io::{AsyncBufReadExt, BufReader};
use tokio::process::{Child, Command};

/// What to fly.
#[derive(Debug, Clone)]
pub struct LaunchOptions {
    pub scenario: Option<String>,
    pub vehicle: String,
    pub controller: Option<String>,
    /// `eskf` (default) or `truth` (debug).
    pub state_source: Option<String>,
    /// `1`, `N` or `max`.
    pub speed: String,
    pub seed: u64,
    pub home: String,
    pub wind: String,
    /// Simulator faults, `KIND@SECONDS`.
    pub faults: Vec<String>,
    /// Simulated-time limit of a flight ([`LaunchOptions::is_flight`]), s: the simulator stops
    /// there (outcome `timeout`).
    pub timeout_s: f64,
    /// Where the children's reports go.
    pub work_dir: PathBuf,
    /// Directory holding the `simulator` and `autopilot` binaries.
    pub bin_dir: PathBuf,
    /// Ground-station links for the autopilot (`--gcs`); None = its defaults (udpout to 14550
    /// and 14540), `Some(vec![])` = none (`--no-gcs`).
    pub gcs: Option<Vec<String>>,
    /// The autopilot's data directory (plan and parameters); None = its default.
    pub data_dir: Option<PathBuf>,
    /// The autopilot's flight-log directory (`--log-dir`); `None` records no log (`--no-log`).
    pub log_dir: Option<PathBuf>,
    /// A ground-station script arms the vehicle (`sitl --mission`): the autopilot holds the
    /// lockstep from "ready to arm" until it is armed (`--hold-for-arm`), so the flight repeats
    /// bit for bit.
    pub scripted_arming: bool,
    /// More arguments for the autopilot (benchmarks).
    pub autopilot_args: Vec<String>,
    /// More arguments for the simulator (`sitl --simulator-arg`).
    pub simulator_args: Vec<String>,
    /// An obstacle world for both processes (`--world`): the simulator starts the vehicle
    /// below its `start` and ends the flight at a collision; the autopilot loads it too.
    pub world: Option<PathBuf>,
    /// With `world`: the autopilot is told only its bounds and explores it with the range
    /// sensor (the simulator's `--range-sensor`, the autopilot's `--explore-bounds`).
    pub explore: bool,
    /// The simulator sends GPS fixes (`--gps on`, the default); off: none at all
    /// (GPS-denied; the camera then comes on too).
    pub gps: bool,
    /// The simulator's stereo camera (`--camera on|off`), its features fused by the ES-EKF;
    /// `None`: as the vehicle file says (`[simulator.camera] enabled`: the stock crazyflie
    /// carries one), but off when exploring (no landmark map).
    pub camera: Option<bool>,
    /// The autopilot's MAVLink system id (`--sys-id`; 1 + i for `sitl --instances` instance i).
    pub system_id: u8,
}

impl LaunchOptions {
    /// A flight with an end (a scenario, a mission flown by the launcher's ground station, or a
    /// world's start to goal), which `timeout_s` limits; otherwise the run serves ground
    /// stations until stopped.
    pub fn is_flight(&self) -> bool {
        self.scenario.is_some() || self.scripted_arming || self.world.is_some()
    }

    /// `vehicle` with the launcher's defaults (seed 1, the default home, no wind or faults, a
    /// 300 s limit, as fast as it goes) and nothing else: no scenario, world or log, no
    /// ground-station links, the autopilot's default data directory.
    pub fn headless(vehicle: &str, work_dir: PathBuf, bin_dir: PathBuf) -> Self {
        Self {
            scenario: None,
            vehicle: vehicle.into(),
            controller: None,
            state_source: None,
            speed: "max".into(),
            seed: 1,
            home: "47.397742,8.545594,488".into(),
            wind: "0".into(),
            faults: vec![],
            timeout_s: 300.0,
            work_dir,
            bin_dir,
            gcs: Some(vec![]),
            data_dir: None,
            log_dir: None,
            scripted_arming: false,
            autopilot_args: vec![],
            simulator_args: vec![],
            world: None,
            explore: false,
            gps: true,
            camera: None,
            system_id: 1,
        }
    }

    /// The simulator's camera is on (`camera`, else the vehicle file's `[simulator.camera]
    /// enabled` unless exploring, where the autopilot has no landmark map to fuse the
    /// features against; or GPS-denied).
    pub fn camera_on(&self) -> bool {
        self.camera
            .unwrap_or_else(|| !self.explore && vehicle_carries_camera(&self.vehicle))
            || !self.gps
    }
}

/// The vehicle file (stock name or path) says its vehicle carries the stereo camera. A file
/// that does not load says no here; the simulator names what is wrong with it.
pub fn vehicle_carries_camera(vehicle: &str) -> bool {
    link::airframe::VehicleDoc::load(vehicle)
        .ok()
        .and_then(|d| d.section::<simulator::params::SimSection>("simulator").ok())
        .is_some_and(|s| s.camera.enabled)
}

/// The launcher's summary: a public interface (scripts and CI read it); keys are only added.
#[derive(Debug, Clone, Serialize)]
pub struct Summary {
    /// `landed`, `crashed`, `timeout`, or `aborted` (interrupted, or a process failed).
    pub outcome: String,
    pub scenario: Option<String>,
    pub vehicle: String,
    pub controller: Option<String>,
    /// Which state the controllers flew on.
    pub estimator: Option<String>,
    pub seed: u64,
    pub speed: String,
    pub wind: String,
    pub sim_time_s: f64,
    pub wall_time_s: f64,
    pub real_time_factor: f64,
    pub max_tracking_error_m: Option<f64>,
    pub rms_tracking_error_m: Option<f64>,
    pub steps: Value,
    /// Estimate vs truth (absent when flying on truth).
    pub est_rms_horizontal_m: Option<f64>,
    pub est_rms_vertical_m: Option<f64>,
    pub est_attitude_rms_deg: Option<f64>,
    /// Raw GPS vs truth, for comparison.
    pub gps_rms_horizontal_m: Option<f64>,
    /// Fraction of estimator fusions whose innovation test ratio was below 1.
    pub innovation_pass_fraction: Option<f64>,
    /// The same per aiding source (`gps_pos`, `gps_vel`, `baro`, `mag`, `drag`, those that
    /// were gated at least once).
    pub innovation_pass_by_kind: Option<std::collections::BTreeMap<String, f64>>,
    pub max_touchdown_speed_mps: Option<f64>,
    pub truth_hash: Option<String>,
    pub autopilot_timeouts: Option<u64>,
    /// The mission file flown (`--mission`).
    pub mission: Option<String>,
    /// Mission items reached (MISSION_ITEM_REACHED, each seq once) and the navigation items
    /// the mission holds.
    pub waypoints_reached: Option<u64>,
    pub waypoints_total: Option<u64>,
    /// Simulated seconds from arming to disarming after the landing.
    pub mission_time_s: Option<f64>,
    /// Cross-track deviation from the mission legs (navigation issue; absent until measured).
    pub max_cross_track_m: Option<f64>,
    pub rms_cross_track_m: Option<f64>,
    /// The flight's MCAP log (the autopilot's last one if it flew several; absent with
    /// `--no-log` or when the autopilot wrote no report).
    pub log_path: Option<String>,
    /// Every flight log of the run.
    pub log_paths: Vec<String>,
    pub message: String,
    /// The world file flown (`--world`); the keys below are `null` without one.
    pub world: Option<String>,
    /// Contacts of the body (the vehicle file's `body_radius_m`) with a block or a wall of
    /// the world; the first one is a crash.
    pub collisions: Option<u64>,
    /// The collision: `{time_s, pos (the world file's axes, m), pos_ned_m, speed_mps,
    /// obstacle ("blocks[i]" or "bounds"), block ({index, extents, color}) or null, bound
    /// ("xmin" .. "zmax") or null}`; `null` without one.
    pub collision: Value,
    /// Smallest true distance from the body's surface to a block or a wall (the floor is the
    /// ground and does not count) while airborne, m.
    pub min_clearance_m: Option<f64>,
    /// True distance from the world's goal when stopped there (see README, Worlds), m.
    pub goal_error_m: Option<f64>,
    /// Simulated seconds from leaving `start` to the stop at the goal.
    pub time_to_goal_s: Option<f64>,
    /// True path length flown from leaving `start` to the stop at the goal, m.
    pub path_length_m: Option<f64>,
    /// The autopilot's planning time (its report's `planning_ms`), when it reports one.
    pub planning_ms: Option<f64>,
    /// `--explore`: the world was flown known only by its bounds, mapped by the range sensor.
    pub explore: bool,
    /// Exploring: the online planner's plans (each move's first included), those for a
    /// predicted collision, and the periodic ones (`null` when not exploring).
    pub replans: Option<u64>,
    pub replans_collision: Option<u64>,
    pub replans_periodic: Option<u64>,
    /// `on` or `off` (`--gps off`: GPS-denied).
    pub gps: String,
    /// The stereo camera was on (`--camera`, or `--gps off`).
    pub camera: bool,
    /// The estimate's error at the end of the flight (3-D, horizontal), m, and that as a
    /// percentage of the true distance flown (`null` when flying on truth).
    pub est_final_error_m: Option<f64>,
    pub est_final_horizontal_m: Option<f64>,
    pub est_drift_percent: Option<f64>,
    /// With the camera: stereo frames fused, and features fused per frame.
    pub vision_frames: Option<u64>,
    pub vision_features_per_frame: Option<f64>,
    /// The failsafes that started, in order: `{t_s, kind, action, text}` (`kind`:
    /// `gcs_lost`, `geofence`, `offboard_lost`, `manual_lost`, `position_lost`, ...).
    pub failsafes: Vec<Value>,
    pub simulator_report: Value,
    pub autopilot_report: Value,
    /// The vehicle's MAVLink system id.
    pub system_id: u8,
    /// `sitl --instances N` (N > 1): every vehicle's summary, instance 0 first (the keys above
    /// are instance 0's, but `outcome`, `message` and the times, which are all of them);
    /// `null` for one vehicle.
    pub instances: Option<Vec<Summary>>,
}

impl Summary {
    /// Process exit code for this outcome.
    pub fn exit_code(&self) -> i32 {
        match self.outcome.as_str() {
            "landed" => 0,
            "crashed" => 2,
            "timeout" => 3,
            "mission_rejected" => 5,
            _ => 4,
        }
    }
}

/// Finds a sibling binary of the running executable (`target/<profile>/NAME`).
pub fn sibling_binary_dir() -> Result<PathBuf> {
    let exe = std::env::current_exe().context("locating the running executable")?;
    let mut dir = exe
        .parent()
        .map(Path::to_path_buf)
        .ok_or_else(|| anyhow!("no parent dir"))?;
    // Test executables live in target/<profile>/deps.
    if dir.ends_with("deps") {
        dir.pop();
    }
    Ok(dir)
}

fn spawn(bin: &Path, args: &[String], stdout: Stdio) -> Result<Child> {
    Command::new(bin)
        .args(args)
        .stdin(Stdio::piped())
        .stdout(stdout)
        .stderr(Stdio::inherit())
        .kill_on_drop(true)
        .spawn()
        .with_context(|| {
            format!(
                "starting {} (build it with `cargo build --release --workspace`)",
                bin.display()
            )
        })
}

/// A child and the write end of its stdin: dropping the handle asks the child to stop.
/// (Tokio's `Child::wait` closes a stdin it still holds, so the handle lives here instead.)
struct Proc {
    child: Child,
    stdin: Option<tokio::process::ChildStdin>,
}

impl Proc {
    fn new(mut child: Child) -> Self {
        let stdin = child.stdin.take();
        Self { child, stdin }
    }
}

/// Closes the child's stdin (a clean stop) and waits; kills it after `grace`.
async fn stop(p: &mut Proc, grace: Duration) -> Option<i32> {
    drop(p.stdin.take());
    let child = &mut p.child;
    match tokio::time::timeout(grace, child.wait()).await {
        Ok(Ok(status)) => status.code(),
        _ => {
            let _ = child.kill().await;
            None
        }
    }
}

fn read_report(path: &Path) -> Value {
    std::fs::read_to_string(path)
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok())
        .unwrap_or(Value::Null)
}

/// Runs one SITL flight; `interrupt` resolves when the user asks to stop (Ctrl-C).
pub async fn launch(
    opts: &LaunchOptions,
    interrupt: impl std::future::Future<Output = ()>,
) -> Result<Summary> {
    let wall = Instant::now();
    std::fs::create_dir_all(&opts.work_dir)
        .with_context(|| format!("creating {}", opts.work_dir.display()))?;
    let sim_report = opts.work_dir.join("simulator-report.json");
    let ap_report = opts.work_dir.join("autopilot-report.json");
    let _ = std::fs::remove_file(&sim_report);
    let _ = std::fs::remove_file(&ap_report);

    let mut sim_args: Vec<String> = vec![
        "--vehicle".into(),
        opts.vehicle.clone(),
        "--speed".into(),
        opts.speed.clone(),
        "--seed".into(),
        opts.seed.to_string(),
        "--home".into(),
        opts.home.clone(),
        "--wind".into(),
        opts.wind.clone(),
        "--port".into(),
        "0".into(),
        "--report".into(),
        sim_report.display().to_string(),
        "--watch-stdin".into(),
    ];
    // Each fault to the process that makes it (the ground-station links' to the autopilot;
    // one that does not parse goes to the simulator, whose error names what is wrong).
    let (ap_faults, sim_faults): (Vec<&String>, Vec<&String>) = opts.faults.iter().partition(|f| {
        link::failure::Failure::parse_timed(f)
            .is_ok_and(|(k, _)| k.maker() == link::failure::Maker::Autopilot)
    });
    for f in sim_faults {
        sim_args.extend(["--fault".into(), f.clone()]);
    }
    if opts.scripted_arming {
        // Longer than the autopilot's hold, so the simulator waits for the held frame.
        sim_args.extend(["--autopilot-timeout".into(), "15".into()]);
    }
    if let Some(w) = &opts.world {
        sim_args.extend(["--world".into(), w.display().to_string()]);
        if opts.explore {
            sim_args.push("--range-sensor".into());
        }
    }
    if !opts.gps {
        sim_args.push("--no-gps".into());
    }
    // Always said, so that the simulator does what the summary reports.
    let camera = if opts.camera_on() { "on" } else { "off" };
    sim_args.extend(["--camera".into(), camera.into()]);
    // A crash (the ground or a world's block) ends every kind of run at once.
    sim_args.push("--exit-on-crash".into());
    sim_args.extend(opts.simulator_args.iter().cloned());
    if opts.is_flight() {
        // A flight with an end also ends at its simulated-time limit; serving ground stations
        // (no scenario, mission or world) runs until stopped.
        sim_args.extend(["--max-sim-time".into(), opts.timeout_s.to_string()]);
    }
    let mut sim = Proc::new(spawn(
        &opts.bin_dir.join("simulator"),
        &sim_args,
        Stdio::piped(),
    )?);

    // The simulator prints the address it bound as its first line on stdout.
    let stdout = sim.child.stdout.take().expect("piped");
    let mut lines = BufReader::new(stdout).lines();
    let first = tokio::time::timeout(Duration::from_secs(10), lines.next_line())
        .await
        .map_err(|_| anyhow!("the simulator did not report its port within 10 s"))?
        .context("reading the simulator's stdout")?;
    let Some(line) = first else {
        let code = stop(&mut sim, Duration::from_secs(1)).await;
        bail!("the simulator exited before it was ready (exit code {code:?}); see its error above");
    };
    let addr = line
        .strip_prefix("simulator: listening on udp://")
        .ok_or_else(|| anyhow!("unexpected first line from the simulator: {line:?}"))?
        .to_string();
    tokio::spawn(async move { while let Ok(Some(_)) = lines.next_line().await {} });

    let mut ap_args: Vec<String> = vec![
        "--vehicle".into(),
        opts.vehicle.clone(),
        "--sim".into(),
        addr.clone(),
        "--home".into(),
        opts.home.clone(),
        "--report".into(),
        ap_report.display().to_string(),
        "--watch-stdin".into(),
    ];
    if let Some(s) = &opts.scenario {
        ap_args.extend(["--scenario".into(), s.clone()]);
    }
    if opts.scripted_arming {
        // ... and ends the flight itself at the disarm, so the flight's last frame is the same.
        ap_args.extend([
            "--hold-for-arm".into(),
            "10".into(),
            "--exit-when-landed".into(),
        ]);
    }
    if let Some(w) = &opts.world {
        if opts.explore {
            // The bounds only: the blocks are for the range sensor to find.
            let e = missions::world::World::load(w)?.bounds.world_extents();
            let b: Vec<String> = e.iter().map(|v| v.to_string()).collect();
            ap_args.extend(["--explore-bounds".into(), b.join(",")]);
        } else {
            ap_args.extend(["--world".into(), w.display().to_string()]);
        }
    }
    if let Some(c) = &opts.controller {
        ap_args.extend(["--controller".into(), c.clone()]);
    }
    if let Some(s) = &opts.state_source {
        ap_args.extend(["--state-source".into(), s.clone()]);
    }
    match &opts.gcs {
        Some(links) if links.is_empty() => ap_args.push("--no-gcs".into()),
        Some(links) => {
            for g in links {
                ap_args.extend(["--gcs".into(), g.clone()]);
            }
        }
        None => {}
    }
    if let Some(d) = &opts.data_dir {
        ap_args.extend(["--data-dir".into(), d.display().to_string()]);
    }
    match &opts.log_dir {
        Some(dir) => {
            ap_args.extend(["--log-dir".into(), dir.display().to_string()]);
            // What only the simulator knows, for the log's metadata.
            let mut meta = vec![
                format!("seed={}", opts.seed),
                format!("wind={}", opts.wind),
                format!("speed={}", opts.speed),
            ];
            if !opts.faults.is_empty() {
                meta.push(format!("faults={}", opts.faults.join(" ")));
            }
            for m in meta {
                ap_args.extend(["--log-meta".into(), m]);
            }
        }
        None => ap_args.push("--no-log".into()),
    }
    if opts.system_id != 1 {
        ap_args.extend(["--sys-id".into(), opts.system_id.to_string()]);
    }
    for f in ap_faults {
        ap_args.extend(["--fault".into(), f.clone()]);
    }
    ap_args.extend(opts.autopilot_args.iter().cloned());
    let mut ap = match spawn(&opts.bin_dir.join("autopilot"), &ap_args, Stdio::inherit()) {
        Ok(c) => Proc::new(c),
        Err(e) => {
            stop(&mut sim, Duration::from_secs(2)).await;
            return Err(e);
        }
    };
    eprintln!("sitl: simulator link (lockstep) on udp://{addr}; autopilot started");
    match &opts.gcs {
        None => eprintln!(
            "sitl: ground stations: listen on udp port 14550 (QGroundControl, `mavproxy.py --master udpin:0.0.0.0:14550`, \
             pymavlink `udpin:0.0.0.0:14550`) or 14540 (MAVSDK `udpin://0.0.0.0:14540`)"
        ),
        Some(l) if l.is_empty() => eprintln!("sitl: no ground-station links (--no-gcs)"),
        Some(l) => eprintln!("sitl: ground-station links: {}", l.join(", ")),
    }

    enum Ended {
        Autopilot(Option<i32>),
        Simulator(Option<i32>),
        Interrupted,
    }
    let ended = tokio::select! {
        s = ap.child.wait() => Ended::Autopilot(s.ok().and_then(|s| s.code())),
        s = sim.child.wait() => Ended::Simulator(s.ok().and_then(|s| s.code())),
        _ = interrupt => Ended::Interrupted,
    };
    let grace = Duration::from_secs(5);
    let (ap_code, sim_code) = match ended {
        Ended::Autopilot(code) => (code, stop(&mut sim, grace).await),
        Ended::Simulator(code) => (stop(&mut ap, grace).await, code),
        Ended::Interrupted => {
            let a = stop(&mut ap, grace).await;
            (a, stop(&mut sim, grace).await)
        }
    };
    let interrupted = matches!(ended, Ended::Interrupted);
    let wall_time_s = wall.elapsed().as_secs_f64();
    Ok(summarize(
        opts,
        read_report(&sim_report),
        read_report(&ap_report),
        ap_code,
        sim_code,
        interrupted,
        wall_time_s,
    ))
}

fn summarize(
    opts: &LaunchOptions,
    sim: Value,
    ap: Value,
    ap_code: Option<i32>,
    sim_code: Option<i32>,
    interrupted: bool,
    wall_time_s: f64,
) -> Summary {
    // Loads the vehicle file: once here.
    let camera = opts.camera_on();
    let sim_outcome = sim.get("outcome").and_then(Value::as_str).unwrap_or("");
    let ap_outcome = ap.get("outcome").and_then(Value::as_str).unwrap_or("");
    let crashed = sim.get("crashed").and_then(Value::as_bool).unwrap_or(false);
    let collision = world_collision(&sim);
    // A flight the autopilot terminated (its failure detector) says so with the crash.
    let terminated = ap["failsafes"].as_array().and_then(|a| {
        a.iter()
            .find(|f| f["action"] == "terminate" && f["active"] == true)
            .map(|f| {
                format!(
                    "; the autopilot terminated the flight at t = {:.2} s: {}",
                    f["t_s"].as_f64().unwrap_or(f64::NAN),
                    f["text"].as_str().unwrap_or("")
                )
            })
    });
    let (outcome, message) = if crashed {
        (
            "crashed",
            match &collision {
                Value::Null => ground_crash(&sim) + terminated.as_deref().unwrap_or(""),
                c => format!(
                    "collision with {} at t = {:.2} s, at ({:.2}, {:.2}, {:.2}) m in the world's axes",
                    c["what"].as_str().unwrap_or("?"),
                    c["time_s"].as_f64().unwrap_or(f64::NAN),
                    c["pos"][0].as_f64().unwrap_or(f64::NAN),
                    c["pos"][1].as_f64().unwrap_or(f64::NAN),
                    c["pos"][2].as_f64().unwrap_or(f64::NAN),
                ),
            },
        )
    } else if sim_outcome == "timeout" {
        (
            "timeout",
            format!(
                "the flight did not end within {} s of simulated time",
                opts.timeout_s
            ),
        )
    } else if ap_outcome == "landed" {
        ("landed", "landed and disarmed".to_string())
    } else if interrupted {
        ("aborted", "interrupted".to_string())
    } else {
        let code =
            |c: Option<i32>| c.map_or("killed by a signal".to_string(), |c| format!("exit {c}"));
        (
            "aborted",
            format!(
                "a process ended unexpectedly (autopilot {}, simulator {})",
                code(ap_code),
                code(sim_code)
            ),
        )
    };
    let f = |v: &Value, k: &str| v.get(k).and_then(Value::as_f64);
    let pass_by_kind = |ap: &Value| {
        let stats = ap.get("estimator_stats")?.as_object()?;
        let by: std::collections::BTreeMap<String, f64> =
            ["gps_pos", "gps_vel", "baro", "mag", "drag"]
                .iter()
                .filter_map(|k| {
                    let c = stats.get(*k)?;
                    let accepted = c.get("accepted")?.as_f64()?;
                    let gated = accepted + c.get("rejected")?.as_f64()?;
                    (gated > 0.0).then(|| (k.to_string(), accepted / gated))
                })
                .collect();
        Some(by)
    };
    // A simulator killed mid-flight wrote no report: the autopilot's last frame is the time.
    let sim_time_s = f(&sim, "sim_time_s")
        .or_else(|| f(&ap, "sim_time_s"))
        .unwrap_or(0.0);
    let eskf = ap.get("estimator").and_then(Value::as_str) == Some("eskf");
    Summary {
        outcome: outcome.into(),
        scenario: opts.scenario.clone(),
        vehicle: opts.vehicle.clone(),
        controller: ap
            .get("controller")
            .and_then(Value::as_str)
            .map(str::to_string),
        estimator: ap
            .get("estimator")
            .and_then(Value::as_str)
            .map(str::to_string),
        seed: opts.seed,
        speed: opts.speed.clone(),
        wind: opts.wind.clone(),
        sim_time_s,
        wall_time_s,
        real_time_factor: sim_time_s / wall_time_s.max(1e-9),
        max_tracking_error_m: f(&ap, "max_tracking_error_m"),
        rms_tracking_error_m: f(&ap, "rms_tracking_error_m"),
        steps: ap.get("steps").cloned().unwrap_or(Value::Null),
        est_rms_horizontal_m: eskf.then(|| f(&ap, "est_rms_horizontal_m")).flatten(),
        est_rms_vertical_m: eskf.then(|| f(&ap, "est_rms_vertical_m")).flatten(),
        est_attitude_rms_deg: eskf.then(|| f(&ap, "est_attitude_rms_deg")).flatten(),
        gps_rms_horizontal_m: eskf.then(|| f(&ap, "gps_rms_horizontal_m")).flatten(),
        innovation_pass_fraction: f(&ap, "innovation_pass_fraction"),
        innovation_pass_by_kind: pass_by_kind(&ap),
        max_touchdown_speed_mps: f(&sim, "max_touchdown_speed_mps"),
        truth_hash: sim
            .get("truth_hash")
            .and_then(Value::as_str)
            .map(str::to_string),
        autopilot_timeouts: sim.get("autopilot_timeouts").and_then(Value::as_u64),
        mission: None,
        waypoints_reached: None,
        waypoints_total: None,
        mission_time_s: None,
        max_cross_track_m: None,
        rms_cross_track_m: None,
        log_path: ap
            .get("log_path")
            .and_then(Value::as_str)
            .map(str::to_string),
        log_paths: ap
            .get("log_paths")
            .and_then(Value::as_array)
            .map(|a| {
                a.iter()
                    .filter_map(|p| p.as_str().map(str::to_string))
                    .collect()
            })
            .unwrap_or_default(),
        message,
        world: opts.world.as_ref().map(|w| w.display().to_string()),
        collisions: sim.get("collisions").and_then(Value::as_u64),
        collision: match collision {
            Value::Object(mut c) => {
                c.remove("what");
                Value::Object(c)
            }
            v => v,
        },
        min_clearance_m: f(&sim, "min_clearance_m"),
        goal_error_m: f(&sim, "goal_error_m"),
        time_to_goal_s: f(&sim, "time_to_goal_s"),
        path_length_m: f(&sim, "path_length_m"),
        planning_ms: f(&ap, "planning_ms"),
        explore: opts.explore,
        replans: ap.get("replans").and_then(Value::as_u64),
        replans_collision: ap.get("replans_collision").and_then(Value::as_u64),
        replans_periodic: ap.get("replans_periodic").and_then(Value::as_u64),
        gps: if opts.gps { "on" } else { "off" }.into(),
        camera,
        est_final_error_m: eskf.then(|| f(&ap, "est_final_error_m")).flatten(),
        est_final_horizontal_m: eskf.then(|| f(&ap, "est_final_horizontal_m")).flatten(),
        est_drift_percent: eskf.then(|| f(&ap, "est_drift_percent")).flatten(),
        vision_frames: camera
            .then(|| ap["estimator_stats"]["vision"]["frames"].as_u64())
            .flatten(),
        vision_features_per_frame: camera
            .then(|| {
                let v = &ap["estimator_stats"]["vision"];
                let n = v["frames"].as_u64()?;
                Some(v["features_fused"].as_u64()? as f64 / n.max(1) as f64)
            })
            .flatten(),
        failsafes: ap["failsafes"]
            .as_array()
            .map(|a| {
                a.iter()
                    .filter(|f| f["active"] == true)
                    .map(|f| {
                        let mut f = f.clone();
                        if let Some(o) = f.as_object_mut() {
                            o.remove("active");
                        }
                        f
                    })
                    .collect()
            })
            .unwrap_or_default(),
        simulator_report: sim,
        autopilot_report: ap,
        system_id: opts.system_id,
        instances: None,
    }
}

/// The message for a crash on the ground: its time and speeds from the simulator's contacts.
fn ground_crash(sim: &Value) -> String {
    let contacts = sim["contacts"].as_array().map(Vec::as_slice).unwrap_or(&[]);
    match contacts.iter().find(|c| c["kind"] == "crash") {
        Some(c) => format!(
            "hit the ground at t = {:.2} s, {:.2} m/s down, {:.2} m/s horizontal, tilt {:.0} deg",
            c["time_s"].as_f64().unwrap_or(f64::NAN),
            c["vertical_speed_mps"].as_f64().unwrap_or(f64::NAN),
            c["horizontal_speed_mps"].as_f64().unwrap_or(f64::NAN),
            c["tilt_deg"].as_f64().unwrap_or(f64::NAN),
        ),
        None => "the vehicle crashed (see the simulator's contacts)".to_string(),
    }
}

/// The simulator report's world collision in the summary's shape (plus `what`, a phrase for
/// the message), or null.
fn world_collision(sim: &Value) -> Value {
    let c = &sim["collision"];
    if !c.is_object() {
        return Value::Null;
    }
    let what = match (&c["block"], c["bound"].as_str()) {
        (Value::Object(b), _) => format!(
            "blocks[{}] {}{}",
            b["index"],
            b["extents"],
            match &b["color"] {
                Value::Null => String::new(),
                col => format!(" (colour {col})"),
            }
        ),
        (_, Some(face)) => format!("the bounds' {face} wall"),
        _ => c["obstacle"].as_str().unwrap_or("?").to_string(),
    };
    serde_json::json!({
        "time_s": c["time_s"],
        "pos": c["pos_world_m"],
        "pos_ned_m": c["pos_ned_m"],
        "speed_mps": c["speed_mps"],
        "obstacle": c["obstacle"],
        "block": c["block"],
        "bound": c["bound"],
        "what": what,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn opts(world: Option<&str>) -> LaunchOptions {
        LaunchOptions {
            scripted_arming: true,
            world: world.map(PathBuf::from),
            ..LaunchOptions::headless("crazyflie", PathBuf::from("w"), PathBuf::from("b"))
        }
    }

    #[test]
    fn the_camera_is_on_as_the_vehicle_file_says_unless_told_or_exploring() {
        let with = |vehicle: &str, camera, explore, gps| LaunchOptions {
            camera,
            explore,
            gps,
            ..LaunchOptions::headless(vehicle, PathBuf::from("w"), PathBuf::from("b"))
        };
        // The stock crazyflie carries its camera; the x500 and qball-x4 do not.
        assert!(vehicle_carries_camera("crazyflie"));
        assert!(!vehicle_carries_camera("x500") && !vehicle_carries_camera("qball-x4"));
        assert!(!vehicle_carries_camera("no-such-vehicle.toml"));
        assert!(with("crazyflie", None, false, true).camera_on());
        assert!(!with("x500", None, false, true).camera_on());
        // Told: either way, for any vehicle.
        assert!(!with("crazyflie", Some(false), false, true).camera_on());
        assert!(with("x500", Some(true), false, true).camera_on());
        // Exploring: no landmark map, so a carried camera stays off unless asked for.
        assert!(!with("crazyflie", None, true, true).camera_on());
        assert!(with("crazyflie", Some(true), true, true).camera_on());
        // GPS-denied: always on.
        assert!(with("x500", Some(false), false, false).camera_on());
    }

    #[test]
    fn a_world_collision_is_a_crash_that_names_the_block() {
        let sim = serde_json::json!({
            "outcome": "crashed", "crashed": true, "sim_time_s": 11.5, "truth_hash": "ab",
            "world": "maze.json", "collisions": 1, "min_clearance_m": 0.0,
            "goal_error_m": null, "time_to_goal_s": null, "path_length_m": null,
            "collision": {
                "time_s": 11.5, "pos_ned_m": [5.14, 1.9, -1.58], "pos_world_m": [1.9, 5.14, 1.58],
                "speed_mps": 2.08, "obstacle": "blocks[3]",
                "block": {"index": 3, "extents": [2.0, 2.1, 3.0, 8.0, 0.0, 3.0], "color": null},
                "bound": null
            }
        });
        let s = summarize(
            &opts(Some("maze.json")),
            sim,
            serde_json::json!({"outcome": "stopped", "planning_ms": 1.5}),
            Some(0),
            Some(2),
            false,
            1.0,
        );
        assert_eq!((s.outcome.as_str(), s.exit_code()), ("crashed", 2));
        assert_eq!(
            s.message,
            "collision with blocks[3] [2.0,2.1,3.0,8.0,0.0,3.0] at t = 11.50 s, at (1.90, 5.14, 1.58) m in the world's axes"
        );
        assert_eq!(s.collision["block"]["index"], 3);
        assert_eq!(s.collision["pos"], serde_json::json!([1.9, 5.14, 1.58]));
        assert!(s.collision.get("what").is_none());
        assert_eq!((s.collisions, s.min_clearance_m), (Some(1), Some(0.0)));
        assert_eq!(s.world.as_deref(), Some("maze.json"));
        assert_eq!(s.planning_ms, Some(1.5));
        // Without a world the keys are there, null.
        let s = summarize(
            &opts(None),
            serde_json::json!({"outcome": "stopped", "crashed": false}),
            serde_json::json!({"outcome": "landed"}),
            Some(0),
            Some(0),
            false,
            1.0,
        );
        let v = serde_json::to_value(&s).unwrap();
        for k in [
            "world",
            "collisions",
            "collision",
            "min_clearance_m",
            "goal_error_m",
            "time_to_goal_s",
            "path_length_m",
            "planning_ms",
        ] {
            assert!(v.get(k).is_some_and(Value::is_null), "{k}: {v}");
        }
        // A crash on the ground says when and how hard.
        let s = summarize(
            &opts(None),
            serde_json::json!({"outcome": "crashed", "crashed": true, "contacts": [
                {"time_s": 3.0, "kind": "touchdown", "vertical_speed_mps": 0.3,
                 "horizontal_speed_mps": 0.0, "tilt_deg": 1.0},
                {"time_s": 36.08, "kind": "crash", "vertical_speed_mps": 8.88,
                 "horizontal_speed_mps": 1.5, "tilt_deg": 12.0}]}),
            serde_json::json!({"outcome": "stopped"}),
            None,
            Some(2),
            false,
            1.0,
        );
        assert_eq!(
            s.message,
            "hit the ground at t = 36.08 s, 8.88 m/s down, 1.50 m/s horizontal, tilt 12 deg"
        );
        let rejected = Summary {
            outcome: "mission_rejected".into(),
            ..s
        };
        assert_eq!(rejected.exit_code(), 5);
    }
}
