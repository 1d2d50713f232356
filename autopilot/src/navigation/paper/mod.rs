//! Seed 1, section IV, replayed: waypoints A (0, 0), B (4000, 2000), C (0, 4000) m, start
//! (0, -1000) m (x north, y east), sampling time 0.02 s, at 75 and 100 m/s, with both switching
//! strategies of section III-C:
//!
//! 1. **dead reckoning, no noise** (Figs. 6-7): the navigation position is eq. 14 integrated from
//!    the vehicle's speed and course (exact, so it equals the truth);
//! 2. **Gaussian noise on the x and y positions and the linear Kalman filter** (Figs. 8-11): the
//!    guidance flies on the estimate of [`LinearKf::constant_velocity`] (eqs. 16-18) fed with
//!    `truth + N(0, sigma^2)` per axis every sample.
//!
//! The vehicle is [`aircraft::CoordinatedTurnAircraft`] (see there for what and why); the
//! waypoint switching, the cross-track deviation and the path follower are the very
//! [`PathFollower`] the quadrotor flies, in its constant-velocity mode with the aircraft's speed
//! as both cruise and minimum speed (it cannot slow down for the turns) and its bank limit as
//! the lateral-acceleration limit.
//!
//! [`run`] returns a [`PaperReport`] (every sample of every run, and the metrics); with
//! `out_dir` set it writes the figures there. [`PaperReport::table`] is the printed table: per
//! speed, strategy and navigation source, max and RMS |dZ| overall and within `near_radius_m`
//! of each waypoint, the overshoot at each turn (largest excursion outside the turn on the
//! next leg), raw vs filtered position RMSE, and the flight time. dZ in the table is the TRUE
//! position against the leg being flown (left of travel positive). Everything is deterministic
//! for a seed (`link::rng::SplitMix64` + Box-Muller).
//!
//! The paper gives no noise level, acceptance radius, bank limit or filter tuning; the defaults
//! of [`PaperOptions`] are ours: 30 m per axis (a coarse fix, large against the 1.5-2 m the
//! vehicle moves per sample), 100 m, 45 degrees, and an acceleration PSD of 100 m^2/s^3 (the
//! corners are velocity changes of up to 2 V sin(63 deg)).

pub mod aircraft;
pub mod figures;

use std::path::{Path, PathBuf};

use link::rng::SplitMix64;
use nalgebra::{UnitQuaternion, Vector2, Vector3};
use thiserror::Error;

use self::aircraft::{AircraftParams, CoordinatedTurnAircraft};
use self::figures::{Line, Panel, Style};
use super::guidance::{
    GuidanceError, GuidanceParams, PathFollower, TrajectoryKind, Waypoint, YawMode,
};
use super::switching::WaypointSwitch;
use super::track::{distance_to_polyline_m, Track};
use crate::estimation::dead_reckoning::DeadReckoning;
use crate::estimation::linear_kf::{cv_two_point_prior, KfError, LinearKf};
use crate::types::NavState;

/// Seed 1's start and waypoints, (x north, y east), m.
pub const START_M: [f64; 2] = [0.0, -1000.0];
pub const WAYPOINTS_M: [[f64; 2]; 3] = [[0.0, 0.0], [4000.0, 2000.0], [0.0, 4000.0]];
pub const WAYPOINT_NAMES: [&str; 3] = ["A", "B", "C"];

/// Options of the replay.
#[derive(Debug, Clone, PartialEq)]
pub struct PaperOptions {
    pub seed: u64,
    /// Write the figures here (created if needed).
    pub out_dir: Option<PathBuf>,
    pub speeds_mps: Vec<f64>,
    pub strategies: Vec<WaypointSwitch>,
    /// Sampling time, s (the paper's 0.02 s).
    pub dt_s: f64,
    /// Standard deviation of the position noise per axis, m.
    pub noise_sigma_m: f64,
    /// Kalman filter's white-acceleration PSD, m^2/s^3.
    pub accel_psd_m2ps3: f64,
    pub acceptance_radius_m: f64,
    /// "Near a waypoint" in the table: within this distance, m.
    pub near_radius_m: f64,
    pub aircraft: AircraftParams,
}

