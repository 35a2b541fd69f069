//! Orientation, descriptor and matching stages: GPU against CPU bit for bit, and the CPU
//! reference against ground truth (rotation invariance, the rectified motorcycle pair).

use crate::common;

use episervo::vision::descriptor::{
    cpu_descriptors, cpu_descriptors_with, run_gpu_descriptors, DescriptorStage, RotatedPattern,
};
use episervo::vision::matching::{
    cpu_match, cpu_match_grouped, cpu_match_single_thread, run_gpu_match, run_gpu_match_grouped,
    MatchStage,
};
use episervo::vision::orientation::{cpu_orientation, run_gpu_orientation, OrientationStage};
use episervo::vision::pattern::{
    LearningConfig, SamplingPattern, SplitMix64, TrainingImage, ANGLE_BINS,
};
use episervo::vision::{Descriptor, Keypoint, LevelInfo, MatchIndex, PyramidLayout};

/// A grey image, row-major.
#[derive(Clone)]
struct Gray {
    width: u32,
    height: u32,
    pixels: Vec<u8>,
}

impl Gray {
    fn load(name: &str) -> Self {
        let img = image::open(common::data(name))
            .expect("bundled image")
            .to_luma8();
        Self {
            width: img.width(),
            height: img.height(),
            pixels: img.into_raw(),
        }
    }

    fn at(&self, x: i64, y: i64) -> u8 {
        let x = x.clamp(0, self.width as i64 - 1) as usize;
        let y = y.clamp(0, self.height as i64 - 1) as usize;
        self.pixels[y * self.width as usize + x]
    }

    /// Integer (2r+1)² box mean, rounded, borders clamped: the stand-in for the detector's smoothing.
    fn box_blur(&self, r: i64) -> Self {
        let n = ((2 * r + 1) * (2 * r + 1)) as u32;
        let mut pixels = Vec::with_capacity(self.pixels.len());
        for y in 0..self.height as i64 {
            for x in 0..self.width as i64 {
                let mut s = 0u32;
                for dy in -r..=r {
                    for dx in -r..=r {
                        s += self.at(x + dx, y + dy) as u32;
                    }
                }
                pixels.push(((s + n / 2) / n) as u8);
            }
        }
        Self { pixels, ..*self }
    }

    /// 2×2 mean, rounded.
    fn half(&self) -> Self {
        let (w, h) = (self.width / 2, self.height / 2);
        let mut pixels = Vec::with_capacity((w * h) as usize);
        for y in 0..h as i64 {
            for x in 0..w as i64 {
                let s: u32 = [(0, 0), (1, 0), (0, 1), (1, 1)]
                    .iter()
                    .map(|&(dx, dy)| self.at(2 * x + dx, 2 * y + dy) as u32)
                    .sum();
                pixels.push(((s + 2) / 4) as u8);
            }
        }
        Self {
            width: w,
            height: h,
            pixels,
        }
    }

    fn random(width: u32, height: u32, seed: u64) -> Self {
        let mut rng = SplitMix64::new(seed);
        let pixels = (0..width * height).map(|_| rng.next_u64() as u8).collect();
        Self {
            width,
            height,
            pixels,
        }
        .box_blur(1)
    }
}

/// Packed raw and smooth pyramids with their layout.
struct Pyramid {
    raw: Vec<u8>,
    smooth: Vec<u8>,
    layout: PyramidLayout,
    levels: Vec<Gray>,
}

impl Pyramid {
    fn new(image: &Gray, n_levels: usize) -> Self {
        let mut levels = vec![image.clone()];
        while levels.len() < n_levels {
            let next = levels[levels.len() - 1].half();
            levels.push(next);
        }
        let (mut raw, mut smooth, mut infos) = (Vec::new(), Vec::new(), Vec::new());
        for (i, level) in levels.iter().enumerate() {
            infos.push(LevelInfo {
                width: level.width,
                height: level.height,
                offset: raw.len() as u32,
                scale_x: (1u32 << i) as f64,
                scale_y: (1u32 << i) as f64,
            });
            raw.extend_from_slice(&level.pixels);
            smooth.extend_from_slice(&level.box_blur(2).pixels);
        }
        let layout = PyramidLayout {
            total_pixels: raw.len() as u32,
            levels: infos,
        };
        Self {
            raw,
            smooth,
            layout,
            levels,
        }
    }

    /// Harris corners of every level, `per_level` strongest each, ≥ 19 px from the border.
    fn corners(&self, per_level: usize) -> Vec<Keypoint> {
        let mut out = Vec::new();
        for (i, level) in self.levels.iter().enumerate() {
            for (x, y, score) in harris(level, per_level) {
                out.push(Keypoint {
                    x,
                    y,
                    level: i as u32,
                    score,
                    ..Keypoint::default()
                });
            }
        }
        out
    }
}

