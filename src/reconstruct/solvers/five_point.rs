//! The five-point essential-matrix solver (Stewénius): polynomials in x, y, z of degree ≤ 3.

use super::*;

/// Monomial exponents `(x, y, z)`: the 10 cubic monomials first, then the action-matrix basis
/// {x², xy, xz, y², yz, z², x, y, z, 1}.
const MONOMIALS: [[u8; 3]; 20] = [
    [3, 0, 0],
    [2, 1, 0],
    [2, 0, 1],
    [1, 2, 0],
    [1, 1, 1],
    [1, 0, 2],
    [0, 3, 0],
    [0, 2, 1],
    [0, 1, 2],
    [0, 0, 3],
    [2, 0, 0],
    [1, 1, 0],
    [1, 0, 1],
    [0, 2, 0],
    [0, 1, 1],
    [0, 0, 2],
    [1, 0, 0],
    [0, 1, 0],
    [0, 0, 1],
    [0, 0, 0],
];

/// Marker for a product of degree above 3.
const OVERFLOW: u8 = u8::MAX;

/// `PRODUCT[i][j]`: index of the monomial `MONOMIALS[i] · MONOMIALS[j]`, or `OVERFLOW`.
const PRODUCT: [[u8; 20]; 20] = product_table();

const fn product_table() -> [[u8; 20]; 20] {
    let mut t = [[OVERFLOW; 20]; 20];
    let mut i = 0;
    while i < 20 {
        let mut j = 0;
        while j < 20 {
            let e = [
                MONOMIALS[i][0] + MONOMIALS[j][0],
                MONOMIALS[i][1] + MONOMIALS[j][1],
                MONOMIALS[i][2] + MONOMIALS[j][2],
            ];
            let mut k = 0;
            while k < 20 {
                if MONOMIALS[k][0] == e[0] && MONOMIALS[k][1] == e[1] && MONOMIALS[k][2] == e[2] {
                    t[i][j] = k as u8;
                }
                k += 1;
            }
            j += 1;
        }
        i += 1;
    }
    t
}

/// A polynomial of degree ≤ 3 in x, y, z with coefficients in `MONOMIALS` order.
#[derive(Debug, Clone, Copy)]
struct Poly3([f64; 20]);

impl Poly3 {
    /// `a·x + b·y + c·z + d`.
    fn linear(a: f64, b: f64, c: f64, d: f64) -> Poly3 {
        let mut p = [0.0; 20];
        p[16] = a;
        p[17] = b;
        p[18] = c;
        p[19] = d;
        Poly3(p)
    }
}

impl std::ops::Add for Poly3 {
    type Output = Poly3;
    fn add(self, o: Poly3) -> Poly3 {
        Poly3(std::array::from_fn(|i| self.0[i] + o.0[i]))
    }
}

impl std::ops::Sub for Poly3 {
    type Output = Poly3;
    fn sub(self, o: Poly3) -> Poly3 {
        Poly3(std::array::from_fn(|i| self.0[i] - o.0[i]))
    }
}

impl std::ops::Mul<f64> for Poly3 {
    type Output = Poly3;
    fn mul(self, s: f64) -> Poly3 {
        Poly3(self.0.map(|v| v * s))
    }
}

impl std::ops::Mul for Poly3 {
    type Output = Poly3;
    /// Product; callers only multiply polynomials whose degrees sum to at most 3.
    fn mul(self, o: Poly3) -> Poly3 {
        let mut p = [0.0; 20];
        for (i, &a) in self.0.iter().enumerate().filter(|(_, a)| **a != 0.0) {
            for (j, &b) in o.0.iter().enumerate().filter(|(_, b)| **b != 0.0) {
                let k = PRODUCT[i][j];
                debug_assert!(k != OVERFLOW, "degree overflow in Poly3 product");
                if k != OVERFLOW {
                    p[k as usize] += a * b;
                }
            }
        }
        Poly3(p)
    }
}

/// The 10 cubic constraints (det E = 0 and 2EEᵀE − tr(EEᵀ)E = 0) on `E = xX + yY + zZ + W`.
fn essential_constraints(basis: &[Matrix3<f64>; 4]) -> [Poly3; 10] {
    let [bx, by, bz, bw] = basis;
    let e: [[Poly3; 3]; 3] = std::array::from_fn(|i| {
        std::array::from_fn(|j| Poly3::linear(bx[(i, j)], by[(i, j)], bz[(i, j)], bw[(i, j)]))
    });
    let eet: [[Poly3; 3]; 3] = std::array::from_fn(|i| {
        std::array::from_fn(|j| e[i][0] * e[j][0] + e[i][1] * e[j][1] + e[i][2] * e[j][2])
    });
    let trace = eet[0][0] + eet[1][1] + eet[2][2];
    let mut out = [Poly3([0.0; 20]); 10];
    out[0] = e[0][0] * (e[1][1] * e[2][2] - e[1][2] * e[2][1])
        - e[0][1] * (e[1][0] * e[2][2] - e[1][2] * e[2][0])
        + e[0][2] * (e[1][0] * e[2][1] - e[1][1] * e[2][0]);
    for i in 0..3 {
        for j in 0..3 {
            let eete = eet[i][0] * e[0][j] + eet[i][1] * e[1][j] + eet[i][2] * e[2][j];
            out[1 + 3 * i + j] = eete * 2.0 - trace * e[i][j];
        }
    }
    out
}

