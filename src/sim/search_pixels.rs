//! Pixel mode of the epipolar-line search (paper 003): the fixed (eye-to-hand) and the mobile
//! (eye-in-hand) cameras see rendered images of a textured scene, and the object is found by
//! descriptor matching along the epipolar line. The loop, the law and the scoring are
//! `search_run`'s; this file gives them what rendered images give.
//!
//! - Scene (world z up): a textured table (z = 0) with three textured walls, textured boxes of
//!   clutter on the table clear of the fixed camera's ray through the object, and the object,
//!   a textured box where points mode puts its ball of features, turned to face the fixed
//!   camera (an object shown to it), with a seeded roll.
//! - Cameras: the points-mode cameras with their fields of view kept. The mobile camera's
//!   frames have the size asked for; the fixed camera's frame is `fixed_scale` times larger
//!   (default 2: 640×480 for 320×240, the points-mode fixed camera's own size), which gives
//!   the wide (100°) fixed camera about the angular resolution of the 60° mobile camera. At
//!   `fixed_scale` 1 a far object spans a few pixels of the fixed frame, smaller than the
//!   descriptor's 31-pixel window, and the search fails for half the seeds (measured on seeds
//!   1..=8 when this was written: 4 of 8 within tolerance).
//! - The pick is the object's pixel in the fixed frame (the projection of its centre, tracked
//!   as in points mode; whether the fixed frame shows the object there is recorded).
//! - The pattern: as the paper does, features are extracted in a region of interest around the
//!   pick in the fixed frame (the front end on that crop, so its feature budget goes to the
//!   patch); the keypoints within the patch radius and their ORB descriptors are the pattern,
//!   taken once, from the first fixed frame.
//! - At each step the law chains, the mobile frame is rendered and the front end detects its
//!   keypoints (a feature budget large enough that the per-cell selection, not the global
//!   budget, decides). The candidates are the keypoints between the two extremal epipolar
//!   lines of the patch (the paper's band: those whose epipolar line in the fixed image passes
//!   within the patch radius of the pick; lines from the poses, as the law's). The pattern's
//!   descriptors are matched against the candidates' with the crate's matcher (best and second
//!   best, ratio, mutual, same-point groups), and the matched pixels go to the law, which
//!   projects them onto the segment as in points mode. False matches are whatever the matcher
//!   makes; the depth maps score the matches, never feed them.
//! - Both backends give the same frames and keypoints bit for bit; the descriptors of the
//!   keypoints are computed on the host from the frame (the CPU reference, bit-exact with the
//!   kernel), so both give the same steps.
//! - Image noise: `RenderOptions::noise_sigma` with a per-frame noise seed. Actuation noise:
//!   each component of the executed screw is scaled by 1 + N(0, σ) at each step (seeded); the
//!   law reads the pose the arm reached (its joint odometry), as in points mode.

use std::time::Instant;

use image::GrayImage;
use nalgebra::{Point3, Vector3, Vector6};

use super::manip_pictures::{SearchKept, SearchPictures};
use super::pixel_loop::{frame_noise_seed, StageMeans};
use super::pixel_pictures::line_in_desired;
use super::pixel_scenarios::{pixel_frontend_config, scaled_camera, PixelOptions};
use super::rng::SimRng;
use super::search_run::{
    draw_object, draw_world, first_pick, object_in_view, run_loop, SearchRun, SearchScenario,
    SearchSensing,
};
use crate::control::bayes_depth::DepthLikelihood;
use crate::control::epipolar_search::SearchSetup;
use crate::control::posed_camera::PosedCamera;
use crate::geometry::distances::point_line_distance;
use crate::geometry::PinholeCamera;
use crate::render::{
    render_cpu, render_cpu_depth, GpuRenderer, RenderCamera, RenderOptions, RenderScene,
};
use crate::vision::descriptor::cpu_descriptors;
use crate::vision::frontend::Frontend;
use crate::vision::matching::cpu_match_grouped;
use crate::vision::pyramid::cpu_pyramid;
use crate::vision::select::same_point_groups;
use crate::vision::{Descriptor, FrontendConfig, Keypoint, PyramidLayout};
use crate::{Error, Result};

/// Scene, cameras and matching of pixel mode.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct SearchPixelConfig {
    /// The fixed camera's frame is this many times the mobile camera's frame size.
    pub fixed_scale: u32,
    /// Half edge of the object's cube (m).
    pub object_half_m: f64,
    /// Texture cell of the object (m).
    pub object_cell_m: f64,
    /// Boxes of clutter on the table.
    pub clutter_boxes: usize,
    /// Texture cell of the table and the clutter (m); the walls have twice this.
    pub background_cell_m: f64,
    /// Clutter keeps this far from the fixed camera's ray through the object (m), so that it
    /// neither holds nor hides the object in the fixed view.
    pub ray_clearance_m: f64,
    /// Radius of the pattern patch around the pick, in pixels of a 640-pixel-wide fixed frame
    /// (scaled with the fixed frame's width).
    pub patch_radius_px: f64,
    /// Margin of the region of interest around the patch (fixed-frame pixels).
    pub roi_margin_px: u32,
    /// Feature budget of the front end on the mobile frames.
    pub max_features: u32,
    /// A match is counted true (scoring only) when the pattern keypoint's surface point
    /// projects within this many pixels of the matched keypoint.
    pub true_match_px: f64,
    /// The depth likelihood in pixel mode (its match rates are the matcher's).
    pub likelihood: DepthLikelihood,
}

