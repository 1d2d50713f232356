//! Waypoint switching (seed 1, section III-C, Fig. 4) as pure functions.
//!
//! Seed 1 names two ways to pass from one track segment to the next:
//!
//! 1. **fly-by** ([`WaypointSwitch::FlyBy`]): the vehicle does not fly over the waypoint; near it,
//!    it switches to the next leg early and turns inside the corner. Here it switches when it is
//!    within the acceptance radius of the waypoint, or within the **turn-anticipation distance**
//!    `d` of it: the distance from the waypoint to where a turn of radius `R` tangent to both legs
//!    begins, `d = R tan(theta / 2)` with the turn angle `theta` between the legs and
//!    `R = v^2 / a_lat` for the speed `v` and the lateral-acceleration limit `a_lat` (a bank limit
//!    for an aircraft, `g tan(phi_max)`; a tilt or comfort limit for a multicopter). `d` is 0 for
//!    a straight continuation, grows with the angle and is bounded by `max_m` (in practice half
//!    the shorter adjacent leg). "Within `d`" is measured along the track (`along >= L - d`,
//!    a switching line across the leg), so a vehicle displaced sideways still switches.
//! 2. **fly-over** ([`WaypointSwitch::FlyOver`]): the vehicle flies to the end of the segment,
//!    over the waypoint, and then switches: when its along-track progress passes 1 (it crossed
//!    the plane through the waypoint square to the leg), or when it is within the acceptance
//!    radius. Seed 1: "the control process will produce a large overshoot when the angle is
//!    large".
//!
//! The geometry of both turns, used to pick a corner speed that keeps the turn within the
//! acceptance radius (seed 2's slow-down at sharp turns):
//!
//! * a fly-by arc with tangent distance `d` passes inside the waypoint at `d tan(theta / 4)`
//!   ([`fly_by_cut_m`]);
//! * a fly-over turn of radius `R` that starts at the waypoint swings `R (1 - cos theta)` beyond
//!   the next leg's line ([`fly_over_overshoot_m`]).
//!
//! Angles in radians, distances in metres, speeds in m/s, accelerations in m/s^2.

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use super::track::TrackDeviation;

/// When to pass to the next leg (seed 1 section III-C).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum WaypointSwitch {
    /// Switch before the waypoint: acceptance radius or turn anticipation (seed 1 method 1).
    #[default]
    FlyBy,
    /// Pass the waypoint, then switch (seed 1 method 2).
    FlyOver,
}

impl WaypointSwitch {
    pub const ALL: [Self; 2] = [Self::FlyBy, Self::FlyOver];

    pub fn name(self) -> &'static str {
        match self {
            Self::FlyBy => "fly-by",
            Self::FlyOver => "fly-over",
        }
    }
}

impl std::fmt::Display for WaypointSwitch {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for WaypointSwitch {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "fly-by" | "flyby" | "fly_by" | "by" => Ok(Self::FlyBy),
            "fly-over" | "flyover" | "fly_over" | "over" => Ok(Self::FlyOver),
            _ => Err(format!(
                "switching must be `fly-by` or `fly-over`, got {s:?}"
            )),
        }
    }
}

/// Angle between the directions of two consecutive legs: 0 straight on, pi a reversal.
/// Zero when either direction is missing.
pub fn turn_angle_rad(u_in: Option<Vector3<f64>>, u_out: Option<Vector3<f64>>) -> f64 {
    match (u_in, u_out) {
        (Some(a), Some(b)) => a.dot(&b).clamp(-1.0, 1.0).acos(),
        _ => 0.0,
    }
}

/// Radius of a turn at `speed_mps` with lateral acceleration `max_lateral_acc_mps2`: `v^2 / a`.
pub fn turn_radius_m(speed_mps: f64, max_lateral_acc_mps2: f64) -> f64 {
    speed_mps * speed_mps / max_lateral_acc_mps2
}

/// Fly-by turn anticipation `R tan(theta / 2)` for a turn of radius `radius_m` through
/// `turn_rad`, bounded by `max_m` (and 0 for a non-positive angle).
pub fn anticipation_for_radius_m(radius_m: f64, turn_rad: f64, max_m: f64) -> f64 {
    if turn_rad <= 0.0 {
        return 0.0;
    }
    let half = (0.5 * turn_rad).min(0.5 * std::f64::consts::PI - 1e-9);
    (radius_m * half.tan()).min(max_m).max(0.0)
}

