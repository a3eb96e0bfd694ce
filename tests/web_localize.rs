//! Browser tests of the app's wasm API: the whole classical pipeline on the demo scene inside
//! Chromium, in a Web Worker (the scene is generated in the page, byte for byte what `uavloc synth --seed 1`
//! writes), with its accuracy asserted; and bad input named, not panicking.
#![cfg(target_arch = "wasm32")]

use js_sys::{Function, Map, Reflect, Uint8Array};
use wasm_bindgen::{JsCast, JsValue};
use wasm_bindgen_test::*;

mod web_common;
use web_common::log;

// In a dedicated worker, like the app: the page (and the test runner polling it) stays
// responsive during the long synchronous stages.
wasm_bindgen_test_configure!(run_in_dedicated_worker);

fn demo() -> (String, Map) {
    let cfg = uavloc::synth::SynthConfig {
        seed: 1,
        ..Default::default()
    };
    let (_, files) = uavloc::synth::generate_files(&cfg).expect("demo scene");
    let text = String::from_utf8(files["scene-xyz.json"].clone()).unwrap();
    let map = Map::new();
    for (k, v) in &files {
        map.set(&k.as_str().into(), &Uint8Array::from(&v[..]));
    }
    (text, map)
}

#[wasm_bindgen_test]
async fn the_demo_scene_is_localized_in_the_browser() {
    let t = web_time::Instant::now();
    let (text, files) = demo();
    log(&format!(
        "demo scene generated in {:.1} s",
        t.elapsed().as_secs_f64()
    ));
    let t = web_time::Instant::now();
    let progress = Function::new_no_args("");
    let page = uavloc::web::run::run_scene(
        &text,
        files.clone(),
        Map::new(),
        JsValue::UNDEFINED,
        progress.clone(),
    )
    .await
    .unwrap_or_else(|e| panic!("runScene: {e:?}"));
    log(&format!("runScene in {:.1} s", t.elapsed().as_secs_f64()));
    // The page's JSON fields (the images beside them are Uint8Arrays).
    let field = |k: &str| -> serde_json::Value {
        serde_wasm_bindgen::from_value(Reflect::get(&page, &k.into()).unwrap()).unwrap()
    };
    let m = &field("metrics");
    log(&format!("metrics: {m}"));
    log(&format!("timings: {}", field("result")["timings_ms"]));
    assert_eq!(m["r@1"], 1.0, "{m}");
    assert!(m["gpe_m"]["median"].as_f64().unwrap() <= 3.0, "{m}");
    assert!(m["he_deg"]["median"].as_f64().unwrap() <= 2.0, "{m}");
    assert!(m["msr"]["10"].as_f64().unwrap() >= 0.95, "{m}");
    // What the page draws: K candidates with one chosen, the BEV and its overlay.
    let cands = field("candidates");
    let cands = cands.as_array().unwrap();
    assert_eq!(cands.len(), 10);
    assert_eq!(cands.iter().filter(|c| c["chosen"] == true).count(), 1);
    for key in ["bev_png", "overlay_png"] {
        let b = Reflect::get(&page, &key.into()).unwrap();
        assert!(Uint8Array::new(&b).length() > 1000, "{key}");
    }
    assert_eq!(field("csv").as_str().unwrap().lines().count(), 17);

    // The tile descriptors it computed, handed back as the page's cache: a second run
    // describes no tile again and gives the same answer.
    let computed: Map = Reflect::get(&page, &"descriptors".into())
        .unwrap()
        .dyn_into()
        .unwrap();
    assert!(computed.size() >= 10, "{} descriptors", computed.size());
    let options = js_sys::Object::new();
    Reflect::set(&options, &"descriptors".into(), &computed).unwrap();
    let t = web_time::Instant::now();
    let again = uavloc::web::run::run_scene(&text, files, Map::new(), options.into(), progress)
        .await
        .unwrap_or_else(|e| panic!("runScene with cached descriptors: {e:?}"));
    log(&format!(
        "runScene with cached descriptors in {:.1} s",
        t.elapsed().as_secs_f64()
    ));
    let fresh: Map = Reflect::get(&again, &"descriptors".into())
        .unwrap()
        .dyn_into()
        .unwrap();
    assert_eq!(fresh.size(), 0);
    let result2: serde_json::Value =
        serde_wasm_bindgen::from_value(Reflect::get(&again, &"result".into()).unwrap()).unwrap();
    assert_eq!(result2["frames"], field("result")["frames"]);
    assert!(
        result2["timings_ms"].get("gallery (cached)").is_some(),
        "{}",
        result2["timings_ms"]
    );
}

/// `runScene`'s error message (it must fail).
async fn run_err(text: &str, files: &Map, failed: &Map) -> String {
    let r = uavloc::web::run::run_scene(
        text,
        files.clone(),
        failed.clone(),
        JsValue::UNDEFINED,
        Function::new_no_args(""),
    )
    .await;
    r.unwrap_err().as_string().unwrap()
}

#[wasm_bindgen_test]
async fn bad_input_is_named() {
    let (text, files) = demo();
    // Every satellite tile "answered 404": the run stops with a message naming the gallery.
    let tiles: Vec<serde_json::Value> =
        serde_wasm_bindgen::from_value(uavloc::web::run::xyz_tiles(&text).unwrap()).unwrap();
    assert!(!tiles.is_empty());
    let failed = Map::new();
    for t in &tiles {
        let url = t["url"].as_str().unwrap();
        files.delete(&url.into());
        failed.set(&url.into(), &"HTTP 404".into());
    }
    let e = run_err(&text, &files, &failed).await;
    assert!(e.contains("gallery.url") && e.contains("HTTP 404"), "{e}");
    // A frame that does not decode is named.
    files.set(
        &"frames/003.jpg".into(),
        &Uint8Array::from(&b"not a jpeg"[..]),
    );
    let e = run_err(&text, &files, &failed).await;
    assert!(
        e.contains("frames[3].image") && e.contains("frames/003.jpg"),
        "{e}"
    );
    // A zip without scene.json.
    let e = uavloc::web::unzip_scene(b"PK\x05\x06\0\0\0\0\0\0\0\0\0\0\0\0\0\0\0\0\0\0", "x.zip")
        .unwrap_err()
        .as_string()
        .unwrap();
    assert!(e.starts_with("x.zip:"), "{e}");
}

