//! ESKF scenarios: the estimator runs beside a flight of the pure simulator, on the same sensor
//! frames the autopilot receives, and is scored against the simulator's ground truth. The
//! vehicle flies on truth (the autopilot's scenarios, or the cascade controller on a scripted
//! trajectory), so the estimator's errors cannot feed back into the flight.
//!
//! Run with `cargo test --release -p autopilot --test eskf_scenarios -- --nocapture` to see the
//! numbers each scenario prints.

use std::time::Instant;

use autopilot::control::cascade::Cascade;
use autopilot::control::mixer::Mixer;
use autopilot::control::ThrustLimits;
use autopilot::core::{Autopilot, FlightStatus, StepInput};
use autopilot::estimation::eskf::frontend::StepFusions;
use autopilot::estimation::eskf::gps::GpsObservation;
use autopilot::estimation::eskf::{
    ErrorSigmas, Eskf, EskfParams, EstimatorFrontEnd, InitialSigmas, NominalState,
};
use autopilot::navigation::trajectory::MinJerkSegment;
use autopilot::params::AutopilotParams;
use autopilot::types::{NavState, PositionSetpoint};
use link::airframe::{Airframe, VehicleDoc};
use link::geo::LocalFrame;
use link::hil::GpsFix;
use missions::scenario::Scenario;
use nalgebra::{UnitQuaternion, Vector3};
use simulator::params::SimSection;
use simulator::{Frame, SimConfig, Simulation};

const FRAME_US: u64 = 4000;
const FRAME_S: f64 = 0.004;

/// Root mean square accumulator.
#[derive(Debug, Default, Clone, Copy)]
struct Rms {
    sum_sq: f64,
    n: u64,
}

impl Rms {
    fn add(&mut self, e: f64) {
        self.sum_sq += e * e;
        self.n += 1;
    }
    fn get(&self) -> f64 {
        (self.sum_sq / self.n.max(1) as f64).sqrt()
    }
}

/// A scripted flight: take off at `takeoff_s`, climb to `alt_m`, hold `hold_s`, then (if
/// `circle` is set) fly a horizontal circle starting at the hover point.
#[derive(Debug, Clone, Copy)]
struct Plan {
    takeoff_s: f64,
    alt_m: f64,
    hold_s: f64,
    circle: Option<Circle>,
}

#[derive(Debug, Clone, Copy)]
struct Circle {
    radius_m: f64,
    speed_mps: f64,
    /// The angular speed ramps up linearly over this time.
    ramp_s: f64,
    /// Heading turns this many times per circle (0: stays north; 1: nose radially outwards).
    yaw_turns_per_circle: f64,
}

impl Plan {
    fn hover(alt_m: f64) -> Self {
        Self {
            takeoff_s: 4.0,
            alt_m,
            hold_s: f64::INFINITY,
            circle: None,
        }
    }

    fn circle(radius_m: f64, speed_mps: f64, yaw_turns_per_circle: f64) -> Self {
        Self {
            takeoff_s: 4.0,
            alt_m: 5.0,
            hold_s: 2.0,
            circle: Some(Circle {
                radius_m,
                speed_mps,
                ramp_s: 6.0,
                yaw_turns_per_circle,
            }),
        }
    }

    fn climb(&self) -> MinJerkSegment {
        MinJerkSegment::with_peak_speed(Vector3::zeros(), Vector3::new(0.0, 0.0, -self.alt_m), 1.5)
    }

    /// Seconds after take-off when the circle starts.
    fn circle_start_s(&self) -> f64 {
        self.climb().duration_s + self.hold_s
    }

    fn setpoint(&self, t_s: f64) -> PositionSetpoint {
        let climb = self.climb();
        let t = t_s - self.takeoff_s;
        if t < climb.duration_s {
            let (p, v, a) = climb.sample(t.max(0.0));
            return PositionSetpoint {
                pos_ned_m: p,
                vel_ff_ned_mps: v,
                acc_ff_ned_mps2: a,
                yaw_rad: 0.0,
                climb_override_mps: None,
                acceleration_only: [false; 3],
            };
        }
        let top = climb.to;
        let tc = t - self.circle_start_s();
        let Some(c) = self.circle.filter(|_| tc > 0.0) else {
            return PositionSetpoint::hold(top, 0.0);
        };
        let w = c.speed_mps / c.radius_m;
        let (th, dth, ddth) = if tc < c.ramp_s {
            (
                w * tc * tc / (2.0 * c.ramp_s),
                w * tc / c.ramp_s,
                w / c.ramp_s,
            )
        } else {
            (w * (tc - 0.5 * c.ramp_s), w, 0.0)
        };
        let center = top - Vector3::new(c.radius_m, 0.0, 0.0);
        let radial = Vector3::new(th.cos(), th.sin(), 0.0);
        let tangent = Vector3::new(-th.sin(), th.cos(), 0.0);
        PositionSetpoint {
            pos_ned_m: center + radial * c.radius_m,
            vel_ff_ned_mps: tangent * (c.radius_m * dth),
            acc_ff_ned_mps2: tangent * (c.radius_m * ddth) - radial * (c.radius_m * dth * dth),
            yaw_rad: (th * c.yaw_turns_per_circle + std::f64::consts::PI)
                .rem_euclid(std::f64::consts::TAU)
                - std::f64::consts::PI,
            climb_override_mps: None,
            acceleration_only: [false; 3],
        }
    }
}

