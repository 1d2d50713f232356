//! AUTO.LOITER ("Hold"): hold a position at the current yaw; a reposition (DO_REPOSITION, a
//! ground station's "go to") flies there on a minimum-jerk move first, as PX4's Hold does.

use nalgebra::Vector3;

use super::{ModeContext, ModeStep};
use crate::navigation::moves::{Goto, Move};

#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Hold {
    At(Vector3<f64>),
    Reposition(Goto),
}

impl Hold {
    /// Holds where the vehicle is asked to be now (the last setpoint).
    pub fn enter(ctx: &ModeContext<'_>) -> Self {
        Self::At(ctx.hold_position())
    }

    /// Flies from the last setpoint to `to`, turning to `yaw_rad`, then holds there.
    pub fn reposition(ctx: &ModeContext<'_>, to: Vector3<f64>, yaw_rad: f64) -> Self {
        let from = ctx.hold_position();
        Self::Reposition(Goto {
            mv: Move::new(from, to, ctx.t_s, ctx.params, ctx.cruise_mps(), yaw_rad),
            radius_m: ctx.params.acceptance_radius_m,
            arrived_s: None,
        })
    }

    pub fn update(&mut self, ctx: &ModeContext<'_>) -> ModeStep {
        match self {
            Self::At(p) => ModeStep::hold(*p, ctx.current_yaw()),
            Self::Reposition(g) => {
                let sp = g.mv.setpoint(ctx.t_s);
                g.arrived(ctx.t_s, ctx.nav);
                ModeStep::fly(sp)
            }
        }
    }
}
