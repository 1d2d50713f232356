//! Global planning on a known map (seed 2 section III and VIII): occupancy voxel grid inflated
//! by a margin, 26-connected A* (or Dijkstra), Ramer-Douglas-Peucker sparsification that never
//! simplifies through an obstacle, and a check of the flown trajectory against the map that puts
//! path points back where a corner is cut.
//!
//! Pure functions and structs: maps, positions and parameters in, paths out; no clock, no I/O
//! (the caller measures how long planning took).
//!
//! ```text
//! let map = KnownMap::from_world(&world).with_prisms(fence_zones)?;      // NED, m
//! let planner = Planner::new(map, PlanParams::default())?;               // builds the grid
//! let path = planner.plan(from_ned_m, to_ned_m)?;                        // A* + RDP
//! let path = planner.plan_checked(from_ned_m, to_ned_m,                  // + trajectory check
//!     &FollowerReference::new(guidance_params, acceptance_radius_m)?,
//!     &TrajectoryCheckParams { body_radius_m, ..Default::default() })?;
//! path.waypoints_ned_m  // the legs to fly, start first
//! ```
//!
//! * [`obstacles`]: [`KnownMap`] (a world's blocks and walls, plus vertical [`Prism`]s for fence
//!   exclusion zones) and its exact signed clearance.
//! * [`grid`]: [`OccupancyGrid`], the inflated bitset.
//! * [`search`]: A* / Dijkstra on the grid.
//! * [`rdp`]: RDP, plain and collision-aware.
//! * [`check`]: sampling the trajectory a follower flies and repairing it.
//!
//! Frames and units: the local NED frame of the autopilot (a world is placed at home, see
//! [`missions::world`]), metres. The path starts exactly at `from` and ends exactly at `to`;
//! the points between are voxel centres.

pub mod check;
pub mod explore;
pub mod grid;
pub mod obstacles;
pub mod rdp;
pub mod route;
pub mod search;

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};
use thiserror::Error;

pub use check::{
    check_trajectory, CheckedTrajectory, FollowerReference, StraightLegs, TrajectoryCheckParams,
    TrajectoryReport, TrajectorySampler,
};
pub use grid::{OccupancyGrid, Voxel};
pub use obstacles::{Footprint, KnownMap, MapClearance, ObstacleClearance, ObstacleId, Prism};
pub use search::{search, Algorithm, SearchPath};

/// Why no plan came out.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum PlanError {
    #[error("planning parameter {name} = {value} is out of range ({expected})")]
    InvalidParameter {
        name: &'static str,
        value: f64,
        expected: &'static str,
    },
    #[error("obstacle zone {index}: {reason}")]
    InvalidObstacle { index: usize, reason: &'static str },
    #[error("the grid would have {voxels} voxels (at most {limit}); use a coarser resolution")]
    GridTooLarge { voxels: f64, limit: usize },
    #[error(
        "the grid was built at {grid_resolution_m} m / margin {grid_margin_m} m, the parameters \
         ask for {resolution_m} m / {margin_m} m"
    )]
    GridMismatch {
        grid_resolution_m: f64,
        grid_margin_m: f64,
        resolution_m: f64,
        margin_m: f64,
    },
    #[error("the {what} ({}, {}, {}) NED is outside the map", pos_ned_m.x, pos_ned_m.y, pos_ned_m.z)]
    Outside {
        what: &'static str,
        pos_ned_m: Vector3<f64>,
    },
    #[error(
        "the {what} ({}, {}, {}) NED is within the margin of an obstacle{}",
        pos_ned_m.x, pos_ned_m.y, pos_ned_m.z,
        nearest.map_or(String::new(), |c| format!(" ({} at {:.3} m)", c.obstacle, c.distance_m))
    )]
    Blocked {
        what: &'static str,
        pos_ned_m: Vector3<f64>,
        /// The nearest obstacle, when the exact map is known.
        nearest: Option<MapClearance>,
    },
    #[error("the {what} voxel {voxel:?} is occupied")]
    VoxelOccupied { what: &'static str, voxel: Voxel },
    #[error("no path exists (searched {nodes_expanded} voxels)")]
    NoPath { nodes_expanded: usize },
    #[error(
        "the trajectory comes within {clearance_m:.3} m of an obstacle at ({}, {}, {}) NED \
         (needs {required_m:.3} m) after {rounds} rounds",
        at_ned_m.x, at_ned_m.y, at_ned_m.z
    )]
    TrajectoryCollides {
        at_ned_m: Vector3<f64>,
        clearance_m: f64,
        required_m: f64,
        rounds: usize,
    },
}

