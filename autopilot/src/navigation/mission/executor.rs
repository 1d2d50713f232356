//! The mission executor: flies the [`MissionSequence`] item by item, as ArduPilot's
//! `AP_Mission` calls back its vehicle's start/verify: it starts each navigation step (a
//! take-off, a waypoint, a run of waypoints flown as one path, a delay, a landing, a return),
//! verifies it every step, and moves the sequence on. It lives beside the sequence and outlasts
//! the mission mode: a pause (Hold) keeps the current item, a resume starts it again.
//!
//! * Consecutive NAV_WAYPOINTs (with only DO_CHANGE_SPEED between them) are one
//!   [`PathFollower`] run, so fly-by can anticipate the turns; a hold time ends a run.
//! * A mission without a take-off item first climbs to MIS_TAKEOFF_ALT (as PX4).
//! * At its end the vehicle holds at the last setpoint (or has landed, after a LAND or RTL
//!   item).
//!
//! Pure: time, the navigation state and the mode context in, setpoints, requests and events
//! out. Positions NED from the local origin, m.

use link::geo::{Geodetic, LocalFrame};
use missions::item::{AltFrame, MissionItem, MissionPosition};
use nalgebra::Vector3;
use serde::Serialize;

use super::{Altitude, DoEffect, Loiter, MissionSequence, NavStep};
use crate::navigation::guidance::{PathFollower, Waypoint};
use crate::navigation::modes::land::land_setpoint;
use crate::navigation::modes::rtl::Return;
use crate::navigation::modes::takeoff::Takeoff;
use crate::navigation::modes::{ModeContext, ModeOutput, ModeRequest, ModeStep};
use crate::navigation::moves::{guidance_params, Goto, Move, PlannedMove};
use crate::navigation::planning::explore::{MoveLimits, OnlineMove};
use crate::navigation::planning::route::{Route, RoutePoint};
use crate::navigation::spline::SplineLimits;
use crate::navigation::track::Track;
use crate::vehicle::{Home, LandedState, MissionProgress, PlannedRoute, Severity, VehicleEvent};

/// Seed 1's signed lateral deviation from the current leg (dZ, left positive) and the
/// distance from the whole planned path, from the navigation state.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct CrossTrack {
    pub dz_m: f64,
    pub path_deviation_m: f64,
    /// Distance to the waypoint being flown to, m.
    pub wp_distance_m: f64,
    /// Seq of that waypoint.
    pub target_seq: u16,
    /// Seq of the waypoint the leg starts from (the target's own seq on the first leg).
    pub from_seq: u16,
    /// The current leg, NED from the local origin, m.
    pub leg_from_ned_m: Vector3<f64>,
    pub leg_to_ned_m: Vector3<f64>,
    /// Below the current leg positive, m.
    pub vertical_m: f64,
    /// Progress along the current leg from its start, m.
    pub along_track_m: f64,
}

/// What a mission step is doing.
#[derive(Debug, Clone, Copy, PartialEq)]
enum StepExec {
    /// `item`: a TAKEOFF item (else the climb PX4 adds before a mission without one).
    Takeoff {
        t: Takeoff,
        item: Option<u16>,
    },
    Goto {
        goto: Goto,
        step: NavStep,
        /// Where the leg started.
        from: Vector3<f64>,
    },
    Delay {
        until_s: f64,
        pos: Vector3<f64>,
    },
    /// Following a run of waypoints with the executor's path (fly-by/fly-over, trajectory).
    Path,
    /// Flying the planned way to a single waypoint (the executor's `planned`), then `step`
    /// is flown from there as a [`StepExec::Goto`] (its hold, loiter, yaw).
    Planned {
        step: NavStep,
    },
    /// Flying to a waypoint with online replanning on the range sensor's map (the executor's
    /// `online`), then `step` is flown from there as a [`StepExec::Goto`].
    Explore {
        step: NavStep,
    },
    /// No way to the next item: holding here (said once, when it was found).
    Blocked {
        pos: Vector3<f64>,
    },
    /// Holding at a waypoint already reported (its hold time), then on to the next item.
    HoldThere {
        until_s: f64,
        pos: Vector3<f64>,
    },
    /// Flying to the landing point, then landing.
    LandAt(Move),
    Landing,
    /// A RETURN_TO_LAUNCH item, flown by the executor's `ret`.
    Return,
}

/// Whether the mission is being flown.
#[derive(Debug, Clone, Copy, PartialEq)]
enum State {
    /// Not in the mission mode.
    Idle,
    /// Flying this step (`None`: start the current item).
    Running(Option<StepExec>),
    /// In the mission mode, holding: the mission is complete, or was replaced in flight.
    Holding(Vector3<f64>),
}

/// A run of mission waypoints flown as one path (with the points planned around obstacles
/// between them).
#[derive(Debug, Clone)]
struct PathRun {
    follower: PathFollower,
    /// Per follower waypoint: its mission item (`None`: a planned point).
    seqs: Vec<Option<u16>>,
    /// Per follower waypoint: the mission item its leg ends at.
    leg_seqs: Vec<u16>,
    speeds: Vec<Option<f64>>,
    last_hold_s: f64,
    last_pos: Vector3<f64>,
}

/// What an update may change for the steps after it within the same update (a DO item's
/// cruise speed or home, a step's end position, a take-off item's yaw); the commander gets
/// the same as requests.
#[derive(Debug, Clone, Copy)]
struct Scratch {
    last_setpoint_ned_m: Option<Vector3<f64>>,
    yaw_sp_rad: Option<f64>,
    cruise_override: Option<f64>,
    home: Option<Home>,
}

