//! Collisions with a world's blocks and bounds (seed 2's course maps, [`missions::world`]).
//!
//! * **Inputs.** A parsed [`World`] (NED, placed at home), the vehicle's body radius (m; a
//!   sphere around the centre of mass), and positions of the vehicle's centre, NED m: one
//!   position ([`CollisionChecker::contact_at`]) or one physics step's motion from `a` to `b`
//!   ([`CollisionChecker::first_contact`]).
//! * **Output.** The first [`Collision`]: which obstacle (`blocks[i]` or the bounds), where the
//!   body's centre was, the obstacle's surface point nearest to it, and how deep the body was.
//! * **The floor.** With [`Floor::Ground`] the bounds' floor is not a wall: the physics already
//!   models the ground (the plane z = 0 at home, where seed 2's maps have their floor), and a
//!   vehicle resting or landing on it has not crashed. Every other face of the bounds, and every
//!   block (including one standing on the floor), is a collision. [`Floor::Wall`] treats the
//!   floor like the other walls.
//! * **Sweeping.** [`CollisionChecker::first_contact`] marches along the step by the clearance
//!   it has left (sphere tracing: clearance is 1-Lipschitz, so no step skips a contact), so the
//!   contact found is the first along the motion, at any speed, located to well below a micrometre.

use missions::world::{Aabb, Obstacle, World};
use nalgebra::Vector3;

/// Whether the bounds' floor is a wall (see the module doc).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Floor {
    Ground,
    Wall,
}

/// A contact between the body and the world.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Collision {
    pub obstacle: Obstacle,
    /// The body's centre at the contact, NED m.
    pub at_ned_m: Vector3<f64>,
    /// The obstacle's surface point nearest to the centre, NED m.
    pub surface_ned_m: Vector3<f64>,
    /// Body radius minus clearance, m (> 0).
    pub penetration_m: f64,
}

/// A contact during a step: `fraction` of the way from its start to its end.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepContact {
    pub fraction: f64,
    pub collision: Collision,
}

/// Why a checker cannot be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CollisionSetupError {
    #[error("body radius {0} m must be finite and >= 0")]
    BodyRadius(f64),
}

/// The collision check (see the module doc).
#[derive(Debug, Clone)]
pub struct CollisionChecker {
    world: World,
    body_radius_m: f64,
    floor: Floor,
    /// The bounds the walls are measured against: open below with [`Floor::Ground`].
    walls: Aabb,
}

/// Sphere tracing steps by the clearance left, at least [`MIN_MARCH_M`] (so a grazing motion
/// still advances), at most [`MAX_MARCHES`] times (a 10 m graze); a contact passed by a minimum
/// step is located by [`BISECTIONS`] halvings (to ~1e-16 m).
const MAX_MARCHES: usize = 100_000;
const MIN_MARCH_M: f64 = 1e-4;
const BISECTIONS: usize = 40;

impl CollisionChecker {
    pub fn new(
        world: World,
        body_radius_m: f64,
        floor: Floor,
    ) -> Result<Self, CollisionSetupError> {
        if !(body_radius_m.is_finite() && body_radius_m >= 0.0) {
            return Err(CollisionSetupError::BodyRadius(body_radius_m));
        }
        let mut walls = world.bounds;
        if floor == Floor::Ground {
            // NED: the floor is the largest down coordinate.
            walls.max_ned_m.z = f64::INFINITY;
        }
        Ok(Self {
            world,
            body_radius_m,
            floor,
            walls,
        })
    }

    pub fn world(&self) -> &World {
        &self.world
    }

    pub fn body_radius_m(&self) -> f64 {
        self.body_radius_m
    }

    pub fn floor(&self) -> Floor {
        self.floor
    }

    /// Distance from the body's centre to the nearest block or wall surface, m (negative
    /// inside a block or beyond a wall), and which it is.
    pub fn clearance(&self, p_ned_m: &Vector3<f64>) -> (f64, Obstacle) {
        let walls = -self.walls.signed_distance_m(p_ned_m);
        match self.world.nearest_block(p_ned_m) {
            Some((i, d)) if d < walls => (d, Obstacle::Block(i)),
            _ => (walls, Obstacle::Bounds),
        }
    }

    /// The body at `p` touches a block or a wall (touching exactly is clear).
    pub fn contact_at(&self, p_ned_m: &Vector3<f64>) -> Option<Collision> {
        let (d, obstacle) = self.clearance(p_ned_m);
        if d >= self.body_radius_m {
            return None;
        }
        let surface_ned_m = match obstacle {
            Obstacle::Block(i) => self.world.blocks[i].aabb.surface_point(p_ned_m),
            Obstacle::Bounds if self.walls.contains(p_ned_m) => {
                // The open floor is never the nearest face: the depth to it is infinite.
                self.walls.surface_point(p_ned_m)
            }
            Obstacle::Bounds => self.walls.closest_point(p_ned_m),
        };
        Some(Collision {
            obstacle,
            at_ned_m: *p_ned_m,
            surface_ned_m,
            penetration_m: self.body_radius_m - d,
        })
    }

