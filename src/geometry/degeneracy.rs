//! Degenerate configurations of two-view geometry.
//!
//! * **Dominant plane (DEGENSAC, Chum et al. 2005).** If five or more of the seven points of a
//!   sample lie on one plane, the 7-point F fits that plane's homography H and any F = [e']ₓH
//!   explains the plane: a wrong F with a high score. The test: build H from F and three sample
//!   points (Hartley & Zisserman, result 13.6) for five triplets; if one H maps ≥ 5 of the 7
//!   points, refit F by plane-and-parallax, F = [e']ₓH with e' the intersection of the lines
//!   (H x_c) × x_d of two off-plane correspondences.
//! * **Planar scene / pure rotation.** After the fit: if all but a handful of the inliers fit
//!   one homography, F is not determined by the data. When that homography is conjugate to a
//!   rotation (pure rotation, zero baseline: H = K R K⁻¹) the epipoles do not exist; otherwise the
//!   scene is planar. With the camera K the test is K⁻¹HK orthogonal. Without K it is the
//!   structure of H = K R K⁻¹ (scaled to det 1), not the size of its eigenvalues alone: H then
//!   keeps the image of the absolute conic, Hᵀ·ω·H = ω for the positive definite
//!   ω = (K Kᵀ)⁻¹. So H is a rotation's when the linear map ω ↦ Hᵀ·ω·H − ω on symmetric
//!   matrices has a (near) null space that holds a positive definite matrix. A plane seen
//!   across a translation fails it even where every eigenvalue has modulus 1: for a
//!   translation t parallel to the plane (a stereo rig before a wall, a chessboard tilted about
//!   the baseline, the floor), H = I + t nᵀ/d, and the matrices it keeps satisfy ω·t = 0:
//!   singular, never positive definite. The camera is assumed to have square pixels and no
//!   skew (ω₀₀ = ω₁₁, ω₀₁ = 0): a verged stereo rig (a small yaw with the baseline) before a
//!   plane tilted about the baseline keeps some conic to first order, a skewed one. The test
//!   runs in the points' normalised coordinates
//!   (T·H·T⁻¹, a similarity: eigenvalues and the existence of ω are kept), where the
//!   conjugating K is well conditioned.

use nalgebra::{Matrix3, Vector3};

use super::camera::PinholeCamera;
use super::distances::transfer_error_sq;
use super::epipole::epipole_desired;
use super::homography::dlt;
use super::linalg::normalize_frobenius;
use super::normalize::Normalization;

/// The five triplets of a 7-point sample that DEGENSAC tests.
pub const DEGENSAC_TRIPLETS: [[usize; 3]; 5] =
    [[0, 1, 2], [3, 4, 5], [0, 1, 6], [3, 4, 6], [2, 5, 6]];

#[inline]
fn hom(p: [f64; 2]) -> Vector3<f64> {
    Vector3::new(p[0], p[1], 1.0)
}

/// The homography induced by the plane through three scene points, compatible with F
/// (H = A − e'(M⁻¹b)ᵀ with A = [e']ₓF). `None` if the three current points are collinear or F
/// has no epipole.
pub fn homography_from_fundamental(
    f: &Matrix3<f64>,
    current: [[f64; 2]; 3],
    desired: [[f64; 2]; 3],
) -> Option<Matrix3<f64>> {
    let e = epipole_desired(f)?;
    let a = e.cross_matrix() * f;
    let m = Matrix3::from_rows(&[
        hom(current[0]).transpose(),
        hom(current[1]).transpose(),
        hom(current[2]).transpose(),
    ]);
    let m_inv = m.try_inverse()?;
    let mut b = Vector3::zeros();
    for i in 0..3 {
        let xd = hom(desired[i]);
        let xe = xd.cross(&e);
        let denom = xe.norm_squared();
        if !(denom > 0.0) {
            return None;
        }
        b[i] = xd.cross(&(a * hom(current[i]))).dot(&xe) / denom;
    }
    let h = a - e * (m_inv * b).transpose();
    normalize_frobenius(&h)
}

