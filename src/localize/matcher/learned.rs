//! The learned cross-view matcher: XFeat keypoints and descriptors ([`crate::xfeat`]) of the BEV
//! and of a tile at the same ground resolution, matched by mutual nearest neighbours, and the
//! similarity most matches agree on ([`super::keypoints`]). XFeat is not rotation-invariant and
//! the BEV's heading is unknown, so the BEV is described at [`HEADINGS`] turns and each turn's
//! keypoints are mapped back into the BEV's own pixels; the turn whose matches agree most wins.
//! Keypoints on or near unobserved BEV pixels are dropped (the edge of a hole is not a detail of
//! the ground).

use super::Raster;
use super::keypoints::{Fit, RansacParams, mutual_nearest, ransac_similarity};
use crate::par::Pixels;
use crate::xfeat::{DetectOptions, Features, XFeat, image_tensor};
use image::{Rgb, RgbImage};
use serde::{Deserialize, Serialize};
use std::borrow::Cow;
use std::collections::BTreeSet;
use std::sync::{Mutex, OnceLock};

/// BEV turns described (every 45°: XFeat's descriptors tolerate about ±20° of rotation).
pub const HEADINGS: usize = 8;
/// Keypoints kept per image.
const TOP_K: usize = 1024;
/// A BEV keypoint needs every pixel this close to be observed.
const CLEAR_PX: i64 = 4;
/// Cosine similarity below which a mutual nearest neighbour is no match.
const MIN_SIM: f32 = 0.5;
/// RANSAC: inlier tolerance (tile pixels at the matcher's resolution) and samples.
const TOL_PX: f64 = 3.0;
const ITERATIONS: usize = 2000;

/// Where XFeat runs in the page's pool workers: on WebGPU when asked, or with `Auto` when the
/// adapter is a hardware GPU (on a software one, such as the CI's SwiftShader, burn's CPU backend
/// is 15–40× faster); on the CPU when asked. Natively, and in the page's pipeline worker (whose
/// reads must be synchronous), it is always the CPU backend.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum XfeatDevice {
    #[default]
    Auto,
    WebGpu,
    Cpu,
}

impl std::str::FromStr for XfeatDevice {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "auto" => Ok(Self::Auto),
            "webgpu" => Ok(Self::WebGpu),
            "cpu" => Ok(Self::Cpu),
            other => Err(format!("{other:?} is not auto|webgpu|cpu")),
        }
    }
}

/// The learned matcher: XFeat's weights and the device asked for, which travel to the page's
/// pool (it is a stage of [`crate::par::jobs`]: an image in, its features out), the network
/// built from them where it runs, and the devices it ran on.
#[derive(Serialize, Deserialize)]
pub struct Learned {
    #[serde(with = "serde_bytes")]
    weights: Vec<u8>,
    device: XfeatDevice,
    #[serde(skip)]
    net: OnceLock<Result<Network, String>>,
    #[serde(skip)]
    ran_on: Mutex<BTreeSet<String>>,
}

/// XFeat built on a device, and a description of that device for the notes.
struct Network {
    xfeat: XFeat,
    on: String,
}

impl std::fmt::Debug for Learned {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Learned(XFeat, {:?})", self.device)
    }
}

/// A placement found by matching: the fit and how many matches it was chosen among.
#[derive(Debug, Clone)]
pub struct Matched {
    pub fit: Fit,
    pub matches: usize,
}

impl Learned {
    /// The matcher from the bytes of `xfeat.pt` (`file` names it in errors), built on the CPU
    /// here at once, so that a bad file is named before a run.
    pub fn from_bytes(weights: Vec<u8>, file: &str, device: XfeatDevice) -> Result<Self, String> {
        let (xfeat, _) =
            XFeat::from_bytes(&weights, file, &crate::gpu::cpu()).map_err(|e| e.to_string())?;
        let on = cpu_here(device).to_string();
        Ok(Self {
            weights,
            device,
            net: OnceLock::from(Ok(Network { xfeat, on })),
            ran_on: Mutex::default(),
        })
    }

    /// [`Learned::from_bytes`] of the file at `path`.
    #[cfg(not(target_arch = "wasm32"))]
    pub fn load(path: &std::path::Path) -> Result<Self, String> {
        let bytes = crate::xfeat::weights::read(path, "XFeat").map_err(|e| e.to_string())?;
        Self::from_bytes(bytes, &path.display().to_string(), XfeatDevice::Cpu)
    }

    /// The devices XFeat ran on so far (in the page: the pool's, or this worker's CPU).
    pub fn ran_on(&self) -> Vec<String> {
        self.ran_on
            .lock()
            .expect("not poisoned")
            .iter()
            .cloned()
            .collect()
    }

