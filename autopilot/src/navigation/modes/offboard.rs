//! OFFBOARD: fly the setpoints a companion computer (or MAVSDK's Offboard plugin) streams, as
//! PX4's offboard mode does: per axis, a position (with the velocity and acceleration given as
//! feed-forward), else a velocity, else an acceleration; an axis given nothing holds where it
//! was. Yaw follows the yaw given, else turns at the yaw rate given, else stays.
//!
//! A velocity-only axis is flown as PX4 flies it: no position is held (the position setpoint is
//! the estimate itself), the velocity is the setpoint; an acceleration-only axis is flown on
//! the acceleration alone, with no velocity loop or integrator on it
//! ([`PositionSetpoint::acceleration_only`]). The commander decodes the frames ([`crate::vehicle::OffboardFrame`])
//! into the local NED [`OffboardTarget`] when a setpoint arrives, and watches the stream.

use link::geo::wrap_pi;
use nalgebra::Vector3;

use super::{ModeContext, ModeStep};
use crate::types::PositionSetpoint;
use crate::vehicle::OffboardAttitude;

/// What the companion streams: positions, velocities and accelerations, or an attitude (or
/// body rates) with a thrust.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum OffboardSetpoint {
    Target(OffboardTarget),
    Attitude(OffboardAttitude),
}

/// An attitude setpoint with at least this thrust (of the rotors' maximum) takes an armed
/// vehicle off the ground.
pub const ATTITUDE_LIFT_OFF_THRUST: f64 = 0.1;

impl OffboardSetpoint {
    /// Whether this asks an armed vehicle on the ground at `home_z` (down, m) to fly.
    pub fn wants_air(&self, home_z: f64) -> bool {
        match self {
            Self::Target(t) => t.wants_air(home_z),
            Self::Attitude(a) => a.thrust >= ATTITUDE_LIFT_OFF_THRUST,
        }
    }
}

/// A setpoint in the local NED frame, m, m/s, m/s^2: NaN components are not controlled.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OffboardTarget {
    pub pos_ned_m: Vector3<f64>,
    pub vel_ned_mps: Vector3<f64>,
    pub acc_ned_mps2: Vector3<f64>,
    /// NaN: not controlled.
    pub yaw_rad: f64,
    /// NaN: not controlled.
    pub yaw_rate_radps: f64,
}

impl OffboardTarget {
    /// Whether this setpoint asks the vehicle off the ground at `home_z` (down, m): a position
    /// more than [`LIFT_OFF_M`] above it, or a climb.
    pub fn wants_air(&self, home_z: f64) -> bool {
        let z = self.pos_ned_m.z;
        if z.is_finite() {
            return z < home_z - LIFT_OFF_M;
        }
        let vz = self.vel_ned_mps.z;
        if vz.is_finite() {
            return vz < -0.1;
        }
        self.acc_ned_mps2.z < -0.1
    }

    /// Whether this setpoint puts the vehicle on the ground at `home_z`: a position at or below
    /// [`GROUND_M`] above it, or a descent (the land detector then decides the touch-down).
    pub fn wants_ground(&self, home_z: f64) -> bool {
        let z = self.pos_ned_m.z;
        if z.is_finite() {
            return z > home_z - GROUND_M;
        }
        let vz = self.vel_ned_mps.z;
        vz.is_finite() && vz > 0.05
    }
}

/// A position setpoint this far above home takes an armed vehicle off the ground, m.
pub const LIFT_OFF_M: f64 = 0.3;
/// A position setpoint within this of home's altitude is a landing, m.
pub const GROUND_M: f64 = 0.1;

#[derive(Debug, Clone, PartialEq)]
pub struct Offboard {
    /// Where an axis with nothing to fly holds (the last position flown on it).
    hold: Vector3<f64>,
    yaw: f64,
    t_s: f64,
}

impl Offboard {
    pub fn enter(ctx: &ModeContext<'_>) -> Self {
        Self {
            hold: ctx.hold_position(),
            yaw: ctx.current_yaw(),
            t_s: ctx.t_s,
        }
    }