impl Default for SearchPixelConfig {
    fn default() -> Self {
        Self {
            fixed_scale: 2,
            object_half_m: 0.1,
            object_cell_m: 0.02,
            clutter_boxes: 14,
            background_cell_m: 0.012,
            ray_clearance_m: 0.15,
            patch_radius_px: 16.0,
            roi_margin_px: 40,
            max_features: 16000,
            true_match_px: 3.0,
            // σ covers the spread of a patch's matches along the segment: a keypoint off the
            // pick's ray by s lands s·cot β from the object (β: angle between the rays).
            likelihood: DepthLikelihood {
                sigma_m: 0.045,
                object_matches_per_view: 6.0,
                false_matches_per_view: 2.0,
                ..DepthLikelihood::default()
            },
        }
    }
}

impl SearchPixelConfig {
    /// `Error::InvalidConfig` unless `fixed_scale` is in 1..=4, the sizes, cells, patch radius and
    /// `true_match_px` are finite and > 0, `ray_clearance_m` ≥ 0 and `max_features` in 1..=65536.
    pub fn validate(&self) -> Result<()> {
        let positive = [
            self.object_half_m,
            self.object_cell_m,
            self.background_cell_m,
            self.patch_radius_px,
            self.true_match_px,
        ];
        if !(1..=4).contains(&self.fixed_scale)
            || !positive.iter().all(|v| v.is_finite() && *v > 0.0)
            || !(self.ray_clearance_m >= 0.0)
            || !(1..=1 << 16).contains(&self.max_features)
        {
            return Err(Error::InvalidConfig(format!(
                "pixel search configuration out of range: {self:?}"
            )));
        }
        Ok(())
    }
}

/// What pixel mode measured (flattened into the search summary, beside the `backend`,
/// `image_size` and `mean_matches` both modes have): first the keys every pixel-mode summary
/// carries, then this scenario's own.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct SearchPixelFigures {
    /// Control steps per wall-clock second over the whole loop (set-up, the fixed frame and
    /// the pattern included; the frames rendered for pictures alone excluded).
    pub steps_per_second: f64,
    /// The law's inliers: matches it accepted (projected onto the search segment) per view
    /// it chained; the summary's `mean_matches` are the matcher's matches along the line.
    pub mean_inliers: f64,
    /// Mobile frames rendered for the law (only the views it chains are rendered; the fixed
    /// frame, rendered once, and frames rendered for pictures are not counted).
    pub frames_rendered: usize,
    /// Mean wall-clock milliseconds per control step (steps without a view count 0 for the
    /// first three): `render` the mobile frame, `frontend` its keypoints and descriptors,
    /// `estimate` the candidates in the band and their matching to the pattern, `control` the
    /// law's step (the depth posterior included). On the GPU backend the frame is rendered in
    /// the front end's submission: `render` is 0 and `frontend` holds both.
    pub stage_ms: StageMeans,
    /// σ of the Gaussian noise added to every rendered frame (grey levels).
    pub image_noise_grey: f64,
    /// σ of the relative actuation error of the executed screw (0 = none).
    pub actuation_noise: f64,
    /// Size of the fixed camera's frame (px): width, height.
    pub fixed_image_size: [u32; 2],
    /// Whether the fixed frame shows the object at the first pick.
    pub pick_shows_object: bool,
    /// Pattern keypoints (fixed frame, within the patch) and how many lie on the object.
    pub pattern_keypoints: usize,
    /// Of those, the keypoints on the object.
    pub pattern_on_object: usize,
    /// Mobile-frame pixels that show the object at the start (0: out of view).
    pub object_pixels_at_start: usize,
    /// Mean keypoints per mobile frame.
    pub mean_keypoints: f64,
    /// Mean keypoints between the patch's extremal epipolar lines (the band) per frame.
    pub mean_candidates: f64,
    /// Fraction of the matcher's matches that are true (scoring only).
    pub true_match_fraction: f64,
    /// Wall-clock duration of the loop (s; pictures excluded).
    pub wall_time_s: f64,
}

/// Table extent (world x, y), walls' height.
const TABLE_X: [f64; 2] = [-1.3, 1.3];
const TABLE_Y: [f64; 2] = [-0.6, 2.3];
const WALL_TOP_M: f64 = 1.4;

