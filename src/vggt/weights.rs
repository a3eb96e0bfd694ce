//! Tensor source read from bytes: safetensors, or a PyTorch `model.pt` (zip) state dict
//! (parsed by `torch_zip`).
//!
//! Tensors are converted to f32 on the CPU and uploaded one at a time as the model is built,
//! so the checkpoint is never duplicated on the device.

use std::collections::{HashMap, HashSet};

use burn::tensor::{Device, Tensor, TensorData};
use safetensors::{Dtype, SafeTensors};

use crate::vggt::error::VggtError;
use crate::vggt::torch_zip::{PtDtype, PtTensor, read_state_dict};

/// Keys of the official checkpoint that this port knows it does not use.
fn is_known_unused(name: &str) -> bool {
    // The track head is not ported; DINOv2's `mask_token` only matters for masked training.
    name.starts_with("track_head.") || name == "aggregator.patch_embed.mask_token"
}

enum Inner<'a> {
    Safe(SafeTensors<'a>),
    Torch(HashMap<String, PtTensor<'a>>),
    /// Any tensor asked for, uniform in ±0.03 from a hash of (seed, name, index).
    Random(u64),
}

/// A checkpoint opened from bytes, handing out f32 tensors by name.
pub struct WeightSource<'a> {
    inner: Inner<'a>,
    used: HashSet<String>,
    device: Device,
}

impl<'a> WeightSource<'a> {
    /// Detects the format: a zip (`PK\x03\x04`) is a PyTorch file, anything else must be safetensors.
    pub fn from_bytes(bytes: &'a [u8], device: &Device) -> Result<Self, VggtError> {
        let inner = if bytes.starts_with(b"PK\x03\x04") {
            let map = read_state_dict(bytes)
                .map_err(|e| VggtError::CorruptFile(format!("PyTorch file: {e}")))?;
            Inner::Torch(map)
        } else {
            if bytes.len() < 8 {
                return Err(VggtError::CorruptFile(format!(
                    "{} bytes is too short for a safetensors header",
                    bytes.len()
                )));
            }
            let st = SafeTensors::deserialize(bytes)
                .map_err(|e| VggtError::CorruptFile(format!("safetensors: {e}")))?;
            Inner::Safe(st)
        };
        Ok(Self {
            inner,
            used: HashSet::new(),
            device: device.clone(),
        })
    }

    /// A source of deterministic random weights of any name and shape (for benchmarks and
    /// memory tests on configs that have no checkpoint).
    pub fn random(seed: u64, device: &Device) -> Self {
        Self {
            inner: Inner::Random(seed),
            used: HashSet::new(),
            device: device.clone(),
        }
    }

    /// Device the tensors are uploaded to.
    pub fn device(&self) -> &Device {
        &self.device
    }

