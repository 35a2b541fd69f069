//! Bayesian depth of an object along a 3-D segment, chained from view to view (paper 003, §III).
//!
//! The segment `[0, L]` is cut into bins; the prior is uniform. Each view contributes a
//! likelihood built from the depths `Dᵢ` of its matched features (their projections onto the
//! segment) and from which bins the view saw. The matches of a view are modelled as a Poisson
//! point process on the seen part of the segment (length `L_V`): the object, when it sits in a
//! seen bin `b`, gives on average `μ_o` matches spread as `N(D_b, σ)`; false matches give `μ_f`,
//! uniform over the seen part. Relative to "object not seen", the likelihood of bin `b` is
//!
//! ```text
//! seen b:    exp(−μ_o) · Πᵢ (1 + μ_o · N(Dᵢ; D_b, σ) · L_V / μ_f)
//! unseen b:  1
//! ```
//!
//! so a view without any match lowers the bins it saw (the object would have shown), which
//! handles views with no match; a view with matches raises the bins near them (paper's sum of
//! Gaussians, eq. 12, made a proper likelihood). The posterior of one view is the prior of the
//! next (eq. 13). Successive views of a scan overlap and see the same features again, so they
//! are far from independent: each view's log-likelihood is weighted by `view_weight` (< 1) to
//! keep the chained posterior from becoming over-confident. Stop when the mass around the
//! maximum or the entropy passes a threshold, the whole segment has been seen, and enough
//! matches support the maximum in most of the views that saw it (negative evidence alone, or a
//! false match repeated now and then, never ends a search).

use crate::{Error, Result};

/// How one view is explained (see the module doc).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[non_exhaustive]
pub struct DepthLikelihood {
    /// σ of a matched feature's depth about the object's depth (object size and pixel noise).
    pub sigma_m: f64,
    /// μ_o: expected matches on the object when it is in view.
    pub object_matches_per_view: f64,
    /// μ_f: expected false matches per view.
    pub false_matches_per_view: f64,
    /// Weight of one view's log-likelihood (successive views are correlated).
    pub view_weight: f64,
}

impl Default for DepthLikelihood {
    fn default() -> Self {
        Self {
            sigma_m: 0.02,
            object_matches_per_view: 4.0,
            false_matches_per_view: 1.0,
            view_weight: 0.25,
        }
    }
}

/// What one view of the segment gave.
#[derive(Clone, Debug, PartialEq)]
pub struct DepthView {
    /// For each bin, whether the view saw it (its centre is in the image, in front).
    pub seen: Vec<bool>,
    /// Depths along the segment of the matched features (metres from the first end point).
    pub matched_depths_m: Vec<f64>,
}

/// The posterior over the bins of the segment.
#[derive(Clone, Debug, PartialEq)]
pub struct DepthPosterior {
    length_m: f64,
    probabilities: Vec<f64>,
    /// Bins seen by at least one view.
    seen_once: Vec<bool>,
    /// Matched depths that fell in each bin, over all views.
    support: Vec<usize>,
    /// Views that saw each bin.
    seen_views: Vec<usize>,
    /// Views that saw each bin and had a match within ±1 bin of it.
    hit_views: Vec<usize>,
    views: usize,
}

impl DepthPosterior {
    /// The uniform prior over `bins` bins of a segment of `length_m`.
    pub fn uniform(bins: usize, length_m: f64) -> Result<Self> {
        if bins < 2 {
            return Err(Error::InvalidConfig(format!(
                "depth posterior needs at least 2 bins, got {bins}"
            )));
        }
        if !(length_m.is_finite() && length_m > 0.0) {
            return Err(Error::InvalidConfig(format!(
                "segment length must be positive, got {length_m}"
            )));
        }
        Ok(Self {
            length_m,
            probabilities: vec![1.0 / bins as f64; bins],
            seen_once: vec![false; bins],
            support: vec![0; bins],
            seen_views: vec![0; bins],
            hit_views: vec![0; bins],
            views: 0,
        })
    }

    /// Number of depth bins over the segment.
    pub fn bins(&self) -> usize {
        self.probabilities.len()
    }

    /// Width of one bin (m).
    pub fn bin_width_m(&self) -> f64 {
        self.length_m / self.bins() as f64
    }

