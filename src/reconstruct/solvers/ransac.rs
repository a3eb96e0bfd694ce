//! Adaptive RANSAC and the two-view estimators built on it (essential, homography).

use super::*;
use crate::robust::{self, RobustLoss};

pub(super) fn valid_options(opts: &RansacOptions) -> bool {
    opts.threshold.is_finite()
        && opts.threshold > 0.0
        && opts.confidence > 0.0
        && opts.confidence < 1.0
        && opts.max_iterations > 0
}

/// `Σ max(0, 1 − d²/τ²)` over squared residuals (NaN counts as an outlier).
fn msac_score(res2: &[f64], thr2: f64) -> f64 {
    res2.iter()
        .map(|&d| if d < thr2 { 1.0 - d / thr2 } else { 0.0 })
        .sum()
}

pub(super) fn inlier_mask(res2: &[f64], thr2: f64) -> Vec<bool> {
    res2.iter().map(|&d| d < thr2).collect()
}

/// Number of samples needed to draw an all-inlier sample of size `k` with `confidence`.
pub(super) fn required_iterations(
    inlier_ratio: f64,
    k: usize,
    confidence: f64,
    max: usize,
) -> usize {
    let p = inlier_ratio.powi(k as i32);
    if p <= 0.0 {
        return max;
    }
    if p >= 1.0 {
        return 1;
    }
    let n = (1.0 - confidence).ln() / (1.0 - p).ln();
    if n.is_finite() {
        (n.ceil() as usize).clamp(1, max)
    } else {
        max
    }
}

/// `K` distinct entries of `pool` (which has at least `K` entries).
pub(super) fn sample<const K: usize>(rng: &mut ChaCha8Rng, pool: &[usize]) -> [usize; K] {
    let mut s = [0usize; K];
    let mut k = 0;
    while k < K {
        let c = pool[rng.random_range(0..pool.len())];
        if !s[..k].contains(&c) {
            s[k] = c;
            k += 1;
        }
    }
    s
}

/// Adaptive MSAC over minimal samples of size `K` drawn from `pool`: `solve` yields candidate
/// models, `residuals` their squared residuals on all data. Returns the best model and score.
pub(super) fn ransac<const K: usize, M, S, R>(
    pool: &[usize],
    opts: &RansacOptions,
    mut solve: S,
    mut residuals: R,
) -> Option<(M, f64)>
where
    S: FnMut([usize; K]) -> Vec<M>,
    R: FnMut(&M) -> Vec<f64>,
{
    if pool.len() < K {
        return None;
    }
    let thr2 = opts.threshold * opts.threshold;
    let mut rng = ChaCha8Rng::seed_from_u64(opts.seed);
    let mut best: Option<(M, f64)> = None;
    let mut needed = opts.max_iterations;
    let mut iter = 0;
    while iter < needed {
        iter += 1;
        for model in solve(sample::<K>(&mut rng, pool)) {
            let res = residuals(&model);
            let score = msac_score(&res, thr2);
            if best.as_ref().is_none_or(|b| score > b.1) {
                let count = res.iter().filter(|&&d| d < thr2).count();
                let ratio = count as f64 / pool.len() as f64;
                needed = required_iterations(ratio, K, opts.confidence, opts.max_iterations);
                best = Some((model, score));
            }
        }
    }
    best.filter(|b| b.1 > 0.0)
}

/// Upper bound on inlier re-selection / re-estimation rounds after RANSAC.
const POLISH_ROUNDS: usize = 10;

/// Alternates inlier selection and re-estimation with `refit` while the MSAC score does not drop
/// and the inlier set keeps changing. Returns the model and its squared residuals.
pub(super) fn polish<M>(
    model: M,
    thr2: f64,
    residuals: impl Fn(&M) -> Vec<f64>,
    mut refit: impl FnMut(&M, &[bool]) -> Option<M>,
) -> (M, Vec<f64>) {
    let mut res = residuals(&model);
    let mut score = msac_score(&res, thr2);
    let mut model = model;
    for _ in 0..POLISH_ROUNDS {
        let mask = inlier_mask(&res, thr2);
        let Some(cand) = refit(&model, &mask) else {
            break;
        };
        let cand_res = residuals(&cand);
        let cand_score = msac_score(&cand_res, thr2);
        if cand_score < score {
            break;
        }
        let unchanged = inlier_mask(&cand_res, thr2) == mask;
        (model, res, score) = (cand, cand_res, cand_score);
        if unchanged {
            break;
        }
    }
    (model, res)
}

