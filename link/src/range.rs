//! A 3-D range sensor's scan (a lidar or a depth camera) in SI units, and its wire form: one
//! [`crate::sitl::RANGE_SCAN_DATA`] per row of rays.
//!
//! Rays are fixed in the body frame (FRD, from the vehicle's centre): row `r` at elevation
//! `elevation_rad` (up positive), ray `i` of it at azimuth `azimuth_start_rad + i *
//! azimuth_step_rad` (from forward towards right). A range is `None` when the ray hit nothing
//! within `max_range_m`: free space to the maximum range, which is what a map needs as much as
//! the hits.

use nalgebra::Vector3;

use crate::sitl::RANGE_SCAN_DATA;

/// Rays per row a message holds.
pub const MAX_RAYS_PER_ROW: usize = 100;
/// Rows per scan.
pub const MAX_ROWS: usize = 64;

/// One row of rays at one elevation.
#[derive(Debug, Clone, PartialEq)]
pub struct ScanRow {
    pub elevation_rad: f64,
    pub azimuth_start_rad: f64,
    pub azimuth_step_rad: f64,
    /// Per ray, m (`None`: no return within the maximum range).
    pub ranges_m: Vec<Option<f64>>,
}

impl ScanRow {
    /// Unit direction of ray `i` in the body frame (FRD).
    pub fn direction_frd(&self, i: usize) -> Vector3<f64> {
        ray_direction_frd(
            self.elevation_rad,
            self.azimuth_start_rad + i as f64 * self.azimuth_step_rad,
        )
    }
}

/// Unit vector at `elevation` (up positive) and `azimuth` (forward towards right), FRD.
pub fn ray_direction_frd(elevation_rad: f64, azimuth_rad: f64) -> Vector3<f64> {
    let (se, ce) = elevation_rad.sin_cos();
    let (sa, ca) = azimuth_rad.sin_cos();
    Vector3::new(ce * ca, ce * sa, -se)
}

/// A whole scan.
#[derive(Debug, Clone, PartialEq)]
pub struct RangeScan {
    /// Simulation time of the scan, us.
    pub time_us: u64,
    pub max_range_m: f64,
    pub rows: Vec<ScanRow>,
}

impl RangeScan {
    /// Rays in the scan.
    pub fn ray_count(&self) -> usize {
        self.rows.iter().map(|r| r.ranges_m.len()).sum()
    }

    /// The rows as messages (ranges in mm, saturating below UINT16_MAX; rows and rays past the
    /// message limits are dropped).
    pub fn to_mavlink(&self) -> Vec<RANGE_SCAN_DATA> {
        let rows = self.rows.len().min(MAX_ROWS);
        self.rows
            .iter()
            .take(rows)
            .enumerate()
            .map(|(k, row)| {
                let mut m = RANGE_SCAN_DATA {
                    time_usec: self.time_us,
                    elevation: row.elevation_rad as f32,
                    azimuth_start: row.azimuth_start_rad as f32,
                    azimuth_increment: row.azimuth_step_rad as f32,
                    max_range: self.max_range_m as f32,
                    row: k as u8,
                    rows: rows as u8,
                    count: row.ranges_m.len().min(MAX_RAYS_PER_ROW) as u8,
                    ..Default::default()
                };
                for (slot, r) in m.ranges.iter_mut().zip(&row.ranges_m) {
                    *slot = match r {
                        Some(r) => (r * 1000.0).round().clamp(0.0, f64::from(u16::MAX - 1)) as u16,
                        None => u16::MAX,
                    };
                }
                m
            })
            .collect()
    }
}

/// Collects a scan's rows as they arrive (any order, any grouping into datagrams) and hands
/// the scan over once every row of one time is in. A row of a newer scan drops an incomplete
/// older one (counted); a malformed row (no rows, an index past them, more rays than a message
/// holds, a non-finite angle or range limit) is counted and ignored.
#[derive(Debug, Default, Clone)]
pub struct ScanAssembler {
    pending: Option<(u64, f64, Vec<Option<ScanRow>>)>,
    /// Incomplete scans dropped.
    pub dropped_scans: u64,
    /// Rows refused as malformed.
    pub bad_rows: u64,
}

