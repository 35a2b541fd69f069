//! The offscreen renderer: GPU and CPU frames agree bit for bit, the geometry is that of the
//! pinhole camera, noise is deterministic and of the asked size, bad input is a typed error,
//! and the texture gives the front end features it matches correctly.

use crate::common;

use std::sync::Arc;
use std::time::Instant;

use episervo::geometry::PinholeCamera;
use episervo::render::{
    output_words, render_cpu, render_cpu_depth, GpuRenderer, RenderCamera, RenderOptions,
    RenderScene, Texture, TexturedQuad, MAX_QUADS,
};
use episervo::vision::frontend::{Backend, Frontend};
use episervo::vision::types::FrontendConfig;
use episervo::Error;
use image::GrayImage;

const UP: [f64; 3] = [0.0, -1.0, 0.0];

fn intrinsics(width: u32, height: u32) -> PinholeCamera {
    PinholeCamera::from_hfov(60f64.to_radians(), width, height).unwrap()
}

/// A camera at `centre` with heading `heading_deg` (0: along +z), level.
fn camera(width: u32, height: u32, centre: [f64; 3], heading_deg: f64) -> RenderCamera {
    RenderCamera::from_heading(intrinsics(width, height), centre, heading_deg.to_radians()).unwrap()
}

/// Boxes at several depths and yaws in front of a camera at the origin looking along +z.
fn boxes_scene(cell_size_m: f64) -> RenderScene {
    let mut scene = RenderScene::new(100);
    let boxes = [
        ([-0.9, 0.1, 3.0], [0.35, 0.45, 0.35], 20.0),
        ([0.2, -0.2, 2.4], [0.3, 0.3, 0.3], -35.0),
        ([1.1, 0.3, 3.6], [0.4, 0.5, 0.4], 50.0),
        ([-0.1, 0.5, 4.5], [0.9, 0.3, 0.4], 5.0),
        ([0.9, -0.7, 5.0], [0.5, 0.3, 0.5], -10.0),
        ([-1.5, -0.6, 5.5], [0.6, 0.6, 0.6], 70.0),
        ([0.0, 1.1, 3.8], [1.8, 0.35, 0.4], -4.0),
        ([-0.4, -1.3, 5.2], [0.8, 0.4, 0.5], 30.0),
        ([2.0, -0.6, 4.2], [0.4, 0.8, 0.4], -25.0),
        ([-2.2, 0.4, 4.0], [0.4, 0.7, 0.4], 15.0),
    ];
    for (i, (centre, half, yaw)) in boxes.into_iter().enumerate() {
        scene
            .add_box(
                centre,
                half,
                f64::to_radians(yaw),
                11 + i as u32,
                cell_size_m,
            )
            .unwrap();
    }
    scene
}

/// A room with a box inside, camera-height floor texture and a far back wall.
fn room_scene() -> RenderScene {
    let mut scene = RenderScene::room([-3.0, -1.5, -3.0], [3.0, 1.0, 6.0], 7, 0.05).unwrap();
    scene
        .add_box([0.8, 0.6, 2.5], [0.4, 0.4, 0.4], 0.6, 99, 0.03)
        .unwrap();
    scene
}

/// A quad crossing the near plane (part behind the camera) and a wall passing beside it.
fn near_plane_scene() -> RenderScene {
    let mut scene = RenderScene::new(60);
    scene
        .add_rect(
            [-1.0, -1.0, -1.0],
            [2.0, 0.0, 0.0],
            [0.0, 2.0, 4.0],
            3,
            0.02,
        )
        .unwrap();
    scene
        .add_wall([0.25, -2.0], [0.25, 6.0], -1.0, 1.0, 4, 0.04)
        .unwrap();
    // A floor 2 cm below the camera: its near-plane cut is inside the image.
    scene
        .add_floor([-1.0, 0.2], [-1.0, 5.0], 0.02, 5, 0.01)
        .unwrap();
    scene
}

/// A floor 0.3 m below the camera out to 60 m, and a wall almost edge-on: grazing angles.
fn grazing_scene() -> RenderScene {
    let mut scene = RenderScene::new(200);
    scene
        .add_floor([-20.0, 20.0], [0.2, 60.0], 0.3, 5, 0.05)
        .unwrap();
    scene
        .add_wall([-0.6, 0.5], [-0.58, 40.0], -2.0, 0.3, 6, 0.05)
        .unwrap();
    scene
}

