//! Retrieval descriptors: a dense appearance-robust feature map (oriented-gradient histograms at
//! two scales, hue and relative-brightness memberships), GeM-pooled over [`REGIONS`] regions of
//! the tile square (whole, 2×2, 4×4) and L2-normalised. North-up tiles get one descriptor; a
//! BEV of unknown heading and roughly known scale gets `SCALES.len() × ROTATIONS` descriptors,
//! one per (tile-side factor, heading) hypothesis, made by pooling over rotated, scaled regions
//! and shifting the orientation channels; scoring a tile is that many dot products.
//!
//! Pipeline, split so that the pooling can run on [batch, channels, positions] tensors:
//! [`features`] → [`region_positions`] → [`gather`] → [`gem`] → [`finish`].

use super::{Plane, Raster, Weighted, blur, downsample, gradient, normalised_grey, to_weighted};
pub use crate::retrieve::{GEM_EPS, GEM_P, gem};
use image::RgbImage;
use std::f32::consts::PI;

/// Side in feature pixels that a tile is resampled to before feature extraction.
pub const WORK_SIDE: f64 = 128.0;
/// Heading hypotheses of a query (evenly spaced over 2π).
pub const ROTATIONS: usize = 36;
/// Unsigned gradient-orientation bins over [0, π) per scale.
pub const ORIENT_BINS: usize = 12;
const ORIENT_SCALES: [f32; 2] = [1.0, 2.0];
const HUE_BINS: usize = 8;
const BRIGHT_BINS: usize = 3;
/// Feature channels: orientation histograms per scale, hue + achromatic, brightness.
pub const CHANNELS: usize = ORIENT_BINS * ORIENT_SCALES.len() + HUE_BINS + 1 + BRIGHT_BINS;
/// Pooling regions of the tile square: whole, 2×2 quadrants, 4×4 cells.
pub const REGIONS: usize = 21;

/// The regions containing the tile-frame point (u, v) ∈ [−1, 1]² (in half-sides).
fn regions_of(u: f64, v: f64) -> [usize; 3] {
    let quadrant = 1 + (u >= 0.0) as usize + 2 * (v >= 0.0) as usize;
    let cell = |a: f64| (((a + 1.0) * 2.0) as usize).min(3);
    [0, quadrant, 5 + cell(u) + 4 * cell(v)]
}
/// Channel groups `(start, len, weight)`: each is centred and normalised on its own.
const GROUPS: [(usize, usize, f32); 4] = [
    (0, ORIENT_BINS, 1.0),
    (ORIENT_BINS, ORIENT_BINS, 1.0),
    (2 * ORIENT_BINS, HUE_BINS + 1, 1.2),
    (2 * ORIENT_BINS + HUE_BINS + 1, BRIGHT_BINS, 0.6),
];

/// A dense feature map: `channels × height × width` non-negative values, row-major per
/// channel, plus the per-pixel validity used to exclude pixels from pooling.
pub struct FeatureMap {
    /// Number of channels ([`CHANNELS`]).
    pub channels: usize,
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// `data[(c * height + y) * width + x]`.
    pub data: Vec<f32>,
    /// `valid[y * width + x]`: the pixel was observed and may be pooled.
    pub valid: Vec<bool>,
}

/// Computes the [`CHANNELS`]-channel feature map of an image at its own resolution; pixels
/// whose `mask` entry is false (or missing) are invalid. Scale-dependent filters are tuned for
/// a tile side of about [`WORK_SIDE`] pixels.
pub fn features(img: &RgbImage, mask: Option<&[bool]>) -> FeatureMap {
    features_weighted(&to_weighted(img, mask))
}

fn features_weighted(img: &Weighted) -> FeatureMap {
    let (w, h) = (img.weight.w, img.weight.h);
    let mut data = vec![0.0f32; CHANNELS * w * h];
    let valid: Vec<bool> = img.weight.data.iter().map(|&v| v > 0.0).collect();
    let grey = normalised_grey(img, 6.0);
    for (s, &sigma) in ORIENT_SCALES.iter().enumerate() {
        let smooth = masked_blur(&grey, &img.weight, sigma);
        let (gx, gy) = gradient(&smooth, &img.weight);
        let base = s * ORIENT_BINS * w * h;
        orientation_channels(&gx, &gy, &mut data[base..base + ORIENT_BINS * w * h]);
    }
    let base = 2 * ORIENT_BINS * w * h;
    colour_channels(img, &mut data[base..]);
    FeatureMap {
        channels: CHANNELS,
        width: w,
        height: h,
        data,
        valid,
    }
}

