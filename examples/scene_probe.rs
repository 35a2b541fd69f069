//! How well the front end serves the nonholonomic pixel scene: renders the goal view and views
//! along a path from paper 000's start (2, −3.5) to the goal, matches each against the goal,
//! estimates F, and prints the inliers and the epipoles beside their true values (from the
//! poses). `pixel_scenarios::pixel_frontend_config` cites these figures.
//!
//! ```sh
//! cargo run --release --example scene_probe -- [WIDTH HEIGHT] [orb]
//! ```
//! `orb` uses ORB's default selection instead of the pixel-mode one.

use episervo::geometry::{estimate_fundamental, PinholeCamera, RansacConfig};
use episervo::render::RenderOptions;
use episervo::sim::pixel_loop::render_view;
use episervo::sim::pixel_scenarios::{nonholonomic_scene, pixel_frontend_config, scaled_camera};
use episervo::sim::pose::PlanarPose;
use episervo::vision::frontend::{Backend, Frontend};
use episervo::vision::FrontendConfig;
use episervo::{Error, Result};

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let size = |i: usize, default: u32| -> Result<u32> {
        args.get(i).map_or(Ok(default), |s| {
            s.parse()
                .map_err(|_| Error::InvalidInput(format!("size {s:?} is not a number")))
        })
    };
    let (width, height) = (size(0, 320)?, size(1, 240)?);
    let config = if args.iter().any(|a| a == "orb") {
        FrontendConfig::default()
    } else {
        pixel_frontend_config()
    };
    let native = PinholeCamera::new(500.0, 500.0, 319.5, 239.5, 640, 480)?;
    let camera = scaled_camera(&native, width, height)?;
    let scene = nonholonomic_scene(1)?;
    let options = RenderOptions::default();
    let goal = render_view(&scene.render, &camera, &PlanarPose::default(), &options)?;
    let mut frontend = Frontend::new(config, Backend::Cpu)?;
    frontend.set_desired(&goal)?;
    println!("pose (x, z, heading) | matches inliers verdict | epipole x current, desired: estimated (true)");
    for i in 0..8 {
        let t = i as f64 / 8.0;
        let pose = PlanarPose::new(
            2.0 * (1.0 - t),
            -3.5 * (1.0 - t),
            (20.0 * (1.0 - t)).to_radians(),
        );
        let frame = render_view(&scene.render, &camera, &pose, &options)?;
        let pair = frontend.match_current(&frame)?;
        let current: Vec<[f64; 2]> = pair.matches.iter().map(|m| m.current).collect();
        let desired: Vec<[f64; 2]> = pair.matches.iter().map(|m| m.desired).collect();
        // The goal's centre seen from the current camera, and the current centre from the goal.
        let g = pose.camera_from_world([0.0, 0.0, 0.0]);
        let true_current = camera.fx * g[0] / g[2];
        let true_desired = camera.fx * pose.x_m / pose.z_m;
        let mut ransac = RansacConfig::default();
        ransac.threshold_px = 1.5;
        ransac.seed = i;
        let x = |e: Option<nalgebra::Vector3<f64>>| {
            e.map_or("-".to_string(), |e| {
                format!("{:.0}", e[0] / e[2] - camera.cx)
            })
        };
        let fit = match estimate_fundamental(&current, &desired, &ransac) {
            Ok(t) => format!(
                "{} {:?} | {} ({true_current:.0}), {} ({true_desired:.0})",
                t.num_inliers,
                t.degeneracy,
                x(t.epipole_current),
                x(t.epipole_desired)
            ),
            Err(e) => format!("- {e}"),
        };
        println!(
            "({:.2}, {:.2}, {:.0}°) | {} {fit}",
            pose.x_m,
            pose.z_m,
            pose.heading_rad.to_degrees(),
            pair.matches.len()
        );
    }
    Ok(())
}