/// About 40 quads: a room, five boxes and four free-standing walls.
fn forty_quads() -> RenderScene {
    let mut scene = RenderScene::room([-4.0, -2.0, -4.0], [4.0, 1.0, 8.0], 1, 0.05).unwrap();
    for i in 0..5 {
        let x = -2.0 + i as f64;
        scene
            .add_box(
                [x, 0.6, 3.0 + 0.5 * i as f64],
                [0.3, 0.4, 0.3],
                0.3 * i as f64,
                20 + i,
                0.03,
            )
            .unwrap();
    }
    for i in 0..4 {
        let x = -3.0 + 2.0 * i as f64;
        scene
            .add_wall([x, 6.0], [x + 1.0, 6.5], -1.0, 1.0, 40 + i, 0.04)
            .unwrap();
    }
    assert_eq!(scene.quads.len(), 40);
    scene
}

fn options(supersample: u32, noise_sigma: f64, noise_seed: u64) -> RenderOptions {
    RenderOptions {
        supersample,
        noise_sigma,
        noise_seed,
    }
}

/// First differing pixel, for a readable failure.
fn first_difference(a: &GrayImage, b: &GrayImage) -> Option<(u32, u32, u8, u8)> {
    a.enumerate_pixels()
        .find(|(x, y, p)| b.get_pixel(*x, *y).0[0] != p.0[0])
        .map(|(x, y, p)| (x, y, p.0[0], b.get_pixel(x, y).0[0]))
}

