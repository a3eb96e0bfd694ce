//! `uavloc bench`: the benchmark suites. The standard suite is generated here (and cached): 24
//! synthetic scenes across seeds, trajectory kinds, altitudes and latitudes; each is
//! reconstructed once and localized under the method (or every variant of the ablation). The
//! appearance suite ([`appearance`]) puts the gap between gallery and clip on the same machinery,
//! the photo suite ([`photo`]) real orthophotos; [`report`] prints and writes them.

pub mod appearance;
pub mod photo;
pub mod real;
pub mod report;

use crate::localize::{LocalizeOptions, Matcher, Validation, groundwork, localize};
use crate::metrics::SceneScore;
use crate::pipeline;
use crate::reconstruct::ClassicalEngine;
use crate::synth::{self, SynthConfig, Trajectory};
use std::path::{Path, PathBuf};

/// The suites' sites (latitude, longitude): 45° S to 60° N, the Norway UTM exception, the equator.
pub const SITES: [(f64, f64); 6] = [
    (30.52151, 114.35712),
    (-33.92487, 18.42406),
    (51.5, -0.1),
    (60.39, 5.32),
    (0.2, -78.5),
    (-45.0, 170.0),
];

/// The suites generated as synthetic scenes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Generated {
    Standard,
    Appearance,
    /// Worlds textured with real orthophotos ([`photo`]).
    Photo,
}

/// The standard suite's scene configs.
pub fn standard_suite() -> Vec<SynthConfig> {
    let sites = SITES;
    let alts = [(250.0, 120.0), (200.0, 150.0), (300.0, 180.0)];
    (1..=24u64)
        .map(|seed| {
            let k = seed as usize;
            let (lat, lon) = sites[k % sites.len()];
            let (alt_start_m, alt_end_m) = alts[k % alts.len()];
            let degraded = seed % 3 == 0;
            SynthConfig {
                seed,
                trajectory: if seed % 2 == 0 {
                    Trajectory::Orbit
                } else {
                    Trajectory::Flyover
                },
                lat,
                lon,
                alt_start_m,
                alt_end_m,
                noise: if degraded { 3.0 } else { 0.0 },
                blur_px: if degraded { 0.6 } else { 0.0 },
                exposure_stops: if degraded { 0.3 } else { 0.0 },
                ..SynthConfig::default()
            }
        })
        .collect()
}

/// One prepared scene of a suite.
pub struct Prepared {
    pub dir: PathBuf,
    pub name: String,
    pub seconds: f64,
    pub cached: bool,
}

/// Generates each config into `cache/<seed>-<trajectory>` unless the same config is there.
pub fn prepare(
    cache: &Path,
    cfgs: &[SynthConfig],
    log: &mut dyn FnMut(&Prepared),
) -> Result<Vec<Prepared>, synth::SynthError> {
    let mut out = Vec::new();
    for cfg in cfgs {
        let dir = cache.join(format!("{:04}-{:?}", cfg.seed, cfg.trajectory).to_lowercase());
        let same = std::fs::read_to_string(dir.join("synth.json"))
            .ok()
            .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
            .is_some_and(|v| v["config"] == serde_json::to_value(cfg).unwrap_or_default())
            && dir.join("scene.json").is_file();
        let t = web_time::Instant::now();
        let name = if same {
            crate::scene::load(&dir)
                .map(|s| s.scene.name)
                .unwrap_or_default()
        } else {
            synth::generate(cfg, &dir)?.scene.name
        };
        let p = Prepared {
            dir,
            name,
            seconds: t.elapsed().as_secs_f64(),
            cached: same,
        };
        log(&p);
        out.push(p);
    }
    Ok(out)
}

/// A localizer variant of the ablation.
pub struct Variant {
    pub name: String,
    pub options: LocalizeOptions,
}

/// The default method, or the ablation: 0–3 refinement iterations; the validation's choice
/// unconfirmed under no / geometric / feature / both scores; the BEV from every point; each
/// tile's placement by its own correlation alone, without the mosaic (each with the base
/// options' refinement rounds).
pub fn variants(ablation: bool, base: &LocalizeOptions) -> Vec<Variant> {
    let v = |name: String, f: &dyn Fn(&mut LocalizeOptions)| {
        let mut options = base.clone();
        f(&mut options);
        Variant { name, options }
    };
    if !ablation {
        return vec![v("method".into(), &|_| {})];
    }
    let mut out: Vec<Variant> = (0..=3)
        .map(|r| v(format!("refine {r}"), &|o| o.refine = r))
        .collect();
    // The validation alone picks the answer in these rows: none, each score, then both.
    for val in [
        Validation::None,
        Validation::Geometric,
        Validation::Feature,
        Validation::Both,
    ] {
        out.push(v(format!("validation {val:?}").to_lowercase(), &|o| {
            o.validation = val;
            o.contenders = 1;
        }));
    }
    out.push(v("every point".into(), &|o| o.near_heights = f64::INFINITY));
    out.push(v("no mosaic".into(), &|o| o.mosaic = false));
    // The matchers, where XFeat's weights are loaded.
    if base.learned.is_some() {
        for m in [Matcher::Correlation, Matcher::Learned, Matcher::Both] {
            out.push(v(format!("matcher {m:?}").to_lowercase(), &|o| {
                o.matcher = m
            }));
        }
    }
    out
}