impl Default for PaperOptions {
    fn default() -> Self {
        Self {
            seed: 1,
            out_dir: None,
            speeds_mps: vec![75.0, 100.0],
            strategies: WaypointSwitch::ALL.to_vec(),
            dt_s: 0.02,
            noise_sigma_m: 30.0,
            accel_psd_m2ps3: 100.0,
            acceptance_radius_m: 100.0,
            near_radius_m: 500.0,
            aircraft: AircraftParams::default(),
        }
    }
}

#[derive(Debug, Error)]
pub enum PaperError {
    #[error("guidance: {0}")]
    Guidance(#[from] GuidanceError),
    #[error("Kalman filter: {0}")]
    Filter(#[from] KfError),
    #[error("option {name} = {value} is out of range")]
    Option { name: &'static str, value: f64 },
    #[error("writing {path}: {source}")]
    Write {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("drawing {path}: {reason}")]
    Figure { path: PathBuf, reason: String },
}

/// How the guidance knew where the vehicle was.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NavSource {
    /// Eq. 14 from speed and course, no noise (Figs. 6-7).
    DeadReckoning,
    /// Noisy x/y fixes through the linear KF (Figs. 8-11).
    KalmanFilter,
}

impl NavSource {
    pub fn name(self) -> &'static str {
        match self {
            Self::DeadReckoning => "dead reckoning",
            Self::KalmanFilter => "noise + KF",
        }
    }
}

/// One sample of a run (x north, y east, m).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    pub t_s: f64,
    pub truth_m: [f64; 2],
    /// What the guidance used: dead reckoning or the filter's estimate.
    pub nav_m: [f64; 2],
    /// The noisy fix (KF runs).
    pub measured_m: Option<[f64; 2]>,
    /// dZ of the truth against the leg being flown, m (left positive).
    pub dz_true_m: f64,
    /// Index of the waypoint being flown to.
    pub target: usize,
}

/// Metrics of one run.
#[derive(Debug, Clone, PartialEq)]
pub struct RunMetrics {
    pub max_abs_dz_m: f64,
    pub rms_dz_m: f64,
    /// Per waypoint: (max |dZ|, RMS dZ) within `near_radius_m`; `None` when the vehicle never
    /// came that close (a fly-by turn cutting inside).
    pub near: Vec<Option<(f64, f64)>>,
    /// Per turn (A, B): largest excursion outside the turn on the next leg, m.
    pub overshoot_m: Vec<f64>,
    /// Largest distance from the desired polyline, m.
    pub max_path_deviation_m: f64,
    /// Closest approach to each waypoint, m.
    pub closest_m: Vec<f64>,
    /// (waypoint, time) of each reached event.
    pub reached: Vec<(usize, f64)>,
    /// Time to the last waypoint, s (None: not reached).
    pub time_s: Option<f64>,
    /// Measured and filtered position RMSE against truth (KF runs), m.
    pub raw_rmse_m: Option<f64>,
    pub kf_rmse_m: Option<f64>,
}

#[derive(Debug, Clone)]
pub struct PaperRun {
    pub speed_mps: f64,
    pub strategy: WaypointSwitch,
    pub source: NavSource,
    pub samples: Vec<Sample>,
    pub metrics: RunMetrics,
}

#[derive(Debug, Clone)]
pub struct PaperReport {
    pub options: PaperOptions,
    pub runs: Vec<PaperRun>,
    pub figures: Vec<PathBuf>,
}

fn v3(p: [f64; 2]) -> Vector3<f64> {
    Vector3::new(p[0], p[1], 0.0)
}

