//! The mission as a sequence: which navigation step comes next, with DO items applied on the
//! way and DO_JUMP counted. Pure bookkeeping; flying the steps is the [`executor`]'s job.
//!
//! Semantics follow PX4: DO items take effect when the sequence passes them; DO_JUMP with
//! repeat `n` jumps `n` times, then continues (`-1` jumps forever); payload (camera, gimbal)
//! items are passed and reported as not executed.

pub mod executor;

pub use executor::{CrossTrack, MissionExecutor};
use missions::item::{ChangeTo, LatLon, MissionItem, MissionPosition, SpeedType};

/// A navigation step of the mission, by its index `seq`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum NavStep {
    Takeoff {
        seq: u16,
        /// Altitude above home, m (AMSL items are converted by the caller with the home).
        alt: Altitude,
        yaw_deg: Option<f64>,
    },
    Waypoint {
        seq: u16,
        position: MissionPosition,
        hold_s: f64,
        acceptance_radius_m: Option<f64>,
        yaw_deg: Option<f64>,
        loiter: Loiter,
    },
    Delay {
        seq: u16,
        seconds: f64,
    },
    Land {
        seq: u16,
        lat_lon: Option<LatLon>,
        yaw_deg: Option<f64>,
    },
    Return {
        seq: u16,
    },
}

impl NavStep {
    /// A loiter item's step: a waypoint at `position` with no hold and the default acceptance
    /// radius, left as `loiter` says.
    fn loiter(seq: u16, position: MissionPosition, yaw_deg: Option<f64>, loiter: Loiter) -> Self {
        Self::Waypoint {
            seq,
            position,
            hold_s: 0.0,
            acceptance_radius_m: None,
            yaw_deg,
            loiter,
        }
    }

    pub fn seq(&self) -> u16 {
        match *self {
            Self::Takeoff { seq, .. }
            | Self::Waypoint { seq, .. }
            | Self::Delay { seq, .. }
            | Self::Land { seq, .. }
            | Self::Return { seq } => seq,
        }
    }
}

/// An altitude with its reference.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Altitude {
    RelativeHome(f64),
    Amsl(f64),
}

/// What a waypoint-like item does after arriving.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Loiter {
    /// Continue after the hold time.
    No,
    /// NAV_LOITER_TIME.
    Time(f64),
    /// NAV_LOITER_UNLIM: stay until the mission is moved on.
    Unlimited,
}

/// One waypoint of a [`MissionSequence::waypoint_run`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RunWaypoint {
    pub seq: u16,
    pub position: MissionPosition,
    pub acceptance_radius_m: Option<f64>,
    pub hold_s: f64,
    /// Speed of the leg ending here set by a DO_CHANGE_SPEED before it in the run.
    pub speed_mps: Option<f64>,
}

/// A DO item's effect, for the commander to apply.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum DoEffect {
    /// New cruise speed, m/s; `None` = back to the vehicle default.
    CruiseSpeed(Option<f64>),
    /// DO_SET_HOME: `None` = the current position.
    SetHome(Option<MissionPosition>),
    /// A payload item this vehicle cannot execute (command id, seq).
    NotExecuted(u16, u16),
}

/// The mission sequence.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct MissionSequence {
    items: Vec<MissionItem>,
    current: usize,
    jumps_done: Vec<u32>,
}

/// Safety net against DO_JUMP loops that contain no navigation item.
const MAX_DO_ITEMS_PER_STEP: usize = 10_000;

impl MissionSequence {
    pub fn new(items: Vec<MissionItem>) -> Self {
        let n = items.len();
        Self {
            items,
            current: 0,
            jumps_done: vec![0; n],
        }
    }

    pub fn items(&self) -> &[MissionItem] {
        &self.items
    }

    pub fn len(&self) -> usize {
        self.items.len()
    }

    pub fn is_empty(&self) -> bool {
        self.items.is_empty()
    }

    /// Index of the current item (== len when finished).
    pub fn current(&self) -> usize {
        self.current
    }

    pub fn finished(&self) -> bool {
        self.current >= self.items.len()
    }

    /// MISSION_SET_CURRENT: the next step starts at `seq`; jump counters restart.
    pub fn set_current(&mut self, seq: usize) -> Result<(), String> {
        if seq >= self.items.len() {
            return Err(format!(
                "item {seq} does not exist (the mission has {} items)",
                self.items.len()
            ));
        }
        self.current = seq;
        self.jumps_done.iter_mut().for_each(|c| *c = 0);
        Ok(())
    }

    /// Whether the first navigation item is a take-off.
    pub fn starts_with_takeoff(&self) -> bool {
        self.items
            .iter()
            .find(|i| i.is_navigation() || matches!(i, MissionItem::NavTakeoff { .. }))
            .is_some_and(|i| matches!(i, MissionItem::NavTakeoff { .. }))
    }

