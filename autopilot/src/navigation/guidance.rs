//! A vehicle-agnostic path follower: waypoints in, position setpoints out (seed 1 sections
//! III-B/C, seed 2 sections III and VIII).
//!
//! # API (what the mission executor calls)
//!
//! ```text
//! let mut f = PathFollower::new(GuidanceParams { switching, trajectory, cruise_speed_mps, .. })?;
//! f.set_legs(&[Waypoint { pos_ned_m, acceptance_radius_m, speed_mps: None }, ..], start_ned_m)?;
//! loop {
//!     let g: Guidance = f.update(t_s, &nav_state);   // simulation time, s; NavState (NED)
//!     controller.update(&nav_state, &g.setpoint, ..);
//!     if let Some(i) = g.reached { /* MISSION_ITEM_REACHED for waypoint i, exactly once */ }
//!     if g.finished { /* the last waypoint was reached; the setpoint holds on it */ }
//! }
//! f.set_cruise_speed(v_mps)?;                         // DO_CHANGE_SPEED / MPC_XY_CRUISE
//! let off_path_m = f.path_deviation_m(&nav_state.pos_ned_m); // for a "max cross-track" score
//! ```
//!
//! `g.cross_track_m` is seed 1's dZ against the leg being flown (LEFT positive; the flight-log
//! record `CrossTrackRecord::cross_track_m` is positive RIGHT, i.e. `-dZ`). Right after a fly-by
//! switch it jumps to the offset from the new leg (`d sin(theta)` for an anticipation `d`), by
//! definition; [`PathFollower::path_deviation_m`] is the distance from the whole path instead.
//!
//! * **Inputs.** Waypoints in the local NED frame (m), each with an acceptance radius (m, > 0)
//!   and an optional speed (m/s) for the leg that ends at it (else the cruise speed). The first
//!   leg runs from `start_ned_m` to waypoint 0. Legs may change altitude: the speed on a leg is
//!   the largest along-leg speed whose horizontal part is at most the leg's speed and whose
//!   vertical part is within `max_climb_mps` / `max_descent_mps`. Each update takes the time
//!   (s, any origin, non-decreasing) and the vehicle's [`NavState`] (position, velocity, attitude
//!   for the held yaw).
//! * **Output** [`Guidance`]: a [`PositionSetpoint`] (position, feed-forward velocity and
//!   acceleration, yaw), the signed cross-track deviation dZ from the current leg (left of
//!   travel positive, [`super::track`]), the vertical and along-track deviations, the index of
//!   the waypoint being flown to, `reached` (the index of a waypoint passed at this update,
//!   reported exactly once, at most one per update) and `finished`. The last waypoint is always
//!   a stop; to hold at an intermediate waypoint (NAV_WAYPOINT hold time) end the legs there and
//!   call [`PathFollower::set_legs`] again for the rest.
//! * **Switching** ([`super::switching`]): fly-by or fly-over, a parameter. Both decide on the
//!   vehicle's position, not the reference's.
//! * **Trajectory kinds** ([`TrajectoryKind`]):
//!   - `ConstantVelocity` (seed 2 section III): path following. The setpoint is the closest point
//!     of the current leg to the vehicle (so the along-track error is zero and the cross-track
//!     error is what the position controller removes, at most `capture_distance_m` at a time)
//!     with a feed-forward velocity along the leg, piecewise constant: the leg's speed, reduced
//!     to the corner speed near a turn ("speed reductions if there is a sharp turn"), and a
//!     braking ramp `sqrt(2 a r)` to a stop (the last waypoint, or a turn sharper than
//!     `stop_turn_deg`) and the same ramp away from it; a stop between legs completes within
//!     the acceptance radius once the vehicle is at the waypoint along its leg (within 0.2 m),
//!     so a wide radius does not start the next leg metres away at speed. The corner speed is the fastest at which the turn stays within the
//!     waypoint's acceptance radius at `max_acc_mps2` ([`super::switching::corner_speed_mps`]),
//!     never below `min_speed_mps` (the turn is designed for [`CORNER_MARGIN`] of the radius,
//!     the rest is left for tracking error); fly-by switches at the turn anticipation for that speed
//!     and then follows the turn arc tangent to both legs (with its centripetal acceleration as
//!     feed-forward) onto the next leg; fly-over switches over the waypoint and converges onto
//!     the next leg by cross-track correction alone, overshooting as seed 1 says.
//!     Time-free: a vehicle held back by wind is not chased by a runaway reference.
//!   - `MinJerk` (seed 2 section VIII): a [`MinJerkPlan`] through the waypoints (straight legs,
//!     fly-by blends inside the corners or fly-over blends outside them, sized so that the turn
//!     stays within the acceptance radius), within `cruise_speed_mps`, `max_acc_mps2` and
//!     `max_jerk_mps3`, sampled in time. The reference clock slows and stops while the vehicle
//!     is more than `max_lag_m` (up to twice that) behind. A cruise-speed change re-plans from
//!     the next point of the plan where the reference flies straight.
//! * **Frames, units**: NED, metres, seconds, radians; nothing reads a clock.

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};
use thiserror::Error;

use super::spline::{plan_spline, SplineLimits, SplinePoint};
use super::switching::{
    anticipation_for_radius_m, corner_speed_mps, should_switch, turn_angle_rad, turn_radius_m,
    WaypointSwitch,
};
use super::track::{Track, TrackDeviation};
use super::trajectory::{
    plan_min_jerk, unit_blend_excursion_m, CornerShape, MinJerkPlan, PlanLimits, PlanPoint,
    SegmentKind,
};
use crate::types::{NavState, PositionSetpoint};

/// Turns are designed to stay within this fraction of the acceptance radius, leaving the rest
/// for the vehicle's tracking error.
pub const CORNER_MARGIN: f64 = 0.75;
/// Constant velocity: a stop completes within this much of its waypoint along the leg (and
/// within the acceptance radius), m.
const STOP_REACHED_M: f64 = 0.2;
/// Constant velocity: the reference speed leaving a stop, before the acceleration ramp takes
/// over, m/s (so the ramp starts).
const STOP_START_MPS: f64 = 0.3;

/// A waypoint of the path, NED.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Waypoint {
    pub pos_ned_m: Vector3<f64>,
    /// m, > 0.
    pub acceptance_radius_m: f64,
    /// Horizontal speed on the leg that ends here, m/s; `None`: the cruise speed.
    pub speed_mps: Option<f64>,
}

/// How the reference moves along the legs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum TrajectoryKind {
    /// Constant-velocity segments with slow-down at sharp turns (seed 2 section III).
    #[default]
    ConstantVelocity,
    /// Minimum-jerk segments through the waypoints (seed 2 section VIII).
    MinJerk,
    /// The globally minimum-jerk spline through the waypoints ([`super::spline`]): corners
    /// flown at speed, off the straight legs. For routes checked against obstacles; not in
    /// [`Self::ALL`] (the corners leave the acceptance radii).
    Spline,
}

impl TrajectoryKind {
    pub const ALL: [Self; 2] = [Self::ConstantVelocity, Self::MinJerk];

    pub fn name(self) -> &'static str {
        match self {
            Self::ConstantVelocity => "constant-velocity",
            Self::MinJerk => "min-jerk",
            Self::Spline => "min-jerk-spline",
        }
    }
}

impl std::fmt::Display for TrajectoryKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for TrajectoryKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "constant-velocity" | "cv" | "constant_velocity" => Ok(Self::ConstantVelocity),
            "min-jerk" | "minjerk" | "min_jerk" => Ok(Self::MinJerk),
            "min-jerk-spline" | "spline" => Ok(Self::Spline),
            _ => Err(format!(
                "trajectory must be `constant-velocity`, `min-jerk` or `min-jerk-spline`, got {s:?}"
            )),
        }
    }
}

/// Where the nose points.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum YawMode {
    /// Along the direction of travel (PX4 MPC_YAW_MODE 0, towards the waypoint).
    #[default]
    AlongTrack,
    /// Keep the heading the vehicle had at the first update.
    Hold,
}

/// Parameters of the [`PathFollower`] (PX4 names where there is one).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GuidanceParams {
    pub switching: WaypointSwitch,
    pub trajectory: TrajectoryKind,
    /// Horizontal cruise speed, m/s (MPC_XY_CRUISE; DO_CHANGE_SPEED at runtime).
    pub cruise_speed_mps: f64,
    /// m/s (MPC_Z_V_AUTO_UP).
    pub max_climb_mps: f64,
    /// m/s (MPC_Z_V_AUTO_DN).
    pub max_descent_mps: f64,
    /// Acceleration limit, along the track and in turns, m/s^2 (MPC_ACC_HOR).
    pub max_acc_mps2: f64,
    /// Jerk limit of min-jerk plans, m/s^3 (MPC_JERK_AUTO).
    pub max_jerk_mps3: f64,
    /// The slowest the reference may go except at a stop, m/s (0 for multicopters; the cruise
    /// speed for an aircraft that cannot slow down).
    pub min_speed_mps: f64,
    /// Turns sharper than this stop at the waypoint, degrees.
    pub stop_turn_deg: f64,
    /// Largest cross-track correction put into one setpoint, m.
    pub capture_distance_m: f64,
    /// Min-jerk: the reference slows beyond this distance from the vehicle and stops at twice
    /// it, m.
    pub max_lag_m: f64,
    /// Min-jerk: the acceleration fed forward is the reference's this far ahead, s (the lag of
    /// the tilt that makes a horizontal acceleration; 0: the reference's own). Vertical
    /// acceleration is thrust and is not led.
    pub acc_lead_s: f64,
    pub yaw: YawMode,
    /// Constant velocity, fly-over: after passing over a waypoint the reference flies the
    /// planned turn back onto the next leg ([`FlyOverTurn`], outside the corner, within
    /// [`CORNER_MARGIN`] of the acceptance radius), and the planned path includes it; off, it
    /// switches straight to the next leg and the vehicle's own overshoot is the turn (seed 1's
    /// replay, which measures that overshoot).
    pub fly_over_turn: bool,
}

