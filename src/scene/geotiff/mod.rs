//! GeoTIFF orthophoto reader: 8-bit grey, palette, RGB, RGBA, RGB+extra bands (e.g. NIR) and
//! JPEG-in-TIFF (YCbCr), in EPSG:4326, EPSG:3857 or a WGS 84 UTM zone, north-up only.
//!
//! Decoding is the `tiff` crate's (deflate, LZW, PackBits, JPEG; strips or tiles); the
//! georeferencing (GeoTIFF 1.0 tags and GeoKeys) is read here. The bytes come from a
//! [`ByteSource`] (a file in memory, or a COG over http(s) by range requests): only the search
//! area's window is decoded (its strips or tiles fetched), from the coarsest overview (a COG's
//! reduced-resolution IFDs) no coarser than the candidates' resolution ([`Want`]); internal
//! masks are ignored.
//!
//! Pixel coordinates are continuous, as in GDAL: (0, 0) is the top-left corner of pixel (0, 0)
//! and the centre of pixel (i, j) is (i + 0.5, j + 0.5). Map coordinates are the CRS's x, y:
//! easting/northing in metres, or longitude/latitude in degrees for EPSG:4326.

use crate::geo::{self, GeoError, LatLon, Utm, UtmZone};
use std::f64::consts::PI;
use std::io::ErrorKind;
use tiff::TiffError;
use tiff::decoder::{ChunkType, Decoder, DecodingResult, Limits};
use tiff::tags::Tag;

mod cut;
mod ranged;
mod tags;
mod window;
mod write;
pub use cut::{MIN_VALID, candidates, check, cut, extent, local_grid};
pub use ranged::ByteSource;
use ranged::Ranged;
use tags::{
    Header, Tags, check_chunks, check_header, read_georef, read_layout, tiff_error, ycbcr_to_rgb,
};
pub use window::Want;
use window::{Level, Win};
pub use write::write;

/// Largest image read, in pixels (checked from the header, before decoding).
pub const MAX_PIXELS: u64 = 64_000_000;

const TAG_GDAL_METADATA: u16 = 42112;
/// GeoKey ids and values (GeoTIFF 1.0, section 6.3), for the reader and the writer.
const KEY_MODEL_TYPE: u16 = 1024;
const KEY_RASTER_TYPE: u16 = 1025;
const KEY_GEOGRAPHIC_TYPE: u16 = 2048;
const KEY_PROJECTED_CS_TYPE: u16 = 3072;
const MODEL_PROJECTED: u16 = 1;
const MODEL_GEOGRAPHIC: u16 = 2;
const RASTER_PIXEL_IS_AREA: u16 = 1;
const RASTER_PIXEL_IS_POINT: u16 = 2;
const USER_DEFINED: u16 = 32767;

/// Why a GeoTIFF could not be read. The message starts with the file name and names the
/// problem in one line.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GeoTiffError {
    #[error("{file}: not a TIFF file ({detail})")]
    NotTiff { file: String, detail: String },
    #[error("{file}: truncated at {at}")]
    Truncated { file: String, at: String },
    #[error(
        "{file}: rotated or sheared raster ({detail}); only north-up images are supported, \
         warp it with gdalwarp first"
    )]
    Rotated { file: String, detail: String },
    #[error(
        "{file}: unsupported CRS ({crs}); reproject with gdalwarp -t_srs EPSG:4326, EPSG:3857 \
         or a WGS 84 UTM zone (EPSG:326xx/327xx)"
    )]
    UnsupportedCrs {
        file: String,
        /// None for a user-defined CRS.
        epsg: Option<u32>,
        crs: String,
    },
    #[error(
        "{file}: unsupported compression ({compression}); convert with \
         gdal_translate -co COMPRESS=DEFLATE"
    )]
    UnsupportedCompression { file: String, compression: String },
    #[error("{file}: unsupported sample format: {detail}")]
    UnsupportedSampleFormat { file: String, detail: String },
    #[error(
        "{file}: too large: {width}×{height} pixels is over the {limit} Mpx limit",
        limit = MAX_PIXELS / 1_000_000
    )]
    TooLarge {
        file: String,
        width: u32,
        height: u32,
    },
    #[error("{file}: missing georeferencing: {detail}")]
    MissingGeoref { file: String, detail: String },
    #[error("{file}: cannot decode: {detail}")]
    Decode { file: String, detail: String },
    #[error("{file}: the scene's bbox {bbox:?} does not overlap the orthophoto")]
    OutsideBbox {
        file: String,
        bbox: crate::geo::BBox,
    },
}

