//! The pure core of `jmavsim-double`: a lockstep simulator that behaves on the wire and
//! physically like PX4's Java simulator jMAVSim (github.com/PX4/jMAVSim, read at commit
//! 665b26d), so that the autopilot can be shown flying against a simulator that is not ours.
//! Written from jMAVSim's behaviour, not from its code. The binary
//! (`tests/src/bin/jmavsim-double.rs`) adds the sockets, the command line and the stops.
//!
//! # What jMAVSim does, and so this does
//! * **Vehicle** ([`Quad::JMAVSIM`]): `Simulator.buildMulticopter()`'s quadrotor, 0.8 kg,
//!   inertia diag(0.005, 0.005, 0.009) kg m^2, "x" frame with 0.165 m arms, rotors of 4 N full
//!   thrust through a 5 ms first-order lag (`Rotor`: `w += (u - w)(1 - exp(-dt / tau))`,
//!   thrust `4 w`) and 0.05 N m torque at full command (unlagged, `0.05 u`), world-frame
//!   quadratic drag `0.01 |v_air| v_air`, gravity 9.80665 (`SimpleEnvironment.G`).
//!   `link/vehicles/jmavsim-quad.toml` is the same vehicle in our format.
//! * **Motor order**: jMAVSim's "default" layout (right, left, front, rear; the first two
//!   turning so that their reaction torque is +z) turned by -45 deg for "x" gives front right,
//!   rear left, front left, rear right: PX4's order, which is also [`link::airframe`]'s. So
//!   `controls[0..4]` are read as they come, no remapping.
//! * **Integration** (`DynamicObject.update`): explicit Euler at the 4 ms frame: the position
//!   moves with the old velocity, then the acceleration `F / m + g` is computed; on or below
//!   the ground (`z >= 0`) unless about to lift off (`v_z + a_z dt < 0`), the position is
//!   clamped to the ground and the acceleration, velocity and body rates are zeroed (no
//!   contact impulse: the accelerometer then reads exactly `-g` rotated into the body, plus
//!   noise); otherwise the velocity, the attitude (right-multiplied by the body-rate rotation)
//!   and the rates (Euler's equations) are stepped.
//! * **Pipeline**: jMAVSim's world update sends the frame for time t with the vehicle's state
//!   of its previous update (t - 4 ms), then steps the physics to t, where the rotors lag
//!   toward the commands applied at the end of the previous step; the commands received since
//!   are applied at the end of this one. So [`Double::next_frame`] builds the frame from the
//!   current state, then steps: an answer to frame t first moves the rotors in the step to
//!   t + 8 ms, whose state goes out in frame t + 12 ms.
//! * **Sensors** (`SimpleSensors`, noise as `buildMulticopter()` sets it: acc 0.05 m/s^2, gyro
//!   0.01 rad/s, mag 0.005 gauss, pressure 0.1 m, white, per frame): accelerometer `R^T (a -
//!   g)`, gyro the body rates, magnetometer the fixed NED field ([`DEFAULT_MAG_FIELD_GAUSS`],
//!   jMAVSim's DEFAULT_MAG_FIELD: declination 2.72 deg, inclination 63.4 deg) in the body frame.
//!   The "global position" is the true one plus a random walk (`rw += sqrt(dt) N(0, 10) dt -
//!   rw / 30` per update: about 1 cm) projected on a sphere of 6371 km (azimuthal
//!   equidistant, jMAVlib's `GlobalPositionProjector`); the pressure altitude is its altitude
//!   plus noise, the pressure its ISA pressure (another noise draw). `fields_updated` is
//!   [`FIELDS_UPDATED`], temperature 0 (jMAVSim never sets it).
//! * **GPS**: from 1 s after the init, every `gps_interval_ms` a fix of the global position
//!   and the true velocity is taken; a delay line (`gps_delay_ms`, 200) hands out the fix
//!   taken that long before, which the next frame sends stamped with its own time: the
//!   position in the HIL_GPS of stamp T is the one the truth of stamp T - 200 ms shows.
//!   eph/epv start at 100 m and settle to 0.3 / 0.4 m through a first-order filter; the fix
//!   type is 3 at eph <= 3 m, 2 at <= 4 m, else 0; 10 satellites.
//! * **Truth** (HIL_STATE_QUATERNION, only after a SET_MESSAGE_INTERVAL for message 115, at
//!   that interval): attitude FRD->NED `w x y z`, body rates, lat/lon, `alt` = 1000 x NED z
//!   (mm, down positive, from the origin: not AMSL), `vx..vz` NED cm/s, `xacc..zacc` the NED
//!   kinematic acceleration x 1000, `true_airspeed` cm/s.
//! * **Link**: a HEARTBEAT every second of simulated time (sysid the autopilot's, compid 51,
//!   type and autopilot generic, `mavlink_version` 3), and a SYSTEM_TIME every 1000 frames,
//!   before/after the frame's messages; each message in a datagram of its own; the MAVLink
//!   version the peer last used. A HEARTBEAT without the armed bit zeroes the motor commands.
//!
//! # Where this differs from jMAVSim (and why)
//! * Strict lockstep from the first frame: jMAVSim runs in real time until the first
//!   HIL_ACTUATOR_CONTROLS, then steps once per answer. Here each answer steps one frame and
//!   nothing else does, so a flight repeats bit for bit with the same `--seed` and
//!   `--epoch-us`. Two answers to one frame (a resend that crossed a late answer) step two
//!   frames, where jMAVSim would make one 8 ms step.
//! * The truth's lat/lon are those of the true position (jMAVSim's carry its ~1 cm GPS random
//!   walk).
//! * Commands are sanitised (non-finite 0, clamped to 0..1); jMAVSim takes them as they come.
//! * The GPS rate is 5 Hz by default (as asked for this double; jMAVSim's
//!   `buildMulticopter()` sets 50 ms, 20 Hz, `--gps-interval-ms 50`). The eph/epv filter's
//!   coefficient per fix is chosen so that it settles in the same simulated time at any rate
//!   as jMAVSim's does at 50 ms (jMAVSim's coefficient is `1 / (0.9 interval_ms)` per fix,
//!   which at 200 ms would take 130 s to a 3-D fix): a 3-D fix about 9 s after the start.
//! * A course over ground below zero is wrapped into 0..36000 (jMAVSim writes the negative
//!   `int` into the unsigned field); SYSTEM_TIME's Unix time is the simulated epoch time and
//!   its boot time the simulated time (jMAVSim: the wall clock, and the epoch ms truncated).
//! * No GUI-driven wind gusts unless asked (`wind_deviation_mps`; jMAVSim's GUI build uses
//!   (6, 8, 0) through its `SimpleEnvironment` random process, which this reproduces).

use std::collections::VecDeque;
use std::net::SocketAddr;

use link::common::{
    HilSensorUpdatedFlags, MavAutopilot, MavCmd, MavModeFlag, MavState, MavType, HEARTBEAT_DATA,
    HIL_GPS_DATA, HIL_SENSOR_DATA, HIL_STATE_QUATERNION_DATA, SYSTEM_TIME_DATA,
};
use link::geo::Geodetic;
use link::mavlink::{MavHeader, MavlinkVersion};
use link::rng::Rng;
use link::MavMessage;
use nalgebra::{Matrix3, UnitQuaternion, Vector3};

