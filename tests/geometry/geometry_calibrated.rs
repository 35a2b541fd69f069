//! The calibrated path (issue 10): lens distortion, calibration files, the essential matrix
//! and the relative pose. Fast tests only; the measurements over seeds (EuRoC, the synthetic
//! matrix, times beside OpenCV) are `scripts/peers/essential.py` and `benches/geometry.rs`
//! (docs/benchmarks.md).

use crate::common;

use std::path::Path;

use episervo::geometry::calibration::{opencv_yaml, parse_calibration, read_calibration};
use episervo::geometry::essential::{estimate_essential, recover_pose, refine_essential};
use episervo::geometry::gold_standard::MlLoss;
use episervo::geometry::scorer::CpuScorer;
use episervo::geometry::synthetic::{Motion, SceneSpec};
use episervo::geometry::{CalibratedCamera, Distortion, PinholeCamera, RansacConfig};
use episervo::Error;
use nalgebra::{Matrix3, Rotation3, Vector3};

fn euroc() -> CalibratedCamera {
    CalibratedCamera::new(
        PinholeCamera::new(458.654, 457.296, 367.215, 248.375, 752, 480).unwrap(),
        Distortion::RadialTangential {
            k1: -0.28340811,
            k2: 0.07395907,
            p1: 0.00019359,
            p2: 1.76187114e-05,
            k3: 0.0,
        },
    )
    .unwrap()
}

fn fisheye() -> CalibratedCamera {
    CalibratedCamera::new(
        PinholeCamera::new(380.0, 381.0, 376.5, 240.2, 752, 480).unwrap(),
        Distortion::Equidistant {
            k1: -0.0135,
            k2: 0.0211,
            k3: -0.0152,
            k4: 0.0041,
        },
    )
    .unwrap()
}

fn grid(width: f64, height: f64, nx: usize, ny: usize) -> Vec<[f64; 2]> {
    let mut out = Vec::new();
    for j in 0..ny {
        for i in 0..nx {
            out.push([
                -0.5 + width * i as f64 / (nx - 1) as f64,
                -0.5 + height * j as f64 / (ny - 1) as f64,
            ]);
        }
    }
    out
}

fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
}

#[test]
fn undistort_inverts_distort_over_the_image() {
    for cam in [euroc(), fisheye()] {
        let mut worst = 0.0f64;
        // Ideal pixels over the image → lens → back; and raw pixels over the image → back → lens.
        for p in grid(752.0, 480.0, 33, 21) {
            let raw = cam.distort_pixel(p);
            worst = worst.max(dist(cam.undistort_pixel(raw).unwrap(), p));
            let ideal = cam.undistort_pixel(p).unwrap();
            worst = worst.max(dist(cam.distort_pixel(ideal), p));
        }
        assert!(
            worst < 1e-6,
            "{:?}: round trip off by {worst:e} px",
            cam.distortion
        );
    }
}

