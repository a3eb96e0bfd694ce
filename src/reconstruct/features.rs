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

/// A detected keypoint.
#[derive(Debug, Clone, Copy, PartialEq)]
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
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Features {
    /// Keypoints in full-resolution pixel coordinates.
    pub keypoints: Vec<Keypoint>,
    /// Steered BRIEF descriptors, bit k in word k / 64, bit k % 64.
    pub descriptors: Vec<[u64; 4]>,
}

/// Parameters of [`orb`].
#[derive(Debug, Clone, PartialEq)]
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
#[derive(Debug, Clone, PartialEq)]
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

/// The image pyramid; each level is bilinearly resampled from the previous one. Levels too
/// small to hold a patch are dropped.
fn build_pyramid(gray: &GrayImage, opts: &OrbOptions) -> Vec<Level> {
    let (w, h) = (gray.width() as usize, gray.height() as usize);
    let min_side = 2 * BORDER + 1;
    if w < min_side || h < min_side || opts.max_features == 0 {
        return Vec::new();
    }
    let levels = if opts.scale_factor.is_finite() && opts.scale_factor > 1.0 {
        opts.levels.clamp(1, MAX_LEVELS)
    } else {
        1
    };
    let img = gray.as_raw()[..w * h].to_vec();
    let smooth = gaussian_smooth(&img, w, h);
    let mut pyramid = vec![Level {
        w,
        h,
        img,
        smooth,
        sx: 1.0,
        sy: 1.0,
    }];
    for l in 1..levels {
        let s = opts.scale_factor.powi(l as i32);
        let (lw, lh) = (
            (w as f32 / s).round() as usize,
            (h as f32 / s).round() as usize,
        );
        if lw < min_side || lh < min_side {
            break;
        }
        let Some(prev) = pyramid.last() else { break };
        let img = resize_bilinear(&prev.img, prev.w, prev.h, lw, lh);
        let smooth = gaussian_smooth(&img, lw, lh);
        let (sx, sy) = (
            prev.sx * prev.w as f32 / lw as f32,
            prev.sy * prev.h as f32 / lh as f32,
        );
        pyramid.push(Level {
            w: lw,
            h: lh,
            img,
            smooth,
            sx,
            sy,
        });
    }
    pyramid
}

/// Source sample positions for bilinear resampling of `n_src` pixels to `n_dst` (pixel-centre
/// aligned): for each output pixel the two source indices and the 8-bit weight of the second.
fn resample_taps(n_src: usize, n_dst: usize) -> Vec<(usize, usize, u32)> {
    let ratio = n_src as f32 / n_dst as f32;
    (0..n_dst)
        .map(|i| {
            let u = ((i as f32 + 0.5) * ratio - 0.5).clamp(0.0, (n_src - 1) as f32);
            let i0 = u.floor() as usize;
            let i1 = (i0 + 1).min(n_src - 1);
            (i0, i1, ((u - i0 as f32) * 256.0).round() as u32)
        })
        .collect()
}

/// Bilinear resampling of a `w`×`h` image to `nw`×`nh`.
fn resize_bilinear(img: &[u8], w: usize, h: usize, nw: usize, nh: usize) -> Vec<u8> {
    let xs = resample_taps(w, nw);
    let ys = resample_taps(h, nh);
    let mut out = vec![0u8; nw * nh];
    for (row_out, &(y0, y1, wy)) in out.chunks_exact_mut(nw).zip(&ys) {
        let (r0, r1) = (&img[y0 * w..(y0 + 1) * w], &img[y1 * w..(y1 + 1) * w]);
        for (o, &(x0, x1, wx)) in row_out.iter_mut().zip(&xs) {
            let top = u32::from(r0[x0]) * (256 - wx) + u32::from(r0[x1]) * wx;
            let bottom = u32::from(r1[x0]) * (256 - wx) + u32::from(r1[x1]) * wx;
            *o = ((top * (256 - wy) + bottom * wy + (1 << 15)) >> 16) as u8;
        }
    }
    out
}

