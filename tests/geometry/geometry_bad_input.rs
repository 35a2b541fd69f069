//! Bad input gives typed errors, never a panic, never a NaN model.

use episervo::geometry::epipole::direction_angle;
use episervo::geometry::rng::CounterRng;
use episervo::geometry::synthetic::{named_motions, SceneSpec};
use episervo::geometry::{estimate_fundamental, estimate_homography, Degeneracy, RansacConfig};
use episervo::Error;

fn scene(n: usize) -> (Vec<[f64; 2]>, Vec<[f64; 2]>) {
    let s = SceneSpec::new(named_motions()[3].1, n, 0.0, 1).generate();
    (s.current, s.desired)
}

#[test]
fn too_few_and_mismatched() {
    let (c, d) = scene(20);
    let cfg = RansacConfig::default();
    assert!(matches!(
        estimate_fundamental(&c[..7], &d[..7], &cfg),
        Err(Error::TooFewCorrespondences { needed: 8, got: 7 })
    ));
    assert!(matches!(
        estimate_homography(&c[..3], &d[..3], &cfg),
        Err(Error::TooFewCorrespondences { needed: 4, got: 3 })
    ));
    assert!(matches!(
        estimate_fundamental(&c, &d[..19], &cfg),
        Err(Error::InvalidInput(_))
    ));
    assert!(matches!(
        estimate_fundamental(&[], &[], &cfg),
        Err(Error::TooFewCorrespondences { .. })
    ));
}

#[test]
fn non_finite_coordinates() {
    let (mut c, d) = scene(20);
    let cfg = RansacConfig::default();
    for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
        c[5][1] = bad;
        let e = estimate_fundamental(&c, &d, &cfg).unwrap_err();
        assert!(
            matches!(e, Error::InvalidInput(ref m) if m.contains("5")),
            "{e}"
        );
    }
}

#[test]
fn duplicated_collinear_coincident() {
    let cfg = RansacConfig::default();
    let (c, d) = scene(20);
    // One correspondence repeated 20 times.
    let rep_c = vec![c[0]; 20];
    let rep_d = vec![d[0]; 20];
    assert!(matches!(
        estimate_fundamental(&rep_c, &rep_d, &cfg),
        Err(Error::Degenerate(_))
    ));
    // Only five distinct correspondences, each repeated.
    let few_c: Vec<[f64; 2]> = (0..20).map(|i| c[i % 5]).collect();
    let few_d: Vec<[f64; 2]> = (0..20).map(|i| d[i % 5]).collect();
    assert!(matches!(
        estimate_fundamental(&few_c, &few_d, &cfg),
        Err(Error::Degenerate(_))
    ));
    // All current points on one line.
    let line: Vec<[f64; 2]> = (0..20)
        .map(|i| [10.0 + 7.0 * i as f64, 50.0 + 3.0 * i as f64])
        .collect();
    assert!(matches!(
        estimate_fundamental(&line, &d, &cfg),
        Err(Error::Degenerate(_))
    ));
    assert!(matches!(
        estimate_homography(&c, &line, &cfg),
        Err(Error::Degenerate(_))
    ));
    // Many duplicates but enough distinct ones: fine.
    let (mut c2, mut d2) = scene(60);
    c2.extend_from_within(..30);
    d2.extend_from_within(..30);
    let fit = estimate_fundamental(&c2, &d2, &cfg).unwrap();
    assert_eq!(fit.degeneracy, Degeneracy::None);
}

#[test]
fn invalid_configuration() {
    let (c, d) = scene(20);
    for modify in [
        |c: &mut RansacConfig| c.threshold_px = 0.0,
        |c: &mut RansacConfig| c.threshold_px = f64::NAN,
        |c: &mut RansacConfig| c.confidence = 1.0,
        |c: &mut RansacConfig| c.batch_size = 0,
        |c: &mut RansacConfig| c.batch_size = 5000,
        |c: &mut RansacConfig| c.max_iterations = 0,
    ] {
        let mut cfg = RansacConfig::default();
        modify(&mut cfg);
        assert!(matches!(
            estimate_fundamental(&c, &d, &cfg),
            Err(Error::InvalidConfig(_))
        ));
    }
}

#[test]
fn random_garbage_never_panics_and_never_gives_nan() {
    let mut rng = CounterRng::new(77, 0);
    for trial in 0..60 {
        let n = 8 + rng.below(40);
        let scale = [1e-3, 1.0, 640.0, 1e6][trial % 4];
        let mut pts = || -> Vec<[f64; 2]> {
            (0..n)
                .map(|_| [rng.unit_f64() * scale, rng.unit_f64() * scale])
                .collect()
        };
        let (c, d) = (pts(), pts());
        let mut cfg = RansacConfig::default();
        cfg.seed = trial as u64;
        cfg.max_iterations = 512;
        for result in [
            estimate_fundamental(&c, &d, &cfg),
            estimate_homography(&c, &d, &cfg),
        ] {
            match result {
                Ok(fit) => {
                    assert!(fit.matrix.iter().all(|v| v.is_finite()), "trial {trial}");
                    if let Some(e) = fit.epipole_current {
                        assert!(e.iter().all(|v| v.is_finite()));
                    }
                }
                Err(Error::Degenerate(_)) | Err(Error::TooFewCorrespondences { .. }) => {}
                Err(e) => panic!("trial {trial}: unexpected error {e}"),
            }
        }
    }
}