/// Planning parameters (seed 2's constant-velocity values as defaults; its minimum-jerk flights
/// used 0.2 m voxels, a 0.5-0.57 m margin and epsilon 0.05 m).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlanParams {
    /// Voxel edge, m (seed 2: 0.25).
    pub resolution_m: f64,
    /// Obstacle inflation, m: the vehicle's radius plus a safety margin (seed 2: 0.2).
    pub margin_m: f64,
    /// RDP tolerance, m (seed 2: 0.1).
    pub rdp_epsilon_m: f64,
    pub algorithm: Algorithm,
    /// After RDP, join waypoints that see each other through free voxels
    /// ([`rdp::shortcut_visible`]); off reproduces seed 2's pipeline.
    pub line_of_sight: bool,
}

impl Default for PlanParams {
    fn default() -> Self {
        Self {
            resolution_m: 0.25,
            margin_m: 0.2,
            rdp_epsilon_m: 0.1,
            algorithm: Algorithm::AStar,
            line_of_sight: true,
        }
    }
}

impl PlanParams {
    pub fn validate(&self) -> Result<(), PlanError> {
        let checks = [
            (
                "resolution_m",
                self.resolution_m,
                self.resolution_m > 0.0,
                "finite and > 0",
            ),
            (
                "margin_m",
                self.margin_m,
                self.margin_m >= 0.0,
                "finite and >= 0",
            ),
            (
                "rdp_epsilon_m",
                self.rdp_epsilon_m,
                self.rdp_epsilon_m >= 0.0,
                "finite and >= 0",
            ),
        ];
        for (name, value, ok, expected) in checks {
            if !(value.is_finite() && ok) {
                return Err(PlanError::InvalidParameter {
                    name,
                    value,
                    expected,
                });
            }
        }
        Ok(())
    }
}

/// A planned path (NED, m).
#[derive(Debug, Clone, PartialEq)]
pub struct PlannedPath {
    pub algorithm: Algorithm,
    /// The search's path: `from`, the centres of the voxels between, `to`.
    pub dense_ned_m: Vec<Vector3<f64>>,
    /// Which dense points are waypoints (increasing; first and last always).
    pub waypoint_indices: Vec<usize>,
    /// The waypoints to fly, `from` first, `to` last.
    pub waypoints_ned_m: Vec<Vector3<f64>>,
    /// Length of the waypoint polyline, m.
    pub length_m: f64,
    /// Length of the dense polyline, m.
    pub dense_length_m: f64,
    /// The search's cost between voxel centres, m (what A* minimised).
    pub search_cost_m: f64,
    pub nodes_expanded: usize,
    /// Set by [`Planner::plan_checked`].
    pub trajectory: Option<TrajectoryReport>,
}

pub(crate) fn polyline_length_m(points: &[Vector3<f64>]) -> f64 {
    points.windows(2).map(|w| (w[1] - w[0]).norm()).sum()
}

impl PlannedPath {
    fn set_waypoints(&mut self, indices: Vec<usize>) {
        self.waypoints_ned_m = indices.iter().map(|&i| self.dense_ned_m[i]).collect();
        self.length_m = polyline_length_m(&self.waypoints_ned_m);
        self.waypoint_indices = indices;
    }

    /// The path led in from `start` and out to `end` (each a waypoint of its own) where they
    /// are given: a search that began or ended at a voxel beside the real end.
    pub(crate) fn join_ends(&mut self, start: Option<Vector3<f64>>, end: Option<Vector3<f64>>) {
        let mut kept = std::mem::take(&mut self.waypoint_indices);
        if let Some(a) = start {
            self.dense_ned_m.insert(0, a);
            kept = std::iter::once(0)
                .chain(kept.iter().map(|i| i + 1))
                .collect();
        }
        if let Some(b) = end {
            self.dense_ned_m.push(b);
            kept.push(self.dense_ned_m.len() - 1);
        }
        self.dense_length_m = polyline_length_m(&self.dense_ned_m);
        self.set_waypoints(kept);
    }
}

