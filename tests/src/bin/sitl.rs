//! `sitl`: runs the simulator and the autopilot as two processes and reports the flight.

use std::path::PathBuf;

use anyhow::{bail, Result};
use clap::Parser;
use tests::campaign::spec::{OneOrMany, Random, Seeds, Spec};
use tests::{launch, sibling_binary_dir, LaunchOptions, Summary};

/// Software-in-the-loop quadrotor: starts `simulator` and `autopilot` as separate processes
/// talking MAVLink (PX4's HIL messages) over UDP in lockstep, flies, and summarises the flight.
///
/// Exit code: 0 landed, 2 crashed (a collision with a world included), 3 timeout, 4 aborted,
/// 5 mission rejected by the vehicle, 1 error.
#[derive(Debug, Parser)]
#[command(
    version,
    args_conflicts_with_subcommands = true,
    after_help = "Examples:\n  sitl --mission missions/examples/default.plan\n  sitl --scenario hover\n  sitl --scenario box --log-dir logs/    (prints the log's path for `autopilot review`)\n  sitl --scenario box --vehicle qball-x4 --controller se3 --summary-json out/box.json\n  sitl --scenario hover --wind 5:270:1 --speed 1\n  sitl --world missions/worlds/pillars.json --vehicle crazyflie\n  sitl --world missions/worlds/course/maze.json --vehicle crazyflie --gps off    (GPS-denied, on the stereo camera)\n  sitl campaign --mission missions/examples/default.plan --seeds 1..10 --wind 0 --wind 5:270:1 --out out/campaign    (20 flights in parallel: `sitl campaign --help`)\n\nScenarios: hover (take off to 2 m, hold 10 s, land), step-z and step-xy (1 m steps),\nbox (a 3 m square), qball-paper (seed 1 section IV replayed: PNG figures and a table).\n--world FILE alone flies the world's start to its goal (take-off to start's height, a waypoint\nat the goal, land; collisions crash); with --mission FILE that mission in the world; not with\n--scenario. Without --scenario, --mission or --world: serve ground stations in real time. Vehicles: x500 (default), qball-x4, crazyflie, or a vehicle file."
)]
struct Args {
    #[command(subcommand)]
    command: Option<Command>,
    /// Bring-up scenario: hover, step-z, step-xy, box. Without one, both processes run and the
    /// vehicle waits on the ground until Ctrl-C.
    #[arg(long, conflicts_with = "mission")]
    scenario: Option<String>,
    /// Mission file to fly (QGC .plan or WPL 110 .waypoints): the launcher uploads it through
    /// the MAVLink mission protocol as a ground station would, arms, starts the mission, and
    /// exits once the vehicle has landed and disarmed.
    #[arg(long)]
    mission: Option<PathBuf>,
    /// Obstacle world (seed 2's course format: ../shared/worlds/*.json or your own) placed at
    /// --home (world x = east, y = north, z = up), for both processes. The vehicle starts on
    /// the ground below the world's `start` (the floor or a block's top; a block's top is
    /// ground for a vehicle over it); touching a block's side or a wall (the vehicle file's
    /// body_radius_m) is a collision: outcome crashed. Alone, the launcher uploads and flies
    /// take-off to start's height, a waypoint at `goal` (1 s hold), land; with --mission, that mission
    /// in the world. The summary gains world, collisions, collision, min_clearance_m,
    /// goal_error_m, time_to_goal_s, path_length_m, planning_ms.
    #[arg(long, value_name = "FILE", conflicts_with = "scenario")]
    world: Option<PathBuf>,
    /// With --world: the autopilot is told only the world's bounds and finds the blocks with
    /// the vehicle's range sensor (the simulator's --range-sensor: a 3-D lidar, 5 m, 10 Hz, in
    /// the vehicle file's [simulator.range_sensor]); every waypoint is flown with seed 2's
    /// online replanning (a local goal 7.5 m ahead, A* + RDP on the map seen so far, a check of
    /// the trajectory every step). The summary gains explore, replans, replans_collision,
    /// replans_periodic.
    #[arg(long, requires = "world")]
    explore: bool,
    /// GPS on (default) or off: with off the simulator sends no GPS at all and the vehicle
    /// flies on its stereo camera (the simulator's --camera: features of the world's block
    /// faces, walls and floor, or of the ground, fused by the ES-EKF against the landmark map;
    /// the vehicle file's [camera]) with the IMU, barometer and magnetometer. The summary gains
    /// est_final_error_m, est_drift_percent, vision_frames, vision_features_per_frame.
    #[arg(long, default_value = "on", value_parser = ["on", "off"])]
    gps: String,
    /// The stereo camera on (`--camera`, its features fused beside GPS) or off (`--camera
    /// off`); without the flag as the vehicle file says (`[simulator.camera] enabled`: the
    /// stock crazyflie carries seed 2's stereo pair, the x500 and qball-x4 do not), except
    /// with --explore, where the autopilot has no landmark map to fuse its features against.
    /// `--gps off` always turns it on.
    #[arg(long, num_args = 0..=1, default_missing_value = "on", value_parser = ["on", "off"])]
    camera: Option<String>,
    /// Stock vehicle (x500, qball-x4, crazyflie) or a vehicle file (.toml/.json).
    #[arg(long, default_value = "x500")]
    vehicle: String,
    /// Position controller: cascade (seed 1) or se3 (seed 2).
    #[arg(long)]
    controller: Option<String>,
    /// State the controllers fly on: eskf (default: the error-state EKF on the simulated
    /// sensors) or truth (debug: simulator ground truth; the summary says so).
    #[arg(long)]
    state_source: Option<String>,
    /// Simulated time per wall-clock time: 1, N or max. Default: max with a scenario, 1 without.
    #[arg(long)]
    speed: Option<String>,
    /// Seed of the sensor noise and gusts.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Geodetic home LAT,LON,ALT.
    #[arg(
        long,
        default_value = "47.397742,8.545594,488",
        allow_hyphen_values = true
    )]
    home: String,
    /// Wind SPEED[:FROM_DEG[:GUST_SIGMA]] (m/s, degrees the wind blows from, m/s).
    #[arg(long, default_value = "0")]
    wind: String,
    /// Inject a fault KIND@SECONDS (repeatable): motor1-off..motor4-off, gps-off,
    /// gps-on, and the sensor failures gps-, mag-, baro-{off,stuck,garbage,wrong,ok},
    /// gyro-, accel-{stuck,garbage,wrong,ok}, battery-{off,ok} (see `simulator --help`); the
    /// links: simlink-intermittent (1 in 20 lockstep datagrams lost: the same flight, slower),
    /// mavlink-off, mavlink-intermittent (the ground-station links silent, or a quarter lost;
    /// NAV_DLL_ACT says what link loss does), simlink-ok / mavlink-ok.
    #[arg(long)]
    fault: Vec<String>,
    /// Simulated-seconds limit of a scenario, mission or world flight (outcome "timeout", exit
    /// code 3). Default: 300 s, or 1800 s with --mission (longer than the stock vehicles'
    /// batteries last). Serving ground stations has no limit.
    #[arg(long, value_name = "S")]
    timeout: Option<f64>,
    /// Write the summary as JSON here.
    #[arg(long)]
    summary_json: Option<PathBuf>,
    /// Directory for the processes' own reports (default: a per-run folder under the system
    /// temporary directory, removed at the end).
    #[arg(long)]
    work_dir: Option<PathBuf>,
    /// Ground-station link for the autopilot: udpout:HOST:PORT, udpin:HOST:PORT or
    /// tcpin:HOST:PORT (repeatable; default udpout:127.0.0.1:14550 and udpout:127.0.0.1:14540,
    /// as PX4 SITL).
    #[arg(long, conflicts_with = "no_gcs")]
    gcs: Vec<String>,
    /// Open no ground-station links (for scripted runs next to a live ground station).
    #[arg(long)]
    no_gcs: bool,
    /// Where the autopilot keeps the uploaded plan and changed parameters across restarts
    /// (default: the user's state directory, ~/.local/state/sitl-autopilot/VEHICLE).
    #[arg(long)]
    data_dir: Option<PathBuf>,
    /// Directory of the autopilot's flight logs (MCAP, one per flight). Default: `logs/` in
    /// --work-dir when that is given, else the autopilot's default ($XDG_STATE_HOME/autopilot/logs,
    /// else ~/.local/state/autopilot/logs).
    #[arg(long, value_name = "DIR")]
    log_dir: Option<PathBuf>,
    /// Record no flight log.
    #[arg(long, conflicts_with = "log_dir")]
    no_log: bool,
    /// Fly N vehicles (PX4's `-i` convention): instance i has MAVLink system id 1 + i, its
    /// own simulator, autopilot and data directory (DIR-i beside the default), a home 3 m north
    /// of the one before and seed + i; all send to udp 14550 (QGroundControl sees every system
    /// id) and instance i to 14540 + i (MAVSDK). A --gcs port written PORT+i is PORT + i for
    /// instance i. With --mission or a scenario every vehicle flies it; the summary's
    /// `instances` holds each vehicle's.
    #[arg(long, default_value_t = 1, value_name = "N", value_parser = clap::value_parser!(u8).range(1..=16))]
    instances: u8,
    /// Take ground-station frames only from this MAVLink system id (repeatable; the autopilot's
    /// --gcs-allow): 255 is QGC's and MAVProxy's, MAVSDK's 245. Every other sender is ignored.
    /// `--mission`'s own ground station (255) is always allowed.
    #[arg(long = "gcs-allow", value_name = "SYSID", value_parser = clap::value_parser!(u8).range(1..=255))]
    gcs_allow: Vec<u8>,
    /// Set an autopilot parameter for this run (repeatable; the autopilot's --param), e.g.
    /// --param COM_LOW_BAT_ACT=3; applied over the data directory's stored values, not saved.
    #[arg(long = "param", value_name = "NAME=VALUE")]
    param: Vec<String>,
    /// The battery's charge at the start, 0..1 (the simulator's --battery-charge; the vehicle
    /// file's `[simulator.battery]` has the pack), e.g. 0.2 to meet the low-battery failsafe.
    #[arg(long, value_name = "FRACTION")]
    battery_charge: Option<f64>,
    /// One more argument for the simulator (repeatable), e.g. --simulator-arg=--split-datagrams
    /// (each message in a datagram of its own, as jMAVSim sends); `simulator --help` lists them.
    #[arg(long, value_name = "ARG", allow_hyphen_values = true)]
    simulator_arg: Vec<String>,
}

