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
//!   vehicle resting or landing on it has not crashed. A block's top is ground too, for a
//!   vehicle whose centre is over it (inside its footprint, at or above its top face): the
//!   physics stands the vehicle on it ([`crate::physics::Quadrotor::set_pads`]) and judges a touch-down there
//!   as on the floor (too fast or tilted is a crash), and it counts in no clearance. Every
//!   other face of the bounds and of every block is a collision. [`Floor::Wall`] treats the
//!   floor like the other walls and block tops like their sides.
//! * **Sweeping.** [`CollisionChecker::first_contact`] marches along the step by the clearance
//!   it has left (sphere tracing: clearance is 1-Lipschitz, so no step skips a contact), so the
//!   contact found is the first along the motion, at any speed, located to well below a micrometre.
//! * **Spawning.** [`spawn_point`]: the vehicle starts on the ground (the floor or a block's top) below the world's
//!   `start`, and a world that cannot be flown from there is refused before the flight.
//! * **Watching a flight.** [`WorldMonitor`] runs the check for every physics step of a
//!   [`crate::Simulation`] and keeps what the report says about the world: collisions (the first
//!   one crashes the vehicle), the smallest clearance while airborne, and the course's timing
//!   ([`CourseTiming`]: leaving `start`, stopping at `goal`, the path flown between).

use missions::world::{ground_below, ned_to_world, Aabb, Obstacle, World};
use nalgebra::Vector3;

