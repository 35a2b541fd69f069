//! The inputs and outputs of a two-view fit: [`RansacConfig`], [`TwoView`], [`Degeneracy`],
//! [`EpipoleUncertainty`], [`Timings`].

use nalgebra::{Matrix2, Matrix3, SMatrix, Vector3};

use super::camera::PinholeCamera;
use super::scorer::ModelKind;
use crate::{Error, Result};

/// RANSAC settings. Construct with `RansacConfig::default()` and change fields.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub struct RansacConfig {
    /// Inlier threshold in pixels: on the Sampson distance for F, the transfer error for H;
    /// in (0, 10⁶].
    pub threshold_px: f64,
    /// Probability that the returned model was found from an all-inlier sample, in (0, 1).
    pub confidence: f64,
    /// Hard cap on minimal samples drawn.
    pub max_iterations: usize,
    /// Samples per selection block (1 to 4096): the block's lowest-cost hypothesis (ties: lowest
    /// index) is compared with the best so far and, when better, tested for a dominant plane
    /// and locally optimised; the stopping rule is checked at block ends. The result depends
    /// on it.
    pub block_size: usize,
    /// Samples a scorer that works best on large batches (the GPU) scores in one call, a
    /// multiple of `block_size` is used (1 to 4096). A pure speed setting: the result does not
    /// depend on it.
    pub batch_size: usize,
    /// Seed of the minimal samples (counter-based: sample i is the same whatever the batch size or
    /// thread count); same input and seed, same fit.
    pub seed: u64,
    /// Tukey-kernel widths (multiples of `threshold_px`), one IRLS round each, of every local
    /// optimisation; empty disables it.
    pub lo_schedule: Vec<f64>,
    /// Non-minimal samples (of twice the minimal size, from the inliers) of each local
    /// optimisation's inner RANSAC, each solved by least squares and scored; the best is the
    /// start of the IRLS rounds.
    pub lo_samples: usize,
    /// The same for the final refit on all inliers.
    pub final_schedule: Vec<f64>,
    /// DEGENSAC plane test on improving fundamental-matrix samples.
    pub degensac: bool,
    /// Reject hypotheses early by the sequential probability ratio test (SPRT, adaptive, in
    /// integer form so that every scorer takes the same decisions; `geometry::scorer`).
    pub early_rejection: bool,
    /// Threshold of the plane tests, as a multiple of `threshold_px` (the transfer error adds
    /// the noise of both images).
    pub plane_threshold_factor: f64,
    /// Fewer inliers than this: `Degeneracy::TooFewMatches`.
    pub min_inliers: usize,
    /// Fewer inliers off the dominant homography than this: F is not determined (planar scene
    /// or pure rotation).
    pub min_parallax_points: usize,
    /// Fraction of the points off the dominant homography that an undetermined F may catch
    /// by chance; parallax support must exceed it.
    pub chance_fit_ratio: f64,
    /// Relative tolerance of the pure-rotation test on the dominant homography.
    pub rotation_tolerance: f64,
    /// The camera, when known: makes the rotation-versus-plane test exact (K⁻¹HK orthogonal).
    pub camera: Option<PinholeCamera>,
    /// Levenberg–Marquardt iterations of the final maximum-likelihood refinement of F on its
    /// inliers (Sampson distance, rank 2 kept exactly; `geometry::gold_standard`); 0 disables.
    pub ml_iterations: usize,
    /// Scale of the Cauchy loss of that refinement and of the covariance, a multiple of the
    /// inliers' noise level σ̂ (1.4826 × their median Sampson distance under the RANSAC
    /// model), capped at `threshold_px`; `None`: the squared Sampson distance. On real matches
    /// (most of them exact to a fraction of a pixel, a tail of coarse-level keypoints inside
    /// the threshold) the tail then stops pulling F. The default 1.5 was chosen on the bundled
    /// rectified pair's ground truth (with OpenCV ORB matches and with episervo's own; 2.385,
    /// Cauchy's 95 %-efficiency constant, tilts the epipolar lines of the latter by 0.22°
    /// against 0.18°); on the 45 synthetic Gaussian cases 1.5, 2.385 and least squares are
    /// within the seed-to-seed noise of each other (docs/benchmarks.md).
    pub ml_cauchy_scale: Option<f64>,
    /// Compute the first-order covariance of F and its epipoles on the final inliers
    /// ([`TwoView::uncertainty`]).
    pub uncertainty: bool,
}

