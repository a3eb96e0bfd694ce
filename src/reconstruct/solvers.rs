//! Minimal and robust geometric solvers for calibrated structure from motion: the five-point
//! essential matrix (Stewénius), essential decomposition with cheirality, homography DLT and its
//! calibrated decomposition, linear multi-view triangulation, P3P + RANSAC + robust pose
//! refinement, and adaptive RANSAC wrappers.
//!
//! All image points are normalised coordinates `((u − cx)/f, (v − cy)/f)` unless stated.
//! Poses are world-to-camera (`x_cam = R·X + t`); in two-view problems camera 1 is the identity.

use super::pose::Pose;
use nalgebra::{
    DMatrix, DVector, Matrix3, Matrix5, Matrix6, SMatrix, SVD, Schur, Vector2, Vector3,
};
use nalgebra::{Matrix2x3, Matrix2x6, Vector5, Vector6};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// RANSAC settings shared by all robust estimators.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RansacOptions {
    /// Inlier threshold in normalised image units (pixels / f).
    pub threshold: f64,
    /// Probability of drawing at least one all-inlier sample, in (0, 1).
    pub confidence: f64,
    /// Upper bound on the number of samples.
    pub max_iterations: usize,
    /// Seed of the ChaCha8 sampler.
    pub seed: u64,
}

impl Default for RansacOptions {
    /// Threshold 0.004 (≈ 2 px at f = 550), confidence 0.999, 1000 iterations, seed 0.
    fn default() -> Self {
        RansacOptions {
            threshold: 0.004,
            confidence: 0.999,
            max_iterations: 1000,
            seed: 0,
        }
    }
}

/// A robustly estimated two-view model (essential matrix or homography, Frobenius norm 1).
#[derive(Debug, Clone, PartialEq)]
pub struct TwoView {
    /// `E` with `x2ᵀ E x1 = 0`, or `H` with `x2 ~ H x1` (homogeneous normalised coordinates).
    pub model: Matrix3<f64>,
    /// Per-correspondence inlier flags.
    pub inliers: Vec<bool>,
    /// MSAC score `Σ max(0, 1 − d²/τ²)` (higher is better, at most the inlier count).
    pub score: f64,
}

// ---------------------------------------------------------------------------------------------
// Small linear-algebra helpers
// ---------------------------------------------------------------------------------------------

fn hom(p: &Vector2<f64>) -> Vector3<f64> {
    Vector3::new(p.x, p.y, 1.0)
}

fn finite2(p: &Vector2<f64>) -> bool {
    p.x.is_finite() && p.y.is_finite()
}

fn finite3(p: &Vector3<f64>) -> bool {
    p.x.is_finite() && p.y.is_finite() && p.z.is_finite()
}

fn skew(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

/// Singular values (descending) and full `Vᵀ` of `a`, padding rows with zeros when `a` is wide.
fn svd_v(a: DMatrix<f64>) -> Option<(DVector<f64>, DMatrix<f64>)> {
    if a.iter().any(|v| !v.is_finite()) {
        return None;
    }
    let (r, c) = a.shape();
    let a = if r < c {
        let mut p = DMatrix::zeros(c, c);
        p.view_mut((0, 0), (r, c)).copy_from(&a);
        p
    } else {
        a
    };
    let svd = SVD::try_new(a, false, true, f64::EPSILON, 2000)?;
    Some((svd.singular_values, svd.v_t?))
}

/// `(U, σ, Vᵀ)` of a 3×3 matrix with σ descending.
fn svd3(m: &Matrix3<f64>) -> Option<(Matrix3<f64>, Vector3<f64>, Matrix3<f64>)> {
    if m.iter().any(|v| !v.is_finite()) {
        return None;
    }
    let d = DMatrix::from_column_slice(3, 3, m.as_slice());
    let svd = SVD::try_new(d, true, true, f64::EPSILON, 2000)?;
    let u = Matrix3::from_column_slice(svd.u.as_ref()?.as_slice());
    let vt = Matrix3::from_column_slice(svd.v_t.as_ref()?.as_slice());
    let s = Vector3::from_column_slice(svd.singular_values.as_slice());
    Some((u, s, vt))
}

/// The rotation closest to `m` in the Frobenius sense.
fn nearest_rotation(m: &Matrix3<f64>) -> Option<Matrix3<f64>> {
    let (u, _, vt) = svd3(m)?;
    let d = (u * vt).determinant().signum();
    Some(u * Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, d)) * vt)
}

/// Real roots of `Σ c[i]·xⁱ` (companion-matrix eigenvalues polished by Newton steps).
fn real_roots(c: &[f64]) -> Vec<f64> {
    let scale = c.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    if !scale.is_finite() || scale == 0.0 {
        return Vec::new();
    }
    let mut deg = c.len().saturating_sub(1);
    while deg > 0 && c[deg].abs() <= 1e-12 * scale {
        deg -= 1;
    }
    if deg == 0 {
        return Vec::new();
    }
    let mut comp = DMatrix::zeros(deg, deg);
    for i in 0..deg {
        if i + 1 < deg {
            comp[(i + 1, i)] = 1.0;
        }
        comp[(i, deg - 1)] = -c[i] / c[deg];
    }
    let Some(schur) = Schur::try_new(comp, f64::EPSILON, 1000) else {
        return Vec::new();
    };
    let eval = |x: f64| c[..=deg].iter().rev().fold(0.0, |a, &k| a * x + k);
    let deriv = |x: f64| (1..=deg).rev().fold(0.0, |a, i| a * x + i as f64 * c[i]);
    schur
        .complex_eigenvalues()
        .iter()
        .filter(|z| z.im.abs() <= 1e-6 * (1.0 + z.re.abs()))
        .map(|z| {
            let mut x = z.re;
            for _ in 0..3 {
                let step = eval(x) / deriv(x);
                if !(step.is_finite() && eval(x - step).abs() < eval(x).abs()) {
                    break;
                }
                x -= step;
            }
            x
        })
        .filter(|x| x.is_finite())
        .collect()
}

// ---------------------------------------------------------------------------------------------
// Five-point solver (Stewénius): polynomials in x, y, z of degree ≤ 3
// ---------------------------------------------------------------------------------------------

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

// ---------------------------------------------------------------------------------------------
// Essential decomposition and cheirality
// ---------------------------------------------------------------------------------------------

/// `E = [t]× R` of a relative pose (camera 1 = identity).
pub fn essential_from_pose(pose: &Pose) -> Matrix3<f64> {
    skew(&pose.t) * pose.r
}

/// The four `(R, t)` with `E ~ [t]× R`, `|t| = 1`.
fn essential_decompositions(e: &Matrix3<f64>) -> Option<[Pose; 4]> {
    let (mut u, s, mut vt) = svd3(e)?;
    if s[0] <= 0.0 {
        return None;
    }
    if u.determinant() < 0.0 {
        u = -u;
    }
    if vt.determinant() < 0.0 {
        vt = -vt;
    }
    let w = Matrix3::new(0.0, -1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0);
    let r1 = u * w * vt;
    let r2 = u * w.transpose() * vt;
    let t: Vector3<f64> = u.column(2).into_owned();
    Some([
        Pose { r: r1, t },
        Pose { r: r1, t: -t },
        Pose { r: r2, t },
        Pose { r: r2, t: -t },
    ])
}

/// Depths `(d1, d2)` minimising `|d2·x2 − (d1·R·x1 + t)|`; `None` for parallel rays.
fn two_view_depths(pose: &Pose, p1: &Vector2<f64>, p2: &Vector2<f64>) -> Option<(f64, f64)> {
    let a = pose.r * hom(p1);
    let b = hom(p2);
    let (p, q, s) = (a.dot(&a), a.dot(&b), b.dot(&b));
    let det = p * s - q * q;
    if det <= 1e-14 * p * s {
        return None;
    }
    let (m, n) = (-a.dot(&pose.t), b.dot(&pose.t));
    let d1 = (m * s + q * n) / det;
    let d2 = (p * n + q * m) / det;
    (d1.is_finite() && d2.is_finite()).then_some((d1, d2))
}

/// Number of correspondences triangulated in front of both cameras.
fn count_in_front(pose: &Pose, x1: &[Vector2<f64>], x2: &[Vector2<f64>]) -> usize {
    x1.iter()
        .zip(x2)
        .filter(
            |(p, q)| matches!(two_view_depths(pose, p, q), Some((d1, d2)) if d1 > 0.0 && d2 > 0.0),
        )
        .count()
}