use serde::Serialize;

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

    /// The bounds as walls: open below with [`Floor::Ground`].
    pub fn walls(&self) -> &Aabb {
        &self.walls
    }

    /// Distance from the body's centre to the nearest block or wall surface, m (negative
    /// inside a block or beyond a wall), and which it is.
    pub fn clearance(&self, p_ned_m: &Vector3<f64>) -> (f64, Obstacle) {
        let walls = -self.walls.signed_distance_m(p_ned_m);
        match self.nearest_block(p_ned_m) {
            Some((i, d)) if d < walls => (d, Obstacle::Block(i)),
            _ => (walls, Obstacle::Bounds),
        }
    }

    /// The nearest block and the signed distance to it, m; with [`Floor::Ground`] a block
    /// whose top the centre is over (inside its footprint, at or above its top) is ground
    /// there, not an obstacle (see the module doc).
    fn nearest_block(&self, p: &Vector3<f64>) -> Option<(usize, f64)> {
        self.world
            .blocks
            .iter()
            .map(|b| {
                if self.floor == Floor::Ground && b.aabb.is_over_top(p, ON_TOP_TOLERANCE_M) {
                    f64::INFINITY
                } else {
                    b.aabb.signed_distance_m(p)
                }
            })
            .enumerate()
            .min_by(|a, b| a.1.total_cmp(&b.1))
    }

    /// The boxes whose tops the vehicle can stand on besides the ground: every block.
    pub fn pads(&self) -> Vec<Aabb> {
        self.world.blocks.iter().map(|b| b.aabb).collect()
    }

    /// Down coordinate of the ground below `p`: the highest block top under it at or below
    /// it, else the floor (0).
    pub fn ground_below_m(&self, p: &Vector3<f64>) -> f64 {
        if self.floor == Floor::Wall {
            return 0.0;
        }
        let blocks = self.world.blocks.iter().map(|b| &b.aabb);
        ground_below(blocks, p, ON_TOP_TOLERANCE_M, 0.0).1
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

/// How far below a block's top the centre may be and still stand on it, m: the physics puts
/// a vehicle that sinks into what it stands on back on top at its next step (the same
/// tolerance as the physics').
const ON_TOP_TOLERANCE_M: f64 = missions::world::TOP_CONTACT_M;

/// Why a world cannot be flown by this vehicle; names the file and the field, like the
/// parser's errors (`maze.json: start: ...`).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{file}: {field}: {message}")]
pub struct WorldSetupError {
    pub file: String,
    pub field: &'static str,
    pub message: String,
}

/// Where the vehicle starts in `checker`'s world, NED m: on the ground (NED z = 0, the world's
/// z = 0 at home) below `start`. Refused: a world without `start`; bounds whose floor is above
/// the ground (`zmin > 0`: the physics' ground is z = 0, there would be nothing to stand on);
/// a body at that spot, on the climb from there to `start`, or at `goal`, that touches a block
/// or a wall (the take-off is a vertical climb and the vehicle has to stop at the goal).
pub fn spawn_point(checker: &CollisionChecker) -> Result<Vector3<f64>, WorldSetupError> {
    let w = checker.world();
    let err = |field, message: String| WorldSetupError {
        file: w.name.clone(),
        field,
        message,
    };
    let r = checker.body_radius_m();
    let zmin = w.bounds.world_extents()[4];
    if zmin > 0.0 {
        return Err(err(
            "bounds.extents",
            format!(
                "zmin {zmin} > 0: the floor is above the ground (z = 0 at home), where the \
                 vehicle stands; place the world's floor at z = 0"
            ),
        ));
    }
    let start = w.start_ned_m.ok_or_else(|| {
        err(
            "start",
            "missing: the simulator spawns the vehicle on the floor below it".into(),
        )
    })?;
    let spawn = Vector3::new(start.x, start.y, checker.ground_below_m(&start));
    let what = |c: &Collision| describe(checker, c);
    if let Some(c) = checker.contact_at(&spawn) {
        return Err(err(
            "start",
            format!(
                "the vehicle's body (radius {r} m) on the ground below it (the floor or a \
                 block's top) touches {}",
                what(&c)
            ),
        ));
    }
    if let Some(c) = checker.first_contact(&spawn, &start) {
        return Err(err(
            "start",
            format!(
                "the vehicle's body (radius {r} m) climbing from the ground to it touches {} at \
                 z = {:.2} m",
                what(&c.collision),
                -c.collision.at_ned_m.z
            ),
        ));
    }
    if let Some(goal) = w.goal_ned_m {
        if let Some(c) = checker.contact_at(&goal) {
            return Err(err(
                "goal",
                format!(
                    "the vehicle's body (radius {r} m) there touches {}",
                    what(&c)
                ),
            ));
        }
    }
    Ok(spawn)
}

/// `blocks[3] [x0, x1, y0, y1, z0, z1]` or `the bounds' xmax wall`, in the file's axes.
fn describe(checker: &CollisionChecker, c: &Collision) -> String {
    match c.obstacle {
        Obstacle::Block(i) => format!(
            "blocks[{i}] {:?}",
            checker.world().blocks[i].aabb.world_extents()
        ),
        Obstacle::Bounds => format!(
            "the bounds' {} wall",
            bound_face(checker.walls(), &c.at_ned_m)
        ),
    }
}

/// Which face of `bounds` (a checker's [`CollisionChecker::walls`], whose floor may be open)
/// a point is nearest to (or furthest beyond), named in the world file's axes: `xmin` (west), `xmax` (east), `ymin` (south), `ymax` (north), `zmin` (floor),
/// `zmax` (ceiling).
pub fn bound_face(bounds: &Aabb, p_ned_m: &Vector3<f64>) -> &'static str {
    let (lo, hi) = (bounds.min_ned_m, bounds.max_ned_m);
    // Clearance to each face (negative beyond it); NED x is the world's y, NED y its x, and
    // NED z its -z.
    [
        (p_ned_m.y - lo.y, "xmin"),
        (hi.y - p_ned_m.y, "xmax"),
        (p_ned_m.x - lo.x, "ymin"),
        (hi.x - p_ned_m.x, "ymax"),
        (hi.z - p_ned_m.z, "zmin"),
        (p_ned_m.z - lo.z, "zmax"),
    ]
    .into_iter()
    .min_by(|a, b| a.0.total_cmp(&b.0))
    .map(|f| f.1)
    .expect("six faces")
}

/// A block as the report names it: its index in the file, extents and colour (file axes).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct BlockRecord {
    pub index: usize,
    pub extents: [f64; 6],
    pub color: Option<[f64; 3]>,
}

/// A collision as the reports give it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CollisionRecord {
    /// Simulation time of the first contact, s.
    pub time_s: f64,
    /// The body's centre at the contact: local NED (origin at home) and the world file's axes.
    pub pos_ned_m: [f64; 3],
    pub pos_world_m: [f64; 3],
    /// Speed at the contact, m/s.
    pub speed_mps: f64,
    /// `blocks[i]` or `bounds`.
    pub obstacle: String,
    /// The block hit (`null` for a wall).
    pub block: Option<BlockRecord>,
    /// The bounds' face hit (`xmin` .. `zmax`, see [`bound_face`]; `null` for a block).
    pub bound: Option<&'static str>,
}

/// Where the smallest clearance was.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ClearanceRecord {
    pub time_s: f64,
    pub pos_world_m: [f64; 3],
    /// `blocks[i]` or `bounds`.
    pub obstacle: String,
}

/// As an array, with -0.0 written as 0.0 (the floor's z).
fn arr(v: Vector3<f64>) -> [f64; 3] {
    [v.x + 0.0, v.y + 0.0, v.z + 0.0]
}

