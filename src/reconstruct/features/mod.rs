//! ORB features — oriented FAST-9 keypoints ranked by Harris response and described by steered
//! BRIEF — and brute-force Hamming matching (mutual nearest neighbours + Lowe's ratio test).
//!
//! Keypoint coordinates are full-resolution pixels: pixel (i, j) covers [i, i+1)×[j, j+1), so its
//! centre is (i + 0.5, j + 0.5). Angles are radians measured from +x towards +y (image y points
//! down), so rotating an image by θ in that sense adds θ to every keypoint angle.

use image::GrayImage;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::f32::consts::TAU;
use std::sync::OnceLock;

mod brief;
mod fast;
mod matching;
mod pyramid;
#[cfg(all(test, not(target_arch = "wasm32")))]
mod tests;

use brief::*;
use fast::*;
pub use matching::*;
use pyramid::*;

/// A detected keypoint.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Keypoint {
    /// Full-resolution x in pixels, pixel-centre convention (pixel i has centre i + 0.5).
    pub x: f32,
    /// Full-resolution y in pixels, pixel-centre convention.
    pub y: f32,
    /// Intensity-centroid orientation in radians, in [-π, π], from +x towards +y.
    pub angle: f32,
    /// Pyramid level the keypoint was found on (0 = full resolution).
    pub octave: u8,
    /// Diameter of the described patch in full-resolution pixels.
    pub size: f32,
    /// Harris response at the keypoint's level (gradients in intensity/255 per pixel); larger is
    /// stronger. Comparable within one level.
    pub response: f32,
}

/// Keypoints and their 256-bit descriptors (`descriptors[k]` belongs to `keypoints[k]`).
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Features {
    /// Keypoints in full-resolution pixel coordinates.
    pub keypoints: Vec<Keypoint>,
    /// Steered BRIEF descriptors, bit k in word k / 64, bit k % 64.
    pub descriptors: Vec<[u64; 4]>,
}

/// Parameters of [`orb`].
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct OrbOptions {
    /// Upper bound on the number of returned features.
    pub max_features: usize,
    /// Number of pyramid levels (1 = full resolution only).
    pub levels: usize,
    /// Linear downscale between consecutive levels (> 1).
    pub scale_factor: f32,
    /// FAST-9 intensity threshold; grid cells with too few corners fall back to a lower one.
    pub fast_threshold: u8,
    /// Grid (columns, rows) over the image; each level spreads its quota evenly over the cells.
    pub grid: (u32, u32),
}

impl Default for OrbOptions {
    fn default() -> Self {
        OrbOptions {
            max_features: 2000,
            levels: 8,
            scale_factor: 1.2,
            fast_threshold: 20,
            grid: (8, 6),
        }
    }
}

/// Parameters of [`match_features`].
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct MatchOptions {
    /// Lowe ratio: keep a match only if best < ratio · second-best distance.
    pub ratio: f32,
    /// Largest accepted Hamming distance (bits out of 256).
    pub max_distance: u32,
    /// Also require the match to be the nearest neighbour in the other direction.
    pub mutual: bool,
}

impl Default for MatchOptions {
    fn default() -> Self {
        MatchOptions {
            ratio: 0.8,
            max_distance: 64,
            mutual: true,
        }
    }
}

