//! The simulator link: PX4's HIL message set as typed SI structs.
//!
//! | direction | message | here |
//! |---|---|---|
//! | sim -> autopilot | HIL_SENSOR (IMU every frame; mag, baro when `fields_updated` says) | [`SensorFrame`] |
//! | sim -> autopilot | HIL_GPS (at the GPS rate, after its latency) | [`GpsFix`] |
//! | sim -> autopilot | HIL_STATE_QUATERNION (ground truth: logs and scoring only) | [`TruthState`] |
//! | autopilot -> sim | HIL_ACTUATOR_CONTROLS (motors 0..1 in [`crate::airframe`] order) | [`ActuatorCommand`] |
//!
//! Units on the wire are PX4's: m/s^2, rad/s, gauss, hPa, degE7, mm, cm/s, cm. Each lockstep frame
//! of our simulator is one datagram holding HIL_SENSOR, optionally HIL_GPS, and
//! HIL_STATE_QUATERNION, all with the same `time_usec`; the autopilot answers it with one
//! HIL_ACTUATOR_CONTROLS carrying that same `time_usec`. Other simulators group them otherwise
//! (jMAVSim: one message per datagram), which the autopilot's node accepts.
//!
//! Fields read as PX4's simulator_mavlink reads them, where the message definition and the
//! simulators differ: HIL_STATE_QUATERNION `alt` is AMSL mm (jMAVSim writes NED z instead: the
//! autopilot's `--truth-alt local-down`), its `xacc..zacc` are the NED kinematic acceleration
//! times 1000 (PX4: `xacc / 1000` into the ground-truth `ax`; the definition says body mG).
//! See docs/NOTES.md, "Other simulators on the simulator link".

use mavlink::dialects::common::{
    GpsFixType, HilActuatorControlsFlags, HilSensorUpdatedFlags, MavModeFlag,
    HIL_ACTUATOR_CONTROLS_DATA, HIL_GPS_DATA, HIL_SENSOR_DATA, HIL_STATE_QUATERNION_DATA,
};
use nalgebra::{Quaternion, UnitQuaternion, Vector3};

use crate::airframe::MOTOR_COUNT;
use crate::geo::{deg_to_e7, e7_to_deg, m_to_mm, mps_to_cmps_i16, Geodetic};

/// Barometer reading.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BaroSample {
    pub abs_pressure_hpa: f64,
    /// Pressure altitude (ISA), m AMSL.
    pub pressure_alt_m: f64,
    pub temperature_c: f64,
}

/// One HIL_SENSOR frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensorFrame {
    pub time_us: u64,
    /// Specific force in the FRD body frame (at rest, level: (0, 0, -g)), m/s^2.
    pub accel_frd_mps2: Vector3<f64>,
    pub gyro_frd_radps: Vector3<f64>,
    /// Magnetic field in the FRD body frame, gauss; `None` if not updated this frame.
    pub mag_frd_gauss: Option<Vector3<f64>>,
    /// `None` if not updated this frame.
    pub baro: Option<BaroSample>,
}