/// The course's timing from the true trajectory (seed 2's course timed a flight that began
/// hovering at `start` and ended stopped at `goal`):
///
/// * **Leaving start**: the last instant the horizontal speed was below [`STILL_MPS`] before the
///   vehicle first got [`LEAVE_RADIUS_M`] (or half the horizontal start-goal distance, if
///   smaller) from `start` horizontally: the instant the horizontal flight toward the goal began,
///   after the vertical take-off (the launcher's mission item 1).
/// * **Stopped at the goal**: after leaving, the first instant within [`GOAL_RADIUS_M`] of `goal`
///   (3-D) with a speed below [`STOP_MPS`], or, if the landing begins first, the first instant
///   there descending faster than [`LANDING_MPS`] with a horizontal speed below [`STILL_LAND_MPS`],
///   or, for a vehicle that hovers on a wandering estimate (the qball-x4 on GPS drifts at
///   0.08 m/s), the first instant of [`SETTLE_S`] spent there below [`SETTLED_MPS`].
/// * `goal_error_m` is the distance from `goal` at that stop, `time_to_goal_s` the time from
///   leaving to the stop, `path_length_m` the true path flown between them.
#[derive(Debug, Clone, PartialEq)]
pub struct CourseTiming {
    start_ned_m: Vector3<f64>,
    goal_ned_m: Vector3<f64>,
    leave_radius_m: f64,
    path_m: f64,
    prev: Option<Vector3<f64>>,
    still: (f64, f64),
    left: Option<(f64, f64)>,
    /// Since when it has been near the goal below [`SETTLED_MPS`]: the stop it would be.
    settling: Option<GoalStop>,
    stop: Option<GoalStop>,
}

/// The stop at the goal.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GoalStop {
    pub left_start_at_s: f64,
    pub stopped_at_s: f64,
    pub goal_error_m: f64,
    pub path_length_m: f64,
}

pub const STILL_MPS: f64 = 0.05;
pub const LEAVE_RADIUS_M: f64 = 0.5;
pub const GOAL_RADIUS_M: f64 = 0.5;
pub const STOP_MPS: f64 = 0.05;
pub const LANDING_MPS: f64 = 0.1;
pub const STILL_LAND_MPS: f64 = 0.1;
pub const SETTLED_MPS: f64 = 0.15;
pub const SETTLE_S: f64 = 1.0;

impl CourseTiming {
    pub fn new(start_ned_m: Vector3<f64>, goal_ned_m: Vector3<f64>) -> Self {
        let apart = (goal_ned_m - start_ned_m).xy().norm();
        Self {
            start_ned_m,
            goal_ned_m,
            leave_radius_m: LEAVE_RADIUS_M.min(0.5 * apart),
            path_m: 0.0,
            prev: None,
            still: (0.0, 0.0),
            left: None,
            settling: None,
            stop: None,
        }
    }

    /// One sample of the true trajectory at `t_s`.
    pub fn update(&mut self, t_s: f64, p_ned_m: &Vector3<f64>, v_ned_mps: &Vector3<f64>) {
        if self.stop.is_some() {
            return;
        }
        if let Some(prev) = self.prev {
            self.path_m += (p_ned_m - prev).norm();
        }
        self.prev = Some(*p_ned_m);
        let horizontal = v_ned_mps.xy().norm();
        let Some((left_s, left_path)) = self.left else {
            if horizontal < STILL_MPS {
                self.still = (t_s, self.path_m);
            }
            let away = (p_ned_m - self.start_ned_m).xy().norm();
            if self.leave_radius_m > 0.0 && away > self.leave_radius_m {
                self.left = Some(self.still);
            }
            return;
        };
        let error = (p_ned_m - self.goal_ned_m).norm();
        let stopped = v_ned_mps.norm() < STOP_MPS;
        let landing = v_ned_mps.z > LANDING_MPS && horizontal < STILL_LAND_MPS;
        let here = GoalStop {
            left_start_at_s: left_s,
            stopped_at_s: t_s,
            goal_error_m: error,
            path_length_m: self.path_m - left_path,
        };
        if error < GOAL_RADIUS_M && (stopped || landing) {
            self.stop = Some(here);
        } else if error < GOAL_RADIUS_M && v_ned_mps.norm() < SETTLED_MPS {
            let since = *self.settling.get_or_insert(here);
            if t_s - since.stopped_at_s >= SETTLE_S {
                self.stop = Some(since);
            }
        } else {
            self.settling = None;
        }
    }

    pub fn left_start_at_s(&self) -> Option<f64> {
        self.left.map(|l| l.0)
    }

    pub fn stop(&self) -> Option<GoalStop> {
        self.stop
    }
}

