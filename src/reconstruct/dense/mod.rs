//! Densification: plane-sweep stereo per frame (fronto-parallel planes uniform in inverse depth,
//! ZNCC over a square window from running box sums, best-k aggregation over the source views,
//! winner-take-all with parabolic sub-plane refinement), then fusion of the depth maps by
//! geometric consistency into a coloured point cloud.
//!
//! Poses are world-to-camera (`x_cam = r · x + t`), OpenCV axes; intrinsics are in full-resolution
//! pixels. A depth map at scale `s` has pixel (i, j) covering full-resolution
//! [s·i, s·(i+1)) × [s·j, s·(j+1)), so its intrinsics are `f/s, cx/s, cy/s`.

use super::pose::{Intrinsics, Pose};
use image::RgbImage;
use nalgebra::{Matrix3, Vector3};

mod cost;
mod depth;
mod fusion;
#[cfg(test)]
mod tests;

use cost::*;
pub use depth::*;
pub use fusion::*;

/// One posed frame handed to the densifier.
pub struct DenseView<'a> {
    /// The full-resolution colour frame.
    pub rgb: &'a RgbImage,
    /// World-to-camera pose.
    pub pose: Pose,
    /// Intrinsics in full-resolution pixels.
    pub intr: Intrinsics,
    /// Nearest and farthest scene depth (metres along the camera z axis), e.g. from the sparse
    /// points seen by this frame with a margin.
    pub depth_range: (f64, f64),
}

/// The depth maps' context for [`crate::par::jobs`]: the views (their frames travel as pixels),
/// each one's source views and the options; a job is a reference view's index.
#[derive(serde::Serialize, serde::Deserialize)]
pub struct DepthMaps<'a> {
    views: Vec<(crate::par::Pixels<'a>, Pose, Intrinsics, (f64, f64))>,
    sources: Vec<Vec<usize>>,
    opts: DenseOptions,
}

impl<'a> DepthMaps<'a> {
    pub fn new(views: &[DenseView<'a>], sources: Vec<Vec<usize>>, opts: &DenseOptions) -> Self {
        let view = |v: &DenseView<'a>| {
            let rgb = crate::par::Pixels(std::borrow::Cow::Borrowed(v.rgb));
            (rgb, v.pose, v.intr, v.depth_range)
        };
        DepthMaps {
            views: views.iter().map(view).collect(),
            sources,
            opts: opts.clone(),
        }
    }
}

impl crate::par::Jobs for DepthMaps<'_> {
    const STAGE: &'static str = "depth maps";
    type Job = usize;
    type Out = DepthMap;
    fn run(&self, &reference: &usize) -> DepthMap {
        let views: Vec<DenseView> = self
            .views
            .iter()
            .map(|(rgb, pose, intr, depth_range)| DenseView {
                rgb: &rgb.0,
                pose: *pose,
                intr: *intr,
                depth_range: *depth_range,
            })
            .collect();
        depth_map(&views, reference, &self.sources[reference], &self.opts)
    }
}

/// Tuning of [`densify`].
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct DenseOptions {
    /// Downsampling factor of the depth maps relative to the frames (≥ 1).
    pub scale: u32,
    /// Number of depth planes swept, uniform in inverse depth over the view's depth range.
    pub planes: usize,
    /// Side of the square ZNCC window in depth-map pixels (odd; an even value is rounded up).
    pub window: usize,
    /// Source views per reference (selected by [`neighbours`]).
    pub neighbours: usize,
    /// Minimum aggregated ZNCC score (−1…1) of a kept depth.
    pub min_score: f32,
    /// Maximum forward-backward reprojection error (depth-map pixels) of a consistent neighbour.
    pub consistency_px: f64,
    /// Maximum relative depth difference of a consistent neighbour.
    pub consistency_depth: f64,
    /// Minimum number of consistent neighbours of a fused point.
    pub min_consistent: usize,
}

impl Default for DenseOptions {
    fn default() -> Self {
        DenseOptions {
            scale: 2,
            planes: 32,
            window: 7,
            neighbours: 3,
            min_score: 0.5,
            consistency_px: 1.0,
            consistency_depth: 0.01,
            min_consistent: 2,
        }
    }
}

/// A per-frame depth map at `1/scale` of the frame's resolution, row-major.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct DepthMap {
    pub width: u32,
    pub height: u32,
    /// Downsampling factor relative to the frame.
    pub scale: u32,
    /// Depth along the camera z axis (metres); NaN where invalid.
    pub depth: Vec<f32>,
    /// Aggregated ZNCC score of the chosen depth (−1 where invalid).
    pub score: Vec<f32>,
}

