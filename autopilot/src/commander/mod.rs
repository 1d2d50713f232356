//! The commander: arming, mode switching and failsafes, as a plain struct stepped with time
//! and the navigation state. What each mode flies is in [`crate::navigation::modes`]; the
//! commander enters, updates and leaves them, and applies what they ask for.
//!
//! * Arming is refused with a reason until the pre-arm checks pass (the caller says what is
//!   missing: estimator, sensors, home); force-arming (param2 = 21196) skips them.
//! * Home is set when the position first becomes valid and again at arming, as PX4 does.
//! * After landing the motors idle for COM_DISARM_LAND, then disarm; armed on the ground
//!   without a take-off for COM_DISARM_PRFLT also disarms.
//! * Failsafes (geofence, ground-station loss) switch modes as their parameters say.
//!
//! Everything a ground station should hear about is queued as [`VehicleEvent`]s.

pub mod failsafe;
pub mod flight_time;
pub mod params;

use link::geo::wrap_pi;
use link::geo::{Geodetic, LocalFrame};
use missions::item::MissionItem;
use nalgebra::Vector3;

use crate::estimation::eskf::validator::SensorFaults;
use crate::navigation::mission::{executor::mission_ned, CrossTrack, MissionExecutor};
use crate::navigation::modes::{
    follow::{Follow, FollowConfig, FollowTarget},
    hold::Hold,
    land::Land,
    manual::{ManualMode, Sticks},
    mission as mission_mode,
    offboard::{Offboard, OffboardSetpoint, OffboardTarget},
    orbit::{Orbit, OrbitCircle, OrbitYaw},
    rtl::Return,
    takeoff::TakeoffMode,
    ActiveMode, ModeContext, ModeOutput, ModeRequest, ModeStep,
};
use crate::navigation::planning::explore::LocalMap;
use crate::navigation::planning::route::{exclusion_zones, RouteParams, RoutePlanner};
use crate::navigation::NavParams;
use crate::types::{NavState, PositionSetpoint};
pub use crate::vehicle::{
    Calibration, CommandOutcome, FailsafeAction, FailsafeEvent, FlightMode, Home, LandedState,
    MissionProgress, OffboardAttitude, OffboardFrame, OffboardInput, Severity, SimFault,
    VehicleCommand, VehicleEvent,
};
pub use params::CommanderParams;

/// Force value of COMPONENT_ARM_DISARM param2 (PX4 and MAVSDK).
pub const FORCE_MAGIC: f64 = 21196.0;
/// Yaw setpoint slew rate, rad/s.
const YAW_RATE_RADPS: f64 = 1.0;

/// What the commander wants from the controllers this step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Demand {
    /// Disarmed: motors off.
    Off,
    /// Armed on the ground: motors at idle.
    Idle,
    /// Fly this setpoint. `landing` arms the ground-contact logic of the land detector.
    Fly {
        setpoint: PositionSetpoint,
        landing: bool,
    },
    /// Offboard, or a manual attitude mode: fly this attitude (or these body rates) at this
    /// thrust, the position loops bypassed. `landing` arms the land detector.
    Attitude {
        setpoint: OffboardAttitude,
        landing: bool,
    },
}

/// Where the vehicle is, for the commander.
#[derive(Debug, Clone, PartialEq)]
enum Flight {
    /// On the ground (disarmed, or armed and idle).
    Ground,
    /// Off the ground in a mode (taking off, flying or landing).
    Air(ActiveMode),
    /// Landed, motors idle until the disarm delay.
    Landed { since_s: f64 },
}

/// The modes' view of the commander, built from its fields (so that the mission executor
/// can be borrowed mutably beside it).
macro_rules! mode_context {
    ($c:ident, $in_air:expr) => {
        match (&$c.nav, &$c.local) {
            (Some(nav), Some(local)) => Some(ModeContext {
                t_s: $c.t_s,
                nav,
                local,
                home: $c.home.as_ref(),
                params: &$c.params,
                cruise_override: $c.cruise_override,
                last_setpoint_ned_m: $c.last_setpoint.map(|s| s.pos_ned_m),
                yaw_sp_rad: $c.yaw_sp,
                landed: $c.landed,
                in_air: $in_air,
                route: $c.route.active().then_some(&$c.route),
                explore: $c.explore.as_ref(),
            }),
            _ => None,
        }
    };
}

#[derive(Debug, Clone)]
pub struct Commander {
    params: NavParams,
    cfg: CommanderParams,
    mode: FlightMode,
    armed: bool,
    armed_at_s: f64,
    flight: Flight,
    home: Option<Home>,
    mission: MissionExecutor,
    /// DO_CHANGE_SPEED / command override of MPC_XY_CRUISE.
    cruise_override: Option<f64>,
    yaw_sp: Option<f64>,
    last_setpoint: Option<PositionSetpoint>,
    events: Vec<VehicleEvent>,
    t_s: f64,
    nav: Option<NavState>,
    local: Option<LocalFrame>,
    /// The caller's pre-arm verdict (None = ready).
    prearm_failure: Option<String>,
    /// The land detector's verdict at the last step.
    landed: bool,
    failsafes: failsafe::Failsafes,
    fence_items: Vec<missions::item::FenceItem>,
    /// `fence_items` placed in the local frame (built at the first update after a change).
    fence: Option<failsafe::Fence>,
    gcs_silence_s: Option<f64>,
    /// The known obstacles (a world, the fence's exclusion zones) and how to plan around them.
    route: RoutePlanner,
    /// Exploring: the map built from the range sensor (the world's bounds only, at first).
    explore: Option<LocalMap>,
    /// Mean square of the distance from the position setpoint while flying on it, m^2 (an
    /// exponential average over [`TRACKING_TAU_S`]).
    tracking_ms_m2: f64,
    /// The latest offboard setpoint, in the local frame, and when it came (s).
    offboard: Option<(f64, OffboardSetpoint)>,
    /// The offboard stream was lost while in OFFBOARD (cleared by the next setpoint).
    offboard_lost: bool,
    /// Failures for the simulator to make (MAV_CMD_INJECT_FAILURE), sent with the next answer.
    sim_faults: Vec<SimFault>,
    /// A calibration under way: what, when it started (s), and the last tenth said.
    calibration: Option<(Calibration, f64, u32)>,
    /// The latest sticks (MANUAL_CONTROL) and when they came, s.
    manual: Option<(f64, Sticks)>,
    /// Manual control was lost (cleared by the next input).
    manual_lost: bool,
    /// Sticks were streaming when the vehicle armed (a manual-control loss outside the stick
    /// modes counts only then, as PX4 ignores it for a flight armed without them).
    manual_at_arming: bool,
    /// The latest FOLLOW_TARGET, in the local frame.
    follow_target: Option<FollowTarget>,
    /// The state source's aiding at the latest step.
    aiding: Aiding,
    /// Since when the position estimate is invalid in the air, s.
    position_invalid_since_s: Option<f64>,
    /// The position-loss failsafe is active (descending on the attitude and the barometer).
    position_lost: bool,
    /// The battery's charge left at the latest step (None: no reading), and the worst warning
    /// level reached in this flight (it does not recover while armed, as PX4's).
    battery_remaining: Option<f64>,
    battery_level: BatteryLevel,
    /// The flight time left on the battery (from its draw).
    flight_time: flight_time::FlightTime,
    /// The flight-time-low failsafe has started in this flight.
    flight_time_low: bool,
    /// The battery's reading was there and has stopped.
    battery_lost: bool,
    /// Since when roll or pitch is beyond FD_FAIL_R / FD_FAIL_P in the air, s (each its own).
    roll_beyond_since_s: Option<f64>,
    pitch_beyond_since_s: Option<f64>,
    /// The flight was terminated in the air (motors stopped; not a landing). Cleared at arming.
    terminated: bool,
}

/// PX4's battery warning levels.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Default)]
pub enum BatteryLevel {
    #[default]
    Ok,
    Low,
    Critical,
    Emergency,
}

impl BatteryLevel {
    /// The level of `remaining` (0..1) under the thresholds of `c`.
    pub fn of(remaining: f64, c: &CommanderParams) -> Self {
        if remaining < c.battery_emergency {
            Self::Emergency
        } else if remaining < c.battery_critical {
            Self::Critical
        } else if remaining < c.battery_low {
            Self::Low
        } else {
            Self::Ok
        }
    }
}

/// What the state source is aided by, for the commander's failsafes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Aiding {
    /// The position estimate is valid (aided within EKF2_NOAID_TOUT, its sigma within bounds).
    pub position: bool,
    /// GPS fixes are being accepted.
    pub gps: bool,
    /// Sensors the estimator found stuck, implausible or inconsistent (and does not use).
    pub faults: SensorFaults,
}

impl Aiding {
    /// Truth, or a healthy GPS-aided estimate.
    pub const FULL: Self = Self {
        position: true,
        gps: true,
        faults: SensorFaults {
            gyro: None,
            accel: None,
            mag: None,
            baro: None,
            gps: None,
        },
    };
}

/// How long a gyro, barometer or level calibration runs, s of simulated time.
pub const CALIBRATION_S: f64 = 2.0;

/// Time constant of the tracking-error average the planner's uncertainty uses, s.
const TRACKING_TAU_S: f64 = 3.0;

impl Commander {
    pub fn new(params: NavParams, cfg: CommanderParams) -> Self {
        Self {
            params,
            cfg,
            mode: FlightMode::Hold,
            armed: false,
            armed_at_s: 0.0,
            flight: Flight::Ground,
            home: None,
            mission: MissionExecutor::default(),
            cruise_override: None,
            yaw_sp: None,
            last_setpoint: None,
            events: Vec::new(),
            t_s: 0.0,
            nav: None,
            local: None,
            prearm_failure: Some("no navigation state yet".into()),
            landed: false,
            failsafes: failsafe::Failsafes::default(),
            fence_items: Vec::new(),
            fence: None,
            gcs_silence_s: None,
            route: RoutePlanner::new(None, 0.0, RouteParams::default()),
            explore: None,
            tracking_ms_m2: 0.0,
            offboard: None,
            offboard_lost: false,
            sim_faults: Vec::new(),
            calibration: None,
            manual: None,
            manual_lost: false,
            manual_at_arming: false,
            follow_target: None,
            aiding: Aiding::FULL,
            position_invalid_since_s: None,
            position_lost: false,
            battery_remaining: None,
            battery_level: BatteryLevel::Ok,
            flight_time: flight_time::FlightTime::default(),
            flight_time_low: false,
            battery_lost: false,
            roll_beyond_since_s: None,
            pitch_beyond_since_s: None,
            terminated: false,
        }
    }

    /// The obstacles to plan around and how (the core builds it from the world file, the
    /// vehicle's body radius and the PLN_* parameters); the fence's zones are added to it.
    pub fn set_route_planner(&mut self, mut route: RoutePlanner) {
        route.set_zones(self.route.zones().to_vec());
        self.route = route;
    }

    pub fn set_route_params(&mut self, p: RouteParams) {
        self.route.set_params(p);
    }

    /// Explore a world known only by its bounds: mission waypoints are flown with online
    /// replanning on the map the range sensor builds.
    pub fn set_explore(&mut self, map: LocalMap) {
        self.explore = Some(map);
    }

    pub fn explore_map(&self) -> Option<&LocalMap> {
        self.explore.as_ref()
    }

    pub fn explore_map_mut(&mut self) -> Option<&mut LocalMap> {
        self.explore.as_mut()
    }

    pub fn route_planner(&self) -> &RoutePlanner {
        &self.route
    }

    /// The uploaded fence plan (placed in the local frame once there is one).
    pub fn set_fence(&mut self, items: Vec<missions::item::FenceItem>) {
        for (seq, it) in items.iter().enumerate() {
            if let missions::item::FenceItem::Circle {
                zone: missions::item::FenceZone::Inclusion { .. },
                radius_m,
                ..
            } = it
            {
                if *radius_m <= 0.0 {
                    self.text(
                        Severity::Warning,
                        format!(
                            "Fence item {seq}: an inclusion circle of radius 0 holds nothing, \
                             not even home: ignored"
                        ),
                    );
                }
            }
        }
        self.fence_items = items;
        self.fence = None;
        // Placed now when the frame is known, so that a mission uploaded next is checked
        // against the new zones.
        if let Some(local) = self.local {
            self.fence = Some(failsafe::Fence::new(&self.fence_items, &local));
            self.route
                .set_zones(exclusion_zones(&self.fence_items, &local));
        }
    }

    /// Wall-clock time since any ground station was heard (`None`: never), for the link-loss
    /// failsafe; the node measures it.
    pub fn set_gcs_silence(&mut self, s: Option<f64>) {
        self.gcs_silence_s = s;
    }

    /// The geofence to draw, NED at home's height: the uploaded fence's first zone, else the
    /// GF_MAX_HOR_DIST circle around home; empty when there is neither (or no home yet).
    pub fn fence_outline_ned_m(&self) -> Vec<Vector3<f64>> {
        let Some(home) = self.home else {
            return Vec::new();
        };
        let outline = self
            .fence
            .as_ref()
            .and_then(failsafe::Fence::first_outline)
            .or_else(|| {
                let r = self.cfg.fence_max_horizontal_m;
                (r > 0.0).then(|| failsafe::circle(&home.ned.xy(), r))
            })
            .unwrap_or_default();
        outline
            .iter()
            .map(|p| Vector3::new(p.x, p.y, home.ned.z))
            .collect()
    }

    /// Failsafes active now: (link lost, geofence breached).
    pub fn failsafes_active(&self) -> (bool, bool) {
        (self.failsafes.link_lost(), self.failsafes.fence_breached())
    }

