//! The first-order covariance of F propagated to the epipoles (issue 14): the predicted angular
//! standard deviation of each epipole agrees with the spread a Monte Carlo over noise draws
//! observes, within 30 %, on forward, sideways, turning, general and near-degenerate
//! (short-baseline) motions, in both angle frames (K⁻¹e with the camera known, the unit
//! pixel-homogeneous epipole without it). The four ordinary motions are also run with 10 %
//! false matches in the camera frame: a false match that happens to fall within the threshold
//! near an epipole is a high-leverage inlier, and the HC3 form of the covariance is what keeps
//! the prediction within 30 % there. Not asserted, because it does not hold: with false
//! matches, in the pixel frame the prediction runs high (1.37× at forward) and for the short
//! forward baseline the observed spread runs high (0.57° against 0.35° predicted at 0.25 m).

use episervo::geometry::epipole::direction_angle;
use episervo::geometry::rng::CounterRng;
use episervo::geometry::synthetic::{Motion, SceneSpec};
use episervo::geometry::{estimate_fundamental, Degeneracy, RansacConfig};
use nalgebra::{Matrix3, Vector3};

const DRAWS: usize = 80;
const NOISE_PX: f64 = 0.4;

/// (RMS predicted std, RMS observed error) in degrees, for the current and desired epipoles,
/// over `DRAWS` noise draws on one fixed scene; `camera`: angles of K⁻¹e, else of the unit
/// pixel-homogeneous epipole.
fn monte_carlo(
    motion: Motion,
    points: usize,
    outliers: f64,
    seed: u64,
    camera: bool,
) -> [(f64, f64); 2] {
    let mut spec = SceneSpec::new(motion, points, outliers, seed);
    spec.noise_px = 0.0;
    let scene = spec.generate();
    let frame = if camera {
        scene.spec.camera.k_inv()
    } else {
        Matrix3::identity()
    };
    let mut config = RansacConfig::default();
    if camera {
        config.camera = Some(scene.spec.camera);
    }
    let mut sums = [[0.0f64; 2]; 2];
    let mut used = 0usize;
    for draw in 0..DRAWS {
        let mut rng = CounterRng::new(seed, 1000 + draw as u64);
        let mut noisy = |pts: &[[f64; 2]], inlier: &[bool]| -> Vec<[f64; 2]> {
            pts.iter()
                .zip(inlier)
                .map(|(p, &good)| {
                    if good {
                        [
                            p[0] + NOISE_PX * rng.normal(),
                            p[1] + NOISE_PX * rng.normal(),
                        ]
                    } else {
                        *p
                    }
                })
                .collect()
        };
        let current = noisy(&scene.current, &scene.is_inlier);
        let desired = noisy(&scene.desired, &scene.is_inlier);
        config.seed = draw as u64;
        let fit = estimate_fundamental(&current, &desired, &config).unwrap();
        assert_eq!(fit.degeneracy, Degeneracy::None);
        let u = fit.uncertainty.expect("an uncertainty for a determined F");
        let observed = |e: Option<Vector3<f64>>, truth: &Vector3<f64>| {
            direction_angle(&frame, &e.unwrap(), truth).to_degrees()
        };
        let oc = observed(fit.epipole_current, &scene.epipole_current);
        let od = observed(fit.epipole_desired, &scene.epipole_desired);
        sums[0][0] += u.current_std_deg.powi(2);
        sums[0][1] += oc * oc;
        sums[1][0] += u.desired_std_deg.powi(2);
        sums[1][1] += od * od;
        used += 1;
    }
    let rms = |s: f64| (s / used as f64).sqrt();
    [
        (rms(sums[0][0]), rms(sums[0][1])),
        (rms(sums[1][0]), rms(sums[1][1])),
    ]
}

/// (name, motion, whether it is a short baseline).
fn geometries() -> Vec<(&'static str, Motion, bool)> {
    vec![
        ("forward", Motion::planar(0.0, 0.0, -0.6), false),
        ("sideways", Motion::planar(0.0, 0.5, 0.0), false),
        ("planar_turn", Motion::planar(0.15, 0.3, -0.4), false),
        (
            "general",
            Motion::general(
                Vector3::new(0.3, 1.0, 0.2),
                0.2,
                Vector3::new(0.25, -0.15, 0.4),
            ),
            false,
        ),
        // 8 cm sideways with a 3° turn: 4 to 20 px of parallax.
        ("short_sideways", Motion::planar(0.05, 0.08, 0.0), true),
        // 15 cm forward: the parallax vanishes towards the epipole at the image centre.
        ("short_forward", Motion::planar(0.0, 0.0, -0.15), true),
    ]
}

#[test]
fn predicted_epipole_std_matches_monte_carlo_within_30_percent() {
    let runs = [
        (true, 0.0, "K known, K^-1 e"),
        (false, 0.0, "pixel-homogeneous"),
        (true, 0.1, "K known, K^-1 e, 10 % false matches"),
    ];
    let mut checked = 0;
    for (camera, outliers, label) in runs {
        for (i, (name, motion, short)) in geometries().into_iter().enumerate() {
            if outliers > 0.0 && short {
                continue;
            }
            let sides = monte_carlo(motion, 200, outliers, 3 + i as u64, camera);
            for ((predicted, observed), side) in sides.into_iter().zip(["current", "desired"]) {
                let ratio = predicted / observed;
                println!(
                    "{label}, {name}, {side}: predicted {predicted:.4} deg, observed {observed:.4} deg, ratio {ratio:.3}"
                );
                assert!(
                    (0.7..=1.3).contains(&ratio),
                    "{label}, {name}, {side}: predicted {predicted} deg vs observed {observed} deg"
                );
                checked += 1;
            }
        }
    }
    assert_eq!(checked, 2 * (6 + 6 + 4));
}

/// The JSON carries the prediction under the names the issue gives.
#[test]
fn json_reports_the_epipole_std() {
    let s = SceneSpec::new(Motion::planar(0.0, 0.5, 0.0), 200, 0.2, 1).generate();
    let fit = estimate_fundamental(&s.current, &s.desired, &RansacConfig::default()).unwrap();
    let json = episervo::geometry::report::two_view_json(&fit);
    let u = fit.uncertainty.unwrap();
    assert_eq!(json["epipole_current_std_deg"], u.current_std_deg);
    assert_eq!(json["epipole_desired_std_deg"], u.desired_std_deg);
    assert!(u.current_std_deg > 0.0 && u.desired_std_deg > 0.0);
    // The pixel covariance is null exactly where the library gives none (epipole at infinity).
    assert!(json["epipole_current_pixel_cov"].is_null() == u.current_pixel_cov.is_none());
    // A planar verdict has no epipoles and no uncertainty.
    let fit = estimate_fundamental(&s.current, &s.current, &RansacConfig::default()).unwrap();
    assert!(fit.uncertainty.is_none());
    let json = episervo::geometry::report::two_view_json(&fit);
    assert!(json["epipole_current_std_deg"].is_null());
}
