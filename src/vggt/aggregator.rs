//! Alternating-attention aggregator (official `models/aggregator.py::Aggregator`), with the
//! satellite-wise attention path of the fixture README folded into the same block loop.

use burn::tensor::{Device, Tensor, TensorData};

use crate::vggt::config::{AttnKind, VggtConfig};
use crate::vggt::dinov2::Dinov2;
use crate::vggt::error::VggtError;
use crate::vggt::layers::{Block, BlockSpec};
use crate::vggt::rope::RopeTable;
use crate::vggt::weights::WeightSource;

const MEAN: [f32; 3] = [0.485, 0.456, 0.406];
const STD: [f32; 3] = [0.229, 0.224, 0.225];

pub struct Aggregator {
    dino: Dinov2,
    camera_token: Tensor<4>,
    register_token: Tensor<4>,
    frame_blocks: Vec<Block>,
    global_blocks: Vec<Block>,
    mean: Tensor<4>,
    std: Tensor<4>,
    cfg: VggtConfig,
}

/// Aggregator outputs of one image set.
pub struct AggOutput {
    /// DINOv2 `x_norm_patchtokens` `[S, P, E]`.
    pub patch_tokens: Tensor<3>,
    /// concat(frame, global) `[1, S, T, 2E]` of the blocks listed in `layers`.
    pub aggregated: Vec<Tensor<4>>,
    pub layers: Vec<usize>,
}

/// Satellite-side outputs of the satellite-wise path.
pub struct SatAggOutput {
    /// concat(frame, global) `[K, 1, T', 2E]` of the blocks listed in `layers`.
    pub aggregated: Vec<Tensor<4>>,
    pub layers: Vec<usize>,
}

/// Running tokens of one image set, `[S, T, E]`, with the RoPE tables of one frame.
struct Stream {
    tokens: Tensor<3>,
    rope: Option<RopeTable>,
    frame_out: Vec<Tensor<3>>,
    global_out: Vec<Tensor<3>>,
    kept: Vec<Tensor<4>>,
}

impl Aggregator {
    pub fn load(src: &mut WeightSource, c: &VggtConfig) -> Result<Self, VggtError> {
        let e = c.embed_dim;
        let spec = BlockSpec {
            dim: e,
            heads: c.num_heads,
            mlp_ratio: c.mlp_ratio,
            qk_norm: c.qk_norm,
            eps: 1e-5,
        };
        let blocks = |src: &mut WeightSource, kind: &str| {
            (0..c.depth)
                .map(|i| Block::load(src, &format!("aggregator.{kind}_blocks.{i}"), &spec))
                .collect::<Result<Vec<_>, _>>()
        };
        let device = src.device().clone();
        let chan = |v: [f32; 3]| {
            Tensor::<4>::from_data(TensorData::new(v.to_vec(), [1, 3, 1, 1]), &device)
        };
        Ok(Self {
            dino: Dinov2::load(src, "aggregator.patch_embed", c)?,
            camera_token: src.tensor("aggregator.camera_token", [1, 2, 1, e])?,
            register_token: src.tensor(
                "aggregator.register_token",
                [1, 2, c.num_register_tokens, e],
            )?,
            frame_blocks: blocks(src, "frame")?,
            global_blocks: blocks(src, "global")?,
            mean: chan(MEAN),
            std: chan(STD),
            cfg: c.clone(),
        })
    }

    /// Special tokens `[N, X, E]` of slot 0 (first frame) or 1 (other frames) of `t` `[1, 2, X, E]`.
    fn slot(t: &Tensor<4>, slot: usize, n: usize) -> Tensor<3> {
        let [_, _, x, e] = t.dims();
        t.clone()
            .narrow(1, slot, 1)
            .reshape([1, x, e])
            .repeat_dim(0, n)
    }

    /// DINOv2 `x_norm_patchtokens` `[N, P, E]` of images `[N, 3, H, W]` in [0, 1].
    pub fn patch_tokens(&self, images: Tensor<4>, budget: usize) -> Tensor<3> {
        self.dino
            .forward((images - self.mean.clone()) / self.std.clone(), budget)
    }