/// Local maxima (7×7) of the Harris response, strongest first.
fn harris(img: &Gray, n: usize) -> Vec<(u32, u32, u32)> {
    let (w, h) = (img.width as i64, img.height as i64);
    let mut response = vec![0f64; (w * h) as usize];
    let border = 19;
    for y in border - 4..h - border + 4 {
        for x in border - 4..w - border + 4 {
            let (mut sxx, mut syy, mut sxy) = (0f64, 0f64, 0f64);
            for dy in -2..=2 {
                for dx in -2..=2 {
                    let gx = img.at(x + dx + 1, y + dy) as f64 - img.at(x + dx - 1, y + dy) as f64;
                    let gy = img.at(x + dx, y + dy + 1) as f64 - img.at(x + dx, y + dy - 1) as f64;
                    sxx += gx * gx;
                    syy += gy * gy;
                    sxy += gx * gy;
                }
            }
            response[(y * w + x) as usize] = sxx * syy - sxy * sxy - 0.04 * (sxx + syy).powi(2);
        }
    }
    let mut found = Vec::new();
    for y in border..h - border {
        for x in border..w - border {
            let r = response[(y * w + x) as usize];
            if r <= 1e6 {
                continue;
            }
            let is_max = (-3..=3).all(|dy: i64| {
                (-3..=3).all(|dx: i64| {
                    let q = response[((y + dy) * w + x + dx) as usize];
                    (dx, dy) == (0, 0) || q < r || (q == r && (dy, dx) > (0, 0))
                })
            });
            if is_max {
                found.push((x as u32, y as u32, (r / 1e6) as u32, r));
            }
        }
    }
    found.sort_by(|a, b| b.3.total_cmp(&a.3));
    found.truncate(n);
    found.into_iter().map(|(x, y, s, _)| (x, y, s)).collect()
}

/// Seeded keypoints anywhere (bad ones included: off the level, a missing level, a bad bin).
fn random_keypoints(pyramid: &Pyramid, n: usize, seed: u64) -> Vec<Keypoint> {
    let mut rng = SplitMix64::new(seed);
    let n_levels = pyramid.layout.levels.len() as u64;
    (0..n)
        .map(|i| {
            let level = (rng.next_u64() % (n_levels + 1)) as u32;
            let info = &pyramid.layout.levels[(level as usize).min(n_levels as usize - 1)];
            let bad = i % 7 == 0;
            let span = |size: u32| {
                if bad {
                    size as u64 + 40
                } else {
                    size as u64 - 38
                }
            };
            let x = (rng.next_u64() % span(info.width)) as u32 + if bad { 0 } else { 19 };
            let y = (rng.next_u64() % span(info.height)) as u32 + if bad { 0 } else { 19 };
            Keypoint {
                x: if i == 3 { u32::MAX } else { x },
                y,
                level: if bad {
                    level
                } else {
                    level.min(n_levels as u32 - 1)
                },
                score: i as u32,
                sub_x: (rng.next_u64() % 256) as i32 - 128,
                sub_y: 5,
                angle_bin: (rng.next_u64() % (ANGLE_BINS as u64 + 8)) as u32,
                _pad: 0,
            }
        })
        .collect()
}

fn oriented(pyramid: &Pyramid, mut keypoints: Vec<Keypoint>) -> Vec<Keypoint> {
    cpu_orientation(&pyramid.raw, &pyramid.layout, &mut keypoints).expect("valid layout");
    keypoints
}

fn hamming(a: &Descriptor, b: &Descriptor) -> u32 {
    a.iter().zip(b).map(|(x, y)| (x ^ y).count_ones()).sum()
}

fn motorcycle() -> (Pyramid, Pyramid) {
    (
        Pyramid::new(&Gray::load("motorcycle_left.png"), 2),
        Pyramid::new(&Gray::load("motorcycle_right.png"), 2),
    )
}

#[test]
fn orientation_and_descriptors_gpu_equal_cpu() {
    let Some(ctx) = common::gpu() else { return };
    let orientation = OrientationStage::new(&ctx).expect("orientation kernel");
    let descriptors = DescriptorStage::new(&ctx).expect("descriptor kernel");
    let (left, _) = motorcycle();
    let random = Pyramid::new(&Gray::random(203, 117, 7), 2);
    let cases = [
        ("motorcycle corners", &left, left.corners(600)),
        (
            "random keypoints",
            &random,
            random_keypoints(&random, 777, 11),
        ),
    ];
    for (name, pyramid, keypoints) in cases {
        let cpu = oriented(pyramid, keypoints.clone());
        let gpu = run_gpu_orientation(
            &ctx,
            &orientation,
            &pyramid.raw,
            &pyramid.layout,
            &keypoints,
        )
        .expect("gpu orientation");
        let same = cpu.iter().zip(&gpu).filter(|(a, b)| a == b).count();
        println!("{name}: angle bins GPU = CPU for {same}/{}", cpu.len());
        assert_eq!(gpu, cpu, "{name}: orientation");
        let mut bins = vec![0usize; ANGLE_BINS as usize];
        cpu.iter().for_each(|k| bins[k.angle_bin as usize] += 1);
        assert!(
            bins.iter().filter(|&&c| c > 0).count() > 20,
            "{name}: bins used {bins:?}"
        );

        // Descriptors on the CPU orientation, with out-of-range bins kept in the random case.
        let input = if name.starts_with("random") {
            &keypoints
        } else {
            &cpu
        };
        let cpu_d = cpu_descriptors(&pyramid.smooth, &pyramid.layout, input).expect("cpu");
        let gpu_d =
            run_gpu_descriptors(&ctx, &descriptors, &pyramid.smooth, &pyramid.layout, input)
                .expect("gpu descriptors");
        let same = cpu_d.iter().zip(&gpu_d).filter(|(a, b)| a == b).count();
        println!("{name}: descriptors GPU = CPU for {same}/{}", cpu_d.len());
        assert_eq!(gpu_d, cpu_d, "{name}: descriptors");
        let ones: u32 = cpu_d.iter().flatten().map(|w| w.count_ones()).sum();
        let density = ones as f64 / (256.0 * cpu_d.len() as f64);
        println!("{name}: bit density {density:.3}");
        assert!((0.3..0.7).contains(&density));
    }
    // Zero keypoints: an empty result, no zero-size buffer.
    let none =
        run_gpu_orientation(&ctx, &orientation, &left.raw, &left.layout, &[]).expect("empty");
    assert!(none.is_empty());
    let none =
        run_gpu_descriptors(&ctx, &descriptors, &left.smooth, &left.layout, &[]).expect("empty");
    assert!(none.is_empty());
}

