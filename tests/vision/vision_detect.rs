//! Detection half of the front end: pyramid, FAST corners, selection. GPU and CPU must agree
//! bit for bit; the CPU reference is checked against hand-computable cases.

use crate::common;
use episervo::geometry::rng::SplitMix64;

use episervo::gpu;
use episervo::vision::corners::{
    cpu_corner_scores, parabola_offset, raw_score, CornerMaps, EDGE, RING,
};
use episervo::vision::pyramid::{cpu_pyramid, pyramid_layout, run_gpu_pyramid, MIN_LEVEL_SIDE};
use episervo::vision::pyramid::{pack_image_words, PyramidBuffers, PyramidStage};
use episervo::vision::select::{
    cpu_detect, level_budgets, run_gpu_detect, same_point_groups, DetectStage, KeypointBuffers,
};
use episervo::vision::{FrontendConfig, Keypoint, PyramidLayout};

/// Seeded draws (the library's SplitMix64), so every test image is reproducible.
struct Rng(SplitMix64);

impl Rng {
    fn below(&mut self, n: u32) -> u32 {
        (self.0.next_u64() % n as u64) as u32
    }
}

/// Random axis-aligned rectangles of random grey on a grey background: plenty of corners.
fn rectangles(width: u32, height: u32, seed: u64) -> Vec<u8> {
    let mut rng = Rng(SplitMix64::new(seed));
    let mut image = vec![rng.below(256) as u8; (width * height) as usize];
    let count = 20 + (width * height) / 400;
    for _ in 0..count {
        let (x0, y0) = (rng.below(width), rng.below(height));
        let (w, h) = (4 + rng.below(width / 4 + 4), 4 + rng.below(height / 4 + 4));
        let value = rng.below(256) as u8;
        for y in y0..(y0 + h).min(height) {
            for x in x0..(x0 + w).min(width) {
                image[(y * width + x) as usize] = value;
            }
        }
    }
    image
}

/// White noise blurred by a 5×5 box: a texture with blob-like corners at every scale.
fn blurred_noise(width: u32, height: u32, seed: u64) -> Vec<u8> {
    let mut rng = Rng(SplitMix64::new(seed));
    let noise: Vec<u32> = (0..width * height).map(|_| rng.below(256)).collect();
    let (w, h) = (width as i64, height as i64);
    let mut image = vec![0u8; (width * height) as usize];
    for y in 0..h {
        for x in 0..w {
            let mut sum = 0;
            for dy in -2..=2 {
                for dx in -2..=2 {
                    let (sx, sy) = ((x + dx).clamp(0, w - 1), (y + dy).clamp(0, h - 1));
                    sum += noise[(sy * w + sx) as usize];
                }
            }
            // Stretch the contrast the box filter took away.
            let v = (sum as i64 / 25 - 128) * 3 + 128;
            image[(y * w + x) as usize] = v.clamp(0, 255) as u8;
        }
    }
    image
}

fn motorcycle() -> (Vec<u8>, u32, u32) {
    let image = image::open(common::data("motorcycle_left.png"))
        .expect("bundled image")
        .to_luma8();
    let (w, h) = image.dimensions();
    (image.into_raw(), w, h)
}

#[test]
fn layout_follows_orb_sizes_and_drops_small_levels() {
    let config = FrontendConfig::default();
    let layout = pyramid_layout(640, 480, &config);
    let sizes: Vec<(u32, u32)> = layout.levels.iter().map(|l| (l.width, l.height)).collect();
    assert_eq!(
        sizes,
        vec![
            (640, 480),
            (533, 400),
            (444, 333),
            (370, 278),
            (309, 231),
            (257, 193),
            (214, 161),
            (179, 134)
        ]
    );
    let mut offset = 0;
    for level in &layout.levels {
        assert_eq!(level.offset, offset);
        offset += level.width * level.height;
        assert!((level.scale_x - 640.0 / level.width as f64).abs() < 1e-12);
    }
    assert_eq!(layout.total_pixels, offset);
    // 100 px high: 100/1.2^l ≥ 39 holds for l ≤ 5 only.
    assert_eq!(pyramid_layout(300, 100, &config).levels.len(), 6);
    for (w, h) in [
        (0, 0),
        (1, 1),
        (MIN_LEVEL_SIDE - 1, 500),
        (500, MIN_LEVEL_SIDE - 1),
    ] {
        let layout = pyramid_layout(w, h, &config);
        assert!(layout.levels.is_empty() && layout.total_pixels == 0);
    }
    assert_eq!(
        pyramid_layout(MIN_LEVEL_SIDE, MIN_LEVEL_SIDE, &config)
            .levels
            .len(),
        1
    );
}