/// Fly-by turn anticipation at `speed_mps` (see the module doc): `R tan(theta / 2)`,
/// `R = v^2 / a_lat`, bounded by `max_m`.
pub fn turn_anticipation_m(
    speed_mps: f64,
    turn_rad: f64,
    max_lateral_acc_mps2: f64,
    max_m: f64,
) -> f64 {
    anticipation_for_radius_m(
        turn_radius_m(speed_mps, max_lateral_acc_mps2),
        turn_rad,
        max_m,
    )
}

/// How far inside the waypoint a fly-by arc with tangent distance `anticipation_m` passes:
/// `d tan(theta / 4)`.
pub fn fly_by_cut_m(anticipation_m: f64, turn_rad: f64) -> f64 {
    anticipation_m * (0.25 * turn_rad).tan()
}

/// How far beyond the next leg's line a turn of radius `radius_m` that starts at the waypoint
/// swings: `R (1 - cos theta)`.
pub fn fly_over_overshoot_m(radius_m: f64, turn_rad: f64) -> f64 {
    radius_m * (1.0 - turn_rad.cos())
}

/// The largest turn radius whose corner stays within `allowed_m` of the waypoint: the inverse of
/// [`fly_by_cut_m`] (through the anticipation, `R = d / tan(theta/2)`) or of
/// [`fly_over_overshoot_m`]. Infinite for a straight continuation.
pub fn max_corner_radius_m(strategy: WaypointSwitch, turn_rad: f64, allowed_m: f64) -> f64 {
    if turn_rad <= 1e-9 {
        return f64::INFINITY;
    }
    match strategy {
        // cut = R tan(theta/2) tan(theta/4) = R (1/cos(theta/2) - 1).
        WaypointSwitch::FlyBy => {
            let k = 1.0 / (0.5 * turn_rad).cos() - 1.0;
            if k <= 0.0 {
                f64::INFINITY
            } else {
                allowed_m / k
            }
        }
        WaypointSwitch::FlyOver => allowed_m / (1.0 - turn_rad.cos()),
    }
}

/// The fastest speed at which a corner of `turn_rad` stays within `allowed_m` of the waypoint
/// with lateral acceleration `max_lateral_acc_mps2`: `sqrt(a R_max)`. Infinite when straight.
pub fn corner_speed_mps(
    strategy: WaypointSwitch,
    turn_rad: f64,
    allowed_m: f64,
    max_lateral_acc_mps2: f64,
) -> f64 {
    (max_lateral_acc_mps2 * max_corner_radius_m(strategy, turn_rad, allowed_m)).sqrt()
}

/// Whether to pass to the next leg now. `dev` is the vehicle relative to the current leg,
/// `leg_length_m` that leg's 3-D length, `acceptance_radius_m` the waypoint's, and
/// `anticipation_m` the fly-by turn anticipation at this waypoint (ignored for fly-over; 0 for
/// the last waypoint or a straight continuation).
pub fn should_switch(
    strategy: WaypointSwitch,
    dev: &TrackDeviation,
    leg_length_m: f64,
    acceptance_radius_m: f64,
    anticipation_m: f64,
) -> bool {
    let within_radius = dev.distance_to_end_m <= acceptance_radius_m;
    let passed = dev.progress >= 1.0;
    match strategy {
        WaypointSwitch::FlyBy => {
            within_radius
                || passed
                || dev.distance_to_end_m <= anticipation_m
                || dev.along_track_m >= leg_length_m - anticipation_m
        }
        WaypointSwitch::FlyOver => within_radius || passed,
    }
}

#[cfg(test)]
mod tests {
    use super::super::track::Track;
    use super::*;
    use std::f64::consts::{FRAC_PI_2, PI};

    #[test]
    fn anticipation_is_zero_straight_on_grows_with_the_angle_and_is_bounded() {
        let (v, a, max) = (5.0, 3.0, 10.0);
        assert!(turn_anticipation_m(v, 0.0, a, max).abs() < 1e-12);
        assert!(turn_anticipation_m(v, 1f64.to_radians(), a, max) < 0.1);
        let mut last = 0.0;
        for deg in (5..=180).step_by(5) {
            let d = turn_anticipation_m(v, f64::from(deg).to_radians(), a, max);
            assert!(d >= last, "{deg} deg: {d} < {last}");
            assert!(d <= max, "{deg} deg: {d} above the bound");
            last = d;
        }
        assert_eq!(
            turn_anticipation_m(v, PI, a, max),
            max,
            "a reversal hits the bound"
        );
        // A right angle: R = 25/3 m, d = R tan 45 deg = R.
        let r = turn_radius_m(v, a);
        assert!((turn_anticipation_m(v, FRAC_PI_2, a, 100.0) - r).abs() < 1e-12);
        // Faster means earlier.
        assert!(turn_anticipation_m(8.0, FRAC_PI_2, a, 100.0) > r);
    }

