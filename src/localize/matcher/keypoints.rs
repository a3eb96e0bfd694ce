//! Alignment from local features: keypoints with L2-normalised descriptors of a BEV and of a
//! tile (XFeat's, [`crate::xfeat`]), matched by mutual nearest neighbours, and the similarity
//! `x_tile = s·R(θ)·x_bev + t` that most matches agree on (RANSAC on two-point samples, then a
//! least-squares fit to the inliers). The evidence is the inlier count and their residual: many
//! distinct details that agree on one placement, which a repeating street grid does not give.

use crate::localize::absolute::Similarity2;
use crate::xfeat::detect::Features;
use rand::{Rng, SeedableRng};

/// A match: index in the first set, index in the second, cosine similarity.
pub type Match = (usize, usize, f32);

/// Pairs that are each other's nearest neighbour with a cosine similarity of at least `min_sim`.
pub fn mutual_nearest(a: &Features, b: &Features, min_sim: f32) -> Vec<Match> {
    if a.is_empty() || b.is_empty() {
        return Vec::new();
    }
    let best = |from: &Features, to: &Features| -> Vec<(usize, f32)> {
        crate::par::map(from.len(), |i| {
            let q = from.descriptor(i);
            (0..to.len())
                .map(|j| (j, dot(q, to.descriptor(j))))
                .fold((0, f32::NEG_INFINITY), |m, x| if x.1 > m.1 { x } else { m })
        })
    };
    let (ab, ba) = (best(a, b), best(b, a));
    ab.iter()
        .enumerate()
        .filter(|&(i, &(j, s))| ba[j].0 == i && s >= min_sim)
        .map(|(i, &(j, s))| (i, j, s))
        .collect()
}

fn dot(a: &[f32], b: &[f32]) -> f32 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// A similarity supported by matches.
#[derive(Debug, Clone)]
pub struct Fit {
    pub sim: Similarity2,
    /// Indices of the matches within the tolerance.
    pub inliers: Vec<usize>,
    /// Root-mean-square residual of the inliers, in destination pixels.
    pub rms_px: f64,
}

/// What a RANSAC fit searches.
#[derive(Debug, Clone, Copy)]
pub struct RansacParams {
    /// Inlier tolerance in destination pixels.
    pub tol_px: f64,
    pub iterations: usize,
    /// Accepted scales (destination pixels per source pixel).
    pub scale_range: (f64, f64),
    pub seed: u64,
}

/// The similarity from `src` to `dst` point pairs with the most inliers (ties: the lower
/// residual), refitted to them; `None` with fewer than 3 pairs or no sample in the scale range.
pub fn ransac_similarity(src: &[[f64; 2]], dst: &[[f64; 2]], p: RansacParams) -> Option<Fit> {
    let n = src.len().min(dst.len());
    if n < 3 {
        return None;
    }
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(p.seed);
    let mut best: Option<(usize, f64, Similarity2)> = None;
    for _ in 0..p.iterations {
        let i = rng.random_range(0..n);
        let j = rng.random_range(0..n - 1);
        let j = if j >= i { j + 1 } else { j };
        let Some(s) = from_two(src[i], src[j], dst[i], dst[j]) else {
            continue;
        };
        if !(p.scale_range.0..=p.scale_range.1).contains(&s.scale) {
            continue;
        }
        let (count, err) = score(&s, src, dst, p.tol_px);
        if best.is_none_or(|b| count > b.0 || (count == b.0 && err < b.1)) {
            best = Some((count, err, s));
        }
    }
    let (_, _, mut sim) = best?;
    // Refit to the inliers twice (the set can grow once the fit is better).
    for _ in 0..2 {
        let inl = inliers(&sim, src, dst, p.tol_px);
        let (a, b): (Vec<_>, Vec<_>) = inl.iter().map(|&k| (src[k], dst[k])).unzip();
        match least_squares(&a, &b) {
            Some(s) if (p.scale_range.0..=p.scale_range.1).contains(&s.scale) => sim = s,
            _ => break,
        }
    }
    let inl = inliers(&sim, src, dst, p.tol_px);
    let sq: f64 = inl.iter().map(|&k| dist2(sim.apply(src[k]), dst[k])).sum();
    let rms_px = (sq / inl.len().max(1) as f64).sqrt();
    Some(Fit {
        sim,
        inliers: inl,
        rms_px,
    })
}

fn dist2(a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)
}

fn inliers(s: &Similarity2, src: &[[f64; 2]], dst: &[[f64; 2]], tol: f64) -> Vec<usize> {
    (0..src.len().min(dst.len()))
        .filter(|&k| dist2(s.apply(src[k]), dst[k]) <= tol * tol)
        .collect()
}

/// Inlier count and the summed truncated squared residual (MSAC's cost).
fn score(s: &Similarity2, src: &[[f64; 2]], dst: &[[f64; 2]], tol: f64) -> (usize, f64) {
    let t2 = tol * tol;
    src.iter().zip(dst).fold((0, 0.0), |(c, e), (a, b)| {
        let d = dist2(s.apply(*a), *b);
        if d <= t2 { (c + 1, e + d) } else { (c, e + t2) }
    })
}