    /// Keypoints of each image, in its pixels (in the page's pool where it has one).
    fn detect(&self, images: Vec<RgbImage>) -> Vec<Result<Features, String>> {
        let jobs: Vec<Pixels<'static>> =
            images.into_iter().map(|i| Pixels(Cow::Owned(i))).collect();
        let out = crate::par::jobs(self, &jobs);
        let mut ran_on = self.ran_on.lock().expect("not poisoned");
        out.into_iter()
            .map(|r| {
                r.map(|(f, on)| {
                    ran_on.insert(on);
                    f
                })
            })
            .collect()
    }

    /// Keypoints of an image (a tile), in its pixels.
    pub fn features(&self, img: &RgbImage) -> Result<Features, String> {
        let mut f = self.detect(vec![img.clone()]);
        f.pop().unwrap_or_else(|| Err("no answer".into()))
    }

    /// Keypoints of the BEV at each of the [`HEADINGS`] turns, in the BEV's own pixels, only
    /// where the ground was observed all around.
    pub fn bev_features(&self, bev: &Raster) -> Result<Vec<Features>, String> {
        let (images, backs): (Vec<_>, Vec<_>) = (0..HEADINGS)
            .map(|k| turned(bev, std::f64::consts::TAU * k as f64 / HEADINGS as f64))
            .unzip();
        self.detect(images)
            .into_iter()
            .zip(backs)
            .map(|(f, back)| Ok(keep_observed(f?, bev, back)))
            .collect()
    }

    /// The network on the CPU, built on first use where the matcher travelled.
    fn cpu_net(&self) -> &Result<Network, String> {
        self.net
            .get_or_init(|| self.build(&crate::gpu::cpu(), cpu_here(self.device).into()))
    }

    fn build(&self, device: &burn::tensor::Device, on: String) -> Result<Network, String> {
        let (xfeat, _) =
            XFeat::from_bytes(&self.weights, "xfeat.pt", device).map_err(|e| e.to_string())?;
        Ok(Network { xfeat, on })
    }

    /// The network on the device [`XfeatDevice`] chooses, built on first use (a pool worker's).
    async fn net_async(&self) -> &Result<Network, String> {
        if self.net.get().is_none() {
            let (device, on) = choose(self.device).await;
            let _ = self.net.set(self.build(&device, on));
        }
        self.net.get().expect("just set")
    }
}

/// What runs XFeat where a read must be synchronous.
fn cpu_here(device: XfeatDevice) -> &'static str {
    match device {
        _ if cfg!(not(target_arch = "wasm32")) => "the CPU",
        XfeatDevice::Cpu => "the CPU (as chosen)",
        _ => {
            "the CPU of the pipeline's worker (only the pool's workers can wait for WebGPU, and this run has none)"
        }
    }
}

/// The device `device` names in this (pool) worker, and its description.
async fn choose(device: XfeatDevice) -> (burn::tensor::Device, String) {
    let cpu = crate::gpu::cpu();
    if device == XfeatDevice::Cpu || cfg!(not(target_arch = "wasm32")) {
        return (cpu, cpu_here(device).into());
    }
    match crate::gpu::wgpu_async().await {
        Ok(w) if device == XfeatDevice::WebGpu || !w.software => {
            (w.device, format!("WebGPU ({})", w.adapter))
        }
        Ok(w) => (
            cpu,
            format!(
                "the CPU: the WebGPU adapter is a software one ({}), on which the CPU backend is faster",
                w.adapter
            ),
        ),
        Err(e) => (cpu, format!("the CPU: no WebGPU adapter ({e})")),
    }
}

fn detect_options() -> DetectOptions {
    DetectOptions {
        top_k: TOP_K,
        ..DetectOptions::default()
    }
}

impl crate::par::Jobs for Learned {
    const STAGE: &'static str = "xfeat";
    type Job = Pixels<'static>;
    type Out = Result<(Features, String), String>;
    fn run(&self, img: &Pixels<'static>) -> Self::Out {
        let n = self.cpu_net().as_ref()?;
        let t = image_tensor(&img.0, n.xfeat.device());
        let f = n.xfeat.detect_and_compute(t, &detect_options());
        Ok((first(f)?, n.on.clone()))
    }
    async fn run_async(&self, img: &Pixels<'static>) -> Self::Out {
        let n = self.net_async().await.as_ref()?;
        let t = image_tensor(&img.0, n.xfeat.device());
        let f = n.xfeat.detect_and_compute_async(t, &detect_options()).await;
        Ok((first(f)?, n.on.clone()))
    }
    fn pooled_alone(&self) -> bool {
        self.device != XfeatDevice::Cpu
    }
}

fn first(f: Result<Vec<Features>, crate::xfeat::XfeatError>) -> Result<Features, String> {
    Ok(f.map_err(|e| e.to_string())?.pop().unwrap_or_default())
}

