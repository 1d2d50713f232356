//! VIO consistency over a Monte-Carlo of seeded flights (issue 17): the normalised estimation
//! error squared (NEES) of the ES-EKF flying GPS-denied on the stereo camera, against its
//! 95 % bounds, and the cost of the flights.
//!
//! `cargo bench -p autopilot --bench vio [-- SEEDS]` (default 20 seeds)
//!
//! Each seed flies in-process (the pure simulator with its camera on and no GPS, the pure
//! autopilot flying on its estimate): the x500 (downward camera over the ground's landmarks)
//! through the `box` scenario, and the crazyflie (seed 2's forward camera) hovering in
//! `maze.json`'s start corridor (the `hover` scenario). Every 0.1 s after the alignment the
//! error of position and attitude (local, `q_est^-1 q_true`) is normalised by the filter's
//! covariance: `e^T P^-1 e` for the 6-D pose and for the 3-D position. With N seeds the mean
//! over seeds at one time is chi-square with 6N (3N) degrees of freedom over N; the bench
//! prints the fraction of times inside its two-sided 95 % interval (a consistent filter: about
//! 95 %), the mean NEES (consistent: 6 and 3) and the RMS errors. Then the same with the IMU
//! process noise scaled by 9 (`EKF2_IMU_QSCALE`, seed 2's lesson).

use std::path::PathBuf;
use std::time::Instant;

use autopilot::core::{Autopilot, FlightStatus, StepInput};
use autopilot::estimation::eskf::{ATT, POS};
use autopilot::params::StateSourceKind;
use link::airframe::VehicleDoc;
use link::geo::LocalFrame;
use missions::scenario::Scenario;
use missions::world::World;
use nalgebra::{Matrix3, Matrix6, Vector3, Vector6};
use simulator::{SimConfig, Simulation};

/// Sample period of the NEES, s.
const SAMPLE_S: f64 = 0.1;

struct Case {
    name: &'static str,
    vehicle: &'static str,
    scenario: &'static str,
    world: Option<&'static str>,
    limit_s: f64,
}

/// Per flight: NEES (pose, position) and errors at each sample index.
struct Flight {
    nees6: Vec<f64>,
    nees3: Vec<f64>,
    nees_att: Vec<f64>,
    /// Yaw error / its sigma, squared (1-D).
    nees_yaw: Vec<f64>,
    pos_err_sq: f64,
    att_err_sq_deg2: f64,
    n: u64,
    landed: bool,
    sim_s: f64,
    wall_s: f64,
}

fn world_path(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../shared/worlds")
        .join(name)
}

fn fly(case: &Case, seed: u64, q_scale: f64) -> Flight {
    let doc = VehicleDoc::load(case.vehicle).unwrap();
    let world = case
        .world
        .map(|w| World::load(&world_path(w)).expect("../shared/worlds"));
    let config = SimConfig {
        seed,
        camera: true,
        no_gps: true,
        world: world.clone(),
        ..SimConfig::default()
    };
    let home = config.home;
    let mut sim = Simulation::from_vehicle(&doc, config).unwrap();
    let scenario = Scenario::builtin(case.scenario).unwrap();
    let mut ap = Autopilot::new(
        &doc,
        None,
        Some(StateSourceKind::Eskf),
        Some(home),
        Some(scenario),
    )
    .unwrap();
    if let Some(w) = world {
        ap.set_world(w);
    }
    ap.set_param("EKF2_IMU_QSCALE", q_scale as f32)
        .expect("EKF2_IMU_QSCALE");
    let local = LocalFrame::new(home);
    let mut f = Flight {
        nees6: Vec::new(),
        nees3: Vec::new(),
        nees_att: Vec::new(),
        nees_yaw: Vec::new(),
        pos_err_sq: 0.0,
        att_err_sq_deg2: 0.0,
        n: 0,
        landed: false,
        sim_s: 0.0,
        wall_s: 0.0,
    };
    let t0 = Instant::now();
    let mut next_sample_s = 0.0;
    while sim.time_s() < case.limit_s {
        let frame = sim.frame().clone();
        let input = StepInput {
            features: frame.features.as_ref(),
            ..StepInput::with_truth(&frame.sensors, frame.gps.as_ref(), &frame.truth)
        };
        let out = ap.step(&input);
        if ap.status() == FlightStatus::Landed || sim.crashed() {
            f.landed = ap.status() == FlightStatus::Landed;
            break;
        }
        let t = sim.time_s();
        if t >= next_sample_s {
            if let Some(eskf) = ap.estimator().and_then(|e| e.eskf()) {
                next_sample_s = t + SAMPLE_S;
                let x = eskf.nominal();
                let p = eskf.covariance();
                // The error state is truth minus estimate (dp and dtheta alike).
                let dp = local.to_ned(&frame.truth.position) - x.pos_ned_m;
                // q_true = q_est Exp(dtheta): dtheta = Log(q_est^-1 q_true).
                let dth = (x.attitude.inverse() * frame.truth.attitude).scaled_axis();
                let e = Vector6::new(dp.x, dp.y, dp.z, dth.x, dth.y, dth.z);
                let mut p6 = Matrix6::zeros();
                for (r, i) in [(0, POS), (3, ATT)] {
                    for (c, j) in [(0, POS), (3, ATT)] {
                        p6.fixed_view_mut::<3, 3>(r, c)
                            .copy_from(&p.fixed_view::<3, 3>(i, j));
                    }
                }
                let p3: Matrix3<f64> = p.fixed_view::<3, 3>(POS, POS).into_owned();
                let (Some(i6), Some(i3)) = (p6.try_inverse(), p3.try_inverse()) else {
                    continue;
                };
                f.nees6.push((e.transpose() * i6 * e)[0]);
                let dp3: Vector3<f64> = dp;
                f.nees3.push((dp3.transpose() * i3 * dp3)[0]);
                let pa: Matrix3<f64> = p.fixed_view::<3, 3>(ATT, ATT).into_owned();
                if let Some(ia) = pa.try_inverse() {
                    f.nees_att.push((dth.transpose() * ia * dth)[0]);
                }
                // The heading error: the NED-z component of the local error, with its variance.
                let z_b = x.attitude.inverse() * Vector3::z();
                let yaw_err = dth.dot(&z_b);
                f.nees_yaw
                    .push(yaw_err * yaw_err / (z_b.transpose() * pa * z_b)[0]);
                f.pos_err_sq += dp.norm_squared();
                f.att_err_sq_deg2 += dth.norm().to_degrees().powi(2);
                f.n += 1;
            }
        }
        sim.advance(&out.command.motors);
    }
    f.sim_s = sim.time_s();
    f.wall_s = t0.elapsed().as_secs_f64();
    f
}

