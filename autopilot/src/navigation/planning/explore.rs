//! Online replanning in a world the vehicle discovers (seed 2's extra credit): a local
//! occupancy map built from the range sensor's rays, and a receding-horizon planner on it.
//!
//! * **The map ([`LocalMap`]).** Voxels over the world's bounds (the only thing the vehicle is
//!   told), each unknown, free or occupied. A ray carves every voxel it passes through as free
//!   and marks the voxel of its return occupied (a ray with no return carves to the maximum
//!   range). Each voxel keeps a score, updated once per scan (a return in it wins over rays
//!   passing through it, as OctoMap's scan insertion): a return adds [`HIT_GAIN`], a scan whose
//!   rays only pass through takes [`MISS_LOSS`] off, clamped to [`SCORE_MIN`]..[`SCORE_MAX`];
//!   one return makes a voxel occupied, and only [`SCORE_MAX`] / [`MISS_LOSS`] scans that see
//!   through it make it free again. The world is static, but the map is drawn at the estimated
//!   pose: when the estimate drifts, the walls drawn where the vehicle once thought it saw them
//!   are seen through and cleared, instead of closing a gap for good. The body's own ball is
//!   free wherever the vehicle is. The
//!   bounds are walls from the start. Two inflation counts are kept per voxel, updated as
//!   voxels become occupied: occupied voxels within the planning radius (body + PLN_MARGIN +
//!   half a voxel diagonal: a free centre is then farther than body + margin from every
//!   occupied voxel's cube) and within the checking radius (body + a voxel diagonal: any point
//!   of a free voxel is then farther than the body radius from every occupied cube).
//! * **Unknown space.** Unknown voxels farther than PLN_EXP_NEAR from the vehicle count as free
//!   (the planning horizon reaches past the sensor's range, as seed 2's 7.5 m against 5 m);
//!   nearer they are not free: a path must pass through voxels the sensor has seen.
//! * **The plan ([`LocalMap::plan_local`]).** The local goal is PLN_EXP_HOR (7.5 m) along the
//!   straight line to the goal (the goal itself when nearer), moved to the nearest free voxel
//!   when it is blocked; A* + collision-aware RDP + line of sight ([`super::plan`]) on the map
//!   cropped to the box around the vehicle and the local goal (grown by [`CROP_M`]). **A dead
//!   end** (no way to the local goal inside the crop: a wall across the line with its gap
//!   outside the box, a pocket the sensor has closed) is not retried with another local goal:
//!   the search runs on the whole known map to the goal itself, through unknown space, so it
//!   leaves by the nearest frontier that leads on (Slalom is where seed 2's straight-line local
//!   goal oscillated and failed), and keeps doing so for [`GLOBAL_STICK_S`].
//! * **The trajectory ([`OnlineMove`]).** From the reference's position, velocity and
//!   acceleration, one minimum-jerk spline through the plan's points at the cruise speed, at
//!   rest at the local goal ([`crate::navigation::spline`]); if it does not pass the check, the
//!   same points with a stop at each (straight lines between them, inside the planned free
//!   voxels); if neither passes, a stop along the current velocity.
//! * **The check.** At every update the trajectory from now to its end is sampled every
//!   [`CHECK_DT_S`] (0.02 s, seed 2's) against the checking inflation and the near unknown;
//!   a sample that fails is a predicted collision and replans at once. Otherwise it replans
//!   every PLN_EXP_PERIOD.
//!
//! Pure: scans, poses, positions and times in; plans, setpoints and replan records out.

use link::range::RangeScan;
use missions::world::Aabb;
use nalgebra::{UnitQuaternion, Vector3};
use serde::Serialize;

use super::grid::{OccupancyGrid, Voxel};
use super::{plan, PlanError, PlanParams};
use crate::navigation::spline::{plan_spline, SplineLimits, SplinePoint};
use crate::navigation::trajectory::{MinJerkPlan, SegmentKind};
use crate::types::PositionSetpoint;

const UNKNOWN: u8 = 0;
const FREE: u8 = 1;
const OCCUPIED: u8 = 2;
/// Score a return adds to its voxel (once per scan).
pub const HIT_GAIN: i8 = 3;
/// Score a scan takes off a voxel its rays only passed through.
pub const MISS_LOSS: i8 = 1;
/// Score bounds: at most this many scans seeing through a voxel clear its returns ...
pub const SCORE_MAX: i8 = 6;
/// ... and a return on a voxel seen free for a long time still makes it occupied.
pub const SCORE_MIN: i8 = -2;
/// Occupied at this score and above.
const SCORE_OCCUPIED: i8 = 1;

/// The crop around the vehicle and the local goal is grown by this on every side, m.
pub const CROP_M: f64 = 2.0;
/// Trajectory samples of the collision check, s (seed 2: future positions every 0.02 s).
pub const CHECK_DT_S: f64 = 0.02;
/// After a dead end, plans go to the goal on the whole map for this long, s.
pub const GLOBAL_STICK_S: f64 = 3.0;
/// Knowledge is kept per cell of this many voxels a side: rays 5 deg apart leave single
/// voxels between them unknown beyond ~1 m, which are not a place an obstacle hides; the
/// unknown that matters (behind a corner, past a wall) is cells wide.
pub const SEEN_CELL: usize = 4;
/// Longest trajectory accepted: this many seconds per metre of path (0.1 m/s on average),
/// plus 20 s. A stop close ahead of a fast start can only be met by stretching time without
/// bound.
const MAX_S_PER_M: f64 = 10.0;
/// The check's unknown-space radius, in PLN_EXP_NEAR: smaller than the planner's, so that a
/// curve through voxels the planner just counted free (at the radius' edge) is no collision.
const CHECK_NEAR_FRACTION: f64 = 0.75;
/// A failed replan is not retried sooner than this, s.
const RETRY_S: f64 = 0.1;
/// How far a blocked local goal may be moved to a free voxel, m.
const GOAL_SNAP_M: f64 = 1.5;
/// How far a landing may be moved aside to a clear descent, m.
pub const LAND_SEARCH_M: f64 = 2.0;

/// The online planner's parameters (PLN_EXP_*, with PLN_MARGIN).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ExploreParams {
    /// Voxel edge of the local map, m.
    pub resolution_m: f64,
    /// Body radius, m (the vehicle file's).
    pub body_radius_m: f64,
    /// Clearance beyond the body, m.
    pub margin_m: f64,
    /// Local goal distance, m (seed 2: 7.5).
    pub horizon_m: f64,
    /// Unknown voxels nearer than this to the vehicle are not free, m.
    pub near_m: f64,
    /// Periodic replanning, s.
    pub period_s: f64,
    /// Clearance beyond the body the check keeps, m (at most `margin_m`): room for the
    /// estimate's error, which the map drawn at the estimated pose does not show.
    pub check_margin_m: f64,
    pub rdp_epsilon_m: f64,
    /// Acceleration and jerk caps of the replanned trajectories, m/s^2 and m/s^3 (the lower
    /// of these and the mission's limits).
    pub max_acc_mps2: f64,
    pub max_jerk_mps3: f64,
}

impl ExploreParams {
    /// Occupied voxels within this of a voxel's centre block it for planning, m.
    pub fn plan_radius_m(&self) -> f64 {
        let half_diag = 0.5 * 3f64.sqrt() * self.resolution_m;
        (self.body_radius_m + self.margin_m + half_diag).max(self.check_radius_m())
    }

    /// Occupied voxels within this of a voxel's centre fail the check there, m.
    pub fn check_radius_m(&self) -> f64 {
        self.body_radius_m
            + self.check_margin_m.min(self.margin_m)
            + 3f64.sqrt() * self.resolution_m
    }
}