/// The lockstep frame: jMAVSim's 250 Hz.
pub const FRAME_MS: u64 = 4;
/// jMAVSim's HIL system component id.
pub const COMPONENT_ID: u8 = 51;
/// The system id jMAVSim uses before it has heard the autopilot's HEARTBEAT (its -1 as a byte).
pub const UNKNOWN_SYSTEM_ID: u8 = 255;
/// `SimpleEnvironment.G`.
pub const GRAVITY_MPS2: f64 = 9.80665;
/// jMAVSim's DEFAULT_MAG_FIELD (Zurich), NED, gauss.
pub const DEFAULT_MAG_FIELD_GAUSS: [f64; 3] = [0.21506, 0.01021, 0.42974];
/// HIL_SENSOR `fields_updated` as jMAVSim's HEAD sets it: acc, gyro, mag, then
/// `0b1101000000000` (abs pressure, pressure altitude, temperature).
pub const FIELDS_UPDATED: u32 = 0b111 | 0b111000 | 0b111000000 | 0b1101000000000;
/// `GlobalPositionProjector`'s earth radius, m.
const EARTH_RADIUS_M: f64 = 6_371_000.0;
/// The GPS starts this long after the init (`initMavLink`: `setGPSStartTime(t + 1000)`).
const GPS_START_MS: u64 = 1000;
/// `SimpleSensors`' accuracy filter: start and settled values, m.
const EPH_HIGH_M: f64 = 100.0;
const EPH_LOW_M: f64 = 0.3;
const EPV_HIGH_M: f64 = 100.0;
const EPV_LOW_M: f64 = 0.4;
/// Largest eph of a 3-D fix and of a 2-D one, m.
const FIX_3D_EPH_M: f64 = 3.0;
const FIX_2D_EPH_M: f64 = 4.0;
/// jMAVSim's filter coefficient per fix at its own 50 ms interval: `(1 / 50) / 0.9`.
const JMAVSIM_EPH_COEFF_PER_50MS: f64 = 1.0 / 45.0;
/// `Environment.windT`: the wind's relaxation time toward its set value, s.
const WIND_RELAXATION_S: f64 = 2.0;

/// The vehicle: jMAVSim's multicopter parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Quad {
    pub mass_kg: f64,
    /// Principal moments about FRD x, y, z, kg m^2.
    pub inertia_kgm2: [f64; 3],
    pub arm_length_m: f64,
    /// Thrust of one rotor at command 1, N.
    pub rotor_thrust_n: f64,
    /// Reaction torque of one rotor at command 1, N m.
    pub rotor_torque_nm: f64,
    /// Rotor spin-up time constant, s.
    pub rotor_time_constant_s: f64,
    /// `dragMove`: `F = dragMove |v_air| v_air`, N/(m/s)^2, world frame.
    pub drag_move: f64,
    /// `dragRotate`: `M = dragRotate |w_air| w_air`, N m/(rad/s)^2.
    pub drag_rotate: f64,
}

impl Quad {
    /// `Simulator.buildMulticopter()`.
    pub const JMAVSIM: Quad = Quad {
        mass_kg: 0.8,
        inertia_kgm2: [0.005, 0.005, 0.009],
        arm_length_m: 0.33 / 2.0,
        rotor_thrust_n: 4.0,
        rotor_torque_nm: 0.05,
        rotor_time_constant_s: 0.005,
        drag_move: 0.01,
        drag_rotate: 0.0,
    };

    /// Rotor hub positions (FRD, m) in wire order: the "default" layout (right, left, front,
    /// rear) turned by -45 deg about z for the "x" orientation.
    pub fn rotor_positions(&self) -> [Vector3<f64>; 4] {
        let l = self.arm_length_m;
        let plus = [(0.0, l), (0.0, -l), (l, 0.0), (-l, 0.0)];
        let (s, c) = (-std::f64::consts::FRAC_PI_4).sin_cos();
        plus.map(|(x, y)| Vector3::new(c * x - s * y, s * x + c * y, 0.0))
    }

    /// Sign of each rotor's reaction torque about FRD z per unit command (the "default"
    /// layout's first two rotors +, the others -).
    pub fn yaw_signs(&self) -> [f64; 4] {
        [1.0, 1.0, -1.0, -1.0]
    }

    /// The per-rotor command that holds the weight.
    pub fn hover_command(&self) -> f64 {
        self.mass_kg * GRAVITY_MPS2 / (4.0 * self.rotor_thrust_n)
    }
}

/// White noise of the sensors (standard deviations per sample) and the GPS random walk.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Noise {
    pub acc_mps2: f64,
    pub gyro_radps: f64,
    pub mag_gauss: f64,
    pub pressure_alt_m: f64,
    /// `gpsNoiseStdDev` of the position random walk.
    pub gps_walk: f64,
}

impl Noise {
    /// `buildMulticopter()`'s `setNoise_*` and `SimpleSensors`' `gpsNoiseStdDev`.
    pub const JMAVSIM: Noise = Noise {
        acc_mps2: 0.05,
        gyro_radps: 0.01,
        mag_gauss: 0.005,
        pressure_alt_m: 0.1,
        gps_walk: 10.0,
    };
    /// No noise at all (tests).
    pub const NONE: Noise = Noise {
        acc_mps2: 0.0,
        gyro_radps: 0.0,
        mag_gauss: 0.0,
        pressure_alt_m: 0.0,
        gps_walk: 0.0,
    };
}

/// Everything a run is made of.
#[derive(Debug, Clone, PartialEq)]
pub struct Config {
    /// The origin (jMAVSim's global reference), AMSL.
    pub home: Geodetic,
    /// `time_usec` of the first frame: the Unix time in microseconds.
    pub epoch_us: u64,
    pub seed: u64,
    /// The wind the air relaxes to (2 s), NED, m/s.
    pub wind_ned_mps: Vector3<f64>,
    /// jMAVSim's `windDeviation`: the gusts' scale, NED, m/s (one normal draw scales it per
    /// frame).
    pub wind_deviation_mps: Vector3<f64>,
    pub gps_interval_ms: u64,
    pub gps_delay_ms: u64,
    pub noise: Noise,
    pub quad: Quad,
    pub mag_field_gauss: Vector3<f64>,
    /// Sim times (s) from which the first HIL_SENSOR is not sent.
    pub drop_datagram_at_s: Vec<f64>,
    /// Sim times (s) from which the first HIL_ACTUATOR_CONTROLS is ignored.
    pub drop_answer_at_s: Vec<f64>,
    /// Where the vehicle starts (NED from the origin, m; on the ground by default).
    pub initial_position_ned_m: Vector3<f64>,
}

impl Config {
    /// jMAVSim's defaults at `epoch_us`.
    pub fn jmavsim(epoch_us: u64, seed: u64) -> Self {
        Self {
            home: Geodetic::DEFAULT_HOME,
            epoch_us,
            seed,
            wind_ned_mps: Vector3::zeros(),
            wind_deviation_mps: Vector3::zeros(),
            gps_interval_ms: 200,
            gps_delay_ms: 200,
            noise: Noise::JMAVSIM,
            quad: Quad::JMAVSIM,
            mag_field_gauss: Vector3::from(DEFAULT_MAG_FIELD_GAUSS),
            drop_datagram_at_s: vec![],
            drop_answer_at_s: vec![],
            initial_position_ned_m: Vector3::zeros(),
        }
    }
}

/// The rigid body, as `KinematicObject` holds it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Body {
    pub pos_ned_m: Vector3<f64>,
    pub vel_ned_mps: Vector3<f64>,
    /// Kinematic acceleration, NED (0 on the ground).
    pub acc_ned_mps2: Vector3<f64>,
    /// FRD -> NED.
    pub attitude: UnitQuaternion<f64>,
    pub rates_frd_radps: Vector3<f64>,
}

impl Body {
    fn at(pos_ned_m: Vector3<f64>) -> Self {
        Self {
            pos_ned_m,
            vel_ned_mps: Vector3::zeros(),
            acc_ned_mps2: Vector3::zeros(),
            attitude: UnitQuaternion::identity(),
            rates_frd_radps: Vector3::zeros(),
        }
    }
}

/// A GPS fix as taken (before its delay).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GpsSample {
    /// Simulated time it was taken, ms.
    pub taken_ms: u64,
    pub position: Geodetic,
    pub vel_ned_mps: Vector3<f64>,
    pub eph_m: f64,
    pub epv_m: f64,
    pub fix_type: u8,
}

/// The sensors' state between frames (`SimpleSensors`).
#[derive(Debug, Clone)]
struct Sensors {
    walk: Vector3<f64>,
    prev_update_ms: Option<u64>,
    /// The true position plus the walk, as a geodetic position.
    global: Geodetic,
    next_fix_ms: u64,
    eph_m: f64,
    epv_m: f64,
    delay_line: VecDeque<GpsSample>,
    /// The delay line's output.
    report: Option<GpsSample>,
    updated: bool,
}

/// Fires once at the first event at or after each of its times.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct DropSchedule {
    /// Pending times, us of simulated time.
    pending_us: Vec<u64>,
}