/// What the simulator reports about a world flight (keys of its JSON report).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct WorldReport {
    /// The world file's name.
    pub world: String,
    pub body_radius_m: f64,
    /// Where the vehicle started, in the world file's axes.
    pub spawn_world_m: [f64; 3],
    /// Contacts of the flying vehicle with a block or a wall (each contact counted once,
    /// however long it lasts); the first one crashes it.
    pub collisions: u64,
    /// The first collision, `null` without one.
    pub collision: Option<CollisionRecord>,
    /// Smallest true distance from the body's surface to a block or a wall (not the floor)
    /// while airborne, m; `null` if it never took off.
    pub min_clearance_m: Option<f64>,
    pub min_clearance_at: Option<ClearanceRecord>,
    /// See [`CourseTiming`]; `null` without a goal, or when the vehicle did not get there.
    pub left_start_at_s: Option<f64>,
    pub stopped_at_goal_s: Option<f64>,
    pub time_to_goal_s: Option<f64>,
    pub goal_error_m: Option<f64>,
    pub path_length_m: Option<f64>,
}

/// A world flight's collision check and scoring, step by step (see the module doc).
#[derive(Debug, Clone)]
pub struct WorldMonitor {
    checker: CollisionChecker,
    spawn_ned_m: Vector3<f64>,
    collisions: u64,
    first: Option<CollisionRecord>,
    in_contact: bool,
    min_clearance: Option<(f64, ClearanceRecord)>,
    course: Option<CourseTiming>,
}

impl WorldMonitor {
    /// Checks that the world can be flown (see [`spawn_point`]); the vehicle starts at
    /// [`WorldMonitor::spawn_ned_m`]. The floor is the ground ([`Floor::Ground`]).
    pub fn new(world: World, body_radius_m: f64) -> Result<Self, WorldSetupError> {
        let name = world.name.clone();
        let checker = CollisionChecker::new(world, body_radius_m, Floor::Ground).map_err(|e| {
            WorldSetupError {
                file: name,
                field: "vehicle",
                message: e.to_string(),
            }
        })?;
        let spawn_ned_m = spawn_point(&checker)?;
        let w = checker.world();
        let course = w
            .start_ned_m
            .zip(w.goal_ned_m)
            .map(|(s, g)| CourseTiming::new(s, g));
        Ok(Self {
            checker,
            spawn_ned_m,
            collisions: 0,
            first: None,
            in_contact: false,
            min_clearance: None,
            course,
        })
    }

    pub fn spawn_ned_m(&self) -> Vector3<f64> {
        self.spawn_ned_m
    }

    pub fn checker(&self) -> &CollisionChecker {
        &self.checker
    }

    pub fn collisions(&self) -> u64 {
        self.collisions
    }

    pub fn first_collision(&self) -> Option<&CollisionRecord> {
        self.first.as_ref()
    }

    /// One physics step of the flying vehicle's centre from `a` (at `t0_s`) to `b` (at
    /// `t0_s + dt_s`), with its velocity at the end. Returns the collision when the body comes
    /// into contact during this step (a contact that lasts is one collision). The clearance
    /// counts only `airborne` steps: the floor is the ground, and the body's bottom below it
    /// while standing there is no contact and no zero clearance.
    pub fn physics_step(
        &mut self,
        t0_s: f64,
        dt_s: f64,
        a_ned_m: &Vector3<f64>,
        b_ned_m: &Vector3<f64>,
        vel_ned_mps: &Vector3<f64>,
        airborne: bool,
    ) -> Option<CollisionRecord> {
        let hit = if self.in_contact {
            None
        } else {
            self.checker.first_contact(a_ned_m, b_ned_m)
        };
        let r = self.checker.body_radius_m();
        let (d, obstacle) = self.checker.clearance(b_ned_m);
        self.in_contact = d < r;
        if airborne || hit.is_some() {
            // In contact the distance is 0 (not the penetration's negative depth).
            let (surface, at, when, what) = match &hit {
                Some(h) => (
                    0.0,
                    h.collision.at_ned_m,
                    t0_s + h.fraction * dt_s,
                    h.collision.obstacle,
                ),
                None => ((d - r).max(0.0), *b_ned_m, t0_s + dt_s, obstacle),
            };
            if self.min_clearance.as_ref().is_none_or(|m| surface < m.0) {
                self.min_clearance = Some((
                    surface,
                    ClearanceRecord {
                        time_s: when,
                        pos_world_m: arr(ned_to_world(at)),
                        obstacle: what.to_string(),
                    },
                ));
            }
        }
        let h = hit?;
        self.collisions += 1;
        let c = h.collision;
        let w = self.checker.world();
        let record = CollisionRecord {
            time_s: t0_s + h.fraction * dt_s,
            pos_ned_m: arr(c.at_ned_m),
            pos_world_m: arr(ned_to_world(c.at_ned_m)),
            speed_mps: vel_ned_mps.norm(),
            obstacle: match c.obstacle {
                Obstacle::Block(i) => format!("blocks[{i}]"),
                Obstacle::Bounds => "bounds".into(),
            },
            block: match c.obstacle {
                Obstacle::Block(i) => Some(BlockRecord {
                    index: i,
                    extents: w.blocks[i].aabb.world_extents(),
                    color: w.blocks[i].color_rgb,
                }),
                Obstacle::Bounds => None,
            },
            bound: match c.obstacle {
                Obstacle::Block(_) => None,
                Obstacle::Bounds => Some(bound_face(self.checker.walls(), &c.at_ned_m)),
            },
        };
        self.first.get_or_insert_with(|| record.clone());
        Some(record)
    }

