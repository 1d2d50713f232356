//! Bring-up scenarios: short, fixed flights without a ground station (seed 2's tuning
//! flights), each an ordinary mission ([`Scenario::mission`]) that the autopilot flies like any
//! uploaded one, with a few parameters of its own ([`Scenario::PARAMETERS`]).
//!
//! Legs are NED offsets in metres from the take-off point; `z` negative is up.

use link::geo::{Geodetic, LocalFrame};
use nalgebra::Vector3;

use crate::item::{AltFrame, MissionItem, MissionPosition};

/// One leg of a scenario.
#[derive(Debug, Clone, PartialEq)]
pub enum Leg {
    /// Climb vertically to `alt_m` above the take-off point on a smooth trajectory.
    Takeoff { alt_m: f64 },
    /// Hold a position (a step if it differs from the previous leg's) for `duration_s`.
    Hold {
        offset_ned_m: Vector3<f64>,
        duration_s: f64,
    },
    /// Descend at the landing speed until landed.
    Land,
}

/// A named sequence of legs.
#[derive(Debug, Clone, PartialEq)]
pub struct Scenario {
    pub name: &'static str,
    pub description: &'static str,
    pub legs: Vec<Leg>,
}

/// Names accepted by [`Scenario::builtin`].
pub const SCENARIOS: [&str; 4] = ["hover", "step-z", "step-xy", "box"];

const ALT_M: f64 = 2.0;

fn at(n: f64, e: f64, up: f64) -> Vector3<f64> {
    Vector3::new(n, e, -up)
}

