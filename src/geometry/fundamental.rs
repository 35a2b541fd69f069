//! Fundamental-matrix solvers: normalised 8-point (weighted, for IRLS), 7-point, rank 2.
//!
//! Convention (OpenCV's order, design.md): `x_desiredᵀ · F · x_current = 0` with homogeneous
//! pixels. So `F · x_current` is the epipolar line in the desired image, `Fᵀ · x_desired` the
//! one in the current image, `F · e_current = 0`, `Fᵀ · e_desired = 0`. F and Fᵀ both have rank
//! 2, so a transposed F looks just as plausible: a transpose bug is silent, and
//! `tests/geometry/geometry_solvers.rs` tests the convention against a scene with known R, t.

use nalgebra::Matrix3;

use super::linalg::{
    mat3_from_row_major, normalize_frobenius, null_space_9, rank2_truncation, Scatter9,
};
use super::normalize::{
    dispatch_wide, monomial_sums, monomials, support_centroids, Normalization, Sums, DEGREE, PAIR,
};
use super::validate::{check_finite, check_same_length};
use crate::{Error, Result};

/// Row of the linear system for one correspondence: `row · vec(F) = x_dᵀ F x_c`, with `vec`
/// row-major.
#[inline]
pub fn epipolar_row(current: [f64; 2], desired: [f64; 2]) -> [f64; 9] {
    let [xc, yc] = current;
    let [xd, yd] = desired;
    [xd * xc, xd * yc, xd, yd * xc, yd * yc, yd, xc, yc, 1.0]
}

/// The closest rank-2 matrix in Frobenius norm (third singular value set to zero), unit
/// Frobenius norm, by a Jacobi SVD accurate near a zero singular value (see `linalg`). `None`
/// for non-finite input or a matrix of rank < 2.
pub fn enforce_rank2(f: &Matrix3<f64>) -> Option<Matrix3<f64>> {
    let (r, s) = rank2_truncation(f)?;
    if !(s[1] > 1e-12 * s[0]) {
        return None;
    }
    normalize_frobenius(&r)
}

fn check_pair(current: &[[f64; 2]], desired: &[[f64; 2]], needed: usize) -> Result<()> {
    check_same_length(current, desired)?;
    if current.len() < needed {
        return Err(Error::TooFewCorrespondences {
            needed,
            got: current.len(),
        });
    }
    check_finite(current, desired)?;
    Ok(())
}

/// Normalised 8-point algorithm, least squares over all given correspondences, followed by
/// rank-2 enforcement. Unit Frobenius norm.
pub fn eight_point(current: &[[f64; 2]], desired: &[[f64; 2]]) -> Result<Matrix3<f64>> {
    eight_point_weighted(current, desired, None)
}

/// Weighted normalised 8-point: minimises Σ wᵢ (x_dᵢᵀ F x_cᵢ)² in normalised coordinates.
/// Points with weight 0 are ignored; at least 8 must have positive weight.
pub fn eight_point_weighted(
    current: &[[f64; 2]],
    desired: &[[f64; 2]],
    weights: Option<&[f64]>,
) -> Result<Matrix3<f64>> {
    check_pair(current, desired, 8)?;
    if let Some(w) = weights {
        if w.len() != current.len() || w.iter().any(|v| !(v.is_finite() && *v >= 0.0)) {
            return Err(Error::InvalidInput(
                "weights must be finite, non-negative, one per correspondence".into(),
            ));
        }
    }
    eight_point_prevalidated(current, desired, weights)
}

