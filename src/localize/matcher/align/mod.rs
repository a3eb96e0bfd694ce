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

mod edges;
mod refine;
mod spectrum;
mod surface;
#[cfg(all(test, not(target_arch = "wasm32")))]
mod tests;

use edges::*;
use refine::*;
use spectrum::*;
use surface::*;

/// The FFTs' complex type: f32 halves their cost and leaves the suite's alignments as they were.
type Cx = Complex<f32>;

/// The similarity taking BEV pixels into tile pixels, `x_tile = scale·R(theta)·x_bev + t`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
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
