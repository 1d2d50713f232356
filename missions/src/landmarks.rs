//! The visual landmarks of a world: the points a camera can track, derived from the parsed world
//! file alone, so that the simulator (which renders them) and the autopilot (which knows the
//! map, as seed 2's course VIO did) agree on every landmark's id and position.
//!
//! * With a world: points on every block face and on the bounds' inner faces (walls, floor,
//!   ceiling), on a grid of `spacing_m` aligned with the world's origin (cell centres, so a face
//!   smaller than the spacing still gets its centre), 1 mm off the face on its outer side, and
//!   only those inside the bounds. Ids are indices into [`LandmarkMap::points`]. Faces hidden
//!   inside another block produce points too; the camera's occlusion check hides them.
//! * Without a world: the ground plane (NED z = 0) as an unbounded grid of `spacing_m`; the id
//!   encodes the grid cell ([`ground_id`]), bit 31 set.
//!
//! Positions are NED from home, m.

use nalgebra::Vector3;

use crate::world::{Aabb, World};

/// Landmark spacing on a world's faces, m (seed 2's course: about this finely).
pub const WORLD_SPACING_M: f64 = 0.75;
/// Landmark spacing of the open ground without a world, m (grass and gravel are textured
/// finely; 0.5 m gives a downward camera at 1 m a few features).
pub const GROUND_SPACING_M: f64 = 0.5;

/// Ground-grid ids have this bit set.
const GROUND_FLAG: u32 = 1 << 31;
/// Ground-grid cell indices are stored offset by this (15 bits each: +-16383 cells).
const GROUND_OFFSET: i64 = 1 << 14;
/// Offset of a landmark from its face, m.
const FACE_OFFSET_M: f64 = 1e-3;
/// Bucket size of the spatial index, m.
const BUCKET_M: f64 = 1.0;

/// The id of ground cell `(i, j)` (north, east; at `(i, j) * spacing`), if within range.
pub fn ground_id(i: i64, j: i64) -> Option<u32> {
    let (a, b) = (i + GROUND_OFFSET, j + GROUND_OFFSET);
    let range = 0..(2 * GROUND_OFFSET);
    (range.contains(&a) && range.contains(&b))
        .then_some(GROUND_FLAG | ((a as u32) << 15) | b as u32)
}

/// See the module docs.
#[derive(Debug, Clone)]
pub struct LandmarkMap {
    spacing_m: f64,
    /// The world's landmarks (empty without a world: the ground grid instead).
    points: Vec<Vector3<f64>>,
    ground: bool,
    /// Spatial index over north-east buckets of [`BUCKET_M`]: origin, size, ids per bucket.
    origin_ne_m: [f64; 2],
    dims: [usize; 2],
    buckets: Vec<Vec<u32>>,
}

impl LandmarkMap {
    /// The landmarks both processes use: `world`'s at [`WORLD_SPACING_M`], else the ground's
    /// at [`GROUND_SPACING_M`].
    pub fn stock(world: Option<&World>) -> Self {
        Self::new(
            world,
            if world.is_some() {
                WORLD_SPACING_M
            } else {
                GROUND_SPACING_M
            },
        )
    }