/// The similarity taking `a0 → b0` and `a1 → b1`.
fn from_two(a0: [f64; 2], a1: [f64; 2], b0: [f64; 2], b1: [f64; 2]) -> Option<Similarity2> {
    let (va, vb) = (
        [a1[0] - a0[0], a1[1] - a0[1]],
        [b1[0] - b0[0], b1[1] - b0[1]],
    );
    let la = va[0].hypot(va[1]);
    if la < 1e-6 {
        return None;
    }
    let scale = vb[0].hypot(vb[1]) / la;
    let theta = (vb[1].atan2(vb[0]) - va[1].atan2(va[0])).rem_euclid(std::f64::consts::TAU);
    let mut s = Similarity2 {
        theta,
        scale,
        t: [0.0; 2],
    };
    let r = s.apply(a0);
    s.t = [b0[0] - r[0], b0[1] - r[1]];
    Some(s)
}

/// The least-squares similarity between point sets (Umeyama's closed form in 2-D, written as
/// complex numbers: `b ≈ z·a + t`).
pub fn least_squares(a: &[[f64; 2]], b: &[[f64; 2]]) -> Option<Similarity2> {
    let n = a.len().min(b.len());
    if n < 2 {
        return None;
    }
    let mean = |p: &[[f64; 2]]| {
        let s = p[..n]
            .iter()
            .fold([0.0, 0.0], |m, q| [m[0] + q[0], m[1] + q[1]]);
        [s[0] / n as f64, s[1] / n as f64]
    };
    let (ma, mb) = (mean(a), mean(b));
    let (mut re, mut im, mut norm) = (0.0, 0.0, 0.0);
    for k in 0..n {
        let (x, y) = (
            [a[k][0] - ma[0], a[k][1] - ma[1]],
            [b[k][0] - mb[0], b[k][1] - mb[1]],
        );
        // Σ conj(x)·y
        re += x[0] * y[0] + x[1] * y[1];
        im += x[0] * y[1] - x[1] * y[0];
        norm += x[0] * x[0] + x[1] * x[1];
    }
    if norm < 1e-12 {
        return None;
    }
    let (zr, zi) = (re / norm, im / norm);
    let mut s = Similarity2 {
        theta: zi.atan2(zr).rem_euclid(std::f64::consts::TAU),
        scale: zr.hypot(zi),
        t: [0.0; 2],
    };
    let r = s.apply(ma);
    s.t = [mb[0] - r[0], mb[1] - r[1]];
    Some(s)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn truth() -> Similarity2 {
        Similarity2 {
            theta: 1.1,
            scale: 0.9,
            t: [40.0, -12.0],
        }
    }

    fn params() -> RansacParams {
        RansacParams {
            tol_px: 2.0,
            iterations: 300,
            scale_range: (0.5, 2.0),
            seed: 3,
        }
    }

    #[test]
    fn least_squares_recovers_an_exact_similarity() {
        let a: Vec<[f64; 2]> = (0..10).map(|k| [k as f64 * 7.0, (k * k) as f64]).collect();
        let b: Vec<[f64; 2]> = a.iter().map(|&p| truth().apply(p)).collect();
        let s = least_squares(&a, &b).unwrap();
        assert!((s.theta - 1.1).abs() < 1e-9 && (s.scale - 0.9).abs() < 1e-9);
        assert!((s.t[0] - 40.0).abs() < 1e-7 && (s.t[1] + 12.0).abs() < 1e-7);
    }

    #[test]
    fn ransac_finds_the_similarity_among_outliers() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
        let mut src = Vec::new();
        let mut dst = Vec::new();
        for k in 0..200 {
            let p = [rng.random_range(0.0..300.0), rng.random_range(0.0..300.0)];
            src.push(p);
            dst.push(if k % 3 == 0 {
                let q = truth().apply(p);
                [
                    q[0] + rng.random_range(-0.5..0.5),
                    q[1] + rng.random_range(-0.5..0.5),
                ]
            } else {
                [rng.random_range(0.0..300.0), rng.random_range(0.0..300.0)]
            });
        }
        let fit = ransac_similarity(&src, &dst, params()).unwrap();
        assert!((fit.sim.theta - 1.1).abs() < 0.01, "{:?}", fit.sim);
        assert!((fit.sim.scale - 0.9).abs() < 0.01);
        assert!(
            fit.inliers.len() >= 67 && fit.inliers.len() < 75,
            "{}",
            fit.inliers.len()
        );
        assert!(fit.rms_px < 0.6);
    }

    #[test]
    fn too_few_or_degenerate_pairs_give_nothing() {
        assert!(ransac_similarity(&[[0.0, 0.0]; 2], &[[1.0, 1.0]; 2], params()).is_none());
        assert!(ransac_similarity(&[[5.0, 5.0]; 8], &[[1.0, 1.0]; 8], params()).is_none());
    }

    #[test]
    fn mutual_nearest_keeps_only_mutual_pairs() {
        // Unit descriptors in the first two of the 64 dimensions.
        let f = |v: &[[f32; 2]]| Features {
            keypoints: vec![[0.0; 2]; v.len()],
            scores: vec![1.0; v.len()],
            descriptors: v
                .iter()
                .flat_map(|d| {
                    let n = d[0].hypot(d[1]);
                    let mut row = vec![0.0; crate::xfeat::detect::DIM];
                    row[..2].copy_from_slice(&[d[0] / n, d[1] / n]);
                    row
                })
                .collect(),
            image_size: [1, 1],
        };
        let a = f(&[[1.0, 0.0], [0.0, 1.0], [1.0, 0.1]]);
        let b = f(&[[1.0, 0.08], [0.0, 1.0]]);
        let m = mutual_nearest(&a, &b, 0.5);
        let pairs: Vec<(usize, usize)> = m.iter().map(|x| (x.0, x.1)).collect();
        assert_eq!(pairs, vec![(1, 1), (2, 0)]);
        assert!(mutual_nearest(&a, &b, 1.1).is_empty());
    }
}
