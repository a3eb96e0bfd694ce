//! A scene's clip localized with the default method, and the figures a test checks (shared by
//! the native tests that place one scene at a time).

use std::path::Path;
use uavloc::localize::LocalizeOptions;
use uavloc::metrics;
use uavloc::pipeline::{SceneRun, run_scene};
use uavloc::reconstruct::{AnyEngine, ClassicalEngine, Clip};
use uavloc::scene::LoadedScene;

/// The medians and MSR@10 m of one run against the scene's ground truth.
pub struct Placed {
    pub run: SceneRun,
    pub gpe_median: f64,
    pub he_median: f64,
    pub msr10: f64,
}

/// `clip` (the scene's own or a variant of it) localized against `s`'s gallery, printed under
/// `what`; a missing figure counts as the worst.
pub fn localize(what: &str, s: &LoadedScene, clip: &Clip, cache: &Path) -> Placed {
    let run = run_scene(
        s,
        clip,
        &AnyEngine::Classical(ClassicalEngine::default()),
        &LocalizeOptions::default(),
        cache,
        &mut |_, _| true,
    )
    .unwrap();
    let score = metrics::score(&s.scene, &s.footprints, &run.result, "result.json").unwrap();
    let m = metrics::aggregate(&[score]);
    let get = |k: &str, q: &str| m[k][q].as_f64().unwrap_or(f64::INFINITY);
    let p = Placed {
        gpe_median: get("gpe_m", "median"),
        he_median: get("he_deg", "median"),
        msr10: m["msr"]["10"].as_f64().unwrap_or(0.0),
        run,
    };
    println!(
        "{what}: {}, GPE median {:.2} m, HE median {:.2}°, MSR@10 m {:.2}, warnings {:?}",
        p.run.reconstruction.frames[0].intrinsics,
        p.gpe_median,
        p.he_median,
        p.msr10,
        p.run.warnings
    );
    p
}