/// The rendered scene and where the object's quads are in it.
#[derive(Clone, Debug)]
pub struct SearchPixelScene {
    /// The textured quads the frames are rendered from.
    pub render: RenderScene,
    /// Centre of the object box (world frame, m).
    pub object_centre: Point3<f64>,
    /// Unit normal of the object's face toward the fixed camera.
    pub object_front: Vector3<f64>,
    /// Half edge of the object's cube (m).
    pub object_half_m: f64,
    object_quads: std::ops::Range<usize>,
}

/// A box of six textured faces about `centre` with half extents `half` along the unit axes
/// `axes` (orthonormal), each face with its own seed.
fn add_oriented_box(
    scene: &mut RenderScene,
    centre: Point3<f64>,
    half: [f64; 3],
    axes: [Vector3<f64>; 3],
    seed: u32,
    cell_m: f64,
) -> Result<()> {
    let ex = axes[0] * half[0];
    let ey = axes[1] * half[1];
    let ez = axes[2] * half[2];
    let arr = |v: Vector3<f64>| [v.x, v.y, v.z];
    let o = centre.coords;
    // (origin, edge u, edge v) per face: ±x, ±y, ±z.
    let faces = [
        (o + ex - ey - ez, ey * 2.0, ez * 2.0),
        (o - ex - ey - ez, ey * 2.0, ez * 2.0),
        (o - ex + ey - ez, ex * 2.0, ez * 2.0),
        (o - ex - ey - ez, ex * 2.0, ez * 2.0),
        (o - ex - ey + ez, ex * 2.0, ey * 2.0),
        (o - ex - ey - ez, ex * 2.0, ey * 2.0),
    ];
    for (i, (origin, u, v)) in faces.into_iter().enumerate() {
        let face_seed = seed
            .wrapping_mul(0x9e37_79b9)
            .wrapping_add((i as u32).wrapping_mul(0x85eb_ca6b) + 1);
        scene.add_rect(arr(origin), arr(u), arr(v), face_seed, cell_m)?;
    }
    Ok(())
}

/// Distance of `p` to the ray `origin + t·dir`, t ≥ 0 (`dir` unit).
fn ray_distance(p: &Point3<f64>, origin: &Point3<f64>, dir: &Vector3<f64>) -> f64 {
    let w = p - origin;
    let t = w.dot(dir).max(0.0);
    (w - dir * t).norm()
}

impl SearchPixelScene {
    /// The scene with the object at `object_centre`, clutter drawn from `seed`.
    pub fn new(
        object_centre: Point3<f64>,
        fixed: &PosedCamera,
        config: &SearchPixelConfig,
        seed: u64,
    ) -> Result<Self> {
        config.validate()?;
        let mut render = RenderScene::new(128);
        let s = seed as u32 ^ (seed >> 32) as u32;
        let cell = config.background_cell_m;
        render.add_rect(
            [TABLE_X[0], TABLE_Y[0], 0.0],
            [TABLE_X[1] - TABLE_X[0], 0.0, 0.0],
            [0.0, TABLE_Y[1] - TABLE_Y[0], 0.0],
            s ^ 0x7AB1,
            cell,
        )?;
        render.add_rect(
            [TABLE_X[0], TABLE_Y[1], 0.0],
            [TABLE_X[1] - TABLE_X[0], 0.0, 0.0],
            [0.0, 0.0, WALL_TOP_M],
            s ^ 0x3A11,
            2.0 * cell,
        )?;
        for (i, x) in TABLE_X.into_iter().enumerate() {
            render.add_rect(
                [x, TABLE_Y[0], 0.0],
                [0.0, TABLE_Y[1] - TABLE_Y[0], 0.0],
                [0.0, 0.0, WALL_TOP_M],
                s ^ (0x51DE + i as u32),
                2.0 * cell,
            )?;
        }
        // Clutter: boxes standing on the table, clear of the fixed camera's ray through the
        // object (sampled along each box's vertical axis).
        let origin = fixed.centre_world();
        let dir = (object_centre - origin)
            .try_normalize(1e-9)
            .ok_or_else(|| Error::Degenerate("object at the fixed camera".into()))?;
        let mut rng = SimRng::new(seed ^ 0xC1A7_7E55);
        let mut placed = 0u32;
        for _ in 0..config.clutter_boxes * 50 {
            if placed as usize == config.clutter_boxes {
                break;
            }
            let half = [
                rng.range(0.03, 0.1),
                rng.range(0.03, 0.1),
                rng.range(0.03, 0.18),
            ];
            let centre = Point3::new(rng.range(-0.9, 0.9), rng.range(-0.2, 1.8), half[2]);
            let yaw: f64 = rng.range(0.0, std::f64::consts::PI);
            let reach = (half[0] * half[0] + half[1] * half[1] + half[2] * half[2]).sqrt();
            let clear = (0..=4).all(|i| {
                let p = Point3::new(centre.x, centre.y, 2.0 * half[2] * i as f64 / 4.0);
                ray_distance(&p, &origin, &dir) > reach + config.ray_clearance_m
            });
            if !clear {
                continue;
            }
            let (sn, cs) = yaw.sin_cos();
            let axes = [
                Vector3::new(cs, sn, 0.0),
                Vector3::new(-sn, cs, 0.0),
                Vector3::z(),
            ];
            add_oriented_box(
                &mut render,
                centre,
                half,
                axes,
                s ^ (placed * 7919 + 13),
                cell,
            )?;
            placed += 1;
        }
        // The object last (its quads move with it): a cube whose front face looks at the fixed
        // camera, rolled about that face's normal by a seeded angle.
        let front = -dir;
        let across = front
            .cross(&Vector3::z())
            .try_normalize(1e-9)
            .unwrap_or_else(Vector3::x);
        let up = front.cross(&across);
        let roll: f64 = rng.range(0.0, std::f64::consts::FRAC_PI_2);
        let (sr, cr) = roll.sin_cos();
        let axes = [across * cr + up * sr, up * cr - across * sr, front];
        let start = render.quads.len();
        let h = config.object_half_m;
        add_oriented_box(
            &mut render,
            object_centre,
            [h, h, h],
            axes,
            s ^ 0x000B_1EC7,
            config.object_cell_m,
        )?;
        Ok(Self {
            object_quads: start..render.quads.len(),
            render,
            object_centre,
            object_front: front,
            object_half_m: h,
        })
    }

