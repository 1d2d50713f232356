//! Point-to-point moves of the position setpoint on a minimum-jerk profile (seed 2 section
//! VIII), timed by the cruise speed and the climb/descent limits: the take-off climb, the
//! return's legs, a reposition, a single waypoint flown on its own.
//!
//! Positions NED from the local origin, m; times simulation seconds.

use nalgebra::Vector3;

use super::trajectory::MinJerkSegment;
use super::NavParams;
use crate::types::{NavState, PositionSetpoint};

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
