//! The GeoTIFF reader against GDAL-made fixtures (see tests/data/geotiff/README.md): georeferencing,
//! decoded pixels, masks, errors, and north-up resampling.

use serde_json::Value;
use std::path::PathBuf;
use uavloc::geo::{self, LatLon};
use uavloc::scene::geotiff::{self, Crs, GeoTiffError, Ortho};

fn dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/data/geotiff")
}

fn expected() -> serde_json::Map<String, Value> {
    let text = std::fs::read_to_string(dir().join("expected.json")).unwrap();
    serde_json::from_str(&text).unwrap()
}

fn good() -> Vec<(String, Value)> {
    expected()
        .into_iter()
        .filter(|(k, _)| !k.starts_with('_'))
        .collect()
}

fn load(name: &str) -> Result<Ortho, GeoTiffError> {
    let bytes = std::fs::read(dir().join(name)).unwrap();
    geotiff::read(&bytes, name)
}

fn f64s(v: &Value) -> Vec<f64> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect()
}

fn px(o: &Ortho, x: usize, y: usize) -> ([u8; 3], bool) {
    let k = y * o.width as usize + x;
    (o.rgb[k * 3..k * 3 + 3].try_into().unwrap(), o.valid[k])
}

#[test]
fn good_fixtures_match_gdal() {
    let all = good();
    assert!(all.len() >= 10, "expected.json lists {} files", all.len());
    for (name, e) in all {
        let o = load(&name).unwrap_or_else(|err| panic!("{err}"));
        let g = o.georef;
        assert_eq!(o.width as u64, e["width"].as_u64().unwrap(), "{name}");
        assert_eq!(o.height as u64, e["height"].as_u64().unwrap(), "{name}");
        assert_eq!(g.crs.epsg() as u64, e["epsg"].as_u64().unwrap(), "{name}");
        assert_eq!(Crs::from_epsg(g.crs.epsg()), Some(g.crs));
        let gt = [g.origin[0], g.pixel[0], 0.0, g.origin[1], 0.0, -g.pixel[1]];
        for (a, b) in gt.iter().zip(f64s(&e["geotransform"])) {
            assert!((a - b).abs() <= 1e-9 * b.abs(), "{name}: {gt:?} vs {b}");
        }

        // Band count, from the TIFF itself.
        let bytes = std::fs::read(dir().join(&name)).unwrap();
        let mut dec = tiff::decoder::Decoder::new(std::io::Cursor::new(bytes)).unwrap();
        let spp = dec.get_tag_u32(tiff::tags::Tag::SamplesPerPixel).unwrap();
        assert_eq!(u64::from(spp), e["bands"].as_u64().unwrap(), "{name}");

        // Pixels: exact when lossless, ±8 for JPEG; lon/lat of their centres to 1e-9°.
        let tol = if e["lossy"].as_bool() == Some(true) {
            8
        } else {
            0
        };
        for (label, p) in e["pixels"].as_object().unwrap() {
            let xy = f64s(&p["xy"]);
            let (c, ok) = px(&o, xy[0] as usize, xy[1] as usize);
            assert!(ok, "{name} {label} invalid");
            let mut want = f64s(&p["values"]);
            if want.len() == 1 {
                want = vec![want[0]; 3]; // grey
            }
            for (a, b) in c.iter().zip(&want) {
                assert!(
                    (f64::from(*a) - b).abs() <= f64::from(tol),
                    "{name} {label}: {c:?} vs {want:?}"
                );
            }
            let ll = g
                .to_latlon(g.pixel_to_map([xy[0] + 0.5, xy[1] + 0.5]))
                .unwrap();
            let gdal = f64s(&p["lonlat"]);
            assert!(
                (ll.lon - gdal[0]).abs() < 1e-9,
                "{name} {label} lon {ll:?} vs {gdal:?}"
            );
            assert!(
                (ll.lat - gdal[1]).abs() < 1e-9,
                "{name} {label} lat {ll:?} vs {gdal:?}"
            );
            let back = g.map_to_pixel(g.from_latlon(ll).unwrap());
            assert!((back[0] - xy[0] - 0.5).abs() < 1e-6 && (back[1] - xy[1] - 0.5).abs() < 1e-6);
        }

        // Corners: wgs84Extent is UL, LL, LR, UR (lon, lat; GDAL rounds to 1e-7°).
        let (w, h) = (f64::from(o.width), f64::from(o.height));
        let ext = e["wgs84_extent"].as_array().unwrap();
        for (corner, want) in [[0.0, 0.0], [0.0, h], [w, h], [w, 0.0]].iter().zip(ext) {
            let ll = g.to_latlon(g.pixel_to_map(*corner)).unwrap();
            let want = f64s(want);
            assert!(
                (ll.lon - want[0]).abs() < 1e-6 && (ll.lat - want[1]).abs() < 1e-6,
                "{name} corner {corner:?}: {ll:?} vs {want:?}"
            );
        }
        for (key, corner) in [("upperLeft", [0.0, 0.0]), ("lowerRight", [w, h])] {
            let want = f64s(&e["corner_coordinates"][key]);
            let got = g.pixel_to_map(corner);
            assert!((got[0] - want[0]).abs() < 1e-6 && (got[1] - want[1]).abs() < 1e-6);
        }

        // Masks: invalid exactly inside invalid_rect (nodata or alpha 0), valid elsewhere.
        let rect = e.get("invalid_rect").map(f64s);
        for y in 0..o.height as usize {
            for x in 0..o.width as usize {
                let inside = rect.as_ref().is_some_and(|r| {
                    (r[0] as usize..r[2] as usize).contains(&x)
                        && (r[1] as usize..r[3] as usize).contains(&y)
                });
                assert_eq!(px(&o, x, y).1, !inside, "{name} valid at ({x}, {y})");
            }
        }
        assert!(
            geotiff::native_mpp(&o) > 0.2 && geotiff::native_mpp(&o) < 0.8,
            "{name}"
        );
    }
}

