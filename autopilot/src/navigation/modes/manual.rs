//! The modes flown on the sticks a ground station sends (MANUAL_CONTROL; QGC's virtual
//! joystick, MAVSDK's ManualControl), as PX4 flies them on a multicopter:
//!
//! * **POSCTL** ("Position"): the pitch stick is the speed forward and the roll stick the speed
//!   right (up to [`MAX_SPEED_MPS`] at full deflection, in the heading's frame); centred, the
//!   position where the vehicle is when they come back is held.
//! * **ALTCTL** ("Altitude"): the pitch and roll sticks tilt the vehicle (full deflection
//!   MPC_MAN_TILT_MAX; PX4's StickTiltXY: a horizontal acceleration `tan(tilt) g` in the
//!   heading's frame, with no position or velocity loop, so a vehicle with centred sticks is
//!   level and drifts with the wind).
//! * **STABILIZED** and **MANUAL** (the same on a multicopter): the sticks tilt the vehicle as
//!   in ALTCTL, but the throttle is the thrust itself (PX4's MPC_THR_CURVE 0: bottom
//!   MPC_MANTHR_MIN, centre the hover thrust, top the thrust ceiling, MC_TWR_MAX times the
//!   weight) and nothing holds the altitude.
//! * **ACRO**: the sticks are body rates (MC_ACRO_R_MAX, MC_ACRO_P_MAX, MC_ACRO_Y_MAX at full
//!   deflection, through PX4's super-expo curve, MC_ACRO_EXPO and MC_ACRO_SUPEXPO), the
//!   throttle the thrust as in STABILIZED; nothing levels the vehicle.
//!
//! In POSCTL and ALTCTL the throttle stick is the climb (centre holds the altitude; up to
//! MPC_Z_VEL_MAX_UP, down to MPC_Z_VEL_MAX_DN); in every mode but ACRO the yaw stick is the yaw
//! rate (up to MPC_MAN_Y_MAX). Sticks inside the dead zone (PX4's MPC_HOLD_DZ) hold. POSCTL and
//! ALTCTL are flown by the offboard mode's per-axis law ([`super::offboard`]); the others send
//! their attitude or rates and thrust past the position loops.

use link::geo::wrap_pi;
use link::GRAVITY_MPS2;
use nalgebra::{UnitQuaternion, Vector3};

use super::offboard::{Offboard, OffboardSetpoint, OffboardTarget};
use super::{ModeContext, ModeStep};
use crate::vehicle::{FlightMode, OffboardAttitude};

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

/// Horizontal speed at full deflection in POSCTL, m/s (PX4's MPC_VEL_MANUAL).
pub const MAX_SPEED_MPS: f64 = 10.0;
/// Stick dead zone, of full deflection (PX4's MPC_HOLD_DZ).
pub const DEAD_ZONE: f64 = 0.1;

impl Sticks {
    pub const CENTRED: Self = Self {
        forward: 0.0,
        right: 0.0,
        throttle: 0.5,
        yaw: 0.0,
    };

    /// The throttle as a stick, -1..1 (0: centre), dead zone taken out.
    fn throttle_stick(&self) -> f64 {
        dead_zone((self.throttle - 0.5) * 2.0)
    }

    /// The climb the throttle asks for, m/s up (0 inside the dead zone).
    pub fn climb_mps(&self, max_up: f64, max_down: f64) -> f64 {
        let d = self.throttle_stick();
        if d >= 0.0 {
            d * max_up
        } else {
            d * max_down
        }
    }

    /// Whether this asks an armed vehicle on the ground to climb.
    pub fn wants_air(&self) -> bool {
        self.throttle_stick() > 0.1
    }

    /// The pitch and roll sticks as (forward, right), at most unit length (PX4's
    /// limitStickUnitLengthXY: full deflection diagonally tilts no further than along an axis).
    fn tilt_xy(&self) -> (f64, f64) {
        let (f, r) = (self.forward.clamp(-1.0, 1.0), self.right.clamp(-1.0, 1.0));
        let n = f.hypot(r);
        if n > 1.0 {
            (f / n, r / n)
        } else {
            (f, r)
        }
    }

