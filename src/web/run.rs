//! A whole run in the browser (the app's Web Worker calls it): the scene's files as handed over
//! by the page, the classical or the VGGT engine ([`super::vggt_engine`]), the localizer, and
//! everything the page shows.

use super::vggt_engine;
use crate::geo::BBox;
use crate::localize::matcher::learned::{Learned, XfeatDevice};
use crate::localize::{LocalizeOptions, Matcher, confirm, overlay};
use crate::pipeline::{self, Gallery, SceneRun};
use crate::reconstruct::{AnyEngine, ClassicalEngine};
use crate::result::LocResult;
use crate::scene::{self, Gallery as SceneGallery, LoadedScene, Memory, xyz};
use image::{ImageFormat, RgbImage};
use js_sys::{Array, Float32Array, Function, Map, Reflect, Uint8Array};
use serde::{Deserialize, Serialize};
use wasm_bindgen::prelude::*;

fn js_err(e: impl std::fmt::Display) -> JsValue {
    JsValue::from_str(&e.to_string())
}

/// The files a gallery needs beside the scene's own: an `xyz` scene's tiles as `[{z, x, y, url}]`
/// (`url` is the filled-in template, the key under which `runScene` expects the tile), a
/// `geotiff` scene's orthophoto beside scene.json as `[{url}]` (one on a web server is read by
/// range requests: none); empty for a `tiles` gallery.
#[wasm_bindgen(js_name = xyzTiles)]
pub fn xyz_tiles(scene_json: &str) -> Result<JsValue, JsValue> {
    let s = scene::Scene::from_json(scene_json, "scene.json").map_err(js_err)?;
    let out: Vec<serde_json::Value> = match &s.gallery {
        SceneGallery::Tiles { .. } => Vec::new(),
        SceneGallery::Geotiff(src) if scene::is_http(&src.url) => Vec::new(),
        SceneGallery::Geotiff(src) => vec![serde_json::json!({"url": src.url})],
        SceneGallery::Wms(src) => scene::wms::candidates(src)
            .map_err(|e| js_err(format!("gallery.{e}")))?
            .iter()
            .map(|fp| serde_json::json!({"url": scene::wms::getmap_url(src, fp)}))
            .collect(),
        SceneGallery::Xyz(src) => xyz::tiles(src)
            .map_err(|e| js_err(format!("gallery.{e}")))?
            .into_iter()
            .map(|(z, x, y)| {
                serde_json::json!({"z": z, "x": x, "y": y, "url": xyz::tile_url(&src.url, z, x, y)})
            })
            .collect(),
    };
    to_js(&out)
}

/// Options the page may set; absent fields keep the method's defaults. `engine` and
/// `vggt_config` are read by [`vggt_engine::choose`] (with the weights the worker adds).
#[derive(Serialize, Deserialize, Default)]
pub struct RunOptions {
    top_k: Option<usize>,
    refine: Option<usize>,
    validation: Option<String>,
    matcher: Option<String>,
    xfeat_device: Option<String>,
    engine: Option<String>,
    vggt_config: Option<String>,
}

impl RunOptions {
    /// The localizer's options; `xfeat`, the bytes of XFeat's weights, builds the learned
    /// matcher when `matcher` asks for it, run where `xfeat_device` says (`"auto"`, the default,
    /// `"webgpu"` or `"cpu"`: WebGPU only in the pool's workers, see [`XfeatDevice`]).
    fn localize(&self, xfeat: Option<Vec<u8>>) -> Result<LocalizeOptions, String> {
        let mut o = LocalizeOptions::default();
        if let Some(m) = &self.matcher {
            o.matcher = m.parse().map_err(|e| format!("options.matcher: {e}"))?;
        }
        if o.matcher != Matcher::Correlation {
            let bytes = xfeat.ok_or_else(|| {
                format!(
                    "options.matcher {:?}: options.xfeat (the bytes of xfeat.pt) is missing",
                    self.matcher.as_deref().unwrap_or_default()
                )
            })?;
            let device = match &self.xfeat_device {
                Some(d) => d
                    .parse()
                    .map_err(|e| format!("options.xfeat_device: {e}"))?,
                None => XfeatDevice::default(),
            };
            let l = Learned::from_bytes(bytes, "xfeat.pt", device)
                .map_err(|e| format!("options.xfeat: {e}"))?;
            o.learned = Some(std::sync::Arc::new(l));
        }
        if let Some(k) = self.top_k {
            o.top_k = k;
        }
        if let Some(r) = self.refine {
            o.refine = r;
        }
        if let Some(v) = &self.validation {
            o.validation = v.parse().map_err(|e| format!("options.validation: {e}"))?;
        }
        o.validate().map_err(|e| format!("options.{e}"))?;
        Ok(o)
    }
}

