//! Small dense linear algebra the solvers share, on the stack: null spaces of k×9 systems by
//! Gauss–Jordan elimination with full pivoting (minimal samples), the smallest eigenvector of a
//! 9×9 scatter matrix (least squares over N correspondences), and a 3×3 SVD.
//!
//! The eigenvector is found by inverse iteration on a Cholesky factor and accepted only with a
//! certificate (an interlacing bound that the second eigenvalue is well separated); otherwise,
//! and for the SVD when one-sided Jacobi does not converge, faer decides. Both fast paths cost
//! well under a microsecond where faer's general routines, with their allocations, cost several.
//!
//! Why not nalgebra's SVD: it loses accuracy when a singular value is near zero (nalgebra
//! issue 1172), which is exactly the rank-2 fundamental-matrix case. One-sided Jacobi does not:
//! it orthogonalises the columns of M·V directly, so a zero singular value is just a column
//! that shrinks to rounding level while V stays orthogonal to working precision.

use faer::{Mat, Side};
use nalgebra::{Matrix3, Vector3};

/// Null space of the `K`×9 system `rows` (K ≤ 8) by Gauss–Jordan elimination with full
/// pivoting: the `M = 9 − K` basis vectors, or `None` when the rows are rank deficient (a
/// degenerate sample: pivot below `1e-10` of the largest entry) or `K + M ≠ 9`.
pub fn null_space_9<const K: usize, const M: usize>(rows: &[[f64; 9]; K]) -> Option<[[f64; 9]; M]> {
    if K + M != 9 {
        return None;
    }
    let mut a = *rows;
    let mut pivot_col = [0usize; K];
    let mut is_pivot = [false; 9];
    let scale = a
        .iter()
        .flat_map(|r| r.iter())
        .fold(0.0f64, |m, v| m.max(v.abs()));
    if !(scale > 0.0) || !scale.is_finite() {
        return None;
    }
    for r in 0..K {
        // Full pivoting: largest remaining entry among rows ≥ r and non-pivot columns.
        let (mut best, mut bi, mut bj) = (0.0f64, r, 0usize);
        for (i, row) in a.iter().enumerate().skip(r) {
            for (j, v) in row.iter().enumerate() {
                if !is_pivot[j] && v.abs() > best {
                    best = v.abs();
                    bi = i;
                    bj = j;
                }
            }
        }
        if best <= 1e-10 * scale {
            return None;
        }
        a.swap(r, bi);
        is_pivot[bj] = true;
        pivot_col[r] = bj;
        let inv = 1.0 / a[r][bj];
        for v in a[r].iter_mut() {
            *v *= inv;
        }
        let pivot_row = a[r];
        for (i, row) in a.iter_mut().enumerate() {
            if i != r {
                let factor = row[bj];
                if factor != 0.0 {
                    for (v, p) in row.iter_mut().zip(pivot_row.iter()) {
                        *v -= factor * p;
                    }
                }
            }
        }
    }
    let mut basis = [[0.0; 9]; M];
    for (x, free) in basis.iter_mut().zip((0..9).filter(|&j| !is_pivot[j])) {
        x[free] = 1.0;
        for r in 0..K {
            x[pivot_col[r]] = -a[r][free];
        }
    }
    Some(basis)
}

/// Σ wᵢ aᵢ aᵢᵀ over 9-vectors, accumulated in a fixed order (deterministic).
#[derive(Debug, Clone)]
pub struct Scatter9 {
    /// Upper triangle (`m[i][j]`, j ≥ i) is authoritative; the lower one may be stale.
    m: [[f64; 9]; 9],
}

impl Default for Scatter9 {
    fn default() -> Self {
        Self { m: [[0.0; 9]; 9] }
    }
}

impl Scatter9 {
    /// Adds `weight · row rowᵀ`.
    #[inline]
    pub fn add(&mut self, row: &[f64; 9], weight: f64) {
        for (i, (m_row, &ri)) in self.m.iter_mut().zip(row).enumerate() {
            let wi = weight * ri;
            for (m, &rj) in m_row[i..].iter_mut().zip(&row[i..]) {
                *m += wi * rj;
            }
        }
    }

    /// A scatter matrix accumulated elsewhere (e.g. from the structured sums of the solvers);
    /// its upper triangle is used.
    pub fn from_upper(m: [[f64; 9]; 9]) -> Self {
        Self { m }
    }

