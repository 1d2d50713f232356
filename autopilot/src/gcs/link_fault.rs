//! The ground-station links' own failure (PX4's FAILURE_UNIT_SYSTEM_MAVLINK_SIGNAL), which the
//! autopilot makes rather than the simulator: `mavlink-off` silences every ground-station link
//! both ways, `mavlink-intermittent` loses [`LinkFault::P`] of the datagrams each way, and
//! `mavlink-ok` ends either. From `autopilot --fault KIND@T` (T in simulated seconds) or a
//! ground station's MAV_CMD_INJECT_FAILURE (SYS_FAILURE_EN): a station that turns the links
//! off cannot turn them on again, since nothing it sends is heard.
//!
//! An injected loss happens in the simulation, so it is counted in simulated time: while the
//! links are off, the link-loss failsafe (COM_DL_LOSS_T) sees the longer of the wall-clock
//! silence and the simulated time since the links went off. A real ground station that goes
//! quiet is counted in wall-clock time as before (at `--speed max` its 1 Hz HEARTBEAT is many
//! simulated seconds apart).

use link::failure::{Failure, FailureType, FailureUnit};
use link::loss::RandomLoss;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LinkState {
    Ok,
    Off,
    Intermittent,
}

pub struct LinkFault {
    /// `--fault` times (simulated s) and what each makes, in time order.
    schedule: Vec<(f64, LinkState)>,
    state: LinkState,
    /// When the links went off, simulated s.
    off_since_s: Option<f64>,
    /// The intermittent state's losses.
    loss: RandomLoss,
    /// Datagrams the fault kept from the ground stations and from the vehicle.
    pub lost_in: u64,
    pub lost_out: u64,
}

impl std::fmt::Debug for LinkFault {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LinkFault")
            .field("state", &self.state)
            .field("off_since_s", &self.off_since_s)
            .finish_non_exhaustive()
    }
}

impl LinkFault {
    /// What an intermittent link loses, each way.
    pub const P: f64 = 0.25;

    /// `faults`: the autopilot's `--fault`s (only the ground-station links' are taken).
    pub fn new(faults: &[(Failure, f64)], seed: u64) -> Self {
        let mut schedule: Vec<(f64, LinkState)> = faults
            .iter()
            .filter_map(|(f, t)| Some((*t, state_of(*f)?)))
            .collect();
        schedule.sort_by(|a, b| a.0.total_cmp(&b.0));
        Self {
            schedule,
            state: LinkState::Ok,
            off_since_s: None,
            loss: RandomLoss::new(seed ^ 0x004d_4156_4c49_4e4b, Self::P),
            lost_in: 0,
            lost_out: 0,
        }
    }

    pub fn state(&self) -> LinkState {
        self.state
    }

    /// Applies the scheduled faults due at `now_s`; returns the states entered, in order.
    pub fn step(&mut self, now_s: f64) -> Vec<LinkState> {
        let mut entered = Vec::new();
        while self
            .schedule
            .first()
            .is_some_and(|(t, _)| *t <= now_s + 1e-9)
        {
            let (_, s) = self.schedule.remove(0);
            self.set(s, now_s);
            entered.push(s);
        }
        entered
    }

    /// Puts the links in state `s` at `now_s` (a failure injected at run time).
    pub fn set(&mut self, s: LinkState, now_s: f64) {
        match s {
            LinkState::Off => {
                self.off_since_s.get_or_insert(now_s);
            }
            _ => self.off_since_s = None,
        }
        self.state = s;
    }

    /// Whether a datagram from a ground station is heard.
    pub fn pass_in(&mut self) -> bool {
        let pass = self.pass();
        self.lost_in += u64::from(!pass);
        pass
    }

    /// Whether a datagram to a ground station goes out.
    pub fn pass_out(&mut self) -> bool {
        let pass = self.pass();
        self.lost_out += u64::from(!pass);
        pass
    }

    fn pass(&mut self) -> bool {
        match self.state {
            LinkState::Ok => true,
            LinkState::Off => false,
            LinkState::Intermittent => !self.loss.lose(),
        }
    }

    /// The link-loss failsafe's silence: `wall_s` (since a ground station was last heard,
    /// wall clock; `None`: never heard) or, while the links are off, the simulated time since
    /// they went off when that is longer.
    pub fn silence_s(&self, wall_s: Option<f64>, now_s: f64) -> Option<f64> {
        let wall = wall_s?;
        Some(match self.off_since_s {
            Some(t0) => wall.max(now_s - t0),
            None => wall,
        })
    }
}

/// The link state a failure puts the ground-station links in (None: not theirs).
pub fn state_of(f: Failure) -> Option<LinkState> {
    (f.unit == FailureUnit::Mavlink).then_some(match f.kind {
        FailureType::Off => LinkState::Off,
        FailureType::Intermittent => LinkState::Intermittent,
        _ => LinkState::Ok,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fault(s: &str) -> (Failure, f64) {
        Failure::parse_timed(s).unwrap()
    }

    #[test]
    fn the_schedule_turns_the_links_off_and_on_in_simulated_time() {
        let mut l = LinkFault::new(
            &[
                fault("mavlink-ok@30"),
                fault("mavlink-off@20"),
                fault("gps-off@5"),
            ],
            1,
        );
        assert!(l.step(19.9).is_empty());
        assert!(l.pass_in() && l.pass_out());
        assert_eq!(l.step(20.0), vec![LinkState::Off]);
        assert!(!l.pass_in() && !l.pass_out());
        assert_eq!((l.lost_in, l.lost_out), (1, 1));
        // Heard 0.5 s of wall time ago (before the fault); 6 simulated s since it.
        assert_eq!(l.silence_s(Some(0.5), 26.0), Some(6.0));
        assert_eq!(l.silence_s(None, 26.0), None, "never heard: never lost");
        assert_eq!(l.step(30.0), vec![LinkState::Ok]);
        assert!(l.pass_in());
        assert_eq!(l.silence_s(Some(0.5), 31.0), Some(0.5));
    }

    #[test]
    fn an_intermittent_link_loses_about_a_quarter_each_way() {
        let mut l = LinkFault::new(&[fault("mavlink-intermittent@0")], 7);
        l.step(0.0);
        let passed = (0..10_000).filter(|_| l.pass_out()).count();
        assert!((7_200..7_800).contains(&passed), "{passed}");
        assert_eq!(
            l.silence_s(Some(0.2), 100.0),
            Some(0.2),
            "not off: wall time"
        );
    }
}
