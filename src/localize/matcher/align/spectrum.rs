//! FFTs and the log-polar phase correlation that proposes headings and scales.

use super::*;

/// 2-D FFT of a row-major `w × h` complex array in place.
pub(super) fn fft2(
    data: &mut [Cx],
    w: usize,
    h: usize,
    inverse: bool,
    planner: &mut FftPlanner<f32>,
) {
    fft2_rows(data, w, h, h, inverse, planner);
}

/// [`fft2`] of an array whose rows from `rows` on are zero (their row transforms are skipped).
pub(super) fn fft2_rows(
    data: &mut [Cx],
    w: usize,
    h: usize,
    rows: usize,
    inverse: bool,
    planner: &mut FftPlanner<f32>,
) {
    let (row_plan, col_plan) = if inverse {
        (planner.plan_fft_inverse(w), planner.plan_fft_inverse(h))
    } else {
        (planner.plan_fft_forward(w), planner.plan_fft_forward(h))
    };
    row_plan.process(&mut data[..rows.min(h) * w]);
    // Columns as rows of the transpose, all in one batch.
    let mut t = vec![Cx::new(0.0, 0.0); w * h];
    transpose::transpose(data, &mut t, w, h);
    col_plan.process(&mut t);
    transpose::transpose(&t, data, h, w);
}

/// Smallest size ≥ n of the form 2^a·3^b (fast FFT lengths).
fn fft_size(n: usize) -> usize {
    let mut best = usize::MAX;
    let mut p3 = 1;
    while p3 < 2 * n.max(1) {
        let mut v = p3;
        while v < n {
            v *= 2;
        }
        best = best.min(v);
        p3 *= 3;
    }
    best
}

/// Log-polar map of the log magnitude spectrum of an edge image (mean-removed, windowed).
fn log_polar(img: &EdgeImage, planner: &mut FftPlanner<f32>) -> Vec<f64> {
    let (w, h) = (img.w(), img.h());
    let n = fft_size(w.max(h));
    let mut data = vec![Cx::new(0.0, 0.0); n * n];
    let (mut sum, mut cnt) = (0.0, 0.0);
    for i in 0..w * h {
        if img.valid.data[i] > 0.0 {
            sum += img.edge.data[i] as f64;
            cnt += 1.0;
        }
    }
    let mean = if cnt > 0.0 { sum / cnt } else { 0.0 };
    let soft = blur(&img.valid, 2.0);
    for y in 0..h {
        let wy = (PI * (y as f64 + 0.5) / h as f64).sin();
        for x in 0..w {
            let i = y * w + x;
            let wx = (PI * (x as f64 + 0.5) / w as f64).sin();
            let m = (img.valid.data[i] * soft.data[i]) as f64;
            data[y * n + x].re = ((img.edge.data[i] as f64 - mean) * m * wx * wy) as f32;
        }
    }
    fft2_rows(&mut data, n, n, h, false, planner);
    let mag: Vec<f64> = data.iter().map(|c| (1.0 + c.norm() as f64).ln()).collect();
    let at = |kx: f64, ky: f64| {
        let (x0, y0) = (kx.floor(), ky.floor());
        let (ax, ay) = (kx - x0, ky - y0);
        let idx = |x: f64, y: f64| {
            let xi = (x as i64).rem_euclid(n as i64) as usize;
            let yi = (y as i64).rem_euclid(n as i64) as usize;
            mag[yi * n + xi]
        };
        let top = idx(x0, y0) * (1.0 - ax) + idx(x0 + 1.0, y0) * ax;
        let bot = idx(x0, y0 + 1.0) * (1.0 - ax) + idx(x0 + 1.0, y0 + 1.0) * ax;
        top * (1.0 - ay) + bot * ay
    };
    let step = (LP_BAND.1 / LP_BAND.0).ln() / (LP_RADII - 1) as f64;
    let mut out = vec![0.0; LP_ANGLES * LP_RADII];
    for a in 0..LP_ANGLES {
        let (s, c) = (PI * a as f64 / LP_ANGLES as f64).sin_cos();
        for l in 0..LP_RADII {
            let rho = LP_BAND.0 * (step * l as f64).exp();
            out[a * LP_RADII + l] = at(rho * c * n as f64, rho * s * n as f64);
        }
    }
    let mean = out.iter().sum::<f64>() / out.len() as f64;
    let rw: Vec<f64> = (0..LP_RADII)
        .map(|l| (PI * (l as f64 + 0.5) / LP_RADII as f64).sin())
        .collect();
    for a in 0..LP_ANGLES {
        for l in 0..LP_RADII {
            out[a * LP_RADII + l] = (out[a * LP_RADII + l] - mean) * rw[l];
        }
    }
    out
}