/// A voxel map the vehicle builds from its range sensor (see the module doc).
#[derive(Debug, Clone)]
pub struct LocalMap {
    origin_ned_m: Vector3<f64>,
    bounds: Aabb,
    res: f64,
    dims: [usize; 3],
    state: Vec<u8>,
    score: Vec<i8>,
    /// The scan that last changed a voxel's score (hits and misses count once per scan).
    hit_stamp: Vec<u32>,
    miss_stamp: Vec<u32>,
    stamp: u32,
    occ_plan: Vec<u16>,
    occ_check: Vec<u16>,
    /// Per coarse cell ([`SEEN_CELL`] voxels a side): a ray has passed through it.
    seen: Vec<bool>,
    seen_dims: [usize; 3],
    plan_offsets: Vec<[i32; 3]>,
    check_offsets: Vec<[i32; 3]>,
    params: ExploreParams,
    /// Bumped by every change of a voxel's state.
    version: u64,
    occupied: usize,
    free: usize,
    /// Every voxel that became occupied, in order (again when it did again).
    occupied_list: Vec<usize>,
    /// Voxels that were occupied and were seen through until they were free.
    pub cleared: u64,
    pub scans: u64,
    pub rays: u64,
}

fn ball_offsets(radius_vox: f64) -> Vec<[i32; 3]> {
    let n = radius_vox.floor() as i32;
    let r2 = radius_vox * radius_vox * (1.0 + 1e-12);
    let mut v = Vec::new();
    for k in -n..=n {
        for j in -n..=n {
            for i in -n..=n {
                if f64::from(i * i + j * j + k * k) <= r2 {
                    v.push([i, j, k]);
                }
            }
        }
    }
    v
}

/// Why a plan was made.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ReplanReason {
    /// The first plan of a move.
    Start,
    /// The check found the trajectory ahead blocked.
    Collision,
    /// PLN_EXP_PERIOD passed.
    Periodic,
}

impl ReplanReason {
    pub fn name(self) -> &'static str {
        match self {
            Self::Start => "start",
            Self::Collision => "collision",
            Self::Periodic => "periodic",
        }
    }
}

/// A plan on the local map.
#[derive(Debug, Clone, PartialEq)]
pub struct LocalPlan {
    /// The start, then the points to fly through; the last is the local goal.
    pub points_ned_m: Vec<Vector3<f64>>,
    /// The local goal is the goal itself.
    pub final_leg: bool,
    /// Planned on the whole map to the goal (a dead end for the local goal).
    pub global: bool,
    pub nodes_expanded: usize,
}

impl LocalMap {
    /// An all-unknown map over `bounds` (NED), its walls known.
    pub fn new(bounds: Aabb, params: ExploreParams) -> Result<Self, PlanError> {
        let res = params.resolution_m;
        let checks = [
            ("resolution_m", res, res > 0.0),
            (
                "body_radius_m",
                params.body_radius_m,
                params.body_radius_m >= 0.0,
            ),
            ("margin_m", params.margin_m, params.margin_m >= 0.0),
            ("horizon_m", params.horizon_m, params.horizon_m > 0.0),
            ("near_m", params.near_m, params.near_m >= 0.0),
            ("period_s", params.period_s, params.period_s > 0.0),
            (
                "check_margin_m",
                params.check_margin_m,
                params.check_margin_m >= 0.0,
            ),
        ];
        for (name, value, ok) in checks {
            if !(value.is_finite() && ok) {
                return Err(PlanError::InvalidParameter {
                    name,
                    value,
                    expected: "finite and in range",
                });
            }
        }
        if params.plan_radius_m() / res > 20.0 {
            return Err(PlanError::InvalidParameter {
                name: "resolution_m",
                value: res,
                expected: "at least the inflation over 20 (the inflation is counted per voxel)",
            });
        }
        let size = bounds.size_m();
        let mut dims = [0usize; 3];
        for a in 0..3 {
            dims[a] = (size[a] / res - 1e-9).ceil().max(1.0) as usize;
        }
        let n = dims[0] * dims[1] * dims[2];
        if n > super::grid::MAX_VOXELS {
            return Err(PlanError::GridTooLarge {
                voxels: n as f64,
                limit: super::grid::MAX_VOXELS,
            });
        }
        let seen_dims = [
            dims[0].div_ceil(SEEN_CELL),
            dims[1].div_ceil(SEEN_CELL),
            dims[2].div_ceil(SEEN_CELL),
        ];
        let mut m = Self {
            seen: vec![false; seen_dims[0] * seen_dims[1] * seen_dims[2]],
            seen_dims,
            origin_ned_m: bounds.min_ned_m,
            bounds,
            res,
            dims,
            state: vec![UNKNOWN; n],
            score: vec![0; n],
            hit_stamp: vec![0; n],
            miss_stamp: vec![0; n],
            stamp: 0,
            cleared: 0,
            occ_plan: vec![0; n],
            occ_check: vec![0; n],
            plan_offsets: ball_offsets(params.plan_radius_m() / res),
            check_offsets: ball_offsets(params.check_radius_m() / res),
            params,
            version: 0,
            occupied: 0,
            free: 0,
            occupied_list: Vec::new(),
            scans: 0,
            rays: 0,
        };
        m.inflate_bounds();
        Ok(m)
    }

    /// The walls (outside the bounds is occupied): each voxel counts the outside voxels of its
    /// balls.
    fn inflate_bounds(&mut self) {
        let reach = self
            .plan_offsets
            .iter()
            .map(|o| o[0].abs())
            .max()
            .unwrap_or(0) as usize;
        let [nx, ny, nz] = self.dims;
        for k in 0..nz {
            for j in 0..ny {
                for i in 0..nx {
                    let v = [i, j, k];
                    let near = (0..3).any(|a| v[a] < reach || v[a] + reach >= self.dims[a]);
                    if !near {
                        continue;
                    }
                    let idx = self.index(v);
                    let outside = |o: &[i32; 3]| {
                        (0..3).any(|a| {
                            let c = v[a] as i64 + i64::from(o[a]);
                            c < 0 || c >= self.dims[a] as i64
                        })
                    };
                    let p = self.plan_offsets.iter().filter(|o| outside(o)).count();
                    let c = self.check_offsets.iter().filter(|o| outside(o)).count();
                    self.occ_plan[idx] = p as u16;
                    self.occ_check[idx] = c as u16;
                }
            }
        }
    }

    pub fn params(&self) -> &ExploreParams {
        &self.params
    }

    pub fn bounds(&self) -> &Aabb {
        &self.bounds
    }

    pub fn resolution_m(&self) -> f64 {
        self.res
    }

    pub fn dims(&self) -> [usize; 3] {
        self.dims
    }

    /// Changes so far (any voxel's state).
    pub fn version(&self) -> u64 {
        self.version
    }

    pub fn occupied_count(&self) -> usize {
        self.occupied
    }

    pub fn free_count(&self) -> usize {
        self.free
    }

    pub fn voxel_count(&self) -> usize {
        self.state.len()
    }

    #[inline]
    fn index(&self, v: Voxel) -> usize {
        v[0] + self.dims[0] * (v[1] + self.dims[1] * v[2])
    }

    fn voxel_of_index(&self, idx: usize) -> Voxel {
        let i = idx % self.dims[0];
        let rest = idx / self.dims[0];
        [i, rest % self.dims[1], rest / self.dims[1]]
    }