/// The best placement of the BEV in the tile: over every turn's matches, the RANSAC fit with the
/// most inliers. `scale_range` bounds tile pixels per BEV pixel.
pub fn place(bev: &[Features], tile: &Features, scale_range: (f64, f64)) -> Option<Matched> {
    bev.iter()
        .enumerate()
        .filter_map(|(k, f)| {
            let m = mutual_nearest(f, tile, MIN_SIM);
            let src: Vec<[f64; 2]> = m.iter().map(|x| to64(f.keypoints[x.0])).collect();
            let dst: Vec<[f64; 2]> = m.iter().map(|x| to64(tile.keypoints[x.1])).collect();
            let params = RansacParams {
                tol_px: TOL_PX,
                iterations: ITERATIONS,
                scale_range,
                seed: k as u64,
            };
            let fit = ransac_similarity(&src, &dst, params)?;
            Some(Matched {
                fit,
                matches: m.len(),
            })
        })
        .max_by_key(|m| m.fit.inliers.len())
}

fn to64(p: [f32; 2]) -> [f64; 2] {
    [f64::from(p[0]), f64::from(p[1])]
}

/// The BEV turned by `angle` about its centre (bilinear, unobserved pixels black), and the map
/// from the turned image's pixels back to the BEV's.
fn turned(bev: &Raster, angle: f64) -> (RgbImage, impl Fn([f32; 2]) -> [f64; 2]) {
    let (w, h) = (bev.rgb.width(), bev.rgb.height());
    let c = [f64::from(w) / 2.0, f64::from(h) / 2.0];
    let (s, co) = angle.sin_cos();
    // Turned pixel q = R(angle)·(p − c) + c, so p = R(−angle)·(q − c) + c.
    let back = move |q: [f32; 2]| {
        let d = [f64::from(q[0]) - c[0], f64::from(q[1]) - c[1]];
        [co * d[0] + s * d[1] + c[0], -s * d[0] + co * d[1] + c[1]]
    };
    let mask = bev.checked_mask();
    let img = RgbImage::from_fn(w, h, |x, y| {
        let p = back([x as f32 + 0.5, y as f32 + 0.5]);
        let (px, py) = ((p[0] - 0.5).round() as i64, (p[1] - 0.5).round() as i64);
        let inside = px >= 0 && py >= 0 && px < i64::from(w) && py < i64::from(h);
        let seen = inside && mask.is_none_or(|m| m[py as usize * w as usize + px as usize]);
        if seen {
            *bev.rgb.get_pixel(px as u32, py as u32)
        } else {
            Rgb([0, 0, 0])
        }
    });
    (img, back)
}

/// The features whose keypoints, mapped back into the BEV, have every pixel within
/// [`CLEAR_PX`] observed; the kept keypoints are in BEV pixels.
fn keep_observed(f: Features, bev: &Raster, back: impl Fn([f32; 2]) -> [f64; 2]) -> Features {
    let (w, h) = (i64::from(bev.rgb.width()), i64::from(bev.rgb.height()));
    let seen = |x: i64, y: i64| {
        x >= 0
            && y >= 0
            && x < w
            && y < h
            && bev.checked_mask().is_none_or(|m| m[(y * w + x) as usize])
    };
    let clear = |p: [f64; 2]| {
        let (x, y) = (p[0].floor() as i64, p[1].floor() as i64);
        (-CLEAR_PX..=CLEAR_PX).all(|dy| (-CLEAR_PX..=CLEAR_PX).all(|dx| seen(x + dx, y + dy)))
    };
    let dim = crate::xfeat::DIM;
    let mut out = Features {
        image_size: [w as usize, h as usize],
        ..Features::default()
    };
    for i in 0..f.len() {
        let p = back(f.keypoints[i]);
        if clear(p) {
            out.keypoints.push([p[0] as f32, p[1] as f32]);
            out.scores.push(f.scores[i]);
            out.descriptors
                .extend_from_slice(&f.descriptors[i * dim..(i + 1) * dim]);
        }
    }
    out
}

#[cfg(all(test, not(target_arch = "wasm32")))]
mod tests {
    use super::*;
    use crate::localize::matcher::testdata::{STRIDE, load, pseudo_bev, tile};

    /// XFeat's real weights, or `None` (a skip) unless UAVLOC_REQUIRE_MODELS=1 demands them.
    fn weights() -> Option<Learned> {
        let path = crate::xfeat::weights::default_weights_path();
        match Learned::load(&path) {
            Ok(l) => Some(l),
            Err(e) if std::env::var_os("UAVLOC_REQUIRE_MODELS").is_some() => {
                panic!("{e}; {}", crate::xfeat::WEIGHTS_HINT)
            }
            Err(e) => {
                println!("skipped: {e}");
                None
            }
        }
    }

