//! The trajectory check: the trajectory actually flown through the sparse waypoints must clear
//! every obstacle by the body's radius; where it does not (a blend cutting a corner, a straight
//! segment grazing a block), the search's path point from that stretch is put back and the
//! trajectory rebuilt, until it clears or the rounds run out.
//!
//! * **Inputs.** The exact geometry ([`ObstacleClearance`]: a [`super::KnownMap`] or a
//!   [`missions::world::World`]), the search's dense path and the indices of the waypoints
//!   kept from it (NED, m), a [`TrajectorySampler`] and [`TrajectoryCheckParams`].
//! * **Samplers.** Any closure `Fn(&[Vector3<f64>], f64) -> Vec<Vector3<f64>>` (waypoints with
//!   the start first, largest spacing; positions along the trajectory), or:
//!   - [`StraightLegs`]: seed 2 section III's piecewise-linear constant-velocity trajectory
//!     exactly as drawn (`x(t) = p_i + v_i (t - t_i)`).
//!   - [`FollowerReference`]: the reference of the navigation's own
//!     [`crate::navigation::guidance::PathFollower`], built from the same [`GuidanceParams`]
//!     the flight will use: for `MinJerk` its [`crate::navigation::trajectory::MinJerkPlan`]
//!     sampled in time, for `ConstantVelocity` with fly-by switching its straight legs and the
//!     turn arcs it flies between the switch points (with fly-over switching the reference is the
//!     polyline; the overshoot after a fly-over switch is the vehicle's, not the reference's).
//! * **Clearance.** A sample passes when its clearance is at least `body_radius_m +
//!   sample_spacing_m / 2`: clearance is 1-Lipschitz, so a body anywhere between two passing
//!   samples (of a curve locally straighter than the spacing) clears by the body radius.
//! * **Repair.** For each run of failing samples, its deepest sample picks the nearest dense
//!   point not yet a waypoint from the stretch of the waypoint polyline nearest to it, or from
//!   the two stretches beside that (a corner blend spans two). All picks of a round are
//!   inserted together. With every dense point a waypoint the legs are one voxel long, so the
//!   blends shrink to nothing and the trajectory converges onto the search's path; if that
//!   still touches an obstacle (the margin is smaller than the body), the check fails with the
//!   first contact.

use nalgebra::{Unit, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use super::obstacles::ObstacleClearance;
use super::PlanError;
use crate::navigation::guidance::{
    GuidanceError, GuidanceParams, PathFollower, TrajectoryKind, Waypoint,
};
use crate::navigation::track::Track;

/// The most samples a trajectory is checked with (a 100 km flight at 2 cm).
const MAX_SAMPLES: f64 = 5.0e6;

/// Positions along the trajectory flown through waypoints (see the module doc).
pub trait TrajectorySampler {
    /// `waypoints_ned_m[0]` is where the trajectory starts; consecutive samples at most
    /// `spacing_m` apart, first and last included.
    fn sample_positions(
        &self,
        waypoints_ned_m: &[Vector3<f64>],
        spacing_m: f64,
    ) -> Vec<Vector3<f64>>;
}

impl<F> TrajectorySampler for F
where
    F: Fn(&[Vector3<f64>], f64) -> Vec<Vector3<f64>>,
{
    fn sample_positions(
        &self,
        waypoints_ned_m: &[Vector3<f64>],
        spacing_m: f64,
    ) -> Vec<Vector3<f64>> {
        self(waypoints_ned_m, spacing_m)
    }
}

/// Samples of the straight segment `a -> b`, `a` excluded, `b` included.
fn push_segment(out: &mut Vec<Vector3<f64>>, a: Vector3<f64>, b: Vector3<f64>, spacing_m: f64) {
    let n = ((b - a).norm() / spacing_m).ceil().max(1.0) as usize;
    out.extend((1..=n).map(|s| a + (b - a) * (s as f64 / n as f64)));
}

/// Seed 2 section III's constant-velocity segments, straight through every waypoint.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct StraightLegs;

impl TrajectorySampler for StraightLegs {
    fn sample_positions(&self, w: &[Vector3<f64>], spacing_m: f64) -> Vec<Vector3<f64>> {
        let mut out: Vec<Vector3<f64>> = w.first().copied().into_iter().collect();
        for p in w.windows(2) {
            push_segment(&mut out, p[0], p[1], spacing_m);
        }
        out
    }
}

/// The [`PathFollower`]'s reference through the waypoints (see the module doc).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FollowerReference {
    params: GuidanceParams,
    acceptance_radius_m: f64,
}

