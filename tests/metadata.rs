#![cfg(not(target_arch = "wasm32"))]
//! Camera metadata: EXIF focal length and GPS of real and written photos, a scene's field of view
//! and GNSS track from them, and scoring against the drone's GNSS.

use exif::{Field, In, Rational, Tag, Value};
use uavloc::scene::exif::{EXIF_SOURCE, read};

/// A 64×48 JPEG carrying `fields` as its EXIF (an APP1 segment after SOI).
fn jpeg_with(fields: &[Field]) -> Vec<u8> {
    let img = image::RgbImage::from_fn(64, 48, |x, y| {
        image::Rgb([(x * 4) as u8, (y * 5) as u8, 90])
    });
    let mut jpeg = std::io::Cursor::new(Vec::new());
    img.write_to(&mut jpeg, image::ImageFormat::Jpeg).unwrap();
    let jpeg = jpeg.into_inner();
    if fields.is_empty() {
        return jpeg;
    }
    let mut w = exif::experimental::Writer::new();
    for f in fields {
        w.push_field(f);
    }
    let mut tiff = std::io::Cursor::new(Vec::new());
    w.write(&mut tiff, false).unwrap();
    let payload = [b"Exif\0\0".as_slice(), &tiff.into_inner()].concat();
    let len = (payload.len() + 2) as u16;
    [
        &jpeg[..2],
        &[0xFF, 0xE1],
        &len.to_be_bytes(),
        &payload,
        &jpeg[2..],
    ]
    .concat()
}

fn field(tag: Tag, value: Value) -> Field {
    Field {
        tag,
        ifd_num: In::PRIMARY,
        value,
    }
}

fn rational(x: &[(u32, u32)]) -> Value {
    Value::Rational(x.iter().map(|&(n, d)| Rational::from((n, d))).collect())
}

fn ascii(s: &str) -> Value {
    Value::Ascii(vec![s.as_bytes().to_vec()])
}

/// Real photos with their EXIF (tests/data/exif: two caliterra photos, CC0 1.0).
const PHOTOS: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/exif");

#[test]
fn a_real_photos_exif_gives_its_field_of_view_and_gps() {
    let dir = std::path::Path::new(PHOTOS);
    let meta: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("meta.json")).unwrap()).unwrap();
    let frames = meta["frames"].as_array().unwrap();
    assert_eq!(frames.len(), 2);
    for f in frames {
        let bytes = std::fs::read(dir.join(f["image"].as_str().unwrap())).unwrap();
        let m = read(&bytes, 1000, 750);
        let (hfov, why) = m.hfov.clone().expect("a field of view");
        // meta.json: 69.1° (4.5 mm on a 6.2 mm-wide sensor); the EXIF's focal-plane
        // resolution gives the sensor's width to 0.1 mm.
        assert!((hfov - 69.1).abs() < 0.6, "{hfov} ({why})");
        assert!(why.contains("focal 4.50 mm"), "{why}");
        let fix = m.fix.expect("a GPS fix");
        assert!(
            (fix.lat - f["lat"].as_f64().unwrap()).abs() < 1e-6,
            "{fix:?}"
        );
        assert!(
            (fix.lon - f["lon"].as_f64().unwrap()).abs() < 1e-6,
            "{fix:?}"
        );
        assert!((fix.alt_m.unwrap() - f["alt_msl_m"].as_f64().unwrap()).abs() < 0.05);
        assert!(m.problems.is_empty(), "{:?}", m.problems);
    }
}

#[test]
fn focal_length_35mm_equivalent_and_southern_western_gps() {
    let bytes = jpeg_with(&[
        field(Tag::FocalLengthIn35mmFilm, Value::Short(vec![24])),
        field(Tag::GPSLatitudeRef, ascii("S")),
        field(Tag::GPSLatitude, rational(&[(33, 1), (51, 1), (3600, 100)])),
        field(Tag::GPSLongitudeRef, ascii("W")),
        field(Tag::GPSLongitude, rational(&[(70, 1), (30, 1), (0, 1)])),
        field(Tag::GPSAltitudeRef, Value::Byte(vec![1])),
        field(Tag::GPSAltitude, rational(&[(125, 10)])),
    ]);
    let m = read(&bytes, 4000, 3000);
    // A 4:3 image's width is 4/5 of the 35 mm diagonal (43.27 mm): 34.6 mm, not 36.
    let expect = 2.0 * (43.266_615_f64 * 0.8 / 2.0 / 24.0).atan().to_degrees();
    let (h, why) = m.hfov.unwrap();
    assert!(
        (h - expect).abs() < 1e-9 && why.contains("35 mm"),
        "{h} {why}"
    );
    let fix = m.fix.unwrap();
    assert!((fix.lat + (33.0 + 51.0 / 60.0 + 36.0 / 3600.0)).abs() < 1e-12);
    assert!((fix.lon + 70.5).abs() < 1e-12);
    assert_eq!(fix.alt_m, Some(-12.5));
}

