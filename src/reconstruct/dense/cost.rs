//! The matching cost: grey pyramids, box sums, ZNCC over rows of plane hypotheses, best-k winner-take-all.

use super::*;

/// A grey image (0…1 minus 0.5) downsampled by box averaging.
pub(super) struct Gray {
    pub(super) w: usize,
    pub(super) h: usize,
    pub(super) px: Vec<f32>,
}

impl Gray {
    pub(super) fn new(rgb: &RgbImage, scale: u32) -> Gray {
        let s = scale.max(1) as usize;
        let (w, h) = (rgb.width() as usize / s, rgb.height() as usize / s);
        let raw = rgb.as_raw();
        let stride = rgb.width() as usize * 3;
        let norm = 1.0 / (255.0 * (s * s) as f32);
        let mut px = vec![0.0f32; w * h];
        for y in 0..h {
            for x in 0..w {
                let mut acc = 0.0f32;
                for dy in 0..s {
                    let row = &raw[(y * s + dy) * stride + x * s * 3..][..s * 3];
                    for c in row.chunks_exact(3) {
                        acc += 0.299 * f32::from(c[0])
                            + 0.587 * f32::from(c[1])
                            + 0.114 * f32::from(c[2]);
                    }
                }
                px[y * w + x] = acc * norm - 0.5;
            }
        }
        Gray { w, h, px }
    }

    /// Half resolution by 2 × 2 box averaging.
    pub(super) fn half(&self) -> Gray {
        let (w, h) = (self.w / 2, self.h / 2);
        let mut px = vec![0.0f32; w * h];
        for y in 0..h {
            for x in 0..w {
                let i = 2 * y * self.w + 2 * x;
                let p = &self.px;
                px[y * w + x] = 0.25 * (p[i] + p[i + 1] + p[i + self.w] + p[i + self.w + 1]);
            }
        }
        Gray { w, h, px }
    }

    /// Bilinear sample at array coordinates (pixel centres at integers); `None` outside.
    #[inline]
    pub(super) fn sample(&self, x: f32, y: f32) -> Option<f32> {
        if !(x >= 0.0 && y >= 0.0) {
            return None;
        }
        let (fx0, fy0) = (x.floor(), y.floor());
        let (x0, y0) = (fx0 as i64, fy0 as i64);
        if x0 < 0 || y0 < 0 || x0 + 1 >= self.w as i64 || y0 + 1 >= self.h as i64 {
            return None;
        }
        let (fx, fy) = (x - fx0, y - fy0);
        let i = y0 as usize * self.w + x0 as usize;
        let (t, b) = (&self.px[i..i + 2], &self.px[i + self.w..i + self.w + 2]);
        let top = t[0] + fx * (t[1] - t[0]);
        let bot = b[0] + fx * (b[1] - b[0]);
        Some(top + fy * (bot - top))
    }
}

/// Horizontal running sums of `src` (rows of `w`) over `2r+1` columns, written at the window
/// centre (columns `r..w-r`; the others are left untouched).
fn hsum_row(src: &[f32], dst: &mut [f32], r: usize) {
    let w = src.len();
    if w < 2 * r + 1 {
        return;
    }
    let mut acc: f32 = src[..2 * r + 1].iter().sum();
    dst[r] = acc;
    for x in r + 1..w - r {
        acc += src[x + r] - src[x - r - 1];
        dst[x] = acc;
    }
}

/// Box sums over a `(2r+1)²` window of a `w × h` image; valid where the window is inside.
fn box_sum(src: &[f32], w: usize, h: usize, r: usize) -> Vec<f32> {
    let mut hs = vec![0.0f32; w * h];
    for y in 0..h {
        hsum_row(&src[y * w..][..w], &mut hs[y * w..][..w], r);
    }
    let mut out = vec![0.0f32; w * h];
    let mut col = vec![0.0f32; w];
    for y in 0..h {
        col.iter_mut()
            .zip(&hs[y * w..][..w])
            .for_each(|(c, v)| *c += v);
        if y >= 2 * r {
            out[(y - r) * w..][..w].copy_from_slice(&col);
            col.iter_mut()
                .zip(&hs[(y - 2 * r) * w..][..w])
                .for_each(|(c, v)| *c -= v);
        }
    }
    out
}

