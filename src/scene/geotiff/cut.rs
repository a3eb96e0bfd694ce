//! A `geotiff` gallery's candidates: squares on a local east/north grid over the orthophoto (or
//! the part of it inside the scene's bbox), each cut true-north-up at one ground resolution, so
//! that every candidate has its own centre and metres per pixel whatever the file's CRS.

use super::{Ortho, native_mpp, resample_north_up};
use crate::geo::{self, BBox, LatLon};
use crate::scene::xyz::{self, SourceError};
use crate::scene::{Footprint, GeotiffSource};
use image::RgbImage;

/// Least share of a candidate's pixels that must hold data (not nodata, alpha 0 or outside the
/// file) for it to be searched.
pub const MIN_VALID: f64 = 0.5;

fn err(field: &str, problem: String) -> SourceError {
    SourceError {
        field: field.into(),
        problem,
    }
}

/// Checks what needs no file: the path, crop, stride, resolution and bbox. An http(s) URL is
/// read by range requests natively and fetched whole by the page.
pub fn check(src: &GeotiffSource) -> Result<(), SourceError> {
    if src.url.is_empty() {
        return Err(err("url", "is empty".into()));
    }
    xyz::check_crop(src.crop_px, src.stride_px)?;
    if let Some(m) = src.meters_per_pixel
        && !(m.is_finite() && (0.01..=100.0).contains(&m))
    {
        return Err(err("meters_per_pixel", format!("{m} is not in 0.01..=100")));
    }
    if let Some(b) = src.bbox {
        xyz::check_bbox(&b)?;
    }
    Ok(())
}

/// The orthophoto's extent in WGS 84 (the box around its corners and edge midpoints).
pub fn extent(o: &Ortho) -> Result<BBox, SourceError> {
    let (w, h) = (f64::from(o.width), f64::from(o.height));
    let mut pts = Vec::new();
    for (x, y) in [(0.0, 0.0), (0.5, 0.0), (1.0, 0.0), (0.0, 0.5), (1.0, 0.5)]
        .into_iter()
        .chain([(0.0, 1.0), (0.5, 1.0), (1.0, 1.0)])
    {
        let xy = o.georef.pixel_to_map([x * w, y * h]);
        let p = o.georef.to_latlon(xy).map_err(|e| {
            err(
                "url",
                format!("the orthophoto's corner ({x}·width, {y}·height) is not on Earth: {e}"),
            )
        })?;
        pts.push(p);
    }
    let fold =
        |f: fn(f64, f64) -> f64, g: fn(&LatLon) -> f64, init: f64| pts.iter().map(g).fold(init, f);
    Ok(BBox {
        west: fold(f64::min, |p| p.lon, f64::INFINITY),
        east: fold(f64::max, |p| p.lon, f64::NEG_INFINITY),
        south: fold(f64::min, |p| p.lat, f64::INFINITY),
        north: fold(f64::max, |p| p.lat, f64::NEG_INFINITY),
    })
}

/// The candidates of a `geotiff` source over the decoded orthophoto `o`: `crop_px` squares every
/// `stride_px` at `meters_per_pixel` (the file's own ground resolution by default), ids
/// `g{column}_{row}` from the north-west.
pub fn candidates(src: &GeotiffSource, o: &Ortho) -> Result<Vec<Footprint>, SourceError> {
    check(src)?;
    let mpp = src.meters_per_pixel.unwrap_or_else(|| native_mpp(o));
    if !mpp.is_finite() || mpp <= 0.0 {
        return Err(err(
            "url",
            "the orthophoto's ground resolution is not defined at its centre".into(),
        ));
    }
    let e = extent(o)?;
    let area = match src.bbox {
        None => e,
        Some(b) => BBox {
            west: b.west.max(e.west),
            east: b.east.min(e.east),
            south: b.south.max(e.south),
            north: b.north.min(e.north),
        },
    };
    if area.west >= area.east || area.south >= area.north {
        return Err(err(
            "bbox",
            format!("does not overlap the orthophoto, which covers {e:?}"),
        ));
    }
    local_grid(&area, src.crop_px, src.stride_px, mpp, 'g')
}

/// Squares of `crop_px` at `mpp` every `stride_px` on a local east/north grid over `area`
/// (WGS 84), from its north-west corner; ids `{prefix}{column}_{row}`. Shared by the `geotiff`
/// and `wms` galleries.
pub fn local_grid(
    area: &BBox,
    crop_px: u32,
    stride_px: u32,
    mpp: f64,
    prefix: char,
) -> Result<Vec<Footprint>, SourceError> {
    let origin = LatLon::new(
        (area.south + area.north) / 2.0,
        (area.west + area.east) / 2.0,
    );
    let at = |lat: f64, lon: f64| geo::east_north(origin, LatLon::new(lat, lon));
    let width_m = at(origin.lat, area.east).0 - at(origin.lat, area.west).0;
    let height_m = at(area.north, origin.lon).1 - at(area.south, origin.lon).1;
    let (side, step) = (f64::from(crop_px) * mpp, f64::from(stride_px) * mpp);
    if width_m < side || height_m < side {
        return Err(err(
            "crop_px",
            format!(
                "{crop_px} px at {mpp:.3} m is {side:.0} m, more than the {width_m:.0}×{height_m:.0} m area"
            ),
        ));
    }
    let steps = |len: f64| ((len - side) / step).floor() as usize + 1;
    let (nx, ny) = (steps(width_m), steps(height_m));
    if nx * ny > xyz::MAX_CANDIDATES {
        return Err(err(
            "stride_px",
            format!("cuts {} candidates, over {}", nx * ny, xyz::MAX_CANDIDATES),
        ));
    }
    let mut out = Vec::with_capacity(nx * ny);
    for row in 0..ny {
        for col in 0..nx {
            let east = -width_m / 2.0 + side / 2.0 + col as f64 * step;
            let north = height_m / 2.0 - side / 2.0 - row as f64 * step;
            out.push(Footprint {
                id: format!("{prefix}{col}_{row}"),
                center: geo::from_east_north(origin, east, north),
                meters_per_pixel: mpp,
                width_px: crop_px,
                height_px: crop_px,
            });
        }
    }
    Ok(out)
}

/// The candidate `fp` cut from `o` north-up (pixels without data black); `None` when less than
/// [`MIN_VALID`] of it holds data.
pub fn cut(o: &Ortho, fp: &Footprint) -> Option<RgbImage> {
    let (rgb, valid) = resample_north_up(o, fp.center, fp.meters_per_pixel, fp.width_px);
    let share = valid.iter().filter(|v| **v).count() as f64 / valid.len() as f64;
    (share >= MIN_VALID).then(|| RgbImage::from_raw(fp.width_px, fp.width_px, rgb))?
}