#[derive(Debug, clap::Subcommand)]
enum Command {
    /// Fly many seeded flights from one spec (a grid over the flight flags and random draws),
    /// in parallel, and aggregate them.
    Campaign(CampaignArgs),
}

/// `sitl campaign [SPEC] --out DIR [flags]`: every combination of the flight flags' values
/// (repeat a flag for a grid axis, e.g. `--wind 0 --wind 5:270:1`) times `--seeds`, times
/// `--draws` random draws, each flight one `sitl` run (simulator and autopilot on ports of
/// their own), `--jobs` at a time. Writes DIR/results.jsonl (one flight's inputs and summary
/// per line), DIR/summary.json (flights, landed, crashed, success_rate, percentiles, the worst
/// flights), DIR/results.csv and DIR/report.html; keeps the worst flights' logs and reviews
/// under DIR/flights/. A re-run with the same DIR flies only what is not flown yet.
///
/// Exit code: 0 every flight flown and the success rate at least --min-success-rate, 6 below
/// it, 4 interrupted (run again to resume), 1 error.
#[derive(Debug, clap::Args)]
#[command(
    args_conflicts_with_subcommands = true,
    after_help = "Examples:\n  sitl campaign --mission missions/examples/default.plan --seeds 1..20 --out out/c1\n  sitl campaign --scenario box --vehicle x500 --vehicle qball-x4 --seeds 1..5 --wind-speed 0..5 --gust-sigma 0..1 --out out/c2\n  sitl campaign missions/campaigns/square-wind.toml --out out/c3 --jobs 2\n  sitl campaign merge out/c3\n\nOn Slurm (DIR and the binaries on a file system every node mounts):\n  sitl campaign missions/campaigns/square-wind.toml --out /shared/c4 --slurm --slurm-tasks 8\n  sitl campaign merge /shared/c4    (by hand; the merge job does it after the array)\n\nA spec file (TOML or JSON) holds the same keys as the flags (scenario, mission, world, explore,\nvehicle, controller, state_source, gps, camera, home, wind, seeds, fault, faults, param, timeout,\nspeed, instances, keep_logs, worst_by, name), each one value or a list (a grid axis), and a [random] table (draws,\nseed, wind_speed = [LO, HI], wind_from, gust_sigma, and lists to pick from: vehicle, mission,\nworld, controller, state_source, faults). Flags override the file's keys. See README, Campaigns."
)]
struct CampaignArgs {
    #[command(subcommand)]
    sub: Option<CampaignSub>,
    /// Campaign spec file (.toml or .json); relative paths in it are from its directory.
    spec: Option<PathBuf>,
    /// The campaign directory (results, summary, report, kept logs). A directory that holds a
    /// campaign resumes it; without a spec or flight flags, with the spec it was run with.
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
    /// Flights in parallel (default: the machine's cores).
    #[arg(long, value_name = "N")]
    jobs: Option<usize>,
    /// Name of the campaign (default: the spec's, else DIR's name).
    #[arg(long)]
    name: Option<String>,
    /// Seeds: 1..200 (inclusive), 1,3,7 (default 1).
    #[arg(long)]
    seeds: Option<String>,
    /// Scenario(s) (repeat for an axis).
    #[arg(long)]
    scenario: Vec<String>,
    /// Mission file(s).
    #[arg(long)]
    mission: Vec<PathBuf>,
    /// World file(s).
    #[arg(long)]
    world: Vec<PathBuf>,
    /// Fly the worlds known only by their bounds (sitl --explore).
    #[arg(long)]
    explore: bool,
    /// Vehicle(s): x500, qball-x4, crazyflie or vehicle files.
    #[arg(long)]
    vehicle: Vec<String>,
    /// Position controller(s): cascade, se3.
    #[arg(long)]
    controller: Vec<String>,
    /// State source(s): eskf, truth.
    #[arg(long)]
    state_source: Vec<String>,
    /// GPS: on, off.
    #[arg(long)]
    gps: Vec<String>,
    /// The stereo camera: on, off.
    #[arg(long)]
    camera: Option<String>,
    /// Home(s) LAT,LON,ALT.
    #[arg(long, allow_hyphen_values = true)]
    home: Vec<String>,
    /// Wind(s) SPEED[:FROM_DEG[:GUST_SIGMA]].
    #[arg(long)]
    wind: Vec<String>,
    /// A fault every flight gets, KIND@SECONDS (repeatable).
    #[arg(long)]
    fault: Vec<String>,
    /// A fault set as an axis: KIND@S[,KIND@S...] or none (repeat for each set).
    #[arg(long)]
    faults: Vec<String>,
    /// An autopilot parameter every flight gets, NAME=VALUE (repeatable; sitl --param).
    #[arg(long = "param", value_name = "NAME=VALUE")]
    param: Vec<String>,
    /// Simulated-seconds limit of each flight.
    #[arg(long, value_name = "S")]
    timeout: Option<f64>,
    /// sitl --speed of each flight (default max).
    #[arg(long)]
    speed: Option<String>,
    /// Vehicles per flight (sitl --instances; repeat for an axis).
    #[arg(long, value_name = "N")]
    instances: Vec<u8>,
    /// Random draws per grid point.
    #[arg(long, value_name = "N")]
    draws: Option<usize>,
    /// Seed of the random draws (default 1).
    #[arg(long)]
    draw_seed: Option<u64>,
    /// Draw the wind speed uniformly in LO..HI m/s (direction 0..360 unless --wind-from).
    #[arg(long, value_name = "LO..HI")]
    wind_speed: Option<String>,
    /// Draw the direction the wind blows from in LO..HI degrees.
    #[arg(long, value_name = "LO..HI")]
    wind_from: Option<String>,
    /// Draw the gust sigma in LO..HI m/s.
    #[arg(long, value_name = "LO..HI")]
    gust_sigma: Option<String>,
    /// How many of the worst flights keep their flight logs (default 10).
    #[arg(long, value_name = "N")]
    keep_logs: Option<usize>,
    /// The summary key ranking landed flights (default max_cross_track_m, else goal_error_m,
    /// else max_tracking_error_m).
    #[arg(long, value_name = "KEY")]
    worst_by: Option<String>,
    /// Exit 6 when fewer flights than this fraction landed.
    #[arg(long, default_value_t = 1.0, value_name = "FRACTION")]
    min_success_rate: f64,
    /// Submit to Slurm instead of flying here: an `sbatch --array` of chunks of flights and a
    /// merge job after it (`--dependency=afterok`). DIR and the sitl binaries must be on a
    /// file system every node sees.
    #[arg(long)]
    slurm: bool,
    /// Array tasks (chunks) of a --slurm campaign (default: 8, at most the flights).
    #[arg(long, value_name = "N")]
    slurm_tasks: Option<usize>,
    /// An extra sbatch argument for every job (repeatable): --sbatch-arg=--partition=cpu.
    #[arg(long, value_name = "ARG", allow_hyphen_values = true)]
    sbatch_arg: Vec<String>,
    /// With --slurm: wait for the merge job and print its summary.
    #[arg(long)]
    slurm_wait: bool,
}

