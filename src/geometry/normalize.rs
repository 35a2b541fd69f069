//! Hartley normalisation: translate points to their centroid and scale them so the mean distance
//! from it is √2. The linear solvers are ill-conditioned in raw pixels (entries from 1 to 10⁶ in
//! one row); in normalised coordinates the 8-point algorithm is as good as the gold standard
//! for most data (Hartley, "In defence of the 8-point algorithm").

use nalgebra::Matrix3;

/// Similarity `T` with `T·x` the normalised point, and its inverse.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Normalization {
    /// `T`: pixels to normalised coordinates.
    pub transform: Matrix3<f64>,
    /// `T⁻¹`: normalised coordinates back to pixels.
    pub inverse: Matrix3<f64>,
}

/// Independent partial sums per lane: breaks the add-latency chain and lets the compiler use
/// vector instructions; the lanes are combined in a fixed order (deterministic).
const LANES: usize = 4;

#[inline]
fn lane_sum(l: [f64; LANES]) -> f64 {
    (l[0] + l[1]) + (l[2] + l[3])
}

/// Σᵢ term(i) for i < n, componentwise, with term i added to lane i mod 4.
#[inline(always)]
#[allow(clippy::needless_range_loop)] // lane l of component k: two indices, one loop
fn lane_sums<const K: usize>(n: usize, term: impl Fn(usize) -> [f64; K]) -> [f64; K] {
    let mut acc = [[0.0; LANES]; K];
    let full = n - n % LANES;
    for base in (0..full).step_by(LANES) {
        for l in 0..LANES {
            let t = term(base + l);
            for k in 0..K {
                acc[k][l] += t[k];
            }
        }
    }
    for i in full..n {
        let t = term(i);
        for k in 0..K {
            acc[k][i % LANES] += t[k];
        }
    }
    acc.map(lane_sum)
}

impl Normalization {
    /// The Hartley normalisation of `points` (optionally weighted); `None` when all points (with
    /// positive weight) coincide, or there are none: no scale can be defined.
    pub fn hartley(points: &[[f64; 2]], weights: Option<&[f64]>) -> Option<Self> {
        match weights {
            None => Self::hartley_by(points, |_| 1.0),
            Some(w) if w.len() == points.len() => Self::hartley_by(points, |i| w[i]),
            Some(_) => None,
        }
    }

    #[inline]
    fn hartley_by(points: &[[f64; 2]], weight: impl Fn(usize) -> f64) -> Option<Self> {
        let [sum_w, sx, sy] = lane_sums(points.len(), |i| {
            let (w, p) = (weight(i), points[i]);
            [w, w * p[0], w * p[1]]
        });
        if !(sum_w > 0.0) {
            return None;
        }
        let (mx, my) = (sx / sum_w, sy / sum_w);
        let [sd] = lane_sums(points.len(), |i| {
            let p = points[i];
            [weight(i) * ((p[0] - mx).powi(2) + (p[1] - my).powi(2)).sqrt()]
        });
        Self::from_centroid([mx, my], sd / sum_w)
    }

    /// The normalisation with the given centroid and mean distance from it (for callers that
    /// fuse those sums with their own pass over the points); `None` when the mean distance is
    /// negligible against the centroid or not finite.
    pub fn from_centroid(centroid: [f64; 2], mean_dist: f64) -> Option<Self> {
        let [mx, my] = centroid;
        let scale_ref = mx.abs().max(my.abs()).max(1.0);
        if !(mean_dist > 1e-12 * scale_ref) || !mean_dist.is_finite() || !scale_ref.is_finite() {
            return None;
        }
        let s = std::f64::consts::SQRT_2 / mean_dist;
        Some(Self {
            transform: Matrix3::new(s, 0.0, -s * mx, 0.0, s, -s * my, 0.0, 0.0, 1.0),
            inverse: Matrix3::new(1.0 / s, 0.0, mx, 0.0, 1.0 / s, my, 0.0, 0.0, 1.0),
        })
    }