/// Middlebury disparity of the left image (PFM, rows bottom to top; inf = unknown).
fn disparity() -> (usize, Vec<f32>) {
    let bytes = std::fs::read(common::data("motorcycle_disp.pfm")).expect("bundled disparity");
    let mut fields = Vec::new();
    let mut start = 0;
    while fields.len() < 4 {
        let end = start
            + bytes[start..]
                .iter()
                .position(|b| b.is_ascii_whitespace())
                .expect("header");
        fields.push(String::from_utf8_lossy(&bytes[start..end]).to_string());
        start = end + 1;
    }
    assert_eq!(fields[0], "Pf");
    let (w, h): (usize, usize) = (fields[1].parse().expect("w"), fields[2].parse().expect("h"));
    assert!(fields[3].starts_with('-'), "little endian");
    let data: Vec<f32> = bytes[start..start + 4 * w * h]
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect();
    // Flip to top-to-bottom rows.
    let rows: Vec<f32> = (0..h)
        .rev()
        .flat_map(|y| data[y * w..(y + 1) * w].to_vec())
        .collect();
    (w, rows)
}

/// Describe corners of a pyramid with the CPU backend: (keypoints, descriptors).
fn describe_cpu(pyramid: &Pyramid, per_level: usize) -> (Vec<Keypoint>, Vec<Descriptor>) {
    describe_with(pyramid, per_level, &RotatedPattern::default())
}

fn describe_with(
    pyramid: &Pyramid,
    per_level: usize,
    pattern: &RotatedPattern,
) -> (Vec<Keypoint>, Vec<Descriptor>) {
    let keypoints = oriented(pyramid, pyramid.corners(per_level));
    let descriptors =
        cpu_descriptors_with(&pyramid.smooth, &pyramid.layout, &keypoints, pattern).expect("cpu");
    (keypoints, descriptors)
}

/// Matches of the motorcycle pair (ratio 0.8, mutual) checked against the ground truth:
/// (matches, fraction with |Δy| ≤ 1 level px, disparity-consistent, with known disparity).
fn motorcycle_precision(
    left: &Pyramid,
    right: &Pyramid,
    (kl, dl): &(Vec<Keypoint>, Vec<Descriptor>),
    (kr, dr): &(Vec<Keypoint>, Vec<Descriptor>),
) -> (Vec<MatchIndex>, f64, usize, usize) {
    let matches = cpu_match(dl, dr, 0.8, true);
    let (w, disp) = disparity();
    let (mut rectified, mut known, mut consistent) = (0, 0, 0);
    for m in &matches {
        let a = kl[m.current as usize].position_level0(&left.layout);
        let b = kr[m.desired as usize].position_level0(&right.layout);
        let scale = left.layout.levels[kl[m.current as usize].level as usize].scale_y;
        if (a[1] - b[1]).abs() <= scale {
            rectified += 1;
        }
        let d = disp[a[1].round() as usize * w + a[0].round() as usize];
        if d.is_finite() {
            known += 1;
            if (a[0] - d as f64 - b[0]).abs() <= 2.0 * scale && (a[1] - b[1]).abs() <= scale {
                consistent += 1;
            }
        }
    }
    let rect = rectified as f64 / matches.len() as f64;
    (matches, rect, consistent, known)
}

#[test]
fn motorcycle_matches_are_mostly_true_and_gpu_equals_cpu() {
    let (left, right) = motorcycle();
    let (kl, dl) = describe_cpu(&left, 800);
    let (kr, dr) = describe_cpu(&right, 800);
    let (matches, rect, consistent, known) =
        motorcycle_precision(&left, &right, &(kl, dl.clone()), &(kr, dr.clone()));
    assert_eq!(matches, cpu_match_single_thread(&dl, &dr, 0.8, true));
    let n = matches.len();
    let cons = consistent as f64 / known as f64;
    println!(
        "motorcycle: {} × {} keypoints, {n} matches (ratio 0.8, mutual); |Δy| ≤ 1 level px: {rect:.3}; \
         disparity-consistent (±2 px) {consistent}/{known} = {cons:.3}",
        dl.len(),
        dr.len()
    );
    assert!(n > 300, "{n} matches");
    assert!(rect > 0.85, "{rect}");
    assert!(cons > 0.8, "{cons}");

    let Some(ctx) = common::gpu() else { return };
    let stage = MatchStage::new(&ctx).expect("match kernels");
    for (ratio, mutual) in [(0.8, true), (0.8, false), (1.0, false), (0.6, true)] {
        let cpu = cpu_match(&dl, &dr, ratio, mutual);
        let gpu = run_gpu_match(&ctx, &stage, &dl, &dr, ratio, mutual).expect("gpu match");
        println!(
            "motorcycle ratio {ratio} mutual {mutual}: {} matches, GPU = CPU: {}",
            cpu.len(),
            gpu == cpu
        );
        assert_eq!(gpu, cpu, "ratio {ratio} mutual {mutual}");
    }
}

