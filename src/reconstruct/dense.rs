//! Densification: plane-sweep stereo per frame (fronto-parallel planes uniform in inverse depth,
//! ZNCC over a square window from running box sums, best-k aggregation over the source views,
//! winner-take-all with parabolic sub-plane refinement), then fusion of the depth maps by
//! geometric consistency into a coloured point cloud.
//!
//! Poses are world-to-camera (`x_cam = r · x + t`), OpenCV axes; intrinsics are in full-resolution
//! pixels. A depth map at scale `s` has pixel (i, j) covering full-resolution
//! [s·i, s·(i+1)) × [s·j, s·(j+1)), so its intrinsics are `f/s, cx/s, cy/s`.

use super::pose::{Intrinsics, Pose};
use image::RgbImage;
use nalgebra::{Matrix3, Vector3};

/// One posed frame handed to the densifier.
pub struct DenseView<'a> {
    /// The full-resolution colour frame.
    pub rgb: &'a RgbImage,
    /// World-to-camera pose.
    pub pose: Pose,
    /// Intrinsics in full-resolution pixels.
    pub intr: Intrinsics,
    /// Nearest and farthest scene depth (metres along the camera z axis), e.g. from the sparse
    /// points seen by this frame with a margin.
    pub depth_range: (f64, f64),
}

/// Tuning of [`densify`].
#[derive(Debug, Clone, PartialEq)]
pub struct DenseOptions {
    /// Downsampling factor of the depth maps relative to the frames (≥ 1).
    pub scale: u32,
    /// Number of depth planes swept, uniform in inverse depth over the view's depth range.
    pub planes: usize,
    /// Side of the square ZNCC window in depth-map pixels (odd; an even value is rounded up).
    pub window: usize,
    /// Source views per reference (selected by [`neighbours`]).
    pub neighbours: usize,
    /// Minimum aggregated ZNCC score (−1…1) of a kept depth.
    pub min_score: f32,
    /// Maximum forward-backward reprojection error (depth-map pixels) of a consistent neighbour.
    pub consistency_px: f64,
    /// Maximum relative depth difference of a consistent neighbour.
    pub consistency_depth: f64,
    /// Minimum number of consistent neighbours of a fused point.
    pub min_consistent: usize,
}

impl Default for DenseOptions {
    fn default() -> Self {
        DenseOptions {
            scale: 2,
            planes: 32,
            window: 7,
            neighbours: 3,
            min_score: 0.5,
            consistency_px: 1.0,
            consistency_depth: 0.01,
            min_consistent: 2,
        }
    }
}

/// A per-frame depth map at `1/scale` of the frame's resolution, row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct DepthMap {
    pub width: u32,
    pub height: u32,
    /// Downsampling factor relative to the frame.
    pub scale: u32,
    /// Depth along the camera z axis (metres); NaN where invalid.
    pub depth: Vec<f32>,
    /// Aggregated ZNCC score of the chosen depth (−1 where invalid).
    pub score: Vec<f32>,
}

/// One fused point.
#[derive(Debug, Clone, PartialEq)]
pub struct DensePoint {
    /// World position (metres).
    pub xyz: Vector3<f64>,
    /// Colour from the reference frame.
    pub rgb: [u8; 3],
    /// Mean aggregated ZNCC score of the fused depths.
    pub confidence: f32,
    /// Index of the reference frame.
    pub frame: usize,
    /// Full-resolution pixel coordinates of the sample in the reference frame.
    pub pixel: [f64; 2],
}

/// Reference pixels whose grey-level standard deviation over the window is below this (grey in
/// 0…1) are too flat to match.
const MIN_STD: f32 = 0.004;
/// Best-k aggregation keeps at most this many source scores per pixel and plane.
const MAX_BEST: usize = 4;
/// Preferred triangulation angle (degrees) of a source view and the widths of its preference
/// below and above.
const ANGLE_PREF_DEG: (f64, f64, f64) = (10.0, 5.0, 20.0);
/// Source views closer than this triangulation angle (degrees) are useless.
const MIN_ANGLE_DEG: f64 = 1.0;