/// Relative pose of camera 2 (camera 1 = identity) from an essential matrix: the one of the four
/// decompositions that puts most correspondences in front of both cameras, with `|t| = 1`, and
/// that count. `None` on invalid input or if no point is in front.
pub fn pose_from_essential(
    e: &Matrix3<f64>,
    x1: &[Vector2<f64>],
    x2: &[Vector2<f64>],
) -> Option<(Pose, usize)> {
    if x1.len() != x2.len() || x1.is_empty() {
        return None;
    }
    let best = essential_decompositions(e)?
        .into_iter()
        .map(|p| (p, count_in_front(&p, x1, x2)))
        .max_by_key(|&(_, c)| c)?;
    (best.1 > 0).then_some(best)
}

// ---------------------------------------------------------------------------------------------
// Homography
// ---------------------------------------------------------------------------------------------

/// Hartley conditioning: centroid to the origin, mean distance √2. `None` if all coincide.
fn conditioning(x: &[Vector2<f64>]) -> Option<Matrix3<f64>> {
    let n = x.len() as f64;
    let c = x.iter().fold(Vector2::zeros(), |a, p| a + p) / n;
    let mean = x.iter().map(|p| (p - c).norm()).sum::<f64>() / n;
    if !(mean.is_finite() && mean > 1e-12) {
        return None;
    }
    let s = std::f64::consts::SQRT_2 / mean;
    Some(Matrix3::new(
        s,
        0.0,
        -s * c.x,
        0.0,
        s,
        -s * c.y,
        0.0,
        0.0,
        1.0,
    ))
}

/// Homography `x2 ~ H x1` from ≥ 4 correspondences by the conditioned DLT, Frobenius norm 1 and
/// `det H > 0`. `None` on invalid input or degenerate configurations (e.g. collinear points).
pub fn homography_dlt(x1: &[Vector2<f64>], x2: &[Vector2<f64>]) -> Option<Matrix3<f64>> {
    if x1.len() != x2.len() || x1.len() < 4 || !x1.iter().chain(x2).all(finite2) {
        return None;
    }
    let (t1, t2) = (conditioning(x1)?, conditioning(x2)?);
    let mut a = DMatrix::zeros(2 * x1.len(), 9);
    for (i, (p, q)) in x1.iter().zip(x2).enumerate() {
        let p = t1 * hom(p);
        let q = t2 * hom(q);
        for k in 0..3 {
            a[(2 * i, 3 + k)] = -q.z * p[k];
            a[(2 * i, 6 + k)] = q.y * p[k];
            a[(2 * i + 1, k)] = q.z * p[k];
            a[(2 * i + 1, 6 + k)] = -q.x * p[k];
        }
    }
    let (s, vt) = svd_v(a)?;
    if s[7] <= 1e-9 * s[0] {
        return None;
    }
    let row = vt.row(8);
    let hn = Matrix3::from_fn(|i, j| row[3 * i + j]);
    let h = t2.try_inverse()? * hn * t1;
    let n = h.norm();
    let det = h.determinant() / (n * n * n);
    if !det.is_finite() || det.abs() < 1e-10 {
        return None;
    }
    Some(h * det.signum() / n)
}

/// Squared symmetric transfer error `(|x2 − H x1|² + |x1 − H⁻¹ x2|²) / 2` (normalised units²);
/// `h_inv` must be `H⁻¹`. Infinite when a point maps to infinity.
pub fn homography_transfer_error_sq(
    h: &Matrix3<f64>,
    h_inv: &Matrix3<f64>,
    x1: &Vector2<f64>,
    x2: &Vector2<f64>,
) -> f64 {
    let transfer = |m: &Matrix3<f64>, a: &Vector2<f64>, b: &Vector2<f64>| {
        let q = m * hom(a);
        if q.z.abs() < 1e-12 {
            f64::INFINITY
        } else {
            (Vector2::new(q.x / q.z, q.y / q.z) - b).norm_squared()
        }
    };
    let d = 0.5 * (transfer(h, x1, x2) + transfer(h_inv, x2, x1));
    if d.is_nan() { f64::INFINITY } else { d }
}

/// Decomposes a calibrated homography `H ~ R + t·nᵀ` (plane `nᵀX = 1` in camera 1, so `t` is
/// scaled by 1 / plane distance) into up to 4 `(pose of camera 2, unit normal n)` solutions.
/// Assumes both cameras are on the same side of the plane (`det H > 0` after sign fixing). A pure
/// rotation (`H ~ R`) yields the single solution `(R, 0)` with normal `(0, 0, 1)`.
pub fn decompose_homography(h: &Matrix3<f64>) -> Vec<(Pose, Vector3<f64>)> {
    decompose(h).unwrap_or_default()
}

fn decompose(h: &Matrix3<f64>) -> Option<Vec<(Pose, Vector3<f64>)>> {
    let (_, s, vt) = svd3(h)?;
    if s[1] <= 1e-12 * s[0] {
        return None;
    }
    let h = h * h.determinant().signum() / s[1];
    let (s1, s3) = ((s[0] / s[1]).powi(2), (s[2] / s[1]).powi(2));
    if s1 - s3 < 1e-12 {
        let pose = Pose {
            r: nearest_rotation(&h)?,
            t: Vector3::zeros(),
        };
        return Some(vec![(pose, Vector3::z())]);
    }
    let v = vt.transpose();
    let (v1, v2, v3) = (v.column(0), v.column(1), v.column(2));
    let (a, b, c) = (
        (1.0 - s3).max(0.0).sqrt(),
        (s1 - 1.0).max(0.0).sqrt(),
        (s1 - s3).sqrt(),
    );
    let mut out = Vec::with_capacity(4);
    for sign in [1.0, -1.0] {
        let u = (v1 * a + v3 * (sign * b)) / c;
        let n = v2.cross(&u);
        let (hv2, hu) = (h * v2, h * u);
        let w = Matrix3::from_columns(&[hv2, hu, hv2.cross(&hu)]);
        let basis = Matrix3::from_columns(&[v2.into_owned(), u, n]);
        let r = nearest_rotation(&(w * basis.transpose()))?;
        let t = (h - r) * n;
        out.push((Pose { r, t }, n));
        out.push((Pose { r, t: -t }, -n));
    }
    Some(out)
}

/// Rotation `R` of a pure-rotation pair (`x2 ~ R·x1`, camera centres coincide) by aligning the
/// unit bearing vectors (Kabsch / Wahba least squares). The 3-DoF estimate to use for
/// near-pure-rotation pairs, where the homography's split into `R + t·nᵀ` is ill-conditioned.
/// `None` with fewer than 2 valid correspondences or a degenerate configuration.
pub fn rotation_from_bearings(x1: &[Vector2<f64>], x2: &[Vector2<f64>]) -> Option<Matrix3<f64>> {
    if x1.len() != x2.len() || x1.len() < 2 || !x1.iter().chain(x2).all(finite2) {
        return None;
    }
    let m = x1.iter().zip(x2).fold(Matrix3::zeros(), |m, (a, b)| {
        m + hom(b).normalize() * hom(a).normalize().transpose()
    });
    let (_, s, _) = svd3(&m)?;
    if s[1] <= 1e-12 * s[0] {
        return None;
    }
    nearest_rotation(&m)
}

/// The homography's decompositions with correspondences in front of both cameras (on the plane
/// `nᵀX = 1`): `(pose, normal, count in front, Sampson error of E = [t]×R over all pairs)`.
/// The Sampson error separates the two-fold ambiguity only when some points lie off the plane.
pub fn homography_poses(
    h: &Matrix3<f64>,
    x1: &[Vector2<f64>],
    x2: &[Vector2<f64>],
) -> Vec<(Pose, Vector3<f64>, usize, f64)> {
    if x1.len() != x2.len() || x1.is_empty() {
        return Vec::new();
    }
    let in_front = |pose: &Pose, n: &Vector3<f64>| {
        x1.iter()
            .filter(|p| {
                let ray = hom(p);
                let proj = n.dot(&ray);
                proj > 0.0 && pose.apply(&(ray / proj)).z > 0.0
            })
            .count()
    };
    let sampson = |pose: &Pose| {
        let e = essential_from_pose(pose);
        x1.iter()
            .zip(x2)
            .map(|(p, q)| sampson_error_sq(&e, p, q).min(1.0))
            .sum::<f64>()
    };
    decompose(h)
        .unwrap_or_default()
        .into_iter()
        .map(|(pose, n)| (pose, n, in_front(&pose, &n), sampson(&pose)))
        .filter(|c| c.2 > 0)
        .collect()
}

/// Picks the homography decomposition with most correspondences in front of both cameras; ties
/// are broken by the smaller Sampson error ([`homography_poses`]). Returns `(pose, normal, count)`.
pub fn pose_from_homography(
    h: &Matrix3<f64>,
    x1: &[Vector2<f64>],
    x2: &[Vector2<f64>],
) -> Option<(Pose, Vector3<f64>, usize)> {
    homography_poses(h, x1, x2)
        .into_iter()
        .max_by(|a, b| a.2.cmp(&b.2).then(b.3.total_cmp(&a.3)))
        .map(|(pose, n, count, _)| (pose, n, count))
}

