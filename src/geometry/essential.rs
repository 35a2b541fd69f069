//! The essential matrix of calibrated cameras: RANSAC with the 5-point solver, refinement on
//! the essential manifold, and the relative pose with the cheirality test.
//!
//! # Convention
//!
//! Normalised coordinates `x̂ = undistort(K⁻¹·pixel)`, points1 = current, points2 = desired
//! (OpenCV's order, as for F): `x̂_dᵀ · E · x̂_c = 0`, `E = [t]ₓ·R` with
//! `X_desired = R · X_current + t` (`desired_from_current`: the current camera is the
//! reference, R and t map its coordinates into the desired camera's). This is what OpenCV's
//! `recoverPose(E, points1 = current, points2 = desired)` returns. In undistorted pixels
//! `F = K_d⁻ᵀ·E·K_c⁻¹`; the current epipole is `K_c·Rᵀ·t`, the desired one `K_d·t`.
//!
//! # Scoring
//!
//! E is an F of normalised coordinates, so RANSAC runs the F driver's machinery unchanged
//! (`ransac`: seeded samples, SPRT, LO, the same [`HypothesisScorer`], CPU or GPU) on the
//! normalised points with the pixel threshold divided by the mean focal length (as OpenCV's
//! `findEssentialMat` does): the Sampson distance in normalised units times f is the pixel one
//! for square pixels. Only the minimal solver (5 points), the projection of every refit onto
//! the essential manifold (singular values (1, 1, 0)) and the final refinement differ.

use nalgebra::{Matrix3, Rotation3, SMatrix, SVector, Vector3};

use super::camera::PinholeCamera;
use super::distortion::CalibratedCamera;
use super::gold_standard::MlLoss;
use super::linalg::{normalize_frobenius, svd3};
use super::ransac::estimate_normalised_essential;
use super::scorer::HypothesisScorer;
use super::two_view::{Degeneracy, RansacConfig, TwoView};
use crate::{Error, Result};

/// The relative pose from an essential matrix.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RelativePose {
    /// R of `X_desired = R·X_current + t`.
    pub rotation: Matrix3<f64>,
    /// Unit t of the same (the scale is not observable from two views).
    pub translation: Vector3<f64>,
    /// Correspondences triangulated in front of both cameras under (R, t).
    pub in_front: usize,
}

/// An essential-matrix fit.
#[derive(Debug, Clone, PartialEq)]
pub struct EssentialFit {
    /// The RANSAC result on normalised coordinates: `matrix` is E (unit Frobenius norm), the
    /// epipoles are normalised-homogeneous (`E·e_c = 0`, `Eᵀ·e_d = 0`), `model` is
    /// `Fundamental` because E is scored as the F of normalised coordinates.
    pub two_view: TwoView,
    /// `K_d⁻ᵀ·E·K_c⁻¹`, unit Frobenius norm: the F of the undistorted pixels.
    pub fundamental: Matrix3<f64>,
    /// The relative pose, when the verdict is `Degeneracy::None`.
    pub pose: Option<RelativePose>,
    /// The inlier threshold in normalised units that RANSAC used.
    pub threshold_normalised: f64,
}

