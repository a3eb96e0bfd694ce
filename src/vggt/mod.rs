//! VGGT (Visual Geometry Grounded Transformer, facebookresearch/vggt) on burn.
//!
//! Backend-agnostic: every op is a plain burn tensor op, CPU-side work (position-embedding
//! resampling, RoPE and DPT sin/cos tables) is done in plain Rust on small grids and uploaded.
//! Nothing reads tensors back, so the forward passes are synchronous on every backend.

pub mod aggregator;
pub mod bench;
pub mod camera_head;
pub mod config;
pub mod dinov2;
pub mod dpt;
pub mod error;
pub mod io;
pub mod layers;
pub mod pickle;
pub mod rope;
pub mod satwise;
pub mod torch_zip;
pub mod weights;

use burn::tensor::{Device, Tensor};

use crate::vggt::aggregator::{AggOutput, Aggregator};
use crate::vggt::camera_head::{CameraHead, decode_pose};
pub use crate::vggt::config::VggtConfig;
use crate::vggt::dpt::DptHead;
pub use crate::vggt::error::VggtError;
pub use crate::vggt::satwise::{SatwiseCameras, SatwiseOutput};
use crate::vggt::weights::WeightSource;

/// Default byte budget of one attention score block.
pub const DEFAULT_ATTENTION_BUDGET: usize = 128 << 20;

/// The loaded model.
pub struct Vggt {
    aggregator: Aggregator,
    camera_head: CameraHead,
    depth_head: DptHead,
    point_head: DptHead,
    cfg: VggtConfig,
    budget: usize,
}

/// Outputs of [`Vggt::forward`] for `S` frames of `H x W` (batch of one sequence).
pub struct VggtOutput {
    /// DINOv2 `x_norm_patchtokens` `[S, P, E]`.
    pub patch_tokens: Tensor<3>,
    /// concat(frame, global) `[1, S, 5+P, 2E]` of the blocks listed in `aggregated_layers`
    /// (those the heads use).
    pub aggregated: Vec<Tensor<4>>,
    pub aggregated_layers: Vec<usize>,
    /// Activated pose encoding `[S, 9]` of each camera-head iteration (absT_quaR_FoV).
    pub pose_enc_iters: Vec<Tensor<2>>,
    /// `[S, H, W, 1]`
    pub depth: Tensor<4>,
    /// `[S, H, W]`
    pub depth_conf: Tensor<3>,
    /// `[S, H, W, 3]`
    pub world_points: Tensor<4>,
    /// `[S, H, W]`
    pub world_points_conf: Tensor<3>,
    /// OpenCV camera-from-world `[S, 3, 4]` (frame 0 is the world).
    pub extrinsic: Tensor<3>,
    /// `[S, 3, 3]`, principal point at the image centre.
    pub intrinsic: Tensor<3>,
}

impl Vggt {
    /// Build the model from a safetensors or PyTorch checkpoint held in memory.
    /// Returns the model and warnings (keys of the file that the model did not use).
    pub fn from_bytes(
        config: &VggtConfig,
        bytes: &[u8],
        device: &Device,
    ) -> Result<(Self, Vec<String>), VggtError> {
        Self::build(config, WeightSource::from_bytes(bytes, device)?)
    }

    /// The model of `config` with deterministic random weights (benchmarks, memory tests).
    pub fn random(config: &VggtConfig, seed: u64, device: &Device) -> Result<Self, VggtError> {
        Self::build(config, WeightSource::random(seed, device)).map(|(m, _)| m)
    }

    fn build(
        config: &VggtConfig,
        mut src: WeightSource<'_>,
    ) -> Result<(Self, Vec<String>), VggtError> {
        config.validate()?;
        let model = Self {
            aggregator: Aggregator::load(&mut src, config)?,
            camera_head: CameraHead::load(&mut src, &config.camera_head)?,
            depth_head: DptHead::load(
                &mut src,
                "depth_head",
                &config.depth_head,
                config.patch_size,
            )?,
            point_head: DptHead::load(
                &mut src,
                "point_head",
                &config.point_head,
                config.patch_size,
            )?,
            cfg: config.clone(),
            budget: DEFAULT_ATTENTION_BUDGET,
        };
        let warnings = src
            .unused()
            .into_iter()
            .map(|k| format!("unused tensor `{k}` in the weights file"))
            .collect();
        Ok((model, warnings))
    }

