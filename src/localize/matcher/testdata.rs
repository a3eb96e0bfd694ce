//! Test fixtures: satellite mosaics shipped under `tests/data/matcher/` and pseudo-BEVs made
//! from them (appearance change, shadows, blur, JPEG, holes, random rotation and scale).

use image::{Rgb, RgbImage};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Tile side and gallery stride (pixels) of the shipped mosaics (5×5 tiles per scene).
pub const TILE: u32 = 512;
pub const STRIDE: u32 = 384;

/// A pseudo-BEV with its true transform `x_tile = scale·R(theta)·x_bev + t`.
pub struct PseudoBev {
    pub rgb: RgbImage,
    pub mask: Vec<bool>,
    pub theta: f64,
    pub scale: f64,
    pub t: [f64; 2],
}

/// Decodes an image file from the crate's test data folder.
pub fn load(name: &str) -> RgbImage {
    let path = format!("{}/tests/data/matcher/{name}", env!("CARGO_MANIFEST_DIR"));
    let bytes = std::fs::read(&path).expect("test data present");
    image::load_from_memory(&bytes)
        .expect("decodable")
        .to_rgb8()
}

/// The tile at grid cell (row, col) of a mosaic.
pub fn tile(mosaic: &RgbImage, row: u32, col: u32) -> RgbImage {
    image::imageops::crop_imm(mosaic, col * STRIDE, row * STRIDE, TILE, TILE).to_image()
}

/// All tiles of a mosaic whose side is `cells` tiles, row-major.
pub fn tiles(mosaic: &RgbImage, cells: u32) -> Vec<RgbImage> {
    (0..cells * cells)
        .map(|i| tile(mosaic, i / cells, i % cells))
        .collect()
}

/// A pseudo-BEV around the tile whose top-left corner is `origin` in `src`: it covers `cover`
/// tile sides, is rotated by a random θ and scaled by a random s ∈ [0.8, 1.25], its centre
/// lands within `jitter` tile pixels of the tile centre, and its appearance is degraded.
pub fn pseudo_bev(
    src: &RgbImage,
    origin: [f64; 2],
    cover: f64,
    jitter: f64,
    seed: u64,
) -> PseudoBev {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let theta = rng.random_range(0.0..std::f64::consts::TAU);
    let scale = (rng.random_range(0.8f64.ln()..1.25f64.ln())).exp();
    let side = TILE as f64;
    let n = (cover * side / scale).round() as u32;
    let (sn, cs) = theta.sin_cos();
    let c = n as f64 / 2.0;
    let j = [
        rng.random_range(-jitter..=jitter),
        rng.random_range(-jitter..=jitter),
    ];
    let t = [
        side / 2.0 + j[0] - scale * (cs * c - sn * c),
        side / 2.0 + j[1] - scale * (sn * c + cs * c),
    ];
    let src = image::imageops::blur(src, (0.5 * scale) as f32);
    let mut rgb = RgbImage::new(n, n);
    let mut mask = vec![true; (n * n) as usize];
    for y in 0..n {
        for x in 0..n {
            let (px, py) = (x as f64 + 0.5, y as f64 + 0.5);
            let tx = scale * (cs * px - sn * py) + t[0] + origin[0];
            let ty = scale * (sn * px + cs * py) + t[1] + origin[1];
            match bilinear(&src, tx, ty) {
                Some(v) => rgb.put_pixel(x, y, Rgb(v.map(|c| c.round().clamp(0.0, 255.0) as u8))),
                None => mask[(y * n + x) as usize] = false,
            }
        }
    }
    degrade(&mut rgb, &mut rng);
    punch_holes(&mut mask, n, &mut rng);
    for (i, p) in rgb.pixels_mut().enumerate() {
        if !mask[i] {
            *p = Rgb([0, 0, 0]);
        }
    }
    PseudoBev {
        rgb,
        mask,
        theta,
        scale,
        t,
    }
}

fn bilinear(img: &RgbImage, x: f64, y: f64) -> Option<[f64; 3]> {
    let (fx, fy) = (x - 0.5, y - 0.5);
    if fx < 0.0 || fy < 0.0 || fx >= (img.width() - 1) as f64 || fy >= (img.height() - 1) as f64 {
        return None;
    }
    let (x0, y0) = (fx as u32, fy as u32);
    let (ax, ay) = (fx - x0 as f64, fy - y0 as f64);
    let p = |dx, dy| img.get_pixel(x0 + dx, y0 + dy).0.map(|v| v as f64);
    let (a, b, c, d) = (p(0, 0), p(1, 0), p(0, 1), p(1, 1));
    Some([0, 1, 2].map(|k| {
        let top = a[k] + ax * (b[k] - a[k]);
        let bot = c[k] + ax * (d[k] - c[k]);
        top + ay * (bot - top)
    }))
}

