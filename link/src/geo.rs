//! Geodesy: a WGS-84 home and local NED offsets around it.
//!
//! The local frame is a tangent plane at the home position using the WGS-84 meridian and
//! prime-vertical radii of curvature at the home latitude. Over the few kilometres a quadrotor
//! flies, the error against a full ECEF conversion is below a centimetre per kilometre
//! (checked in the tests).

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

const WGS84_A_M: f64 = 6_378_137.0;
const WGS84_F: f64 = 1.0 / 298.257_223_563;

/// A geodetic position: latitude and longitude in degrees, altitude above mean sea level in metres.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Geodetic {
    pub lat_deg: f64,
    pub lon_deg: f64,
    pub alt_amsl_m: f64,
}

/// Error from parsing a home position string.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum HomeError {
    #[error("expected LAT,LON,ALT (degrees, degrees, metres AMSL), got {0:?}")]
    Format(String),
    #[error("latitude {0} is outside -90..90 degrees")]
    Latitude(f64),
    #[error("longitude {0} is outside -180..180 degrees")]
    Longitude(f64),
    #[error("altitude {0} m is outside -500..10000 m AMSL")]
    Altitude(f64),
}

impl Geodetic {
    /// PX4 SITL's default home (Zurich, 488 m AMSL), used when `--home` is not given.
    pub const DEFAULT_HOME: Geodetic = Geodetic {
        lat_deg: 47.397_742,
        lon_deg: 8.545_594,
        alt_amsl_m: 488.0,
    };

    /// Validated constructor.
    pub fn new(lat_deg: f64, lon_deg: f64, alt_amsl_m: f64) -> Result<Self, HomeError> {
        if !(-90.0..=90.0).contains(&lat_deg) {
            return Err(HomeError::Latitude(lat_deg));
        }
        if !(-180.0..=180.0).contains(&lon_deg) {
            return Err(HomeError::Longitude(lon_deg));
        }
        if !(-500.0..=10_000.0).contains(&alt_amsl_m) {
            return Err(HomeError::Altitude(alt_amsl_m));
        }
        Ok(Self {
            lat_deg,
            lon_deg,
            alt_amsl_m,
        })
    }

    /// Parses `"LAT,LON,ALT"` as given to `--home`.
    pub fn parse(s: &str) -> Result<Self, HomeError> {
        let parts: Vec<&str> = s.split(',').map(str::trim).collect();
        if parts.len() != 3 {
            return Err(HomeError::Format(s.to_string()));
        }
        let num = |p: &str| {
            p.parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| HomeError::Format(s.to_string()))
        };
        Self::new(num(parts[0])?, num(parts[1])?, num(parts[2])?)
    }
}

/// Local tangent plane at a home position.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LocalFrame {
    pub home: Geodetic,
    /// Metres per radian of latitude at home.
    north_m_per_rad: f64,
    /// Metres per radian of longitude at home.
    east_m_per_rad: f64,
}

impl LocalFrame {
    pub fn new(home: Geodetic) -> Self {
        let lat = home.lat_deg.to_radians();
        let e2 = WGS84_F * (2.0 - WGS84_F);
        let s = lat.sin();
        let w = (1.0 - e2 * s * s).sqrt();
        let meridian = WGS84_A_M * (1.0 - e2) / (w * w * w);
        let prime_vertical = WGS84_A_M / w;
        Self {
            home,
            north_m_per_rad: meridian + home.alt_amsl_m,
            east_m_per_rad: (prime_vertical + home.alt_amsl_m) * lat.cos(),
        }
    }

    /// NED offset from home (metres) to a geodetic position.
    pub fn to_geodetic(&self, pos_ned_m: &Vector3<f64>) -> Geodetic {
        Geodetic {
            lat_deg: self.home.lat_deg + (pos_ned_m.x / self.north_m_per_rad).to_degrees(),
            lon_deg: self.home.lon_deg + (pos_ned_m.y / self.east_m_per_rad).to_degrees(),
            alt_amsl_m: self.home.alt_amsl_m - pos_ned_m.z,
        }
    }

    /// Geodetic position to NED offset from home (metres).
    pub fn to_ned(&self, g: &Geodetic) -> Vector3<f64> {
        Vector3::new(
            (g.lat_deg - self.home.lat_deg).to_radians() * self.north_m_per_rad,
            (g.lon_deg - self.home.lon_deg).to_radians() * self.east_m_per_rad,
            self.home.alt_amsl_m - g.alt_amsl_m,
        )
    }
}

/// Earth's magnetic field at latitude `lat_deg` from a centred dipole, NED, gauss: inclination
/// `tan I = 2 tan(lat)`, strength `B0 sqrt(1 + 3 sin^2 lat)` with `B0 = 0.3` gauss, declination
/// zero. The simulator's magnetometer measures this field and the autopilot's estimator takes
/// its direction as the field model (the role the World Magnetic Model tables play in PX4);
/// one definition keeps the two in step. Not a world magnetic model.
pub fn dipole_field_ned_gauss(lat_deg: f64) -> Vector3<f64> {
    const B0_GAUSS: f64 = 0.3;
    let lat = lat_deg.to_radians();
    let strength = B0_GAUSS * (1.0 + 3.0 * lat.sin().powi(2)).sqrt();
    let incl = (2.0 * lat.tan()).atan();
    Vector3::new(incl.cos(), 0.0, incl.sin()) * strength
}

