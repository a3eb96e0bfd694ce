//! Fine alignment of a BEV raster to one north-up tile: the similarity
//! `x_tile = s·R(θ)·x_bev + t` (continuous pixel coordinates of each image).
//!
//! 1. Heading and scale hypotheses: the peaks of the log-polar phase correlation of the
//!    gradient-magnitude spectra (tile side ≈ 128 px) and a sweep of headings every 6° at three
//!    scales, each with its other quarter turns (street grids and the spectrum's 180° symmetry
//!    are ambiguous, and the spectra often miss the heading altogether).
//! 2. Each hypothesis's translation by masked normalised cross-correlation (f32 FFTs, holes and
//!    the rotated tile footprint excluded): all of them at tile side ≈ 32 px, the best 12 again
//!    at ≈ 64 px.
//! 3. Gauss–Newton refinement of the best three (θ, s, t) plus gain/offset on gradient magnitude
//!    at tile side ≈ 128 px; the best NCC there is refined at ≈ 256 px.

use super::{Plane, Raster, Weighted, blur, downsample, gradient, normalised_grey, to_weighted};
use crate::localize::absolute::Similarity2;
use image::RgbImage;
use rustfft::FftPlanner;
use rustfft::num_complex::Complex;
use std::f64::consts::PI;

/// The FFTs' complex type: f32 halves their cost and leaves the suite's alignments as they were.
type Cx = Complex<f32>;

/// The similarity taking BEV pixels into tile pixels, `x_tile = scale·R(theta)·x_bev + t`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Alignment {
    /// Rotation in radians, [0, 2π); R(θ) = [[cos, −sin], [sin, cos]] on (x right, y down).
    pub theta: f64,
    /// Tile pixels per BEV pixel.
    pub scale: f64,
    /// Translation in tile pixels.
    pub t: [f64; 2],
    /// Normalised cross-correlation of the gradient images over the overlap at tile side
    /// ≈ 256 px, in [−1, 1]; comparable across candidate tiles.
    pub peak: f32,
    /// How much better this translation correlates than any other at the same heading and
    /// scale more than [`RIVAL_SHARE`] of the tile side away (the masked NCC at tile side
    /// ≈ 64 px, the chosen one's minus its best rival's; its own NCC when none overlaps):
    /// near 0 when the tile holds another place the BEV fits as well, a street grid's next
    /// block for example.
    pub margin: f32,
    /// Valid BEV pixels that land inside the tile.
    pub valid_overlap_px: usize,
    /// Matched local features that agree on this placement (0 for the correlation matcher).
    pub inliers: usize,
}

/// Translations nearer the chosen one than this share of the tile side are its own peak's, not
/// rivals (8 %: 10 m on the suite's 128 m tiles, beyond the 5 m within which placements agree).
pub const RIVAL_SHARE: f64 = 0.08;

/// Tile side (pixels) of the final level; the spectrum/first refinement level and the
/// screening level have half and a quarter of it.
const FINE_SIDE: f64 = 256.0;
/// Log-polar grid: angles over [0, π), log-radius samples, frequency band (cycles/pixel).
const LP_ANGLES: usize = 180;
const LP_RADII: usize = 64;
const LP_BAND: (f64, f64) = (0.03, 0.35);
/// Scale range searched (tile pixels per BEV pixel).
const SCALE_RANGE: (f64, f64) = (0.75, 1.34);
/// Log-polar peaks kept, each expanded into four 90° candidates.
const LP_PEAKS: usize = 3;
/// Screened candidates refined at the middle level; the best NCC there goes on.
const FINALISTS: usize = 3;
/// Heading sweep step (over a quarter turn) and the scales tried at each heading.
const SWEEP_STEP_DEG: f64 = 6.0;
const SWEEP_SCALES: [f64; 3] = [0.85, 1.0, 1.18];
/// Hypotheses kept from scouting, and the smallest tile side (pixels) scouting works at.
const SCOUTED: usize = 12;
const MIN_SCOUT_SIDE: usize = 24;

/// Aligns a BEV raster to a tile; `None` when either image is unusable or nothing overlaps.
/// A `hint`, a similarity known from elsewhere (an earlier BEV's alignment), is refined
/// alongside the searched hypotheses; the best NCC still wins.
pub fn align(bev: &Raster, tile: &RgbImage, hint: Option<Similarity2>) -> Option<Alignment> {
    align_with_alternatives(bev, tile, hint, 0).map(|a| a.0)
}

/// [`align`] with up to `n` [`alternatives`] of its result, from the same pyramid.
pub fn align_with_alternatives(
    bev: &Raster,
    tile: &RgbImage,
    hint: Option<Similarity2>,
    n: usize,
) -> Option<(Alignment, Vec<Similarity2>)> {
    let mut fft = FftPlanner::<f32>::new();
    let pair = Pair::new(bev, tile, &mut fft)?;
    let (peak, sim) = pair.align(hint, &mut fft)?;
    alignment(bev, tile, &pair, (peak, &sim), n, &mut fft)
}

/// Scores a placement found elsewhere (the learned matcher's): the same Gauss–Newton refinement
/// and fine-level NCC as [`align`]'s winner gets, but no search, so the correlation judges that
/// placement and cannot move it to a better-correlated one a grid period away.
pub fn verify(bev: &Raster, tile: &RgbImage, at: Similarity2) -> Option<Alignment> {
    let mut fft = FftPlanner::<f32>::new();
    let pair = Pair::new(bev, tile, &mut fft)?;
    let start = Sim {
        theta: at.theta,
        scale: at.scale,
        t: at.t,
    };
    let sim = refine(&pair.mid, start, 20)?;
    let sim = refine(&pair.fine, sim, 8)?;
    let peak = ncc(&pair.fine, &sim)?;
    let theta = sim.theta.rem_euclid(2.0 * PI);
    alignment(bev, tile, &pair, (peak, &Sim { theta, ..sim }), 0, &mut fft).map(|a| a.0)
}