    /// GPS loss and return (said), and the position-loss failsafe: with the position invalid
    /// in the air for COM_POS_FS_DELAY, descend (PX4's Descend); once it is valid again, land
    /// where the vehicle is (PX4 leaves Descend for Land when Land becomes possible).
    fn watch_aiding(&mut self, t_s: f64, before: Aiding, now: Aiding) {
        let in_air = self.in_air();
        if in_air && before.gps && !now.gps {
            self.text(
                Severity::Warning,
                "GPS lost: dead reckoning on the IMU (EKF2_NOAID_TOUT)",
            );
        }
        if in_air && !before.gps && now.gps {
            self.text(Severity::Info, "GPS regained");
        }
        if now.position || !in_air {
            self.position_invalid_since_s = None;
        } else {
            self.position_invalid_since_s.get_or_insert(t_s);
        }
        let lost_for = self.position_invalid_since_s.map(|s| t_s - s);
        if !self.position_lost && lost_for.is_some_and(|d| d >= self.cfg.position_loss_delay_s) {
            self.position_lost = true;
            let text = format!(
                "Failsafe: position estimate lost for {:.1} s (COM_POS_FS_DELAY), descending",
                self.cfg.position_loss_delay_s
            );
            self.say_failsafe(
                Severity::Critical,
                "position_lost",
                FailsafeAction::Land,
                true,
                text,
            );
            self.flight = Flight::Air(ActiveMode::Land(Land::descend()));
            self.set_mode(FlightMode::Land);
        } else if self.position_lost && now.position {
            self.position_lost = false;
            let text = "Position estimate regained: landing here".to_string();
            self.say_failsafe(
                Severity::Info,
                "position_lost",
                FailsafeAction::Land,
                false,
                text,
            );
            if matches!(self.flight, Flight::Air(ActiveMode::Land(l)) if l.is_descend()) {
                self.enter_from_context(false, |ctx, _| ActiveMode::Land(Land::here(ctx)));
            }
        }
    }

    /// The estimator's sensor checks: each fault found is said and recorded, with what the
    /// vehicle does about it in the air (PX4's answer to each, as far as one sensor of each
    /// kind allows):
    /// * gyro: nothing can stand in for it: flight termination (unless CBRK_FLIGHTTERM);
    /// * accelerometer: the estimator flies on a stand-in (the specific force of unaccelerated
    ///   flight) corrected by GPS and barometer: land;
    /// * magnetometer: heading on the gyro and the GPS velocity: carry on;
    /// * barometer: height on the GPS: carry on;
    /// * GPS: not used; the estimator dead-reckons and the position-loss failsafe (COM_POS_FS_DELAY)
    ///   acts if it does not come back.
    ///
    /// A sensor that passes its checks again is said to be back. Returns whether the vehicle
    /// was terminated.
    fn watch_sensors(&mut self, before: SensorFaults, now: SensorFaults) -> bool {
        let mut terminate = false;
        for ((name, was), (_, is)) in before.iter().zip(now.iter()) {
            let (label, kind) = match name {
                "gyro" => ("Gyro", "gyro_failure"),
                "accel" => ("Accelerometer", "accel_failure"),
                "mag" => ("Magnetometer", "mag_failure"),
                "baro" => ("Barometer", "baro_failure"),
                _ => ("GPS", "gps_failure"),
            };
            match (was, is) {
                (None, Some(f)) => {
                    let breaker =
                        self.cfg.flight_termination_breaker == params::FLIGHT_TERMINATION_DISABLED;
                    let (sev, action, doing) = match name {
                        _ if !self.armed => {
                            (Severity::Critical, FailsafeAction::Warn, "arming refused")
                        }
                        "gyro" if !breaker => (
                            Severity::Emergency,
                            FailsafeAction::Terminate,
                            "no attitude without it: flight termination, motors off",
                        ),
                        "gyro" => (
                            Severity::Emergency,
                            FailsafeAction::Warn,
                            "no attitude without it (CBRK_FLIGHTTERM: no termination)",
                        ),
                        "accel" if !self.position_lost => (
                            Severity::Critical,
                            FailsafeAction::Land,
                            "flying on a stand-in, landing",
                        ),
                        "mag" => (
                            Severity::Warning,
                            FailsafeAction::Warn,
                            "heading on the gyro and GPS",
                        ),
                        "baro" => (Severity::Warning, FailsafeAction::Warn, "height from GPS"),
                        "gps" => (
                            Severity::Critical,
                            FailsafeAction::Warn,
                            "not used, dead reckoning",
                        ),
                        _ => (Severity::Critical, FailsafeAction::Warn, "landing"),
                    };
                    let text = format!("{label} failed: {}; {doing}", f.describe(name));
                    self.say_failsafe(sev, kind, action, true, text);
                    match action {
                        FailsafeAction::Terminate => terminate = true,
                        FailsafeAction::Land if self.mode != FlightMode::Land => {
                            self.failsafe_action(FailsafeAction::Land)
                        }
                        _ => {}
                    }
                }
                (Some(_), None) => {
                    let text = format!("{label} passes its checks again: in use");
                    self.say_failsafe(Severity::Info, kind, FailsafeAction::Warn, false, text);
                }
                _ => {}
            }
        }
        if terminate {
            self.failsafe_action(FailsafeAction::Terminate);
        }
        terminate
    }

    /// PX4's failure detector: roll beyond FD_FAIL_R for FD_FAIL_R_TTRI, or pitch beyond
    /// FD_FAIL_P for FD_FAIL_P_TTRI, in the air, is a vehicle out of control (a quadrotor that
    /// lost a rotor tumbles): flight termination stops the motors (unless CBRK_FLIGHTTERM is
    /// 121212), saying which motor the controller was driving hardest (the lost one: the
    /// controller asks it for the thrust it no longer makes). Returns whether it terminated.
    /// As PX4's, it does not watch ACRO: there nothing holds the attitude, and a flip is the
    /// pilot's.
    fn detect_attitude_failure(&mut self, t_s: f64, nav: &NavState, motors: &[f64; 4]) -> bool {
        let c = &self.cfg;
        if !self.in_air()
            || self.mode == FlightMode::Acro
            || c.flight_termination_breaker == params::FLIGHT_TERMINATION_DISABLED
        {
            self.roll_beyond_since_s = None;
            self.pitch_beyond_since_s = None;
            return false;
        }
        let (roll, pitch, _) = nav.attitude.euler_angles();
        let (roll, pitch) = (roll.to_degrees(), pitch.to_degrees());
        let since = |beyond: bool, at: &mut Option<f64>| {
            if beyond {
                Some(t_s - *at.get_or_insert(t_s))
            } else {
                *at = None;
                None
            }
        };
        let roll_for = since(
            roll.abs() > c.fd_fail_roll_deg,
            &mut self.roll_beyond_since_s,
        );
        let pitch_for = since(
            pitch.abs() > c.fd_fail_pitch_deg,
            &mut self.pitch_beyond_since_s,
        );
        let why = match (roll_for, pitch_for) {
            (Some(d), _) if d >= c.fd_fail_roll_time_s => format!(
                "roll {roll:.0} deg beyond FD_FAIL_R {:.0} deg for {:.1} s",
                c.fd_fail_roll_deg, c.fd_fail_roll_time_s
            ),
            (_, Some(d)) if d >= c.fd_fail_pitch_time_s => format!(
                "pitch {pitch:.0} deg beyond FD_FAIL_P {:.0} deg for {:.1} s",
                c.fd_fail_pitch_deg, c.fd_fail_pitch_time_s
            ),
            _ => return false,
        };
        let (hardest, u) = motors
            .iter()
            .copied()
            .enumerate()
            .max_by(|a, b| a.1.total_cmp(&b.1))
            .unwrap_or((0, 0.0));
        let suspect = if u >= 0.95 {
            format!(
                "; motor {} commanded {:.0} %: likely failed",
                hardest + 1,
                u * 100.0
            )
        } else {
            String::new()
        };
        let text = format!("Critical failure: {why}{suspect}; flight termination, motors off");
        self.say_failsafe(
            Severity::Emergency,
            "attitude_failure",
            FailsafeAction::Terminate,
            true,
            text,
        );
        self.roll_beyond_since_s = None;
        self.pitch_beyond_since_s = None;
        self.failsafe_action(FailsafeAction::Terminate);
        true
    }

    /// The battery's warning level: said once per level reached; at critical and emergency
    /// COM_LOW_BAT_ACT acts (2: land; 3: return at critical, land at emergency; 0: warn).
    /// A landing already under way is left alone, and so is the position-loss descent.
    fn watch_battery(&mut self) {
        let Some(r) = self.battery_remaining else {
            return;
        };
        let level = BatteryLevel::of(r, &self.cfg);
        if level <= self.battery_level {
            return;
        }
        self.battery_level = level;
        let pct = |v: f64| format!("{:.0} %", v * 100.0);
        let c = &self.cfg;
        let action = match (level, c.low_battery_action) {
            (BatteryLevel::Ok | BatteryLevel::Low, _) | (_, 0) => FailsafeAction::Warn,
            (BatteryLevel::Critical, 3) => FailsafeAction::Return,
            _ => FailsafeAction::Land,
        };
        let (kind, what, threshold) = match level {
            BatteryLevel::Low => ("battery_low", "Low battery", ("BAT_LOW_THR", c.battery_low)),
            BatteryLevel::Critical => (
                "battery_critical",
                "Critical battery",
                ("BAT_CRIT_THR", c.battery_critical),
            ),
            _ => (
                "battery_emergency",
                "Emergency battery",
                ("BAT_EMERGEN_THR", c.battery_emergency),
            ),
        };
        let in_air = self.in_air();
        let doing = match action {
            _ if !self.armed => "",
            FailsafeAction::Return if in_air => "returning to launch",
            FailsafeAction::Land if in_air => "landing",
            _ if level == BatteryLevel::Low || !in_air => "",
            _ => "land now (COM_LOW_BAT_ACT 0: warning only)",
        };
        let text = format!(
            "{what}: {} left ({} {}){}{doing}",
            pct(r),
            threshold.0,
            pct(threshold.1),
            if doing.is_empty() { "" } else { ", " },
        );
        let sev = if level == BatteryLevel::Low {
            Severity::Warning
        } else {
            Severity::Critical
        };
        self.say_failsafe(sev, kind, action, true, text);
        let landing = self.mode == FlightMode::Land || self.position_lost;
        match action {
            _ if !in_air || landing => {}
            FailsafeAction::Return if self.mode != FlightMode::Return => {
                self.failsafe_action(FailsafeAction::Return)
            }
            FailsafeAction::Land => self.failsafe_action(FailsafeAction::Land),
            _ => {}
        }
    }

    /// PX4's remaining-flight-time failsafe: in the air, the flight time left on the battery
    /// (its charge at the in-flight average current) below the return's safe estimate
    /// (RTL_TIME_FACTOR x its time + RTL_TIME_MARGIN) returns home (COM_FLTT_LOW_ACT 3) or
    /// warns (1), once per flight; a return or landing already under way is left alone.
    fn watch_flight_time(&mut self, nav: &NavState) {
        let c = &self.cfg;
        if self.flight_time_low || c.flight_time_low_action == 0 || !self.in_air() {
            return;
        }
        let (Some(r), Some(home)) = (self.battery_remaining, self.home.as_ref()) else {
            return;
        };
        let p = c.flight_time();
        let Some(left) = self.flight_time.time_left_s(r, &p) else {
            return;
        };
        let need = flight_time::with_safety(
            flight_time::return_time_s(&nav.pos_ned_m, &home.ned, &self.params),
            &p,
        );
        if left >= need {
            return;
        }
        self.flight_time_low = true;
        let under_way =
            matches!(self.mode, FlightMode::Return | FlightMode::Land) || self.position_lost;
        let action = if c.flight_time_low_action == 3 && !under_way {
            FailsafeAction::Return
        } else {
            FailsafeAction::Warn
        };
        let text = format!(
            "Remaining flight time low: {left:.0} s left, a return needs {need:.0} s \
             (RTL_TIME_FACTOR {:.1}, RTL_TIME_MARGIN {:.0} s){}",
            p.rtl_time_factor,
            p.rtl_time_margin_s,
            if action == FailsafeAction::Return {
                ": returning"
            } else {
                ""
            }
        );
        self.say_failsafe(Severity::Critical, "flight_time_low", action, true, text);
        if action == FailsafeAction::Return {
            self.failsafe_action(FailsafeAction::Return);
        }
    }

    /// The flight time left on the battery now, s (None: no reading, or its capacity or
    /// current unknown).
    pub fn flight_time_left_s(&self) -> Option<f64> {
        self.flight_time
            .time_left_s(self.battery_remaining?, &self.cfg.flight_time())
    }

    /// Why the battery refuses arming: at or below its critical level (PX4 arms on a low one,
    /// with a warning).
    pub fn battery_prearm_failure(&self) -> Option<String> {
        let r = self.battery_remaining?;
        (BatteryLevel::of(r, &self.cfg) >= BatteryLevel::Critical).then(|| {
            format!(
                "battery at {:.0} % (BAT_CRIT_THR {:.0} %)",
                r * 100.0,
                self.cfg.battery_critical * 100.0
            )
        })
    }

    /// The last disarm was a flight termination in the air (the vehicle falls; not landed).
    pub fn terminated(&self) -> bool {
        self.terminated
    }

    /// The battery's warning level reached in this flight.
    pub fn battery_level(&self) -> BatteryLevel {
        self.battery_level
    }

    /// Says a failsafe's start or end to the pilot and queues it for the log and the report.
    fn say_failsafe(
        &mut self,
        sev: Severity,
        kind: &'static str,
        action: FailsafeAction,
        active: bool,
        text: String,
    ) {
        self.text(sev, text.clone());
        self.record_failsafe(kind, action, active, text);
    }

    /// Queues a failsafe's start or end for the log and the report (nothing said).
    fn record_failsafe(
        &mut self,
        kind: &'static str,
        action: FailsafeAction,
        active: bool,
        text: String,
    ) {
        self.events.push(VehicleEvent::Failsafe(FailsafeEvent {
            kind,
            action,
            active,
            text,
        }));
    }

    /// The position-loss failsafe is descending (no mode that needs a position is taken).
    pub fn position_lost(&self) -> bool {
        self.position_lost
    }

    fn run_failsafes(&mut self, nav: &NavState) {
        if self.position_lost {
            // A fence or a return on a position nobody knows: the descent goes on.
            return;
        }
        let in_air = self.in_air() && self.above_ground(nav);
        let Some(fence) = self.fence.as_ref() else {
            return;
        };
        let p = failsafe::FailsafeParams {
            link_loss_s: self.cfg.link_loss_s,
            link_loss_action: self.cfg.link_loss_action,
            fence_action: self.cfg.fence_action,
            fence_max_horizontal_m: self.cfg.fence_max_horizontal_m,
            fence_max_vertical_m: self.cfg.fence_max_vertical_m,
        };
        let input = failsafe::FailsafeInput {
            t_s: self.t_s,
            in_air,
            pos_ned_m: nav.pos_ned_m,
            home_ned_m: self.home.map(|h| h.ned),
            gcs_silence_s: self.gcs_silence_s,
            fence,
        };
        let events = self.failsafes.check(&p, &input);
        for ev in events {
            let sev = if ev.active {
                Severity::Critical
            } else {
                Severity::Info
            };
            self.text(sev, ev.text.clone());
            if ev.active {
                self.failsafe_action(ev.action);
            }
            self.events.push(VehicleEvent::Failsafe(ev));
        }
    }

