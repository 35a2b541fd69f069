//! Counter-based random numbers: the value of draw `counter` on `stream` is a pure function of
//! (seed, stream, counter), so hypothesis i of a RANSAC run samples the same points whatever the
//! batch size, the thread count or the order in which hypotheses are generated.

/// SplitMix64 finaliser: a bijective 64-bit mix with good avalanche.
#[inline]
pub fn mix64(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// SplitMix64 (Steele, Lea & Flood 2014) as a sequential generator: the state advances by the
/// golden-ratio increment and each draw is its [`mix64`]. The descriptor pattern and the
/// simulator draw from it; RANSAC uses the counter-based [`CounterRng`] instead.
#[derive(Clone, Debug)]
pub struct SplitMix64 {
    state: u64,
}

impl SplitMix64 {
    /// A generator whose first draw is `mix64(seed + golden-ratio increment)`.
    pub fn new(seed: u64) -> Self {
        Self { state: seed }
    }

    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.state = self.state.wrapping_add(0x9e37_79b9_7f4a_7c15);
        mix64(self.state)
    }

    /// Uniform in [0, 1) with 53 random bits (exact in f64).
    pub fn next_f64(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }
}

/// A random 64-bit word, a function of (seed, stream, counter) alone.
#[inline]
pub fn hash3(seed: u64, stream: u64, counter: u64) -> u64 {
    let a = mix64(seed ^ 0x9e37_79b9_7f4a_7c15);
    let b = mix64(a ^ stream.wrapping_mul(0xd1b5_4a32_d192_ed03));
    mix64(b ^ counter.wrapping_mul(0x8cb9_2ba7_2f3d_8dd7))
}

/// A stream of draws for one (seed, stream) pair; `next_*` advances the counter.
#[derive(Debug, Clone, Copy)]
pub struct CounterRng {
    seed: u64,
    stream: u64,
    counter: u64,
}

impl CounterRng {
    /// Draws of `stream` under `seed`, from counter 0.
    pub fn new(seed: u64, stream: u64) -> Self {
        Self {
            seed,
            stream,
            counter: 0,
        }
    }

    /// The draw at the current counter; advances it.
    #[inline]
    pub fn next_u64(&mut self) -> u64 {
        let v = hash3(self.seed, self.stream, self.counter);
        self.counter = self.counter.wrapping_add(1);
        v
    }

    /// Uniform integer in 0..n (n > 0), by Lemire's multiply-shift; the bias is below 2⁻³²
    /// for n < 2³², irrelevant for sampling correspondences. Returns 0 for n = 0.
    #[inline]
    pub fn below(&mut self, n: usize) -> usize {
        if n == 0 {
            return 0;
        }
        (((self.next_u64() as u128) * (n as u128)) >> 64) as usize
    }

    /// Uniform f64 in [0, 1) with 53 random bits.
    #[inline]
    pub fn unit_f64(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Standard normal by Box–Muller (one value per two draws; deterministic).
    pub fn normal(&mut self) -> f64 {
        let u1 = 1.0 - self.unit_f64(); // (0, 1]
        let u2 = self.unit_f64();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }

    /// `k` distinct indices in 0..n (k ≤ n), in draw order; rejection of repeats, which is
    /// fast for the k ≤ 8 of minimal samples. Writes into `out[..k]`.
    pub fn distinct(&mut self, n: usize, out: &mut [usize]) {
        let k = out.len().min(n);
        let mut filled = 0;
        while filled < k {
            let c = self.below(n);
            if !out[..filled].contains(&c) {
                out[filled] = c;
                filled += 1;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pure_function_of_seed_stream_counter() {
        let mut a = CounterRng::new(7, 3);
        let first: Vec<u64> = (0..4).map(|_| a.next_u64()).collect();
        let mut b = CounterRng::new(7, 3);
        let again: Vec<u64> = (0..4).map(|_| b.next_u64()).collect();
        assert_eq!(first, again);
        assert_eq!(first[2], hash3(7, 3, 2));
        assert_ne!(hash3(7, 3, 0), hash3(7, 4, 0));
        assert_ne!(hash3(7, 3, 0), hash3(8, 3, 0));
    }

    #[test]
    fn distinct_and_uniform_enough() {
        let mut r = CounterRng::new(1, 0);
        let mut counts = [0usize; 10];
        for _ in 0..10_000 {
            let mut s = [0usize; 7];
            r.distinct(10, &mut s);
            for i in 0..7 {
                for j in 0..i {
                    assert_ne!(s[i], s[j]);
                }
                counts[s[i]] += 1;
            }
        }
        for c in counts {
            assert!((6500..7500).contains(&c), "{c}");
        }
        let mean: f64 = (0..20_000).map(|_| r.normal()).sum::<f64>() / 20_000.0;
        assert!(mean.abs() < 0.03);
    }
}
