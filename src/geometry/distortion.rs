//! Lens distortion and the calibrated camera: pinhole K plus OpenCV's radial-tangential
//! ("plumb bob") or equidistant fisheye model.
//!
//! Normalised coordinates are `(x/z, y/z)` in the camera frame; the lens maps ideal normalised
//! coordinates to distorted ones, and K maps those to raw pixels (what the sensor records):
//! `raw pixel = K · distort(K⁻¹ · ideal pixel)`. The geometry works on undistorted keypoints
//! (ideal pixels or normalised coordinates); images are never resampled.
//!
//! Undistortion has no closed form: it is solved by Newton's method and checked. A point
//! where the iteration does not converge, or converges to a fold of the lens model (where the
//! Jacobian changes sign, i.e. outside the region where the model is invertible), is
//! [`Error::Undistortion`], never a silently wrong point.

use nalgebra::{Matrix2, Vector2};

use super::camera::PinholeCamera;
use crate::{Error, Result};

/// Newton iterations before undistortion gives up.
const MAX_ITERATIONS: usize = 40;
/// Converged when the distorted point is reproduced to this (normalised units: ~1e-11 px).
const TOLERANCE: f64 = 1e-14;

/// A lens model. Coefficients as OpenCV orders them.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(tag = "model", rename_all = "snake_case")]
pub enum Distortion {
    /// An ideal pinhole.
    None,
    /// OpenCV's default model (ROS `plumb_bob`): radial k1, k2, k3 and tangential p1, p2.
    RadialTangential {
        /// Radial coefficient of r².
        k1: f64,
        /// Radial coefficient of r⁴.
        k2: f64,
        /// First tangential coefficient.
        p1: f64,
        /// Second tangential coefficient.
        p2: f64,
        /// Radial coefficient of r⁶.
        k3: f64,
    },
    /// OpenCV's `cv::fisheye` (ROS `equidistant`): θ_d = θ(1 + k1θ² + k2θ⁴ + k3θ⁶ + k4θ⁸).
    Equidistant {
        /// Coefficient of θ² (θ: angle from the optical axis, rad).
        k1: f64,
        /// Coefficient of θ⁴.
        k2: f64,
        /// Coefficient of θ⁶.
        k3: f64,
        /// Coefficient of θ⁸.
        k4: f64,
    },
}

