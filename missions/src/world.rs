//! Obstacle worlds: seed 2's course map files (the CrazyFlie course's JSON, `../shared/worlds/`).
//!
//! # The file
//!
//! ```text
//! { "bounds": {"extents": [xmin, xmax, ymin, ymax, zmin, zmax]},      m, required
//!   "blocks": [{"extents": [..same order..], "color": [r, g, b]}, ..], required (may be [])
//!   "start": [x, y, z], "goal": [x, y, z],                             m, optional
//!   "resolution": [dx, dy, dz] or d, "margin": m,                      the course's planner hints
//!   "expected_path_length": m, "timeout": s, "algorithms": [names] }   the course's grader keys
//! ```
//!
//! The course's files are JSON with the JavaScript tokens `Infinity`, `-Infinity` and `NaN`
//! (`impossible.json`: `"expected_path_length": Infinity`), which JSON5 defines; they are read
//! with the `json5` crate as they are. Keys the format does not know are kept by name in
//! [`World::ignored_keys`] so that a binary can warn about them.
//!
//! # Placement and axes
//!
//! A world is placed at home: its origin is the autopilot's local NED origin. World files are
//! z-up; their axes are read as **x = east, y = north, z = up** (ENU), so a world point
//! `(x, y, z)` is NED `(y, x, -z)` ([`world_to_ned`]). The conversion happens once, here:
//! everything a [`World`] exposes is NED, metres. (A course map is symmetric under this choice
//! only in name; swapping x and y would mirror it, which is why the choice is written down and
//! tested.)
//!
//! # Validation
//!
//! Every error names the file and the field (`maze.json: blocks[3].extents: xmin 5 > xmax 4`):
//! wrong lengths, non-finite or inverted extents, bounds without volume, colours outside
//! `[0, 1]`, non-positive resolutions, negative margins, a start or goal outside the bounds or
//! inside a block. Blocks may reach beyond the bounds (the course's maze does). A block may be
//! flat (`min == max` on an axis); only `min > max` is refused.
//!
//! # Geometry
//!
//! [`Aabb`] (an axis-aligned box, NED) gives signed distances; [`World::clearance`] is the
//! distance from a point to the nearest block or bounds wall, [`World::sphere_contact`] the
//! deepest contact of a sphere (a vehicle's body) with them. The simulator's collision check and
//! the planner's trajectory check both use these.

use std::collections::BTreeMap;
use std::fmt;
use std::path::Path;

use nalgebra::Vector3;
use serde::de::IgnoredAny;
use serde::Deserialize;

/// A world point `(x east, y north, z up)` as NED `(north, east, down)`.
pub fn world_to_ned(p_world_m: Vector3<f64>) -> Vector3<f64> {
    Vector3::new(p_world_m.y, p_world_m.x, -p_world_m.z)
}

/// The inverse of [`world_to_ned`], for messages and plots in the file's own axes.
pub fn ned_to_world(p_ned_m: Vector3<f64>) -> Vector3<f64> {
    Vector3::new(p_ned_m.y, p_ned_m.x, -p_ned_m.z)
}

/// An axis-aligned box in the local NED frame, m; `min_ned_m <= max_ned_m` on every axis.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Aabb {
    pub min_ned_m: Vector3<f64>,
    pub max_ned_m: Vector3<f64>,
}

/// How far below a block's top a body's centre over the block's footprint still counts as on
/// that top, m: the simulator's physics stands it back on top at its next step (and judges the
/// touch-down there), and its collision monitor does not call it a collision. A vehicle
/// settling back after a lift-off sinks a millimetre or so (an x500 taking off from
/// over_under's start block was a "collision" at 1 mm), a touch-down at 1.5 m/s about 6 mm per
/// 250 Hz step; a body this far below a top over its footprint has not come through a side,
/// which is judged before the centre gets over the footprint.
pub const TOP_CONTACT_M: f64 = 0.05;

/// Down coordinate of what stands below `p`: the highest top of `boxes` that `p` is over
/// ([`Aabb::is_over_top`] with `tolerance_m`), else `floor_down_m`; with the box's index.
pub fn ground_below<'a>(
    boxes: impl IntoIterator<Item = &'a Aabb>,
    p_ned_m: &Vector3<f64>,
    tolerance_m: f64,
    floor_down_m: f64,
) -> (Option<usize>, f64) {
    boxes
        .into_iter()
        .enumerate()
        .filter(|(_, b)| b.is_over_top(p_ned_m, tolerance_m))
        .map(|(i, b)| (Some(i), b.min_ned_m.z))
        .fold(
            (None, floor_down_m),
            |best, c| if c.1 < best.1 { c } else { best },
        )
}

