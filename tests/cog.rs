//! A Cloud-Optimized GeoTIFF over http by range requests (tests/data/cog, made by
//! scripts/cog_fixture.sh with GDAL): only the tiles of the search area and of the overview the
//! candidates' resolution needs are fetched, the window read is the same pixels and the same
//! candidates as the whole file read, the overviews agree with GDAL's, and a server that ignores
//! ranges is refused with a message saying so.
#![cfg(not(target_arch = "wasm32"))]

mod http_fixture;

use serde_json::Value;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use uavloc::geo::BBox;
use uavloc::scene::geotiff::{self, GeoTiffError, Ortho, Want};
use uavloc::scene::{GeotiffSource, HttpFile};

const FILE: &str = "caliterra_cog.tif";

fn dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/data/cog")
}

fn bytes() -> Vec<u8> {
    std::fs::read(dir().join(FILE)).unwrap()
}

/// Serves the fixture on a free port until the test ends: `/cog.tif` answers `Range` requests
/// with 206, `/whole.tif` ignores them (200, all of it). Returns the base URL and the count of
/// body bytes sent.
fn serve() -> (String, Arc<AtomicU64>) {
    let data = bytes();
    let sent = Arc::new(AtomicU64::new(0));
    let count = sent.clone();
    let base = http_fixture::serve(move |r| {
        let range = r.headers.get("range").and_then(|v| {
            let (a, b) = v.strip_prefix("bytes=")?.split_once('-')?;
            Some((a.parse::<usize>().ok()?, b.parse::<usize>().ok()?))
        });
        let (status, body, headers) = match range {
            Some((a, b)) if r.target.contains("/cog.tif") => {
                let b = b.min(data.len() - 1);
                let extra = format!("Content-Range: bytes {a}-{b}/{}", data.len());
                ("206 Partial Content", &data[a..=b], vec![extra])
            }
            _ => ("200 OK", &data[..], Vec::new()),
        };
        count.fetch_add(body.len() as u64, Ordering::SeqCst);
        http_fixture::Response {
            status,
            content_type: "image/tiff",
            headers,
            body: body.to_vec(),
        }
    });
    (base, sent)
}

fn gdal() -> Value {
    serde_json::from_str(&std::fs::read_to_string(dir().join("gdal.json")).unwrap()).unwrap()
}

fn px(o: &Ortho, x: u32, y: u32) -> [u8; 3] {
    let k = (y * o.width + x) as usize * 3;
    o.rgb[k..k + 3].try_into().unwrap()
}

/// The WGS 84 box of a pixel rectangle of the full image.
fn area(full: &Ortho, x0: f64, y0: f64, x1: f64, y1: f64) -> BBox {
    let g = &full.georef;
    let a = g.to_latlon(g.pixel_to_map([x0, y1])).unwrap();
    let b = g.to_latlon(g.pixel_to_map([x1, y0])).unwrap();
    BBox {
        west: a.lon,
        south: a.lat,
        east: b.lon,
        north: b.lat,
    }
}

/// GDAL's pixel values (its libjpeg) against ours (the `tiff` crate's JPEG decoder): the
/// largest difference in any band.
fn worst_against_gdal(o: &Ortho, level: u64) -> u8 {
    let mut worst = 0;
    for p in gdal()["pixels"].as_array().unwrap() {
        if p["level"].as_u64() != Some(level) {
            continue;
        }
        let xy = [
            p["easting"].as_f64().unwrap(),
            p["northing"].as_f64().unwrap(),
        ];
        let at = o.georef.map_to_pixel(xy);
        let (x, y) = (at[0].floor() as u32, at[1].floor() as u32);
        let got = px(o, x, y);
        for (b, want) in p["rgb"].as_array().unwrap().iter().enumerate() {
            worst = worst.max(got[b].abs_diff(want.as_u64().unwrap() as u8));
        }
    }
    worst
}

#[test]
fn the_full_image_and_its_georeferencing_agree_with_gdal() {
    let full = geotiff::read(&bytes(), FILE).unwrap();
    let info = &gdal()["gdalinfo"];
    assert_eq!(
        [full.width as u64, full.height as u64],
        [
            info["size"][0].as_u64().unwrap(),
            info["size"][1].as_u64().unwrap()
        ]
    );
    let gt: Vec<f64> = (0..6)
        .map(|i| info["geoTransform"][i].as_f64().unwrap())
        .collect();
    assert_eq!(full.georef.origin, [gt[0], gt[3]]);
    assert_eq!(full.georef.pixel, [gt[1], -gt[5]]);
    let worst = worst_against_gdal(&full, 0);
    eprintln!("full image: largest difference from GDAL's pixels {worst}");
    assert!(worst <= 3, "{worst}");
}

