//! Ground truth for the bundled real pairs: Middlebury disparity maps (PFM) and the checks the
//! acceptance criteria use.
//!
//! For a rectified pair with disparity `d` indexed by the current (left) image, the true
//! correspondence of `(x, y)` is `(x − d[y, x], y)` in the desired (right) image.

use crate::{Error, Result};
use std::path::Path;

/// A dense disparity map; `f32::INFINITY` (or any non-finite value) marks an unknown pixel.
#[derive(Clone, Debug)]
pub struct DisparityMap {
    /// Width (px).
    pub width: usize,
    /// Height (px).
    pub height: usize,
    /// Row-major, top row first.
    pub values: Vec<f32>,
}

impl DisparityMap {
    /// Read a single-channel PFM file (`Pf`), either endianness, rows stored bottom to top.
    pub fn load_pfm(path: &Path) -> Result<Self> {
        let bytes = std::fs::read(path).map_err(|source| Error::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::parse_pfm(&bytes).map_err(|message| Error::Image {
            path: path.to_path_buf(),
            message,
        })
    }

    fn parse_pfm(bytes: &[u8]) -> std::result::Result<Self, String> {
        // Header: three whitespace-separated tokens after the magic, then one whitespace byte.
        let mut tokens = Vec::new();
        let mut pos = 0;
        while tokens.len() < 4 {
            while pos < bytes.len() && bytes[pos].is_ascii_whitespace() {
                pos += 1;
            }
            let start = pos;
            while pos < bytes.len() && !bytes[pos].is_ascii_whitespace() {
                pos += 1;
            }
            if start == pos {
                return Err("truncated PFM header".into());
            }
            tokens.push(String::from_utf8_lossy(&bytes[start..pos]).into_owned());
        }
        pos += 1;
        if tokens[0] != "Pf" {
            return Err(format!(
                "expected a single-channel PFM (Pf), found {:?}",
                tokens[0]
            ));
        }
        let width: usize = tokens[1].parse().map_err(|_| "bad PFM width")?;
        let height: usize = tokens[2].parse().map_err(|_| "bad PFM height")?;
        let scale: f32 = tokens[3].parse().map_err(|_| "bad PFM scale")?;
        let little_endian = scale < 0.0;
        let needed = width * height * 4;
        let data = bytes.get(pos..pos + needed).ok_or("truncated PFM data")?;
        let mut values = vec![0.0f32; width * height];
        for (i, chunk) in data.chunks_exact(4).enumerate() {
            let raw = [chunk[0], chunk[1], chunk[2], chunk[3]];
            let v = if little_endian {
                f32::from_le_bytes(raw)
            } else {
                f32::from_be_bytes(raw)
            };
            let (row_from_bottom, x) = (i / width, i % width);
            values[(height - 1 - row_from_bottom) * width + x] = v;
        }
        Ok(Self {
            width,
            height,
            values,
        })
    }

    /// Disparity at the nearest pixel of `(x, y)`, if known.
    pub fn at(&self, x: f64, y: f64) -> Option<f64> {
        let (xi, yi) = (x.round(), y.round());
        if xi < 0.0 || yi < 0.0 || xi >= self.width as f64 || yi >= self.height as f64 {
            return None;
        }
        let v = self.values[yi as usize * self.width + xi as usize];
        v.is_finite().then_some(v as f64)
    }
}

/// How a set of matches on a rectified pair agrees with the disparity ground truth.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct RectifiedMatchQuality {
    /// Matches scored.
    pub matches: usize,
    /// Matches whose current pixel has a known disparity.
    pub with_ground_truth: usize,
    /// Of those, the ones with |Δy| ≤ `max_dy_px` and x within `max_dx_px` of the disparity.
    pub correct: usize,
}

impl RectifiedMatchQuality {
    /// `correct / with_ground_truth`; 0 when no match has ground truth.
    pub fn precision(&self) -> f64 {
        if self.with_ground_truth == 0 {
            0.0
        } else {
            self.correct as f64 / self.with_ground_truth as f64
        }
    }
}

