//! Fly-by vs fly-over x constant-velocity vs minimum-jerk on the 20 m square at 5 m/s with a
//! 5 m/s wind, in one process (see `square.rs` for the flight and the metrics). Prints a table.
//!
//! `cargo run --release -p autopilot --example nav_bench -- [--wind 5:270] [--radius 1]
//!  [--vehicle x500] [--controller cascade|se3] [--eskf] [--seed 1]`

mod square;

use anyhow::{Context, Result};
use autopilot::control::ControllerKind;
use autopilot::navigation::guidance::TrajectoryKind;
use autopilot::navigation::switching::WaypointSwitch;
use clap::Parser;
use simulator::Wind;

use square::{fly_square, SquareOptions};

#[derive(Debug, Parser)]
struct Args {
    #[arg(long, default_value = "x500")]
    vehicle: String,
    #[arg(long)]
    controller: Option<ControllerKind>,
    /// SPEED[:FROM_DEG[:GUST_SIGMA]], m/s and degrees.
    #[arg(long, default_value = "5:270")]
    wind: String,
    /// Acceptance radius of every waypoint, m.
    #[arg(long, default_value_t = 1.0)]
    radius: f64,
    #[arg(long, default_value_t = 5.0)]
    speed: f64,
    #[arg(long, default_value_t = 20.0)]
    side: f64,
    /// Fly on the ES-EKF instead of the truth.
    #[arg(long)]
    eskf: bool,
    #[arg(long, default_value_t = 1)]
    seed: u64,
}

fn main() -> Result<()> {
    let a = Args::parse();
    let wind = Wind::parse(&a.wind).map_err(anyhow::Error::msg)?;
    println!(
        "{} m square at {} m/s, wind {}, acceptance radius {} m, {} {}, state {}",
        a.side,
        a.speed,
        a.wind,
        a.radius,
        a.vehicle,
        a.controller
            .map_or("(vehicle default controller)".to_string(), |c| c
                .to_string()),
        if a.eskf { "ES-EKF" } else { "truth" }
    );
    println!(
        "{:>9} {:>17} | {:>6} | {:>7} {:>6} {:>8} | {:>8} | {:>9} | {:>7} {:>6} | {:>8}",
        "switch",
        "trajectory",
        "time s",
        "max|dZ|",
        "rmsdZ",
        "mid|dZ|",
        "path dev",
        "overshoot",
        "reached",
        "in rad",
        "wall s"
    );
    for switching in WaypointSwitch::ALL {
        for trajectory in TrajectoryKind::ALL {
            let o = SquareOptions {
                vehicle: a.vehicle.clone(),
                controller: a.controller,
                switching,
                trajectory,
                wind,
                seed: a.seed,
                side_m: a.side,
                speed_mps: a.speed,
                acceptance_radius_m: a.radius,
                eskf: a.eskf,
                ..SquareOptions::default()
            };
            let r = fly_square(&o)
                .map_err(anyhow::Error::msg)
                .context("square flight")?;
            println!(
                "{:>9} {:>17} | {:>6} | {:>7.2} {:>6.2} {:>8.2} | {:>8.2} | {:>9.2} | {:>4}/{:<2} {:>4}/{:<1} | {:>8.2}{}",
                switching.name(),
                trajectory.name(),
                r.time_s.map_or("-".to_string(), |t| format!("{t:.1}")),
                r.max_dz_m,
                r.rms_dz_m,
                r.max_dz_mid_m,
                r.max_path_dev_m,
                r.overshoot_m.iter().copied().fold(0.0, f64::max),
                r.reached,
                r.total,
                r.within_radius,
                r.total,
                r.wall_s,
                if r.crashed { "  CRASHED" } else { "" }
            );
        }
    }
    Ok(())
}