#[test]
fn a_window_fetches_only_its_tiles_and_holds_the_same_pixels() {
    let data = bytes();
    let full = geotiff::read(&data, FILE).unwrap();
    let (base, sent) = serve();
    let url = format!("{base}/cog.tif");
    let remote = HttpFile::open(&url).unwrap();
    let before = sent.load(Ordering::SeqCst);
    // 20 m × 15 m in the middle of a 100 m × 75 m image: 4 × 3 of its 8 × 6 tiles at most.
    let bbox = area(&full, 400.0, 300.0, 600.0, 450.0);
    let want = Want {
        bbox: Some(bbox),
        mpp: None,
    };
    let win = geotiff::read_from(&remote, &url, &want).unwrap();
    let fetched = sent.load(Ordering::SeqCst) - before;
    eprintln!(
        "window {}×{}: fetched {fetched} of {} bytes",
        win.width,
        win.height,
        data.len()
    );
    assert!(fetched * 3 < data.len() as u64, "{fetched}");
    let (x0, y0) = {
        let p = full.georef.map_to_pixel(win.georef.origin);
        (p[0].round() as u32, p[1].round() as u32)
    };
    assert!(win.width >= 200 && win.width <= 210 && win.height >= 150 && win.height <= 160);
    for y in 0..win.height {
        for x in 0..win.width {
            assert_eq!(
                px(&win, x, y),
                px(&full, x0 + x, y0 + y),
                "pixel ({x}, {y})"
            );
        }
    }
    // The same candidates, cut to the same pixels, as from the whole file.
    let src = GeotiffSource {
        url: url.clone(),
        crop_px: 64,
        stride_px: 32,
        bbox: Some(bbox),
        meters_per_pixel: None,
    };
    let (a, b) = (
        geotiff::candidates(&src, &full).unwrap(),
        geotiff::candidates(&src, &win).unwrap(),
    );
    assert_eq!(a, b);
    assert!(!a.is_empty());
    for fp in &a {
        assert_eq!(geotiff::cut(&full, fp), geotiff::cut(&win, fp), "{}", fp.id);
    }
}

#[test]
fn the_overview_of_the_candidates_resolution_is_read() {
    let (base, sent) = serve();
    let url = format!("{base}/cog.tif");
    let remote = HttpFile::open(&url).unwrap();
    let size = bytes().len() as u64;
    // 0.1 m pixels; overviews of 0.2 m and 0.4 m. The coarsest no coarser than asked is read.
    for (mpp, level, width) in [(0.1, 0, 1000), (0.3, 1, 500), (0.4, 2, 250), (5.0, 2, 250)] {
        let before = sent.load(Ordering::SeqCst);
        let want = Want {
            bbox: None,
            mpp: Some(mpp),
        };
        let o = geotiff::read_from(&remote, &url, &want).unwrap();
        let fetched = sent.load(Ordering::SeqCst) - before;
        let worst = worst_against_gdal(&o, level);
        eprintln!(
            "{mpp} m a pixel: level {level} ({}×{}), fetched {fetched} of {size} bytes, \
             largest difference from GDAL's pixels {worst}",
            o.width, o.height
        );
        assert_eq!(o.width, width);
        assert!((o.georef.pixel[0] - 0.1 * 1000.0 / f64::from(width)).abs() < 1e-12);
        assert_eq!(o.georef.origin, [586900.0, 3338300.0]);
        assert!(worst <= 3, "{worst}");
        if level == 2 {
            assert!(fetched * 4 < size, "{fetched}");
        }
    }
}

#[test]
fn bad_servers_and_areas_are_named() {
    let (base, _) = serve();
    let whole = format!("{base}/whole.tif");
    let e = HttpFile::open(&whole).err().unwrap();
    assert!(e.contains("instead of 206"), "{e}");
    let missing = HttpFile::open("http://127.0.0.1:9/cog.tif").err().unwrap();
    assert!(missing.contains("127.0.0.1:9"), "{missing}");
    let far = Want {
        bbox: Some(BBox {
            west: 2.0,
            south: 48.0,
            east: 2.01,
            north: 48.01,
        }),
        mpp: None,
    };
    let url = format!("{base}/cog.tif");
    let remote = HttpFile::open(&url).unwrap();
    let e = geotiff::read_from(&remote, &url, &far).unwrap_err();
    assert!(matches!(e, GeoTiffError::OutsideBbox { .. }), "{e}");
}

#[test]
fn a_scene_with_a_remote_cog_is_checked_through_the_command_line() {
    let (base, sent) = serve();
    let full = geotiff::read(&bytes(), FILE).unwrap();
    let bbox = area(&full, 300.0, 200.0, 700.0, 500.0);
    let dir = tempfile::tempdir().unwrap();
    std::fs::create_dir(dir.path().join("frames")).unwrap();
    let photo = std::fs::read(
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/data/exif/IMG_9360.jpg"),
    )
    .unwrap();
    for k in 0..2 {
        std::fs::write(dir.path().join(format!("frames/{k}.jpg")), &photo).unwrap();
    }
    let scene = serde_json::json!({
        "format": "uavloc-scene/1", "name": "remote cog",
        "frames": [{"image": "frames/0.jpg"}, {"image": "frames/1.jpg"}],
        "gallery": {"kind": "geotiff", "url": format!("{base}/cog.tif"), "crop_px": 64,
                    "stride_px": 64, "bbox": bbox, "meters_per_pixel": 0.2}
    });
    std::fs::write(dir.path().join("scene.json"), scene.to_string()).unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_uavloc"))
        .args(["check", dir.path().to_str().unwrap()])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    // 40 m × 30 m at 0.2 m: the 0.2 m overview's window, 200 × 150 pixels and the margin.
    assert!(stdout.contains("orthophoto read: 20"), "{stdout}");
    assert!(stdout.contains("at 0.200 m a pixel"), "{stdout}");
    assert!(stdout.contains("(geotiff)"), "{stdout}");
    assert!(
        sent.load(Ordering::SeqCst) < bytes().len() as u64,
        "fetched the whole file"
    );
}