/// Other translations of the tile at `at`'s heading and scale that the BEV fits nearly as well:
/// up to `n` local maxima of the coarse surface more than [`RIVAL_SHARE`] of the tile side from
/// `at` and from each other, best first, each refined at the middle level (a street grid's
/// other blocks, for a judge that sees more than one tile to choose among).
pub fn alternatives(bev: &Raster, tile: &RgbImage, at: Similarity2, n: usize) -> Vec<Similarity2> {
    let mut fft = FftPlanner::<f32>::new();
    let start = Sim {
        theta: at.theta,
        scale: at.scale,
        t: at.t,
    };
    let Some(pair) = Pair::new(bev, tile, &mut fft) else {
        return Vec::new();
    };
    pair.surface(&start, &mut fft)
        .map_or(Vec::new(), |s| pair.alternatives(&s, &start, n))
}

/// The alignment at `sim` (fine-level NCC `peak`) with its margin and up to `n` alternatives,
/// both from one coarse surface at its heading and scale.
fn alignment(
    bev: &Raster,
    tile: &RgbImage,
    pair: &Pair,
    (peak, sim): (f64, &Sim),
    n: usize,
    fft: &mut FftPlanner<f32>,
) -> Option<(Alignment, Vec<Similarity2>)> {
    let surface = pair.surface(sim, fft);
    let a = Alignment {
        theta: sim.theta,
        scale: sim.scale,
        t: sim.t,
        peak: peak as f32,
        margin: surface.as_ref().map_or(0.0, |s| pair.margin(s, sim)) as f32,
        valid_overlap_px: overlap(bev, bev.checked_mask()?, tile, sim),
        inliers: 0,
    };
    let others = match &surface {
        Some(s) if n > 0 => pair.alternatives(s, sim, n),
        _ => Vec::new(),
    };
    Some((a, others))
}

/// One (BEV, tile) pair's pyramid: fine (tile side ≈ FINE_SIDE), mid and coarse levels, and
/// the BEV spectra at the coarse level.
struct Pair {
    fine: Level,
    mid: Level,
    coarse: Level,
    spectra: BevSpectra,
}

impl Pair {
    fn new(bev: &Raster, tile: &RgbImage, fft: &mut FftPlanner<f32>) -> Option<Pair> {
        let mask = bev.checked_mask()?;
        let side = tile.width().max(tile.height()) as f64;
        if side < 16.0 || bev.rgb.width() < 16 || bev.rgb.height() < 16 {
            return None;
        }
        let f_fine = (side / FINE_SIDE).max(1.0);
        let bev_fine = downsample(&to_weighted(&bev.rgb, Some(mask)), f_fine as f32);
        let tile_fine = downsample(&to_weighted(tile, None), f_fine as f32);
        let fine = Level {
            bev: EdgeImage::new(&bev_fine),
            tile: EdgeImage::new(&tile_fine),
            factor: f_fine,
        };
        let mid = fine.halved();
        let coarse = mid.halved();
        let spectra = BevSpectra::new(&coarse.bev, coarse.tile.w().max(coarse.tile.h()), fft);
        Some(Pair {
            fine,
            mid,
            coarse,
            spectra,
        })
    }

    /// Heading and scale hypotheses: the log-polar peaks, and a sweep of headings and scales
    /// (the spectra alone often miss the heading), each with its three other quarter turns. The
    /// sweep is scouted at a quarter of the middle level (when the tile is large enough there)
    /// and its best SCOUTED join the peaks at the coarse level; the best FINALISTS there are
    /// refined at the middle level, the winner with its other quarter turns, then at the fine
    /// level. Returns the fine level's NCC and the similarity.
    fn align(&self, hint: Option<Similarity2>, fft: &mut FftPlanner<f32>) -> Option<(f64, Sim)> {
        let peaks = quarter_turns(&log_polar_peaks(&self.mid.bev, &self.mid.tile, fft), &[]);
        let sweep: Vec<(f64, f64)> = (0..(90.0 / SWEEP_STEP_DEG) as usize)
            .flat_map(|a| SWEEP_SCALES.map(|s| ((a as f64 * SWEEP_STEP_DEG).to_radians(), s)))
            .collect();
        let mut sweep = quarter_turns(&sweep, &peaks);
        let scout = self.coarse.halved();
        if scout.tile.w().min(scout.tile.h()) >= MIN_SCOUT_SIDE {
            let spectra = BevSpectra::new(&scout.bev, scout.tile.w().max(scout.tile.h()), fft);
            sweep = screen_all(&scout, &spectra, &sweep, fft)
                .iter()
                .take(SCOUTED)
                .map(|(_, sim)| (sim.theta, sim.scale))
                .collect();
        }
        let (coarse, spectra) = (&self.coarse, &self.spectra);
        let screened = screen_all(coarse, spectra, &[peaks, sweep].concat(), fft);
        let refined = |sim: Sim| {
            let sim = refine(&self.mid, sim, 20)?;
            Some((ncc(&self.mid, &sim)?, sim))
        };
        let hinted = hint.map(|h| {
            let sim = Sim {
                theta: h.theta,
                scale: h.scale,
                t: h.t,
            };
            (f64::NAN, sim)
        });
        let best = screened
            .iter()
            .take(FINALISTS)
            .chain(&hinted)
            .filter_map(|&(_, sim)| refined(sim))
            .max_by(|a, b| a.0.total_cmp(&b.0))?;
        // Grids look alike a quarter turn away: the winner's other quarter turns are tried too.
        let sim = (1..4)
            .filter_map(|k| {
                let theta = best.1.theta + k as f64 * PI / 2.0;
                let (_, sim) = screen(coarse, spectra, theta, best.1.scale, fft)?;
                refined(sim)
            })
            .chain([best])
            .max_by(|a, b| a.0.total_cmp(&b.0))?
            .1;
        let sim = refine(&self.fine, sim, 8)?;
        let peak = ncc(&self.fine, &sim)?;
        let theta = sim.theta.rem_euclid(2.0 * PI);
        Some((peak, Sim { theta, ..sim }))
    }
}