/// Gauss–Jordan elimination with partial pivoting on the first 10 columns; `None` if singular.
fn gauss_jordan(m: &mut [[f64; 20]; 10]) -> Option<()> {
    let scale = m.iter().flatten().fold(0.0f64, |a, v| a.max(v.abs()));
    if !scale.is_finite() || scale == 0.0 {
        return None;
    }
    for col in 0..10 {
        let piv = (col..10).max_by(|&a, &b| m[a][col].abs().total_cmp(&m[b][col].abs()))?;
        if m[piv][col].abs() <= 1e-13 * scale {
            return None;
        }
        m.swap(col, piv);
        let inv = 1.0 / m[col][col];
        m[col].iter_mut().for_each(|v| *v *= inv);
        let pivot_row = m[col];
        for (r, row) in m.iter_mut().enumerate() {
            let f = row[col];
            if r != col && f != 0.0 {
                row.iter_mut()
                    .zip(pivot_row.iter())
                    .for_each(|(v, p)| *v -= f * p);
            }
        }
    }
    Some(())
}

/// Right null space (4 matrices, row-major 3×3) of the 5×9 epipolar constraint matrix.
fn epipolar_null_space(x1: &[Vector2<f64>], x2: &[Vector2<f64>]) -> Option<[Matrix3<f64>; 4]> {
    let mut a = DMatrix::zeros(5, 9);
    for (r, (p, q)) in x1.iter().zip(x2).enumerate() {
        let (p, q) = (hom(p), hom(q));
        for i in 0..3 {
            for j in 0..3 {
                a[(r, 3 * i + j)] = q[i] * p[j];
            }
        }
    }
    let (s, vt) = svd_v(a)?;
    if s[4] <= 1e-10 * s[0] {
        return None;
    }
    Some(std::array::from_fn(|k| {
        let row = vt.row(5 + k);
        Matrix3::from_fn(|i, j| row[3 * i + j])
    }))
}

/// All real essential matrices (Frobenius norm 1) consistent with exactly 5 correspondences in
/// normalised coordinates, `x2ᵀ E x1 = 0`. Empty on degenerate or invalid input.
pub fn essential_five_point(x1: &[Vector2<f64>], x2: &[Vector2<f64>]) -> Vec<Matrix3<f64>> {
    if x1.len() != 5 || x2.len() != 5 || !x1.iter().chain(x2).all(finite2) {
        return Vec::new();
    }
    let Some(basis) = epipolar_null_space(x1, x2) else {
        return Vec::new();
    };
    let mut coeffs = essential_constraints(&basis).map(|p| p.0);
    if gauss_jordan(&mut coeffs).is_none() {
        return Vec::new();
    }
    // Action matrix of multiplication by x on the basis b: M·b = x·b.
    let mut m = SMatrix::<f64, 10, 10>::zeros();
    for (j, row) in coeffs.iter().take(6).enumerate() {
        for k in 0..10 {
            m[(j, k)] = -row[10 + k];
        }
    }
    for (j, k) in [(6, 0), (7, 1), (8, 2), (9, 6)] {
        m[(j, k)] = 1.0;
    }
    if m.iter().any(|v| !v.is_finite()) {
        return Vec::new();
    }
    let Some(schur) = Schur::try_new(m, f64::EPSILON, 2000) else {
        return Vec::new();
    };
    let mut out = Vec::new();
    for lambda in schur.complex_eigenvalues().iter() {
        if lambda.im.abs() > 1e-6 * (1.0 + lambda.re.abs()) {
            continue;
        }
        let shifted = m - SMatrix::<f64, 10, 10>::identity() * lambda.re;
        let Some(vt) = SVD::try_new(shifted, false, true, f64::EPSILON, 2000).and_then(|s| s.v_t)
        else {
            continue;
        };
        let v = vt.row(9);
        if v[9].abs() < 1e-12 * v.norm() {
            continue;
        }
        let (x, y, z) = (v[6] / v[9], v[7] / v[9], v[8] / v[9]);
        let e = basis[0] * x + basis[1] * y + basis[2] * z + basis[3];
        let n = e.norm();
        if n.is_finite() && n > 0.0 {
            out.push(e / n);
        }
    }
    out
}