/// Normalised convolution: blur of the observed values divided by the blur of the weights.
fn masked_blur(p: &Plane, weight: &Plane, sigma: f32) -> Plane {
    let mut prod = p.clone();
    for (v, m) in prod.data.iter_mut().zip(&weight.data) {
        *v *= m;
    }
    let pb = blur(&prod, sigma);
    let wb = blur(weight, sigma);
    let mut out = pb;
    for (v, (wv, m)) in out.data.iter_mut().zip(wb.data.iter().zip(&weight.data)) {
        *v = if *m > 0.0 && *wv > 1e-3 { *v / wv } else { 0.0 };
    }
    out
}

/// Soft-binned unsigned gradient orientation weighted by magnitude: `ORIENT_BINS` planes.
fn orientation_channels(gx: &Plane, gy: &Plane, out: &mut [f32]) {
    let n = gx.data.len();
    let bin = PI / ORIENT_BINS as f32;
    for i in 0..n {
        let (x, y) = (gx.data[i], gy.data[i]);
        let mag = (x * x + y * y).sqrt();
        if mag.is_nan() || mag <= 0.0 {
            continue;
        }
        let a = y.atan2(x).rem_euclid(PI) / bin;
        let b0 = a.floor();
        let frac = a - b0;
        let b0 = (b0 as usize) % ORIENT_BINS;
        let b1 = (b0 + 1) % ORIENT_BINS;
        out[b0 * n + i] += mag * (1.0 - frac);
        out[b1 * n + i] += mag * frac;
    }
}

/// Hue memberships (after grey-world white balance) weighted by saturation, an achromatic
/// membership, and dark/mid/bright memberships relative to the median brightness.
fn colour_channels(img: &Weighted, out: &mut [f32]) {
    let n = img.weight.data.len();
    let mut means = [0.0f64; 3];
    let mut count = 0.0f64;
    for i in 0..n {
        if img.weight.data[i] > 0.0 {
            for (c, m) in means.iter_mut().enumerate() {
                *m += img.chans[c].data[i] as f64;
            }
            count += 1.0;
        }
    }
    if count < 1.0 {
        return;
    }
    let gains = means.map(|m| if m > 1e-6 { (count / m) as f32 } else { 0.0 });
    let mut bright: Vec<f32> = (0..n)
        .filter(|&i| img.weight.data[i] > 0.0)
        .map(|i| img.chans.iter().map(|c| c.data[i]).sum::<f32>())
        .collect();
    let mid = bright.len() / 2;
    bright.select_nth_unstable_by(mid, f32::total_cmp);
    let median = bright[mid].max(1e-3);
    let hue_bin = 2.0 * PI / HUE_BINS as f32;
    for i in 0..n {
        if img.weight.data[i] <= 0.0 {
            continue;
        }
        let rgb = [0, 1, 2].map(|c| img.chans[c].data[i] * gains[c]);
        let sum = rgb[0] + rgb[1] + rgb[2];
        if sum > 1e-4 {
            let (r, g, b) = (rgb[0] / sum, rgb[1] / sum, rgb[2] / sum);
            let o1 = r - g;
            let o2 = (r + g - 2.0 * b) / 3f32.sqrt();
            let sat = (o1 * o1 + o2 * o2).sqrt();
            let chroma = (sat / 0.12).min(1.0);
            let a = o2.atan2(o1).rem_euclid(2.0 * PI) / hue_bin;
            let b0 = a.floor();
            let frac = a - b0;
            let b0 = (b0 as usize) % HUE_BINS;
            let b1 = (b0 + 1) % HUE_BINS;
            out[b0 * n + i] += chroma * (1.0 - frac);
            out[b1 * n + i] += chroma * frac;
            out[HUE_BINS * n + i] = 1.0 - chroma;
        }
        let l = img.chans.iter().map(|c| c.data[i]).sum::<f32>();
        let t = ((l / median).max(1e-3).log2()).clamp(-1.0, 1.0);
        let base = (HUE_BINS + 1) * n;
        out[base + i] = (-t).max(0.0);
        out[base + n + i] = 1.0 - t.abs();
        out[base + 2 * n + i] = t.max(0.0);
    }
}

