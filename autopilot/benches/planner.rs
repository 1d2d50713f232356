//! Criterion benchmarks of the global planner on seed 2's course maps (`../shared/worlds/`;
//! BENCHMARKS.md: A* with inflation <= 5 ms at 0.25 m and <= 50 ms at 0.1 m voxels).
//!
//! `cargo bench -p autopilot --bench planner`
//!
//! For each map and resolution (margin 0.2 m, epsilon 0.1 m, seed 2's constant-velocity
//! values), from the map's `start` to its `goal`:
//!
//! * `build`: the inflated occupancy grid from the parsed world;
//! * `plan`: A* and RDP (with the line-of-sight shortcut) on the built grid;
//! * `total`: both, what a first plan on a new map costs;
//! * `dijkstra`: the plan with Dijkstra instead of A*, for comparison.
//!
//! Before the timings it prints, per case, the grid's size and memory, the nodes A* and
//! Dijkstra expand, the waypoints and the path length. The trajectory check is not timed here
//! (it depends on the follower's parameters).

use std::hint::black_box;
use std::path::Path;
use std::time::Duration;

use autopilot::navigation::planning::{plan, Algorithm, KnownMap, OccupancyGrid, PlanParams};
use criterion::{criterion_group, criterion_main, Criterion};
use missions::world::World;

const MAPS: [&str; 4] = ["maze", "over_under", "window", "forest"];
const RESOLUTIONS_M: [f64; 2] = [0.25, 0.1];

fn world(name: &str) -> World {
    let p = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../missions/worlds/course")
        .join(format!("{name}.json"));
    World::load(&p).unwrap_or_else(|e| panic!("{e}"))
}

fn params(resolution_m: f64, algorithm: Algorithm) -> PlanParams {
    PlanParams {
        resolution_m,
        algorithm,
        ..PlanParams::default()
    }
}

fn bench(c: &mut Criterion) {
    println!(
        "{:<11} {:>5} {:>15} {:>9} {:>8} {:>9} {:>10} {:>9} {:>9}",
        "map",
        "res m",
        "voxels",
        "occupied",
        "grid B",
        "A* nodes",
        "Dijkstra",
        "waypoints",
        "length m"
    );
    for name in MAPS {
        let w = world(name);
        let map = KnownMap::from_world(&w);
        let (from, to) = (w.start_ned_m.unwrap(), w.goal_ned_m.unwrap());
        for res in RESOLUTIONS_M {
            let grid = OccupancyGrid::build(&map, res, 0.2).unwrap();
            let a = plan(&grid, from, to, &params(res, Algorithm::AStar)).unwrap();
            let d = plan(&grid, from, to, &params(res, Algorithm::Dijkstra)).unwrap();
            let [nx, ny, nz] = grid.dims();
            println!(
                "{name:<11} {res:>5} {:>15} {:>9} {:>8} {:>9} {:>10} {:>9} {:>9.2}",
                format!("{nx}x{ny}x{nz}"),
                grid.occupied_count(),
                grid.memory_bytes(),
                a.nodes_expanded,
                d.nodes_expanded,
                a.waypoints_ned_m.len(),
                a.length_m
            );
        }
    }

    let mut g = c.benchmark_group("planner");
    g.warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(2))
        .sample_size(20);
    for name in MAPS {
        let w = world(name);
        let map = KnownMap::from_world(&w);
        let (from, to) = (w.start_ned_m.unwrap(), w.goal_ned_m.unwrap());
        for res in RESOLUTIONS_M {
            let a_star = params(res, Algorithm::AStar);
            let grid = OccupancyGrid::build(&map, res, a_star.margin_m).unwrap();
            g.bench_function(format!("{name}/{res}/build"), |b| {
                b.iter(|| OccupancyGrid::build(black_box(&map), res, 0.2).unwrap())
            });
            g.bench_function(format!("{name}/{res}/plan"), |b| {
                b.iter(|| plan(black_box(&grid), from, to, &a_star).unwrap())
            });
            g.bench_function(format!("{name}/{res}/total"), |b| {
                b.iter(|| {
                    let grid = OccupancyGrid::build(black_box(&map), res, 0.2).unwrap();
                    plan(&grid, from, to, &a_star).unwrap()
                })
            });
            let dijkstra = params(res, Algorithm::Dijkstra);
            g.bench_function(format!("{name}/{res}/dijkstra"), |b| {
                b.iter(|| plan(black_box(&grid), from, to, &dijkstra).unwrap())
            });
        }
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