// ---------------------------------------------------------------------------------------------
// Triangulation
// ---------------------------------------------------------------------------------------------

/// Linear (DLT) triangulation of one point seen in ≥ 2 views (`poses[i]` world-to-camera,
/// `x[i]` normalised). `None` on degenerate geometry (no baseline, point at infinity), invalid
/// input, or if the point is not in front of every camera.
pub fn triangulate(poses: &[Pose], x: &[Vector2<f64>]) -> Option<Vector3<f64>> {
    if poses.len() != x.len() || poses.len() < 2 || !x.iter().all(finite2) {
        return None;
    }
    let centres: Vec<Vector3<f64>> = poses.iter().map(Pose::center).collect();
    if !centres.iter().all(finite3) {
        return None;
    }
    let c0 = centres.iter().fold(Vector3::zeros(), |a, c| a + c) / centres.len() as f64;
    let spread = centres.iter().map(|c| (c - c0).norm()).fold(0.0, f64::max);
    let scale = if spread > 0.0 { spread } else { 1.0 };
    let mut a = DMatrix::zeros(2 * poses.len(), 4);
    for (i, (pose, p)) in poses.iter().zip(x).enumerate() {
        let t = (pose.r * c0 + pose.t) / scale;
        let rows = [(0, p.x), (1, p.y)];
        for (k, (axis, coord)) in rows.into_iter().enumerate() {
            let r = 2 * i + k;
            for j in 0..3 {
                a[(r, j)] = coord * pose.r[(2, j)] - pose.r[(axis, j)];
            }
            a[(r, 3)] = coord * t.z - t[axis];
            let n = a.row(r).norm();
            if n > 0.0 {
                a.row_mut(r).scale_mut(1.0 / n);
            }
        }
    }
    let (s, vt) = svd_v(a)?;
    if s[2] <= 1e-12 * s[0] {
        return None;
    }
    let v = vt.row(3);
    if v[3].abs() <= 1e-12 * v.norm() {
        return None;
    }
    let point = c0 + Vector3::new(v[0], v[1], v[2]) * (scale / v[3]);
    (finite3(&point) && poses.iter().all(|p| p.apply(&point).z > 0.0)).then_some(point)
}

/// Largest angle in degrees between the rays from the camera `centres` to `point`; 0 with fewer
/// than 2 usable rays.
pub fn triangulation_angle_deg(centres: &[Vector3<f64>], point: &Vector3<f64>) -> f64 {
    let rays: Vec<Vector3<f64>> = centres
        .iter()
        .filter_map(|c| (point - c).try_normalize(1e-12))
        .filter(finite3)
        .collect();
    let mut best = 0.0f64;
    for (i, a) in rays.iter().enumerate() {
        for b in &rays[i + 1..] {
            best = best.max(a.dot(b).clamp(-1.0, 1.0).acos());
        }
    }
    best.to_degrees()
}

// ---------------------------------------------------------------------------------------------
// P3P and PnP
// ---------------------------------------------------------------------------------------------

/// Product of two univariate polynomials (coefficients from degree 0 up).
fn poly_mul(a: &[f64], b: &[f64]) -> Vec<f64> {
    let mut p = vec![0.0; a.len() + b.len() - 1];
    for (i, x) in a.iter().enumerate() {
        for (j, y) in b.iter().enumerate() {
            p[i + j] += x * y;
        }
    }
    p
}

/// Orthonormal frame of a non-degenerate triangle (columns: edge, in-plane normal, plane normal).
fn triangle_frame(p: &[Vector3<f64>; 3]) -> Option<Matrix3<f64>> {
    let e1 = (p[1] - p[0]).try_normalize(1e-12)?;
    let e3 = e1.cross(&(p[2] - p[0])).try_normalize(1e-12)?;
    Some(Matrix3::from_columns(&[e1, e3.cross(&e1), e3]))
}

/// Poses (up to 4) mapping world points `w` onto the unit bearing rays `f` (Grunert's P3P).
fn p3p(f: &[Vector3<f64>; 3], w: &[Vector3<f64>; 3]) -> Vec<Pose> {
    let a2 = (w[1] - w[2]).norm_squared();
    let b2 = (w[0] - w[2]).norm_squared();
    let c2 = (w[0] - w[1]).norm_squared();
    if b2 <= 1e-18 || a2 <= 1e-18 || c2 <= 1e-18 {
        return Vec::new();
    }
    let (ca, cb, cg) = (f[1].dot(&f[2]), f[0].dot(&f[2]), f[0].dot(&f[1]));
    let (ra, rc) = (a2 / b2, c2 / b2);
    // With s2 = u·s1, s3 = v·s1 and q(v) = 1 + v² − 2v·cb: u = N(v)/D(v) and
    // N² − 2cg·N·D + (1 − rc·q)·D² = 0.
    let q = [1.0, -2.0 * cb, 1.0];
    let n = [-1.0 + (rc - ra), -2.0 * cb * (rc - ra), 1.0 + (rc - ra)];
    let d = [-2.0 * cg, 2.0 * ca];
    let nn = poly_mul(&n, &n);
    let nd = poly_mul(&n, &d);
    let dd = poly_mul(&d, &d);
    let one_minus = [1.0 - rc * q[0], -rc * q[1], -rc * q[2]];
    let tail = poly_mul(&one_minus, &dd);
    let quartic: Vec<f64> = (0..5)
        .map(|i| nn[i] - 2.0 * cg * nd.get(i).copied().unwrap_or(0.0) + tail[i])
        .collect();
    let world_frame = triangle_frame(w);
    let mut out = Vec::new();
    for v in real_roots(&quartic) {
        let qv = 1.0 + v * v - 2.0 * v * cb;
        let dv = 2.0 * (ca * v - cg);
        if qv <= 0.0 || dv.abs() < 1e-12 {
            continue;
        }
        let u = (n[0] + n[1] * v + n[2] * v * v) / dv;
        let s1 = (b2 / qv).sqrt();
        let s = [s1, u * s1, v * s1];
        if s.iter().any(|&x| !(x > 0.0 && x.is_finite())) {
            continue;
        }
        let cam = [f[0] * s[0], f[1] * s[1], f[2] * s[2]];
        if let (Some(fw), Some(fc)) = (world_frame, triangle_frame(&cam)) {
            let r = fc * fw.transpose();
            let cw = (w[0] + w[1] + w[2]) / 3.0;
            let cc = (cam[0] + cam[1] + cam[2]) / 3.0;
            out.push(Pose { r, t: cc - r * cw });
        }
    }
    out
}

/// Squared reprojection error (normalised units²); `None` at or behind the camera.
fn reprojection_sq(pose: &Pose, point: &Vector3<f64>, x: &Vector2<f64>) -> Option<f64> {
    let c = pose.apply(point);
    (c.z > 1e-9).then(|| (Vector2::new(c.x / c.z, c.y / c.z) - x).norm_squared())
}

/// Robust absolute pose from 3-D world points and their normalised observations: P3P inside an
/// adaptive MSAC loop, then Huber refinement (`refine_pose`) alternated with inlier re-selection.
/// Returns the world-to-camera pose and
/// inlier flags (reprojection error below `opts.threshold`). Needs ≥ 4 valid correspondences.
pub fn pnp_ransac(
    points: &[Vector3<f64>],
    x: &[Vector2<f64>],
    opts: &RansacOptions,
) -> Option<(Pose, Vec<bool>)> {
    if points.len() != x.len() || !valid_options(opts) {
        return None;
    }
    let valid: Vec<usize> = (0..x.len())
        .filter(|&i| finite3(&points[i]) && finite2(&x[i]))
        .collect();
    if valid.len() < 4 {
        return None;
    }
    let thr2 = opts.threshold * opts.threshold;
    let residuals = |pose: &Pose| {
        points
            .iter()
            .zip(x)
            .map(|(p, q)| reprojection_sq(pose, p, q).unwrap_or(f64::INFINITY))
            .collect::<Vec<f64>>()
    };
    let best = ransac::<3, Pose, _, _>(
        &valid,
        opts,
        |s| {
            let f = s.map(|i| hom(&x[i]).normalize());
            let w = s.map(|i| points[i]);
            p3p(&f, &w)
        },
        |pose| residuals(pose),
    )?
    .0;
    let (pose, res) = polish(best, thr2, residuals, |p, mask| {
        Some(refine_pose(p, points, x, mask))
    });
    let inliers = inlier_mask(&res, thr2);
    (inliers.iter().filter(|&&b| b).count() >= 4).then_some((pose, inliers))
}

/// Huber weight and loss of a residual norm `e` with scale `k`.
fn huber(e: f64, k: f64) -> (f64, f64) {
    if e <= k {
        (1.0, 0.5 * e * e)
    } else {
        (k / e, k * (e - 0.5 * k))
    }
}