#[test]
fn cpu_pyramid_is_exact_on_constant_and_ramp_images() {
    let config = FrontendConfig::default();
    let (w, h) = (97, 61);
    let layout = pyramid_layout(w, h, &config);
    let flat = vec![77u8; (w * h) as usize];
    let pyramid = cpu_pyramid(&flat, w, h, &layout).expect("sizes match");
    assert!(pyramid.raw.iter().chain(&pyramid.smooth).all(|&p| p == 77));
    // A horizontal ramp resamples to the ramp at the mapped position, within rounding.
    let ramp: Vec<u8> = (0..w * h).map(|i| (i % w * 2) as u8).collect();
    let pyramid = cpu_pyramid(&ramp, w, h, &layout).expect("sizes match");
    let level = layout.levels[1];
    for y in 0..level.height {
        for x in 1..level.width - 1 {
            let expected = 2.0 * ((x as f64 + 0.5) * level.scale_x - 0.5);
            let got = pyramid.raw[(level.offset + y * level.width + x) as usize] as f64;
            assert!(
                (got - expected).abs() <= 1.0,
                "({x},{y}): {got} vs {expected}"
            );
        }
    }
    assert!(cpu_pyramid(&flat[1..], w, h, &layout).is_err());
}

#[test]
fn smoothing_spreads_an_impulse_by_the_binomial_weights() {
    let mut config = FrontendConfig::default();
    config.levels = 1;
    let (w, h) = (41u32, 41u32);
    let mut image = vec![0u8; (w * h) as usize];
    image[(20 * w + 20) as usize] = 255;
    let layout = pyramid_layout(w, h, &config);
    let pyramid = cpu_pyramid(&image, w, h, &layout).expect("sizes match");
    let taps = [1u32, 6, 15, 20, 15, 6, 1];
    for y in 0..h {
        for x in 0..w {
            let (dx, dy) = (x as i32 - 20, y as i32 - 20);
            let weight = if dx.abs() <= 3 && dy.abs() <= 3 {
                taps[(dx + 3) as usize] * taps[(dy + 3) as usize]
            } else {
                0
            };
            let expected = ((255 * weight + 2048) >> 12) as u8;
            assert_eq!(pyramid.smooth[(y * w + x) as usize], expected, "({x},{y})");
        }
    }
    assert_eq!(pyramid.smooth[(20 * w + 20) as usize], 25);
}

fn assert_gpu_pyramid_matches(image: &[u8], w: u32, h: u32, config: &FrontendConfig) {
    let Some(ctx) = common::gpu() else { return };
    let layout = pyramid_layout(w, h, config);
    let cpu = cpu_pyramid(image, w, h, &layout).expect("sizes match");
    let (gpu_layout, gpu) = run_gpu_pyramid(&ctx, image, w, h, config).expect("gpu pyramid");
    assert_eq!(gpu_layout, layout);
    assert_eq!(gpu.raw.len(), layout.total_pixels as usize);
    for level in &layout.levels {
        let r = level.offset as usize..(level.offset + level.width * level.height) as usize;
        assert!(
            gpu.raw[r.clone()] == cpu.raw[r.clone()],
            "raw level {level:?} of {w}×{h}"
        );
        assert!(
            gpu.smooth[r.clone()] == cpu.smooth[r],
            "smooth level {level:?} of {w}×{h}"
        );
    }
}

#[test]
fn gpu_pyramid_is_bit_exact() {
    let config = FrontendConfig::default();
    let (image, w, h) = motorcycle();
    assert_gpu_pyramid_matches(&image, w, h, &config);
    for (i, (w, h)) in [(97, 61), (641, 479), (40, 40)].into_iter().enumerate() {
        assert_gpu_pyramid_matches(&blurred_noise(w, h, i as u64), w, h, &config);
    }
    let mut config = FrontendConfig::default();
    config.levels = 4;
    config.scale_factor = 1.5;
    assert_gpu_pyramid_matches(&rectangles(203, 150, 9), 203, 150, &config);
}

