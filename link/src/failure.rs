//! Failures the simulator makes (and the autopilot, of its ground-station links): the vocabulary of `--fault KIND@T` and of MAV_CMD_INJECT_FAILURE
//! (PX4's FAILURE_UNIT, FAILURE_TYPE, instance), shared by both processes so that a name, a
//! command and what the simulator does are one table.
//!
//! | unit (FAILURE_UNIT) | types | what the simulator does |
//! |---|---|---|
//! | `gyro` (0), `accel` (1) | stuck, garbage, wrong | stuck: the last sample repeats; garbage: uniform noise over the sensor's range; wrong: a bias step (gyro 0.1 rad/s on each axis, accel 1 m/s^2 on each axis) |
//! | `mag` (2) | off, stuck, garbage, wrong | off: no samples; wrong: the field turned 90 deg about down (a magnet beside the compass) |
//! | `baro` (3) | off, stuck, garbage, wrong | wrong: the pressure altitude 20 m high (a pressure step) |
//! | `gps` (4) | off, stuck, garbage, wrong | stuck: the last fix repeats with a new time; garbage: positions within ~1 km, random velocities; wrong: every position 30 m north |
//! | `battery` (100) | off | no more battery readings |
//! | `motorN` (101, instance N; 0: all) | off | the motor stops producing thrust |
//! | `mavlink` (105) | off, intermittent | **made by the autopilot**: its ground-station links go silent both ways (off), or lose a quarter of their datagrams each way (intermittent) |
//! | `simlink` (200: ours, not in MAVLink's FAILURE_UNIT) | intermittent | the simulator loses a twentieth of the lockstep datagrams each way (its resend recovers them: the flight is the same, only slower) |
//!
//! `ok` (FAILURE_TYPE_OK) ends any of them; `gps-on` is kept as the older name of `gps-ok`.
//! The IMU cannot be switched off: every simulator frame carries it.

use std::fmt;

/// PX4's FAILURE_UNIT, as far as the simulator makes it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum FailureUnit {
    Gyro,
    Accel,
    Mag,
    Baro,
    Gps,
    Battery,
    /// A motor, 1-based in wire order (0: every motor).
    Motor(u8),
    /// The ground-station links (FAILURE_UNIT_SYSTEM_MAVLINK_SIGNAL): the autopilot's.
    Mavlink,
    /// The lockstep link between the simulator and the autopilot.
    SimLink,
}

/// Which process makes a failure.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Maker {
    Simulator,
    Autopilot,
}

/// PX4's FAILURE_TYPE, as far as the simulator makes it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum FailureType {
    Ok,
    Off,
    Stuck,
    Garbage,
    Wrong,
    /// Some of the datagrams lost (FAILURE_TYPE_INTERMITTENT).
    Intermittent,
}

/// One failure (or its end, [`FailureType::Ok`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Failure {
    pub unit: FailureUnit,
    pub kind: FailureType,
}

/// The names `--fault` takes, for usage lines.
pub const NAMES: &str = "motor1-off..motor4-off, motorN-on, gps-off|stuck|garbage|wrong|ok \
     (gps-on), mag-off|stuck|garbage|wrong|ok, baro-off|stuck|garbage|wrong|ok, \
     gyro-stuck|garbage|wrong|ok, accel-stuck|garbage|wrong|ok, battery-off|ok, \
     mavlink-off|intermittent|ok, simlink-intermittent|ok";

/// The simulator link's FAILURE_UNIT: ours (MAVLink's stops at 105, the MAVLink signal).
pub const SIMLINK_UNIT: u16 = 200;

/// The most motors a failure can name.
const MAX_MOTORS: u8 = 4;

impl FailureUnit {
    fn code(self) -> (u16, u8) {
        match self {
            Self::Gyro => (0, 0),
            Self::Accel => (1, 0),
            Self::Mag => (2, 0),
            Self::Baro => (3, 0),
            Self::Gps => (4, 0),
            Self::Battery => (100, 0),
            Self::Motor(i) => (101, i),
            Self::Mavlink => (105, 0),
            Self::SimLink => (SIMLINK_UNIT, 0),
        }
    }

    /// The process that makes this unit's failures.
    pub fn maker(self) -> Maker {
        match self {
            Self::Mavlink => Maker::Autopilot,
            _ => Maker::Simulator,
        }
    }

