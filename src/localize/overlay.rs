//! The BEV resampled onto its tile's north-up pixel grid, so that a map can lay it over the
//! satellite layer at its estimated footprint (transparent where nothing was seen).

use super::absolute::{Similarity2, TileGeo};
use super::bev::Bev;
use crate::geo::{self, BBox};
use image::{Rgba, RgbaImage};

/// Largest overlay side in pixels.
const MAX_SIDE: f64 = 1024.0;

/// The BEV warped by `bev_to_tile` into the tile's pixel grid (at about the BEV's own
/// resolution), and the geographic box it covers.
pub fn north_up(bev: &Bev, bev_to_tile: &Similarity2, tile: &TileGeo) -> (RgbaImage, BBox) {
    let (w, h) = (f64::from(bev.frame.width), f64::from(bev.frame.height));
    let corners = [[0.0, 0.0], [w, 0.0], [w, h], [0.0, h]].map(|p| bev_to_tile.apply(p));
    let (x0, x1) = min_max(corners.iter().map(|c| c[0]));
    let (y0, y1) = min_max(corners.iter().map(|c| c[1]));
    // Output pixels in tile pixels: the BEV's cell, but never more than MAX_SIDE a side.
    let step = bev_to_tile
        .scale
        .max((x1 - x0) / MAX_SIDE)
        .max((y1 - y0) / MAX_SIDE)
        .max(1e-9);
    let (ow, oh) = (
        ((x1 - x0) / step).ceil().max(1.0) as u32,
        ((y1 - y0) / step).ceil().max(1.0) as u32,
    );
    let inv = inverse(bev_to_tile);
    let img = RgbaImage::from_fn(ow, oh, |i, j| {
        let p = [
            x0 + (f64::from(i) + 0.5) * step,
            y0 + (f64::from(j) + 0.5) * step,
        ];
        let [u, v] = inv.apply(p);
        if u < 0.0 || v < 0.0 || u >= w || v >= h {
            return Rgba([0, 0, 0, 0]);
        }
        let (u, v) = (u as u32, v as u32);
        if !bev.mask[(v * bev.frame.width + u) as usize] {
            return Rgba([0, 0, 0, 0]);
        }
        let c = bev.rgb.get_pixel(u, v).0;
        Rgba([c[0], c[1], c[2], 255])
    });
    let x1 = x0 + f64::from(ow) * step;
    let y1 = y0 + f64::from(oh) * step;
    let at = |px: [f64; 2]| {
        let (e, n) = tile.east_north(px);
        geo::from_east_north(tile.center, e, n)
    };
    let (nw, se) = (at([x0, y0]), at([x1, y1]));
    let bbox = BBox {
        west: nw.lon,
        south: se.lat,
        east: se.lon,
        north: nw.lat,
    };
    (img, bbox)
}

/// The geographic box of a tile.
pub fn tile_bounds(tile: &TileGeo) -> BBox {
    let (e, n) = tile.east_north([0.0, 0.0]);
    let nw = geo::from_east_north(tile.center, e, n);
    let se = geo::from_east_north(tile.center, -e, -n);
    BBox {
        west: nw.lon,
        south: se.lat,
        east: se.lon,
        north: nw.lat,
    }
}

fn min_max(v: impl Iterator<Item = f64>) -> (f64, f64) {
    v.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| {
        (a.min(x), b.max(x))
    })
}

fn inverse(s: &Similarity2) -> Similarity2 {
    let inv = Similarity2 {
        theta: -s.theta,
        scale: 1.0 / s.scale,
        t: [0.0, 0.0],
    };
    let t = inv.apply(s.t);
    Similarity2 {
        t: [-t[0], -t[1]],
        ..inv
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geo::LatLon;
    use crate::localize::bev::{BevFrame, rasterise};
    use crate::localize::ground::Plane;
    use nalgebra::Vector3;

    #[test]
    fn a_quarter_turn_lands_where_the_similarity_says() {
        let plane = Plane {
            normal: Vector3::z(),
            d: 0.0,
        };
        let frame = BevFrame::new(&plane, &Vector3::zeros(), &Vector3::y(), 1.0, 8, 4).unwrap();
        let mut bev = rasterise(&[], &frame);
        // One seen red cell at BEV pixel (1, 0).
        bev.mask[1] = true;
        bev.rgb.put_pixel(1, 0, image::Rgb([255, 0, 0]));
        let s = Similarity2 {
            theta: std::f64::consts::FRAC_PI_2,
            scale: 2.0,
            t: [100.0, 50.0],
        };
        let tile = TileGeo {
            center: LatLon::new(10.0, 20.0),
            meters_per_pixel: 0.5,
            width: 256,
            height: 256,
        };
        let (img, bbox) = north_up(&bev, &s, &tile);
        // 8×4 BEV px at scale 2, turned: 8×16 tile px, 4×8 output px at step 2.
        assert_eq!(img.dimensions(), (4, 8));
        let red: Vec<(u32, u32)> = img
            .enumerate_pixels()
            .filter(|(_, _, p)| p.0[3] == 255)
            .map(|(x, y, _)| (x, y))
            .collect();
        // BEV (1.5, 0.5) → tile (100 − 1, 50 + 3) = (99, 53); the box starts at (92, 50).
        assert_eq!(red, vec![(3, 1)]);
        let inv = inverse(&s);
        let back = inv.apply(s.apply([3.0, -7.0]));
        assert!((back[0] - 3.0).abs() < 1e-9 && (back[1] + 7.0).abs() < 1e-9);
        assert!(bbox.north > bbox.south && bbox.east > bbox.west);
        let tb = tile_bounds(&tile);
        assert!(tb.west < 20.0 && tb.east > 20.0 && tb.south < 10.0 && tb.north > 10.0);
    }
}
