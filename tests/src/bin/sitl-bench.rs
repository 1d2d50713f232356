//! `sitl-bench`: prints the real-time factor of SITL flights, as BENCHMARKS.md asks: the whole
//! flight from process start to exit, median of several runs, configuration stated.
//!
//! * two-process lockstep over UDP (the `sitl` launcher's path), `--speed max`, flight logging
//!   on (as the autopilot runs by default) unless `--no-log`;
//! * the same flight in one process (pure simulator + pure autopilot, no sockets, no log).
//!
//! `--log-compare` instead measures what flight logging costs: the logger's cost per frame in
//! one process; two-process runs in turn with the log inline (the default), on a thread of its
//! own (`--log-thread`) and off (medians, medians of the back-to-back ratios, best runs); the
//! log's size per flight minute; and the review of a long flight (`--review-minutes`, flown in
//! one process with the logger on).
//!
//! `--wind-sweep` flies the box scenario and two missions (the 20 m square, the survey) on
//! every stock vehicle in several winds and seeds (`sitl --no-gcs --speed max`, two flights at a
//! time) and prints issue 15's table: estimator and raw GPS RMS, attitude RMS, the fewest
//! fusions of any kind within their gate, the largest path deviation, each against its target.
//!
//! `--nav-compare` flies a mission (`--mission`, default the 20 m square, in `--wind`, default
//! 5 m/s from 270 deg) through both processes and the MAVLink mission protocol with the ES-EKF
//! flying, once per waypoint switching and trajectory kind (NAV_WP_SWITCH, NAV_TRAJ_TYPE, set in
//! the vehicle's data directory), and prints one table from the summaries and the flight logs.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{ensure, Result};
use autopilot::core::{Autopilot, FlightStatus, StepInput};
use autopilot::log::{FlightLogConfig, FlightLogger};
use autopilot::observer::FlightObserver;
use clap::Parser;
use link::airframe::VehicleDoc;
use missions::scenario::{Leg, Scenario};
use nalgebra::Vector3;
use simulator::{SimConfig, Simulation};
use tests::{launch, sibling_binary_dir, LaunchOptions, Summary};

/// Measures the real-time factor of the two-process lockstep and of the in-process batch flight,
/// or (--log-compare) the cost of flight logging.
#[derive(Debug, Parser)]
#[command(version)]
struct Args {
    #[arg(long, default_value = "hover")]
    scenario: String,
    #[arg(long, default_value = "x500")]
    vehicle: String,
    /// Runs per configuration (the median is reported).
    #[arg(long, default_value_t = 5)]
    runs: usize,
    /// Fly the two-process runs without a flight log.
    #[arg(long)]
    no_log: bool,
    /// Measure logging on vs off, MB per flight minute, and the review of a long flight.
    #[arg(long)]
    log_compare: bool,
    /// Length of the flight whose log is reviewed under --log-compare, simulated minutes.
    #[arg(long, default_value_t = 10.0)]
    review_minutes: f64,
    /// Fly one in-process flight, with the logger (`log`) or without (`nolog`), and exit: for
    /// instruction counts (`perf stat -e instructions:u`, `valgrind --tool=callgrind`).
    #[arg(long, hide = true)]
    batch_only: Option<String>,
    /// Compare fly-by/fly-over and constant-velocity/minimum-jerk on a mission, two processes.
    #[arg(long)]
    nav_compare: bool,
    /// Mission for --nav-compare (default missions/examples/square-20m.plan).
    #[arg(long)]
    mission: Option<PathBuf>,
    /// Wind for --nav-compare, SPEED[:FROM_DEG[:GUST]].
    #[arg(long, default_value = "5:270")]
    wind: String,
    /// Fly the wind sweep (issue 15's table) and print it.
    #[arg(long)]
    wind_sweep: bool,
    /// Winds of the sweep, comma-separated SPEED[:FROM_DEG[:GUST]].
    #[arg(long, default_value = "0,5:270:1,8:0:2,10:45:2")]
    sweep_winds: String,
    /// Vehicles of the sweep, comma-separated.
    #[arg(long, default_value = "x500,qball-x4,crazyflie")]
    sweep_vehicles: String,
    /// Seeds per vehicle, flight and wind (1..=N).
    #[arg(long, default_value_t = 3)]
    sweep_seeds: u64,
    /// Fly random missions (3-6 waypoints, legs 10-50 m, 5-20 m up, from home or not, one
    /// acceptance radius of 0-5 m and one DO_CHANGE_SPEED of 2-12 m/s each) with fly-by and
    /// fly-over, constant velocity and minimum jerk, in wind from a direction drawn per seed,
    /// and print their deviation from the planned path (issue 15).
    #[arg(long)]
    mission_sweep: bool,
    /// Missions of --mission-sweep (seeds 1..=N).
    #[arg(long, default_value_t = 20)]
    mission_seeds: u64,
    /// Wind of --mission-sweep, SPEED:GUST_SIGMA (m/s; the direction is drawn per seed).
    #[arg(long, default_value = "5:1")]
    mission_wind: String,
    /// Fly the two-process runs quiet, then with N busy processes beside them (each a loop
    /// that burns a core), and print both medians side by side.
    #[arg(long, value_name = "N")]
    contention: Option<usize>,
    /// Burn a core until killed (what --contention starts).
    #[arg(long, hide = true)]
    burn: bool,
    /// Campaign throughput: N seeds of the default mission through `sitl campaign`, one flight
    /// at a time, then as many as cores, then (when `sbatch` answers, e.g. with SLURM_CONF set)
    /// as a Slurm array of one task per core; flights per minute of each.
    #[arg(long, value_name = "N")]
    throughput: Option<u64>,
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn scratch(tag: &str) -> PathBuf {
    std::env::temp_dir().join(format!("sitl-bench-{}-{tag}", std::process::id()))
}

/// How a two-process flight logs.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Logging {
    Off,
    /// On a `flight-log` thread of the autopilot's (`--log-thread`).
    Thread,
    /// In the autopilot's flight loop (the default).
    Inline,
}

