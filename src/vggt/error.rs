//! Error type shared by loading and inference.

use thiserror::Error;

/// Everything that can go wrong while loading VGGT or running it.
#[derive(Debug, Error)]
pub enum VggtError {
    /// `config.json` could not be parsed or is inconsistent.
    #[error("invalid VGGT config: {0}")]
    Config(String),
    /// The weights file is not a readable safetensors / PyTorch file.
    #[error("weights file is truncated or corrupt: {0}")]
    CorruptFile(String),
    /// A tensor the model needs is absent from the weights file.
    #[error("missing tensor `{name}` in the weights file")]
    MissingTensor { name: String },
    /// A tensor has a different shape than the config implies.
    #[error("tensor `{name}` has shape {found:?}, expected {expected:?}")]
    ShapeMismatch {
        name: String,
        expected: Vec<usize>,
        found: Vec<usize>,
    },
    /// A tensor is stored in a dtype other than f32 / f16 / bf16.
    #[error("tensor `{name}` has unsupported dtype {dtype} (expected F32, F16 or BF16)")]
    UnsupportedDtype { name: String, dtype: String },
    /// A tensor's bytes could not be read.
    #[error("tensor `{name}` could not be read: {reason}")]
    TensorData { name: String, reason: String },
    /// An input tensor has the wrong rank/shape.
    #[error("input `{name}` has shape {found:?}, expected {expected}")]
    BadInput {
        name: String,
        expected: String,
        found: Vec<usize>,
    },
    /// The image height/width is not a multiple of the patch size.
    #[error("image size {height}x{width} of `{name}` is not a multiple of the patch size {patch}")]
    ImageSize {
        name: String,
        height: usize,
        width: usize,
        patch: usize,
    },
}