    /// Moves the object (its quads move with it).
    pub fn move_object(&mut self, d: &Vector3<f64>) {
        self.object_centre += d;
        for q in &mut self.render.quads[self.object_quads.clone()] {
            q.origin = [q.origin[0] + d.x, q.origin[1] + d.y, q.origin[2] + d.z];
        }
    }

    /// Centre of the face the fixed camera sees.
    pub fn front_face_centre(&self) -> Point3<f64> {
        self.object_centre + self.object_front * self.object_half_m
    }

    /// Whether a world point lies on the object (within its bounding sphere).
    pub fn on_object(&self, p: &Point3<f64>) -> bool {
        (p - self.object_centre).norm() <= self.object_half_m * 3f64.sqrt() + 1e-3
    }
}

/// The render camera of a posed camera.
pub fn render_camera(camera: &PosedCamera) -> Result<RenderCamera> {
    let m = camera
        .camera_from_world
        .rotation
        .to_rotation_matrix()
        .into_inner();
    let rows = [
        [m[(0, 0)], m[(0, 1)], m[(0, 2)]],
        [m[(1, 0)], m[(1, 1)], m[(1, 2)]],
        [m[(2, 0)], m[(2, 1)], m[(2, 2)]],
    ];
    let c = camera.centre_world();
    let rc = RenderCamera {
        intrinsics: camera.intrinsics,
        rotation_camera_from_world: rows,
        camera_centre_world: [c.x, c.y, c.z],
    };
    rc.validate()?;
    Ok(rc)
}

/// The world point a pixel shows, from a depth map (None: background).
fn surface_point(camera: &PosedCamera, depth: &[f32], px: [f64; 2]) -> Option<Point3<f64>> {
    let (w, h) = (
        camera.intrinsics.width as i64,
        camera.intrinsics.height as i64,
    );
    let (x, y) = (px[0].round() as i64, px[1].round() as i64);
    if x < 0 || y < 0 || x >= w || y >= h {
        return None;
    }
    let d = depth[(y * w + x) as usize] as f64;
    d.is_finite().then(|| {
        let c = camera.intrinsics.unproject(px, d);
        camera.camera_from_world.inverse() * Point3::new(c[0], c[1], c[2])
    })
}

/// Keypoints of one frame with their level-0 positions, descriptors and same-point groups.
#[derive(Clone, Debug, Default)]
pub struct FrameFeatures {
    /// Level-0 positions (px).
    pub positions: Vec<[f64; 2]>,
    /// 256-bit descriptors, one per keypoint.
    pub descriptors: Vec<Descriptor>,
    /// Same-point group label per keypoint (one corner detected on several levels shares
    /// one): the matcher takes the second-best distance outside the best's group.
    pub groups: Vec<u32>,
}

impl FrameFeatures {
    /// Descriptors (host CPU reference, bit-exact with the kernel) of the front end's
    /// keypoints of `frame`.
    pub fn describe(
        frame: &GrayImage,
        keypoints: &[Keypoint],
        layout: &PyramidLayout,
        config: &FrontendConfig,
    ) -> Result<Self> {
        let pyramid = cpu_pyramid(frame.as_raw(), frame.width(), frame.height(), layout)?;
        Ok(Self {
            positions: keypoints
                .iter()
                .map(|k| k.position_level0(layout))
                .collect(),
            descriptors: cpu_descriptors(&pyramid.smooth, layout, keypoints)?,
            groups: same_point_groups(keypoints, layout, config.duplicate_radius2),
        })
    }