    /// The voxel containing `p`, if inside the map.
    pub fn voxel_of(&self, p_ned_m: &Vector3<f64>) -> Option<Voxel> {
        super::grid::voxel_containing(&self.origin_ned_m, self.res, self.dims, p_ned_m)
    }

    pub fn center_ned_m(&self, v: Voxel) -> Vector3<f64> {
        super::grid::voxel_centre(&self.origin_ned_m, self.res, v)
    }

    pub fn is_occupied(&self, v: Voxel) -> bool {
        self.state[self.index(v)] == OCCUPIED
    }

    pub fn is_free(&self, v: Voxel) -> bool {
        self.state[self.index(v)] == FREE
    }

    pub fn is_unknown(&self, v: Voxel) -> bool {
        self.state[self.index(v)] == UNKNOWN
    }

    /// Centres of the occupied voxels (for the scene and the review).
    pub fn occupied_centres_ned_m(&self) -> Vec<Vector3<f64>> {
        (0..self.state.len())
            .filter(|&i| self.state[i] == OCCUPIED)
            .map(|i| self.center_ned_m(self.voxel_of_index(i)))
            .collect()
    }

    /// Centres of the voxels that became occupied after the first `n` (in the order they did).
    pub fn occupied_since(&self, n: usize) -> Vec<Vector3<f64>> {
        self.occupied_list
            .get(n..)
            .unwrap_or_default()
            .iter()
            .map(|&i| self.center_ned_m(self.voxel_of_index(i)))
            .collect()
    }

    #[inline]
    fn seen_index(&self, idx: usize) -> usize {
        let v = self.voxel_of_index(idx);
        v[0] / SEEN_CELL
            + self.seen_dims[0] * (v[1] / SEEN_CELL + self.seen_dims[1] * (v[2] / SEEN_CELL))
    }

    /// A ray has passed through the cell of voxel `idx`.
    #[inline]
    fn is_seen(&self, idx: usize) -> bool {
        self.state[idx] != UNKNOWN || self.seen[self.seen_index(idx)]
    }

    /// Unknown becomes free (the body's ball).
    fn mark_free(&mut self, idx: usize) {
        if self.state[idx] == UNKNOWN {
            let c = self.seen_index(idx);
            self.seen[c] = true;
            self.state[idx] = FREE;
            self.free += 1;
            self.version += 1;
        }
    }

    /// The vehicle's body is in voxel `idx`: free, whatever was drawn there.
    fn clear(&mut self, idx: usize) {
        self.mark_free(idx);
        if self.state[idx] == OCCUPIED {
            self.unoccupy(idx);
        }
        self.score[idx] = self.score[idx].min(0);
    }

    /// An occupied voxel becomes free, its inflation with it.
    fn unoccupy(&mut self, idx: usize) {
        self.state[idx] = FREE;
        self.occupied -= 1;
        self.free += 1;
        self.version += 1;
        self.cleared += 1;
        self.inflate(idx, false);
    }

    /// A ray of the current scan passed through voxel `idx`.
    fn miss(&mut self, idx: usize) {
        if self.hit_stamp[idx] == self.stamp || self.miss_stamp[idx] == self.stamp {
            return;
        }
        self.miss_stamp[idx] = self.stamp;
        match self.state[idx] {
            UNKNOWN => {
                self.mark_free(idx);
                self.score[idx] = (-MISS_LOSS).max(SCORE_MIN);
            }
            _ => {
                self.score[idx] = (self.score[idx] - MISS_LOSS).max(SCORE_MIN);
                if self.state[idx] == OCCUPIED && self.score[idx] < SCORE_OCCUPIED {
                    self.unoccupy(idx);
                }
            }
        }
    }

    /// A ray of the current scan returned from voxel `idx`.
    fn hit(&mut self, idx: usize) {
        if self.hit_stamp[idx] == self.stamp {
            return;
        }
        self.hit_stamp[idx] = self.stamp;
        self.score[idx] = (self.score[idx] + HIT_GAIN).min(SCORE_MAX);
        if self.score[idx] >= SCORE_OCCUPIED {
            self.mark_occupied(idx);
        }
    }

    fn mark_occupied(&mut self, idx: usize) {
        match self.state[idx] {
            OCCUPIED => return,
            FREE => self.free -= 1,
            _ => {}
        }
        self.state[idx] = OCCUPIED;
        let c = self.seen_index(idx);
        self.seen[c] = true;
        self.occupied += 1;
        self.version += 1;
        self.occupied_list.push(idx);
        self.inflate(idx, true);
    }

    /// Counts voxel `idx` in (or out of) its neighbours' inflation counts.
    fn inflate(&mut self, idx: usize, add: bool) {
        let v = self.voxel_of_index(idx);
        let dims = self.dims;
        let update = |counts: &mut Vec<u16>, offsets: &[[i32; 3]]| {
            for o in offsets {
                let mut w = [0usize; 3];
                let mut inside = true;
                for a in 0..3 {
                    let c = v[a] as i64 + i64::from(o[a]);
                    if c < 0 || c >= dims[a] as i64 {
                        inside = false;
                        break;
                    }
                    w[a] = c as usize;
                }
                if inside {
                    let j = w[0] + dims[0] * (w[1] + dims[1] * w[2]);
                    counts[j] = if add {
                        counts[j].saturating_add(1)
                    } else {
                        counts[j].saturating_sub(1)
                    };
                }
            }
        };
        update(&mut self.occ_plan, &self.plan_offsets);
        update(&mut self.occ_check, &self.check_offsets);
    }

    /// The vehicle is at `p`: its body's ball is free.
    pub fn carve_body(&mut self, p_ned_m: &Vector3<f64>) {
        let r = self.params.body_radius_m.max(0.5 * self.res);
        let n = (r / self.res).ceil() as i64;
        let Some(c) = self.voxel_of(p_ned_m) else {
            return;
        };
        for dk in -n..=n {
            for dj in -n..=n {
                for di in -n..=n {
                    let w = [c[0] as i64 + di, c[1] as i64 + dj, c[2] as i64 + dk];
                    if (0..3).any(|a| w[a] < 0 || w[a] >= self.dims[a] as i64) {
                        continue;
                    }
                    let v = [w[0] as usize, w[1] as usize, w[2] as usize];
                    if (self.center_ned_m(v) - p_ned_m).norm() <= r + 0.5 * self.res {
                        let idx = self.index(v);
                        self.clear(idx);
                    }
                }
            }
        }
    }

    /// One ray from `o` along the unit `d`, a scan of its own: what it passes through is seen
    /// through, its end returns when `hit`.
    pub fn carve_ray(&mut self, o: &Vector3<f64>, d: &Vector3<f64>, length_m: f64, hit: bool) {
        self.stamp += 1;
        self.trace(o, d, length_m, hit);
    }

    fn trace(&mut self, o: &Vector3<f64>, d: &Vector3<f64>, length_m: f64, hit: bool) {
        let Some(mut v) = self.voxel_of(o) else {
            return;
        };
        let mut step = [0i64; 3];
        let mut t_max = [f64::INFINITY; 3];
        let mut t_delta = [f64::INFINITY; 3];
        for a in 0..3 {
            if d[a] > 1e-12 {
                step[a] = 1;
                let edge = self.origin_ned_m[a] + (v[a] as f64 + 1.0) * self.res;
                t_max[a] = (edge - o[a]) / d[a];
                t_delta[a] = self.res / d[a];
            } else if d[a] < -1e-12 {
                step[a] = -1;
                let edge = self.origin_ned_m[a] + v[a] as f64 * self.res;
                t_max[a] = (edge - o[a]) / d[a];
                t_delta[a] = -self.res / d[a];
            }
        }
        loop {
            let idx = self.index(v);
            let a = if t_max[0] <= t_max[1] && t_max[0] <= t_max[2] {
                0
            } else if t_max[1] <= t_max[2] {
                1
            } else {
                2
            };
            if t_max[a] >= length_m {
                if hit {
                    self.hit(idx);
                } else {
                    self.miss(idx);
                }
                return;
            }
            self.miss(idx);
            let next = v[a] as i64 + step[a];
            if next < 0 || next >= self.dims[a] as i64 {
                return;
            }
            v[a] = next as usize;
            t_max[a] += t_delta[a];
        }
    }

