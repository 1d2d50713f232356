//! Small typed messages between the stages of the flight stack. Frames are in the names: NED
//! earth frame, FRD body frame, SI units. `Option` marks what may be absent; nothing is NaN.

use link::airframe::MOTOR_COUNT;
use nalgebra::{UnitQuaternion, Vector3};

/// The vehicle state the controllers act on (from the estimator, or truth under a debug option).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NavState {
    pub time_us: u64,
    pub pos_ned_m: Vector3<f64>,
    pub vel_ned_mps: Vector3<f64>,
    /// Body (FRD) to NED.
    pub attitude: UnitQuaternion<f64>,
    pub rates_frd_radps: Vector3<f64>,
}

/// What the navigation asks the position controller for.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PositionSetpoint {
    pub pos_ned_m: Vector3<f64>,
    /// Trajectory feed-forward velocity.
    pub vel_ff_ned_mps: Vector3<f64>,
    /// Trajectory feed-forward acceleration.
    pub acc_ff_ned_mps2: Vector3<f64>,
    pub yaw_rad: f64,
    /// When set, the vertical axis tracks this speed (down positive) instead of a position,
    /// as during a landing.
    pub climb_override_mps: Option<f64>,
    /// Axes (north, east, down) flown on `acc_ff_ned_mps2` alone: no position or velocity
    /// loop and no integrator on them (PX4's NaN position and velocity setpoints: ALTCTL's
    /// horizontal, an offboard acceleration-only axis). A vehicle so flown drifts with the wind.
    pub acceleration_only: [bool; 3],
}

impl PositionSetpoint {
    pub fn hold(pos_ned_m: Vector3<f64>, yaw_rad: f64) -> Self {
        Self {
            pos_ned_m,
            vel_ff_ned_mps: Vector3::zeros(),
            acc_ff_ned_mps2: Vector3::zeros(),
            yaw_rad,
            climb_override_mps: None,
            acceleration_only: [false; 3],
        }
    }
}

/// The velocity loop's reference and output: what the position loop asked for (position error
/// through its gain, plus the trajectory feed-forward, speed-limited) and the acceleration the
/// velocity loop then demands (before the tilt and thrust limits).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VelocitySetpoint {
    pub vel_ned_mps: Vector3<f64>,
    pub acc_ned_mps2: Vector3<f64>,
}

/// Desired attitude and collective thrust (output of the position loop).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AttitudeSetpoint {
    pub attitude: UnitQuaternion<f64>,
    /// Collective thrust along -z body, N.
    pub thrust_n: f64,
}

/// Desired body rates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RateSetpoint {
    pub rates_frd_radps: Vector3<f64>,
}

/// Desired wrench for the mixer.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ThrustTorque {
    pub torque_frd_nm: Vector3<f64>,
    pub thrust_n: f64,
}

/// The setpoint at each stage of the cascade below the position setpoint, as computed in one
/// control step (for logs and tests). The wrench is [`crate::StepOutput::wrench`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControlStages {
    pub velocity: VelocitySetpoint,
    pub attitude: AttitudeSetpoint,
    /// `None` for the SE(3) controller, which maps the attitude error straight to a torque
    /// (its rate reference is zero: Lee et al.'s `w_des = 0`).
    pub rates: Option<RateSetpoint>,
}

/// Per-motor commands 0..1 in wire order, and what the mixer had to give up.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotorCommands {
    pub motors: [f64; MOTOR_COUNT],
    /// Some motor hit a limit: integrators must not wind up.
    pub saturated: bool,
    /// Fraction of the requested yaw torque delivered (1 = all).
    pub yaw_fraction: f64,
}

impl MotorCommands {
    pub const OFF: Self = Self {
        motors: [0.0; MOTOR_COUNT],
        saturated: false,
        yaw_fraction: 1.0,
    };
}