    /// The features at the given indices.
    pub fn subset(&self, keep: &[usize]) -> Self {
        Self {
            positions: keep.iter().map(|&i| self.positions[i]).collect(),
            descriptors: keep.iter().map(|&i| self.descriptors[i]).collect(),
            groups: keep.iter().map(|&i| self.groups[i]).collect(),
        }
    }

    /// Number of keypoints.
    pub fn len(&self) -> usize {
        self.positions.len()
    }

    /// True when there are no keypoints.
    pub fn is_empty(&self) -> bool {
        self.positions.is_empty()
    }
}

/// One match of the pattern in a mobile frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PatternMatch {
    /// The matched keypoint's pixel in the mobile frame (level-0 px).
    pub mobile_px: [f64; 2],
    /// Index of the matched pattern keypoint.
    pub pattern_index: usize,
    /// Hamming distance of the two descriptors (0..=256).
    pub distance: u32,
}

/// Matches the pattern's descriptors against those of the `candidates` of `mobile`.
pub fn match_pattern(
    pattern: &FrameFeatures,
    mobile: &FrameFeatures,
    candidates: &[usize],
    config: &FrontendConfig,
) -> Vec<PatternMatch> {
    if candidates.is_empty() || pattern.is_empty() {
        return Vec::new();
    }
    let band = mobile.subset(candidates);
    cpu_match_grouped(
        &pattern.descriptors,
        &band.descriptors,
        [&pattern.groups, &band.groups],
        config.ratio,
        config.mutual,
    )
    .into_iter()
    .map(|m| PatternMatch {
        mobile_px: band.positions[m.desired as usize],
        pattern_index: m.current as usize,
        distance: m.distance,
    })
    .collect()
}

/// The keypoints of a mobile frame between the extremal epipolar lines of the patch of
/// `radius_px` about `pick`: those whose epipolar line in the fixed frame passes within the
/// radius of the pick (`f`: `x_mᵀ F x_f = 0`).
pub fn band_candidates(
    mobile: &FrameFeatures,
    f: &nalgebra::Matrix3<f64>,
    pick: [f64; 2],
    radius_px: f64,
) -> Vec<usize> {
    let ft = f.transpose();
    (0..mobile.len())
        .filter(|&i| {
            let p = mobile.positions[i];
            let line = ft * Vector3::new(p[0], p[1], 1.0);
            point_line_distance(&line, pick) <= radius_px
        })
        .collect()
}

/// Renders frames and runs the front end on the backend asked for.
pub struct FrameSource {
    frontend: Frontend,
    gpu: Option<Box<GpuRenderer>>,
    render: RenderOptions,
    seed: u64,
    /// Accumulated milliseconds and frames.
    pub render_ms: f64,
    /// Accumulated front-end milliseconds.
    pub frontend_ms: f64,
    /// Mobile frames rendered for the law.
    pub frames: usize,
}

impl FrameSource {
    /// A frame source on `pixel.backend` with the given front-end configuration; `seed` derives
    /// each frame's image-noise seed.
    pub fn new(pixel: &PixelOptions, seed: u64, config: FrontendConfig) -> Result<Self> {
        let frontend = Frontend::new(config, pixel.backend)?
            .keep_keypoints(true)
            .refine(None)
            .profile_stages(false);
        let gpu = match frontend.gpu_context() {
            Some(ctx) => Some(Box::new(GpuRenderer::new(ctx)?)),
            None => None,
        };
        Ok(Self {
            frontend,
            gpu,
            render: RenderOptions {
                noise_sigma: pixel.image_noise_grey,
                ..RenderOptions::default()
            },
            seed,
            render_ms: 0.0,
            frontend_ms: 0.0,
            frames: 0,
        })
    }

