//! `XFeat.detectAndCompute` after the network: the keypoint heatmap (softmax over the 65
//! logits, the 64 cells pixel-shuffled to full resolution) and the L2-normalised dense
//! features are computed on the device and read back once, together with the reliability map;
//! NMS, scoring, top-k and descriptor sampling then run on the CPU, in f32 with the arithmetic
//! of PyTorch's CPU `grid_sample` (burn has no sort/top-k kernel on WebGPU, and the sampling
//! touches only a few thousand points).
//!
//! The official sampling normalises a position `x` by `W - 1` (`InterpolateSparse2d.normgrid`)
//! but samples with `align_corners=False`, so the point actually sampled is
//! `x * W' / (W - 1) - 0.5` in a map of width `W'`; this is reproduced, not corrected.

use burn::tensor::Tensor;
use burn::tensor::activation::softmax;

use crate::xfeat::model::XfeatDense;

/// Descriptor length.
pub const DIM: usize = 64;

/// Options of `detectAndCompute` (the official defaults).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DetectOptions {
    /// Keep at most this many keypoints (highest score first).
    pub top_k: usize,
    /// Heatmap threshold of NMS.
    pub detection_threshold: f32,
}

impl Default for DetectOptions {
    fn default() -> Self {
        Self {
            top_k: 4096,
            detection_threshold: 0.05,
        }
    }
}

/// Sparse features of one image.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Features {
    /// `(x, y)` in pixels of the input image (before the resize to a multiple of 32).
    pub keypoints: Vec<[f32; 2]>,
    /// Heatmap × reliability, descending.
    pub scores: Vec<f32>,
    /// `N x 64`, row-major, each row of unit length.
    pub descriptors: Vec<f32>,
    /// The input image's `(width, height)`.
    pub image_size: [usize; 2],
}

impl Features {
    pub fn len(&self) -> usize {
        self.scores.len()
    }

    pub fn is_empty(&self) -> bool {
        self.scores.is_empty()
    }

    /// Descriptor of keypoint `i`.
    pub fn descriptor(&self, i: usize) -> &[f32] {
        &self.descriptors[i * DIM..(i + 1) * DIM]
    }
}

/// `get_kpts_heatmap`: softmax over the 65 channels, the first 64 pixel-shuffled to
/// `[B, 1, H, W]` (channel `ky*8 + kx` of cell (y, x) is pixel (8y + ky, 8x + kx)).
pub fn keypoint_heatmap(kpt_logits: Tensor<4>) -> Tensor<4> {
    let [b, _, h, w] = kpt_logits.dims();
    softmax(kpt_logits, 1)
        .narrow(1, 0, 64)
        .reshape([b, 8, 8, h, w])
        .permute([0, 3, 1, 4, 2])
        .reshape([b, 1, h * 8, w * 8])
}

/// `F.normalize(x, dim=1)`: `x / max(|x|, 1e-12)` over channels.
pub fn normalize_channels(x: Tensor<4>) -> Tensor<4> {
    let norm = x.clone().square().sum_dim(1).sqrt().clamp_min(1e-12);
    x / norm
}

/// The one tensor read back: heatmap `[B*H*W]`, reliability `[B*h*w]`, normalised features
/// `[B*64*h*w]`, flattened and concatenated.
pub fn pack(dense: &XfeatDense) -> Tensor<1> {
    let heat = keypoint_heatmap(dense.kpt_logits.clone());
    let feats = normalize_channels(dense.feats.clone());
    Tensor::cat(
        vec![
            heat.flatten::<1>(0, 3),
            dense.reliability.clone().flatten::<1>(0, 3),
            feats.flatten::<1>(0, 3),
        ],
        0,
    )
}

/// Sizes that [`select`] needs: batch, network input `H x W`, original image `H0 x W0`.
#[derive(Debug, Clone, Copy)]
pub struct Geometry {
    pub batch: usize,
    pub height: usize,
    pub width: usize,
    pub orig_height: usize,
    pub orig_width: usize,
}

