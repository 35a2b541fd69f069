//! Hypothesis scoring for RANSAC: the [`HypothesisScorer`] trait, the data it scores against
//! ([`PreparedCorrespondences`]) and the CPU implementation ([`CpuScorer`]).
//!
//! # Exact semantics (the GPU scorer in `vision` must reproduce them bit for bit)
//!
//! **Data.** [`PreparedCorrespondences::new`] computes the centre of each image's points in
//! f64 (the coordinate-wise median, `normalize::median_point`: a wild point cannot move it
//! and cost the other points their f32 precision), subtracts it, and rounds the centred
//! coordinates to f32 (`as f32`, round to nearest).
//! Correspondence j is the f32 quadruple `(xc, yc, xd, yd)` = `points[j]`.
//!
//! **Models.** A pixel-space model M (f64) becomes a centred-coordinate model by one shared host
//! function, [`PreparedCorrespondences::centred_model`]: with Tc, Td the translations by the
//! centres, F' = Tdᵀ·F·Tc and H' = Td⁻¹·H·Tc, divided by their Frobenius norm (sign kept),
//! then each entry rounded to f32, row-major `m[0..9]`.
//!
//! **Threshold.** `t2 = (threshold_px * threshold_px) as f32` (the product in f64).
//!
//! **Per correspondence**, every operation an f32 operation evaluated in exactly this order, no
//! fused multiply-add, no division:
//!
//! Fundamental:
//! ```text
//! l0 = (m0*xc + m1*yc) + m2        l1 = (m3*xc + m4*yc) + m5      l2 = (m6*xc + m7*yc) + m8
//! n0 = (m0*xd + m3*yd) + m6        n1 = (m1*xd + m4*yd) + m7
//! e  = (xd*l0 + yd*l1) + l2
//! e2 = e*e                         g  = ((l0*l0 + l1*l1) + n0*n0) + n1*n1
//! inlier  ⇔  g > 0  and  e2 <= t2*g          (Sampson distance² = e2/g ≤ t²)
//! ```
//! Homography (transfer error in the desired image, w compared instead of divided):
//! ```text
//! u = (m0*xc + m1*yc) + m2         v = (m3*xc + m4*yc) + m5       w = (m6*xc + m7*yc) + m8
//! du = u - xd*w                    dv = v - yd*w
//! e2 = du*du + dv*dv               g  = w*w
//! inlier  ⇔  w > 0  and  e2 <= t2*g          (‖x_d − π(H x_c)‖² ≤ t²)
//! ```
//! Here `a*b + c*d` means `(a*b) + (c*d)`, each product rounded first. A NaN anywhere makes the
//! comparisons false: the point is an outlier.
//!
//! **Cost** (MSAC, quantised to 0..=256): with `tg = t2*g`,
//! ```text
//! outlier: cost = 256
//! inlier:  cost = q = #{ k in 1..=255 : (k as f32 * 0.00390625) * tg <= e2 }
//! ```
//! `k/256` is exact in f32 and the product is correctly rounded, so the predicate is monotone
//! in k and q is also the largest such k (or 0): an 8-step binary search
//! (k = 0; for b in 128, 64, …, 1: if k+b ≤ 255 and ((k+b)/256)·tg ≤ e2 then k += b) gives it.
//! So q ≈ ⌊256·d²/t²⌋ for inliers: a truncated quadratic in the distance.
//!
//! **Per hypothesis**: `cost` = Σ cost over correspondences (u64 here; ≤ 256·M fits u32 for
//! M < 2²⁴ correspondences), `inliers` = the count of inliers. Lower cost is better; the
//! driver breaks ties by the lowest hypothesis index. Hypotheses are independent, so threads or
//! dispatch shapes cannot change a score.
//!
//! **Early rejection** ([`EarlyRejection`], Wald's SPRT as in Chum & Matas 2008, in integer
//! form). The correspondences are split into blocks of [`REJECTION_BLOCK`] in prepared order
//! (which [`PreparedCorrespondences::new`] shuffles with a fixed seed, so input order cannot
//! line up outliers); after full block k a hypothesis with fewer inliers among the points so far
//! than `min_inliers[k]` is rejected: cost [`REJECTED`], `inliers` the count so far, `checked`
//! the points so far. Decisions depend only on integer inlier counts, so every scorer takes the
//! same ones; a scorer may evaluate more points than a rejected hypothesis needed (the GPU does
//! all and reports per-block counts, [`HypothesisScorer::score_with_block_counts`]).

use std::sync::atomic::{AtomicU64, Ordering};

use nalgebra::Matrix3;
use rayon::prelude::*;

use super::normalize::median_point;
use super::rng::CounterRng;
use super::validate::{check_finite, check_same_length};
use crate::{Error, Result};

