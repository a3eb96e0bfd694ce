//! The VGGT engine's evidence. Retrieval: DINOv2 patch tokens GeM-pooled (p = 3) over each tile
//! and over BEV crops of one tile's extent under every altitude hypothesis at four quarter
//! turns, compared by cosine. Validation of the top-K: the satellite-wise path predicts each
//! candidate's camera in the clip's world, whose view gives the geometric terms (reconstructed
//! points it sees; its centre's distance from the points' centroid along the ground), and the
//! cosine of its last-block tokens to the UAV frames' gives the feature term. The
//! reconstruction must be in the same model's world (frame 0's camera), as the VGGT engine's is.

use super::evidence::rank;
use super::{CandidateEvidence, Evidence, GalleryTile, Groundwork, LocalizeOptions};
use crate::reconstruct::Clip;
use crate::reconstruct::vggt::{VggtEngine, values};
use crate::retrieve::{GEM_P, gem_tensor};
use burn::tensor::Tensor;
use image::RgbImage;
use image::imageops::{FilterType, resize, rotate90, rotate180, rotate270};
use nalgebra::{Matrix3, Vector3};

/// Images per DINOv2 batch.
const BATCH: usize = 8;

/// The evidence of `engine` for `clip` (its reconstruction's ground and first BEV in `gw`)
/// against `tiles`.
pub async fn evidence(
    engine: &VggtEngine,
    clip: &Clip,
    gw: &Groundwork,
    tiles: &[GalleryTile],
    o: &LocalizeOptions,
) -> Result<Evidence, String> {
    let side = engine.square_side();
    let square = |img: &RgbImage| resize(img, side, side, FilterType::Triangle);
    let tile_in: Vec<RgbImage> = tiles.iter().map(|t| square(&t.image)).collect();
    let tile_desc = descriptors(engine, &tile_in).await?;
    let geo = tiles.first().ok_or("gallery: no tile")?.geo;
    let crops: Vec<RgbImage> = o
        .altitudes_m
        .iter()
        .flat_map(|&alt| {
            let c = square(&crop_centre(&gw.bev.rgb, gw.tile_side_px(&geo, alt)));
            [rotate90(&c), rotate180(&c), rotate270(&c), c]
        })
        .collect();
    let query = descriptors(engine, &crops).await?;
    let retrieval: Vec<f32> = tile_desc
        .iter()
        .map(|t| query.iter().map(|q| dot(q, t)).fold(-1.0, f32::max))
        .collect();
    let top: Vec<usize> = rank(&retrieval).iter().take(o.top_k).map(|r| r.0).collect();

    let (uav, _) = engine.clip_input(clip).map_err(|e| e.to_string())?;
    let sat = engine.tensor(&top.iter().map(|&i| tile_in[i].clone()).collect::<Vec<_>>());
    let cams = engine
        .model
        .satwise_cameras(uav, sat)
        .map_err(|e| e.to_string())?;
    let ps = engine.model.config().patch_start_idx();
    let [_, s, t, e2] = cams.uav_tokens.dims();
    let [k, _, ts, _] = cams.sat_tokens.dims();
    let uav_mean = cams
        .uav_tokens
        .narrow(2, ps, t - ps)
        .reshape([s * (t - ps), e2])
        .mean_dim(0);
    let sat_mean = cams
        .sat_tokens
        .narrow(2, ps, ts - ps)
        .reshape([k, ts - ps, e2])
        .mean_dim(1);
    let read = |t: Tensor<2>| async move { values(t).await.map_err(|e| e.to_string()) };
    let extr = read(cams.sat_extrinsic.reshape([k, 12])).await?;
    let intr = read(cams.sat_intrinsic.reshape([k, 9])).await?;
    let u = read(uav_mean.reshape([1, e2])).await?;
    let c = read(sat_mean.reshape([k, e2])).await?;
    let candidates = top
        .iter()
        .enumerate()
        .map(|(j, &tile)| {
            let (valid, distance) = view(
                gw,
                &extr[12 * j..12 * j + 12],
                &intr[9 * j..9 * j + 9],
                side,
            );
            CandidateEvidence {
                tile,
                valid,
                distance,
                similarity: f64::from(cosine(&u, &c[e2 * j..e2 * (j + 1)])),
            }
        })
        .collect();
    Ok(Evidence {
        retrieval,
        candidates,
    })
}

/// L2-normalised GeM of each image's DINOv2 patch tokens.
async fn descriptors(engine: &VggtEngine, images: &[RgbImage]) -> Result<Vec<Vec<f32>>, String> {
    let mut out = Vec::with_capacity(images.len());
    for chunk in images.chunks(BATCH) {
        let tokens = engine
            .model
            .patch_tokens(engine.tensor(chunk))
            .map_err(|e| e.to_string())?;
        let e = tokens.dims()[2];
        let gem: Tensor<2> = gem_tensor(tokens.swap_dims(1, 2), GEM_P);
        let v = values(gem).await.map_err(|e| e.to_string())?;
        out.extend(v.chunks(e).map(|d| {
            let norm = dot(d, d).sqrt().max(1e-12);
            d.iter().map(|x| x / norm).collect()
        }));
    }
    Ok(out)
}

/// What a candidate camera (camera-from-world rows `e`, intrinsics `k` for `side`² pixels)
/// sees of the BEV's points: those in front of it inside its image, and its centre's
/// distance from the points' centroid along the ground.
fn view(gw: &Groundwork, e: &[f32], k: &[f32], side: u32) -> (f64, f64) {
    let r = Matrix3::from_fn(|a, b| f64::from(e[4 * a + b]));
    let t = Vector3::new(f64::from(e[3]), f64::from(e[7]), f64::from(e[11]));
    let [fx, fy, cx, cy] = [k[0], k[4], k[2], k[5]].map(f64::from);
    let w = f64::from(side);
    let seen = gw
        .points
        .iter()
        .filter(|p| {
            let q = r * p.xyz + t;
            let (u, v) = (fx * q.x / q.z + cx, fy * q.y / q.z + cy);
            q.z > 0.0 && (0.0..w).contains(&u) && (0.0..w).contains(&v)
        })
        .count();
    let d = -r.transpose() * t - gw.centroid;
    let along = d - gw.plane.normal * gw.plane.normal.dot(&d);
    (seen as f64, along.norm())
}

/// The square of side `side_px` (BEV pixels) centred on the BEV, black outside it.
pub fn crop_centre(bev: &RgbImage, side_px: f64) -> RgbImage {
    let n = side_px.round().max(1.0) as u32;
    let (x0, y0) = (
        (i64::from(bev.width()) - i64::from(n)) / 2,
        (i64::from(bev.height()) - i64::from(n)) / 2,
    );
    let mut out = RgbImage::new(n, n);
    image::imageops::overlay(&mut out, bev, -x0, -y0);
    out
}

fn dot(a: &[f32], b: &[f32]) -> f32 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

fn cosine(a: &[f32], b: &[f32]) -> f32 {
    dot(a, b) / (dot(a, a).sqrt() * dot(b, b).sqrt()).max(1e-12)
}
