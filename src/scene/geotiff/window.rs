//! The part of a GeoTIFF to decode: the overview level (a COG's reduced-resolution IFDs) and the
//! pixel window over the search area, decoded chunk by chunk so that only the strips or tiles
//! inside the window are read (and, through [`super::ranged`], fetched).

use super::*;
use crate::geo::BBox;

/// Which part of an orthophoto to read. The default reads all of the full-resolution image.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Want {
    /// The search area (WGS 84): only the pixels over it (and a margin) are decoded.
    pub bbox: Option<BBox>,
    /// The ground resolution the candidates will be cut at: the coarsest overview whose pixels
    /// are no larger is read (the full-resolution image when absent or when none is).
    pub mpp: Option<f64>,
}

/// Pixels kept around the area's footprint, for the bilinear taps of the cut.
const MARGIN_PX: f64 = 2.0;
/// Points per edge of the area mapped to pixels (the edges of a lat/lon box curve in UTM).
const EDGE_POINTS: usize = 8;

/// The image read: its IFD in the chain, its header and georeferencing.
pub(super) struct Level {
    pub(super) index: usize,
    pub(super) header: Header,
    pub(super) georef: Georef,
}

/// A pixel window of a level.
pub(super) struct Win {
    pub(super) x0: u32,
    pub(super) y0: u32,
    pub(super) w: u32,
    pub(super) h: u32,
}

/// The level to read for `want`, the decoder left on it. Overviews are the IFDs after the
/// first with NewSubfileType's reduced-resolution bit and without its mask bit; an overview `s`
/// times smaller has `s` times larger pixels on the same origin.
pub(super) fn level(
    dec: &mut Decoder<Ranged>,
    file: &str,
    base: Header,
    georef: Georef,
    want: &Want,
) -> Result<Level, GeoTiffError> {
    let len = dec.inner().len();
    let fail = |e, what: &str| tiff_error(e, file, what, len);
    let native = mpp_at(
        &georef,
        base.width,
        base.height,
        want.bbox
            .map(|b| LatLon::new((b.south + b.north) / 2.0, (b.west + b.east) / 2.0)),
    );
    let factor = match want.mpp {
        Some(m) if native.is_finite() && native > 0.0 => m / native,
        _ => 1.0,
    };
    let (mut best, mut best_scale, mut i) = (0, 1.0, 0);
    // A directory that does not parse ends the scan: the levels before it are still usable.
    while factor > 1.0 && dec.more_images() {
        i += 1;
        if dec.next_image().is_err() {
            break;
        }
        let subfile = dec
            .find_tag_unsigned::<u32>(Tag::NewSubfileType)
            .ok()
            .flatten()
            .unwrap_or(0);
        if subfile & 1 == 0 || subfile & 4 != 0 {
            continue;
        }
        let (w, _) = dec.dimensions().map_err(|e| fail(e, &format!("IFD {i}")))?;
        let scale = f64::from(base.width) / f64::from(w.max(1));
        if scale <= factor * (1.0 + 1e-9) && scale > best_scale {
            (best, best_scale) = (i, scale);
        }
    }
    if best == 0 {
        if i > 0 {
            dec.seek_to_image(0).map_err(|e| fail(e, "IFD 0"))?;
        }
        return Ok(Level {
            index: 0,
            header: base,
            georef,
        });
    }
    let label = format!("IFD {best}");
    dec.seek_to_image(best).map_err(|e| fail(e, &label))?;
    let at = dec.ifd_pointer().map_or(0, |p| p.0);
    let header = base.ifd(dec.inner(), file, at, &label)?;
    let scale = [
        f64::from(base.width) / f64::from(header.width.max(1)),
        f64::from(base.height) / f64::from(header.height.max(1)),
    ];
    let georef = Georef {
        pixel: [georef.pixel[0] * scale[0], georef.pixel[1] * scale[1]],
        ..georef
    };
    Ok(Level {
        index: best,
        header,
        georef,
    })
}

/// The window of `level` over `bbox` (all of it when absent), refused when empty.
pub(super) fn window(level: &Level, bbox: Option<&BBox>, file: &str) -> Result<Win, GeoTiffError> {
    let (w, h) = (level.header.width, level.header.height);
    let Some(b) = bbox else {
        return Ok(Win { x0: 0, y0: 0, w, h });
    };
    let g = &level.georef;
    let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    for k in 0..=EDGE_POINTS {
        let t = k as f64 / EDGE_POINTS as f64;
        let (lat, lon) = (
            b.south + t * (b.north - b.south),
            b.west + t * (b.east - b.west),
        );
        for p in [(b.south, lon), (b.north, lon), (lat, b.west), (lat, b.east)] {
            let Ok(xy) = g.from_latlon(LatLon::new(p.0, p.1)) else {
                continue;
            };
            let px = g.map_to_pixel(xy);
            for a in 0..2 {
                lo[a] = lo[a].min(px[a]);
                hi[a] = hi[a].max(px[a]);
            }
        }
    }
    let clamp = |v: f64, max: u32| v.clamp(0.0, f64::from(max)) as u32;
    let (x0, x1) = (
        clamp((lo[0] - MARGIN_PX).floor(), w),
        clamp((hi[0] + MARGIN_PX).ceil(), w),
    );
    let (y0, y1) = (
        clamp((lo[1] - MARGIN_PX).floor(), h),
        clamp((hi[1] + MARGIN_PX).ceil(), h),
    );
    if x0 >= x1 || y0 >= y1 {
        return Err(GeoTiffError::OutsideBbox {
            file: file.into(),
            bbox: *b,
        });
    }
    Ok(Win {
        x0,
        y0,
        w: x1 - x0,
        h: y1 - y0,
    })
}

