//! `qball-paper`: seed 1's section IV replayed (see `autopilot::navigation::paper`): prints the
//! table and writes the figures.

use std::path::PathBuf;

use anyhow::{Context, Result};
use autopilot::navigation::paper::{self, PaperOptions};
use autopilot::navigation::switching::WaypointSwitch;
use clap::Parser;

/// Seed 1 (Qball-X4 study) section IV: A(0,0) B(4000,2000) C(0,4000) m from (0,-1000), T = 0.02 s,
/// at 75 and 100 m/s, fly-by and fly-over, dead reckoning without noise and the linear Kalman
/// filter with noisy x/y fixes.
#[derive(Debug, Parser)]
#[command(
    version,
    after_help = "Example:\n  qball-paper --seed 1 --out out/qball-paper"
)]
struct Args {
    /// Seed of the position noise.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Directory for the PNG figures (alias --log-dir); none: no figures.
    #[arg(long, alias = "log-dir")]
    out: Option<PathBuf>,
    /// Speeds, m/s.
    #[arg(long, value_delimiter = ',', default_values_t = [75.0, 100.0])]
    speeds: Vec<f64>,
    /// Switching strategies: fly-by, fly-over.
    #[arg(long, value_delimiter = ',', default_values_t = [WaypointSwitch::FlyBy, WaypointSwitch::FlyOver])]
    switching: Vec<WaypointSwitch>,
    /// Position noise per axis, m.
    #[arg(long, default_value_t = 30.0)]
    noise_sigma: f64,
    /// Acceptance radius, m.
    #[arg(long, default_value_t = 100.0)]
    acceptance_radius: f64,
}

fn main() -> Result<()> {
    let args = Args::parse();
    let opts = PaperOptions {
        seed: args.seed,
        out_dir: args.out,
        speeds_mps: args.speeds,
        strategies: args.switching,
        noise_sigma_m: args.noise_sigma,
        acceptance_radius_m: args.acceptance_radius,
        ..PaperOptions::default()
    };
    let report = paper::run(&opts).context("seed 1 replay")?;
    print!("{}", report.table());
    for f in &report.figures {
        println!("wrote {}", f.display());
    }
    Ok(())
}
