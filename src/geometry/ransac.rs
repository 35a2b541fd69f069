//! One RANSAC driver for F, H and E (the F of normalised coordinates, `essential`): seeded counter-based sampling, batched scoring through a
//! [`HypothesisScorer`], adaptive termination, DEGENSAC plane test, IRLS local optimisation,
//! final refit, and a degeneracy verdict.
//!
//! Determinism: the minimal sample of hypothesis i is a function of (seed, i) alone
//! ([`super::rng`]); hypotheses are scored in batches in index order; the best is the lowest
//! cost with ties to the lowest index; every decision after scoring (local optimisation, the
//! stopping rule, the inlier mask) is taken in f64 on the CPU from the selected model. So the
//! same input and seed give the same output for any thread count, and for any scorer that
//! implements the documented semantics.

use std::collections::VecDeque;
use std::time::Instant;

use nalgebra::Matrix3;
use rayon::prelude::*;

use super::degeneracy::{
    fundamental_from_plane_and_parallax, is_rotation_homography, refine_homography, sample_plane,
};
use super::distances::transfer_error_sq;
use super::epipole::{epipole_current, epipole_desired, null_vector_rank2};
use super::essential::{project_to_essential, refine_essential};
use super::five_point::five_point;
use super::fundamental::{eight_point, seven_point_raw};
use super::gold_standard::{epipole_uncertainty, refine_fundamental, MlLoss};
use super::homography::{dlt, four_point_raw};
use super::linalg::normalize_frobenius;
use super::normalize::Normalization;
use super::refine::{inlier_mask, irls};
use super::rng::CounterRng;
use super::scorer::{
    CpuScorer, EarlyRejection, HypothesisScore, HypothesisScorer, ModelKind,
    PreparedCorrespondences, REJECTED, REJECTION_BLOCK,
};
pub use super::two_view::{Degeneracy, RansacConfig, Timings, TwoView};
use super::validate::check_correspondences;
use crate::{Error, Result};

/// F by RANSAC with the CPU scorer.
pub fn estimate_fundamental(
    current: &[[f64; 2]],
    desired: &[[f64; 2]],
    config: &RansacConfig,
) -> Result<TwoView> {
    estimate(
        ModelKind::Fundamental,
        current,
        desired,
        config,
        &mut CpuScorer::new(),
    )
}

/// H by RANSAC with the CPU scorer.
pub fn estimate_homography(
    current: &[[f64; 2]],
    desired: &[[f64; 2]],
    config: &RansacConfig,
) -> Result<TwoView> {
    estimate(
        ModelKind::Homography,
        current,
        desired,
        config,
        &mut CpuScorer::new(),
    )
}

/// Samples drawn until a sample of `sample_size` inliers is found with probability
/// `confidence`, given the inlier ratio.
pub fn needed_iterations(inlier_ratio: f64, sample_size: usize, confidence: f64) -> usize {
    if !(inlier_ratio > 0.0) {
        return usize::MAX;
    }
    if inlier_ratio >= 1.0 {
        return 1;
    }
    needed_iterations_with(inlier_ratio.powi(sample_size as i32), confidence)
}

/// Samples drawn until one that succeeds with probability `p` has come with probability
/// `confidence`.
fn needed_iterations_with(p: f64, confidence: f64) -> usize {
    if !(p > 0.0) {
        return usize::MAX;
    }
    if p >= 1.0 {
        return 1;
    }
    let denom = (-p).ln_1p();
    if !(denom < 0.0) {
        return usize::MAX;
    }
    let n = ((1.0 - confidence).ln() / denom).ceil();
    if n.is_finite() && n < usize::MAX as f64 {
        (n as usize).max(1)
    } else {
        usize::MAX
    }
}

/// The adaptive state of the early-rejection test (Wald's SPRT; Chum & Matas, "Optimal
/// randomized RANSAC", 2008): ε from the best model so far, δ (the inlier ratio of a bad model)
/// from the rejected hypotheses, the threshold A from their optimality condition. All of it is
/// a function of integer counts and the selected models, so every scorer sees the same tests.
struct Sprt {
    /// Inlier ratio of the best model so far; no test before there is one.
    epsilon: Option<f64>,
    /// Inliers and correspondences seen by rejected hypotheses.
    rejected_inliers: u64,
    rejected_checked: u64,
    /// Hypotheses per minimal sample (t_M is per sample, verification per hypothesis).
    models_per_sample: f64,
}

/// Prior δ and its weight in correspondences.
const SPRT_DELTA_PRIOR: f64 = 0.05;
const SPRT_PRIOR_POINTS: f64 = 640.0;
/// The time of one minimal solve in units of one correspondence's verification (~1 µs vs ~3 ns
/// on a 2020s x86 core; the optimum is flat, so a round figure does).
const SPRT_MODEL_COST: f64 = 300.0;