/// [`eight_point_weighted`] for input already known to be valid (finite points, equal
/// lengths, finite non-negative weights), e.g. IRLS's selection: skips those passes.
pub(crate) fn eight_point_prevalidated(
    current: &[[f64; 2]],
    desired: &[[f64; 2]],
    weights: Option<&[f64]>,
) -> Result<Matrix3<f64>> {
    let used = weights.map_or(current.len(), |w| w.iter().filter(|&&v| v > 0.0).count());
    if used < 8 {
        return Err(Error::TooFewCorrespondences {
            needed: 8,
            got: used,
        });
    }
    let degenerate = || Error::Degenerate("the correspondences do not determine F".into());
    let (scatter, nc, nd) = epipolar_scatter(current, desired, weights).ok_or_else(degenerate)?;
    let v = scatter.smallest_eigenvector().ok_or_else(degenerate)?;
    let f_norm = enforce_rank2(&mat3_from_row_major(&v)).ok_or_else(degenerate)?;
    let f = nd.transform.transpose() * f_norm * nc.transform;
    normalize_frobenius(&f).ok_or_else(degenerate)
}

/// Σ wᵢ rᵢrᵢᵀ over the rows [`epipolar_row`] of the Hartley-normalised points with positive
/// weight, and the two normalisations; `None` when either point set has no scale.
///
/// The normalisation is over the points used, unweighted: weights change the residuals'
/// importance, not the conditioning (a weighted centroid lets a few heavy points set the
/// scale). One pass after the centroids does both the mean distances and the sums: rᵢ is
/// x_d ⊗ x_c, so rᵢrᵢᵀ = (x_d x_dᵀ) ⊗ (x_c x_cᵀ) has 36 distinct entries, products of the
/// monomials of the centred points; normalising afterwards scales each by powers of the scales.
fn epipolar_scatter(
    current: &[[f64; 2]],
    desired: &[[f64; 2]],
    weights: Option<&[f64]>,
) -> Option<(Scatter9, Normalization, Normalization)> {
    let (mc, md, n) = support_centroids(current, desired, weights)?;
    let (mut sums, dist_c, dist_d) = dispatch_wide!(epipolar_sums(
            current: &[[f64; 2]],
            desired: &[[f64; 2]],
            weights: Option<&[f64]>,
            mc: [f64; 2],
            md: [f64; 2],
        ) -> Sums<6>);
    let mean = |sum: f64| sum / n;
    let nc = Normalization::from_centroid(mc, mean(dist_c))?;
    let nd = Normalization::from_centroid(md, mean(dist_d))?;
    let (sc, sd) = (nc.scale(), nd.scale());
    let (pc, pd) = ([1.0, sc, sc * sc], [1.0, sd, sd * sd]);
    for (a, row) in sums.iter_mut().enumerate() {
        for (b, s) in row.iter_mut().enumerate() {
            *s *= pd[DEGREE[a]] * pc[DEGREE[b]];
        }
    }
    let mut m = [[0.0; 9]; 9];
    for i in 0..3 {
        for j in 0..3 {
            for k in 0..3 {
                for l in 0..3 {
                    m[3 * i + j][3 * k + l] = sums[PAIR[i][k]][PAIR[j][l]];
                }
            }
        }
    }
    Some((Scatter9::from_upper(m), nc, nd))
}

/// The pass of [`epipolar_scatter`] after the centroids: the 6×6 monomial sums (desired
/// monomials times current ones) and the sums of the distances to the centroids.
#[inline(always)]
fn epipolar_sums(
    current: &[[f64; 2]],
    desired: &[[f64; 2]],
    weights: Option<&[f64]>,
    mc: [f64; 2],
    md: [f64; 2],
) -> Sums<6> {
    monomial_sums(current, desired, weights, mc, md, |w, dx, dy| {
        monomials(dx, dy).map(|m| w * m)
    })
}