#[derive(Debug, clap::Subcommand)]
enum CampaignSub {
    /// Merge a campaign directory's results (a Slurm array's parts) into results.jsonl, and
    /// write summary.json, results.csv and report.html.
    Merge {
        dir: PathBuf,
        /// Exit 6 when fewer flights than this fraction landed.
        #[arg(long, default_value_t = 1.0, value_name = "FRACTION")]
        min_success_rate: f64,
    },
    /// Fly chunk K of N of a prepared campaign (what a Slurm array task runs).
    #[command(hide = true)]
    Chunk {
        dir: PathBuf,
        k: usize,
        n: usize,
        #[arg(long, default_value_t = 1)]
        jobs: usize,
    },
}

/// `LO..HI` as `[LO, HI]`.
fn range_arg(flag: &str, s: &str) -> Result<[f64; 2]> {
    let (a, b) = s
        .split_once("..")
        .ok_or_else(|| anyhow::anyhow!("--{flag} {s:?}: expected LO..HI, e.g. 0..8"))?;
    let num = |x: &str| {
        x.trim()
            .parse::<f64>()
            .map_err(|_| anyhow::anyhow!("--{flag} {s:?}: {x:?} is not a number"))
    };
    Ok([num(a)?, num(b)?])
}

fn axis<T: Clone>(v: &[T]) -> Option<OneOrMany<T>> {
    match v.len() {
        0 => None,
        1 => Some(OneOrMany::One(v[0].clone())),
        _ => Some(OneOrMany::Many(v.to_vec())),
    }
}

