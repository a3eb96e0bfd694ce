//! Image-side localisation: rotation-aware retrieval descriptors ([`descriptor`]) and fine
//! similarity alignment ([`align`]) of a bird's-eye view (BEV) raster to north-up satellite tiles.
//!
//! Coordinates are continuous pixel coordinates: pixel (i, j) covers [i, i+1)×[j, j+1), so its
//! centre is (i+0.5, j+0.5) and a downsampling by a factor f maps x to x/f exactly.

pub mod align;
pub mod descriptor;
pub mod keypoints;
pub mod learned;

pub use align::{Alignment, RIVAL_SHARE, align, align_with_alternatives, alternatives, verify};
pub use descriptor::{FeatureMap, features, pool, query_descriptors, similarity, tile_descriptor};

use image::RgbImage;

/// A rasterised bird's-eye view: colours plus a validity mask.
#[derive(Clone, serde::Serialize, serde::Deserialize)]
pub struct Raster {
    /// Colours; pixels whose mask is false carry no information.
    #[serde(with = "crate::par::rgb")]
    pub rgb: RgbImage,
    /// Row-major, `width × height` entries, true = the pixel was observed.
    pub mask: Vec<bool>,
}

impl Raster {
    /// A raster whose every pixel is valid.
    pub fn full(rgb: RgbImage) -> Raster {
        let n = rgb.width() as usize * rgb.height() as usize;
        Raster {
            rgb,
            mask: vec![true; n],
        }
    }

    /// The mask when it has one entry per pixel.
    fn checked_mask(&self) -> Option<&[bool]> {
        let n = self.rgb.width() as usize * self.rgb.height() as usize;
        (self.mask.len() == n).then_some(self.mask.as_slice())
    }
}

/// A single-channel f32 image, row-major.
#[derive(Clone, serde::Serialize, serde::Deserialize)]
pub(crate) struct Plane {
    pub w: usize,
    pub h: usize,
    pub data: Vec<f32>,
}

impl Plane {
    pub fn new(w: usize, h: usize) -> Plane {
        Plane {
            w,
            h,
            data: vec![0.0; w * h],
        }
    }

    #[inline]
    pub fn at(&self, x: usize, y: usize) -> f32 {
        self.data[y * self.w + x]
    }

    /// Bilinear sample at continuous coordinates (pixel centres at +0.5); `None` outside.
    #[inline]
    pub fn sample(&self, x: f32, y: f32) -> Option<f32> {
        let fx = x - 0.5;
        let fy = y - 0.5;
        if !(fx >= 0.0 && fy >= 0.0) {
            return None;
        }
        let x0 = fx as usize;
        let y0 = fy as usize;
        if x0 + 1 >= self.w || y0 + 1 >= self.h {
            return None;
        }
        let ax = fx - x0 as f32;
        let ay = fy - y0 as f32;
        let i = y0 * self.w + x0;
        let d = &self.data;
        let top = d[i] + ax * (d[i + 1] - d[i]);
        let bot = d[i + self.w] + ax * (d[i + self.w + 1] - d[i + self.w]);
        Some(top + ay * (bot - top))
    }
}