    /// Depth of the centre of bin `i`.
    pub fn bin_centre_m(&self, i: usize) -> f64 {
        (i as f64 + 0.5) * self.bin_width_m()
    }

    /// Probability of each bin, near end first; sums to 1.
    pub fn probabilities(&self) -> &[f64] {
        &self.probabilities
    }

    /// Views chained so far.
    pub fn views(&self) -> usize {
        self.views
    }

    /// Whether every bin has been seen by some view.
    pub fn segment_covered(&self) -> bool {
        self.seen_once.iter().all(|s| *s)
    }

    /// Chain one view: posterior ∝ prior × likelihood (in logs, then renormalised).
    pub fn update(&mut self, view: &DepthView, model: &DepthLikelihood) -> Result<()> {
        if view.seen.len() != self.bins() {
            return Err(Error::InvalidInput(format!(
                "view covers {} bins, the posterior has {}",
                view.seen.len(),
                self.bins()
            )));
        }
        let seen_bins = view.seen.iter().filter(|s| **s).count();
        self.views += 1;
        let width = self.bin_width_m();
        let mut hit = vec![false; self.bins()];
        for d in &view.matched_depths_m {
            let bin = (d / width).floor();
            if bin >= 0.0 && (bin as usize) < self.bins() {
                let b = bin as usize;
                self.support[b] += 1;
                for h in &mut hit[b.saturating_sub(1)..=(b + 1).min(self.bins() - 1)] {
                    *h = true;
                }
            }
        }
        for (i, seen) in view.seen.iter().enumerate() {
            if *seen {
                self.seen_views[i] += 1;
                if hit[i] {
                    self.hit_views[i] += 1;
                }
            }
        }
        if seen_bins == 0 {
            return Ok(());
        }
        let seen_length = seen_bins as f64 * self.bin_width_m();
        let norm = 1.0 / (model.sigma_m * (std::f64::consts::TAU).sqrt());
        let inv_two_var = 0.5 / (model.sigma_m * model.sigma_m);
        let boost = model.object_matches_per_view * seen_length / model.false_matches_per_view;
        let mut log_post: Vec<f64> = self
            .probabilities
            .iter()
            .map(|p| p.max(1e-300).ln())
            .collect();
        for (i, lp) in log_post.iter_mut().enumerate() {
            if !view.seen[i] {
                continue;
            }
            self.seen_once[i] = true;
            let centre = self.bin_centre_m(i);
            let mut log_like = -model.object_matches_per_view;
            for d in &view.matched_depths_m {
                let g = norm * (-(d - centre) * (d - centre) * inv_two_var).exp();
                log_like += (1.0 + boost * g).ln();
            }
            *lp += model.view_weight * log_like;
        }
        let max = log_post.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
        let mut total = 0.0;
        for (p, lp) in self.probabilities.iter_mut().zip(&log_post) {
            *p = (lp - max).exp();
            total += *p;
        }
        for p in &mut self.probabilities {
            *p /= total;
        }
        Ok(())
    }

    /// Index of the most probable bin.
    pub fn map_bin(&self) -> usize {
        let mut best = 0;
        for (i, p) in self.probabilities.iter().enumerate() {
            if *p > self.probabilities[best] {
                best = i;
            }
        }
        best
    }

    /// Depth estimate: the centre of the most probable bin (paper: maximum of the posterior).
    pub fn map_depth_m(&self) -> f64 {
        self.bin_centre_m(self.map_bin())
    }

    /// Depth refined below the bin size: the posterior mean over the maximum's bin and its
    /// two neighbours on each side.
    pub fn refined_depth_m(&self) -> f64 {
        let m = self.map_bin();
        let lo = m.saturating_sub(2);
        let hi = (m + 2).min(self.bins() - 1);
        let (mut mass, mut moment) = (0.0, 0.0);
        for i in lo..=hi {
            mass += self.probabilities[i];
            moment += self.probabilities[i] * self.bin_centre_m(i);
        }
        if mass > 0.0 {
            moment / mass
        } else {
            self.map_depth_m()
        }
    }

    /// Posterior mass within `half_window` bins of the maximum.
    pub fn mass_near_map(&self, half_window: usize) -> f64 {
        let m = self.map_bin();
        let lo = m.saturating_sub(half_window);
        let hi = (m + half_window).min(self.bins() - 1);
        self.probabilities[lo..=hi].iter().sum()
    }