impl Default for RansacConfig {
    fn default() -> Self {
        Self {
            threshold_px: 1.0,
            confidence: 0.999,
            max_iterations: 10_000,
            block_size: 32,
            batch_size: 256,
            seed: 0,
            lo_schedule: vec![2.0; 4],
            final_schedule: vec![2.0; 6],
            lo_samples: 10,
            degensac: true,
            early_rejection: true,
            plane_threshold_factor: 3.0,
            min_inliers: 15,
            min_parallax_points: 8,
            rotation_tolerance: 0.02,
            chance_fit_ratio: 0.05,
            camera: None,
            ml_iterations: 30,
            ml_cauchy_scale: Some(1.5),
            uncertainty: true,
        }
    }
}

impl RansacConfig {
    /// The defaults with the three settings a user most often sets: the inlier threshold (px),
    /// the confidence and the seed. What `episervo fit` and `estimate` and the Python bindings
    /// run with.
    pub fn with_threshold(threshold_px: f64, confidence: f64, seed: u64) -> Self {
        Self {
            threshold_px,
            confidence,
            seed,
            ..Self::default()
        }
    }

    /// Checks ranges; returns `Error::InvalidConfig` naming the field.
    pub fn validate(&self) -> Result<()> {
        let bad = |m: String| Err(Error::InvalidConfig(m));
        // Bounded above so that its multiples (plane tests, LO kernels) and squares stay finite.
        if !(self.threshold_px > 0.0 && self.threshold_px <= 1e6) {
            let t = self.threshold_px;
            let shown = if t.abs() >= 1e6 {
                format!("{t:e}")
            } else {
                format!("{t}")
            };
            return bad(format!(
                "threshold_px must be positive and at most 1e6, got {shown}"
            ));
        }
        if !(self.confidence > 0.0 && self.confidence < 1.0) {
            return bad(format!(
                "confidence must be in (0, 1), got {}",
                self.confidence
            ));
        }
        if self
            .lo_schedule
            .iter()
            .chain(&self.final_schedule)
            .any(|f| !(f.is_finite() && *f > 0.0))
        {
            return bad("lo_schedule and final_schedule entries must be positive".into());
        }
        if self.max_iterations == 0 {
            return bad("max_iterations must be at least 1".into());
        }
        if !(1..=4096).contains(&self.block_size) {
            return bad(format!(
                "block_size must be in 1..=4096, got {}",
                self.block_size
            ));
        }
        if !(1..=4096).contains(&self.batch_size) {
            return bad(format!(
                "batch_size must be in 1..=4096, got {}",
                self.batch_size
            ));
        }
        if !(self.plane_threshold_factor.is_finite() && self.plane_threshold_factor > 0.0) {
            return bad("plane_threshold_factor must be positive".into());
        }
        if !(self.rotation_tolerance.is_finite() && self.rotation_tolerance > 0.0) {
            return bad("rotation_tolerance must be positive".into());
        }
        if self
            .ml_cauchy_scale
            .is_some_and(|s| !(s.is_finite() && s > 0.0))
        {
            return bad("ml_cauchy_scale must be positive".into());
        }
        Ok(())
    }
}

/// Why the geometry may not determine what a controller needs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Degeneracy {
    /// F (or H) is determined; epipoles are given.
    None,
    /// Almost all inliers fit one homography of a plane: F is not determined, no epipoles.
    PlanarScene,
    /// Zero baseline: the images differ by a rotation (or not at all); epipoles do not exist.
    PureRotation,
    /// Fewer inliers than `RansacConfig::min_inliers`.
    TooFewMatches,
}

