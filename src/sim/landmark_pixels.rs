//! `landmark-fov` in pixel mode: the unicycle servoing on a textured planar landmark lying on
//! the floor, seen only through rendered images (homography of the matched landmark features).
//!
//! What the camera can serve. The law sees the landmark only through matches of the current
//! frame against the goal frame. The landmark lies on the floor 0.3 m below a level camera,
//! so it is seen at grazing angles (14° below the horizon at r* = 1.2 m, 7° at 2r*, 6° from
//! the paper's start at 2.75 m): foreshortened 4–9× along the line of sight. Seen from another
//! polar angle θ, its texture is turned *in the floor plane* by θ before that foreshortening,
//! which in the image is a shear, not a rotation: at r* and θ = 15° the local map between the
//! two views already has singular values 2.7:1, and the front end's descriptors (invariant to
//! image rotation and scale only) stop matching. Moving away along the goal's line of sight
//! changes the foreshortening too (1.5× from r* to 1.5 r*). Measured correct inliers of the
//! goal frame's homography (`tests/sim/pixel_landmark.rs`, `servable_region_report`), this
//! landmark at 320×240: 323 at the goal, 56–61 at θ 10° and 17–18 at 15° (r*), 18–25 at
//! r 1.56 m and θ 10°, 0–7 at r ≥ 2.4 m whatever θ, 0–2 at the paper's start (r 2.76 m,
//! θ 120°). Neither the landmark's size (0.5–1.2 m), its texture cell (2–15 cm) nor the image
//! size changes the picture: at 1280×960 a 1 m landmark (2 cm cells) gives 53–65 at θ 20°
//! (r*), 0–5 at 30°, none at 60°, and at most 8 from r 2.4 m. The paper's start and the points
//! mode's seeded starts (|θ| 15–150°, r up to 2r*) are beyond what goal-image matching serves.
//! Pixel mode works in the region it can serve, and says so when asked for more:
//! - the annulus is r* ≤ r ≤ `PIXEL_R_MAX_FACTOR`·r* (gain `r_max_factor`);
//! - a start must be within `PIXEL_MAX_START_THETA_DEG` of the goal's radial line and
//!   `PIXEL_MAX_START_RADIUS_FACTOR`·r* of the landmark, with the landmark in the image
//!   ([`check_pixel_start`] names the limit a start breaks);
//! - the margin a is the points mode's 50 px scaled with the image width;
//! - the landmark is `PIXEL_LANDMARK_SIDE_M` wide with `PIXEL_CELL_M` texture cells: a larger
//!   one gives more matches but fills the image at r* (1 m: 272 of 320 px), so that, held on
//!   an image edge, its centre stays almost on the optical axis and the T-curves barely turn
//!   the robot about it; 0.6 m spans 127 px at r*.

use super::landmark_run::{self, GOAL_RADIUS_M, PLANE_HEIGHT_M};
use super::pixel_loop::{run_pixel_loop, PixelLoopConfig};
use super::pixel_scenarios::{
    figures, into_loop_result, law_camera, loop_config, pipeline, scaled_camera, PixelOptions,
    PixelScene,
};
use super::pose::PlanarPose;
use super::runner::Base;
use super::scenario::{finish, ScenarioOptions, ScenarioRun};
use super::scene::Scene;
use crate::control::landmark_fov::{LandmarkFov, LandmarkFovGains};
use crate::geometry::PinholeCamera;
use crate::pipeline::{GeometryModel, ServoPipeline};
use crate::render::RenderScene;
use crate::{Error, Result};

/// Side of the square landmark in pixel mode (points mode: 0.5 m).
pub const PIXEL_LANDMARK_SIDE_M: f64 = 0.6;
/// Texture cell of the landmark (its 4×4 and 16×16 blocks are 12 and 48 cm).
pub const PIXEL_CELL_M: f64 = 0.03;
/// Annulus in pixel mode: r_max = this × r* (points mode: 2).
pub const PIXEL_R_MAX_FACTOR: f64 = 1.3;
/// Farthest start from the landmark: this × r* (a start may begin outside the annulus).
pub const PIXEL_MAX_START_RADIUS_FACTOR: f64 = 1.4;
/// Largest polar angle |θ| of a start (degrees).
pub const PIXEL_MAX_START_THETA_DEG: f64 = 10.0;
/// Width (px) the points mode's margin a refers to.
const NATIVE_WIDTH_PX: f64 = 640.0;