    #[allow(clippy::needless_range_loop)] // (i, j) and (j, i) in one loop
    fn symmetric(&self) -> [[f64; 9]; 9] {
        let mut s = self.m;
        for i in 0..9 {
            for j in 0..i {
                s[i][j] = s[j][i];
            }
        }
        s
    }

    /// Unit eigenvector of the smallest eigenvalue (the least-squares null vector of the stacked
    /// rows), its largest-magnitude component positive. `None` on non-finite input or when the
    /// smallest eigenvalue is not simple (the system does not determine a unique solution).
    pub fn smallest_eigenvector(&self) -> Option<[f64; 9]> {
        let m = self.symmetric();
        if !m.iter().all(|r| r.iter().all(|v| v.is_finite())) {
            return None;
        }
        let v = match smallest_eigenvector_certified(&m) {
            Some(v) => v,
            None => smallest_eigenvector_faer(&m)?,
        };
        Some(canonical_sign9(v))
    }
}

fn canonical_sign9(mut v: [f64; 9]) -> [f64; 9] {
    let mut big = 0usize;
    for k in 1..9 {
        if v[k].abs() > v[big].abs() {
            big = k;
        }
    }
    if v[big] < 0.0 {
        for x in v.iter_mut() {
            *x = -*x;
        }
    }
    v
}

/// faer's self-adjoint eigensolver: the reference and the fallback of the fast path.
pub(crate) fn smallest_eigenvector_faer(m: &[[f64; 9]; 9]) -> Option<[f64; 9]> {
    let a = Mat::<f64>::from_fn(9, 9, |i, j| m[i][j]);
    let evd = a.self_adjoint_eigen(Side::Lower).ok()?;
    let s = evd.S();
    let top = s[8].abs();
    if !(top > 0.0) {
        return None;
    }
    // A second (near) zero eigenvalue means a ≥2-dimensional solution space.
    if s[1] <= 1e-13 * top {
        return None;
    }
    let u = evd.U();
    let mut v = [0.0; 9];
    for (k, x) in v.iter_mut().enumerate() {
        *x = u[(k, 0)];
    }
    Some(v)
}

/// Lower Cholesky factor of the symmetric `a` (lower triangle read) with the reciprocals of its
/// diagonal; `None` unless `a` is numerically positive definite.
#[inline]
#[allow(clippy::needless_range_loop)] // the textbook index form is the clearest here
fn cholesky9(a: &[[f64; 9]; 9]) -> Option<([[f64; 9]; 9], [f64; 9])> {
    let mut l = [[0.0; 9]; 9];
    let mut inv_diag = [0.0; 9];
    for j in 0..9 {
        let mut d = a[j][j];
        for k in 0..j {
            d -= l[j][k] * l[j][k];
        }
        if !(d > 0.0) {
            return None;
        }
        let ljj = d.sqrt();
        l[j][j] = ljj;
        inv_diag[j] = 1.0 / ljj;
        for i in j + 1..9 {
            let mut s = a[i][j];
            for k in 0..j {
                s -= l[i][k] * l[j][k];
            }
            l[i][j] = s * inv_diag[j];
        }
    }
    Some((l, inv_diag))
}

/// Solves `L Lᵀ x = b` in place.
#[inline]
fn cholesky_solve9(l: &[[f64; 9]; 9], inv_diag: &[f64; 9], x: &mut [f64; 9]) {
    for i in 0..9 {
        let mut s = x[i];
        for k in 0..i {
            s -= l[i][k] * x[k];
        }
        x[i] = s * inv_diag[i];
    }
    for i in (0..9).rev() {
        let mut s = x[i];
        for k in i + 1..9 {
            s -= l[k][i] * x[k];
        }
        x[i] = s * inv_diag[i];
    }
}

#[inline]
fn mat_vec9(m: &[[f64; 9]; 9], x: &[f64; 9]) -> [f64; 9] {
    let mut y = [0.0; 9];
    for (yi, row) in y.iter_mut().zip(m) {
        let mut s = 0.0;
        for (a, b) in row.iter().zip(x) {
            s += a * b;
        }
        *yi = s;
    }
    y
}

#[inline]
fn dot9(a: &[f64; 9], b: &[f64; 9]) -> f64 {
    let mut s = 0.0;
    for (x, y) in a.iter().zip(b) {
        s += x * y;
    }
    s
}

/// Inverse-iteration sweeps before giving the problem to faer: a separated smallest eigenvalue
/// reaches the rounding floor in 3–6 (at most 11 seen in RANSAC's refits, none left to faer);
/// more means a small gap, which faer handles better.
const INVERSE_ITERATIONS: usize = 16;

