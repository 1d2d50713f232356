//! Routes for the flight modes: what the mission executor, a reposition and a return fly
//! between two positions when obstacles are known (a world file's blocks and walls, and the
//! uploaded fence's exclusion zones as vertical prisms).
//!
//! * **No obstacles near a leg:** the straight leg, untouched (a mission in open space flies as
//!   it always has).
//! * **Otherwise:** every leg of the run is planned ([`Planner::plan`]: A* on the inflated grid,
//!   collision-aware RDP, line of sight), the legs are joined, and the whole trajectory the
//!   follower will fly through them is checked against the exact map and repaired
//!   ([`check_trajectory`]); every point then gets the corner radius `PLN_ACC_RAD` (a mission
//!   waypoint keeps a smaller radius of its own), so that what was checked is what is flown.
//! * **Inflation:** the body radius (the vehicle file's) plus `PLN_MARGIN`; the trajectory must
//!   clear the body radius plus half that margin (the rest is room for tracking error).
//! * **Uncertainty:** the caller says how far the vehicle may be from where it thinks it is
//!   and from its setpoint ([`RoutePlanner::set_uncertainty`]: the estimator's position sigma
//!   and the tracking error seen, combined); each leg is first planned on a grid inflated by
//!   `PLN_UNC_K` times that more, then by half of it, then by the margin alone, and keeps the
//!   widest that has a way at most `PLN_UNC_DETOUR` times as long as the margin's. A leg whose start or end lies within the wider inflation (a goal
//!   close to a wall) leaves and reaches it on the narrower grid's straight segment to the
//!   nearest voxel free in the wider one. Only the margin alone decides whether a way exists.
//! * **Without a world:** each run gets a grid of its own around its legs and the zones near
//!   them, coarsened if needed so it stays small.
//!
//! Pure: positions in, waypoints out (NED from the local origin, m). The caller measures how
//! long planning took.

use std::sync::{Arc, Mutex};

use link::geo::LocalFrame;
use link::param::{choice, flag, real, ParamSpec};
use missions::fence::Geofence;
use missions::item::{FenceItem, FenceZone, LatLon};
use missions::world::{ground_below, Aabb, World};
use nalgebra::{Vector2, Vector3};
use serde::Serialize;

use super::{
    check_trajectory, polyline_length_m, Algorithm, FollowerReference, Footprint, KnownMap,
    PlanError, PlanParams, PlannedPath, Planner, Prism, TrajectoryCheckParams,
};
use crate::navigation::guidance::{GuidanceParams, TrajectoryKind};

/// At most this many voxels in a grid built for one run (without a world); the resolution is
/// coarsened to fit.
const RUN_GRID_VOXELS: f64 = 2.0e6;
/// Room around a run's legs in its own grid, m.
const RUN_GRID_PAD_M: f64 = 10.0;
/// The extra clearance each attempt keeps, as a fraction of `PLN_UNC_K` times the uncertainty,
/// widest first; the last (none) is the margin alone.
const EXTRA_TIERS: [f64; 5] = [1.0, 0.75, 0.5, 0.25, 0.0];
/// Extra clearance is rounded down to this step, m (a grid is built per step and kept).
const EXTRA_STEP_M: f64 = 0.05;
/// At most this much extra clearance, m.
const EXTRA_MAX_M: f64 = 2.0;
/// How far from where a landing was asked for a clear column to land in is looked for, m.
pub const LAND_SEARCH_M: f64 = 3.0;
/// Grids kept for the world at extra clearances (besides the margin's own two).
const GRID_CACHE_LEN: usize = 8;

/// The planning parameters (`PLN_*`, see [`crate::navigation::params`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RouteParams {
    /// Plan around known obstacles (PLN_ENABLE); off flies straight legs whatever is there.
    pub enabled: bool,
    /// Voxel edge, m (PLN_RES; seed 2: 0.25).
    pub resolution_m: f64,
    /// Added to the body radius for the grid's inflation, m (PLN_MARGIN; seed 2's 0.2 m
    /// inflation is the CrazyFlie's 0.1 m body plus 0.1 m).
    pub margin_m: f64,
    /// RDP tolerance, m (PLN_RDP_EPS; seed 2: 0.1).
    pub rdp_epsilon_m: f64,
    /// A* or Dijkstra (PLN_ALGO).
    pub algorithm: Algorithm,
    /// Join waypoints that see each other after RDP (PLN_LOS).
    pub line_of_sight: bool,
    /// Corner radius of planned points, m (PLN_ACC_RAD): where fly-by starts its turn.
    pub corner_radius_m: f64,
    /// Extra clearance per metre of position uncertainty (PLN_UNC_K; 0: the margin alone).
    pub uncertainty_gain: f64,
    /// The longest a leg with the extra clearance may be, in lengths of the leg with the margin
    /// alone (PLN_UNC_DETOUR): a longer way round is not taken for the clearance.
    pub max_detour: f64,
    /// A planned route flown by a minimum-jerk follower is flown as one minimum-jerk spline
    /// through its points (seed 2 section VIII's fully constrained trajectory, corners at
    /// speed), checked against the map like the straight legs (PLN_SMOOTH); where it cannot
    /// be made to clear, or off, the straight legs and blends.
    pub smooth: bool,
    /// Exploring (online replanning on the range sensor's map): its voxel edge, m
    /// (PLN_EXP_RES).
    pub explore_resolution_m: f64,
    /// Exploring: the local goal's distance along the line to the goal, m (PLN_EXP_HOR;
    /// seed 2: 7.5).
    pub explore_horizon_m: f64,
    /// Exploring: unknown space nearer than this to the vehicle is not free, m
    /// (PLN_EXP_NEAR).
    pub explore_near_m: f64,
    /// Exploring: periodic replanning, s (PLN_EXP_PERIOD; a predicted collision replans at once).
    pub explore_period_s: f64,
    /// Exploring: clearance beyond the body the trajectory check keeps, m (PLN_EXP_CHK; at
    /// most PLN_MARGIN, which the planner keeps).
    pub explore_check_m: f64,
    /// Exploring: acceleration and jerk caps of the replanned trajectories (PLN_EXP_ACC,
    /// PLN_EXP_JERK; the lower of these and MPC_ACC_HOR / MPC_JERK_AUTO).
    pub explore_max_acc_mps2: f64,
    pub explore_max_jerk_mps3: f64,
}

/// Defaults are REAL32 values, so that a value read back over MAVLink equals the default.
fn r32(v: f32) -> f64 {
    f64::from(v)
}

impl Default for RouteParams {
    fn default() -> Self {
        Self {
            enabled: true,
            resolution_m: r32(0.25),
            margin_m: r32(0.1),
            rdp_epsilon_m: r32(0.1),
            algorithm: Algorithm::AStar,
            line_of_sight: true,
            corner_radius_m: r32(0.3),
            uncertainty_gain: r32(3.0),
            max_detour: r32(1.3),
            smooth: true,
            explore_resolution_m: r32(0.1),
            explore_horizon_m: r32(7.5),
            explore_near_m: r32(2.0),
            explore_period_s: r32(0.25),
            explore_check_m: r32(0.0),
            explore_max_acc_mps2: r32(3.0),
            explore_max_jerk_mps3: r32(4.0),
        }
    }
}

impl RouteParams {
    /// The online planner's parameters for a body of `body_radius_m`.
    pub fn explore(&self, body_radius_m: f64) -> super::explore::ExploreParams {
        super::explore::ExploreParams {
            resolution_m: self.explore_resolution_m,
            body_radius_m,
            margin_m: self.margin_m,
            horizon_m: self.explore_horizon_m,
            near_m: self.explore_near_m,
            period_s: self.explore_period_s,
            check_margin_m: self.explore_check_m.min(self.margin_m),
            rdp_epsilon_m: self.rdp_epsilon_m,
            max_acc_mps2: self.explore_max_acc_mps2,
            max_jerk_mps3: self.explore_max_jerk_mps3,
        }
    }

