//! Maximum-likelihood refinement of F: Levenberg–Marquardt on the Sampson distances of the
//! inliers, over a minimal rank-2 parametrisation (Bartoli & Sturm's orthonormal
//! representation F = U·diag(1, σ, 0)·Vᵀ, 7 degrees of freedom), and the first-order
//! covariance of F and of its epipoles at the refined F.
//!
//! The linear (reweighted 8-point) refits minimise an algebraic error and then project onto
//! rank 2, which moves the epipoles; here the rank constraint holds at every step, so what is
//! minimised is exactly the geometric error the threshold is stated in. Coordinates are
//! Hartley-normalised for conditioning; the Sampson distances are measured in pixels.
//!
//! **Loss.** Squared Sampson distance, or Cauchy's ρ(r²) = s²·ln(1 + r²/s²) with scale s
//! (iteratively reweighted: each Gauss–Newton step weights point i by ρ'(rᵢ²) = 1/(1 + rᵢ²/s²)).
//! Real matches are not Gaussian: keypoints from coarse pyramid levels and near-misses of the
//! matcher sit inside a 1-px threshold with errors several times the typical one, and a
//! quadratic cost lets them pull F (PoseLib refines with the same loss for the same reason).
//!
//! **Covariance.** With Jᵢ the gradient of residual i in the 7 parameters and ψ(r) the
//! loss's influence function at the optimum, Cov(p) = H⁺·B·H⁺ with H = Σ ψ'(rᵢ)·JᵢᵀJᵢ and
//! B = Σ ψ(rᵢ)²/(1 − hᵢ)²·JᵢᵀJᵢ, hᵢ the leverage of point i (the sandwich estimator of an
//! M-estimator, HC3 form: right for a weighted loss, and it takes the residual scale from the
//! data instead of an assumed noise level). H⁺ is a pseudo-inverse: at σ = 1 two of the seven
//! parameters (the rotations about the null directions) act alike, a direction no epipole
//! depends on. The epipoles are functions of the parameters alone (e_c = Tc⁻¹·V·e₃,
//! e_d = Td⁻¹·U·e₃), so their covariance follows by the chain rule.

use nalgebra::{Matrix2, Matrix3, Rotation3, SMatrix, SVector, Vector3};

use super::camera::PinholeCamera;
use super::linalg::svd3;
use super::normalize::{dispatch_wide, Normalization};
use super::two_view::EpipoleUncertainty;

/// The cost the ML refinement minimises over the Sampson distances r (px).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum MlLoss {
    /// Σ r².
    Squared,
    /// Σ s²·ln(1 + r²/s²), s = `scale_px`.
    Cauchy {
        /// Scale s of the loss (px): residuals well above it count about logarithmically.
        scale_px: f64,
    },
}

impl MlLoss {
    /// 1/s² (0 for the squared loss: the weight 1/(1 + r²/s²) is then 1).
    fn inv_scale2(self) -> f64 {
        match self {
            MlLoss::Squared => 0.0,
            MlLoss::Cauchy { scale_px } => 1.0 / (scale_px * scale_px),
        }
    }
}