impl SensorFrame {
    pub fn to_mavlink(&self) -> HIL_SENSOR_DATA {
        let mut flags = HilSensorUpdatedFlags::HIL_SENSOR_UPDATED_XACC
            | HilSensorUpdatedFlags::HIL_SENSOR_UPDATED_YACC
            | HilSensorUpdatedFlags::HIL_SENSOR_UPDATED_ZACC
            | HilSensorUpdatedFlags::HIL_SENSOR_UPDATED_XGYRO
            | HilSensorUpdatedFlags::HIL_SENSOR_UPDATED_YGYRO
            | HilSensorUpdatedFlags::HIL_SENSOR_UPDATED_ZGYRO;
        let mag = self.mag_frd_gauss.unwrap_or_else(Vector3::zeros);
        if self.mag_frd_gauss.is_some() {
            flags |= HilSensorUpdatedFlags::HIL_SENSOR_UPDATED_XMAG
                | HilSensorUpdatedFlags::HIL_SENSOR_UPDATED_YMAG
                | HilSensorUpdatedFlags::HIL_SENSOR_UPDATED_ZMAG;
        }
        let baro = self.baro.unwrap_or(BaroSample {
            abs_pressure_hpa: 0.0,
            pressure_alt_m: 0.0,
            temperature_c: 0.0,
        });
        if self.baro.is_some() {
            flags |= HilSensorUpdatedFlags::HIL_SENSOR_UPDATED_ABS_PRESSURE
                | HilSensorUpdatedFlags::HIL_SENSOR_UPDATED_PRESSURE_ALT
                | HilSensorUpdatedFlags::HIL_SENSOR_UPDATED_TEMPERATURE;
        }
        HIL_SENSOR_DATA {
            time_usec: self.time_us,
            xacc: self.accel_frd_mps2.x as f32,
            yacc: self.accel_frd_mps2.y as f32,
            zacc: self.accel_frd_mps2.z as f32,
            xgyro: self.gyro_frd_radps.x as f32,
            ygyro: self.gyro_frd_radps.y as f32,
            zgyro: self.gyro_frd_radps.z as f32,
            xmag: mag.x as f32,
            ymag: mag.y as f32,
            zmag: mag.z as f32,
            abs_pressure: baro.abs_pressure_hpa as f32,
            diff_pressure: 0.0,
            pressure_alt: baro.pressure_alt_m as f32,
            temperature: baro.temperature_c as f32,
            fields_updated: flags,
            id: 0,
        }
    }

    pub fn from_mavlink(m: &HIL_SENSOR_DATA) -> Self {
        let f = m.fields_updated;
        let v = |x: f32, y: f32, z: f32| Vector3::new(f64::from(x), f64::from(y), f64::from(z));
        Self {
            time_us: m.time_usec,
            accel_frd_mps2: v(m.xacc, m.yacc, m.zacc),
            gyro_frd_radps: v(m.xgyro, m.ygyro, m.zgyro),
            mag_frd_gauss: f
                .contains(HilSensorUpdatedFlags::HIL_SENSOR_UPDATED_XMAG)
                .then(|| v(m.xmag, m.ymag, m.zmag)),
            baro: f
                .contains(HilSensorUpdatedFlags::HIL_SENSOR_UPDATED_ABS_PRESSURE)
                .then(|| BaroSample {
                    abs_pressure_hpa: f64::from(m.abs_pressure),
                    pressure_alt_m: f64::from(m.pressure_alt),
                    temperature_c: f64::from(m.temperature),
                }),
        }
    }
}

/// One HIL_GPS fix.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GpsFix {
    /// Time of the measurement (the simulator sends it `latency` later).
    pub time_us: u64,
    pub position: Geodetic,
    pub vel_ned_mps: Vector3<f64>,
    /// Horizontal / vertical position accuracy (1 sigma), m.
    pub eph_m: f64,
    pub epv_m: f64,
    /// 0-1 no fix, 2 2D, 3 3D.
    pub fix_type: u8,
    pub satellites: u8,
}

impl GpsFix {
    pub fn to_mavlink(&self) -> HIL_GPS_DATA {
        let v = self.vel_ned_mps;
        let ground = (v.x * v.x + v.y * v.y).sqrt();
        let cog = if ground > 0.05 {
            (v.y.atan2(v.x).to_degrees().rem_euclid(360.0) * 100.0).round() as u16
        } else {
            u16::MAX
        };
        HIL_GPS_DATA {
            time_usec: self.time_us,
            fix_type: self.fix_type,
            lat: deg_to_e7(self.position.lat_deg),
            lon: deg_to_e7(self.position.lon_deg),
            alt: m_to_mm(self.position.alt_amsl_m),
            eph: (self.eph_m * 100.0).round().clamp(0.0, 65_534.0) as u16,
            epv: (self.epv_m * 100.0).round().clamp(0.0, 65_534.0) as u16,
            vel: (ground * 100.0).round().clamp(0.0, 65_534.0) as u16,
            vn: mps_to_cmps_i16(v.x),
            ve: mps_to_cmps_i16(v.y),
            vd: mps_to_cmps_i16(v.z),
            cog,
            satellites_visible: self.satellites,
            id: 0,
            yaw: 0,
        }
    }

