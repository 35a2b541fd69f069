//! The whole front end: accuracy on the real rectified pair against ground-truth disparity,
//! GPU-vs-CPU agreement of the matches, and bad input.

use crate::common;

#[cfg(feature = "gpu")]
use std::sync::Arc;

use episervo::benchdata::motorcycle_pair;
use episervo::groundtruth::{rectified_match_quality, DisparityMap};
use episervo::vision::frontend::{Backend, Frontend, PairMatches};
use episervo::vision::FrontendConfig;
use image::GrayImage;

fn quality(result: &PairMatches) -> episervo::groundtruth::RectifiedMatchQuality {
    let disparity = DisparityMap::load_pfm(&common::data("motorcycle_disp.pfm")).unwrap();
    let pairs: Vec<_> = result
        .matches
        .iter()
        .map(|m| (m.current, m.desired))
        .collect();
    rectified_match_quality(&pairs, &disparity, 1.0, 2.0)
}

#[test]
fn motorcycle_matches_agree_with_ground_truth_disparity() {
    let (current, desired) = motorcycle_pair().unwrap();
    let mut frontend = Frontend::new(FrontendConfig::default(), Backend::Cpu).unwrap();
    let result = frontend.match_pair(&current, &desired).unwrap();
    let q = quality(&result);
    println!(
        "motorcycle: {} matches, {} with ground truth, {:.1} % correct",
        q.matches,
        q.with_ground_truth,
        100.0 * q.precision()
    );
    assert!(q.matches >= 550, "{q:?}");
    assert!(q.precision() >= 0.85, "{q:?}");
}

#[cfg(feature = "gpu")]
#[test]
fn gpu_and_cpu_backends_return_the_same_matches() {
    let Some(ctx) = common::gpu() else { return };
    let ctx = Arc::new(ctx);
    let (current, desired) = motorcycle_pair().unwrap();
    let mut cpu = Frontend::new(FrontendConfig::default(), Backend::Cpu)
        .unwrap()
        .keep_keypoints(true);
    let mut gpu = Frontend::with_context(FrontendConfig::default(), ctx)
        .unwrap()
        .keep_keypoints(true);
    let a = cpu.match_pair(&current, &desired).unwrap();
    let b = gpu.match_pair(&current, &desired).unwrap();
    assert_eq!(a.backend, "cpu");
    assert_eq!(b.backend, "gpu");
    assert!(b.adapter.is_some());
    assert_eq!(a.keypoints, b.keypoints, "keypoints differ");
    assert_eq!(a.matches, b.matches, "matches differ");
    // The second frame reuses every resource and gives the same answer.
    let c = gpu.match_pair(&current, &desired).unwrap();
    assert_eq!(b.matches, c.matches);
    // Swapping sizes (a pair of different sizes) re-allocates and still agrees.
    let small = image::imageops::resize(&desired, 500, 340, image::imageops::FilterType::Triangle);
    let a = cpu.match_pair(&current, &small).unwrap();
    let b = gpu.match_pair(&current, &small).unwrap();
    assert_eq!(a.keypoints, b.keypoints);
    assert_eq!(a.matches, b.matches);
    assert!(!a.matches.is_empty());
}

fn bad_inputs() -> Vec<(&'static str, GrayImage, GrayImage)> {
    let (current, _) = motorcycle_pair().unwrap();
    vec![
        ("empty", GrayImage::new(0, 0), GrayImage::new(0, 0)),
        ("1x1", GrayImage::new(1, 1), GrayImage::new(1, 1)),
        (
            "smaller than the patch",
            GrayImage::new(20, 30),
            current.clone(),
        ),
        (
            "uniform",
            GrayImage::from_pixel(320, 240, image::Luma([128])),
            current.clone(),
        ),
        ("one empty side", current.clone(), GrayImage::new(0, 0)),
    ]
}

#[test]
fn bad_input_gives_empty_results_not_panics() {
    let mut frontends = vec![Frontend::new(FrontendConfig::default(), Backend::Cpu).unwrap()];
    #[cfg(feature = "gpu")]
    if let Some(ctx) = common::gpu().map(Arc::new) {
        frontends.push(Frontend::with_context(FrontendConfig::default(), ctx).unwrap());
    }
    for frontend in &mut frontends {
        for (name, current, desired) in bad_inputs() {
            let result = frontend
                .match_pair(&current, &desired)
                .unwrap_or_else(|e| panic!("{name} on {}: {e}", frontend.backend_name()));
            assert!(
                result.matches.is_empty(),
                "{name}: {} matches",
                result.matches.len()
            );
            if name == "uniform" {
                assert_eq!(result.keypoints_current, 0);
            }
        }
    }
}

