//! `simulator`: the physics process of the SITL pair.

use std::net::{IpAddr, SocketAddr};
use std::path::PathBuf;
use std::time::Duration;

use anyhow::{bail, Context, Result};
use clap::Parser;
use link::airframe::VehicleDoc;
use link::geo::Geodetic;
use simulator::node::{self, NodeOptions, Outcome, Speed};
use simulator::{SimConfig, Simulation, Wind};

/// Quadrotor physics simulator speaking PX4's HIL MAVLink messages over UDP in lockstep.
///
/// Sends HIL_SENSOR / HIL_GPS / HIL_STATE_QUATERNION for time t, waits for the autopilot's
/// HIL_ACTUATOR_CONTROLS answering t, integrates to t + 4 ms (RK4 at 1 kHz), repeats.
/// Start it before or after the autopilot; each waits for the other.
#[derive(Debug, Parser)]
#[command(
    version,
    after_help = "Examples:\n  simulator --vehicle qball-x4 --speed max\n  simulator --wind 5:270:1 --home 47.397742,8.545594,488\n  simulator --vehicle ./my-quad.toml --port 0 --report sim.json"
)]
struct Args {
    /// Stock vehicle (x500, qball-x4, crazyflie) or a vehicle file (.toml or .json).
    #[arg(long, default_value = link::airframe::DEFAULT_VEHICLE)]
    vehicle: String,
    /// Simulated time per wall-clock time: 1 (real time), N (N times faster) or `max`.
    #[arg(long, default_value = "1", value_parser = Speed::parse)]
    speed: Speed,
    /// Seed of all sensor noise and gusts; same seed and inputs give the same flight bit for bit.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Wind SPEED[:FROM_DEG[:GUST_SIGMA]] in m/s and degrees (meteorological: the direction it
    /// blows from), e.g. 5:270:1 = 5 m/s from the west with 1 m/s gusts.
    #[arg(long, default_value = "0", value_parser = Wind::parse)]
    wind: Wind,
    /// UDP port of the simulator link (0 = any free port; the chosen one is printed).
    #[arg(long, default_value_t = link::DEFAULT_SIM_PORT)]
    port: u16,
    /// Address to bind.
    #[arg(long, default_value = "127.0.0.1")]
    bind: IpAddr,
    /// Geodetic home LAT,LON,ALT (degrees, degrees, metres AMSL): where the vehicle starts.
    #[arg(long, default_value = "47.397742,8.545594,488", value_parser = Geodetic::parse, allow_hyphen_values = true)]
    home: Geodetic,
    /// Seconds (wall clock) without an answer before running on with motors off.
    #[arg(long, default_value_t = 1.0)]
    autopilot_timeout: f64,
    /// Stop after this many seconds of simulated time (outcome "timeout", exit code 3).
    #[arg(long)]
    max_sim_time: Option<f64>,
    /// Exit (code 2) when the vehicle crashes.
    #[arg(long)]
    exit_on_crash: bool,
    /// Write a JSON report (outcome, times, contacts, truth hash) here at exit.
    #[arg(long)]
    report: Option<PathBuf>,
    /// Physics (RK4) rate in Hz.
    #[arg(long, default_value_t = 1000)]
    physics_rate: u32,
    /// Lockstep frame (IMU) rate in Hz; must divide the physics rate.
    #[arg(long, default_value_t = 250)]
    frame_rate: u32,
    /// Busy-poll window in microseconds before a blocking receive (speed vs. idle CPU).
    #[arg(long, default_value_t = 300)]
    spin_us: u64,
    /// Send each MAVLink message in a datagram of its own, as jMAVSim does, instead of one
    /// datagram per frame: `sensor-last` (the default: HIL_GPS and HIL_STATE_QUATERNION before
    /// the frame's HIL_SENSOR, the same flight as one datagram) or `sensor-first` (after it:
    /// a fix then reaches the autopilot with the next frame). For testing an autopilot against
    /// a simulator that splits.
    #[arg(long, num_args = 0..=1, default_missing_value = "sensor-last", value_parser = ["sensor-last", "sensor-first"])]
    split_datagrams: Option<String>,
    /// Send HIL_STATE_QUATERNION (the truth) only once the autopilot asks for it with a
    /// SET_MESSAGE_INTERVAL for message 115, as jMAVSim does.
    #[arg(long)]
    truth_on_request: bool,
    /// Inject a fault KIND@SECONDS (repeatable): motor1-off..motor4-off (motorN-ok), and
    /// UNIT-TYPE with UNIT gps, mag, baro (off, stuck, garbage, wrong, ok), gyro, accel (stuck,
    /// garbage, wrong, ok), battery (off, ok); gps-on is gps-ok. PX4's FAILURE_TYPEs: stuck
    /// repeats the last output, garbage is uniform noise over the sensor's range, wrong is an
    /// offset (gyro 0.1 rad/s, accel 1 m/s^2 per axis, baro +20 m, GPS 30 m north, mag turned
    /// 90 deg); simlink-intermittent loses 1 in 20 of the lockstep datagrams each way (the
    /// resend recovers them: the same flight, slower), simlink-ok ends it.
    #[arg(long, value_parser = simulator::fault::Fault::parse)]
    fault: Vec<simulator::fault::Fault>,
    /// Obstacle world (seed 2's course format, e.g. ../shared/worlds/maze.json) placed at home
    /// (world x = east, y = north, z = up): the vehicle starts on the ground below its `start`
    /// (the floor or a block's top: ground for a vehicle over it); touching a block's side or
    /// a wall is a collision: a crash (exit code 2 with
    /// --exit-on-crash). The report gains `collisions`, `collision`, `min_clearance_m`,
    /// `goal_error_m`, `time_to_goal_s`, `path_length_m`.
    #[arg(long, value_name = "FILE")]
    world: Option<PathBuf>,
    /// Scan with the vehicle's range sensor (`[simulator.range_sensor]`: a 3-D lidar, by
    /// default 100 x 31 rays over 360 x +-45 deg, 5 m, 10 Hz) against the world's blocks, walls
    /// and floor (the ground alone without a world), and send each scan to the autopilot as
    /// RANGE_SCAN rows (our `sitl` dialect, id 53000). `sitl --explore` turns it on.
    #[arg(long)]
    range_sensor: bool,
    /// Take frames with the vehicle's stereo camera (the vehicle file's `[camera]`: intrinsics
    /// and mounting; `[simulator.camera]`: by default 20 Hz, 1 px noise, at most 150 features,
    /// 30 ms latency) of the world's landmarks (points on its blocks, walls, floor and
    /// ceiling; a ground grid without a world) seen in both images and not hidden by a block,
    /// and send each frame to the autopilot as STEREO_FEATURES parts (our `sitl` dialect, id
    /// 53001): per feature its landmark's id and its pixels in the left and right images.
    /// Without the flag: on if the vehicle carries it (`[simulator.camera] enabled`, as the
    /// stock crazyflie does); `--camera off` leaves a carried camera off.
    #[arg(long, num_args = 0..=1, default_missing_value = "on", value_parser = ["on", "off"])]
    camera: Option<String>,
    /// GPS-denied flight: send no HIL_GPS at all (fixes are still drawn, so every other noise
    /// stream is as with GPS; a `gps-on` fault does not bring them back).
    #[arg(long)]
    no_gps: bool,
    /// Stamp each HIL_GPS with the time it is sent, not the time it was measured (the fix is
    /// then as old as the vehicle file's gps_latency_s, 50 ms by default, at its stamp), as
    /// jMAVSim does; an autopilot needs PX4's EKF2_GPS_DELAY for it.
    #[arg(long)]
    gps_stamped_at_send: bool,
    /// The battery's charge at the start, 0..1 (the vehicle file's `[simulator.battery]
    /// initial_charge`, 1 by default): e.g. 0.2 to see the low-battery failsafes soon.
    #[arg(long, value_name = "FRACTION")]
    battery_charge: Option<f64>,
    /// Stop when standard input closes (used by the `sitl` launcher).
    #[arg(long, hide = true)]
    watch_stdin: bool,
}