/// Which model a batch of hypotheses holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ModelKind {
    /// `x_desiredᵀ F x_current = 0`, scored by the Sampson distance.
    Fundamental,
    /// `x_desired ∝ H x_current`, scored by the transfer error in the desired image.
    Homography,
}

impl ModelKind {
    /// Correspondences in a minimal sample.
    pub fn sample_size(self) -> usize {
        match self {
            ModelKind::Fundamental => 7,
            ModelKind::Homography => 4,
        }
    }

    /// Correspondences the final least-squares refit needs.
    pub fn min_correspondences(self) -> usize {
        match self {
            ModelKind::Fundamental => 8,
            ModelKind::Homography => 4,
        }
    }

    /// Lower-case name (`fundamental`, `homography`), as serialised.
    pub fn as_str(self) -> &'static str {
        match self {
            ModelKind::Fundamental => "fundamental",
            ModelKind::Homography => "homography",
        }
    }
}

/// Score of one hypothesis: quantised MSAC cost (lower is better) and inlier count.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct HypothesisScore {
    /// Quantised MSAC cost summed over the checked correspondences: 0..=256 each (see the module
    /// docs); lower is better, [`REJECTED`] when the early test rejected it.
    pub cost: u64,
    /// Inliers among the checked correspondences.
    pub inliers: u32,
    /// Correspondences the figures cover: all of them, or as far as an early stop went.
    pub checked: u32,
}

/// Cost of a hypothesis the early-rejection test rejected.
pub const REJECTED: u64 = u64::MAX;

/// Correspondences per block of the early-rejection test.
pub const REJECTION_BLOCK: usize = 32;

/// The early-rejection test of the module docs: entry k is the fewest inliers among the first
/// `(k + 1) · REJECTION_BLOCK` prepared correspondences that keep a hypothesis. Empty: no test.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct EarlyRejection {
    /// Entry k: the fewest inliers among the first `(k + 1) · REJECTION_BLOCK` correspondences that
    /// keep a hypothesis.
    pub min_inliers: Vec<u32>,
}

impl EarlyRejection {
    /// No test: every hypothesis is scored in full.
    pub fn none() -> Self {
        Self::default()
    }

    /// Wald's SPRT between "good model" (a point is an inlier with probability `epsilon`) and
    /// "bad model" (probability `delta`), rejecting once the likelihood ratio exceeds `a`:
    /// with i inliers among j points, reject iff i·ln(δ/ε) + (j − i)·ln((1 − δ)/(1 − ε)) > ln a.
    /// Empty (no test) unless 0 < δ < ε < 1 and a > 1.
    pub fn sprt(epsilon: f64, delta: f64, a: f64, points: usize) -> Self {
        if !(delta > 0.0 && delta < epsilon && epsilon < 1.0 && a > 1.0) {
            return Self::none();
        }
        let lo = (delta / epsilon).ln();
        let hi = ((1.0 - delta) / (1.0 - epsilon)).ln();
        let ln_a = a.ln();
        let min_inliers = (1..=points / REJECTION_BLOCK)
            .map(|k| {
                let j = (k * REJECTION_BLOCK) as f64;
                let x = (j * hi - ln_a) / (hi - lo);
                x.ceil().clamp(0.0, j) as u32
            })
            .collect();
        Self { min_inliers }
    }

    /// True when the test rejects nothing (every entry zero, or none).
    pub fn is_none(&self) -> bool {
        self.min_inliers.iter().all(|&m| m == 0)
    }

    /// [`apply`](Self::apply) to every score of a batch, with the counts laid out as
    /// [`HypothesisScorer::score_with_block_counts`] returns them.
    pub fn apply_all(&self, scores: Vec<HypothesisScore>, counts: &[u32]) -> Vec<HypothesisScore> {
        let blocks = counts.len() / scores.len().max(1);
        scores
            .into_iter()
            .enumerate()
            .map(|(i, s)| self.apply(s, &counts[i * blocks..(i + 1) * blocks]))
            .collect()
    }

    /// The test applied to a full score and its per-block inlier counts (`counts[k]`: inliers
    /// in block k): what a scorer that stops at the rejection reports.
    pub fn apply(&self, score: HypothesisScore, counts: &[u32]) -> HypothesisScore {
        let mut so_far = 0u32;
        for (k, (&c, &need)) in counts.iter().zip(&self.min_inliers).enumerate() {
            so_far += c;
            if so_far < need {
                return HypothesisScore {
                    cost: REJECTED,
                    inliers: so_far,
                    checked: ((k + 1) * REJECTION_BLOCK) as u32,
                };
            }
        }
        score
    }
}

/// The outlier cost Q of the quantised MSAC score.
pub const OUTLIER_COST: u32 = 256;

