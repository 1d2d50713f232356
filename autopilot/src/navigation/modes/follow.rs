//! AUTO.FOLLOW_TARGET ("Follow Me"), as PX4's: follow the position a ground station streams in
//! FOLLOW_TARGET, FLW_TGT_DST away from it at FLW_TGT_FA from its course (180: behind),
//! FLW_TGT_HT above home (altitude mode 2: above the target), nose to the target. The target's
//! position is smoothed by FLW_TGT_RS; its velocity is fed forward (up to FLW_TGT_MAX_VEL).
//! Without a target for [`TARGET_TIMEOUT_S`] the vehicle holds where it is.
//!
//! Flown by the offboard law ([`super::offboard`]).

use nalgebra::Vector3;

use super::offboard::{Offboard, OffboardSetpoint, OffboardTarget};
use super::{ModeContext, ModeStep};

/// A target older than this is lost, s (PX4's follow-target timeout is 2.5 s).
pub const TARGET_TIMEOUT_S: f64 = 2.5;
/// Below this speed the target's course is not taken from its velocity, m/s.
const COURSE_MIN_SPEED_MPS: f64 = 0.5;

/// Where the target is, NED from the local origin, m and m/s, and when it was heard, s.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FollowTarget {
    pub t_s: f64,
    pub pos_ned_m: Vector3<f64>,
    pub vel_ned_mps: Vector3<f64>,
}

/// FLW_TGT_* in force.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FollowConfig {
    pub height_m: f64,
    pub distance_m: f64,
    pub angle_deg: f64,
    /// FLW_TGT_ALT_M: 2 is above the target, else above home.
    pub alt_mode: u8,
    pub max_vel_mps: f64,
    pub responsiveness: f64,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Follow {
    inner: Offboard,
    /// The smoothed target position.
    filtered: Option<Vector3<f64>>,
    /// The target's course, rad (from its velocity; until it moves, from the vehicle's side).
    course: Option<f64>,
    hold: Vector3<f64>,
    t_s: f64,
}

impl Follow {
    pub fn enter(ctx: &ModeContext<'_>) -> Self {
        Self {
            inner: Offboard::enter(ctx),
            filtered: None,
            course: None,
            hold: ctx.hold_position(),
            t_s: ctx.t_s,
        }
    }

    pub fn update(
        &mut self,
        ctx: &ModeContext<'_>,
        target: Option<&FollowTarget>,
        cfg: &FollowConfig,
    ) -> ModeStep {
        let dt = (ctx.t_s - self.t_s).clamp(0.0, 0.1);
        self.t_s = ctx.t_s;
        let nan = Vector3::repeat(f64::NAN);
        let Some(tg) = target.filter(|t| ctx.t_s - t.t_s <= TARGET_TIMEOUT_S) else {
            // No target (yet, or lost): hold where the vehicle was asked to be.
            let sp = OffboardTarget {
                pos_ned_m: self.hold,
                vel_ned_mps: nan,
                acc_ned_mps2: nan,
                yaw_rad: f64::NAN,
                yaw_rate_radps: f64::NAN,
            };
            return self.inner.update(ctx, &OffboardSetpoint::Target(sp));
        };
        // Dead-reckon the target to now, then smooth: a first-order filter whose time constant
        // grows with FLW_TGT_RS (0: the raw position, 1: 2 s).
        let age = (ctx.t_s - tg.t_s).max(0.0);
        let now = tg.pos_ned_m + tg.vel_ned_mps * age;
        let tau = 2.0 * cfg.responsiveness.clamp(0.0, 1.0);
        let f = match self.filtered {
            Some(f) if tau > 0.0 => f + (now - f) * (dt / (tau + dt)),
            _ => now,
        };
        self.filtered = Some(f);
        let speed = tg.vel_ned_mps.xy().norm();
        if speed > COURSE_MIN_SPEED_MPS {
            self.course = Some(tg.vel_ned_mps.y.atan2(tg.vel_ned_mps.x));
        }
        let course = *self.course.get_or_insert_with(|| {
            // Until the target moves: keep the side the vehicle is on.
            let d = ctx.nav.pos_ned_m - f;
            d.y.atan2(d.x) - cfg.angle_deg.to_radians()
        });
        let a = course + cfg.angle_deg.to_radians();
        let mut p = f + Vector3::new(a.cos(), a.sin(), 0.0) * cfg.distance_m;
        p.z = if cfg.alt_mode == 2 {
            f.z - cfg.height_m
        } else {
            ctx.home_z() - cfg.height_m
        };
        self.hold = p;
        let mut v = Vector3::new(tg.vel_ned_mps.x, tg.vel_ned_mps.y, 0.0);
        if v.norm() > cfg.max_vel_mps {
            v *= cfg.max_vel_mps / v.norm();
        }
        let to_target = f - ctx.nav.pos_ned_m;
        let yaw = if to_target.xy().norm() > 0.5 {
            to_target.y.atan2(to_target.x)
        } else {
            f64::NAN
        };
        let sp = OffboardTarget {
            pos_ned_m: p,
            vel_ned_mps: v,
            acc_ned_mps2: nan,
            yaw_rad: yaw,
            yaw_rate_radps: f64::NAN,
        };
        self.inner.update(ctx, &OffboardSetpoint::Target(sp))
    }
}
