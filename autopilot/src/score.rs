//! Scores a flight against ground truth: tracking error (true position vs the commanded
//! setpoint or trajectory) and step-response metrics (overshoot, settling time).
//! Fed with truth only; nothing here reaches the controllers.

use nalgebra::Vector3;
use serde::Serialize;

/// Half-width of the settling band, as a fraction of the step size.
const SETTLING_BAND: f64 = 0.05;

/// One step response.
#[derive(Debug, Clone, Serialize)]
pub struct StepMetrics {
    pub start_s: f64,
    pub size_m: f64,
    /// Unit direction of the step, NED.
    pub direction_ned: [f64; 3],
    /// Largest excursion beyond the target along the step, percent of the step.
    pub overshoot_pct: f64,
    /// Time from the step until the vehicle stays within 5% of the step of the target.
    pub settling_time_s: f64,
}

#[derive(Debug, Clone)]
struct StepTracker {
    from: Vector3<f64>,
    to: Vector3<f64>,
    start_s: f64,
    max_progress: f64,
    last_outside_s: f64,
}

/// Accumulates the tracking score of a flight.
#[derive(Debug, Clone, Default)]
pub struct TrackingScore {
    n: u64,
    sum_sq: f64,
    max_m: f64,
    steps: Vec<StepMetrics>,
    current: Option<StepTracker>,
}

/// The finished score.
#[derive(Debug, Clone, Serialize)]
pub struct ScoreSummary {
    pub samples: u64,
    pub max_tracking_error_m: f64,
    pub rms_tracking_error_m: f64,
    pub steps: Vec<StepMetrics>,
}

impl TrackingScore {
    /// Records one sample. `scored` false leaves it out of the error statistics (a step's
    /// transient); `new_step` starts a step-response measurement.
    pub fn record(
        &mut self,
        t_s: f64,
        true_pos_ned: &Vector3<f64>,
        setpoint_ned: &Vector3<f64>,
        scored: bool,
        new_step: Option<(Vector3<f64>, Vector3<f64>)>,
    ) {
        if let Some((from, to)) = new_step {
            self.finish_step();
            self.current = Some(StepTracker {
                from,
                to,
                start_s: t_s,
                max_progress: f64::NEG_INFINITY,
                last_outside_s: t_s,
            });
        }
        if let Some(st) = &mut self.current {
            let d = st.to - st.from;
            let size = d.norm();
            let progress = (true_pos_ned - st.from).dot(&d) / size;
            st.max_progress = st.max_progress.max(progress);
            if (true_pos_ned - st.to).norm() > SETTLING_BAND * size {
                st.last_outside_s = t_s;
            }
        }
        if scored {
            let e = (true_pos_ned - setpoint_ned).norm();
            self.n += 1;
            self.sum_sq += e * e;
            self.max_m = self.max_m.max(e);
        }
    }

    /// Ends the step being measured (the next step began, or the vehicle went to land).
    pub fn finish_step(&mut self) {
        if let Some(st) = self.current.take() {
            let size = (st.to - st.from).norm();
            let d = (st.to - st.from) / size;
            self.steps.push(StepMetrics {
                start_s: st.start_s,
                size_m: size,
                direction_ned: [d.x, d.y, d.z],
                overshoot_pct: ((st.max_progress - size) / size * 100.0).max(0.0),
                settling_time_s: st.last_outside_s - st.start_s,
            });
        }
    }

