//! Offscreen renderer benchmarks: `render_cpu` on the two mobile pixel scenes
//! (`nonholonomic_scene(1)`, 90 quads; `auto_epipolar_scene(1)`, 42 quads) at 320×240 and
//! 640×480, S = 2, in a one-thread rayon pool (what the closed pixel loop's one-thread target
//! counts) and in the default pool; and the GPU renderer (render + read-back) where an adapter
//! exists (lavapipe after `source scripts/setup.sh`).
//!
//! With `EPISERVO_RENDER_FRAMES=<file>` it benchmarks nothing and instead renders a fixed set of
//! CPU frames and depth maps (both scenes, several poses, both sizes, S = 1..=4, with and
//! without noise): it writes them to `<file>` when that does not exist, and otherwise compares
//! them with it byte for byte and fails on the first difference. Run it once before a change to
//! the renderer and once after, to show that the change leaves every pixel as it was.

use std::hint::black_box;
use std::sync::Arc;

use criterion::{criterion_group, BenchmarkId, Criterion, Throughput};
use episervo::geometry::PinholeCamera;
use episervo::gpu::GpuContext;
use episervo::render::{
    render_cpu, render_cpu_depth, GpuRenderer, RenderCamera, RenderOptions, RenderScene,
};
use episervo::sim::pixel_scenarios::{auto_epipolar_scene, nonholonomic_scene, scaled_camera};

/// (name, scene, native camera, planar poses (x, z, heading in degrees) of the goal camera
/// frame: the goal and starts the scenarios serve, and for the hall the backed-up poses its law
/// drives through).
type Case = (&'static str, RenderScene, PinholeCamera, Vec<[f64; 3]>);

fn cases() -> Vec<Case> {
    vec![
        (
            "nonholonomic",
            nonholonomic_scene(1).unwrap().render,
            PinholeCamera::new(500.0, 500.0, 319.5, 239.5, 640, 480).unwrap(),
            vec![
                [0.0, 0.0, 0.0],
                [-2.5, -4.0, 30.0],
                [3.0, -5.0, -40.0],
                [0.5, -15.0, 5.0],
                [-1.0, -25.0, -10.0],
            ],
        ),
        (
            "auto_epipolar",
            auto_epipolar_scene(1).unwrap().render,
            PinholeCamera::new(240.0, 240.0, 159.5, 119.5, 320, 240).unwrap(),
            vec![
                [0.0, 0.0, 0.0],
                [0.3, -0.6, 15.0],
                [-0.4, -1.0, -20.0],
                [0.1, 0.4, 5.0],
            ],
        ),
    ]
}

fn camera(native: &PinholeCamera, (w, h): (u32, u32), pose: [f64; 3]) -> RenderCamera {
    let k = scaled_camera(native, w, h).unwrap();
    RenderCamera::from_heading(k, [pose[0], 0.0, pose[1]], pose[2].to_radians()).unwrap()
}

const SIZES: [(u32, u32); 2] = [(320, 240), (640, 480)];

fn render_benches(c: &mut Criterion) {
    let one = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    let opts = RenderOptions::default();
    let gpu = GpuContext::from_env().ok().map(Arc::new);
    let mut renderer = gpu.map(|ctx| GpuRenderer::new(ctx).unwrap());
    for (name, scene, native, poses) in cases() {
        // A start pose, the frames the loop renders most.
        let pose = poses[1];
        for size in SIZES {
            let cam = camera(&native, size, pose);
            let id = format!("{name}/{}x{}", size.0, size.1);
            let mut group = c.benchmark_group("render_cpu");
            group.throughput(Throughput::Elements(size.0 as u64 * size.1 as u64));
            group.bench_function(BenchmarkId::new("one_thread", &id), |b| {
                b.iter(|| one.install(|| render_cpu(black_box(&scene), &cam, &opts).unwrap()))
            });
            group.bench_function(BenchmarkId::new("pool", &id), |b| {
                b.iter(|| render_cpu(black_box(&scene), &cam, &opts).unwrap())
            });
            group.finish();
            if let Some(r) = renderer.as_mut() {
                let label = r.context().adapter_label();
                let mut group = c.benchmark_group("render_gpu");
                group.throughput(Throughput::Elements(size.0 as u64 * size.1 as u64));
                group.bench_function(BenchmarkId::new(&label, &id), |b| {
                    b.iter(|| r.render(black_box(&scene), &cam, &opts).unwrap())
                });
                group.finish();
            }
        }
    }
}

/// Every frame and depth map of the check, concatenated: per frame its pixels, per depth map
/// its f32 bits (little-endian).
fn check_frames(path: &str) {
    let mut bytes = Vec::new();
    let mut labels = Vec::new();
    for (name, scene, native, poses) in cases() {
        for (p, &pose) in poses.iter().enumerate() {
            for size in SIZES {
                let cam = camera(&native, size, pose);
                for s in 1..=4u32 {
                    for (sigma, seed) in [(0.0, 0u64), (4.5, 0x5eed_0000 + s as u64)] {
                        let opts = RenderOptions {
                            supersample: s,
                            noise_sigma: sigma,
                            noise_seed: seed,
                        };
                        let frame = render_cpu(&scene, &cam, &opts).unwrap();
                        let label =
                            format!("{name} pose {p} {}x{} S={s} sigma={sigma}", size.0, size.1);
                        labels.push((label, bytes.len(), frame.as_raw().len()));
                        bytes.extend_from_slice(frame.as_raw());
                    }
                }
                let depth = render_cpu_depth(&scene, &cam).unwrap();
                let label = format!("{name} pose {p} {}x{} depth", size.0, size.1);
                labels.push((label, bytes.len(), depth.len() * 4));
                bytes.extend(depth.iter().flat_map(|d| d.to_bits().to_le_bytes()));
            }
        }
    }
    match std::fs::read(path) {
        Err(_) => {
            std::fs::write(path, &bytes).unwrap();
            println!(
                "wrote {} frames ({} bytes) to {path}",
                labels.len(),
                bytes.len()
            );
        }
        Ok(old) => {
            assert_eq!(old.len(), bytes.len(), "the check's size changed");
            for (label, start, len) in &labels {
                let (a, b) = (&old[*start..start + len], &bytes[*start..start + len]);
                if let Some(i) = (0..*len).find(|&i| a[i] != b[i]) {
                    panic!(
                        "{label}: first difference at byte {i}: {} then {}",
                        a[i], b[i]
                    );
                }
            }
            println!("all {} frames equal those in {path}", labels.len());
        }
    }
}

criterion_group!(benches, render_benches);

fn main() {
    if let Ok(path) = std::env::var("EPISERVO_RENDER_FRAMES") {
        check_frames(&path);
        return;
    }
    benches();
    Criterion::default().configure_from_args().final_summary();
}