    #[test]
    fn places_a_turned_degraded_pseudo_bev_in_its_tile() {
        let Some(l) = weights() else { return };
        let mosaic = load("0001-mosaic.jpg");
        let origin = [(2 * STRIDE) as f64, (2 * STRIDE) as f64];
        let pb = pseudo_bev(&mosaic, origin, 1.0, 48.0, 5);
        // Half resolution keeps the test quick; the similarity's translation halves with it.
        let half = |img: &RgbImage| {
            let (w, h) = (img.width() / 2, img.height() / 2);
            image::imageops::resize(img, w, h, image::imageops::FilterType::Triangle)
        };
        let n = pb.rgb.width() / 2;
        let mask = (0..n * n)
            .map(|i| pb.mask[((i / n) * 2 * pb.rgb.width() + (i % n) * 2) as usize])
            .collect();
        let bev = Raster {
            rgb: half(&pb.rgb),
            mask,
        };
        let t = l.features(&half(&tile(&mosaic, 2, 2))).unwrap();
        let m = place(&l.bev_features(&bev).unwrap(), &t, (0.75, 1.34)).expect("placed");
        let dth = (m.fit.sim.theta - pb.theta).rem_euclid(std::f64::consts::TAU);
        let dth = dth.min(std::f64::consts::TAU - dth).to_degrees();
        let centre = m.fit.sim.apply([f64::from(n) / 2.0; 2]);
        let want = [pb.t[0] / 2.0, pb.t[1] / 2.0];
        let truth = crate::localize::absolute::Similarity2 {
            theta: pb.theta,
            scale: pb.scale,
            t: want,
        }
        .apply([f64::from(n) / 2.0; 2]);
        let dt = (centre[0] - truth[0]).hypot(centre[1] - truth[1]);
        assert!(
            dth < 3.0 && dt < 4.0,
            "heading {dth:.1}°, centre {dt:.1} px off; {m:?}"
        );
        assert!(m.fit.inliers.len() >= 20, "{} inliers", m.fit.inliers.len());
    }

    #[test]
    fn the_matcher_through_bytes_detects_the_same_features() {
        use crate::par::Jobs;
        let Some(l) = weights() else { return };
        let img = tile(&load("0001-mosaic.jpg"), 1, 1);
        let bytes = crate::par::encode(&l).unwrap();
        let far: Learned = crate::par::decode(&bytes, "the xfeat context").unwrap();
        let here = l.features(&img).unwrap();
        let (there, on) = far.run(&Pixels(Cow::Owned(img.clone()))).unwrap();
        assert!(here.len() > 100, "{} keypoints", here.len());
        assert_eq!(here, there);
        assert_eq!((on.as_str(), l.ran_on()), ("the CPU", vec![on.clone()]));
    }

    #[test]
    fn bad_weights_are_named() {
        let e = Learned::from_bytes(vec![1, 2, 3], "mine.pt", XfeatDevice::Auto).unwrap_err();
        assert!(e.contains("mine.pt"), "{e}");
        assert_eq!(
            "gpu".parse::<XfeatDevice>().unwrap_err(),
            "\"gpu\" is not auto|webgpu|cpu"
        );
    }

    #[test]
    fn a_turned_pixel_maps_back_to_where_it_came_from() {
        let mut rgb = RgbImage::new(64, 48);
        rgb.put_pixel(40, 10, Rgb([255, 0, 0]));
        let bev = Raster::full(rgb);
        for k in 0..HEADINGS {
            let angle = std::f64::consts::TAU * k as f64 / HEADINGS as f64;
            let (img, back) = turned(&bev, angle);
            let (x, y) = img
                .enumerate_pixels()
                .find(|p| p.2.0[0] > 128)
                .map(|p| (p.0, p.1))
                .expect("the red pixel survives the turn");
            let p = back([x as f32 + 0.5, y as f32 + 0.5]);
            assert!(
                (p[0] - 40.5).abs() < 1.0 && (p[1] - 10.5).abs() < 1.0,
                "{k}: {p:?}"
            );
        }
    }

    #[test]
    fn keypoints_near_holes_are_dropped() {
        let mut bev = Raster::full(RgbImage::new(32, 32));
        bev.mask[10 * 32 + 10] = false;
        let f = Features {
            keypoints: vec![[10.5, 12.5], [25.5, 25.5], [1.0, 16.0]],
            scores: vec![1.0; 3],
            descriptors: vec![0.0; 3 * crate::xfeat::DIM],
            image_size: [32, 32],
        };
        let kept = keep_observed(f, &bev, to64);
        assert_eq!(kept.keypoints, vec![[25.5, 25.5]]);
    }
}