impl Scratch {
    fn of(ctx: &ModeContext<'_>) -> Self {
        Self {
            last_setpoint_ned_m: ctx.last_setpoint_ned_m,
            yaw_sp_rad: ctx.yaw_sp_rad,
            cruise_override: ctx.cruise_override,
            home: ctx.home.copied(),
        }
    }

    fn ctx<'a>(&'a self, base: &ModeContext<'a>) -> ModeContext<'a> {
        ModeContext {
            last_setpoint_ned_m: self.last_setpoint_ned_m,
            yaw_sp_rad: self.yaw_sp_rad,
            cruise_override: self.cruise_override,
            home: self.home.as_ref(),
            ..*base
        }
    }
}

/// The mission sequence and how far it has been flown.
#[derive(Debug, Clone)]
pub struct MissionExecutor {
    sequence: MissionSequence,
    progress: MissionProgress,
    state: State,
    path: Option<PathRun>,
    /// The planned way to a single waypoint ([`StepExec::Planned`]).
    planned: Option<PlannedMove>,
    /// A RETURN_TO_LAUNCH item being flown ([`StepExec::Return`]).
    ret: Option<Return>,
    /// The online move to a waypoint while exploring ([`StepExec::Explore`]).
    online: Option<OnlineMove>,
    cross_track: Option<CrossTrack>,
}

impl Default for MissionExecutor {
    fn default() -> Self {
        Self {
            sequence: MissionSequence::default(),
            progress: MissionProgress::NoMission,
            state: State::Idle,
            path: None,
            planned: None,
            ret: None,
            online: None,
            cross_track: None,
        }
    }
}

/// How starting a waypoint run went.
enum PathStart {
    Started,
    /// Not a run the follower can fly (no home, no run, legs refused): a single move.
    NotApplicable,
    /// No way around the obstacles: why.
    Blocked(String),
}

/// The largest acceptance radius a waypoint gets while exploring, m (the goal of a course is
/// a point to stop at, among obstacles).
const EXPLORE_MAX_RADIUS_M: f64 = 0.3;

/// The limits of an online move from the navigation parameters in force, capped by the
/// exploration's (`map`'s PLN_EXP_ACC / PLN_EXP_JERK): a trajectory replanned on a map seen a
/// moment ago is flown more gently than one planned on a known world.
fn move_limits(
    c: &ModeContext<'_>,
    map: &crate::navigation::planning::explore::LocalMap,
) -> MoveLimits {
    let e = map.params();
    MoveLimits {
        cruise_mps: c.cruise_mps(),
        spline: SplineLimits {
            max_acc_mps2: c.params.max_acc_mps2.min(e.max_acc_mps2),
            max_jerk_mps3: c.params.max_jerk_mps3.min(e.max_jerk_mps3),
            max_climb_mps: c.params.max_climb_mps,
            max_descent_mps: c.params.max_descent_mps,
        },
        acc_lead_s: c.params.acc_lead_s,
    }
}

/// NED position of a mission position in `local` (relative altitudes refer to `home`).
pub fn mission_ned(local: &LocalFrame, home: &Home, p: &MissionPosition) -> Vector3<f64> {
    let alt = match p.alt_frame {
        AltFrame::Amsl => p.alt_m,
        _ => home.geo.alt_amsl_m + p.alt_m,
    };
    local.to_ned(&Geodetic {
        lat_deg: p.lat_deg,
        lon_deg: p.lon_deg,
        alt_amsl_m: alt,
    })
}

/// The positions a mission flies through in order, with the item each is (NED, m), from
/// `start`: a take-off climbs where the vehicle is (or at its own position), a landing
/// position is flown to at the height before it, waypoints and loiters are their position.
/// What an upload is checked against when obstacles are known. Returns and jumps are left out
/// (a return is planned when it is flown).
pub fn mission_polyline(
    items: &[MissionItem],
    local: &LocalFrame,
    home: &Home,
    start: Vector3<f64>,
) -> Vec<(Option<u16>, Vector3<f64>)> {
    let mut out = vec![(None, start)];
    let mut last = start;
    for (i, item) in items.iter().enumerate() {
        let seq = Some(i as u16);
        let p = match item {
            MissionItem::NavTakeoff {
                alt_m, alt_frame, ..
            } => {
                let alt = match alt_frame {
                    AltFrame::Amsl => *alt_m - home.geo.alt_amsl_m,
                    _ => *alt_m,
                };
                let xy = item
                    .position()
                    .map_or(last, |p| mission_ned(local, home, &p));
                Vector3::new(xy.x, xy.y, home.ned.z - alt)
            }
            MissionItem::NavLand {
                lat_lon: Some(_), ..
            } => {
                let p = mission_ned(local, home, &item.position().expect("has a position"));
                Vector3::new(p.x, p.y, last.z)
            }
            _ => match item.position() {
                Some(p) => mission_ned(local, home, &p),
                None => continue,
            },
        };
        out.push((seq, p));
        last = p;
    }
    out
}

/// [`mission_ned`] with the context's frame and home; `None` before home is set.
fn ctx_ned(ctx: &ModeContext<'_>, p: &MissionPosition) -> Option<Vector3<f64>> {
    Some(mission_ned(ctx.local, ctx.home?, p))
}

/// A waypoint step's position (NED) and acceptance radius; `None` for another step or
/// before home is set.
fn waypoint_ned(step: &NavStep, ctx: &ModeContext<'_>) -> Option<(Vector3<f64>, Option<f64>)> {
    let NavStep::Waypoint {
        position,
        acceptance_radius_m,
        ..
    } = step
    else {
        return None;
    };
    Some((ctx_ned(ctx, position)?, *acceptance_radius_m))
}