impl Default for GuidanceParams {
    fn default() -> Self {
        Self {
            switching: WaypointSwitch::FlyBy,
            trajectory: TrajectoryKind::ConstantVelocity,
            cruise_speed_mps: 5.0,
            max_climb_mps: 3.0,
            max_descent_mps: 1.5,
            max_acc_mps2: 3.0,
            max_jerk_mps3: 4.0,
            min_speed_mps: 0.0,
            stop_turn_deg: 150.0,
            capture_distance_m: 5.0,
            max_lag_m: 3.0,
            acc_lead_s: 0.0,
            yaw: YawMode::AlongTrack,
            fly_over_turn: true,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Error)]
pub enum GuidanceError {
    #[error("guidance parameter {name} = {value} is out of range ({expected})")]
    InvalidParameter {
        name: &'static str,
        value: f64,
        expected: &'static str,
    },
    #[error("waypoint {index}: {field} = {value} is invalid ({expected})")]
    InvalidWaypoint {
        index: usize,
        field: &'static str,
        value: f64,
        expected: &'static str,
    },
    #[error("the start position is not finite")]
    InvalidStart,
}

impl GuidanceParams {
    pub fn validate(&self) -> Result<(), GuidanceError> {
        let positive = [
            ("cruise_speed_mps", self.cruise_speed_mps),
            ("max_climb_mps", self.max_climb_mps),
            ("max_descent_mps", self.max_descent_mps),
            ("max_acc_mps2", self.max_acc_mps2),
            ("max_jerk_mps3", self.max_jerk_mps3),
            ("capture_distance_m", self.capture_distance_m),
            ("max_lag_m", self.max_lag_m),
        ];
        for (name, value) in positive {
            if !(value.is_finite() && value > 0.0) {
                return Err(GuidanceError::InvalidParameter {
                    name,
                    value,
                    expected: "finite and > 0",
                });
            }
        }
        if !(self.acc_lead_s.is_finite() && (0.0..=1.0).contains(&self.acc_lead_s)) {
            return Err(GuidanceError::InvalidParameter {
                name: "acc_lead_s",
                value: self.acc_lead_s,
                expected: "0 to 1 s",
            });
        }
        if !(self.min_speed_mps.is_finite() && self.min_speed_mps >= 0.0) {
            return Err(GuidanceError::InvalidParameter {
                name: "min_speed_mps",
                value: self.min_speed_mps,
                expected: "finite and >= 0",
            });
        }
        if !(self.stop_turn_deg > 0.0 && self.stop_turn_deg <= 180.0) {
            return Err(GuidanceError::InvalidParameter {
                name: "stop_turn_deg",
                value: self.stop_turn_deg,
                expected: "in (0, 180]",
            });
        }
        Ok(())
    }
}

/// The follower's output for one update.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Guidance {
    pub setpoint: PositionSetpoint,
    /// dZ: signed horizontal distance from the current leg, positive LEFT of travel, m.
    pub cross_track_m: f64,
    /// Below the current leg positive, m.
    pub vertical_m: f64,
    /// Progress along the current leg from its start, m.
    pub along_track_m: f64,
    /// The waypoint being flown to (the last one once finished); `None` without waypoints.
    pub target: Option<usize>,
    /// Waypoint passed at this update (each exactly once).
    pub reached: Option<usize>,
    /// Every waypoint has been reached.
    pub finished: bool,
    /// Speed of the reference along the path, m/s.
    pub speed_mps: f64,
}

/// What the follower knows about the turn at a waypoint.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Corner {
    /// Between the incoming and outgoing legs, rad (0 for the last waypoint).
    pub turn_rad: f64,
    /// The vehicle stops here (the last waypoint or a turn sharper than `stop_turn_deg`).
    pub stop: bool,
    /// Constant-velocity corner speed, m/s.
    pub speed_mps: f64,
    /// Fly-by switching distance before the waypoint, m (0 for fly-over).
    pub anticipation_m: f64,
    /// Constant-velocity slow zone before and after the waypoint, m.
    pub slow_before_m: f64,
    pub slow_after_m: f64,
    /// Constant-velocity fly-by: the turn arc tangent to both legs, flown after the switch.
    pub arc: Option<TurnArc>,
}

/// A circular arc tangent to the incoming leg `anticipation` before the waypoint and to the
/// outgoing leg as far after it, in the plane of the two legs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TurnArc {
    pub center_ned_m: Vector3<f64>,
    pub radius_m: f64,
    /// Unit rotation axis `u_in x u_out`: the arc turns positively about it.
    pub axis: Vector3<f64>,
    /// Unit vector from the centre to the arc's start.
    pub start_dir: Vector3<f64>,
    /// Angle swept, rad (the turn angle).
    pub sweep_rad: f64,
}

/// A constant-velocity fly-over turn, flown after passing over the waypoint: an arc of radius
/// `R` from the waypoint, tangent to the incoming leg, turning past the outgoing leg's direction
/// by an intercept angle; a straight intercept; and an arc of the same radius back onto the
/// outgoing leg, tangent to it (ARINC 424's fly-over turn with a rejoin). Its swing beyond the
/// outgoing leg's line is `R (1 - cos theta)` ([`super::switching::fly_over_overshoot_m`]), so
/// the radius that keeps it within [`CORNER_MARGIN`] of the acceptance radius is the one the
/// corner speed was already chosen for. Sampled: positions, unit tangents and curvature vectors
/// (towards the turn's centre, 1/m).
#[derive(Debug, Clone, PartialEq)]
pub struct FlyOverTurn {
    pub points: Vec<Vector3<f64>>,
    tangents: Vec<Vector3<f64>>,
    curvature: Vec<Vector3<f64>>,
    /// Where it rejoins the outgoing leg, m after the waypoint.
    pub rejoin_m: f64,
    /// Its largest curvature, 1/m (`1 / R`): the corner speed keeps `v^2 / R` within
    /// `max_acc_mps2`.
    pub max_curvature_per_m: f64,
    /// The steepest its tangent points down and up (NED z of the unit tangent): the corner
    /// speed keeps the turn's vertical speed within the descent and climb limits (a turn over
    /// a peak between a climb and a descent swings up, then must come down the descent).
    pub max_down_slope: f64,
    pub max_up_slope: f64,
}

/// The steepest intercept of the outgoing leg after a fly-over turn, rad.
const FLY_OVER_INTERCEPT_RAD: f64 = std::f64::consts::FRAC_PI_4;
/// A fly-over turn smaller than this (a tiny acceptance radius) is not drawn, m.
const FLY_OVER_TURN_MIN_M: f64 = 0.05;

impl FlyOverTurn {
    /// The turn at `w` from `u_in` to `u_out` (unit vectors, `theta` apart) with radius `r`.
    fn new(w: Vector3<f64>, u_in: Vector3<f64>, u_out: Vector3<f64>, r: f64) -> Option<Self> {
        let theta = turn_angle_rad(Some(u_in), Some(u_out));
        let outside = u_in - u_out * u_in.dot(&u_out);
        if theta < 1e-3 || outside.norm() < 1e-9 || !(r > 0.0 && r.is_finite()) {
            return None;
        }
        // In the legs' plane: x along the outgoing leg, y to the outside of the corner (where
        // the incoming leg comes from); headings measured from x towards y.
        let (ex, ey) = (u_out, outside.normalize());
        let at = |x: f64, y: f64| w + ex * x + ey * y;
        let dir = |psi: f64| ex * psi.cos() + ey * psi.sin();
        let (alpha, straight_per_r) = Self::intercept(theta);
        let straight = r * straight_per_r;
        let step = 2.0 * (1.0 - PLANNED_PATH_TOLERANCE_M / r).clamp(-1.0, 1.0).acos();
        let step = step.clamp(1e-3, 0.05);
        let (mut points, mut tangents, mut curvature) = (Vec::new(), Vec::new(), Vec::new());
        // Arc 1, clockwise from heading theta to -alpha about (R sin theta, -R cos theta).
        let c1 = (r * theta.sin(), -r * theta.cos());
        let n1 = (((theta + alpha) / step).ceil() as usize).max(2);
        for k in 0..=n1 {
            let psi = theta - (theta + alpha) * k as f64 / n1 as f64;
            let p = at(c1.0 - r * psi.sin(), c1.1 + r * psi.cos());
            points.push(p);
            tangents.push(dir(psi));
            curvature.push((at(c1.0, c1.1) - p) / (r * r));
        }
        // The intercept, then arc 2, anticlockwise from -alpha to 0 about (x2, R).
        let (x1, y1) = (
            r * (theta.sin() + alpha.sin()),
            r * (alpha.cos() - theta.cos()),
        );
        let (xs, ys) = (x1 + straight * alpha.cos(), y1 - straight * alpha.sin());
        if straight > 1e-9 {
            points.push(at(xs, ys));
            tangents.push(dir(-alpha));
            curvature.push(Vector3::zeros());
        }
        let x2 = xs + r * alpha.sin();
        let n2 = ((alpha / step).ceil() as usize).max(2);
        for k in 1..=n2 {
            let psi = -alpha + alpha * k as f64 / n2 as f64;
            let p = at(x2 + r * psi.sin(), r - r * psi.cos());
            points.push(p);
            tangents.push(dir(psi));
            curvature.push((at(x2, r) - p) / (r * r));
        }
        // Exactly on the outgoing leg at the end.
        if let Some(last) = points.last_mut() {
            *last = at(x2, 0.0);
        }
        let max_down_slope = tangents.iter().map(|t| t.z).fold(0.0, f64::max);
        let max_up_slope = tangents.iter().map(|t| -t.z).fold(0.0, f64::max);
        Some(Self {
            points,
            tangents,
            curvature,
            rejoin_m: x2,
            max_curvature_per_m: 1.0 / r,
            max_down_slope,
            max_up_slope,
        })
    }

    /// How far after the waypoint a turn of radius `r` rejoins the outgoing leg, m (it scales
    /// with `r`).
    fn rejoin_per_radius(theta: f64) -> f64 {
        let (alpha, straight) = Self::intercept(theta);
        theta.sin() + 2.0 * alpha.sin() + straight * alpha.cos()
    }

    /// The intercept angle after a turn of `theta` and the straight's length per metre of
    /// radius: as steep as [`FLY_OVER_INTERCEPT_RAD`] where the straight between the arcs has
    /// room (`2 cos alpha >= 1 + cos theta`), else the two arcs meet.
    fn intercept(theta: f64) -> (f64, f64) {
        let alpha = FLY_OVER_INTERCEPT_RAD.min(((1.0 + theta.cos()) / 2.0).clamp(-1.0, 1.0).acos());
        let straight = ((2.0 * alpha.cos() - 1.0 - theta.cos()) / alpha.sin().max(1e-9)).max(0.0);
        (alpha, straight)
    }