#[test]
fn gpu_frames_equal_cpu_frames() {
    let Some(ctx) = common::gpu() else { return };
    let mut renderer = GpuRenderer::new(Arc::new(ctx)).expect("render kernel compiles");
    // (name, scene, camera centre, look-at target or none, heading in degrees)
    type Case = (&'static str, RenderScene, [f64; 3], Option<[f64; 3]>, f64);
    let scenes: Vec<Case> = vec![
        ("boxes", boxes_scene(0.03), [0.0, 0.0, 0.0], None, 0.0),
        (
            "boxes turned",
            boxes_scene(0.02),
            [0.3, -0.1, 0.5],
            None,
            -12.0,
        ),
        ("room", room_scene(), [0.0, 0.0, 0.0], None, 25.0),
        (
            "room corner",
            room_scene(),
            [0.0, 0.0, 0.0],
            Some([3.0, -1.5, 6.0]),
            0.0,
        ),
        ("near plane", near_plane_scene(), [0.0, 0.0, 0.0], None, 0.0),
        ("grazing", grazing_scene(), [0.0, 0.0, 0.0], None, 3.0),
        ("forty quads", forty_quads(), [0.0, -0.3, -1.0], None, 10.0),
        ("empty", RenderScene::new(77), [0.0, 0.0, 0.0], None, 0.0),
    ];
    let mut frames = 0;
    for (name, scene, centre, target, heading) in &scenes {
        for (w, h) in [(320u32, 240u32), (641, 479), (1, 1), (7, 3)] {
            let cam = match target {
                Some(t) => RenderCamera::look_at(intrinsics(w, h), *centre, *t, UP).unwrap(),
                None => camera(w, h, *centre, *heading),
            };
            for s in 1..=4u32 {
                // The large odd size with two sample counts only, to keep lavapipe quick.
                if w == 641 && s % 2 == 1 {
                    continue;
                }
                for (sigma, seed) in [(0.0, 0u64), (4.5, 0x1234_5678_9abc_def0 + s as u64)] {
                    let opts = options(s, sigma, seed);
                    let cpu = render_cpu(scene, &cam, &opts).unwrap();
                    let gpu = renderer.render(scene, &cam, &opts).unwrap();
                    assert_eq!(
                        first_difference(&cpu, &gpu),
                        None,
                        "{name} {w}x{h} S={s} sigma={sigma}: (x, y, cpu, gpu)"
                    );
                    frames += 1;
                }
            }
        }
    }
    println!(
        "{frames} frames equal on {}",
        renderer.context().adapter_label()
    );
}

/// The scenes are not trivially uniform (so the equality above means something). With
/// `EPISERVO_RENDER_DUMP=<folder>` the frames are also written there as PNG, to look at.
#[test]
fn scenes_show_texture() {
    let dump = std::env::var_os("EPISERVO_RENDER_DUMP").map(std::path::PathBuf::from);
    for (name, scene, cam) in [
        ("boxes", boxes_scene(0.03), camera(320, 240, [0.0; 3], 0.0)),
        ("room", room_scene(), camera(320, 240, [0.0; 3], 25.0)),
        ("near", near_plane_scene(), camera(320, 240, [0.0; 3], 0.0)),
        ("grazing", grazing_scene(), camera(320, 240, [0.0; 3], 3.0)),
        (
            "room_corner",
            room_scene(),
            RenderCamera::look_at(intrinsics(320, 240), [0.0; 3], [3.0, -1.5, 6.0], UP).unwrap(),
        ),
        (
            "forty_quads",
            forty_quads(),
            camera(320, 240, [0.0, -0.3, -1.0], 10.0),
        ),
    ] {
        let img = render_cpu(&scene, &cam, &RenderOptions::default()).unwrap();
        if let Some(dir) = &dump {
            std::fs::create_dir_all(dir).unwrap();
            img.save(dir.join(format!("{name}.png"))).unwrap();
        }
        let mut hist = [0u32; 256];
        img.pixels().for_each(|p| hist[p.0[0] as usize] += 1);
        let distinct = hist.iter().filter(|&&c| c > 0).count();
        let background = hist[scene.background as usize] as f64 / (320.0 * 240.0);
        println!("{name}: {distinct} distinct greys, background {background:.2}");
        assert!(distinct > 100, "{name}: only {distinct} greys");
        assert!(background < 0.7, "{name}: background covers {background}");
    }
}

#[test]
fn encode_writes_packed_words_into_a_caller_buffer() {
    let Some(ctx) = common::gpu() else { return };
    let ctx = Arc::new(ctx);
    let mut renderer = GpuRenderer::new(ctx.clone()).unwrap();
    let (w, h) = (33u32, 17u32);
    let words = output_words(w, h);
    assert_eq!(words, 141); // ceil(33·17 / 4)
    let output = episervo::gpu::storage_buffer(&ctx, "test output", words * 4);
    let scene = boxes_scene(0.03);
    let cam = camera(w, h, [0.0; 3], 0.0);
    let opts = RenderOptions::default();
    let mut encoder = ctx
        .device
        .create_command_encoder(&wgpu::CommandEncoderDescriptor { label: None });
    renderer
        .encode(&mut encoder, &scene, &cam, &opts, &output)
        .unwrap();
    ctx.queue.submit(Some(encoder.finish()));
    let data: Vec<u32> = episervo::gpu::read_buffer(&ctx, &output, words as usize).unwrap();
    let cpu = render_cpu(&scene, &cam, &opts).unwrap();
    assert_eq!(
        data,
        episervo::vision::pyramid::pack_image_words(cpu.as_raw())
    );
    // A buffer too small is a typed error, not a GPU validation panic.
    let small = episervo::gpu::storage_buffer(&ctx, "small", 16);
    let mut encoder = ctx
        .device
        .create_command_encoder(&wgpu::CommandEncoderDescriptor { label: None });
    assert!(matches!(
        renderer.encode(&mut encoder, &scene, &cam, &opts, &small),
        Err(Error::InvalidInput(_))
    ));
}

/// A fronto-parallel face lands exactly where the pinhole model puts it (pixel (0, 0) the
/// centre of the top-left pixel, x = fx·X/Z + cx), at the right depth.
#[test]
fn depth_map_matches_the_pinhole_projection() {
    let mut scene = RenderScene::new(0);
    scene
        .add_box([0.2, -0.1, 3.0], [0.5, 0.4, 0.5], 0.0, 1, 0.03)
        .unwrap();
    let cam = camera(320, 240, [0.0; 3], 0.0);
    let k = cam.intrinsics;
    let depth = render_cpu_depth(&scene, &cam).unwrap();
    // Front face z = 2.5, x ∈ [−0.3, 0.7], y ∈ [−0.5, 0.3].
    let left = k.fx * -0.3 / 2.5 + k.cx;
    let right = k.fx * 0.7 / 2.5 + k.cx;
    let top = k.fy * -0.5 / 2.5 + k.cy;
    let bottom = k.fy * 0.3 / 2.5 + k.cy;
    let (mut inside, mut outside) = (0, 0);
    for y in 0..240u32 {
        for x in 0..320u32 {
            let (xf, yf) = (x as f64, y as f64);
            let d = depth[(y * 320 + x) as usize];
            let margin = 0.05;
            let is_in = xf > left + margin
                && xf < right - margin
                && yf > top + margin
                && yf < bottom - margin;
            let is_out = xf < left - margin
                || xf > right + margin
                || yf < top - margin
                || yf > bottom + margin;
            if is_in {
                assert!((d as f64 - 2.5).abs() < 1e-5, "({x}, {y}) depth {d}");
                inside += 1;
            } else if is_out {
                assert!(d.is_infinite(), "({x}, {y}) depth {d} outside the face");
                outside += 1;
            }
        }
    }
    assert!(inside > 5000 && outside > 30000, "{inside} {outside}");
    // A box corner: its projection, unprojected with the depth there, is the corner.
    let corner = [0.7, 0.3, 2.5];
    let p = cam.project(corner).unwrap();
    let inner = [p[0].floor() - 1.0, p[1].floor() - 1.0];
    let d = depth[(inner[1] as u32 * 320 + inner[0] as u32) as usize] as f64;
    let back = cam.unproject(inner, d);
    assert!((back[2] - 2.5).abs() < 1e-5);
    assert!(
        back[0] < 0.7 && back[0] > 0.68 && back[1] < 0.3 && back[1] > 0.28,
        "{back:?}"
    );
}

/// A floor 2 cm below the camera is drawn down to depth 0.05 m and no nearer: the rows below
/// the image of the near line show what lies beyond it (here the background).
#[test]
fn near_plane_cuts_a_floor() {
    let mut scene = RenderScene::new(3);
    scene
        .add_floor([-1.0, 1.0], [-1.0, 5.0], 0.02, 5, 0.01)
        .unwrap();
    let cam = camera(64, 240, [0.0; 3], 0.0);
    let k = cam.intrinsics;
    let depth = render_cpu_depth(&scene, &cam).unwrap();
    // The floor point at depth z is seen on row cy + fy·0.02/z.
    let cut_row = k.cy + k.fy * 0.02 / 0.05;
    assert!(
        cut_row < 238.0,
        "the cut must be inside the image: {cut_row}"
    );
    let x = 32u32;
    let (mut floor_rows, mut cut_rows) = (0, 0);
    for y in 0..240u32 {
        let d = depth[(y * 64 + x) as usize];
        let row = y as f64;
        // The floor's depth on this row (above the horizon: none).
        let expected = if row > k.cy {
            0.02 * k.fy / (row - k.cy)
        } else {
            f64::INFINITY
        };
        if expected > 0.051 && expected < 4.9 {
            assert!(
                ((d as f64) / expected - 1.0).abs() < 1e-4,
                "row {y}: {d} vs {expected}"
            );
            floor_rows += 1;
        } else if expected < 0.049 {
            assert!(
                d.is_infinite(),
                "row {y}: nearer than the near plane, depth {d}"
            );
            cut_rows += 1;
        } else if expected > 5.1 {
            assert!(d.is_infinite(), "row {y}: beyond the floor, depth {d}");
        }
    }
    assert!(floor_rows > 15 && cut_rows > 50, "{floor_rows} {cut_rows}");
    let img = render_cpu(&scene, &cam, &options(1, 0.0, 0)).unwrap();
    assert_eq!(
        img.get_pixel(x, 239).0[0],
        3,
        "the bottom row is background"
    );
}

/// Bilinear grey of `img` at a sub-pixel position, `None` outside.
fn bilinear(img: &GrayImage, x: f64, y: f64) -> Option<f64> {
    if !(x >= 0.0 && y >= 0.0 && x <= (img.width() - 1) as f64 && y <= (img.height() - 1) as f64) {
        return None;
    }
    let (x0, y0) = (x.floor() as u32, y.floor() as u32);
    let (x1, y1) = (
        (x0 + 1).min(img.width() - 1),
        (y0 + 1).min(img.height() - 1),
    );
    let (fx, fy) = (x - x0 as f64, y - y0 as f64);
    let g = |x, y| img.get_pixel(x, y).0[0] as f64;
    let top = g(x0, y0) * (1.0 - fx) + g(x1, y0) * fx;
    let bottom = g(x0, y1) * (1.0 - fx) + g(x1, y1) * fx;
    Some(top * (1.0 - fy) + bottom * fy)
}

/// Fraction of A's visible, unoccluded pixels whose grey agrees (±25) with B's at the place
/// the depth map and the poses say they go.
fn reprojection_agreement(
    scene: &RenderScene,
    a: &RenderCamera,
    b_true: &RenderCamera,
    b_assumed: &RenderCamera,
) -> (f64, usize) {
    let opts = options(4, 0.0, 0);
    let img_a = render_cpu(scene, a, &opts).unwrap();
    let img_b = render_cpu(scene, b_true, &opts).unwrap();
    let depth_a = render_cpu_depth(scene, a).unwrap();
    let depth_b = render_cpu_depth(scene, b_true).unwrap();
    let (w, h) = (a.intrinsics.width, a.intrinsics.height);
    let (mut agree, mut checked) = (0usize, 0usize);
    for y in (0..h).step_by(2) {
        for x in (0..w).step_by(2) {
            let d = depth_a[(y * w + x) as usize];
            if !d.is_finite() {
                continue;
            }
            let world = a.unproject([x as f64, y as f64], d as f64);
            let Some(p) = b_assumed.project(world) else {
                continue;
            };
            let Some(grey_b) = bilinear(&img_b, p[0], p[1]) else {
                continue;
            };
            // Skip points hidden in B (depth there differs from the point's own depth).
            let (bx, by) = (p[0].round() as u32, p[1].round() as u32);
            let z_b = b_assumed.camera_from_world(world)[2];
            let seen = depth_b[(by * w + bx) as usize] as f64;
            if (seen - z_b).abs() >= 0.02 * z_b {
                continue;
            }
            checked += 1;
            let grey_a = img_a.get_pixel(x, y).0[0] as f64;
            if (grey_a - grey_b).abs() <= 25.0 {
                agree += 1;
            }
        }
    }
    (agree as f64 / checked.max(1) as f64, checked)
}

#[test]
fn views_from_two_poses_agree_through_the_depth_map() {
    // Cells of 10 cm (≈ 9 px at 3 m) so that the check is about geometry, not aliasing.
    let scene = boxes_scene(0.1);
    let a = camera(320, 240, [0.0; 3], 0.0);
    let b = camera(320, 240, [0.3, -0.05, 0.4], -6.0);
    let (fraction, checked) = reprojection_agreement(&scene, &a, &b, &b);
    // The same check with a wrong pose for B must fail: it shows the check can fail.
    let wrong = camera(320, 240, [0.45, -0.05, 0.4], -6.0);
    let (wrong_fraction, wrong_checked) = reprojection_agreement(&scene, &a, &b, &wrong);
    println!(
        "reprojection agreement: true pose {fraction:.3} of {checked}, \
         wrong pose {wrong_fraction:.3} of {wrong_checked}"
    );
    assert!(checked > 5000, "{checked}");
    assert!(fraction > 0.9, "{fraction}");
    assert!(wrong_fraction < 0.6, "{wrong_fraction}");
}

#[test]
fn frames_are_deterministic_per_noise_seed() {
    let scene = boxes_scene(0.03);
    let cam = camera(160, 120, [0.0; 3], 0.0);
    let a = render_cpu(&scene, &cam, &options(2, 3.0, 42)).unwrap();
    let b = render_cpu(&scene, &cam, &options(2, 3.0, 42)).unwrap();
    assert_eq!(a, b);
    let c = render_cpu(&scene, &cam, &options(2, 3.0, 43)).unwrap();
    let differing = a.pixels().zip(c.pixels()).filter(|(p, q)| p != q).count();
    assert!(differing > 160 * 120 / 2, "only {differing} pixels differ");
    // The high half of the seed matters too.
    let d = render_cpu(&scene, &cam, &options(2, 3.0, 42 + (1 << 40))).unwrap();
    assert_ne!(a, d);
    // No noise: the seed is irrelevant.
    let e = render_cpu(&scene, &cam, &options(2, 0.0, 1)).unwrap();
    let f = render_cpu(&scene, &cam, &options(2, 0.0, 2)).unwrap();
    assert_eq!(e, f);
}

#[test]
fn noise_has_the_asked_sigma() {
    let scene = RenderScene::new(128);
    let cam = camera(320, 240, [0.0; 3], 0.0);
    for (sigma, seed) in [(1.0, 5u64), (4.0, 6), (8.0, 7), (16.0, 8)] {
        let img = render_cpu(&scene, &cam, &options(1, sigma, seed)).unwrap();
        let n = (320 * 240) as f64;
        let values: Vec<f64> = img.pixels().map(|p| p.0[0] as f64).collect();
        let mean = values.iter().sum::<f64>() / n;
        let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0);
        let measured = var.sqrt();
        println!("sigma {sigma}: measured {measured:.3}, mean {mean:.3}");
        assert!((measured / sigma - 1.0).abs() < 0.1, "{sigma}: {measured}");
        assert!((mean - 128.0).abs() < 0.2, "{sigma}: mean {mean}");
    }
}