fn nav_state(t_s: f64, pos: Vector2<f64>, vel: Vector2<f64>, course: f64) -> NavState {
    NavState {
        time_us: (t_s * 1e6) as u64,
        pos_ned_m: Vector3::new(pos.x, pos.y, 0.0),
        vel_ned_mps: Vector3::new(vel.x, vel.y, 0.0),
        attitude: UnitQuaternion::from_euler_angles(0.0, 0.0, course),
        rates_frd_radps: Vector3::zeros(),
    }
}

/// The guidance parameters of the replay for `speed` and `strategy`.
pub fn guidance_params(
    opts: &PaperOptions,
    speed_mps: f64,
    strategy: WaypointSwitch,
) -> GuidanceParams {
    let a_lat = opts.aircraft.max_lateral_acc_mps2();
    GuidanceParams {
        switching: strategy,
        trajectory: TrajectoryKind::ConstantVelocity,
        cruise_speed_mps: speed_mps,
        min_speed_mps: speed_mps,
        max_acc_mps2: a_lat,
        stop_turn_deg: 180.0,
        // Intercepts at up to about 50 degrees: k_p * capture ~ 1.1 V.
        capture_distance_m: 1.1 * speed_mps / opts.aircraft.position_gain_per_s,
        yaw: YawMode::Hold,
        // Seed 1's fly-over is the aircraft's own overshoot after the switch.
        fly_over_turn: false,
        ..GuidanceParams::default()
    }
}

fn fly(
    opts: &PaperOptions,
    speed_mps: f64,
    strategy: WaypointSwitch,
    source: NavSource,
    seed: u64,
) -> Result<PaperRun, PaperError> {
    let params = guidance_params(opts, speed_mps, strategy);
    let mut follower = PathFollower::new(params)?;
    let waypoints: Vec<Waypoint> = WAYPOINTS_M
        .iter()
        .map(|w| Waypoint {
            pos_ned_m: v3(*w),
            acceptance_radius_m: opts.acceptance_radius_m,
            speed_mps: None,
        })
        .collect();
    follower.set_legs(&waypoints, v3(START_M))?;
    let start = Vector2::from(START_M);
    let first_course = {
        let d = Vector2::from(WAYPOINTS_M[0]) - start;
        d.y.atan2(d.x)
    };
    let mut aircraft = CoordinatedTurnAircraft::new(opts.aircraft, start, first_course, speed_mps);
    let mut dr = DeadReckoning::new(Vector3::new(start.x, start.y, 0.0));
    let mut noise = SplitMix64::new(seed);
    let sigma = opts.noise_sigma_m;
    let mut kf: Option<LinearKf<4, 2>> = None;
    let mut first_fix: Option<[f64; 2]> = None;
    let dt = opts.dt_s;
    let path_len: f64 = std::iter::once(START_M)
        .chain(WAYPOINTS_M)
        .collect::<Vec<_>>()
        .windows(2)
        .map(|w| (Vector2::from(w[1]) - Vector2::from(w[0])).norm())
        .sum();
    let t_max = 3.0 * path_len / speed_mps;
    let mut samples = Vec::new();
    let mut reached = Vec::new();
    let mut time_s = None;
    let tracks: Vec<Track> = follower.tracks().to_vec();
    let mut k: u64 = 0;
    loop {
        let t = k as f64 * dt;
        let truth = aircraft.pos_ne_m();
        let (nav_pos, nav_vel, measured) = match source {
            NavSource::DeadReckoning => (dr.pos_neu_m().xy(), aircraft.vel_ne_mps(), None),
            NavSource::KalmanFilter => {
                let z = [
                    truth.x + sigma * noise.standard_normal(),
                    truth.y + sigma * noise.standard_normal(),
                ];
                let est = match (&mut kf, first_fix) {
                    (Some(f), _) => {
                        f.predict()?;
                        f.update(&Vector2::from(z))?;
                        let s = f.state();
                        (Vector2::new(s[0], s[2]), Vector2::new(s[1], s[3]))
                    }
                    (None, None) => {
                        first_fix = Some(z);
                        (Vector2::from(z), aircraft.vel_ne_mps())
                    }
                    (None, Some(z0)) => {
                        let (x0, p0) = cv_two_point_prior(z0, z, dt, sigma);
                        let f =
                            LinearKf::constant_velocity(dt, opts.accel_psd_m2ps3, sigma, x0, p0)?;
                        let s = *f.state();
                        kf = Some(f);
                        (Vector2::new(s[0], s[2]), Vector2::new(s[1], s[3]))
                    }
                };
                (est.0, est.1, Some(z))
            }
        };
        let g = follower.update(t, &nav_state(t, nav_pos, nav_vel, aircraft.course_rad()));
        if let Some(i) = g.reached {
            reached.push((i, t));
        }
        let target = g.target.unwrap_or(0);
        samples.push(Sample {
            t_s: t,
            truth_m: [truth.x, truth.y],
            nav_m: [nav_pos.x, nav_pos.y],
            measured_m: measured,
            dz_true_m: tracks[target]
                .deviation(&Vector3::new(truth.x, truth.y, 0.0))
                .cross_track_m,
            target,
        });
        if g.finished {
            time_s = Some(t);
            break;
        }
        if t > t_max {
            break;
        }
        let cmd = aircraft.command_for(&g.setpoint, nav_pos);
        let step = aircraft.step(&cmd, dt);
        // Dead reckoning integrates the same speed and course the vehicle reports.
        dr.advance(&step.input, dt).expect("finite inputs");
        k += 1;
    }
    let metrics = metrics(opts, &samples, reached, time_s, &tracks);
    Ok(PaperRun {
        speed_mps,
        strategy,
        source,
        samples,
        metrics,
    })
}