    /// One lockstep frame's true state, for the course's timing.
    pub fn frame(&mut self, t_s: f64, p_ned_m: &Vector3<f64>, v_ned_mps: &Vector3<f64>) {
        if let Some(c) = &mut self.course {
            c.update(t_s, p_ned_m, v_ned_mps);
        }
    }

    /// A sentence for logs: `blocks[3] [..] (colour ..)` or `the bounds' xmax wall`.
    pub fn describe(&self, c: &CollisionRecord) -> String {
        match (&c.block, c.bound) {
            (Some(b), _) => format!(
                "blocks[{}] {:?}{}",
                b.index,
                b.extents,
                b.color
                    .map(|c| format!(" (colour {c:?})"))
                    .unwrap_or_default()
            ),
            (None, Some(face)) => format!("the bounds' {face} wall"),
            (None, None) => c.obstacle.clone(),
        }
    }

    pub fn report(&self) -> WorldReport {
        let stop = self.course.as_ref().and_then(CourseTiming::stop);
        WorldReport {
            world: self.checker.world().name.clone(),
            body_radius_m: self.checker.body_radius_m(),
            spawn_world_m: arr(ned_to_world(self.spawn_ned_m)),
            collisions: self.collisions,
            collision: self.first.clone(),
            min_clearance_m: self.min_clearance.as_ref().map(|m| m.0),
            min_clearance_at: self.min_clearance.as_ref().map(|m| m.1.clone()),
            left_start_at_s: self.course.as_ref().and_then(CourseTiming::left_start_at_s),
            stopped_at_goal_s: stop.map(|s| s.stopped_at_s),
            time_to_goal_s: stop.map(|s| s.stopped_at_s - s.left_start_at_s),
            goal_error_m: stop.map(|s| s.goal_error_m),
            path_length_m: stop.map(|s| s.path_length_m),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    fn world(name: &str) -> World {
        let p = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../missions/worlds/course")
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

    fn parse(text: &str) -> World {
        World::parse(text, "t.json").unwrap()
    }

    #[test]
    fn the_vehicle_spawns_on_the_floor_below_start() {
        let c = CollisionChecker::new(small(), 0.1, Floor::Ground).unwrap();
        // start [1, 1, 1]: 1 m east, 1 m north, 1 m up; the floor below it is NED z = 0.
        assert_eq!(spawn_point(&c).unwrap(), Vector3::new(1.0, 1.0, 0.0));
    }

    #[test]
    fn worlds_that_cannot_be_flown_from_start_are_refused_naming_the_field() {
        let cases = [
            // The floor above the ground.
            (
                r#"{"bounds": {"extents": [0, 10, 0, 10, 0.5, 4]}, "blocks": [], "start": [1, 1, 1]}"#,
                "bounds.extents",
                "zmin 0.5 > 0",
            ),
            (
                r#"{"bounds": {"extents": [0, 10, 0, 10, 0, 4]}, "blocks": []}"#,
                "start",
                "missing",
            ),
            // A shelf beside the start's column, 5 cm from it: the climb grazes its side.
            (
                r#"{"bounds": {"extents": [0, 10, 0, 10, 0, 4]},
                    "blocks": [{"extents": [1.05, 2, 0.5, 1.5, 0.3, 0.6]}], "start": [1, 1, 1]}"#,
                "start",
                "climbing from the ground to it touches blocks[0]",
            ),
            // Under a ceiling block: standing on the floor below it is fine, the climb is not.
            (
                r#"{"bounds": {"extents": [0, 10, 0, 10, 0, 4]},
                    "blocks": [{"extents": [0, 10, 0, 10, 2, 4]}], "start": [1, 1, 1.95]}"#,
                "start",
                "climbing from the ground to it touches blocks[0]",
            ),
            // Standing 5 cm from a wall with a 0.1 m body.
            (
                r#"{"bounds": {"extents": [0, 10, 0, 10, 0, 4]}, "blocks": [], "start": [0.05, 5, 1]}"#,
                "start",
                "on the ground below it (the floor or a block's top) touches the bounds' xmin wall",
            ),
            // The goal within a body radius of a block.
            (
                r#"{"bounds": {"extents": [0, 10, 0, 10, 0, 4]},
                    "blocks": [{"extents": [5, 6, 5, 6, 0, 4], "color": [0, 1, 0]}],
                    "start": [1, 1, 1], "goal": [4.95, 5.5, 1]}"#,
                "goal",
                "touches blocks[0]",
            ),
        ];
        for (text, field, message) in cases {
            let e = WorldMonitor::new(parse(text), 0.1).unwrap_err();
            assert_eq!(e.field, field, "{e}");
            let shown = e.to_string();
            assert!(shown.starts_with(&format!("t.json: {field}: ")), "{shown}");
            assert!(shown.contains(message), "{shown} lacks {message:?}");
        }
    }