#[test]
fn native_mpp_per_crs() {
    let utm = load("utm32n_deflate_tiled.tif").unwrap();
    assert!((geotiff::native_mpp(&utm) - 0.5).abs() < 1e-12);
    let s = load("utm33s_lzw_striped.tif").unwrap();
    assert!((geotiff::native_mpp(&s) - (0.3f64 * 0.25).sqrt()).abs() < 1e-9);
    // 0.75 m Web Mercator pixels at 48.1°N.
    let wm = load("webmerc_rgba.tif").unwrap();
    let lat = wm
        .georef
        .to_latlon(wm.georef.pixel_to_map([48.0, 40.0]))
        .unwrap()
        .lat;
    assert!((geotiff::native_mpp(&wm) - 0.75 * lat.to_radians().cos()).abs() < 1e-9);
    // 5e-6° pixels at 48.1°N: about 0.3722 m east × 0.5558 m north.
    let wgs = load("wgs84_jpeg.tif").unwrap();
    let (e, _) = geo::east_north(LatLon::new(48.1, 11.5), LatLon::new(48.1, 11.500005));
    let (_, n) = geo::east_north(LatLon::new(48.1, 11.5), LatLon::new(48.100005, 11.5));
    assert!(
        (geotiff::native_mpp(&wgs) - (e * n).sqrt()).abs() < 1e-4,
        "{e} {n}"
    );
}

#[test]
fn four_bands_without_alpha_drop_nir() {
    let rgb = load("utm32n_deflate_tiled.tif").unwrap();
    // RGB + unspecified extra; GDAL's default (ExtraSamples = alpha, overridden by
    // COLORINTERP=Undefined in GDAL_METADATA); MINISBLACK with 3 extra samples.
    for name in [
        "utm32n_4band.tif",
        "utm32n_4band_gdaldefault.tif",
        "utm32n_4band_minisblack.tif",
        "utm32n_4band_predictor.tif",
    ] {
        let o = load(name).unwrap();
        assert_eq!(o.rgb, rgb.rgb, "{name}");
        assert!(o.valid.iter().all(|&v| v), "{name}: NIR taken for alpha");
    }
}