    /// Passes DO items from the current one, collecting their effects, and returns the
    /// navigation step it stops at (`None` at the end of the mission). The current item stays
    /// at that step until [`Self::complete`].
    pub fn next_step(&mut self, effects: &mut Vec<DoEffect>) -> Option<NavStep> {
        for _ in 0..MAX_DO_ITEMS_PER_STEP {
            let item = self.items.get(self.current)?.clone();
            let seq = self.current as u16;
            match item {
                MissionItem::NavTakeoff {
                    alt_m,
                    alt_frame,
                    yaw_deg,
                    ..
                } => {
                    return Some(NavStep::Takeoff {
                        seq,
                        alt: altitude(alt_m, alt_frame),
                        yaw_deg,
                    })
                }
                MissionItem::NavWaypoint {
                    position,
                    hold_s,
                    acceptance_radius_m,
                    yaw_deg,
                    ..
                } => {
                    return Some(NavStep::Waypoint {
                        seq,
                        position,
                        hold_s,
                        acceptance_radius_m,
                        yaw_deg,
                        loiter: Loiter::No,
                    })
                }
                MissionItem::NavLoiterTime {
                    position, time_s, ..
                } => return Some(NavStep::loiter(seq, position, None, Loiter::Time(time_s))),
                MissionItem::NavLoiterUnlim {
                    position, yaw_deg, ..
                } => return Some(NavStep::loiter(seq, position, yaw_deg, Loiter::Unlimited)),
                MissionItem::NavDelay { seconds } => return Some(NavStep::Delay { seq, seconds }),
                MissionItem::NavLand {
                    lat_lon, yaw_deg, ..
                } => {
                    return Some(NavStep::Land {
                        seq,
                        lat_lon,
                        yaw_deg,
                    })
                }
                MissionItem::NavReturnToLaunch => return Some(NavStep::Return { seq }),
                MissionItem::DoJump { target_seq, repeat } => {
                    let done = &mut self.jumps_done[self.current];
                    let target = usize::from(target_seq);
                    if target < self.items.len()
                        && (repeat < 0 || i64::from(*done) < i64::from(repeat))
                    {
                        *done += 1;
                        self.current = target;
                    } else {
                        self.current += 1;
                    }
                }
                MissionItem::DoChangeSpeed {
                    speed_type,
                    speed_mps,
                    ..
                } => {
                    if matches!(speed_type, SpeedType::Groundspeed | SpeedType::Airspeed) {
                        match speed_mps {
                            ChangeTo::Value(v) if v > 0.0 => {
                                effects.push(DoEffect::CruiseSpeed(Some(v)))
                            }
                            ChangeTo::VehicleDefault => effects.push(DoEffect::CruiseSpeed(None)),
                            _ => {}
                        }
                    }
                    self.current += 1;
                }
                MissionItem::DoSetHome { position } => {
                    effects.push(DoEffect::SetHome(position));
                    self.current += 1;
                }
                MissionItem::Accepted { command, .. } => {
                    effects.push(DoEffect::NotExecuted(command.id(), seq));
                    self.current += 1;
                }
            }
        }
        None
    }

    /// The run of waypoints from the current item (which must be a NAV_WAYPOINT): consecutive
    /// NAV_WAYPOINTs with only DO_CHANGE_SPEED items between them, ending at the first
    /// waypoint with a hold time or before any other item. These are flown as one path (so
    /// that fly-by switching can anticipate the turns).
    pub fn waypoint_run(&self, max: usize) -> Vec<RunWaypoint> {
        let mut out = Vec::new();
        let mut speed = None;
        for (i, item) in self.items.iter().enumerate().skip(self.current) {
            match item {
                MissionItem::NavWaypoint {
                    position,
                    hold_s,
                    acceptance_radius_m,
                    ..
                } => {
                    out.push(RunWaypoint {
                        seq: i as u16,
                        position: *position,
                        acceptance_radius_m: *acceptance_radius_m,
                        hold_s: *hold_s,
                        speed_mps: speed,
                    });
                    if *hold_s > 0.0 || out.len() >= max {
                        break;
                    }
                }
                MissionItem::DoChangeSpeed {
                    speed_type: SpeedType::Groundspeed | SpeedType::Airspeed,
                    speed_mps,
                    ..
                } if !out.is_empty() => match speed_mps {
                    ChangeTo::Value(v) if *v > 0.0 => speed = Some(*v),
                    ChangeTo::VehicleDefault => speed = None,
                    _ => {}
                },
                _ => break,
            }
        }
        out
    }

