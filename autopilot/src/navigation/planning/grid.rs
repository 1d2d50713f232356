//! The inflated occupancy voxel grid (seed 2 section III: "a 3D occupancy map ... generated from
//! the given map environment by splitting the space into a grid of voxels at a given axial
//! resolution", voxels "occupied when they intersect an obstacle or hit the boundary").
//!
//! * **Inputs.** A [`KnownMap`] (NED, m), a resolution (voxel edge, m, the same on every axis)
//!   and an inflation margin (m; the vehicle's radius plus a safety margin; seed 2: 0.25 m and
//!   0.2 m for its constant-velocity flights).
//! * **Voxels.** Voxel `[i, j, k]` (north, east, down indices) spans
//!   `origin + [i, j, k] * resolution` to `origin + [i + 1, j + 1, k + 1] * resolution`, where the
//!   origin is the bounds' NED minimum corner; there are `ceil(size / resolution)` per axis, so
//!   the last layer may reach past the bounds (its centre is then outside them and it is
//!   occupied).
//! * **Occupied** when its centre is within the margin of a block or prism (the rounded
//!   inflation: the Minkowski sum with a ball), or within the margin of a bounds wall (the walls
//!   are obstacles too, floor and ceiling included), or when the voxel overlaps a block at all (so
//!   a block thinner than a voxel, like the maze's 0.1 m walls, is never lost between voxel
//!   centres when the margin is small).
//! * **Storage.** One bit per voxel, with a one-voxel occupied border around the grid so that
//!   the search's 26 neighbour offsets never leave the array (no bounds checks in its inner
//!   loop). 0.25 m over seed 2's 10 x 10 x 3 m maze: 42 x 42 x 14 bits, 3 KiB.
//!
//! What the grid promises: a free voxel's centre is farther than the margin from every block,
//! prism and wall. A straight line between two free centres can pass closer (by up to half a
//! voxel diagonal), which is why the planned trajectory is checked against the exact geometry
//! ([`super::check`]), not against the grid.

use missions::world::Aabb;
use nalgebra::Vector3;

use super::obstacles::KnownMap;
use super::PlanError;

/// A voxel's `[north, east, down]` indices.
pub type Voxel = [usize; 3];

/// Grids larger than this are refused: the search keeps 5 bytes per voxel (80 MB here).
pub const MAX_VOXELS: usize = 16 << 20;

/// See the module doc.
#[derive(Debug, Clone, PartialEq)]
pub struct OccupancyGrid {
    origin_ned_m: Vector3<f64>,
    resolution_m: f64,
    margin_m: f64,
    dims: [usize; 3],
    /// Strides of the padded array along north, east, down.
    strides: [usize; 3],
    padded_len: usize,
    bits: Vec<u64>,
}

/// The voxels `lo..=hi` along one axis whose centres lie in `[a, b]`, clamped to the grid.
fn centre_range(o: f64, r: f64, n: usize, a: f64, b: f64) -> Option<(usize, usize)> {
    let lo = ((a - o) / r - 0.5).ceil().max(0.0);
    let hi = ((b - o) / r - 0.5).floor().min(n as f64 - 1.0);
    // Casts saturate; both are within [0, n - 1] once lo <= hi.
    (lo <= hi).then_some((lo as usize, hi as usize))
}

/// The voxel of a `dims` grid of edge `resolution_m` from `origin_ned_m` containing `p`, if
/// inside it (the occupancy grid's and the explore map's).
pub(crate) fn voxel_containing(
    origin_ned_m: &Vector3<f64>,
    resolution_m: f64,
    dims: [usize; 3],
    p_ned_m: &Vector3<f64>,
) -> Option<Voxel> {
    let mut v = [0usize; 3];
    for a in 0..3 {
        let f = ((p_ned_m[a] - origin_ned_m[a]) / resolution_m).floor();
        if !(f >= 0.0 && f < dims[a] as f64) {
            return None;
        }
        v[a] = f as usize;
    }
    Some(v)
}

