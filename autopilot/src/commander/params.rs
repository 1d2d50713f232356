//! The commander's parameters: disarming and failsafes (PX4 names), with their MAVLink
//! definitions ([`CommanderParams::PARAMS`]).

use link::param::{choice, fixed, flag, integer, real, ParamSpec};
use serde::{Deserialize, Serialize};

use crate::vehicle::{FailsafeAction, FlightMode};

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CommanderParams {
    /// Disarm this long after landing, s (COM_DISARM_LAND).
    pub disarm_land_s: f64,
    /// Disarm if no take-off this long after arming, s; 0 never (COM_DISARM_PRFLT).
    pub disarm_preflight_s: f64,
    /// Ground-station silence that counts as link loss, s (COM_DL_LOSS_T).
    pub link_loss_s: f64,
    /// What link loss does (NAV_DLL_ACT).
    pub link_loss_action: FailsafeAction,
    /// What a geofence breach does (GF_ACTION).
    pub fence_action: FailsafeAction,
    /// Largest distance from home, m; 0 off (GF_MAX_HOR_DIST).
    pub fence_max_horizontal_m: f64,
    /// Largest height above home, m; 0 off (GF_MAX_VER_DIST).
    pub fence_max_vertical_m: f64,
    /// Offboard setpoints older than this are lost, s (COM_OF_LOSS_T).
    pub offboard_loss_s: f64,
    /// What offboard loss does, PX4's code (COM_OBL_RC_ACT): see [`offboard_loss_action`].
    pub offboard_loss_action: u8,
    /// MAV_CMD_INJECT_FAILURE is taken (SYS_FAILURE_EN).
    pub failure_injection: bool,
    /// Manual control input older than this is lost, s (COM_RC_LOSS_T).
    pub manual_loss_s: f64,
    /// What manual-control loss does (NAV_RCL_ACT): in a stick mode, and in the modes
    /// COM_RCL_EXCEPT does not except when sticks were there at arming.
    pub manual_loss_action: FailsafeAction,
    /// COM_RCL_EXCEPT: the modes in which a manual-control loss is ignored (bit 0 Mission,
    /// bit 1 Hold and Takeoff, bit 2 Offboard), as PX4's.
    pub manual_loss_except: u8,
    /// Follow Me: height (FLW_TGT_HT), distance (FLW_TGT_DST), angle from the target's
    /// course (FLW_TGT_FA, deg, 180 behind), altitude mode (FLW_TGT_ALT_M), speed limit
    /// (FLW_TGT_MAX_VEL), responsiveness (FLW_TGT_RS, 0 raw .. 1 smoothest).
    pub follow_height_m: f64,
    pub follow_distance_m: f64,
    pub follow_angle_deg: f64,
    pub follow_alt_mode: u8,
    pub follow_max_vel_mps: f64,
    pub follow_responsiveness: f64,
    /// MAVLink 2 signing (MAV_SIGN_CFG): 0 off; 1 or 2, with a key stored, every frame sent
    /// is signed and unsigned ones are dropped (PX4: 1 "except on USB", which SITL has not).
    pub signing: u8,
    /// The position estimate invalid this long in the air starts the position-loss failsafe
    /// (a descent), s (COM_POS_FS_DELAY).
    pub position_loss_delay_s: f64,
    /// Battery warning levels, charge left 0..1: low (BAT_LOW_THR), critical (BAT_CRIT_THR),
    /// emergency (BAT_EMERGEN_THR).
    pub battery_low: f64,
    pub battery_critical: f64,
    pub battery_emergency: f64,
    /// What a critical and an emergency battery do, PX4's code (COM_LOW_BAT_ACT): 0 warn,
    /// 2 land, 3 return at critical and land at emergency.
    pub low_battery_action: u8,
    /// Failure detector: roll (FD_FAIL_R) and pitch (FD_FAIL_P) limits, deg, and how long
    /// beyond them (FD_FAIL_R_TTRI, FD_FAIL_P_TTRI), s, before flight termination.
    pub fd_fail_roll_deg: f64,
    pub fd_fail_pitch_deg: f64,
    pub fd_fail_roll_time_s: f64,
    pub fd_fail_pitch_time_s: f64,
    /// CBRK_FLIGHTTERM: 121212 disables flight termination (PX4's own default); 0 here.
    pub flight_termination_breaker: u32,
    /// Mission feasibility at upload: the first waypoint at most this far from home (or
    /// the vehicle in the air), m; 0 off (MIS_DIST_1WP).
    pub mission_first_wp_max_m: f64,
    /// ... and consecutive waypoints at most this far apart, m; 0 off (MIS_DIST_WPS).
    pub mission_wp_spacing_max_m: f64,
    /// The pack's capacity, mAh; -1 unknown (learned in flight) (BAT1_CAPACITY; the stock
    /// vehicle files set their pack's).
    pub battery_capacity_mah: f64,
    /// The current expected in flight before the in-flight average is known, A
    /// (BAT_AVRG_CURRENT; the vehicle files set their hover current).
    pub battery_average_current_a: f64,
    /// What a flight time left below the return's safe estimate does (COM_FLTT_LOW_ACT):
    /// 0 nothing, 1 warn, 3 return.
    pub flight_time_low_action: u8,
    /// The return's safe estimate: this factor times the time, plus the margin, s
    /// (RTL_TIME_FACTOR, RTL_TIME_MARGIN).
    pub rtl_time_factor: f64,
    pub rtl_time_margin_s: f64,
}

