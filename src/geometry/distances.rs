//! Residuals in pixels (f64): Sampson distance, symmetric epipolar distance, homography
//! transfer error, and epipolar lines. Convention `x_dᵀ F x_c = 0` (see `fundamental`).

use nalgebra::{Matrix3, Vector3};

#[inline]
fn h(p: [f64; 2]) -> Vector3<f64> {
    Vector3::new(p[0], p[1], 1.0)
}

/// Epipolar line `F · x_current` in the desired image (homogeneous a·x + b·y + c = 0).
#[inline]
pub fn epipolar_line_desired(f: &Matrix3<f64>, current: [f64; 2]) -> Vector3<f64> {
    f * h(current)
}

/// Epipolar line `Fᵀ · x_desired` in the current image.
#[inline]
pub fn epipolar_line_current(f: &Matrix3<f64>, desired: [f64; 2]) -> Vector3<f64> {
    f.transpose() * h(desired)
}

/// The epipolar residual e = x_dᵀ F x_c and its squared gradient
/// g = (F x_c)₀² + (F x_c)₁² + (Fᵀ x_d)₀² + (Fᵀ x_d)₁², the two parts of the Sampson distance
/// e²/g (written out: the callers in loops over all points want the parts, not a division).
#[inline]
pub fn sampson_parts(f: &Matrix3<f64>, current: [f64; 2], desired: [f64; 2]) -> (f64, f64) {
    let [xc, yc] = current;
    let [xd, yd] = desired;
    let l0 = f[(0, 0)] * xc + f[(0, 1)] * yc + f[(0, 2)];
    let l1 = f[(1, 0)] * xc + f[(1, 1)] * yc + f[(1, 2)];
    let l2 = f[(2, 0)] * xc + f[(2, 1)] * yc + f[(2, 2)];
    let m0 = f[(0, 0)] * xd + f[(1, 0)] * yd + f[(2, 0)];
    let m1 = f[(0, 1)] * xd + f[(1, 1)] * yd + f[(2, 1)];
    let e = xd * l0 + yd * l1 + l2;
    (e, l0 * l0 + l1 * l1 + m0 * m0 + m1 * m1)
}

/// Squared Sampson distance (first-order geometric error, px²):
/// e² / ((F x_c)₀² + (F x_c)₁² + (Fᵀ x_d)₀² + (Fᵀ x_d)₁²). Infinite when the gradient vanishes.
#[inline]
pub fn sampson_sq(f: &Matrix3<f64>, current: [f64; 2], desired: [f64; 2]) -> f64 {
    let (e, g) = sampson_parts(f, current, desired);
    if g > 0.0 {
        e * e / g
    } else {
        f64::INFINITY
    }
}

/// Sampson distance in pixels.
#[inline]
pub fn sampson(f: &Matrix3<f64>, current: [f64; 2], desired: [f64; 2]) -> f64 {
    sampson_sq(f, current, desired).sqrt()
}

/// Squared symmetric epipolar distance: the sum of the squared point-to-line distances in
/// both images.
pub fn symmetric_epipolar_sq(f: &Matrix3<f64>, current: [f64; 2], desired: [f64; 2]) -> f64 {
    let l = epipolar_line_desired(f, current);
    let m = epipolar_line_current(f, desired);
    let e = h(desired).dot(&l);
    let gl = l[0] * l[0] + l[1] * l[1];
    let gm = m[0] * m[0] + m[1] * m[1];
    if gl > 0.0 && gm > 0.0 {
        e * e * (1.0 / gl + 1.0 / gm)
    } else {
        f64::INFINITY
    }
}

/// Squared transfer error ‖x_d − π(H x_c)‖² in the desired image; infinite when H maps the
/// point to w ≤ 0.
pub fn transfer_error_sq(hm: &Matrix3<f64>, current: [f64; 2], desired: [f64; 2]) -> f64 {
    let p = hm * h(current);
    if !(p[2] > 0.0) {
        return f64::INFINITY;
    }
    let (u, v) = (p[0] / p[2], p[1] / p[2]);
    (u - desired[0]).powi(2) + (v - desired[1]).powi(2)
}

/// Distance of a pixel to a homogeneous line.
pub fn point_line_distance(line: &Vector3<f64>, p: [f64; 2]) -> f64 {
    let n = (line[0] * line[0] + line[1] * line[1]).sqrt();
    if n > 0.0 {
        (line[0] * p[0] + line[1] * p[1] + line[2]).abs() / n
    } else {
        f64::INFINITY
    }
}
