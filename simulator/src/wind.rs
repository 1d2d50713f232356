//! Wind at the vehicle: the steady part plus gusts, each axis a first-order Gauss-Markov process
//! `g' = -g/tau + sigma sqrt(2/tau) w`, discretised exactly for the step.

use link::rng::Rng;
use nalgebra::Vector3;

use crate::params::Wind;

#[derive(Debug, Clone)]
pub struct WindModel {
    pub params: Wind,
    gust: Vector3<f64>,
    rng: Rng,
}

impl WindModel {
    pub fn new(params: Wind, rng: Rng) -> Self {
        Self {
            params,
            gust: Vector3::zeros(),
            rng,
        }
    }

    /// Advances the gusts by `dt` and returns the wind velocity (NED, where the air moves to).
    pub fn step(&mut self, dt: f64) -> Vector3<f64> {
        let s = self.params.gust_sigma_mps;
        if s > 0.0 {
            let a = (-dt / self.params.gust_time_constant_s).exp();
            let drive = s * (1.0 - a * a).sqrt();
            let n = self.rng.normal3(1.0);
            self.gust = self.gust * a + n * drive;
        }
        self.current()
    }

    pub fn current(&self) -> Vector3<f64> {
        self.params.steady_ned_mps() + self.gust
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gusts_have_the_configured_spread_around_the_steady_wind() {
        let params = Wind {
            speed_mps: 5.0,
            from_deg: 90.0,
            gust_sigma_mps: 1.0,
            gust_time_constant_s: 0.5,
        };
        let mut w = WindModel::new(params, Rng::new(3));
        let n = 200_000;
        let mut sum = Vector3::zeros();
        let mut sq = 0.0;
        for _ in 0..n {
            let v = w.step(0.01);
            sum += v;
            sq += (v - params.steady_ned_mps()).x.powi(2);
        }
        let mean = sum / n as f64;
        assert!((mean - params.steady_ned_mps()).norm() < 0.1, "{mean}");
        let sigma = (sq / n as f64).sqrt();
        assert!((sigma - 1.0).abs() < 0.1, "{sigma}");
    }
}
