//! Image measurements shared by the mobile-robot laws, each a thin layer over `geometry`:
//! epipoles from a robustly estimated F, the rotation left to the auto-epipolar condition from
//! the bitangent determinant cost, and robust feature centroids and scales.

use nalgebra::{Matrix3, Vector3};

use crate::geometry;
use crate::geometry::bitangent::Bitangents;

/// Epipoles of the current and desired images (pixels, homogeneous unit vectors).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Epipoles {
    /// Epipole in the current image: `F · e_current = 0`.
    pub current: nalgebra::Vector3<f64>,
    /// Epipole in the desired image: `Fᵀ · e_desired = 0`.
    pub desired: nalgebra::Vector3<f64>,
    /// Inliers of the RANSAC fit of F.
    pub inliers: usize,
}

/// Epipoles of the pair from F estimated by RANSAC in the geometry module (LO-RANSAC with a
/// Tukey-IRLS refit, so false matches are rejected and the epipoles are refined on the
/// inliers); `None` when F is degenerate (planar scene, no baseline, too few inliers).
pub fn epipoles(current: &[[f64; 2]], desired: &[[f64; 2]], seed: u64) -> Option<Epipoles> {
    let config = geometry::RansacConfig {
        threshold_px: 1.5,
        confidence: 0.995,
        max_iterations: 400,
        batch_size: 64,
        seed,
        min_inliers: 8,
        // Short local optimisation: this runs at every control step, and the closed loop
        // filters what little accuracy a longer refit would add.
        lo_schedule: vec![2.0; 3],
        lo_samples: 4,
        final_schedule: vec![2.0; 6],
        ml_cauchy_scale: None,
        uncertainty: false,
        ..Default::default()
    };
    let two_view = geometry::estimate_fundamental(current, desired, &config).ok()?;
    Some(Epipoles {
        current: two_view.epipole_current?,
        desired: two_view.epipole_desired?,
        inliers: two_view.num_inliers,
    })
}

/// Bitangents of the overlapped images from the geometry toolkit; `None` with fewer than 3.
pub fn bitangents(current: &[[f64; 2]], desired: &[[f64; 2]]) -> Option<Bitangents> {
    Bitangents::new(current, desired).ok()
}

/// How far the pair is from a pure translation (the auto-epipolar condition, all bitangents
/// through one point e): the RMS pixel distance of each current point from the line through
/// its desired point and e, for the best e. That is the Sampson-style error of the
/// pure-translation model F = \[e\]×, solved by reweighted least squares on the bitangents
/// (each weighted by its length, so short, noisy bitangents count little) and refitted on the
/// best 80 % so that a few false matches do not dominate. Returns the residual (px) and e
/// (unit homogeneous, in the toolkit's normalised frame `b.normalization`).
pub fn translation_residual(
    b: &Bitangents,
    current: &[[f64; 2]],
    desired: &[[f64; 2]],
) -> Option<(f64, Vector3<f64>)> {
    let n = b.source.len();
    if n < 4 {
        return None;
    }
    let pts: Vec<(Vector3<f64>, Vector3<f64>)> = b
        .source
        .iter()
        .map(|&i| {
            let c = b.normalization.apply(current[i]);
            let d = b.normalization.apply(desired[i]);
            (Vector3::new(c[0], c[1], 1.0), Vector3::new(d[0], d[1], 1.0))
        })
        .collect();
    let raw: Vec<Vector3<f64>> = pts.iter().map(|(c, d)| c.cross(d)).collect();
    let keep_count = (n * 4).div_ceil(5).max(4);
    let mut weights = vec![1.0; n];
    let mut keep: Vec<usize> = (0..n).collect();
    let mut e = Vector3::zeros();
    let mut r2 = vec![0.0; n];
    for _ in 0..5 {
        let mut m = Matrix3::zeros();
        for &i in &keep {
            m += weights[i] * raw[i] * raw[i].transpose();
        }
        let eig = nalgebra::SymmetricEigen::new(m);
        e = eig.eigenvectors.column(eig.eigenvalues.imin()).into_owned();
        for i in 0..n {
            let line = pts[i].1.cross(&e);
            let den = line[0] * line[0] + line[1] * line[1];
            if den > 1e-18 {
                r2[i] = raw[i].dot(&e).powi(2) / den;
                weights[i] = 1.0 / den;
            } else {
                r2[i] = f64::INFINITY;
                weights[i] = 0.0;
            }
        }
        let mut order: Vec<usize> = (0..n).collect();
        order.sort_by(|&a, &c| r2[a].total_cmp(&r2[c]));
        keep = order[..keep_count].to_vec();
    }
    let scale = b.normalization.transform[(0, 0)];
    let rms = (keep.iter().map(|&i| r2[i]).sum::<f64>() / keep_count as f64).sqrt() / scale;
    rms.is_finite().then_some((rms, e))
}