/// DEGENSAC's test on a 7-point sample: the homography (from some triplet) that maps at least
/// five of the seven points within `threshold_px`, if any.
pub fn sample_plane(
    f: &Matrix3<f64>,
    current: &[[f64; 2]; 7],
    desired: &[[f64; 2]; 7],
    threshold_px: f64,
) -> Option<Matrix3<f64>> {
    let t2 = threshold_px * threshold_px;
    for tri in DEGENSAC_TRIPLETS {
        let c = [current[tri[0]], current[tri[1]], current[tri[2]]];
        let d = [desired[tri[0]], desired[tri[1]], desired[tri[2]]];
        let Some(h) = homography_from_fundamental(f, c, d) else {
            continue;
        };
        // Both signs: transfer_error_sq treats w ≤ 0 as infinitely far.
        for h in [h, -h] {
            let on = (0..7)
                .filter(|&i| transfer_error_sq(&h, current[i], desired[i]) <= t2)
                .count();
            if on >= 5 {
                return Some(h);
            }
        }
    }
    None
}

/// Refines a homography by DLT on the correspondences it maps within `threshold_px`
/// (a few rounds; stops when fewer than 4 remain).
pub fn refine_homography(
    h: &Matrix3<f64>,
    current: &[[f64; 2]],
    desired: &[[f64; 2]],
    candidates: Option<&[bool]>,
    threshold_px: f64,
    rounds: usize,
) -> Matrix3<f64> {
    let t2 = threshold_px * threshold_px;
    let mut h = *h;
    for _ in 0..rounds {
        let weights: Vec<f64> = (0..current.len())
            .map(|i| {
                let allowed = candidates.is_none_or(|c| c[i]);
                if allowed && transfer_error_sq(&h, current[i], desired[i]) <= t2 {
                    1.0
                } else {
                    0.0
                }
            })
            .collect();
        match dlt(current, desired, Some(&weights)) {
            Ok(next) => h = next,
            Err(_) => break,
        }
    }
    h
}

/// Plane-and-parallax F = [e']ₓH from two off-plane correspondences; `None` when their
/// parallax lines are (nearly) parallel or degenerate.
pub fn fundamental_from_plane_and_parallax(
    h: &Matrix3<f64>,
    off_plane: [([f64; 2], [f64; 2]); 2],
) -> Option<Matrix3<f64>> {
    let l0 = (h * hom(off_plane[0].0)).cross(&hom(off_plane[0].1));
    let l1 = (h * hom(off_plane[1].0)).cross(&hom(off_plane[1].1));
    let (n0, n1) = (l0.norm(), l1.norm());
    if !(n0 > 0.0 && n1 > 0.0) {
        return None;
    }
    let e = (l0 / n0).cross(&(l1 / n1));
    if !(e.norm() > 1e-9) {
        return None;
    }
    normalize_frobenius(&(e.cross_matrix() * h))
}

/// Whether H is (up to scale) conjugate to a rotation: K⁻¹HK orthogonal when K is known,
/// otherwise (module doc) all eigenvalues of H of equal modulus within `tolerance` (relative),
/// and either H ≈ I (within `tolerance`) or a positive definite ω with Hᵀ·ω·H ≈ ω, in the
/// coordinates of `normalization` (the points' normalisation, used on both sides: T·H·T⁻¹).
pub fn is_rotation_homography(
    h: &Matrix3<f64>,
    camera: Option<&PinholeCamera>,
    normalization: &Normalization,
    tolerance: f64,
) -> bool {
    let m = match camera {
        Some(c) => c.k_inv() * h * c.k(),
        None => normalization.transform * h * normalization.inverse,
    };
    let det = m.determinant();
    if !(det.abs() > 0.0) || !det.is_finite() {
        return false;
    }
    let m = m / det.cbrt();
    match camera {
        Some(_) => (m.transpose() * m - Matrix3::identity()).norm() <= tolerance,
        None => {
            let moduli: Vec<f64> = m.complex_eigenvalues().iter().map(|z| z.norm()).collect();
            let max = moduli.iter().copied().fold(0.0, f64::max);
            let min = moduli.iter().copied().fold(f64::INFINITY, f64::min);
            if !(min > 0.0 && max / min - 1.0 <= tolerance) {
                return false;
            }
            if (m - Matrix3::identity()).norm() <= tolerance * m.norm() {
                return true;
            }
            keeps_a_positive_definite_conic(&m, tolerance)
        }
    }
}

