//! The gallery as one map: a placement of the whole BEV scored against every gallery tile it
//! overlaps, not the one tile it was aligned with. A tile a little larger than a street block
//! fits the BEV at each block it resembles; the BEV's whole footprint (several blocks, each
//! with its own arrangement of roofs) fits the map in one place. The score is the correlation
//! of locally normalised grey values, not of gradient magnitudes: the blocks of a grid share
//! their edges and differ in which roofs are bright and which are dark.

use super::GalleryTile;
use super::matcher::{Plane, Weighted, downsample, normalised_grey, to_weighted};
use crate::geo::{self, LatLon};
use crate::raster::bilinear;

/// Samples across the BEV's longer side when it is scored (about 1.3 m apart on the suites).
pub const SAMPLES: u32 = 200;
/// Local normalisation window (Gaussian σ, metres): wider than a roof, so that each roof keeps
/// its brightness against its block (a window of a roof's half-width leaves its edges alone,
/// which the blocks share), narrower than the site, so that the lighting's slow changes drop out.
/// The appearance suite's tuning split gives the same answers at 6 m; the unit test's perfect
/// imagery tells blocks apart by 0.09 at 6 m, 0.12 at 25 m (docs/RESULTS.md, "The gallery's mosaic").
const SIGMA_M: f64 = 25.0;
/// Least share of the BEV's observed samples the gallery must cover for a rendering, and two
/// renderings both for a duel: a place compared on a sliver of the BEV is not compared.
const MIN_COVER: f64 = 0.3;

/// A BEV-to-ground map: BEV pixel (full resolution) to metres east/north of the mosaic's
/// origin, `[e, n] = [a·x + b·y + c, d·x + e·y + f]`.
pub type Placement = [f64; 6];

/// The gallery's tiles around one origin.
#[derive(Clone, serde::Serialize, serde::Deserialize)]
pub struct Mosaic<'a> {
    tiles: std::borrow::Cow<'a, [GalleryTile]>,
    /// Each tile's centre in metres east/north of the origin.
    centres: Vec<[f64; 2]>,
}

/// The BEV at the scoring resolution: the observed grey values and the full-resolution pixels
/// per sample.
#[derive(Clone, serde::Serialize, serde::Deserialize)]
pub struct Samples {
    bev: Weighted,
    step: f64,
}

impl Samples {
    pub fn new(rgb: &image::RgbImage, mask: &[bool]) -> Samples {
        let side = rgb.width().max(rgb.height()) as f64;
        let step = (side / f64::from(SAMPLES)).max(1.0);
        Samples {
            bev: downsample(&to_weighted(rgb, Some(mask)), step as f32),
            step,
        }
    }

    /// The window σ in samples `spacing` metres apart.
    fn sigma_px(&self, spacing: f64) -> f32 {
        (SIGMA_M / spacing.max(1e-9)) as f32
    }

    /// The BEV's locally normalised grey values (NaN where unobserved), its samples `spacing`
    /// metres apart.
    pub fn grey(&self, spacing: f64) -> Vec<f32> {
        let g = normalised_grey(&self.bev, self.sigma_px(spacing));
        let w = &self.bev.weight.data;
        (0..w.len())
            .map(|k| if w[k] > 0.0 { g.data[k] } else { f32::NAN })
            .collect()
    }

    /// Metres between samples under placement `p`.
    pub fn spacing(&self, p: &Placement) -> f64 {
        (p[0] * p[4] - p[1] * p[3]).abs().sqrt() * self.step
    }
}

/// How much better the BEV's grey values `bev` correlate with rendering `a` than with `b` over
/// the samples both cover (`None` when they cover less than `MIN_COVER` of the BEV): the duel of two placements on the same
/// evidence.
pub fn duel(bev: &[f32], a: &[f32], b: &[f32]) -> Option<f64> {
    // One pass: n, Σv, Σv², and Σ, Σ², Σ·v for each rendering.
    let mut s = [0.0f64; 9];
    let mut seen = 0usize;
    for k in 0..bev.len() {
        let (v, x, y) = (bev[k], a[k], b[k]);
        seen += usize::from(!v.is_nan());
        if v.is_nan() || x.is_nan() || y.is_nan() {
            continue;
        }
        let (v, x, y) = (f64::from(v), f64::from(x), f64::from(y));
        for (acc, add) in s
            .iter_mut()
            .zip([1.0, v, v * v, x, x * x, x * v, y, y * y, y * v])
        {
            *acc += add;
        }
    }
    let n = s[0];
    if n < 64.0 || n < MIN_COVER * seen as f64 {
        return None;
    }
    let vv = s[2] - s[1] * s[1] / n;
    let r = |sum: f64, sq: f64, cross: f64| {
        let var = sq - sum * sum / n;
        (vv > 1e-12 && var > 1e-12).then(|| (cross - sum * s[1] / n) / (vv * var).sqrt())
    };
    Some(r(s[3], s[4], s[5])? - r(s[6], s[7], s[8])?)
}

