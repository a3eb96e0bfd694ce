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

mod essential;
mod five_point;
mod homography;
mod pnp;
mod ransac;
#[cfg(test)]
mod tests;
mod triangulate;

pub use essential::*;
pub use five_point::*;
pub use homography::*;
pub use pnp::*;
pub use ransac::*;
pub use triangulate::*;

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
