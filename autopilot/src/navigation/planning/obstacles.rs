//! The known obstacles a plan avoids: a world file's blocks and bounds walls, plus vertical
//! prisms (polygons and circles with a height range), so that fence exclusion zones can be
//! added with or without a world.
//!
//! * **Inputs.** A [`missions::world::World`] (already NED, see its module doc) or bare bounds,
//!   and [`Prism`]s whose footprint is in north-east metres of the same local frame and whose
//!   height range is NED down (`top_down_m <= bottom_down_m`, either may be infinite: a fence
//!   zone covers every altitude).
//! * **Output.** [`KnownMap::clearance`]: the exact signed distance from a point to the nearest
//!   obstacle surface, m (positive in free space, negative inside a block or prism or outside the
//!   bounds), and which obstacle that is. The voxel grid ([`super::grid`]) is built from the same
//!   map; the trajectory check ([`super::check`]) measures the body's clearance with it.

use missions::world::{Aabb, World};
use nalgebra::{Vector2, Vector3};

use super::PlanError;

/// The horizontal shape of a [`Prism`], north-east metres.
#[derive(Debug, Clone, PartialEq)]
pub enum Footprint {
    /// A simple polygon, at least 3 vertices, either winding (fences come both ways).
    Polygon(Vec<Vector2<f64>>),
    Circle {
        center_ne_m: Vector2<f64>,
        radius_m: f64,
    },
}

/// A vertical prism: a footprint extruded between two heights (NED down, m).
#[derive(Debug, Clone, PartialEq)]
pub struct Prism {
    pub footprint: Footprint,
    /// Top face, NED down, m (`-inf`: no top).
    pub top_down_m: f64,
    /// Bottom face, NED down, m (`+inf`: no bottom).
    pub bottom_down_m: f64,
}

/// Signed distance from `p` to a segment-bounded polygon (negative inside), 2-D.
fn polygon_signed_distance_m(vertices: &[Vector2<f64>], p: &Vector2<f64>) -> f64 {
    let mut best = f64::INFINITY;
    let mut inside = false;
    let n = vertices.len();
    for i in 0..n {
        let (a, b) = (vertices[i], vertices[(i + 1) % n]);
        let ab = b - a;
        let t = ((p - a).dot(&ab) / ab.norm_squared().max(1e-300)).clamp(0.0, 1.0);
        best = best.min((a + ab * t - p).norm());
        // Even-odd rule: a horizontal ray east of p crosses this edge.
        if (a.y > p.y) != (b.y > p.y) && p.x < a.x + (p.y - a.y) / (b.y - a.y) * (b.x - a.x) {
            inside = !inside;
        }
    }
    if inside {
        -best
    } else {
        best
    }
}

impl Prism {
    /// Refuses degenerate shapes; `index` names the prism in the error.
    pub fn validate(&self, index: usize) -> Result<(), PlanError> {
        let bad = |reason: &'static str| Err(PlanError::InvalidObstacle { index, reason });
        match &self.footprint {
            Footprint::Polygon(v) => {
                if v.len() < 3 {
                    return bad("a polygon needs at least 3 vertices");
                }
                if !v.iter().all(|p| p.x.is_finite() && p.y.is_finite()) {
                    return bad("a polygon vertex is not finite");
                }
            }
            Footprint::Circle {
                center_ne_m,
                radius_m,
            } => {
                if !(center_ne_m.x.is_finite() && center_ne_m.y.is_finite()) {
                    return bad("a circle's centre is not finite");
                }
                if !(radius_m.is_finite() && *radius_m > 0.0) {
                    return bad("a circle's radius must be finite and > 0");
                }
            }
        }
        // NaN is refused too: it compares as neither.
        if self.top_down_m.partial_cmp(&self.bottom_down_m) == Some(std::cmp::Ordering::Greater)
            || self.top_down_m.is_nan()
            || self.bottom_down_m.is_nan()
        {
            return bad("top_down_m must be <= bottom_down_m");
        }
        Ok(())
    }

    /// Signed distance from `p` (NED) to the prism's surface, m, negative inside: the exact
    /// distance to an extrusion, from the footprint's 2-D distance and the height interval's.
    pub fn signed_distance_m(&self, p_ned_m: &Vector3<f64>) -> f64 {
        let ne = p_ned_m.xy();
        let horizontal = match &self.footprint {
            Footprint::Polygon(v) => polygon_signed_distance_m(v, &ne),
            Footprint::Circle {
                center_ne_m,
                radius_m,
            } => (ne - center_ne_m).norm() - radius_m,
        };
        let vertical = (self.top_down_m - p_ned_m.z).max(p_ned_m.z - self.bottom_down_m);
        let outside = Vector2::new(horizontal.max(0.0), vertical.max(0.0)).norm();
        outside + horizontal.max(vertical).min(0.0)
    }

