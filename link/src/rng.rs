//! The workspace's one deterministic random source: SplitMix64 (Steele, Lea, Flood 2014) and
//! xoshiro256** (Blackman, Vigna 2018) seeded through it, with uniform and Box-Muller Gaussian
//! draws.
//!
//! * [`Rng`] (xoshiro256**): the simulator's sensor noise and gusts, one forked stream each.
//! * [`SplitMix64`]: the seed-1 paper replay's position noise and the filter tests' noise.
//!
//! Hand-written on purpose: the determinism contract (same seed, same flight, bit for bit) must
//! survive dependency upgrades, and the Gaussian draws, which no generator crate provides in
//! this form, are hand-written either way. The known-answer tests pin both streams to the
//! reference algorithms (the same values as `rand_xoshiro` 0.8.2's; docs/NOTES.md, Determinism).

/// SplitMix64: a 64-bit counter through a mixing function.
#[derive(Debug, Clone)]
pub struct SplitMix64 {
    state: u64,
}

impl SplitMix64 {
    pub fn new(seed: u64) -> Self {
        Self { state: seed }
    }

    pub fn next_u64(&mut self) -> u64 {
        self.state = self.state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform on the open interval (0, 1): the midpoints of 2^53 equal cells.
    pub fn uniform_open(&mut self) -> f64 {
        ((self.next_u64() >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    }

    /// Standard normal: Box-Muller on two open-interval uniforms, the cosine draw only.
    pub fn standard_normal(&mut self) -> f64 {
        let (u1, u2) = (self.uniform_open(), self.uniform_open());
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }
}

/// xoshiro256**, its state filled by four SplitMix64 draws of the seed.
#[derive(Debug, Clone)]
pub struct Rng {
    s: [u64; 4],
    spare_normal: Option<f64>,
}

impl Rng {
    pub fn new(seed: u64) -> Self {
        let mut seeder = SplitMix64::new(seed);
        Self {
            s: std::array::from_fn(|_| seeder.next_u64()),
            spare_normal: None,
        }
    }

    /// An independent stream derived from this one (for one sensor, say), so that adding draws
    /// to one sensor does not shift every other sensor's noise.
    pub fn fork(&mut self, salt: u64) -> Self {
        Self::new(self.next_u64() ^ salt.wrapping_mul(0xD6E8_FEB8_6659_FD93))
    }

    pub fn next_u64(&mut self) -> u64 {
        let result = self.s[1].wrapping_mul(5).rotate_left(7).wrapping_mul(9);
        let t = self.s[1] << 17;
        self.s[2] ^= self.s[0];
        self.s[3] ^= self.s[1];
        self.s[1] ^= self.s[2];
        self.s[0] ^= self.s[3];
        self.s[2] ^= t;
        self.s[3] = self.s[3].rotate_left(45);
        result
    }

    /// Uniform in [0, 1).
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Standard normal: Box-Muller, both draws of a pair used.
    pub fn normal(&mut self) -> f64 {
        if let Some(z) = self.spare_normal.take() {
            return z;
        }
        let u1 = 1.0 - self.uniform(); // (0, 1]
        let u2 = self.uniform();
        let r = (-2.0 * u1.ln()).sqrt();
        let (s, c) = (std::f64::consts::TAU * u2).sin_cos();
        self.spare_normal = Some(r * s);
        r * c
    }

    /// Three independent normals scaled by `sigma`.
    pub fn normal3(&mut self, sigma: f64) -> nalgebra::Vector3<f64> {
        nalgebra::Vector3::new(self.normal(), self.normal(), self.normal()) * sigma
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn draws(mut next: impl FnMut() -> u64) -> [u64; 4] {
        std::array::from_fn(|_| next())
    }

    /// The reference algorithms' first outputs (identical to `rand_xoshiro` 0.8.2's
    /// `SplitMix64` / `Xoshiro256StarStar::seed_from_u64` on 4004 seeds x 5000 draws).
    #[test]
    fn streams_match_the_reference_algorithms() {
        let mut s = SplitMix64::new(0);
        assert_eq!(
            draws(|| s.next_u64()),
            [
                0xe220_a839_7b1d_cdaf,
                0x6e78_9e6a_a1b9_65f4,
                0x06c4_5d18_8009_454f,
                0xf88b_b8a8_724c_81ec
            ]
        );
        let mut s = SplitMix64::new(42);
        assert_eq!(
            draws(|| s.next_u64()),
            [
                0xbdd7_3226_2feb_6e95,
                0x28ef_e333_b266_f103,
                0x4752_6757_130f_9f52,
                0x581c_e1ff_0e4a_e394
            ]
        );
        let mut x = Rng::new(0);
        assert_eq!(
            draws(|| x.next_u64()),
            [
                0x99ec_5f36_cb75_f2b4,
                0xbf6e_1f78_4956_452a,
                0x1a5f_849d_4933_e6e0,
                0x6aa5_94f1_262d_2d2c
            ]
        );
        let mut x = Rng::new(42);
        assert_eq!(
            draws(|| x.next_u64()),
            [
                0x1578_0b2e_0c2e_c716,
                0x6104_d986_6d11_3a7e,
                0xae17_5332_39e4_99a1,
                0xecb8_ad47_03b3_60a1
            ]
        );
    }

    #[test]
    fn same_seed_same_stream_different_seed_different_stream() {
        let stream = |seed| {
            let mut r = Rng::new(seed);
            draws(|| r.next_u64())
        };
        assert_eq!(stream(42), stream(42));
        assert_ne!(stream(42), stream(43));
    }

    #[test]
    fn normals_have_zero_mean_and_unit_variance() {
        let n = 200_000;
        let mut r = Rng::new(7);
        let mut s = SplitMix64::new(7);
        for xs in [
            (0..n).map(|_| r.normal()).collect::<Vec<f64>>(),
            (0..n).map(|_| s.standard_normal()).collect(),
        ] {
            let mean = xs.iter().sum::<f64>() / n as f64;
            let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
            assert!(mean.abs() < 0.01, "{mean}");
            assert!((var - 1.0).abs() < 0.01, "{var}");
        }
    }
}