    pub fn from_mavlink(m: &HIL_GPS_DATA) -> Self {
        Self {
            time_us: m.time_usec,
            position: geodetic_from_wire(m.lat, m.lon, m.alt),
            vel_ned_mps: cmps_to_mps(m.vn, m.ve, m.vd),
            eph_m: f64::from(m.eph) / 100.0,
            epv_m: f64::from(m.epv) / 100.0,
            fix_type: m.fix_type,
            satellites: m.satellites_visible,
        }
    }

    pub fn has_3d_fix(&self) -> bool {
        self.fix_type >= GpsFixType::GPS_FIX_TYPE_3D_FIX as u8
    }
}

/// Ground truth (HIL_STATE_QUATERNION).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TruthState {
    pub time_us: u64,
    /// Rotation from the FRD body frame to NED.
    pub attitude: UnitQuaternion<f64>,
    pub rates_frd_radps: Vector3<f64>,
    pub position: Geodetic,
    pub vel_ned_mps: Vector3<f64>,
    /// Acceleration in NED (kinematic: 0 at rest), m/s^2. On the wire `xacc..zacc` carry it
    /// times 1000, as PX4's simulator_mavlink reads them (`xacc / 1000` into the ground-truth
    /// local position's `ax`) and jMAVSim writes them; not the message definition's body mG.
    pub accel_ned_mps2: Vector3<f64>,
}

/// A position from the wire's degE7 latitude and longitude and mm altitude.
fn geodetic_from_wire(lat_e7: i32, lon_e7: i32, alt_mm: i32) -> Geodetic {
    Geodetic {
        lat_deg: e7_to_deg(lat_e7),
        lon_deg: e7_to_deg(lon_e7),
        alt_amsl_m: f64::from(alt_mm) / 1000.0,
    }
}

/// A velocity from the wire's cm/s components.
fn cmps_to_mps(x: i16, y: i16, z: i16) -> Vector3<f64> {
    Vector3::new(x, y, z).map(|v| f64::from(v) / 100.0)
}

/// Wire units of HIL_STATE_QUATERNION's `xacc..zacc` per m/s^2 (PX4 divides by 1000).
const ACC_WIRE_PER_MPS2: f64 = 1000.0;

impl TruthState {
    /// The specific force in the body frame (what an ideal accelerometer reads), m/s^2.
    pub fn specific_force_frd(&self) -> Vector3<f64> {
        self.attitude.inverse()
            * (self.accel_ned_mps2 - Vector3::new(0.0, 0.0, crate::GRAVITY_MPS2))
    }

    /// `alt` read as jMAVSim writes it: millimetres of NED z (down) from its origin, not AMSL
    /// (`--truth-alt local-down`): the altitude becomes `origin_alt_m - z`.
    pub fn with_local_down_altitude(mut self, origin_alt_m: f64) -> Self {
        self.position.alt_amsl_m = origin_alt_m - self.position.alt_amsl_m;
        self
    }

