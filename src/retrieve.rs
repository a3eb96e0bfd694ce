//! Stage 3, retrieval: global descriptors by GeM pooling and top-K ranking.

use burn::tensor::Tensor;

/// The GeM exponent of the method.
pub const GEM_P: f64 = 3.0;
/// Features are clamped to at least this before pooling, as in the GeM paper.
pub const GEM_EPS: f64 = 1e-6;

/// Generalised-mean pooling over the last axis: `(mean(max(x, eps)^p))^(1/p)`.
///
/// `[batch, channels, positions] -> [batch, channels]`
pub fn gem(features: Tensor<3>, p: f64) -> Tensor<2> {
    features
        .clamp_min(GEM_EPS)
        .powf_scalar(p)
        .mean_dim(2)
        .powf_scalar(1.0 / p)
        .squeeze_dim::<2>(2)
}