/// Scores hypotheses against the correspondences of one fit. Implementations: [`CpuScorer`]
/// here, the GPU scorer in `vision`; both follow the semantics in this module's docs exactly.
pub trait HypothesisScorer {
    /// Upload/keep the correspondences; called once per fit.
    fn set_correspondences(&mut self, prepared: &PreparedCorrespondences) -> Result<()>;
    /// Score each model against every correspondence; same order as `models`.
    fn score(
        &mut self,
        kind: ModelKind,
        models: &[[f32; 9]],
        threshold_px: f64,
    ) -> Result<Vec<HypothesisScore>>;
    /// Short name of the scorer (e.g. for `TwoView::scorer` and reports).
    fn name(&self) -> &'static str;

    /// Whether the driver should hand over many samples' hypotheses per call
    /// (`RansacConfig::batch_size`, scored exactly) instead of one selection block at a time
    /// (scored with [`score_selecting`](Self::score_selecting)). True for a GPU, where a call has a
    /// fixed cost and parallel width is free; the selection is the same either way.
    fn prefers_large_batches(&self) -> bool {
        false
    }

    /// Like [`score`](Self::score), for selecting the best of `models`. A model the
    /// `rejection` test rejects is reported as the module docs say. Otherwise a model whose
    /// cost is at least `bound`, or strictly above the cost of another model of the same call,
    /// may be reported with any cost that is still ≥ `bound`, respectively strictly above that
    /// other model's cost (and any inlier count), but only once the rejection test has no
    /// entries left for it. The lowest cost, with ties to the lowest index, is then the same
    /// model as with `score` and the test, reported exactly when it is below `bound`. Lets the
    /// CPU stop summing hopeless hypotheses early.
    fn score_selecting(
        &mut self,
        kind: ModelKind,
        models: &[[f32; 9]],
        threshold_px: f64,
        bound: u64,
        rejection: &EarlyRejection,
    ) -> Result<Vec<HypothesisScore>>;

    /// Exact scores and, per model, the inlier count of each full block of [`REJECTION_BLOCK`]
    /// correspondences (`counts[i · (n / REJECTION_BLOCK) + k]`), so that the caller can apply
    /// a test chosen later ([`EarlyRejection::apply`]). Needed by scorers that
    /// [prefer large batches](Self::prefers_large_batches).
    fn score_with_block_counts(
        &mut self,
        kind: ModelKind,
        models: &[[f32; 9]],
        threshold_px: f64,
    ) -> Result<(Vec<HypothesisScore>, Vec<u32>)> {
        let _ = (kind, models, threshold_px);
        Err(Error::InvalidInput(format!(
            "scorer {} gives no per-block inlier counts",
            self.name()
        )))
    }
}

/// Seed of the fixed shuffle of the prepared correspondences.
const SHUFFLE_SEED: u64 = 0x5eed_5c0e;

/// Correspondences in centred f32 coordinates, as every scorer sees them.
#[derive(Debug, Clone, PartialEq)]
pub struct PreparedCorrespondences {
    /// Centre (coordinate-wise median) of the current points (pixels, f64).
    pub centroid_current: [f64; 2],
    /// Centre (coordinate-wise median) of the desired points (pixels, f64).
    pub centroid_desired: [f64; 2],
    /// `(xc, yc, xd, yd)` per correspondence, centred, f32, in a fixed shuffled order: one
    /// `vec4<f32>` each on the GPU.
    pub points: Vec<[f32; 4]>,
}

impl PreparedCorrespondences {
    /// Centres and rounds the points. Lengths must match and coordinates be finite.
    pub fn new(current: &[[f64; 2]], desired: &[[f64; 2]]) -> Result<Self> {
        check_same_length(current, desired)?;
        check_finite(current, desired)?;
        let cc = median_point(current).unwrap_or([0.0; 2]);
        let cd = median_point(desired).unwrap_or([0.0; 2]);
        let mut points: Vec<[f32; 4]> = current
            .iter()
            .zip(desired)
            .map(|(c, d)| {
                [
                    (c[0] - cc[0]) as f32,
                    (c[1] - cc[1]) as f32,
                    (d[0] - cd[0]) as f32,
                    (d[1] - cd[1]) as f32,
                ]
            })
            .collect();
        // A fixed shuffle (Fisher–Yates): the early-rejection test reads the points in this
        // order, and input sorted by quality or with outliers grouped must not bias it. Sums
        // do not depend on the order.
        let mut rng = CounterRng::new(SHUFFLE_SEED, points.len() as u64);
        for i in (1..points.len()).rev() {
            let j = rng.below(i + 1);
            points.swap(i, j);
        }
        Ok(Self {
            centroid_current: cc,
            centroid_desired: cd,
            points,
        })
    }