impl Sprt {
    fn new(kind: ModelKind, essential: bool) -> Self {
        Self {
            epsilon: None,
            rejected_inliers: 0,
            rejected_checked: 0,
            models_per_sample: match kind {
                // Real roots of the 5-point system: about 4 on average (Nistér 2004).
                ModelKind::Fundamental if essential => 4.0,
                ModelKind::Fundamental => 2.38,
                ModelKind::Homography => 1.0,
            },
        }
    }

    fn delta(&self) -> f64 {
        (SPRT_DELTA_PRIOR * SPRT_PRIOR_POINTS + self.rejected_inliers as f64)
            / (SPRT_PRIOR_POINTS + self.rejected_checked as f64)
    }

    /// The decision threshold A: A = t_M·C/m_S + 1 + ln A, by fixed-point iteration.
    fn threshold(&self, epsilon: f64, delta: f64) -> f64 {
        let c =
            (1.0 - delta) * ((1.0 - delta) / (1.0 - epsilon)).ln() + delta * (delta / epsilon).ln();
        let a0 = SPRT_MODEL_COST * c / self.models_per_sample + 1.0;
        let mut a = a0;
        for _ in 0..10 {
            a = a0 + a.max(1.0).ln();
        }
        a
    }

    fn params(&self) -> Option<(f64, f64, f64)> {
        let epsilon = self.epsilon?;
        let delta = self.delta();
        if !(epsilon > 1.5 * delta && epsilon < 1.0) {
            return None;
        }
        Some((epsilon, delta, self.threshold(epsilon, delta)))
    }

    fn test(&self, points: usize) -> EarlyRejection {
        match self.params() {
            Some((epsilon, delta, a)) => EarlyRejection::sprt(epsilon, delta, a, points),
            None => EarlyRejection::none(),
        }
    }

    /// Probability that a hypothesis from an all-inlier sample passes the test.
    fn good_survival(&self, points: usize) -> f64 {
        match self.params() {
            Some((_, _, a)) if points >= REJECTION_BLOCK => 1.0 - 1.0 / a,
            _ => 1.0,
        }
    }

    fn record_rejections(&mut self, scores: &[HypothesisScore]) {
        for s in scores.iter().filter(|s| s.cost == REJECTED) {
            self.rejected_inliers += s.inliers as u64;
            self.rejected_checked += s.checked as u64;
        }
    }
}

#[derive(Debug, Clone, Copy)]
struct Candidate {
    model: Matrix3<f64>,
    score: HypothesisScore,
}

/// A hypothesis and the index of its sample (which [`minimal_sample`] recomputes for DEGENSAC).
struct Hypothesis {
    model: Matrix3<f64>,
    index: usize,
}

/// The oriented epipolar constraint (Chum, Werner & Matas 2004): for a real scene in front of
/// both cameras, (e_d × x_d) · (F x_c) has the same sign for every correspondence. A 7-point
/// root that violates it on its own sample cannot be the true F, so it is not scored. (The
/// Hartley normalisation scales by a positive factor, which keeps the signs.)
fn oriented_consistently(
    f: &Matrix3<f64>,
    current: &[[f64; 2]; 7],
    desired: &[[f64; 2]; 7],
) -> bool {
    // e_d spans the left null space of F (the null vector of Fᵀ).
    let Some(e) = null_vector_rank2(&f.transpose()) else {
        return true;
    };
    let mut sign = 0.0;
    for (c, d) in current.iter().zip(desired) {
        let l = f * nalgebra::Vector3::new(c[0], c[1], 1.0);
        let v = e.cross(&nalgebra::Vector3::new(d[0], d[1], 1.0)).dot(&l);
        if v == 0.0 {
            continue;
        }
        if sign == 0.0 {
            sign = v.signum();
        } else if v.signum() != sign {
            return false;
        }
    }
    true
}

/// The minimal sample of hypothesis `index`: a function of (seed, index) alone.
fn minimal_sample(seed: u64, index: usize, size: usize, n: usize) -> [usize; 7] {
    let mut rng = CounterRng::new(seed, index as u64);
    let mut sample = [0usize; 7];
    rng.distinct(n, &mut sample[..size]);
    sample
}

/// Correspondences in a minimal sample: 5 for E, else the model's.
fn sample_size(kind: ModelKind, essential: bool) -> usize {
    if essential {
        5
    } else {
        kind.sample_size()
    }
}