    fn name(self) -> String {
        match self {
            Self::Gyro => "gyro".into(),
            Self::Accel => "accel".into(),
            Self::Mag => "mag".into(),
            Self::Baro => "baro".into(),
            Self::Gps => "gps".into(),
            Self::Battery => "battery".into(),
            Self::Motor(0) => "motors".into(),
            Self::Motor(i) => format!("motor{i}"),
            Self::Mavlink => "mavlink".into(),
            Self::SimLink => "simlink".into(),
        }
    }

    /// The types the simulator makes for this unit.
    fn makes(self, kind: FailureType) -> bool {
        use FailureType::*;
        match self {
            Self::Gyro | Self::Accel => matches!(kind, Ok | Stuck | Garbage | Wrong),
            Self::Mag | Self::Baro | Self::Gps => {
                matches!(kind, Ok | Off | Stuck | Garbage | Wrong)
            }
            Self::Battery | Self::Motor(_) => matches!(kind, Ok | Off),
            Self::Mavlink => matches!(kind, Ok | Off | Intermittent),
            Self::SimLink => matches!(kind, Ok | Intermittent),
        }
    }
}

impl FailureType {
    fn code(self) -> u8 {
        match self {
            Self::Ok => 0,
            Self::Off => 1,
            Self::Stuck => 2,
            Self::Garbage => 3,
            Self::Wrong => 4,
            Self::Intermittent => 7,
        }
    }

    fn from_code(c: u8) -> Option<Self> {
        Some(match c {
            0 => Self::Ok,
            1 => Self::Off,
            2 => Self::Stuck,
            3 => Self::Garbage,
            4 => Self::Wrong,
            7 => Self::Intermittent,
            _ => return None,
        })
    }

    fn name(self) -> &'static str {
        match self {
            Self::Ok => "ok",
            Self::Off => "off",
            Self::Stuck => "stuck",
            Self::Garbage => "garbage",
            Self::Wrong => "wrong",
            Self::Intermittent => "intermittent",
        }
    }
}

impl Failure {
    /// `gps-off`, `mag-stuck`, `motor2-off`, ... (see the module table).
    pub fn parse(s: &str) -> Result<Self, String> {
        let bad = || format!("unknown failure {s:?}: expected one of {NAMES}");
        let s = s.trim();
        if s == "gps-on" {
            return Ok(Self {
                unit: FailureUnit::Gps,
                kind: FailureType::Ok,
            });
        }
        let (unit, kind) = s.rsplit_once('-').ok_or_else(bad)?;
        let kind = match kind {
            "on" | "ok" => FailureType::Ok,
            "off" => FailureType::Off,
            "stuck" => FailureType::Stuck,
            "garbage" => FailureType::Garbage,
            "wrong" => FailureType::Wrong,
            "intermittent" => FailureType::Intermittent,
            _ => return Err(bad()),
        };
        let unit = match unit {
            "gyro" => FailureUnit::Gyro,
            "accel" => FailureUnit::Accel,
            "mag" => FailureUnit::Mag,
            "baro" => FailureUnit::Baro,
            "gps" => FailureUnit::Gps,
            "battery" => FailureUnit::Battery,
            "mavlink" => FailureUnit::Mavlink,
            "simlink" => FailureUnit::SimLink,
            m => {
                let n: u8 = m
                    .strip_prefix("motor")
                    .and_then(|n| n.parse().ok())
                    .filter(|n| (1..=MAX_MOTORS).contains(n))
                    .ok_or_else(bad)?;
                FailureUnit::Motor(n)
            }
        };
        // "-on" is only the motors' and GPS's older spelling.
        if s.ends_with("-on") && !matches!(unit, FailureUnit::Motor(_)) {
            return Err(bad());
        }
        if !unit.makes(kind) {
            return Err(format!(
                "{s:?}: {} cannot fail {} here (the failures are {NAMES})",
                unit.name(),
                kind.name()
            ));
        }
        Ok(Self { unit, kind })
    }

    /// `KIND@SECONDS` (seconds of simulated time, >= 0), as `--fault` takes it.
    pub fn parse_timed(s: &str) -> Result<(Self, f64), String> {
        let usage = || format!("expected KIND@SECONDS with KIND one of {NAMES}; got {s:?}");
        let (kind, at) = s.split_once('@').ok_or_else(usage)?;
        let at_s: f64 = at
            .trim()
            .parse()
            .ok()
            .filter(|t: &f64| t.is_finite() && *t >= 0.0)
            .ok_or_else(usage)?;
        let kind = Self::parse(kind).map_err(|e| format!("{e} (in {s:?}, KIND@SECONDS)"))?;
        Ok((kind, at_s))
    }