    /// Number of correspondences.
    pub fn len(&self) -> usize {
        self.points.len()
    }

    /// True when there are no correspondences.
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    /// The model in centred coordinates, unit Frobenius norm, rounded to f32, row-major.
    /// A zero or non-finite model maps to all zeros (which every point scores as an outlier:
    /// g = 0 for F, w = 0 for H).
    pub fn centred_model(&self, kind: ModelKind, model: &Matrix3<f64>) -> [f32; 9] {
        let tc = Matrix3::new(
            1.0,
            0.0,
            self.centroid_current[0],
            0.0,
            1.0,
            self.centroid_current[1],
            0.0,
            0.0,
            1.0,
        );
        let m = match kind {
            ModelKind::Fundamental => {
                let td = Matrix3::new(
                    1.0,
                    0.0,
                    self.centroid_desired[0],
                    0.0,
                    1.0,
                    self.centroid_desired[1],
                    0.0,
                    0.0,
                    1.0,
                );
                td.transpose() * model * tc
            }
            ModelKind::Homography => {
                let td_inv = Matrix3::new(
                    1.0,
                    0.0,
                    -self.centroid_desired[0],
                    0.0,
                    1.0,
                    -self.centroid_desired[1],
                    0.0,
                    0.0,
                    1.0,
                );
                td_inv * model * tc
            }
        };
        let n = m.norm();
        let mut out = [0.0f32; 9];
        if n > 0.0 && n.is_finite() {
            for r in 0..3 {
                for c in 0..3 {
                    out[3 * r + c] = (m[(r, c)] / n) as f32;
                }
            }
        }
        out
    }
}

/// `t2` of the module docs.
#[inline]
pub fn threshold_sq_f32(threshold_px: f64) -> f32 {
    (threshold_px * threshold_px) as f32
}

/// The quantised inlier cost q for an inlier with `e2 <= tg` (module docs).
#[inline(always)]
pub fn quantised_inlier_cost(e2: f32, tg: f32) -> u32 {
    let mut k = 0u32;
    let mut bit = 128u32;
    while bit > 0 {
        let c = k + bit;
        if c <= 255 && (c as f32 * 0.003_906_25) * tg <= e2 {
            k = c;
        }
        bit >>= 1;
    }
    k
}

/// (e2, g, valid) for one correspondence under a fundamental matrix, in the documented order.
#[inline(always)]
fn fundamental_terms(m: &[f32; 9], xc: f32, yc: f32, xd: f32, yd: f32) -> (f32, f32, bool) {
    let l0 = (m[0] * xc + m[1] * yc) + m[2];
    let l1 = (m[3] * xc + m[4] * yc) + m[5];
    let l2 = (m[6] * xc + m[7] * yc) + m[8];
    let n0 = (m[0] * xd + m[3] * yd) + m[6];
    let n1 = (m[1] * xd + m[4] * yd) + m[7];
    let e = (xd * l0 + yd * l1) + l2;
    let g = ((l0 * l0 + l1 * l1) + n0 * n0) + n1 * n1;
    (e * e, g, g > 0.0)
}

/// (e2, g, valid) for one correspondence under a homography, in the documented order.
#[inline(always)]
fn homography_terms(m: &[f32; 9], xc: f32, yc: f32, xd: f32, yd: f32) -> (f32, f32, bool) {
    let u = (m[0] * xc + m[1] * yc) + m[2];
    let v = (m[3] * xc + m[4] * yc) + m[5];
    let w = (m[6] * xc + m[7] * yc) + m[8];
    let du = u - xd * w;
    let dv = v - yd * w;
    (du * du + dv * dv, w * w, w > 0.0)
}

/// Cost (0..=256) and inlier flag of one correspondence: the reference for every scorer.
#[inline(always)]
pub fn point_cost(kind: ModelKind, m: &[f32; 9], p: [f32; 4], t2: f32) -> (u32, bool) {
    let (e2, g, valid) = match kind {
        ModelKind::Fundamental => fundamental_terms(m, p[0], p[1], p[2], p[3]),
        ModelKind::Homography => homography_terms(m, p[0], p[1], p[2], p[3]),
    };
    let tg = t2 * g;
    let inlier = valid && e2 <= tg;
    if inlier {
        (quantised_inlier_cost(e2, tg), true)
    } else {
        (OUTLIER_COST, false)
    }
}

/// When a hypothesis stops (see [`HypothesisScorer::score_selecting`]): rejected by the test
/// `rejection` after a full block; once the test has no entries left, at a partial cost ≥
/// `external` or strictly above the lowest complete cost of the call so far. Costs only grow,
/// so a stopped hypothesis can never be the selected one; which ones stop on the cost depends
/// on thread timing, the selection does not.
struct Bound<'a> {
    external: u64,
    running: Option<AtomicU64>,
    rejection: &'a [u32],
}