/// One two-process flight; with `log` the flight log goes to a scratch directory.
async fn two_process(args: &Args, tag: &str, logging: Logging) -> Result<(Summary, u64)> {
    let log = logging != Logging::Off;
    let work_dir = scratch(tag);
    let opts = LaunchOptions {
        scenario: Some(args.scenario.clone()),
        log_dir: log.then(|| work_dir.join("logs")),
        autopilot_args: {
            let mut a: Vec<String> = Vec::new();
            if logging == Logging::Thread {
                a.push("--log-thread".into());
            }
            // Logger settings to compare (hidden autopilot flags), as for --batch-only.
            for (var, flag) in [
                ("SITL_BENCH_LEVEL", "--log-zstd-level"),
                ("SITL_BENCH_SLICE", "--log-slice-bytes"),
            ] {
                if let Ok(v) = std::env::var(var) {
                    a.push(format!("{flag}={v}"));
                }
            }
            a
        },
        data_dir: Some(work_dir.join("data")),
        ..LaunchOptions::headless(&args.vehicle, work_dir.clone(), sibling_binary_dir()?)
    };
    let s = launch(&opts, std::future::pending::<()>()).await?;
    let log_bytes = s
        .log_paths
        .iter()
        .filter_map(|p| std::fs::metadata(p).ok())
        .map(|m| m.len())
        .sum();
    let _ = std::fs::remove_dir_all(&work_dir);
    ensure!(
        s.outcome == "landed",
        "run {tag} ended {}: {}",
        s.outcome,
        s.message
    );
    ensure!(
        !log || s.log_path.is_some(),
        "run {tag} wrote no flight log"
    );
    Ok((s, log_bytes))
}

/// A scenario of about `minutes` of flight: take-off, laps of a 20 m square at 2 m, land.
fn long_scenario(minutes: f64) -> Scenario {
    let corner = |n: f64, e: f64| Leg::Hold {
        offset_ned_m: Vector3::new(n, e, -2.0),
        duration_s: 6.0,
    };
    let mut legs = vec![Leg::Takeoff { alt_m: 2.0 }];
    let laps = ((minutes * 60.0 - 20.0) / 24.0).ceil().max(1.0) as usize;
    for _ in 0..laps {
        legs.extend([
            corner(20.0, 0.0),
            corner(20.0, 20.0),
            corner(0.0, 20.0),
            corner(0.0, 0.0),
        ]);
    }
    legs.push(Leg::Land);
    Scenario {
        name: "laps",
        description: "laps of a 20 m square (benchmark)",
        legs,
    }
}

/// Flies `scenario` in one process; with `log_dir` the logger records it. (sim s, wall s).
fn batch_flight(
    vehicle: &str,
    scenario: Scenario,
    log_dir: Option<&Path>,
) -> Result<(f64, f64, Vec<PathBuf>)> {
    let doc = VehicleDoc::load(vehicle)?;
    let config = SimConfig::default();
    let start = Instant::now();
    let mut sim = Simulation::from_vehicle(&doc, config.clone())?;
    let mut ap = Autopilot::new(&doc, None, None, Some(config.home), Some(scenario))?;
    let logger = FlightLogger::with_config(log_dir.map(|d| {
        let mut c = FlightLogConfig::in_process(d, &doc.name);
        if let Some(b) = std::env::var("SITL_BENCH_SLICE")
            .ok()
            .and_then(|v| v.parse().ok())
        {
            c.recorder.compress_slice_bytes = b;
        }
        if let Some(l) = std::env::var("SITL_BENCH_LEVEL")
            .ok()
            .and_then(|v| v.parse().ok())
        {
            c.recorder.compression_level = l;
        }
        if let Ok(b) = std::env::var("SITL_BENCH_BACKGROUND") {
            c.background = b == "1";
        }
        c
    }));
    let mut obs = FlightObserver::new(&ap, logger);
    let mut frame_ns: Vec<u64> = Vec::with_capacity(1 << 20);
    while sim.time_s() < 3600.0 && ap.status() != FlightStatus::Landed {
        let f = sim.frame().clone();
        let input = StepInput {
            battery: f.battery.as_ref(),
            ..StepInput::with_truth(&f.sensors, f.gps.as_ref(), &f.truth)
        };
        let out = ap.step(&input);
        let t0 = Instant::now();
        obs.after_step(&mut ap, &input, &out);
        if obs.log.enabled() {
            frame_ns.push(t0.elapsed().as_nanos() as u64);
        }
        sim.advance(&out.command.motors);
    }
    let paths = obs.log.finish().iter().map(|l| l.path.clone()).collect();
    if !frame_ns.is_empty() {
        let n = frame_ns.len();
        let sum: u64 = frame_ns.iter().sum();
        if std::env::var_os("SITL_BENCH_FRAMES").is_some() {
            let mut idx: Vec<usize> = (0..n).collect();
            idx.sort_by_key(|&i| std::cmp::Reverse(frame_ns[i]));
            for &i in idx.iter().take(80) {
                eprint!("{}:{:.0} ", i, frame_ns[i] as f64 / 1e3);
            }
            eprintln!();
        }
        if std::env::var_os("SITL_BENCH_PHASES").is_some() {
            // Mean logger time by frame index modulo 50 (200 ms: the 25/10/5 Hz slots), with
            // the frames that compressed a slice (over 40 us) left out.
            let mut by = [(0u64, 0u64); 50];
            for (i, &x) in frame_ns.iter().enumerate().filter(|(_, &x)| x < 40_000) {
                by[i % 50].0 += x;
                by[i % 50].1 += 1;
            }
            for (k, (s, c)) in by.iter().enumerate() {
                eprint!("{k}:{:.1} ", *s as f64 / (*c).max(1) as f64 / 1e3);
            }
            eprintln!();
        }
        frame_ns.sort_unstable();
        let p = |q: f64| frame_ns[((n as f64 - 1.0) * q) as usize] as f64 / 1e3;
        let over = |us: f64| {
            frame_ns
                .iter()
                .filter(|&&x| x as f64 > us * 1e3)
                .map(|&x| x as f64 / 1e3 - us)
                .sum::<f64>()
                / n as f64
        };
        eprintln!(
            "logger per frame: mean {:.2} us, p50 {:.2}, p90 {:.2}, p99 {:.2}, p99.9 {:.2}, max {:.1} us; time beyond 10/20 us per frame: {:.2}/{:.2} us",
            sum as f64 / n as f64 / 1e3, p(0.5), p(0.9), p(0.99), p(0.999), p(1.0), over(10.0), over(20.0)
        );
    }
    Ok((sim.time_s(), start.elapsed().as_secs_f64(), paths))
}