/// Descriptors with only `bits` random low bits: many equal distances, to exercise ties.
fn low_entropy(n: usize, bits: u32, seed: u64) -> Vec<Descriptor> {
    let mut rng = SplitMix64::new(seed);
    (0..n)
        .map(|_| {
            let mut d = [0u32; 8];
            d[(rng.next_u64() % 8) as usize] = (rng.next_u64() as u32) & ((1 << bits) - 1);
            d
        })
        .collect()
}

#[test]
fn same_point_groups_change_only_the_second_best_and_the_mutual_check() {
    let m = |c: u32, d: u32, distance: u32| MatchIndex {
        current: c,
        desired: d,
        distance,
    };
    // Desired 0 and 1 are one corner (group 0), both at distance 1: plain matching sees a tie;
    // grouped, the second best is desired 2 at 29 and the match passes.
    let desired = [ones(0), ones(2), ones(30)];
    let query = [ones(1)];
    assert!(cpu_match(&query, &desired, 0.8, true).is_empty());
    let grouped = cpu_match_grouped(&query, &desired, [&[0], &[0, 0, 2]], 0.8, true);
    assert_eq!(grouped, vec![m(0, 0, 1)]);
    // A tie across different groups still fails.
    assert!(cpu_match_grouped(&query, &desired[..2], [&[0], &[0, 1]], 0.8, false).is_empty());
    // Identity labels (or labels of the wrong length) are plain matching.
    assert!(cpu_match_grouped(&query, &desired, [&[0], &[0, 1, 2]], 0.8, true).is_empty());
    assert!(cpu_match_grouped(&query, &desired, [&[], &[0]], 0.8, true).is_empty());
    // Mutual: desired 0 prefers query 1, which is query 0's own corner: both are kept.
    let current = [ones(20), ones(18)];
    let desired = [ones(0), ones(100)];
    assert_eq!(cpu_match(&current, &desired, 0.8, true), vec![m(1, 0, 18)]);
    assert_eq!(
        cpu_match_grouped(&current, &desired, [&[0, 0], &[0, 1]], 0.8, true),
        vec![m(0, 0, 20), m(1, 0, 18)]
    );
    // The GPU agrees, here and on tie-heavy sets with random labels (lower indices, like the
    // detector's).
    let Some(ctx) = common::gpu() else { return };
    let stage = MatchStage::new(&ctx).expect("match kernels");
    let gpu = run_gpu_match_grouped(
        &ctx,
        &stage,
        &query,
        &[ones(0), ones(2), ones(30)],
        [&[0], &[0, 0, 2]],
        0.8,
        true,
    );
    assert_eq!(gpu.expect("gpu"), vec![m(0, 0, 1)]);
    let gpu = run_gpu_match_grouped(
        &ctx,
        &stage,
        &current,
        &desired,
        [&[0, 0], &[0, 1]],
        0.8,
        true,
    );
    assert_eq!(gpu.expect("gpu"), vec![m(0, 0, 20), m(1, 0, 18)]);
    let mut rng = SplitMix64::new(11);
    for (i, (nc, nd)) in [(130usize, 70usize), (64, 200), (300, 257)]
        .into_iter()
        .enumerate()
    {
        let current = low_entropy(nc, 3, 20 + i as u64);
        let desired = low_entropy(nd, 3, 30 + i as u64);
        let mut labels = |n: usize| -> Vec<u32> {
            (0..n as u32)
                .map(|j| j - (rng.next_u64() % 3).min(j as u64) as u32)
                .collect()
        };
        let (gc, gd) = (labels(nc), labels(nd));
        for (ratio, mutual) in [(1.0, false), (1.0, true), (0.9, true)] {
            let cpu = cpu_match_grouped(&current, &desired, [&gc, &gd], ratio, mutual);
            let gpu =
                run_gpu_match_grouped(&ctx, &stage, &current, &desired, [&gc, &gd], ratio, mutual)
                    .expect("gpu");
            assert_eq!(gpu, cpu, "case {i} ratio {ratio} mutual {mutual}");
        }
    }
}

#[test]
fn tie_heavy_and_odd_sized_sets_match_identically_on_gpu() {
    let Some(ctx) = common::gpu() else { return };
    let stage = MatchStage::new(&ctx).expect("match kernels");
    let mut rng = SplitMix64::new(5);
    let full = |n: usize, rng: &mut SplitMix64| -> Vec<Descriptor> {
        (0..n)
            .map(|_| std::array::from_fn(|_| rng.next_u64() as u32))
            .collect()
    };
    let cases = [
        (low_entropy(130, 4, 1), low_entropy(70, 4, 2)),
        (low_entropy(64, 2, 3), low_entropy(200, 3, 4)),
        (full(1, &mut rng), full(1, &mut rng)),
        (full(1, &mut rng), full(65, &mut rng)),
        (full(129, &mut rng), full(1, &mut rng)),
        (full(300, &mut rng), full(257, &mut rng)),
    ];
    for (i, (current, desired)) in cases.iter().enumerate() {
        for (ratio, mutual) in [(1.0, false), (1.0, true), (0.9, true), (2.0, false)] {
            let cpu = cpu_match(current, desired, ratio, mutual);
            let gpu = run_gpu_match(&ctx, &stage, current, desired, ratio, mutual).expect("gpu");
            assert_eq!(gpu, cpu, "case {i} ratio {ratio} mutual {mutual}");
        }
    }
    // Zero descriptors on either side: empty, no panic.
    let some = full(3, &mut rng);
    assert!(run_gpu_match(&ctx, &stage, &[], &some, 0.8, true)
        .expect("gpu")
        .is_empty());
    assert!(run_gpu_match(&ctx, &stage, &some, &[], 0.8, true)
        .expect("gpu")
        .is_empty());
}

