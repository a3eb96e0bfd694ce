#![cfg(not(target_arch = "wasm32"))]
//! `wms` galleries against a WMS of our own: a small HTTP server over a synthetic world's UTM
//! orthophoto that answers GetMap in EPSG:4326 (1.3.0 and 1.1.1 axis orders), CRS:84 and
//! EPSG:3857 by reading the request's BBOX back into a ground footprint (its own arithmetic, not
//! the client's), XML exceptions for unknown layers, and half-size pictures for a `small` layer.

mod http_fixture;

use std::collections::HashMap;
use std::path::Path;
use uavloc::geo::{self, LatLon};
use uavloc::localize::LocalizeOptions;
use uavloc::pipeline::run_scene;
use uavloc::reconstruct::{AnyEngine, ClassicalEngine};
use uavloc::scene::{self, Footprint, geotiff};
use uavloc::synth::{self, SynthConfig, Trajectory};

/// The ground footprint a GetMap asks for, read from its parameters as a WMS server does.
fn footprint(q: &HashMap<String, String>) -> Result<Footprint, String> {
    let get = |k: &str| q.get(k).ok_or(format!("no {k}"));
    let version = get("VERSION")?;
    let crs = q.get("CRS").or(q.get("SRS")).ok_or("no CRS")?;
    let b: Vec<f64> = get("BBOX")?
        .split(',')
        .map(|v| v.parse().unwrap())
        .collect();
    let (w, h): (u32, u32) = (
        get("WIDTH")?.parse().unwrap(),
        get("HEIGHT")?.parse().unwrap(),
    );
    let (center, mpp) = match crs.as_str() {
        "EPSG:3857" => {
            let (x, y) = ((b[0] + b[2]) / 2.0, (b[1] + b[3]) / 2.0);
            let lat = (y / geo::WGS84_A).sinh().atan().to_degrees();
            let lon = (x / geo::WGS84_A).to_degrees();
            (
                LatLon::new(lat, lon),
                (b[2] - b[0]) * lat.to_radians().cos() / f64::from(w),
            )
        }
        "EPSG:4326" | "CRS:84" => {
            let lat_first = crs == "EPSG:4326" && version == "1.3.0";
            let [s, west, n, e] = if lat_first {
                [b[0], b[1], b[2], b[3]]
            } else {
                [b[1], b[0], b[3], b[2]]
            };
            let c = LatLon::new((s + n) / 2.0, (west + e) / 2.0);
            let (_, up) = geo::east_north(c, LatLon::new(n, c.lon));
            (c, 2.0 * up / f64::from(h))
        }
        other => return Err(format!("CRS {other} not served")),
    };
    Ok(Footprint {
        id: "served".into(),
        center,
        meters_per_pixel: mpp,
        width_px: w,
        height_px: h,
    })
}

fn png(img: &image::RgbImage) -> Vec<u8> {
    let mut b = std::io::Cursor::new(Vec::new());
    img.write_to(&mut b, image::ImageFormat::Png).unwrap();
    b.into_inner()
}

/// The ground of `fp`, black where the orthophoto has none (as a WMS answers outside its data).
fn picture(ortho: &geotiff::Ortho, fp: &Footprint) -> image::RgbImage {
    geotiff::cut(ortho, fp).unwrap_or_else(|| image::RgbImage::new(fp.width_px, fp.height_px))
}

/// Serves GetMap over `ortho` on a free port until the test ends; returns its endpoint.
fn serve(ortho: geotiff::Ortho) -> String {
    let base = http_fixture::serve(move |r| {
        let query = r.target.split_once('?').map_or("", |q| q.1);
        let q: HashMap<String, String> = query
            .split('&')
            .filter_map(|kv| kv.split_once('='))
            .map(|(k, v)| {
                (
                    k.to_uppercase(),
                    v.replace("%3A", ":")
                        .replace("%2C", ",")
                        .replace("%2F", "/"),
                )
            })
            .collect();
        let (content_type, body) = match (q.get("LAYERS").map(String::as_str), footprint(&q)) {
            (Some("ortho"), Ok(fp)) => ("image/png", png(&picture(&ortho, &fp))),
            (Some("small"), Ok(mut fp)) => {
                fp.width_px /= 2;
                fp.height_px /= 2;
                fp.meters_per_pixel *= 2.0;
                ("image/png", png(&picture(&ortho, &fp)))
            }
            (layer, _) => (
                "text/xml",
                format!(
                    r#"<?xml version="1.0"?><ServiceExceptionReport version="1.3.0"><ServiceException code="LayerNotDefined">Layer '{}' not found</ServiceException></ServiceExceptionReport>"#,
                    layer.unwrap_or("")
                )
                .into_bytes(),
            ),
        };
        http_fixture::Response {
            status: "200 OK",
            content_type,
            headers: Vec::new(),
            body,
        }
    });
    format!("{base}/wms")
}

/// A synthetic flyover with a UTM orthophoto of its world, and a WMS serving it.
fn world(dir: &Path) -> (serde_json::Value, String, geotiff::Ortho) {
    let cfg = SynthConfig {
        seed: 2,
        trajectory: Trajectory::Flyover,
        xyz: false,
        geotiff: true,
        ..SynthConfig::default()
    };
    synth::generate(&cfg, dir).unwrap();
    let text = std::fs::read_to_string(dir.join("scene-geotiff.json")).unwrap();
    let scene: serde_json::Value = serde_json::from_str(&text).unwrap();
    let url = scene["gallery"]["url"].as_str().unwrap();
    let ortho = geotiff::read(&std::fs::read(dir.join(url)).unwrap(), url).unwrap();
    let endpoint = serve(ortho.clone());
    (scene, endpoint, ortho)
}

