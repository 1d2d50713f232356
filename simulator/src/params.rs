//! The simulator's typed parameters: the `[simulator]` section of a vehicle file (drag, contact,
//! sensor noise) plus the run options (rates, wind, home, seed). Units are in the field names.

use link::geo::Geodetic;
use link::validate;
use serde::{Deserialize, Serialize};

/// Body-axis (FRD) aerodynamic drag on the air-relative velocity:
/// `F = -(c1 v + c2 |v| v)` per axis, and a rotational damping moment `-c_rot w`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Drag {
    pub linear_n_per_mps: [f64; 3],
    pub quadratic_n_per_mps2: [f64; 3],
    pub rotational_nm_per_radps: [f64; 3],
}

impl Default for Drag {
    fn default() -> Self {
        Self {
            linear_n_per_mps: [0.1, 0.1, 0.15],
            quadratic_n_per_mps2: [0.05, 0.05, 0.1],
            rotational_nm_per_radps: [0.002, 0.002, 0.003],
        }
    }
}

/// Ground contact limits: a touch-down faster than this, or tilted more, is a crash.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Contact {
    pub max_touchdown_speed_mps: f64,
    pub max_touchdown_tilt_deg: f64,
    pub max_touchdown_horizontal_speed_mps: f64,
}

impl Default for Contact {
    fn default() -> Self {
        Self {
            max_touchdown_speed_mps: 2.0,
            max_touchdown_tilt_deg: 35.0,
            max_touchdown_horizontal_speed_mps: 2.0,
        }
    }
}

/// Sensor models. Noise densities are continuous-time: the per-sample standard deviation is
/// `density * sqrt(rate)`; random walks grow as `density * sqrt(t)`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Sensors {
    pub gyro_noise_density_radps_per_rthz: f64,
    pub gyro_bias_random_walk_radps2_per_rthz: f64,
    /// Standard deviation of each axis's turn-on bias, rad/s.
    pub gyro_initial_bias_sigma_radps: f64,
    pub accel_noise_density_mps2_per_rthz: f64,
    pub accel_bias_random_walk_mps3_per_rthz: f64,
    pub accel_initial_bias_sigma_mps2: f64,
    pub gps_rate_hz: f64,
    pub gps_latency_s: f64,
    pub gps_horizontal_sigma_m: f64,
    pub gps_vertical_sigma_m: f64,
    pub gps_velocity_sigma_mps: f64,
    pub baro_rate_hz: f64,
    pub baro_sigma_m: f64,
    pub mag_rate_hz: f64,
    pub mag_sigma_gauss: f64,
}

impl Default for Sensors {
    fn default() -> Self {
        Self {
            gyro_noise_density_radps_per_rthz: 3.0e-4,
            gyro_bias_random_walk_radps2_per_rthz: 2.0e-5,
            gyro_initial_bias_sigma_radps: 2.0e-3,
            accel_noise_density_mps2_per_rthz: 3.0e-3,
            accel_bias_random_walk_mps3_per_rthz: 3.0e-4,
            accel_initial_bias_sigma_mps2: 0.03,
            gps_rate_hz: 10.0,
            gps_latency_s: 0.05,
            gps_horizontal_sigma_m: 0.5,
            gps_vertical_sigma_m: 0.8,
            gps_velocity_sigma_mps: 0.1,
            baro_rate_hz: 50.0,
            baro_sigma_m: 0.1,
            mag_rate_hz: 50.0,
            mag_sigma_gauss: 0.005,
        }
    }
}

/// The range sensor (`[simulator.range_sensor]`): a 3-D lidar or depth camera fixed to the
/// body at its centre, rows of rays at equal elevations (`elevation_min_deg` to
/// `elevation_max_deg`, up positive), each row `azimuth_rays` rays over `azimuth_fov_deg`
/// (360: all round; less: centred on forward). Scanning only with the simulator's
/// `--range-sensor` (which `sitl --explore` passes). Defaults: 100 x 31 rays (3.6 deg by
/// 3 deg), +-45 deg, 5 m (seed 2's sensor range), 10 Hz, 1 cm noise (a small 3-D lidar; a
/// sparser pattern leaves a wall's top edge between rays until the vehicle is close).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RangeSensorParams {
    pub rate_hz: f64,
    pub max_range_m: f64,
    pub azimuth_fov_deg: f64,
    pub azimuth_rays: usize,
    pub elevation_min_deg: f64,
    pub elevation_max_deg: f64,
    pub elevation_rows: usize,
    /// Standard deviation of a hit's range, m.
    pub range_sigma_m: f64,
}

impl Default for RangeSensorParams {
    fn default() -> Self {
        Self {
            rate_hz: 10.0,
            max_range_m: 5.0,
            azimuth_fov_deg: 360.0,
            azimuth_rays: 100,
            elevation_min_deg: -45.0,
            elevation_max_deg: 45.0,
            elevation_rows: 31,
            range_sigma_m: 0.01,
        }
    }
}

