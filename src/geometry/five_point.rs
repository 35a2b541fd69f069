//! The minimal 5-point essential-matrix solver (Stewénius, Engels & Nistér, "Recent
//! developments on direct relative orientation", 2006: the Gröbner-basis / action-matrix form
//! of Nistér's solver).
//!
//! On normalised coordinates (`x = K⁻¹·pixel`, undistorted) of current and desired points,
//! `x_dᵀ E x_c = 0`. Five correspondences leave a 4-dimensional null space
//! E = x·X + y·Y + z·Z + W; the ten cubic constraints det E = 0 and 2·E·Eᵀ·E − tr(E·Eᵀ)·E = 0
//! in (x, y, z) are eliminated to express the ten cubic monomials in the ten of degree ≤ 2,
//! which gives the 10×10 matrix of multiplication by x on that basis. Its real eigenvalues and
//! eigenvectors are the up to ten real solutions.

use nalgebra::{Matrix3, SMatrix, SVector};

use super::fundamental::epipolar_row;
use super::linalg::{mat3_from_row_major, normalize_frobenius, null_space_9};

/// Exponents (x, y, z) of the linear basis x, y, z, 1.
const LIN: [[u8; 3]; 4] = [[1, 0, 0], [0, 1, 0], [0, 0, 1], [0, 0, 0]];
/// The degree ≤ 2 monomials: xx, xy, yy, xz, yz, zz, x, y, z, 1 (the action matrix's basis).
const QUAD: [[u8; 3]; 10] = [
    [2, 0, 0],
    [1, 1, 0],
    [0, 2, 0],
    [1, 0, 1],
    [0, 1, 1],
    [0, 0, 2],
    [1, 0, 0],
    [0, 1, 0],
    [0, 0, 1],
    [0, 0, 0],
];
/// The cubic monomials (eliminated) followed by [`QUAD`].
const CUBIC: [[u8; 3]; 20] = [
    [3, 0, 0],
    [2, 1, 0],
    [1, 2, 0],
    [0, 3, 0],
    [2, 0, 1],
    [1, 1, 1],
    [0, 2, 1],
    [1, 0, 2],
    [0, 1, 2],
    [0, 0, 3],
    [2, 0, 0],
    [1, 1, 0],
    [0, 2, 0],
    [1, 0, 1],
    [0, 1, 1],
    [0, 0, 2],
    [1, 0, 0],
    [0, 1, 0],
    [0, 0, 1],
    [0, 0, 0],
];

const fn index_of<const N: usize>(list: &[[u8; 3]; N], e: [u8; 3]) -> usize {
    let mut i = 0;
    while i < N {
        if list[i][0] == e[0] && list[i][1] == e[1] && list[i][2] == e[2] {
            return i;
        }
        i += 1;
    }
    usize::MAX
}

const fn lin_lin_table() -> [[usize; 4]; 4] {
    let mut t = [[0; 4]; 4];
    let mut i = 0;
    while i < 4 {
        let mut j = 0;
        while j < 4 {
            let e = [
                LIN[i][0] + LIN[j][0],
                LIN[i][1] + LIN[j][1],
                LIN[i][2] + LIN[j][2],
            ];
            t[i][j] = index_of(&QUAD, e);
            j += 1;
        }
        i += 1;
    }
    t
}

const fn quad_lin_table() -> [[usize; 4]; 10] {
    let mut t = [[0; 4]; 10];
    let mut i = 0;
    while i < 10 {
        let mut j = 0;
        while j < 4 {
            let e = [
                QUAD[i][0] + LIN[j][0],
                QUAD[i][1] + LIN[j][1],
                QUAD[i][2] + LIN[j][2],
            ];
            t[i][j] = index_of(&CUBIC, e);
            j += 1;
        }
        i += 1;
    }
    t
}

const LL: [[usize; 4]; 4] = lin_lin_table();
const QL: [[usize; 4]; 10] = quad_lin_table();