/// Indices (`y * width + x`) of the valid feature pixels in each of the [`REGIONS`] regions
/// of a square of half-side `half_side` (feature pixels) centred at `centre` (continuous
/// coordinates), rotated so that `theta` is the heading taking the map into the tile frame
/// (`u = R(theta)·(p − centre)`).
pub fn region_positions(
    f: &FeatureMap,
    centre: [f64; 2],
    half_side: f64,
    theta: f64,
) -> Vec<Vec<usize>> {
    let mut regions = vec![Vec::new(); REGIONS];
    if half_side.is_nan()
        || half_side <= 0.0
        || !centre.iter().all(|c| c.is_finite())
        || !theta.is_finite()
    {
        return regions;
    }
    let (s, c) = theta.sin_cos();
    for (i, dx, dy) in valid_within(f, centre, half_side * std::f64::consts::SQRT_2) {
        let u = (c * dx - s * dy) / half_side;
        let v = (s * dx + c * dy) / half_side;
        if u.abs() > 1.0 || v.abs() > 1.0 {
            continue;
        }
        for r in regions_of(u, v) {
            regions[r].push(i);
        }
    }
    regions
}

/// The valid pixels of `f` in the square of half-side `reach` around `centre`: each index and
/// its pixel centre's offset from `centre`, row by row.
fn valid_within(
    f: &FeatureMap,
    centre: [f64; 2],
    reach: f64,
) -> impl Iterator<Item = (usize, f64, f64)> + '_ {
    let x0 = (centre[0] - reach).floor().max(0.0) as usize;
    let y0 = (centre[1] - reach).floor().max(0.0) as usize;
    let x1 = ((centre[0] + reach).ceil().max(0.0) as usize).min(f.width);
    let y1 = ((centre[1] + reach).ceil().max(0.0) as usize).min(f.height);
    (y0..y1).flat_map(move |y| {
        (x0..x1).filter_map(move |x| {
            let i = y * f.width + x;
            let (dx, dy) = (x as f64 + 0.5 - centre[0], y as f64 + 0.5 - centre[1]);
            f.valid[i].then_some((i, dx, dy))
        })
    })
}

/// The `[channels, positions]` matrix (row-major) of a feature map at the given positions.
pub fn gather(f: &FeatureMap, positions: &[usize]) -> Vec<f32> {
    let plane = f.width * f.height;
    let mut out = Vec::with_capacity(f.channels * positions.len());
    for c in 0..f.channels {
        let ch = &f.data[c * plane..(c + 1) * plane];
        out.extend(positions.iter().map(|&i| ch[i]));
    }
    out
}

/// Turns per-region pooled vectors into the descriptor: the orientation channels are shifted
/// by `theta` (into the tile frame), each channel group is centred over its channels,
/// normalised jointly over regions and weighted, and the whole is L2-normalised.
pub fn finish(pooled: &[Vec<f32>], theta: f64) -> Vec<f32> {
    let mut desc = Vec::with_capacity(pooled.len() * CHANNELS);
    for &(start, len, weight) in GROUPS.iter() {
        let mut block: Vec<f32> = Vec::with_capacity(pooled.len() * len);
        for region in pooled {
            let mut g: Vec<f32> = match region.get(start..start + len) {
                Some(g) => g.to_vec(),
                None => vec![0.0; len],
            };
            if start < 2 * ORIENT_BINS {
                g = shift_orientations(&g, theta);
            }
            let mean = g.iter().sum::<f32>() / len as f32;
            block.extend(g.iter().map(|v| v - mean));
        }
        let norm = block.iter().map(|v| v * v).sum::<f32>().sqrt();
        if norm > 1e-12 {
            desc.extend(block.iter().map(|v| v * weight / norm));
        } else {
            desc.extend(block.iter().map(|_| 0.0));
        }
    }
    let norm = desc.iter().map(|v| v * v).sum::<f32>().sqrt();
    if norm > 1e-12 {
        desc.iter_mut().for_each(|v| *v /= norm);
    }
    desc
}