/// The least ratio of the smallest to the largest eigenvalue magnitude of a conic ω that
/// counts as positive definite: ω = (K Kᵀ)⁻¹ in normalised coordinates has about 1/f'² (f' the
/// focal length in normalised units: 0.02 for f ≈ 5 times the points' mean distance from
/// their centre, a 30° field of view on points that fill the image), while the conics a
/// translation homography keeps are singular up to the noise (about 10⁻³ at 0.5 px).
pub const CONIC_DEFINITENESS: f64 = 5e-3;

/// Whether the near null space of ω ↦ mᵀ·ω·m − ω (its two smallest singular values, both
/// within `tolerance` of the largest: a rotation keeps a pencil of conics) holds the positive
/// definite ω of a camera with square pixels and no skew.
fn keeps_a_positive_definite_conic(m: &Matrix3<f64>, tolerance: f64) -> bool {
    use nalgebra::{SMatrix, SVector};
    const PAIRS: [(usize, usize); 6] = [(0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2)];
    let conic = |v: &SVector<f64, 6>| {
        let mut w = Matrix3::zeros();
        for (k, &(i, j)) in PAIRS.iter().enumerate() {
            w[(i, j)] = v[k];
            w[(j, i)] = v[k];
        }
        w
    };
    let mut a = SMatrix::<f64, 6, 6>::zeros();
    for k in 0..6 {
        let mut e = SVector::<f64, 6>::zeros();
        e[k] = 1.0;
        let w = conic(&e);
        let l = m.transpose() * w * m - w;
        for (r, &(i, j)) in PAIRS.iter().enumerate() {
            a[(r, k)] = l[(i, j)];
        }
    }
    let svd = a.svd(false, true);
    let Some(v_t) = svd.v_t else {
        return false;
    };
    let top = svd.singular_values.max();
    if !(top > 0.0 && top.is_finite()) {
        return false;
    }
    // A rotation keeps exactly a pencil of conics: the two smallest singular values.
    let mut order: Vec<usize> = (0..6).collect();
    order.sort_by(|&x, &y| svd.singular_values[x].total_cmp(&svd.singular_values[y]));
    if svd.singular_values[order[1]] > tolerance * top {
        return false;
    }
    let null: Vec<SVector<f64, 6>> = order[..2].iter().map(|&k| v_t.row(k).transpose()).collect();
    // The camera has square pixels and no skew: ω ∝ [[1, 0, −cx], [0, 1, −cy], [·, ·, ·]],
    // two linear conditions (ω₀₀ = ω₁₁, ω₀₁ = 0) that pick one conic from the null space. A
    // translation whose homography happens to keep some conic (a verged stereo rig before a
    // plane tilted about its baseline keeps one to first order) keeps a skewed one.
    let n = SMatrix::<f64, 6, 3>::from_fn(|r, k| null.get(k).map_or(0.0, |v| v[r]));
    let c = SMatrix::<f64, 2, 6>::from_row_slice(&[
        1.0, -1.0, 0.0, 0.0, 0.0, 0.0, //
        0.0, 0.0, 0.0, 1.0, 0.0, 0.0,
    ]);
    let cn = c * n;
    // The combination (within the null vectors found) closest to those conditions.
    let k = null.len();
    let gram = (cn.transpose() * cn).fixed_view::<3, 3>(0, 0).into_owned();
    let eig = gram.symmetric_eigen();
    let best = (0..k)
        .min_by(|&x, &y| eig.eigenvalues[x].total_cmp(&eig.eigenvalues[y]))
        .unwrap_or(0);
    let coefficients = eig.eigenvectors.column(best);
    let v = n * coefficients;
    let w = conic(&v);
    let scale = 0.5 * (w[(0, 0)].abs() + w[(1, 1)].abs());
    if !(scale > 0.0) {
        return false;
    }
    let square = (w[(0, 0)] - w[(1, 1)]).abs() <= CAMERA_SHAPE_TOLERANCE * scale
        && w[(0, 1)].abs() <= CAMERA_SHAPE_TOLERANCE * scale;
    let e = w.symmetric_eigenvalues();
    let (lo, hi) = (e.min(), e.max());
    let (small, big) = if hi <= 0.0 { (-hi, -lo) } else { (lo, hi) };
    square && big > 0.0 && small >= CONIC_DEFINITENESS * big
}

/// How far (relative) the conic a rotation keeps may be from a square-pixel, zero-skew
/// camera's: noise and real lenses (aspect ratios within a few per cent).
pub const CAMERA_SHAPE_TOLERANCE: f64 = 0.1;
