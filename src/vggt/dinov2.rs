//! DINOv2 ViT with registers (official `layers/vision_transformer.py::DinoVisionTransformer`),
//! used as the aggregator's patch embed; returns `x_norm_patchtokens`.

use burn::tensor::module::conv2d;
use burn::tensor::ops::ConvOptions;
use burn::tensor::{Device, Tensor, TensorData};

use crate::vggt::config::{PatchEmbedConfig, VggtConfig};
use crate::vggt::error::VggtError;
use crate::vggt::layers::{Block, BlockSpec, LayerNorm};
use crate::vggt::weights::WeightSource;

pub struct Dinov2 {
    proj_w: Tensor<4>,
    proj_b: Tensor<1>,
    cls_token: Tensor<3>,
    register_tokens: Tensor<3>,
    /// `pos_embed` kept on the CPU: it is resized there for each image size.
    pos_embed: Vec<f32>,
    /// Side of the square pretraining patch grid (`M` in the official code).
    grid: usize,
    blocks: Vec<Block>,
    norm: LayerNorm,
    cfg: PatchEmbedConfig,
    patch: usize,
}

impl Dinov2 {
    pub fn load(src: &mut WeightSource, prefix: &str, c: &VggtConfig) -> Result<Self, VggtError> {
        let pe = &c.patch_embed;
        let (e, p) = (pe.embed_dim, c.patch_size);
        let grid = c.img_size / p;
        let spec = BlockSpec {
            dim: e,
            heads: pe.num_heads,
            mlp_ratio: pe.mlp_ratio,
            qk_norm: false,
            eps: pe.layer_norm_eps,
        };
        let blocks = (0..pe.depth)
            .map(|i| Block::load(src, &format!("{prefix}.blocks.{i}"), &spec))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Self {
            proj_w: src.tensor(&format!("{prefix}.patch_embed.proj.weight"), [e, 3, p, p])?,
            proj_b: src.tensor(&format!("{prefix}.patch_embed.proj.bias"), [e])?,
            cls_token: src.tensor(&format!("{prefix}.cls_token"), [1, 1, e])?,
            register_tokens: src.tensor(
                &format!("{prefix}.register_tokens"),
                [1, pe.num_register_tokens, e],
            )?,
            pos_embed: src.read(&format!("{prefix}.pos_embed"), &[1, grid * grid + 1, e])?,
            grid,
            blocks,
            norm: LayerNorm::load(src, &format!("{prefix}.norm"), e, pe.layer_norm_eps)?,
            cfg: pe.clone(),
            patch: p,
        })
    }

    /// Position embedding `[1, 1 + hp*wp, E]` for an `hp x wp` patch grid
    /// (`interpolate_pos_encoding`: bicubic, antialiased, computed on the CPU).
    fn pos_embed(&self, hp: usize, wp: usize, device: &Device) -> Tensor<3> {
        let e = self.cfg.embed_dim;
        let m = self.grid;
        if hp == m && wp == m {
            return Tensor::from_data(
                TensorData::new(self.pos_embed.clone(), [1, 1 + m * m, e]),
                device,
            );
        }
        let off = self.cfg.interpolate_offset;
        // With an offset, the official code passes a scale factor (used as is for the weights).
        let scale = |out: usize| {
            if off != 0.0 {
                m as f64 / (out as f64 + off)
            } else {
                m as f64 / out as f64
            }
        };
        let aa = self.cfg.interpolate_antialias;
        let wy = resample_weights(m, hp, scale(hp), aa);
        let wx = resample_weights(m, wp, scale(wp), aa);
        let src = &self.pos_embed[e..];
        let mut out = vec![0f32; (1 + hp * wp) * e];
        out[..e].copy_from_slice(&self.pos_embed[..e]);
        let mut acc = vec![0f64; e];
        for (oy, (y0, wys)) in wy.iter().enumerate() {
            for (ox, (x0, wxs)) in wx.iter().enumerate() {
                acc.iter_mut().for_each(|a| *a = 0.0);
                for (dy, fy) in wys.iter().enumerate() {
                    for (dx, fx) in wxs.iter().enumerate() {
                        let w = fy * fx;
                        let base = ((y0 + dy) * m + x0 + dx) * e;
                        for (a, s) in acc.iter_mut().zip(&src[base..base + e]) {
                            *a += w * *s as f64;
                        }
                    }
                }
                let o = (1 + oy * wp + ox) * e;
                for (d, a) in out[o..o + e].iter_mut().zip(&acc) {
                    *d = *a as f32;
                }
            }
        }
        Tensor::from_data(TensorData::new(out, [1, 1 + hp * wp, e]), device)
    }

    /// `images` `[N, 3, H, W]` (already ImageNet-normalised) -> patch tokens `[N, P, E]`.
    pub fn forward(&self, images: Tensor<4>, budget: usize) -> Tensor<3> {
        let [n, _, h, w] = images.dims();
        let device = images.device();
        let (hp, wp) = (h / self.patch, w / self.patch);
        let e = self.cfg.embed_dim;
        let r = self.cfg.num_register_tokens;
        let x = conv2d(
            images,
            self.proj_w.clone(),
            Some(self.proj_b.clone()),
            ConvOptions::new([self.patch, self.patch], [0, 0], [1, 1], 1),
        );
        let x = x.reshape([n, e, hp * wp]).swap_dims(1, 2);
        let x = Tensor::cat(vec![self.cls_token.clone().repeat_dim(0, n), x], 1);
        let x = x + self.pos_embed(hp, wp, &device);
        let mut x = Tensor::cat(
            vec![
                x.clone().narrow(1, 0, 1),
                self.register_tokens.clone().repeat_dim(0, n),
                x.narrow(1, 1, hp * wp),
            ],
            1,
        );
        for b in &self.blocks {
            x = b.forward(x, None, budget);
        }
        self.norm.forward(x).narrow(1, 1 + r, hp * wp)
    }
}