    /// What to fly for `sp` now: an attitude setpoint as it is (the position and yaw flown
    /// since are where the vehicle is, for a later position setpoint or a switch to Hold).
    pub fn update(&mut self, ctx: &ModeContext<'_>, sp: &OffboardSetpoint) -> ModeStep {
        match sp {
            OffboardSetpoint::Target(t) => self.update_target(ctx, t),
            OffboardSetpoint::Attitude(a) => {
                self.t_s = ctx.t_s;
                self.hold = ctx.nav.pos_ned_m;
                self.yaw = ctx.nav.attitude.euler_angles().2;
                ModeStep::Attitude {
                    setpoint: *a,
                    landing: false,
                }
            }
        }
    }

    /// The setpoint for `target` now (`landing`: the target is on the ground near home, so the
    /// land detector runs; a touch-down it confirms ends the flight).
    fn update_target(&mut self, ctx: &ModeContext<'_>, target: &OffboardTarget) -> ModeStep {
        let dt = (ctx.t_s - self.t_s).clamp(0.0, 0.1);
        self.t_s = ctx.t_s;
        let landing = target.wants_ground(ctx.home_z()) && ctx.above_ground_m() < 1.0;
        if landing && ctx.landed {
            return ModeStep::Touchdown;
        }
        let mut sp = PositionSetpoint::hold(self.hold, self.yaw);
        for i in 0..3 {
            let (p, v, a) = (
                target.pos_ned_m[i],
                target.vel_ned_mps[i],
                target.acc_ned_mps2[i],
            );
            let or0 = |x: f64| if x.is_finite() { x } else { 0.0 };
            if p.is_finite() {
                sp.pos_ned_m[i] = p;
                sp.vel_ff_ned_mps[i] = or0(v);
                sp.acc_ff_ned_mps2[i] = or0(a);
            } else if v.is_finite() {
                sp.pos_ned_m[i] = ctx.nav.pos_ned_m[i];
                sp.vel_ff_ned_mps[i] = v;
                sp.acc_ff_ned_mps2[i] = or0(a);
            } else if a.is_finite() {
                sp.pos_ned_m[i] = ctx.nav.pos_ned_m[i];
                sp.vel_ff_ned_mps[i] = ctx.nav.vel_ned_mps[i];
                sp.acc_ff_ned_mps2[i] = a;
                sp.acceleration_only[i] = true;
            }
            self.hold[i] = sp.pos_ned_m[i];
        }
        if target.yaw_rad.is_finite() {
            self.yaw = target.yaw_rad;
        } else if target.yaw_rate_radps.is_finite() {
            // From the slewed yaw setpoint, so that a rate faster than the slew does not run
            // away from the vehicle.
            self.yaw = wrap_pi(ctx.current_yaw() + target.yaw_rate_radps * dt);
        }
        sp.yaw_rad = self.yaw;
        ModeStep::Fly {
            setpoint: sp,
            landing,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::navigation::NavParams;
    use crate::types::NavState;
    use link::geo::{Geodetic, LocalFrame};
    use nalgebra::UnitQuaternion;

    fn nav(p: Vector3<f64>, v: Vector3<f64>) -> NavState {
        NavState {
            time_us: 0,
            pos_ned_m: p,
            vel_ned_mps: v,
            attitude: UnitQuaternion::identity(),
            rates_frd_radps: Vector3::zeros(),
        }
    }

    fn target() -> OffboardTarget {
        let nan = Vector3::repeat(f64::NAN);
        OffboardTarget {
            pos_ned_m: nan,
            vel_ned_mps: nan,
            acc_ned_mps2: nan,
            yaw_rad: f64::NAN,
            yaw_rate_radps: f64::NAN,
        }
    }

    fn step(o: &mut Offboard, n: &NavState, t: f64, tg: &OffboardTarget) -> PositionSetpoint {
        let local = LocalFrame::new(Geodetic {
            lat_deg: 47.0,
            lon_deg: 8.0,
            alt_amsl_m: 400.0,
        });
        let params = NavParams::default();
        let ctx = ModeContext {
            t_s: t,
            nav: n,
            local: &local,
            home: None,
            params: &params,
            cruise_override: None,
            last_setpoint_ned_m: Some(o.hold),
            yaw_sp_rad: Some(o.yaw),
            landed: false,
            in_air: true,
            route: None,
            explore: None,
        };
        match o.update(&ctx, &OffboardSetpoint::Target(*tg)) {
            ModeStep::Fly { setpoint, .. } => setpoint,
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn each_axis_flies_position_else_velocity_else_acceleration_else_holds() {
        let mut o = Offboard {
            hold: Vector3::new(1.0, 2.0, -5.0),
            yaw: 0.3,
            t_s: 0.0,
        };
        let n = nav(Vector3::new(1.5, 2.5, -4.0), Vector3::new(0.4, 0.0, 0.1));
        let mut tg = target();
        tg.pos_ned_m.x = 10.0;
        tg.vel_ned_mps.x = 1.0; // feed-forward with the position
        tg.vel_ned_mps.y = -2.0;
        tg.acc_ned_mps2.y = 0.5;
        let sp = step(&mut o, &n, 0.02, &tg);
        assert_eq!(sp.pos_ned_m, Vector3::new(10.0, 2.5, -5.0));
        assert_eq!(sp.vel_ff_ned_mps, Vector3::new(1.0, -2.0, 0.0));
        assert_eq!(sp.acc_ff_ned_mps2, Vector3::new(0.0, 0.5, 0.0));
        assert_eq!(sp.yaw_rad, 0.3, "no yaw given: the yaw stays");
        // Acceleration alone flies no position or velocity error.
        let mut tg = target();
        tg.acc_ned_mps2.z = -1.0;
        let sp = step(&mut o, &n, 0.04, &tg);
        assert_eq!(sp.pos_ned_m.z, n.pos_ned_m.z);
        assert_eq!(sp.vel_ff_ned_mps.z, n.vel_ned_mps.z);
        assert_eq!(sp.acc_ff_ned_mps2.z, -1.0);
        assert_eq!(sp.acceleration_only, [false, false, true]);
        // The axes left with nothing hold the last position flown on them.
        assert_eq!(sp.pos_ned_m.x, 10.0);
        assert_eq!(sp.pos_ned_m.y, 2.5);
    }

    #[test]
    fn yaw_follows_the_yaw_else_turns_at_the_yaw_rate() {
        let mut o = Offboard {
            hold: Vector3::zeros(),
            yaw: 3.1,
            t_s: 0.0,
        };
        let n = nav(Vector3::zeros(), Vector3::zeros());
        let mut tg = target();
        tg.yaw_rate_radps = 1.0;
        let sp = step(&mut o, &n, 0.1, &tg);
        assert!((sp.yaw_rad - wrap_pi(3.2)).abs() < 1e-12, "wraps past pi");
        tg.yaw_rad = 0.5;
        assert_eq!(step(&mut o, &n, 0.2, &tg).yaw_rad, 0.5);
    }

    #[test]
    fn lift_off_and_ground_are_told_from_the_vertical_setpoint() {
        let mut tg = target();
        tg.pos_ned_m.z = -5.0;
        assert!(tg.wants_air(0.0) && !tg.wants_ground(0.0));
        tg.pos_ned_m.z = 0.0;
        assert!(!tg.wants_air(0.0) && tg.wants_ground(0.0));
        tg.pos_ned_m.z = f64::NAN;
        tg.vel_ned_mps.z = -0.5;
        assert!(tg.wants_air(0.0) && !tg.wants_ground(0.0));
        tg.vel_ned_mps.z = 0.5;
        assert!(!tg.wants_air(0.0) && tg.wants_ground(0.0));
        assert!(!target().wants_air(0.0) && !target().wants_ground(0.0));
    }
}