/// The spec the flags give (each `None` where no flag was given).
fn flags_spec(a: &CampaignArgs) -> Result<Spec> {
    let cwd = std::env::current_dir()?;
    let mut spec = Spec {
        name: a.name.clone(),
        scenario: axis(&a.scenario),
        mission: axis(&a.mission),
        world: axis(&a.world),
        explore: a.explore.then_some(true),
        vehicle: axis(&a.vehicle),
        controller: axis(&a.controller),
        state_source: axis(&a.state_source),
        gps: axis(&a.gps),
        camera: a.camera.clone(),
        home: axis(&a.home),
        wind: axis(&a.wind),
        seeds: a.seeds.clone().map(Seeds::Text),
        fault: (!a.fault.is_empty()).then(|| a.fault.clone()),
        param: (!a.param.is_empty()).then(|| a.param.clone()),
        faults: (!a.faults.is_empty()).then(|| {
            a.faults
                .iter()
                .map(|s| {
                    s.split(',')
                        .map(str::trim)
                        .filter(|f| !f.is_empty() && *f != "none")
                        .map(str::to_string)
                        .collect()
                })
                .collect()
        }),
        timeout: a.timeout,
        speed: a.speed.clone(),
        instances: axis(&a.instances),
        random: None,
        keep_logs: a.keep_logs,
        worst_by: a.worst_by.clone(),
    };
    let drawn = a.draws.is_some()
        || a.draw_seed.is_some()
        || a.wind_speed.is_some()
        || a.wind_from.is_some()
        || a.gust_sigma.is_some();
    if drawn {
        spec.random = Some(Random {
            draws: a.draws,
            seed: a.draw_seed,
            wind_speed: a
                .wind_speed
                .as_deref()
                .map(|s| range_arg("wind-speed", s))
                .transpose()?,
            wind_from: a
                .wind_from
                .as_deref()
                .map(|s| range_arg("wind-from", s))
                .transpose()?,
            gust_sigma: a
                .gust_sigma
                .as_deref()
                .map(|s| range_arg("gust-sigma", s))
                .transpose()?,
            ..Random::default()
        });
    }
    spec.rebase(&cwd);
    Ok(spec)
}

async fn campaign(a: CampaignArgs) -> Result<i32> {
    let sitl = std::env::current_exe()?;
    let jobs = a
        .jobs
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    if jobs == 0 {
        bail!("--jobs 0: at least 1");
    }
    let rate_ok = |r: f64| (0.0..=1.0).contains(&r);
    match a.sub {
        Some(CampaignSub::Merge {
            dir,
            min_success_rate,
        }) => {
            if !rate_ok(min_success_rate) {
                bail!("--min-success-rate {min_success_rate}: a fraction in 0..1");
            }
            return tests::campaign::merge(&dir, min_success_rate);
        }
        Some(CampaignSub::Chunk { dir, k, n, jobs }) => {
            return tests::campaign::run_chunk(&dir, k, n, jobs, sitl).await;
        }
        None => {}
    }
    if !rate_ok(a.min_success_rate) {
        bail!(
            "--min-success-rate {}: a fraction in 0..1",
            a.min_success_rate
        );
    }
    let Some(out) = a.out.clone() else {
        bail!(
            "sitl campaign: --out DIR is needed (where the results, the summary and the report go)"
        );
    };
    let flags = flags_spec(&a)?;
    let spec = match &a.spec {
        Some(p) => Spec::load(p)?.overlay(flags),
        None if flags == Spec::default() && out.join("campaign.json").is_file() => {
            eprintln!(
                "sitl campaign: resuming {} with the spec it was run with",
                out.display()
            );
            tests::campaign::CampaignFile::load(&out)?.spec
        }
        None => flags,
    };
    let opts = tests::campaign::RunOptions {
        out,
        jobs,
        sitl,
        min_success_rate: a.min_success_rate,
        chunk: None,
    };
    if a.slurm {
        let slurm = tests::campaign::SlurmOptions {
            tasks: a.slurm_tasks.unwrap_or(8),
            sbatch_args: a.sbatch_arg.clone(),
            wait: a.slurm_wait,
        };
        return tests::campaign::submit_slurm(spec, &opts, &slurm);
    }
    tests::campaign::run_local(spec, &opts).await
}