/// Raw pixel → ideal pixel (P = K), computed once with OpenCV 5.1.0 by
/// `scripts/peers/undistort_reference.py` (`cv2.undistortPoints` and
/// `cv2.fisheye.undistortPoints`, criteria COUNT + EPS, 200, 1e-15: OpenCV's default 5
/// iterations stop 0.54 px short at the EuRoC lens's corners).
const OPENCV_PLUMB_BOB: [([f64; 2], [f64; 2]); 20] = [
    ([0.0000, 0.0000], [-135.811859268, -92.059643765]),
    ([187.7500, 0.0000], [156.889108705, -42.766490565]),
    ([375.5000, 0.0000], [376.339698322, -25.303887327]),
    ([563.2500, 0.0000], [599.889728103, -46.501197412]),
    ([751.0000, 0.0000], [894.107350970, -92.856655280]),
    ([0.0000, 159.6667], [-107.510472996, 133.568346314]),
    ([187.7500, 159.6667], [176.789631586, 154.229767761]),
    ([375.5000, 159.6667], [375.591506752, 158.680026430]),
    ([563.2500, 159.6667], [577.340716388, 153.265424404]),
    ([751.0000, 159.6667], [873.556099427, 131.185776384]),
    ([0.0000, 319.3333], [-104.857433195, 339.468046461]),
    ([187.7500, 319.3333], [177.692127923, 323.290958089]),
    ([375.5000, 319.3333], [375.557412113, 319.824568131]),
    ([563.2500, 319.3333], [576.315133297, 324.041011327]),
    ([751.0000, 319.3333], [871.148425536, 341.404985252]),
    ([0.0000, 479.0000], [-133.491168269, 562.625165881]),
    ([187.7500, 479.0000], [160.644224468, 513.771365460]),
    ([375.5000, 479.0000], [376.198699015, 498.493621929]),
    ([563.2500, 479.0000], [595.652851110, 517.065638406]),
    ([751.0000, 479.0000], [892.950485718, 564.095983127]),
];
const OPENCV_EQUIDISTANT: [([f64; 2], [f64; 2]); 20] = [
    ([0.0000, 0.0000], [-398.388258723, -254.164302112]),
    ([187.7500, 0.0000], [131.793058001, -71.209840891]),
    ([375.5000, 0.0000], [375.337956618, -38.922820385]),
    ([563.2500, 0.0000], [618.016038324, -70.440708998]),
    ([751.0000, 0.0000], [1140.574298878, -249.868482218]),
    ([0.0000, 159.6667], [-224.067375977, 111.738664864]),
    ([187.7500, 159.6667], [166.351000842, 150.536427026]),
    ([375.5000, 159.6667], [375.484244286, 158.397806467]),
    ([563.2500, 159.6667], [583.998282036, 150.719259367]),
    ([751.0000, 159.6667], [970.047360666, 112.562223109]),
    ([0.0000, 319.3333], [-223.493848139, 366.307604735]),
    ([187.7500, 319.3333], [166.478080330, 328.251573915]),
    ([375.5000, 319.3333], [375.484795962, 320.536479513]),
    ([563.2500, 319.3333], [583.873116531, 328.072160401]),
    ([751.0000, 319.3333], [969.485088318, 365.500097879]),
    ([0.0000, 479.0000], [-395.382128066, 729.776234216]),
    ([187.7500, 479.0000], [132.330080810, 549.115373259]),
    ([375.5000, 479.0000], [375.340175788, 517.166021891]),
    ([563.2500, 479.0000], [617.487699168, 548.354551867]),
    ([751.0000, 479.0000], [1137.639591085, 725.540812687]),
];

#[test]
fn undistortion_agrees_with_opencv() {
    for (cam, table) in [
        (euroc(), &OPENCV_PLUMB_BOB),
        (fisheye(), &OPENCV_EQUIDISTANT),
    ] {
        for (raw, ideal) in table.iter() {
            let ours = cam.undistort_pixel(*raw).unwrap();
            assert!(
                dist(ours, *ideal) < 1e-3,
                "{:?} at {raw:?}: {ours:?} vs OpenCV {ideal:?}",
                cam.distortion
            );
        }
    }
}

#[test]
fn calibration_files_read_write_and_name_the_bad_field() {
    let opencv = read_calibration(&common::data("euroc_mh01_cam0.yaml")).unwrap();
    let ros = read_calibration(&common::data("euroc_mh01_cam0_ros.yaml")).unwrap();
    assert_eq!(opencv, euroc());
    assert_eq!(ros, euroc());
    for cam in [euroc(), fisheye()] {
        let text = opencv_yaml(&cam);
        assert!(text.starts_with("%YAML:1.0\n"));
        assert_eq!(parse_calibration(&text, Path::new("w.yaml")).unwrap(), cam);
    }
    let good = std::fs::read_to_string(common::data("euroc_mh01_cam0_ros.yaml")).unwrap();
    let cases = [
        (good.replace("image_width: 752\n", ""), "image_width"),
        (
            good.replace("457.296, 248.375,", "457.296,"),
            "camera_matrix.data",
        ),
        (
            good.replace("plumb_bob", "rational_polynomial"),
            "distortion_model",
        ),
        (
            good.replace("-0.28340811", "-0.28x"),
            "distortion_coefficients.data",
        ),
        (
            good.replace("0.0, 0.0, 1.0]", "0.0, 0.0, 2.0]"),
            "camera_matrix",
        ),
        (
            good.replace("[-0.28340811", "-0.28340811"),
            "distortion_coefficients.data",
        ),
    ];
    for (text, field) in cases {
        match parse_calibration(&text, Path::new("bad.yaml")) {
            Err(Error::Calibration { field: f, path, .. }) => {
                assert_eq!(f, field);
                assert_eq!(path, Path::new("bad.yaml"));
            }
            other => panic!("{field}: expected a calibration error, got {other:?}"),
        }
    }
    assert!(matches!(
        read_calibration(Path::new("/nonexistent/cam.yaml")),
        Err(Error::Io { .. })
    ));
}

