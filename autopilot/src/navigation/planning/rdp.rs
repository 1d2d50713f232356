//! Ramer-Douglas-Peucker sparsification (seed 2 section III: "prunes interior waypoints whose
//! perpendicular distance to the line between the first and last point in a subset is below
//! epsilon"; epsilon 0.1 m, 0.05 m for its minimum-jerk flights).
//!
//! * **Inputs.** A polyline (NED, m), epsilon (m, >= 0) and, for the collision-aware variant, a
//!   test of whether a straight segment is free (the inflated grid's
//!   [`super::grid::OccupancyGrid::segment_is_free`]).
//! * **Output.** The indices of the kept points, increasing, first and last always kept.
//! * **Guarantee.** Every original point lies within epsilon of the kept polyline: distances are
//!   measured to the closed segment (not the infinite line, which would let a point beyond a
//!   segment's end be dropped while far from it). The collision-aware variant also splits
//!   every segment that is not free at its farthest point, so a kept segment either is free or
//!   joins two neighbours of the original polyline.
//!
//! [`shortcut_visible`] then joins kept points that see each other (string pulling): a
//! 26-connected grid has many equally short paths between two voxels, most of them staircases
//! that wander up to several voxels off the straight line, and RDP with a small epsilon keeps
//! their steps. It is not part of seed 2's pipeline; [`super::PlanParams::line_of_sight`]
//! switches it.

use nalgebra::Vector3;

use crate::navigation::track::Track;

/// Plain RDP: kept indices (see the module doc).
pub fn rdp(points: &[Vector3<f64>], epsilon_m: f64) -> Vec<usize> {
    rdp_collision_free(points, epsilon_m, |_, _| true)
}

/// RDP that also splits segments `segment_is_free` refuses (see the module doc).
pub fn rdp_collision_free(
    points: &[Vector3<f64>],
    epsilon_m: f64,
    segment_is_free: impl Fn(&Vector3<f64>, &Vector3<f64>) -> bool,
) -> Vec<usize> {
    let n = points.len();
    if n <= 2 {
        return (0..n).collect();
    }
    let mut keep = vec![false; n];
    keep[0] = true;
    keep[n - 1] = true;
    // An explicit stack: dense paths at fine resolutions are long.
    let mut stack = vec![(0usize, n - 1)];
    while let Some((first, last)) = stack.pop() {
        if last <= first + 1 {
            continue;
        }
        let seg = Track::new(points[first], points[last]);
        let (far, far_d) = (first + 1..last)
            .map(|i| (i, seg.distance_to_segment_m(&points[i])))
            .fold(
                (first + 1, -1.0),
                |best, c| if c.1 > best.1 { c } else { best },
            );
        let split = far_d > epsilon_m || !segment_is_free(&points[first], &points[last]);
        if split {
            keep[far] = true;
            stack.push((first, far));
            stack.push((far, last));
        }
    }
    (0..n).filter(|&i| keep[i]).collect()
}