/// E by RANSAC from raw (distorted) pixel correspondences and the two cameras; the threshold
/// of `config` is in pixels.
pub fn estimate_essential(
    current_px: &[[f64; 2]],
    desired_px: &[[f64; 2]],
    camera_current: &CalibratedCamera,
    camera_desired: &CalibratedCamera,
    config: &RansacConfig,
    scorer: &mut dyn HypothesisScorer,
) -> Result<EssentialFit> {
    config.validate()?;
    let current = camera_current.normalise_all(current_px)?;
    let desired = camera_desired.normalise_all(desired_px)?;
    let focal = 0.5 * (camera_current.mean_focal_px() + camera_desired.mean_focal_px());
    let mut cfg = config.clone();
    cfg.threshold_px = config.threshold_px / focal;
    // K = I in normalised coordinates: the rotation test on the dominant homography is exact.
    cfg.camera = Some(PinholeCamera::new(1.0, 1.0, 0.0, 0.0, 1, 1)?);
    cfg.uncertainty = false;
    let two_view = estimate_normalised_essential(&current, &desired, &cfg, scorer)?;
    let e = two_view.matrix;
    let kc_inv = camera_current.pinhole.k_inv();
    let kd_inv = camera_desired.pinhole.k_inv();
    let fundamental = normalize_frobenius(&(kd_inv.transpose() * e * kc_inv)).unwrap_or(e);
    let pose = if two_view.degeneracy == Degeneracy::None {
        let (c, d): (Vec<[f64; 2]>, Vec<[f64; 2]>) = (0..current.len())
            .filter(|&i| two_view.inliers[i])
            .map(|i| (current[i], desired[i]))
            .unzip();
        recover_pose(&e, &c, &d).ok()
    } else {
        None
    };
    Ok(EssentialFit {
        two_view,
        fundamental,
        pose,
        threshold_normalised: cfg.threshold_px,
    })
}

/// The closest essential matrix (singular values equal, third zero), unit Frobenius norm.
pub fn project_to_essential(m: &Matrix3<f64>) -> Option<Matrix3<f64>> {
    let (u, s, v) = svd3(m)?;
    if !(s[1] > 0.0) {
        return None;
    }
    let d = Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, 0.0));
    normalize_frobenius(&(u * d * v.transpose()))
}

/// The four (R, t) an essential matrix factors into: R ∈ {U·W·Vᵀ, U·Wᵀ·Vᵀ}, t = ±u₃.
fn decompose(e: &Matrix3<f64>) -> Option<[(Matrix3<f64>, Vector3<f64>); 4]> {
    let (mut u, _, mut v) = svd3(e)?;
    if u.determinant() < 0.0 {
        u = -u;
    }
    if v.determinant() < 0.0 {
        v = -v;
    }
    let w = Matrix3::new(0.0, -1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0);
    let r1 = u * w * v.transpose();
    let r2 = u * w.transpose() * v.transpose();
    let t: Vector3<f64> = u.column(2).into_owned();
    Some([(r1, t), (r1, -t), (r2, t), (r2, -t)])
}

/// Depths (along the rays, current and desired) of the midpoint triangulation of one
/// correspondence under (R, t); `None` for parallel rays.
fn depths(r: &Matrix3<f64>, t: &Vector3<f64>, c: [f64; 2], d: [f64; 2]) -> Option<(f64, f64)> {
    // λ_d·x_d = λ_c·R·x_c + t, least squares in (λ_c, λ_d).
    let a = r * Vector3::new(c[0], c[1], 1.0);
    let b = Vector3::new(d[0], d[1], 1.0);
    let (aa, ab, bb) = (a.dot(&a), a.dot(&b), b.dot(&b));
    let det = ab * ab - aa * bb;
    if det.abs() < 1e-14 * aa * bb {
        return None;
    }
    let (at, bt) = (a.dot(t), b.dot(t));
    // minimise |λ_c a − λ_d b + t|²
    let lc = (bb * at - ab * bt) / det;
    let ld = (ab * at - aa * bt) / det;
    Some((lc, ld))
}

/// Points further than this (in units of the baseline) count as at infinity: their sign is
/// noise, as OpenCV's `recoverPose` distance threshold (50) also says.
const FAR_DEPTH: f64 = 50.0;

