//! Sensor models: IMU (white noise plus bias random walk), GPS (position and velocity at its
//! rate, delivered after its latency), barometer (ISA pressure altitude), magnetometer (a dipole
//! field at the home latitude). Each sensor draws from its own seeded stream.

use std::collections::VecDeque;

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
    /// GPS output switched off (fault injection).
    pub gps_enabled: bool,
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
            gps_enabled: true,
            p,
        }
    }

    pub fn params(&self) -> &Sensors {
        &self.p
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
        if t_us >= self.next_gps_us {
            self.next_gps_us += period_us(p.gps_rate_hz);
            let h = p.gps_horizontal_sigma_m;
            let noise = Vector3::new(
                self.gps_rng.normal() * h,
                self.gps_rng.normal() * h,
                self.gps_rng.normal() * p.gps_vertical_sigma_m,
            );
            let fix = GpsFix {
                time_us: t_us,
                position: self.frame.to_geodetic(&(s.pos_ned_m + noise)),
                vel_ned_mps: s.vel_ned_mps + self.gps_rng.normal3(p.gps_velocity_sigma_mps),
                eph_m: h,
                epv_m: p.gps_vertical_sigma_m,
                fix_type: 3,
                satellites: 12,
            };
            let due = t_us + (p.gps_latency_s * 1e6).round() as u64;
            if self.gps_enabled {
                self.gps_queue.push_back((due, fix));
            }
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
