//! Bitangents for the uncalibrated auto-epipolar laws (paper 001).
//!
//! Overlay the desired image on the current one: the bitangent of correspondence i is the line
//! lᵢ = x_cᵢ × x_dᵢ through its current and desired pixels. Under a pure translation the two
//! images are auto-epipolar (Huang–Faugeras): every bitangent passes through the common
//! epipole, so every D_ijk = det[lᵢ lⱼ lₖ] vanishes. When moreover the translation is parallel to
//! the image plane the epipole is at infinity and all bitangents are parallel.
//!
//! Normalisation, so that the measures depend neither on the pixel scale nor on the number of
//! points: the pixels of both images are mapped by one similarity (the centroid of all 2n
//! points to the origin, mean distance √2), each line is scaled to unit norm, and
//! * the determinant cost is the mean of D_ijk² over all C(n, 3) triples, computed exactly in
//!   O(n) by the Cauchy–Binet formula Σ_{i<j<k} det[lᵢ lⱼ lₖ]² = det(L Lᵀ) (L = [l₁ … lₙ]);
//!   it lies in [0, 1] and is zero exactly when all bitangents meet in one point;
//! * the parallelism measure is σ₂(Dᵢ)/√n of the n×2 matrix of unit line directions, in
//!   [0, 1/√2], zero exactly when all bitangents are parallel.

use nalgebra::{Matrix3, SymmetricEigen, Vector3};

use super::normalize::Normalization;
use super::validate::{check_finite, check_same_length};
use crate::{Error, Result};

/// The bitangents of a set of correspondences, in normalised coordinates.
#[derive(Debug, Clone)]
pub struct Bitangents {
    /// The similarity mapping pixels (both images) to the normalised frame.
    pub normalization: Normalization,
    /// Unit bitangent lines in the normalised frame, one per moving correspondence.
    pub lines: Vec<Vector3<f64>>,
    /// Index into the input of each line (correspondences that do not move have none).
    pub source: Vec<usize>,
}

impl Bitangents {
    /// Bitangents of the correspondences whose current and desired pixels differ (by more than
    /// 1e-9 of the normalised scale); at least 3 are needed for any measure.
    pub fn new(current: &[[f64; 2]], desired: &[[f64; 2]]) -> Result<Self> {
        check_same_length(current, desired)?;
        check_finite(current, desired)?;
        let all: Vec<[f64; 2]> = current.iter().chain(desired).copied().collect();
        let normalization = Normalization::hartley(&all, None)
            .ok_or_else(|| Error::Degenerate("all points coincide".into()))?;
        let mut lines = Vec::with_capacity(current.len());
        let mut source = Vec::with_capacity(current.len());
        for i in 0..current.len() {
            let c = normalization.apply(current[i]);
            let d = normalization.apply(desired[i]);
            if (c[0] - d[0]).hypot(c[1] - d[1]) <= 1e-9 {
                continue;
            }
            let l = Vector3::new(c[0], c[1], 1.0).cross(&Vector3::new(d[0], d[1], 1.0));
            lines.push(l / l.norm());
            source.push(i);
        }
        if lines.len() < 3 {
            return Err(Error::TooFewCorrespondences {
                needed: 3,
                got: lines.len(),
            });
        }
        Ok(Self {
            normalization,
            lines,
            source,
        })
    }

    /// Number of bitangents (moving correspondences).
    pub fn len(&self) -> usize {
        self.lines.len()
    }

    /// True when there are no bitangents (never for one built by [`Bitangents::new`], which
    /// needs 3).
    pub fn is_empty(&self) -> bool {
        self.lines.is_empty()
    }

    /// Bitangent i as a line in pixel coordinates (lines map by Tᵀ), unit norm.
    pub fn line_px(&self, i: usize) -> Vector3<f64> {
        let l = self.normalization.transform.transpose() * self.lines[i];
        l / l.norm()
    }

    /// Intersection of bitangents i and j in pixel coordinates, unit homogeneous (w = 0 when
    /// they are parallel).
    pub fn intersection_px(&self, i: usize, j: usize) -> Vector3<f64> {
        let p = self.normalization.inverse * self.lines[i].cross(&self.lines[j]);
        let n = p.norm();
        if n > 0.0 {
            p / n
        } else {
            p
        }
    }

    /// D_ijk = det[lᵢ lⱼ lₖ] of the unit normalised lines.
    pub fn determinant(&self, i: usize, j: usize, k: usize) -> f64 {
        Matrix3::from_columns(&[self.lines[i], self.lines[j], self.lines[k]]).determinant()
    }

    fn scatter(&self) -> Matrix3<f64> {
        let mut s = Matrix3::zeros();
        for l in &self.lines {
            s += l * l.transpose();
        }
        s
    }

    /// Mean of D_ijk² over all triples (Cauchy–Binet): 0 exactly when all bitangents are
    /// concurrent (pure translation), at most 1.
    pub fn determinant_cost(&self) -> f64 {
        let n = self.lines.len() as f64;
        let triples = n * (n - 1.0) * (n - 2.0) / 6.0;
        (self.scatter().determinant() / triples).max(0.0)
    }

    /// The point nearest (least squares) to all bitangents, pixel coordinates, unit
    /// homogeneous: the auto-epipole when the cost is ~0.
    pub fn concurrency_point_px(&self) -> Vector3<f64> {
        let eig = SymmetricEigen::new(self.scatter());
        let (k, _) = eig
            .eigenvalues
            .iter()
            .enumerate()
            .min_by(|a, b| a.1.total_cmp(b.1))
            .unwrap_or((0, &0.0));
        let p = self.normalization.inverse * eig.eigenvectors.column(k).into_owned();
        let n = p.norm();
        if n > 0.0 {
            p / n
        } else {
            p
        }
    }

    /// σ₂/√n of the stacked unit directions: 0 exactly when all bitangents are parallel.
    pub fn parallelism(&self) -> f64 {
        let (mut sxx, mut sxy, mut syy) = (0.0, 0.0, 0.0);
        for l in &self.lines {
            // Direction of a·x + b·y + c = 0 is (−b, a); per-row sign does not matter.
            let h = l[0].hypot(l[1]);
            if h == 0.0 {
                continue;
            }
            let (dx, dy) = (-l[1] / h, l[0] / h);
            sxx += dx * dx;
            sxy += dx * dy;
            syy += dy * dy;
        }
        let tr = sxx + syy;
        let det = sxx * syy - sxy * sxy;
        let disc = (0.25 * tr * tr - det).max(0.0).sqrt();
        let smallest = (0.5 * tr - disc).max(0.0);
        (smallest / self.lines.len() as f64).sqrt()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::rng::CounterRng;

    #[test]
    fn cauchy_binet_matches_brute_force() {
        let mut rng = CounterRng::new(5, 0);
        let c: Vec<[f64; 2]> = (0..12)
            .map(|_| [rng.unit_f64() * 600.0, rng.unit_f64() * 400.0])
            .collect();
        let d: Vec<[f64; 2]> = c
            .iter()
            .map(|p| [p[0] + rng.normal() * 20.0, p[1] + rng.normal() * 20.0])
            .collect();
        let b = Bitangents::new(&c, &d).unwrap();
        let n = b.len();
        let mut sum = 0.0;
        let mut count = 0.0;
        for i in 0..n {
            for j in i + 1..n {
                for k in j + 1..n {
                    sum += b.determinant(i, j, k).powi(2);
                    count += 1.0;
                }
            }
        }
        assert!((b.determinant_cost() - sum / count).abs() < 1e-12 * (sum / count).max(1e-300));
    }
}