/// The window's 8-bit samples, pixel-interleaved, from the chunks (strips or tiles) that
/// overlap it; planar files are interleaved here.
pub(super) fn decode(
    mut dec: Decoder<Ranged>,
    file: &str,
    layout: &Layout,
    win: &Win,
) -> Result<Samples, GeoTiffError> {
    let len = dec.inner().len();
    let (iw, ih) = dec
        .dimensions()
        .map_err(|e| tiff_error(e, file, "dimensions", len))?;
    let (cw, ch) = dec.chunk_dimensions();
    let chunk_px = u64::from(cw) * u64::from(ch);
    if cw == 0 || ch == 0 || chunk_px > MAX_PIXELS {
        return Err(GeoTiffError::Decode {
            file: file.into(),
            detail: format!("a {cw}×{ch} chunk (strip or tile) is over the pixel limit"),
        });
    }
    let planar = dec
        .find_tag_unsigned::<u16>(Tag::PlanarConfiguration)
        .ok()
        .flatten()
        == Some(2);
    let spp = layout.spp;
    let (planes, chunk_spp) = if planar { (spp, 1) } else { (1, spp) };
    let mut limits = Limits::default();
    let chunk_bytes = chunk_px as usize * chunk_spp;
    limits.decoding_buffer_size = limits.decoding_buffer_size.max(chunk_bytes + 1024);
    let mut dec = dec.with_limits(limits);
    let across = iw.div_ceil(cw);
    let per_plane = across * ih.div_ceil(ch);
    let (ww, wh) = (win.w as usize, win.h as usize);
    let mut data = vec![0u8; ww * wh * spp];
    for cy in win.y0 / ch..=(win.y0 + win.h - 1) / ch {
        for cx in win.x0 / cw..=(win.x0 + win.w - 1) / cw {
            for plane in 0..planes {
                let idx = plane as u32 * per_plane + cy * across + cx;
                let what = format!("chunk {idx} (0-based)");
                let got = dec
                    .read_chunk(idx)
                    .map_err(|e| tiff_error(e, file, &what, len))?;
                let DecodingResult::U8(buf) = got else {
                    return Err(GeoTiffError::Decode {
                        file: file.into(),
                        detail: format!("{what}: the decoder returned non-8-bit samples"),
                    });
                };
                let (dw, dh) = dec.chunk_data_dimensions(idx);
                if buf.len() < dw as usize * dh as usize * chunk_spp {
                    return Err(GeoTiffError::Truncated {
                        file: file.into(),
                        at: format!("{what}: decoded {} bytes", buf.len()),
                    });
                }
                let (ox, oy) = (cx * cw, cy * ch);
                let cols = ox.max(win.x0)..(ox + dw).min(win.x0 + win.w);
                for row in oy.max(win.y0)..(oy + dh).min(win.y0 + win.h) {
                    let src_row = (row - oy) as usize * dw as usize;
                    let dst_row = (row - win.y0) as usize * ww;
                    for col in cols.clone() {
                        let s = (src_row + (col - ox) as usize) * chunk_spp;
                        let d = (dst_row + (col - win.x0) as usize) * spp + plane;
                        data[d..d + chunk_spp].copy_from_slice(&buf[s..s + chunk_spp]);
                    }
                }
            }
        }
    }
    Ok(Samples {
        data,
        pixels: ww * wh,
        spp,
    })
}

/// Ground metres per pixel at `at` (the image centre when absent); see [`native_mpp`].
pub(super) fn mpp_at(g: &Georef, width: u32, height: u32, at: Option<LatLon>) -> f64 {
    let centre = || {
        let xy = g.pixel_to_map([f64::from(width) / 2.0, f64::from(height) / 2.0]);
        g.to_latlon(xy).ok()
    };
    let Some(c) = at.or_else(centre) else {
        return f64::NAN;
    };
    let (px, py) = (g.pixel[0], g.pixel[1]);
    match g.crs {
        Crs::Utm(_) => (px * py).sqrt(),
        Crs::WebMercator => (px * py).sqrt() * c.lat.to_radians().cos(),
        Crs::Wgs84 => {
            let e2 = geo::WGS84_F * (2.0 - geo::WGS84_F);
            let phi = c.lat.to_radians();
            let w = 1.0 - e2 * phi.sin().powi(2);
            let n = geo::WGS84_A / w.sqrt(); // prime vertical radius
            let m = geo::WGS84_A * (1.0 - e2) / w.powf(1.5); // meridional radius
            (px.to_radians() * n * phi.cos() * py.to_radians() * m).sqrt()
        }
    }
}