    /// The thrust the throttle is in STABILIZED and ACRO, of the thrust ceiling: PX4's
    /// MPC_THR_CURVE 0, linear from `min` at the bottom to `hover` at the centre and on to 1
    /// (the ceiling, PX4's MPC_THR_MAX) at the top.
    pub fn thrust(&self, min: f64, hover: f64) -> f64 {
        let t = self.throttle.clamp(0.0, 1.0);
        if t <= 0.5 {
            min + (hover - min) * t / 0.5
        } else {
            hover + (1.0 - hover) * (t - 0.5) / 0.5
        }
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

/// PX4's stick curve (`math::superexpo`): the expo `(1 - e) x + e x^3` blends linear and
/// cubic, the super-expo `(1 - g) / (1 - g |x|)` softens the centre further; full deflection
/// stays full.
fn superexpo(x: f64, e: f64, g: f64) -> f64 {
    let x = x.clamp(-1.0, 1.0);
    let e = e.clamp(0.0, 1.0);
    let g = g.clamp(0.0, 0.99);
    ((1.0 - e) * x + e * x * x * x) * (1.0 - g) / (1.0 - x.abs() * g)
}

/// One of the stick modes, flying.
#[derive(Debug, Clone, PartialEq)]
pub struct ManualMode {
    mode: FlightMode,
    inner: Offboard,
    /// Where the horizontal sticks came back to centre (held), and the altitude likewise.
    hold_xy: Option<(f64, f64)>,
    hold_z: Option<f64>,
    /// STABILIZED and MANUAL: the yaw the yaw stick has turned to, and when, s.
    yaw: f64,
    t_s: f64,
}

impl ManualMode {
    /// Enters `mode`, which must be one of [`FlightMode::on_sticks`].
    pub fn enter(ctx: &ModeContext<'_>, mode: FlightMode) -> Self {
        debug_assert!(mode.on_sticks(), "{mode} is not flown on the sticks");
        let p = ctx.hold_position();
        Self {
            mode,
            inner: Offboard::enter(ctx),
            hold_xy: Some((p.x, p.y)),
            hold_z: Some(p.z),
            yaw: ctx.nav.attitude.euler_angles().2,
            t_s: ctx.t_s,
        }
    }

    pub fn flight_mode(&self) -> FlightMode {
        self.mode
    }

    pub fn update(&mut self, ctx: &ModeContext<'_>, sticks: &Sticks) -> ModeStep {
        let dt = (ctx.t_s - self.t_s).clamp(0.0, 0.1);
        self.t_s = ctx.t_s;
        let yaw_rate = dead_zone(sticks.yaw) * ctx.params.manual_yaw_rate_max_degps.to_radians();
        match self.mode {
            FlightMode::Position | FlightMode::Altitude => {
                let t = self.target(ctx, sticks, yaw_rate);
                self.yaw = ctx.nav.attitude.euler_angles().2;
                self.inner.update(ctx, &OffboardSetpoint::Target(t))
            }
            FlightMode::Acro => {
                let p = ctx.params;
                let r = p.acro_rate_max_degps.map(f64::to_radians);
                let (e, g) = (p.acro_expo, p.acro_superexpo);
                let setpoint = OffboardAttitude {
                    attitude: None,
                    body_rates_radps: Vector3::new(
                        superexpo(sticks.right, e[0], g[0]) * r[0],
                        -superexpo(sticks.forward, e[0], g[0]) * r[1],
                        superexpo(sticks.yaw, e[1], g[1]) * r[2],
                    ),
                    thrust: sticks.thrust(p.manual_thrust_min, p.hover_thrust) * p.ceiling_thrust,
                };
                self.attitude_step(ctx, sticks, setpoint)
            }
            _ => {
                // STABILIZED, MANUAL: PX4's manual attitude (mc_att_control): the tilt is an
                // axis-angle about the body's x (roll stick) and y (pitch stick, forward is
                // nose down), under the yaw the yaw stick turns.
                self.yaw = wrap_pi(self.yaw + yaw_rate * dt);
                let (fwd, right) = sticks.tilt_xy();
                let tilt = ctx.params.manual_tilt_max_deg.to_radians();
                let q = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), self.yaw)
                    * UnitQuaternion::from_scaled_axis(Vector3::new(right, -fwd, 0.0) * tilt);
                let p = ctx.params;
                let setpoint = OffboardAttitude {
                    attitude: Some(q),
                    body_rates_radps: Vector3::repeat(f64::NAN),
                    thrust: sticks.thrust(p.manual_thrust_min, p.hover_thrust) * p.ceiling_thrust,
                };
                self.attitude_step(ctx, sticks, setpoint)
            }
        }
    }

    /// An attitude or rate step; with the throttle below centre near the ground the land
    /// detector runs, and the touch-down it confirms ends the flight.
    fn attitude_step(
        &mut self,
        ctx: &ModeContext<'_>,
        sticks: &Sticks,
        setpoint: OffboardAttitude,
    ) -> ModeStep {
        let landing = sticks.throttle_stick() < 0.0 && ctx.above_ground_m() < 1.0;
        if landing && ctx.landed {
            return ModeStep::Touchdown;
        }
        ModeStep::Attitude { setpoint, landing }
    }

