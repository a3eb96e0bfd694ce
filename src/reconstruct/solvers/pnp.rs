//! Absolute pose: P3P, PnP + RANSAC and robust (Huber) pose refinement.

use super::*;
use crate::robust::{self, RobustLoss};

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
pub(super) fn p3p(f: &[Vector3<f64>; 3], w: &[Vector3<f64>; 3]) -> Vec<Pose> {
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

/// The Huber loss's scale from the residual norms ([`robust::scale`]); `None` with fewer than 3.
fn huber_scale(sel: &[(Vector3<f64>, Vector2<f64>)], pose: &Pose) -> Option<f64> {
    let errs: Vec<f64> = sel
        .iter()
        .filter_map(|(p, q)| reprojection_sq(pose, p, q).map(f64::sqrt))
        .collect();
    if errs.len() < 3 {
        return None;
    }
    robust::scale(errs, robust::HUBER_K)
}

/// Huber cost of the selected correspondences; points behind the camera cost as an error of 1.
fn huber_cost(sel: &[(Vector3<f64>, Vector2<f64>)], pose: &Pose, k: f64) -> f64 {
    sel.iter()
        .map(|(w, q)| RobustLoss::Huber.loss(reprojection_sq(pose, w, q).unwrap_or(1.0), k))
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
        let wgt = RobustLoss::Huber.weight(r.norm_squared(), k);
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
    let mut damping = robust::Damping::marquardt(1e-3);
    for _ in 0..50 {
        let Some(k) = huber_scale(&sel, &current) else {
            break;
        };
        let c = huber_cost(&sel, &current, k);
        let (h, g) = pose_normal_equations(&sel, &current, k);
        let taken = robust::damped_step(&h, &g, &mut damping, |delta| {
            let dw = Vector3::new(delta[0], delta[1], delta[2]);
            let dt = Vector3::new(delta[3], delta[4], delta[5]);
            let cand = current.retract(&dw, &dt);
            (huber_cost(&sel, &cand, k) < c).then_some(cand)
        });
        let Some((cand, step)) = taken else {
            break;
        };
        current = cand;
        if step < 1e-12 * (1.0 + current.t.norm()) {
            break;
        }
    }
    current
}
