//! The flight stack as a pure, steppable core plus a thin I/O shell.
//!
//! * [`core::Autopilot`]: stepped once per simulator frame with that frame's sensors (and ground
//!   truth for scoring); returns the motor commands.
//! * [`control`]: seed 1's cascaded PID, seed 2's SE(3) controller, the mixer.
//! * [`navigation`]: scenarios and trajectories.
//! * [`score`]: tracking and step-response metrics against truth.
//! * [`node`]: the UDP shell (lockstep simulator link); the binary is `src/bin/autopilot.rs`.
//! * [`log`]: the flight log (MCAP) and its review. It reads only plain data: [`step`] (what a
//!   core step took and published), [`events`] (what happened), [`types`], [`vehicle`] and
//!   estimation types, never the core, the commander or the ground-station server; its figures
//!   share [`plotting`] with the paper replay's.

pub mod commander;
pub mod control;
pub mod core;
pub mod datadir;
pub mod estimation;
pub mod events;
pub mod gcs;
pub mod log;
pub mod navigation;
pub mod node;
pub mod observer;
pub mod params;
pub mod plotting;
pub mod score;
pub mod simlink;
pub mod step;
pub mod types;
pub mod vehicle;
pub mod vibration;

pub use crate::core::{Autopilot, StepInput, StepOutput};
