//! DPT head for depth and points (official `heads/dpt_head.py::DPTHead`), run one frame at a time.

use burn::tensor::activation::{relu, sigmoid};
use burn::tensor::module::{conv_transpose2d, conv2d, interpolate};
use burn::tensor::ops::{ConvOptions, ConvTransposeOptions, InterpolateMode, InterpolateOptions};
use burn::tensor::{Device, Tensor, TensorData};

use crate::vggt::camera_head::inverse_log;
use crate::vggt::config::{ConfAct, DptConfig, HeadAct};
use crate::vggt::error::VggtError;
use crate::vggt::layers::LayerNorm;
use crate::vggt::weights::WeightSource;

/// `nn.Conv2d` (square kernel, symmetric padding).
struct Conv {
    w: Tensor<4>,
    b: Option<Tensor<1>>,
    stride: usize,
    pad: usize,
}

impl Conv {
    #[allow(clippy::too_many_arguments)]
    fn load(
        src: &mut WeightSource,
        prefix: &str,
        cin: usize,
        cout: usize,
        k: usize,
        stride: usize,
        pad: usize,
        bias: bool,
    ) -> Result<Self, VggtError> {
        Ok(Self {
            w: src.tensor(&format!("{prefix}.weight"), [cout, cin, k, k])?,
            b: if bias {
                Some(src.tensor(&format!("{prefix}.bias"), [cout])?)
            } else {
                None
            },
            stride,
            pad,
        })
    }

    fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let opt = ConvOptions::new([self.stride; 2], [self.pad; 2], [1, 1], 1);
        conv2d(x, self.w.clone(), self.b.clone(), opt)
    }
}

/// `nn.ConvTranspose2d` with kernel == stride, weight `[in, out, k, k]`.
struct ConvT {
    w: Tensor<4>,
    b: Tensor<1>,
    stride: usize,
}

impl ConvT {
    fn load(src: &mut WeightSource, prefix: &str, c: usize, k: usize) -> Result<Self, VggtError> {
        Ok(Self {
            w: src.tensor(&format!("{prefix}.weight"), [c, c, k, k])?,
            b: src.tensor(&format!("{prefix}.bias"), [c])?,
            stride: k,
        })
    }

    fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let opt = ConvTransposeOptions::new([self.stride; 2], [0, 0], [0, 0], [1, 1], 1);
        conv_transpose2d(x, self.w.clone(), Some(self.b.clone()), opt)
    }
}

enum Resize {
    Up(ConvT),
    Identity,
    Down(Conv),
}

/// `ResidualConvUnit`. Its activation is `nn.ReLU(inplace=True)`, which overwrites the input,
/// so the skip adds relu(x), not x: conv2(relu(conv1(relu(x)))) + relu(x).
struct Rcu {
    conv1: Conv,
    conv2: Conv,
}

impl Rcu {
    fn load(src: &mut WeightSource, prefix: &str, f: usize) -> Result<Self, VggtError> {
        Ok(Self {
            conv1: Conv::load(src, &format!("{prefix}.conv1"), f, f, 3, 1, 1, true)?,
            conv2: Conv::load(src, &format!("{prefix}.conv2"), f, f, 3, 1, 1, true)?,
        })
    }

    fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let x = relu(x);
        self.conv2.forward(relu(self.conv1.forward(x.clone()))) + x
    }
}

/// `FeatureFusionBlock` (align_corners=True bilinear resize, then 1x1 out_conv).
struct Fusion {
    rcu1: Option<Rcu>,
    rcu2: Rcu,
    out_conv: Conv,
}

impl Fusion {
    fn load(
        src: &mut WeightSource,
        prefix: &str,
        f: usize,
        residual: bool,
    ) -> Result<Self, VggtError> {
        Ok(Self {
            rcu1: if residual {
                Some(Rcu::load(src, &format!("{prefix}.resConfUnit1"), f)?)
            } else {
                None
            },
            rcu2: Rcu::load(src, &format!("{prefix}.resConfUnit2"), f)?,
            out_conv: Conv::load(src, &format!("{prefix}.out_conv"), f, f, 1, 1, 0, true)?,
        })
    }

    fn forward(
        &self,
        x: Tensor<4>,
        skip: Option<Tensor<4>>,
        size: Option<[usize; 2]>,
    ) -> Tensor<4> {
        let mut out = x;
        if let (Some(rcu), Some(s)) = (&self.rcu1, skip) {
            out = out + rcu.forward(s);
        }
        let out = self.rcu2.forward(out);
        let [_, _, h, w] = out.dims();
        let out = bilinear(out, size.unwrap_or([2 * h, 2 * w]));
        self.out_conv.forward(out)
    }
}

