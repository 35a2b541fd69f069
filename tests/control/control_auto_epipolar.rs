//! The auto-epipolar law (paper 001) on the paper's experiment: 12 points, 320×240 images,
//! 5 Hz, start 1.5 m from the goal turned by ±30° and ±20°, uncalibrated law.

use episervo::control::auto_epipolar::AutoEpipolarGains;
use episervo::sim::scenario::{
    auto_epipolar_trial_start, run_auto_epipolar, ScenarioOptions, Summary,
};

const TRIALS_DEG: [f64; 4] = [30.0, -30.0, 20.0, -20.0];

fn trials(seed: u64, noise_px: f64, outlier_fraction: f64) -> Vec<(f64, Summary)> {
    use rayon::prelude::*;
    TRIALS_DEG
        .par_iter()
        .map(|&yaw| {
            let options = ScenarioOptions {
                seed,
                noise_px,
                outlier_fraction,
                start: Some(auto_epipolar_trial_start(yaw)),
                ..Default::default()
            };
            let run = run_auto_epipolar(&options, &AutoEpipolarGains::default()).unwrap();
            (yaw, run.summary)
        })
        .collect()
}

/// Prints the trials; returns the worst position (m) and heading (deg) errors and whether all
/// reached the law's goal condition.
fn report(label: &str, runs: &[(f64, Summary)]) -> (f64, f64, bool) {
    let mut worst = (0.0f64, 0.0f64, true);
    for (yaw, s) in runs {
        println!(
            "{label} {yaw:+.0}°: error {:.4} m, {:.3}°, {:.1} s, phases {:?}, {}",
            s.final_position_error_m,
            s.final_heading_error_deg,
            s.sim_time_s,
            s.phase_durations_s,
            s.stop_reason
        );
        worst.0 = worst.0.max(s.final_position_error_m);
        worst.1 = worst.1.max(s.final_heading_error_deg);
        worst.2 &= s.stop_reason == "goal condition reached";
    }
    println!("{label}: worst {:.4} m, {:.3}°", worst.0, worst.1);
    worst
}

#[test]
fn paper_experiment_reaches_the_goal_in_all_four_trials() {
    let runs = trials(1, 0.5, 0.0);
    let (pos, heading, finished) = report("0.5 px", &runs);
    assert!(finished, "a trial did not reach the goal condition");
    // Measured: ≤ 0.07° and ≤ 2.6 mm (the parallax refinement, phase 4, removes the ~0.5°
    // heading bias the bitangent yaw leaves, and the depth error phase 2 leaves); the paper
    // reports about ±2°.
    assert!(heading <= 1.0, "heading error {heading}° > 1°");
    assert!(pos <= 0.02, "position error {pos} m > 2 cm");
}

#[test]
fn paper_experiment_within_two_centimetres_and_one_degree_per_trial() {
    let runs = trials(1, 0.5, 0.0);
    for (yaw, s) in &runs {
        assert!(
            s.final_position_error_m <= 0.02 && s.final_heading_error_deg <= 1.0,
            "{yaw:+}°: {} m, {}°",
            s.final_position_error_m,
            s.final_heading_error_deg
        );
        assert!(
            s.phase_durations_s
                .contains_key("4 refine rotation and sideways on parallax"),
            "{yaw:+}°: the refinement phase did not run"
        );
    }
    // Deterministic: the same seed gives the same final errors.
    let again = trials(1, 0.5, 0.0);
    for ((_, a), (_, b)) in runs.iter().zip(&again) {
        assert_eq!(a.final_position_error_m, b.final_position_error_m);
        assert_eq!(a.final_heading_error_deg, b.final_heading_error_deg);
    }
}

#[test]
fn robust_to_one_pixel_noise_and_false_matches() {
    let runs = trials(1, 1.0, 0.10);
    let (pos, heading, finished) = report("1 px + 10 % false", &runs);
    // Measured: every trial reaches the goal condition (the slowest after 183 s, phase 1 being
    // slow under this noise), worst 1.14 cm and 0.16°.
    assert!(finished, "a trial did not reach the goal condition");
    assert!(heading <= 1.0 && pos <= 0.02, "{pos} m, {heading}°");
}

#[test]
fn gains_at_or_below_zero_are_rejected() {
    let mut gains = AutoEpipolarGains::default();
    gains.depth_gain = 0.0;
    let err = run_auto_epipolar(&ScenarioOptions::default(), &gains).unwrap_err();
    assert!(err.to_string().contains("depth_gain"), "{err}");
}
