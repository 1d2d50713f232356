//! The stereo camera: a rectified pair fixed to the body (the vehicle file's shared `[camera]`
//! table, [`StereoCamera`]) that reports, per frame, the world's visual landmarks
//! ([`LandmarkMap::stock`]) it sees in both images, as a VIO front end's tracker would: each
//! with its landmark's persistent id and its pixel coordinates in the left and right images.
//!
//! # The model
//!
//! * Frames are taken at `rate_hz` on the frame clock (the first lockstep frame at or after each
//!   multiple of the period), from the TRUE pose of that frame, and delivered `latency_s` later
//!   (with the first lockstep frame at or after capture + latency, a small FIFO between), still
//!   stamped with the capture time.
//! * Candidates: the landmarks within `max_range_m` of the left camera's centre (NED: position +
//!   attitude * [`StereoCamera::left_origin_frd_m`]). A landmark is seen when its distance
//!   from that centre (Euclidean, not depth) is within `[min_range_m, max_range_m]`, it is in
//!   front of the camera, its projections in BOTH images (each camera projecting from its own
//!   centre: [`StereoCamera::project`]) are inside the image, and the segment from the left
//!   camera's centre to it passes through no block (the range sensor's slab test, stopped
//!   0.1 mm short of the landmark, against the blocks within the maximum range). Landmarks
//!   sit 1 mm off their face, so their own block does not hide them while a face flush
//!   against another block (a wall's face behind a block standing on it) is hidden by it; a
//!   camera inside a block sees nothing, one on its surface (the vehicle standing on a block's
//!   top) is hidden by it only along rays into it. The world's bounds hide nothing (the camera is inside
//!   them). Without a world: the ground grid (NED z = 0) alone, nothing occludes it.
//! * At most `max_features` per frame, spread over the image: the left image is cut into
//!   [`GRID_COLS`] x [`GRID_ROWS`] cells (row by row from the top left); in each cell the
//!   landmarks are ordered nearest first (distance from the camera, then id); the frame takes
//!   the nearest of every cell in cell order, then the second nearest of every cell, and so on
//!   until it is full. Frames with at most `max_features` seen keep all of them in the map's
//!   order (ids ascending for a world, row by row for the ground). Deterministic: a function
//!   of the pose alone.
//! * Noise: independent N(0, `pixel_sigma_px`) on u_left, v_left, u_right and v_right of every
//!   feature kept (drawn in the frame's order from the camera's own stream), the noisy
//!   coordinates clamped into the image (the tracker reports nothing outside it).
//!
//! Pure: the pose in, a [`FeatureFrame`] out; the world and its landmarks given once.

use std::collections::VecDeque;

use link::rng::Rng;
use link::vision::{Feature, FeatureFrame, StereoCamera};
use missions::landmarks::LandmarkMap;
use missions::world::{Aabb, World};
use nalgebra::{UnitQuaternion, Vector2, Vector3};

use crate::params::CameraParams;
use crate::range::ray_box;

/// Columns of the image grid the features are spread over.
pub const GRID_COLS: usize = 6;
/// Rows of the image grid the features are spread over.
pub const GRID_ROWS: usize = 4;
/// The occlusion test stops this short of the landmark, m.
const OCCLUSION_MARGIN_M: f64 = 1e-4;

/// A landmark seen, before the cap and the noise.
#[derive(Debug, Clone, Copy)]
struct Seen {
    id: u32,
    range_m: f64,
    left_px: Vector2<f64>,
    right_px: Vector2<f64>,
}

/// The stereo camera with its clock, latency queue and noise.
#[derive(Debug, Clone)]
pub struct StereoCameraSensor {
    geometry: StereoCamera,
    p: CameraParams,
    rng: Rng,
    landmarks: LandmarkMap,
    blocks: Vec<Aabb>,
    period_us: u64,
    latency_us: u64,
    next_us: u64,
    /// Frames taken, with the time they are due.
    queue: VecDeque<(u64, FeatureFrame)>,
    /// Scratch: the candidates of a frame.
    candidates: Vec<(u32, Vector3<f64>)>,
    /// Frames taken.
    pub captured: u64,
    /// Frames delivered.
    pub frames: u64,
    /// Features in the frames delivered.
    pub features: u64,
}