/// Separable Gaussian smoothing ([`SMOOTH_KERNEL`]) with replicated borders.
fn gaussian_smooth(img: &[u8], w: usize, h: usize) -> Vec<u8> {
    let r = SMOOTH_KERNEL.len() / 2;
    let mut tmp = vec![0u16; w * h];
    let mut padded = vec![0u8; w + 2 * r];
    for (src, dst) in img.chunks_exact(w).zip(tmp.chunks_exact_mut(w)) {
        padded[r..r + w].copy_from_slice(src);
        padded[..r].fill(src[0]);
        padded[r + w..].fill(src[w - 1]);
        for (x, d) in dst.iter_mut().enumerate() {
            let taps = &padded[x..x + SMOOTH_KERNEL.len()];
            let sum: u32 = SMOOTH_KERNEL
                .iter()
                .zip(taps)
                .map(|(&k, &v)| k * u32::from(v))
                .sum();
            *d = sum as u16;
        }
    }
    let mut out = vec![0u8; w * h];
    let mut acc = vec![0u32; w];
    for (y, dst) in out.chunks_exact_mut(w).enumerate() {
        acc.fill(0);
        for (t, &k) in SMOOTH_KERNEL.iter().enumerate() {
            let yy = (y + t).saturating_sub(r).min(h - 1);
            for (a, &v) in acc.iter_mut().zip(&tmp[yy * w..(yy + 1) * w]) {
                *a += k * u32::from(v);
            }
        }
        for (d, &a) in dst.iter_mut().zip(&acc) {
            *d = ((a + (1 << 15)) >> 16) as u8;
        }
    }
    out
}

/// A rectangle of level pixels, [x0, x1) × [y0, y1).
#[derive(Clone, Copy)]
struct Rect {
    x0: usize,
    x1: usize,
    y0: usize,
    y1: usize,
}

/// FAST-9 corners with score > `threshold` inside `rect`, which must keep 3 pixels from the
/// level border. The ring is the radius-3 Bresenham circle, clockwise from the top.
fn fast9<'a>(level: &'a Level, threshold: u8, rect: Rect) -> Vec<Corner> {
    let (w, img) = (level.w, &level.img);
    let (x0, x1) = (rect.x0, rect.x1);
    let mut corners = Vec::new();
    let mut candidate = vec![false; x1.saturating_sub(x0)];
    for y in rect.y0..rect.y1 {
        let rows: [&[u8]; 7] = std::array::from_fn(|k| &img[(y + k - 3) * w..(y + k - 2) * w]);
        let (up, mid, down) = (rows[0], rows[3], rows[6]);
        // Branch-free pre-test on every second ring pixel: a 9-pixel arc covers at least 4
        // cyclically consecutive of them.
        let n = x1 - x0;
        let at =
            |row: &'a [u8], dx: isize| -> &'a [u8] { &row[(x0 as isize + dx) as usize..][..n] };
        let even = [
            at(up, 0),
            at(rows[1], 2),
            at(mid, 3),
            at(rows[5], 2),
            at(down, 0),
            at(rows[5], -2),
            at(mid, -3),
            at(rows[1], -2),
        ];
        let centre = at(mid, 0);
        for (i, flag) in candidate.iter_mut().enumerate().take(n) {
            let c = centre[i];
            let (hi, lo) = (c.saturating_add(threshold), c.saturating_sub(threshold));
            let b: [bool; 8] = std::array::from_fn(|k| even[k][i] > hi);
            let d: [bool; 8] = std::array::from_fn(|k| even[k][i] < lo);
            let run = |m: [bool; 8]| {
                (0..8).fold(false, |acc, k| {
                    acc | (m[k] & m[(k + 1) % 8] & m[(k + 2) % 8] & m[(k + 3) % 8])
                })
            };
            *flag = run(b) | run(d);
        }
        for x in (x0..x1).filter(|x| candidate[x - x0]) {
            let c = mid[x];
            let ring: [u8; 16] = [
                up[x],
                up[x + 1],
                rows[1][x + 2],
                rows[2][x + 3],
                mid[x + 3],
                rows[4][x + 3],
                rows[5][x + 2],
                down[x + 1],
                down[x],
                down[x - 1],
                rows[5][x - 2],
                rows[4][x - 3],
                mid[x - 3],
                rows[2][x - 3],
                rows[1][x - 2],
                up[x - 1],
            ];
            let (hi, lo) = (c.saturating_add(threshold), c.saturating_sub(threshold));
            let mask = |f: &dyn Fn(u8) -> bool| {
                ring.iter()
                    .enumerate()
                    .fold(0u32, |m, (k, &v)| m | (u32::from(f(v)) << k))
            };
            if !has_arc(mask(&|v| v > hi)) && !has_arc(mask(&|v| v < lo)) {
                continue;
            }
            let score = fast_score(&ring, c);
            if score > threshold {
                corners.push(Corner { x, y, score });
            }
        }
    }
    corners
}

/// Whether the 16-bit circular mask has 9 consecutive set bits.
fn has_arc(mask: u32) -> bool {
    let m = mask | (mask << 16);
    let m2 = m & (m >> 1);
    let m4 = m2 & (m2 >> 2);
    let m8 = m4 & (m4 >> 4);
    m8 & (m >> 8) & 0xffff != 0
}

