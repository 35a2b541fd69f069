//! Solvers against scenes with known K, R, t: 8-point, 7-point, 4-point, epipoles, convention.

use episervo::geometry::distances::{sampson, sampson_sq, transfer_error_sq};
use episervo::geometry::epipole::{direction_angle, epipole_current, epipole_desired};
use episervo::geometry::fundamental::{eight_point, enforce_rank2, seven_point};
use episervo::geometry::homography::{dlt, four_point};
use episervo::geometry::synthetic::{named_motions, Motion, SceneSpec, Structure};
use nalgebra::{Matrix3, Vector3};

fn sign_free_diff(a: &Matrix3<f64>, b: &Matrix3<f64>) -> f64 {
    (a - b).norm().min((a + b).norm())
}

fn exact(motion: Motion, n: usize) -> episervo::geometry::synthetic::SyntheticPair {
    let mut spec = SceneSpec::new(motion, n, 0.0, 11);
    spec.noise_px = 0.0;
    spec.generate()
}

#[test]
fn true_f_satisfies_the_convention_and_its_transpose_does_not() {
    for (name, motion) in named_motions() {
        let s = exact(motion, 50);
        let f = s.f_true;
        let worst = (0..50)
            .map(|i| sampson(&f, s.current[i], s.desired[i]))
            .fold(0.0, f64::max);
        assert!(worst < 1e-9, "{name}: true F residual {worst}");
        // With R = I, F = K⁻ᵀ[t]ₓK⁻¹ is skew-symmetric and Fᵀ = −F: only rotating motions
        // tell a transpose apart.
        if motion.rotation.angle() == 0.0 {
            continue;
        }
        let ft = f.transpose();
        let mean_t: f64 = (0..50)
            .map(|i| sampson(&ft, s.current[i], s.desired[i]))
            .sum::<f64>()
            / 50.0;
        assert!(mean_t > 1.0, "{name}: transposed F fits too ({mean_t} px)");
    }
    for (_, motion) in named_motions() {
        // Epipoles: F e_current = 0 with e_current = K Rᵀ t, Fᵀ e_desired = 0 with e_desired = K t.
        let s = exact(motion, 8);
        assert!((s.f_true * s.epipole_current).norm() < 1e-12);
        assert!((s.f_true.transpose() * s.epipole_desired).norm() < 1e-12);
        let fit = eight_point(&s.current, &s.desired).unwrap();
        if motion.rotation.angle() != 0.0 {
            assert!((fit.transpose() * s.epipole_current).norm() > 1e-3);
        }
    }
}

#[test]
fn eight_point_recovers_f_and_epipoles_exactly_from_clean_data() {
    for (name, motion) in named_motions() {
        let s = exact(motion, 40);
        let f = eight_point(&s.current, &s.desired).unwrap();
        assert!(
            sign_free_diff(&f, &s.f_true) < 1e-8,
            "{name}: {}",
            sign_free_diff(&f, &s.f_true)
        );
        let k_inv = s.spec.camera.k_inv();
        let ec = epipole_current(&f).unwrap();
        let ed = epipole_desired(&f).unwrap();
        let err_c = direction_angle(&k_inv, &ec, &s.epipole_current);
        let err_d = direction_angle(&k_inv, &ed, &s.epipole_desired);
        assert!(err_c < 1e-8 && err_d < 1e-8, "{name}: {err_c} {err_d}");
        assert!((ec.norm() - 1.0).abs() < 1e-12);
        // Swapping the images gives the transpose, not F.
        let swapped = eight_point(&s.desired, &s.current).unwrap();
        assert!(
            sign_free_diff(&swapped, &s.f_true.transpose()) < 1e-8,
            "{name}"
        );
    }
}

#[test]
fn epipole_matches_high_precision_reference_for_far_and_near_epipoles() {
    // Sideways motion: the epipole is at infinity along x; forward: at the principal point.
    // Small baselines and long focal lengths make F badly scaled; the reference is K·t.
    for (tx, tz, f_px) in [
        (1e-3, 0.0, 5000.0),
        (0.0, -1e-3, 5000.0),
        (0.3, 1e-6, 800.0),
    ] {
        let mut cam = episervo::geometry::synthetic::default_camera();
        cam.fx = f_px;
        cam.fy = f_px;
        let m = Motion::general(Vector3::new(0.1, 1.0, 0.0), 0.05, Vector3::new(tx, 0.0, tz));
        let f = m.fundamental(&cam);
        let rank2 = enforce_rank2(&f).unwrap();
        for (est, truth) in [
            (epipole_current(&rank2).unwrap(), m.epipole_current(&cam)),
            (epipole_desired(&rank2).unwrap(), m.epipole_desired(&cam)),
        ] {
            let angle = direction_angle(&cam.k_inv(), &est, &truth);
            assert!(angle < 1e-9, "t=({tx},{tz}) f={f_px}: {angle}");
        }
    }
}

#[test]
fn seven_point_has_the_true_solution_among_its_roots() {
    for (name, motion) in named_motions() {
        let s = exact(motion, 7);
        let sols = seven_point(&s.current, &s.desired).unwrap();
        assert!(!sols.is_empty() && sols.len() <= 3, "{name}");
        let best = sols
            .iter()
            .map(|f| sign_free_diff(f, &s.f_true))
            .fold(f64::INFINITY, f64::min);
        assert!(best < 1e-7, "{name}: {best}");
        for f in &sols {
            assert!(f.determinant().abs() < 1e-9);
        }
    }
}

#[test]
fn homography_from_a_plane() {
    let motion = Motion::planar(0.1, 0.3, -0.2);
    let mut spec = SceneSpec::new(motion, 30, 0.0, 5);
    spec.noise_px = 0.0;
    spec.structure = Structure::DominantPlane {
        normal: Vector3::new(0.1, -0.2, 1.0).normalize(),
        distance_m: 4.0,
        on_plane: 30,
        near_m: 2.0,
        far_m: 8.0,
    };
    let s = spec.generate();
    let h4 = four_point(&s.current[..4], &s.desired[..4]).unwrap();
    let hn = dlt(&s.current, &s.desired, None).unwrap();
    for h in [h4, hn] {
        for i in 0..30 {
            assert!(transfer_error_sq(&h, s.current[i], s.desired[i]) < 1e-12);
        }
    }
    // Collinear points do not give a homography.
    let line: Vec<[f64; 2]> = (0..4).map(|i| [i as f64 * 10.0, i as f64 * 5.0]).collect();
    assert!(four_point(&line, &s.desired[..4]).is_err());
}

#[test]
fn eight_point_on_noisy_data_is_close() {
    let s = SceneSpec::new(named_motions()[3].1, 500, 0.0, 2).generate();
    let f = eight_point(&s.current, &s.desired).unwrap();
    let mean = |f: &Matrix3<f64>| {
        (0..s.current.len())
            .map(|i| sampson_sq(f, s.current[i], s.desired[i]).sqrt())
            .sum::<f64>()
            / s.current.len() as f64
    };
    assert!(
        mean(&f) <= mean(&s.f_true) * 1.02,
        "{} vs {}",
        mean(&f),
        mean(&s.f_true)
    );
}