    /// The first contact while the centre moves straight from `a` to `b` (one physics step).
    pub fn first_contact(
        &self,
        a_ned_m: &Vector3<f64>,
        b_ned_m: &Vector3<f64>,
    ) -> Option<StepContact> {
        let d = b_ned_m - a_ned_m;
        let len = d.norm();
        let at = |s: f64| {
            if len > 0.0 {
                a_ned_m + d * (s / len)
            } else {
                *a_ned_m
            }
        };
        let contact = |s: f64, collision| StepContact {
            fraction: if len > 0.0 { s / len } else { 0.0 },
            collision,
        };
        let (mut clear_s, mut s) = (0.0, 0.0);
        for _ in 0..MAX_MARCHES {
            if let Some(collision) = self.contact_at(&at(s)) {
                if s == 0.0 {
                    return Some(contact(0.0, collision));
                }
                // Only a minimum-length step can pass the first contact: find it between the
                // last clear position and this one.
                let (mut lo, mut hi) = (clear_s, s);
                for _ in 0..BISECTIONS {
                    let mid = 0.5 * (lo + hi);
                    if self.contact_at(&at(mid)).is_some() {
                        hi = mid;
                    } else {
                        lo = mid;
                    }
                }
                let first = self.contact_at(&at(hi)).unwrap_or(collision);
                return Some(contact(hi, first));
            }
            if s >= len {
                return None;
            }
            let free = self.clearance(&at(s)).0 - self.body_radius_m;
            clear_s = s;
            s = (s + free.max(MIN_MARCH_M)).min(len);
        }
        // A step grazing a surface for more than MAX_MARCHES * MIN_MARCH_M: judge its end.
        self.contact_at(b_ned_m).map(|c| contact(len, c))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    fn world(name: &str) -> World {
        let p = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../shared/worlds")
            .join(name);
        World::load(&p).unwrap()
    }

    fn small() -> World {
        World::parse(
            r#"{"bounds": {"extents": [0, 10, 0, 10, 0, 4]},
                "blocks": [{"extents": [4, 6, 4, 6, 0, 2]}],
                "start": [1, 1, 1], "goal": [9, 9, 3]}"#,
            "small.json",
        )
        .unwrap()
    }

    #[test]
    fn resting_on_the_floor_is_not_a_crash_but_hitting_a_block_is() {
        let c = CollisionChecker::new(small(), 0.1, Floor::Ground).unwrap();
        // On the ground at home (NED z = 0), well inside the bounds.
        assert!(c.contact_at(&Vector3::new(1.0, 1.0, 0.0)).is_none());
        assert!(c.contact_at(&Vector3::new(1.0, 1.0, 0.05)).is_none());
        // The same with the floor as a wall is a contact.
        let w = CollisionChecker::new(small(), 0.1, Floor::Wall).unwrap();
        let k = w.contact_at(&Vector3::new(1.0, 1.0, 0.0)).unwrap();
        assert_eq!(k.obstacle, Obstacle::Bounds);
        assert!((k.penetration_m - 0.1).abs() < 1e-12);
        // The block: 4..6 m north and east, floor to 2 m up. 5 cm from its west face, 1 m up.
        let p = Vector3::new(5.0, 3.95, -1.0);
        let k = c.contact_at(&p).unwrap();
        assert_eq!(k.obstacle, Obstacle::Block(0));
        assert!((k.penetration_m - 0.05).abs() < 1e-9);
        assert!((k.surface_ned_m - Vector3::new(5.0, 4.0, -1.0)).norm() < 1e-12);
        // Above the block (2 m up) by 0.3 m: clear.
        assert!(c.contact_at(&Vector3::new(5.0, 5.0, -2.3)).is_none());
        // The ceiling (4 m up) and the side walls are walls.
        assert!(c.contact_at(&Vector3::new(5.0, 1.0, -3.95)).is_some());
        let k = c.contact_at(&Vector3::new(5.0, 9.95, -1.0)).unwrap();
        assert_eq!(k.obstacle, Obstacle::Bounds);
        assert!((k.surface_ned_m - Vector3::new(5.0, 10.0, -1.0)).norm() < 1e-12);
    }

    #[test]
    fn a_fast_step_through_a_thin_wall_finds_the_first_contact() {
        let w = world("maze.json");
        let c = CollisionChecker::new(w, 0.05, Floor::Ground).unwrap();
        // maze.json blocks[3]: x 2..2.1 east, y 3..8 north. A 3 m step eastwards through it at
        // 5 m north, 1.5 m up.
        let a = Vector3::new(5.0, 0.5, -1.5);
        let b = Vector3::new(5.0, 3.5, -1.5);
        assert!(c.contact_at(&a).is_none() && c.contact_at(&b).is_none());
        let hit = c.first_contact(&a, &b).unwrap();
        assert_eq!(hit.collision.obstacle, Obstacle::Block(3));
        // The body touches the wall's west face (east 2.0) when its centre is at 1.95.
        let east = hit.collision.at_ned_m.y;
        assert!(east > 1.95 && east <= 1.95 + 1e-9, "{east}");
        assert!((hit.fraction - (east - 0.5) / 3.0).abs() < 1e-9);
        // Backwards, the east face first.
        let back = c.first_contact(&b, &a).unwrap();
        let east = back.collision.at_ned_m.y;
        assert!((east - 2.15).abs() <= 1e-9, "{east}");
        // A step along the corridor touches nothing.
        assert!(c
            .first_contact(&Vector3::new(5.0, 1.0, -1.5), &Vector3::new(5.5, 1.0, -1.5))
            .is_none());
    }

    #[test]
    fn every_shared_start_and_goal_is_clear_of_a_crazyflie() {
        for name in ["maze.json", "over_under.json", "window.json", "forest.json"] {
            let w = world(name);
            let (s, g) = (w.start_ned_m.unwrap(), w.goal_ned_m.unwrap());
            let c = CollisionChecker::new(w, 0.1, Floor::Ground).unwrap();
            assert!(c.contact_at(&s).is_none(), "{name} start");
            assert!(c.contact_at(&g).is_none(), "{name} goal");
        }
        assert!(CollisionChecker::new(small(), -1.0, Floor::Ground).is_err());
    }
}