/// The geotiff scene with its gallery asked of the WMS instead, on the same grid (the
/// orthophoto's extent, the same resolution), so its candidates are the geotiff's renamed.
fn wms_scene(
    dir: &Path,
    scene: &serde_json::Value,
    ortho: &geotiff::Ortho,
    wms: serde_json::Value,
) -> scene::LoadedScene {
    let g = scene::load(&dir.join("scene-geotiff.json")).unwrap();
    let e = geotiff::extent(ortho).unwrap();
    let mut s = scene.clone();
    let mut gallery = serde_json::json!({
        "kind": "wms", "layers": "ortho", "bbox": e,
        "crop_px": scene["gallery"]["crop_px"], "stride_px": scene["gallery"]["stride_px"],
        "meters_per_pixel": g.footprints[0].meters_per_pixel,
    });
    for (k, v) in wms.as_object().unwrap() {
        gallery[k] = v.clone();
    }
    s["gallery"] = gallery;
    let truth = s["ground_truth"]["tile_id"]
        .as_str()
        .unwrap()
        .replacen('g', "w", 1);
    s["ground_truth"]["tile_id"] = truth.into();
    std::fs::write(dir.join("scene-wms.json"), s.to_string()).unwrap();
    scene::load(&dir.join("scene-wms.json")).unwrap()
}

#[test]
fn a_flyover_is_placed_on_a_wms_gallery_and_each_axis_order_asks_for_the_same_ground() {
    let dir = tempfile::tempdir().unwrap();
    let (scene, endpoint, ortho) = world(dir.path());
    // Each CRS and version asks for the ground the geotiff gallery cuts: the served candidate is
    // the geotiff's own, pixel for pixel but for resampling.
    let g = scene::load(&dir.path().join("scene-geotiff.json")).unwrap();
    let fp = &g.footprints[g.footprints.len() / 2];
    let own = geotiff::cut(&ortho, fp).unwrap();
    for (crs, version) in [
        ("EPSG:4326", "1.3.0"),
        ("EPSG:4326", "1.1.1"),
        ("CRS:84", "1.3.0"),
        ("EPSG:3857", "1.3.0"),
    ] {
        let s = wms_scene(
            dir.path(),
            &scene,
            &ortho,
            serde_json::json!({"url": endpoint, "crs": crs, "version": version}),
        );
        let scene::Gallery::Wms(src) = &s.scene.gallery else {
            panic!()
        };
        let wfp = s
            .footprints
            .iter()
            .find(|w| w.id[1..] == fp.id[1..])
            .unwrap();
        let bytes = s.files.read(&scene::wms::getmap_url(src, wfp)).unwrap();
        let served = scene::wms::answer(&bytes, wfp).unwrap();
        let diff: f64 = own
            .as_raw()
            .iter()
            .zip(served.as_raw())
            .map(|(a, b)| f64::from(a.abs_diff(*b)))
            .sum::<f64>()
            / own.as_raw().len() as f64;
        println!("{crs} {version}: mean |difference| {diff:.2} grey levels");
        // The server reads the same ground back from each BBOX: the same pixels (a wrong axis
        // order asks for another place, tens of grey levels off).
        assert!(diff < 1.0, "{crs} {version}: {diff}");
    }
    let s = wms_scene(
        dir.path(),
        &scene,
        &ortho,
        serde_json::json!({"url": endpoint, "crs": "EPSG:4326"}),
    );
    let cache = tempfile::tempdir().unwrap();
    let clip = s.clip().unwrap();
    let engine = AnyEngine::Classical(ClassicalEngine::default());
    let r = run_scene(
        &s,
        &clip,
        &engine,
        &LocalizeOptions::default(),
        cache.path(),
        &mut |_, _| true,
    )
    .unwrap();
    let m = uavloc::metrics::aggregate(&[uavloc::metrics::score(
        &s.scene,
        &s.footprints,
        &r.result,
        "result.json",
    )
    .unwrap()]);
    println!("warnings {:?}\n{}", r.warnings, uavloc::metrics::table(&m));
    assert!(m["gpe_m"]["median"].as_f64().unwrap() <= 3.0, "{m}");
    assert!(m["he_deg"]["median"].as_f64().unwrap() <= 1.0, "{m}");
}

#[test]
fn a_wms_exception_or_a_wrong_size_is_named() {
    let dir = tempfile::tempdir().unwrap();
    let (scene, endpoint, ortho) = world(dir.path());
    let s = wms_scene(
        dir.path(),
        &scene,
        &ortho,
        serde_json::json!({"url": endpoint, "layers": "nope"}),
    );
    let e = uavloc::gallery::load(&s).err().unwrap();
    assert!(
        e.starts_with("gallery: none of the ")
            && e.contains("the WMS answered an XML exception: Layer 'nope' not found"),
        "{e}"
    );
    let s = wms_scene(
        dir.path(),
        &scene,
        &ortho,
        serde_json::json!({"url": endpoint, "layers": "small"}),
    );
    let e = uavloc::gallery::load(&s).err().unwrap();
    assert!(
        e.contains("the WMS answered ") && e.contains(" pixels for a "),
        "{e}"
    );
    // Nothing listening: the transport error names the URL.
    let s = wms_scene(
        dir.path(),
        &scene,
        &ortho,
        serde_json::json!({"url": "http://127.0.0.1:9/wms"}),
    );
    let e = uavloc::gallery::load(&s).err().unwrap();
    assert!(e.contains("127.0.0.1:9"), "{e}");
}