/// Separable Gaussian blur (σ in pixels) with clamped borders; σ ≤ 0 copies.
pub(crate) fn blur(p: &Plane, sigma: f32) -> Plane {
    if sigma.is_nan() || sigma <= 0.0 || p.w == 0 || p.h == 0 {
        return p.clone();
    }
    let r = (3.0 * sigma).ceil() as isize;
    let k: Vec<f32> = (-r..=r)
        .map(|i| (-(i * i) as f32 / (2.0 * sigma * sigma)).exp())
        .collect();
    let sum: f32 = k.iter().sum();
    let k: Vec<f32> = k.iter().map(|v| v / sum).collect();
    let (w, h) = (p.w as isize, p.h as isize);
    let mut tmp = Plane::new(p.w, p.h);
    let mut padded = vec![0.0f32; p.w + 2 * r as usize];
    for y in 0..h as usize {
        let row = &p.data[y * p.w..(y + 1) * p.w];
        for (i, v) in padded.iter_mut().enumerate() {
            *v = row[(i as isize - r).clamp(0, w - 1) as usize];
        }
        let dst = &mut tmp.data[y * p.w..(y + 1) * p.w];
        for (j, kv) in k.iter().enumerate() {
            for (d, s) in dst.iter_mut().zip(&padded[j..j + p.w]) {
                *d += kv * s;
            }
        }
    }
    let mut out = Plane::new(p.w, p.h);
    for y in 0..h {
        for (j, kv) in k.iter().enumerate() {
            let yy = (y + j as isize - r).clamp(0, h - 1);
            let src = &tmp.data[(yy * w) as usize..((yy + 1) * w) as usize];
            let dst = &mut out.data[(y * w) as usize..((y + 1) * w) as usize];
            for (d, s) in dst.iter_mut().zip(src) {
                *d += kv * s;
            }
        }
    }
    out
}

/// A multi-channel image with a per-pixel weight, 1 = observed, 0 = unobserved (channel
/// values are 0 there, so they are also "premultiplied" by the weight).
#[derive(Clone, serde::Serialize, serde::Deserialize)]
pub(crate) struct Weighted {
    pub chans: Vec<Plane>,
    pub weight: Plane,
}

/// Splits an RGB image into three [0, 1] planes with the mask as weight.
pub(crate) fn to_weighted(img: &RgbImage, mask: Option<&[bool]>) -> Weighted {
    let (w, h) = (img.width() as usize, img.height() as usize);
    let mut chans = vec![Plane::new(w, h), Plane::new(w, h), Plane::new(w, h)];
    let mut weight = Plane::new(w, h);
    for (i, px) in img.pixels().enumerate() {
        let valid = mask.is_none_or(|m| m.get(i).copied().unwrap_or(false));
        if valid {
            for c in 0..3 {
                chans[c].data[i] = px[c] as f32 / 255.0;
            }
            weight.data[i] = 1.0;
        }
    }
    Weighted { chans, weight }
}

/// Downsamples by `factor` ≥ 1 (output pixel ≈ input area of side `factor`) with
/// normalised convolution, so unobserved pixels do not bleed into observed ones: repeated
/// weighted 2×2 averaging, then a blurred bilinear resample for the remaining factor.
/// Output pixels whose observed fraction is below one half get weight 0 and value 0.
pub(crate) fn downsample(img: &Weighted, factor: f32) -> Weighted {
    let mut f = if factor.is_finite() {
        factor.max(1.0)
    } else {
        1.0
    };
    let mut cur = Weighted {
        chans: img.chans.clone(),
        weight: img.weight.clone(),
    };
    while f >= 2.0 && cur.weight.w >= 2 && cur.weight.h >= 2 {
        cur = halve(&cur);
        f /= 2.0;
    }
    let (w, h) = (cur.weight.w, cur.weight.h);
    let ow = ((w as f32 / f).ceil() as usize).max(1);
    let oh = ((h as f32 / f).ceil() as usize).max(1);
    let sigma = 0.45 * (f * f - 1.0).max(0.0).sqrt();
    let resample = |p: &Plane| {
        if f <= 1.0 {
            return p.clone();
        }
        let b = blur(p, sigma);
        let mut out = Plane::new(ow, oh);
        for y in 0..oh {
            let sy = (y as f32 + 0.5) * f;
            for x in 0..ow {
                let sx = (x as f32 + 0.5) * f;
                if sx <= w as f32 && sy <= h as f32 {
                    out.data[y * ow + x] = sample_clamped(&b, sx, sy);
                }
            }
        }
        out
    };
    let mut weight = resample(&cur.weight);
    let chans = cur
        .chans
        .iter()
        .map(|c| {
            let mut out = resample(c);
            for (v, wv) in out.data.iter_mut().zip(&weight.data) {
                *v = if *wv >= 0.5 { *v / wv } else { 0.0 };
            }
            out
        })
        .collect();
    for v in weight.data.iter_mut() {
        *v = if *v >= 0.5 { 1.0 } else { 0.0 };
    }
    Weighted { chans, weight }
}