/// Circularly shifts an unsigned-orientation histogram so that orientation φ moves to φ + θ
/// (linear interpolation between bins).
fn shift_orientations(h: &[f32], theta: f64) -> Vec<f32> {
    let n = h.len();
    let shift = (theta / (std::f64::consts::PI / n as f64)).rem_euclid(n as f64);
    let k = shift.floor();
    let frac = (shift - k) as f32;
    let k = k as usize;
    (0..n)
        .map(|j| {
            let a = h[(j + 2 * n - k) % n];
            let b = h[(j + 2 * n - k - 1) % n];
            a * (1.0 - frac) + b * frac
        })
        .collect()
}

/// The descriptor of the square of half-side `half_side` (feature pixels) at `centre`, for
/// heading hypothesis `theta` (radians, map → tile frame): GeM per region, then [`finish`].
pub fn pool(f: &FeatureMap, centre: [f64; 2], half_side: f64, theta: f64) -> Vec<f32> {
    let pooled: Vec<Vec<f32>> = region_positions(f, centre, half_side, theta)
        .iter()
        .map(|pos| gem(&gather(f, pos), f.channels, GEM_P))
        .collect();
    finish(&pooled, theta)
}

/// The single descriptor of a north-up gallery tile (resampled to [`WORK_SIDE`]).
pub fn tile_descriptor(tile: &RgbImage) -> Vec<f32> {
    let side = tile.width().max(tile.height()) as f64;
    if side < 1.0 {
        return Vec::new();
    }
    let factor = (side / WORK_SIDE).max(1.0);
    let img = downsample(&to_weighted(tile, None), factor as f32);
    let f = features_weighted(&img);
    let c = [f.width as f64 / 2.0, f.height as f64 / 2.0];
    pool(&f, c, f.width.min(f.height) as f64 / 2.0, 0.0)
}

/// The `SCALES.len() × ROTATIONS` descriptors (scale-major) of a BEV region centred at
/// `centre` (BEV pixels, continuous coordinates) whose tile-sized square has side about
/// `tile_side_px` BEV pixels: one per heading and per tile-side factor in [`SCALES`].
/// Regions are pooled from polar cells (`ROTATIONS` sectors), so a heading step shifts
/// sectors exactly. Empty when the raster or arguments are unusable.
pub fn query_descriptors(bev: &Raster, centre: [f64; 2], tile_side_px: f64) -> Vec<Vec<f32>> {
    let Some(mask) = bev.checked_mask() else {
        return Vec::new();
    };
    if tile_side_px.is_nan() || tile_side_px < 4.0 || bev.rgb.width() == 0 || bev.rgb.height() == 0
    {
        return Vec::new();
    }
    let factor = (tile_side_px / WORK_SIDE).max(1.0);
    let img = downsample(&to_weighted(&bev.rgb, Some(mask)), factor as f32);
    let f = features_weighted(&img);
    let c = [centre[0] / factor, centre[1] / factor];
    let cells = polar_cells(&f, c, tile_side_px / (2.0 * factor));
    let mut out = Vec::with_capacity(SCALES.len() * ROTATIONS);
    for &scale in SCALES.iter() {
        for k in 0..ROTATIONS {
            let theta = 2.0 * std::f64::consts::PI * k as f64 / ROTATIONS as f64;
            out.push(finish(&polar_pool(&cells, k, scale), theta));
        }
    }
    out
}

/// Tile-side factors tried by a query (the BEV scale is known to about ±20 %).
pub const SCALES: [f64; 5] = [0.82, 0.9, 1.0, 1.1, 1.22];
/// Polar cell rings: width in half-sides, count (reaching past the largest rotated square).
const RING_STEP: f64 = 0.05;
const RINGS: usize = 36;

/// Per polar cell (`ring * ROTATIONS + sector`): sums of `max(x, eps)^p` per channel and
/// the number of valid pixels; radii in units of the half-side.
struct PolarCells {
    sums: Vec<f64>,
    counts: Vec<f64>,
    channels: usize,
}

