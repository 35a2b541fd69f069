//! The GPU hypothesis scorer agrees with the CPU scorer, hypothesis by hypothesis, and both pick
//! the same model.

use crate::common;

use std::sync::Arc;

use episervo::geometry::fundamental::eight_point;
use episervo::geometry::homography::four_point;
use episervo::geometry::rng::CounterRng;
use episervo::geometry::scorer::{
    CpuScorer, EarlyRejection, HypothesisScore, HypothesisScorer, ModelKind,
    PreparedCorrespondences, REJECTED, REJECTION_BLOCK,
};
use episervo::geometry::synthetic::{named_motions, SceneSpec};
use episervo::vision::scorer_gpu::GpuScorer;
use nalgebra::Matrix3;

/// Hypotheses from random minimal-ish samples of the correspondences: most are poor, a few good.
fn hypotheses(
    kind: ModelKind,
    current: &[[f64; 2]],
    desired: &[[f64; 2]],
    count: usize,
    seed: u64,
) -> Vec<Matrix3<f64>> {
    let mut rng = CounterRng::new(seed, 7);
    let mut out = Vec::new();
    while out.len() < count {
        let n = match kind {
            ModelKind::Fundamental => 8,
            ModelKind::Homography => 4,
        };
        let idx: Vec<usize> = (0..n)
            .map(|_| (rng.unit_f64() * current.len() as f64) as usize % current.len())
            .collect();
        let c: Vec<[f64; 2]> = idx.iter().map(|&i| current[i]).collect();
        let d: Vec<[f64; 2]> = idx.iter().map(|&i| desired[i]).collect();
        let model = match kind {
            ModelKind::Fundamental => eight_point(&c, &d).ok(),
            ModelKind::Homography => four_point(&c, &d).ok(),
        };
        if let Some(m) = model {
            out.push(m);
        }
    }
    out
}

fn best(scores: &[HypothesisScore]) -> usize {
    (0..scores.len())
        .min_by_key(|&i| (scores[i].cost, i))
        .unwrap()
}

#[test]
fn gpu_scores_equal_cpu_scores() {
    let Some(ctx) = common::gpu() else { return };
    let mut gpu = GpuScorer::new(Arc::new(ctx)).expect("scorer compiles");
    let mut cpu = CpuScorer::new();
    for (name, motion) in named_motions().into_iter().take(3) {
        for (n, outliers, batch) in [
            (100usize, 0.3, 256usize),
            (1000, 0.5, 1000),
            (3000, 0.1, 4500),
        ] {
            let pair = SceneSpec::new(motion, n, outliers, 11).generate();
            let prep = PreparedCorrespondences::new(&pair.current, &pair.desired).unwrap();
            cpu.set_correspondences(&prep).unwrap();
            gpu.set_correspondences(&prep).unwrap();
            for kind in [ModelKind::Fundamental, ModelKind::Homography] {
                let mut models: Vec<[f32; 9]> =
                    hypotheses(kind, &pair.current, &pair.desired, batch, n as u64)
                        .iter()
                        .map(|m| prep.centred_model(kind, m))
                        .collect();
                if kind == ModelKind::Fundamental {
                    models.push(prep.centred_model(kind, &pair.f_true));
                }
                let expected = cpu.score(kind, &models, 1.0).unwrap();
                let got = gpu.score(kind, &models, 1.0).unwrap();
                assert_eq!(got.len(), expected.len());
                let differing = got.iter().zip(&expected).filter(|(g, e)| g != e).count();
                assert_eq!(
                    differing,
                    0,
                    "{name}, {n} points, {kind:?}: {differing} of {} scores differ",
                    models.len()
                );
                assert_eq!(best(&got), best(&expected));
                // The per-block inlier counts of the early-rejection test, and the test's
                // decisions, agree too.
                let (_, cpu_counts) = cpu.score_with_block_counts(kind, &models, 1.0).unwrap();
                let (gpu_scores, gpu_counts) =
                    gpu.score_with_block_counts(kind, &models, 1.0).unwrap();
                assert_eq!(gpu_scores, expected);
                assert_eq!(gpu_counts.len(), models.len() * (n / REJECTION_BLOCK));
                assert_eq!(gpu_counts, cpu_counts, "{name}, {n} points, {kind:?}");
                let test = EarlyRejection::sprt(1.0 - outliers, 0.05, 30.0, n);
                let cpu_sel = cpu
                    .score_selecting(kind, &models, 1.0, u64::MAX, &test)
                    .unwrap();
                let gpu_sel = gpu
                    .score_selecting(kind, &models, 1.0, u64::MAX, &test)
                    .unwrap();
                assert_eq!(best(&cpu_sel), best(&gpu_sel));
                for (c, g) in cpu_sel.iter().zip(&gpu_sel) {
                    assert_eq!(c.cost == REJECTED, g.cost == REJECTED);
                    if g.cost == REJECTED {
                        assert_eq!(c, g);
                    }
                }
                if kind == ModelKind::Fundamental {
                    let truth = expected.last().unwrap();
                    assert!(
                        truth.inliers as f64 > 0.8 * (1.0 - outliers) * n as f64,
                        "{name}: {truth:?}"
                    );
                }
            }
        }
    }
}

#[test]
fn empty_inputs_are_well_defined() {
    let Some(ctx) = common::gpu() else { return };
    let mut gpu = GpuScorer::new(Arc::new(ctx)).unwrap();
    let prep = PreparedCorrespondences::new(&[], &[]).unwrap();
    gpu.set_correspondences(&prep).unwrap();
    let scores = gpu.score(ModelKind::Fundamental, &[[1.0; 9]], 1.0).unwrap();
    assert_eq!(
        scores,
        vec![HypothesisScore {
            cost: 0,
            inliers: 0,
            checked: 0
        }]
    );
    assert!(gpu
        .score(ModelKind::Fundamental, &[], 1.0)
        .unwrap()
        .is_empty());
    assert!(gpu
        .score(ModelKind::Fundamental, &[[1.0; 9]], f64::NAN)
        .is_err());
    assert!(gpu.score(ModelKind::Fundamental, &[[1.0; 9]], 0.0).is_err());
}

/// Whole fits where the early-rejection test is busy (50 % outliers, many blocks): the GPU,
/// scoring hundreds of samples ahead and applying the test afterwards, selects exactly what
/// the CPU selects while stopping hypotheses early.
#[test]
fn gpu_and_cpu_fits_agree_with_early_rejection() {
    use episervo::geometry::{estimate, RansacConfig};
    let Some(ctx) = common::gpu() else { return };
    let mut gpu = GpuScorer::new(Arc::new(ctx)).unwrap();
    for (k, (name, motion)) in named_motions().into_iter().take(2).enumerate() {
        let pair = SceneSpec::new(motion, 1000, 0.5, 30 + k as u64).generate();
        let mut config = RansacConfig::default();
        config.seed = k as u64;
        let cpu = estimate(
            ModelKind::Fundamental,
            &pair.current,
            &pair.desired,
            &config,
            &mut CpuScorer::new(),
        )
        .unwrap();
        assert!(cpu.iterations > 256, "{name}: {} samples", cpu.iterations);
        for batch in [256, 1000] {
            config.batch_size = batch;
            let got = estimate(
                ModelKind::Fundamental,
                &pair.current,
                &pair.desired,
                &config,
                &mut gpu,
            )
            .unwrap();
            assert_eq!(got.matrix, cpu.matrix, "{name}, batch {batch}");
            assert_eq!(got.inliers, cpu.inliers);
            assert_eq!(got.iterations, cpu.iterations);
            assert_eq!(got.cost, cpu.cost);
        }
    }
}
