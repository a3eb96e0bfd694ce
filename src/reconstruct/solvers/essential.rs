//! Essential matrices: from a pose, its four decompositions, and cheirality.

use super::*;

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
