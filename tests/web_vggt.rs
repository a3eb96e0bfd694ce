//! Browser tests of VGGT on WebGPU (wasm-pack test --headless --chrome --release): the
//! vggt-tiny fixture's model reproduces every output of the official PyTorch code within 1e-3
//! absolute (issue 6), the VGGT evidence runs there, and the app's `runScene` runs the VGGT engine and names bad weights
//! (issue 7). The fixture is embedded at compile time from the folder build.rs found.
#![cfg(target_arch = "wasm32")]

use std::collections::BTreeMap;

use burn::tensor::{Device, Tensor};
use js_sys::{Function, Map, Object, Reflect, Uint8Array};
use safetensors::SafeTensors;
use uavloc::vggt::{Vggt, VggtConfig};
use wasm_bindgen::JsValue;
use wasm_bindgen_test::*;

mod vggt_fixture;
use vggt_fixture::{Output, SCENE_OUTCOME, SCENE_POINTS, error, group, input, scene_config};

// In a dedicated worker: the page (and the test runner polling it) stays responsive.
mod web_common;
use web_common::{log, webgpu};

wasm_bindgen_test_configure!(run_in_dedicated_worker);

macro_rules! fixture {
    ($file:literal) => {
        include_bytes!(concat!(
            env!(
                "UAVLOC_VGGT_FIXTURE",
                "build.rs found no vggt-tiny fixture: set UAVLOC_SHARED to the shared folder \
                 (the one holding fixtures/vggt-tiny) and build again"
            ),
            "/",
            $file
        ))
    };
}

const CONFIG: &[u8] = fixture!("config.json");
const WEIGHTS: &[u8] = fixture!("weights.safetensors");
const REFERENCE: &[u8] = fixture!("reference.safetensors");
const SATWISE: &[u8] = fixture!("satwise.safetensors");

/// The tolerance on WebGPU, for every tensor.
const TOL: f32 = 1e-3;

fn config() -> VggtConfig {
    VggtConfig::from_json(std::str::from_utf8(CONFIG).expect("utf8")).expect("config")
}

fn model(device: &Device) -> Vggt {
    let (m, warnings) = Vggt::from_bytes(&config(), WEIGHTS, device).expect("model");
    assert!(warnings.is_empty(), "unexpected warnings: {warnings:?}");
    m
}

/// Reads every output back (asynchronously), logs its error and each group's worst, and fails
/// naming every tensor over the tolerance.
async fn check_all(st: &SafeTensors<'_>, outputs: Vec<Output>) {
    let mut worst: BTreeMap<String, f32> = BTreeMap::new();
    let mut over = Vec::new();
    for o in outputs {
        let got = o
            .values
            .into_data_async()
            .await
            .unwrap_or_else(|e| panic!("{}: readback: {e:?}", o.name))
            .try_into_vec::<f32>()
            .unwrap_or_else(|e| panic!("{}: {e:?}", o.name));
        let (err, max_abs) = error(st, &o.name, &o.shape, &got);
        log(&format!(
            "{:<36} max|err| = {err:.3e}  (tol {TOL:.0e}, max|ref| {max_abs:.3e})",
            o.name
        ));
        let w = worst.entry(group(&o.name)).or_default();
        *w = w.max(err);
        if err > TOL {
            over.push(format!("{}: {err:.3e}", o.name));
        }
    }
    for (g, e) in &worst {
        log(&format!("group {g:<32} max|err| = {e:.3e}"));
    }
    assert!(over.is_empty(), "over {TOL:.0e}: {over:?}");
}

#[wasm_bindgen_test]
async fn webgpu_reproduces_the_reference_cases() {
    let device = webgpu().await;
    let st = SafeTensors::deserialize(REFERENCE).expect("reference");
    let t = web_time::Instant::now();
    let model = model(&device);
    log(&format!(
        "model built in {:.2} s",
        t.elapsed().as_secs_f64()
    ));
    for case in ["square", "wide"] {
        let t = web_time::Instant::now();
        let images: Tensor<5> = input(&st, &format!("{case}.images"), &device);
        let [b, s, c, h, w] = images.dims();
        let out = model
            .forward(images.reshape([b * s, c, h, w]))
            .expect("forward");
        check_all(&st, vggt_fixture::outputs(case, out)).await;
        log(&format!(
            "{case}: {s} frames of {h}x{w}, forward and readback in {:.2} s",
            t.elapsed().as_secs_f64()
        ));
    }
}