    pub const PARAMS: &'static [ParamSpec<Self>] = &[
        flag(
            "PLN_ENABLE",
            "Plan legs around a world's blocks and the fence's exclusion zones",
            |p| f64::from(u8::from(p.enabled)),
            |p, v| p.enabled = v != 0.0,
        ),
        real(
            "PLN_RES",
            "m",
            0.05,
            2.0,
            "Voxel edge of the planning grid",
            |p| p.resolution_m,
            |p, v| p.resolution_m = v,
        ),
        real(
            "PLN_MARGIN",
            "m",
            0.0,
            5.0,
            "Clearance kept beyond the vehicle's body radius (the grid is inflated by both)",
            |p| p.margin_m,
            |p, v| p.margin_m = v,
        ),
        real(
            "PLN_RDP_EPS",
            "m",
            0.0,
            2.0,
            "Ramer-Douglas-Peucker tolerance of the planned path",
            |p| p.rdp_epsilon_m,
            |p, v| p.rdp_epsilon_m = v,
        ),
        choice(
            "PLN_ALGO",
            &[(0, "A*"), (1, "Dijkstra")],
            "Grid search",
            |p| match p.algorithm {
                Algorithm::AStar => 0.0,
                Algorithm::Dijkstra => 1.0,
            },
            |p, v| {
                p.algorithm = if v == 1.0 {
                    Algorithm::Dijkstra
                } else {
                    Algorithm::AStar
                }
            },
        ),
        flag(
            "PLN_LOS",
            "Join planned points that see each other (off: seed 2's search + RDP only)",
            |p| f64::from(u8::from(p.line_of_sight)),
            |p, v| p.line_of_sight = v != 0.0,
        ),
        real(
            "PLN_ACC_RAD",
            "m",
            0.05,
            5.0,
            "Acceptance (corner) radius of planned points; caps a mission waypoint's near obstacles",
            |p| p.corner_radius_m,
            |p, v| p.corner_radius_m = v,
        ),
        real(
            "PLN_UNC_K",
            "",
            0.0,
            10.0,
            "Clearance kept per metre of position uncertainty (estimator sigma and tracking error), where there is room",
            |p| p.uncertainty_gain,
            |p, v| p.uncertainty_gain = v,
        ),
        real(
            "PLN_UNC_DETOUR",
            "",
            1.0,
            10.0,
            "Longest detour taken for the uncertainty's clearance, in lengths of the narrower way",
            |p| p.max_detour,
            |p, v| p.max_detour = v,
        ),
        flag(
            "PLN_SMOOTH",
            "Fly planned routes as one minimum-jerk spline through their points (NAV_TRAJ_TYPE 1), checked against the map",
            |p| f64::from(u8::from(p.smooth)),
            |p, v| p.smooth = v != 0.0,
        ),
        real(
            "PLN_EXP_RES",
            "m",
            0.05,
            1.0,
            "Exploring: voxel edge of the map built from the range sensor",
            |p| p.explore_resolution_m,
            |p, v| p.explore_resolution_m = v,
        ),
        real(
            "PLN_EXP_HOR",
            "m",
            0.5,
            50.0,
            "Exploring: distance of the local goal along the line to the goal (seed 2: 7.5)",
            |p| p.explore_horizon_m,
            |p, v| p.explore_horizon_m = v,
        ),
        real(
            "PLN_EXP_NEAR",
            "m",
            0.0,
            20.0,
            "Exploring: unknown space nearer than this to the vehicle is not free",
            |p| p.explore_near_m,
            |p, v| p.explore_near_m = v,
        ),
        real(
            "PLN_EXP_PERIOD",
            "s",
            0.02,
            10.0,
            "Exploring: periodic replanning (a predicted collision replans at once)",
            |p| p.explore_period_s,
            |p, v| p.explore_period_s = v,
        ),
        real(
            "PLN_EXP_CHK",
            "m",
            0.0,
            1.0,
            "Exploring: clearance beyond the body the trajectory check keeps (at most PLN_MARGIN)",
            |p| p.explore_check_m,
            |p, v| p.explore_check_m = v,
        ),
        real(
            "PLN_EXP_ACC",
            "m/s^2",
            0.5,
            15.0,
            "Exploring: acceleration cap of the replanned trajectories (the lower of this and MPC_ACC_HOR)",
            |p| p.explore_max_acc_mps2,
            |p, v| p.explore_max_acc_mps2 = v,
        ),
        real(
            "PLN_EXP_JERK",
            "m/s^3",
            0.5,
            80.0,
            "Exploring: jerk cap of the replanned trajectories (the lower of this and MPC_JERK_AUTO)",
            |p| p.explore_max_jerk_mps3,
            |p, v| p.explore_max_jerk_mps3 = v,
        ),
    ];
}

/// The first point around `p` (same altitude) that `accept` takes, on rings `step` apart out
/// to `max_m` (each ring at least 8 points, about `step` apart, from north clockwise through
/// east); `p` itself is not tried.
pub(crate) fn nearest_on_rings(
    p: &Vector3<f64>,
    step: f64,
    max_m: f64,
    mut accept: impl FnMut(&Vector3<f64>) -> bool,
) -> Option<Vector3<f64>> {
    let rings = (max_m / step).ceil() as usize;
    for k in 1..=rings {
        let r = k as f64 * step;
        let n = ((2.0 * std::f64::consts::PI * r / step).ceil() as usize).max(8);
        for j in 0..n {
            let a = 2.0 * std::f64::consts::PI * j as f64 / n as f64;
            let c = p + Vector3::new(r * a.cos(), r * a.sin(), 0.0);
            if accept(&c) {
                return Some(c);
            }
        }
    }
    None
}

/// A point of a route: where, and which mission item it is (`None`: a planned point).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RoutePoint {
    pub pos_ned_m: Vector3<f64>,
    pub seq: Option<u16>,
    /// The acceptance radius to fly it with, m.
    pub acceptance_radius_m: f64,
}

/// What planning found for a run of legs.
#[derive(Debug, Clone, PartialEq)]
pub struct Route {
    /// The points to fly after the start, the run's own points among them, its last last.
    pub points: Vec<RoutePoint>,
    /// Whether anything was planned (false: the straight legs, radii untouched).
    pub planned: bool,
    /// Voxels the searches expanded.
    pub nodes_expanded: usize,
    /// Length of the route from the start, m.
    pub length_m: f64,
    /// Smallest clearance of the checked trajectory, m (centre to surface), when planned.
    pub min_clearance_m: Option<f64>,
    /// The position uncertainty planned with, m ([`RoutePlanner::set_uncertainty`]).
    pub uncertainty_m: f64,
    /// The extra clearance every leg kept beyond the margin, m (the least over the legs; the
    /// grid inflation's, so the trajectory may pass up to half a voxel diagonal closer).
    pub extra_clearance_m: f64,
    /// The extra clearance the uncertainty asked for, m.
    pub wanted_extra_m: f64,
    /// Checked, and to be flown, as the minimum-jerk spline (PLN_SMOOTH); else with the
    /// caller's own trajectory.
    pub spline: bool,
    /// The run's points that were closer to an obstacle than the planner keeps, and where
    /// they were moved to ([`RoutePlanner::clear_spot`]).
    pub moved: Vec<MovedPoint>,
}

/// A run's legs planned on one grid, before the trajectory check ([`RoutePlanner::route`]).
#[derive(Debug, Clone)]
struct LegPlan {
    planner: Arc<Planner>,
    /// The searches' paths joined, from the start.
    dense: Vec<Vector3<f64>>,
    /// The dense points kept as waypoints.
    kept: Vec<usize>,
    /// Which run point (index) a dense point is, if any.
    owner: Vec<Option<usize>>,
    nodes: usize,
    /// The least extra clearance of the legs, in steps.
    extra_kept: u32,
}

/// A run point moved away from an obstacle it was too close to.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MovedPoint {
    pub seq: Option<u16>,
    pub from_ned_m: Vector3<f64>,
    pub to_ned_m: Vector3<f64>,
    /// Its clearance where it was asked for, and the clearance kept, m.
    pub clearance_m: f64,
    pub need_m: f64,
}

/// Length of the polyline from `from` through `points`, m.
fn route_length_m(from: Vector3<f64>, points: &[RoutePoint]) -> f64 {
    let line: Vec<Vector3<f64>> = std::iter::once(from)
        .chain(points.iter().map(|p| p.pos_ned_m))
        .collect();
    polyline_length_m(&line)
}

impl Route {
    /// The straight legs from `from` through `run`, nothing planned.
    pub fn straight(from: Vector3<f64>, run: &[RoutePoint]) -> Self {
        Self {
            points: run.to_vec(),
            planned: false,
            nodes_expanded: 0,
            length_m: route_length_m(from, run),
            min_clearance_m: None,
            uncertainty_m: 0.0,
            extra_clearance_m: 0.0,
            wanted_extra_m: 0.0,
            spline: false,
            moved: Vec::new(),
        }
    }

    /// The follower's parameters for flying this route with `guidance`: the trajectory that
    /// was checked against the map.
    pub fn guidance(&self, guidance: GuidanceParams) -> GuidanceParams {
        GuidanceParams {
            trajectory: if self.spline {
                TrajectoryKind::Spline
            } else {
                guidance.trajectory
            },
            ..guidance
        }
    }
}

/// Why a leg cannot be flown.
#[derive(Debug, Clone, PartialEq)]
pub struct RouteError {
    /// Index into the run of the leg's end (0: the leg from the start).
    pub leg: usize,
    pub error: PlanError,
}

impl std::fmt::Display for RouteError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}", self.error)
    }
}

/// The known obstacles, placed in the local frame, and how to plan around them.
#[derive(Debug, Clone)]
pub struct RoutePlanner {
    params: RouteParams,
    body_radius_m: f64,
    /// The world, shifted into the local frame.
    world: Option<KnownMap>,
    /// Fence exclusion zones, local north-east.
    zones: Vec<Prism>,
    /// How far the vehicle may be from where it means to be, m.
    uncertainty_m: f64,
    /// The world (and the zones) on grids, built when either changes or on first use: by
    /// extra clearance and tight/wide (see [`RoutePlanner::route`]).
    grids: GridCache,
}

