//! JSON in and out of two-view fits, shared by `episervo fit` and `episervo estimate`.
//!
//! Input: `{"current": [[x, y], ...], "desired": [[x, y], ...]}` (pixels). Output: see
//! [`two_view_json`].

use std::path::Path;

use nalgebra::{Matrix3, Vector3};
use serde_json::{json, Value};

use super::ransac::{Degeneracy, TwoView};
use super::scorer::ModelKind;
use crate::{Error, Result};

/// The correspondence file format.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct CorrespondenceFile {
    /// Pixels in the current image (px), `current[i] ↔ desired[i]`.
    pub current: Vec<[f64; 2]>,
    /// The matching pixels in the desired image (px).
    pub desired: Vec<[f64; 2]>,
}

/// Reads a correspondence file; `Error::Io` or `Error::Json` naming the file.
pub fn read_correspondences(path: &Path) -> Result<CorrespondenceFile> {
    let text = std::fs::read_to_string(path).map_err(|source| Error::Io {
        path: path.to_path_buf(),
        source,
    })?;
    parse_correspondences(&text).map_err(|message| Error::Json {
        path: path.to_path_buf(),
        message,
    })
}

/// Parses the correspondence format; the message says what is wrong.
pub fn parse_correspondences(text: &str) -> std::result::Result<CorrespondenceFile, String> {
    serde_json::from_str::<CorrespondenceFile>(text).map_err(|e| e.to_string())
}

fn rows(m: &Matrix3<f64>) -> Value {
    json!([
        [m[(0, 0)], m[(0, 1)], m[(0, 2)]],
        [m[(1, 0)], m[(1, 1)], m[(1, 2)]],
        [m[(2, 0)], m[(2, 1)], m[(2, 2)]],
    ])
}

fn vector(v: &Option<Vector3<f64>>) -> Value {
    match v {
        Some(v) => json!([v[0], v[1], v[2]]),
        None => Value::Null,
    }
}

/// The JSON of a fit: `model`, `F` or `H` (three rows), `epipole_current`, `epipole_desired`
/// (unit homogeneous, or null when the degeneracy makes them undefined), `homography` (the
/// dominant one of a planar / rotation verdict, or null), `inliers` (input order),
/// `num_inliers`, `cost`, `iterations`, `degeneracy`, `timings_ms`, `scorer`, and the
/// first-order uncertainty of the epipoles (null where not computed): `epipole_current_std_deg`,
/// `epipole_desired_std_deg` (angular standard deviations, degrees) and
/// `epipole_current_pixel_cov`, `epipole_desired_pixel_cov` (2×2, px², null where the epipole
/// is at infinity).
pub fn two_view_json(fit: &TwoView) -> Value {
    let u = fit.uncertainty.as_ref();
    let cov = |m: Option<&nalgebra::Matrix2<f64>>| match m {
        Some(m) => json!([[m[(0, 0)], m[(0, 1)]], [m[(1, 0)], m[(1, 1)]]]),
        None => Value::Null,
    };
    let key = match fit.model {
        ModelKind::Fundamental => "F",
        ModelKind::Homography => "H",
    };
    let mut out = json!({
        "model": fit.model.as_str(),
        "epipole_current": vector(&fit.epipole_current),
        "epipole_desired": vector(&fit.epipole_desired),
        "homography": fit.homography.as_ref().map(rows).unwrap_or(Value::Null),
        "inliers": fit.inliers,
        "num_inliers": fit.num_inliers,
        "cost": fit.cost,
        "iterations": fit.iterations,
        "degeneracy": fit.degeneracy.as_str(),
        "timings_ms": fit.timings,
        "scorer": fit.scorer,
        "epipole_current_std_deg": u.map(|u| u.current_std_deg),
        "epipole_desired_std_deg": u.map(|u| u.desired_std_deg),
        "epipole_current_pixel_cov": cov(u.and_then(|u| u.current_pixel_cov.as_ref())),
        "epipole_desired_pixel_cov": cov(u.and_then(|u| u.desired_pixel_cov.as_ref())),
    });
    out[key] = rows(&fit.matrix);
    out
}

