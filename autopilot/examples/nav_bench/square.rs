//! The 20 m square flown in one process: the pure simulator (`simulator::Simulation`), the real
//! position/attitude controllers and mixer of the autopilot, and the [`PathFollower`] producing
//! the setpoints (the way `autopilot/tests/closed_loop.rs` drives the controllers, without the
//! core's scenario runner). Shared by the `nav_bench` example and `tests/guidance_square.rs`.
//!
//! Flight: take off straight up to the square's altitude (a one-waypoint path), settle for 3 s,
//! then fly `side_m` north, east, south and west back over the start at `speed_mps`, ending
//! with a stop on the start. Only the square is scored, on the TRUE position:
//!
//! * `max_dz_m`, `rms_dz_m`: dZ (seed 1, + left) against the leg being flown, every sample;
//!   right after a fly-by switch this includes the offset from the new leg by construction;
//! * `max_dz_mid_m`: the same, farther than `side_m / 4` from every corner;
//! * `max_path_dev_m`: distance from the square itself (the closed segments);
//! * `overshoot_m`: per turn, the largest excursion outside the turn on the next leg;
//! * `closest_m`: closest approach to each waypoint (reached within its radius when <= radius).
#![allow(dead_code)]

use std::time::Instant;

use autopilot::control::cascade::Cascade;
use autopilot::control::mixer::Mixer;
use autopilot::control::se3::Se3;
use autopilot::control::{ControllerKind, PositionController, ThrustLimits};
use autopilot::estimation::eskf::EstimatorFrontEnd;
use autopilot::navigation::guidance::{GuidanceParams, PathFollower, TrajectoryKind, Waypoint};
use autopilot::navigation::switching::WaypointSwitch;
use autopilot::navigation::track::{distance_to_polyline_m, Track};
use autopilot::params::AutopilotParams;
use autopilot::types::NavState;
use link::airframe::VehicleDoc;
use nalgebra::Vector3;
use simulator::{SimConfig, Simulation, Wind};

#[derive(Debug, Clone)]
pub struct SquareOptions {
    pub vehicle: String,
    pub controller: Option<ControllerKind>,
    pub switching: WaypointSwitch,
    pub trajectory: TrajectoryKind,
    pub wind: Wind,
    pub seed: u64,
    pub side_m: f64,
    pub speed_mps: f64,
    pub altitude_m: f64,
    pub acceptance_radius_m: f64,
    /// Fly on the ES-EKF's estimate instead of the truth.
    pub eskf: bool,
}

impl Default for SquareOptions {
    fn default() -> Self {
        Self {
            vehicle: "x500".into(),
            controller: None,
            switching: WaypointSwitch::FlyBy,
            trajectory: TrajectoryKind::ConstantVelocity,
            wind: Wind::parse("5:270").unwrap(),
            seed: 1,
            side_m: 20.0,
            speed_mps: 5.0,
            altitude_m: 10.0,
            acceptance_radius_m: 1.0,
            eskf: false,
        }
    }
}

#[derive(Debug, Clone)]
pub struct SquareResult {
    pub time_s: Option<f64>,
    pub max_dz_m: f64,
    pub rms_dz_m: f64,
    pub max_dz_mid_m: f64,
    pub max_path_dev_m: f64,
    pub overshoot_m: Vec<f64>,
    pub closest_m: Vec<f64>,
    pub reached: usize,
    pub total: usize,
    pub within_radius: usize,
    pub crashed: bool,
    pub sim_s: f64,
    pub wall_s: f64,
}