impl MissionExecutor {
    pub fn items(&self) -> &[MissionItem] {
        self.sequence.items()
    }

    pub fn is_empty(&self) -> bool {
        self.sequence.is_empty()
    }

    pub fn progress(&self) -> MissionProgress {
        self.progress
    }

    /// Current item, item count and state, for MISSION_CURRENT.
    pub fn status(&self) -> (u16, u16, MissionProgress) {
        let total = self.sequence.len() as u16;
        let seq = (self.sequence.current() as u16).min(total.saturating_sub(1));
        (seq, total, self.progress)
    }

    /// Being flown, step by step (not holding at its end, not paused).
    pub fn running(&self) -> bool {
        matches!(self.state, State::Running(_))
    }

    /// EXTENDED_SYS_STATE's landed state while the mission mode flies.
    pub fn landed_state(&self) -> LandedState {
        match self.state {
            State::Running(Some(StepExec::Takeoff { .. })) => LandedState::TakingOff,
            State::Running(Some(StepExec::Landing)) => LandedState::Landing,
            State::Running(Some(StepExec::Return))
                if self.ret.as_ref().is_some_and(Return::landing) =>
            {
                LandedState::Landing
            }
            _ => LandedState::InAir,
        }
    }

    fn set_progress(&mut self, p: MissionProgress, out: &mut ModeOutput) {
        if self.progress != p {
            self.progress = p;
            out.events.push(VehicleEvent::MissionCurrent);
        }
    }

    /// A new mission replaced the stored one (a completed upload or a restart's reload).
    /// `hold_at`: the mission mode was flying the old one, hold here.
    pub fn replace(
        &mut self,
        items: Vec<MissionItem>,
        hold_at: Option<Vector3<f64>>,
        out: &mut ModeOutput,
    ) {
        let flying_it = self.running();
        self.sequence = MissionSequence::new(items);
        self.progress = if self.sequence.is_empty() {
            MissionProgress::NoMission
        } else {
            MissionProgress::NotStarted
        };
        out.events.push(VehicleEvent::MissionCurrent);
        if let (true, Some(p)) = (flying_it, hold_at) {
            self.state = State::Holding(p);
            out.text(
                Severity::Warning,
                "Mission replaced in flight: holding; start it again",
            );
            let p = if self.sequence.is_empty() {
                MissionProgress::NoMission
            } else {
                MissionProgress::Paused
            };
            self.set_progress(p, out);
        }
    }

    /// MISSION_SET_CURRENT: the next step starts at `seq` (the step being flown is dropped).
    pub fn set_current(&mut self, seq: u16, out: &mut ModeOutput) -> Result<(), String> {
        self.sequence.set_current(usize::from(seq))?;
        out.events.push(VehicleEvent::MissionCurrent);
        if let State::Running(_) = self.state {
            self.state = State::Running(None);
        }
        if self.progress == MissionProgress::Complete {
            self.set_progress(MissionProgress::NotStarted, out);
        }
        Ok(())
    }

    /// MISSION_START from `seq`: the sequence moves there (the mode switch follows).
    pub fn start_from(&mut self, seq: u16, out: &mut ModeOutput) -> Result<(), String> {
        self.sequence.set_current(usize::from(seq))?;
        out.events.push(VehicleEvent::MissionCurrent);
        Ok(())
    }

    /// The mission mode is entered armed: fly from the current item (from the start when it
    /// had finished), climbing first when on the ground without a take-off item.
    pub fn start(&mut self, ctx: &ModeContext<'_>, out: &mut ModeOutput) -> Result<(), String> {
        if self.sequence.finished() {
            self.sequence.set_current(0)?;
        }
        self.set_progress(MissionProgress::Active, out);
        out.events.push(VehicleEvent::MissionCurrent);
        self.state = if !ctx.in_air && !self.sequence.starts_with_takeoff() {
            // As PX4: a mission that does not start with a take-off climbs first.
            let t = Takeoff::to_height(ctx, ctx.params.takeoff_alt_m, out);
            State::Running(Some(StepExec::Takeoff { t, item: None }))
        } else {
            State::Running(None)
        };
        out.text(Severity::Info, "Mission started");
        Ok(())
    }

    /// The mission mode is left for another mode; `pause` (Hold) marks the mission paused.
    pub fn leave(&mut self, pause: bool, out: &mut ModeOutput) {
        if pause && self.running() {
            self.set_progress(MissionProgress::Paused, out);
        }
        self.state = State::Idle;
    }

    /// The latest cross-track deviation, while a waypoint run or a single waypoint is flown.
    pub fn cross_track(&self) -> Option<&CrossTrack> {
        // A paused or abandoned leg keeps its last value: only while flying one.
        match self.state {
            State::Running(Some(StepExec::Path | StepExec::Goto { .. })) => {
                self.cross_track.as_ref()
            }
            _ => None,
        }
    }

    /// The waypoint run being flown, as its planned path (NED, m; fly-by corners as their
    /// turns: [`PathFollower::planned_path`]).
    pub fn path(&self) -> Option<&[Vector3<f64>]> {
        match self.state {
            State::Running(Some(StepExec::Path)) => {
                self.path.as_ref().map(|p| p.follower.planned_path())
            }
            State::Running(Some(StepExec::Planned { .. })) => {
                self.planned.as_ref().map(|p| p.planned_path())
            }
            _ => None,
        }
    }

