//! Occlusion-correct rendering of the height field: each pixel's ray is traced through the grid
//! of box columns with a maximum mip-map (whole blocks the ray passes above are skipped), so
//! walls, roofs and trees hide what is behind them.

use super::world::{Material, World};
use crate::camera::{Camera, Vec3};

/// Per-level maxima of the height field; level L cell covers 2^L × 2^L grid cells.
pub struct MaxPyramid {
    levels: Vec<(usize, Vec<f32>)>,
}

impl MaxPyramid {
    pub fn new(w: &World) -> MaxPyramid {
        let mut levels = vec![(w.n, w.height.clone())];
        while levels.last().expect("level 0").0 > 1 {
            let (n, prev) = levels.last().expect("a level");
            let m = n.div_ceil(2);
            let mut next = vec![f32::MIN; m * m];
            for j in 0..*n {
                for i in 0..*n {
                    let k = (j / 2) * m + i / 2;
                    next[k] = next[k].max(prev[j * n + i]);
                }
            }
            levels.push((m, next));
        }
        MaxPyramid { levels }
    }
}

/// Where a ray met the surface.
#[derive(Debug, Clone, Copy)]
pub struct Hit {
    /// World point.
    pub point: Vec3,
    /// Ray parameter (the ray direction is not normalised).
    pub t: f64,
    /// Grid cell of the column hit.
    pub cell: usize,
    /// Outward normal: +z for a top, ±x or ±y for a wall.
    pub normal: Vec3,
}

/// Traces a ray from `o` along `d` (world metres) against the columns. `None` when it leaves the
/// world without touching them.
pub fn trace(w: &World, pyr: &MaxPyramid, o: Vec3, d: Vec3) -> Option<Hit> {
    let half = w.size_m() / 2.0;
    let c = w.cell_m;
    // Grid coordinates: gx east from the west edge, gy south from the north edge, in cells.
    let go = [(o[0] + half) / c, (half - o[1]) / c, o[2]];
    let gd = [d[0] / c, -d[1] / c, d[2]];
    let n = w.n as f64;
    let (mut t0, mut t1) = (0.0f64, f64::INFINITY);
    for a in 0..2 {
        if gd[a].abs() < 1e-15 {
            if go[a] < 0.0 || go[a] > n {
                return None;
            }
        } else {
            let (ta, tb) = ((0.0 - go[a]) / gd[a], (n - go[a]) / gd[a]);
            t0 = t0.max(ta.min(tb));
            t1 = t1.min(ta.max(tb));
        }
    }
    if t0 >= t1 {
        return None;
    }
    let top = pyr.levels.len() - 1;
    let mut level = top;
    let mut t = t0;
    // The axis (0 = x, 1 = y) of the boundary crossed last, for wall normals.
    let mut entered: Option<usize> = None;
    let eps = 1e-7 * (1.0 + t1.min(1e9));
    let mut steps = 0;
    while t < t1 && steps < 100_000 {
        steps += 1;
        let (ln, ref heights) = pyr.levels[level];
        let s = (1usize << level) as f64;
        let px = go[0] + gd[0] * (t + eps);
        let py = go[1] + gd[1] * (t + eps);
        let (bi, bj) = (
            (px / s).floor().clamp(0.0, ln as f64 - 1.0),
            (py / s).floor().clamp(0.0, ln as f64 - 1.0),
        );
        let exit = |a: usize, b: f64| {
            if gd[a] > 0.0 {
                ((b + 1.0) * s - go[a]) / gd[a]
            } else if gd[a] < 0.0 {
                (b * s - go[a]) / gd[a]
            } else {
                f64::INFINITY
            }
        };
        let (tx, ty) = (exit(0, bi), exit(1, bj));
        let t_out = tx.min(ty).min(t1);
        let hmax = f64::from(heights[bj as usize * ln + bi as usize]);
        let (z_in, z_out) = (go[2] + gd[2] * t, go[2] + gd[2] * t_out);
        if z_in.min(z_out) > hmax {
            entered = Some(if tx < ty { 0 } else { 1 });
            t = t_out;
            level = (level + 1).min(top);
            continue;
        }
        if level > 0 {
            level -= 1;
            continue;
        }
        let cell = bj as usize * w.n + bi as usize;
        let point_at = |t: f64| [o[0] + d[0] * t, o[1] + d[1] * t, o[2] + d[2] * t];
        if z_in <= hmax {
            let normal = match entered {
                Some(0) => [-d[0].signum(), 0.0, 0.0],
                Some(_) => [0.0, -d[1].signum(), 0.0],
                None => [0.0, 0.0, 1.0],
            };
            return Some(Hit {
                point: point_at(t),
                t,
                cell,
                normal,
            });
        }
        let th = (hmax - go[2]) / gd[2];
        return Some(Hit {
            point: point_at(th),
            t: th,
            cell,
            normal: [0.0, 0.0, 1.0],
        });
    }
    None
}

/// A rendered frame: colours and, per pixel, the world point drawn there (NaN for sky).
pub struct Render {
    pub rgb: image::RgbImage,
    pub points: Vec<Vec3>,
}

