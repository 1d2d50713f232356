//! The range sensor: a 3-D lidar (or depth camera) fixed to the body, casting a fixed pattern
//! of rays (rows of equal elevation, rays evenly spaced in azimuth) from the vehicle's centre
//! against the world's blocks, its bounds (walls, ceiling, floor) and, without a world, the
//! ground. A hit's range gets seeded Gaussian noise; a ray that hits nothing within the maximum
//! range reads "no return". Scans are taken at the sensor's rate on the frame clock, from the
//! true pose of that frame.
//!
//! Pure: the pose and the world in, a [`RangeScan`] out; its own random stream.

use link::range::{ray_direction_frd, RangeScan, ScanRow};
use link::rng::Rng;
use missions::world::{Aabb, World};
use nalgebra::{UnitQuaternion, Vector3};

use crate::params::RangeSensorParams;

/// The ray caster with its clock and noise.
#[derive(Debug, Clone)]
pub struct RangeSensor {
    p: RangeSensorParams,
    rng: Rng,
    period_us: u64,
    next_us: u64,
    /// Per row: elevation; per ray: its azimuth (the pattern, computed once).
    elevations_rad: Vec<f64>,
    azimuths_rad: Vec<f64>,
    /// Scans taken.
    pub scans: u64,
}

/// Entry distance of the ray `o + t d` (t >= 0) into `b`, if it enters within `t_max`
/// (slab test; a ray starting inside reads 0).
pub(crate) fn ray_box(o: &Vector3<f64>, inv_d: &Vector3<f64>, b: &Aabb, t_max: f64) -> Option<f64> {
    let mut t0 = 0.0f64;
    let mut t1 = t_max;
    for a in 0..3 {
        let ta = (b.min_ned_m[a] - o[a]) * inv_d[a];
        let tb = (b.max_ned_m[a] - o[a]) * inv_d[a];
        let (lo, hi) = if ta <= tb { (ta, tb) } else { (tb, ta) };
        // NaN (a zero component with the origin on a face) keeps the other bound.
        t0 = if lo > t0 { lo } else { t0 };
        t1 = if hi < t1 { hi } else { t1 };
        if t0 > t1 {
            return None;
        }
    }
    Some(t0)
}

/// Exit distance of the ray from inside `b` (the nearest wall, ceiling or floor ahead).
fn ray_exit(o: &Vector3<f64>, d: &Vector3<f64>, b: &Aabb) -> f64 {
    let mut t = f64::INFINITY;
    for a in 0..3 {
        if d[a] > 1e-12 {
            t = t.min((b.max_ned_m[a] - o[a]) / d[a]);
        } else if d[a] < -1e-12 {
            t = t.min((b.min_ned_m[a] - o[a]) / d[a]);
        }
    }
    t.max(0.0)
}

impl RangeSensor {
    pub fn new(p: RangeSensorParams, rng: Rng) -> Self {
        let rows = p.elevation_rows.max(1);
        let elevations_rad = (0..rows)
            .map(|k| {
                let f = if rows == 1 {
                    0.5
                } else {
                    k as f64 / (rows - 1) as f64
                };
                (p.elevation_min_deg + f * (p.elevation_max_deg - p.elevation_min_deg)).to_radians()
            })
            .collect();
        let n = p.azimuth_rays.max(1);
        let fov = p.azimuth_fov_deg.to_radians();
        // A full circle spaces its rays around it; a sector spans its field of view.
        let full = p.azimuth_fov_deg >= 359.999;
        let step = if full || n == 1 {
            fov / n as f64
        } else {
            fov / (n - 1) as f64
        };
        let start = if n == 1 { 0.0 } else { -0.5 * fov };
        let azimuths_rad = (0..n).map(|i| start + i as f64 * step).collect();
        Self {
            period_us: (1e6 / p.rate_hz).round().max(1.0) as u64,
            next_us: 0,
            p,
            rng,
            elevations_rad,
            azimuths_rad,
            scans: 0,
        }
    }

    pub fn params(&self) -> &RangeSensorParams {
        &self.p
    }

    /// A scan when one is due at `time_us`, from the pose given (NED from home; body to NED).
    pub fn sample(
        &mut self,
        time_us: u64,
        pos_ned_m: &Vector3<f64>,
        attitude: &UnitQuaternion<f64>,
        world: Option<&World>,
    ) -> Option<RangeScan> {
        if time_us < self.next_us {
            return None;
        }
        self.next_us = time_us + self.period_us;
        self.scans += 1;
        Some(self.cast(time_us, pos_ned_m, attitude, world))
    }