/// Hypotheses a batch-preferring scorer scored ahead of their blocks: samples up to `end`
/// (exclusive), each hypothesis with its exact score and the row of `counts` (per-block
/// inlier counts, `per_row` each) that the early-rejection test is applied to later.
#[derive(Default)]
struct ScoredAhead {
    items: VecDeque<(Hypothesis, HypothesisScore, usize)>,
    counts: Vec<u32>,
    per_row: usize,
    end: usize,
}

/// Stream ids of the counter RNG, so that the RANSAC stages never share draws.
const STREAM_DEGENSAC: u64 = 1 << 40;
const STREAM_PLANE: u64 = 2 << 40;
const STREAM_INNER_LO: u64 = 3 << 40;
/// DEGENSAC's in-sample plane band, a multiple of the inlier threshold.
const DEGENSAC_SAMPLE_FACTOR: f64 = 1.5;
/// Plane-and-parallax hypotheses per degenerate sample (pairs of off-plane points).
const DEGENSAC_PAIRS: usize = 64;
/// Samples from which hypothesis generation is spread over threads.
const PARALLEL_SAMPLES: usize = 128;

struct Fit<'a> {
    kind: ModelKind,
    /// E on normalised coordinates: 5-point samples, every refit projected onto the essential
    /// manifold, no DEGENSAC (scoring and the rest as for F).
    essential: bool,
    current: &'a [[f64; 2]],
    desired: &'a [[f64; 2]],
    norm_current: Vec<[f64; 2]>,
    norm_desired: Vec<[f64; 2]>,
    nc: Normalization,
    nd: Normalization,
    prepared: PreparedCorrespondences,
    config: &'a RansacConfig,
    scorer: &'a mut dyn HypothesisScorer,
    timings: Timings,
    ahead: ScoredAhead,
}