/// Runs the pipeline on a scene: `files` maps each path of scene.json (and each fetched tile's
/// URL) to its bytes, `failed` maps tiles that could not be fetched to why. `options`:
/// `top_k`, `refine`, `validation`, `matcher` (`"correlation"`, the default, `"learned"` or
/// `"both"`, with `xfeat`, a Uint8Array of xfeat.pt, and `xfeat_device`), and `engine` (`"classical"`, the default, or `"vggt"` with
/// `weights`, a Uint8Array of model.safetensors or model.pt, and optionally `vggt_config`, the
/// text of its config.json; VGGT-1B by default).
/// `progress(stage, share)` is called along the way. Returns what the page shows: `result`
/// (uavloc-result/1), `geojson`, `csv`, `metrics` and `plots` (with ground truth), `error`,
/// `warnings`, `confidence`, `agreement`, `confidence_parts`, `registered`, `points`, `truth`,
/// `candidates`, `bev`, the images `bev_png`, `overlay_png` and `candidate_thumbs` (one JPEG per
/// candidate), `notes` (where XFeat ran), and
/// `descriptors`: the tile descriptors it computed (a Map like `options.descriptors`), for the
/// page to keep. Descriptors in `options.descriptors` are not computed again.
#[wasm_bindgen(js_name = runScene)]
pub async fn run_scene(
    scene_json: &str,
    files: Map,
    failed: Map,
    options: JsValue,
    progress: Function,
) -> Result<JsValue, JsValue> {
    let (known, options) = super::take(&options, "descriptors").map_err(js_err)?;
    let known = if known.is_undefined() || known.is_null() {
        Map::new()
    } else {
        known.dyn_into::<Map>().map_err(|_| {
            js_err("options.descriptors: expected a Map from tile keys to Float32Array")
        })?
    };
    let (xfeat, options) = super::take(&options, "xfeat").map_err(js_err)?;
    let xfeat = match xfeat.dyn_ref::<Uint8Array>() {
        Some(a) => Some(a.to_vec()),
        None if xfeat.is_undefined() || xfeat.is_null() => None,
        None => return Err(js_err("options.xfeat: expected a Uint8Array (xfeat.pt)")),
    };
    let (choice, options) = vggt_engine::choose(&options).map_err(js_err)?;
    let opts: RunOptions = if options.is_undefined() || options.is_null() {
        RunOptions::default()
    } else {
        super::messages::parse(&options)
            .map(|(o, _)| o)
            .map_err(|e| js_err(format!("options: {e}")))?
    };
    let opts = opts.localize(xfeat).map_err(js_err)?;
    let mut mem = Memory::default();
    files.for_each(&mut |v, k| {
        if let Some(k) = k.as_string() {
            mem.files.insert(k, Uint8Array::new(&v).to_vec());
        }
    });
    failed.for_each(&mut |v, k| {
        if let (Some(k), Some(v)) = (k.as_string(), v.as_string()) {
            mem.failed.insert(k, v);
        }
    });
    let s = scene::load_from(scene_json, "scene.json", Box::new(mem)).map_err(js_err)?;
    let mut report = |stage: &str, share: f64| {
        let _ = progress.call2(&JsValue::NULL, &stage.into(), &share.into());
        true
    };
    report("decoding the clip", 0.0);
    let clip = s.clip().map_err(js_err)?;
    // The engine first: bad weights fail before the gallery is described.
    let mut engine_warnings = Vec::new();
    let engine = match &choice {
        vggt_engine::Choice::Classical => AnyEngine::Classical(ClassicalEngine::default()),
        vggt_engine::Choice::Vggt { weights, config } => {
            report("building VGGT", 0.0);
            let e = vggt_engine::engine(weights, config.as_deref(), &mut engine_warnings).await;
            AnyEngine::Vggt(e.map_err(js_err)?)
        }
    };
    report("gallery", 0.0);
    let t = web_time::Instant::now();
    let (tiles, warnings) = crate::gallery::load(&s).map_err(js_err)?;
    let (descriptors, new) = crate::gallery::describe(&tiles, &|k| {
        let v = known.get(&k.into());
        v.dyn_ref::<Float32Array>().map(Float32Array::to_vec)
    });
    let gallery = Gallery {
        stage: (
            if new.is_empty() {
                "gallery (cached)"
            } else {
                "gallery"
            },
            t.elapsed().as_secs_f64() * 1e3,
        ),
        tiles,
        descriptors,
        warnings,
    };
    let run = pipeline::run(&s, &clip, &engine, gallery, &opts, &mut report).await;
    if let (AnyEngine::Vggt(e), vggt_engine::Choice::Vggt { weights, config }) = (engine, choice) {
        vggt_engine::keep(weights, config, e);
    }
    let mut run = run.map_err(js_err)?;
    run.warnings.splice(0..0, engine_warnings);
    let out = page(&s, &run)?;
    let ran_on = opts.learned.iter().flat_map(|l| l.ran_on());
    let notes: js_sys::Array = ran_on
        .map(|on| JsValue::from(format!("XFeat ran on {on}")))
        .collect();
    Reflect::set(&out, &"notes".into(), &notes)?;
    let computed = Map::new();
    for (k, v) in new {
        computed.set(&k.into(), &Float32Array::from(&v[..]));
    }
    Reflect::set(&out, &"descriptors".into(), &computed)?;
    Ok(out)
}