    /// The point of the turn nearest to `p`, searched from sample `from` on (the follower's
    /// progress, so that a vehicle thrown wide is not handed a later part of the turn): the
    /// point, its tangent, its curvature vector, the segment it is on and whether that is the
    /// turn's end.
    fn closest(
        &self,
        p: &Vector3<f64>,
        from: usize,
    ) -> (Vector3<f64>, Vector3<f64>, Vector3<f64>, usize, bool) {
        let last = self.points.len() - 2;
        let lo = from.saturating_sub(1).min(last);
        let hi = (from + 24).min(last);
        let mut best = (f64::INFINITY, lo, 0.0);
        for k in lo..=hi {
            let (a, b) = (self.points[k], self.points[k + 1]);
            let ab = b - a;
            let s = ((p - a).dot(&ab) / ab.norm_squared().max(1e-18)).clamp(0.0, 1.0);
            let d = (a + ab * s - p).norm_squared();
            if d < best.0 {
                best = (d, k, s);
            }
        }
        let (_, k, s) = best;
        let q = self.points[k] + (self.points[k + 1] - self.points[k]) * s;
        let t = (self.tangents[k] * (1.0 - s) + self.tangents[k + 1] * s).normalize();
        let c = self.curvature[k] * (1.0 - s) + self.curvature[k + 1] * s;
        (q, t, c, k, k == last && s >= 1.0 - 1e-9)
    }
}

/// A constant-velocity setpoint towards `target` (the path's point for the vehicle at `pos`),
/// at most `capture_m` from the vehicle, with the path's velocity and acceleration fed forward.
fn captured(
    pos: &Vector3<f64>,
    target: Vector3<f64>,
    vel: Vector3<f64>,
    acc: Vector3<f64>,
    capture_m: f64,
) -> PositionSetpoint {
    let mut offset = target - pos;
    let n = offset.norm();
    if n > capture_m {
        offset *= capture_m / n;
    }
    PositionSetpoint {
        pos_ned_m: pos + offset,
        vel_ff_ned_mps: vel,
        acc_ff_ned_mps2: acc,
        yaw_rad: 0.0,
        climb_override_mps: None,
        acceleration_only: [false; 3],
    }
}

/// Index of the segment of `points` nearest to `p` (segment `k` joins points `k` and `k + 1`;
/// a single point is segment 0); `None` when empty.
fn nearest_segment(points: &[Vector3<f64>], p: &Vector3<f64>) -> Option<usize> {
    if points.len() < 2 {
        return (!points.is_empty()).then_some(0);
    }
    (0..points.len() - 1)
        .map(|k| {
            let d = super::track::distance_to_polyline_m(&points[k..k + 2], p);
            (k, d)
        })
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .map(|(k, _)| k)
}

impl TurnArc {
    fn new(
        w: Vector3<f64>,
        u_in: Vector3<f64>,
        u_out: Vector3<f64>,
        d: f64,
        turn: f64,
    ) -> Option<Self> {
        let axis = u_in.cross(&u_out);
        if axis.norm() < 1e-9 || d <= 1e-6 {
            return None;
        }
        let axis = axis.normalize();
        let radius_m = d / (0.5 * turn).tan();
        let inward = (u_out - u_in).normalize();
        let center_ned_m = w + inward * (radius_m / (0.5 * turn).cos());
        let start = w - u_in * d;
        Some(Self {
            center_ned_m,
            radius_m,
            axis,
            start_dir: (start - center_ned_m) / radius_m,
            sweep_rad: turn,
        })
    }

    /// The arc point closest to `p`, the unit tangent there, and how far round the arc it is
    /// (rad, clamped to `[0, sweep]`).
    fn closest(&self, p: &Vector3<f64>) -> (Vector3<f64>, Vector3<f64>, f64) {
        let rel = p - self.center_ned_m;
        let in_plane = rel - self.axis * rel.dot(&self.axis);
        let raw = if in_plane.norm() < 1e-9 {
            0.0
        } else {
            let r = in_plane.normalize();
            self.start_dir
                .cross(&r)
                .dot(&self.axis)
                .atan2(self.start_dir.dot(&r))
                .rem_euclid(std::f64::consts::TAU)
        };
        // Angles in the gap beyond the end belong to the nearer end of the arc.
        let gap_mid = self.sweep_rad + 0.5 * (std::f64::consts::TAU - self.sweep_rad);
        let phi = if raw > gap_mid {
            0.0
        } else {
            raw.min(self.sweep_rad)
        };
        let dir = nalgebra::UnitQuaternion::from_axis_angle(
            &nalgebra::Unit::new_normalize(self.axis),
            phi,
        ) * self.start_dir;
        (
            self.center_ned_m + dir * self.radius_m,
            self.axis.cross(&dir),
            phi,
        )
    }
}

#[derive(Debug, Clone)]
struct PlanState {
    plan: MinJerkPlan,
    /// Plan point `i` is waypoint `offset + i`.
    offset: usize,
    /// Reference time on the plan, s.
    tau_s: f64,
}

/// The path follower (see the module doc).
#[derive(Debug, Clone)]
pub struct PathFollower {
    params: GuidanceParams,
    waypoints: Vec<Waypoint>,
    tracks: Vec<Track>,
    corners: Vec<Corner>,
    current: usize,
    finished: bool,
    last_t_s: Option<f64>,
    held_yaw_rad: Option<f64>,
    last_yaw_rad: Option<f64>,
    plan: Option<PlanState>,
    replan_pending: bool,
    /// The vehicle has come off the fly-by arc (or the fly-over turn) onto the current leg.
    arc_done: bool,
    /// Constant-velocity fly-over turns, per waypoint ([`GuidanceParams::fly_over_turn`]).
    turns: Vec<Option<FlyOverTurn>>,
    /// The sample of the fly-over turn being flown the vehicle has got to.
    turn_k: usize,
    /// The vehicle has passed over the waypoint the fly-over turn starts at.
    turn_started: bool,
    /// The planned path ([`Self::planned_path`]).
    planned: Vec<Vector3<f64>>,
}

/// Time step at which a min-jerk plan is sampled for the planned path, s.
const PLANNED_PATH_DT_S: f64 = 0.01;
/// How far the planned path's polyline may be from the curve it stands for, m (its samples
/// are thinned by RDP to this; an arc's chords are kept within it).
const PLANNED_PATH_TOLERANCE_M: f64 = 0.002;

/// `plan` sampled from `from_s` to its end, thinned to [`PLANNED_PATH_TOLERANCE_M`].
fn sampled_plan(plan: &MinJerkPlan, from_s: f64) -> Vec<Vector3<f64>> {
    let end = plan.duration_s();
    let n = ((end - from_s).max(0.0) / PLANNED_PATH_DT_S).ceil() as usize;
    let pts: Vec<Vector3<f64>> = (0..=n)
        .map(|k| {
            plan.sample((from_s + k as f64 * PLANNED_PATH_DT_S).min(end))
                .0
        })
        .collect();
    super::planning::rdp::rdp(&pts, PLANNED_PATH_TOLERANCE_M)
        .into_iter()
        .map(|i| pts[i])
        .collect()
}

impl PathFollower {
    pub fn new(params: GuidanceParams) -> Result<Self, GuidanceError> {
        params.validate()?;
        Ok(Self {
            params,
            waypoints: Vec::new(),
            tracks: Vec::new(),
            corners: Vec::new(),
            current: 0,
            finished: true,
            last_t_s: None,
            held_yaw_rad: None,
            last_yaw_rad: None,
            plan: None,
            replan_pending: false,
            arc_done: false,
            turns: Vec::new(),
            turn_k: 0,
            turn_started: false,
            planned: Vec::new(),
        })
    }

    pub fn params(&self) -> &GuidanceParams {
        &self.params
    }

    /// Replaces the path: legs `start -> waypoints[0] -> waypoints[1] -> ...`. Forgets the
    /// progress on the previous path. A min-jerk plan starts at rest at `start_ned_m`.
    pub fn set_legs(
        &mut self,
        waypoints: &[Waypoint],
        start_ned_m: Vector3<f64>,
    ) -> Result<(), GuidanceError> {
        if !start_ned_m.iter().all(|v| v.is_finite()) {
            return Err(GuidanceError::InvalidStart);
        }
        for (index, w) in waypoints.iter().enumerate() {
            if let Some(&value) = w.pos_ned_m.iter().find(|v| !v.is_finite()) {
                return Err(GuidanceError::InvalidWaypoint {
                    index,
                    field: "pos_ned_m",
                    value,
                    expected: "finite",
                });
            }
            if !(w.acceptance_radius_m.is_finite() && w.acceptance_radius_m > 0.0) {
                return Err(GuidanceError::InvalidWaypoint {
                    index,
                    field: "acceptance_radius_m",
                    value: w.acceptance_radius_m,
                    expected: "finite and > 0",
                });
            }
            if let Some(v) = w.speed_mps {
                if !(v.is_finite() && v > 0.0) {
                    return Err(GuidanceError::InvalidWaypoint {
                        index,
                        field: "speed_mps",
                        value: v,
                        expected: "finite and > 0",
                    });
                }
            }
        }
        self.waypoints = waypoints.to_vec();
        self.tracks = waypoints
            .iter()
            .scan(start_ned_m, |from, w| {
                let t = Track::new(*from, w.pos_ned_m);
                *from = w.pos_ned_m;
                Some(t)
            })
            .collect();
        self.current = 0;
        self.arc_done = false;
        self.turn_k = 0;
        self.turn_started = false;
        self.finished = waypoints.is_empty();
        self.replan_pending = false;
        self.plan = None;
        self.compute_corners();
        if self.params.trajectory != TrajectoryKind::ConstantVelocity && !waypoints.is_empty() {
            let z = Vector3::zeros();
            self.plan = Some(PlanState {
                plan: self.build_plan(start_ned_m, z, z, 0),
                offset: 0,
                tau_s: 0.0,
            });
        }
        self.planned = match &self.plan {
            Some(ps) => sampled_plan(&ps.plan, 0.0),
            None => self.constant_velocity_path(),
        };
        Ok(())
    }

    /// The path the follower means to fly, as a polyline (NED, m): what "off the path" is
    /// measured from (the summary's `max_cross_track_m`, the log's `path_deviation_m`, the
    /// review). It starts where the legs start and goes through every fly-over waypoint;
    /// a fly-by corner is its turn, not the waypoint:
    ///
    /// * constant velocity: the straight legs, and at each fly-by corner the arc tangent to
    ///   both legs that the follower turns on after switching (`anticipation_m` before and
    ///   after the waypoint);
    /// * minimum jerk: the plan's reference itself (corner blends or the spline through the
    ///   points), sampled every 10 ms; a re-plan (a new cruise speed) keeps what was planned
    ///   up to where it re-planned from.
    ///
    /// Within 2 mm of the curve; empty without legs.
    pub fn planned_path(&self) -> &[Vector3<f64>] {
        &self.planned
    }