/// The centre of voxel `v` of a grid of edge `resolution_m` from `origin_ned_m`.
pub(crate) fn voxel_centre(
    origin_ned_m: &Vector3<f64>,
    resolution_m: f64,
    v: Voxel,
) -> Vector3<f64> {
    origin_ned_m
        + Vector3::new(v[0] as f64 + 0.5, v[1] as f64 + 0.5, v[2] as f64 + 0.5) * resolution_m
}

impl OccupancyGrid {
    /// Builds the grid over `map.bounds` (see the module doc for the rules).
    pub fn build(map: &KnownMap, resolution_m: f64, margin_m: f64) -> Result<Self, PlanError> {
        if !(resolution_m.is_finite() && resolution_m > 0.0) {
            return Err(PlanError::InvalidParameter {
                name: "resolution_m",
                value: resolution_m,
                expected: "finite and > 0",
            });
        }
        if !(margin_m.is_finite() && margin_m >= 0.0) {
            return Err(PlanError::InvalidParameter {
                name: "margin_m",
                value: margin_m,
                expected: "finite and >= 0",
            });
        }
        let bounds = map.bounds;
        let size = bounds.size_m();
        let mut dims = [0usize; 3];
        for a in 0..3 {
            // The tolerance keeps 10 m / 0.1 m at 100 voxels, not 101.
            let n = (size[a] / resolution_m - 1e-9).ceil().max(1.0);
            if n > MAX_VOXELS as f64 {
                return Err(PlanError::GridTooLarge {
                    voxels: f64::INFINITY,
                    limit: MAX_VOXELS,
                });
            }
            dims[a] = n as usize;
        }
        let voxels = dims[0] * dims[1] * dims[2];
        if voxels > MAX_VOXELS {
            return Err(PlanError::GridTooLarge {
                voxels: voxels as f64,
                limit: MAX_VOXELS,
            });
        }
        // Everything starts occupied; the free interior is cleared row by row.
        let mut grid = Self::all_occupied(bounds.min_ned_m, resolution_m, margin_m, dims);
        grid.clear_free_interior(&bounds);
        for b in &map.blocks {
            grid.rasterize_block(b);
        }
        for prism in &map.prisms {
            grid.rasterize_prism(prism);
        }
        Ok(grid)
    }

    /// A grid of `dims` voxels (with its one-voxel border) with every voxel occupied.
    fn all_occupied(
        origin_ned_m: Vector3<f64>,
        resolution_m: f64,
        margin_m: f64,
        dims: [usize; 3],
    ) -> Self {
        let padded = [dims[0] + 2, dims[1] + 2, dims[2] + 2];
        let padded_len = padded[0] * padded[1] * padded[2];
        Self {
            origin_ned_m,
            resolution_m,
            margin_m,
            dims,
            strides: [1, padded[0], padded[0] * padded[1]],
            padded_len,
            bits: vec![u64::MAX; padded_len.div_ceil(64)],
        }
    }

    /// Clears every voxel whose centre is inside the bounds and farther than the margin from
    /// each wall: on each axis that is one contiguous run of indices.
    fn clear_free_interior(&mut self, bounds: &Aabb) {
        let r = self.resolution_m;
        let m = self.margin_m;
        let mut free = [(0usize, 0usize); 3];
        for (a, slot) in free.iter_mut().enumerate() {
            let o = self.origin_ned_m[a];
            // Strictly farther than the margin: a centre exactly at the margin is occupied.
            let eps = 1e-12 * r;
            match centre_range(
                o,
                r,
                self.dims[a],
                bounds.min_ned_m[a] + m + eps,
                bounds.max_ned_m[a] - m - eps,
            ) {
                Some(range) => *slot = range,
                None => return,
            }
        }
        let (i0, i1) = free[0];
        for k in free[2].0..=free[2].1 {
            for j in free[1].0..=free[1].1 {
                let start = self.index([i0, j, k]);
                self.clear_run(start, i1 - i0 + 1);
            }
        }
    }