    /// The landmarks of `world` (the ground grid without one), `spacing_m > 0`.
    pub fn new(world: Option<&World>, spacing_m: f64) -> Self {
        assert!(
            spacing_m > 0.0 && spacing_m.is_finite(),
            "landmark spacing must be positive"
        );
        let Some(w) = world else {
            return Self {
                spacing_m,
                points: Vec::new(),
                ground: true,
                origin_ne_m: [0.0; 2],
                dims: [0; 2],
                buckets: Vec::new(),
            };
        };
        let mut points = Vec::new();
        let keep = w.bounds.grown(1e-2);
        for b in &w.blocks {
            face_points(&b.aabb, spacing_m, 1.0, &mut points);
        }
        // The bounds' inner faces: points offset inwards.
        face_points(&w.bounds, spacing_m, -1.0, &mut points);
        points.retain(|p| keep.contains(p));
        let origin_ne_m = [w.bounds.min_ned_m.x, w.bounds.min_ned_m.y];
        let size = w.bounds.size_m();
        let dims = [
            (size.x / BUCKET_M).ceil().max(1.0) as usize,
            (size.y / BUCKET_M).ceil().max(1.0) as usize,
        ];
        let mut map = Self {
            spacing_m,
            points,
            ground: false,
            origin_ne_m,
            dims,
            buckets: vec![Vec::new(); dims[0] * dims[1]],
        };
        for (id, p) in map.points.iter().enumerate() {
            let k = map.bucket(p.x, p.y);
            map.buckets[k].push(id as u32);
        }
        map
    }

    pub fn spacing_m(&self) -> f64 {
        self.spacing_m
    }

    /// The world's landmarks (empty for the ground grid).
    pub fn points(&self) -> &[Vector3<f64>] {
        &self.points
    }

    fn bucket_index(&self, v: f64, axis: usize) -> usize {
        (((v - self.origin_ne_m[axis]) / BUCKET_M).floor().max(0.0) as usize)
            .min(self.dims[axis] - 1)
    }

    fn bucket(&self, n: f64, e: f64) -> usize {
        self.bucket_index(n, 0) * self.dims[1] + self.bucket_index(e, 1)
    }

    /// Position of landmark `id`, NED m (`None`: no such landmark).
    pub fn position(&self, id: u32) -> Option<Vector3<f64>> {
        if self.ground {
            if id & GROUND_FLAG == 0 {
                return None;
            }
            let a = i64::from((id >> 15) & 0x7fff) - GROUND_OFFSET;
            let b = i64::from(id & 0x7fff) - GROUND_OFFSET;
            Some(Vector3::new(
                a as f64 * self.spacing_m,
                b as f64 * self.spacing_m,
                0.0,
            ))
        } else {
            self.points.get(id as usize).copied()
        }
    }

    /// Every landmark within `radius_m` of `centre` (ids ascending for the world; row by row for
    /// the ground), appended to `out` as (id, position).
    pub fn within(&self, centre: &Vector3<f64>, radius_m: f64, out: &mut Vec<(u32, Vector3<f64>)>) {
        let r2 = radius_m * radius_m;
        if self.ground {
            // The disc the sphere cuts from the ground plane.
            let h2 = r2 - centre.z * centre.z;
            if h2 <= 0.0 {
                return;
            }
            let h = h2.sqrt();
            let s = self.spacing_m;
            let (i0, i1) = (
                ((centre.x - h) / s).ceil() as i64,
                ((centre.x + h) / s).floor() as i64,
            );
            let (j0, j1) = (
                ((centre.y - h) / s).ceil() as i64,
                ((centre.y + h) / s).floor() as i64,
            );
            for i in i0..=i1 {
                for j in j0..=j1 {
                    let p = Vector3::new(i as f64 * s, j as f64 * s, 0.0);
                    if (p - centre).norm_squared() <= r2 {
                        if let Some(id) = ground_id(i, j) {
                            out.push((id, p));
                        }
                    }
                }
            }
            return;
        }
        let start = out.len();
        let (n0, n1) = (
            self.bucket_index(centre.x - radius_m, 0),
            self.bucket_index(centre.x + radius_m, 0),
        );
        let (e0, e1) = (
            self.bucket_index(centre.y - radius_m, 1),
            self.bucket_index(centre.y + radius_m, 1),
        );
        for n in n0..=n1 {
            for e in e0..=e1 {
                for &id in &self.buckets[n * self.dims[1] + e] {
                    let p = self.points[id as usize];
                    if (p - centre).norm_squared() <= r2 {
                        out.push((id, p));
                    }
                }
            }
        }
        out[start..].sort_unstable_by_key(|(id, _)| *id);
    }
}

