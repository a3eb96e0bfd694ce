//! Model sizes, deserialised strictly from the fixture's `config.json` schema.

use serde::Deserialize;

use crate::vggt::error::VggtError;

/// Attention type of one slot of `aa_order` (official `Aggregator.aa_order`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum AttnKind {
    Frame,
    Global,
}

/// Activation of a pose-encoding component (official `heads/head_act.py::base_pose_act`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PoseAct {
    Linear,
    InvLog,
    Exp,
    Relu,
}

/// Activation of the DPT prediction channels (official `activate_head`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum HeadAct {
    Exp,
    InvLog,
    Linear,
    Relu,
    Sigmoid,
    NormExp,
}

/// Activation of the DPT confidence channel.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ConfAct {
    Expp1,
    Expp0,
    Sigmoid,
}

/// DINOv2 ViT with registers used as the aggregator's patch embed.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PatchEmbedConfig {
    /// Only `"dinov2_reg"` is supported.
    pub kind: String,
    pub embed_dim: usize,
    pub depth: usize,
    pub num_heads: usize,
    pub mlp_ratio: f64,
    pub num_register_tokens: usize,
    pub interpolate_antialias: bool,
    pub interpolate_offset: f64,
    pub layer_norm_eps: f64,
}

/// Camera head (official `heads/camera_head.py::CameraHead`).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraHeadConfig {
    pub dim_in: usize,
    pub trunk_depth: usize,
    pub num_heads: usize,
    pub mlp_ratio: f64,
    pub num_iterations: usize,
    /// Only `"absT_quaR_FoV"` is supported.
    pub pose_encoding: String,
    pub trans_act: PoseAct,
    pub quat_act: PoseAct,
    pub fl_act: PoseAct,
}

/// DPT head (official `heads/dpt_head.py::DPTHead`).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DptConfig {
    pub dim_in: usize,
    pub output_dim: usize,
    pub activation: HeadAct,
    pub conf_activation: ConfAct,
    pub features: usize,
    pub out_channels: [usize; 4],
    pub intermediate_layer_idx: [usize; 4],
    pub pos_embed: bool,
}

/// Every size of a VGGT model.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VggtConfig {
    pub img_size: usize,
    pub patch_size: usize,
    pub embed_dim: usize,
    pub depth: usize,
    pub num_heads: usize,
    pub mlp_ratio: f64,
    pub num_register_tokens: usize,
    pub qk_norm: bool,
    /// RoPE base frequency; `<= 0` disables RoPE.
    pub rope_freq: f64,
    pub aa_order: Vec<AttnKind>,
    pub aa_block_size: usize,
    pub patch_embed: PatchEmbedConfig,
    pub camera_head: CameraHeadConfig,
    pub depth_head: DptConfig,
    pub point_head: DptConfig,
}