    /// POSCTL's and ALTCTL's per-axis target.
    fn target(&mut self, ctx: &ModeContext<'_>, sticks: &Sticks, yaw_rate: f64) -> OffboardTarget {
        let heading = ctx.nav.attitude.euler_angles().2;
        let (c, s) = (heading.cos(), heading.sin());
        let nan = f64::NAN;
        let mut t = OffboardTarget {
            pos_ned_m: Vector3::repeat(nan),
            vel_ned_mps: Vector3::repeat(nan),
            acc_ned_mps2: Vector3::repeat(nan),
            yaw_rad: nan,
            yaw_rate_radps: yaw_rate,
        };
        if self.mode == FlightMode::Altitude {
            let (fwd, right) = sticks.tilt_xy();
            let a = ctx.params.manual_tilt_max_deg.to_radians().tan() * GRAVITY_MPS2;
            t.acc_ned_mps2.x = a * (c * fwd - s * right);
            t.acc_ned_mps2.y = a * (s * fwd + c * right);
        } else {
            let fwd = dead_zone(sticks.forward) * MAX_SPEED_MPS;
            let right = dead_zone(sticks.right) * MAX_SPEED_MPS;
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
        }
        let climb = sticks.climb_mps(ctx.params.max_climb_mps, ctx.params.max_descent_mps);
        if climb == 0.0 {
            t.pos_ned_m.z = *self.hold_z.get_or_insert(ctx.nav.pos_ned_m.z);
        } else {
            self.hold_z = None;
            t.vel_ned_mps.z = -climb;
        }
        t
    }
}

#[cfg(test)]
mod tests {
    use super::super::flying_context;
    use super::*;
    use crate::navigation::NavParams;
    use crate::types::NavState;
    use link::geo::{Geodetic, LocalFrame};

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

    #[test]
    fn the_throttle_curve_puts_the_hover_thrust_at_the_centre() {
        let at = |throttle| {
            Sticks {
                throttle,
                ..Sticks::CENTRED
            }
            .thrust(0.08, 0.4)
        };
        assert!((at(0.0) - 0.08).abs() < 1e-12);
        assert!((at(0.25) - 0.24).abs() < 1e-12);
        assert!((at(0.5) - 0.4).abs() < 1e-12);
        assert!((at(1.0) - 1.0).abs() < 1e-12);
        assert!((at(2.0) - 1.0).abs() < 1e-12, "clamped");
    }

    /// A mode flown from a vehicle 10 m up, heading east, entered at the first step.
    struct Rig {
        mode: FlightMode,
        m: Option<ManualMode>,
        nav: NavState,
    }

    fn flying(mode: FlightMode) -> Rig {
        let nav = NavState {
            time_us: 0,
            pos_ned_m: Vector3::new(3.0, 4.0, -10.0),
            vel_ned_mps: Vector3::new(1.0, -0.5, 0.0),
            attitude: UnitQuaternion::from_euler_angles(0.0, 0.0, std::f64::consts::FRAC_PI_2),
            rates_frd_radps: Vector3::zeros(),
        };
        let mut r = Rig { mode, m: None, nav };
        step(&mut r, 0.0, &Sticks::CENTRED);
        r
    }

    fn step(r: &mut Rig, t_s: f64, sticks: &Sticks) -> ModeStep {
        let local = LocalFrame::new(Geodetic {
            lat_deg: 47.0,
            lon_deg: 8.0,
            alt_amsl_m: 400.0,
        });
        let params = NavParams::default();
        let ctx = flying_context(t_s, &r.nav, &local, &params);
        let mode = r.mode;
        r.m.get_or_insert_with(|| ManualMode::enter(&ctx, mode))
            .update(&ctx, sticks)
    }

    /// ALTCTL: the sticks are a horizontal acceleration in the heading's frame with no
    /// position or velocity loop; the throttle's centre holds the altitude.
    #[test]
    fn altitude_mode_tilts_on_the_sticks_and_holds_the_altitude() {
        let mut m = flying(FlightMode::Altitude);
        let sticks = Sticks {
            forward: 1.0,
            ..Sticks::CENTRED
        };
        let ModeStep::Fly { setpoint: sp, .. } = step(&mut m, 0.02, &sticks) else {
            panic!("ALTCTL flies a setpoint");
        };
        let a = 35f64.to_radians().tan() * GRAVITY_MPS2;
        // Forward while heading east: east.
        assert!(sp.acc_ff_ned_mps2.x.abs() < 1e-9 && (sp.acc_ff_ned_mps2.y - a).abs() < 1e-9);
        assert_eq!(sp.acceleration_only, [true, true, false]);
        assert_eq!(sp.pos_ned_m.z, -10.0, "centred throttle: the altitude held");
        // Centred sticks: no horizontal acceleration, still no position held.
        let ModeStep::Fly { setpoint: sp, .. } = step(&mut m, 0.04, &Sticks::CENTRED) else {
            panic!("ALTCTL flies a setpoint");
        };
        assert_eq!(sp.acc_ff_ned_mps2.xy(), nalgebra::Vector2::zeros());
        assert_eq!(sp.acceleration_only, [true, true, false]);
        // Diagonal full deflection tilts no further than along an axis.
        let diagonal = Sticks {
            forward: 1.0,
            right: 1.0,
            ..Sticks::CENTRED
        };
        let ModeStep::Fly { setpoint: sp, .. } = step(&mut m, 0.06, &diagonal) else {
            panic!("ALTCTL flies a setpoint");
        };
        assert!((sp.acc_ff_ned_mps2.xy().norm() - a).abs() < 1e-9);
    }

