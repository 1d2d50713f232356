//! Sensor checks ahead of the fusions, after PX4's `DataValidator` (sensors module): a sensor
//! whose output stops changing is **stuck** (PX4's STALE: no real sensor repeats its reading to
//! the last bit, because its noise alone moves it), and an inertial sensor whose output jumps
//! further between two samples than a rigid airframe can is **implausible** (PX4 counts such
//! errors into an error density). The innovation-based checks (a barometer or GPS that
//! disagrees with the rest, a magnetometer gated out for long) live with their fusions in
//! [`super::frontend`].
//!
//! A check only arms once its sensor has been seen to change, so a simulator without noise
//! that rests perfectly still is not called stuck.

use serde::Serialize;

/// Why a sensor is not used.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum SensorFault {
    /// The same reading, to the last bit, this many times in a row.
    Stuck,
    /// Jumps between samples no airframe makes (the IMU), or fixes whose positions do not
    /// follow their own velocities (the GPS).
    Implausible,
    /// Gated out against the estimate for long while the other aids agree with it.
    Inconsistent,
    /// Samples came and have stopped for [`MISSING_S`] (the magnetometer, the barometer; a
    /// GPS that stops is the estimator's GPS loss).
    Missing,
}

/// A magnetometer or barometer that has sent samples and then none for this long is missing, s.
pub const MISSING_S: f64 = 1.0;

impl SensorFault {
    /// In words, for `sensor` ("gyro", "accel", "mag", "baro", "gps").
    pub fn describe(self, sensor: &str) -> &'static str {
        match self {
            Self::Stuck => "stuck (the same reading over and over)",
            Self::Implausible if sensor == "gps" => {
                "implausible (positions that do not follow its own velocities)"
            }
            Self::Implausible => "implausible (jumps no airframe makes)",
            Self::Inconsistent => "inconsistent with the other sensors",
            Self::Missing => "no data (none for 1 s)",
        }
    }
}

/// The sensors' faults (None: in use).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct SensorFaults {
    pub gyro: Option<SensorFault>,
    pub accel: Option<SensorFault>,
    pub mag: Option<SensorFault>,
    pub baro: Option<SensorFault>,
    pub gps: Option<SensorFault>,
}

impl SensorFaults {
    pub fn any(&self) -> bool {
        self.iter().any(|(_, f)| f.is_some())
    }

    /// (name, fault) of each sensor, in a fixed order.
    pub fn iter(&self) -> impl Iterator<Item = (&'static str, Option<SensorFault>)> {
        [
            ("gyro", self.gyro),
            ("accel", self.accel),
            ("mag", self.mag),
            ("baro", self.baro),
            ("gps", self.gps),
        ]
        .into_iter()
    }
}

/// Identical readings in a row before a sensor is stuck: the IMU at 250 Hz (0.2 s), the
/// magnetometer and barometer (0.2-0.4 s at their rates), the GPS (1 s at 5 Hz).
pub const STUCK_IMU_SAMPLES: u32 = 50;
pub const STUCK_MAG_SAMPLES: u32 = 20;
pub const STUCK_BARO_SAMPLES: u32 = 20;
pub const STUCK_GPS_FIXES: u32 = 5;

/// Repeated-reading detector over N values.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StuckCheck<const N: usize> {
    last: Option<[f64; N]>,
    equal: u32,
    varied: bool,
    limit: u32,
}

impl<const N: usize> StuckCheck<N> {
    pub fn new(limit: u32) -> Self {
        Self {
            last: None,
            equal: 0,
            varied: false,
            limit,
        }
    }

    /// Takes a reading; true while the sensor is stuck.
    pub fn update(&mut self, v: [f64; N]) -> bool {
        match self.last {
            Some(l) if l == v => self.equal = self.equal.saturating_add(1),
            Some(_) => {
                self.equal = 0;
                self.varied = true;
            }
            None => {}
        }
        self.last = Some(v);
        self.stuck()
    }

    pub fn stuck(&self) -> bool {
        self.varied && self.equal >= self.limit
    }
}

/// Sample-to-sample jumps beyond these are implausible: gyro rad/s (1250 rad/s^2 at 250 Hz,
/// ten times a racing quad's), accelerometer m/s^2 (a touchdown's impulse is one or two such
/// samples, not a run).
pub const GYRO_JUMP_RADPS: f64 = 5.0;
pub const ACCEL_JUMP_MPS2: f64 = 40.0;
/// This many implausible jumps within [`JUMP_WINDOW`] samples is a fault; it clears after a
/// whole window without one.
pub const JUMP_FAULT_COUNT: u32 = 5;
pub const JUMP_WINDOW: u32 = 50;

/// Error density of implausible jumps (PX4's DataValidator error density, by sample count).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JumpCheck {
    last: Option<[f64; 3]>,
    limit: f64,
    /// Jumps in the current window, and samples into it.
    jumps: u32,
    samples: u32,
    faulty: bool,
}

impl JumpCheck {
    pub fn new(limit: f64) -> Self {
        Self {
            last: None,
            limit,
            jumps: 0,
            samples: 0,
            faulty: false,
        }
    }

    /// Takes a reading; true while the sensor is implausible.
    pub fn update(&mut self, v: [f64; 3]) -> bool {
        self.update_counting(v, true)
    }

    /// [`Self::update`], with the jumps counted only if `count` (a reading whose jumps are
    /// expected, an armed vehicle's on the ground, still ends the quiet window that clears a
    /// fault).
    pub fn update_counting(&mut self, v: [f64; 3], count: bool) -> bool {
        if let (Some(l), true) = (self.last, count) {
            let d2: f64 = (0..3).map(|i| (v[i] - l[i]).powi(2)).sum();
            if d2 > self.limit * self.limit {
                self.jumps += 1;
            }
        }
        self.last = Some(v);
        self.samples += 1;
        if self.jumps >= JUMP_FAULT_COUNT {
            self.faulty = true;
        }
        if self.samples >= JUMP_WINDOW {
            if self.jumps == 0 {
                self.faulty = false;
            }
            self.jumps = 0;
            self.samples = 0;
        }
        self.faulty
    }

    pub fn faulty(&self) -> bool {
        self.faulty
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_repeated_reading_is_stuck_only_after_the_sensor_has_moved() {
        let mut c = StuckCheck::<1>::new(3);
        for _ in 0..10 {
            assert!(!c.update([1.0]), "never varied: a still, noiseless sensor");
        }
        c.update([2.0]);
        assert!(!c.update([2.0]) && !c.update([2.0]));
        assert!(c.update([2.0]), "three repeats");
        assert!(!c.update([2.0 + 1e-12]), "any change clears it");
    }

    #[test]
    fn a_run_of_jumps_is_implausible_and_a_quiet_window_clears_it() {
        let mut c = JumpCheck::new(5.0);
        // A touchdown: one big jump and back.
        c.update([0.0; 3]);
        c.update([0.0, 0.0, 9.0]);
        for _ in 0..60 {
            assert!(!c.update([0.0; 3]));
        }
        // Garbage: every sample jumps.
        let mut faulty = false;
        for i in 0..10 {
            faulty = c.update([if i % 2 == 0 { 8.0 } else { -8.0 }, 0.0, 0.0]);
        }
        assert!(faulty);
        for _ in 0..(2 * JUMP_WINDOW) {
            c.update([0.1, 0.0, 0.0]);
        }
        assert!(!c.update([0.1, 0.0, 0.0]), "cleared after a quiet window");
    }
}