/// 7-point algorithm on exactly seven correspondences, in the coordinates given (the caller
/// normalises; RANSAC normalises all points once). Returns the 1 to 3 real solutions of
/// det(α F₁ + (1 − α) F₂) = 0, each rank 2 and of unit Frobenius norm; empty for a
/// degenerate sample.
pub fn seven_point_raw(current: &[[f64; 2]; 7], desired: &[[f64; 2]; 7]) -> Vec<Matrix3<f64>> {
    let mut rows = [[0.0; 9]; 7];
    for i in 0..7 {
        rows[i] = epipolar_row(current[i], desired[i]);
    }
    let Some([n1, n2]) = null_space_9::<7, 2>(&rows) else {
        return Vec::new();
    };
    let f1 = mat3_from_row_major(&n1);
    let f2 = mat3_from_row_major(&n2);
    let d = f1 - f2;
    // det(F2 + x·D) is a cubic in x: four samples determine it exactly.
    let p = |x: f64| (f2 + d * x).determinant();
    let (p0, p1, pm1, p2) = (p(0.0), p(1.0), p(-1.0), p(2.0));
    let c0 = p0;
    let c2 = 0.5 * (p1 + pm1) - c0;
    let odd = 0.5 * (p1 - pm1); // c3 + c1
    let c3 = (p2 - 4.0 * c2 - c0 - 2.0 * odd) / 6.0;
    let c1 = odd - c3;
    let mut out = Vec::with_capacity(3);
    let (roots, count) = cubic_roots(c3, c2, c1, c0);
    for &x in &roots[..count] {
        if let Some(f) = normalize_frobenius(&(f2 + d * x)) {
            out.push(f);
        }
    }
    out
}

/// 7-point algorithm with Hartley normalisation of the seven points.
pub fn seven_point(current: &[[f64; 2]], desired: &[[f64; 2]]) -> Result<Vec<Matrix3<f64>>> {
    check_pair(current, desired, 7)?;
    if current.len() != 7 {
        return Err(Error::InvalidInput(format!(
            "the 7-point solver takes exactly 7 correspondences, got {}",
            current.len()
        )));
    }
    let degenerate = || Error::Degenerate("coincident points".into());
    let nc = Normalization::hartley(current, None).ok_or_else(degenerate)?;
    let nd = Normalization::hartley(desired, None).ok_or_else(degenerate)?;
    let mut c = [[0.0; 2]; 7];
    let mut d = [[0.0; 2]; 7];
    for i in 0..7 {
        c[i] = nc.apply(current[i]);
        d[i] = nd.apply(desired[i]);
    }
    Ok(seven_point_raw(&c, &d)
        .into_iter()
        .filter_map(|f| normalize_frobenius(&(nd.transform.transpose() * f * nc.transform)))
        .collect())
}

/// Real roots of c3·x³ + c2·x² + c1·x + c0, polished by Newton steps. Degrades to the quadratic
/// or linear case when leading coefficients vanish.
pub fn solve_cubic(c3: f64, c2: f64, c1: f64, c0: f64) -> Vec<f64> {
    let (roots, count) = cubic_roots(c3, c2, c1, c0);
    roots[..count].to_vec()
}

/// Up to three roots, on the stack.
#[derive(Default)]
struct Roots {
    x: [f64; 3],
    len: usize,
}

impl Roots {
    fn push(&mut self, v: f64) {
        if self.len < 3 {
            self.x[self.len] = v;
            self.len += 1;
        }
    }
}