/// The coordinate reference systems read.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Crs {
    /// EPSG:4326, map x = longitude, y = latitude in degrees.
    Wgs84,
    /// EPSG:3857 (also 900913, 3785), spherical Mercator on the WGS 84 semi-major axis.
    WebMercator,
    /// EPSG:326zz (north) and 327zz (south).
    Utm(UtmZone),
}

impl Crs {
    /// The CRS of an EPSG code, if supported.
    pub fn from_epsg(code: u32) -> Option<Crs> {
        match code {
            4326 => Some(Crs::Wgs84),
            3857 | 900913 | 3785 => Some(Crs::WebMercator),
            32601..=32660 => Some(Crs::Utm(UtmZone {
                number: (code - 32600) as u8,
                north: true,
            })),
            32701..=32760 => Some(Crs::Utm(UtmZone {
                number: (code - 32700) as u8,
                north: false,
            })),
            _ => None,
        }
    }

    /// The canonical EPSG code.
    pub fn epsg(self) -> u32 {
        match self {
            Crs::Wgs84 => 4326,
            Crs::WebMercator => 3857,
            Crs::Utm(z) => (if z.north { 32600 } else { 32700 }) + u32::from(z.number),
        }
    }
}

/// North-up georeferencing: map = origin + (px · pixel[0], −py · pixel[1]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Georef {
    pub crs: Crs,
    /// Map x, y of the top-left corner of pixel (0, 0).
    pub origin: [f64; 2],
    /// Pixel width and height in map units, both positive (y grows down the image).
    pub pixel: [f64; 2],
}

impl Georef {
    /// Continuous pixel coordinates → map x, y.
    pub fn pixel_to_map(&self, px: [f64; 2]) -> [f64; 2] {
        [
            self.origin[0] + px[0] * self.pixel[0],
            self.origin[1] - px[1] * self.pixel[1],
        ]
    }

    /// Map x, y → continuous pixel coordinates.
    pub fn map_to_pixel(&self, xy: [f64; 2]) -> [f64; 2] {
        [
            (xy[0] - self.origin[0]) / self.pixel[0],
            (self.origin[1] - xy[1]) / self.pixel[1],
        ]
    }

    /// Map x, y → WGS 84.
    pub fn to_latlon(&self, xy: [f64; 2]) -> Result<LatLon, GeoError> {
        match self.crs {
            Crs::Wgs84 => LatLon::new(xy[1], xy[0]).validate(),
            Crs::WebMercator => {
                let lon = (xy[0] / geo::WGS84_A).to_degrees();
                let lat = (xy[1] / geo::WGS84_A).sinh().atan().to_degrees();
                LatLon::new(lat, lon).validate()
            }
            Crs::Utm(zone) => geo::from_utm(Utm {
                zone,
                easting: xy[0],
                northing: xy[1],
            }),
        }
    }

    /// WGS 84 → map x, y (Web Mercator clamps latitude to its square).
    pub fn from_latlon(&self, p: LatLon) -> Result<[f64; 2], GeoError> {
        let p = p.validate()?;
        Ok(match self.crs {
            Crs::Wgs84 => [p.lon, p.lat],
            Crs::WebMercator => {
                let phi = p
                    .lat
                    .clamp(-geo::MERCATOR_MAX_LAT, geo::MERCATOR_MAX_LAT)
                    .to_radians();
                [
                    geo::WGS84_A * p.lon.to_radians(),
                    geo::WGS84_A * (PI / 4.0 + phi / 2.0).tan().ln(),
                ]
            }
            Crs::Utm(zone) => {
                let u = geo::to_utm_in(p, zone)?;
                [u.easting, u.northing]
            }
        })
    }
}