    /// A scan taken at `pos` with `attitude` (body to NED): every ray carved.
    pub fn insert_scan(
        &mut self,
        scan: &RangeScan,
        pos_ned_m: &Vector3<f64>,
        attitude: &UnitQuaternion<f64>,
    ) {
        self.scans += 1;
        self.stamp += 1;
        self.carve_body(pos_ned_m);
        // The returns first, so that a voxel with a return is not also seen through.
        for row in &scan.rows {
            for (i, r) in row.ranges_m.iter().enumerate() {
                if let Some(r) = r.filter(|r| *r >= self.params.body_radius_m && r.is_finite()) {
                    let d = attitude * row.direction_frd(i);
                    if let Some(v) = self.voxel_of(&(pos_ned_m + d * r)) {
                        let idx = self.index(v);
                        self.hit(idx);
                    }
                }
            }
        }
        for row in &scan.rows {
            for (i, r) in row.ranges_m.iter().enumerate() {
                let d = attitude * row.direction_frd(i);
                match r {
                    // A return inside the body is the vehicle itself (or nonsense).
                    Some(r) if *r < self.params.body_radius_m || !r.is_finite() => {}
                    Some(r) => self.trace(pos_ned_m, &d, *r, true),
                    None => self.trace(pos_ned_m, &d, scan.max_range_m, false),
                }
                self.rays += 1;
            }
        }
    }

    /// The vertical column from `p` down to what it lands on (the first occupied voxel under
    /// its axis, else the floor) keeps body + margin + `extra_m` (room for the estimate's
    /// error: the walls beside a descent were drawn from farther away, at an older estimate)
    /// from every occupied voxel and from the side walls; unknown counts as clear (the sensor
    /// rarely sees straight down).
    pub fn column_clears(&self, p: &Vector3<f64>, extra_m: f64) -> bool {
        let need = self.params.body_radius_m + self.params.margin_m + extra_m.max(0.0);
        let b = &self.bounds;
        if p.x - b.min_ned_m.x < need
            || b.max_ned_m.x - p.x < need
            || p.y - b.min_ned_m.y < need
            || b.max_ned_m.y - p.y < need
        {
            return false;
        }
        let Some(top) = self.voxel_of(p) else {
            return false;
        };
        let reach = (need / self.res).ceil() as i64 + 1;
        let half = 0.5 * self.res;
        // The bottom layer is the floor's (its returns are ground, not walls).
        for k in top[2]..self.dims[2].saturating_sub(1) {
            if self.state[self.index([top[0], top[1], k])] == OCCUPIED {
                // The ground it lands on: a block's top only when it is seen under the whole
                // body, not the edge of a wall (nor a top whose edge is not known).
                return self.pad_under(p, k);
            }
            for dj in -reach..=reach {
                for di in -reach..=reach {
                    let (i, j) = (top[0] as i64 + di, top[1] as i64 + dj);
                    if i < 0 || j < 0 || i >= self.dims[0] as i64 || j >= self.dims[1] as i64 {
                        continue;
                    }
                    let v = [i as usize, j as usize, k];
                    if self.state[self.index(v)] != OCCUPIED {
                        continue;
                    }
                    let c = self.center_ned_m(v);
                    let dx = ((c.x - p.x).abs() - half).max(0.0);
                    let dy = ((c.y - p.y).abs() - half).max(0.0);
                    if dx * dx + dy * dy < need * need {
                        return false;
                    }
                }
            }
        }
        true
    }

    /// Height of `p` over what is below it on the map: the top of the first occupied voxel
    /// under it, else the floor (the bounds' bottom), m.
    pub fn height_above_ground_m(&self, p: &Vector3<f64>) -> f64 {
        let floor = self.bounds.max_ned_m.z;
        let Some(v) = self.voxel_of(p) else {
            return floor - p.z;
        };
        let ground = (v[2]..self.dims[2])
            .find(|&k| self.state[self.index([v[0], v[1], k])] == OCCUPIED)
            .map_or(floor, |k| self.origin_ned_m.z + k as f64 * self.res);
        ground - p.z
    }

    /// Layer `k` is occupied within the body's radius of the axis through `p`.
    fn pad_under(&self, p: &Vector3<f64>, k: usize) -> bool {
        let r = self.params.body_radius_m + 0.5 * self.res;
        let reach = (r / self.res).ceil() as i64;
        let Some(c) = self.voxel_of(p) else {
            return false;
        };
        for dj in -reach..=reach {
            for di in -reach..=reach {
                let (i, j) = (c[0] as i64 + di, c[1] as i64 + dj);
                if i < 0 || j < 0 || i >= self.dims[0] as i64 || j >= self.dims[1] as i64 {
                    return false;
                }
                let v = [i as usize, j as usize, k];
                let q = self.center_ned_m(v);
                let d2 = (q.x - p.x).powi(2) + (q.y - p.y).powi(2);
                if d2 <= r * r && self.state[self.index(v)] != OCCUPIED {
                    return false;
                }
            }
        }
        true
    }

    /// Where to land near `p` on what the sensor has seen: `p` when its column clears, else
    /// the nearest point within [`LAND_SEARCH_M`] (same altitude) whose column does and that
    /// the vehicle reaches in a straight line that passes the check; `None` when there is
    /// none.
    pub fn landing_spot(&self, p: &Vector3<f64>, extra_m: f64) -> Option<Vector3<f64>> {
        if self.column_clears(p, extra_m) {
            return Some(*p);
        }
        super::route::nearest_on_rings(p, self.res.max(0.05), LAND_SEARCH_M, |c| {
            if !self.column_clears(c, extra_m) {
                return false;
            }
            // A start already within the check's inflation (a wall beside the descent) may
            // leave through it; once clear, the way stays clear.
            let samples = ((c - p).norm() / (0.5 * self.res)).ceil() as usize;
            let mut left = self.check_clear(p, p);
            (1..=samples).all(|i| {
                let q = p + (c - p) * (i as f64 / samples as f64);
                let clear = self.check_clear(&q, p);
                left |= clear;
                clear || !left
            })
        })
    }

    /// Blocked for planning: near an occupied voxel or a wall, or unknown within the near
    /// radius of `near`.
    #[inline]
    fn plan_blocked(&self, idx: usize, centre: &Vector3<f64>, near: &Vector3<f64>) -> bool {
        self.occ_plan[idx] > 0
            || (!self.is_seen(idx)
                && (centre - near).norm_squared() < self.params.near_m * self.params.near_m)
    }

    /// The check at `p` passes: inside the map, no occupied voxel within the checking
    /// inflation, not unknown within the near radius of `near`.
    pub fn check_clear(&self, p_ned_m: &Vector3<f64>, near: &Vector3<f64>) -> bool {
        let Some(v) = self.voxel_of(p_ned_m) else {
            return false;
        };
        let idx = self.index(v);
        let near_m = CHECK_NEAR_FRACTION * self.params.near_m;
        let unknown_near = !self.is_seen(idx) && (p_ned_m - near).norm_squared() < near_m * near_m;
        self.occ_check[idx] == 0 && !unknown_near
    }