impl Aabb {
    /// From a world file's `extents` `[xmin, xmax, ymin, ymax, zmin, zmax]` (ENU, see the module
    /// doc). The caller has checked that they are ordered.
    pub fn from_world_extents(e: [f64; 6]) -> Self {
        Self {
            min_ned_m: Vector3::new(e[2], e[0], -e[5]),
            max_ned_m: Vector3::new(e[3], e[1], -e[4]),
        }
    }

    /// Back to `[xmin, xmax, ymin, ymax, zmin, zmax]` in the world file's axes.
    pub fn world_extents(&self) -> [f64; 6] {
        let (lo, hi) = (self.min_ned_m, self.max_ned_m);
        [lo.y, hi.y, lo.x, hi.x, -hi.z, -lo.z]
    }

    pub fn center_ned_m(&self) -> Vector3<f64> {
        (self.min_ned_m + self.max_ned_m) * 0.5
    }

    pub fn size_m(&self) -> Vector3<f64> {
        self.max_ned_m - self.min_ned_m
    }

    /// `p` is in the closed box.
    pub fn contains(&self, p_ned_m: &Vector3<f64>) -> bool {
        (0..3).all(|i| p_ned_m[i] >= self.min_ned_m[i] && p_ned_m[i] <= self.max_ned_m[i])
    }

    /// `p` is over the box's top: inside its north-east footprint, at or above its top face,
    /// or up to `tolerance_m` below it.
    pub fn is_over_top(&self, p_ned_m: &Vector3<f64>, tolerance_m: f64) -> bool {
        (self.min_ned_m.x..=self.max_ned_m.x).contains(&p_ned_m.x)
            && (self.min_ned_m.y..=self.max_ned_m.y).contains(&p_ned_m.y)
            && p_ned_m.z <= self.min_ned_m.z + tolerance_m
    }

    /// The point of the closed box nearest to `p` (`p` itself when inside).
    pub fn closest_point(&self, p_ned_m: &Vector3<f64>) -> Vector3<f64> {
        p_ned_m.zip_zip_map(&self.min_ned_m, &self.max_ned_m, |v, lo, hi| {
            v.clamp(lo, hi)
        })
    }

    /// Signed distance from `p` to the box's surface, m: positive outside (the Euclidean
    /// distance), negative inside (minus the depth below the nearest face).
    pub fn signed_distance_m(&self, p_ned_m: &Vector3<f64>) -> f64 {
        // Per axis: how far outside the slab (negative inside it).
        let d = Vector3::from_fn(|i, _| {
            (self.min_ned_m[i] - p_ned_m[i]).max(p_ned_m[i] - self.max_ned_m[i])
        });
        let outside = d.map(|v| v.max(0.0)).norm();
        let inside = d.max().min(0.0);
        outside + inside
    }

    /// The point on the box's surface nearest to `p` (for a point inside, on its nearest face).
    pub fn surface_point(&self, p_ned_m: &Vector3<f64>) -> Vector3<f64> {
        if !self.contains(p_ned_m) {
            return self.closest_point(p_ned_m);
        }
        let mut best = (f64::INFINITY, 0, 0.0);
        for i in 0..3 {
            for face in [self.min_ned_m[i], self.max_ned_m[i]] {
                let depth = (p_ned_m[i] - face).abs();
                if depth < best.0 {
                    best = (depth, i, face);
                }
            }
        }
        let mut q = *p_ned_m;
        q[best.1] = best.2;
        q
    }

    /// The box grown by `margin_m` on every side (a box, not the rounded inflation).
    pub fn grown(&self, margin_m: f64) -> Self {
        let m = Vector3::repeat(margin_m);
        Self {
            min_ned_m: self.min_ned_m - m,
            max_ned_m: self.max_ned_m + m,
        }
    }
}

/// One block of a world.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Block {
    pub aabb: Aabb,
    /// The file's `color`, RGB in `[0, 1]`.
    pub color_rgb: Option<[f64; 3]>,
}

/// What a point is nearest to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Obstacle {
    /// `blocks[i]` of the file.
    Block(usize),
    /// The bounds' walls (floor and ceiling included).
    Bounds,
}

impl fmt::Display for Obstacle {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Block(i) => write!(f, "blocks[{i}]"),
            Self::Bounds => f.write_str("the bounds"),
        }
    }
}

/// Distance from a point to the nearest obstacle, m: positive in free space, negative inside a
/// block or outside the bounds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Clearance {
    pub distance_m: f64,
    pub obstacle: Obstacle,
}

/// A sphere (a vehicle's body) touching an obstacle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Contact {
    pub obstacle: Obstacle,
    /// Radius minus clearance, m (> 0).
    pub penetration_m: f64,
    /// The obstacle's surface point nearest to the sphere's centre, NED m.
    pub surface_ned_m: Vector3<f64>,
}

