//! PX4 flight modes as ground stations see them: `custom_mode = (sub << 24) | (main << 16)`.

use serde::Serialize;

/// PX4 main modes.
pub mod main_mode {
    pub const MANUAL: u8 = 1;
    pub const ALTCTL: u8 = 2;
    pub const POSCTL: u8 = 3;
    pub const AUTO: u8 = 4;
    pub const ACRO: u8 = 5;
    pub const OFFBOARD: u8 = 6;
    pub const STABILIZED: u8 = 7;
}

/// PX4 AUTO sub-modes.
pub mod auto_sub {
    pub const READY: u8 = 1;
    pub const TAKEOFF: u8 = 2;
    pub const LOITER: u8 = 3;
    pub const MISSION: u8 = 4;
    pub const RTL: u8 = 5;
    pub const LAND: u8 = 6;
    pub const FOLLOW_TARGET: u8 = 8;
}

/// The modes this vehicle flies. Manual modes need a pilot on sticks, which does not exist here,
/// so switching to them is refused with a reason. OFFBOARD flies a companion's setpoint stream.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize)]
pub enum FlightMode {
    /// AUTO.TAKEOFF: climb to MIS_TAKEOFF_ALT (or the commanded altitude), then Hold.
    Takeoff,
    /// AUTO.LOITER (QGC's "Hold"): hold position; on the ground, wait.
    Hold,
    /// AUTO.MISSION.
    Mission,
    /// AUTO.RTL ("Return").
    Return,
    /// AUTO.LAND.
    Land,
    /// OFFBOARD: fly the setpoints a companion computer streams (SET_POSITION_TARGET_*).
    Offboard,
    /// ORBIT (MAV_CMD_DO_ORBIT): round a circle. PX4 reports it as POSCTL's ORBIT sub-mode.
    Orbit,
    /// POSCTL ("Position"): fly on the sticks of MANUAL_CONTROL.
    Position,
    /// AUTO.FOLLOW_TARGET ("Follow Me"): follow the FOLLOW_TARGET a ground station streams.
    FollowMe,
}

/// PX4 POSCTL sub-modes.
pub mod posctl_sub {
    pub const ORBIT: u8 = 1;
}

impl FlightMode {
    pub fn custom_mode(self) -> u32 {
        let (main, sub) = self.main_sub();
        (u32::from(sub) << 24) | (u32::from(main) << 16)
    }

    pub fn main_sub(self) -> (u8, u8) {
        if self == Self::Offboard {
            return (main_mode::OFFBOARD, 0);
        }
        if self == Self::Orbit {
            return (main_mode::POSCTL, posctl_sub::ORBIT);
        }
        if self == Self::Position {
            return (main_mode::POSCTL, 0);
        }
        let sub = match self {
            Self::Takeoff => auto_sub::TAKEOFF,
            Self::Hold => auto_sub::LOITER,
            Self::Mission => auto_sub::MISSION,
            Self::Return => auto_sub::RTL,
            Self::Land => auto_sub::LAND,
            Self::FollowMe => auto_sub::FOLLOW_TARGET,
            Self::Offboard | Self::Orbit | Self::Position => 0,
        };
        (main_mode::AUTO, sub)
    }