/// A decoded orthophoto, row-major from the top-left pixel.
#[derive(Debug, Clone, PartialEq)]
pub struct Ortho {
    pub width: u32,
    pub height: u32,
    /// 3 bytes a pixel.
    pub rgb: Vec<u8>,
    /// False where alpha is 0 or every (non-alpha) band equals GDAL_NODATA.
    pub valid: Vec<bool>,
    pub georef: Georef,
}

/// The sample layout, from the tags.
struct Layout {
    colour: Colour,
    /// Samples per pixel in the decoder's output.
    spp: usize,
    /// The alpha sample in the output, and whether it is associated (premultiplied).
    alpha: Option<(usize, bool)>,
    /// Decode as MINISBLACK (see [`decode`]).
    as_grey: bool,
}

/// How the samples of a pixel become RGB.
enum Colour {
    Grey,
    Rgb,
    YCbCr,
    /// 256 entries, already reduced to 8 bits.
    Palette(Vec<[u8; 3]>),
}

/// Decodes all of a GeoTIFF held in memory; `file` names it in errors. See [`read_from`].
pub fn read(bytes: &[u8], file: &str) -> Result<Ortho, GeoTiffError> {
    read_from(&bytes, file, &Want::default())
}

/// Decodes the part of a GeoTIFF that `want` asks for; `file` names it in errors. The
/// orthophoto returned is that window, georeferenced as such (for EPSG:3857 and EPSG:4326 its
/// default ground resolution is therefore the one at the window's centre).
///
/// Bands: 1 grey (replicated to RGB) or 8-bit palette (expanded); 3 RGB (or YCbCr); more than 3:
/// the first three are R, G, B (also for MINISBLACK files, GDAL's layout for uninterpreted
/// bands) and the first band that is alpha (ExtraSamples 1 or 2, unless GDAL's metadata gives
/// it another colour interpretation, as GDAL does for a 4th NIR band) masks the image; other
/// extra bands, such as NIR, are dropped. Associated (premultiplied) alpha is divided out.
pub fn read_from(src: &dyn ByteSource, file: &str, want: &Want) -> Result<Ortho, GeoTiffError> {
    let mut r = Ranged::new(src);
    let len = r.len();
    // IFD 0's size is checked before the decoder, which reads the chunk tables.
    let header = check_header(&mut r, file)?;
    check_size(header.width, header.height, file, want.bbox.is_none())?;
    let mut dec = Decoder::new(r).map_err(|e| tiff_error(e, file, "IFD 0", len))?;
    let georef = read_georef(&mut Tags {
        dec: &mut dec,
        file,
        len,
    })?;
    let level = window::level(&mut dec, file, header, georef, want)?;
    let mut tags = Tags {
        dec: &mut dec,
        file,
        len,
    };
    let layout = read_layout(&mut tags)?;
    let nodata = tags
        .ascii(Tag::GdalNodata)?
        .and_then(|s| {
            s.trim_matches(|c: char| c == '\0' || c.is_whitespace())
                .parse::<f64>()
                .ok()
        })
        .filter(|v| (0.0..=255.0).contains(v) && v.fract() == 0.0)
        .map(|v| v as u8);
    check_chunks(&mut tags)?;
    let win = window::window(&level, want.bbox.as_ref(), file)?;
    check_size(win.w, win.h, file, true)?;
    let dec = match layout.as_grey {
        true => relabelled_grey(dec, file, &level)?,
        false => dec,
    };
    let samples = window::decode(dec, file, &layout, &win)?;
    let (rgb, valid) = colours(&samples, &layout, nodata);
    Ok(Ortho {
        width: win.w,
        height: win.h,
        rgb,
        valid,
        georef: shifted(&level.georef, &win),
    })
}