fn two_view(model: Matrix3<f64>, res: &[f64], thr2: f64) -> TwoView {
    TwoView {
        model,
        inliers: inlier_mask(res, thr2),
        score: msac_score(res, thr2),
    }
}

/// Squared Sampson distance of a correspondence to the epipolar geometry `x2ᵀ E x1 = 0`
/// (normalised units²); infinite when undefined.
pub fn sampson_error_sq(e: &Matrix3<f64>, x1: &Vector2<f64>, x2: &Vector2<f64>) -> f64 {
    let r = sampson_residual(e, x1, x2);
    if r.is_finite() { r * r } else { f64::INFINITY }
}

fn sampson_residual(e: &Matrix3<f64>, x1: &Vector2<f64>, x2: &Vector2<f64>) -> f64 {
    let (a, b) = (hom(x1), hom(x2));
    let ea = e * a;
    let etb = e.tr_mul(&b);
    let den = ea.x * ea.x + ea.y * ea.y + etb.x * etb.x + etb.y * etb.y;
    if den > 0.0 {
        b.dot(&ea) / den.sqrt()
    } else {
        f64::NAN
    }
}

/// Two unit vectors completing `t` (unit) to an orthonormal basis.
fn tangent_basis(t: &Vector3<f64>) -> (Vector3<f64>, Vector3<f64>) {
    let a = if t.x.abs() < 0.9 {
        Vector3::x()
    } else {
        Vector3::y()
    };
    let b1 = t.cross(&a).normalize();
    (b1, t.cross(&b1))
}

/// The Cauchy loss's scale from the residuals ([`robust::scale`]), squared.
fn cauchy_scale_sq(res: &[f64]) -> f64 {
    let c = robust::scale(res.iter().map(|r| r.abs()).collect(), robust::CAUCHY_K).unwrap_or(1e-9);
    c * c
}

/// The Cauchy loss of the residuals in units of the scale (`r²/c²`, at `c = 1`), summed.
fn cauchy_cost(res: &[f64], c2: f64) -> f64 {
    res.iter()
        .map(|r| RobustLoss::Cauchy.loss(r * r / c2, 1.0))
        .sum()
}

/// Levenberg–Marquardt / IRLS on the Sampson residuals of `E = [t]×R` over (R, unit t) using the
/// correspondences flagged in `mask`, under a Cauchy loss whose scale is re-estimated from the
/// residuals' median every iteration (so mismatches that pass the RANSAC threshold cannot drag
/// the weakly constrained translation direction).
fn refine_relative_pose(
    pose: &Pose,
    x1: &[Vector2<f64>],
    x2: &[Vector2<f64>],
    mask: &[bool],
) -> Pose {
    let sel: Vec<(Vector2<f64>, Vector2<f64>)> = x1
        .iter()
        .zip(x2)
        .zip(mask)
        .filter(|(_, m)| **m)
        .map(|((a, b), _)| (*a, *b))
        .collect();
    if sel.len() < 6 {
        return *pose;
    }
    let update = |p: &Pose, d: &Vector5<f64>| {
        let (b1, b2) = tangent_basis(&p.t);
        let t = (p.t + b1 * d[3] + b2 * d[4]).normalize();
        Pose {
            r: crate::reconstruct::pose::exp_so3(&Vector3::new(d[0], d[1], d[2])) * p.r,
            t,
        }
    };
    let residuals = |p: &Pose| -> Vec<f64> {
        let e = essential_from_pose(p);
        sel.iter()
            .map(|(a, b)| {
                let r = sampson_residual(&e, a, b);
                if r.is_finite() { r } else { 0.0 }
            })
            .collect()
    };
    let mut current = *pose;
    let mut res = residuals(&current);
    let mut damping = robust::Damping::marquardt(1e-3);
    for _ in 0..30 {
        let c2 = cauchy_scale_sq(&res);
        let c = cauchy_cost(&res, c2);
        let h_step = 1e-7;
        let cols: Vec<Vec<f64>> = (0..5)
            .map(|k| {
                let mut d = Vector5::zeros();
                d[k] = h_step;
                let plus = residuals(&update(&current, &d));
                d[k] = -h_step;
                let minus = residuals(&update(&current, &d));
                plus.iter()
                    .zip(&minus)
                    .map(|(p, m)| (p - m) / (2.0 * h_step))
                    .collect()
            })
            .collect();
        let mut h = Matrix5::zeros();
        let mut g = Vector5::zeros();
        for (i, r) in res.iter().enumerate() {
            let j = Vector5::from_fn(|k, _| cols[k][i]);
            let w = RobustLoss::Cauchy.weight(r * r / c2, 1.0);
            h += j * j.transpose() * w;
            g += j * (r * w);
        }
        let taken = robust::damped_step(&h, &g, &mut damping, |delta| {
            let cand = update(&current, delta);
            let r = residuals(&cand);
            (cauchy_cost(&r, c2) < c).then_some((cand, r))
        });
        let Some(((cand, r), step)) = taken else {
            break;
        };
        (current, res) = (cand, r);
        if step < 1e-10 {
            break;
        }
    }
    current
}