    /// The constant-velocity planned path: straight legs, fly-by corners as their arcs.
    fn constant_velocity_path(&self) -> Vec<Vector3<f64>> {
        let Some(first) = self.tracks.first() else {
            return Vec::new();
        };
        let mut out = vec![first.from_ned_m];
        for (i, w) in self.waypoints.iter().enumerate() {
            match self.corners.get(i).and_then(|c| c.arc) {
                Some(arc) => {
                    // Chords within the tolerance: sagitta r (1 - cos(step / 2)).
                    let step = 2.0
                        * (1.0 - PLANNED_PATH_TOLERANCE_M / arc.radius_m)
                            .clamp(-1.0, 1.0)
                            .acos();
                    let n = ((arc.sweep_rad / step.max(1e-3)).ceil() as usize).clamp(1, 720);
                    let axis = nalgebra::Unit::new_normalize(arc.axis);
                    for k in 0..=n {
                        let phi = arc.sweep_rad * k as f64 / n as f64;
                        let dir =
                            nalgebra::UnitQuaternion::from_axis_angle(&axis, phi) * arc.start_dir;
                        out.push(arc.center_ned_m + dir * arc.radius_m);
                    }
                }
                None => {
                    out.push(w.pos_ned_m);
                    if let Some(turn) = self.turns.get(i).and_then(Option::as_ref) {
                        out.extend(turn.points.iter().skip(1));
                    }
                }
            }
        }
        out
    }

    /// The constant-velocity fly-over turn after waypoint `i`, if it has one.
    pub fn fly_over_turn(&self, i: usize) -> Option<&FlyOverTurn> {
        self.turns.get(i).and_then(Option::as_ref)
    }

    /// Changes the cruise speed (DO_CHANGE_SPEED, MPC_XY_CRUISE). Constant-velocity guidance
    /// uses it at once; a min-jerk plan is re-planned from the next point where the reference
    /// flies straight.
    pub fn set_cruise_speed(&mut self, speed_mps: f64) -> Result<(), GuidanceError> {
        if !(speed_mps.is_finite() && speed_mps > 0.0) {
            return Err(GuidanceError::InvalidParameter {
                name: "cruise_speed_mps",
                value: speed_mps,
                expected: "finite and > 0",
            });
        }
        self.params.cruise_speed_mps = speed_mps;
        self.compute_corners();
        if self.plan.is_some() {
            self.replan_pending = true;
        } else if !self.waypoints.is_empty() {
            self.planned = self.constant_velocity_path();
        }
        Ok(())
    }

    pub fn cruise_speed_mps(&self) -> f64 {
        self.params.cruise_speed_mps
    }

    pub fn waypoints(&self) -> &[Waypoint] {
        &self.waypoints
    }

    /// The legs: leg `i` ends at waypoint `i`.
    pub fn tracks(&self) -> &[Track] {
        &self.tracks
    }

    /// Turn data per waypoint.
    pub fn corners(&self) -> &[Corner] {
        &self.corners
    }

    /// The min-jerk plan being flown (its time origin is the last (re-)plan).
    pub fn plan(&self) -> Option<&MinJerkPlan> {
        self.plan.as_ref().map(|p| &p.plan)
    }

    /// The waypoint being flown to.
    pub fn current(&self) -> usize {
        self.current
    }

    pub fn finished(&self) -> bool {
        self.finished
    }

    /// The path as a polyline: the start, then every waypoint.
    pub fn polyline(&self) -> Vec<Vector3<f64>> {
        self.tracks
            .first()
            .map(|t| t.from_ned_m)
            .into_iter()
            .chain(self.waypoints.iter().map(|w| w.pos_ned_m))
            .collect()
    }

    /// Distance of `pos_ned_m` from the whole planned path ([`Self::planned_path`]), m.
    /// Unlike dZ, which is measured against the leg being flown and jumps by `d sin(theta)`
    /// at a fly-by switch, this is what a person sees as "off the path": a fly-over
    /// overshoot, or a fly-by corner cut deeper or wider than its planned turn. 0 without
    /// waypoints.
    pub fn path_deviation_m(&self, pos_ned_m: &Vector3<f64>) -> f64 {
        if self.waypoints.is_empty() {
            return 0.0;
        }
        super::track::distance_to_polyline_m(&self.planned, pos_ned_m)
    }

    /// The fly-by switching distance at waypoint `i` as used by [`Self::update`], m.
    pub fn anticipation_m(&self, i: usize) -> f64 {
        if self.params.switching == WaypointSwitch::FlyOver {
            return 0.0;
        }
        match (&self.plan, self.params.trajectory) {
            (Some(p), TrajectoryKind::MinJerk) if i >= p.offset => {
                p.plan.corner_extent_m(i - p.offset).0
            }
            _ => self.corners.get(i).map_or(0.0, |c| c.anticipation_m),
        }
    }

    /// One step at time `t_s` with the vehicle state `nav`.
    pub fn update(&mut self, t_s: f64, nav: &NavState) -> Guidance {
        let dt = self.last_t_s.map_or(0.0, |last| (t_s - last).max(0.0));
        self.last_t_s = Some(t_s);
        let pos = nav.pos_ned_m;
        let vehicle_yaw = nav.attitude.euler_angles().2;
        let held = *self.held_yaw_rad.get_or_insert(vehicle_yaw);
        if self.waypoints.is_empty() {
            let yaw = self.last_yaw_rad.unwrap_or(held);
            return Guidance {
                setpoint: PositionSetpoint::hold(pos, yaw),
                cross_track_m: 0.0,
                vertical_m: 0.0,
                along_track_m: 0.0,
                target: None,
                reached: None,
                finished: true,
                speed_mps: 0.0,
            };
        }

        let mut reached = None;
        let mut dev = self.tracks[self.current].deviation(&pos);
        if !self.finished {
            let i = self.current;
            let w = &self.waypoints[i];
            let last = i + 1 == self.waypoints.len();
            let track = &self.tracks[i];
            // A stop is a stop: only the acceptance radius (or, for a vehicle that cannot
            // stop, passing the waypoint) completes it.
            let switch = if self.params.trajectory == TrajectoryKind::Spline && !last {
                // The spline passes its points off the legs' geometry: the reference passing
                // the point (its clock waits for a lagging vehicle) is the switch.
                self.spline_passed(i)
            } else if self.corners[i].stop && self.params.min_speed_mps == 0.0 {
                // Constant velocity, a stop between legs: within the acceptance radius and at
                // the waypoint along the leg, so that a radius wider than the braking distance
                // does not end the stop early (the next leg would start metres from where the
                // vehicle is, with its full speed fed forward at once). The last waypoint, and
                // a minimum-jerk plan's stops (its reference is continuous), are reached at
                // the radius, as PX4 reaches a mission item.
                let at = self.params.trajectory != TrajectoryKind::ConstantVelocity
                    || last
                    || dev.along_track_m >= track.length_m() - STOP_REACHED_M;
                (dev.distance_to_end_m <= w.acceptance_radius_m && at)
                    || track.direction().is_none()
            } else {
                let strategy = if last {
                    WaypointSwitch::FlyOver
                } else {
                    self.params.switching
                };
                should_switch(
                    strategy,
                    &dev,
                    track.length_m(),
                    w.acceptance_radius_m,
                    self.anticipation_m(i),
                )
            };
            if switch {
                reached = Some(i);
                if last {
                    self.finished = true;
                } else {
                    self.current += 1;
                    self.arc_done = false;
                    self.turn_k = 0;
                    self.turn_started = false;
                    dev = self.tracks[self.current].deviation(&pos);
                }
            }
        }

        let (setpoint, speed) = match self.params.trajectory {
            TrajectoryKind::ConstantVelocity => self.constant_velocity_setpoint(&pos, &dev),
            TrajectoryKind::MinJerk | TrajectoryKind::Spline => self.min_jerk_setpoint(&pos, dt),
        };
        let yaw = match self.params.yaw {
            YawMode::Hold => held,
            YawMode::AlongTrack => {
                let v = setpoint.vel_ff_ned_mps;
                if v.x.hypot(v.y) > 0.3 {
                    v.y.atan2(v.x)
                } else if let (false, Some(c)) =
                    (self.finished, self.tracks[self.current].course_rad())
                {
                    c
                } else {
                    self.last_yaw_rad.unwrap_or(vehicle_yaw)
                }
            }
        };
        self.last_yaw_rad = Some(yaw);
        Guidance {
            setpoint: PositionSetpoint {
                yaw_rad: yaw,
                ..setpoint
            },
            cross_track_m: dev.cross_track_m,
            vertical_m: dev.vertical_m,
            along_track_m: dev.along_track_m,
            target: Some(self.current),
            reached,
            finished: self.finished,
            speed_mps: speed,
        }
    }

    /// The along-leg speed limit of leg `i`: horizontal part at most the leg's speed, vertical
    /// part within the climb and descent limits.
    fn leg_speed_mps(&self, i: usize) -> f64 {
        let horizontal = self.waypoints[i]
            .speed_mps
            .unwrap_or(self.params.cruise_speed_mps);
        let Some(u) = self.tracks[i].direction() else {
            return horizontal;
        };
        let mut v = f64::INFINITY;
        let uh = u.x.hypot(u.y);
        if uh > 1e-9 {
            v = v.min(horizontal / uh);
        }
        if u.z < -1e-9 {
            v = v.min(self.params.max_climb_mps / -u.z);
        } else if u.z > 1e-9 {
            v = v.min(self.params.max_descent_mps / u.z);
        }
        v
    }

    /// Directions into and out of waypoint `i`, skipping zero-length legs.
    fn corner_directions(&self, i: usize) -> (Option<Vector3<f64>>, Option<Vector3<f64>>) {
        let u_in = self.tracks[..=i].iter().rev().find_map(Track::direction);
        let u_out = self.tracks[i + 1..].iter().find_map(Track::direction);
        (u_in, u_out)
    }

