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
            rms_tracking_error_m: rms(self.sum_sq, self.n),
            steps: self.steps.clone(),
        }
    }
}

/// The root mean square of `n` values whose squares sum to `sum_sq` (0 without values).
fn rms(sum_sq: f64, n: u64) -> f64 {
    if n > 0 {
        (sum_sq / n as f64).sqrt()
    } else {
        0.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::UnitQuaternion;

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
        // 10 m flown north, ending 0.2 m east of the truth: 2 % drift.
        s.record_estimate(
            &Vector3::new(10.0, 0.2, 0.0),
            &q,
            &Vector3::new(10.0, 0.0, 0.0),
            &q,
        );
        let m = s.summary();
        assert!((m.est_distance_m - 10.0).abs() < 1e-12);
        assert!((m.est_final_error_m - 0.2).abs() < 1e-12);
        assert!((m.est_final_horizontal_m - 0.2).abs() < 1e-12);
        assert!((m.est_drift_percent - 2.0).abs() < 1e-9);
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
    /// The latest estimate's error, NED m.
    last_error_ned_m: Option<Vector3<f64>>,
    /// The previous scored true position, and the true distance flown so far, m.
    last_true_ned_m: Option<Vector3<f64>>,
    distance_m: f64,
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
    /// The last estimate's error (3-D and horizontal), m.
    pub est_final_error_m: f64,
    pub est_final_horizontal_m: f64,
    /// True distance flown while scored, m.
    pub est_distance_m: f64,
    /// The final 3-D error as a percentage of the distance flown (odometry drift; 0 before
    /// any distance).
    pub est_drift_percent: f64,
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
        self.last_error_ned_m = Some(e);
        if let Some(prev) = self.last_true_ned_m {
            self.distance_m += (true_pos_ned - prev).norm();
        }
        self.last_true_ned_m = Some(*true_pos_ned);
    }

    /// One raw GPS position against the truth at its measurement time.
    pub fn record_gps(&mut self, gps_pos_ned: &Vector3<f64>, true_pos_ned: &Vector3<f64>) {
        let e = gps_pos_ned - true_pos_ned;
        self.gps_n += 1;
        self.gps_horizontal_sq += e.x * e.x + e.y * e.y;
        self.gps_vertical_sq += e.z * e.z;
    }

    pub fn summary(&self) -> EstimatorSummary {
        EstimatorSummary {
            est_samples: self.n,
            est_rms_horizontal_m: rms(self.horizontal_sq, self.n),
            est_rms_vertical_m: rms(self.vertical_sq, self.n),
            est_max_horizontal_m: self.max_horizontal_m,
            est_attitude_rms_deg: rms(self.attitude_sq_deg2, self.n),
            gps_rms_horizontal_m: rms(self.gps_horizontal_sq, self.gps_n),
            gps_rms_vertical_m: rms(self.gps_vertical_sq, self.gps_n),
            est_final_error_m: self.last_error_ned_m.map_or(0.0, |e| e.norm()),
            est_final_horizontal_m: self.last_error_ned_m.map_or(0.0, |e| e.xy().norm()),
            est_distance_m: self.distance_m,
            est_drift_percent: match self.last_error_ned_m {
                Some(e) if self.distance_m > 0.0 => 100.0 * e.norm() / self.distance_m,
                _ => 0.0,
            },
        }
    }
}

/// Seconds after a step of the setpoint that are left out of the tracking statistics (the
/// transient, measured as the step response instead).
pub const SETTLE_EXCLUSION_S: f64 = 3.0;
/// The setpoint moving this far between two frames is a step (no trajectory moves that fast:
/// 50 m/s at 250 Hz), m.
pub const STEP_JUMP_M: f64 = 0.2;
/// How long the score keeps past truth, to compare GPS fixes at their measurement time.
const TRUTH_HISTORY_US: u64 = 500_000;

/// How one frame was scored.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct FrameScore {
    /// The true position in the autopilot's local frame (`None` without truth or frame).
    pub true_pos_ned_m: Option<Vector3<f64>>,
    /// The frame counts in the tracking statistics (a setpoint was flown, not within the
    /// settling time after a step, not a landing descent).
    pub scored: bool,
    /// The true distance from the waypoint run being flown, m.
    pub path_deviation_m: Option<f64>,
}

/// Scores a whole flight from outside the flight core, frame by frame: the truth against what
/// the core flew (its setpoint and estimate) and against the raw GPS. The shell that runs the
/// core (the node, a batch run, a test) feeds it; the core never sees the truth except as its
/// debug state source.
///
/// * Tracking: the true position against the setpoint flown. A setpoint that jumps more than
///   [`STEP_JUMP_M`] between two frames starts a step: its response is measured (overshoot,
///   settling) until the next step or the landing, and the first `settle_exclusion_s` after it
///   are left out of the error statistics, as is the landing descent.
/// * Estimator (when the controllers fly on it): the estimate against the truth at the same
///   frame, every raw GPS fix against the truth at its measurement time.
/// * Cross-track: the true distance from the waypoint run's polyline while one is flown.
#[derive(Debug, Clone)]
pub struct FlightScore {
    settle_exclusion_s: f64,
    score_estimator: bool,
    tracking: TrackingScore,
    estimator: EstimatorScore,
    truth_history: std::collections::VecDeque<(u64, Vector3<f64>)>,
    last_setpoint_ned_m: Option<Vector3<f64>>,
    last_step_s: Option<f64>,
    was_landing: bool,
    /// Max, sum of squares and count of the true path deviation.
    cross_track: (f64, f64, u64),
}