/// (θ mod π, s) hypotheses from the phase correlation of the two log-polar spectra.
pub(super) fn log_polar_peaks(
    bev: &EdgeImage,
    tile: &EdgeImage,
    fft: &mut FftPlanner<f32>,
) -> Vec<(f64, f64)> {
    let lb = log_polar(bev, fft);
    let lt = log_polar(tile, fft);
    let (na, nl) = (LP_ANGLES, 2 * LP_RADII);
    let pack = |m: &[f64]| {
        let mut d = vec![Cx::new(0.0, 0.0); na * nl];
        for a in 0..na {
            for l in 0..LP_RADII {
                d[a * nl + l].re = m[a * LP_RADII + l] as f32;
            }
        }
        d
    };
    let (mut fb, mut ft) = (pack(&lb), pack(&lt));
    fft2(&mut fb, nl, na, false, fft);
    fft2(&mut ft, nl, na, false, fft);
    let mut cross: Vec<Cx> = ft
        .iter()
        .zip(&fb)
        .map(|(t, b)| {
            let p = t * b.conj();
            p / (p.norm() + 1e-12)
        })
        .collect();
    fft2(&mut cross, nl, na, true, fft);
    let corr: Vec<f64> = cross.iter().map(|c| c.re as f64).collect();
    let step = (LP_BAND.1 / LP_BAND.0).ln() / (LP_RADII - 1) as f64;
    let max_shift = (SCALE_RANGE.1.ln().max(-SCALE_RANGE.0.ln()) / step).ceil() as i64;
    let value = |a: i64, l: i64| {
        corr[(a.rem_euclid(na as i64) as usize) * nl + l.rem_euclid(nl as i64) as usize]
    };
    let mut cands: Vec<(f64, i64, i64)> = Vec::new();
    for a in 0..na as i64 {
        for l in -max_shift..=max_shift {
            let v = value(a, l);
            let is_max = (-1..=1)
                .all(|da| (-1..=1).all(|dl| (da == 0 && dl == 0) || value(a + da, l + dl) < v));
            if is_max {
                cands.push((v, a, l));
            }
        }
    }
    cands.sort_by(|x, y| y.0.total_cmp(&x.0));
    cands
        .iter()
        .take(LP_PEAKS)
        .map(|&(_, a, l)| {
            let da = parabola(value(a - 1, l), value(a, l), value(a + 1, l));
            let dl = parabola(value(a, l - 1), value(a, l), value(a, l + 1));
            let theta = (a as f64 + da) * PI / na as f64;
            let scale = (-(l as f64 + dl) * step)
                .exp()
                .clamp(SCALE_RANGE.0, SCALE_RANGE.1);
            (theta, scale)
        })
        .collect()
}

/// Sub-sample offset of a peak from three samples around it, in [−0.5, 0.5].
fn parabola(l: f64, c: f64, r: f64) -> f64 {
    let d = l - 2.0 * c + r;
    if d.abs() < 1e-12 {
        0.0
    } else {
        (0.5 * (l - r) / d).clamp(-0.5, 0.5)
    }
}

/// FFTs of the BEV edges, their squares and the mask, padded for any tile footprint.
pub(super) struct BevSpectra {
    pub(super) nw: usize,
    pub(super) nh: usize,
    pub(super) f: Vec<Cx>,
    pub(super) f2: Vec<Cx>,
    pub(super) mf: Vec<Cx>,
    pub(super) count: f64,
}

impl BevSpectra {
    pub(super) fn new(bev: &EdgeImage, tile_side: usize, fft: &mut FftPlanner<f32>) -> BevSpectra {
        let reach =
            (tile_side as f64 * std::f64::consts::SQRT_2 / SCALE_RANGE.0).ceil() as usize + 2;
        let (bw, bh) = (bev.w(), bev.h());
        let (nw, nh) = (fft_size(bw + reach), fft_size(bh + reach));
        let zero = Cx::new(0.0, 0.0);
        let mut f = vec![zero; nw * nh];
        let mut f2 = vec![zero; nw * nh];
        let mut mf = vec![zero; nw * nh];
        let mut count = 0.0;
        for y in 0..bh {
            for x in 0..bw {
                if bev.valid.at(x, y) <= 0.0 {
                    continue;
                }
                let v = bev.edge.at(x, y) as f64;
                let i = y * nw + x;
                f[i].re = v as f32;
                f2[i].re = (v * v) as f32;
                mf[i].re = 1.0;
                count += 1.0;
            }
        }
        for d in [&mut f, &mut f2, &mut mf] {
            fft2_rows(d, nw, nh, bh, false, fft);
        }
        BevSpectra {
            nw,
            nh,
            f,
            f2,
            mf,
            count,
        }
    }
}