/// Flies a [`Plan`] with the cascade controller on truth.
#[derive(Debug)]
struct TrajectoryPilot {
    cascade: Cascade,
    mixer: Mixer,
    plan: Plan,
    saturated: bool,
}

impl TrajectoryPilot {
    fn new(doc: &VehicleDoc, plan: Plan) -> Self {
        let params: AutopilotParams = doc.section("autopilot").unwrap();
        let c = &params.control;
        let a: &Airframe = &doc.airframe;
        let limits = ThrustLimits::for_airframe(a, c);
        Self {
            cascade: Cascade::new(c, a.mass_kg, Vector3::from(a.inertia_kgm2), limits),
            mixer: Mixer::new(a, c.idle_thrust_fraction, c.actuator_lead_gain),
            plan,
            saturated: false,
        }
    }

    fn motors(&mut self, truth: &NavState, t_s: f64) -> [f64; 4] {
        if t_s < self.plan.takeoff_s {
            return self.mixer.off(FRAME_S).motors;
        }
        let sp = self.plan.setpoint(t_s);
        let w = self.cascade.update(truth, &sp, FRAME_S, self.saturated);
        let m = self.mixer.mix(&w, FRAME_S);
        self.saturated = m.saturated;
        m.motors
    }
}

#[derive(Debug)]
enum Pilot {
    /// The autopilot's built-in scenario, started (first stepped) at `start_s` so that the
    /// estimator's ground alignment completes before the motors spin.
    Scenario {
        ap: Box<Autopilot>,
        start_s: f64,
    },
    Trajectory(Box<TrajectoryPilot>),
}

/// One frame's outcome.
#[derive(Debug, Clone, Copy)]
struct StepRecord {
    t_s: f64,
    truth: NavState,
    /// The estimate whether valid or not (`None` before the alignment).
    est: Option<NavState>,
    valid: bool,
    fusions: StepFusions,
    /// GPS fix (as delivered by the simulator) minus truth at its measurement time.
    gps_raw_err: Option<Vector3<f64>>,
    in_air: bool,
}

impl StepRecord {
    fn pos_err(&self) -> Option<Vector3<f64>> {
        self.est.map(|e| e.pos_ned_m - self.truth.pos_ned_m)
    }
    fn att_err_deg(&self) -> Option<f64> {
        self.est
            .map(|e| e.attitude.angle_to(&self.truth.attitude).to_degrees())
    }
}

#[derive(Debug)]
struct Rig {
    sim: Simulation,
    fe: EstimatorFrontEnd,
    pilot: Pilot,
    local: LocalFrame,
    truth_pos: Vec<Vector3<f64>>,
}

fn x500() -> VehicleDoc {
    VehicleDoc::load("x500").unwrap()
}

/// The x500's estimator parameters (the defaults plus its drag model).
fn x500_eskf_params() -> EskfParams {
    let params: AutopilotParams = x500().section("autopilot").unwrap();
    params.eskf
}

/// The x500's simulator section with `tweak` applied.
fn simulation(doc: &VehicleDoc, seed: u64, tweak: impl FnOnce(&mut SimSection)) -> Simulation {
    let mut section: SimSection = doc.section("simulator").unwrap();
    tweak(&mut section);
    let config = SimConfig {
        seed,
        section,
        ..SimConfig::default()
    };
    Simulation::new(doc, config).unwrap()
}

impl Rig {
    fn new(sim: Simulation, pilot: Pilot) -> Self {
        let home = sim.config().home;
        Self {
            local: LocalFrame::new(home),
            fe: EstimatorFrontEnd::new(x500_eskf_params(), Some(home)),
            sim,
            pilot,
            truth_pos: Vec::new(),
        }
    }

    fn trajectory(seed: u64, plan: Plan, tweak: impl FnOnce(&mut SimSection)) -> Self {
        let doc = x500();
        let sim = simulation(&doc, seed, tweak);
        Self::new(
            sim,
            Pilot::Trajectory(Box::new(TrajectoryPilot::new(&doc, plan))),
        )
    }

