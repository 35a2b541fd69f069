//! Local optimisation and final refits: iteratively reweighted least squares on the inliers.
//!
//! For F each round solves the normalised 8-point system with row weights ρᵢ/gᵢ, where gᵢ is the
//! squared gradient of the epipolar constraint under the previous F: Σ eᵢ²/gᵢ is the sum of
//! squared Sampson distances, so the iteration moves towards the Sampson-optimal F (Torr &
//! Murray's reweighting). For H the weights ρᵢ/wᵢ² turn the algebraic DLT residual into the
//! transfer error. ρᵢ = (1 − rᵢ²/τ²)² for rᵢ < τ (Tukey's biweight), τ = threshold × the
//! round's entry of `schedule`: starting wide and shrinking lets the inlier set move out of the
//! local minimum a hard 1-px cut would freeze (the LO-RANSAC observation, Lebeda et al. 2012).

use nalgebra::{Matrix3, Vector3};

use super::distances::{sampson_parts, transfer_error_sq};
use super::fundamental::eight_point_prevalidated;
use super::homography::dlt;
use super::normalize::dispatch_wide;
use super::scorer::ModelKind;

/// Inlier mask at `threshold_px` in f64: Sampson distance for F, transfer error for H.
pub fn inlier_mask(
    kind: ModelKind,
    model: &Matrix3<f64>,
    current: &[[f64; 2]],
    desired: &[[f64; 2]],
    threshold_px: f64,
) -> Vec<bool> {
    let t2 = threshold_px * threshold_px;
    current
        .iter()
        .zip(desired)
        .map(|(&c, &d)| match kind {
            // e²/g ≤ t² without the division; g = 0 (no gradient) is never an inlier, nor a
            // point so far out (beyond ~1e150 px) that e² and t²·g overflow to inf ≤ inf.
            ModelKind::Fundamental => {
                let (e, g) = sampson_parts(model, c, d);
                let tg = t2 * g;
                g > 0.0 && tg.is_finite() && e * e <= tg
            }
            ModelKind::Homography => transfer_error_sq(model, c, d) <= t2,
        })
        .collect()
}

/// The iterates of IRLS rounds started from `start`, one per entry of `schedule` (multiples of
/// `threshold_px`); fewer if the model converges, or a round has too few inliers or a
/// degenerate system. The caller
/// scores them and keeps the best.
pub fn irls(
    kind: ModelKind,
    start: &Matrix3<f64>,
    current: &[[f64; 2]],
    desired: &[[f64; 2]],
    threshold_px: f64,
    schedule: &[f64],
) -> Vec<Matrix3<f64>> {
    let mut model = *start;
    let mut out = Vec::with_capacity(schedule.len());
    let n = current.len().min(desired.len());
    let (current, desired) = (&current[..n], &desired[..n]);
    let mut all_weights = vec![0.0; n];
    let (mut sel_c, mut sel_d, mut sel_w) = (vec![[0.0; 2]; n], vec![[0.0; 2]; n], vec![0.0; n]);
    for &factor in schedule {
        let tau2 = (threshold_px * factor).powi(2);
        let (model_ref, weights) = (&model, &mut all_weights[..]);
        let max = dispatch_wide!(irls_weights(
            kind: ModelKind,
            model_ref: &Matrix3<f64>,
            current: &[[f64; 2]],
            desired: &[[f64; 2]],
            tau2: f64,
            weights: &mut [f64],
        ) -> f64);
        // Scale weights to a unit maximum: the solvers see numbers near 1.
        if !(max > 0.0 && max.is_finite()) {
            break;
        }
        let inv_max = 1.0 / max;
        // Only the points with weight enter the solver (in index order, so the sums are the
        // same as over all points with zeros): later rounds then cost O(inliers). Compacted
        // without a branch: inlier or not is a coin flip to the branch predictor.
        sel_c.resize(n, [0.0; 2]);
        sel_d.resize(n, [0.0; 2]);
        sel_w.resize(n, 0.0);
        let mut k = 0;
        for i in 0..n {
            sel_c[k] = current[i];
            sel_d[k] = desired[i];
            sel_w[k] = weights[i] * inv_max;
            k += usize::from(weights[i] > 0.0);
        }
        sel_c.truncate(k);
        sel_d.truncate(k);
        sel_w.truncate(k);
        let next = match kind {
            ModelKind::Fundamental => eight_point_prevalidated(&sel_c, &sel_d, Some(&sel_w)),
            ModelKind::Homography => dlt(&sel_c, &sel_d, Some(&sel_w)),
        };
        match next {
            Ok(m) => {
                // Converged (up to sign): further rounds would repeat the same model.
                let change = (m - model).norm().min((m + model).norm());
                model = m;
                out.push(m);
                if change < 1e-8 {
                    break;
                }
            }
            Err(_) => break,
        }
    }
    out
}

/// IRLS weights under `model` into `weights`, and their maximum: (1 − r²/τ²)²/g for r² < τ²,
/// else 0, with r² = e²/g (Sampson) for F and the squared transfer error (g = w²) for H. One
/// division per point and no branch in the F loop, so it vectorises. Non-finite points and
/// points without gradient get 0 (every comparison with NaN fails).
#[inline(always)]
fn irls_weights(
    kind: ModelKind,
    model: &Matrix3<f64>,
    current: &[[f64; 2]],
    desired: &[[f64; 2]],
    tau2: f64,
    weights: &mut [f64],
) -> f64 {
    let inv_tau2 = 1.0 / tau2;
    let mut max = 0.0f64;
    let points = weights.iter_mut().zip(current.iter().zip(desired));
    match kind {
        ModelKind::Fundamental => {
            for (w, (&c, &d)) in points {
                let (e, g) = sampson_parts(model, c, d);
                let inv_g = 1.0 / g;
                let r2 = e * e * inv_g;
                let u = 1.0 - r2 * inv_tau2;
                let v = if g > 0.0 && r2 < tau2 {
                    u * u * inv_g
                } else {
                    0.0
                };
                *w = v;
                max = max.max(v);
            }
        }
        ModelKind::Homography => {
            for (w, (&c, &d)) in points {
                let wz = (model * Vector3::new(c[0], c[1], 1.0))[2];
                let g = wz * wz;
                let r2 = transfer_error_sq(model, c, d);
                let u = 1.0 - r2 * inv_tau2;
                let v = if g > 0.0 && r2 < tau2 { u * u / g } else { 0.0 };
                *w = v;
                max = max.max(v);
            }
        }
    }
    max
}
