//! The navigation's parameters, as typed values (MAVLink names in `commander::params`).

use serde::{Deserialize, Serialize};

/// The subset of parameters navigation reads every step, as typed values.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct NavParams {
    pub takeoff_alt_m: f64,
    pub cruise_mps: f64,
    pub takeoff_speed_mps: f64,
    pub land_speed_mps: f64,
    pub max_climb_mps: f64,
    pub max_descent_mps: f64,
    pub acceptance_radius_m: f64,
    pub rtl_return_alt_m: f64,
    pub rtl_land_delay_s: f64,
    pub disarm_land_s: f64,
    pub disarm_preflight_s: f64,
    pub link_loss_s: f64,
    pub link_loss_action: u8,
    pub fence_action: u8,
    pub fence_max_horizontal_m: f64,
    pub fence_max_vertical_m: f64,
    pub yaw_to_waypoint: bool,
    pub fly_over: bool,
    pub min_jerk: bool,
    /// Waypoints are steps: the setpoint jumps to each (NAV_TRAJ_TYPE 2).
    pub steps: bool,
}

impl NavParams {
    pub fn from_store(s: &crate::commander::params::ParamStore) -> Self {
        Self {
            takeoff_alt_m: s.get("MIS_TAKEOFF_ALT"),
            cruise_mps: s.get("MPC_XY_CRUISE"),
            takeoff_speed_mps: s.get("MPC_TKO_SPEED"),
            land_speed_mps: s.get("MPC_LAND_SPEED"),
            max_climb_mps: s.get("MPC_Z_VEL_MAX_UP"),
            max_descent_mps: s.get("MPC_Z_VEL_MAX_DN"),
            acceptance_radius_m: s.get("NAV_ACC_RAD"),
            rtl_return_alt_m: s.get("RTL_RETURN_ALT"),
            rtl_land_delay_s: s.get("RTL_LAND_DELAY"),
            disarm_land_s: s.get("COM_DISARM_LAND"),
            disarm_preflight_s: s.get("COM_DISARM_PRFLT"),
            link_loss_s: s.get("COM_DL_LOSS_T"),
            link_loss_action: s.get("NAV_DLL_ACT") as u8,
            fence_action: s.get("GF_ACTION") as u8,
            fence_max_horizontal_m: s.get("GF_MAX_HOR_DIST"),
            fence_max_vertical_m: s.get("GF_MAX_VER_DIST"),
            yaw_to_waypoint: s.get("MIS_YAW_MODE") >= 0.5,
            fly_over: s.get("NAV_WP_SWITCH") >= 0.5,
            min_jerk: s.get("NAV_TRAJ_TYPE") == 1.0,
            steps: s.get("NAV_TRAJ_TYPE") == 2.0,
        }
    }
}

impl Default for NavParams {
    fn default() -> Self {
        Self::from_store(&crate::commander::params::ParamStore::default())
    }
}
