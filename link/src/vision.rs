//! A stereo camera's geometry (the vehicle file's `[camera]` table, which both processes read)
//! and its feature observations in SI units, with their wire form: a frame is one or more
//! [`crate::sitl::STEREO_FEATURES_DATA`] messages.
//!
//! # Frames
//!
//! The camera frame is OpenCV's: x right, y down, z along the optical axis, origin at the LEFT
//! camera's centre. Mounted with `pitch_down_deg = 0` the optical axis is body forward (FRD x),
//! image right is body right, image down is body down; a positive pitch tilts the axis down
//! (90: looking straight down, image up = body forward). The right camera sits `baseline_m`
//! along camera x from the left; `position_frd_m` is the midpoint of the two, in the body frame.
//! Images are rectified: a point `(x, y, z)` in the left camera frame is seen at
//! `u_l = f x / z + cx`, `v = f y / z + cy` in the left image and at `u_r = f (x - b) / z + cx`
//! in the right one.

use nalgebra::{Matrix3, Vector2, Vector3};
use serde::{Deserialize, Serialize};

use crate::sitl::STEREO_FEATURES_DATA;
use crate::validate::positive;

/// A field name and what is wrong with it.
type FieldError = (String, String);

/// Features one message holds.
pub const FEATURES_PER_MESSAGE: usize = 20;
/// Messages one frame may span (255 features).
pub const MAX_PARTS: usize = 13;
/// Pixel coordinates travel in 1/16 px.
const PX_SCALE: f64 = 16.0;

/// The stereo pair's intrinsics and mounting (`[camera]`). Defaults: seed 2's course camera
/// (a 456.7 px focal length, as the EuRoC MAV dataset's VI-sensor: 752 x 480 px, 0.11 m
/// baseline), forward-looking at the body's centre, features seen from 1 m to 5 m.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct StereoCamera {
    /// Focal length, px (both axes, both cameras).
    pub focal_px: f64,
    pub width_px: u32,
    pub height_px: u32,
    /// Principal point, px from the left and top edges.
    pub cx_px: f64,
    pub cy_px: f64,
    /// Distance between the two cameras' centres, m.
    pub baseline_m: f64,
    /// Midpoint of the pair in the body frame (FRD, m from the centre of mass).
    pub position_frd_m: [f64; 3],
    /// Tilt of the optical axis below body forward, deg (0..=90).
    pub pitch_down_deg: f64,
    /// Features nearer than this are not tracked (out of focus, too fast), m.
    pub min_range_m: f64,
    /// Features further than this are not tracked (too small), m.
    pub max_range_m: f64,
}

impl Default for StereoCamera {
    fn default() -> Self {
        Self {
            focal_px: 456.7,
            width_px: 752,
            height_px: 480,
            cx_px: 376.0,
            cy_px: 240.0,
            baseline_m: 0.11,
            position_frd_m: [0.0; 3],
            pitch_down_deg: 0.0,
            min_range_m: 1.0,
            max_range_m: 5.0,
        }
    }
}

impl StereoCamera {
    /// Range checks, naming the field (`camera.focal_px`).
    pub fn validate(&self) -> Result<(), FieldError> {
        let f = |n: &str| format!("camera.{n}");
        positive(format_args!("camera.focal_px"), self.focal_px)?;
        positive(format_args!("camera.baseline_m"), self.baseline_m)?;
        positive(format_args!("camera.min_range_m"), self.min_range_m)?;
        if !(1..=4095).contains(&self.width_px) || !(1..=4095).contains(&self.height_px) {
            return Err((f("width_px"), "width and height must be 1..=4095 px".into()));
        }
        let inside = |v: f64, size: u32| v.is_finite() && (0.0..=f64::from(size)).contains(&v);
        if !(inside(self.cx_px, self.width_px) && inside(self.cy_px, self.height_px)) {
            return Err((
                f("cx_px"),
                "the principal point must be inside the image".into(),
            ));
        }
        if !(self.max_range_m.is_finite() && self.max_range_m > self.min_range_m) {
            return Err((
                f("max_range_m"),
                "must be finite and above min_range_m".into(),
            ));
        }
        if !(self.pitch_down_deg.is_finite() && (0.0..=90.0).contains(&self.pitch_down_deg)) {
            return Err((f("pitch_down_deg"), "must be 0..=90".into()));
        }
        if !self
            .position_frd_m
            .iter()
            .all(|v| v.is_finite() && v.abs() <= 5.0)
        {
            return Err((
                f("position_frd_m"),
                "must be finite, within 5 m of the centre".into(),
            ));
        }
        Ok(())
    }