/// Per-pixel statistics of the reference over the window: sum and `1/sqrt(variance·n)`, the
/// latter 0 where the window leaves the image or the texture is too flat.
pub(super) struct RefStats {
    pub(super) sum: Vec<f32>,
    pub(super) inv_sd: Vec<f32>,
}

fn ref_stats(g: &Gray, r: usize) -> RefStats {
    let (w, h) = (g.w, g.h);
    let n = ((2 * r + 1) * (2 * r + 1)) as f32;
    let sq: Vec<f32> = g.px.iter().map(|v| v * v).collect();
    let sum = box_sum(&g.px, w, h, r);
    let sum2 = box_sum(&sq, w, h, r);
    let mut inv_sd = vec![0.0f32; w * h];
    for y in r..h.saturating_sub(r) {
        for x in r..w.saturating_sub(r) {
            let i = y * w + x;
            let var = sum2[i] - sum[i] * sum[i] / n;
            if var > n * MIN_STD * MIN_STD {
                inv_sd[i] = 1.0 / var.sqrt();
            }
        }
    }
    RefStats { sum, inv_sd }
}

/// A source view prepared for one reference: its grey image and the warp `p_s ~ a·p_r + ρ·kt`
/// from reference pixel `p_r` (homogeneous, centres at i + 0.5) at inverse depth ρ.
pub(super) struct Source<'g> {
    pub(super) img: &'g Gray,
    pub(super) a: [[f32; 3]; 3],
    pub(super) kt: [f32; 3],
}

impl<'g> Source<'g> {
    /// With `rel` the reference-to-source transform and `kr_inv`, `ks` the level's intrinsics.
    pub(super) fn new(
        img: &'g Gray,
        kr_inv: &Matrix3<f64>,
        ks: &Matrix3<f64>,
        rel: &Pose,
    ) -> Source<'g> {
        let a = ks * rel.r * kr_inv;
        let kt = ks * rel.t;
        Source {
            img,
            a: [0, 1, 2].map(|i| [0, 1, 2].map(|j| a[(i, j)] as f32)),
            kt: [0, 1, 2].map(|i| kt[i] as f32),
        }
    }
}

/// Row buffers of the streaming ZNCC: per channel (warped grey, its square, product with the
/// reference, invalidity) the warped row, a ring of horizontal sums and the column sums; the
/// invalidity channel is only summed for rows that have an invalid pixel (`ring_bad`).
struct Stream {
    row: [Vec<f32>; 4],
    ring: Vec<[Vec<f32>; 4]>,
    ring_bad: Vec<bool>,
    col: [Vec<f32>; 4],
}

impl Stream {
    pub(super) fn new(w: usize, r: usize) -> Stream {
        let z = || {
            [
                vec![0.0f32; w],
                vec![0.0f32; w],
                vec![0.0f32; w],
                vec![0.0f32; w],
            ]
        };
        Stream {
            row: z(),
            ring: (0..2 * r + 1).map(|_| z()).collect(),
            ring_bad: vec![false; 2 * r + 1],
            col: z(),
        }
    }
}

