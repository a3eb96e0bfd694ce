//! Sun, shadows and the look of each sensor: the UAV camera and the satellite differ in sun,
//! colour balance, blur and compression, as real imagery does.

use super::world::World;
use crate::camera::Vec3;
use image::RgbImage;

/// Unit vector towards a sun at `azimuth_deg` (clockwise from north) and `elevation_deg`.
pub fn sun(azimuth_deg: f64, elevation_deg: f64) -> Vec3 {
    let (a, e) = (azimuth_deg.to_radians(), elevation_deg.to_radians());
    [a.sin() * e.cos(), a.cos() * e.cos(), e.sin()]
}

/// For every cell, the height of the shadow surface cast onto it by the cells towards the sun
/// (a point below it is in shadow). One sweep away from the sun, interpolating the upwind row.
pub fn shadow_surface(w: &World, sun: Vec3) -> Vec<f32> {
    let n = w.n;
    // Horizontal direction towards the sun in grid axes (i east, j south).
    let (gi, gj) = (sun[0], -sun[1]);
    let horiz = gi.hypot(gj).max(1e-9);
    let drop_per_m = sun[2] / horiz;
    let mut s = vec![f32::MIN; n * n];
    let major_i = gi.abs() >= gj.abs();
    // Step one cell along the major axis towards the sun; the minor axis moves by `slope`.
    let (major, minor) = if major_i { (gi, gj) } else { (gj, gi) };
    let slope = minor / major.abs();
    let dist = w.cell_m * (1.0 + slope * slope).sqrt();
    let drop = (dist * drop_per_m) as f32;
    let step = major.signum() as i64;
    let idx = |a: usize, b: usize| if major_i { b * n + a } else { a * n + b };
    // Process major lines starting from the sun side.
    let order: Vec<usize> = if step > 0 {
        (0..n).rev().collect()
    } else {
        (0..n).collect()
    };
    for (pos, &a) in order.iter().enumerate() {
        if pos == 0 {
            continue;
        }
        let up = (a as i64 + step) as usize;
        for b in 0..n {
            let fb = b as f64 + slope;
            if fb < 0.0 || fb > (n - 1) as f64 {
                continue;
            }
            let (b0, t) = (fb.floor() as usize, (fb - fb.floor()) as f32);
            let b1 = (b0 + 1).min(n - 1);
            let surf = |bb: usize| s[idx(up, bb)].max(w.height[idx(up, bb)]);
            let v = surf(b0) * (1.0 - t) + surf(b1) * t - drop;
            s[idx(a, b)] = v;
        }
    }
    s
}

/// The satellite orthophoto: `albedo` (the world's, or the satellite's season of it) lit by the
/// satellite's sun with its `shadow` surface, then the sensor's colour balance, haze and blur.
/// (JPEG compression is applied when tiles are saved.)
pub fn satellite_ortho(
    w: &World,
    albedo: &[[u8; 3]],
    shadow: &[f32],
    sun_dir: Vec3,
    balance: [f64; 3],
    haze: f64,
    blur_sigma: f32,
) -> RgbImage {
    let n = w.n as u32;
    let lambert = sun_dir[2].max(0.0);
    let img = RgbImage::from_fn(n, n, |i, j| {
        let k = (j * n + i) as usize;
        let lit = if w.height[k] + 0.05 < shadow[k] {
            0.45
        } else {
            0.45 + 0.55 * lambert
        };
        let c = albedo[k];
        image::Rgb([0, 1, 2].map(|ch| {
            let v = f64::from(c[ch]) * lit * 1.2 * balance[ch];
            (v * (1.0 - haze) + 150.0 * haze).clamp(0.0, 255.0) as u8
        }))
    });
    if blur_sigma > 0.0 {
        image::imageops::blur(&img, blur_sigma)
    } else {
        img
    }
}