impl ScanAssembler {
    /// Adds a row; a complete scan comes back.
    pub fn push(&mut self, m: &RANGE_SCAN_DATA) -> Option<RangeScan> {
        let angles_ok = [m.elevation, m.azimuth_start, m.azimuth_increment]
            .iter()
            .all(|a| a.is_finite() && a.abs() <= 2.0 * std::f32::consts::TAU);
        if m.rows == 0
            || m.row >= m.rows
            || usize::from(m.count) > MAX_RAYS_PER_ROW
            || !angles_ok
            || !(m.max_range.is_finite() && m.max_range > 0.0)
        {
            self.bad_rows += 1;
            return None;
        }
        let same = self
            .pending
            .as_ref()
            .is_some_and(|(t, _, rows)| *t == m.time_usec && rows.len() == usize::from(m.rows));
        if !same {
            if self.pending.is_some() {
                self.dropped_scans += 1;
            }
            self.pending = Some((
                m.time_usec,
                f64::from(m.max_range),
                vec![None; usize::from(m.rows)],
            ));
        }
        let (_, max_range, rows) = self.pending.as_mut().expect("just set");
        let max = *max_range;
        rows[usize::from(m.row)] = Some(ScanRow {
            elevation_rad: f64::from(m.elevation),
            azimuth_start_rad: f64::from(m.azimuth_start),
            azimuth_step_rad: f64::from(m.azimuth_increment),
            ranges_m: m.ranges[..usize::from(m.count)]
                .iter()
                .map(|&r| (r != u16::MAX).then(|| (f64::from(r) * 1e-3).min(max)))
                .collect(),
        });
        if rows.iter().all(Option::is_some) {
            let (time_us, max_range_m, rows) = self.pending.take().expect("pending");
            return Some(RangeScan {
                time_us,
                max_range_m,
                rows: rows.into_iter().map(|r| r.expect("complete")).collect(),
            });
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scan() -> RangeScan {
        RangeScan {
            time_us: 42_000,
            max_range_m: 5.0,
            rows: (0..3)
                .map(|k| ScanRow {
                    elevation_rad: -0.5 + 0.5 * k as f64,
                    azimuth_start_rad: -std::f64::consts::PI,
                    azimuth_step_rad: 0.1,
                    ranges_m: (0..63)
                        .map(|i| (i % 5 != 0).then_some(0.5 + 0.07 * i as f64))
                        .collect(),
                })
                .collect(),
        }
    }

    #[test]
    fn a_scan_survives_the_wire_in_any_row_order_to_the_millimetre() {
        let s = scan();
        let mut rows = s.to_mavlink();
        rows.reverse();
        let mut a = ScanAssembler::default();
        let got: Vec<_> = rows.iter().filter_map(|r| a.push(r)).collect();
        assert_eq!(got.len(), 1);
        let g = &got[0];
        assert_eq!(g.time_us, s.time_us);
        assert_eq!(g.ray_count(), s.ray_count());
        for (gr, sr) in g.rows.iter().zip(&s.rows) {
            assert!((gr.elevation_rad - sr.elevation_rad).abs() < 1e-6);
            for (x, y) in gr.ranges_m.iter().zip(&sr.ranges_m) {
                match (x, y) {
                    (Some(x), Some(y)) => assert!((x - y).abs() <= 5e-4, "{x} {y}"),
                    (None, None) => {}
                    other => panic!("{other:?}"),
                }
            }
        }
    }

    #[test]
    fn a_newer_scan_drops_an_incomplete_one_and_bad_rows_are_counted() {
        let s = scan();
        let rows = s.to_mavlink();
        let mut a = ScanAssembler::default();
        assert!(a.push(&rows[0]).is_none());
        let mut newer = rows.clone();
        for r in &mut newer {
            r.time_usec += 100_000;
        }
        let mut bad = rows[1].clone();
        bad.row = 7;
        assert!(a.push(&bad).is_none());
        bad = rows[1].clone();
        bad.elevation = f32::NAN;
        assert!(a.push(&bad).is_none());
        let got: Vec<_> = newer.iter().filter_map(|r| a.push(r)).collect();
        assert_eq!(got.len(), 1);
        assert_eq!(got[0].time_us, 142_000);
        assert_eq!(a.dropped_scans, 1);
        assert_eq!(a.bad_rows, 2);
    }

    #[test]
    fn ray_directions_follow_frd() {
        let fwd = ray_direction_frd(0.0, 0.0);
        assert!((fwd - Vector3::x()).norm() < 1e-12);
        let right = ray_direction_frd(0.0, std::f64::consts::FRAC_PI_2);
        assert!((right - Vector3::y()).norm() < 1e-12);
        let up = ray_direction_frd(std::f64::consts::FRAC_PI_2, 0.0);
        assert!((up + Vector3::z()).norm() < 1e-12);
    }
}