/// CPU detection from an image: layout, pyramid, keypoints.
fn detect_cpu(
    image: &[u8],
    w: u32,
    h: u32,
    config: &FrontendConfig,
) -> (PyramidLayout, Vec<Keypoint>) {
    let layout = pyramid_layout(w, h, config);
    let pyramid = cpu_pyramid(image, w, h, &layout).expect("sizes match");
    let keypoints = cpu_detect(&pyramid, &layout, config);
    (layout, keypoints)
}

#[test]
fn fast_score_counts_the_weakest_step_of_the_best_arc() {
    // 7×7 patch, centre 100, ring pixels 2..=10 (nine contiguous) at 100 + 40 + i.
    let w = 7;
    let mut patch = vec![100u8; 49];
    for (i, &(dx, dy)) in RING.iter().enumerate() {
        let v = if (2..=10).contains(&i) {
            140 + i as u8
        } else {
            100
        };
        patch[((3 + dy) * 7 + 3 + dx) as usize] = v;
    }
    assert_eq!(raw_score(&patch, w, 3, 3), 42);
    // Break the arc in its middle: no nine contiguous brighter pixels remain.
    let (dx, dy) = RING[6];
    patch[((3 + dy) * 7 + 3 + dx) as usize] = 100;
    assert_eq!(raw_score(&patch, w, 3, 3), 0);
    // The dark side counts the same way.
    let mut dark = vec![200u8; 49];
    for &(dx, dy) in RING.iter().take(12) {
        dark[((3 + dy) * 7 + 3 + dx) as usize] = 170;
    }
    assert_eq!(raw_score(&dark, w, 3, 3), 30);
    // Parabola vertex: symmetric → 0; (0, 2, 1) → 128·1/3 rounds to 43; flat → 0; clamped.
    assert_eq!(parabola_offset(5, 9, 5), 0);
    assert_eq!(parabola_offset(0, 2, 1), 43);
    assert_eq!(parabola_offset(1, 2, 0), -43);
    assert_eq!(parabola_offset(3, 3, 3), 0);
}

/// Suppression keeps exactly the local maxima under the documented tie rule, with their scores.
fn check_suppression(maps: &CornerMaps, layout: &PyramidLayout) {
    for level in &layout.levels {
        let (w, h) = (level.width as usize, level.height as usize);
        let score = &maps.score[level.offset as usize..][..w * h];
        let kept = &maps.suppressed[level.offset as usize..][..w * h];
        for y in 0..h {
            for x in 0..w {
                let i = y * w + x;
                if score[i] == 0 {
                    assert_eq!(kept[i], 0);
                    continue;
                }
                let e = EDGE as usize;
                assert!(x >= e && y >= e && x + e < w && y + e < h);
                let earlier = [i - w - 1, i - w, i - w + 1, i - 1];
                let later = [i + 1, i + w - 1, i + w, i + w + 1];
                let is_max = earlier.iter().all(|&j| score[j] < score[i])
                    && later.iter().all(|&j| score[j] <= score[i]);
                assert_eq!(kept[i] != 0, is_max, "suppression at ({x},{y}) of {w}×{h}");
                if is_max {
                    assert_eq!(kept[i], score[i], "survivor score at ({x},{y})");
                }
            }
        }
    }
}

/// The documented sub-pixel offset of a corner at `(x, y)`: parabola vertices recomputed in
/// f64 from the slow score.
fn naive_subpixel(pixels: &[u8], w: usize, x: u32, y: u32) -> (i32, i32) {
    let r = |dx: i32, dy: i32| {
        naive_score(
            pixels,
            w,
            (x as i32 + dx) as usize,
            (y as i32 + dy) as usize,
        ) as f64
    };
    let vertex = |a: f64, c: f64, b: f64| {
        let den = 2.0 * c - a - b;
        if den <= 0.0 {
            0
        } else {
            (128.0 * (b - a) / den).round().clamp(-128.0, 128.0) as i32
        }
    };
    let col = |dx| r(dx, -1) + 2.0 * r(dx, 0) + r(dx, 1);
    let row = |dy| r(-1, dy) + 2.0 * r(0, dy) + r(1, dy);
    (
        vertex(col(-1), col(0), col(1)),
        vertex(row(-1), row(0), row(1)),
    )
}