    /// Read a tensor as f32 on the CPU, checking its shape.
    pub fn read(&mut self, name: &str, expected: &[usize]) -> Result<Vec<f32>, VggtError> {
        let missing = || VggtError::MissingTensor { name: name.into() };
        let (shape, dtype, bytes): (Vec<usize>, &str, std::borrow::Cow<'_, [u8]>) =
            match &self.inner {
                Inner::Safe(st) => {
                    let view = st.tensor(name).map_err(|_| missing())?;
                    let dtype = match view.dtype() {
                        Dtype::F32 => "F32",
                        Dtype::F16 => "F16",
                        Dtype::BF16 => "BF16",
                        other => {
                            return Err(VggtError::UnsupportedDtype {
                                name: name.into(),
                                dtype: format!("{other:?}"),
                            });
                        }
                    };
                    (view.shape().to_vec(), dtype, view.data().into())
                }
                Inner::Random(seed) => return Ok(random_values(*seed, name, expected)),
                Inner::Torch(map) => {
                    let t = map.get(name).ok_or_else(missing)?;
                    let (dtype, width) = match &t.dtype {
                        PtDtype::F32 => ("F32", 4),
                        PtDtype::F16 => ("F16", 2),
                        PtDtype::BF16 => ("BF16", 2),
                        PtDtype::Other(other) => {
                            return Err(VggtError::UnsupportedDtype {
                                name: name.into(),
                                dtype: other.clone(),
                            });
                        }
                    };
                    if t.shape != expected {
                        return Err(VggtError::ShapeMismatch {
                            name: name.into(),
                            expected: expected.to_vec(),
                            found: t.shape.clone(),
                        });
                    }
                    let data = t.bytes(width).map_err(|reason| VggtError::TensorData {
                        name: name.into(),
                        reason,
                    })?;
                    (t.shape.clone(), dtype, data.into())
                }
            };
        if shape != expected {
            return Err(VggtError::ShapeMismatch {
                name: name.into(),
                expected: expected.to_vec(),
                found: shape,
            });
        }
        let n: usize = shape.iter().product();
        let width = if dtype == "F32" { 4 } else { 2 };
        if bytes.len() != n * width {
            return Err(VggtError::TensorData {
                name: name.into(),
                reason: format!("{} bytes for {n} {dtype} elements", bytes.len()),
            });
        }
        let out: Vec<f32> = match dtype {
            "F32" => bytes
                .chunks_exact(4)
                .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                .collect(),
            "F16" => bytes
                .chunks_exact(2)
                .map(|c| half::f16::from_le_bytes([c[0], c[1]]).to_f32())
                .collect(),
            _ => bytes
                .chunks_exact(2)
                .map(|c| half::bf16::from_le_bytes([c[0], c[1]]).to_f32())
                .collect(),
        };
        self.used.insert(name.to_string());
        Ok(out)
    }

    /// Read a tensor and upload it to the device.
    pub fn tensor<const D: usize>(
        &mut self,
        name: &str,
        shape: [usize; D],
    ) -> Result<Tensor<D>, VggtError> {
        let data = self.read(name, &shape)?;
        Ok(Tensor::from_data(
            TensorData::new(data, shape),
            &self.device,
        ))
    }

    /// Read a PyTorch Linear weight `[out, in]` and upload it transposed as `[in, out]`.
    pub fn linear_weight(
        &mut self,
        name: &str,
        d_in: usize,
        d_out: usize,
    ) -> Result<Tensor<2>, VggtError> {
        let w = self.read(name, &[d_out, d_in])?;
        let mut t = vec![0f32; w.len()];
        for o in 0..d_out {
            for i in 0..d_in {
                t[i * d_out + o] = w[o * d_in + i];
            }
        }
        Ok(Tensor::from_data(
            TensorData::new(t, [d_in, d_out]),
            &self.device,
        ))
    }

    /// Keys in the file that were never read, except the known-unused ones.
    pub fn unused(&self) -> Vec<String> {
        let names: Vec<String> = match &self.inner {
            Inner::Safe(st) => st.names().into_iter().map(String::from).collect(),
            Inner::Torch(map) => map.keys().cloned().collect(),
            Inner::Random(_) => Vec::new(),
        };
        let mut out: Vec<String> = names
            .into_iter()
            .filter(|n| !self.used.contains(n) && !is_known_unused(n))
            .collect();
        out.sort();
        out
    }
}

/// Uniform values in ±0.03, a function of (seed, name, index).
fn random_values(seed: u64, name: &str, shape: &[usize]) -> Vec<f32> {
    let key = name
        .bytes()
        .fold(seed ^ 0x9e37_79b9_7f4a_7c15, |h, b| mix(h ^ u64::from(b)));
    let n: usize = shape.iter().product();
    (0..n as u64)
        .map(|i| (mix(key ^ i) >> 40) as f32 / (1u64 << 24) as f32 * 0.06 - 0.03)
        .collect()
}

/// SplitMix64's finaliser.
fn mix(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}