    #[test]
    fn bound_faces_are_named_in_the_file_axes() {
        let b = small().bounds; // x 0..10 east, y 0..10 north, z 0..4 up
        let at = |x: f64, y: f64, z: f64| {
            bound_face(&b, &missions::world::world_to_ned(Vector3::new(x, y, z)))
        };
        assert_eq!(at(0.05, 5.0, 2.0), "xmin");
        assert_eq!(at(9.95, 5.0, 2.0), "xmax");
        assert_eq!(at(5.0, 0.05, 2.0), "ymin");
        assert_eq!(at(5.0, 10.2, 2.0), "ymax");
        assert_eq!(at(5.0, 5.0, 3.99), "zmax");
        assert_eq!(at(5.0, 5.0, 0.01), "zmin");
    }

    /// A flight in `small()` (block 4..6 m east and north, up to 2 m) by a body of 0.1 m.
    fn monitor() -> WorldMonitor {
        WorldMonitor::new(small(), 0.1).unwrap()
    }

    #[test]
    fn standing_on_the_floor_is_neither_a_collision_nor_zero_clearance() {
        let mut m = monitor();
        let spawn = m.spawn_ned_m();
        // Resting (the body's lower half below the floor plane): no contact, no clearance yet.
        for k in 0..10 {
            let t = f64::from(k) * 1e-3;
            assert!(m
                .physics_step(t, 1e-3, &spawn, &spawn, &Vector3::zeros(), false)
                .is_none());
        }
        let r = m.report();
        assert_eq!(r.collisions, 0);
        assert_eq!(r.min_clearance_m, None);
        assert_eq!(r.spawn_world_m, [1.0, 1.0, 0.0]);
        // Airborne 0.3 m up: the floor still does not count; the nearest is a side wall 1 m
        // away (start is 1 m from the xmin and ymin walls), minus the body.
        let up = Vector3::new(1.0, 1.0, -0.3);
        assert!(m
            .physics_step(0.01, 1e-3, &spawn, &up, &Vector3::zeros(), true)
            .is_none());
        let r = m.report();
        assert!((r.min_clearance_m.unwrap() - 0.9).abs() < 1e-12, "{r:?}");
        assert_eq!(r.min_clearance_at.unwrap().obstacle, "the bounds");
    }