impl RangeSensorParams {
    fn validate(&self) -> Result<(), (String, String)> {
        let f = |n: &str| format!("simulator.range_sensor.{n}");
        validate::positive(format_args!("simulator.range_sensor.rate_hz"), self.rate_hz)?;
        validate::non_negative(
            format_args!("simulator.range_sensor.range_sigma_m"),
            self.range_sigma_m,
        )?;
        if !(self.max_range_m.is_finite() && self.max_range_m > 0.0 && self.max_range_m <= 60.0) {
            return Err((
                f("max_range_m"),
                "must be in (0, 60] m (the wire carries mm in 16 bits)".into(),
            ));
        }
        if !(self.azimuth_fov_deg.is_finite()
            && self.azimuth_fov_deg > 0.0
            && self.azimuth_fov_deg <= 360.0)
        {
            return Err((f("azimuth_fov_deg"), "must be in (0, 360]".into()));
        }
        if !(1..=link::range::MAX_RAYS_PER_ROW).contains(&self.azimuth_rays) {
            return Err((
                f("azimuth_rays"),
                format!("must be 1..={}", link::range::MAX_RAYS_PER_ROW),
            ));
        }
        if !(1..=link::range::MAX_ROWS).contains(&self.elevation_rows) {
            return Err((
                f("elevation_rows"),
                format!("must be 1..={}", link::range::MAX_ROWS),
            ));
        }
        for (n, v) in [
            ("elevation_min_deg", self.elevation_min_deg),
            ("elevation_max_deg", self.elevation_max_deg),
        ] {
            if !(v.is_finite() && (-90.0..=90.0).contains(&v)) {
                return Err((f(n), "must be in [-90, 90]".into()));
            }
        }
        if self.elevation_min_deg > self.elevation_max_deg {
            return Err((
                f("elevation_min_deg"),
                "must be at most elevation_max_deg".into(),
            ));
        }
        Ok(())
    }
}

/// The stereo camera's simulation (`[simulator.camera]`; its geometry is the vehicle file's
/// shared `[camera]` table, [`link::vision::StereoCamera`]): frames at `rate_hz` on the frame
/// clock, each delivered `latency_s` after it was taken (with the first lockstep frame at or
/// after that time), at most `max_features` features per frame, each pixel coordinate with
/// independent Gaussian noise of `pixel_sigma_px`. Frames are taken when the vehicle carries
/// the camera (`enabled`) or the simulator is asked to (`--camera`); `--camera off` leaves a
/// carried camera off. Defaults: not carried, 20 Hz, 1 px, 150 features, 30 ms (a VIO front
/// end's tracker on a global-shutter stereo pair, as the EuRoC VI-sensor's).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CameraParams {
    /// The vehicle carries the camera: its frames are taken without `--camera` (seed 2's
    /// crazyflie flies with its stereo pair).
    pub enabled: bool,
    pub rate_hz: f64,
    /// Standard deviation of each of u_left, v_left, u_right, v_right, px.
    pub pixel_sigma_px: f64,
    /// Features per frame at most (1..=255: a frame is at most 13 messages of 20).
    pub max_features: usize,
    /// Capture to delivery, s (0..=0.2).
    pub latency_s: f64,
}

impl Default for CameraParams {
    fn default() -> Self {
        Self {
            enabled: false,
            rate_hz: 20.0,
            pixel_sigma_px: 1.0,
            max_features: 150,
            latency_s: 0.03,
        }
    }
}

impl CameraParams {
    fn validate(&self) -> Result<(), (String, String)> {
        let f = |n: &str| format!("simulator.camera.{n}");
        validate::positive(format_args!("simulator.camera.rate_hz"), self.rate_hz)?;
        validate::non_negative(
            format_args!("simulator.camera.pixel_sigma_px"),
            self.pixel_sigma_px,
        )?;
        // A frame is at most MAX_PARTS messages of FEATURES_PER_MESSAGE (260), and its
        // feature count is carried in a byte.
        if !(1..=255).contains(&self.max_features) {
            return Err((f("max_features"), "must be 1..=255".into()));
        }
        if !(self.latency_s.is_finite() && (0.0..=0.2).contains(&self.latency_s)) {
            return Err((f("latency_s"), "must be in [0, 0.2] s".into()));
        }
        Ok(())
    }
}

/// The `[simulator]` table of a vehicle file.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SimSection {
    pub drag: Drag,
    pub contact: Contact,
    pub sensors: Sensors,
    pub range_sensor: RangeSensorParams,
    pub camera: CameraParams,
    pub battery: crate::battery::BatteryParams,
}