/// Plans from `from` to `to` on `grid` (built at `params`' resolution and margin): search, then
/// collision-aware RDP, then (if `line_of_sight`) the line-of-sight shortcut.
///
/// A start in an occupied voxel next to a free one (a vehicle that drifted, or stopped a few
/// millimetres past a voxel face, into the inflation) is searched from that free neighbour,
/// the one whose centre is nearest: the path's first hop leads out of the margin. A goal must
/// be in a free voxel.
pub fn plan(
    grid: &OccupancyGrid,
    from_ned_m: Vector3<f64>,
    to_ned_m: Vector3<f64>,
    params: &PlanParams,
) -> Result<PlannedPath, PlanError> {
    params.validate()?;
    if grid.resolution_m() != params.resolution_m || grid.margin_m() != params.margin_m {
        return Err(PlanError::GridMismatch {
            grid_resolution_m: grid.resolution_m(),
            grid_margin_m: grid.margin_m(),
            resolution_m: params.resolution_m,
            margin_m: params.margin_m,
        });
    }
    let mut ends = [[0usize; 3]; 2];
    for (slot, (what, p)) in ends
        .iter_mut()
        .zip([("start", from_ned_m), ("goal", to_ned_m)])
    {
        let v = grid
            .voxel_of(&p)
            .ok_or(PlanError::Outside { what, pos_ned_m: p })?;
        let free = if !grid.is_occupied(v) {
            Some(v)
        } else if what == "start" {
            grid.nearest_free_neighbour(v, &p)
        } else {
            None
        };
        *slot = free.ok_or(PlanError::Blocked {
            what,
            pos_ned_m: p,
            nearest: None,
        })?;
    }
    let escaped = grid.voxel_of(&from_ned_m) != Some(ends[0]);
    let found = search(grid, ends[0], ends[1], params.algorithm)?;
    let n = found.voxels.len();
    let dense_ned_m: Vec<Vector3<f64>> = std::iter::once(from_ned_m)
        .chain(escaped.then(|| grid.center_ned_m(ends[0])))
        .chain(
            found
                .voxels
                .iter()
                .take(n.saturating_sub(1))
                .skip(1)
                .map(|&v| grid.center_ned_m(v)),
        )
        .chain(std::iter::once(to_ned_m))
        .collect();
    let free = |a: &Vector3<f64>, b: &Vector3<f64>| grid.segment_is_free(a, b);
    let mut kept = rdp::rdp_collision_free(&dense_ned_m, params.rdp_epsilon_m, free);
    if params.line_of_sight {
        kept = rdp::shortcut_visible(&dense_ned_m, &kept, free);
    }
    let mut path = PlannedPath {
        algorithm: params.algorithm,
        dense_length_m: polyline_length_m(&dense_ned_m),
        dense_ned_m,
        waypoint_indices: Vec::new(),
        waypoints_ned_m: Vec::new(),
        length_m: 0.0,
        search_cost_m: found.cost_m,
        nodes_expanded: found.nodes_expanded,
        trajectory: None,
    };
    path.set_waypoints(kept);
    Ok(path)
}

/// The nearest centre of a voxel free in `grid`, within `reach_m` of `p`, that `joins` accepts
/// (a straight way there from `p`); `None` if there is none.
pub(crate) fn nearest_free_centre(
    grid: &OccupancyGrid,
    p: &Vector3<f64>,
    reach_m: f64,
    joins: impl Fn(&Vector3<f64>) -> bool,
) -> Option<Vector3<f64>> {
    let r = grid.resolution_m();
    let n = (reach_m / r).ceil() as i64;
    let at = grid.voxel_of(p)?;
    let dims = grid.dims();
    let mut best: Option<(f64, Vector3<f64>)> = None;
    for i in -n..=n {
        for j in -n..=n {
            for k in -n..=n {
                let v = [(at[0] as i64 + i), (at[1] as i64 + j), (at[2] as i64 + k)];
                if (0..3).any(|a| v[a] < 0 || v[a] >= dims[a] as i64) {
                    continue;
                }
                let v = [v[0] as usize, v[1] as usize, v[2] as usize];
                let c = grid.center_ned_m(v);
                let d = (c - p).norm();
                if d > reach_m || best.is_some_and(|(bd, _)| bd <= d) || grid.is_occupied(v) {
                    continue;
                }
                if joins(&c) {
                    best = Some((d, c));
                }
            }
        }
    }
    best.map(|(_, c)| c)
}

/// A known map with its grid, built once for many plans.
#[derive(Debug, Clone)]
pub struct Planner {
    map: KnownMap,
    grid: OccupancyGrid,
    params: PlanParams,
}

impl Planner {
    pub fn new(map: KnownMap, params: PlanParams) -> Result<Self, PlanError> {
        params.validate()?;
        let grid = OccupancyGrid::build(&map, params.resolution_m, params.margin_m)?;
        Ok(Self { map, grid, params })
    }