    /// What a failsafe does, in the air.
    fn failsafe_action(&mut self, action: FailsafeAction) {
        let outcome = match action {
            // Already in Hold (a reposition flies in Hold): stop the move here.
            FailsafeAction::Hold if self.mode == FlightMode::Hold => {
                if let Some(ctx) = self.context() {
                    let hold = Hold::enter(&ctx);
                    self.flight = Flight::Air(ActiveMode::Hold(hold));
                }
                None
            }
            FailsafeAction::Hold => Some(self.switch_mode(FlightMode::Hold)),
            FailsafeAction::Return => match self.switch_mode(FlightMode::Return) {
                CommandOutcome::Accepted => Some(CommandOutcome::Accepted),
                _ => Some(self.switch_mode(FlightMode::Land)),
            },
            FailsafeAction::Land => Some(self.switch_mode(FlightMode::Land)),
            FailsafeAction::Terminate => {
                self.terminated = self.in_air();
                self.disarm("flight termination");
                None
            }
            FailsafeAction::None | FailsafeAction::Warn | FailsafeAction::Pilot => None,
        };
        if let Some(CommandOutcome::Denied(w) | CommandOutcome::Failed(w)) = outcome {
            self.text(Severity::Critical, format!("Failsafe action failed: {w}"));
        }
    }

    /// The navigation's parameters the modes fly with.
    pub fn params(&self) -> &NavParams {
        &self.params
    }

    /// The commander's own (disarming, failsafes).
    pub fn commander_params(&self) -> &CommanderParams {
        &self.cfg
    }

    pub fn set_params(&mut self, nav: NavParams, cfg: CommanderParams) {
        self.params = nav;
        self.cfg = cfg;
    }

    /// The position setpoint flown at the last step (None on the ground).
    pub fn last_setpoint(&self) -> Option<&PositionSetpoint> {
        self.last_setpoint.as_ref()
    }

    pub fn mode(&self) -> FlightMode {
        self.mode
    }

    pub fn armed(&self) -> bool {
        self.armed
    }

    pub fn home(&self) -> Option<&Home> {
        self.home.as_ref()
    }

    /// The navigation state of the latest step.
    pub fn nav(&self) -> Option<&NavState> {
        self.nav.as_ref()
    }

    /// The local frame of the latest step.
    pub fn local_frame(&self) -> Option<&LocalFrame> {
        self.local.as_ref()
    }

    pub fn landed_state(&self) -> LandedState {
        match &self.flight {
            Flight::Ground | Flight::Landed { .. } => LandedState::OnGround,
            Flight::Air(m) => m.landed_state(self.mission.landed_state()),
        }
    }

    pub fn in_air(&self) -> bool {
        !matches!(self.landed_state(), LandedState::OnGround)
    }

    /// Current mission item, item count and state, for MISSION_CURRENT.
    pub fn mission_status(&self) -> (u16, u16, MissionProgress) {
        self.mission.status()
    }

    pub fn mission_items(&self) -> &[MissionItem] {
        self.mission.items()
    }

    /// The cruise speed in force, m/s.
    pub fn cruise_mps(&self) -> f64 {
        self.cruise_override.unwrap_or(self.params.cruise_mps)
    }

    /// Everything queued since the last call.
    pub fn drain_events(&mut self) -> Vec<VehicleEvent> {
        std::mem::take(&mut self.events)
    }

    /// Queues a STATUSTEXT for the ground stations.
    pub fn say(&mut self, sev: Severity, s: impl Into<String>) {
        self.text(sev, s);
    }

    fn text(&mut self, sev: Severity, s: impl Into<String>) {
        self.events.push(VehicleEvent::Text(sev, s.into()));
    }

    fn set_mode(&mut self, m: FlightMode) {
        if self.mode != m {
            self.mode = m;
            self.events.push(VehicleEvent::ModeChanged(m));
        }
    }

