//! `sitl-bench`: prints the real-time factor of SITL flights, as BENCHMARKS.md asks: the whole
//! flight from process start to exit, median of several runs, configuration stated.
//!
//! * two-process lockstep over UDP (the `sitl` launcher's path), `--speed max`;
//! * the same flight in one process (pure simulator + pure autopilot, no sockets).

use std::time::Instant;

use anyhow::Result;
use autopilot::core::{Autopilot, FlightStatus, StepInput};
use clap::Parser;
use link::airframe::VehicleDoc;
use missions::scenario::Scenario;
use simulator::{SimConfig, Simulation};
use tests::{launch, sibling_binary_dir, LaunchOptions};

/// Measures the real-time factor of the two-process lockstep and of the in-process batch flight.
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
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn batch_flight(vehicle: &str, scenario: &str) -> Result<(f64, f64)> {
    let doc = VehicleDoc::load(vehicle)?;
    let config = SimConfig::default();
    let start = Instant::now();
    let mut sim = Simulation::from_vehicle(&doc, config.clone())?;
    let mut ap = Autopilot::new(
        &doc,
        None,
        None,
        Some(config.home),
        Some(Scenario::builtin(scenario).map_err(anyhow::Error::msg)?),
    )?;
    while sim.time_s() < 300.0 && ap.status() != FlightStatus::Landed {
        let f = sim.frame().clone();
        let out = ap.step(&StepInput {
            sensors: &f.sensors,
            gps: f.gps.as_ref(),
            truth: Some(&f.truth),
        });
        sim.advance(&out.command.motors);
    }
    Ok((sim.time_s(), start.elapsed().as_secs_f64()))
}

#[tokio::main(flavor = "current_thread")]
async fn main() -> Result<()> {
    let args = Args::parse();
    println!(
        "sitl-bench: scenario {} on {}, physics 1000 Hz RK4, lockstep exchange 250 Hz, {} runs each",
        args.scenario, args.vehicle, args.runs
    );
    let mut two = Vec::new();
    for i in 0..args.runs {
        let opts = LaunchOptions {
            scenario: Some(args.scenario.clone()),
            vehicle: args.vehicle.clone(),
            controller: None,
            state_source: None,
            speed: "max".into(),
            seed: 1,
            home: "47.397742,8.545594,488".into(),
            wind: "0".into(),
            faults: vec![],
            timeout_s: 300.0,
            work_dir: std::env::temp_dir().join(format!("sitl-bench-{}-{i}", std::process::id())),
            bin_dir: sibling_binary_dir()?,
            gcs: Some(vec![]),
            data_dir: None,
        };
        let s = launch(&opts, std::future::pending::<()>()).await?;
        let _ = std::fs::remove_dir_all(&opts.work_dir);
        anyhow::ensure!(
            s.outcome == "landed",
            "run {i} ended {}: {}",
            s.outcome,
            s.message
        );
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
        let (sim_s, wall_s) = batch_flight(&args.vehicle, &args.scenario)?;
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