    fn rasterize_block(&mut self, b: &Aabb) {
        let r = self.resolution_m;
        let m = self.margin_m;
        // Voxels whose centre is within `reach` of the box on every axis: the margin ball's,
        // and the overlap rule's half voxel.
        let reach = m.max(0.5 * r);
        let mut ranges = [(0usize, 0usize); 3];
        // Per axis, the distance from each centre in range to the box's interval.
        let mut dist: [Vec<f64>; 3] = Default::default();
        for a in 0..3 {
            let o = self.origin_ned_m[a];
            let (lo, hi) = (b.min_ned_m[a], b.max_ned_m[a]);
            let Some(range) = centre_range(o, r, self.dims[a], lo - reach, hi + reach) else {
                return;
            };
            ranges[a] = range;
            dist[a] = (range.0..=range.1)
                .map(|i| {
                    let c = o + (i as f64 + 0.5) * r;
                    (lo - c).max(c - hi).max(0.0)
                })
                .collect();
        }
        let m2 = m * m * (1.0 + 1e-12);
        let half = 0.5 * r * (1.0 + 1e-12);
        for (kk, k) in (ranges[2].0..=ranges[2].1).enumerate() {
            let dz = dist[2][kk];
            for (jj, j) in (ranges[1].0..=ranges[1].1).enumerate() {
                let dy = dist[1][jj];
                let dyz2 = dy * dy + dz * dz;
                let overlap_yz = dy <= half && dz <= half;
                if dyz2 > m2 && !overlap_yz {
                    continue;
                }
                let row = self.index([0, j, k]);
                for (ii, i) in (ranges[0].0..=ranges[0].1).enumerate() {
                    let dx = dist[0][ii];
                    if dx * dx + dyz2 <= m2 || (overlap_yz && dx <= half) {
                        self.set(row + i);
                    }
                }
            }
        }
    }

    fn rasterize_prism(&mut self, prism: &super::obstacles::Prism) {
        let r = self.resolution_m;
        // A voxel overlapping the prism has its centre within half a voxel diagonal; the
        // half-voxel threshold used here keeps thin zones without growing thick ones by more
        // than the margin asks.
        let threshold = self.margin_m.max(0.5 * r);
        let (lo_ne, hi_ne) = prism.footprint_bounds_ne_m();
        let lo = Vector3::new(lo_ne.x, lo_ne.y, prism.top_down_m);
        let hi = Vector3::new(hi_ne.x, hi_ne.y, prism.bottom_down_m);
        let mut ranges = [(0usize, 0usize); 3];
        for a in 0..3 {
            let o = self.origin_ned_m[a];
            let Some(range) =
                centre_range(o, r, self.dims[a], lo[a] - threshold, hi[a] + threshold)
            else {
                return;
            };
            ranges[a] = range;
        }
        for k in ranges[2].0..=ranges[2].1 {
            for j in ranges[1].0..=ranges[1].1 {
                for i in ranges[0].0..=ranges[0].1 {
                    let v = [i, j, k];
                    if prism.signed_distance_m(&self.center_ned_m(v)) <= threshold {
                        let idx = self.index(v);
                        self.set(idx);
                    }
                }
            }
        }
    }

    fn set(&mut self, idx: usize) {
        self.bits[idx >> 6] |= 1 << (idx & 63);
    }

    fn clear_run(&mut self, start: usize, len: usize) {
        let mut i = start;
        let end = start + len;
        while i < end {
            let word = i >> 6;
            let bit = i & 63;
            let n = (64 - bit).min(end - i);
            let mask = if n == 64 {
                u64::MAX
            } else {
                ((1u64 << n) - 1) << bit
            };
            self.bits[word] &= !mask;
            i += n;
        }
    }

    /// Occupancy of a padded index (the border is occupied).
    #[inline]
    pub(crate) fn occupied_index(&self, idx: usize) -> bool {
        (self.bits[idx >> 6] >> (idx & 63)) & 1 == 1
    }

    /// The padded array index of a voxel.
    #[inline]
    pub(crate) fn index(&self, v: Voxel) -> usize {
        (v[0] + 1) + (v[1] + 1) * self.strides[1] + (v[2] + 1) * self.strides[2]
    }