/// Lighting of one render: sun direction (towards the sun, unit) and the shadow surface.
pub struct Light<'a> {
    pub sun: Vec3,
    pub shadow: &'a [f32],
}

/// Renders `cam`'s view of the world. Outside the world the ground continues as farmland at z = 0.
pub fn render(w: &World, pyr: &MaxPyramid, light: &Light, cam: &Camera) -> Render {
    let (wd, ht) = (cam.width, cam.height);
    let mut rgb = image::RgbImage::new(wd, ht);
    let mut points = vec![[f64::NAN; 3]; (wd * ht) as usize];
    let rows: Vec<(u32, Vec<[u8; 3]>, Vec<Vec3>)> = {
        let row = |j: u32| {
            let mut colours = Vec::with_capacity(wd as usize);
            let mut pts = Vec::with_capacity(wd as usize);
            for i in 0..wd {
                let d = cam.ray(f64::from(i) + 0.5, f64::from(j) + 0.5);
                let (c, p) = shade_ray(w, pyr, light, cam.center, d);
                colours.push(c);
                pts.push(p);
            }
            (j, colours, pts)
        };
        crate::par::map(ht as usize, |j| row(j as u32))
    };
    for (j, colours, pts) in rows {
        for (i, (c, p)) in colours.into_iter().zip(pts).enumerate() {
            rgb.put_pixel(i as u32, j, image::Rgb(c));
            points[(j * wd) as usize + i] = p;
        }
    }
    Render { rgb, points }
}

fn shade_ray(w: &World, pyr: &MaxPyramid, light: &Light, o: Vec3, d: Vec3) -> ([u8; 3], Vec3) {
    if let Some(h) = trace(w, pyr, o, d) {
        return (surface_colour(w, light, &h), h.point);
    }
    if d[2] < 0.0 {
        let t = -o[2] / d[2];
        let p = [o[0] + d[0] * t, o[1] + d[1] * t, 0.0];
        let lit = 0.55 + 0.45 * light.sun[2];
        let c = w.farmland(p[0], p[1]);
        return (c.map(|v| (v * lit).clamp(0.0, 255.0) as u8), p);
    }
    let up = d[2] / (d[0].hypot(d[1]) + 1e-9);
    let sky = [170.0 - 60.0 * up, 195.0 - 50.0 * up, 230.0 - 20.0 * up];
    (sky.map(|v| v.clamp(0.0, 255.0) as u8), [f64::NAN; 3])
}

fn surface_colour(w: &World, light: &Light, h: &Hit) -> [u8; 3] {
    let k = h.cell;
    let wall = h.normal[2] == 0.0;
    let base: [f64; 3] = if wall {
        facade(w, h)
    } else {
        w.albedo[k].map(f64::from)
    };
    // The shadow surface arriving at a wall's outside cell decides the wall's shadow.
    let probe = [
        h.point[0] + h.normal[0] * 0.5 * w.cell_m,
        h.point[1] + h.normal[1] * 0.5 * w.cell_m,
    ];
    let shadow_cell = if wall {
        w.cell_at(probe[0], probe[1]).unwrap_or(k)
    } else {
        k
    };
    let in_shadow = h.point[2] + 0.05 < f64::from(light.shadow[shadow_cell]);
    let lambert = crate::camera::dot(h.normal, light.sun).max(0.0);
    let lit = 0.42 + 0.58 * if in_shadow { 0.0 } else { lambert };
    base.map(|v| (v * lit * 1.15).clamp(0.0, 255.0) as u8)
}

/// Wall colours: windows on a 3.5 m × 3.2 m grid for buildings; darker trunk, car and kerb sides.
fn facade(w: &World, h: &Hit) -> [f64; 3] {
    let k = h.cell;
    match w.material[k] {
        Material::Roof | Material::Clutter if w.building[k] > 0 => {
            let wall = w.walls[w.building[k] as usize - 1].map(f64::from);
            let (ca, sa) = (w.angle.cos(), w.angle.sin());
            let (u, v) = (
                h.point[0] * ca + h.point[1] * sa,
                -h.point[0] * sa + h.point[1] * ca,
            );
            // Walls run along the grid's axes: the window pattern follows the nearer one.
            let n = h.normal;
            let along = if (n[0] * ca + n[1] * sa).abs() > (-n[0] * sa + n[1] * ca).abs() {
                v
            } else {
                u
            };
            let z = h.point[2];
            let top = f64::from(w.height[k]);
            let window = (along.rem_euclid(3.5)) > 0.9
                && (along.rem_euclid(3.5)) < 2.6
                && z.rem_euclid(3.2) > 1.0
                && z.rem_euclid(3.2) < 2.3
                && z > 2.0
                && z < top - 0.8
                && w.material[k] == Material::Roof;
            if window { [55.0, 68.0, 84.0] } else { wall }
        }
        Material::Tree => [34.0, 62.0, 30.0],
        _ => w.albedo[k].map(|v| f64::from(v) * 0.8),
    }
}