impl FollowerReference {
    /// `acceptance_radius_m` is what every planned waypoint will be given (it sizes the
    /// corners: [`crate::navigation::guidance::CORNER_MARGIN`] of it).
    pub fn new(params: GuidanceParams, acceptance_radius_m: f64) -> Result<Self, GuidanceError> {
        params.validate()?;
        if !(acceptance_radius_m.is_finite() && acceptance_radius_m > 0.0) {
            return Err(GuidanceError::InvalidWaypoint {
                index: 0,
                field: "acceptance_radius_m",
                value: acceptance_radius_m,
                expected: "finite and > 0",
            });
        }
        Ok(Self {
            params,
            acceptance_radius_m,
        })
    }

    pub fn params(&self) -> &GuidanceParams {
        &self.params
    }

    pub fn acceptance_radius_m(&self) -> f64 {
        self.acceptance_radius_m
    }

    fn follower(&self, w: &[Vector3<f64>]) -> Option<PathFollower> {
        let mut f = PathFollower::new(self.params).ok()?;
        let legs: Vec<Waypoint> = w[1..]
            .iter()
            .map(|&pos_ned_m| Waypoint {
                pos_ned_m,
                acceptance_radius_m: self.acceptance_radius_m,
                speed_mps: None,
            })
            .collect();
        f.set_legs(&legs, w[0]).ok()?;
        Some(f)
    }
}

impl TrajectorySampler for FollowerReference {
    fn sample_positions(&self, w: &[Vector3<f64>], spacing_m: f64) -> Vec<Vector3<f64>> {
        if w.len() < 2 {
            return w.to_vec();
        }
        // Invalid waypoints (non-finite) cannot be flown: sample them as drawn, the check
        // then judges the points themselves.
        let Some(f) = self.follower(w) else {
            return StraightLegs.sample_positions(w, spacing_m);
        };
        match self.params.trajectory {
            TrajectoryKind::MinJerk | TrajectoryKind::Spline => {
                let Some(plan) = f.plan() else {
                    return StraightLegs.sample_positions(w, spacing_m);
                };
                let duration = plan.duration_s();
                let speed = plan.peaks().speed_mps.max(1e-6);
                let n = (duration * speed / spacing_m).ceil();
                if !(duration.is_finite() && n.is_finite() && n <= MAX_SAMPLES) {
                    // A plan no vehicle would fly (a runaway time allocation): judged as drawn,
                    // never sampled into memory it cannot have.
                    return StraightLegs.sample_positions(w, spacing_m);
                }
                let n = n.max(1.0) as usize;
                (0..=n)
                    .map(|s| plan.sample(duration * s as f64 / n as f64).0)
                    .collect()
            }
            TrajectoryKind::ConstantVelocity => {
                let poly = f.polyline();
                let corners = f.corners();
                let mut out = vec![poly[0]];
                for i in 0..poly.len() - 1 {
                    let (a, b) = (poly[i], poly[i + 1]);
                    let Some(u) = Track::new(a, b).direction() else {
                        continue;
                    };
                    let after_prev = match i {
                        0 => 0.0,
                        _ => match f.fly_over_turn(i - 1) {
                            Some(t) => t.rejoin_m,
                            None => corners[i - 1]
                                .arc
                                .map_or(0.0, |_| corners[i - 1].anticipation_m),
                        },
                    };
                    let before_here = corners[i].arc.map_or(0.0, |_| corners[i].anticipation_m);
                    let (s, e) = (a + u * after_prev, b - u * before_here);
                    out.push(s);
                    push_segment(&mut out, s, e, spacing_m);
                    if let Some(turn) = f.fly_over_turn(i) {
                        // The fly-over turn after the waypoint, back onto the next leg.
                        for w in turn.points.windows(2) {
                            push_segment(&mut out, w[0], w[1], spacing_m);
                        }
                    }
                    if let Some(arc) = corners[i].arc {
                        let axis = Unit::new_normalize(arc.axis);
                        let n = (arc.radius_m * arc.sweep_rad / spacing_m).ceil().max(1.0) as usize;
                        out.extend((0..=n).map(|k| {
                            let phi = arc.sweep_rad * k as f64 / n as f64;
                            arc.center_ned_m
                                + UnitQuaternion::from_axis_angle(&axis, phi)
                                    * arc.start_dir
                                    * arc.radius_m
                        }));
                    }
                }
                out
            }
        }
    }
}

