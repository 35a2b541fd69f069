//! 3-D point scenes in the goal camera's frame (x right, y down, z forward; the scene lies at
//! z > 0), seeded.

use super::rng::SimRng;
use crate::{Error, Result};

/// A set of 3-D points (goal camera frame, m).
#[derive(Debug, Clone, PartialEq)]
pub struct Scene {
    /// The points `[x, y, z]` (m).
    pub points: Vec<[f64; 3]>,
}

impl Scene {
    /// `count` points uniform in the box `x_range` × `y_range` × `z_range` (metres).
    pub fn random_box(
        seed: u64,
        count: usize,
        x_range: (f64, f64),
        y_range: (f64, f64),
        z_range: (f64, f64),
    ) -> Result<Scene> {
        for (lo, hi) in [x_range, y_range, z_range] {
            if !(lo.is_finite() && hi.is_finite() && lo <= hi) {
                return Err(Error::InvalidInput(format!(
                    "scene box range ({lo}, {hi}) is not an interval"
                )));
            }
        }
        if z_range.0 <= 0.0 {
            return Err(Error::InvalidInput(
                "the scene must lie in front of the goal camera (z > 0)".into(),
            ));
        }
        let mut rng = SimRng::new(seed);
        let points = (0..count)
            .map(|_| {
                [
                    rng.range(x_range.0, x_range.1),
                    rng.range(y_range.0, y_range.1),
                    rng.range(z_range.0, z_range.1),
                ]
            })
            .collect();
        Ok(Scene { points })
    }

    /// A planar square landmark of four corners, centred at `centre`, facing the goal camera
    /// (its plane is z = centre.z), side `side_m`. Corners in image order from the goal view:
    /// top-left, top-right, bottom-right, bottom-left.
    pub fn square_landmark(centre: [f64; 3], side_m: f64) -> Result<Scene> {
        if !(side_m.is_finite() && side_m > 0.0) {
            return Err(Error::InvalidInput(format!(
                "landmark side must be > 0, got {side_m}"
            )));
        }
        let h = 0.5 * side_m;
        let [x, y, z] = centre;
        Ok(Scene {
            points: vec![
                [x - h, y - h, z],
                [x + h, y - h, z],
                [x + h, y + h, z],
                [x - h, y + h, z],
            ],
        })
    }

    /// Centroid of the points (origin when empty).
    pub fn centroid(&self) -> [f64; 3] {
        let n = self.points.len().max(1) as f64;
        let mut c = [0.0; 3];
        for p in &self.points {
            for k in 0..3 {
                c[k] += p[k] / n;
            }
        }
        c
    }
}