/// FAST score: the largest threshold for which some 9-pixel arc of the ring is entirely brighter
/// or entirely darker than the centre `c` (so the pixel is a corner for all smaller thresholds).
fn fast_score(ring: &[u8; 16], c: u8) -> u8 {
    let bright = ring.map(|v| v.saturating_sub(c));
    let dark = ring.map(|v| c.saturating_sub(v));
    best_arc(bright).max(best_arc(dark))
}

/// Max over the 16 cyclic 9-element arcs of the arc minimum (minimum over 9 by doubling).
fn best_arc(d: [u8; 16]) -> u8 {
    let m2 = min_rotated(&d, &d, 1);
    let m4 = min_rotated(&m2, &m2, 2);
    let m8 = min_rotated(&m4, &m4, 4);
    min_rotated(&m8, &d, 8).into_iter().max().unwrap_or(0)
}

/// `out[k] = min(a[k], b[(k + r) mod 16])`.
fn min_rotated(a: &[u8; 16], b: &[u8; 16], r: usize) -> [u8; 16] {
    std::array::from_fn(|k| a[k].min(b[(k + r) % 16]))
}

/// 3×3 non-maximum suppression on the FAST score (ties go to the first corner in raster order).
/// `map` (one byte per level pixel) receives the scores of `corners` and keeps them, so later
/// calls also compare against earlier corners.
fn non_max_suppression(map: &mut [u8], w: usize, corners: &[Corner]) -> Vec<Corner> {
    for c in corners {
        map[c.y * w + c.x] = c.score;
    }
    corners
        .iter()
        .copied()
        .filter(|c| {
            let idx = c.y * w + c.x;
            let before = [idx - w - 1, idx - w, idx - w + 1, idx - 1];
            let after = [idx + 1, idx + w - 1, idx + w, idx + w + 1];
            before.iter().all(|&n| map[n] < c.score) && after.iter().all(|&n| map[n] <= c.score)
        })
        .collect()
}

/// Harris response of the 7×7 Sobel structure tensor at level pixel (x, y).
fn harris(level: &Level, x: usize, y: usize) -> f32 {
    let (w, img) = (level.w as isize, &level.img);
    let px = |i: isize| i32::from(img[i as usize]);
    let (mut sxx, mut syy, mut sxy) = (0i64, 0i64, 0i64);
    for dy in -HARRIS_HALF..=HARRIS_HALF {
        let row = (y as isize + dy as isize) * w + x as isize;
        for dx in -HARRIS_HALF..=HARRIS_HALF {
            let i = row + dx as isize;
            let gx = px(i - w + 1) + 2 * px(i + 1) + px(i + w + 1)
                - px(i - w - 1)
                - 2 * px(i - 1)
                - px(i + w - 1);
            let gy = px(i + w - 1) + 2 * px(i + w) + px(i + w + 1)
                - px(i - w - 1)
                - 2 * px(i - w)
                - px(i - w + 1);
            sxx += i64::from(gx * gx);
            syy += i64::from(gy * gy);
            sxy += i64::from(gx * gy);
        }
    }
    // Sobel is 8× the derivative; express gradients in intensity/255 per pixel.
    let norm = 1.0 / (8.0 * 255.0f64).powi(2);
    let (a, b, c) = (sxx as f64 * norm, syy as f64 * norm, sxy as f64 * norm);
    (a * b - c * c - f64::from(HARRIS_K) * (a + b) * (a + b)) as f32
}

/// Level-pixel ranges [start, end) of the grid cells along one axis of `n` level pixels, inside
/// the border; a pixel belongs to the cell holding its full-resolution centre. Empty cells have
/// start ≥ end.
fn cell_ranges(n: usize, scale: f32, full: f32, cells: usize) -> Vec<(usize, usize)> {
    let mut ranges = vec![(usize::MAX, 0); cells];
    for i in BORDER..n - BORDER {
        let c = (((i as f32 + 0.5) * scale * cells as f32 / full) as usize).min(cells - 1);
        ranges[c] = (ranges[c].0.min(i), i + 1);
    }
    ranges
}

