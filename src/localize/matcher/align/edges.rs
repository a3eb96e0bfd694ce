//! Edge images (gradient magnitude of the locally normalised grey image) and resolution levels.

use super::*;

/// Gradient magnitude of the locally normalised grey image, with its validity.
pub(super) struct EdgeImage {
    pub(super) edge: Plane,
    pub(super) valid: Plane,
}

impl EdgeImage {
    pub(super) fn new(img: &Weighted) -> EdgeImage {
        let grey = normalised_grey(img, 4.0);
        let smooth = blur(&grey, 1.0);
        let mut valid = img.weight.clone();
        erode(&mut valid, 2);
        let (gx, gy) = gradient(&smooth, &valid);
        let mut edge = Plane::new(grey.w, grey.h);
        for i in 0..edge.data.len() {
            edge.data[i] = (gx.data[i].powi(2) + gy.data[i].powi(2)).sqrt();
        }
        erode(&mut valid, 1);
        let edge = blur(&edge, 0.7);
        EdgeImage { edge, valid }
    }

    /// 2×2 averages; a pixel is valid when its four sources are.
    pub(super) fn halved(&self) -> EdgeImage {
        let (w, h) = ((self.w() / 2).max(1), (self.h() / 2).max(1));
        let sw = self.w();
        let mut edge = Plane::new(w, h);
        let mut valid = Plane::new(w, h);
        for y in 0..h.min(self.h() / 2) {
            for x in 0..w.min(sw / 2) {
                let i = 2 * y * sw + 2 * x;
                let idx = [i, i + 1, i + sw, i + sw + 1];
                edge.data[y * w + x] = 0.25 * idx.iter().map(|&k| self.edge.data[k]).sum::<f32>();
                if idx.iter().all(|&k| self.valid.data[k] > 0.0) {
                    valid.data[y * w + x] = 1.0;
                }
            }
        }
        EdgeImage { edge, valid }
    }

    pub(super) fn w(&self) -> usize {
        self.edge.w
    }

    pub(super) fn h(&self) -> usize {
        self.edge.h
    }
}

/// Zeroes pixels within `r` (Chebyshev) of a zero pixel or the border.
fn erode(p: &mut Plane, r: usize) {
    let (w, h) = (p.w, p.h);
    let src = p.data.clone();
    for y in 0..h {
        for x in 0..w {
            if src[y * w + x] <= 0.0 {
                continue;
            }
            let bad = y < r || x < r || y + r >= h || x + r >= w || {
                let mut any = false;
                'o: for yy in y - r..=y + r {
                    for xx in x - r..=x + r {
                        if src[yy * w + xx] <= 0.0 {
                            any = true;
                            break 'o;
                        }
                    }
                }
                any
            };
            if bad {
                p.data[y * w + x] = 0.0;
            }
        }
    }
}

/// One resolution level: both edge images and the downsampling factor from full resolution.
pub(super) struct Level {
    pub(super) bev: EdgeImage,
    pub(super) tile: EdgeImage,
    pub(super) factor: f64,
}

impl Level {
    /// The level at half the resolution.
    pub(super) fn halved(&self) -> Level {
        Level {
            bev: self.bev.halved(),
            tile: self.tile.halved(),
            factor: 2.0 * self.factor,
        }
    }
}
