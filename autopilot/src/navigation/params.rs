//! The navigation's parameters: what the flight modes, the mission executor and the path
//! follower read (PX4 names), with their MAVLink definitions ([`NavParams::PARAMS`]).
//!
//! MAVLink values are REAL32: defaults are float32 numbers, so that a value a ground station
//! reads and writes back is the same, bit for bit.

use link::param::{choice, flag, real, ParamSpec};
use serde::{Deserialize, Serialize};

use super::switching::WaypointSwitch;

/// How consecutive mission waypoints are flown (NAV_TRAJ_TYPE).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MissionTrajectory {
    /// Constant-velocity legs, slowing down at sharp turns (seed 2).
    ConstantVelocity,
    /// Minimum-jerk segments through the waypoints (seed 2).
    #[default]
    MinJerk,
    /// The setpoint jumps to each waypoint: step responses (controller tuning).
    Steps,
}

impl MissionTrajectory {
    fn code(self) -> f64 {
        match self {
            Self::ConstantVelocity => 0.0,
            Self::MinJerk => 1.0,
            Self::Steps => 2.0,
        }
    }

    fn from_code(v: f64) -> Self {
        match v as i32 {
            0 => Self::ConstantVelocity,
            2 => Self::Steps,
            _ => Self::MinJerk,
        }
    }
}