type Lin = [f64; 4];
type Quad = [f64; 10];
type Cubic = [f64; 20];

fn mul_ll(a: &Lin, b: &Lin) -> Quad {
    let mut out = [0.0; 10];
    for (row, ai) in LL.iter().zip(a) {
        for (&k, bj) in row.iter().zip(b) {
            out[k] += ai * bj;
        }
    }
    out
}

fn mul_ql(a: &Quad, b: &Lin) -> Cubic {
    let mut out = [0.0; 20];
    for (row, ai) in QL.iter().zip(a) {
        for (&k, bj) in row.iter().zip(b) {
            out[k] += ai * bj;
        }
    }
    out
}

fn add_q(a: &mut Quad, b: &Quad, s: f64) {
    for (x, y) in a.iter_mut().zip(b) {
        *x += s * y;
    }
}

fn add_c(a: &mut Cubic, b: &Cubic, s: f64) {
    for (x, y) in a.iter_mut().zip(b) {
        *x += s * y;
    }
}

/// Essential matrices (unit Frobenius norm, up to ten) consistent with five correspondences
/// in normalised coordinates; empty for a degenerate sample.
pub fn five_point(current: &[[f64; 2]; 5], desired: &[[f64; 2]; 5]) -> Vec<Matrix3<f64>> {
    let rows: [[f64; 9]; 5] = std::array::from_fn(|i| epipolar_row(current[i], desired[i]));
    let Some(basis) = null_space_9::<5, 4>(&rows) else {
        return Vec::new();
    };
    // E[i][j] as a linear polynomial in (x, y, z, 1).
    let e: [[Lin; 3]; 3] = std::array::from_fn(|i| {
        std::array::from_fn(|j| {
            let k = 3 * i + j;
            [basis[0][k], basis[1][k], basis[2][k], basis[3][k]]
        })
    });
    // E·Eᵀ (quadratic) and its trace.
    let mut eet = [[[0.0; 10]; 3]; 3];
    for (i, row) in eet.iter_mut().enumerate() {
        for (j, entry) in row.iter_mut().enumerate() {
            for (eik, ejk) in e[i].iter().zip(&e[j]) {
                add_q(entry, &mul_ll(eik, ejk), 1.0);
            }
        }
    }
    let mut trace = [0.0; 10];
    for (i, row) in eet.iter().enumerate() {
        add_q(&mut trace, &row[i], 1.0);
    }
    let mut m = SMatrix::<f64, 10, 20>::zeros();
    // 2·E·Eᵀ·E − tr(E·Eᵀ)·E = 0: nine cubics.
    for i in 0..3 {
        for j in 0..3 {
            let mut c = [0.0; 20];
            for (k, ek) in e.iter().enumerate() {
                add_c(&mut c, &mul_ql(&eet[i][k], &ek[j]), 2.0);
            }
            add_c(&mut c, &mul_ql(&trace, &e[i][j]), -1.0);
            for (col, v) in c.iter().enumerate() {
                m[(3 * i + j, col)] = *v;
            }
        }
    }
    // det E = 0, by the first row's cofactors.
    let mut det = [0.0; 20];
    for j in 0..3 {
        let (a, b) = ((j + 1) % 3, (j + 2) % 3);
        let mut minor = mul_ll(&e[1][a], &e[2][b]);
        add_q(&mut minor, &mul_ll(&e[1][b], &e[2][a]), -1.0);
        add_c(&mut det, &mul_ql(&minor, &e[0][j]), 1.0);
    }
    for (col, v) in det.iter().enumerate() {
        m[(9, col)] = *v;
    }
    // Cubic monomials = −B · (quadratic basis).
    let left: SMatrix<f64, 10, 10> = m.fixed_columns::<10>(0).into_owned();
    let right: SMatrix<f64, 10, 10> = m.fixed_columns::<10>(10).into_owned();
    let Some(b) = left.full_piv_lu().solve(&right) else {
        return Vec::new();
    };
    if !b.iter().all(|v| v.is_finite()) {
        return Vec::new();
    }
    // Multiplication by x on (xx, xy, yy, xz, yz, zz, x, y, z, 1): x·xx = xxx (cubic 0),
    // x·xy = xxy (1), x·yy = xyy (2), x·xz = xxz (4), x·yz = xyz (5), x·zz = xzz (7),
    // x·x = xx, x·y = xy, x·z = xz, x·1 = x.
    let mut action = SMatrix::<f64, 10, 10>::zeros();
    for (row, cubic) in [0usize, 1, 2, 4, 5, 7].into_iter().enumerate() {
        for col in 0..10 {
            action[(row, col)] = -b[(cubic, col)];
        }
    }
    action[(6, 0)] = 1.0;
    action[(7, 1)] = 1.0;
    action[(8, 3)] = 1.0;
    action[(9, 6)] = 1.0;
    let Some(schur) = nalgebra::linalg::Schur::try_new(action, 1e-14, 1000) else {
        return Vec::new();
    };
    let eigenvalues = schur.complex_eigenvalues();
    let mut out = Vec::with_capacity(10);
    for lambda in eigenvalues.iter() {
        if lambda.im.abs() > 1e-8 * (1.0 + lambda.re.abs()) {
            continue;
        }
        let x = lambda.re;
        // The eigenvector with its last entry (the monomial 1) fixed to 1: least squares on
        // (A − λI)[:, 0..9]·v = −(A − λI)[:, 9].
        let mut shifted = action;
        for k in 0..10 {
            shifted[(k, k)] -= x;
        }
        let a9: SMatrix<f64, 10, 9> = shifted.fixed_columns::<9>(0).into_owned();
        let rhs: SVector<f64, 10> = -shifted.column(9);
        let qr = a9.qr();
        let qtb = qr.q().transpose() * rhs;
        let Some(v) = qr.r().solve_upper_triangular(&qtb) else {
            continue;
        };
        let (y, z) = (v[7], v[8]);
        let mut ev = [0.0; 9];
        for (k, value) in ev.iter_mut().enumerate() {
            *value = x * basis[0][k] + y * basis[1][k] + z * basis[2][k] + basis[3][k];
        }
        if let Some(em) = normalize_frobenius(&mat3_from_row_major(&ev)) {
            out.push(em);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Rotation3, Vector3};

    #[test]
    fn recovers_the_true_essential_matrix() {
        let r = Rotation3::from_euler_angles(0.1, -0.2, 0.05);
        let t = Vector3::new(0.3, -0.1, 1.0);
        let truth = t.cross_matrix() * r.matrix();
        let truth = truth / truth.norm();
        let pts = [
            [0.1, 0.2, 4.0],
            [-0.5, 0.3, 5.0],
            [0.7, -0.4, 6.0],
            [-0.2, -0.6, 3.5],
            [0.4, 0.5, 7.0],
        ];
        let mut c = [[0.0; 2]; 5];
        let mut d = [[0.0; 2]; 5];
        for (k, p) in pts.iter().enumerate() {
            let xc = Vector3::new(p[0], p[1], p[2]);
            let xd = r * xc + t;
            c[k] = [xc.x / xc.z, xc.y / xc.z];
            d[k] = [xd.x / xd.z, xd.y / xd.z];
        }
        let sols = five_point(&c, &d);
        assert!(!sols.is_empty());
        let best = sols
            .iter()
            .map(|e| (e - truth).norm().min((e + truth).norm()))
            .fold(f64::INFINITY, f64::min);
        assert!(best < 1e-8, "closest solution {best}");
        for e in &sols {
            for (ck, dk) in c.iter().zip(&d) {
                let v = Vector3::new(dk[0], dk[1], 1.0).dot(&(e * Vector3::new(ck[0], ck[1], 1.0)));
                assert!(v.abs() < 1e-9);
            }
        }
    }
}