impl Fit<'_> {
    fn centred(&self, kind: ModelKind, models: &[Matrix3<f64>]) -> Vec<[f32; 9]> {
        models
            .iter()
            .map(|m| self.prepared.centred_model(kind, m))
            .collect()
    }

    fn check_count(&self, got: usize, want: usize) -> Result<()> {
        if got == want {
            return Ok(());
        }
        Err(Error::Gpu(format!(
            "scorer {} returned {got} scores for {want} models",
            self.scorer.name()
        )))
    }

    /// Exact scores.
    fn score(
        &mut self,
        kind: ModelKind,
        models: &[Matrix3<f64>],
        threshold: f64,
    ) -> Result<Vec<HypothesisScore>> {
        let t = Instant::now();
        let centred = self.centred(kind, models);
        let scores = self.scorer.score(kind, &centred, threshold)?;
        self.check_count(scores.len(), models.len())?;
        self.timings.scoring_ms += ms(t);
        Ok(scores)
    }

    /// Scores for selecting a block's best (`HypothesisScorer::score_selecting`).
    fn score_selecting(
        &mut self,
        models: &[Matrix3<f64>],
        bound: u64,
        rejection: &EarlyRejection,
    ) -> Result<Vec<HypothesisScore>> {
        let t = Instant::now();
        let centred = self.centred(self.kind, models);
        let scores = self.scorer.score_selecting(
            self.kind,
            &centred,
            self.config.threshold_px,
            bound,
            rejection,
        )?;
        self.check_count(scores.len(), models.len())?;
        self.timings.scoring_ms += ms(t);
        Ok(scores)
    }

    /// Exact scores with per-block inlier counts, for scoring ahead.
    fn score_ahead(&mut self, models: &[Matrix3<f64>]) -> Result<(Vec<HypothesisScore>, Vec<u32>)> {
        let t = Instant::now();
        let centred = self.centred(self.kind, models);
        let (scores, counts) =
            self.scorer
                .score_with_block_counts(self.kind, &centred, self.config.threshold_px)?;
        self.check_count(scores.len(), models.len())?;
        let blocks = self.current.len() / REJECTION_BLOCK;
        self.check_count(counts.len(), models.len() * blocks)?;
        self.timings.scoring_ms += ms(t);
        Ok((scores, counts))
    }

    /// The lowest-cost candidate among `models` (ties: lowest index).
    fn best_of(&mut self, models: &[Matrix3<f64>]) -> Result<Option<Candidate>> {
        if models.is_empty() {
            return Ok(None);
        }
        let scores = self.score(self.kind, models, self.config.threshold_px)?;
        Ok(best_index(&scores).map(|i| Candidate {
            model: models[i],
            score: scores[i],
        }))
    }

    fn hypotheses(&self, start: usize, count: usize) -> Vec<Hypothesis> {
        let n = self.current.len();
        let seed = self.config.seed;
        let kind = self.kind;
        let essential = self.essential;
        let (nc, nd) = (&self.nc, &self.nd);
        let (pc, pd) = (&self.norm_current, &self.norm_desired);
        let (raw_c, raw_d) = (self.current, self.desired);
        let one_sample = |index: usize, out: &mut Vec<Hypothesis>| {
            let sample = minimal_sample(seed, index, sample_size(kind, essential), n);
            match kind {
                // The 5-point solver needs the calibrated coordinates themselves (a Hartley
                // normalisation would break the singular-value constraint).
                ModelKind::Fundamental if essential => {
                    let c: [[f64; 2]; 5] = std::array::from_fn(|k| raw_c[sample[k]]);
                    let d: [[f64; 2]; 5] = std::array::from_fn(|k| raw_d[sample[k]]);
                    out.extend(
                        five_point(&c, &d)
                            .into_iter()
                            .map(|model| Hypothesis { model, index }),
                    );
                }
                ModelKind::Fundamental => {
                    let c: [[f64; 2]; 7] = std::array::from_fn(|k| pc[sample[k]]);
                    let d: [[f64; 2]; 7] = std::array::from_fn(|k| pd[sample[k]]);
                    for f in seven_point_raw(&c, &d) {
                        if !oriented_consistently(&f, &c, &d) {
                            continue;
                        }
                        if let Some(model) =
                            normalize_frobenius(&(nd.transform.transpose() * f * nc.transform))
                        {
                            out.push(Hypothesis { model, index });
                        }
                    }
                }
                ModelKind::Homography => {
                    let c: [[f64; 2]; 4] = std::array::from_fn(|k| pc[sample[k]]);
                    let d: [[f64; 2]; 4] = std::array::from_fn(|k| pd[sample[k]]);
                    if let Some(model) = four_point_raw(&c, &d)
                        .and_then(|h| normalize_frobenius(&(nd.inverse * h * nc.transform)))
                    {
                        out.push(Hypothesis { model, index });
                    }
                }
            }
        };
        // A selection block is too little work to fork for; a GPU batch is not.
        if count >= PARALLEL_SAMPLES && rayon::current_num_threads() > 1 {
            let per_sample: Vec<Vec<Hypothesis>> = (start..start + count)
                .into_par_iter()
                .map(|index| {
                    let mut out = Vec::with_capacity(3);
                    one_sample(index, &mut out);
                    out
                })
                .collect();
            return per_sample.into_iter().flatten().collect();
        }
        let mut out = Vec::with_capacity(count * 3);
        for index in start..start + count {
            one_sample(index, &mut out);
        }
        out
    }

    /// The hypotheses of samples `start..start + count` and their models, timed as sampling.
    fn sample(&mut self, start: usize, count: usize) -> (Vec<Hypothesis>, Vec<Matrix3<f64>>) {
        let t = Instant::now();
        let hyps = self.hypotheses(start, count);
        self.timings.sampling_ms += ms(t);
        let models = hyps.iter().map(|h| h.model).collect();
        (hyps, models)
    }

    /// The hypotheses of samples `start..end` (one selection block) with their scores under
    /// the early-rejection test `rejection`. A scorer that prefers large batches scores up to
    /// `batch_size` samples ahead, exactly and with per-block inlier counts, and the test is
    /// applied when their block comes; otherwise the block is scored alone, bounded by `bound`
    /// (the best raw cost so far: only a hypothesis below it can matter).
    fn block(
        &mut self,
        start: usize,
        end: usize,
        limit: usize,
        bound: u64,
        rejection: &EarlyRejection,
    ) -> Result<Vec<(Hypothesis, HypothesisScore)>> {
        if !self.scorer.prefers_large_batches() {
            let (hyps, models) = self.sample(start, end - start);
            let scores = self.score_selecting(&models, bound, rejection)?;
            return Ok(hyps.into_iter().zip(scores).collect());
        }
        if self.ahead.end < end {
            // Whole blocks, up to the batch size, not past the block in which the stopping
            // rule (as known now) ends the search.
            let block = self.config.block_size;
            let blocks = self.config.batch_size.div_ceil(block).max(1);
            let needed_blocks = (limit.max(end) - start).div_ceil(block);
            let stop = (start + blocks.min(needed_blocks) * block).min(self.config.max_iterations);
            let (hyps, models) = self.sample(start, stop - start);
            let (scores, counts) = self.score_ahead(&models)?;
            self.ahead = ScoredAhead {
                items: hyps
                    .into_iter()
                    .zip(scores)
                    .enumerate()
                    .map(|(row, (hyp, score))| (hyp, score, row))
                    .collect(),
                counts,
                per_row: self.current.len() / REJECTION_BLOCK,
                end: stop,
            };
        }
        let ahead = &mut self.ahead;
        let mut out = Vec::new();
        while ahead.items.front().is_some_and(|(h, _, _)| h.index < end) {
            let Some((hyp, score, row)) = ahead.items.pop_front() else {
                break;
            };
            if hyp.index >= start {
                let counts = &ahead.counts[row * ahead.per_row..(row + 1) * ahead.per_row];
                out.push((hyp, rejection.apply(score, counts)));
            }
        }
        Ok(out)
    }

    /// DEGENSAC: if the sample is dominated by a plane, plane-and-parallax candidates.
    fn degensac(
        &mut self,
        model: &Matrix3<f64>,
        sample: &[usize; 7],
        index: usize,
    ) -> Result<Option<Candidate>> {
        let plane_t = self.config.threshold_px * self.config.plane_threshold_factor;
        let c: [[f64; 2]; 7] = std::array::from_fn(|k| self.current[sample[k]]);
        let d: [[f64; 2]; 7] = std::array::from_fn(|k| self.desired[sample[k]]);
        // The in-sample test uses a tighter band than the verdict: in a general scene a 3-px
        // band catches chance coplanarity and would spend a batch on parallax hypotheses.
        let Some(h) = sample_plane(
            model,
            &c,
            &d,
            DEGENSAC_SAMPLE_FACTOR * self.config.threshold_px,
        ) else {
            return Ok(None);
        };
        let h = refine_homography(&h, self.current, self.desired, None, plane_t, 2);
        let t2 = plane_t * plane_t;
        let off: Vec<usize> = (0..self.current.len())
            .filter(|&i| transfer_error_sq(&h, self.current[i], self.desired[i]) > t2)
            .collect();
        if off.len() < 2 {
            return Ok(None);
        }
        let pairs = (off.len() * (off.len() - 1) / 2).min(DEGENSAC_PAIRS);
        let mut rng = CounterRng::new(self.config.seed, STREAM_DEGENSAC + index as u64);
        let mut models = Vec::with_capacity(pairs);
        for _ in 0..pairs {
            let mut pick = [0usize; 2];
            rng.distinct(off.len(), &mut pick);
            let (a, b) = (off[pick[0]], off[pick[1]]);
            if let Some(f) = fundamental_from_plane_and_parallax(
                &h,
                [
                    (self.current[a], self.desired[a]),
                    (self.current[b], self.desired[b]),
                ],
            ) {
                models.push(f);
            }
        }
        self.best_of(&models)
    }

    /// IRLS iterates from `start`, scored; the best of them.
    fn local_optimisation(
        &mut self,
        start: &Matrix3<f64>,
        schedule: &[f64],
    ) -> Result<Option<Candidate>> {
        let t = Instant::now();
        let models = irls(
            self.kind,
            start,
            self.current,
            self.desired,
            self.config.threshold_px,
            schedule,
        );
        let models = self.onto_manifold(models);
        self.timings.refinement_ms += ms(t);
        self.best_of(&models)
    }

    /// LO-RANSAC's inner RANSAC: non-minimal samples of the inliers of `start`, each solved by
    /// least squares and scored; the best of those and `start` is polished by the IRLS rounds
    /// of `lo_schedule`. The samples escape basins a single IRLS run stays in; scoring them
    /// costs far less than reweighting each.
    fn inner_local_optimisation(&mut self, start: &Candidate, run: u64) -> Result<Candidate> {
        let cfg = self.config;
        let t = Instant::now();
        let mask = inlier_mask(
            self.kind,
            &start.model,
            self.current,
            self.desired,
            cfg.threshold_px,
        );
        let idx: Vec<usize> = (0..mask.len()).filter(|&i| mask[i]).collect();
        let size = (self.kind.sample_size() * 2).min(idx.len() / 2);
        let mut models = Vec::with_capacity(cfg.lo_samples);
        if size >= self.kind.min_correspondences() {
            let mut rng = CounterRng::new(cfg.seed, STREAM_INNER_LO + run);
            let mut pick = vec![0usize; size];
            let (mut c, mut d) = (Vec::with_capacity(size), Vec::with_capacity(size));
            for _ in 0..cfg.lo_samples {
                rng.distinct(idx.len(), &mut pick);
                c.clear();
                d.clear();
                c.extend(pick.iter().map(|&k| self.current[idx[k]]));
                d.extend(pick.iter().map(|&k| self.desired[idx[k]]));
                let solved = match self.kind {
                    ModelKind::Fundamental => eight_point(&c, &d),
                    ModelKind::Homography => dlt(&c, &d, None),
                };
                if let Ok(m) = solved {
                    models.push(m);
                }
            }
        }
        let models = self.onto_manifold(models);
        self.timings.refinement_ms += ms(t);
        let mut best = *start;
        if let Some(c) = self.best_of(&models)? {
            if c.score.cost < best.score.cost {
                best = c;
            }
        }
        if let Some(c) = self.local_optimisation(&best.model, &cfg.lo_schedule)? {
            if c.score.cost < best.score.cost {
                best = c;
            }
        }
        Ok(best)
    }

    /// For E, least-squares refits (rank-2 F of normalised coordinates) projected onto the
    /// essential manifold; other models unchanged.
    fn onto_manifold(&self, models: Vec<Matrix3<f64>>) -> Vec<Matrix3<f64>> {
        if !self.essential {
            return models;
        }
        models.iter().filter_map(project_to_essential).collect()
    }

    fn inlier_count(&self, model: &Matrix3<f64>) -> usize {
        inlier_mask(
            self.kind,
            model,
            self.current,
            self.desired,
            self.config.threshold_px,
        )
        .iter()
        .filter(|&&b| b)
        .count()
    }

    /// For an F fit: is F determined, or do (nearly) all inliers fit one homography?
    fn plane_verdict(&mut self, inliers: &[bool]) -> Result<(Degeneracy, Option<Matrix3<f64>>)> {
        let idx: Vec<usize> = (0..inliers.len()).filter(|&i| inliers[i]).collect();
        let plane_t = self.config.threshold_px * self.config.plane_threshold_factor;
        const PLANE_HYPOTHESES: usize = 24;
        let mut models = Vec::with_capacity(PLANE_HYPOTHESES);
        for k in 0..PLANE_HYPOTHESES as u64 {
            let mut rng = CounterRng::new(self.config.seed, STREAM_PLANE + k);
            let mut pick = [0usize; 4];
            rng.distinct(idx.len(), &mut pick);
            let c: [[f64; 2]; 4] = std::array::from_fn(|j| self.norm_current[idx[pick[j]]]);
            let d: [[f64; 2]; 4] = std::array::from_fn(|j| self.norm_desired[idx[pick[j]]]);
            if let Some(h) = four_point_raw(&c, &d)
                .and_then(|h| normalize_frobenius(&(self.nd.inverse * h * self.nc.transform)))
            {
                models.push(h);
            }
        }
        if models.is_empty() {
            return Ok((Degeneracy::None, None));
        }
        let scores = self.score(ModelKind::Homography, &models, plane_t)?;
        let Some(b) = best_index(&scores) else {
            return Ok((Degeneracy::None, None));
        };
        let h = refine_homography(
            &models[b],
            self.current,
            self.desired,
            Some(inliers),
            plane_t,
            3,
        );
        let t2 = plane_t * plane_t;
        let off_plane: Vec<bool> = (0..self.current.len())
            .map(|i| transfer_error_sq(&h, self.current[i], self.desired[i]) > t2)
            .collect();
        let off = idx.iter().filter(|&&i| off_plane[i]).count();
        // When F is not determined, its free epipole catches a few of the points off the
        // homography by chance (outliers near their epipolar line, ~1 % each): parallax
        // support must exceed that as well as the absolute minimum.
        let all_off = off_plane.iter().filter(|&&b| b).count();
        let chance = (all_off as f64 * self.config.chance_fit_ratio).ceil() as usize;
        if off >= self.config.min_parallax_points.max(chance) {
            return Ok((Degeneracy::None, None));
        }
        let rotation = is_rotation_homography(
            &h,
            self.config.camera.as_ref(),
            &self.nc,
            self.config.rotation_tolerance,
        );
        let verdict = if rotation {
            Degeneracy::PureRotation
        } else {
            Degeneracy::PlanarScene
        };
        Ok((verdict, Some(h)))
    }

    /// No minimal sample gave an F: if one homography explains the data, report the planar or
    /// rotation verdict with a zero F; otherwise the input is degenerate.
    fn no_hypothesis(&mut self) -> Result<TwoView> {
        let all = vec![true; self.current.len()];
        let h = dlt(self.current, self.desired, None)?;
        let plane_t = self.config.threshold_px * self.config.plane_threshold_factor;
        let h = refine_homography(&h, self.current, self.desired, Some(&all), plane_t, 2);
        let t2 = plane_t * plane_t;
        let off = (0..self.current.len())
            .filter(|&i| transfer_error_sq(&h, self.current[i], self.desired[i]) > t2)
            .count();
        if off >= self.config.min_parallax_points || self.kind == ModelKind::Homography {
            return Err(Error::Degenerate(
                "no minimal sample determines a model".into(),
            ));
        }
        let degeneracy = if is_rotation_homography(
            &h,
            self.config.camera.as_ref(),
            &self.nc,
            self.config.rotation_tolerance,
        ) {
            Degeneracy::PureRotation
        } else {
            Degeneracy::PlanarScene
        };
        let n = self.current.len();
        Ok(TwoView {
            model: self.kind,
            matrix: Matrix3::zeros(),
            epipole_current: None,
            epipole_desired: None,
            homography: Some(h),
            inliers: vec![false; n],
            num_inliers: 0,
            cost: 256 * n as u64,
            iterations: 0,
            degeneracy,
            timings: self.timings,
            scorer: self.scorer.name(),
            uncertainty: None,
        })
    }
}

