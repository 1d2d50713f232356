//! AUTO.RTL ("Return"): climb to RTL_RETURN_ALT above home (or stay higher), fly home facing
//! the way, wait RTL_LAND_DELAY above home, land there. A mission's RETURN_TO_LAUNCH item flies
//! the same.

use nalgebra::Vector3;

use super::land::land_setpoint;
use super::{ModeContext, ModeOutput, ModeStep};
use crate::navigation::mission::executor::push_planned;
use crate::navigation::moves::{guidance_params, Move, PlannedMove};
use crate::navigation::planning::route::RoutePoint;
use crate::types::PositionSetpoint;
use crate::vehicle::Severity;

#[derive(Debug, Clone, PartialEq)]
enum Phase {
    Climb(Move),
    Return(Move),
    /// Home at the return altitude around known obstacles.
    ReturnPlanned(Box<PlannedMove>),
    Wait {
        since_s: f64,
        pos: Vector3<f64>,
    },
    Land,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Return {
    phase: Phase,
}

impl Return {
    pub fn enter(ctx: &ModeContext<'_>, out: &mut ModeOutput) -> Self {
        let from = ctx.hold_position();
        let mut z = (ctx.home_z() - ctx.params.rtl_return_alt_m).min(from.z);
        // In a world: no higher than its ceiling allows (or than the vehicle already is).
        if let Some(ceiling) = ctx.route.and_then(|r| r.ceiling_down_m()) {
            z = z.max(ceiling.min(from.z));
        }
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

    /// The way home around known obstacles, when the straight one meets one (`None`: fly
    /// straight; also when no way is found, said once: a return is not refused).
    fn planned(
        ctx: &ModeContext<'_>,
        from: Vector3<f64>,
        to: Vector3<f64>,
        out: &mut ModeOutput,
    ) -> Option<PlannedMove> {
        let route = ctx.route?;
        let point = RoutePoint {
            pos_ned_m: to,
            seq: None,
            acceptance_radius_m: ctx.params.acceptance_radius_m,
        };
        let guidance = guidance_params(ctx.params, ctx.cruise_mps());
        match route.route(from, &[point], &guidance) {
            Ok(r) if r.planned => {
                let mv = PlannedMove::new(from, &r, guidance)?;
                push_planned(out, None, from, &r);
                Some(mv)
            }
            Ok(_) => None,
            Err(e) => {
                out.text(
                    Severity::Critical,
                    format!("Return: no way around the obstacles ({e}); flying straight home"),
                );
                None
            }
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
            match &mut self.phase {
                Phase::Climb(mv) => {
                    let mv = *mv;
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
                    self.phase = match Self::planned(ctx, mv.seg.to, to, out) {
                        Some(p) => Phase::ReturnPlanned(Box::new(p)),
                        None => Phase::Return(Move::new(
                            mv.seg.to,
                            to,
                            t_s,
                            ctx.params,
                            ctx.cruise_mps(),
                            yaw,
                        )),
                    };
                }
                Phase::ReturnPlanned(mv) => {
                    let sp = mv.setpoint(t_s, ctx.nav, ctx.current_yaw());
                    if !mv.done() {
                        return ModeStep::fly(sp);
                    }
                    self.phase = Phase::Wait {
                        since_s: t_s,
                        pos: mv.to,
                    };
                }
                Phase::Return(mv) => {
                    let mv = *mv;
                    if !mv.done(t_s) {
                        return ModeStep::fly(mv.setpoint(t_s));
                    }
                    self.phase = Phase::Wait {
                        since_s: t_s,
                        pos: mv.seg.to,
                    };
                }
                Phase::Wait { since_s, pos } => {
                    if t_s - *since_s < ctx.params.rtl_land_delay_s {
                        return ModeStep::fly(PositionSetpoint::hold(*pos, ctx.current_yaw()));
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
