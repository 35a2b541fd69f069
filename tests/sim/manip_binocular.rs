//! Acceptance of the binocular eye-to-hand law (issue 5, paper 002) on the simulator.

use episervo::control::binocular::{epipolar_distance_px, BinocularStatus};
use episervo::sim::binocular_run::{
    estimate_pair_fundamental, run_binocular, BinocularScenario, CameraEvent,
};
use episervo::sim::stereo_rig::{default_rig, ModelError};

const STARTS: u64 = 20;

fn check_runs(model_error: ModelError, label: &str) {
    let mut worst_error: f64 = 0.0;
    let mut rates = Vec::new();
    for seed in 1..=STARTS {
        let scenario = BinocularScenario {
            seed,
            model_error,
            ..BinocularScenario::default()
        };
        let run = run_binocular(&scenario).unwrap();
        let s = &run.summary;
        assert!(
            s.final_position_error_m <= 1e-4,
            "{label} seed {seed}: final error {:.3e} m",
            s.final_position_error_m
        );
        assert!(
            s.convergence_rate_per_s > 0.5 && s.convergence_fit_r2 > 0.98,
            "{label} seed {seed}: rate {} /s, R² {}",
            s.convergence_rate_per_s,
            s.convergence_fit_r2
        );
        for step in &run.steps {
            assert!(
                step.speed_m_s <= s.speed_limit_m_s * (1.0 + 1e-9),
                "{label} seed {seed}: ‖u‖ {}",
                step.speed_m_s
            );
        }
        assert_eq!(
            s.refused_steps, 0,
            "{label} seed {seed}: refused a good detection"
        );
        worst_error = worst_error.max(s.final_position_error_m);
        rates.push(s.convergence_rate_per_s);
    }
    let min = rates.iter().cloned().fold(f64::INFINITY, f64::min);
    let max = rates.iter().cloned().fold(0.0, f64::max);
    println!(
        "{label}: {STARTS} starts, worst final error {:.2e} m, fitted rate {:.3}..{:.3} /s",
        worst_error, min, max
    );
}

#[test]
fn exact_calibration_converges_from_20_starts() {
    check_runs(ModelError::exact(), "exact");
}

#[test]
fn approximate_model_converges_to_the_same_precision() {
    check_runs(
        ModelError::approximate(),
        "approximate (f ±10 %, 3°, baseline +5 %)",
    );
}

#[test]
fn estimated_fundamental_matches_the_pair() {
    let rig = default_rig().unwrap();
    let (f, used) = estimate_pair_fundamental(&rig, 80, 0.05, 3).unwrap();
    // About 15 % of the scene matches are wrong: RANSAC keeps the rest.
    assert!((45..=68).contains(&used), "{used} inliers");
    let p = nalgebra::Point3::new(0.1, -0.1, 0.2);
    let a = rig.cameras[0].project(&p).unwrap();
    let b = rig.cameras[1].project(&p).unwrap();
    assert!(epipolar_distance_px(&f, a, b) < 0.2);
}

#[test]
fn losing_the_end_effector_in_one_camera_stops_the_robot() {
    let scenario = BinocularScenario {
        seed: 4,
        occlusion: Some(CameraEvent {
            camera: 1,
            from_s: 0.5,
            to_s: 1.5,
        }),
        ..BinocularScenario::default()
    };
    let run = run_binocular(&scenario).unwrap();
    let hidden: Vec<_> = run
        .steps
        .iter()
        .filter(|s| s.t_s >= 0.5 && s.t_s < 1.5)
        .collect();
    assert!(!hidden.is_empty());
    for w in hidden.windows(2) {
        assert_eq!(w[0].status, BinocularStatus::EndEffectorLost);
        assert_eq!(w[0].speed_m_s, 0.0);
        assert_eq!(
            w[0].position_m, w[1].position_m,
            "moved while the end effector was lost"
        );
    }
    assert!(run.summary.stopped_steps >= hidden.len());
    // Once it is seen again, it finishes the task.
    assert!(run.summary.final_position_error_m <= 1e-4);
}

