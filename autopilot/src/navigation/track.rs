//! Track geometry: where the vehicle is relative to the straight leg it is flying (seed 1,
//! section III-B, eq. 15 and the cross-product sign rule).
//!
//! A [`Track`] is the leg from `from_ned_m` (the previous waypoint, or the start) to `to_ned_m`
//! (the next waypoint), NED, metres. [`Track::deviation`] returns, for a position P:
//!
//! * **`cross_track_m` = dZ**, the signed horizontal distance of P from the line through the two
//!   waypoints. Its magnitude is eq. 15,
//!   `|dZ| = |(y2 - y1) x0 - (x2 - x1) y0 + y1 x2 - y2 x1| / sqrt((y2 - y1)^2 + (x2 - x1)^2)`,
//!   with A = (x1, y1) = from, B = (x2, y2) = to, P = (x0, y0); its sign is the paper's
//!   cross-product rule: `f = (AP x AB) . k` with `k = (0, 0, 1)`,
//!   `f = (x0 - x1)(y2 - y1) - (x2 - x1)(y0 - y1)`, and **dZ > 0 when P is LEFT of the direction of
//!   travel A -> B**, 0 on the line, < 0 to the right. In fact `dZ = f / |AB|` exactly.
//!
//!   Why that is "left": the paper's frame is north-east-ground, i.e. NED, so `k` points
//!   **down**. On a map seen from above (north up, east right) the turn from x to y is clockwise,
//!   and `AP x AB` points along +k (down) exactly when AB is clockwise of AP, i.e. when P lies
//!   counter-clockwise of the direction of travel: on its left. Example: flying north
//!   (AB = (1, 0)), a point to the west (AP = (0, -1)) gives `f = 0 * 0 - 1 * (-1) = +1`: left,
//!   positive. (In a right-handed x-east, y-north plot the same formula flips sign; it is the NED
//!   handedness that makes the paper's rule "left positive".)
//!
//!   Note the flight-log record `log::records::CrossTrackRecord::cross_track_m` is positive to
//!   the RIGHT: it equals `-dZ`.
//! * `along_track_m`: progress along the leg from `from`, metres, the projection of `P - from` on
//!   the 3-D leg direction (negative before the start, beyond the length past the end);
//!   `progress` is that over the 3-D length (0 at `from`, 1 at `to`, unbounded).
//! * `offset_ned_m`: P minus the closest point of the (infinite) 3-D line: what cross-track
//!   guidance has to remove. Its horizontal part along the left normal is dZ; `vertical_m` is its
//!   down component (positive below the leg).
//!
//! Legs may climb or descend (3-D). dZ is always horizontal, as in the paper; a leg with no
//! horizontal extent (a pure climb) has dZ = 0 and only `offset_ned_m`. A zero-length leg is
//! degenerate: it has no direction, `progress` is 1 (it is already complete), `along_track_m`
//! 0, dZ 0 and `offset_ned_m = P - to`.

use nalgebra::{Vector2, Vector3};

/// Legs shorter than this (m) have no direction.
pub const MIN_LEG_M: f64 = 1e-6;

/// A straight leg between two points, NED, metres.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Track {
    pub from_ned_m: Vector3<f64>,
    pub to_ned_m: Vector3<f64>,
}

/// Where a point is relative to a [`Track`] (see the module doc for signs and units).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackDeviation {
    /// dZ: signed horizontal distance from the line, positive LEFT of travel, m.
    pub cross_track_m: f64,
    /// Distance along the leg from its start, m.
    pub along_track_m: f64,
    /// `along_track_m / length`: 0 at the start, 1 at the end (1 for a zero-length leg).
    pub progress: f64,
    /// Point minus its closest point on the infinite 3-D line, NED, m.
    pub offset_ned_m: Vector3<f64>,
    /// Down component of `offset_ned_m`: positive below the leg, m.
    pub vertical_m: f64,
    /// Straight-line distance to the leg's end point, m.
    pub distance_to_end_m: f64,
}

impl Track {
    pub fn new(from_ned_m: Vector3<f64>, to_ned_m: Vector3<f64>) -> Self {
        Self {
            from_ned_m,
            to_ned_m,
        }
    }