    /// One step of the mission mode.
    pub fn update(&mut self, ctx: &ModeContext<'_>, out: &mut ModeOutput) -> ModeStep {
        let mut exec = match self.state {
            State::Running(e) => e,
            State::Holding(p) => return ModeStep::hold(p, ctx.current_yaw()),
            State::Idle => None,
        };
        let mut s = Scratch::of(ctx);
        let t_s = ctx.t_s;
        let nav = ctx.nav;
        // Several steps may end in one call (DO items, zero-length moves); bounded.
        for _ in 0..16 {
            let c = s.ctx(ctx);
            let Some(step) = exec else {
                let mut fx = Vec::new();
                let next = self.sequence.next_step(&mut fx);
                apply(&fx, &mut s, ctx, out);
                out.events.push(VehicleEvent::MissionCurrent);
                match next {
                    Some(st) => {
                        exec = Some(self.begin_step(st, ctx, &mut s, out));
                        continue;
                    }
                    None => {
                        self.set_progress(MissionProgress::Complete, out);
                        out.text(Severity::Info, "Mission finished: holding");
                        let c = s.ctx(ctx);
                        let p = c.hold_position();
                        self.state = State::Holding(p);
                        return ModeStep::hold(p, c.current_yaw());
                    }
                }
            };
            match step {
                StepExec::Takeoff { mut t, item } => {
                    let (sp, done) = t.update(&c);
                    if !done {
                        self.state = State::Running(Some(StepExec::Takeoff { t, item }));
                        return ModeStep::fly(sp);
                    }
                    s.last_setpoint_ned_m = Some(t.target);
                    if let Some(seq) = item {
                        out.events.push(VehicleEvent::ItemReached(seq));
                        self.sequence.complete();
                    }
                    exec = None;
                }
                StepExec::Goto {
                    mut goto,
                    step,
                    from,
                } => {
                    let sp = goto.mv.setpoint(t_s);
                    self.cross_track = Some(leg_cross_track(from, goto.mv.seg.to, step.seq(), nav));
                    let was_arrived = goto.arrived_s.is_some();
                    let since = goto.arrived(t_s, nav);
                    if since.is_some() && !was_arrived {
                        out.events.push(VehicleEvent::ItemReached(step.seq()));
                    }
                    let wait = match step {
                        NavStep::Waypoint { hold_s, loiter, .. } => match loiter {
                            Loiter::No => Some(hold_s.max(0.0)),
                            Loiter::Time(secs) => Some(secs.max(0.0)),
                            Loiter::Unlimited => None,
                        },
                        _ => Some(0.0),
                    };
                    match (since, wait) {
                        (Some(since), Some(w)) if since >= w => {
                            self.cross_track = None;
                            s.last_setpoint_ned_m = Some(goto.mv.seg.to);
                            self.sequence.complete();
                            exec = None;
                        }
                        _ => {
                            let exec = StepExec::Goto { goto, step, from };
                            self.state = State::Running(Some(exec));
                            return ModeStep::fly(sp);
                        }
                    }
                }
                StepExec::Path => {
                    let Some(run) = self.path.as_mut() else {
                        exec = None;
                        continue;
                    };
                    let g = run.follower.update(t_s, nav);
                    let target = g.target.unwrap_or(0).min(run.seqs.len() - 1);
                    let wp = run.follower.waypoints()[target].pos_ned_m;
                    let leg = run.follower.tracks().get(target).copied();
                    self.cross_track = Some(CrossTrack {
                        dz_m: g.cross_track_m,
                        path_deviation_m: run.follower.path_deviation_m(&nav.pos_ned_m),
                        wp_distance_m: (wp - nav.pos_ned_m).norm(),
                        target_seq: run.leg_seqs[target],
                        from_seq: run.leg_seqs[target.saturating_sub(1)],
                        leg_from_ned_m: leg.map_or(wp, |l| l.from_ned_m),
                        leg_to_ned_m: leg.map_or(wp, |l| l.to_ned_m),
                        vertical_m: g.vertical_m,
                        along_track_m: g.along_track_m,
                    });
                    let mut reached = None;
                    let mut speed = None;
                    if let Some(i) = g.reached {
                        reached = run.seqs[i];
                        speed = run.speeds.get(i + 1).copied().flatten();
                    }
                    let (hold_s, last_pos) = (run.last_hold_s, run.last_pos);
                    if let Some(seq) = reached {
                        out.events.push(VehicleEvent::ItemReached(seq));
                        self.sequence.advance_past(seq);
                        out.events.push(VehicleEvent::MissionCurrent);
                        if speed.is_some() {
                            s.cruise_override = speed;
                            out.requests.push(ModeRequest::SetCruise(speed));
                        }
                    }
                    if g.finished {
                        self.path = None;
                        self.cross_track = None;
                        s.last_setpoint_ned_m = Some(last_pos);
                        exec = (hold_s > 0.0).then_some(StepExec::HoldThere {
                            until_s: t_s + hold_s,
                            pos: last_pos,
                        });
                        continue;
                    }
                    self.state = State::Running(Some(StepExec::Path));
                    return ModeStep::fly(g.setpoint);
                }
                StepExec::Planned { step } => {
                    let Some(mv) = self.planned.as_mut() else {
                        exec = None;
                        continue;
                    };
                    let sp = mv.setpoint(t_s, nav, c.current_yaw());
                    if !mv.done() {
                        self.state = State::Running(Some(StepExec::Planned { step }));
                        return ModeStep::fly(sp);
                    }
                    // There: the waypoint's own step from here (its hold, loiter and yaw).
                    let to = mv.to;
                    self.planned = None;
                    s.last_setpoint_ned_m = Some(to);
                    exec = Some(self.goto(step, to, &s.ctx(ctx)));
                }
                StepExec::Explore { step } => {
                    let (Some(mv), Some(map)) = (self.online.as_mut(), c.explore) else {
                        exec = Some(self.goto(step, c.hold_position(), &c));
                        continue;
                    };
                    let was_stuck = mv.stuck;
                    let (sp, replan) = mv.update(t_s, map, &nav.pos_ned_m, &move_limits(&c, map));
                    if let Some(r) = replan {
                        if mv.stuck && !was_stuck {
                            out.text(
                                Severity::Warning,
                                format!(
                                    "Mission item {}: no way on the map seen so far; stopping and trying again",
                                    step.seq()
                                ),
                            );
                        }
                        out.events.push(VehicleEvent::Replanned(r));
                    }
                    self.cross_track =
                        Some(leg_cross_track(c.hold_position(), mv.goal, step.seq(), nav));
                    if !mv.done() {
                        self.state = State::Running(Some(StepExec::Explore { step }));
                        return ModeStep::fly(sp);
                    }
                    let to = mv.goal;
                    self.online = None;
                    self.cross_track = None;
                    s.last_setpoint_ned_m = Some(to);
                    exec = Some(self.goto(step, to, &s.ctx(ctx)));
                }
                StepExec::Blocked { pos } => {
                    self.state = State::Running(Some(step));
                    return ModeStep::hold(pos, c.current_yaw());
                }
                StepExec::HoldThere { until_s, pos } => {
                    if t_s >= until_s {
                        exec = None;
                        continue;
                    }
                    self.state = State::Running(Some(step));
                    return ModeStep::hold(pos, c.current_yaw());
                }
                StepExec::Delay { until_s, pos } => {
                    if t_s >= until_s {
                        let seq = self.sequence.complete();
                        out.events.push(VehicleEvent::ItemReached(seq));
                        exec = None;
                        continue;
                    }
                    self.state = State::Running(Some(step));
                    return ModeStep::hold(pos, c.current_yaw());
                }
                StepExec::LandAt(mv) => {
                    if mv.done(t_s) {
                        s.last_setpoint_ned_m = Some(mv.seg.to);
                        exec = Some(StepExec::Landing);
                        continue;
                    }
                    self.state = State::Running(Some(step));
                    return ModeStep::fly(mv.setpoint(t_s));
                }
                StepExec::Landing => {
                    if c.landed {
                        self.landed(out);
                        return ModeStep::Touchdown;
                    }
                    // Exploring, the descent keeps being checked on the map as the sensor
                    // sees the walls beside it: moved aside (at the altitude it is at) when a
                    // wall turns up too close; not in the last metre over the ground below (a
                    // sideways move is no touchdown), and only while it is coming down (a
                    // vehicle standing on a block's top the map has not seen under it must not
                    // be moved sideways).
                    let descending = nav.vel_ned_mps.z > LAND_ASIDE_MIN_DESCENT_MPS;
                    let above = |m: &crate::navigation::planning::explore::LocalMap| {
                        descending
                            && m.height_above_ground_m(&nav.pos_ned_m) > LAND_ASIDE_MIN_HEIGHT_M
                    };
                    if let Some(map) = c.explore.filter(|m| above(m)) {
                        let over = c.hold_position();
                        let here = Vector3::new(over.x, over.y, nav.pos_ned_m.z);
                        let extra = c.route.map_or(0.0, |r| r.wanted_extra_m());
                        if !map.column_clears(&here, extra) {
                            if let Some(spot) =
                                map.landing_spot(&here, extra).filter(|q| *q != here)
                            {
                                let d = spot - here;
                                out.text(
                                    Severity::Info,
                                    format!(
                                        "Landing moved {:.2} m north, {:.2} m east: a wall is too close to the descent",
                                        d.x, d.y
                                    ),
                                );
                                // Across at this altitude first, then down (no touchdown on
                                // the way across).
                                exec = Some(StepExec::LandAt(Move::new(
                                    here,
                                    spot,
                                    t_s,
                                    c.params,
                                    c.cruise_mps(),
                                    c.current_yaw(),
                                )));
                                continue;
                            }
                        }
                    }
                    self.state = State::Running(Some(step));
                    return ModeStep::Fly {
                        setpoint: land_setpoint(&c, c.hold_position(), c.current_yaw()),
                        landing: true,
                    };
                }
                StepExec::Return => {
                    let Some(r) = self.ret.as_mut() else {
                        exec = None;
                        continue;
                    };
                    match r.update(&c, out) {
                        ModeStep::Touchdown => {
                            self.ret = None;
                            self.landed(out);
                            return ModeStep::Touchdown;
                        }
                        step => {
                            self.state = State::Running(Some(StepExec::Return));
                            return step;
                        }
                    }
                }
            }
        }
        self.state = State::Running(exec);
        let c = s.ctx(ctx);
        ModeStep::hold(c.hold_position(), c.current_yaw())
    }

