//! Browser tests (wasm-pack test --headless --chrome): burn on WebGPU, and the wasm API.
#![cfg(target_arch = "wasm32")]

use wasm_bindgen::JsValue;
use wasm_bindgen_test::*;

wasm_bindgen_test_configure!(run_in_browser);

#[wasm_bindgen_test]
async fn burn_runs_on_webgpu_with_the_right_numbers() {
    let w = uavloc::gpu::wgpu_async()
        .await
        .expect("WebGPU adapter (run Chromium with --enable-unsafe-webgpu)");
    web_sys::console::log_1(&format!("WebGPU adapter: {}", w.adapter).into());
    let got = uavloc::gpu::selftest(&w.device).await.unwrap();
    let want = uavloc::gpu::selftest_expected();
    for (a, b) in got.iter().zip(&want) {
        assert!(
            (a - b).abs() <= 1e-4 * b.abs().max(1.0),
            "{got:?} vs {want:?}"
        );
    }
    // The CPU backend gives the same numbers in the browser.
    let cpu = uavloc::gpu::selftest(&uavloc::gpu::cpu()).await.unwrap();
    for (a, b) in cpu.iter().zip(&want) {
        assert!(
            (a - b).abs() <= 1e-4 * b.abs().max(1.0),
            "CPU: {cpu:?} vs {want:?}"
        );
    }
    assert_eq!(cpu.len(), want.len());
}

const SCENE: &str = include_str!("data/handmade/scene.json");
const RESULT: &str = include_str!("data/handmade/result.json");

fn sizes() -> JsValue {
    let m = serde_json::json!({"A": [512, 512], "B": [512, 512], "C": [512, 512]});
    serde_wasm_bindgen::to_value(&m).unwrap()
}

#[wasm_bindgen_test]
fn evaluate_scores_the_hand_made_result_in_the_browser() {
    let m = uavloc::web::evaluate(SCENE, RESULT, sizes()).unwrap();
    let m: serde_json::Value = serde_wasm_bindgen::from_value(m).unwrap();
    assert_eq!(m["r@1"], 0.0);
    assert_eq!(m["ap"], 0.5);
    assert!(
        (m["gpe_m"]["median"].as_f64().unwrap() - 4.0).abs() < 1e-3,
        "{m}"
    );
    assert_eq!(m["msr"]["5"], 0.5);
}

#[wasm_bindgen_test]
fn bad_input_throws_a_message_naming_the_field() {
    let e =
        uavloc::web::parse_scene(&SCENE.replace("\"hfov_deg\": 60.0", "\"hfov_deg\": \"wide\""))
            .unwrap_err();
    let msg = e.as_string().unwrap();
    assert!(
        msg.contains("scene.json: camera.hfov_deg: invalid type: string \"wide\""),
        "{msg}"
    );
    let short = RESULT.replacen("\"frames/003.jpg\"", "\"x\"", 1);
    let e = uavloc::web::evaluate(SCENE, &short, sizes())
        .unwrap_err()
        .as_string()
        .unwrap();
    assert!(
        e.contains("result.json: frames[3].image: \"x\" is not the scene's \"frames/003.jpg\""),
        "{e}"
    );
    let e = uavloc::web::evaluate(SCENE, "{}", sizes())
        .unwrap_err()
        .as_string()
        .unwrap();
    assert!(
        e.starts_with("result.json: (file): missing field `format`"),
        "{e}"
    );
}

/// A pool worker's side of `par::jobs` (www/pool-worker.js calls these): a stage's context kept,
/// a job run on it with the answer the stage gives in place; bad bytes and unknown stages named.
#[wasm_bindgen_test]
async fn a_pool_worker_runs_a_stage_job_and_names_bad_input() {
    use uavloc::gallery::Describe;
    use uavloc::localize::{GalleryTile, absolute::TileGeo, matcher::tile_descriptor};
    use uavloc::par::{self, Jobs};
    use uavloc::web::pool::{pool_context, pool_job};
    let tile = |k: u8| GalleryTile {
        id: format!("t{k}"),
        image: image::RgbImage::from_fn(64, 64, |x, y| {
            image::Rgb([(x * 4) as u8 ^ k, (y * 4) as u8, 90])
        }),
        geo: TileGeo {
            center: uavloc::geo::LatLon {
                lat: 30.5,
                lon: 114.3,
            },
            meters_per_pixel: 0.5,
            width: 64,
            height: 64,
        },
    };
    let tiles = [tile(0), tile(7)];
    let stage = Describe::STAGE;
    pool_context(stage, &par::encode(&Describe::new(&tiles)).unwrap()).unwrap();
    let job = |k: usize| par::encode(&k).unwrap();
    let answer = pool_job(stage.into(), job(1)).await.unwrap();
    let got: Vec<f32> = par::decode(&answer, "the answer").unwrap();
    assert_eq!(got, tile_descriptor(&tiles[1].image));
    let message = |e: wasm_bindgen::JsError| {
        use wasm_bindgen::JsCast;
        let v: JsValue = e.into();
        String::from(v.unchecked_into::<js_sys::Error>().message())
    };
    let bad = message(pool_context("alignment", &[1, 2, 3]).unwrap_err());
    assert!(
        bad.starts_with("the alignment context: cannot decode 3 bytes"),
        "{bad}"
    );
    let unknown = message(pool_job("nowhere".into(), vec![]).await.unwrap_err());
    assert_eq!(unknown, "the pool runs no stage called \"nowhere\"");
    // The context kept is gone with the bad one: a job then says so.
    let gone = message(pool_job(stage.into(), job(0)).await.unwrap_err());
    assert_eq!(gone, "tile descriptors: no context was kept");
}