/// Gamma, tint, contrast, haze, shadow polygons beside bright blobs, blur, noise and JPEG.
fn degrade(img: &mut RgbImage, rng: &mut ChaCha8Rng) {
    let (w, h) = (img.width() as f64, img.height() as f64);
    let gamma = rng.random_range(0.7..1.4);
    let gains = [0, 1, 2].map(|_| rng.random_range(0.8..1.2));
    let contrast = rng.random_range(0.7..1.1);
    let haze = rng.random_range(0.0..0.1);
    let shadow_dir = rng.random_range(0.0..std::f64::consts::TAU);
    let mut shadows = Vec::new();
    for _ in 0..rng.random_range(6..14) {
        let cx = rng.random_range(0.0..w);
        let cy = rng.random_range(0.0..h);
        let r = rng.random_range(0.02..0.06) * w;
        let len = rng.random_range(1.0..2.5) * r;
        shadows.push((cx, cy, r, len, rng.random_range(0.5..0.75)));
    }
    for (x, y, p) in img.enumerate_pixels_mut() {
        let (fx, fy) = (x as f64, y as f64);
        let mut factor = 1.0;
        for &(cx, cy, r, len, dark) in &shadows {
            let (dx, dy) = (fx - cx, fy - cy);
            if dx * dx + dy * dy < r * r {
                factor *= 1.25;
                continue;
            }
            let along = dx * shadow_dir.cos() + dy * shadow_dir.sin();
            let across = -dx * shadow_dir.sin() + dy * shadow_dir.cos();
            if along > 0.0 && along < len && across.abs() < r {
                factor *= dark;
            }
        }
        for k in 0..3 {
            let v = (p[k] as f64 / 255.0).powf(gamma) * gains[k] * factor;
            let v = 0.5 + contrast * (v - 0.5) + haze;
            p[k] = (v * 255.0).round().clamp(0.0, 255.0) as u8;
        }
    }
    let sigma = rng.random_range(1.0..2.0);
    *img = image::imageops::blur(img, sigma);
    for p in img.pixels_mut() {
        for k in 0..3 {
            let noise =
                (rng.random::<f64>() + rng.random::<f64>() + rng.random::<f64>() - 1.5) * 8.0;
            p[k] = (p[k] as f64 + noise).round().clamp(0.0, 255.0) as u8;
        }
    }
    let mut bytes = Vec::new();
    let quality = rng.random_range(60..85);
    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut bytes, quality)
        .encode_image(&*img)
        .expect("encodable");
    *img = image::load_from_memory(&bytes)
        .expect("decodable")
        .to_rgb8();
}

/// Marks an irregular outer border and elliptic blobs invalid until 10–30 % is invalid.
fn punch_holes(mask: &mut [bool], n: u32, rng: &mut ChaCha8Rng) {
    let c = n as f64 / 2.0;
    let (k, ph, amp) = (
        rng.random_range(2..6) as f64,
        rng.random_range(0.0..6.3),
        rng.random_range(0.02..0.08),
    );
    for y in 0..n {
        for x in 0..n {
            let (dx, dy) = (x as f64 + 0.5 - c, y as f64 + 0.5 - c);
            let r = (dx.abs().max(dy.abs())) / c;
            let limit = 0.97 - amp * (1.0 + (k * dy.atan2(dx) + ph).sin());
            if r > limit {
                mask[(y * n + x) as usize] = false;
            }
        }
    }
    let target = rng.random_range(0.1..0.3);
    let total = (n * n) as f64;
    while (mask.iter().filter(|&&m| !m).count() as f64) < target * total {
        let cx = rng.random_range(0.0..n as f64);
        let cy = rng.random_range(0.0..n as f64);
        let (a, b) = (
            rng.random_range(0.02..0.08) * n as f64,
            rng.random_range(0.02..0.08) * n as f64,
        );
        let rot = rng.random_range(0.0..3.2f64);
        let r = a.max(b).ceil() as i64;
        for y in (cy as i64 - r).max(0)..(cy as i64 + r).min(n as i64) {
            for x in (cx as i64 - r).max(0)..(cx as i64 + r).min(n as i64) {
                let (dx, dy) = (x as f64 - cx, y as f64 - cy);
                let u = dx * rot.cos() + dy * rot.sin();
                let v = -dx * rot.sin() + dy * rot.cos();
                if (u / a).powi(2) + (v / b).powi(2) < 1.0 {
                    mask[(y as u32 * n + x as u32) as usize] = false;
                }
            }
        }
    }
}