/// 2×2 averaging of premultiplied channels and weights.
fn halve(img: &Weighted) -> Weighted {
    let (w, h) = (img.weight.w / 2, img.weight.h / 2);
    let sw = img.weight.w;
    let half = |p: &Plane| {
        let mut out = Plane::new(w, h);
        for y in 0..h {
            for x in 0..w {
                let i = 2 * y * sw + 2 * x;
                let d = &p.data;
                out.data[y * w + x] = 0.25 * (d[i] + d[i + 1] + d[i + sw] + d[i + sw + 1]);
            }
        }
        out
    };
    Weighted {
        chans: img.chans.iter().map(half).collect(),
        weight: half(&img.weight),
    }
}

/// Bilinear sample with coordinates clamped into the image.
#[inline]
pub(crate) fn sample_clamped(p: &Plane, x: f32, y: f32) -> f32 {
    let fx = (x - 0.5).clamp(0.0, (p.w - 1) as f32);
    let fy = (y - 0.5).clamp(0.0, (p.h - 1) as f32);
    let x0 = (fx as usize).min(p.w.saturating_sub(2));
    let y0 = (fy as usize).min(p.h.saturating_sub(2));
    let x1 = (x0 + 1).min(p.w - 1);
    let y1 = (y0 + 1).min(p.h - 1);
    let ax = fx - x0 as f32;
    let ay = fy - y0 as f32;
    let top = p.at(x0, y0) + ax * (p.at(x1, y0) - p.at(x0, y0));
    let bot = p.at(x0, y1) + ax * (p.at(x1, y1) - p.at(x0, y1));
    top + ay * (bot - top)
}

/// Grey value of the observed pixels normalised to local zero mean and unit contrast
/// (Gaussian window σ = `sigma`), 0 where unobserved; robust to gain, gamma and haze.
pub(crate) fn normalised_grey(img: &Weighted, sigma: f32) -> Plane {
    let w = img.weight.w;
    let h = img.weight.h;
    let mut g = Plane::new(w, h);
    for i in 0..w * h {
        let m = img.weight.data[i];
        let v = (img.chans[0].data[i] + img.chans[1].data[i] + img.chans[2].data[i]) / 3.0;
        g.data[i] = m * v;
    }
    let wb = blur(&img.weight, sigma);
    let mb = blur(&g, sigma);
    let mut sq = g.clone();
    for v in sq.data.iter_mut() {
        *v *= *v;
    }
    let sb = blur(&sq, sigma);
    let mut out = Plane::new(w, h);
    for i in 0..w * h {
        let ww = wb.data[i];
        if img.weight.data[i] <= 0.0 || ww < 1e-3 {
            continue;
        }
        let mean = mb.data[i] / ww;
        let var = (sb.data[i] / ww - mean * mean).max(0.0);
        out.data[i] = (g.data[i] - mean) / (var.sqrt() + 0.02);
    }
    out
}

/// Central-difference gradient (gx, gy); zero where a neighbour is unobserved.
pub(crate) fn gradient(p: &Plane, weight: &Plane) -> (Plane, Plane) {
    let (w, h) = (p.w, p.h);
    let mut gx = Plane::new(w, h);
    let mut gy = Plane::new(w, h);
    for y in 1..h.saturating_sub(1) {
        for x in 1..w.saturating_sub(1) {
            let i = y * w + x;
            let wd = &weight.data;
            if wd[i - 1] * wd[i + 1] * wd[i - w] * wd[i + w] <= 0.0 {
                continue;
            }
            gx.data[i] = 0.5 * (p.data[i + 1] - p.data[i - 1]);
            gy.data[i] = 0.5 * (p.data[i + w] - p.data[i - w]);
        }
    }
    (gx, gy)
}

#[cfg(all(test, not(target_arch = "wasm32")))]
mod testdata;
