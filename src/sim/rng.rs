//! A small seeded generator (SplitMix64) so every random choice in the simulator is reproducible
//! from a `u64` seed without an extra crate.

use crate::geometry::rng::SplitMix64;

/// The simulator's generator: SplitMix64 draws, plus Gaussians and independent child streams.
#[derive(Debug, Clone)]
pub struct SimRng {
    generator: SplitMix64,
    spare_gaussian: Option<f64>,
}

impl SimRng {
    /// A generator for `seed`: the same seed gives the same draws.
    pub fn new(seed: u64) -> Self {
        Self {
            generator: SplitMix64::new(seed ^ 0x9E37_79B9_7F4A_7C15),
            spare_gaussian: None,
        }
    }

    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.generator.next_u64()
    }

    /// Uniform in [0, 1).
    pub fn uniform(&mut self) -> f64 {
        self.generator.next_f64()
    }

    /// Uniform in [lo, hi).
    pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.uniform()
    }

    /// Standard normal (Box–Muller, the second value kept for the next call).
    pub fn gaussian(&mut self) -> f64 {
        if let Some(g) = self.spare_gaussian.take() {
            return g;
        }
        let u1 = self.uniform().max(f64::MIN_POSITIVE);
        let u2 = self.uniform();
        let radius = (-2.0 * u1.ln()).sqrt();
        let angle = 2.0 * std::f64::consts::PI * u2;
        self.spare_gaussian = Some(radius * angle.sin());
        radius * angle.cos()
    }

    /// A child generator for an independent stream (e.g. one per trial).
    pub fn fork(&mut self) -> SimRng {
        SimRng::new(self.next_u64())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn same_seed_same_stream_and_gaussian_moments() {
        let mut a = SimRng::new(7);
        let mut b = SimRng::new(7);
        for _ in 0..10 {
            assert_eq!(a.next_u64(), b.next_u64());
        }
        let n = 20_000;
        let samples: Vec<f64> = (0..n).map(|_| a.gaussian()).collect();
        let mean = samples.iter().sum::<f64>() / n as f64;
        let var = samples.iter().map(|s| (s - mean).powi(2)).sum::<f64>() / n as f64;
        assert!(mean.abs() < 0.03, "mean {mean}");
        assert!((var - 1.0).abs() < 0.05, "variance {var}");
    }
}