fn rms(values: impl Iterator<Item = f64>) -> f64 {
    let (s, n) = values.fold((0.0, 0usize), |(s, n), v| (s + v * v, n + 1));
    if n == 0 {
        0.0
    } else {
        (s / n as f64).sqrt()
    }
}

fn metrics(
    opts: &PaperOptions,
    samples: &[Sample],
    reached: Vec<(usize, f64)>,
    time_s: Option<f64>,
    tracks: &[Track],
) -> RunMetrics {
    let poly: Vec<Vector3<f64>> = std::iter::once(START_M)
        .chain(WAYPOINTS_M)
        .map(v3)
        .collect();
    let truth = |s: &Sample| Vector2::from(s.truth_m);
    let near = WAYPOINTS_M
        .iter()
        .map(|w| {
            let w = Vector2::from(*w);
            let dz: Vec<f64> = samples
                .iter()
                .filter(|s| (truth(s) - w).norm() <= opts.near_radius_m)
                .map(|s| s.dz_true_m)
                .collect();
            (!dz.is_empty()).then(|| {
                (
                    dz.iter().fold(0.0f64, |m, d| m.max(d.abs())),
                    rms(dz.iter().copied()),
                )
            })
        })
        .collect();
    // Turn at waypoint i (between track i and i + 1): the outside is right of a left turn.
    let overshoot_m = (0..WAYPOINTS_M.len() - 1)
        .map(|i| {
            let (a, b) = (
                tracks[i].direction().unwrap(),
                tracks[i + 1].direction().unwrap(),
            );
            // NED cross product's down component: positive when b is clockwise of a (a right turn).
            let right_turn = a.x * b.y - a.y * b.x > 0.0;
            samples
                .iter()
                .filter(|s| s.target == i + 1)
                .map(|s| {
                    if right_turn {
                        s.dz_true_m
                    } else {
                        -s.dz_true_m
                    }
                })
                .fold(0.0f64, f64::max)
        })
        .collect();
    let closest_m = WAYPOINTS_M
        .iter()
        .map(|w| {
            samples
                .iter()
                .map(|s| (truth(s) - Vector2::from(*w)).norm())
                .fold(f64::INFINITY, f64::min)
        })
        .collect();
    let err = |f: &dyn Fn(&Sample) -> Option<[f64; 2]>| -> Option<f64> {
        let e: Vec<f64> = samples
            .iter()
            .filter_map(|s| f(s).map(|p| (Vector2::from(p) - truth(s)).norm()))
            .collect();
        (!e.is_empty()).then(|| rms(e.into_iter()))
    };
    let noisy = samples.iter().any(|s| s.measured_m.is_some());
    RunMetrics {
        max_abs_dz_m: samples.iter().fold(0.0f64, |m, s| m.max(s.dz_true_m.abs())),
        rms_dz_m: rms(samples.iter().map(|s| s.dz_true_m)),
        near,
        overshoot_m,
        max_path_deviation_m: samples
            .iter()
            .map(|s| distance_to_polyline_m(&poly, &v3(s.truth_m)))
            .fold(0.0, f64::max),
        closest_m,
        reached,
        time_s,
        raw_rmse_m: err(&|s| s.measured_m),
        kf_rmse_m: if noisy { err(&|s| Some(s.nav_m)) } else { None },
    }
}