    fn scenario(seed: u64, name: &str) -> Self {
        let doc = x500();
        let sim = simulation(&doc, seed, |_| {});
        let home = sim.config().home;
        // The vehicle flies on truth; the estimator under test runs alongside on the same frames.
        let ap = Autopilot::new(
            &doc,
            None,
            Some(autopilot::params::StateSourceKind::Truth),
            Some(home),
            Some(Scenario::builtin(name).unwrap()),
        )
        .unwrap();
        Self::new(
            sim,
            Pilot::Scenario {
                ap: Box::new(ap),
                start_s: 3.0,
            },
        )
    }

    fn t_s(&self) -> f64 {
        self.sim.time_s()
    }

    fn done(&self) -> bool {
        match &self.pilot {
            Pilot::Scenario { ap, .. } => ap.status() == FlightStatus::Landed,
            Pilot::Trajectory(_) => false,
        }
    }

    /// One frame, feeding the estimator the simulator's frame.
    fn step(&mut self) -> StepRecord {
        self.step_with(|fe, f| {
            fe.step(&f.sensors, f.gps.as_ref());
        })
    }

    /// One frame; `feed` decides what the estimator sees.
    fn step_with(&mut self, feed: impl FnOnce(&mut EstimatorFrontEnd, &Frame)) -> StepRecord {
        let frame = self.sim.frame().clone();
        let t_s = frame.sensors.time_us as f64 * 1e-6;
        let truth = NavState {
            time_us: frame.truth.time_us,
            pos_ned_m: self.local.to_ned(&frame.truth.position),
            vel_ned_mps: frame.truth.vel_ned_mps,
            attitude: frame.truth.attitude,
            rates_frd_radps: frame.truth.rates_frd_radps,
        };
        debug_assert_eq!(
            self.truth_pos.len() as u64,
            frame.sensors.time_us / FRAME_US
        );
        self.truth_pos.push(truth.pos_ned_m);
        let gps_raw_err = frame.gps.map(|g| {
            let idx = (g.time_us / FRAME_US) as usize;
            self.local.to_ned(&g.position) - self.truth_pos[idx]
        });
        // The commander's in-air flag (the autopilot's land detector), here from the truth.
        let in_air = !self.sim.quad().on_ground;
        self.fe.set_in_air(in_air);
        feed(&mut self.fe, &frame);
        let motors = match &mut self.pilot {
            Pilot::Scenario { ap, start_s } => {
                if t_s >= *start_s {
                    let input =
                        StepInput::with_truth(&frame.sensors, frame.gps.as_ref(), &frame.truth);
                    ap.step(&input).command.motors
                } else {
                    [0.0; 4]
                }
            }
            Pilot::Trajectory(p) => p.motors(&truth, t_s),
        };
        self.sim.advance(&motors);
        assert!(!self.sim.crashed(), "the flight crashed at {t_s:.2} s");
        StepRecord {
            t_s,
            truth,
            est: self.fe.nav_state(),
            valid: self.fe.valid(),
            fusions: *self.fe.last_step(),
            gps_raw_err,
            in_air,
        }
    }

    /// Runs until `t_s`, calling `each` with every record.
    fn run_until(&mut self, t_s: f64, mut each: impl FnMut(&StepRecord)) {
        while self.t_s() < t_s - 1e-9 && !self.done() {
            let r = self.step();
            each(&r);
        }
    }
}

/// Accuracy metrics over a flight.
#[derive(Debug, Default)]
struct Accuracy {
    horizontal: Rms,
    vertical: Rms,
    attitude_deg: Rms,
    gps_horizontal: Rms,
    gps_vertical: Rms,
    fusions: u64,
    fusions_below_gate: u64,
}

impl Accuracy {
    fn add(&mut self, r: &StepRecord) {
        if let Some(e) = r.gps_raw_err {
            self.gps_horizontal.add(e.xy().norm());
            self.gps_vertical.add(e.z);
        }
        if !r.valid {
            return;
        }
        let e = r.pos_err().unwrap();
        self.horizontal.add(e.xy().norm());
        self.vertical.add(e.z);
        self.attitude_deg.add(r.att_err_deg().unwrap());
        let f = &r.fusions;
        for ratio in [
            f.gps_pos.map(|x| x.test_ratio),
            f.gps_vel.map(|x| x.test_ratio),
            f.baro.map(|x| x.test_ratio),
            f.mag.map(|x| x.test_ratio),
            f.mag_field.map(|x| x.test_ratio),
            f.drag.map(|x| x.test_ratio),
        ]
        .into_iter()
        .flatten()
        {
            self.fusions += 1;
            self.fusions_below_gate += u64::from(ratio < 1.0);
        }
    }

    fn below_gate_fraction(&self) -> f64 {
        self.fusions_below_gate as f64 / self.fusions.max(1) as f64
    }