impl<'a> Mosaic<'a> {
    pub fn new(tiles: &'a [GalleryTile], origin: LatLon) -> Mosaic<'a> {
        let centres = tiles
            .iter()
            .map(|t| {
                let (e, n) = geo::east_north(origin, t.geo.center);
                [e, n]
            })
            .collect();
        Mosaic {
            tiles: std::borrow::Cow::Borrowed(tiles),
            centres,
        }
    }

    /// The gallery's locally normalised grey values under the BEV's observed samples at
    /// placement `p` (NaN where no tile covers a sample or the BEV saw nothing); `None` when too
    /// few are covered.
    pub fn render(&self, s: &Samples, p: &Placement) -> Option<Vec<f32>> {
        let (w, h) = (s.bev.weight.w, s.bev.weight.h);
        let at = |x: usize, y: usize| {
            let (x, y) = ((x as f64 + 0.5) * s.step, (y as f64 + 0.5) * s.step);
            [p[0] * x + p[1] * y + p[2], p[3] * x + p[4] * y + p[5]]
        };
        // Metres between samples, and the tiles that can hold any of them.
        let spacing = s.spacing(p);
        let corners = [at(0, 0), at(w, 0), at(0, h), at(w, h)];
        let near: Vec<usize> = (0..self.tiles.len())
            .filter(|&i| corners_touch(&corners, self.centres[i], self.half(i)))
            .collect();
        let mut map = Weighted {
            chans: vec![Plane::new(w, h), Plane::new(w, h), Plane::new(w, h)],
            weight: Plane::new(w, h),
        };
        let (mut seen, mut covered) = (0usize, 0usize);
        for y in 0..h {
            for x in 0..w {
                let k = y * w + x;
                if s.bev.weight.data[k] <= 0.0 {
                    continue;
                }
                seen += 1;
                let Some(rgb) = self.sample(&near, at(x, y), spacing) else {
                    continue;
                };
                covered += 1;
                for (chan, v) in map.chans.iter_mut().zip(rgb) {
                    chan.data[k] = v;
                }
                map.weight.data[k] = 1.0;
            }
        }
        if (covered as f64) < MIN_COVER * seen as f64 || covered < 64 {
            return None;
        }
        let g = normalised_grey(&map, s.sigma_px(spacing));
        Some(
            (0..w * h)
                .map(|k| {
                    if map.weight.data[k] > 0.0 {
                        g.data[k]
                    } else {
                        f32::NAN
                    }
                })
                .collect(),
        )
    }
    /// Tile `i`'s centre in metres east/north of the origin.
    pub fn centre(&self, i: usize) -> [f64; 2] {
        self.centres[i]
    }

    /// Half the tile's width and height in metres.
    fn half(&self, i: usize) -> [f64; 2] {
        let g = &self.tiles[i].geo;
        [
            0.5 * f64::from(g.width) * g.meters_per_pixel,
            0.5 * f64::from(g.height) * g.meters_per_pixel,
        ]
    }

    /// The colour at `en` (metres) of the tile among `near` that holds it farthest from its
    /// edges, averaged over a box `spacing` metres wide.
    fn sample(&self, near: &[usize], en: [f64; 2], spacing: f64) -> Option<[f32; 3]> {
        let inside = |&i: &usize| {
            let [hw, hh] = self.half(i);
            let [e, n] = [en[0] - self.centres[i][0], en[1] - self.centres[i][1]];
            let room = (hw - e.abs()).min(hh - n.abs());
            (room > 0.0).then_some((room, i))
        };
        let (_, i) = near
            .iter()
            .filter_map(inside)
            .max_by(|a, b| a.0.total_cmp(&b.0))?;
        let g = &self.tiles[i].geo;
        let px = [
            (en[0] - self.centres[i][0]) / g.meters_per_pixel + f64::from(g.width) / 2.0,
            f64::from(g.height) / 2.0 - (en[1] - self.centres[i][1]) / g.meters_per_pixel,
        ];
        let d = spacing / g.meters_per_pixel / 3.0;
        let mut sum = [0.0f32; 3];
        for dy in [-d, 0.0, d] {
            for dx in [-d, 0.0, d] {
                let v = bilinear(&self.tiles[i].image, px[0] + dx, px[1] + dy);
                for c in 0..3 {
                    sum[c] += v[c] / 9.0;
                }
            }
        }
        Some(sum)
    }
}

/// Whether the box of `corners` reaches the rectangle of half-sides `half` around `c`.
fn corners_touch(corners: &[[f64; 2]; 4], c: [f64; 2], half: [f64; 2]) -> bool {
    let lo = |a: usize| corners.iter().map(|p| p[a]).fold(f64::INFINITY, f64::min);
    let hi = |a: usize| {
        corners
            .iter()
            .map(|p| p[a])
            .fold(f64::NEG_INFINITY, f64::max)
    };
    (0..2).all(|a| lo(a) <= c[a] + half[a] && hi(a) >= c[a] - half[a])
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::localize::absolute::TileGeo;
    use image::{Rgb, RgbImage};

    /// A 400 m street grid (1 m a pixel) of 100 m blocks, each with four roofs whose
    /// brightness differs from block to block: alike in their edges, not in their roofs.
    fn town() -> RgbImage {
        RgbImage::from_fn(400, 400, |x, y| {
            let (bx, by, u, v) = (x / 100, y / 100, x % 100, y % 100);
            if u < 12 || v < 12 {
                return Rgb([60, 60, 60]);
            }
            let (rx, ry) = (u >= 56, v >= 56);
            let (ru, rv) = (u % 44, v % 44);
            if (16..40).contains(&ru) && (16..40).contains(&rv) {
                let mut k = bx * 8 + by * 2 + u32::from(rx) * 32 + u32::from(ry) * 64 + 1;
                for _ in 0..2 {
                    k = ((k >> 16) ^ k).wrapping_mul(0x045d_9f3b);
                }
                let k = ((k >> 16) ^ k) % 4;
                let g = [90u8, 140, 190, 240][k as usize];
                return Rgb([g, g, g]);
            }
            Rgb([70, 120, 60])
        })
    }

    #[test]
    fn the_whole_bev_tells_a_block_from_the_next() {
        let origin = LatLon::new(-45.0, 170.0);
        let map = town();
        // Tiles of 150 m every 100 m, north-up, centred on map pixels (cx, cy).
        let tiles: Vec<GalleryTile> = (0..3)
            .flat_map(|r| (0..3).map(move |c| (75 + 125 * c, 75 + 125 * r)))
            .map(|(cx, cy)| GalleryTile {
                id: format!("{cx}_{cy}"),
                image: image::imageops::crop_imm(&map, cx - 75, cy - 75, 150, 150).to_image(),
                geo: TileGeo {
                    center: geo::from_east_north(
                        origin,
                        f64::from(cx) - 200.0,
                        200.0 - f64::from(cy),
                    ),
                    meters_per_pixel: 1.0,
                    width: 150,
                    height: 150,
                },
            })
            .collect();
        let m = Mosaic::new(&tiles, origin);
        // The BEV: 200 m of the map from pixel (90, 110), seen within a disc.
        let (bx, by) = (90u32, 110u32);
        let bev = image::imageops::crop_imm(&map, bx, by, 200, 200).to_image();
        let mask: Vec<bool> = (0..200 * 200)
            .map(|k| ((k % 200) as f64 - 100.0).hypot((k / 200) as f64 - 100.0) < 95.0)
            .collect();
        let s = Samples::new(&bev, &mask);
        let at = |dx: f64, dy: f64| -> Placement {
            [
                1.0,
                0.0,
                f64::from(bx) - 200.0 + dx,
                0.0,
                -1.0,
                200.0 - f64::from(by) + dy,
            ]
        };
        let grey = s.grey(s.spacing(&at(0.0, 0.0)));
        let truth = m.render(&s, &at(0.0, 0.0)).expect("covered");
        for (dx, dy) in [(100.0, 0.0), (0.0, -100.0), (-100.0, 100.0)] {
            let next = m.render(&s, &at(dx, dy)).expect("covered");
            let lead = duel(&grey, &truth, &next).expect("overlap");
            assert!(lead > 0.1, "a block ({dx}, {dy}) m away: lead {lead:.3}");
            assert!(duel(&grey, &next, &truth).expect("overlap") < 0.0);
        }
        // Off the gallery: nothing to render.
        assert!(m.render(&s, &at(5000.0, 0.0)).is_none());
    }
}
