//! What a shell does with every frame after the core has stepped: score it against the truth
//! ([`FlightScore`]) and record it ([`FlightLogger`]), with what the vehicle said happened (its
//! [`VehicleEvent`]s: modes, arming, mission items, failsafes). The UDP node, the one-process
//! batch runs and the tests all use [`FlightObserver`], so a flight is scored and logged the
//! same way whoever runs it.

use crate::core::{Autopilot, StepInput, StepOutput};
use crate::log::flight::{RunInfo, StepContext};
use crate::log::{FlightLogger, LogEvent};
use crate::score::{FlightScore, FrameScore, ScoredFrame, SETTLE_EXCLUSION_S};
use crate::vehicle::{MissionProgress, VehicleEvent};

#[derive(Debug)]
pub struct FlightObserver {
    pub score: FlightScore,
    pub log: FlightLogger,
    /// Mission items reached, in order (MISSION_ITEM_REACHED seqs).
    pub items_reached: Vec<u16>,
    /// Routes planned around obstacles, in order.
    pub routes: Vec<crate::vehicle::PlannedRoute>,
    /// Exploring: replans by reason.
    pub replans: ReplanCounts,
    /// Occupied voxels of the explored map already drawn in the scene.
    map_drawn: usize,
    /// Every failsafe start and end, in order.
    pub failsafes: Vec<FailsafeRecord>,
}

/// One failsafe's start or end (the report's `failsafes`).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct FailsafeRecord {
    /// Simulation time, s.
    pub t_s: f64,
    /// `gcs_lost`, `geofence`, `offboard_lost`, `manual_lost`, `position_lost`, `battery`, ...
    pub kind: String,
    /// What it did (`hold`, `return`, `land`, `warn`, ...).
    pub action: String,
    /// Started (true) or ended.
    pub active: bool,
    pub text: String,
}

/// Replans of the online planner, by reason.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct ReplanCounts {
    /// Every plan made (the first plans of each move included).
    pub replans: usize,
    pub collision: usize,
    pub periodic: usize,
    /// Plans that found no way (the vehicle stopped and tried again).
    pub failed: usize,
}

impl FlightObserver {
    /// Scores the flight of `ap` and records it with `log` (which may be disabled).
    pub fn new(ap: &Autopilot, mut log: FlightLogger) -> Self {
        let mut info = RunInfo::new(
            ap.controller().to_string(),
            ap.state_source(),
            ap.scenario_name(),
            ap.params(),
        );
        if let Some(w) = ap.world() {
            info.obstacles_ned_m = w
                .blocks
                .iter()
                .map(|b| (b.aabb.center_ned_m(), b.aabb.size_m()))
                .collect();
        }
        log.set_info(info);
        Self {
            score: FlightScore::new(SETTLE_EXCLUSION_S, ap.estimator().is_some()),
            log,
            items_reached: Vec::new(),
            routes: Vec::new(),
            replans: ReplanCounts::default(),
            map_drawn: 0,
            failsafes: Vec::new(),
        }
    }

    /// The frame `input` the core answered with `out`.
    pub fn observe(
        &mut self,
        ap: &Autopilot,
        input: &StepInput<'_>,
        out: &StepOutput,
    ) -> FrameScore {
        let scored = self.score.record(&ScoredFrame {
            time_us: input.sensors.time_us,
            truth: input.truth,
            gps: input.gps,
            gps_delay_us: ap
                .estimator()
                .map_or(0, |e| (e.params().gps_delay_s * 1e6).round() as u64),
            nav: out.nav.as_ref(),
            setpoint: out.setpoint.as_ref(),
            landing: out.landing,
            local: ap.local_frame(),
            path: ap.path(),
        });
        let ctx = StepContext {
            estimator: ap.estimator(),
            local: ap.local_frame(),
            score: &scored,
        };
        self.log.on_step(input, out, &ctx);
        scored
    }

    /// One step in one process: the core steps, then [`Self::after_step`].
    pub fn step(&mut self, ap: &mut Autopilot, input: &StepInput<'_>) -> StepOutput {
        let out = ap.step(input);
        self.after_step(ap, input, &out);
        out
    }

    /// After a step without ground stations: the vehicle's events are recorded, the frame
    /// observed.
    pub fn after_step(
        &mut self,
        ap: &mut Autopilot,
        input: &StepInput<'_>,
        out: &StepOutput,
    ) -> FrameScore {
        let events = ap.drain_events();
        self.record_events(ap, &events, Vec::new());
        self.observe(ap, input, out)
    }