    /// STABILIZED: the attitude from the sticks (roll right, nose down forward, under the
    /// heading), the thrust from the throttle.
    #[test]
    fn stabilized_flies_the_sticks_attitude_and_the_throttle_thrust() {
        let mut m = flying(FlightMode::Stabilized);
        let sticks = Sticks {
            right: 0.5,
            throttle: 0.75,
            ..Sticks::CENTRED
        };
        let ModeStep::Attitude { setpoint, landing } = step(&mut m, 0.02, &sticks) else {
            panic!("STABILIZED flies an attitude");
        };
        assert!(!landing);
        let (roll, pitch, yaw) = setpoint.attitude.unwrap().euler_angles();
        assert!(
            (roll - 17.5f64.to_radians()).abs() < 1e-9,
            "half deflection: {roll}"
        );
        assert!(pitch.abs() < 1e-9);
        assert!(
            (yaw - std::f64::consts::FRAC_PI_2).abs() < 1e-9,
            "the heading kept"
        );
        let p = NavParams::default();
        let expected = p.hover_thrust + (1.0 - p.hover_thrust) * 0.5;
        assert!((setpoint.thrust - expected).abs() < 1e-12);
        let forward = Sticks {
            forward: 1.0,
            yaw: 1.0,
            ..Sticks::CENTRED
        };
        let ModeStep::Attitude { setpoint, .. } = step(&mut m, 0.12, &forward) else {
            panic!("STABILIZED flies an attitude");
        };
        let (_, pitch, yaw) = setpoint.attitude.unwrap().euler_angles();
        assert!(
            (pitch + 35f64.to_radians()).abs() < 1e-6,
            "nose down: {pitch}"
        );
        let turned = 150f64.to_radians() * 0.1;
        assert!(
            (yaw - std::f64::consts::FRAC_PI_2 - turned).abs() < 1e-6,
            "{yaw}"
        );
    }

    /// The stick curve is odd, rising, full at full deflection, linear with no expo.
    #[test]
    fn the_superexpo_curve_keeps_full_deflection_and_softens_the_centre() {
        for (e, g) in [(0.0, 0.0), (0.69, 0.7), (1.0, 0.95), (0.3, 0.0)] {
            assert!((superexpo(1.0, e, g) - 1.0).abs() < 1e-12);
            assert!((superexpo(2.0, e, g) - 1.0).abs() < 1e-12, "clamped");
            let mut last = -1.0;
            for i in -100..=100 {
                let x = f64::from(i) / 100.0;
                let y = superexpo(x, e, g);
                assert!((y + superexpo(-x, e, g)).abs() < 1e-12);
                assert!(y >= last - 1e-12, "rising at {x}");
                assert!(y.abs() <= x.abs() + 1e-12, "never above linear at {x}");
                last = y;
            }
        }
        assert_eq!(superexpo(0.4, 0.0, 0.0), 0.4);
    }

    /// ACRO: the sticks are body rates, through PX4's super-expo; nothing levels the vehicle.
    #[test]
    fn acro_flies_the_sticks_as_body_rates() {
        let mut m = flying(FlightMode::Acro);
        let sticks = Sticks {
            right: -0.5,
            forward: 0.25,
            yaw: 1.0,
            throttle: 0.5,
        };
        let ModeStep::Attitude { setpoint, .. } = step(&mut m, 0.02, &sticks) else {
            panic!("ACRO flies rates");
        };
        assert!(setpoint.attitude.is_none());
        let r = setpoint.body_rates_radps.map(f64::to_degrees);
        // MC_ACRO_EXPO 0.69, MC_ACRO_SUPEXPO 0.7: half a stick is 0.111 of full, a quarter
        // 0.0366, full stays full.
        let curve = |x: f64| (0.31 * x + 0.69 * x.powi(3)) * 0.3 / (1.0 - 0.7 * x.abs());
        let want = Vector3::new(720.0 * curve(-0.5), -720.0 * curve(0.25), 540.0);
        assert!((r - want).norm() < 1e-3, "{r} for {want}");
        assert!((curve(-0.5) + 0.1113).abs() < 1e-4);
        assert!((setpoint.thrust - NavParams::default().hover_thrust).abs() < 1e-12);
    }
}