#[test]
fn exactly_eight_clean_points_work() {
    let (c, d) = scene(8);
    let mut cfg = RansacConfig::default();
    cfg.min_inliers = 8;
    let fit = estimate_fundamental(&c, &d, &cfg).unwrap();
    assert!(fit.num_inliers >= 8, "{}", fit.num_inliers);
}

/// Issue 11: one correspondence at 10⁹ px among 200 good ones is an outlier, not a reason to
/// call the whole set collinear; the fit is as good as without it.
#[test]
fn one_wild_correspondence_among_good_ones_is_an_outlier() {
    let s = SceneSpec::new(named_motions()[3].1, 200, 0.0, 5).generate();
    let clean = estimate_fundamental(&s.current, &s.desired, &RansacConfig::default()).unwrap();
    for (wild_c, wild_d) in [
        ([1e9, 1e9], [1e9, 1e9]),
        ([1e9, -3e8], [200.0, 100.0]),
        ([150.0, 90.0], [-1e9, 1e9]),
    ] {
        let (mut c, mut d) = (s.current.clone(), s.desired.clone());
        c.insert(17, wild_c);
        d.insert(17, wild_d);
        let fit = estimate_fundamental(&c, &d, &RansacConfig::default()).unwrap();
        assert_eq!(fit.degeneracy, Degeneracy::None, "{wild_c:?} {wild_d:?}");
        assert!(!fit.inliers[17]);
        assert!(fit.num_inliers + 2 >= clean.num_inliers);
        let k_inv = s.spec.camera.k_inv();
        let angle = direction_angle(&k_inv, &fit.epipole_current.unwrap(), &s.epipole_current);
        assert!(angle.to_degrees() < 1.0, "{angle}");
    }
}

/// Property tests (issue 11): the estimators' entry points and the CLI's correspondence reader
/// on random and adversarial input. A panic fails the property; so does a model with a
/// non-finite entry. Every case must end in a result or a typed error.
mod properties {
    use episervo::geometry::report::parse_correspondences;
    use episervo::geometry::{estimate, CpuScorer, ModelKind, RansacConfig};
    use episervo::Error;
    use proptest::prelude::*;

    /// One coordinate: mostly ordinary pixels, often a value that breaks naive arithmetic.
    fn coordinate() -> impl Strategy<Value = f64> {
        prop_oneof![
            6 => -2000.0..2000.0f64,
            1 => Just(f64::NAN),
            1 => Just(f64::INFINITY),
            1 => Just(f64::NEG_INFINITY),
            1 => Just(1.0e300),
            1 => Just(-1.0e300),
            1 => Just(f64::MAX),
            1 => Just(f64::MIN_POSITIVE),
            1 => Just(0.0),
            1 => -1.0e12..1.0e12f64,
        ]
    }

    /// Correspondence sets of the shapes that trip estimators up.
    fn correspondences() -> impl Strategy<Value = (Vec<[f64; 2]>, Vec<[f64; 2]>)> {
        let point = || [coordinate(), coordinate()];
        let ordinary = || [-500.0..500.0f64, -500.0..500.0f64];
        prop_oneof![
            // Anything, of any length, lengths may differ.
            (
                prop::collection::vec(point(), 0..40),
                prop::collection::vec(point(), 0..40)
            ),
            // Equal lengths with adversarial values sprinkled in.
            prop::collection::vec((point(), point()), 0..60)
                .prop_map(|pairs| pairs.into_iter().unzip()),
            // Duplicated: one correspondence repeated, perhaps with a few others.
            (
                ordinary(),
                ordinary(),
                1..40usize,
                prop::collection::vec((ordinary(), ordinary()), 0..4)
            )
                .prop_map(|(c, d, n, extra)| {
                    let (mut cs, mut ds): (Vec<_>, Vec<_>) = (vec![c; n], vec![d; n]);
                    for (c, d) in extra {
                        cs.push(c);
                        ds.push(d);
                    }
                    (cs, ds)
                }),
            // Collinear in both images (or in one).
            (
                prop::collection::vec(-500.0..500.0f64, 0..60),
                -5.0..5.0f64,
                -300.0..300.0f64,
                any::<bool>()
            )
                .prop_map(|(ts, slope, offset, both)| {
                    let c: Vec<_> = ts.iter().map(|&t| [t, slope * t + offset]).collect();
                    let d: Vec<_> = ts
                        .iter()
                        .enumerate()
                        .map(|(i, &t)| {
                            if both {
                                [t + 3.0, slope * t - offset]
                            } else {
                                [t, (i * 37 % 101) as f64]
                            }
                        })
                        .collect();
                    (c, d)
                }),
            // Planar: desired = H · current for a random H (pure translation included).
            (
                prop::collection::vec(ordinary(), 0..60),
                prop::array::uniform8(-1.0..1.0f64)
            )
                .prop_map(|(c, h)| {
                    let d = c
                        .iter()
                        .map(|p| {
                            let w = 1.0 + 1e-4 * (h[6] * p[0] + h[7] * p[1]);
                            [
                                (p[0] + 0.2 * h[0] * p[1] + 100.0 * h[2]) / w,
                                (0.1 * h[3] * p[0] + p[1] + 100.0 * h[5]) / w,
                            ]
                        })
                        .collect();
                    (c, d)
                }),
        ]
    }