/// (R, unit t) from E and correspondences in normalised coordinates (OpenCV's
/// `recoverPose`): of the four factorisations the one with the most points triangulated in
/// front of both cameras (positive depth below 50 baselines), ties to the first.
pub fn recover_pose(
    e: &Matrix3<f64>,
    current: &[[f64; 2]],
    desired: &[[f64; 2]],
) -> Result<RelativePose> {
    super::validate::check_same_length(current, desired)?;
    let candidates = decompose(e).ok_or_else(|| {
        Error::Degenerate("the essential matrix has no SVD (non-finite entries)".into())
    })?;
    let mut best: Option<RelativePose> = None;
    for (r, t) in candidates {
        let in_front = current
            .iter()
            .zip(desired)
            .filter(|(&c, &d)| {
                depths(&r, &t, c, d).is_some_and(|(lc, ld)| {
                    lc > 0.0 && ld > 0.0 && lc < FAR_DEPTH && ld < FAR_DEPTH
                })
            })
            .count();
        if best.is_none_or(|b| in_front > b.in_front) {
            best = Some(RelativePose {
                rotation: r,
                translation: t.normalize(),
                in_front,
            });
        }
    }
    match best {
        Some(b) if b.in_front > 0 => Ok(b),
        _ => Err(Error::Degenerate(
            "no correspondence triangulates in front of both cameras".into(),
        )),
    }
}

/// Signed Sampson residual e/√g and its gradient in the 5 manifold parameters at (R, t):
/// δE/δωₖ = [t]ₓ·R·[eₖ]ₓ (R ← R·exp([ω]ₓ)), δE/δaₖ = [bₖ]ₓ·R (t ← t + Σ aₖ·bₖ, renormalised).
fn residual_and_gradient(
    e: &Matrix3<f64>,
    de: &[Matrix3<f64>; 5],
    c: [f64; 2],
    d: [f64; 2],
) -> Option<(f64, SVector<f64, 5>)> {
    let xc = Vector3::new(c[0], c[1], 1.0);
    let xd = Vector3::new(d[0], d[1], 1.0);
    let l = e * xc;
    let m = e.transpose() * xd;
    let err = xd.dot(&l);
    let g = l.x * l.x + l.y * l.y + m.x * m.x + m.y * m.y;
    if !(g > 0.0) {
        return None;
    }
    let sg = g.sqrt();
    let mut grad = SVector::<f64, 5>::zeros();
    for (k, dk) in de.iter().enumerate() {
        let dl = dk * xc;
        let dm = dk.transpose() * xd;
        let derr = xd.dot(&dl);
        let dg = 2.0 * (l.x * dl.x + l.y * dl.y + m.x * dm.x + m.y * dm.y);
        grad[k] = derr / sg - 0.5 * err * dg / (g * sg);
    }
    Some((err / sg, grad))
}

fn tangent_basis(t: &Vector3<f64>) -> [Vector3<f64>; 2] {
    let helper = if t.x.abs() < 0.9 {
        Vector3::x()
    } else {
        Vector3::y()
    };
    let b1 = t.cross(&helper).normalize();
    let b2 = t.cross(&b1);
    [b1, b2]
}

fn cost_of(
    r: &Matrix3<f64>,
    t: &Vector3<f64>,
    c: &[[f64; 2]],
    d: &[[f64; 2]],
    loss: MlLoss,
) -> f64 {
    let e = t.cross_matrix() * r;
    c.iter()
        .zip(d)
        .map(|(&c, &d)| {
            let (err, g) = super::distances::sampson_parts(&e, c, d);
            let r2 = if g > 0.0 { err * err / g } else { 0.0 };
            match loss {
                MlLoss::Squared => r2,
                MlLoss::Cauchy { scale_px } => {
                    let s2 = scale_px * scale_px;
                    s2 * (r2 / s2).ln_1p()
                }
            }
        })
        .sum()
}