/// A grid's key: its extra clearance (a multiple of [`EXTRA_STEP_M`], in steps) and whether
/// it is the wide one.
type GridKey = (u32, bool);

/// The world's grids (a memo: planning takes `&self`).
#[derive(Debug, Default)]
struct GridCache(Mutex<Vec<(GridKey, Grid)>>);

/// A grid built (or why it could not be).
type Grid = Result<Arc<Planner>, PlanError>;

impl GridCache {
    fn entries(&self) -> std::sync::MutexGuard<'_, Vec<(GridKey, Grid)>> {
        self.0
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
    }
}

impl Clone for GridCache {
    fn clone(&self) -> Self {
        Self(Mutex::new(self.entries().clone()))
    }
}

/// `x` rounded down to a multiple of [`EXTRA_STEP_M`], in steps.
fn extra_steps(x: f64) -> u32 {
    // Saturating cast; a tiny tolerance so that 0.15 / 0.05 counts as 3.
    ((x.clamp(0.0, EXTRA_MAX_M) / EXTRA_STEP_M) + 1e-9).floor() as u32
}

/// `world` with its origin at `origin_ned_m` of the local frame.
fn placed(world: &World, origin_ned_m: Vector3<f64>) -> KnownMap {
    let shift = |b: &Aabb| Aabb {
        min_ned_m: b.min_ned_m + origin_ned_m,
        max_ned_m: b.max_ned_m + origin_ned_m,
    };
    let mut map = KnownMap::from_world(world);
    map.bounds = shift(&map.bounds);
    for b in &mut map.blocks {
        *b = shift(b);
    }
    map
}

/// The fence's exclusion zones as prisms of every height, local north-east (a list the upload
/// validated; one that does not group is taken as having none).
pub fn exclusion_zones(items: &[FenceItem], local: &LocalFrame) -> Vec<Prism> {
    let ne = |ll: &LatLon| {
        let p = local.to_ned(&link::geo::Geodetic {
            lat_deg: ll.lat_deg,
            lon_deg: ll.lon_deg,
            alt_amsl_m: 0.0,
        });
        Vector2::new(p.x, p.y)
    };
    let fence = Geofence::from_items(items).unwrap_or_default();
    let every_height = |footprint| Prism {
        footprint,
        top_down_m: f64::NEG_INFINITY,
        bottom_down_m: f64::INFINITY,
    };
    let polygons = fence
        .polygons
        .iter()
        .filter(|p| p.zone == FenceZone::Exclusion && p.vertices.len() >= 3)
        .map(|p| every_height(Footprint::Polygon(p.vertices.iter().map(ne).collect())));
    let circles = fence
        .circles
        .iter()
        .filter(|c| c.zone == FenceZone::Exclusion && c.radius_m.is_finite() && c.radius_m > 0.0)
        .map(|c| {
            every_height(Footprint::Circle {
                center_ne_m: ne(&c.center),
                radius_m: c.radius_m,
            })
        });
    polygons.chain(circles).collect()
}

impl RoutePlanner {
    /// `world` (if any) placed with its origin at `origin_ned_m`; `body_radius_m` the
    /// vehicle's.
    pub fn new(
        world: Option<(&World, Vector3<f64>)>,
        body_radius_m: f64,
        params: RouteParams,
    ) -> Self {
        let mut r = Self {
            params,
            body_radius_m,
            world: world.map(|(w, o)| placed(w, o)),
            zones: Vec::new(),
            uncertainty_m: 0.0,
            grids: GridCache::default(),
        };
        r.rebuild();
        r
    }

    pub fn params(&self) -> &RouteParams {
        &self.params
    }

    /// The world's blocks and walls, in the local frame.
    pub fn world(&self) -> Option<&KnownMap> {
        self.world.as_ref()
    }

    pub fn zones(&self) -> &[Prism] {
        &self.zones
    }

    /// The highest a route may go in the world (NED down, m): the ceiling less the
    /// inflation; `None` without a world.
    pub fn ceiling_down_m(&self) -> Option<f64> {
        self.world
            .as_ref()
            .map(|w| w.bounds.min_ned_m.z + self.inflation_m() + 0.5 * self.params.resolution_m)
    }

    pub fn body_radius_m(&self) -> f64 {
        self.body_radius_m
    }

    /// Whether there is anything to plan around.
    pub fn active(&self) -> bool {
        self.params.enabled && (self.world.is_some() || !self.zones.is_empty())
    }

    pub fn set_params(&mut self, params: RouteParams) {
        if params != self.params {
            self.params = params;
            self.rebuild();
        }
    }

    /// The fence's exclusion zones (replacing the previous ones).
    pub fn set_zones(&mut self, zones: Vec<Prism>) {
        if zones != self.zones {
            self.zones = zones;
            self.rebuild();
        }
    }

    /// How far the vehicle may be from where it means to be, m (the estimator's position
    /// sigma and the tracking error seen, combined; 0 on truth in still air). Later routes
    /// keep `PLN_UNC_K` times this more clearance where there is room.
    pub fn set_uncertainty(&mut self, uncertainty_m: f64) {
        self.uncertainty_m = if uncertainty_m.is_finite() {
            uncertainty_m.max(0.0)
        } else {
            EXTRA_MAX_M
        };
    }

    pub fn uncertainty_m(&self) -> f64 {
        self.uncertainty_m
    }

    /// The extra clearance the uncertainty asks for, m (rounded down to [`EXTRA_STEP_M`]).
    pub fn wanted_extra_m(&self) -> f64 {
        f64::from(extra_steps(
            self.params.uncertainty_gain * self.uncertainty_m,
        )) * EXTRA_STEP_M
    }

    /// The extra clearances to try, widest first, the margin alone (0) last; in steps.
    fn tiers(&self) -> Vec<u32> {
        let wanted = self.params.uncertainty_gain * self.uncertainty_m;
        let mut t: Vec<u32> = EXTRA_TIERS
            .iter()
            .map(|f| extra_steps(wanted * f))
            .collect();
        t.dedup();
        t
    }

    fn inflation_m(&self) -> f64 {
        self.body_radius_m + self.params.margin_m
    }

    /// The clearance a point the vehicle climbs to or is sent to keeps: the inflation and the
    /// uncertainty's extra ([`Self::climb_end_down_m`], [`Self::clear_spot`]).
    fn keep_m(&self) -> f64 {
        self.inflation_m() + self.wanted_extra_m()
    }

    /// The grid inflation for `extra` steps of extra clearance; the `wide` grid's is at least
    /// so much that the paths between its free voxel centres clear the trajectory check's
    /// requirement (they pass at most half a voxel diagonal closer).
    fn grid_margin_m(&self, wide: bool, resolution_m: f64, extra: u32) -> f64 {
        let tight = self.inflation_m() + f64::from(extra) * EXTRA_STEP_M;
        if wide {
            tight.max(self.check_params().required_clearance_m() + 0.5 * 3f64.sqrt() * resolution_m)
        } else {
            tight
        }
    }

    fn plan_params(&self, resolution_m: f64, wide: bool, extra: u32) -> PlanParams {
        PlanParams {
            resolution_m,
            margin_m: self.grid_margin_m(wide, resolution_m, extra),
            rdp_epsilon_m: self.params.rdp_epsilon_m,
            algorithm: self.params.algorithm,
            line_of_sight: self.params.line_of_sight,
        }
    }

    fn check_params(&self) -> TrajectoryCheckParams {
        TrajectoryCheckParams {
            body_radius_m: self.body_radius_m + 0.5 * self.params.margin_m,
            ..TrajectoryCheckParams::default()
        }
    }

    /// The world's grid for `key`, built now if it is not kept.
    fn world_grid(&self, world: &KnownMap, key: GridKey) -> Result<Arc<Planner>, PlanError> {
        let mut grids = self.grids.entries();
        if let Some((_, g)) = grids.iter().find(|(k, _)| *k == key) {
            return g.clone();
        }
        let (extra, wide) = key;
        let built = world
            .clone()
            .with_prisms(self.zones.clone())
            .and_then(|map| {
                Planner::new(map, self.plan_params(self.params.resolution_m, wide, extra))
            })
            .map(Arc::new);
        // Keep the margin's own grids; drop the oldest of the others.
        if grids.iter().filter(|(k, _)| k.0 != 0).count() >= GRID_CACHE_LEN {
            if let Some(i) = grids.iter().position(|(k, _)| k.0 != 0) {
                drop(grids.remove(i));
            }
        }
        grids.push((key, built.clone()));
        built
    }

    fn rebuild(&mut self) {
        self.grids.entries().clear();
        if let Some(w) = &self.world {
            for wide in [false, true] {
                // Built now so that the first plan does not pay for them; errors are kept.
                let _ = self.world_grid(w, (0, wide));
            }
        }
    }

