//! AUTO.RTL ("Return"): climb to RTL_RETURN_ALT above home (or stay higher), fly home facing
//! the way, wait RTL_LAND_DELAY above home, land there. A mission's RETURN_TO_LAUNCH item flies
//! the same.

use nalgebra::Vector3;

use super::land::land_setpoint;
use super::{ModeContext, ModeOutput, ModeStep};
use crate::navigation::moves::Move;
use crate::types::PositionSetpoint;
use crate::vehicle::Severity;

#[derive(Debug, Clone, Copy, PartialEq)]
enum Phase {
    Climb(Move),
    Return(Move),
    Wait { since_s: f64, pos: Vector3<f64> },
    Land,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Return {
    phase: Phase,
}

impl Return {
    pub fn enter(ctx: &ModeContext<'_>, out: &mut ModeOutput) -> Self {
        let from = ctx.hold_position();
        let z = (ctx.home_z() - ctx.params.rtl_return_alt_m).min(from.z);
        let to = Vector3::new(from.x, from.y, z);
        out.text(Severity::Info, "Returning to launch");
        let climb = Move::new(
            from,
            to,
            ctx.t_s,
            ctx.params,
            ctx.cruise_mps(),
            ctx.current_yaw(),
        );
        Self {
            phase: Phase::Climb(climb),
        }
    }

    /// In the final descent.
    pub fn landing(&self) -> bool {
        self.phase == Phase::Land
    }

    pub fn update(&mut self, ctx: &ModeContext<'_>, out: &mut ModeOutput) -> ModeStep {
        let home = ctx.home.map_or(Vector3::zeros(), |h| h.ned);
        let t_s = ctx.t_s;
        let mut landed = ctx.landed;
        loop {
            match self.phase {
                Phase::Climb(mv) => {
                    if !mv.done(t_s) {
                        return ModeStep::fly(mv.setpoint(t_s));
                    }
                    let to = Vector3::new(home.x, home.y, mv.seg.to.z);
                    let d = to - mv.seg.to;
                    let yaw = if (d.x * d.x + d.y * d.y).sqrt() > 2.0 {
                        d.y.atan2(d.x)
                    } else {
                        ctx.current_yaw()
                    };
                    let back = Move::new(mv.seg.to, to, t_s, ctx.params, ctx.cruise_mps(), yaw);
                    self.phase = Phase::Return(back);
                }
                Phase::Return(mv) => {
                    if !mv.done(t_s) {
                        return ModeStep::fly(mv.setpoint(t_s));
                    }
                    self.phase = Phase::Wait {
                        since_s: t_s,
                        pos: mv.seg.to,
                    };
                }
                Phase::Wait { since_s, pos } => {
                    if t_s - since_s < ctx.params.rtl_land_delay_s {
                        return ModeStep::fly(PositionSetpoint::hold(pos, ctx.current_yaw()));
                    }
                    out.text(Severity::Info, "Landing at home");
                    self.phase = Phase::Land;
                    // The touch-down is judged from the next step on.
                    landed = false;
                }
                Phase::Land => {
                    if landed {
                        return ModeStep::Touchdown;
                    }
                    return ModeStep::Fly {
                        setpoint: land_setpoint(ctx, home, ctx.current_yaw()),
                        landing: true,
                    };
                }
            }
        }
    }
}
