//! The descriptor's sampling pattern: 256 point pairs in a disk of radius 15, generated in code
//! from a fixed seed, and its rotated integer copies for every orientation bin.
//!
//! Points are drawn from an isotropic, Gaussian-like law (σ ≈ 31/5 px, as in the BRIEF study):
//! each coordinate is a sum of four uniforms, centred and scaled to σ, so generation uses only
//! `+ − × sqrt` and splitmix64 integers, which are identical on every platform (no `ln`/`cos`).
//! Points outside the disk of radius [`PATTERN_RADIUS`] are redrawn, so rotated points also stay
//! within 15 px of the keypoint (the detector keeps keypoints ≥ 19 px from the border).
//!
//! Rotation: bin `k` stands for the angle θₖ = 2πk / [`ANGLE_BINS`] (image axes, y down, θ
//! from +x towards +y). A pattern point (x, y) becomes
//! (round(x cos θₖ − y sin θₖ), round(x sin θₖ + y cos θₖ)) in f64, `f64::round` (half away
//! from zero). The table is built once on the host and shared by the GPU and CPU paths, so the
//! two agree bit for bit whatever the last ulp of `cos`.

/// Orientation bins of the descriptor (11.25° each).
pub const ANGLE_BINS: u32 = 32;
/// Binary tests per descriptor (bits).
pub const PATTERN_TESTS: usize = 256;
/// Radius of the disk holding every pattern point, rotated or not (pixels).
pub const PATTERN_RADIUS: i32 = 15;
/// Seed of the crate's default pattern.
pub const DEFAULT_PATTERN_SEED: u64 = 0x0E91_5E27_0000_0001;

pub use crate::geometry::rng::SplitMix64;

/// One binary test: is the smoothed intensity at `a` below the one at `b`? Offsets in pixels.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct PointPair {
    /// First sample point, offset from the keypoint (px, x right, y down).
    pub a: [i32; 2],
    /// Second sample point, offset from the keypoint (px).
    pub b: [i32; 2],
}

/// The unrotated tests of a descriptor, in bit order (test `i` is bit `i % 32` of word `i / 32`).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct SamplingPattern {
    /// The 256 tests, in bit order.
    pub pairs: Vec<PointPair>,
}

impl Default for SamplingPattern {
    fn default() -> Self {
        Self::generate(DEFAULT_PATTERN_SEED)
    }
}

impl SamplingPattern {
    /// 256 distinct pairs of distinct points, drawn as the module doc says.
    pub fn generate(seed: u64) -> Self {
        Self {
            pairs: candidate_pairs(seed, PATTERN_TESTS),
        }
    }

    /// The pattern rotated into every bin, packed for the GPU: entry `bin * 256 + i` holds test
    /// `i` as four signed bytes (ax, ay, bx, by), ax in the lowest byte.
    pub fn rotated_table(&self) -> Vec<u32> {
        let mut table = Vec::with_capacity(ANGLE_BINS as usize * self.pairs.len());
        for bin in 0..ANGLE_BINS {
            for pair in &self.pairs {
                table.push(pack(rotate(pair.a, bin), rotate(pair.b, bin)));
            }
        }
        table
    }
}

/// `n` distinct pairs of distinct disk points from the seeded Gaussian-like law, in draw order
/// (a pair and its reverse count as the same test).
pub fn candidate_pairs(seed: u64, n: usize) -> Vec<PointPair> {
    let mut rng = SplitMix64::new(seed);
    let mut seen = std::collections::HashSet::with_capacity(n);
    let mut pairs = Vec::with_capacity(n);
    while pairs.len() < n {
        let a = gaussian_point(&mut rng);
        let b = gaussian_point(&mut rng);
        if a != b && !seen.contains(&(b, a)) && seen.insert((a, b)) {
            pairs.push(PointPair { a, b });
        }
    }
    pairs
}

/// Point `p` rotated into `bin`, rounded as the module doc says.
pub fn rotate(p: [i32; 2], bin: u32) -> [i32; 2] {
    let theta = std::f64::consts::TAU * (bin % ANGLE_BINS) as f64 / ANGLE_BINS as f64;
    let (sin, cos) = theta.sin_cos();
    let (x, y) = (p[0] as f64, p[1] as f64);
    [
        (x * cos - y * sin).round() as i32,
        (x * sin + y * cos).round() as i32,
    ]
}

/// Pack two offsets (each coordinate in −128..=127) into one word, as the shader unpacks them.
pub fn pack(a: [i32; 2], b: [i32; 2]) -> u32 {
    let byte = |v: i32| (v as i8 as u8) as u32;
    byte(a[0]) | byte(a[1]) << 8 | byte(b[0]) << 16 | byte(b[1]) << 24
}

/// Inverse of [`pack`]: (ax, ay, bx, by).
pub fn unpack(word: u32) -> [i32; 4] {
    [
        (word as u8) as i8 as i32,
        ((word >> 8) as u8) as i8 as i32,
        ((word >> 16) as u8) as i8 as i32,
        ((word >> 24) as u8) as i8 as i32,
    ]
}