    /// The grid a run is planned on: the world's with the zones, or the zones in a box around
    /// `points`.
    fn map_for(
        &self,
        points: &[Vector3<f64>],
        wide: bool,
        extra: u32,
    ) -> Result<Arc<Planner>, PlanError> {
        if let Some(w) = &self.world {
            return self.world_grid(w, (extra, wide));
        }
        let (mut lo, mut hi) = (points[0], points[0]);
        for p in points {
            lo = lo.inf(p);
            hi = hi.sup(p);
        }
        let pad = Vector3::new(RUN_GRID_PAD_M, RUN_GRID_PAD_M, 3.0);
        let mut bounds = Aabb {
            min_ned_m: lo - pad,
            max_ned_m: hi + pad,
        };
        // Every zone that reaches into the box is taken in whole, with the same room around
        // it (else a zone wider than that room across a leg walls the grid off: no way round);
        // until no other zone reaches in (each pass takes in at least one more).
        for _ in 0..=self.zones.len() {
            let mut grown = bounds;
            for z in &self.zones {
                let (zlo, zhi) = z.footprint_bounds_ne_m();
                let (blo, bhi) = (bounds.min_ned_m.xy(), bounds.max_ned_m.xy());
                if zlo.x <= bhi.x && zhi.x >= blo.x && zlo.y <= bhi.y && zhi.y >= blo.y {
                    let (zlo, zhi) = (zlo - pad.xy(), zhi + pad.xy());
                    grown.min_ned_m.x = grown.min_ned_m.x.min(zlo.x);
                    grown.min_ned_m.y = grown.min_ned_m.y.min(zlo.y);
                    grown.max_ned_m.x = grown.max_ned_m.x.max(zhi.x);
                    grown.max_ned_m.y = grown.max_ned_m.y.max(zhi.y);
                }
            }
            if grown == bounds {
                break;
            }
            bounds = grown;
        }
        let size = bounds.size_m();
        let volume = size.x * size.y * size.z;
        let resolution = self
            .params
            .resolution_m
            .max((volume / RUN_GRID_VOXELS).cbrt());
        let map = KnownMap::empty(bounds).with_prisms(self.zones.clone())?;
        Planner::new(map, self.plan_params(resolution, wide, extra)).map(Arc::new)
    }

    /// Whether the straight legs through `points` clear every obstacle by the inflation plus
    /// `corner_m` (how far a fly-by corner may leave the polyline).
    fn straight_is_clear(&self, points: &[Vector3<f64>], corner_m: f64) -> bool {
        let need = self.inflation_m() + corner_m;
        points.windows(2).all(|w| {
            let (a, b) = (w[0], w[1]);
            let n = ((b - a).norm() / 0.05).ceil().max(1.0) as usize;
            (0..=n).all(|s| self.clearance_m(&(a + (b - a) * (s as f64 / n as f64))) >= need)
        })
    }

    /// Where a vertical climb from `from` to `target_down_m` (NED down, above `from`) may end:
    /// the target when it keeps the body, `PLN_MARGIN` and the uncertainty's clearance
    /// ([`Self::wanted_extra_m`]) from every block, wall and zone; else the highest point of
    /// the climb that does (a start just under a ceiling: the x500 below over_under's, 0.13 m
    /// beyond its body, overshot into it on the estimate), else the one with the most room.
    /// `None`: the target is fine, or no lower point has more room.
    pub fn climb_end_down_m(&self, from: &Vector3<f64>, target_down_m: f64) -> Option<f64> {
        const STEP_M: f64 = 0.02;
        let need = self.keep_m();
        let at = |z: f64| self.clearance_m(&Vector3::new(from.x, from.y, z));
        if target_down_m >= from.z || at(target_down_m) >= need {
            return None;
        }
        let steps = ((from.z - target_down_m) / STEP_M).ceil() as usize;
        let mut best = (target_down_m, at(target_down_m));
        for k in 1..=steps {
            let z = (target_down_m + k as f64 * STEP_M).min(from.z);
            let c = at(z);
            if c >= need {
                return Some(z);
            }
            if c > best.1 {
                best = (z, c);
            }
        }
        // The target itself has the most room: nothing to change.
        (best.0 != target_down_m).then_some(best.0)
    }

    /// Where a point of a run asked for at `p` is flown to: `None` when it keeps the body,
    /// `PLN_MARGIN` and the uncertainty's clearance ([`Self::wanted_extra_m`]) from every
    /// block, wall and zone (as a take-off's climb does, [`Self::climb_end_down_m`]); else the
    /// nearest point that does, looked for along the 26 grid directions out to that clearance
    /// (a goal 0.5 m under over_under's ceiling for the qball-x4's 0.35 m body, which the
    /// estimate's 0.1 m vertical error then overshot into). `None` too when there is no such
    /// point that near (the point is kept, and the route plans to it as it is).
    pub fn clear_spot(&self, p: &Vector3<f64>) -> Option<(Vector3<f64>, f64, f64)> {
        const STEP_M: f64 = 0.02;
        let need = self.keep_m();
        let here = self.clearance_m(p);
        if here >= need || here <= 0.0 {
            return None;
        }
        let dirs: Vec<Vector3<f64>> = (-1i32..=1)
            .flat_map(|x| (-1i32..=1).flat_map(move |y| (-1i32..=1).map(move |z| (x, y, z))))
            .filter(|&d| d != (0, 0, 0))
            .map(|(x, y, z)| Vector3::new(f64::from(x), f64::from(y), f64::from(z)).normalize())
            .collect();
        let steps = (need / STEP_M).ceil() as usize;
        for k in 1..=steps {
            let r = k as f64 * STEP_M;
            let best = dirs
                .iter()
                .map(|d| {
                    let q = p + d * r;
                    (q, self.clearance_m(&q))
                })
                .filter(|(_, c)| *c >= need)
                .fold(None, |b: Option<(Vector3<f64>, f64)>, x| match b {
                    Some(b) if b.1 >= x.1 => Some(b),
                    _ => Some(x),
                });
            if let Some((q, _)) = best {
                return Some((q, here, need));
            }
        }
        None
    }

    /// Distance from `p` to the nearest block, wall or zone, m (negative inside).
    fn clearance_m(&self, p: &Vector3<f64>) -> f64 {
        let zones = self
            .zones
            .iter()
            .map(|z| z.signed_distance_m(p))
            .fold(f64::INFINITY, f64::min);
        match &self.world {
            Some(w) => w.clearance(p).distance_m.min(zones),
            None => zones,
        }
    }

    /// The route from `from` through `run` (the run's points with their seqs and acceptance
    /// radii), flown by a follower with `guidance`.
    pub fn route(
        &self,
        from: Vector3<f64>,
        run: &[RoutePoint],
        guidance: &GuidanceParams,
    ) -> Result<Route, RouteError> {
        if run.is_empty() || !self.active() {
            return Ok(Route::straight(from, run));
        }
        // A point too close to an obstacle is flown to where it keeps the clearance.
        let mut moved = Vec::new();
        let run: Vec<RoutePoint> = run
            .iter()
            .map(|p| match self.clear_spot(&p.pos_ned_m) {
                Some((q, clearance_m, need_m)) => {
                    moved.push(MovedPoint {
                        seq: p.seq,
                        from_ned_m: p.pos_ned_m,
                        to_ned_m: q,
                        clearance_m,
                        need_m,
                    });
                    RoutePoint { pos_ned_m: q, ..*p }
                }
                None => *p,
            })
            .collect();
        let mut route = self.route_clear(from, &run, guidance)?;
        // Straight legs to a moved point are still not the run asked for.
        route.planned |= !moved.is_empty();
        route.moved = moved;
        Ok(route)
    }

    /// [`Self::route`] once every run point keeps its clearance.
    fn route_clear(
        &self,
        from: Vector3<f64>,
        run: &[RoutePoint],
        guidance: &GuidanceParams,
    ) -> Result<Route, RouteError> {
        let straight = || Route::straight(from, run);
        let polyline: Vec<Vector3<f64>> = std::iter::once(from)
            .chain(run.iter().map(|p| p.pos_ned_m))
            .collect();
        let widest = run
            .iter()
            .map(|p| p.acceptance_radius_m)
            .fold(0.0, f64::max);
        if self.world.is_none() && self.straight_is_clear(&polyline, widest + self.wanted_extra_m())
        {
            return Ok(straight());
        }
        // The tight grids first (the body and the margin, seed 2's inflation, and the
        // uncertainty's extra); where the path between their voxel centres passes too close for
        // the trajectory check, the wide ones. Where the spline is asked for, it is tried on
        // both before the straight legs and blends are (on the tight grid, then the wide): a
        // spline that clears on the wide grid beats legs on the tight one, and the legs' own
        // check (with its repair rounds) is paid for only when no spline clears.
        let tiers = self.tiers();
        let spline = GuidanceParams {
            trajectory: TrajectoryKind::Spline,
            ..*guidance
        };
        let smooth = self.params.smooth && guidance.trajectory == TrajectoryKind::MinJerk;
        let tight = self.legs_on(false, from, &polyline, &tiers)?;
        // The wide grid's legs, planned once, when first asked for.
        let wide = std::cell::OnceCell::new();
        let on_wide = |g: GuidanceParams| match wide
            .get_or_init(|| self.legs_on(true, from, &polyline, &tiers))
        {
            Ok(w) => self.finish(w, from, run, &polyline, g),
            Err(e) => Err(e.clone()),
        };
        if smooth {
            if let Ok(r) = self.finish(&tight, from, run, &polyline, spline) {
                return Ok(r);
            }
            if let Ok(r) = on_wide(spline) {
                return Ok(r);
            }
        }
        match self.finish(&tight, from, run, &polyline, *guidance) {
            Err(RouteError {
                error: PlanError::TrajectoryCollides { .. },
                ..
            }) => on_wide(*guidance),
            r => r,
        }
    }