#[test]
fn matching_2000_by_2000_recovers_a_known_permutation_on_both_backends() {
    // Desired: random; current: 1500 of them permuted with 20 flipped bits each, then 500
    // unrelated random descriptors. The ground truth is the permutation.
    let mut rng = SplitMix64::new(77);
    let mut random = || -> Descriptor { std::array::from_fn(|_| rng.next_u64() as u32) };
    let desired: Vec<Descriptor> = (0..2000).map(|_| random()).collect();
    let mut unrelated: Vec<Descriptor> = (0..500).map(|_| random()).collect();
    let mut rng = SplitMix64::new(78);
    let mut order: Vec<u32> = (0..2000).collect();
    for i in (1..order.len()).rev() {
        order.swap(i, (rng.next_u64() % (i as u64 + 1)) as usize);
    }
    let mut current: Vec<Descriptor> = order[..1500]
        .iter()
        .map(|&j| {
            let mut d = desired[j as usize];
            for _ in 0..20 {
                let bit = rng.next_u64() % 256;
                d[(bit / 32) as usize] ^= 1 << (bit % 32);
            }
            d
        })
        .collect();
    current.append(&mut unrelated);
    let cpu = cpu_match(&current, &desired, 0.8, true);
    let truth = cpu
        .iter()
        .filter(|m| m.current < 1500 && m.desired == order[m.current as usize])
        .count();
    let false_matches = cpu.len() - truth;
    println!(
        "2000×2000 permutation: {} matches, {truth}/1500 true, {false_matches} false",
        cpu.len()
    );
    assert!(truth >= 1495 && false_matches <= 5);
    let Some(ctx) = common::gpu() else { return };
    let stage = MatchStage::new(&ctx).expect("match kernels");
    let gpu = run_gpu_match(&ctx, &stage, &current, &desired, 0.8, true).expect("gpu");
    assert_eq!(gpu, cpu);
}

/// A descriptor whose first `k` bits are set.
fn ones(k: u32) -> Descriptor {
    std::array::from_fn(|w| {
        let lo = 32 * w as u32;
        match k.saturating_sub(lo) {
            0 => 0,
            n if n >= 32 => u32::MAX,
            n => (1u32 << n) - 1,
        }
    })
}

#[test]
fn ratio_mutual_and_ties_follow_the_documented_rules() {
    let m = |c: u32, d: u32, distance: u32| MatchIndex {
        current: c,
        desired: d,
        distance,
    };
    // Query 0 is at distance 10 from desired 1 and 40 from desired 0: passes 0.8, mutual.
    let current = [ones(10)];
    let desired = [ones(50), ones(0)];
    assert_eq!(cpu_match(&current, &desired, 0.8, true), vec![m(0, 1, 10)]);
    // Boundary: 40 vs 50 fails ratio 0.8 (40·1024 = 40960 ≥ 819·50), 39 vs 50 passes.
    assert!(cpu_match(&[ones(40)], &[ones(0), ones(90)], 0.8, false).is_empty());
    assert_eq!(
        cpu_match(&[ones(39)], &[ones(0), ones(89)], 0.8, false),
        vec![m(0, 0, 39)]
    );
    // A tied best: second = best, never passes even with ratio 1; passes ratio 2, lowest index.
    let tied = [ones(5), ones(15)]; // both at distance 5 from ones(10)
    assert!(cpu_match(&[ones(10)], &tied, 1.0, false).is_empty());
    assert_eq!(cpu_match(&[ones(10)], &tied, 2.0, false), vec![m(0, 0, 5)]);
    // A lone desired descriptor: no second, passes.
    assert_eq!(
        cpu_match(&[ones(7)], &[ones(0)], 0.8, true),
        vec![m(0, 0, 7)]
    );
    // Mutual: queries 0 and 1 both prefer desired 0; desired 0 prefers query 1 (closer).
    let current = [ones(20), ones(2)];
    let desired = [ones(0), ones(100)];
    assert_eq!(
        cpu_match(&current, &desired, 0.8, false),
        vec![m(0, 0, 20), m(1, 0, 2)]
    );
    assert_eq!(cpu_match(&current, &desired, 0.8, true), vec![m(1, 0, 2)]);
    // Mutual tie in the other direction: queries 0 and 1 equidistant from desired 0 → query 0.
    let current = [ones(4), ones(4)];
    assert_eq!(cpu_match(&current, &desired, 0.8, true), vec![m(0, 0, 4)]);
    assert_eq!(
        cpu_match(&current, &desired, 0.8, false),
        vec![m(0, 0, 4), m(1, 0, 4)]
    );
    // Empty sides.
    assert!(cpu_match(&[], &desired, 0.8, true).is_empty());
    assert!(cpu_match(&current, &[], 0.8, true).is_empty());
    // The GPU agrees on all of these.
    let Some(ctx) = common::gpu() else { return };
    let stage = MatchStage::new(&ctx).expect("match kernels");
    let sets: [(&[Descriptor], &[Descriptor]); 4] = [
        (&[ones(10)], &tied),
        (&[ones(7)], &[ones(0)]),
        (&[ones(20), ones(2)], &[ones(0), ones(100)]),
        (&[ones(4), ones(4)], &[ones(0), ones(100)]),
    ];
    for (c, d) in sets {
        for (ratio, mutual) in [(0.8, true), (1.0, false), (2.0, false), (2.0, true)] {
            let gpu = run_gpu_match(&ctx, &stage, c, d, ratio, mutual).expect("gpu");
            assert_eq!(gpu, cpu_match(c, d, ratio, mutual));
        }
    }
}