/// Grid coordinates along `[lo, hi]`: cell centres of `spacing` aligned with 0, or the middle
/// when no centre falls inside.
fn grid_along(lo: f64, hi: f64, spacing: f64) -> Vec<f64> {
    let first = ((lo / spacing) - 0.5).ceil() as i64;
    let last = ((hi / spacing) - 0.5).floor() as i64;
    if last < first {
        return vec![0.5 * (lo + hi)];
    }
    (first..=last).map(|k| (k as f64 + 0.5) * spacing).collect()
}

/// Points on the six faces of `b`, offset by `side * FACE_OFFSET_M` along each face's outward
/// normal.
fn face_points(b: &Aabb, spacing: f64, side: f64, out: &mut Vec<Vector3<f64>>) {
    for axis in 0..3 {
        let (u, v) = ((axis + 1) % 3, (axis + 2) % 3);
        let us = grid_along(b.min_ned_m[u], b.max_ned_m[u], spacing);
        let vs = grid_along(b.min_ned_m[v], b.max_ned_m[v], spacing);
        for (face, normal) in [(b.min_ned_m[axis], -1.0), (b.max_ned_m[axis], 1.0)] {
            for &a in &us {
                for &c in &vs {
                    let mut p = Vector3::zeros();
                    p[axis] = face + normal * side * FACE_OFFSET_M;
                    p[u] = a;
                    p[v] = c;
                    out.push(p);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn room() -> World {
        World::parse(
            r#"{"bounds": {"extents": [0, 6, 0, 6, 0, 3]},
                "blocks": [{"extents": [2, 3, 2, 3, 0, 3], "color": [1, 0, 0]}]}"#,
            "room.json",
        )
        .unwrap()
    }

    #[test]
    fn world_landmarks_lie_on_faces_inside_the_bounds_and_are_found_by_id_and_by_range() {
        let w = room();
        let m = LandmarkMap::new(Some(&w), 0.75);
        assert!(m.points().len() > 100, "{}", m.points().len());
        for p in m.points() {
            assert!(w.bounds.grown(1e-2).contains(p));
            let on_block = w.blocks[0].aabb.signed_distance_m(p).abs() < 2e-3;
            let on_wall = w.wall_clearance_m(p) < 2e-3;
            assert!(on_block || on_wall, "{p}");
        }
        let c = Vector3::new(1.0, 1.0, -1.5);
        let mut near = Vec::new();
        m.within(&c, 2.0, &mut near);
        let brute: Vec<u32> = (0..m.points().len() as u32)
            .filter(|&i| (m.points()[i as usize] - c).norm() <= 2.0)
            .collect();
        assert_eq!(near.iter().map(|x| x.0).collect::<Vec<_>>(), brute);
        assert!(!brute.is_empty());
        assert_eq!(m.position(brute[0]), Some(m.points()[brute[0] as usize]));
        assert_eq!(m.position(u32::MAX), None);
    }

    #[test]
    fn the_ground_grid_round_trips_ids_and_cuts_the_sphere() {
        let m = LandmarkMap::new(None, 0.5);
        let mut near = Vec::new();
        m.within(&Vector3::new(10.2, -3.1, -3.0), 5.0, &mut near);
        // A disc of radius 4 m: about pi 16 / 0.25 = 201 points.
        assert!((180..=220).contains(&near.len()), "{}", near.len());
        for (id, p) in &near {
            assert_eq!(m.position(*id), Some(*p));
            assert_eq!(p.z, 0.0);
        }
        let before = near.len();
        // 6 m up, the 5 m sphere does not reach the ground.
        m.within(&Vector3::new(0.0, 0.0, -6.0), 5.0, &mut near);
        assert_eq!(near.len(), before);
        assert_eq!(m.position(5), None);
        assert!(ground_id(-16384, 16383).is_some() && ground_id(16384, 0).is_none());
    }
}