    /// The planning grid over voxels `lo..lo + dims` (free around `start`: the vehicle is
    /// there).
    fn crop_grid(
        &self,
        lo: Voxel,
        dims: [usize; 3],
        start: &Vector3<f64>,
        near: &Vector3<f64>,
    ) -> Result<OccupancyGrid, PlanError> {
        let origin =
            self.origin_ned_m + Vector3::new(lo[0] as f64, lo[1] as f64, lo[2] as f64) * self.res;
        let keep_free = (self.params.body_radius_m).max(self.res);
        OccupancyGrid::from_predicate(origin, self.res, self.params.margin_m, dims, |v| {
            let w = [lo[0] + v[0], lo[1] + v[1], lo[2] + v[2]];
            let c = self.center_ned_m(w);
            if (c - start).norm() <= keep_free {
                return false;
            }
            self.plan_blocked(self.index(w), &c, near)
        })
    }

    /// The voxel range covering `a` and `b` grown by `grow` m, clipped to the map.
    fn crop(&self, a: &Vector3<f64>, b: &Vector3<f64>, grow: f64) -> (Voxel, [usize; 3]) {
        let mut lo = [0usize; 3];
        let mut dims = [0usize; 3];
        for ax in 0..3 {
            let l = ((a[ax].min(b[ax]) - grow - self.origin_ned_m[ax]) / self.res).floor();
            let h = ((a[ax].max(b[ax]) + grow - self.origin_ned_m[ax]) / self.res).floor();
            let l = l.clamp(0.0, self.dims[ax] as f64 - 1.0) as usize;
            let h = h.clamp(0.0, self.dims[ax] as f64 - 1.0) as usize;
            lo[ax] = l;
            dims[ax] = h - l + 1;
        }
        (lo, dims)
    }

    /// `goal`, or the nearest free voxel centre of `grid` within [`GOAL_SNAP_M`].
    fn snap_goal(grid: &OccupancyGrid, goal: &Vector3<f64>) -> Option<Vector3<f64>> {
        let v = grid.voxel_of(goal)?;
        if !grid.is_occupied(v) {
            return Some(*goal);
        }
        let n = (GOAL_SNAP_M / grid.resolution_m()).ceil() as i64;
        let mut best: Option<(f64, Vector3<f64>)> = None;
        for dk in -n..=n {
            for dj in -n..=n {
                for di in -n..=n {
                    let w = [v[0] as i64 + di, v[1] as i64 + dj, v[2] as i64 + dk];
                    if w.iter().any(|&c| c < 0) {
                        continue;
                    }
                    let w = [w[0] as usize, w[1] as usize, w[2] as usize];
                    if grid.is_occupied(w) {
                        continue;
                    }
                    let c = grid.center_ned_m(w);
                    let d = (c - goal).norm();
                    if d <= GOAL_SNAP_M && best.is_none_or(|(bd, _)| d < bd) {
                        best = Some((d, c));
                    }
                }
            }
        }
        best.map(|(_, c)| c)
    }

    fn plan_on(
        &self,
        lo: Voxel,
        dims: [usize; 3],
        from: &Vector3<f64>,
        to: &Vector3<f64>,
        near: &Vector3<f64>,
    ) -> Result<(Vec<Vector3<f64>>, usize), PlanError> {
        let grid = self.crop_grid(lo, dims, from, near)?;
        let to = Self::snap_goal(&grid, to).ok_or(PlanError::Blocked {
            what: "local goal",
            pos_ned_m: *to,
            nearest: None,
        })?;
        let params = PlanParams {
            resolution_m: self.res,
            margin_m: self.params.margin_m,
            rdp_epsilon_m: self.params.rdp_epsilon_m,
            line_of_sight: true,
            ..PlanParams::default()
        };
        let p = plan(&grid, *from, to, &params)?;
        Ok((p.waypoints_ned_m, p.nodes_expanded))
    }

    /// A plan from `from` towards `goal` (see the module doc); `near` is the vehicle's
    /// position (the unknown near it is not free); `global` plans on the whole map at once.
    pub fn plan_local(
        &self,
        from: &Vector3<f64>,
        goal: &Vector3<f64>,
        near: &Vector3<f64>,
        global: bool,
    ) -> Result<LocalPlan, PlanError> {
        let d = goal - from;
        let dist = d.norm();
        let final_leg = dist <= self.params.horizon_m;
        if !global {
            let local_goal = if final_leg {
                *goal
            } else {
                from + d * (self.params.horizon_m / dist)
            };
            let (lo, dims) = self.crop(from, &local_goal, CROP_M);
            match self.plan_on(lo, dims, from, &local_goal, near) {
                Ok((points, nodes)) => {
                    return Ok(LocalPlan {
                        final_leg: final_leg && (points.last() == Some(goal)),
                        points_ned_m: points,
                        global: false,
                        nodes_expanded: nodes,
                    })
                }
                Err(PlanError::NoPath { .. } | PlanError::Blocked { .. }) => {}
                Err(e) => return Err(e),
            }
        }
        let (points, nodes) = self.plan_on([0, 0, 0], self.dims, from, goal, near)?;
        Ok(LocalPlan {
            final_leg: points.last() == Some(goal),
            points_ned_m: points,
            global: true,
            nodes_expanded: nodes,
        })
    }
}

/// A replan, for the log, the scene and the counts.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Replan {
    pub reason: ReplanReason,
    /// The plan's points, start first (empty: no way found, stopping).
    pub points_ned_m: Vec<Vector3<f64>>,
    pub local_goal_ned_m: Vector3<f64>,
    pub global: bool,
    /// How the trajectory was made: "spline", "stops" (a stop at every point), "brake", or
    /// "kept" (a periodic plan nothing flyable came of; the current trajectory is still clear).
    pub trajectory: &'static str,
    pub nodes_expanded: usize,
}

/// The limits a move's trajectories keep.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MoveLimits {
    pub cruise_mps: f64,
    pub spline: SplineLimits,
    /// The horizontal acceleration fed forward is the trajectory's this far ahead, s
    /// (MPC_ACC_FF_LEAD).
    pub acc_lead_s: f64,
}

/// A move to `goal` replanned online on a [`LocalMap`] (see the module doc).
#[derive(Debug, Clone, PartialEq)]
pub struct OnlineMove {
    pub goal: Vector3<f64>,
    radius_m: f64,
    yaw_rad: f64,
    traj: MinJerkPlan,
    t0_s: f64,
    final_leg: bool,
    last_replan_s: f64,
    global_until_s: f64,
    /// A plan was not found at the last try (said once until one is).
    pub stuck: bool,
    /// The trajectory is a stop (nothing flyable was found at the last replan).
    braking: bool,
    done: bool,
}

fn sample(traj: &MinJerkPlan, t: f64) -> (Vector3<f64>, Vector3<f64>, Vector3<f64>) {
    traj.sample(t)
}

impl OnlineMove {
    /// Starts at `t_s` from the reference state (`p`, `v`, `a`): the first plan.
    #[allow(clippy::too_many_arguments)]
    pub fn start(
        t_s: f64,
        map: &LocalMap,
        state: (Vector3<f64>, Vector3<f64>, Vector3<f64>),
        nav_pos: &Vector3<f64>,
        goal: Vector3<f64>,
        radius_m: f64,
        yaw_rad: f64,
        lim: &MoveLimits,
    ) -> (Self, Replan) {
        let mut mv = Self {
            goal,
            radius_m,
            yaw_rad,
            traj: MinJerkPlan::from_segments(Vec::new(), state.0, 0),
            t0_s: t_s,
            final_leg: false,
            last_replan_s: t_s,
            global_until_s: f64::NEG_INFINITY,
            stuck: false,
            braking: false,
            done: false,
        };
        let r = mv.replan(t_s, map, state, nav_pos, lim, ReplanReason::Start);
        (mv, r)
    }

