//! 2D rotary position embedding (official `layers/rope.py::RotaryPositionEmbedding2D`).
//!
//! The head dim is split in halves: the first half is rotated by the token's y position,
//! the second by its x position, each with the rotate-half (not interleaved) convention and
//! frequencies `1 / base^(2j / (head_dim/2))`. Camera/register tokens sit at (0, 0); patch
//! positions start at 1 (`PositionGetter` + 1).

use burn::tensor::{Device, Tensor, TensorData};

/// Per-token cos/sin tables `[N, head_dim]`, broadcast over batch and heads.
#[derive(Clone)]
pub struct RopeTable {
    cos: Tensor<2>,
    sin: Tensor<2>,
}

impl RopeTable {
    /// Table for one frame: `n_special` tokens at (0,0), then the `hp x wp` patches row-major.
    pub fn frame(
        base: f64,
        head_dim: usize,
        hp: usize,
        wp: usize,
        n_special: usize,
        device: &Device,
    ) -> Self {
        let half = head_dim / 2;
        // inv_freq is computed in float32 like the official code.
        let inv: Vec<f32> = (0..half / 2)
            .map(|j| 1.0 / (base as f32).powf((2 * j) as f32 / half as f32))
            .collect();
        let mut pos: Vec<(f32, f32)> = vec![(0.0, 0.0); n_special];
        for y in 0..hp {
            for x in 0..wp {
                pos.push(((y + 1) as f32, (x + 1) as f32));
            }
        }
        let n = pos.len();
        let mut cos = vec![0f32; n * head_dim];
        let mut sin = vec![0f32; n * head_dim];
        for (t, &(py, px)) in pos.iter().enumerate() {
            for (axis, p) in [py, px].into_iter().enumerate() {
                for (j, f) in inv.iter().enumerate() {
                    let a = p * f;
                    let (s, c) = a.sin_cos();
                    // angles are duplicated: cat(freqs, freqs) within each half
                    for k in [j, j + half / 2] {
                        cos[t * head_dim + axis * half + k] = c;
                        sin[t * head_dim + axis * half + k] = s;
                    }
                }
            }
        }
        Self {
            cos: Tensor::from_data(TensorData::new(cos, [n, head_dim]), device),
            sin: Tensor::from_data(TensorData::new(sin, [n, head_dim]), device),
        }
    }

    /// The table of `times` consecutive frames (global attention over the flattened sequence).
    pub fn repeat(&self, times: usize) -> Self {
        Self {
            cos: self.cos.clone().repeat_dim(0, times),
            sin: self.sin.clone().repeat_dim(0, times),
        }
    }

    /// Rotate `x` `[B, H, N, head_dim]`.
    pub fn apply(&self, x: Tensor<4>) -> Tensor<4> {
        let d = x.dims()[3];
        let q = d / 4;
        let a = x.clone().narrow(3, 0, q);
        let b = x.clone().narrow(3, q, q);
        let c = x.clone().narrow(3, 2 * q, q);
        let e = x.clone().narrow(3, 3 * q, q);
        // rotate_half applied separately to the y half [a, b] and the x half [c, e]
        let rot = Tensor::cat(vec![b.neg(), a, e.neg(), c], 3);
        let cos = self.cos.clone().unsqueeze::<4>();
        let sin = self.sin.clone().unsqueeze::<4>();
        x * cos + rot * sin
    }
}