/// ZNCC of every reference pixel against `src` warped at the per-pixel inverse depths `inv`;
/// calls `emit(y, scores)` for every row `y` in `r..h-r` with the row's scores (−1 where the
/// warped window leaves the source or the reference is flat).
fn zncc_rows(
    refg: &Gray,
    stats: &RefStats,
    src: &Source,
    inv: &[f32],
    r: usize,
    st: &mut Stream,
    mut emit: impl FnMut(usize, &[f32]),
) {
    let (w, h) = (refg.w, refg.h);
    let n = ((2 * r + 1) * (2 * r + 1)) as f32;
    let (a, kt) = (&src.a, &src.kt);
    let mut out = vec![-1.0f32; w];
    st.col.iter_mut().for_each(|c| c.fill(0.0));
    for y in 0..h {
        let yc = y as f32 + 0.5;
        let base = [0, 1, 2].map(|i| a[i][1] * yc + a[i][2]);
        let (iref, irow) = (&refg.px[y * w..][..w], &inv[y * w..][..w]);
        let [cw, cww, ciw, cm] = &mut st.row;
        let mut bad = false;
        for x in 0..w {
            let (xc, rho) = (x as f32 + 0.5, irow[x]);
            let hz = a[2][0] * xc + base[2] + rho * kt[2];
            let s = if hz > 1e-6 {
                let iz = 1.0 / hz;
                let hx = a[0][0] * xc + base[0] + rho * kt[0];
                let hy = a[1][0] * xc + base[1] + rho * kt[1];
                src.img.sample(hx * iz - 0.5, hy * iz - 0.5)
            } else {
                None
            };
            let (v, m) = s.map_or((0.0, 1.0), |v| (v, 0.0));
            bad |= m > 0.0;
            cw[x] = v;
            cww[x] = v * v;
            ciw[x] = v * iref[x];
            cm[x] = m;
        }
        let slot = &mut st.ring[y % (2 * r + 1)];
        st.ring_bad[y % (2 * r + 1)] = bad;
        let used = if bad { 4 } else { 3 };
        for ((row, hs), col) in st
            .row
            .iter()
            .zip(slot.iter_mut())
            .zip(&mut st.col)
            .take(used)
        {
            hsum_row(row, hs, r);
            col.iter_mut().zip(hs.iter()).for_each(|(s, v)| *s += v);
        }
        if y < 2 * r {
            continue;
        }
        let yo = y - r;
        let [sw, sww, siw, sm] = &st.col;
        for x in r..w - r {
            let i = yo * w + x;
            let isd = stats.inv_sd[i];
            out[x] = if isd == 0.0 || sm[x] > 0.5 {
                -1.0
            } else {
                let var_w = sww[x] - sw[x] * sw[x] / n;
                if var_w > n * 1e-8 {
                    ((siw[x] - stats.sum[i] * sw[x] / n) * isd / var_w.sqrt()).clamp(-1.0, 1.0)
                } else {
                    0.0
                }
            };
        }
        emit(yo, &out);
        let oldest = (y + 1) % (2 * r + 1);
        let old = &st.ring[oldest];
        let used = if st.ring_bad[oldest] { 4 } else { 3 };
        for (col, hs) in st.col.iter_mut().zip(old).take(used) {
            col.iter_mut().zip(hs).for_each(|(s, v)| *s -= v);
        }
    }
}

/// Depth-map intrinsics at `scale` (of an undistorted image).
pub(super) fn scaled(intr: &Intrinsics, scale: u32) -> Intrinsics {
    let s = f64::from(scale.max(1));
    Intrinsics::pinhole(intr.f / s, intr.cx / s, intr.cy / s)
}

/// Winner-take-all state over a sweep: best score and step, and the scores of the steps on
/// either side of the best.
pub(super) struct Wta {
    pub(super) best: Vec<f32>,
    pub(super) best_k: Vec<u32>,
    pub(super) left: Vec<f32>,
    pub(super) right: Vec<f32>,
    pub(super) prev: Vec<f32>,
}

impl Wta {
    pub(super) fn new(n: usize) -> Wta {
        Wta {
            best: vec![-1.0; n],
            best_k: vec![u32::MAX; n],
            left: vec![-1.0; n],
            right: vec![-1.0; n],
            prev: vec![-1.0; n],
        }
    }

    pub(super) fn update(&mut self, k: u32, agg: &[f32]) {
        for (i, &c) in agg.iter().enumerate() {
            if c > self.best[i] {
                self.best[i] = c;
                self.best_k[i] = k;
                self.left[i] = self.prev[i];
                self.right[i] = -1.0;
            } else if self.best_k[i] != u32::MAX && self.best_k[i] + 1 == k {
                self.right[i] = c;
            }
            self.prev[i] = c;
        }
    }

