//! A photo's camera metadata from its EXIF: the horizontal field of view (from the focal length
//! and the sensor's width, or the 35 mm equivalent focal length) and the drone's GNSS fix.
//! Read with `kamadak-exif` (pure Rust, BSD-2-Clause); what is derived from the tags is here.

use super::{Gnss, GnssFix};
use exif::{Exif, In, Tag, Value};

/// What a photo's EXIF says about its camera and position.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct PhotoMetadata {
    /// The horizontal field of view, with how it was found (`focal 4.50 mm on a 6.17 mm-wide
    /// sensor`).
    pub hfov: Option<(f64, String)>,
    pub fix: Option<GnssFix>,
    /// Tags present but unusable (a focal length of 0), each a sentence.
    pub problems: Vec<String>,
}

/// The diagonal of a 35 mm film frame (36 × 24 mm): an "equivalent focal length" is defined by
/// the ratio of the image's diagonal to it (CIPA DC-008), so an image of another aspect ratio
/// than 3:2 is not 36 mm wide in those terms.
const FILM_DIAGONAL_MM: f64 = 43.266_615;

/// Reads a photo's metadata; a photo without EXIF has none (no error). `width`×`height` is the
/// decoded image's size, which gives the aspect ratio for a 35 mm equivalent focal length.
pub fn read(bytes: &[u8], width: u32, height: u32) -> PhotoMetadata {
    let Ok(exif) = exif::Reader::new().read_from_container(&mut std::io::Cursor::new(bytes)) else {
        return PhotoMetadata::default();
    };
    let mut problems = Vec::new();
    let hfov = field_of_view(&exif, width, height, &mut problems);
    PhotoMetadata {
        hfov,
        fix: gps(&exif),
        problems,
    }
}

fn rational(exif: &Exif, tag: Tag, k: usize) -> Option<f64> {
    match &exif.get_field(tag, In::PRIMARY)?.value {
        Value::Rational(v) => v.get(k).map(|r| r.to_f64()),
        Value::SRational(v) => v.get(k).map(|r| r.to_f64()),
        _ => None,
    }
    .filter(|x| x.is_finite())
}

fn uint(exif: &Exif, tag: Tag) -> Option<u32> {
    exif.get_field(tag, In::PRIMARY)?.value.get_uint(0)
}

fn ascii(exif: &Exif, tag: Tag) -> Option<String> {
    match &exif.get_field(tag, In::PRIMARY)?.value {
        Value::Ascii(v) => v
            .first()
            .map(|s| String::from_utf8_lossy(s).trim().to_string()),
        _ => None,
    }
}

/// The sensor's width in mm: the image's width in the camera's pixels (`PixelXDimension`, which
/// a downscaling tool that copies the EXIF leaves as the camera wrote it) over the focal plane's
/// resolution in pixels per unit.
fn sensor_width_mm(exif: &Exif, width: u32) -> Option<f64> {
    let per_unit = rational(exif, Tag::FocalPlaneXResolution, 0).filter(|&r| r > 0.0)?;
    let unit_mm = match uint(exif, Tag::FocalPlaneResolutionUnit).unwrap_or(2) {
        2 => 25.4,
        3 => 10.0,
        4 => 1.0,
        5 => 1e-3,
        _ => return None,
    };
    let pixels = uint(exif, Tag::PixelXDimension).unwrap_or(width);
    Some(f64::from(pixels) / per_unit * unit_mm).filter(|&w| (0.5..=100.0).contains(&w))
}

fn field_of_view(
    exif: &Exif,
    width: u32,
    height: u32,
    problems: &mut Vec<String>,
) -> Option<(f64, String)> {
    let (h, why) = from_focal(exif, width, height, problems)?;
    let range = super::check::HFOV_RANGE;
    if range.contains(&h) {
        return Some((h, why));
    }
    problems.push(format!(
        "EXIF {why} gives a field of view of {h:.1}°, not a pinhole camera's ({}–{}°)",
        range.start(),
        range.end()
    ));
    None
}

