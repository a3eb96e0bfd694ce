//! Tensors in and out of safetensors files for `uavloc vggt`: `images` [S,3,H,W] in [0, 1] in,
//! the model's outputs (and the satellite-wise path's, with satellites) out, all f32.

use burn::tensor::{Device, Tensor, TensorData};
use safetensors::{Dtype, SafeTensors, tensor::TensorView};

use crate::vggt::{SatwiseOutput, Vggt, VggtError, VggtOutput};

/// Reads the f32 (or f16/bf16) tensor `name` of rank 4 from a safetensors file's bytes; `file`
/// names it in errors.
pub fn read_images(bytes: &[u8], file: &str, device: &Device) -> Result<Tensor<4>, VggtError> {
    let bad = |reason: String| VggtError::TensorData {
        name: format!("{file}: images"),
        reason,
    };
    let st = SafeTensors::deserialize(bytes)
        .map_err(|e| VggtError::CorruptFile(format!("{file}: {e}")))?;
    let v = st
        .tensor("images")
        .map_err(|_| bad("no tensor named `images` in the file".into()))?;
    let shape: [usize; 4] = v.shape().try_into().map_err(|_| VggtError::BadInput {
        name: format!("{file}: images"),
        expected: "[S, 3, H, W]".into(),
        found: v.shape().to_vec(),
    })?;
    let data = v.data();
    let values: Vec<f32> = match v.dtype() {
        Dtype::F32 => data
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect(),
        Dtype::F16 => data
            .chunks_exact(2)
            .map(|c| half::f16::from_le_bytes([c[0], c[1]]).to_f32())
            .collect(),
        other => return Err(bad(format!("dtype {other:?}; expected F32 or F16"))),
    };
    if let Some(x) = values.iter().find(|x| !(0.0..=1.0).contains(*x)) {
        return Err(bad(format!("value {x} is outside [0, 1]")));
    }
    Ok(Tensor::from_data(TensorData::new(values, shape), device))
}

/// A named output: shape and values.
pub type Named = (String, Vec<usize>, Vec<f32>);

fn named<const D: usize>(name: &str, t: Tensor<D>) -> Result<Named, VggtError> {
    let shape = t.dims().to_vec();
    let v = t
        .try_into_vec_as::<f32>()
        .map_err(|e| VggtError::TensorData {
            name: name.into(),
            reason: format!("{e:?}"),
        })?;
    Ok((name.into(), shape, v))
}

/// The outputs `uavloc vggt` writes, by the names of issue 6 (`depth` without its last axis).
pub fn outputs(o: VggtOutput) -> Result<Vec<Named>, VggtError> {
    let [s, h, w, _] = o.depth.dims();
    let pose = o
        .pose_enc_iters
        .last()
        .cloned()
        .ok_or_else(|| VggtError::Config("the camera head ran no iteration".into()))?;
    Ok(vec![
        named("pose_enc", pose)?,
        named("depth", o.depth.reshape([s, h, w]))?,
        named("depth_conf", o.depth_conf)?,
        named("world_points", o.world_points)?,
        named("world_points_conf", o.world_points_conf)?,
        named("extrinsic", o.extrinsic)?,
        named("intrinsic", o.intrinsic)?,
    ])
}

/// The satellite-wise outputs.
pub fn satwise_outputs(o: SatwiseOutput) -> Result<Vec<Named>, VggtError> {
    Ok(vec![
        named("sat_pose_enc", o.sat_pose_enc)?,
        named("sat_world_points", o.sat_world_points)?,
        named("sat_world_points_conf", o.sat_world_points_conf)?,
    ])
}

/// Serialises named f32 tensors as safetensors.
pub fn write(tensors: &[Named]) -> Result<Vec<u8>, VggtError> {
    let bytes: Vec<(String, Vec<usize>, Vec<u8>)> = tensors
        .iter()
        .map(|(n, s, v)| {
            (
                n.clone(),
                s.clone(),
                v.iter().flat_map(|x| x.to_le_bytes()).collect(),
            )
        })
        .collect();
    let views = bytes
        .iter()
        .map(|(n, s, b)| {
            TensorView::new(Dtype::F32, s.clone(), b)
                .map(|v| (n.clone(), v))
                .map_err(|e| VggtError::TensorData {
                    name: n.clone(),
                    reason: e.to_string(),
                })
        })
        .collect::<Result<Vec<_>, _>>()?;
    safetensors::serialize(views, None).map_err(|e| VggtError::CorruptFile(e.to_string()))
}

/// Runs the model on `images` (and the satellite-wise path on `satellites`) and returns every
/// output tensor.
pub fn run(
    model: &Vggt,
    images: Tensor<4>,
    satellites: Option<Tensor<4>>,
) -> Result<Vec<Named>, VggtError> {
    let mut out = outputs(model.forward(images.clone())?)?;
    if let Some(sat) = satellites {
        out.extend(satwise_outputs(model.forward_satwise(images, sat)?)?);
    }
    Ok(out)
}
