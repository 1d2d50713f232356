//! Control: position -> attitude and thrust -> body rates -> torques -> motors.
//!
//! * [`cascade`]: seed 1's inner/outer loop (position P, velocity PID, attitude P, rate PID).
//! * [`se3`]: seed 2's geometric controller on SE(3) (Lee, Leok, McClamroch 2010).
//! * [`mixer`]: allocation for "+" and "x" frames with saturation priority and lag compensation.
//!
//! Both controllers map a [`PositionSetpoint`] and a [`NavState`] to a [`ThrustTorque`]; the
//! parameter `controller` selects one. Gains are normalised (1/s, 1/s^2): the controllers
//! multiply by the vehicle's mass and inertia, so one set of defaults serves every airframe whose
//! actuators are fast enough.

pub mod cascade;
pub mod mixer;
pub mod params;
pub mod pid;
pub mod se3;

use link::GRAVITY_MPS2;
use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use crate::types::{ControlStages, NavState, PositionSetpoint, ThrustTorque};
use params::ControlParams;

/// Which position/attitude controller flies.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ControllerKind {
    /// Seed 1: cascaded PID inner (attitude) / outer (position) loops.
    Cascade,
    /// Seed 2: geometric SE(3) controller.
    Se3,
}

impl std::str::FromStr for ControllerKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "cascade" | "pid" => Ok(Self::Cascade),
            "se3" | "geometric" => Ok(Self::Se3),
            _ => Err(format!("controller must be `cascade` or `se3`, got {s:?}")),
        }
    }
}

impl std::fmt::Display for ControllerKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::Cascade => "cascade",
            Self::Se3 => "se3",
        })
    }
}

/// Limits shared by both controllers.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ThrustLimits {
    pub min_n: f64,
    pub max_n: f64,
    pub max_tilt_rad: f64,
    /// Horizontal thrust kept when the vertical saturates, N (PX4's MPC_THR_XY_MARG times
    /// the ceiling): a climb at full thrust still leaves this much for holding the track.
    pub xy_margin_n: f64,
}

impl ThrustLimits {
    /// The position controller's thrust and tilt limits for `airframe` with `c`'s
    /// MC_TWR_MIN / MC_TWR_MAX (the ceiling also capped at 95 % of the rotors'),
    /// MPC_TILTMAX_AIR and MPC_THR_XY_MARG.
    pub fn for_airframe(airframe: &link::airframe::Airframe, c: &ControlParams) -> Self {
        let weight = airframe.weight_n();
        let rotor_max = 4.0 * airframe.max_thrust_per_rotor_n();
        let max_n = (c.max_thrust_to_weight * weight).min(0.95 * rotor_max);
        Self {
            min_n: c.min_thrust_to_weight * weight,
            max_n,
            max_tilt_rad: c.max_tilt_deg.to_radians(),
            xy_margin_n: c.xy_thrust_margin * max_n,
        }
    }
}

/// Which parts of a desired force the limits cut.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct LimitFlags {
    pub horizontal: bool,
    pub vertical: bool,
}

/// Limits a desired force (NED, N; its z must point up, i.e. be negative) to the thrust range
/// and tilt, giving priority to the vertical component but for a horizontal margin (as PX4's
/// position control: the vertical may take the ceiling less what the horizontal asks, up to
/// `xy_margin_n`).
pub fn limit_force(f: Vector3<f64>, lim: &ThrustLimits) -> (Vector3<f64>, LimitFlags) {
    let mut flags = LimitFlags::default();
    let mut h = Vector3::new(f.x, f.y, 0.0);
    let kept = h.norm().min(lim.xy_margin_n.clamp(0.0, lim.max_n));
    let max_up = (lim.max_n * lim.max_n - kept * kept).sqrt().max(lim.min_n);
    let mut up = -f.z;
    if up < lim.min_n {
        up = lim.min_n;
        flags.vertical = true;
    }
    if up > max_up {
        up = max_up;
        flags.vertical = true;
    }
    let max_h_tilt = up * lim.max_tilt_rad.tan();
    let max_h_thrust = (lim.max_n * lim.max_n - up * up).max(0.0).sqrt();
    let max_h = max_h_tilt.min(max_h_thrust);
    if h.norm() > max_h {
        h *= max_h / h.norm();
        flags.horizontal = true;
    }
    (Vector3::new(h.x, h.y, -up), flags)
}