/// Runs every speed x strategy x navigation source; writes the figures when `out_dir` is set.
pub fn run(opts: &PaperOptions) -> Result<PaperReport, PaperError> {
    for (name, value) in [
        ("dt_s", opts.dt_s),
        ("noise_sigma_m", opts.noise_sigma_m),
        ("accel_psd_m2ps3", opts.accel_psd_m2ps3),
        ("acceptance_radius_m", opts.acceptance_radius_m),
        ("near_radius_m", opts.near_radius_m),
    ] {
        if !(value.is_finite() && value > 0.0) {
            return Err(PaperError::Option { name, value });
        }
    }
    for &v in &opts.speeds_mps {
        if !(v.is_finite() && v > 0.0) {
            return Err(PaperError::Option {
                name: "speed_mps",
                value: v,
            });
        }
    }
    let mut runs = Vec::new();
    for (si, &speed) in opts.speeds_mps.iter().enumerate() {
        for (ki, &strategy) in opts.strategies.iter().enumerate() {
            for source in [NavSource::DeadReckoning, NavSource::KalmanFilter] {
                // One noise stream per run, derived from the seed.
                let seed = opts
                    .seed
                    .wrapping_mul(0x9E37_79B9_7F4A_7C15)
                    .wrapping_add((si * 16 + ki) as u64 + 1);
                runs.push(fly(opts, speed, strategy, source, seed)?);
            }
        }
    }
    let mut report = PaperReport {
        options: opts.clone(),
        runs,
        figures: Vec::new(),
    };
    if let Some(dir) = &opts.out_dir {
        report.figures = write_figures(&report, dir)?;
    }
    Ok(report)
}

fn fmt_opt(v: Option<f64>, w: usize, p: usize) -> String {
    match v {
        Some(x) => format!("{x:>w$.p$}"),
        None => format!("{:>w$}", "-"),
    }
}