    /// 3-D length, m.
    pub fn length_m(&self) -> f64 {
        (self.to_ned_m - self.from_ned_m).norm()
    }

    /// Horizontal length, m.
    pub fn horizontal_length_m(&self) -> f64 {
        let d = self.to_ned_m - self.from_ned_m;
        d.x.hypot(d.y)
    }

    /// Unit direction of travel, or `None` for a zero-length leg.
    pub fn direction(&self) -> Option<Vector3<f64>> {
        let d = self.to_ned_m - self.from_ned_m;
        let n = d.norm();
        (n > MIN_LEG_M).then(|| d / n)
    }

    /// Horizontal unit vector pointing LEFT of travel (NED: `(u_east, -u_north)` for the
    /// horizontal direction `u`), or `None` when the leg has no horizontal extent.
    pub fn left_normal(&self) -> Option<Vector3<f64>> {
        let d = self.to_ned_m - self.from_ned_m;
        let h = d.x.hypot(d.y);
        (h > MIN_LEG_M).then(|| Vector3::new(d.y / h, -d.x / h, 0.0))
    }

    /// Course of the leg, radians from north towards east, or `None` without horizontal extent.
    pub fn course_rad(&self) -> Option<f64> {
        let d = self.to_ned_m - self.from_ned_m;
        (d.x.hypot(d.y) > MIN_LEG_M).then(|| d.y.atan2(d.x))
    }

    /// The point `along_m` metres from the start along the leg (beyond the ends on the line).
    pub fn point_at(&self, along_m: f64) -> Vector3<f64> {
        match self.direction() {
            Some(u) => self.from_ned_m + u * along_m,
            None => self.to_ned_m,
        }
    }

    /// Where `pos_ned_m` is relative to this leg.
    pub fn deviation(&self, pos_ned_m: &Vector3<f64>) -> TrackDeviation {
        let rel = pos_ned_m - self.from_ned_m;
        let distance_to_end_m = (pos_ned_m - self.to_ned_m).norm();
        let Some(u) = self.direction() else {
            let offset = pos_ned_m - self.to_ned_m;
            return TrackDeviation {
                cross_track_m: 0.0,
                along_track_m: 0.0,
                progress: 1.0,
                offset_ned_m: offset,
                vertical_m: offset.z,
                distance_to_end_m,
            };
        };
        let along = rel.dot(&u);
        let offset = rel - u * along;
        let cross_track_m = match self.left_normal() {
            Some(_) => {
                signed_cross_track_m(self.from_ned_m.xy(), self.to_ned_m.xy(), pos_ned_m.xy())
            }
            None => 0.0,
        };
        TrackDeviation {
            cross_track_m,
            along_track_m: along,
            progress: along / self.length_m(),
            offset_ned_m: offset,
            vertical_m: offset.z,
            distance_to_end_m,
        }
    }

    /// Distance from `pos_ned_m` to the closed segment (not the infinite line), m.
    pub fn distance_to_segment_m(&self, pos_ned_m: &Vector3<f64>) -> f64 {
        match self.direction() {
            Some(u) => {
                let along = (pos_ned_m - self.from_ned_m)
                    .dot(&u)
                    .clamp(0.0, self.length_m());
                (pos_ned_m - self.point_at(along)).norm()
            }
            None => (pos_ned_m - self.to_ned_m).norm(),
        }
    }
}

/// Eq. 15: the unsigned distance of P from the line through A and B (horizontal, m).
/// Zero when A and B coincide.
pub fn eq15_distance_m(a: Vector2<f64>, b: Vector2<f64>, p: Vector2<f64>) -> f64 {
    let (x1, y1, x2, y2, x0, y0) = (a.x, a.y, b.x, b.y, p.x, p.y);
    let den = ((y2 - y1).powi(2) + (x2 - x1).powi(2)).sqrt();
    if den <= MIN_LEG_M {
        return 0.0;
    }
    ((y2 - y1) * x0 - (x2 - x1) * y0 + y1 * x2 - y2 * x1).abs() / den
}