    #[test]
    fn a_block_top_is_ground_from_above_and_its_sides_and_edges_are_not() {
        // small(): block 4..6 m east and north, 0..2 m up; NED x north, y east, z down.
        let m = WorldMonitor::new(
            World::parse(
                r#"{"bounds": {"extents": [0, 10, 0, 10, 0, 4]},
                    "blocks": [{"extents": [4, 6, 4, 6, 0, 2]}],
                    "start": [5, 5, 3], "goal": [9, 9, 3]}"#,
                "top.json",
            )
            .unwrap(),
            0.1,
        )
        .unwrap();
        // The start is over the block: the vehicle stands on its top, 2 m up.
        assert_eq!(m.spawn_ned_m(), Vector3::new(5.0, 5.0, -2.0));
        assert_eq!(m.report().spawn_world_m, [5.0, 5.0, 2.0]);
        let c = m.checker();
        assert_eq!(c.ground_below_m(&Vector3::new(5.0, 5.0, -3.0)), -2.0);
        assert_eq!(
            c.ground_below_m(&Vector3::new(5.0, 5.0, -1.0)),
            0.0,
            "under the top"
        );
        assert_eq!(
            c.ground_below_m(&Vector3::new(7.0, 5.0, -3.0)),
            0.0,
            "beside it"
        );
        // Resting on the top (the body's lower half below it) is no contact, nor is settling a
        // few millimetres into it after a lift-off (the physics stands it back on top; an x500
        // leaving over_under's start block sank 1 mm and was a collision) ...
        assert!(c.contact_at(&Vector3::new(5.0, 5.0, -2.0)).is_none());
        assert!(c.contact_at(&Vector3::new(5.0, 5.0, -1.997)).is_none());
        assert_eq!(c.ground_below_m(&Vector3::new(5.0, 5.0, -1.997)), -2.0);
        // ... while deeper than the tolerance, over the footprint, is inside the block.
        assert!(c.contact_at(&Vector3::new(5.0, 5.0, -1.9)).is_some());
        // ... but the same height just outside the footprint touches the side, and the top's
        // edge seen from beside it is an edge.
        let side = c.contact_at(&Vector3::new(5.0, 6.05, -1.9)).unwrap();
        assert_eq!(side.obstacle, Obstacle::Block(0));
        assert!(c.contact_at(&Vector3::new(5.0, 6.05, -2.05)).is_some());
        // A descent straight onto the top: no collision on the way down.
        let mut m = m;
        let mut p = Vector3::new(5.0, 5.0, -3.0);
        let v = Vector3::new(0.0, 0.0, 0.5);
        for k in 0..2000 {
            let next = p + v * 1e-3;
            if next.z > -2.0 {
                break;
            }
            let hit = m.physics_step(f64::from(k) * 1e-3, 1e-3, &p, &next, &v, true);
            assert!(hit.is_none(), "{hit:?} at {next}");
            p = next;
        }
        assert_eq!(m.report().collisions, 0);
    }

    #[test]
    fn flying_into_a_block_is_one_collision_that_names_it() {
        let mut m = monitor();
        // Eastwards at 1.5 m up, 5 m north, towards the block's west face (4 m east).
        let v = Vector3::new(0.0, 2.0, 0.0);
        let mut hits = vec![];
        let mut p = Vector3::new(5.0, 3.0, -1.5);
        for k in 0..1000 {
            let next = p + v * 1e-3;
            if let Some(h) = m.physics_step(f64::from(k) * 1e-3, 1e-3, &p, &next, &v, true) {
                hits.push(h);
            }
            p = next;
        }
        // It kept going through the block (nothing stops it here): one contact, counted once.
        assert_eq!(hits.len(), 1);
        let h = &hits[0];
        assert_eq!(h.obstacle, "blocks[0]");
        let b = h.block.as_ref().unwrap();
        assert_eq!((b.index, b.extents), (0, [4.0, 6.0, 4.0, 6.0, 0.0, 2.0]));
        assert_eq!(h.bound, None);
        // The body touches the face (east 4.0) with its centre at 3.9: 0.45 s after 3.0.
        assert!((h.pos_world_m[0] - 3.9).abs() < 1e-6, "{h:?}");
        assert!((h.time_s - 0.45).abs() < 1e-6, "{h:?}");
        assert!((h.speed_mps - 2.0).abs() < 1e-12);
        let r = m.report();
        assert_eq!(r.collisions, 1);
        assert_eq!(r.collision.as_ref(), Some(h));
        assert_eq!(r.min_clearance_m, Some(0.0));
        assert!(m
            .describe(h)
            .starts_with("blocks[0] [4.0, 6.0, 4.0, 6.0, 0.0, 2.0]"));
    }

    #[test]
    fn a_wall_contact_names_the_face() {
        let mut m = monitor();
        let v = Vector3::new(3.0, 0.0, 0.0); // north, towards ymax (10 m)
        let a = Vector3::new(9.85, 1.0, -1.0);
        let b = a + v * 1e-1;
        let h = m.physics_step(1.0, 1e-1, &a, &b, &v, true).unwrap();
        assert_eq!((h.obstacle.as_str(), h.bound), ("bounds", Some("ymax")));
        assert!(h.block.is_none());
        assert!((h.pos_world_m[1] - 9.9).abs() < 1e-6);
    }

    /// The course timing on a made-up flight: climb at start, wait, fly 8 m east at 2 m/s
    /// (accelerating over 1 s), stop at the goal, then land.
    #[test]
    fn course_timing_from_leaving_start_to_the_stop_at_the_goal() {
        let start = Vector3::new(1.0, 1.0, -1.0);
        let goal = Vector3::new(1.0, 9.0, -1.0);
        let mut c = CourseTiming::new(start, goal);
        let dt = 0.004;
        let mut t = 0.0;
        let feed = |c: &mut CourseTiming, p: Vector3<f64>, v: Vector3<f64>, t: &mut f64| {
            c.update(*t, &p, &v);
            *t += dt;
        };
        // Climb 1 m in 2 s, hover 1 s.
        for k in 0..500 {
            let z = -(f64::from(k) * dt / 2.0);
            feed(
                &mut c,
                Vector3::new(1.0, 1.0, z),
                Vector3::new(0.0, 0.0, -0.5),
                &mut t,
            );
        }
        for _ in 0..250 {
            feed(&mut c, start, Vector3::zeros(), &mut t);
        }
        let leave_t = t;
        // Trapezoid: 0 -> 2 m/s in 1 s, 3 s at 2 m/s, 2 -> 0 in 1 s: 8 m in 5 s.
        let (a, vmax) = (2.0, 2.0);
        let (mut e, mut v) = (0.0f64, 0.0f64);
        while c.stop().is_none() && e < 8.0 {
            let to_go = 8.0 - e;
            v = if to_go <= v * v / (2.0 * a) {
                (v - a * dt).max(0.0)
            } else {
                (v + a * dt).min(vmax)
            };
            e = (e + v * dt).min(8.0);
            feed(
                &mut c,
                Vector3::new(1.0, 1.0 + e, -1.0),
                Vector3::new(0.0, v, 0.0),
                &mut t,
            );
        }
        let s = c.stop().unwrap();
        // Left at the last still sample, stopped when the speed fell below 0.05 m/s (25 ms
        // and 0.6 mm before the end of the braking).
        // (the first 20 ms of the acceleration are below 0.05 m/s too).
        assert!(
            (s.left_start_at_s - leave_t - 0.02).abs() < 1e-6,
            "{s:?} {leave_t}"
        );
        assert!((s.stopped_at_s - leave_t - 5.0).abs() < 0.05, "{s:?}");
        assert!(s.goal_error_m < 2e-3, "{s:?}");
        assert!((s.path_length_m - 8.0).abs() < 2e-3, "{s:?}");
        // Nothing after the stop counts.
        feed(
            &mut c,
            Vector3::new(1.0, 9.0, -0.5),
            Vector3::new(0.0, 0.0, 0.5),
            &mut t,
        );
        assert_eq!(c.stop(), Some(s));
    }

    /// A course timer from (0, 0) to a goal 2 m east, 1 m up, after the vehicle left the
    /// start at t = 0 and is half way there at 1 m/s at t = 1 s.
    fn left_for_a_goal_2_m_east() -> CourseTiming {
        let start = Vector3::new(0.0, 0.0, -1.0);
        let mut c = CourseTiming::new(start, Vector3::new(0.0, 2.0, -1.0));
        c.update(0.0, &start, &Vector3::zeros());
        c.update(
            1.0,
            &Vector3::new(0.0, 1.0, -1.0),
            &Vector3::new(0.0, 1.0, 0.0),
        );
        c
    }

    #[test]
    fn a_hover_that_wanders_near_the_goal_is_a_stop_once_it_has_settled() {
        let mut c = left_for_a_goal_2_m_east();
        // Near the goal at 0.08 m/s, never below 0.05: a stop from 2 s once 1 s has passed;
        // a moment at 0.2 m/s before that starts the wait again.
        for (t, v) in [
            (2.0, 0.08),
            (2.5, 0.2),
            (2.6, 0.08),
            (3.0, 0.08),
            (3.5, 0.08),
        ] {
            c.update(t, &Vector3::new(0.0, 1.9, -1.0), &Vector3::new(0.0, v, 0.0));
            assert_eq!(c.stop(), None, "{t}");
        }
        c.update(
            3.6,
            &Vector3::new(0.0, 1.9, -1.0),
            &Vector3::new(0.0, 0.08, 0.0),
        );
        let s = c.stop().unwrap();
        assert_eq!(s.stopped_at_s, 2.6);
        assert!((s.goal_error_m - 0.1).abs() < 1e-9);
    }

    #[test]
    fn a_landing_that_begins_before_a_full_stop_ends_the_course() {
        let mut c = left_for_a_goal_2_m_east();
        // 3 cm short, drifting at 0.08 m/s, and already descending at 0.3 m/s: landing.
        c.update(
            2.0,
            &Vector3::new(0.0, 1.97, -1.0),
            &Vector3::new(0.0, 0.08, 0.3),
        );
        let s = c.stop().unwrap();
        assert_eq!(s.stopped_at_s, 2.0);
        assert!((s.goal_error_m - 0.03).abs() < 1e-9);
        assert_eq!(s.left_start_at_s, 0.0);
        assert!((s.path_length_m - 1.97).abs() < 1e-9);
    }
}