#[test]
fn colour_input_is_converted_and_unreadable_files_are_named() {
    let rgb = image::RgbImage::from_pixel(8, 8, image::Rgb([200, 100, 50]));
    let path = std::env::temp_dir().join("episervo-colour-test.png");
    rgb.save(&path).unwrap();
    let gray = episervo::imageio::load_gray(&path).unwrap();
    assert_eq!(gray.dimensions(), (8, 8));
    let err = episervo::imageio::load_gray(std::path::Path::new("no/such/frame.png")).unwrap_err();
    assert!(err.to_string().contains("no/such/frame.png"));
    let not_an_image = std::env::temp_dir().join("episervo-not-an-image.png");
    std::fs::write(&not_an_image, b"hello").unwrap();
    assert!(episervo::imageio::load_gray(&not_an_image).is_err());
}

#[test]
fn invalid_configuration_is_a_typed_error() {
    let mut config = FrontendConfig::default();
    config.ratio = 1.5;
    assert!(Frontend::new(config, Backend::Cpu).is_err());
    let mut config = FrontendConfig::default();
    config.scale_factor = 1.0;
    assert!(Frontend::new(config, Backend::Cpu).is_err());
}

/// `src` warped by `q = centre + scale · R(angle) · (p − centre)` (a homography), bilinear,
/// 0 outside.
fn warp_similarity(src: &GrayImage, angle_rad: f64, scale: f64) -> GrayImage {
    let (w, h) = src.dimensions();
    let (cx, cy) = ((w as f64 - 1.0) / 2.0, (h as f64 - 1.0) / 2.0);
    let (sin, cos) = angle_rad.sin_cos();
    let at = |x: u32, y: u32| src.get_pixel(x, y)[0] as f64;
    GrayImage::from_fn(w, h, |qx, qy| {
        let (dx, dy) = ((qx as f64 - cx) / scale, (qy as f64 - cy) / scale);
        let px = cx + cos * dx + sin * dy;
        let py = cy - sin * dx + cos * dy;
        if px < 0.0 || py < 0.0 || px > (w - 1) as f64 || py > (h - 1) as f64 {
            return image::Luma([0]);
        }
        let (x0, y0) = (px.floor() as u32, py.floor() as u32);
        let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
        let (fx, fy) = (px - x0 as f64, py - y0 as f64);
        let top = at(x0, y0) * (1.0 - fx) + at(x1, y0) * fx;
        let bottom = at(x0, y1) * (1.0 - fx) + at(x1, y1) * fx;
        image::Luma([(top * (1.0 - fy) + bottom * fy).round() as u8])
    })
}

#[test]
fn matches_follow_a_known_rotation_and_zoom() {
    let (current, _) = motorcycle_pair().unwrap();
    let (angle_rad, scale) = (15f64.to_radians(), 1.3);
    let desired = warp_similarity(&current, angle_rad, scale);
    let mut frontend = Frontend::new(FrontendConfig::default(), Backend::Cpu).unwrap();
    let result = frontend.match_pair(&current, &desired).unwrap();
    let (w, h) = current.dimensions();
    let (cx, cy) = ((w as f64 - 1.0) / 2.0, (h as f64 - 1.0) / 2.0);
    let (sin, cos) = angle_rad.sin_cos();
    let transfer = |[x, y]: [f64; 2]| {
        let (dx, dy) = (x - cx, y - cy);
        [
            cx + scale * (cos * dx - sin * dy),
            cy + scale * (sin * dx + cos * dy),
        ]
    };
    // Correct: the desired point within 2 px (desired-image pixels) of the transferred current one.
    let tolerance_px = 2.0;
    let correct = result
        .matches
        .iter()
        .filter(|m| {
            let q = transfer(m.current);
            (q[0] - m.desired[0]).hypot(q[1] - m.desired[1]) <= tolerance_px
        })
        .count();
    let n = result.matches.len();
    let rate = correct as f64 / n.max(1) as f64;
    println!(
        "rotation 15°, zoom ×1.3: {n} matches, {correct} within {tolerance_px} px of the \
         homography ({:.1} %)",
        100.0 * rate
    );
    assert!(n >= 200, "{n} matches");
    assert!(rate >= 0.9, "{:.3} correct", rate);
}

/// Built without the `gpu` feature, `Backend::Auto` is the CPU backend and `Backend::Gpu` a
/// typed error that names the feature.
#[cfg(not(feature = "gpu"))]
#[test]
fn without_the_gpu_feature_auto_is_cpu_and_gpu_is_refused() {
    let auto = Frontend::new(FrontendConfig::default(), Backend::Auto).unwrap();
    assert_eq!(auto.backend_name(), "cpu");
    let err = Frontend::new(FrontendConfig::default(), Backend::Gpu)
        .err()
        .expect("no GPU backend");
    assert!(matches!(err, episervo::Error::InvalidConfig(_)), "{err}");
    assert!(err.to_string().contains("`gpu` feature"), "{err}");
}