/// Keypoints, scores and descriptors of every image from the values of [`pack`].
pub fn select(values: &[f32], g: Geometry, opts: &DetectOptions) -> Vec<Features> {
    let (hh, ww) = (g.height, g.width);
    let (h8, w8) = (hh / 8, ww / 8);
    let (n_heat, n_rel) = (hh * ww, h8 * w8);
    let rel_base = g.batch * n_heat;
    let feat_base = rel_base + g.batch * n_rel;
    assert_eq!(
        values.len(),
        feat_base + g.batch * DIM * n_rel,
        "packed XFeat outputs"
    );
    // `mkpts * tensor([rw, rh])`: Python floats converted to f32
    let rw = (g.orig_width as f64 / ww as f64) as f32;
    let rh = (g.orig_height as f64 / hh as f64) as f32;
    (0..g.batch)
        .map(|b| {
            let heat = &values[b * n_heat..(b + 1) * n_heat];
            let rel = &values[rel_base + b * n_rel..rel_base + (b + 1) * n_rel];
            let feats = &values[feat_base + b * DIM * n_rel..feat_base + (b + 1) * DIM * n_rel];
            let cands = nms(heat, hh, ww, opts.detection_threshold, 5);
            let mut scored: Vec<(usize, usize, f32)> = cands
                .into_iter()
                .map(|(x, y)| {
                    let (gx, gy) = (normgrid(x, ww), normgrid(y, hh));
                    let s =
                        sample_nearest(heat, hh, ww, gx, gy) * sample_bilinear(rel, h8, w8, gx, gy);
                    // `scores[torch.all(mkpts == 0, dim=-1)] = -1` (meant for the padding)
                    (x, y, if x == 0 && y == 0 { -1.0 } else { s })
                })
                .collect();
            // argsort(-scores), stable among ties (PyTorch's order among ties is unspecified)
            scored.sort_by(|a, b| b.2.total_cmp(&a.2));
            scored.truncate(opts.top_k);
            scored.retain(|k| k.2 > 0.0);
            let mut out = Features {
                keypoints: Vec::with_capacity(scored.len()),
                scores: Vec::with_capacity(scored.len()),
                descriptors: Vec::with_capacity(scored.len() * DIM),
                image_size: [g.orig_width, g.orig_height],
            };
            let mut d = [0f32; DIM];
            for &(x, y, s) in &scored {
                let (gx, gy) = (normgrid(x, ww), normgrid(y, hh));
                sample_bicubic(feats, h8, w8, gx, gy, &mut d);
                let norm = d.iter().map(|v| v * v).sum::<f32>().sqrt().max(1e-12);
                out.descriptors.extend(d.iter().map(|v| v / norm));
                out.keypoints.push([x as f32 * rw, y as f32 * rh]);
                out.scores.push(s);
            }
            out
        })
        .collect()
}

/// `NMS`: positions `(x, y)`, in row-major order, whose value equals the maximum of its
/// `k x k` window (edges padded with -inf) and exceeds `threshold`.
pub fn nms(heat: &[f32], h: usize, w: usize, threshold: f32, k: usize) -> Vec<(usize, usize)> {
    let r = k / 2;
    // separable max: rows, then columns (max is exact, so this equals the 2-D max-pool)
    let mut row = vec![0f32; h * w];
    for y in 0..h {
        let line = &heat[y * w..(y + 1) * w];
        for x in 0..w {
            let (a, b) = (x.saturating_sub(r), (x + r).min(w - 1));
            row[y * w + x] = line[a..=b]
                .iter()
                .copied()
                .fold(f32::NEG_INFINITY, f32::max);
        }
    }
    let mut out = Vec::new();
    for y in 0..h {
        let (a, b) = (y.saturating_sub(r), (y + r).min(h - 1));
        for x in 0..w {
            let v = heat[y * w + x];
            if v > threshold {
                let m = (a..=b)
                    .map(|yy| row[yy * w + x])
                    .fold(f32::NEG_INFINITY, f32::max);
                if v == m {
                    out.push((x, y));
                }
            }
        }
    }
    out
}

/// `InterpolateSparse2d.normgrid` for one coordinate: `2 * (x / (size - 1)) - 1` in f32.
fn normgrid(x: usize, size: usize) -> f32 {
    2.0 * (x as f32 / (size - 1) as f32) - 1.0
}

/// `grid_sample`'s unnormalisation with `align_corners=False` (PyTorch's vectorised CPU
/// kernel): `(g + 1) * (size / 2) - 0.5`.
fn unnormalize(g: f32, size: usize) -> f32 {
    (g + 1.0) * (size as f32 / 2.0) - 0.5
}

fn at(map: &[f32], h: usize, w: usize, x: i64, y: i64) -> f32 {
    if x >= 0 && y >= 0 && (x as usize) < w && (y as usize) < h {
        map[y as usize * w + x as usize]
    } else {
        0.0
    }
}

/// `grid_sample(mode='nearest', padding_mode='zeros', align_corners=False)` of one channel.
fn sample_nearest(map: &[f32], h: usize, w: usize, gx: f32, gy: f32) -> f32 {
    let x = unnormalize(gx, w).round_ties_even() as i64;
    let y = unnormalize(gy, h).round_ties_even() as i64;
    at(map, h, w, x, y)
}

