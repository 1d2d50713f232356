//! Fault injection: `KIND@T` with T in seconds of simulated time.
//!
//! | kind | effect |
//! |---|---|
//! | `motorN-off` (N = 1..4, wire order) | that motor stops producing thrust |
//! | `gps-off` | no more GPS fixes |
//! | `gps-on` | GPS fixes resume |
//!
//! At run time the autopilot forwards a ground station's MAV_CMD_INJECT_FAILURE (GPS off/ok,
//! motor N off/ok, N = 0 for all) over the simulator link; [`from_inject_failure`] reads it.

use link::airframe::MOTOR_COUNT;

#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FaultKind {
    MotorOff(usize),
    /// A stopped motor runs again.
    MotorOn(usize),
    GpsOff,
    GpsOn,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Fault {
    pub kind: FaultKind,
    pub at_s: f64,
}

impl Fault {
    pub fn parse(s: &str) -> Result<Self, String> {
        let usage = || {
            format!("expected KIND@SECONDS with KIND one of motor1-off..motor4-off, gps-off, gps-on; got {s:?}")
        };
        let (kind, at) = s.split_once('@').ok_or_else(usage)?;
        let at_s: f64 = at
            .trim()
            .parse()
            .ok()
            .filter(|t: &f64| t.is_finite() && *t >= 0.0)
            .ok_or_else(usage)?;
        let kind = match kind.trim() {
            "gps-off" => FaultKind::GpsOff,
            "gps-on" => FaultKind::GpsOn,
            k => {
                let n: usize = k
                    .strip_prefix("motor")
                    .and_then(|r| r.strip_suffix("-off"))
                    .and_then(|n| n.parse().ok())
                    .filter(|n| (1..=MOTOR_COUNT).contains(n))
                    .ok_or_else(usage)?;
                FaultKind::MotorOff(n - 1)
            }
        };
        Ok(Self { kind, at_s })
    }
}

/// The faults a MAV_CMD_INJECT_FAILURE (FAILURE_UNIT, FAILURE_TYPE, instance) asks for; empty
/// when it is not one the simulator makes.
pub fn from_inject_failure(unit: u16, kind: u8, instance: u8) -> Vec<FaultKind> {
    let motors = |on: bool| -> Vec<FaultKind> {
        let pick = |i| {
            if on {
                FaultKind::MotorOn(i)
            } else {
                FaultKind::MotorOff(i)
            }
        };
        match usize::from(instance) {
            0 => (0..MOTOR_COUNT).map(pick).collect(),
            n if n <= MOTOR_COUNT => vec![pick(n - 1)],
            _ => Vec::new(),
        }
    };
    match (unit, kind) {
        (4, 1) => vec![FaultKind::GpsOff],
        (4, 0) => vec![FaultKind::GpsOn],
        (101, 1) => motors(false),
        (101, 0) => motors(true),
        _ => Vec::new(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_and_rejects() {
        assert_eq!(
            Fault::parse("motor2-off@3.5").unwrap(),
            Fault {
                kind: FaultKind::MotorOff(1),
                at_s: 3.5
            }
        );
        assert_eq!(Fault::parse("gps-off@10").unwrap().kind, FaultKind::GpsOff);
        assert!(Fault::parse("motor5-off@1").is_err());
        assert!(Fault::parse("gps-off")
            .unwrap_err()
            .contains("KIND@SECONDS"));
        assert!(Fault::parse("gps-off@-1").is_err());
    }

    #[test]
    fn inject_failure_reads_gps_and_motors_and_nothing_else() {
        assert_eq!(from_inject_failure(4, 1, 0), [FaultKind::GpsOff]);
        assert_eq!(from_inject_failure(4, 0, 0), [FaultKind::GpsOn]);
        assert_eq!(from_inject_failure(101, 1, 2), [FaultKind::MotorOff(1)]);
        assert_eq!(from_inject_failure(101, 0, 0).len(), MOTOR_COUNT);
        assert!(from_inject_failure(101, 1, 9).is_empty());
        assert!(
            from_inject_failure(2, 1, 0).is_empty(),
            "mag: not simulated"
        );
    }
}
