//! Take-off: the motors spin up on the ground for [`SPOOL_UP_S`], then the setpoint climbs on a
//! minimum-jerk profile at MPC_TKO_SPEED to the target height above home; done once the climb
//! is over and the vehicle is within 0.5 m of the target height. AUTO.TAKEOFF then holds there
//! ([`TakeoffMode`]); a mission's take-off item goes on to the next item ([`Takeoff`] alone).

use nalgebra::Vector3;

use super::{ModeContext, ModeOutput, ModeRequest, ModeStep};
use crate::navigation::moves::Move;
use crate::types::PositionSetpoint;
use crate::vehicle::Severity;

/// Seconds of motor spin-up on the ground before a take-off climb.
pub const SPOOL_UP_S: f64 = 1.0;

/// A climb to a target position.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Takeoff {
    pub spool_until_s: f64,
    pub target: Vector3<f64>,
    climb: Option<Move>,
}

impl Takeoff {
    /// Climbs to `target`; spins up first unless `in_air`.
    pub fn new(t_s: f64, target: Vector3<f64>, in_air: bool) -> Self {
        Self {
            spool_until_s: if in_air { t_s } else { t_s + SPOOL_UP_S },
            target,
            climb: None,
        }
    }

    /// A climb from where the vehicle is to `rel_alt_m` above home (or to where it is, if
    /// higher), said in a STATUSTEXT.
    pub fn to_height(ctx: &ModeContext<'_>, rel_alt_m: f64, out: &mut ModeOutput) -> Self {
        let pos = ctx.hold_position();
        let z = ctx.home_z().min(pos.z) - rel_alt_m;
        out.text(Severity::Info, format!("Taking off to {rel_alt_m:.1} m"));
        Self::new(ctx.t_s, Vector3::new(pos.x, pos.y, z), ctx.in_air)
    }

    /// The setpoint at `ctx.t_s` and whether the take-off is done.
    pub fn update(&mut self, ctx: &ModeContext<'_>) -> (PositionSetpoint, bool) {
        let (t_s, nav) = (ctx.t_s, ctx.nav);
        let yaw = ctx.current_yaw();
        if t_s < self.spool_until_s {
            let mut p = self.target;
            p.z = nav.pos_ned_m.z.max(ctx.home_z());
            return (PositionSetpoint::hold(p, yaw), false);
        }
        let target = self.target;
        let climb = *self.climb.get_or_insert_with(|| {
            let mut from = target;
            from.z = ctx
                .last_setpoint_ned_m
                .map_or(nav.pos_ned_m.z, |s| s.z)
                .max(nav.pos_ned_m.z.min(ctx.home_z()));
            let mut p = *ctx.params;
            p.max_climb_mps = p.takeoff_speed_mps;
            Move::new(from, target, t_s, &p, ctx.cruise_mps(), yaw)
        });
        let mut sp = climb.setpoint(t_s);
        sp.yaw_rad = yaw;
        let done = climb.done(t_s) && (nav.pos_ned_m.z - target.z).abs() < 0.5;
        (sp, done)
    }
}

/// AUTO.TAKEOFF: climb `rel_alt_m` above home from where the vehicle is, then Hold there.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TakeoffMode {
    climb: Takeoff,
}

impl TakeoffMode {
    pub fn enter(ctx: &ModeContext<'_>, rel_alt_m: f64, out: &mut ModeOutput) -> Self {
        Self {
            climb: Takeoff::to_height(ctx, rel_alt_m, out),
        }
    }

    /// Selected while already flying: nothing to climb, so it completes at once and holds.
    pub fn enter_in_air(ctx: &ModeContext<'_>) -> Self {
        Self {
            climb: Takeoff::new(ctx.t_s, ctx.hold_position(), true),
        }
    }

    pub fn update(&mut self, ctx: &ModeContext<'_>, out: &mut ModeOutput) -> ModeStep {
        let (sp, done) = self.climb.update(ctx);
        if done {
            out.text(Severity::Info, "Takeoff complete: holding");
            out.requests.push(ModeRequest::HoldAt(self.climb.target));
        }
        ModeStep::fly(sp)
    }
}
