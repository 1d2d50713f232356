//! The pure simulation: one lockstep frame at a time, no sockets, no clocks.
//!
//! ```text
//! let mut sim = Simulation::new(&vehicle, config)?;
//! let mut frame = sim.frame().clone();        // sensors + truth at t = 0
//! loop {
//!     let motors = autopilot(frame);          // answer for time t
//!     frame = sim.advance(&motors).clone();   // integrate to t + 1/frame_rate, sample
//! }
//! ```
//! The same code runs behind the UDP node, in the autopilot's closed-loop tests, and in batch.

use link::airframe::{VehicleDoc, VehicleError, MOTOR_COUNT};
use link::geo::LocalFrame;
use link::hil::{GpsFix, SensorFrame, TruthState};
use link::vision::{FeatureFrame, StereoCamera};
use nalgebra::Vector3;
use serde::Serialize;

use crate::camera::StereoCameraSensor;
use crate::fault::Fault;
use crate::params::{SimConfig, SimSection};
use crate::physics::{ContactEvent, Quadrotor};
use crate::range::RangeSensor;
use crate::rng::Rng;
use crate::sensors::SensorSuite;
use crate::wind::WindModel;
use crate::world::{WorldMonitor, WorldSetupError};
use link::battery::BatteryReading;
use link::failure::{FailureType, FailureUnit};
use link::range::RangeScan;

use crate::battery::Battery;

/// What the simulator publishes for one instant.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    pub sensors: SensorFrame,
    pub gps: Option<GpsFix>,
    pub truth: TruthState,
    /// A range scan taken at this frame (with [`SimConfig::range_sensor`], at its rate).
    pub scan: Option<RangeScan>,
    /// A stereo feature frame delivered at this frame (with [`SimConfig::camera`], at its
    /// rate; taken its latency earlier, stamped with that time).
    pub features: Option<FeatureFrame>,
    /// The battery's reading at this frame (at `[simulator.battery] rate_hz`).
    pub battery: Option<BatteryReading>,
}

/// A contact event with its time.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ContactRecord {
    pub time_s: f64,
    pub kind: &'static str,
    pub vertical_speed_mps: f64,
    pub horizontal_speed_mps: f64,
    pub tilt_deg: f64,
}

/// FNV-1a over the bit patterns of the truth state: two runs agree bit for bit iff their hashes
/// agree (up to a 2^-64 collision).
#[derive(Debug, Clone, Copy)]
pub struct TruthHash(u64);

impl TruthHash {
    fn new() -> Self {
        Self(0xCBF2_9CE4_8422_2325)
    }
    fn add(&mut self, v: f64) {
        for b in v.to_bits().to_le_bytes() {
            self.0 ^= u64::from(b);
            self.0 = self.0.wrapping_mul(0x0000_0100_0000_01B3);
        }
    }
    pub fn hex(&self) -> String {
        format!("{:016x}", self.0)
    }
}

#[derive(Debug)]
pub struct Simulation {
    quad: Quadrotor,
    sensors: SensorSuite,
    wind: WindModel,
    local: LocalFrame,
    frame_us: u64,
    substeps: u32,
    physics_dt_s: f64,
    time_us: u64,
    current: Frame,
    hash: TruthHash,
    pub contacts: Vec<ContactRecord>,
    config: SimConfig,
    faults: Vec<Fault>,
    motor_failed: [bool; MOTOR_COUNT],
    /// Faults applied so far, with their time.
    pub applied_faults: Vec<(f64, String)>,
    /// The world's collision check and scoring (with `config.world`).
    world: Option<WorldMonitor>,
    range: Option<RangeSensor>,
    camera: Option<StereoCameraSensor>,
    /// `[simulator.battery]` (None when not enabled), and when it was last read, us.
    battery: Option<Battery>,
    battery_read_us: Option<u64>,
    /// `battery-off`: no readings are sent (the pack still powers the motors).
    battery_failed: bool,
    /// `simlink-intermittent`: the node loses some of the link's datagrams.
    link_lossy: bool,
    /// When the battery cut the motors off, s.
    pub battery_cut_off_at_s: Option<f64>,
}