/// The course's planner and grader keys, kept as hints (nothing here acts on them).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct CourseHints {
    /// Voxel size per NED axis, m (the file's `[dx, dy, dz]` reordered; a single number for
    /// all three).
    pub resolution_ned_m: Option<Vector3<f64>>,
    /// Obstacle inflation, m.
    pub margin_m: Option<f64>,
    /// The grader's shortest path, m; `Infinity` where no path exists.
    pub expected_path_length_m: Option<f64>,
    pub timeout_s: Option<f64>,
    pub algorithms: Vec<String>,
}

/// A parsed, validated world, NED (see the module doc).
#[derive(Debug, Clone, PartialEq)]
pub struct World {
    /// The file's name, for messages.
    pub name: String,
    pub bounds: Aabb,
    pub blocks: Vec<Block>,
    pub start_ned_m: Option<Vector3<f64>>,
    pub goal_ned_m: Option<Vector3<f64>>,
    pub hints: CourseHints,
    /// Keys this parser does not know (dotted paths: `blocks[2].texture`).
    pub ignored_keys: Vec<String>,
}

/// What is wrong with a field.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FieldProblem {
    #[error("missing")]
    Missing,
    #[error("expected {expected} numbers, got {got}")]
    WrongLength { expected: &'static str, got: usize },
    #[error("{name} is {value}; it must be finite")]
    NotFinite { name: &'static str, value: f64 },
    #[error("{lo_name} {lo} > {hi_name} {hi}")]
    Inverted {
        lo_name: &'static str,
        lo: f64,
        hi_name: &'static str,
        hi: f64,
    },
    #[error("{lo_name} {lo} = {hi_name} {hi}: the bounds enclose no volume")]
    Empty {
        lo_name: &'static str,
        lo: f64,
        hi_name: &'static str,
        hi: f64,
    },
    #[error("{name} is {value}; expected {expected}")]
    OutOfRange {
        name: &'static str,
        value: f64,
        expected: &'static str,
    },
    #[error("({}, {}, {}) is outside the bounds {bounds:?}", point[0], point[1], point[2])]
    OutsideBounds { point: [f64; 3], bounds: [f64; 6] },
    #[error("({}, {}, {}) is inside blocks[{block}] {extents:?}", point[0], point[1], point[2])]
    InsideBlock {
        point: [f64; 3],
        block: usize,
        extents: [f64; 6],
    },
}

/// A world file that cannot be used; every variant names the file.
#[derive(Debug, thiserror::Error)]
pub enum WorldError {
    #[error("{file}: {source}")]
    Io {
        file: String,
        source: std::io::Error,
    },
    /// Not JSON5, or a value of the wrong type (the message has the line and column).
    #[error("{file}: {source}")]
    Syntax { file: String, source: json5::Error },
    #[error("{file}: {field}: {problem}")]
    Field {
        file: String,
        field: String,
        /// Boxed: the points and extents it carries would make every `Result` large.
        problem: Box<FieldProblem>,
    },
}

impl WorldError {
    /// The offending field's path (`blocks[3].extents`), for the field errors.
    pub fn field(&self) -> Option<&str> {
        match self {
            Self::Field { field, .. } => Some(field),
            _ => None,
        }
    }

    pub fn problem(&self) -> Option<&FieldProblem> {
        match self {
            Self::Field { problem, .. } => Some(problem),
            _ => None,
        }
    }
}

#[derive(Deserialize)]
struct RawWorld {
    bounds: Option<RawBox>,
    blocks: Option<Vec<RawBox>>,
    start: Option<Vec<f64>>,
    goal: Option<Vec<f64>>,
    resolution: Option<RawResolution>,
    margin: Option<f64>,
    expected_path_length: Option<f64>,
    timeout: Option<f64>,
    algorithms: Option<Vec<String>>,
    #[serde(flatten)]
    other: BTreeMap<String, IgnoredAny>,
}

#[derive(Deserialize)]
struct RawBox {
    extents: Option<Vec<f64>>,
    color: Option<Vec<f64>>,
    #[serde(flatten)]
    other: BTreeMap<String, IgnoredAny>,
}

#[derive(Deserialize)]
#[serde(untagged)]
enum RawResolution {
    All(f64),
    PerAxis(Vec<f64>),
}

const EXTENT_NAMES: [&str; 6] = ["xmin", "xmax", "ymin", "ymax", "zmin", "zmax"];
const AXIS_NAMES: [&str; 3] = ["x", "y", "z"];

/// Builds the errors of one file.
struct Checker<'a> {
    file: &'a str,
}