/// One fused point.
#[derive(Debug, Clone, PartialEq)]
pub struct DensePoint {
    /// World position (metres).
    pub xyz: Vector3<f64>,
    /// Colour from the reference frame.
    pub rgb: [u8; 3],
    /// Mean aggregated ZNCC score of the fused depths.
    pub confidence: f32,
    /// Index of the reference frame.
    pub frame: usize,
    /// Full-resolution pixel coordinates of the sample in the reference frame.
    pub pixel: [f64; 2],
}

/// Reference pixels whose grey-level standard deviation over the window is below this (grey in
/// 0…1) are too flat to match.
const MIN_STD: f32 = 0.004;
/// Best-k aggregation keeps at most this many source scores per pixel and plane.
const MAX_BEST: usize = 4;
/// Preferred triangulation angle (degrees) of a source view and the widths of its preference
/// below and above.
const ANGLE_PREF_DEG: (f64, f64, f64) = (10.0, 5.0, 20.0);
/// Source views closer than this triangulation angle (degrees) are useless.
const MIN_ANGLE_DEG: f64 = 1.0;

/// For every view, up to `k` source views ranked by overlap × triangulation-angle preference,
/// measured on a grid of rays of the view at the middle of its depth range. Views without
/// overlap or baseline are never chosen.
pub fn neighbours(views: &[DenseView], k: usize) -> Vec<Vec<usize>> {
    (0..views.len())
        .map(|r| {
            let mut scored: Vec<(f64, usize)> = (0..views.len())
                .filter(|&s| s != r)
                .map(|s| (pair_score(&views[r], &views[s]), s))
                .filter(|&(sc, _)| sc > 0.0)
                .collect();
            scored.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)));
            scored.into_iter().take(k).map(|(_, s)| s).collect()
        })
        .collect()
}

/// Overlap fraction of `b` on `a` times the angle preference; 0 when unusable.
fn pair_score(a: &DenseView, b: &DenseView) -> f64 {
    let (near, far) = a.depth_range;
    let (w, h) = (f64::from(a.rgb.width()), f64::from(a.rgb.height()));
    let (bw, bh) = (f64::from(b.rgb.width()), f64::from(b.rgb.height()));
    if !(near > 0.0 && far >= near && far.is_finite()) || w < 1.0 || h < 1.0 {
        return 0.0;
    }
    let mid = (near * far).sqrt();
    let a_inv = a.pose.inverse();
    let (ca, cb) = (a.pose.center(), b.pose.center());
    const N: usize = 8;
    let (mut inside, mut angle_sum) = (0usize, 0.0);
    for gy in 0..N {
        for gx in 0..N {
            let u = (gx as f64 + 0.5) / N as f64 * w;
            let v = (gy as f64 + 0.5) / N as f64 * h;
            let xc = Vector3::new((u - a.intr.cx) / a.intr.f, (v - a.intr.cy) / a.intr.f, 1.0);
            let x = a_inv.apply(&(xc * mid));
            let Some(p) = b.intr.project(&b.pose.apply(&x)) else {
                continue;
            };
            if p.x >= 0.0 && p.y >= 0.0 && p.x < bw && p.y < bh {
                inside += 1;
                let (ra, rb) = ((ca - x).normalize(), (cb - x).normalize());
                angle_sum += ra.dot(&rb).clamp(-1.0, 1.0).acos().to_degrees();
            }
        }
    }
    if inside == 0 {
        return 0.0;
    }
    let angle = angle_sum / inside as f64;
    if !angle.is_finite() || angle < MIN_ANGLE_DEG {
        return 0.0;
    }
    let (pref, below, above) = ANGLE_PREF_DEG;
    let sigma = if angle < pref { below } else { above };
    let pref_w = (-(angle - pref).powi(2) / (2.0 * sigma * sigma)).exp();
    inside as f64 / (N * N) as f64 * pref_w
}

/// The whole stage: neighbour selection, one depth map per view, fusion.
pub fn densify(views: &[DenseView], opts: &DenseOptions) -> Vec<DensePoint> {
    let scale = opts.scale.max(1);
    let nbrs = neighbours(views, opts.neighbours);
    let pyrs: Vec<Pyramid> = views.iter().map(|v| Pyramid::new(v.rgb, scale)).collect();
    let maps: Vec<DepthMap> = (0..views.len())
        .map(|r| {
            let srcs: Vec<(usize, &Pyramid)> = nbrs[r].iter().map(|&s| (s, &pyrs[s])).collect();
            sweep(views, r, &pyrs[r], &srcs, opts)
        })
        .collect();
    fuse(views, &maps, &nbrs, opts)
}