/// Pixels of the current image as they would be after yawing the camera by `yaw_rad`
/// (positive toward +x), for a camera with focal `focal_px` and principal point `centre`.
/// Points that would pass behind the camera are dropped together with their partner.
pub fn yaw_warp(
    current: &[[f64; 2]],
    desired: &[[f64; 2]],
    yaw_rad: f64,
    focal_px: f64,
    centre: [f64; 2],
) -> (Vec<[f64; 2]>, Vec<[f64; 2]>) {
    let (s, c) = yaw_rad.sin_cos();
    let mut out_c = Vec::with_capacity(current.len());
    let mut out_d = Vec::with_capacity(current.len());
    for (p, d) in current.iter().zip(desired) {
        let x = (p[0] - centre[0]) / focal_px;
        let y = (p[1] - centre[1]) / focal_px;
        // Camera-frame ray (x, y, 1) seen from a camera turned by yaw: x' = c·x − s, z' = s·x + c.
        let xr = c * x - s;
        let zr = s * x + c;
        if zr > 1e-3 {
            out_c.push([
                focal_px * xr / zr + centre[0],
                focal_px * y / zr + centre[1],
            ]);
            out_d.push(*d);
        }
    }
    (out_c, out_d)
}

/// The yaw (rad) that brings the pair to the auto-epipolar condition: the global minimiser of
/// `translation_residual` over virtual yaws within ±`max_yaw_rad` (a grid, then golden-section
/// refinement). `focal_px` and `centre` only shape the virtual rotation: at the true relative
/// yaw the residual is zero for any of them, so a rough guess still converges in closed loop.
/// Returns (yaw, residual now, residual at the yaw).
pub fn autoepipolar_yaw(
    current: &[[f64; 2]],
    desired: &[[f64; 2]],
    image_size: (u32, u32),
    focal_px: f64,
    centre: [f64; 2],
    max_yaw_rad: f64,
) -> Option<(f64, f64, f64)> {
    // Virtual yaws push peripheral points to huge coordinates, where every bitangent looks
    // parallel (a spurious minimum): only points that stay within one image size of the
    // image take part, and most must stay.
    let (w, h) = (image_size.0 as f64, image_size.1 as f64);
    let residual_at = |yaw: f64| -> f64 {
        let (c, d) = yaw_warp(current, desired, yaw, focal_px, centre);
        let (c, d): (Vec<[f64; 2]>, Vec<[f64; 2]>) = c
            .into_iter()
            .zip(d)
            .filter(|(p, _)| p[0] > -w && p[0] < 2.0 * w && p[1] > -h && p[1] < 2.0 * h)
            .unzip();
        if c.len() * 5 < current.len() * 3 {
            return f64::INFINITY;
        }
        bitangents(&c, &d)
            .and_then(|b| translation_residual(&b, &c, &d))
            .map_or(f64::INFINITY, |r| r.0)
    };
    let now = residual_at(0.0);
    if !now.is_finite() {
        return None;
    }
    let samples = 120;
    let step = 2.0 * max_yaw_rad / samples as f64;
    let mut best = (0.0, now);
    for k in 0..=samples {
        let yaw = -max_yaw_rad + k as f64 * step;
        let r = residual_at(yaw);
        if r < best.1 {
            best = (yaw, r);
        }
    }
    let (mut lo, mut hi) = (best.0 - step, best.0 + step);
    let g = 0.5 * (5f64.sqrt() - 1.0);
    let mut x1 = hi - g * (hi - lo);
    let mut x2 = lo + g * (hi - lo);
    let mut f1 = residual_at(x1);
    let mut f2 = residual_at(x2);
    for _ in 0..25 {
        if f1 < f2 {
            hi = x2;
            x2 = x1;
            f2 = f1;
            x1 = hi - g * (hi - lo);
            f1 = residual_at(x1);
        } else {
            lo = x1;
            x1 = x2;
            f1 = f2;
            x2 = lo + g * (hi - lo);
            f2 = residual_at(x2);
        }
    }
    let yaw = 0.5 * (lo + hi);
    let at = residual_at(yaw);
    if at <= best.1 {
        Some((yaw, now, at))
    } else {
        Some((best.0, now, best.1))
    }
}