/// F (pixel coordinates) refined to a local minimum of the loss over the given points, or
/// `None` if the input is unusable (then keep the input F). The result has rank 2 exactly.
pub fn refine_fundamental(
    f: &Matrix3<f64>,
    current: &[[f64; 2]],
    desired: &[[f64; 2]],
    max_iterations: usize,
    loss: MlLoss,
) -> Option<Matrix3<f64>> {
    let problem = Problem::new(f, current, desired)?;
    let n = current.len();
    let inv_s2 = loss.inv_scale2();
    let cost = |p: &SVector<f64, 7>| -> f64 {
        let f = problem.model(p);
        dispatch_wide!(loss_cost(
            f: Matrix3<f64>,
            current: &[[f64; 2]],
            desired: &[[f64; 2]],
            inv_s2: f64,
        ) -> f64)
    };
    let mut p = problem.start();
    let mut current_cost = cost(&p);
    if !current_cost.is_finite() {
        return None;
    }
    // Residuals at p and at p ± h·e_k, one row of n per evaluation (reused every iteration).
    let mut rows = vec![0.0; 15 * n];
    let mut weights = vec![1.0; n];
    let mut lambda = 1e-3;
    for _ in 0..max_iterations {
        problem.residual_rows(&p, &mut rows);
        loss_weights(&rows[..n], inv_s2, &mut weights);
        let (jtj, jtr) = {
            let (rows, weights, h) = (&rows[..], &weights[..], JACOBIAN_STEP);
            dispatch_wide!(normal_equations(rows: &[f64], weights: &[f64], n: usize, h: f64) -> Normal)
        };
        let mut improved = false;
        for _ in 0..10 {
            let mut damped = jtj;
            for k in 0..7 {
                damped[(k, k)] *= 1.0 + lambda;
            }
            let Some(step) = damped.cholesky().map(|c| c.solve(&(-jtr))) else {
                lambda *= 10.0;
                continue;
            };
            let candidate = p + step;
            let candidate_cost = cost(&candidate);
            if candidate_cost.is_finite() && candidate_cost < current_cost {
                let relative = (current_cost - candidate_cost) / current_cost.max(1e-300);
                p = candidate;
                current_cost = candidate_cost;
                lambda = (lambda * 0.3).max(1e-12);
                improved = relative > 1e-10;
                break;
            }
            lambda *= 10.0;
        }
        if !improved {
            break;
        }
    }
    let f = problem.model(&p);
    let norm = f.norm();
    (norm > 0.0 && norm.is_finite()).then(|| f / norm)
}

/// The first-order covariance of F (unit Frobenius norm, pixel coordinates) and of its two
/// epipoles at `f`, from the residuals of the given points (the inliers) under `loss`: see the
/// module doc. Angles are of the epipole's direction K⁻¹e when `camera` is given, else of the
/// unit pixel-homogeneous epipole (the vector `TwoView` reports). `None` when the points do not
/// determine it (fewer than 8, or a singular problem). First order: it holds where the
/// residuals are small against the scene (not for a baseline within the noise).
pub fn epipole_uncertainty(
    f: &Matrix3<f64>,
    current: &[[f64; 2]],
    desired: &[[f64; 2]],
    loss: MlLoss,
    camera: Option<&PinholeCamera>,
) -> Option<EpipoleUncertainty> {
    let problem = Problem::new(f, current, desired)?;
    let n = current.len();
    let p = problem.start();
    let mut rows = vec![0.0; 15 * n];
    problem.residual_rows(&p, &mut rows);
    let inv_s2 = loss.inv_scale2();
    let (rows, inv_s2) = (&rows[..], inv_s2);
    let h = dispatch_wide!(hessian(rows: &[f64], inv_s2: f64, n: usize) -> SMatrix<f64, 7, 7>);
    let h_pinv = symmetric_pinv(&h)?;
    let b = meat(rows, inv_s2, n, &h_pinv);
    let cov_p = h_pinv * b * h_pinv;
    if !cov_p.iter().all(|v| v.is_finite()) {
        return None;
    }
    let k_inv = camera.map(|c| c.k_inv()).unwrap_or_else(Matrix3::identity);
    let f0 = problem.model(&p);
    let f_unit = |q: &SVector<f64, 7>| -> SVector<f64, 9> {
        let m = problem.model(q);
        let m = m / m.norm();
        // Sign kept next to F at p (F and −F are one model).
        let m = if m.dot(&f0) < 0.0 { -m } else { m };
        SVector::<f64, 9>::from_iterator(m.transpose().iter().copied())
    };
    let j_f = numeric_jacobian(&p, f_unit);
    let f_cov = j_f * cov_p * j_f.transpose();
    let direction = |e: Vector3<f64>, reference: &Vector3<f64>| -> Vector3<f64> {
        let d = (k_inv * e).normalize();
        if d.dot(reference) < 0.0 {
            -d
        } else {
            d
        }
    };
    let side = |epipole: &dyn Fn(&SVector<f64, 7>) -> Vector3<f64>| -> (f64, Option<Matrix2<f64>>) {
        let reference = (k_inv * epipole(&p)).normalize();
        let j_dir = numeric_jacobian(&p, |q| direction(epipole(q), &reference));
        let cov_dir = j_dir * cov_p * j_dir.transpose();
        let std_deg = cov_dir.trace().max(0.0).sqrt().to_degrees();
        let e = epipole(&p);
        let finite =
            e[2].abs() > 1e-12 * e.norm() && (e[0] / e[2]).abs() < 1e7 && (e[1] / e[2]).abs() < 1e7;
        let pixel_cov = finite.then(|| {
            let j_pix = numeric_jacobian(&p, |q| {
                let e = epipole(q);
                nalgebra::Vector2::new(e[0] / e[2], e[1] / e[2])
            });
            j_pix * cov_p * j_pix.transpose()
        });
        (std_deg, pixel_cov)
    };
    let (current_std_deg, current_pixel_cov) = side(&|q| problem.epipole_current(q));
    let (desired_std_deg, desired_pixel_cov) = side(&|q| problem.epipole_desired(q));
    let out = EpipoleUncertainty {
        current_std_deg,
        desired_std_deg,
        current_pixel_cov,
        desired_pixel_cov,
        f_cov,
    };
    (current_std_deg.is_finite() && desired_std_deg.is_finite()).then_some(out)
}

