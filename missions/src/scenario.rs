//! Bring-up scenarios: short, fixed setpoint sequences flown without a ground station.
//!
//! Positions are NED offsets in metres from the take-off point; `z` negative is up.

use nalgebra::Vector3;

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
    pub fn builtin(name: &str) -> Result<Self, String> {
        let hold = |n, e, up, duration_s| Leg::Hold {
            offset_ned_m: at(n, e, up),
            duration_s,
        };
        let takeoff = Leg::Takeoff { alt_m: ALT_M };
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
                vec![
                    takeoff,
                    hold(0.0, 0.0, ALT_M, 5.0),
                    hold(1.0, 0.0, ALT_M, 6.0),
                    hold(1.0, 1.0, ALT_M, 6.0),
                    hold(0.0, 1.0, ALT_M, 6.0),
                    hold(0.0, 0.0, ALT_M, 6.0),
                    Leg::Land,
                ],
            ),
            "box" => (
                "take off to 2 m, fly the corners of a 3 m square (seed 2's box), land",
                vec![
                    takeoff,
                    hold(0.0, 0.0, ALT_M, 3.0),
                    hold(3.0, 0.0, ALT_M, 5.0),
                    hold(3.0, 3.0, ALT_M, 5.0),
                    hold(0.0, 3.0, ALT_M, 5.0),
                    hold(0.0, 0.0, ALT_M, 5.0),
                    Leg::Land,
                ],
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
    fn unknown_names_list_the_choices() {
        let e = Scenario::builtin("loop").unwrap_err();
        assert!(e.contains("hover") && e.contains("box"), "{e}");
    }
}