fn angle_deg(a: &Matrix3<f64>, b: &Matrix3<f64>) -> f64 {
    Rotation3::from_matrix_unchecked(a.transpose() * b)
        .angle()
        .to_degrees()
}

fn direction_deg(a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
    a.normalize()
        .dot(&b.normalize())
        .clamp(-1.0, 1.0)
        .acos()
        .to_degrees()
}

fn general_motion() -> Motion {
    Motion::general(
        Vector3::new(0.3, 1.0, 0.2),
        0.2,
        Vector3::new(0.25, -0.15, 0.4),
    )
}

/// Synthetic pixels seen through `cam`'s lens: the pinhole scene, each point distorted.
fn through_lens(cam: &CalibratedCamera, points: &[[f64; 2]]) -> Vec<[f64; 2]> {
    points.iter().map(|&p| cam.distort_pixel(p)).collect()
}

#[test]
fn essential_ransac_recovers_pose_through_a_lens() {
    let lens = euroc();
    let mut spec = SceneSpec::new(general_motion(), 300, 0.3, 11);
    spec.camera = lens.pinhole;
    let pair = spec.generate();
    let current = through_lens(&lens, &pair.current);
    let desired = through_lens(&lens, &pair.desired);
    let mut config = RansacConfig::default();
    config.seed = 3;
    let fit = estimate_essential(
        &current,
        &desired,
        &lens,
        &lens,
        &config,
        &mut CpuScorer::new(),
    )
    .unwrap();
    let pose = fit.pose.expect("a pose");
    let motion = general_motion();
    let r_err = angle_deg(&pose.rotation, motion.rotation.matrix());
    let t_err = direction_deg(&pose.translation, &motion.translation);
    assert!(r_err < 0.1 && t_err < 1.0, "R {r_err}°, t {t_err}°");
    // The convention: x_dᵀ F x_c = 0 on undistorted pixels (a transposed F fails this).
    let f_true = motion.fundamental(&lens.pinhole);
    assert!(
        (fit.fundamental - f_true)
            .norm()
            .min((fit.fundamental + f_true).norm())
            < 0.05
    );
    let e = fit.two_view.matrix;
    let sv = e.svd(false, false).singular_values;
    assert!(
        (sv[0] - sv[1]).abs() < 1e-9 && sv[2] < 1e-9,
        "E not essential: {sv}"
    );
    let truth = pair.is_inlier.iter().filter(|&&b| b).count();
    assert!(fit.two_view.num_inliers as f64 > 0.9 * truth as f64);
    assert!(pose.in_front * 10 >= fit.two_view.num_inliers * 9);
    // Without the lens model the same RANSAC on raw pixels is biased.
    let raw = CalibratedCamera::pinhole(lens.pinhole);
    let biased = estimate_essential(
        &current,
        &desired,
        &raw,
        &raw,
        &config,
        &mut CpuScorer::new(),
    )
    .unwrap();
    if let Some(p) = biased.pose {
        assert!(direction_deg(&p.translation, &motion.translation) > t_err);
    }
}

#[test]
fn refinement_keeps_e_essential_and_lowers_the_error() {
    let motion = general_motion();
    let mut spec = SceneSpec::new(motion, 200, 0.0, 5);
    spec.noise_px = 0.5;
    let pair = spec.generate();
    let cam = CalibratedCamera::pinhole(spec.camera);
    let c = cam.normalise_all(&pair.current).unwrap();
    let d = cam.normalise_all(&pair.desired).unwrap();
    // Start from the truth perturbed by a small rotation.
    let tilt = Rotation3::from_euler_angles(0.01, -0.008, 0.005);
    let start = motion.translation.cross_matrix() * motion.rotation.matrix() * tilt.matrix();
    let start = start / start.norm();
    let refined = refine_essential(&start, &c, &d, 30, MlLoss::Squared).unwrap();
    let cost = |e: &Matrix3<f64>| -> f64 {
        c.iter()
            .zip(&d)
            .map(|(&a, &b)| episervo::geometry::distances::sampson_sq(e, a, b))
            .sum()
    };
    assert!(cost(&refined) < 0.1 * cost(&start));
    let sv = refined.svd(false, false).singular_values;
    assert!((sv[0] - sv[1]).abs() < 1e-12 && sv[2] < 1e-12);
    let pose = recover_pose(&refined, &c, &d).unwrap();
    assert!(angle_deg(&pose.rotation, motion.rotation.matrix()) < 0.1);
    assert!(direction_deg(&pose.translation, &motion.translation) < 1.0);
}