/// Default simulated-time limit of a scenario or a world's start-to-goal flight, s.
const FLIGHT_TIMEOUT_S: f64 = 300.0;
/// Default simulated-time limit of a `--mission` flight, s: half an hour, longer than the stock
/// vehicles' batteries would last, so only a flight gone wrong (a vehicle holding on a drifting
/// estimate) meets it.
const MISSION_TIMEOUT_S: f64 = 1800.0;

#[tokio::main(flavor = "current_thread")]
async fn main() {
    std::process::exit(link::shutdown::or_exit("sitl", real_main().await));
}

async fn real_main() -> Result<i32> {
    let mut args = Args::parse();
    if let Some(Command::Campaign(c)) = args.command.take() {
        return campaign(c).await;
    }
    if args.scenario.as_deref() == Some("qball-paper") {
        return qball_paper(&args);
    }
    if let Some(s) = &args.scenario {
        if let Err(e) = missions::scenario::Scenario::builtin(s) {
            bail!(e);
        }
    }
    if args.explore && args.camera.as_deref() == Some("on") {
        eprintln!(
            "sitl: warning: --explore gives the autopilot no landmark map, so the camera's \
             features are taken but not fused (the map-free VIO is not built)"
        );
    }
    let timeout = args.timeout.unwrap_or(if args.mission.is_some() {
        MISSION_TIMEOUT_S
    } else {
        FLIGHT_TIMEOUT_S
    });
    if !(timeout.is_finite() && timeout > 0.0) {
        bail!("--timeout must be a positive number of seconds");
    }
    let world = match &args.world {
        Some(p) => {
            let w = missions::world::World::load(p)?;
            // Refused before anything starts: a world this vehicle cannot fly from its start.
            let doc = link::airframe::VehicleDoc::load(&args.vehicle)?;
            simulator::world::WorldMonitor::new(w.clone(), doc.airframe.collision_radius_m())?;
            Some(w)
        }
        None => None,
    };
    let plan = match (&args.mission, &world) {
        (Some(p), _) => Some(tests::mission_client::load_plan(p)?),
        (None, Some(w)) => {
            let home = link::geo::Geodetic::parse(&args.home).map_err(anyhow::Error::msg)?;
            Some(tests::world_mission::plan(w, home)?)
        }
        (None, None) => None,
    };
    let speed = args.speed.clone().unwrap_or_else(|| {
        if args.scenario.is_some() || plan.is_some() {
            "max".into()
        } else {
            "1".into()
        }
    });
    let work_dir = args
        .work_dir
        .clone()
        .unwrap_or_else(|| std::env::temp_dir().join(format!("sitl-{}", std::process::id())));
    let base_gcs = if args.no_gcs {
        Some(vec![])
    } else if args.gcs.is_empty() {
        None
    } else {
        Some(args.gcs.clone())
    };
    let log_dir = (!args.no_log).then(|| {
        args.log_dir
            .clone()
            .unwrap_or_else(|| match &args.work_dir {
                Some(w) => w.join("logs"),
                None => autopilot::log::default_log_dir(),
            })
    });
    let n = args.instances;
    let vehicle_name = link::airframe::VehicleDoc::load(&args.vehicle)?.name;
    let base_home = link::geo::Geodetic::parse(&args.home).map_err(anyhow::Error::msg)?;
    let mut runs = Vec::new();
    for i in 0..n {
        // With --mission the launcher is a ground station on a link of its own, per vehicle.
        let mission_socket = match plan {
            Some(_) => Some(tokio::net::UdpSocket::bind("127.0.0.1:0").await?),
            None => None,
        };
        let mut gcs = instance_links(&base_gcs, i, n)?;
        if let Some(s) = &mission_socket {
            let mut links = gcs.unwrap_or_else(|| {
                autopilot::gcs::DEFAULT_GCS_LINKS
                    .iter()
                    .map(|s| s.to_string())
                    .collect()
            });
            links.push(format!("udpout:{}", s.local_addr()?));
            gcs = Some(links);
        }
        let opts = LaunchOptions {
            scenario: args.scenario.clone(),
            vehicle: args.vehicle.clone(),
            controller: args.controller.clone(),
            state_source: args.state_source.clone(),
            speed: speed.clone(),
            // Each vehicle its own noise and gusts.
            seed: args.seed + u64::from(i),
            home: instance_home(&base_home, &args.home, i),
            wind: args.wind.clone(),
            faults: args.fault.clone(),
            timeout_s: timeout,
            work_dir: if n > 1 {
                work_dir.join(format!("instance-{i}"))
            } else {
                work_dir.clone()
            },
            bin_dir: sibling_binary_dir()?,
            gcs,
            data_dir: instance_data_dir(args.data_dir.as_deref(), &vehicle_name, i),
            log_dir: log_dir.clone(),
            scripted_arming: plan.is_some(),
            autopilot_args: gcs_allow_args(&args.gcs_allow, plan.is_some())
                .into_iter()
                .chain(
                    args.param
                        .iter()
                        .flat_map(|p| ["--param".to_string(), p.clone()]),
                )
                .collect(),
            simulator_args: args
                .battery_charge
                .iter()
                .flat_map(|c| ["--battery-charge".to_string(), c.to_string()])
                .chain(args.simulator_arg.iter().cloned())
                .collect(),
            world: args.world.clone(),
            explore: args.explore,
            gps: args.gps == "on",
            camera: args.camera.as_deref().map(|c| c == "on"),
            system_id: 1 + i,
        };
        runs.push((opts, mission_socket));
    }
    if n > 1 {
        eprintln!(
            "sitl: {n} vehicles (system ids 1..{n}), each its own simulator and autopilot; ground stations: udp port 14550 for all of them, 14540+i for instance i (MAVSDK)"
        );
    }
    // Ctrl-C stops every vehicle.
    let (stop_tx, stop_rx) = tokio::sync::watch::channel(false);
    let limit = std::time::Duration::from_secs_f64(timeout.max(10.0) + 60.0);
    let mut set = tokio::task::JoinSet::new();
    for (i, (opts, mission_socket)) in runs.into_iter().enumerate() {
        let mut stop_rx = stop_rx.clone();
        let mission_plan = plan.clone();
        set.spawn(async move {
            let flown = std::sync::Arc::new(std::sync::Mutex::new(None));
            let flown_by_client = flown.clone();
            let interrupt = async move {
                let client = async {
                    match (mission_socket, mission_plan) {
                        (Some(s), Some(p)) => {
                            let r = tests::mission_client::fly(s, p, limit).await;
                            if let Err(e) = &r {
                                eprintln!("sitl: mission: {e:#}");
                            }
                            *flown_by_client.lock().expect("lock") = Some(r);
                        }
                        _ => std::future::pending::<()>().await,
                    }
                };
                tokio::select! {
                    _ = stop_rx.wait_for(|s| *s) => {}
                    _ = client => {}
                }
            };
            let summary = launch(&opts, interrupt).await;
            let result = flown.lock().expect("lock").take();
            (i, opts, summary, result)
        });
    }
    let mut done = Vec::new();
    let mut interrupted = false;
    while !set.is_empty() {
        tokio::select! {
            r = set.join_next() => {
                if let Some(r) = r {
                    done.push(r.map_err(|e| anyhow::anyhow!("a vehicle's launcher failed: {e}"))?);
                }
            }
            _ = tokio::signal::ctrl_c(), if !interrupted => {
                eprintln!("sitl: interrupted; stopping every process");
                interrupted = true;
                let _ = stop_tx.send(true);
            }
        }
    }
    done.sort_by_key(|d| d.0);
    let mut summaries = Vec::new();
    for (_, _, summary, result) in done {
        let mut summary = summary?;
        if let Some(plan) = &plan {
            mission_summary(&mut summary, plan, &args, result);
        }
        summaries.push(summary);
    }
    let mut summary = summaries[0].clone();
    if n > 1 {
        for s in &summaries {
            eprintln!(
                "\n  vehicle {} (system id {}):",
                s.system_id - 1,
                s.system_id
            );
            print_summary(s);
        }
        // The run's outcome is the worst vehicle's; its wall time the whole run's.
        if let Some(bad) = summaries.iter().find(|s| s.outcome != "landed") {
            summary.outcome = bad.outcome.clone();
            summary.message = format!(
                "vehicle {} (system id {}): {}",
                bad.system_id - 1,
                bad.system_id,
                bad.message
            );
        } else {
            summary.message = format!("all {n} vehicles: {}", summary.message);
        }
        summary.wall_time_s = summaries.iter().map(|s| s.wall_time_s).fold(0.0, f64::max);
        eprintln!(
            "  all vehicles       {} ({})\n",
            summary.outcome, summary.message
        );
        summary.instances = Some(summaries);
    } else {
        print_summary(&summary);
    }
    if let Some(path) = &args.summary_json {
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir)?;
        }
        std::fs::write(path, serde_json::to_string_pretty(&summary)?)?;
        eprintln!("sitl: summary written to {}", path.display());
    }
    if args.work_dir.is_none() {
        let _ = std::fs::remove_dir_all(&work_dir);
    }
    Ok(summary.exit_code())
}