    /// A normalisation that a few wild points cannot move: the coordinate-wise median as the
    /// centre and the median distance from it as the scale (RANSAC's minimal samples are drawn
    /// in it; a single correspondence at 10⁹ px would put the Hartley centroid millions of
    /// pixels from every other point and crush them together). `None` as for `hartley`.
    pub fn robust(points: &[[f64; 2]]) -> Option<Self> {
        let centre = median_point(points)?;
        let mut dist: Vec<f64> = points
            .iter()
            .map(|p| ((p[0] - centre[0]).powi(2) + (p[1] - centre[1]).powi(2)).sqrt())
            .collect();
        let mid = dist.len() / 2;
        let (_, median, _) = dist.select_nth_unstable_by(mid, f64::total_cmp);
        Self::from_centroid(centre, *median)
    }

    /// The scale factor s of `T` (normalised = s·(x − centroid)).
    #[inline]
    pub fn scale(&self) -> f64 {
        self.transform[(0, 0)]
    }

    /// The normalised image of one point.
    #[inline]
    pub fn apply(&self, p: [f64; 2]) -> [f64; 2] {
        let t = &self.transform;
        [t[(0, 0)] * p[0] + t[(0, 2)], t[(1, 1)] * p[1] + t[(1, 2)]]
    }
}

/// Calls the `#[inline(always)]` function `$f` compiled for AVX2 when the CPU has it, plain
/// otherwise. AVX2 without FMA: the same IEEE operations in the same order, only wider, so the
/// results are bit-identical on every machine (Rust never contracts a·b + c on its own).
macro_rules! dispatch_wide {
    ($f:ident($($arg:ident: $ty:ty),* $(,)?) -> $ret:ty) => {{
        #[cfg(target_arch = "x86_64")]
        {
            #[target_feature(enable = "avx2")]
            fn wide($($arg: $ty),*) -> $ret {
                $f($($arg),*)
            }
            if std::arch::is_x86_feature_detected!("avx2") {
                // SAFETY: the CPU supports AVX2 (checked just above).
                unsafe { wide($($arg),*) }
            } else {
                $f($($arg),*)
            }
        }
        #[cfg(not(target_arch = "x86_64"))]
        {
            $f($($arg),*)
        }
    }};
}
pub(crate) use dispatch_wide;

/// Symmetric monomials aᵢaₖ (i ≤ k) of a homogeneous point a = (x, y, 1): x², xy, x, y², y, 1.
/// The scatter matrices of the linear solvers are sums of products of these, so the solvers
/// accumulate 36 (F) or 24 (H) sums per point instead of the 45 of a 9×9 outer product.
#[inline]
pub(crate) fn monomials(x: f64, y: f64) -> [f64; 6] {
    [x * x, x * y, x, y * y, y, 1.0]
}

/// The monomial sums and the sums of the distances to the centroids in both images.
pub(crate) type Sums<const G: usize> = ([[f64; 6]; G], f64, f64);

/// The solvers' pass after the centroids `mc`, `md`: over the used points (positive weight,
/// or all), the sums of the distances to the centroids and `sums[g][b]` = Σ factors_g ·
/// monomial_b(c), with `factors(w, dx, dy)` of the weight and the centred desired point.
#[inline(always)]
pub(crate) fn monomial_sums<const G: usize>(
    current: &[[f64; 2]],
    desired: &[[f64; 2]],
    weights: Option<&[f64]>,
    mc: [f64; 2],
    md: [f64; 2],
    factors: impl Fn(f64, f64, f64) -> [f64; G],
) -> Sums<G> {
    let mut sums = [[0.0; 6]; G];
    let (mut dist_c, mut dist_d) = (0.0, 0.0);
    for (i, (c, d)) in current.iter().zip(desired).enumerate() {
        let w = weights.map_or(1.0, |w| w[i]);
        if !(w > 0.0) {
            continue;
        }
        let (cx, cy) = (c[0] - mc[0], c[1] - mc[1]);
        let (dx, dy) = (d[0] - md[0], d[1] - md[1]);
        dist_c += (cx * cx + cy * cy).sqrt();
        dist_d += (dx * dx + dy * dy).sqrt();
        let cm = monomials(cx, cy);
        for (row, &a) in sums.iter_mut().zip(&factors(w, dx, dy)) {
            for (s, &b) in row.iter_mut().zip(&cm) {
                *s += a * b;
            }
        }
    }
    (sums, dist_c, dist_d)
}