impl Distortion {
    /// The model's name as ROS writes it (`none` for the ideal pinhole).
    pub fn name(&self) -> &'static str {
        match self {
            Distortion::None => "none",
            Distortion::RadialTangential { .. } => "plumb_bob",
            Distortion::Equidistant { .. } => "equidistant",
        }
    }

    /// The coefficients in OpenCV's order (k1, k2, p1, p2, k3 or k1..k4; empty for none).
    pub fn coefficients(&self) -> Vec<f64> {
        match *self {
            Distortion::None => vec![],
            Distortion::RadialTangential { k1, k2, p1, p2, k3 } => vec![k1, k2, p1, p2, k3],
            Distortion::Equidistant { k1, k2, k3, k4 } => vec![k1, k2, k3, k4],
        }
    }

    fn check(&self) -> Result<()> {
        if self.coefficients().iter().all(|c| c.is_finite()) {
            Ok(())
        } else {
            Err(Error::InvalidInput(format!(
                "distortion coefficients must be finite, got {:?}",
                self.coefficients()
            )))
        }
    }

    /// Ideal normalised coordinates → distorted normalised coordinates.
    pub fn distort(&self, ideal: [f64; 2]) -> [f64; 2] {
        self.distort_with_jacobian(ideal).0
    }

    /// The distorted point and the 2×2 Jacobian d distorted / d ideal.
    fn distort_with_jacobian(&self, ideal: [f64; 2]) -> ([f64; 2], Matrix2<f64>) {
        let [x, y] = ideal;
        match *self {
            Distortion::None => (ideal, Matrix2::identity()),
            Distortion::RadialTangential { k1, k2, p1, p2, k3 } => {
                let r2 = x * x + y * y;
                let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
                let d_radial = k1 + r2 * (2.0 * k2 + 3.0 * k3 * r2); // d radial / d r²
                let xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x);
                let yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y;
                let j = Matrix2::new(
                    radial + 2.0 * x * x * d_radial + 2.0 * p1 * y + 6.0 * p2 * x,
                    2.0 * x * y * d_radial + 2.0 * p1 * x + 2.0 * p2 * y,
                    2.0 * x * y * d_radial + 2.0 * p1 * x + 2.0 * p2 * y,
                    radial + 2.0 * y * y * d_radial + 6.0 * p1 * y + 2.0 * p2 * x,
                );
                ([xd, yd], j)
            }
            Distortion::Equidistant { k1, k2, k3, k4 } => {
                let r = (x * x + y * y).sqrt();
                if r < 1e-12 {
                    // θ_d/r → 1 at the centre: the model is the identity to first order.
                    return (ideal, Matrix2::identity());
                }
                let theta = r.atan();
                let t2 = theta * theta;
                let poly = 1.0 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4)));
                let theta_d = theta * poly;
                let d_theta_d =
                    1.0 + t2 * (3.0 * k1 + t2 * (5.0 * k2 + t2 * (7.0 * k3 + t2 * 9.0 * k4)));
                let s = theta_d / r; // scale of the ray
                                     // ds/dr = (dθ_d/dθ · dθ/dr · r − θ_d) / r², dθ/dr = 1/(1 + r²)
                let ds_dr = (d_theta_d / (1.0 + r * r) * r - theta_d) / (r * r);
                let (ux, uy) = (x / r, y / r);
                let j = Matrix2::new(
                    s + x * ds_dr * ux,
                    x * ds_dr * uy,
                    y * ds_dr * ux,
                    s + y * ds_dr * uy,
                );
                ([x * s, y * s], j)
            }
        }
    }

    /// Whether the lens model is invertible along the ray from the centre out to `ideal`: the
    /// radial map r ↦ r·(1 + k1r² + …) (θ ↦ θ_d for the fisheye) keeps a positive derivative
    /// on the way, checked at 64 radii. Past a fold, Newton's method can still find a point
    /// that distorts to the target, on the wrong branch.
    fn invertible_out_to(&self, ideal: [f64; 2]) -> bool {
        const STEPS: usize = 64;
        let r2 = ideal[0] * ideal[0] + ideal[1] * ideal[1];
        match *self {
            Distortion::None => true,
            Distortion::RadialTangential { k1, k2, k3, .. } => (1..=STEPS).all(|i| {
                let u = r2 * i as f64 / STEPS as f64;
                let radial = 1.0 + u * (k1 + u * (k2 + u * k3));
                let slope = 1.0 + u * (3.0 * k1 + u * (5.0 * k2 + u * 7.0 * k3));
                radial > 0.0 && slope > 0.0
            }),
            Distortion::Equidistant { k1, k2, k3, k4 } => {
                let theta = r2.sqrt().atan();
                (1..=STEPS).all(|i| {
                    let t2 = (theta * i as f64 / STEPS as f64).powi(2);
                    let slope =
                        1.0 + t2 * (3.0 * k1 + t2 * (5.0 * k2 + t2 * (7.0 * k3 + t2 * 9.0 * k4)));
                    slope > 0.0
                })
            }
        }
    }

    /// Distorted normalised coordinates → ideal ones, by Newton's method from the distorted
    /// point. Converged means the point distorts back to within 1e-14 (normalised units) and
    /// the lens model is not folded between the centre and it.
    pub fn undistort(&self, distorted: [f64; 2]) -> Result<[f64; 2]> {
        if !(distorted[0].is_finite() && distorted[1].is_finite()) {
            return Err(Error::InvalidInput(format!(
                "cannot undistort a non-finite point {distorted:?}"
            )));
        }
        if *self == Distortion::None {
            return Ok(distorted);
        }
        let target = Vector2::new(distorted[0], distorted[1]);
        let mut x = target;
        let mut residual = f64::INFINITY;
        for _ in 0..MAX_ITERATIONS {
            let (d, j) = self.distort_with_jacobian([x[0], x[1]]);
            let r = Vector2::new(d[0], d[1]) - target;
            residual = r.norm();
            if !residual.is_finite() {
                break;
            }
            if residual <= TOLERANCE * (1.0 + target.norm()) {
                if j.determinant() <= 0.0 || !self.invertible_out_to([x[0], x[1]]) {
                    return Err(Error::Undistortion {
                        point: distorted,
                        reason: "outside the region where the lens model is invertible".into(),
                    });
                }
                return Ok([x[0], x[1]]);
            }
            let Some(step) = j.lu().solve(&r) else {
                break;
            };
            x -= step;
        }
        Err(Error::Undistortion {
            point: distorted,
            reason: format!(
                "Newton's method did not converge in {MAX_ITERATIONS} iterations \
                 (residual {residual:e})"
            ),
        })
    }
}

/// A calibrated camera: pinhole intrinsics and image size, plus the lens distortion.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct CalibratedCamera {
    /// Intrinsics and image size.
    pub pinhole: PinholeCamera,
    /// Lens distortion of the raw pixels.
    pub distortion: Distortion,
}

impl CalibratedCamera {
    /// Checked constructor: the coefficients must be finite (the pinhole checked its own).
    pub fn new(pinhole: PinholeCamera, distortion: Distortion) -> Result<Self> {
        distortion.check()?;
        Ok(Self {
            pinhole,
            distortion,
        })
    }