impl Checker<'_> {
    fn err(&self, field: impl Into<String>, problem: FieldProblem) -> WorldError {
        WorldError::Field {
            file: self.file.to_owned(),
            field: field.into(),
            problem: Box::new(problem),
        }
    }

    fn length<const N: usize>(
        &self,
        field: &str,
        v: &[f64],
        expected: &'static str,
    ) -> Result<[f64; N], WorldError> {
        <[f64; N]>::try_from(v).map_err(|_| {
            self.err(
                field,
                FieldProblem::WrongLength {
                    expected,
                    got: v.len(),
                },
            )
        })
    }

    fn finite(&self, field: &str, name: &'static str, value: f64) -> Result<f64, WorldError> {
        if value.is_finite() {
            Ok(value)
        } else {
            Err(self.err(field, FieldProblem::NotFinite { name, value }))
        }
    }

    /// `[xmin, xmax, ymin, ymax, zmin, zmax]`: six finite numbers, each min <= max (< for
    /// bounds).
    fn extents(
        &self,
        field: &str,
        v: Option<&Vec<f64>>,
        need_volume: bool,
    ) -> Result<[f64; 6], WorldError> {
        let v = v.ok_or_else(|| self.err(field, FieldProblem::Missing))?;
        let e: [f64; 6] = self.length(field, v, "6 [xmin, xmax, ymin, ymax, zmin, zmax]")?;
        for (name, value) in EXTENT_NAMES.iter().zip(e) {
            self.finite(field, name, value)?;
        }
        for axis in 0..3 {
            let (lo, hi) = (e[2 * axis], e[2 * axis + 1]);
            let (lo_name, hi_name) = (EXTENT_NAMES[2 * axis], EXTENT_NAMES[2 * axis + 1]);
            if lo > hi {
                return Err(self.err(
                    field,
                    FieldProblem::Inverted {
                        lo_name,
                        lo,
                        hi_name,
                        hi,
                    },
                ));
            }
            if need_volume && lo == hi {
                return Err(self.err(
                    field,
                    FieldProblem::Empty {
                        lo_name,
                        lo,
                        hi_name,
                        hi,
                    },
                ));
            }
        }
        Ok(e)
    }

    fn point(&self, field: &str, v: &[f64]) -> Result<Vector3<f64>, WorldError> {
        let p: [f64; 3] = self.length(field, v, "3 [x, y, z]")?;
        for (name, value) in AXIS_NAMES.iter().zip(p) {
            self.finite(field, name, value)?;
        }
        Ok(Vector3::from(p))
    }

    fn color(&self, field: &str, v: &[f64]) -> Result<[f64; 3], WorldError> {
        let c: [f64; 3] = self.length(field, v, "3 [r, g, b]")?;
        for (name, value) in ["r", "g", "b"].into_iter().zip(c) {
            if !(0.0..=1.0).contains(&value) {
                return Err(self.err(
                    field,
                    FieldProblem::OutOfRange {
                        name,
                        value,
                        expected: "in [0, 1]",
                    },
                ));
            }
        }
        Ok(c)
    }

    fn positive(&self, field: &str, name: &'static str, value: f64) -> Result<f64, WorldError> {
        if value.is_finite() && value > 0.0 {
            Ok(value)
        } else {
            Err(self.err(
                field,
                FieldProblem::OutOfRange {
                    name,
                    value,
                    expected: "finite and > 0",
                },
            ))
        }
    }
}

fn note_ignored(prefix: &str, other: &BTreeMap<String, IgnoredAny>, out: &mut Vec<String>) {
    out.extend(other.keys().map(|k| format!("{prefix}{k}")));
}

