//! Graph search on the voxel grid: 26-connected A* and Dijkstra (seed 2 section III: "each
//! unoccupied voxel ... as a node in a graph, which is able to develop up to 26 edges connecting
//! its neighbors in 3D"; edge cost the Euclidean distance between voxel centres).
//!
//! * **Inputs.** An [`OccupancyGrid`], a start and a goal voxel (free), the [`Algorithm`].
//! * **Output.** [`SearchPath`]: the voxels from start to goal, the path's cost in metres and
//!   the number of nodes expanded (popped and closed), or [`PlanError::NoPath`].
//! * **Heuristic.** A* uses the 3-D octile distance: the length of the shortest 26-connected
//!   path in an empty grid, `d1 + (sqrt 2 - 1) d2 + (sqrt 3 - sqrt 2) d3` for the sorted axis
//!   offsets `d1 >= d2 >= d3` (voxels). It is a metric, hence admissible and consistent, and it
//!   is tighter than seed 2's straight-line distance (equal on the axes and diagonals, larger
//!   between them), so A* closes fewer nodes for the same optimal cost. Dijkstra is the same
//!   code with a zero heuristic.
//! * **Implementation.** Flat arrays over the padded grid: the cost so far as `f32` in voxel
//!   units, with occupied and closed voxels marked by negative values so that the inner loop
//!   reads one array and makes one comparison per neighbour, and the parent as a direction byte
//!   (5 bytes per voxel while a search runs). The open list is a radix heap (`radix-heap`; A*
//!   with a consistent heuristic pops in non-decreasing `f`, so a monotone queue suffices and
//!   pushes are appends, not sifts through a heap of a million entries) with lazy deletion (a
//!   node improved while open is pushed again, the stale entry skipped when popped); equal `f`s
//!   come out last in, first out (deeper nodes first, which closes far fewer equal-`f` nodes in
//!   open space). Neighbour offsets are precomputed; the grid's occupied border spares every
//!   bounds check. Against a binary heap and separate closed/occupied bitsets, this took the
//!   search on seed 2's `over_under` at 0.25 m from ~1800 to ~1100 instructions per expanded
//!   node (callgrind), see BENCHMARKS.md.

use radix_heap::RadixHeapMap;
use serde::{Deserialize, Serialize};

use super::grid::{OccupancyGrid, Voxel};
use super::PlanError;

/// Which search.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Algorithm {
    /// A* with the octile heuristic (seed 2's choice).
    #[default]
    AStar,
    /// Uniform-cost search, for comparison.
    Dijkstra,
}

impl Algorithm {
    pub const ALL: [Self; 2] = [Self::AStar, Self::Dijkstra];

    pub fn name(self) -> &'static str {
        match self {
            Self::AStar => "astar",
            Self::Dijkstra => "dijkstra",
        }
    }
}

impl std::fmt::Display for Algorithm {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for Algorithm {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s.to_ascii_lowercase().as_str() {
            "astar" | "a*" | "a-star" => Ok(Self::AStar),
            "dijkstra" => Ok(Self::Dijkstra),
            _ => Err(format!(
                "algorithm must be `astar` or `dijkstra`, got {s:?}"
            )),
        }
    }
}

/// A found path.
#[derive(Debug, Clone, PartialEq)]
pub struct SearchPath {
    /// Start to goal, both included.
    pub voxels: Vec<Voxel>,
    /// Sum of the edge lengths between voxel centres, m.
    pub cost_m: f64,
    pub nodes_expanded: usize,
}

const SQRT2: f32 = std::f32::consts::SQRT_2;
const SQRT3: f32 = 1.732_050_8;
const NO_PARENT: u8 = u8::MAX;

/// The 26 neighbour steps: `(delta, cost)`.
fn steps() -> [([i8; 3], f32); 26] {
    let mut out = [([0i8; 3], 0f32); 26];
    let mut n = 0;
    for dz in -1i8..=1 {
        for dy in -1i8..=1 {
            for dx in -1i8..=1 {
                let moved = dx.abs() + dy.abs() + dz.abs();
                if moved == 0 {
                    continue;
                }
                let cost = match moved {
                    1 => 1.0,
                    2 => SQRT2,
                    _ => SQRT3,
                };
                out[n] = ([dx, dy, dz], cost);
                n += 1;
            }
        }
    }
    out
}

