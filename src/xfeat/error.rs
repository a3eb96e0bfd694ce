//! Errors of loading XFeat and running it.

use thiserror::Error;

use crate::vggt::VggtError;

/// Everything that can go wrong while loading XFeat or running it.
#[derive(Debug, Error)]
pub enum XfeatError {
    /// The weights file is unreadable, or a tensor is missing, mis-shaped or of another dtype
    /// (the inner error names the tensor).
    #[error("{model} weights `{file}`: {source}")]
    Weights {
        model: &'static str,
        file: String,
        #[source]
        source: VggtError,
    },
    /// The input tensor is not `[B, 1 or 3, H, W]` with `B >= 1`.
    #[error("XFeat input has shape {found:?}, expected {expected}")]
    BadInput {
        expected: &'static str,
        found: Vec<usize>,
    },
    /// The image is smaller than the network's coarsest stride (32 px) on some side.
    #[error(
        "image of {width}x{height} px is too small for XFeat: both sides must be at least 32 px"
    )]
    ImageTooSmall { width: usize, height: usize },
    /// The weights file could not be read.
    #[error("{model} weights `{path}` could not be read ({reason}); {hint}", hint = crate::xfeat::WEIGHTS_HINT)]
    Io {
        model: &'static str,
        path: String,
        reason: String,
    },
    /// A tensor could not be read back from the device.
    #[error("reading XFeat's outputs back from the device: {0}")]
    Readback(String),
}
