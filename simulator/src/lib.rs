//! The simulator: owns physical truth.
//!
//! Pure core ([`sim::Simulation`], stepped one lockstep frame at a time) built from
//! [`physics`] (6-DOF rigid body, rotor models, drag, ground contact), [`wind`],
//! [`sensors`], [`range`] (the range sensor's rays) and [`camera`] (the stereo camera's
//! features), [`battery`] (the pack the rotors draw); [`world`] checks the body against a world's blocks and bounds at every physics
//! step (with [`SimConfig::world`]) and scores the course; [`node`] is the I/O shell that speaks the HIL message set over UDP in lockstep.

pub mod battery;
pub mod camera;
pub mod fault;
pub mod node;
pub mod params;
pub mod physics;
pub mod range;
pub mod sensors;
pub mod sim;
pub mod wind;
pub mod world;

/// The noise streams' generator, shared with the autopilot's tests and paper replay.
pub use link::rng;
pub use params::{SimConfig, Wind};
pub use sim::{Frame, Simulation};