    /// MAV_CMD_INJECT_FAILURE's param1..3 (FAILURE_UNIT, FAILURE_TYPE, instance), or why the
    /// simulator cannot make it.
    pub fn from_mavlink(unit: u16, kind: u8, instance: u8) -> Result<Self, String> {
        let t = FailureType::from_code(kind)
            .ok_or_else(|| format!("failure type {kind} is not simulated (0-4, 7)"))?;
        let u = match unit {
            0 => FailureUnit::Gyro,
            1 => FailureUnit::Accel,
            2 => FailureUnit::Mag,
            3 => FailureUnit::Baro,
            4 => FailureUnit::Gps,
            100 => FailureUnit::Battery,
            101 if instance <= MAX_MOTORS => FailureUnit::Motor(instance),
            101 => return Err(format!("motor {instance} does not exist (0-{MAX_MOTORS})")),
            105 => FailureUnit::Mavlink,
            SIMLINK_UNIT => FailureUnit::SimLink,
            _ => {
                return Err(format!(
                    "failure unit {unit} is not simulated (gyro 0, accel 1, mag 2, baro 3, \
                     gps 4, battery 100, motor 101, mavlink 105, simlink {SIMLINK_UNIT})"
                ))
            }
        };
        if !u.makes(t) {
            return Err(format!(
                "{} {} is not simulated (it makes {NAMES})",
                u.name(),
                t.name()
            ));
        }
        Ok(Self { unit: u, kind: t })
    }

    /// The process that makes it.
    pub fn maker(self) -> Maker {
        self.unit.maker()
    }

    pub fn to_mavlink(self) -> (u16, u8, u8) {
        let (u, i) = self.unit.code();
        (u, self.kind.code(), i)
    }
}

impl fmt::Display for Failure {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}-{}", self.unit.name(), self.kind.name())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_and_commands_are_one_table() {
        for name in [
            "gps-off",
            "gps-stuck",
            "gps-garbage",
            "gps-wrong",
            "gps-ok",
            "mag-off",
            "mag-wrong",
            "baro-stuck",
            "gyro-stuck",
            "accel-wrong",
            "battery-off",
            "motor3-off",
            "motor3-ok",
            "mavlink-off",
            "mavlink-intermittent",
            "mavlink-ok",
            "simlink-intermittent",
            "simlink-ok",
        ] {
            let f = Failure::parse(name).unwrap();
            assert_eq!(f.to_string(), name);
            let (u, k, i) = f.to_mavlink();
            assert_eq!(Failure::from_mavlink(u, k, i), Ok(f), "{name}");
        }
        assert_eq!(Failure::parse("gps-on").unwrap().to_string(), "gps-ok");
        assert_eq!(
            Failure::parse("motor2-on").unwrap().to_string(),
            "motor2-ok"
        );
        assert_eq!(
            Failure::parse("motor2-off").unwrap().to_mavlink(),
            (101, 1, 2)
        );
        assert_eq!(
            Failure::from_mavlink(101, 1, 0).unwrap().unit,
            FailureUnit::Motor(0)
        );
    }

    #[test]
    fn what_is_not_made_is_named() {
        for (name, says) in [
            ("gyro-off", "gyro cannot fail off"),
            ("battery-stuck", "battery cannot fail stuck"),
            ("motor5-off", "unknown failure"),
            ("mag-on", "unknown failure"),
            ("lidar-off", "unknown failure"),
            ("gps", "unknown failure"),
            ("simlink-off", "simlink cannot fail off"),
            ("gps-intermittent", "gps cannot fail intermittent"),
        ] {
            let e = Failure::parse(name).unwrap_err();
            assert!(e.contains(says), "{name}: {e}");
        }
        assert!(Failure::from_mavlink(5, 1, 0)
            .unwrap_err()
            .contains("unit 5"));
        assert!(Failure::from_mavlink(4, 6, 0)
            .unwrap_err()
            .contains("type 6"));
        assert_eq!(
            Failure::parse("mavlink-off").unwrap().maker(),
            Maker::Autopilot
        );
        assert_eq!(
            Failure::parse("simlink-intermittent").unwrap().maker(),
            Maker::Simulator
        );
        assert!(Failure::from_mavlink(101, 1, 9)
            .unwrap_err()
            .contains("motor 9"));
        assert!(Failure::from_mavlink(0, 1, 0)
            .unwrap_err()
            .contains("gyro off"));
    }
}