/// The paper's side test `f = (AP x AB) . k` in NED (x north, y east, k down): positive when P is
/// left of travel A -> B, zero on the line, negative to the right. Units m^2.
pub fn side_test(a: Vector2<f64>, b: Vector2<f64>, p: Vector2<f64>) -> f64 {
    (p.x - a.x) * (b.y - a.y) - (b.x - a.x) * (p.y - a.y)
}

/// dZ: eq. 15 with the sign of [`side_test`] (left of travel positive), m. Zero when A = B.
pub fn signed_cross_track_m(a: Vector2<f64>, b: Vector2<f64>, p: Vector2<f64>) -> f64 {
    let f = side_test(a, b, p);
    let d = eq15_distance_m(a, b, p);
    if f > 0.0 {
        d
    } else if f < 0.0 {
        -d
    } else {
        0.0
    }
}

/// Distance from `pos_ned_m` to the polyline `points` (closed segments), m; the distance to the
/// single point for one point, infinity for none.
pub fn distance_to_polyline_m(points: &[Vector3<f64>], pos_ned_m: &Vector3<f64>) -> f64 {
    match points {
        [] => f64::INFINITY,
        [p] => (pos_ned_m - p).norm(),
        // Squared distances, one root at the end: this runs every step over a planned path
        // of up to a few thousand points (a survey's min-jerk turns).
        _ => points
            .windows(2)
            .map(|w| squared_distance_to_segment(&w[0], &w[1], pos_ned_m))
            .fold(f64::INFINITY, f64::min)
            .sqrt(),
    }
}