    fn print(&self, name: &str) {
        println!(
            "{name}: position RMSE horizontal {:.3} m (raw GPS {:.3} m), vertical {:.3} m (raw GPS {:.3} m); \
             attitude RMS {:.3} deg; test ratio < 1 in {:.2} % of {} fusions",
            self.horizontal.get(),
            self.gps_horizontal.get(),
            self.vertical.get(),
            self.gps_vertical.get(),
            self.attitude_deg.get(),
            100.0 * self.below_gate_fraction(),
            self.fusions
        );
    }

    fn assert_meets_the_accuracy_targets(&self, name: &str) {
        assert!(self.horizontal.n > 1000, "{name}: too few valid samples");
        assert!(self.horizontal.get() <= 0.5, "{name}");
        assert!(
            self.horizontal.get() <= 0.5 * self.gps_horizontal.get(),
            "{name}: horizontal"
        );
        assert!(self.vertical.get() <= 0.5, "{name}");
        assert!(
            self.vertical.get() <= 0.5 * self.gps_vertical.get(),
            "{name}: vertical"
        );
        assert!(self.attitude_deg.get() <= 1.0, "{name}: attitude");
        assert!(self.below_gate_fraction() >= 0.99, "{name}: test ratios");
    }
}

fn print_counters(name: &str, fe: &EstimatorFrontEnd) {
    let s = fe.stats();
    println!(
        "{name}: accepted/rejected gps pos {}/{} vel {}/{} baro {}/{} mag {}/{}; inputs {:?}",
        s.gps_pos.accepted,
        s.gps_pos.rejected,
        s.gps_vel.accepted,
        s.gps_vel.rejected,
        s.baro.accepted,
        s.baro.rejected,
        s.mag.accepted,
        s.mag.rejected,
        s.inputs
    );
}

// ---------------------------------------------------------------------------------------------

/// (6) Hover and box: RMSE against truth, against the raw GPS, attitude, gating statistics.
#[test]
fn hover_and_box_are_more_accurate_than_the_raw_gps() {
    for (name, seed) in [("hover", 21), ("box", 22)] {
        let mut rig = Rig::scenario(seed, name);
        let mut all = Accuracy::default();
        let mut air = Accuracy::default();
        rig.run_until(120.0, |r| {
            all.add(r);
            if r.in_air {
                air.add(r);
            }
        });
        assert!(rig.done(), "{name} did not land");
        println!("--- {name} (seed {seed}), {:.1} s", rig.t_s());
        all.print(&format!("{name} (valid period)"));
        air.print(&format!("{name} (in the air)"));
        print_counters(name, &rig.fe);
        all.assert_meets_the_accuracy_targets(name);
        let i = rig.fe.stats().inputs;
        assert_eq!(
            i.imu_non_finite + i.imu_out_of_range + i.imu_gaps + i.gps_invalid + i.gps_resets,
            0,
            "clean sensors: nothing refused"
        );
    }
}

/// The same accuracy figures on a longer, faster flight: a 10 m circle at 3 m/s with the heading
/// turning.
#[test]
fn circle_flight_is_more_accurate_than_the_raw_gps() {
    let mut rig = Rig::trajectory(23, Plan::circle(10.0, 3.0, 1.0), |_| {});
    let mut acc = Accuracy::default();
    rig.run_until(90.0, |r| {
        if r.t_s > 15.0 {
            acc.add(r);
        }
    });
    acc.print("circle 10 m at 3 m/s (after 15 s)");
    print_counters("circle", &rig.fe);
    acc.assert_meets_the_accuracy_targets("circle");
}

