//! `xyz` galleries: Web Mercator tiles covering a bbox, mosaicked and cut into square candidates
//! `z{zoom}_{px}_{py}` (the candidate's top-left global pixel), as SCENE_FORMAT.md says.

use super::SceneFiles;
use super::{Footprint, XyzSource};
use crate::geo::{self, BBox, LatLon, TILE_SIZE};
use image::{RgbImage, imageops};

/// Highest zoom accepted (no provider serves more).
pub const MAX_ZOOM: u32 = 24;
/// Most candidates one gallery may cut.
pub const MAX_CANDIDATES: usize = 20_000;
/// Largest mosaic, in pixels (about 200 MB of RGB).
pub const MAX_MOSAIC_PX: u64 = 64 * 1024 * 1024;

/// A problem with a gallery source (`xyz`, `geotiff`), `field` relative to `gallery`.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{field}: {problem}")]
pub struct SourceError {
    pub field: String,
    pub problem: String,
}

fn err(field: &str, problem: String) -> SourceError {
    SourceError {
        field: field.into(),
        problem,
    }
}

/// A global pixel rectangle `[x0, x1) × [y0, y1)` at a zoom.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PixelRect {
    pub x0: u32,
    pub y0: u32,
    pub x1: u32,
    pub y1: u32,
}

/// The bbox as a global pixel rectangle at the source's zoom.
pub fn pixel_rect(src: &XyzSource) -> Result<PixelRect, SourceError> {
    if src.zoom > MAX_ZOOM {
        return Err(err("zoom", format!("{} is above {MAX_ZOOM}", src.zoom)));
    }
    let b = src.bbox;
    check_bbox(&b)?;
    if b.south.abs().max(b.north.abs()) > geo::MERCATOR_MAX_LAT {
        return Err(err(
            "bbox",
            format!("{b:?} is outside the Web Mercator square"),
        ));
    }
    let px = |lat, lon| geo::to_global_px(LatLon::new(lat, lon), src.zoom);
    let (xw, yn) = px(b.north, b.west).map_err(|e| err("bbox", e.to_string()))?;
    let (xe, ys) = px(b.south, b.east).map_err(|e| err("bbox", e.to_string()))?;
    Ok(PixelRect {
        x0: xw.floor() as u32,
        y0: yn.floor() as u32,
        x1: xe.ceil() as u32,
        y1: ys.ceil() as u32,
    })
}

/// Checks a source's candidate side and the stride between candidates (pixels).
pub fn check_crop(crop_px: u32, stride_px: u32) -> Result<(), SourceError> {
    if !(16..=4096).contains(&crop_px) {
        return Err(err("crop_px", format!("{crop_px} is not in 16..=4096")));
    }
    if stride_px == 0 || stride_px > crop_px {
        return Err(err(
            "stride_px",
            format!("{stride_px} is not in 1..=crop_px ({crop_px})"),
        ));
    }
    Ok(())
}

/// Checks that a bbox is finite, on Earth and not empty.
pub fn check_bbox(b: &BBox) -> Result<(), SourceError> {
    let fin = [b.west, b.south, b.east, b.north]
        .iter()
        .all(|v| v.is_finite());
    if !fin || b.west < -180.0 || b.east > 180.0 || b.south < -90.0 || b.north > 90.0 {
        return Err(err(
            "bbox",
            format!("{b:?} is not a longitude/latitude box"),
        ));
    }
    if b.west >= b.east || b.south >= b.north {
        return Err(err(
            "bbox",
            format!("{b:?} needs west < east and south < north"),
        ));
    }
    Ok(())
}

/// The candidates of an `xyz` source, checking the template, zoom, bbox, crop and stride.
pub fn candidates(src: &XyzSource) -> Result<Vec<Footprint>, SourceError> {
    check_template(&src.url)?;
    check_crop(src.crop_px, src.stride_px)?;
    let PixelRect { x0, y0, x1, y1 } = pixel_rect(src)?;
    let (w, h) = (x1 - x0, y1 - y0);
    if w < src.crop_px || h < src.crop_px {
        let problem = format!(
            "is {w}×{h} px at zoom {}, smaller than crop_px {}",
            src.zoom, src.crop_px
        );
        return Err(err("bbox", problem));
    }
    if u64::from(w) * u64::from(h) > MAX_MOSAIC_PX {
        return Err(err(
            "bbox",
            format!(
                "is {w}×{h} px at zoom {}, over {MAX_MOSAIC_PX} px",
                src.zoom
            ),
        ));
    }
    let steps = |len: u32| (len - src.crop_px) / src.stride_px + 1;
    let n = steps(w) as usize * steps(h) as usize;
    if n > MAX_CANDIDATES {
        return Err(err(
            "stride_px",
            format!("cuts {n} candidates, over {MAX_CANDIDATES}"),
        ));
    }
    let half = f64::from(src.crop_px) / 2.0;
    let mut out = Vec::with_capacity(n);
    for j in 0..steps(h) {
        for i in 0..steps(w) {
            let (px, py) = (x0 + i * src.stride_px, y0 + j * src.stride_px);
            let c = geo::from_global_px(f64::from(px) + half, f64::from(py) + half, src.zoom)
                .map_err(|e| err("zoom", e.to_string()))?;
            out.push(Footprint {
                id: format!("z{}_{px}_{py}", src.zoom),
                center: c,
                meters_per_pixel: geo::mercator_mpp(c.lat, src.zoom)
                    .map_err(|e| err("bbox", e.to_string()))?,
                width_px: src.crop_px,
                height_px: src.crop_px,
            });
        }
    }
    Ok(out)
}