/// One scene's figures under one variant.
pub struct SceneRow {
    pub scene: String,
    pub variant: usize,
    pub score: Option<SceneScore>,
    pub confidence: Option<f64>,
    /// The chosen place's correlation (the best of the candidates there).
    pub peak: Option<f64>,
    /// The chosen place's margin over its best rival in its tile.
    pub margin: Option<f64>,
    /// The runner-up place's confidence before the answer's lead was taken.
    pub rival: Option<f64>,
    /// The share of independent placements that agree with the chosen one.
    pub agreement: Option<f64>,
    /// The gallery's mosaic's least lead for the chosen place (`Localization::mosaic_lead`).
    pub mosaic_lead: Option<f64>,
    /// The mean offset (east, north; m) of the localized frames from their true positions.
    pub offset_m: Option<[f64; 2]>,
    pub seconds: f64,
    pub error: Option<String>,
}

/// The mean offset (east, north; m) of a result's localized frames from the scene's truth.
pub fn mean_offset(scene: &crate::scene::Scene, r: &crate::result::LocResult) -> Option<[f64; 2]> {
    let gt = scene.ground_truth.as_ref()?;
    let d: Vec<(f64, f64)> = r
        .frames
        .iter()
        .zip(&gt.frames)
        .filter_map(|(f, t)| Some(crate::geo::east_north(t.position(), f.position()?)))
        .collect();
    let n = d.len() as f64;
    (!d.is_empty()).then(|| {
        [
            d.iter().map(|p| p.0).sum::<f64>() / n,
            d.iter().map(|p| p.1).sum::<f64>() / n,
        ]
    })
}

/// The gallery without its site: every tile whose footprint comes within the clip's mean true
/// height of a true camera centre (what the clip can see) is dropped, so every answer is wrong
/// and the confidence alone must say so. The gallery is returned whole without ground truth.
pub fn without_site(
    scene: &crate::scene::Scene,
    tiles: Vec<crate::localize::GalleryTile>,
    descriptors: Vec<Vec<f32>>,
) -> (Vec<crate::localize::GalleryTile>, Vec<Vec<f32>>) {
    let Some(gt) = scene.ground_truth.as_ref().filter(|g| !g.frames.is_empty()) else {
        return (tiles, descriptors);
    };
    let reach = gt.frames.iter().map(|f| f.alt_m).sum::<f64>() / gt.frames.len() as f64;
    let sees = |t: &crate::localize::GalleryTile| {
        let half = |px: u32| 0.5 * f64::from(px) * t.geo.meters_per_pixel;
        gt.frames.iter().any(|f| {
            let (e, n) = crate::geo::east_north(t.geo.center, f.position());
            let dx = (e.abs() - half(t.geo.width)).max(0.0);
            let dy = (n.abs() - half(t.geo.height)).max(0.0);
            dx.hypot(dy) <= reach
        })
    };
    tiles
        .into_iter()
        .zip(descriptors)
        .filter(|(t, _)| !sees(t))
        .unzip()
}

