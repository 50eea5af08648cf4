//! Seeded Gaussian position noise: ChaCha8 and a ziggurat normal, so that one seed
//! gives the same sequence on every machine and platform word size.

use rand_chacha::ChaCha8Rng;
use rand_core::SeedableRng;
use rand_distr::{Distribution, Normal};

#[derive(Debug, Clone)]
pub struct PositionNoise {
    rng: ChaCha8Rng,
    normal: Option<Normal<f64>>,
}

impl PositionNoise {
    /// Noise of standard deviation `std_m` per axis. A zero, negative or non-finite
    /// `std_m` gives no noise; configuration validation refuses the latter two first.
    pub fn new(std_m: f64, seed: u64) -> Self {
        let normal = if std_m > 0.0 {
            Normal::new(0.0, std_m).ok()
        } else {
            None
        };
        Self {
            rng: ChaCha8Rng::seed_from_u64(seed),
            normal,
        }
    }

    pub fn corrupt(&mut self, position: [f64; 3]) -> [f64; 3] {
        match &self.normal {
            None => position,
            Some(normal) => position.map(|p| p + normal.sample(&mut self.rng)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn same_seed_same_sequence_and_right_spread() {
        let mut a = PositionNoise::new(1e-3, 7);
        let mut b = PositionNoise::new(1e-3, 7);
        let mut c = PositionNoise::new(1e-3, 8);
        let mut sum_sq = 0.0;
        let n = 20_000;
        let mut differs = false;
        for _ in 0..n {
            let pa = a.corrupt([0.0; 3]);
            assert_eq!(pa, b.corrupt([0.0; 3]));
            differs |= pa != c.corrupt([0.0; 3]);
            sum_sq += pa.iter().map(|v| v * v).sum::<f64>();
        }
        assert!(differs);
        let std = (sum_sq / (3 * n) as f64).sqrt();
        assert!((std / 1e-3 - 1.0).abs() < 0.02, "sample std {std}");
    }

    #[test]
    fn zero_noise_is_exact() {
        let mut n = PositionNoise::new(0.0, 1);
        assert_eq!(n.corrupt([1.0, 2.0, 3.0]), [1.0, 2.0, 3.0]);
    }
}