/// A few lines for people.
pub fn two_view_text(fit: &TwoView) -> String {
    let m = &fit.matrix;
    let mut s = format!(
        "model: {}\n{}:\n",
        fit.model.as_str(),
        if fit.model == ModelKind::Fundamental {
            "F"
        } else {
            "H"
        }
    );
    for r in 0..3 {
        s += &format!(
            "  [{:+.6e} {:+.6e} {:+.6e}]\n",
            m[(r, 0)],
            m[(r, 1)],
            m[(r, 2)]
        );
    }
    let epi = |v: &Option<Vector3<f64>>| match v {
        Some(v) if v[2].abs() > 1e-12 => format!(
            "[{:.6} {:.6} {:.6}] (pixel {:.2}, {:.2})",
            v[0],
            v[1],
            v[2],
            v[0] / v[2],
            v[1] / v[2]
        ),
        Some(v) => format!("[{:.6} {:.6} {:.6}] (at infinity)", v[0], v[1], v[2]),
        None => "undefined".to_string(),
    };
    s += &format!("epipole_current: {}\n", epi(&fit.epipole_current));
    s += &format!("epipole_desired: {}\n", epi(&fit.epipole_desired));
    if let Some(u) = &fit.uncertainty {
        s += &format!(
            "epipole std: current {:.3} deg, desired {:.3} deg\n",
            u.current_std_deg, u.desired_std_deg
        );
    }
    s += &format!(
        "inliers: {} of {}\niterations: {}\ndegeneracy: {}{}\nscorer: {}\ntotal: {:.3} ms\n",
        fit.num_inliers,
        fit.inliers.len(),
        fit.iterations,
        fit.degeneracy.as_str(),
        match fit.degeneracy {
            Degeneracy::None => "",
            Degeneracy::PlanarScene => " (F not determined: the inliers fit one homography)",
            Degeneracy::PureRotation => " (zero baseline: epipoles do not exist)",
            Degeneracy::TooFewMatches => " (too few inliers to trust the model)",
        },
        fit.scorer,
        fit.timings.total_ms
    );
    s
}

/// The JSON of an essential-matrix fit: [`two_view_json`] of its RANSAC result with the
/// pixel-space quantities put back in undistorted pixels (`F`, the epipoles as unit
/// pixel-homogeneous vectors, the dominant homography), plus `E`, `R` (three rows), unit `t`
/// (`X_desired = R·X_current + t`), the count in front of both cameras and the cameras.
pub fn essential_json(
    fit: &super::essential::EssentialFit,
    camera_current: &super::distortion::CalibratedCamera,
    camera_desired: &super::distortion::CalibratedCamera,
) -> Value {
    let tv = &fit.two_view;
    let (kc, kd) = (camera_current.pinhole.k(), camera_desired.pinhole.k());
    let to_pixels = |k: &Matrix3<f64>, v: &Option<Vector3<f64>>| v.map(|v| (k * v).normalize());
    let mut out = two_view_json(tv);
    out["model"] = json!("essential");
    out["E"] = rows(&tv.matrix);
    out["F"] = rows(&fit.fundamental);
    out["epipole_current"] = vector(&to_pixels(&kc, &tv.epipole_current));
    out["epipole_desired"] = vector(&to_pixels(&kd, &tv.epipole_desired));
    out["homography"] = tv
        .homography
        .as_ref()
        .map(|h| rows(&(kd * h * camera_current.pinhole.k_inv())))
        .unwrap_or(Value::Null);
    out["threshold_normalised"] = json!(fit.threshold_normalised);
    match &fit.pose {
        Some(p) => {
            out["R"] = rows(&p.rotation);
            out["t"] = json!([p.translation[0], p.translation[1], p.translation[2]]);
            out["in_front"] = json!(p.in_front);
        }
        None => {
            out["R"] = Value::Null;
            out["t"] = Value::Null;
            out["in_front"] = Value::Null;
        }
    }
    out["camera_current"] = json!(camera_current);
    out["camera_desired"] = json!(camera_desired);
    out
}

/// The text of an essential-matrix fit: E, the pose, inliers and time.
pub fn essential_text(fit: &super::essential::EssentialFit) -> String {
    let tv = &fit.two_view;
    let mut s = String::from("model: essential\nE:\n");
    let mat = |s: &mut String, m: &Matrix3<f64>| {
        for r in 0..3 {
            *s += &format!(
                "  [{:+.6e} {:+.6e} {:+.6e}]\n",
                m[(r, 0)],
                m[(r, 1)],
                m[(r, 2)]
            );
        }
    };
    mat(&mut s, &tv.matrix);
    match &fit.pose {
        Some(p) => {
            let angle = nalgebra::Rotation3::from_matrix_unchecked(p.rotation).angle();
            s += &format!(
                "R (X_desired = R X_current + t), {:.4} deg:\n",
                angle.to_degrees()
            );
            mat(&mut s, &p.rotation);
            s += &format!(
                "t (unit): [{:.6} {:.6} {:.6}]\nin front of both cameras: {}\n",
                p.translation[0], p.translation[1], p.translation[2], p.in_front
            );
        }
        None => s += "pose: undefined\n",
    }
    s += &format!(
        "inliers: {} of {}\niterations: {}\ndegeneracy: {}\nscorer: {}\ntotal: {:.3} ms\n",
        tv.num_inliers,
        tv.inliers.len(),
        tv.iterations,
        tv.degeneracy.as_str(),
        tv.scorer,
        tv.timings.total_ms
    );
    s
}
