//! The VGGT engine: the clip resized to the model's width (a multiple of the patch size), one
//! forward pass, cameras from its extrinsics/intrinsics and the coloured points from its
//! point map, keeping each frame's most confident half. Read back asynchronously, so the same
//! code runs on WebGPU.

use super::undistort::undistort;
use super::{
    Clip, Engine, FrameReconstruction, Intrinsics, Point, Pose, Progress, ReconstructError,
    Reconstruction,
};
use crate::vggt::Vggt;
use burn::tensor::{Device, Tensor, TensorData};
use image::imageops::{FilterType, resize};
use nalgebra::{Matrix3, Vector3};

/// The most frames VGGT is run on: its global attention's cost and memory grow as their square.
pub const MAX_FRAMES: usize = 64;
/// The most elongated frame: the input width is the model's, so a 1×2000 frame would become a
/// 518×1 036 000 input.
pub const MAX_ASPECT: u32 = 4;

/// VGGT behind the engine interface.
pub struct VggtEngine {
    pub model: Vggt,
    pub device: Device,
    /// Share of each frame's pixels kept as points, the most confident first.
    pub keep: f64,
}

impl VggtEngine {
    pub fn new(model: Vggt, device: Device) -> Self {
        VggtEngine {
            model,
            device,
            keep: 0.5,
        }
    }

    /// The model's input size for frames of `w × h`: the config's image width, the height
    /// scaled to keep the aspect, both multiples of the patch size.
    fn input_size(&self, w: u32, h: u32) -> (u32, u32) {
        let c = self.model.config();
        let p = c.patch_size as u32;
        let width = (c.img_size as u32 / p).max(1) * p;
        let height =
            ((f64::from(h) * f64::from(width) / f64::from(w) / f64::from(p)).round() as u32).max(1)
                * p;
        (width, height)
    }

    /// The clip at the model's input size, as `[S, 3, H, W]` and as images; frames through a
    /// lens the clip gives (with its field of view) are undistorted first, since VGGT predicts
    /// pinhole cameras.
    pub fn clip_input(
        &self,
        clip: &Clip,
    ) -> Result<(Tensor<4>, Vec<image::RgbImage>), ReconstructError> {
        let s = clip.frames.len();
        if s < 2 {
            return Err(ReconstructError::TooFewFrames(s));
        }
        let (w0, h0) = clip.frames[0].dimensions();
        if let Some(k) = clip.frames.iter().position(|f| f.dimensions() != (w0, h0)) {
            return Err(engine_err(format!(
                "{} is {}×{} but the first frame is {w0}×{h0}; VGGT needs one size",
                clip.names[k],
                clip.frames[k].width(),
                clip.frames[k].height()
            )));
        }
        if s > MAX_FRAMES {
            return Err(engine_err(format!(
                "{s} frames; VGGT's global attention grows as the square of the frames: at most {MAX_FRAMES}"
            )));
        }
        if w0.max(h0) > MAX_ASPECT * w0.min(h0) {
            return Err(engine_err(format!(
                "frames of {w0}×{h0}: VGGT takes frames at most {MAX_ASPECT}:1 (the model's width is fixed, so a tall frame becomes a huge input)"
            )));
        }
        let (w, h) = self.input_size(w0, h0);
        let lens = match (clip.distortion, clip.hfov_deg) {
            (Some(radial), Some(hfov)) => Some(Intrinsics {
                radial,
                ..Intrinsics::from_hfov(w0, h0, hfov)
            }),
            _ => None,
        };
        let small: Vec<image::RgbImage> = clip
            .frames
            .iter()
            .map(|f| match &lens {
                Some(intr) => resize(&undistort(f, intr), w, h, FilterType::Triangle),
                None => resize(f, w, h, FilterType::Triangle),
            })
            .collect();
        Ok((self.tensor(&small), small))
    }

    /// Images of one size as `[N, 3, H, W]` in [0, 1] on the engine's device.
    pub fn tensor(&self, images: &[image::RgbImage]) -> Tensor<4> {
        let (w, h) = images.first().map_or((0, 0), |i| i.dimensions());
        let (wu, hu) = (w as usize, h as usize);
        let mut data = Vec::with_capacity(images.len() * 3 * wu * hu);
        for img in images {
            for c in 0..3 {
                data.extend(img.pixels().map(|p| f32::from(p.0[c]) / 255.0));
            }
        }
        Tensor::<4>::from_data(
            TensorData::new(data, [images.len(), 3, hu, wu]),
            &self.device,
        )
    }