/// Up to `quota` corners of one level, spread over the grid: each cell contributes its
/// best-Harris FAST corners (re-detected with a lower threshold where the cell has too few), and
/// leftover slots go to the best remaining corners anywhere.
fn select(level: &Level, quota: usize, opts: &OrbOptions, full: (f32, f32)) -> Vec<Ranked> {
    if quota == 0 {
        return Vec::new();
    }
    let (gx, gy) = (opts.grid.0.max(1) as usize, opts.grid.1.max(1) as usize);
    let (xs, ys) = (
        cell_ranges(level.w, level.sx, full.0, gx),
        cell_ranges(level.h, level.sy, full.1, gy),
    );
    let inner = Rect {
        x0: BORDER,
        x1: level.w - BORDER,
        y0: BORDER,
        y1: level.h - BORDER,
    };
    let mut map = vec![0u8; level.w * level.h];
    let mut cells: Vec<Vec<Corner>> = vec![Vec::new(); gx * gy];
    for c in non_max_suppression(&mut map, level.w, &fast9(level, opts.fast_threshold, inner)) {
        let cx = xs
            .iter()
            .position(|r| (r.0..r.1).contains(&c.x))
            .unwrap_or(0);
        let cy = ys
            .iter()
            .position(|r| (r.0..r.1).contains(&c.y))
            .unwrap_or(0);
        cells[cy * gx + cx].push(c);
    }
    let per_cell = ((quota as f32 * CELL_SHARE) as usize).div_ceil(gx * gy);
    let low = opts.fast_threshold.min(LOW_FAST_THRESHOLD);
    let mut chosen = Vec::new();
    let mut spare = Vec::new();
    for (k, cell) in cells.iter_mut().enumerate() {
        let ((x0, x1), (y0, y1)) = (xs[k % gx], ys[k / gx]);
        if cell.len() < per_cell && low < opts.fast_threshold && x0 < x1 && y0 < y1 {
            let rect = Rect { x0, x1, y0, y1 };
            *cell = non_max_suppression(&mut map, level.w, &fast9(level, low, rect));
        }
        let mut ranked: Vec<Ranked> = cell
            .iter()
            .map(|&corner| Ranked {
                corner,
                response: harris(level, corner.x, corner.y),
            })
            .collect();
        sort_by_response(&mut ranked);
        spare.extend(ranked.split_off(per_cell.min(ranked.len())));
        chosen.extend(ranked);
    }
    sort_by_response(&mut chosen);
    chosen.truncate(quota);
    if chosen.len() < quota {
        sort_by_response(&mut spare);
        spare.truncate(quota - chosen.len());
        chosen.extend(spare);
    }
    chosen
}

/// Strongest first; ties (and NaN-free equal responses) keep a position-based order.
fn sort_by_response(v: &mut [Ranked]) {
    v.sort_by(|a, b| {
        b.response
            .total_cmp(&a.response)
            .then((a.corner.y, a.corner.x).cmp(&(b.corner.y, b.corner.x)))
    });
}

/// Half-widths of the orientation disc: row dy spans |dx| ≤ `DISC[|dy|]` (dx² + dy² ≤ r²).
const DISC: [usize; PATCH_RADIUS as usize + 1] = disc_half_widths();

const fn disc_half_widths() -> [usize; PATCH_RADIUS as usize + 1] {
    let r = PATCH_RADIUS as usize;
    let mut out = [0; PATCH_RADIUS as usize + 1];
    let mut dy = 0;
    while dy <= r {
        let mut u = 0;
        while (u + 1) * (u + 1) + dy * dy <= r * r {
            u += 1;
        }
        out[dy] = u;
        dy += 1;
    }
    out
}

/// Intensity-centroid orientation of the disc of radius [`PATCH_RADIUS`] around (x, y).
fn orientation(level: &Level, x: usize, y: usize) -> f32 {
    let (w, img) = (level.w, &level.img);
    let (mut m10, mut m01) = (0i32, 0i32);
    for dy in -PATCH_RADIUS..=PATCH_RADIUS {
        let half = DISC[dy.unsigned_abs() as usize];
        let start = (y as isize + dy as isize) as usize * w + x - half;
        let (mut sum, mut moment) = (0i32, 0i32);
        for (k, &v) in img[start..=start + 2 * half].iter().enumerate() {
            sum += i32::from(v);
            moment += k as i32 * i32::from(v);
        }
        m10 += moment - half as i32 * sum;
        m01 += dy * sum;
    }
    (m01 as f32).atan2(m10 as f32)
}

/// The fixed 256-test BRIEF pattern: pairs of points (x1, y1, x2, y2) drawn from an isotropic
/// Gaussian around the patch centre, inside [`PATTERN_MAX_RADIUS`].
fn pattern() -> &'static [[f32; 4]; 256] {
    static PATTERN: OnceLock<[[f32; 4]; 256]> = OnceLock::new();
    PATTERN.get_or_init(|| {
        let mut rng = ChaCha8Rng::seed_from_u64(PATTERN_SEED);
        std::array::from_fn(|_| {
            loop {
                let (a, b) = (gaussian_point(&mut rng), gaussian_point(&mut rng));
                if (a.0 - b.0).hypot(a.1 - b.1) >= PATTERN_MIN_LENGTH {
                    break [a.0, a.1, b.0, b.1];
                }
            }
        })
    })
}