    pub fn to_mavlink(&self) -> HIL_STATE_QUATERNION_DATA {
        let q = self.attitude.quaternion();
        let acc = |a: f64| (a * ACC_WIRE_PER_MPS2).round().clamp(-32_768.0, 32_767.0) as i16;
        let speed = (self.vel_ned_mps.norm() * 100.0)
            .round()
            .clamp(0.0, 65_534.0) as u16;
        HIL_STATE_QUATERNION_DATA {
            time_usec: self.time_us,
            attitude_quaternion: [q.w as f32, q.i as f32, q.j as f32, q.k as f32],
            rollspeed: self.rates_frd_radps.x as f32,
            pitchspeed: self.rates_frd_radps.y as f32,
            yawspeed: self.rates_frd_radps.z as f32,
            lat: deg_to_e7(self.position.lat_deg),
            lon: deg_to_e7(self.position.lon_deg),
            alt: m_to_mm(self.position.alt_amsl_m),
            vx: mps_to_cmps_i16(self.vel_ned_mps.x),
            vy: mps_to_cmps_i16(self.vel_ned_mps.y),
            vz: mps_to_cmps_i16(self.vel_ned_mps.z),
            ind_airspeed: speed,
            true_airspeed: speed,
            xacc: acc(self.accel_ned_mps2.x),
            yacc: acc(self.accel_ned_mps2.y),
            zacc: acc(self.accel_ned_mps2.z),
        }
    }

    pub fn from_mavlink(m: &HIL_STATE_QUATERNION_DATA) -> Self {
        let [w, x, y, z] = m.attitude_quaternion.map(f64::from);
        Self {
            time_us: m.time_usec,
            attitude: UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z)),
            rates_frd_radps: Vector3::new(
                f64::from(m.rollspeed),
                f64::from(m.pitchspeed),
                f64::from(m.yawspeed),
            ),
            position: geodetic_from_wire(m.lat, m.lon, m.alt),
            vel_ned_mps: cmps_to_mps(m.vx, m.vy, m.vz),
            accel_ned_mps2: Vector3::new(
                f64::from(m.xacc) / ACC_WIRE_PER_MPS2,
                f64::from(m.yacc) / ACC_WIRE_PER_MPS2,
                f64::from(m.zacc) / ACC_WIRE_PER_MPS2,
            ),
        }
    }
}

/// Motor commands answering the sensor frame of `time_us`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ActuatorCommand {
    pub time_us: u64,
    /// Per-motor command 0..1 in wire order (see [`crate::airframe`]).
    pub motors: [f64; MOTOR_COUNT],
    pub armed: bool,
}

impl ActuatorCommand {
    pub fn to_mavlink(&self) -> HIL_ACTUATOR_CONTROLS_DATA {
        let mut controls = [0.0f32; 16];
        for (c, m) in controls.iter_mut().zip(self.motors) {
            *c = m as f32;
        }
        let mut mode = MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED;
        if self.armed {
            mode |= MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED;
        }
        HIL_ACTUATOR_CONTROLS_DATA {
            time_usec: self.time_us,
            controls,
            mode,
            flags: HilActuatorControlsFlags::HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP,
        }
    }