fn polar_cells(f: &FeatureMap, centre: [f64; 2], half_side: f64) -> PolarCells {
    let cells = RINGS * ROTATIONS;
    let mut pc = PolarCells {
        sums: vec![0.0; cells * f.channels],
        counts: vec![0.0; cells],
        channels: f.channels,
    };
    if half_side.is_nan() || half_side <= 0.0 || !centre.iter().all(|c| c.is_finite()) {
        return pc;
    }
    let reach = RINGS as f64 * RING_STEP * half_side;
    let plane = f.width * f.height;
    let sector = 2.0 * std::f64::consts::PI / ROTATIONS as f64;
    for (i, dx, dy) in valid_within(f, centre, reach) {
        let ring = ((dx * dx + dy * dy).sqrt() / (half_side * RING_STEP)) as usize;
        if ring >= RINGS {
            continue;
        }
        let sec = ((dy.atan2(dx).rem_euclid(2.0 * std::f64::consts::PI) / sector) as usize)
            .min(ROTATIONS - 1);
        let cell = ring * ROTATIONS + sec;
        pc.counts[cell] += 1.0;
        let sums = &mut pc.sums[cell * f.channels..(cell + 1) * f.channels];
        for (c, s) in sums.iter_mut().enumerate() {
            let v = f.data[c * plane + i].max(GEM_EPS) as f64;
            *s += v * v * v;
        }
    }
    pc
}

/// GeM per region for heading step `k` and tile-side factor `scale`, each polar cell
/// assigned by its centre (the same regions as [`region_positions`]).
fn polar_pool(pc: &PolarCells, k: usize, scale: f64) -> Vec<Vec<f32>> {
    let ch = pc.channels;
    let mut sums = vec![vec![0.0f64; ch]; REGIONS];
    let mut counts = [0.0f64; REGIONS];
    let sector = 2.0 * std::f64::consts::PI / ROTATIONS as f64;
    for ring in 0..RINGS {
        let r = (ring as f64 + 0.5) * RING_STEP / scale;
        for sec in 0..ROTATIONS {
            let cell = ring * ROTATIONS + sec;
            if pc.counts[cell] <= 0.0 {
                continue;
            }
            let phi = (sec as f64 + 0.5 + k as f64) * sector;
            let (u, v) = (r * phi.cos(), r * phi.sin());
            if u.abs() > 1.0 || v.abs() > 1.0 {
                continue;
            }
            let cs = &pc.sums[cell * ch..(cell + 1) * ch];
            for region in regions_of(u, v) {
                counts[region] += pc.counts[cell];
                for (a, b) in sums[region].iter_mut().zip(cs) {
                    *a += b;
                }
            }
        }
    }
    sums.iter()
        .zip(counts)
        .map(|(s, n)| {
            s.iter()
                .map(|v| {
                    if n > 0.0 {
                        (v / n).powf(1.0 / GEM_P as f64) as f32
                    } else {
                        0.0
                    }
                })
                .collect()
        })
        .collect()
}

/// Best cosine similarity between a tile descriptor and any of the query's heading
/// hypotheses; −1 when nothing is comparable.
pub fn similarity(query: &[Vec<f32>], tile: &[f32]) -> f32 {
    best_match(query, tile).0
}

/// The best cosine similarity and the index of the query descriptor that gave it
/// (`scale_index * ROTATIONS + heading_step` for [`query_descriptors`]); (−1, 0) when nothing
/// is comparable.
pub fn best_match(query: &[Vec<f32>], tile: &[f32]) -> (f32, usize) {
    query
        .iter()
        .enumerate()
        .filter(|(_, q)| q.len() == tile.len() && !q.is_empty())
        .map(|(i, q)| (dot(q, tile), i))
        .fold((-1.0, 0), |a, b| if b.0 > a.0 { b } else { a })
}

/// Dot product with eight independent accumulators (vectorisable).
fn dot(a: &[f32], b: &[f32]) -> f32 {
    let (ca, cb) = (a.chunks_exact(8), b.chunks_exact(8));
    let tail: f32 = ca
        .remainder()
        .iter()
        .zip(cb.remainder())
        .map(|(x, y)| x * y)
        .sum();
    let mut acc = [0.0f32; 8];
    for (x, y) in ca.zip(cb) {
        for i in 0..8 {
            acc[i] += x[i] * y[i];
        }
    }
    acc.iter().sum::<f32>() + tail
}

#[cfg(all(test, not(target_arch = "wasm32")))]
mod tests {
    use super::super::testdata::{STRIDE, load, pseudo_bev, tile, tiles};
    use super::*;

    const SCENES: [&str; 3] = ["0001", "0008", "0017"];