/// Central-difference Jacobian of `g` at `p` (parameters are rotation angles and a ratio of
/// singular values, all of order 1).
fn numeric_jacobian<const R: usize>(
    p: &SVector<f64, 7>,
    g: impl Fn(&SVector<f64, 7>) -> SVector<f64, R>,
) -> SMatrix<f64, R, 7> {
    let step = 1e-6;
    let mut j = SMatrix::<f64, R, 7>::zeros();
    for k in 0..7 {
        let (mut a, mut b) = (*p, *p);
        a[k] += step;
        b[k] -= step;
        j.set_column(k, &((g(&a) - g(&b)) / (2.0 * step)));
    }
    j
}

/// Pseudo-inverse of a symmetric matrix on its positive part (eigenvalues below 1e-10 of the
/// largest dropped, negative ones too: a Cauchy cost may curve down along a direction no
/// inlier pins, and no covariance is claimed there).
fn symmetric_pinv(m: &SMatrix<f64, 7, 7>) -> Option<SMatrix<f64, 7, 7>> {
    let eig = m.symmetric_eigen();
    let max = eig.eigenvalues.iter().copied().fold(0.0, f64::max);
    if !(max > 0.0 && max.is_finite()) {
        return None;
    }
    let inv = eig
        .eigenvalues
        .map(|v| if v > 1e-10 * max { 1.0 / v } else { 0.0 });
    Some(eig.eigenvectors * SMatrix::from_diagonal(&inv) * eig.eigenvectors.transpose())
}

/// The refinement problem on a set of points: normalisations, the rotations the parameters
/// perturb, and the points.
struct Problem<'a> {
    nc: Normalization,
    nd: Normalization,
    base: Base,
    start_ratio: f64,
    current: &'a [[f64; 2]],
    desired: &'a [[f64; 2]],
}