impl CommanderParams {
    /// The flight-time estimate's parameters.
    pub fn flight_time(&self) -> super::flight_time::FlightTimeParams {
        super::flight_time::FlightTimeParams {
            capacity_mah: self.battery_capacity_mah,
            average_current_a: self.battery_average_current_a,
            rtl_time_factor: self.rtl_time_factor,
            rtl_time_margin_s: self.rtl_time_margin_s,
        }
    }
}

/// CBRK_FLIGHTTERM's value that disables flight termination.
pub const FLIGHT_TERMINATION_DISABLED: u32 = 121_212;

impl Default for CommanderParams {
    fn default() -> Self {
        Self {
            disarm_land_s: 2.0,
            disarm_preflight_s: 10.0,
            link_loss_s: 10.0,
            link_loss_action: FailsafeAction::None,
            fence_action: FailsafeAction::Warn,
            fence_max_horizontal_m: 0.0,
            fence_max_vertical_m: 0.0,
            offboard_loss_s: 1.0,
            offboard_loss_action: 0,
            failure_injection: false,
            manual_loss_s: 0.5,
            manual_loss_action: FailsafeAction::Return,
            manual_loss_except: 0,
            follow_height_m: 8.0,
            follow_distance_m: 8.0,
            follow_angle_deg: 180.0,
            follow_alt_mode: 0,
            follow_max_vel_mps: 10.0,
            follow_responsiveness: 0.1,
            signing: 0,
            position_loss_delay_s: 1.0,
            battery_low: 0.15,
            battery_critical: 0.07,
            battery_emergency: 0.05,
            low_battery_action: 0,
            fd_fail_roll_deg: 60.0,
            fd_fail_pitch_deg: 60.0,
            fd_fail_roll_time_s: 0.3,
            fd_fail_pitch_time_s: 0.3,
            flight_termination_breaker: 0,
            mission_first_wp_max_m: 900.0,
            mission_wp_spacing_max_m: 900.0,
            battery_capacity_mah: -1.0,
            battery_average_current_a: 15.0,
            flight_time_low_action: 3,
            rtl_time_factor: 1.1,
            rtl_time_margin_s: 100.0,
        }
    }
}

/// COM_OBL_RC_ACT's codes. PX4's 0-2 (Position, Altitude, Manual) hand the vehicle to the
/// sticks when MANUAL_CONTROL is streaming; with no manual control input they hold position, as
/// 5 (Hold) does. 6 (terminate) and 7 (disarm) are not offered.
const OFFBOARD_LOSS_ACTIONS: &[(i32, &str)] = &[
    (0, "position mode (hold without sticks)"),
    (1, "altitude mode (hold without sticks)"),
    (2, "manual mode (hold without sticks)"),
    (3, "return"),
    (4, "land"),
    (5, "hold"),
];

/// FLW_TGT_ALT_M's codes (the ground is flat here: terrain following is the fixed height).
const FOLLOW_ALT_MODES: &[(i32, &str)] = &[
    (0, "2D, fixed height above home"),
    (1, "2D with terrain (flat: as 0)"),
    (2, "3D, above the target"),
];

/// NAV_RCL_ACT's codes (PX4's 5, terminate, and 6, lockdown, are not offered).
const MANUAL_LOSS_ACTIONS: &[(i32, &str)] = &[(1, "hold"), (2, "return"), (3, "land")];

