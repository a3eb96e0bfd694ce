//! What the native (tests/vggt.rs) and browser (tests/web_vggt.rs) VGGT tests share: the
//! vggt-tiny fixture's reference tensors and the port's outputs that must match them (reading
//! them back is left to each: synchronous natively, asynchronous on WebGPU), and the synthetic
//! scene both run the VGGT engine on.
#![allow(dead_code)] // each test binary uses its own part

use burn::tensor::{Device, Tensor, TensorData};
use safetensors::{Dtype, SafeTensors, tensor::TensorView};
use uavloc::vggt::{SatwiseOutput, VggtOutput};

/// One output of the port, flattened, under the name of the reference tensor it must match.
pub struct Output {
    pub name: String,
    pub shape: Vec<usize>,
    pub values: Tensor<1>,
}

fn output<const D: usize>(name: String, t: Tensor<D>) -> Output {
    let shape = t.dims().to_vec();
    let n: usize = shape.iter().product();
    Output {
        name,
        shape,
        values: t.reshape([n]),
    }
}

/// Tokens (DINOv2 patch tokens, aggregated blocks) have a tolerance relative to their largest
/// value natively; the rest (heads, cameras) an absolute one.
pub fn is_token(name: &str) -> bool {
    name.contains("patch_tokens") || name.contains("aggregated")
}

pub fn f32s(view: &TensorView) -> Vec<f32> {
    assert_eq!(view.dtype(), Dtype::F32, "{:?}", view.shape());
    view.data()
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect()
}

/// A reference input tensor uploaded to `device`.
pub fn input<const D: usize>(st: &SafeTensors, name: &str, device: &Device) -> Tensor<D> {
    let v = st.tensor(name).expect(name);
    let shape: [usize; D] = v.shape().try_into().expect("rank");
    Tensor::from_data(TensorData::new(f32s(&v), shape), device)
}

/// Every output of a plain forward pass on case `case` (`square`, `wide`).
pub fn outputs(case: &str, out: VggtOutput) -> Vec<Output> {
    let n = |k: &str| format!("{case}.{k}");
    let mut v = vec![output(n("patch_tokens"), out.patch_tokens)];
    for (l, t) in out.aggregated_layers.iter().zip(out.aggregated) {
        v.push(output(n(&format!("aggregated.{l}")), t));
    }
    for (i, p) in out.pose_enc_iters.into_iter().enumerate() {
        v.push(output(n(&format!("pose_enc.{i}")), p));
    }
    v.extend([
        output(n("depth"), out.depth),
        output(n("depth_conf"), out.depth_conf),
        output(n("world_points"), out.world_points),
        output(n("world_points_conf"), out.world_points_conf),
        output(n("extrinsic"), out.extrinsic),
        output(n("intrinsic"), out.intrinsic),
    ]);
    v
}

/// Every output of the satellite-wise pass that `satwise.safetensors` holds.
pub fn satwise_outputs(out: SatwiseOutput) -> Vec<Output> {
    let mut v = Vec::new();
    let layers = out.aggregated_layers.iter();
    for ((l, u), s) in layers.zip(out.uav_aggregated).zip(out.sat_aggregated) {
        v.push(output(format!("satwise.uav_aggregated.{l}"), u));
        v.push(output(format!("satwise.sat_aggregated.{l}"), s));
    }
    v.extend([
        output("satwise.sat_pose_enc".into(), out.sat_pose_enc),
        output(
            "satwise.uav_pose_enc_with_sat".into(),
            out.uav_pose_enc_with_sat,
        ),
        output("satwise.sat_depth".into(), out.sat_depth),
        output("satwise.sat_depth_conf".into(), out.sat_depth_conf),
        output("satwise.sat_world_points".into(), out.sat_world_points),
        output(
            "satwise.sat_world_points_conf".into(),
            out.sat_world_points_conf,
        ),
    ]);
    v
}

/// The largest absolute error of `got` (an output of shape `shape`) against reference `name`,
/// and the reference's largest absolute value. Panics, naming the tensor, when the sizes differ
/// or a value is not finite.
pub fn error(st: &SafeTensors, name: &str, shape: &[usize], got: &[f32]) -> (f32, f32) {
    let want_view = st.tensor(name).expect(name);
    let want = f32s(&want_view);
    assert_eq!(
        got.len(),
        want.len(),
        "{name}: shape {shape:?} vs {:?}",
        want_view.shape()
    );
    assert!(
        got.iter().all(|v| v.is_finite()),
        "{name}: non-finite output"
    );
    let err = got
        .iter()
        .zip(&want)
        .map(|(a, b)| (a - b).abs())
        .fold(0f32, f32::max);
    let max_abs = want.iter().map(|v| v.abs()).fold(0f32, f32::max);
    (err, max_abs)
}

/// The group a tensor's figures are summarised under: its name without the block or
/// iteration index (`square.aggregated.3` -> `square.aggregated.*`).
pub fn group(name: &str) -> String {
    match name.rsplit_once('.') {
        Some((head, tail)) if tail.chars().all(|c| c.is_ascii_digit()) => format!("{head}.*"),
        _ => name.to_string(),
    }
}

/// The scene both end-to-end tests run the VGGT engine on: 4 frames of 640×480, one distractor.
pub fn scene_config() -> uavloc::synth::SynthConfig {
    uavloc::synth::SynthConfig {
        seed: 5,
        frames: 4,
        distractors: 1,
        xyz: false,
        ..Default::default()
    }
}

/// The points the engine keeps on that scene: frames run at 56×42, half of each frame's pixels.
pub const SCENE_POINTS: usize = 4 * 56 * 42 / 2;

/// How localizing that scene ends with the fixture's random weights.
pub const SCENE_OUTCOME: &str = "no plausible ground plane";
