//! Degenerate scenes (issue 3): dominant plane (COLMAP style), fully planar, pure rotation, no
//! motion; and determinism (bit-identical output over repeated runs).

use episervo::geometry::epipole::direction_angle;
use episervo::geometry::synthetic::{named_motions, Motion, SceneSpec, Structure};
use episervo::geometry::{estimate_fundamental, Degeneracy, RansacConfig};
use nalgebra::Vector3;

/// A background wall 8 m away (tilted), and the points off it in the foreground, 2 to 4 m:
/// as in a room with a few objects before a wall, the off-plane points carry clear parallax.
fn plane_spec(motion: Motion, n: usize, on_plane: usize, noise: f64, seed: u64) -> SceneSpec {
    let mut spec = SceneSpec::new(motion, n, 0.0, seed);
    spec.noise_px = noise;
    spec.structure = Structure::DominantPlane {
        normal: Vector3::new(0.0, -0.3, 1.0).normalize(),
        distance_m: 8.0,
        on_plane,
        near_m: 2.0,
        far_m: 4.0,
    };
    spec
}

#[test]
fn dominant_plane_190_of_200_recovers_f_in_38_of_40_seeds() {
    let motion = Motion::general(
        Vector3::new(0.2, 1.0, 0.1),
        0.1,
        Vector3::new(0.4, 0.05, -0.2),
    );
    let mut ok = 0;
    let mut worst = 0.0f64;
    for seed in 0..40 {
        let s = plane_spec(motion, 200, 190, 0.1, seed).generate();
        let mut config = RansacConfig::default();
        config.seed = seed;
        let fit = estimate_fundamental(&s.current, &s.desired, &config).unwrap();
        let k_inv = s.spec.camera.k_inv();
        let err = match (fit.degeneracy, fit.epipole_current, fit.epipole_desired) {
            (Degeneracy::None, Some(ec), Some(ed)) => {
                direction_angle(&k_inv, &ec, &s.epipole_current)
                    .max(direction_angle(&k_inv, &ed, &s.epipole_desired))
                    .to_degrees()
            }
            _ => f64::INFINITY,
        };
        if err <= 1.0 {
            ok += 1;
        }
        worst = worst.max(if err.is_finite() { err } else { 0.0 });
    }
    println!(
        "dominant plane: F recovered (epipole error ≤ 1°) in {ok}/40, worst finite {worst:.3}°"
    );
    assert!(ok >= 38, "recovered in {ok}/40");
}

#[test]
fn dominant_plane_without_degensac_is_worse_or_equal() {
    // The plane test is what recovers F: without it, fewer seeds succeed (documents why).
    let motion = Motion::general(
        Vector3::new(0.2, 1.0, 0.1),
        0.1,
        Vector3::new(0.4, 0.05, -0.2),
    );
    let count = |degensac: bool| {
        (0..10)
            .filter(|&seed| {
                let s = plane_spec(motion, 200, 190, 0.1, seed).generate();
                let mut config = RansacConfig::default();
                config.seed = seed;
                config.degensac = degensac;
                let fit = estimate_fundamental(&s.current, &s.desired, &config).unwrap();
                fit.epipole_desired.is_some_and(|ed| {
                    direction_angle(&s.spec.camera.k_inv(), &ed, &s.epipole_desired).to_degrees()
                        <= 1.0
                })
            })
            .count()
    };
    let (with, without) = (count(true), count(false));
    println!("dominant plane, 10 seeds: with DEGENSAC {with}, without {without}");
    assert!(with >= without);
}

#[test]
fn fully_planar_scene_is_reported_planar() {
    // Forward motion towards a tilted plane, with outliers.
    let motion = Motion::planar(0.05, 0.2, -0.8);
    for seed in 0..5 {
        let mut spec = plane_spec(motion, 300, 300, 0.5, seed);
        spec.outlier_ratio = 0.2;
        let s = spec.generate();
        let mut config = RansacConfig::default();
        config.seed = seed;
        let fit = estimate_fundamental(&s.current, &s.desired, &config).unwrap();
        assert_eq!(fit.degeneracy, Degeneracy::PlanarScene, "seed {seed}");
        assert!(fit.epipole_current.is_none() && fit.epipole_desired.is_none());
        assert!(fit.homography.is_some());
        // Also with the camera known (the exact rotation test).
        config.camera = Some(s.spec.camera);
        let fit = estimate_fundamental(&s.current, &s.desired, &config).unwrap();
        assert_eq!(
            fit.degeneracy,
            Degeneracy::PlanarScene,
            "seed {seed}, K known"
        );
    }
}