    /// Sub-step offset (−0.5…0.5) of the parabola through the best and its two sides.
    pub(super) fn offset(&self, i: usize) -> f32 {
        let (l, b, r) = (self.left[i], self.best[i], self.right[i]);
        let den = l - 2.0 * b + r;
        if den < 0.0 {
            (0.5 * (l - r) / den).clamp(-0.5, 0.5)
        } else {
            0.0
        }
    }
}

/// Inserts `v` into the descending list `top`, dropping the smallest.
#[inline]
fn push_top(top: &mut [f32], mut v: f32) {
    for t in top.iter_mut() {
        if v > *t {
            std::mem::swap(&mut v, t);
        }
    }
}

/// One pyramid level of a reference and its sources.
pub(super) struct Level<'g> {
    pub(super) refg: &'g Gray,
    pub(super) stats: RefStats,
    pub(super) srcs: Vec<Source<'g>>,
}

impl<'g> Level<'g> {
    pub(super) fn new(
        views: &[DenseView],
        reference: usize,
        refg: &'g Gray,
        srcs: &[(usize, &'g Gray)],
        scale: u32,
        r: usize,
    ) -> Option<Level<'g>> {
        let rv = &views[reference];
        let kr_inv = scaled(&rv.intr, scale).k().try_inverse()?;
        let to_ref = rv.pose.inverse();
        let srcs = srcs
            .iter()
            .map(|&(s, g)| {
                let v = &views[s];
                let ks = scaled(&v.intr, scale).k();
                Source::new(g, &kr_inv, &ks, &v.pose.compose(&to_ref))
            })
            .collect();
        Some(Level {
            refg,
            stats: ref_stats(refg, r),
            srcs,
        })
    }

    /// Sweeps `steps` inverse depths `base[p] + k·step` per pixel; best-k average over the
    /// sources (k = half of them, rounded up).
    pub(super) fn sweep(&self, base: &[f32], step: f32, steps: usize, r: usize) -> Wta {
        let (w, h) = (self.refg.w, self.refg.h);
        let nbest = self.srcs.len().div_ceil(2).clamp(1, MAX_BEST);
        let mut st = Stream::new(w, r);
        let mut inv = vec![0.0f32; w * h];
        let mut tops = vec![-1.0f32; w * h * nbest];
        let mut agg = vec![-1.0f32; w * h];
        let mut wta = Wta::new(w * h);
        for k in 0..steps {
            inv.iter_mut()
                .zip(base)
                .for_each(|(v, b)| *v = b + k as f32 * step);
            tops.fill(-1.0);
            for src in &self.srcs {
                zncc_rows(self.refg, &self.stats, src, &inv, r, &mut st, |y, row| {
                    let t = &mut tops[y * w * nbest..][..w * nbest];
                    for (t, &s) in t.chunks_exact_mut(nbest).zip(row).skip(r) {
                        if s > -1.0 {
                            push_top(t, s);
                        }
                    }
                });
            }
            for (a, t) in agg.iter_mut().zip(tops.chunks_exact(nbest)) {
                let valid = t.iter().take_while(|&&v| v > -1.0).count();
                *a = if valid == 0 {
                    -1.0
                } else {
                    t[..valid].iter().sum::<f32>() / valid as f32
                };
            }
            wta.update(k as u32, &agg);
        }
        wta
    }
}

/// Half-steps of the fine inverse-depth grid searched either side of the coarse estimate.
pub(super) const REFINE_HALF_STEPS: usize = 3;

/// The grey pyramid of a frame: the depth-map level and the coarse level at twice its scale.
pub(super) struct Pyramid {
    pub(super) fine: Gray,
    pub(super) coarse: Gray,
}

impl Pyramid {
    pub(super) fn new(rgb: &RgbImage, scale: u32) -> Pyramid {
        let fine = Gray::new(rgb, scale);
        let coarse = fine.half();
        Pyramid { fine, coarse }
    }
}