/// Every keypoint carries the documented sub-pixel offset.
fn check_subpixel(keypoints: &[Keypoint], layout: &PyramidLayout, raw: &[u8]) {
    for k in keypoints {
        let level = &layout.levels[k.level as usize];
        let pixels = &raw[level.offset as usize..][..(level.width * level.height) as usize];
        let expected = naive_subpixel(pixels, level.width as usize, k.x, k.y);
        assert_eq!((k.sub_x, k.sub_y), expected, "sub-pixel offset of {k:?}");
    }
}

/// Selection invariants: count, order, per-cell and per-level limits.
fn check_selection(keypoints: &[Keypoint], layout: &PyramidLayout, config: &FrontendConfig) {
    assert!(keypoints.len() <= config.max_features as usize);
    for pair in keypoints.windows(2) {
        let key = |k: &Keypoint| (k.level, std::cmp::Reverse(k.score), k.y, k.x);
        assert!(key(&pair[0]) < key(&pair[1]), "order: {pair:?}");
    }
    let mut per_cell = std::collections::HashMap::new();
    for k in keypoints {
        assert!(k.score > config.fast_threshold);
        let level = layout.levels[k.level as usize];
        assert!(k.x >= EDGE && k.x + EDGE < level.width);
        let cell = (k.level, k.x / config.cell_size, k.y / config.cell_size);
        *per_cell.entry(cell).or_insert(0u32) += 1;
    }
    assert!(per_cell.values().all(|&n| n <= config.per_cell));
}

/// Same-point labels by brute force over all pairs, as documented: the lowest index on the next
/// finer level within `radius2 / 2` own-level pixels per axis (integer test), else itself. Also
/// checks each shared label against level-0 geometry. Returns how many keypoints share a label.
fn check_groups(
    keypoints: &[Keypoint],
    layout: &PyramidLayout,
    radius2: u32,
    groups: &[u32],
) -> usize {
    assert_eq!(groups.len(), keypoints.len());
    let near = |p: u32, q: u32, n: u32, n_f: u32| {
        ((2 * p + 1) as i64 * n_f as i64 - (2 * q + 1) as i64 * n as i64).abs()
            <= radius2 as i64 * n_f as i64
    };
    let mut shared = 0;
    for (j, kp) in keypoints.iter().enumerate() {
        let expected = (0..j)
            .find(|&i| {
                let q = &keypoints[i];
                let (own, fine) = (
                    &layout.levels[kp.level as usize],
                    &layout.levels[q.level as usize],
                );
                radius2 > 0
                    && q.level + 1 == kp.level
                    && near(kp.x, q.x, own.width, fine.width)
                    && near(kp.y, q.y, own.height, fine.height)
            })
            .unwrap_or(j);
        assert_eq!(groups[j] as usize, expected, "label of keypoint {j}");
        if expected != j {
            shared += 1;
            let q = &keypoints[expected];
            let at = |k: &Keypoint| {
                let l = &layout.levels[k.level as usize];
                [
                    (k.x as f64 + 0.5) * l.scale_x,
                    (k.y as f64 + 0.5) * l.scale_y,
                ]
            };
            let (a, b) = (at(kp), at(q));
            let own = &layout.levels[kp.level as usize];
            let reach = radius2 as f64 / 2.0 * own.scale_x.max(own.scale_y) + 1e-9;
            assert!((a[0] - b[0]).abs() <= reach && (a[1] - b[1]).abs() <= reach);
        }
    }
    shared
}

fn assert_gpu_detect_matches(image: &[u8], w: u32, h: u32, config: &FrontendConfig) -> usize {
    let layout = pyramid_layout(w, h, config);
    let pyramid = cpu_pyramid(image, w, h, &layout).expect("sizes match");
    let maps = cpu_corner_scores(&pyramid, &layout, config);
    let keypoints = cpu_detect(&pyramid, &layout, config);
    check_suppression(&maps, &layout);
    check_subpixel(&keypoints, &layout, &pyramid.raw);
    check_selection(&keypoints, &layout, config);
    let groups = same_point_groups(&keypoints, &layout, config.duplicate_radius2);
    let shared = check_groups(&keypoints, &layout, config.duplicate_radius2, &groups);
    eprintln!(
        "{w}×{h}: {shared} of {} keypoints share a same-point label",
        keypoints.len()
    );
    if let Some(ctx) = common::gpu() {
        let gpu = run_gpu_detect(&ctx, image, w, h, config).expect("gpu detect");
        assert!(gpu.pyramid == pyramid, "pyramid of {w}×{h}");
        assert!(gpu.maps.score == maps.score, "score map of {w}×{h}");
        assert!(
            gpu.maps.suppressed == maps.suppressed,
            "suppressed map of {w}×{h}"
        );
        assert_eq!(gpu.keypoints.len(), keypoints.len(), "count of {w}×{h}");
        for (i, (g, c)) in gpu.keypoints.iter().zip(&keypoints).enumerate() {
            assert_eq!(g, c, "keypoint {i} of {w}×{h}");
        }
        assert_eq!(gpu.groups, groups, "same-point labels of {w}×{h}");
    }
    keypoints.len()
}

