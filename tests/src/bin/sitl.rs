//! `sitl`: runs the simulator and the autopilot as two processes and reports the flight.

use std::path::PathBuf;

use anyhow::{bail, Result};
use clap::Parser;
use tests::{launch, sibling_binary_dir, LaunchOptions, Summary};

/// Software-in-the-loop quadrotor: starts `simulator` and `autopilot` as separate processes
/// talking MAVLink (PX4's HIL messages) over UDP in lockstep, flies, and summarises the flight.
///
/// Exit code: 0 landed, 2 crashed, 3 timeout, 4 aborted, 1 error.
#[derive(Debug, Parser)]
#[command(
    version,
    after_help = "Examples:\n  sitl --scenario hover\n  sitl --scenario box --log-dir logs/    (prints the log's path for `autopilot review`)\n  sitl --scenario box --vehicle qball-x4 --controller se3 --summary-json out/box.json\n  sitl --scenario hover --wind 5:270:1 --speed 1\n\nScenarios: hover (take off to 2 m, hold 10 s, land), step-z and step-xy (1 m steps),\nbox (a 3 m square). Vehicles: x500 (default), qball-x4, crazyflie, or a vehicle file."
)]
struct Args {
    /// Bring-up scenario: hover, step-z, step-xy, box. Without one, both processes run and the
    /// vehicle waits on the ground until Ctrl-C.
    #[arg(long)]
    scenario: Option<String>,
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
    #[arg(long, default_value = "47.397742,8.545594,488")]
    home: String,
    /// Wind SPEED[:FROM_DEG[:GUST_SIGMA]] (m/s, degrees the wind blows from, m/s).
    #[arg(long, default_value = "0")]
    wind: String,
    /// Inject a simulator fault KIND@SECONDS (repeatable): motor1-off..motor4-off, gps-off,
    /// gps-on.
    #[arg(long)]
    fault: Vec<String>,
    /// Simulated-seconds limit of the flight (outcome "timeout").
    #[arg(long, default_value_t = 300.0)]
    timeout: f64,
    /// Write the summary as JSON here.
    #[arg(long)]
    summary_json: Option<PathBuf>,
    /// Directory for the processes' own reports (default: a per-run folder under the system
    /// temporary directory, removed at the end).
    #[arg(long)]
    work_dir: Option<PathBuf>,
    /// Directory of the autopilot's flight logs (MCAP, one per flight). Default: `logs/` in
    /// --work-dir when that is given, else the autopilot's default ($XDG_STATE_HOME/autopilot/logs,
    /// else ~/.local/state/autopilot/logs).
    #[arg(long, value_name = "DIR")]
    log_dir: Option<PathBuf>,
    /// Record no flight log.
    #[arg(long, conflicts_with = "log_dir")]
    no_log: bool,
}

#[tokio::main(flavor = "current_thread")]
async fn main() {
    match real_main().await {
        Ok(code) => std::process::exit(code),
        Err(e) => {
            eprintln!("sitl: error: {e:#}");
            std::process::exit(1);
        }
    }
}

async fn real_main() -> Result<i32> {
    let args = Args::parse();
    if let Some(s) = &args.scenario {
        if let Err(e) = missions::scenario::Scenario::builtin(s) {
            bail!(e);
        }
    }
    if !(args.timeout.is_finite() && args.timeout > 0.0) {
        bail!("--timeout must be a positive number of seconds");
    }
    let speed = args.speed.clone().unwrap_or_else(|| {
        if args.scenario.is_some() {
            "max".into()
        } else {
            "1".into()
        }
    });
    let work_dir = args
        .work_dir
        .clone()
        .unwrap_or_else(|| std::env::temp_dir().join(format!("sitl-{}", std::process::id())));
    let log_dir = (!args.no_log).then(|| {
        args.log_dir
            .clone()
            .unwrap_or_else(|| match &args.work_dir {
                Some(w) => w.join("logs"),
                None => autopilot::log::default_log_dir(),
            })
    });
    let opts = LaunchOptions {
        scenario: args.scenario.clone(),
        vehicle: args.vehicle.clone(),
        controller: args.controller.clone(),
        state_source: args.state_source.clone(),
        speed,
        seed: args.seed,
        home: args.home.clone(),
        wind: args.wind.clone(),
        faults: args.fault.clone(),
        timeout_s: args.timeout,
        work_dir,
        bin_dir: sibling_binary_dir()?,
        log_dir,
        autopilot_args: vec![],
    };
    let interrupt = async {
        let _ = tokio::signal::ctrl_c().await;
        eprintln!("sitl: interrupted; stopping both processes");
    };
    let summary = launch(&opts, interrupt).await?;
    print_summary(&summary);
    if let Some(path) = &args.summary_json {
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir)?;
        }
        std::fs::write(path, serde_json::to_string_pretty(&summary)?)?;
        eprintln!("sitl: summary written to {}", path.display());
    }
    if args.work_dir.is_none() {
        let _ = std::fs::remove_dir_all(&opts.work_dir);
    }
    Ok(summary.exit_code())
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
        eprintln!(
            "  estimate vs truth  horizontal {h:.3} m, vertical {v:.3} m rms (raw GPS {g:.3} m), attitude {a:.2} deg"
        );
    }
    if let Some(p) = s.innovation_pass_fraction {
        eprintln!(
            "  innovations        test ratio < 1 in {:.2} % of fusions",
            p * 100.0
        );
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
