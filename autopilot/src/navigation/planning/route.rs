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
//! * **Without a world:** each run gets a grid of its own around its legs and the zones near
//!   them, coarsened if needed so it stays small.
//!
//! Pure: positions in, waypoints out (NED from the local origin, m). The caller measures how
//! long planning took.

use std::borrow::Cow;

use link::geo::LocalFrame;
use link::param::{choice, flag, real, ParamSpec};
use missions::fence::Geofence;
use missions::item::{FenceItem, FenceZone, LatLon};
use missions::world::{Aabb, World};
use nalgebra::{Vector2, Vector3};
use serde::Serialize;

use super::{
    check_trajectory, polyline_length_m, Algorithm, FollowerReference, Footprint, KnownMap,
    PlanError, PlanParams, Planner, Prism, TrajectoryCheckParams,
};
use crate::navigation::guidance::GuidanceParams;

/// At most this many voxels in a grid built for one run (without a world); the resolution is
/// coarsened to fit.
const RUN_GRID_VOXELS: f64 = 2.0e6;
/// Room around a run's legs in its own grid, m.
const RUN_GRID_PAD_M: f64 = 10.0;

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
        }
    }
}

impl RouteParams {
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
    ];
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
    /// The world (and the zones) on a grid, built when either changes: inflated by the body
    /// and the margin, and by half a voxel diagonal more (see [`RoutePlanner::route`]).
    planner: Option<[Result<Planner, PlanError>; 2]>,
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
            planner: None,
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

    fn inflation_m(&self) -> f64 {
        self.body_radius_m + self.params.margin_m
    }

    /// The inflation of the `wide` grid: the paths between its free voxel centres clear the
    /// trajectory check's requirement (they pass at most half a voxel diagonal closer).
    fn inflation_for(&self, wide: bool, resolution_m: f64) -> f64 {
        if wide {
            self.check_params().required_clearance_m() + 0.5 * 3f64.sqrt() * resolution_m
        } else {
            self.inflation_m()
        }
    }

    fn plan_params(&self, resolution_m: f64, wide: bool) -> PlanParams {
        PlanParams {
            resolution_m,
            margin_m: self
                .inflation_for(wide, resolution_m)
                .max(self.inflation_m()),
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

    fn rebuild(&mut self) {
        self.planner = self.world.as_ref().map(|w| {
            [false, true].map(|wide| {
                let map = w.clone().with_prisms(self.zones.clone())?;
                Planner::new(map, self.plan_params(self.params.resolution_m, wide))
            })
        });
    }

    /// The exact map a run is checked against: the world with the zones, or the zones in a
    /// box around `points`.
    fn map_for(&self, points: &[Vector3<f64>], wide: bool) -> Result<Cow<'_, Planner>, PlanError> {
        if let Some(p) = &self.planner {
            return p[usize::from(wide)]
                .as_ref()
                .map(Cow::Borrowed)
                .map_err(Clone::clone);
        }
        let (mut lo, mut hi) = (points[0], points[0]);
        for p in points {
            lo = lo.inf(p);
            hi = hi.sup(p);
        }
        let pad = Vector3::new(RUN_GRID_PAD_M, RUN_GRID_PAD_M, 3.0);
        let bounds = Aabb {
            min_ned_m: lo - pad,
            max_ned_m: hi + pad,
        };
        let size = bounds.size_m();
        let volume = size.x * size.y * size.z;
        let resolution = self
            .params
            .resolution_m
            .max((volume / RUN_GRID_VOXELS).cbrt());
        let map = KnownMap::empty(bounds).with_prisms(self.zones.clone())?;
        Planner::new(map, self.plan_params(resolution, wide)).map(Cow::Owned)
    }

    /// Whether the straight legs through `points` clear every obstacle by the inflation plus
    /// `corner_m` (how far a fly-by corner may leave the polyline).
    fn straight_is_clear(&self, points: &[Vector3<f64>], corner_m: f64) -> bool {
        let need = self.inflation_m() + corner_m;
        let clearance = |p: &Vector3<f64>| -> f64 {
            let zones = self
                .zones
                .iter()
                .map(|z| z.signed_distance_m(p))
                .fold(f64::INFINITY, f64::min);
            match &self.world {
                Some(w) => w.clearance(p).distance_m.min(zones),
                None => zones,
            }
        };
        points.windows(2).all(|w| {
            let (a, b) = (w[0], w[1]);
            let n = ((b - a).norm() / 0.05).ceil().max(1.0) as usize;
            (0..=n).all(|s| clearance(&(a + (b - a) * (s as f64 / n as f64))) >= need)
        })
    }

    /// The route from `from` through `run` (the run's points with their seqs and acceptance
    /// radii), flown by a follower with `guidance`.
    pub fn route(
        &self,
        from: Vector3<f64>,
        run: &[RoutePoint],
        guidance: &GuidanceParams,
    ) -> Result<Route, RouteError> {
        let straight = || Route::straight(from, run);
        if run.is_empty() || !self.active() {
            return Ok(straight());
        }
        let polyline: Vec<Vector3<f64>> = std::iter::once(from)
            .chain(run.iter().map(|p| p.pos_ned_m))
            .collect();
        let widest = run
            .iter()
            .map(|p| p.acceptance_radius_m)
            .fold(0.0, f64::max);
        if self.world.is_none() && self.straight_is_clear(&polyline, widest) {
            return Ok(straight());
        }
        // The tight grid first (the body and the margin, seed 2's inflation); where the path
        // between its voxel centres passes too close for the trajectory check, the wide one.
        match self.route_on(false, from, run, &polyline, guidance) {
            Err(RouteError {
                error: PlanError::TrajectoryCollides { .. },
                ..
            }) => self.route_on(true, from, run, &polyline, guidance),
            r => r,
        }
    }

    fn route_on(
        &self,
        wide: bool,
        from: Vector3<f64>,
        run: &[RoutePoint],
        polyline: &[Vector3<f64>],
        guidance: &GuidanceParams,
    ) -> Result<Route, RouteError> {
        let err = |leg, error| RouteError { leg, error };
        let planner = self.map_for(polyline, wide).map_err(|e| err(0, e))?;
        // Each leg planned; the legs joined into one dense path whose run points stay.
        let mut dense = vec![from];
        let mut kept = vec![0usize];
        let mut owner: Vec<Option<usize>> = vec![None];
        let mut nodes = 0;
        for (k, w) in polyline.windows(2).enumerate() {
            let leg = planner.plan(w[0], w[1]).map_err(|e| err(k, e))?;
            nodes += leg.nodes_expanded;
            let base = dense.len() - 1;
            dense.extend(leg.dense_ned_m.iter().skip(1));
            owner.resize(dense.len(), None);
            kept.extend(leg.waypoint_indices.iter().skip(1).map(|i| base + i));
            owner[dense.len() - 1] = Some(k);
        }
        let corner = self.params.corner_radius_m;
        let sampler = FollowerReference::new(*guidance, corner)
            .map_err(|_| err(0, invalid_corner(corner)))?;
        let checked =
            check_trajectory(planner.map(), &dense, &kept, &sampler, &self.check_params())
                .map_err(|e| {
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
            nodes_expanded: nodes,
            length_m,
            min_clearance_m: Some(checked.report.min_clearance_m),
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
        let planner = self
            .map_for(polyline, false)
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