fn from_focal(
    exif: &Exif,
    width: u32,
    height: u32,
    problems: &mut Vec<String>,
) -> Option<(f64, String)> {
    let hfov = |half_width: f64, focal: f64| 2.0 * (half_width / focal).atan().to_degrees();
    let focal = rational(exif, Tag::FocalLength, 0);
    if focal == Some(0.0) {
        problems.push("EXIF FocalLength is 0 mm (unknown)".into());
    }
    if let (Some(f), Some(w)) = (focal.filter(|&f| f > 0.0), sensor_width_mm(exif, width)) {
        let why = format!("focal {f:.2} mm on a {w:.2} mm-wide sensor");
        return Some((hfov(w / 2.0, f), why));
    }
    match uint(exif, Tag::FocalLengthIn35mmFilm) {
        Some(0) => problems.push("EXIF FocalLengthIn35mmFilm is 0 mm (unknown)".into()),
        Some(f35) => {
            let (w, h) = (f64::from(width), f64::from(height));
            let half = FILM_DIAGONAL_MM * w / w.hypot(h) / 2.0;
            let why = format!("35 mm equivalent focal {f35} mm");
            return Some((hfov(half, f64::from(f35)), why));
        }
        None => {}
    }
    None
}

fn gps(exif: &Exif) -> Option<GnssFix> {
    if ascii(exif, Tag::GPSStatus).as_deref() == Some("V") {
        return None; // "measurement void"
    }
    let degrees = |tag, reference, negative: &str| -> Option<f64> {
        let dms = [0, 1, 2].map(|k| rational(exif, tag, k));
        let d = dms[0]? + dms[1].unwrap_or(0.0) / 60.0 + dms[2].unwrap_or(0.0) / 3600.0;
        let sign = if ascii(exif, reference)?.eq_ignore_ascii_case(negative) {
            -1.0
        } else {
            1.0
        };
        Some(sign * d)
    };
    let lat = degrees(Tag::GPSLatitude, Tag::GPSLatitudeRef, "S")?;
    let lon = degrees(Tag::GPSLongitude, Tag::GPSLongitudeRef, "W")?;
    if !(-90.0..=90.0).contains(&lat)
        || !(-180.0..=180.0).contains(&lon)
        || (lat, lon) == (0.0, 0.0)
    {
        return None;
    }
    let below = uint(exif, Tag::GPSAltitudeRef) == Some(1);
    let alt = rational(exif, Tag::GPSAltitude, 0).map(|a| if below { -a } else { a });
    Some(GnssFix {
        lat,
        lon,
        alt_m: alt,
    })
}

/// What a clip's photos say together.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ClipMetadata {
    /// The median of the photos' fields of view, with how the first was found.
    pub hfov: Option<(f64, String)>,
    /// The photos' GNSS fixes, when two or more have one.
    pub gnss: Option<Gnss>,
    /// Each a line naming the photo.
    pub warnings: Vec<String>,
}

/// Where a GNSS track from the photos' EXIF says it came from.
pub const EXIF_SOURCE: &str = "the photos' EXIF GPS";

/// Sums up the metadata of a clip's photos, `(name, metadata)` in frame order.
pub fn clip_metadata(photos: &[(String, PhotoMetadata)]) -> ClipMetadata {
    let mut warnings = Vec::new();
    for (name, m) in photos {
        for p in &m.problems {
            warnings.push(format!("{name}: {p}; ignored"));
        }
    }
    let mut fovs: Vec<f64> = photos
        .iter()
        .filter_map(|(_, m)| Some(m.hfov.as_ref()?.0))
        .collect();
    let hfov = photos.iter().find_map(|(_, m)| m.hfov.clone()).map(|(_, why)| {
        let (lo, hi) = fovs.iter().fold((f64::MAX, f64::MIN), |(a, b), &f| (a.min(f), b.max(f)));
        if hi - lo > 1.0 {
            warnings.push(format!(
                "the photos' EXIF fields of view range over {lo:.1}–{hi:.1}° (zoom?): their median is used"
            ));
        }
        (crate::metrics::median(&mut fovs), why)
    });
    let frames: Vec<Option<GnssFix>> = photos.iter().map(|(_, m)| m.fix.clone()).collect();
    let gnss = (frames.iter().flatten().count() >= 2).then(|| Gnss {
        source: EXIF_SOURCE.into(),
        frames,
    });
    ClipMetadata {
        hfov,
        gnss,
        warnings,
    }
}