impl StereoCameraSensor {
    /// A camera of `geometry` (validated by the caller: [`StereoCamera::validate`]) looking at
    /// `world`'s landmarks (the ground grid's without one), its noise from `rng`.
    pub fn new(geometry: StereoCamera, p: CameraParams, world: Option<&World>, rng: Rng) -> Self {
        Self {
            geometry,
            period_us: (1e6 / p.rate_hz).round().max(1.0) as u64,
            latency_us: (p.latency_s * 1e6).round() as u64,
            next_us: 0,
            p,
            rng,
            landmarks: LandmarkMap::stock(world),
            blocks: world
                .map(|w| w.blocks.iter().map(|b| b.aabb).collect())
                .unwrap_or_default(),
            queue: VecDeque::new(),
            candidates: Vec::new(),
            captured: 0,
            frames: 0,
            features: 0,
        }
    }

    pub fn params(&self) -> &CameraParams {
        &self.p
    }

    pub fn geometry(&self) -> &StereoCamera {
        &self.geometry
    }

    pub fn landmarks(&self) -> &LandmarkMap {
        &self.landmarks
    }

    /// Takes a frame when one is due at `time_us` (from the pose given: NED from home, body to
    /// NED) and returns the frame due for delivery at `time_us`, if any (one per call, oldest
    /// first).
    pub fn sample(
        &mut self,
        time_us: u64,
        pos_ned_m: &Vector3<f64>,
        attitude: &UnitQuaternion<f64>,
    ) -> Option<FeatureFrame> {
        if time_us >= self.next_us {
            self.next_us += self.period_us;
            if self.next_us <= time_us {
                // Called after a gap (not in lockstep): the clock restarts here.
                self.next_us = time_us + self.period_us;
            }
            let frame = self.capture(time_us, pos_ned_m, attitude);
            self.captured += 1;
            self.queue.push_back((time_us + self.latency_us, frame));
        }
        match self.queue.front() {
            Some((due, _)) if *due <= time_us => {
                let (_, frame) = self.queue.pop_front()?;
                self.frames += 1;
                self.features += frame.features.len() as u64;
                Some(frame)
            }
            _ => None,
        }
    }

    /// The frame seen from this pose now (no clock, no latency; the noise drawn).
    pub fn capture(
        &mut self,
        time_us: u64,
        pos_ned_m: &Vector3<f64>,
        attitude: &UnitQuaternion<f64>,
    ) -> FeatureFrame {
        let seen = self.visible(pos_ned_m, attitude);
        let kept = select(&self.geometry, seen, self.p.max_features);
        let sigma = self.p.pixel_sigma_px;
        let (w, h) = (
            f64::from(self.geometry.width_px),
            f64::from(self.geometry.height_px),
        );
        // Just inside the image: the wire's 1/16 px below the far edge.
        let clamp = |v: Vector2<f64>| {
            Vector2::new(
                v.x.clamp(0.0, w - 1.0 / 16.0),
                v.y.clamp(0.0, h - 1.0 / 16.0),
            )
        };
        let features = kept
            .iter()
            .map(|s| {
                let mut n = [0.0; 4];
                for v in &mut n {
                    *v = sigma * self.rng.normal();
                }
                Feature {
                    id: s.id,
                    left_px: clamp(s.left_px + Vector2::new(n[0], n[1])),
                    right_px: clamp(s.right_px + Vector2::new(n[2], n[3])),
                }
            })
            .collect();
        FeatureFrame { time_us, features }
    }

    /// The landmarks seen from this pose, exact (the map's order).
    fn visible(&mut self, pos_ned_m: &Vector3<f64>, attitude: &UnitQuaternion<f64>) -> Vec<Seen> {
        let g = &self.geometry;
        let centre = pos_ned_m + attitude * g.left_origin_frd_m();
        // NED offsets from the left camera's centre to its frame.
        let ned_to_cam =
            g.camera_axes_frd().transpose() * attitude.to_rotation_matrix().matrix().transpose();
        let (min, max) = (g.min_range_m, g.max_range_m);
        let near: Vec<&Aabb> = self
            .blocks
            .iter()
            .filter(|b| (b.closest_point(&centre) - centre).norm() <= max)
            .collect();
        self.candidates.clear();
        self.landmarks.within(&centre, max, &mut self.candidates);
        let mut seen = Vec::new();
        for &(id, p) in &self.candidates {
            let d = p - centre;
            let range_m = d.norm();
            if !(min..=max).contains(&range_m) {
                continue;
            }
            let Some((left_px, right_px)) = g.project(&(ned_to_cam * d)) else {
                continue;
            };
            if !(g.in_image(&left_px) && g.in_image(&right_px)) {
                continue;
            }
            let dir = d / range_m;
            let inv = Vector3::new(1.0 / dir.x, 1.0 / dir.y, 1.0 / dir.z);
            let t_max = range_m - OCCLUSION_MARGIN_M;
            // A camera touching a block (the vehicle standing on its top) is hidden by it only
            // along rays that go into it.
            let step = centre + dir * 1e-4;
            if near.iter().any(|b| {
                ray_box(&centre, &inv, b, t_max)
                    .is_some_and(|t| t > 1e-6 || b.signed_distance_m(&step) < 0.0)
            }) {
                continue;
            }
            seen.push(Seen {
                id,
                range_m,
                left_px,
                right_px,
            });
        }
        seen
    }
}

