//! Wind at the vehicle: the steady wind plus Dryden turbulence (MIL-F-8785C, low altitude).
//!
//! * **Axes.** `u` along the steady wind (north when there is none), `v` across it
//!   (horizontal), `w` vertical (down).
//! * **Intensities.** `GUST_SIGMA` (`--wind SPEED:FROM:GUST_SIGMA`) is the horizontal
//!   intensity `sigma_u = sigma_v`; the vertical one follows MIL-F-8785C's low-altitude ratio
//!   `sigma_w = sigma_u (0.177 + 0.000823 h)^0.4` (h in ft). (The standard's own level is
//!   `sigma_w = 0.1 W20`: light turbulence, 15 kt at 20 ft, is sigma_w = 0.77 m/s.)
//! * **Length scales** at the vehicle's height above the ground, h clamped to the model's
//!   10-1000 ft: `L_w = h`, `L_u = L_v = h / (0.177 + 0.000823 h)^1.2` (ft). At 2.5 m
//!   (take-off height) L_u = 23 m, L_w = 3 m; at 20 m, L_u = 116 m, L_w = 20 m.
//! * **Spectra** (Taylor's frozen turbulence, swept past at the airspeed V, at least
//!   [`MIN_AIRSPEED_MPS`]): `u` first order, `H_u = sigma_u sqrt(2 L_u / (pi V)) / (1 + (L_u/V) s)`;
//!   `v` and `w` second order, `H = sigma sqrt(L / (pi V)) (1 + sqrt(3) (L/V) s) / (1 + (L/V) s)^2`.
//!   Their autocorrelations, with T = L/V: `R_u = sigma^2 exp(-tau/T)`, `R_v,w = sigma^2 (1 -
//!   tau/(2T)) exp(-tau/T)`; the tests check the simulated gusts against these.
//! * **Discretisation.** `u` exactly (a first-order Gauss-Markov step); `v`, `w` as the
//!   shaping filter's two states, `x1' = x2`, `x2' = -p^2 x1 - 2p x2 + eta` (p = 1/T, white `eta`
//!   of intensity `sigma^2 T`, output `p^2 x1 + sqrt(3) p x2`), stepped by the exact transition
//!   of the repeated pole and the exact noise covariance of the step.

use link::rng::Rng;
use nalgebra::{Matrix2, Vector2, Vector3};

use crate::params::Wind;

/// The airspeed the turbulence is swept past at least, m/s (a hover in still air).
pub const MIN_AIRSPEED_MPS: f64 = 1.0;
const FT: f64 = 0.3048;

/// MIL-F-8785C's low-altitude length scales (u and v, w) and the vertical intensity ratio
/// `sigma_w / sigma_u` at `h_m` above the ground.
pub fn low_altitude_scales(h_m: f64) -> (f64, f64, f64) {
    let h_ft = (h_m / FT).clamp(10.0, 1000.0);
    let k = 0.177 + 0.000823 * h_ft;
    let l_uv = h_ft / k.powf(1.2) * FT;
    let l_w = h_ft * FT;
    (l_uv, l_w, k.powf(0.4))
}

/// One second-order Dryden component (v or w).
#[derive(Debug, Clone, Copy, Default)]
struct SecondOrder {
    x: Vector2<f64>,
    /// The pole of the previous step (0 before the first).
    p: f64,
}

impl SecondOrder {
    /// Steps by `dt` with correlation time `t` and intensity `sigma`; `n` two unit normals.
    ///
    /// The pole moves with the airspeed. The states are rescaled when it does so that `p^2 x1`
    /// and `p x2` (the output's two parts, each of variance sigma^2 / 4 in the stationary state
    /// whatever p) carry over: the gust is continuous and keeps its intensity. Without it the
    /// output jumped with p^2, and a gust that sped the vehicle up (a higher airspeed, a
    /// higher p) grew itself: a qball-x4 landing in 4.7 m/s of wind with 1.9 m/s gusts ran
    /// away to 10^6 m/s.
    fn step(&mut self, dt: f64, t: f64, sigma: f64, n: [f64; 2]) -> f64 {
        let p = 1.0 / t;
        if self.p > 0.0 && self.p != p {
            let r = self.p / p;
            self.x[0] *= r * r;
            self.x[1] *= r;
        }
        self.p = p;
        let e = (-p * dt).exp();
        // e^{A dt} for A = [[0, 1], [-p^2, -2p]] (a double pole at -p).
        let phi = Matrix2::new(
            e * (1.0 + p * dt),
            e * dt,
            -e * p * p * dt,
            e * (1.0 - p * dt),
        );
        // Noise covariance of the step: q * integral_0^dt g(s) g(s)^T ds with
        // g(s) = e^{-ps} [s, 1 - ps], q = sigma^2 T.
        let q = sigma * sigma * t;
        let (i0, i1, i2) = exp_moments(2.0 * p, dt);
        let c11 = i2;
        let c12 = i1 - p * i2;
        let c22 = i0 - 2.0 * p * i1 + p * p * i2;
        let cov = Matrix2::new(c11, c12, c12, c22) * q;
        self.x = phi * self.x + cholesky2(&cov) * Vector2::new(n[0], n[1]);
        p * p * self.x[0] + 3f64.sqrt() * p * self.x[1]
    }
}