    fn compute_corners(&mut self) {
        let p = self.params;
        let n = self.waypoints.len();
        let a = p.max_acc_mps2;
        let mut corners = Vec::with_capacity(n);
        let mut turns = Vec::with_capacity(n);
        for i in 0..n {
            let last = i + 1 == n;
            let (u_in, u_out) = self.corner_directions(i);
            let turn = if last {
                0.0
            } else {
                turn_angle_rad(u_in, u_out)
            };
            let stop = last || turn.to_degrees() >= p.stop_turn_deg;
            let v_in = self.leg_speed_mps(i);
            let v_out = if last {
                v_in
            } else {
                self.leg_speed_mps(i + 1)
            };
            let r_acc = self.waypoints[i].acceptance_radius_m;
            let (speed, anticipation) = if stop {
                (p.min_speed_mps, 0.0)
            } else {
                let v = v_in
                    .min(v_out)
                    .min(corner_speed_mps(
                        p.switching,
                        turn,
                        CORNER_MARGIN * r_acc,
                        a,
                    ))
                    .max(p.min_speed_mps);
                let max_d = 0.5
                    * self.tracks[i].length_m().min(
                        self.tracks[i + 1..]
                            .iter()
                            .map(Track::length_m)
                            .fold(f64::INFINITY, |m, l| if l > 1e-6 { m.min(l) } else { m }),
                    );
                match p.switching {
                    WaypointSwitch::FlyBy => {
                        let d = anticipation_for_radius_m(turn_radius_m(v, a), turn, max_d);
                        if turn > 1e-6 && d > 1e-6 {
                            // A capped anticipation is a tighter arc: fly it slower.
                            let r = d / (0.5 * turn).tan();
                            ((a * r).sqrt().min(v).max(p.min_speed_mps), d)
                        } else {
                            (v, d)
                        }
                    }
                    WaypointSwitch::FlyOver => (v, 0.0),
                }
            };
            // Constant velocity, fly-over: the planned turn, and its corner speed from its
            // curvature.
            let turn_shape = match (p.switching, stop, u_in, u_out) {
                (WaypointSwitch::FlyOver, false, Some(ui), Some(uo))
                    if p.fly_over_turn
                        && p.trajectory == TrajectoryKind::ConstantVelocity
                        && turn > 1e-3 =>
                {
                    // The radius the corner speed allows (its swing within the margin of the
                    // acceptance radius), smaller where the rejoin would pass the middle of
                    // the outgoing leg.
                    let next_len = self.tracks[i + 1..]
                        .iter()
                        .map(Track::length_m)
                        .find(|l| *l > 1e-6)
                        .unwrap_or(0.0);
                    let r = turn_radius_m(speed, a)
                        .min(0.5 * next_len / FlyOverTurn::rejoin_per_radius(turn).max(1e-9));
                    (r * (1.0 - turn.cos()) >= FLY_OVER_TURN_MIN_M)
                        .then(|| FlyOverTurn::new(self.waypoints[i].pos_ned_m, ui, uo, r))
                        .flatten()
                }
                _ => None,
            };
            let speed = match &turn_shape {
                Some(t) => v_in
                    .min(v_out)
                    .min((a / t.max_curvature_per_m.max(1e-9)).sqrt())
                    .min(p.max_descent_mps / t.max_down_slope.max(1e-9))
                    .min(p.max_climb_mps / t.max_up_slope.max(1e-9))
                    .max(p.min_speed_mps),
                None => speed,
            };
            let arc = match (p.switching, stop, u_in, u_out) {
                (WaypointSwitch::FlyBy, false, Some(ui), Some(uo)) => {
                    TurnArc::new(self.waypoints[i].pos_ned_m, ui, uo, anticipation, turn)
                }
                _ => None,
            };
            let decel = |v_leg: f64| ((v_leg * v_leg - speed * speed).max(0.0)) / (2.0 * a);
            let after = turn_shape
                .as_ref()
                .map_or(anticipation.max(turn_radius_m(speed, a)), |t| t.rejoin_m);
            corners.push(Corner {
                turn_rad: turn,
                stop,
                speed_mps: speed,
                anticipation_m: anticipation,
                slow_before_m: anticipation + decel(v_in),
                slow_after_m: after + decel(v_out),
                arc,
            });
            turns.push(turn_shape);
        }
        self.corners = corners;
        self.turns = turns;
    }

    /// Whether the spline's reference has passed waypoint `i`.
    fn spline_passed(&self, i: usize) -> bool {
        let Some(ps) = &self.plan else {
            return true;
        };
        let Some(j) = i.checked_sub(ps.offset) else {
            return true;
        };
        // The end of the last piece of the leg to `j`; a point dropped (a zero-length leg) is
        // passed with the leg before it.
        let mut end_s = None;
        for s in ps.plan.segments() {
            if let SegmentKind::Spline { to_point } = s.kind {
                if to_point == j {
                    end_s = Some(s.start_s + s.quintic.duration_s);
                } else if to_point > j {
                    return ps.tau_s >= end_s.unwrap_or(s.start_s);
                }
            }
        }
        ps.tau_s >= end_s.unwrap_or_else(|| ps.plan.duration_s())
    }

    /// The plan from `start` (moving at `start_vel`, accelerating at `start_acc`) through
    /// waypoints `from..`: for min-jerk straight legs and blends (the start's speed along the
    /// first leg), or the spline.
    fn build_plan(
        &self,
        start: Vector3<f64>,
        start_vel: Vector3<f64>,
        start_acc: Vector3<f64>,
        from: usize,
    ) -> MinJerkPlan {
        let p = self.params;
        if p.trajectory == TrajectoryKind::Spline {
            let points: Vec<SplinePoint> = (from..self.waypoints.len())
                .map(|i| SplinePoint {
                    pos_ned_m: self.waypoints[i].pos_ned_m,
                    leg_speed_mps: self.waypoints[i].speed_mps.unwrap_or(p.cruise_speed_mps),
                    stop: self.corners[i].stop,
                })
                .collect();
            let lim = SplineLimits {
                max_acc_mps2: p.max_acc_mps2,
                max_jerk_mps3: p.max_jerk_mps3,
                max_climb_mps: p.max_climb_mps,
                max_descent_mps: p.max_descent_mps,
            };
            return plan_spline(start, start_vel, start_acc, &points, &lim);
        }
        let start_speed = start_vel.norm();
        let n = self.waypoints.len();
        let points: Vec<PlanPoint> = (from..n)
            .map(|i| {
                let w = &self.waypoints[i];
                let last = i + 1 == n;
                let c = &self.corners[i];
                let corner = if last || c.stop {
                    CornerShape::Stop
                } else if c.turn_rad < 1e-3 {
                    CornerShape::Pass
                } else {
                    let (u_in, u_out) = self.corner_directions(i);
                    match (u_in, u_out) {
                        (Some(a), Some(b)) => {
                            let by = p.switching == WaypointSwitch::FlyBy;
                            let ex = unit_blend_excursion_m(by, a, b).max(1e-9);
                            let size = CORNER_MARGIN * w.acceptance_radius_m / ex;
                            if by {
                                CornerShape::FlyBy {
                                    anticipation_m: size,
                                }
                            } else {
                                CornerShape::FlyOver { rejoin_m: size }
                            }
                        }
                        _ => CornerShape::Pass,
                    }
                };
                PlanPoint {
                    pos_ned_m: w.pos_ned_m,
                    leg_speed_mps: self.leg_speed_mps(i),
                    corner,
                    corner_speed_mps: f64::INFINITY,
                }
            })
            .collect();
        plan_min_jerk(
            start,
            start_speed,
            &points,
            &PlanLimits {
                max_acc_mps2: p.max_acc_mps2,
                max_jerk_mps3: p.max_jerk_mps3,
                max_climb_mps: p.max_climb_mps,
                max_descent_mps: p.max_descent_mps,
            },
        )
    }

    fn constant_velocity_setpoint(
        &mut self,
        pos: &Vector3<f64>,
        dev: &TrackDeviation,
    ) -> (PositionSetpoint, f64) {
        let p = &self.params;
        let i = self.current;
        let track = &self.tracks[i];
        if self.finished {
            return (PositionSetpoint::hold(track.to_ned_m, 0.0), 0.0);
        }
        let length = track.length_m();
        let along = dev.along_track_m;
        let remaining = length - along;
        let here = &self.corners[i];
        let mut v = self.leg_speed_mps(i);
        if i > 0 {
            let prev = &self.corners[i - 1];
            if !prev.stop && along < prev.slow_after_m {
                v = v.min(prev.speed_mps);
            }
            if prev.stop && p.min_speed_mps == 0.0 {
                // Away from a stop as it was braked into: at the acceleration limit.
                v = v.min(
                    (2.0 * p.max_acc_mps2 * along.max(0.0))
                        .sqrt()
                        .max(STOP_START_MPS),
                );
            }
        }
        let stopping = here.stop && p.min_speed_mps == 0.0;
        if stopping {
            v = v.min((2.0 * p.max_acc_mps2 * remaining.max(0.0)).sqrt());
        } else if remaining < here.slow_before_m {
            v = v.min(here.speed_mps);
        }
        v = v.max(p.min_speed_mps);
        // Fly-by: from the switch until the end of the turn arc, the arc is the path.
        if let Some(arc) = (i > 0 && !self.arc_done)
            .then(|| self.corners[i - 1].arc)
            .flatten()
        {
            let (on_arc, tangent, phi) = arc.closest(pos);
            if phi >= arc.sweep_rad {
                self.arc_done = true;
            } else {
                let v = self.corners[i - 1].speed_mps.min(v).max(p.min_speed_mps);
                let centripetal =
                    (arc.center_ned_m - on_arc) * (v * v / (arc.radius_m * arc.radius_m));
                return (
                    captured(pos, on_arc, tangent * v, centripetal, p.capture_distance_m),
                    v,
                );
            }
        }
        // Fly-over: over the waypoint first (a switch inside the acceptance radius comes before
        // it), then the planned turn, until it rejoins the current leg.
        if let Some(turn) = (i > 0 && !self.arc_done)
            .then(|| self.turns[i - 1].as_ref())
            .flatten()
        {
            let v = self.corners[i - 1].speed_mps.min(v).max(p.min_speed_mps);
            let prev = &self.tracks[i - 1];
            let d = prev.deviation(pos);
            // Once over the waypoint, the turn (a sharp one heads back along the leg it left).
            self.turn_started |= d.along_track_m >= prev.length_m();
            let (target, tangent, curvature) = if !self.turn_started {
                let u = prev.direction().unwrap_or_else(Vector3::zeros);
                (prev.point_at(d.along_track_m), u, Vector3::zeros())
            } else {
                let (q, t, c, k, end) = turn.closest(pos, self.turn_k);
                self.turn_k = k;
                if end {
                    self.arc_done = true;
                }
                (q, t, c)
            };
            if !self.arc_done {
                let acc = curvature * (v * v);
                return (
                    captured(pos, target, tangent * v, acc, p.capture_distance_m),
                    v,
                );
            }
        }
        let target_along = if stopping { along.min(length) } else { along };
        let u = track.direction().unwrap_or_else(Vector3::zeros);
        let target = track.point_at(target_along);
        (
            captured(pos, target, u * v, Vector3::zeros(), p.capture_distance_m),
            v,
        )
    }