/// Greedy line of sight over the kept points: from each kept point, the farthest later kept
/// point whose straight segment `segment_is_free` accepts (the next one always is: a kept
/// segment is free or joins neighbours of the original polyline). Returns a subset of `kept`.
pub fn shortcut_visible(
    points: &[Vector3<f64>],
    kept: &[usize],
    segment_is_free: impl Fn(&Vector3<f64>, &Vector3<f64>) -> bool,
) -> Vec<usize> {
    let Some(&first) = kept.first() else {
        return Vec::new();
    };
    let mut out = vec![first];
    let mut a = 0;
    while a + 1 < kept.len() {
        let from = &points[kept[a]];
        let b = (a + 2..kept.len())
            .rev()
            .find(|&b| segment_is_free(from, &points[kept[b]]))
            .unwrap_or(a + 1);
        out.push(kept[b]);
        a = b;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::navigation::track::distance_to_polyline_m;
    use proptest::prelude::*;

    fn v(n: f64, e: f64, d: f64) -> Vector3<f64> {
        Vector3::new(n, e, d)
    }

    #[test]
    fn a_straight_line_keeps_its_ends_and_a_corner_keeps_the_corner() {
        let line: Vec<_> = (0..10).map(|i| v(f64::from(i), 0.0, 0.0)).collect();
        assert_eq!(rdp(&line, 0.01), [0, 9]);
        let mut l: Vec<_> = (0..5).map(|i| v(f64::from(i), 0.0, 0.0)).collect();
        l.extend((1..5).map(|i| v(4.0, f64::from(i), 0.0)));
        assert_eq!(rdp(&l, 0.1), [0, 4, 8]);
        assert_eq!(rdp(&l[..1], 0.1), [0]);
        assert!(rdp(&[], 0.1).is_empty());
    }

    #[test]
    fn a_point_beyond_a_segment_end_is_measured_to_the_end() {
        // Back and forth on a line: the infinite line has every point on it, the segment not.
        let pts = [v(0.0, 0.0, 0.0), v(3.0, 0.0, 0.0), v(1.0, 0.0, 0.0)];
        assert_eq!(rdp(&pts, 0.1), [0, 1, 2]);
    }

    #[test]
    fn a_segment_through_an_obstacle_is_split_even_within_epsilon() {
        // A shallow bump of 0.05 m around a "wall" at n = 2: plain RDP removes it, the
        // collision-aware variant keeps the apex.
        let pts = [v(0.0, 0.0, 0.0), v(2.0, 0.05, 0.0), v(4.0, 0.0, 0.0)];
        assert_eq!(rdp(&pts, 0.1), [0, 2]);
        let free = |a: &Vector3<f64>, b: &Vector3<f64>| {
            // The wall: the point (2, 0.02) is an obstacle.
            Track::new(*a, *b).distance_to_segment_m(&v(2.0, 0.02, 0.0)) > 0.02
        };
        assert_eq!(rdp_collision_free(&pts, 0.1, free), [0, 1, 2]);
    }

    #[test]
    fn a_staircase_with_a_clear_view_becomes_one_segment_and_an_obstacle_keeps_its_corner() {
        // Steps of 1 m by 0.3 m: RDP at 0.1 m keeps every step.
        let stairs: Vec<_> = (0..8)
            .map(|i| v(f64::from(i / 2 + i % 2), 0.3 * f64::from(i / 2), 0.0))
            .collect();
        let kept = rdp(&stairs, 0.1);
        assert!(kept.len() > 4, "{kept:?}");
        assert_eq!(shortcut_visible(&stairs, &kept, |_, _| true), [0, 7]);
        // With the straight line from the first to the last point blocked, a corner stays.
        let blocked = |a: &Vector3<f64>, b: &Vector3<f64>| {
            Track::new(*a, *b).distance_to_segment_m(&v(2.0, 0.45, 0.0)) > 0.2
        };
        let s = shortcut_visible(&stairs, &kept, blocked);
        assert!(
            s.len() >= 3 && s[0] == 0 && *s.last().unwrap() == 7,
            "{s:?}"
        );
        for w in s.windows(2) {
            assert!(w[1] == w[0] + 1 || blocked(&stairs[w[0]], &stairs[w[1]]));
        }
    }

    fn polyline() -> impl Strategy<Value = Vec<Vector3<f64>>> {
        proptest::collection::vec((-5.0..5.0f64, -5.0..5.0f64, -2.0..2.0f64), 0..60)
            .prop_map(|p| p.into_iter().map(|(a, b, c)| v(a, b, c)).collect())
    }

    proptest! {
        #[test]
        fn every_original_point_stays_within_epsilon(pts in polyline(), eps in 0.0..2.0f64) {
            let kept = rdp(&pts, eps);
            prop_assert!(kept.windows(2).all(|w| w[0] < w[1]));
            if !pts.is_empty() {
                prop_assert_eq!(kept[0], 0);
                prop_assert_eq!(*kept.last().unwrap(), pts.len() - 1);
            }
            let simplified: Vec<_> = kept.iter().map(|&i| pts[i]).collect();
            // Each original point is within epsilon of the stretch of the result that replaced
            // it (stronger than "of the result").
            for w in kept.windows(2) {
                let seg = Track::new(pts[w[0]], pts[w[1]]);
                for p in &pts[w[0]..=w[1]] {
                    prop_assert!(seg.distance_to_segment_m(p) <= eps + 1e-9);
                }
            }
            for p in &pts {
                prop_assert!(distance_to_polyline_m(&simplified, p) <= eps + 1e-9);
            }
        }
    }
}