    /// Embed images `[N, 3, H, W]` and prepend camera/register tokens.
    fn embed(
        &self,
        images: Tensor<4>,
        first_is_query: bool,
        budget: usize,
    ) -> (Tensor<3>, Tensor<3>) {
        let n = images.dims()[0];
        let patch = self.patch_tokens(images, budget);
        let special = |t: &Tensor<4>| {
            if first_is_query {
                let mut v = vec![Self::slot(t, 0, 1)];
                if n > 1 {
                    v.push(Self::slot(t, 1, n - 1));
                }
                Tensor::cat(v, 0)
            } else {
                Self::slot(t, 1, n)
            }
        };
        let tokens = Tensor::cat(
            vec![
                special(&self.camera_token),
                special(&self.register_token),
                patch.clone(),
            ],
            1,
        );
        (patch, tokens)
    }

    fn rope(&self, h: usize, w: usize, device: &Device) -> Option<RopeTable> {
        (self.cfg.rope_freq > 0.0).then(|| {
            let p = self.cfg.patch_size;
            RopeTable::frame(
                self.cfg.rope_freq,
                self.cfg.embed_dim / self.cfg.num_heads,
                h / p,
                w / p,
                self.cfg.patch_start_idx(),
                device,
            )
        })
    }

    /// Run the aggregator on `images` `[S, 3, H, W]`; with `sat` `[K, 3, H', W']`, also run the
    /// satellite-wise path. Keeps the outputs of the blocks in `keep`.
    pub fn forward(
        &self,
        images: Tensor<4>,
        sat: Option<Tensor<4>>,
        keep: &[usize],
        budget: usize,
    ) -> (AggOutput, Option<SatAggOutput>) {
        let device = images.device();
        let [s, _, h, w] = images.dims();
        let (patch_tokens, tokens) = self.embed(images, true, budget);
        let [_, t, e] = tokens.dims();
        let new_stream = |tokens, h, w| Stream {
            tokens,
            rope: self.rope(h, w, &device),
            frame_out: vec![],
            global_out: vec![],
            kept: vec![],
        };
        let mut uav = new_stream(tokens, h, w);
        let global_rope = uav.rope.as_ref().map(|r| r.repeat(s));
        let mut sat = sat.map(|img| {
            let [_, _, hs, ws] = img.dims();
            let (_, tok) = self.embed(img, false, budget);
            new_stream(tok, hs, ws)
        });

        let bs = self.cfg.aa_block_size;
        let (mut fi, mut gi) = (0, 0);
        for blk in 0..self.cfg.depth / bs {
            for kind in &self.cfg.aa_order {
                for _ in 0..bs {
                    match kind {
                        AttnKind::Frame => {
                            let b = &self.frame_blocks[fi];
                            for st in std::iter::once(&mut uav).chain(sat.as_mut()) {
                                st.tokens = b.forward(st.tokens.clone(), st.rope.as_ref(), budget);
                                st.frame_out.push(st.tokens.clone());
                            }
                            fi += 1;
                        }
                        AttnKind::Global => {
                            let b = &self.global_blocks[gi];
                            let x = uav.tokens.clone().reshape([1, s * t, e]);
                            let (x, k, v) = b.forward_kv(x, global_rope.as_ref(), budget);
                            uav.tokens = x.reshape([s, t, e]);
                            uav.global_out.push(uav.tokens.clone());
                            if let Some(st) = sat.as_mut() {
                                // Satellite queries attend to keys/values of the UAV tokens only.
                                st.tokens = b.forward_cross(
                                    st.tokens.clone(),
                                    k,
                                    v,
                                    st.rope.as_ref(),
                                    budget,
                                );
                                st.global_out.push(st.tokens.clone());
                            }
                            gi += 1;
                        }
                    }
                }
            }
            for st in std::iter::once(&mut uav).chain(sat.as_mut()) {
                let frames = std::mem::take(&mut st.frame_out);
                let globals = std::mem::take(&mut st.global_out);
                for (i, (f, g)) in frames.into_iter().zip(globals).enumerate() {
                    if keep.contains(&(blk * bs + i)) {
                        st.kept.push(Tensor::cat(vec![f, g], 2).unsqueeze::<4>());
                    }
                }
            }
        }
        let layers: Vec<usize> = (0..self.cfg.depth).filter(|l| keep.contains(l)).collect();
        let sat_out = sat.map(|st| SatAggOutput {
            // [1, K, T', 2E] -> [K, 1, T', 2E]: each candidate is its own one-frame sequence
            aggregated: st.kept.into_iter().map(|x| x.swap_dims(0, 1)).collect(),
            layers: layers.clone(),
        });
        (
            AggOutput {
                patch_tokens,
                aggregated: uav.kept,
                layers,
            },
            sat_out,
        )
    }
}