/// Robust scale: 1.345 × 1.4826 × median of the residual norms (at least 1e-9).
fn huber_scale(sel: &[(Vector3<f64>, Vector2<f64>)], pose: &Pose) -> Option<f64> {
    let mut errs: Vec<f64> = sel
        .iter()
        .filter_map(|(p, q)| reprojection_sq(pose, p, q).map(f64::sqrt))
        .collect();
    if errs.len() < 3 {
        return None;
    }
    let mid = errs.len() / 2;
    let median = *errs.select_nth_unstable_by(mid, f64::total_cmp).1;
    Some((1.345 * 1.4826 * median).max(1e-9))
}

/// Huber cost of the selected correspondences; points behind the camera cost as an error of 1.
fn huber_cost(sel: &[(Vector3<f64>, Vector2<f64>)], pose: &Pose, k: f64) -> f64 {
    sel.iter()
        .map(|(w, q)| huber(reprojection_sq(pose, w, q).map_or(1.0, f64::sqrt), k).1)
        .sum()
}

/// IRLS normal equations `(Σ w JᵀJ, Σ w Jᵀr)` for the update `r ← exp(dw)·r, t ← t + dt`.
fn pose_normal_equations(
    sel: &[(Vector3<f64>, Vector2<f64>)],
    pose: &Pose,
    k: f64,
) -> (Matrix6<f64>, Vector6<f64>) {
    let mut h = Matrix6::zeros();
    let mut g = Vector6::zeros();
    for (w, q) in sel {
        let y = pose.r * w;
        let pc = y + pose.t;
        if pc.z <= 1e-9 {
            continue;
        }
        let iz = 1.0 / pc.z;
        let r = Vector2::new(pc.x * iz - q.x, pc.y * iz - q.y);
        let jp = Matrix2x3::new(iz, 0.0, -pc.x * iz * iz, 0.0, iz, -pc.y * iz * iz);
        let mut j = Matrix2x6::zeros();
        j.fixed_view_mut::<2, 3>(0, 0).copy_from(&(jp * -skew(&y)));
        j.fixed_view_mut::<2, 3>(0, 3).copy_from(&jp);
        let wgt = huber(r.norm(), k).0;
        h += j.transpose() * j * wgt;
        g += j.transpose() * r * wgt;
    }
    (h, g)
}

/// Refines a world-to-camera pose by Levenberg–Marquardt / IRLS on the reprojection error
/// (normalised units) of the flagged correspondences under a Huber loss whose scale is
/// re-estimated from the residuals' median every iteration. Returns the input pose when fewer
/// than 3 flagged points are usable.
pub fn refine_pose(
    pose: &Pose,
    points: &[Vector3<f64>],
    x: &[Vector2<f64>],
    inliers: &[bool],
) -> Pose {
    let sel: Vec<(Vector3<f64>, Vector2<f64>)> = points
        .iter()
        .zip(x)
        .zip(inliers)
        .filter(|&((p, q), &m)| m && finite3(p) && finite2(q))
        .map(|((p, q), _)| (*p, *q))
        .collect();
    let mut current = *pose;
    let mut lambda = 1e-3;
    for _ in 0..50 {
        let Some(k) = huber_scale(&sel, &current) else {
            break;
        };
        let c = huber_cost(&sel, &current, k);
        let (h, g) = pose_normal_equations(&sel, &current, k);
        let mut accepted = None;
        for _ in 0..10 {
            let damped = h + Matrix6::from_diagonal(&h.diagonal()) * lambda;
            let Some(delta) = damped.cholesky().map(|ch| -ch.solve(&g)) else {
                lambda *= 10.0;
                continue;
            };
            let dw = Vector3::new(delta[0], delta[1], delta[2]);
            let dt = Vector3::new(delta[3], delta[4], delta[5]);
            let cand = current.retract(&dw, &dt);
            if huber_cost(&sel, &cand, k) < c {
                accepted = Some((cand, delta.norm()));
                lambda = (lambda * 0.1).max(1e-12);
                break;
            }
            lambda *= 10.0;
        }
        let Some((cand, step)) = accepted else {
            break;
        };
        current = cand;
        if step < 1e-12 * (1.0 + current.t.norm()) {
            break;
        }
    }
    current
}

// ---------------------------------------------------------------------------------------------
// RANSAC
// ---------------------------------------------------------------------------------------------

fn valid_options(opts: &RansacOptions) -> bool {
    opts.threshold.is_finite()
        && opts.threshold > 0.0
        && opts.confidence > 0.0
        && opts.confidence < 1.0
        && opts.max_iterations > 0
}

/// `Σ max(0, 1 − d²/τ²)` over squared residuals (NaN counts as an outlier).
fn msac_score(res2: &[f64], thr2: f64) -> f64 {
    res2.iter()
        .map(|&d| if d < thr2 { 1.0 - d / thr2 } else { 0.0 })
        .sum()
}

fn inlier_mask(res2: &[f64], thr2: f64) -> Vec<bool> {
    res2.iter().map(|&d| d < thr2).collect()
}

/// Number of samples needed to draw an all-inlier sample of size `k` with `confidence`.
fn required_iterations(inlier_ratio: f64, k: usize, confidence: f64, max: usize) -> usize {
    let p = inlier_ratio.powi(k as i32);
    if p <= 0.0 {
        return max;
    }
    if p >= 1.0 {
        return 1;
    }
    let n = (1.0 - confidence).ln() / (1.0 - p).ln();
    if n.is_finite() {
        (n.ceil() as usize).clamp(1, max)
    } else {
        max
    }
}

/// `K` distinct entries of `pool` (which has at least `K` entries).
fn sample<const K: usize>(rng: &mut ChaCha8Rng, pool: &[usize]) -> [usize; K] {
    let mut s = [0usize; K];
    let mut k = 0;
    while k < K {
        let c = pool[rng.random_range(0..pool.len())];
        if !s[..k].contains(&c) {
            s[k] = c;
            k += 1;
        }
    }
    s
}

/// Adaptive MSAC over minimal samples of size `K` drawn from `pool`: `solve` yields candidate
/// models, `residuals` their squared residuals on all data. Returns the best model and score.
fn ransac<const K: usize, M, S, R>(
    pool: &[usize],
    opts: &RansacOptions,
    mut solve: S,
    mut residuals: R,
) -> Option<(M, f64)>
where
    S: FnMut([usize; K]) -> Vec<M>,
    R: FnMut(&M) -> Vec<f64>,
{
    if pool.len() < K {
        return None;
    }
    let thr2 = opts.threshold * opts.threshold;
    let mut rng = ChaCha8Rng::seed_from_u64(opts.seed);
    let mut best: Option<(M, f64)> = None;
    let mut needed = opts.max_iterations;
    let mut iter = 0;
    while iter < needed {
        iter += 1;
        for model in solve(sample::<K>(&mut rng, pool)) {
            let res = residuals(&model);
            let score = msac_score(&res, thr2);
            if best.as_ref().is_none_or(|b| score > b.1) {
                let count = res.iter().filter(|&&d| d < thr2).count();
                let ratio = count as f64 / pool.len() as f64;
                needed = required_iterations(ratio, K, opts.confidence, opts.max_iterations);
                best = Some((model, score));
            }
        }
    }
    best.filter(|b| b.1 > 0.0)
}

/// Upper bound on inlier re-selection / re-estimation rounds after RANSAC.
const POLISH_ROUNDS: usize = 10;

/// Alternates inlier selection and re-estimation with `refit` while the MSAC score does not drop
/// and the inlier set keeps changing. Returns the model and its squared residuals.
fn polish<M>(
    model: M,
    thr2: f64,
    residuals: impl Fn(&M) -> Vec<f64>,
    mut refit: impl FnMut(&M, &[bool]) -> Option<M>,
) -> (M, Vec<f64>) {
    let mut res = residuals(&model);
    let mut score = msac_score(&res, thr2);
    let mut model = model;
    for _ in 0..POLISH_ROUNDS {
        let mask = inlier_mask(&res, thr2);
        let Some(cand) = refit(&model, &mask) else {
            break;
        };
        let cand_res = residuals(&cand);
        let cand_score = msac_score(&cand_res, thr2);
        if cand_score < score {
            break;
        }
        let unchanged = inlier_mask(&cand_res, thr2) == mask;
        (model, res, score) = (cand, cand_res, cand_score);
        if unchanged {
            break;
        }
    }
    (model, res)
}

fn two_view(model: Matrix3<f64>, res: &[f64], thr2: f64) -> TwoView {
    TwoView {
        model,
        inliers: inlier_mask(res, thr2),
        score: msac_score(res, thr2),
    }
}

