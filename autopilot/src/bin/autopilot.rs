//! `autopilot`: the flight-stack process of the SITL pair.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::Duration;

use anyhow::{bail, Context, Result};
use autopilot::control::ControllerKind;
use autopilot::core::Autopilot;
use autopilot::node::{self, NodeOptions, TruthAltitude};
use autopilot::simlink::SimLinkSpec;
use clap::Parser;
use link::airframe::VehicleDoc;
use link::geo::Geodetic;
use missions::scenario::Scenario;

/// Quadrotor flight stack: cascaded PID or SE(3) control, mixing, bring-up scenarios.
///
/// Without a command it flies: it talks to the simulator over UDP in lockstep (PX4's HIL
/// messages: it answers each HIL_SENSOR frame with HIL_ACTUATOR_CONTROLS; start it before or
/// after the simulator) and records every flight to an MCAP log (see --log-dir). `autopilot
/// review FLIGHT.mcap` reads such a log back.
/// The lockstep's frame period (the simulator's IMU rate, 250 Hz), s.
const FRAME_PERIOD_S: f64 = 0.004;

#[derive(Debug, Parser)]
#[command(
    version,
    args_conflicts_with_subcommands = true,
    after_help = "Examples:\n  autopilot --scenario hover\n  autopilot --vehicle crazyflie --controller se3 --scenario step-xy --report ap.json\n  autopilot review flight.mcap --plots plots/ --html review.html\n\nFlight logs: one MCAP file per flight (arming to disarming, with the ground time before\nit and up to 5 s after), named flight-<UTC time>-p<pid>-<n>.mcap, in --log-dir (default\n$XDG_STATE_HOME/autopilot/logs, else ~/.local/state/autopilot/logs). Foxglove and\nPlotJuggler open them as they are."
)]
struct Args {
    #[command(subcommand)]
    command: Option<Command>,
    /// Stock vehicle (x500, qball-x4, crazyflie) or a vehicle file; must match the simulator's.
    #[arg(long, default_value = link::airframe::DEFAULT_VEHICLE)]
    vehicle: String,
    /// The simulator link: HOST:PORT (or udp:HOST:PORT) sends to a UDP simulator there (ours,
    /// jMAVSim -udp PORT); tcp:HOST:PORT connects to a TCP simulator listening there, as PX4
    /// does to 4560 (jMAVSim -tcp, Gazebo Classic's PX4 plugin); tcpin:HOST:PORT listens
    /// there for a simulator that connects.
    #[arg(long, default_value = "127.0.0.1:4560", value_parser = SimLinkSpec::parse)]
    sim: SimLinkSpec,
    /// Local UDP address to bind (port 0 = any). Give a fixed port to restart the autopilot
    /// against a simulator that answers only its first peer (jMAVSim -udp).
    #[arg(long, default_value = "127.0.0.1:0")]
    bind: SocketAddr,
    /// How the simulator's HIL_STATE_QUATERNION `alt` reads: amsl (mm above sea level, PX4's
    /// reading; our simulator, Gazebo) or local-down (mm of NED z from the simulator's origin
    /// at home, as jMAVSim writes it). The truth scores and logs only; flights never read it.
    #[arg(long, default_value = "amsl", value_parser = TruthAltitude::parse)]
    truth_alt: TruthAltitude,
    /// Set a parameter at start, NAME=VALUE (repeatable; over the vehicle file's and the data
    /// directory's values, not saved), as a PX4 startup script's `param set`: e.g.
    /// EKF2_GPS_DELAY=200 EKF2_MAG_DECL=2.7 for jMAVSim. `autopilot params` lists them.
    #[arg(long = "param", value_name = "NAME=VALUE", value_parser = parse_key_value)]
    params: Vec<(String, String)>,
    /// Bring-up scenario to fly on its own: hover, step-z, step-xy, box. Without one the
    /// vehicle waits on the ground, disarmed.
    #[arg(long)]
    scenario: Option<String>,
    /// Position controller: cascade (seed 1's PID loops) or se3 (seed 2's geometric controller).
    /// Default: the vehicle file's `autopilot.control.controller` (cascade).
    #[arg(long)]
    controller: Option<ControllerKind>,
    /// State the controllers fly on: eskf (the error-state EKF on the simulated sensors, the
    /// default) or truth (debug: the simulator's ground truth; the report says so).
    #[arg(long)]
    state_source: Option<autopilot::params::StateSourceKind>,
    /// Geodetic home LAT,LON,ALT, the local origin (default: the first position received).
    #[arg(long, value_parser = Geodetic::parse, allow_hyphen_values = true)]
    home: Option<Geodetic>,
    /// Obstacle world to plan every leg around (seed 2's course map format, e.g.
    /// ../shared/worlds/maze.json): its origin at --home, x east, y north, z up. The uploaded
    /// fence's exclusion zones are planned around with or without one.
    #[arg(long, value_name = "FILE")]
    world: Option<PathBuf>,
    /// Explore a world known only by its bounds XMIN,XMAX,YMIN,YMAX,ZMIN,ZMAX (m, the world
    /// file's axes: x east, y north, z up, origin at --home): every mission waypoint is flown
    /// with online replanning on the map the range sensor's scans build (RANGE_SCAN from a
    /// simulator run with --range-sensor; PLN_EXP_* parameters). `sitl --explore` passes it.
    #[arg(long, value_name = "BOUNDS", value_parser = parse_bounds, conflicts_with = "world")]
    explore_bounds: Option<missions::world::Aabb>,
    /// Write a JSON report (outcome, tracking score) here at exit.
    #[arg(long)]
    report: Option<PathBuf>,
    /// Wall-clock seconds without simulator frames before reporting it silent.
    #[arg(long, default_value_t = 1.0)]
    sim_timeout: f64,
    /// Busy-poll window in microseconds before a blocking receive.
    #[arg(long, default_value_t = 300)]
    spin_us: u64,
    /// MAVLink system id on the ground-station links (1..=250; PX4's MAV_SYS_ID; `sitl
    /// --instances N` gives instance i the id 1 + i).
    #[arg(long, default_value_t = autopilot::gcs::SYSTEM_ID, value_parser = clap::value_parser!(u8).range(1..=250))]
    sys_id: u8,
    /// Ground-station link: udpout:HOST:PORT, udpin:HOST:PORT or tcpin:HOST:PORT (repeatable;
    /// replaces the PX4 SITL defaults udpout:127.0.0.1:14550 for QGC/MAVProxy/pymavlink and
    /// udpout:127.0.0.1:14540 for MAVSDK).
    #[arg(long, value_parser = autopilot::gcs::parse_link)]
    gcs: Vec<autopilot::gcs::LinkSpec>,
    /// Open no ground-station links.
    #[arg(long)]
    no_gcs: bool,
    /// Take frames only from these MAVLink system ids (repeatable; e.g. 255, QGC's and
    /// MAVProxy's); every other sender is ignored, HEARTBEATs too. Default: every system, as
    /// PX4 (with MAV_SIGN_CFG, only holders of the key).
    #[arg(long = "gcs-allow", value_name = "SYSID", value_parser = clap::value_parser!(u8).range(1..=255))]
    gcs_allow: Vec<u8>,
    /// A failure the autopilot makes, KIND@SECONDS of simulated time (repeatable): the
    /// ground-station links' own, mavlink-off (silent both ways), mavlink-intermittent (a
    /// quarter of the datagrams lost each way), mavlink-ok. The simulator makes the others
    /// (its --fault; `sitl --fault` gives each to its maker).
    #[arg(long, value_name = "KIND@SECONDS", value_parser = parse_own_fault)]
    fault: Vec<(link::failure::Failure, f64)>,
    /// Directory where the uploaded plan and changed parameters persist across restarts
    /// (default: $XDG_STATE_HOME or ~/.local/state, under sitl-autopilot/VEHICLE).
    #[arg(long)]
    data_dir: Option<PathBuf>,
    /// Directory of the flight logs (default: $XDG_STATE_HOME/autopilot/logs, else
    /// ~/.local/state/autopilot/logs).
    #[arg(long, value_name = "DIR")]
    log_dir: Option<PathBuf>,
    /// Record no flight log.
    #[arg(long, conflicts_with = "log_dir")]
    no_log: bool,
    /// Extra KEY=VALUE for the flight log's metadata (repeatable; the `sitl` launcher passes
    /// the simulator's seed, wind and faults).
    #[arg(long, hide = true, value_parser = parse_key_value)]
    log_meta: Vec<(String, String)>,
    /// Once the vehicle is ready to arm, hold simulated time (at most this many wall-clock
    /// seconds) until a ground station has armed it and chosen a mode other than Hold, so a
    /// scripted flight starts at the same simulated instant every run (bit-for-bit repeatable).
    /// The simulator's --autopilot-timeout must be longer. `sitl --mission` uses it.
    #[arg(long, value_name = "SECONDS")]
    hold_for_arm: Option<f64>,
    /// Exit once the vehicle has flown, landed and disarmed (always so with --scenario).
    #[arg(long)]
    exit_when_landed: bool,
    /// Write the flight log on a thread of its own instead of in the flight loop (pays off
    /// where a core is free; see `sitl-bench --log-compare`).
    #[arg(long, hide = true)]
    log_thread: bool,
    /// zstd level of the flight log (benchmarks: `sitl-bench --log-compare`).
    #[arg(long, hide = true, allow_hyphen_values = true)]
    log_zstd_level: Option<i32>,
    /// Bytes of the flight log compressed per frame at most (benchmarks).
    #[arg(long, hide = true)]
    log_slice_bytes: Option<usize>,
    /// Stop when standard input closes (used by the `sitl` launcher).
    #[arg(long, hide = true)]
    watch_stdin: bool,
}