/// `img` rotated by `angle_rad` about its centre (image axes, y down), bilinear, borders clamped.
fn rotate(img: &Gray, angle_rad: f64) -> Gray {
    let (cx, cy) = (
        (img.width as f64 - 1.0) / 2.0,
        (img.height as f64 - 1.0) / 2.0,
    );
    let (s, c) = angle_rad.sin_cos();
    let mut pixels = Vec::with_capacity(img.pixels.len());
    for y in 0..img.height {
        for x in 0..img.width {
            let (dx, dy) = (x as f64 - cx, y as f64 - cy);
            // Inverse rotation: where this pixel came from.
            let (sx, sy) = (c * dx + s * dy + cx, -s * dx + c * dy + cy);
            let (x0, y0) = (sx.floor(), sy.floor());
            let (fx, fy) = (sx - x0, sy - y0);
            let p = |ox: i64, oy: i64| img.at(x0 as i64 + ox, y0 as i64 + oy) as f64;
            let v = (1.0 - fy) * ((1.0 - fx) * p(0, 0) + fx * p(1, 0))
                + fy * ((1.0 - fx) * p(0, 1) + fx * p(1, 1));
            pixels.push(v.round() as u8);
        }
    }
    Gray { pixels, ..*img }
}

fn median(mut v: Vec<u32>) -> u32 {
    v.sort_unstable();
    v[v.len() / 2]
}

#[test]
fn descriptors_survive_a_rotation_by_one_bin() {
    let image = Gray::load("motorcycle_left.png");
    let alpha = std::f64::consts::TAU / ANGLE_BINS as f64;
    let original = Pyramid::new(&image, 1);
    let rotated = Pyramid::new(&rotate(&image, alpha), 1);
    let (cx, cy) = (
        (image.width as f64 - 1.0) / 2.0,
        (image.height as f64 - 1.0) / 2.0,
    );
    let (s, c) = alpha.sin_cos();
    let (mut before, mut after) = (Vec::new(), Vec::new());
    for kp in original.corners(600) {
        let (dx, dy) = (kp.x as f64 - cx, kp.y as f64 - cy);
        let (x, y) = (
            (c * dx - s * dy + cx).round(),
            (s * dx + c * dy + cy).round(),
        );
        if x >= 19.0 && y >= 19.0 && x < image.width as f64 - 19.0 && y < image.height as f64 - 19.0
        {
            before.push(kp);
            after.push(Keypoint {
                x: x as u32,
                y: y as u32,
                ..kp
            });
        }
    }
    let n = before.len();
    assert!(n > 300, "{n} keypoints survive the rotation");
    let describe = |p: &Pyramid, kps: &[Keypoint], bin: Option<u32>| {
        let kps: Vec<Keypoint> = match bin {
            Some(b) => kps
                .iter()
                .map(|k| Keypoint { angle_bin: b, ..*k })
                .collect(),
            None => oriented(p, kps.to_vec()),
        };
        let d = cpu_descriptors(&p.smooth, &p.layout, &kps).expect("cpu");
        (kps, d)
    };
    let distances = |a: &[Descriptor], b: &[Descriptor], shift: usize| -> Vec<u32> {
        (0..a.len())
            .map(|i| hamming(&a[i], &b[(i + shift) % b.len()]))
            .collect()
    };
    // Pattern steering alone: bin 0 before, bin 1 after.
    let (_, d0) = describe(&original, &before, Some(0));
    let (_, d1) = describe(&rotated, &after, Some(1));
    let (_, d0r) = describe(&rotated, &after, Some(0));
    let steered = median(distances(&d0, &d1, 0));
    let unsteered = median(distances(&d0, &d0r, 0));
    let unrelated = median(distances(&d0, &d1, 1));
    // With estimated orientation on both sides.
    let (k_before, e0) = describe(&original, &before, None);
    let (k_after, e1) = describe(&rotated, &after, None);
    let shifts: Vec<u32> = k_before
        .iter()
        .zip(&k_after)
        .map(|(a, b)| (b.angle_bin + ANGLE_BINS - a.angle_bin) % ANGLE_BINS)
        .collect();
    let exact = shifts.iter().filter(|&&s| s == 1).count() as f64 / n as f64;
    let near = shifts.iter().filter(|&&s| (0..=2).contains(&s)).count() as f64 / n as f64;
    let estimated = median(distances(&e0, &e1, 0));
    println!(
        "rotation by one bin, {n} keypoints: median Hamming steered {steered}, unsteered {unsteered}, \
         unrelated {unrelated}; estimated bins shift by exactly 1 for {exact:.3}, by 0..=2 for {near:.3}, \
         median Hamming with estimated bins {estimated}"
    );
    assert!(
        steered < 25 && steered * 2 < unsteered,
        "steered {steered}, unsteered {unsteered}"
    );
    assert!(unrelated > 100, "{unrelated}");
    assert!(exact > 0.7 && near > 0.95, "bin shifts {exact} {near}");
    assert!(estimated < 30, "{estimated}");
}

