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
    run_scene(
        s,
        &s.clip().unwrap(),
        &AnyEngine::Classical(ClassicalEngine::default()),
        &LocalizeOptions::default(),
        cache,
        &mut |_, _| true,
    )
    .unwrap()
}

fn score(s: &scene::LoadedScene, r: &LocResult) -> serde_json::Value {
    metrics::aggregate(&[metrics::score(&s.scene, &s.footprints, r, "result.json").unwrap()])
}

/// The orbit meets the targets, with a confidence that drops when the site is removed
/// from the gallery; flyovers often miss (see the README's table).
#[test]
fn orbit_is_localized_within_the_targets() {
    let cache = tempfile::tempdir().unwrap();
    let (seed, traj) = (3, Trajectory::Orbit);
    {
        let dir = tempfile::tempdir().unwrap();
        let s = generate(seed, traj, dir.path());
        let r = run(&s, cache.path());
        let m = score(&s, &r.result);
        println!(
            "seed {seed} {traj:?}: truth {:?}, retrieval {:?}, warnings {:?}\n{}",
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
        assert_eq!(m["r@1"], 1.0);
        assert!(m["gpe_m"]["median"].as_f64().unwrap() <= 3.0);
        assert!(m["he_deg"]["median"].as_f64().unwrap() <= 2.0);
        assert!(m["msr"]["10"].as_f64().unwrap() >= 0.95);
        let found = r.localization.as_ref().unwrap().confidence;

        // The same clip against only the distractor towns' tiles: the answer must say that it
        // is unsure (a low confidence and a warning), not be a confident wrong place.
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
        assert!(found >= 0.3, "{found}");
        assert!(absent < 0.3, "{absent}");
        assert!(
            r2.warnings.iter().any(|w| w.contains("low confidence")),
            "{:?}",
            r2.warnings
        );
    }
}