#[test]
fn gpu_detection_matches_cpu_on_the_real_image() {
    let (image, w, h) = motorcycle();
    let config = FrontendConfig::default();
    let n = assert_gpu_detect_matches(&image, w, h, &config);
    eprintln!("motorcycle_left {w}×{h}: {n} keypoints");
    assert_eq!(
        n, config.max_features as usize,
        "a textured image fills the budget"
    );
}

#[test]
fn gpu_detection_matches_cpu_on_random_images() {
    let config = FrontendConfig::default();
    for (i, (w, h)) in [(97, 61), (641, 479), (40, 40)].into_iter().enumerate() {
        let n = assert_gpu_detect_matches(&rectangles(w, h, 100 + i as u64), w, h, &config);
        if w > 40 {
            assert!(n > 0, "rectangles {w}×{h} give corners");
        }
        let n = assert_gpu_detect_matches(&blurred_noise(w, h, 200 + i as u64), w, h, &config);
        assert!(n > 0, "noise {w}×{h} gives corners");
    }
    // Small cells, few per cell, a tight budget: the fill from other levels matters.
    let mut config = FrontendConfig::default();
    config.cell_size = 16;
    config.per_cell = 1;
    config.max_features = 300;
    config.fast_threshold = 10;
    let n = assert_gpu_detect_matches(&blurred_noise(320, 240, 7), 320, 240, &config);
    assert_eq!(n, 300);
}

#[test]
fn gpu_cell_selection_matches_cpu_beyond_four_per_invocation() {
    // The GPU keeps each invocation's best four of a cell and rescans when a cell takes more
    // from one invocation: 64 px cells (64 pixels per invocation) and up to 24 per cell.
    let mut config = FrontendConfig::default();
    config.cell_size = 64;
    config.fast_threshold = 8;
    for per_cell in [5, 24] {
        config.per_cell = per_cell;
        config.max_features = 4000;
        let n = assert_gpu_detect_matches(&blurred_noise(320, 240, 11), 320, 240, &config);
        assert!(n > 0);
    }
}

#[test]
fn budgets_follow_level_areas() {
    let layout = pyramid_layout(640, 480, &FrontendConfig::default());
    let budgets = level_budgets(&layout, 2000);
    assert_eq!(budgets.iter().sum::<u32>(), 2000);
    for (b, level) in budgets.iter().zip(&layout.levels) {
        let share = 2000.0 * (level.width * level.height) as f64 / layout.total_pixels as f64;
        assert!((*b as f64 - share).abs() < 1.0, "{b} vs {share}");
    }
}

#[test]
fn bad_input_gives_no_keypoints() {
    let config = FrontendConfig::default();
    let ctx = common::gpu();
    for (w, h) in [(0, 0), (1, 1), (30, 30), (38, 200)] {
        let image = vec![128u8; (w * h) as usize];
        let (layout, keypoints) = detect_cpu(&image, w, h, &config);
        assert!(layout.levels.is_empty() && keypoints.is_empty());
        if let Some(ctx) = &ctx {
            let gpu = run_gpu_detect(ctx, &image, w, h, &config).expect("empty is no error");
            assert!(gpu.keypoints.is_empty() && gpu.maps.score.is_empty());
            assert!(run_gpu_pyramid(ctx, &image, w, h, &config).is_ok());
        }
    }
    let uniform = vec![90u8; 200 * 150];
    assert_eq!(assert_gpu_detect_matches(&uniform, 200, 150, &config), 0);
    if let Some(ctx) = &ctx {
        assert!(run_gpu_detect(ctx, &uniform[1..], 200, 150, &config).is_err());
        let mut none = config.clone();
        none.max_features = 0;
        let gpu = run_gpu_detect(ctx, &blurred_noise(100, 80, 3), 100, 80, &none).expect("ok");
        assert!(gpu.keypoints.is_empty());
    }
}

