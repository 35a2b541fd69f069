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

/// How well 1 px of noise in the goal image alone lets phase 4 see depth: the radial part of
/// `parallax_error_fit` at the goal (zero depth offset), the current frames averaged over 200
/// noisy draws, exact parallaxes, for 20 random scenes of the scenario's kind (12 points in
/// x ±0.5, y ±0.35, depth 0.9–4 m, f = 240 px). What remains is the goal image's fixed noise,
/// which no averaging of current frames removes. docs/faults.md quotes the figures.
#[test]
#[ignore = "report: cargo test --release --test control control_auto_epipolar::depth_bias_from_goal_image_noise_report -- --ignored --nocapture"]
fn depth_bias_from_goal_image_noise_report() {
    use episervo::control::measure::parallax_error_fit;
    use episervo::geometry::rng::SplitMix64;
    let gauss = |r: &mut SplitMix64| {
        let (u, v) = (r.next_f64().max(1e-12), r.next_f64());
        (-2.0 * u.ln()).sqrt() * (2.0 * std::f64::consts::PI * v).cos()
    };
    let (f, centre, sigma) = (240.0, [159.5, 119.5], 1.0);
    let project = |p: &[f64; 3]| [centre[0] + f * p[0] / p[2], centre[1] + f * p[1] / p[2]];
    let mut biases_mm = Vec::new();
    for seed in 1..=20u64 {
        let mut r = SplitMix64::new(seed);
        let scene: Vec<[f64; 3]> = (0..12)
            .map(|_| {
                let (x, y, z) = (r.next_f64(), r.next_f64(), r.next_f64());
                [x - 0.5, 0.7 * (y - 0.5), 0.9 + 3.1 * z]
            })
            .collect();
        let goal: Vec<[f64; 2]> = scene
            .iter()
            .map(|p| {
                let d = project(p);
                [d[0] + sigma * gauss(&mut r), d[1] + sigma * gauss(&mut r)]
            })
            .collect();
        let mut depth_m = Vec::new();
        for _ in 0..200 {
            let features: Vec<(f64, [f64; 2], [f64; 2])> = scene
                .iter()
                .zip(&goal)
                .map(|(p, d)| {
                    let c = project(p);
                    let c = [c[0] + sigma * gauss(&mut r), c[1] + sigma * gauss(&mut r)];
                    (-f / p[2], c, *d)
                })
                .collect();
            if let Some((_, _, c)) = parallax_error_fit(&features, centre) {
                depth_m.push(-c * f);
            }
        }
        assert!(depth_m.len() > 150, "seed {seed}: the fit failed too often");
        biases_mm.push(1000.0 * depth_m.iter().sum::<f64>() / depth_m.len() as f64);
    }
    let rms = (biases_mm.iter().map(|b| b * b).sum::<f64>() / 20.0).sqrt();
    let worst = biases_mm.iter().fold(0.0f64, |m, b| m.max(b.abs()));
    let beyond = biases_mm.iter().filter(|b| b.abs() > 20.0).count();
    println!("depth bias at the goal from 1 px goal-image noise, 20 scenes (mm): {biases_mm:.1?}");
    println!("rms {rms:.1} mm, worst {worst:.1} mm, {beyond} of 20 beyond 20 mm");
    assert!(rms > 0.0);
}
