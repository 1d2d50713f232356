//! Navigation: turns a plan into position setpoints.
//!
//! * [`modes`]: the flight modes (take-off, hold, mission, return, land), one file each.
//! * [`mission`]: the mission sequence (DO items, DO_JUMP counting) and its executor.
//! * [`moves`]: point-to-point minimum-jerk moves of the setpoint.
//! * [`track`]: the leg geometry and the signed cross-track deviation dZ (seed 1 eq. 15).
//! * [`switching`]: fly-by / fly-over waypoint switching (seed 1 section III-C).
//! * [`trajectory`]: minimum-jerk segments and plans (seed 2 section VIII).
//! * [`spline`]: the globally minimum-jerk spline through waypoints, for planned routes.
//! * [`guidance`]: [`guidance::PathFollower`], the vehicle-agnostic waypoint follower the
//!   mission modes call.
//! * [`planning`]: global planning on a known map: voxel grid, A*, RDP, trajectory check
//!   (seed 2 sections III and VIII).
//! * [`paper`]: seed 1's section IV replayed with the same guidance on a fixed-wing-like model.

pub mod guidance;
pub mod mission;
pub mod modes;
pub mod moves;
pub mod paper;
pub mod params;
pub mod planning;
pub mod spline;
pub mod switching;
pub mod track;
pub mod trajectory;

pub use params::NavParams;
