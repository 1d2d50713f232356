//! The position controllers' and the mixer's parameters (PX4 names where a PX4 parameter means
//! the same thing), with their MAVLink definitions ([`ControlParams::PARAMS`]).
//!
//! The gains are normalised by mass and inertia (1/s, 1/s^2), so one set flies every stock
//! airframe: they are not PX4's numbers, though PX4's names say which loop they belong to.

use link::param::{flag, real, ParamSpec};
use serde::{Deserialize, Serialize};

use super::ControllerKind;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ControlParams {
    /// `cascade` (seed 1) or `se3` (seed 2).
    pub controller: ControllerKind,
    /// Largest tilt the position loop may ask for, degrees.
    pub max_tilt_deg: f64,
    /// Collective thrust ceiling as a multiple of the weight (also capped by the rotors).
    pub max_thrust_to_weight: f64,
    /// Collective thrust floor in flight as a multiple of the weight.
    pub min_thrust_to_weight: f64,
    /// Horizontal thrust kept when the vertical saturates, fraction of the thrust ceiling
    /// (PX4 MPC_THR_XY_MARG).
    pub xy_thrust_margin: f64,
    /// Per-rotor idle thrust while armed, fraction of the rotor's maximum.
    pub idle_thrust_fraction: f64,
    /// Actuator-state feedback gain of the mixer's lag compensation (0 = off).
    pub actuator_lead_gain: f64,
    /// Horizontal speed limit of the position loop, m/s (PX4 MPC_XY_VEL_MAX).
    pub max_speed_xy_mps: f64,
    /// m/s (PX4 MPC_Z_VEL_MAX_UP).
    pub max_climb_mps: f64,
    /// m/s (PX4 MPC_Z_VEL_MAX_DN).
    pub max_descent_mps: f64,
    /// deg/s (MC_ROLLRATE_MAX).
    pub max_rate_roll_dps: f64,
    /// deg/s (MC_PITCHRATE_MAX).
    pub max_rate_pitch_dps: f64,
    /// deg/s.
    pub max_rate_yaw_dps: f64,
    /// Feed the estimator's drag model (`[autopilot.eskf]` drag coefficients) forward in the
    /// cascade's velocity loop, so its integrators do not carry the drag of a fast leg into
    /// the stop (MPC_DRAG_FF; off: the integrators take the drag out, as before).
    pub drag_feedforward: bool,
    /// The vertical drag MPC_DRAG_FF feeds forward: linear (1/s) and quadratic (1/m)
    /// deceleration per unit mass along the vertical (the estimator models only the
    /// horizontal drag). 0: none.
    pub drag_z_linear_per_s: f64,
    pub drag_z_quadratic_per_m: f64,

    // Cascade (seed 1): position P (1/s), velocity PID (1/s, 1/s^2, -), attitude P (1/s),
    // rate PID (1/s, 1/s^2, -), each [x/roll, y/pitch, z/yaw].
    pub pos_p: [f64; 3],
    pub vel_p: [f64; 3],
    pub vel_i: [f64; 3],
    pub vel_d: [f64; 3],
    pub att_p: [f64; 3],
    pub rate_p: [f64; 3],
    pub rate_i: [f64; 3],
    pub rate_d: [f64; 3],

    // SE(3) (seed 2, Table I form): K_p (1/s^2), K_d (1/s), K_i (1/s^3, our addition),
    // K_R (1/s^2), K_w (1/s).
    pub se3_kp: [f64; 3],
    pub se3_kd: [f64; 3],
    pub se3_ki: [f64; 3],
    pub se3_kr: [f64; 3],
    pub se3_kw: [f64; 3],
}

