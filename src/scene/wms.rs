//! `wms` galleries: one OGC WMS `GetMap` request per candidate. Candidates are squares on a local
//! east/north grid over the bbox (as for `geotiff`); each is asked for north-up at its ground
//! resolution in EPSG:3857, EPSG:4326 or CRS:84, with WMS 1.3.0's axis order (latitude first for
//! EPSG:4326) or 1.1.1's (longitude first).

use super::geotiff::{Crs, Georef, local_grid};
use super::xyz::{self, SourceError};
use super::{Footprint, WmsSource};
use crate::geo;
use image::RgbImage;

fn err(field: &str, problem: String) -> SourceError {
    SourceError {
        field: field.into(),
        problem,
    }
}

/// The CRSs asked for: conformal and north-up (a UTM grid is turned from true north).
const CRSS: [&str; 3] = ["EPSG:3857", "EPSG:4326", "CRS:84"];

/// Checks the source and lists its candidates.
pub fn candidates(src: &WmsSource) -> Result<Vec<Footprint>, SourceError> {
    check(src)?;
    local_grid(
        &src.bbox,
        src.crop_px,
        src.stride_px,
        src.meters_per_pixel,
        'w',
    )
}

fn check(src: &WmsSource) -> Result<(), SourceError> {
    if !super::is_http(&src.url) {
        return Err(err(
            "url",
            format!("{:?} is not an http(s):// WMS endpoint", src.url),
        ));
    }
    if src.layers.trim().is_empty() {
        return Err(err("layers", "is empty".into()));
    }
    if !CRSS.contains(&src.crs.as_str()) {
        return Err(err(
            "crs",
            format!(
                "{:?} is not one of {} (north-up CRSs; ask the server for one of them)",
                src.crs,
                CRSS.join(", ")
            ),
        ));
    }
    if !["1.3.0", "1.1.1"].contains(&src.version.as_str()) {
        return Err(err(
            "version",
            format!("{:?} is not \"1.3.0\" or \"1.1.1\"", src.version),
        ));
    }
    if !["image/png", "image/jpeg"].contains(&src.format.as_str()) {
        return Err(err(
            "format",
            format!("{:?} is not \"image/png\" or \"image/jpeg\"", src.format),
        ));
    }
    let m = src.meters_per_pixel;
    if !(m.is_finite() && (0.01..=100.0).contains(&m)) {
        return Err(err("meters_per_pixel", format!("{m} is not in 0.01..=100")));
    }
    xyz::check_crop(src.crop_px, src.stride_px)?;
    xyz::check_bbox(&src.bbox)
}

/// The `BBOX` of a candidate in the source's CRS and axis order.
pub fn request_bbox(src: &WmsSource, fp: &Footprint) -> [f64; 4] {
    let half = f64::from(fp.width_px) * fp.meters_per_pixel / 2.0;
    let c = fp.center;
    match src.crs.as_str() {
        "EPSG:3857" => {
            let g = Georef {
                crs: Crs::WebMercator,
                origin: [0.0, 0.0],
                pixel: [1.0, 1.0],
            };
            let [x, y] = g.from_latlon(c).unwrap_or([0.0, 0.0]);
            // Mercator stretches distances by 1 / cos(latitude).
            let h = half / c.lat.to_radians().cos();
            [x - h, y - h, x + h, y + h]
        }
        crs => {
            let n = geo::from_east_north(c, 0.0, half).lat - c.lat;
            let e = geo::from_east_north(c, half, 0.0).lon - c.lon;
            let (s, w, nn, ee) = (c.lat - n, c.lon - e, c.lat + n, c.lon + e);
            if crs == "EPSG:4326" && src.version == "1.3.0" {
                [s, w, nn, ee]
            } else {
                [w, s, ee, nn]
            }
        }
    }
}

/// Percent-encodes a query value (RFC 3986 unreserved characters kept).
fn encode(s: &str) -> String {
    s.bytes()
        .map(|b| match b {
            b'A'..=b'Z' | b'a'..=b'z' | b'0'..=b'9' | b'-' | b'.' | b'_' | b'~' => {
                (b as char).to_string()
            }
            _ => format!("%{b:02X}"),
        })
        .collect()
}

/// The GetMap URL of a candidate.
pub fn getmap_url(src: &WmsSource, fp: &Footprint) -> String {
    let b = request_bbox(src, fp);
    let sep = match src.url.chars().last() {
        _ if !src.url.contains('?') => "?",
        Some('?') | Some('&') => "",
        _ => "&",
    };
    let crs_key = if src.version == "1.3.0" { "CRS" } else { "SRS" };
    format!(
        "{}{sep}SERVICE=WMS&VERSION={}&REQUEST=GetMap&LAYERS={}&STYLES={}&{crs_key}={}&BBOX={},{},{},{}&WIDTH={}&HEIGHT={}&FORMAT={}",
        src.url,
        src.version,
        encode(&src.layers),
        encode(&src.styles),
        encode(&src.crs),
        b[0],
        b[1],
        b[2],
        b[3],
        fp.width_px,
        fp.height_px,
        encode(&src.format)
    )
}