/// [`solve_cubic`] without the allocation: the roots and how many there are.
fn cubic_roots(c3: f64, c2: f64, c1: f64, c0: f64) -> ([f64; 3], usize) {
    let scale = c3.abs().max(c2.abs()).max(c1.abs()).max(c0.abs());
    if !(scale > 0.0) || !scale.is_finite() {
        return ([0.0; 3], 0);
    }
    let (c3, c2, c1, c0) = (c3 / scale, c2 / scale, c1 / scale, c0 / scale);
    let mut roots = Roots::default();
    if c3.abs() < 1e-12 {
        if c2.abs() < 1e-12 {
            if c1.abs() > 1e-12 {
                roots.push(-c0 / c1);
            }
        } else {
            let disc = c1 * c1 - 4.0 * c2 * c0;
            if disc >= 0.0 {
                let q = -0.5 * (c1 + c1.signum() * disc.sqrt());
                roots.push(q / c2);
                if q != 0.0 {
                    roots.push(c0 / q);
                }
            }
        }
    } else {
        let (b, c, d) = (c2 / c3, c1 / c3, c0 / c3);
        let p = c - b * b / 3.0;
        let q = 2.0 * b * b * b / 27.0 - b * c / 3.0 + d;
        let disc = 0.25 * q * q + p * p * p / 27.0;
        let shift = -b / 3.0;
        if disc > 0.0 {
            let s = disc.sqrt();
            roots.push((-0.5 * q + s).cbrt() + (-0.5 * q - s).cbrt() + shift);
        } else {
            let r = (-p / 3.0).max(0.0).sqrt();
            let arg = if r > 0.0 {
                (-0.5 * q / (r * r * r)).clamp(-1.0, 1.0)
            } else {
                0.0
            };
            let phi = arg.acos();
            for k in 0..3 {
                let t = phi / 3.0 - std::f64::consts::TAU * k as f64 / 3.0;
                roots.push(2.0 * r * t.cos() + shift);
            }
        }
    }
    let mut out = ([0.0; 3], 0);
    for &r in &roots.x[..roots.len] {
        let mut x = r;
        for _ in 0..2 {
            let f = ((c3 * x + c2) * x + c1) * x + c0;
            let df = (3.0 * c3 * x + 2.0 * c2) * x + c1;
            if df != 0.0 {
                let step = f / df;
                if step.is_finite() {
                    x -= step;
                }
            }
        }
        if x.is_finite() {
            out.0[out.1] = x;
            out.1 += 1;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cubic_roots() {
        // (x − 1)(x + 2)(x − 3) = x³ − 2x² − 5x + 6
        let mut r = solve_cubic(1.0, -2.0, -5.0, 6.0);
        r.sort_by(f64::total_cmp);
        assert_eq!(r.len(), 3);
        for (a, b) in r.iter().zip([-2.0, 1.0, 3.0]) {
            assert!((a - b).abs() < 1e-12);
        }
        let r = solve_cubic(1.0, 0.0, 1.0, -2.0); // x³ + x − 2: one real root at 1
        assert_eq!(r.len(), 1);
        assert!((r[0] - 1.0).abs() < 1e-12);
        let r = solve_cubic(0.0, 1.0, -3.0, 2.0); // quadratic: 1, 2
        assert_eq!(r.len(), 2);
    }

    #[test]
    fn wide_and_plain_scatter_sums_are_bit_identical() {
        let mut rng = crate::geometry::rng::CounterRng::new(4, 4);
        let pts = |rng: &mut crate::geometry::rng::CounterRng| -> Vec<[f64; 2]> {
            (0..203)
                .map(|_| [640.0 * rng.unit_f64(), 480.0 * rng.unit_f64()])
                .collect()
        };
        let (current, desired) = (pts(&mut rng), pts(&mut rng));
        let w: Vec<f64> = (0..203)
            .map(|i| if i % 5 == 0 { 0.0 } else { rng.unit_f64() })
            .collect();
        let weights = Some(&w[..]);
        let (mc, md, _) = support_centroids(&current, &desired, weights).unwrap();
        let plain = epipolar_sums(&current, &desired, weights, mc, md);
        let (current, desired) = (&current[..], &desired[..]);
        let wide = dispatch_wide!(epipolar_sums(
            current: &[[f64; 2]],
            desired: &[[f64; 2]],
            weights: Option<&[f64]>,
            mc: [f64; 2],
            md: [f64; 2],
        ) -> Sums<6>);
        assert_eq!(plain, wide);
        // And the scatter agrees with the plain 9×9 outer products of the normalised rows.
        let (scatter, nc, nd) = epipolar_scatter(current, desired, weights).unwrap();
        let mut reference = Scatter9::default();
        for i in 0..current.len() {
            if w[i] > 0.0 {
                reference.add(
                    &epipolar_row(nc.apply(current[i]), nd.apply(desired[i])),
                    w[i],
                );
            }
        }
        let (a, b) = (
            scatter.smallest_eigenvector(),
            reference.smallest_eigenvector(),
        );
        let (a, b) = (a.unwrap(), b.unwrap());
        let d: f64 = a.iter().zip(&b).map(|(x, y)| (x - y).powi(2)).sum();
        assert!(d.sqrt() < 1e-12, "{}", d.sqrt());
    }
}