impl PaperReport {
    /// The table of the module doc, as printed text.
    pub fn table(&self) -> String {
        let o = &self.options;
        let mut s = format!(
            "Seed 1 section IV replay: A(0,0) B(4000,2000) C(0,4000) m, start (0,-1000), T = {} s, \
             noise sigma {} m/axis, KF PSD {} m^2/s^3, acceptance radius {} m, bank <= {} deg, seed {}\n\
             dZ = true position vs the leg being flown (m, + left); near = within {} m of the waypoint; \
             overshoot = largest excursion outside the turn on the next leg (m)\n\n",
            o.dt_s, o.noise_sigma_m, o.accel_psd_m2ps3, o.acceptance_radius_m, o.aircraft.max_bank_deg, o.seed, o.near_radius_m
        );
        s.push_str(&format!(
            "{:>5} {:>8} {:>14} | {:>7} {:>6} | {:>6} {:>6} {:>6} | {:>6} {:>6} {:>6} | {:>6} {:>6} | {:>7} | {:>6} {:>6} | {:>6}\n",
            "V m/s", "switch", "navigation", "max|dZ|", "rmsdZ", "A max", "B max", "C max", "A rms", "B rms", "C rms", "ovr A", "ovr B", "pathdev", "rawRMS", "kfRMS", "time s"
        ));
        for r in &self.runs {
            let m = &r.metrics;
            s.push_str(&format!(
                "{:>5.0} {:>8} {:>14} | {:>7.1} {:>6.1} | {} {} {} | {} {} {} | {:>6.1} {:>6.1} | {:>7.1} | {} {} | {}\n",
                r.speed_mps,
                r.strategy.name(),
                r.source.name(),
                m.max_abs_dz_m,
                m.rms_dz_m,
                fmt_opt(m.near[0].map(|n| n.0), 6, 1),
                fmt_opt(m.near[1].map(|n| n.0), 6, 1),
                fmt_opt(m.near[2].map(|n| n.0), 6, 1),
                fmt_opt(m.near[0].map(|n| n.1), 6, 1),
                fmt_opt(m.near[1].map(|n| n.1), 6, 1),
                fmt_opt(m.near[2].map(|n| n.1), 6, 1),
                m.overshoot_m[0],
                m.overshoot_m[1],
                m.max_path_deviation_m,
                fmt_opt(m.raw_rmse_m, 6, 1),
                fmt_opt(m.kf_rmse_m, 6, 1),
                fmt_opt(m.time_s, 6, 1),
            ));
        }
        s
    }
}

fn en(p: [f64; 2]) -> (f64, f64) {
    (p[1], p[0])
}

fn desired_line() -> Line {
    // Densely sampled, so that a zoom window still shows the legs that cross it.
    let corners: Vec<[f64; 2]> = std::iter::once(START_M).chain(WAYPOINTS_M).collect();
    let mut pts = Vec::new();
    for w in corners.windows(2) {
        let (a, b) = (Vector2::from(w[0]), Vector2::from(w[1]));
        let n = ((b - a).norm() / 10.0).ceil().max(1.0) as usize;
        pts.extend((0..n).map(|k| {
            let p = a + (b - a) * (k as f64 / n as f64);
            en([p.x, p.y])
        }));
    }
    pts.push(en(*corners.last().unwrap()));
    Line::new("desired path", figures::DESIRED, Style::Solid, pts)
}

fn waypoint_markers() -> Line {
    Line::new(
        "waypoints A, B, C",
        figures::WAYPOINT,
        Style::Markers,
        WAYPOINTS_M.iter().copied().map(en).collect(),
    )
}

