//! Translation by masked normalised cross-correlation over the tile, for each (θ, s) hypothesis.

use super::*;

/// [`screen`] for each (θ, s) hypothesis, best NCC first.
pub(super) fn screen_all(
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
pub(super) fn screen(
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
pub(super) struct Surface {
    pub(super) r: Vec<f32>,
    pub(super) nw: usize,
    pub(super) nh: usize,
    pub(super) tw: usize,
    pub(super) th: usize,
    pub(super) origin: [f64; 2],
    pub(super) theta: f64,
    pub(super) scale: f64,
}

impl Surface {
    pub(super) fn new(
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
    pub(super) fn best(&self) -> Option<(f64, usize)> {
        let mut best: Option<(f64, usize)> = None;
        for (k, &r) in self.r.iter().enumerate() {
            if !r.is_nan() && best.is_none_or(|b| f64::from(r) > b.0) {
                best = Some((f64::from(r), k));
            }
        }
        best
    }

    /// The BEV translation τ (pixels at this level) of index `k`, wrapped to negative shifts.
    pub(super) fn shift(&self, k: usize) -> [i64; 2] {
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
    pub(super) fn sim(&self, tau: [i64; 2], factor: f64) -> Sim {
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
    pub(super) fn tau(&self, sim: &Sim, factor: f64) -> [f64; 2] {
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
    pub(super) fn rival(&self, tau: [f64; 2], near: f64, far: f64) -> (f64, f64) {
        let at = (0..self.r.len())
            .filter(|&k| !self.r[k].is_nan() && self.dist(k, tau) <= near)
            .map(|k| f64::from(self.r[k]))
            .fold(f64::NAN, f64::max);
        let rival = self.maxima(tau, far, 1).first().map_or(f64::NAN, |m| m.0);
        (at, rival)
    }

    /// Up to `n` local maxima (NCC, translation), best first, each farther than `far` pixels
    /// from `tau` and from every better one kept.
    pub(super) fn maxima(&self, tau: [f64; 2], far: f64, n: usize) -> Vec<(f64, [i64; 2])> {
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
    pub(super) fn dist(&self, k: usize, tau: [f64; 2]) -> f64 {
        let [sx, sy] = self.shift(k);
        (sx as f64 - tau[0]).hypot(sy as f64 - tau[1])
    }

    /// Whether translation `k` correlates at least as well as its eight neighbours.
    pub(super) fn is_peak(&self, k: usize) -> bool {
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
