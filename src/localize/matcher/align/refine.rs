//! Gauss–Newton refinement of the similarity plus gain/offset (lightly damped, λ = 1e-6, by
//! [`robust::solve_damped`]), and the NCC that scores it.

use super::*;
use crate::robust::{self, RobustLoss};
use nalgebra::{Matrix6, Vector6};

/// Gauss–Newton on `gain·B(P·(x_t − c) + q) + offset − T(x_t)` over valid tile pixels, with
/// P = [[a, −b], [b, a]] the inverse similarity; returns the refined similarity.
pub(super) fn refine(level: &Level, sim: Sim, iterations: usize) -> Option<Sim> {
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
                let wgt = RobustLoss::Huber.weight(r * r, 0.3);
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
        let h = Matrix6::from_fn(|r, c| h[r][c]);
        let delta = robust::solve_damped(&h, &Vector6::from(gvec), 1e-6)?;
        for a in 0..6 {
            p[a] += delta[a];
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

/// NCC between the tile edges and the warped BEV edges over their common valid pixels.
pub(super) fn ncc(level: &Level, sim: &Sim) -> Option<f64> {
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
pub(super) fn overlap(bev: &Raster, mask: &[bool], tile: &RgbImage, sim: &Sim) -> usize {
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