/// Desired attitude whose body z axis is `z_body_ned` (unit, pointing down through the vehicle)
/// and whose heading is `yaw_rad` (Lee et al.: b2 = b3 x b1c, b1 = b2 x b3).
pub fn attitude_from_z_and_yaw(z_body_ned: &Vector3<f64>, yaw_rad: f64) -> Rotation3<f64> {
    let b3 = z_body_ned.normalize();
    let b1c = Vector3::new(yaw_rad.cos(), yaw_rad.sin(), 0.0);
    let mut b2 = b3.cross(&b1c);
    if b2.norm() < 1e-6 {
        // Thrust horizontal along the heading: fall back to the east axis.
        b2 = Vector3::y();
    }
    let b2 = b2.normalize();
    let b1 = b2.cross(&b3);
    Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[b1, b2, b3]))
}

/// Desired force for an acceleration: `f = m (a - g e3)` in NED.
pub fn force_for_acceleration(mass_kg: f64, acc_ned: &Vector3<f64>) -> Vector3<f64> {
    (acc_ned - Vector3::new(0.0, 0.0, GRAVITY_MPS2)) * mass_kg
}

/// Collective thrust for a desired force, projected on the current body z (so that a vehicle
/// still tilting towards the setpoint does not climb), within the limits.
pub fn collective_thrust(
    f: &Vector3<f64>,
    attitude: &UnitQuaternion<f64>,
    lim: &ThrustLimits,
) -> f64 {
    let z = attitude.transform_vector(&Vector3::z());
    (-f.dot(&z)).clamp(lim.min_n, lim.max_n)
}

/// Either controller behind one interface. (One per autopilot, never moved on a hot path, so
/// the size difference of the variants does not matter.)
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone)]
pub enum PositionController {
    Cascade(cascade::Cascade),
    Se3(se3::Se3),
}

impl PositionController {
    /// One control step. `actuators_saturated` is the mixer's report of the previous step.
    pub fn update(
        &mut self,
        state: &NavState,
        sp: &PositionSetpoint,
        dt: f64,
        actuators_saturated: bool,
    ) -> ThrustTorque {
        match self {
            Self::Cascade(c) => c.update(state, sp, dt, actuators_saturated),
            Self::Se3(c) => c.update(state, sp, dt, actuators_saturated),
        }
    }

    /// The attitude (when given) or body-rate loop alone, at a collective thrust, N (offboard
    /// SET_ATTITUDE_TARGET).
    pub fn attitude_rates(
        &mut self,
        state: &NavState,
        attitude: Option<nalgebra::UnitQuaternion<f64>>,
        rates_frd_radps: &Vector3<f64>,
        thrust_n: f64,
        dt: f64,
        actuators_saturated: bool,
    ) -> ThrustTorque {
        match self {
            Self::Cascade(c) => c.attitude_rates(
                state,
                attitude,
                rates_frd_radps,
                thrust_n,
                dt,
                actuators_saturated,
            ),
            Self::Se3(c) => c.attitude_rates(state, attitude, rates_frd_radps, thrust_n),
        }
    }

    pub fn reset(&mut self) {
        match self {
            Self::Cascade(c) => c.reset(),
            Self::Se3(c) => c.reset(),
        }
    }

    /// The setpoint at every stage of the latest [`Self::update`] (`None` after a reset).
    pub fn stages(&self) -> Option<ControlStages> {
        match self {
            Self::Cascade(c) => c.stages(),
            Self::Se3(c) => c.stages(),
        }
    }

    /// New gains and limits (a ground station's PARAM_SET), keeping the loops' state.
    pub fn set_params(&mut self, p: &params::ControlParams, limits: ThrustLimits) {
        match self {
            Self::Cascade(c) => c.set_params(p, limits),
            Self::Se3(c) => c.set_params(p, limits),
        }
    }

    /// The drag model the cascade feeds forward with MPC_DRAG_FF (the estimator's).
    pub fn set_drag_model(&mut self, linear_per_s: [f64; 2], quadratic_per_m: [f64; 2]) {
        if let Self::Cascade(c) = self {
            c.set_drag_model(linear_per_s, quadratic_per_m);
        }
    }

