//! AUTO.LOITER ("Hold"): hold a position at the current yaw; a reposition (DO_REPOSITION, a
//! ground station's "go to") flies there on a minimum-jerk move first, as PX4's Hold does.

use nalgebra::Vector3;

use super::{ModeContext, ModeOutput, ModeStep};
use crate::navigation::mission::executor::push_planned;
use crate::navigation::moves::{guidance_params, Goto, Move, PlannedMove};
use crate::navigation::planning::route::RoutePoint;
use crate::vehicle::Severity;

#[derive(Debug, Clone, PartialEq)]
pub enum Hold {
    At(Vector3<f64>),
    Reposition(Goto),
    /// A reposition planned around known obstacles, then a hold at its end (turned to the
    /// yaw asked for).
    Planned(Box<PlannedMove>, f64),
}

impl Hold {
    /// Holds where the vehicle is asked to be now (the last setpoint).
    pub fn enter(ctx: &ModeContext<'_>) -> Self {
        Self::At(ctx.hold_position())
    }

    /// Flies from the last setpoint to `to`, turning to `yaw_rad`, then holds there; around
    /// known obstacles when the straight move would meet one. `Err`: there is no way (the
    /// vehicle keeps what it was doing).
    pub fn reposition(
        ctx: &ModeContext<'_>,
        to: Vector3<f64>,
        yaw_rad: f64,
        out: &mut ModeOutput,
    ) -> Result<Self, String> {
        let from = ctx.hold_position();
        if let Some(route) = ctx.route {
            let point = RoutePoint {
                pos_ned_m: to,
                seq: None,
                acceptance_radius_m: ctx.params.acceptance_radius_m,
            };
            let guidance = guidance_params(ctx.params, ctx.cruise_mps());
            let r = route
                .route(from, &[point], &guidance)
                .map_err(|e| format!("no way around the obstacles: {e}"))?;
            if r.planned {
                if let Some(mv) = PlannedMove::new(from, &r, guidance) {
                    push_planned(out, None, from, &r);
                    out.text(
                        Severity::Info,
                        format!(
                            "Reposition planned around obstacles: {} points, {:.1} m",
                            r.points.len(),
                            r.length_m
                        ),
                    );
                    return Ok(Self::Planned(Box::new(mv), yaw_rad));
                }
            }
        }
        Ok(Self::straight(ctx, from, to, yaw_rad))
    }

    fn straight(ctx: &ModeContext<'_>, from: Vector3<f64>, to: Vector3<f64>, yaw_rad: f64) -> Self {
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
            Self::Planned(mv, yaw) => {
                let sp = mv.setpoint(ctx.t_s, ctx.nav, *yaw);
                if mv.done() {
                    *self = Self::At(mv.to);
                }
                ModeStep::fly(sp)
            }
        }
    }
}