    /// The footprint's north-east bounding rectangle, `(min, max)`.
    pub fn footprint_bounds_ne_m(&self) -> (Vector2<f64>, Vector2<f64>) {
        match &self.footprint {
            Footprint::Polygon(v) => v.iter().fold(
                (
                    Vector2::repeat(f64::INFINITY),
                    Vector2::repeat(f64::NEG_INFINITY),
                ),
                |(lo, hi), p| (lo.inf(p), hi.sup(p)),
            ),
            Footprint::Circle {
                center_ne_m,
                radius_m,
            } => (
                center_ne_m - Vector2::repeat(*radius_m),
                center_ne_m + Vector2::repeat(*radius_m),
            ),
        }
    }
}

/// Which obstacle a clearance is measured to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ObstacleId {
    /// `blocks[i]` of the world file.
    Block(usize),
    /// The `i`-th extra prism.
    Prism(usize),
    /// The bounds' walls (floor and ceiling included).
    Bounds,
}

impl std::fmt::Display for ObstacleId {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Block(i) => write!(f, "blocks[{i}]"),
            Self::Prism(i) => write!(f, "zone {i}"),
            Self::Bounds => f.write_str("the bounds"),
        }
    }
}

/// Distance to the nearest obstacle (see the module doc for the sign).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MapClearance {
    pub distance_m: f64,
    pub obstacle: ObstacleId,
}

/// Everything a plan must avoid, NED (see the module doc).
#[derive(Debug, Clone, PartialEq)]
pub struct KnownMap {
    /// The flyable volume; its faces are walls.
    pub bounds: Aabb,
    /// Axis-aligned blocks (a world's `blocks`, same indices).
    pub blocks: Vec<Aabb>,
    pub prisms: Vec<Prism>,
}

impl KnownMap {
    /// A world's bounds and blocks.
    pub fn from_world(world: &World) -> Self {
        Self {
            bounds: world.bounds,
            blocks: world.blocks.iter().map(|b| b.aabb).collect(),
            prisms: Vec::new(),
        }
    }

    /// Nothing but walls, e.g. a box around a mission without a world file, to which fence
    /// zones are then added.
    pub fn empty(bounds: Aabb) -> Self {
        Self {
            bounds,
            blocks: Vec::new(),
            prisms: Vec::new(),
        }
    }

    /// Adds prisms (e.g. fence exclusion zones), validated.
    pub fn with_prisms(mut self, prisms: Vec<Prism>) -> Result<Self, PlanError> {
        for (i, p) in prisms.iter().enumerate() {
            p.validate(self.prisms.len() + i)?;
        }
        self.prisms.extend(prisms);
        Ok(self)
    }

    /// Signed distance to the nearest block, prism or wall, and which (walls win ties).
    pub fn clearance(&self, p_ned_m: &Vector3<f64>) -> MapClearance {
        let walls = MapClearance {
            distance_m: -self.bounds.signed_distance_m(p_ned_m),
            obstacle: ObstacleId::Bounds,
        };
        let blocks = self.blocks.iter().enumerate().map(|(i, b)| MapClearance {
            distance_m: b.signed_distance_m(p_ned_m),
            obstacle: ObstacleId::Block(i),
        });
        let prisms = self
            .prisms
            .iter()
            .enumerate()
            .map(|(i, prism)| MapClearance {
                distance_m: prism.signed_distance_m(p_ned_m),
                obstacle: ObstacleId::Prism(i),
            });
        // The first of the nearest: walls, then blocks, then prisms in order win ties.
        blocks.chain(prisms).fold(walls, |best, c| {
            if c.distance_m < best.distance_m {
                c
            } else {
                best
            }
        })
    }
}

/// Exact clearance, m, from whatever geometry is known: what the trajectory check measures a
/// body against.
pub trait ObstacleClearance {
    fn clearance_m(&self, p_ned_m: &Vector3<f64>) -> f64;
}

impl ObstacleClearance for KnownMap {
    fn clearance_m(&self, p_ned_m: &Vector3<f64>) -> f64 {
        self.clearance(p_ned_m).distance_m
    }
}