    /// The legs of a run planned on the tight or the `wide` grids (with the extra clearance
    /// where there is room), joined into one dense path whose run points stay.
    fn legs_on(
        &self,
        wide: bool,
        from: Vector3<f64>,
        polyline: &[Vector3<f64>],
        tiers: &[u32],
    ) -> Result<LegPlan, RouteError> {
        let err = |leg, error| RouteError { leg, error };
        let planner = self.map_for(polyline, wide, 0).map_err(|e| err(0, e))?;
        // The wider grids that could be built (one that cannot is skipped: the margin's decides).
        let wider: Vec<(u32, Arc<Planner>)> = tiers
            .iter()
            .filter(|&&e| e > 0)
            .filter_map(|&e| self.map_for(polyline, wide, e).ok().map(|g| (e, g)))
            .collect();
        let mut dense = vec![from];
        let mut kept = vec![0usize];
        let mut owner: Vec<Option<usize>> = vec![None];
        let mut nodes = 0;
        let mut extra_kept = u32::MAX;
        for (k, w) in polyline.windows(2).enumerate() {
            let (mut leg, extra) = plan_leg(&planner, &wider, self.params.max_detour, w[0], w[1])
                .map_err(|e| err(k, e))?;
            if self.params.line_of_sight {
                // Line of sight on the exact map: the grid's is conservative by up to half a
                // voxel diagonal (more on the wide grid), and every point kept is a corner the
                // trajectory slows for.
                let need = self.inflation_m() + f64::from(extra) * EXTRA_STEP_M;
                let map = planner.map();
                let all: Vec<usize> = (0..leg.dense_ned_m.len()).collect();
                let kept = super::rdp::shortcut_visible(&leg.dense_ned_m, &all, |a, b| {
                    segment_clears(|q| map.clearance(q).distance_m, a, b, need)
                });
                if kept.len() < leg.waypoint_indices.len() {
                    leg.set_waypoints(kept);
                }
            }
            extra_kept = extra_kept.min(extra);
            nodes += leg.nodes_expanded;
            let base = dense.len() - 1;
            dense.extend(leg.dense_ned_m.iter().skip(1));
            owner.resize(dense.len(), None);
            kept.extend(leg.waypoint_indices.iter().skip(1).map(|i| base + i));
            owner[dense.len() - 1] = Some(k);
        }
        Ok(LegPlan {
            planner,
            dense,
            kept,
            owner,
            nodes,
            extra_kept,
        })
    }

    /// The route from planned legs, its trajectory (flown with `g`: the spline, or the
    /// caller's legs and blends) checked against the map and repaired.
    fn finish(
        &self,
        legs: &LegPlan,
        from: Vector3<f64>,
        run: &[RoutePoint],
        polyline: &[Vector3<f64>],
        g: GuidanceParams,
    ) -> Result<Route, RouteError> {
        let err = |leg, error| RouteError { leg, error };
        let LegPlan {
            planner,
            dense,
            kept,
            owner,
            nodes,
            extra_kept,
        } = legs;
        let corner = self.params.corner_radius_m;
        let sampler =
            FollowerReference::new(g, corner).map_err(|_| err(0, invalid_corner(corner)))?;
        let spline = g.trajectory == TrajectoryKind::Spline;
        // The spline leaves the legs: it must keep the whole margin the legs were planned with
        // (the grid's inflation), not only the half the legs' blends may use.
        let params = if spline {
            TrajectoryCheckParams {
                body_radius_m: self.inflation_m(),
                ..self.check_params()
            }
        } else {
            self.check_params()
        };
        let checked =
            check_trajectory(planner.map(), dense, kept, &sampler, &params).map_err(|e| {
                // Name the leg the contact is nearest to.
                let leg = match &e {
                    PlanError::TrajectoryCollides { at_ned_m, .. } => {
                        nearest_leg(polyline, at_ned_m)
                    }
                    _ => 0,
                };
                err(leg, e)
            })?;
        let points: Vec<RoutePoint> = checked
            .waypoint_indices
            .iter()
            .skip(1)
            .map(|&i| match owner[i] {
                Some(k) => RoutePoint {
                    acceptance_radius_m: run[k].acceptance_radius_m.min(corner),
                    ..run[k]
                },
                None => RoutePoint {
                    pos_ned_m: dense[i],
                    seq: None,
                    acceptance_radius_m: corner,
                },
            })
            .collect();
        let length_m = route_length_m(from, &points);
        Ok(Route {
            points,
            planned: true,
            nodes_expanded: *nodes,
            length_m,
            min_clearance_m: Some(checked.report.min_clearance_m),
            uncertainty_m: self.uncertainty_m,
            extra_clearance_m: f64::from(*extra_kept) * EXTRA_STEP_M,
            wanted_extra_m: self.wanted_extra_m(),
            spline,
            moved: Vec::new(),
        })
    }

    /// Where to land from `p` (NED): `p` itself when the column below it, down to the ground
    /// there (the floor, or the top of the block under it), clears every other obstacle by the
    /// inflation and the uncertainty's extra clearance (on a block's top, the centre that far
    /// inside its edge less the body); else the nearest point at `p`'s height, within
    /// [`LAND_SEARCH_M`], whose column clears and that a straight segment from `p` reaches with
    /// the inflation. The extra clearance is tried widest first, as a route's is, down to none
    /// (the x500 descending 0.51 m from over_under's last block, 0.04 m beyond its inflation,
    /// drifted 0.14 m into it). `None` without a world, or when there is no such point (then
    /// land where it is).
    pub fn landing_spot(&self, p: Vector3<f64>) -> Option<Vector3<f64>> {
        let map = self.world.as_ref()?;
        if !self.params.enabled {
            return None;
        }
        let step = self.params.resolution_m.clamp(0.05, 0.5);
        let clearance = |q: &Vector3<f64>| self.clearance_m(q);
        self.tiers().into_iter().find_map(|extra| {
            let extra = f64::from(extra) * EXTRA_STEP_M;
            if self.column_clears(map, &p, extra) {
                return Some(p);
            }
            // The move there may start closer than the inflation (it is already there), never
            // get closer than it starts.
            let move_need = self.inflation_m().min(self.clearance_m(&p));
            nearest_on_rings(&p, step, LAND_SEARCH_M, |c| {
                self.column_clears(map, c, extra) && segment_clears(clearance, &p, c, move_need)
            })
        })
    }

    /// The vertical column from `p` down to the ground below it clears every block but the one
    /// it ends on, the side walls and the zones by the inflation and `extra`; on a block's top,
    /// the centre is inside its edge by `PLN_MARGIN` and `extra`.
    fn column_clears(&self, map: &KnownMap, p: &Vector3<f64>, extra: f64) -> bool {
        let need = self.inflation_m() + extra;
        let b = &map.bounds;
        let inside = |q: &Vector3<f64>| {
            q.x - b.min_ned_m.x >= need
                && b.max_ned_m.x - q.x >= need
                && q.y - b.min_ned_m.y >= need
                && b.max_ned_m.y - q.y >= need
        };
        if !inside(p) {
            return false;
        }
        // The ground: the highest block top under p, else the floor.
        let (pad, ground) = ground_below(&map.blocks, p, 0.0, b.max_ned_m.z);
        if self.zones.iter().any(|z| z.signed_distance_m(p) < need) {
            return false;
        }
        // A block's top is landed on with the centre well inside its edge (the qball-x4
        // landing 0.08 m inside over_under's last low block drifted past the edge and came
        // down on it).
        if let Some(top) = pad.map(|i| &map.blocks[i]) {
            if (p.x - top.min_ned_m.x)
                .min(top.max_ned_m.x - p.x)
                .min(p.y - top.min_ned_m.y)
                .min(top.max_ned_m.y - p.y)
                < self.params.margin_m + extra
            {
                return false;
            }
        }
        let n = (((ground - p.z) / 0.05).ceil().max(1.0)) as usize;
        (0..=n).all(|k| {
            let q = Vector3::new(p.x, p.y, p.z + (ground - p.z) * k as f64 / n as f64);
            map.blocks
                .iter()
                .enumerate()
                .filter(|(i, _)| Some(*i) != pad)
                .all(|(_, blk)| blk.signed_distance_m(&q) >= need)
        })
    }

