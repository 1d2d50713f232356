//! POSCTL ("Position"): fly on the sticks a ground station sends (MANUAL_CONTROL; QGC's virtual
//! joystick, MAVSDK's ManualControl), as PX4's position mode: the pitch stick is the speed
//! forward and the roll stick the speed right (up to [`MAX_SPEED_MPS`] at full deflection, in the
//! heading's frame), the throttle stick the climb (centre holds the altitude; up to
//! MPC_Z_VEL_MAX_UP, down to MPC_Z_VEL_MAX_DN), the yaw stick the yaw rate (up to
//! [`MAX_YAW_RATE_RADPS`]). Sticks inside the dead zone hold: the position where the vehicle is
//! when they come back to centre, the altitude likewise.
//!
//! It is flown by the offboard mode's per-axis law ([`super::offboard`]): a velocity where a
//! stick is deflected, a position where it is centred.

use nalgebra::Vector3;

use super::offboard::{Offboard, OffboardSetpoint, OffboardTarget};
use super::{ModeContext, ModeStep};

/// Stick positions, each -1..1 (throttle 0..1), as MANUAL_CONTROL's x, y, z, r over 1000.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sticks {
    /// Pitch stick: forward positive.
    pub forward: f64,
    /// Roll stick: right positive.
    pub right: f64,
    /// Throttle, 0..1 (0.5: centre).
    pub throttle: f64,
    /// Yaw stick: clockwise positive.
    pub yaw: f64,
}

/// Horizontal speed at full deflection, m/s (PX4's MPC_VEL_MANUAL).
pub const MAX_SPEED_MPS: f64 = 10.0;
/// Yaw rate at full deflection, rad/s (PX4's MPC_MAN_Y_MAX, 150 deg/s; the yaw setpoint's slew
/// limits it further).
pub const MAX_YAW_RATE_RADPS: f64 = 150.0 * std::f64::consts::PI / 180.0;
/// Stick dead zone, of full deflection (PX4's MPC_HOLD_DZ).
pub const DEAD_ZONE: f64 = 0.1;

impl Sticks {
    pub const CENTRED: Self = Self {
        forward: 0.0,
        right: 0.0,
        throttle: 0.5,
        yaw: 0.0,
    };

    /// The climb the throttle asks for, m/s up (0 inside the dead zone).
    pub fn climb_mps(&self, max_up: f64, max_down: f64) -> f64 {
        let s = (self.throttle - 0.5) * 2.0;
        let d = dead_zone(s);
        if d >= 0.0 {
            d * max_up
        } else {
            d * max_down
        }
    }

    /// Whether this asks an armed vehicle on the ground to climb.
    pub fn wants_air(&self) -> bool {
        dead_zone((self.throttle - 0.5) * 2.0) > 0.1
    }
}

/// `s` with the dead zone taken out and the rest rescaled to full deflection.
fn dead_zone(s: f64) -> f64 {
    let s = s.clamp(-1.0, 1.0);
    if s.abs() <= DEAD_ZONE {
        0.0
    } else {
        s.signum() * (s.abs() - DEAD_ZONE) / (1.0 - DEAD_ZONE)
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct PositionMode {
    inner: Offboard,
    /// Where the horizontal sticks came back to centre (held), and the altitude likewise.
    hold_xy: Option<(f64, f64)>,
    hold_z: Option<f64>,
}

impl PositionMode {
    pub fn enter(ctx: &ModeContext<'_>) -> Self {
        let p = ctx.hold_position();
        Self {
            inner: Offboard::enter(ctx),
            hold_xy: Some((p.x, p.y)),
            hold_z: Some(p.z),
        }
    }

    pub fn update(&mut self, ctx: &ModeContext<'_>, sticks: &Sticks) -> ModeStep {
        let heading = ctx.nav.attitude.euler_angles().2;
        let (c, s) = (heading.cos(), heading.sin());
        let fwd = dead_zone(sticks.forward) * MAX_SPEED_MPS;
        let right = dead_zone(sticks.right) * MAX_SPEED_MPS;
        let nan = f64::NAN;
        let mut t = OffboardTarget {
            pos_ned_m: Vector3::repeat(nan),
            vel_ned_mps: Vector3::repeat(nan),
            acc_ned_mps2: Vector3::repeat(nan),
            yaw_rad: nan,
            yaw_rate_radps: dead_zone(sticks.yaw) * MAX_YAW_RATE_RADPS,
        };
        if fwd == 0.0 && right == 0.0 {
            let (x, y) = *self
                .hold_xy
                .get_or_insert((ctx.nav.pos_ned_m.x, ctx.nav.pos_ned_m.y));
            t.pos_ned_m.x = x;
            t.pos_ned_m.y = y;
        } else {
            self.hold_xy = None;
            t.vel_ned_mps.x = c * fwd - s * right;
            t.vel_ned_mps.y = s * fwd + c * right;
        }
        let climb = sticks.climb_mps(ctx.params.max_climb_mps, ctx.params.max_descent_mps);
        if climb == 0.0 {
            t.pos_ned_m.z = *self.hold_z.get_or_insert(ctx.nav.pos_ned_m.z);
        } else {
            self.hold_z = None;
            t.vel_ned_mps.z = -climb;
        }
        self.inner.update(ctx, &OffboardSetpoint::Target(t))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_dead_zone_holds_and_the_rest_scales_to_full_deflection() {
        assert_eq!(dead_zone(0.05), 0.0);
        assert_eq!(dead_zone(-0.1), 0.0);
        assert!((dead_zone(1.0) - 1.0).abs() < 1e-12);
        assert!((dead_zone(-0.55) + 0.5).abs() < 1e-12);
        let centred = Sticks::CENTRED;
        assert_eq!(centred.climb_mps(3.0, 1.5), 0.0);
        assert!(!centred.wants_air());
        let full_up = Sticks {
            throttle: 1.0,
            ..centred
        };
        assert!((full_up.climb_mps(3.0, 1.5) - 3.0).abs() < 1e-12);
        assert!(full_up.wants_air());
        let full_down = Sticks {
            throttle: 0.0,
            ..centred
        };
        assert!((full_down.climb_mps(3.0, 1.5) + 1.5).abs() < 1e-12);
    }
}