/// The stick mode COM_OBL_RC_ACT's `code` hands over to when the sticks are there.
pub fn offboard_loss_stick_mode(code: u8) -> Option<FlightMode> {
    match code {
        0 => Some(FlightMode::Position),
        1 => Some(FlightMode::Altitude),
        2 => Some(FlightMode::Manual),
        _ => None,
    }
}

/// What COM_OBL_RC_ACT's `code` does here without sticks.
pub fn offboard_loss_action(code: u8) -> FailsafeAction {
    match code {
        3 => FailsafeAction::Return,
        4 => FailsafeAction::Land,
        _ => FailsafeAction::Hold,
    }
}

/// COM_LOW_BAT_ACT's codes (PX4's; its 1 is not defined).
/// COM_FLTT_LOW_ACT's codes (PX4's; 2 is not used there either).
const FLIGHT_TIME_LOW_ACTIONS: &[(i32, &str)] = &[(0, "none"), (1, "warning"), (3, "return")];

const LOW_BATTERY_ACTIONS: &[(i32, &str)] = &[
    (0, "warning"),
    (2, "land"),
    (3, "return at critical level, land at emergency level"),
];

/// MAV_SIGN_CFG's codes (PX4's; SITL has no USB, so 1 and 2 do the same).
const SIGNING_MODES: &[(i32, &str)] = &[
    (0, "disabled"),
    (1, "enabled (except on USB)"),
    (2, "always"),
];
/// NAV_DLL_ACT's codes.
const LINK_LOSS_ACTIONS: &[(i32, &str)] = &[(0, "none"), (1, "hold"), (2, "return"), (3, "land")];
/// GF_ACTION's codes (4, terminate, is not offered).
const FENCE_ACTIONS: &[(i32, &str)] = &[
    (0, "none"),
    (1, "warn"),
    (2, "hold"),
    (3, "return"),
    (5, "land"),
];

