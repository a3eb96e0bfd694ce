//! Linear multi-view triangulation and the triangulation angle.

use super::*;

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
