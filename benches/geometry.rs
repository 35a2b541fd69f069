//! Two-view geometry benchmarks: scorer throughput (hypothesis × correspondence evaluations per
//! second) and whole RANSAC fits at 100/1000/5000 points × 10/30/50 % outliers, on the
//! synthetic "general" motion (0.5 px noise). `fit_single_thread` runs the same fits in a
//! one-thread rayon pool, the like-for-like comparison with OpenCV's single-threaded USAC;
//! `fit_essential_single_thread` the 5-point E fits on the same cases.

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use episervo::geometry::synthetic::{named_motions, SceneSpec, SyntheticPair};
use episervo::geometry::{
    estimate_fundamental, CpuScorer, HypothesisScorer, ModelKind, PreparedCorrespondences,
    RansacConfig,
};

fn case(n: usize, outliers: f64) -> SyntheticPair {
    let general = named_motions()[3].1;
    SceneSpec::new(general, n, outliers, 7).generate()
}

fn scorer_throughput(c: &mut Criterion) {
    let mut group = c.benchmark_group("scorer_cpu");
    let s = case(4096, 0.3);
    let prepared = PreparedCorrespondences::new(&s.current, &s.desired).unwrap();
    let mut scorer = CpuScorer::new();
    scorer.set_correspondences(&prepared).unwrap();
    let f = prepared.centred_model(ModelKind::Fundamental, &s.f_true);
    for hyps in [256usize, 1024] {
        let models = vec![f; hyps];
        group.throughput(Throughput::Elements((hyps * prepared.len()) as u64));
        group.bench_with_input(BenchmarkId::new("fundamental", hyps), &models, |b, m| {
            b.iter(|| scorer.score(ModelKind::Fundamental, m, 1.0).unwrap())
        });
    }
    let one = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    let models = vec![f; 256];
    group.throughput(Throughput::Elements((256 * prepared.len()) as u64));
    group.bench_function("fundamental_single_thread/256", |b| {
        b.iter(|| one.install(|| scorer.score(ModelKind::Fundamental, &models, 1.0).unwrap()))
    });
    group.finish();
}

fn whole_fits(c: &mut Criterion) {
    let mut group = c.benchmark_group("fit_fundamental");
    group.sample_size(20);
    let config = RansacConfig::default();
    for n in [100usize, 1000, 5000] {
        for out in [0.1, 0.3, 0.5] {
            let s = case(n, out);
            let id = format!("{n}pts_{:02}pct", (out * 100.0) as u32);
            group.bench_function(BenchmarkId::new("multi_thread", &id), |b| {
                b.iter(|| estimate_fundamental(&s.current, &s.desired, &config).unwrap())
            });
        }
    }
    group.finish();
    let mut group = c.benchmark_group("fit_single_thread");
    group.sample_size(20);
    let one = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    for (n, out) in [
        (100usize, 0.3),
        (1000, 0.1),
        (1000, 0.3),
        (1000, 0.5),
        (5000, 0.3),
    ] {
        let s = case(n, out);
        let id = format!("{n}pts_{:02}pct", (out * 100.0) as u32);
        group.bench_function(&id, |b| {
            b.iter(|| {
                one.install(|| estimate_fundamental(&s.current, &s.desired, &config).unwrap())
            })
        });
    }
    group.finish();
}

/// Planar scenes next to general ones with as many correspondences and outliers, one thread
/// (issue 14: the DEGENSAC / plane-and-parallax path at most 2× the general path). The plane is
/// the degeneracy tests' (a wall 8 m away, tilted, seen while driving forward and turning);
/// every inlier lies on it, so the verdict is `planar_scene`.
fn planar_fits(c: &mut Criterion) {
    use episervo::geometry::synthetic::{Motion, Structure};
    use nalgebra::Vector3;
    let mut group = c.benchmark_group("fit_planar_single_thread");
    group.sample_size(20);
    let one = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    let config = RansacConfig::default();
    let motion = Motion::planar(0.05, 0.2, -0.8);
    for (n, out) in [(300usize, 0.2), (1000, 0.2), (1000, 0.5)] {
        let id = format!("{n}pts_{:02}pct", (out * 100.0) as u32);
        let general = SceneSpec::new(motion, n, out, 7).generate();
        let mut spec = SceneSpec::new(motion, n, out, 7);
        spec.structure = Structure::DominantPlane {
            normal: Vector3::new(0.0, -0.3, 1.0).normalize(),
            distance_m: 8.0,
            on_plane: n,
            near_m: 2.0,
            far_m: 4.0,
        };
        let planar = spec.generate();
        for (name, s) in [("general", &general), ("planar", &planar)] {
            group.bench_function(BenchmarkId::new(name, &id), |b| {
                b.iter(|| {
                    one.install(|| estimate_fundamental(&s.current, &s.desired, &config).unwrap())
                })
            });
        }
    }
    group.finish();
}

/// The essential matrix (5-point RANSAC, `estimate_essential`) on the same synthetic cases, one
/// thread: the like-for-like comparison with OpenCV's single-threaded `findEssentialMat`
/// (USAC_MAGSAC) in `scripts/peers/essential.py`, which times it on the exported cases.
fn essential_fits(c: &mut Criterion) {
    use episervo::geometry::{estimate_essential, CalibratedCamera};
    let mut group = c.benchmark_group("fit_essential_single_thread");
    group.sample_size(10);
    let one = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    let config = RansacConfig::default();
    for n in [100usize, 1000, 5000] {
        for out in [0.1, 0.3, 0.5] {
            let s = case(n, out);
            let cam = CalibratedCamera::pinhole(s.spec.camera);
            let id = format!("{n}pts_{:02}pct", (out * 100.0) as u32);
            group.bench_function(&id, |b| {
                b.iter(|| {
                    one.install(|| {
                        estimate_essential(
                            &s.current,
                            &s.desired,
                            &cam,
                            &cam,
                            &config,
                            &mut CpuScorer::new(),
                        )
                        .unwrap()
                    })
                })
            });
        }
    }
    group.finish();
}

criterion_group!(
    benches,
    scorer_throughput,
    whole_fits,
    planar_fits,
    essential_fits
);
criterion_main!(benches);