/// For every view, up to `k` source views ranked by overlap × triangulation-angle preference,
/// measured on a grid of rays of the view at the middle of its depth range. Views without
/// overlap or baseline are never chosen.
pub fn neighbours(views: &[DenseView], k: usize) -> Vec<Vec<usize>> {
    (0..views.len())
        .map(|r| {
            let mut scored: Vec<(f64, usize)> = (0..views.len())
                .filter(|&s| s != r)
                .map(|s| (pair_score(&views[r], &views[s]), s))
                .filter(|&(sc, _)| sc > 0.0)
                .collect();
            scored.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)));
            scored.into_iter().take(k).map(|(_, s)| s).collect()
        })
        .collect()
}

/// Overlap fraction of `b` on `a` times the angle preference; 0 when unusable.
fn pair_score(a: &DenseView, b: &DenseView) -> f64 {
    let (near, far) = a.depth_range;
    let (w, h) = (f64::from(a.rgb.width()), f64::from(a.rgb.height()));
    let (bw, bh) = (f64::from(b.rgb.width()), f64::from(b.rgb.height()));
    if !(near > 0.0 && far >= near && far.is_finite()) || w < 1.0 || h < 1.0 {
        return 0.0;
    }
    let mid = (near * far).sqrt();
    let a_inv = a.pose.inverse();
    let (ca, cb) = (a.pose.center(), b.pose.center());
    const N: usize = 8;
    let (mut inside, mut angle_sum) = (0usize, 0.0);
    for gy in 0..N {
        for gx in 0..N {
            let u = (gx as f64 + 0.5) / N as f64 * w;
            let v = (gy as f64 + 0.5) / N as f64 * h;
            let xc = Vector3::new((u - a.intr.cx) / a.intr.f, (v - a.intr.cy) / a.intr.f, 1.0);
            let x = a_inv.apply(&(xc * mid));
            let Some(p) = b.intr.project(&b.pose.apply(&x)) else {
                continue;
            };
            if p.x >= 0.0 && p.y >= 0.0 && p.x < bw && p.y < bh {
                inside += 1;
                let (ra, rb) = ((ca - x).normalize(), (cb - x).normalize());
                angle_sum += ra.dot(&rb).clamp(-1.0, 1.0).acos().to_degrees();
            }
        }
    }
    if inside == 0 {
        return 0.0;
    }
    let angle = angle_sum / inside as f64;
    if !angle.is_finite() || angle < MIN_ANGLE_DEG {
        return 0.0;
    }
    let (pref, below, above) = ANGLE_PREF_DEG;
    let sigma = if angle < pref { below } else { above };
    let pref_w = (-(angle - pref).powi(2) / (2.0 * sigma * sigma)).exp();
    inside as f64 / (N * N) as f64 * pref_w
}

/// A grey image (0…1 minus 0.5) downsampled by box averaging.
struct Gray {
    w: usize,
    h: usize,
    px: Vec<f32>,
}