/// Squared distance from `p` to the closed segment `a`-`b`, m^2.
fn squared_distance_to_segment(a: &Vector3<f64>, b: &Vector3<f64>, p: &Vector3<f64>) -> f64 {
    let ab = b - a;
    let ap = p - a;
    let l2 = ab.norm_squared();
    let t = if l2 > 0.0 {
        (ap.dot(&ab) / l2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (ap - ab * t).norm_squared()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn v3(n: f64, e: f64, d: f64) -> Vector3<f64> {
        Vector3::new(n, e, d)
    }

    #[test]
    fn west_of_a_northbound_leg_is_left_and_positive() {
        let t = Track::new(v3(0.0, 0.0, -10.0), v3(100.0, 0.0, -10.0));
        let left = t.deviation(&v3(30.0, -4.0, -10.0));
        let right = t.deviation(&v3(30.0, 2.5, -10.0));
        assert_eq!(left.cross_track_m, 4.0);
        assert_eq!(right.cross_track_m, -2.5);
        assert_eq!(left.along_track_m, 30.0);
        assert!((left.progress - 0.3).abs() < 1e-12);
        assert_eq!(t.left_normal().unwrap(), v3(0.0, -1.0, 0.0), "west");
    }

    #[test]
    fn north_of_an_eastbound_leg_is_left() {
        let t = Track::new(v3(0.0, 0.0, 0.0), v3(0.0, 50.0, 0.0));
        assert_eq!(t.deviation(&v3(3.0, 10.0, 0.0)).cross_track_m, 3.0);
        assert_eq!(t.deviation(&v3(-3.0, 10.0, 0.0)).cross_track_m, -3.0);
        assert!((t.course_rad().unwrap() - std::f64::consts::FRAC_PI_2).abs() < 1e-15);
    }

    #[test]
    fn on_the_track_dz_is_zero_and_offsets_vanish() {
        let t = Track::new(v3(1.0, 2.0, -5.0), v3(41.0, 32.0, -5.0));
        for s in [-0.5, 0.0, 0.25, 1.0, 1.7] {
            let p = t.from_ned_m + (t.to_ned_m - t.from_ned_m) * s;
            let d = t.deviation(&p);
            assert!(d.cross_track_m.abs() < 1e-12, "{d:?}");
            assert!(d.offset_ned_m.norm() < 1e-12);
            assert!((d.progress - s).abs() < 1e-12);
        }
    }

    #[test]
    fn eq15_magnitude_and_cross_product_sign_on_a_diagonal_leg() {
        // Seed 1's leg A (0, 0) -> B (4000, 2000): a point 100 m off the line on either side.
        let (a, b) = (Vector2::new(0.0, 0.0), Vector2::new(4000.0, 2000.0));
        let u = (b - a).normalize();
        let left = Vector2::new(u.y, -u.x);
        let mid = a + (b - a) * 0.5;
        let pl = mid + left * 100.0;
        let pr = mid - left * 100.0;
        assert!((eq15_distance_m(a, b, pl) - 100.0).abs() < 1e-9);
        assert!((eq15_distance_m(a, b, pr) - 100.0).abs() < 1e-9);
        assert!(side_test(a, b, pl) > 0.0 && side_test(a, b, pr) < 0.0);
        assert!((signed_cross_track_m(a, b, pl) - 100.0).abs() < 1e-9);
        assert!((signed_cross_track_m(a, b, pr) + 100.0).abs() < 1e-9);
        assert_eq!(signed_cross_track_m(a, b, mid), 0.0);
        // dZ = f / |AB| exactly.
        let f = side_test(a, b, pl);
        assert!((f / (b - a).norm() - signed_cross_track_m(a, b, pl)).abs() < 1e-9);
        // The 3-D track agrees with the planar formula.
        let t = Track::new(v3(0.0, 0.0, -50.0), v3(4000.0, 2000.0, -50.0));
        let d = t.deviation(&v3(pl.x, pl.y, -50.0));
        assert!((d.cross_track_m - 100.0).abs() < 1e-9);
        assert!((d.offset_ned_m.norm() - 100.0).abs() < 1e-9);
    }

    #[test]
    fn climbing_leg_keeps_dz_horizontal_and_reports_the_vertical_offset() {
        let t = Track::new(v3(0.0, 0.0, 0.0), v3(10.0, 0.0, -10.0));
        // 2 m left (west) of the leg and 1 m below it at its midpoint.
        let d = t.deviation(&v3(5.0, -2.0, -4.0));
        assert!((d.cross_track_m - 2.0).abs() < 1e-12);
        assert!(d.vertical_m > 0.0, "below the leg is positive down: {d:?}");
        assert!((d.offset_ned_m.dot(&t.direction().unwrap())).abs() < 1e-12);
        // A pure climb has no horizontal direction: dZ 0, the offset still says where we are.
        let up = Track::new(v3(0.0, 0.0, 0.0), v3(0.0, 0.0, -10.0));
        let d = up.deviation(&v3(1.0, 0.0, -3.0));
        assert_eq!(d.cross_track_m, 0.0);
        assert!((d.offset_ned_m - v3(1.0, 0.0, 0.0)).norm() < 1e-12);
        assert!((d.progress - 0.3).abs() < 1e-12);
        assert!(up.course_rad().is_none() && up.left_normal().is_none());
    }

    #[test]
    fn a_zero_length_leg_is_complete_and_has_no_direction() {
        let w = v3(5.0, 5.0, -2.0);
        let t = Track::new(w, w);
        assert!(t.direction().is_none());
        let d = t.deviation(&v3(8.0, 9.0, -2.0));
        assert_eq!(d.progress, 1.0);
        assert_eq!(d.cross_track_m, 0.0);
        assert_eq!(d.along_track_m, 0.0);
        assert_eq!(d.distance_to_end_m, 5.0);
        assert_eq!(d.offset_ned_m, v3(3.0, 4.0, 0.0));
        assert_eq!(t.point_at(3.0), w);
        assert_eq!(
            eq15_distance_m(Vector2::zeros(), Vector2::zeros(), Vector2::new(1.0, 1.0)),
            0.0
        );
        assert_eq!(
            signed_cross_track_m(Vector2::zeros(), Vector2::zeros(), Vector2::new(1.0, 1.0)),
            0.0
        );
    }

    #[test]
    fn distance_to_the_polyline_uses_closed_segments() {
        let square = [v3(0.0, 0.0, 0.0), v3(20.0, 0.0, 0.0), v3(20.0, 20.0, 0.0)];
        assert_eq!(distance_to_polyline_m(&square, &v3(10.0, -1.0, 0.0)), 1.0);
        // Beyond the corner: distance to the corner point, not to the infinite lines.
        assert!((distance_to_polyline_m(&square, &v3(23.0, -4.0, 0.0)) - 5.0).abs() < 1e-12);
        assert_eq!(
            distance_to_polyline_m(&square[..1], &v3(3.0, 4.0, 0.0)),
            5.0
        );
    }
}
