//! Camera head (official `heads/camera_head.py::CameraHead`) and the absT_quaR_FoV decoding
//! (`utils/pose_enc.py::pose_encoding_to_extri_intri`, `utils/rotation.py::quat_to_mat`).

use burn::tensor::activation::{relu, silu};
use burn::tensor::{Tensor, TensorData};

use crate::vggt::config::{CameraHeadConfig, PoseAct};
use crate::vggt::error::VggtError;
use crate::vggt::layers::{Block, BlockSpec, LayerNorm, Linear, Mlp};
use crate::vggt::weights::WeightSource;

const TARGET_DIM: usize = 9;

pub struct CameraHead {
    token_norm: LayerNorm,
    trunk: Vec<Block>,
    trunk_norm: LayerNorm,
    empty_pose_tokens: Tensor<3>,
    embed_pose: Linear,
    pose_ln_modulation: Linear,
    adaln_norm: LayerNorm,
    pose_branch: Mlp,
    cfg: CameraHeadConfig,
}

impl CameraHead {
    pub fn load(src: &mut WeightSource, c: &CameraHeadConfig) -> Result<Self, VggtError> {
        let d = c.dim_in;
        let spec = BlockSpec {
            dim: d,
            heads: c.num_heads,
            mlp_ratio: c.mlp_ratio,
            qk_norm: false,
            eps: 1e-5,
        };
        let trunk = (0..c.trunk_depth)
            .map(|i| Block::load(src, &format!("camera_head.trunk.{i}"), &spec))
            .collect::<Result<Vec<_>, _>>()?;
        let device = src.device().clone();
        Ok(Self {
            token_norm: LayerNorm::load(src, "camera_head.token_norm", d, 1e-5)?,
            trunk,
            trunk_norm: LayerNorm::load(src, "camera_head.trunk_norm", d, 1e-5)?,
            empty_pose_tokens: src.tensor("camera_head.empty_pose_tokens", [1, 1, TARGET_DIM])?,
            embed_pose: Linear::load(src, "camera_head.embed_pose", TARGET_DIM, d, true)?,
            pose_ln_modulation: Linear::load(
                src,
                "camera_head.poseLN_modulation.1",
                d,
                3 * d,
                true,
            )?,
            adaln_norm: LayerNorm::affine_free(d, 1e-6, &device),
            pose_branch: Mlp::load(src, "camera_head.pose_branch", d, d / 2, TARGET_DIM)?,
            cfg: c.clone(),
        })
    }

    /// `camera_tokens` `[B, S, C]` (token 0 of the last aggregated block) -> the activated pose
    /// encoding `[B, S, 9]` of every refinement iteration.
    pub fn forward(&self, camera_tokens: Tensor<3>, budget: usize) -> Vec<Tensor<3>> {
        let [b, s, _] = camera_tokens.dims();
        let tokens = self.token_norm.forward(camera_tokens);
        let mut pred: Option<Tensor<3>> = None;
        let mut out = Vec::with_capacity(self.cfg.num_iterations);
        for _ in 0..self.cfg.num_iterations {
            // Iteration 0 embeds the learned empty pose; later ones the raw running prediction.
            let input = match &pred {
                None => self
                    .embed_pose
                    .forward(self.empty_pose_tokens.clone().repeat(&[b, s, 1])),
                Some(p) => self.embed_pose.forward(p.clone()),
            };
            let m = self.pose_ln_modulation.forward(silu(input)).chunk(3, 2);
            let (shift, scale, gate) = (m[0].clone(), m[1].clone(), m[2].clone());
            let normed = self.adaln_norm.forward(tokens.clone());
            let mut x = gate * (normed * (scale + 1.0) + shift) + tokens.clone();
            for blk in &self.trunk {
                x = blk.forward(x, None, budget);
            }
            let delta = self.pose_branch.forward(self.trunk_norm.forward(x));
            let p = match pred {
                None => delta,
                Some(p) => p + delta,
            };
            out.push(self.activate(p.clone()));
            pred = Some(p);
        }
        out
    }

    /// `activate_pose`: translation / quaternion / field of view activations.
    fn activate(&self, p: Tensor<3>) -> Tensor<3> {
        let c = &self.cfg;
        Tensor::cat(
            vec![
                pose_act(p.clone().narrow(2, 0, 3), c.trans_act),
                pose_act(p.clone().narrow(2, 3, 4), c.quat_act),
                pose_act(p.narrow(2, 7, 2), c.fl_act),
            ],
            2,
        )
    }
}

fn pose_act<const D: usize>(x: Tensor<D>, act: PoseAct) -> Tensor<D> {
    match act {
        PoseAct::Linear => x,
        PoseAct::InvLog => inverse_log(x),
        PoseAct::Exp => x.exp(),
        PoseAct::Relu => relu(x),
    }
}

/// `sign(y) * (exp(|y|) - 1)` with sign(0) = +1 (`head_act.py::inverse_log_transform`).
pub fn inverse_log<const D: usize>(y: Tensor<D>) -> Tensor<D> {
    let sign = y.clone().greater_equal_elem(0.0).float() * 2.0 - 1.0;
    (y.abs().exp() - 1.0) * sign
}

/// Decode `[N, 9]` absT_quaR_FoV encodings of `h x w` images into OpenCV camera-from-world
/// extrinsics `[N, 3, 4]` and intrinsics `[N, 3, 3]` (principal point at the image centre).
pub fn decode_pose(pose: Tensor<2>, h: usize, w: usize) -> (Tensor<3>, Tensor<3>) {
    let n = pose.dims()[0];
    let col = |i: usize| pose.clone().narrow(1, i, 1);
    let (t, i, j, k, r) = (pose.clone().narrow(1, 0, 3), col(3), col(4), col(5), col(6));
    let quat = pose.clone().narrow(1, 3, 4);
    let two_s = (quat.clone() * quat).sum_dim(1).recip() * 2.0;
    let m = |a: Tensor<2>| a * two_s.clone();
    let one = |a: Tensor<2>| m(a).neg() + 1.0;
    let p = |a: &Tensor<2>, b: &Tensor<2>| a.clone() * b.clone();
    let rot = Tensor::cat(
        vec![
            one(p(&j, &j) + p(&k, &k)),
            m(p(&i, &j) - p(&k, &r)),
            m(p(&i, &k) + p(&j, &r)),
            m(p(&i, &j) + p(&k, &r)),
            one(p(&i, &i) + p(&k, &k)),
            m(p(&j, &k) - p(&i, &r)),
            m(p(&i, &k) - p(&j, &r)),
            m(p(&j, &k) + p(&i, &r)),
            one(p(&i, &i) + p(&j, &j)),
        ],
        1,
    )
    .reshape([n, 3, 3]);
    let extrinsic = Tensor::cat(vec![rot, t.reshape([n, 3, 1])], 2);
    let (hf, wf) = (h as f64, w as f64);
    let fy = col(7).div_scalar(2.0).tan().recip() * (hf / 2.0);
    let fx = col(8).div_scalar(2.0).tan().recip() * (wf / 2.0);
    let device = pose.device();
    let konst =
        |v: f64| Tensor::<2>::from_data(TensorData::new(vec![v as f32; n], [n, 1]), &device);
    let intrinsic = Tensor::cat(
        vec![
            fx,
            konst(0.0),
            konst(wf / 2.0),
            konst(0.0),
            fy,
            konst(hf / 2.0),
            konst(0.0),
            konst(0.0),
            konst(1.0),
        ],
        1,
    )
    .reshape([n, 3, 3]);
    (extrinsic, intrinsic)
}