/// The octile distance between voxels (voxel units).
#[inline]
fn octile(a: [i32; 3], b: [i32; 3]) -> f32 {
    let mut d = [
        (a[0] - b[0]).unsigned_abs() as f32,
        (a[1] - b[1]).unsigned_abs() as f32,
        (a[2] - b[2]).unsigned_abs() as f32,
    ];
    // Sort descending (three compares).
    if d[0] < d[1] {
        d.swap(0, 1);
    }
    if d[1] < d[2] {
        d.swap(1, 2);
    }
    if d[0] < d[1] {
        d.swap(0, 1);
    }
    d[0] + (SQRT2 - 1.0) * d[1] + (SQRT3 - SQRT2) * d[2]
}

/// Marks in the cost array: below every cost (costs are >= 0), so `g_new < g[n]` is false for
/// them and the inner loop needs no other test.
const OCCUPIED: f32 = -1.0;
const CLOSED: f32 = -2.0;

/// Priority in the open list (a max-queue): smaller `f` first. `f` is a non-negative finite
/// `f32`, whose bit pattern orders like the number.
#[inline]
fn priority(f: f32) -> u32 {
    !f.to_bits()
}

/// The open list: a radix heap (a monotone queue: nothing pushed may outrank what was popped).
/// A* with a consistent heuristic pops in non-decreasing `f`, but rounding can make a pushed `f`
/// an ulp smaller than the last popped one; it is clamped to that, so it is popped next, which
/// is where an exact heap would put it. Entries carry the node's index and the bits of the `g`
/// it was pushed with, to tell stale entries. Equal `f`s come out last in, first out: the most
/// recently reached (deepest) first, the tie-break that keeps A* from closing a whole plateau
/// of equal `f` in open space.
struct OpenList(RadixHeapMap<u32, u64>);

impl OpenList {
    fn push(&mut self, p: u32, idx: usize, g: f32) {
        let p = self.0.top().map_or(p, |top| p.min(top));
        self.0.push(p, (idx as u64) << 32 | u64::from(g.to_bits()));
    }

    /// The next node's index and the `g` bits it was pushed with.
    fn pop(&mut self) -> Option<(usize, u32)> {
        self.0.pop().map(|(_, e)| ((e >> 32) as usize, e as u32))
    }
}

/// The cost array of a new search: `f32::INFINITY` for free voxels, [`OCCUPIED`] for the rest.
fn initial_costs(grid: &OccupancyGrid) -> Vec<f32> {
    let len = grid.padded_len();
    let mut g = Vec::with_capacity(len);
    for (w, &word) in grid.words().iter().enumerate() {
        let n = (len - (w << 6)).min(64);
        g.extend((0..n).map(|b| {
            if (word >> b) & 1 == 1 {
                OCCUPIED
            } else {
                f32::INFINITY
            }
        }));
    }
    g
}

