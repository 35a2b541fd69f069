//! Input checks shared by the RANSAC driver: typed errors for what users cause.

use super::scorer::ModelKind;
use crate::{Error, Result};

/// The two point lists pair up: as many current points as desired ones.
pub fn check_same_length(current: &[[f64; 2]], desired: &[[f64; 2]]) -> Result<()> {
    if current.len() != desired.len() {
        return Err(Error::InvalidInput(format!(
            "{} current points but {} desired points",
            current.len(),
            desired.len()
        )));
    }
    Ok(())
}

/// Every coordinate is finite; the error names the first correspondence that is not.
pub fn check_finite(current: &[[f64; 2]], desired: &[[f64; 2]]) -> Result<()> {
    let bad = |p: &[f64; 2]| p.iter().any(|v| !v.is_finite());
    let first = current.iter().position(bad);
    let first_desired = desired.iter().position(bad);
    match (first, first_desired) {
        (None, None) => Ok(()),
        (a, b) => {
            let i = a.unwrap_or(usize::MAX).min(b.unwrap_or(usize::MAX));
            Err(Error::InvalidInput(format!(
                "correspondence {i} has a non-finite coordinate"
            )))
        }
    }
}

/// Validates correspondences: equal lengths, finite, enough distinct ones, not (nearly) all
/// collinear.
pub fn check_correspondences(
    kind: ModelKind,
    current: &[[f64; 2]],
    desired: &[[f64; 2]],
) -> Result<()> {
    check_same_length(current, desired)?;
    check_finite(current, desired)?;
    let needed = kind.min_correspondences();
    if current.len() < needed {
        return Err(Error::TooFewCorrespondences {
            needed,
            got: current.len(),
        });
    }
    let mut keys: Vec<[u64; 4]> = (0..current.len())
        .map(|i| {
            let b = |v: f64| (v + 0.0).to_bits(); // +0.0 folds −0.0 into 0.0
            [
                b(current[i][0]),
                b(current[i][1]),
                b(desired[i][0]),
                b(desired[i][1]),
            ]
        })
        .collect();
    keys.sort_unstable();
    keys.dedup();
    if keys.len() < needed {
        return Err(Error::Degenerate(format!(
            "only {} distinct correspondences, the model needs {needed}",
            keys.len()
        )));
    }
    for (name, pts) in [("current", current), ("desired", desired)] {
        if collinear(&central(pts)) {
            return Err(Error::Degenerate(format!(
                "the {name} points are collinear or coincident (all but the farthest {} % of them)",
                100 / TRIM_FRACTION_INV
            )));
        }
    }
    Ok(())
}

/// The farthest 1/`TRIM_FRACTION_INV` of the points (from the coordinate-wise median) is left out
/// of the spread test, so that a few wild correspondences (a point at 10⁹ px among hundreds of
/// good ones) neither hide a real degeneracy nor fake one; RANSAC then deals with them.
const TRIM_FRACTION_INV: usize = 10;

/// The points without the farthest tenth from their coordinate-wise median (all of them when
/// there are fewer than 10).
fn central(pts: &[[f64; 2]]) -> Vec<[f64; 2]> {
    let Some(m) = super::normalize::median_point(pts) else {
        return Vec::new();
    };
    let drop = pts.len() / TRIM_FRACTION_INV;
    if drop == 0 {
        return pts.to_vec();
    }
    let mut by_distance: Vec<(f64, [f64; 2])> = pts
        .iter()
        .map(|p| ((p[0] - m[0]).powi(2) + (p[1] - m[1]).powi(2), *p))
        .collect();
    let keep = pts.len() - drop;
    by_distance.select_nth_unstable_by(keep - 1, |a, b| a.0.total_cmp(&b.0));
    by_distance[..keep].iter().map(|(_, p)| *p).collect()
}

/// All points on one line (or one point): the smaller eigenvalue of their 2×2 covariance is
/// negligible against the larger.
fn collinear(pts: &[[f64; 2]]) -> bool {
    let n = pts.len() as f64;
    let (mx, my) = pts
        .iter()
        .fold((0.0, 0.0), |(a, b), p| (a + p[0], b + p[1]));
    let (mx, my) = (mx / n, my / n);
    let (mut sxx, mut sxy, mut syy) = (0.0, 0.0, 0.0);
    for p in pts {
        let (dx, dy) = (p[0] - mx, p[1] - my);
        sxx += dx * dx;
        sxy += dx * dy;
        syy += dy * dy;
    }
    let tr = sxx + syy;
    let det = sxx * syy - sxy * sxy;
    let disc = (0.25 * tr * tr - det).max(0.0).sqrt();
    let (big, small) = (0.5 * tr + disc, (0.5 * tr - disc).max(0.0));
    let scale = mx.abs().max(my.abs()).max(1.0);
    big <= 1e-20 * scale * scale * n || small <= 1e-12 * big
}