pub fn fly_square(o: &SquareOptions) -> Result<SquareResult, String> {
    let wall = Instant::now();
    let doc = VehicleDoc::load(&o.vehicle).map_err(|e| e.to_string())?;
    let config = SimConfig {
        seed: o.seed,
        wind: o.wind,
        ..SimConfig::default()
    };
    let mut sim = Simulation::from_vehicle(&doc, config.clone()).map_err(|e| e.to_string())?;
    let local = *sim.local_frame();
    let mut params: AutopilotParams = doc.section("autopilot").map_err(|e| e.to_string())?;
    if let Some(c) = o.controller {
        params.control.controller = c;
    }
    let airframe = doc.airframe.clone();
    let c = &params.control;
    let limits = ThrustLimits::for_airframe(&airframe, c);
    let inertia = Vector3::from(airframe.inertia_kgm2);
    let mut controller = match c.controller {
        ControllerKind::Cascade => {
            PositionController::Cascade(Cascade::new(c, airframe.mass_kg, inertia, limits))
        }
        ControllerKind::Se3 => {
            PositionController::Se3(Se3::new(c, airframe.mass_kg, inertia, limits))
        }
    };
    let mut mixer = Mixer::new(&airframe, c.idle_thrust_fraction, c.actuator_lead_gain);
    let mut estimator = o
        .eskf
        .then(|| EstimatorFrontEnd::new(params.eskf.clone(), Some(config.home)));

    let guidance = GuidanceParams {
        switching: o.switching,
        trajectory: o.trajectory,
        cruise_speed_mps: o.speed_mps,
        ..GuidanceParams::default()
    };
    let z = -o.altitude_m;
    let s = o.side_m;
    let wp = |n: f64, e: f64| Waypoint {
        pos_ned_m: Vector3::new(n, e, z),
        acceptance_radius_m: o.acceptance_radius_m,
        speed_mps: None,
    };
    let square = [wp(s, 0.0), wp(s, s), wp(0.0, s), wp(0.0, 0.0)];
    let corners: Vec<Vector3<f64>> = std::iter::once(Vector3::new(0.0, 0.0, z))
        .chain(square.iter().map(|w| w.pos_ned_m))
        .collect();
    let tracks: Vec<Track> = corners.windows(2).map(|w| Track::new(w[0], w[1])).collect();

    let mut follower = PathFollower::new(guidance).map_err(|e| e.to_string())?;
    let mut phase = 0; // 0 wait for the estimator, 1 climb, 2 settle, 3 square, 4 done
    let mut phase_t = 0.0;
    let mut valid_since: Option<f64> = None;
    let mut last_saturated = false;
    let mut dz_sq = 0.0;
    let mut n_dz = 0usize;
    let mut res = SquareResult {
        time_s: None,
        max_dz_m: 0.0,
        rms_dz_m: 0.0,
        max_dz_mid_m: 0.0,
        max_path_dev_m: 0.0,
        overshoot_m: vec![0.0; square.len() - 1],
        closest_m: vec![f64::INFINITY; square.len()],
        reached: 0,
        total: square.len(),
        within_radius: 0,
        crashed: false,
        sim_s: 0.0,
        wall_s: 0.0,
    };
    let dt = sim.frame_period_us() as f64 * 1e-6;
    let limit_s = 200.0;
    while sim.time_s() < limit_s {
        let frame = sim.frame().clone();
        let t = sim.time_s();
        let truth = NavState {
            time_us: frame.truth.time_us,
            pos_ned_m: local.to_ned(&frame.truth.position),
            vel_ned_mps: frame.truth.vel_ned_mps,
            attitude: frame.truth.attitude,
            rates_frd_radps: frame.truth.rates_frd_radps,
        };
        let nav = match &mut estimator {
            Some(est) => est.step(&frame.sensors, frame.gps.as_ref()),
            None => Some(truth),
        };
        let Some(nav) = nav else {
            sim.advance(&mixer.off(dt).motors);
            continue;
        };
        if phase == 0 {
            let since = *valid_since.get_or_insert(t);
            // As the core: the estimator settles on the ground before arming.
            if estimator.is_none() || t - since >= 8.0 {
                follower
                    .set_legs(
                        &[Waypoint {
                            pos_ned_m: Vector3::new(nav.pos_ned_m.x, nav.pos_ned_m.y, z),
                            acceptance_radius_m: 0.3,
                            speed_mps: None,
                        }],
                        nav.pos_ned_m,
                    )
                    .map_err(|e| e.to_string())?;
                controller.reset();
                phase = 1;
            } else {
                sim.advance(&mixer.off(dt).motors);
                continue;
            }
        }
        let g = follower.update(t, &nav);
        match phase {
            1 if g.finished => {
                phase = 2;
                phase_t = t;
            }
            2 if t - phase_t >= 3.0 => {
                follower
                    .set_legs(&square, Vector3::new(0.0, 0.0, z))
                    .map_err(|e| e.to_string())?;
                phase = 3;
                phase_t = t;
            }
            _ => {}
        }
        if phase == 3 {
            let p = truth.pos_ned_m;
            if let Some(i) = g.reached {
                res.reached += 1;
                if i + 1 == square.len() {
                    res.time_s = Some(t - phase_t);
                    phase = 4;
                }
            }
            let target = g.target.unwrap_or(0);
            let dz = tracks[target].deviation(&p).cross_track_m;
            res.max_dz_m = res.max_dz_m.max(dz.abs());
            dz_sq += dz * dz;
            n_dz += 1;
            if corners.iter().all(|c| (c - p).xy().norm() > 0.25 * s) {
                res.max_dz_mid_m = res.max_dz_mid_m.max(dz.abs());
            }
            res.max_path_dev_m = res.max_path_dev_m.max(distance_to_polyline_m(&corners, &p));
            for (k, w) in square.iter().enumerate() {
                res.closest_m[k] = res.closest_m[k].min((p - w.pos_ned_m).norm());
            }
            if target >= 1 && target < tracks.len() {
                // Turn at waypoint target - 1 (between tracks target - 1 and target).
                let (a, b) = (
                    tracks[target - 1].direction().unwrap(),
                    tracks[target].direction().unwrap(),
                );
                let right_turn = a.x * b.y - a.y * b.x > 0.0;
                let outside = if right_turn { dz } else { -dz };
                let k = target - 1;
                if k < res.overshoot_m.len() {
                    res.overshoot_m[k] = res.overshoot_m[k].max(outside);
                }
            }
        } else if phase == 4 && t - phase_t > res.time_s.unwrap_or(0.0) + 3.0 {
            break;
        }
        let wrench = controller.update(&nav, &g.setpoint, dt, last_saturated);
        let motors = mixer.mix(&wrench, dt);
        last_saturated = motors.saturated;
        sim.advance(&motors.motors);
        if sim.crashed() {
            res.crashed = true;
            break;
        }
    }
    res.rms_dz_m = (dz_sq / n_dz.max(1) as f64).sqrt();
    res.within_radius = res
        .closest_m
        .iter()
        .filter(|d| **d <= o.acceptance_radius_m)
        .count();
    res.sim_s = sim.time_s();
    res.wall_s = wall.elapsed().as_secs_f64();
    Ok(res)
}