impl Scenario {
    /// The parameters a scenario flies with, whatever the stored ones say: held legs are steps
    /// (the setpoint jumps: step responses are what these flights measure), the heading stays,
    /// the take-off climbs at 1 m/s.
    pub const PARAMETERS: &'static [(&'static str, f32)] = &[
        ("NAV_TRAJ_TYPE", 2.0),
        ("MIS_YAW_MODE", 0.0),
        ("MPC_TKO_SPEED", 1.0),
    ];

    /// The scenario as mission items for a take-off at `origin`: a NAV_TAKEOFF, one
    /// NAV_WAYPOINT per held leg (its hold time the leg's duration; altitudes above home) and a
    /// NAV_LAND where the vehicle is.
    pub fn mission(&self, origin: &Geodetic) -> Vec<MissionItem> {
        let local = LocalFrame::new(*origin);
        self.legs
            .iter()
            .map(|leg| match leg {
                Leg::Takeoff { alt_m } => MissionItem::takeoff(*alt_m, AltFrame::RelativeHome),
                Leg::Hold {
                    offset_ned_m,
                    duration_s,
                } => {
                    let g = local.to_geodetic(&Vector3::new(offset_ned_m.x, offset_ned_m.y, 0.0));
                    let position =
                        MissionPosition::relative_home(g.lat_deg, g.lon_deg, -offset_ned_m.z);
                    MissionItem::waypoint(position, *duration_s, None)
                }
                Leg::Land => MissionItem::land_here(),
            })
            .collect()
    }

    pub fn builtin(name: &str) -> Result<Self, String> {
        let hold = |n, e, up, duration_s| Leg::Hold {
            offset_ned_m: at(n, e, up),
            duration_s,
        };
        let takeoff = Leg::Takeoff { alt_m: ALT_M };
        // Take-off, a hold of `first_s` over home, then the corners of a square of `side_m`
        // (north, north-east, east) and home again, `corner_s` at each; land.
        let square = |side_m: f64, first_s: f64, corner_s: f64| {
            let mut legs = vec![takeoff.clone(), hold(0.0, 0.0, ALT_M, first_s)];
            for (n, e) in [(1.0, 0.0), (1.0, 1.0), (0.0, 1.0), (0.0, 0.0)] {
                legs.push(hold(n * side_m, e * side_m, ALT_M, corner_s));
            }
            legs.push(Leg::Land);
            legs
        };
        let (description, legs) = match name {
            "hover" => ("take off to 2 m, hold 10 s, land", vec![takeoff, hold(0.0, 0.0, ALT_M, 10.0), Leg::Land]),
            "step-z" => (
                "take off to 2 m, step up 1 m and back down (seed 2's altitude tuning flight), land",
                vec![
                    takeoff,
                    hold(0.0, 0.0, ALT_M, 5.0),
                    hold(0.0, 0.0, ALT_M + 1.0, 6.0),
                    hold(0.0, 0.0, ALT_M, 6.0),
                    Leg::Land,
                ],
            ),
            "step-xy" => (
                "take off to 2 m, 1 m steps north, east and back (seed 2's lateral tuning flight), land",
                square(1.0, 5.0, 6.0),
            ),
            "box" => (
                "take off to 2 m, fly the corners of a 3 m square (seed 2's box), land",
                square(3.0, 3.0, 5.0),
            ),
            _ => {
                return Err(format!(
                    "unknown scenario {name:?}; choose one of {}",
                    SCENARIOS.join(", ")
                ))
            }
        };
        Ok(Self {
            name: SCENARIOS
                .iter()
                .find(|n| **n == name)
                .copied()
                .unwrap_or("?"),
            description,
            legs,
        })
    }

    /// Simulated seconds the scenario takes without the landing (a bound for timeouts).
    pub fn nominal_duration_s(&self, climb_speed_mps: f64) -> f64 {
        self.legs
            .iter()
            .map(|l| match l {
                Leg::Takeoff { alt_m } => 1.0 + 1.875 * alt_m / climb_speed_mps,
                Leg::Hold { duration_s, .. } => *duration_s,
                Leg::Land => 0.0,
            })
            .sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_builtin_starts_with_takeoff_and_ends_with_land() {
        for name in SCENARIOS {
            let s = Scenario::builtin(name).unwrap();
            assert_eq!(s.name, name);
            assert!(matches!(s.legs.first(), Some(Leg::Takeoff { .. })));
            assert_eq!(s.legs.last(), Some(&Leg::Land));
        }
    }

    #[test]
    fn steps_are_one_metre() {
        let s = Scenario::builtin("step-xy").unwrap();
        let holds: Vec<Vector3<f64>> = s
            .legs
            .iter()
            .filter_map(|l| match l {
                Leg::Hold { offset_ned_m, .. } => Some(*offset_ned_m),
                _ => None,
            })
            .collect();
        for w in holds.windows(2) {
            assert!(((w[1] - w[0]).norm() - 1.0).abs() < 1e-12);
        }
    }

    #[test]
    fn a_scenario_is_a_mission_from_takeoff_to_landing_with_its_legs_in_place() {
        let origin = Geodetic {
            lat_deg: 47.397742,
            lon_deg: 8.545594,
            alt_amsl_m: 488.0,
        };
        let s = Scenario::builtin("box").unwrap();
        let items = s.mission(&origin);
        assert_eq!(items.len(), s.legs.len());
        assert!(matches!(items[0], MissionItem::NavTakeoff { alt_m, .. } if alt_m == 2.0));
        assert!(matches!(
            items.last(),
            Some(MissionItem::NavLand { lat_lon: None, .. })
        ));
        let local = LocalFrame::new(origin);
        for (leg, item) in s.legs.iter().zip(&items) {
            if let (
                Leg::Hold {
                    offset_ned_m,
                    duration_s,
                },
                MissionItem::NavWaypoint {
                    position, hold_s, ..
                },
            ) = (leg, item)
            {
                let p = local.to_ned(&Geodetic {
                    lat_deg: position.lat_deg,
                    lon_deg: position.lon_deg,
                    alt_amsl_m: origin.alt_amsl_m,
                });
                assert!((p.x - offset_ned_m.x).abs() < 1e-6 && (p.y - offset_ned_m.y).abs() < 1e-6);
                assert!(
                    (position.alt_m + offset_ned_m.z).abs() < 1e-12,
                    "altitude above home"
                );
                assert_eq!(hold_s, duration_s);
            }
        }
    }

    #[test]
    fn unknown_names_list_the_choices() {
        let e = Scenario::builtin("loop").unwrap_err();
        assert!(e.contains("hover") && e.contains("box"), "{e}");
    }
}
