//! Sensor models: IMU (white noise plus bias random walk), GPS (position and velocity at its
//! rate, delivered after its latency), barometer (ISA pressure altitude), magnetometer (a dipole
//! field at the home latitude). Each sensor draws from its own seeded stream.
//!
//! Failures ([`SensorFaults`], from `--fault` or a forwarded MAV_CMD_INJECT_FAILURE; what each
//! type does is [`link::failure`]'s table) act on what a sensor outputs, after its noise is
//! drawn: every stream draws the same numbers with or without a failure, so a sensor that is
//! made `ok` again carries on as if it had never failed, and a flight without failures is the
//! same bit for bit.

use std::collections::VecDeque;

use link::failure::FailureType;
use link::geo::LocalFrame;
use link::hil::{BaroSample, GpsFix, SensorFrame};
use link::rng::Rng;
use nalgebra::Vector3;

use crate::params::Sensors;
use crate::physics::Quadrotor;

/// Earth's field at home (a centred dipole, shared with the autopilot's field model).
pub use link::geo::dipole_field_ned_gauss;

/// ISA static pressure at an altitude, hPa.
pub fn isa_pressure_hpa(alt_amsl_m: f64) -> f64 {
    1013.25 * (1.0 - 2.255_77e-5 * alt_amsl_m).powf(5.255_88)
}

#[derive(Debug, Clone)]
pub struct SensorSuite {
    p: Sensors,
    frame: LocalFrame,
    mag_field_ned: Vector3<f64>,
    imu_rng: Rng,
    gps_rng: Rng,
    baro_rng: Rng,
    mag_rng: Rng,
    pub gyro_bias_radps: Vector3<f64>,
    pub accel_bias_mps2: Vector3<f64>,
    imu_dt_s: f64,
    next_gps_us: u64,
    next_baro_us: u64,
    next_mag_us: u64,
    gps_queue: VecDeque<(u64, GpsFix)>,
    /// The sensors' failures (fault injection).
    pub faults: SensorFaults,
    /// The last output of each sensor (what a stuck one repeats).
    last: LastOutputs,
    /// Garbage's own stream, made at the first garbage (so no other stream moves).
    garbage_rng: Option<Rng>,
}

/// What each sensor is failing with ([`FailureType::Ok`]: not failing).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensorFaults {
    pub gyro: FailureType,
    pub accel: FailureType,
    pub mag: FailureType,
    pub baro: FailureType,
    pub gps: FailureType,
}

impl Default for SensorFaults {
    fn default() -> Self {
        Self {
            gyro: FailureType::Ok,
            accel: FailureType::Ok,
            mag: FailureType::Ok,
            baro: FailureType::Ok,
            gps: FailureType::Ok,
        }
    }
}

#[derive(Debug, Clone, Copy, Default)]
struct LastOutputs {
    gyro: Option<Vector3<f64>>,
    accel: Option<Vector3<f64>>,
    mag: Option<Vector3<f64>>,
    baro: Option<BaroSample>,
    gps: Option<GpsFix>,
}

/// `wrong`: the gyro's bias step on each axis, rad/s.
const WRONG_GYRO_BIAS_RADPS: f64 = 0.1;
/// `wrong`: the accelerometer's bias step on each axis, m/s^2.
const WRONG_ACCEL_BIAS_MPS2: f64 = 1.0;
/// `wrong`: the barometer's pressure-altitude step, m.
const WRONG_BARO_STEP_M: f64 = 20.0;
/// `wrong`: every GPS position this far north, m.
const WRONG_GPS_NORTH_M: f64 = 30.0;
/// `garbage`: the half-widths of the uniform noise (gyro rad/s, accel m/s^2, mag gauss, baro
/// m about the true altitude, GPS m horizontally about home and m/s of velocity).
const GARBAGE_GYRO_RADPS: f64 = 10.0;
const GARBAGE_ACCEL_MPS2: f64 = 50.0;
const GARBAGE_MAG_GAUSS: f64 = 1.0;
const GARBAGE_BARO_M: f64 = 100.0;
const GARBAGE_GPS_M: f64 = 1000.0;
const GARBAGE_GPS_MPS: f64 = 20.0;

/// A 3-vector sensor's output under `fault`: `last` the previous output (stuck), `wrong` what
/// a wrong sensor makes of the reading.
fn faulty3(
    fault: FailureType,
    reading: Vector3<f64>,
    last: &mut Option<Vector3<f64>>,
    garbage: Option<Vector3<f64>>,
    wrong: impl Fn(Vector3<f64>) -> Vector3<f64>,
) -> Option<Vector3<f64>> {
    let out = match fault {
        // Intermittent is the links' only (the failure table does not make it for a sensor).
        FailureType::Ok | FailureType::Intermittent => Some(reading),
        FailureType::Off => None,
        FailureType::Stuck => Some(last.unwrap_or(reading)),
        FailureType::Garbage => garbage,
        FailureType::Wrong => Some(wrong(reading)),
    };
    if out.is_some() {
        *last = out;
    }
    out
}