    /// Whether each leg of `polyline` (a mission's positions in order, from where it starts)
    /// has a way around the obstacles: the search only, for an upload's check. Returns the
    /// first leg (index of its end) that has none.
    pub fn check_legs(&self, polyline: &[Vector3<f64>]) -> Result<(), RouteError> {
        if polyline.len() < 2 || !self.active() {
            return Ok(());
        }
        if self.world.is_none() && self.straight_is_clear(polyline, 0.0) {
            return Ok(());
        }
        // Each item where the flight will fly it ([`Self::route`]): one closer to an obstacle
        // than the planner keeps is moved to where the clearance fits.
        let polyline: Vec<Vector3<f64>> = polyline
            .iter()
            .enumerate()
            .map(|(k, p)| match self.clear_spot(p) {
                Some((q, ..)) if k > 0 => q,
                _ => *p,
            })
            .collect();
        let planner = self
            .map_for(&polyline, false, 0)
            .map_err(|error| RouteError { leg: 0, error })?;
        for (k, w) in polyline.windows(2).enumerate() {
            if (w[1] - w[0]).norm() < 1e-9 {
                continue;
            }
            planner
                .plan(w[0], w[1])
                .map_err(|error| RouteError { leg: k, error })?;
        }
        Ok(())
    }
}

/// The leg from `a` to `b` on the widest of `wider` that has a way at most `detour` times as
/// long as `base`'s (with its extra clearance, in steps), else on `base` (extra 0; its error
/// is the leg's: whether a way exists is the margin's to say).
fn plan_leg(
    base: &Planner,
    wider: &[(u32, Arc<Planner>)],
    detour: f64,
    a: Vector3<f64>,
    b: Vector3<f64>,
) -> Result<(PlannedPath, u32), PlanError> {
    let narrow = base.plan(a, b)?;
    for (extra, grid) in wider {
        if let Some(p) = plan_entering(grid, base, a, b) {
            if p.length_m <= detour * narrow.length_m + 1e-9 {
                return Ok((p, *extra));
            }
        }
    }
    Ok((narrow, 0))
}

/// Every point of the segment from `a` to `b` is at least `need_m` from every obstacle, by
/// `clearance` (sphere tracing: a clearance is 1-Lipschitz, so a step by the clearance to
/// spare skips nothing).
pub(crate) fn segment_clears(
    clearance: impl Fn(&Vector3<f64>) -> f64,
    a: &Vector3<f64>,
    b: &Vector3<f64>,
    need_m: f64,
) -> bool {
    let d = b - a;
    let len = d.norm();
    let mut s = 0.0;
    loop {
        let p = if len > 0.0 { a + d * (s / len) } else { *a };
        let spare = clearance(&p) - need_m;
        if spare < 0.0 {
            return false;
        }
        if s >= len {
            return true;
        }
        s = (s + spare.max(1e-3)).min(len);
    }
}

/// The path from `a` to `b` on `wide`, where an end inside `wide`'s inflation is joined to
/// the nearest voxel free in `wide` by a straight segment free in `base`; `None` if there is
/// no such path.
fn plan_entering(
    wide: &Planner,
    base: &Planner,
    a: Vector3<f64>,
    b: Vector3<f64>,
) -> Option<PlannedPath> {
    let (a2, b2) = (portal(wide, base, a)?, portal(wide, base, b)?);
    let mut p = wide.plan(a2, b2).ok()?;
    p.join_ends((a2 != a).then_some(a), (b2 != b).then_some(b));
    Some(p)
}

/// `p` if it is free in `wide`'s grid, else the nearest centre of a voxel free there that a
/// straight segment free in `base`'s grid reaches; `None` if none within the difference of
/// their inflations (and a voxel).
fn portal(wide: &Planner, base: &Planner, p: Vector3<f64>) -> Option<Vector3<f64>> {
    let (g, b) = (wide.grid(), base.grid());
    if g.is_free_at(&p) {
        return Some(p);
    }
    // An end inside the base grid's inflation too (a take-off that drifted towards a wall) is
    // joined by a segment that gets no closer to anything than the end is (on the exact map).
    let inside = !b.is_free_at(&p);
    let start_clearance = base.map().clearance(&p).distance_m;
    if inside && start_clearance <= 0.0 {
        return None;
    }
    let leaves = base.leaves(&p, start_clearance);
    let joins = |c: &Vector3<f64>| {
        if inside {
            leaves(c)
        } else {
            b.segment_is_free(&p, c)
        }
    };
    let reach = (g.margin_m() - b.margin_m()).max(0.0) + 2.0 * g.resolution_m();
    super::nearest_free_centre(g, &p, reach, joins)
}

fn invalid_corner(v: f64) -> PlanError {
    PlanError::InvalidParameter {
        name: "PLN_ACC_RAD",
        value: v,
        expected: "finite and > 0",
    }
}

