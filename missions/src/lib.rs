//! Mission model and the bring-up scenarios.
//!
//! [`scenario`] holds the setpoint scenarios used to bring a vehicle up (seed 2's tuning
//! flights): hover, altitude and lateral steps, and a box. The MAVLink mission model and the
//! file formats join them here.

pub mod scenario;