/// (1) Mid-flight, the filter is re-initialised 10 m and 30 degrees away from the truth, with
/// matching uncertainty. It converges to 1 m and 3 degrees: within 10 s with the drag fused
/// (EKF2_DRAG_CTRL, the default; this is what the drag fusion buys: the body-frame specific
/// force against GPS velocity makes heading and tilt observable in a hover), ~29 s on GPS and
/// mag alone.
#[test]
fn converges_from_a_poor_initial_guess() {
    let mut rig = Rig::trajectory(31, Plan::hover(5.0), |_| {});
    rig.fe.set_params(&EskfParams {
        drag_fusion: true,
        ..x500_eskf_params()
    });
    rig.run_until(15.0, |_| {});
    let offset = Vector3::new(8.0, -5.0, 3.0);
    {
        let eskf = rig.fe.eskf_mut().expect("aligned");
        let x = *eskf.nominal();
        let params = eskf.params().clone();
        let wrong = NominalState {
            pos_ned_m: x.pos_ned_m + offset,
            attitude: UnitQuaternion::from_euler_angles(0.0, 0.0, 30f64.to_radians()) * x.attitude,
            ..x
        };
        eskf.reset(
            wrong,
            &InitialSigmas {
                pos_ned_m: Vector3::repeat(10.0),
                vel_ned_mps: Vector3::repeat(1.0),
                attitude_rad: Vector3::new(0.05, 0.05, 30f64.to_radians()),
                accel_bias_mps2: params.init_accel_bias_sigma_mps2,
                gyro_bias_radps: params.init_gyro_bias_sigma_radps,
            },
        );
    }
    let first = rig.step();
    println!(
        "poor guess: position error {:.2} m, heading error {:.1} deg",
        first.pos_err().unwrap().norm(),
        first.att_err_deg().unwrap()
    );
    let mut converged_at: Option<f64> = None;
    let mut worst_after = (0.0f64, 0.0f64);
    rig.run_until(45.0, |r| {
        let (ep, ea) = (r.pos_err().unwrap().norm(), r.att_err_deg().unwrap());
        let inside = ep < 1.0 && ea < 3.0;
        match (inside, converged_at) {
            (true, None) => converged_at = Some(r.t_s),
            (false, Some(_)) => converged_at = None,
            _ => {}
        }
        if r.t_s > 25.0 {
            worst_after = (worst_after.0.max(ep), worst_after.1.max(ea));
        }
    });
    let t = converged_at.expect("converged");
    println!(
        "poor guess: within 1 m / 3 deg from {:.2} s after the reset and stayed; worst from 10 s on {:.3} m, {:.3} deg",
        t - 15.0,
        worst_after.0,
        worst_after.1
    );
    assert!(t - 15.0 < 10.0, "converged in {:.1} s", t - 15.0);
    assert!(worst_after.0 < 1.0 && worst_after.1 < 3.0);
    assert!(rig.fe.valid());
}

/// The flight for the bias scenarios: 60 s after take-off, most of it on a 10 m circle at 3 m/s
/// with the heading turning twice per circle (0.6 rad/s), so that a horizontal accelerometer
/// bias (body-fixed) is separable from a tilt error (earth-fixed).
fn fly_with_biases(
    seed: u64,
    accel_bias: Vector3<f64>,
    gyro_bias: Vector3<f64>,
) -> (Rig, Vec<(f64, NominalState)>) {
    let plan = Plan::circle(10.0, 3.0, 2.0);
    let mut rig = Rig::trajectory(seed, plan, |s| {
        s.sensors.accel_bias_random_walk_mps3_per_rthz = 0.0;
        s.sensors.gyro_bias_random_walk_radps2_per_rthz = 0.0;
        s.sensors.accel_initial_bias_sigma_mps2 = 0.0;
        s.sensors.gyro_initial_bias_sigma_radps = 0.0;
    });
    rig.sim.sensors_mut().accel_bias_mps2 = accel_bias;
    rig.sim.sensors_mut().gyro_bias_radps = gyro_bias;
    let start = plan.takeoff_s;
    let mut samples = vec![];
    let mut next = start;
    let end = start + 60.0;
    while rig.t_s() < end + 1e-9 {
        rig.step();
        if rig.t_s() >= next - 1e-9 {
            if let Some(e) = rig.fe.eskf() {
                samples.push((rig.t_s() - start, *e.nominal()));
            }
            next += 10.0;
        }
    }
    (rig, samples)
}

/// Prints a bias estimate through the flight and at its end (`prec` decimals), the filter's
/// 1-sigma beside it, and asserts that the end's largest error component is below `tolerance`.
#[allow(clippy::too_many_arguments)]
fn assert_bias_estimated(
    what: &str,
    unit: &str,
    prec: usize,
    truth: Vector3<f64>,
    tolerance: f64,
    (rig, samples): (Rig, Vec<(f64, NominalState)>),
    bias: fn(&NominalState) -> Vector3<f64>,
    sigma: fn(&ErrorSigmas) -> Vector3<f64>,
) {
    for (t, x) in &samples {
        let (b, e) = (bias(x), bias(x) - truth);
        println!(
            "{what} at {t:5.1} s of flight: estimate [{:+.prec$} {:+.prec$} {:+.prec$}] {unit}, error [{:+.prec$} {:+.prec$} {:+.prec$}]",
            b.x, b.y, b.z, e.x, e.y, e.z
        );
    }
    let eskf = rig.fe.eskf().unwrap();
    let err = bias(eskf.nominal()) - truth;
    println!(
        "{what} after 60 s: error max {:.prec$} {unit}, filter 1-sigma {:.prec$?}",
        err.amax(),
        sigma(&eskf.sigmas()).as_slice()
    );
    assert!(err.amax() < tolerance, "{err}");
}

/// (2) A 0.1 m/s^2 accelerometer bias on every axis is estimated to 0.01 m/s^2 after 60 s of
/// flight with GPS.
#[test]
fn accelerometer_bias_is_estimated_in_flight() {
    let truth = Vector3::new(0.1, -0.1, 0.1);
    assert_bias_estimated(
        "accel bias",
        "m/s^2",
        4,
        truth,
        0.01,
        fly_with_biases(41, truth, Vector3::zeros()),
        |x| x.accel_bias_frd_mps2,
        |s| s.accel_bias_frd_mps2,
    );
}