#[test]
fn gpu_detection_is_deterministic() {
    let Some(ctx) = common::gpu() else { return };
    let config = FrontendConfig::default();
    let image = rectangles(320, 200, 11);
    let first = run_gpu_detect(&ctx, &image, 320, 200, &config).expect("gpu detect");
    let second = run_gpu_detect(&ctx, &image, 320, 200, &config).expect("gpu detect");
    assert!(!first.keypoints.is_empty());
    assert!(first == second);
}

/// `src` warped by `q = centre + scale · R(angle) · (p − centre)`, bilinear, 0 outside.
fn warp_similarity(src: &[u8], w: u32, h: u32, angle_rad: f64, scale: f64) -> Vec<u8> {
    let (cx, cy) = ((w as f64 - 1.0) / 2.0, (h as f64 - 1.0) / 2.0);
    let (sin, cos) = angle_rad.sin_cos();
    let at = |x: i64, y: i64| src[(y * w as i64 + x) as usize] as f64;
    let mut out = vec![0u8; (w * h) as usize];
    for qy in 0..h {
        for qx in 0..w {
            let (dx, dy) = ((qx as f64 - cx) / scale, (qy as f64 - cy) / scale);
            let px = cx + cos * dx + sin * dy;
            let py = cy - sin * dx + cos * dy;
            if px < 0.0 || py < 0.0 || px > (w - 1) as f64 || py > (h - 1) as f64 {
                continue;
            }
            let (x0, y0) = (px.floor() as i64, py.floor() as i64);
            let (x1, y1) = ((x0 + 1).min(w as i64 - 1), (y0 + 1).min(h as i64 - 1));
            let (fx, fy) = (px - x0 as f64, py - y0 as f64);
            let top = at(x0, y0) * (1.0 - fx) + at(x1, y0) * fx;
            let bottom = at(x0, y1) * (1.0 - fx) + at(x1, y1) * fx;
            out[(qy * w + qx) as usize] = (top * (1.0 - fy) + bottom * fy).round() as u8;
        }
    }
    out
}

#[test]
fn corners_are_repeatable_under_rotation_and_zoom() {
    let (image, w, h) = motorcycle();
    let config = FrontendConfig::default();
    let (angle_rad, scale) = (15f64.to_radians(), 1.3);
    let warped = warp_similarity(&image, w, h, angle_rad, scale);
    let (layout, original) = detect_cpu(&image, w, h, &config);
    let (warped_layout, moved) = detect_cpu(&warped, w, h, &config);
    let (cx, cy) = ((w as f64 - 1.0) / 2.0, (h as f64 - 1.0) / 2.0);
    let (sin, cos) = angle_rad.sin_cos();
    let forward = |[x, y]: [f64; 2]| {
        let (dx, dy) = (x - cx, y - cy);
        [
            cx + scale * (cos * dx - sin * dy),
            cy + scale * (sin * dx + cos * dy),
        ]
    };
    let found: Vec<[f64; 2]> = moved
        .iter()
        .map(|k| k.position_level0(&warped_layout))
        .collect();
    // Overlap: the mapped corner lies 20 px inside the warped image (its source is valid).
    let margin = 20.0;
    let (mut in_overlap, mut within_warped, mut within_original) = (0, 0, 0);
    for k in &original {
        let q = forward(k.position_level0(&layout));
        if q[0] < margin || q[1] < margin || q[0] > w as f64 - margin || q[1] > h as f64 - margin {
            continue;
        }
        in_overlap += 1;
        let nearest = found
            .iter()
            .map(|f| ((f[0] - q[0]).powi(2) + (f[1] - q[1]).powi(2)).sqrt())
            .fold(f64::INFINITY, f64::min);
        if nearest <= 1.5 {
            within_warped += 1;
        }
        if nearest <= 1.5 * scale {
            within_original += 1;
        }
    }
    let rate = within_warped as f64 / in_overlap as f64;
    let rate_original = within_original as f64 / in_overlap as f64;
    eprintln!(
        "repeatability (15°, ×1.3): {in_overlap} corners in the overlap, {:.1} % within 1.5 px \
         of the warped image, {:.1} % within 1.5 px of the original",
        100.0 * rate,
        100.0 * rate_original
    );
    assert!(in_overlap > 300);
    assert!(rate >= 0.6, "repeatability {rate}");
    // Sub-pixel offsets must bring re-detections closer than integer positions do.
    let mean_error = |use_sub: bool| {
        let at = |k: &Keypoint, layout: &PyramidLayout| {
            let mut k = *k;
            if !use_sub {
                (k.sub_x, k.sub_y) = (0, 0);
            }
            k.position_level0(layout)
        };
        let found: Vec<[f64; 2]> = moved.iter().map(|k| at(k, &warped_layout)).collect();
        let errors: Vec<f64> = original
            .iter()
            .map(|k| forward(at(k, &layout)))
            .filter(|q| q[0] >= margin && q[1] >= margin)
            .filter(|q| q[0] <= w as f64 - margin && q[1] <= h as f64 - margin)
            .map(|q| {
                found
                    .iter()
                    .map(|f| ((f[0] - q[0]).powi(2) + (f[1] - q[1]).powi(2)).sqrt())
                    .fold(f64::INFINITY, f64::min)
            })
            .filter(|&e| e <= 3.0)
            .collect();
        errors.iter().sum::<f64>() / errors.len() as f64
    };
    let (with_sub, without_sub) = (mean_error(true), mean_error(false));
    eprintln!(
        "mean re-detection error (≤ 3 px): {with_sub:.3} px sub-pixel, {without_sub:.3} px integer"
    );
    assert!(with_sub < without_sub);
}