/// How the trajectory is checked.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrajectoryCheckParams {
    /// The vehicle's body radius, m (a sphere around its centre).
    pub body_radius_m: f64,
    /// Largest distance between samples, m.
    pub sample_spacing_m: f64,
    /// Rounds of re-insertion before giving up.
    pub max_rounds: usize,
}

impl Default for TrajectoryCheckParams {
    fn default() -> Self {
        Self {
            // The CrazyFlie: 43 mm arms plus 23 mm propellers, rounded up.
            body_radius_m: 0.1,
            sample_spacing_m: 0.02,
            max_rounds: 50,
        }
    }
}

impl TrajectoryCheckParams {
    pub fn validate(&self) -> Result<(), PlanError> {
        for (name, value) in [
            ("body_radius_m", self.body_radius_m),
            ("sample_spacing_m", self.sample_spacing_m),
        ] {
            let ok = value.is_finite() && (value > 0.0 || name == "body_radius_m" && value == 0.0);
            if !ok {
                return Err(PlanError::InvalidParameter {
                    name,
                    value,
                    expected: "finite and > 0 (body radius >= 0)",
                });
            }
        }
        Ok(())
    }

    /// The clearance every sample needs, m (see the module doc).
    pub fn required_clearance_m(&self) -> f64 {
        self.body_radius_m + 0.5 * self.sample_spacing_m
    }
}

/// What the check did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrajectoryReport {
    /// Dense path points put back as waypoints.
    pub inserted: usize,
    /// Trajectories built (1: the first one cleared).
    pub rounds: usize,
    /// Samples of the final trajectory.
    pub samples: usize,
    /// Smallest clearance of the final trajectory's samples, m (centre to obstacle surface).
    pub min_clearance_m: f64,
}

/// A trajectory that clears.
#[derive(Debug, Clone, PartialEq)]
pub struct CheckedTrajectory {
    /// Indices into the dense path, increasing, first and last included.
    pub waypoint_indices: Vec<usize>,
    /// The trajectory's samples.
    pub samples_ned_m: Vec<Vector3<f64>>,
    pub report: TrajectoryReport,
}

/// Checks and repairs (see the module doc).
pub fn check_trajectory(
    map: &impl ObstacleClearance,
    dense_ned_m: &[Vector3<f64>],
    waypoint_indices: &[usize],
    sampler: &impl TrajectorySampler,
    params: &TrajectoryCheckParams,
) -> Result<CheckedTrajectory, PlanError> {
    params.validate()?;
    let required = params.required_clearance_m();
    let mut kept: Vec<usize> = waypoint_indices.to_vec();
    let mut inserted = 0;
    for round in 1.. {
        let w: Vec<Vector3<f64>> = kept.iter().map(|&i| dense_ned_m[i]).collect();
        let samples = sampler.sample_positions(&w, params.sample_spacing_m);
        let clearance: Vec<f64> = samples.iter().map(|p| map.clearance_m(p)).collect();
        let min_clearance_m = clearance.iter().copied().fold(f64::INFINITY, f64::min);
        // A trajectory that starts (or ends) closer than required, a vehicle hovering near a
        // wall, may stay that close until it first clears, never closer than its end (by more
        // than half a sample spacing); one that never clears fails.
        let slack = 0.5 * params.sample_spacing_m;
        let last = clearance.len().saturating_sub(1);
        let lead = clearance.iter().position(|&c| c >= required);
        let tail = clearance.iter().rposition(|&c| c >= required);
        let need = |s: usize| {
            let mut r = required;
            if lead.is_some_and(|l| s < l) {
                r = r.min(clearance[0] - slack);
            }
            if tail.is_some_and(|t| s > t) {
                r = r.min(clearance[last] - slack);
            }
            r
        };
        // The deepest sample of each run of failing samples.
        let mut worst: Vec<usize> = Vec::new();
        let mut in_run = false;
        for (s, &c) in clearance.iter().enumerate() {
            if c < need(s) {
                match (in_run, worst.last_mut()) {
                    (true, Some(last)) if c < clearance[*last] => *last = s,
                    (true, _) => {}
                    (false, _) => worst.push(s),
                }
                in_run = true;
            } else {
                in_run = false;
            }
        }
        if worst.is_empty() {
            return Ok(CheckedTrajectory {
                waypoint_indices: kept,
                report: TrajectoryReport {
                    inserted,
                    rounds: round,
                    samples: samples.len(),
                    min_clearance_m,
                },
                samples_ned_m: samples,
            });
        }
        let first = worst[0];
        let fail = PlanError::TrajectoryCollides {
            at_ned_m: samples[first],
            clearance_m: clearance[first],
            required_m: required,
            rounds: round,
        };
        if round > params.max_rounds {
            return Err(fail);
        }
        let mut picks: Vec<usize> = worst
            .iter()
            .filter_map(|&s| nearest_missing_point(dense_ned_m, &kept, &samples[s]))
            .collect();
        if picks.is_empty() {
            return Err(fail);
        }
        picks.sort_unstable();
        picks.dedup();
        inserted += picks.len();
        kept.extend(picks);
        kept.sort_unstable();
    }
    unreachable!("the loop returns")
}