    /// What the modes see now (`None` before the first navigation state).
    fn context(&self) -> Option<ModeContext<'_>> {
        let in_air = self.in_air();
        mode_context!(self, in_air)
    }

    /// Applies what a mode asked for and queues what it said.
    fn apply(&mut self, out: ModeOutput) {
        self.events.extend(out.events);
        for r in out.requests {
            match r {
                ModeRequest::SetCruise(v) => self.cruise_override = v,
                ModeRequest::SetHome(h) => self.home = Some(h),
                ModeRequest::SetYaw(y) => self.yaw_sp = Some(y),
                ModeRequest::HoldAt(p) => {
                    self.flight = Flight::Air(ActiveMode::Hold(Hold::At(p)));
                    self.set_mode(FlightMode::Hold);
                }
            }
        }
    }

    /// A new mission replaced the stored one (a completed upload or a restart's reload).
    pub fn set_mission(&mut self, items: Vec<MissionItem>) {
        let hold_at = self
            .in_mission_mode()
            .then(|| self.context().map(|c| c.hold_position()))
            .flatten();
        let mut out = ModeOutput::default();
        self.mission.replace(items, hold_at, &mut out);
        self.apply(out);
    }

    fn in_mission_mode(&self) -> bool {
        matches!(self.flight, Flight::Air(ActiveMode::Mission))
    }

    fn set_home_here(&mut self) {
        if let (Some(nav), Some(local)) = (self.nav, self.local) {
            let geo = local.to_geodetic(&nav.pos_ned_m);
            self.home = Some(Home {
                geo,
                ned: nav.pos_ned_m,
            });
            self.events.push(VehicleEvent::HomeSet(geo));
        }
    }

    fn set_home_at(&mut self, geo: Geodetic) {
        if let Some(local) = self.local {
            self.home = Some(Home {
                geo,
                ned: local.to_ned(&geo),
            });
            self.events.push(VehicleEvent::HomeSet(geo));
        }
    }

    /// The mission's positions in the local NED frame, by seq (empty before home is set).
    pub fn mission_waypoints_ned(&self) -> Vec<(u32, Vector3<f64>)> {
        (0..self.mission.items().len())
            .filter_map(|i| Some((i as u32, self.mission_item_ned(i)?)))
            .collect()
    }

    /// The local NED position of mission item `seq`, where it has one (and home is set).
    pub fn mission_item_ned(&self, seq: usize) -> Option<Vector3<f64>> {
        let p = self.mission.items().get(seq)?.position()?;
        Some(mission_ned(self.local.as_ref()?, self.home.as_ref()?, &p))
    }

    /// Handles a ground-station command.
    pub fn command(&mut self, cmd: VehicleCommand) -> CommandOutcome {
        use CommandOutcome::*;
        if self.position_lost && self.armed && cmd.needs_position() {
            return Denied(
                "Denied: no position estimate (descending until it returns or the vehicle lands)"
                    .into(),
            );
        }
        match cmd {
            VehicleCommand::Arm { force } => self.arm(force),
            VehicleCommand::Disarm { force } => {
                if !self.armed {
                    return Accepted;
                }
                if self.in_air() && !force {
                    return Denied("Disarming denied: not landed (force with 21196)".into());
                }
                self.disarm(if force {
                    "forced by ground station"
                } else {
                    "by ground station"
                });
                Accepted
            }
            VehicleCommand::SetMode(m) => self.switch_mode(m),
            VehicleCommand::Takeoff { alt_amsl_m } => {
                if !self.armed {
                    return Denied("Takeoff denied: disarmed (arm first)".into());
                }
                let rel = match alt_amsl_m {
                    Some(a) => {
                        let home_alt = self.home.map_or(0.0, |h| h.geo.alt_amsl_m);
                        if a > home_alt {
                            a - home_alt
                        } else {
                            return Denied(format!(
                                "Takeoff denied: altitude {a:.1} m AMSL is not above home ({home_alt:.1} m)"
                            ));
                        }
                    }
                    None => self.params.takeoff_alt_m,
                };
                if matches!(self.flight, Flight::Air(ActiveMode::Takeoff(_))) {
                    return Accepted;
                }
                self.start_takeoff(rel);
                self.set_mode(FlightMode::Takeoff);
                Accepted
            }
            VehicleCommand::Land => self.switch_mode(FlightMode::Land),
            VehicleCommand::Return => self.switch_mode(FlightMode::Return),
            VehicleCommand::MissionStart { first } => {
                if self.mission.is_empty() {
                    return Denied("Mission start denied: no mission uploaded".into());
                }
                if let Some(f) = first {
                    let mut out = ModeOutput::default();
                    let r = self.mission.start_from(f, &mut out);
                    self.apply(out);
                    if let Err(e) = r {
                        return Denied(format!("Mission start denied: {e}"));
                    }
                }
                self.switch_mode(FlightMode::Mission)
            }
            VehicleCommand::Reposition {
                lat_lon,
                alt_amsl_m,
                yaw_rad,
            } => {
                if !self.in_air() {
                    return Denied("Reposition denied: not flying".into());
                }
                let Some(ctx) = self.context() else {
                    return TemporarilyRejected("Reposition: no position estimate".into());
                };
                let here = ctx.local.to_geodetic(&ctx.hold_position());
                let target = Geodetic {
                    lat_deg: lat_lon.map_or(here.lat_deg, |l| l.0),
                    lon_deg: lat_lon.map_or(here.lon_deg, |l| l.1),
                    alt_amsl_m: alt_amsl_m.unwrap_or(here.alt_amsl_m),
                };
                let to = ctx.local.to_ned(&target);
                let yaw = yaw_rad.unwrap_or_else(|| ctx.current_yaw());
                let mut out = ModeOutput::default();
                let hold = match Hold::reposition(&ctx, to, yaw, &mut out) {
                    Ok(h) => h,
                    Err(why) => return Denied(format!("Reposition denied: {why}")),
                };
                self.apply(out);
                self.enter(ActiveMode::Hold(hold), false);
                self.set_mode(FlightMode::Hold);
                Accepted
            }
            VehicleCommand::ChangeSpeed(v) => {
                match v {
                    Some(v) if !(v.is_finite() && v > 0.0 && v <= 20.0) => {
                        return Denied(format!("Speed {v} m/s is out of range (0, 20]"))
                    }
                    _ => self.cruise_override = v,
                }
                Accepted
            }
            VehicleCommand::SetHome(g) => {
                match g {
                    None => self.set_home_here(),
                    Some(g) => self.set_home_at(g),
                }
                if self.home.is_none() {
                    return TemporarilyRejected("Home not set: no position estimate yet".into());
                }
                Accepted
            }
            VehicleCommand::Orbit {
                radius_m,
                speed_mps,
                yaw_behaviour,
                center_lat_lon,
                alt_amsl_m,
            } => self.orbit(
                radius_m,
                speed_mps,
                yaw_behaviour,
                center_lat_lon,
                alt_amsl_m,
            ),
            VehicleCommand::Calibrate(what) => self.calibrate(what),
            VehicleCommand::InjectFailure {
                unit,
                kind,
                instance,
            } => {
                if !self.cfg.failure_injection {
                    return Denied("Failure injection denied: SYS_FAILURE_EN is 0".into());
                }
                match SimFault::from_mavlink(unit, kind, instance) {
                    Ok(f) => {
                        self.sim_faults.push(f);
                        self.text(Severity::Warning, format!("Failure injected: {f}"));
                        Accepted
                    }
                    Err(why) => Denied(format!("Failure injection denied: {why}")),
                }
            }
            VehicleCommand::SetMissionCurrent(seq) => {
                let mut out = ModeOutput::default();
                let r = self.mission.set_current(seq, &mut out);
                self.apply(out);
                match r {
                    Ok(()) => Accepted,
                    Err(e) => Denied(format!("Set current denied: {e}")),
                }
            }
        }
    }

    /// Leaves the mode being flown (the mission pauses when `pause`) and flies `next`.
    fn enter(&mut self, next: ActiveMode, pause: bool) {
        if self.in_mission_mode() {
            let mut out = ModeOutput::default();
            mission_mode::exit(&mut self.mission, pause, &mut out);
            self.apply(out);
        }
        self.flight = Flight::Air(next);
    }

    /// [`Self::enter`]s the mode `make` sets up from the current context (nothing without a
    /// navigation state), applying what it asked for on the way in.
    fn enter_from_context(
        &mut self,
        pause: bool,
        make: impl FnOnce(&ModeContext<'_>, &mut ModeOutput) -> ActiveMode,
    ) {
        let mut out = ModeOutput::default();
        if let Some(ctx) = self.context() {
            let next = make(&ctx, &mut out);
            self.apply(out);
            self.enter(next, pause);
        }
    }

    fn arm(&mut self, force: bool) -> CommandOutcome {
        if self.armed {
            return CommandOutcome::Accepted;
        }
        if !force {
            if let Some(why) = &self.prearm_failure {
                return CommandOutcome::Denied(format!("Arming denied: {why}"));
            }
        }
        if self.nav.is_none() {
            return CommandOutcome::TemporarilyRejected(
                "Arming denied: no navigation state".into(),
            );
        }
        if let Some(why) = self.battery_prearm_failure().filter(|_| !force) {
            return CommandOutcome::Denied(format!("Arming denied: {why}"));
        }
        if self.mode == FlightMode::Offboard && !self.offboard_signal() {
            return CommandOutcome::Denied(
                "Arming denied: Offboard mode without offboard setpoints".into(),
            );
        }
        if self.mode.on_sticks() && !self.manual_signal() {
            return CommandOutcome::Denied(format!(
                "Arming denied: {} mode without manual control input",
                self.mode
            ));
        }
        self.armed = true;
        self.manual_at_arming = self.manual_signal();
        self.terminated = false;
        self.armed_at_s = self.t_s;
        self.set_home_here();
        self.events.push(VehicleEvent::Armed);
        self.text(Severity::Info, "Armed");
        self.flight = Flight::Ground;
        // A mode selected while disarmed starts now.
        match self.mode {
            FlightMode::Takeoff => self.start_takeoff(self.params.takeoff_alt_m),
            FlightMode::Mission => {
                let _ = self.start_mission();
            }
            _ => {}
        }
        CommandOutcome::Accepted
    }

    fn disarm(&mut self, why: &str) {
        if self.in_mission_mode() {
            let mut out = ModeOutput::default();
            mission_mode::exit(&mut self.mission, false, &mut out);
            self.apply(out);
        }
        self.armed = false;
        self.flight = Flight::Ground;
        self.last_setpoint = None;
        self.yaw_sp = None;
        self.events.push(VehicleEvent::Disarmed(why.to_string()));
        self.text(Severity::Info, format!("Disarmed ({why})"));
        if self.mode != FlightMode::Mission {
            self.set_mode(FlightMode::Hold);
        }
    }

    fn switch_mode(&mut self, m: FlightMode) -> CommandOutcome {
        use CommandOutcome::*;
        if m == self.mode && self.armed {
            // Idempotent (MAVSDK resends). A mission that completed may be restarted from
            // MISSION_SET_CURRENT only.
            return Accepted;
        }
        match m {
            FlightMode::Hold => {
                if self.in_air() {
                    self.enter_from_context(true, |ctx, _| ActiveMode::Hold(Hold::enter(ctx)));
                }
                self.set_mode(m);
            }
            FlightMode::Takeoff => {
                if self.armed && !self.in_air() {
                    self.start_takeoff(self.params.takeoff_alt_m);
                } else if self.in_air() {
                    self.enter_from_context(false, |ctx, _| {
                        ActiveMode::Takeoff(TakeoffMode::enter_in_air(ctx))
                    });
                }
                self.set_mode(m);
            }
            FlightMode::Mission => {
                if self.mission.is_empty() {
                    return Denied("Mission mode denied: no mission uploaded".into());
                }
                self.set_mode(m);
                if self.armed {
                    if let Err(e) = self.start_mission() {
                        return Denied(e);
                    }
                } else {
                    self.text(Severity::Info, "Mission mode: arm to start");
                }
            }
            FlightMode::Return => {
                if !self.in_air() {
                    return Denied("Return denied: not flying".into());
                }
                if self.home.is_none() {
                    return Denied("Return denied: no home position".into());
                }
                self.enter_from_context(false, |ctx, out| {
                    ActiveMode::Return(Return::enter(ctx, out))
                });
                self.set_mode(m);
            }
            FlightMode::Land => {
                if self.in_air() {
                    self.enter_from_context(false, |ctx, _| ActiveMode::Land(Land::enter(ctx)));
                }
                self.set_mode(m);
            }
            FlightMode::Orbit => {
                return Denied(
                    "Orbit is started with MAV_CMD_DO_ORBIT (radius, speed, centre)".into(),
                )
            }
            FlightMode::FollowMe => {
                if !self.in_air() {
                    return Denied("Follow Me denied: not flying (take off first)".into());
                }
                self.enter_from_context(true, |ctx, _| ActiveMode::Follow(Follow::enter(ctx)));
                self.set_mode(m);
            }
            FlightMode::Position
            | FlightMode::Altitude
            | FlightMode::Stabilized
            | FlightMode::Manual
            | FlightMode::Acro => {
                if !self.manual_signal() {
                    return Denied(format!(
                        "{m} mode denied: no manual control input (send MANUAL_CONTROL faster \
                         than COM_RC_LOSS_T first)"
                    ));
                }
                self.manual_lost = false;
                if self.in_air() {
                    self.enter_from_context(true, |ctx, _| {
                        ActiveMode::Manual(ManualMode::enter(ctx, m))
                    });
                }
                self.set_mode(m);
            }
            FlightMode::Offboard => {
                if !self.offboard_signal() {
                    return Denied(
                        "Offboard mode denied: no setpoints streaming (send SET_POSITION_TARGET_* \
                         faster than COM_OF_LOSS_T before switching)"
                            .into(),
                    );
                }
                self.offboard_lost = false;
                if self.in_air() {
                    self.enter_from_context(true, |ctx, _| {
                        ActiveMode::Offboard(Offboard::enter(ctx))
                    });
                }
                self.set_mode(m);
            }
        }
        Accepted
    }

    /// DO_ORBIT: a circle from the parts given, the current orbit's or the defaults for the
    /// rest; flown from where the vehicle is (it flies to the circle first).
    fn orbit(
        &mut self,
        radius_m: Option<f64>,
        speed_mps: Option<f64>,
        yaw_behaviour: Option<u8>,
        center_lat_lon: Option<(f64, f64)>,
        alt_amsl_m: Option<f64>,
    ) -> CommandOutcome {
        use crate::navigation::modes::orbit::RADIUS_RANGE_M;
        use CommandOutcome::*;
        if !self.in_air() {
            return Denied("Orbit denied: not flying".into());
        }
        let current = match &self.flight {
            Flight::Air(ActiveMode::Orbit(o)) => Some(o.circle),
            _ => None,
        };
        let radius = radius_m.or(current.map(|c| c.radius_m)).unwrap_or(10.0);
        if !(RADIUS_RANGE_M.0..=RADIUS_RANGE_M.1).contains(&radius.abs()) {
            return Denied(format!(
                "Orbit denied: radius (param1) {radius} m is outside {}..{} either way",
                RADIUS_RANGE_M.0, RADIUS_RANGE_M.1
            ));
        }
        let speed = speed_mps.or(current.map(|c| c.speed_mps)).unwrap_or(1.0);
        if !(speed.is_finite() && speed > 0.0) {
            return Denied(format!(
                "Orbit denied: speed (param2) {speed} m/s must be above 0"
            ));
        }
        let yaw = match yaw_behaviour {
            None => current.map_or(OrbitYaw::FaceCenter, |c| c.yaw),
            Some(code) => match OrbitYaw::from_code(code) {
                Some(y) => y,
                None => {
                    return Denied(format!(
                        "Orbit denied: yaw behaviour (param3) {code} is not 0-3 (4, on the sticks, \
                         has no manual control here)"
                    ))
                }
            },
        };
        let Some(ctx) = self.context() else {
            return TemporarilyRejected("Orbit: no position estimate".into());
        };
        let here = ctx.local.to_geodetic(&ctx.hold_position());
        let center_geo = Geodetic {
            lat_deg: center_lat_lon.map_or(
                current.map_or(here.lat_deg, |c| {
                    ctx.local.to_geodetic(&c.center_ned_m).lat_deg
                }),
                |l| l.0,
            ),
            lon_deg: center_lat_lon.map_or(
                current.map_or(here.lon_deg, |c| {
                    ctx.local.to_geodetic(&c.center_ned_m).lon_deg
                }),
                |l| l.1,
            ),
            alt_amsl_m: alt_amsl_m.unwrap_or(here.alt_amsl_m),
        };
        let circle = OrbitCircle {
            center_ned_m: ctx.local.to_ned(&center_geo),
            radius_m: radius,
            speed_mps: speed,
            yaw,
        };
        let orbit = Orbit::enter(&ctx, circle);
        let limit = orbit.speed_limit(&ctx);
        if limit < speed - 1e-6 {
            self.text(
                Severity::Info,
                format!(
                    "Orbit speed {speed:.1} m/s limited to {limit:.1} m/s on a {:.0} m radius",
                    radius.abs()
                ),
            );
        }
        self.enter(ActiveMode::Orbit(orbit), true);
        self.set_mode(FlightMode::Orbit);
        Accepted
    }

    /// MAV_CMD_PREFLIGHT_CALIBRATION, answered as PX4 SITL does in its `[cal]` STATUSTEXT
    /// protocol (what QGC's and MAVSDK's calibration pages parse): the gyro, the barometer and
    /// the level horizon run for [`CALIBRATION_S`] with progress, then are done; the
    /// accelerometer and the magnetometer need the vehicle turned through its orientations,
    /// which nobody can do to a simulated one, so they fail at once, saying so (the simulated
    /// sensors come calibrated). Refused armed or while another runs; all zeros cancels.
    fn calibrate(&mut self, what: Option<Calibration>) -> CommandOutcome {
        let Some(c) = what else {
            if self.calibration.take().is_some() {
                self.text(Severity::Info, "[cal] calibration cancelled");
            }
            return CommandOutcome::Accepted;
        };
        if self.armed {
            return CommandOutcome::Denied("Calibration denied: disarm first".into());
        }
        if let Some((running, _, _)) = self.calibration {
            return CommandOutcome::Denied(format!(
                "Calibration denied: the {} calibration is running",
                running.name()
            ));
        }
        self.text(
            Severity::Info,
            format!("[cal] calibration started: 2 {}", c.name()),
        );
        match c {
            Calibration::Accel | Calibration::Mag => {
                // One STATUSTEXT (50 characters) for the parsers, the reason after it.
                self.text(
                    Severity::Critical,
                    format!("[cal] calibration failed: {}: needs rotating", c.name()),
                );
                self.text(
                    Severity::Info,
                    "Calibration: a simulated vehicle cannot be turned through its \
                     orientations; its sensors come calibrated",
                );
            }
            _ => {
                self.text(Severity::Info, "[cal] progress <0>");
                self.calibration = Some((c, self.t_s, 0));
            }
        }
        CommandOutcome::Accepted
    }

    /// A calibration's progress each tenth of [`CALIBRATION_S`], then done.
    fn run_calibration(&mut self, t_s: f64) {
        let Some((c, since, said)) = self.calibration else {
            return;
        };
        let tenth = (((t_s - since) / CALIBRATION_S * 10.0).floor().max(0.0) as u32).min(10);
        if tenth > said {
            self.text(Severity::Info, format!("[cal] progress <{}>", tenth * 10));
            self.calibration = Some((c, since, tenth));
        }
        if tenth >= 10 {
            self.calibration = None;
            self.text(
                Severity::Info,
                format!("[cal] calibration done: {}", c.name()),
            );
        }
    }

    /// The failures injected since the last call, for the simulator.
    pub fn take_sim_faults(&mut self) -> Vec<SimFault> {
        std::mem::take(&mut self.sim_faults)
    }

    /// The circle being flown (ORBIT_EXECUTION_STATUS), as (centre, signed radius m).
    pub fn orbit_circle(&self) -> Option<(Geodetic, f64)> {
        match (&self.flight, &self.local) {
            (Flight::Air(ActiveMode::Orbit(o)), Some(local)) => {
                Some((local.to_geodetic(&o.circle.center_ned_m), o.circle.radius_m))
            }
            _ => None,
        }
    }

    /// An offboard setpoint (SET_POSITION_TARGET_LOCAL_NED or _GLOBAL_INT), placed in the local
    /// frame from where the vehicle is now. Taken in any mode (a companion streams before it
    /// switches to OFFBOARD); flown in OFFBOARD. `Err` says why it cannot be used (nothing
    /// changes).
    pub fn offboard_setpoint(&mut self, input: &OffboardInput) -> Result<(), String> {
        let (Some(nav), Some(local)) = (self.nav, self.local) else {
            return Err("no position estimate yet".into());
        };
        let target = offboard_target(input, &nav, &local, self.home.as_ref())?;
        self.take_offboard(OffboardSetpoint::Target(target));
        Ok(())
    }

    /// An offboard attitude or body-rate setpoint with a thrust (SET_ATTITUDE_TARGET).
    pub fn offboard_attitude(&mut self, a: &OffboardAttitude) {
        self.take_offboard(OffboardSetpoint::Attitude(*a));
    }

    fn take_offboard(&mut self, sp: OffboardSetpoint) {
        self.offboard = Some((self.t_s, sp));
        if self.offboard_lost && self.mode == FlightMode::Offboard {
            self.offboard_lost = false;
        }
    }

    /// FOLLOW_TARGET: where the target is (lat, lon deg, alt m AMSL) and its velocity NED (m/s;
    /// zero when not given); flown in Follow Me.
    pub fn follow_target_input(&mut self, position: Geodetic, vel_ned_mps: Vector3<f64>) {
        if let Some(local) = self.local {
            self.follow_target = Some(FollowTarget {
                t_s: self.t_s,
                pos_ned_m: local.to_ned(&position),
                vel_ned_mps,
            });
        }
    }

    /// MANUAL_CONTROL's sticks (x, y, r -1..1, z 0..1), taken in any mode; flown in the
    /// stick modes ([`FlightMode::on_sticks`]).
    pub fn manual_input(&mut self, sticks: Sticks) {
        self.manual = Some((self.t_s, sticks));
        self.manual_lost = false;
    }

    /// Sticks came within COM_RC_LOSS_T.
    pub fn manual_signal(&self) -> bool {
        self.manual
            .is_some_and(|(t, _)| self.t_s - t <= self.cfg.manual_loss_s)
    }

    /// The sticks gone for COM_RC_LOSS_T: NAV_RCL_ACT, once, in a stick mode; in the air in
    /// another mode too, as PX4, when they were there at arming and COM_RCL_EXCEPT does not
    /// except the mode (a return or a landing is already the safe end and goes on).
    fn check_manual_stream(&mut self) {
        if self.manual_lost || self.manual_signal() {
            return;
        }
        let except = self.cfg.manual_loss_except;
        let applies = match self.mode {
            m if m.on_sticks() => true,
            FlightMode::Return | FlightMode::Land => false,
            _ if !self.armed || !self.in_air() || !self.manual_at_arming => false,
            FlightMode::Mission => except & 1 == 0,
            FlightMode::Hold | FlightMode::Takeoff => except & 2 == 0,
            FlightMode::Offboard => except & 4 == 0,
            _ => true,
        };
        if !applies {
            return;
        }
        self.manual_lost = true;
        let action = self.cfg.manual_loss_action;
        let text = format!(
            "Manual control lost for {:.1} s (COM_RC_LOSS_T): {}",
            self.cfg.manual_loss_s,
            action.name()
        );
        self.stream_lost("manual_lost", action, text);
    }

    /// A command stream (offboard setpoints, sticks) went quiet in the mode that flies on it:
    /// say so, then `action` in the air (Hold on the ground), and record the failsafe.
    fn stream_lost(&mut self, kind: &'static str, action: FailsafeAction, text: String) {
        self.text(Severity::Critical, text.clone());
        if self.in_air() {
            self.failsafe_action(action);
        } else {
            self.set_mode(FlightMode::Hold);
        }
        self.record_failsafe(kind, action, true, text);
    }

    /// A setpoint came within COM_OF_LOSS_T.
    pub fn offboard_signal(&self) -> bool {
        self.offboard
            .is_some_and(|(t, _)| self.t_s - t <= self.cfg.offboard_loss_s)
    }

    /// In OFFBOARD with the stream gone for COM_OF_LOSS_T: COM_OBL_RC_ACT, once.
    fn check_offboard_stream(&mut self) {
        if self.mode != FlightMode::Offboard || self.offboard_lost || self.offboard_signal() {
            return;
        }
        self.offboard_lost = true;
        let code = self.cfg.offboard_loss_action;
        if let Some(m) = params::offboard_loss_stick_mode(code).filter(|_| self.manual_signal()) {
            // The pilot's sticks are there: PX4 hands the vehicle to them.
            let text = format!(
                "Offboard setpoints lost for {:.1} s (COM_OF_LOSS_T): {m} mode on the sticks",
                self.cfg.offboard_loss_s
            );
            self.text(Severity::Critical, text.clone());
            let mut action = FailsafeAction::Pilot;
            if let CommandOutcome::Denied(w) | CommandOutcome::Failed(w) = self.switch_mode(m) {
                self.text(Severity::Critical, format!("Failsafe action failed: {w}"));
                action = FailsafeAction::Hold;
                self.failsafe_action(action);
            }
            self.record_failsafe("offboard_lost", action, true, text);
            return;
        }
        let action = params::offboard_loss_action(code);
        let text = format!(
            "Offboard setpoints lost for {:.1} s (COM_OF_LOSS_T): {}",
            self.cfg.offboard_loss_s,
            action.name()
        );
        self.stream_lost("offboard_lost", action, text);
    }

    fn start_takeoff(&mut self, rel_alt_m: f64) {
        self.enter_from_context(false, |ctx, out| {
            ActiveMode::Takeoff(TakeoffMode::enter(ctx, rel_alt_m, out))
        });
    }

    fn start_mission(&mut self) -> Result<(), String> {
        let in_air = self.in_air();
        let mut out = ModeOutput::default();
        let r = match mode_context!(self, in_air) {
            Some(ctx) => mission_mode::enter(&mut self.mission, &ctx, &mut out),
            None => Err("no navigation state".into()),
        };
        self.apply(out);
        r?;
        self.flight = Flight::Air(ActiveMode::Mission);
        Ok(())
    }

    /// The latest cross-track deviation while flying a waypoint run.
    pub fn cross_track(&self) -> Option<&CrossTrack> {
        match self.flight {
            Flight::Air(ActiveMode::Mission) => self.mission.cross_track(),
            _ => None,
        }
    }

    /// The waypoint run being flown, as a polyline (NED, m).
    pub fn path(&self) -> Option<&[Vector3<f64>]> {
        match self.flight {
            Flight::Air(ActiveMode::Mission) => self.mission.path(),
            _ => None,
        }
    }

    /// Armed on the ground (or landed) in OFFBOARD, with a setpoint that asks to fly.
    fn offboard_lift_off(&self) -> bool {
        self.mode == FlightMode::Offboard
            && self.armed
            && matches!(self.flight, Flight::Ground | Flight::Landed { .. })
            && self.offboard_signal()
            && self
                .offboard
                .is_some_and(|(_, t)| t.wants_air(self.home.map_or(0.0, |h| h.ned.z)))
    }

    fn above_ground(&self, nav: &NavState) -> bool {
        self.home.map_or(0.0, |h| h.ned.z) - nav.pos_ned_m.z > 0.5
    }
}

