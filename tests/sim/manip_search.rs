//! Acceptance of the epipolar-line search (issue 5, paper 003) on the simulator.

use episervo::sim::clutter::ClutterConfig;
use episervo::sim::search_run::{run_search, SearchScenario};
use episervo::Error;

const RUNS: u64 = 20;

/// Runs 20 seeds; checks that every run starts with the object out of the mobile camera's view
/// (the case paper 003 is for) and respects the primary-task bound, and returns how many found
/// the depth within one bin.
fn campaign(object_speed_m_s: f64, label: &str) -> usize {
    let mut within = 0;
    let mut worst_error: f64 = 0.0;
    let mut worst_primary: f64 = 0.0;
    let mut views = Vec::new();
    let mut min_angle = f64::INFINITY;
    for seed in 1..=RUNS {
        let scenario = SearchScenario {
            seed,
            object_speed_m_s,
            ..SearchScenario::default()
        };
        let run = run_search(&scenario).unwrap();
        let s = &run.summary;
        assert!(
            !s.object_in_view_at_start,
            "{label} seed {seed}: the object is in view at the start"
        );
        min_angle = min_angle.min(s.start_object_angle_deg);
        assert!(s.converged, "{label} seed {seed}: no decision");
        assert!(
            s.primary_error_max_during_secondary < s.primary_threshold,
            "{label} seed {seed}: primary error {} during the scan exceeds {}",
            s.primary_error_max_during_secondary,
            s.primary_threshold
        );
        // The centring decays exponentially at about λ₁ (= 1 /s).
        assert!(
            s.primary_rate_per_s > 0.8 && s.primary_fit_r2 > 0.99,
            "{label} seed {seed}: rate {} R² {}",
            s.primary_rate_per_s,
            s.primary_fit_r2
        );
        if s.within_one_bin {
            within += 1;
        }
        worst_error = worst_error.max(s.depth_error_m);
        worst_primary = worst_primary.max(s.primary_error_max_during_secondary);
        views.push(s.views_used);
        assert_eq!(run.posterior_history.len(), s.views_used);
    }
    println!(
        "{label}: depth within one bin (3 cm) in {within}/{RUNS}, worst depth error {:.3} m, \
         worst primary error during scan {:.2e} (threshold 1e-2), views {}..{}; object out of \
         view at every start, at least {min_angle:.0}° off the optical axis",
        worst_error,
        worst_primary,
        views.iter().min().unwrap(),
        views.iter().max().unwrap()
    );
    within
}

#[test]
fn static_object_depth_within_one_bin() {
    assert!(campaign(0.0, "static object") >= 19);
}

#[test]
fn slowly_moving_object_depth_within_one_bin() {
    assert!(campaign(0.01, "object moving 1 cm/s while centring") >= 19);
}

#[test]
fn pick_outside_the_image_is_an_error() {
    for pick in [
        [-3.0, 100.0],
        [700.0, 100.0],
        [320.0, 480.2],
        [f64::NAN, 1.0],
    ] {
        let scenario = SearchScenario {
            picked_px: Some(pick),
            ..SearchScenario::default()
        };
        match run_search(&scenario) {
            Err(Error::InvalidInput(m)) => assert!(m.contains("outside"), "{m}"),
            other => panic!("pick {pick:?}: expected an invalid-input error, got {other:?}"),
        }
    }
}

#[test]
fn zero_baseline_camera_pair_is_an_error() {
    let scenario = SearchScenario {
        start_at_fixed_camera: true,
        ..SearchScenario::default()
    };
    match run_search(&scenario) {
        Err(Error::Degenerate(m)) => assert!(m.contains("baseline"), "{m}"),
        other => panic!("expected a degenerate-geometry error, got {other:?}"),
    }
}

/// Without an object (and a patch too small to hold background), the views bring only false
/// matches and misses: the search must scan and give up rather than claim a depth.
#[test]
fn no_object_no_decision() {
    for seed in 1..=5 {
        let scenario = SearchScenario {
            clutter: ClutterConfig {
                object_features: 0,
                ..ClutterConfig::default()
            },
            patch_radius_px: 0.05,
            seed,
            ..SearchScenario::default()
        };
        let run = run_search(&scenario).unwrap();
        assert!(
            !run.summary.converged,
            "seed {seed}: claimed a depth with nothing to match"
        );
        assert!(
            run.summary.views_used > 100,
            "seed {seed}: {} views",
            run.summary.views_used
        );
    }
}