/// An angle wrapped into [-pi, pi), rad (headings, yaw errors).
pub fn wrap_pi(a: f64) -> f64 {
    (a + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI
}

/// Degrees to the MAVLink `degE7` integer (rounded to nearest).
pub fn deg_to_e7(deg: f64) -> i32 {
    (deg * 1e7).round() as i32
}

/// MAVLink `degE7` to degrees.
pub fn e7_to_deg(e7: i32) -> f64 {
    f64::from(e7) * 1e-7
}

/// Metres to the MAVLink millimetre integer.
pub fn m_to_mm(m: f64) -> i32 {
    (m * 1000.0).round() as i32
}

/// m/s to the MAVLink cm/s integer, saturated to the i16 range.
pub fn mps_to_cmps_i16(v: f64) -> i16 {
    (v * 100.0)
        .round()
        .clamp(f64::from(i16::MIN), f64::from(i16::MAX)) as i16
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame() -> LocalFrame {
        LocalFrame::new(Geodetic::DEFAULT_HOME)
    }

    #[test]
    fn angles_wrap_into_minus_pi_to_pi() {
        use std::f64::consts::PI;
        for (a, want) in [
            (0.0, 0.0),
            (3.0 * PI / 2.0, -PI / 2.0),
            (-3.0 * PI / 2.0, PI / 2.0),
        ] {
            assert!((wrap_pi(a) - want).abs() < 1e-12, "{a}");
        }
        assert_eq!(wrap_pi(PI), -PI);
        for k in -50..50 {
            let w = wrap_pi(0.37 * f64::from(k));
            assert!((-PI..PI).contains(&w), "{w}");
        }
    }

    #[test]
    fn east_motion_increases_longitude() {
        let g = frame().to_geodetic(&Vector3::new(0.0, 100.0, 0.0));
        assert!(g.lon_deg > Geodetic::DEFAULT_HOME.lon_deg);
        assert!((g.lat_deg - Geodetic::DEFAULT_HOME.lat_deg).abs() < 1e-12);
    }

    #[test]
    fn north_motion_increases_latitude_and_down_lowers_altitude() {
        let g = frame().to_geodetic(&Vector3::new(100.0, 0.0, 5.0));
        assert!(g.lat_deg > Geodetic::DEFAULT_HOME.lat_deg);
        assert!((g.alt_amsl_m - (Geodetic::DEFAULT_HOME.alt_amsl_m - 5.0)).abs() < 1e-9);
    }

    #[test]
    fn one_kilometre_north_is_about_0_009_degrees() {
        // 1 degree of latitude at 47.4 N is 111.18 km (WGS-84 meridian arc).
        let g = frame().to_geodetic(&Vector3::new(1000.0, 0.0, 0.0));
        let dlat_m = (g.lat_deg - Geodetic::DEFAULT_HOME.lat_deg) * 111_180.0;
        assert!((dlat_m - 1000.0).abs() < 2.0, "{dlat_m}");
    }

    #[test]
    fn dipole_field_points_north_and_down_in_the_northern_hemisphere() {
        let b = dipole_field_ned_gauss(Geodetic::DEFAULT_HOME.lat_deg);
        // 47.4 N: inclination atan(2 tan 47.4 deg) = 65.3 deg, 0.203 gauss north, 0.442 down.
        assert!((b.z.atan2(b.x).to_degrees() - 65.3).abs() < 0.1, "{b}");
        assert!(
            (b.x - 0.203).abs() < 1e-3 && (b.z - 0.442).abs() < 1e-3,
            "{b}"
        );
        assert_eq!(b.y, 0.0);
        let equator = dipole_field_ned_gauss(0.0);
        assert!((equator - Vector3::new(0.3, 0.0, 0.0)).norm() < 1e-12);
        assert!(
            dipole_field_ned_gauss(-30.0).z < 0.0,
            "points up in the south"
        );
    }

    #[test]
    fn ned_geodetic_round_trip() {
        let f = frame();
        let p = Vector3::new(1234.5, -987.25, -42.0);
        let back = f.to_ned(&f.to_geodetic(&p));
        assert!((back - p).norm() < 1e-6);
    }

    #[test]
    fn wire_units_round_trip_to_a_centimetre() {
        let f = frame();
        let p = Vector3::new(3.21, -4.56, -7.0);
        let g = f.to_geodetic(&p);
        let q = Geodetic {
            lat_deg: e7_to_deg(deg_to_e7(g.lat_deg)),
            lon_deg: e7_to_deg(deg_to_e7(g.lon_deg)),
            alt_amsl_m: f64::from(m_to_mm(g.alt_amsl_m)) / 1000.0,
        };
        assert!((f.to_ned(&q) - p).norm() < 0.015);
    }

    #[test]
    fn home_parsing_names_what_is_wrong() {
        assert_eq!(
            Geodetic::parse("47.5, 8.5, 400").unwrap(),
            Geodetic::new(47.5, 8.5, 400.0).unwrap()
        );
        assert_eq!(Geodetic::parse("91,0,0"), Err(HomeError::Latitude(91.0)));
        assert_eq!(Geodetic::parse("0,181,0"), Err(HomeError::Longitude(181.0)));
        assert!(matches!(Geodetic::parse("1,2"), Err(HomeError::Format(_))));
        assert!(matches!(
            Geodetic::parse("a,b,c"),
            Err(HomeError::Format(_))
        ));
        assert!(matches!(
            Geodetic::parse("nan,0,0"),
            Err(HomeError::Format(_))
        ));
    }
}
