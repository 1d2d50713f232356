//! Trajectory pieces.

use nalgebra::Vector3;

/// A rest-to-rest minimum-jerk (quintic) segment: `s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5`,
/// with zero velocity and acceleration at both ends. Peak speed is `1.875 d / T`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MinJerkSegment {
    pub from: Vector3<f64>,
    pub to: Vector3<f64>,
    pub duration_s: f64,
}

impl MinJerkSegment {
    /// The segment whose peak speed is `speed_mps`.
    pub fn with_peak_speed(from: Vector3<f64>, to: Vector3<f64>, speed_mps: f64) -> Self {
        let d = (to - from).norm();
        Self {
            from,
            to,
            duration_s: (1.875 * d / speed_mps).max(1e-3),
        }
    }

    /// Position, velocity and acceleration at `t` seconds after the start (clamped to the ends).
    pub fn sample(&self, t: f64) -> (Vector3<f64>, Vector3<f64>, Vector3<f64>) {
        let big_t = self.duration_s;
        let tau = (t / big_t).clamp(0.0, 1.0);
        let (t2, t3) = (tau * tau, tau * tau * tau);
        let s = 10.0 * t3 - 15.0 * t3 * tau + 6.0 * t3 * t2;
        let ds = (30.0 * t2 - 60.0 * t3 + 30.0 * t2 * t2) / big_t;
        let dds = (60.0 * tau - 180.0 * t2 + 120.0 * t3) / (big_t * big_t);
        let d = self.to - self.from;
        (self.from + d * s, d * ds, d * dds)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn boundary_conditions_and_peak_speed() {
        let seg =
            MinJerkSegment::with_peak_speed(Vector3::zeros(), Vector3::new(0.0, 0.0, -2.0), 1.0);
        let (p0, v0, a0) = seg.sample(0.0);
        let (p1, v1, a1) = seg.sample(seg.duration_s);
        assert_eq!(p0, Vector3::zeros());
        assert!((p1 - Vector3::new(0.0, 0.0, -2.0)).norm() < 1e-12);
        assert!(v0.norm() < 1e-12 && v1.norm() < 1e-12 && a0.norm() < 1e-12 && a1.norm() < 1e-9);
        let (_, vmid, amid) = seg.sample(seg.duration_s / 2.0);
        assert!((vmid.norm() - 1.0).abs() < 1e-12, "{}", vmid.norm());
        assert!(amid.norm() < 1e-9);
    }

    #[test]
    fn velocity_is_the_derivative_of_position() {
        let seg = MinJerkSegment::with_peak_speed(
            Vector3::new(1.0, 2.0, 3.0),
            Vector3::new(4.0, -2.0, 0.0),
            2.0,
        );
        let h = 1e-6;
        for k in 1..10 {
            let t = seg.duration_s * f64::from(k) / 10.0;
            let (pa, v, a) = seg.sample(t);
            let (pb, vb, _) = seg.sample(t + h);
            assert!(((pb - pa) / h - v).norm() < 1e-4);
            assert!(((vb - v) / h - a).norm() < 1e-3);
        }
    }
}