#[test]
fn cog_reads_full_resolution_ifd() {
    let bytes = std::fs::read(dir().join("utm32n_cog.tif")).unwrap();
    let mut dec = tiff::decoder::Decoder::new(std::io::Cursor::new(&bytes[..])).unwrap();
    let mut sizes = vec![dec.dimensions().unwrap()];
    while dec.more_images() {
        dec.next_image().unwrap();
        sizes.push(dec.dimensions().unwrap());
    }
    assert_eq!(sizes, [(96, 80), (48, 40), (24, 20)]);
    let cog = geotiff::read(&bytes, "utm32n_cog.tif").unwrap();
    let plain = load("utm32n_deflate_tiled.tif").unwrap();
    assert_eq!(cog, plain);
}

#[test]
fn pixel_is_point_is_shifted_like_gdal() {
    assert_eq!(
        load("utm32n_point.tif").unwrap().georef,
        load("utm32n_deflate_tiled.tif").unwrap().georef
    );
}

#[test]
fn bad_fixtures_give_clear_errors() {
    let e = expected();
    for (name, variant) in e["_bad"].as_object().unwrap() {
        let err = load(name).expect_err(name);
        let msg = err.to_string();
        println!("{msg}");
        assert!(msg.starts_with(&format!("{name}: ")), "{msg}");
        assert!(!msg.contains('\n'), "{msg}");
        let got = match &err {
            GeoTiffError::Rotated { .. } => "Rotated",
            GeoTiffError::UnsupportedCrs { epsg, .. } => {
                assert_eq!(*epsg, Some(2154));
                assert!(msg.contains("EPSG 2154"), "{msg}");
                "UnsupportedCrs"
            }
            GeoTiffError::UnsupportedSampleFormat { .. } => {
                assert!(msg.contains("16-bit") && msg.contains("gdal_translate -ot Byte"));
                "UnsupportedSampleFormat"
            }
            GeoTiffError::Truncated { .. } => "Truncated",
            GeoTiffError::UnsupportedCompression { .. } => "UnsupportedCompression",
            other => panic!("{name}: unexpected {other:?}"),
        };
        assert_eq!(got, variant.as_str().unwrap(), "{msg}");
    }
}

#[test]
fn not_tiff_truncated_header_and_missing_georef() {
    let not = geotiff::read(b"\x89PNG\r\n\x1a\n....", "x.png").unwrap_err();
    assert!(matches!(not, GeoTiffError::NotTiff { .. }), "{not}");
    assert!(not.to_string().starts_with("x.png: not a TIFF"));
    let short = geotiff::read(b"II*\0\x08", "h.tif").unwrap_err();
    assert!(matches!(short, GeoTiffError::Truncated { .. }), "{short}");
    let bytes = std::fs::read(dir().join("utm32n_deflate_tiled.tif")).unwrap();
    let ifd = geotiff::read(&bytes[..7], "a.tif").unwrap_err();
    assert!(ifd.to_string().contains("header"), "{ifd}");
    // A plain TIFF (no GeoTIFF tags), made with the tiff crate's encoder.
    let mut plain = std::io::Cursor::new(Vec::new());
    tiff::encoder::TiffEncoder::new(&mut plain)
        .unwrap()
        .write_image::<tiff::encoder::colortype::RGB8>(4, 2, &[7u8; 24])
        .unwrap();
    let err = geotiff::read(plain.get_ref(), "plain.tif").unwrap_err();
    assert!(matches!(err, GeoTiffError::MissingGeoref { .. }), "{err}");
}

#[test]
fn too_large_is_refused_from_the_header() {
    // Patch ImageWidth/ImageLength of a real file to 10000 × 10000 (data stays 96×80).
    let mut bytes = std::fs::read(dir().join("utm33s_lzw_striped.tif")).unwrap();
    let ifd = u32::from_le_bytes(bytes[4..8].try_into().unwrap()) as usize;
    let n = u16::from_le_bytes(bytes[ifd..ifd + 2].try_into().unwrap()) as usize;
    for i in 0..n {
        let e = ifd + 2 + 12 * i;
        let tag = u16::from_le_bytes(bytes[e..e + 2].try_into().unwrap());
        let typ = u16::from_le_bytes(bytes[e + 2..e + 4].try_into().unwrap());
        if tag == 256 || tag == 257 {
            assert_eq!(typ, 3, "SHORT");
            bytes[e + 8..e + 10].copy_from_slice(&10000u16.to_le_bytes());
        }
    }
    let err = geotiff::read(&bytes, "big.tif").unwrap_err();
    assert!(matches!(err, GeoTiffError::TooLarge { .. }), "{err}");
    assert!(err.to_string().contains("64 Mpx"), "{err}");
}