/// A point from N(0, [`PATTERN_SIGMA`]²·I) truncated to the pattern disc (Box–Muller).
fn gaussian_point(rng: &mut ChaCha8Rng) -> (f32, f32) {
    loop {
        let (u1, u2): (f32, f32) = (rng.random(), rng.random());
        let r = PATTERN_SIGMA * (-2.0 * (1.0 - u1).ln()).sqrt();
        let (s, c) = (TAU * u2).sin_cos();
        if r <= PATTERN_MAX_RADIUS {
            return (r * c, r * s);
        }
    }
}

/// A pattern point rotated into one angle bin: the pixel offset of the top-left of its 2×2
/// bilinear neighbourhood and the fractional position inside it in 1/16 pixel.
#[derive(Clone, Copy, Default)]
struct Tap {
    dx: i8,
    dy: i8,
    fx: u8,
    fy: u8,
}

/// The pattern rotated to each of [`ANGLE_BINS`] angles, bin k at k·2π/ANGLE_BINS; each test
/// is a pair of taps.
fn steered_patterns() -> &'static [[[Tap; 2]; 256]] {
    static TABLES: OnceLock<Vec<[[Tap; 2]; 256]>> = OnceLock::new();
    TABLES.get_or_init(|| {
        (0..ANGLE_BINS)
            .map(|k| {
                let (s, c) = (k as f32 * TAU / ANGLE_BINS as f32).sin_cos();
                let tap = |px: f32, py: f32| {
                    // +64 keeps coordinates positive so truncation is floor.
                    let (x, y) = (c * px - s * py + 64.0, s * px + c * py + 64.0);
                    let (ix, iy) = (x as i32, y as i32);
                    let frac = |v: f32, i: i32| ((v - i as f32) * 16.0).round() as i32;
                    let (mut fx, mut fy) = (frac(x, ix), frac(y, iy));
                    let (mut ix, mut iy) = (ix - 64, iy - 64);
                    if fx == 16 {
                        (ix, fx) = (ix + 1, 0);
                    }
                    if fy == 16 {
                        (iy, fy) = (iy + 1, 0);
                    }
                    Tap {
                        dx: ix as i8,
                        dy: iy as i8,
                        fx: fx as u8,
                        fy: fy as u8,
                    }
                };
                pattern().map(|p| [tap(p[0], p[1]), tap(p[2], p[3])])
            })
            .collect()
    })
}

/// Steered BRIEF: the pattern rotated to the nearest angle bin, tests on the bilinearly
/// sampled smoothed level image.
fn describe(level: &Level, x: usize, y: usize, angle: f32) -> [u64; 4] {
    let (w, img) = (level.w, &level.smooth);
    let centre = (y * w + x) as isize;
    let bins = ANGLE_BINS as f32;
    let bin = ((angle.rem_euclid(TAU) / TAU * bins).round() as usize) % ANGLE_BINS;
    let sample = |t: Tap| {
        let i = (centre + isize::from(t.dy) * w as isize + isize::from(t.dx)) as usize;
        let px = |k: usize| i32::from(img[k]);
        let (fx, fy) = (i32::from(t.fx), i32::from(t.fy));
        let top = 16 * px(i) + fx * (px(i + 1) - px(i));
        let bottom = 16 * px(i + w) + fx * (px(i + w + 1) - px(i + w));
        16 * top + fy * (bottom - top)
    };
    let mut d = [0u64; 4];
    for (k, [a, b]) in steered_patterns()[bin].iter().enumerate() {
        if sample(*a) < sample(*b) {
            d[k / 64] |= 1 << (k % 64);
        }
    }
    d
}

/// Hamming distance between two 256-bit descriptors.
pub fn hamming(a: &[u64; 4], b: &[u64; 4]) -> u32 {
    (a[0] ^ b[0]).count_ones()
        + (a[1] ^ b[1]).count_ones()
        + (a[2] ^ b[2]).count_ones()
        + (a[3] ^ b[3]).count_ones()
}