/// Radius of the orientation disc and of the (rotated) descriptor pattern, level pixels.
const PATCH_RADIUS: i32 = 15;
/// Keypoints stay this far from every level border so all patch reads are in bounds.
const BORDER: usize = PATCH_RADIUS as usize + 1;
/// Share of each level's quota spread evenly over the grid cells; the rest goes to the strongest
/// corners anywhere (a full even split forces weak, ambiguous corners and roughly halves the
/// correct matches between orbit frames).
const CELL_SHARE: f32 = 0.25;
/// Lowest FAST threshold used in textureless cells.
const LOW_FAST_THRESHOLD: u8 = 7;
/// Harris constant and half-size of its (7×7) window.
const HARRIS_K: f32 = 0.04;
const HARRIS_HALF: i32 = 3;
/// Most pyramid levels built whatever the options say.
const MAX_LEVELS: usize = 32;
/// Seed of the BRIEF sampling pattern (fixed: descriptors must be comparable across runs).
const PATTERN_SEED: u64 = 0x4f52_425f_5041_5454;
/// Standard deviation of the pattern points (BRIEF's S²/25 rule for a 31-pixel patch).
const PATTERN_SIGMA: f32 = 31.0 / 5.0;
/// Pattern points lie inside this radius so every rotation stays inside [`PATCH_RADIUS`].
const PATTERN_MAX_RADIUS: f32 = PATCH_RADIUS as f32 - 0.5;
/// Orientations the steered pattern is precomputed for (2.8° apart).
const ANGLE_BINS: usize = 128;
/// Shortest distance between the two points of a test (shorter tests are noise-dominated).
const PATTERN_MIN_LENGTH: f32 = 2.0;
/// σ = 2 Gaussian, 7 taps, sums to 256: smoothing applied before the binary tests.
const SMOOTH_KERNEL: [u32; 7] = [18, 34, 49, 54, 49, 34, 18];
/// One pyramid level: raw and smoothed pixels plus its scale to full resolution.
struct Level {
    w: usize,
    h: usize,
    img: Vec<u8>,
    smooth: Vec<u8>,
    /// Full-resolution pixels per level pixel along x and y.
    sx: f32,
    sy: f32,
}

/// A FAST corner on a level: position in level pixels and FAST score.
#[derive(Clone, Copy)]
struct Corner {
    x: usize,
    y: usize,
    score: u8,
}

/// A corner chosen for description, with its Harris response.
#[derive(Clone, Copy)]
struct Ranked {
    corner: Corner,
    response: f32,
}

/// Detects up to `opts.max_features` ORB features in `gray`.
///
/// Images too small for a 31-pixel patch, uniform images and nonsensical options give empty
/// [`Features`].
pub fn orb(gray: &GrayImage, opts: &OrbOptions) -> Features {
    let pyramid = build_pyramid(gray, opts);
    let quotas = level_quotas(opts, pyramid.len());
    let (w0, h0) = (gray.width() as f32, gray.height() as f32);
    let mut out = Features::default();
    let mut carry = 0;
    for (l, (level, quota)) in pyramid.iter().zip(quotas).enumerate() {
        let quota = quota.saturating_add(carry);
        let chosen = select(level, quota, opts, (w0, h0));
        carry = quota - chosen.len();
        for r in chosen {
            let Corner { x, y, .. } = r.corner;
            let angle = orientation(level, x, y);
            out.keypoints.push(Keypoint {
                x: (x as f32 + 0.5) * level.sx,
                y: (y as f32 + 0.5) * level.sy,
                angle,
                octave: l as u8,
                size: (2 * PATCH_RADIUS + 1) as f32 * 0.5 * (level.sx + level.sy),
                response: r.response,
            });
            out.descriptors.push(describe(level, x, y, angle));
        }
    }
    out
}

/// Features per level, decreasing geometrically by √scale_factor per level (between OpenCV's
/// 1/scale and a flat split, which matched more in tests), summing to `max_features`.
fn level_quotas(opts: &OrbOptions, levels: usize) -> Vec<usize> {
    if levels == 0 {
        return Vec::new();
    }
    let f = 1.0 / f64::from(opts.scale_factor);
    let weights: Vec<f64> = (0..levels).map(|l| f.powf(0.5 * l as f64)).collect();
    let total: f64 = weights.iter().sum();
    let mut quotas: Vec<usize> = weights
        .iter()
        .map(|w| (opts.max_features as f64 * w / total).floor() as usize)
        .collect();
    let assigned = quotas.iter().fold(0usize, |a, &q| a.saturating_add(q));
    quotas[0] = quotas[0].saturating_add(opts.max_features.saturating_sub(assigned));
    quotas
}