#[derive(Serialize)]
struct Page<'a> {
    result: &'a LocResult,
    geojson: serde_json::Value,
    csv: String,
    metrics: Option<serde_json::Value>,
    /// With ground truth: the MSR curve and the error per frame (`crate::plots::run_plots`).
    plots: Vec<Plot>,
    error: Option<String>,
    warnings: &'a [String],
    confidence: Option<f64>,
    agreement: Option<f64>,
    /// How the confidence was reached (`crate::localize::confirm::confidence`).
    confidence_parts: Option<ConfidenceParts>,
    registered: usize,
    points: usize,
    truth: Vec<Truth>,
    /// The drone's GNSS (the scene's `gnss`): its located fixes, where they came from, and the
    /// metrics against it (not exact truth).
    gnss: Vec<crate::scene::GnssFix>,
    gnss_source: Option<&'a str>,
    gnss_metrics: Option<serde_json::Value>,
    candidates: Vec<CandidateView>,
    bev: Option<BevView>,
}

#[derive(Serialize)]
struct ConfidenceParts {
    /// The share of the clip's halves and the other covering tiles that agree.
    agreement: Option<f64>,
    peak: f64,
    strength: f64,
    margin: f64,
    distinctness: f64,
    /// The runner-up place's confidence, taken from the answer's.
    rival: Option<f64>,
    mosaic_lead: Option<f64>,
}

#[derive(Serialize)]
struct Plot {
    /// The file name it is exported under.
    name: &'static str,
    svg: String,
}

#[derive(Serialize)]
struct Truth {
    lat: f64,
    lon: f64,
    heading_deg: f64,
}

#[derive(Serialize)]
struct CandidateView {
    id: String,
    rank: usize,
    retrieval: f32,
    geometric: f64,
    feature: f64,
    score: f64,
    aligned: bool,
    chosen: bool,
    /// Footprint IoU with the true tile, when the scene has ground truth.
    iou: Option<f64>,
    bounds: BBox,
}

#[derive(Serialize)]
struct BevView {
    width: u32,
    height: u32,
    valid_share: f64,
    /// Where `overlay_png` lies on the map.
    overlay_bounds: Option<BBox>,
}

