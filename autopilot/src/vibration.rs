//! The accelerometer's vibration level and clipping (MAVLink's VIBRATION): per axis, a
//! low-passed sample-to-sample change of the acceleration (PX4's accelerometer vibration
//! metric, `0.99 m + 0.01 |a_k - a_(k-1)|`), in m/s^2, and the count of samples at or beyond
//! the sensor's range ([`CLIP_MPS2`], 16 g). A rigid frame in still air reads the sensor's
//! noise only (~0.05 m/s^2 on the stock vehicles); rotor imbalance, a stuck or garbage
//! accelerometer or a crash show as more. Pure: stepped with each IMU sample.

use nalgebra::Vector3;

/// The accelerometer's range: a sample this large is clipped (16 g, a common MEMS range).
pub const CLIP_MPS2: f64 = 16.0 * link::GRAVITY_MPS2;

#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct VibrationMeter {
    /// The previous sample.
    pub last: Option<Vector3<f64>>,
    /// The metric per axis (FRD), m/s^2.
    pub level_mps2: Vector3<f64>,
    /// Samples clipped per axis.
    pub clipped: [u32; 3],
}

impl VibrationMeter {
    pub fn step(&mut self, accel_frd_mps2: &Vector3<f64>) {
        if !accel_frd_mps2.iter().all(|a| a.is_finite()) {
            return;
        }
        if let Some(last) = self.last {
            let d = (accel_frd_mps2 - last).abs();
            self.level_mps2 = self.level_mps2 * 0.99 + d * 0.01;
        }
        self.last = Some(*accel_frd_mps2);
        for (i, a) in accel_frd_mps2.iter().enumerate() {
            if a.abs() >= CLIP_MPS2 {
                self.clipped[i] = self.clipped[i].saturating_add(1);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn steady_reads_nothing_shaking_reads_its_size_and_clipping_is_counted() {
        let mut v = VibrationMeter::default();
        for _ in 0..1000 {
            v.step(&Vector3::new(0.0, 0.0, -9.81));
        }
        assert_eq!(v.level_mps2, Vector3::zeros());
        // +-1 m/s^2 on x every other sample: a change of 2 each time.
        for k in 0..2000 {
            let s = if k % 2 == 0 { 1.0 } else { -1.0 };
            v.step(&Vector3::new(s, 0.0, -9.81));
        }
        assert!((v.level_mps2.x - 2.0).abs() < 0.01, "{}", v.level_mps2);
        assert_eq!((v.level_mps2.y, v.level_mps2.z), (0.0, 0.0));
        v.step(&Vector3::new(0.0, 0.0, -200.0));
        v.step(&Vector3::new(f64::NAN, 0.0, 0.0));
        assert_eq!(v.clipped, [0, 0, 1]);
    }
}
