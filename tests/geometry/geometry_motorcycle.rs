//! Two-view geometry from the front end's own matches on the real rectified pair, checked
//! against its ground truth: horizontal epipolar lines, and the disparity map's correspondences.

use crate::common;

use std::sync::Arc;

use episervo::benchdata::motorcycle_pair;
use episervo::geometry::ransac::{estimate, estimate_fundamental, Degeneracy, RansacConfig};
use episervo::geometry::scorer::ModelKind;
use episervo::groundtruth::{mean_epipolar_tilt_deg, mean_sampson_of_disparity, DisparityMap};
use episervo::vision::frontend::{Backend, Frontend};
use episervo::vision::scorer_gpu::GpuScorer;
use episervo::vision::FrontendConfig;

/// Matched (current, desired) pixels of the bundled pair, and the image size.
type MatchedPoints = (Vec<[f64; 2]>, Vec<[f64; 2]>, (u32, u32));

fn matched_points() -> MatchedPoints {
    let (current, desired) = motorcycle_pair().unwrap();
    let mut frontend = Frontend::new(FrontendConfig::default(), Backend::Cpu).unwrap();
    let result = frontend.match_pair(&current, &desired).unwrap();
    let c = result.matches.iter().map(|m| m.current).collect();
    let d = result.matches.iter().map(|m| m.desired).collect();
    (c, d, current.dimensions())
}

#[test]
fn motorcycle_fundamental_matrix_matches_the_rectified_ground_truth() {
    let (current, desired, (w, h)) = matched_points();
    let fit = estimate_fundamental(&current, &desired, &RansacConfig::default()).unwrap();
    assert_eq!(fit.degeneracy, Degeneracy::None);
    let tilt = mean_epipolar_tilt_deg(&fit.matrix, w, h);
    let disparity = DisparityMap::load_pfm(&common::data("motorcycle_disp.pfm")).unwrap();
    let sampson = mean_sampson_of_disparity(&fit.matrix, &disparity, 2);
    println!(
        "motorcycle: {} matches, {} inliers, mean epipolar tilt {tilt:.3} deg, mean Sampson of ground truth {sampson:.3} px",
        current.len(),
        fit.num_inliers
    );
    assert!(tilt <= 0.2, "mean epipolar line tilt {tilt}°");
    assert!(
        sampson <= 0.1,
        "mean Sampson distance of the ground truth {sampson} px"
    );
    // Epipoles of a rectified pair lie at infinity along x.
    let e = fit.epipole_current.unwrap();
    assert!(e[0].abs() > 0.999, "{e:?}");
}

#[test]
fn gpu_and_cpu_scorers_give_the_same_fit_on_real_matches() {
    let Some(ctx) = common::gpu() else { return };
    let (current, desired, _) = matched_points();
    let config = RansacConfig::default();
    let cpu = estimate_fundamental(&current, &desired, &config).unwrap();
    let mut scorer = GpuScorer::new(Arc::new(ctx)).unwrap();
    let gpu = estimate(
        ModelKind::Fundamental,
        &current,
        &desired,
        &config,
        &mut scorer,
    )
    .unwrap();
    assert_eq!(cpu.matrix, gpu.matrix);
    assert_eq!(cpu.inliers, gpu.inliers);
    assert_eq!(cpu.iterations, gpu.iterations);
    assert_eq!(gpu.scorer, "gpu");
    // The GPU's batch size (samples scored ahead) is a speed setting only.
    for batch in [32, 100, 4096] {
        let mut config = config.clone();
        config.batch_size = batch;
        let again = estimate(
            ModelKind::Fundamental,
            &current,
            &desired,
            &config,
            &mut scorer,
        )
        .unwrap();
        assert_eq!(again.matrix, cpu.matrix, "batch {batch}");
        assert_eq!(again.iterations, cpu.iterations, "batch {batch}");
    }
}