    /// Casts the whole pattern now.
    pub fn cast(
        &mut self,
        time_us: u64,
        pos_ned_m: &Vector3<f64>,
        attitude: &UnitQuaternion<f64>,
        world: Option<&World>,
    ) -> RangeScan {
        let max = self.p.max_range_m;
        // Only the blocks the sphere of the maximum range reaches.
        let near: Vec<&Aabb> = world
            .map(|w| {
                w.blocks
                    .iter()
                    .map(|b| &b.aabb)
                    .filter(|b| (b.closest_point(pos_ned_m) - pos_ned_m).norm() <= max)
                    .collect()
            })
            .unwrap_or_default();
        let step = if self.azimuths_rad.len() > 1 {
            self.azimuths_rad[1] - self.azimuths_rad[0]
        } else {
            0.0
        };
        let mut rows = Vec::with_capacity(self.elevations_rad.len());
        for &el in &self.elevations_rad {
            let mut ranges_m = Vec::with_capacity(self.azimuths_rad.len());
            for &az in &self.azimuths_rad {
                let d = attitude * ray_direction_frd(el, az);
                let inv = Vector3::new(1.0 / d.x, 1.0 / d.y, 1.0 / d.z);
                let mut t = match world {
                    Some(w) => ray_exit(pos_ned_m, &d, &w.bounds),
                    // The ground (NED z = 0) only.
                    None if d.z > 1e-12 => (-pos_ned_m.z / d.z).max(0.0),
                    None => f64::INFINITY,
                };
                for b in &near {
                    if let Some(tb) = ray_box(pos_ned_m, &inv, b, t.min(max)) {
                        t = t.min(tb);
                    }
                }
                ranges_m.push(if t <= max {
                    let noisy = t + self.p.range_sigma_m * self.rng.normal();
                    Some(noisy.clamp(0.0, max))
                } else {
                    None
                });
            }
            rows.push(ScanRow {
                elevation_rad: el,
                azimuth_start_rad: self.azimuths_rad.first().copied().unwrap_or(0.0),
                azimuth_step_rad: step,
                ranges_m,
            });
        }
        RangeScan {
            time_us,
            max_range_m: max,
            rows,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use missions::world::Block;

    fn room() -> World {
        // 10 x 10 x 4 m room (NED: north 0..10, east 0..10, down -4..0); a 1 m cube 3 m north
        // of (5, 5, -1).
        let mut w = World::parse(
            r#"{"bounds": {"extents": [0, 10, 0, 10, 0, 4]}, "blocks": []}"#,
            "room.json",
        )
        .unwrap();
        w.blocks.push(Block {
            aabb: Aabb {
                min_ned_m: Vector3::new(8.0, 4.5, -1.5),
                max_ned_m: Vector3::new(9.0, 5.5, -0.5),
            },
            color_rgb: None,
        });
        w
    }

    fn exact() -> RangeSensorParams {
        RangeSensorParams {
            range_sigma_m: 0.0,
            ..RangeSensorParams::default()
        }
    }

    #[test]
    fn rays_hit_the_block_the_walls_and_the_floor_at_their_distances() {
        let w = room();
        let mut s = RangeSensor::new(exact(), Rng::new(1));
        let p = Vector3::new(5.0, 5.0, -1.0);
        let q = UnitQuaternion::identity();
        let scan = s.cast(0, &p, &q, Some(&w));
        assert_eq!(scan.rows.len(), 31);
        assert_eq!(scan.ray_count(), 31 * 100);
        // The level row (elevation 0, the middle one): forward (azimuth 0) is north: the
        // block's face at 3 m; backward (azimuth 180) the south wall at 5 m (the limit).
        let level = &scan.rows[15];
        assert!(level.elevation_rad.abs() < 1e-12);
        let i0 = level
            .ranges_m
            .iter()
            .enumerate()
            .min_by(|a, b| {
                let da = (level.azimuth_start_rad + a.0 as f64 * level.azimuth_step_rad).abs();
                let db = (level.azimuth_start_rad + b.0 as f64 * level.azimuth_step_rad).abs();
                da.total_cmp(&db)
            })
            .unwrap()
            .0;
        assert!((level.ranges_m[i0].unwrap() - 3.0).abs() < 1e-9);
        assert!(
            (level.ranges_m[0].unwrap() - 5.0).abs() < 1e-9,
            "{:?}",
            level.ranges_m[0]
        );
        // The lowest row (45 deg down) meets the floor 1 m below at sqrt(2) m.
        for r in &scan.rows[0].ranges_m {
            assert!((r.unwrap() - 2f64.sqrt()).abs() < 1e-9);
        }
        // Yawed 90 deg right, forward is east: the east wall at 5 m, no block.
        let yawed = UnitQuaternion::from_euler_angles(0.0, 0.0, std::f64::consts::FRAC_PI_2);
        let scan = s.cast(0, &p, &yawed, Some(&w));
        assert!((scan.rows[15].ranges_m[i0].unwrap() - 5.0).abs() < 1e-9);
    }

    #[test]
    fn beyond_the_maximum_range_is_no_return_and_noise_is_seeded() {
        let mut w = room();
        w.bounds.max_ned_m.x = 40.0;
        let p = Vector3::new(5.0, 5.0, -2.0);
        let q = UnitQuaternion::from_euler_angles(0.0, 0.0, std::f64::consts::PI);
        let mut s = RangeSensor::new(RangeSensorParams::default(), Rng::new(3));
        let a = s.cast(0, &Vector3::new(20.0, 5.0, -2.0), &q, Some(&w));
        // Backwards (north) from x = 20: 20 m of room, nothing within 5 m.
        let level = &a.rows[15];
        assert!(level.ranges_m.iter().any(Option::is_none));
        let b1 =
            RangeSensor::new(RangeSensorParams::default(), Rng::new(3)).cast(0, &p, &q, Some(&w));
        let b2 =
            RangeSensor::new(RangeSensorParams::default(), Rng::new(3)).cast(0, &p, &q, Some(&w));
        assert_eq!(b1, b2);
        let c =
            RangeSensor::new(RangeSensorParams::default(), Rng::new(4)).cast(0, &p, &q, Some(&w));
        assert_ne!(b1, c);
    }

    #[test]
    fn scans_come_at_the_rate() {
        let mut s = RangeSensor::new(exact(), Rng::new(1));
        let p = Vector3::new(0.0, 0.0, -1.0);
        let q = UnitQuaternion::identity();
        let taken = (0..250u64)
            .filter(|k| s.sample(k * 4000, &p, &q, None).is_some())
            .count();
        assert_eq!(taken, 10);
    }
}