/// `landmark-fov` in pixels: a textured square landmark of side `side_m` and texture cells of
/// `cell_m`, lying on the floor plane 0.3 m below the camera, centred r* ahead of the goal,
/// on an untextured floor. Its corners stand for it in the start check and the plot.
pub fn landmark_scene(side_m: f64, cell_m: f64) -> Result<PixelScene> {
    let mut scene = PixelScene::new(RenderScene::new(110));
    let h = 0.5 * side_m;
    scene.render.add_floor(
        [-h, h],
        [GOAL_RADIUS_M - h, GOAL_RADIUS_M + h],
        PLANE_HEIGHT_M,
        0x1A4D,
        cell_m,
    )?;
    scene.landmarks.points = vec![
        [-h, PLANE_HEIGHT_M, GOAL_RADIUS_M - h],
        [h, PLANE_HEIGHT_M, GOAL_RADIUS_M - h],
        [h, PLANE_HEIGHT_M, GOAL_RADIUS_M + h],
        [-h, PLANE_HEIGHT_M, GOAL_RADIUS_M + h],
    ];
    Ok(scene)
}

/// The law's gains in pixel mode: the points mode's, with the annulus the camera can serve
/// and the margin scaled with the image width.
pub fn pixel_gains(width: u32) -> LandmarkFovGains {
    let native = LandmarkFovGains::default();
    LandmarkFovGains {
        r_max_factor: PIXEL_R_MAX_FACTOR,
        margin_px: native.margin_px * width as f64 / NATIVE_WIDTH_PX,
        ..native
    }
}

/// The pixel-mode camera at `width`×`height` (the points mode's field of view).
pub fn pixel_camera(width: u32, height: u32) -> Result<PinholeCamera> {
    let (native, _) = landmark_run::setup()?;
    scaled_camera(&native, width, height)
}

/// The paper's start brought into the region pixel mode can serve: like the paper's, outside
/// the annulus (r = 1.4 r* > r_max) on the θ > 0 side with the landmark left of the optical
/// axis, so the law runs modes 3, 4, 1, 2, … then 5 as in the paper.
pub fn pixel_start() -> PlanarPose {
    let theta = PIXEL_MAX_START_THETA_DEG.to_radians();
    landmark_run::pose_from_polar(
        PIXEL_MAX_START_RADIUS_FACTOR * GOAL_RADIUS_M,
        theta,
        theta + 10f64.to_radians(),
    )
}

/// Smallest distance (px) of the landmark's corners to the image border from `pose` (−∞ when
/// one is behind the camera).
fn corner_margin_px(camera: &PinholeCamera, scene: &Scene, pose: &PlanarPose) -> f64 {
    let (w, h) = (camera.width as f64, camera.height as f64);
    scene
        .points
        .iter()
        .map(|&p| {
            let c = pose.camera_from_world(p);
            match camera.project(c).filter(|_| c[2] >= 0.05) {
                Some(q) => (q[0] + 0.5)
                    .min(q[1] + 0.5)
                    .min(w - 0.5 - q[0])
                    .min(h - 0.5 - q[1]),
                None => f64::NEG_INFINITY,
            }
        })
        .fold(f64::INFINITY, f64::min)
}

/// A start pixel mode can serve: r* ≤ r ≤ 1.4 r*, |θ| ≤ 10°, and the whole landmark in the
/// image with a/2 to spare. The error names the limit and why it exists.
pub fn check_pixel_start(
    start: &PlanarPose,
    camera: &PinholeCamera,
    scene: &PixelScene,
    gains: &LandmarkFovGains,
) -> Result<()> {
    let finite = start.x_m.is_finite() && start.z_m.is_finite() && start.heading_rad.is_finite();
    if !finite {
        return Err(Error::InvalidInput("start pose must be finite".into()));
    }
    let (r, theta) = landmark_run::polar_of(start);
    let r_far = PIXEL_MAX_START_RADIUS_FACTOR * GOAL_RADIUS_M;
    let why = "the landmark lies on the floor 0.3 m below the camera and is seen at grazing \
               angles; the front end matches the goal image's texture only from nearby views \
               (correct matches at 320×240: 56–61 at θ 10° and 17–18 at θ 15° from r*, 18–25 at \
               r 1.56 m and θ 10°, at most 7 from r ≥ 2.4 m, 0–2 from the paper's start at r \
               2.75 m, θ 120°; at 1280×960 at most 5 at θ 30° and none at 60°)";
    if r < GOAL_RADIUS_M - 1e-9 || r > r_far {
        return Err(Error::InvalidInput(format!(
            "start (r {r:.2} m, θ {:.1}°) cannot be served in pixel mode: its distance to the \
             landmark must be in [r* = {GOAL_RADIUS_M}, {r_far:.2}] m ({why})",
            theta.to_degrees()
        )));
    }
    if theta.to_degrees().abs() > PIXEL_MAX_START_THETA_DEG {
        return Err(Error::InvalidInput(format!(
            "start (r {r:.2} m, θ {:.1}°) cannot be served in pixel mode: its polar angle must \
             be within ±{PIXEL_MAX_START_THETA_DEG}° of the goal's radial line ({why})",
            theta.to_degrees()
        )));
    }
    let margin = corner_margin_px(camera, &scene.landmarks, start);
    if margin < 0.5 * gains.margin_px {
        return Err(Error::InvalidInput(format!(
            "start (r {r:.2} m, θ {:.1}°, ψ {:.1}°) cannot be served in pixel mode: the landmark \
             is not entirely in the {}×{} image with {:.1} px to spare (closest corner {margin:.1} \
             px from the border)",
            theta.to_degrees(),
            start.heading_rad.to_degrees(),
            camera.width,
            camera.height,
            0.5 * gains.margin_px
        )));
    }
    Ok(())
}