    /// Reads a command; non-finite values become 0 and everything is clamped to 0..1, so a
    /// corrupt command can never drive the physics outside the actuator's range.
    pub fn from_mavlink(m: &HIL_ACTUATOR_CONTROLS_DATA) -> Self {
        let armed = m.mode.contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED);
        let motors = std::array::from_fn(|i| {
            let c = f64::from(m.controls[i]);
            if c.is_finite() && armed {
                c.clamp(0.0, 1.0)
            } else {
                0.0
            }
        });
        Self {
            time_us: m.time_usec,
            motors,
            armed,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::codec::{encode, Decoder};
    use crate::MavMessage;
    use mavlink::{MavHeader, MavlinkVersion};

    fn round_trip(msg: MavMessage) -> MavMessage {
        let mut buf = Vec::new();
        encode(MavlinkVersion::V2, MavHeader::default(), &msg, &mut buf);
        let mut out = None;
        Decoder::new().decode(&buf, |f| out = Some(f.message.unwrap()));
        out.unwrap()
    }

    #[test]
    fn sensor_frame_round_trips_with_optional_fields() {
        let s = SensorFrame {
            time_us: 123_456,
            accel_frd_mps2: Vector3::new(0.1, -0.2, -9.8),
            gyro_frd_radps: Vector3::new(0.01, 0.02, -0.03),
            mag_frd_gauss: Some(Vector3::new(0.2, 0.0, 0.4)),
            baro: None,
        };
        let MavMessage::HIL_SENSOR(m) = round_trip(MavMessage::HIL_SENSOR(s.to_mavlink())) else {
            panic!()
        };
        let back = SensorFrame::from_mavlink(&m);
        assert_eq!(back.time_us, s.time_us);
        assert!((back.accel_frd_mps2 - s.accel_frd_mps2).norm() < 1e-5);
        assert!(back.mag_frd_gauss.is_some());
        assert!(back.baro.is_none());
    }

    #[test]
    fn gps_velocity_signs_and_course() {
        let g = GpsFix {
            time_us: 1,
            position: Geodetic::DEFAULT_HOME,
            vel_ned_mps: Vector3::new(0.0, 2.0, -1.0),
            eph_m: 0.5,
            epv_m: 0.8,
            fix_type: 3,
            satellites: 12,
        };
        let m = g.to_mavlink();
        assert_eq!((m.vn, m.ve, m.vd), (0, 200, -100));
        assert_eq!(m.cog, 9000, "moving east is a course of 90 degrees");
        let back = GpsFix::from_mavlink(&m);
        assert!((back.vel_ned_mps - g.vel_ned_mps).norm() < 1e-9);
        assert!(back.has_3d_fix());
    }

    #[test]
    fn truth_quaternion_is_wxyz_body_to_ned() {
        let att = UnitQuaternion::from_euler_angles(0.1, -0.2, 1.0);
        let t = TruthState {
            time_us: 5,
            attitude: att,
            rates_frd_radps: Vector3::new(0.1, 0.2, 0.3),
            position: Geodetic::DEFAULT_HOME,
            vel_ned_mps: Vector3::new(1.0, -1.0, 0.5),
            accel_ned_mps2: Vector3::new(0.5, 0.0, -1.0),
        };
        let m = t.to_mavlink();
        assert!((f64::from(m.attitude_quaternion[0]) - att.w).abs() < 1e-6);
        assert_eq!(
            (m.xacc, m.zacc),
            (500, -1000),
            "NED acceleration times 1000, as PX4 reads it"
        );
        let back = TruthState::from_mavlink(&m);
        assert!(back.attitude.angle_to(&att) < 1e-6);
        assert!((back.accel_ned_mps2 - t.accel_ned_mps2).norm() < 1e-9);
        // At rest and level an accelerometer reads -g along body z.
        let rest = TruthState {
            attitude: UnitQuaternion::identity(),
            accel_ned_mps2: Vector3::zeros(),
            ..t
        };
        let f = rest.specific_force_frd();
        assert!((f - Vector3::new(0.0, 0.0, -crate::GRAVITY_MPS2)).norm() < 1e-12);
        // jMAVSim's alt: 1000 x NED z from its origin; 2 m up is -2000.
        let mut up = t.to_mavlink();
        up.alt = -2000;
        let back = TruthState::from_mavlink(&up).with_local_down_altitude(488.0);
        assert!((back.position.alt_amsl_m - 490.0).abs() < 1e-9);
    }

    #[test]
    fn actuator_commands_are_sanitised() {
        let mut m = ActuatorCommand {
            time_us: 9,
            motors: [0.5, 0.6, 0.7, 0.8],
            armed: true,
        }
        .to_mavlink();
        m.controls[0] = f32::NAN;
        m.controls[1] = 7.0;
        m.controls[2] = -3.0;
        let c = ActuatorCommand::from_mavlink(&m);
        assert_eq!(c.motors[0], 0.0);
        assert_eq!(c.motors[1], 1.0);
        assert_eq!(c.motors[2], 0.0);
        assert!((c.motors[3] - 0.8).abs() < 1e-6);
        m.mode = MavModeFlag::empty();
        let disarmed = ActuatorCommand::from_mavlink(&m);
        assert_eq!(disarmed.motors, [0.0; 4], "disarmed motors never spin");
    }
}