    /// The camera axes in the body frame: columns x (right), y (down), z (optical axis).
    pub fn camera_axes_frd(&self) -> Matrix3<f64> {
        let (s, c) = self.pitch_down_deg.to_radians().sin_cos();
        let z = Vector3::new(c, 0.0, s);
        let x = Vector3::new(0.0, 1.0, 0.0);
        let y = z.cross(&x);
        Matrix3::from_columns(&[x, y, z])
    }

    /// The left camera's centre in the body frame, m.
    pub fn left_origin_frd_m(&self) -> Vector3<f64> {
        Vector3::from(self.position_frd_m)
            - self.camera_axes_frd().column(0) * 0.5 * self.baseline_m
    }

    /// A body-frame point in the left camera frame.
    pub fn body_to_camera(&self, p_frd_m: &Vector3<f64>) -> Vector3<f64> {
        self.camera_axes_frd().transpose() * (p_frd_m - self.left_origin_frd_m())
    }

    /// Left and right pixel coordinates of a point in the left camera frame (`None` behind or
    /// at the camera).
    pub fn project(&self, p_cam_m: &Vector3<f64>) -> Option<(Vector2<f64>, Vector2<f64>)> {
        if p_cam_m.z <= 1e-9 {
            return None;
        }
        let (f, z) = (self.focal_px, p_cam_m.z);
        let v = f * p_cam_m.y / z + self.cy_px;
        Some((
            Vector2::new(f * p_cam_m.x / z + self.cx_px, v),
            Vector2::new(f * (p_cam_m.x - self.baseline_m) / z + self.cx_px, v),
        ))
    }

    /// The pixel is inside the image.
    pub fn in_image(&self, px: &Vector2<f64>) -> bool {
        px.x >= 0.0
            && px.y >= 0.0
            && px.x < f64::from(self.width_px)
            && px.y < f64::from(self.height_px)
    }
}

/// One feature seen in both images.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Feature {
    /// The landmark it is a view of (persistent across frames).
    pub id: u32,
    pub left_px: Vector2<f64>,
    pub right_px: Vector2<f64>,
}

/// One stereo frame's features.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct FeatureFrame {
    /// Time the images were taken, us.
    pub time_us: u64,
    pub features: Vec<Feature>,
}

fn px_to_wire(v: f64) -> u16 {
    (v * PX_SCALE).round().clamp(0.0, f64::from(u16::MAX)) as u16
}

fn px_from_wire(v: u16) -> f64 {
    f64::from(v) / PX_SCALE
}

impl FeatureFrame {
    /// The frame as messages (at most [`MAX_PARTS`]; features past them are dropped; a frame
    /// without features is one message with count 0).
    pub fn to_mavlink(&self) -> Vec<STEREO_FEATURES_DATA> {
        let chunks: Vec<&[Feature]> = if self.features.is_empty() {
            vec![&[]]
        } else {
            self.features
                .chunks(FEATURES_PER_MESSAGE)
                .take(MAX_PARTS)
                .collect()
        };
        let parts = chunks.len() as u8;
        chunks
            .iter()
            .enumerate()
            .map(|(k, chunk)| {
                let mut m = STEREO_FEATURES_DATA {
                    time_usec: self.time_us,
                    part: k as u8,
                    parts,
                    count: chunk.len() as u8,
                    ..Default::default()
                };
                for (i, f) in chunk.iter().enumerate() {
                    m.id[i] = f.id;
                    m.u_left[i] = px_to_wire(f.left_px.x);
                    m.v_left[i] = px_to_wire(f.left_px.y);
                    m.u_right[i] = px_to_wire(f.right_px.x);
                    m.v_right[i] = px_to_wire(f.right_px.y);
                }
                m
            })
            .collect()
    }
}

/// Collects a frame's messages as they arrive (any order) and hands the frame over once every
/// part of one time is in. A part of a newer frame drops an incomplete older one (counted); a
/// malformed part (no parts, an index past them, too many parts or features) is counted and
/// ignored.
#[derive(Debug, Default, Clone)]
pub struct FeatureAssembler {
    pending: Option<(u64, Vec<Option<Vec<Feature>>>)>,
    /// Incomplete frames dropped.
    pub dropped_frames: u64,
    /// Parts refused as malformed.
    pub bad_parts: u64,
}