#[test]
fn essential_input_errors_are_typed() {
    let cam = euroc();
    let c = vec![[10.0, 10.0]; 3];
    let config = RansacConfig::default();
    let got = estimate_essential(&c, &c, &cam, &cam, &config, &mut CpuScorer::new());
    assert!(
        matches!(got, Err(Error::TooFewCorrespondences { .. })),
        "{got:?}"
    );
    let mut c = grid(700.0, 400.0, 5, 4);
    c[3] = [f64::NAN, 1.0];
    let got = estimate_essential(&c, &c, &cam, &cam, &config, &mut CpuScorer::new());
    assert!(matches!(got, Err(Error::InvalidInput(_))), "{got:?}");
    let e = Matrix3::from_element(f64::NAN);
    assert!(recover_pose(&e, &c[..2], &c[..2]).is_err());
}

/// The GPU scorer scores E hypotheses (F of normalised coordinates, threshold / f) exactly as
/// the CPU scorer, and RANSAC with either returns the same E.
#[cfg(feature = "gpu")]
mod gpu {
    use std::sync::Arc;

    use episervo::geometry::five_point::five_point;
    use episervo::geometry::rng::CounterRng;
    use episervo::geometry::scorer::{HypothesisScorer, ModelKind, PreparedCorrespondences};
    use episervo::vision::scorer_gpu::GpuScorer;

    use super::*;

    #[test]
    fn gpu_and_cpu_scorers_agree_on_essential_hypotheses() {
        let Some(ctx) = common::gpu() else { return };
        let lens = euroc();
        let mut spec = SceneSpec::new(general_motion(), 400, 0.4, 21);
        spec.camera = lens.pinhole;
        let pair = spec.generate();
        let current = lens
            .normalise_all(&through_lens(&lens, &pair.current))
            .unwrap();
        let desired = lens
            .normalise_all(&through_lens(&lens, &pair.desired))
            .unwrap();
        let prepared = PreparedCorrespondences::new(&current, &desired).unwrap();
        let mut rng = CounterRng::new(9, 1);
        let mut models = Vec::new();
        while models.len() < 300 {
            let mut pick = [0usize; 5];
            rng.distinct(current.len(), &mut pick);
            let c: [[f64; 2]; 5] = std::array::from_fn(|k| current[pick[k]]);
            let d: [[f64; 2]; 5] = std::array::from_fn(|k| desired[pick[k]]);
            models.extend(five_point(&c, &d));
        }
        let centred: Vec<[f32; 9]> = models
            .iter()
            .map(|m| prepared.centred_model(ModelKind::Fundamental, m))
            .collect();
        let threshold = 1.0 / lens.mean_focal_px();
        let mut cpu = CpuScorer::new();
        let mut gpu = GpuScorer::new(Arc::new(ctx)).unwrap();
        cpu.set_correspondences(&prepared).unwrap();
        gpu.set_correspondences(&prepared).unwrap();
        let a = cpu
            .score(ModelKind::Fundamental, &centred, threshold)
            .unwrap();
        let b = gpu
            .score(ModelKind::Fundamental, &centred, threshold)
            .unwrap();
        assert_eq!(a, b);
        assert!(a.iter().any(|s| s.inliers as usize > current.len() / 2));
        let config = RansacConfig::default();
        let raw_c = through_lens(&lens, &pair.current);
        let raw_d = through_lens(&lens, &pair.desired);
        let on_cpu = estimate_essential(&raw_c, &raw_d, &lens, &lens, &config, &mut cpu).unwrap();
        let on_gpu = estimate_essential(&raw_c, &raw_d, &lens, &lens, &config, &mut gpu).unwrap();
        assert_eq!(on_cpu.two_view.matrix, on_gpu.two_view.matrix);
        assert_eq!(on_cpu.two_view.inliers, on_gpu.two_view.inliers);
        assert_eq!(on_cpu.pose, on_gpu.pose);
    }
}

#[cfg(feature = "cli")]
fn episervo(args: &[&str]) -> std::process::Output {
    std::process::Command::new(env!("CARGO_BIN_EXE_episervo"))
        .args(args)
        .output()
        .unwrap()
}