impl CommanderParams {
    pub const PARAMS: &'static [ParamSpec<Self>] = &[
        real(
            "COM_DISARM_LAND",
            "s",
            0.1,
            20.0,
            "Disarm this long after landing",
            |p| p.disarm_land_s,
            |p, v| p.disarm_land_s = v,
        ),
        real(
            "COM_DISARM_PRFLT",
            "s",
            0.0,
            60.0,
            "Disarm if no take-off this long after arming (0 = never)",
            |p| p.disarm_preflight_s,
            |p, v| p.disarm_preflight_s = v,
        ),
        real(
            "COM_DL_LOSS_T",
            "s",
            5.0,
            300.0,
            "Ground-station silence that counts as link loss",
            |p| p.link_loss_s,
            |p, v| p.link_loss_s = v,
        ),
        choice(
            "NAV_DLL_ACT",
            LINK_LOSS_ACTIONS,
            "Link-loss action",
            |p| f64::from(p.link_loss_action.link_loss_code()),
            |p, v| p.link_loss_action = FailsafeAction::from_link_loss_param(v as u8),
        ),
        choice(
            "GF_ACTION",
            FENCE_ACTIONS,
            "Geofence breach action",
            |p| f64::from(p.fence_action.fence_code()),
            |p, v| p.fence_action = FailsafeAction::from_fence_param(v as u8),
        ),
        real(
            "GF_MAX_HOR_DIST",
            "m",
            0.0,
            10_000.0,
            "Largest distance from home (0 = off)",
            |p| p.fence_max_horizontal_m,
            |p, v| p.fence_max_horizontal_m = v,
        ),
        real(
            "GF_MAX_VER_DIST",
            "m",
            0.0,
            10_000.0,
            "Largest height above home (0 = off)",
            |p| p.fence_max_vertical_m,
            |p, v| p.fence_max_vertical_m = v,
        ),
        real(
            "COM_OF_LOSS_T",
            "s",
            0.1,
            60.0,
            "Offboard setpoints older than this are lost (simulated time)",
            |p| p.offboard_loss_s,
            |p, v| p.offboard_loss_s = v,
        ),
        choice(
            "COM_OBL_RC_ACT",
            OFFBOARD_LOSS_ACTIONS,
            "Offboard-loss action",
            |p| f64::from(p.offboard_loss_action),
            |p, v| p.offboard_loss_action = v as u8,
        ),
        real(
            "COM_RC_LOSS_T",
            "s",
            0.1,
            35.0,
            "MANUAL_CONTROL older than this is lost (simulated time)",
            |p| p.manual_loss_s,
            |p, v| p.manual_loss_s = v,
        ),
        choice(
            "NAV_RCL_ACT",
            MANUAL_LOSS_ACTIONS,
            "Manual-control loss action (the stick modes, and the others unless COM_RCL_EXCEPT)",
            |p| f64::from(p.manual_loss_action.manual_loss_code()),
            |p, v| p.manual_loss_action = FailsafeAction::from_manual_loss_param(v as u8),
        ),
        integer(
            "COM_RCL_EXCEPT",
            0.0,
            7.0,
            "Modes in which manual-control loss is ignored (bits: 0 Mission, 1 Hold and Takeoff, 2 Offboard; only when sticks were there at arming)",
            |p| f64::from(p.manual_loss_except),
            |p, v| p.manual_loss_except = v as u8,
        ),
        // What QGroundControl's PX4 setup pages read (AirframeComponent, SensorsComponent,
        // PX4RadioComponent); read-only: the simulated vehicle needs no setup.
        fixed(
            "SYS_AUTOSTART",
            4001.0,
            "Airframe: 4001, PX4's generic quadrotor x (the vehicle file says which)",
            |_| 4001.0,
        ),
        fixed(
            "CAL_GYRO0_ID",
            1_310_988.0,
            "Device id of the simulated gyroscope (calibrated: nothing to do)",
            |_| 1_310_988.0,
        ),
        fixed(
            "CAL_ACC0_ID",
            1_310_988.0,
            "Device id of the simulated accelerometer (calibrated: nothing to do)",
            |_| 1_310_988.0,
        ),
        fixed(
            "CAL_MAG0_ID",
            197_388.0,
            "Device id of the simulated magnetometer (calibrated: nothing to do)",
            |_| 197_388.0,
        ),
        fixed(
            "COM_RC_IN_MODE",
            1.0,
            "Stick input: 1, MAVLink MANUAL_CONTROL only (no RC receiver)",
            |_| 1.0,
        ),
        real(
            "FLW_TGT_HT",
            "m",
            1.0,
            500.0,
            "Follow Me height above home (altitude mode 2: above the target)",
            |p| p.follow_height_m,
            |p, v| p.follow_height_m = v,
        ),
        real(
            "FLW_TGT_DST",
            "m",
            1.0,
            500.0,
            "Follow Me horizontal distance from the target",
            |p| p.follow_distance_m,
            |p, v| p.follow_distance_m = v,
        ),
        real(
            "FLW_TGT_FA",
            "deg",
            -180.0,
            180.0,
            "Follow Me angle from the target's course (0 ahead, 90 right, 180 behind)",
            |p| p.follow_angle_deg,
            |p, v| p.follow_angle_deg = v,
        ),
        choice(
            "FLW_TGT_ALT_M",
            FOLLOW_ALT_MODES,
            "Follow Me altitude mode",
            |p| f64::from(p.follow_alt_mode),
            |p, v| p.follow_alt_mode = v as u8,
        ),
        real(
            "FLW_TGT_MAX_VEL",
            "m/s",
            0.0,
            20.0,
            "Follow Me largest speed fed forward from the target's",
            |p| p.follow_max_vel_mps,
            |p, v| p.follow_max_vel_mps = v,
        ),
        real(
            "FLW_TGT_RS",
            "",
            0.0,
            1.0,
            "Follow Me smoothing of the target's position (0 none .. 1 most)",
            |p| p.follow_responsiveness,
            |p, v| p.follow_responsiveness = v,
        ),
        choice(
            "MAV_SIGN_CFG",
            SIGNING_MODES,
            "MAVLink 2 signing, with a key set (SETUP_SIGNING or the data directory's signing.key): frames signed, unsigned ones dropped but HEARTBEAT and RADIO_STATUS",
            |p| f64::from(p.signing),
            |p, v| p.signing = v as u8,
        ),
        real(
            "COM_POS_FS_DELAY",
            "s",
            1.0,
            100.0,
            "Position estimate invalid this long in the air: descend (and land where it returns)",
            |p| p.position_loss_delay_s,
            |p, v| p.position_loss_delay_s = v,
        ),
        real(
            "BAT_LOW_THR",
            "",
            0.12,
            0.5,
            "Battery low: warn at this charge left (fraction)",
            |p| p.battery_low,
            |p, v| p.battery_low = v,
        ),
        real(
            "BAT_CRIT_THR",
            "",
            0.05,
            0.5,
            "Battery critical: COM_LOW_BAT_ACT at this charge left (fraction)",
            |p| p.battery_critical,
            |p, v| p.battery_critical = v,
        ),
        real(
            "BAT_EMERGEN_THR",
            "",
            0.03,
            0.5,
            "Battery emergency: land at this charge left (fraction; with COM_LOW_BAT_ACT 2 or 3)",
            |p| p.battery_emergency,
            |p, v| p.battery_emergency = v,
        ),
        choice(
            "COM_LOW_BAT_ACT",
            LOW_BATTERY_ACTIONS,
            "What a critical and an emergency battery do",
            |p| f64::from(p.low_battery_action),
            |p, v| p.low_battery_action = v as u8,
        ),
        real(
            "BAT1_CAPACITY",
            "mAh",
            -1.0,
            100_000.0,
            "Battery capacity (-1: unknown, learned in flight from the charge drawn)",
            |p| p.battery_capacity_mah,
            |p, v| p.battery_capacity_mah = v,
        ),
        real(
            "BAT_AVRG_CURRENT",
            "A",
            0.0,
            500.0,
            "Current expected in flight, until the in-flight average is known (0: unknown)",
            |p| p.battery_average_current_a,
            |p, v| p.battery_average_current_a = v,
        ),
        choice(
            "COM_FLTT_LOW_ACT",
            FLIGHT_TIME_LOW_ACTIONS,
            "What a flight time left below the return's safe estimate does",
            |p| f64::from(p.flight_time_low_action),
            |p, v| p.flight_time_low_action = v as u8,
        ),
        real(
            "RTL_TIME_FACTOR",
            "",
            1.0,
            2.0,
            "The return's safe estimate: this factor times its time (plus RTL_TIME_MARGIN)",
            |p| p.rtl_time_factor,
            |p, v| p.rtl_time_factor = v,
        ),
        real(
            "RTL_TIME_MARGIN",
            "s",
            0.0,
            3600.0,
            "The return's safe estimate: plus this margin",
            |p| p.rtl_time_margin_s,
            |p, v| p.rtl_time_margin_s = v,
        ),
        real(
            "FD_FAIL_R",
            "deg",
            60.0,
            180.0,
            "Failure detector: roll beyond this is a failure",
            |p| p.fd_fail_roll_deg,
            |p, v| p.fd_fail_roll_deg = v,
        ),
        real(
            "FD_FAIL_P",
            "deg",
            60.0,
            180.0,
            "Failure detector: pitch beyond this is a failure",
            |p| p.fd_fail_pitch_deg,
            |p, v| p.fd_fail_pitch_deg = v,
        ),
        real(
            "FD_FAIL_R_TTRI",
            "s",
            0.02,
            5.0,
            "Failure detector: roll beyond FD_FAIL_R this long terminates the flight",
            |p| p.fd_fail_roll_time_s,
            |p, v| p.fd_fail_roll_time_s = v,
        ),
        real(
            "FD_FAIL_P_TTRI",
            "s",
            0.02,
            5.0,
            "Failure detector: pitch beyond FD_FAIL_P this long terminates the flight",
            |p| p.fd_fail_pitch_time_s,
            |p, v| p.fd_fail_pitch_time_s = v,
        ),
        integer(
            "CBRK_FLIGHTTERM",
            0.0,
            121_212.0,
            "Circuit breaker: 121212 disables flight termination by the failure detector",
            |p| f64::from(p.flight_termination_breaker),
            |p, v| p.flight_termination_breaker = v as u32,
        ),
        real(
            "MIS_DIST_1WP",
            "m",
            0.0,
            10_000.0,
            "Largest distance from home (or the vehicle in the air) to a mission's first waypoint (0 = off)",
            |p| p.mission_first_wp_max_m,
            |p, v| p.mission_first_wp_max_m = v,
        ),
        real(
            "MIS_DIST_WPS",
            "m",
            0.0,
            10_000.0,
            "Largest distance between consecutive mission waypoints (0 = off)",
            |p| p.mission_wp_spacing_max_m,
            |p, v| p.mission_wp_spacing_max_m = v,
        ),
        flag(
            "SYS_FAILURE_EN",
            "Take MAV_CMD_INJECT_FAILURE (GPS, mag, baro, gyro, accel, battery, motor, simulator-link failures, made by the simulator; the MAVLink signal, by the autopilot)",
            |p| f64::from(u8::from(p.failure_injection)),
            |p, v| p.failure_injection = v != 0.0,
        ),
    ];
}