impl Degeneracy {
    /// snake_case name, as serialised (`none`, `planar_scene`, `pure_rotation`, `too_few_matches`).
    pub fn as_str(self) -> &'static str {
        match self {
            Degeneracy::None => "none",
            Degeneracy::PlanarScene => "planar_scene",
            Degeneracy::PureRotation => "pure_rotation",
            Degeneracy::TooFewMatches => "too_few_matches",
        }
    }
}

/// Wall-clock time per phase, milliseconds (not part of the deterministic output).
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct Timings {
    /// Normalising the correspondences, preparing them and handing them to the scorer.
    pub prepare_ms: f64,
    /// Drawing minimal samples and solving them for hypotheses.
    pub sampling_ms: f64,
    /// Scoring hypotheses.
    pub scoring_ms: f64,
    /// Local optimisation and the final refit.
    pub refinement_ms: f64,
    /// DEGENSAC and the planar/rotation verdict.
    pub degeneracy_ms: f64,
    /// The whole fit.
    pub total_ms: f64,
}

/// The first-order uncertainty of a fitted F and its epipoles (`geometry::gold_standard`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EpipoleUncertainty {
    /// Standard deviation (degrees) of the current epipole's direction: the root of the
    /// expected squared angle between the estimated and the true direction. The direction is
    /// K⁻¹e when `RansacConfig::camera` is set, else the unit pixel-homogeneous epipole.
    pub current_std_deg: f64,
    /// The same for the desired epipole.
    pub desired_std_deg: f64,
    /// 2×2 covariance (px²) of the current epipole in pixels, where it is finite.
    pub current_pixel_cov: Option<Matrix2<f64>>,
    /// The same for the desired epipole.
    pub desired_pixel_cov: Option<Matrix2<f64>>,
    /// 9×9 covariance of F's entries (row-major, F of unit Frobenius norm with the sign of
    /// `TwoView::matrix`); rank 7.
    pub f_cov: SMatrix<f64, 9, 9>,
}

/// The result of a two-view fit.
#[derive(Debug, Clone, PartialEq)]
pub struct TwoView {
    /// Which model `matrix` is.
    pub model: ModelKind,
    /// F (`x_dᵀ F x_c = 0`) or H (`x_d ∝ H x_c`), unit Frobenius norm. For F in a degenerate
    /// verdict it is the best F found, which the data do not determine; the zero matrix if no
    /// sample produced any F at all (e.g. points that do not move).
    pub matrix: Matrix3<f64>,
    /// `F · e = 0`, unit homogeneous; `None` unless `degeneracy` is `None` (and always for H).
    pub epipole_current: Option<Vector3<f64>>,
    /// `Fᵀ · e = 0`, unit homogeneous; `None` unless `degeneracy` is `None`.
    pub epipole_desired: Option<Vector3<f64>>,
    /// For F: the dominant homography of a planar or rotating verdict.
    pub homography: Option<Matrix3<f64>>,
    /// Inlier flag per input correspondence (f64 residual ≤ threshold under `matrix`).
    pub inliers: Vec<bool>,
    /// Number of `true` entries in `inliers`.
    pub num_inliers: usize,
    /// Quantised MSAC cost of `matrix` from the scorer.
    pub cost: u64,
    /// Minimal samples drawn.
    pub iterations: usize,
    /// The verdict: `None` when the model is determined (for F: the epipoles are given);
    /// for H only `None` or `TooFewMatches`.
    pub degeneracy: Degeneracy,
    /// Wall-clock time per phase (not deterministic; not for recorded steps).
    pub timings: Timings,
    /// `HypothesisScorer::name` of the scorer used.
    pub scorer: &'static str,
    /// First-order covariance of F and the epipoles from the final inliers, when the epipoles
    /// are given and `RansacConfig::uncertainty` is set.
    pub uncertainty: Option<EpipoleUncertainty>,
}