fn write_figures(report: &PaperReport, dir: &Path) -> Result<Vec<PathBuf>, PaperError> {
    std::fs::create_dir_all(dir).map_err(|source| PaperError::Write {
        path: dir.to_path_buf(),
        source,
    })?;
    let mut written = Vec::new();
    let find = |v: f64, s: WaypointSwitch, src: NavSource| {
        report
            .runs
            .iter()
            .find(|r| r.speed_mps == v && r.strategy == s && r.source == src)
    };
    let plan = |title: &str| {
        let mut p = Panel::new(title, "east y (m)", "north x (m)");
        p.equal_aspect = true;
        p
    };
    for &v in &report.options.speeds_mps {
        // Figs. 6-7: dead-reckoning tracking, both strategies on one plan.
        let mut p =
            plan(&format!("Tracking by dead reckoning, no noise, {v:.0} m/s")).line(desired_line());
        let colors = [figures::TRUE, figures::MEASURED];
        for (k, &s) in report.options.strategies.iter().enumerate() {
            if let Some(r) = find(v, s, NavSource::DeadReckoning) {
                p = p.line(Line::new(
                    &format!("true path, {}", s.name()),
                    colors[k % 2],
                    if k == 0 { Style::Dashed } else { Style::Dotted },
                    r.samples.iter().map(|x| en(x.truth_m)).collect(),
                ));
            }
        }
        p = p.line(waypoint_markers());
        let mut dz = Panel::new(
            "Lateral deviation dZ from the leg flown (+ left)",
            "time (s)",
            "dZ (m)",
        );
        for (k, &s) in report.options.strategies.iter().enumerate() {
            if let Some(r) = find(v, s, NavSource::DeadReckoning) {
                dz = dz.line(Line::new(
                    s.name(),
                    colors[k % 2],
                    Style::Solid,
                    r.samples.iter().map(|x| (x.t_s, x.dz_true_m)).collect(),
                ));
            }
        }
        let fig = if (v - 75.0).abs() < 1e-9 {
            "fig6"
        } else if (v - 100.0).abs() < 1e-9 {
            "fig7"
        } else {
            "fig6-7"
        };
        let path = dir.join(format!("{fig}_dead_reckoning_{v:.0}mps.png"));
        figures::write_figure(
            &path,
            &format!("Seed 1 Figs. 6-7 replay: {v:.0} m/s"),
            &[p, dz],
            2,
            (2000, 1000),
        )?;
        written.push(path);

        for &s in &report.options.strategies {
            let Some(r) = find(v, s, NavSource::KalmanFilter) else {
                continue;
            };
            let measured: Vec<(f64, f64)> = r
                .samples
                .iter()
                .filter_map(|x| x.measured_m.map(en))
                .collect();
            let layers = |p: Panel| {
                p.line(Line::new(
                    "measured (truth + noise)",
                    figures::MEASURED,
                    Style::Dots,
                    measured.clone(),
                ))
                .line(desired_line())
                .line(Line::new(
                    "true path",
                    figures::TRUE,
                    Style::Dotted,
                    r.samples.iter().map(|x| en(x.truth_m)).collect(),
                ))
                .line(Line::new(
                    "estimated (Kalman filter)",
                    figures::ESTIMATE,
                    Style::Thin,
                    r.samples.iter().map(|x| en(x.nav_m)).collect(),
                ))
                .line(waypoint_markers())
            };
            let full = layers(plan(&format!(
                "Tracking with the Kalman filter, {v:.0} m/s, {}",
                s.name()
            )));
            // Fig. 9: enlarged near B.
            // Between B and the closest the vehicle came to it.
            let b = Vector2::from(WAYPOINTS_M[1]);
            let closest = r
                .samples
                .iter()
                .map(|x| Vector2::from(x.truth_m))
                .min_by(|p, q| (p - b).norm().total_cmp(&(q - b).norm()))
                .unwrap_or(b);
            let mid = 0.5 * (b + closest);
            let half = (0.6 * (closest - b).norm() + 150.0).max(300.0);
            let mut zoom = layers(plan("Enlarged near B"));
            zoom.window = Some(((mid.y - half, mid.y + half), (mid.x - half, mid.x + half)));
            let path = dir.join(format!("fig8_9_kalman_{v:.0}mps_{}.png", s.name()));
            figures::write_figure(
                &path,
                &format!("Seed 1 Figs. 8-9 replay: {v:.0} m/s, {}", s.name()),
                &[full, zoom],
                2,
                (2000, 1000),
            )?;
            written.push(path);

            // Figs. 10-11: position error with and without the filter.
            let raw: Vec<(f64, f64)> = r
                .samples
                .iter()
                .filter_map(|x| {
                    x.measured_m
                        .map(|m| (x.t_s, (Vector2::from(m) - Vector2::from(x.truth_m)).norm()))
                })
                .collect();
            let filt: Vec<(f64, f64)> = r
                .samples
                .iter()
                .map(|x| {
                    (
                        x.t_s,
                        (Vector2::from(x.nav_m) - Vector2::from(x.truth_m)).norm(),
                    )
                })
                .collect();
            let err_panel = |title: &str| {
                Panel::new(title, "time (s)", "position error |p - p_true| (m)")
                    .line(Line::new(
                        "measured (no filter)",
                        figures::MEASURED,
                        Style::Thin,
                        raw.clone(),
                    ))
                    .line(Line::new(
                        "Kalman filter estimate",
                        figures::ESTIMATE,
                        Style::Solid,
                        filt.clone(),
                    ))
            };
            let m = &r.metrics;
            let all = err_panel(&format!(
                "Position error: RMSE measured {:.1} m, filtered {:.1} m",
                m.raw_rmse_m.unwrap_or(f64::NAN),
                m.kf_rmse_m.unwrap_or(f64::NAN)
            ));
            let t_b = m.reached.iter().find(|x| x.0 == 1).map_or(30.0, |x| x.1);
            let mut zoom = err_panel("Enlarged: 10 s around the switch at B");
            let ymax = raw
                .iter()
                .filter(|x| (x.0 - t_b).abs() <= 5.0)
                .map(|x| x.1)
                .fold(1.0, f64::max);
            zoom.window = Some(((t_b - 5.0, t_b + 5.0), (0.0, 1.05 * ymax)));
            let path = dir.join(format!("fig10_11_error_{v:.0}mps_{}.png", s.name()));
            figures::write_figure(
                &path,
                &format!("Seed 1 Figs. 10-11 replay: {v:.0} m/s, {}", s.name()),
                &[all, zoom],
                1,
                (1600, 1100),
            )?;
            written.push(path);
        }
    }
    Ok(written)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn quick() -> PaperOptions {
        PaperOptions::default()
    }

    #[test]
    fn replay_reaches_every_waypoint_and_the_filter_beats_the_raw_fixes() {
        let report = run(&quick()).unwrap();
        println!("{}", report.table());
        assert_eq!(report.runs.len(), 8);
        for r in &report.runs {
            let m = &r.metrics;
            let order: Vec<usize> = m.reached.iter().map(|x| x.0).collect();
            assert_eq!(
                order,
                vec![0, 1, 2],
                "{} {} {}",
                r.speed_mps,
                r.strategy,
                r.source.name()
            );
            assert!(m.time_s.is_some());
            if let (Some(raw), Some(kf)) = (m.raw_rmse_m, m.kf_rmse_m) {
                assert!(kf <= 0.4 * raw, "{kf} vs {raw}");
            }
        }
        // Seed 1: fly-over overshoots more at the sharp turn B, and more at the higher speed.
        let ovr = |v: f64, s: WaypointSwitch| {
            report
                .runs
                .iter()
                .find(|r| {
                    r.speed_mps == v && r.strategy == s && r.source == NavSource::DeadReckoning
                })
                .unwrap()
                .metrics
                .overshoot_m[1]
        };
        assert!(ovr(75.0, WaypointSwitch::FlyOver) > ovr(75.0, WaypointSwitch::FlyBy));
        assert!(ovr(100.0, WaypointSwitch::FlyOver) > ovr(75.0, WaypointSwitch::FlyOver));
    }

    #[test]
    fn replay_is_deterministic_for_a_seed() {
        let opts = PaperOptions {
            speeds_mps: vec![100.0],
            strategies: vec![WaypointSwitch::FlyBy],
            ..quick()
        };
        let a = run(&opts).unwrap();
        let b = run(&opts).unwrap();
        assert_eq!(a.runs[1].samples, b.runs[1].samples);
        let c = run(&PaperOptions { seed: 2, ..opts }).unwrap();
        assert_ne!(a.runs[1].samples, c.runs[1].samples);
    }

    #[test]
    fn without_noise_dead_reckoning_is_the_truth() {
        let opts = PaperOptions {
            speeds_mps: vec![75.0],
            strategies: vec![WaypointSwitch::FlyBy],
            ..quick()
        };
        let r = &run(&opts).unwrap().runs[0];
        assert_eq!(r.source, NavSource::DeadReckoning);
        for s in &r.samples {
            assert!((Vector2::from(s.nav_m) - Vector2::from(s.truth_m)).norm() < 1e-6);
        }
    }
}