/// Inputs of one commander step besides the navigation state.
#[derive(Debug, Clone, Copy)]
pub struct StepContext<'a> {
    pub local: &'a LocalFrame,
    /// Why arming would be refused now (`None` = ready to arm).
    pub prearm_failure: Option<&'a str>,
    /// The land detector confirmed touch-down.
    pub landed: bool,
    /// The state source's position uncertainty, m (the estimator's position sigma along its
    /// worst direction; 0 on truth).
    pub pos_sigma_m: f64,
    pub aiding: Aiding,
    /// The battery's charge left, 0..1 (None: no battery reading).
    pub battery_remaining: Option<f64>,
    /// ... and its draw (BATTERY_STATUS's current and charge drawn).
    pub battery_draw: Option<flight_time::BatteryDraw>,
    /// The motor commands of the previous step, 0..1 (for the failure detector's report).
    pub motors: [f64; 4],
}

impl Commander {
    /// One step at `t_s`: returns what the controllers should do.
    pub fn update(&mut self, t_s: f64, nav: &NavState, ctx: &StepContext<'_>) -> Demand {
        let dt = (t_s - self.t_s).clamp(0.0, 0.1);
        self.t_s = t_s;
        self.nav = Some(*nav);
        self.local = Some(*ctx.local);
        self.landed = ctx.landed;
        if self.fence.is_none() {
            self.fence = Some(failsafe::Fence::new(&self.fence_items, ctx.local));
            self.route
                .set_zones(exclusion_zones(&self.fence_items, ctx.local));
        }
        self.prearm_failure = ctx.prearm_failure.map(str::to_string);
        if self.home.is_none() && ctx.prearm_failure.is_none() {
            self.set_home_here();
        }
        self.track_uncertainty(dt, nav, ctx.pos_sigma_m);
        self.run_calibration(t_s);
        let aiding = std::mem::replace(&mut self.aiding, ctx.aiding);
        match (self.battery_remaining, ctx.battery_remaining) {
            (Some(_), None) => {
                self.battery_lost = true;
                self.say_failsafe(
                    Severity::Warning,
                    "battery_missing",
                    FailsafeAction::Warn,
                    true,
                    "Battery: no reading for 5 s; the battery levels and the flight time cannot \
                     act"
                    .into(),
                );
            }
            (None, Some(_)) if self.battery_lost => {
                self.battery_lost = false;
                self.say_failsafe(
                    Severity::Info,
                    "battery_missing",
                    FailsafeAction::Warn,
                    false,
                    "Battery reading back".into(),
                );
            }
            _ => {}
        }
        self.battery_remaining = ctx.battery_remaining;
        if let (Some(r), Some(d)) = (ctx.battery_remaining, ctx.battery_draw) {
            self.flight_time.update(dt, r, d, self.in_air());
        }
        if self.watch_sensors(aiding.faults, ctx.aiding.faults) {
            return Demand::Off;
        }
        if !self.armed {
            self.position_invalid_since_s = None;
            self.position_lost = false;
            self.flight_time_low = false;
            // Disarmed, a fresh pack starts the count again.
            let level = ctx
                .battery_remaining
                .map_or(BatteryLevel::Ok, |r| BatteryLevel::of(r, &self.cfg));
            self.battery_level = self.battery_level.min(level);
            self.watch_battery();
            return Demand::Off;
        }
        if self.detect_attitude_failure(t_s, nav, &ctx.motors) {
            return Demand::Off;
        }
        self.watch_aiding(t_s, aiding, ctx.aiding);
        self.watch_battery();
        self.watch_flight_time(nav);
        self.run_failsafes(nav);
        self.check_offboard_stream();
        self.check_manual_stream();
        let out = match self.fly(t_s) {
            Some(Err((setpoint, landing))) => {
                // The position and heading now, for a position setpoint or a mode after this.
                let yaw = nav.attitude.euler_angles().2;
                self.yaw_sp = Some(yaw);
                self.last_setpoint = Some(PositionSetpoint::hold(nav.pos_ned_m, yaw));
                return Demand::Attitude { setpoint, landing };
            }
            Some(Ok(flown)) => Some(flown),
            None => None,
        };
        match out {
            None => {
                self.last_setpoint = None;
                if self.armed {
                    Demand::Idle
                } else {
                    Demand::Off
                }
            }
            Some((mut sp, landing)) => {
                // Slew the yaw setpoint.
                let prev = self.yaw_sp.unwrap_or_else(|| nav.attitude.euler_angles().2);
                let err = wrap_pi(sp.yaw_rad - prev);
                let step = YAW_RATE_RADPS * dt;
                let yaw = wrap_pi(prev + err.clamp(-step, step));
                self.yaw_sp = Some(yaw);
                sp.yaw_rad = yaw;
                self.last_setpoint = Some(sp);
                Demand::Fly {
                    setpoint: sp,
                    landing,
                }
            }
        }
    }

    /// How far the vehicle may be from where it means to be, for the planner: the estimator's
    /// sigma and the RMS distance from the position setpoint seen in the air (not while a climb
    /// rate is flown instead of a position: take-off and landing).
    fn track_uncertainty(&mut self, dt: f64, nav: &NavState, pos_sigma_m: f64) {
        if let (true, Some(sp)) = (self.armed && self.in_air(), self.last_setpoint) {
            if sp.climb_override_mps.is_none() {
                let e2 = (nav.pos_ned_m - sp.pos_ned_m).norm_squared();
                let a = (dt / TRACKING_TAU_S).min(1.0);
                self.tracking_ms_m2 += a * (e2 - self.tracking_ms_m2);
            }
        }
        let u = (pos_sigma_m * pos_sigma_m + self.tracking_ms_m2).sqrt();
        self.route.set_uncertainty(u);
    }

    /// The setpoint of the mode being flown and whether it is a landing (`Err`: an attitude);
    /// `None` on the ground.
    fn fly(
        &mut self,
        t_s: f64,
    ) -> Option<Result<(PositionSetpoint, bool), (OffboardAttitude, bool)>> {
        if self.offboard_lift_off() {
            self.enter_from_context(false, |ctx, _| ActiveMode::Offboard(Offboard::enter(ctx)));
        }
        if self.mode.on_sticks()
            && self.armed
            && matches!(self.flight, Flight::Ground | Flight::Landed { .. })
            && self.manual_signal()
            && self.manual.is_some_and(|(_, s)| s.wants_air())
        {
            let mode = self.mode;
            self.enter_from_context(false, |ctx, _| {
                ActiveMode::Manual(ManualMode::enter(ctx, mode))
            });
        }
        let mode = match self.flight {
            Flight::Ground => {
                let limit = self.cfg.disarm_preflight_s;
                if limit > 0.0 && t_s - self.armed_at_s >= limit {
                    self.disarm("no take-off after arming");
                }
                return None;
            }
            Flight::Landed { since_s } => {
                if t_s - since_s >= self.cfg.disarm_land_s {
                    self.disarm("landed");
                }
                return None;
            }
            Flight::Air(_) => {
                let in_air = self.in_air();
                // The mode is taken out while it runs (it may hold a planned route) and put
                // back before its requests are applied.
                match std::mem::replace(&mut self.flight, Flight::Ground) {
                    Flight::Air(mode) => (mode, in_air),
                    _ => unreachable!("matched Air"),
                }
            }
        };
        let (mut mode, in_air) = mode;
        let mut out = ModeOutput::default();
        let step = mode_context!(self, in_air).map(|ctx| match &mut mode {
            ActiveMode::Takeoff(t) => t.update(&ctx, &mut out),
            ActiveMode::Hold(h) => h.update(&ctx),
            ActiveMode::Mission => mission_mode::update(&mut self.mission, &ctx, &mut out),
            ActiveMode::Return(r) => r.update(&ctx, &mut out),
            ActiveMode::Land(l) => l.update(&ctx),
            ActiveMode::Orbit(o) => o.update(&ctx),
            ActiveMode::Follow(f) => {
                let c = &self.cfg;
                let cfg = FollowConfig {
                    height_m: c.follow_height_m,
                    distance_m: c.follow_distance_m,
                    angle_deg: c.follow_angle_deg,
                    alt_mode: c.follow_alt_mode,
                    max_vel_mps: c.follow_max_vel_mps,
                    responsiveness: c.follow_responsiveness,
                };
                f.update(&ctx, self.follow_target.as_ref(), &cfg)
            }
            ActiveMode::Manual(m) => {
                let sticks = self.manual.map_or(Sticks::CENTRED, |(_, s)| s);
                m.update(&ctx, &sticks)
            }
            ActiveMode::Offboard(o) => match self.offboard {
                Some((_, target)) => o.update(&ctx, &target),
                None => ModeStep::hold(ctx.hold_position(), ctx.current_yaw()),
            },
        });
        // The mode's new state first: what it asked for may switch modes.
        self.flight = Flight::Air(mode);
        self.apply(out);
        let step = step?;
        match step {
            ModeStep::Fly { setpoint, landing } => Some(Ok((setpoint, landing))),
            ModeStep::Attitude { setpoint, landing } => Some(Err((setpoint, landing))),
            ModeStep::Touchdown => {
                self.flight = Flight::Landed { since_s: t_s };
                self.text(Severity::Info, "Landed");
                None
            }
        }
    }
}

/// Largest offboard position, m from the local origin (100 km), velocity, m/s, and
/// acceleration, m/s^2, taken: beyond them a setpoint is a mistake, not a flight.
const OFFBOARD_MAX_POS_M: f64 = 1e5;
const OFFBOARD_MAX_VEL_MPS: f64 = 100.0;
const OFFBOARD_MAX_ACC_MPS2: f64 = 100.0;