/// A point of the disk drawn from the Gaussian-like law, redrawn until it lies in the disk.
fn gaussian_point(rng: &mut SplitMix64) -> [i32; 2] {
    // Sum of 4 U(0,1) has variance 1/3: centre it, scale to unit variance, then to σ.
    let sigma = 31.0 / 5.0;
    let scale = sigma * 3f64.sqrt();
    let r2 = PATTERN_RADIUS * PATTERN_RADIUS;
    loop {
        let mut coordinate = || {
            let s: f64 = (0..4).map(|_| rng.next_f64()).sum();
            ((s - 2.0) * scale).round() as i32
        };
        let p = [coordinate(), coordinate()];
        if p[0] * p[0] + p[1] * p[1] <= r2 {
            return p;
        }
    }
}

/// Smoothed pyramids with oriented keypoints on which to learn a pattern.
#[derive(Clone, Copy, Debug)]
pub struct TrainingImage<'a> {
    /// The smoothed pyramid (one byte per pixel, packed as `layout` says).
    pub smooth: &'a [u8],
    /// The layout of `smooth`.
    pub layout: &'a super::PyramidLayout,
    /// Keypoints with `angle_bin` set (by [`super::orientation::cpu_orientation`]).
    pub keypoints: &'a [super::Keypoint],
}

/// How a pattern is learned (ORB's greedy selection, Rublee et al. 2011, §4.3).
#[derive(Clone, Debug, PartialEq)]
#[non_exhaustive]
pub struct LearningConfig {
    /// Seeded candidate tests to choose from.
    pub candidates: usize,
    /// Seed of the candidate tests.
    pub seed: u64,
    /// Starting bound on |correlation| with every test already chosen.
    pub max_correlation: f64,
    /// Raise of the bound when a sweep ends with fewer than 256 tests.
    pub correlation_step: f64,
}

impl Default for LearningConfig {
    fn default() -> Self {
        Self {
            candidates: 2048,
            seed: DEFAULT_PATTERN_SEED,
            max_correlation: 0.2,
            correlation_step: 0.05,
        }
    }
}

impl SamplingPattern {
    /// ORB's learning, deterministically: evaluate every candidate test (steered by each
    /// keypoint's bin) on the training keypoints, order the tests by |mean − ½| (candidate index
    /// on ties), and keep a test when its |correlation| with every test kept so far is below the
    /// bound; if fewer than 256 are kept, raise the bound and sweep again. Errors when the
    /// training set is empty or the layout does not fit.
    pub fn learn(config: &LearningConfig, training: &[TrainingImage]) -> crate::Result<Self> {
        let candidates = candidate_pairs(config.seed, config.candidates.max(PATTERN_TESTS));
        let responses = Responses::evaluate(&candidates, training)?;
        let mut order: Vec<usize> = (0..candidates.len()).collect();
        order.sort_by_key(|&c| (responses.imbalance(c), c));
        let correlation = |a: usize, b: usize| responses.correlation(a, b);
        let mut bound = config.max_correlation;
        loop {
            let mut chosen: Vec<usize> = Vec::with_capacity(PATTERN_TESTS);
            for &c in &order {
                if chosen.iter().all(|&s| correlation(c, s).abs() < bound) {
                    chosen.push(c);
                    if chosen.len() == PATTERN_TESTS {
                        let pairs = chosen.iter().map(|&c| candidates[c]).collect();
                        return Ok(Self { pairs });
                    }
                }
            }
            if bound > 1.0 {
                // Only constant tests are left: fill up in order (cannot happen with ≥ 256
                // informative candidates, kept for totality).
                let pairs = order
                    .iter()
                    .take(PATTERN_TESTS)
                    .map(|&c| candidates[c])
                    .collect();
                return Ok(Self { pairs });
            }
            bound += config.correlation_step.max(1e-3);
        }
    }

    /// How balanced and decorrelated this pattern's tests are on `training`.
    pub fn statistics(&self, training: &[TrainingImage]) -> crate::Result<PatternStatistics> {
        let r = Responses::evaluate(&self.pairs, training)?;
        let m = self.pairs.len();
        let mean_abs_bias = (0..m)
            .map(|c| (r.ones[c] as f64 / r.n as f64 - 0.5).abs())
            .sum::<f64>()
            / m as f64;
        let mut sum = 0.0;
        for a in 0..m {
            for b in a + 1..m {
                sum += r.correlation(a, b).abs();
            }
        }
        Ok(PatternStatistics {
            mean_abs_bias,
            mean_abs_correlation: sum / (m * (m - 1) / 2).max(1) as f64,
        })
    }
}

/// Quality figures of a pattern on a training set.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PatternStatistics {
    /// Mean over tests of |P(bit = 1) − ½| (0 is ideal).
    pub mean_abs_bias: f64,
    /// Mean over pairs of tests of |correlation| (0 is ideal).
    pub mean_abs_correlation: f64,
}

