//! A PID on one axis with output limit and conditional-integration anti-windup.
//!
//! `u = kp e + ki integral(e) + kd d/dt(measurement)` (derivative on the measurement, so a step
//! in the setpoint does not kick). The integrator is clamped to `integral_limit` and frozen while
//! the output saturates in the direction that would grow it (or when the caller says the
//! actuators downstream saturate).

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pid {
    pub kp: f64,
    pub ki: f64,
    pub kd: f64,
    pub integral_limit: f64,
    pub output_limit: f64,
    integral: f64,
    last_measurement: Option<f64>,
}

impl Pid {
    pub fn new(kp: f64, ki: f64, kd: f64, integral_limit: f64, output_limit: f64) -> Self {
        Self {
            kp,
            ki,
            kd,
            integral_limit,
            output_limit,
            integral: 0.0,
            last_measurement: None,
        }
    }

    /// New gains and limits, keeping the integrator (clamped to the new limit) and the last
    /// measurement: a ground station's retuning in flight does not kick.
    pub fn set_gains(&mut self, kp: f64, ki: f64, kd: f64, integral_limit: f64, output_limit: f64) {
        self.kp = kp;
        self.ki = ki;
        self.kd = kd;
        self.integral_limit = integral_limit;
        self.output_limit = output_limit;
        self.integral = self.integral.clamp(-integral_limit, integral_limit);
    }

    /// One update. `hold_integrator` freezes integration (downstream saturation).
    pub fn update(
        &mut self,
        setpoint: f64,
        measurement: f64,
        dt: f64,
        hold_integrator: bool,
    ) -> f64 {
        let e = setpoint - measurement;
        let d = match self.last_measurement {
            Some(m) if dt > 0.0 => -(measurement - m) / dt,
            _ => 0.0,
        };
        self.last_measurement = Some(measurement);
        let unsat = self.kp * e + self.ki * self.integral + self.kd * d;
        let out = unsat.clamp(-self.output_limit, self.output_limit);
        let pushing_into_limit =
            (unsat > self.output_limit && e > 0.0) || (unsat < -self.output_limit && e < 0.0);
        if !hold_integrator && !pushing_into_limit && dt > 0.0 {
            self.integral =
                (self.integral + e * dt).clamp(-self.integral_limit, self.integral_limit);
        }
        out
    }

    pub fn integral(&self) -> f64 {
        self.integral
    }

    pub fn reset(&mut self) {
        self.integral = 0.0;
        self.last_measurement = None;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn proportional_only_is_kp_times_error() {
        let mut p = Pid::new(2.0, 0.0, 0.0, 1.0, 100.0);
        assert_eq!(p.update(3.0, 1.0, 0.01, false), 4.0);
    }

    #[test]
    fn integrator_removes_a_constant_disturbance() {
        // Plant x' = u + d with d = -1: a PI loop drives x to the setpoint.
        let mut p = Pid::new(2.0, 1.0, 0.0, 10.0, 100.0);
        let mut x = 0.0;
        for _ in 0..20_000 {
            let u = p.update(1.0, x, 0.001, false);
            x += (u - 1.0) * 0.001;
        }
        assert!((x - 1.0).abs() < 1e-3, "{x}");
        assert!((p.integral() - 1.0).abs() < 1e-2);
    }

    #[test]
    fn integrator_does_not_wind_up_while_saturated() {
        let mut p = Pid::new(1.0, 1.0, 0.0, 100.0, 0.5);
        for _ in 0..1000 {
            p.update(10.0, 0.0, 0.01, false);
        }
        assert_eq!(
            p.integral(),
            0.0,
            "output pinned at the limit: no integration"
        );
        for _ in 0..100 {
            p.update(0.1, 0.0, 0.01, true);
        }
        assert_eq!(p.integral(), 0.0, "held by the caller");
    }

    #[test]
    fn derivative_acts_on_the_measurement_not_the_setpoint() {
        let mut p = Pid::new(0.0, 0.0, 1.0, 1.0, 100.0);
        p.update(0.0, 0.0, 0.01, false);
        assert_eq!(
            p.update(5.0, 0.0, 0.01, false),
            0.0,
            "setpoint step: no kick"
        );
        assert!((p.update(5.0, 0.01, 0.01, false) + 1.0).abs() < 1e-12);
    }
}
