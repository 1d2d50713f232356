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

/// The modes this vehicle flies. The stick modes fly on MANUAL_CONTROL (a ground station's
/// virtual joystick); OFFBOARD flies a companion's setpoint stream.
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
    /// POSCTL ("Position"): fly on the sticks of MANUAL_CONTROL, position held when centred.
    Position,
    /// ALTCTL ("Altitude"): the sticks tilt, the altitude is held; nothing holds the position.
    Altitude,
    /// STABILIZED: the sticks tilt, the throttle is the thrust.
    Stabilized,
    /// MANUAL: on a multicopter, STABILIZED (PX4 flies both alike).
    Manual,
    /// ACRO: the sticks are body rates, the throttle the thrust.
    Acro,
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
        match self {
            Self::Position => return (main_mode::POSCTL, 0),
            Self::Altitude => return (main_mode::ALTCTL, 0),
            Self::Stabilized => return (main_mode::STABILIZED, 0),
            Self::Manual => return (main_mode::MANUAL, 0),
            Self::Acro => return (main_mode::ACRO, 0),
            _ => {}
        }
        let sub = match self {
            Self::Takeoff => auto_sub::TAKEOFF,
            Self::Hold => auto_sub::LOITER,
            Self::Mission => auto_sub::MISSION,
            Self::Return => auto_sub::RTL,
            Self::Land => auto_sub::LAND,
            Self::FollowMe => auto_sub::FOLLOW_TARGET,
            Self::Offboard
            | Self::Orbit
            | Self::Position
            | Self::Altitude
            | Self::Stabilized
            | Self::Manual
            | Self::Acro => 0,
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
            Self::Altitude => "Altitude",
            Self::Stabilized => "Stabilized",
            Self::Manual => "Manual",
            Self::Acro => "Acro",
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
            Self::Altitude => "ALTCTL",
            Self::Stabilized => "STABILIZED",
            Self::Manual => "MANUAL",
            Self::Acro => "ACRO",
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
            (POSCTL, s) => Err(format!("POSCTL sub-mode {s} is not supported")),
            (ALTCTL, _) => Ok(Self::Altitude),
            (STABILIZED, _) => Ok(Self::Stabilized),
            (MANUAL, _) => Ok(Self::Manual),
            (ACRO, _) => Ok(Self::Acro),
            (OFFBOARD, _) => Ok(Self::Offboard),
            (AUTO, s) => Err(format!("AUTO sub-mode {s} is not supported")),
            (m, _) => Err(format!("unknown PX4 main mode {m}")),
        }
    }

    /// The modes flown on MANUAL_CONTROL's sticks (entered only while they stream; their loss
    /// is NAV_RCL_ACT).
    pub fn on_sticks(self) -> bool {
        matches!(
            self,
            Self::Position | Self::Altitude | Self::Stabilized | Self::Manual | Self::Acro
        )
    }

    /// Decodes a packed `custom_mode` (SET_MODE, HEARTBEAT).
    pub fn from_custom_mode(custom: u32) -> Result<Self, String> {
        Self::from_main_sub(((custom >> 16) & 0xff) as u8, ((custom >> 24) & 0xff) as u8)
    }

    /// Decodes MAV_CMD_DO_SET_MODE's (base mode, main mode, sub-mode) as PX4's commander does.
    /// With MAV_MODE_FLAG_CUSTOM_MODE_ENABLED in the base mode: the PX4 custom mode, where AUTO
    /// without a sub-mode means MISSION. Without it, the base mode's flags: AUTO_ENABLED means
    /// MISSION (what MAVProxy's numeric `mode 4` and scripts sending MAV_MODE_AUTO_ARMED ask
    /// for), MANUAL_INPUT_ENABLED a stick mode: POSCTL with GUIDED_ENABLED, STABILIZED with
    /// STABILIZE_ENABLED, else MANUAL.
    pub fn from_px4_request(base_mode: u8, main: u8, sub: u8) -> Result<Self, String> {
        const CUSTOM_MODE_ENABLED: u8 = 1;
        const AUTO_ENABLED: u8 = 4;
        const GUIDED_ENABLED: u8 = 8;
        const STABILIZE_ENABLED: u8 = 16;
        const MANUAL_INPUT_ENABLED: u8 = 64;
        if base_mode & CUSTOM_MODE_ENABLED != 0 {
            if main == main_mode::AUTO && sub == 0 {
                return Ok(Self::Mission);
            }
            Self::from_main_sub(main, sub)
        } else if base_mode & AUTO_ENABLED != 0 {
            Ok(Self::Mission)
        } else if base_mode & MANUAL_INPUT_ENABLED != 0 {
            Ok(if base_mode & GUIDED_ENABLED != 0 {
                Self::Position
            } else if base_mode & STABILIZE_ENABLED != 0 {
                Self::Stabilized
            } else {
                Self::Manual
            })
        } else {
            Err(format!(
                "base mode {base_mode:#x} names no mode (no custom-mode, auto or manual-input flag)"
            ))
        }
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
        for m in [
            FlightMode::Position,
            FlightMode::Altitude,
            FlightMode::Stabilized,
            FlightMode::Manual,
            FlightMode::Acro,
        ] {
            assert!(m.on_sticks());
            assert_eq!(FlightMode::from_custom_mode(m.custom_mode()), Ok(m));
        }
        assert_eq!(FlightMode::Altitude.custom_mode(), 0x0002_0000);
        assert_eq!(FlightMode::Stabilized.custom_mode(), 0x0007_0000);
        assert!(FlightMode::from_main_sub(3, 7).is_err());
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
        assert_eq!(FlightMode::from_px4_request(1, 2, 0), Ok(Altitude));
        assert_eq!(FlightMode::from_px4_request(1, 7, 0), Ok(Stabilized));
        // Base-mode flags only: MAVProxy's `mode 4`, MAV_MODE_AUTO_ARMED (220), MAV_MODE_AUTO_DISARMED (92).
        for base in [4, 220, 92] {
            assert_eq!(FlightMode::from_px4_request(base, 0, 0), Ok(Mission));
        }
        // MAV_MODE_MANUAL_ARMED (192), MAV_MODE_STABILIZE_ARMED (208), MAV_MODE_GUIDED_ARMED
        // (216), as PX4's commander decodes them; and nothing at all.
        assert_eq!(FlightMode::from_px4_request(192, 0, 0), Ok(Manual));
        assert_eq!(FlightMode::from_px4_request(208, 0, 0), Ok(Stabilized));
        assert_eq!(FlightMode::from_px4_request(216, 0, 0), Ok(Position));
        assert!(FlightMode::from_px4_request(0, 4, 4).is_err());
    }
}