/// (3) A 0.01 rad/s gyro bias on every axis is estimated to 0.001 rad/s.
#[test]
fn gyro_bias_is_estimated_in_flight() {
    let truth = Vector3::new(0.01, -0.01, 0.01);
    assert_bias_estimated(
        "gyro bias",
        "rad/s",
        5,
        truth,
        0.001,
        fly_with_biases(42, Vector3::zeros(), truth),
        |x| x.gyro_bias_frd_radps,
        |s| s.gyro_bias_frd_radps,
    );
}

/// Moves a fix by `offset_ned_m`.
fn shifted(local: &LocalFrame, g: &GpsFix, offset_ned_m: Vector3<f64>) -> GpsFix {
    GpsFix {
        position: local.to_geodetic(&(local.to_ned(&g.position) + offset_ned_m)),
        ..*g
    }
}

/// (4) A 50 m GPS jump lasting 2 s is rejected and moves the estimate less than 0.5 m; a
/// permanent jump is accepted by a position reset after `gps_reset_timeout_s`.
#[test]
fn a_50_m_gps_glitch_is_rejected() {
    let mut rig = Rig::trajectory(51, Plan::hover(5.0), |_| {});
    rig.run_until(20.0, |_| {});
    let before = rig.fe.stats();
    let err_before = rig.step().pos_err().unwrap();
    let jump = Vector3::new(50.0, 0.0, 0.0);
    let local = rig.local;
    let mut worst: f64 = 0.0;
    let mut lowest_ratio = f64::INFINITY;
    while rig.t_s() < 22.0 {
        let r = rig.step_with(|fe, f| {
            let g = f.gps.map(|g| shifted(&local, &g, jump));
            fe.step(&f.sensors, g.as_ref());
        });
        worst = worst.max((r.pos_err().unwrap() - err_before).norm());
        if let Some(rep) = r.fusions.gps_pos {
            lowest_ratio = lowest_ratio.min(rep.test_ratio);
        }
    }
    rig.run_until(27.0, |r| {
        worst = worst.max((r.pos_err().unwrap() - err_before).norm());
    });
    let after = rig.fe.stats();
    let rejected = after.gps_pos.rejected - before.gps_pos.rejected;
    println!(
        "glitch: {rejected} GPS positions rejected (lowest test ratio {lowest_ratio:.0}), estimate moved at most \
         {worst:.3} m (error before {:.3} m)",
        err_before.norm(),
    );
    assert_eq!(rejected, 20, "every glitched fix is rejected");
    assert_eq!(after.inputs.gps_resets, 0);
    assert!(worst < 0.5, "{worst}");
    assert!(rig.fe.valid());

    // A permanent jump: the filter resets to GPS after the timeout and trusts it again.
    let t_jump = rig.t_s();
    let mut reset_at = None;
    while rig.t_s() < t_jump + 10.0 {
        rig.step_with(|fe, f| {
            let g = f.gps.map(|g| shifted(&local, &g, jump));
            fe.step(&f.sensors, g.as_ref());
        });
        if reset_at.is_none() && rig.fe.stats().inputs.gps_resets > 0 {
            reset_at = Some(rig.t_s() - t_jump);
        }
    }
    let est = rig.fe.nav_state().unwrap();
    let off = est.pos_ned_m - rig.local.to_ned(&rig.sim.frame().truth.position);
    println!(
        "permanent 50 m jump: position reset to GPS after {:.2} s; estimate now {:.2} m from the (true) pre-jump frame",
        reset_at.unwrap_or(f64::NAN),
        off.norm()
    );
    let reset_at = reset_at.expect("a reset");
    assert!((reset_at - rig.fe.params().gps_reset_timeout_s).abs() < 0.2);
    assert!((off - jump).norm() < 1.0);
}