impl DropSchedule {
    pub fn new(times_s: &[f64]) -> Self {
        Self {
            pending_us: times_s
                .iter()
                .map(|t| (t.max(0.0) * 1e6).round() as u64)
                .collect(),
        }
    }

    /// An event at `now_us`: true if it is the first at or after a pending time (every time
    /// it satisfies is used up).
    pub fn fires(&mut self, now_us: u64) -> bool {
        let before = self.pending_us.len();
        self.pending_us.retain(|&t| t > now_us);
        self.pending_us.len() < before
    }

    pub fn pending(&self) -> usize {
        self.pending_us.len()
    }
}

/// jMAVSim's `setupHost`: the first datagram names the peer (its content is lost: jMAVSim
/// receives it into an empty buffer); from then on only that address is heard.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PeerFilter {
    pub peer: Option<SocketAddr>,
    /// Datagrams from other addresses, ignored.
    pub ignored: u64,
}

/// What [`PeerFilter::classify`] makes of a datagram.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PeerVerdict {
    /// The first datagram: its sender is the peer from now on; its content is discarded.
    First,
    /// From the peer: read it.
    Peer,
    /// From another address: ignored (counted).
    Other,
}

impl PeerFilter {
    pub fn classify(&mut self, from: SocketAddr) -> PeerVerdict {
        match self.peer {
            None => {
                self.peer = Some(from);
                PeerVerdict::First
            }
            Some(p) if p == from => PeerVerdict::Peer,
            Some(_) => {
                self.ignored += 1;
                PeerVerdict::Other
            }
        }
    }
}

/// One message of a frame, and whether a `--drop-datagram-at` keeps it from being sent.
#[derive(Debug, Clone, PartialEq)]
pub struct Outgoing {
    pub message: MavMessage,
    pub dropped: bool,
}

/// A frame: its messages in sending order.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    /// Simulated time of the frame, ms since the start.
    pub time_ms: u64,
    /// Its `time_usec` (epoch based).
    pub time_us: u64,
    pub messages: Vec<Outgoing>,
}

/// The state after a physics step (a row of `--truth-csv`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TruthRow {
    /// Simulated time of the state, s since the start.
    pub t_s: f64,
    pub pos_ned_m: Vector3<f64>,
    pub vel_ned_mps: Vector3<f64>,
    /// Roll, pitch, yaw (ZYX), rad.
    pub euler_rad: Vector3<f64>,
}

impl TruthRow {
    pub const CSV_HEADER: &'static str = "t_s,n,e,d,vn,ve,vd,roll,pitch,yaw";

    pub fn csv(&self) -> String {
        let (p, v, a) = (self.pos_ned_m, self.vel_ned_mps, self.euler_rad);
        format!(
            "{:.3},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6}",
            self.t_s, p.x, p.y, p.z, v.x, v.y, v.z, a.x, a.y, a.z
        )
    }
}

/// What a received message did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Handled {
    /// A HIL_ACTUATOR_CONTROLS taken: build and send the next frame.
    Answer,
    /// A HIL_ACTUATOR_CONTROLS ignored by `--drop-answer-at`.
    AnswerDropped,
    /// A HIL_ACTUATOR_CONTROLS before the first frame: nothing to answer.
    EarlyAnswer,
    /// A HEARTBEAT (`first`: the first one, which names the autopilot's system id).
    Heartbeat {
        first: bool,
    },
    /// A SET_MESSAGE_INTERVAL for HIL_STATE_QUATERNION.
    TruthInterval,
    Other,
}

/// Counters for the exit line.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Stats {
    /// Frames built (a dropped one included).
    pub frames: u64,
    /// HIL_ACTUATOR_CONTROLS that stepped a frame.
    pub answers: u64,
    pub dropped_datagrams: u64,
    pub dropped_answers: u64,
}

/// The simulator: physics, sensors and the HIL system, stepped by answers.
#[derive(Debug, Clone)]
pub struct Double {
    cfg: Config,
    body: Body,
    /// Rotor states `w` (0..1) and the commands the rotors lag toward.
    rotor_w: [f64; 4],
    rotor_applied: [f64; 4],
    /// The commands last received (applied at the end of the next step).
    controls: [f64; 4],
    wind_ned_mps: Vector3<f64>,
    sensors: Sensors,
    acc_rng: Rng,
    gyro_rng: Rng,
    mag_rng: Rng,
    baro_rng: Rng,
    walk_rng: Rng,
    wind_rng: Rng,
    /// Frames built so far.
    frames: u64,
    /// HIL_STATE_QUATERNION interval, us (-1: not asked for).
    truth_interval_us: i64,
    next_truth_us: u64,
    next_heartbeat_ms: u64,
    system_id: Option<u8>,
    drop_datagrams: DropSchedule,
    drop_answers: DropSchedule,
    eph_coeff: f64,
    pub stats: Stats,
}

impl Double {
    pub fn new(cfg: Config) -> Self {
        let mut root = Rng::new(cfg.seed);
        let body = Body::at(cfg.initial_position_ned_m);
        let global = reproject(&cfg.home, &body.pos_ned_m);
        // The coefficient per fix whose settling time matches jMAVSim's at 50 ms.
        let eph_coeff =
            1.0 - (1.0 - JMAVSIM_EPH_COEFF_PER_50MS).powf(cfg.gps_interval_ms.max(1) as f64 / 50.0);
        Self {
            body,
            rotor_w: [0.0; 4],
            rotor_applied: [0.0; 4],
            controls: [0.0; 4],
            wind_ned_mps: Vector3::zeros(),
            sensors: Sensors {
                walk: Vector3::zeros(),
                prev_update_ms: None,
                global,
                next_fix_ms: 0,
                eph_m: EPH_HIGH_M,
                epv_m: EPV_HIGH_M,
                delay_line: VecDeque::new(),
                report: None,
                updated: false,
            },
            acc_rng: root.fork(1),
            gyro_rng: root.fork(2),
            mag_rng: root.fork(3),
            baro_rng: root.fork(4),
            walk_rng: root.fork(5),
            wind_rng: root.fork(6),
            frames: 0,
            truth_interval_us: -1,
            next_truth_us: 0,
            next_heartbeat_ms: 0,
            system_id: None,
            drop_datagrams: DropSchedule::new(&cfg.drop_datagram_at_s),
            drop_answers: DropSchedule::new(&cfg.drop_answer_at_s),
            eph_coeff,
            cfg,
            stats: Stats::default(),
        }
    }

    pub fn config(&self) -> &Config {
        &self.cfg
    }

    pub fn body(&self) -> &Body {
        &self.body
    }

    /// The commands last received, per rotor.
    pub fn controls(&self) -> [f64; 4] {
        self.controls
    }

    /// The autopilot's system id (from its first HEARTBEAT).
    pub fn system_id(&self) -> Option<u8> {
        self.system_id
    }

    /// The system id to send with: the autopilot's, or jMAVSim's -1 before its HEARTBEAT.
    pub fn sending_system_id(&self) -> u8 {
        self.system_id.unwrap_or(UNKNOWN_SYSTEM_ID)
    }

    /// The first frame has been built.
    pub fn started(&self) -> bool {
        self.frames > 0
    }

    /// Simulated time of the last frame built, ms (0 before the first).
    pub fn time_ms(&self) -> u64 {
        self.frames.saturating_sub(1) * FRAME_MS
    }

    /// Simulated time of the next frame, ms.
    pub fn next_time_ms(&self) -> u64 {
        self.frames * FRAME_MS
    }

    fn stamp_us(&self, time_ms: u64) -> u64 {
        self.cfg.epoch_us + time_ms * 1000
    }

