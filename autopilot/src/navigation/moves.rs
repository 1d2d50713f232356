//! Point-to-point moves of the position setpoint on a minimum-jerk profile (seed 2 section
//! VIII), timed by the cruise speed and the climb/descent limits: the take-off climb, the
//! return's legs, a reposition, a single waypoint flown on its own.
//!
//! Positions NED from the local origin, m; times simulation seconds.

use nalgebra::Vector3;

use super::guidance::{GuidanceParams, PathFollower, TrajectoryKind, Waypoint};
use super::planning::route::Route;
use super::trajectory::MinJerkSegment;
use super::NavParams;
use crate::types::{NavState, PositionSetpoint};

/// The path follower's parameters for mission runs and planned moves at `cruise` m/s.
pub fn guidance_params(p: &NavParams, cruise: f64) -> GuidanceParams {
    GuidanceParams {
        switching: p.switching,
        trajectory: if p.min_jerk() {
            TrajectoryKind::MinJerk
        } else {
            TrajectoryKind::ConstantVelocity
        },
        cruise_speed_mps: cruise,
        max_climb_mps: p.max_climb_mps,
        max_descent_mps: p.max_descent_mps,
        max_acc_mps2: p.max_acc_mps2,
        max_jerk_mps3: p.max_jerk_mps3,
        acc_lead_s: p.acc_lead_s,
        ..GuidanceParams::default()
    }
}

/// A move along a planned route (around obstacles), flown by the path follower; over once the
/// follower has passed the route's last point.
#[derive(Debug, Clone)]
pub struct PlannedMove {
    follower: PathFollower,
    /// The route as a polyline: where it starts, then its points.
    pub polyline: Vec<Vector3<f64>>,
    pub to: Vector3<f64>,
    finished: bool,
}

impl PlannedMove {
    /// `None` when the follower refuses the route (it was checked: not expected).
    pub fn new(from: Vector3<f64>, route: &Route, guidance: GuidanceParams) -> Option<Self> {
        let legs: Vec<Waypoint> = route
            .points
            .iter()
            .map(|p| Waypoint {
                pos_ned_m: p.pos_ned_m,
                acceptance_radius_m: p.acceptance_radius_m.max(0.05),
                speed_mps: None,
            })
            .collect();
        let mut follower = PathFollower::new(route.guidance(guidance)).ok()?;
        follower.set_legs(&legs, from).ok()?;
        Some(Self {
            polyline: follower.polyline(),
            to: legs.last()?.pos_ned_m,
            follower,
            finished: false,
        })
    }

    /// The setpoint at `t_s`; after the end, a hold at the last point.
    pub fn setpoint(&mut self, t_s: f64, nav: &NavState, yaw: f64) -> PositionSetpoint {
        if self.finished {
            return PositionSetpoint::hold(self.to, yaw);
        }
        let g = self.follower.update(t_s, nav);
        self.finished = g.finished;
        g.setpoint
    }

    pub fn done(&self) -> bool {
        self.finished
    }

    /// The route as the follower plans to fly it ([`PathFollower::planned_path`]).
    pub fn planned_path(&self) -> &[Vector3<f64>] {
        self.follower.planned_path()
    }
}

/// Two planned moves are the same move when they fly the same route from the same start.
impl PartialEq for PlannedMove {
    fn eq(&self, other: &Self) -> bool {
        self.polyline == other.polyline && self.finished == other.finished
    }
}

/// A minimum-jerk segment's peak acceleration over D/T^2 (10/sqrt(3)).
const MIN_JERK_PEAK_ACC: f64 = 5.773_502_691_896_258;
/// ... and its peak jerk over D/T^3.
const MIN_JERK_PEAK_JERK: f64 = 60.0;

/// A straight move of the setpoint on a minimum-jerk profile.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Move {
    pub seg: MinJerkSegment,
    pub start_s: f64,
    pub yaw_rad: f64,
}

impl Move {
    /// From `from` to `to` starting at `t_s`: the duration makes the peak speed the cruise
    /// speed horizontally and the climb or descent limit vertically (0.2 s at least).
    pub fn new(
        from: Vector3<f64>,
        to: Vector3<f64>,
        t_s: f64,
        p: &NavParams,
        cruise: f64,
        yaw: f64,
    ) -> Self {
        let d = to - from;
        let horizontal = (d.x * d.x + d.y * d.y).sqrt();
        let vz = if d.z < 0.0 {
            p.max_climb_mps
        } else {
            p.max_descent_mps
        };
        // Minimum-jerk peak speed is 1.875 x the mean speed; its peak acceleration
        // 10/sqrt(3) D/T^2 and peak jerk 60 D/T^3 keep within MPC_ACC_HOR and MPC_JERK_AUTO
        // (a short move, e.g. a landing moved aside by 0.25 m, would otherwise ask for tens of
        // m/s^2 over its 0.2 s).
        let distance = d.norm();
        let duration = (1.875 * horizontal / cruise.max(0.1))
            .max(1.875 * d.z.abs() / vz.max(0.1))
            .max((MIN_JERK_PEAK_ACC * distance / p.max_acc_mps2.max(0.1)).sqrt())
            .max((MIN_JERK_PEAK_JERK * distance / p.max_jerk_mps3.max(0.1)).cbrt())
            .max(0.2);
        Self {
            seg: MinJerkSegment {
                from,
                to,
                duration_s: duration,
            },
            start_s: t_s,
            yaw_rad: yaw,
        }
    }