/// Centroid (crop pixel coordinates) of the pixels close to a colour.
fn centroid(rgb: &[u8], valid: &[bool], side: u32, c: [u8; 3]) -> Option<[f64; 2]> {
    let (mut sx, mut sy, mut n) = (0.0, 0.0, 0.0);
    for k in 0..valid.len() {
        let d = (0..3).all(|i| (i32::from(rgb[k * 3 + i]) - i32::from(c[i])).abs() < 30);
        if valid[k] && d {
            sx += (k % side as usize) as f64 + 0.5;
            sy += (k / side as usize) as f64 + 0.5;
            n += 1.0;
        }
    }
    (n > 50.0).then(|| [sx / n, sy / n])
}

#[test]
fn resample_reproduces_centre_and_finds_squares_where_gdal_puts_them() {
    let utm = load("utm32n_deflate_tiled.tif").unwrap();
    let g = utm.georef;
    let centre = g.to_latlon(g.pixel_to_map([48.0, 40.0])).unwrap();
    let mpp = geotiff::native_mpp(&utm);
    // Central 8×8 lies inside the green square; the 32×32 crop is the centre rotated by the
    // UTM grid convergence (about 1.9° here), so allow a small average difference.
    let (rgb, valid) = geotiff::resample_north_up(&utm, centre, mpp, 32);
    let mut diff = 0.0;
    for j in 0..32 {
        for i in 0..32 {
            let k = j * 32 + i;
            assert!(valid[k]);
            let (src, _) = px(&utm, 32 + i, 24 + j);
            let d: i32 = (0..3)
                .map(|c| (i32::from(rgb[k * 3 + c]) - i32::from(src[c])).abs())
                .sum();
            if (12..20).contains(&i) && (12..20).contains(&j) {
                assert!(
                    d <= 3,
                    "centre ({i}, {j}): {:?} vs {src:?}",
                    &rgb[k * 3..k * 3 + 3]
                );
            }
            diff += f64::from(d) / 3.0;
        }
    }
    assert!(diff / 1024.0 < 6.0, "mean abs diff {}", diff / 1024.0);

    // Far outside: all invalid.
    let far = geo::from_east_north(centre, 2000.0, 0.0);
    let (_, valid) = geotiff::resample_north_up(&utm, far, mpp, 16);
    assert!(valid.iter().all(|&v| !v));

    // In every good fixture, the coloured squares of a north-up crop lie where GDAL puts the
    // squares, within 0.45 of a pixel (thresholding the blended edges biases the centroid by
    // up to ~0.25 px; ignoring the UTM grid convergence here would be 1.3 px off).
    for (name, e) in good() {
        if e["band_colors"][0] == "Gray" {
            continue;
        }
        let o = load(&name).unwrap();
        let g = o.georef;
        let c = g.to_latlon(g.pixel_to_map([48.0, 40.0])).unwrap();
        let mpp = geotiff::native_mpp(&o);
        let side = 160;
        let (rgb, valid) = geotiff::resample_north_up(&o, c, mpp, side);
        assert!(
            valid.iter().any(|&v| !v),
            "{name}: the image edge is in the crop"
        );
        for (label, colour) in [("red", [240, 16, 16]), ("blue", [16, 16, 240])] {
            let [ci, cj] = centroid(&rgb, &valid, side, colour).expect(&name);
            let half = f64::from(side) / 2.0;
            let got = geo::from_east_north(c, (ci - half) * mpp, -(cj - half) * mpp);
            // The 16×16 squares start at (8, 8) and (72, 56), so their centres are the corners
            // (16, 16) and (80, 64) of the named pixels; the georef is checked against GDAL above.
            let xy = f64s(&e["pixels"][label]["xy"]);
            let want = g.to_latlon(g.pixel_to_map([xy[0], xy[1]])).unwrap();
            let (de, dn) = geo::east_north(want, got);
            let err = de.hypot(dn) / mpp;
            assert!(err < 0.45, "{name} {label}: {err} px off");
        }
    }
}

