//! Homography solvers: normalised 4-point DLT (minimal samples) and N-point DLT (refits).
//!
//! Convention: `x_desired ∝ H · x_current`. The sign of H is fixed so that the homogeneous w
//! of the mapped sample points is positive (the scorer treats w ≤ 0 as an outlier: a point
//! mapped behind the plane at infinity cannot be a real correspondence).

use nalgebra::{Matrix3, Vector3};

use super::linalg::{mat3_from_row_major, normalize_frobenius, null_space_9, Scatter9};
use super::normalize::{
    dispatch_wide, monomial_sums, support_centroids, Normalization, Sums, DEGREE, PAIR,
};
use super::validate::{check_finite, check_same_length};
use crate::{Error, Result};

/// The two rows of `x_d × (H x_c) = 0` for one correspondence, `vec(H)` row-major.
#[inline]
pub fn homography_rows(current: [f64; 2], desired: [f64; 2]) -> [[f64; 9]; 2] {
    let [xc, yc] = current;
    let [xd, yd] = desired;
    [
        [0.0, 0.0, 0.0, -xc, -yc, -1.0, yd * xc, yd * yc, yd],
        [xc, yc, 1.0, 0.0, 0.0, 0.0, -xd * xc, -xd * yc, -xd],
    ]
}

/// Flips the sign so that w > 0 at the given current points; `None` if the points straddle
/// w = 0 (no orientation-consistent homography).
fn orient(h: Matrix3<f64>, current: &[[f64; 2]]) -> Option<Matrix3<f64>> {
    let w = |p: &[f64; 2]| h[(2, 0)] * p[0] + h[(2, 1)] * p[1] + h[(2, 2)];
    let positive = current.iter().filter(|p| w(p) > 0.0).count();
    if positive == current.len() {
        Some(h)
    } else if positive == 0 && current.iter().all(|p| w(p) < 0.0) {
        Some(-h)
    } else {
        None
    }
}

/// Minimal 4-point homography in the coordinates given (the caller normalises). `None` for a
/// degenerate sample (three collinear points) or an orientation-inconsistent one.
pub fn four_point_raw(current: &[[f64; 2]; 4], desired: &[[f64; 2]; 4]) -> Option<Matrix3<f64>> {
    let mut rows = [[0.0; 9]; 8];
    for i in 0..4 {
        let r = homography_rows(current[i], desired[i]);
        rows[2 * i] = r[0];
        rows[2 * i + 1] = r[1];
    }
    let [n] = null_space_9::<8, 1>(&rows)?;
    let h = normalize_frobenius(&mat3_from_row_major(&n))?;
    // Collinear triples make H singular: reject near-singular solutions.
    if h.determinant().abs() < 1e-10 {
        return None;
    }
    orient(h, current)
}

/// Least-squares DLT over all correspondences (optionally weighted), Hartley-normalised.
/// Unit Frobenius norm, oriented so that w > 0 for the majority of the (weighted) points.
pub fn dlt(
    current: &[[f64; 2]],
    desired: &[[f64; 2]],
    weights: Option<&[f64]>,
) -> Result<Matrix3<f64>> {
    check_same_length(current, desired)?;
    if let Some(w) = weights {
        if w.len() != current.len() || w.iter().any(|v| !(v.is_finite() && *v >= 0.0)) {
            return Err(Error::InvalidInput(
                "weights must be finite, non-negative, one per correspondence".into(),
            ));
        }
    }
    let used = weights.map_or(current.len(), |w| w.iter().filter(|&&v| v > 0.0).count());
    if used < 4 {
        return Err(Error::TooFewCorrespondences {
            needed: 4,
            got: used,
        });
    }
    check_finite(current, desired)?;
    let degenerate = || Error::Degenerate("the correspondences do not determine H".into());
    let (scatter, nc, nd) = homography_scatter(current, desired, weights).ok_or_else(degenerate)?;
    let v = scatter.smallest_eigenvector().ok_or_else(degenerate)?;
    let h = nd.inverse * mat3_from_row_major(&v) * nc.transform;
    let mut h = normalize_frobenius(&h).ok_or_else(degenerate)?;
    let mut votes = 0.0;
    for (i, p) in current.iter().enumerate() {
        let w = h[(2, 0)] * p[0] + h[(2, 1)] * p[1] + h[(2, 2)];
        votes += weights.map_or(1.0, |ws| ws[i]) * w.signum();
    }
    if votes < 0.0 {
        h = -h;
    }
    Ok(h)
}

