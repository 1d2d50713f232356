//! What one step of the core takes and publishes: [`StepInput`] (one simulator frame),
//! [`StepOutput`] (the motor commands and every setpoint on the way, for telemetry, logs, scoring
//! and tests) and the [`FlightStatus`]. Plain data, below [`crate::core`] (which re-exports it)
//! and the shells that read it (the observer, the flight log), so that those never need the core.

use link::battery::BatteryReading;
use link::hil::{ActuatorCommand, GpsFix, SensorFrame, TruthState};
use link::range::RangeScan;
use link::vision::FeatureFrame;
use serde::Serialize;

use crate::navigation::mission::CrossTrack;
use crate::types::{ControlStages, MotorCommands, NavState, PositionSetpoint, ThrustTorque};
use crate::vehicle::FlightMode;

/// Inputs of one step: one simulator frame.
#[derive(Debug, Clone, Copy)]
pub struct StepInput<'a> {
    pub sensors: &'a SensorFrame,
    pub gps: Option<&'a GpsFix>,
    pub truth: Option<&'a TruthState>,
    /// A range scan taken at this frame (the simulator's `--range-sensor`).
    pub scan: Option<&'a RangeScan>,
    /// A stereo frame delivered with this frame (the simulator's `--camera`; its `time_us` is
    /// the image time, a latency earlier).
    pub features: Option<&'a FeatureFrame>,
    /// The battery's reading, when the simulator sent one with this frame.
    pub battery: Option<&'a BatteryReading>,
}

impl<'a> StepInput<'a> {
    /// A frame with the true state next to the measurements (in-process flights against the
    /// simulator, which knows it).
    pub fn with_truth(
        sensors: &'a SensorFrame,
        gps: Option<&'a GpsFix>,
        truth: &'a TruthState,
    ) -> Self {
        Self {
            sensors,
            gps,
            truth: Some(truth),
            scan: None,
            features: None,
            battery: None,
        }
    }
}

/// Where the flight is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum FlightStatus {
    /// On the ground, disarmed, waiting for a valid state.
    Waiting,
    Flying,
    /// Landed and disarmed after a flight.
    Landed,
    /// The failure detector terminated the flight in the air: motors off, falling.
    Terminated,
}

/// What the core publishes each step (for logs, telemetry, scoring and tests).
#[derive(Debug, Clone, Copy)]
pub struct StepOutput {
    pub command: ActuatorCommand,
    pub nav: Option<NavState>,
    /// The position setpoint flown this step (none on the ground).
    pub setpoint: Option<PositionSetpoint>,
    /// The setpoint is a landing descent (its vertical axis a speed, not a position).
    pub landing: bool,
    pub wrench: Option<ThrustTorque>,
    /// The controller's setpoints below the position setpoint (velocity, attitude, rates), when
    /// it ran this step (not on the ground or while disarmed).
    pub stages: Option<ControlStages>,
    pub motors: MotorCommands,
    /// The flight mode after this step.
    pub mode: FlightMode,
    pub status: FlightStatus,
    /// The deviation from the waypoint run being flown, while one is.
    pub cross_track: Option<CrossTrack>,
}