    /// A LAND or RTL item touched down: the item is reached and the mission is over.
    fn landed(&mut self, out: &mut ModeOutput) {
        let seq = self.sequence.complete();
        out.events.push(VehicleEvent::ItemReached(seq));
        // Anything after a landing is not flown.
        let _ = self
            .sequence
            .set_current(self.sequence.len().saturating_sub(1));
        self.sequence.complete();
        self.set_progress(MissionProgress::Complete, out);
        out.events.push(VehicleEvent::MissionCurrent);
        out.text(Severity::Info, "Mission finished: landed");
        self.state = State::Idle;
    }

    fn begin_step(
        &mut self,
        step: NavStep,
        base: &ModeContext<'_>,
        s: &mut Scratch,
        out: &mut ModeOutput,
    ) -> StepExec {
        let scratch = *s;
        let c = &scratch.ctx(base);
        let from = c.hold_position();
        let cruise = c.cruise_mps();
        let t_s = c.t_s;
        match step {
            NavStep::Takeoff { seq, alt, yaw_deg } => {
                let rel = match alt {
                    Altitude::RelativeHome(a) => a,
                    Altitude::Amsl(a) => a - c.home.map_or(0.0, |h| h.geo.alt_amsl_m),
                };
                let in_air = c.above_ground();
                let mut target_z = c.home_z() - rel.max(0.5);
                // In a known world, not into what is above: the climb ends where it keeps the
                // planner's clearance.
                if let Some(z) = c
                    .route
                    .filter(|_| !in_air)
                    .and_then(|r| r.climb_end_down_m(&from, target_z))
                {
                    out.text(
                        Severity::Warning,
                        format!(
                            "Takeoff: climbing to {:.2} m above home, not {:.2} m: the \
                             planner's clearance from what is above",
                            c.home_z() - z,
                            rel.max(0.5)
                        ),
                    );
                    target_z = z;
                }
                let target = Vector3::new(
                    from.x,
                    from.y,
                    target_z.min(if in_air { from.z } else { target_z }),
                );
                if let Some(y) = yaw_deg {
                    s.yaw_sp_rad = Some(y.to_radians());
                    out.requests.push(ModeRequest::SetYaw(y.to_radians()));
                }
                StepExec::Takeoff {
                    t: Takeoff::new(t_s, target, in_air),
                    item: Some(seq),
                }
            }
            NavStep::Waypoint { .. } if c.explore.is_some() => {
                self.explore_waypoint(step, from, c, out)
            }
            NavStep::Waypoint {
                loiter: Loiter::No,
                yaw_deg: None,
                ..
            } if !c.params.steps() => match self.start_path(from, c, out) {
                PathStart::Started => StepExec::Path,
                PathStart::Blocked(why) => self.blocked(step.seq(), from, why, out),
                PathStart::NotApplicable => self.single_waypoint(step, from, c, out),
            },
            NavStep::Waypoint { .. } => self.single_waypoint(step, from, c, out),
            NavStep::Delay { seconds, .. } => StepExec::Delay {
                until_s: t_s + seconds.max(0.0),
                pos: from,
            },
            NavStep::Land { lat_lon, .. } => {
                let to = lat_lon
                    .and_then(|ll| {
                        ctx_ned(
                            c,
                            &MissionPosition::relative_home(ll.lat_deg, ll.lon_deg, 0.0),
                        )
                    })
                    .map_or(from, |p| Vector3::new(p.x, p.y, from.z));
                // A landing moved aside for a block first stops where it was asked for (so that
                // it is seen there, as it would have landed), then moves.
                let mut settle_s = 0.0;
                let spot = match (c.explore, c.route) {
                    // Exploring: on the map the sensor drew.
                    (Some(map), route) => Some((
                        true,
                        map.landing_spot(&to, route.map_or(0.0, |r| r.wanted_extra_m())),
                    )),
                    (None, Some(r)) => Some((
                        r.world().is_some() && r.params().enabled,
                        r.landing_spot(to),
                    )),
                    (None, None) => None,
                };
                let to = match spot {
                    Some((_, Some(spot))) if spot != to => {
                        settle_s = LAND_ASIDE_SETTLE_S;
                        let d = spot - to;
                        out.text(
                            Severity::Info,
                            format!(
                                "Landing {:.2} m north, {:.2} m east of the landing point: a block is too close to the descent there",
                                d.x, d.y
                            ),
                        );
                        spot
                    }
                    Some((true, None)) => {
                        out.text(
                            Severity::Warning,
                            "No clear descent near the landing point: landing where it is",
                        );
                        to
                    }
                    _ => to,
                };
                let start_s = t_s + settle_s;
                StepExec::LandAt(Move::new(
                    from,
                    to,
                    start_s,
                    c.params,
                    cruise,
                    c.current_yaw(),
                ))
            }
            NavStep::Return { .. } => {
                self.ret = Some(Return::enter(c, out));
                StepExec::Return
            }
        }
    }

