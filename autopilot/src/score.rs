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