    /// The side of square inputs (satellite tiles, BEV crops): the config's image size, a
    /// multiple of the patch size.
    pub fn square_side(&self) -> u32 {
        self.input_size(1, 1).0
    }
}

pub(crate) fn engine_err(e: impl std::fmt::Display) -> ReconstructError {
    ReconstructError::Engine(format!("VGGT: {e}"))
}

/// A tensor's values read back (asynchronously, as WebGPU needs).
pub(crate) async fn values<const D: usize>(t: Tensor<D>) -> Result<Vec<f32>, ReconstructError> {
    t.into_data_async()
        .await
        .map_err(|e| engine_err(format!("{e:?}")))?
        .try_into_vec::<f32>()
        .map_err(|e| engine_err(format!("{e:?}")))
}

impl Engine for VggtEngine {
    fn name(&self) -> &'static str {
        "vggt"
    }

    async fn reconstruct(
        &self,
        clip: &Clip,
        progress: &mut Progress<'_>,
    ) -> Result<Reconstruction, ReconstructError> {
        let (images, small) = self.clip_input(clip)?;
        let s = small.len();
        let (w, h) = small[0].dimensions();
        let (wu, hu) = (w as usize, h as usize);
        let (w0, h0) = clip.frames[0].dimensions();
        if !progress("VGGT forward", 0.1) {
            return Err(ReconstructError::Cancelled);
        }
        let t = web_time::Instant::now();
        let o = self.model.forward(images).map_err(engine_err)?;
        let extr = values(o.extrinsic).await?;
        let intr = values(o.intrinsic).await?;
        let pts = values(o.world_points).await?;
        let conf = values(o.world_points_conf).await?;
        let forward_ms = t.elapsed().as_secs_f64() * 1e3;
        progress("VGGT points", 0.9);
        // Intrinsics back at the clip's resolution.
        let sx = f64::from(w0) / f64::from(w);
        let frames = (0..s)
            .map(|i| {
                let e = &extr[12 * i..12 * i + 12];
                let r = Matrix3::from_fn(|a, b| f64::from(e[4 * a + b]));
                let t = Vector3::new(f64::from(e[3]), f64::from(e[7]), f64::from(e[11]));
                let k = &intr[9 * i..9 * i + 9];
                FrameReconstruction {
                    camera_to_world: Some(Pose { r, t }.inverse()),
                    intrinsics: Intrinsics::pinhole(
                        f64::from(k[0]) * sx,
                        f64::from(k[2]) * sx,
                        f64::from(k[5]) * sx,
                    ),
                    width: w0,
                    height: h0,
                    error: None,
                    depth: Vec::new(),
                    depth_scale: 1,
                }
            })
            .collect();
        let n = wu * hu;
        let mut points = Vec::new();
        for (i, img) in small.iter().enumerate() {
            let c = &conf[n * i..n * (i + 1)];
            let mut order: Vec<usize> = (0..n).filter(|&k| c[k].is_finite()).collect();
            order.sort_by(|&a, &b| c[b].total_cmp(&c[a]));
            order.truncate((self.keep * n as f64).ceil() as usize);
            let top = order.first().map_or(1.0, |&k| c[k]).max(1e-6);
            for k in order {
                let p = &pts[3 * (n * i + k)..3 * (n * i + k) + 3];
                if p.iter().all(|v| v.is_finite()) {
                    points.push(Point {
                        xyz: Vector3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2])),
                        rgb: img.get_pixel((k % wu) as u32, (k / wu) as u32).0,
                        confidence: (c[k] / top).clamp(0.0, 1.0),
                        frame: i,
                    });
                }
            }
        }
        progress("VGGT done", 1.0);
        Ok(Reconstruction {
            engine: "vggt",
            frames,
            points,
            sparse: Vec::new(),
            warnings: lens_warning(clip).into_iter().collect(),
            timings_ms: vec![("vggt forward", forward_ms)],
        })
    }
}

/// A clip's lens distortion that the engine could not remove: undistorting needs the focal
/// length, which only a field of view gives.
fn lens_warning(clip: &Clip) -> Option<String> {
    let lens = clip.distortion.filter(|r| !r.is_none());
    (lens.is_some() && clip.hfov_deg.is_none()).then(|| {
        "the VGGT engine ignored the lens's distortion: undistorting needs the camera's field of view (camera.hfov_deg or EXIF)".to_string()
    })
}