    /// A step: the setpoint is at `to` from `t_s` on.
    pub fn jump(to: Vector3<f64>, t_s: f64, yaw: f64) -> Self {
        Self {
            seg: MinJerkSegment {
                from: to,
                to,
                duration_s: 1e-3,
            },
            start_s: t_s,
            yaw_rad: yaw,
        }
    }

    pub fn setpoint(&self, t_s: f64) -> PositionSetpoint {
        let (p, v, a) = self.seg.sample(t_s - self.start_s);
        PositionSetpoint {
            pos_ned_m: p,
            vel_ff_ned_mps: v,
            acc_ff_ned_mps2: a,
            yaw_rad: self.yaw_rad,
            climb_override_mps: None,
            acceleration_only: [false; 3],
        }
    }

    pub fn done(&self, t_s: f64) -> bool {
        t_s - self.start_s >= self.seg.duration_s
    }
}

/// A move to a position and the wait there: arrived once the move is over and the vehicle is
/// within the acceptance radius horizontally (and within max(radius, 1 m) vertically).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Goto {
    pub mv: Move,
    /// Horizontal acceptance radius, m.
    pub radius_m: f64,
    pub arrived_s: Option<f64>,
}

impl Goto {
    /// Seconds since arrival (`None`: not there yet).
    pub fn arrived(&mut self, t_s: f64, nav: &NavState) -> Option<f64> {
        if self.arrived_s.is_none() && self.mv.done(t_s) {
            let d = nav.pos_ned_m - self.mv.seg.to;
            let horizontal = (d.x * d.x + d.y * d.y).sqrt();
            if horizontal <= self.radius_m && d.z.abs() <= self.radius_m.max(1.0) {
                self.arrived_s = Some(t_s);
            }
        }
        self.arrived_s.map(|a| t_s - a)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The largest acceleration and jerk the move's setpoints ask for, sampled every ms.
    fn peaks(mv: &Move) -> (f64, f64) {
        let dt = 1e-3;
        let n = (mv.seg.duration_s / dt).ceil() as usize;
        let acc: Vec<Vector3<f64>> = (0..=n)
            .map(|k| mv.setpoint(mv.start_s + k as f64 * dt).acc_ff_ned_mps2)
            .collect();
        let a = acc.iter().map(|a| a.norm()).fold(0.0, f64::max);
        let j = acc
            .windows(2)
            .map(|w| (w[1] - w[0]).norm() / dt)
            .fold(0.0, f64::max);
        (a, j)
    }

    #[test]
    fn a_short_move_keeps_within_the_acceleration_and_jerk_limits() {
        let p = NavParams::default();
        for d in [0.05, 0.25, 1.0, 3.0] {
            for dir in [
                Vector3::new(1.0, 1.0, 0.0).normalize(),
                Vector3::new(0.0, 0.0, 1.0),
                Vector3::new(0.3, -0.4, -0.5).normalize(),
            ] {
                let mv = Move::new(Vector3::zeros(), dir * d, 10.0, &p, 5.0, 0.0);
                let (a, j) = peaks(&mv);
                assert!(a <= p.max_acc_mps2 * 1.001, "{d} m: {a} m/s^2");
                assert!(j <= p.max_jerk_mps3 * 1.01, "{d} m: {j} m/s^3");
                let end = mv.setpoint(mv.start_s + mv.seg.duration_s).pos_ned_m;
                assert!((end - dir * d).norm() < 1e-9, "{d} m: ends at {end}");
            }
        }
    }

    #[test]
    fn a_long_move_is_timed_by_the_cruise_speed() {
        let p = NavParams::default();
        let mv = Move::new(
            Vector3::zeros(),
            Vector3::new(100.0, 0.0, 0.0),
            0.0,
            &p,
            5.0,
            0.0,
        );
        let peak = (0..=1000)
            .map(|k| {
                mv.setpoint(k as f64 * mv.seg.duration_s / 1000.0)
                    .vel_ff_ned_mps
                    .norm()
            })
            .fold(0.0, f64::max);
        assert!((peak - 5.0).abs() < 0.01, "peak speed {peak}");
    }
}