#[test]
fn a_zero_focal_length_or_void_gps_is_named_and_ignored() {
    let bytes = jpeg_with(&[
        field(Tag::FocalLength, rational(&[(0, 1)])),
        field(Tag::GPSStatus, ascii("V")),
        field(Tag::GPSLatitudeRef, ascii("N")),
        field(Tag::GPSLatitude, rational(&[(47, 1), (0, 1), (0, 1)])),
        field(Tag::GPSLongitudeRef, ascii("E")),
        field(Tag::GPSLongitude, rational(&[(8, 1), (0, 1), (0, 1)])),
    ]);
    let m = read(&bytes, 64, 48);
    assert_eq!((m.hfov.clone(), m.fix.clone()), (None, None));
    assert_eq!(m.problems, ["EXIF FocalLength is 0 mm (unknown)"]);
    // Without EXIF at all: nothing, and no problem.
    let plain = read(&jpeg_with(&[])[..], 64, 48);
    assert!(plain.hfov.is_none() && plain.fix.is_none() && plain.problems.is_empty());

    // In a scene: the warning names the frame, the field of view is left to the estimator.
    let dir = tempfile::tempdir().unwrap();
    std::fs::create_dir(dir.path().join("frames")).unwrap();
    for k in 0..2 {
        std::fs::write(dir.path().join(format!("frames/{k}.jpg")), &bytes).unwrap();
    }
    std::fs::write(dir.path().join("tile.jpg"), jpeg_with(&[])).unwrap();
    let scene = r#"{"format": "uavloc-scene/1", "name": "zero focal",
      "frames": [{"image": "frames/0.jpg"}, {"image": "frames/1.jpg"}],
      "gallery": {"kind": "tiles", "tiles": [{"id": "a", "image": "tile.jpg",
        "center": {"lat": 47.0, "lon": 8.0}, "meters_per_pixel": 0.5}]}}"#;
    std::fs::write(dir.path().join("scene.json"), scene).unwrap();
    let s = uavloc::scene::load(dir.path()).unwrap();
    assert_eq!(s.hfov(), None);
    assert_eq!(s.clip().unwrap().hfov_deg, None);
    assert_eq!(
        s.metadata.warnings,
        [
            "frames/0.jpg: EXIF FocalLength is 0 mm (unknown); ignored",
            "frames/1.jpg: EXIF FocalLength is 0 mm (unknown); ignored"
        ]
    );
    assert!(s.scene.gnss.is_none(), "a void fix is no position");
}

#[test]
fn a_scene_of_photos_takes_their_field_of_view_and_gnss() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::create_dir(dir.path().join("frames")).unwrap();
    for k in 0..3u32 {
        let bytes = jpeg_with(&[
            field(Tag::FocalLength, rational(&[(45, 10)])),
            field(Tag::FocalPlaneXResolution, rational(&[(4000 * 254, 62)])),
            field(Tag::FocalPlaneResolutionUnit, Value::Short(vec![2])),
            field(Tag::PixelXDimension, Value::Long(vec![4000])),
            field(Tag::GPSLatitudeRef, ascii("N")),
            field(
                Tag::GPSLatitude,
                rational(&[(30, 1), (10, 1), (k * 100, 100)]),
            ),
            field(Tag::GPSLongitudeRef, ascii("W")),
            field(Tag::GPSLongitude, rational(&[(98, 1), (5, 1), (0, 1)])),
        ]);
        std::fs::write(dir.path().join(format!("frames/{k}.jpg")), bytes).unwrap();
    }
    std::fs::write(dir.path().join("tile.jpg"), jpeg_with(&[])).unwrap();
    let scene = r#"{"format": "uavloc-scene/1", "name": "exif",
      "frames": [{"image": "frames/0.jpg"}, {"image": "frames/1.jpg"}, {"image": "frames/2.jpg"}],
      "gallery": {"kind": "tiles", "tiles": [{"id": "a", "image": "tile.jpg",
        "center": {"lat": 30.17, "lon": -98.08}, "meters_per_pixel": 0.5}]}}"#;
    std::fs::write(dir.path().join("scene.json"), scene).unwrap();
    let s = uavloc::scene::load(dir.path()).unwrap();
    // 4.5 mm on a 6.2 mm-wide sensor.
    let (h, why) = s.hfov().unwrap();
    let expect = 2.0 * (3.1f64 / 4.5).atan().to_degrees();
    assert!((h - expect).abs() < 1e-6, "{h}");
    assert_eq!(why, "EXIF: focal 4.50 mm on a 6.20 mm-wide sensor");
    let g = s.scene.gnss.as_ref().unwrap();
    assert_eq!(g.source, EXIF_SOURCE);
    assert_eq!(g.frames.len(), 3);
    assert!(
        (g.frames[2].as_ref().unwrap().lat - (30.0 + 10.0 / 60.0 + 2.0 / 3600.0)).abs() < 1e-12
    );
    // The scene's own prior wins over the EXIF's.
    let own = scene.replace(
        "\"gallery\"",
        "\"camera\": {\"hfov_deg\": 50.0}, \"gallery\"",
    );
    std::fs::write(dir.path().join("scene.json"), own).unwrap();
    let s = uavloc::scene::load(dir.path()).unwrap();
    assert_eq!(s.clip().unwrap().hfov_deg, Some(50.0));
}