/// Instance `i`'s ground-station links: the defaults are PX4's (`udpout` to 14550 for every
/// vehicle, to 14540 + i for MAVSDK); a given link is the same for every vehicle, but a port
/// written `PORT+i` is PORT + i for instance i (a link that binds must be, or the vehicles
/// would bind one port).
fn instance_links(base: &Option<Vec<String>>, i: u8, n: u8) -> Result<Option<Vec<String>>> {
    let Some(links) = base else {
        return Ok((n > 1).then(|| {
            vec![
                "udpout:127.0.0.1:14550".to_string(),
                format!("udpout:127.0.0.1:{}", 14540 + u16::from(i)),
            ]
        }));
    };
    links
        .iter()
        .map(|l| {
            let Some(stem) = l.strip_suffix("+i") else {
                if n > 1 && !l.starts_with("udpout:") {
                    bail!("--gcs {l}: with --instances {n} every vehicle would bind this port; write its port as PORT+i");
                }
                return Ok(l.clone());
            };
            let (head, port) = stem
                .rsplit_once(':')
                .ok_or_else(|| anyhow::anyhow!("--gcs {l}: expected KIND:HOST:PORT+i"))?;
            let port: u16 = port
                .parse()
                .map_err(|_| anyhow::anyhow!("--gcs {l}: {port:?} is not a port"))?;
            let p = port
                .checked_add(u16::from(i))
                .ok_or_else(|| anyhow::anyhow!("--gcs {l}: port {port} + {i} is past 65535"))?;
            Ok(format!("{head}:{p}"))
        })
        .collect::<Result<Vec<_>>>()
        .map(Some)
}