/// The seed-2 flyover with its world as one UTM orthophoto (ortho.tif, scene-geotiff.json).
fn flyover_world() -> uavloc::synth::Files {
    let cfg = uavloc::synth::SynthConfig {
        seed: 2,
        trajectory: uavloc::synth::Trajectory::Flyover,
        xyz: false,
        geotiff: true,
        ..Default::default()
    };
    uavloc::synth::generate_files(&cfg)
        .expect("geotiff scene")
        .1
}

/// An orthophoto as the page gets it (a `.tif` dropped beside a clip): the flyover of the
/// native test (`tests/localize.rs`) on its world as one UTM GeoTIFF is placed in the browser
/// too, and the same file cut short is named, not a panic.
#[wasm_bindgen_test]
async fn a_geotiff_orthophoto_is_a_gallery_in_the_browser() {
    let f = flyover_world();
    let text = String::from_utf8(f["scene-geotiff.json"].clone()).unwrap();
    let files = Map::new();
    for (k, v) in &f {
        files.set(&k.as_str().into(), &Uint8Array::from(&v[..]));
    }
    placed(&text, files.clone(), "geotiff").await;
    let tif = &f["ortho.tif"];
    files.set(
        &"ortho.tif".into(),
        &Uint8Array::from(&tif[..tif.len() / 2]),
    );
    let e = run_err(&text, &files, &Map::new()).await;
    assert!(
        e.contains("gallery.url") && e.contains("ortho.tif: truncated"),
        "{e}"
    );
}

/// A WMS gallery in the browser: the same flyover's world asked of a WMS on the orthophoto's
/// grid. The worker fetches a WMS like XYZ tiles (the demo's path); here each GetMap URL's
/// answer is given as fetched, a PNG of that candidate's ground cut from the orthophoto, so what
/// runs in the browser is the rest: the GetMap URLs, each answer checked and decoded, the
/// candidates, the localization. (`tests/wms.rs` asks a real WMS natively.)
#[wasm_bindgen_test]
async fn a_wms_gallery_is_read_in_the_browser() {
    use uavloc::scene::{self, geotiff, wms};
    let f = flyover_world();
    let mut s: serde_json::Value = serde_json::from_slice(&f["scene-geotiff.json"]).unwrap();
    let ortho = geotiff::read(&f["ortho.tif"], "ortho.tif").expect("ortho.tif");
    let parsed = scene::Scene::from_json(&s.to_string(), "scene.json").unwrap();
    let scene::Gallery::Geotiff(own) = &parsed.gallery else {
        panic!("not a geotiff gallery")
    };
    let mpp = geotiff::candidates(own, &ortho).unwrap()[0].meters_per_pixel;
    s["gallery"] = serde_json::json!({
        "kind": "wms", "url": "https://wms.example/wms", "layers": "ortho", "crs": "EPSG:3857",
        "bbox": geotiff::extent(&ortho).unwrap(), "crop_px": own.crop_px,
        "stride_px": own.stride_px, "meters_per_pixel": mpp,
    });
    let truth = s["ground_truth"]["tile_id"]
        .as_str()
        .unwrap()
        .replacen('g', "w", 1);
    s["ground_truth"]["tile_id"] = truth.into();
    let text = s.to_string();
    let scene::Gallery::Wms(src) = scene::Scene::from_json(&text, "scene.json")
        .unwrap()
        .gallery
    else {
        panic!("not a wms gallery")
    };
    let files = Map::new();
    for (k, v) in &f {
        files.set(&k.as_str().into(), &Uint8Array::from(&v[..]));
    }
    for fp in wms::candidates(&src).unwrap() {
        let img = geotiff::cut(&ortho, &fp)
            .unwrap_or_else(|| image::RgbImage::new(fp.width_px, fp.height_px));
        let mut png = std::io::Cursor::new(Vec::new());
        img.write_to(&mut png, image::ImageFormat::Png).unwrap();
        let url = wms::getmap_url(&src, &fp);
        files.set(&url.as_str().into(), &Uint8Array::from(&png.get_ref()[..]));
    }
    placed(&text, files, "wms").await;
}

/// Runs the scene and checks that its flyover is placed (position within 3 m, heading within 1°,
/// medians); logs the time and the metrics.
async fn placed(text: &str, files: Map, label: &str) {
    let t = web_time::Instant::now();
    let page = uavloc::web::run::run_scene(
        text,
        files,
        Map::new(),
        JsValue::UNDEFINED,
        Function::new_no_args(""),
    )
    .await
    .unwrap_or_else(|e| panic!("runScene: {e:?}"));
    let m: serde_json::Value =
        serde_wasm_bindgen::from_value(Reflect::get(&page, &"metrics".into()).unwrap()).unwrap();
    log(&format!(
        "{label} gallery: runScene in {:.1} s, metrics {m}",
        t.elapsed().as_secs_f64()
    ));
    assert!(m["gpe_m"]["median"].as_f64().unwrap() <= 3.0, "{m}");
    assert!(m["he_deg"]["median"].as_f64().unwrap() <= 1.0, "{m}");
}
