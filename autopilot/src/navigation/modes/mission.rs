//! AUTO.MISSION: the uploaded mission, flown by the commander's
//! [`MissionExecutor`](crate::navigation::mission::MissionExecutor), whose state outlasts the
//! mode (a pause in Hold keeps the current item; entering the mode again resumes it).

use super::{ModeContext, ModeOutput, ModeStep};
use crate::navigation::mission::MissionExecutor;

/// Entered armed: start (or resume) the mission.
pub fn enter(
    mission: &mut MissionExecutor,
    ctx: &ModeContext<'_>,
    out: &mut ModeOutput,
) -> Result<(), String> {
    mission.start(ctx, out)
}

pub fn update(
    mission: &mut MissionExecutor,
    ctx: &ModeContext<'_>,
    out: &mut ModeOutput,
) -> ModeStep {
    mission.update(ctx, out)
}

/// Left for another mode; a switch to Hold pauses the mission.
pub fn exit(mission: &mut MissionExecutor, to_hold: bool, out: &mut ModeOutput) {
    mission.leave(to_hold, out);
}
