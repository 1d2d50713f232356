//! AUTO.FOLLOW_TARGET ("Follow Me"), as PX4's: follow the position a ground station streams in
//! FOLLOW_TARGET, FLW_TGT_DST away from it at FLW_TGT_FA from its course (180: behind),
//! FLW_TGT_HT above home (altitude mode 2: above the target), nose to the target. The target's
//! position is smoothed by FLW_TGT_RS; its velocity is fed forward (up to FLW_TGT_MAX_VEL). A
//! target that sends no velocity (FOLLOW_TARGET without its velocity bit, as MAVSDK's FollowMe
//! sends it) has it estimated from its positions, as PX4's target estimator does, so that its
//! course, and the side the vehicle follows on, turns with it.
//! Without a target for [`TARGET_TIMEOUT_S`] the vehicle holds where it is.
//!
//! Flown by the offboard law ([`super::offboard`]).

#[cfg(test)]
use nalgebra::Vector2;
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
    /// The last target sample (time heard, position) and the velocity estimated from the
    /// samples, for a target that sends none.
    last_sample: Option<(f64, Vector3<f64>)>,
    estimated_vel: Vector3<f64>,
}

/// How much of each new finite-difference velocity the estimate takes.
const VELOCITY_GAIN: f64 = 0.5;

impl Follow {
    pub fn enter(ctx: &ModeContext<'_>) -> Self {
        Self {
            inner: Offboard::enter(ctx),
            filtered: None,
            course: None,
            hold: ctx.hold_position(),
            t_s: ctx.t_s,
            last_sample: None,
            estimated_vel: Vector3::zeros(),
        }
    }

    /// The target's velocity: its own, else estimated from its successive positions.
    fn target_velocity(&mut self, tg: &FollowTarget) -> Vector3<f64> {
        if tg.vel_ned_mps != Vector3::zeros() {
            return tg.vel_ned_mps;
        }
        match self.last_sample {
            Some((t0, p0)) if tg.t_s > t0 + 1e-6 => {
                let raw = (tg.pos_ned_m - p0) / (tg.t_s - t0);
                self.estimated_vel += (raw - self.estimated_vel) * VELOCITY_GAIN;
                self.last_sample = Some((tg.t_s, tg.pos_ned_m));
            }
            Some(_) => {}
            None => self.last_sample = Some((tg.t_s, tg.pos_ned_m)),
        }
        self.estimated_vel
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
        let vel = self.target_velocity(tg);
        let now = tg.pos_ned_m + vel * age;
        let tau = 2.0 * cfg.responsiveness.clamp(0.0, 1.0);
        let f = match self.filtered {
            Some(f) if tau > 0.0 => f + (now - f) * (dt / (tau + dt)),
            _ => now,
        };
        self.filtered = Some(f);
        let speed = vel.xy().norm();
        if speed > COURSE_MIN_SPEED_MPS {
            self.course = Some(vel.y.atan2(vel.x));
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
        let mut v = Vector3::new(vel.x, vel.y, 0.0);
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

#[cfg(test)]
mod tests {
    use super::super::flying_context;
    use super::*;
    use crate::navigation::NavParams;
    use crate::types::{NavState, PositionSetpoint};
    use link::geo::{Geodetic, LocalFrame};
    use nalgebra::UnitQuaternion;

    /// `f` of the context of a vehicle hovering 8 m up over the origin at `t_s`.
    fn hovering<R>(t_s: f64, f: impl FnOnce(&ModeContext<'_>) -> R) -> R {
        let nav = NavState {
            time_us: (t_s * 1e6) as u64,
            pos_ned_m: Vector3::new(0.0, 0.0, -8.0),
            vel_ned_mps: Vector3::zeros(),
            attitude: UnitQuaternion::identity(),
            rates_frd_radps: Vector3::zeros(),
        };
        let local = LocalFrame::new(Geodetic {
            lat_deg: 47.0,
            lon_deg: 8.0,
            alt_amsl_m: 400.0,
        });
        let params = NavParams::default();
        f(&flying_context(t_s, &nav, &local, &params))
    }

    fn setpoint(
        f: &mut Follow,
        t_s: f64,
        target: &FollowTarget,
        cfg: &FollowConfig,
    ) -> PositionSetpoint {
        hovering(t_s, |ctx| match f.update(ctx, Some(target), cfg) {
            ModeStep::Fly { setpoint, .. } => setpoint,
            other => panic!("{other:?}"),
        })
    }

    /// A target that sends positions only (as MAVSDK's FollowMe does), walking north and then
    /// east: its velocity is estimated from the positions, and the follow point swings from
    /// south of it to west of it.
    #[test]
    fn a_target_without_velocity_is_followed_behind_on_its_course_through_a_turn() {
        let cfg = FollowConfig {
            height_m: 8.0,
            distance_m: 5.0,
            angle_deg: 180.0,
            alt_mode: 0,
            max_vel_mps: 10.0,
            responsiveness: 0.0,
        };
        let mut f = hovering(0.0, Follow::enter);
        // North at 1 m/s for 10 s, then east at 1 m/s for 10 s; a sample every 0.5 s.
        let mut pos = Vector3::new(10.0, 0.0, 0.0);
        let mut sp = None;
        for k in 0..40 {
            let t = f64::from(k) * 0.5;
            let step = if k < 20 {
                Vector3::new(0.5, 0.0, 0.0)
            } else {
                Vector3::new(0.0, 0.5, 0.0)
            };
            pos += step;
            let target = FollowTarget {
                t_s: t,
                pos_ned_m: pos,
                vel_ned_mps: Vector3::zeros(),
            };
            sp = Some(setpoint(&mut f, t, &target, &cfg));
            if k == 19 {
                let p = sp.unwrap().pos_ned_m;
                assert!(
                    (p.xy() - (pos.xy() - Vector2::new(5.0, 0.0))).norm() < 0.3,
                    "south of it: {p}"
                );
            }
        }
        let p = sp.unwrap().pos_ned_m;
        assert!(
            (p.xy() - (pos.xy() - Vector2::new(0.0, 5.0))).norm() < 0.3,
            "west of it: {p} for {pos}"
        );
        let v = sp.unwrap().vel_ff_ned_mps;
        assert!(
            (v.xy() - Vector2::new(0.0, 1.0)).norm() < 0.05,
            "its velocity fed forward: {v}"
        );
    }
}