#[test]
fn pure_rotation_is_reported_and_has_no_epipoles() {
    for (seed, axis) in [
        (0u64, Vector3::y()),
        (1, Vector3::new(0.3, 1.0, 0.2)),
        (2, Vector3::x()),
    ] {
        let motion = Motion::general(axis, 0.12, Vector3::zeros());
        let s = SceneSpec::new(motion, 500, 0.3, seed).generate();
        let mut config = RansacConfig::default();
        config.seed = seed;
        let fit = estimate_fundamental(&s.current, &s.desired, &config).unwrap();
        assert_eq!(fit.degeneracy, Degeneracy::PureRotation, "seed {seed}");
        assert!(fit.epipole_current.is_none() && fit.epipole_desired.is_none());
        config.camera = Some(s.spec.camera);
        let fit = estimate_fundamental(&s.current, &s.desired, &config).unwrap();
        assert_eq!(
            fit.degeneracy,
            Degeneracy::PureRotation,
            "seed {seed}, K known"
        );
    }
}

#[test]
fn no_motion_is_zero_baseline() {
    // Identical images (a robot at its goal in a noiseless renderer).
    let s = SceneSpec::new(named_motions()[0].1, 200, 0.0, 4).generate();
    let fit = estimate_fundamental(&s.current, &s.current, &RansacConfig::default()).unwrap();
    assert_eq!(fit.degeneracy, Degeneracy::PureRotation);
    assert!(fit.epipole_current.is_none());
    assert!(fit.matrix.iter().all(|v| v.is_finite()));
    // With noise on top.
    let mut spec = SceneSpec::new(Motion::planar(0.0, 0.0, 0.0), 200, 0.1, 4);
    spec.noise_px = 0.3;
    let s = spec.generate();
    let fit = estimate_fundamental(&s.current, &s.desired, &RansacConfig::default()).unwrap();
    assert_eq!(fit.degeneracy, Degeneracy::PureRotation);
}

#[test]
fn same_input_and_seed_give_bit_identical_output_20_times() {
    let s = SceneSpec::new(named_motions()[3].1, 1000, 0.3, 8).generate();
    let mut config = RansacConfig::default();
    config.seed = 42;
    let first = estimate_fundamental(&s.current, &s.desired, &config).unwrap();
    for _ in 0..19 {
        let again = estimate_fundamental(&s.current, &s.desired, &config).unwrap();
        assert_eq!(again.matrix, first.matrix);
        assert_eq!(again.epipole_current, first.epipole_current);
        assert_eq!(again.epipole_desired, first.epipole_desired);
        assert_eq!(again.inliers, first.inliers);
        assert_eq!(again.cost, first.cost);
        assert_eq!(again.iterations, first.iterations);
        assert_eq!(again.degeneracy, first.degeneracy);
    }
    // A different thread pool size cannot change it either (hypotheses are independent).
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    let single = pool.install(|| estimate_fundamental(&s.current, &s.desired, &config).unwrap());
    assert_eq!(single.matrix, first.matrix);
    assert_eq!(single.inliers, first.inliers);
    // A different seed draws different samples (but finds an equally good model).
    config.seed = 43;
    let other = estimate_fundamental(&s.current, &s.desired, &config).unwrap();
    assert!((other.num_inliers as i64 - first.num_inliers as i64).abs() < 20);
}

/// A scorer that scores everything and applies the early-rejection test afterwards from the
/// per-block inlier counts (like the GPU one): no early stop of any kind.
struct FullScorer(episervo::geometry::CpuScorer);

impl episervo::geometry::HypothesisScorer for FullScorer {
    fn set_correspondences(
        &mut self,
        prepared: &episervo::geometry::PreparedCorrespondences,
    ) -> episervo::Result<()> {
        self.0.set_correspondences(prepared)
    }
    fn score(
        &mut self,
        kind: episervo::geometry::ModelKind,
        models: &[[f32; 9]],
        threshold_px: f64,
    ) -> episervo::Result<Vec<episervo::geometry::HypothesisScore>> {
        self.0.score(kind, models, threshold_px)
    }
    fn score_selecting(
        &mut self,
        kind: episervo::geometry::ModelKind,
        models: &[[f32; 9]],
        threshold_px: f64,
        _bound: u64,
        rejection: &episervo::geometry::scorer::EarlyRejection,
    ) -> episervo::Result<Vec<episervo::geometry::HypothesisScore>> {
        let (scores, counts) = self.0.score_with_block_counts(kind, models, threshold_px)?;
        Ok(rejection.apply_all(scores, &counts))
    }
    fn name(&self) -> &'static str {
        "full"
    }
}

