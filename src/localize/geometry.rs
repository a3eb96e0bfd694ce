//! The geometry between the reconstruction, its BEVs and the gallery's tiles: where the clip
//! looks, which tiles cover a place, a placement's footprint and centre, the alignment's working
//! rasters, and the similarity that carries an alignment from one BEV to another.

use super::*;

/// The mean of the registered cameras' optical-axis intersections with the ground plane.
pub(super) fn look_point(rec: &Reconstruction, plane: &ground::Plane) -> Option<Vector3<f64>> {
    let hits: Vec<Vector3<f64>> = rec
        .frames
        .iter()
        .filter_map(|f| {
            let p = f.camera_to_world?;
            let d = p.r.column(2).into_owned();
            let down = -plane.normal.dot(&d);
            (down > 1e-3).then(|| p.t + d * (plane.height(&p.t) / down))
        })
        .collect();
    (!hits.is_empty()).then(|| hits.iter().sum::<Vector3<f64>>() / hits.len() as f64)
}

/// Up to `n` tiles not in `taken` whose footprint holds `point` (metres east/north of `origin`)
/// with a 10 % margin, nearest first.
pub(super) fn covering(
    tiles: &[GalleryTile],
    origin: crate::geo::LatLon,
    point: [f64; 2],
    taken: &[usize],
    n: usize,
) -> Vec<usize> {
    let mut hits: Vec<(f64, usize)> = tiles
        .iter()
        .enumerate()
        .filter(|(i, _)| !taken.contains(i))
        .filter_map(|(i, t)| {
            let (e, no) = crate::geo::east_north(origin, t.geo.center);
            let hw = 0.4 * f64::from(t.geo.width) * t.geo.meters_per_pixel;
            let hh = 0.4 * f64::from(t.geo.height) * t.geo.meters_per_pixel;
            let (dx, dy) = (point[0] - e, point[1] - no);
            (dx.abs() <= hw && dy.abs() <= hh).then_some((dx.hypot(dy), i))
        })
        .collect();
    hits.sort_by(|a, b| a.0.total_cmp(&b.0));
    hits.into_iter().take(n).map(|h| h.1).collect()
}

/// Where a candidate puts the BEV centre, in metres east/north of `origin` (NaN when it could
/// not be aligned: a verdict against), with its tile's footprint.
pub(super) fn placement(
    c: &Candidate,
    f: &BevFrame,
    tiles: &[GalleryTile],
    origin: crate::geo::LatLon,
) -> validate::Placement {
    let g = &tiles[c.tile].geo;
    let at = |px: [f64; 2]| {
        let (e, n) = g.east_north(px);
        crate::geo::east_north(origin, crate::geo::from_east_north(g.center, e, n))
    };
    let (w, top) = at([0.0, 0.0]);
    let (east, bottom) = at([f64::from(g.width), f64::from(g.height)]);
    let (centre, theta) = c.alignment.map_or(([f64::NAN; 2], f64::NAN), |a| {
        let (e, n) = at(sim(&a).apply([f64::from(f.width) / 2.0, f64::from(f.height) / 2.0]));
        ([e, n], a.theta)
    });
    validate::Placement {
        east_north: centre,
        theta,
        footprint: [w, bottom, east, top],
    }
}

/// Tile pixels per BEV pixel for alignment: the BEV's own density-limited resolution (metres
/// per cell) over the tile's, at least 1.
pub(super) fn shrink(bev_cell_m: f64, tile_mpp: f64) -> u32 {
    (bev_cell_m / tile_mpp).round().clamp(1.0, 8.0) as u32
}

/// Tile side (pixels) below which the matcher is not asked to work.
pub(super) const ALIGN_SIDE: u32 = 256;

/// A raster resized to `side`×`side`: colours bilinearly, the mask by nearest neighbour.
pub(super) fn upsample(r: &Raster, side: u32) -> Raster {
    let (w, h) = r.rgb.dimensions();
    if (w, h) == (side, side) {
        return r.clone();
    }
    let rgb = image::imageops::resize(&r.rgb, side, side, image::imageops::FilterType::Triangle);
    let mask = (0..side * side)
        .map(|k| {
            let x = ((k % side) as u64 * u64::from(w) / u64::from(side)) as usize;
            let y = ((k / side) as u64 * u64::from(h) / u64::from(side)) as usize;
            r.mask[y * w as usize + x]
        })
        .collect();
    Raster { rgb, mask }
}

/// The BEV's colours and mask as the matcher's input.
pub(super) fn raster_of(b: &Bev) -> Raster {
    Raster {
        rgb: b.rgb.clone(),
        mask: b.mask.clone(),
    }
}

pub(super) fn cancel(go_on: bool) -> Result<(), LocalizeError> {
    if go_on {
        Ok(())
    } else {
        Err(LocalizeError::Cancelled)
    }
}

pub(super) fn sim(a: &Alignment) -> Similarity2 {
    Similarity2 {
        theta: a.theta,
        scale: a.scale,
        t: a.t,
    }
}

/// Half-side of the square around the centroid holding 96 % of the points (local units) and a
/// cell size giving about two points per seen cell, within `max_px` cells a side.
pub(super) fn footprint(frame: &BevFrame, pts: &[Vector3<f64>], max_px: u32) -> (f64, f64) {
    let mut r: Vec<f64> = pts
        .iter()
        .map(|p| {
            let ([x, y], _) = frame.to_px(p);
            x.abs().max(y.abs())
        })
        .collect();
    r.sort_by(f64::total_cmp);
    let half = r[(r.len() * 96 / 100).min(r.len() - 1)].max(1e-9);
    let cell = ((2.0 * half).powi(2) / (pts.len() as f64 / 2.0)).sqrt();
    (half, cell.max(2.0 * half / f64::from(max_px)))
}

/// The direction in the ground plane that the alignment maps to tile north (image up).
pub(super) fn rotate_to_north(f: &BevFrame, a: &Alignment) -> Vector3<f64> {
    // Tile up is (0, −1) in pixels; R(−θ) takes it back to BEV pixels (−sin θ, −cos θ), and BEV
    // pixel y points to −north.
    let (s, c) = a.theta.sin_cos();
    f.north * c - f.east * s
}

/// An alignment `a` of a BEV drawn in frame `from` as the similarity from frame `to`'s pixels
/// into the same tile's (both frames lie on one ground plane, so the composite is one).
pub(super) fn carry(a: &Alignment, from: &BevFrame, to: &BevFrame) -> Similarity2 {
    let map = |px: [f64; 2]| sim(a).apply(from.to_px(&to.from_px(px)).0);
    let (o, x) = (map([0.0, 0.0]), map([1.0, 0.0]));
    let d = [x[0] - o[0], x[1] - o[1]];
    Similarity2 {
        theta: d[1].atan2(d[0]).rem_euclid(std::f64::consts::TAU),
        scale: d[0].hypot(d[1]),
        t: o,
    }
}