    pub fn done(&self) -> bool {
        self.done
    }

    /// The trajectory's remaining samples pass the check.
    fn clear_ahead(&self, t_s: f64, map: &LocalMap, near: &Vector3<f64>) -> bool {
        trajectory_clear(&self.traj, (t_s - self.t0_s).max(0.0), map, near)
    }

    fn replan(
        &mut self,
        t_s: f64,
        map: &LocalMap,
        (p, v, a): (Vector3<f64>, Vector3<f64>, Vector3<f64>),
        nav_pos: &Vector3<f64>,
        lim: &MoveLimits,
        reason: ReplanReason,
    ) -> Replan {
        self.last_replan_s = t_s;
        let global = t_s < self.global_until_s;
        let planned = map.plan_local(&p, &self.goal, nav_pos, global);
        let (plan, trajectory) = match planned {
            Ok(plan) => {
                if plan.global && !global {
                    self.global_until_s = t_s + GLOBAL_STICK_S;
                }
                let (traj, how) = fit_trajectory(&plan.points_ned_m, (p, v, a), map, nav_pos, lim);
                if how == "brake"
                    && reason == ReplanReason::Periodic
                    && trajectory_clear(&self.traj, (t_s - self.t0_s).max(0.0), map, nav_pos)
                {
                    // Nothing flyable from here on the new plan, the current trajectory is
                    // still clear: keep flying it.
                    return Replan {
                        reason,
                        local_goal_ned_m: plan.points_ned_m.last().copied().unwrap_or(p),
                        global: plan.global,
                        nodes_expanded: plan.nodes_expanded,
                        points_ned_m: plan.points_ned_m,
                        trajectory: "kept",
                    };
                }
                self.final_leg = plan.final_leg && how != "brake";
                self.traj = traj;
                self.stuck = false;
                self.braking = how == "brake";
                (Some(plan), how)
            }
            Err(_) => {
                self.final_leg = false;
                self.traj = brake(p, v, a, lim);
                self.stuck = true;
                self.braking = true;
                (None, "brake")
            }
        };
        self.t0_s = t_s;
        Replan {
            reason,
            local_goal_ned_m: plan
                .as_ref()
                .and_then(|pl| pl.points_ned_m.last().copied())
                .unwrap_or(p),
            global: plan.as_ref().is_some_and(|pl| pl.global),
            nodes_expanded: plan.as_ref().map_or(0, |pl| pl.nodes_expanded),
            points_ned_m: plan.map(|pl| pl.points_ned_m).unwrap_or_default(),
            trajectory,
        }
    }

    /// The setpoint at `t_s` (the estimate at `nav_pos`), with the replan it made, if any.
    pub fn update(
        &mut self,
        t_s: f64,
        map: &LocalMap,
        nav_pos: &Vector3<f64>,
        lim: &MoveLimits,
    ) -> (PositionSetpoint, Option<Replan>) {
        let state = sample(&self.traj, t_s - self.t0_s);
        let mut replan = None;
        if !self.done {
            let arrived_ref = self.final_leg && t_s - self.t0_s >= self.traj.duration_s();
            // A replan that could only brake (or found nothing) is retried after RETRY_S; any
            // other collision replan after one check interval at the soonest.
            let wait = if self.stuck || self.braking {
                RETRY_S
            } else {
                CHECK_DT_S
            };
            let retry = t_s - self.last_replan_s >= wait - 1e-9;
            let reason = if retry && !self.clear_ahead(t_s, map, nav_pos) {
                Some(ReplanReason::Collision)
            } else if t_s - self.last_replan_s >= map.params().period_s && !arrived_ref {
                Some(ReplanReason::Periodic)
            } else {
                None
            };
            if let Some(reason) = reason {
                replan = Some(self.replan(t_s, map, state, nav_pos, lim, reason));
            }
            if self.final_leg && t_s - self.t0_s >= self.traj.duration_s() {
                let d = nav_pos - self.goal;
                if d.xy().norm() <= self.radius_m && d.z.abs() <= self.radius_m.max(1.0) {
                    self.done = true;
                }
            }
        }
        let (p, v, a) = self.traj.sample_led(t_s - self.t0_s, lim.acc_lead_s);
        let sp = PositionSetpoint {
            pos_ned_m: p,
            vel_ff_ned_mps: v,
            acc_ff_ned_mps2: a,
            yaw_rad: self.yaw_rad,
            climb_override_mps: None,
            acceleration_only: [false; 3],
        };
        (sp, replan)
    }
}

/// Rounds of the spline's repair: a leg whose curve fails the check gets its midpoint.
const REPAIR_ROUNDS: usize = 8;

/// The trajectory through `points` (start first) from the state `(p, v, a)`: the spline,
/// repaired where its curve fails the check by putting the failing leg's midpoint in (the
/// legs themselves run through planned free voxels, so the curve is pulled onto them); if it
/// cannot be repaired, the points with a stop at each; else a stop along the velocity.
fn fit_trajectory(
    points: &[Vector3<f64>],
    (p, v, a): (Vector3<f64>, Vector3<f64>, Vector3<f64>),
    map: &LocalMap,
    near: &Vector3<f64>,
    lim: &MoveLimits,
) -> (MinJerkPlan, &'static str) {
    let length: f64 = points.windows(2).map(|w| (w[1] - w[0]).norm()).sum();
    let longest = MAX_S_PER_M * length + 20.0;
    let build = |pts: &[Vector3<f64>], stop_each: bool| {
        let sp: Vec<SplinePoint> = pts
            .iter()
            .enumerate()
            .map(|(i, q)| SplinePoint {
                pos_ned_m: *q,
                leg_speed_mps: lim.cruise_mps,
                stop: stop_each || i + 1 == pts.len(),
            })
            .collect();
        plan_spline(p, v, a, &sp, &lim.spline)
    };
    let mut pts: Vec<Vector3<f64>> = points[1..].to_vec();
    for _ in 0..=REPAIR_ROUNDS {
        let t = build(&pts, false);
        if t.duration_s() > longest {
            break;
        }
        match first_failure(&t, 0.0, map, near) {
            None => return (t, "spline"),
            Some(ts) => {
                let Some(k) = t.segment_index_at(ts) else {
                    break;
                };
                let SegmentKind::Spline { to_point } = t.segments()[k].kind else {
                    break;
                };
                let from = if to_point == 0 { p } else { pts[to_point - 1] };
                let mid = 0.5 * (from + pts[to_point]);
                if (mid - from).norm() < 0.5 * map.resolution_m() {
                    break;
                }
                pts.insert(to_point, mid);
            }
        }
    }
    let stops = build(&points[1..], true);
    if stops.duration_s() <= longest && first_failure(&stops, 0.0, map, near).is_none() {
        return (stops, "stops");
    }
    (brake(p, v, a, lim), "brake")
}

/// A trajectory that starts inside the checking inflation (the map grew around the
/// vehicle) may stay in it this far while it leaves, m.
const ESCAPE_M: f64 = 0.3;