/// Reconstructs each scene once and localizes it under every variant (descriptors cached under
/// `descriptor_cache`; the gallery [`without_site`] when `site_removed`); `log` sees each row as
/// it comes.
pub fn run(
    scenes: &[Prepared],
    variants: &[Variant],
    descriptor_cache: &Path,
    site_removed: bool,
    log: &mut dyn FnMut(&SceneRow, &Variant),
) -> Vec<SceneRow> {
    let mut rows = Vec::new();
    for p in scenes {
        let t = web_time::Instant::now();
        let prepared = crate::scene::load(&p.dir)
            .map_err(|e| e.to_string())
            .and_then(|s| {
                let clip = s.clip()?;
                let (tiles, _) = crate::gallery::load(&s)?;
                let (descriptors, _) = crate::gallery::descriptors(&tiles, descriptor_cache);
                let (tiles, descriptors) = match site_removed {
                    true => without_site(&s.scene, tiles, descriptors),
                    false => (tiles, descriptors),
                };
                if tiles.is_empty() {
                    return Err("the gallery holds only the site's tiles".into());
                }
                let rec = ClassicalEngine::default()
                    .run(&clip, &mut |_, _| true)
                    .map_err(|e| e.to_string())?;
                Ok((s, tiles, descriptors, rec))
            });
        let rec_s = t.elapsed().as_secs_f64();
        for (k, v) in variants.iter().enumerate() {
            let t = web_time::Instant::now();
            let row = match &prepared {
                Err(e) => SceneRow {
                    scene: p.name.clone(),
                    variant: k,
                    score: None,
                    confidence: None,
                    peak: None,
                    margin: None,
                    rival: None,
                    agreement: None,
                    mosaic_lead: None,
                    offset_m: None,
                    seconds: rec_s,
                    error: Some(e.clone()),
                },
                Ok((s, tiles, descriptors, rec)) => {
                    let loc = groundwork(rec, &v.options).and_then(|gw| {
                        localize(
                            rec,
                            gw,
                            tiles,
                            descriptors,
                            &v.options,
                            None,
                            &mut |_, _| true,
                        )
                    });
                    let r = pipeline::result(&s.scene, rec, loc.as_ref(), tiles, &[]);
                    SceneRow {
                        scene: p.name.clone(),
                        variant: k,
                        score: crate::metrics::score(&s.scene, &s.footprints, &r, "result").ok(),
                        confidence: loc.as_ref().ok().map(|l| l.confidence),
                        peak: loc.as_ref().ok().map(|l| l.peak),
                        margin: loc.as_ref().ok().map(|l| l.margin),
                        rival: loc.as_ref().ok().and_then(|l| l.rival),
                        agreement: loc.as_ref().ok().and_then(|l| l.agreement),
                        mosaic_lead: loc.as_ref().ok().and_then(|l| l.mosaic_lead),
                        offset_m: mean_offset(&s.scene, &r),
                        seconds: rec_s + t.elapsed().as_secs_f64(),
                        error: loc.err().map(|e| e.to_string()),
                    }
                }
            };
            log(&row, v);
            rows.push(row);
        }
    }
    rows
}

/// The gallery-size benchmark's scene: the standard suite's seed-2 orbit, its gallery padded
/// with 44 distractor worlds to 201 tiles.
pub fn gallery_size_config() -> SynthConfig {
    SynthConfig {
        distractors: 44,
        ..standard_suite()[1].clone()
    }
}

/// Query-time cost of one gallery size.
pub struct SizeRow {
    pub tiles: usize,
    /// Localization (ground plane to absolute poses), the fastest of the repeats.
    pub localize_s: f64,
    /// Its retrieval stage (every tile compared with the BEV's descriptors), the fastest.
    pub retrieval_s: f64,
    pub score: Option<SceneScore>,
}

/// The gallery-size benchmark's figures.
pub struct GallerySize {
    pub reconstruct_s: f64,
    /// Every tile's descriptor computed afresh (no cache), and the tile count.
    pub descriptors_s: f64,
    pub gallery_tiles: usize,
    pub rows: Vec<SizeRow>,
}

/// Reconstructs the scene once, describes its whole gallery without the cache, then localizes
/// it against the first n tiles (the true site's come first) for each n in `sizes` with options
/// `o`, keeping the fastest of `repeats` runs.
pub fn gallery_size(
    dir: &Path,
    sizes: &[usize],
    repeats: usize,
    o: &LocalizeOptions,
) -> Result<GallerySize, String> {
    let s = crate::scene::load(dir).map_err(|e| e.to_string())?;
    let clip = s.clip()?;
    let (tiles, _) = crate::gallery::load(&s)?;
    let t = web_time::Instant::now();
    let rec = ClassicalEngine::default()
        .run(&clip, &mut |_, _| true)
        .map_err(|e| e.to_string())?;
    let reconstruct_s = t.elapsed().as_secs_f64();
    let t = web_time::Instant::now();
    let (descriptors, _) = crate::gallery::describe(&tiles, &|_| None);
    let descriptors_s = t.elapsed().as_secs_f64();
    let mut rows = Vec::new();
    for &n in sizes.iter().filter(|&&n| n <= tiles.len()) {
        let (mut best, mut retrieval, mut score) = (f64::INFINITY, f64::INFINITY, None);
        for _ in 0..repeats.max(1) {
            let t = web_time::Instant::now();
            let loc = groundwork(&rec, o).and_then(|gw| {
                localize(
                    &rec,
                    gw,
                    &tiles[..n],
                    &descriptors[..n],
                    o,
                    None,
                    &mut |_, _| true,
                )
            });
            best = best.min(t.elapsed().as_secs_f64());
            if let Some(ms) = loc.as_ref().ok().and_then(|l| {
                l.timings_ms
                    .iter()
                    .find(|(k, _)| *k == "retrieval")
                    .map(|x| x.1)
            }) {
                retrieval = retrieval.min(ms / 1e3);
            }
            let r = pipeline::result(&s.scene, &rec, loc.as_ref(), &tiles[..n], &[]);
            score = crate::metrics::score(&s.scene, &s.footprints, &r, "result").ok();
        }
        rows.push(SizeRow {
            tiles: n,
            localize_s: best,
            retrieval_s: retrieval,
            score,
        });
    }
    Ok(GallerySize {
        reconstruct_s,
        descriptors_s,
        gallery_tiles: tiles.len(),
        rows,
    })
}