fn nearest_leg(polyline: &[Vector3<f64>], p: &Vector3<f64>) -> usize {
    polyline
        .windows(2)
        .enumerate()
        .map(|(k, w)| {
            let d = crate::navigation::track::Track::new(w[0], w[1]).distance_to_segment_m(p);
            (k, d)
        })
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .map_or(0, |(k, _)| k)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::navigation::guidance::TrajectoryKind;
    use crate::navigation::switching::WaypointSwitch;

    fn world(text: &str) -> World {
        World::parse(text, "test.json").unwrap()
    }

    /// A 10 x 10 x 3 m room with a wall across it (x 4..5, y 0..8), world = NED here.
    fn walled() -> World {
        world(
            r#"{"bounds": {"extents": [0, 10, 0, 10, 0, 3]},
                "blocks": [{"extents": [4, 5, 0, 8, 0, 3]}],
                "start": [1, 1, 1.5], "goal": [9, 1, 1.5]}"#,
        )
    }

    fn guidance(kind: TrajectoryKind) -> GuidanceParams {
        GuidanceParams {
            switching: WaypointSwitch::FlyBy,
            trajectory: kind,
            cruise_speed_mps: 2.0,
            ..GuidanceParams::default()
        }
    }

    fn point(n: f64, e: f64, d: f64, seq: u16) -> RoutePoint {
        RoutePoint {
            pos_ned_m: Vector3::new(n, e, d),
            seq: Some(seq),
            acceptance_radius_m: 1.0,
        }
    }

    #[test]
    fn a_leg_through_a_wall_goes_around_it_and_keeps_its_item_last() {
        let w = walled();
        let r = RoutePlanner::new(Some((&w, Vector3::zeros())), 0.1, RouteParams::default());
        // World (1,1,1.5) is NED (1,1,-1.5); the goal (9,1) is NED (1,9).
        let from = Vector3::new(1.0, 1.0, -1.5);
        for kind in [TrajectoryKind::ConstantVelocity, TrajectoryKind::MinJerk] {
            let route = r
                .route(from, &[point(1.0, 9.0, -1.5, 3)], &guidance(kind))
                .unwrap();
            assert!(route.planned);
            let last = route.points.last().unwrap();
            assert_eq!(last.seq, Some(3));
            assert_eq!(last.pos_ned_m, Vector3::new(1.0, 9.0, -1.5));
            assert!(
                last.acceptance_radius_m <= r.params().corner_radius_m,
                "radius capped to the corner radius"
            );
            assert!(route.points[..route.points.len() - 1]
                .iter()
                .all(|p| p.seq.is_none()));
            // Around the wall's open end (north of 8 m).
            assert!(
                route.points.iter().any(|p| p.pos_ned_m.x > 8.0),
                "{route:?}"
            );
            assert!(route.min_clearance_m.unwrap() >= 0.1 + 0.05);
            // Up past the wall's end and back: at least twice its 7 m from the start's row.
            assert!(route.length_m > 2.0 * 7.0, "{}", route.length_m);
        }
    }

    #[test]
    fn a_min_jerk_route_is_flown_as_the_spline_it_was_checked_as_unless_smoothing_is_off() {
        let w = walled();
        let mut r = RoutePlanner::new(Some((&w, Vector3::zeros())), 0.1, RouteParams::default());
        let from = Vector3::new(1.0, 1.0, -1.5);
        let to = [point(1.0, 9.0, -1.5, 3)];
        let spline = r
            .route(from, &to, &guidance(TrajectoryKind::MinJerk))
            .unwrap();
        assert!(spline.spline);
        // What the follower flies through the route's points clears the wall by the body and
        // half the margin, sampled densely here independently of the check's own samples.
        let g = spline.guidance(guidance(TrajectoryKind::MinJerk));
        assert_eq!(g.trajectory, TrajectoryKind::Spline);
        let line: Vec<Vector3<f64>> = std::iter::once(from)
            .chain(spline.points.iter().map(|p| p.pos_ned_m))
            .collect();
        let sampler = FollowerReference::new(g, r.params().corner_radius_m).unwrap();
        let map = r.world().unwrap();
        for p in super::super::TrajectorySampler::sample_positions(&sampler, &line, 0.01) {
            assert!(map.clearance(&p).distance_m >= 0.1 + 0.05 - 0.01, "{p}");
        }
        // Constant velocity is flown as it is; PLN_SMOOTH 0 keeps the legs and blends.
        let cv = r.route(from, &to, &guidance(TrajectoryKind::ConstantVelocity));
        let cv = cv
            .unwrap()
            .guidance(guidance(TrajectoryKind::ConstantVelocity));
        assert_eq!(cv.trajectory, TrajectoryKind::ConstantVelocity);
        r.set_params(RouteParams {
            smooth: false,
            ..RouteParams::default()
        });
        let legs = r
            .route(from, &to, &guidance(TrajectoryKind::MinJerk))
            .unwrap();
        assert!(!legs.spline);
        // Open space: nothing planned, the caller's trajectory.
        let open = r.route(
            from,
            &[point(1.0, 2.0, -1.5, 1)],
            &guidance(TrajectoryKind::MinJerk),
        );
        assert!(!open.unwrap().spline);
    }

    /// A take-off under a ceiling: the climb ends where the body, the margin and the
    /// uncertainty's clearance fit below it, and a target with room is left alone.
    #[test]
    fn a_climb_under_a_ceiling_ends_where_the_clearance_fits() {
        // A 3 m room; the vehicle stands on the floor at (5, 5).
        let w = world(r#"{"bounds": {"extents": [0, 10, 0, 10, 0, 3]}, "blocks": []}"#);
        let mut r = RoutePlanner::new(Some((&w, Vector3::zeros())), 0.37, RouteParams::default());
        let from = Vector3::new(5.0, 5.0, 0.0);
        // 2 m up: 1 m below the ceiling, room enough.
        assert_eq!(r.climb_end_down_m(&from, -2.0), None);
        // 2.8 m up: 0.2 m below it, less than the 0.37 m body and the 0.1 m margin.
        let z = r.climb_end_down_m(&from, -2.8).unwrap();
        assert!((-z - (3.0 - 0.47)).abs() <= 0.02 + 1e-9, "{z}");
        // With 0.08 m of position uncertainty (PLN_UNC_K 3: 0.2 m more), lower still.
        r.set_uncertainty(0.08);
        let z = r.climb_end_down_m(&from, -2.8).unwrap();
        assert!((-z - (3.0 - 0.67)).abs() <= 0.02 + 1e-9, "{z}");
        // A climb that starts above its target, or a room too low for the body: never above
        // where it started.
        assert_eq!(r.climb_end_down_m(&from, 0.5), None);
        let low = world(r#"{"bounds": {"extents": [0, 10, 0, 10, 0, 0.5]}, "blocks": []}"#);
        let r = RoutePlanner::new(Some((&low, Vector3::zeros())), 0.37, RouteParams::default());
        let z = r.climb_end_down_m(&from, -0.4).unwrap();
        assert!((-0.4..=0.0).contains(&z), "{z}");
    }

    /// A waypoint closer to the ceiling or a wall than the planner keeps is flown to the
    /// nearest point that keeps it, and the route says so; one with room is left alone.
    #[test]
    fn a_waypoint_too_close_to_an_obstacle_is_flown_where_the_clearance_fits() {
        let w = walled();
        let mut r = RoutePlanner::new(Some((&w, Vector3::zeros())), 0.37, RouteParams::default());
        let from = Vector3::new(1.0, 1.0, -1.5);
        let g = guidance(TrajectoryKind::MinJerk);
        // 0.3 m under the 3 m ceiling, beyond the wall: the body and margin want 0.47 m.
        let to = [point(1.0, 9.0, -2.7, 3)];
        for (uncertainty, need) in [(0.0, 0.47), (0.08, 0.67)] {
            r.set_uncertainty(uncertainty);
            let route = r.route(from, &to, &g).unwrap();
            let m = route.moved.first().expect("moved");
            assert_eq!((route.moved.len(), m.seq), (1, Some(3)));
            let last = route.points.last().unwrap();
            assert_eq!((last.seq, last.pos_ned_m), (Some(3), m.to_ned_m));
            assert!(
                (m.clearance_m - 0.3).abs() < 1e-9 && (m.need_m - need).abs() < 1e-6,
                "{m:?}"
            );
            // Straight down, no farther than it must (a 2 cm step).
            let d = m.to_ned_m - m.from_ned_m;
            assert!(d.xy().norm() < 1e-9, "{d}");
            assert!((d.z - (need - 0.3)).abs() <= 0.02 + 1e-9, "{d}");
        }
        // In a corner under the ceiling (0.2 m from the east wall too): away from both.
        r.set_uncertainty(0.0);
        let route = r.route(from, &[point(1.0, 9.8, -2.7, 4)], &g).unwrap();
        let to = route.points.last().unwrap().pos_ned_m;
        assert!(r.clearance_m(&to) >= 0.47 - 1e-9, "{to}");
        assert!(to.y < 9.8 && to.z > -2.7, "{to}");
        // The upload's check agrees: 0.25 m under the ceiling, inside the 0.47 m inflation,
        // is accepted (flown lower); inside the wall is not.
        assert!(r.check_legs(&[from, Vector3::new(1.0, 9.0, -2.75)]).is_ok());
        assert!(r.check_legs(&[from, Vector3::new(4.0, 4.5, -1.5)]).is_err());
        // With room: where it was asked for.
        let route = r.route(from, &[point(1.0, 9.0, -1.5, 3)], &g).unwrap();
        assert!(route.moved.is_empty());
        assert_eq!(
            route.points.last().unwrap().pos_ned_m,
            Vector3::new(1.0, 9.0, -1.5)
        );
    }

    #[test]
    fn position_uncertainty_buys_clearance_where_there_is_room() {
        let w = walled();
        let mut r = RoutePlanner::new(Some((&w, Vector3::zeros())), 0.1, RouteParams::default());
        let from = Vector3::new(1.0, 1.0, -1.5);
        let to = [point(1.0, 9.0, -1.5, 3)];
        let g = guidance(TrajectoryKind::MinJerk);
        let calm = r.route(from, &to, &g).unwrap();
        assert_eq!((calm.extra_clearance_m, calm.wanted_extra_m), (0.0, 0.0));
        // 0.1 m of uncertainty, PLN_UNC_K 3: 0.3 m more, and the wall's open end (2 m) has room.
        r.set_uncertainty(0.1);
        let wary = r.route(from, &to, &g).unwrap();
        assert!((wary.wanted_extra_m - 0.3).abs() < 1e-9, "{wary:?}");
        assert_eq!(wary.extra_clearance_m, wary.wanted_extra_m);
        let (c0, c1) = (calm.min_clearance_m.unwrap(), wary.min_clearance_m.unwrap());
        assert!(c1 >= 0.1 + 0.3 && c1 > c0 + 0.15, "calm {c0}, wary {c1}");
        assert_eq!(wary.points.last().unwrap().seq, Some(3));
        // PLN_UNC_K 0: the margin alone, as in still air on truth.
        r.set_params(RouteParams {
            uncertainty_gain: 0.0,
            ..RouteParams::default()
        });
        assert_eq!(r.route(from, &to, &g).unwrap().points, calm.points);
    }

    /// A wall across a 10 x `len` m room with a 0.6 m slot at 5..5.6 m north, open beyond
    /// `wall_to` m north.
    fn slotted(len: f64, wall_to: f64) -> World {
        world(&format!(
            r#"{{"bounds": {{"extents": [0, 10, 0, {len}, 0, 3]}},
                "blocks": [{{"extents": [4, 5, 0, 5, 0, 3]}}, {{"extents": [4, 5, 5.6, {wall_to}, 0, 3]}}]}}"#
        ))
    }

    #[test]
    fn a_slot_narrower_than_the_uncertainty_asks_is_flown_with_the_margin_alone() {
        // World (1, 5.3) to (9, 5.3) through the slot: NED north 5.3, east 1 -> 9.
        let from = Vector3::new(5.3, 1.0, -1.5);
        let to = [point(5.3, 9.0, -1.5, 2)];
        let g = guidance(TrajectoryKind::MinJerk);
        // No other way: the slot, with what the margin allows.
        let w = slotted(10.0, 10.0);
        let mut r = RoutePlanner::new(Some((&w, Vector3::zeros())), 0.1, RouteParams::default());
        r.set_uncertainty(0.1);
        let route = r.route(from, &to, &g).unwrap();
        assert_eq!(route.extra_clearance_m, 0.0);
        assert!((route.wanted_extra_m - 0.3).abs() < 1e-9);
        assert!(route.length_m < 9.0, "through the slot: {}", route.length_m);
        // A wide way round the wall's end, three times as long: not taken for the clearance
        // (PLN_UNC_DETOUR 1.3) unless the user allows the detour.
        let w = slotted(20.0, 15.0);
        let mut r = RoutePlanner::new(Some((&w, Vector3::zeros())), 0.1, RouteParams::default());
        r.set_uncertainty(0.1);
        let short = r.route(from, &to, &g).unwrap();
        assert!(
            short.length_m < 9.0 && short.extra_clearance_m == 0.0,
            "{short:?}"
        );
        r.set_params(RouteParams {
            max_detour: 10.0,
            ..RouteParams::default()
        });
        let round = r.route(from, &to, &g).unwrap();
        assert!(round.length_m > 20.0, "{}", round.length_m);
        assert!((round.extra_clearance_m - 0.3).abs() < 1e-9, "{round:?}");
        assert!(round.points.iter().any(|p| p.pos_ned_m.x > 15.0));
    }

    #[test]
    fn a_landing_beside_a_block_moves_to_the_nearest_clear_column() {
        // A low block 4..6 m east and north, 1 m high, in a 10 x 10 x 3 m room.
        let w = world(
            r#"{"bounds": {"extents": [0, 10, 0, 10, 0, 3]},
                "blocks": [{"extents": [4, 6, 4, 6, 0, 1]}]}"#,
        );
        let r = RoutePlanner::new(Some((&w, Vector3::zeros())), 0.1, RouteParams::default());
        // In the open, and over the block's top (it lands on the top): where it is.
        for p in [Vector3::new(2.0, 2.0, -2.0), Vector3::new(5.0, 5.0, -2.0)] {
            assert_eq!(r.landing_spot(p), Some(p));
        }
        // 5 cm beside the block's east face: the descent would graze it.
        let p = Vector3::new(5.0, 6.05, -2.0);
        let spot = r.landing_spot(p).unwrap();
        assert_ne!(spot, p);
        assert_eq!(spot.z, p.z, "moves at its height");
        assert!((spot - p).norm() <= 0.25, "the nearest: {spot}");
        // On the top, the centre is inside its edge by the margin (0.1 m).
        let fits = |spot: Vector3<f64>| {
            let over_top = (4.1..=5.9).contains(&spot.x) && (4.1..=5.9).contains(&spot.y);
            let beside = w.blocks[0]
                .aabb
                .signed_distance_m(&Vector3::new(spot.x, spot.y, -0.5));
            over_top || beside >= 0.2
        };
        assert!(fits(spot), "{spot}");
        // 5 cm inside the top's edge: a drift would bring it down on the edge.
        let p = Vector3::new(5.0, 5.95, -2.0);
        let spot = r.landing_spot(p).unwrap();
        assert_ne!(spot, p);
        assert!(fits(spot), "{spot}");
        // 0.5 m beside it: clear by the inflation; with 0.2 m of position uncertainty
        // (PLN_UNC_K 3: 0.6 m more) farther away, where the whole clearance fits.
        let p = Vector3::new(5.0, 6.5, -2.0);
        assert_eq!(r.landing_spot(p), Some(p));
        let mut wary = r.clone();
        wary.set_uncertainty(0.2);
        let spot = wary.landing_spot(p).unwrap();
        let beside = w.blocks[0]
            .aabb
            .signed_distance_m(&Vector3::new(spot.x, spot.y, -0.5));
        assert!(beside >= 0.8 - 1e-6, "{spot}: {beside}");
        // 5 cm from a wall of the room: away from it.
        let spot = r.landing_spot(Vector3::new(9.95, 2.0, -2.0)).unwrap();
        assert!(spot.x <= 10.0 - 0.2 + 1e-9, "{spot}");
        // Without a world there is nothing to look at.
        assert_eq!(
            RoutePlanner::new(None, 0.1, RouteParams::default()).landing_spot(p),
            None
        );
    }

    #[test]
    fn a_clear_leg_without_a_world_is_left_as_it_was() {
        let r = RoutePlanner::new(None, 0.37, RouteParams::default());
        let run = [point(30.0, 0.0, -10.0, 1), point(30.0, 30.0, -10.0, 2)];
        let route = r
            .route(Vector3::zeros(), &run, &guidance(TrajectoryKind::MinJerk))
            .unwrap();
        assert!(!route.planned);
        assert_eq!(route.points, run);
    }

    fn circle_zone(n: f64, e: f64, radius_m: f64) -> Prism {
        Prism {
            footprint: Footprint::Circle {
                center_ne_m: Vector2::new(n, e),
                radius_m,
            },
            top_down_m: f64::NEG_INFINITY,
            bottom_down_m: f64::INFINITY,
        }
    }

    #[test]
    fn an_exclusion_zone_across_a_leg_is_flown_around_and_one_far_away_changes_nothing() {
        let mut r = RoutePlanner::new(None, 0.37, RouteParams::default());
        let run = [point(60.0, 0.0, -10.0, 1)];
        let g = guidance(TrajectoryKind::MinJerk);
        r.set_zones(vec![circle_zone(200.0, 200.0, 10.0)]);
        assert!(!r.route(Vector3::zeros(), &run, &g).unwrap().planned);
        r.set_zones(vec![circle_zone(30.0, 0.0, 8.0)]);
        let route = r.route(Vector3::zeros(), &run, &g).unwrap();
        assert!(route.planned);
        // Every point of the flown reference stays out of the zone (plus the body).
        let pts: Vec<Vector3<f64>> = std::iter::once(Vector3::zeros())
            .chain(route.points.iter().map(|p| p.pos_ned_m))
            .collect();
        for w in pts.windows(2) {
            for s in 0..=100 {
                let p = w[0] + (w[1] - w[0]) * (f64::from(s) / 100.0);
                assert!(r.zones()[0].signed_distance_m(&p) > 0.37, "{p:?}");
            }
        }
        assert_eq!(route.points.last().unwrap().seq, Some(1));
    }

    #[test]
    fn a_zone_wider_than_the_run_grids_room_is_still_flown_around() {
        // 15 m either side of the leg: more than the room around the legs alone, and a second
        // zone beside it that reaches into the grid only once the first is taken in.
        let mut r = RoutePlanner::new(None, 0.37, RouteParams::default());
        r.set_zones(vec![
            circle_zone(25.0, 0.0, 15.0),
            circle_zone(25.0, -30.0, 12.0),
        ]);
        let (a, b) = (Vector3::new(0.0, 0.0, -5.0), Vector3::new(50.0, 0.0, -5.0));
        assert!(r.check_legs(&[a, b]).is_ok());
        let route = r
            .route(
                a,
                &[point(50.0, 0.0, -5.0, 1)],
                &guidance(TrajectoryKind::MinJerk),
            )
            .unwrap();
        assert!(route.planned);
        let pts: Vec<Vector3<f64>> = std::iter::once(a)
            .chain(route.points.iter().map(|p| p.pos_ned_m))
            .collect();
        for w in pts.windows(2) {
            for s in 0..=100 {
                let p = w[0] + (w[1] - w[0]) * (f64::from(s) / 100.0);
                for z in r.zones() {
                    assert!(z.signed_distance_m(&p) > 0.37, "{p:?}");
                }
            }
        }
    }

    #[test]
    fn a_leg_into_a_closed_room_is_refused_naming_the_leg() {
        // A box around the goal: no way in.
        let w = world(
            r#"{"bounds": {"extents": [0, 10, 0, 10, 0, 3]},
                "blocks": [{"extents": [6, 10, 6, 6.2, 0, 3]}, {"extents": [6, 6.2, 6, 10, 0, 3]}]}"#,
        );
        let r = RoutePlanner::new(Some((&w, Vector3::zeros())), 0.1, RouteParams::default());
        let a = Vector3::new(1.0, 1.0, -1.5);
        let b = Vector3::new(3.0, 3.0, -1.5);
        let inside = Vector3::new(8.0, 8.0, -1.5);
        assert!(r.check_legs(&[a, b]).is_ok());
        let e = r.check_legs(&[a, b, inside]).unwrap_err();
        assert_eq!(e.leg, 1);
        assert!(matches!(e.error, PlanError::NoPath { .. }), "{e}");
        let e = r
            .route(
                a,
                &[point(8.0, 8.0, -1.5, 4)],
                &guidance(TrajectoryKind::MinJerk),
            )
            .unwrap_err();
        assert_eq!(e.leg, 0);
    }

    #[test]
    fn a_world_placed_away_from_the_origin_is_shifted() {
        let w = walled();
        let origin = Vector3::new(100.0, -50.0, 2.0);
        let r = RoutePlanner::new(Some((&w, origin)), 0.1, RouteParams::default());
        let from = origin + Vector3::new(1.0, 1.0, -1.5);
        let route = r
            .route(
                from,
                &[RoutePoint {
                    pos_ned_m: origin + Vector3::new(1.0, 9.0, -1.5),
                    seq: Some(1),
                    acceptance_radius_m: 0.2,
                }],
                &guidance(TrajectoryKind::ConstantVelocity),
            )
            .unwrap();
        assert!(route.points.iter().any(|p| p.pos_ned_m.x - origin.x > 8.0));
    }

    #[test]
    fn planning_off_flies_the_straight_legs() {
        let w = walled();
        let params = RouteParams {
            enabled: false,
            ..RouteParams::default()
        };
        let r = RoutePlanner::new(Some((&w, Vector3::zeros())), 0.1, params);
        let run = [point(1.0, 9.0, -1.5, 1)];
        let route = r
            .route(
                Vector3::new(1.0, 1.0, -1.5),
                &run,
                &guidance(TrajectoryKind::MinJerk),
            )
            .unwrap();
        assert!(!route.planned);
    }
}