#[derive(Debug, clap::Subcommand)]
enum Command {
    /// Review a flight log: summary, errors vs truth, events, anomalies; PNG plots, HTML, JSON.
    Review(autopilot::log::command::ReviewArgs),
    /// List the parameters a ground station can read and set (PARAM_SET, QGC's parameter
    /// editor, MAVSDK's param plugin): name, the vehicle's value, range, what it does.
    Params(ParamsArgs),
}

#[derive(Debug, clap::Args)]
struct ParamsArgs {
    /// Stock vehicle (x500, qball-x4, crazyflie) or a vehicle file whose values to show.
    #[arg(long, default_value = link::airframe::DEFAULT_VEHICLE)]
    vehicle: String,
    /// A Markdown table (docs/PARAMETERS.md is this for the stock vehicle).
    #[arg(long)]
    markdown: bool,
}

fn list_params(p: &ParamsArgs) -> Result<()> {
    let doc = VehicleDoc::load(&p.vehicle)?;
    let ap = Autopilot::new(&doc, None, None, None, None)?;
    print!("{}", ap.param_store().table(p.markdown));
    Ok(())
}

fn parse_key_value(s: &str) -> Result<(String, String), String> {
    s.split_once('=')
        .map(|(k, v)| (k.to_string(), v.to_string()))
        .ok_or_else(|| format!("expected KEY=VALUE, got {s:?}"))
}

