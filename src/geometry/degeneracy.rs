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
//!   structure of H = K R K⁻¹ (scaled to det 1): its eigenvalues all have modulus 1, and H − I
//!   is 0 (no rotation) or has rank 2 (R − I has two equal singular values; a conjugation
//!   keeps the rank). A plane seen across a translation, H = I + t nᵀ/d, fails the first when
//!   nᵀt ≠ 0 and the second always: with t parallel to a fronto-parallel plane every
//!   eigenvalue is 1 too, but H − I = t nᵀ/d has rank 1. The rank is read in the
//!   normalised coordinates of the points (a similarity, which keeps eigenvalues and ranks),
//!   where the conjugating K is well conditioned, so the two singular values of a rotation stay
//!   within a small factor of each other.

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
/// and H − I either negligible (within `tolerance` of H) or of rank 2 (its second singular
/// value at least `RANK2_RATIO` of the first) in the coordinates of `normalization` (the
/// points' normalisation, used on both sides: T·H·T⁻¹).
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
            let d = m - Matrix3::identity();
            if d.norm() <= tolerance * m.norm() {
                return true;
            }
            let s = d.singular_values();
            let mut s: Vec<f64> = s.iter().copied().collect();
            s.sort_by(|a, b| b.total_cmp(a));
            s[1] >= RANK2_RATIO * s[0]
        }
    }
}

/// The least ratio of the two larger singular values of T·(H − I)·T⁻¹ for a rotation: about
/// 1/f'² for a pan, f' the focal length in normalised units (0.1 for f ≈ 2.2 times the points'
/// mean distance from their centre, 0.01 at 7 times: a 25° field of view on points that fill
/// the image), more about other axes; a translation over a fronto-parallel plane gives the
/// noise level (rank 1, about 10⁻³ at 0.5 px noise). Narrower fields of view need the camera.
pub const RANK2_RATIO: f64 = 0.01;
