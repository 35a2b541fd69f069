//! `landmark-fov` in pixel mode: the unicycle servoing on a textured planar landmark lying on
//! the floor, seen only through rendered images (homography of the matched landmark features).

use super::pixel_loop::run_pixel_loop;
use super::pixel_scenarios::{
    figures, into_loop_result, law_camera, loop_config, pipeline, scaled_camera, PixelOptions,
    PixelScene,
};
use super::runner::Base;
use super::scenario::{finish, ScenarioOptions, ScenarioRun};
use crate::control::landmark_fov::{LandmarkFov, LandmarkFovGains};
use crate::pipeline::GeometryModel;
use crate::render::RenderScene;
use crate::Result;

/// `landmark-fov` in pixels: the textured square landmark lying on the floor plane, 0.3 m
/// below the camera, on an untextured floor.
pub fn landmark_scene(side_m: f64) -> Result<PixelScene> {
    use super::landmark_run::{GOAL_RADIUS_M, PLANE_HEIGHT_M};
    let mut scene = PixelScene::new(RenderScene::new(110));
    let h = 0.5 * side_m;
    scene.render.add_floor(
        [-h, h],
        [GOAL_RADIUS_M - h, GOAL_RADIUS_M + h],
        PLANE_HEIGHT_M,
        0x1A4D,
        0.02,
    )?;
    scene.landmarks.points = vec![
        [-h, PLANE_HEIGHT_M, GOAL_RADIUS_M - h],
        [h, PLANE_HEIGHT_M, GOAL_RADIUS_M - h],
        [h, PLANE_HEIGHT_M, GOAL_RADIUS_M + h],
        [-h, PLANE_HEIGHT_M, GOAL_RADIUS_M + h],
    ];
    Ok(scene)
}

pub fn run(options: &ScenarioOptions, pixel: &PixelOptions) -> Result<ScenarioRun> {
    use super::landmark_run::{self, GOAL_RADIUS_M, PLANE_HEIGHT_M};
    let gains = LandmarkFovGains::default();
    let (native, _) = landmark_run::setup()?;
    let camera = scaled_camera(&native, pixel.width, pixel.height)?;
    let scene = landmark_scene(landmark_run::LANDMARK_SIDE_M)?;
    let start = options.start.unwrap_or_else(landmark_run::paper_start);
    landmark_run::check_start(&start, &gains)?;
    let law = LandmarkFov::new(
        gains,
        law_camera(&camera, options.focal_scale)?,
        PLANE_HEIGHT_M,
    )?;
    let mut pipeline = pipeline(
        pixel,
        GeometryModel::Homography,
        options.seed,
        Box::new(law),
    )?;
    let config = loop_config(
        pixel,
        Base::Unicycle,
        landmark_run::CONTROL_RATE_HZ,
        400.0,
        options.seed,
    );
    let result = run_pixel_loop(&config, &camera, &scene.render, start, &mut pipeline)?;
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