/// Instance `i`'s home: 3 m north of instance i - 1's (PX4's multi-vehicle SITL spawns its
/// vehicles apart too), so a map shows them side by side.
fn instance_home(home: &link::geo::Geodetic, given: &str, i: u8) -> String {
    if i == 0 {
        return given.to_string();
    }
    let g = link::geo::LocalFrame::new(*home).to_geodetic(&nalgebra::Vector3::new(
        3.0 * f64::from(i),
        0.0,
        0.0,
    ));
    format!("{:.8},{:.8},{}", g.lat_deg, g.lon_deg, g.alt_amsl_m)
}

/// Instance `i`'s data directory (plan and parameters): instance 0's is the one a single
/// vehicle uses; instance i's is beside it, with `-i` appended (as PX4 keeps one per instance).
fn instance_data_dir(given: Option<&std::path::Path>, vehicle: &str, i: u8) -> Option<PathBuf> {
    if i == 0 {
        return given.map(PathBuf::from);
    }
    let base = given
        .map(PathBuf::from)
        .unwrap_or_else(|| autopilot::datadir::default_dir(vehicle));
    let name = base
        .file_name()
        .map_or("data".into(), |n| n.to_string_lossy().into_owned());
    Some(base.with_file_name(format!("{name}-{i}")))
}

/// The mission keys of a `--mission` / `--world` flight's summary, from the vehicle's report
/// and the launcher's ground-station client.
fn mission_summary(
    summary: &mut Summary,
    plan: &missions::item::Plan,
    args: &Args,
    result: Option<Result<tests::mission_client::MissionOutcome>>,
) {
    summary.mission = Some(match (&args.mission, &args.world) {
        (Some(p), _) => p.display().to_string(),
        (None, Some(w)) => format!("{}: start to goal", w.display()),
        (None, None) => unreachable!("a plan comes from --mission or --world"),
    });
    summary.waypoints_total =
        Some(plan.mission.iter().filter(|i| i.is_navigation()).count() as u64);
    let ap = &summary.autopilot_report;
    if let (Some(a), Some(l)) = (ap["armed_at_s"].as_f64(), ap["landed_at_s"].as_f64()) {
        summary.mission_time_s = Some(l - a);
    }
    summary.max_cross_track_m = ap["max_cross_track_m"].as_f64();
    summary.rms_cross_track_m = ap["rms_cross_track_m"].as_f64();
    // Reached items as the vehicle counted them (the client's MISSION_ITEM_REACHED count can
    // miss the last ones when the autopilot ends the flight at the disarm).
    let reached = ap["items_reached"].as_array().map(|a| a.len() as u64);
    summary.waypoints_reached = reached;
    // A landing a failsafe brought about says which (the first that acted).
    let after = summary
        .failsafes
        .iter()
        .find(|f| f["action"] != "warn")
        .map(|f| {
            format!(
                " after the {} failsafe ({}) at t = {:.1} s",
                f["kind"].as_str().unwrap_or("?"),
                f["action"].as_str().unwrap_or("?"),
                f["t_s"].as_f64().unwrap_or(f64::NAN)
            )
        })
        .unwrap_or_default();
    if summary.outcome == "landed" {
        summary.message = format!(
            "mission flown: {} of {} navigation items reached, landed and disarmed{after}",
            reached.unwrap_or(0),
            summary.waypoints_total.unwrap_or(0)
        );
    }
    match result {
        Some(Ok(o)) => {
            if o.reached.len() as u64 != reached.unwrap_or(0) {
                eprintln!(
                    "sitl: note: the ground-station client saw {} MISSION_ITEM_REACHED, the vehicle reached {}",
                    o.reached.len(),
                    reached.unwrap_or(0)
                );
            }
            if o.landed && summary.outcome == "aborted" {
                summary.outcome = "landed".into();
                summary.message = format!(
                    "mission flown: {} of {} navigation items reached, landed and disarmed{after}",
                    o.reached.len(),
                    summary.waypoints_total.unwrap_or(0)
                );
            }
        }
        Some(Err(e)) if summary.outcome == "aborted" => {
            match e.downcast_ref::<tests::mission_client::MissionRejected>() {
                Some(r) => {
                    summary.outcome = "mission_rejected".into();
                    summary.message = r.to_string();
                }
                None => summary.message = format!("mission failed: {e:#}"),
            }
        }
        _ => {}
    }
}

/// Seed 1 section IV replayed (no processes: a 2-D point-mass aircraft with the same guidance,
/// switching and Kalman filter code as the quadrotor); figures under `--work-dir` (default
/// out/qball-paper), the table on stdout.
fn qball_paper(args: &Args) -> Result<i32> {
    use autopilot::navigation::paper::{self, PaperOptions};
    let out = args
        .work_dir
        .clone()
        .unwrap_or_else(|| PathBuf::from("out/qball-paper"));
    eprintln!(
        "sitl: replaying seed 1 section IV (A-B-C at 75 and 100 m/s, fly-by and fly-over, dead reckoning and Kalman filter), seed {}",
        args.seed
    );
    let report = paper::run(&PaperOptions {
        seed: args.seed,
        out_dir: Some(out.clone()),
        ..PaperOptions::default()
    })?;
    print!("{}", report.table());
    for f in &report.figures {
        eprintln!("sitl: wrote {}", f.display());
    }
    if let Some(path) = &args.summary_json {
        let v = serde_json::json!({
            "scenario": "qball-paper",
            "seed": args.seed,
            "outcome": "completed",
            "figures": report.figures,
            "table": report.table(),
        });
        std::fs::write(path, serde_json::to_string_pretty(&v)?)?;
    }
    Ok(0)
}

