//! Similarity alignment (Umeyama) of a reconstruction to reference camera centres, and the
//! accuracy figures of a reconstruction against ground-truth poses.

use super::pose::{Pose, rotation_angle_deg};
use crate::metrics::median;
use nalgebra::{Matrix3, Vector3};

/// `x ↦ s·R·x + t`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sim3 {
    pub s: f64,
    pub r: Matrix3<f64>,
    pub t: Vector3<f64>,
}

impl Sim3 {
    pub fn apply(&self, x: &Vector3<f64>) -> Vector3<f64> {
        self.s * (self.r * x) + self.t
    }

    /// A camera-to-world pose carried into the target frame (the scale acts on the centre only).
    pub fn apply_pose(&self, camera_to_world: &Pose) -> Pose {
        Pose {
            r: self.r * camera_to_world.r,
            t: self.apply(&camera_to_world.t),
        }
    }
}

/// Bounding-box diagonal.
fn spread(v: &[Vector3<f64>]) -> f64 {
    let (lo, hi) = v.iter().fold(
        (
            Vector3::repeat(f64::INFINITY),
            Vector3::repeat(f64::NEG_INFINITY),
        ),
        |(lo, hi), p| (lo.inf(p), hi.sup(p)),
    );
    (hi - lo).norm()
}

/// The least-squares similarity taking `src[i]` to `dst[i]`; `None` for fewer than 3 points or a
/// degenerate (collinear) set.
pub fn umeyama(src: &[Vector3<f64>], dst: &[Vector3<f64>]) -> Option<Sim3> {
    let n = src.len();
    if n < 3 || dst.len() != n {
        return None;
    }
    let mean = |v: &[Vector3<f64>]| v.iter().sum::<Vector3<f64>>() / n as f64;
    let (ms, md) = (mean(src), mean(dst));
    let mut cov = Matrix3::zeros();
    let mut var = 0.0;
    for (a, b) in src.iter().zip(dst) {
        cov += (b - md) * (a - ms).transpose();
        var += (a - ms).norm_squared();
    }
    cov /= n as f64;
    var /= n as f64;
    let svd = cov.svd(true, true);
    let (u, vt) = (svd.u?, svd.v_t?);
    let mut d = Matrix3::identity();
    if (u.determinant() * vt.determinant()) < 0.0 {
        d[(2, 2)] = -1.0;
    }
    let sv = svd.singular_values;
    if var < 1e-18 || sv[1] < 1e-12 * sv[0].max(1e-300) {
        return None;
    }
    let r = u * d * vt;
    let s = (sv[0] * d[(0, 0)] + sv[1] * d[(1, 1)] + sv[2] * d[(2, 2)]) / var;
    Some(Sim3 {
        s,
        r,
        t: md - s * (r * ms),
    })
}

/// Accuracy of estimated camera-to-world poses (`None` = not registered) against the truth,
/// after the similarity that best aligns the registered cameras (centres and axes).
#[derive(Debug, Clone, Copy)]
pub struct PoseAccuracy {
    pub registered: usize,
    pub frames: usize,
    pub rotation_median_deg: f64,
    pub rotation_max_deg: f64,
    /// Camera-centre errors as a share of the true trajectory's extent (bounding-box diagonal).
    pub center_median_rel: f64,
    pub center_max_rel: f64,
    pub extent: f64,
    pub sim3: Sim3,
}

pub fn pose_accuracy(estimated: &[Option<Pose>], truth: &[Pose]) -> Option<PoseAccuracy> {
    let pairs: Vec<(Pose, Pose)> = estimated
        .iter()
        .zip(truth)
        .filter_map(|(e, t)| e.map(|e| (e, *t)))
        .collect();
    let src: Vec<_> = pairs.iter().map(|p| p.0.t).collect();
    let dst: Vec<_> = pairs.iter().map(|p| p.1.t).collect();
    // Centres alone leave the roll about a straight flight line free: align again with points
    // a tenth of the extent along each camera's axes added.
    let s0 = umeyama(&src, &dst)?;
    let arm = 0.1 * spread(&dst);
    let axes = |p: Pose, len: f64| (0..3).map(move |k| p.t + p.r.column(k) * len);
    let src: Vec<_> = src
        .iter()
        .copied()
        .chain(pairs.iter().flat_map(|p| axes(p.0, arm / s0.s)))
        .collect();
    let dst: Vec<_> = dst
        .iter()
        .copied()
        .chain(pairs.iter().flat_map(|p| axes(p.1, arm)))
        .collect();
    let sim3 = umeyama(&src, &dst)?;
    let extent = spread(&truth.iter().map(|p| p.t).collect::<Vec<_>>());
    let mut rot: Vec<f64> = pairs
        .iter()
        .map(|(e, t)| rotation_angle_deg(&(sim3.r * e.r), &t.r))
        .collect();
    let mut cen: Vec<f64> = pairs
        .iter()
        .map(|(e, t)| (sim3.apply(&e.t) - t.t).norm() / extent)
        .collect();
    Some(PoseAccuracy {
        registered: pairs.len(),
        frames: truth.len(),
        rotation_median_deg: median(&mut rot),
        rotation_max_deg: rot.iter().copied().fold(0.0, f64::max),
        center_median_rel: median(&mut cen),
        center_max_rel: cen.iter().copied().fold(0.0, f64::max),
        extent,
        sim3,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::reconstruct::pose::exp_so3;

    #[test]
    fn umeyama_recovers_a_similarity() {
        let truth = Sim3 {
            s: 2.5,
            r: exp_so3(&Vector3::new(0.3, -0.2, 1.1)),
            t: Vector3::new(4.0, -1.0, 7.0),
        };
        let src: Vec<_> = (0..10)
            .map(|i| Vector3::new(i as f64, (i * i) as f64 * 0.1, (i % 3) as f64))
            .collect();
        let dst: Vec<_> = src.iter().map(|p| truth.apply(p)).collect();
        let est = umeyama(&src, &dst).unwrap();
        assert!((est.s - truth.s).abs() < 1e-9);
        assert!((est.r - truth.r).norm() < 1e-9);
        assert!((est.t - truth.t).norm() < 1e-9);
        let line: Vec<_> = (0..5).map(|i| Vector3::new(i as f64, 0.0, 0.0)).collect();
        assert!(umeyama(&line, &line).is_none());
    }
}