fn bilinear(x: Tensor<4>, size: [usize; 2]) -> Tensor<4> {
    let opt = InterpolateOptions::new(InterpolateMode::Bilinear)
        .with_align_corners(true)
        .with_output_size(size);
    interpolate(x, opt)
}

pub struct DptHead {
    norm: LayerNorm,
    projects: Vec<Conv>,
    resize: Vec<Resize>,
    layer_rn: Vec<Conv>,
    /// refinenet1..refinenet4
    refine: Vec<Fusion>,
    output_conv1: Conv,
    output_conv2_0: Conv,
    output_conv2_2: Conv,
    cfg: DptConfig,
    patch: usize,
}

/// Predictions of one head for a set of frames.
pub struct DptOutput {
    /// `[N, H, W, output_dim - 1]`
    pub pred: Tensor<4>,
    /// `[N, H, W]`
    pub conf: Tensor<3>,
}

impl DptHead {
    pub fn load(
        src: &mut WeightSource,
        prefix: &str,
        c: &DptConfig,
        patch: usize,
    ) -> Result<Self, VggtError> {
        let oc = c.out_channels;
        let f = c.features;
        let projects = (0..4)
            .map(|i| {
                Conv::load(
                    src,
                    &format!("{prefix}.projects.{i}"),
                    c.dim_in,
                    oc[i],
                    1,
                    1,
                    0,
                    true,
                )
            })
            .collect::<Result<Vec<_>, _>>()?;
        let resize = vec![
            Resize::Up(ConvT::load(
                src,
                &format!("{prefix}.resize_layers.0"),
                oc[0],
                4,
            )?),
            Resize::Up(ConvT::load(
                src,
                &format!("{prefix}.resize_layers.1"),
                oc[1],
                2,
            )?),
            Resize::Identity,
            Resize::Down(Conv::load(
                src,
                &format!("{prefix}.resize_layers.3"),
                oc[3],
                oc[3],
                3,
                2,
                1,
                true,
            )?),
        ];
        let layer_rn = (0..4)
            .map(|i| {
                let name = format!("{prefix}.scratch.layer{}_rn", i + 1);
                Conv::load(src, &name, oc[i], f, 3, 1, 1, false)
            })
            .collect::<Result<Vec<_>, _>>()?;
        let refine = (0..4)
            .map(|i| {
                Fusion::load(
                    src,
                    &format!("{prefix}.scratch.refinenet{}", i + 1),
                    f,
                    i < 3,
                )
            })
            .collect::<Result<Vec<_>, _>>()?;
        let s = format!("{prefix}.scratch");
        Ok(Self {
            norm: LayerNorm::load(src, &format!("{prefix}.norm"), c.dim_in, 1e-5)?,
            projects,
            resize,
            layer_rn,
            refine,
            output_conv1: Conv::load(src, &format!("{s}.output_conv1"), f, f / 2, 3, 1, 1, true)?,
            output_conv2_0: Conv::load(
                src,
                &format!("{s}.output_conv2.0"),
                f / 2,
                32,
                3,
                1,
                1,
                true,
            )?,
            output_conv2_2: Conv::load(
                src,
                &format!("{s}.output_conv2.2"),
                32,
                c.output_dim,
                1,
                1,
                0,
                true,
            )?,
            cfg: c.clone(),
            patch,
        })
    }

    /// Layer indices this head reads.
    pub fn layers(&self) -> [usize; 4] {
        self.cfg.intermediate_layer_idx
    }