    pub fn map(&self) -> &KnownMap {
        &self.map
    }

    pub fn grid(&self) -> &OccupancyGrid {
        &self.grid
    }

    pub fn params(&self) -> &PlanParams {
        &self.params
    }

    /// [`plan`] on this map; a blocked start or goal names the nearest obstacle. A start inside
    /// an obstacle (or touching it) is blocked; one only within the margin is led out.
    pub fn plan(
        &self,
        from_ned_m: Vector3<f64>,
        to_ned_m: Vector3<f64>,
    ) -> Result<PlannedPath, PlanError> {
        let at_start = self.map.clearance(&from_ned_m);
        if at_start.distance_m <= 0.0 {
            return Err(PlanError::Blocked {
                what: "start",
                pos_ned_m: from_ned_m,
                nearest: Some(at_start),
            });
        }
        // A goal whose voxel is occupied though the goal itself keeps the margin (its voxel's
        // centre is nearer the obstacle): led in from the nearest free voxel, as a start is
        // led out. One within the margin stays refused: the vehicle would stop there.
        let at_goal = self.map.clearance(&to_ned_m).distance_m;
        let goal = match self.grid.voxel_of(&to_ned_m) {
            Some(v) if self.grid.is_occupied(v) && at_goal >= self.params.margin_m => {
                self.escape(&to_ned_m, at_goal).unwrap_or(to_ned_m)
            }
            _ => to_ned_m,
        };
        let planned = match plan(&self.grid, from_ned_m, goal, &self.params) {
            // A start deeper in the margin than a neighbouring voxel leads out of (a vehicle
            // 0.39 m from a wall with a 0.35 m body and a 0.45 m inflation): led out along a
            // straight segment that gets no closer to anything than it is, to the nearest free
            // voxel within the inflation and two voxels.
            Err(PlanError::Blocked { what: "start", .. }) => {
                match self.escape(&from_ned_m, at_start.distance_m) {
                    Some(out) => plan(&self.grid, out, goal, &self.params).map(|mut p| {
                        p.join_ends(Some(from_ned_m), None);
                        p
                    }),
                    None => plan(&self.grid, from_ned_m, goal, &self.params),
                }
            }
            r => r,
        }
        .map(|mut p| {
            if goal != to_ned_m {
                p.join_ends(None, Some(to_ned_m));
            }
            p
        });
        planned.map_err(|e| match e {
            PlanError::Blocked {
                what, pos_ned_m, ..
            } => PlanError::Blocked {
                what,
                pos_ned_m,
                nearest: Some(self.map.clearance(&pos_ned_m)),
            },
            other => other,
        })
    }

    /// Where a start `clearance_m` from the nearest obstacle, inside the inflation, is led
    /// out to (see [`Self::plan`]).
    fn escape(&self, p: &Vector3<f64>, clearance_m: f64) -> Option<Vector3<f64>> {
        let reach = self.params.margin_m + 2.0 * self.params.resolution_m;
        nearest_free_centre(&self.grid, p, reach, self.leaves(p, clearance_m))
    }

    /// Whether the straight segment from `p` (`clearance_m` from the nearest obstacle, inside
    /// the margin) to a point gets no closer to anything than `p` is, on the exact map.
    pub(crate) fn leaves<'a>(
        &'a self,
        p: &'a Vector3<f64>,
        clearance_m: f64,
    ) -> impl Fn(&Vector3<f64>) -> bool + 'a {
        let need = self.params.margin_m.min(clearance_m) - 1e-6;
        move |c| route::segment_clears(|q| self.map.clearance(q).distance_m, p, c, need)
    }

    /// [`Self::plan`], then the trajectory `sampler` draws through the waypoints is checked
    /// against the exact map and repaired ([`check_trajectory`]).
    pub fn plan_checked(
        &self,
        from_ned_m: Vector3<f64>,
        to_ned_m: Vector3<f64>,
        sampler: &impl TrajectorySampler,
        check: &TrajectoryCheckParams,
    ) -> Result<PlannedPath, PlanError> {
        let mut path = self.plan(from_ned_m, to_ned_m)?;
        let checked = check_trajectory(
            &self.map,
            &path.dense_ned_m,
            &path.waypoint_indices,
            sampler,
            check,
        )?;
        path.set_waypoints(checked.waypoint_indices);
        path.trajectory = Some(checked.report);
        Ok(path)
    }
}

#[cfg(test)]
mod tests;
