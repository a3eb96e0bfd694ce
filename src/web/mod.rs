//! The wasm entry points (browser only): [`run`] is what the app's Web Worker calls, [`map`]
//! draws the results on the page's Leaflet map, [`area`] the search area on it, [`pool`] runs a
//! stage's jobs in the page's other workers.

pub mod area;
pub mod map;
pub mod messages;
pub mod pool;
pub mod run;
mod vggt_engine;

use crate::{gpu, metrics, result::LocResult, scene::Scene};
use serde::Serialize;
use wasm_bindgen::prelude::*;

/// Splits `options[key]` from the other options (a copy, for serde); `undefined` when absent.
pub(crate) fn take(options: &JsValue, key: &str) -> Result<(JsValue, JsValue), String> {
    if !options.is_object() {
        return Ok((JsValue::UNDEFINED, options.clone()));
    }
    let rest = js_sys::Object::assign(&js_sys::Object::new(), options.unchecked_ref());
    let v = js_sys::Reflect::get(&rest, &key.into())
        .map_err(|_| format!("options.{key}: unreadable"))?;
    let _ = js_sys::Reflect::delete_property(&rest, &key.into());
    Ok((v, rest.into()))
}

#[wasm_bindgen(start)]
pub fn start() {
    console_error_panic_hook::set_once();
}

/// The crate version.
#[wasm_bindgen]
pub fn version() -> String {
    env!("CARGO_PKG_VERSION").to_string()
}

/// Initialises WebGPU, runs the device self-test and returns
/// `{adapter, values, expected, ok}`.
#[wasm_bindgen(js_name = webgpuSelfTest)]
pub async fn webgpu_self_test() -> Result<JsValue, JsValue> {
    let w = gpu::wgpu_async()
        .await
        .map_err(|e| JsValue::from_str(&format!("WebGPU: {e}")))?;
    let values = gpu::selftest(&w.device)
        .await
        .map_err(|e| JsValue::from_str(&e))?;
    let expected = gpu::selftest_expected();
    let ok = values
        .iter()
        .zip(&expected)
        .all(|(a, b)| (a - b).abs() <= 1e-4 * b.abs().max(1.0));
    let out =
        serde_json::json!({"adapter": w.adapter, "values": values, "expected": expected, "ok": ok});
    serde_wasm_bindgen::to_value(&out).map_err(|e| JsValue::from_str(&e.to_string()))
}

/// Checks a scene.json text; returns the scene or throws one line per problem.
#[wasm_bindgen(js_name = parseScene)]
pub fn parse_scene(text: &str) -> Result<JsValue, JsValue> {
    let s = Scene::from_json(text, "scene.json").map_err(|e| JsValue::from_str(&e.to_string()))?;
    serde_wasm_bindgen::to_value(&s).map_err(|e| JsValue::from_str(&e.to_string()))
}

/// Scores a result.json text against a scene.json text. `tile_sizes` maps each `tiles` gallery
/// id to `[width, height]` in pixels (an `xyz` gallery needs none). Returns uavloc-metrics/1.
#[wasm_bindgen]
pub fn evaluate(
    scene_json: &str,
    result_json: &str,
    tile_sizes: JsValue,
) -> Result<JsValue, JsValue> {
    let err = |e: String| JsValue::from_str(&e);
    let scene = Scene::from_json(scene_json, "scene.json").map_err(|e| err(e.to_string()))?;
    let sizes: std::collections::HashMap<String, (u32, u32)> = if tile_sizes.is_undefined()
        || tile_sizes.is_null()
    {
        Default::default()
    } else {
        serde_wasm_bindgen::from_value(tile_sizes).map_err(|e| err(format!("tile_sizes: {e}")))?
    };
    let fps = scene
        .footprints(
            |_, t| {
                sizes
                    .get(&t.id)
                    .copied()
                    .ok_or_else(|| format!("no size given for tile {:?}", t.id))
            },
            None,
        )
        .map_err(|e| err(e.to_string()))?;
    let r =
        LocResult::from_json(result_json, "result.json", &scene).map_err(|e| err(e.to_string()))?;
    let s = metrics::score(&scene, &fps, &r, "result.json").map_err(|e| err(e.to_string()))?;
    let m = metrics::aggregate(&[s]);
    m.serialize(&serde_wasm_bindgen::Serializer::json_compatible())
        .map_err(|e| err(e.to_string()))
}

/// What a clip's photos' EXIF says. `heads[i]` is photo `i`'s first bytes (which hold its EXIF),
/// `sizes` its decoded width and height (two numbers per photo), `names` its frame path.
/// Returns `{hfov_deg, hfov_from, gnss, warnings}` (`hfov_deg` and `gnss` null when none says).
#[wasm_bindgen(js_name = clipMetadata)]
pub fn clip_metadata(
    heads: js_sys::Array,
    sizes: Vec<u32>,
    names: Vec<String>,
) -> Result<JsValue, JsValue> {
    if sizes.len() != 2 * heads.length() as usize || names.len() != heads.length() as usize {
        return Err(JsValue::from_str(
            "clipMetadata: one name and two sizes per photo",
        ));
    }
    let read: Vec<(String, crate::scene::exif::PhotoMetadata)> = heads
        .iter()
        .zip(names)
        .enumerate()
        .map(|(i, (h, name))| {
            let bytes = js_sys::Uint8Array::new(&h).to_vec();
            let m = crate::scene::exif::read(&bytes, sizes[2 * i], sizes[2 * i + 1]);
            (name, m)
        })
        .collect();
    let m = crate::scene::exif::clip_metadata(&read);
    let out = serde_json::json!({
        "hfov_deg": m.hfov.as_ref().map(|h| h.0),
        "hfov_from": m.hfov.as_ref().map(|h| format!("EXIF: {}", h.1)),
        "gnss": m.gnss,
        "warnings": m.warnings,
    });
    out.serialize(&serde_wasm_bindgen::Serializer::json_compatible())
        .map_err(|e| JsValue::from_str(&e.to_string()))
}

/// A DJI flight log (`.SRT`) matched to a video `duration_s` long whose frames are `frames`
/// (`[{image, t}]`): returns the scene's `gnss`, or throws one line naming the file.
#[wasm_bindgen(js_name = flightLog)]
pub fn flight_log(
    bytes: &[u8],
    name: &str,
    frames: JsValue,
    duration_s: f64,
) -> Result<JsValue, JsValue> {
    let err = |e: String| JsValue::from_str(&e);
    let frames: Vec<crate::scene::Frame> =
        serde_wasm_bindgen::from_value(frames).map_err(|e| err(format!("frames: {e}")))?;
    let log = crate::scene::srt::FlightLog::parse(bytes, name).map_err(err)?;
    log.check_duration(duration_s).map_err(err)?;
    let g = log.gnss(&frames).map_err(err)?;
    g.serialize(&serde_wasm_bindgen::Serializer::json_compatible())
        .map_err(|e| err(e.to_string()))
}

/// The files of a scene zip as a `Map` from path (relative to its scene.json) to bytes.
#[wasm_bindgen(js_name = unzipScene)]
pub fn unzip_scene(bytes: &[u8], name: &str) -> Result<js_sys::Map, JsValue> {
    let files = crate::scene::archive::unzip(bytes, name).map_err(|e| JsValue::from_str(&e))?;
    let m = js_sys::Map::new();
    for (k, v) in files {
        m.set(&k.into(), &js_sys::Uint8Array::from(&v[..]));
    }
    Ok(m)
}
