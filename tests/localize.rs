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
/// orbits: 10 of 12, README), and a miss is never confident. For a placed orbit, the confidence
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