/// `grid_sample(mode='bilinear', padding_mode='zeros', align_corners=False)` of one channel.
fn sample_bilinear(map: &[f32], h: usize, w: usize, gx: f32, gy: f32) -> f32 {
    let (x, y) = (unnormalize(gx, w), unnormalize(gy, h));
    let (xw, yn) = (x.floor(), y.floor());
    let (dw, dn) = (x - xw, y - yn);
    let (de, ds) = (1.0 - dw, 1.0 - dn);
    let (nw, ne, sw, se) = (ds * de, ds * dw, dn * de, dn * dw);
    let (x0, y0) = (xw as i64, yn as i64);
    at(map, h, w, x0, y0) * nw
        + at(map, h, w, x0 + 1, y0) * ne
        + at(map, h, w, x0, y0 + 1) * sw
        + at(map, h, w, x0 + 1, y0 + 1) * se
}

/// PyTorch's cubic convolution coefficients (A = -0.75) for offset `t` in [0, 1).
fn cubic_coefficients(t: f32) -> [f32; 4] {
    const A: f32 = -0.75;
    let far = |x: f32| ((A * x - 5.0 * A) * x + 8.0 * A) * x - 4.0 * A;
    let near = |x: f32| ((A + 2.0) * x - (A + 3.0)) * x * x + 1.0;
    [far(t + 1.0), near(t), near(1.0 - t), far(2.0 - t)]
}

/// `grid_sample(mode='bicubic', padding_mode='zeros', align_corners=False)` of every channel
/// of `[C, h, w]` at one point.
fn sample_bicubic(map: &[f32], h: usize, w: usize, gx: f32, gy: f32, out: &mut [f32; DIM]) {
    let (x, y) = (unnormalize(gx, w), unnormalize(gy, h));
    let (ix, iy) = (x.floor(), y.floor());
    let (cx, cy) = (cubic_coefficients(x - ix), cubic_coefficients(y - iy));
    let (x0, y0) = (ix as i64 - 1, iy as i64 - 1);
    let plane = h * w;
    for (c, o) in out.iter_mut().enumerate() {
        let m = &map[c * plane..(c + 1) * plane];
        let mut rows = [0f32; 4];
        for (i, r) in rows.iter_mut().enumerate() {
            let yy = y0 + i as i64;
            *r = at(m, h, w, x0, yy) * cx[0]
                + at(m, h, w, x0 + 1, yy) * cx[1]
                + at(m, h, w, x0 + 2, yy) * cx[2]
                + at(m, h, w, x0 + 3, yy) * cx[3];
        }
        *o = rows[0] * cy[0] + rows[1] * cy[1] + rows[2] * cy[2] + rows[3] * cy[3];
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nms_keeps_strict_window_maxima_above_threshold() {
        let (h, w) = (8, 10);
        let mut heat = vec![0.01f32; h * w];
        heat[2 * w + 3] = 0.5; // a peak
        heat[2 * w + 5] = 0.4; // within 2 px of the peak: suppressed
        heat[6 * w + 9] = 0.3; // far: kept (corner window clipped)
        heat[7 * w] = 0.04; // below the threshold
        assert_eq!(nms(&heat, h, w, 0.05, 5), vec![(3, 2), (9, 6)]);
    }

    #[test]
    fn bilinear_and_bicubic_reproduce_a_constant_inside() {
        let (h, w) = (6, 7);
        let map = vec![0.25f32; DIM * h * w];
        let (gx, gy) = (normgrid(20, 56), normgrid(17, 48));
        assert!((sample_bilinear(&map[..h * w], h, w, gx, gy) - 0.25).abs() < 1e-6);
        let mut d = [0f32; DIM];
        sample_bicubic(&map, h, w, gx, gy, &mut d);
        assert!(d.iter().all(|v| (v - 0.25).abs() < 1e-6));
    }

    #[test]
    fn nearest_follows_the_official_off_by_half_mapping() {
        // x sampled at x * W / (W - 1) - 0.5, within half a pixel of x: rounds to x, except
        // the last column, at W - 0.5, which rounds (to even) to W, outside: zero
        let w = 32;
        let map: Vec<f32> = (0..w).map(|x| x as f32 + 1.0).collect();
        let s = |x| sample_nearest(&map, 1, w, normgrid(x, w), 0.0);
        assert_eq!(s(3), 4.0);
        assert_eq!(s(0), 1.0);
        assert_eq!(s(20), 21.0);
        assert_eq!(s(w - 2), w as f32 - 1.0);
        assert_eq!(s(w - 1), 0.0);
    }
}