    /// The voxel of a padded array index inside the grid (not the border).
    #[inline]
    pub(crate) fn voxel_of_index(&self, idx: usize) -> Voxel {
        let k = idx / self.strides[2];
        let rem = idx - k * self.strides[2];
        let j = rem / self.strides[1];
        let i = rem - j * self.strides[1];
        [i - 1, j - 1, k - 1]
    }

    /// The occupancy bits, padded index order (bits past the array are set).
    pub(crate) fn words(&self) -> &[u64] {
        &self.bits
    }

    pub(crate) fn strides(&self) -> [usize; 3] {
        self.strides
    }

    /// A grid of `dims` voxels of edge `resolution_m` from `origin_ned_m`, occupied where
    /// `occupied` says (a map the vehicle builds itself, [`super::explore::LocalMap`]);
    /// `margin_m` is what the occupancy stands for (the inflation it was built with), checked
    /// against the plan's parameters like a built grid's.
    pub fn from_predicate(
        origin_ned_m: Vector3<f64>,
        resolution_m: f64,
        margin_m: f64,
        dims: [usize; 3],
        mut occupied: impl FnMut(Voxel) -> bool,
    ) -> Result<Self, PlanError> {
        let voxels = dims[0] * dims[1] * dims[2];
        if voxels == 0 || voxels > MAX_VOXELS {
            return Err(PlanError::GridTooLarge {
                voxels: voxels as f64,
                limit: MAX_VOXELS,
            });
        }
        let mut grid = Self::all_occupied(origin_ned_m, resolution_m, margin_m, dims);
        for k in 0..dims[2] {
            for j in 0..dims[1] {
                let row = grid.index([0, j, k]);
                grid.clear_run(row, dims[0]);
                for i in 0..dims[0] {
                    if occupied([i, j, k]) {
                        grid.set(row + i);
                    }
                }
            }
        }
        Ok(grid)
    }

    /// Length of the padded array (border included).
    pub(crate) fn padded_len(&self) -> usize {
        self.padded_len
    }

    /// Voxel edge, m.
    pub fn resolution_m(&self) -> f64 {
        self.resolution_m
    }

    /// Inflation margin the grid was built with, m.
    pub fn margin_m(&self) -> f64 {
        self.margin_m
    }

    /// The NED minimum corner of voxel `[0, 0, 0]` (the bounds' minimum corner).
    pub fn origin_ned_m(&self) -> Vector3<f64> {
        self.origin_ned_m
    }

    /// Voxels along north, east, down.
    pub fn dims(&self) -> [usize; 3] {
        self.dims
    }

    pub fn voxel_count(&self) -> usize {
        self.dims[0] * self.dims[1] * self.dims[2]
    }

    /// Occupied voxels inside the grid (the border not counted).
    pub fn occupied_count(&self) -> usize {
        let border = self.padded_len - self.voxel_count();
        let ones: usize = self.bits.iter().map(|w| w.count_ones() as usize).sum();
        // Bits past the padded array in the last word are set too.
        ones - border - (self.bits.len() * 64 - self.padded_len)
    }

    /// Heap bytes of the occupancy bits.
    pub fn memory_bytes(&self) -> usize {
        self.bits.len() * std::mem::size_of::<u64>()
    }

    /// The voxel containing `p`, if inside the grid.
    pub fn voxel_of(&self, p_ned_m: &Vector3<f64>) -> Option<Voxel> {
        voxel_containing(&self.origin_ned_m, self.resolution_m, self.dims, p_ned_m)
    }

    pub fn center_ned_m(&self, v: Voxel) -> Vector3<f64> {
        voxel_centre(&self.origin_ned_m, self.resolution_m, v)
    }

    /// Voxels outside the grid count as occupied.
    pub fn is_occupied(&self, v: Voxel) -> bool {
        if (0..3).any(|a| v[a] >= self.dims[a]) {
            return true;
        }
        self.occupied_index(self.index(v))
    }

    /// `p` is inside the grid, in a free voxel.
    pub fn is_free_at(&self, p_ned_m: &Vector3<f64>) -> bool {
        self.voxel_of(p_ned_m)
            .is_some_and(|v| !self.occupied_index(self.index(v)))
    }