/// Smallest eigenvector of the symmetric positive semidefinite `m` by inverse iteration on the
/// Cholesky factor of `m + δI`, or `None` when it cannot be certified (then ask faer).
///
/// The certificate: x is a unit vector with Rayleigh quotient ρ and residual r = ‖Mx − ρx‖.
/// If `M − σI + γxxᵀ` is positive definite (a Cholesky succeeds), M compressed to x⊥ has all
/// eigenvalues above σ, so by interlacing λ₂ > σ, and the angle between x and the true
/// eigenvector is at most r/(σ − ρ). σ = ρ + 10⁸·r bounds it by 10⁻⁸ (the real error is the
/// rounding-level r over the real gap, as for any backward-stable solver); σ ≥ 10⁻¹³·trace keeps
/// faer's contract that the smallest eigenvalue is simple.
fn smallest_eigenvector_certified(m: &[[f64; 9]; 9]) -> Option<[f64; 9]> {
    let mut trace = 0.0;
    for (i, row) in m.iter().enumerate() {
        trace += row[i];
    }
    if !(trace > 0.0 && trace.is_finite()) {
        return None;
    }
    // A shift well above Cholesky's backward error keeps the factorisation of a singular M
    // positive definite; it slows convergence only when λ₂ is comparably small.
    let delta = 1e-13 * trace;
    let mut a = *m;
    for (i, row) in a.iter_mut().enumerate() {
        row[i] += delta;
    }
    let (l, inv_diag) = cholesky9(&a)?;
    let mut x = [1.0; 9];
    let (mut rho, mut res) = (0.0, f64::INFINITY);
    let floor = 1e-15 * trace;
    let mut converged = false;
    for it in 0..INVERSE_ITERATIONS {
        cholesky_solve9(&l, &inv_diag, &mut x);
        let n = dot9(&x, &x).sqrt();
        if !(n > 0.0 && n.is_finite()) {
            return None;
        }
        for v in x.iter_mut() {
            *v /= n;
        }
        let mx = mat_vec9(m, &x);
        let r = dot9(&x, &mx);
        let mut rr = 0.0;
        for (a, b) in mx.iter().zip(&x) {
            let d = a - r * b;
            rr += d * d;
        }
        let rr = rr.sqrt();
        let rate = rr / res;
        rho = r;
        res = rr;
        // Done at the rounding floor, or once the residual stops shrinking close to it.
        if rr <= floor || (rate > 0.5 && rr <= 16.0 * floor) {
            converged = true;
            break;
        }
        // Stalled far above it, or too slow to get there in the sweeps left: a small gap,
        // faer's case; give up now rather than after the last sweep.
        let left = (INVERSE_ITERATIONS - it - 1) as i32;
        if rate > 0.5 || rr * rate.powi(left) > floor {
            break;
        }
    }
    if !converged {
        return None;
    }
    let sigma = (rho + 1e8 * res).max(1e-13 * trace);
    if !(sigma > rho) {
        return None;
    }
    let mut b = *m;
    for i in 0..9 {
        for j in 0..9 {
            b[i][j] += trace * x[i] * x[j];
        }
        b[i][i] -= sigma;
    }
    cholesky9(&b)?;
    Some(x)
}

/// One-sided Jacobi sweeps before giving up (then faer decides); 3×3 converges in 3–5.
const JACOBI_SWEEPS: usize = 16;

/// Columns of B = m·V, columns of V, and the norms of B's columns.
type Jacobi3 = ([[f64; 3]; 3], [[f64; 3]; 3], [f64; 3]);

