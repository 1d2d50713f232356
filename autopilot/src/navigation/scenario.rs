//! Flies a [`missions::scenario::Scenario`]: take-off on a minimum-jerk climb, held setpoints
//! (steps), and a landing at constant descent speed until the commander detects touch-down.

use missions::scenario::{Leg, Scenario};
use nalgebra::Vector3;

use super::trajectory::MinJerkSegment;
use crate::params::ScenarioParams;
use crate::types::{NavState, PositionSetpoint};

/// Seconds on the ground with the motors spinning before the climb starts.
const SPOOL_UP_S: f64 = 1.0;

/// What the scenario is doing.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Phase {
    Takeoff,
    /// Holding the n-th leg's setpoint.
    Hold(usize),
    Land,
    Done,
}

/// The runner's output for one step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Guidance {
    pub setpoint: PositionSetpoint,
    pub phase: Phase,
    /// This sample counts in the tracking score.
    pub scored: bool,
    /// A step started at this step: from, to.
    pub new_step: Option<(Vector3<f64>, Vector3<f64>)>,
}

#[derive(Debug, Clone)]
pub struct ScenarioRunner {
    scenario: Scenario,
    params: ScenarioParams,
    leg: usize,
    leg_start_s: f64,
    origin: Vector3<f64>,
    yaw_rad: f64,
    target: Vector3<f64>,
    climb: Option<MinJerkSegment>,
}

impl ScenarioRunner {
    /// Starts at time `t_s` from the vehicle's current position and heading.
    pub fn start(scenario: Scenario, params: ScenarioParams, t_s: f64, nav: &NavState) -> Self {
        let (_, _, yaw) = nav.attitude.euler_angles();
        Self {
            scenario,
            params,
            leg: 0,
            leg_start_s: t_s,
            origin: nav.pos_ned_m,
            yaw_rad: yaw,
            target: nav.pos_ned_m,
            climb: None,
        }
    }

    pub fn scenario(&self) -> &Scenario {
        &self.scenario
    }

    /// The setpoint for time `t_s`. `landed` is the commander's land detector.
    pub fn update(&mut self, t_s: f64, landed: bool) -> Guidance {
        let mut new_step = None;
        loop {
            let elapsed = t_s - self.leg_start_s;
            let Some(leg) = self.scenario.legs.get(self.leg).cloned() else {
                return self.guidance(
                    PositionSetpoint::hold(self.target, self.yaw_rad),
                    Phase::Done,
                    false,
                    None,
                );
            };
            match leg {
                Leg::Takeoff { alt_m } => {
                    let seg = *self.climb.get_or_insert_with(|| {
                        MinJerkSegment::with_peak_speed(
                            self.origin,
                            self.origin - Vector3::new(0.0, 0.0, alt_m),
                            self.params.takeoff_speed_mps,
                        )
                    });
                    let t = elapsed - SPOOL_UP_S;
                    if t > seg.duration_s {
                        self.target = seg.to;
                        self.next_leg(t_s);
                        continue;
                    }
                    let (p, v, a) = seg.sample(t.max(0.0));
                    let sp = PositionSetpoint {
                        pos_ned_m: p,
                        vel_ff_ned_mps: v,
                        acc_ff_ned_mps2: a,
                        yaw_rad: self.yaw_rad,
                        climb_override_mps: None,
                    };
                    return self.guidance(sp, Phase::Takeoff, true, None);
                }
                Leg::Hold {
                    offset_ned_m,
                    duration_s,
                } => {
                    let goal = self.origin + offset_ned_m;
                    if (goal - self.target).norm() > 1e-9 {
                        new_step = Some((self.target, goal));
                        self.target = goal;
                    }
                    if elapsed >= duration_s {
                        self.next_leg(t_s);
                        continue;
                    }
                    // The first seconds after a step are the transient, not tracking.
                    let in_transient =
                        self.step_started_at_leg() && elapsed < self.params.settle_exclusion_s;
                    return self.guidance(
                        PositionSetpoint::hold(goal, self.yaw_rad),
                        Phase::Hold(self.leg),
                        !in_transient,
                        new_step,
                    );
                }
                Leg::Land => {
                    if landed {
                        self.next_leg(t_s);
                        continue;
                    }
                    let mut sp = PositionSetpoint::hold(self.target, self.yaw_rad);
                    sp.climb_override_mps = Some(self.params.land_speed_mps);
                    return self.guidance(sp, Phase::Land, false, None);
                }
            }
        }
    }