    /// A message from the peer.
    pub fn handle(&mut self, msg: &MavMessage, from_system: u8) -> Handled {
        match msg {
            MavMessage::HIL_ACTUATOR_CONTROLS(m) => {
                if !self.started() {
                    return Handled::EarlyAnswer;
                }
                if self.drop_answers.fires(self.time_ms() * 1000) {
                    self.stats.dropped_answers += 1;
                    return Handled::AnswerDropped;
                }
                self.controls = std::array::from_fn(|i| sanitize(m.controls[i]));
                self.stats.answers += 1;
                Handled::Answer
            }
            MavMessage::HEARTBEAT(m) => {
                let first = self.system_id.is_none();
                if first {
                    self.system_id = Some(from_system);
                }
                if !m
                    .base_mode
                    .contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED)
                {
                    self.controls = [0.0; 4];
                }
                Handled::Heartbeat { first }
            }
            MavMessage::COMMAND_LONG(m) if m.command == MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL => {
                // jMAVSim's `(int)(param + 0.5)`: Java's cast truncates toward zero.
                if (f64::from(m.param1) + 0.5) as i64 == 115 {
                    self.truth_interval_us = (f64::from(m.param2) + 0.5) as i64;
                    Handled::TruthInterval
                } else {
                    Handled::Other
                }
            }
            _ => Handled::Other,
        }
    }

    /// Builds the next frame from the current state, then steps the physics to its time
    /// (jMAVSim's world update); returns the frame and the state after the step.
    pub fn next_frame(&mut self) -> (Frame, TruthRow) {
        let t_ms = self.next_time_ms();
        let tu = self.stamp_us(t_ms);
        self.update_wind();
        let mut messages = Vec::with_capacity(5);
        if self.next_heartbeat_ms <= t_ms {
            messages.push(Outgoing {
                message: heartbeat(),
                dropped: false,
            });
            self.next_heartbeat_ms = t_ms + 1000;
        }
        let dropped = self.drop_datagrams.fires(t_ms * 1000);
        if dropped {
            self.stats.dropped_datagrams += 1;
        }
        messages.push(Outgoing {
            message: MavMessage::HIL_SENSOR(self.hil_sensor(tu)),
            dropped,
        });
        if self.truth_interval_us != -1 && self.next_truth_us <= tu {
            messages.push(Outgoing {
                message: MavMessage::HIL_STATE_QUATERNION(self.hil_state(tu)),
                dropped: false,
            });
            self.next_truth_us = tu.saturating_add_signed(self.truth_interval_us);
        }
        if std::mem::take(&mut self.sensors.updated) {
            if let Some(g) = self.sensors.report {
                messages.push(Outgoing {
                    message: MavMessage::HIL_GPS(hil_gps(&g, tu)),
                    dropped: false,
                });
            }
        }
        if self.frames.is_multiple_of(1000) {
            messages.push(Outgoing {
                message: MavMessage::SYSTEM_TIME(SYSTEM_TIME_DATA {
                    time_unix_usec: tu,
                    time_boot_ms: t_ms.min(u64::from(u32::MAX)) as u32,
                }),
                dropped: false,
            });
        }
        // The vehicle's update for t: rotors, rigid body, then the sensors.
        if self.frames > 0 {
            self.step_physics(FRAME_MS as f64 / 1000.0);
        }
        self.rotor_applied = self.controls;
        self.update_sensors(t_ms);
        self.frames += 1;
        self.stats.frames += 1;
        let (roll, pitch, yaw) = self.body.attitude.euler_angles();
        let row = TruthRow {
            t_s: t_ms as f64 / 1000.0,
            pos_ned_m: self.body.pos_ned_m,
            vel_ned_mps: self.body.vel_ned_mps,
            euler_rad: Vector3::new(roll, pitch, yaw),
        };
        (
            Frame {
                time_ms: t_ms,
                time_us: tu,
                messages,
            },
            row,
        )
    }

    /// `SimpleEnvironment.update`: the air relaxes to the set wind, plus gusts.
    fn update_wind(&mut self) {
        let dt = if self.frames == 0 {
            0.0
        } else {
            FRAME_MS as f64 / 1000.0
        };
        let gust = self.cfg.wind_deviation_mps * self.wind_rng.normal();
        let relax = (self.cfg.wind_ned_mps - self.wind_ned_mps) / WIND_RELAXATION_S;
        self.wind_ned_mps += (gust + relax) * dt;
    }

    /// Rotor lag and `DynamicObject.update` over `dt`.
    fn step_physics(&mut self, dt: f64) {
        let q = self.cfg.quad;
        let a = 1.0 - (-dt / q.rotor_time_constant_s).exp();
        for i in 0..4 {
            self.rotor_w[i] += (self.rotor_applied[i] - self.rotor_w[i]) * a;
        }
        let thrusts = self.rotor_w.map(|w| w * q.rotor_thrust_n);
        let b = &mut self.body;
        // Position, with the velocity before the step.
        b.pos_ned_m += b.vel_ned_mps * dt;
        // Force: the rotors along body -z, and the air's drag on the air-relative velocity.
        let thrust_body = Vector3::new(0.0, 0.0, -thrusts.iter().sum::<f64>());
        let air = self.wind_ned_mps - b.vel_ned_mps;
        let force = b.attitude * thrust_body + air * air.norm() * q.drag_move;
        let acc = force / q.mass_kg + Vector3::new(0.0, 0.0, GRAVITY_MPS2);
        b.acc_ned_mps2 = acc;
        let ground_z = 0.0;
        if b.pos_ned_m.z >= ground_z && b.vel_ned_mps.z + acc.z * dt >= 0.0 {
            b.pos_ned_m.z = ground_z;
            b.acc_ned_mps2 = Vector3::zeros();
            b.vel_ned_mps = Vector3::zeros();
            b.rates_frd_radps = Vector3::zeros();
        } else {
            b.vel_ned_mps += acc * dt;
            let w = b.rates_frd_radps;
            if w.norm() > 0.0 {
                b.attitude *= UnitQuaternion::from_scaled_axis(w * dt);
                b.attitude.renormalize();
            }
            // Torque: the thrusts' moments, the rotors' reaction torques, the air's damping.
            let mut torque = Vector3::zeros();
            for ((r, t), (s, u)) in q
                .rotor_positions()
                .iter()
                .zip(thrusts)
                .zip(q.yaw_signs().iter().zip(self.rotor_applied))
            {
                torque += r.cross(&Vector3::new(0.0, 0.0, -t));
                torque.z += s * u * q.rotor_torque_nm;
            }
            let air_w = -w;
            torque += air_w * air_w.norm() * q.drag_rotate;
            let inertia = Matrix3::from_diagonal(&Vector3::from(q.inertia_kgm2));
            let inv = Matrix3::from_diagonal(&Vector3::from(q.inertia_kgm2.map(|j| 1.0 / j)));
            let ang_acc = inv * (torque - w.cross(&(inertia * w)));
            b.rates_frd_radps += ang_acc * dt;
        }
    }

    /// `SimpleSensors.update`: the global position's random walk, then a GPS fix if due.
    fn update_sensors(&mut self, t_ms: u64) {
        let s = &mut self.sensors;
        if let Some(prev) = s.prev_update_ms {
            let dt = t_ms.saturating_sub(prev) as f64 * 1e-3;
            if dt > 0.0 {
                let sigma = dt.sqrt() * self.cfg.noise.gps_walk;
                let noise = self.walk_rng.normal3(sigma);
                s.walk += noise * dt - s.walk / 30.0;
            }
        }
        s.prev_update_ms = Some(t_ms);
        s.global = reproject(&self.cfg.home, &(self.body.pos_ned_m + s.walk));
        if t_ms > GPS_START_MS && s.next_fix_ms <= t_ms {
            s.next_fix_ms = t_ms + self.cfg.gps_interval_ms;
            s.updated = true;
            s.eph_m += (EPH_LOW_M - s.eph_m) * self.eph_coeff;
            s.epv_m += (EPV_LOW_M - s.epv_m) * self.eph_coeff;
            let eph = s.eph_m;
            let fix_type = if eph <= FIX_3D_EPH_M {
                3
            } else if eph <= FIX_2D_EPH_M {
                2
            } else {
                0
            };
            s.delay_line.push_back(GpsSample {
                taken_ms: t_ms,
                position: s.global,
                vel_ned_mps: self.body.vel_ned_mps,
                eph_m: s.eph_m,
                epv_m: s.epv_m,
                fix_type,
            });
            while let Some(oldest) = s.delay_line.front() {
                if t_ms - oldest.taken_ms < self.cfg.gps_delay_ms {
                    break;
                }
                s.report = s.delay_line.pop_front();
            }
        }
    }

    fn hil_sensor(&mut self, tu: u64) -> HIL_SENSOR_DATA {
        let b = &self.body;
        let n = self.cfg.noise;
        let to_body = b.attitude.inverse();
        let acc = to_body * (b.acc_ned_mps2 - Vector3::new(0.0, 0.0, GRAVITY_MPS2))
            + self.acc_rng.normal3(n.acc_mps2);
        let gyro = b.rates_frd_radps + self.gyro_rng.normal3(n.gyro_radps);
        let mag = to_body * self.cfg.mag_field_gauss + self.mag_rng.normal3(n.mag_gauss);
        let alt = self.sensors.global.alt_amsl_m;
        let pressure_alt = alt + self.baro_rng.normal() * n.pressure_alt_m;
        let pressure_pa = alt_to_pressure_pa(alt + self.baro_rng.normal() * n.pressure_alt_m);
        HIL_SENSOR_DATA {
            time_usec: tu,
            xacc: acc.x as f32,
            yacc: acc.y as f32,
            zacc: acc.z as f32,
            xgyro: gyro.x as f32,
            ygyro: gyro.y as f32,
            zgyro: gyro.z as f32,
            xmag: mag.x as f32,
            ymag: mag.y as f32,
            zmag: mag.z as f32,
            abs_pressure: (pressure_pa * 0.01) as f32,
            diff_pressure: 0.0,
            pressure_alt: pressure_alt as f32,
            temperature: 0.0,
            fields_updated: HilSensorUpdatedFlags::from_bits_retain(FIELDS_UPDATED),
            id: 0,
        }
    }

    fn hil_state(&self, tu: u64) -> HIL_STATE_QUATERNION_DATA {
        let b = &self.body;
        let mut q = *b.attitude.quaternion();
        if q.w < 0.0 {
            q = -q;
        }
        let truth = reproject(&self.cfg.home, &b.pos_ned_m);
        let airspeed = (self.wind_ned_mps - b.vel_ned_mps).norm();
        let cms = |v: f64| (v * 100.0) as i16;
        let milli = |v: f64| (v * 1000.0) as i16;
        HIL_STATE_QUATERNION_DATA {
            time_usec: tu,
            attitude_quaternion: [q.w as f32, q.i as f32, q.j as f32, q.k as f32],
            rollspeed: b.rates_frd_radps.x as f32,
            pitchspeed: b.rates_frd_radps.y as f32,
            yawspeed: b.rates_frd_radps.z as f32,
            lat: (truth.lat_deg * 1e7) as i32,
            lon: (truth.lon_deg * 1e7) as i32,
            alt: (1000.0 * b.pos_ned_m.z) as i32,
            vx: cms(b.vel_ned_mps.x),
            vy: cms(b.vel_ned_mps.y),
            vz: cms(b.vel_ned_mps.z),
            ind_airspeed: 0,
            true_airspeed: (airspeed * 100.0) as u16,
            xacc: milli(b.acc_ned_mps2.x),
            yacc: milli(b.acc_ned_mps2.y),
            zacc: milli(b.acc_ned_mps2.z),
        }
    }
}

