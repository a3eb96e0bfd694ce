//! What the native (tests/vggt.rs) and browser (tests/web_vggt.rs) VGGT tests share: the
//! vggt-tiny fixture's reference tensors and the port's outputs that must match them (reading
//! them back is left to each: synchronous natively, asynchronous on WebGPU), the synthetic
//! scene both run the VGGT engine on, and the case of the VGGT evidence.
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

/// A flat, randomly coloured ground seen by four oblique cameras: a reconstruction with a
/// ground plane, for the VGGT evidence (which does not need the VGGT engine's own points).
fn flat_ground() -> uavloc::reconstruct::Reconstruction {
    use nalgebra::{Matrix3, Vector3};
    use rand::{Rng, SeedableRng};
    use uavloc::reconstruct::{FrameReconstruction, Intrinsics, Point, Pose, Reconstruction};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    let points = (0..120u32 * 120)
        .map(|k| Point {
            xyz: Vector3::new(f64::from(k % 120) - 60.0, f64::from(k / 120) - 60.0, 0.0),
            rgb: [rng.random(), rng.random(), rng.random()],
            confidence: 1.0,
            frame: (k % 4) as usize,
        })
        .collect();
    // Camera axes (x right, y down, z forward) tilted 45° from nadir, 30 units up.
    let c = std::f64::consts::FRAC_1_SQRT_2;
    let r = Matrix3::new(1.0, 0.0, 0.0, 0.0, -c, c, 0.0, -c, -c);
    let frames = (0..4)
        .map(|i| FrameReconstruction {
            camera_to_world: Some(Pose {
                r,
                t: Vector3::new(5.0 * f64::from(i) - 8.0, -30.0, 30.0),
            }),
            intrinsics: Intrinsics::pinhole(50.0, 28.0, 28.0),
            width: 56,
            height: 56,
            error: None,
            depth: Vec::new(),
            depth_scale: 1,
        })
        .collect();
    Reconstruction {
        engine: "test",
        frames,
        points,
        sparse: Vec::new(),
        warnings: Vec::new(),
        timings_ms: Vec::new(),
    }
}

/// The VGGT evidence's case: a flat ground, its first BEV, five tiles of which `crop` is the
/// BEV's own centre crop at the third altitude hypothesis (the others noise), and four noise
/// frames as the clip.
pub struct EvidenceCase {
    pub rec: uavloc::reconstruct::Reconstruction,
    pub gw: uavloc::localize::Groundwork,
    pub tiles: Vec<uavloc::localize::GalleryTile>,
    pub clip: uavloc::reconstruct::Clip,
    pub crop: usize,
}

pub fn evidence_case(o: &uavloc::localize::LocalizeOptions) -> EvidenceCase {
    use uavloc::localize::{GalleryTile, absolute::TileGeo};
    let rec = flat_ground();
    let gw = uavloc::localize::groundwork(&rec, o).expect("a flat ground");
    let alt = o.altitudes_m[2];
    let side = 128;
    // Metres per pixel making a tile of `side` pixels exactly `side` BEV pixels at `alt`.
    let mpp = gw.cell * alt / gw.height;
    let noise = |seed: u32| {
        image::RgbImage::from_fn(side, side, |x, y| {
            let v = (x * 31 + y * 17 + seed * 101).wrapping_mul(2_654_435_761) >> 24;
            image::Rgb([v as u8, (v * 3) as u8, (255 - v) as u8])
        })
    };
    let crop: u32 = 3;
    let tiles = (0..5)
        .map(|k| GalleryTile {
            id: format!("t{k}"),
            image: if k == crop {
                uavloc::localize::vggt_evidence::crop_centre(&gw.bev.rgb, f64::from(side))
            } else {
                noise(k)
            },
            geo: TileGeo {
                center: uavloc::geo::LatLon {
                    lat: 60.0,
                    lon: 5.0 + 0.01 * f64::from(k),
                },
                meters_per_pixel: mpp,
                width: side,
                height: side,
            },
        })
        .collect::<Vec<_>>();
    assert!((gw.tile_side_px(&tiles[0].geo, alt) - f64::from(side)).abs() < 1e-6);
    let clip = uavloc::reconstruct::Clip {
        frames: (0..4).map(|k| noise(10 + k)).collect(),
        names: (0..4).map(|k| format!("f{k}.png")).collect(),
        hfov_deg: None,
        distortion: None,
    };
    EvidenceCase {
        rec,
        gw,
        tiles,
        clip,
        crop: crop as usize,
    }
}