    /// The vehicle's events for the log, then what the ground-station side did (`gcs`:
    /// commands, STATUSTEXT, parameters, plans). An arming is recorded with the command that
    /// armed (among `gcs`), else the autopilot's own scenario, else the commander.
    pub fn record_events(&mut self, ap: &Autopilot, events: &[VehicleEvent], gcs: Vec<LogEvent>) {
        let log = &mut self.log;
        let time_us = ap.time_us().unwrap_or(0);
        let mut armed = false;
        for e in events {
            match e {
                VehicleEvent::ModeChanged(m) => {
                    let mode = m.px4_name().to_string();
                    log.on_event(time_us, LogEvent::ModeChanged { mode });
                }
                VehicleEvent::ItemReached(seq) => {
                    self.items_reached.push(*seq);
                    let (item, target_ned_m) = mission_item(ap, *seq);
                    let seq = u32::from(*seq);
                    let e = LogEvent::MissionItemReached {
                        seq,
                        item,
                        target_ned_m,
                    };
                    log.on_event(time_us, e);
                }
                VehicleEvent::Armed => armed = true,
                VehicleEvent::Disarmed(reason) => {
                    let reason = reason.clone();
                    log.on_event(time_us, LogEvent::Disarmed { reason });
                }
                VehicleEvent::MissionCurrent => {
                    let (seq, total, progress) = ap.commander().mission_status();
                    // As MISSION_CURRENT: a completed mission reports seq == total.
                    let seq = if progress == MissionProgress::Complete {
                        total
                    } else {
                        seq
                    };
                    let (item, target_ned_m) = mission_item(ap, seq);
                    let e = LogEvent::MissionCurrent {
                        seq: u32::from(seq),
                        total: u32::from(total),
                        item,
                        target_ned_m,
                    };
                    log.on_event(time_us, e);
                }
                VehicleEvent::Failsafe(f) => {
                    self.failsafes.push(FailsafeRecord {
                        t_s: time_us as f64 * 1e-6,
                        kind: f.kind.to_string(),
                        action: f.action.name().to_string(),
                        active: f.active,
                        text: f.text.clone(),
                    });
                    let e = LogEvent::Failsafe {
                        kind: f.kind.to_string(),
                        action: f.action.name().to_string(),
                        active: f.active,
                        text: f.text.clone(),
                    };
                    log.on_event(time_us, e);
                }
                VehicleEvent::Text(sev, text) => {
                    let e = LogEvent::StatusText {
                        severity: *sev as u8,
                        text: text.clone(),
                    };
                    log.on_event(time_us, e);
                }
                VehicleEvent::HomeSet(_) => {}
                VehicleEvent::Replanned(r) => {
                    use crate::navigation::planning::explore::ReplanReason;
                    self.replans.replans += 1;
                    match r.reason {
                        ReplanReason::Collision => self.replans.collision += 1,
                        ReplanReason::Periodic => self.replans.periodic += 1,
                        ReplanReason::Start => {}
                    }
                    if r.points_ned_m.is_empty() {
                        self.replans.failed += 1;
                    }
                    let (new_occupied_ned_m, voxel_m) = match ap.commander().explore_map() {
                        Some(m) => {
                            let new = m.occupied_since(self.map_drawn);
                            self.map_drawn += new.len();
                            (new, m.resolution_m())
                        }
                        None => (Vec::new(), 0.0),
                    };
                    let e = LogEvent::Replanned {
                        reason: r.reason.name().to_string(),
                        points_ned_m: r.points_ned_m.clone(),
                        local_goal_ned_m: r.local_goal_ned_m,
                        trajectory: r.trajectory.to_string(),
                        new_occupied_ned_m,
                        voxel_m,
                    };
                    log.on_event(time_us, e);
                }
                VehicleEvent::RoutePlanned(r) => {
                    self.routes.push(r.clone());
                    let e = LogEvent::RoutePlanned {
                        to_seq: r.to_seq.map(u32::from),
                        points_ned_m: r.points_ned_m.clone(),
                        length_m: r.length_m,
                    };
                    log.on_event(time_us, e);
                }
            }
        }
        if armed {
            let by_command = gcs.iter().find_map(|e| match e {
                LogEvent::GcsCommand {
                    name,
                    link,
                    source_system,
                    source_component,
                    ..
                } if name.contains("ARM") => Some(format!(
                    "{name} from {source_system}/{source_component} on {link}"
                )),
                _ => None,
            });
            let reason = by_command
                .or_else(|| {
                    ap.scenario_name()
                        .map(|s| format!("scenario {s} (the estimate has been valid long enough)"))
                })
                .unwrap_or_else(|| "commander".into());
            log.on_event(time_us, LogEvent::Armed { reason });
            let waypoints_ned_m = ap.commander().mission_waypoints_ned();
            let fence_ned_m = ap.commander().fence_outline_ned_m();
            if !waypoints_ned_m.is_empty() || !fence_ned_m.is_empty() {
                let e = LogEvent::MissionPath {
                    waypoints_ned_m,
                    fence_ned_m,
                };
                log.on_event(time_us, e);
            }
        }
        for e in gcs {
            log.on_event(time_us, e);
        }
    }
}

/// The kind of mission item `seq` (`"waypoint"`, `"takeoff"`, `"do_change_speed"`, ...) and
/// its local position where it has one.
fn mission_item(ap: &Autopilot, seq: u16) -> (String, Option<nalgebra::Vector3<f64>>) {
    let c = ap.commander();
    let Some(it) = c.mission_items().get(usize::from(seq)) else {
        return ("end".into(), None);
    };
    let cmd = format!("{:?}", it.mav_cmd());
    let name = cmd
        .strip_prefix("MAV_CMD_NAV_")
        .or_else(|| cmd.strip_prefix("MAV_CMD_"))
        .unwrap_or(&cmd)
        .to_ascii_lowercase();
    (name, c.mission_item_ned(usize::from(seq)))
}
