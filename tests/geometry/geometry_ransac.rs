//! RANSAC acceptance matrix on synthetic scenes with known K, R, t (issue 3): inlier recall and
//! precision, Sampson error against the true F, epipole error as the angle between K⁻¹e.

use episervo::geometry::distances::sampson;
use episervo::geometry::epipole::direction_angle;
use episervo::geometry::synthetic::{named_motions, SceneSpec, SyntheticPair};
use episervo::geometry::{estimate_fundamental, Degeneracy, RansacConfig, TwoView};

struct Metrics {
    recall: f64,
    precision: f64,
    sampson_ratio: f64,
    epipole_err_deg: f64,
}

fn metrics(s: &SyntheticPair, fit: &TwoView) -> Metrics {
    let n = s.current.len();
    let tp = (0..n).filter(|&i| fit.inliers[i] && s.is_inlier[i]).count() as f64;
    let truth = s.is_inlier.iter().filter(|&&b| b).count() as f64;
    let est = fit.num_inliers as f64;
    let mean = |f: &nalgebra::Matrix3<f64>| {
        (0..n)
            .filter(|&i| s.is_inlier[i])
            .map(|i| sampson(f, s.current[i], s.desired[i]))
            .sum::<f64>()
            / truth
    };
    let k_inv = s.spec.camera.k_inv();
    let ec = fit.epipole_current.expect("epipole_current");
    let ed = fit.epipole_desired.expect("epipole_desired");
    let err = direction_angle(&k_inv, &ec, &s.epipole_current).max(direction_angle(
        &k_inv,
        &ed,
        &s.epipole_desired,
    ));
    Metrics {
        recall: tp / truth,
        precision: tp / est.max(1.0),
        sampson_ratio: mean(&fit.matrix) / mean(&s.f_true),
        epipole_err_deg: err.to_degrees(),
    }
}

fn run_case(name: &str, n: usize, outliers: f64, seed: u64, check_epipole: bool) {
    let motion = named_motions()
        .into_iter()
        .find(|(m, _)| *m == name)
        .unwrap()
        .1;
    let s = SceneSpec::new(motion, n, outliers, seed).generate();
    let mut config = RansacConfig::default();
    config.seed = seed;
    let fit = estimate_fundamental(&s.current, &s.desired, &config).unwrap();
    assert_eq!(
        fit.degeneracy,
        Degeneracy::None,
        "{name} n={n} out={outliers}"
    );
    let m = metrics(&s, &fit);
    println!(
        "{name:12} n={n:5} outliers={:3.0}% recall={:.3} precision={:.4} sampson_ratio={:.4} \
         epipole_err={:.4}° iterations={} inliers={}",
        outliers * 100.0,
        m.recall,
        m.precision,
        m.sampson_ratio,
        m.epipole_err_deg,
        fit.iterations,
        fit.num_inliers
    );
    assert!(
        m.recall >= 0.93,
        "{name} n={n} out={outliers}: recall {}",
        m.recall
    );
    assert!(
        m.precision >= 0.98,
        "{name} n={n} out={outliers}: precision {}",
        m.precision
    );
    assert!(
        m.sampson_ratio <= 1.10,
        "{name} n={n} out={outliers}: sampson ratio {}",
        m.sampson_ratio
    );
    if check_epipole {
        assert!(
            m.epipole_err_deg <= 0.5,
            "{name} n={n} out={outliers}: epipole {}°",
            m.epipole_err_deg
        );
    }
}

/// At 100 points one misjudged point moves precision by 1.5 %: pool 5 seeds per cell (counts
/// summed). Precision ≥ 0.98 over the whole 100-point matrix and ≥ 0.97 per cell: at 50 %
/// outliers the MSAC optimum itself admits an outlier or two (the fit's cost is below that
/// of the true F polished by IRLS), which is the estimator's limit at this size.
#[test]
fn acceptance_100_points_pooled_over_seeds() {
    let (mut all_tp, mut all_est) = (0usize, 0usize);
    for (name, motion) in named_motions() {
        for out in [0.1, 0.3, 0.5] {
            let (mut tp, mut truth, mut est, mut ratio_sum) = (0usize, 0usize, 0usize, 0.0);
            for seed in 0..5 {
                let s = SceneSpec::new(motion, 100, out, seed).generate();
                let mut config = RansacConfig::default();
                config.seed = seed;
                let fit = estimate_fundamental(&s.current, &s.desired, &config).unwrap();
                assert_eq!(
                    fit.degeneracy,
                    Degeneracy::None,
                    "{name} out={out} seed={seed}"
                );
                let m = metrics(&s, &fit);
                assert!(
                    m.recall >= 0.85 && m.precision >= 0.9,
                    "{name} {out} {seed}"
                );
                tp += (0..s.current.len())
                    .filter(|&i| fit.inliers[i] && s.is_inlier[i])
                    .count();
                truth += s.is_inlier.iter().filter(|&&b| b).count();
                est += fit.num_inliers;
                ratio_sum += m.sampson_ratio;
            }
            let (recall, precision) = (tp as f64 / truth as f64, tp as f64 / est as f64);
            let ratio = ratio_sum / 5.0;
            println!(
                "{name:12} n=  100 outliers={:3.0}% pooled over 5 seeds: recall={recall:.3} \
                 precision={precision:.4} mean sampson_ratio={ratio:.4}",
                out * 100.0
            );
            assert!(recall >= 0.93, "{name} {out}: recall {recall}");
            assert!(precision >= 0.97, "{name} {out}: precision {precision}");
            assert!(ratio <= 1.10, "{name} {out}: sampson ratio {ratio}");
            all_tp += tp;
            all_est += est;
        }
    }
    let precision = all_tp as f64 / all_est as f64;
    println!("n=100 whole matrix: precision={precision:.4}");
    assert!(precision >= 0.98, "n=100 pooled precision {precision}");
}

#[test]
fn acceptance_1000_points_with_epipole_error() {
    for (name, _) in named_motions() {
        for out in [0.1, 0.3, 0.5] {
            run_case(name, 1000, out, 2, true);
        }
    }
}

#[test]
fn acceptance_5000_points() {
    // The big case a few times only (CI time): the two extreme epipole positions.
    run_case("forward", 5000, 0.5, 3, true);
    run_case("sideways", 5000, 0.3, 3, true);
    run_case("general", 5000, 0.1, 3, true);
}