#[test]
fn early_stopping_scorer_selects_exactly_what_a_full_scorer_selects() {
    use episervo::geometry::{estimate, CpuScorer, ModelKind};
    for (k, (_, motion)) in named_motions().into_iter().enumerate() {
        let s = SceneSpec::new(motion, 800, 0.4, 20 + k as u64).generate();
        let mut config = RansacConfig::default();
        config.seed = k as u64;
        for kind in [ModelKind::Fundamental, ModelKind::Homography] {
            let a = estimate(kind, &s.current, &s.desired, &config, &mut CpuScorer::new()).unwrap();
            let b = estimate(
                kind,
                &s.current,
                &s.desired,
                &config,
                &mut FullScorer(CpuScorer::new()),
            )
            .unwrap();
            assert_eq!(a.matrix, b.matrix, "{kind:?} {k}");
            assert_eq!(a.inliers, b.inliers);
            assert_eq!(a.cost, b.cost);
            assert_eq!(a.iterations, b.iterations);
            assert_eq!(a.degeneracy, b.degeneracy);
        }
    }
}

/// Issue 11: a fronto-parallel plane seen across a large sideways translation gives an image
/// translation homography, whose eigenvalues are all 1 like a rotation's; it is a planar scene
/// (F undetermined), not a zero baseline. The structural test (H − I of rank 1, not 2) tells
/// them apart without K; rotations about every axis are still recognised.
#[test]
fn sideways_translation_over_a_fronto_parallel_plane_is_planar_not_rotation() {
    for (seed, tx) in [(0u64, 0.6), (1, -1.0), (2, 0.3)] {
        let mut spec = SceneSpec::new(Motion::planar(0.0, tx, 0.0), 300, 0.1, seed);
        spec.noise_px = 0.5;
        spec.structure = Structure::DominantPlane {
            normal: Vector3::z(),
            distance_m: 5.0,
            on_plane: 300,
            near_m: 2.0,
            far_m: 4.0,
        };
        let s = spec.generate();
        let mut config = RansacConfig::default();
        config.seed = seed;
        let fit = estimate_fundamental(&s.current, &s.desired, &config).unwrap();
        assert_eq!(
            fit.degeneracy,
            Degeneracy::PlanarScene,
            "seed {seed}, tx {tx}"
        );
        assert!(fit.epipole_current.is_none());
    }
}

/// Issue 14 / 11: a chessboard-like grid on a board tilted about the baseline, seen by a
/// rectified stereo rig (translation along x only): every eigenvalue of the homography is 1
/// and H − I has rank 2 (not 1) in pixels, yet it is a plane across a translation. The
/// verdict is planar, with or without outliers, and a pure pan of the same rig is still a
/// rotation.
#[test]
fn chessboard_seen_by_a_stereo_rig_is_planar_and_a_pan_is_rotation() {
    use episervo::geometry::rng::CounterRng;
    use episervo::geometry::synthetic::default_camera;
    use nalgebra::Rotation3;
    let cam = default_camera();
    let board = Rotation3::from_axis_angle(&Vector3::x_axis(), 0.4);
    let pair = |rotation: Rotation3<f64>, t: Vector3<f64>, outliers: f64, seed: u64| {
        let mut rng = CounterRng::new(seed, 77);
        let (mut c, mut d) = (Vec::new(), Vec::new());
        for r in 0..15 {
            for k in 0..20 {
                let grid = Vector3::new(-1.2 + 0.12 * k as f64 + 0.06, -0.9 + 0.12 * r as f64, 0.0);
                let p = board * grid + Vector3::new(0.0, 0.0, 3.0);
                let q = rotation * p + t;
                let pc = cam.project([p.x, p.y, p.z]).unwrap();
                let pd = cam.project([q.x, q.y, q.z]).unwrap();
                c.push([pc[0] + 0.3 * rng.normal(), pc[1] + 0.3 * rng.normal()]);
                if rng.unit_f64() < outliers {
                    d.push([rng.unit_f64() * 640.0, rng.unit_f64() * 480.0]);
                } else {
                    d.push([pd[0] + 0.3 * rng.normal(), pd[1] + 0.3 * rng.normal()]);
                }
            }
        }
        (c, d)
    };
    for seed in 0..5 {
        for outliers in [0.0, 0.2] {
            let (c, d) = pair(
                Rotation3::identity(),
                Vector3::new(0.12, 0.0, 0.0),
                outliers,
                seed,
            );
            let mut config = RansacConfig::default();
            config.seed = seed;
            let fit = estimate_fundamental(&c, &d, &config).unwrap();
            assert_eq!(
                fit.degeneracy,
                Degeneracy::PlanarScene,
                "seed {seed}, {outliers}"
            );
            let pan = Rotation3::from_axis_angle(&Vector3::y_axis(), 0.1);
            let (c, d) = pair(pan, Vector3::zeros(), outliers, seed);
            let fit = estimate_fundamental(&c, &d, &config).unwrap();
            assert_eq!(
                fit.degeneracy,
                Degeneracy::PureRotation,
                "seed {seed}, {outliers}, pan"
            );
        }
    }
}