/// Two-sided 95 % interval of a chi-square with `k` degrees of freedom (Wilson-Hilferty).
fn chi2_95(k: f64) -> (f64, f64) {
    let q = |z: f64| k * (1.0 - 2.0 / (9.0 * k) + z * (2.0 / (9.0 * k)).sqrt()).powi(3);
    (q(-1.959_964), q(1.959_964))
}

fn report(case: &Case, flights: &[Flight], label: &str) {
    let n = flights.len() as f64;
    let len = flights.iter().map(|f| f.nees6.len()).min().unwrap_or(0);
    let line = |dof: f64, get: &dyn Fn(&Flight) -> &Vec<f64>| {
        let (lo, hi) = chi2_95(dof * n);
        let (lo, hi) = (lo / n, hi / n);
        let mut inside = 0;
        let mut sum = 0.0;
        for k in 0..len {
            let m = flights.iter().map(|f| get(f)[k]).sum::<f64>() / n;
            sum += m;
            if (lo..=hi).contains(&m) {
                inside += 1;
            }
        }
        format!(
            "{dof:.0}-D NEES mean {:.2} (consistent: {dof:.0}), {:.1} % of {len} times in [{lo:.2}, {hi:.2}]",
            sum / len.max(1) as f64,
            100.0 * f64::from(inside) / len.max(1) as f64
        )
    };
    let pose = line(6.0, &|f| &f.nees6);
    let pos = line(3.0, &|f| &f.nees3);
    let att = line(3.0, &|f| &f.nees_att);
    let yaw = line(1.0, &|f| &f.nees_yaw);
    if std::env::var_os("VIO_SERIES").is_some() {
        for k in (0..len).step_by(10) {
            let m = |get: &dyn Fn(&Flight) -> f64| flights.iter().map(get).sum::<f64>() / n;
            println!(
                "  t+{:5.1} s  pos {:8.2}  att {:8.2}  yaw {:8.2}",
                k as f64 * SAMPLE_S,
                m(&|f| f.nees3[k]),
                m(&|f| f.nees_att[k]),
                m(&|f| f.nees_yaw[k])
            );
        }
    }
    let samples: u64 = flights.iter().map(|f| f.n).sum();
    let pos_rms = (flights.iter().map(|f| f.pos_err_sq).sum::<f64>() / samples as f64).sqrt();
    let att_rms = (flights.iter().map(|f| f.att_err_sq_deg2).sum::<f64>() / samples as f64).sqrt();
    let landed = flights.iter().filter(|f| f.landed).count();
    let rtf = flights.iter().map(|f| f.sim_s).sum::<f64>()
        / flights.iter().map(|f| f.wall_s).sum::<f64>();
    println!(
        "{:<34} {label:<11} position {pos}; attitude {att}; heading {yaw}; pose {pose}; rms {pos_rms:.3} m, {att_rms:.2} deg; {landed}/{} landed; {rtf:.0}x real time",
        case.name,
        flights.len()
    );
}

fn main() {
    let seeds: u64 = std::env::args()
        .skip(1)
        .find_map(|a| a.parse().ok())
        .unwrap_or(20);
    let cases = [
        Case {
            name: "x500 box, ground landmarks",
            vehicle: "x500",
            scenario: "box",
            world: None,
            limit_s: 120.0,
        },
        Case {
            name: "crazyflie hover, maze.json",
            vehicle: "crazyflie",
            scenario: "hover",
            world: Some("maze.json"),
            limit_s: 60.0,
        },
    ];
    println!("VIO NEES over {seeds} seeds (GPS off, stereo camera on; pose = position + attitude)");
    for case in &cases {
        for (q, label) in [(1.0, "Q x 1"), (9.0, "Q x 9")] {
            let flights: Vec<Flight> = (1..=seeds).map(|s| fly(case, s, q)).collect();
            report(case, &flights, label);
        }
    }
}