    /// A single waypoint (a hold time or loiter, a yaw, or a step): planned around known
    /// obstacles when the straight move would meet one, else a straight move.
    fn single_waypoint(
        &mut self,
        step: NavStep,
        from: Vector3<f64>,
        c: &ModeContext<'_>,
        out: &mut ModeOutput,
    ) -> StepExec {
        let (Some(route), Some((to, acceptance_radius_m))) = (c.route, waypoint_ned(&step, c))
        else {
            return self.goto(step, from, c);
        };
        let point = RoutePoint {
            pos_ned_m: to,
            seq: Some(step.seq()),
            acceptance_radius_m: acceptance_radius_m
                .unwrap_or(c.params.acceptance_radius_m)
                .max(0.05),
        };
        let guidance = guidance_params(c.params, c.cruise_mps());
        match route.route(from, &[point], &guidance) {
            Ok(r) if r.planned => match PlannedMove::new(from, &r, guidance) {
                Some(mv) => {
                    push_planned(out, Some(step.seq()), from, &r);
                    self.planned = Some(mv);
                    StepExec::Planned { step }
                }
                None => self.goto(step, from, c),
            },
            Ok(_) => self.goto(step, from, c),
            Err(e) => self.blocked(step.seq(), from, e.to_string(), out),
        }
    }

