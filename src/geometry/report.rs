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
    pub current: Vec<[f64; 2]>,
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