    /// An ideal pinhole with no distortion.
    pub fn pinhole(pinhole: PinholeCamera) -> Self {
        Self {
            pinhole,
            distortion: Distortion::None,
        }
    }

    /// Mean focal length (px): converts a pixel threshold to normalised units, as OpenCV's
    /// `findEssentialMat` does.
    pub fn mean_focal_px(&self) -> f64 {
        0.5 * (self.pinhole.fx + self.pinhole.fy)
    }

    /// Raw (distorted) pixel → ideal normalised coordinates (x/z, y/z).
    pub fn normalised_from_pixel(&self, raw_px: [f64; 2]) -> Result<[f64; 2]> {
        let p = &self.pinhole;
        let distorted = [(raw_px[0] - p.cx) / p.fx, (raw_px[1] - p.cy) / p.fy];
        self.distortion.undistort(distorted)
    }

    /// Ideal normalised coordinates → raw (distorted) pixel.
    pub fn pixel_from_normalised(&self, normalised: [f64; 2]) -> [f64; 2] {
        let p = &self.pinhole;
        let [x, y] = self.distortion.distort(normalised);
        [p.fx * x + p.cx, p.fy * y + p.cy]
    }

    /// Raw pixel → the pixel an ideal pinhole with the same K would have recorded.
    pub fn undistort_pixel(&self, raw_px: [f64; 2]) -> Result<[f64; 2]> {
        let p = &self.pinhole;
        let [x, y] = self.normalised_from_pixel(raw_px)?;
        Ok([p.fx * x + p.cx, p.fy * y + p.cy])
    }

    /// Ideal pinhole pixel → the raw pixel the lens makes of it.
    pub fn distort_pixel(&self, ideal_px: [f64; 2]) -> [f64; 2] {
        let p = &self.pinhole;
        self.pixel_from_normalised([(ideal_px[0] - p.cx) / p.fx, (ideal_px[1] - p.cy) / p.fy])
    }

    /// [`normalised_from_pixel`](Self::normalised_from_pixel) for every point; the first
    /// failure is returned with its index.
    pub fn normalise_all(&self, raw_px: &[[f64; 2]]) -> Result<Vec<[f64; 2]>> {
        self.map_all(raw_px, |p| self.normalised_from_pixel(p))
    }

    /// [`undistort_pixel`](Self::undistort_pixel) for every point.
    pub fn undistort_all(&self, raw_px: &[[f64; 2]]) -> Result<Vec<[f64; 2]>> {
        self.map_all(raw_px, |p| self.undistort_pixel(p))
    }

    fn map_all(
        &self,
        points: &[[f64; 2]],
        f: impl Fn([f64; 2]) -> Result<[f64; 2]>,
    ) -> Result<Vec<[f64; 2]>> {
        points
            .iter()
            .enumerate()
            .map(|(i, &p)| {
                f(p).map_err(|e| match e {
                    Error::Undistortion { point, reason } => Error::Undistortion {
                        point,
                        reason: format!("correspondence {i}: {reason}"),
                    },
                    other => other,
                })
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn jacobians_match_finite_differences() {
        let models = [
            Distortion::RadialTangential {
                k1: -0.28,
                k2: 0.07,
                p1: 2e-3,
                p2: -1e-3,
                k3: 0.01,
            },
            Distortion::Equidistant {
                k1: -0.01,
                k2: 0.02,
                k3: -0.005,
                k4: 0.001,
            },
        ];
        for m in models {
            for p in [[0.3, -0.2], [-0.7, 0.5], [0.01, 0.02]] {
                let (_, j) = m.distort_with_jacobian(p);
                let h = 1e-7;
                for k in 0..2 {
                    let mut a = p;
                    let mut b = p;
                    a[k] += h;
                    b[k] -= h;
                    let (da, db) = (m.distort(a), m.distort(b));
                    for r in 0..2 {
                        let fd = (da[r] - db[r]) / (2.0 * h);
                        assert!((fd - j[(r, k)]).abs() < 1e-6, "{m:?} {p:?} {r}{k}");
                    }
                }
            }
        }
    }

    #[test]
    fn non_finite_and_folded_points_are_errors() {
        let lens = Distortion::RadialTangential {
            k1: -0.5,
            k2: 0.0,
            p1: 0.0,
            p2: 0.0,
            k3: 0.0,
        };
        assert!(matches!(
            lens.undistort([f64::NAN, 0.0]),
            Err(Error::InvalidInput(_))
        ));
        // r + k1 r³ peaks at r = 1/√(−3k1) ≈ 0.816 with value ≈ 0.544: no ideal point
        // distorts to r = 0.9.
        assert!(matches!(
            lens.undistort([0.9, 0.0]),
            Err(Error::Undistortion { .. })
        ));
    }
}