/// Squared Sampson distance of a correspondence to the epipolar geometry `x2ᵀ E x1 = 0`
/// (normalised units²); infinite when undefined.
pub fn sampson_error_sq(e: &Matrix3<f64>, x1: &Vector2<f64>, x2: &Vector2<f64>) -> f64 {
    let r = sampson_residual(e, x1, x2);
    if r.is_finite() { r * r } else { f64::INFINITY }
}

fn sampson_residual(e: &Matrix3<f64>, x1: &Vector2<f64>, x2: &Vector2<f64>) -> f64 {
    let (a, b) = (hom(x1), hom(x2));
    let ea = e * a;
    let etb = e.tr_mul(&b);
    let den = ea.x * ea.x + ea.y * ea.y + etb.x * etb.x + etb.y * etb.y;
    if den > 0.0 {
        b.dot(&ea) / den.sqrt()
    } else {
        f64::NAN
    }
}

/// Two unit vectors completing `t` (unit) to an orthonormal basis.
fn tangent_basis(t: &Vector3<f64>) -> (Vector3<f64>, Vector3<f64>) {
    let a = if t.x.abs() < 0.9 {
        Vector3::x()
    } else {
        Vector3::y()
    };
    let b1 = t.cross(&a).normalize();
    (b1, t.cross(&b1))
}

/// Robust Cauchy scale `2.385 × 1.4826 × median |r|` (at least 1e-9), squared.
fn cauchy_scale_sq(res: &[f64]) -> f64 {
    let mut a: Vec<f64> = res.iter().map(|r| r.abs()).collect();
    let mid = a.len() / 2;
    let median = *a.select_nth_unstable_by(mid, f64::total_cmp).1;
    (2.385 * 1.4826 * median).max(1e-9).powi(2)
}

/// Cauchy loss `ln(1 + r²/c²)` summed over residuals.
fn cauchy_cost(res: &[f64], c2: f64) -> f64 {
    res.iter().map(|r| (r * r / c2).ln_1p()).sum()
}

/// Levenberg–Marquardt / IRLS on the Sampson residuals of `E = [t]×R` over (R, unit t) using the
/// correspondences flagged in `mask`, under a Cauchy loss whose scale is re-estimated from the
/// residuals' median every iteration (so mismatches that pass the RANSAC threshold cannot drag
/// the weakly constrained translation direction).
fn refine_relative_pose(
    pose: &Pose,
    x1: &[Vector2<f64>],
    x2: &[Vector2<f64>],
    mask: &[bool],
) -> Pose {
    let sel: Vec<(Vector2<f64>, Vector2<f64>)> = x1
        .iter()
        .zip(x2)
        .zip(mask)
        .filter(|(_, m)| **m)
        .map(|((a, b), _)| (*a, *b))
        .collect();
    if sel.len() < 6 {
        return *pose;
    }
    let update = |p: &Pose, d: &Vector5<f64>| {
        let (b1, b2) = tangent_basis(&p.t);
        let t = (p.t + b1 * d[3] + b2 * d[4]).normalize();
        Pose {
            r: super::pose::exp_so3(&Vector3::new(d[0], d[1], d[2])) * p.r,
            t,
        }
    };
    let residuals = |p: &Pose| -> Vec<f64> {
        let e = essential_from_pose(p);
        sel.iter()
            .map(|(a, b)| {
                let r = sampson_residual(&e, a, b);
                if r.is_finite() { r } else { 0.0 }
            })
            .collect()
    };
    let mut current = *pose;
    let mut res = residuals(&current);
    let mut lambda = 1e-3;
    for _ in 0..30 {
        let c2 = cauchy_scale_sq(&res);
        let c = cauchy_cost(&res, c2);
        let h_step = 1e-7;
        let cols: Vec<Vec<f64>> = (0..5)
            .map(|k| {
                let mut d = Vector5::zeros();
                d[k] = h_step;
                let plus = residuals(&update(&current, &d));
                d[k] = -h_step;
                let minus = residuals(&update(&current, &d));
                plus.iter()
                    .zip(&minus)
                    .map(|(p, m)| (p - m) / (2.0 * h_step))
                    .collect()
            })
            .collect();
        let mut h = Matrix5::zeros();
        let mut g = Vector5::zeros();
        for (i, r) in res.iter().enumerate() {
            let j = Vector5::from_fn(|k, _| cols[k][i]);
            let w = 1.0 / (1.0 + r * r / c2);
            h += j * j.transpose() * w;
            g += j * (r * w);
        }
        let mut accepted = None;
        for _ in 0..10 {
            let damped = h + Matrix5::from_diagonal(&h.diagonal()) * lambda;
            let Some(delta) = damped.cholesky().map(|ch| -ch.solve(&g)) else {
                lambda *= 10.0;
                continue;
            };
            let cand = update(&current, &delta);
            let r = residuals(&cand);
            if cauchy_cost(&r, c2) < c {
                accepted = Some((cand, r, delta.norm()));
                lambda = (lambda * 0.1).max(1e-12);
                break;
            }
            lambda *= 10.0;
        }
        let Some((cand, r, step)) = accepted else {
            break;
        };
        (current, res) = (cand, r);
        if step < 1e-10 {
            break;
        }
    }
    current
}

fn check_pairs(
    x1: &[Vector2<f64>],
    x2: &[Vector2<f64>],
    opts: &RansacOptions,
) -> Option<Vec<usize>> {
    if x1.len() != x2.len() || !valid_options(opts) {
        return None;
    }
    Some(
        (0..x1.len())
            .filter(|&i| finite2(&x1[i]) && finite2(&x2[i]))
            .collect(),
    )
}

fn select(x: &[Vector2<f64>], mask: &[bool]) -> Vec<Vector2<f64>> {
    x.iter()
        .zip(mask)
        .filter(|(_, m)| **m)
        .map(|(p, _)| *p)
        .collect()
}

/// Robust essential matrix from normalised correspondences: five-point inside an adaptive MSAC
/// loop scored by Sampson distance, then Levenberg–Marquardt polishing of `E = [t]×R` on the
/// inliers (Cauchy-robust Sampson cost), alternated with inlier re-selection. Non-finite
/// correspondences are outliers. `None` with fewer than 5 valid pairs.
pub fn essential_ransac(
    x1: &[Vector2<f64>],
    x2: &[Vector2<f64>],
    opts: &RansacOptions,
) -> Option<TwoView> {
    let pool = check_pairs(x1, x2, opts)?;
    let thr2 = opts.threshold * opts.threshold;
    let residuals = |e: &Matrix3<f64>| {
        x1.iter()
            .zip(x2)
            .map(|(a, b)| sampson_error_sq(e, a, b))
            .collect::<Vec<f64>>()
    };
    let (e, _) = ransac::<5, Matrix3<f64>, _, _>(
        &pool,
        opts,
        |s| essential_five_point(&s.map(|i| x1[i]), &s.map(|i| x2[i])),
        |m| residuals(m),
    )?;
    let (model, res) = polish(e, thr2, residuals, |e, mask| {
        let (pose, _) = pose_from_essential(e, &select(x1, mask), &select(x2, mask))?;
        let refined = essential_from_pose(&refine_relative_pose(&pose, x1, x2, mask));
        Some(refined / refined.norm())
    });
    Some(two_view(model, &res, thr2))
}

/// Robust homography `x2 ~ H x1` from normalised correspondences: 4-point DLT inside an adaptive
/// MSAC loop scored by symmetric transfer error (`homography_transfer_error_sq`), then DLT
/// re-estimation on the inliers, alternated with inlier re-selection.
/// Non-finite correspondences are outliers. `None` with fewer than 4 valid pairs.
pub fn homography_ransac(
    x1: &[Vector2<f64>],
    x2: &[Vector2<f64>],
    opts: &RansacOptions,
) -> Option<TwoView> {
    let pool = check_pairs(x1, x2, opts)?;
    let thr2 = opts.threshold * opts.threshold;
    let residuals = |h: &Matrix3<f64>| {
        let Some(hi) = h.try_inverse() else {
            return vec![f64::INFINITY; x1.len()];
        };
        x1.iter()
            .zip(x2)
            .map(|(a, b)| homography_transfer_error_sq(h, &hi, a, b))
            .collect::<Vec<f64>>()
    };
    let (h, _) = ransac::<4, Matrix3<f64>, _, _>(
        &pool,
        opts,
        |s| {
            homography_dlt(&s.map(|i| x1[i]), &s.map(|i| x2[i]))
                .into_iter()
                .collect()
        },
        |m| residuals(m),
    )?;
    let (model, res) = polish(h, thr2, residuals, |_, mask| {
        homography_dlt(&select(x1, mask), &select(x2, mask))
    });
    Some(two_view(model, &res, thr2))
}

#[cfg(test)]
mod tests {
    use super::super::pose::{exp_so3, rotation_angle_deg};
    use super::*;