/// What the score needs of one frame.
#[derive(Debug, Clone, Copy)]
pub struct ScoredFrame<'a> {
    pub time_us: u64,
    pub truth: Option<&'a link::hil::TruthState>,
    pub gps: Option<&'a link::hil::GpsFix>,
    /// EKF2_GPS_DELAY, us: a fix was measured that long before its stamp.
    pub gps_delay_us: u64,
    /// The estimate the controllers flew on.
    pub nav: Option<&'a crate::types::NavState>,
    pub setpoint: Option<&'a crate::types::PositionSetpoint>,
    pub landing: bool,
    /// The autopilot's local frame (where truth is placed).
    pub local: Option<&'a link::geo::LocalFrame>,
    /// The waypoint run being flown, as a polyline (NED, m).
    pub path: Option<&'a [Vector3<f64>]>,
}

impl FlightScore {
    /// `score_estimator`: the controllers fly on the estimator (not on truth).
    pub fn new(settle_exclusion_s: f64, score_estimator: bool) -> Self {
        Self {
            settle_exclusion_s,
            score_estimator,
            tracking: TrackingScore::default(),
            estimator: EstimatorScore::default(),
            truth_history: std::collections::VecDeque::new(),
            last_setpoint_ned_m: None,
            last_step_s: None,
            was_landing: false,
            cross_track: (0.0, 0.0, 0),
        }
    }

    pub fn record(&mut self, f: &ScoredFrame<'_>) -> FrameScore {
        let (Some(tr), Some(local)) = (f.truth, f.local) else {
            return FrameScore::default();
        };
        let t_s = f.time_us as f64 * 1e-6;
        let true_pos = local.to_ned(&tr.position);
        self.truth_history.push_back((tr.time_us, true_pos));
        while self
            .truth_history
            .front()
            .is_some_and(|(t, _)| tr.time_us.saturating_sub(*t) > TRUTH_HISTORY_US)
        {
            self.truth_history.pop_front();
        }
        if self.score_estimator {
            if let Some(n) = f.nav {
                self.estimator
                    .record_estimate(&n.pos_ned_m, &n.attitude, &true_pos, &tr.attitude);
            }
            if let Some(g) = f.gps {
                let measured = g.time_us.saturating_sub(f.gps_delay_us);
                if let Some((_, p)) = self.truth_history.iter().find(|(t, _)| *t == measured) {
                    self.estimator.record_gps(&local.to_ned(&g.position), p);
                }
            }
        }
        let mut scored = false;
        match f.setpoint {
            Some(sp) => {
                let p = sp.pos_ned_m;
                let new_step = self
                    .last_setpoint_ned_m
                    .filter(|prev| (p - prev).norm() > STEP_JUMP_M)
                    .map(|prev| (prev, p));
                if new_step.is_some() {
                    self.last_step_s = Some(t_s);
                }
                if f.landing && !self.was_landing {
                    self.tracking.finish_step();
                }
                let settling = self
                    .last_step_s
                    .is_some_and(|s| t_s - s < self.settle_exclusion_s);
                scored = !f.landing && !settling;
                self.tracking.record(t_s, &true_pos, &p, scored, new_step);
                self.last_setpoint_ned_m = Some(p);
            }
            None => self.last_setpoint_ned_m = None,
        }
        self.was_landing = f.landing;
        let path_deviation_m = f
            .path
            .filter(|p| !p.is_empty())
            .map(|p| crate::navigation::track::distance_to_polyline_m(p, &true_pos));
        if let Some(d) = path_deviation_m {
            let c = &mut self.cross_track;
            c.0 = c.0.max(d);
            c.1 += d * d;
            c.2 += 1;
        }
        FrameScore {
            true_pos_ned_m: Some(true_pos),
            scored,
            path_deviation_m,
        }
    }

    pub fn tracking(&self) -> ScoreSummary {
        let mut s = self.tracking.clone();
        s.finish_step();
        s.summary()
    }

    /// The estimator's accuracy (empty when flying on truth).
    pub fn estimator(&self) -> EstimatorSummary {
        self.estimator.summary()
    }

    /// Max and RMS of the true distance from the waypoint runs flown (None before any).
    pub fn cross_track(&self) -> Option<(f64, f64)> {
        let (max, sumsq, n) = self.cross_track;
        (n > 0).then(|| (max, rms(sumsq, n)))
    }
}