/// What the writer makes, the reader reads back: pixels, CRS and georeferencing, in each CRS.
#[test]
fn written_geotiffs_read_back_exactly() {
    let img = image::RgbImage::from_fn(70, 50, |x, y| image::Rgb([x as u8 * 3, y as u8 * 5, 77]));
    let zone = geo::UtmZone {
        number: 50,
        north: true,
    };
    for g in [
        geotiff::Georef {
            crs: Crs::Utm(zone),
            origin: [245_000.5, 3_380_100.25],
            pixel: [0.25, 0.25],
        },
        geotiff::Georef {
            crs: Crs::Wgs84,
            origin: [114.35, 30.52],
            pixel: [2e-6, 2e-6],
        },
        geotiff::Georef {
            crs: Crs::WebMercator,
            origin: [12_730_000.0, 3_571_000.0],
            pixel: [0.3, 0.3],
        },
    ] {
        let bytes = geotiff::write(&img, &g).unwrap();
        let o = geotiff::read(&bytes, "written.tif").unwrap();
        assert_eq!(o.georef, g);
        assert_eq!((o.width, o.height), (70, 50));
        assert_eq!(o.rgb, img.as_raw().clone());
        assert!(o.valid.iter().all(|v| *v));
        // Cut short (the writer puts the directory last, as many tools do): named, not a panic.
        let err = geotiff::read(&bytes[..bytes.len() / 2], "written.tif").unwrap_err();
        assert!(matches!(err, GeoTiffError::Truncated { .. }), "{err}");
        assert!(
            err.to_string().starts_with("written.tif: truncated"),
            "{err}"
        );
    }
}

/// A `geotiff` gallery's candidates: a grid of north-up squares over the file, each with the
/// file's own ground resolution; a bbox that misses the file, an http(s) url and a crop larger
/// than the file are named.
#[test]
fn candidates_cover_the_orthophoto_and_bad_sources_are_named() {
    use uavloc::scene::GeotiffSource;
    let o = load("utm32n_deflate_tiled.tif").unwrap();
    let src = GeotiffSource {
        url: "utm32n_deflate_tiled.tif".into(),
        crop_px: 16,
        stride_px: 8,
        bbox: None,
        meters_per_pixel: None,
    };
    let c = geotiff::candidates(&src, &o).unwrap();
    // 96×80 px of 0.5 m: 48×40 m (a little more in lat/lon, the UTM grid being turned), 8 m
    // squares every 4 m.
    assert!((90..=140).contains(&c.len()), "{} candidates", c.len());
    let ids: std::collections::HashSet<&str> = c.iter().map(|f| f.id.as_str()).collect();
    assert_eq!(ids.len(), c.len());
    assert!(
        c.iter()
            .all(|f| f.meters_per_pixel == 0.5 && f.width_px == 16)
    );
    assert_eq!(c[0].id, "g0_0");
    // The candidates inside the file are cut; those mostly outside it are not.
    let cut = c.iter().filter(|f| geotiff::cut(&o, f).is_some()).count();
    assert!(cut * 10 >= c.len() * 8, "{cut} of {} cut", c.len());
    let e = geotiff::extent(&o).unwrap();
    let far = GeotiffSource {
        bbox: Some(geo::BBox {
            west: e.east + 0.01,
            south: e.south,
            east: e.east + 0.02,
            north: e.north,
        }),
        ..src.clone()
    };
    let err = geotiff::candidates(&far, &o).unwrap_err().to_string();
    assert!(err.starts_with("bbox: does not overlap"), "{err}");
    let remote = GeotiffSource {
        url: "https://example.org/ortho.tif".into(),
        ..src.clone()
    };
    // An http(s) orthophoto is read by range requests (tests/cog.rs): its URL is no error.
    assert_eq!(geotiff::check(&remote), Ok(()));
    let big = GeotiffSource {
        crop_px: 256,
        stride_px: 128,
        ..src
    };
    let err = geotiff::candidates(&big, &o).unwrap_err().to_string();
    assert!(err.starts_with("crop_px:"), "{err}");
}