/// `integral_0^dt s^k e^{-a s} ds` for k = 0, 1, 2.
fn exp_moments(a: f64, dt: f64) -> (f64, f64, f64) {
    let e = (-a * dt).exp();
    let i0 = (1.0 - e) / a;
    let i1 = (i0 - dt * e) / a;
    let i2 = (2.0 * i1 - dt * dt * e) / a;
    (i0, i1, i2)
}

/// Lower Cholesky factor of a symmetric positive semi-definite 2 x 2 matrix.
fn cholesky2(m: &Matrix2<f64>) -> Matrix2<f64> {
    let l11 = m[(0, 0)].max(0.0).sqrt();
    let l21 = if l11 > 0.0 { m[(1, 0)] / l11 } else { 0.0 };
    let l22 = (m[(1, 1)] - l21 * l21).max(0.0).sqrt();
    Matrix2::new(l11, 0.0, l21, l22)
}

#[derive(Debug, Clone)]
pub struct WindModel {
    pub params: Wind,
    /// Longitudinal gust, m/s.
    u: f64,
    v: SecondOrder,
    w: SecondOrder,
    gust_ned: Vector3<f64>,
    rng: Rng,
}

impl WindModel {
    pub fn new(params: Wind, rng: Rng) -> Self {
        Self {
            params,
            u: 0.0,
            v: SecondOrder::default(),
            w: SecondOrder::default(),
            gust_ned: Vector3::zeros(),
            rng,
        }
    }

    /// Advances the turbulence by `dt` for a vehicle `height_m` above the ground moving at
    /// `vel_ned_mps`, and returns the wind velocity (NED, where the air moves to).
    pub fn step(&mut self, dt: f64, height_m: f64, vel_ned_mps: &Vector3<f64>) -> Vector3<f64> {
        let s = self.params.gust_sigma_mps;
        if s > 0.0 {
            let steady = self.params.steady_ned_mps();
            let airspeed = (vel_ned_mps - steady).norm().max(MIN_AIRSPEED_MPS);
            let (l_uv, l_w, ratio_w) = low_altitude_scales(height_m);
            let (t_uv, t_w) = (l_uv / airspeed, l_w / airspeed);
            let n = self.rng.normal3(1.0);
            let m = self.rng.normal3(1.0);
            let a = (-dt / t_uv).exp();
            self.u = self.u * a + s * (1.0 - a * a).sqrt() * n.x;
            let v = self.v.step(dt, t_uv, s, [n.y, m.x]);
            let w = self.w.step(dt, t_w, s * ratio_w, [n.z, m.y]);
            let along = if steady.norm() > 1e-9 {
                steady / steady.norm()
            } else {
                Vector3::x()
            };
            let across = Vector3::new(-along.y, along.x, 0.0);
            self.gust_ned = along * self.u + across * v + Vector3::z() * w;
        }
        self.current()
    }