/// The dense point nearest to `p` that is not a waypoint, from the stretch of the waypoint
/// polyline nearest to `p` or the two beside it.
fn nearest_missing_point(
    dense: &[Vector3<f64>],
    kept: &[usize],
    p: &Vector3<f64>,
) -> Option<usize> {
    let nearest_stretch = kept
        .windows(2)
        .map(|w| Track::new(dense[w[0]], dense[w[1]]).distance_to_segment_m(p))
        .enumerate()
        .min_by(|a, b| a.1.total_cmp(&b.1))?
        .0;
    let lo = nearest_stretch.saturating_sub(1);
    let hi = (nearest_stretch + 1).min(kept.len() - 2);
    (lo..=hi)
        .flat_map(|k| kept[k] + 1..kept[k + 1])
        .min_by(|&a, &b| (dense[a] - p).norm().total_cmp(&(dense[b] - p).norm()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::navigation::planning::obstacles::KnownMap;
    use missions::world::Aabb;

    fn v(n: f64, e: f64, d: f64) -> Vector3<f64> {
        Vector3::new(n, e, d)
    }

    /// An L-shaped corridor: a block fills the inside of the corner.
    fn corner_map() -> KnownMap {
        KnownMap {
            bounds: Aabb {
                min_ned_m: v(-1.0, -1.0, -3.0),
                max_ned_m: v(11.0, 11.0, 0.0),
            },
            blocks: vec![Aabb {
                min_ned_m: v(-1.0, 1.0, -3.0),
                max_ned_m: v(9.0, 11.0, 0.0),
            }],
            prisms: Vec::new(),
        }
    }

    /// A dense path along the corridor's middle: north along e = 0, then east along n = 10.
    fn corner_path() -> Vec<Vector3<f64>> {
        let mut p: Vec<_> = (0..=40)
            .map(|i| v(f64::from(i) * 0.25, 0.0, -1.5))
            .collect();
        p.extend((1..=40).map(|i| v(10.0, f64::from(i) * 0.25, -1.5)));
        p
    }

    /// [`check_trajectory`] on [`corner_map`] with the default parameters.
    fn check_corner(
        dense: &[Vector3<f64>],
        waypoint_indices: &[usize],
        sampler: &impl TrajectorySampler,
    ) -> Result<CheckedTrajectory, PlanError> {
        check_trajectory(
            &corner_map(),
            dense,
            waypoint_indices,
            sampler,
            &TrajectoryCheckParams::default(),
        )
    }

    #[test]
    fn straight_legs_through_the_corner_clear_and_need_nothing() {
        let dense = corner_path();
        let r = check_corner(&dense, &[0, 40, 80], &StraightLegs).unwrap();
        assert_eq!(r.waypoint_indices, [0, 40, 80]);
        assert_eq!(r.report.inserted, 0);
        assert!(r.report.min_clearance_m >= 0.1);
        // Samples are no farther apart than asked.
        assert!(r
            .samples_ned_m
            .windows(2)
            .all(|w| (w[1] - w[0]).norm() <= 0.02 + 1e-12));
    }

    #[test]
    fn a_fly_by_corner_that_cuts_the_block_gets_points_back_until_it_clears() {
        let map = corner_map();
        let dense = corner_path();
        let params = TrajectoryCheckParams::default();
        for trajectory in TrajectoryKind::ALL {
            // At 5 m/s a 2 m acceptance radius rounds the corner by 1.5 m, more than the 1.41 m
            // from the waypoint to the block's corner.
            let follower = FollowerReference::new(
                GuidanceParams {
                    trajectory,
                    cruise_speed_mps: 5.0,
                    ..GuidanceParams::default()
                },
                2.0,
            )
            .unwrap();
            let first = follower.sample_positions(&[dense[0], dense[40], dense[80]], 0.02);
            let first_min = first
                .iter()
                .map(|p| map.clearance_m(p))
                .fold(f64::INFINITY, f64::min);
            assert!(
                first_min < 0.1,
                "{trajectory}: the sparse corner must cut ({first_min})"
            );
            let r = check_trajectory(&map, &dense, &[0, 40, 80], &follower, &params).unwrap();
            assert!(r.report.inserted > 0 && r.report.rounds > 1, "{trajectory}");
            // Judged independently of the check's own bookkeeping.
            for p in &r.samples_ned_m {
                assert!(
                    map.clearance_m(p) >= params.body_radius_m,
                    "{trajectory}: {p}"
                );
            }
            let w: Vec<_> = r.waypoint_indices.iter().map(|&i| dense[i]).collect();
            let again = follower.sample_positions(&w, 0.02);
            assert!(again
                .iter()
                .all(|p| map.clearance_m(p) >= params.body_radius_m));
            assert!((again.last().unwrap() - dense[80]).norm() < 1e-6);
            println!(
                "{trajectory}: {} waypoints after {} rounds, min clearance {:.3} m",
                r.waypoint_indices.len(),
                r.report.rounds,
                r.report.min_clearance_m
            );
        }
    }

    #[test]
    fn a_start_closer_than_the_body_may_leave_but_not_come_closer() {
        // Hovering 7 cm from the block's face (a 0.1 m body wants 0.11 m): straight away from
        // it is flown; a first move 4 cm closer still is not.
        let away = [v(3.0, 0.93, -1.5), v(3.0, -0.5, -1.5)];
        let r = check_corner(&away, &[0, 1], &StraightLegs).unwrap();
        assert!((r.report.min_clearance_m - 0.07).abs() < 1e-9);
        let closer = [v(3.0, 0.93, -1.5), v(3.0, 0.97, -1.5), v(3.0, -0.5, -1.5)];
        assert!(matches!(
            check_corner(&closer, &[0, 1, 2], &StraightLegs),
            Err(PlanError::TrajectoryCollides { .. })
        ));
        // Ending there, come straight at it: flown too (the same rule at the end).
        let back = [v(3.0, -0.5, -1.5), v(3.0, 0.93, -1.5)];
        assert!(check_corner(&back, &[0, 1], &StraightLegs).is_ok());
    }

    #[test]
    fn a_path_that_itself_touches_a_block_fails_with_the_contact() {
        // Hugging the block's face at 5 cm: no waypoint helps a 0.1 m body.
        let dense: Vec<_> = (0..=20)
            .map(|i| v(f64::from(i) * 0.25, 0.95, -1.5))
            .collect();
        let e = check_corner(&dense, &[0, 20], &StraightLegs).unwrap_err();
        match e {
            PlanError::TrajectoryCollides {
                clearance_m,
                required_m,
                ..
            } => assert!(clearance_m < required_m),
            other => panic!("{other}"),
        }
    }

    #[test]
    fn a_closure_is_a_sampler() {
        let dense = corner_path();
        // The straight chord from start to end cuts through the block; a closure drawing it.
        let chord = |w: &[Vector3<f64>], s: f64| StraightLegs.sample_positions(w, s);
        let r = check_corner(&dense, &[0, 80], &chord).unwrap();
        assert!(r.waypoint_indices.len() > 2);
    }
}