/// PyTorch `_upsample_bicubic2d_aa` / `upsample_bicubic2d` (align_corners=False) 1D weights:
/// for each output index, the first input index and the normalised tap weights.
/// `scale` is input/output (or 1/scale_factor when a factor was given).
fn resample_weights(
    input: usize,
    output: usize,
    scale: f64,
    antialias: bool,
) -> Vec<(usize, Vec<f64>)> {
    if !antialias {
        return bicubic_weights(input, output, scale);
    }
    // Antialias path (PIL convention): cubic filter with a = -0.5 stretched by the scale
    // when downsampling; taps outside the input are dropped and the rest renormalised.
    let filter = |x: f64| {
        let a = -0.5;
        let x = x.abs();
        if x < 1.0 {
            ((a + 2.0) * x - (a + 3.0)) * x * x + 1.0
        } else if x < 2.0 {
            ((a * x - 5.0 * a) * x + 8.0 * a) * x - 4.0 * a
        } else {
            0.0
        }
    };
    let support = if scale >= 1.0 { 2.0 * scale } else { 2.0 };
    let invscale = if scale >= 1.0 { 1.0 / scale } else { 1.0 };
    (0..output)
        .map(|i| {
            let center = scale * (i as f64 + 0.5);
            let xmin = ((center - support + 0.5) as i64).max(0) as usize;
            let xmax = ((center + support + 0.5) as i64).min(input as i64).max(0) as usize;
            let mut w: Vec<f64> = (xmin..xmax)
                .map(|j| filter((j as f64 - center + 0.5) * invscale))
                .collect();
            let total: f64 = w.iter().sum();
            if total != 0.0 {
                w.iter_mut().for_each(|v| *v /= total);
            }
            (xmin, w)
        })
        .collect()
}

/// Plain bicubic (a = -0.75, border-clamped taps), folded into a contiguous window.
fn bicubic_weights(input: usize, output: usize, scale: f64) -> Vec<(usize, Vec<f64>)> {
    let a = -0.75;
    let c1 = |x: f64| ((a + 2.0) * x - (a + 3.0)) * x * x + 1.0;
    let c2 = |x: f64| ((a * x - 5.0 * a) * x + 8.0 * a) * x - 4.0 * a;
    (0..output)
        .map(|i| {
            let src = scale * (i as f64 + 0.5) - 0.5;
            let f = src.floor();
            let t = src - f;
            let taps = [c2(t + 1.0), c1(t), c1(1.0 - t), c2(2.0 - t)];
            let mut w = vec![0f64; input];
            for (k, tw) in taps.iter().enumerate() {
                let idx = (f as i64 - 1 + k as i64).clamp(0, input as i64 - 1) as usize;
                w[idx] += tw;
            }
            (0, w)
        })
        .collect()
}