/// (5) A 10 s GPS outage on a 20 m circle at 5 m/s drifts less than 5 m and recovers without a
/// jump: when the GPS returns, no single step moves the estimate error by more than 1 m, and it
/// is back within 1 m in 5 s. (The acceptable jump is the dead-reckoning drift itself: the first
/// fix after an outage is trusted because the position variance has grown; a drift below 1 m
/// makes every step below 1 m.)
#[test]
fn a_10_s_gps_outage_in_forward_flight() {
    let plan = Plan::circle(20.0, 5.0, 1.0);
    let mut rig = Rig::trajectory(61, plan, |_| {});
    let outage_start = 50.0;
    rig.run_until(outage_start, |_| {});
    let speed = rig.sim.frame().truth.vel_ned_mps.norm();
    let err0 = rig.step().pos_err().unwrap();
    let mut drift: f64 = 0.0;
    let mut valid_throughout = true;
    while rig.t_s() < outage_start + 10.0 {
        let r = rig.step_with(|fe, f| {
            fe.step(&f.sensors, None);
        });
        drift = drift.max(r.pos_err().unwrap().xy().norm());
        valid_throughout &= r.valid;
    }
    let sigma_end = rig.fe.eskf().unwrap().sigmas().pos_ned_m;
    let mut prev = rig.step().pos_err().unwrap();
    let back = rig.t_s();
    let mut max_jump: f64 = 0.0;
    let mut err_after_5_s = f64::NAN;
    let mut first_fusion = None;
    rig.run_until(back + 10.0, |r| {
        let e = r.pos_err().unwrap();
        max_jump = max_jump.max((e - prev).norm());
        prev = e;
        if first_fusion.is_none() && r.fusions.gps_pos.is_some() {
            first_fusion = r.fusions.gps_pos;
        }
        if (r.t_s - (back + 5.0)).abs() < 1e-6 {
            err_after_5_s = e.norm();
        }
    });
    println!(
        "outage at {speed:.1} m/s: error at start {:.3} m, max horizontal drift in 10 s {drift:.3} m \
         (filter 1-sigma at the end {:.2} / {:.2} m), valid throughout: {valid_throughout}",
        err0.xy().norm(),
        sigma_end.x,
        sigma_end.y
    );
    println!(
        "outage recovery: first fix test ratio {:.3}, largest one-step change of the error {max_jump:.3} m, \
         error 5 s after the return {err_after_5_s:.3} m",
        first_fusion.map_or(f64::NAN, |f| f.test_ratio)
    );
    assert!(speed > 4.5);
    assert!(drift < 5.0, "{drift}");
    assert!(
        first_fusion.is_some_and(|f| f.accepted),
        "the first fix is accepted"
    );
    assert!(max_jump < 1.0, "{max_jump}");
    assert!(err_after_5_s < 1.0);
    assert!(rig.fe.valid());
    assert!(
        valid_throughout,
        "the default dead-reckoning timeout covers 10 s"
    );
}

/// (7) NaN, absurd, duplicated, out-of-order and gapped inputs are counted and do not corrupt
/// the state.
#[test]
fn bad_inputs_are_counted_and_never_reach_the_state() {
    let mut rig = Rig::trajectory(71, Plan::hover(5.0), |_| {});
    rig.run_until(15.0, |_| {});
    let base = rig.fe.stats().inputs;
    let mut held: Option<Frame> = None;
    let mut worst_pos: f64 = 0.0;
    let mut worst_att: f64 = 0.0;
    let mut gps_to_repeat: Option<GpsFix> = None;
    let t0 = rig.t_s();
    while rig.t_s() < t0 + 10.0 {
        let k = ((rig.t_s() - t0) / FRAME_S).round() as u64;
        let r = rig.step_with(|fe, f| {
            let mut s = f.sensors;
            let mut gps = f.gps;
            match k {
                10 => s.accel_frd_mps2.x = f64::NAN,
                20 => s.gyro_frd_radps.y = f64::INFINITY,
                30 => s.accel_frd_mps2 = Vector3::new(0.0, 0.0, -300.0),
                40 => s.gyro_frd_radps = Vector3::new(50.0, 0.0, 0.0),
                50 => {
                    // The same frame twice.
                    fe.step(&s, gps.as_ref());
                }
                60 => held = Some(f.clone()),
                70 => {
                    // A frame from the past, after the current one.
                    fe.step(&s, gps.as_ref());
                    let old = held.as_ref().unwrap();
                    fe.step(&old.sensors, old.gps.as_ref());
                    return;
                }
                // A 0.3 s gap: the estimator hears nothing.
                500..=574 => return,
                _ => {}
            }
            if (900..1300).contains(&k) {
                // 1.6 s of bad GPS fixes, barometer and magnetometer values.
                if let Some(g) = gps.as_mut() {
                    match (k / 25) % 4 {
                        0 => g.position.lat_deg = f64::NAN,
                        1 => g.fix_type = 1,
                        2 => g.eph_m = 50.0,
                        _ => g.vel_ned_mps.x = f64::INFINITY,
                    }
                }
                if let Some(b) = s.baro.as_mut() {
                    b.pressure_alt_m = f64::NAN;
                }
                if let Some(m) = s.mag_frd_gauss.as_mut() {
                    m.x = f64::NEG_INFINITY;
                }
            }
            // A GPS fix delivered twice (the second time one frame later).
            if (600..900).contains(&k) {
                if let Some(g) = gps {
                    gps_to_repeat = Some(g);
                } else if let Some(g) = gps_to_repeat.take() {
                    gps = Some(g);
                }
            }
            fe.step(&s, gps.as_ref());
        });
        let x = rig.fe.nav_state().unwrap();
        assert!(
            x.pos_ned_m
                .iter()
                .chain(x.vel_ned_mps.iter())
                .all(|v| v.is_finite()),
            "state corrupted at frame {k}"
        );
        if k > 600 {
            worst_pos = worst_pos.max(r.pos_err().unwrap().norm());
            worst_att = worst_att.max(r.att_err_deg().unwrap());
        }
    }
    let s = rig.fe.stats().inputs;
    let d = |a: u64, b: u64| a - b;
    println!(
        "bad inputs: non-finite IMU {}, out-of-range IMU {}, duplicate frames {}, out-of-order frames {}, gaps {}, \
         GPS invalid {}, GPS stale {}, baro invalid {}, mag invalid {}",
        d(s.imu_non_finite, base.imu_non_finite),
        d(s.imu_out_of_range, base.imu_out_of_range),
        d(s.duplicate_frames, base.duplicate_frames),
        d(s.out_of_order_frames, base.out_of_order_frames),
        d(s.imu_gaps, base.imu_gaps),
        d(s.gps_invalid, base.gps_invalid),
        d(s.gps_stale, base.gps_stale),
        d(s.baro_invalid, base.baro_invalid),
        d(s.mag_invalid, base.mag_invalid),
    );
    println!(
        "bad inputs: worst error after the gap {worst_pos:.3} m, {worst_att:.3} deg; valid {}",
        rig.fe.valid()
    );
    assert_eq!(d(s.imu_non_finite, base.imu_non_finite), 2);
    assert_eq!(d(s.imu_out_of_range, base.imu_out_of_range), 2);
    assert_eq!(d(s.duplicate_frames, base.duplicate_frames), 1);
    assert_eq!(d(s.out_of_order_frames, base.out_of_order_frames), 1);
    assert_eq!(d(s.imu_gaps, base.imu_gaps), 1);
    assert!(d(s.gps_stale, base.gps_stale) >= 10, "repeated fixes");
    assert!(d(s.gps_invalid, base.gps_invalid) >= 15);
    assert!(d(s.baro_invalid, base.baro_invalid) >= 75);
    assert!(d(s.mag_invalid, base.mag_invalid) >= 75);
    assert!(worst_pos < 0.5, "{worst_pos}");
    // A 0.3 s blind gap leaves the attitude to be re-learnt from GPS velocity (the coast
    // inflates it by 0.1 rad/s x 0.3 s = 1.7 deg, 1 sigma).
    assert!(worst_att < 3.0, "{worst_att}");
}

