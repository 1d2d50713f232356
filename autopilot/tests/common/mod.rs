//! What the in-process flight tests share (each file of `tests/` is its own crate and includes
//! this module with `mod common;`, Cargo's layout for code shared by integration tests): the
//! simulator and the autopilot set up on one vehicle, and the lockstep loop that flies the pure
//! autopilot against the pure simulator.

// Each test crate uses its own part of the module.
#![allow(dead_code)]

use std::ops::ControlFlow;

use autopilot::core::{Autopilot, FlightStatus, StepInput, StepOutput};
use autopilot::params::StateSourceKind;
use link::airframe::VehicleDoc;
use simulator::{Frame, SimConfig, Simulation};

/// `vehicle`'s document, the simulator with `config`, and the autopilot flying on `source` with
/// the simulator's home as its local origin (its own controller, no scenario).
pub fn sim_and_autopilot(
    vehicle: &str,
    config: SimConfig,
    source: StateSourceKind,
) -> (VehicleDoc, Simulation, Autopilot) {
    let doc = VehicleDoc::load(vehicle).unwrap();
    let home = config.home;
    let sim = Simulation::from_vehicle(&doc, config).unwrap();
    let ap = Autopilot::new(&doc, None, Some(source), Some(home), None).unwrap();
    (doc, sim, ap)
}

/// One step of a lockstep flight, as [`fly`]'s callback sees it.
pub struct Step<'a> {
    /// The frame's simulated time, s.
    pub t_s: f64,
    pub frame: &'a Frame,
    pub input: &'a StepInput<'a>,
    pub out: &'a StepOutput,
    /// The simulator reports a crash (before it advances past this frame).
    pub crashed: bool,
}

/// Flies `ap` against `sim` in lockstep for at most `limit_s` simulated seconds: each frame
/// (with the truth) is stepped, handed to `each`, and the simulator advanced with the step's
/// motor commands, until `each` breaks, the autopilot has landed or the simulator reports a
/// crash.
pub fn fly(
    sim: &mut Simulation,
    ap: &mut Autopilot,
    limit_s: f64,
    mut each: impl FnMut(&mut Autopilot, &Step) -> ControlFlow<()>,
) {
    while sim.time_s() < limit_s {
        let frame = sim.frame().clone();
        let input = StepInput {
            scan: frame.scan.as_ref(),
            features: frame.features.as_ref(),
            battery: frame.battery.as_ref(),
            ..StepInput::with_truth(&frame.sensors, frame.gps.as_ref(), &frame.truth)
        };
        let out = ap.step(&input);
        let step = Step {
            t_s: sim.time_s(),
            frame: &frame,
            input: &input,
            out: &out,
            crashed: sim.crashed(),
        };
        if each(ap, &step).is_break() || ap.status() == FlightStatus::Landed || sim.crashed() {
            break;
        }
        sim.advance(&out.command.motors);
    }
}

/// The tests' moment to arm: the pre-arm checks pass, after the first simulated second.
pub fn may_arm(ap: &Autopilot, t_s: f64) -> bool {
    ap.prearm_failure_now().is_none() && t_s > 1.0
}