/// Levenberg–Marquardt on the essential manifold (R ∈ SO(3), unit t: 5 parameters) of the
/// Sampson distances of the given correspondences (normalised coordinates; the Cauchy scale
/// in normalised units too), from `start`. E stays exactly essential; returns it with unit
/// Frobenius norm and the sign of `start`, or `None` for too few points or a degenerate start.
pub fn refine_essential(
    start: &Matrix3<f64>,
    current: &[[f64; 2]],
    desired: &[[f64; 2]],
    iterations: usize,
    loss: MlLoss,
) -> Option<Matrix3<f64>> {
    if current.len() < 6 || current.len() != desired.len() {
        return None;
    }
    let [(mut r, mut t), ..] = decompose(start)?;
    let inv_s2 = match loss {
        MlLoss::Squared => 0.0,
        MlLoss::Cauchy { scale_px } => 1.0 / (scale_px * scale_px),
    };
    let mut cost = cost_of(&r, &t, current, desired, loss);
    let mut lambda = 1e-3;
    for _ in 0..iterations {
        let tx = t.cross_matrix();
        let basis = tangent_basis(&t);
        let de: [Matrix3<f64>; 5] = [
            tx * r * Vector3::x().cross_matrix(),
            tx * r * Vector3::y().cross_matrix(),
            tx * r * Vector3::z().cross_matrix(),
            basis[0].cross_matrix() * r,
            basis[1].cross_matrix() * r,
        ];
        let e = tx * r;
        let mut jtj = SMatrix::<f64, 5, 5>::zeros();
        let mut jtr = SVector::<f64, 5>::zeros();
        for (&c, &d) in current.iter().zip(desired) {
            let Some((res, grad)) = residual_and_gradient(&e, &de, c, d) else {
                continue;
            };
            // IRLS weight of the Cauchy loss: ρ'(r²) = 1/(1 + r²/s²).
            let w = 1.0 / (1.0 + res * res * inv_s2);
            jtj += grad * grad.transpose() * w;
            jtr += grad * (res * w);
        }
        let mut improved = false;
        for _ in 0..10 {
            let mut a = jtj;
            for k in 0..5 {
                a[(k, k)] += lambda * jtj[(k, k)].max(1e-12);
            }
            let Some(step) = a.cholesky().map(|ch| ch.solve(&(-jtr))) else {
                lambda *= 10.0;
                continue;
            };
            let r_new = r * Rotation3::new(Vector3::new(step[0], step[1], step[2])).matrix();
            let t_new = (t + basis[0] * step[3] + basis[1] * step[4]).normalize();
            let c_new = cost_of(&r_new, &t_new, current, desired, loss);
            if c_new < cost {
                let gain = cost - c_new;
                r = r_new;
                t = t_new;
                cost = c_new;
                lambda = (lambda * 0.1).max(1e-12);
                improved = gain > 1e-12 * cost;
                break;
            }
            lambda *= 10.0;
        }
        if !improved {
            break;
        }
    }
    let e = normalize_frobenius(&(t.cross_matrix() * r))?;
    let sign = if e.dot(start) < 0.0 { -1.0 } else { 1.0 };
    Some(e * sign)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn recover_pose_picks_the_factorisation_in_front() {
        let r = *Rotation3::from_euler_angles(0.05, 0.1, -0.02).matrix();
        let t = Vector3::new(0.2, -0.1, 1.0).normalize();
        let (mut c, mut d) = (Vec::new(), Vec::new());
        for k in 0..20 {
            let x = Vector3::new(
                (k % 5) as f64 * 0.3 - 0.6,
                (k / 5) as f64 * 0.2 - 0.3,
                4.0 + k as f64 * 0.1,
            );
            let y = r * x + t;
            c.push([x.x / x.z, x.y / x.z]);
            d.push([y.x / y.z, y.y / y.z]);
        }
        let e = t.cross_matrix() * r;
        for sign in [1.0, -1.0] {
            let pose = recover_pose(&(e * sign), &c, &d).unwrap();
            assert!((pose.rotation - r).norm() < 1e-9);
            assert!((pose.translation - t).norm() < 1e-9);
            assert_eq!(pose.in_front, 20);
        }
    }
}