/// An offboard input in the local NED frame, from where the vehicle is (`nav`).
fn offboard_target(
    input: &OffboardInput,
    nav: &NavState,
    local: &LocalFrame,
    home: Option<&Home>,
) -> Result<OffboardTarget, String> {
    let heading = nav.attitude.euler_angles().2;
    let (c, s) = (heading.cos(), heading.sin());
    // Heading-aligned (forward, right, down) to NED; a horizontal pair with a NaN is uncontrolled.
    let rotate = |v: Vector3<f64>| {
        if v.x.is_finite() && v.y.is_finite() {
            Vector3::new(c * v.x - s * v.y, s * v.x + c * v.y, v.z)
        } else {
            Vector3::new(f64::NAN, f64::NAN, v.z)
        }
    };
    let p = input.position;
    let pos = match input.frame {
        OffboardFrame::LocalNed | OffboardFrame::BodyNed => p,
        OffboardFrame::LocalOffsetNed => nav.pos_ned_m + p,
        OffboardFrame::BodyOffsetNed => nav.pos_ned_m + rotate(p),
        OffboardFrame::GlobalAmsl | OffboardFrame::GlobalRelativeHome => {
            let here = local.to_geodetic(&nav.pos_ned_m);
            let base = match input.frame {
                OffboardFrame::GlobalAmsl => 0.0,
                _ => match home {
                    Some(h) => h.geo.alt_amsl_m,
                    None => return Err("an altitude above home, but no home yet".into()),
                },
            };
            let horizontal = p.x.is_finite() && p.y.is_finite();
            if horizontal
                && !(missions::error::LAT_RANGE_DEG.0..=missions::error::LAT_RANGE_DEG.1)
                    .contains(&p.x)
            {
                return Err(format!("latitude {} deg is out of range", p.x));
            }
            if horizontal
                && !(missions::error::LON_RANGE_DEG.0..=missions::error::LON_RANGE_DEG.1)
                    .contains(&p.y)
            {
                return Err(format!("longitude {} deg is out of range", p.y));
            }
            let g = Geodetic {
                lat_deg: if horizontal { p.x } else { here.lat_deg },
                lon_deg: if horizontal { p.y } else { here.lon_deg },
                alt_amsl_m: if p.z.is_finite() {
                    base + p.z
                } else {
                    here.alt_amsl_m
                },
            };
            let n = local.to_ned(&g);
            Vector3::new(
                if horizontal { n.x } else { f64::NAN },
                if horizontal { n.y } else { f64::NAN },
                if p.z.is_finite() { n.z } else { f64::NAN },
            )
        }
    };
    let body = matches!(
        input.frame,
        OffboardFrame::BodyNed | OffboardFrame::BodyOffsetNed
    );
    let (vel, acc) = if body {
        (rotate(input.velocity_mps), rotate(input.acceleration_mps2))
    } else {
        (input.velocity_mps, input.acceleration_mps2)
    };
    let check = |what: &str, v: &Vector3<f64>, max: f64, unit: &str| {
        for (i, axis) in ["north", "east", "down"].iter().enumerate() {
            if v[i].is_finite() && v[i].abs() > max {
                return Err(format!(
                    "{what} {axis} {:.3e} {unit} is beyond {max:.0e} {unit}",
                    v[i]
                ));
            }
        }
        Ok(())
    };
    check("position", &pos, OFFBOARD_MAX_POS_M, "m")?;
    check("velocity", &vel, OFFBOARD_MAX_VEL_MPS, "m/s")?;
    check("acceleration", &acc, OFFBOARD_MAX_ACC_MPS2, "m/s^2")?;
    Ok(OffboardTarget {
        pos_ned_m: pos,
        vel_ned_mps: vel,
        acc_ned_mps2: acc,
        yaw_rad: input.yaw_rad,
        yaw_rate_radps: input.yaw_rate_radps,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use missions::item::MissionPosition;
    use nalgebra::UnitQuaternion;

    const HOME: Geodetic = Geodetic {
        lat_deg: 47.397742,
        lon_deg: 8.545594,
        alt_amsl_m: 488.0,
    };

    /// A vehicle that is exactly where the commander asks (landing: sinks at the commanded
    /// rate until the ground at z = 0).
    struct Rig {
        c: Commander,
        local: LocalFrame,
        pos: Vector3<f64>,
        t: f64,
        landing_on_ground: bool,
        aiding: Aiding,
        battery: Option<f64>,
        draw: Option<flight_time::BatteryDraw>,
        /// The vehicle's roll, rad (level by default).
        roll: f64,
    }

    impl Rig {
        fn new() -> Self {
            Self {
                c: Commander::new(NavParams::default(), CommanderParams::default()),
                local: LocalFrame::new(HOME),
                pos: Vector3::zeros(),
                t: 0.0,
                landing_on_ground: false,
                aiding: Aiding::FULL,
                battery: None,
                draw: None,
                roll: 0.0,
            }
        }

        fn step(&mut self, dt: f64) -> Demand {
            self.t += dt;
            let nav = NavState {
                time_us: (self.t * 1e6) as u64,
                pos_ned_m: self.pos,
                vel_ned_mps: Vector3::zeros(),
                attitude: UnitQuaternion::from_euler_angles(self.roll, 0.0, 0.0),
                rates_frd_radps: Vector3::zeros(),
            };
            let d = self.c.update(
                self.t,
                &nav,
                &StepContext {
                    local: &self.local,
                    prearm_failure: None,
                    landed: self.landing_on_ground,
                    pos_sigma_m: 0.0,
                    aiding: self.aiding,
                    battery_remaining: self.battery,
                    battery_draw: self.draw,
                    motors: [0.5, 1.0, 0.4, 0.5],
                },
            );
            match d {
                Demand::Fly { setpoint, landing } => {
                    if let Some(v) = setpoint.climb_override_mps {
                        self.pos.x = setpoint.pos_ned_m.x;
                        self.pos.y = setpoint.pos_ned_m.y;
                        self.pos.z = (self.pos.z + v * dt).min(0.0);
                    } else {
                        self.pos = setpoint.pos_ned_m;
                    }
                    self.landing_on_ground = landing && self.pos.z >= -1e-9;
                }
                Demand::Attitude { landing, .. } => {
                    self.landing_on_ground = landing && self.pos.z >= -1e-9
                }
                _ => self.landing_on_ground = false,
            }
            d
        }

        /// Steps until `f` holds; panics after `limit_s`.
        fn until(&mut self, limit_s: f64, what: &str, f: impl Fn(&Self) -> bool) {
            let end = self.t + limit_s;
            while !f(self) {
                assert!(
                    self.t < end,
                    "{what}: not within {limit_s} s (pos {:?}, mode {})",
                    self.pos,
                    self.c.mode()
                );
                self.step(0.02);
            }
        }

        /// DO_REPOSITION to `ned` (horizontal; altitude kept).
        fn reposition(&mut self, ned: &Vector3<f64>) -> CommandOutcome {
            let g = self.local.to_geodetic(ned);
            self.c.command(VehicleCommand::Reposition {
                lat_lon: Some((g.lat_deg, g.lon_deg)),
                alt_amsl_m: None,
                yaw_rad: None,
            })
        }

        fn texts(&mut self) -> Vec<String> {
            self.c
                .drain_events()
                .into_iter()
                .filter_map(|e| match e {
                    VehicleEvent::Text(_, t) => Some(t),
                    _ => None,
                })
                .collect()
        }
    }

    fn wp(local: &LocalFrame, n: f64, e: f64, alt: f64) -> MissionItem {
        let g = local.to_geodetic(&Vector3::new(n, e, 0.0));
        MissionItem::NavWaypoint {
            position: MissionPosition::relative_home(g.lat_deg, g.lon_deg, alt),
            hold_s: 0.0,
            acceptance_radius_m: Some(1.0),
            pass_radius_m: 0.0,
            yaw_deg: None,
        }
    }

    #[test]
    fn return_climbs_to_rtl_return_alt_flies_home_lands_and_disarms() {
        let mut r = Rig::new();
        r.step(0.02);
        assert_eq!(
            r.c.command(VehicleCommand::Arm { force: false }),
            CommandOutcome::Accepted
        );
        r.c.command(VehicleCommand::Takeoff { alt_amsl_m: None });
        r.until(30.0, "takeoff", |r| {
            r.c.mode() == FlightMode::Hold && r.c.in_air()
        });
        assert!((r.pos.z + NavParams::default().takeoff_alt_m).abs() < 0.01);
        // Move away, then return.
        let away = HOME_OFFSET;
        r.reposition(&away);
        r.until(30.0, "reposition", |r| {
            (r.pos - Vector3::new(away.x, away.y, r.pos.z)).norm() < 0.01
        });
        assert_eq!(
            r.c.command(VehicleCommand::Return),
            CommandOutcome::Accepted
        );
        let rtl_alt = NavParams::default().rtl_return_alt_m;
        // Climb first, above the start point: horizontal position unchanged until at altitude.
        r.until(30.0, "climb", |r| r.pos.z <= -rtl_alt + 0.01);
        assert!((r.pos.x - away.x).abs() < 0.01 && (r.pos.y - away.y).abs() < 0.01);
        r.until(60.0, "return", |r| {
            r.pos.x.abs() < 0.01 && r.pos.y.abs() < 0.01
        });
        assert!(
            (r.pos.z + rtl_alt).abs() < 0.01,
            "returns at RTL_RETURN_ALT"
        );
        r.until(120.0, "landing", |r| {
            r.c.landed_state() == LandedState::OnGround
        });
        assert!(r.c.armed(), "motors idle until COM_DISARM_LAND");
        r.until(5.0, "auto-disarm", |r| !r.c.armed());
        let texts = r.texts();
        assert!(
            texts.iter().any(|t| t.contains("Disarmed (landed)")),
            "{texts:?}"
        );
    }

    const HOME_OFFSET: Vector3<f64> = Vector3::new(20.0, 10.0, 0.0);

    /// A rig hovering after a take-off, on the default parameters as `change` sets them.
    fn airborne_rig(change: impl FnOnce(&mut CommanderParams)) -> Rig {
        let mut params = CommanderParams::default();
        change(&mut params);
        let mut r = Rig::new();
        r.c.set_params(NavParams::default(), params);
        r.step(0.02);
        r.c.command(VehicleCommand::Arm { force: false });
        r.c.command(VehicleCommand::Takeoff { alt_amsl_m: None });
        r.until(30.0, "takeoff", |r| {
            r.c.mode() == FlightMode::Hold && r.c.in_air()
        });
        r
    }

    fn failsafes(r: &mut Rig) -> Vec<FailsafeEvent> {
        r.c.drain_events()
            .into_iter()
            .filter_map(|e| match e {
                VehicleEvent::Failsafe(f) => Some(f),
                _ => None,
            })
            .collect()
    }

    #[test]
    fn a_lost_position_descends_after_com_pos_fs_delay_and_lands_where_it_returns() {
        let mut r = airborne_rig(|p| p.position_loss_delay_s = 2.0);
        r.reposition(&HOME_OFFSET);
        r.step(1.0);
        r.c.drain_events();
        r.aiding = Aiding {
            position: true,
            gps: false,
            ..Aiding::FULL
        };
        r.step(0.02);
        assert!(r.texts().iter().any(|t| t.contains("GPS lost")));
        // Dead reckoning: the move goes on while the estimate is valid.
        r.step(0.5);
        assert_eq!(r.c.mode(), FlightMode::Hold);
        r.aiding.position = false;
        for _ in 0..90 {
            r.step(0.02);
        }
        assert_eq!(r.c.mode(), FlightMode::Hold, "not before COM_POS_FS_DELAY");
        r.until(0.3, "descend", |r| r.c.mode() == FlightMode::Land);
        assert!(r.c.position_lost());
        let f = failsafes(&mut r);
        assert_eq!(
            f.iter().map(|f| (f.kind, f.active)).collect::<Vec<_>>(),
            [("position_lost", true)]
        );
        // Nothing that needs a position is taken; Land is.
        for cmd in [
            VehicleCommand::Return,
            VehicleCommand::SetMode(FlightMode::Hold),
            VehicleCommand::MissionStart { first: None },
        ] {
            assert!(
                matches!(r.c.command(cmd), CommandOutcome::Denied(w) if w.contains("no position")),
                "{cmd:?}"
            );
        }
        assert_eq!(r.c.command(VehicleCommand::Land), CommandOutcome::Accepted);
        // Descending straight down where the estimate is (no horizontal target).
        let z0 = r.pos.z;
        r.step(1.0);
        r.step(0.02);
        assert!(r.pos.z > z0 + 0.3, "descends: {} -> {}", z0, r.pos.z);
        // The position returns with the estimate reset 12 m east of where the dead reckoning
        // had it: land here, over the new estimate, an ordinary landing.
        r.aiding = Aiding::FULL;
        r.pos.y += 12.0;
        let here = r.pos;
        r.step(0.02);
        assert!(!r.c.position_lost());
        let f = failsafes(&mut r);
        assert_eq!(
            f.iter().map(|f| (f.kind, f.active)).collect::<Vec<_>>(),
            [("position_lost", false)]
        );
        r.until(60.0, "landed", |r| !r.c.armed());
        assert!(
            (r.pos.xy() - here.xy()).norm() < 0.01,
            "{:?} -> {:?}",
            here,
            r.pos
        );
    }

    #[test]
    fn a_vehicle_rolled_beyond_fd_fail_r_for_its_time_is_terminated_unless_the_breaker_is_set_or_in_acro(
    ) {
        let mut r = airborne_rig(|_| {});
        r.c.drain_events();
        // 70 deg for less than FD_FAIL_R_TTRI (0.3 s), then level: nothing.
        r.roll = 70f64.to_radians();
        for _ in 0..12 {
            r.step(0.02);
        }
        r.roll = 0.0;
        r.step(0.02);
        assert!(r.c.armed() && failsafes(&mut r).is_empty());
        // Held beyond: terminated, naming the motor driven hardest.
        r.roll = 70f64.to_radians();
        r.until(0.4, "terminated", |r| !r.c.armed());
        assert!(r.c.terminated());
        let f = failsafes(&mut r);
        assert_eq!(
            (f[0].kind, f[0].action),
            ("attitude_failure", FailsafeAction::Terminate)
        );
        assert!(
            f[0].text.contains("motor 2 commanded 100 %"),
            "{}",
            f[0].text
        );
        // CBRK_FLIGHTTERM 121212: flown on, however tilted.
        let mut r = airborne_rig(|p| p.flight_termination_breaker = 121_212);
        r.roll = 80f64.to_radians();
        for _ in 0..50 {
            r.step(0.02);
        }
        assert!(r.c.armed() && !r.c.terminated());
        // ACRO, as PX4's failure detector: not watched (a flip is the pilot's).
        let mut r = airborne_rig(|_| {});
        r.c.manual_input(Sticks::CENTRED);
        assert_eq!(
            r.c.command(VehicleCommand::SetMode(FlightMode::Acro)),
            CommandOutcome::Accepted
        );
        r.roll = 120f64.to_radians();
        for _ in 0..50 {
            r.c.manual_input(Sticks::CENTRED);
            r.step(0.02);
        }
        assert!(r.c.armed() && !r.c.terminated());
    }

    #[test]
    fn battery_levels_warn_once_each_and_act_per_com_low_bat_act() {
        let mut r = airborne_rig(|p| p.low_battery_action = 3);
        r.battery = Some(0.5);
        r.step(0.02);
        r.c.drain_events();
        let step_at = |r: &mut Rig, charge: f64| {
            r.battery = Some(charge);
            r.step(0.02);
            r.step(0.02);
            failsafes(r)
                .into_iter()
                .map(|f| (f.kind, f.action))
                .collect::<Vec<_>>()
        };
        assert_eq!(
            step_at(&mut r, 0.14),
            [("battery_low", FailsafeAction::Warn)]
        );
        assert_eq!(r.c.mode(), FlightMode::Hold);
        // A reading back above a level (the sag gone) is no new warning.
        assert!(step_at(&mut r, 0.16).is_empty());
        assert!(step_at(&mut r, 0.13).is_empty());
        assert_eq!(
            step_at(&mut r, 0.065),
            [("battery_critical", FailsafeAction::Return)]
        );
        assert_eq!(r.c.mode(), FlightMode::Return);
        assert_eq!(
            step_at(&mut r, 0.045),
            [("battery_emergency", FailsafeAction::Land)]
        );
        assert_eq!(r.c.mode(), FlightMode::Land);
        // Code 2 lands at the critical level; 0 only warns.
        for (code, mode) in [(2, FlightMode::Land), (0, FlightMode::Hold)] {
            let mut r = airborne_rig(|p| p.low_battery_action = code);
            r.battery = Some(0.06);
            r.step(0.02);
            assert_eq!(r.c.mode(), mode, "COM_LOW_BAT_ACT {code}");
            assert_eq!(r.c.battery_level(), BatteryLevel::Critical);
        }
        // On the ground at the critical level arming is refused, with the number.
        let mut g = Rig::new();
        g.battery = Some(0.06);
        g.step(0.02);
        match g.c.command(VehicleCommand::Arm { force: false }) {
            CommandOutcome::Denied(w) => assert!(w.contains("battery at 6 %"), "{w}"),
            o => panic!("{o:?}"),
        }
        g.battery = Some(0.9);
        g.step(0.02);
        assert_eq!(
            g.c.command(VehicleCommand::Arm { force: false }),
            CommandOutcome::Accepted,
            "a fresh pack"
        );
    }

    #[test]
    fn a_geofence_breach_switches_to_return_once_and_says_why() {
        let mut r = airborne_rig(|p| {
            p.fence_max_horizontal_m = 15.0;
            p.fence_action = FailsafeAction::Return;
        });
        r.c.drain_events();
        r.reposition(&HOME_OFFSET);
        r.until(30.0, "breach", |r| r.c.mode() == FlightMode::Return);
        let horizontal = Vector3::new(r.pos.x, r.pos.y, 0.0).norm();
        assert!(
            (15.0..15.5).contains(&horizontal),
            "breached at {horizontal} m"
        );
        let f = failsafes(&mut r);
        assert_eq!(f.len(), 1, "{f:?}");
        assert_eq!(
            (f[0].kind, f[0].action, f[0].active),
            ("geofence", FailsafeAction::Return, true)
        );
        assert!(f[0].text.contains("GF_MAX_HOR_DIST 15 m"), "{}", f[0].text);
        // It flies home (back inside: cleared, once) and lands.
        r.until(120.0, "landed", |r| !r.c.armed());
        let f = failsafes(&mut r);
        assert_eq!(f.len(), 1, "{f:?}");
        assert!(!f[0].active);
        assert!(r.pos.x.abs() < 0.01 && r.pos.y.abs() < 0.01);
    }

    #[test]
    fn a_fence_polygon_from_the_plan_holds_the_vehicle_at_the_edge() {
        let mut r = airborne_rig(|p| p.fence_action = FailsafeAction::Hold);
        let corner = |n: f64, e: f64| {
            let g = r.local.to_geodetic(&Vector3::new(n, e, 0.0));
            missions::item::FenceItem::PolygonVertex {
                zone: missions::item::FenceZone::Inclusion { group: 0 },
                vertex_count: 4,
                position: missions::item::LatLon {
                    lat_deg: g.lat_deg,
                    lon_deg: g.lon_deg,
                },
            }
        };
        let fence = vec![
            corner(-10.0, -10.0),
            corner(-10.0, 10.0),
            corner(10.0, 10.0),
            corner(10.0, -10.0),
        ];
        r.c.set_fence(fence);
        r.c.drain_events();
        r.reposition(&HOME_OFFSET);
        // (A reposition flies in Hold mode, as PX4's: the breach ends the move.)
        r.until(30.0, "breach", |r| r.c.failsafes_active().1);
        let f = failsafes(&mut r);
        assert_eq!(
            (f[0].kind, f[0].action),
            ("geofence", FailsafeAction::Hold),
            "{f:?}"
        );
        let edge = r.pos;
        assert!(edge.x > 10.0 && edge.x < 10.5, "breached at {edge:?}");
        r.step(5.0);
        r.until(10.0, "stopped", |r| (r.pos - edge).norm() < 0.5);
        assert_eq!(r.c.mode(), FlightMode::Hold);
    }

    #[test]
    fn losing_the_ground_station_lands_when_nav_dll_act_says_so() {
        let mut r = airborne_rig(|p| p.link_loss_action = FailsafeAction::Land);
        r.c.set_gcs_silence(Some(2.0));
        r.step(0.02);
        assert_eq!(r.c.mode(), FlightMode::Hold, "2 s is no loss");
        r.c.set_gcs_silence(Some(10.5));
        r.step(0.02);
        assert_eq!(r.c.mode(), FlightMode::Land);
        assert!(r.texts().iter().any(|t| t.contains("no ground station")));
        r.c.set_gcs_silence(Some(0.1));
        r.step(0.02);
        assert_eq!(
            r.c.mode(),
            FlightMode::Land,
            "stays landing; the pilot takes over"
        );
        r.until(60.0, "landed", |r| !r.c.armed());
    }

    #[test]
    fn a_mission_without_takeoff_climbs_first_pauses_resumes_and_reports_each_item_once() {
        let mut r = Rig::new();
        r.step(0.02);
        let l = r.local;
        r.c.set_mission(vec![
            wp(&l, 10.0, 0.0, 5.0),
            wp(&l, 10.0, 10.0, 5.0),
            wp(&l, 0.0, 10.0, 5.0),
            MissionItem::NavReturnToLaunch,
        ]);
        assert_eq!(
            r.c.command(VehicleCommand::SetMode(FlightMode::Mission)),
            CommandOutcome::Accepted
        );
        r.c.command(VehicleCommand::Arm { force: false });
        r.until(30.0, "initial climb", |r| {
            r.pos.z <= -NavParams::default().takeoff_alt_m + 0.01
        });
        let mut reached = Vec::new();
        let collect = |r: &mut Rig, reached: &mut Vec<u16>| {
            for e in r.c.drain_events() {
                if let VehicleEvent::ItemReached(s) = e {
                    reached.push(s);
                }
            }
        };
        r.until(60.0, "first waypoint", |r| r.c.mission_status().0 >= 1);
        collect(&mut r, &mut reached);
        // Pause: the vehicle holds where it is.
        r.c.command(VehicleCommand::SetMode(FlightMode::Hold));
        assert_eq!(r.c.mission_status().2, MissionProgress::Paused);
        let held = r.pos;
        for _ in 0..200 {
            r.step(0.02);
        }
        assert!((r.pos - held).norm() < 1e-9, "holds while paused");
        // Resume from the current item.
        r.c.command(VehicleCommand::SetMode(FlightMode::Mission));
        r.until(300.0, "mission end", |r| {
            r.c.mission_status().2 == MissionProgress::Complete
        });
        collect(&mut r, &mut reached);
        assert_eq!(
            reached,
            vec![0, 1, 2, 3],
            "each item reached once, in order"
        );
        r.until(10.0, "disarm after the RTL landing", |r| !r.c.armed());
    }

    #[test]
    fn arming_is_refused_with_the_reason_and_takeoff_needs_arming() {
        let mut r = Rig::new();
        let nav = NavState {
            time_us: 0,
            pos_ned_m: Vector3::zeros(),
            vel_ned_mps: Vector3::zeros(),
            attitude: UnitQuaternion::identity(),
            rates_frd_radps: Vector3::zeros(),
        };
        r.c.update(
            0.0,
            &nav,
            &StepContext {
                local: &r.local,
                prearm_failure: Some("estimator not ready (GPS not healthy)"),
                landed: false,
                pos_sigma_m: 0.0,
                aiding: Aiding::FULL,
                battery_remaining: None,
                battery_draw: None,
                motors: [0.0; 4],
            },
        );
        match r.c.command(VehicleCommand::Arm { force: false }) {
            CommandOutcome::Denied(why) => assert!(why.contains("GPS"), "{why}"),
            other => panic!("{other:?}"),
        }
        assert!(matches!(
            r.c.command(VehicleCommand::Takeoff { alt_amsl_m: None }),
            CommandOutcome::Denied(_)
        ));
        assert_eq!(
            r.c.command(VehicleCommand::Arm { force: true }),
            CommandOutcome::Accepted
        );
    }

    fn offboard_ned(frame: OffboardFrame, p: [f64; 3]) -> OffboardInput {
        let nan = Vector3::repeat(f64::NAN);
        OffboardInput {
            frame,
            position: Vector3::from(p),
            velocity_mps: nan,
            acceleration_mps2: nan,
            yaw_rad: f64::NAN,
            yaw_rate_radps: f64::NAN,
        }
    }

    #[test]
    fn offboard_needs_a_stream_takes_off_from_the_ground_follows_it_and_lands_and_disarms() {
        let mut r = Rig::new();
        r.step(0.02);
        let ground = offboard_ned(OffboardFrame::LocalNed, [0.0, 0.0, 0.0]);
        assert!(matches!(
            r.c.command(VehicleCommand::SetMode(FlightMode::Offboard)),
            CommandOutcome::Denied(w) if w.contains("no setpoints")
        ));
        r.c.offboard_setpoint(&ground).unwrap();
        assert_eq!(
            r.c.command(VehicleCommand::SetMode(FlightMode::Offboard)),
            CommandOutcome::Accepted
        );
        assert_eq!(
            r.c.command(VehicleCommand::Arm { force: false }),
            CommandOutcome::Accepted
        );
        // Armed in OFFBOARD with a setpoint on the ground: idle there.
        for _ in 0..10 {
            r.c.offboard_setpoint(&ground).unwrap();
            assert_eq!(r.step(0.05), Demand::Idle);
        }
        let up = offboard_ned(OffboardFrame::LocalNed, [2.0, -1.0, -5.0]);
        r.c.offboard_setpoint(&up).unwrap();
        r.step(0.05);
        assert!(r.c.in_air());
        assert_eq!(r.pos, Vector3::new(2.0, -1.0, -5.0));
        r.step(0.05); // the commander sees the vehicle there
                      // Offsets are from where the vehicle is; the body frames turn with the heading (0 here).
        r.c.offboard_setpoint(&offboard_ned(
            OffboardFrame::LocalOffsetNed,
            [1.0, 0.0, f64::NAN],
        ))
        .unwrap();
        r.step(0.05);
        assert_eq!(r.pos, Vector3::new(3.0, -1.0, -5.0), "NaN down: holds");
        r.step(0.05);
        r.c.offboard_setpoint(&offboard_ned(OffboardFrame::BodyOffsetNed, [0.0, 2.0, 0.0]))
            .unwrap();
        r.step(0.05);
        assert_eq!(r.pos, Vector3::new(3.0, 1.0, -5.0));
        // A global setpoint above home.
        let g = r.local.to_geodetic(&Vector3::new(-4.0, 6.0, 0.0));
        r.c.offboard_setpoint(&OffboardInput {
            frame: OffboardFrame::GlobalRelativeHome,
            position: Vector3::new(g.lat_deg, g.lon_deg, 7.0),
            ..offboard_ned(OffboardFrame::LocalNed, [0.0; 3])
        })
        .unwrap();
        r.step(0.05);
        assert!(
            (r.pos - Vector3::new(-4.0, 6.0, -7.0)).norm() < 1e-6,
            "{:?}",
            r.pos
        );
        // Down to the ground: touch-down, then disarm after COM_DISARM_LAND.
        let t0 = r.t;
        while r.c.armed() {
            assert!(r.t - t0 < 5.0, "no touch-down and disarm");
            r.c.offboard_setpoint(&ground).unwrap();
            r.step(0.05);
        }
        assert!(r.t - t0 >= 2.0, "COM_DISARM_LAND after the touch-down");
        assert_eq!(r.c.mode(), FlightMode::Hold, "as after every landing");
        // Beyond 100 km: refused, the last setpoint stays.
        assert!(r
            .c
            .offboard_setpoint(&offboard_ned(OffboardFrame::LocalNed, [2e5, 0.0, -5.0]))
            .unwrap_err()
            .contains("position north"));
    }

    /// Armed in OFFBOARD and flown to 5 m on a setpoint stream, with COM_OBL_RC_ACT `code`,
    /// with centred sticks streaming too when `sticks`.
    fn offboard_at_5m(code: u8, sticks: bool) -> Rig {
        let mut r = Rig::new();
        let cfg = CommanderParams {
            offboard_loss_action: code,
            ..Default::default()
        };
        r.c.set_params(NavParams::default(), cfg);
        r.step(0.02);
        let up = offboard_ned(OffboardFrame::LocalNed, [0.0, 0.0, -5.0]);
        let feed = |r: &mut Rig| {
            r.c.offboard_setpoint(&up).unwrap();
            if sticks {
                r.c.manual_input(Sticks::CENTRED);
            }
        };
        feed(&mut r);
        r.c.command(VehicleCommand::SetMode(FlightMode::Offboard));
        r.c.command(VehicleCommand::Arm { force: false });
        for _ in 0..20 {
            feed(&mut r);
            r.step(0.05);
        }
        assert_eq!(r.pos.z, -5.0);
        assert_eq!(r.c.mode(), FlightMode::Offboard);
        r
    }

    #[test]
    fn a_lost_offboard_stream_does_com_obl_rc_act_once() {
        for (code, after) in [
            (0u8, FlightMode::Hold),
            (4, FlightMode::Land),
            (3, FlightMode::Return),
        ] {
            let mut r = offboard_at_5m(code, false);
            r.texts();
            // The stream stops: COM_OF_LOSS_T (1 s) later, the action, said once.
            r.until(1.2, "offboard loss", |r| r.c.mode() != FlightMode::Offboard);
            assert_eq!(r.c.mode(), after, "COM_OBL_RC_ACT {code}");
            let texts = r.texts();
            assert_eq!(
                texts
                    .iter()
                    .filter(|t| t.contains("Offboard setpoints lost"))
                    .count(),
                1,
                "{texts:?}"
            );
        }
    }

    #[test]
    fn a_lost_offboard_stream_hands_over_to_the_sticks_when_they_stream() {
        for (code, after) in [
            (0u8, FlightMode::Position),
            (1, FlightMode::Altitude),
            (2, FlightMode::Manual),
            (4, FlightMode::Land),
        ] {
            let mut r = offboard_at_5m(code, true);
            r.c.drain_events();
            // The setpoints stop, the sticks go on.
            for _ in 0..40 {
                r.c.manual_input(Sticks::CENTRED);
                r.step(0.05);
            }
            assert_eq!(r.c.mode(), after, "COM_OBL_RC_ACT {code}");
            let failsafes: Vec<_> =
                r.c.drain_events()
                    .into_iter()
                    .filter_map(|e| match e {
                        VehicleEvent::Failsafe(f) => Some(f),
                        _ => None,
                    })
                    .collect();
            assert_eq!(failsafes.len(), 1, "{failsafes:?}");
            assert_eq!(failsafes[0].kind, "offboard_lost");
            let pilot = matches!(
                after,
                FlightMode::Position | FlightMode::Altitude | FlightMode::Manual
            );
            assert_eq!(failsafes[0].action == FailsafeAction::Pilot, pilot);
        }
    }

    #[test]
    fn an_offboard_attitude_bypasses_the_position_loops_and_hold_after_it_holds_there() {
        let mut r = Rig::new();
        r.step(0.02);
        let level = OffboardAttitude {
            attitude: Some(UnitQuaternion::identity()),
            body_rates_radps: Vector3::zeros(),
            thrust: 0.0,
        };
        r.c.offboard_attitude(&level);
        r.c.command(VehicleCommand::SetMode(FlightMode::Offboard));
        r.c.command(VehicleCommand::Arm { force: false });
        assert_eq!(r.step(0.05), Demand::Idle, "no thrust: idle on the ground");
        let climb = OffboardAttitude {
            thrust: 0.7,
            ..level
        };
        r.c.offboard_attitude(&climb);
        assert_eq!(
            r.step(0.05),
            Demand::Attitude {
                setpoint: climb,
                landing: false
            }
        );
        assert!(r.c.in_air());
        r.pos = Vector3::new(1.0, 2.0, -3.0);
        r.c.offboard_attitude(&climb);
        r.step(0.05);
        assert_eq!(
            r.c.command(VehicleCommand::SetMode(FlightMode::Hold)),
            CommandOutcome::Accepted
        );
        match r.step(0.05) {
            Demand::Fly { setpoint, .. } => {
                assert_eq!(setpoint.pos_ned_m, Vector3::new(1.0, 2.0, -3.0))
            }
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn an_orbit_flies_to_its_circle_then_rounds_it_clockwise_facing_the_centre() {
        let mut r = Rig::new();
        r.step(0.02);
        let orbit = |r: &mut Rig, radius: f64, center: Option<Vector3<f64>>| {
            let c = center.map(|c| {
                let g = r.local.to_geodetic(&c);
                (g.lat_deg, g.lon_deg)
            });
            r.c.command(VehicleCommand::Orbit {
                radius_m: Some(radius),
                speed_mps: Some(2.0),
                yaw_behaviour: Some(0),
                center_lat_lon: c,
                alt_amsl_m: None,
            })
        };
        assert!(
            matches!(orbit(&mut r, 5.0, None), CommandOutcome::Denied(w) if w.contains("not flying"))
        );
        r.c.command(VehicleCommand::Arm { force: false });
        r.c.command(VehicleCommand::Takeoff { alt_amsl_m: None });
        r.until(30.0, "takeoff", |r| {
            r.c.mode() == FlightMode::Hold && r.c.in_air()
        });
        assert!(
            matches!(orbit(&mut r, 0.5, None), CommandOutcome::Denied(w) if w.contains("radius"))
        );
        let center = Vector3::new(10.0, 0.0, r.pos.z);
        assert_eq!(orbit(&mut r, 5.0, Some(center)), CommandOutcome::Accepted);
        assert_eq!(r.c.mode(), FlightMode::Orbit);
        // The approach: to the circle's nearest point (5 m short of the centre).
        r.until(30.0, "on the circle", |r| {
            (r.pos - Vector3::new(5.0, 0.0, center.z)).norm() < 1e-6
        });
        let mut last = None;
        let mut turned = 0.0;
        for _ in 0..1000 {
            r.step(0.02);
            let d = r.pos - center;
            assert!(
                (d.norm() - 5.0).abs() < 1e-6,
                "off the radius: {}",
                d.norm()
            );
            let theta = d.y.atan2(d.x);
            if let Some(prev) = last {
                let step = wrap_pi(theta - prev);
                assert!(step >= -1e-9, "clockwise from above: the angle grows");
                turned += step;
            }
            last = Some(theta);
        }
        // 20 s at up to 2 m/s on 5 m: more than a turn.
        assert!(turned > 2.0 * std::f64::consts::PI, "turned {turned} rad");
        let yaw = r.c.last_setpoint().unwrap().yaw_rad;
        let to_center = (center - r.pos).y.atan2((center - r.pos).x);
        assert!(wrap_pi(yaw - to_center).abs() < 0.1, "nose to the centre");
        let (c, radius) = r.c.orbit_circle().unwrap();
        assert_eq!(radius, 5.0);
        assert!((r.local.to_ned(&c) - center).norm() < 1e-6);
    }

    #[test]
    fn calibrations_follow_px4s_cal_protocol() {
        let mut r = Rig::new();
        r.step(0.02);
        r.c.drain_events();
        let cal = |c| VehicleCommand::Calibrate(Some(c));
        assert_eq!(
            r.c.command(cal(Calibration::Gyro)),
            CommandOutcome::Accepted
        );
        assert!(
            matches!(r.c.command(cal(Calibration::Level)), CommandOutcome::Denied(w) if w.contains("gyro calibration is running"))
        );
        let mut said = r.texts();
        for _ in 0..150 {
            r.step(0.02);
            said.extend(r.texts());
        }
        let progress: Vec<&String> = said
            .iter()
            .filter(|t| t.starts_with("[cal] progress"))
            .collect();
        assert_eq!(progress.len(), 11, "{said:?}");
        assert_eq!(
            said.first().map(String::as_str),
            Some("[cal] calibration started: 2 gyro")
        );
        assert_eq!(
            said.last().map(String::as_str),
            Some("[cal] calibration done: gyro")
        );
        // The accelerometer needs turning: it fails at once, within one STATUSTEXT.
        assert_eq!(
            r.c.command(cal(Calibration::Accel)),
            CommandOutcome::Accepted
        );
        let t = r.texts();
        assert!(
            t[1].starts_with("[cal] calibration failed: accel") && t[1].len() <= 50,
            "{t:?}"
        );
        // Cancelled by all zeros; refused armed.
        r.c.command(cal(Calibration::Baro));
        r.c.command(VehicleCommand::Calibrate(None));
        assert!(r.texts().iter().any(|t| t == "[cal] calibration cancelled"));
        r.c.command(VehicleCommand::Arm { force: false });
        assert!(r.c.armed());
        assert!(
            matches!(r.c.command(cal(Calibration::Gyro)), CommandOutcome::Denied(w) if w.contains("disarm"))
        );
    }

    #[test]
    fn injected_failures_need_sys_failure_en_and_queue_for_the_simulator() {
        let mut r = Rig::new();
        r.step(0.02);
        let gps_off = VehicleCommand::InjectFailure {
            unit: 4,
            kind: 1,
            instance: 0,
        };
        assert!(
            matches!(r.c.command(gps_off), CommandOutcome::Denied(w) if w.contains("SYS_FAILURE_EN"))
        );
        let cfg = CommanderParams {
            failure_injection: true,
            ..Default::default()
        };
        r.c.set_params(NavParams::default(), cfg);
        assert_eq!(r.c.command(gps_off), CommandOutcome::Accepted);
        let motor = VehicleCommand::InjectFailure {
            unit: 101,
            kind: 1,
            instance: 3,
        };
        assert_eq!(r.c.command(motor), CommandOutcome::Accepted);
        let lidar = VehicleCommand::InjectFailure {
            unit: 7,
            kind: 1,
            instance: 0,
        };
        assert!(
            matches!(r.c.command(lidar), CommandOutcome::Denied(w) if w.contains("not simulated"))
        );
        assert_eq!(
            r.c.take_sim_faults()
                .iter()
                .map(ToString::to_string)
                .collect::<Vec<_>>(),
            ["gps-off", "motor3-off"]
        );
        assert!(r.c.take_sim_faults().is_empty(), "sent once");
    }

    #[test]
    fn position_mode_needs_sticks_holds_when_centred_and_returns_when_they_stop() {
        let mut r = Rig::new();
        r.step(0.02);
        assert!(matches!(
            r.c.command(VehicleCommand::SetMode(FlightMode::Position)),
            CommandOutcome::Denied(w) if w.contains("MANUAL_CONTROL")
        ));
        r.c.command(VehicleCommand::Arm { force: false });
        r.c.command(VehicleCommand::Takeoff { alt_amsl_m: None });
        r.until(30.0, "takeoff", |r| {
            r.c.mode() == FlightMode::Hold && r.c.in_air()
        });
        let here = r.pos;
        r.c.manual_input(Sticks::CENTRED);
        assert_eq!(
            r.c.command(VehicleCommand::SetMode(FlightMode::Position)),
            CommandOutcome::Accepted
        );
        for _ in 0..10 {
            r.c.manual_input(Sticks::CENTRED);
            r.step(0.05);
        }
        assert!((r.pos - here).norm() < 1e-9, "centred sticks hold");
        // The sticks stop: COM_RC_LOSS_T (0.5 s) later, NAV_RCL_ACT (return).
        r.until(0.7, "manual-control loss", |r| {
            r.c.mode() != FlightMode::Position
        });
        assert_eq!(r.c.mode(), FlightMode::Return);
    }

    /// Sticks there at arming, then lost in Hold: NAV_RCL_ACT (return), unless COM_RCL_EXCEPT
    /// excepts Hold; a flight armed without sticks never counts their absence.
    #[test]
    fn a_manual_control_loss_outside_the_stick_modes_follows_com_rcl_except() {
        for (except, sticks_at_arming, returns) in
            [(0, true, true), (2, true, false), (0, false, false)]
        {
            let mut r = Rig::new();
            r.c.cfg.manual_loss_except = except;
            r.step(0.02);
            if sticks_at_arming {
                r.c.manual_input(Sticks::CENTRED);
            }
            r.c.command(VehicleCommand::Arm { force: false });
            r.c.command(VehicleCommand::Takeoff { alt_amsl_m: None });
            // The sticks stream through the take-off, then stop in Hold.
            for _ in 0..600 {
                if sticks_at_arming {
                    r.c.manual_input(Sticks::CENTRED);
                }
                r.step(0.05);
                if r.c.mode() == FlightMode::Hold && r.c.in_air() {
                    break;
                }
            }
            assert!(r.c.in_air() && r.c.mode() == FlightMode::Hold);
            for _ in 0..40 {
                r.step(0.05);
            }
            assert_eq!(
                r.c.mode() == FlightMode::Return,
                returns,
                "COM_RCL_EXCEPT {except}, sticks at arming {sticks_at_arming}: {:?}",
                r.c.mode()
            );
        }
    }

    /// The attitude stick modes: refused without sticks; armed on the ground the throttle
    /// below lift-off idles, above it flies the sticks' attitude and thrust past the position
    /// loops, and back down on the ground the land detector ends the flight.
    #[test]
    fn stabilized_takes_off_on_the_throttle_and_lands_when_it_comes_down() {
        let mut r = Rig::new();
        r.step(0.02);
        assert!(matches!(
            r.c.command(VehicleCommand::SetMode(FlightMode::Stabilized)),
            CommandOutcome::Denied(w) if w.contains("Stabilized mode denied")
        ));
        let throttle = |throttle| Sticks {
            throttle,
            ..Sticks::CENTRED
        };
        r.c.manual_input(throttle(0.0));
        assert_eq!(
            r.c.command(VehicleCommand::SetMode(FlightMode::Stabilized)),
            CommandOutcome::Accepted
        );
        assert_eq!(
            r.c.command(VehicleCommand::Arm { force: false }),
            CommandOutcome::Accepted
        );
        r.c.manual_input(throttle(0.3));
        assert_eq!(r.step(0.05), Demand::Idle, "below lift-off: idle");
        r.c.manual_input(throttle(0.8));
        match r.step(0.05) {
            Demand::Attitude { setpoint, landing } => {
                assert!(!landing);
                assert!(
                    setpoint.thrust > 0.5,
                    "above the hover thrust: {}",
                    setpoint.thrust
                );
                let (roll, pitch, _) = setpoint.attitude.expect("an attitude").euler_angles();
                assert!(
                    roll.abs() < 1e-9 && pitch.abs() < 1e-9,
                    "centred sticks: level"
                );
            }
            other => panic!("{other:?}"),
        }
        assert!(r.c.in_air());
        assert_eq!(r.c.mode(), FlightMode::Stabilized);
        // Throttle down, on the ground (the rig does not move on an attitude): landed, then
        // disarmed.
        for _ in 0..200 {
            r.c.manual_input(throttle(0.1));
            r.step(0.05);
            if !r.c.armed() {
                break;
            }
        }
        assert!(!r.c.armed(), "landed and disarmed within 10 s");
        assert!(!r.c.in_air());
    }

    /// ALTCTL: the horizontal axes are flown on the sticks' acceleration alone (none when
    /// centred: level, drifting), the altitude held.
    #[test]
    fn altitude_mode_holds_the_altitude_and_leaves_the_position_free() {
        let mut r = Rig::new();
        r.step(0.02);
        r.c.command(VehicleCommand::Arm { force: false });
        r.c.command(VehicleCommand::Takeoff { alt_amsl_m: None });
        r.until(30.0, "takeoff", |r| {
            r.c.mode() == FlightMode::Hold && r.c.in_air()
        });
        let z = r.pos.z;
        r.c.manual_input(Sticks::CENTRED);
        assert_eq!(
            r.c.command(VehicleCommand::SetMode(FlightMode::Altitude)),
            CommandOutcome::Accepted
        );
        r.c.manual_input(Sticks::CENTRED);
        match r.step(0.05) {
            Demand::Fly { setpoint, .. } => {
                assert_eq!(setpoint.acceleration_only, [true, true, false]);
                assert_eq!(setpoint.acc_ff_ned_mps2.xy(), nalgebra::Vector2::zeros());
                assert!((setpoint.pos_ned_m.z - z).abs() < 1e-9, "the altitude held");
            }
            other => panic!("{other:?}"),
        }
    }
}