/// Brute-force Hamming matching of `a` against `b`: index pairs (into `a`, into `b`), sorted by
/// the index into `a`, whose nearest neighbour is within `max_distance`, passes the ratio test
/// against the second nearest in `b`, and (if `mutual`) is also the nearest from `b`'s side.
pub fn match_features(a: &Features, b: &Features, opts: &MatchOptions) -> Vec<(usize, usize)> {
    let mut col_best = vec![(u32::MAX, usize::MAX); b.descriptors.len()];
    let mut row_best = Vec::with_capacity(a.descriptors.len());
    let mut dists = vec![0u32; b.descriptors.len()];
    for (i, da) in a.descriptors.iter().enumerate() {
        for (d, db) in dists.iter_mut().zip(&b.descriptors) {
            *d = hamming(da, db);
        }
        let (mut d1, mut j1, mut d2) = (u32::MAX, usize::MAX, u32::MAX);
        for (j, (&d, col)) in dists.iter().zip(col_best.iter_mut()).enumerate() {
            if d < d1 {
                (d2, d1, j1) = (d1, d, j);
            } else if d < d2 {
                d2 = d;
            }
            if d < col.0 {
                *col = (d, i);
            }
        }
        row_best.push((d1, j1, d2));
    }
    row_best
        .iter()
        .enumerate()
        .filter(|&(i, &(d1, j1, d2))| {
            j1 != usize::MAX
                && d1 <= opts.max_distance
                && (d2 == u32::MAX || (d1 as f32) < opts.ratio * d2 as f32)
                && (!opts.mutual || col_best[j1].1 == i)
        })
        .map(|(i, &(_, j1, _))| (i, j1))
        .collect()
}

#[cfg(all(test, not(target_arch = "wasm32")))]
mod tests {
    use super::super::pose::Pose;
    use super::*;
    use nalgebra::{Matrix3, Vector3};

    fn load(name: &str) -> GrayImage {
        let path = format!("{}/tests/data/features/{name}", env!("CARGO_MANIFEST_DIR"));
        image::open(&path)
            .unwrap_or_else(|e| panic!("{path}: {e}"))
            .to_luma8()
    }

    /// A similarity warp `p' = scale · R(angle) · (p − c) + c'` about the image centres, onto a
    /// canvas holding the whole warped image (black outside).
    struct Warp {
        scale: f32,
        cos: f32,
        sin: f32,
        c: (f32, f32),
        c_out: (f32, f32),
    }

    impl Warp {
        fn new(img: &GrayImage, angle_deg: f32, scale: f32) -> (Warp, u32, u32) {
            let (w, h) = (img.width() as f32, img.height() as f32);
            let (sin, cos) = angle_deg.to_radians().sin_cos();
            let ow = (scale * (cos.abs() * w + sin.abs() * h)).round();
            let oh = (scale * (sin.abs() * w + cos.abs() * h)).round();
            let warp = Warp {
                scale,
                cos,
                sin,
                c: (w / 2.0, h / 2.0),
                c_out: (ow / 2.0, oh / 2.0),
            };
            (warp, ow as u32, oh as u32)
        }

        fn forward(&self, x: f32, y: f32) -> (f32, f32) {
            let (dx, dy) = (x - self.c.0, y - self.c.1);
            (
                self.c_out.0 + self.scale * (self.cos * dx - self.sin * dy),
                self.c_out.1 + self.scale * (self.sin * dx + self.cos * dy),
            )
        }

        fn inverse(&self, x: f32, y: f32) -> (f32, f32) {
            let (dx, dy) = (
                (x - self.c_out.0) / self.scale,
                (y - self.c_out.1) / self.scale,
            );
            (
                self.c.0 + self.cos * dx + self.sin * dy,
                self.c.1 - self.sin * dx + self.cos * dy,
            )
        }
    }

    fn bilinear(img: &GrayImage, x: f32, y: f32) -> u8 {
        let (u, v) = (x - 0.5, y - 0.5);
        let (w, h) = (img.width() as f32, img.height() as f32);
        if u < 0.0 || v < 0.0 || u > w - 1.0 || v > h - 1.0 {
            return 0;
        }
        let (x0, y0) = (u.floor(), v.floor());
        let (fx, fy) = (u - x0, v - y0);
        let px = |x: f32, y: f32| {
            let (x, y) = (
                (x as u32).min(img.width() - 1),
                (y as u32).min(img.height() - 1),
            );
            f32::from(img.get_pixel(x, y)[0])
        };
        let top = px(x0, y0) * (1.0 - fx) + px(x0 + 1.0, y0) * fx;
        let bottom = px(x0, y0 + 1.0) * (1.0 - fx) + px(x0 + 1.0, y0 + 1.0) * fx;
        (top * (1.0 - fy) + bottom * fy).round() as u8
    }

    fn warp(img: &GrayImage, angle_deg: f32, scale: f32) -> (GrayImage, Warp) {
        let (t, w, h) = Warp::new(img, angle_deg, scale);
        let out = GrayImage::from_fn(w, h, |i, j| {
            let (x, y) = t.inverse(i as f32 + 0.5, j as f32 + 0.5);
            image::Luma([bilinear(img, x, y)])
        });
        (out, t)
    }