    /// The free voxel among `v`'s 26 neighbours whose centre is nearest to `p_ned_m` (ties: the
    /// first in index order), if any.
    pub fn nearest_free_neighbour(&self, v: Voxel, p_ned_m: &Vector3<f64>) -> Option<Voxel> {
        let mut best: Option<(f64, Voxel)> = None;
        for di in -1i64..=1 {
            for dj in -1i64..=1 {
                for dk in -1i64..=1 {
                    let n = [v[0] as i64 + di, v[1] as i64 + dj, v[2] as i64 + dk];
                    if n.iter().any(|&c| c < 0) {
                        continue;
                    }
                    let n = [n[0] as usize, n[1] as usize, n[2] as usize];
                    if self.is_occupied(n) {
                        continue;
                    }
                    let d = (self.center_ned_m(n) - p_ned_m).norm();
                    if best.is_none_or(|(b, _)| d < b) {
                        best = Some((d, n));
                    }
                }
            }
        }
        best.map(|(_, n)| n)
    }

    /// Every point of the segment sampled at a quarter voxel (ends included) is in a free voxel.
    pub fn segment_is_free(&self, a_ned_m: &Vector3<f64>, b_ned_m: &Vector3<f64>) -> bool {
        let d = b_ned_m - a_ned_m;
        let n = (d.norm() / (0.25 * self.resolution_m)).ceil().max(1.0) as usize;
        (0..=n).all(|s| self.is_free_at(&(a_ned_m + d * (s as f64 / n as f64))))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use missions::world::World;

    fn map(blocks: Vec<Aabb>) -> KnownMap {
        KnownMap {
            bounds: Aabb {
                min_ned_m: Vector3::new(0.0, 0.0, -3.0),
                max_ned_m: Vector3::new(10.0, 5.0, 0.0),
            },
            blocks,
            prisms: Vec::new(),
        }
    }

    fn cube(lo: [f64; 3], hi: [f64; 3]) -> Aabb {
        Aabb {
            min_ned_m: Vector3::from(lo),
            max_ned_m: Vector3::from(hi),
        }
    }

    /// The rule of the module doc, evaluated voxel by voxel.
    fn occupied_by_definition(map: &KnownMap, g: &OccupancyGrid, v: Voxel) -> bool {
        let c = g.center_ned_m(v);
        let r = g.resolution_m();
        let walls = -map.bounds.signed_distance_m(&c) <= g.margin_m();
        let blocks = map.blocks.iter().any(|b| {
            let overlaps = (0..3).all(|a| {
                let d = (b.min_ned_m[a] - c[a]).max(c[a] - b.max_ned_m[a]);
                d <= 0.5 * r + 1e-12
            });
            overlaps || b.signed_distance_m(&c) <= g.margin_m() + 1e-12
        });
        walls || blocks
    }

    #[test]
    fn every_voxel_follows_the_inflation_rule() {
        let m = map(vec![
            cube([2.0, 1.0, -3.0], [2.1, 4.0, 0.0]),
            cube([6.3, 0.2, -2.0], [7.7, 1.4, -1.1]),
            cube([9.5, 4.5, -0.5], [12.0, 6.0, 1.0]),
        ]);
        for (res, margin) in [
            (0.25, 0.2),
            (0.1, 0.2),
            (0.3, 0.05),
            (0.5, 0.0),
            (0.2, 0.57),
        ] {
            let g = OccupancyGrid::build(&m, res, margin).unwrap();
            let [nx, ny, nz] = g.dims();
            let mut occupied = 0;
            for k in 0..nz {
                for j in 0..ny {
                    for i in 0..nx {
                        let want = occupied_by_definition(&m, &g, [i, j, k]);
                        assert_eq!(
                            g.is_occupied([i, j, k]),
                            want,
                            "res {res} margin {margin} voxel {:?} centre {}",
                            [i, j, k],
                            g.center_ned_m([i, j, k])
                        );
                        occupied += usize::from(want);
                    }
                }
            }
            assert_eq!(g.occupied_count(), occupied);
        }
    }

    #[test]
    fn dimensions_cover_the_bounds_and_points_map_to_their_voxel() {
        let g = OccupancyGrid::build(&map(vec![]), 0.1, 0.2).unwrap();
        assert_eq!(g.dims(), [100, 50, 30]);
        let g = OccupancyGrid::build(&map(vec![]), 0.3, 0.0).unwrap();
        // 10 / 0.3 = 33.3: 34 voxels, the last one's centre (10.05) is outside: occupied.
        assert_eq!(g.dims(), [34, 17, 10]);
        assert!(g.is_occupied([33, 5, 5]));
        assert!(!g.is_occupied([32, 5, 5]));
        let p = Vector3::new(1.05, 2.95, -0.01);
        let v = g.voxel_of(&p).unwrap();
        assert_eq!(v, [3, 9, 9]);
        assert!((g.center_ned_m(v) - p).abs().max() <= 0.15 + 1e-12);
        assert!(g.voxel_of(&Vector3::new(-0.01, 1.0, -1.0)).is_none());
        assert!(!g.is_free_at(&Vector3::new(5.0, 2.0, 0.5)));
        assert!(g.is_occupied([0, 0, 100]));
    }

    #[test]
    fn a_thin_wall_is_kept_at_any_margin_and_blocks_segments() {
        // 0.1 m thick at 0.5 m voxels, no margin: no voxel centre falls inside it.
        let wall = cube([4.6, -1.0, -4.0], [4.7, 6.0, 1.0]);
        let m = map(vec![wall]);
        let g = OccupancyGrid::build(&m, 0.5, 0.0).unwrap();
        let a = Vector3::new(2.0, 2.5, -1.5);
        let b = Vector3::new(8.0, 2.5, -1.5);
        assert!(g.is_free_at(&a) && g.is_free_at(&b));
        assert!(!g.segment_is_free(&a, &b));
        assert!(g.segment_is_free(&a, &Vector3::new(4.0, 1.0, -1.0)));
    }

    #[test]
    fn memory_is_one_bit_per_voxel() {
        let world = World::parse(
            r#"{"bounds": {"extents": [0, 10, 0, 10, 0, 3]}, "blocks": []}"#,
            "m.json",
        )
        .unwrap();
        let g = OccupancyGrid::build(&KnownMap::from_world(&world), 0.1, 0.2).unwrap();
        assert_eq!(g.voxel_count(), 300_000);
        assert!(g.memory_bytes() <= (102 * 102 * 32) / 8 + 8);
    }

    #[test]
    fn bad_parameters_and_huge_grids_are_refused() {
        let m = map(vec![]);
        assert!(matches!(
            OccupancyGrid::build(&m, 0.0, 0.2),
            Err(PlanError::InvalidParameter {
                name: "resolution_m",
                ..
            })
        ));
        assert!(matches!(
            OccupancyGrid::build(&m, 0.25, -0.1),
            Err(PlanError::InvalidParameter {
                name: "margin_m",
                ..
            })
        ));
        assert!(matches!(
            OccupancyGrid::build(&m, 0.001, 0.2),
            Err(PlanError::GridTooLarge { .. })
        ));
    }

    #[test]
    fn prisms_are_inflated_like_blocks() {
        use super::super::obstacles::{Footprint, Prism};
        use nalgebra::Vector2;
        let zone = Prism {
            footprint: Footprint::Circle {
                center_ne_m: Vector2::new(5.0, 2.5),
                radius_m: 1.0,
            },
            top_down_m: f64::NEG_INFINITY,
            bottom_down_m: f64::INFINITY,
        };
        let m = map(vec![]).with_prisms(vec![zone.clone()]).unwrap();
        let g = OccupancyGrid::build(&m, 0.1, 0.3).unwrap();
        let [nx, ny, nz] = g.dims();
        for k in 0..nz {
            for j in 0..ny {
                for i in 0..nx {
                    let c = g.center_ned_m([i, j, k]);
                    let walls = -m.bounds.signed_distance_m(&c) <= 0.3;
                    let d = zone.signed_distance_m(&c);
                    if !walls {
                        assert_eq!(g.is_occupied([i, j, k]), d <= 0.3, "{c}");
                    }
                }
            }
        }
    }
}
