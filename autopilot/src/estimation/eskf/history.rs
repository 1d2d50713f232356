//! A fixed ring of past nominal states for delayed measurements (no heap): position, velocity
//! and the attitude's gyro-only part.
//!
//! Each snapshot also holds the correction sums at its time, so a lookup can add every
//! correction injected since (see the delay section of the module docs of [`super`]). The
//! attitude is kept as the running product of the gyro increments (`gyro_rotation`): the
//! attitude at a past time is the current one turned back by the gyro rotation since, which
//! carries every attitude correction injected since as the position sums do.

use nalgebra::{UnitQuaternion, Vector3};

/// Snapshots kept: at 250 Hz, 0.256 s of history (the simulator's GPS latency is 0.05 s).
pub const HISTORY_LEN: usize = 64;

#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Snapshot {
    /// Filter time, s.
    pub t_s: f64,
    pub pos_ned_m: Vector3<f64>,
    pub vel_ned_mps: Vector3<f64>,
    pub corr_pos_m: Vector3<f64>,
    pub corr_vel_mps: Vector3<f64>,
    /// Product of every integrated gyro increment up to this time (body frame).
    pub gyro_rotation: UnitQuaternion<f64>,
}

impl Snapshot {
    const ZERO: Self = Self {
        t_s: 0.0,
        pos_ned_m: Vector3::new(0.0, 0.0, 0.0),
        vel_ned_mps: Vector3::new(0.0, 0.0, 0.0),
        corr_pos_m: Vector3::new(0.0, 0.0, 0.0),
        corr_vel_mps: Vector3::new(0.0, 0.0, 0.0),
        gyro_rotation: UnitQuaternion::new_unchecked(nalgebra::Quaternion::new(1.0, 0.0, 0.0, 0.0)),
    };

    fn lerp(&self, other: &Self, w: f64) -> Self {
        Self {
            t_s: self.t_s + (other.t_s - self.t_s) * w,
            pos_ned_m: self.pos_ned_m.lerp(&other.pos_ned_m, w),
            vel_ned_mps: self.vel_ned_mps.lerp(&other.vel_ned_mps, w),
            corr_pos_m: self.corr_pos_m.lerp(&other.corr_pos_m, w),
            corr_vel_mps: self.corr_vel_mps.lerp(&other.corr_vel_mps, w),
            gyro_rotation: self.gyro_rotation.nlerp(&other.gyro_rotation, w),
        }
    }
}

#[derive(Debug, Clone)]
pub(crate) struct History {
    ring: [Snapshot; HISTORY_LEN],
    /// Index of the newest snapshot.
    head: usize,
    len: usize,
}

impl Default for History {
    fn default() -> Self {
        Self {
            ring: [Snapshot::ZERO; HISTORY_LEN],
            head: 0,
            len: 0,
        }
    }
}

impl History {
    pub fn clear(&mut self) {
        self.len = 0;
    }

    pub fn push(&mut self, s: Snapshot) {
        self.head = (self.head + 1) % HISTORY_LEN;
        self.ring[self.head] = s;
        self.len = (self.len + 1).min(HISTORY_LEN);
    }

    /// `k`-th newest snapshot (0 = newest).
    fn back(&self, k: usize) -> &Snapshot {
        &self.ring[(self.head + HISTORY_LEN - k) % HISTORY_LEN]
    }

    /// Time covered, s.
    pub fn span_s(&self) -> f64 {
        if self.len == 0 {
            return 0.0;
        }
        self.back(0).t_s - self.back(self.len - 1).t_s
    }

    /// The state at filter time `t_s`, linearly interpolated; the newest snapshot for a time at
    /// or after it; `None` before the oldest (beyond a microsecond of rounding).
    pub fn at(&self, t_s: f64) -> Option<Snapshot> {
        if self.len == 0 {
            return None;
        }
        let newest = self.back(0);
        if t_s >= newest.t_s {
            return Some(*newest);
        }
        for k in 1..self.len {
            let older = self.back(k);
            if older.t_s <= t_s {
                let newer = self.back(k - 1);
                let span = newer.t_s - older.t_s;
                let w = if span > 0.0 {
                    (t_s - older.t_s) / span
                } else {
                    1.0
                };
                return Some(older.lerp(newer, w));
            }
        }
        let oldest = self.back(self.len - 1);
        (oldest.t_s - t_s < 1e-6).then_some(*oldest)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn snap(t: f64) -> Snapshot {
        Snapshot {
            t_s: t,
            pos_ned_m: Vector3::new(t, 0.0, 0.0),
            ..Snapshot::ZERO
        }
    }

    #[test]
    fn lookups_interpolate_and_refuse_times_before_the_oldest() {
        let mut h = History::default();
        assert!(h.at(0.0).is_none());
        for k in 0..100 {
            h.push(snap(k as f64 * 0.004));
        }
        let newest = 99.0 * 0.004;
        assert!((h.span_s() - 63.0 * 0.004).abs() < 1e-12);
        let s = h.at(newest - 0.05).unwrap();
        assert!((s.pos_ned_m.x - (newest - 0.05)).abs() < 1e-12);
        assert_eq!(h.at(newest + 1.0).unwrap().t_s, newest);
        assert!(h.at(newest - 0.3).is_none());
        h.clear();
        h.push(snap(5.0));
        assert_eq!(h.at(4.0), None);
        assert_eq!(h.at(5.0).unwrap().t_s, 5.0);
    }
}