impl<'a> Problem<'a> {
    fn new(f: &Matrix3<f64>, current: &'a [[f64; 2]], desired: &'a [[f64; 2]]) -> Option<Self> {
        if current.len() < 8 || current.len() != desired.len() {
            return None;
        }
        let nc = Normalization::hartley(current, None)?;
        let nd = Normalization::hartley(desired, None)?;
        // F_pixel = Tdᵀ · F_norm · Tc, so F_norm = Td⁻ᵀ · F_pixel · Tc⁻¹.
        let f_norm = nd.inverse.transpose() * f * nc.inverse;
        let (mut u, s, mut v) = svd3(&f_norm)?;
        if !(s[0] > 0.0) || !s.iter().all(|x| x.is_finite()) {
            return None;
        }
        // Proper rotations (a sign flip of F is immaterial).
        if u.determinant() < 0.0 {
            u = -u;
        }
        if v.determinant() < 0.0 {
            v = -v;
        }
        Some(Self {
            nc,
            nd,
            base: Base { u, v },
            start_ratio: s[1] / s[0],
            current,
            desired,
        })
    }

    fn start(&self) -> SVector<f64, 7> {
        let mut p = SVector::<f64, 7>::zeros();
        p[6] = self.start_ratio;
        p
    }

    fn model(&self, p: &SVector<f64, 7>) -> Matrix3<f64> {
        self.nd.transform.transpose() * self.base.matrix(p) * self.nc.transform
    }

    /// `F · e = 0`: e = Tc⁻¹·(V·R_v)·e₃.
    fn epipole_current(&self, p: &SVector<f64, 7>) -> Vector3<f64> {
        let rv = Rotation3::new(Vector3::new(p[3], p[4], p[5]));
        self.nc.inverse * (self.base.v * rv.matrix()).column(2)
    }

    /// `Fᵀ · e = 0`: e = Td⁻¹·(U·R_u)·e₃.
    fn epipole_desired(&self, p: &SVector<f64, 7>) -> Vector3<f64> {
        let ru = Rotation3::new(Vector3::new(p[0], p[1], p[2]));
        self.nd.inverse * (self.base.u * ru.matrix()).column(2)
    }

    /// Signed Sampson residuals at p (row 0) and at p ± h·e_k (rows 2k+1, 2k+2).
    fn residual_rows(&self, p: &SVector<f64, 7>, rows: &mut [f64]) {
        let n = self.current.len();
        let (current, desired) = (self.current, self.desired);
        for (e, out) in rows.chunks_exact_mut(n).enumerate() {
            let mut q = *p;
            if e > 0 {
                let k = (e - 1) / 2;
                q[k] += if e % 2 == 1 {
                    JACOBIAN_STEP
                } else {
                    -JACOBIAN_STEP
                };
            }
            let f = self.model(&q);
            dispatch_wide!(signed_sampson_into(
                f: Matrix3<f64>,
                current: &[[f64; 2]],
                desired: &[[f64; 2]],
                out: &mut [f64],
            ) -> ());
        }
    }
}

/// Step of the central differences of the residual Jacobian.
const JACOBIAN_STEP: f64 = 1e-7;

type Normal = (SMatrix<f64, 7, 7>, SVector<f64, 7>);

/// Σ ρ(r²) in four lanes (a single running sum is one long chain of dependent adds); the
/// squared loss when `inv_s2` is 0.
#[inline(always)]
fn loss_cost(f: Matrix3<f64>, current: &[[f64; 2]], desired: &[[f64; 2]], inv_s2: f64) -> f64 {
    let mut lanes = [0.0; 4];
    if inv_s2 == 0.0 {
        for (i, (&c, &d)) in current.iter().zip(desired).enumerate() {
            lanes[i % 4] += sampson_sq_inline(&f, c, d);
        }
    } else {
        for (i, (&c, &d)) in current.iter().zip(desired).enumerate() {
            lanes[i % 4] += (sampson_sq_inline(&f, c, d) * inv_s2).ln_1p();
        }
        lanes.iter_mut().for_each(|l| *l /= inv_s2);
    }
    (lanes[0] + lanes[1]) + (lanes[2] + lanes[3])
}

#[inline(always)]
fn sampson_sq_inline(f: &Matrix3<f64>, c: [f64; 2], d: [f64; 2]) -> f64 {
    let (e, g) = super::distances::sampson_parts(f, c, d);
    if g > 0.0 {
        e * e / g
    } else {
        f64::INFINITY
    }
}

