//! AUTO.LAND: descend at MPC_LAND_SPEED (faster, up to MPC_Z_VEL_MAX_DN, above
//! [`LAND_SLOW_HEIGHT_M`]) over a fixed horizontal position until the land detector confirms
//! touch-down.

use nalgebra::Vector3;

use super::{ModeContext, ModeStep};
use crate::types::PositionSetpoint;

/// Below this height above home a landing descends at MPC_LAND_SPEED; above, faster.
pub const LAND_SLOW_HEIGHT_M: f64 = 4.0;

/// The descent setpoint over `p` (north, east; its height is ignored).
pub fn land_setpoint(ctx: &ModeContext<'_>, p: Vector3<f64>, yaw: f64) -> PositionSetpoint {
    let nav = ctx.nav;
    let height = ctx.home_z() - nav.pos_ned_m.z;
    let speed = if height > LAND_SLOW_HEIGHT_M {
        ctx.params.max_descent_mps.max(ctx.params.land_speed_mps)
    } else {
        ctx.params.land_speed_mps
    };
    let mut sp = PositionSetpoint::hold(Vector3::new(p.x, p.y, nav.pos_ned_m.z), yaw);
    sp.climb_override_mps = Some(speed);
    sp
}

/// Landing over a position, or (no position estimate) straight down wherever the vehicle is.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Land {
    /// `None`: PX4's Descend, the position-loss failsafe's landing. The horizontal setpoint
    /// follows the estimate, so only its velocity is held at zero (drift-limited by the
    /// drag and magnetometer fusion), and the height comes from the barometer.
    over: Option<Vector3<f64>>,
}

impl Land {
    /// Lands below where the vehicle is asked to be now.
    pub fn enter(ctx: &ModeContext<'_>) -> Self {
        Self {
            over: Some(ctx.hold_position()),
        }
    }

    /// Lands below where the estimate is now. After a position-estimate reset (GPS back after
    /// dead reckoning) the last setpoint is where the old estimate was, metres from the
    /// vehicle: landing there would race the descent sideways to it.
    pub fn here(ctx: &ModeContext<'_>) -> Self {
        Self {
            over: Some(ctx.nav.pos_ned_m),
        }
    }

    /// Descends without a position to hold.
    pub fn descend() -> Self {
        Self { over: None }
    }

    /// PX4's Descend (no horizontal position held).
    pub fn is_descend(&self) -> bool {
        self.over.is_none()
    }

    pub fn update(&mut self, ctx: &ModeContext<'_>) -> ModeStep {
        if ctx.landed {
            return ModeStep::Touchdown;
        }
        let over = self.over.unwrap_or(ctx.nav.pos_ned_m);
        ModeStep::Fly {
            setpoint: land_setpoint(ctx, over, ctx.current_yaw()),
            landing: true,
        }
    }
}