impl VggtConfig {
    /// Parse and validate a `config.json`.
    pub fn from_json(json: &str) -> Result<Self, VggtError> {
        let cfg: Self = serde_json::from_str(json).map_err(|e| VggtError::Config(e.to_string()))?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// The released VGGT-1B (`facebook/VGGT-1B`).
    pub fn vggt_1b() -> Self {
        let dpt = |output_dim, activation| DptConfig {
            dim_in: 2048,
            output_dim,
            activation,
            conf_activation: ConfAct::Expp1,
            features: 256,
            out_channels: [256, 512, 1024, 1024],
            intermediate_layer_idx: [4, 11, 17, 23],
            pos_embed: true,
        };
        Self {
            img_size: 518,
            patch_size: 14,
            embed_dim: 1024,
            depth: 24,
            num_heads: 16,
            mlp_ratio: 4.0,
            num_register_tokens: 4,
            qk_norm: true,
            rope_freq: 100.0,
            aa_order: vec![AttnKind::Frame, AttnKind::Global],
            aa_block_size: 1,
            patch_embed: PatchEmbedConfig {
                kind: "dinov2_reg".into(),
                embed_dim: 1024,
                depth: 24,
                num_heads: 16,
                mlp_ratio: 4.0,
                num_register_tokens: 4,
                interpolate_antialias: true,
                interpolate_offset: 0.0,
                layer_norm_eps: 1e-6,
            },
            camera_head: CameraHeadConfig {
                dim_in: 2048,
                trunk_depth: 4,
                num_heads: 16,
                mlp_ratio: 4.0,
                num_iterations: 4,
                pose_encoding: "absT_quaR_FoV".into(),
                trans_act: PoseAct::Linear,
                quat_act: PoseAct::Linear,
                fl_act: PoseAct::Relu,
            },
            depth_head: dpt(2, HeadAct::Exp),
            point_head: dpt(4, HeadAct::InvLog),
        }
    }

    /// Number of camera + register tokens in front of the patch tokens.
    pub fn patch_start_idx(&self) -> usize {
        1 + self.num_register_tokens
    }

    /// Check the cross-field constraints the official code asserts.
    pub fn validate(&self) -> Result<(), VggtError> {
        let err = |m: String| Err(VggtError::Config(m));
        let pe = &self.patch_embed;
        if pe.kind != "dinov2_reg" {
            return err(format!("patch_embed.kind `{}` is not supported", pe.kind));
        }
        if self.camera_head.pose_encoding != "absT_quaR_FoV" {
            return err(format!(
                "camera_head.pose_encoding `{}` is not supported",
                self.camera_head.pose_encoding
            ));
        }
        if self.patch_size == 0 || !self.img_size.is_multiple_of(self.patch_size) {
            return err("img_size must be a positive multiple of patch_size".into());
        }
        if pe.embed_dim != self.embed_dim {
            return err("patch_embed.embed_dim must equal embed_dim".into());
        }
        for (name, dim, heads) in [
            ("aggregator", self.embed_dim, self.num_heads),
            ("patch_embed", pe.embed_dim, pe.num_heads),
            (
                "camera_head",
                self.camera_head.dim_in,
                self.camera_head.num_heads,
            ),
        ] {
            if heads == 0 || dim % heads != 0 {
                return err(format!("{name}: dim {dim} not divisible by {heads} heads"));
            }
        }
        if self.rope_freq > 0.0 && !(self.embed_dim / self.num_heads).is_multiple_of(4) {
            return err("2D RoPE needs a head dim divisible by 4".into());
        }
        let frames = self
            .aa_order
            .iter()
            .filter(|k| **k == AttnKind::Frame)
            .count();
        let globals = self
            .aa_order
            .iter()
            .filter(|k| **k == AttnKind::Global)
            .count();
        if frames != 1 || globals != 1 {
            return err("aa_order must name `frame` and `global` once each".into());
        }
        if self.aa_block_size == 0 || !self.depth.is_multiple_of(self.aa_block_size) {
            return err("depth must be a multiple of aa_block_size".into());
        }
        for (name, h) in [
            ("depth_head", &self.depth_head),
            ("point_head", &self.point_head),
        ] {
            if h.dim_in != 2 * self.embed_dim {
                return err(format!("{name}.dim_in must be 2 * embed_dim"));
            }
            if h.output_dim < 2 {
                return err(format!("{name}.output_dim must be at least 2"));
            }
            if h.intermediate_layer_idx.iter().any(|&i| i >= self.depth) {
                return err(format!("{name}.intermediate_layer_idx out of range"));
            }
            if h.features < 2 || h.features % 2 != 0 {
                return err(format!("{name}.features must be even"));
            }
        }
        if self.camera_head.num_iterations == 0 {
            return err("camera_head.num_iterations must be at least 1".into());
        }
        if self.camera_head.dim_in != 2 * self.embed_dim {
            return err("camera_head.dim_in must be 2 * embed_dim".into());
        }
        Ok(())
    }

    /// Indices of the aggregator outputs that the heads read (sorted, unique).
    pub fn used_layers(&self) -> Vec<usize> {
        let mut v: Vec<usize> = self
            .depth_head
            .intermediate_layer_idx
            .iter()
            .chain(self.point_head.intermediate_layer_idx.iter())
            .copied()
            .chain(std::iter::once(self.depth - 1))
            .collect();
        v.sort_unstable();
        v.dedup();
        v
    }
}
