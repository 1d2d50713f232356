//! Fault injection: `KIND@T` with T in seconds of simulated time, KIND a
//! [`link::failure::Failure`] name (`gps-off`, `mag-stuck`, `motor2-off`, ...; the table of what
//! each does is in [`link::failure`], the sensor side in [`crate::sensors::SensorFaults`]).
//!
//! At run time the autopilot forwards a ground station's MAV_CMD_INJECT_FAILURE over the
//! simulator link; [`from_inject_failure`] reads it.

use link::failure::Failure;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Fault {
    pub kind: Failure,
    pub at_s: f64,
}

impl Fault {
    pub fn parse(s: &str) -> Result<Self, String> {
        let (kind, at_s) = Failure::parse_timed(s)?;
        if kind.maker() != link::failure::Maker::Simulator {
            return Err(format!(
                "{kind} is made by the autopilot (its ground-station links): give it to the \
                 autopilot's --fault, or to sitl's, which passes each fault to its maker"
            ));
        }
        Ok(Self { kind, at_s })
    }
}

/// The failure a MAV_CMD_INJECT_FAILURE (FAILURE_UNIT, FAILURE_TYPE, instance) asks for, when
/// the simulator makes it (the autopilot forwards only those).
pub fn from_inject_failure(unit: u16, kind: u8, instance: u8) -> Option<Failure> {
    Failure::from_mavlink(unit, kind, instance)
        .ok()
        .filter(|f| f.maker() == link::failure::Maker::Simulator)
}

#[cfg(test)]
mod tests {
    use super::*;
    use link::failure::{FailureType, FailureUnit};

    #[test]
    fn parses_and_rejects() {
        assert_eq!(
            Fault::parse("motor2-off@3.5").unwrap(),
            Fault {
                kind: Failure {
                    unit: FailureUnit::Motor(2),
                    kind: FailureType::Off
                },
                at_s: 3.5
            }
        );
        assert_eq!(
            Fault::parse("mag-stuck@10").unwrap().kind.to_string(),
            "mag-stuck"
        );
        assert!(Fault::parse("motor5-off@1").is_err());
        assert!(Fault::parse("gps-off")
            .unwrap_err()
            .contains("KIND@SECONDS"));
        assert!(Fault::parse("gps-off@-1").is_err());
        assert!(Fault::parse("mavlink-off@1")
            .unwrap_err()
            .contains("autopilot's --fault"));
        assert!(Fault::parse("simlink-intermittent@1").is_ok());
        assert!(Fault::parse("gyro-off@1")
            .unwrap_err()
            .contains("gyro cannot fail off"));
    }

    #[test]
    fn inject_failure_reads_what_the_simulator_makes() {
        assert_eq!(
            from_inject_failure(4, 1, 0).map(|f| f.to_string()),
            Some("gps-off".into())
        );
        assert_eq!(
            from_inject_failure(101, 1, 2).map(|f| f.to_string()),
            Some("motor2-off".into())
        );
        assert_eq!(
            from_inject_failure(2, 2, 0).map(|f| f.to_string()),
            Some("mag-stuck".into())
        );
        assert!(from_inject_failure(101, 1, 9).is_none());
        assert!(from_inject_failure(7, 1, 0).is_none(), "distance sensor");
    }
}
