//! The localizer end to end on synthetic scenes: retrieval, alignment and absolute poses
//! against the exact ground truth, and honest confidence when the site is not in the gallery.
#![cfg(not(target_arch = "wasm32"))]

use std::path::Path;
use uavloc::localize::LocalizeOptions;
use uavloc::pipeline::{SceneRun, run_scene};
use uavloc::reconstruct::{AnyEngine, ClassicalEngine};
use uavloc::scene;
use uavloc::synth::{self, SynthConfig, Trajectory};
use uavloc::{metrics, result::LocResult};

fn generate(seed: u64, trajectory: Trajectory, dir: &Path) -> scene::LoadedScene {
    let cfg = SynthConfig {
        seed,
        trajectory,
        xyz: false,
        ..SynthConfig::default()
    };
    synth::generate(&cfg, dir).unwrap();
    scene::load(dir).unwrap()
}

fn run(s: &scene::LoadedScene, cache: &Path) -> SceneRun {
    run_with(s, cache, &LocalizeOptions::default())
}

fn run_with(s: &scene::LoadedScene, cache: &Path, o: &LocalizeOptions) -> SceneRun {
    run_scene(
        s,
        &s.clip().unwrap(),
        &AnyEngine::Classical(ClassicalEngine::default()),
        o,
        cache,
        &mut |_, _| true,
    )
    .unwrap()
}

fn score(s: &scene::LoadedScene, r: &LocResult) -> serde_json::Value {
    metrics::aggregate(&[metrics::score(&s.scene, &s.footprints, r, "result.json").unwrap()])
}

/// Within the targets on its own: right tile, GPE and HE medians, MSR@10.
fn within_targets(m: &serde_json::Value) -> bool {
    m["r@1"] == 1.0
        && m["gpe_m"]["median"].as_f64().is_some_and(|g| g <= 3.0)
        && m["he_deg"]["median"].as_f64().is_some_and(|h| h <= 2.0)
        && m["msr"]["10"].as_f64().is_some_and(|x| x >= 0.95)
}

/// Three orbits outside the benchmark suite: at least two meet the targets (the suite's
/// orbits: 12 of 12, docs/RESULTS.md, "Results on the standard suite"), and a miss is never
/// confident. For a placed orbit, the confidence
/// drops below the warning threshold when its site is removed from the gallery.
#[test]
fn orbits_are_localized_within_the_targets_or_flagged() {
    let cache = tempfile::tempdir().unwrap();
    let mut placed = Vec::new();
    for seed in [3, 5, 7] {
        let dir = tempfile::tempdir().unwrap();
        let s = generate(seed, Trajectory::Orbit, dir.path());
        let r = run(&s, cache.path());
        let m = score(&s, &r.result);
        let confidence = r.localization.as_ref().map_or(0.0, |l| l.confidence);
        println!(
            "seed {seed}: truth {:?}, retrieval {:?}, confidence {confidence:.2}, warnings {:?}\n{}",
            s.scene.ground_truth.as_ref().unwrap().tile_id,
            r.result
                .retrieval
                .iter()
                .take(5)
                .map(|x| (&x.tile_id, x.score))
                .collect::<Vec<_>>(),
            r.warnings,
            metrics::table(&m)
        );
        if within_targets(&m) {
            placed.push((dir, s, confidence));
        } else {
            assert!(
                confidence < 0.3,
                "seed {seed}: a miss with confidence {confidence}"
            );
        }
    }
    assert!(placed.len() >= 2, "{} of 3 orbits placed", placed.len());

    // Refinement rounds start from the first round's alignments: a placed clip stays placed.
    let (_, s, _) = &placed[0];
    let refined = run_with(
        s,
        cache.path(),
        &LocalizeOptions {
            refine: 2,
            ..LocalizeOptions::default()
        },
    );
    let m = score(s, &refined.result);
    println!("with 2 refinement rounds:\n{}", metrics::table(&m));
    assert!(within_targets(&m), "refinement lost a placed orbit");

    // A placed clip against only the distractor towns' tiles: the answer must say that it is
    // unsure (a low confidence and a warning), not be a confident wrong place.
    let (dir, s, found) = &placed[0];
    let mut other = s.scene.clone();
    if let scene::Gallery::Tiles { tiles } = &mut other.gallery {
        tiles.retain(|t| t.id.starts_with('d'));
    }
    other.ground_truth = None;
    std::fs::write(dir.path().join("nosite.json"), other.to_json()).unwrap();
    let s2 = scene::load(&dir.path().join("nosite.json")).unwrap();
    let r2 = run(&s2, cache.path());
    let absent = r2.localization.as_ref().map_or(0.0, |l| l.confidence);
    println!(
        "confidence {found:.2} with the site, {absent:.2} without; warnings {:?}",
        r2.warnings
    );
    assert!(*found >= 0.3, "{found}");
    assert!(absent < 0.3, "{absent}");
    assert!(
        r2.warnings.iter().any(|w| w.contains("low confidence")),
        "{:?}",
        r2.warnings
    );
}

/// Placed within the targets, or flagged: below the 0.3 warning, with the warning.
fn placed_or_flagged(what: &str, s: &scene::LoadedScene, r: &SceneRun) {
    let m = score(s, &r.result);
    let confidence = r.localization.as_ref().map_or(0.0, |l| l.confidence);
    println!(
        "{what}: confidence {confidence:.2}, warnings {:?}\n{}",
        r.warnings,
        metrics::table(&m)
    );
    if !within_targets(&m) {
        assert!(
            confidence < 0.3,
            "{what}: a miss with confidence {confidence}"
        );
        assert!(
            r.warnings.iter().any(|w| w.contains("low confidence")),
            "{what}: {:?}",
            r.warnings
        );
    }
}