    /// A waypoint while exploring: an [`OnlineMove`] from `from` (at rest).
    fn explore_waypoint(
        &mut self,
        step: NavStep,
        from: Vector3<f64>,
        c: &ModeContext<'_>,
        out: &mut ModeOutput,
    ) -> StepExec {
        let (Some(map), Some((to, acceptance_radius_m))) = (c.explore, waypoint_ned(&step, c))
        else {
            return self.goto(step, from, c);
        };
        let radius = acceptance_radius_m
            .unwrap_or(c.params.acceptance_radius_m)
            .clamp(0.05, EXPLORE_MAX_RADIUS_M);
        let (mv, replan) = OnlineMove::start(
            c.t_s,
            map,
            (from, Vector3::zeros(), Vector3::zeros()),
            &c.nav.pos_ned_m,
            to,
            radius,
            c.current_yaw(),
            &move_limits(c, map),
        );
        if mv.stuck {
            out.text(
                Severity::Warning,
                format!(
                    "Mission item {}: no way seen yet on the map so far; waiting for the range sensor",
                    step.seq()
                ),
            );
        }
        out.events.push(VehicleEvent::Replanned(replan));
        self.online = Some(mv);
        StepExec::Explore { step }
    }

    /// No way to item `seq`: hold at `from` and say why.
    fn blocked(
        &mut self,
        seq: u16,
        from: Vector3<f64>,
        why: String,
        out: &mut ModeOutput,
    ) -> StepExec {
        out.text(
            Severity::Critical,
            format!("Mission item {seq}: no way around the obstacles ({why}); holding"),
        );
        self.set_progress(MissionProgress::Paused, out);
        StepExec::Blocked { pos: from }
    }

    /// A straight move from `from` to the waypoint of `step` (a step of the setpoint in the
    /// steps trajectory), then its wait.
    fn goto(&self, step: NavStep, from: Vector3<f64>, c: &ModeContext<'_>) -> StepExec {
        let NavStep::Waypoint {
            position,
            acceptance_radius_m,
            yaw_deg,
            ..
        } = step
        else {
            unreachable!("goto is for waypoints")
        };
        let t_s = c.t_s;
        let to = ctx_ned(c, &position).unwrap_or(from);
        let d = to - from;
        let yaw = match yaw_deg {
            Some(y) => y.to_radians(),
            None if c.params.yaw_to_waypoint && (d.x * d.x + d.y * d.y).sqrt() > 2.0 => {
                d.y.atan2(d.x)
            }
            None => c.current_yaw(),
        };
        let mv = if c.params.steps() {
            Move::jump(to, t_s, yaw)
        } else {
            Move::new(from, to, t_s, c.params, c.cruise_mps(), yaw)
        };
        StepExec::Goto {
            goto: Goto {
                mv,
                radius_m: acceptance_radius_m.unwrap_or(c.params.acceptance_radius_m),
                arrived_s: None,
            },
            step,
            from,
        }
    }

    /// Builds the path follower for the waypoint run at the current item; `None` when it
    /// cannot (no home, no run, or the follower refused the legs: then the waypoint is flown as
    /// a single move).
    fn start_path(
        &mut self,
        from: Vector3<f64>,
        c: &ModeContext<'_>,
        out: &mut ModeOutput,
    ) -> PathStart {
        let run = self.sequence.waypoint_run(64);
        if run.is_empty() {
            return PathStart::NotApplicable;
        }
        let p = c.params;
        let mut points = Vec::with_capacity(run.len());
        for w in &run {
            let Some(pos) = ctx_ned(c, &w.position) else {
                return PathStart::NotApplicable;
            };
            points.push(RoutePoint {
                pos_ned_m: pos,
                seq: Some(w.seq),
                acceptance_radius_m: w
                    .acceptance_radius_m
                    .unwrap_or(p.acceptance_radius_m)
                    .max(0.1),
            });
        }
        let params = guidance_params(p, c.cruise_mps());
        let route = match c.route {
            Some(r) => match r.route(from, &points, &params) {
                Ok(route) => {
                    if route.planned {
                        let to = route.points.last().and_then(|p| p.seq);
                        push_planned(out, to, from, &route);
                    }
                    route
                }
                Err(e) => {
                    let seq = points.get(e.leg).and_then(|p| p.seq).unwrap_or(0);
                    return PathStart::Blocked(format!("to item {seq}: {e}"));
                }
            },
            None => Route::straight(from, &points),
        };
        // Each follower point: its mission item, and the item (and speed) of its leg.
        let mut leg_seqs = Vec::with_capacity(route.points.len());
        let mut speeds = Vec::with_capacity(route.points.len());
        let mut k = 0;
        for rp in &route.points {
            leg_seqs.push(run[k].seq);
            speeds.push(run[k].speed_mps);
            if rp.seq.is_some() {
                k = (k + 1).min(run.len() - 1);
            }
        }
        let legs: Vec<Waypoint> = route
            .points
            .iter()
            .zip(&speeds)
            .map(|(rp, v)| Waypoint {
                pos_ned_m: rp.pos_ned_m,
                acceptance_radius_m: rp.acceptance_radius_m,
                speed_mps: v.or(c.cruise_override),
            })
            .collect();
        let Ok(mut follower) = PathFollower::new(route.guidance(params)) else {
            return PathStart::NotApplicable;
        };
        if follower.set_legs(&legs, from).is_err() {
            return PathStart::NotApplicable;
        }
        let last = run.last().expect("non-empty");
        self.path = Some(PathRun {
            follower,
            seqs: route.points.iter().map(|p| p.seq).collect(),
            leg_seqs,
            speeds,
            last_hold_s: last.hold_s,
            last_pos: legs.last().expect("non-empty").pos_ned_m,
        });
        PathStart::Started
    }
}