#[wasm_bindgen_test]
async fn webgpu_reproduces_the_satwise_reference() {
    let device = webgpu().await;
    let st = SafeTensors::deserialize(SATWISE).expect("satwise");
    let model = model(&device);
    let t = web_time::Instant::now();
    let uav: Tensor<4> = input(&st, "satwise.uav_images", &device);
    let sat: Tensor<4> = input(&st, "satwise.sat_images", &device);
    let out = model.forward_satwise(uav, sat).expect("satwise forward");
    check_all(&st, vggt_fixture::satwise_outputs(out)).await;
    log(&format!(
        "satwise: forward and readback in {:.2} s",
        t.elapsed().as_secs_f64()
    ));
}

/// A 4-frame synthetic scene (the native end-to-end test's, tests/vggt.rs) as `runScene` gets it.
fn scene() -> (String, Map) {
    let (_, files) = uavloc::synth::generate_files(&scene_config()).expect("scene");
    let text = String::from_utf8(files["scene.json"].clone()).expect("utf8");
    let map = Map::new();
    for (k, v) in &files {
        map.set(&k.as_str().into(), &Uint8Array::from(&v[..]));
    }
    (text, map)
}

/// `runScene` options selecting VGGT with `weights` (and the fixture's config unless `config`
/// is `None`).
fn vggt_options(weights: &Uint8Array, config: Option<&str>) -> JsValue {
    let o = Object::new();
    let set = |k: &str, v: &JsValue| Reflect::set(&o, &k.into(), v).expect("set");
    set("engine", &"vggt".into());
    set("weights", weights);
    if let Some(c) = config {
        set("vggt_config", &c.into());
    }
    o.into()
}

async fn run_scene(text: &str, files: &Map, options: JsValue) -> Result<JsValue, String> {
    let progress = Function::new_no_args("");
    uavloc::web::run::run_scene(text, files.clone(), Map::new(), options, progress)
        .await
        .map_err(|e| e.as_string().unwrap_or_else(|| format!("{e:?}")))
}

fn field(page: &JsValue, k: &str) -> serde_json::Value {
    serde_wasm_bindgen::from_value(Reflect::get(page, &k.into()).expect(k)).expect(k)
}

/// The fixture's config text.
fn config_text() -> &'static str {
    std::str::from_utf8(CONFIG).expect("utf8")
}

/// The whole app pipeline with `engine: "vggt"` on WebGPU. The weights are random, so the
/// numbers are meaningless: as natively, the ground-plane fit finds no plane and says so, and
/// every frame carries that reason.
#[wasm_bindgen_test]
async fn run_scene_runs_the_vggt_engine() {
    let t = web_time::Instant::now();
    let (text, files) = scene();
    log(&format!(
        "scene generated in {:.1} s",
        t.elapsed().as_secs_f64()
    ));
    let weights = Uint8Array::from(WEIGHTS);
    for pass in ["first run (builds the model)", "second run (reuses it)"] {
        let t = web_time::Instant::now();
        let page = run_scene(&text, &files, vggt_options(&weights, Some(config_text())))
            .await
            .unwrap_or_else(|e| panic!("runScene: {e}"));
        log(&format!(
            "runScene with VGGT, {pass}: {:.1} s",
            t.elapsed().as_secs_f64()
        ));
        let result = field(&page, "result");
        log(&format!("timings: {}", result["timings_ms"]));
        assert_eq!(result["engine"], "vggt");
        assert_eq!(field(&page, "registered"), 4);
        assert_eq!(field(&page, "points"), SCENE_POINTS);
        let error = field(&page, "error");
        let error = error.as_str().unwrap_or_default();
        log(&format!("localization: {error}"));
        assert!(error.starts_with(SCENE_OUTCOME), "{error}");
        let frames = result["frames"].as_array().expect("frames");
        assert_eq!(frames.len(), 4);
        assert!(frames.iter().all(|f| f["error"] == error), "{frames:?}");
        assert_eq!(field(&page, "warnings"), serde_json::json!([]));
    }
}