    /// Matched depths (over all views) within `half_window` bins of the maximum.
    pub fn support_near_map(&self, half_window: usize) -> usize {
        let m = self.map_bin();
        let lo = m.saturating_sub(half_window);
        let hi = (m + half_window).min(self.bins() - 1);
        self.support[lo..=hi].iter().sum()
    }

    /// Of the views that saw the most probable bin, the fraction with a match within ±1 bin
    /// of it. An object there shows up in most views; a cluster of false matches does not.
    pub fn hit_rate_at_map(&self) -> f64 {
        let m = self.map_bin();
        if self.seen_views[m] == 0 {
            return 0.0;
        }
        self.hit_views[m] as f64 / self.seen_views[m] as f64
    }

    /// Shannon entropy (bits); log2(bins) for the uniform prior.
    pub fn entropy_bits(&self) -> f64 {
        -self
            .probabilities
            .iter()
            .filter(|p| **p > 0.0)
            .map(|p| p * p.log2())
            .sum::<f64>()
    }
}

/// When the search may stop.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[non_exhaustive]
pub struct DepthStop {
    /// Stop once this much mass lies within ±1 bin of the maximum ...
    pub mass_threshold: f64,
    /// ... or once the entropy falls below this many bits ...
    pub entropy_threshold_bits: f64,
    /// ... and, in both cases, the whole segment has been seen ...
    pub require_coverage: bool,
    /// ... and at least this many matched depths fell within ±1 bin of the maximum ...
    pub min_support_matches: usize,
    /// ... and at least this fraction of the views that saw the maximum matched near it.
    pub min_hit_rate: f64,
}

impl Default for DepthStop {
    fn default() -> Self {
        Self {
            mass_threshold: 0.95,
            entropy_threshold_bits: 0.5,
            require_coverage: true,
            min_support_matches: 10,
            min_hit_rate: 0.5,
        }
    }
}

impl DepthStop {
    /// Whether the posterior meets every condition above, so the search may stop.
    pub fn reached(&self, posterior: &DepthPosterior) -> bool {
        (!self.require_coverage || posterior.segment_covered())
            && posterior.support_near_map(1) >= self.min_support_matches
            && posterior.hit_rate_at_map() >= self.min_hit_rate
            && (posterior.mass_near_map(1) >= self.mass_threshold
                || posterior.entropy_bits() <= self.entropy_threshold_bits)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn all_seen(n: usize) -> Vec<bool> {
        vec![true; n]
    }

    #[test]
    fn matches_concentrate_the_posterior() {
        let mut post = DepthPosterior::uniform(50, 1.5).unwrap();
        assert!((post.entropy_bits() - 50f64.log2()).abs() < 1e-12);
        let model = DepthLikelihood::default();
        for k in 0..20 {
            let view = DepthView {
                seen: all_seen(50),
                // Object at 0.62 m, one false match per view somewhere else.
                matched_depths_m: vec![0.61, 0.63, 0.62, 0.2 + 0.25 * k as f64],
            };
            post.update(&view, &model).unwrap();
        }
        assert!((post.map_depth_m() - 0.62).abs() <= post.bin_width_m());
        assert!(DepthStop::default().reached(&post));
        assert_eq!(post.views(), 20);
    }

    #[test]
    fn empty_views_push_mass_to_the_unseen_part() {
        let mut post = DepthPosterior::uniform(50, 1.5).unwrap();
        let model = DepthLikelihood::default();
        let seen: Vec<bool> = (0..50).map(|i| i < 25).collect();
        post.update(
            &DepthView {
                seen,
                matched_depths_m: vec![],
            },
            &model,
        )
        .unwrap();
        let near: f64 = post.probabilities()[..25].iter().sum();
        assert!(near < 0.5, "mass left on the seen, empty half: {near}");
        assert!(!post.segment_covered());
        assert!(!DepthStop::default().reached(&post));
    }

    #[test]
    fn bad_configuration_is_an_error() {
        assert!(DepthPosterior::uniform(1, 1.5).is_err());
        assert!(DepthPosterior::uniform(50, 0.0).is_err());
        let mut post = DepthPosterior::uniform(10, 1.0).unwrap();
        let wrong = DepthView {
            seen: vec![true; 3],
            matched_depths_m: vec![],
        };
        assert!(post.update(&wrong, &DepthLikelihood::default()).is_err());
    }
}
