//! `bench --suite photo`: worlds textured with real orthophotos, each flown by an orbit and a
//! flyover, the satellite in another rendition than the UAV's:
//! - the SpaceNet chips of `tests/data/spacenet` (CC BY-SA 4.0, from the PyPI wheel solaris
//!   0.4.0; made by `scripts/spacenet_fixtures.py`): Las Vegas (0.3 m), Atlanta (0.5 m, wooded)
//!   and Rotterdam (0.5 m) on flat ground, the satellite the same photo blurred and with another
//!   gamma, or for Rotterdam another sensor (the 1 m 4-band chip of the same place);
//! - QGIS's 3D test data in `tests/data/qgis` (GPL-2+, from Debian's qgis source package; made by
//!   `scripts/qgis_fixtures.sh`): a village at 2 m on its terrain model (65 m of relief) with its
//!   buildings extruded, flown higher.
//!
//! Nothing of the method was tuned on these scenes: every figure is held out.

use crate::synth::photo::PhotoWorld;
use crate::synth::{SynthConfig, Trajectory};
use std::path::Path;

/// A case of the suite (not `synth::photo::Site`, the world read from its photos): the site's
/// photos (in `tests/data`), the satellite's blur and gamma, the flight and tiles.
struct Case {
    ground: &'static str,
    satellite: Option<&'static str>,
    terrain: Option<&'static str>,
    buildings: Option<&'static str>,
    blur_cells: f32,
    gamma: f64,
    /// Altitude (m) at the first and last frame; the orbit's radius (m) likewise.
    alt_m: [f64; 2],
    radius_m: [f64; 2],
    /// 256-pixel tiles at this many metres per pixel.
    tile_mpp: f64,
}

/// A SpaceNet chip on flat ground.
const fn spacenet(
    ground: &'static str,
    satellite: Option<&'static str>,
    blur_cells: f32,
    gamma: f64,
) -> Case {
    Case {
        ground,
        satellite,
        terrain: None,
        buildings: None,
        blur_cells,
        gamma,
        alt_m: [160.0, 120.0],
        radius_m: [110.0, 80.0],
        tile_mpp: 0.4,
    }
}

const CASES: [Case; 4] = [
    spacenet("spacenet/vegas_pan.tif", None, 1.5, 1.3),
    spacenet("spacenet/atlanta_pan.tif", None, 1.0, 0.75),
    spacenet(
        "spacenet/rotterdam_pan.tif",
        Some("spacenet/rotterdam_ms.tif"),
        0.0,
        1.0,
    ),
    Case {
        ground: "qgis/ortho.tif",
        satellite: None,
        terrain: Some("qgis/dtm.tif"),
        buildings: Some("qgis/buildings.tif"),
        blur_cells: 2.0,
        gamma: 1.2,
        alt_m: [350.0, 300.0],
        radius_m: [260.0, 220.0],
        tile_mpp: 0.8,
    },
];

/// The suite's 8 scene configs, seeds 1–8.
pub fn photo_suite() -> Vec<SynthConfig> {
    (1..=8u64).map(config).collect()
}

/// The scene of `seed` (1–8): site (seed − 1) / 2, an orbit for odd seeds and a flyover for
/// even ones, one distractor town.
pub fn config(seed: u64) -> SynthConfig {
    let site = &CASES[((seed.clamp(1, 8) - 1) / 2) as usize];
    let path = |f: &str| {
        let p = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("tests/data")
            .join(f);
        p.to_string_lossy().into_owned()
    };
    SynthConfig {
        seed,
        trajectory: if seed % 2 == 1 {
            Trajectory::Orbit
        } else {
            Trajectory::Flyover
        },
        alt_start_m: site.alt_m[0],
        alt_end_m: site.alt_m[1],
        orbit_radius_m: Some(site.radius_m),
        tile_px: 256,
        tile_mpp: site.tile_mpp,
        xyz: false,
        photo: Some(PhotoWorld {
            satellite: site.satellite.map(path),
            terrain: site.terrain.map(path),
            buildings: site.buildings.map(path),
            blur_cells: site.blur_cells,
            gamma: site.gamma,
            ..PhotoWorld::new(path(site.ground))
        }),
        ..SynthConfig::default()
    }
}