/// The VGGT engine's evidence on WebGPU (DINOv2 GeM retrieval, satellite-wise validation, every
/// read back asynchronously): the tile that is the BEV's own crop ranks first and every
/// candidate gets its terms (tests/vggt.rs checks the localizer uses them).
#[wasm_bindgen_test]
async fn vggt_evidence_runs_on_webgpu() {
    use uavloc::localize::{LocalizeOptions, evidence::rank};
    let device = webgpu().await;
    let engine = uavloc::reconstruct::VggtEngine::new(model(&device), device);
    let o = LocalizeOptions::default();
    let case = vggt_fixture::evidence_case(&o);
    let t = web_time::Instant::now();
    let ev =
        uavloc::localize::vggt_evidence::evidence(&engine, &case.clip, &case.gw, &case.tiles, &o)
            .await
            .expect("evidence");
    log(&format!(
        "VGGT evidence on WebGPU: {:.1} s, retrieval {:?}",
        t.elapsed().as_secs_f64(),
        ev.retrieval
    ));
    let ranking = rank(&ev.retrieval);
    assert_eq!(ranking[0].0, case.crop, "{:?}", ev.retrieval);
    assert!((ranking[0].1 - 1.0).abs() < 1e-3, "{:?}", ev.retrieval);
    assert_eq!(ev.candidates.len(), case.tiles.len());
    for c in &ev.candidates {
        assert!(
            (0.0..=case.gw.points.len() as f64).contains(&c.valid),
            "{c:?}"
        );
        assert!(
            c.distance.is_finite() && (-1.0..=1.0).contains(&c.similarity),
            "{c:?}"
        );
    }
}

/// Bad weights, configs and options reach the page as messages naming what is wrong.
#[wasm_bindgen_test]
async fn run_scene_names_bad_vggt_input() {
    let (text, files) = scene();
    let err = |weights: &[u8], config: Option<&'static str>| {
        let options = vggt_options(&Uint8Array::from(weights), config);
        let (text, files) = (text.clone(), files.clone());
        async move {
            match run_scene(&text, &files, options).await {
                Ok(_) => panic!("runScene should fail"),
                Err(e) => e,
            }
        }
    };
    let e = err(&WEIGHTS[..WEIGHTS.len() / 2], Some(config_text())).await;
    log(&e);
    assert!(
        e.starts_with("VGGT: weights file is truncated or corrupt"),
        "{e}"
    );
    // The fixture's weights under the default (VGGT-1B) config: the first tensor's shape differs.
    let e = err(WEIGHTS, None).await;
    log(&e);
    assert!(
        e.starts_with("VGGT: tensor `aggregator.") && e.contains("has shape"),
        "{e}"
    );
    let name = "aggregator.global_blocks.2.attn.qkv.weight";
    let e = err(&without(name), Some(config_text())).await;
    log(&e);
    assert!(e.contains("missing tensor") && e.contains(name), "{e}");
    let e = err(WEIGHTS, Some("{\"img_size\": 56}")).await;
    log(&e);
    assert!(e.starts_with("config.json: invalid VGGT config"), "{e}");
    // Options: an unknown engine, VGGT without weights.
    let o = Object::new();
    Reflect::set(&o, &"engine".into(), &"nerf".into()).unwrap();
    let e = run_scene(&text, &files, o.clone().into())
        .await
        .unwrap_err();
    assert!(e.contains("options.engine: \"nerf\""), "{e}");
    Reflect::set(&o, &"engine".into(), &"vggt".into()).unwrap();
    let e = run_scene(&text, &files, o.into()).await.unwrap_err();
    assert!(e.starts_with("options.weights:"), "{e}");
}

/// The fixture's weights without tensor `name`.
fn without(name: &str) -> Vec<u8> {
    let st = SafeTensors::deserialize(WEIGHTS).expect("weights");
    let views: Vec<(String, safetensors::tensor::TensorView)> = st
        .iter()
        .filter(|(n, _)| *n != name)
        .map(|(n, v)| (n.to_string(), v))
        .collect();
    safetensors::serialize(views, None).expect("serialize")
}