/// The outcome of every test on every training keypoint, as bit sets.
struct Responses {
    /// `bits[c]`: bit k set when test c is true on training keypoint k.
    bits: Vec<Vec<u64>>,
    ones: Vec<u32>,
    n: usize,
}

impl Responses {
    fn evaluate(tests: &[PointPair], training: &[TrainingImage]) -> crate::Result<Self> {
        use super::orientation::LevelImage;
        let n: usize = training.iter().map(|t| t.keypoints.len()).sum();
        if n < 2 {
            return Err(crate::Error::InvalidInput(
                "pattern learning needs at least 2 training keypoints".into(),
            ));
        }
        let mut bits = vec![vec![0u64; n.div_ceil(64)]; tests.len()];
        let rotated: Vec<Vec<[i32; 4]>> = (0..ANGLE_BINS)
            .map(|bin| {
                tests
                    .iter()
                    .map(|p| {
                        let (a, b) = (rotate(p.a, bin), rotate(p.b, bin));
                        [a[0], a[1], b[0], b[1]]
                    })
                    .collect()
            })
            .collect();
        let mut k = 0;
        for t in training {
            for kp in t.keypoints {
                let image = LevelImage::for_keypoint(t.smooth, t.layout, kp)?;
                let (cx, cy) = image.centre(kp);
                let steered = &rotated[(kp.angle_bin % ANGLE_BINS) as usize];
                for (c, o) in steered.iter().enumerate() {
                    if image.at(cx + o[0], cy + o[1]) < image.at(cx + o[2], cy + o[3]) {
                        bits[c][k / 64] |= 1 << (k % 64);
                    }
                }
                k += 1;
            }
        }
        let ones = bits
            .iter()
            .map(|r| r.iter().map(|w| w.count_ones()).sum())
            .collect();
        Ok(Self { bits, ones, n })
    }

    /// |2·ones − n|: distance from a balanced test, in integers (exact ordering).
    fn imbalance(&self, c: usize) -> u64 {
        (2 * self.ones[c] as i64 - self.n as i64).unsigned_abs()
    }

    /// Pearson correlation of two tests over the training keypoints.
    fn correlation(&self, a: usize, b: usize) -> f64 {
        let both: u32 = self.bits[a]
            .iter()
            .zip(&self.bits[b])
            .map(|(x, y)| (x & y).count_ones())
            .sum();
        let nf = self.n as f64;
        let (pa, pb, pab) = (
            self.ones[a] as f64 / nf,
            self.ones[b] as f64 / nf,
            both as f64 / nf,
        );
        let var = pa * (1.0 - pa) * pb * (1.0 - pb);
        if var <= 0.0 {
            1.0 // a constant test carries no information: treat it as fully correlated.
        } else {
            (pab - pa * pb) / var.sqrt()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn splitmix_matches_reference_values() {
        // First outputs for seed 0 from the reference C implementation (Vigna).
        let mut rng = SplitMix64::new(0);
        assert_eq!(rng.next_u64(), 0xE220_A839_7B1D_CDAF);
        assert_eq!(rng.next_u64(), 0x6E78_9E6A_A1B9_65F4);
    }

    #[test]
    fn pattern_is_deterministic_and_stays_in_the_disk_when_rotated() {
        let p = SamplingPattern::default();
        assert_eq!(p, SamplingPattern::generate(DEFAULT_PATTERN_SEED));
        assert_ne!(p, SamplingPattern::generate(DEFAULT_PATTERN_SEED + 1));
        let table = p.rotated_table();
        assert_eq!(table.len(), ANGLE_BINS as usize * PATTERN_TESTS);
        for (i, &w) in table.iter().enumerate() {
            let [ax, ay, bx, by] = unpack(w);
            for v in [ax, ay, bx, by] {
                assert!(v.abs() <= PATTERN_RADIUS, "entry {i}: {v}");
            }
        }
        // Bin 0 is the identity.
        for (i, pair) in p.pairs.iter().enumerate() {
            assert_eq!(
                unpack(table[i]),
                [pair.a[0], pair.a[1], pair.b[0], pair.b[1]]
            );
        }
        // A quarter turn is exact: (x, y) → (−y, x).
        let quarter = (ANGLE_BINS / 4) as usize * PATTERN_TESTS;
        for (i, pair) in p.pairs.iter().enumerate() {
            let expected = [-pair.a[1], pair.a[0], -pair.b[1], pair.b[0]];
            assert_eq!(unpack(table[quarter + i]), expected);
        }
    }

    #[test]
    fn pattern_spread_is_close_to_sigma() {
        let p = SamplingPattern::default();
        let n = (2 * p.pairs.len()) as f64;
        let var: f64 = p
            .pairs
            .iter()
            .flat_map(|q| [q.a, q.b])
            .map(|a| (a[0] * a[0] + a[1] * a[1]) as f64)
            .sum::<f64>()
            / (2.0 * n);
        // σ = 6.2 before clipping to the disk (which trims the tails a little).
        assert!((4.5..7.0).contains(&var.sqrt()), "σ ≈ {}", var.sqrt());
    }
}