/// Index into [`monomials`] of aᵢaₖ.
pub(crate) const PAIR: [[usize; 3]; 3] = [[0, 1, 2], [1, 3, 4], [2, 4, 5]];

/// Degree in (x, y) of each of [`monomials`]: under x → s·x it scales by s^degree.
pub(crate) const DEGREE: [usize; 6] = [2, 2, 1, 2, 1, 0];

/// The coordinate-wise median of `points` (the upper median for an even count); `None` when
/// there are none.
pub fn median_point(points: &[[f64; 2]]) -> Option<[f64; 2]> {
    if points.is_empty() {
        return None;
    }
    let mid = points.len() / 2;
    let median = |k: usize| {
        let mut v: Vec<f64> = points.iter().map(|p| p[k]).collect();
        *v.select_nth_unstable_by(mid, f64::total_cmp).1
    };
    Some([median(0), median(1)])
}

/// Centroids of the used points (positive weight, or all without weights) in both images and
/// how many there are; the first pass of the solvers' fused normalisation. `None` when no
/// point is used.
pub(crate) fn support_centroids(
    current: &[[f64; 2]],
    desired: &[[f64; 2]],
    weights: Option<&[f64]>,
) -> Option<([f64; 2], [f64; 2], f64)> {
    let [n, cx, cy, dx, dy] = lane_sums(current.len().min(desired.len()), |i| {
        let u = weights.map_or(1.0, |w| if w[i] > 0.0 { 1.0 } else { 0.0 });
        let (c, d) = (current[i], desired[i]);
        [u, u * c[0], u * c[1], u * d[0], u * d[1]]
    });
    (n > 0.0).then(|| ([cx / n, cy / n], [dx / n, dy / n], n))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn centroid_zero_mean_distance_sqrt2() {
        let pts = [[10.0, 20.0], [30.0, 20.0], [10.0, 60.0], [50.0, 80.0]];
        let n = Normalization::hartley(&pts, None).unwrap();
        let q: Vec<[f64; 2]> = pts.iter().map(|&p| n.apply(p)).collect();
        let cx: f64 = q.iter().map(|p| p[0]).sum::<f64>() / 4.0;
        let cy: f64 = q.iter().map(|p| p[1]).sum::<f64>() / 4.0;
        let md: f64 = q
            .iter()
            .map(|p| (p[0].powi(2) + p[1].powi(2)).sqrt())
            .sum::<f64>()
            / 4.0;
        assert!(cx.abs() < 1e-12 && cy.abs() < 1e-12);
        assert!((md - 2f64.sqrt()).abs() < 1e-12);
        assert!((n.transform * n.inverse - Matrix3::identity()).norm() < 1e-12);
        assert!(Normalization::hartley(&[[1.0, 1.0], [1.0, 1.0]], None).is_none());
        assert!(Normalization::hartley(&[], None).is_none());
    }

    #[test]
    fn robust_normalisation_ignores_one_wild_point() {
        let mut pts: Vec<[f64; 2]> = (0..99)
            .map(|i| [(i % 10) as f64 * 50.0, (i / 10) as f64 * 40.0])
            .collect();
        let tame = Normalization::robust(&pts).unwrap();
        pts.push([1e9, -1e9]);
        let wild = Normalization::robust(&pts).unwrap();
        // The centre moves by at most one rank and the scale barely changes.
        assert!((wild.scale() / tame.scale() - 1.0).abs() < 0.05);
        let q = wild.apply([225.0, 180.0]);
        assert!(q[0].abs() < 0.5 && q[1].abs() < 0.5, "{q:?}");
        assert!(Normalization::robust(&[[1.0, 1.0], [1.0, 1.0]]).is_none());
        assert!(Normalization::robust(&[]).is_none());
    }
}