/// A command as the rotors take it: non-finite 0, else clamped to 0..1.
fn sanitize(c: f32) -> f64 {
    let c = f64::from(c);
    if c.is_finite() {
        c.clamp(0.0, 1.0)
    } else {
        0.0
    }
}

/// jMAVSim's HEARTBEAT (`MAVLinkSystem`): everything generic, `mavlink_version` 3.
pub fn heartbeat() -> MavMessage {
    MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode: 0,
        mavtype: MavType::MAV_TYPE_GENERIC,
        autopilot: MavAutopilot::MAV_AUTOPILOT_GENERIC,
        base_mode: MavModeFlag::empty(),
        system_status: MavState::MAV_STATE_UNINIT,
        mavlink_version: 3,
    })
}

/// HIL_GPS as jMAVSim fills it (Java's truncating casts), stamped `tu`.
fn hil_gps(g: &GpsSample, tu: u64) -> HIL_GPS_DATA {
    let v = g.vel_ned_mps;
    let speed = (v.x * v.x + v.y * v.y).sqrt();
    let cog_deg = v.y.atan2(v.x).to_degrees() as i64;
    HIL_GPS_DATA {
        time_usec: tu,
        lat: (g.position.lat_deg * 1e7) as i32,
        lon: (g.position.lon_deg * 1e7) as i32,
        alt: (g.position.alt_amsl_m * 1e3) as i32,
        eph: (g.eph_m * 100.0) as u16,
        epv: (g.epv_m * 100.0) as u16,
        vel: (speed * 100.0) as u16,
        vn: (v.x * 100.0) as i16,
        ve: (v.y * 100.0) as i16,
        vd: (v.z * 100.0) as i16,
        cog: (cog_deg.rem_euclid(360) * 100) as u16,
        fix_type: g.fix_type,
        satellites_visible: 10,
        id: 0,
        yaw: 0,
    }
}

/// NED offset from `home` to a geodetic position on a sphere of 6371 km: the inverse
/// azimuthal equidistant projection about the origin (what jMAVlib's projector does).
pub fn reproject(home: &Geodetic, ned_m: &Vector3<f64>) -> Geodetic {
    let (lat0, lon0) = (home.lat_deg.to_radians(), home.lon_deg.to_radians());
    let (x, y) = (ned_m.x / EARTH_RADIUS_M, ned_m.y / EARTH_RADIUS_M);
    let c = x.hypot(y);
    let (lat, lon) = if c == 0.0 {
        (lat0, lon0)
    } else {
        let (sin_c, cos_c) = c.sin_cos();
        let (sin_lat0, cos_lat0) = lat0.sin_cos();
        (
            (cos_c * sin_lat0 + x * sin_c * cos_lat0 / c).asin(),
            lon0 + (y * sin_c).atan2(c * cos_lat0 * cos_c - x * sin_lat0 * sin_c),
        )
    };
    Geodetic {
        lat_deg: lat.to_degrees(),
        lon_deg: lon.to_degrees(),
        alt_amsl_m: home.alt_amsl_m - ned_m.z,
    }
}

/// ISA pressure at an altitude (troposphere, then the isothermal layer to 20 km), Pa.
pub fn alt_to_pressure_pa(alt_m: f64) -> f64 {
    const P0: f64 = 101_325.0;
    const T0: f64 = 288.15;
    const LAPSE: f64 = -0.0065;
    const MOLAR: f64 = 0.028_964_4;
    const R: f64 = 8.314_32;
    let tropo = |h: f64| P0 * (T0 / (T0 + LAPSE * h)).powf(GRAVITY_MPS2 * MOLAR / (R * LAPSE));
    if alt_m <= 11_000.0 {
        tropo(alt_m)
    } else if alt_m <= 20_000.0 {
        let t11 = T0 + 11_000.0 * LAPSE;
        tropo(11_000.0) * (-GRAVITY_MPS2 * MOLAR * (alt_m - 11_000.0) / (R * t11)).exp()
    } else {
        0.0
    }
}

/// Each message of `frame` that is not dropped, encoded in a datagram of its own (jMAVSim's
/// UDP port writes each message alone), in the frame's order.
pub fn datagrams(
    frame: &Frame,
    system_id: u8,
    version: MavlinkVersion,
    seq: &mut u8,
) -> Vec<Vec<u8>> {
    frame
        .messages
        .iter()
        .filter(|m| !m.dropped)
        .map(|m| encode_one(&m.message, system_id, version, seq))
        .collect()
}

/// One message as jMAVSim's HIL system sends it (component 51), with the next sequence number.
pub fn encode_one(
    msg: &MavMessage,
    system_id: u8,
    version: MavlinkVersion,
    seq: &mut u8,
) -> Vec<u8> {
    let header = MavHeader {
        system_id: u32::from(system_id),
        component_id: COMPONENT_ID,
        sequence: *seq,
    };
    *seq = seq.wrapping_add(1);
    let mut out = Vec::with_capacity(64);
    link::codec::encode(version, header, msg, &mut out);
    out
}