/// The georeferencing of a window of an image.
fn shifted(g: &Georef, win: &Win) -> Georef {
    Georef {
        origin: g.pixel_to_map([f64::from(win.x0), f64::from(win.y0)]),
        ..*g
    }
}

/// Refuses an empty image, and (when `limit`) one over [`MAX_PIXELS`].
fn check_size(width: u32, height: u32, file: &str, limit: bool) -> Result<(), GeoTiffError> {
    if width == 0 || height == 0 {
        return Err(GeoTiffError::Decode {
            file: file.into(),
            detail: format!("empty image ({width}×{height})"),
        });
    }
    if limit && u64::from(width) * u64::from(height) > MAX_PIXELS {
        return Err(GeoTiffError::TooLarge {
            file: file.into(),
            width,
            height,
        });
    }
    Ok(())
}

/// A window's samples, pixel-interleaved, and how to index them.
struct Samples {
    data: Vec<u8>,
    pixels: usize,
    spp: usize,
}

impl Samples {
    fn at(&self, p: usize, s: usize) -> u8 {
        self.data[p * self.spp + s]
    }
}

/// The decoder again, on the same level, with the level's PhotometricInterpretation read as
/// MINISBLACK: it works around the `tiff` crate (0.11), which cannot decode palette images, and
/// for RGB with non-alpha extra samples drops them before undoing the horizontal predictor
/// (garbage). Relabelled, it returns every sample as stored.
fn relabelled_grey<'a>(
    mut dec: Decoder<Ranged<'a>>,
    file: &str,
    level: &Level,
) -> Result<Decoder<Ranged<'a>>, GeoTiffError> {
    let at = level
        .header
        .photometric_at
        .ok_or_else(|| GeoTiffError::UnsupportedSampleFormat {
            file: file.into(),
            detail: "palette or RGB+extra bands with a non-SHORT PhotometricInterpretation".into(),
        })?;
    let le = level.header.le;
    let mut r = dec.inner().take();
    let len = r.len();
    r.patch = Some((at, if le { [1, 0] } else { [0, 1] }));
    let mut dec = Decoder::new(r).map_err(|e| tiff_error(e, file, "IFD 0", len))?;
    if level.index > 0 {
        dec.seek_to_image(level.index)
            .map_err(|e| tiff_error(e, file, &format!("IFD {}", level.index), len))?;
    }
    Ok(dec)
}

/// Each pixel's RGB and whether it holds data (not `nodata` in every band, alpha not 0), with
/// associated alpha divided out.
fn colours(s: &Samples, layout: &Layout, nodata: Option<u8>) -> (Vec<u8>, Vec<bool>) {
    let (n, alpha) = (s.pixels, layout.alpha);
    let mut rgb = Vec::with_capacity(n * 3);
    let mut valid = Vec::with_capacity(n);
    for p in 0..n {
        let mut c = match &layout.colour {
            Colour::Grey => [s.at(p, 0); 3],
            Colour::Palette(map) => map[usize::from(s.at(p, 0))],
            Colour::Rgb => [s.at(p, 0), s.at(p, 1), s.at(p, 2)],
            Colour::YCbCr => ycbcr_to_rgb(s.at(p, 0), s.at(p, 1), s.at(p, 2)),
        };
        let mut ok = true;
        if let Some(nd) = nodata {
            ok = (0..s.spp).any(|b| Some(b) != alpha.map(|a| a.0) && s.at(p, b) != nd);
        }
        if let Some((a, associated)) = alpha {
            let a = s.at(p, a);
            ok &= a != 0;
            if associated && a != 0 && a != 255 {
                c = c.map(|v| {
                    ((u32::from(v) * 255 + u32::from(a) / 2) / u32::from(a)).min(255) as u8
                });
            }
        }
        rgb.extend_from_slice(&c);
        valid.push(ok);
    }
    (rgb, valid)
}