#[test]
fn empty_scene_is_all_background() {
    let scene = RenderScene::new(37);
    for (w, h) in [(1, 1), (5, 3), (64, 48)] {
        let cam = camera(w, h, [0.0; 3], 0.0);
        let img = render_cpu(&scene, &cam, &options(3, 0.0, 0)).unwrap();
        assert!(img.pixels().all(|p| p.0[0] == 37));
        let depth = render_cpu_depth(&scene, &cam).unwrap();
        assert!(depth.iter().all(|d| d.is_infinite()));
    }
    if let Some(ctx) = common::gpu() {
        let mut renderer = GpuRenderer::new(Arc::new(ctx)).unwrap();
        let img = renderer
            .render(
                &scene,
                &camera(9, 7, [0.0; 3], 0.0),
                &RenderOptions::default(),
            )
            .unwrap();
        assert!(img.pixels().all(|p| p.0[0] == 37));
    }
}

/// A scene entirely behind the camera or nearer than the near plane shows the background.
#[test]
fn nothing_behind_or_too_near_is_drawn() {
    let mut scene = RenderScene::new(9);
    scene
        .add_box([0.0, 0.0, -3.0], [1.0, 1.0, 1.0], 0.0, 1, 0.05)
        .unwrap();
    scene
        .add_rect(
            [-1.0, -1.0, 0.03],
            [2.0, 0.0, 0.0],
            [0.0, 2.0, 0.0],
            2,
            0.05,
        )
        .unwrap();
    let img = render_cpu(&scene, &camera(40, 30, [0.0; 3], 0.0), &options(2, 0.0, 0)).unwrap();
    assert!(img.pixels().all(|p| p.0[0] == 9));
}