/// The loss weights ρ'(r²) = 1/(1 + r²/s²) of the residuals `r`.
fn loss_weights(r: &[f64], inv_s2: f64, weights: &mut [f64]) {
    for (w, r) in weights.iter_mut().zip(r) {
        *w = 1.0 / (1.0 + r * r * inv_s2);
    }
}

#[inline(always)]
fn signed_sampson_into(
    f: Matrix3<f64>,
    current: &[[f64; 2]],
    desired: &[[f64; 2]],
    out: &mut [f64],
) {
    for ((r, &c), &d) in out.iter_mut().zip(current).zip(desired) {
        let (e, g) = super::distances::sampson_parts(&f, c, d);
        *r = if g > 0.0 { e / g.sqrt() } else { f64::INFINITY };
    }
}

/// JᵀWJ and JᵀWr from the residual rows of [`refine_fundamental`] (row 0 at p, rows 2k+1 and
/// 2k+2 at p ± h·e_k), accumulated point by point: 35 independent sums, not 35 dot products
/// each one dependent chain.
#[inline(always)]
#[allow(clippy::needless_range_loop)] // (a, b) index pairs of a symmetric matrix
fn normal_equations(rows: &[f64], weights: &[f64], n: usize, h: f64) -> Normal {
    let mut jtj = [[0.0; 7]; 7];
    let mut jtr = [0.0; 7];
    let inv = 1.0 / (2.0 * h);
    for i in 0..n {
        let (r, w) = (rows[i], weights[i]);
        let j: [f64; 7] =
            std::array::from_fn(|k| (rows[(2 * k + 1) * n + i] - rows[(2 * k + 2) * n + i]) * inv);
        for a in 0..7 {
            let wa = w * j[a];
            jtr[a] += wa * r;
            for b in a..7 {
                jtj[a][b] += wa * j[b];
            }
        }
    }
    (symmetric(&jtj), SVector::from(jtr))
}

/// Gradient of residual i in the parameters, from the residual rows (central differences).
#[inline(always)]
fn gradient(rows: &[f64], n: usize, i: usize) -> [f64; 7] {
    let inv = 1.0 / (2.0 * JACOBIAN_STEP);
    std::array::from_fn(|k| (rows[(2 * k + 1) * n + i] - rows[(2 * k + 2) * n + i]) * inv)
}

/// ψ(r) and ψ'(r) of the loss (ψ = r·w(r), the influence function): r and 1 for the squared
/// loss, r/(1 + r²/s²) and (1 − r²/s²)/(1 + r²/s²)² for Cauchy's.
#[inline(always)]
fn influence(r: f64, inv_s2: f64) -> (f64, f64) {
    let u = r * r * inv_s2;
    let w = 1.0 / (1.0 + u);
    (w * r, (1.0 - u) * w * w)
}

/// H = Σ ψ'(rᵢ)·JᵢᵀJᵢ, the Hessian of the cost (Gauss–Newton). ψ', not the IRLS weight w: with
/// w the covariance of a Cauchy fit comes out 20 % low.
#[inline(always)]
#[allow(clippy::needless_range_loop)]
fn hessian(rows: &[f64], inv_s2: f64, n: usize) -> SMatrix<f64, 7, 7> {
    let mut h = [[0.0; 7]; 7];
    for i in 0..n {
        let j = gradient(rows, n, i);
        let (_, dpsi) = influence(rows[i], inv_s2);
        for a in 0..7 {
            for c in a..7 {
                h[a][c] += dpsi * j[a] * j[c];
            }
        }
    }
    symmetric(&h)
}

