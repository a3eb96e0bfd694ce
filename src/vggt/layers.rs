//! Linear / LayerNorm / Mlp / attention building blocks (official `vggt/layers`).

use burn::tensor::activation::{gelu, softmax};
use burn::tensor::module::{layer_norm, linear};
use burn::tensor::{Device, Tensor};

use crate::vggt::error::VggtError;
use crate::vggt::rope::RopeTable;
use crate::vggt::weights::WeightSource;

/// `nn.Linear`, weight stored `[in, out]`.
pub struct Linear {
    w: Tensor<2>,
    b: Option<Tensor<1>>,
}

impl Linear {
    pub fn load(
        src: &mut WeightSource,
        prefix: &str,
        d_in: usize,
        d_out: usize,
        bias: bool,
    ) -> Result<Self, VggtError> {
        let w = src.linear_weight(&format!("{prefix}.weight"), d_in, d_out)?;
        let b = if bias {
            Some(src.tensor(&format!("{prefix}.bias"), [d_out])?)
        } else {
            None
        };
        Ok(Self { w, b })
    }

    pub fn forward<const D: usize>(&self, x: Tensor<D>) -> Tensor<D> {
        linear(x, self.w.clone(), self.b.clone())
    }
}

/// `nn.LayerNorm` over the last dim (biased variance).
pub struct LayerNorm {
    g: Tensor<1>,
    b: Option<Tensor<1>>,
    eps: f64,
}

impl LayerNorm {
    pub fn load(
        src: &mut WeightSource,
        prefix: &str,
        dim: usize,
        eps: f64,
    ) -> Result<Self, VggtError> {
        Ok(Self {
            g: src.tensor(&format!("{prefix}.weight"), [dim])?,
            b: Some(src.tensor(&format!("{prefix}.bias"), [dim])?),
            eps,
        })
    }

    /// `elementwise_affine=False` (camera head `adaln_norm`).
    pub fn affine_free(dim: usize, eps: f64, device: &Device) -> Self {
        Self {
            g: Tensor::ones([dim], device),
            b: None,
            eps,
        }
    }

    pub fn forward<const D: usize>(&self, x: Tensor<D>) -> Tensor<D> {
        layer_norm(x, self.g.clone(), self.b.clone(), self.eps)
    }
}

/// `layers/mlp.py::Mlp`: fc1 -> exact GELU -> fc2.
pub struct Mlp {
    fc1: Linear,
    fc2: Linear,
}

impl Mlp {
    pub fn load(
        src: &mut WeightSource,
        prefix: &str,
        d_in: usize,
        hidden: usize,
        d_out: usize,
    ) -> Result<Self, VggtError> {
        Ok(Self {
            fc1: Linear::load(src, &format!("{prefix}.fc1"), d_in, hidden, true)?,
            fc2: Linear::load(src, &format!("{prefix}.fc2"), hidden, d_out, true)?,
        })
    }

    pub fn forward<const D: usize>(&self, x: Tensor<D>) -> Tensor<D> {
        self.fc2.forward(gelu(self.fc1.forward(x)))
    }
}

/// Softmax attention over `[G, N, d]` queries and `[G, M, d]` keys/values, computed in query
/// (and, if needed, group) chunks so that no score block exceeds `budget` bytes (f32).
pub fn attend(q: Tensor<3>, k: Tensor<3>, v: Tensor<3>, budget: usize) -> Tensor<3> {
    let [g, n, d] = q.dims();
    let m = k.dims()[1];
    let q = q.mul_scalar((d as f64).powf(-0.5));
    let kt = k.swap_dims(1, 2);
    let rows = (budget / (m * 4).max(1)).max(1);
    let core = |q: Tensor<3>, kt: Tensor<3>, v: Tensor<3>| softmax(q.matmul(kt), 2).matmul(v);
    if rows >= g * n {
        return core(q, kt, v);
    }
    let (g_chunk, r_chunk) = if rows >= n { (rows / n, n) } else { (1, rows) };
    let mut groups = Vec::new();
    for g0 in (0..g).step_by(g_chunk) {
        let gl = g_chunk.min(g - g0);
        let (qg, kg, vg) = (
            q.clone().narrow(0, g0, gl),
            kt.clone().narrow(0, g0, gl),
            v.clone().narrow(0, g0, gl),
        );
        let mut parts = Vec::new();
        for r0 in (0..n).step_by(r_chunk) {
            let rl = r_chunk.min(n - r0);
            parts.push(core(qg.clone().narrow(1, r0, rl), kg.clone(), vg.clone()));
        }
        groups.push(Tensor::cat(parts, 1));
    }
    Tensor::cat(groups, 0)
}

