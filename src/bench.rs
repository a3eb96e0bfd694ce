//! `uavloc bench`: the benchmark suites. The standard suite is generated here (and cached): 24
//! synthetic scenes across seeds, trajectory kinds, altitudes and latitudes.

use crate::synth::{self, SynthConfig, Trajectory};
use std::path::{Path, PathBuf};

/// The standard suite's scene configs.
pub fn standard_suite() -> Vec<SynthConfig> {
    let sites = [
        (30.52151, 114.35712),
        (-33.92487, 18.42406),
        (51.5, -0.1),
        (60.39, 5.32),
        (0.2, -78.5),
        (-45.0, 170.0),
    ];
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