/// B = Σ ψ(rᵢ)²/(1 − hᵢ)²·JᵢᵀJᵢ with the leverage hᵢ = ψ'(rᵢ)·Jᵢ·H⁺·Jᵢᵀ (MacKinnon & White's
/// HC3). A point with high leverage (a correspondence near an epipole, or a false match that
/// happens to lie within the threshold there) pulls the fit to itself, so its residual
/// understates its noise; dividing by (1 − hᵢ)² undoes that.
#[allow(clippy::needless_range_loop)]
fn meat(rows: &[f64], inv_s2: f64, n: usize, h_pinv: &SMatrix<f64, 7, 7>) -> SMatrix<f64, 7, 7> {
    let mut b = [[0.0; 7]; 7];
    for i in 0..n {
        let j = gradient(rows, n, i);
        let (psi, dpsi) = influence(rows[i], inv_s2);
        let jv = SVector::<f64, 7>::from(j);
        let leverage = (dpsi * (jv.transpose() * h_pinv * jv)[0]).clamp(0.0, 0.9);
        let scale = psi * psi / ((1.0 - leverage) * (1.0 - leverage));
        for a in 0..7 {
            for c in a..7 {
                b[a][c] += scale * j[a] * j[c];
            }
        }
    }
    symmetric(&b)
}

#[allow(clippy::needless_range_loop)]
fn symmetric(upper: &[[f64; 7]; 7]) -> SMatrix<f64, 7, 7> {
    let mut m = SMatrix::<f64, 7, 7>::zeros();
    for a in 0..7 {
        for b in a..7 {
            m[(a, b)] = upper[a][b];
            m[(b, a)] = upper[a][b];
        }
    }
    m
}

/// The rotations the 7 parameters perturb: F = U·Rᵤ·diag(1, σ, 0)·(V·Rᵥ)ᵀ.
struct Base {
    u: Matrix3<f64>,
    v: Matrix3<f64>,
}

impl Base {
    fn matrix(&self, p: &SVector<f64, 7>) -> Matrix3<f64> {
        let ru = Rotation3::new(Vector3::new(p[0], p[1], p[2]));
        let rv = Rotation3::new(Vector3::new(p[3], p[4], p[5]));
        let u = self.u * ru.matrix();
        let v = self.v * rv.matrix();
        u * Matrix3::from_diagonal(&Vector3::new(1.0, p[6], 0.0)) * v.transpose()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::fundamental::eight_point;
    use crate::geometry::synthetic::{named_motions, SceneSpec};

    #[test]
    fn refinement_lowers_the_sampson_cost_and_keeps_rank_2() {
        for (name, motion) in named_motions() {
            let s = SceneSpec::new(motion, 300, 0.0, 7).generate();
            let f0 = eight_point(&s.current, &s.desired).unwrap();
            let f = refine_fundamental(&f0, &s.current, &s.desired, 30, MlLoss::Squared).unwrap();
            let cost = |f: &Matrix3<f64>| loss_cost(*f, &s.current, &s.desired, 0.0);
            assert!(
                cost(&f) <= cost(&f0),
                "{name}: {} > {}",
                cost(&f),
                cost(&f0)
            );
            assert!(cost(&f) <= cost(&s.f_true) * 1.001, "{name}");
            let (_, sv, _) = svd3(&f).unwrap();
            assert!(sv[2] < 1e-12 * sv[0], "{name}: rank {sv:?}");
            assert!((f.norm() - 1.0).abs() < 1e-12);
        }
    }

    #[test]
    fn wide_and_plain_normal_equations_are_bit_identical() {
        let mut rng = crate::geometry::rng::CounterRng::new(2, 9);
        let n = 101;
        let rows: Vec<f64> = (0..15 * n).map(|_| rng.normal()).collect();
        let weights: Vec<f64> = (0..n).map(|_| rng.unit_f64()).collect();
        let plain = normal_equations(&rows, &weights, n, 1e-7);
        let (rows, weights, h) = (&rows[..], &weights[..], 1e-7);
        let wide = dispatch_wide!(normal_equations(rows: &[f64], weights: &[f64], n: usize, h: f64) -> Normal);
        assert_eq!(plain, wide);
    }
}