impl Pair {
    /// The coarse level's surface at `sim`'s heading and scale.
    fn surface(&self, sim: &Sim, fft: &mut FftPlanner<f32>) -> Option<Surface> {
        Surface::new(&self.coarse, &self.spectra, sim.theta, sim.scale, fft)
    }

    /// [`alternatives`] of `at` on its surface `s`.
    fn alternatives(&self, s: &Surface, at: &Sim, n: usize) -> Vec<Similarity2> {
        let level = &self.coarse;
        let far = (RIVAL_SHARE * level.tile.w().max(level.tile.h()) as f64).max(3.0);
        s.maxima(s.tau(at, level.factor), far, n)
            .into_iter()
            .filter_map(|(_, tau)| refine(&self.mid, s.sim(tau, level.factor), 10))
            .map(|sim| Similarity2 {
                theta: sim.theta.rem_euclid(2.0 * PI),
                scale: sim.scale,
                t: sim.t,
            })
            .collect()
    }

    /// [`Alignment::margin`] of `sim`, on its coarse surface `s`.
    fn margin(&self, s: &Surface, sim: &Sim) -> f64 {
        let level = &self.coarse;
        let far = (RIVAL_SHARE * level.tile.w().max(level.tile.h()) as f64).max(3.0);
        let (at, rival) = s.rival(s.tau(sim, level.factor), 1.5, far);
        match (at.is_nan(), rival.is_nan()) {
            (true, _) => 0.0,
            (false, true) => at,
            (false, false) => at - rival,
        }
    }
}

/// Each (θ, s) with its four quarter turns, leaving out those within 2° and 3 % of one already
/// taken or in `known`.
fn quarter_turns(hyps: &[(f64, f64)], known: &[(f64, f64)]) -> Vec<(f64, f64)> {
    let mut out: Vec<(f64, f64)> = Vec::new();
    for &(theta0, scale) in hyps {
        for k in 0..4 {
            let theta = (theta0 + k as f64 * PI / 2.0).rem_euclid(2.0 * PI);
            let near = |&(t, s): &(f64, f64)| {
                let d = (theta - t + PI).rem_euclid(2.0 * PI) - PI;
                d.abs() < 2f64.to_radians() && (scale / s - 1.0).abs() < 0.03
            };
            if !out.iter().chain(known).any(near) {
                out.push((theta, scale));
            }
        }
    }
    out
}

/// A similarity in full-resolution pixels.
#[derive(Debug, Clone, Copy)]
struct Sim {
    theta: f64,
    scale: f64,
    t: [f64; 2],
}

impl Sim {
    /// Tile point of a BEV point.
    fn apply(&self, p: [f64; 2]) -> [f64; 2] {
        let (s, c) = self.theta.sin_cos();
        [
            self.scale * (c * p[0] - s * p[1]) + self.t[0],
            self.scale * (s * p[0] + c * p[1]) + self.t[1],
        ]
    }
}

/// Gradient magnitude of the locally normalised grey image, with its validity.
struct EdgeImage {
    edge: Plane,
    valid: Plane,
}

impl EdgeImage {
    fn new(img: &Weighted) -> EdgeImage {
        let grey = normalised_grey(img, 4.0);
        let smooth = blur(&grey, 1.0);
        let mut valid = img.weight.clone();
        erode(&mut valid, 2);
        let (gx, gy) = gradient(&smooth, &valid);
        let mut edge = Plane::new(grey.w, grey.h);
        for i in 0..edge.data.len() {
            edge.data[i] = (gx.data[i].powi(2) + gy.data[i].powi(2)).sqrt();
        }
        erode(&mut valid, 1);
        let edge = blur(&edge, 0.7);
        EdgeImage { edge, valid }
    }

    /// 2×2 averages; a pixel is valid when its four sources are.
    fn halved(&self) -> EdgeImage {
        let (w, h) = ((self.w() / 2).max(1), (self.h() / 2).max(1));
        let sw = self.w();
        let mut edge = Plane::new(w, h);
        let mut valid = Plane::new(w, h);
        for y in 0..h.min(self.h() / 2) {
            for x in 0..w.min(sw / 2) {
                let i = 2 * y * sw + 2 * x;
                let idx = [i, i + 1, i + sw, i + sw + 1];
                edge.data[y * w + x] = 0.25 * idx.iter().map(|&k| self.edge.data[k]).sum::<f32>();
                if idx.iter().all(|&k| self.valid.data[k] > 0.0) {
                    valid.data[y * w + x] = 1.0;
                }
            }
        }
        EdgeImage { edge, valid }
    }

    fn w(&self) -> usize {
        self.edge.w
    }

    fn h(&self) -> usize {
        self.edge.h
    }
}

/// Zeroes pixels within `r` (Chebyshev) of a zero pixel or the border.
fn erode(p: &mut Plane, r: usize) {
    let (w, h) = (p.w, p.h);
    let src = p.data.clone();
    for y in 0..h {
        for x in 0..w {
            if src[y * w + x] <= 0.0 {
                continue;
            }
            let bad = y < r || x < r || y + r >= h || x + r >= w || {
                let mut any = false;
                'o: for yy in y - r..=y + r {
                    for xx in x - r..=x + r {
                        if src[yy * w + xx] <= 0.0 {
                            any = true;
                            break 'o;
                        }
                    }
                }
                any
            };
            if bad {
                p.data[y * w + x] = 0.0;
            }
        }
    }
}

/// One resolution level: both edge images and the downsampling factor from full resolution.
struct Level {
    bev: EdgeImage,
    tile: EdgeImage,
    factor: f64,
}

impl Level {
    /// The level at half the resolution.
    fn halved(&self) -> Level {
        Level {
            bev: self.bev.halved(),
            tile: self.tile.halved(),
            factor: 2.0 * self.factor,
        }
    }
}

