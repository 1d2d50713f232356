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
        // Minimum-jerk peak speed is 1.875 x the mean speed.
        let duration = (1.875 * horizontal / cruise.max(0.1))
            .max(1.875 * d.z.abs() / vz.max(0.1))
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