/// The noise level of the inliers of `f`: 1.4826 × the median Sampson distance (the MAD
/// estimate of σ for zero-mean residuals; the Sampson distance of a correspondence with noise σ
/// in each coordinate of both images has standard deviation σ). 0 without inliers.
fn robust_sigma(
    f: &Matrix3<f64>,
    current: &[[f64; 2]],
    desired: &[[f64; 2]],
    inliers: &[bool],
) -> f64 {
    let mut r: Vec<f64> = (0..current.len())
        .filter(|&i| inliers[i])
        .map(|i| super::distances::sampson(f, current[i], desired[i]))
        .collect();
    if r.is_empty() {
        return 0.0;
    }
    let mid = r.len() / 2;
    1.4826 * *r.select_nth_unstable_by(mid, f64::total_cmp).1
}

fn ms(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}

/// Index of the lowest cost, ties to the lowest index.
pub fn best_index(scores: &[HypothesisScore]) -> Option<usize> {
    let mut best: Option<usize> = None;
    for (i, s) in scores.iter().enumerate() {
        if best.is_none_or(|b| s.cost < scores[b].cost) {
            best = Some(i);
        }
    }
    best
}

/// The RANSAC driver for either model, with any scorer.
pub fn estimate(
    kind: ModelKind,
    current: &[[f64; 2]],
    desired: &[[f64; 2]],
    config: &RansacConfig,
    scorer: &mut dyn HypothesisScorer,
) -> Result<TwoView> {
    run(kind, false, current, desired, config, scorer)
}