/// Ground metres per pixel at the image centre (geometric mean of the east and north sizes):
/// the pixel size for UTM (grid metres, within 0.1 % of ground), pixel size × cos(lat) for Web
/// Mercator, degrees → metres on the ellipsoid for EPSG:4326. NaN if the centre is not a valid
/// position.
pub fn native_mpp(o: &Ortho) -> f64 {
    window::mpp_at(&o.georef, o.width, o.height, None)
}

/// Output pixels between two exactly mapped ones in [`resample_north_up`]: the map from the
/// tangent plane to the image's pixels is smooth, so a 16-pixel grid interpolates it to well
/// under a millimetre on the ground.
const MAP_STEP: u32 = 16;

/// A `side`×`side` true-north-up crop around `center` at `mpp` ground metres per pixel: output
/// pixel (i, j) is at east = (i + 0.5 − side/2)·mpp, north = −(j + 0.5 − side/2)·mpp in the
/// tangent plane at `center`, mapped through the image's CRS (so UTM grid convergence and
/// EPSG:4326's non-square pixels are handled; exactly every [`MAP_STEP`] pixels, bilinearly
/// between) and sampled bilinearly. A pixel is invalid outside the image or where any source
/// pixel it blends is invalid; invalid pixels are black.
pub fn resample_north_up(o: &Ortho, center: LatLon, mpp: f64, side: u32) -> (Vec<u8>, Vec<bool>) {
    let n = side as usize * side as usize;
    let mut rgb = vec![0u8; n * 3];
    let mut valid = vec![false; n];
    let half = f64::from(side) / 2.0;
    let map = geo::GridMap::new(side, side, MAP_STEP, |u, v| {
        let p = geo::from_east_north(center, (u - half) * mpp, -(v - half) * mpp);
        o.georef
            .from_latlon(p)
            .ok()
            .map(|xy| o.georef.map_to_pixel(xy))
    });
    for j in 0..side {
        for i in 0..side {
            let Some(px) = map.at(f64::from(i) + 0.5, f64::from(j) + 0.5) else {
                continue;
            };
            if let Some(c) = bilinear(o, px) {
                let k = j as usize * side as usize + i as usize;
                rgb[k * 3..k * 3 + 3].copy_from_slice(&c);
                valid[k] = true;
            }
        }
    }
    (rgb, valid)
}

/// Bilinear sample at continuous pixel coordinates; None outside the image or if a tap with
/// non-zero weight is invalid. Taps are clamped to the edge pixels.
fn bilinear(o: &Ortho, px: [f64; 2]) -> Option<[u8; 3]> {
    let (w, h) = (f64::from(o.width), f64::from(o.height));
    if !(px[0] >= 0.0 && px[0] <= w && px[1] >= 0.0 && px[1] <= h) {
        return None;
    }
    let (sx, sy) = (px[0] - 0.5, px[1] - 0.5);
    let (fx, fy) = (sx - sx.floor(), sy - sy.floor());
    let clamp = |v: f64, max: u32| (v.max(0.0) as u32).min(max - 1) as usize;
    let (x0, x1) = (clamp(sx.floor(), o.width), clamp(sx.floor() + 1.0, o.width));
    let (y0, y1) = (
        clamp(sy.floor(), o.height),
        clamp(sy.floor() + 1.0, o.height),
    );
    let mut acc = [0.0f64; 3];
    for (x, y, wt) in [
        (x0, y0, (1.0 - fx) * (1.0 - fy)),
        (x1, y0, fx * (1.0 - fy)),
        (x0, y1, (1.0 - fx) * fy),
        (x1, y1, fx * fy),
    ] {
        if wt <= 0.0 {
            continue;
        }
        let k = y * o.width as usize + x;
        if !o.valid[k] {
            return None;
        }
        for (a, v) in acc.iter_mut().zip(&o.rgb[k * 3..k * 3 + 3]) {
            *a += wt * f64::from(*v);
        }
    }
    Some(acc.map(|v| v.round().clamp(0.0, 255.0) as u8))
}