    /// (matches, fraction of matches within 2 px of the true warp).
    fn warp_agreement(img: &GrayImage, angle_deg: f32, scale: f32) -> (usize, f32) {
        let (warped, t) = warp(img, angle_deg, scale);
        let opts = OrbOptions::default();
        let (a, b) = (orb(img, &opts), orb(&warped, &opts));
        let matches = match_features(&a, &b, &MatchOptions::default());
        let good = matches
            .iter()
            .filter(|&&(i, j)| {
                let (ka, kb) = (a.keypoints[i], b.keypoints[j]);
                let (x, y) = t.forward(ka.x, ka.y);
                (x - kb.x).hypot(y - kb.y) < 2.0
            })
            .count();
        (matches.len(), good as f32 / matches.len().max(1) as f32)
    }

    fn assert_invariant(name: &str) {
        let img = load(name);
        for (angle, scale) in [
            (30.0, 1.0),
            (90.0, 1.0),
            (180.0, 1.0),
            (0.0, 1.3),
            (-25.0, 0.8),
        ] {
            let (n, ratio) = warp_agreement(&img, angle, scale);
            eprintln!(
                "{name} {angle}° ×{scale}: {n} matches, {:.1}% within 2 px",
                ratio * 100.0
            );
            assert!(n >= 200, "{name} {angle}° ×{scale}: only {n} matches");
            assert!(
                ratio >= 0.7,
                "{name} {angle}° ×{scale}: inlier ratio {ratio}"
            );
        }
    }

    #[test]
    fn photo_matches_survive_rotation_and_scale() {
        assert_invariant("photo.jpg");
    }

    #[test]
    fn synthetic_frame_matches_survive_rotation_and_scale() {
        assert_invariant("orbit-000.jpg");
    }

    /// World-to-camera pose from a camera centre and its right/down/forward axes.
    fn camera(c: [f64; 3], right: [f64; 3], down: [f64; 3], forward: [f64; 3]) -> Pose {
        let r = Matrix3::from_rows(&[
            Vector3::from(right).transpose(),
            Vector3::from(down).transpose(),
            Vector3::from(forward).transpose(),
        ]);
        Pose::from_center(r, Vector3::from(c))
    }

    #[test]
    fn consecutive_orbit_frames_match_along_epipolar_lines() {
        // Exact cameras of frames 0 and 1 of the synthetic orbit (seed 2), 22.5° apart.
        let f = 554.2562584220408;
        let k = Matrix3::new(f, 0.0, 320.0, 0.0, f, 240.0, 0.0, 0.0, 1.0);
        let p0 = camera(
            [-123.68996339403714, -216.19858727117685, 300.0],
            [0.7988715573802235, -0.601501649880444, 0.0],
            [
                -0.4859651255025931,
                -0.6454241924687932,
                -0.5892923795292581,
            ],
            [0.3544603385488215, 0.47076892098683615, -0.8079198545825848],
        );
        let p1 = camera(
            [-171.65562141739653, -155.62945909560628, 292.0],
            [0.5078763650194922, -0.8614299726934207, 0.0],
            [-0.6945121040607874, -0.4094659972993136, -0.591599978337336],
            [0.5096219531845596, 0.30045964654357654, -0.8062316451437909],
        );
        let rel = p1.compose(&p0.inverse());
        let tx = rel.t.cross_matrix();
        let k_inv = k.try_inverse().expect("K is invertible");
        let fundamental = k_inv.transpose() * tx * rel.r * k_inv;

        let opts = OrbOptions::default();
        let (a, b) = (
            orb(&load("orbit-000.jpg"), &opts),
            orb(&load("orbit-001.jpg"), &opts),
        );
        let epi = |i: usize, j: usize| {
            let (ka, kb) = (a.keypoints[i], b.keypoints[j]);
            let xa = Vector3::new(f64::from(ka.x), f64::from(ka.y), 1.0);
            let xb = Vector3::new(f64::from(kb.x), f64::from(kb.y), 1.0);
            let line = fundamental * xa;
            (xb.dot(&line)).abs() / line.x.hypot(line.y)
        };
        let matches = match_features(&a, &b, &MatchOptions::default());
        let good = matches.iter().filter(|&&(i, j)| epi(i, j) < 2.0).count();
        let ratio = good as f32 / matches.len().max(1) as f32;
        eprintln!(
            "orbit 0→1: {} matches, {:.1}% within 2 px of epipolar line",
            matches.len(),
            ratio * 100.0
        );
        assert!(matches.len() >= 300, "only {} matches", matches.len());
        assert!(ratio >= 0.8, "epipolar inlier ratio {ratio}");
    }

