//! Fault injection: `KIND@T` with T in seconds of simulated time.
//!
//! | kind | effect |
//! |---|---|
//! | `motorN-off` (N = 1..4, wire order) | that motor stops producing thrust |
//! | `gps-off` | no more GPS fixes |
//! | `gps-on` | GPS fixes resume |

use link::airframe::MOTOR_COUNT;

#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FaultKind {
    MotorOff(usize),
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
}
