//! Pinhole camera: intrinsics K, projection and back-projection.
//!
//! Pixel convention (design.md): x right, y down, (0, 0) is the centre of the top-left pixel,
//! so the principal point of a W×H image centred optically is ((W−1)/2, (H−1)/2).
//! Camera frame: x right, y down, z forward (optical axis); points with z ≤ 0 are behind.

use nalgebra::{Matrix3, Vector3};

use crate::{Error, Result};

/// Pinhole intrinsics (no distortion). Focal lengths and principal point in pixels.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PinholeCamera {
    /// Focal length along x (px).
    pub fx: f64,
    /// Focal length along y (px).
    pub fy: f64,
    /// Principal point x (px; 0 = centre of the leftmost pixel column).
    pub cx: f64,
    /// Principal point y (px; 0 = centre of the top pixel row).
    pub cy: f64,
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
}

impl PinholeCamera {
    /// Checked constructor: focal lengths must be finite and positive, the principal point
    /// finite, the image non-empty.
    pub fn new(fx: f64, fy: f64, cx: f64, cy: f64, width: u32, height: u32) -> Result<Self> {
        if !(fx.is_finite() && fy.is_finite() && fx > 0.0 && fy > 0.0) {
            return Err(Error::InvalidInput(format!(
                "focal lengths must be finite and positive, got fx={fx}, fy={fy}"
            )));
        }
        if !(cx.is_finite() && cy.is_finite()) {
            return Err(Error::InvalidInput(format!(
                "principal point must be finite, got ({cx}, {cy})"
            )));
        }
        if width == 0 || height == 0 {
            return Err(Error::InvalidInput(format!(
                "image size must be non-empty, got {width}x{height}"
            )));
        }
        Ok(Self {
            fx,
            fy,
            cx,
            cy,
            width,
            height,
        })
    }

    /// A camera with horizontal field of view `hfov_rad`, square pixels and the principal point
    /// at the image centre.
    pub fn from_hfov(hfov_rad: f64, width: u32, height: u32) -> Result<Self> {
        if !(hfov_rad.is_finite() && hfov_rad > 0.0 && hfov_rad < std::f64::consts::PI) {
            return Err(Error::InvalidInput(format!(
                "horizontal field of view must be in (0, π), got {hfov_rad}"
            )));
        }
        let f = 0.5 * width as f64 / (0.5 * hfov_rad).tan();
        Self::new(
            f,
            f,
            (width as f64 - 1.0) * 0.5,
            (height as f64 - 1.0) * 0.5,
            width,
            height,
        )
    }

    /// The intrinsic matrix K = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] (image_from_camera).
    pub fn k(&self) -> Matrix3<f64> {
        Matrix3::new(self.fx, 0.0, self.cx, 0.0, self.fy, self.cy, 0.0, 0.0, 1.0)
    }

    /// K⁻¹ in closed form (camera_from_image on homogeneous pixels).
    pub fn k_inv(&self) -> Matrix3<f64> {
        Matrix3::new(
            1.0 / self.fx,
            0.0,
            -self.cx / self.fx,
            0.0,
            1.0 / self.fy,
            -self.cy / self.fy,
            0.0,
            0.0,
            1.0,
        )
    }

    /// Pixel of a point in the camera frame; `None` when it is not strictly in front (z ≤ 0)
    /// or not finite. Points outside the image bounds are still projected.
    pub fn project(&self, camera_point: [f64; 3]) -> Option<[f64; 2]> {
        let [x, y, z] = camera_point;
        if !(z > 0.0) || !x.is_finite() || !y.is_finite() || !z.is_finite() {
            return None;
        }
        Some([self.fx * x / z + self.cx, self.fy * y / z + self.cy])
    }

    /// The point at depth `depth` (along the optical axis, z) that projects to `pixel`.
    /// With `depth = 1` this is the normalised ray K⁻¹·(u, v, 1).
    pub fn unproject(&self, pixel: [f64; 2], depth: f64) -> [f64; 3] {
        let xn = (pixel[0] - self.cx) / self.fx;
        let yn = (pixel[1] - self.cy) / self.fy;
        [xn * depth, yn * depth, depth]
    }

    /// Unit bearing vector of the ray through `pixel`.
    pub fn bearing(&self, pixel: [f64; 2]) -> Vector3<f64> {
        let [x, y, z] = self.unproject(pixel, 1.0);
        Vector3::new(x, y, z).normalize()
    }

    /// Whether a pixel lies inside the image, pixel centres from 0 to size−1 with a half-pixel
    /// border (so the whole area of the edge pixels counts).
    pub fn contains(&self, pixel: [f64; 2]) -> bool {
        pixel[0] >= -0.5
            && pixel[1] >= -0.5
            && pixel[0] < self.width as f64 - 0.5
            && pixel[1] < self.height as f64 - 0.5
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn project_unproject_roundtrip_and_behind() {
        let cam = PinholeCamera::new(500.0, 510.0, 319.5, 239.5, 640, 480).unwrap();
        let p = cam.unproject([100.0, 50.0], 3.0);
        let px = cam.project(p).unwrap();
        assert!((px[0] - 100.0).abs() < 1e-12 && (px[1] - 50.0).abs() < 1e-12);
        assert!(cam.project([0.0, 0.0, -1.0]).is_none());
        assert!(cam.project([0.0, 0.0, 0.0]).is_none());
        let kk = cam.k() * cam.k_inv();
        assert!((kk - Matrix3::identity()).norm() < 1e-14);
        assert!(PinholeCamera::new(0.0, 1.0, 0.0, 0.0, 1, 1).is_err());
        assert!(PinholeCamera::from_hfov(1.0, 0, 10).is_err());
    }
}