/// Error building a simulation.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    #[error(transparent)]
    Vehicle(#[from] VehicleError),
    #[error("{0}")]
    Config(String),
    #[error(transparent)]
    World(#[from] WorldSetupError),
}

impl Simulation {
    /// Builds a simulation from a vehicle document (its `[simulator]` section) and run options.
    /// `config.section` is replaced by the vehicle's section.
    pub fn from_vehicle(doc: &VehicleDoc, mut config: SimConfig) -> Result<Self, SimError> {
        let section: SimSection = doc.section("simulator")?;
        section
            .validate()
            .map_err(|(f, m)| doc.field_error(&f, m))?;
        config.section = section;
        // The shared `[camera]` table is checked whether or not this run uses it.
        camera_geometry(doc)?;
        Self::new(doc, config)
    }

    /// Builds a simulation with `config.section` as given (tests override sensors this way).
    pub fn new(doc: &VehicleDoc, config: SimConfig) -> Result<Self, SimError> {
        if config.frame_rate_hz == 0
            || config.physics_rate_hz == 0
            || !config.physics_rate_hz.is_multiple_of(config.frame_rate_hz)
        {
            return Err(SimError::Config(format!(
                "the physics rate ({} Hz) must be a multiple of the frame rate ({} Hz)",
                config.physics_rate_hz, config.frame_rate_hz
            )));
        }
        if config.physics_rate_hz < 1000 {
            return Err(SimError::Config(format!(
                "the physics rate must be at least 1000 Hz, got {}",
                config.physics_rate_hz
            )));
        }
        let mut rng = Rng::new(config.seed);
        let local = LocalFrame::new(config.home);
        let mut quad = Quadrotor::new(
            doc.airframe.clone(),
            config.section.drag.clone(),
            config.section.contact.clone(),
        );
        let world = match &config.world {
            Some(w) => {
                let m = WorldMonitor::new(w.clone(), doc.airframe.collision_radius_m())?;
                quad.set_pads(m.checker().pads());
                quad.rest_at(m.spawn_ned_m());
                Some(m)
            }
            None => None,
        };
        let sensors = SensorSuite::new(
            config.section.sensors.clone(),
            local,
            f64::from(config.frame_rate_hz),
            &mut rng,
        );
        let wind = WindModel::new(config.wind, rng.fork(5));
        // The camera's stream forks from the same state as the range sensor's (with another
        // salt): each is the same whether or not the other is on.
        let mut camera_parent = rng.clone();
        // Forked after the others: switching it on changes no other stream.
        let range = config
            .range_sensor
            .then(|| RangeSensor::new(config.section.range_sensor.clone(), rng.fork(6)));
        let camera = if config.camera {
            Some(StereoCameraSensor::new(
                camera_geometry(doc)?,
                config.section.camera.clone(),
                world.as_ref().map(|w| w.checker().world()),
                camera_parent.fork(7),
            ))
        } else {
            None
        };
        let battery = config.section.battery.enabled.then(|| {
            let mut p = config.section.battery.clone();
            if let Some(c) = config.battery_charge {
                p.initial_charge = c.clamp(0.0, 1.0);
            }
            Battery::new(p)
        });
        let mut sim = Self {
            quad,
            sensors,
            wind,
            local,
            frame_us: 1_000_000 / u64::from(config.frame_rate_hz),
            substeps: config.physics_rate_hz / config.frame_rate_hz,
            physics_dt_s: 1.0 / f64::from(config.physics_rate_hz),
            time_us: 0,
            current: Frame {
                sensors: SensorFrame {
                    time_us: 0,
                    accel_frd_mps2: Vector3::zeros(),
                    gyro_frd_radps: Vector3::zeros(),
                    mag_frd_gauss: None,
                    baro: None,
                },
                gps: None,
                scan: None,
                features: None,
                battery: None,
                truth: TruthState {
                    time_us: 0,
                    attitude: Default::default(),
                    rates_frd_radps: Vector3::zeros(),
                    position: config.home,
                    vel_ned_mps: Vector3::zeros(),
                    accel_ned_mps2: Vector3::zeros(),
                },
            },
            hash: TruthHash::new(),
            contacts: Vec::new(),
            config,
            faults: Vec::new(),
            motor_failed: [false; MOTOR_COUNT],
            applied_faults: Vec::new(),
            world,
            range,
            camera,
            battery,
            battery_read_us: None,
            battery_failed: false,
            link_lossy: false,
            battery_cut_off_at_s: None,
        };
        sim.sample();
        Ok(sim)
    }

    /// The frame for the current time (sent to the autopilot, answered by `advance`).
    pub fn frame(&self) -> &Frame {
        &self.current
    }

    /// Applies the motor commands for one frame period, integrates, and samples the sensors at
    /// the new time.
    pub fn advance(&mut self, motors: &[f64; MOTOR_COUNT]) -> &Frame {
        self.apply_due_faults();
        let mut motors = *motors;
        let no_power = self.battery.as_ref().is_some_and(Battery::cut_off);
        for (m, failed) in motors.iter_mut().zip(self.motor_failed) {
            if failed || no_power {
                *m = 0.0;
            }
        }
        let motors = &motors;
        let v_start = self.quad.state.vel_ned_mps;
        for k in 0..self.substeps {
            let s = &self.quad.state;
            let wind = self
                .wind
                .step(self.physics_dt_s, -s.pos_ned_m.z, &s.vel_ned_mps);
            let before = self.quad.state.pos_ned_m;
            if let Some(ev) = self.quad.step(motors, &wind, self.physics_dt_s) {
                self.record_contact(ev);
            }
            self.check_world(k, &before);
        }
        // The accelerometer reports the mean specific force over its sample period (a
        // delta-velocity IMU), so a contact impulse shorter than the period still shows.
        self.quad.accel_ned_mps2 =
            (self.quad.state.vel_ned_mps - v_start) * (1e6 / self.frame_us as f64);
        if let Some(b) = &mut self.battery {
            let was_cut = b.cut_off();
            let thrusts = self.quad.rotor_thrusts_n();
            b.step(
                self.frame_us as f64 * 1e-6,
                &thrusts,
                self.quad.airframe().weight_n(),
            );
            if b.cut_off() && !was_cut {
                self.battery_cut_off_at_s = Some((self.time_us + self.frame_us) as f64 * 1e-6);
            }
        }
        self.time_us += self.frame_us;
        self.sample();
        if let Some(w) = &mut self.world {
            let s = &self.quad.state;
            w.frame(self.time_us as f64 * 1e-6, &s.pos_ned_m, &s.vel_ned_mps);
        }
        &self.current
    }

    /// The world check of physics step `k` of this frame, which moved the body from `before`:
    /// a contact crashes the vehicle where it touched (motors cut, velocity and rates zeroed;
    /// the wreck falls from there), like a hard landing.
    fn check_world(&mut self, k: u32, before: &Vector3<f64>) {
        let Some(w) = &mut self.world else { return };
        if self.quad.crashed {
            return;
        }
        let t0_s = self.time_us as f64 * 1e-6 + f64::from(k) * self.physics_dt_s;
        let s = self.quad.state;
        let airborne = !self.quad.on_ground;
        let Some(hit) = w.physics_step(
            t0_s,
            self.physics_dt_s,
            before,
            &s.pos_ned_m,
            &s.vel_ned_mps,
            airborne,
        ) else {
            return;
        };
        let v = s.vel_ned_mps;
        let tilt = {
            let z = s.attitude.transform_vector(&Vector3::z());
            z.z.clamp(-1.0, 1.0).acos().to_degrees()
        };
        self.contacts.push(ContactRecord {
            time_s: hit.time_s,
            kind: "collision",
            vertical_speed_mps: v.z,
            horizontal_speed_mps: v.xy().norm(),
            tilt_deg: tilt,
        });
        let q = &mut self.quad;
        q.crashed = true;
        q.state.pos_ned_m = Vector3::from(hit.pos_ned_m);
        q.state.vel_ned_mps = Vector3::zeros();
        q.state.rates_frd_radps = Vector3::zeros();
    }

    /// The world's collision check and scoring, with `config.world`.
    pub fn world(&self) -> Option<&WorldMonitor> {
        self.world.as_ref()
    }

    /// A `simlink-intermittent` fault is on: the I/O shell should lose some datagrams.
    pub fn link_lossy(&self) -> bool {
        self.link_lossy
    }

    /// Schedules faults (see [`crate::fault`]).
    pub fn schedule_faults(&mut self, faults: &[Fault]) {
        self.faults.extend_from_slice(faults);
        self.faults.sort_by(|a, b| a.at_s.total_cmp(&b.at_s));
    }

    fn apply_due_faults(&mut self) {
        let now = self.time_s();
        while self.faults.first().is_some_and(|f| f.at_s <= now + 1e-9) {
            let f = self.faults.remove(0);
            let k = f.kind.kind;
            let faults = &mut self.sensors.faults;
            match f.kind.unit {
                FailureUnit::Motor(0) => self.motor_failed = [k == FailureType::Off; MOTOR_COUNT],
                FailureUnit::Motor(i) => {
                    if let Some(m) = self.motor_failed.get_mut(usize::from(i) - 1) {
                        *m = k == FailureType::Off;
                    }
                }
                FailureUnit::Gyro => faults.gyro = k,
                FailureUnit::Accel => faults.accel = k,
                FailureUnit::Mag => faults.mag = k,
                FailureUnit::Baro => faults.baro = k,
                FailureUnit::Gps => faults.gps = k,
                FailureUnit::Battery => self.battery_failed = k == FailureType::Off,
                FailureUnit::SimLink => self.link_lossy = k == FailureType::Intermittent,
                // The autopilot's (its ground-station links): not scheduled here.
                FailureUnit::Mavlink => continue,
            }
            let what = f.kind.to_string();
            self.applied_faults.push((now, what));
        }
    }

    fn record_contact(&mut self, ev: ContactEvent) {
        let t = (self.time_us as f64) * 1e-6;
        let rec = |kind, v, h, tilt| ContactRecord {
            time_s: t,
            kind,
            vertical_speed_mps: v,
            horizontal_speed_mps: h,
            tilt_deg: tilt,
        };
        self.contacts.push(match ev {
            ContactEvent::Touchdown {
                vertical_speed_mps,
                horizontal_speed_mps,
                tilt_deg,
            } => rec(
                "touchdown",
                vertical_speed_mps,
                horizontal_speed_mps,
                tilt_deg,
            ),
            ContactEvent::Crash {
                vertical_speed_mps,
                horizontal_speed_mps,
                tilt_deg,
            } => rec("crash", vertical_speed_mps, horizontal_speed_mps, tilt_deg),
            ContactEvent::Liftoff => rec("liftoff", 0.0, 0.0, 0.0),
        });
    }

    fn sample(&mut self) {
        let (sensors, gps) = self.sensors.sample(self.time_us, &self.quad);
        // GPS-denied: the fix was drawn (every stream as with GPS) and is not published.
        let gps = gps.filter(|_| !self.config.no_gps);
        let gps = match gps {
            Some(mut g) if self.config.gps_stamped_at_send => {
                g.time_us = self.time_us;
                Some(g)
            }
            g => g,
        };
        let s = &self.quad.state;
        for v in s
            .pos_ned_m
            .iter()
            .chain(s.vel_ned_mps.iter())
            .chain(s.rates_frd_radps.iter())
        {
            self.hash.add(*v);
        }
        for v in s.attitude.coords.iter() {
            self.hash.add(*v);
        }
        let world = self.world.as_ref().map(|w| w.checker().world());
        let scan = self
            .range
            .as_mut()
            .and_then(|r| r.sample(self.time_us, &s.pos_ned_m, &s.attitude, world));
        let features = self
            .camera
            .as_mut()
            .and_then(|c| c.sample(self.time_us, &s.pos_ned_m, &s.attitude));
        let battery = match &self.battery {
            Some(b) => {
                let period_us = (1e6 / b.params().rate_hz).round().max(1.0) as u64;
                let due = self
                    .battery_read_us
                    .is_none_or(|t| self.time_us >= t + period_us);
                if due {
                    self.battery_read_us = Some(self.time_us);
                }
                (due && !self.battery_failed).then(|| b.reading())
            }
            None => None,
        };
        self.current = Frame {
            sensors,
            gps,
            scan,
            features,
            battery,
            truth: TruthState {
                time_us: self.time_us,
                attitude: s.attitude,
                rates_frd_radps: s.rates_frd_radps,
                position: self.local.to_geodetic(&s.pos_ned_m),
                vel_ned_mps: s.vel_ned_mps,
                // Kinematic, in NED (PX4's reading of HIL_STATE_QUATERNION's xacc..zacc).
                accel_ned_mps2: s.attitude * self.quad.specific_force_frd()
                    + Vector3::new(0.0, 0.0, link::GRAVITY_MPS2),
            },
        };
    }

    /// The battery's reading now (None without `[simulator.battery]`).
    pub fn battery_reading(&self) -> Option<BatteryReading> {
        self.battery.as_ref().map(Battery::reading)
    }

    /// The stereo camera (with [`SimConfig::camera`]): its counters.
    pub fn camera(&self) -> Option<&StereoCameraSensor> {
        self.camera.as_ref()
    }

    pub fn time_s(&self) -> f64 {
        self.time_us as f64 * 1e-6
    }

    pub fn time_us(&self) -> u64 {
        self.time_us
    }

    pub fn frame_period_us(&self) -> u64 {
        self.frame_us
    }

    pub fn quad(&self) -> &Quadrotor {
        &self.quad
    }

    pub fn quad_mut(&mut self) -> &mut Quadrotor {
        &mut self.quad
    }

    pub fn sensors_mut(&mut self) -> &mut SensorSuite {
        &mut self.sensors
    }

    pub fn wind_mut(&mut self) -> &mut WindModel {
        &mut self.wind
    }

    pub fn local_frame(&self) -> &LocalFrame {
        &self.local
    }

    pub fn config(&self) -> &SimConfig {
        &self.config
    }

    pub fn crashed(&self) -> bool {
        self.quad.crashed
    }

    pub fn truth_hash(&self) -> String {
        self.hash.hex()
    }

    /// True position in the local NED frame, m.
    pub fn pos_ned_m(&self) -> Vector3<f64> {
        self.quad.state.pos_ned_m
    }
}

/// The vehicle file's `[camera]` table (its defaults without one), checked.
fn camera_geometry(doc: &VehicleDoc) -> Result<StereoCamera, SimError> {
    let g: StereoCamera = doc.section("camera")?;
    g.validate().map_err(|(f, m)| doc.field_error(&f, m))?;
    Ok(g)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::params::Sensors;

    fn sim(seed: u64) -> Simulation {
        let doc = VehicleDoc::load("x500").unwrap();
        Simulation::from_vehicle(
            &doc,
            SimConfig {
                seed,
                ..SimConfig::default()
            },
        )
        .unwrap()
    }

    /// `frames` frames of a slightly asymmetric climb from the 51st on: the truth hash and
    /// every frame.
    fn climb(s: &mut Simulation, frames: usize) -> (String, Vec<Frame>) {
        let mut out = vec![];
        for k in 0..frames {
            let u = if k > 50 { 0.8 } else { 0.0 };
            out.push(s.advance(&[u, u, u * 0.999, u]).clone());
        }
        (s.truth_hash(), out)
    }

    fn run(seed: u64, frames: usize) -> (String, Vec<Frame>) {
        climb(&mut sim(seed), frames)
    }

    #[test]
    fn same_seed_is_bit_identical_and_different_seed_differs() {
        let (h1, f1) = run(7, 500);
        let (h2, f2) = run(7, 500);
        let (h3, f3) = run(8, 500);
        assert_eq!(h1, h2);
        assert_eq!(f1, f2);
        assert_ne!(f1, f3, "the sensor noise depends on the seed");
        // Same commands: truth is identical across seeds (noise is only in the sensors).
        assert_eq!(h1, h3);
    }

    /// Sensor failures act on the outputs only: off removes them, stuck repeats the last one,
    /// wrong offsets it, garbage replaces it; the truth and every stream not failed are bit
    /// for bit those of a run without failures, and `ok` brings the sensor back on its own
    /// noise as if it had never failed.
    #[test]
    fn sensor_failures_change_only_the_failed_outputs() {
        let (h0, base) = run(7, 700);
        let mut s = sim(7);
        // 250 Hz frames: 1 s is frame 250.
        s.schedule_faults(
            &[
                "baro-stuck@1",
                "mag-off@1",
                "gps-wrong@1",
                "gyro-wrong@1",
                "baro-ok@2",
                "mag-ok@2",
                "gps-ok@2",
                "gyro-ok@2",
            ]
            .map(|f| Fault::parse(f).unwrap()),
        );
        let (h1, failed) = climb(&mut s, 700);
        assert_eq!(h0, h1, "the flight is the same");
        let mut stuck_baro = None;
        for (k, (a, b)) in base.iter().zip(&failed).enumerate() {
            let t = a.sensors.time_us as f64 * 1e-6;
            assert_eq!(a.truth, b.truth, "{k}");
            assert_eq!(a.sensors.accel_frd_mps2, b.sensors.accel_frd_mps2, "{k}");
            let during = t > 1.0 + 1e-9 && t < 2.0 - 1e-9;
            if !during && t > 2.05 {
                // Back, on the noise it would have had (the GPS after its latency).
                assert_eq!(a.sensors, b.sensors, "{k} at {t}");
                if a.gps.is_some_and(|g| g.time_us > 2_000_000) {
                    assert_eq!(a.gps, b.gps, "{k} at {t}");
                }
            }
            if during {
                assert_eq!(b.sensors.mag_frd_gauss, None, "mag off at {t}");
                let dg = b.sensors.gyro_frd_radps - a.sensors.gyro_frd_radps;
                assert!(
                    (dg - Vector3::repeat(0.1)).norm() < 1e-12,
                    "gyro wrong at {t}: {dg}"
                );
                if let Some(bb) = b.sensors.baro {
                    let v = *stuck_baro.get_or_insert(bb.pressure_alt_m);
                    assert_eq!(bb.pressure_alt_m, v, "baro stuck at {t}");
                }
            }
            if let (Some(ga), Some(gb)) = (a.gps, b.gps) {
                if ga.time_us > 1_000_000 && ga.time_us < 1_950_000 {
                    let d = s.local.to_ned(&gb.position) - s.local.to_ned(&ga.position);
                    assert!(
                        (d - Vector3::new(30.0, 0.0, 0.0)).norm() < 1e-3,
                        "gps wrong: {d}"
                    );
                }
            }
        }
        assert!(stuck_baro.is_some());
        // Garbage: spread over the sensor's range, from its own stream (repeatable).
        let garbage = |seed| {
            let mut s = sim(seed);
            s.schedule_faults(&[Fault::parse("accel-garbage@1").unwrap()]);
            climb(&mut s, 400).1
        };
        let g = garbage(7);
        assert_eq!(g, garbage(7));
        let spread = g[300..]
            .iter()
            .map(|f| f.sensors.accel_frd_mps2.norm())
            .fold(0.0, f64::max);
        assert!(spread > 40.0, "{spread}");
        assert_eq!(g[..250], base[..250]);
    }

    fn run_with(config: SimConfig, frames: usize) -> (String, Vec<Frame>) {
        let doc = VehicleDoc::load("x500").unwrap();
        let mut s = Simulation::from_vehicle(&doc, config).unwrap();
        s.schedule_faults(&[Fault::parse("gps-on@1").unwrap()]);
        climb(&mut s, frames)
    }

    /// The camera and GPS denial add or drop their own outputs and change nothing else: the
    /// truth, the IMU, baro, magnetometer, GPS (when sent) and range scans are bit for bit
    /// those of a run without them.
    #[test]
    fn the_camera_and_gps_denial_change_no_other_stream() {
        let cfg = |camera, no_gps, range_sensor| SimConfig {
            seed: 7,
            camera,
            no_gps,
            range_sensor,
            ..SimConfig::default()
        };
        let (h0, base) = run_with(cfg(false, false, true), 500);
        let (h1, cam) = run_with(cfg(true, false, true), 500);
        let (h2, denied) = run_with(cfg(true, true, true), 500);
        let (h3, cam_alone) = run_with(cfg(true, false, false), 500);
        assert_eq!((&h0, &h0, &h0), (&h1, &h2, &h3));
        for (k, (((a, b), c), d)) in base
            .iter()
            .zip(&cam)
            .zip(&denied)
            .zip(&cam_alone)
            .enumerate()
        {
            assert_eq!(
                (&a.sensors, &a.truth, &a.scan),
                (&b.sensors, &b.truth, &b.scan),
                "{k}"
            );
            assert_eq!((&a.sensors, &a.scan), (&c.sensors, &c.scan), "{k}");
            assert_eq!(a.gps, b.gps, "{k}");
            assert_eq!(a.features, None);
            // GPS-denied: none at all (even after the gps-on fault); the camera's frames
            // are as with GPS, and as without the range sensor.
            assert_eq!(c.gps, None, "{k}");
            assert_eq!(b.features, c.features, "{k}");
            assert_eq!(b.features, d.features, "{k}");
        }
        assert!(base.iter().filter(|f| f.gps.is_some()).count() > 15);
        // 2 s at 20 Hz: captures at 0 .. 1.952 s, each delivered 30 .. 34 ms later.
        let delivered: Vec<(u64, &FeatureFrame)> = cam
            .iter()
            .filter_map(|f| Some((f.sensors.time_us, f.features.as_ref()?)))
            .collect();
        assert_eq!(delivered.len(), 40);
        for (t, f) in &delivered {
            assert!(
                (30_000..34_000).contains(&(t - f.time_us)),
                "{t} {}",
                f.time_us
            );
        }
        // The x500 looks down: on the ground (its camera 6 cm below the centre) it sees
        // nothing, climbing it sees the ground grid.
        assert!(delivered[0].1.features.is_empty());
        let last = delivered.last().unwrap().1;
        assert!(!last.features.is_empty(), "{:?}", cam.last().unwrap().truth);
    }

    #[test]
    fn a_bad_camera_table_is_refused_naming_the_field() {
        let text = include_str!("../../link/vehicles/x500.toml")
            .replace("pitch_down_deg = 90.0", "pitch_down_deg = 95.0");
        let doc = VehicleDoc::parse("cam.toml", &text, false).unwrap();
        // Checked with the camera off too (the file is wrong whoever reads it).
        for camera in [false, true] {
            let e = Simulation::from_vehicle(
                &doc,
                SimConfig {
                    camera,
                    ..SimConfig::default()
                },
            )
            .unwrap_err()
            .to_string();
            assert!(
                e.contains("cam.toml") && e.contains("camera.pitch_down_deg"),
                "{e}"
            );
        }
        let text = include_str!("../../link/vehicles/x500.toml").replacen(
            "\n[simulator.drag]",
            "\n[simulator.camera]\nmax_features = 300\n\n[simulator.drag]",
            1,
        );
        let doc = VehicleDoc::parse("cam.toml", &text, false).unwrap();
        let e = Simulation::from_vehicle(&doc, SimConfig::default())
            .unwrap_err()
            .to_string();
        assert!(e.contains("simulator.camera.max_features"), "{e}");
    }

    #[test]
    fn rates_are_as_configured() {
        let mut s = sim(1);
        let (mut gps, mut baro, mut mag) = (0, 0, 0);
        let frames = 250 * 10;
        for _ in 0..frames {
            let f = s.advance(&[0.0; 4]);
            gps += usize::from(f.gps.is_some());
            baro += usize::from(f.sensors.baro.is_some());
            mag += usize::from(f.sensors.mag_frd_gauss.is_some());
        }
        assert!((99..=101).contains(&gps), "{gps}");
        assert!((499..=501).contains(&baro), "{baro}");
        assert!((499..=501).contains(&mag), "{mag}");
    }

    #[test]
    fn gps_arrives_after_its_latency() {
        let mut s = sim(1);
        let latency_us = (s.config().section.sensors.gps_latency_s * 1e6) as u64;
        for _ in 0..250 {
            let f = s.advance(&[0.0; 4]).clone();
            if let Some(g) = f.gps {
                // Delivered with the first frame at or after the measurement time + latency.
                let age = f.sensors.time_us - g.time_us;
                assert!(
                    age >= latency_us && age < latency_us + s.frame_period_us(),
                    "{age}"
                );
            }
        }
    }

    /// Noise statistics of a vehicle at rest match the configured parameters.
    #[test]
    fn sensor_noise_statistics_match_their_parameters() {
        let doc = VehicleDoc::load("x500").unwrap();
        let p = Sensors {
            gyro_bias_random_walk_radps2_per_rthz: 0.0,
            accel_bias_random_walk_mps3_per_rthz: 0.0,
            ..Sensors::default()
        };
        let mut cfg = SimConfig {
            seed: 11,
            ..SimConfig::default()
        };
        cfg.section.sensors = p.clone();
        let mut s = Simulation::new(&doc, cfg).unwrap();
        let gyro_bias = s.sensors.gyro_bias_radps;
        let accel_bias = s.sensors.accel_bias_mps2;
        let n = 250 * 200;
        let (mut g2, mut a2, mut gps_h2, mut gps_v2, mut baro2) = (0.0, 0.0, 0.0, 0.0, 0.0);
        let (mut ng, mut nb) = (0, 0);
        let mut gyro_mean = Vector3::zeros();
        let home_alt = s.config().home.alt_amsl_m;
        let local = *s.local_frame();
        for _ in 0..n {
            let f = s.advance(&[0.0; 4]).clone();
            let eg = f.sensors.gyro_frd_radps - gyro_bias;
            gyro_mean += eg;
            g2 += eg.x * eg.x;
            let ea =
                f.sensors.accel_frd_mps2 - accel_bias - Vector3::new(0.0, 0.0, -link::GRAVITY_MPS2);
            a2 += ea.y * ea.y;
            if let Some(g) = f.gps {
                let e = local.to_ned(&g.position);
                gps_h2 += e.x * e.x;
                gps_v2 += e.z * e.z;
                ng += 1;
            }
            if let Some(b) = f.sensors.baro {
                baro2 += (b.pressure_alt_m - home_alt).powi(2);
                nb += 1;
            }
        }
        let nf = n as f64;
        let rate: f64 = 250.0;
        let expect_g = p.gyro_noise_density_radps_per_rthz * rate.sqrt();
        let expect_a = p.accel_noise_density_mps2_per_rthz * rate.sqrt();
        let within = |got: f64, want: f64, tol: f64| (got / want - 1.0).abs() < tol;
        assert!((gyro_mean / nf).norm() < 3.0 * expect_g / nf.sqrt() * 2.0);
        assert!(
            within((g2 / nf).sqrt(), expect_g, 0.02),
            "gyro {} vs {expect_g}",
            (g2 / nf).sqrt()
        );
        assert!(
            within((a2 / nf).sqrt(), expect_a, 0.02),
            "accel {} vs {expect_a}",
            (a2 / nf).sqrt()
        );
        assert!(within(
            (gps_h2 / ng as f64).sqrt(),
            p.gps_horizontal_sigma_m,
            0.05
        ));
        assert!(within(
            (gps_v2 / ng as f64).sqrt(),
            p.gps_vertical_sigma_m,
            0.05
        ));
        assert!(within((baro2 / nb as f64).sqrt(), p.baro_sigma_m, 0.05));
    }

    #[test]
    fn bias_random_walk_grows_as_the_square_root_of_time() {
        // Many independent walks: the spread after T seconds is density * sqrt(T).
        let doc = VehicleDoc::load("x500").unwrap();
        let walks = 200;
        let t_s = 20.0;
        let mut sq = 0.0;
        let mut density = 0.0;
        for seed in 0..walks {
            let mut cfg = SimConfig {
                seed,
                ..SimConfig::default()
            };
            cfg.section.sensors.gyro_initial_bias_sigma_radps = 0.0;
            density = cfg.section.sensors.gyro_bias_random_walk_radps2_per_rthz;
            let mut s = Simulation::new(&doc, cfg).unwrap();
            for _ in 0..(250.0 * t_s) as usize {
                s.advance(&[0.0; 4]);
            }
            sq += s.sensors.gyro_bias_radps.x.powi(2);
        }
        let spread = (sq / walks as f64).sqrt();
        let expected = density * f64::sqrt(t_s);
        assert!(
            (spread / expected - 1.0).abs() < 0.2,
            "{spread} vs {expected}"
        );
    }

    #[test]
    fn a_failed_motor_makes_no_thrust_and_gps_can_be_switched_off() {
        let mut s = sim(1);
        s.schedule_faults(&[
            Fault::parse("motor1-off@0.1").unwrap(),
            Fault::parse("gps-off@0.1").unwrap(),
        ]);
        let mut gps_after = 0;
        for _ in 0..250 {
            let f = s.advance(&[1.0; 4]).clone();
            if s.time_s() > 0.2 && f.gps.is_some() {
                gps_after += 1;
            }
        }
        assert!(s.quad().state.rotor[0] < 1e-6, "motor 1 spun down");
        assert!(s.quad().state.rotor[1] > 0.0);
        assert_eq!(gps_after, 0);
        assert_eq!(s.applied_faults.len(), 2);
    }

    #[test]
    fn the_battery_is_read_at_its_rate_drains_with_thrust_and_stops_the_motors_when_empty() {
        let doc = VehicleDoc::load("x500").unwrap();
        let mut s = Simulation::from_vehicle(
            &doc,
            SimConfig {
                battery_charge: Some(0.002),
                ..SimConfig::default()
            },
        )
        .unwrap();
        let mut readings = vec![];
        let mut spinning_at_cut = None;
        for _ in 0..1000 {
            let f = s.advance(&[0.9; 4]).clone();
            if let Some(b) = f.battery {
                readings.push((s.time_s(), b));
            }
            if s.battery_cut_off_at_s.is_some() && spinning_at_cut.is_none() {
                spinning_at_cut = Some(s.quad().state.rotor[0]);
            }
        }
        // 10 Hz on the frame clock.
        assert_eq!(readings.len(), 40, "{}", readings.len());
        assert!((readings[1].0 - readings[0].0 - 0.1).abs() < 1e-9);
        // 0.9 throttle draws more than the hover current; 10 mAh last about a second.
        assert!(readings[2].1.current_a > 20.0, "{:?}", readings[2].1);
        let cut = s.battery_cut_off_at_s.expect("the pack ran empty");
        assert!((0.3..2.0).contains(&cut), "cut off at {cut} s");
        assert!(spinning_at_cut.unwrap() > 100.0);
        assert!(
            s.quad().state.rotor.iter().all(|w| *w < 1.0),
            "the motors stopped"
        );
        let last = readings.last().unwrap().1;
        assert_eq!(last.remaining, 0.0);
        // Without a battery section the simulator sends none.
        let mut off = sim(1);
        off.battery = None;
        assert!((0..100).all(|_| off.advance(&[0.5; 4]).battery.is_none()));
    }

    #[test]
    fn bad_rates_are_refused() {
        let doc = VehicleDoc::load("x500").unwrap();
        let e = Simulation::new(
            &doc,
            SimConfig {
                frame_rate_hz: 300,
                ..SimConfig::default()
            },
        )
        .unwrap_err();
        assert!(e.to_string().contains("multiple"), "{e}");
    }

    fn world_sim(world: &str) -> Simulation {
        let doc = VehicleDoc::load("crazyflie").unwrap();
        let world = missions::world::World::parse(world, "w.json").unwrap();
        Simulation::from_vehicle(
            &doc,
            SimConfig {
                world: Some(world),
                ..SimConfig::default()
            },
        )
        .unwrap()
    }

    /// A 4 x 4 x 3 m room; start 1 m east, 1 m north, 0.5 m up.
    const ROOM: &str = r#"{"bounds": {"extents": [0, 4, 0, 4, 0, 3]}, "blocks": [BLOCKS],
        "start": [1, 1, 0.5], "goal": [3, 3, 0.5]}"#;

    #[test]
    fn with_a_world_the_vehicle_starts_on_the_floor_below_start() {
        let s = world_sim(&ROOM.replace("BLOCKS", ""));
        assert_eq!(s.pos_ned_m(), Vector3::new(1.0, 1.0, 0.0));
        let ned = s.local_frame().to_ned(&s.frame().truth.position);
        assert!((ned - Vector3::new(1.0, 1.0, 0.0)).norm() < 1e-6, "{ned}");
        // Resting there a while: no collision.
        let mut s = s;
        for _ in 0..250 {
            s.advance(&[0.0; 4]);
        }
        let r = s.world().unwrap().report();
        assert_eq!((r.collisions, r.min_clearance_m), (0, None));
        assert!(!s.crashed());
    }

    #[test]
    fn climbing_into_a_block_is_a_crash_that_names_it() {
        // A slab overhead from 1 to 1.5 m up, red.
        let mut s = world_sim(&ROOM.replace(
            "BLOCKS",
            r#"{"extents": [0.5, 1.5, 0.5, 1.5, 1.0, 1.5], "color": [1, 0, 0]}"#,
        ));
        for _ in 0..500 {
            s.advance(&[1.0; 4]);
            if s.crashed() {
                break;
            }
        }
        assert!(s.crashed(), "{:?}", s.pos_ned_m());
        let w = s.world().unwrap();
        let hit = w.first_collision().unwrap().clone();
        assert_eq!(hit.obstacle, "blocks[0]");
        let b = hit.block.as_ref().unwrap();
        assert_eq!(b.index, 0);
        assert_eq!(b.color, Some([1.0, 0.0, 0.0]));
        // The body (0.1 m) touches the slab's underside with its centre 0.9 m up.
        assert!((hit.pos_world_m[2] - 0.9).abs() < 1e-6, "{hit:?}");
        assert!((hit.pos_world_m[0] - 1.0).abs() < 1e-3 && (hit.pos_world_m[1] - 1.0).abs() < 1e-3);
        assert!(hit.time_s > 0.0 && hit.time_s <= s.time_s());
        assert!(s.contacts.iter().any(|c| c.kind == "collision"));
        let r = w.report();
        assert_eq!(r.collisions, 1);
        assert_eq!(r.min_clearance_m, Some(0.0));
        assert_eq!(r.time_to_goal_s, None);
        // The wreck falls from where it touched: motors are off.
        let z = s.pos_ned_m().z;
        for _ in 0..100 {
            s.advance(&[1.0; 4]);
        }
        assert!(s.pos_ned_m().z > z, "it falls");
        assert_eq!(s.world().unwrap().collisions(), 1);
    }

    #[test]
    fn climbing_into_the_ceiling_names_the_bound() {
        let mut s = world_sim(&ROOM.replace("BLOCKS", ""));
        for _ in 0..1000 {
            s.advance(&[1.0; 4]);
            if s.crashed() {
                break;
            }
        }
        let hit = s.world().unwrap().first_collision().unwrap().clone();
        assert_eq!((hit.obstacle.as_str(), hit.bound), ("bounds", Some("zmax")));
        assert!((hit.pos_world_m[2] - 2.9).abs() < 1e-6, "{hit:?}");
        // On the way up the nearest was the ceiling or a wall, never the floor: the
        // clearance went down to 0 at the contact.
        assert_eq!(s.world().unwrap().report().min_clearance_m, Some(0.0));
    }
}
