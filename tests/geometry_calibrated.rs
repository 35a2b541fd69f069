//! The calibrated path (issue 10): lens distortion, calibration files, the essential matrix
//! and the relative pose. Fast tests only; the EuRoC and synthetic measurements over seeds are
//! `#[ignore]`d (docs/benchmarks.md says how to run them).

mod common;

use std::path::Path;

use episervo::geometry::calibration::{opencv_yaml, parse_calibration, read_calibration};
use episervo::geometry::{CalibratedCamera, Distortion, PinholeCamera};
use episervo::Error;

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