impl SimSection {
    /// Checks every value; the error is `(field, message)`.
    pub fn validate(&self) -> Result<(), (String, String)> {
        let non_negative =
            |name: &str, v: f64| validate::non_negative(format_args!("simulator.{name}"), v);
        let positive = |name: &str, v: f64| validate::positive(format_args!("simulator.{name}"), v);
        for i in 0..3 {
            non_negative(
                &format!("drag.linear_n_per_mps[{i}]"),
                self.drag.linear_n_per_mps[i],
            )?;
            non_negative(
                &format!("drag.quadratic_n_per_mps2[{i}]"),
                self.drag.quadratic_n_per_mps2[i],
            )?;
            non_negative(
                &format!("drag.rotational_nm_per_radps[{i}]"),
                self.drag.rotational_nm_per_radps[i],
            )?;
        }
        positive(
            "contact.max_touchdown_speed_mps",
            self.contact.max_touchdown_speed_mps,
        )?;
        positive(
            "contact.max_touchdown_tilt_deg",
            self.contact.max_touchdown_tilt_deg,
        )?;
        positive(
            "contact.max_touchdown_horizontal_speed_mps",
            self.contact.max_touchdown_horizontal_speed_mps,
        )?;
        let s = &self.sensors;
        for (n, v) in [
            (
                "sensors.gyro_noise_density_radps_per_rthz",
                s.gyro_noise_density_radps_per_rthz,
            ),
            (
                "sensors.gyro_bias_random_walk_radps2_per_rthz",
                s.gyro_bias_random_walk_radps2_per_rthz,
            ),
            (
                "sensors.gyro_initial_bias_sigma_radps",
                s.gyro_initial_bias_sigma_radps,
            ),
            (
                "sensors.accel_noise_density_mps2_per_rthz",
                s.accel_noise_density_mps2_per_rthz,
            ),
            (
                "sensors.accel_bias_random_walk_mps3_per_rthz",
                s.accel_bias_random_walk_mps3_per_rthz,
            ),
            (
                "sensors.accel_initial_bias_sigma_mps2",
                s.accel_initial_bias_sigma_mps2,
            ),
            ("sensors.gps_latency_s", s.gps_latency_s),
            ("sensors.gps_horizontal_sigma_m", s.gps_horizontal_sigma_m),
            ("sensors.gps_vertical_sigma_m", s.gps_vertical_sigma_m),
            ("sensors.gps_velocity_sigma_mps", s.gps_velocity_sigma_mps),
            ("sensors.baro_sigma_m", s.baro_sigma_m),
            ("sensors.mag_sigma_gauss", s.mag_sigma_gauss),
        ] {
            non_negative(n, v)?;
        }
        for (n, v) in [
            ("sensors.gps_rate_hz", s.gps_rate_hz),
            ("sensors.baro_rate_hz", s.baro_rate_hz),
            ("sensors.mag_rate_hz", s.mag_rate_hz),
        ] {
            positive(n, v)?;
        }
        self.range_sensor.validate()?;
        self.camera.validate()?;
        self.battery.validate()?;
        if s.gps_latency_s > 1.0 {
            return Err((
                "simulator.sensors.gps_latency_s".into(),
                "must be at most 1 s".into(),
            ));
        }
        Ok(())
    }
}

/// Steady wind plus gusts (Dryden turbulence, MIL-F-8785C low altitude: [`crate::wind`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Wind {
    /// Horizontal wind speed, m/s.
    pub speed_mps: f64,
    /// Direction the wind blows FROM, degrees clockwise from north (meteorological).
    pub from_deg: f64,
    /// Horizontal turbulence intensity (sigma_u = sigma_v), m/s; the vertical one follows the
    /// standard's ratio at the vehicle's height.
    pub gust_sigma_mps: f64,
}

impl Default for Wind {
    fn default() -> Self {
        Self {
            speed_mps: 0.0,
            from_deg: 0.0,
            gust_sigma_mps: 0.0,
        }
    }
}