impl Bound<'_> {
    fn exact() -> Self {
        Self {
            external: u64::MAX,
            running: None,
            rejection: &[],
        }
    }

    fn selecting(external: u64, rejection: &[u32]) -> Bound<'_> {
        Bound {
            external,
            running: Some(AtomicU64::new(u64::MAX)),
            rejection,
        }
    }

    /// After `blocks` full blocks with `inliers` so far: rejected by the test?
    #[inline]
    fn rejects(&self, blocks: usize, inliers: u32) -> bool {
        self.rejection
            .get(blocks - 1)
            .is_some_and(|&need| inliers < need)
    }

    #[inline]
    fn hopeless(&self, blocks: usize, partial: u64) -> bool {
        blocks >= self.rejection.len()
            && (partial >= self.external
                || self
                    .running
                    .as_ref()
                    .is_some_and(|r| partial > r.load(Ordering::Relaxed)))
    }

    #[inline]
    fn completed(&self, cost: u64) {
        if let Some(r) = &self.running {
            r.fetch_min(cost, Ordering::Relaxed);
        }
    }
}

/// The CPU scorer: points kept in structure-of-arrays form, rayon over hypotheses.
#[derive(Debug, Default, Clone)]
pub struct CpuScorer {
    xc: Vec<f32>,
    yc: Vec<f32>,
    xd: Vec<f32>,
    yd: Vec<f32>,
}

impl CpuScorer {
    /// A scorer with no correspondences set yet.
    pub fn new() -> Self {
        Self::default()
    }

    fn score_all(
        &self,
        kind: ModelKind,
        models: &[[f32; 9]],
        threshold_px: f64,
        bound: &Bound,
    ) -> Result<Vec<HypothesisScore>> {
        if !(threshold_px.is_finite() && threshold_px > 0.0) {
            return Err(Error::InvalidConfig(format!(
                "threshold must be positive and finite, got {threshold_px}"
            )));
        }
        let t2 = threshold_sq_f32(threshold_px);
        // Parallel only when there is enough work to pay for the fork.
        // (A one-thread pool would only add a hand-over to its worker and back.)
        if models.len() > 1
            && models.len() * self.xc.len() >= 16_384
            && rayon::current_num_threads() > 1
        {
            Ok(models
                .par_iter()
                .map(|m| self.score_one(kind, m, t2, bound))
                .collect())
        } else {
            Ok(models
                .iter()
                .map(|m| self.score_one(kind, m, t2, bound))
                .collect())
        }
    }