/// Σ wᵢ (r₁r₁ᵀ + r₂r₂ᵀ) over the [`homography_rows`] of the Hartley-normalised points with
/// positive weight, and the two normalisations; `None` when either point set has no scale.
///
/// Normalised over the points used, unweighted (weights set the residuals' importance, not the
/// conditioning). With c = (x_c, y_c, 1) and C = ccᵀ the rows are (0, −c, y_d c) and
/// (c, 0, −x_d c), so the 3×3 blocks of the sum are C, C, −x_d C, −y_d C and (x_d² + y_d²) C:
/// 24 sums of monomials of the centred points, scaled to the normalisation afterwards.
fn homography_scatter(
    current: &[[f64; 2]],
    desired: &[[f64; 2]],
    weights: Option<&[f64]>,
) -> Option<(Scatter9, Normalization, Normalization)> {
    let (mc, md, n) = support_centroids(current, desired, weights)?;
    let (mut sums, dist_c, dist_d) = dispatch_wide!(homography_sums(
            current: &[[f64; 2]],
            desired: &[[f64; 2]],
            weights: Option<&[f64]>,
            mc: [f64; 2],
            md: [f64; 2],
        ) -> Sums<4>);
    let mean = |sum: f64| sum / n;
    let nc = Normalization::from_centroid(mc, mean(dist_c))?;
    let nd = Normalization::from_centroid(md, mean(dist_d))?;
    let (sc, sd) = (nc.scale(), nd.scale());
    let pc = [1.0, sc, sc * sc];
    let pd = [1.0, sd, sd, sd * sd];
    for (g, row) in sums.iter_mut().enumerate() {
        for (b, s) in row.iter_mut().enumerate() {
            *s *= pd[g] * pc[DEGREE[b]];
        }
    }
    let mut m = [[0.0; 9]; 9];
    for j in 0..3 {
        for l in 0..3 {
            let k = PAIR[j][l];
            m[j][l] = sums[0][k];
            m[3 + j][3 + l] = sums[0][k];
            m[j][6 + l] = -sums[1][k];
            m[3 + j][6 + l] = -sums[2][k];
            m[6 + j][6 + l] = sums[3][k];
        }
    }
    Some((Scatter9::from_upper(m), nc, nd))
}

/// The pass of [`homography_scatter`] after the centroids: `sums[g][b]` = Σ w·g·monomial_b(c)
/// for g = 1, x_d, y_d, x_d² + y_d², and the sums of the distances to the centroids.
#[inline(always)]
fn homography_sums(
    current: &[[f64; 2]],
    desired: &[[f64; 2]],
    weights: Option<&[f64]>,
    mc: [f64; 2],
    md: [f64; 2],
) -> Sums<4> {
    monomial_sums(current, desired, weights, mc, md, |w, dx, dy| {
        [w, w * dx, w * dy, w * (dx * dx + dy * dy)]
    })
}

/// Normalised 4-point homography on exactly four correspondences.
pub fn four_point(current: &[[f64; 2]], desired: &[[f64; 2]]) -> Result<Matrix3<f64>> {
    if current.len() != 4 || desired.len() != 4 {
        return Err(Error::InvalidInput(
            "the 4-point solver takes exactly 4 correspondences".into(),
        ));
    }
    check_finite(current, desired)?;
    let degenerate = || Error::Degenerate("collinear or coincident points".into());
    let nc = Normalization::hartley(current, None).ok_or_else(degenerate)?;
    let nd = Normalization::hartley(desired, None).ok_or_else(degenerate)?;
    let mut c = [[0.0; 2]; 4];
    let mut d = [[0.0; 2]; 4];
    for i in 0..4 {
        c[i] = nc.apply(current[i]);
        d[i] = nd.apply(desired[i]);
    }
    let h = four_point_raw(&c, &d).ok_or_else(degenerate)?;
    let h = normalize_frobenius(&(nd.inverse * h * nc.transform)).ok_or_else(degenerate)?;
    orient(h, current).ok_or_else(degenerate)
}

/// `H · (x, y, 1)`.
#[inline]
pub fn map_homogeneous(h: &Matrix3<f64>, p: [f64; 2]) -> Vector3<f64> {
    h * Vector3::new(p[0], p[1], 1.0)
}