/// One-sided (Hestenes) Jacobi on the columns of `m`: (B, V, ‖columns of B‖) with B = m·V,
/// the columns of B mutually orthogonal and ordered by decreasing norm. `None` when it does
/// not converge or the input is not finite.
#[allow(clippy::needless_range_loop)] // rotating entries i of two columns
fn jacobi3(m: &Matrix3<f64>) -> Option<Jacobi3> {
    // Columns as arrays: b[k] is column k of B, v[k] column k of V.
    let mut b = [[0.0; 3]; 3];
    for (k, col) in b.iter_mut().enumerate() {
        for (i, x) in col.iter_mut().enumerate() {
            *x = m[(i, k)];
        }
    }
    let mut v = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    let dot3 = |a: &[f64; 3], c: &[f64; 3]| a[0] * c[0] + a[1] * c[1] + a[2] * c[2];
    let mut converged = false;
    for _ in 0..JACOBI_SWEEPS {
        let mut rotated = false;
        for (p, q) in [(0, 1), (0, 2), (1, 2)] {
            let alpha = dot3(&b[p], &b[p]);
            let beta = dot3(&b[q], &b[q]);
            let gamma = dot3(&b[p], &b[q]);
            // Above the rounding level of γ itself, or the sweeps could go on for ever.
            if !(gamma.abs() > 8.0 * f64::EPSILON * (alpha * beta).sqrt()) {
                continue;
            }
            rotated = true;
            let zeta = (beta - alpha) / (2.0 * gamma);
            let t = zeta.signum() / (zeta.abs() + (1.0 + zeta * zeta).sqrt());
            let c = 1.0 / (1.0 + t * t).sqrt();
            let s = c * t;
            for cols in [&mut b, &mut v] {
                for i in 0..3 {
                    let (xp, xq) = (cols[p][i], cols[q][i]);
                    cols[p][i] = c * xp - s * xq;
                    cols[q][i] = s * xp + c * xq;
                }
            }
        }
        if !rotated {
            converged = true;
            break;
        }
    }
    if !converged {
        return None;
    }
    let mut norms = [dot3(&b[0], &b[0]), dot3(&b[1], &b[1]), dot3(&b[2], &b[2])].map(f64::sqrt);
    if !norms.iter().all(|s| s.is_finite()) {
        return None;
    }
    // Sort descending (three compare-swaps, stable order for ties).
    for (i, j) in [(0, 1), (1, 2), (0, 1)] {
        if norms[j] > norms[i] {
            norms.swap(i, j);
            b.swap(i, j);
            v.swap(i, j);
        }
    }
    Some((b, v, norms))
}

/// SVD of a 3×3 matrix: (U, singular values descending, V) with `m = U·diag(s)·Vᵀ`. One-sided
/// Jacobi, with faer for what it does not handle (rank < 2, no convergence).
pub fn svd3(m: &Matrix3<f64>) -> Option<(Matrix3<f64>, Vector3<f64>, Matrix3<f64>)> {
    if !m.iter().all(|v| v.is_finite()) {
        return None;
    }
    if let Some((b, v, s)) = jacobi3(m) {
        // u₀, u₁ from the columns; u₂ = ±u₀ × u₁ with the sign of B's third column (whose
        // direction is rounding noise when s₂ ≈ 0, so it is not normalised itself).
        if s[1] > 1e-8 * s[0] {
            let u0 = Vector3::from(b[0]) / s[0];
            let u1 = Vector3::from(b[1]) / s[1];
            let mut u2 = u0.cross(&u1);
            let n2 = u2.norm();
            if n2 > 0.5 {
                u2 /= n2;
                if u2.dot(&Vector3::from(b[2])) < 0.0 {
                    u2 = -u2;
                }
                let um = Matrix3::from_columns(&[u0, u1, u2]);
                let vm = Matrix3::from_columns(&[
                    Vector3::from(v[0]),
                    Vector3::from(v[1]),
                    Vector3::from(v[2]),
                ]);
                return Some((um, Vector3::from(s), vm));
            }
        }
    }
    svd3_faer(m)
}

/// faer's SVD: the reference and fallback of [`svd3`].
pub(crate) fn svd3_faer(m: &Matrix3<f64>) -> Option<(Matrix3<f64>, Vector3<f64>, Matrix3<f64>)> {
    if !m.iter().all(|v| v.is_finite()) {
        return None;
    }
    let a = Mat::<f64>::from_fn(3, 3, |i, j| m[(i, j)]);
    let svd = a.svd().ok()?;
    let (u, s, v) = (svd.U(), svd.S(), svd.V());
    let um = Matrix3::from_fn(|i, j| u[(i, j)]);
    let vm = Matrix3::from_fn(|i, j| v[(i, j)]);
    let sv = Vector3::new(s[0], s[1], s[2]);
    Some((um, sv, vm))
}

/// The closest rank-2 matrix in Frobenius norm (smallest singular value set to zero), with its
/// singular values before truncation; `None` for non-finite input. From Jacobi's B = m·V the
/// truncation is b₀v₀ᵀ + b₁v₁ᵀ: no U and no division by a singular value.
pub fn rank2_truncation(m: &Matrix3<f64>) -> Option<(Matrix3<f64>, [f64; 3])> {
    if !m.iter().all(|v| v.is_finite()) {
        return None;
    }
    if let Some((b, v, s)) = jacobi3(m) {
        let r = Matrix3::from_fn(|i, j| b[0][i] * v[0][j] + b[1][i] * v[1][j]);
        return Some((r, s));
    }
    let (u, s, v) = svd3_faer(m)?;
    let r =
        u.column(0) * v.column(0).transpose() * s[0] + u.column(1) * v.column(1).transpose() * s[1];
    Some((r, [s[0], s[1], s[2]]))
}