    fn score_one(&self, kind: ModelKind, m: &[f32; 9], t2: f32, bound: &Bound) -> HypothesisScore {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2 (checked just above).
            return unsafe { self.score_one_avx2(kind, m, t2, bound) };
        }
        self.score_one_portable(kind, m, t2, bound)
    }

    fn score_one_portable(
        &self,
        kind: ModelKind,
        m: &[f32; 9],
        t2: f32,
        bound: &Bound,
    ) -> HypothesisScore {
        match kind {
            ModelKind::Fundamental => self.score_with(m, t2, bound, fundamental_terms),
            ModelKind::Homography => self.score_with(m, t2, bound, homography_terms),
        }
    }

    /// The same loop compiled for 8-wide AVX2 vectors. Bit-identical to the portable one: Rust
    /// never fuses a multiply and an add (no FMA contraction), whatever the target features.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn score_one_avx2(
        &self,
        kind: ModelKind,
        m: &[f32; 9],
        t2: f32,
        bound: &Bound,
    ) -> HypothesisScore {
        match kind {
            ModelKind::Fundamental => self.score_with(m, t2, bound, fundamental_terms),
            ModelKind::Homography => self.score_with(m, t2, bound, homography_terms),
        }
    }

    /// The scoring loop, written lane-wise over fixed chunks with no branches so that LLVM
    /// vectorises it; same per-point results as [`point_cost`].
    #[inline(always)]
    fn score_with(
        &self,
        m: &[f32; 9],
        t2: f32,
        bound: &Bound,
        terms: impl Fn(&[f32; 9], f32, f32, f32, f32) -> (f32, f32, bool),
    ) -> HypothesisScore {
        const LANES: usize = 16;
        let n = self.xc.len();
        let full = n - n % LANES;
        let mut cost = [0u32; LANES];
        let mut inliers = [0u32; LANES];
        let mut total_cost = 0u64;
        let mut total_inliers = 0u32;
        let mut start = 0;
        while start < full {
            let xc: &[f32; LANES] = self.xc[start..start + LANES]
                .try_into()
                .unwrap_or(&[0.0; LANES]);
            let yc: &[f32; LANES] = self.yc[start..start + LANES]
                .try_into()
                .unwrap_or(&[0.0; LANES]);
            let xd: &[f32; LANES] = self.xd[start..start + LANES]
                .try_into()
                .unwrap_or(&[0.0; LANES]);
            let yd: &[f32; LANES] = self.yd[start..start + LANES]
                .try_into()
                .unwrap_or(&[0.0; LANES]);
            for l in 0..LANES {
                let (e2, g, valid) = terms(m, xc[l], yc[l], xd[l], yd[l]);
                let tg = t2 * g;
                let inl = valid & (e2 <= tg);
                let q = quantised_inlier_cost_fast(e2, tg);
                cost[l] += if inl { q } else { OUTLIER_COST };
                inliers[l] += inl as u32;
            }
            start += LANES;
            // After every full block: flush the lane sums (they stay far below u32 overflow),
            // apply the rejection test, and stop once the partial cost shows the model cannot
            // be selected (costs only grow).
            if start.is_multiple_of(REJECTION_BLOCK) {
                total_cost += cost.iter().map(|&c| c as u64).sum::<u64>();
                total_inliers += inliers.iter().sum::<u32>();
                cost = [0; LANES];
                inliers = [0; LANES];
                let blocks = start / REJECTION_BLOCK;
                if bound.rejects(blocks, total_inliers) {
                    return HypothesisScore {
                        cost: REJECTED,
                        inliers: total_inliers,
                        checked: start as u32,
                    };
                }
                if bound.hopeless(blocks, total_cost) {
                    return HypothesisScore {
                        cost: total_cost,
                        inliers: total_inliers,
                        checked: start as u32,
                    };
                }
            }
        }
        for i in full..n {
            let (e2, g, valid) = terms(m, self.xc[i], self.yc[i], self.xd[i], self.yd[i]);
            let tg = t2 * g;
            let inl = valid & (e2 <= tg);
            total_cost += if inl {
                quantised_inlier_cost(e2, tg)
            } else {
                OUTLIER_COST
            } as u64;
            total_inliers += inl as u32;
        }
        total_cost += cost.iter().map(|&c| c as u64).sum::<u64>();
        total_inliers += inliers.iter().sum::<u32>();
        bound.completed(total_cost);
        HypothesisScore {
            cost: total_cost,
            inliers: total_inliers,
            checked: n as u32,
        }
    }
}

/// [`quantised_inlier_cost`] by an estimate and one correction step each way: the estimate
/// ⌊256·e2/tg⌋ (a division, which is fine on the CPU) is within one of the count, and the
/// exact predicate decides the last step, so the result is identical. Branch-free.
#[inline(always)]
pub fn quantised_inlier_cost_fast(e2: f32, tg: f32) -> u32 {
    let est = (e2 * 256.0 / tg).clamp(0.0, 255.0);
    // NaN (0/0) casts to 0; the caller treats such points as outliers. i32 casts are the
    // native vector conversion.
    let mut k = est as i32;
    let pred = |k: i32| (k as f32 * 0.003_906_25) * tg <= e2;
    k += ((k < 255) & pred(k + 1)) as i32;
    k -= ((k > 0) & !pred(k)) as i32;
    k as u32
}

impl HypothesisScorer for CpuScorer {
    fn set_correspondences(&mut self, prepared: &PreparedCorrespondences) -> Result<()> {
        self.xc = prepared.points.iter().map(|p| p[0]).collect();
        self.yc = prepared.points.iter().map(|p| p[1]).collect();
        self.xd = prepared.points.iter().map(|p| p[2]).collect();
        self.yd = prepared.points.iter().map(|p| p[3]).collect();
        Ok(())
    }

    fn score(
        &mut self,
        kind: ModelKind,
        models: &[[f32; 9]],
        threshold_px: f64,
    ) -> Result<Vec<HypothesisScore>> {
        self.score_all(kind, models, threshold_px, &Bound::exact())
    }

    fn score_selecting(
        &mut self,
        kind: ModelKind,
        models: &[[f32; 9]],
        threshold_px: f64,
        bound: u64,
        rejection: &EarlyRejection,
    ) -> Result<Vec<HypothesisScore>> {
        let bound = Bound::selecting(bound, &rejection.min_inliers);
        self.score_all(kind, models, threshold_px, &bound)
    }

    fn score_with_block_counts(
        &mut self,
        kind: ModelKind,
        models: &[[f32; 9]],
        threshold_px: f64,
    ) -> Result<(Vec<HypothesisScore>, Vec<u32>)> {
        let scores = self.score(kind, models, threshold_px)?;
        let t2 = threshold_sq_f32(threshold_px);
        let blocks = self.xc.len() / REJECTION_BLOCK;
        let mut counts = Vec::with_capacity(models.len() * blocks);
        for m in models {
            for k in 0..blocks {
                let count = (k * REJECTION_BLOCK..(k + 1) * REJECTION_BLOCK)
                    .filter(|&i| {
                        let p = [self.xc[i], self.yc[i], self.xd[i], self.yd[i]];
                        point_cost(kind, m, p, t2).1
                    })
                    .count();
                counts.push(count as u32);
            }
        }
        Ok((scores, counts))
    }

