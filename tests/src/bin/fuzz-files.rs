//! `fuzz-files`: the file parsers fuzzed ([`tests::file_fuzz`]): mutations of the repository's
//! plans, waypoint files, worlds and vehicles, and of a flight log (`--log`), each parsed and
//! used as the tools do. Prints the counts per kind; exits 1 on any panic (the inputs that
//! panicked are kept in `--scratch`) or a refusal without a message.

use std::path::PathBuf;
use std::time::Instant;

use clap::Parser;
use tests::file_fuzz::{run, Kind, Stats};

#[derive(Debug, Parser)]
#[command(
    about = "Fuzz the plan, waypoint, world, vehicle and MCAP readers with mutated real files"
)]
struct Args {
    /// Mutations of each seed file.
    #[arg(long, default_value_t = 10_000)]
    count: u64,
    /// Seed of the mutations.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// A flight log (MCAP) to mutate into `autopilot review` (none: MCAP is not fuzzed).
    #[arg(long)]
    log: Option<PathBuf>,
    /// Mutations of the flight log (review reads the whole file: slower per input).
    #[arg(long, default_value_t = 500)]
    log_count: u64,
    /// Where temporary inputs and any that panicked go.
    #[arg(long, default_value = "out/fuzz-files")]
    scratch: PathBuf,
}

fn main() -> anyhow::Result<()> {
    let a = Args::parse();
    std::fs::create_dir_all(&a.scratch)?;
    let root = tests::clients::repo_root();
    let files = |dir: &str, ext: &str| -> Vec<PathBuf> {
        let mut v: Vec<PathBuf> = std::fs::read_dir(root.join(dir))
            .map(|d| d.flatten().map(|e| e.path()).collect())
            .unwrap_or_default();
        v.retain(|p| p.extension().is_some_and(|e| e == ext));
        v.sort();
        v
    };
    let mut sets: Vec<(Kind, Vec<PathBuf>, u64)> = vec![
        (Kind::Plan, files("missions/examples", "plan"), a.count),
        (Kind::Wpl, files("missions/examples", "waypoints"), a.count),
        (
            Kind::World,
            [
                files("missions/worlds", "json"),
                files("missions/worlds/course", "json"),
            ]
            .concat(),
            a.count,
        ),
        (Kind::Vehicle, files("link/vehicles", "toml"), a.count),
    ];
    if let Some(l) = &a.log {
        sets.push((Kind::Mcap, vec![l.clone()], a.log_count));
    }
    // Panics are caught and counted: keep their default report off the terminal.
    std::panic::set_hook(Box::new(|_| {}));
    let mut total = Stats::default();
    let mut failed = false;
    for (kind, seeds, count) in sets {
        let t0 = Instant::now();
        let mut k = Stats::default();
        for (i, f) in seeds.iter().enumerate() {
            k.add(&run(kind, f, a.seed + i as u64, count, &a.scratch));
        }
        println!(
            "fuzz-files: {:8} {} files, {} inputs: {} accepted, {} refused, {} panics, {} silent refusals ({:.1} s)",
            kind.name(),
            seeds.len(),
            k.inputs,
            k.accepted,
            k.refused,
            k.panics.len(),
            k.silent_refusals,
            t0.elapsed().as_secs_f64()
        );
        for p in &k.panics {
            println!("  panic: {p}");
        }
        failed |= !k.panics.is_empty() || k.silent_refusals > 0;
        total.add(&k);
    }
    println!(
        "fuzz-files: {} inputs, {} panics, {} silent refusals",
        total.inputs,
        total.panics.len(),
        total.silent_refusals
    );
    std::process::exit(i32::from(failed));
}