#[test]
fn inconsistent_detection_is_refused() {
    let scenario = BinocularScenario {
        seed: 5,
        wrong_detection: Some(CameraEvent {
            camera: 0,
            from_s: 0.2,
            to_s: 0.6,
        }),
        ..BinocularScenario::default()
    };
    let run = run_binocular(&scenario).unwrap();
    for s in run.steps.iter().filter(|s| s.t_s >= 0.2 && s.t_s < 0.6) {
        assert_eq!(s.status, BinocularStatus::InconsistentDetections);
        assert_eq!(s.speed_m_s, 0.0);
        assert!(s.epipolar_distance_px > 2.0);
    }
    assert!(run.summary.final_position_error_m <= 1e-4);
}

#[test]
fn target_features_out_of_view_is_an_error() {
    let scenario = BinocularScenario {
        table_centre: [3.0, 0.0, 0.0],
        ..BinocularScenario::default()
    };
    let err = run_binocular(&scenario).unwrap_err().to_string();
    assert!(err.contains("not visible"), "{err}");
}

/// Two cameras at one optical centre: the model refuses the pair, and the scene points give
/// the estimator no epipolar geometry (a rotation), which is reported, not returned as F.
#[test]
fn zero_baseline_pair_is_an_error() {
    use episervo::control::binocular::{PosedCamera, StereoModel};
    use episervo::geometry::PinholeCamera;
    use episervo::Error;
    use nalgebra::{Point3, Vector3};
    let k = PinholeCamera::new(800.0, 800.0, 319.5, 239.5, 640, 480).unwrap();
    let eye = Point3::new(0.0, -1.4, 1.0);
    let a = PosedCamera::looking_at(k, eye, Point3::new(-0.1, 0.0, 0.1), Vector3::z()).unwrap();
    let b = PosedCamera::looking_at(k, eye, Point3::new(0.15, 0.0, 0.2), Vector3::z()).unwrap();
    match StereoModel::new([a, b]) {
        Err(Error::Degenerate(m)) => assert!(m.contains("baseline"), "{m}"),
        other => panic!("expected a degenerate pair, got {other:?}"),
    }
    let mut first = Vec::new();
    let mut second = Vec::new();
    for i in 0..60 {
        let p = Point3::new(
            -0.4 + 0.013 * i as f64,
            -0.3 + 0.01 * (i % 7) as f64 * 9.0,
            0.05 * (i % 5) as f64,
        );
        if let (Some(x), Some(y)) = (a.observe(&p), b.observe(&p)) {
            first.push(x);
            second.push(y);
        }
    }
    assert!(first.len() > 30);
    match episervo::sim::pair_fundamental::estimate(&first, &second, 1) {
        Err(Error::Degenerate(m)) => assert!(m.contains("baseline"), "{m}"),
        other => panic!("expected a degenerate verdict, got {other:?}"),
    }
}

/// The epipolar guard follows the detection noise (5σ, at least the 2 px gain): at 1 px noise
/// the fitted convergence rate stays within 10 % of the noise-free one (a fixed 2 px guard
/// refused 97 of 600 steps there and slowed the rate by 12 %), and a wrong detection 30 px off
/// is still refused at that noise.
#[test]
fn the_guard_follows_the_detection_noise() {
    for seed in 1..=5 {
        let rate = |noise_px: f64| {
            let scenario = BinocularScenario {
                seed,
                noise_px,
                ..BinocularScenario::default()
            };
            let run = run_binocular(&scenario).unwrap();
            (
                run.summary.convergence_rate_per_s,
                run.summary.refused_steps,
            )
        };
        let (clean, _) = rate(0.05);
        let (noisy, refused) = rate(1.0);
        assert!(
            (noisy - clean).abs() <= 0.1 * clean,
            "seed {seed}: rate {noisy:.3}/s at 1 px against {clean:.3}/s clean ({refused} refused)"
        );
    }
    let scenario = BinocularScenario {
        seed: 5,
        noise_px: 1.0,
        wrong_detection: Some(CameraEvent {
            camera: 1,
            from_s: 0.2,
            to_s: 0.6,
        }),
        ..BinocularScenario::default()
    };
    let run = run_binocular(&scenario).unwrap();
    for s in run.steps.iter().filter(|s| s.t_s >= 0.2 && s.t_s < 0.6) {
        assert_eq!(s.status, BinocularStatus::InconsistentDetections);
    }
}