/// The first sample of `traj` from `from_s` to its end that fails the check. Samples are
/// taken on the trajectory's own clock (every [`CHECK_DT_S`] from its start), so a check
/// during the flight sees the samples the planning checked. While the trajectory leaves a
/// blocked start it is not failed, for [`ESCAPE_M`].
fn first_failure(
    traj: &MinJerkPlan,
    from_s: f64,
    map: &LocalMap,
    near: &Vector3<f64>,
) -> Option<f64> {
    let end = traj.duration_s();
    let (start, _, _) = traj.sample(from_s.min(end));
    let mut escaping = !map.check_clear(&start, near);
    let mut t = if escaping {
        from_s
    } else {
        (from_s / CHECK_DT_S - 1e-9).ceil() * CHECK_DT_S
    };
    loop {
        let (p, _, _) = traj.sample(t.min(end));
        let clear = map.check_clear(&p, near);
        if escaping {
            if clear {
                escaping = false;
            } else if (p - start).norm() > ESCAPE_M {
                return Some(t.min(end));
            }
        } else if !clear {
            return Some(t.min(end));
        }
        if t >= end {
            return None;
        }
        t += CHECK_DT_S;
    }
}

/// Every sample from `from_s` to the end of `traj` passes the check.
fn trajectory_clear(traj: &MinJerkPlan, from_s: f64, map: &LocalMap, near: &Vector3<f64>) -> bool {
    first_failure(traj, from_s, map, near).is_none()
}