    pub fn current(&self) -> Vector3<f64> {
        self.params.steady_ned_mps() + self.gust_ned
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn params(speed_mps: f64, sigma: f64) -> Wind {
        Wind {
            speed_mps,
            from_deg: 90.0,
            gust_sigma_mps: sigma,
        }
    }

    /// Gusts hovering 20 m up in 5 m/s wind from the east, 1 m/s sigma, sampled every
    /// `dt`: along (u, west), across (v) and vertical (w) series.
    fn series(seed: u64, n: usize, dt: f64) -> [Vec<f64>; 3] {
        let p = params(5.0, 1.0);
        let mut m = WindModel::new(p, Rng::new(seed));
        let steady = p.steady_ned_mps();
        let along = steady / steady.norm();
        let across = Vector3::new(-along.y, along.x, 0.0);
        let mut out = [Vec::new(), Vec::new(), Vec::new()];
        for _ in 0..n {
            let g = m.step(dt, 20.0, &Vector3::zeros()) - steady;
            out[0].push(g.dot(&along));
            out[1].push(g.dot(&across));
            out[2].push(g.z);
        }
        out
    }

    fn autocorrelation(x: &[f64], lag: usize) -> f64 {
        let n = x.len() - lag;
        (0..n).map(|i| x[i] * x[i + lag]).sum::<f64>() / n as f64
    }

    #[test]
    fn the_length_scales_and_intensities_are_mil_f_8785c_low_altitude() {
        // 20 m = 65.6 ft: k = 0.177 + 0.000823 * 65.6 = 0.2310.
        let (l_uv, l_w, r) = low_altitude_scales(20.0);
        let k: f64 = 0.177 + 0.000823 * (20.0 / FT);
        assert!((l_w - 20.0).abs() < 1e-9);
        assert!((l_uv - 20.0 / k.powf(1.2)).abs() < 1e-9, "{l_uv}");
        assert!((116.0..116.2).contains(&l_uv), "{l_uv}");
        assert!(
            (r - k.powf(0.4)).abs() < 1e-12 && (0.55..0.56).contains(&r),
            "{r}"
        );
        // Below 10 ft and above 1000 ft the model's ends hold.
        assert_eq!(low_altitude_scales(0.0), low_altitude_scales(10.0 * FT));
        assert_eq!(low_altitude_scales(1e4), low_altitude_scales(1000.0 * FT));
    }

    /// Variance and autocorrelation of each component against Dryden's: R_u = s^2 e^{-t/T},
    /// R_v,w = s^2 (1 - t/(2T)) e^{-t/T}, T = L/V (V = 5 m/s, h = 20 m: T_u,v = 23.2 s,
    /// T_w = 4 s); a long series (40 h simulated at 10 Hz) over several seeds.
    #[test]
    fn the_gusts_have_drydens_variance_and_correlation() {
        let dt = 0.1;
        let (l_uv, l_w, ratio) = low_altitude_scales(20.0);
        let (t_uv, t_w) = (l_uv / 5.0, l_w / 5.0);
        let first = |tau: f64, t: f64| (-tau / t).exp();
        let second = |tau: f64, t: f64| (1.0 - tau / (2.0 * t)) * (-tau / t).exp();
        let sigmas = [1.0, 1.0, ratio];
        let mut worst: f64 = 0.0;
        for seed in 1..=4 {
            let s = series(seed, 360_000, dt);
            for (axis, x) in s.iter().enumerate() {
                let var = autocorrelation(x, 0);
                let want = sigmas[axis] * sigmas[axis];
                assert!(
                    (var / want - 1.0).abs() < 0.15,
                    "axis {axis}: var {var} vs {want}"
                );
                let t = if axis == 2 { t_w } else { t_uv };
                for tau in [0.25 * t, 0.5 * t, t, 2.0 * t] {
                    let r = autocorrelation(x, (tau / dt).round() as usize) / var;
                    let model = if axis == 0 {
                        first(tau, t)
                    } else {
                        second(tau, t)
                    };
                    worst = worst.max((r - model).abs());
                    assert!(
                        (r - model).abs() < 0.12,
                        "axis {axis} lag {tau}: {r} vs {model}"
                    );
                }
            }
        }
        // The second-order shape is not the first-order one: at tau = T they differ by 0.18.
        assert!((first(t_w, t_w) - second(t_w, t_w)).abs() > 0.18);
        assert!(worst < 0.12);
    }

    #[test]
    fn the_steady_wind_is_the_mean_and_no_sigma_is_no_gust() {
        let mut calm = WindModel::new(params(5.0, 0.0), Rng::new(1));
        for _ in 0..1000 {
            let v = calm.step(0.01, 10.0, &Vector3::zeros());
            assert_eq!(v, params(5.0, 0.0).steady_ned_mps());
        }
        // The second-order filter's stationary spread is its sigma (the step's noise
        // covariance is exact).
        let mut m = SecondOrder::default();
        let mut rng = Rng::new(9);
        let mut sq = 0.0;
        let n = 400_000;
        for _ in 0..n {
            let z = rng.normal3(1.0);
            let y = m.step(0.01, 0.5, 2.0, [z.x, z.y]);
            sq += y * y;
        }
        let sigma = (sq / n as f64).sqrt();
        assert!((sigma - 2.0).abs() < 0.1, "{sigma}");
    }

    /// The gust is continuous when the airspeed jumps, and a vehicle that the gust itself
    /// speeds up (the airspeed fed back from the gust) keeps the gust at its intensity.
    #[test]
    fn the_gust_is_continuous_in_the_airspeed_and_does_not_feed_itself() {
        let p = params(5.0, 2.0);
        let steady = p.steady_ned_mps();
        let mut m = WindModel::new(p, Rng::new(3));
        let mut g = Vector3::zeros();
        for _ in 0..20_000 {
            g = m.step(0.001, 3.0, &steady) - steady;
        }
        // From hovering in the wind to 30 m/s through the air in one step: no jump.
        let after = m.step(0.001, 3.0, &(steady + Vector3::new(0.0, 30.0, 0.0))) - steady;
        assert!((after - g).norm() < 0.5, "{g:?} -> {after:?}");
        // A vehicle blown along by the gust (its velocity the gust's, amplified): bounded.
        let mut m = WindModel::new(p, Rng::new(4));
        let mut vel = steady;
        let mut worst: f64 = 0.0;
        for _ in 0..120_000 {
            let gust = m.step(0.001, 3.0, &vel) - steady;
            vel = steady + 3.0 * gust;
            worst = worst.max(gust.norm());
        }
        assert!(worst < 6.0 * 2.0, "gust grew to {worst} m/s");
    }
}