    fn min_jerk_setpoint(&mut self, pos: &Vector3<f64>, dt: f64) -> (PositionSetpoint, f64) {
        self.maybe_replan(dt);
        let max_lag = self.params.max_lag_m;
        let Some(ps) = self.plan.as_mut() else {
            let end = self.tracks[self.current].to_ned_m;
            return (PositionSetpoint::hold(end, 0.0), 0.0);
        };
        let (p_ref, _, _) = ps.plan.sample(ps.tau_s);
        let lag = (p_ref - pos).norm();
        let rate = (2.0 - lag / max_lag).clamp(0.0, 1.0);
        ps.tau_s += dt * rate;
        let (p, v, a) = ps.plan.sample_led(ps.tau_s, self.params.acc_lead_s * rate);
        (
            PositionSetpoint {
                pos_ned_m: p,
                vel_ff_ned_mps: v * rate,
                acc_ff_ned_mps2: a * (rate * rate),
                yaw_rad: 0.0,
                climb_override_mps: None,
                acceleration_only: [false; 3],
            },
            v.norm() * rate,
        )
    }

    /// Applies a pending cruise-speed change to the min-jerk plan once the reference reaches a
    /// point where it flies straight (inside a cruise segment, or at the start of a straight
    /// speed change), re-planning the rest of the path from there.
    fn maybe_replan(&mut self, dt: f64) {
        if !self.replan_pending {
            return;
        }
        let Some(ps) = &self.plan else {
            self.replan_pending = false;
            return;
        };
        let tau_next = ps.tau_s + dt;
        let segs = ps.plan.segments();
        let Some(k) = ps.plan.segment_index_at(ps.tau_s) else {
            self.replan_pending = false;
            return;
        };
        let eligible = |s: &super::trajectory::PlanSegment| match s.kind {
            SegmentKind::Cruise { to_point }
            | SegmentKind::SpeedChange { to_point }
            | SegmentKind::Spline { to_point } => Some(to_point),
            SegmentKind::Blend { .. } => None,
        };
        let (t_r, to_point) = match eligible(&segs[k]) {
            Some(tp) if matches!(segs[k].kind, SegmentKind::Cruise { .. }) => (ps.tau_s, tp),
            _ => match segs[k + 1..]
                .iter()
                .find_map(|s| eligible(s).map(|tp| (s.start_s, tp)))
            {
                Some(x) => x,
                None => {
                    // Nothing straight is left to re-plan from.
                    self.replan_pending = false;
                    return;
                }
            },
        };
        if t_r > tau_next {
            return;
        }
        let (p, v, a) = ps.plan.sample(t_r);
        let from = ps.offset + to_point;
        let rest = tau_next - t_r;
        let plan = self.build_plan(p, v, a, from);
        // The planned path: what was planned up to `p` (on a straight piece), then the new plan.
        if let Some(k) = nearest_segment(&self.planned, &p) {
            self.planned.truncate(k + 1);
        }
        self.planned.extend(sampled_plan(&plan, 0.0));
        // The follower adds dt again in min_jerk_setpoint; start so that it lands on `rest`.
        self.plan = Some(PlanState {
            plan,
            offset: from,
            tau_s: rest - dt,
        });
        self.replan_pending = false;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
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

    fn wp(n: f64, e: f64, d: f64, r: f64) -> Waypoint {
        Waypoint {
            pos_ned_m: Vector3::new(n, e, d),
            acceptance_radius_m: r,
            speed_mps: None,
        }
    }

    fn square(r: f64) -> Vec<Waypoint> {
        vec![
            wp(20.0, 0.0, -10.0, r),
            wp(20.0, 20.0, -10.0, r),
            wp(0.0, 20.0, -10.0, r),
            wp(0.0, 0.0, -10.0, r),
        ]
    }

    /// A point mass with a velocity loop like the cascade's (P on position plus feed-forward,
    /// first-order velocity response, acceleration limit).
    struct PointMass {
        p: Vector3<f64>,
        v: Vector3<f64>,
    }

    impl PointMass {
        fn step(&mut self, sp: &PositionSetpoint, dt: f64) {
            let v_cmd = (sp.pos_ned_m - self.p) * 1.2 + sp.vel_ff_ned_mps;
            let mut a = (v_cmd - self.v) * 4.0 + sp.acc_ff_ned_mps2;
            if a.norm() > 6.0 {
                a *= 6.0 / a.norm();
            }
            self.v += a * dt;
            self.p += self.v * dt;
        }
    }

    struct Flight {
        reached: Vec<(usize, f64)>,
        min_dist: Vec<f64>,
        max_speed: f64,
        finished_at: Option<f64>,
        max_path_dev: f64,
        /// From the follower's own planned path (fly-by corners as their turns).
        max_planned_dev: f64,
    }

    fn fly(params: GuidanceParams, wps: &[Waypoint], start: Vector3<f64>, t_max: f64) -> Flight {
        let mut f = PathFollower::new(params).unwrap();
        f.set_legs(wps, start).unwrap();
        let mut m = PointMass {
            p: start,
            v: Vector3::zeros(),
        };
        let dt = 0.01;
        let mut out = Flight {
            reached: vec![],
            min_dist: vec![f64::INFINITY; wps.len()],
            max_speed: 0.0,
            finished_at: None,
            max_path_dev: 0.0,
            max_planned_dev: 0.0,
        };
        let poly: Vec<Vector3<f64>> = std::iter::once(start)
            .chain(wps.iter().map(|w| w.pos_ned_m))
            .collect();
        let mut t = 0.0;
        while t < t_max {
            let g = f.update(t, &nav(m.p, m.v));
            if let Some(i) = g.reached {
                out.reached.push((i, t));
            }
            for (k, w) in wps.iter().enumerate() {
                out.min_dist[k] = out.min_dist[k].min((m.p - w.pos_ned_m).norm());
            }
            out.max_path_dev = out
                .max_path_dev
                .max(super::super::track::distance_to_polyline_m(&poly, &m.p));
            out.max_planned_dev = out.max_planned_dev.max(f.path_deviation_m(&m.p));
            if g.finished && out.finished_at.is_none() {
                out.finished_at = Some(t);
            }
            m.step(&g.setpoint, dt);
            out.max_speed = out.max_speed.max(m.v.xy().norm());
            t += dt;
        }
        out
    }

    /// Constant velocity, fly-over: the corner is flown over its waypoint and then as its
    /// planned turn, outside the corner within 0.75 of the acceptance radius, and the planned
    /// path is that turn, so a wide radius flown at speed stays on the path; without the turn
    /// (seed 1's replay) the vehicle's own swing leaves it.
    #[test]
    fn a_fly_over_corner_is_flown_and_planned_as_its_turn() {
        for (r, v) in [(1.0, 3.0), (3.0, 5.0), (5.0, 8.0), (5.0, 12.0)] {
            let params = GuidanceParams {
                switching: WaypointSwitch::FlyOver,
                cruise_speed_mps: v,
                ..GuidanceParams::default()
            };
            let start = Vector3::new(0.0, 0.0, -10.0);
            let wps = square(r);
            let mut f = PathFollower::new(params).unwrap();
            f.set_legs(&wps, start).unwrap();
            let turn = f.fly_over_turn(0).expect("a fly-over turn").clone();
            // Over the waypoint, then out beyond the next leg's line (east of north 20 m) by
            // at most 0.75 r, back onto it tangentially.
            assert_eq!(turn.points[0], wps[0].pos_ned_m);
            let swing = turn.points.iter().map(|q| q.x - 20.0).fold(0.0, f64::max);
            assert!(
                swing > 0.1 * r && swing <= 0.75 * r + 1e-6,
                "r {r}: {swing}"
            );
            let end = *turn.points.last().unwrap();
            assert!((end.x - 20.0).abs() < 1e-9 && end.y > 0.0, "{end}");
            assert!(f.path_deviation_m(&turn.points[40]) < PLANNED_PATH_TOLERANCE_M);
            // The corner speed keeps the turn's curvature within the acceleration limit.
            let c = f.corners()[0].speed_mps;
            assert!(
                c * c * turn.max_curvature_per_m <= params.max_acc_mps2 + 1e-9,
                "{c}"
            );
            let flown = fly(params, &wps, start, 120.0);
            assert!(
                flown.finished_at.is_some(),
                "r {r} v {v}: {:?}",
                flown.reached
            );
            assert!(
                flown.min_dist[0] < 0.3 + 0.1 * r,
                "over it: {}",
                flown.min_dist[0]
            );
            assert!(
                flown.max_planned_dev < 0.5,
                "r {r} v {v}: {}",
                flown.max_planned_dev
            );
            let plain = fly(
                GuidanceParams {
                    fly_over_turn: false,
                    ..params
                },
                &wps,
                start,
                120.0,
            );
            println!(
                "r {r} v {v}: turn {:.3} m, plain {:.3} m, corner {c:.2} m/s",
                flown.max_planned_dev, plain.max_planned_dev
            );
            // Over a peak (a climb, then a steep descent): the turn swings up, and its speed
            // keeps the way down within the descent limit.
            let peak = [
                wp(20.0, 0.0, -18.0, r),
                wp(40.0, 0.0, -6.0, r),
                wp(60.0, 0.0, -6.0, r),
            ];
            let mut fp = PathFollower::new(params).unwrap();
            fp.set_legs(&peak, start).unwrap();
            let t = fp.fly_over_turn(0).expect("a turn over the peak");
            let down = fp.corners()[0].speed_mps * t.max_down_slope;
            assert!(
                down <= params.max_descent_mps + 1e-9,
                "r {r} v {v}: {down} m/s down"
            );
            let flown = fly(params, &peak, start, 200.0);
            assert!(
                flown.finished_at.is_some(),
                "peak, r {r} v {v}: {:?}",
                flown.reached
            );
            assert!(
                flown.max_planned_dev < 1.0,
                "peak r {r} v {v}: {}",
                flown.max_planned_dev
            );
            // A sharp corner (146 deg): the turn heads back along the leg it came in on, and
            // is still flown through to the end, not back to the waypoint.
            let sharp = [
                wp(20.0, 0.0, -10.0, r),
                wp(8.0, 8.0, -10.0, r),
                wp(8.0, 20.0, -10.0, r),
            ];
            let flown = fly(params, &sharp, start, 120.0);
            assert!(
                flown.finished_at.is_some(),
                "sharp, r {r} v {v}: {:?}",
                flown.reached
            );
            assert_eq!(
                flown.reached.iter().map(|x| x.0).collect::<Vec<_>>(),
                [0, 1, 2]
            );
            assert!(
                flown.max_planned_dev < 0.6,
                "sharp r {r} v {v}: {}",
                flown.max_planned_dev
            );
        }
    }

    /// Constant velocity at a stop (a reversal) with a 5 m acceptance radius: the stop is
    /// flown to the waypoint, not ended 5 m short with the next leg started at speed (which
    /// swung the x500 1.6 m off the path in wind), and the next leg starts on the ramp.
    #[test]
    fn a_wide_acceptance_radius_does_not_end_a_stop_early() {
        let wps = [
            wp(20.0, 0.0, -10.0, 5.0),
            wp(2.0, 1.0, -10.0, 5.0),
            wp(2.0, 15.0, -10.0, 5.0),
        ];
        let params = GuidanceParams {
            cruise_speed_mps: 10.0,
            ..GuidanceParams::default()
        };
        let mut f = PathFollower::new(params).unwrap();
        f.set_legs(&wps, Vector3::new(0.0, 0.0, -10.0)).unwrap();
        assert!(f.corners()[0].stop && f.corners()[0].arc.is_none());
        let r = fly(params, &wps, Vector3::new(0.0, 0.0, -10.0), 40.0);
        assert!(r.finished_at.is_some(), "{:?}", r.reached);
        assert!(r.min_dist[0] < 0.4, "came to the stop: {}", r.min_dist[0]);
        assert!(r.max_planned_dev < 0.5, "{}", r.max_planned_dev);
        // Leaving the stop on the ramp: the reference speed grows as sqrt(2 a s).
        let mut f2 = PathFollower::new(params).unwrap();
        f2.set_legs(&wps, Vector3::new(0.0, 0.0, -10.0)).unwrap();
        let at_stop = nav(
            wps[0].pos_ned_m + Vector3::new(-0.1, 0.0, 0.0),
            Vector3::zeros(),
        );
        let g = f2.update(0.0, &at_stop);
        assert_eq!(g.reached, Some(0));
        let g = f2.update(0.01, &at_stop);
        assert!(
            g.setpoint.vel_ff_ned_mps.norm() < 1.0,
            "{}",
            g.setpoint.vel_ff_ned_mps
        );
    }

    #[test]
    fn the_spline_reaches_every_waypoint_once_in_order_faster_than_the_blends_and_a_speed_change_replans_it(
    ) {
        let wps = [
            wp(3.0, 2.0, -2.0, 0.3),
            wp(6.0, -1.0, -3.0, 0.3),
            wp(9.0, 2.0, -2.0, 0.3),
            wp(12.0, 0.0, -2.5, 0.3),
        ];
        let start = Vector3::new(0.0, 0.0, -2.0);
        let params = |trajectory| GuidanceParams {
            trajectory,
            cruise_speed_mps: 3.0,
            max_jerk_mps3: 10.0,
            ..GuidanceParams::default()
        };
        let spline = fly(params(TrajectoryKind::Spline), &wps, start, 30.0);
        let order: Vec<usize> = spline.reached.iter().map(|r| r.0).collect();
        assert_eq!(order, vec![0, 1, 2, 3]);
        let t_spline = spline.finished_at.expect("finished");
        // It passed near every point (the reference passes through them) and stopped on the
        // last.
        for (k, d) in spline.min_dist.iter().enumerate() {
            assert!(*d < 0.3, "waypoint {k}: {d}");
        }
        let blends = fly(params(TrajectoryKind::MinJerk), &wps, start, 30.0);
        let t_blends = blends.finished_at.expect("finished");
        assert!(
            t_spline < 0.9 * t_blends,
            "spline {t_spline} s, blends {t_blends} s"
        );

        // A lower cruise speed replans the rest from the next knot, within the new speed.
        let mut f = PathFollower::new(params(TrajectoryKind::Spline)).unwrap();
        f.set_legs(&wps, start).unwrap();
        let mut m = PointMass {
            p: start,
            v: Vector3::zeros(),
        };
        let (mut t, mut fastest_after, mut finished) = (0.0f64, 0.0f64, false);
        while t < 40.0 && !finished {
            if (t - 2.0).abs() < 1e-9 {
                f.set_cruise_speed(1.0).unwrap();
            }
            let g = f.update(t, &nav(m.p, m.v));
            if t > 6.0 {
                fastest_after = fastest_after.max(g.setpoint.vel_ff_ned_mps.xy().norm());
            }
            finished = g.finished;
            m.step(&g.setpoint, 0.01);
            t = ((t + 0.01) * 100.0).round() / 100.0;
        }
        assert!(finished, "the replanned spline finishes");
        assert!(fastest_after <= 1.0 + 0.02, "{fastest_after}");
    }

    #[test]
    fn invalid_parameters_and_waypoints_are_named() {
        let bad = GuidanceParams {
            cruise_speed_mps: -1.0,
            ..GuidanceParams::default()
        };
        assert!(matches!(
            PathFollower::new(bad),
            Err(GuidanceError::InvalidParameter {
                name: "cruise_speed_mps",
                ..
            })
        ));
        let mut f = PathFollower::new(GuidanceParams::default()).unwrap();
        let mut w = square(1.0);
        w[2].acceptance_radius_m = 0.0;
        assert!(matches!(
            f.set_legs(&w, Vector3::zeros()),
            Err(GuidanceError::InvalidWaypoint {
                index: 2,
                field: "acceptance_radius_m",
                ..
            })
        ));
        w[2].acceptance_radius_m = 1.0;
        w[1].pos_ned_m.x = f64::NAN;
        assert!(f.set_legs(&w, Vector3::zeros()).is_err());
        assert!(f.set_cruise_speed(0.0).is_err());
    }

    #[test]
    fn a_point_mass_reaches_every_waypoint_once_in_order_with_every_combination() {
        let start = Vector3::new(0.0, 0.0, -10.0);
        for switching in WaypointSwitch::ALL {
            for trajectory in TrajectoryKind::ALL {
                let params = GuidanceParams {
                    switching,
                    trajectory,
                    ..GuidanceParams::default()
                };
                let f = fly(params, &square(1.0), start, 60.0);
                let order: Vec<usize> = f.reached.iter().map(|r| r.0).collect();
                assert_eq!(order, vec![0, 1, 2, 3], "{switching} {trajectory}");
                assert!(f.finished_at.is_some());
                for (k, d) in f.min_dist.iter().enumerate() {
                    assert!(
                        *d <= 1.0,
                        "{switching} {trajectory}: waypoint {k} at {d:.2} m"
                    );
                }
                assert!(
                    f.max_speed < 5.0 * 1.1,
                    "{switching} {trajectory}: {}",
                    f.max_speed
                );
                assert!(
                    f.max_path_dev < 1.0,
                    "{switching} {trajectory}: path deviation {:.2} m",
                    f.max_path_dev
                );
                println!(
                    "{switching:9} {trajectory:17}: finished at {:.1} s, max path dev {:.2} m",
                    f.finished_at.unwrap(),
                    f.max_path_dev
                );
            }
        }
    }

    #[test]
    fn constant_velocity_slows_down_for_a_right_angle_and_not_on_a_straight_line() {
        let params = GuidanceParams::default();
        let mut f = PathFollower::new(params).unwrap();
        let wps = [
            wp(40.0, 0.0, 0.0, 1.0),
            wp(40.0, 40.0, 0.0, 1.0),
            wp(80.0, 40.0, 0.0, 1.0),
        ];
        f.set_legs(&wps, Vector3::zeros()).unwrap();
        let c = f.corners()[0];
        assert!((c.turn_rad.to_degrees() - 90.0).abs() < 1e-9);
        // Fly-by keeps a right angle inside 0.75 of 1 m: R = 0.75/(sqrt 2 - 1) m, v = sqrt(3 R).
        let r = CORNER_MARGIN / (2f64.sqrt() - 1.0);
        assert!((c.speed_mps - (3.0 * r).sqrt()).abs() < 1e-9, "{c:?}");
        assert!(c.speed_mps < 5.0);
        assert!((c.anticipation_m - r).abs() < 1e-9);
        // Mid-leg: cruise; just before the corner: the corner speed.
        let mid = f.update(0.0, &nav(Vector3::new(10.0, 0.0, 0.0), Vector3::zeros()));
        assert!((mid.speed_mps - 5.0).abs() < 1e-12);
        assert!((mid.setpoint.vel_ff_ned_mps - Vector3::new(5.0, 0.0, 0.0)).norm() < 1e-12);
        let near = f.update(0.1, &nav(Vector3::new(35.0, 0.0, 0.0), Vector3::zeros()));
        assert!((near.speed_mps - c.speed_mps).abs() < 1e-12);
        // A collinear waypoint costs no speed.
        let mut g = PathFollower::new(params).unwrap();
        g.set_legs(
            &[wp(40.0, 0.0, 0.0, 1.0), wp(80.0, 0.0, 0.0, 1.0)],
            Vector3::zeros(),
        )
        .unwrap();
        assert_eq!(g.corners()[0].speed_mps, 5.0);
        let at = g.update(0.0, &nav(Vector3::new(39.0, 0.0, 0.0), Vector3::zeros()));
        assert_eq!(at.speed_mps, 5.0);
        // Fly-over slows down more for the same corner.
        let mut o = PathFollower::new(GuidanceParams {
            switching: WaypointSwitch::FlyOver,
            ..params
        })
        .unwrap();
        o.set_legs(&wps, Vector3::zeros()).unwrap();
        assert!(o.corners()[0].speed_mps < c.speed_mps);
        assert_eq!(o.corners()[0].anticipation_m, 0.0);
    }

    #[test]
    fn cross_track_error_is_removed_and_reported_left_positive() {
        let params = GuidanceParams::default();
        let mut f = PathFollower::new(params).unwrap();
        f.set_legs(&[wp(100.0, 0.0, -5.0, 1.0)], Vector3::new(0.0, 0.0, -5.0))
            .unwrap();
        // 3 m west (left of northbound travel) and 1 m low.
        let g = f.update(0.0, &nav(Vector3::new(10.0, -3.0, -4.0), Vector3::zeros()));
        assert!((g.cross_track_m - 3.0).abs() < 1e-12);
        assert!((g.vertical_m - 1.0).abs() < 1e-12);
        // The setpoint is on the track, abeam the vehicle, with the cruise velocity along it.
        assert!((g.setpoint.pos_ned_m - Vector3::new(10.0, 0.0, -5.0)).norm() < 1e-12);
        assert!((g.setpoint.vel_ff_ned_mps - Vector3::new(5.0, 0.0, 0.0)).norm() < 1e-12);
        assert!(g.setpoint.yaw_rad.abs() < 1e-12, "nose north");
        // Far away, the correction is capped at the capture distance.
        let far = f.update(0.1, &nav(Vector3::new(10.0, -30.0, -5.0), Vector3::zeros()));
        assert!(
            ((far.setpoint.pos_ned_m - Vector3::new(10.0, -30.0, -5.0)).norm() - 5.0).abs() < 1e-9
        );
        // Closed loop from 8 m off: converges onto the track.
        let mut m = PointMass {
            p: Vector3::new(0.0, 8.0, -5.0),
            v: Vector3::zeros(),
        };
        let mut t = 0.2;
        let mut last = 0.0;
        while t < 15.0 {
            let g = f.update(t, &nav(m.p, m.v));
            m.step(&g.setpoint, 0.01);
            last = g.cross_track_m;
            t += 0.01;
        }
        assert!(last.abs() < 0.05, "{last}");
    }

    #[test]
    fn climbing_legs_respect_the_vertical_speed_limits() {
        let params = GuidanceParams::default();
        let mut f = PathFollower::new(params).unwrap();
        // 10 m north while climbing 10 m: 3 m/s up limits the along-leg speed to 3 sqrt 2.
        f.set_legs(&[wp(10.0, 0.0, -10.0, 0.5)], Vector3::zeros())
            .unwrap();
        let g = f.update(0.0, &nav(Vector3::new(1.0, 0.0, -1.0), Vector3::zeros()));
        assert!((g.setpoint.vel_ff_ned_mps.z + 3.0).abs() < 1e-9, "{g:?}");
        assert!((g.setpoint.vel_ff_ned_mps.x - 3.0).abs() < 1e-9);
        // A pure descent: 1.5 m/s down, yaw held from the vehicle.
        f.set_legs(&[wp(0.0, 0.0, 0.0, 0.5)], Vector3::new(0.0, 0.0, -10.0))
            .unwrap();
        let g = f.update(1.0, &nav(Vector3::new(0.0, 0.0, -9.0), Vector3::zeros()));
        assert!((g.setpoint.vel_ff_ned_mps.z - 1.5).abs() < 1e-9);
        assert_eq!(g.cross_track_m, 0.0);
        // A 3-D path flown by the point mass: every waypoint reached.
        let wps = [
            wp(0.0, 0.0, -10.0, 0.5),
            wp(20.0, 10.0, -15.0, 0.5),
            wp(30.0, -10.0, -5.0, 0.5),
        ];
        for trajectory in TrajectoryKind::ALL {
            let fl = fly(
                GuidanceParams {
                    trajectory,
                    ..params
                },
                &wps,
                Vector3::zeros(),
                60.0,
            );
            assert_eq!(fl.reached.len(), 3, "{trajectory}");
            assert!(fl.min_dist.iter().all(|d| *d <= 0.5), "{:?}", fl.min_dist);
        }
    }

    #[test]
    fn cruise_speed_changes_at_runtime() {
        for trajectory in TrajectoryKind::ALL {
            let params = GuidanceParams {
                trajectory,
                ..GuidanceParams::default()
            };
            let mut f = PathFollower::new(params).unwrap();
            let start = Vector3::zeros();
            f.set_legs(&[wp(200.0, 0.0, 0.0, 1.0)], start).unwrap();
            let mut m = PointMass {
                p: start,
                v: Vector3::zeros(),
            };
            let mut t = 0.0;
            let mut speed_at = |f: &mut PathFollower, m: &mut PointMass, until: f64| {
                while t < until {
                    let g = f.update(t, &nav(m.p, m.v));
                    m.step(&g.setpoint, 0.01);
                    t += 0.01;
                }
                m.v.norm()
            };
            let v1 = speed_at(&mut f, &mut m, 10.0);
            assert!((v1 - 5.0).abs() < 0.1, "{trajectory}: {v1}");
            f.set_cruise_speed(8.0).unwrap();
            let v2 = speed_at(&mut f, &mut m, 16.0);
            assert!((v2 - 8.0).abs() < 0.1, "{trajectory}: {v2}");
            f.set_cruise_speed(2.0).unwrap();
            let v3 = speed_at(&mut f, &mut m, 22.0);
            assert!((v3 - 2.0).abs() < 0.1, "{trajectory}: {v3}");
        }
    }

    #[test]
    fn duplicate_waypoints_are_each_reached_once() {
        let wps = [
            wp(10.0, 0.0, 0.0, 0.5),
            wp(10.0, 0.0, 0.0, 0.5),
            wp(10.0, 10.0, 0.0, 0.5),
        ];
        for trajectory in TrajectoryKind::ALL {
            for switching in WaypointSwitch::ALL {
                let fl = fly(
                    GuidanceParams {
                        trajectory,
                        switching,
                        ..GuidanceParams::default()
                    },
                    &wps,
                    Vector3::zeros(),
                    30.0,
                );
                let order: Vec<usize> = fl.reached.iter().map(|r| r.0).collect();
                assert_eq!(order, vec![0, 1, 2], "{trajectory} {switching}");
            }
        }
    }

    #[test]
    fn path_deviation_is_the_distance_from_the_polyline() {
        // Fly-over without its planned turns (seed 1's replay): the planned path is the
        // polyline itself. With them it still goes through every waypoint.
        let with_turns = GuidanceParams {
            switching: WaypointSwitch::FlyOver,
            ..GuidanceParams::default()
        };
        let mut f = PathFollower::new(with_turns).unwrap();
        f.set_legs(&square(1.0), Vector3::new(0.0, 0.0, -10.0))
            .unwrap();
        assert!(f.planned_path().len() > 5);
        for w in square(1.0) {
            assert!(f.path_deviation_m(&w.pos_ned_m) < 1e-9, "{w:?}");
        }
        let over = GuidanceParams {
            fly_over_turn: false,
            ..with_turns
        };
        let mut f = PathFollower::new(over).unwrap();
        f.set_legs(&square(1.0), Vector3::new(0.0, 0.0, -10.0))
            .unwrap();
        assert_eq!(f.polyline().len(), 5);
        assert_eq!(f.planned_path(), &f.polyline()[..]);
        assert!((f.path_deviation_m(&Vector3::new(10.0, 0.5, -10.0)) - 0.5).abs() < 1e-12);
        assert!((f.path_deviation_m(&Vector3::new(19.0, 1.0, -10.0)) - 1.0).abs() < 1e-12);
        assert_eq!(f.path_deviation_m(&Vector3::new(20.0, 0.0, -10.0)), 0.0);
    }

    /// Fly-by at constant velocity: each corner of the planned path is the arc the follower
    /// turns on, so flying that arc is on the path and the waypoint itself is off it by
    /// `r (1 / cos(turn / 2) - 1)`; the straight legs are as before.
    #[test]
    fn a_fly_by_corner_is_planned_as_its_turn_arc() {
        let mut f = PathFollower::new(GuidanceParams::default()).unwrap();
        f.set_legs(&square(1.0), Vector3::new(0.0, 0.0, -10.0))
            .unwrap();
        let arc = f.corners()[0].arc.expect("a fly-by arc");
        assert!(arc.radius_m > 1.0, "{arc:?}");
        let mid = nalgebra::UnitQuaternion::from_axis_angle(
            &nalgebra::Unit::new_normalize(arc.axis),
            0.5 * arc.sweep_rad,
        ) * arc.start_dir;
        let on_arc = arc.center_ned_m + mid * arc.radius_m;
        assert!(
            f.path_deviation_m(&on_arc) < PLANNED_PATH_TOLERANCE_M,
            "{on_arc}"
        );
        let corner = Vector3::new(20.0, 0.0, -10.0);
        let cut = arc.radius_m * (1.0 / (0.25 * std::f64::consts::PI).cos() - 1.0);
        // The chords run inside the arc, so the corner is at most the tolerance further.
        let d = f.path_deviation_m(&corner);
        assert!(
            d >= cut - 1e-9 && d < cut + PLANNED_PATH_TOLERANCE_M,
            "{d} {cut}"
        );
        assert!((f.path_deviation_m(&Vector3::new(10.0, 0.5, -10.0)) - 0.5).abs() < 1e-12);
        // A new cruise speed re-plans the corners, and the path with them.
        let before = f.planned_path().to_vec();
        f.set_cruise_speed(2.0).unwrap();
        assert_ne!(f.planned_path(), &before[..]);
        let arc2 = f.corners()[0].arc.unwrap();
        assert!(arc2.radius_m < arc.radius_m, "{arc2:?}");
    }

    /// Minimum jerk: the planned path is the plan's reference; every reference point the
    /// follower flies is on it, and a re-plan keeps the part already planned.
    #[test]
    fn a_min_jerk_plan_is_its_own_planned_path() {
        for switching in [WaypointSwitch::FlyBy, WaypointSwitch::FlyOver] {
            let p = GuidanceParams {
                switching,
                trajectory: TrajectoryKind::MinJerk,
                ..GuidanceParams::default()
            };
            let mut f = PathFollower::new(p).unwrap();
            let start = Vector3::new(0.0, 0.0, -10.0);
            f.set_legs(&square(2.0), start).unwrap();
            assert_eq!(f.planned_path()[0], start);
            // Every reference point of `plan` is on the planned path.
            let on_path = |f: &PathFollower, plan: &MinJerkPlan| {
                let mut t = 0.0;
                while t < plan.duration_s() {
                    let (q, _, _) = plan.sample(t);
                    assert!(
                        f.path_deviation_m(&q) < 1.5 * PLANNED_PATH_TOLERANCE_M,
                        "{switching:?} at {t} s: {q}"
                    );
                    t += 0.0137;
                }
            };
            let plan = f.plan().unwrap().clone();
            on_path(&f, &plan);
            // Straight legs collapse: far fewer points than samples.
            let samples = (plan.duration_s() / PLANNED_PATH_DT_S) as usize;
            assert!(
                f.planned_path().len() < samples / 4,
                "{}",
                f.planned_path().len()
            );
            // Fly the first leg part-way, then a new cruise speed: the path up to the re-plan
            // stays, the rest is the new plan's.
            let mut pos = start;
            for k in 0..200 {
                let g = f.update(k as f64 * 0.02, &nav(pos, Vector3::zeros()));
                pos = g.setpoint.pos_ned_m;
            }
            f.set_cruise_speed(2.0).unwrap();
            let mut k = 200;
            while f.plan().unwrap().duration_s() == plan.duration_s() && k < 1500 {
                let g = f.update(k as f64 * 0.02, &nav(pos, Vector3::zeros()));
                pos = g.setpoint.pos_ned_m;
                k += 1;
            }
            assert!(k < 1500, "{switching:?}: never re-planned");
            assert_eq!(f.planned_path()[0], start, "{switching:?}");
            assert!(
                f.path_deviation_m(&Vector3::new(1.0, 0.0, -10.0)) < 1e-4,
                "{:?}",
                &f.planned_path()[..6.min(f.planned_path().len())]
            );
            on_path(&f, f.plan().unwrap());
        }
    }

    #[test]
    fn no_waypoints_holds_and_is_finished() {
        let mut f = PathFollower::new(GuidanceParams::default()).unwrap();
        f.set_legs(&[], Vector3::zeros()).unwrap();
        let p = Vector3::new(1.0, 2.0, -3.0);
        let g = f.update(0.0, &nav(p, Vector3::zeros()));
        assert!(g.finished && g.target.is_none() && g.reached.is_none());
        assert_eq!(g.setpoint.pos_ned_m, p);
    }
}