    #[test]
    fn corner_geometry_inverts() {
        for deg in [10.0f64, 45.0, 90.0, 127.0, 170.0] {
            let th = deg.to_radians();
            for s in WaypointSwitch::ALL {
                let r = max_corner_radius_m(s, th, 2.0);
                let excursion = match s {
                    WaypointSwitch::FlyBy => {
                        fly_by_cut_m(anticipation_for_radius_m(r, th, f64::INFINITY), th)
                    }
                    WaypointSwitch::FlyOver => fly_over_overshoot_m(r, th),
                };
                assert!((excursion - 2.0).abs() < 1e-9, "{s} {deg}: {excursion}");
            }
        }
        assert!(corner_speed_mps(WaypointSwitch::FlyBy, 0.0, 2.0, 3.0).is_infinite());
        // Sharper turns are flown slower, and fly-over slower than fly-by.
        let by = |d: f64| corner_speed_mps(WaypointSwitch::FlyBy, d.to_radians(), 2.0, 3.0);
        let over = |d: f64| corner_speed_mps(WaypointSwitch::FlyOver, d.to_radians(), 2.0, 3.0);
        assert!(by(30.0) > by(90.0) && by(90.0) > by(150.0));
        assert!(over(90.0) < by(90.0));
        // Right angle, 2 m: fly-over R = 2 m -> sqrt(6) m/s.
        assert!((over(90.0) - 6f64.sqrt()).abs() < 1e-9);
    }

    /// Flies straight north along the first leg of a right-angle corner (then east) and
    /// returns where each strategy switches.
    fn switch_point(strategy: WaypointSwitch, radius_m: f64, anticipation_m: f64) -> f64 {
        let leg = Track::new(Vector3::zeros(), Vector3::new(20.0, 0.0, 0.0));
        let mut n = 0.0;
        while n < 30.0 {
            // 0.3 m right of the track, as a real vehicle would be.
            let dev = leg.deviation(&Vector3::new(n, 0.3, 0.0));
            if should_switch(strategy, &dev, leg.length_m(), radius_m, anticipation_m) {
                return n;
            }
            n += 0.01;
        }
        f64::NAN
    }

    #[test]
    fn on_a_right_angle_fly_by_switches_early_and_fly_over_at_the_waypoint() {
        let d = turn_anticipation_m(5.0, FRAC_PI_2, 3.0, 10.0);
        let by = switch_point(WaypointSwitch::FlyBy, 1.0, d);
        assert!((by - (20.0 - d)).abs() < 0.02, "fly-by at {by}, d = {d}");
        let over = switch_point(WaypointSwitch::FlyOver, 1.0, d);
        // Within the 1 m radius (sqrt(1 - 0.3^2) before the waypoint), never at the anticipation.
        assert!(over > 19.0 && over <= 20.0, "fly-over at {over}");
        // Without a radius fly-over waits until the vehicle has passed the waypoint's plane.
        let over0 = switch_point(WaypointSwitch::FlyOver, 0.0, d);
        assert!((over0 - 20.0).abs() < 0.02, "{over0}");
        // Fly-by without anticipation degenerates to the acceptance radius.
        let by0 = switch_point(WaypointSwitch::FlyBy, 1.0, 0.0);
        assert!((by0 - over).abs() < 1e-9);
    }

    #[test]
    fn a_zero_length_leg_switches_at_once_with_either_strategy() {
        let w = Vector3::new(1.0, 1.0, 0.0);
        let leg = Track::new(w, w);
        let dev = leg.deviation(&Vector3::new(50.0, 0.0, 0.0));
        for s in WaypointSwitch::ALL {
            assert!(should_switch(s, &dev, 0.0, 0.5, 0.0), "{s}");
        }
    }

    #[test]
    fn names_round_trip() {
        for s in WaypointSwitch::ALL {
            assert_eq!(s.name().parse::<WaypointSwitch>().unwrap(), s);
        }
        assert!("sideways".parse::<WaypointSwitch>().is_err());
    }
}
