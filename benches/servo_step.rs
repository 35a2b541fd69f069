//! One servo step of the closed pixel loop (issue 9): render the current view, run the front
//! end on it against the cached goal features, estimate F, step the law. Cases: the two mobile
//! pixel scenes (`auto-epipolar` and `nonholonomic-epipole`, seed 1, from their default starts)
//! at 320×240 and 640×480, with the pipeline pixel mode uses (`pixel_scenarios::pipeline`).
//!
//! - `servo_step/cpu_one_thread`: render + step on the CPU backend in a one-thread rayon pool
//!   (the loop's steps-per-second target counts one thread);
//! - `servo_step_prerendered/cpu_one_thread`: the step alone on a frame rendered beforehand,
//!   the like-for-like figure beside OpenCV's ORB + BF + USAC_MAGSAC on the same frame
//!   (`scripts/peers/opencv_servo_step.py`);
//! - `servo_step/<adapter>`: the GPU backend, the frame rendered into the front end's
//!   submission (one submission and one wait per step), where an adapter exists.
//!
//! With `EPISERVO_SERVO_FRAMES=<dir>` it benchmarks nothing and writes each case's goal and
//! current frame as `<case>_<w>x<h>_goal.png` / `_current.png` for the OpenCV peer.

use std::hint::black_box;
use std::path::Path;

use criterion::{criterion_group, BenchmarkId, Criterion};
use episervo::control::auto_epipolar::{AutoEpipolar, AutoEpipolarGains};
use episervo::control::nonholonomic_epipole::NonholonomicEpipole;
use episervo::control::Controller;
use episervo::geometry::PinholeCamera;
use episervo::pipeline::{GeometryModel, ServoPipeline};
use episervo::render::{render_cpu, GpuRenderer, RenderOptions, RenderScene};
use episervo::sim::pixel_loop::planar_render_camera;
use episervo::sim::pixel_scenarios::{
    auto_epipolar_scene, nonholonomic_pixel_gains, nonholonomic_scene, pipeline, scaled_camera,
    PixelOptions,
};
use episervo::sim::pose::PlanarPose;
use episervo::sim::scenario::{
    auto_epipolar_setup, auto_epipolar_trial_start, nonholonomic_epipole_setup,
};
use episervo::vision::frontend::Backend;

const SEED: u64 = 1;
const SIZES: [(u32, u32); 2] = [(320, 240), (640, 480)];
const DT_S: f64 = 0.1;

/// A mobile pixel scenario: its scene, native camera, default start and a law maker.
struct Case {
    name: &'static str,
    scene: RenderScene,
    native: PinholeCamera,
    start: PlanarPose,
    law: fn(&PinholeCamera) -> Box<dyn Controller + Send>,
}

fn cases() -> Vec<Case> {
    let (auto_native, _) = auto_epipolar_setup(SEED).unwrap();
    let (nh_native, _, nh_start) = nonholonomic_epipole_setup(SEED).unwrap();
    vec![
        Case {
            name: "auto_epipolar",
            scene: auto_epipolar_scene(SEED).unwrap().render,
            native: auto_native,
            start: auto_epipolar_trial_start(30.0),
            law: |_| Box::new(AutoEpipolar::new(AutoEpipolarGains::default()).unwrap()),
        },
        Case {
            name: "nonholonomic",
            scene: nonholonomic_scene(SEED).unwrap().render,
            native: nh_native,
            start: nh_start,
            law: |camera| {
                Box::new(
                    NonholonomicEpipole::new(nonholonomic_pixel_gains(), *camera, SEED).unwrap(),
                )
            },
        },
    ]
}

/// The case's pipeline on `backend` with the goal frame set, and the current frame (CPU render).
fn prepared(
    case: &Case,
    size: (u32, u32),
    backend: Backend,
) -> Option<(ServoPipeline, PinholeCamera, image::GrayImage)> {
    let camera = scaled_camera(&case.native, size.0, size.1).unwrap();
    let pixel = PixelOptions {
        backend,
        width: size.0,
        height: size.1,
        ..PixelOptions::default()
    };
    let mut servo = pipeline(
        &pixel,
        GeometryModel::Fundamental,
        SEED,
        0.0,
        (case.law)(&camera),
    )
    .ok()?;
    let options = RenderOptions::default();
    let render = |pose: &PlanarPose| {
        render_cpu(
            &case.scene,
            &planar_render_camera(&camera, pose).unwrap(),
            &options,
        )
        .unwrap()
    };
    servo.set_goal(&render(&PlanarPose::default())).unwrap();
    Some((servo, camera, render(&case.start)))
}

fn one_thread() -> rayon::ThreadPool {
    rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap()
}

fn servo_benches(c: &mut Criterion) {
    let pool = one_thread();
    let options = RenderOptions::default();
    for case in cases() {
        for size in SIZES {
            let id = format!("{}/{}x{}", case.name, size.0, size.1);
            let (mut servo, camera, current) = prepared(&case, size, Backend::Cpu).unwrap();
            let view = planar_render_camera(&camera, &case.start).unwrap();
            let mut group = c.benchmark_group("servo_step");
            group.sample_size(20);
            group.bench_function(BenchmarkId::new("cpu_one_thread", &id), |b| {
                b.iter(|| {
                    pool.install(|| {
                        let frame = render_cpu(black_box(&case.scene), &view, &options).unwrap();
                        servo.step(&frame, DT_S).unwrap()
                    })
                })
            });
            group.finish();
            let mut group = c.benchmark_group("servo_step_prerendered");
            group.sample_size(20);
            group.bench_function(BenchmarkId::new("cpu_one_thread", &id), |b| {
                b.iter(|| pool.install(|| servo.step(black_box(&current), DT_S).unwrap()))
            });
            group.finish();
            let Some((mut servo, _, _)) = prepared(&case, size, Backend::Gpu) else {
                continue;
            };
            let ctx = servo.gpu_context().expect("GPU backend has a context");
            let label = ctx.adapter_label();
            let mut renderer = GpuRenderer::new(ctx).unwrap();
            let mut group = c.benchmark_group("servo_step");
            group.sample_size(10);
            group.bench_function(BenchmarkId::new(&label, &id), |b| {
                b.iter(|| {
                    let mut encode = |_: &episervo::gpu::GpuContext,
                                      encoder: &mut wgpu::CommandEncoder,
                                      target: &wgpu::Buffer| {
                        renderer.encode(encoder, &case.scene, &view, &options, target)
                    };
                    servo
                        .step_encoded(size.0, size.1, &mut encode, DT_S)
                        .unwrap()
                })
            });
            group.finish();
        }
    }
}

/// Writes every case's goal and current frame for the OpenCV peer.
fn write_frames(dir: &Path) {
    std::fs::create_dir_all(dir).unwrap();
    let options = RenderOptions::default();
    for case in cases() {
        for (w, h) in SIZES {
            let camera = scaled_camera(&case.native, w, h).unwrap();
            for (which, pose) in [("goal", PlanarPose::default()), ("current", case.start)] {
                let view = planar_render_camera(&camera, &pose).unwrap();
                let frame = render_cpu(&case.scene, &view, &options).unwrap();
                let path = dir.join(format!("{}_{w}x{h}_{which}.png", case.name));
                frame.save(&path).unwrap();
            }
        }
    }
    println!("wrote the servo-step frames to {}", dir.display());
}

criterion_group!(benches, servo_benches);

fn main() {
    if let Ok(dir) = std::env::var("EPISERVO_SERVO_FRAMES") {
        write_frames(Path::new(&dir));
        return;
    }
    benches();
    Criterion::default().configure_from_args().final_summary();
}
