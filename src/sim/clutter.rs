//! A target object among cluttered background points, and simulated descriptor matching.
//!
//! Every scene point carries a feature id standing for its descriptor. The reference pattern
//! is the set of ids whose projections in the fixed camera fall in a patch around the picked
//! pixel: mostly the object, plus whatever background happens to lie in the patch (true
//! descriptor matches at the wrong depth, as in a textured scene). In a mobile view, each point
//! in the image is detected with some probability; a detected reference id is a match, and any
//! other detected point is a false match with a given rate.

use nalgebra::{Point3, Vector3};

use crate::control::posed_camera::PosedCamera;
use crate::geometry::rng::CounterRng;

/// One textured point of the scene.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SceneFeature {
    /// Identity of the feature, unique in the scene; the pattern is a set of ids
    /// ([`ClutterScene::reference_ids`]).
    pub id: u32,
    /// Position relative to the object's centre for object points, world position otherwise.
    pub position: Point3<f64>,
    /// True for a point of the object (moves with it), false for the static background.
    pub on_object: bool,
}

/// The object (a ball of features) and the background.
#[derive(Clone, Debug, PartialEq)]
pub struct ClutterScene {
    /// Centre of the object (world frame, m).
    pub object_centre: Point3<f64>,
    /// The object's features first, then the background's.
    pub features: Vec<SceneFeature>,
}

/// Sizes of a scene.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct ClutterConfig {
    /// Features on the object (uniform in its ball).
    pub object_features: usize,
    /// Radius of the object's ball (m).
    pub object_radius_m: f64,
    /// Background features (uniform in the background box).
    pub background_features: usize,
    /// Box the background fills (world frame).
    pub background_min: [f64; 3],
    /// Highest corner of that box (world frame, m).
    pub background_max: [f64; 3],
}

impl Default for ClutterConfig {
    fn default() -> Self {
        Self {
            object_features: 25,
            object_radius_m: 0.03,
            background_features: 400,
            background_min: [-0.9, -0.2, 0.0],
            background_max: [0.9, 1.8, 0.7],
        }
    }
}

impl ClutterScene {
    /// A seeded scene: the object's features uniform in a ball around `object_centre`, the
    /// background's uniform in the box.
    pub fn new(object_centre: Point3<f64>, config: &ClutterConfig, seed: u64) -> Self {
        let mut rng = CounterRng::new(seed, 0x636c_7574);
        let mut features = Vec::new();
        let mut id = 0u32;
        for _ in 0..config.object_features {
            // Uniform in the ball.
            let dir = super::stereo_rig::random_unit(&mut rng);
            let r = config.object_radius_m * rng.unit_f64().cbrt();
            features.push(SceneFeature {
                id,
                position: Point3::from(dir * r),
                on_object: true,
            });
            id += 1;
        }
        let (lo, hi) = (config.background_min, config.background_max);
        for _ in 0..config.background_features {
            let p = Point3::new(
                lo[0] + (hi[0] - lo[0]) * rng.unit_f64(),
                lo[1] + (hi[1] - lo[1]) * rng.unit_f64(),
                lo[2] + (hi[2] - lo[2]) * rng.unit_f64(),
            );
            features.push(SceneFeature {
                id,
                position: p,
                on_object: false,
            });
            id += 1;
        }
        Self {
            object_centre,
            features,
        }
    }

    /// World position of a feature now.
    pub fn world(&self, f: &SceneFeature) -> Point3<f64> {
        if f.on_object {
            self.object_centre + f.position.coords
        } else {
            f.position
        }
    }

    /// Moves the object (its features move with it).
    pub fn move_object(&mut self, displacement: &Vector3<f64>) {
        self.object_centre += displacement;
    }

    /// Ids whose fixed-image projections fall within `radius_px` of the pick: the pattern.
    pub fn reference_ids(
        &self,
        fixed: &PosedCamera,
        picked_px: [f64; 2],
        radius_px: f64,
    ) -> Vec<u32> {
        self.features
            .iter()
            .filter(|f| {
                fixed
                    .observe(&self.world(f))
                    .is_some_and(|p| (p[0] - picked_px[0]).hypot(p[1] - picked_px[1]) <= radius_px)
            })
            .map(|f| f.id)
            .collect()
    }
}

/// How the simulated matcher behaves.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct MatcherConfig {
    /// Probability that a point in the image is detected (and, if in the pattern, matched).
    pub detection_probability: f64,
    /// Probability that a detected point outside the pattern is matched anyway.
    pub false_match_rate: f64,
    /// σ of matched pixel positions.
    pub noise_px: f64,
}

impl Default for MatcherConfig {
    fn default() -> Self {
        Self {
            detection_probability: 0.7,
            false_match_rate: 0.02,
            noise_px: 0.5,
        }
    }
}

/// Matched pixels in one mobile view; `view` indexes the random draws (same seed, same view,
/// same matches).
pub fn match_view(
    scene: &ClutterScene,
    reference_ids: &[u32],
    mobile: &PosedCamera,
    config: &MatcherConfig,
    seed: u64,
    view: u64,
) -> Vec<[f64; 2]> {
    let mut rng = CounterRng::new(seed ^ view.wrapping_mul(0x9e37_79b9_7f4a_7c15), 0x6d61_7463);
    let mut out = Vec::new();
    for f in &scene.features {
        let Some(p) = mobile.observe(&scene.world(f)) else {
            continue;
        };
        let detected = rng.unit_f64() < config.detection_probability;
        let false_draw = rng.unit_f64();
        let (nx, ny) = (rng.normal(), rng.normal());
        if !detected {
            continue;
        }
        let in_pattern = reference_ids.binary_search(&f.id).is_ok();
        if in_pattern || false_draw < config.false_match_rate {
            out.push([p[0] + config.noise_px * nx, p[1] + config.noise_px * ny]);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::free_camera::fixed_wide_camera;

    #[test]
    fn pattern_holds_the_object_and_matching_is_seeded() {
        let fixed = fixed_wide_camera().unwrap();
        let centre = Point3::new(0.1, 0.6, 0.1);
        let scene = ClutterScene::new(centre, &ClutterConfig::default(), 3);
        let pick = fixed.observe(&centre).unwrap();
        let ids = scene.reference_ids(&fixed, pick, 12.0);
        let on_object = ids.iter().filter(|i| (**i as usize) < 25).count();
        assert_eq!(on_object, 25, "all object features are in the patch");
        let a = match_view(&scene, &ids, &fixed, &MatcherConfig::default(), 9, 4);
        let b = match_view(&scene, &ids, &fixed, &MatcherConfig::default(), 9, 4);
        assert_eq!(a, b);
        assert!(a.len() >= 10);
    }
}
