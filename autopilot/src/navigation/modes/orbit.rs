//! ORBIT (MAV_CMD_DO_ORBIT; QGC's "Orbit", MAVSDK's `do_orbit`), as PX4's orbit flight task:
//! fly to the nearest point of the circle, then round it at the speed asked for (ramped up at
//! the horizontal acceleration limit, and no faster than that limit allows on the radius),
//! radius positive clockwise seen from above, with the yaw behaviour asked for.
//!
//! The setpoint on the circle carries the tangential velocity and the centripetal acceleration
//! as feed-forward, so the path follows the circle rather than lagging inside it.

use link::geo::wrap_pi;
use nalgebra::Vector3;

use super::{ModeContext, ModeStep};
use crate::navigation::moves::{Goto, Move};
use crate::types::PositionSetpoint;

/// ORBIT_YAW_BEHAVIOUR.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum OrbitYaw {
    /// 0: the nose to the centre.
    FaceCenter,
    /// 1: the heading when the orbit started.
    InitialHeading,
    /// 2: not controlled (the last yaw setpoint is kept).
    Uncontrolled,
    /// 3: the nose along the circle (the direction of flight).
    Tangent,
}

impl OrbitYaw {
    /// ORBIT_YAW_BEHAVIOUR's code; 4 (RC controlled) has no sticks here.
    pub fn from_code(c: u8) -> Option<Self> {
        match c {
            0 => Some(Self::FaceCenter),
            1 => Some(Self::InitialHeading),
            2 => Some(Self::Uncontrolled),
            3 => Some(Self::Tangent),
            _ => None,
        }
    }
}

/// A circle to fly: centre NED (its down component is the altitude flown), m.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OrbitCircle {
    pub center_ned_m: Vector3<f64>,
    /// Positive: clockwise seen from above; m.
    pub radius_m: f64,
    /// Tangential speed asked for, m/s.
    pub speed_mps: f64,
    pub yaw: OrbitYaw,
}

/// Radii flown, m (PX4's 1 m and MC_ORBIT_RAD_MAX's default 1000 m).
pub const RADIUS_RANGE_M: (f64, f64) = (1.0, 1000.0);
/// The fastest orbit, m/s (PX4's orbit task's limit).
pub const MAX_SPEED_MPS: f64 = 10.0;

#[derive(Debug, Clone, PartialEq)]
pub struct Orbit {
    pub circle: OrbitCircle,
    /// Flying to the circle first.
    approach: Option<Goto>,
    /// Angle on the circle from north towards east, rad.
    theta: f64,
    speed_mps: f64,
    initial_yaw: f64,
    t_s: f64,
}

impl Orbit {
    /// Starts from where the vehicle is asked to be (the last setpoint): a straight move to the
    /// nearest point of the circle at its altitude, unless already there.
    pub fn enter(ctx: &ModeContext<'_>, circle: OrbitCircle) -> Self {
        let from = ctx.hold_position();
        let c = circle.center_ned_m;
        let d = Vector3::new(from.x - c.x, from.y - c.y, 0.0);
        let theta = if d.norm() > 1e-6 {
            d.y.atan2(d.x)
        } else {
            ctx.current_yaw()
        };
        let r = circle.radius_m.abs();
        let entry = Vector3::new(c.x + r * theta.cos(), c.y + r * theta.sin(), c.z);
        let initial_yaw = ctx.current_yaw();
        let mut o = Self {
            circle,
            approach: None,
            theta,
            speed_mps: 0.0,
            initial_yaw,
            t_s: ctx.t_s,
        };
        if (entry - from).norm() > 0.3 {
            let yaw = o.yaw_at(theta, initial_yaw);
            o.approach = Some(Goto {
                mv: Move::new(from, entry, ctx.t_s, ctx.params, ctx.cruise_mps(), yaw),
                radius_m: 0.3,
                arrived_s: None,
            });
        }
        o
    }

    /// The tangential speed flown once up to speed: the one asked for, no faster than the
    /// horizontal acceleration limit allows on this radius (a = v^2 / r) and the cruise
    /// [`MAX_SPEED_MPS`].
    pub fn speed_limit(&self, ctx: &ModeContext<'_>) -> f64 {
        let a = ctx.params.max_acc_mps2.max(0.1);
        self.circle
            .speed_mps
            .abs()
            .min((a * self.circle.radius_m.abs()).sqrt())
            .min(MAX_SPEED_MPS)
    }

    /// Round the circle (after the approach).
    pub fn on_circle(&self) -> bool {
        self.approach.is_none()
    }

    fn yaw_at(&self, theta: f64, keep: f64) -> f64 {
        let dir = self.circle.radius_m.signum();
        match self.circle.yaw {
            OrbitYaw::FaceCenter => wrap_pi(theta + std::f64::consts::PI),
            OrbitYaw::InitialHeading => self.initial_yaw,
            OrbitYaw::Uncontrolled => keep,
            OrbitYaw::Tangent => wrap_pi(theta + dir * std::f64::consts::FRAC_PI_2),
        }
    }

    pub fn update(&mut self, ctx: &ModeContext<'_>) -> ModeStep {
        let dt = (ctx.t_s - self.t_s).clamp(0.0, 0.1);
        self.t_s = ctx.t_s;
        if let Some(g) = &mut self.approach {
            let sp = g.mv.setpoint(ctx.t_s);
            // The move's setpoint is at the entry point: the circle starts there, at rest.
            if g.mv.done(ctx.t_s) {
                self.approach = None;
            }
            return ModeStep::fly(sp);
        }
        let r = self.circle.radius_m.abs();
        let dir = self.circle.radius_m.signum();
        let a_max = ctx.params.max_acc_mps2.max(0.1);
        let v_max = self.speed_limit(ctx);
        // Speed ramps at half the acceleration limit (the other half turns the vehicle).
        let ramp = 0.5 * a_max;
        let dv = (v_max - self.speed_mps).clamp(-ramp * dt, ramp * dt);
        self.speed_mps += dv;
        let v = self.speed_mps;
        self.theta = wrap_pi(self.theta + dir * v / r * dt);
        let (s, c) = self.theta.sin_cos();
        let radial = Vector3::new(c, s, 0.0);
        let tangent = Vector3::new(-s, c, 0.0) * dir;
        let center = self.circle.center_ned_m;
        let yaw = self.yaw_at(self.theta, ctx.current_yaw());
        ModeStep::fly(PositionSetpoint {
            pos_ned_m: Vector3::new(center.x, center.y, center.z) + radial * r,
            vel_ff_ned_mps: tangent * v,
            acc_ff_ned_mps2: -radial * (v * v / r) + tangent * (dv / dt.max(1e-9)),
            yaw_rad: yaw,
            climb_override_mps: None,
            acceleration_only: [false; 3],
        })
    }
}