fn assert_invalid<T: std::fmt::Debug>(what: &str, r: episervo::Result<T>) {
    match r {
        Err(Error::InvalidInput(message)) => println!("{what}: {message}"),
        other => panic!("{what}: expected InvalidInput, got {other:?}"),
    }
}

#[test]
fn bad_input_gives_typed_errors() {
    let scene = boxes_scene(0.05);
    let good = camera(32, 24, [0.0; 3], 0.0);
    let opts = RenderOptions::default();
    render_cpu(&scene, &good, &opts).unwrap();

    // Poses.
    assert_invalid(
        "NaN centre",
        RenderCamera::from_heading(intrinsics(32, 24), [f64::NAN, 0.0, 0.0], 0.0),
    );
    assert_invalid(
        "NaN heading",
        RenderCamera::from_heading(intrinsics(32, 24), [0.0; 3], f64::NAN),
    );
    let mut nan_rotation = good;
    nan_rotation.rotation_camera_from_world[1][2] = f64::NAN;
    assert_invalid("NaN rotation", render_cpu(&scene, &nan_rotation, &opts));
    let mut skewed = good;
    skewed.rotation_camera_from_world[0] = [1.0, 0.1, 0.0];
    assert_invalid(
        "non-orthonormal rotation",
        render_cpu(&scene, &skewed, &opts),
    );
    let mut mirrored = good;
    mirrored.rotation_camera_from_world[0] = [-1.0, 0.0, 0.0];
    assert_invalid("reflection", render_cpu(&scene, &mirrored, &opts));
    assert_invalid(
        "look_at eye = target",
        RenderCamera::look_at(intrinsics(32, 24), [1.0; 3], [1.0; 3], UP),
    );
    // Sizes (PinholeCamera's fields are public, so the renderer checks them itself).
    let mut zero = good;
    zero.intrinsics.width = 0;
    assert_invalid("zero width", render_cpu(&scene, &zero, &opts));
    assert_invalid("zero width depth", render_cpu_depth(&scene, &zero));
    let mut huge = good;
    huge.intrinsics.height = 8193;
    assert_invalid("too tall", render_cpu(&scene, &huge, &opts));
    let mut bad_focal = good;
    bad_focal.intrinsics.fx = f64::NAN;
    assert_invalid("NaN focal length", render_cpu(&scene, &bad_focal, &opts));

    // Quads.
    let mut s = RenderScene::new(0);
    assert_invalid(
        "parallel edges",
        s.add_rect([0.0; 3], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0], 1, 0.1),
    );
    assert_invalid(
        "zero edge",
        s.add_rect([0.0; 3], [0.0; 3], [0.0, 1.0, 0.0], 1, 0.1),
    );
    assert_invalid(
        "NaN origin",
        s.add_rect(
            [f64::NAN, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [0.0, 1.0, 0.0],
            1,
            0.1,
        ),
    );
    assert_invalid(
        "infinite edge",
        s.add_rect([0.0; 3], [f64::INFINITY, 0.0, 0.0], [0.0, 1.0, 0.0], 1, 0.1),
    );
    assert_invalid(
        "zero cell size",
        s.add_rect([0.0; 3], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], 1, 0.0),
    );
    assert_invalid(
        "too many cells",
        s.add_rect([0.0; 3], [1000.0, 0.0, 0.0], [0.0, 1.0, 0.0], 1, 0.001),
    );
    assert_invalid("zero cells", Texture::new(1, 0, 4));
    assert_invalid(
        "box with a zero extent",
        s.add_box([0.0, 0.0, 3.0], [0.5, 0.0, 0.5], 0.0, 1, 0.05),
    );
    assert_invalid(
        "box with a NaN yaw",
        s.add_box([0.0, 0.0, 3.0], [0.5, 0.5, 0.5], f64::NAN, 1, 0.05),
    );
    assert_invalid(
        "inverted room",
        RenderScene::room([1.0; 3], [0.0; 3], 1, 0.1),
    );
    assert!(s.quads.is_empty(), "a failed add leaves the scene alone");
    // A degenerate quad put in by hand is caught at render time.
    let mut by_hand = RenderScene::new(0);
    by_hand.quads.push(TexturedQuad {
        origin: [0.0, 0.0, 2.0],
        edge_u: [1.0, 0.0, 0.0],
        edge_v: [-1.0, 0.0, 0.0],
        texture: Texture {
            seed: 1,
            cells_u: 4,
            cells_v: 4,
        },
    });
    assert_invalid("degenerate quad", render_cpu(&by_hand, &good, &opts));
    by_hand.quads[0].edge_v = [0.0, 1.0, 0.0];
    by_hand.quads[0].texture.cells_v = 0;
    assert_invalid("zero cells by hand", render_cpu(&by_hand, &good, &opts));

    // Too many quads.
    let quad =
        TexturedQuad::new([0.0, 0.0, 2.0], [0.1, 0.0, 0.0], [0.0, 0.1, 0.0], 1, 0.05).unwrap();
    let mut many = RenderScene::new(0);
    for _ in 0..MAX_QUADS {
        many.add_quad(quad).unwrap();
    }
    assert_invalid("quad 4097", many.add_quad(quad));
    assert_invalid(
        "box past the limit",
        many.add_box([0.0; 3], [1.0; 3], 0.0, 1, 0.1),
    );
    many.quads.push(quad);
    assert_invalid("4097 quads by hand", render_cpu(&many, &good, &opts));

    // Options.
    for (what, o) in [
        ("supersample 0", options(0, 0.0, 0)),
        ("supersample 5", options(5, 0.0, 0)),
        ("NaN sigma", options(2, f64::NAN, 0)),
        ("negative sigma", options(2, -1.0, 0)),
        ("sigma 17", options(2, 17.0, 0)),
        ("infinite sigma", options(2, f64::INFINITY, 0)),
    ] {
        assert_invalid(what, render_cpu(&scene, &good, &o));
    }

    // The GPU renderer checks the same things.
    if let Some(ctx) = common::gpu() {
        let mut renderer = GpuRenderer::new(Arc::new(ctx)).unwrap();
        assert_invalid("gpu zero width", renderer.render(&scene, &zero, &opts));
        assert_invalid("gpu too tall", renderer.render(&scene, &huge, &opts));
        assert_invalid(
            "gpu NaN rotation",
            renderer.render(&scene, &nan_rotation, &opts),
        );
        assert_invalid(
            "gpu sigma 17",
            renderer.render(&scene, &good, &options(2, 17.0, 0)),
        );
        assert_invalid(
            "gpu degenerate quad",
            renderer.render(&by_hand, &good, &opts),
        );
    }
}