    fn config(seed: u64) -> RansacConfig {
        let mut cfg = RansacConfig::default();
        cfg.seed = seed;
        // Keeps hopeless inputs from running the full default budget in a debug build.
        cfg.max_iterations = 200;
        cfg
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 256, failure_persistence: None, ..ProptestConfig::default() })]

        #[test]
        fn estimators_give_a_finite_model_or_a_typed_error(
            (current, desired) in correspondences(),
            homography in any::<bool>(),
            seed in any::<u64>(),
        ) {
            let kind = if homography { ModelKind::Homography } else { ModelKind::Fundamental };
            match estimate(kind, &current, &desired, &config(seed), &mut CpuScorer::new()) {
                Ok(fit) => {
                    prop_assert!(fit.matrix.iter().all(|v| v.is_finite()), "{:?}", fit.matrix);
                    prop_assert_eq!(fit.inliers.len(), current.len());
                    for e in [fit.epipole_current, fit.epipole_desired].into_iter().flatten() {
                        prop_assert!(e.iter().all(|v| v.is_finite()), "{e:?}");
                    }
                }
                Err(Error::Degenerate(_) | Error::TooFewCorrespondences { .. } | Error::InvalidInput(_)) => {}
                Err(e) => prop_assert!(false, "unexpected error kind: {e}"),
            }
        }

        #[test]
        fn settings_out_of_range_are_refused_not_obeyed(
            threshold in prop_oneof![Just(f64::NAN), Just(-1.0), Just(0.0), Just(f64::INFINITY), 0.1..10.0f64],
            confidence in prop_oneof![Just(f64::NAN), Just(0.0), Just(1.0), Just(1.5), Just(-0.1), 0.5..0.999f64],
            seed in any::<u64>(),
        ) {
            let c: Vec<[f64; 2]> = (0..20).map(|i| [(i * 31 % 97) as f64, (i * 17 % 89) as f64]).collect();
            let d: Vec<[f64; 2]> = c.iter().map(|p| [p[0] + 5.0, p[1] - 0.01 * p[0]]).collect();
            let mut cfg = config(seed);
            cfg.threshold_px = threshold;
            cfg.confidence = confidence;
            let valid = threshold.is_finite() && threshold > 0.0 && confidence > 0.0 && confidence < 1.0;
            let result = estimate(ModelKind::Fundamental, &c, &d, &cfg, &mut CpuScorer::new());
            if !valid {
                prop_assert!(matches!(result, Err(Error::InvalidConfig(_))), "{:?}", result.err());
            }
        }

        #[test]
        fn the_correspondence_reader_never_panics_on_any_text(text in "\\PC{0,200}") {
            let _ = parse_correspondences(&text);
        }

        #[test]
        fn the_correspondence_reader_on_json_shaped_text(
            current in prop::collection::vec(prop::collection::vec(json_number(), 0..4), 0..12),
            desired in prop::collection::vec(prop::collection::vec(json_number(), 0..4), 0..12),
            extra in prop_oneof![Just(""), Just(", \"x\": 1"), Just(", \"current\": []"), Just("]"), Just("}")],
        ) {
            let row = |r: &Vec<String>| format!("[{}]", r.join(", "));
            let text = format!(
                "{{\"current\": [{}], \"desired\": [{}]{extra}}}",
                current.iter().map(row).collect::<Vec<_>>().join(", "),
                desired.iter().map(row).collect::<Vec<_>>().join(", "),
            );
            if let Ok(file) = parse_correspondences(&text) {
                // What parses is pairs of numbers; what the estimator makes of them is typed.
                let _ = estimate(
                    ModelKind::Fundamental,
                    &file.current,
                    &file.desired,
                    &config(1),
                    &mut CpuScorer::new(),
                );
            }
        }
    }

    /// Numbers as JSON text, including ones no f64 holds and tokens JSON does not allow.
    fn json_number() -> impl Strategy<Value = String> {
        prop_oneof![
            4 => (-1.0e4..1.0e4f64).prop_map(|v| v.to_string()),
            1 => Just("1e400".to_string()),
            1 => Just("-1e400".to_string()),
            1 => Just("NaN".to_string()),
            1 => Just("Infinity".to_string()),
            1 => Just("null".to_string()),
            1 => Just("\"3\"".to_string()),
            1 => Just("1e-400".to_string()),
            1 => Just("123456789012345678901234567890".to_string()),
        ]
    }
}