/// `img` turned a quarter turn: (x, y) → (h − 1 − y, x), i.e. +90° in image axes (y down).
fn quarter_turn(img: &Gray) -> Gray {
    let (w, h) = (img.width, img.height);
    let mut pixels = vec![0u8; img.pixels.len()];
    for y in 0..h {
        for x in 0..w {
            let (nx, ny) = (h - 1 - y, x);
            pixels[(ny * h + nx) as usize] = img.pixels[(y * w + x) as usize];
        }
    }
    Gray {
        width: h,
        height: w,
        pixels,
    }
}

#[test]
fn a_quarter_turn_shifts_bins_by_eight_and_keeps_descriptors_exactly() {
    // A quarter turn is pixel-exact, and so are the moments and the 8-bin pattern shift.
    let image = Gray::load("motorcycle_right.png");
    let original = Pyramid::new(&image, 1);
    let turned = Pyramid::new(&quarter_turn(&image), 1);
    let before = oriented(&original, original.corners(400));
    let after: Vec<Keypoint> = before
        .iter()
        .map(|k| Keypoint {
            x: image.height - 1 - k.y,
            y: k.x,
            angle_bin: 0,
            ..*k
        })
        .collect();
    let after = oriented(&turned, after);
    let quarter = ANGLE_BINS / 4;
    let shifted = before
        .iter()
        .zip(&after)
        .filter(|(a, b)| b.angle_bin == (a.angle_bin + quarter) % ANGLE_BINS)
        .count();
    let d0 = cpu_descriptors(&original.smooth, &original.layout, &before).expect("cpu");
    let d1 = cpu_descriptors(&turned.smooth, &turned.layout, &after).expect("cpu");
    let equal = d0.iter().zip(&d1).filter(|(a, b)| a == b).count();
    println!(
        "quarter turn: bins shifted by {quarter} for {shifted}/{}, descriptors equal for {equal}",
        before.len()
    );
    assert_eq!(shifted, before.len());
    assert_eq!(equal, before.len());
}

#[test]
fn a_pattern_learned_on_books_is_less_biased_and_correlated_and_matches_as_well() {
    // Learn on another scene (the books pair), evaluate on the motorcycle pair.
    let books = Pyramid::new(&Gray::load("books_left.jpg"), 2);
    let training_keypoints = oriented(&books, books.corners(1500));
    let training = [TrainingImage {
        smooth: &books.smooth,
        layout: &books.layout,
        keypoints: &training_keypoints,
    }];
    let learned = SamplingPattern::learn(&LearningConfig::default(), &training).expect("learn");
    assert_eq!(learned.pairs.len(), 256);
    assert_eq!(
        learned,
        SamplingPattern::learn(&LearningConfig::default(), &training).expect("learn")
    );
    let (left, right) = motorcycle();
    let mut results = Vec::new();
    let patterns = [SamplingPattern::default(), learned];
    for (name, pattern) in ["seeded", "learned"].iter().zip(&patterns) {
        let rotated = RotatedPattern::new(pattern);
        let l = describe_with(&left, 800, &rotated);
        let r = describe_with(&right, 800, &rotated);
        let (matches, rect, consistent, known) = motorcycle_precision(&left, &right, &l, &r);
        println!(
            "{name} pattern: {} matches, |Δy| ≤ 1: {rect:.3}, disparity-consistent {consistent}/{known} = {:.3}",
            matches.len(),
            consistent as f64 / known as f64
        );
        results.push((consistent, known));
    }
    // What learning optimises, on the training set and on the unseen motorcycle image.
    let motorcycle_keypoints = oriented(&left, left.corners(800));
    let unseen = [TrainingImage {
        smooth: &left.smooth,
        layout: &left.layout,
        keypoints: &motorcycle_keypoints,
    }];
    for (set_name, set) in [
        ("books (training)", &training),
        ("motorcycle (unseen)", &unseen),
    ] {
        let s0 = patterns[0].statistics(set).expect("stats");
        let s1 = patterns[1].statistics(set).expect("stats");
        println!(
            "{set_name}: mean |bias| seeded {:.4} learned {:.4}; mean |corr| seeded {:.4} learned {:.4}",
            s0.mean_abs_bias, s1.mean_abs_bias, s0.mean_abs_correlation, s1.mean_abs_correlation
        );
        assert!(s1.mean_abs_bias < s0.mean_abs_bias);
        assert!(s1.mean_abs_correlation < s0.mean_abs_correlation);
    }
    // Matching on the unseen pair stays as good (true matches and precision within 2 %).
    let (seeded, learned) = (results[0], results[1]);
    let precision = |r: (usize, usize)| r.0 as f64 / r.1 as f64;
    assert!(
        learned.0 as f64 >= 0.98 * seeded.0 as f64,
        "{learned:?} vs {seeded:?}"
    );
    assert!(precision(learned) + 0.02 >= precision(seeded));
}

