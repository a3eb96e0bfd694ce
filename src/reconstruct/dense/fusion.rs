//! Fusion of the depth maps by geometric consistency into a coloured point cloud.

use super::*;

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
pub(super) struct MapCam {
    pub(super) pose: Pose,
    pub(super) inv: Pose,
    pub(super) intr: Intrinsics,
    pub(super) w: usize,
    pub(super) h: usize,
}

impl MapCam {
    /// Size 0 × 0 (projecting nowhere) when the map's buffers do not match its size.
    pub(super) fn new(v: &DenseView, m: &DepthMap) -> MapCam {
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

    pub(super) fn unproject(&self, u: f64, v: f64, z: f64) -> Vector3<f64> {
        let xc = Vector3::new(
            (u - self.intr.cx) / self.intr.f * z,
            (v - self.intr.cy) / self.intr.f * z,
            z,
        );
        self.inv.apply(&xc)
    }

    /// Depth-map pixel index, camera depth and exact coordinates of a world point.
    pub(super) fn project(&self, x: &Vector3<f64>) -> Option<(usize, f64, [f64; 2])> {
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
pub(super) fn consistent(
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