/// A GetMap answer as the candidate's image: an XML service exception, a picture that does not
/// decode or one of the wrong size is an error naming the candidate.
pub fn answer(bytes: &[u8], fp: &Footprint) -> Result<RgbImage, String> {
    let head = String::from_utf8_lossy(&bytes[..bytes.len().min(4096)]);
    if head.trim_start().starts_with('<') {
        let text = exception_text(&String::from_utf8_lossy(bytes));
        return Err(format!(
            "candidate {}: the WMS answered an XML exception: {text}",
            fp.id
        ));
    }
    let img = super::decode(bytes, &format!("candidate {}", fp.id))?.to_rgb8();
    if img.dimensions() != (fp.width_px, fp.height_px) {
        return Err(format!(
            "candidate {}: the WMS answered {}×{} pixels for a {}×{} GetMap",
            fp.id,
            img.width(),
            img.height(),
            fp.width_px,
            fp.height_px
        ));
    }
    Ok(img)
}

/// The text of a `ServiceException` (or the document's start).
fn exception_text(xml: &str) -> String {
    // The element itself, not its <ServiceExceptionReport> parent.
    let open = xml
        .match_indices("<ServiceException")
        .map(|(a, _)| a)
        .find(|&a| matches!(xml.as_bytes().get(a + 17), Some(b' ' | b'>')));
    let inner = open
        .and_then(|a| {
            let start = a + xml[a..].find('>')? + 1;
            let end = start + xml[start..].find("</ServiceException")?;
            Some(xml[start..end].trim().to_string())
        })
        .unwrap_or_else(|| xml.trim().to_string());
    inner.chars().take(300).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geo::{BBox, LatLon};

    fn source(crs: &str, version: &str) -> WmsSource {
        WmsSource {
            url: "https://example.org/wms?map=ortho".into(),
            layers: "ortho,roads".into(),
            styles: String::new(),
            crs: crs.into(),
            format: "image/png".into(),
            version: version.into(),
            bbox: BBox {
                west: 8.54,
                south: 47.37,
                east: 8.55,
                north: 47.38,
            },
            crop_px: 256,
            stride_px: 128,
            meters_per_pixel: 0.5,
        }
    }

    #[test]
    fn axis_order_follows_the_version_and_crs() {
        let fp = Footprint {
            id: "w0_0".into(),
            center: LatLon::new(47.375, 8.545),
            meters_per_pixel: 0.5,
            width_px: 256,
            height_px: 256,
        };
        // 64 m each way: 0.000576° of latitude, 0.000847° of longitude at 47.375° N (WGS 84).
        let b = request_bbox(&source("EPSG:4326", "1.3.0"), &fp);
        assert!((b[0] - (47.375 - 0.000_576)).abs() < 2e-6, "{b:?}");
        assert!((b[1] - (8.545 - 0.000_847)).abs() < 2e-6, "{b:?}");
        let b11 = request_bbox(&source("EPSG:4326", "1.1.1"), &fp);
        assert_eq!([b11[1], b11[0], b11[3], b11[2]], b);
        let b84 = request_bbox(&source("CRS:84", "1.3.0"), &fp);
        assert_eq!(b84, b11);
        // Mercator: 64 m / cos(47.375°) = 94.51 m each way around x = 951 225 m.
        let m = request_bbox(&source("EPSG:3857", "1.3.0"), &fp);
        assert!(((m[2] - m[0]) / 2.0 - 94.51).abs() < 0.02, "{m:?}");
        assert!(((m[0] + m[2]) / 2.0 - 951_225.6).abs() < 1.0, "{m:?}");
        let url = getmap_url(&source("EPSG:4326", "1.3.0"), &fp);
        assert!(url.starts_with("https://example.org/wms?map=ortho&SERVICE=WMS&VERSION=1.3.0&REQUEST=GetMap&LAYERS=ortho%2Croads&STYLES=&CRS=EPSG%3A4326&BBOX=47.37"), "{url}");
        assert!(
            url.ends_with("&WIDTH=256&HEIGHT=256&FORMAT=image%2Fpng"),
            "{url}"
        );
        assert!(getmap_url(&source("EPSG:3857", "1.1.1"), &fp).contains("&SRS=EPSG%3A3857&"));
    }

    #[test]
    fn bad_sources_and_answers_are_named() {
        let mut s = source("EPSG:32632", "1.3.0");
        assert!(
            candidates(&s)
                .unwrap_err()
                .to_string()
                .starts_with("crs: \"EPSG:32632\" is not one of")
        );
        s.crs = "EPSG:3857".into();
        s.url = "tiles/wms".into();
        assert!(
            candidates(&s)
                .unwrap_err()
                .to_string()
                .contains("not an http(s):// WMS endpoint")
        );
        s.url = "https://example.org/wms".into();
        // 753 × 1 112 m: 10 × 16 squares of 128 m every 64 m.
        assert_eq!(candidates(&s).unwrap().len(), 10 * 16);
        let fp = &candidates(&s).unwrap()[0];
        let xml = br#"<?xml version="1.0"?><ServiceExceptionReport version="1.3.0"><ServiceException code="LayerNotDefined">Layer 'ortho' not found</ServiceException></ServiceExceptionReport>"#;
        assert_eq!(
            answer(xml, fp).unwrap_err(),
            "candidate w0_0: the WMS answered an XML exception: Layer 'ortho' not found"
        );
        let small = image::RgbImage::new(128, 128);
        let mut png = std::io::Cursor::new(Vec::new());
        small.write_to(&mut png, image::ImageFormat::Png).unwrap();
        assert_eq!(
            answer(png.get_ref(), fp).unwrap_err(),
            "candidate w0_0: the WMS answered 128×128 pixels for a 256×256 GetMap"
        );
    }
}
