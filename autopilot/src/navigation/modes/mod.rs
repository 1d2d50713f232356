//! The flight modes, one file each, as PX4's navigator modes and ArduCopter's `Mode` classes:
//! each is entered (`enter`: from where the vehicle is), updated once per step against a
//! read-only [`ModeContext`] (`update`: the setpoint to fly), and left (`exit`).
//!
//! A mode never reaches into the commander: what it wants changed (the cruise speed, home,
//! the yaw setpoint, the next mode) it asks for in its [`ModeOutput`], and what a ground
//! station should hear it queues there as [`VehicleEvent`]s. The commander owns arming, mode
//! switching and failsafes and applies both.
//!
//! * [`takeoff`]: spool up, climb on a minimum-jerk profile (AUTO.TAKEOFF, and a mission's
//!   take-off step).
//! * [`hold`]: hold a position, or fly a reposition there and hold (AUTO.LOITER).
//! * [`mission`]: fly the uploaded mission (AUTO.MISSION) with the
//!   [`crate::navigation::mission::MissionExecutor`].
//! * [`rtl`]: climb, fly home, wait, land (AUTO.RTL).
//! * [`land`]: descend at the landing speed until touch-down (AUTO.LAND).
//! * [`offboard`]: fly a companion computer's setpoint stream (OFFBOARD).
//! * [`orbit`]: round a circle (MAV_CMD_DO_ORBIT).
//! * [`manual`]: fly on a ground station's sticks (POSCTL, ALTCTL, STABILIZED, MANUAL, ACRO;
//!   MANUAL_CONTROL).
//! * [`follow`]: follow a ground station's FOLLOW_TARGET (AUTO.FOLLOW_TARGET).
//!
//! Positions NED from the local origin, m; yaw rad; times simulation seconds.

pub mod follow;
pub mod hold;
pub mod land;
pub mod manual;
pub mod mission;
pub mod offboard;
pub mod orbit;
pub mod rtl;
pub mod takeoff;

use link::geo::LocalFrame;
use nalgebra::Vector3;

use super::planning::explore::LocalMap;
use super::planning::route::RoutePlanner;
use super::NavParams;
use crate::types::{NavState, PositionSetpoint};
use crate::vehicle::{FlightMode, Home, LandedState, Severity, VehicleEvent};

/// What a mode sees of the vehicle at a step (or when a command arrives between steps).
#[derive(Debug, Clone, Copy)]
pub struct ModeContext<'a> {
    pub t_s: f64,
    pub nav: &'a NavState,
    pub local: &'a LocalFrame,
    pub home: Option<&'a Home>,
    pub params: &'a NavParams,
    /// DO_CHANGE_SPEED's override of MPC_XY_CRUISE, m/s.
    pub cruise_override: Option<f64>,
    /// The position of the setpoint flown at the last step.
    pub last_setpoint_ned_m: Option<Vector3<f64>>,
    /// The slewed yaw setpoint of the last step.
    pub yaw_sp_rad: Option<f64>,
    /// The land detector confirmed touch-down.
    pub landed: bool,
    /// Off the ground (taking off, flying or landing), as the commander tracks it.
    pub in_air: bool,
    /// The known obstacles to plan around (`None`: none known, or planning is off).
    pub route: Option<&'a RoutePlanner>,
    /// Exploring: the map the vehicle builds from its range sensor, which mission waypoints
    /// are flown through with online replanning (`None`: not exploring).
    pub explore: Option<&'a LocalMap>,
}

impl ModeContext<'_> {
    /// The cruise speed in force, m/s.
    pub fn cruise_mps(&self) -> f64 {
        self.cruise_override.unwrap_or(self.params.cruise_mps)
    }

    /// Where a hold starts: the last setpoint, else the estimate.
    pub fn hold_position(&self) -> Vector3<f64> {
        self.last_setpoint_ned_m.unwrap_or(self.nav.pos_ned_m)
    }

    /// The yaw to keep: the yaw setpoint, else the heading.
    pub fn current_yaw(&self) -> f64 {
        self.yaw_sp_rad
            .unwrap_or_else(|| self.nav.attitude.euler_angles().2)
    }

    /// Down position of home (0 before home is set), m.
    pub fn home_z(&self) -> f64 {
        self.home.map_or(0.0, |h| h.ned.z)
    }

    /// More than half a metre above home.
    pub fn above_ground(&self) -> bool {
        self.above_ground_m() > 0.5
    }

    /// Height above home (above the local origin before home is set), m.
    pub fn above_ground_m(&self) -> f64 {
        self.home_z() - self.nav.pos_ned_m.z
    }
}