/// A stop along the current velocity at half the acceleration limit.
fn brake(p: Vector3<f64>, v: Vector3<f64>, a: Vector3<f64>, lim: &MoveLimits) -> MinJerkPlan {
    let speed = v.norm();
    if speed < 1e-3 {
        return MinJerkPlan::from_segments(Vec::new(), p, 0);
    }
    let dec = 0.5 * lim.spline.max_acc_mps2.max(0.1);
    let stop = p + v * (speed / (2.0 * dec));
    plan_spline(
        p,
        v,
        a,
        &[SplinePoint {
            pos_ned_m: stop,
            leg_speed_mps: speed.max(lim.cruise_mps),
            stop: true,
        }],
        &lim.spline,
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use link::range::ScanRow;

    fn params() -> ExploreParams {
        ExploreParams {
            resolution_m: 0.1,
            body_radius_m: 0.1,
            margin_m: 0.1,
            horizon_m: 7.5,
            near_m: 2.0,
            period_s: 0.25,
            check_margin_m: 0.0,
            rdp_epsilon_m: 0.1,
            max_acc_mps2: 3.0,
            max_jerk_mps3: 4.0,
        }
    }

    fn room() -> Aabb {
        Aabb {
            min_ned_m: Vector3::new(0.0, 0.0, -4.0),
            max_ned_m: Vector3::new(12.0, 6.0, 0.0),
        }
    }

    #[test]
    fn a_ray_carves_what_it_passed_as_free_and_its_end_as_occupied() {
        let mut m = LocalMap::new(room(), params()).unwrap();
        let o = Vector3::new(1.05, 3.05, -2.05);
        m.carve_ray(&o, &Vector3::x(), 3.0, true);
        for i in 0..30 {
            let p = o + Vector3::x() * (0.1 * i as f64);
            assert!(m.is_free(m.voxel_of(&p).unwrap()), "voxel {i} of the ray");
        }
        let end = m.voxel_of(&(o + Vector3::x() * 3.0)).unwrap();
        assert!(m.is_occupied(end));
        // Beyond the return: unknown; beside the ray: unknown.
        assert!(m.is_unknown(m.voxel_of(&(o + Vector3::x() * 3.2)).unwrap()));
        assert!(m.is_unknown(m.voxel_of(&(o + Vector3::y() * 0.3)).unwrap()));
        // One scan seeing through the occupied voxel does not carve it back.
        m.carve_ray(&Vector3::new(4.05, 1.05, -2.05), &Vector3::y(), 4.0, false);
        assert!(m.is_occupied(end));
        // A ray with no return carves to its length, its last voxel free.
        let far = m.voxel_of(&Vector3::new(4.05, 4.95, -2.05)).unwrap();
        assert!(m.is_free(far));
        // A diagonal ray visits a connected chain of voxels (none skipped).
        let d = Vector3::new(1.0, 1.0, -1.0).normalize();
        m.carve_ray(&Vector3::new(6.02, 1.03, -1.01), &d, 2.0, true);
        let mut last = m.voxel_of(&Vector3::new(6.02, 1.03, -1.01)).unwrap();
        for s in 1..=200 {
            let p = Vector3::new(6.02, 1.03, -1.01) + d * (0.01 * s as f64);
            let v = m.voxel_of(&p).unwrap();
            if s < 199 {
                assert!(m.is_free(v) || m.is_occupied(v), "sample {s}");
            }
            let jump: usize = (0..3).map(|a| v[a].abs_diff(last[a])).sum();
            assert!(jump <= 3);
            last = v;
        }
        assert!(m.occupied_count() >= 2 && m.free_count() > 60);
    }

    #[test]
    fn a_return_seen_through_scan_after_scan_is_cleared_and_its_inflation_with_it() {
        let mut m = LocalMap::new(room(), params()).unwrap();
        let o = Vector3::new(1.05, 3.05, -2.05);
        let wall = Vector3::new(4.05, 3.05, -2.05);
        let v = m.voxel_of(&wall).unwrap();
        let idx = m.index(v);
        // Two scans with a return there (drawn at an older estimate, say).
        m.carve_ray(&o, &Vector3::x(), 3.0, true);
        m.carve_ray(&o, &Vector3::x(), 3.0, true);
        assert!(m.is_occupied(v));
        assert!(m.occ_plan[idx] > 0 && m.occ_check[idx] > 0);
        let before = m.occupied_count();
        // Later scans see through it: it holds for a few, then it is free, and nothing is
        // inflated around it any more.
        let mut scans = 0;
        while m.is_occupied(v) {
            m.carve_ray(&o, &Vector3::x(), 4.0, true);
            scans += 1;
            assert!(
                scans <= (SCORE_MAX / MISS_LOSS) as usize,
                "still occupied after {scans}"
            );
        }
        assert!(scans >= 2, "cleared by {scans} scan(s)");
        assert!(m.is_free(v));
        assert_eq!(
            m.occupied_count(),
            before,
            "the new return counted, the old one gone"
        );
        assert_eq!(m.cleared, 1);
        assert_eq!(m.occ_check[idx], 0);
        assert_eq!(m.occ_plan[idx], 0);
        // Within one scan a return wins over the rays that pass through its voxel.
        let mut scan = m.clone();
        let row = ScanRow {
            elevation_rad: 0.0,
            azimuth_start_rad: 0.0,
            azimuth_step_rad: 0.0,
            ranges_m: vec![Some(1.0), None],
        };
        let scan_msg = RangeScan {
            time_us: 0,
            max_range_m: 5.0,
            rows: vec![row],
        };
        scan.insert_scan(
            &scan_msg,
            &Vector3::new(6.05, 3.05, -2.05),
            &UnitQuaternion::identity(),
        );
        assert!(scan.is_occupied(scan.voxel_of(&Vector3::new(7.05, 3.05, -2.05)).unwrap()));
    }

    #[test]
    fn a_descent_beside_a_wall_moves_aside_and_a_top_under_the_whole_body_is_ground() {
        let mut m = LocalMap::new(room(), params()).unwrap();
        let need = params().body_radius_m + params().margin_m;
        // A wall 0.1 m north of the landing point, floor to 3 m, seen from the south.
        for k in 0..30 {
            let z = -0.05 - 0.1 * k as f64;
            for j in 0..20 {
                let y = 2.05 + 0.1 * j as f64;
                m.carve_ray(&Vector3::new(3.05, y, z), &Vector3::x(), 2.0, true);
            }
        }
        let p = Vector3::new(4.95, 3.05, -2.95);
        assert!(!m.column_clears(&p, 0.0));
        let spot = m.landing_spot(&p, 0.0).unwrap();
        assert!(m.column_clears(&spot, 0.0));
        assert!(spot.x <= 5.0 - need + 1e-9, "{spot:?}");
        assert!((spot - p).norm() <= LAND_SEARCH_M);
        // More room for the estimate's error moves it farther.
        let wide = m.landing_spot(&p, 0.3).unwrap();
        assert!(
            wide.x <= 5.0 - need - 0.3 + 1e-9 && wide.x < spot.x,
            "{wide:?} vs {spot:?}"
        );
        // On the wall's top edge the top is not ground: its far side was never seen.
        let edge = Vector3::new(5.02, 3.05, -3.5);
        assert!(!m.column_clears(&edge, 0.0));
        // A block's top seen under the whole body is ground to land on, not a wall.
        let mut pad = LocalMap::new(room(), params()).unwrap();
        for i in 0..20 {
            for j in 0..20 {
                let q = Vector3::new(7.05 + 0.1 * i as f64, 2.05 + 0.1 * j as f64, -2.5);
                pad.carve_ray(&q, &Vector3::z(), 0.5, true);
            }
        }
        assert!(pad.column_clears(&Vector3::new(8.0, 3.0, -3.5), 0.0));
        // Its edge is not.
        assert!(!pad.column_clears(&Vector3::new(7.02, 3.0, -3.5), 0.0));
    }

    #[test]
    fn inflation_blocks_plans_and_checks_near_an_occupied_voxel_and_the_walls() {
        let mut m = LocalMap::new(room(), params()).unwrap();
        let p = params();
        let near = Vector3::new(100.0, 100.0, 100.0);
        let c = Vector3::new(6.05, 3.05, -2.05);
        let v = m.voxel_of(&c).unwrap();
        m.carve_ray(&Vector3::new(3.05, 3.05, -2.05), &Vector3::x(), 3.0, true);
        assert!(m.is_occupied(v));
        for dx in [0.0, 0.1, 0.2] {
            let q = c - Vector3::x() * dx;
            assert!(!m.check_clear(&q, &near), "{dx}");
        }
        // The check's radius is body + a voxel diagonal (0.273 m): 0.3 m off is clear.
        assert!(m.check_clear(&(c - Vector3::x() * 0.3), &near));
        let idx = m.index(m.voxel_of(&(c - Vector3::x() * 0.3)).unwrap());
        assert!(m.occ_plan[idx] == 0 || p.plan_radius_m() >= 0.3 - 1e-9);
        // The walls: the map's edge fails the check, a voxel 0.5 m in passes.
        assert!(!m.check_clear(&Vector3::new(0.05, 3.05, -2.05), &near));
        let inside = Vector3::new(0.55, 3.05, -2.05);
        assert!(m.check_clear(&inside, &near));
        // Unknown near the vehicle fails the check; far from it passes.
        assert!(!m.check_clear(&inside, &Vector3::new(1.0, 3.0, -2.0)));
    }

    /// A scan from `pos` with every ray hitting nothing within `max`, except those whose
    /// straight line meets the plane north = `wall_n` within `wall_e`, `wall_d` (a wall).
    fn scan_with_wall(
        pos: &Vector3<f64>,
        wall_n: f64,
        wall_e: (f64, f64),
        wall_d: (f64, f64),
    ) -> RangeScan {
        let max = 5.0;
        let rows = (0..19)
            .map(|k| {
                let el = (-45.0 + 5.0 * k as f64).to_radians();
                let step = 5f64.to_radians();
                let mut row = ScanRow {
                    elevation_rad: el,
                    azimuth_start_rad: -std::f64::consts::PI,
                    azimuth_step_rad: step,
                    ranges_m: Vec::new(),
                };
                for i in 0..72 {
                    let d = row.direction_frd(i);
                    let mut r = None;
                    if d.x > 1e-9 {
                        let t = (wall_n - pos.x) / d.x;
                        let q = pos + d * t;
                        if t > 0.0
                            && t <= max
                            && q.y >= wall_e.0
                            && q.y <= wall_e.1
                            && q.z >= wall_d.0
                            && q.z <= wall_d.1
                        {
                            r = Some(t);
                        }
                    }
                    row.ranges_m.push(r);
                }
                row
            })
            .collect();
        RangeScan {
            time_us: 0,
            max_range_m: max,
            rows,
        }
    }

    fn limits() -> MoveLimits {
        MoveLimits {
            cruise_mps: 2.0,
            acc_lead_s: 0.0,
            spline: SplineLimits {
                max_acc_mps2: 4.0,
                max_jerk_mps3: 20.0,
                max_climb_mps: 1.5,
                max_descent_mps: 1.0,
            },
        }
    }

    #[test]
    fn a_block_that_appears_within_range_is_replanned_around_before_the_margin() {
        // Flying north down the room's middle at 2 m/s towards a goal 10 m away; at first the
        // scans see open space; from 4 m on, a wall across the corridor (east 1.5..4.5) is
        // seen. The trajectory through it must be replanned (a predicted collision) while the
        // vehicle is still farther than the inflation from the wall, and the new plan must
        // clear it.
        let bounds = room();
        let mut m = LocalMap::new(bounds, params()).unwrap();
        let start = Vector3::new(1.0, 3.0, -2.0);
        let goal = Vector3::new(11.0, 3.0, -2.0);
        let q = UnitQuaternion::identity();
        m.insert_scan(
            &scan_with_wall(&start, 100.0, (0.0, 0.0), (0.0, 0.0)),
            &start,
            &q,
        );
        let lim = limits();
        let (mut mv, first) = OnlineMove::start(
            0.0,
            &m,
            (start, Vector3::zeros(), Vector3::zeros()),
            &start,
            goal,
            0.3,
            0.0,
            &lim,
        );
        assert_eq!(first.reason, ReplanReason::Start);
        assert!(!first.points_ned_m.is_empty());
        let wall_n = 8.0;
        let mut seen_at = None;
        let mut replanned_at = None;
        let mut t = 0.0;
        let mut pos = start;
        while t < 12.0 && !mv.done() {
            t += 0.004;
            let (sp, r) = mv.update(t, &m, &pos, &lim);
            // A perfect follower.
            pos = sp.pos_ned_m;
            if let Some(r) = r {
                if r.reason == ReplanReason::Collision
                    && seen_at.is_some()
                    && replanned_at.is_none()
                {
                    replanned_at = Some(pos);
                }
            }
            if (t / 0.1).fract() < 0.04 {
                let seen = pos.x >= wall_n - 5.0;
                if seen && seen_at.is_none() {
                    seen_at = Some(pos);
                }
                let s = if seen {
                    scan_with_wall(&pos, wall_n, (1.5, 4.5), (-4.0, 0.0))
                } else {
                    scan_with_wall(&pos, 100.0, (0.0, 0.0), (0.0, 0.0))
                };
                m.insert_scan(&s, &pos, &q);
            }
            // Never within the body radius of the wall's face where it stands.
            if pos.y > 1.5 - 0.1 && pos.y < 4.5 + 0.1 {
                assert!(
                    pos.x < wall_n - 0.1 || pos.x > wall_n + 0.1,
                    "hit the wall at {pos}"
                );
            }
        }
        let at = replanned_at.expect("a collision replan");
        assert!(
            at.x < wall_n - params().plan_radius_m(),
            "replanned at {at}"
        );
        assert!(mv.done(), "reached the goal by t = {t}");
        assert!((pos - goal).norm() < 0.3);
    }
}