impl Default for ControlParams {
    fn default() -> Self {
        Self {
            controller: ControllerKind::Cascade,
            max_tilt_deg: 35.0,
            max_thrust_to_weight: 3.0,
            min_thrust_to_weight: 0.1,
            xy_thrust_margin: 0.3,
            idle_thrust_fraction: 0.01,
            actuator_lead_gain: 3.0,
            max_speed_xy_mps: 8.0,
            max_climb_mps: 3.0,
            max_descent_mps: 1.5,
            max_rate_roll_dps: 220.0,
            max_rate_pitch_dps: 220.0,
            max_rate_yaw_dps: 120.0,
            drag_feedforward: false,
            drag_z_linear_per_s: 0.0,
            drag_z_quadratic_per_m: 0.0,
            pos_p: [1.2, 1.2, 1.4],
            vel_p: [4.0, 4.0, 5.0],
            vel_i: [2.5, 2.5, 2.5],
            vel_d: [0.0, 0.0, 0.0],
            att_p: [8.0, 8.0, 4.0],
            rate_p: [25.0, 25.0, 12.0],
            rate_i: [5.0, 5.0, 2.0],
            rate_d: [0.0, 0.0, 0.0],
            se3_kp: [4.8, 4.8, 7.0],
            se3_kd: [4.0, 4.0, 5.0],
            se3_ki: [2.5, 2.5, 2.5],
            se3_kr: [150.0, 150.0, 30.0],
            se3_kw: [22.0, 22.0, 10.0],
        }
    }
}