fn main() {
    link::shutdown::or_exit("autopilot", real_main());
}

fn real_main() -> Result<()> {
    let args = Args::parse();
    if let Some(Command::Review(r)) = &args.command {
        autopilot::log::command::run(r)?;
        return Ok(());
    }
    if let Some(Command::Params(p)) = &args.command {
        return list_params(p);
    }
    if !(args.sim_timeout.is_finite() && args.sim_timeout > 0.0) {
        bail!("--sim-timeout must be a positive number of seconds");
    }
    let doc = VehicleDoc::load(&args.vehicle)?;
    let scenario = match &args.scenario {
        Some(name) => Some(Scenario::builtin(name).map_err(anyhow::Error::msg)?),
        None => None,
    };
    let mut ap = Autopilot::new(
        &doc,
        args.controller,
        args.state_source,
        args.home,
        scenario,
    )?;
    // A lag-compensation gain the rotors cannot take at the lockstep's 4 ms frames is bounded
    // by the mixer (Mixer::max_lead_gain); say so once, here.
    if let Some(g) = ap.param_store().get("MC_ACT_LEAD") {
        let bound = autopilot::control::mixer::Mixer::new(&doc.airframe, 0.0, g)
            .max_lead_gain(FRAME_PERIOD_S);
        if g > bound {
            eprintln!(
                "autopilot: warning: MC_ACT_LEAD {g} is more than {}'s rotors settle with at {:.0} ms frames (their time constant makes {bound:.2} the most); using {bound:.2}",
                doc.name,
                FRAME_PERIOD_S * 1e3
            );
        }
    }
    if let Some(path) = &args.world {
        let world = missions::world::World::load(path)?;
        for k in &world.ignored_keys {
            eprintln!("autopilot: {}: unknown key {k} ignored", world.name);
        }
        if args.home.is_none() {
            eprintln!(
                "autopilot: {}: placed at the first position received (give --home, as `sitl` \
                 does, to place it where the simulator does)",
                world.name
            );
        }
        eprintln!(
            "autopilot: planning around {} ({} blocks)",
            world.name,
            world.blocks.len()
        );
        ap.set_world(world);
    }
    if let Some(b) = args.explore_bounds {
        ap.set_explore(b)
            .map_err(|e| anyhow::anyhow!("--explore-bounds: {e}"))?;
        let s = b.size_m();
        eprintln!(
            "autopilot: exploring a {:.1} x {:.1} x {:.1} m world known by its bounds only; waypoints flown with online replanning",
            s.y, s.x, s.z
        );
    }
    let mut params = Vec::new();
    for (name, value) in &args.params {
        let v: f32 = value
            .trim()
            .parse()
            .ok()
            .filter(|v: &f32| v.is_finite())
            .with_context(|| format!("--param {name}={value}: the value is not a number"))?;
        ap.set_param(name, v)
            .map_err(|e| anyhow::anyhow!("--param {name}={value}: {e}"))?;
        params.push((name.clone(), v));
    }
    let stop = link::shutdown::install(args.watch_stdin).context("installing signal handlers")?;
    let opts = NodeOptions {
        sim: args.sim,
        bind: args.bind,
        truth_alt: args.truth_alt,
        params,
        gcs_allow: args.gcs_allow.clone(),
        sim_timeout: Duration::from_secs_f64(args.sim_timeout),
        exit_when_landed: args.scenario.is_some() || args.exit_when_landed,
        hold_for_arm: match args.hold_for_arm {
            Some(s) if !(s.is_finite() && s > 0.0) => {
                bail!("--hold-for-arm must be a positive number of seconds, not {s}")
            }
            s => s.map(Duration::from_secs_f64),
        },
        report: args.report,
        spin: Duration::from_micros(args.spin_us),
        system_id: args.sys_id,
        faults: args.fault.clone(),
        vehicle: doc.name.clone(),
        gcs: if args.no_gcs {
            vec![]
        } else if args.gcs.is_empty() {
            autopilot::gcs::DEFAULT_GCS_LINKS
                .iter()
                .map(|a| autopilot::gcs::parse_link(a).expect("valid default"))
                .collect()
        } else {
            args.gcs.clone()
        },
        data_dir: Some(
            args.data_dir
                .clone()
                .unwrap_or_else(|| autopilot::datadir::default_dir(&doc.name)),
        ),
        log: (!args.no_log).then(|| {
            let dir = args
                .log_dir
                .clone()
                .unwrap_or_else(autopilot::log::default_log_dir);
            let mut c = autopilot::log::FlightLogConfig::new(dir, &doc.name);
            c.extra_metadata = args.log_meta.iter().cloned().collect();
            c.background = args.log_thread;
            if let Some(l) = args.log_zstd_level {
                c.recorder.compression_level = l;
            }
            if let Some(b) = args.log_slice_bytes {
                c.recorder.compress_slice_bytes = b;
            }
            c
        }),
    };
    match &opts.log {
        Some(c) => eprintln!("autopilot: flight logs in {}", c.dir.display()),
        None => eprintln!("autopilot: no flight log (--no-log)"),
    }
    let report =
        node::run(&mut ap, &opts, stop).with_context(|| format!("simulator link {}", opts.sim))?;
    eprintln!(
        "autopilot: done ({}): {:.1} s simulated, tracking error max {:.3} m, rms {:.3} m",
        report.outcome,
        report.sim_time_s,
        report.score.max_tracking_error_m,
        report.score.rms_tracking_error_m
    );
    Ok(())
}