/// E by the same driver on normalised coordinates (`threshold_px` in normalised units):
/// `geometry::essential` converts pixels, thresholds and results.
pub(crate) fn estimate_normalised_essential(
    current: &[[f64; 2]],
    desired: &[[f64; 2]],
    config: &RansacConfig,
    scorer: &mut dyn HypothesisScorer,
) -> Result<TwoView> {
    run(
        ModelKind::Fundamental,
        true,
        current,
        desired,
        config,
        scorer,
    )
}

fn run(
    kind: ModelKind,
    essential: bool,
    current: &[[f64; 2]],
    desired: &[[f64; 2]],
    config: &RansacConfig,
    scorer: &mut dyn HypothesisScorer,
) -> Result<TwoView> {
    let t_total = Instant::now();
    config.validate()?;
    check_correspondences(kind, current, desired)?;
    let t = Instant::now();
    let degenerate = || Error::Degenerate("all points coincide".into());
    let nc = Normalization::robust(current).ok_or_else(degenerate)?;
    let nd = Normalization::robust(desired).ok_or_else(degenerate)?;
    let prepared = PreparedCorrespondences::new(current, desired)?;
    scorer.set_correspondences(&prepared)?;
    let mut fit = Fit {
        kind,
        essential,
        current,
        desired,
        norm_current: current.iter().map(|&p| nc.apply(p)).collect(),
        norm_desired: desired.iter().map(|&p| nd.apply(p)).collect(),
        nc,
        nd,
        prepared,
        config,
        scorer,
        timings: Timings::default(),
        ahead: ScoredAhead::default(),
    };
    fit.timings.prepare_ms = ms(t);
    let n = current.len();
    let s = sample_size(kind, essential);
    let mut best: Option<Candidate> = None;
    let mut best_raw: Option<u64> = None;
    let mut lo_runs = 0u64;
    let mut needed = usize::MAX;
    let mut drawn = 0usize;
    let mut sprt = Sprt::new(kind, essential);
    while drawn < needed.min(config.max_iterations) {
        let end = (drawn + config.block_size).min(config.max_iterations);
        // Only a hypothesis below the best raw cost matters: the bound lets the scorer stop
        // early on the others without changing which one is selected.
        let bound = best_raw.unwrap_or(u64::MAX);
        let limit = needed.min(config.max_iterations);
        let rejection = sprt.test(n);
        let scored = fit.block(drawn, end, limit, bound, &rejection)?;
        drawn = end;
        let scores: Vec<HypothesisScore> = scored.iter().map(|(_, s)| *s).collect();
        sprt.record_rejections(&scores);
        let Some(b) = best_index(&scores) else {
            continue;
        };
        if scores[b].cost == REJECTED {
            continue;
        }
        // Local optimisation runs whenever the raw hypotheses improve (LO-RANSAC): comparing
        // against the optimised best instead would stop it once the first basin is polished.
        if best_raw.is_some_and(|c| scores[b].cost >= c) {
            continue;
        }
        best_raw = Some(scores[b].cost);
        let hyp = &scored[b].0;
        let mut cand = Candidate {
            model: hyp.model,
            score: scores[b],
        };
        if kind == ModelKind::Fundamental && config.degensac && !essential {
            let t = Instant::now();
            let sample = minimal_sample(config.seed, hyp.index, s, n);
            let found = fit.degensac(&hyp.model, &sample, hyp.index)?;
            fit.timings.degeneracy_ms += ms(t);
            if let Some(d) = found {
                if d.score.cost < cand.score.cost {
                    cand = d;
                }
            }
        }
        if !config.lo_schedule.is_empty() {
            cand = fit.inner_local_optimisation(&cand, lo_runs)?;
            lo_runs += 1;
        }
        if best.is_some_and(|c| cand.score.cost >= c.score.cost) {
            continue;
        }
        best = Some(cand);
        let ratio = fit.inlier_count(&cand.model) as f64 / n as f64;
        if config.early_rejection {
            sprt.epsilon = Some(ratio);
        }
        // A good sample survives the test with probability about 1 − 1/A (Chum & Matas).
        let survival = sprt.good_survival(n);
        needed = needed_iterations_with(ratio.powi(s as i32) * survival, config.confidence);
    }
    let Some(mut best) = best else {
        return fit.no_hypothesis();
    };
    if !config.final_schedule.is_empty() {
        if let Some(fin) = fit.local_optimisation(&best.model, &config.final_schedule)? {
            if fin.score.cost <= best.score.cost {
                best = fin;
            }
        }
    }
    let mut inliers = inlier_mask(kind, &best.model, current, desired, config.threshold_px);
    let mut num_inliers = inliers.iter().filter(|&&b| b).count();
    let ml_loss = match config.ml_cauchy_scale {
        Some(factor) => MlLoss::Cauchy {
            scale_px: (factor * robust_sigma(&best.model, current, desired, &inliers))
                .clamp(1e-3 * config.threshold_px, config.threshold_px),
        },
        None => MlLoss::Squared,
    };
    let pick = |points: &[[f64; 2]], mask: &[bool]| -> Vec<[f64; 2]> {
        points
            .iter()
            .zip(mask)
            .filter(|(_, &i)| i)
            .map(|(p, _)| *p)
            .collect()
    };
    if kind == ModelKind::Fundamental && config.ml_iterations > 0 {
        let t = Instant::now();
        let refine = if essential {
            refine_essential
        } else {
            refine_fundamental
        };
        if let Some(refined) = refine(
            &best.model,
            &pick(current, &inliers),
            &pick(desired, &inliers),
            config.ml_iterations,
            ml_loss,
        ) {
            let refined_inliers =
                inlier_mask(kind, &refined, current, desired, config.threshold_px);
            let refined_count = refined_inliers.iter().filter(|&&b| b).count();
            // The ML fit may shed a marginal inlier or two; more than 2 % means it drifted.
            if refined_count * 50 >= num_inliers * 49 {
                best.model = refined;
                inliers = refined_inliers;
                num_inliers = refined_count;
            }
        }
        fit.timings.refinement_ms += ms(t);
    }
    let (mut degeneracy, mut homography) = (Degeneracy::None, None);
    if num_inliers < config.min_inliers.max(kind.min_correspondences()) {
        degeneracy = Degeneracy::TooFewMatches;
    } else if kind == ModelKind::Fundamental {
        let t = Instant::now();
        (degeneracy, homography) = fit.plane_verdict(&inliers)?;
        fit.timings.degeneracy_ms += ms(t);
    }
    let (mut ec, mut ed, mut uncertainty) = (None, None, None);
    if kind == ModelKind::Fundamental && degeneracy == Degeneracy::None {
        ec = epipole_current(&best.model);
        ed = epipole_desired(&best.model);
        if config.uncertainty && !essential {
            let t = Instant::now();
            uncertainty = epipole_uncertainty(
                &best.model,
                &pick(current, &inliers),
                &pick(desired, &inliers),
                ml_loss,
                config.camera.as_ref(),
            );
            fit.timings.refinement_ms += ms(t);
        }
    }
    fit.timings.total_ms = ms(t_total);
    Ok(TwoView {
        model: kind,
        matrix: best.model,
        epipole_current: ec,
        epipole_desired: ed,
        homography,
        inliers,
        num_inliers,
        cost: best.score.cost,
        iterations: drawn,
        degeneracy,
        timings: fit.timings,
        scorer: fit.scorer.name(),
        uncertainty,
    })
}