fn page(s: &LoadedScene, run: &SceneRun) -> Result<JsValue, JsValue> {
    let loc = run.localization.as_ref().ok();
    let score = s.scene.ground_truth.as_ref().and_then(|_| {
        crate::metrics::score(&s.scene, &s.footprints, &run.result, "result.json").ok()
    });
    let metrics = score
        .as_ref()
        .map(|m| crate::metrics::aggregate(std::slice::from_ref(m)));
    let plots = score.as_ref().map_or(Vec::new(), |m| {
        crate::plots::run_plots(m)
            .into_iter()
            .map(|(name, svg)| Plot { name, svg })
            .collect()
    });
    let gnss_metrics =
        crate::metrics::score_gnss(&s.scene, &s.footprints, &run.result, "result.json")
            .and_then(Result::ok)
            .map(|m| crate::metrics::aggregate(std::slice::from_ref(&m)));
    let truth_fp = s
        .scene
        .ground_truth
        .as_ref()
        .and_then(|g| s.footprints.iter().find(|f| f.id == g.tile_id));
    let candidates: Vec<CandidateView> = loc.map_or(Vec::new(), |l| {
        l.candidates
            .iter()
            .enumerate()
            .map(|(k, c)| {
                let t = &run.tiles[c.tile];
                let fp = s.footprints.iter().find(|f| f.id == t.id);
                CandidateView {
                    id: t.id.clone(),
                    rank: k + 1,
                    retrieval: c.retrieval,
                    geometric: c.geometric,
                    feature: c.feature,
                    score: c.score,
                    aligned: c.alignment.is_some(),
                    chosen: l.chosen == Some(k),
                    iou: truth_fp.zip(fp).map(|(a, b)| crate::metrics::iou(a, b)),
                    bounds: overlay::tile_bounds(&t.geo),
                }
            })
            .collect()
    });
    let chosen_tile = loc.and_then(|l| Some(&run.tiles[l.candidates[l.chosen?].tile]));
    let overlay = loc.and_then(|l| {
        let a = l.bev_to_tile?;
        Some(overlay::north_up(&l.bev, &a, &chosen_tile?.geo))
    });
    let view = Page {
        result: &run.result,
        geojson: pipeline::geojson(&run.result),
        csv: pipeline::csv(&run.result),
        metrics,
        plots,
        error: run.localization.as_ref().err().map(|e| e.to_string()),
        warnings: &run.warnings,
        confidence: loc.map(|l| l.confidence),
        agreement: loc.and_then(|l| l.agreement),
        confidence_parts: loc.map(|l| ConfidenceParts {
            agreement: l.agreement,
            peak: l.peak,
            strength: confirm::strength(l.peak),
            margin: l.margin,
            distinctness: confirm::distinctness(l.margin),
            rival: l.rival,
            mosaic_lead: l.mosaic_lead,
        }),
        registered: run.reconstruction.registered().len(),
        points: run.reconstruction.points.len(),
        truth: s.scene.ground_truth.as_ref().map_or(Vec::new(), |g| {
            g.frames
                .iter()
                .map(|f| Truth {
                    lat: f.lat,
                    lon: f.lon,
                    heading_deg: f.heading_deg,
                })
                .collect()
        }),
        gnss: s
            .scene
            .gnss
            .as_ref()
            .map_or(Vec::new(), |g| g.frames.iter().flatten().cloned().collect()),
        gnss_source: s.scene.gnss.as_ref().map(|g| g.source.as_str()),
        gnss_metrics,
        candidates,
        bev: loc.map(|l| BevView {
            width: l.bev.frame.width,
            height: l.bev.frame.height,
            valid_share: l.bev.valid_share(),
            overlay_bounds: overlay.as_ref().map(|o| o.1),
        }),
    };
    let out = to_js(&view)?;
    if let Some(l) = loc {
        set_bytes(&out, "bev_png", &encode(&l.bev.rgb, ImageFormat::Png)?)?;
        let thumbs = Array::new();
        for c in &l.candidates {
            let img = &run.tiles[c.tile].image;
            let small = image::imageops::thumbnail(img, 160, 160);
            thumbs.push(&Uint8Array::from(&encode(&small, ImageFormat::Jpeg)?[..]));
        }
        Reflect::set(&out, &"candidate_thumbs".into(), &thumbs)?;
    }
    if let Some((img, _)) = overlay {
        let mut bytes = Vec::new();
        img.write_to(&mut std::io::Cursor::new(&mut bytes), ImageFormat::Png)
            .map_err(js_err)?;
        set_bytes(&out, "overlay_png", &bytes)?;
    }
    Ok(out)
}

fn encode(img: &RgbImage, format: ImageFormat) -> Result<Vec<u8>, JsValue> {
    let mut bytes = Vec::new();
    img.write_to(&mut std::io::Cursor::new(&mut bytes), format)
        .map_err(js_err)?;
    Ok(bytes)
}

fn set_bytes(obj: &JsValue, key: &str, bytes: &[u8]) -> Result<(), JsValue> {
    Reflect::set(obj, &key.into(), &Uint8Array::from(bytes)).map(|_| ())
}

fn to_js<T: Serialize + ?Sized>(v: &T) -> Result<JsValue, JsValue> {
    v.serialize(&serde_wasm_bindgen::Serializer::json_compatible())
        .map_err(js_err)
}