/// Two-process runs of the scenario: each run's real-time factor.
async fn two_process_rtfs(args: &Args, tag: &str) -> Result<Vec<f64>> {
    let logging = if args.no_log {
        Logging::Off
    } else {
        Logging::Inline
    };
    let mut v = Vec::new();
    for i in 0..args.runs {
        let (s, _) = two_process(args, &format!("{tag}{i}"), logging).await?;
        v.push(s.real_time_factor);
    }
    Ok(v)
}

/// `--contention N`: the same runs quiet and beside N processes that each burn a core.
async fn contention(args: &Args, n: usize) -> Result<()> {
    println!(
        "sitl-bench --contention {n}: scenario {} on {}, two processes, --speed max, flight log {}, {} runs each, on {} cores",
        args.scenario,
        args.vehicle,
        if args.no_log { "off" } else { "on" },
        args.runs,
        std::thread::available_parallelism().map_or(1, |c| c.get())
    );
    let quiet = two_process_rtfs(args, "quiet").await?;
    let me = std::env::current_exe()?;
    let mut burners = (0..n)
        .map(|_| {
            std::process::Command::new(&me)
                .arg("--burn")
                .stdout(std::process::Stdio::null())
                .spawn()
        })
        .collect::<std::io::Result<Vec<_>>>()?;
    // Let the burners reach the run queue before measuring.
    std::thread::sleep(std::time::Duration::from_millis(300));
    let busy = two_process_rtfs(args, "busy").await;
    for b in &mut burners {
        let _ = b.kill();
        let _ = b.wait();
    }
    let busy = busy?;
    let list = |v: &[f64]| {
        v.iter()
            .map(|x| format!("{x:.0}"))
            .collect::<Vec<_>>()
            .join(", ")
    };
    println!(
        "  quiet:                     median {:.0}x ({})",
        median(quiet.clone()),
        list(&quiet)
    );
    println!(
        "  beside {n} busy process(es): median {:.0}x ({})",
        median(busy.clone()),
        list(&busy)
    );
    Ok(())
}