/// `XMIN,XMAX,YMIN,YMAX,ZMIN,ZMAX` in the world file's axes (x east, y north, z up).
fn parse_bounds(s: &str) -> Result<missions::world::Aabb, String> {
    let v: Vec<f64> = s
        .split(',')
        .map(|p| {
            p.trim()
                .parse::<f64>()
                .map_err(|_| format!("{p:?} is not a number"))
        })
        .collect::<Result<_, _>>()?;
    let e: [f64; 6] = v
        .try_into()
        .map_err(|_| format!("expected XMIN,XMAX,YMIN,YMAX,ZMIN,ZMAX (6 numbers), got {s:?}"))?;
    if e.iter().any(|x| !x.is_finite()) || e[0] >= e[1] || e[2] >= e[3] || e[4] >= e[5] {
        return Err(format!(
            "bounds must be finite with each minimum below its maximum, got {s:?}"
        ));
    }
    Ok(missions::world::Aabb::from_world_extents(e))
}

/// `--fault`: only what the autopilot makes.
fn parse_own_fault(s: &str) -> Result<(link::failure::Failure, f64), String> {
    let (f, t) = link::failure::Failure::parse_timed(s)?;
    if f.maker() != link::failure::Maker::Autopilot {
        return Err(format!(
            "{f} is made by the simulator: give it to the simulator's --fault (sitl's --fault \
             gives each fault to its maker); the autopilot makes mavlink-off, \
             mavlink-intermittent and mavlink-ok"
        ));
    }
    Ok((f, t))
}