/// Splits complete MAVLink frames off the front of a byte stream (TCP): each returned as its
/// bytes; bytes before a start marker, a whole frame of an unknown message, and the marker of a
/// frame that fails its checksum are skipped; an incomplete frame stays in `buf`.
pub fn take_frames(buf: &mut Vec<u8>) -> Vec<Vec<u8>> {
    let mut out = Vec::new();
    let mut i = 0;
    while i < buf.len() {
        let len = match buf[i] {
            0xFE if buf.len() - i >= 2 => 8 + usize::from(buf[i + 1]),
            0xFD if buf.len() - i >= 3 => {
                12 + usize::from(buf[i + 1]) + if buf[i + 2] & 1 != 0 { 13 } else { 0 }
            }
            0xFE | 0xFD => break,
            _ => {
                i += 1;
                continue;
            }
        };
        if buf.len() - i < len {
            break;
        }
        let candidate = &buf[i..i + len];
        let mut ok = false;
        let mut d = link::codec::Decoder::new();
        d.decode(candidate, |f| {
            ok |= f.raw.len() == len;
        });
        if ok {
            out.push(candidate.to_vec());
            i += len;
        } else if d.stats.unknown_id > 0 && d.stats.junk_bytes == 0 {
            // A whole frame of a message this side does not know: skipped whole.
            i += len;
        } else {
            i += 1;
        }
    }
    buf.drain(..i);
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use link::codec::Decoder;

    fn quiet(start_d_m: f64) -> Config {
        Config {
            noise: Noise::NONE,
            initial_position_ned_m: Vector3::new(0.0, 0.0, start_d_m),
            ..Config::jmavsim(1_700_000_000_000_000, 7)
        }
    }

    fn answer(u: f64) -> MavMessage {
        MavMessage::HIL_ACTUATOR_CONTROLS(link::common::HIL_ACTUATOR_CONTROLS_DATA {
            controls: std::array::from_fn(|i| if i < 4 { u as f32 } else { 0.0 }),
            ..Default::default()
        })
    }

    /// Runs `n` frames answering each with `u`; the frames and truth rows.
    fn fly(d: &mut Double, n: usize, u: f64) -> Vec<(Frame, TruthRow)> {
        let mut out = vec![d.next_frame()];
        for _ in 1..n {
            assert_eq!(d.handle(&answer(u), 1), Handled::Answer);
            out.push(d.next_frame());
        }
        out
    }

    fn sensor(f: &Frame) -> &HIL_SENSOR_DATA {
        f.messages
            .iter()
            .find_map(|m| match &m.message {
                MavMessage::HIL_SENSOR(s) => Some(s),
                _ => None,
            })
            .unwrap()
    }

    fn truth_request() -> MavMessage {
        link::command_long(
            MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
            [115.0, 4000.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            (1, 51),
        )
    }

    #[test]
    fn the_vehicle_file_is_the_doubles_vehicle() {
        let doc = link::airframe::VehicleDoc::load("jmavsim-quad").unwrap();
        let a = &doc.airframe;
        let q = Quad::JMAVSIM;
        assert_eq!(a.frame, link::airframe::FrameType::X);
        assert_eq!(a.mass_kg, q.mass_kg);
        assert_eq!(a.inertia_kgm2, q.inertia_kgm2);
        assert!((a.arm_length_m - q.arm_length_m).abs() < 1e-12);
        assert_eq!(a.max_thrust_per_rotor_n(), q.rotor_thrust_n);
        let link::airframe::RotorModel::FirstOrder {
            bandwidth_radps,
            yaw_gain_nm,
            ..
        } = a.rotor
        else {
            panic!("{:?}", a.rotor)
        };
        assert!((1.0 / bandwidth_radps - q.rotor_time_constant_s).abs() < 1e-12);
        assert_eq!(yaw_gain_nm, q.rotor_torque_nm);
        // The same rotors in the same order turning the same way: no remapping on the wire.
        for ((m, r), s) in a
            .motors()
            .iter()
            .zip(q.rotor_positions())
            .zip(q.yaw_signs())
        {
            assert!((m.position_frd_m - r).norm() < 1e-12, "{m:?} {r}");
            assert_eq!(m.spin.yaw_sign(), s);
        }
    }

    #[test]
    fn hover_thrust_holds_the_weight_and_a_few_percent_either_way_does_not() {
        let q = Quad::JMAVSIM;
        let hover = q.hover_command();
        assert!((hover - 0.4903).abs() < 1e-3, "{hover}");
        let climb = |u: f64| {
            let mut d = Double::new(quiet(-20.0));
            // Spin the rotors up first (the lag, and the commands' one-frame delay).
            let rows = fly(&mut d, 500, u);
            let (_, a) = rows[250];
            let (_, b) = rows[499];
            (b.vel_ned_mps.z - a.vel_ned_mps.z) / (b.t_s - a.t_s)
        };
        // NED z acceleration: 0 at hover, about -/+ 3 % of g at +/- 3 % thrust.
        let at_hover = climb(hover);
        assert!(at_hover.abs() < 0.01 * GRAVITY_MPS2, "{at_hover}");
        let up = climb(hover * 1.03);
        let down = climb(hover * 0.97);
        assert!((up + 0.03 * GRAVITY_MPS2).abs() < 0.01, "{up}");
        assert!((down - 0.03 * GRAVITY_MPS2).abs() < 0.01, "{down}");
    }

    #[test]
    fn the_ground_stops_the_vehicle_without_an_accelerometer_impulse() {
        let mut d = Double::new(quiet(-2.0));
        let rows = fly(&mut d, 300, 0.0);
        let landed = rows
            .iter()
            .position(|(_, r)| r.pos_ned_m.z == 0.0)
            .expect("it falls to the ground");
        // 2 m of free fall: about 0.64 s, 6.3 m/s at the touch-down.
        assert!((landed as f64 * 0.004 - 0.64).abs() < 0.02, "{landed}");
        assert!(rows[landed - 1].1.vel_ned_mps.z > 6.0);
        for (_, r) in &rows[landed..] {
            assert_eq!(r.pos_ned_m.z, 0.0);
            assert_eq!(r.vel_ned_mps, Vector3::zeros());
        }
        // The frames after the touch-down read exactly -g: no spike.
        for (f, _) in &rows[landed + 1..] {
            let s = sensor(f);
            assert_eq!(
                (s.xacc, s.yacc, s.zacc),
                (0.0, 0.0, -GRAVITY_MPS2 as f32),
                "{}",
                f.time_ms
            );
        }
        // Falling it read only the drag (the frame carries the previous step's state).
        let falling = sensor(&rows[landed - 1].0).zacc;
        assert!((-0.6..0.0).contains(&falling), "{falling}");
        // Idle on the ground: it stays there, reading -g.
        let mut d = Double::new(quiet(0.0));
        let rows = fly(&mut d, 50, 0.3);
        assert!(rows.iter().all(|(_, r)| r.pos_ned_m == Vector3::zeros()));
        assert_eq!(sensor(&rows[49].0).zacc, -GRAVITY_MPS2 as f32);
    }

    #[test]
    fn one_message_per_datagram_in_jmavsims_order() {
        let mut d = Double::new(Config::jmavsim(1_000_000, 3));
        d.handle(&heartbeat(), 1);
        assert_eq!(d.handle(&truth_request(), 1), Handled::TruthInterval);
        let mut seq = 0;
        let mut names_at = |f: &Frame| -> Vec<String> {
            datagrams(f, 1, MavlinkVersion::V2, &mut seq)
                .iter()
                .map(|dg| {
                    let mut names = vec![];
                    Decoder::new().decode(dg, |fr| {
                        assert_eq!(fr.header.component_id, COMPONENT_ID);
                        assert_eq!(fr.header.system_id, 1);
                        names.push(format!("{:?}", fr.message.unwrap()))
                    });
                    assert_eq!(names.len(), 1, "one message per datagram");
                    names[0].split('(').next().unwrap().to_string()
                })
                .collect()
        };
        let frames = fly(&mut d, 1501, 0.0);
        assert_eq!(
            names_at(&frames[0].0),
            [
                "HEARTBEAT",
                "HIL_SENSOR",
                "HIL_STATE_QUATERNION",
                "SYSTEM_TIME"
            ]
        );
        assert_eq!(
            names_at(&frames[1].0),
            ["HIL_SENSOR", "HIL_STATE_QUATERNION"]
        );
        // The first fix is taken after 1 s and sent 200 ms later; then every 200 ms.
        let gps_frames: Vec<u64> = frames
            .iter()
            .filter(|(f, _)| {
                f.messages
                    .iter()
                    .any(|m| matches!(m.message, MavMessage::HIL_GPS(_)))
            })
            .map(|(f, _)| f.time_ms)
            .collect();
        assert_eq!(gps_frames[..3], [1208, 1408, 1608]);
        assert_eq!(
            names_at(&frames[302].0),
            ["HIL_SENSOR", "HIL_STATE_QUATERNION", "HIL_GPS"]
        );
        assert_eq!(
            names_at(&frames[1000].0),
            [
                "HEARTBEAT",
                "HIL_SENSOR",
                "HIL_STATE_QUATERNION",
                "SYSTEM_TIME"
            ]
        );
        // Stamps: the epoch plus the simulated time.
        assert_eq!(frames[250].0.time_us, 1_000_000 + 1_000_000);
        // HIL_SENSOR's fields as jMAVSim's HEAD flags them.
        assert_eq!(sensor(&frames[5].0).fields_updated.bits(), 7167);
    }

    #[test]
    fn the_truth_comes_only_when_asked_with_jmavsims_field_meanings() {
        let has_truth = |f: &Frame| {
            f.messages.iter().find_map(|m| match &m.message {
                MavMessage::HIL_STATE_QUATERNION(s) => Some(s.clone()),
                _ => None,
            })
        };
        let mut d = Double::new(quiet(-30.0));
        let frames = fly(&mut d, 20, 0.0);
        assert!(frames.iter().all(|(f, _)| has_truth(f).is_none()));
        d.handle(&truth_request(), 1);
        d.handle(&answer(0.0), 1);
        let b = *d.body();
        let (f, _) = d.next_frame();
        let s = has_truth(&f).expect("asked for");
        // Falling: the state of the step before the frame, 19 steps of g.
        assert_eq!(s.alt, (1000.0 * b.pos_ned_m.z) as i32);
        assert!(s.alt < -29_000 && s.alt > -30_000, "mm of NED z: {}", s.alt);
        assert_eq!(s.zacc, (b.acc_ned_mps2.z * 1000.0) as i16);
        assert!(
            s.zacc > 9790 && s.zacc <= 9806,
            "NED kinematic acceleration x 1000"
        );
        assert!(s.vz > 70 && s.vz < 90, "{}", s.vz);
        assert_eq!(s.attitude_quaternion, [1.0, 0.0, 0.0, 0.0]);
        // The interval is honoured: 20 ms asked, every fifth frame.
        d.handle(
            &link::command_long(
                MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
                [115.0, 20_000.0, 0.0, 0.0, 0.0, 0.0, 0.0],
                (1, 51),
            ),
            1,
        );
        let n = fly(&mut d, 51, 0.0)
            .iter()
            .skip(1)
            .filter(|(f, _)| has_truth(f).is_some())
            .count();
        assert_eq!(n, 10);
    }

    #[test]
    fn a_gps_fix_is_stamped_when_sent_200_ms_after_it_was_taken() {
        let mut d = Double::new(Config {
            initial_position_ned_m: Vector3::new(0.0, 0.0, -100.0),
            ..Config::jmavsim(5_000_000, 11)
        });
        d.handle(&truth_request(), 1);
        // A falling vehicle: its altitude changes by metres in 200 ms.
        let frames = fly(&mut d, 500, 0.0);
        let home = d.config().home;
        let truth_at = |stamp: u64| {
            frames
                .iter()
                .find(|(f, _)| f.time_us == stamp)
                .and_then(|(f, _)| {
                    f.messages.iter().find_map(|m| match &m.message {
                        MavMessage::HIL_STATE_QUATERNION(s) => Some(s.clone()),
                        _ => None,
                    })
                })
                .unwrap()
        };
        let mut fixes = 0;
        for (f, _) in &frames {
            for m in &f.messages {
                let MavMessage::HIL_GPS(g) = &m.message else {
                    continue;
                };
                fixes += 1;
                assert_eq!(g.time_usec, f.time_us, "stamped at sending");
                let then = truth_at(g.time_usec - 200_000);
                let now = truth_at(g.time_usec);
                let gps_down = home.alt_amsl_m - f64::from(g.alt) / 1000.0;
                let err = |t: &HIL_STATE_QUATERNION_DATA| (gps_down - f64::from(t.alt) / 1e3).abs();
                assert!(err(&then) < 0.05, "{} vs {}", g.alt, then.alt);
                assert!(err(&now) > 1.0, "{} vs {}", g.alt, now.alt);
                assert!((i32::from(g.vd) - i32::from(then.vz)).abs() <= 1);
                assert_eq!((g.satellites_visible, g.cog), (10, 0));
                let (lat, lon) = (f64::from(g.lat) * 1e-7, f64::from(g.lon) * 1e-7);
                assert!((lat - home.lat_deg).abs() < 1e-6 && (lon - home.lon_deg).abs() < 1e-6);
            }
        }
        assert!(fixes >= 3, "{fixes}");
    }

    #[test]
    fn the_fix_settles_from_100_m_to_a_3d_fix_in_about_9_s() {
        let mut d = Double::new(Config::jmavsim(0, 2));
        let fixes: Vec<(u64, HIL_GPS_DATA)> = fly(&mut d, 7500, 0.0)
            .into_iter()
            .flat_map(|(f, _)| {
                f.messages.into_iter().filter_map(move |m| match m.message {
                    MavMessage::HIL_GPS(g) => Some((f.time_ms, g)),
                    _ => None,
                })
            })
            .collect();
        assert_eq!(fixes.len(), (30_000 - 1208) / 200 + 1);
        assert!(fixes[0].1.eph > 9000 && fixes[0].1.fix_type == 0);
        let first_3d = fixes.iter().find(|(_, g)| g.fix_type == 3).unwrap().0;
        assert!((8_000..10_500).contains(&first_3d), "{first_3d}");
        let last = &fixes.last().unwrap().1;
        assert_eq!((last.eph, last.epv, last.fix_type), (30, 40, 3));
        // The same settling at jMAVSim's own 50 ms: its coefficient exactly.
        let d50 = Double::new(Config {
            gps_interval_ms: 50,
            ..Config::jmavsim(0, 2)
        });
        assert!((d50.eph_coeff - 1.0 / 45.0).abs() < 1e-15);
    }

    #[test]
    fn the_magnetometer_reads_jmavsims_field_in_the_body_frame() {
        let f = Vector3::from(DEFAULT_MAG_FIELD_GAUSS);
        let decl = f.y.atan2(f.x).to_degrees();
        let incl = f.z.atan2(f.xy().norm()).to_degrees();
        assert!(
            (decl - 2.72).abs() < 0.01 && (incl - 63.4).abs() < 0.05,
            "{decl} {incl}"
        );
        let mut d = Double::new(quiet(0.0));
        d.body.attitude = UnitQuaternion::from_euler_angles(0.0, 0.0, std::f64::consts::FRAC_PI_2);
        let (fr, _) = d.next_frame();
        let s = sensor(&fr);
        // Facing east the north component lies along body -y.
        assert!((f64::from(s.xmag) - f.y).abs() < 1e-6);
        assert!((f64::from(s.ymag) + f.x).abs() < 1e-6);
        assert!((f64::from(s.zmag) - f.z).abs() < 1e-6);
        // The barometer: the home altitude's ISA pressure.
        assert!((f64::from(s.pressure_alt) - 488.0).abs() < 1e-3);
        assert!(
            (f64::from(s.abs_pressure) - 956.0).abs() < 0.2,
            "{}",
            s.abs_pressure
        );
    }

    #[test]
    fn only_the_first_peer_is_heard() {
        let a: SocketAddr = "127.0.0.1:5000".parse().unwrap();
        let b: SocketAddr = "127.0.0.1:5001".parse().unwrap();
        let mut p = PeerFilter::default();
        assert_eq!(p.classify(a), PeerVerdict::First);
        assert_eq!(p.classify(a), PeerVerdict::Peer);
        assert_eq!(p.classify(b), PeerVerdict::Other);
        assert_eq!(p.classify(b), PeerVerdict::Other);
        assert_eq!(p.classify(a), PeerVerdict::Peer);
        assert_eq!((p.peer, p.ignored), (Some(a), 2));
    }

    #[test]
    fn each_drop_fires_once_at_the_first_event_at_or_after_its_time() {
        let mut s = DropSchedule::new(&[0.01, 0.01, 0.02]);
        assert!(!s.fires(8_000));
        assert!(s.fires(12_000), "both 0.01 entries, one drop");
        assert!(!s.fires(16_000));
        assert!(s.fires(20_000));
        assert!(!s.fires(20_000));
        assert_eq!(s.pending(), 0);

        // A dropped datagram: its HIL_SENSOR is not sent, the rest of the frame is.
        let mut d = Double::new(Config {
            drop_datagram_at_s: vec![0.01],
            drop_answer_at_s: vec![0.02],
            ..quiet(0.0)
        });
        let mut seq = 0;
        let mut sent = vec![];
        let (f, _) = d.next_frame();
        sent.push(datagrams(&f, 1, MavlinkVersion::V2, &mut seq).len());
        for _ in 0..5 {
            assert_eq!(d.handle(&answer(0.0), 1), Handled::Answer);
            let (f, _) = d.next_frame();
            let hil_sensor_sent = f
                .messages
                .iter()
                .any(|m| !m.dropped && matches!(m.message, MavMessage::HIL_SENSOR(_)));
            assert_eq!(hil_sensor_sent, f.time_ms != 12, "{}", f.time_ms);
            sent.push(datagrams(&f, 1, MavlinkVersion::V2, &mut seq).len());
        }
        // Frame 0 has its HEARTBEAT and SYSTEM_TIME too; frame 12 ms none left.
        assert_eq!(sent, [3, 1, 1, 0, 1, 1]);
        assert_eq!(d.time_ms(), 20);
        // The first answer at 20 ms is ignored; the next one (a resend) steps.
        assert_eq!(d.handle(&answer(0.5), 1), Handled::AnswerDropped);
        assert_eq!(d.controls(), [0.0; 4]);
        assert_eq!(d.handle(&answer(0.5), 1), Handled::Answer);
        assert_eq!(d.controls(), [0.5; 4]);
        assert_eq!(
            d.stats,
            Stats {
                frames: 6,
                answers: 6,
                dropped_datagrams: 1,
                dropped_answers: 1
            }
        );
    }

    #[test]
    fn heartbeats_name_the_system_and_a_disarmed_one_stops_the_motors() {
        let mut d = Double::new(quiet(0.0));
        assert_eq!(d.sending_system_id(), UNKNOWN_SYSTEM_ID);
        assert_eq!(d.handle(&answer(0.75), 1), Handled::EarlyAnswer);
        let armed = MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            base_mode: MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED,
            ..Default::default()
        });
        assert_eq!(d.handle(&armed, 7), Handled::Heartbeat { first: true });
        assert_eq!(d.handle(&armed, 8), Handled::Heartbeat { first: false });
        assert_eq!(d.sending_system_id(), 7);
        d.next_frame();
        d.handle(&answer(0.75), 7);
        d.handle(&armed, 7);
        assert_eq!(d.controls(), [0.75; 4]);
        d.handle(&heartbeat(), 7);
        assert_eq!(d.controls(), [0.0; 4]);
        // Commands are sanitised.
        let mut m = link::common::HIL_ACTUATOR_CONTROLS_DATA::default();
        m.controls[..4].copy_from_slice(&[f32::NAN, 2.0, -1.0, 0.25]);
        d.handle(&MavMessage::HIL_ACTUATOR_CONTROLS(m), 7);
        assert_eq!(d.controls(), [0.0, 1.0, 0.0, 0.25]);
    }

    #[test]
    fn a_yaw_command_turns_the_vehicle_as_our_mixer_expects() {
        // More on rotors 0 and 1 (CCW in link::airframe): a positive (clockwise from above)
        // yaw rate; more on the front pair (0 and 2): nose up.
        let run = |u: [f64; 4]| {
            let mut d = Double::new(quiet(-50.0));
            d.next_frame();
            for _ in 0..50 {
                let mut m = link::common::HIL_ACTUATOR_CONTROLS_DATA::default();
                for (c, v) in m.controls.iter_mut().zip(u) {
                    *c = v as f32;
                }
                d.handle(&MavMessage::HIL_ACTUATOR_CONTROLS(m), 1);
                d.next_frame();
            }
            d.body().rates_frd_radps
        };
        let h = Quad::JMAVSIM.hover_command();
        let yaw = run([h + 0.05, h + 0.05, h - 0.05, h - 0.05]);
        assert!(
            yaw.z > 0.1 && yaw.x.abs() < 1e-9 && yaw.y.abs() < 1e-9,
            "{yaw}"
        );
        let pitch = run([h + 0.05, h - 0.05, h + 0.05, h - 0.05]);
        assert!(pitch.y > 0.1 && pitch.x.abs() < 1e-9, "{pitch}");
        let roll = run([h - 0.05, h + 0.05, h + 0.05, h - 0.05]);
        assert!(roll.x > 0.1 && roll.y.abs() < 1e-9, "{roll}");
    }

    #[test]
    fn the_same_seed_gives_the_same_frames() {
        let run = |seed| {
            let mut d = Double::new(Config::jmavsim(42, seed));
            d.handle(&truth_request(), 1);
            fly(&mut d, 400, 0.6)
                .into_iter()
                .map(|(f, _)| f.messages)
                .collect::<Vec<_>>()
        };
        assert_eq!(run(1), run(1));
        assert_ne!(run(1), run(2));
    }

    #[test]
    fn a_stream_is_split_into_whole_frames() {
        let mut seq = 0;
        let a = encode_one(&heartbeat(), 1, MavlinkVersion::V2, &mut seq);
        let b = encode_one(&answer(0.5), 1, MavlinkVersion::V1, &mut seq);
        let mut stream = vec![0x00, 0x42];
        stream.extend_from_slice(&a);
        stream.extend_from_slice(&b[..5]);
        let mut buf = stream.clone();
        assert_eq!(take_frames(&mut buf), vec![a.clone()]);
        assert_eq!(buf, b[..5]);
        buf.extend_from_slice(&b[5..]);
        // A corrupted frame's marker is skipped, the good one after it kept.
        let mut bad = a.clone();
        bad[12] ^= 0xFF;
        buf.extend_from_slice(&bad);
        buf.extend_from_slice(&a);
        assert_eq!(take_frames(&mut buf), vec![b.clone(), a.clone()]);
        assert!(buf.is_empty());
        // A frame of a message id no dialect here knows is skipped whole, not searched for
        // markers (one inside it could hold the stream waiting for bytes that never come).
        let mut unknown = vec![
            0xFD, 4, 0, 0, 9, 1, 1, 0x10, 0x27, 0, 0xFE, 0xFD, 0xFE, 0xFD,
        ];
        unknown.extend_from_slice(&[0x12, 0x34]);
        buf.extend_from_slice(&unknown);
        buf.extend_from_slice(&a);
        assert_eq!(take_frames(&mut buf), vec![a.clone()]);
        assert!(buf.is_empty());
    }

    #[test]
    fn the_projection_is_jmavsims_sphere() {
        let home = Geodetic::DEFAULT_HOME;
        let p = reproject(&home, &Vector3::new(1000.0, 0.0, -10.0));
        // 1 km north on a 6371 km sphere.
        let dlat = (1000.0 / EARTH_RADIUS_M).to_degrees();
        assert!((p.lat_deg - home.lat_deg - dlat).abs() < 1e-9);
        assert!((p.lon_deg - home.lon_deg).abs() < 1e-12);
        assert_eq!(p.alt_amsl_m, 498.0);
        let e = reproject(&home, &Vector3::new(0.0, 1000.0, 0.0));
        let dlon = (1000.0 / (EARTH_RADIUS_M * home.lat_deg.to_radians().cos())).to_degrees();
        assert!((e.lon_deg - home.lon_deg - dlon).abs() < 1e-7);
    }
}