fn period_us(rate_hz: f64) -> u64 {
    (1e6 / rate_hz).round().max(1.0) as u64
}

impl SensorSuite {
    pub fn new(p: Sensors, frame: LocalFrame, imu_rate_hz: f64, rng: &mut Rng) -> Self {
        let mut imu_rng = rng.fork(1);
        let gyro_bias = imu_rng.normal3(p.gyro_initial_bias_sigma_radps);
        let accel_bias = imu_rng.normal3(p.accel_initial_bias_sigma_mps2);
        Self {
            mag_field_ned: dipole_field_ned_gauss(frame.home.lat_deg),
            frame,
            imu_rng,
            gps_rng: rng.fork(2),
            baro_rng: rng.fork(3),
            mag_rng: rng.fork(4),
            gyro_bias_radps: gyro_bias,
            accel_bias_mps2: accel_bias,
            imu_dt_s: 1.0 / imu_rate_hz,
            next_gps_us: 0,
            next_baro_us: 0,
            next_mag_us: 0,
            gps_queue: VecDeque::new(),
            faults: SensorFaults::default(),
            last: LastOutputs::default(),
            garbage_rng: None,
            p,
        }
    }

    pub fn params(&self) -> &Sensors {
        &self.p
    }

    /// Uniform in -1..1 per axis, from garbage's own stream.
    fn garbage3(&mut self) -> Vector3<f64> {
        let seed_from = &self.gps_rng;
        let r = self
            .garbage_rng
            .get_or_insert_with(|| seed_from.clone().fork(0x6A2B_A6E0));
        Vector3::new(
            2.0 * r.uniform() - 1.0,
            2.0 * r.uniform() - 1.0,
            2.0 * r.uniform() - 1.0,
        )
    }

    /// The sensors' outputs under [`Self::faults`] (the readings are drawn as without them).
    #[allow(clippy::type_complexity)]
    fn apply_faults(
        &mut self,
        t_us: u64,
        gyro: Vector3<f64>,
        accel: Vector3<f64>,
        mag: Option<Vector3<f64>>,
        baro: Option<BaroSample>,
        fix: Option<GpsFix>,
    ) -> (
        Vector3<f64>,
        Vector3<f64>,
        Option<Vector3<f64>>,
        Option<BaroSample>,
        Option<GpsFix>,
    ) {
        let f = self.faults;
        let garbage = |on: bool, scale: f64, suite: &mut Self| on.then(|| suite.garbage3() * scale);
        let g = garbage(f.gyro == FailureType::Garbage, GARBAGE_GYRO_RADPS, self);
        let gyro = faulty3(f.gyro, gyro, &mut self.last.gyro, g, |w| {
            w + Vector3::repeat(WRONG_GYRO_BIAS_RADPS)
        })
        .unwrap_or(gyro);
        let g = garbage(f.accel == FailureType::Garbage, GARBAGE_ACCEL_MPS2, self);
        let accel = faulty3(f.accel, accel, &mut self.last.accel, g, |a| {
            a + Vector3::repeat(WRONG_ACCEL_BIAS_MPS2)
        })
        .unwrap_or(accel);
        let mag = match mag {
            Some(m) => {
                let g = garbage(f.mag == FailureType::Garbage, GARBAGE_MAG_GAUSS, self);
                faulty3(f.mag, m, &mut self.last.mag, g, |m| {
                    Vector3::new(-m.y, m.x, m.z)
                })
            }
            None => None,
        };
        let baro = match baro {
            Some(b) => {
                let alt = match f.baro {
                    FailureType::Ok | FailureType::Intermittent => Some(b.pressure_alt_m),
                    FailureType::Off => None,
                    FailureType::Stuck => Some(
                        self.last
                            .baro
                            .map_or(b.pressure_alt_m, |l| l.pressure_alt_m),
                    ),
                    FailureType::Garbage => {
                        Some(b.pressure_alt_m + self.garbage3().x * GARBAGE_BARO_M)
                    }
                    FailureType::Wrong => Some(b.pressure_alt_m + WRONG_BARO_STEP_M),
                };
                let out = alt.map(|a| BaroSample {
                    abs_pressure_hpa: isa_pressure_hpa(a),
                    pressure_alt_m: a,
                    ..b
                });
                if out.is_some() {
                    self.last.baro = out;
                }
                out
            }
            None => None,
        };
        let fix = match fix {
            Some(x) => {
                let out = match f.gps {
                    FailureType::Ok | FailureType::Intermittent => Some(x),
                    FailureType::Off => None,
                    FailureType::Stuck => Some(GpsFix {
                        time_us: t_us,
                        ..self.last.gps.unwrap_or(x)
                    }),
                    FailureType::Garbage => {
                        let p = self.garbage3();
                        let v = self.garbage3() * GARBAGE_GPS_MPS;
                        let ned = Vector3::new(
                            p.x * GARBAGE_GPS_M,
                            p.y * GARBAGE_GPS_M,
                            p.z * 0.1 * GARBAGE_GPS_M,
                        );
                        Some(GpsFix {
                            position: self.frame.to_geodetic(&ned),
                            vel_ned_mps: v,
                            ..x
                        })
                    }
                    FailureType::Wrong => {
                        let ned = self.frame.to_ned(&x.position)
                            + Vector3::new(WRONG_GPS_NORTH_M, 0.0, 0.0);
                        Some(GpsFix {
                            position: self.frame.to_geodetic(&ned),
                            ..x
                        })
                    }
                };
                if out.is_some() {
                    self.last.gps = out;
                }
                out
            }
            None => None,
        };
        (gyro, accel, mag, baro, fix)
    }