/// Cost of a predict and of a GPS fusion (the criterion benchmark will refine this).
#[test]
fn predict_and_gps_fusion_are_fast() {
    let params = EskfParams::default();
    let x = NominalState::at_rest(
        Vector3::zeros(),
        UnitQuaternion::from_euler_angles(0.1, 0.05, 0.3),
    );
    let sigmas = InitialSigmas {
        pos_ned_m: Vector3::repeat(1.0),
        vel_ned_mps: Vector3::repeat(0.5),
        attitude_rad: Vector3::repeat(0.05),
        accel_bias_mps2: 0.1,
        gyro_bias_radps: 0.01,
    };
    let mut f = Eskf::new(params, x, &sigmas);
    let accel = Vector3::new(0.3, -0.2, -9.7);
    let gyro = Vector3::new(0.02, -0.01, 0.05);
    let n = 200_000;
    let t = Instant::now();
    for _ in 0..n {
        f.predict(std::hint::black_box(&accel), &gyro, 0.004)
            .unwrap();
    }
    let predict_ns = t.elapsed().as_nanos() as f64 / f64::from(n);
    let mut obs = GpsObservation {
        pos_ned_m: f.nominal().pos_ned_m,
        vel_ned_mps: f.nominal().vel_ned_mps,
        pos_sigma_ned_m: Vector3::new(0.5, 0.5, 0.8),
        vel_sigma_mps: 0.1,
        age_s: 0.05,
    };
    let m = 20_000;
    let t = Instant::now();
    for _ in 0..m {
        obs.pos_ned_m = f.nominal().pos_ned_m;
        let a = f
            .fuse_gps_position(std::hint::black_box(&obs), true)
            .unwrap();
        let b = f.fuse_gps_velocity(&obs).unwrap();
        std::hint::black_box((a, b));
    }
    let gps_ns = t.elapsed().as_nanos() as f64 / f64::from(m);
    println!("timing: predict {predict_ns:.0} ns, GPS position + velocity fusion {gps_ns:.0} ns");
    // Generous bounds: two shared cores; the benchmark owns the 1 us targets.
    assert!(predict_ns < 5_000.0 && gps_ns < 10_000.0);
}