    /// The name QGroundControl and MAVSDK show.
    pub fn name(self) -> &'static str {
        match self {
            Self::Takeoff => "Takeoff",
            Self::Hold => "Hold",
            Self::Mission => "Mission",
            Self::Return => "Return",
            Self::Land => "Land",
            Self::Offboard => "Offboard",
            Self::Orbit => "Orbit",
            Self::Position => "Position",
            Self::FollowMe => "Follow Me",
        }
    }

    /// PX4's name of the mode (what `commander status` and Flight Review show).
    pub fn px4_name(self) -> &'static str {
        match self {
            Self::Takeoff => "AUTO.TAKEOFF",
            Self::Hold => "AUTO.LOITER",
            Self::Mission => "AUTO.MISSION",
            Self::Return => "AUTO.RTL",
            Self::Land => "AUTO.LAND",
            Self::Offboard => "OFFBOARD",
            Self::Orbit => "ORBIT",
            Self::Position => "POSCTL",
            Self::FollowMe => "AUTO.FOLLOW_TARGET",
        }
    }

    /// Decodes a requested PX4 mode. `Err` names a mode that exists in PX4 but not here.
    pub fn from_main_sub(main: u8, sub: u8) -> Result<Self, String> {
        use main_mode::*;
        match (main, sub) {
            (AUTO, auto_sub::TAKEOFF) => Ok(Self::Takeoff),
            // READY is PX4's "auto, nothing to do": the same as Hold here.
            (AUTO, auto_sub::LOITER | auto_sub::READY) => Ok(Self::Hold),
            (AUTO, auto_sub::MISSION) => Ok(Self::Mission),
            (AUTO, auto_sub::RTL) => Ok(Self::Return),
            (AUTO, auto_sub::LAND) => Ok(Self::Land),
            (AUTO, auto_sub::FOLLOW_TARGET) => Ok(Self::FollowMe),
            (POSCTL, posctl_sub::ORBIT) => {
                Err("ORBIT is entered with MAV_CMD_DO_ORBIT (a circle to fly)".into())
            }
            (POSCTL, 0) => Ok(Self::Position),
            (MANUAL | ALTCTL | POSCTL | ACRO | STABILIZED, _) => Err(format!(
                "{} flies attitude or rates on the sticks, which this SITL vehicle does not \
                 (POSCTL does, from MANUAL_CONTROL)",
                main_name(main)
            )),
            (OFFBOARD, _) => Ok(Self::Offboard),
            (AUTO, s) => Err(format!("AUTO sub-mode {s} is not supported")),
            (m, _) => Err(format!("unknown PX4 main mode {m}")),
        }
    }

    /// Decodes a packed `custom_mode` (SET_MODE, HEARTBEAT).
    pub fn from_custom_mode(custom: u32) -> Result<Self, String> {
        Self::from_main_sub(((custom >> 16) & 0xff) as u8, ((custom >> 24) & 0xff) as u8)
    }

    /// Decodes MAV_CMD_DO_SET_MODE's (base mode, main mode, sub-mode) as PX4's commander does.
    /// With MAV_MODE_FLAG_CUSTOM_MODE_ENABLED in the base mode: the PX4 custom mode, where AUTO
    /// without a sub-mode means MISSION. Without it, the base mode's flags: AUTO_ENABLED means
    /// MISSION (what MAVProxy's numeric `mode 4` and scripts sending MAV_MODE_AUTO_ARMED ask
    /// for), MANUAL_INPUT_ENABLED a manual mode.
    pub fn from_px4_request(base_mode: u8, main: u8, sub: u8) -> Result<Self, String> {
        const CUSTOM_MODE_ENABLED: u8 = 1;
        const AUTO_ENABLED: u8 = 4;
        const MANUAL_INPUT_ENABLED: u8 = 64;
        if base_mode & CUSTOM_MODE_ENABLED != 0 {
            if main == main_mode::AUTO && sub == 0 {
                return Ok(Self::Mission);
            }
            Self::from_main_sub(main, sub)
        } else if base_mode & AUTO_ENABLED != 0 {
            Ok(Self::Mission)
        } else if base_mode & MANUAL_INPUT_ENABLED != 0 {
            Err(
                "manual modes need manual control input, which this SITL vehicle has no source of"
                    .into(),
            )
        } else {
            Err(format!(
                "base mode {base_mode:#x} names no mode (no custom-mode, auto or manual-input flag)"
            ))
        }
    }
}

fn main_name(main: u8) -> &'static str {
    use main_mode::*;
    match main {
        MANUAL => "MANUAL",
        ALTCTL => "ALTCTL",
        POSCTL => "POSCTL",
        ACRO => "ACRO",
        STABILIZED => "STABILIZED",
        _ => "this mode",
    }
}

impl std::fmt::Display for FlightMode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn px4_encoding_round_trips() {
        assert_eq!(FlightMode::Mission.custom_mode(), 0x0404_0000);
        assert_eq!(FlightMode::Hold.custom_mode(), 0x0304_0000);
        for m in [
            FlightMode::Takeoff,
            FlightMode::Hold,
            FlightMode::Mission,
            FlightMode::Return,
            FlightMode::Land,
            FlightMode::Offboard,
        ] {
            assert_eq!(FlightMode::from_custom_mode(m.custom_mode()), Ok(m));
        }
        assert_eq!(FlightMode::Offboard.custom_mode(), 0x0006_0000);
        assert_eq!(FlightMode::from_main_sub(3, 0), Ok(FlightMode::Position));
        assert!(FlightMode::from_main_sub(2, 0)
            .unwrap_err()
            .contains("ALTCTL"));
        assert!(FlightMode::from_main_sub(8, 0).is_err());
    }

    #[test]
    fn do_set_mode_requests_decode_as_px4_decodes_them() {
        use FlightMode::*;
        // PX4 custom modes (MAVSDK, QGC, MAVProxy's `long DO_SET_MODE 1 4 4`), armed or not.
        assert_eq!(FlightMode::from_px4_request(1, 4, 4), Ok(Mission));
        assert_eq!(FlightMode::from_px4_request(129, 4, 3), Ok(Hold));
        assert_eq!(FlightMode::from_px4_request(157, 4, 6), Ok(Land));
        assert_eq!(FlightMode::from_px4_request(1, 4, 0), Ok(Mission));
        assert_eq!(FlightMode::from_px4_request(1, 3, 0), Ok(Position));
        assert!(FlightMode::from_px4_request(1, 2, 0)
            .unwrap_err()
            .contains("ALTCTL"));
        // Base-mode flags only: MAVProxy's `mode 4`, MAV_MODE_AUTO_ARMED (220), MAV_MODE_AUTO_DISARMED (92).
        for base in [4, 220, 92] {
            assert_eq!(FlightMode::from_px4_request(base, 0, 0), Ok(Mission));
        }
        // MAV_MODE_MANUAL_ARMED (192), and nothing at all.
        assert!(FlightMode::from_px4_request(192, 0, 0)
            .unwrap_err()
            .contains("manual"));
        assert!(FlightMode::from_px4_request(0, 4, 4).is_err());
    }
}