    /// Samples every sensor due at `t_us`; the GPS fix returned (if any) is one measured
    /// `gps_latency_s` earlier.
    pub fn sample(&mut self, t_us: u64, quad: &Quadrotor) -> (SensorFrame, Option<GpsFix>) {
        let p = &self.p;
        let s = &quad.state;
        let rate = 1.0 / self.imu_dt_s;
        // IMU: bias random walk, then white noise.
        self.gyro_bias_radps += self
            .imu_rng
            .normal3(p.gyro_bias_random_walk_radps2_per_rthz * self.imu_dt_s.sqrt());
        self.accel_bias_mps2 += self
            .imu_rng
            .normal3(p.accel_bias_random_walk_mps3_per_rthz * self.imu_dt_s.sqrt());
        let gyro = s.rates_frd_radps
            + self.gyro_bias_radps
            + self
                .imu_rng
                .normal3(p.gyro_noise_density_radps_per_rthz * rate.sqrt());
        let accel = quad.specific_force_frd()
            + self.accel_bias_mps2
            + self
                .imu_rng
                .normal3(p.accel_noise_density_mps2_per_rthz * rate.sqrt());

        let geo = self.frame.to_geodetic(&s.pos_ned_m);
        let mut baro = None;
        if t_us >= self.next_baro_us {
            self.next_baro_us += period_us(p.baro_rate_hz);
            let alt = geo.alt_amsl_m + self.baro_rng.normal() * p.baro_sigma_m;
            baro = Some(BaroSample {
                abs_pressure_hpa: isa_pressure_hpa(alt),
                pressure_alt_m: alt,
                temperature_c: 15.0 - 6.5e-3 * geo.alt_amsl_m,
            });
        }
        let mut mag = None;
        if t_us >= self.next_mag_us {
            self.next_mag_us += period_us(p.mag_rate_hz);
            mag = Some(
                s.attitude.inverse_transform_vector(&self.mag_field_ned)
                    + self.mag_rng.normal3(p.mag_sigma_gauss),
            );
        }
        let mut fix = None;
        if t_us >= self.next_gps_us {
            self.next_gps_us += period_us(p.gps_rate_hz);
            let h = p.gps_horizontal_sigma_m;
            let noise = Vector3::new(
                self.gps_rng.normal() * h,
                self.gps_rng.normal() * h,
                self.gps_rng.normal() * p.gps_vertical_sigma_m,
            );
            fix = Some(GpsFix {
                time_us: t_us,
                position: self.frame.to_geodetic(&(s.pos_ned_m + noise)),
                vel_ned_mps: s.vel_ned_mps + self.gps_rng.normal3(p.gps_velocity_sigma_mps),
                eph_m: h,
                epv_m: p.gps_vertical_sigma_m,
                fix_type: 3,
                satellites: 12,
            });
        }
        let (gyro, accel, mag, baro, fix) = self.apply_faults(t_us, gyro, accel, mag, baro, fix);
        if let Some(fix) = fix {
            let due = t_us + (self.p.gps_latency_s * 1e6).round() as u64;
            self.gps_queue.push_back((due, fix));
        }
        let gps = match self.gps_queue.front() {
            Some((due, _)) if *due <= t_us => self.gps_queue.pop_front().map(|(_, f)| f),
            _ => None,
        };
        (
            SensorFrame {
                time_us: t_us,
                accel_frd_mps2: accel,
                gyro_frd_radps: gyro,
                mag_frd_gauss: mag,
                baro,
            },
            gps,
        )
    }
}