    #[test]
    fn degenerate_images_give_no_features() {
        let opts = OrbOptions::default();
        let cases = [
            GrayImage::new(0, 0),
            GrayImage::new(0, 50),
            GrayImage::new(640, 480),
            GrayImage::from_pixel(640, 480, image::Luma([200])),
            GrayImage::from_fn(8, 8, |x, y| image::Luma([((x * 37 + y * 91) % 256) as u8])),
            GrayImage::from_fn(32, 200, |x, y| {
                image::Luma([((x * 37 + y * 91) % 256) as u8])
            }),
        ];
        for img in &cases {
            let f = orb(img, &opts);
            assert!(
                f.keypoints.is_empty() && f.descriptors.is_empty(),
                "{:?}",
                img.dimensions()
            );
        }
        let real = orb(&load("photo.jpg"), &opts);
        let empty = Features::default();
        assert!(match_features(&empty, &real, &MatchOptions::default()).is_empty());
        assert!(match_features(&real, &empty, &MatchOptions::default()).is_empty());
    }

    #[test]
    fn bad_options_do_not_panic() {
        let img = load("orbit-000.jpg");
        let huge = OrbOptions {
            max_features: usize::MAX,
            ..OrbOptions::default()
        };
        assert!(!orb(&img, &huge).keypoints.is_empty());
        let zero = OrbOptions {
            max_features: 0,
            ..OrbOptions::default()
        };
        assert!(orb(&img, &zero).keypoints.is_empty());
        let odd = OrbOptions {
            levels: 0,
            scale_factor: f32::NAN,
            fast_threshold: 255,
            grid: (0, 0),
            ..OrbOptions::default()
        };
        let f = orb(&img, &odd);
        assert!(f.keypoints.iter().all(|k| k.octave == 0));
        let nan = MatchOptions {
            ratio: f32::NAN,
            ..MatchOptions::default()
        };
        assert!(match_features(&f, &f, &nan).is_empty());
    }

    #[test]
    fn features_are_bounded_spread_and_deterministic() {
        let img = load("photo.jpg");
        let opts = OrbOptions::default();
        let f = orb(&img, &opts);
        assert_eq!(f, orb(&img, &opts));
        assert_eq!(f.keypoints.len(), f.descriptors.len());
        assert!(f.keypoints.len() <= opts.max_features);
        assert!(
            f.keypoints.len() >= opts.max_features * 9 / 10,
            "{}",
            f.keypoints.len()
        );
        let (gx, gy) = opts.grid;
        let mut occupied = vec![false; (gx * gy) as usize];
        for k in &f.keypoints {
            assert!(k.x > 0.0 && k.x < 640.0 && k.y > 0.0 && k.y < 480.0);
            let (cx, cy) = (
                (k.x / 640.0 * gx as f32) as u32,
                (k.y / 480.0 * gy as f32) as u32,
            );
            occupied[(cy * gx + cx) as usize] = true;
        }
        let filled = occupied.iter().filter(|&&o| o).count();
        assert_eq!(
            filled,
            occupied.len(),
            "only {filled} grid cells have features"
        );
        let octaves = f.keypoints.iter().map(|k| k.octave).max().unwrap_or(0);
        assert!(octaves >= 6, "coarsest octave {octaves}");
    }

    #[test]
    fn self_match_is_identity() {
        let f = orb(&load("orbit-000.jpg"), &OrbOptions::default());
        let m = match_features(&f, &f, &MatchOptions::default());
        assert!(
            m.len() >= f.keypoints.len() * 9 / 10,
            "{} of {}",
            m.len(),
            f.keypoints.len()
        );
        assert!(m.iter().all(|&(i, j)| i == j));
    }

    #[test]
    fn pattern_is_inside_patch_and_unbiased() {
        let p = pattern();
        for t in p {
            assert!(
                t[0].hypot(t[1]) <= PATTERN_MAX_RADIUS && t[2].hypot(t[3]) <= PATTERN_MAX_RADIUS
            );
            assert!((t[0] - t[2]).hypot(t[1] - t[3]) >= PATTERN_MIN_LENGTH);
        }
        let mean_x = p.iter().map(|t| t[0] + t[2]).sum::<f32>() / 512.0;
        let mean_y = p.iter().map(|t| t[1] + t[3]).sum::<f32>() / 512.0;
        assert!(
            mean_x.abs() < 1.0 && mean_y.abs() < 1.0,
            "{mean_x} {mean_y}"
        );
        let var = p.iter().map(|t| t[0] * t[0] + t[1] * t[1]).sum::<f32>() / 256.0 / 2.0;
        assert!((var.sqrt() - PATTERN_SIGMA).abs() < 1.5, "σ {}", var.sqrt());
    }
}