    /// The parameters in force.
    pub fn params(&self) -> &params::ControlParams {
        match self {
            Self::Cascade(c) => c.params(),
            Self::Se3(c) => c.params(),
        }
    }

    pub fn kind(&self) -> ControllerKind {
        match self {
            Self::Cascade(_) => ControllerKind::Cascade,
            Self::Se3(_) => ControllerKind::Se3,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn level_hover_attitude_is_identity_and_yaw_turns_about_down() {
        let r = attitude_from_z_and_yaw(&Vector3::z(), 0.0);
        assert!((r.matrix() - Matrix3::identity()).norm() < 1e-12);
        let r = attitude_from_z_and_yaw(&Vector3::z(), std::f64::consts::FRAC_PI_2);
        // Nose (body x) points east.
        assert!((r * Vector3::x() - Vector3::y()).norm() < 1e-12);
    }

    #[test]
    fn to_accelerate_north_the_nose_pitches_down() {
        let f = force_for_acceleration(1.0, &Vector3::new(2.0, 0.0, 0.0));
        let r = attitude_from_z_and_yaw(&(-f).normalize(), 0.0);
        let (_, pitch, _) = UnitQuaternion::from_rotation_matrix(&r).euler_angles();
        assert!(pitch < -0.1, "pitch {pitch}");
    }

    #[test]
    fn limits_keep_vertical_thrust_first_and_tilt_below_the_maximum() {
        let lim = ThrustLimits {
            min_n: 1.0,
            max_n: 20.0,
            max_tilt_rad: 35f64.to_radians(),
            xy_margin_n: 0.0,
        };
        let (f, flags) = limit_force(Vector3::new(30.0, 0.0, -10.0), &lim);
        assert!(flags.horizontal && !flags.vertical);
        assert!((f.z + 10.0).abs() < 1e-12);
        assert!((f.x / 10.0 - 35f64.to_radians().tan()).abs() < 1e-12);
        let (f, flags) = limit_force(Vector3::new(0.0, 0.0, -50.0), &lim);
        assert!(flags.vertical && (f.z + 20.0).abs() < 1e-12);
        let (f, _) = limit_force(Vector3::new(0.0, 0.0, 5.0), &lim);
        assert!((f.z + 1.0).abs() < 1e-12, "never asks for downward thrust");
    }

    /// PX4's MPC_THR_XY_MARG: at a saturated climb the horizontal keeps its margin (without
    /// it, all of the ceiling went up and the track was let go), and nothing changes when the
    /// thrust is not saturated or nothing horizontal is asked for.
    #[test]
    fn a_saturated_climb_keeps_the_horizontal_margin() {
        let lim = |xy_margin_n| ThrustLimits {
            min_n: 1.0,
            max_n: 20.0,
            max_tilt_rad: 45f64.to_radians(),
            xy_margin_n,
        };
        let climb = Vector3::new(8.0, 0.0, -25.0);
        let (f, flags) = limit_force(climb, &lim(0.0));
        assert!(flags.vertical && flags.horizontal);
        assert!((f.z + 20.0).abs() < 1e-12 && f.x.abs() < 1e-9, "{f}");
        let (f, flags) = limit_force(climb, &lim(6.0));
        assert!(flags.vertical);
        assert!((f.x - 6.0).abs() < 1e-9, "the margin: {f}");
        assert!((f.norm() - 20.0).abs() < 1e-9, "at the ceiling: {f}");
        // Less asked than the margin: all of it, the vertical takes the rest.
        let (f, _) = limit_force(Vector3::new(3.0, 0.0, -25.0), &lim(6.0));
        assert!(
            (f.x - 3.0).abs() < 1e-9 && (f.norm() - 20.0).abs() < 1e-9,
            "{f}"
        );
        // Straight up, or within the ceiling: as without a margin.
        for want in [Vector3::new(0.0, 0.0, -25.0), Vector3::new(5.0, 0.0, -12.0)] {
            assert_eq!(limit_force(want, &lim(6.0)), limit_force(want, &lim(0.0)));
        }
    }
}