    /// Largest attention score block, in bytes, that a forward pass may materialise.
    pub fn with_attention_budget(mut self, bytes: usize) -> Self {
        self.budget = bytes.max(1);
        self
    }

    pub fn config(&self) -> &VggtConfig {
        &self.cfg
    }

    /// Check `[N, 3, H, W]` with H, W multiples of the patch size; returns (N, H, W).
    fn check_images(&self, name: &str, x: &Tensor<4>) -> Result<(usize, usize, usize), VggtError> {
        let [n, c, h, w] = x.dims();
        if n == 0 || c != 3 {
            return Err(VggtError::BadInput {
                name: name.into(),
                expected: "[N >= 1, 3, H, W]".into(),
                found: vec![n, c, h, w],
            });
        }
        let p = self.cfg.patch_size;
        if h == 0 || w == 0 || h % p != 0 || w % p != 0 {
            return Err(VggtError::ImageSize {
                name: name.into(),
                height: h,
                width: w,
                patch: p,
            });
        }
        Ok((n, h, w))
    }

    /// Run VGGT on `images` `[S, 3, H, W]` with values in [0, 1].
    pub fn forward(&self, images: Tensor<4>) -> Result<VggtOutput, VggtError> {
        let (s, h, w) = self.check_images("images", &images)?;
        let keep = self.cfg.used_layers();
        let (agg, _) = self.aggregator.forward(images, None, &keep, self.budget);
        let last = self.layer(&agg.aggregated, &agg.layers, self.cfg.depth - 1);
        let e2 = last.dims()[3];
        let cam = last.narrow(2, 0, 1).reshape([1, s, e2]);
        let pose_enc_iters: Vec<Tensor<2>> = self
            .camera_head
            .forward(cam, self.budget)
            .into_iter()
            .map(|p| p.reshape([s, 9]))
            .collect();
        let final_pose = pose_enc_iters[pose_enc_iters.len() - 1].clone();
        let (extrinsic, intrinsic) = decode_pose(final_pose, h, w);
        let d = self.run_dpt(&self.depth_head, &agg.aggregated, &agg.layers, s, h, w);
        let p = self.run_dpt(&self.point_head, &agg.aggregated, &agg.layers, s, h, w);
        let AggOutput {
            patch_tokens,
            aggregated,
            layers,
        } = agg;
        Ok(VggtOutput {
            patch_tokens,
            aggregated,
            aggregated_layers: layers,
            pose_enc_iters,
            depth: d.0,
            depth_conf: d.1,
            world_points: p.0,
            world_points_conf: p.1,
            extrinsic,
            intrinsic,
        })
    }

    /// DINOv2 `x_norm_patchtokens` `[N, P, E]` of `images` `[N, 3, H, W]` in [0, 1], each image
    /// on its own (the retrieval features of the VGGT engine).
    pub fn patch_tokens(&self, images: Tensor<4>) -> Result<Tensor<3>, VggtError> {
        self.check_images("images", &images)?;
        Ok(self.aggregator.patch_tokens(images, self.budget))
    }

    /// Block `idx` from the kept aggregator outputs.
    fn layer(&self, agg: &[Tensor<4>], layers: &[usize], idx: usize) -> Tensor<4> {
        let pos = layers.iter().position(|&l| l == idx);
        // `keep` always contains the layers the heads and camera head read
        agg[pos.unwrap_or(0)].clone()
    }

    /// A DPT head over every frame of `agg` (`[B', S', T, 2E]`, frames flattened), one at a time.
    fn run_dpt(
        &self,
        head: &DptHead,
        agg: &[Tensor<4>],
        layers: &[usize],
        frames: usize,
        h: usize,
        w: usize,
    ) -> (Tensor<4>, Tensor<3>) {
        let ps = self.cfg.patch_start_idx();
        let idx = head.layers();
        let mut preds = Vec::with_capacity(frames);
        let mut confs = Vec::with_capacity(frames);
        for f in 0..frames {
            let tok = idx.map(|l| {
                let x = self.layer(agg, layers, l);
                let [b, s, t, c] = x.dims();
                x.reshape([b * s, t, c])
                    .narrow(0, f, 1)
                    .narrow(1, ps, t - ps)
            });
            let o = head.forward_frame(tok, h, w);
            preds.push(o.pred);
            confs.push(o.conf);
        }
        (Tensor::cat(preds, 0), Tensor::cat(confs, 0))
    }
}