/// Relative image size of the current features against the desired ones: the scale s of
/// [`similarity_fit`]. 1 when the images coincide; < 1 when the current view is farther.
pub fn relative_scale(current: &[[f64; 2]], desired: &[[f64; 2]]) -> Option<f64> {
    similarity_fit(current, desired).map(|(s, _)| s)
}

/// The least-squares fit pᵢ ≈ s·qᵢ + t of the current features pᵢ to the desired ones qᵢ
/// (scale and image shift both free, so the scale does not depend on where the features are
/// centred), refitted three times on the 80 % of the pairs that fit best (false matches get
/// large residuals and drop out): (s > 0, t in pixels).
pub fn similarity_fit(current: &[[f64; 2]], desired: &[[f64; 2]]) -> Option<(f64, [f64; 2])> {
    let n = current.len().min(desired.len());
    if n < 3 {
        return None;
    }
    let fit = |idx: &[usize]| -> Option<(f64, [f64; 2])> {
        let m = idx.len() as f64;
        let (mut ma, mut mb) = ([0.0; 2], [0.0; 2]);
        for &i in idx {
            for k in 0..2 {
                ma[k] += current[i][k] / m;
                mb[k] += desired[i][k] / m;
            }
        }
        let (mut num, mut den) = (0.0, 0.0);
        for &i in idx {
            for k in 0..2 {
                num += (current[i][k] - ma[k]) * (desired[i][k] - mb[k]);
                den += (desired[i][k] - mb[k]).powi(2);
            }
        }
        let s = num / den;
        (den > 0.0 && s.is_finite()).then(|| (s, [ma[0] - s * mb[0], ma[1] - s * mb[1]]))
    };
    // Start from the median ratio of distances to the median points (a false match moves a
    // median little).
    let pc = median_point(&current[..n])?;
    let pd = median_point(&desired[..n])?;
    let mut ratios: Vec<f64> = (0..n)
        .filter_map(|i| {
            let a = (current[i][0] - pc[0]).hypot(current[i][1] - pc[1]);
            let b = (desired[i][0] - pd[0]).hypot(desired[i][1] - pd[1]);
            (b > 1e-6).then(|| a / b)
        })
        .collect();
    if ratios.is_empty() {
        return None;
    }
    let s0 = median(&mut ratios);
    let mut model = (s0, [pc[0] - s0 * pd[0], pc[1] - s0 * pd[1]]);
    for _ in 0..3 {
        let (s, t) = model;
        let mut ranked: Vec<(f64, usize)> = (0..n)
            .map(|i| {
                let dx = current[i][0] - s * desired[i][0] - t[0];
                let dy = current[i][1] - s * desired[i][1] - t[1];
                (dx.hypot(dy), i)
            })
            .collect();
        ranked.sort_by(|a, b| a.0.total_cmp(&b.0));
        let keep: Vec<usize> = ranked[..(n * 4).div_ceil(5)].iter().map(|r| r.1).collect();
        model = fit(&keep)?;
    }
    Some(model).filter(|(s, _)| *s > 0.0)
}

/// Coordinate-wise median of the points (robust to a few false matches).
pub fn median_point(points: &[[f64; 2]]) -> Option<[f64; 2]> {
    if points.is_empty() {
        return None;
    }
    let mut xs: Vec<f64> = points.iter().map(|p| p[0]).collect();
    let mut ys: Vec<f64> = points.iter().map(|p| p[1]).collect();
    Some([median(&mut xs), median(&mut ys)])
}

/// Median distance of the points to their median point: an image size measure that a few
/// false matches do not move much.
pub fn robust_spread(points: &[[f64; 2]]) -> Option<f64> {
    let c = median_point(points)?;
    let mut d: Vec<f64> = points
        .iter()
        .map(|p| (p[0] - c[0]).hypot(p[1] - c[1]))
        .collect();
    Some(median(&mut d))
}

/// Median of the values (mean of the middle two for an even count); NaN when empty. Sorts `values`
/// in place.
pub fn median(values: &mut [f64]) -> f64 {
    values.sort_by(f64::total_cmp);
    let n = values.len();
    if n == 0 {
        return f64::NAN;
    }
    if n % 2 == 1 {
        values[n / 2]
    } else {
        0.5 * (values[n / 2 - 1] + values[n / 2])
    }
}

