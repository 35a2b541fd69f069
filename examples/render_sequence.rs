//! Writes the frame sequence that `examples/servo_from_files.rs` serves from: the goal view of
//! the `auto-epipolar` pixel scene and the frames a camera sees while it turns and moves from
//! the scenario's +30° start toward the goal, rendered by the CPU reference renderer.
//!
//! ```sh
//! cargo run --release --example render_sequence -- data/sequence
//! ```

use std::path::PathBuf;

use episervo::render::RenderOptions;
use episervo::sim::pixel_loop::render_view;
use episervo::sim::pixel_scenarios::{auto_epipolar_scene, scaled_camera};
use episervo::sim::pose::PlanarPose;
use episervo::sim::scenario::{auto_epipolar_setup, auto_epipolar_trial_start};
use episervo::{Error, Result};

fn main() -> Result<()> {
    let dir = PathBuf::from(
        std::env::args()
            .nth(1)
            .unwrap_or_else(|| "data/sequence".into()),
    );
    let frames = dir.join("frames");
    std::fs::create_dir_all(&frames).map_err(|source| Error::Io {
        path: frames.clone(),
        source,
    })?;
    let seed = 1;
    let (native, _) = auto_epipolar_setup(seed)?;
    let camera = scaled_camera(&native, 320, 240)?;
    let scene = auto_epipolar_scene(seed)?;
    let options = RenderOptions {
        noise_sigma: 2.0,
        ..RenderOptions::default()
    };
    let save = |image: &image::GrayImage, path: PathBuf| {
        image.save(&path).map_err(|e| Error::Image {
            path,
            message: format!("cannot write: {e}"),
        })
    };
    save(
        &render_view(&scene.render, &camera, &PlanarPose::default(), &options)?,
        dir.join("goal.png"),
    )?;
    let start = auto_epipolar_trial_start(30.0);
    let count = 8;
    for i in 0..count {
        // From the start to 0.2 of the way before the goal: a rough approach path.
        let t = 0.8 * i as f64 / (count - 1) as f64;
        let pose = PlanarPose::new(
            start.x_m * (1.0 - t),
            start.z_m * (1.0 - t),
            start.heading_rad * (1.0 - t).powi(2),
        );
        let frame_options = RenderOptions {
            noise_seed: i as u64 + 1,
            ..options
        };
        let image = render_view(&scene.render, &camera, &pose, &frame_options)?;
        save(&image, frames.join(format!("frame_{i:03}.png")))?;
    }
    println!(
        "wrote {} and {count} frames in {}",
        dir.join("goal.png").display(),
        frames.display()
    );
    Ok(())
}