/// What a mode asks the commander to change.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ModeRequest {
    /// DO_CHANGE_SPEED: the cruise speed, m/s (`None`: MPC_XY_CRUISE again).
    SetCruise(Option<f64>),
    SetHome(Home),
    /// Turn the yaw setpoint here at once (a take-off item's yaw).
    SetYaw(f64),
    /// Switch to Hold at this position (take-off complete).
    HoldAt(Vector3<f64>),
}

/// A mode's requests and events of one update, applied by the commander in order.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ModeOutput {
    pub events: Vec<VehicleEvent>,
    pub requests: Vec<ModeRequest>,
}

impl ModeOutput {
    pub fn text(&mut self, sev: Severity, s: impl Into<String>) {
        self.events.push(VehicleEvent::Text(sev, s.into()));
    }
}

/// What a mode flies this step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ModeStep {
    /// Fly this setpoint. `landing` arms the ground-contact logic of the land detector.
    Fly {
        setpoint: PositionSetpoint,
        landing: bool,
    },
    /// Touched down: the vehicle is on the ground now.
    Touchdown,
    /// An attitude or body rates with a thrust (offboard, the manual attitude modes): the
    /// position loops are bypassed. `landing` arms the land detector.
    Attitude {
        setpoint: crate::vehicle::OffboardAttitude,
        landing: bool,
    },
}

impl ModeStep {
    pub fn hold(p: Vector3<f64>, yaw: f64) -> Self {
        Self::fly(PositionSetpoint::hold(p, yaw))
    }

    pub fn fly(setpoint: PositionSetpoint) -> Self {
        Self::Fly {
            setpoint,
            landing: false,
        }
    }
}

/// The mode being flown while off the ground. The mission's state lives in the commander's
/// [`crate::navigation::mission::MissionExecutor`] (it outlasts the mode: pause and resume).
#[derive(Debug, Clone, PartialEq)]
pub enum ActiveMode {
    Takeoff(takeoff::TakeoffMode),
    Hold(hold::Hold),
    Mission,
    Return(rtl::Return),
    Land(land::Land),
    Offboard(offboard::Offboard),
    Orbit(orbit::Orbit),
    Manual(manual::ManualMode),
    Follow(follow::Follow),
}

impl ActiveMode {
    /// The PX4 mode this is.
    pub fn flight_mode(&self) -> FlightMode {
        match self {
            Self::Takeoff(_) => FlightMode::Takeoff,
            Self::Hold(_) => FlightMode::Hold,
            Self::Mission => FlightMode::Mission,
            Self::Return(_) => FlightMode::Return,
            Self::Land(_) => FlightMode::Land,
            Self::Offboard(_) => FlightMode::Offboard,
            Self::Orbit(_) => FlightMode::Orbit,
            Self::Manual(m) => m.flight_mode(),
            Self::Follow(_) => FlightMode::FollowMe,
        }
    }

    /// EXTENDED_SYS_STATE's landed state (`mission`: the mission mode's own).
    pub fn landed_state(&self, mission: LandedState) -> LandedState {
        match self {
            Self::Takeoff(_) => LandedState::TakingOff,
            Self::Land(_) => LandedState::Landing,
            Self::Return(r) if r.landing() => LandedState::Landing,
            Self::Mission => mission,
            _ => LandedState::InAir,
        }
    }
}

/// A mode's context for unit tests: flying at `t_s` on `nav`, no home, route or setpoint yet.
#[cfg(test)]
pub(crate) fn flying_context<'a>(
    t_s: f64,
    nav: &'a NavState,
    local: &'a LocalFrame,
    params: &'a NavParams,
) -> ModeContext<'a> {
    ModeContext {
        t_s,
        nav,
        local,
        home: None,
        params,
        cruise_override: None,
        last_setpoint_ned_m: None,
        yaw_sp_rad: None,
        landed: false,
        in_air: true,
        route: None,
        explore: None,
    }
}