    /// Ranks (0 = best) of the true tile among the scene's own tiles and among all tiles.
    fn ranks(per_scene: usize, jitter: f64) -> Vec<(usize, usize)> {
        let mut gallery: Vec<(usize, Vec<f32>)> = Vec::new();
        let mosaics: Vec<_> = SCENES
            .iter()
            .map(|s| load(&format!("{s}-mosaic.jpg")))
            .collect();
        for (si, s) in SCENES.iter().enumerate() {
            let own = tiles(&mosaics[si], 5);
            let distractors = tiles(&load(&format!("{s}-distractors.jpg")), 2);
            for t in own.iter().chain(&distractors) {
                gallery.push((si, tile_descriptor(t)));
            }
        }
        let mut out = Vec::new();
        for (si, mosaic) in mosaics.iter().enumerate() {
            for k in 0..per_scene {
                let (r, c) = (1 + k as u32 % 3, 1 + (k as u32 / 3) % 3);
                let origin = [(c * STRIDE) as f64, (r * STRIDE) as f64];
                let pb = pseudo_bev(
                    mosaic,
                    origin,
                    2.0,
                    jitter,
                    1000 + 100 * si as u64 + k as u64,
                );
                let n = pb.rgb.width() as f64;
                let bev = Raster {
                    rgb: pb.rgb,
                    mask: pb.mask,
                };
                let q = query_descriptors(&bev, [n / 2.0, n / 2.0], 512.0);
                let truth = si * 29 + (r * 5 + c) as usize;
                let score = similarity(&q, &gallery[truth].1);
                let better = |same: bool| {
                    gallery
                        .iter()
                        .enumerate()
                        .filter(|(i, (s, _))| *i != truth && (!same || *s == si))
                        .filter(|(_, (_, d))| similarity(&q, d) >= score)
                        .count()
                };
                out.push((better(true), better(false)));
            }
        }
        out
    }

    #[test]
    fn retrieves_true_tile_of_pseudo_bevs() {
        let r = ranks(8, 48.0);
        let n = r.len() as f64;
        let recall = |k: usize, own: bool| {
            r.iter()
                .filter(|(a, b)| if own { *a < k } else { *b < k })
                .count() as f64
                / n
        };
        println!(
            "own gallery R@1 {:.3} R@5 {:.3}; all scenes R@1 {:.3} R@5 {:.3}; ranks {r:?}",
            recall(1, true),
            recall(5, true),
            recall(1, false),
            recall(5, false)
        );
        assert!(recall(1, true) >= 0.9);
        assert!(recall(1, false) >= 0.85);
        assert!(recall(5, false) >= 0.95);
    }

    #[test]
    fn query_descriptor_matches_tile_at_its_heading() {
        let mosaic = load("0001-mosaic.jpg");
        let t = tile(&mosaic, 2, 2);
        let d = tile_descriptor(&t);
        let q = query_descriptors(&Raster::full(t.clone()), [256.0, 256.0], 512.0);
        assert_eq!(q.len(), ROTATIONS * SCALES.len());
        let unit = SCALES.iter().position(|&s| s == 1.0).unwrap_or(0) * ROTATIONS;
        let self_sim = q[unit].iter().zip(&d).map(|(a, b)| a * b).sum::<f32>();
        assert!(self_sim > 0.97, "{self_sim}");
        assert!((d.iter().map(|v| v * v).sum::<f32>() - 1.0).abs() < 1e-4);
    }

    #[test]
    fn degenerate_inputs_give_empty_results() {
        let empty = Raster {
            rgb: RgbImage::new(0, 0),
            mask: Vec::new(),
        };
        assert!(query_descriptors(&empty, [0.0, 0.0], 512.0).is_empty());
        let bad_mask = Raster {
            rgb: RgbImage::new(8, 8),
            mask: vec![true; 3],
        };
        assert!(query_descriptors(&bad_mask, [4.0, 4.0], 8.0).is_empty());
        assert!(tile_descriptor(&RgbImage::new(0, 0)).is_empty());
        assert_eq!(similarity(&[], &[1.0]), -1.0);
        let nan = Raster::full(RgbImage::new(64, 64));
        let q = query_descriptors(&nan, [f64::NAN, 3.0], 64.0);
        assert!(q.iter().all(|d| d.iter().all(|v| v.is_finite())));
    }
}
