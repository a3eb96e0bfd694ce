//! The scale pyramid: bilinear resampling and the Gaussian smoothing before description.

use super::*;

/// The image pyramid; each level is bilinearly resampled from the previous one. Levels too
/// small to hold a patch are dropped.
pub(super) fn build_pyramid(gray: &GrayImage, opts: &OrbOptions) -> Vec<Level> {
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