impl Gray {
    fn new(rgb: &RgbImage, scale: u32) -> Gray {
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
    fn half(&self) -> Gray {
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
    fn sample(&self, x: f32, y: f32) -> Option<f32> {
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
struct RefStats {
    sum: Vec<f32>,
    inv_sd: Vec<f32>,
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
struct Source<'g> {
    img: &'g Gray,
    a: [[f32; 3]; 3],
    kt: [f32; 3],
}

impl<'g> Source<'g> {
    /// With `rel` the reference-to-source transform and `kr_inv`, `ks` the level's intrinsics.
    fn new(img: &'g Gray, kr_inv: &Matrix3<f64>, ks: &Matrix3<f64>, rel: &Pose) -> Source<'g> {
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
    fn new(w: usize, r: usize) -> Stream {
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

/// Depth-map intrinsics at `scale`.
fn scaled(intr: &Intrinsics, scale: u32) -> Intrinsics {
    let s = f64::from(scale.max(1));
    Intrinsics {
        f: intr.f / s,
        cx: intr.cx / s,
        cy: intr.cy / s,
    }
}

/// Winner-take-all state over a sweep: best score and step, and the scores of the steps on
/// either side of the best.
struct Wta {
    best: Vec<f32>,
    best_k: Vec<u32>,
    left: Vec<f32>,
    right: Vec<f32>,
    prev: Vec<f32>,
}

impl Wta {
    fn new(n: usize) -> Wta {
        Wta {
            best: vec![-1.0; n],
            best_k: vec![u32::MAX; n],
            left: vec![-1.0; n],
            right: vec![-1.0; n],
            prev: vec![-1.0; n],
        }
    }

    fn update(&mut self, k: u32, agg: &[f32]) {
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
    fn offset(&self, i: usize) -> f32 {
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
struct Level<'g> {
    refg: &'g Gray,
    stats: RefStats,
    srcs: Vec<Source<'g>>,
}

impl<'g> Level<'g> {
    fn new(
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
    fn sweep(&self, base: &[f32], step: f32, steps: usize, r: usize) -> Wta {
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
const REFINE_HALF_STEPS: usize = 3;

/// The grey pyramid of a frame: the depth-map level and the coarse level at twice its scale.
struct Pyramid {
    fine: Gray,
    coarse: Gray,
}

impl Pyramid {
    fn new(rgb: &RgbImage, scale: u32) -> Pyramid {
        let fine = Gray::new(rgb, scale);
        let coarse = fine.half();
        Pyramid { fine, coarse }
    }
}

/// The depth map of `reference` by plane sweep against `sources` (indices into `views`). Empty
/// (0 × 0) when the reference is missing; all invalid when no usable source or depth range.
pub fn depth_map(
    views: &[DenseView],
    reference: usize,
    sources: &[usize],
    opts: &DenseOptions,
) -> DepthMap {
    let scale = opts.scale.max(1);
    if reference >= views.len() {
        return empty_map(0, 0, scale);
    }
    let pyr = |i: usize| Pyramid::new(views[i].rgb, scale);
    let refp = pyr(reference);
    let srcs: Vec<(usize, Pyramid)> = sources
        .iter()
        .filter(|&&s| s != reference && s < views.len())
        .map(|&s| (s, pyr(s)))
        .collect();
    let srcs: Vec<(usize, &Pyramid)> = srcs.iter().map(|(s, p)| (*s, p)).collect();
    sweep(views, reference, &refp, &srcs, opts)
}

fn empty_map(w: usize, h: usize, scale: u32) -> DepthMap {
    DepthMap {
        width: w as u32,
        height: h as u32,
        scale,
        depth: vec![f32::NAN; w * h],
        score: vec![-1.0; w * h],
    }
}

/// Coarse-to-fine sweep of one reference: all `opts.planes` planes at the coarse level, then
/// ± [`REFINE_HALF_STEPS`] half-steps per pixel around the upsampled coarse winner at the fine
/// level, with a parabola refinement of the fine winner.
fn sweep(
    views: &[DenseView],
    reference: usize,
    refp: &Pyramid,
    srcs: &[(usize, &Pyramid)],
    opts: &DenseOptions,
) -> DepthMap {
    let scale = opts.scale.max(1);
    let r = opts.window.max(3) / 2;
    let (w, h) = (refp.fine.w, refp.fine.h);
    let mut map = empty_map(w, h, scale);
    let (near, far) = views[reference].depth_range;
    let (cw, ch) = (refp.coarse.w, refp.coarse.h);
    if !(near > 0.0 && far > near && far.is_finite())
        || opts.planes < 2
        || srcs.is_empty()
        || cw < 2 * r + 1
        || ch < 2 * r + 1
    {
        return map;
    }
    let fine_srcs: Vec<(usize, &Gray)> = srcs.iter().map(|&(s, p)| (s, &p.fine)).collect();
    let coarse_srcs: Vec<(usize, &Gray)> = srcs.iter().map(|&(s, p)| (s, &p.coarse)).collect();
    let levels = (
        Level::new(views, reference, &refp.coarse, &coarse_srcs, 2 * scale, r),
        Level::new(views, reference, &refp.fine, &fine_srcs, scale, r),
    );
    let (Some(coarse), Some(fine)) = levels else {
        return map;
    };
    let (rho0, rho1) = ((1.0 / near) as f32, (1.0 / far) as f32);
    let step = (rho1 - rho0) / (opts.planes - 1) as f32;
    let cwta = coarse.sweep(&vec![rho0; cw * ch], step, opts.planes, r);
    let half = 0.5 * step;
    let mut base = vec![f32::NAN; w * h];
    for y in 0..h {
        for x in 0..w {
            let c = (y / 2).min(ch - 1) * cw + (x / 2).min(cw - 1);
            if cwta.best[c] > -1.0 {
                let k = cwta.best_k[c] as f32 + cwta.offset(c);
                base[y * w + x] = rho0 + k * step - REFINE_HALF_STEPS as f32 * half;
            }
        }
    }
    let steps = 2 * REFINE_HALF_STEPS + 1;
    let fwta = fine.sweep(&base, half, steps, r);
    for (i, &b0) in base.iter().enumerate() {
        let (b, k) = (fwta.best[i], fwta.best_k[i]);
        if b < opts.min_score || k == 0 || k as usize + 1 >= steps || !b0.is_finite() {
            continue;
        }
        let rho = b0 + (k as f32 + fwta.offset(i)) * half;
        if rho > 0.0 && rho.is_finite() {
            map.depth[i] = 1.0 / rho;
            map.score[i] = b;
        }
    }
    map
}

/// Fuses the depth maps (`maps[i]` of `views[i]`) into points: a reference depth is kept when it
/// agrees with at least `min_consistent` of its neighbours `nbrs[i]` (forward-backward
/// reprojection within `consistency_px`, relative depth within `consistency_depth`); the point is
/// the mean of the agreeing back-projections. Neighbour pixels that agreed are not used again as
/// references. Empty when the slices' lengths differ.
pub fn fuse(
    views: &[DenseView],
    maps: &[DepthMap],
    nbrs: &[Vec<usize>],
    opts: &DenseOptions,
) -> Vec<DensePoint> {
    if maps.len() != views.len() || nbrs.len() != views.len() {
        return Vec::new();
    }
    let cams: Vec<MapCam> = views
        .iter()
        .zip(maps)
        .map(|(v, m)| MapCam::new(v, m))
        .collect();
    let mut used: Vec<Vec<bool>> = maps.iter().map(|m| vec![false; m.depth.len()]).collect();
    let mut out = Vec::new();
    for (r, map) in maps.iter().enumerate() {
        let w = cams[r].w;
        for i in 0..w * cams[r].h {
            if used[r][i] || !map.depth[i].is_finite() {
                continue;
            }
            let (px, py) = (i % w, i / w);
            let x = cams[r].unproject(px as f64 + 0.5, py as f64 + 0.5, f64::from(map.depth[i]));
            let mut sum = x;
            let mut conf = map.score[i];
            let mut agreed: Vec<(usize, usize)> = Vec::new();
            for &n in nbrs[r].iter().filter(|&&n| n != r && n < maps.len()) {
                if let Some((j, y, s)) =
                    consistent(&cams[r], &cams[n], &maps[n], &x, [px, py], opts)
                {
                    sum += y;
                    conf += s;
                    agreed.push((n, j));
                }
            }
            if agreed.len() < opts.min_consistent.max(1) {
                continue;
            }
            for &(n, j) in &agreed {
                used[n][j] = true;
            }
            let cnt = (agreed.len() + 1) as f64;
            out.push(DensePoint {
                xyz: sum / cnt,
                rgb: block_colour(views[r].rgb, map.scale, px, py),
                confidence: conf / cnt as f32,
                frame: r,
                pixel: [
                    f64::from(map.scale) * (px as f64 + 0.5),
                    f64::from(map.scale) * (py as f64 + 0.5),
                ],
            });
        }
    }
    out
}

/// A view's camera at its depth map's resolution.
struct MapCam {
    pose: Pose,
    inv: Pose,
    intr: Intrinsics,
    w: usize,
    h: usize,
}

impl MapCam {
    /// Size 0 × 0 (projecting nowhere) when the map's buffers do not match its size.
    fn new(v: &DenseView, m: &DepthMap) -> MapCam {
        let (w, h) = (m.width as usize, m.height as usize);
        let ok = m.depth.len() == w * h && m.score.len() == w * h;
        MapCam {
            pose: v.pose,
            inv: v.pose.inverse(),
            intr: scaled(&v.intr, m.scale),
            w: if ok { w } else { 0 },
            h: if ok { h } else { 0 },
        }
    }

    fn unproject(&self, u: f64, v: f64, z: f64) -> Vector3<f64> {
        let xc = Vector3::new(
            (u - self.intr.cx) / self.intr.f * z,
            (v - self.intr.cy) / self.intr.f * z,
            z,
        );
        self.inv.apply(&xc)
    }

    /// Depth-map pixel index, camera depth and exact coordinates of a world point.
    fn project(&self, x: &Vector3<f64>) -> Option<(usize, f64, [f64; 2])> {
        let xc = self.pose.apply(x);
        let p = self.intr.project(&xc)?;
        if !(p.x >= 0.0 && p.y >= 0.0 && p.x < self.w as f64 && p.y < self.h as f64) {
            return None;
        }
        Some((p.y as usize * self.w + p.x as usize, xc.z, [p.x, p.y]))
    }
}

/// Whether neighbour map `nm` agrees with the reference point `x` seen at pixel `pix` of
/// `rc`: the neighbour's pixel index, its back-projected point and its score.
fn consistent(
    rc: &MapCam,
    nc: &MapCam,
    nm: &DepthMap,
    x: &Vector3<f64>,
    pix: [usize; 2],
    opts: &DenseOptions,
) -> Option<(usize, Vector3<f64>, f32)> {
    let (j, z, _) = nc.project(x)?;
    let dn = f64::from(nm.depth[j]);
    if !dn.is_finite() || ((z - dn) / dn).abs() > opts.consistency_depth {
        return None;
    }
    let (jx, jy) = (j % nc.w, j / nc.w);
    let y = nc.unproject(jx as f64 + 0.5, jy as f64 + 0.5, dn);
    let p = rc.intr.project(&rc.pose.apply(&y))?;
    let (ex, ey) = (p.x - (pix[0] as f64 + 0.5), p.y - (pix[1] as f64 + 0.5));
    (ex.hypot(ey) <= opts.consistency_px).then_some((j, y, nm.score[j]))
}

/// Mean colour of the full-resolution block under depth-map pixel (px, py).
fn block_colour(rgb: &RgbImage, scale: u32, px: usize, py: usize) -> [u8; 3] {
    let s = scale.max(1);
    let (x0, y0) = (px as u32 * s, py as u32 * s);
    let mut acc = [0u32; 3];
    let mut n = 0u32;
    for y in y0..(y0 + s).min(rgb.height()) {
        for x in x0..(x0 + s).min(rgb.width()) {
            let c = rgb.get_pixel(x, y).0;
            (0..3).for_each(|k| acc[k] += u32::from(c[k]));
            n += 1;
        }
    }
    if n == 0 {
        return [0; 3];
    }
    acc.map(|a| ((a + n / 2) / n) as u8)
}

/// The whole stage: neighbour selection, one depth map per view, fusion.
pub fn densify(views: &[DenseView], opts: &DenseOptions) -> Vec<DensePoint> {
    let scale = opts.scale.max(1);
    let nbrs = neighbours(views, opts.neighbours);
    let pyrs: Vec<Pyramid> = views.iter().map(|v| Pyramid::new(v.rgb, scale)).collect();
    let maps: Vec<DepthMap> = (0..views.len())
        .map(|r| {
            let srcs: Vec<(usize, &Pyramid)> = nbrs[r].iter().map(|&s| (s, &pyrs[s])).collect();
            sweep(views, r, &pyrs[r], &srcs, opts)
        })
        .collect();
    fuse(views, &maps, &nbrs, opts)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Matrix3;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Axis-aligned box standing on the ground: (min corner, max corner).
    type Aabb = (Vector3<f64>, Vector3<f64>);

    /// A textured ground plane z = 0 with boxes, lattice value-noise albedo.
    struct Scene {
        boxes: Vec<Aabb>,
        lattice: Vec<f64>,
    }

    const LAT: usize = 257;

    impl Scene {
        fn new(seed: u64, boxes: Vec<Aabb>) -> Scene {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let lattice = (0..LAT * LAT * 3).map(|_| rng.random::<f64>()).collect();
            Scene { boxes, lattice }
        }

        fn noise(&self, u: f64, v: f64, c: usize) -> f64 {
            let (fu, fv) = (u.floor(), v.floor());
            let (tu, tv) = (u - fu, v - fv);
            let at = |i: f64, j: f64| {
                let (i, j) = (
                    i.rem_euclid(LAT as f64) as usize,
                    j.rem_euclid(LAT as f64) as usize,
                );
                self.lattice[(j * LAT + i) * 3 + c]
            };
            let top = at(fu, fv) * (1.0 - tu) + at(fu + 1.0, fv) * tu;
            let bot = at(fu, fv + 1.0) * (1.0 - tu) + at(fu + 1.0, fv + 1.0) * tu;
            top * (1.0 - tv) + bot * tv
        }

        /// Albedo at surface coordinates (u, v) metres.
        fn albedo(&self, u: f64, v: f64) -> [f64; 3] {
            [0, 1, 2].map(|c| {
                let n = 0.5 * self.noise(u * 2.0, v * 2.0, c)
                    + 0.3 * self.noise(u * 0.7 + 31.0, v * 0.7, c)
                    + 0.2 * self.noise(u * 0.2, v * 0.2 + 17.0, c);
                40.0 + 180.0 * n
            })
        }

        /// Nearest hit of the ray `o + s·d`: distance and albedo.
        fn trace(&self, o: &Vector3<f64>, d: &Vector3<f64>) -> Option<(f64, [f64; 3])> {
            let mut best: Option<(f64, [f64; 3])> = None;
            if d.z < -1e-9 {
                let s = -o.z / d.z;
                let p = o + d * s;
                best = Some((s, self.albedo(p.x, p.y)));
            }
            for (k, (lo, hi)) in self.boxes.iter().enumerate() {
                let (mut t0, mut t1, mut axis) = (0.0f64, f64::INFINITY, 0);
                for a in 0..3 {
                    let (ta, tb) = ((lo[a] - o[a]) / d[a], (hi[a] - o[a]) / d[a]);
                    let (ta, tb) = (ta.min(tb), ta.max(tb));
                    if ta > t0 {
                        t0 = ta;
                        axis = a;
                    }
                    t1 = t1.min(tb);
                }
                if t0 < t1 && best.is_none_or(|b| t0 < b.0) {
                    let p = o + d * t0;
                    let (u, v) = match axis {
                        0 => (p.y, p.z),
                        1 => (p.x, p.z),
                        _ => (p.x, p.y),
                    };
                    best = Some((t0, self.albedo(u + 50.0 * k as f64, v + 90.0)));
                }
            }
            best
        }

        /// Distance of `p` to the visible surface (ground outside the boxes, box faces).
        fn distance(&self, p: &Vector3<f64>) -> f64 {
            let mut d = f64::INFINITY;
            let mut on_footprint = false;
            for (lo, hi) in &self.boxes {
                let out = Vector3::new(
                    (lo.x - p.x).max(p.x - hi.x).max(0.0),
                    (lo.y - p.y).max(p.y - hi.y).max(0.0),
                    (lo.z - p.z).max(p.z - hi.z).max(0.0),
                );
                let inside = out.norm() == 0.0;
                let face = [p.x - lo.x, hi.x - p.x, p.y - lo.y, hi.y - p.y, hi.z - p.z]
                    .into_iter()
                    .fold(f64::INFINITY, f64::min);
                d = d.min(if inside { face } else { out.norm() });
                on_footprint |= p.x > lo.x && p.x < hi.x && p.y > lo.y && p.y < hi.y;
            }
            if !on_footprint { d.min(p.z.abs()) } else { d }
        }

        /// Renders a `w × h` frame from camera centre `c` looking at `target` (2 × 2 supersampled).
        fn render(
            &self,
            c: Vector3<f64>,
            target: Vector3<f64>,
            w: u32,
            h: u32,
            f: f64,
        ) -> (RgbImage, Pose, Intrinsics) {
            let fwd = (target - c).normalize();
            let right = fwd.cross(&Vector3::y()).normalize();
            let down = fwd.cross(&right);
            let r = Matrix3::from_rows(&[right.transpose(), down.transpose(), fwd.transpose()]);
            let pose = Pose::from_center(r, c);
            let intr = Intrinsics {
                f,
                cx: f64::from(w) / 2.0,
                cy: f64::from(h) / 2.0,
            };
            let rt = r.transpose();
            let img = RgbImage::from_fn(w, h, |i, j| {
                let mut acc = [0.0; 3];
                for (du, dv) in [(0.25, 0.25), (0.75, 0.25), (0.25, 0.75), (0.75, 0.75)] {
                    let xc = Vector3::new(
                        (f64::from(i) + du - intr.cx) / f,
                        (f64::from(j) + dv - intr.cy) / f,
                        1.0,
                    );
                    let col = self
                        .trace(&c, &(rt * xc).normalize())
                        .map_or([0.0; 3], |h| h.1);
                    (0..3).for_each(|k| acc[k] += col[k] / 4.0);
                }
                image::Rgb(acc.map(|v| v.round().clamp(0.0, 255.0) as u8))
            });
            (img, pose, intr)
        }
    }

    /// Four views of a 60 m patch with three boxes from 50 m up, baselines of ~8 m.
    fn town() -> (Scene, Vec<(RgbImage, Pose, Intrinsics)>) {
        let b = |x0: f64, y0: f64, x1: f64, y1: f64, z: f64| {
            (Vector3::new(x0, y0, 0.0), Vector3::new(x1, y1, z))
        };
        let scene = Scene::new(
            7,
            vec![
                b(-12.0, -6.0, -4.0, 4.0, 9.0),
                b(5.0, 3.0, 13.0, 9.0, 5.0),
                b(-3.0, 10.0, 3.0, 16.0, 14.0),
            ],
        );
        let centres = [(-6.0, -4.0), (4.0, -5.0), (5.0, 5.0), (-5.0, 6.0)];
        let frames = centres
            .iter()
            .map(|&(x, y)| {
                scene.render(
                    Vector3::new(x, y, 50.0),
                    Vector3::new(x * 0.3, y * 0.3 + 6.0, 0.0),
                    320,
                    240,
                    280.0,
                )
            })
            .collect();
        (scene, frames)
    }

    fn views(frames: &[(RgbImage, Pose, Intrinsics)], range: (f64, f64)) -> Vec<DenseView<'_>> {
        frames
            .iter()
            .map(|(img, pose, intr)| DenseView {
                rgb: img,
                pose: *pose,
                intr: *intr,
                depth_range: range,
            })
            .collect()
    }

    fn quantile(v: &mut [f64], q: f64) -> f64 {
        v.sort_by(|a, b| a.total_cmp(b));
        v[((v.len() - 1) as f64 * q) as usize]
    }

    #[test]
    fn dense_cloud_lies_on_the_known_surface() {
        let (scene, frames) = town();
        let vs = views(&frames, (30.0, 65.0));
        let opts = DenseOptions::default();
        let pts = densify(&vs, &opts);
        let mut err: Vec<f64> = pts.iter().map(|p| scene.distance(&p.xyz)).collect();
        let extent = 60.0;
        let (med, p90) = (quantile(&mut err, 0.5), quantile(&mut err, 0.9));
        println!("points {} median {:.3} m p90 {:.3} m", pts.len(), med, p90);
        assert!(pts.len() > 10_000, "{} points", pts.len());
        assert!(med < 0.002 * extent, "median error {med}");
        assert!(p90 < 0.01 * extent, "90 % error {p90}");
        let on_roof = pts.iter().filter(|p| (p.xyz.z - 14.0).abs() < 0.3).count();
        assert!(on_roof > 300, "{on_roof} points on the tallest roof");
    }

    #[test]
    fn points_carry_reference_colour_and_pixel() {
        let (_, frames) = town();
        let vs = views(&frames, (30.0, 65.0));
        let pts = densify(&vs, &DenseOptions::default());
        assert!(!pts.is_empty());
        for p in pts.iter().step_by(97) {
            let v = &vs[p.frame];
            let uv = v.intr.project(&v.pose.apply(&p.xyz)).expect("in front");
            assert!(
                (uv.x - p.pixel[0]).hypot(uv.y - p.pixel[1]) < 3.0,
                "{uv:?} vs {:?}",
                p.pixel
            );
            let c = v.rgb.get_pixel(p.pixel[0] as u32, p.pixel[1] as u32).0;
            assert!((0..3).all(|k| (i32::from(c[k]) - i32::from(p.rgb[k])).abs() < 40));
            assert!(p.confidence >= 0.5 && p.confidence <= 1.0);
        }
    }

    #[test]
    fn depth_map_of_the_ground_is_accurate() {
        let scene = Scene::new(3, Vec::new());
        let frames: Vec<_> = [(-4.0, 0.0), (4.0, 0.0), (0.0, 5.0)]
            .iter()
            .map(|&(x, y)| {
                scene.render(
                    Vector3::new(x, y, 40.0),
                    Vector3::new(0.0, 0.0, 0.0),
                    240,
                    180,
                    220.0,
                )
            })
            .collect();
        let vs = views(&frames, (25.0, 70.0));
        let map = depth_map(&vs, 0, &[1, 2], &DenseOptions::default());
        assert_eq!((map.width, map.height), (120, 90));
        let (pose, intr) = (frames[0].1, scaled(&frames[0].2, map.scale));
        let inv = pose.inverse();
        let mut rel = Vec::new();
        for (i, &d) in map.depth.iter().enumerate() {
            if d.is_finite() {
                let (u, v) = ((i % 120) as f64 + 0.5, (i / 120) as f64 + 0.5);
                let ray = inv.r * Vector3::new((u - intr.cx) / intr.f, (v - intr.cy) / intr.f, 1.0);
                let truth = -inv.t.z / ray.z;
                rel.push((f64::from(d) - truth).abs() / truth);
            }
        }
        let valid = rel.len() as f64 / map.depth.len() as f64;
        let med = quantile(&mut rel, 0.5);
        println!("valid {valid:.2} median relative error {med:.5}");
        assert!(valid > 0.6, "valid fraction {valid}");
        assert!(med < 0.003, "median relative depth error {med}");
    }

    #[test]
    fn neighbours_skip_views_without_overlap_or_baseline() {
        let img = RgbImage::new(64, 48);
        let intr = Intrinsics::from_hfov(64, 48, 60.0);
        let down = Matrix3::new(1.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, -1.0);
        let at = |x: f64| DenseView {
            rgb: &img,
            pose: Pose::from_center(down, Vector3::new(x, 0.0, 100.0)),
            intr,
            depth_range: (90.0, 110.0),
        };
        let vs = vec![at(0.0), at(15.0), at(0.0), at(500.0), at(-30.0)];
        let nb = neighbours(&vs, 3);
        assert_eq!(nb[0], vec![1, 4], "{nb:?}");
        assert!(nb.iter().all(|n| !n.contains(&3)));
        assert!(nb[3].is_empty());
        assert!(nb[1].contains(&0) && nb[1].contains(&2));
    }

    #[test]
    fn degenerate_input_gives_empty_output() {
        let opts = DenseOptions::default();
        assert!(densify(&[], &opts).is_empty());
        assert!(neighbours(&[], 3).is_empty());
        let tiny = RgbImage::new(0, 0);
        let intr = Intrinsics {
            f: 100.0,
            cx: 0.0,
            cy: 0.0,
        };
        let v = |range| DenseView {
            rgb: &tiny,
            pose: Pose::identity(),
            intr,
            depth_range: range,
        };
        let vs = vec![v((1.0, 2.0)), v((f64::NAN, 3.0)), v((5.0, 1.0))];
        assert!(densify(&vs, &opts).is_empty());
        assert_eq!(depth_map(&vs, 9, &[0], &opts).depth.len(), 0);
        let (_, frames) = town();
        let mut good = views(&frames, (30.0, 65.0));
        good[0].depth_range = (f64::NAN, f64::NAN);
        let m = depth_map(&good, 0, &[1, 2, 3], &opts);
        assert!(m.depth.iter().all(|d| d.is_nan()));
        assert!(
            depth_map(&good, 1, &[], &opts)
                .depth
                .iter()
                .all(|d| d.is_nan())
        );
        let bad = DepthMap {
            width: 5,
            height: 5,
            scale: 2,
            depth: vec![1.0; 3],
            score: vec![],
        };
        let maps = vec![bad.clone(), bad.clone(), bad.clone(), bad];
        assert!(fuse(&good, &maps, &neighbours(&good, 2), &opts).is_empty());
        assert!(fuse(&good, &maps[..2], &neighbours(&good, 2), &opts).is_empty());
    }

    #[test]
    fn fusion_drops_inconsistent_depths() {
        let (scene, frames) = town();
        let vs = views(&frames, (30.0, 65.0));
        let opts = DenseOptions::default();
        let nbrs = neighbours(&vs, opts.neighbours);
        let mut maps: Vec<DepthMap> = (0..vs.len())
            .map(|r| depth_map(&vs, r, &nbrs[r], &opts))
            .collect();
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        maps[0]
            .depth
            .iter_mut()
            .filter(|d| d.is_finite())
            .for_each(|d| *d *= rng.random_range(0.8..1.25f32));
        let pts = fuse(&vs, &maps, &nbrs, &opts);
        let from0: Vec<&DensePoint> = pts.iter().filter(|p| p.frame == 0).collect();
        let bad = from0
            .iter()
            .filter(|p| scene.distance(&p.xyz) > 0.5)
            .count();
        println!(
            "{} points from the corrupted frame, {bad} off the surface",
            from0.len()
        );
        assert!(bad * 10 <= from0.len().max(10), "{bad} of {}", from0.len());
        assert!(pts.len() > 10_000);
        assert_eq!(pts, fuse(&vs, &maps, &nbrs, &opts));
    }
}
