//! A whole run on one scene: reconstruct the clip, localize it against the gallery, and answer
//! in the result format, with the trajectory as GeoJSON.

use crate::localize::{GalleryTile, Localization, LocalizeError};
use crate::reconstruct::{AnyEngine, Reconstruction};
use crate::result::{FramePose, LocResult, RESULT_FORMAT, Ranked};
use crate::scene::Scene;

/// The `uavloc-result/1` of a run; frames without a position say why. `timings_ms` are the
/// run's laps and [`crate::timings::TOTALS`], by name (a lap of several rounds summed).
pub fn result(
    scene: &Scene,
    rec: &Reconstruction,
    loc: Result<&Localization, &LocalizeError>,
    tiles: &[GalleryTile],
    timings_ms: &[(&str, f64)],
) -> LocResult {
    let retrieval = loc.map_or(Vec::new(), |l| ranked(l, tiles));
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
            .fold(std::collections::BTreeMap::new(), |mut m, (k, v)| {
                *m.entry(k.to_string()).or_insert(0.0) += v;
                m
            }),
        stages: crate::timings::stages(timings_ms),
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

/// The answer's ranking: first the tiles under the estimated look point, nearest centre first
/// (score: that distance in metres, negated), then the top-K candidates by their validation
/// score (the chosen one first), then the rest of the gallery by retrieval similarity; at least
/// 10 entries (or all tiles).
fn ranked(l: &Localization, tiles: &[GalleryTile]) -> Vec<Ranked> {
    let mut out: Vec<(usize, f64)> = Vec::new();
    if let Some(p) = l.look_point {
        let mut under: Vec<(usize, f64)> = tiles
            .iter()
            .enumerate()
            .filter_map(|(i, t)| {
                let (e, n) = crate::geo::east_north(t.geo.center, p);
                let (hw, hh) = (
                    f64::from(t.geo.width) * t.geo.meters_per_pixel / 2.0,
                    f64::from(t.geo.height) * t.geo.meters_per_pixel / 2.0,
                );
                (e.abs() <= hw && n.abs() <= hh).then_some((i, -e.hypot(n)))
            })
            .collect();
        under.sort_by(|a, b| b.1.total_cmp(&a.1));
        out.extend(under);
    }
    let mut top: Vec<&crate::localize::Candidate> = l.candidates.iter().collect();
    top.sort_by(|a, b| b.score.total_cmp(&a.score));
    if let Some(c) = l.chosen.map(|k| &l.candidates[k]) {
        top.retain(|t| t.tile != c.tile);
        top.insert(0, c);
    }
    out.extend(top.iter().map(|c| (c.tile, c.score)));
    out.extend(l.ranking.iter().map(|&(i, s)| (i, f64::from(s))));
    let mut seen = vec![false; tiles.len()];
    out.retain(|(i, _)| !std::mem::replace(&mut seen[*i], true));
    out.truncate(out.len().min(10.max(l.candidates.len())));
    out.into_iter()
        .map(|(i, score)| Ranked {
            tile_id: tiles[i].id.clone(),
            score,
        })
        .collect()
}

/// The trajectory as CSV, one row per frame: `frame,image,lat,lon,heading_deg,confidence,error`
/// (empty cells where a frame was not localized; text fields quoted).
pub fn csv(r: &LocResult) -> String {
    let quote = |t: &str| format!("\"{}\"", t.replace('"', "\"\""));
    let num = |v: Option<f64>, digits: usize| v.map_or(String::new(), |v| format!("{v:.digits$}"));
    let mut out = String::from("frame,image,lat,lon,heading_deg,confidence,error\n");
    for (i, f) in r.frames.iter().enumerate() {
        out += &format!(
            "{i},{},{},{},{},{},{}\n",
            quote(&f.image),
            num(f.lat, 8),
            num(f.lon, 8),
            num(f.heading_deg, 2),
            num(f.confidence, 3),
            f.error.as_deref().map_or(String::new(), quote),
        );
    }
    out
}

/// Why a run gave no result at all (a localization that fails still gives one: its frames
/// carry why, [`SceneRun::localization`]).
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    #[error("{0}")]
    Gallery(String),
    #[error(transparent)]
    Reconstruct(#[from] crate::reconstruct::ReconstructError),
}

/// Everything a run on a scene produced.
pub struct SceneRun {
    pub result: LocResult,
    pub reconstruction: Reconstruction,
    pub localization: Result<Localization, LocalizeError>,
    pub tiles: Vec<GalleryTile>,
    pub warnings: Vec<String>,
}

/// Reconstructs and localizes a loaded scene natively with `engine`, the gallery's descriptors
/// cached under `cache`.
#[cfg(not(target_arch = "wasm32"))]
pub fn run_scene(
    s: &crate::scene::LoadedScene,
    clip: &crate::reconstruct::Clip,
    engine: &AnyEngine,
    opts: &crate::localize::LocalizeOptions,
    cache: &std::path::Path,
    progress: &mut dyn FnMut(&str, f64) -> bool,
) -> Result<SceneRun, RunError> {
    let t = web_time::Instant::now();
    let (tiles, warnings) = crate::gallery::load(s).map_err(RunError::Gallery)?;
    let (descriptors, cached) = crate::gallery::descriptors(&tiles, cache);
    let gallery = Gallery {
        tiles,
        descriptors,
        stage: (
            if cached {
                "gallery (cached)"
            } else {
                "gallery"
            },
            t.elapsed().as_secs_f64() * 1e3,
        ),
        warnings,
    };
    pollster::block_on(run(s, clip, engine, gallery, opts, progress))
}

/// A gallery ready to search: decoded tiles, their descriptors, how long that took and what
/// went wrong with single tiles.
pub struct Gallery {
    pub tiles: Vec<GalleryTile>,
    pub descriptors: Vec<Vec<f32>>,
    pub stage: (&'static str, f64),
    pub warnings: Vec<String>,
}

/// Reconstructs the clip with `engine` and localizes it against the gallery.
pub async fn run(
    s: &crate::scene::LoadedScene,
    clip: &crate::reconstruct::Clip,
    engine: &AnyEngine,
    gallery: Gallery,
    opts: &crate::localize::LocalizeOptions,
    progress: &mut dyn FnMut(&str, f64) -> bool,
) -> Result<SceneRun, RunError> {
    let Gallery {
        tiles,
        descriptors,
        stage,
        mut warnings,
    } = gallery;
    warnings.splice(0..0, s.metadata.warnings.iter().cloned());
    let t = web_time::Instant::now();
    let rec = engine
        .reconstruct(clip, &mut |stage, share| progress(stage, 0.6 * share))
        .await?;
    let reconstruct_ms = t.elapsed().as_secs_f64() * 1e3;
    let t = web_time::Instant::now();
    progress("ground plane", 0.6);
    let gw = crate::localize::groundwork(&rec, opts);
    let ground_ms = t.elapsed().as_secs_f64() * 1e3;
    let t = web_time::Instant::now();
    let evidence = match (engine, &gw) {
        (AnyEngine::Vggt(e), Ok(gw)) => {
            progress("VGGT retrieval and validation", 0.6);
            crate::localize::vggt_evidence::evidence(e, clip, gw, &tiles, opts)
                .await
                .map_err(|why| warnings.push(format!("VGGT evidence: {why}; the BEV's is used")))
                .ok()
        }
        _ => None,
    };
    let evidence_ms = t.elapsed().as_secs_f64() * 1e3;
    let t = web_time::Instant::now();
    let loc = gw.and_then(|gw| {
        crate::localize::localize(
            &rec,
            gw,
            &tiles,
            &descriptors,
            opts,
            evidence.as_ref(),
            &mut |stage, share| progress(stage, 0.6 + 0.4 * share),
        )
    });
    let localize_ms = ground_ms + evidence_ms + t.elapsed().as_secs_f64() * 1e3;
    let mut timings: Vec<(&str, f64)> = vec![stage, ("reconstruct", reconstruct_ms)];
    if evidence.is_some() {
        timings.push(("vggt evidence", evidence_ms));
    }
    timings.extend(rec.timings_ms.iter().map(|(k, v)| (*k, *v)));
    if let Ok(l) = &loc {
        timings.extend(l.timings_ms.iter().map(|(k, v)| (*k, *v)));
        warnings.extend(l.warnings.iter().cloned());
    }
    timings.push(("localize", localize_ms));
    timings.push(("total", reconstruct_ms + localize_ms));
    warnings.extend(rec.warnings.iter().cloned());
    let result = result(&s.scene, &rec, loc.as_ref(), &tiles, &timings);
    Ok(SceneRun {
        result,
        reconstruction: rec,
        localization: loc,
        tiles,
        warnings,
    })
}