    /// "cpu" or "gpu".
    pub fn backend_name(&self) -> &'static str {
        self.frontend.backend_name()
    }

    /// The front end's configuration.
    pub fn config(&self) -> &FrontendConfig {
        self.frontend.config()
    }

    /// Render options of frame `k` (`u64::MAX`: the fixed frame).
    pub fn options(&self, k: u64) -> RenderOptions {
        RenderOptions {
            noise_seed: frame_noise_seed(self.seed, k),
            ..self.render
        }
    }

    /// Renders frame `k` of a camera on the backend's renderer.
    pub fn render(
        &mut self,
        scene: &RenderScene,
        camera: &PosedCamera,
        k: u64,
    ) -> Result<GrayImage> {
        let rc = render_camera(camera)?;
        let options = self.options(k);
        match &mut self.gpu {
            Some(renderer) => renderer.render(scene, &rc, &options),
            None => render_cpu(scene, &rc, &options),
        }
    }

    /// The front end's features of the square region of interest of half side `half_px`
    /// about `centre` (clipped to the image), in the image's pixel coordinates. The crop
    /// becomes the front end's kept frame.
    pub fn roi_features(
        &mut self,
        image: &GrayImage,
        centre: [f64; 2],
        half_px: u32,
    ) -> Result<FrameFeatures> {
        let (w, h) = (image.width() as i64, image.height() as i64);
        let (cx, cy) = (centre[0].round() as i64, centre[1].round() as i64);
        let half = half_px as i64;
        let (x0, y0) = ((cx - half).clamp(0, w - 1), (cy - half).clamp(0, h - 1));
        let (x1, y1) = (
            (cx + half + 1).clamp(x0 + 1, w),
            (cy + half + 1).clamp(y0 + 1, h),
        );
        let crop = image::imageops::crop_imm(
            image,
            x0 as u32,
            y0 as u32,
            (x1 - x0) as u32,
            (y1 - y0) as u32,
        )
        .to_image();
        let pair = self.frontend.match_pair(&crop, &crop)?;
        let keypoints = pair.keypoints.as_ref().map_or(&[][..], |k| k[1].as_slice());
        let mut f =
            FrameFeatures::describe(&crop, keypoints, &pair.layouts[1], self.frontend.config())?;
        for p in &mut f.positions {
            p[0] += x0 as f64;
            p[1] += y0 as f64;
        }
        Ok(f)
    }

    /// Renders mobile frame `k` and returns the front end's keypoints of it, described, and
    /// the frame.
    pub fn mobile_frame(
        &mut self,
        scene: &RenderScene,
        camera: &PosedCamera,
        k: u64,
    ) -> Result<(FrameFeatures, GrayImage)> {
        let rc = render_camera(camera)?;
        let options = self.options(k);
        let (w, h) = (camera.intrinsics.width, camera.intrinsics.height);
        let t = Instant::now();
        let (pair, frame) = match &mut self.gpu {
            None => {
                let frame = render_cpu(scene, &rc, &options)?;
                self.render_ms += t.elapsed().as_secs_f64() * 1e3;
                let t = Instant::now();
                let pair = self.frontend.match_current(&frame)?;
                self.frontend_ms += t.elapsed().as_secs_f64() * 1e3;
                (pair, frame)
            }
            Some(renderer) => {
                // The frame is rendered into the front end's input in the same submission.
                let mut encode = |_: &crate::gpu::GpuContext,
                                  encoder: &mut wgpu::CommandEncoder,
                                  target: &wgpu::Buffer| {
                    renderer.encode(encoder, scene, &rc, &options, target)
                };
                let out = self.frontend.match_current_encoded(w, h, &mut encode)?;
                self.frontend_ms += t.elapsed().as_secs_f64() * 1e3;
                out
            }
        };
        let t = Instant::now();
        let keypoints = pair.keypoints.as_ref().map_or(&[][..], |k| k[0].as_slice());
        let features =
            FrameFeatures::describe(&frame, keypoints, &pair.layouts[0], self.frontend.config())?;
        self.frontend_ms += t.elapsed().as_secs_f64() * 1e3;
        self.frames += 1;
        Ok((features, frame))
    }
}

/// Depth map of a posed camera.
pub fn depth_map(scene: &RenderScene, camera: &PosedCamera) -> Result<Vec<f32>> {
    render_cpu_depth(scene, &render_camera(camera)?)
}

/// The executed screw under actuation noise: each component scaled by 1 + N(0, σ).
pub fn actuate(screw: &Vector6<f64>, sigma: f64, rng: &mut SimRng) -> Vector6<f64> {
    let mut out = *screw;
    if sigma > 0.0 {
        for v in out.iter_mut() {
            *v *= 1.0 + sigma * rng.gaussian();
        }
    }
    out
}

/// Pixel-mode sensing of the search loop.
struct PixelSensing {
    scene: SearchPixelScene,
    source: FrameSource,
    setup: SearchSetup,
    pattern: FrameFeatures,
    /// Surface points of the pattern keypoints (fixed depth map) and whether on the object.
    pattern_points: Vec<Option<(Point3<f64>, bool)>>,
    object_moved: Vector3<f64>,
    radius_px: f64,
    actuation_sigma: f64,
    actuation_rng: SimRng,
    figures: SearchPixelFigures,
    keypoints_total: usize,
    candidates_total: usize,
    matches_total: usize,
    true_total: usize,
    match_ms: f64,
    true_match_px: f64,
    started: Instant,
    /// Keep every this many steps (and the last) for pictures.
    keep_every: Option<usize>,
    pictures: Option<SearchPictures>,
    /// The last view the law chained, for pictures: step, frame, candidates, matches.
    last_view: Option<LastView>,
    /// Wall-clock milliseconds spent on pictures alone (left out of the loop's rate).
    picture_ms: f64,
}

/// A chained view as a picture shows it.
struct LastView {
    step: usize,
    frame: GrayImage,
    candidates: Vec<[f64; 2]>,
    matches: Vec<([f64; 2], [f64; 2])>,
}

