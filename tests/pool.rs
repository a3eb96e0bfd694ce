//! The stages that the page's worker pool runs (`par::jobs`) are self-contained: a scene
//! reconstructed and localized with every job's context and answer through their bytes, as a
//! pool worker gets them, gives the same result as the jobs run in place.
#![cfg(not(target_arch = "wasm32"))]

use uavloc::localize::LocalizeOptions;
use uavloc::pipeline::run_scene;
use uavloc::reconstruct::{AnyEngine, ClassicalEngine};
use uavloc::synth::{self, SynthConfig};
use uavloc::{par, scene};

#[test]
fn jobs_through_bytes_give_the_same_result() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = SynthConfig {
        seed: 1,
        xyz: false,
        ..SynthConfig::default()
    };
    synth::generate(&cfg, dir.path()).unwrap();
    let s = scene::load(dir.path()).unwrap();
    let run = |through: bool| {
        par::through_bytes(through);
        // A fresh descriptor cache each time, so that the tile descriptors' jobs run both times.
        let cache = tempfile::tempdir().unwrap();
        let r = run_scene(
            &s,
            &s.clip().unwrap(),
            &AnyEngine::Classical(ClassicalEngine::default()),
            &LocalizeOptions::default(),
            cache.path(),
            &mut |_, _| true,
        )
        .unwrap();
        par::through_bytes(false);
        let mut v = serde_json::to_value(&r.result).unwrap();
        v["stages"] = serde_json::Value::Null;
        v["timings_ms"] = serde_json::Value::Null;
        v
    };
    let here = run(false);
    assert!(here["frames"].as_array().is_some_and(|f| f.len() == 16));
    assert_eq!(here, run(true));
}