impl ObstacleClearance for World {
    fn clearance_m(&self, p_ned_m: &Vector3<f64>) -> f64 {
        self.clearance(p_ned_m).distance_m
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn square(n0: f64, e0: f64, side: f64) -> Vec<Vector2<f64>> {
        vec![
            Vector2::new(n0, e0),
            Vector2::new(n0 + side, e0),
            Vector2::new(n0 + side, e0 + side),
            Vector2::new(n0, e0 + side),
        ]
    }

    #[test]
    fn polygon_prism_distance_matches_the_box_it_equals() {
        let prism = Prism {
            footprint: Footprint::Polygon(square(1.0, 2.0, 2.0)),
            top_down_m: -4.0,
            bottom_down_m: -1.0,
        };
        let aabb = Aabb {
            min_ned_m: Vector3::new(1.0, 2.0, -4.0),
            max_ned_m: Vector3::new(3.0, 4.0, -1.0),
        };
        // Either winding.
        let mut reversed = prism.clone();
        if let Footprint::Polygon(v) = &mut reversed.footprint {
            v.reverse();
        }
        for k in 0..500 {
            let f = f64::from(k);
            let p = Vector3::new(
                (f * 0.37).sin() * 4.0 + 2.0,
                (f * 0.53).cos() * 4.0 + 3.0,
                (f * 0.71).sin() * 3.0 - 2.5,
            );
            let want = aabb.signed_distance_m(&p);
            assert!((prism.signed_distance_m(&p) - want).abs() < 1e-9, "{p}");
            assert!((reversed.signed_distance_m(&p) - want).abs() < 1e-9, "{p}");
        }
    }

    #[test]
    fn a_circle_zone_without_height_limits_blocks_every_altitude() {
        let zone = Prism {
            footprint: Footprint::Circle {
                center_ne_m: Vector2::new(10.0, 0.0),
                radius_m: 2.0,
            },
            top_down_m: f64::NEG_INFINITY,
            bottom_down_m: f64::INFINITY,
        };
        zone.validate(0).unwrap();
        for d in [-100.0, -5.0, 0.0, 50.0] {
            assert!((zone.signed_distance_m(&Vector3::new(10.0, 0.0, d)) + 2.0).abs() < 1e-12);
            assert!((zone.signed_distance_m(&Vector3::new(10.0, 5.0, d)) - 3.0).abs() < 1e-12);
        }
    }

    #[test]
    fn degenerate_prisms_are_refused_by_index() {
        let map = KnownMap::empty(Aabb {
            min_ned_m: Vector3::zeros(),
            max_ned_m: Vector3::repeat(10.0),
        });
        let bad = Prism {
            footprint: Footprint::Polygon(square(0.0, 0.0, 1.0)[..2].to_vec()),
            top_down_m: -1.0,
            bottom_down_m: 0.0,
        };
        let good = Prism {
            footprint: Footprint::Polygon(square(0.0, 0.0, 1.0)),
            top_down_m: -1.0,
            bottom_down_m: 0.0,
        };
        let e = map
            .clone()
            .with_prisms(vec![good.clone(), bad])
            .unwrap_err();
        assert!(
            matches!(e, PlanError::InvalidObstacle { index: 1, .. }),
            "{e}"
        );
        let upside_down = Prism {
            top_down_m: 1.0,
            ..good
        };
        assert!(map.with_prisms(vec![upside_down]).is_err());
    }

    #[test]
    fn clearance_names_the_nearest_obstacle() {
        let map = KnownMap {
            bounds: Aabb {
                min_ned_m: Vector3::new(0.0, 0.0, -5.0),
                max_ned_m: Vector3::new(20.0, 20.0, 0.0),
            },
            blocks: vec![Aabb {
                min_ned_m: Vector3::new(5.0, 5.0, -5.0),
                max_ned_m: Vector3::new(6.0, 6.0, 0.0),
            }],
            prisms: vec![Prism {
                footprint: Footprint::Circle {
                    center_ne_m: Vector2::new(15.0, 15.0),
                    radius_m: 1.0,
                },
                top_down_m: f64::NEG_INFINITY,
                bottom_down_m: f64::INFINITY,
            }],
        };
        let c = map.clearance(&Vector3::new(4.5, 5.5, -2.5));
        assert_eq!(c.obstacle, ObstacleId::Block(0));
        assert!((c.distance_m - 0.5).abs() < 1e-12);
        let c = map.clearance(&Vector3::new(15.0, 13.5, -2.5));
        assert_eq!(c.obstacle, ObstacleId::Prism(0));
        assert!((c.distance_m - 0.5).abs() < 1e-12);
        let c = map.clearance(&Vector3::new(10.0, 10.0, -0.2));
        assert_eq!(c.obstacle, ObstacleId::Bounds);
        assert!((c.distance_m - 0.2).abs() < 1e-12);
    }
}
