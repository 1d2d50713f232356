//! MAVLink vocabulary shared by both processes.
//!
//! * [`codec`]: MAVLink 1/2 frames to and from byte slices, with counted failures.
//! * [`hil`]: the simulator link (PX4's HIL_* message set) as typed SI structs.
//! * [`geo`]: WGS-84 home, NED offsets <-> latitude/longitude/altitude, wire units.
//! * [`airframe`]: the vehicle description both ends load: mass, inertia, rotor layout and order.
//! * [`udp`]: a lockstep-friendly UDP endpoint (spin briefly, then block).
//! * [`rng`]: the deterministic random streams (simulator noise, paper replay, tests).
//! * [`validate`]: the range checks of configuration values.
//!
//! Frames: NED earth frame, FRD body frame, SI units. Wire units (degE7, mm, cm/s, gauss, hPa)
//! exist only inside the conversion functions of [`hil`] and [`geo`].

pub mod airframe;
pub mod codec;
pub mod geo;
pub mod hil;
pub mod param;
pub mod rng;
pub mod shutdown;
pub mod udp;
pub mod validate;

pub use mavlink;
pub use mavlink::dialects::common;
pub use mavlink::dialects::common::MavMessage;

/// A COMMAND_LONG of `command` with `params` 1 to 7 for `target` (system, component), as first
/// sent (confirmation 0).
pub fn command_long(command: common::MavCmd, params: [f32; 7], target: (u8, u8)) -> MavMessage {
    let [param1, param2, param3, param4, param5, param6, param7] = params;
    MavMessage::COMMAND_LONG(common::COMMAND_LONG_DATA {
        param1,
        param2,
        param3,
        param4,
        param5,
        param6,
        param7,
        command,
        target_system: target.0,
        target_component: target.1,
        confirmation: 0,
    })
}

/// Standard gravity, m/s^2 (the value PX4 and the MAVLink HIL messages assume).
pub const GRAVITY_MPS2: f64 = 9.80665;

/// Default UDP port of the simulator link, as PX4 SITL.
pub const DEFAULT_SIM_PORT: u16 = 4560;