    pub fn summary(&self) -> ScoreSummary {
        ScoreSummary {
            samples: self.n,
            max_tracking_error_m: self.max_m,
            rms_tracking_error_m: if self.n > 0 {
                (self.sum_sq / self.n as f64).sqrt()
            } else {
                0.0
            },
            steps: self.steps.clone(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rms_and_max_of_known_errors() {
        let mut s = TrackingScore::default();
        let sp = Vector3::zeros();
        s.record(0.0, &Vector3::new(3.0, 0.0, 0.0), &sp, true, None);
        s.record(0.1, &Vector3::new(0.0, 4.0, 0.0), &sp, true, None);
        s.record(0.2, &Vector3::new(0.0, 0.0, 100.0), &sp, false, None);
        let sum = s.summary();
        assert_eq!(sum.samples, 2);
        assert_eq!(sum.max_tracking_error_m, 4.0);
        assert!((sum.rms_tracking_error_m - 12.5f64.sqrt()).abs() < 1e-12);
    }

    #[test]
    fn overshoot_and_settling_of_a_synthetic_response() {
        // x(t) = 1 - e^{-2t} cos(4t): overshoots, then settles.
        let mut s = TrackingScore::default();
        let to = Vector3::new(1.0, 0.0, 0.0);
        let mut peak: f64 = 0.0;
        let mut last_out = 0.0;
        for k in 0..2000 {
            let t = f64::from(k) * 0.004;
            let x = 1.0 - (-2.0 * t).exp() * (4.0 * t).cos();
            peak = peak.max(x);
            if (x - 1.0).abs() > 0.05 {
                last_out = t;
            }
            let step = (k == 0).then_some((Vector3::zeros(), to));
            s.record(t, &Vector3::new(x, 0.0, 0.0), &to, false, step);
        }
        s.finish_step();
        let m = &s.summary().steps[0];
        assert!((m.overshoot_pct - (peak - 1.0) * 100.0).abs() < 1e-9);
        assert!((m.settling_time_s - last_out).abs() < 1e-9);
        assert!(m.overshoot_pct > 1.0);
    }
}

/// Estimator accuracy against truth, and the raw GPS error for comparison.
#[derive(Debug, Clone, Default)]
pub struct EstimatorScore {
    n: u64,
    horizontal_sq: f64,
    vertical_sq: f64,
    attitude_sq_deg2: f64,
    max_horizontal_m: f64,
    gps_n: u64,
    gps_horizontal_sq: f64,
    gps_vertical_sq: f64,
}

/// The finished estimator score.
#[derive(Debug, Clone, Serialize)]
pub struct EstimatorSummary {
    pub est_samples: u64,
    pub est_rms_horizontal_m: f64,
    pub est_rms_vertical_m: f64,
    pub est_max_horizontal_m: f64,
    pub est_attitude_rms_deg: f64,
    pub gps_rms_horizontal_m: f64,
    pub gps_rms_vertical_m: f64,
}

impl EstimatorScore {
    /// One estimate against the truth at the same time.
    pub fn record_estimate(
        &mut self,
        est_pos_ned: &Vector3<f64>,
        est_attitude: &nalgebra::UnitQuaternion<f64>,
        true_pos_ned: &Vector3<f64>,
        true_attitude: &nalgebra::UnitQuaternion<f64>,
    ) {
        let e = est_pos_ned - true_pos_ned;
        let h2 = e.x * e.x + e.y * e.y;
        self.n += 1;
        self.horizontal_sq += h2;
        self.vertical_sq += e.z * e.z;
        self.max_horizontal_m = self.max_horizontal_m.max(h2.sqrt());
        let a = est_attitude.angle_to(true_attitude).to_degrees();
        self.attitude_sq_deg2 += a * a;
    }

    /// One raw GPS position against the truth at its measurement time.
    pub fn record_gps(&mut self, gps_pos_ned: &Vector3<f64>, true_pos_ned: &Vector3<f64>) {
        let e = gps_pos_ned - true_pos_ned;
        self.gps_n += 1;
        self.gps_horizontal_sq += e.x * e.x + e.y * e.y;
        self.gps_vertical_sq += e.z * e.z;
    }

    pub fn summary(&self) -> EstimatorSummary {
        let rms = |sq: f64, n: u64| if n > 0 { (sq / n as f64).sqrt() } else { 0.0 };
        EstimatorSummary {
            est_samples: self.n,
            est_rms_horizontal_m: rms(self.horizontal_sq, self.n),
            est_rms_vertical_m: rms(self.vertical_sq, self.n),
            est_max_horizontal_m: self.max_horizontal_m,
            est_attitude_rms_deg: rms(self.attitude_sq_deg2, self.n),
            gps_rms_horizontal_m: rms(self.gps_horizontal_sq, self.gps_n),
            gps_rms_vertical_m: rms(self.gps_vertical_sq, self.gps_n),
        }
    }
}

#[cfg(test)]
mod estimator_tests {
    use super::*;
    use nalgebra::UnitQuaternion;

    #[test]
    fn estimator_rms_of_known_offsets() {
        let mut s = EstimatorScore::default();
        let q = UnitQuaternion::identity();
        let q1 = UnitQuaternion::from_euler_angles(0.0, 0.0, 1f64.to_radians());
        s.record_estimate(&Vector3::new(0.3, 0.4, 0.1), &q1, &Vector3::zeros(), &q);
        s.record_gps(&Vector3::new(1.0, 0.0, 2.0), &Vector3::zeros());
        let m = s.summary();
        assert!((m.est_rms_horizontal_m - 0.5).abs() < 1e-12);
        assert!((m.est_rms_vertical_m - 0.1).abs() < 1e-12);
        assert!((m.est_attitude_rms_deg - 1.0).abs() < 1e-9);
        assert!((m.gps_rms_horizontal_m - 1.0).abs() < 1e-12);
        assert!((m.gps_rms_vertical_m - 2.0).abs() < 1e-12);
    }
}