    /// Whether the current hold leg's setpoint differs from the leg before it.
    fn step_started_at_leg(&self) -> bool {
        let prev = self
            .leg
            .checked_sub(1)
            .and_then(|i| self.scenario.legs.get(i));
        let goal_of = |l: &Leg| match l {
            Leg::Hold { offset_ned_m, .. } => Some(self.origin + offset_ned_m),
            Leg::Takeoff { alt_m } => Some(self.origin - Vector3::new(0.0, 0.0, *alt_m)),
            Leg::Land => None,
        };
        match (
            prev.and_then(goal_of),
            self.scenario.legs.get(self.leg).and_then(goal_of),
        ) {
            (Some(a), Some(b)) => (a - b).norm() > 1e-9,
            _ => false,
        }
    }

    fn next_leg(&mut self, t_s: f64) {
        self.leg += 1;
        self.leg_start_s = t_s;
    }

    fn guidance(
        &self,
        setpoint: PositionSetpoint,
        phase: Phase,
        scored: bool,
        new_step: Option<(Vector3<f64>, Vector3<f64>)>,
    ) -> Guidance {
        Guidance {
            setpoint,
            phase,
            scored,
            new_step,
        }
    }

    pub fn finished(&self) -> bool {
        self.leg >= self.scenario.legs.len()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::UnitQuaternion;

    fn nav() -> NavState {
        NavState {
            time_us: 0,
            pos_ned_m: Vector3::zeros(),
            vel_ned_mps: Vector3::zeros(),
            attitude: UnitQuaternion::identity(),
            rates_frd_radps: Vector3::zeros(),
        }
    }

    #[test]
    fn hover_climbs_holds_and_lands_in_order() {
        let s = Scenario::builtin("hover").unwrap();
        let mut r = ScenarioRunner::start(s, ScenarioParams::default(), 0.0, &nav());
        let mut phases = vec![];
        let mut t = 0.0;
        while t < 30.0 {
            let g = r.update(t, t > 25.0);
            if phases.last() != Some(&g.phase) {
                phases.push(g.phase);
            }
            t += 0.004;
        }
        assert_eq!(
            phases,
            vec![Phase::Takeoff, Phase::Hold(1), Phase::Land, Phase::Done]
        );
    }

    #[test]
    fn steps_are_reported_once_and_their_transient_is_not_scored() {
        let s = Scenario::builtin("step-z").unwrap();
        let mut r = ScenarioRunner::start(s, ScenarioParams::default(), 0.0, &nav());
        let mut steps = vec![];
        let mut unscored_in_holds = 0;
        let mut t = 0.0;
        while t < 30.0 {
            let g = r.update(t, false);
            if let Some(st) = g.new_step {
                steps.push(st);
            }
            if matches!(g.phase, Phase::Hold(_)) && !g.scored {
                unscored_in_holds += 1;
            }
            t += 0.004;
        }
        assert_eq!(steps.len(), 2, "{steps:?}");
        assert!((steps[0].1.z - (-3.0)).abs() < 1e-12);
        // 3 s excluded after each of the two steps, at 250 Hz.
        assert!(
            (unscored_in_holds as f64 - 2.0 * 3.0 * 250.0).abs() <= 2.0,
            "{unscored_in_holds}"
        );
    }
}
