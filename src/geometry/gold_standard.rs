//! Maximum-likelihood refinement of F: Levenberg–Marquardt on the Sampson distances of the
//! inliers, over a minimal rank-2 parametrisation (Bartoli & Sturm's orthonormal
//! representation F = U·diag(1, σ, 0)·Vᵀ, 7 degrees of freedom).
//!
//! The linear (reweighted 8-point) refits minimise an algebraic error and then project onto
//! rank 2, which moves the epipoles; here the rank constraint holds at every step, so what is
//! minimised is exactly the geometric error the threshold is stated in. Coordinates are
//! Hartley-normalised for conditioning; the Sampson distances are measured in pixels.

use nalgebra::{Matrix3, Rotation3, SMatrix, SVector, Vector3};

use super::distances::sampson_sq;
use super::linalg::svd3;
use super::normalize::{dispatch_wide, Normalization};

/// F (pixel coordinates) refined to a local minimum of Σ Sampson² over the given points, or
/// `None` if the input is unusable (then keep the input F). The result has rank 2 exactly.
pub fn refine_fundamental(
    f: &Matrix3<f64>,
    current: &[[f64; 2]],
    desired: &[[f64; 2]],
    max_iterations: usize,
) -> Option<Matrix3<f64>> {
    if current.len() < 8 || current.len() != desired.len() {
        return None;
    }
    let n = current.len();
    let nc = Normalization::hartley(current, None)?;
    let nd = Normalization::hartley(desired, None)?;
    // F_pixel = Tdᵀ · F_norm · Tc, so F_norm = Td⁻ᵀ · F_pixel · Tc⁻¹.
    let to_pixel = |fnorm: &Matrix3<f64>| nd.transform.transpose() * fnorm * nc.transform;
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
    let base = Base { u, v };
    let model = |p: &SVector<f64, 7>| to_pixel(&base.matrix(p));
    let cost = |p: &SVector<f64, 7>| -> f64 {
        let f = model(p);
        dispatch_wide!(sampson_cost(f: Matrix3<f64>, current: &[[f64; 2]], desired: &[[f64; 2]]) -> f64)
    };
    let mut p = SVector::<f64, 7>::zeros();
    p[6] = s[1] / s[0];
    let mut current_cost = cost(&p);
    if !current_cost.is_finite() {
        return None;
    }
    // Residuals at p and at p ± h·e_k, one row of n per evaluation (reused every iteration).
    let mut rows = vec![0.0; 15 * n];
    let mut lambda = 1e-3;
    for _ in 0..max_iterations {
        // Numerical Jacobian of |Sampson| residuals (central differences).
        let h = 1e-7;
        for (e, out) in rows.chunks_exact_mut(n).enumerate() {
            let mut q = p;
            if e > 0 {
                let k = (e - 1) / 2;
                q[k] += if e % 2 == 1 { h } else { -h };
            }
            let f = model(&q);
            dispatch_wide!(abs_sampson_into(
                f: Matrix3<f64>,
                current: &[[f64; 2]],
                desired: &[[f64; 2]],
                out: &mut [f64],
            ) -> ());
        }
        let (jtj, jtr) = {
            let rows = &rows[..];
            dispatch_wide!(normal_equations(rows: &[f64], n: usize, h: f64) -> Normal)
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
    let f = model(&p);
    let norm = f.norm();
    (norm > 0.0 && norm.is_finite()).then(|| f / norm)
}

type Normal = (SMatrix<f64, 7, 7>, SVector<f64, 7>);

/// Σ Sampson² in four lanes (a single running sum is one long chain of dependent adds).
#[inline(always)]
fn sampson_cost(f: Matrix3<f64>, current: &[[f64; 2]], desired: &[[f64; 2]]) -> f64 {
    let mut lanes = [0.0; 4];
    for (i, (&c, &d)) in current.iter().zip(desired).enumerate() {
        lanes[i % 4] += sampson_sq(&f, c, d);
    }
    (lanes[0] + lanes[1]) + (lanes[2] + lanes[3])
}

#[inline(always)]
fn abs_sampson_into(f: Matrix3<f64>, current: &[[f64; 2]], desired: &[[f64; 2]], out: &mut [f64]) {
    for ((r, &c), &d) in out.iter_mut().zip(current).zip(desired) {
        *r = sampson_sq(&f, c, d).sqrt();
    }
}

/// JᵀJ and Jᵀr from the residual rows of [`refine_fundamental`] (row 0 at p, rows 2k+1 and
/// 2k+2 at p ± h·e_k), accumulated point by point: 35 independent sums, not 35 dot products
/// each one dependent chain.
#[inline(always)]
#[allow(clippy::needless_range_loop)] // (a, b) index pairs of a symmetric matrix
fn normal_equations(rows: &[f64], n: usize, h: f64) -> Normal {
    let mut jtj = [[0.0; 7]; 7];
    let mut jtr = [0.0; 7];
    let inv = 1.0 / (2.0 * h);
    for i in 0..n {
        let r = rows[i];
        let j: [f64; 7] =
            std::array::from_fn(|k| (rows[(2 * k + 1) * n + i] - rows[(2 * k + 2) * n + i]) * inv);
        for a in 0..7 {
            jtr[a] += j[a] * r;
            for b in a..7 {
                jtj[a][b] += j[a] * j[b];
            }
        }
    }
    let mut m = SMatrix::<f64, 7, 7>::zeros();
    for a in 0..7 {
        for b in a..7 {
            m[(a, b)] = jtj[a][b];
            m[(b, a)] = jtj[a][b];
        }
    }
    (m, SVector::from(jtr))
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
            let f = refine_fundamental(&f0, &s.current, &s.desired, 30).unwrap();
            let cost = |f: &Matrix3<f64>| sampson_cost(*f, &s.current, &s.desired);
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
        let plain = normal_equations(&rows, n, 1e-7);
        let (rows, h) = (&rows[..], 1e-7);
        let wide = dispatch_wide!(normal_equations(rows: &[f64], n: usize, h: f64) -> Normal);
        assert_eq!(plain, wide);
    }
}