/// Score `(current, desired)` pixel pairs against a disparity map of the current image.
pub fn rectified_match_quality(
    pairs: &[([f64; 2], [f64; 2])],
    disparity: &DisparityMap,
    max_dy_px: f64,
    max_dx_px: f64,
) -> RectifiedMatchQuality {
    let mut quality = RectifiedMatchQuality {
        matches: pairs.len(),
        with_ground_truth: 0,
        correct: 0,
    };
    for (current, desired) in pairs {
        let Some(d) = disparity.at(current[0], current[1]) else {
            continue;
        };
        quality.with_ground_truth += 1;
        let dy = (current[1] - desired[1]).abs();
        let dx = (current[0] - d - desired[0]).abs();
        if dy <= max_dy_px && dx <= max_dx_px {
            quality.correct += 1;
        }
    }
    quality
}

/// Mean angle (degrees) between the epipolar lines of `f` and the horizontal, over a grid of
/// points covering both images: lines in the desired image of current-image points and lines
/// in the current image of desired-image points. Zero for a perfectly rectified F.
pub fn mean_epipolar_tilt_deg(f: &nalgebra::Matrix3<f64>, width: u32, height: u32) -> f64 {
    use crate::geometry::distances::{epipolar_line_current, epipolar_line_desired};
    let step = 16usize;
    let mut sum = 0.0;
    let mut n = 0usize;
    for y in (0..height as usize).step_by(step) {
        for x in (0..width as usize).step_by(step) {
            let p = [x as f64, y as f64];
            for line in [epipolar_line_desired(f, p), epipolar_line_current(f, p)] {
                // The line a·x + b·y + c = 0 runs along (b, −a).
                let tilt = line[0].atan2(line[1]).abs();
                let tilt = tilt.min(std::f64::consts::PI - tilt);
                sum += tilt.to_degrees();
                n += 1;
            }
        }
    }
    if n == 0 {
        f64::NAN
    } else {
        sum / n as f64
    }
}

/// Mean Sampson distance (px) to `f` of the ground-truth correspondences of a rectified pair,
/// `(x, y) ↔ (x − d, y)`, over every `step`-th pixel with a known disparity.
pub fn mean_sampson_of_disparity(
    f: &nalgebra::Matrix3<f64>,
    disparity: &DisparityMap,
    step: usize,
) -> f64 {
    let mut sum = 0.0;
    let mut n = 0usize;
    for y in (0..disparity.height).step_by(step.max(1)) {
        for x in (0..disparity.width).step_by(step.max(1)) {
            let d = disparity.values[y * disparity.width + x];
            if !d.is_finite() {
                continue;
            }
            let current = [x as f64, y as f64];
            let desired = [x as f64 - d as f64, y as f64];
            sum += crate::geometry::distances::sampson(f, current, desired);
            n += 1;
        }
    }
    if n == 0 {
        f64::NAN
    } else {
        sum / n as f64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pfm_rows_are_flipped_to_top_first() {
        let mut bytes = b"Pf\n2 2\n-1.0\n".to_vec();
        for v in [1.0f32, 2.0, 3.0, f32::INFINITY] {
            bytes.extend_from_slice(&v.to_le_bytes());
        }
        let map = DisparityMap::parse_pfm(&bytes).unwrap();
        // The file's first row is the bottom one.
        assert_eq!(map.at(0.0, 1.0), Some(1.0));
        assert_eq!(map.at(1.0, 1.0), Some(2.0));
        assert_eq!(map.at(0.0, 0.0), Some(3.0));
        assert_eq!(map.at(1.0, 0.0), None);
        assert_eq!(map.at(5.0, 0.0), None);
    }

    #[test]
    fn truncated_pfm_is_an_error() {
        assert!(DisparityMap::parse_pfm(b"Pf\n2 2\n-1.0\n\0\0").is_err());
        assert!(DisparityMap::parse_pfm(b"PF\n2 2\n-1.0\n").is_err());
    }
}