/// Row-major 9-vector → 3×3 matrix.
#[inline]
pub fn mat3_from_row_major(v: &[f64; 9]) -> Matrix3<f64> {
    Matrix3::new(v[0], v[1], v[2], v[3], v[4], v[5], v[6], v[7], v[8])
}

/// `m / ‖m‖_F`, or `None` for a zero or non-finite matrix.
pub fn normalize_frobenius(m: &Matrix3<f64>) -> Option<Matrix3<f64>> {
    let n = m.norm();
    if n > 0.0 && n.is_finite() {
        Some(m / n)
    } else {
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn null_space_of_random_rows() {
        let mut rng = crate::geometry::rng::CounterRng::new(3, 0);
        let mut rows = [[0.0; 9]; 7];
        for r in rows.iter_mut() {
            for v in r.iter_mut() {
                *v = rng.normal();
            }
        }
        let ns = null_space_9::<7, 2>(&rows).unwrap();
        for x in &ns {
            for r in &rows {
                let d: f64 = r.iter().zip(x).map(|(a, b)| a * b).sum();
                assert!(d.abs() < 1e-12);
            }
        }
        // Rank-deficient: a repeated row.
        rows[6] = rows[5];
        assert!(null_space_9::<7, 2>(&rows).is_none());
        assert!(null_space_9::<7, 1>(&rows).is_none(), "K + M must be 9");
    }

    #[test]
    fn svd3_reconstructs() {
        let m = Matrix3::new(1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 10.0);
        let (u, s, v) = svd3(&m).unwrap();
        let r = u * Matrix3::from_diagonal(&s) * v.transpose();
        assert!((r - m).norm() < 1e-12);
        assert!(s[0] >= s[1] && s[1] >= s[2]);
    }

    use crate::geometry::rng::CounterRng;

    fn angle9(a: &[f64; 9], b: &[f64; 9]) -> f64 {
        // Sign-free distance between unit vectors (≈ the angle when small; 1 − cos would lose
        // half the digits).
        let diff = |s: f64| {
            a.iter()
                .zip(b)
                .map(|(x, y)| (x - s * y).powi(2))
                .sum::<f64>()
        };
        diff(1.0).min(diff(-1.0)).sqrt()
    }

    /// Scatter of `n` random rows, the first `rank_deficit` directions of which are (nearly)
    /// annihilated: rows are projected off a random unit vector up to `leak`.
    fn random_scatter(rng: &mut CounterRng, n: usize, leak: f64) -> Scatter9 {
        let mut null = [0.0; 9];
        for v in null.iter_mut() {
            *v = rng.normal();
        }
        let nn = dot9(&null, &null).sqrt();
        null.iter_mut().for_each(|v| *v /= nn);
        let mut sc = Scatter9::default();
        for _ in 0..n {
            let mut row = [0.0; 9];
            for v in row.iter_mut() {
                *v = rng.normal();
            }
            let d = dot9(&row, &null);
            for (r, z) in row.iter_mut().zip(&null) {
                *r -= (1.0 - leak) * d * z;
            }
            sc.add(&row, 0.5 + rng.unit_f64());
        }
        sc
    }

    #[test]
    fn certified_eigenvector_matches_faer() {
        let mut rng = CounterRng::new(17, 1);
        let mut fast = 0;
        for case in 0..400 {
            let n = [9, 14, 50, 700][case % 4];
            // Exactly singular, nearly singular, and generic scatter matrices.
            let leak = [0.0, 1e-12, 1e-6, 1e-2, 1.0][case % 5];
            let sc = random_scatter(&mut rng, n, leak);
            let m = sc.symmetric();
            let reference = smallest_eigenvector_faer(&m).unwrap();
            if let Some(v) = smallest_eigenvector_certified(&m) {
                fast += 1;
                let a = angle9(&v, &reference);
                assert!(a < 1e-10, "case {case}: angle {a:e} to faer");
            }
            let v = sc.smallest_eigenvector().unwrap();
            assert!((dot9(&v, &v) - 1.0).abs() < 1e-14);
            assert!(angle9(&v, &reference) < 1e-10);
        }
        // Generic inputs take the fast path; only the nearly tied ones may not.
        assert!(fast >= 300, "{fast} of 400 certified");
    }

    #[test]
    fn eigenvector_of_a_two_dimensional_null_space_is_none() {
        let mut rng = CounterRng::new(5, 2);
        let mut sc = Scatter9::default();
        let basis: Vec<[f64; 9]> = (0..7)
            .map(|_| std::array::from_fn(|_| rng.normal()))
            .collect();
        for _ in 0..30 {
            // Rows in a 7-dimensional subspace: a 2-dimensional null space.
            let c: Vec<f64> = (0..7).map(|_| rng.normal()).collect();
            let row: [f64; 9] = std::array::from_fn(|k| (0..7).map(|j| c[j] * basis[j][k]).sum());
            sc.add(&row, 1.0);
        }
        assert!(smallest_eigenvector_certified(&sc.symmetric()).is_none());
        assert!(sc.smallest_eigenvector().is_none());
        let mut bad = Scatter9::default();
        bad.add(&[f64::NAN; 9], 1.0);
        assert!(bad.smallest_eigenvector().is_none());
        assert!(Scatter9::default().smallest_eigenvector().is_none());
    }

    fn check_svd(m: &Matrix3<f64>, what: &str) {
        let (u, s, v) = svd3(m).unwrap();
        let (fu, fs, fv) = svd3_faer(m).unwrap();
        let scale = fs[0];
        let r = u * Matrix3::from_diagonal(&s) * v.transpose();
        assert!((r - m).norm() <= 1e-14 * scale, "{what}: reconstruction");
        assert!(
            (u.transpose() * u - Matrix3::identity()).norm() < 1e-14,
            "{what}: U"
        );
        assert!(
            (v.transpose() * v - Matrix3::identity()).norm() < 1e-14,
            "{what}: V"
        );
        for k in 0..3 {
            assert!(
                (s[k] - fs[k]).abs() <= 1e-14 * scale,
                "{what}: s{k} {} vs {}",
                s[k],
                fs[k]
            );
        }
        assert!(s[0] >= s[1] && s[1] >= s[2] && s[2] >= 0.0);
        // The smallest right singular vector (the epipole direction), where the gap allows.
        let gap = (fs[1] - fs[2]) / scale;
        if gap > 1e-6 {
            let a = v.column(2).cross(&fv.column(2)).norm();
            assert!(a < 1e-13 / gap, "{what}: v₂ angle {a:e}");
            let a = u.column(2).cross(&fu.column(2)).norm();
            assert!(a < 1e-13 / gap, "{what}: u₂ angle {a:e}");
        }
        // Rank-2 truncation against faer's.
        let (t, ts) = rank2_truncation(m).unwrap();
        let ft = fu.column(0) * fv.column(0).transpose() * fs[0]
            + fu.column(1) * fv.column(1).transpose() * fs[1];
        assert!(
            (t - ft).norm() <= 1e-13 * scale / gap.max(1e-3),
            "{what}: truncation"
        );
        assert!((ts[2] - fs[2]).abs() <= 1e-14 * scale);
    }

    #[test]
    fn jacobi_svd_matches_faer_including_near_rank_deficient() {
        let mut rng = CounterRng::new(9, 3);
        for case in 0..300 {
            let a = Matrix3::from_fn(|_, _| rng.normal());
            check_svd(&a, &format!("random {case}"));
            // Rank 2 up to σ₃ = 10⁻ᵏ (and exactly 0), with badly scaled rows and columns
            // like a pixel-coordinate F.
            let (u, _, v) = svd3_faer(&a).unwrap();
            let s3 = [0.0, 1e-300, 1e-16, 1e-12, 1e-8][case % 5];
            let s = Vector3::new(1.0, 0.01 + rng.unit_f64(), s3);
            let mut m = u * Matrix3::from_diagonal(&s) * v.transpose();
            check_svd(&m, &format!("rank-2 {case}"));
            let g = [1e-6, 1e-3, 1.0];
            for i in 0..3 {
                for j in 0..3 {
                    m[(i, j)] *= g[i] * g[j];
                }
            }
            let (_, fs, _) = svd3_faer(&m).unwrap();
            if fs[1] > 1e-8 * fs[0] {
                check_svd(&m, &format!("graded {case}"));
            }
        }
        assert!(svd3(&Matrix3::from_element(f64::NAN)).is_none());
        let (_, s, _) = svd3(&Matrix3::zeros()).unwrap();
        assert_eq!(s, Vector3::zeros());
    }
}