/// How long a landing moved aside for a block holds over the landing point first, s.
/// Exploring, a descent is moved aside for a wall seen beside it only above this height, m.
const LAND_ASIDE_MIN_HEIGHT_M: f64 = 1.0;
/// ... and only while descending faster than this, m/s.
const LAND_ASIDE_MIN_DESCENT_MPS: f64 = 0.2;
const LAND_ASIDE_SETTLE_S: f64 = 1.0;

/// The event saying a route was planned from `from`, and a warning when it keeps less
/// clearance than the position uncertainty asks for (the way is narrower).
pub fn push_planned(out: &mut ModeOutput, to_seq: Option<u16>, from: Vector3<f64>, r: &Route) {
    for m in &r.moved {
        let d = m.to_ned_m - m.from_ned_m;
        out.text(
            Severity::Warning,
            format!(
                "{}: {:.2} m from the nearest obstacle, the planner keeps {:.2} m (body, \
                 PLN_MARGIN, uncertainty): flying to {:.2} m north, {:.2} m east, {:.2} m up of it",
                m.seq
                    .map_or("The target".to_string(), |s| format!("Mission item {s}")),
                m.clearance_m,
                m.need_m,
                d.x,
                d.y,
                -d.z
            ),
        );
    }
    let to = to_seq.map_or(String::new(), |s| format!(" to item {s}"));
    out.text(
        Severity::Info,
        format!(
            "Route{to} planned around obstacles: {} point{}, {:.1} m{}{}",
            r.points.len(),
            if r.points.len() == 1 { "" } else { "s" },
            r.length_m,
            r.min_clearance_m.map_or(String::new(), |c| format!(
                ", centre {c:.2} m from the nearest"
            )),
            if r.spline {
                ", flown as one min-jerk spline"
            } else {
                ""
            }
        ),
    );
    if r.extra_clearance_m < r.wanted_extra_m {
        out.text(
            Severity::Warning,
            format!(
                "Route{}: the way is narrow for a {:.2} m position uncertainty \
                 ({:.2} m of {:.2} m extra clearance kept)",
                to_seq.map_or(String::new(), |s| format!(" to item {s}")),
                r.uncertainty_m,
                r.extra_clearance_m,
                r.wanted_extra_m
            ),
        );
    }
    out.events.push(planned_event(to_seq, from, r));
}

fn planned_event(to_seq: Option<u16>, from: Vector3<f64>, r: &Route) -> VehicleEvent {
    VehicleEvent::RoutePlanned(PlannedRoute {
        to_seq,
        points_ned_m: std::iter::once(from)
            .chain(r.points.iter().map(|p| p.pos_ned_m))
            .collect(),
        length_m: r.length_m,
        nodes_expanded: r.nodes_expanded,
        uncertainty_m: r.uncertainty_m,
        extra_clearance_m: r.extra_clearance_m,
        wanted_extra_m: r.wanted_extra_m,
    })
}

/// The deviation from a single waypoint's leg (its start to its target, item `seq`).
fn leg_cross_track(
    from: Vector3<f64>,
    to: Vector3<f64>,
    seq: u16,
    nav: &crate::types::NavState,
) -> CrossTrack {
    let leg = Track::new(from, to);
    let d = leg.deviation(&nav.pos_ned_m);
    CrossTrack {
        dz_m: d.cross_track_m,
        path_deviation_m: leg.distance_to_segment_m(&nav.pos_ned_m),
        wp_distance_m: d.distance_to_end_m,
        target_seq: seq,
        from_seq: seq,
        leg_from_ned_m: from,
        leg_to_ned_m: to,
        vertical_m: d.vertical_m,
        along_track_m: d.along_track_m,
    }
}

/// Applies the DO items passed on the way to the next step.
fn apply(fx: &[DoEffect], s: &mut Scratch, base: &ModeContext<'_>, out: &mut ModeOutput) {
    for e in fx {
        match *e {
            DoEffect::CruiseSpeed(v) => {
                s.cruise_override = v;
                out.requests.push(ModeRequest::SetCruise(v));
            }
            DoEffect::SetHome(None) => {
                let ned = base.nav.pos_ned_m;
                let geo = base.local.to_geodetic(&ned);
                set_home(Home { geo, ned }, s, out);
            }
            DoEffect::SetHome(Some(p)) => {
                let alt = match p.alt_frame {
                    AltFrame::Amsl => p.alt_m,
                    _ => s.home.map_or(0.0, |h| h.geo.alt_amsl_m) + p.alt_m,
                };
                let geo = Geodetic {
                    lat_deg: p.lat_deg,
                    lon_deg: p.lon_deg,
                    alt_amsl_m: alt,
                };
                let ned = base.local.to_ned(&geo);
                set_home(Home { geo, ned }, s, out);
            }
            DoEffect::NotExecuted(cmd, seq) => out.text(
                Severity::Notice,
                format!("Mission item {seq}: command {cmd} has no payload here; skipped"),
            ),
        }
    }
}

fn set_home(h: Home, s: &mut Scratch, out: &mut ModeOutput) {
    s.home = Some(h);
    out.requests.push(ModeRequest::SetHome(h));
    out.events.push(VehicleEvent::HomeSet(h.geo));
}
