//! The bird's-eye view: a virtual nadir camera whose optical axis is the ground normal, centred
//! above the points' centroid, and an orthographic rasterisation in which the top-most point of
//! each cell wins; small holes are filled and a validity mask says what was seen.

use super::ground::Plane;
use crate::reconstruct::Point;
use image::RgbImage;
use nalgebra::Vector3;

/// The BEV's geometry: pixel (i, j) has its centre at `origin + (i + 0.5 − w/2)·cell·east
/// − (j + 0.5 − h/2)·cell·north`, on the ground plane.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct BevFrame {
    pub origin: Vector3<f64>,
    /// Image right and image up, unit, in the ground plane.
    pub east: Vector3<f64>,
    pub north: Vector3<f64>,
    pub up: Vector3<f64>,
    /// Local units per pixel.
    pub cell: f64,
    pub width: u32,
    pub height: u32,
}

impl BevFrame {
    /// A frame on `plane` above `centroid`, image axes from the direction `towards` projected
    /// on the plane (BEV "up").
    pub fn new(
        plane: &Plane,
        centroid: &Vector3<f64>,
        towards: &Vector3<f64>,
        cell: f64,
        width: u32,
        height: u32,
    ) -> Option<BevFrame> {
        let up = plane.normal;
        let north = towards - up * up.dot(towards);
        if north.norm() < 1e-9 || cell.is_nan() || cell <= 0.0 {
            return None;
        }
        let north = north.normalize();
        Some(BevFrame {
            origin: centroid - up * plane.height(centroid),
            east: north.cross(&up),
            north,
            up,
            cell,
            width,
            height,
        })
    }

    /// Continuous pixel coordinates of a point's orthographic projection, and its height.
    pub fn to_px(&self, p: &Vector3<f64>) -> ([f64; 2], f64) {
        let d = p - self.origin;
        (
            [
                d.dot(&self.east) / self.cell + f64::from(self.width) / 2.0,
                f64::from(self.height) / 2.0 - d.dot(&self.north) / self.cell,
            ],
            d.dot(&self.up),
        )
    }

    /// The ground point under continuous pixel coordinates.
    pub fn from_px(&self, px: [f64; 2]) -> Vector3<f64> {
        self.origin
            + self.east * ((px[0] - f64::from(self.width) / 2.0) * self.cell)
            + self.north * ((f64::from(self.height) / 2.0 - px[1]) * self.cell)
    }
}

/// A rasterised BEV: colour, validity, and the height of the winning point (NaN where empty).
#[derive(Debug, Clone)]
pub struct Bev {
    pub frame: BevFrame,
    pub rgb: RgbImage,
    pub mask: Vec<bool>,
    pub height: Vec<f32>,
}

impl Bev {
    pub fn valid_share(&self) -> f64 {
        self.mask.iter().filter(|&&m| m).count() as f64 / self.mask.len().max(1) as f64
    }
}

/// Orthographic rasterisation of `points` into `frame` (top-most wins), then up to two passes
/// that fill holes with ≥ 5 seen neighbours of 8.
pub fn rasterise(points: &[Point], frame: &BevFrame) -> Bev {
    let (w, h) = (frame.width as usize, frame.height as usize);
    let mut top = vec![f32::NEG_INFINITY; w * h];
    let mut rgb = vec![[0u8; 3]; w * h];
    for p in points {
        let ([x, y], z) = frame.to_px(&p.xyz);
        if x < 0.0 || y < 0.0 || x >= w as f64 || y >= h as f64 {
            continue;
        }
        let k = y as usize * w + x as usize;
        if z as f32 > top[k] {
            top[k] = z as f32;
            rgb[k] = p.rgb;
        }
    }
    let mut mask: Vec<bool> = top.iter().map(|t| t.is_finite()).collect();
    for _ in 0..2 {
        let mut filled = Vec::new();
        for j in 1..h.saturating_sub(1) {
            for i in 1..w.saturating_sub(1) {
                if mask[j * w + i] {
                    continue;
                }
                let mut sum = [0u32; 3];
                let mut zs = 0.0f32;
                let mut n = 0;
                for (di, dj) in NEIGHBOURS {
                    let k = (j as i64 + dj) as usize * w + (i as i64 + di) as usize;
                    if mask[k] {
                        n += 1;
                        zs += top[k];
                        for c in 0..3 {
                            sum[c] += u32::from(rgb[k][c]);
                        }
                    }
                }
                if n >= 5 {
                    filled.push((j * w + i, sum.map(|s| (s / n) as u8), zs / n as f32));
                }
            }
        }
        for (k, c, z) in filled {
            mask[k] = true;
            rgb[k] = c;
            top[k] = z;
        }
    }
    let img = RgbImage::from_fn(frame.width, frame.height, |i, j| {
        image::Rgb(rgb[j as usize * w + i as usize])
    });
    Bev {
        frame: *frame,
        rgb: img,
        mask,
        height: top
            .into_iter()
            .map(|t| if t.is_finite() { t } else { f32::NAN })
            .collect(),
    }
}

const NEIGHBOURS: [(i64, i64); 8] = [
    (-1, -1),
    (0, -1),
    (1, -1),
    (-1, 0),
    (1, 0),
    (-1, 1),
    (0, 1),
    (1, 1),
];
