//! Criterion benchmarks of the online replanning (`navigation::planning::explore`) on seed 2's
//! course maps (`missions/worlds/course/`), with the stock parameters
//! (`RouteParams::default().explore(0.1)`: the CrazyFlie's 0.1 m body, 0.1 m voxels) and the
//! default navigation limits.
//!
//! `cargo bench -p autopilot --bench explore`
//!
//! For each map, the simulator's range sensor (`simulator::range::RangeSensor`, its default
//! pattern: 100 azimuths x 31 rows, 5 m, seeded noise) casts a scan from points every 0.25 m
//! (at most) along the straight line from the map's `start` to its `goal`, level, and each is
//! inserted into a [`LocalMap`] over the world's bounds (NED, as `Autopilot::set_explore` gets
//! them). Where the line runs through blocks the scans from inside read nothing (every ray
//! returns at 0 m, inside the body) and only the body's ball is carved: the line is only a way
//! to a realistic, partly known map.
//!
//! The vehicle is then put at the line's midpoint, or, where the midpoint is inside a block
//! (maze, over_under), at the scan point of the line nearest to it that is clear of every block
//! and wall by the planning radius and a voxel (the table's `off m`: its distance from the
//! midpoint). A replan from inside a block has no way out of the body's carved ball and fails
//! (after a second search on the whole map), and a scan from there reads nothing; neither is a
//! cost met in flight. From there, on that map:
//!
//! * `insert_scan`: the scan taken there inserted into the map (3100 rays): the per-scan
//!   mapping cost. It is inserted again and again into the same map, which after the first
//!   few insertions does not change any more (scores clamped): the cost of a scan over mostly
//!   known space, as in flight, where consecutive scans overlap;
//! * `plan_local`: a plan from there to the goal: the per-replan cost;
//! * `update`: one [`OnlineMove::update`] step that does not replan: the trajectory check
//!   (every [`CHECK_DT_S`] of the remaining trajectory against the map) and the setpoint.
//!   The check itself is private; `update` is the nearest public function. The move is
//!   started there at rest (its first plan), stepped once one frame later, and the step
//!   timed is the one [`UPDATE_AT_S`] after the start, at the same position: past the check
//!   interval (sooner, the update does not check), before the periodic replan. Each iteration
//!   steps a fresh copy of the move (the copy is not timed). Should that step replan (the
//!   check fails), the table says so and the timing includes the replan; should the first
//!   trajectory be a stop at rest ("brake"), the step does not check either.
//!
//! Before the timings it prints, per map, the map's voxels, occupied and free voxels after the
//! scans, the scans and rays per scan, the nodes `plan_local` expands, the plan's points, and
//! how the move's first trajectory was made and whether the timed step replans. The map's
//! memory is not printed (`LocalMap` has no public estimate of it).
//!
//! The group's times are defaults: `-- --warm-up-time 1 --measurement-time 3` overrides them.

use std::hint::black_box;
use std::path::Path;
use std::time::Duration;

use autopilot::navigation::planning::explore::{LocalMap, MoveLimits, OnlineMove, CHECK_DT_S};
use autopilot::navigation::planning::route::RouteParams;
use autopilot::navigation::spline::SplineLimits;
use autopilot::navigation::NavParams;
use criterion::{criterion_group, criterion_main, BatchSize, Criterion};
use link::range::RangeScan;
use link::rng::Rng;
use missions::world::World;
use nalgebra::{UnitQuaternion, Vector3};
use simulator::params::RangeSensorParams;
use simulator::range::RangeSensor;

const MAPS: [&str; 4] = ["maze", "over_under", "window", "forest"];
/// The CrazyFlie's body radius, m.
const BODY_RADIUS_M: f64 = 0.1;
/// Scans along the line at most this far apart, m.
const SCAN_SPACING_M: f64 = 0.25;
/// The first step after the move's start (one 250 Hz frame), s.
const FIRST_STEP_S: f64 = 0.004;
/// The timed step, s after the start.
const UPDATE_AT_S: f64 = 0.05;
/// The goal's acceptance radius, m (the largest the mission executor gives while exploring).
const RADIUS_M: f64 = 0.3;

fn world(name: &str) -> World {
    let p = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../missions/worlds/course")
        .join(format!("{name}.json"));
    World::load(&p).unwrap_or_else(|e| panic!("{e}"))
}

fn limits() -> MoveLimits {
    let n = NavParams::default();
    MoveLimits {
        cruise_mps: n.cruise_mps,
        spline: SplineLimits {
            max_acc_mps2: n.max_acc_mps2,
            max_jerk_mps3: n.max_jerk_mps3,
            max_climb_mps: n.max_climb_mps,
            max_descent_mps: n.max_descent_mps,
        },
        acc_lead_s: n.acc_lead_s,
    }
}

/// One map's case: the map after the scans along the line, where the vehicle is put and the
/// scan taken there.
struct Case {
    name: &'static str,
    map: LocalMap,
    /// The midpoint, or the scan point nearest to it clear of the blocks.
    at: Vector3<f64>,
    /// Its distance from the midpoint, m.
    off_m: f64,
    scan: RangeScan,
    goal: Vector3<f64>,
    scans: usize,
}