impl ControlParams {
    pub const PARAMS: &'static [ParamSpec<Self>] = &[
        flag(
            "MPC_DRAG_FF",
            "Feed the estimator's drag model forward in the cascade's velocity loop",
            |p| f64::from(u8::from(p.drag_feedforward)),
            |p, v| p.drag_feedforward = v != 0.0,
        ),
        real(
            "MPC_XY_VEL_MAX",
            "m/s",
            0.1,
            100.0,
            "Horizontal speed limit of the position loop",
            |p| p.max_speed_xy_mps,
            |p, v| p.max_speed_xy_mps = v,
        ),
        real(
            "MPC_Z_VEL_MAX_UP",
            "m/s",
            0.5,
            20.0,
            "Largest climb speed (position loop and mission paths)",
            |p| p.max_climb_mps,
            |p, v| p.max_climb_mps = v,
        ),
        real(
            "MPC_Z_VEL_MAX_DN",
            "m/s",
            0.5,
            20.0,
            "Largest descent speed (position loop and mission paths)",
            |p| p.max_descent_mps,
            |p, v| p.max_descent_mps = v,
        ),
        real(
            "MPC_TILTMAX_AIR",
            "deg",
            5.0,
            80.0,
            "Largest tilt the position loop asks for",
            |p| p.max_tilt_deg,
            |p, v| p.max_tilt_deg = v,
        ),
        real(
            "MC_ROLLRATE_MAX",
            "deg/s",
            10.0,
            2000.0,
            "Roll rate limit",
            |p| p.max_rate_roll_dps,
            |p, v| p.max_rate_roll_dps = v,
        ),
        real(
            "MC_PITCHRATE_MAX",
            "deg/s",
            10.0,
            2000.0,
            "Pitch rate limit",
            |p| p.max_rate_pitch_dps,
            |p, v| p.max_rate_pitch_dps = v,
        ),
        real(
            "MC_YAWRATE_MAX",
            "deg/s",
            10.0,
            2000.0,
            "Yaw rate limit",
            |p| p.max_rate_yaw_dps,
            |p, v| p.max_rate_yaw_dps = v,
        ),
        real(
            "MC_TWR_MAX",
            "",
            1.05,
            10.0,
            "Collective thrust ceiling, multiple of the weight (also capped by the rotors)",
            |p| p.max_thrust_to_weight,
            |p, v| p.max_thrust_to_weight = v,
        ),
        real(
            "MC_TWR_MIN",
            "",
            0.0,
            0.9,
            "Collective thrust floor in flight, multiple of the weight",
            |p| p.min_thrust_to_weight,
            |p, v| p.min_thrust_to_weight = v,
        ),
        real(
            "MPC_THR_XY_MARG",
            "",
            0.0,
            0.5,
            "Horizontal thrust kept when the vertical saturates, fraction of the thrust ceiling",
            |p| p.xy_thrust_margin,
            |p, v| p.xy_thrust_margin = v,
        ),
        real(
            "MC_IDLE_THR",
            "",
            0.0,
            0.3,
            "Per-rotor idle thrust while armed, fraction of the rotor's maximum",
            |p| p.idle_thrust_fraction,
            |p, v| p.idle_thrust_fraction = v,
        ),
        real(
            "MC_ACT_LEAD",
            "",
            0.0,
            20.0,
            "Mixer's actuator-lag compensation gain (0 = off)",
            |p| p.actuator_lead_gain,
            |p, v| p.actuator_lead_gain = v,
        ),
        real(
            "MPC_XY_P",
            "1/s",
            0.0,
            1e5,
            "Cascade position gain (x and y)",
            |p| p.pos_p[0],
            |p, v| {
                p.pos_p[0] = v;
                p.pos_p[1] = v;
            },
        ),
        real(
            "MPC_Z_P",
            "1/s",
            0.0,
            1e5,
            "Cascade position gain (z)",
            |p| p.pos_p[2],
            |p, v| p.pos_p[2] = v,
        ),
        real(
            "MPC_XY_VEL_P_ACC",
            "1/s",
            0.0,
            1e5,
            "Cascade velocity P gain (x and y)",
            |p| p.vel_p[0],
            |p, v| {
                p.vel_p[0] = v;
                p.vel_p[1] = v;
            },
        ),
        real(
            "MPC_Z_VEL_P_ACC",
            "1/s",
            0.0,
            1e5,
            "Cascade velocity P gain (z)",
            |p| p.vel_p[2],
            |p, v| p.vel_p[2] = v,
        ),
        real(
            "MPC_XY_VEL_I_ACC",
            "1/s^2",
            0.0,
            1e5,
            "Cascade velocity I gain (x and y)",
            |p| p.vel_i[0],
            |p, v| {
                p.vel_i[0] = v;
                p.vel_i[1] = v;
            },
        ),
        real(
            "MPC_Z_VEL_I_ACC",
            "1/s^2",
            0.0,
            1e5,
            "Cascade velocity I gain (z)",
            |p| p.vel_i[2],
            |p, v| p.vel_i[2] = v,
        ),
        real(
            "MPC_XY_VEL_D_ACC",
            "",
            0.0,
            1e5,
            "Cascade velocity D gain (x and y)",
            |p| p.vel_d[0],
            |p, v| {
                p.vel_d[0] = v;
                p.vel_d[1] = v;
            },
        ),
        real(
            "MPC_Z_VEL_D_ACC",
            "",
            0.0,
            1e5,
            "Cascade velocity D gain (z)",
            |p| p.vel_d[2],
            |p, v| p.vel_d[2] = v,
        ),
        real(
            "MC_ROLL_P",
            "1/s",
            0.0,
            1e5,
            "Cascade attitude gain (roll)",
            |p| p.att_p[0],
            |p, v| p.att_p[0] = v,
        ),
        real(
            "MC_PITCH_P",
            "1/s",
            0.0,
            1e5,
            "Cascade attitude gain (pitch)",
            |p| p.att_p[1],
            |p, v| p.att_p[1] = v,
        ),
        real(
            "MC_YAW_P",
            "1/s",
            0.0,
            1e5,
            "Cascade attitude gain (yaw)",
            |p| p.att_p[2],
            |p, v| p.att_p[2] = v,
        ),
        real(
            "MC_ROLLRATE_P",
            "1/s",
            0.0,
            1e5,
            "Cascade rate P gain (roll)",
            |p| p.rate_p[0],
            |p, v| p.rate_p[0] = v,
        ),
        real(
            "MC_ROLLRATE_I",
            "1/s^2",
            0.0,
            1e5,
            "Cascade rate I gain (roll)",
            |p| p.rate_i[0],
            |p, v| p.rate_i[0] = v,
        ),
        real(
            "MC_ROLLRATE_D",
            "",
            0.0,
            1e5,
            "Cascade rate D gain (roll)",
            |p| p.rate_d[0],
            |p, v| p.rate_d[0] = v,
        ),
        real(
            "MC_PITCHRATE_P",
            "1/s",
            0.0,
            1e5,
            "Cascade rate P gain (pitch)",
            |p| p.rate_p[1],
            |p, v| p.rate_p[1] = v,
        ),
        real(
            "MC_PITCHRATE_I",
            "1/s^2",
            0.0,
            1e5,
            "Cascade rate I gain (pitch)",
            |p| p.rate_i[1],
            |p, v| p.rate_i[1] = v,
        ),
        real(
            "MC_PITCHRATE_D",
            "",
            0.0,
            1e5,
            "Cascade rate D gain (pitch)",
            |p| p.rate_d[1],
            |p, v| p.rate_d[1] = v,
        ),
        real(
            "MC_YAWRATE_P",
            "1/s",
            0.0,
            1e5,
            "Cascade rate P gain (yaw)",
            |p| p.rate_p[2],
            |p, v| p.rate_p[2] = v,
        ),
        real(
            "MC_YAWRATE_I",
            "1/s^2",
            0.0,
            1e5,
            "Cascade rate I gain (yaw)",
            |p| p.rate_i[2],
            |p, v| p.rate_i[2] = v,
        ),
        real(
            "MC_YAWRATE_D",
            "",
            0.0,
            1e5,
            "Cascade rate D gain (yaw)",
            |p| p.rate_d[2],
            |p, v| p.rate_d[2] = v,
        ),
        real(
            "SE3_KP_XY",
            "1/s^2",
            0.0,
            1e5,
            "SE(3) position gain K_p (x and y)",
            |p| p.se3_kp[0],
            |p, v| {
                p.se3_kp[0] = v;
                p.se3_kp[1] = v;
            },
        ),
        real(
            "SE3_KP_Z",
            "1/s^2",
            0.0,
            1e5,
            "SE(3) position gain K_p (z)",
            |p| p.se3_kp[2],
            |p, v| p.se3_kp[2] = v,
        ),
        real(
            "SE3_KD_XY",
            "1/s",
            0.0,
            1e5,
            "SE(3) velocity gain K_d (x and y)",
            |p| p.se3_kd[0],
            |p, v| {
                p.se3_kd[0] = v;
                p.se3_kd[1] = v;
            },
        ),
        real(
            "SE3_KD_Z",
            "1/s",
            0.0,
            1e5,
            "SE(3) velocity gain K_d (z)",
            |p| p.se3_kd[2],
            |p, v| p.se3_kd[2] = v,
        ),
        real(
            "SE3_KI_XY",
            "1/s^3",
            0.0,
            1e5,
            "SE(3) integral gain K_i (x and y)",
            |p| p.se3_ki[0],
            |p, v| {
                p.se3_ki[0] = v;
                p.se3_ki[1] = v;
            },
        ),
        real(
            "SE3_KI_Z",
            "1/s^3",
            0.0,
            1e5,
            "SE(3) integral gain K_i (z)",
            |p| p.se3_ki[2],
            |p, v| p.se3_ki[2] = v,
        ),
        real(
            "SE3_KR_RP",
            "1/s^2",
            0.0,
            1e5,
            "SE(3) attitude gain K_R (roll and pitch)",
            |p| p.se3_kr[0],
            |p, v| {
                p.se3_kr[0] = v;
                p.se3_kr[1] = v;
            },
        ),
        real(
            "SE3_KR_YAW",
            "1/s^2",
            0.0,
            1e5,
            "SE(3) attitude gain K_R (yaw)",
            |p| p.se3_kr[2],
            |p, v| p.se3_kr[2] = v,
        ),
        real(
            "SE3_KW_RP",
            "1/s",
            0.0,
            1e5,
            "SE(3) rate gain K_w (roll and pitch)",
            |p| p.se3_kw[0],
            |p, v| {
                p.se3_kw[0] = v;
                p.se3_kw[1] = v;
            },
        ),
        real(
            "SE3_KW_YAW",
            "1/s",
            0.0,
            1e5,
            "SE(3) rate gain K_w (yaw)",
            |p| p.se3_kw[2],
            |p, v| p.se3_kw[2] = v,
        ),
    ];
}