impl SearchSensing for PixelSensing {
    fn view(&mut self, k: usize, mobile: &PosedCamera, pick: [f64; 2]) -> Result<Vec<[f64; 2]>> {
        let (features, frame) = self
            .source
            .mobile_frame(&self.scene.render, mobile, k as u64)?;
        let t = Instant::now();
        let f = self.setup.fundamental(&mobile.camera_from_world)?;
        let candidates = band_candidates(&features, &f, pick, self.radius_px);
        let matches = match_pattern(&self.pattern, &features, &candidates, self.source.config());
        self.match_ms += t.elapsed().as_secs_f64() * 1e3;
        self.keypoints_total += features.len();
        self.candidates_total += candidates.len();
        self.matches_total += matches.len();
        // Score: the pattern keypoint's surface point, moved with the object, projects near
        // the matched keypoint.
        for m in &matches {
            if let Some((p, on_object)) = self.pattern_points[m.pattern_index] {
                let p = if on_object { p + self.object_moved } else { p };
                if mobile.project(&p).is_some_and(|q| {
                    (q[0] - m.mobile_px[0]).hypot(q[1] - m.mobile_px[1]) <= self.true_match_px
                }) {
                    self.true_total += 1;
                }
            }
        }
        if self.pictures.is_some() {
            let t = Instant::now();
            self.last_view = Some(LastView {
                step: k,
                frame,
                candidates: candidates.iter().map(|&i| features.positions[i]).collect(),
                matches: matches
                    .iter()
                    .map(|m| (self.pattern.positions[m.pattern_index], m.mobile_px))
                    .collect(),
            });
            self.picture_ms += t.elapsed().as_secs_f64() * 1e3;
        }
        Ok(matches.iter().map(|m| m.mobile_px).collect())
    }

    fn step_done(
        &mut self,
        k: usize,
        mobile: &PosedCamera,
        pick: [f64; 2],
        phase: &'static str,
        last: bool,
    ) -> Result<()> {
        let keep = self
            .keep_every
            .is_some_and(|every| k.is_multiple_of(every.max(1)) || last);
        if !keep || self.pictures.is_none() {
            return Ok(());
        }
        let t = Instant::now();
        let (frame, candidates, matches) = match self.last_view.take() {
            Some(v) if v.step == k => (v.frame, v.candidates, v.matches),
            // No view chained this step: render the one the camera has, for the picture
            // alone (the CPU reference gives the pixels either backend would).
            _ => {
                let options = self.source.options(k as u64);
                let frame = render_cpu(&self.scene.render, &render_camera(mobile)?, &options)?;
                (frame, Vec::new(), Vec::new())
            }
        };
        let f = self.setup.fundamental(&mobile.camera_from_world)?;
        if let Some(pictures) = &mut self.pictures {
            pictures.kept.push(SearchKept {
                step: k,
                phase,
                mobile_frame: frame,
                pick,
                pick_line: line_in_desired(&f, pick),
                candidates,
                matches,
            });
        }
        self.picture_ms += t.elapsed().as_secs_f64() * 1e3;
        Ok(())
    }

    fn take_pictures(&mut self) -> Option<SearchPictures> {
        self.pictures.take()
    }

    fn matches_per_frame(&self) -> Option<f64> {
        Some(self.matches_total as f64 / self.source.frames.max(1) as f64)
    }

    fn object_centre(&self) -> Point3<f64> {
        self.scene.object_centre
    }

    fn move_object(&mut self, d: &Vector3<f64>) {
        self.scene.move_object(d);
        self.object_moved += d;
    }

    fn target(&self) -> Point3<f64> {
        self.scene.front_face_centre()
    }

    fn execute(&mut self, screw: &Vector6<f64>) -> Vector6<f64> {
        actuate(screw, self.actuation_sigma, &mut self.actuation_rng)
    }

    fn figures(
        &self,
        steps: usize,
        control_ms: f64,
        accepted_per_view: f64,
    ) -> Option<SearchPixelFigures> {
        let frames = self.source.frames.max(1) as f64;
        let n = steps.max(1) as f64;
        let seconds = self.started.elapsed().as_secs_f64() - self.picture_ms * 1e-3;
        Some(SearchPixelFigures {
            steps_per_second: steps as f64 / seconds.max(1e-9),
            mean_inliers: accepted_per_view,
            frames_rendered: self.source.frames,
            stage_ms: StageMeans {
                render: self.source.render_ms / n,
                frontend: self.source.frontend_ms / n,
                estimate: self.match_ms / n,
                control: control_ms / n,
            },
            mean_keypoints: self.keypoints_total as f64 / frames,
            mean_candidates: self.candidates_total as f64 / frames,
            true_match_fraction: self.true_total as f64 / self.matches_total.max(1) as f64,
            wall_time_s: seconds,
            ..self.figures.clone()
        })
    }

    fn sensing(&self) -> &'static str {
        "pixels"
    }

    fn backend(&self) -> String {
        self.source.backend_name().into()
    }
}

