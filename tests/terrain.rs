//! Terrain: synthetic towns on a hill and a valley (30–80 m of relief across the site), their
//! clips reconstructed and placed on the gallery as on flat ground.
#![cfg(not(target_arch = "wasm32"))]

mod scene_run;

use scene_run::localize;
use std::path::Path;
use uavloc::localize::SLOPED_TRACK_CONFIDENCE;
use uavloc::scene::{self, LoadedScene};
use uavloc::synth::{self, SynthConfig, Synthesized, Trajectory};

fn scene(
    seed: u64,
    trajectory: Trajectory,
    relief_m: f64,
    dir: &Path,
) -> (Synthesized, LoadedScene) {
    let cfg = SynthConfig {
        seed,
        trajectory,
        xyz: false,
        relief_m,
        ..SynthConfig::default()
    };
    (
        synth::generate(&cfg, dir).unwrap(),
        scene::load(dir).unwrap(),
    )
}

/// The relief across the site the clip sees (m): the terrain's range over the cells within
/// 250 m of the centre.
fn relief_across_site(s: &Synthesized) -> f64 {
    let w = &s.world;
    let (lo, hi) = (-250..=250)
        .step_by(10)
        .flat_map(|x| (-250..=250).step_by(10).map(move |y| (x, y)))
        .map(|(x, y)| w.ground(f64::from(x), f64::from(y)))
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), h| {
            (a.min(h), b.max(h))
        });
    hi - lo
}

#[test]
fn clips_over_a_hill_and_a_valley_are_placed() {
    let cache = tempfile::tempdir().unwrap();
    for (seed, trajectory, relief) in [(3, Trajectory::Orbit, 60.0), (4, Trajectory::Flyover, 60.0)]
    {
        let d = tempfile::tempdir().unwrap();
        let (truth, s) = scene(seed, trajectory, relief, d.path());
        let across = relief_across_site(&truth);
        let what = format!("seed {seed} {trajectory:?}, {across:.0} m of relief");
        let p = localize(&what, &s, &s.clip().unwrap(), cache.path());
        let (gpe, he, msr) = (p.gpe_median, p.he_median, p.msr10);
        assert!((30.0..=80.0).contains(&across), "{across} m of relief");
        assert!(gpe <= 3.0 && he <= 2.0 && msr >= 0.9, "{what}");
        // A straight flyover cannot level the slope along its track: its answer is capped.
        let sloped = p
            .run
            .warnings
            .iter()
            .any(|w| w.contains("straight track over sloping ground"));
        let confidence = p.run.localization.as_ref().unwrap().confidence;
        assert_eq!(sloped, trajectory == Trajectory::Flyover, "{what}");
        assert!(
            !sloped || confidence <= SLOPED_TRACK_CONFIDENCE,
            "{what}: {confidence}"
        );
    }
}