fn check_pairs(
    x1: &[Vector2<f64>],
    x2: &[Vector2<f64>],
    opts: &RansacOptions,
) -> Option<Vec<usize>> {
    if x1.len() != x2.len() || !valid_options(opts) {
        return None;
    }
    Some(
        (0..x1.len())
            .filter(|&i| finite2(&x1[i]) && finite2(&x2[i]))
            .collect(),
    )
}

pub(super) fn select(x: &[Vector2<f64>], mask: &[bool]) -> Vec<Vector2<f64>> {
    x.iter()
        .zip(mask)
        .filter(|(_, m)| **m)
        .map(|(p, _)| *p)
        .collect()
}

/// Robust essential matrix from normalised correspondences: five-point inside an adaptive MSAC
/// loop scored by Sampson distance, then Levenberg–Marquardt polishing of `E = [t]×R` on the
/// inliers (Cauchy-robust Sampson cost), alternated with inlier re-selection. Non-finite
/// correspondences are outliers. `None` with fewer than 5 valid pairs.
pub fn essential_ransac(
    x1: &[Vector2<f64>],
    x2: &[Vector2<f64>],
    opts: &RansacOptions,
) -> Option<TwoView> {
    let pool = check_pairs(x1, x2, opts)?;
    let thr2 = opts.threshold * opts.threshold;
    let residuals = |e: &Matrix3<f64>| {
        x1.iter()
            .zip(x2)
            .map(|(a, b)| sampson_error_sq(e, a, b))
            .collect::<Vec<f64>>()
    };
    let (e, _) = ransac::<5, Matrix3<f64>, _, _>(
        &pool,
        opts,
        |s| essential_five_point(&s.map(|i| x1[i]), &s.map(|i| x2[i])),
        |m| residuals(m),
    )?;
    let (model, res) = polish(e, thr2, residuals, |e, mask| {
        let (pose, _) = pose_from_essential(e, &select(x1, mask), &select(x2, mask))?;
        let refined = essential_from_pose(&refine_relative_pose(&pose, x1, x2, mask));
        Some(refined / refined.norm())
    });
    Some(two_view(model, &res, thr2))
}

/// Robust homography `x2 ~ H x1` from normalised correspondences: 4-point DLT inside an adaptive
/// MSAC loop scored by symmetric transfer error (`homography_transfer_error_sq`), then DLT
/// re-estimation on the inliers, alternated with inlier re-selection.
/// Non-finite correspondences are outliers. `None` with fewer than 4 valid pairs.
pub fn homography_ransac(
    x1: &[Vector2<f64>],
    x2: &[Vector2<f64>],
    opts: &RansacOptions,
) -> Option<TwoView> {
    let pool = check_pairs(x1, x2, opts)?;
    let thr2 = opts.threshold * opts.threshold;
    let residuals = |h: &Matrix3<f64>| {
        let Some(hi) = h.try_inverse() else {
            return vec![f64::INFINITY; x1.len()];
        };
        x1.iter()
            .zip(x2)
            .map(|(a, b)| homography_transfer_error_sq(h, &hi, a, b))
            .collect::<Vec<f64>>()
    };
    let (h, _) = ransac::<4, Matrix3<f64>, _, _>(
        &pool,
        opts,
        |s| {
            homography_dlt(&s.map(|i| x1[i]), &s.map(|i| x2[i]))
                .into_iter()
                .collect()
        },
        |m| residuals(m),
    )?;
    let (model, res) = polish(h, thr2, residuals, |_, mask| {
        homography_dlt(&select(x1, mask), &select(x2, mask))
    });
    Some(two_view(model, &res, thr2))
}