/// Issue 22's confident wrong answers, on the demo's orbit (seed 1): the true tile and its
/// eight neighbours showing another town (the distractor town's images at the site's tiles),
/// and frames 7–15 of the 16 alone. Each must be placed within the targets or flagged.
#[test]
fn a_swapped_site_and_half_a_clip_are_placed_or_flagged() {
    let cache = tempfile::tempdir().unwrap();
    let dir = tempfile::tempdir().unwrap();
    let s = generate(1, Trajectory::Orbit, dir.path());
    let truth = s.scene.ground_truth.clone().unwrap();
    let rc = |id: &str| -> Option<(i64, i64)> {
        let mut it = id.strip_prefix("s1_")?.split('_');
        Some((it.next()?.parse().ok()?, it.next()?.parse().ok()?))
    };
    let (r0, c0) = rc(&truth.tile_id).unwrap();

    let mut swapped = s.scene.clone();
    let scene::Gallery::Tiles { tiles } = &mut swapped.gallery else {
        panic!("a tile gallery");
    };
    let others: Vec<String> = tiles
        .iter()
        .filter(|t| t.id.starts_with('d'))
        .map(|t| t.image.clone())
        .collect();
    let mut n = 0;
    for t in tiles.iter_mut() {
        if rc(&t.id).is_some_and(|(r, c)| (r - r0).abs() <= 1 && (c - c0).abs() <= 1) {
            t.image = others[n % others.len()].clone();
            n += 1;
        }
    }
    assert_eq!(n, 9);
    std::fs::write(dir.path().join("swapped.json"), swapped.to_json()).unwrap();
    let s2 = scene::load(&dir.path().join("swapped.json")).unwrap();
    placed_or_flagged("site swapped", &s2, &run(&s2, cache.path()));

    let mut half = s.scene.clone();
    half.frames = half.frames[7..].to_vec();
    half.ground_truth.as_mut().unwrap().frames = truth.frames[7..].to_vec();
    std::fs::write(dir.path().join("half.json"), half.to_json()).unwrap();
    let s3 = scene::load(&dir.path().join("half.json")).unwrap();
    placed_or_flagged("frames 7-15", &s3, &run(&s3, cache.path()));
}

/// A street-grid orbit of the appearance suite's tuning split (seed 2: satellite sun 90–180°
/// from the UAV's, roofs turned in hue), whose tiles each fit the BEV as well a block away: the
/// gallery's mosaic places it on its own block, and without the mosaic it is lost.
#[test]
fn a_grid_orbit_is_placed_on_its_own_block_by_the_mosaic() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = SynthConfig {
        xyz: false,
        ..uavloc::bench::appearance::config(2)
    };
    synth::generate(&cfg, dir.path()).unwrap();
    let s = scene::load(dir.path()).unwrap();
    let cache = tempfile::tempdir().unwrap();
    let with = run(&s, cache.path());
    let m = score(&s, &with.result);
    println!(
        "with the mosaic: {:?}\n{}",
        with.warnings,
        metrics::table(&m)
    );
    assert!(within_targets(&m), "the grid orbit is not placed");
    let without = run_with(
        &s,
        cache.path(),
        &LocalizeOptions {
            mosaic: false,
            ..LocalizeOptions::default()
        },
    );
    let m = score(&s, &without.result);
    println!("without: {:?}\n{}", without.warnings, metrics::table(&m));
    let gpe = m["gpe_m"]["median"].as_f64().unwrap_or(f64::INFINITY);
    assert!(gpe > 10.0, "placed without the mosaic too ({gpe:.1} m)");
}

/// A user's orthophoto: the same flyover with its gallery cut from one UTM GeoTIFF of the world
/// (its grid turned about 1.3° from true north at this longitude, as a real one is) is placed
/// as well as the targets ask, and the heading carries no turn from the grid: the candidates are
/// cut north-up in local metres, whatever the file's CRS.
#[test]
fn a_flyover_is_placed_on_a_utm_geotiff_orthophoto() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = SynthConfig {
        seed: 2,
        trajectory: Trajectory::Flyover,
        xyz: false,
        geotiff: true,
        ..SynthConfig::default()
    };
    synth::generate(&cfg, dir.path()).unwrap();
    let s = scene::load(&dir.path().join("scene-geotiff.json")).unwrap();
    assert!(matches!(s.scene.gallery, scene::Gallery::Geotiff(_)));
    let cache = tempfile::tempdir().unwrap();
    let r = run(&s, cache.path());
    let m = score(&s, &r.result);
    println!("warnings {:?}\n{}", r.warnings, metrics::table(&m));
    let gpe = m["gpe_m"]["median"].as_f64().unwrap();
    let he = m["he_deg"]["median"].as_f64().unwrap();
    assert!(gpe <= 3.0, "position error median {gpe} m");
    assert!(he <= 1.0, "heading error median {he}°");
    // Where the time went: every step the run timed belongs to a stage, in the pipeline's order.
    let stages: Vec<&str> = r.result.stages.iter().map(|s| s.stage.as_str()).collect();
    assert_eq!(
        stages,
        [
            "reconstruct",
            "ground",
            "BEV",
            "retrieval",
            "alignment",
            "validation",
            "confirmation",
            "pose"
        ]
    );
}