/// The image cell of a left-image pixel (row by row from the top left).
fn cell(g: &StereoCamera, px: &Vector2<f64>) -> usize {
    let col = (px.x * GRID_COLS as f64 / f64::from(g.width_px)) as usize;
    let row = (px.y * GRID_ROWS as f64 / f64::from(g.height_px)) as usize;
    row.min(GRID_ROWS - 1) * GRID_COLS + col.min(GRID_COLS - 1)
}

/// At most `max` of `seen`, spread over the image (the module docs' rule).
fn select(g: &StereoCamera, seen: Vec<Seen>, max: usize) -> Vec<Seen> {
    if seen.len() <= max {
        return seen;
    }
    let mut cells: Vec<Vec<Seen>> = vec![Vec::new(); GRID_COLS * GRID_ROWS];
    for s in seen {
        cells[cell(g, &s.left_px)].push(s);
    }
    for c in &mut cells {
        c.sort_by(|a, b| a.range_m.total_cmp(&b.range_m).then(a.id.cmp(&b.id)));
    }
    let mut out = Vec::with_capacity(max);
    for k in 0.. {
        let mut any = false;
        for c in &cells {
            if let Some(s) = c.get(k) {
                any = true;
                out.push(*s);
                if out.len() == max {
                    return out;
                }
            }
        }
        if !any {
            break;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use missions::world::Block;
    use std::f64::consts::FRAC_PI_2;

    /// A 20 x 20 x 4 m room (NED: north 0..20, east 0..20, down -4..0).
    fn room() -> World {
        World::parse(
            r#"{"bounds": {"extents": [0, 20, 0, 20, 0, 4]}, "blocks": []}"#,
            "room.json",
        )
        .unwrap()
    }

    fn block(min: [f64; 3], max: [f64; 3]) -> Block {
        Block {
            aabb: Aabb {
                min_ned_m: Vector3::from(min),
                max_ned_m: Vector3::from(max),
            },
            color_rgb: None,
        }
    }

    fn exact() -> CameraParams {
        CameraParams {
            pixel_sigma_px: 0.0,
            max_features: 255,
            ..CameraParams::default()
        }
    }

    fn wide() -> StereoCamera {
        StereoCamera {
            max_range_m: 12.0,
            ..StereoCamera::default()
        }
    }

    fn level() -> UnitQuaternion<f64> {
        UnitQuaternion::identity()
    }

    fn yaw(rad: f64) -> UnitQuaternion<f64> {
        UnitQuaternion::from_euler_angles(0.0, 0.0, rad)
    }

    /// The true (exact) projection and range of landmark `id` from the pose.
    fn truth(
        s: &StereoCameraSensor,
        id: u32,
        pos: &Vector3<f64>,
        q: &UnitQuaternion<f64>,
    ) -> (Vector2<f64>, Vector2<f64>, f64) {
        let g = s.geometry();
        let p = s.landmarks().position(id).unwrap();
        let body = q.inverse_transform_vector(&(p - pos));
        let (l, r) = g.project(&g.body_to_camera(&body)).unwrap();
        let range = (p - (pos + q * g.left_origin_frd_m())).norm();
        (l, r, range)
    }

    #[test]
    fn a_block_hides_the_wall_behind_it_and_the_rest_is_seen() {
        // Yawed 90 deg right (facing east) from (10, 12, -2): the east wall (y = 20) 8 m
        // ahead, the floor and the ceiling.
        let pos = Vector3::new(10.0, 12.0, -2.0);
        let q = yaw(FRAC_PI_2);
        let open_world = room();
        let mut open = StereoCameraSensor::new(wide(), exact(), Some(&open_world), Rng::new(1));
        // A 1 m pillar 3 m ahead, floor to ceiling.
        let mut w = room();
        w.blocks.push(block([9.5, 15.0, -4.0], [10.5, 16.0, 0.0]));
        let mut pillar = StereoCameraSensor::new(wide(), exact(), Some(&w), Rng::new(1));
        // The landmarks seen, by position (the ids differ: the pillar's come first).
        let seen = |s: &mut StereoCameraSensor| -> Vec<Vector3<f64>> {
            let f = s.capture(0, &pos, &q);
            f.features
                .iter()
                .map(|x| s.landmarks().position(x.id).unwrap())
                .collect()
        };
        let (a, b) = (seen(&mut open), seen(&mut pillar));
        assert!(a.len() > 50, "{}", a.len());
        let wall = |p: &&Vector3<f64>| (p.y - 20.0).abs() < 2e-3;
        // The wall's landmarks whose line of sight crosses the pillar (its back face, 4 m
        // away, spans 9.5..10.5: on the wall 8 m away 9..11).
        let behind = |p: &&Vector3<f64>| wall(p) && (p.x - 10.0).abs() < 0.9;
        let beside = |p: &&Vector3<f64>| wall(p) && (p.x - 10.0).abs() > 2.5;
        assert!(a.iter().filter(behind).count() >= 10, "{a:?}");
        assert_eq!(b.iter().filter(behind).count(), 0);
        // Away from the pillar the wall is still seen, all of it.
        assert!(a.iter().filter(beside).count() > 20);
        assert_eq!(
            a.iter().filter(beside).collect::<Vec<_>>(),
            b.iter().filter(beside).collect::<Vec<_>>()
        );
        // The pillar's face towards the camera is seen, the others not.
        let on_pillar = |p: &&Vector3<f64>| w.blocks[0].aabb.signed_distance_m(p).abs() < 2e-3;
        assert!(b
            .iter()
            .filter(on_pillar)
            .all(|p| (p.y - 14.999).abs() < 1e-9));
        assert!(b.iter().filter(on_pillar).count() >= 3);
    }

    #[test]
    fn a_face_flush_against_another_block_is_hidden_and_inside_a_block_nothing_is_seen() {
        let mut w = room();
        // Two blocks touching at y = 16: the first one's east face is covered by the second.
        w.blocks.push(block([8.0, 15.0, -3.0], [12.0, 16.0, 0.0]));
        w.blocks.push(block([8.0, 16.0, -3.0], [12.0, 17.0, 0.0]));
        let mut s = StereoCameraSensor::new(wide(), exact(), Some(&w), Rng::new(1));
        // Looking at the pair from the side (from the north, facing south).
        let pos = Vector3::new(15.0, 16.0, -1.5);
        let f = s.capture(0, &pos, &yaw(std::f64::consts::PI));
        let at = |f: &Feature| s.landmarks().position(f.id).unwrap();
        // Both blocks' north faces are seen; no landmark of the shared face (y = 16 +- 1 mm).
        assert!(f
            .features
            .iter()
            .any(|f| (at(f).x - 12.0).abs() < 2e-3 && at(f).y < 16.0));
        assert!(f
            .features
            .iter()
            .any(|f| (at(f).x - 12.0).abs() < 2e-3 && at(f).y > 16.0));
        assert!(f.features.iter().all(|f| (at(f).y - 16.0).abs() > 2e-3));
        // The covered face's landmarks exist.
        assert!(s
            .landmarks()
            .points()
            .iter()
            .any(|p| (p.y - 16.001).abs() < 1e-9 && (8.0..12.0).contains(&p.x)));
        // A camera inside a block sees nothing.
        let f = s.capture(0, &Vector3::new(10.0, 15.5, -1.0), &level());
        assert!(f.features.is_empty());
    }

    /// Standing on a block's top (over_under.json starts so), the camera at the top face sees
    /// the room ahead; looking down into the block it sees nothing below the top.
    #[test]
    fn a_camera_on_a_block_top_sees_out_but_not_into_it() {
        let mut w = room();
        w.blocks.push(block([8.0, 8.0, -1.5], [12.0, 12.0, 0.0]));
        let mut s = StereoCameraSensor::new(wide(), exact(), Some(&w), Rng::new(1));
        let g = s.geometry().clone();
        // The body centre on the top face, the left camera's centre exactly on it too.
        let pos = Vector3::new(10.0, 10.0, -1.5) - g.left_origin_frd_m();
        let f = s.capture(0, &pos, &level());
        assert!(f.features.len() > 20, "{}", f.features.len());
        let down = StereoCamera {
            pitch_down_deg: 90.0,
            min_range_m: 0.3,
            ..wide()
        };
        let mut d = StereoCameraSensor::new(down.clone(), exact(), Some(&w), Rng::new(1));
        let pos = Vector3::new(10.0, 10.0, -1.5) - down.left_origin_frd_m();
        let f = d.capture(0, &pos, &level());
        // Only the block's own top could be in view (edge-on, 1 mm up): nothing below it.
        assert!(f
            .features
            .iter()
            .all(|x| d.landmarks().position(x.id).unwrap().z < -1.5));
    }

    #[test]
    fn features_respect_the_range_and_the_image_in_both_cameras() {
        let mut w = room();
        w.blocks.push(block([6.0, 6.0, -2.0], [7.0, 7.0, 0.0]));
        w.blocks.push(block([3.0, 9.0, -4.0], [4.0, 10.0, 0.0]));
        let g = StereoCamera {
            min_range_m: 1.5,
            max_range_m: 6.0,
            ..StereoCamera::default()
        };
        let mut s = StereoCameraSensor::new(g.clone(), exact(), Some(&w), Rng::new(1));
        let mut total = 0;
        for (k, (pos, q)) in [
            (Vector3::new(2.0, 2.0, -1.0), yaw(0.7)),
            (
                Vector3::new(5.0, 5.0, -1.0),
                UnitQuaternion::from_euler_angles(0.2, -0.3, 2.0),
            ),
            (Vector3::new(1.0, 9.0, -3.5), yaw(-0.4)),
            (Vector3::new(18.0, 18.0, -0.5), yaw(-2.4)),
        ]
        .iter()
        .enumerate()
        {
            let f = s.capture(0, pos, q);
            assert!(!f.features.is_empty(), "pose {k}");
            total += f.features.len();
            for x in &f.features {
                let (l, r, range) = truth(&s, x.id, pos, q);
                assert!(g.in_image(&l) && g.in_image(&r), "pose {k}: {l} {r}");
                assert!((1.5..=6.0).contains(&range), "pose {k}: {range}");
                // Exact: what was sent is the true projection.
                assert!((x.left_px - l).norm() < 1e-9 && (x.right_px - r).norm() < 1e-9);
                // Disparity f b / z > 0.
                assert!(l.x > r.x);
            }
        }
        // With no block within range, everything in range and in both images is reported:
        // brute force over the map.
        let (pos, q) = (Vector3::new(15.0, 3.0, -1.0), yaw(0.3));
        let f = s.capture(0, &pos, &q);
        let n = (0..s.landmarks().points().len() as u32)
            .filter(|&id| {
                let p = s.landmarks().position(id).unwrap();
                let body = q.inverse_transform_vector(&(p - pos));
                let c = g.body_to_camera(&body);
                let range = (p - (pos + q * g.left_origin_frd_m())).norm();
                (1.5..=6.0).contains(&range)
                    && g.project(&c)
                        .is_some_and(|(l, r)| g.in_image(&l) && g.in_image(&r))
            })
            .count();
        // No block between (2, 2) and the walls it faces there.
        assert_eq!(f.features.len(), n);
        assert!(total > 100, "{total}");
        // A landmark in the left image only: 1.5 m ahead, 20 px from the left edge, where
        // the right camera (f b / z = 33 px further left) does not see it.
        let g = StereoCamera::default();
        let mut s = StereoCameraSensor::new(g.clone(), exact(), Some(&room()), Rng::new(1));
        let target = Vector3::new(19.999, 10.125, -1.875);
        let id = s
            .landmarks()
            .points()
            .iter()
            .position(|p| (p - target).norm() < 1e-9)
            .unwrap() as u32;
        let pos = Vector3::new(18.499, 11.349, -1.875);
        let (l, r, _) = truth(&s, id, &pos, &level());
        assert!(
            (l.x - 20.0).abs() < 0.5 && g.in_image(&l) && !g.in_image(&r),
            "{l} {r}"
        );
        let f = s.capture(0, &pos, &level());
        assert!(!f.features.is_empty());
        assert!(f.features.iter().all(|x| x.id != id));
    }

    #[test]
    fn the_cap_keeps_the_nearest_spread_over_the_image() {
        // Looking down from 8 m over the ground grid: a few hundred landmarks seen.
        let g = StereoCamera {
            pitch_down_deg: 90.0,
            min_range_m: 0.3,
            max_range_m: 30.0,
            ..StereoCamera::default()
        };
        let pos = Vector3::new(0.3, -0.2, -8.0);
        // Uncapped (the sensor itself does not check the parameters).
        let uncapped = CameraParams {
            max_features: usize::MAX,
            ..exact()
        };
        let all = StereoCameraSensor::new(g.clone(), uncapped, None, Rng::new(1)).capture(
            0,
            &pos,
            &level(),
        );
        assert!(all.features.len() > 255, "{}", all.features.len());
        let capped = |max| {
            let p = CameraParams {
                max_features: max,
                ..exact()
            };
            StereoCameraSensor::new(g.clone(), p, None, Rng::new(1)).capture(0, &pos, &level())
        };
        let f = capped(48);
        assert_eq!(f.features.len(), 48);
        // Two per cell.
        let mut per_cell = [0; GRID_COLS * GRID_ROWS];
        for x in &f.features {
            per_cell[cell(&g, &x.left_px)] += 1;
        }
        assert!(per_cell.iter().all(|&n| n == 2), "{per_cell:?}");
        // Each the nearest of its cell: no landmark left out of a cell is nearer.
        let range = |x: &Feature| {
            let p = LandmarkMap::stock(None).position(x.id).unwrap();
            (p - (pos + g.left_origin_frd_m())).norm()
        };
        for c in 0..GRID_COLS * GRID_ROWS {
            let kept = f
                .features
                .iter()
                .filter(|x| cell(&g, &x.left_px) == c)
                .map(range)
                .fold(0.0, f64::max);
            let ids: Vec<u32> = f.features.iter().map(|x| x.id).collect();
            let nearest_left = all
                .features
                .iter()
                .filter(|x| cell(&g, &x.left_px) == c && !ids.contains(&x.id))
                .map(range)
                .fold(f64::INFINITY, f64::min);
            assert!(kept <= nearest_left, "cell {c}: {kept} > {nearest_left}");
        }
        // The default cap: 150, deterministic, ids unique, a subset of what is seen.
        let a = capped(150);
        assert_eq!(a.features.len(), 150);
        assert_eq!(a, capped(150));
        let mut ids: Vec<u32> = a.features.iter().map(|x| x.id).collect();
        ids.sort_unstable();
        ids.dedup();
        assert_eq!(ids.len(), 150);
        assert!(ids
            .iter()
            .all(|id| all.features.iter().any(|x| x.id == *id)));
        // Spread: every cell has 6 or 7 (150 = 24 x 6 + 6).
        let mut per_cell = [0; GRID_COLS * GRID_ROWS];
        for x in &a.features {
            per_cell[cell(&g, &x.left_px)] += 1;
        }
        assert!(per_cell.iter().all(|&n| n == 6 || n == 7), "{per_cell:?}");
    }

    #[test]
    fn pixel_noise_is_unbiased_with_its_sigma_and_seeded() {
        let g = StereoCamera {
            pitch_down_deg: 90.0,
            min_range_m: 0.3,
            max_range_m: 30.0,
            ..StereoCamera::default()
        };
        let p = CameraParams {
            pixel_sigma_px: 1.0,
            max_features: 255,
            ..CameraParams::default()
        };
        let mut noisy = StereoCameraSensor::new(g.clone(), p.clone(), None, Rng::new(5));
        let mut exact_s = StereoCameraSensor::new(g.clone(), exact(), None, Rng::new(5));
        let (mut sum, mut sq, mut n) = ([0.0; 4], [0.0; 4], 0usize);
        // Left-right products of the u and of the v errors.
        let mut cross = [0.0; 2];
        for k in 0..40 {
            let pos = Vector3::new(0.37 * k as f64, -0.21 * k as f64, -6.0 - 0.1 * k as f64);
            let q = yaw(0.05 * k as f64);
            let a = noisy.capture(0, &pos, &q);
            let b = exact_s.capture(0, &pos, &q);
            assert_eq!(a.features.len(), b.features.len());
            for (x, y) in a.features.iter().zip(&b.features) {
                assert_eq!(x.id, y.id);
                // Away from the edges (the clamp): 6 sigma.
                if !(6.0..746.0).contains(&y.left_px.x)
                    || !(6.0..474.0).contains(&y.left_px.y)
                    || !(6.0..746.0).contains(&y.right_px.x)
                {
                    continue;
                }
                let e = [
                    x.left_px.x - y.left_px.x,
                    x.left_px.y - y.left_px.y,
                    x.right_px.x - y.right_px.x,
                    x.right_px.y - y.right_px.y,
                ];
                for i in 0..4 {
                    sum[i] += e[i];
                    sq[i] += e[i] * e[i];
                }
                cross[0] += e[0] * e[2];
                cross[1] += e[1] * e[3];
                n += 1;
            }
        }
        assert!(n > 5000, "{n}");
        let nf = n as f64;
        for i in 0..4 {
            let mean = sum[i] / nf;
            let sigma = (sq[i] / nf - mean * mean).sqrt();
            // 1 / sqrt(n) < 0.014: 4 sigma of the mean, 5 % of the spread.
            assert!(mean.abs() < 0.06, "{i}: mean {mean}");
            assert!((sigma - 1.0).abs() < 0.05, "{i}: sigma {sigma}");
        }
        // Independent: the left and right errors do not correlate.
        for c in cross {
            assert!((c / nf).abs() < 0.06, "correlation {}", c / nf);
        }
        let pos = Vector3::new(1.0, 2.0, -8.0);
        let frame = |seed| {
            StereoCameraSensor::new(g.clone(), p.clone(), None, Rng::new(seed)).capture(
                0,
                &pos,
                &level(),
            )
        };
        assert_eq!(frame(9), frame(9));
        assert_ne!(frame(9), frame(10));
        assert_eq!(
            frame(9).features.iter().map(|x| x.id).collect::<Vec<_>>(),
            frame(10).features.iter().map(|x| x.id).collect::<Vec<_>>(),
            "the selection does not depend on the noise"
        );
    }

    #[test]
    fn frames_come_at_the_rate_and_arrive_after_the_latency_with_their_capture_time() {
        let g = StereoCamera {
            pitch_down_deg: 90.0,
            min_range_m: 0.3,
            max_range_m: 30.0,
            ..StereoCamera::default()
        };
        let mut s = StereoCameraSensor::new(g, CameraParams::default(), None, Rng::new(1));
        let latency_us = 30_000;
        let frame_us = 4_000;
        let mut delivered = Vec::new();
        // 1.96 s of lockstep frames at 250 Hz, the vehicle rising 1 m/s from 5 m up.
        for k in 0..490u64 {
            let t = k * frame_us;
            let pos = Vector3::new(0.0, 0.0, -5.0 - t as f64 * 1e-6);
            if let Some(f) = s.sample(t, &pos, &level()) {
                let age = t - f.time_us;
                assert!(age >= latency_us && age < latency_us + frame_us, "{age}");
                // What the camera saw then, not now: replay the capture.
                delivered.push((t, f));
            }
        }
        // 20 Hz: captures at the first frame at or after each 50 ms.
        assert_eq!(s.captured, 40);
        assert_eq!(delivered.len(), 40 - 1, "the last one is still on its way");
        assert_eq!(s.frames, 39);
        assert_eq!(
            s.features,
            delivered
                .iter()
                .map(|(_, f)| f.features.len() as u64)
                .sum::<u64>()
        );
        let times: Vec<u64> = delivered.iter().map(|(_, f)| f.time_us).collect();
        assert_eq!(&times[..4], &[0, 52_000, 100_000, 152_000]);
        // The capture pose: replayed exactly (sigma 1 px, the same stream from the start).
        let mut again = StereoCameraSensor::new(
            s.geometry().clone(),
            CameraParams::default(),
            None,
            Rng::new(1),
        );
        for (_, f) in &delivered {
            let pos = Vector3::new(0.0, 0.0, -5.0 - f.time_us as f64 * 1e-6);
            assert_eq!(&again.capture(f.time_us, &pos, &level()), f);
        }
        // Without latency a frame is delivered when taken.
        let p = CameraParams {
            latency_s: 0.0,
            ..CameraParams::default()
        };
        let mut s = StereoCameraSensor::new(s.geometry().clone(), p, None, Rng::new(1));
        let f = s
            .sample(0, &Vector3::new(0.0, 0.0, -5.0), &level())
            .unwrap();
        assert_eq!(f.time_us, 0);
    }

    #[test]
    fn over_the_open_ground_a_forward_camera_sees_nothing_and_a_downward_one_sees_it() {
        let pos = Vector3::new(3.0, -7.0, -10.0);
        let forward = StereoCamera::default();
        let mut s = StereoCameraSensor::new(forward, exact(), None, Rng::new(1));
        assert!(s.capture(0, &pos, &level()).features.is_empty());
        // Long range, level: the ground is below the image's lower edge (27.7 deg down at
        // most; the ground 10 m below is 45 deg down at 14 m).
        let far = StereoCamera {
            max_range_m: 14.0,
            ..StereoCamera::default()
        };
        let mut s = StereoCameraSensor::new(far, exact(), None, Rng::new(1));
        assert!(s.capture(0, &pos, &level()).features.is_empty());
        // Pitched down 45 deg it does.
        let pitched = UnitQuaternion::from_euler_angles(0.0, -std::f64::consts::FRAC_PI_4, 0.0);
        assert!(!s.capture(0, &pos, &pitched).features.is_empty());
        // The x500's camera, looking down, at 5, 10 and 20 m: capped at 150.
        for h in [5.0, 10.0, 20.0] {
            let down = StereoCamera {
                pitch_down_deg: 90.0,
                min_range_m: 0.3,
                max_range_m: 30.0,
                position_frd_m: [0.0, 0.0, 0.05],
                ..StereoCamera::default()
            };
            let mut s = StereoCameraSensor::new(down, CameraParams::default(), None, Rng::new(1));
            let f = s.capture(0, &Vector3::new(1.1, 2.2, -h), &yaw(0.3));
            assert_eq!(f.features.len(), 150, "{h} m");
        }
    }

    /// Seed 2's maze with the crazyflie's camera: features at the start (on the floor and at
    /// the start's 1.5 m, four headings) and the time per frame (printed; `--nocapture`).
    #[test]
    fn the_crazyflie_sees_the_maze_from_its_start() {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../missions/worlds/course/maze.json");
        let w = World::load(&path).unwrap();
        let g: StereoCamera = link::airframe::VehicleDoc::load("crazyflie")
            .unwrap()
            .section("camera")
            .unwrap();
        let mut s = StereoCameraSensor::new(g, CameraParams::default(), Some(&w), Rng::new(1));
        let start = w.start_ned_m.unwrap();
        let floor = Vector3::new(start.x, start.y, 0.0);
        let mut best = 0;
        for (what, pos) in [("on the floor", floor), ("at 1.5 m", start)] {
            let counts: Vec<usize> = (0..4)
                .map(|k| {
                    let f = s.capture(0, &pos, &yaw(k as f64 * FRAC_PI_2));
                    f.features.len()
                })
                .collect();
            println!("maze start {what}: features facing N, E, S, W: {counts:?}");
            best = best.max(*counts.iter().max().unwrap());
        }
        assert!(best >= 20, "{best}");
        let goal = w.goal_ned_m.unwrap();
        let n = s.capture(0, &goal, &level()).features.len();
        println!("maze goal at 1.5 m facing N: {n} features");
        let t0 = std::time::Instant::now();
        let frames = 2000;
        let mut seen = 0;
        for k in 0..frames {
            let pos = start + Vector3::new(0.001 * k as f64, 0.0, 0.0);
            seen += s.capture(0, &pos, &yaw(0.001 * k as f64)).features.len();
        }
        let us = t0.elapsed().as_secs_f64() * 1e6 / f64::from(frames);
        println!(
            "maze: {us:.1} us per frame ({} features per frame)",
            seen / frames as usize
        );
        // Looking down over the open ground (the x500's camera): landmarks in view and the
        // time per frame.
        let down = link::airframe::VehicleDoc::load("x500")
            .unwrap()
            .section::<StereoCamera>("camera")
            .unwrap();
        for h in [5.0, 10.0, 20.0] {
            let p = CameraParams {
                max_features: usize::MAX,
                ..CameraParams::default()
            };
            let mut all = StereoCameraSensor::new(down.clone(), p, None, Rng::new(1));
            let n = all
                .capture(0, &Vector3::new(0.2, 0.1, -h), &level())
                .features
                .len();
            let mut s =
                StereoCameraSensor::new(down.clone(), CameraParams::default(), None, Rng::new(1));
            let t0 = std::time::Instant::now();
            for k in 0..200 {
                s.capture(
                    0,
                    &Vector3::new(0.01 * f64::from(k), 0.1, -h),
                    &yaw(0.01 * f64::from(k)),
                );
            }
            let us = t0.elapsed().as_secs_f64() * 1e6 / 200.0;
            println!(
                "x500 camera over the ground at {h} m: {n} landmarks in view, {us:.0} us per frame"
            );
        }
    }
}