fn main() {
    link::shutdown::or_exit("simulator", real_main());
}

fn real_main() -> Result<()> {
    let args = Args::parse();
    if !(args.autopilot_timeout.is_finite() && args.autopilot_timeout > 0.0) {
        bail!("--autopilot-timeout must be a positive number of seconds");
    }
    if let Some(t) = args.max_sim_time {
        if !(t.is_finite() && t > 0.0) {
            bail!("--max-sim-time must be a positive number of seconds");
        }
    }
    if let Some(c) = args.battery_charge {
        if !(c.is_finite() && (0.0..=1.0).contains(&c)) {
            bail!("--battery-charge must be a fraction in [0, 1], got {c}");
        }
    }
    let doc = VehicleDoc::load(&args.vehicle)?;
    let world = match &args.world {
        Some(p) => {
            let w = missions::world::World::load(p)?;
            for k in &w.ignored_keys {
                eprintln!("simulator: warning: {}: unknown key {k} ignored", w.name);
            }
            Some(w)
        }
        None => None,
    };
    let carried = doc
        .section::<simulator::params::SimSection>("simulator")?
        .camera
        .enabled;
    let camera = args.camera.as_deref().map_or(carried, |c| c == "on");
    let config = SimConfig {
        seed: args.seed,
        home: args.home,
        wind: args.wind,
        physics_rate_hz: args.physics_rate,
        frame_rate_hz: args.frame_rate,
        world,
        range_sensor: args.range_sensor,
        camera,
        no_gps: args.no_gps,
        gps_stamped_at_send: args.gps_stamped_at_send,
        battery_charge: args.battery_charge,
        ..SimConfig::default()
    };
    let mut sim = Simulation::from_vehicle(&doc, config)?;
    if let Some(w) = sim.world() {
        let s = missions::world::ned_to_world(w.spawn_ned_m());
        eprintln!(
            "simulator: world {}: {} blocks, body radius {} m, starting on the floor at ({:.2}, {:.2}, {:.2}) m",
            w.checker().world().name,
            w.checker().world().blocks.len(),
            w.checker().body_radius_m(),
            s.x,
            s.y,
            s.z
        );
    }
    sim.schedule_faults(&args.fault);
    let stop = link::shutdown::install(args.watch_stdin).context("installing signal handlers")?;
    let opts = NodeOptions {
        bind: SocketAddr::new(args.bind, args.port),
        speed: args.speed,
        autopilot_timeout: Duration::from_secs_f64(args.autopilot_timeout),
        max_sim_time_s: args.max_sim_time,
        exit_on_crash: args.exit_on_crash,
        report: args.report,
        spin: Duration::from_micros(args.spin_us),
        vehicle: doc.name.clone(),
        seed: args.seed,
        split_datagrams: match args.split_datagrams.as_deref() {
            None => None,
            Some("sensor-first") => Some(node::SensorAt::First),
            Some(_) => Some(node::SensorAt::Last),
        },
        truth_on_request: args.truth_on_request,
    };
    let report = node::run(sim, &opts, stop)
        .with_context(|| format!("simulator link on udp://{}", opts.bind))?;
    eprintln!(
        "simulator: done: {:.1} s simulated in {:.1} s wall ({:.0}x), {} frames, truth hash {}",
        report.sim_time_s,
        report.wall_time_s,
        report.sim_time_s / report.wall_time_s.max(1e-9),
        report.frames,
        report.truth_hash
    );
    if let Some(c) = report.camera {
        eprintln!(
            "simulator: camera: {} frames sent ({} taken), {} features ({:.1} per frame)",
            c.frames,
            c.captured,
            c.features,
            c.features as f64 / c.frames.max(1) as f64
        );
    }
    std::process::exit(match report.outcome {
        Outcome::Stopped => 0,
        Outcome::Crashed => 2,
        Outcome::Timeout => 3,
    });
}