    fn name(&self) -> &'static str {
        "cpu"
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantisation_is_the_count_of_the_monotone_predicate() {
        for &(e2, tg) in &[
            (0.0f32, 1.0f32),
            (0.5, 1.0),
            (0.999, 1.0),
            (1.0, 1.0),
            (3.3e-7, 1e-6),
        ] {
            let brute = (1..=255u32)
                .filter(|&k| (k as f32 * 0.003_906_25) * tg <= e2)
                .count() as u32;
            assert_eq!(quantised_inlier_cost(e2, tg), brute, "{e2} {tg}");
        }
        assert_eq!(quantised_inlier_cost(0.5, 1.0), 128);
        let mut rng = crate::geometry::rng::CounterRng::new(4, 4);
        for _ in 0..200_000 {
            let tg = (rng.unit_f64() * 10.0).exp2() as f32 * 1e-3;
            let e2 = (rng.unit_f64() * 1.05) as f32 * tg;
            let e2 = if rng.below(8) == 0 {
                (e2 * 256.0 / tg).round() / 256.0 * tg
            } else {
                e2
            };
            if e2 <= tg {
                assert_eq!(
                    quantised_inlier_cost_fast(e2, tg),
                    quantised_inlier_cost(e2, tg),
                    "{e2} {tg}"
                );
            }
        }
        assert_eq!(quantised_inlier_cost(1.0, 1.0), 255);
    }

    #[test]
    fn simd_loop_agrees_with_the_reference_point_cost() {
        let mut rng = crate::geometry::rng::CounterRng::new(9, 1);
        let cur: Vec<[f64; 2]> = (0..1000)
            .map(|_| [rng.unit_f64() * 640.0, rng.unit_f64() * 480.0])
            .collect();
        let des: Vec<[f64; 2]> = cur
            .iter()
            .map(|p| [p[0] + 5.0 + rng.normal(), p[1] + rng.normal() * 0.7])
            .collect();
        let prep = PreparedCorrespondences::new(&cur, &des).unwrap();
        let mut s = CpuScorer::new();
        s.set_correspondences(&prep).unwrap();
        // F of a pure x translation: epipolar lines horizontal, F = [e]ₓ with e = (1, 0, 0).
        let f = Matrix3::new(0.0, 0.0, 0.0, 0.0, 0.0, -1.0, 0.0, 1.0, 0.0);
        let h = Matrix3::new(1.0, 0.0, 5.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0);
        for (kind, m) in [(ModelKind::Fundamental, f), (ModelKind::Homography, h)] {
            let cm = prep.centred_model(kind, &m);
            let got = s.score(kind, &[cm], 1.0).unwrap()[0];
            let t2 = threshold_sq_f32(1.0);
            let (mut cost, mut inl) = (0u64, 0u32);
            for p in &prep.points {
                let (c, i) = point_cost(kind, &cm, *p, t2);
                cost += c as u64;
                inl += i as u32;
            }
            assert_eq!(
                got,
                HypothesisScore {
                    cost,
                    inliers: inl,
                    checked: 1000
                }
            );
            assert!(inl > 300 && inl < 1000, "{kind:?}: {inl}");
        }
        // The AVX2 and portable builds of the loop agree bit for bit.
        for kind in [ModelKind::Fundamental, ModelKind::Homography] {
            let cm = prep.centred_model(kind, &f);
            let t2 = threshold_sq_f32(1.0);
            let exact = Bound::exact();
            assert_eq!(
                s.score_one(kind, &cm, t2, &exact),
                s.score_one_portable(kind, &cm, t2, &exact)
            );
            // Bounded: exact below the bound, at least the bound above it.
            let full = s.score_one(kind, &cm, t2, &exact);
            let above = Bound::selecting(full.cost + 1, &[]);
            assert_eq!(s.score_one(kind, &cm, t2, &above), full);
            let below = Bound::selecting(full.cost / 2, &[]);
            assert!(s.score_one(kind, &cm, t2, &below).cost >= full.cost / 2);
        }
        // An all-zero model: everything is an outlier.
        let z = s.score(ModelKind::Fundamental, &[[0.0; 9]], 1.0).unwrap()[0];
        assert_eq!(z.inliers, 0);
        assert_eq!(z.cost, 256 * 1000);
    }