/// Searches from `start` to `goal` (see the module doc). Both must be free voxels of `grid`.
pub fn search(
    grid: &OccupancyGrid,
    start: Voxel,
    goal: Voxel,
    algorithm: Algorithm,
) -> Result<SearchPath, PlanError> {
    for (what, v) in [("start", start), ("goal", goal)] {
        if grid.is_occupied(v) {
            return Err(PlanError::VoxelOccupied { what, voxel: v });
        }
    }
    let strides = grid.strides();
    let steps = steps();
    let offsets: [isize; 26] = std::array::from_fn(|n| {
        let d = steps[n].0;
        isize::from(d[0]) * strides[0] as isize
            + isize::from(d[1]) * strides[1] as isize
            + isize::from(d[2]) * strides[2] as isize
    });
    let mut g = initial_costs(grid);
    let mut parent = vec![NO_PARENT; g.len()];
    let to_i32 = |v: Voxel| [v[0] as i32, v[1] as i32, v[2] as i32];
    let goal_c = to_i32(goal);
    let heuristic = |c: [i32; 3]| match algorithm {
        Algorithm::AStar => octile(c, goal_c),
        Algorithm::Dijkstra => 0.0,
    };
    let start_idx = grid.index(start);
    let goal_idx = grid.index(goal);
    g[start_idx] = 0.0;
    let mut open = OpenList(RadixHeapMap::new());
    open.push(priority(heuristic(to_i32(start))), start_idx, 0.0);
    let mut expanded = 0usize;
    let mut goal_cost = None;
    while let Some((idx, pushed_g)) = open.pop() {
        let gi = g[idx];
        // Closed (negative), or a stale entry: the node was pushed again with a smaller cost.
        if pushed_g != gi.to_bits() {
            continue;
        }
        g[idx] = CLOSED;
        expanded += 1;
        if idx == goal_idx {
            goal_cost = Some(gi);
            break;
        }
        let c = to_i32(grid.voxel_of_index(idx));
        for n in 0..26 {
            let nb = idx.wrapping_add_signed(offsets[n]);
            let (d, cost) = steps[n];
            let gn = gi + cost;
            if gn < g[nb] {
                g[nb] = gn;
                parent[nb] = n as u8;
                let cn = [
                    c[0] + i32::from(d[0]),
                    c[1] + i32::from(d[1]),
                    c[2] + i32::from(d[2]),
                ];
                open.push(priority(gn + heuristic(cn)), nb, gn);
            }
        }
    }
    let Some(goal_cost) = goal_cost else {
        return Err(PlanError::NoPath {
            nodes_expanded: expanded,
        });
    };
    let mut voxels = vec![goal];
    let mut idx = goal_idx;
    while idx != start_idx {
        let n = parent[idx] as usize;
        idx = idx.wrapping_add_signed(-offsets[n]);
        voxels.push(grid.voxel_of_index(idx));
    }
    voxels.reverse();
    Ok(SearchPath {
        voxels,
        cost_m: f64::from(goal_cost) * grid.resolution_m(),
        nodes_expanded: expanded,
    })
}

#[cfg(test)]
mod tests {
    use super::super::obstacles::KnownMap;
    use super::*;
    use missions::world::Aabb;
    use nalgebra::Vector3;
    use proptest::prelude::*;

    /// A grid of `dims` unit voxels with the given ones occupied (no margin).
    fn grid_with(dims: [usize; 3], occupied: &[bool]) -> OccupancyGrid {
        let size = Vector3::new(dims[0] as f64, dims[1] as f64, dims[2] as f64);
        let mut blocks = Vec::new();
        for k in 0..dims[2] {
            for j in 0..dims[1] {
                for i in 0..dims[0] {
                    if occupied[i + dims[0] * (j + dims[1] * k)] {
                        // A small cube at the voxel's centre: only that voxel overlaps it.
                        let c = Vector3::new(i as f64 + 0.5, j as f64 + 0.5, k as f64 + 0.5);
                        blocks.push(Aabb {
                            min_ned_m: c - Vector3::repeat(0.1),
                            max_ned_m: c + Vector3::repeat(0.1),
                        });
                    }
                }
            }
        }
        let map = KnownMap {
            bounds: Aabb {
                min_ned_m: Vector3::zeros(),
                max_ned_m: size,
            },
            blocks,
            prisms: Vec::new(),
        };
        OccupancyGrid::build(&map, 1.0, 0.0).unwrap()
    }

    fn path_is_connected_and_free(grid: &OccupancyGrid, p: &SearchPath) -> f64 {
        let mut cost = 0.0;
        for w in p.voxels.windows(2) {
            let d: Vec<i64> = (0..3).map(|a| w[1][a] as i64 - w[0][a] as i64).collect();
            assert!(d.iter().all(|x| x.abs() <= 1) && d.iter().any(|x| *x != 0));
            assert!(!grid.is_occupied(w[1]));
            cost += (grid.center_ned_m(w[1]) - grid.center_ned_m(w[0])).norm();
        }
        cost
    }

