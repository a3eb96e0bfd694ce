//! A whole run on one scene: reconstruct the clip, localize it against the gallery, and answer
//! in the result format, with the trajectory as GeoJSON.

use crate::localize::{GalleryTile, Localization};
use crate::reconstruct::Reconstruction;
use crate::result::{FramePose, LocResult, RESULT_FORMAT, Ranked};
use crate::scene::Scene;

/// The `uavloc-result/1` of a run; frames without a position say why.
pub fn result(
    scene: &Scene,
    rec: &Reconstruction,
    loc: Result<&Localization, &str>,
    tiles: &[GalleryTile],
    timings_ms: &[(&str, f64)],
) -> LocResult {
    let retrieval = loc.map_or(Vec::new(), |l| {
        l.ranking
            .iter()
            .take(10.max(l.candidates.len()))
            .map(|&(i, s)| Ranked {
                tile_id: tiles[i].id.clone(),
                score: f64::from(s),
            })
            .collect()
    });
    let frames = scene
        .frames
        .iter()
        .enumerate()
        .map(|(i, f)| {
            let pose = loc.ok().and_then(|l| l.frames.get(i).copied().flatten());
            let error = match (pose, loc) {
                (Some(_), _) => None,
                (None, Err(why)) => Some(why.to_string()),
                (None, Ok(_)) => Some(
                    rec.frames
                        .get(i)
                        .and_then(|r| r.error.clone())
                        .unwrap_or_else(|| format!("{}: not reconstructed", f.image)),
                ),
            };
            FramePose {
                image: f.image.clone(),
                lat: pose.map(|p| p.position.lat),
                lon: pose.map(|p| p.position.lon),
                heading_deg: pose.map(|p| p.heading_deg),
                confidence: pose.and(loc.ok()).map(|l| l.confidence),
                error,
            }
        })
        .collect();
    LocResult {
        format: RESULT_FORMAT.into(),
        scene: scene.name.clone(),
        engine: rec.engine.into(),
        retrieval,
        frames,
        timings_ms: timings_ms
            .iter()
            .map(|(k, v)| (k.to_string(), *v))
            .collect(),
    }
}

/// The estimated trajectory: a LineString of the localized frames and one Point per frame
/// with its image, heading and confidence.
pub fn geojson(r: &LocResult) -> serde_json::Value {
    let coords: Vec<[f64; 2]> = r
        .frames
        .iter()
        .filter_map(|f| Some([f.lon?, f.lat?]))
        .collect();
    let mut features = vec![serde_json::json!({
        "type": "Feature",
        "properties": {"scene": r.scene, "engine": r.engine},
        "geometry": {"type": "LineString", "coordinates": coords},
    })];
    for (i, f) in r.frames.iter().enumerate() {
        if let (Some(lat), Some(lon)) = (f.lat, f.lon) {
            features.push(serde_json::json!({
                "type": "Feature",
                "properties": {"frame": i, "image": f.image, "heading_deg": f.heading_deg, "confidence": f.confidence},
                "geometry": {"type": "Point", "coordinates": [lon, lat]},
            }));
        }
    }
    serde_json::json!({"type": "FeatureCollection", "features": features})
}

/// Everything a native run on a scene folder produced.
#[cfg(not(target_arch = "wasm32"))]
pub struct SceneRun {
    pub result: LocResult,
    pub reconstruction: Reconstruction,
    pub localization: Result<Localization, String>,
    pub tiles: Vec<GalleryTile>,
    pub warnings: Vec<String>,
}

/// Reconstructs and localizes a loaded scene natively (descriptors cached under `cache`).
#[cfg(not(target_arch = "wasm32"))]
pub fn run_scene(
    s: &crate::scene::LoadedScene,
    clip: &crate::reconstruct::Clip,
    opts: &crate::localize::LocalizeOptions,
    cache: &std::path::Path,
    progress: &mut dyn FnMut(&str, f64) -> bool,
) -> Result<SceneRun, String> {
    let t = web_time::Instant::now();
    let (tiles, mut warnings) = crate::gallery::load(s)?;
    let (descriptors, cached) = crate::gallery::descriptors(&tiles, cache);
    let gallery_ms = t.elapsed().as_secs_f64() * 1e3;
    let t = web_time::Instant::now();
    let rec = crate::reconstruct::ClassicalEngine::default()
        .run(clip, &mut |stage, share| progress(stage, 0.6 * share))
        .map_err(|e| e.to_string())?;
    let reconstruct_ms = t.elapsed().as_secs_f64() * 1e3;
    let t = web_time::Instant::now();
    let loc = crate::localize::localize(&rec, &tiles, &descriptors, opts, &mut |stage, share| {
        progress(stage, 0.6 + 0.4 * share)
    });
    let localize_ms = t.elapsed().as_secs_f64() * 1e3;
    let mut timings: Vec<(&str, f64)> = vec![
        (
            if cached {
                "gallery (cached)"
            } else {
                "gallery"
            },
            gallery_ms,
        ),
        ("reconstruct", reconstruct_ms),
    ];
    timings.extend(rec.timings_ms.iter().map(|(k, v)| (*k, *v)));
    if let Ok(l) = &loc {
        timings.extend(l.timings_ms.iter().map(|(k, v)| (*k, *v)));
        warnings.extend(l.warnings.iter().cloned());
    }
    timings.push(("localize", localize_ms));
    timings.push(("total", reconstruct_ms + localize_ms));
    warnings.extend(rec.warnings.iter().cloned());
    let result = result(
        &s.scene,
        &rec,
        loc.as_ref().map_err(String::as_str),
        &tiles,
        &timings,
    );
    Ok(SceneRun {
        result,
        reconstruction: rec,
        localization: loc,
        tiles,
        warnings,
    })
}