/// `[B, H, N, hd]` -> `[B*H, N, hd]`.
fn fold_heads(x: Tensor<4>) -> Tensor<3> {
    let [b, h, n, d] = x.dims();
    x.reshape([b * h, n, d])
}

/// `layers/attention.py::Attention` with optional qk-norm and 2D RoPE.
pub struct Attention {
    qkv: Linear,
    q_norm: Option<LayerNorm>,
    k_norm: Option<LayerNorm>,
    proj: Linear,
    heads: usize,
}

/// Per-head projections of one token set, `[B, H, N, hd]` each (after qk-norm and RoPE).
pub struct Qkv {
    pub q: Tensor<4>,
    pub k: Tensor<4>,
    pub v: Tensor<4>,
}

impl Attention {
    pub fn load(
        src: &mut WeightSource,
        prefix: &str,
        dim: usize,
        heads: usize,
        qk_norm: bool,
    ) -> Result<Self, VggtError> {
        let hd = dim / heads;
        let norm = |src: &mut WeightSource, n: &str| -> Result<Option<LayerNorm>, VggtError> {
            if qk_norm {
                // qk-norm uses nn.LayerNorm's default eps 1e-5
                Ok(Some(LayerNorm::load(
                    src,
                    &format!("{prefix}.{n}"),
                    hd,
                    1e-5,
                )?))
            } else {
                Ok(None)
            }
        };
        Ok(Self {
            qkv: Linear::load(src, &format!("{prefix}.qkv"), dim, 3 * dim, true)?,
            q_norm: norm(src, "q_norm")?,
            k_norm: norm(src, "k_norm")?,
            proj: Linear::load(src, &format!("{prefix}.proj"), dim, dim, true)?,
            heads,
        })
    }

    /// q, k, v of `x` `[B, N, C]`, split in heads, normalised and rotated.
    pub fn qkv(&self, x: Tensor<3>, rope: Option<&RopeTable>) -> Qkv {
        let [b, n, c] = x.dims();
        let hd = c / self.heads;
        // [B, N, 3, H, hd] -> [3, B, H, N, hd]
        let qkv = self
            .qkv
            .forward(x)
            .reshape([b, n, 3, self.heads, hd])
            .permute([2, 0, 3, 1, 4]);
        let part = |i: usize| qkv.clone().narrow(0, i, 1).reshape([b, self.heads, n, hd]);
        let (mut q, mut k, v) = (part(0), part(1), part(2));
        if let Some(nq) = &self.q_norm {
            q = nq.forward(q);
        }
        if let Some(nk) = &self.k_norm {
            k = nk.forward(k);
        }
        if let Some(r) = rope {
            q = r.apply(q);
            k = r.apply(k);
        }
        Qkv { q, k, v }
    }

    /// Merge `[B*H, N, hd]` heads back and project.
    fn merge(&self, o: Tensor<3>, b: usize) -> Tensor<3> {
        let [_, n, hd] = o.dims();
        let o = o
            .reshape([b, self.heads, n, hd])
            .swap_dims(1, 2)
            .reshape([b, n, self.heads * hd]);
        self.proj.forward(o)
    }

    /// Self-attention; also returns the projections so a caller can reuse k/v.
    pub fn forward_qkv(
        &self,
        x: Tensor<3>,
        rope: Option<&RopeTable>,
        budget: usize,
    ) -> (Tensor<3>, Qkv) {
        let b = x.dims()[0];
        let p = self.qkv(x, rope);
        let o = attend(
            fold_heads(p.q.clone()),
            fold_heads(p.k.clone()),
            fold_heads(p.v.clone()),
            budget,
        );
        (self.merge(o, b), p)
    }