/// `estimate --model essential` on the EuRoC pair: the documented fields, a pose close to the
/// ground truth (data/README.md: unit t ±(0.2422, −0.2330, 0.9418), rotation 2.7021°).
#[cfg(feature = "cli")]
#[test]
fn cli_estimate_essential_on_the_euroc_pair() {
    let (f1, f2) = (
        common::data("euroc_mh01_frame1.png"),
        common::data("euroc_mh01_frame2.png"),
    );
    let cam = common::data("euroc_mh01_cam0.yaml");
    let (f1, f2, cam) = (
        f1.to_str().unwrap(),
        f2.to_str().unwrap(),
        cam.to_str().unwrap(),
    );
    let out = episervo(&[
        "estimate",
        f1,
        f2,
        "--camera",
        cam,
        "--model",
        "essential",
        "--json",
        "--backend",
        "cpu",
    ]);
    let v = common::json_stdout(&out);
    assert_eq!(v["model"], "essential");
    assert_eq!(v["undistorted"], true);
    assert_eq!(
        v["camera_current"]["distortion"]["model"],
        "radial_tangential"
    );
    let m3 = |key: &str| -> Matrix3<f64> {
        let rows = v[key].as_array().unwrap();
        assert_eq!(rows.len(), 3, "{key}");
        Matrix3::from_fn(|r, c| rows[r][c].as_f64().unwrap())
    };
    let (r, e, f) = (m3("R"), m3("E"), m3("F"));
    assert!((r.transpose() * r - Matrix3::identity()).norm() < 1e-9);
    let t: Vec<f64> = v["t"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect();
    let t = Vector3::new(t[0], t[1], t[2]);
    assert!((t.norm() - 1.0).abs() < 1e-9);
    let truth = Vector3::new(0.2422, -0.2330, 0.9418);
    let t_err = t
        .normalize()
        .dot(&truth.normalize())
        .abs()
        .acos()
        .to_degrees();
    let angle = Rotation3::from_matrix_unchecked(r).angle().to_degrees();
    assert!(t_err < 3.0, "translation direction {t_err}°");
    assert!((angle - 2.7021).abs() < 0.5, "rotation angle {angle}°");
    // F = K⁻ᵀ E K⁻¹ of the undistorted pixels.
    let k = read_calibration(Path::new(cam)).unwrap().pinhole;
    let f_from_e = k.k_inv().transpose() * e * k.k_inv();
    let f_from_e = f_from_e / f_from_e.norm();
    assert!((f - f_from_e).norm().min((f + f_from_e).norm()) < 1e-9);
    // F with the camera is fitted on undistorted pixels.
    let out = episervo(&[
        "estimate",
        f1,
        f2,
        "--camera",
        cam,
        "--json",
        "--backend",
        "cpu",
    ]);
    let v = common::json_stdout(&out);
    assert_eq!(
        (v["model"].as_str(), v["undistorted"].as_bool()),
        (Some("fundamental"), Some(true))
    );
}

#[cfg(feature = "cli")]
#[test]
fn cli_calibrated_errors() {
    let (f1, f2) = (
        common::data("euroc_mh01_frame1.png"),
        common::data("euroc_mh01_frame2.png"),
    );
    let (f1, f2) = (f1.to_str().unwrap(), f2.to_str().unwrap());
    let out = episervo(&[
        "estimate",
        f1,
        f2,
        "--model",
        "essential",
        "--backend",
        "cpu",
    ]);
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--camera"));
    let dir = std::env::temp_dir().join(format!("episervo_calib_{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let bad = dir.join("bad.yaml");
    std::fs::write(&bad, "image_width: 752\nimage_height: 480\n").unwrap();
    let out = episervo(&["estimate", f1, f2, "--camera", bad.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(1));
    let msg = String::from_utf8_lossy(&out.stderr);
    assert!(
        msg.contains("camera_matrix") && msg.contains("bad.yaml"),
        "{msg}"
    );
    // A camera calibrated at another size than the images.
    let other = dir.join("other.yaml");
    let text = std::fs::read_to_string(common::data("euroc_mh01_cam0.yaml")).unwrap();
    std::fs::write(&other, text.replace("image_width: 752", "image_width: 640")).unwrap();
    let out = episervo(&["estimate", f1, f2, "--camera", other.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("calibrated at 640x480"));
    std::fs::remove_dir_all(&dir).ok();
}