impl Wind {
    /// Parses `SPEED[:FROM_DEG[:GUST_SIGMA]]`, e.g. `5:270:1` = 5 m/s from the west with 1 m/s
    /// gusts.
    pub fn parse(s: &str) -> Result<Self, String> {
        let parts: Vec<&str> = s.split(':').collect();
        if parts.is_empty() || parts.len() > 3 {
            return Err(format!("expected SPEED[:FROM_DEG[:GUST_SIGMA]], got {s:?}"));
        }
        let num = |p: &str, what: &str| -> Result<f64, String> {
            p.trim()
                .parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| format!("{what} must be a number, got {p:?} in {s:?}"))
        };
        let mut w = Self {
            speed_mps: num(parts[0], "SPEED (m/s)")?,
            ..Self::default()
        };
        if let Some(p) = parts.get(1) {
            w.from_deg = num(p, "FROM_DEG")?;
        }
        if let Some(p) = parts.get(2) {
            w.gust_sigma_mps = num(p, "GUST_SIGMA (m/s)")?;
        }
        if !(0.0..=50.0).contains(&w.speed_mps) {
            return Err(format!("wind speed must be 0..50 m/s, got {}", w.speed_mps));
        }
        if !(0.0..=20.0).contains(&w.gust_sigma_mps) {
            return Err(format!(
                "gust sigma must be 0..20 m/s, got {}",
                w.gust_sigma_mps
            ));
        }
        Ok(w)
    }

    /// The steady wind velocity in NED (where the air moves TO), m/s.
    pub fn steady_ned_mps(&self) -> nalgebra::Vector3<f64> {
        let to = (self.from_deg + 180.0).to_radians();
        nalgebra::Vector3::new(to.cos(), to.sin(), 0.0) * self.speed_mps
    }
}

/// Everything a [`crate::sim::Simulation`] needs besides the airframe.
#[derive(Debug, Clone, PartialEq)]
pub struct SimConfig {
    pub section: SimSection,
    pub seed: u64,
    pub home: Geodetic,
    pub wind: Wind,
    /// Physics integration rate, Hz (RK4).
    pub physics_rate_hz: u32,
    /// Lockstep frame (and IMU) rate, Hz; must divide the physics rate.
    pub frame_rate_hz: u32,
    /// An obstacle world placed at home: the vehicle starts on the floor below its `start`,
    /// and a contact with a block or a wall is a collision ([`crate::world`]).
    pub world: Option<missions::world::World>,
    /// Scan with the range sensor ([`RangeSensorParams`]) and send the scans.
    pub range_sensor: bool,
    /// Take stereo feature frames ([`CameraParams`], the vehicle file's `[camera]`) and send
    /// them.
    pub camera: bool,
    /// GPS-denied: no fix is published (they are still drawn, so every other random stream,
    /// and the GPS stream itself, stays as without it; a `gps-on` fault does not bring them
    /// back).
    pub no_gps: bool,
    /// Stamp each HIL_GPS with the time it is sent instead of the time it was measured
    /// (`gps_latency_s` earlier), as jMAVSim does: the autopilot then needs EKF2_GPS_DELAY.
    pub gps_stamped_at_send: bool,
    /// The battery's charge at the start, 0..=1, over the vehicle file's `initial_charge`.
    pub battery_charge: Option<f64>,
}

impl Default for SimConfig {
    fn default() -> Self {
        Self {
            section: SimSection::default(),
            seed: 1,
            home: Geodetic::DEFAULT_HOME,
            wind: Wind::default(),
            physics_rate_hz: 1000,
            frame_rate_hz: 250,
            world: None,
            range_sensor: false,
            camera: false,
            no_gps: false,
            gps_stamped_at_send: false,
            battery_charge: None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wind_from_the_west_blows_east() {
        let w = Wind::parse("5:270").unwrap();
        let v = w.steady_ned_mps();
        assert!((v.y - 5.0).abs() < 1e-9 && v.x.abs() < 1e-9, "{v}");
        assert_eq!(Wind::parse("3:0:1.5").unwrap().gust_sigma_mps, 1.5);
        assert!(Wind::parse("fast").unwrap_err().contains("SPEED"));
        assert!(Wind::parse("-1").is_err());
    }

    #[test]
    fn bad_sections_name_the_field() {
        let mut s = SimSection::default();
        s.sensors.gps_rate_hz = 0.0;
        assert_eq!(s.validate().unwrap_err().0, "simulator.sensors.gps_rate_hz");
        let bad = |c: CameraParams| {
            SimSection {
                camera: c,
                ..SimSection::default()
            }
            .validate()
            .unwrap_err()
            .0
        };
        let c = CameraParams::default();
        assert_eq!(
            bad(CameraParams {
                rate_hz: 0.0,
                ..c.clone()
            }),
            "simulator.camera.rate_hz"
        );
        assert_eq!(
            bad(CameraParams {
                pixel_sigma_px: f64::NAN,
                ..c.clone()
            }),
            "simulator.camera.pixel_sigma_px"
        );
        for n in [0, 256] {
            assert_eq!(
                bad(CameraParams {
                    max_features: n,
                    ..c.clone()
                }),
                "simulator.camera.max_features"
            );
        }
        assert_eq!(
            bad(CameraParams {
                latency_s: 0.21,
                ..c.clone()
            }),
            "simulator.camera.latency_s"
        );
        assert!(SimSection {
            camera: CameraParams {
                max_features: 255,
                latency_s: 0.0,
                ..c
            },
            ..SimSection::default()
        }
        .validate()
        .is_ok());
    }
}
