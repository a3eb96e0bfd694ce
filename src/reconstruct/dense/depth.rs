//! One depth map per view: the plane sweep over its neighbours at every pyramid level.

use super::*;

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
pub(super) fn sweep(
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