    #[test]
    fn bounded_scoring_selects_what_full_scoring_selects() {
        use crate::geometry::ransac::best_index;
        let mut rng = crate::geometry::rng::CounterRng::new(12, 0);
        let cur: Vec<[f64; 2]> = (0..3000)
            .map(|_| [rng.unit_f64() * 640.0, rng.unit_f64() * 480.0])
            .collect();
        let des: Vec<[f64; 2]> = cur
            .iter()
            .map(|p| [p[0] + 5.0 + 0.5 * rng.normal(), p[1] + 0.5 * rng.normal()])
            .collect();
        let prep = PreparedCorrespondences::new(&cur, &des).unwrap();
        let mut s = CpuScorer::new();
        s.set_correspondences(&prep).unwrap();
        for trial in 0..20 {
            // Perturbed copies of the right model, some repeated (exact ties), in random order.
            let base = Matrix3::new(0.0, 0.0, 0.0, 0.0, 0.0, -1.0, 0.0, 1.0, 0.0);
            let mut models = Vec::new();
            for k in 0..64 {
                let eps = 1e-4 * (k % 7) as f64 * rng.normal();
                let m = base + Matrix3::from_fn(|_, _| eps * rng.normal());
                models.push(prep.centred_model(ModelKind::Fundamental, &m));
            }
            models[40] = models[3];
            let full = s.score(ModelKind::Fundamental, &models, 1.0).unwrap();
            let want = best_index(&full).unwrap();
            for bound in [u64::MAX, full[want].cost + 1, full[want].cost, 0] {
                let got = s
                    .score_selecting(
                        ModelKind::Fundamental,
                        &models,
                        1.0,
                        bound,
                        &EarlyRejection::none(),
                    )
                    .unwrap();
                if full[want].cost < bound {
                    let b = best_index(&got).unwrap();
                    assert_eq!(b, want, "trial {trial}, bound {bound}");
                    assert_eq!(got[b], full[want]);
                } else {
                    assert!(got.iter().all(|g| g.cost >= full[want].cost.min(bound)));
                }
            }
        }
    }

    #[test]
    fn early_rejection_stops_where_the_block_counts_say() {
        use crate::geometry::ransac::best_index;
        let mut rng = crate::geometry::rng::CounterRng::new(5, 2);
        let n = 1000;
        let cur: Vec<[f64; 2]> = (0..n)
            .map(|_| [rng.unit_f64() * 640.0, rng.unit_f64() * 480.0])
            .collect();
        // 60 % follow an x translation, the rest are random.
        let des: Vec<[f64; 2]> = cur
            .iter()
            .enumerate()
            .map(|(i, p)| {
                if i % 5 < 3 {
                    [p[0] + 5.0 + 0.3 * rng.normal(), p[1] + 0.3 * rng.normal()]
                } else {
                    [rng.unit_f64() * 640.0, rng.unit_f64() * 480.0]
                }
            })
            .collect();
        let prep = PreparedCorrespondences::new(&cur, &des).unwrap();
        let mut s = CpuScorer::new();
        s.set_correspondences(&prep).unwrap();
        let base = Matrix3::new(0.0, 0.0, 0.0, 0.0, 0.0, -1.0, 0.0, 1.0, 0.0);
        let models: Vec<[f32; 9]> = (0..200)
            .map(|k| {
                let eps = if k % 10 == 0 { 1e-5 } else { 0.05 };
                let m = base + Matrix3::from_fn(|_, _| eps * rng.normal());
                prep.centred_model(ModelKind::Fundamental, &m)
            })
            .collect();
        let test = EarlyRejection::sprt(0.5, 0.05, 50.0, n);
        assert_eq!(test.min_inliers.len(), n / REJECTION_BLOCK);
        let (full, counts) = s
            .score_with_block_counts(ModelKind::Fundamental, &models, 1.0)
            .unwrap();
        let blocks = n / REJECTION_BLOCK;
        let want = test.apply_all(full.clone(), &counts);
        let rejected = want.iter().filter(|w| w.cost == REJECTED).count();
        assert!(rejected > 100 && rejected < 200, "{rejected} rejected");
        let got = s
            .score_selecting(ModelKind::Fundamental, &models, 1.0, u64::MAX, &test)
            .unwrap();
        for (g, w) in got.iter().zip(&want) {
            if w.cost == REJECTED {
                assert_eq!(g, w);
                assert!(w.checked < n as u32);
            } else {
                assert_ne!(g.cost, REJECTED);
            }
        }
        assert_eq!(best_index(&got), best_index(&want));
        // The block counts add up to the full inlier counts where the blocks cover all points.
        for i in 0..models.len() {
            let sum: u32 = counts[i * blocks..(i + 1) * blocks].iter().sum();
            assert!(sum <= full[i].inliers);
        }
    }
}