impl World {
    /// Reads and validates a world file; errors name the file (as given) and the field.
    pub fn load(path: &Path) -> Result<Self, WorldError> {
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| WorldError::Io {
            file: file.clone(),
            source,
        })?;
        Self::parse(&text, &file)
    }

    /// Parses and validates world-file text; `file` is the name used in errors.
    pub fn parse(text: &str, file: &str) -> Result<Self, WorldError> {
        let raw: RawWorld = json5::from_str(text).map_err(|source| WorldError::Syntax {
            file: file.to_owned(),
            source,
        })?;
        let ck = Checker { file };
        let mut ignored_keys = Vec::new();
        note_ignored("", &raw.other, &mut ignored_keys);

        let raw_bounds = raw
            .bounds
            .as_ref()
            .ok_or_else(|| ck.err("bounds", FieldProblem::Missing))?;
        note_ignored("bounds.", &raw_bounds.other, &mut ignored_keys);
        if raw_bounds.color.is_some() {
            ignored_keys.push("bounds.color".to_owned());
        }
        let bounds_extents = ck.extents("bounds.extents", raw_bounds.extents.as_ref(), true)?;
        let bounds = Aabb::from_world_extents(bounds_extents);

        let raw_blocks = raw
            .blocks
            .as_ref()
            .ok_or_else(|| ck.err("blocks", FieldProblem::Missing))?;
        let mut blocks = Vec::with_capacity(raw_blocks.len());
        for (i, b) in raw_blocks.iter().enumerate() {
            note_ignored(&format!("blocks[{i}]."), &b.other, &mut ignored_keys);
            let e = ck.extents(&format!("blocks[{i}].extents"), b.extents.as_ref(), false)?;
            let color_rgb = b
                .color
                .as_ref()
                .map(|c| ck.color(&format!("blocks[{i}].color"), c))
                .transpose()?;
            blocks.push(Block {
                aabb: Aabb::from_world_extents(e),
                color_rgb,
            });
        }

        let hints = CourseHints {
            resolution_ned_m: match &raw.resolution {
                None => None,
                Some(RawResolution::All(d)) => {
                    let d = ck.positive("resolution", "resolution", *d)?;
                    Some(Vector3::repeat(d))
                }
                Some(RawResolution::PerAxis(v)) => {
                    let r: [f64; 3] = ck.length("resolution", v, "1 or 3 [dx, dy, dz]")?;
                    for (name, value) in ["dx", "dy", "dz"].into_iter().zip(r) {
                        ck.positive("resolution", name, value)?;
                    }
                    Some(Vector3::new(r[1], r[0], r[2]))
                }
            },
            margin_m: raw
                .margin
                .map(|m| {
                    if m.is_finite() && m >= 0.0 {
                        Ok(m)
                    } else {
                        Err(ck.err(
                            "margin",
                            FieldProblem::OutOfRange {
                                name: "margin",
                                value: m,
                                expected: "finite and >= 0",
                            },
                        ))
                    }
                })
                .transpose()?,
            expected_path_length_m: raw
                .expected_path_length
                .map(|l| {
                    // Infinity is the course's "no path"; NaN or a negative length is nothing.
                    if l >= 0.0 {
                        Ok(l)
                    } else {
                        Err(ck.err(
                            "expected_path_length",
                            FieldProblem::OutOfRange {
                                name: "expected_path_length",
                                value: l,
                                expected: ">= 0 (Infinity: no path)",
                            },
                        ))
                    }
                })
                .transpose()?,
            timeout_s: raw
                .timeout
                .map(|t| ck.positive("timeout", "timeout", t))
                .transpose()?,
            algorithms: raw.algorithms.clone().unwrap_or_default(),
        };

        let mut world = World {
            name: file.to_owned(),
            bounds,
            blocks,
            start_ned_m: None,
            goal_ned_m: None,
            hints,
            ignored_keys,
        };
        for (field, raw_point) in [("start", &raw.start), ("goal", &raw.goal)] {
            let Some(v) = raw_point else { continue };
            let p_world = ck.point(field, v)?;
            let p = world_to_ned(p_world);
            let point = [p_world.x, p_world.y, p_world.z];
            if !world.bounds.contains(&p) {
                return Err(ck.err(
                    field,
                    FieldProblem::OutsideBounds {
                        point,
                        bounds: bounds_extents,
                    },
                ));
            }
            if let Some(block) = world.blocks.iter().position(|b| b.aabb.contains(&p)) {
                return Err(ck.err(
                    field,
                    FieldProblem::InsideBlock {
                        point,
                        block,
                        extents: world.blocks[block].aabb.world_extents(),
                    },
                ));
            }
            if field == "start" {
                world.start_ned_m = Some(p);
            } else {
                world.goal_ned_m = Some(p);
            }
        }
        Ok(world)
    }

    /// The nearest block and the signed distance to it, m (negative inside); `None` without
    /// blocks.
    pub fn nearest_block(&self, p_ned_m: &Vector3<f64>) -> Option<(usize, f64)> {
        self.blocks
            .iter()
            .map(|b| b.aabb.signed_distance_m(p_ned_m))
            .enumerate()
            .min_by(|a, b| a.1.total_cmp(&b.1))
    }

    /// Distance from `p` to the nearest bounds wall (floor and ceiling included), m: positive
    /// inside the bounds, negative outside.
    pub fn wall_clearance_m(&self, p_ned_m: &Vector3<f64>) -> f64 {
        -self.bounds.signed_distance_m(p_ned_m)
    }

    /// Distance from `p` to the nearest block or wall, and which it is (the walls win a tie).
    pub fn clearance(&self, p_ned_m: &Vector3<f64>) -> Clearance {
        let walls = Clearance {
            distance_m: self.wall_clearance_m(p_ned_m),
            obstacle: Obstacle::Bounds,
        };
        match self.nearest_block(p_ned_m) {
            Some((i, d)) if d < walls.distance_m => Clearance {
                distance_m: d,
                obstacle: Obstacle::Block(i),
            },
            _ => walls,
        }
    }

    /// The deepest contact of a sphere of `radius_m` centred at `p` with a block or the walls;
    /// `None` when the sphere is clear (touching, clearance == radius, is clear).
    pub fn sphere_contact(&self, p_ned_m: &Vector3<f64>, radius_m: f64) -> Option<Contact> {
        let c = self.clearance(p_ned_m);
        if c.distance_m >= radius_m {
            return None;
        }
        let surface_ned_m = match c.obstacle {
            Obstacle::Block(i) => self.blocks[i].aabb.surface_point(p_ned_m),
            Obstacle::Bounds => {
                if self.bounds.contains(p_ned_m) {
                    self.bounds.surface_point(p_ned_m)
                } else {
                    self.bounds.closest_point(p_ned_m)
                }
            }
        };
        Some(Contact {
            obstacle: c.obstacle,
            penetration_m: radius_m - c.distance_m,
            surface_ned_m,
        })
    }

    /// A sphere of `radius_m` at `p` overlaps a block or leaves the bounds.
    pub fn sphere_collides(&self, p_ned_m: &Vector3<f64>, radius_m: f64) -> bool {
        self.clearance(p_ned_m).distance_m < radius_m
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::PathBuf;

    fn shared_worlds() -> Vec<PathBuf> {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("worlds/course");
        let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
            .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
            .map(|e| e.unwrap().path())
            .filter(|p| p.extension().is_some_and(|x| x == "json"))
            .collect();
        files.sort();
        files
    }

    fn shared(name: &str) -> World {
        let p = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("worlds/course")
            .join(name);
        World::load(&p).unwrap()
    }

    const SMALL: &str = r#"{
        "bounds": {"extents": [0, 10, 0, 5, 0, 3]},
        "blocks": [{"extents": [4, 5, 1, 2, 0, 3], "color": [1, 0, 0]}],
        "start": [1, 1, 1], "goal": [9, 4, 2]
    }"#;

    fn broken(text: &str) -> WorldError {
        World::parse(text, "broken.json").unwrap_err()
    }

    #[test]
    fn every_shared_world_loads_with_its_start_and_goal() {
        let files = shared_worlds();
        assert!(files.len() >= 5, "{files:?}");
        for f in files {
            let w = World::load(&f).unwrap_or_else(|e| panic!("{e}"));
            assert!(!w.blocks.is_empty(), "{}", f.display());
            assert!(w.start_ned_m.is_some() && w.goal_ned_m.is_some());
            assert!(w.ignored_keys.is_empty(), "{:?}", w.ignored_keys);
            for p in [w.start_ned_m.unwrap(), w.goal_ned_m.unwrap()] {
                assert!(w.clearance(&p).distance_m > 0.0, "{}: {p}", f.display());
            }
        }
    }

    #[test]
    fn impossible_json_with_infinity_loads_as_it_is() {
        let w = shared("impossible.json");
        assert_eq!(w.hints.expected_path_length_m, Some(f64::INFINITY));
        assert_eq!(w.hints.margin_m, Some(0.1));
        assert_eq!(w.hints.resolution_ned_m, Some(Vector3::repeat(0.5)));
        assert_eq!(w.hints.algorithms, ["dijkstra", "astar"]);
        assert_eq!(w.hints.timeout_s, Some(50.0));
        // The wall spans the bounds: from the start, the goal is behind it.
        assert_eq!(w.blocks.len(), 1);
        let wall = w.blocks[0].aabb;
        assert!(wall.min_ned_m.x > w.start_ned_m.unwrap().x);
        assert!(wall.max_ned_m.x < w.goal_ned_m.unwrap().x);
    }

    #[test]
    fn the_forest_resolution_is_reordered_into_ned() {
        // [dx, dy, dz] = [0.1, 0.1, 5]: north is y, east is x, down is z.
        let w = shared("forest.json");
        assert_eq!(w.hints.resolution_ned_m, Some(Vector3::new(0.1, 0.1, 5.0)));
        let w = World::parse(
            r#"{"bounds": {"extents": [0, 1, 0, 1, 0, 1]}, "blocks": [], "resolution": [1, 2, 3]}"#,
            "r.json",
        )
        .unwrap();
        assert_eq!(w.hints.resolution_ned_m, Some(Vector3::new(2.0, 1.0, 3.0)));
    }

    #[test]
    fn world_x_is_east_y_is_north_z_is_up() {
        assert_eq!(
            world_to_ned(Vector3::new(1.0, 0.0, 0.0)),
            Vector3::new(0.0, 1.0, 0.0)
        );
        assert_eq!(
            world_to_ned(Vector3::new(0.0, 1.0, 0.0)),
            Vector3::new(1.0, 0.0, 0.0)
        );
        assert_eq!(
            world_to_ned(Vector3::new(0.0, 0.0, 1.0)),
            Vector3::new(0.0, 0.0, -1.0)
        );
        let p = Vector3::new(1.5, -2.0, 3.25);
        assert_eq!(ned_to_world(world_to_ned(p)), p);

        let w = World::parse(SMALL, "small.json").unwrap();
        // Start [1, 1, 1]: 1 m east, 1 m north, 1 m up.
        assert_eq!(w.start_ned_m, Some(Vector3::new(1.0, 1.0, -1.0)));
        // Goal [9, 4, 2]: 9 m east (NED y), 4 m north (NED x), 2 m up (NED z = -2).
        assert_eq!(w.goal_ned_m, Some(Vector3::new(4.0, 9.0, -2.0)));
        // Bounds x 0..10 east, y 0..5 north, z 0..3 up.
        assert_eq!(w.bounds.min_ned_m, Vector3::new(0.0, 0.0, -3.0));
        assert_eq!(w.bounds.max_ned_m, Vector3::new(5.0, 10.0, 0.0));
        assert_eq!(w.bounds.world_extents(), [0.0, 10.0, 0.0, 5.0, 0.0, 3.0]);
        // The block is 4..5 m east, 1..2 m north, floor to ceiling.
        let b = w.blocks[0].aabb;
        assert_eq!(b.min_ned_m, Vector3::new(1.0, 4.0, -3.0));
        assert_eq!(b.max_ned_m, Vector3::new(2.0, 5.0, 0.0));
        assert_eq!(w.blocks[0].color_rgb, Some([1.0, 0.0, 0.0]));
    }

    #[test]
    fn broken_files_are_rejected_with_the_file_and_field_named() {
        let cases: [(&str, &str, &str); 12] = [
            (
                r#"{"bounds": {"extents": [0, 10, 0, 10, 0, 3]},
                    "blocks": [{"extents": [0, 1, 0, 1, 0, 1]}, {"extents": [0, 1, 0, 1, 0, 1]},
                               {"extents": [0, 1, 0, 1, 0, 1]}, {"extents": [5, 4, 0, 1, 0, 1]}]}"#,
                "blocks[3].extents",
                "broken.json: blocks[3].extents: xmin 5 > xmax 4",
            ),
            (
                r#"{"bounds": {"extents": [0, 10, 0, 10, 0]}, "blocks": []}"#,
                "bounds.extents",
                "expected 6",
            ),
            (
                r#"{"bounds": {"extents": [0, 10, 0, 10, 0, Infinity]}, "blocks": []}"#,
                "bounds.extents",
                "zmax is inf; it must be finite",
            ),
            (
                r#"{"bounds": {"extents": [0, 10, 3, 3, 0, 1]}, "blocks": []}"#,
                "bounds.extents",
                "no volume",
            ),
            (
                r#"{"blocks": []}"#,
                "bounds",
                "broken.json: bounds: missing",
            ),
            (
                r#"{"bounds": {"extents": [0, 10, 0, 10, 0, 3]}}"#,
                "blocks",
                "missing",
            ),
            (
                r#"{"bounds": {"extents": [0, 10, 0, 10, 0, 3]}, "blocks": [{"color": [1, 0, 0]}]}"#,
                "blocks[0].extents",
                "missing",
            ),
            (
                r#"{"bounds": {"extents": [0, 10, 0, 10, 0, 3]},
                    "blocks": [{"extents": [0, 1, 0, 1, 0, 1], "color": [1, 2, 0]}]}"#,
                "blocks[0].color",
                "g is 2",
            ),
            (
                r#"{"bounds": {"extents": [0, 10, 0, 10, 0, 3]}, "blocks": [], "start": [1, 2]}"#,
                "start",
                "expected 3",
            ),
            (
                r#"{"bounds": {"extents": [0, 10, 0, 10, 0, 3]}, "blocks": [], "goal": [1, 2, 4]}"#,
                "goal",
                "(1, 2, 4) is outside the bounds",
            ),
            (
                r#"{"bounds": {"extents": [0, 10, 0, 10, 0, 3]},
                    "blocks": [{"extents": [0, 1, 0, 1, 0, 1]}, {"extents": [4, 6, 4, 6, 0, 3]}],
                    "start": [5, 5, 1]}"#,
                "start",
                "(5, 5, 1) is inside blocks[1]",
            ),
            (
                r#"{"bounds": {"extents": [0, 10, 0, 10, 0, 3]}, "blocks": [], "resolution": [0.1, 0, 1]}"#,
                "resolution",
                "dy is 0",
            ),
        ];
        for (text, field, message) in cases {
            let e = broken(text);
            let shown = e.to_string();
            assert_eq!(e.field(), Some(field), "{shown}");
            assert!(shown.starts_with("broken.json: "), "{shown}");
            assert!(shown.contains(message), "{shown} lacks {message:?}");
        }
    }

    #[test]
    fn syntax_errors_and_wrong_types_name_the_file_and_the_line() {
        let e = broken("{\n\"bounds\": {\"extents\": [0, 1, 0, 1, 0, 1]},\n\"blocks\": [}");
        assert!(matches!(e, WorldError::Syntax { .. }), "{e}");
        assert!(e.to_string().starts_with("broken.json: "), "{e}");
        assert!(e.to_string().contains("line 3"), "{e}");
        let e = broken(r#"{"bounds": {"extents": "all"}, "blocks": []}"#);
        assert!(matches!(e, WorldError::Syntax { .. }), "{e}");
        let missing = World::load(Path::new("/nonexistent/world.json")).unwrap_err();
        assert!(
            missing.to_string().starts_with("/nonexistent/world.json: "),
            "{missing}"
        );
    }

    #[test]
    fn unknown_keys_are_kept_by_name_and_nan_is_refused_where_it_matters() {
        let w = World::parse(
            r#"{"bounds": {"extents": [0, 1, 0, 1, 0, 1], "note": 1},
                "blocks": [{"extents": [0, 1, 0, 1, 0, 0.5], "texture": "wood"}],
                "author": "me", "expected_path_length": 3}"#,
            "k.json",
        )
        .unwrap();
        assert_eq!(
            w.ignored_keys,
            ["author", "bounds.note", "blocks[0].texture"]
        );
        assert_eq!(w.hints.expected_path_length_m, Some(3.0));
        let e = broken(
            r#"{"bounds": {"extents": [0, 1, 0, 1, 0, 1]}, "blocks": [], "expected_path_length": NaN}"#,
        );
        assert_eq!(e.field(), Some("expected_path_length"));
        let e = broken(
            r#"{"bounds": {"extents": [0, 1, 0, 1, 0, 1]}, "blocks": [{"extents": [0, NaN, 0, 1, 0, 1]}]}"#,
        );
        assert_eq!(e.field(), Some("blocks[0].extents"));
        assert!(e.to_string().contains("xmax is NaN"), "{e}");
    }

    #[test]
    fn signed_distance_to_a_box() {
        let b = Aabb {
            min_ned_m: Vector3::new(0.0, 0.0, 0.0),
            max_ned_m: Vector3::new(2.0, 4.0, 6.0),
        };
        assert_eq!(b.signed_distance_m(&Vector3::new(1.0, 1.0, 3.0)), -1.0);
        assert_eq!(b.signed_distance_m(&Vector3::new(3.0, 1.0, 3.0)), 1.0);
        assert!((b.signed_distance_m(&Vector3::new(3.0, 5.0, 3.0)) - 2f64.sqrt()).abs() < 1e-12);
        assert_eq!(b.signed_distance_m(&Vector3::new(2.0, 1.0, 3.0)), 0.0);
        assert_eq!(
            b.surface_point(&Vector3::new(1.0, 3.5, 3.0)),
            Vector3::new(1.0, 4.0, 3.0)
        );
        assert_eq!(
            b.closest_point(&Vector3::new(-1.0, 5.0, 3.0)),
            Vector3::new(0.0, 4.0, 3.0)
        );
    }

    #[test]
    fn clearance_finds_the_nearest_block_or_wall_and_a_sphere_touches_it() {
        let w = World::parse(SMALL, "small.json").unwrap();
        // The block is 1..2 m north, 4..5 m east. 0.3 m west of its west face, 1.5 m up:
        let p = Vector3::new(1.5, 3.7, -1.5);
        let c = w.clearance(&p);
        assert_eq!(c.obstacle, Obstacle::Block(0));
        assert!((c.distance_m - 0.3).abs() < 1e-12);
        assert!(w.sphere_contact(&p, 0.29).is_none());
        let k = w.sphere_contact(&p, 0.5).unwrap();
        assert_eq!(k.obstacle, Obstacle::Block(0));
        assert!((k.penetration_m - 0.2).abs() < 1e-12);
        assert!((k.surface_ned_m - Vector3::new(1.5, 4.0, -1.5)).norm() < 1e-12);
        // Near the ceiling (3 m up) the walls are nearer.
        let q = Vector3::new(4.0, 8.0, -2.9);
        let c = w.clearance(&q);
        assert_eq!(c.obstacle, Obstacle::Bounds);
        assert!((c.distance_m - 0.1).abs() < 1e-12);
        let k = w.sphere_contact(&q, 0.15).unwrap();
        assert!((k.surface_ned_m - Vector3::new(4.0, 8.0, -3.0)).norm() < 1e-12);
        // Outside the bounds the clearance is negative and it is a contact at any radius.
        let out = Vector3::new(-0.5, 1.0, -1.0);
        assert!(w.clearance(&out).distance_m < 0.0);
        assert!(w.sphere_collides(&out, 0.0));
        // Inside the block, negative too.
        let inside = Vector3::new(1.5, 4.5, -1.0);
        assert_eq!(w.clearance(&inside).obstacle, Obstacle::Block(0));
        assert!((w.clearance(&inside).distance_m + 0.5).abs() < 1e-12);
    }
}