fn print_summary(s: &Summary) {
    let m = |v: Option<f64>| v.map_or("-".to_string(), |x| format!("{x:.3} m"));
    eprintln!();
    eprintln!("  outcome            {} ({})", s.outcome, s.message);
    eprintln!(
        "  flight             {} on {}, {} control, {} state, seed {}",
        s.scenario.as_deref().unwrap_or("(no scenario)"),
        s.vehicle,
        s.controller.as_deref().unwrap_or("-"),
        s.estimator.as_deref().unwrap_or("-"),
        s.seed
    );
    eprintln!(
        "  time               {:.1} s simulated in {:.2} s wall ({:.0}x real time)",
        s.sim_time_s, s.wall_time_s, s.real_time_factor
    );
    eprintln!(
        "  tracking error     max {}, rms {}",
        m(s.max_tracking_error_m),
        m(s.rms_tracking_error_m)
    );
    if let Some(steps) = s.steps.as_array().filter(|a| !a.is_empty()) {
        for st in steps {
            eprintln!(
                "  step {:>5.2} m       overshoot {:.1} %, settled in {:.2} s",
                st["size_m"].as_f64().unwrap_or(0.0),
                st["overshoot_pct"].as_f64().unwrap_or(0.0),
                st["settling_time_s"].as_f64().unwrap_or(0.0)
            );
        }
    }
    if let (Some(h), Some(v), Some(a), Some(g)) = (
        s.est_rms_horizontal_m,
        s.est_rms_vertical_m,
        s.est_attitude_rms_deg,
        s.gps_rms_horizontal_m,
    ) {
        let raw = if s.gps == "off" {
            "no GPS".to_string()
        } else {
            format!("raw GPS {g:.3} m")
        };
        eprintln!(
            "  estimate vs truth  horizontal {h:.3} m, vertical {v:.3} m rms ({raw}), attitude {a:.2} deg"
        );
    }
    if let (Some(e), Some(d)) = (s.est_final_error_m, s.est_drift_percent) {
        eprintln!("  estimate at end    {e:.3} m off the truth ({d:.2} % of the distance flown)");
    }
    if let (Some(n), Some(k)) = (s.vision_frames, s.vision_features_per_frame) {
        eprintln!(
            "  vision             {n} stereo frames, {k:.1} features fused per frame, GPS {}",
            s.gps
        );
    }
    if let Some(p) = s.innovation_pass_fraction {
        let worst = s
            .innovation_pass_by_kind
            .iter()
            .flatten()
            .min_by(|a, b| a.1.total_cmp(b.1))
            .map(|(k, f)| format!(" (fewest: {k} {:.2} %)", f * 100.0))
            .unwrap_or_default();
        eprintln!(
            "  innovations        test ratio < 1 in {:.2} % of fusions{worst}",
            p * 100.0
        );
    }
    if let (Some(max), Some(rms)) = (s.max_cross_track_m, s.rms_cross_track_m) {
        eprintln!("  cross-track        max {max:.3} m, rms {rms:.3} m (true distance from the planned path)");
    }
    if let Some(w) = &s.world {
        eprintln!(
            "  world              {w}: {} collision(s), min clearance {}",
            s.collisions.unwrap_or(0),
            m(s.min_clearance_m)
        );
        let secs = |v: Option<f64>| v.map_or("-".to_string(), |x| format!("{x:.2} s"));
        eprintln!(
            "  goal               error {}, time to goal {}, path {}, planning {}",
            m(s.goal_error_m),
            secs(s.time_to_goal_s),
            m(s.path_length_m),
            s.planning_ms
                .map_or("-".to_string(), |x| format!("{x:.1} ms"))
        );
        if s.explore {
            eprintln!(
                "  explore            {} replans ({} for a blocked trajectory, {} periodic), range sensor only",
                s.replans.unwrap_or(0),
                s.replans_collision.unwrap_or(0),
                s.replans_periodic.unwrap_or(0)
            );
        }
    }
    for f in &s.failsafes {
        eprintln!(
            "  failsafe           t = {:.1} s {} ({}): {}",
            f["t_s"].as_f64().unwrap_or(f64::NAN),
            f["kind"].as_str().unwrap_or("?"),
            f["action"].as_str().unwrap_or("?"),
            f["text"].as_str().unwrap_or("")
        );
    }
    if let Some(t) = s.mission_time_s {
        eprintln!("  mission time       {t:.1} s from arming to disarming");
    }
    if let Some(v) = s.max_touchdown_speed_mps {
        eprintln!("  touchdown          {v:.2} m/s");
    }
    if let Some(p) = &s.log_path {
        eprintln!("  flight log         {p}");
        eprintln!("                     (review: autopilot review {p} --html review.html)");
    }
    eprintln!();
}

/// The autopilot's `--gcs-allow` arguments: the listed ids, and 255 (the launcher's own ground
/// station) when it flies a mission.
fn gcs_allow_args(allow: &[u8], launcher_flies: bool) -> Vec<String> {
    let mut ids = allow.to_vec();
    if launcher_flies && !ids.is_empty() && !ids.contains(&255) {
        ids.push(255);
    }
    ids.iter()
        .flat_map(|id| ["--gcs-allow".to_string(), id.to_string()])
        .collect()
}
