//! Stage 1: from the clip to camera poses and a coloured point cloud, behind one interface that
//! every engine implements ([`Engine`]) and the localizer consumes ([`Reconstruction`]).
//!
//! The classical engine ([`classical`]) needs no weights: ORB [`features`], verified pairwise
//! matches, incremental registration ([`incremental`]) with the [`solvers`] and [`bundle`]
//! adjustment, then plane-sweep densification ([`dense`]). The [`vggt`] engine runs the
//! user's VGGT weights.

pub mod accuracy;
pub mod bundle;
pub mod classical;
pub mod dense;
pub mod export;
pub mod features;
mod incremental;
pub mod pose;
pub mod solvers;
mod tracks;
pub mod undistort;
pub mod vggt;

pub use classical::{ClassicalEngine, ClassicalOptions};
pub use pose::{Intrinsics, Pose, Radial};
pub use vggt::VggtEngine;

use image::RgbImage;
use nalgebra::Vector3;

/// The clip handed to an engine: frames in flight order, each with a name for messages.
pub struct Clip {
    pub frames: Vec<RgbImage>,
    pub names: Vec<String>,
    /// The horizontal field of view of every frame, when known.
    pub hfov_deg: Option<f64>,
    /// The lens's radial distortion, when known (`Some(Radial::NONE)`: a pinhole); the classical
    /// engine estimates it when `None`.
    pub distortion: Option<Radial>,
}

/// One reconstructed frame.
#[derive(Debug, Clone)]
pub struct FrameReconstruction {
    /// Camera to local world (OpenCV camera axes); `None` when the frame was not registered.
    pub camera_to_world: Option<Pose>,
    pub intrinsics: Intrinsics,
    pub width: u32,
    pub height: u32,
    /// Why the frame is missing or doubtful, naming it.
    pub error: Option<String>,
    /// Depth along the optical axis (local units), row-major at `depth_scale` times fewer pixels;
    /// NaN where unknown. Empty when the engine has none.
    pub depth: Vec<f32>,
    pub depth_scale: u32,
}

/// A coloured 3-D point in the local world with a confidence in [0, 1].
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Point {
    pub xyz: Vector3<f64>,
    pub rgb: [u8; 3],
    pub confidence: f32,
    /// The frame it was measured in.
    pub frame: usize,
}

/// What every engine produces: one local frame, arbitrary scale (the localizer recovers it).
#[derive(Debug, Clone)]
pub struct Reconstruction {
    pub engine: &'static str,
    pub frames: Vec<FrameReconstruction>,
    /// Dense points (what the BEV is drawn from).
    pub points: Vec<Point>,
    /// Sparse triangulated points of the registration.
    pub sparse: Vec<Vector3<f64>>,
    /// Non-fatal problems, each naming what it concerns.
    pub warnings: Vec<String>,
    /// Per-stage wall-clock milliseconds.
    pub timings_ms: Vec<(&'static str, f64)>,
}

impl Reconstruction {
    /// Indexes of the registered frames.
    pub fn registered(&self) -> Vec<usize> {
        (0..self.frames.len())
            .filter(|&i| self.frames[i].camera_to_world.is_some())
            .collect()
    }
}

/// Why a clip could not be reconstructed at all.
#[derive(Debug, thiserror::Error)]
pub enum ReconstructError {
    #[error("the clip has {0} frame(s); at least 2 are needed")]
    TooFewFrames(usize),
    #[error("no pair of frames could start the reconstruction: {0}")]
    NoInitialPair(String),
    #[error("cancelled")]
    Cancelled,
    #[error("{0}")]
    Engine(String),
}

/// Progress: the stage's name and its completed share in [0, 1]; return `false` to cancel.
pub type Progress<'a> = dyn FnMut(&str, f64) -> bool + 'a;

/// A reconstruction engine. Async so that engines reading back from WebGPU can run in a browser.
pub trait Engine {
    fn name(&self) -> &'static str;
    fn reconstruct(
        &self,
        clip: &Clip,
        progress: &mut Progress<'_>,
    ) -> impl std::future::Future<Output = Result<Reconstruction, ReconstructError>>;
}

/// Either engine, chosen at run time.
pub enum AnyEngine {
    Classical(ClassicalEngine),
    Vggt(Box<VggtEngine>),
}

impl AnyEngine {
    pub fn name(&self) -> &'static str {
        match self {
            AnyEngine::Classical(e) => e.name(),
            AnyEngine::Vggt(e) => e.name(),
        }
    }

    pub async fn reconstruct(
        &self,
        clip: &Clip,
        progress: &mut Progress<'_>,
    ) -> Result<Reconstruction, ReconstructError> {
        match self {
            AnyEngine::Classical(e) => e.reconstruct(clip, progress).await,
            AnyEngine::Vggt(e) => e.reconstruct(clip, progress).await,
        }
    }
}