/// Line y ≈ a + b·x through the pairs, robust to false matches: the least-median-of-squares
/// line through two of the pairs (all pairs of pairs, so it is deterministic), then least
/// squares on the pairs within max(`outlier_px`, 2.5 robust σ) of it, twice. `None` with
/// fewer than 3 pairs or when x has (almost) no spread.
pub fn robust_line_fit(pairs: &[(f64, f64)], outlier_px: f64) -> Option<(f64, f64)> {
    let n = pairs.len();
    if n < 3 {
        return None;
    }
    let least_squares = |inlier: &dyn Fn(&(f64, f64)) -> bool| -> Option<(f64, f64)> {
        let kept: Vec<&(f64, f64)> = pairs.iter().filter(|p| inlier(p)).collect();
        if kept.len() < 3 {
            return None;
        }
        let m = kept.len() as f64;
        let mx = kept.iter().map(|p| p.0).sum::<f64>() / m;
        let my = kept.iter().map(|p| p.1).sum::<f64>() / m;
        let sxx: f64 = kept.iter().map(|p| (p.0 - mx).powi(2)).sum();
        let sxy: f64 = kept.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
        if !((sxx / m).sqrt() > 1e-9 * (1.0 + mx.abs())) {
            return None;
        }
        let b = sxy / sxx;
        Some((my - b * mx, b))
    };
    // Bound the pair search on long sample lists by striding the second index.
    let stride = (n / 60).max(1);
    let mut residuals = vec![0.0; n];
    let mut best: Option<(f64, (f64, f64))> = None;
    for i in 0..n {
        for j in ((i + 1)..n).step_by(stride) {
            let (p, q) = (pairs[i], pairs[j]);
            let dx = q.0 - p.0;
            if dx.abs() < 1e-12 {
                continue;
            }
            let b = (q.1 - p.1) / dx;
            let a = p.1 - b * p.0;
            for (r, s) in residuals.iter_mut().zip(pairs) {
                *r = (s.1 - a - b * s.0).abs();
            }
            let med = median(&mut residuals);
            if best.is_none_or(|(m, _)| med < m) {
                best = Some((med, (a, b)));
            }
        }
    }
    let (med, mut line) = best?;
    let limit = outlier_px.max(2.5 * 1.4826 * med);
    for _ in 0..2 {
        let (a, b) = line;
        line = least_squares(&|p| (p.1 - a - b * p.0).abs() <= limit)?;
    }
    Some(line)
}