/// `--throughput N`: flights per minute of `sitl campaign` on the default mission.
fn throughput(n: u64) -> Result<()> {
    let sitl = sibling_binary_dir()?.join("sitl");
    let mission = tests::clients::repo_root().join("missions/examples/default.plan");
    let cores = std::thread::available_parallelism().map_or(1, |c| c.get());
    println!(
        "sitl-bench --throughput {n}: `sitl campaign` of the default mission, seeds 1..{n}, flight log on, {cores} cores"
    );
    let run = |tag: &str, extra: &[String]| -> Result<f64> {
        let out = scratch(&format!("throughput-{tag}"));
        let _ = std::fs::remove_dir_all(&out);
        let start = Instant::now();
        let o = std::process::Command::new(&sitl)
            .arg("campaign")
            .arg("--mission")
            .arg(&mission)
            .args(["--seeds", &format!("1..{n}"), "--keep-logs", "0"])
            .arg("--out")
            .arg(&out)
            .args(extra)
            .stdin(std::process::Stdio::null())
            .output()?;
        let wall = start.elapsed().as_secs_f64();
        let summary: serde_json::Value = std::fs::read_to_string(out.join("summary.json"))
            .ok()
            .and_then(|t| serde_json::from_str(&t).ok())
            .unwrap_or_default();
        let _ = std::fs::remove_dir_all(&out);
        ensure!(
            o.status.success() && summary["finished"].as_u64() == Some(n),
            "campaign {tag} failed: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        Ok(n as f64 / wall * 60.0)
    };
    let one = run("jobs1", &["--jobs".into(), "1".into()])?;
    println!("  local pool, 1 flight at a time:     {one:.0} flights per minute");
    let all = run("jobsN", &["--jobs".into(), cores.to_string()])?;
    println!("  local pool, {cores} flights at a time:     {all:.0} flights per minute");
    let slurm_up = std::process::Command::new("sinfo")
        .arg("-h")
        .output()
        .is_ok_and(|o| o.status.success());
    if slurm_up {
        let s = run(
            "slurm",
            &[
                "--slurm".into(),
                "--slurm-wait".into(),
                "--slurm-tasks".into(),
                cores.to_string(),
                "--jobs".into(),
                "1".into(),
            ],
        )?;
        println!(
            "  Slurm array, {cores} tasks (submission to merged result, scheduler latency included): {s:.0} flights per minute"
        );
    } else {
        println!("  Slurm: not measured (sinfo does not answer; start one with tests/slurm/cluster.sh and set SLURM_CONF)");
    }
    Ok(())
}

/// Burns a core until killed.
fn burn() -> ! {
    let mut x: u64 = 1;
    loop {
        x = std::hint::black_box(x.wrapping_mul(6364136223846793005).wrapping_add(1));
    }
}

async fn rtf(args: &Args) -> Result<()> {
    println!(
        "sitl-bench: scenario {} on {}, physics 1000 Hz RK4, lockstep exchange 250 Hz, flight log {}, {} runs each",
        args.scenario,
        args.vehicle,
        if args.no_log { "off" } else { "on" },
        args.runs
    );
    let mut two = Vec::new();
    for i in 0..args.runs {
        let logging = if args.no_log {
            Logging::Off
        } else {
            Logging::Inline
        };
        let (s, _) = two_process(args, &i.to_string(), logging).await?;
        println!(
            "  two-process run {}: {:.1} s simulated in {:.3} s wall = {:.0}x",
            i + 1,
            s.sim_time_s,
            s.wall_time_s,
            s.real_time_factor
        );
        two.push(s.real_time_factor);
    }
    let mut one = Vec::new();
    for i in 0..args.runs {
        let scenario = Scenario::builtin(&args.scenario).map_err(anyhow::Error::msg)?;
        let (sim_s, wall_s, _) = batch_flight(&args.vehicle, scenario, None)?;
        println!(
            "  in-process run {}: {sim_s:.1} s simulated in {wall_s:.4} s wall = {:.0}x",
            i + 1,
            sim_s / wall_s
        );
        one.push(sim_s / wall_s);
    }
    println!(
        "two-process lockstep over UDP (sitl --speed max): median {:.0}x real time",
        median(two)
    );
    println!(
        "one process, no sockets (batch):                   median {:.0}x real time",
        median(one)
    );
    Ok(())
}

/// The logger's cost per frame in one process: the same flight with and without it,
/// alternating, medians of `runs`.
fn in_process_cost(args: &Args) -> Result<()> {
    let dir = scratch("inproc");
    let (mut on, mut off) = (Vec::new(), Vec::new());
    let mut frames = 0.0;
    for _ in 0..args.runs {
        for log in [true, false] {
            let scenario = Scenario::builtin(&args.scenario).map_err(anyhow::Error::msg)?;
            let (sim_s, wall_s, _) =
                batch_flight(&args.vehicle, scenario, log.then_some(dir.as_path()))?;
            frames = sim_s * 250.0;
            if log {
                on.push(wall_s)
            } else {
                off.push(wall_s)
            }
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
    let (m_on, m_off) = (median(on), median(off));
    println!(
        "one process: flight {:.3} s wall with the logger, {:.3} s without: the logger costs {:.2} us per 250 Hz frame ({:+.0} % of the batch flight)",
        m_on,
        m_off,
        (m_on - m_off) / frames * 1e6,
        (m_on / m_off - 1.0) * 100.0
    );
    Ok(())
}

async fn log_compare(args: &Args) -> Result<()> {
    in_process_cost(args)?;
    if std::env::var_os("SITL_BENCH_IN_PROCESS_ONLY").is_some() {
        return Ok(());
    }
    println!(
        "sitl-bench --log-compare: scenario {} on {}, two processes, --speed max, {} runs each \
         with the flight log inline (the default), on a thread of its own (--log-thread) and \
         without, in turn",
        args.scenario, args.vehicle, args.runs
    );
    let (mut thread, mut inline, mut off, mut per_min) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let mut hashes = Vec::new();
    for i in 0..args.runs {
        for logging in [Logging::Inline, Logging::Thread, Logging::Off] {
            let (s, bytes) = two_process(args, &format!("{i}-{logging:?}"), logging).await?;
            hashes.push(s.truth_hash.clone());
            println!(
                "  run {} log {:7}: {:.1} s simulated in {:.3} s wall = {:.0}x{}",
                i + 1,
                format!("{logging:?}").to_lowercase(),
                s.sim_time_s,
                s.wall_time_s,
                s.real_time_factor,
                if logging == Logging::Off {
                    String::new()
                } else {
                    format!(
                        ", log {:.0} kB = {:.3} MB per flight minute",
                        bytes as f64 / 1e3,
                        bytes as f64 / 1e6 / (s.sim_time_s / 60.0)
                    )
                }
            );
            match logging {
                Logging::Inline => {
                    inline.push(s.real_time_factor);
                    per_min.push(bytes as f64 / 1e6 / (s.sim_time_s / 60.0));
                }
                Logging::Thread => thread.push(s.real_time_factor),
                Logging::Off => off.push(s.real_time_factor),
            }
        }
    }
    // The flight must not depend on its log: one truth hash for every run.
    ensure!(
        hashes.iter().all(|h| h.is_some() && *h == hashes[0]),
        "the truth hash differs between runs: {hashes:?}"
    );
    println!(
        "determinism: all {} flights (log inline, thread, off) have truth hash {}",
        hashes.len(),
        hashes[0].as_deref().unwrap_or("-")
    );
    // Each triple ran back to back, so its ratios are less exposed to the load changing.
    let ratio = |on: &[f64]| median(on.iter().zip(&off).map(|(a, b)| a / b - 1.0).collect());
    let m_off = median(off.clone());
    // On a shared machine load only ever slows a run down: the best runs are the closest to
    // an unloaded machine.
    let best = |v: &[f64]| v.iter().copied().fold(0.0, f64::max);
    println!(
        "best runs: log off {:.0}x, log inline {:.0}x ({:+.1} %), log on its thread {:.0}x ({:+.1} %)",
        best(&off),
        best(&inline),
        (best(&inline) / best(&off) - 1.0) * 100.0,
        best(&thread),
        (best(&thread) / best(&off) - 1.0) * 100.0
    );
    println!(
        "real-time factor: log off median {m_off:.0}x; log inline median {:.0}x ({:+.1} %, median of paired ratios {:+.1} %); log on its thread median {:.0}x ({:+.1} %, paired {:+.1} %)",
        median(inline.clone()),
        (median(inline.clone()) / m_off - 1.0) * 100.0,
        ratio(&inline) * 100.0,
        median(thread.clone()),
        (median(thread.clone()) / m_off - 1.0) * 100.0,
        ratio(&thread) * 100.0,
    );
    println!(
        "log size: median {:.3} MB per flight minute",
        median(per_min)
    );

    let dir = scratch("long");
    let scenario = long_scenario(args.review_minutes);
    let (sim_s, wall_s, paths) = batch_flight(&args.vehicle, scenario, Some(&dir))?;
    ensure!(
        paths.len() == 1,
        "the long flight wrote {} logs",
        paths.len()
    );
    let bytes = std::fs::metadata(&paths[0])?.len();
    println!(
        "long flight (one process, logger on): {:.1} min simulated in {wall_s:.2} s wall, log {:.2} MB = {:.3} MB per flight minute",
        sim_s / 60.0,
        bytes as f64 / 1e6,
        bytes as f64 / 1e6 / (sim_s / 60.0)
    );
    let mut times = Vec::new();
    for _ in 0..5 {
        let t = Instant::now();
        let r = autopilot::log::review(&paths[0])?;
        times.push(t.elapsed().as_secs_f64());
        ensure!(r.complete, "the long flight's log is not complete");
    }
    let t = Instant::now();
    let log = autopilot::log::load(&paths[0])?;
    let plots = autopilot::log::write_plots(&log, &dir.join("plots"))?;
    let plot_s = t.elapsed().as_secs_f64();
    println!(
        "review of the {:.1}-minute log: median {:.3} s of {:?} s; load + {} plots {:.2} s",
        sim_s / 60.0,
        median(times.clone()),
        times
            .iter()
            .map(|t| (t * 1000.0).round() / 1000.0)
            .collect::<Vec<_>>(),
        plots.len(),
        plot_s
    );
    if std::env::var_os("SITL_BENCH_KEEP_LOGS").is_some() {
        println!("kept {}", paths[0].display());
    } else {
        let _ = std::fs::remove_dir_all(&dir);
    }
    Ok(())
}

/// A fresh scratch directory `tag` whose `data/` presets NAV_WP_SWITCH and NAV_TRAJ_TYPE (the
/// autopilot's `--data-dir` reads `params.json` at start).
fn preset_nav_dir(tag: &str, fly_over: bool, min_jerk: bool) -> Result<PathBuf> {
    let dir = scratch(tag);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(dir.join("data"))?;
    std::fs::write(
        dir.join("data/params.json"),
        format!(
            "{{\"NAV_WP_SWITCH\": {}, \"NAV_TRAJ_TYPE\": {}}}",
            u8::from(fly_over),
            u8::from(min_jerk)
        ),
    )?;
    Ok(dir)
}

/// `sitl` (from `bin`) run in scratch directory `dir`: its data directory `dir/data`, work
/// directory `dir/work` and summary `dir/summary.json` (returned); the caller adds the flight.
fn sitl_in(bin: &Path, dir: &Path) -> (std::process::Command, PathBuf) {
    let summary = dir.join("summary.json");
    let mut cmd = std::process::Command::new(bin.join("sitl"));
    cmd.arg("--data-dir")
        .arg(dir.join("data"))
        .arg("--work-dir")
        .arg(dir.join("work"))
        .arg("--summary-json")
        .arg(&summary);
    (cmd, summary)
}

/// The summary `sitl` wrote to `summary`, or an error with what it said on stderr.
fn read_summary(summary: &Path, out: &std::process::Output) -> Result<serde_json::Value> {
    let text = std::fs::read_to_string(summary).map_err(|e| {
        anyhow::anyhow!(
            "sitl wrote no summary ({e}):\n{}",
            String::from_utf8_lossy(&out.stderr)
        )
    })?;
    Ok(serde_json::from_str(&text)?)
}

/// One `sitl --mission` flight with NAV_WP_SWITCH / NAV_TRAJ_TYPE preset; its summary and log.
fn nav_flight(args: &Args, plan: &Path, fly_over: bool, min_jerk: bool) -> Result<NavRow> {
    let tag = format!("nav-{}-{}", u8::from(fly_over), u8::from(min_jerk));
    let dir = preset_nav_dir(&tag, fly_over, min_jerk)?;
    let (mut cmd, summary) = sitl_in(&sibling_binary_dir()?, &dir);
    let out = cmd
        .arg("--mission")
        .arg(plan)
        .args(["--wind", &args.wind, "--vehicle", &args.vehicle, "--no-gcs"])
        .output()?;
    ensure!(
        out.status.success(),
        "sitl --mission failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let s: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&summary)?)?;
    let log_path = s["log_path"]
        .as_str()
        .ok_or_else(|| anyhow::anyhow!("no log_path in the summary"))?;
    let log = autopilot::log::review::load(Path::new(log_path))?;
    // Waypoint positions by seq (the items' events carry them).
    let wp: std::collections::BTreeMap<u32, Vector3<f64>> = log
        .mission_events
        .iter()
        .filter_map(|(_, e)| e.target_ned_m.map(|p| (e.seq, p.to_vector())))
        .collect();
    let (mut max_dz, mut overshoot) = (0.0f64, 0.0f64);
    for (_, c) in &log.cross_track {
        max_dz = max_dz.max(c.dz_m.abs());
        // Overshoot: on the leg after a turn, the excursion to the outside of that turn.
        let prev = wp.range(..c.from_seq).next_back().map(|(_, p)| *p);
        if let (Some(p0), Some(p1), Some(p2)) = (prev, wp.get(&c.from_seq), wp.get(&c.to_seq)) {
            let (a, b) = (p1 - p0, p2 - p1);
            let cross = a.x * b.y - a.y * b.x;
            if cross.abs() > 1e-6 {
                let outside = if cross > 0.0 { c.dz_m } else { -c.dz_m };
                overshoot = overshoot.max(outside);
            }
        }
    }
    let num = |k: &str| s[k].as_f64().unwrap_or(f64::NAN);
    let row = NavRow {
        switch: if fly_over { "fly-over" } else { "fly-by" },
        trajectory: if min_jerk {
            "minimum jerk"
        } else {
            "constant velocity"
        },
        mission_s: num("mission_time_s"),
        max_path_m: num("max_cross_track_m"),
        rms_path_m: num("rms_cross_track_m"),
        max_dz_m: max_dz,
        overshoot_m: overshoot.max(0.0),
        reached: format!(
            "{}/{}",
            s["waypoints_reached"].as_u64().unwrap_or(0),
            s["waypoints_total"].as_u64().unwrap_or(0)
        ),
    };
    let _ = std::fs::remove_dir_all(&dir);
    Ok(row)
}

#[derive(Debug)]
struct NavRow {
    switch: &'static str,
    trajectory: &'static str,
    mission_s: f64,
    max_path_m: f64,
    rms_path_m: f64,
    max_dz_m: f64,
    overshoot_m: f64,
    reached: String,
}

fn nav_compare(args: &Args) -> Result<()> {
    let plan = match &args.mission {
        Some(p) => p.clone(),
        None => Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../missions/examples/square-20m.plan")
            .canonicalize()?,
    };
    println!(
        "mission {} in wind {}, two processes, ES-EKF, seed 1 (path deviation: true position vs \
         the planned path at 250 Hz; raw dZ against the leg flown and overshoot, the excursion to \
         the outside of a turn on the leg after it, from the log at 10 Hz)",
        plan.display(),
        args.wind
    );
    println!(
        "| switch / trajectory | mission s | max path deviation m | RMS m | max raw dZ m | overshoot m | items reached |"
    );
    println!("|---|---|---|---|---|---|---|");
    for (fly_over, min_jerk) in [(false, false), (false, true), (true, false), (true, true)] {
        let r = nav_flight(args, &plan, fly_over, min_jerk)?;
        println!(
            "| {}, {} | {:.1} | {:.2} | {:.2} | {:.2} | {:.2} | {} |",
            r.switch,
            r.trajectory,
            r.mission_s,
            r.max_path_m,
            r.rms_path_m,
            r.max_dz_m,
            r.overshoot_m,
            r.reached
        );
    }
    Ok(())
}

/// One sweep flight's numbers (from its summary).
#[derive(Debug, Clone, Default)]
struct SweepFlight {
    landed: bool,
    est_m: f64,
    gps_m: f64,
    att_deg: f64,
    /// The fewest fusions of any kind within their gate, and that kind.
    pass: (f64, String),
    path_m: Option<f64>,
}

fn sweep_flight(
    bin: &Path,
    flight: &str,
    vehicle: &str,
    wind: &str,
    seed: u64,
) -> Result<SweepFlight> {
    let dir = scratch(&format!(
        "sweep-{vehicle}-{seed}-{}-{}",
        flight.replace('/', "_"),
        wind.replace(':', "_")
    ));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir)?;
    let (mut cmd, summary) = sitl_in(bin, &dir);
    if flight == "box" {
        cmd.args(["--scenario", "box"]);
    } else {
        let plan = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../missions/examples")
            .join(flight);
        cmd.arg("--mission").arg(plan.canonicalize()?);
    }
    cmd.args([
        "--vehicle",
        vehicle,
        "--wind",
        wind,
        "--seed",
        &seed.to_string(),
    ])
    .args(["--no-gcs", "--speed", "max", "--no-log"]);
    let out = cmd.output()?;
    let s = read_summary(&summary, &out)?;
    let _ = std::fs::remove_dir_all(&dir);
    let num = |k: &str| s[k].as_f64().unwrap_or(f64::NAN);
    let pass = s["innovation_pass_by_kind"]
        .as_object()
        .into_iter()
        .flatten()
        .filter_map(|(k, v)| Some((v.as_f64()?, k.clone())))
        .min_by(|a, b| a.0.total_cmp(&b.0))
        .unwrap_or((f64::NAN, "-".into()));
    Ok(SweepFlight {
        landed: s["outcome"] == "landed",
        est_m: num("est_rms_horizontal_m"),
        gps_m: num("gps_rms_horizontal_m"),
        att_deg: num("est_attitude_rms_deg"),
        pass,
        path_m: s["max_cross_track_m"].as_f64(),
    })
}

/// Two (or as many as there are cores) at a time.
fn parallelism(jobs: usize) -> usize {
    std::thread::available_parallelism()
        .map_or(2, |n| n.get())
        .min(jobs.max(1))
}

/// Runs `f` on every job, [`parallelism`] at a time, printing `[n/total] what` as each ends;
/// the results in the jobs' order, each with its job.
fn in_parallel<J: Sync + Send, R: Send>(
    jobs: Vec<J>,
    f: impl Fn(&J) -> (String, R) + Sync,
) -> Vec<(J, R)> {
    let total = jobs.len();
    let threads = parallelism(total);
    let queue = std::sync::Mutex::new(jobs.into_iter().enumerate());
    let results = std::sync::Mutex::new(Vec::new());
    let done = std::sync::atomic::AtomicUsize::new(0);
    std::thread::scope(|sc| {
        for _ in 0..threads {
            sc.spawn(|| loop {
                let Some((i, job)) = queue.lock().unwrap().next() else {
                    break;
                };
                let (what, r) = f(&job);
                let n = done.fetch_add(1, std::sync::atomic::Ordering::SeqCst) + 1;
                eprintln!("  [{n}/{total}] {what}");
                results.lock().unwrap().push((i, job, r));
            });
        }
    });
    let mut results = results.into_inner().unwrap();
    results.sort_by_key(|r| r.0);
    results.into_iter().map(|(_, j, r)| (j, r)).collect()
}

fn wind_sweep(args: &Args) -> Result<()> {
    let bin = sibling_binary_dir()?;
    let winds: Vec<&str> = args.sweep_winds.split(',').map(str::trim).collect();
    for w in &winds {
        simulator::params::Wind::parse(w).map_err(|e| anyhow::anyhow!("--sweep-winds: {e}"))?;
    }
    let vehicles: Vec<&str> = args.sweep_vehicles.split(',').map(str::trim).collect();
    let flights = ["box", "square-20m.plan", "survey-lawnmower.waypoints"];
    let mut jobs = Vec::new();
    for v in &vehicles {
        for f in flights {
            for w in &winds {
                for seed in 1..=args.sweep_seeds {
                    jobs.push((v.to_string(), f, w.to_string(), seed));
                }
            }
        }
    }
    eprintln!(
        "sitl-bench: wind sweep, {} flights, {} at a time",
        jobs.len(),
        parallelism(jobs.len())
    );
    let results: Vec<_> = in_parallel(jobs, |(v, f, w, seed)| {
        let r = sweep_flight(&bin, f, v, w, *seed);
        let said = match &r {
            Ok(x) if x.landed => "landed".to_string(),
            Ok(_) => "NOT landed".to_string(),
            Err(e) => format!("error: {e}"),
        };
        (format!("{v} {f} wind {w} seed {seed}: {said}"), r)
    });
    println!(
        "Wind sweep: `sitl --scenario box` or `--mission missions/examples/F` `--vehicle V --wind W \
         --seed 1..{} --no-gcs --speed max`, ES-EKF. Worst over the seeds; targets (issue 15): \
         estimator <= 0.5 m and <= 0.5x GPS, attitude <= 1 deg, >= 99 % of every kind's fusions \
         within the gate, missions within 1 m of the planned path (winds up to 5 m/s).",
        args.sweep_seeds
    );
    println!("| vehicle | flight | wind | landed | estimator RMS m | GPS RMS m | attitude RMS deg | fewest in gate | max path deviation m | targets |");
    println!("|---|---|---|---|---|---|---|---|---|---|");
    let mut misses = 0;
    for v in &vehicles {
        for f in flights {
            for w in &winds {
                let rows: Vec<&SweepFlight> = results
                    .iter()
                    .filter(|((rv, rf, rw, _), _)| rv == v && *rf == f && rw == w)
                    .filter_map(|(_, r)| r.as_ref().ok())
                    .collect();
                let n = rows.len();
                let max = |g: &dyn Fn(&SweepFlight) -> f64| {
                    rows.iter().map(|r| g(r)).fold(f64::NAN, f64::max)
                };
                let landed = rows.iter().filter(|r| r.landed).count();
                let est = max(&|r| r.est_m);
                let gps = rows.iter().map(|r| r.gps_m).fold(f64::NAN, f64::min);
                let att = max(&|r| r.att_deg);
                let pass = rows
                    .iter()
                    .map(|r| r.pass.clone())
                    .min_by(|a, b| a.0.total_cmp(&b.0))
                    .unwrap_or((f64::NAN, "-".into()));
                let path = rows
                    .iter()
                    .filter_map(|r| r.path_m)
                    .fold(f64::NAN, f64::max);
                let speed = simulator::params::Wind::parse(w).map_or(0.0, |x| x.speed_mps);
                // NaN (no such number: nothing flew) is a miss too.
                let within = |x: f64, limit: f64| x <= limit;
                let mut miss = Vec::new();
                if landed < args.sweep_seeds as usize {
                    miss.push("landing");
                }
                if !(within(est, 0.5) && within(est, 0.5 * gps)) {
                    miss.push("estimator");
                }
                if !within(att, 1.0) {
                    miss.push("attitude");
                }
                if !within(0.99, pass.0) {
                    miss.push("fusions");
                }
                if f != "box" && speed <= 5.0 && !within(path, 1.0) {
                    miss.push("path");
                }
                misses += usize::from(!miss.is_empty());
                println!(
                    "| {v} | {f} | {w} | {landed}/{n} | {est:.3} | {gps:.3} | {att:.2} | {:.2} % ({}) | {} | {} |",
                    pass.0 * 100.0,
                    pass.1,
                    if f == "box" { "-".to_string() } else { format!("{path:.2}") },
                    if miss.is_empty() { "met".to_string() } else { format!("**missed: {}**", miss.join(", ")) }
                );
            }
        }
    }
    let errors = results.iter().filter(|(_, r)| r.is_err()).count();
    println!("\n{misses} row(s) miss a target; {errors} flight(s) failed to run.");
    Ok(())
}

/// One random mission of `--mission-sweep` (seed `seed`): the QGC plan, and what it asks.
struct SweepMission {
    plan: serde_json::Value,
    waypoints: usize,
    speed_mps: f64,
    acceptance_m: f64,
    from_home: bool,
    wind_from_deg: u32,
}

fn sweep_mission(seed: u64) -> SweepMission {
    let mut rng = link::rng::Rng::new(0x5eed_0000 + seed);
    let mut pick = |lo: f64, hi: f64| lo + (hi - lo) * rng.uniform();
    let home = link::geo::Geodetic::new(47.397742, 8.545594, 488.0).expect("home");
    let frame = link::geo::LocalFrame::new(home);
    let n = 3 + (pick(0.0, 4.0) as usize).min(3);
    let speed = [2.0, 4.0, 6.0, 8.0, 10.0, 12.0][(pick(0.0, 6.0) as usize).min(5)];
    let radius = [0.0, 0.5, 1.0, 2.0, 3.0, 5.0][(pick(0.0, 6.0) as usize).min(5)];
    let from_home = pick(0.0, 1.0) < 0.5;
    let wind_from_deg = pick(0.0, 360.0) as u32 % 360;
    let item = |seq: usize, command: u32, frame: u32, params: serde_json::Value| {
        serde_json::json!({"autoContinue": true, "command": command, "doJumpId": seq,
            "frame": frame, "params": params, "type": "SimpleItem"})
    };
    let climb = pick(5.0, 15.0);
    let mut items = vec![
        item(
            1,
            22,
            3,
            serde_json::json!([0, 0, 0, null, home.lat_deg, home.lon_deg, climb]),
        ),
        item(2, 178, 2, serde_json::json!([1, speed, -1, 0, 0, 0, 0])),
    ];
    let (mut north, mut east) = if from_home {
        (0.0, 0.0)
    } else {
        (pick(-40.0, 40.0), pick(-40.0, 40.0))
    };
    for k in 0..n {
        if k == 0 && from_home {
            (north, east) = (pick(-40.0, 40.0), pick(-40.0, 40.0));
        } else if k > 0 {
            let (bearing, length) = (pick(0.0, std::f64::consts::TAU), pick(10.0, 50.0));
            north += length * bearing.cos();
            east += length * bearing.sin();
        }
        let alt = pick(5.0, 20.0);
        let g = frame.to_geodetic(&Vector3::new(north, east, 0.0));
        items.push(item(
            3 + k,
            16,
            3,
            serde_json::json!([0, radius, 0, null, g.lat_deg, g.lon_deg, alt]),
        ));
    }
    items.push(item(3 + n, 20, 2, serde_json::json!([0, 0, 0, 0, 0, 0, 0])));
    let plan = serde_json::json!({"fileType": "Plan", "groundStation": "sitl-bench", "version": 1,
        "geoFence": {"circles": [], "polygons": [], "version": 2},
        "rallyPoints": {"points": [], "version": 2},
        "mission": {"cruiseSpeed": 15, "firmwareType": 12, "globalPlanAltitudeMode": 1,
            "hoverSpeed": 5, "items": items,
            "plannedHomePosition": [home.lat_deg, home.lon_deg, home.alt_amsl_m],
            "vehicleType": 2, "version": 2}});
    SweepMission {
        plan,
        waypoints: n,
        speed_mps: speed,
        acceptance_m: radius,
        from_home,
        wind_from_deg,
    }
}

/// What one `--mission-sweep` flight gave: (landed with every item reached, max and RMS
/// deviation from the planned path, and the flight's directory, kept (mission, parameters,
/// summary) when it missed the 1 m target so that it can be flown again).
fn mission_sweep_flight(
    bin: &Path,
    args: &Args,
    seed: u64,
    fly_over: bool,
    min_jerk: bool,
) -> Result<(bool, f64, f64, Option<PathBuf>)> {
    let m = sweep_mission(seed);
    let (speed, gust) = args
        .mission_wind
        .split_once(':')
        .ok_or_else(|| anyhow::anyhow!("--mission-wind: SPEED:GUST_SIGMA"))?;
    let wind = format!("{speed}:{}:{gust}", m.wind_from_deg);
    let tag = format!("msweep-{seed}-{}{}", u8::from(fly_over), u8::from(min_jerk));
    let dir = preset_nav_dir(&tag, fly_over, min_jerk)?;
    let plan = dir.join("mission.plan");
    std::fs::write(&plan, serde_json::to_string_pretty(&m.plan)?)?;
    let (mut cmd, summary) = sitl_in(bin, &dir);
    let out = cmd
        .arg("--mission")
        .arg(&plan)
        .args(["--wind", &wind, "--seed", &seed.to_string()])
        .args(["--vehicle", &args.vehicle])
        .args(["--no-gcs", "--speed", "max", "--no-log"])
        .output()?;
    let s = read_summary(&summary, &out)?;
    let all = s["outcome"] == "landed" && s["waypoints_reached"] == s["waypoints_total"];
    let num = |k: &str| s[k].as_f64().unwrap_or(f64::NAN);
    let max = num("max_cross_track_m");
    let kept = if all && max <= 1.0 {
        let _ = std::fs::remove_dir_all(&dir);
        None
    } else {
        let _ = std::fs::remove_dir_all(dir.join("work"));
        Some(dir)
    };
    Ok((all, max, num("rms_cross_track_m"), kept))
}

fn mission_sweep(args: &Args) -> Result<()> {
    let bin = sibling_binary_dir()?;
    let combos = [(false, false), (true, false), (false, true), (true, true)];
    let jobs: Vec<(u64, bool, bool)> = (1..=args.mission_seeds)
        .flat_map(|seed| combos.iter().map(move |&(o, j)| (seed, o, j)))
        .collect();
    eprintln!(
        "sitl-bench: mission sweep, {} flights, {} at a time",
        jobs.len(),
        parallelism(jobs.len())
    );
    let name = |o: bool, j: bool| {
        format!(
            "{} / {}",
            if o { "fly-over" } else { "fly-by" },
            if j {
                "minimum jerk"
            } else {
                "constant velocity"
            }
        )
    };
    let results = in_parallel(jobs, |&(seed, o, j)| {
        let r = mission_sweep_flight(&bin, args, seed, o, j);
        let said = match &r {
            Ok((true, max, _, _)) => format!("max {max:.2} m"),
            Ok((false, _, _, _)) => "NOT landed with every item".to_string(),
            Err(e) => format!("error: {e}"),
        };
        (format!("mission {seed} {}: {said}", name(o, j)), r)
    });
    println!(
        "Mission sweep: {} random missions (`sitl-bench --mission-sweep`: 3-6 waypoints, legs \
         10-50 m, 5-20 m up, from home or not, acceptance radius 0-5 m, DO_CHANGE_SPEED 2-12 \
         m/s), `sitl --mission M --vehicle {} --wind {}:FROM:{} --seed N --no-gcs --speed max`, \
         the wind's direction drawn per mission. Deviation: the true position's distance from \
         the planned path (README, \"The planned path\"); target (issue 15): within 1 m.",
        args.mission_seeds,
        args.vehicle,
        args.mission_wind.split(':').next().unwrap_or("?"),
        args.mission_wind.split(':').nth(1).unwrap_or("?"),
    );
    println!("| switch / trajectory | flown | landed, every item | max deviation m | median of the maxima m | over 1 m |");
    println!("|---|---|---|---|---|---|");
    for &(o, j) in &combos {
        let rows: Vec<(bool, f64, f64)> = results
            .iter()
            .filter(|((_, ro, rj), _)| (*ro, *rj) == (o, j))
            .filter_map(|(_, r)| r.as_ref().ok().map(|r| (r.0, r.1, r.2)))
            .collect();
        let mut maxima: Vec<f64> = rows.iter().map(|r| r.1).collect();
        maxima.sort_by(f64::total_cmp);
        println!(
            "| {} | {} | {} | {:.2} | {:.2} | {} |",
            name(o, j),
            rows.len(),
            rows.iter().filter(|r| r.0).count(),
            maxima.last().copied().unwrap_or(f64::NAN),
            maxima.get(maxima.len() / 2).copied().unwrap_or(f64::NAN),
            maxima.iter().filter(|&&m| m.is_nan() || m > 1.0).count(),
        );
    }
    println!("\nOver 1 m (or not landed with every item):");
    for ((seed, o, j), r) in &results {
        let m = sweep_mission(*seed);
        let show = match r {
            Ok((true, max, _, _)) if *max <= 1.0 => continue,
            Ok((all, max, rms, kept)) => format!(
                "max {max:.2} m, RMS {rms:.2} m{}{}",
                if *all {
                    ""
                } else {
                    ", NOT landed with every item"
                },
                kept.as_ref().map_or(String::new(), |d| format!(
                    " (kept in {}: `mission.plan`, the parameters in `data/`, `summary.json`)",
                    d.display()
                ))
            ),
            Err(e) => format!("error: {e}"),
        };
        println!(
            "* mission {seed}, {}: {} waypoints, {} m/s, radius {} m, {}, wind from {} deg: {show}",
            name(*o, *j),
            m.waypoints,
            m.speed_mps,
            m.acceptance_m,
            if m.from_home {
                "first leg from home"
            } else {
                "first waypoint away from home"
            },
            m.wind_from_deg
        );
    }
    Ok(())
}

#[tokio::main(flavor = "current_thread")]
async fn main() -> Result<()> {
    let args = Args::parse();
    if args.burn {
        burn();
    }
    if let Some(n) = args.contention {
        return contention(&args, n).await;
    }
    if let Some(n) = args.throughput {
        return throughput(n);
    }
    if args.wind_sweep {
        return wind_sweep(&args);
    }
    if args.mission_sweep {
        return mission_sweep(&args);
    }
    if args.nav_compare {
        return nav_compare(&args);
    }
    if let Some(mode) = &args.batch_only {
        let dir = scratch("batch-only");
        let scenario = Scenario::builtin(&args.scenario).map_err(anyhow::Error::msg)?;
        let log = (mode == "log").then_some(dir.as_path());
        let (sim_s, wall_s, paths) = batch_flight(&args.vehicle, scenario, log)?;
        println!("{sim_s:.1} s simulated in {wall_s:.3} s wall ({mode})");
        if std::env::var_os("SITL_BENCH_KEEP_LOGS").is_some() {
            for p in &paths {
                println!("kept {}", p.display());
            }
        } else {
            let _ = std::fs::remove_dir_all(&dir);
        }
        return Ok(());
    }
    if args.log_compare {
        log_compare(&args).await
    } else {
        rtf(&args).await
    }
}