impl FeatureAssembler {
    /// Adds a part; a complete frame comes back.
    pub fn push(&mut self, m: &STEREO_FEATURES_DATA) -> Option<FeatureFrame> {
        if m.parts == 0
            || m.part >= m.parts
            || usize::from(m.parts) > MAX_PARTS
            || usize::from(m.count) > FEATURES_PER_MESSAGE
        {
            self.bad_parts += 1;
            return None;
        }
        let same = self
            .pending
            .as_ref()
            .is_some_and(|(t, parts)| *t == m.time_usec && parts.len() == usize::from(m.parts));
        if !same {
            if self.pending.is_some() {
                self.dropped_frames += 1;
            }
            self.pending = Some((m.time_usec, vec![None; usize::from(m.parts)]));
        }
        let (_, parts) = self.pending.as_mut().expect("just set");
        parts[usize::from(m.part)] = Some(
            (0..usize::from(m.count))
                .map(|i| Feature {
                    id: m.id[i],
                    left_px: Vector2::new(px_from_wire(m.u_left[i]), px_from_wire(m.v_left[i])),
                    right_px: Vector2::new(px_from_wire(m.u_right[i]), px_from_wire(m.v_right[i])),
                })
                .collect(),
        );
        if parts.iter().all(Option::is_some) {
            let (time_us, parts) = self.pending.take().expect("pending");
            return Some(FeatureFrame {
                time_us,
                features: parts.into_iter().flatten().flatten().collect(),
            });
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(n: usize) -> FeatureFrame {
        FeatureFrame {
            time_us: 1_234_000,
            features: (0..n)
                .map(|i| Feature {
                    id: 0x8000_0000 + i as u32 * 7,
                    left_px: Vector2::new(0.3 + i as f64 * 4.9, 479.9 - i as f64),
                    right_px: Vector2::new(i as f64 * 4.1, 479.9 - i as f64),
                })
                .collect(),
        }
    }

    #[test]
    fn a_frame_survives_the_wire_in_any_order_to_a_sixteenth_of_a_pixel() {
        for n in [0, 1, 20, 21, 150] {
            let f = frame(n);
            let mut parts = f.to_mavlink();
            assert_eq!(parts.len(), n.div_ceil(FEATURES_PER_MESSAGE).max(1));
            parts.reverse();
            let mut a = FeatureAssembler::default();
            let got: Vec<_> = parts.iter().filter_map(|m| a.push(m)).collect();
            assert_eq!(got.len(), 1, "{n}");
            let g = &got[0];
            assert_eq!(g.time_us, f.time_us);
            assert_eq!(g.features.len(), n);
            // Parts were pushed last-first; ids come back in wire order per part.
            let mut ids: Vec<u32> = g.features.iter().map(|x| x.id).collect();
            ids.sort_unstable();
            assert_eq!(ids, f.features.iter().map(|x| x.id).collect::<Vec<_>>());
            for x in &g.features {
                let y = f.features.iter().find(|y| y.id == x.id).unwrap();
                assert!((x.left_px - y.left_px).amax() <= 1.0 / 32.0 + 1e-12);
                assert!((x.right_px - y.right_px).amax() <= 1.0 / 32.0 + 1e-12);
            }
        }
    }

    #[test]
    fn a_newer_frame_drops_an_incomplete_one_and_malformed_parts_are_counted() {
        let mut a = FeatureAssembler::default();
        let old = frame(30).to_mavlink();
        assert!(a.push(&old[0]).is_none());
        let new = frame(5);
        let mut m = new.to_mavlink()[0].clone();
        m.time_usec += 50_000;
        assert_eq!(a.push(&m).unwrap().features.len(), 5);
        assert_eq!(a.dropped_frames, 1);
        let mut bad = m.clone();
        bad.count = 21;
        assert!(a.push(&bad).is_none());
        bad.count = 1;
        bad.part = 3;
        bad.parts = 2;
        assert!(a.push(&bad).is_none());
        assert_eq!(a.bad_parts, 2);
    }

    #[test]
    fn projection_follows_the_mounting() {
        let c = StereoCamera::default();
        // 2 m ahead, 0.5 m right, 0.25 m below the centre.
        let p = c.body_to_camera(&Vector3::new(2.0, 0.5, 0.25));
        assert!(
            (p - Vector3::new(0.5 + 0.055, 0.25, 2.0)).norm() < 1e-12,
            "{p}"
        );
        let (l, r) = c.project(&p).unwrap();
        assert!((l.x - (c.cx_px + c.focal_px * 0.555 / 2.0)).abs() < 1e-9);
        // Disparity f b / z.
        assert!((l.x - r.x - c.focal_px * c.baseline_m / 2.0).abs() < 1e-9);
        assert!(c.project(&Vector3::new(0.0, 0.0, -1.0)).is_none());
        // Looking down: a point below is on the axis, body forward is image up.
        let down = StereoCamera {
            pitch_down_deg: 90.0,
            baseline_m: 1e-9,
            ..c.clone()
        };
        let p = down.body_to_camera(&Vector3::new(0.0, 0.0, 3.0));
        assert!((p - Vector3::new(0.0, 0.0, 3.0)).norm() < 1e-6, "{p}");
        let (l, _) = down
            .project(&down.body_to_camera(&Vector3::new(1.0, 0.0, 3.0)))
            .unwrap();
        assert!(l.y < down.cy_px);
        assert!(c.validate().is_ok());
        assert!(StereoCamera {
            pitch_down_deg: 91.0,
            ..c
        }
        .validate()
        .is_err());
    }
}
