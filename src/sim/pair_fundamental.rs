//! Fundamental matrix of the fixed camera pair from matched scene points, estimated once at
//! start-up in the crate's order `x₂ᵀ F x₁ = 0` (camera 1 = current, camera 2 = desired).
//!
//! Goes through the geometry module's two-view estimator (seeded RANSAC, local optimisation,
//! degeneracy verdict), so wrong scene matches are rejected; a degenerate pair (zero baseline:
//! the images differ by a rotation) is an error rather than a meaningless F.

use nalgebra::Matrix3;

use crate::geometry::{estimate_fundamental, Degeneracy, RansacConfig};
use crate::{Error, Result};

/// Returns F and its number of inliers.
pub fn estimate(
    first: &[[f64; 2]],
    second: &[[f64; 2]],
    seed: u64,
) -> Result<(Matrix3<f64>, usize)> {
    let config = RansacConfig {
        seed,
        ..RansacConfig::default()
    };
    let two_view = estimate_fundamental(first, second, &config)?;
    if two_view.degeneracy != Degeneracy::None {
        // Only a rotation between the cameras means a zero baseline; too few points within the
        // threshold means the detections are too noisy for it.
        let hint = match two_view.degeneracy {
            Degeneracy::TooFewMatches => format!(
                "only {} of {} scene points agree within {} px: is the detection noise too large?",
                two_view.num_inliers,
                first.len(),
                config.threshold_px
            ),
            Degeneracy::PlanarScene => "the scene points are (nearly) on one plane".into(),
            _ => "is the baseline zero?".into(),
        };
        return Err(Error::Degenerate(format!(
            "the camera pair's epipolar geometry is not determined by the scene points ({}): {hint}",
            two_view.degeneracy.as_str()
        )));
    }
    Ok((two_view.matrix, two_view.num_inliers))
}