    /// `tokens[i]`: patch tokens `[1, P, dim_in]` of one frame from layer `layers()[i]`.
    pub fn forward_frame(&self, tokens: [Tensor<3>; 4], h: usize, w: usize) -> DptOutput {
        let (hp, wp) = (h / self.patch, w / self.patch);
        let device = tokens[0].device();
        let mut feats = Vec::with_capacity(4);
        for (i, x) in tokens.into_iter().enumerate() {
            let c = x.dims()[2];
            let x = self.norm.forward(x).swap_dims(1, 2).reshape([1, c, hp, wp]);
            let mut x = self.projects[i].forward(x);
            if self.cfg.pos_embed {
                x = add_pos_embed(x, w, h, &device);
            }
            let x = match &self.resize[i] {
                Resize::Up(t) => t.forward(x),
                Resize::Identity => x,
                Resize::Down(c) => c.forward(x),
            };
            feats.push(self.layer_rn[i].forward(x));
        }
        let size = |t: &Tensor<4>| {
            let d = t.dims();
            [d[2], d[3]]
        };
        let out = self.refine[3].forward(feats[3].clone(), None, Some(size(&feats[2])));
        let out = self.refine[2].forward(out, Some(feats[2].clone()), Some(size(&feats[1])));
        let out = self.refine[1].forward(out, Some(feats[1].clone()), Some(size(&feats[0])));
        let out = self.refine[0].forward(out, Some(feats[0].clone()), None);
        let out = self.output_conv1.forward(out);
        let mut out = bilinear(out, [hp * self.patch, wp * self.patch]);
        if self.cfg.pos_embed {
            out = add_pos_embed(out, w, h, &device);
        }
        let out = self
            .output_conv2_2
            .forward(relu(self.output_conv2_0.forward(out)));
        self.activate(out)
    }

    /// `activate_head`: channels last, the last channel is the confidence.
    fn activate(&self, out: Tensor<4>) -> DptOutput {
        let [n, c, h, w] = out.dims();
        let fmap = out.permute([0, 2, 3, 1]);
        let xyz = fmap.clone().narrow(3, 0, c - 1);
        let conf = fmap.narrow(3, c - 1, 1).reshape([n, h, w]);
        let pred = match self.cfg.activation {
            HeadAct::Exp => xyz.exp(),
            HeadAct::InvLog => inverse_log(xyz),
            HeadAct::Linear => xyz,
            HeadAct::Relu => relu(xyz),
            HeadAct::Sigmoid => sigmoid(xyz),
            HeadAct::NormExp => {
                let d = xyz.clone().square().sum_dim(3).sqrt().clamp_min(1e-8);
                (xyz / d.clone()) * (d.exp() - 1.0)
            }
        };
        let conf = match self.cfg.conf_activation {
            ConfAct::Expp1 => conf.exp() + 1.0,
            ConfAct::Expp0 => conf.exp(),
            ConfAct::Sigmoid => sigmoid(conf),
        };
        DptOutput { pred, conf }
    }
}

/// `_apply_pos_embed`: x + 0.1 * sin/cos embedding of a normalised UV grid, built on the CPU
/// in f64 (`create_uv_grid` + `position_grid_to_embed`, omega_0 = 100) and uploaded.
fn add_pos_embed(x: Tensor<4>, w_img: usize, h_img: usize, device: &Device) -> Tensor<4> {
    let [_, c, ph, pw] = x.dims();
    let aspect = w_img as f64 / h_img as f64;
    let diag = (aspect * aspect + 1.0).sqrt();
    let (span_x, span_y) = (aspect / diag, 1.0 / diag);
    let lin = |span: f64, n: usize| -> Vec<f64> {
        let lo = -span * (n as f64 - 1.0) / n as f64;
        let hi = span * (n as f64 - 1.0) / n as f64;
        (0..n)
            .map(|i| {
                if n == 1 {
                    lo
                } else {
                    lo + (hi - lo) * i as f64 / (n as f64 - 1.0)
                }
            })
            .collect()
    };
    let (xs, ys) = (lin(span_x, pw), lin(span_y, ph));
    let half = c / 2; // channels per coordinate
    let quarter = half / 2;
    let omega: Vec<f64> = (0..quarter)
        .map(|k| 1.0 / 100f64.powf(k as f64 / quarter as f64))
        .collect();
    // [C, ph, pw]: first half embeds x, second half y; each half is [sin | cos].
    let mut emb = vec![0f32; c * ph * pw];
    for (yi, &y) in ys.iter().enumerate() {
        for (xi, &xv) in xs.iter().enumerate() {
            for (axis, p) in [xv, y].into_iter().enumerate() {
                for (k, om) in omega.iter().enumerate() {
                    let a = p * om;
                    let base = axis * half;
                    emb[((base + k) * ph + yi) * pw + xi] = (a.sin() * 0.1) as f32;
                    emb[((base + quarter + k) * ph + yi) * pw + xi] = (a.cos() * 0.1) as f32;
                }
            }
        }
    }
    x + Tensor::<4>::from_data(TensorData::new(emb, [1, c, ph, pw]), device)
}