/// Ground truth for a match: the current pixel, unprojected with a depth near it (3×3, so that
/// corners on a silhouette count with the surface they belong to) and projected into the
/// desired view, lands within `tolerance_px` of the desired pixel.
fn correct(
    m: &episervo::vision::frontend::Match,
    depth: &[f32],
    current: &RenderCamera,
    desired: &RenderCamera,
    tolerance_px: f64,
) -> bool {
    let (w, h) = (
        current.intrinsics.width as i64,
        current.intrinsics.height as i64,
    );
    let (cx, cy) = (m.current[0].round() as i64, m.current[1].round() as i64);
    for dy in -1..=1 {
        for dx in -1..=1 {
            let (x, y) = (cx + dx, cy + dy);
            if x < 0 || y < 0 || x >= w || y >= h {
                continue;
            }
            let d = depth[(y * w + x) as usize];
            if !d.is_finite() {
                continue;
            }
            let world = current.unproject(m.current, d as f64);
            if let Some(p) = desired.project(world) {
                if (p[0] - m.desired[0]).hypot(p[1] - m.desired[1]) <= tolerance_px {
                    return true;
                }
            }
        }
    }
    false
}

/// The front end on two renders 0.2 m and 5° apart: enough matches, nearly all correct by the
/// depth map. Once on the boxes alone (background around them) and once with a far textured
/// wall behind.
#[test]
fn texture_gives_correct_matches() {
    for backdrop in [false, true] {
        let mut scene = boxes_scene(0.03);
        if backdrop {
            scene
                .add_wall([-6.0, 7.0], [6.0, 7.0], -3.0, 2.0, 77, 0.05)
                .unwrap();
        }
        let desired = camera(320, 240, [0.0; 3], 0.0);
        let current = camera(320, 240, [0.12, 0.0, -0.16], 5.0);
        let opts = options(2, 1.0, 3);
        let img_c = render_cpu(&scene, &current, &opts).unwrap();
        let img_d = render_cpu(
            &scene,
            &desired,
            &RenderOptions {
                noise_seed: 4,
                ..opts
            },
        )
        .unwrap();
        let depth_c = render_cpu_depth(&scene, &current).unwrap();
        let mut frontend = Frontend::new(FrontendConfig::default(), Backend::Cpu).unwrap();
        let pair = frontend.match_pair(&img_c, &img_d).unwrap();
        let n = pair.matches.len();
        let good = pair
            .matches
            .iter()
            .filter(|m| correct(m, &depth_c, &current, &desired, 2.0))
            .count();
        let fraction = good as f64 / n.max(1) as f64;
        println!(
            "backdrop {backdrop}: keypoints {} / {}, matches {n}, correct {good} ({:.1} %)",
            pair.keypoints_current,
            pair.keypoints_desired,
            100.0 * fraction
        );
        assert!(n >= 150, "only {n} matches");
        assert!(fraction >= 0.9, "only {:.1} % correct", 100.0 * fraction);
    }
}

/// CPU render time of ~40 quads at 320×240, S = 2 (printed; meaningful in release builds).
#[test]
fn cpu_render_time() {
    let scene = forty_quads();
    let cam = camera(320, 240, [0.0, -0.3, -1.0], 10.0);
    let opts = RenderOptions::default();
    render_cpu(&scene, &cam, &opts).unwrap();
    let runs = 10;
    let start = Instant::now();
    for _ in 0..runs {
        render_cpu(&scene, &cam, &opts).unwrap();
    }
    let ms = start.elapsed().as_secs_f64() * 1e3 / runs as f64;
    println!(
        "CPU render, {} quads, 320x240, S=2: {ms:.2} ms ({} threads)",
        scene.quads.len(),
        rayon::current_num_threads()
    );
}
