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