    /// Queries of `x` `[K, N, C]` attend to keys/values `[1, H, M, hd]` shared by all K.
    pub fn forward_cross(
        &self,
        x: Tensor<3>,
        k: Tensor<4>,
        v: Tensor<4>,
        rope: Option<&RopeTable>,
        budget: usize,
    ) -> Tensor<3> {
        let [kk, n, _] = x.dims();
        let q = self.qkv(x, rope).q; // [K, H, N, hd]
        let [_, h, _, hd] = q.dims();
        // Put the K candidates in the query axis of each head: [H, K*N, hd].
        let q = q.swap_dims(0, 1).reshape([h, kk * n, hd]);
        let m = k.dims()[2];
        let o = attend(q, k.reshape([h, m, hd]), v.reshape([h, m, hd]), budget);
        let o = o
            .reshape([h, kk, n, hd])
            .swap_dims(0, 1)
            .reshape([kk * h, n, hd]);
        self.merge(o, kk)
    }
}

/// `layers/block.py::Block` (pre-norm attention + MLP, both with LayerScale).
pub struct Block {
    norm1: LayerNorm,
    pub attn: Attention,
    ls1: Tensor<1>,
    norm2: LayerNorm,
    mlp: Mlp,
    ls2: Tensor<1>,
}

/// Sizes of one [`Block`].
pub struct BlockSpec {
    pub dim: usize,
    pub heads: usize,
    pub mlp_ratio: f64,
    pub qk_norm: bool,
    pub eps: f64,
}

impl Block {
    pub fn load(src: &mut WeightSource, prefix: &str, s: &BlockSpec) -> Result<Self, VggtError> {
        let hidden = (s.dim as f64 * s.mlp_ratio) as usize;
        Ok(Self {
            norm1: LayerNorm::load(src, &format!("{prefix}.norm1"), s.dim, s.eps)?,
            attn: Attention::load(src, &format!("{prefix}.attn"), s.dim, s.heads, s.qk_norm)?,
            ls1: src.tensor(&format!("{prefix}.ls1.gamma"), [s.dim])?,
            norm2: LayerNorm::load(src, &format!("{prefix}.norm2"), s.dim, s.eps)?,
            mlp: Mlp::load(src, &format!("{prefix}.mlp"), s.dim, hidden, s.dim)?,
            ls2: src.tensor(&format!("{prefix}.ls2.gamma"), [s.dim])?,
        })
    }

    fn ffn(&self, x: Tensor<3>) -> Tensor<3> {
        let y = self.mlp.forward(self.norm2.forward(x.clone()));
        x + y * self.ls2.clone().unsqueeze::<3>()
    }

    pub fn forward(&self, x: Tensor<3>, rope: Option<&RopeTable>, budget: usize) -> Tensor<3> {
        self.forward_kv(x, rope, budget).0
    }

    /// Forward that also returns this block's (rotated) k and v `[B, H, N, hd]`.
    pub fn forward_kv(
        &self,
        x: Tensor<3>,
        rope: Option<&RopeTable>,
        budget: usize,
    ) -> (Tensor<3>, Tensor<4>, Tensor<4>) {
        let (a, p) = self
            .attn
            .forward_qkv(self.norm1.forward(x.clone()), rope, budget);
        let x = x + a * self.ls1.clone().unsqueeze::<3>();
        (self.ffn(x), p.k, p.v)
    }

    /// Satellite-wise variant: queries from `x`, keys/values given (computed from UAV tokens).
    pub fn forward_cross(
        &self,
        x: Tensor<3>,
        k: Tensor<4>,
        v: Tensor<4>,
        rope: Option<&RopeTable>,
        budget: usize,
    ) -> Tensor<3> {
        let a = self
            .attn
            .forward_cross(self.norm1.forward(x.clone()), k, v, rope, budget);
        let x = x + a * self.ls1.clone().unsqueeze::<3>();
        self.ffn(x)
    }
}