/// Templates are `http(s)://…` or relative to the scene folder, with `{z}`, `{x}` and `{y}`.
pub fn check_template(url: &str) -> Result<(), SourceError> {
    for key in ["{z}", "{x}", "{y}"] {
        if !url.contains(key) {
            return Err(err("url", format!("{url:?} has no {key}")));
        }
    }
    let remote = super::is_http(url);
    let relative =
        !url.contains(':') && !url.starts_with('/') && !url.split('/').any(|c| c == "..");
    if !remote && !relative {
        return Err(err(
            "url",
            format!("{url:?} is neither http(s):// nor relative to the scene"),
        ));
    }
    Ok(())
}

/// A template filled in for one tile.
pub fn tile_url(template: &str, z: u32, x: u32, y: u32) -> String {
    template
        .replace("{z}", &z.to_string())
        .replace("{x}", &x.to_string())
        .replace("{y}", &y.to_string())
}

/// Where tiles come from.
pub trait TileFetcher {
    /// The encoded image of tile (x, y) at zoom z, or why it could not be had.
    fn fetch(&self, z: u32, x: u32, y: u32) -> Result<Vec<u8>, String>;
}

/// A scene's tiles at its template's paths: under the scene folder natively; in a browser, the
/// tiles the page fetched (keyed by the same filled-in template, URL or relative path).
pub struct SceneTiles<'a> {
    pub files: &'a dyn SceneFiles,
    pub template: String,
}

impl<'a> SceneTiles<'a> {
    pub fn new(files: &'a dyn SceneFiles, src: &XyzSource) -> Self {
        SceneTiles {
            files,
            template: src.url.clone(),
        }
    }
}

impl TileFetcher for SceneTiles<'_> {
    fn fetch(&self, z: u32, x: u32, y: u32) -> Result<Vec<u8>, String> {
        self.files.read(&tile_url(&self.template, z, x, y))
    }
}

/// Every tile (z, x, y) that the source's bbox needs, row by row.
pub fn tiles(src: &XyzSource) -> Result<Vec<(u32, u32, u32)>, SourceError> {
    let PixelRect { x0, y0, x1, y1 } = pixel_rect(src)?;
    let t = TILE_SIZE as u32;
    Ok((y0 / t..=(y1 - 1) / t)
        .flat_map(|ty| (x0 / t..=(x1 - 1) / t).map(move |tx| (src.zoom, tx, ty)))
        .collect())
}

/// The bbox's tiles pasted together; tiles that failed are left black and listed.
#[derive(Debug)]
pub struct Mosaic {
    /// Global pixel of the image's top-left corner.
    pub origin: (u32, u32),
    pub image: RgbImage,
    /// One line per tile that could not be fetched or decoded.
    pub failed: Vec<String>,
}

/// Fetches and pastes every tile covering the source's bbox. Fails only when no tile arrived.
pub fn mosaic(src: &XyzSource, fetcher: &dyn TileFetcher) -> Result<Mosaic, SourceError> {
    let PixelRect { x0, y0, x1, y1 } = pixel_rect(src)?;
    let t = TILE_SIZE as u32;
    let mut image = RgbImage::new(x1 - x0, y1 - y0);
    let mut failed = Vec::new();
    let mut arrived = 0;
    for (_, tx, ty) in tiles(src)? {
        let name = format!("tile {}/{tx}/{ty}", src.zoom);
        let tile = fetcher
            .fetch(src.zoom, tx, ty)
            .and_then(|b| super::files::decode(&b, "the tile"))
            .map(|i| i.to_rgb8())
            .and_then(|i| match i.dimensions() {
                (w, h) if w == t && h == t => Ok(i),
                (w, h) => Err(format!("is {w}×{h}, expected {t}×{t}")),
            });
        match tile {
            Ok(i) => {
                let (ox, oy) = (
                    i64::from(tx * t) - i64::from(x0),
                    i64::from(ty * t) - i64::from(y0),
                );
                imageops::replace(&mut image, &i, ox, oy);
                arrived += 1;
            }
            Err(e) => failed.push(format!("{name}: {e}")),
        }
    }
    if arrived == 0 {
        let first = failed.first().cloned().unwrap_or_default();
        return Err(err(
            "url",
            format!(
                "no tile could be had ({} failed; first: {first})",
                failed.len()
            ),
        ));
    }
    Ok(Mosaic {
        origin: (x0, y0),
        image,
        failed,
    })
}

/// Cuts one candidate (by its id's top-left pixel) out of a mosaic.
pub fn cut(m: &Mosaic, src: &XyzSource, id: &str) -> Option<RgbImage> {
    let rest = id.strip_prefix(&format!("z{}_", src.zoom))?;
    let (px, py) = rest.split_once('_')?;
    let (px, py): (u32, u32) = (px.parse().ok()?, py.parse().ok()?);
    let (x, y) = (px.checked_sub(m.origin.0)?, py.checked_sub(m.origin.1)?);
    let c = src.crop_px;
    if x + c > m.image.width() || y + c > m.image.height() {
        return None;
    }
    Some(imageops::crop_imm(&m.image, x, y, c, c).to_image())
}