/// A seeded start for pixel mode, drawn as `landmark_run::seeded_start_in_annulus` draws (r,
/// side, θ, landmark bearing) but within the region pixel mode serves: r* ≤ r ≤ 1.4 r*,
/// 3° ≤ |θ| ≤ 10°, bearing ±12°, redrawn until [`check_pixel_start`] accepts it.
pub fn seeded_pixel_start(seed: u64, width: u32, height: u32) -> Result<PlanarPose> {
    let camera = pixel_camera(width, height)?;
    let scene = landmark_scene(PIXEL_LANDMARK_SIDE_M, PIXEL_CELL_M)?;
    let gains = pixel_gains(width);
    let mut rng = super::rng::SimRng::new(seed ^ 0x1A4D_9E15);
    for _ in 0..10_000 {
        let r = rng.range(1.0, PIXEL_MAX_START_RADIUS_FACTOR) * GOAL_RADIUS_M;
        let side = if rng.uniform() < 0.5 { -1.0 } else { 1.0 };
        let theta = side * rng.range(3.0, PIXEL_MAX_START_THETA_DEG).to_radians();
        let bearing = rng.range(-12.0, 12.0).to_radians();
        let pose = landmark_run::pose_from_polar(r, theta, theta - bearing);
        if check_pixel_start(&pose, &camera, &scene, &gains).is_ok() {
            return Ok(pose);
        }
    }
    Err(Error::InvalidInput(format!(
        "no start pixel mode can serve found for seed {seed} at {width}×{height}"
    )))
}

/// Runs `landmark-fov` in pixel mode; without `--start` it starts from [`pixel_start`].
pub fn run(options: &ScenarioOptions, pixel: &PixelOptions) -> Result<ScenarioRun> {
    let gains = pixel_gains(pixel.width);
    let camera = pixel_camera(pixel.width, pixel.height)?;
    let scene = landmark_scene(PIXEL_LANDMARK_SIDE_M, PIXEL_CELL_M)?;
    let start = options.start.unwrap_or_else(pixel_start);
    check_pixel_start(&start, &camera, &scene, &gains)?;
    let law = LandmarkFov::new(
        gains,
        law_camera(&camera, options.focal_scale)?,
        PLANE_HEIGHT_M,
    )?;
    let mut pipeline = pipeline(
        pixel,
        GeometryModel::Homography,
        options.seed,
        options.outlier_fraction,
        Box::new(law),
    )?;
    let config = loop_config(
        pixel,
        Base::Unicycle,
        landmark_run::CONTROL_RATE_HZ,
        400.0,
        options.seed,
    );
    run_landmark_loop(
        options,
        pixel,
        &config,
        &camera,
        &scene,
        start,
        &gains,
        &mut pipeline,
    )
}

/// Runs the pixel loop of `landmark-fov` (either landmark) from `start` and summarises it as
/// points mode does, with twice its tolerances and the annulus drawn.
#[allow(clippy::too_many_arguments)]
pub(crate) fn run_landmark_loop(
    options: &ScenarioOptions,
    pixel: &PixelOptions,
    config: &PixelLoopConfig,
    camera: &PinholeCamera,
    scene: &PixelScene,
    start: PlanarPose,
    gains: &LandmarkFovGains,
    pipeline: &mut ServoPipeline,
) -> Result<ScenarioRun> {
    let result = run_pixel_loop(config, camera, &scene.render, start, pipeline)?;
    let backend = pipeline.frontend().backend_name();
    let extras = figures(pixel, &result, backend);
    let (loop_result, pixel_result) = into_loop_result(result);
    let centre = (0.0, GOAL_RADIUS_M);
    let mut run = finish(
        landmark_run::NAME,
        options,
        start,
        &scene.landmarks,
        loop_result,
        pipeline.law(),
        super::pixel_scenarios::pixel_tolerances((
            landmark_run::POSITION_TOLERANCE_M,
            landmark_run::HEADING_TOLERANCE_DEG,
        )),
        landmark_run::panels(),
        vec![
            (centre, GOAL_RADIUS_M),
            (centre, gains.r_max_factor * GOAL_RADIUS_M),
        ],
        [pixel.width, pixel.height],
    );
    run.attach_pixels(extras, pixel_result);
    Ok(run)
}