    #[test]
    fn the_octile_distance_is_the_empty_grid_shortest_path() {
        let g = grid_with([7, 5, 4], &[false; 140]);
        for goal in [[6, 4, 3], [6, 0, 0], [3, 4, 1], [0, 0, 3]] {
            for alg in Algorithm::ALL {
                let p = search(&g, [0, 0, 0], goal, alg).unwrap();
                let h = f64::from(octile([0, 0, 0], goal.map(|x| x as i32)));
                assert!(
                    (p.cost_m - h).abs() < 1e-5,
                    "{goal:?} {alg}: {} vs {h}",
                    p.cost_m
                );
                assert!((path_is_connected_and_free(&g, &p) - p.cost_m).abs() < 1e-5);
            }
        }
        // In open space A* with the octile heuristic closes only the nodes of its path.
        let p = search(&g, [0, 0, 0], [6, 4, 3], Algorithm::AStar).unwrap();
        assert_eq!(p.nodes_expanded, p.voxels.len());
    }

    #[test]
    fn a_walled_off_goal_has_no_path() {
        let dims = [6, 6, 3];
        let occupied: Vec<bool> = (0..108).map(|n| n % 6 == 3).collect();
        let g = grid_with(dims, &occupied);
        for alg in Algorithm::ALL {
            let e = search(&g, [0, 0, 0], [5, 5, 2], alg).unwrap_err();
            // Everything reachable (the half x < 3: 3 * 6 * 3 voxels) was expanded.
            assert_eq!(e, PlanError::NoPath { nodes_expanded: 54 }, "{alg}");
        }
        assert!(matches!(
            search(&g, [3, 0, 0], [5, 5, 2], Algorithm::AStar),
            Err(PlanError::VoxelOccupied { what: "start", .. })
        ));
    }

    fn random_grid() -> impl Strategy<Value = (Vec<bool>, Voxel, Voxel)> {
        let dims = [9usize, 8, 4];
        let n = dims[0] * dims[1] * dims[2];
        (
            proptest::collection::vec(proptest::bool::weighted(0.3), n),
            (0..dims[0], 0..dims[1], 0..dims[2]),
            (0..dims[0], 0..dims[1], 0..dims[2]),
        )
            .prop_map(move |(mut occ, s, t)| {
                let (s, t) = ([s.0, s.1, s.2], [t.0, t.1, t.2]);
                for v in [s, t] {
                    occ[v[0] + dims[0] * (v[1] + dims[1] * v[2])] = false;
                }
                (occ, s, t)
            })
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(300))]

        #[test]
        fn astar_finds_dijkstras_cost_and_expands_no_more((occ, s, t) in random_grid()) {
            let g = grid_with([9, 8, 4], &occ);
            let a = search(&g, s, t, Algorithm::AStar);
            let d = search(&g, s, t, Algorithm::Dijkstra);
            match (a, d) {
                (Ok(a), Ok(d)) => {
                    prop_assert!((a.cost_m - d.cost_m).abs() <= 1e-4 * d.cost_m.max(1.0),
                        "A* {} vs Dijkstra {}", a.cost_m, d.cost_m);
                    prop_assert!(a.nodes_expanded <= d.nodes_expanded,
                        "A* expanded {} > Dijkstra {}", a.nodes_expanded, d.nodes_expanded);
                    prop_assert!((path_is_connected_and_free(&g, &a) - a.cost_m).abs() < 1e-4);
                    prop_assert!((path_is_connected_and_free(&g, &d) - d.cost_m).abs() < 1e-4);
                    prop_assert_eq!(a.voxels[0], s);
                    prop_assert_eq!(*a.voxels.last().unwrap(), t);
                }
                (Err(PlanError::NoPath { .. }), Err(PlanError::NoPath { .. })) => {}
                (a, d) => prop_assert!(false, "A* {:?} but Dijkstra {:?}", a, d),
            }
        }
    }
}
