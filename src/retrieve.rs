//! Stage 3, retrieval: generalised-mean (GeM) pooling, the one pooling every global descriptor
//! uses: the BEV's and the tiles' ([`crate::localize::matcher::descriptor`], on slices) and
//! VGGT's DINOv2 tokens ([`crate::localize::vggt_evidence`], on tensors). The ranking of tiles by those
//! descriptors is [`crate::localize::evidence::rank`].

use burn::tensor::Tensor;

/// The GeM exponent of the method (p = 3).
pub const GEM_P: f32 = 3.0;
/// Features are clamped to at least this before pooling, as in the GeM paper.
pub const GEM_EPS: f32 = 1e-6;

/// GeM of a `[channels, positions]` matrix (row-major) over positions:
/// `(mean(max(x, GEM_EPS)^p))^(1/p)` per channel; zeros when there are no positions.
pub fn gem(values: &[f32], channels: usize, p: f32) -> Vec<f32> {
    let n = values.len().checked_div(channels).unwrap_or(0);
    (0..channels)
        .map(|c| {
            if n == 0 {
                return 0.0;
            }
            let row = &values[c * n..(c + 1) * n];
            let s: f64 = row
                .iter()
                .map(|&x| f64::from(x.max(GEM_EPS)).powf(f64::from(p)))
                .sum();
            (s / n as f64).powf(1.0 / f64::from(p)) as f32
        })
        .collect()
}

/// GeM over the last axis of a tensor, the same pooling on a device:
/// `[batch, channels, positions] -> [batch, channels]`.
pub fn gem_tensor(features: Tensor<3>, p: f32) -> Tensor<2> {
    features
        .clamp_min(GEM_EPS)
        .powf_scalar(p)
        .mean_dim(2)
        .powf_scalar(1.0 / p)
        .squeeze_dim::<2>(2)
}