fn r32(v: f32) -> f64 {
    f64::from(v)
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NavParams {
    /// Take-off altitude above home, m (MIS_TAKEOFF_ALT).
    pub takeoff_alt_m: f64,
    /// Cruise speed between waypoints, m/s (MPC_XY_CRUISE; DO_CHANGE_SPEED overrides it).
    pub cruise_mps: f64,
    /// Take-off climb speed, m/s (MPC_TKO_SPEED).
    pub takeoff_speed_mps: f64,
    /// Landing descent speed, m/s (MPC_LAND_SPEED).
    pub land_speed_mps: f64,
    /// Default waypoint acceptance radius, m (NAV_ACC_RAD).
    pub acceptance_radius_m: f64,
    /// Return altitude above home, m (RTL_RETURN_ALT).
    pub rtl_return_alt_m: f64,
    /// Hover above home before landing, s (RTL_LAND_DELAY).
    pub rtl_land_delay_s: f64,
    /// Face the next waypoint (MIS_YAW_MODE 1) or keep the heading (0).
    pub yaw_to_waypoint: bool,
    /// Waypoint switching, seed 1 section III-C (NAV_WP_SWITCH).
    pub switching: WaypointSwitch,
    /// NAV_TRAJ_TYPE.
    pub trajectory: MissionTrajectory,
    /// Horizontal acceleration limit of the path follower, m/s^2 (MPC_ACC_HOR).
    pub max_acc_mps2: f64,
    /// Jerk limit of minimum-jerk plans, m/s^3 (MPC_JERK_AUTO).
    pub max_jerk_mps3: f64,
    /// Lead of the horizontal acceleration fed forward along minimum-jerk plans, s
    /// (MPC_ACC_FF_LEAD, ours): the attitude loop's lag, so that the tilt is there when the
    /// reference accelerates.
    pub acc_lead_s: f64,
    /// The position controller's climb and descent limits, m/s: not parameters of their own
    /// (MPC_Z_VEL_MAX_UP / _DN are the controller's), copied in so that what is planned is
    /// what the controller flies.
    #[serde(skip)]
    pub max_climb_mps: f64,
    #[serde(skip)]
    pub max_descent_mps: f64,
    /// Tilt at full deflection in ALTCTL, STABILIZED and MANUAL, deg (MPC_MAN_TILT_MAX).
    pub manual_tilt_max_deg: f64,
    /// Yaw rate at full deflection in the stick modes but ACRO, deg/s (MPC_MAN_Y_MAX).
    pub manual_yaw_rate_max_degps: f64,
    /// Thrust at the throttle's bottom in STABILIZED, MANUAL and ACRO, of the thrust ceiling
    /// (MPC_MANTHR_MIN).
    pub manual_thrust_min: f64,
    /// ACRO's roll, pitch and yaw rates at full deflection, deg/s (MC_ACRO_R_MAX,
    /// MC_ACRO_P_MAX, MC_ACRO_Y_MAX).
    pub acro_rate_max_degps: [f64; 3],
    /// ACRO's stick expo, roll and pitch then yaw (MC_ACRO_EXPO, MC_ACRO_EXPO_Y): 0 linear,
    /// 1 cubic.
    pub acro_expo: [f64; 2],
    /// ACRO's super-expo, roll and pitch then yaw (MC_ACRO_SUPEXPO, MC_ACRO_SUPEXPOY): 0 none,
    /// up to 0.95 ever softer round the centre.
    pub acro_superexpo: [f64; 2],
    /// The thrust that holds the vehicle up, of the thrust ceiling: the throttle's centre in
    /// STABILIZED, MANUAL and ACRO. Not a parameter: the airframe's weight over the ceiling
    /// (PX4's MPC_THR_HOVER once its hover-thrust estimator has converged).
    #[serde(skip)]
    pub hover_thrust: f64,
    /// The thrust ceiling (MC_TWR_MAX times the weight, at most 95 % of the rotors'), of the
    /// rotors' maximum: the throttle's top in STABILIZED, MANUAL and ACRO (PX4's
    /// MPC_THR_MAX). Not a parameter: the airframe's and MC_TWR_MAX's.
    #[serde(skip)]
    pub ceiling_thrust: f64,
}

impl Default for NavParams {
    fn default() -> Self {
        Self {
            takeoff_alt_m: r32(2.5),
            cruise_mps: r32(5.0),
            takeoff_speed_mps: r32(1.5),
            land_speed_mps: r32(0.7),
            acceptance_radius_m: r32(1.0),
            rtl_return_alt_m: r32(15.0),
            rtl_land_delay_s: 0.0,
            yaw_to_waypoint: true,
            switching: WaypointSwitch::FlyBy,
            trajectory: MissionTrajectory::MinJerk,
            max_acc_mps2: r32(3.0),
            max_jerk_mps3: r32(4.0),
            acc_lead_s: 0.0,
            max_climb_mps: r32(3.0),
            max_descent_mps: r32(1.5),
            manual_tilt_max_deg: r32(35.0),
            manual_yaw_rate_max_degps: r32(150.0),
            manual_thrust_min: r32(0.08),
            acro_rate_max_degps: [r32(720.0), r32(720.0), r32(540.0)],
            acro_expo: [r32(0.69), r32(0.69)],
            acro_superexpo: [r32(0.7), r32(0.7)],
            hover_thrust: 0.5,
            ceiling_thrust: 1.0,
        }
    }
}

impl NavParams {
    pub fn min_jerk(&self) -> bool {
        self.trajectory == MissionTrajectory::MinJerk
    }

    /// Waypoints are flown as steps of the setpoint.
    pub fn steps(&self) -> bool {
        self.trajectory == MissionTrajectory::Steps
    }

    pub const PARAMS: &'static [ParamSpec<Self>] = &[
        real(
            "MIS_TAKEOFF_ALT",
            "m",
            0.5,
            100.0,
            "Take-off altitude above home",
            |p| p.takeoff_alt_m,
            |p, v| p.takeoff_alt_m = v,
        ),
        real(
            "MPC_XY_CRUISE",
            "m/s",
            0.5,
            12.0,
            "Cruise speed between waypoints",
            |p| p.cruise_mps,
            |p, v| p.cruise_mps = v,
        ),
        real(
            "MPC_TKO_SPEED",
            "m/s",
            0.3,
            3.0,
            "Take-off climb speed",
            |p| p.takeoff_speed_mps,
            |p, v| p.takeoff_speed_mps = v,
        ),
        real(
            "MPC_LAND_SPEED",
            "m/s",
            0.2,
            2.0,
            "Landing descent speed",
            |p| p.land_speed_mps,
            |p, v| p.land_speed_mps = v,
        ),
        real(
            "NAV_ACC_RAD",
            "m",
            0.1,
            50.0,
            "Default waypoint acceptance radius",
            |p| p.acceptance_radius_m,
            |p, v| p.acceptance_radius_m = v,
        ),
        real(
            "RTL_RETURN_ALT",
            "m",
            2.0,
            150.0,
            "Return altitude above home",
            |p| p.rtl_return_alt_m,
            |p, v| p.rtl_return_alt_m = v,
        ),
        real(
            "RTL_LAND_DELAY",
            "s",
            0.0,
            300.0,
            "Hover above home before landing",
            |p| p.rtl_land_delay_s,
            |p, v| p.rtl_land_delay_s = v,
        ),
        flag(
            "MIS_YAW_MODE",
            "Mission yaw: 0 keep heading, 1 face the next waypoint",
            |p| f64::from(u8::from(p.yaw_to_waypoint)),
            |p, v| p.yaw_to_waypoint = v >= 0.5,
        ),
        choice(
            "NAV_WP_SWITCH",
            &[(0, "fly-by"), (1, "fly-over")],
            "Waypoint switching (seed 1, III-C)",
            |p| match p.switching {
                WaypointSwitch::FlyBy => 0.0,
                WaypointSwitch::FlyOver => 1.0,
            },
            |p, v| {
                p.switching = if v >= 0.5 {
                    WaypointSwitch::FlyOver
                } else {
                    WaypointSwitch::FlyBy
                }
            },
        ),
        choice(
            "NAV_TRAJ_TYPE",
            &[
                (0, "constant velocity"),
                (1, "minimum jerk"),
                (
                    2,
                    "steps (the setpoint jumps to each waypoint: step-response tuning)",
                ),
            ],
            "Trajectory through mission waypoints",
            |p| p.trajectory.code(),
            |p, v| p.trajectory = MissionTrajectory::from_code(v),
        ),
        real(
            "MPC_ACC_HOR",
            "m/s^2",
            0.5,
            15.0,
            "Horizontal acceleration limit of mission paths",
            |p| p.max_acc_mps2,
            |p, v| p.max_acc_mps2 = v,
        ),
        real(
            "MPC_JERK_AUTO",
            "m/s^3",
            0.5,
            80.0,
            "Jerk limit of minimum-jerk mission paths",
            |p| p.max_jerk_mps3,
            |p, v| p.max_jerk_mps3 = v,
        ),
        real(
            "MPC_ACC_FF_LEAD",
            "s",
            0.0,
            1.0,
            "Lead of the horizontal acceleration fed forward along minimum-jerk paths (the attitude loop's lag)",
            |p| p.acc_lead_s,
            |p, v| p.acc_lead_s = v,
        ),
        real(
            "MPC_MAN_TILT_MAX",
            "deg",
            1.0,
            85.0,
            "Tilt at full stick deflection in Altitude, Stabilized and Manual",
            |p| p.manual_tilt_max_deg,
            |p, v| p.manual_tilt_max_deg = v,
        ),
        real(
            "MPC_MAN_Y_MAX",
            "deg/s",
            0.0,
            400.0,
            "Yaw rate at full yaw-stick deflection (the stick modes but Acro)",
            |p| p.manual_yaw_rate_max_degps,
            |p, v| p.manual_yaw_rate_max_degps = v,
        ),
        real(
            "MPC_MANTHR_MIN",
            "",
            0.0,
            0.5,
            "Thrust at the throttle's bottom in Stabilized, Manual and Acro, of the thrust ceiling",
            |p| p.manual_thrust_min,
            |p, v| p.manual_thrust_min = v,
        ),
        real(
            "MC_ACRO_R_MAX",
            "deg/s",
            0.0,
            1800.0,
            "Acro roll rate at full stick deflection",
            |p| p.acro_rate_max_degps[0],
            |p, v| p.acro_rate_max_degps[0] = v,
        ),
        real(
            "MC_ACRO_P_MAX",
            "deg/s",
            0.0,
            1800.0,
            "Acro pitch rate at full stick deflection",
            |p| p.acro_rate_max_degps[1],
            |p, v| p.acro_rate_max_degps[1] = v,
        ),
        real(
            "MC_ACRO_Y_MAX",
            "deg/s",
            0.0,
            1800.0,
            "Acro yaw rate at full stick deflection",
            |p| p.acro_rate_max_degps[2],
            |p, v| p.acro_rate_max_degps[2] = v,
        ),
        real(
            "MC_ACRO_EXPO",
            "",
            0.0,
            1.0,
            "Acro expo of the roll and pitch sticks (0 linear, 1 cubic)",
            |p| p.acro_expo[0],
            |p, v| p.acro_expo[0] = v,
        ),
        real(
            "MC_ACRO_EXPO_Y",
            "",
            0.0,
            1.0,
            "Acro expo of the yaw stick (0 linear, 1 cubic)",
            |p| p.acro_expo[1],
            |p, v| p.acro_expo[1] = v,
        ),
        real(
            "MC_ACRO_SUPEXPO",
            "",
            0.0,
            0.95,
            "Acro super-expo of the roll and pitch sticks (0 none)",
            |p| p.acro_superexpo[0],
            |p, v| p.acro_superexpo[0] = v,
        ),
        real(
            "MC_ACRO_SUPEXPOY",
            "",
            0.0,
            0.95,
            "Acro super-expo of the yaw stick (0 none)",
            |p| p.acro_superexpo[1],
            |p, v| p.acro_superexpo[1] = v,
        ),
    ];
}