    const F: f64 = 550.0;
    const NOISE: f64 = 0.5 / F;

    fn rng(seed: u64) -> ChaCha8Rng {
        ChaCha8Rng::seed_from_u64(seed)
    }

    fn gauss(r: &mut ChaCha8Rng) -> f64 {
        let u: f64 = r.random::<f64>().max(1e-300);
        let v: f64 = r.random();
        (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
    }

    fn unit(r: &mut ChaCha8Rng) -> Vector3<f64> {
        Vector3::new(gauss(r), gauss(r), gauss(r)).normalize()
    }

    fn rotation(r: &mut ChaCha8Rng, max_deg: f64) -> Matrix3<f64> {
        let angle = r.random_range(0.0..max_deg).to_radians();
        exp_so3(&(unit(r) * angle))
    }

    fn project(pose: &Pose, p: &Vector3<f64>) -> Option<Vector2<f64>> {
        let c = pose.apply(p);
        (c.z > 0.1).then(|| Vector2::new(c.x / c.z, c.y / c.z))
    }

    fn noisy(r: &mut ChaCha8Rng, p: Vector2<f64>, sigma: f64) -> Vector2<f64> {
        p + Vector2::new(gauss(r), gauss(r)) * sigma
    }

    fn random_image_point(r: &mut ChaCha8Rng) -> Vector2<f64> {
        Vector2::new(
            r.random_range(-320.0..320.0) / F,
            r.random_range(-240.0..240.0) / F,
        )
    }

    /// Camera 2 with a random rotation (≤ `max_deg`) and unit baseline.
    fn second_camera(r: &mut ChaCha8Rng, max_deg: f64) -> Pose {
        let c = Vector3::new(1.0, r.random_range(-0.3..0.3), r.random_range(-0.3..0.3));
        Pose::from_center(rotation(r, max_deg), c.normalize())
    }

    /// Points in front of both cameras: depth 4–12 in camera 1.
    fn scene(
        r: &mut ChaCha8Rng,
        cam2: &Pose,
        n: usize,
    ) -> Vec<(Vector3<f64>, Vector2<f64>, Vector2<f64>)> {
        let mut out = Vec::new();
        while out.len() < n {
            let z = r.random_range(4.0..12.0);
            let p = Vector3::new(
                r.random_range(-0.5..0.5) * z,
                r.random_range(-0.4..0.4) * z,
                z,
            );
            if let (Some(a), Some(b)) = (project(&Pose::identity(), &p), project(cam2, &p)) {
                out.push((p, a, b));
            }
        }
        out
    }

    /// Noisy matches with the given outlier fraction; returns (x1, x2, true-inlier flags).
    fn matches(
        r: &mut ChaCha8Rng,
        cam2: &Pose,
        n: usize,
        outliers: f64,
    ) -> (Vec<Vector2<f64>>, Vec<Vector2<f64>>, Vec<bool>) {
        let (mut x1, mut x2, mut truth) = (Vec::new(), Vec::new(), Vec::new());
        for (_, a, b) in scene(r, cam2, n) {
            let out = r.random::<f64>() < outliers;
            x1.push(noisy(r, a, NOISE));
            x2.push(if out {
                random_image_point(r)
            } else {
                noisy(r, b, NOISE)
            });
            truth.push(!out);
        }
        (x1, x2, truth)
    }

    fn same_up_to_scale(a: &Matrix3<f64>, b: &Matrix3<f64>) -> f64 {
        let (a, b) = (a / a.norm(), b / b.norm());
        (a - b).norm().min((a + b).norm())
    }

    fn angle_deg(a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
        (a.dot(b) / (a.norm() * b.norm()))
            .clamp(-1.0, 1.0)
            .acos()
            .to_degrees()
    }

    #[test]
    fn five_point_recovers_true_essential() {
        let mut r = rng(1);
        let trials = 1000;
        let mut ok = 0;
        for _ in 0..trials {
            let cam2 = second_camera(&mut r, 30.0);
            let s = scene(&mut r, &cam2, 5);
            let x1: Vec<_> = s.iter().map(|c| c.1).collect();
            let x2: Vec<_> = s.iter().map(|c| c.2).collect();
            let truth = essential_from_pose(&cam2);
            let sols = essential_five_point(&x1, &x2);
            for e in &sols {
                for (a, b) in x1.iter().zip(&x2) {
                    assert!(hom(b).dot(&(e * hom(a))).abs() < 1e-8);
                }
            }
            if sols.iter().any(|e| same_up_to_scale(e, &truth) < 1e-6) {
                ok += 1;
            }
        }
        println!("five-point success {ok}/{trials}");
        assert!(ok as f64 >= 0.99 * trials as f64, "{ok}/{trials}");
    }

    #[test]
    fn five_point_degenerate_inputs() {
        let p = Vector2::new(0.1, 0.2);
        assert!(essential_five_point(&[p; 4], &[p; 4]).is_empty());
        assert!(essential_five_point(&[p; 5], &[p; 5]).is_empty());
        assert!(essential_five_point(&[], &[]).is_empty());
        let mut r = rng(2);
        let cam2 = second_camera(&mut r, 10.0);
        let s = scene(&mut r, &cam2, 5);
        let mut x1: Vec<_> = s.iter().map(|c| c.1).collect();
        let x2: Vec<_> = s.iter().map(|c| c.2).collect();
        x1[2].x = f64::NAN;
        assert!(essential_five_point(&x1, &x2).is_empty());
    }

    #[test]
    fn pose_from_essential_picks_true_decomposition() {
        let mut r = rng(3);
        for _ in 0..50 {
            let cam2 = second_camera(&mut r, 40.0);
            let s = scene(&mut r, &cam2, 30);
            let x1: Vec<_> = s.iter().map(|c| c.1).collect();
            let x2: Vec<_> = s.iter().map(|c| c.2).collect();
            let e = essential_from_pose(&cam2) * -3.0;
            let (pose, count) = pose_from_essential(&e, &x1, &x2).expect("pose");
            assert_eq!(count, 30);
            assert!((pose.r - cam2.r).norm() < 1e-9);
            assert!((pose.t - cam2.t.normalize()).norm() < 1e-9);
            assert!((pose.t.norm() - 1.0).abs() < 1e-12);
        }
        assert!(
            pose_from_essential(&Matrix3::zeros(), &[Vector2::zeros()], &[Vector2::zeros()])
                .is_none()
        );
        assert!(pose_from_essential(&Matrix3::identity(), &[], &[]).is_none());
    }

    #[test]
    fn essential_ransac_recovers_pose() {
        for seed in 0..8 {
            let mut r = rng(10 + seed);
            let mut cam2 = second_camera(&mut r, 15.0);
            if seed >= 5 {
                // Mostly forward motion (the hardest case for the translation direction).
                let c = Vector3::new(0.2, -0.1, 1.0).normalize();
                cam2 = Pose::from_center(cam2.r, c);
            }
            let (x1, x2, truth) = matches(&mut r, &cam2, 1000, 0.3);
            let opts = RansacOptions {
                seed,
                ..Default::default()
            };
            let tv = essential_ransac(&x1, &x2, &opts).expect("model");
            let (pose, _) = pose_from_essential(
                &tv.model,
                &select(&x1, &tv.inliers),
                &select(&x2, &tv.inliers),
            )
            .expect("pose");
            let rot = rotation_angle_deg(&pose.r, &cam2.r);
            let tra = angle_deg(&pose.t, &cam2.t);
            let found = tv
                .inliers
                .iter()
                .zip(&truth)
                .filter(|(a, b)| **a && **b)
                .count();
            let false_pos = tv
                .inliers
                .iter()
                .zip(&truth)
                .filter(|(a, b)| **a && !**b)
                .count();
            let n_in = truth.iter().filter(|&&b| b).count();
            println!(
                "essential seed {seed}: rot {rot:.4}° t {tra:.4}° inliers {found}/{n_in} fp {false_pos}"
            );
            assert!(rot < 0.2, "rotation error {rot}");
            assert!(tra < 1.0, "translation error {tra}");
            assert!(found as f64 > 0.95 * n_in as f64);
            assert!((false_pos as f64) < 0.05 * (1000 - n_in) as f64);
        }
    }

    #[test]
    fn ransac_is_deterministic_and_handles_nan() {
        let mut r = rng(20);
        let cam2 = second_camera(&mut r, 10.0);
        let (mut x1, x2, _) = matches(&mut r, &cam2, 200, 0.3);
        x1[7] = Vector2::new(f64::NAN, 0.0);
        let opts = RansacOptions::default();
        let a = essential_ransac(&x1, &x2, &opts).expect("model");
        let b = essential_ransac(&x1, &x2, &opts).expect("model");
        assert_eq!(a, b);
        assert!(!a.inliers[7]);
        assert!(a.score > 100.0);
    }

    #[test]
    fn ransac_degenerate_inputs() {
        let opts = RansacOptions::default();
        let p = Vector2::new(0.1, -0.1);
        let nan = Vector2::new(f64::NAN, f64::NAN);
        assert!(essential_ransac(&[], &[], &opts).is_none());
        assert!(essential_ransac(&[p; 4], &[p; 4], &opts).is_none());
        assert!(essential_ransac(&[p; 50], &[p; 50], &opts).is_none());
        assert!(essential_ransac(&[nan; 50], &[nan; 50], &opts).is_none());
        assert!(essential_ransac(&[p; 5], &[p; 6], &opts).is_none());
        assert!(homography_ransac(&[p; 3], &[p; 3], &opts).is_none());
        assert!(homography_ransac(&[p; 50], &[p; 50], &opts).is_none());
        assert!(homography_ransac(&[nan; 50], &[nan; 50], &opts).is_none());
        let bad = RansacOptions {
            threshold: f64::NAN,
            ..opts
        };
        let mut r = rng(21);
        let cam2 = second_camera(&mut r, 10.0);
        let (x1, x2, _) = matches(&mut r, &cam2, 50, 0.0);
        assert!(essential_ransac(&x1, &x2, &bad).is_none());
        let pts = vec![Vector3::new(0.0, 0.0, 5.0); 50];
        assert!(pnp_ransac(&pts, &x1, &opts).is_none());
        assert!(pnp_ransac(&[], &[], &opts).is_none());
        assert!(pnp_ransac(&vec![Vector3::repeat(f64::NAN); 50], &x1, &opts).is_none());
    }

    /// Points on the plane `nᵀX = d` (camera 1 frame) seen by both cameras, with `relief` of
    /// uniform off-plane displacement.
    fn plane_matches(
        r: &mut ChaCha8Rng,
        cam2: &Pose,
        n: &Vector3<f64>,
        d: f64,
        relief: f64,
        count: usize,
    ) -> (Vec<Vector2<f64>>, Vec<Vector2<f64>>) {
        let (mut x1, mut x2) = (Vec::new(), Vec::new());
        while x1.len() < count {
            let ray = hom(&random_image_point(r));
            let depth = d / n.dot(&ray);
            let p = ray * depth + n * r.random_range(-relief..=relief);
            if let (true, Some(a), Some(b)) = (
                depth > 0.0,
                project(&Pose::identity(), &p),
                project(cam2, &p),
            ) {
                x1.push(noisy(r, a, NOISE));
                x2.push(if r.random::<f64>() < 0.3 {
                    random_image_point(r)
                } else {
                    noisy(r, b, NOISE)
                });
            }
        }
        (x1, x2)
    }

    #[test]
    fn adaptive_iterations_and_error_measures() {
        // ln(0.001) / ln(1 − 0.7⁵) = 37.5 → 38 samples.
        assert_eq!(required_iterations(0.7, 5, 0.999, 1000), 38);
        assert_eq!(required_iterations(1.0, 5, 0.999, 1000), 1);
        assert_eq!(required_iterations(0.0, 5, 0.999, 1000), 1000);
        assert_eq!(required_iterations(0.05, 5, 0.999, 1000), 1000);
        // Sideways baseline: epipolar lines are horizontal; the optimal correction moves both
        // points vertically by half the offset.
        let e = essential_from_pose(&Pose {
            r: Matrix3::identity(),
            t: Vector3::x(),
        });
        let d = sampson_error_sq(&e, &Vector2::new(0.0, 0.0), &Vector2::new(0.3, 0.01));
        assert!((d - 2.0 * 0.005f64.powi(2)).abs() < 1e-15);
        let h = Matrix3::identity();
        let d = homography_transfer_error_sq(
            &h,
            &h,
            &Vector2::new(0.1, 0.1),
            &Vector2::new(0.13, 0.14),
        );
        assert!((d - 0.0025).abs() < 1e-15);
    }

    #[test]
    fn homography_planar_scene() {
        let mut r = rng(30);
        let n = Vector3::new(0.1, -0.5, -1.0).normalize();
        let n = -n;
        let d = 10.0;
        let cam2 = Pose::from_center(rotation(&mut r, 10.0), Vector3::new(1.5, 0.3, 0.5));
        let (x1, x2) = plane_matches(&mut r, &cam2, &n, d, 0.0, 500);
        let tv = homography_ransac(&x1, &x2, &RansacOptions::default()).expect("model");
        let truth = cam2.r + cam2.t * n.transpose() / d;
        let err = same_up_to_scale(&tv.model, &truth);
        println!(
            "homography planar: |H − H_true| {err:.2e}, inliers {}",
            tv.inliers.iter().filter(|&&b| b).count()
        );
        assert!(err < 5e-3);
        let sols = decompose_homography(&tv.model);
        assert_eq!(sols.len(), 4);
        let best = sols
            .iter()
            .map(|(p, nn)| {
                (
                    rotation_angle_deg(&p.r, &cam2.r),
                    (p.t - cam2.t / d).norm() / (cam2.t.norm() / d),
                    angle_deg(nn, &n),
                )
            })
            .min_by(|a, b| a.0.total_cmp(&b.0))
            .expect("solutions");
        println!(
            "homography planar decomposition: rot {:.3}° t rel {:.4} normal {:.3}°",
            best.0, best.1, best.2
        );
        assert!(best.0 < 0.3 && best.1 < 0.03 && best.2 < 2.0);
        let (pose, _, count) = pose_from_homography(
            &tv.model,
            &select(&x1, &tv.inliers),
            &select(&x2, &tv.inliers),
        )
        .expect("pose");
        assert!(count as f64 > 0.99 * tv.inliers.iter().filter(|&&b| b).count() as f64);
        assert!(
            sols.iter()
                .any(|(p, _)| rotation_angle_deg(&p.r, &pose.r) < 1e-9)
        );
    }

    #[test]
    fn homography_decomposition_is_exact_and_tie_break_uses_relief() {
        let mut r = rng(31);
        for _ in 0..20 {
            let n = (Vector3::new(0.0, 0.0, -1.0) + unit(&mut r) * 0.3).normalize();
            let d = r.random_range(5.0..20.0);
            let cam2 = Pose::from_center(rotation(&mut r, 20.0), unit(&mut r) * 2.0);
            let h = (cam2.r - cam2.t * n.transpose() / d) * -2.0;
            let found = decompose_homography(&h).iter().any(|(p, nn)| {
                (p.r - cam2.r).norm() < 1e-9
                    && (p.t - cam2.t / d).norm() < 1e-9
                    && (nn + n).norm() < 1e-9
            });
            assert!(found);
        }
        let n = Vector3::new(0.2, -0.3, 1.0).normalize();
        let cam2 = Pose::from_center(rotation(&mut r, 10.0), Vector3::new(1.0, 0.2, 0.1));
        let (x1, x2) = plane_matches(&mut r, &cam2, &n, 8.0, 0.3, 800);
        let opts = RansacOptions {
            threshold: 0.006,
            ..Default::default()
        };
        let tv = homography_ransac(&x1, &x2, &opts).expect("model");
        let (pose, normal, _) = pose_from_homography(
            &tv.model,
            &select(&x1, &tv.inliers),
            &select(&x2, &tv.inliers),
        )
        .expect("pose");
        let rot = rotation_angle_deg(&pose.r, &cam2.r);
        println!(
            "near-planar choice: rot {rot:.3}° normal {:.3}°",
            angle_deg(&normal, &n)
        );
        assert!(rot < 0.5);
        assert!(angle_deg(&normal, &n) < 5.0);
    }

    #[test]
    fn homography_pure_rotation() {
        let mut r = rng(32);
        let cam2 = Pose {
            r: rotation(&mut r, 15.0),
            t: Vector3::zeros(),
        };
        let s = scene(&mut r, &cam2, 600);
        let x1: Vec<_> = s.iter().map(|c| noisy(&mut r, c.1, NOISE)).collect();
        let x2: Vec<_> = s
            .iter()
            .map(|c| {
                if r.random::<f64>() < 0.3 {
                    random_image_point(&mut r)
                } else {
                    noisy(&mut r, c.2, NOISE)
                }
            })
            .collect();
        let tv = homography_ransac(&x1, &x2, &RansacOptions::default()).expect("model");
        let (pose, _, _) = pose_from_homography(
            &tv.model,
            &select(&x1, &tv.inliers),
            &select(&x2, &tv.inliers),
        )
        .expect("pose");
        let rot = rotation_angle_deg(&pose.r, &cam2.r);
        let direct = rotation_from_bearings(&select(&x1, &tv.inliers), &select(&x2, &tv.inliers))
            .expect("rotation");
        let rot_direct = rotation_angle_deg(&direct, &cam2.r);
        println!(
            "pure rotation: decomposition rot {rot:.4}° |t| {:.2e}, from bearings {rot_direct:.4}°",
            pose.t.norm()
        );
        assert!(rot < 0.2);
        assert!(rot_direct < 0.02);
        let p = [Vector2::new(0.1, 0.2); 5];
        assert!(rotation_from_bearings(&p, &p).is_none());
        assert!(rotation_from_bearings(&p[..1], &p[..1]).is_none());
        assert!(pose.t.norm() < 0.01);
        let exact = decompose_homography(&(cam2.r * 3.0));
        assert_eq!(exact.len(), 1);
        assert!(rotation_angle_deg(&exact[0].0.r, &cam2.r) < 1e-6 && exact[0].0.t.norm() < 1e-12);
    }

    #[test]
    fn homography_dlt_degenerate() {
        let p: Vec<_> = (0..6)
            .map(|i| Vector2::new(i as f64 * 0.1, i as f64 * 0.05))
            .collect();
        assert!(homography_dlt(&p, &p).is_none());
        assert!(homography_dlt(&p[..3], &p[..3]).is_none());
        let q = [
            Vector2::new(0.0, 0.0),
            Vector2::new(1.0, 0.0),
            Vector2::new(0.0, 1.0),
            Vector2::new(1.0, f64::NAN),
        ];
        assert!(homography_dlt(&q, &q).is_none());
        let sq = [
            Vector2::new(0.0, 0.0),
            Vector2::new(1.0, 0.0),
            Vector2::new(0.0, 1.0),
            Vector2::new(1.0, 1.0),
        ];
        let h = homography_dlt(&sq, &sq).expect("identity");
        assert!(same_up_to_scale(&h, &Matrix3::identity()) < 1e-12);
        assert!(decompose_homography(&Matrix3::zeros()).is_empty());
        assert!(decompose_homography(&Matrix3::repeat(f64::NAN)).is_empty());
    }

    #[test]
    fn triangulation_accuracy() {
        let mut r = rng(40);
        let mut worst_exact = 0.0f64;
        let mut noisy_err = Vec::new();
        for _ in 0..200 {
            let p = unit(&mut r) * 0.5 + Vector3::new(3.0, -2.0, 100.0);
            let poses: Vec<Pose> = (0..3)
                .map(|_| {
                    let c = Vector3::new(3.0, -2.0, 90.0) + unit(&mut r) * 2.0;
                    let z = (p - c).normalize();
                    let x = z.cross(&Vector3::y()).normalize();
                    Pose::from_center(
                        Matrix3::from_rows(&[
                            x.transpose(),
                            z.cross(&x).transpose(),
                            z.transpose(),
                        ]),
                        c,
                    )
                })
                .collect();
            let x: Vec<_> = poses
                .iter()
                .map(|q| project(q, &p).expect("visible"))
                .collect();
            let est = triangulate(&poses, &x).expect("point");
            worst_exact = worst_exact.max((est - p).norm());
            let xn: Vec<_> = x.iter().map(|v| noisy(&mut r, *v, NOISE)).collect();
            if let Some(est) = triangulate(&poses, &xn) {
                noisy_err.push((est - p).norm());
            }
        }
        noisy_err.sort_by(f64::total_cmp);
        let median = noisy_err[noisy_err.len() / 2];
        println!(
            "triangulation: exact worst {worst_exact:.2e} m, noisy median {median:.4} m at 10 m depth, 2–4 m baseline"
        );
        assert!(worst_exact < 1e-8);
        assert!(noisy_err.len() > 190);
        assert!(median < 0.05, "depth error should be about D²σ/B ≈ 0.03 m");
    }

    #[test]
    fn triangulation_degenerate_and_angle() {
        let a = Pose::identity();
        let b = Pose::from_center(Matrix3::identity(), Vector3::new(1.0, 0.0, 0.0));
        let p = Vector3::new(0.5, 0.2, 4.0);
        let x = [project(&a, &p).expect("a"), project(&b, &p).expect("b")];
        let est = triangulate(&[a, b], &x).expect("point");
        assert!((est - p).norm() < 1e-10);
        assert!(triangulate(&[a, a], &[x[0], x[0]]).is_none());
        assert!(triangulate(&[a], &x[..1]).is_none());
        assert!(triangulate(&[a, b], &[x[0], Vector2::new(f64::NAN, 0.0)]).is_none());
        let behind = Vector3::new(0.5, 0.2, -4.0);
        let xb = [
            Vector2::new(behind.x / behind.z, behind.y / behind.z),
            Vector2::new((behind.x - 1.0) / behind.z, behind.y / behind.z),
        ];
        assert!(triangulate(&[a, b], &xb).is_none());
        let centres = [
            Vector3::new(-1.0, 0.0, 0.0),
            Vector3::new(1.0, 0.0, 0.0),
            Vector3::new(0.0, 0.0, 0.5),
        ];
        let ang = triangulation_angle_deg(&centres, &Vector3::new(0.0, 0.0, 1.0));
        assert!((ang - 90.0).abs() < 1e-9);
        assert_eq!(triangulation_angle_deg(&centres[..1], &Vector3::z()), 0.0);
    }

    fn pnp_scene(
        r: &mut ChaCha8Rng,
        n: usize,
        outliers: f64,
    ) -> (Pose, Vec<Vector3<f64>>, Vec<Vector2<f64>>, f64) {
        let cam = Pose::from_center(
            rotation(r, 180.0),
            Vector3::new(r.random_range(-50.0..50.0), 0.0, 30.0),
        );
        let cam_to_world = cam.inverse();
        let (mut pts, mut x) = (Vec::new(), Vec::new());
        let mut depth = 0.0;
        while pts.len() < n {
            let z = r.random_range(20.0..60.0);
            let pc = Vector3::new(
                r.random_range(-0.55..0.55) * z,
                r.random_range(-0.42..0.42) * z,
                z,
            );
            depth += z;
            pts.push(cam_to_world.apply(&pc));
            x.push(if r.random::<f64>() < outliers {
                random_image_point(r)
            } else {
                noisy(r, Vector2::new(pc.x / z, pc.y / z), NOISE)
            });
        }
        (cam, pts, x, depth / n as f64)
    }

    #[test]
    fn p3p_exact_solution_among_candidates() {
        let mut r = rng(50);
        let mut ok = 0;
        for _ in 0..500 {
            let (cam, pts, _, _) = pnp_scene(&mut r, 3, 0.0);
            let f: [Vector3<f64>; 3] = std::array::from_fn(|i| cam.apply(&pts[i]).normalize());
            let w: [Vector3<f64>; 3] = std::array::from_fn(|i| pts[i]);
            if p3p(&f, &w).iter().any(|p| {
                rotation_angle_deg(&p.r, &cam.r) < 1e-5
                    && (p.t - cam.t).norm() < 1e-6 * (1.0 + cam.t.norm())
            }) {
                ok += 1;
            }
        }
        println!("p3p exact {ok}/500");
        assert!(ok >= 495);
    }

    #[test]
    fn pnp_ransac_recovers_pose() {
        for seed in 0..5 {
            let mut r = rng(60 + seed);
            let (cam, pts, x, depth) = pnp_scene(&mut r, 500, 0.4);
            let opts = RansacOptions {
                seed,
                ..Default::default()
            };
            let (pose, inl) = pnp_ransac(&pts, &x, &opts).expect("pose");
            let rot = rotation_angle_deg(&pose.r, &cam.r);
            let rel = (pose.center() - cam.center()).norm() / depth;
            println!(
                "pnp seed {seed}: rot {rot:.4}° centre err {:.4} % of depth, inliers {}",
                rel * 100.0,
                inl.iter().filter(|&&b| b).count()
            );
            assert!(rot < 0.2);
            assert!(rel < 0.005);
            assert!(inl.iter().filter(|&&b| b).count() > 250);
        }
    }

    #[test]
    fn refine_pose_converges_and_resists_outliers() {
        let mut r = rng(70);
        let (cam, pts, mut x, _) = pnp_scene(&mut r, 100, 0.0);
        for (p, q) in pts.iter().zip(x.iter_mut()) {
            *q = project(&cam, p).expect("visible");
        }
        for q in x.iter_mut().take(5) {
            *q += Vector2::new(0.05, -0.03);
        }
        let start = cam.retract(
            &Vector3::new(0.01, -0.02, 0.015),
            &Vector3::new(0.3, -0.2, 0.4),
        );
        let refined = refine_pose(&start, &pts, &x, &[true; 100]);
        let rot = rotation_angle_deg(&refined.r, &cam.r);
        let tr = (refined.t - cam.t).norm();
        println!("refine with 5 % gross outliers: rot {rot:.2e}° t {tr:.2e}");
        assert!(rot < 1e-3 && tr < 1e-3);
        assert_eq!(refine_pose(&start, &pts, &x, &[false; 100]), start);
    }
}
