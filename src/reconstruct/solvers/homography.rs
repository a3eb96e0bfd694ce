//! Homographies: the conditioned DLT, transfer errors, calibrated decomposition into poses.

use super::*;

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
