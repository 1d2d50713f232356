//! Seeded datagram loss for the link faults (`simlink-intermittent` in the simulator,
//! `mavlink-intermittent` in the autopilot): each datagram is lost with probability `p`,
//! drawn from a stream of its own (the flight's noise and gusts are not drawn from), and the
//! losses are counted.

use crate::rng::SplitMix64;

#[derive(Clone)]
pub struct RandomLoss {
    rng: SplitMix64,
    p: f64,
    /// Datagrams lost so far.
    pub lost: u64,
}

impl std::fmt::Debug for RandomLoss {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RandomLoss")
            .field("p", &self.p)
            .field("lost", &self.lost)
            .finish_non_exhaustive()
    }
}

impl RandomLoss {
    pub fn new(seed: u64, p: f64) -> Self {
        Self {
            rng: SplitMix64::new(seed),
            p,
            lost: 0,
        }
    }

    /// Whether the next datagram is lost (counted when it is).
    pub fn lose(&mut self) -> bool {
        let lost = self.rng.uniform_open() < self.p;
        self.lost += u64::from(lost);
        lost
    }
}