#[test]
fn buffers_are_reused_across_frames_and_counts_above_capacity_are_clamped() {
    use episervo::gpu;
    use episervo::vision::descriptor::DescriptorBuffers;
    use episervo::vision::matching::{read_matches_counted, MatchBuffers};
    let Some(ctx) = common::gpu() else { return };
    let orientation = OrientationStage::new(&ctx).expect("kernel");
    let describe = DescriptorStage::new(&ctx).expect("kernel");
    let matching = MatchStage::new(&ctx).expect("kernel");
    let (left, right) = motorcycle();
    let capacity = 300u32;
    // One set of buffers per image, made once.
    let mut frames = Vec::new();
    for p in [&left, &right] {
        let raw: Vec<u32> = p.raw.iter().map(|&v| v as u32).collect();
        let smooth: Vec<u32> = p.smooth.iter().map(|&v| v as u32).collect();
        let levels: Vec<episervo::vision::GpuLevel> =
            p.layout.levels.iter().map(Into::into).collect();
        frames.push((
            gpu::upload(&ctx, "raw", &raw),
            gpu::upload(&ctx, "smooth", &smooth),
            gpu::upload(&ctx, "levels", &levels),
            gpu::storage_buffer(&ctx, "keypoints", capacity as u64 * 32),
            gpu::storage_buffer(&ctx, "count", 4),
            DescriptorBuffers::new(&ctx, capacity),
        ));
    }
    let match_buffers = MatchBuffers::new(&ctx, capacity, capacity);
    // Each keypoint its own same-point group: plain matching, as `cpu_match`.
    let identity: Vec<u32> = (0..capacity).collect();
    let groups = gpu::upload(&ctx, "groups", &identity);
    let corners = [left.corners(400), right.corners(400)];
    // Frame 1: full buffers, and a count that claims more than the capacity holds.
    // Frame 2: fewer keypoints on both sides (stale slots from frame 1 must not leak).
    // Frames 3 and 4: no keypoints on one side, on the GPU path itself.
    for (frame, (n_left, n_right, claimed)) in [
        (300usize, 300usize, 1000u32),
        (120, 45, 0),
        (0, 45, 0),
        (45, 0, 0),
    ]
    .into_iter()
    .enumerate()
    {
        let counts = [n_left, n_right];
        let mut cpu = Vec::new();
        let mut encoder = ctx.device.create_command_encoder(&Default::default());
        for (i, (raw, smooth, levels, kps, count, out)) in frames.iter().enumerate() {
            let keypoints = &corners[i][..counts[i]];
            gpu::write_padded(&ctx, kps, 0, bytemuck::cast_slice(keypoints));
            let claim = if claimed > 0 {
                claimed
            } else {
                counts[i] as u32
            };
            gpu::write_padded(&ctx, count, 0, bytemuck::bytes_of(&claim));
            orientation.encode(&ctx, &mut encoder, raw, levels, kps, count);
            describe.encode(&ctx, &mut encoder, smooth, levels, kps, count, out);
            let p = if i == 0 { &left } else { &right };
            let (_, d) = {
                let k = oriented(p, keypoints.to_vec());
                let d = cpu_descriptors(&p.smooth, &p.layout, &k).expect("cpu");
                (k, d)
            };
            cpu.push(d);
        }
        let (l, r) = (&frames[0], &frames[1]);
        matching.encode(
            &ctx,
            &mut encoder,
            &l.5.descriptors,
            &l.4,
            &r.5.descriptors,
            &r.4,
            [&groups, &groups],
            &match_buffers,
            0.8,
            true,
        );
        ctx.queue.submit(Some(encoder.finish()));
        let gpu_desc: Vec<Descriptor> =
            gpu::read_buffer(&ctx, &l.5.descriptors, n_left).expect("read");
        assert_eq!(gpu_desc, cpu[0], "frame {frame}: descriptors");
        let gpu_matches = read_matches_counted(&ctx, &match_buffers, &l.4).expect("read");
        let cpu_matches = cpu_match(&cpu[0], &cpu[1], 0.8, true);
        println!(
            "frame {frame}: {n_left} × {n_right} keypoints, {} matches, GPU = CPU",
            cpu_matches.len()
        );
        assert_eq!(gpu_matches, cpu_matches, "frame {frame}: matches");
    }
}

#[test]
fn a_custom_wide_pattern_agrees_on_both_backends() {
    // Offsets up to ±60 px reach past the 19 px border: both backends clamp the same way.
    use episervo::vision::pattern::PointPair;
    let mut rng = SplitMix64::new(31);
    let mut coordinate = || (rng.next_u64() % 121) as i32 - 60;
    let pairs = (0..256)
        .map(|_| PointPair {
            a: [coordinate(), coordinate()],
            b: [coordinate(), coordinate()],
        })
        .collect();
    let pattern = SamplingPattern { pairs };
    let random = Pyramid::new(&Gray::random(150, 140, 3), 2);
    let keypoints = random_keypoints(&random, 300, 4);
    let cpu = cpu_descriptors_with(
        &random.smooth,
        &random.layout,
        &keypoints,
        &RotatedPattern::new(&pattern),
    )
    .expect("cpu");
    assert_ne!(
        cpu,
        cpu_descriptors(&random.smooth, &random.layout, &keypoints).expect("cpu")
    );
    let Some(ctx) = common::gpu() else { return };
    let stage = DescriptorStage::with_pattern(&ctx, &pattern).expect("kernel");
    let gpu =
        run_gpu_descriptors(&ctx, &stage, &random.smooth, &random.layout, &keypoints).expect("gpu");
    assert_eq!(gpu, cpu);
}