    /// Moves the current item past `seq` (a waypoint of a run reached) without touching the
    /// DO_JUMP counters.
    pub fn advance_past(&mut self, seq: u16) {
        self.current = (usize::from(seq) + 1).min(self.items.len());
    }

    /// The step at the current item is done: move past it; returns its seq.
    pub fn complete(&mut self) -> u16 {
        let seq = self.current as u16;
        self.current = (self.current + 1).min(self.items.len());
        seq
    }
}

fn altitude(alt_m: f64, frame: missions::item::AltFrame) -> Altitude {
    match frame {
        missions::item::AltFrame::Amsl => Altitude::Amsl(alt_m),
        // No terrain model: the world is flat at home altitude.
        _ => Altitude::RelativeHome(alt_m),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn wp(n: f64) -> MissionItem {
        MissionItem::NavWaypoint {
            position: MissionPosition::relative_home(47.0 + n * 1e-4, 8.0, 10.0),
            hold_s: 0.0,
            acceptance_radius_m: None,
            pass_radius_m: 0.0,
            yaw_deg: None,
        }
    }

    fn run(seq: &mut MissionSequence) -> Vec<u16> {
        let mut visited = Vec::new();
        let mut fx = Vec::new();
        while let Some(s) = seq.next_step(&mut fx) {
            visited.push(s.seq());
            seq.complete();
            assert!(visited.len() < 100, "runaway");
        }
        visited
    }

    #[test]
    fn do_jump_repeats_the_given_number_of_times() {
        // 0 wp, 1 wp, 2 jump to 1 twice, 3 wp.
        let mut s = MissionSequence::new(vec![
            wp(0.0),
            wp(1.0),
            MissionItem::DoJump {
                target_seq: 1,
                repeat: 2,
            },
            wp(3.0),
        ]);
        assert_eq!(run(&mut s), vec![0, 1, 1, 1, 3]);
        assert!(s.finished());
    }

    #[test]
    fn set_current_restarts_jump_counters_and_rejects_bad_indices() {
        let mut s = MissionSequence::new(vec![
            wp(0.0),
            MissionItem::DoJump {
                target_seq: 0,
                repeat: 1,
            },
            wp(2.0),
        ]);
        assert_eq!(run(&mut s), vec![0, 0, 2]);
        s.set_current(0).unwrap();
        assert_eq!(run(&mut s), vec![0, 0, 2]);
        assert!(s.set_current(3).is_err());
    }

    #[test]
    fn do_items_apply_on_the_way_and_payload_items_are_reported() {
        let mut s = MissionSequence::new(vec![
            MissionItem::DoChangeSpeed {
                speed_type: SpeedType::Groundspeed,
                speed_mps: ChangeTo::Value(3.0),
                throttle_pct: ChangeTo::NoChange,
            },
            MissionItem::Accepted {
                command: missions::item::PayloadCommand::ImageStartCapture,
                frame: missions::item::ItemFrame::Mission,
                params: [None; 7],
            },
            wp(2.0),
        ]);
        let mut fx = Vec::new();
        let step = s.next_step(&mut fx).unwrap();
        assert_eq!(step.seq(), 2);
        assert_eq!(fx[0], DoEffect::CruiseSpeed(Some(3.0)));
        assert!(matches!(fx[1], DoEffect::NotExecuted(2000, 1)));
    }

    #[test]
    fn a_waypoint_run_spans_speed_changes_and_ends_at_a_hold_or_another_item() {
        let speed = |v| MissionItem::DoChangeSpeed {
            speed_type: SpeedType::Groundspeed,
            speed_mps: ChangeTo::Value(v),
            throttle_pct: ChangeTo::NoChange,
        };
        let mut held = wp(3.0);
        if let MissionItem::NavWaypoint { hold_s, .. } = &mut held {
            *hold_s = 2.0;
        }
        let s = MissionSequence::new(vec![
            wp(0.0),
            speed(3.0),
            wp(1.0),
            held,
            wp(4.0),
            MissionItem::NavReturnToLaunch,
        ]);
        let run = s.waypoint_run(50);
        assert_eq!(run.iter().map(|w| w.seq).collect::<Vec<_>>(), vec![0, 2, 3]);
        assert_eq!(run[1].speed_mps, Some(3.0));
        assert_eq!(run[0].speed_mps, None);
        let mut s = s;
        s.advance_past(3);
        assert_eq!(
            s.waypoint_run(50).iter().map(|w| w.seq).collect::<Vec<_>>(),
            vec![4]
        );
    }

    #[test]
    fn a_jump_loop_without_navigation_items_ends() {
        let mut s = MissionSequence::new(vec![MissionItem::DoJump {
            target_seq: 0,
            repeat: -1,
        }]);
        let mut fx = Vec::new();
        assert_eq!(s.next_step(&mut fx), None);
    }
}