/// Runs one search in pixel mode (`fixed`, `mobile`: the points-mode cameras).
pub(crate) fn run(
    s: &SearchScenario,
    pixel: &PixelOptions,
    fixed: &PosedCamera,
    mobile: &PinholeCamera,
) -> Result<SearchRun> {
    let started = Instant::now();
    pixel.validate()?;
    let c = s.pixel_config;
    c.validate()?;
    let (fw, fh) = (pixel.width * c.fixed_scale, pixel.height * c.fixed_scale);
    let fixed_px = PosedCamera::new(
        scaled_camera(&fixed.intrinsics, fw, fh)?,
        fixed.camera_from_world,
    );
    let mobile_px = scaled_camera(mobile, pixel.width, pixel.height)?;
    let setup = SearchSetup {
        fixed: fixed_px,
        mobile: mobile_px,
        segment_near_m: s.segment_near_m,
        segment_length_m: s.segment_length_m,
    };
    let object0 = draw_object(s, fixed)?;
    let pick0 = first_pick(s, &setup, &object0)?;
    setup.segment(pick0)?;
    let world = draw_world(s, fixed, mobile)?;
    let scene = SearchPixelScene::new(world.object0, &fixed_px, &c, s.seed)?;

    let mut config = pixel_frontend_config();
    config.max_features = c.max_features;
    let mut source = FrameSource::new(pixel, s.seed, config)?;
    let fixed_frame = source.render(&scene.render, &fixed_px, u64::MAX)?;
    let fixed_depth = depth_map(&scene.render, &fixed_px)?;
    let pick_shows_object =
        surface_point(&fixed_px, &fixed_depth, pick0).is_some_and(|p| scene.on_object(&p));
    let radius_px = c.patch_radius_px * fw as f64 / 640.0;
    let roi = source.roi_features(
        &fixed_frame,
        pick0,
        radius_px.ceil() as u32 + c.roi_margin_px,
    )?;
    let keep: Vec<usize> = (0..roi.len())
        .filter(|&i| {
            let p = roi.positions[i];
            (p[0] - pick0[0]).hypot(p[1] - pick0[1]) <= radius_px
        })
        .collect();
    let pattern = roi.subset(&keep);
    let pattern_points: Vec<Option<(Point3<f64>, bool)>> = pattern
        .positions
        .iter()
        .map(|p| surface_point(&fixed_px, &fixed_depth, *p).map(|w| (w, scene.on_object(&w))))
        .collect();
    let pattern_on_object = pattern_points
        .iter()
        .filter(|p| p.is_some_and(|(_, on)| on))
        .count();
    // Object pixels in the mobile camera's first view.
    let start_camera = PosedCamera::new(mobile_px, world.world_from_mobile.inverse());
    let start_depth = depth_map(&scene.render, &start_camera)?;
    let object_pixels_at_start = (0..mobile_px.height)
        .flat_map(|y| (0..mobile_px.width).map(move |x| [x as f64, y as f64]))
        .filter(|px| {
            surface_point(&start_camera, &start_depth, *px).is_some_and(|p| scene.on_object(&p))
        })
        .count();
    debug_assert!(
        object_pixels_at_start == 0
            || object_in_view(
                &start_camera,
                &scene.object_centre,
                c.object_half_m * 3f64.sqrt()
            )
    );

    let figures = SearchPixelFigures {
        steps_per_second: 0.0,
        mean_inliers: 0.0,
        frames_rendered: 0,
        stage_ms: StageMeans::default(),
        image_noise_grey: pixel.image_noise_grey,
        actuation_noise: pixel.actuation.relative_sigma,
        fixed_image_size: [fw, fh],
        pick_shows_object,
        pattern_keypoints: pattern.len(),
        pattern_on_object,
        object_pixels_at_start,
        mean_keypoints: 0.0,
        mean_candidates: 0.0,
        true_match_fraction: 0.0,
        wall_time_s: 0.0,
    };
    let pictures = pixel.keep_every.map(|_| SearchPictures {
        fixed_frame: fixed_frame.clone(),
        patch_radius_px: radius_px,
        pattern: pattern.positions.clone(),
        kept: Vec::new(),
    });
    let mut sensing = PixelSensing {
        scene,
        source,
        setup,
        pattern,
        pattern_points,
        object_moved: Vector3::zeros(),
        radius_px,
        actuation_sigma: pixel.actuation.relative_sigma,
        actuation_rng: SimRng::new(s.seed ^ 0xAC70_A7E0),
        figures,
        keypoints_total: 0,
        candidates_total: 0,
        matches_total: 0,
        true_total: 0,
        match_ms: 0.0,
        true_match_px: c.true_match_px,
        started,
        keep_every: pixel.keep_every,
        pictures,
        last_view: None,
        picture_ms: 0.0,
    };
    // The candidates are already between the patch's extremal epipolar lines: the law's band
    // (around the pick's line) is the whole image.
    let mut gains = s.gains;
    gains.search_band_px = (mobile_px.width as f64).hypot(mobile_px.height as f64);
    run_loop(s, setup, gains, c.likelihood, world, &mut sensing)
}
