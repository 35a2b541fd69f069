//! The epipolar-line search (paper 003) in pixel mode: rendered fixed and mobile frames, the
//! object (a textured box) outside the mobile camera's view at the start, found by matching
//! the fixed frame's patch descriptors along the epipolar line.

use crate::common;

use std::time::Instant;

use episervo::sim::pixel_loop::ActuationNoise;
use episervo::sim::pixel_pictures::MAX_PICTURES;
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

/// Seconds of the shortened search: past the start of the scan, so that chained views are
/// among the kept steps.
const SHORT_SEARCH_S: f64 = 4.8;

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

/// Seed 1 on the CPU backend through `episervo simulate ... --sensing pixels --out DIR`: the
/// object starts out of view (not one pixel of it in the first mobile frame), the search finds
/// it and its depth within two bins; the summary has the pixel-mode keys at its top level
/// (nothing nested, nothing twice) and the run writes its pictures and animation.
#[test]
fn seed_1_finds_the_object_from_out_of_view() {
    let dir = std::env::temp_dir().join(format!("episervo-search-cli-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let t = Instant::now();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_episervo"))
        .args(["simulate", "epipolar-line-search", "--sensing", "pixels"])
        .args(["--seed", "1", "--json", "--picture-every", "10", "--out"])
        .arg(&dir)
        .output()
        .unwrap();
    let seconds = t.elapsed().as_secs_f64();
    let s = common::json_stdout(&out);
    println!("{s:#}\n{seconds:.1} s");
    common::assert_pixel_summary_keys(&s);
    assert!(s.get("pixels").is_none(), "pixel figures nested");
    assert_eq!(s["backend"], "cpu");
    assert_eq!(s["image_size"], serde_json::json!([320, 240]));
    assert!(s["mean_inliers"].as_f64().unwrap() <= s["mean_matches"].as_f64().unwrap());
    assert_eq!(
        s["object_in_view_at_start"], false,
        "object in view at the start"
    );
    assert_eq!(
        s["object_pixels_at_start"], 0,
        "object pixels in the first frame"
    );
    assert_eq!(s["pick_shows_object"], true);
    assert_eq!(s["converged"], true, "no decision");
    let (error, bin) = (
        s["depth_error_m"].as_f64().unwrap(),
        s["bin_width_m"].as_f64().unwrap(),
    );
    assert!(
        error <= 2.0 * bin,
        "depth error {error:.3} m > {:.3} m",
        2.0 * bin
    );

    let steps = s["steps"].as_u64().unwrap() as usize;
    let csv = std::fs::read_to_string(dir.join("steps.csv")).unwrap();
    assert_eq!(csv.lines().count(), steps + 1);
    let last = format!("frames/step_{:04}.png", steps - 1);
    for file in [
        "fixed.png",
        "mobile_first.png",
        "frames/step_0000.png",
        &last,
    ] {
        let picture = image::open(dir.join(file)).unwrap_or_else(|e| panic!("{file}: {e}"));
        assert!(picture.width() >= 320, "{file}");
    }
    let step = image::open(dir.join("frames/step_0000.png")).unwrap();
    assert_eq!((step.width(), step.height()), (1280, 480));
    let pictures = std::fs::read_dir(dir.join("frames")).unwrap().count();
    assert!(
        (2..=MAX_PICTURES).contains(&pictures),
        "{pictures} pictures"
    );
    assert!(std::fs::metadata(dir.join("animation.gif")).unwrap().len() > 1000);
    let on_disk: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    assert_eq!(on_disk, s);
    let _ = std::fs::remove_dir_all(&dir);
}

/// Keeping steps for pictures (a mobile view rendered for the picture at each kept step the
/// law chains none) changes no step: a shortened search with and without them.
#[test]
fn pictures_change_no_step() {
    let short = |keep_every| SearchScenario {
        max_duration_s: SHORT_SEARCH_S,
        ..scenario(
            1,
            PixelOptions {
                keep_every,
                ..pixel_options(0.0, 0.0)
            },
        )
    };
    let plain = run_search(&short(None)).unwrap();
    let kept = run_search(&short(Some(7))).unwrap();
    assert!(plain.pictures.is_none());
    assert_eq!(format!("{:?}", plain.steps), format!("{:?}", kept.steps));
    let pictures = kept.pictures.expect("pictures kept");
    let last = kept.steps.len() - 1;
    assert_eq!(pictures.kept.first().map(|k| k.step), Some(0));
    assert_eq!(pictures.kept.last().map(|k| k.step), Some(last));
    assert!(
        pictures.kept.iter().any(|k| !k.candidates.is_empty()),
        "no chained view kept"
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