/// The image error of features near the goal, split by parallax. Each feature has its
/// sideways parallax ρ (px per metre slid, −f/depth), its desired pixel d and current pixel c;
/// a small rest motion moves it by
///
/// * cₓ − dₓ = a + b·ρ + c·ρ·(dₓ − centreₓ),
/// * c_y − d_y = a_y + c·ρ·(d_y − centre_y),
///
/// with a the common (rotation) shift in px, b the sideways offset in metres slid and c the
/// distance behind the goal over the focal (the radial part grows with 1/depth, i.e. with ρ).
/// Fitted by least squares on the features the robust line fit of the x error on ρ accepts,
/// then once more without those the full fit leaves over max(2 px, 3× median residual).
/// `centre` only shapes the radial term: at the goal all three vanish whatever it is.
/// Returns (a, b, c); `None` when the fit is degenerate.
pub fn parallax_error_fit(
    features: &[(f64, [f64; 2], [f64; 2])],
    centre: [f64; 2],
) -> Option<(f64, f64, f64)> {
    let line: Vec<(f64, f64)> = features.iter().map(|f| (f.0, f.1[0] - f.2[0])).collect();
    let (a0, b0) = robust_line_fit(&line, 3.0)?;
    let mut r: Vec<f64> = line.iter().map(|p| (p.1 - a0 - b0 * p.0).abs()).collect();
    let limit = 3.0f64.max(3.0 * median(&mut r));
    let mut inlier: Vec<bool> = line
        .iter()
        .map(|p| (p.1 - a0 - b0 * p.0).abs() <= limit)
        .collect();
    let mut theta = None;
    for pass in 0..2 {
        let rows: Vec<usize> = (0..features.len()).filter(|&i| inlier[i]).collect();
        if rows.len() < 4 {
            return None;
        }
        let m = rows.len();
        let mut design = nalgebra::DMatrix::<f64>::zeros(2 * m, 4);
        let mut rhs = nalgebra::DVector::<f64>::zeros(2 * m);
        for (k, &i) in rows.iter().enumerate() {
            let (rho, cur, des) = features[i];
            design[(2 * k, 0)] = 1.0;
            design[(2 * k, 1)] = rho;
            design[(2 * k, 2)] = rho * (des[0] - centre[0]);
            rhs[2 * k] = cur[0] - des[0];
            design[(2 * k + 1, 2)] = rho * (des[1] - centre[1]);
            design[(2 * k + 1, 3)] = 1.0;
            rhs[2 * k + 1] = cur[1] - des[1];
        }
        // Scale the columns to unit norm so that the SVD's rank test is meaningful.
        let norms: Vec<f64> = (0..4).map(|j| design.column(j).norm()).collect();
        if norms.iter().any(|n| !(*n > 0.0)) {
            return None;
        }
        for (j, n) in norms.iter().enumerate() {
            design.column_mut(j).scale_mut(1.0 / n);
        }
        let svd = design.svd(true, true);
        let sv = &svd.singular_values;
        if sv.min() < 1e-6 * sv.max() {
            return None;
        }
        let x = svd.solve(&rhs, 1e-12).ok()?;
        let t: Vec<f64> = (0..4).map(|j| x[j] / norms[j]).collect();
        if pass == 0 {
            let res: Vec<f64> = features
                .iter()
                .map(|(rho, cur, des)| {
                    let ex =
                        cur[0] - des[0] - t[0] - t[1] * rho - t[2] * rho * (des[0] - centre[0]);
                    let ey = cur[1] - des[1] - t[3] - t[2] * rho * (des[1] - centre[1]);
                    ex.hypot(ey)
                })
                .collect();
            let mut sorted = res.clone();
            let limit = 2.0f64.max(3.0 * median(&mut sorted));
            inlier = res.iter().map(|e| *e <= limit).collect();
        }
        theta = Some((t[0], t[1], t[2]));
    }
    theta
}

#[cfg(test)]
mod tests {
    use super::{parallax_error_fit, robust_line_fit};

    #[test]
    fn parallax_fit_recovers_rotation_sideways_and_depth_parts() {
        let (a, b, c, a_y) = (1.5, 0.02, 4e-5, -0.3);
        let centre = [159.5, 119.5];
        let mut features: Vec<(f64, [f64; 2], [f64; 2])> = (0..12)
            .map(|i| {
                let rho = -60.0 - 20.0 * i as f64;
                let des = [40.0 + 21.0 * i as f64, 60.0 + 9.0 * ((i * 5) % 12) as f64];
                let cur = [
                    des[0] + a + b * rho + c * rho * (des[0] - centre[0]),
                    des[1] + a_y + c * rho * (des[1] - centre[1]),
                ];
                (rho, cur, des)
            })
            .collect();
        features[4].1[0] += 80.0;
        let (fa, fb, fc) = parallax_error_fit(&features, centre).unwrap();
        assert!((fa - a).abs() < 1e-6 && (fb - b).abs() < 1e-8 && (fc - c).abs() < 1e-10);
        // All parallaxes equal: rotation and sideways offset cannot be told apart.
        for f in &mut features {
            f.0 = -100.0;
        }
        assert!(parallax_error_fit(&features, centre).is_none());
    }

    #[test]
    fn line_fit_ignores_false_matches_and_rejects_no_spread() {
        // y = 2 − 30·x with ±0.3 px of alternating noise, plus two wild values.
        let mut pairs: Vec<(f64, f64)> = (0..12)
            .map(|i| {
                let x = 0.1 * i as f64;
                (x, 2.0 - 30.0 * x + if i % 2 == 0 { 0.3 } else { -0.3 })
            })
            .collect();
        pairs[3].1 += 150.0;
        pairs[8].1 -= 90.0;
        let (a, b) = robust_line_fit(&pairs, 2.0).unwrap();
        assert!((a - 2.0).abs() < 0.3 && (b + 30.0).abs() < 0.5, "{a} {b}");
        let flat: Vec<(f64, f64)> = (0..5).map(|i| (1.0, i as f64)).collect();
        assert!(robust_line_fit(&flat, 2.0).is_none());
    }
}