#[test]
fn stages_and_buffers_are_reused_across_frames_and_image_sizes() {
    let Some(ctx) = common::gpu() else { return };
    let config = FrontendConfig::default();
    let pyramid_stage = PyramidStage::new(&ctx).expect("pyramid kernels");
    let detect_stage = DetectStage::new(&ctx).expect("detect kernels");
    // A pair of differently sized images, two frames each, on one set of buffers per image.
    let sizes = [(160u32, 120u32), (203u32, 97u32)];
    let buffers: Vec<_> = sizes
        .iter()
        .map(|&(w, h)| {
            let layout = pyramid_layout(w, h, &config);
            let input = gpu::storage_buffer(&ctx, "input", (w * h).div_ceil(4) as u64 * 4);
            let pyramid = PyramidBuffers::new(&ctx, &layout).expect("pyramid buffers");
            let out = KeypointBuffers::new(&ctx, &layout, &config).expect("keypoint buffers");
            (input, pyramid, out)
        })
        .collect();
    for frame in 0..2u64 {
        let images: Vec<Vec<u8>> = sizes
            .iter()
            .enumerate()
            .map(|(i, &(w, h))| match frame {
                0 => blurred_noise(w, h, 50 + i as u64),
                _ => rectangles(w, h, 60 + i as u64),
            })
            .collect();
        let mut encoder = ctx.device.create_command_encoder(&Default::default());
        for (image, (input, pyramid, out)) in images.iter().zip(&buffers) {
            gpu::write_padded(
                &ctx,
                input,
                0,
                bytemuck::cast_slice(&pack_image_words(image)),
            );
            pyramid_stage.encode(&ctx, &mut encoder, input, pyramid);
            detect_stage.encode(&ctx, &mut encoder, pyramid, out);
        }
        ctx.queue.submit(Some(encoder.finish()));
        for ((image, &(w, h)), (_, pyramid, out)) in images.iter().zip(&sizes).zip(&buffers) {
            let (_, expected) = detect_cpu(image, w, h, &config);
            let count = gpu::read_buffer::<u32>(&ctx, &out.count, 1).expect("count")[0];
            let got = gpu::read_buffer::<Keypoint>(&ctx, &out.keypoints, count as usize)
                .expect("keypoints");
            assert!(!expected.is_empty());
            assert_eq!(got, expected, "frame {frame}, {w}×{h}");
            assert_eq!(pyramid.layout, pyramid_layout(w, h, &config));
        }
    }
    let mut huge = config.clone();
    huge.max_features = u32::MAX;
    let layout = pyramid_layout(160, 120, &huge);
    assert!(KeypointBuffers::new(&ctx, &layout, &huge).is_err());
}

/// The documented score, written the slow and obvious way.
fn naive_score(level: &[u8], w: usize, x: usize, y: usize) -> u32 {
    let p = level[y * w + x] as i32;
    let d = RING
        .map(|(dx, dy)| level[(y as i32 + dy) as usize * w + (x as i32 + dx) as usize] as i32 - p);
    let mut best = 0;
    for start in 0..16 {
        let arc = (0..9).map(|j| d[(start + j) % 16]);
        let brighter = arc.clone().min().unwrap_or(0);
        let darker = -arc.max().unwrap_or(0);
        best = best.max(brighter).max(darker);
    }
    best as u32
}