fn case(name: &'static str) -> Case {
    let w = world(name);
    let (start, goal) = (w.start_ned_m.unwrap(), w.goal_ned_m.unwrap());
    let params = RouteParams::default().explore(BODY_RADIUS_M);
    let mut map = LocalMap::new(w.bounds, params).unwrap_or_else(|e| panic!("{name}: {e}"));
    let mut sensor = RangeSensor::new(RangeSensorParams::default(), Rng::new(2));
    let level = UnitQuaternion::identity();
    let n = ((goal - start).norm() / SCAN_SPACING_M).ceil().max(1.0) as usize;
    let points: Vec<Vector3<f64>> = (0..=n)
        .map(|k| start + (goal - start) * (k as f64 / n as f64))
        .collect();
    for (k, p) in points.iter().enumerate() {
        let scan = sensor.cast(k as u64 * 100_000, p, &level, Some(&w));
        map.insert_scan(&scan, p, &level);
    }
    let mid = start + 0.5 * (goal - start);
    let clear_m = params.plan_radius_m() + params.resolution_m;
    let at = if w.sphere_collides(&mid, clear_m) {
        *points
            .iter()
            .filter(|p| !w.sphere_collides(p, clear_m))
            .min_by(|a, b| (*a - mid).norm().total_cmp(&(*b - mid).norm()))
            .unwrap_or_else(|| panic!("{name}: no scan point clear of the blocks"))
    } else {
        mid
    };
    let scan = sensor.cast((n as u64 + 1) * 100_000, &at, &level, Some(&w));
    Case {
        name,
        map,
        at,
        off_m: (at - mid).norm(),
        scan,
        goal,
        scans: points.len(),
    }
}

/// The move started where the vehicle is put, at rest (its first plan), stepped once; with how
/// its first trajectory was made.
fn started_move(c: &Case, lim: &MoveLimits) -> (OnlineMove, &'static str) {
    let (mut mv, first) = OnlineMove::start(
        0.0,
        &c.map,
        (c.at, Vector3::zeros(), Vector3::zeros()),
        &c.at,
        c.goal,
        RADIUS_M,
        0.0,
        lim,
    );
    let (_, r) = mv.update(FIRST_STEP_S, &c.map, &c.at, lim);
    assert!(r.is_none(), "{}: the first step replanned", c.name);
    (mv, first.trajectory)
}

fn bench(c: &mut Criterion) {
    let lim = limits();
    let period_s = RouteParams::default().explore(BODY_RADIUS_M).period_s;
    assert!(CHECK_DT_S < UPDATE_AT_S && UPDATE_AT_S < period_s);
    let cases: Vec<Case> = MAPS.into_iter().map(case).collect();
    println!(
        "{:<11} {:>19} {:>8} {:>8} {:>6} {:>5} {:>5} {:>6} {:>6} {:>6} {:>8} {:>9}",
        "map",
        "voxels",
        "occupied",
        "free",
        "scans",
        "rays",
        "off m",
        "nodes",
        "points",
        "global",
        "1st traj",
        "step"
    );
    for k in &cases {
        let [nx, ny, nz] = k.map.dims();
        let rays = k.scan.ray_count();
        let (nodes, points, global) = match k.map.plan_local(&k.at, &k.goal, &k.at, false) {
            Ok(p) => (
                p.nodes_expanded.to_string(),
                p.points_ned_m.len().to_string(),
                p.global.to_string(),
            ),
            Err(e) => {
                println!("{}: plan_local failed: {e}", k.name);
                ("-".into(), "-".into(), "-".into())
            }
        };
        let (mut mv, first) = started_move(k, &lim);
        let (_, r) = mv.update(UPDATE_AT_S, &k.map, &k.at, &lim);
        let step = match r {
            None => "checks".to_string(),
            Some(r) => format!("REPLANS ({})", r.reason.name()),
        };
        println!(
            "{:<11} {:>19} {:>8} {:>8} {:>6} {:>5} {:>5.2} {:>6} {:>6} {:>6} {:>8} {:>9}",
            k.name,
            format!("{nx}x{ny}x{nz}={}", k.map.voxel_count()),
            k.map.occupied_count(),
            k.map.free_count(),
            k.scans,
            rays,
            k.off_m,
            nodes,
            points,
            global,
            first,
            step
        );
    }

    let mut g = c.benchmark_group("explore");
    for k in &cases {
        let level = UnitQuaternion::identity();
        let mut map = k.map.clone();
        g.bench_function(format!("{}/insert_scan", k.name), |b| {
            b.iter(|| map.insert_scan(black_box(&k.scan), &k.at, &level))
        });
        g.bench_function(format!("{}/plan_local", k.name), |b| {
            b.iter(|| k.map.plan_local(black_box(&k.at), &k.goal, &k.at, false))
        });
        let (mv, _) = started_move(k, &lim);
        g.bench_function(format!("{}/update", k.name), |b| {
            b.iter_batched_ref(
                || mv.clone(),
                |m| m.update(black_box(UPDATE_AT_S), &k.map, &k.at, &lim),
                BatchSize::SmallInput,
            )
        });
    }
    g.finish();
}

criterion_group! {
    name = benches;
    // Defaults the command line's --warm-up-time, --measurement-time, --sample-size override.
    config = Criterion::default()
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(2))
        .sample_size(20);
    targets = bench
}
criterion_main!(benches);
