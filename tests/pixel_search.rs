//! The epipolar-line search (paper 003) in pixel mode: rendered fixed and mobile frames, the
//! object (a textured box) outside the mobile camera's view at the start, found by matching
//! the fixed frame's patch descriptors along the epipolar line.

use std::time::Instant;

use episervo::sim::pixel_loop::ActuationNoise;
use episervo::sim::pixel_scenarios::PixelOptions;
use episervo::sim::search_run::{run_search, SearchRun, SearchScenario};
use episervo::vision::frontend::Backend;

fn pixel_options(image_noise: f64, actuation_noise: f64) -> PixelOptions {
    PixelOptions {
        backend: Backend::Cpu,
        image_noise_grey: image_noise,
        actuation: ActuationNoise {
            relative_sigma: actuation_noise,
        },
        ..PixelOptions::default()
    }
}

fn scenario(seed: u64, pixels: PixelOptions) -> SearchScenario {
    SearchScenario {
        seed,
        pixels: Some(pixels),
        ..SearchScenario::default()
    }
}

/// Twice the points-mode tolerance (one bin).
fn tolerance(run: &SearchRun) -> f64 {
    2.0 * run.summary.bin_width_m
}

fn line(seed: u64, run: &SearchRun, seconds: f64) -> String {
    let s = &run.summary;
    let p = s.pixels.as_ref().unwrap();
    format!(
        "{seed:>4} {:>9} {:>7.3} {:>7.3} {:>7.3} {:>6.1} {:>5} {:>5} {:>6} {:>7.1} {:>6.2} {:>7} {:>7.1}",
        s.converged,
        s.true_depth_m,
        s.depth_estimate_m,
        s.depth_error_m,
        s.start_object_angle_deg,
        p.object_pixels_at_start,
        p.pattern_keypoints,
        s.views_used,
        s.mean_matches,
        p.true_match_fraction,
        s.steps,
        seconds
    )
}

const HEADER: &str = "seed converged    true     est   error  angle0 objpx  patt  views  matches  true%   steps  wall s";

/// Seed 1 on the CPU backend: the object starts out of view (not one pixel of it in the first
/// mobile frame), the search finds it and its depth within two bins.
#[test]
fn seed_1_finds_the_object_from_out_of_view() {
    let t = Instant::now();
    let run = run_search(&scenario(1, pixel_options(0.0, 0.0))).unwrap();
    let seconds = t.elapsed().as_secs_f64();
    let s = &run.summary;
    let p = s.pixels.as_ref().unwrap();
    println!("{HEADER}\n{}", line(1, &run, seconds));
    println!(
        "sensing {} backend {} image {:?} fixed {:?}; keypoints {:.0}, candidates {:.0} per frame; \
         {} frames, render {:.1} ms, front end {:.1} ms, matching {:.2} ms per frame; \
         {:.1} steps/s",
        s.sensing,
        s.backend,
        s.image_size,
        p.fixed_image_size,
        p.mean_keypoints,
        p.mean_candidates,
        p.frames_rendered,
        p.render_ms,
        p.frontend_ms,
        p.match_ms,
        p.steps_per_second
    );
    assert_eq!(s.sensing, "pixels");
    assert_eq!(s.backend, "cpu");
    assert!(!s.object_in_view_at_start, "object in view at the start");
    assert_eq!(
        p.object_pixels_at_start, 0,
        "object pixels in the first frame"
    );
    assert!(p.pick_shows_object);
    assert!(s.converged, "no decision: {s:?}");
    assert!(
        s.depth_error_m <= tolerance(&run),
        "depth error {:.3} m > {:.3} m",
        s.depth_error_m,
        tolerance(&run)
    );
}

/// Seeds 1..=8 (`PIXEL_SEARCH_SEEDS=N` for 1..=N), without and with image and actuation
/// noise (run with `--release -- --ignored --nocapture`).
#[test]
#[ignore]
fn sweep_seeds_with_and_without_noise() {
    let seeds: u64 = std::env::var("PIXEL_SEARCH_SEEDS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(8);
    let mut failures = Vec::new();
    let conditions = [
        ("clean", 0.0, 0.0),
        ("image noise 2 grey, actuation 2 %", 2.0, 0.02),
    ];
    for (label, image_noise, actuation) in conditions {
        println!("\n{label}\n{HEADER}");
        for seed in 1..=seeds {
            let t = Instant::now();
            let run = run_search(&scenario(seed, pixel_options(image_noise, actuation))).unwrap();
            println!("{}", line(seed, &run, t.elapsed().as_secs_f64()));
            let s = &run.summary;
            if !(s.converged && s.depth_error_m <= tolerance(&run)) || s.object_in_view_at_start {
                failures.push((label, seed));
            }
        }
    }
    assert!(failures.is_empty(), "failed: {failures:?}");
}