/// Selection as documented, by sorting: cells, level budgets, fill, output order. Also returns
/// how many corners the fill from other levels contributed.
fn naive_select(
    maps: &CornerMaps,
    raw: &[u8],
    layout: &PyramidLayout,
    config: &FrontendConfig,
) -> (Vec<Keypoint>, usize) {
    let cs = config.cell_size;
    let budgets = level_budgets(layout, config.max_features);
    let mut ranked = Vec::new();
    for (l, level) in layout.levels.iter().enumerate() {
        let mut cells: std::collections::BTreeMap<(u32, u32), Vec<Keypoint>> = Default::default();
        for y in 0..level.height {
            for x in 0..level.width {
                let score = maps.suppressed[(level.offset + y * level.width + x) as usize];
                if score == 0 {
                    continue;
                }
                let pixels = &raw[level.offset as usize..];
                let (sub_x, sub_y) = naive_subpixel(pixels, level.width as usize, x, y);
                let k = Keypoint {
                    x,
                    y,
                    level: l as u32,
                    score,
                    sub_x,
                    sub_y,
                    ..Default::default()
                };
                cells.entry((x / cs, y / cs)).or_default().push(k);
            }
        }
        let key = |k: &Keypoint| (std::cmp::Reverse(k.score), k.y, k.x);
        let mut kept: Vec<Keypoint> = cells
            .into_values()
            .flat_map(|mut c| {
                c.sort_by_key(key);
                c.into_iter().take(config.per_cell as usize)
            })
            .collect();
        kept.sort_by_key(key);
        ranked.push(kept);
    }
    let mut chosen: Vec<Keypoint> = Vec::new();
    let mut leftovers = Vec::new();
    for (l, kept) in ranked.iter().enumerate() {
        let n = (budgets[l] as usize).min(kept.len());
        chosen.extend_from_slice(&kept[..n]);
        leftovers.extend_from_slice(&kept[n..]);
    }
    leftovers.sort_by_key(|k| (std::cmp::Reverse(k.score), k.level, k.y, k.x));
    let spare = config.max_features as usize - chosen.len();
    let filled = spare.min(leftovers.len());
    chosen.extend(leftovers.into_iter().take(spare));
    chosen.sort_by_key(|k| (k.level, std::cmp::Reverse(k.score), k.y, k.x));
    (chosen, filled)
}

#[test]
fn cpu_corners_and_selection_match_the_documented_definitions() {
    let mut tight = FrontendConfig::default();
    tight.cell_size = 16;
    tight.per_cell = 2;
    tight.max_features = 150;
    let cases = [
        (blurred_noise(97, 61, 1), 97, 61, FrontendConfig::default()),
        (rectangles(150, 110, 2), 150, 110, FrontendConfig::default()),
        (blurred_noise(150, 110, 3), 150, 110, tight),
    ];
    let mut filled_total = 0;
    for (image, w, h, config) in cases {
        let layout = pyramid_layout(w, h, &config);
        let pyramid = cpu_pyramid(&image, w, h, &layout).expect("sizes match");
        let maps = cpu_corner_scores(&pyramid, &layout, &config);
        for level in &layout.levels {
            let (lw, lh) = (level.width as usize, level.height as usize);
            let pixels = &pyramid.raw[level.offset as usize..][..lw * lh];
            let e = EDGE as usize;
            for y in 0..lh {
                for x in 0..lw {
                    let inside = x >= e && y >= e && x + e < lw && y + e < lh;
                    let raw = if inside {
                        naive_score(pixels, lw, x, y)
                    } else {
                        0
                    };
                    let expected = if raw > config.fast_threshold { raw } else { 0 };
                    let got = maps.score[level.offset as usize + y * lw + x];
                    assert_eq!(got, expected, "score at ({x},{y}) of {lw}×{lh}");
                }
            }
        }
        let keypoints = cpu_detect(&pyramid, &layout, &config);
        assert!(!keypoints.is_empty());
        let (expected, filled) = naive_select(&maps, &pyramid.raw, &layout, &config);
        assert_eq!(keypoints, expected, "{w}×{h}");
        filled_total += filled;
    }
    assert!(
        filled_total > 0,
        "some case exercises the fill from other levels"
    );
}