/// 2-D FFT of a row-major `w × h` complex array in place.
fn fft2(data: &mut [Cx], w: usize, h: usize, inverse: bool, planner: &mut FftPlanner<f32>) {
    fft2_rows(data, w, h, h, inverse, planner);
}

/// [`fft2`] of an array whose rows from `rows` on are zero (their row transforms are skipped).
fn fft2_rows(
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
fn log_polar_peaks(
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
struct BevSpectra {
    nw: usize,
    nh: usize,
    f: Vec<Cx>,
    f2: Vec<Cx>,
    mf: Vec<Cx>,
    count: f64,
}

impl BevSpectra {
    fn new(bev: &EdgeImage, tile_side: usize, fft: &mut FftPlanner<f32>) -> BevSpectra {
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

/// [`screen`] for each (θ, s) hypothesis, best NCC first.
fn screen_all(
    level: &Level,
    spectra: &BevSpectra,
    hyps: &[(f64, f64)],
    fft: &mut FftPlanner<f32>,
) -> Vec<(f64, Sim)> {
    let mut out: Vec<(f64, Sim)> = hyps
        .iter()
        .filter_map(|&(t, s)| screen(level, spectra, t, s, fft))
        .collect();
    out.sort_by(|a, b| b.0.total_cmp(&a.0));
    out
}

/// Best translation for (θ, s) by masked NCC at `level`: (NCC, similarity).
fn screen(
    level: &Level,
    spectra: &BevSpectra,
    theta: f64,
    scale: f64,
    fft: &mut FftPlanner<f32>,
) -> Option<(f64, Sim)> {
    let s = Surface::new(level, spectra, theta, scale, fft)?;
    let (r, k) = s.best()?;
    Some((r, s.sim(s.shift(k), level.factor)))
}

/// The masked NCC of the tile edges (resampled at one heading and scale on the BEV grid) at
/// every BEV translation; NaN where the overlap is too small.
struct Surface {
    r: Vec<f32>,
    nw: usize,
    nh: usize,
    tw: usize,
    th: usize,
    origin: [f64; 2],
    theta: f64,
    scale: f64,
}

impl Surface {
    fn new(
        level: &Level,
        spectra: &BevSpectra,
        theta: f64,
        scale: f64,
        fft: &mut FftPlanner<f32>,
    ) -> Option<Surface> {
        let tile = &level.tile;
        let (sn, cs) = theta.sin_cos();
        // Tile corners in BEV coordinates (up to translation): x_b = R^T x_t / s.
        let to_bev = |x: f64, y: f64| [(cs * x + sn * y) / scale, (-sn * x + cs * y) / scale];
        let corners = [
            (0.0, 0.0),
            (tile.w() as f64, 0.0),
            (0.0, tile.h() as f64),
            (tile.w() as f64, tile.h() as f64),
        ]
        .map(|(x, y)| to_bev(x, y));
        let lo = |i: usize| corners.iter().map(|c| c[i]).fold(f64::INFINITY, f64::min);
        let hi = |i: usize| {
            corners
                .iter()
                .map(|c| c[i])
                .fold(f64::NEG_INFINITY, f64::max)
        };
        let (ox, oy) = (lo(0).floor(), lo(1).floor());
        let tw = (hi(0) - ox).ceil() as usize + 1;
        let th = (hi(1) - oy).ceil() as usize + 1;
        let (nw, nh) = (spectra.nw, spectra.nh);
        let n = nw * nh;
        if tw >= nw || th >= nh {
            return None;
        }
        let zero = Cx::new(0.0, 0.0);
        // Template: tile edges resampled on the BEV grid, pixel q ↔ x_b = q + (ox, oy).
        let mut g = vec![zero; n];
        let mut g2 = vec![zero; n];
        let mut mg = vec![zero; n];
        let mut g_count = 0.0f64;
        for y in 0..th {
            for x in 0..tw {
                let bx = x as f64 + 0.5 + ox;
                let by = y as f64 + 0.5 + oy;
                let tx = scale * (cs * bx - sn * by);
                let ty = scale * (sn * bx + cs * by);
                let (Some(v), Some(m)) = (
                    tile.edge.sample(tx as f32, ty as f32),
                    tile.valid.sample(tx as f32, ty as f32),
                ) else {
                    continue;
                };
                if m < 0.999 {
                    continue;
                }
                let i = y * nw + x;
                g[i].re = v;
                g2[i].re = v * v;
                mg[i].re = 1.0;
                g_count += 1.0;
            }
        }
        let f_count = spectra.count;
        if g_count < 16.0 || f_count < 16.0 {
            return None;
        }
        for d in [&mut g, &mut g2, &mut mg] {
            fft2_rows(d, nw, nh, th, false, fft);
        }
        let (f, f2, mf) = (&spectra.f, &spectra.f2, &spectra.mf);
        // Two real correlations per complex inverse: IFFT(A + iB) = a + ib.
        let corr_pair = |a: (&[Cx], &[Cx]), b: (&[Cx], &[Cx]), fft: &mut FftPlanner<f32>| {
            let mut d: Vec<Cx> = (0..n)
                .map(|k| a.0[k] * a.1[k].conj() + Cx::new(0.0, 1.0) * (b.0[k] * b.1[k].conj()))
                .collect();
            fft2(&mut d, nw, nh, true, fft);
            d
        };
        let p1 = corr_pair((f, &g), (f, &mg), fft);
        let p2 = corr_pair((mf, &g), (f2, &mg), fft);
        let p3 = corr_pair((mf, &g2), (mf, &mg), fft);
        let norm = 1.0 / n as f64;
        let min_overlap = 0.35 * g_count.min(f_count);
        let r = (0..n)
            .map(|k| {
                let cnt = f64::from(p3[k].im) * norm;
                let (sfg, sf) = (f64::from(p1[k].re) * norm, f64::from(p1[k].im) * norm);
                let (sg, sf2) = (f64::from(p2[k].re) * norm, f64::from(p2[k].im) * norm);
                let sg2 = f64::from(p3[k].re) * norm;
                let vf = sf2 - sf * sf / cnt;
                let vg = sg2 - sg * sg / cnt;
                if cnt < min_overlap || vf <= 1e-9 || vg <= 1e-9 {
                    return f32::NAN;
                }
                ((sfg - sf * sg / cnt) / (vf * vg).sqrt()) as f32
            })
            .collect();
        Some(Surface {
            r,
            nw,
            nh,
            tw,
            th,
            origin: [ox, oy],
            theta,
            scale,
        })
    }

    /// The best NCC and its index (the first of equals).
    fn best(&self) -> Option<(f64, usize)> {
        let mut best: Option<(f64, usize)> = None;
        for (k, &r) in self.r.iter().enumerate() {
            if !r.is_nan() && best.is_none_or(|b| f64::from(r) > b.0) {
                best = Some((f64::from(r), k));
            }
        }
        best
    }

    /// The BEV translation τ (pixels at this level) of index `k`, wrapped to negative shifts.
    fn shift(&self, k: usize) -> [i64; 2] {
        let (tx, ty) = (k % self.nw, k / self.nw);
        let wrap = |v: usize, n: usize, t: usize| {
            if v >= n - t {
                v as i64 - n as i64
            } else {
                v as i64
            }
        };
        [wrap(tx, self.nw, self.tw), wrap(ty, self.nh, self.th)]
    }

    /// The similarity (full-resolution pixels) of translation `tau` at a level `factor`.
    fn sim(&self, tau: [i64; 2], factor: f64) -> Sim {
        // Template pixel q sits on BEV pixel q + τ: x_t = s·R·(x_b − τ + o) ⇒ t = s·R·(o − τ).
        let (sn, cs) = self.theta.sin_cos();
        let (dx, dy) = (
            self.origin[0] - tau[0] as f64,
            self.origin[1] - tau[1] as f64,
        );
        let t = [
            self.scale * (cs * dx - sn * dy),
            self.scale * (sn * dx + cs * dy),
        ];
        Sim {
            theta: self.theta,
            scale: self.scale,
            t: [t[0] * factor, t[1] * factor],
        }
    }

    /// The translation τ (pixels at this level) of a similarity, the inverse of [`Self::sim`].
    fn tau(&self, sim: &Sim, factor: f64) -> [f64; 2] {
        let (sn, cs) = self.theta.sin_cos();
        let t = [
            sim.t[0] / factor / self.scale,
            sim.t[1] / factor / self.scale,
        ];
        // o − τ = Rᵀ t / s.
        let d = [cs * t[0] + sn * t[1], -sn * t[0] + cs * t[1]];
        [self.origin[0] - d[0], self.origin[1] - d[1]]
    }

    /// The NCC nearest `tau` (within `near` pixels) and the best local maximum farther than
    /// `far` pixels from it (NaN when there is none): how much better the placement fits than
    /// any other at this heading and scale.
    fn rival(&self, tau: [f64; 2], near: f64, far: f64) -> (f64, f64) {
        let at = (0..self.r.len())
            .filter(|&k| !self.r[k].is_nan() && self.dist(k, tau) <= near)
            .map(|k| f64::from(self.r[k]))
            .fold(f64::NAN, f64::max);
        let rival = self.maxima(tau, far, 1).first().map_or(f64::NAN, |m| m.0);
        (at, rival)
    }

    /// Up to `n` local maxima (NCC, translation), best first, each farther than `far` pixels
    /// from `tau` and from every better one kept.
    fn maxima(&self, tau: [f64; 2], far: f64, n: usize) -> Vec<(f64, [i64; 2])> {
        let mut peaks: Vec<(f64, usize)> = (0..self.r.len())
            .filter(|&k| self.is_peak(k) && self.dist(k, tau) > far)
            .map(|k| (f64::from(self.r[k]), k))
            .collect();
        peaks.sort_by(|a, b| b.0.total_cmp(&a.0));
        let mut kept: Vec<(f64, [i64; 2])> = Vec::new();
        for (r, k) in peaks {
            if kept.len() >= n {
                break;
            }
            let s = self.shift(k);
            let apart =
                |o: &(f64, [i64; 2])| ((s[0] - o.1[0]) as f64).hypot((s[1] - o.1[1]) as f64) > far;
            if kept.iter().all(apart) {
                kept.push((r, s));
            }
        }
        kept
    }

    /// Pixels between translation `k` and `tau`.
    fn dist(&self, k: usize, tau: [f64; 2]) -> f64 {
        let [sx, sy] = self.shift(k);
        (sx as f64 - tau[0]).hypot(sy as f64 - tau[1])
    }

    /// Whether translation `k` correlates at least as well as its eight neighbours.
    fn is_peak(&self, k: usize) -> bool {
        let (nw, nh) = (self.nw, self.nh);
        let r = self.r[k];
        if r.is_nan() {
            return false;
        }
        let (x, y) = (k % nw, k / nw);
        (-1i64..=1).all(|dy| {
            (-1i64..=1).all(|dx| {
                let xx = (x as i64 + dx).rem_euclid(nw as i64) as usize;
                let yy = (y as i64 + dy).rem_euclid(nh as i64) as usize;
                let q = self.r[yy * nw + xx];
                q.is_nan() || q <= r
            })
        })
    }
}

/// Gauss–Newton on `gain·B(P·(x_t − c) + q) + offset − T(x_t)` over valid tile pixels, with
/// P = [[a, −b], [b, a]] the inverse similarity; returns the refined similarity.
fn refine(level: &Level, sim: Sim, iterations: usize) -> Option<Sim> {
    let (bev, tile) = (&level.bev, &level.tile);
    let (bgx, bgy) = gradient(&bev.edge, &bev.valid);
    let f = level.factor;
    let c = [tile.w() as f64 / 2.0, tile.h() as f64 / 2.0];
    let (sn, cs) = sim.theta.sin_cos();
    let mut p = [cs / sim.scale, -sn / sim.scale, 0.0, 0.0, 1.0, 0.0];
    // q = P·(c − t/f): the BEV point of the tile centre.
    let d = [c[0] - sim.t[0] / f, c[1] - sim.t[1] / f];
    p[2] = p[0] * d[0] - p[1] * d[1];
    p[3] = p[1] * d[0] + p[0] * d[1];
    let (mut mean_t, mut mean_b, mut cnt) = (0.0, 0.0, 0.0);
    for y in 0..tile.h() {
        for x in 0..tile.w() {
            if tile.valid.at(x, y) > 0.0 {
                mean_t += tile.edge.at(x, y) as f64;
                cnt += 1.0;
            }
        }
    }
    mean_b += bev
        .edge
        .data
        .iter()
        .zip(&bev.valid.data)
        .filter(|(_, m)| **m > 0.0)
        .map(|(v, _)| *v as f64)
        .sum::<f64>();
    let nb = bev.valid.data.iter().filter(|m| **m > 0.0).count() as f64;
    if cnt < 16.0 || nb < 16.0 {
        return None;
    }
    p[4] = (mean_t / cnt) / (mean_b / nb).max(1e-9);
    for _ in 0..iterations {
        let mut h = [[0.0f64; 6]; 6];
        let mut gvec = [0.0f64; 6];
        let mut used = 0usize;
        for y in 0..tile.h() {
            for x in 0..tile.w() {
                if tile.valid.at(x, y) <= 0.0 {
                    continue;
                }
                let ux = x as f64 + 0.5 - c[0];
                let uy = y as f64 + 0.5 - c[1];
                let bx = (p[0] * ux - p[1] * uy + p[2]) as f32;
                let by = (p[1] * ux + p[0] * uy + p[3]) as f32;
                let Some(m) = bev.valid.sample(bx, by) else {
                    continue;
                };
                if m < 0.999 {
                    continue;
                }
                let (Some(b), Some(gx), Some(gy)) = (
                    bev.edge.sample(bx, by),
                    bgx.sample(bx, by),
                    bgy.sample(bx, by),
                ) else {
                    continue;
                };
                let (b, gx, gy) = (b as f64, p[4] * gx as f64, p[4] * gy as f64);
                let r = p[4] * b + p[5] - tile.edge.at(x, y) as f64;
                let j = [gx * ux + gy * uy, -gx * uy + gy * ux, gx, gy, b, 1.0];
                let wgt = huber(r, 0.3);
                for ((row, g), ja) in h.iter_mut().zip(gvec.iter_mut()).zip(j) {
                    *g += wgt * ja * r;
                    for (v, jk) in row.iter_mut().zip(j) {
                        *v += wgt * ja * jk;
                    }
                }
                used += 1;
            }
        }
        if used < 32 {
            return None;
        }
        for (a, row) in h.iter_mut().enumerate() {
            row[a] *= 1.0 + 1e-6;
        }
        let delta = solve6(h, gvec)?;
        for a in 0..6 {
            p[a] -= delta[a];
        }
        if delta[2].abs() + delta[3].abs() < 0.01 && delta[0].abs() + delta[1].abs() < 1e-5 {
            break;
        }
    }
    let s_inv = (p[0] * p[0] + p[1] * p[1]).sqrt();
    if s_inv.is_nan() || s_inv <= 1e-9 || !p.iter().all(|v| v.is_finite()) {
        return None;
    }
    let scale = 1.0 / s_inv;
    let theta = (-p[1]).atan2(p[0]);
    // x_t = c + P⁻¹(x_b − q) at the level ⇒ t/f = c − P⁻¹ q.
    let (sn, cs) = theta.sin_cos();
    let pq = [
        scale * (cs * p[2] - sn * p[3]),
        scale * (sn * p[2] + cs * p[3]),
    ];
    Some(Sim {
        theta,
        scale,
        t: [(c[0] - pq[0]) * f, (c[1] - pq[1]) * f],
    })
}

/// Huber weight for residual r with threshold k.
fn huber(r: f64, k: f64) -> f64 {
    if r.abs() <= k { 1.0 } else { k / r.abs() }
}

/// Solves a 6×6 linear system by Gaussian elimination with partial pivoting.
fn solve6(mut a: [[f64; 6]; 6], mut b: [f64; 6]) -> Option<[f64; 6]> {
    for col in 0..6 {
        let piv = (col..6).max_by(|&i, &j| a[i][col].abs().total_cmp(&a[j][col].abs()))?;
        if a[piv][col].abs() < 1e-12 {
            return None;
        }
        a.swap(col, piv);
        b.swap(col, piv);
        for r in col + 1..6 {
            let f = a[r][col] / a[col][col];
            let pivot_row = a[col];
            for (v, pv) in a[r].iter_mut().zip(pivot_row).skip(col) {
                *v -= f * pv;
            }
            b[r] -= f * b[col];
        }
    }
    let mut x = [0.0; 6];
    for r in (0..6).rev() {
        let s: f64 = (r + 1..6).map(|k| a[r][k] * x[k]).sum();
        x[r] = (b[r] - s) / a[r][r];
    }
    x.iter().all(|v| v.is_finite()).then_some(x)
}

/// NCC between the tile edges and the warped BEV edges over their common valid pixels.
fn ncc(level: &Level, sim: &Sim) -> Option<f64> {
    let (bev, tile) = (&level.bev, &level.tile);
    let f = level.factor;
    let (sn, cs) = sim.theta.sin_cos();
    let inv = 1.0 / sim.scale;
    let (mut n, mut st, mut sb, mut stt, mut sbb, mut stb) = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
    for y in 0..tile.h() {
        for x in 0..tile.w() {
            if tile.valid.at(x, y) <= 0.0 {
                continue;
            }
            let dx = x as f64 + 0.5 - sim.t[0] / f;
            let dy = y as f64 + 0.5 - sim.t[1] / f;
            let bx = (inv * (cs * dx + sn * dy)) as f32;
            let by = (inv * (-sn * dx + cs * dy)) as f32;
            let (Some(m), Some(b)) = (bev.valid.sample(bx, by), bev.edge.sample(bx, by)) else {
                continue;
            };
            if m < 0.999 {
                continue;
            }
            let (t, b) = (tile.edge.at(x, y) as f64, b as f64);
            n += 1.0;
            st += t;
            sb += b;
            stt += t * t;
            sbb += b * b;
            stb += t * b;
        }
    }
    if n < 32.0 {
        return None;
    }
    let vt = stt - st * st / n;
    let vb = sbb - sb * sb / n;
    (vt > 1e-12 && vb > 1e-12).then(|| (stb - st * sb / n) / (vt * vb).sqrt())
}

/// Valid BEV pixels (full resolution) whose centre maps inside the tile.
fn overlap(bev: &Raster, mask: &[bool], tile: &RgbImage, sim: &Sim) -> usize {
    let (w, h) = (bev.rgb.width() as usize, bev.rgb.height() as usize);
    let (tw, th) = (tile.width() as f64, tile.height() as f64);
    let mut count = 0;
    for y in 0..h {
        for x in 0..w {
            if !mask[y * w + x] {
                continue;
            }
            let p = sim.apply([x as f64 + 0.5, y as f64 + 0.5]);
            if p[0] >= 0.0 && p[1] >= 0.0 && p[0] < tw && p[1] < th {
                count += 1;
            }
        }
    }
    count
}

#[cfg(all(test, not(target_arch = "wasm32")))]
mod tests {
    use super::super::testdata::{PseudoBev, STRIDE, load, pseudo_bev, tile};
    use super::*;

    const SCENES: [&str; 3] = ["0001", "0008", "0017"];

    /// Angle, relative scale and tile-centre position errors (degrees, fraction, tile px).
    fn errors(a: &Alignment, truth: &PseudoBev, side: f64) -> (f64, f64, f64) {
        let dth = (a.theta - truth.theta + PI).rem_euclid(2.0 * PI) - PI;
        let ds = a.scale / truth.scale - 1.0;
        let true_sim = Sim {
            theta: truth.theta,
            scale: truth.scale,
            t: truth.t,
        };
        let est = Sim {
            theta: a.theta,
            scale: a.scale,
            t: a.t,
        };
        // The BEV point under the tile centre, by the true transform, mapped by the estimate.
        let c = [side / 2.0, side / 2.0];
        let (sn, cs) = truth.theta.sin_cos();
        let d = [
            (c[0] - truth.t[0]) / truth.scale,
            (c[1] - truth.t[1]) / truth.scale,
        ];
        let xb = [cs * d[0] + sn * d[1], -sn * d[0] + cs * d[1]];
        let back = true_sim.apply(xb);
        assert!((back[0] - c[0]).abs() < 1e-6 && (back[1] - c[1]).abs() < 1e-6);
        let p = est.apply(xb);
        (
            dth.to_degrees().abs(),
            ds.abs(),
            ((p[0] - c[0]).powi(2) + (p[1] - c[1]).powi(2)).sqrt(),
        )
    }

    /// Aligns `count` pseudo-BEVs per shipped scene to their true tile and to a wrong tile
    /// (another scene's); returns (successes, total, true peak above wrong peak, seconds each).
    fn run(cover: f64, jitter: f64, count: usize, seed0: u64) -> (usize, usize, usize, f64) {
        let (mut ok, mut total, mut separated, mut time) = (0, 0, 0, 0.0);
        let mosaics: Vec<_> = SCENES
            .iter()
            .map(|s| load(&format!("{s}-mosaic.jpg")))
            .collect();
        for (si, mosaic) in mosaics.iter().enumerate() {
            let wrong = tile(&mosaics[(si + 1) % SCENES.len()], 2, 2);
            for k in 0..count {
                let (r, c) = (1 + k as u32 % 3, 1 + (k as u32 / 3) % 3);
                let origin = [(c * STRIDE) as f64, (r * STRIDE) as f64];
                let seed = seed0 + 100 * si as u64 + k as u64;
                let pb = pseudo_bev(mosaic, origin, cover, jitter, seed);
                let raster = Raster {
                    rgb: pb.rgb.clone(),
                    mask: pb.mask.clone(),
                };
                let start = std::time::Instant::now();
                let a = align(&raster, &tile(mosaic, r, c), None);
                time += start.elapsed().as_secs_f64();
                total += 1;
                let wrong_peak = align(&raster, &wrong, None).map_or(-1.0, |w| w.peak);
                let Some(a) = a else {
                    println!("{} {k}: none", SCENES[si]);
                    continue;
                };
                separated += (a.peak > wrong_peak) as usize;
                let (dth, ds, dt) = errors(&a, &pb, 512.0);
                let good = dth < 2.0 && ds < 0.02 && dt < 3.0;
                ok += good as usize;
                println!(
                    "{} {k}: th {:.1} s {:.3} | dth {dth:.2}° ds {:.2}% dt {dt:.2}px peak {:.3} \
                     (wrong tile {wrong_peak:.3}) overlap {} {}",
                    SCENES[si],
                    pb.theta.to_degrees(),
                    pb.scale,
                    ds * 100.0,
                    a.peak,
                    a.valid_overlap_px,
                    if good { "ok" } else { "FAIL" }
                );
            }
        }
        (ok, total, separated, time / total as f64)
    }

    #[test]
    fn aligns_pseudo_bevs_twice_the_tile_side() {
        let (ok, total, separated, secs) = run(2.0, 48.0, 8, 1);
        println!(
            "2x cover: {ok}/{total} ok, peak separates {separated}/{total}, {:.1} ms wall each",
            secs * 1e3
        );
        assert!(ok as f64 >= 0.9 * total as f64);
        assert!(separated as f64 >= 0.9 * total as f64);
    }

    #[test]
    fn aligns_pseudo_bevs_the_size_of_the_tile() {
        let (ok, total, separated, secs) = run(1.0, 24.0, 4, 7);
        println!(
            "1x cover: {ok}/{total} ok, peak separates {separated}/{total}, {:.1} ms wall each",
            secs * 1e3
        );
        assert!(ok as f64 >= 0.9 * total as f64);
        assert!(separated as f64 >= 0.9 * total as f64);
    }

    #[test]
    fn a_hint_is_refined_and_a_wrong_one_loses_to_the_search() {
        let mosaic = load("0001-mosaic.jpg");
        let origin = [(2 * STRIDE) as f64, (2 * STRIDE) as f64];
        let pb = pseudo_bev(&mosaic, origin, 2.0, 48.0, 11);
        let raster = Raster {
            rgb: pb.rgb.clone(),
            mask: pb.mask.clone(),
        };
        let t = tile(&mosaic, 2, 2);
        let searched = align(&raster, &t, None).expect("aligns");
        // Near the truth (1°, 2 %, 6 px off): refined onto it.
        let near = Similarity2 {
            theta: pb.theta + 1f64.to_radians(),
            scale: pb.scale * 1.02,
            t: [pb.t[0] + 6.0, pb.t[1] - 6.0],
        };
        let a = align(&raster, &t, Some(near)).expect("aligns");
        let (dth, ds, dt) = errors(&a, &pb, 512.0);
        assert!(dth < 2.0 && ds < 0.02 && dt < 3.0, "{dth} {ds} {dt}");
        // Far from it: the searched alignment, with its correlation, still wins.
        let far = Similarity2 {
            theta: pb.theta + 1.0,
            scale: pb.scale * 0.8,
            t: [pb.t[0] + 150.0, pb.t[1]],
        };
        let b = align(&raster, &t, Some(far)).expect("aligns");
        assert!(b.peak >= searched.peak - 1e-6, "{b:?} {searched:?}");
        let (dth, _, dt) = errors(&b, &pb, 512.0);
        assert!(dth < 2.0 && dt < 3.0, "{dth} {dt}");
    }

    /// A 512 px BEV of 16 px lots, each built over or not by a hash of its index (reduced
    /// modulo 4 in both axes when `period`: a 64 px street grid of identical blocks), with a
    /// road between blocks; and its centre 256 px as the tile.
    fn lots(period: bool) -> (Raster, RgbImage) {
        let bev = RgbImage::from_fn(512, 512, |x, y| {
            let (mut i, mut j) = (u64::from(x / 16), u64::from(y / 16));
            if period {
                (i, j) = (i % 4, j % 4);
            }
            let h = ((i * 0x9E37_79B9) ^ (j * 0x85EB_CA6B)).wrapping_mul(0xC2B2_AE35) >> 7;
            let road = x % 64 < 6 || y % 64 < 6;
            let v = if road {
                40
            } else if h % 3 == 0 {
                210
            } else {
                110
            };
            image::Rgb([v, v, v])
        });
        let tile = image::imageops::crop_imm(&bev, 128, 128, 256, 256).to_image();
        (Raster::full(bev), tile)
    }

    #[test]
    fn the_margin_is_small_where_the_tile_repeats_and_large_where_it_does_not() {
        let (unique, tile) = lots(false);
        let a = align(&unique, &tile, None).expect("aligns");
        assert!(
            (a.t[0] + 128.0).abs() < 1.0 && (a.t[1] + 128.0).abs() < 1.0,
            "{a:?}"
        );
        let (grid, gtile) = lots(true);
        let b = align(&grid, &gtile, None).expect("aligns");
        println!("margin unique {:.3}, grid {:.3}", a.margin, b.margin);
        assert!(a.margin > 0.2, "{a:?}");
        assert!(b.margin < 0.05, "{b:?}");
    }

    #[test]
    fn valid_overlap_counts_pixels_inside_the_tile() {
        let tile_img = load("0001-mosaic.jpg");
        let t = tile(&tile_img, 2, 2);
        let bev = Raster::full(t.clone());
        let sim = Sim {
            theta: 0.0,
            scale: 1.0,
            t: [256.0, 0.0],
        };
        assert_eq!(overlap(&bev, &bev.mask, &t, &sim), 256 * 512);
        let a = align(&bev, &t, None).expect("aligns to itself");
        assert!(
            a.t[0].abs() < 0.5 && a.t[1].abs() < 0.5 && (a.scale - 1.0).abs() < 1e-3,
            "{a:?}"
        );
        assert!(
            a.theta.min(2.0 * PI - a.theta) < 1e-3 && a.peak > 0.99,
            "{a:?}"
        );
        assert_eq!(a.valid_overlap_px, 512 * 512);
    }

    #[test]
    fn degenerate_inputs_give_none() {
        let tile_img = RgbImage::new(64, 64);
        assert!(
            align(
                &Raster {
                    rgb: RgbImage::new(0, 0),
                    mask: Vec::new()
                },
                &tile_img,
                None
            )
            .is_none()
        );
        assert!(
            align(
                &Raster {
                    rgb: RgbImage::new(64, 64),
                    mask: vec![true; 5]
                },
                &tile_img,
                None
            )
            .is_none()
        );
        assert!(
            align(
                &Raster::full(RgbImage::new(64, 64)),
                &RgbImage::new(0, 0),
                None
            )
            .is_none()
        );
        assert!(align(&Raster::full(RgbImage::new(64, 64)), &tile_img, None).is_none());
        let holes = Raster {
            rgb: RgbImage::new(64, 64),
            mask: vec![false; 64 * 64],
        };
        assert!(align(&holes, &tile_img, None).is_none());
    }
}
